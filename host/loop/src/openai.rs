//! An OpenAI-compatible chat-completions VLM client (vLLM, llama.cpp server and Ollama serve this
//! API). Frames go as base64 PNG `image_url` parts, temperature 0, a JSON-schema
//! `response_format` asking for `{"done": bool, "confidence": number}`.
//!
//! Queries never block the control loop: `ask` hands the query to a worker thread through a
//! bounded queue and returns at once; `poll` collects whatever answers have arrived. When the
//! server is slow, down or answers garbage, the answer says so (`done: None` and a note) and PACE
//! goes on with proprioception. `https://` (rustls), or plain `http://` on this machine only
//! ([`crate::https`]).

use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::thread;
use std::time::Duration;

use base64::Engine;
use serde_json::{Value, json};

use crate::vlm::{Vlm, VlmAnswer, VlmQuery};

/// Where and how to ask. Its `Debug` shows whether an api key is set, never the key.
#[derive(Clone, PartialEq)]
pub struct OpenAiConfig {
    /// e.g. `http://127.0.0.1:8000/v1`; `/chat/completions` is appended.
    pub base_url: String,
    pub model: String,
    /// Sent as a bearer token when set.
    pub api_key: Option<String>,
    /// Per attempt, connect to last byte.
    pub timeout: Duration,
    /// Further attempts after a failed one (transport errors and 5xx only).
    pub retries: u32,
    /// Queries waiting for the worker; a query past this is answered "busy" at once.
    pub max_pending: usize,
    /// A PEM file of roots to trust instead of Mozilla's.
    pub ca_file: Option<std::path::PathBuf>,
}

impl std::fmt::Debug for OpenAiConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OpenAiConfig")
            .field("base_url", &self.base_url)
            .field("model", &self.model)
            .field("api_key", &self.api_key.as_ref().map(|_| "<redacted>"))
            .field("timeout", &self.timeout)
            .field("retries", &self.retries)
            .field("max_pending", &self.max_pending)
            .field("ca_file", &self.ca_file)
            .finish()
    }
}

impl Default for OpenAiConfig {
    fn default() -> Self {
        OpenAiConfig {
            base_url: "http://127.0.0.1:8000/v1".into(),
            model: "Qwen/Qwen3-VL-8B-Instruct".into(),
            api_key: None,
            timeout: Duration::from_secs(5),
            retries: 1,
            max_pending: 4,
            ca_file: None,
        }
    }
}

/// `(done, confidence)`, or why there is none.
type Verdict = Result<(bool, f32), String>;

/// The client; one worker thread per client.
#[derive(Debug)]
pub struct OpenAiVlm {
    jobs: SyncSender<VlmQuery>,
    answers: Receiver<(VlmQuery, Verdict)>,
    refused: Vec<VlmAnswer>,
}

const SYSTEM: &str = "You judge whether a robot has completed a stage of its task, from the most \
recent camera frames (oldest first). Answer with JSON: {\"done\": true|false, \"confidence\": 0..1}.";

impl OpenAiVlm {
    pub fn new(config: OpenAiConfig) -> OpenAiVlm {
        let (jobs, inbox) = mpsc::sync_channel::<VlmQuery>(config.max_pending.max(1));
        let (outbox, answers) = mpsc::channel();
        let spawned = thread::Builder::new()
            .name("hymes-vlm".into())
            .spawn(move || {
                let roots = config.ca_file.as_deref().map(crate::https::load_roots);
                let agent = match &roots {
                    Some(Ok(r)) => crate::https::agent(config.timeout, Some(r)),
                    _ => crate::https::agent(config.timeout, None),
                };
                for query in inbox {
                    // A CA file that went bad since `--vlm` was parsed: no answer, saying why.
                    let verdict = match &roots {
                        Some(Err(e)) => Err(e.to_string()),
                        _ => ask_with_retries(&agent, &config, &query),
                    };
                    if outbox.send((query, verdict)).is_err() {
                        break;
                    }
                }
            });
        // Without a worker every query is answered "unavailable" by `poll` (the channel is closed).
        drop(spawned);
        OpenAiVlm {
            jobs,
            answers,
            refused: Vec::new(),
        }
    }
}

impl Vlm for OpenAiVlm {
    fn ask(&mut self, query: VlmQuery) {
        let (query, note) = match self.jobs.try_send(query) {
            Ok(()) => return,
            Err(TrySendError::Full(q)) => {
                (q, "VLM busy: query dropped, earlier ones still pending")
            }
            Err(TrySendError::Disconnected(q)) => (q, "VLM worker unavailable"),
        };
        // Answered (as "no answer") at the next poll.
        self.refused.push(answer(query, 0, None, 0.0, note.into()));
    }

    fn poll(&mut self, step: u32) -> Vec<VlmAnswer> {
        let mut out: Vec<VlmAnswer> = self
            .refused
            .drain(..)
            .map(|mut a| {
                a.answered_step = step;
                a
            })
            .collect();
        while let Ok((query, verdict)) = self.answers.try_recv() {
            out.push(match verdict {
                Ok((done, confidence)) => answer(
                    query,
                    step,
                    Some(done),
                    confidence,
                    format!("vlm confidence {confidence:.2}"),
                ),
                Err(note) => answer(query, step, None, 0.0, note),
            });
        }
        out
    }
}

fn answer(
    q: VlmQuery,
    answered_step: u32,
    done: Option<bool>,
    confidence: f32,
    note: String,
) -> VlmAnswer {
    VlmAnswer {
        asked_step: q.step,
        asked_at: q.asked_at,
        answered_step,
        stage: q.stage,
        question: q.question,
        done,
        confidence,
        note,
    }
}

fn ask_with_retries(
    agent: &ureq::Agent,
    config: &OpenAiConfig,
    query: &VlmQuery,
) -> Result<(bool, f32), String> {
    let body = request_body(config, query);
    let url = format!("{}/chat/completions", config.base_url.trim_end_matches('/'));
    let mut last = String::new();
    for attempt in 0..=config.retries {
        if attempt > 0 {
            thread::sleep(Duration::from_millis(100 * u64::from(attempt)));
        }
        let mut request = agent.post(&url).header("content-type", "application/json");
        if let Some(key) = &config.api_key {
            request = request.header("authorization", &format!("Bearer {key}"));
        }
        match request.send(body.to_string().as_bytes()) {
            Ok(mut response) => {
                let status = response.status().as_u16();
                let text = response
                    .body_mut()
                    .with_config()
                    .limit(1 << 20)
                    .read_to_string();
                match (status, text) {
                    (200..=299, Ok(text)) => return parse_verdict(&text),
                    (500..=599, _) => last = format!("VLM server error {status}"),
                    (_, Ok(text)) => {
                        return Err(format!("VLM refused the query ({status}): {}", clip(&text)));
                    }
                    (_, Err(e)) => return Err(format!("VLM answer unreadable ({status}): {e}")),
                }
            }
            // A certificate the roots do not vouch for will not be vouched for on a retry.
            Err(e @ (ureq::Error::Rustls(_) | ureq::Error::Tls(_))) => {
                return Err(format!("VLM server's TLS refused: {e}"));
            }
            Err(e) if e.to_string().contains("certificate") => {
                return Err(format!("VLM server's TLS refused: {e}"));
            }
            Err(e) => last = format!("VLM unreachable: {e}"),
        }
    }
    Err(format!("{last} (after {} attempts)", config.retries + 1))
}

/// The chat-completions request for a query.
pub fn request_body(config: &OpenAiConfig, query: &VlmQuery) -> Value {
    let b64 = base64::engine::general_purpose::STANDARD;
    let mut content = vec![json!({"type": "text", "text": query.question})];
    for frame in &query.frames {
        let url = format!("data:image/png;base64,{}", b64.encode(frame));
        content.push(json!({"type": "image_url", "image_url": {"url": url}}));
    }
    json!({
        "model": config.model,
        "temperature": 0,
        "messages": [
            {"role": "system", "content": SYSTEM},
            {"role": "user", "content": content},
        ],
        "response_format": {
            "type": "json_schema",
            "json_schema": {
                "name": "stage_verdict",
                "strict": true,
                "schema": {
                    "type": "object",
                    "properties": {
                        "done": {"type": "boolean"},
                        "confidence": {"type": "number"}
                    },
                    "required": ["done"],
                    "additionalProperties": false
                }
            }
        }
    })
}

/// Read `{"choices": [{"message": {"content": "{\"done\": true, ...}"}}]}`; a server that ignored
/// the schema may still answer a bare yes/no.
pub fn parse_verdict(body: &str) -> Result<(bool, f32), String> {
    let garbage = |why: &str| Err(format!("VLM answered garbage ({why}): {}", clip(body)));
    let Ok(reply) = serde_json::from_str::<Value>(body) else {
        return garbage("not JSON");
    };
    let Some(content) = reply["choices"][0]["message"]["content"].as_str() else {
        return garbage("no choices[0].message.content");
    };
    if let Ok(verdict) = serde_json::from_str::<Value>(content)
        && let Some(done) = verdict["done"].as_bool()
    {
        let confidence = verdict["confidence"]
            .as_f64()
            .unwrap_or(1.0)
            .clamp(0.0, 1.0) as f32;
        return Ok((done, confidence));
    }
    match content
        .trim()
        .trim_end_matches('.')
        .to_ascii_lowercase()
        .as_str()
    {
        "yes" | "true" => Ok((true, 1.0)),
        "no" | "false" => Ok((false, 1.0)),
        _ => garbage("no boolean `done`"),
    }
}

fn clip(text: &str) -> String {
    let mut end = text.len().min(120);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    text[..end].replace('\n', " ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn debug_never_shows_the_api_key() {
        let config = OpenAiConfig {
            api_key: Some("sk-very-secret-key".into()),
            ..OpenAiConfig::default()
        };
        let shown = format!("{config:?}");
        assert!(!shown.contains("sk-very-secret-key"), "{shown}");
        assert!(shown.contains("api_key: Some(\"<redacted>\")"), "{shown}");
        let none = format!("{:?}", OpenAiConfig::default());
        assert!(none.contains("api_key: None"), "{none}");
    }
}
