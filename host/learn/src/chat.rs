//! `--agent openai:<url>`: an OpenAI-compatible chat-completions server (vLLM, llama.cpp server,
//! Ollama, a hosted API; `https://`, or plain `http://` on this machine only, as for `--vlm`) as
//! the agent. `<url>` is the API base, e.g. `http://127.0.0.1:8000/v1`; `/chat/completions` is
//! appended, as `--vlm openai:<url>` does. One request a round: the
//! workspace's prompt (`PROMPT.md`: the task, the failure digest, the SDK's docs) followed by
//! every source file of the program, temperature 0. The reply must hold either a unified diff
//! (a fenced `diff` block, or bare `---`/`+++`/`@@` lines) against `src/`, or a whole `src/lib.rs`
//! in a fenced `rust` block; it is applied to the workspace. Anything else, a diff that does not
//! apply, or one that writes outside `src/` (a `build.rs` would run on this machine at build
//! time) ends the turn with the reason. A Python program's reply is a diff against its `.py`
//! files or a whole `app.py` in a fenced `python` block (its `pyproject.toml` is not written). The model comes from `--agent-model` (or
//! `HYMES_LEARN_MODEL`), the bearer key from `HYMES_LEARN_API_KEY`; the key is sent only as the
//! `authorization` header and never written to a log, the report or the state file.

use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::LearnError;
use crate::agent::{AgentOutcome, AgentRun, tail};
use crate::workspace::Language;

/// The model's name when none is given.
pub const MODEL_VAR: &str = "HYMES_LEARN_MODEL";
/// The bearer key's variable.
pub const API_KEY_VAR: &str = "HYMES_LEARN_API_KEY";

/// Where and how to ask. Its `Debug` shows whether a key is set, never the key.
#[derive(Clone, PartialEq)]
pub struct ChatConfig {
    /// e.g. `http://127.0.0.1:8000/v1`.
    pub base_url: String,
    pub model: String,
    pub api_key: Option<String>,
    /// Largest reply read, bytes.
    pub max_reply_bytes: u64,
    /// A PEM file of roots to trust instead of Mozilla's (`HYMES_CA_FILE`).
    pub ca_file: Option<std::path::PathBuf>,
}

impl std::fmt::Debug for ChatConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChatConfig")
            .field("base_url", &self.base_url)
            .field("model", &self.model)
            .field("api_key", &self.api_key.as_ref().map(|_| "<redacted>"))
            .finish()
    }
}

impl Default for ChatConfig {
    fn default() -> Self {
        ChatConfig {
            base_url: "http://127.0.0.1:8000/v1".into(),
            model: "default".into(),
            api_key: None,
            max_reply_bytes: 4 << 20,
            ca_file: None,
        }
    }
}

const SYSTEM: &str = "You revise a hymes memory program: a Rust crate built for wasm32-wasip2 \
against hymes-sdk. Read the task, the failure digest and the source. Answer with ONE edit: either \
a unified diff against the crate's files under src/ (in a ```diff block, paths like \
src/lib.rs), or the whole new src/lib.rs in a ```rust block. Change only what the failures call \
for.";

const SYSTEM_PYTHON: &str = "You revise a hymes memory program: a Python program (app.py and the \
modules beside it) built with componentize-py against the Python hymes_sdk (pure Python, no \
native extensions). Read the task, the failure digest and the source. Answer with ONE edit: \
either a unified diff against the program's .py files (in a ```diff block, paths like app.py), \
or the whole new app.py in a ```python block. Change only what the failures call for.";

/// Whether the workspace holds a Python program (else a Rust crate).
fn is_python(workspace: &Path) -> bool {
    crate::workspace::language(workspace).is_ok_and(|l| l == Language::Python)
}

/// The request body: the system message, then the prompt and every source file of a program
/// in `language`.
pub fn request_body(
    config: &ChatConfig,
    language: Language,
    prompt: &str,
    sources: &[(String, String)],
) -> Value {
    let (system, fence) = match language {
        Language::Rust => (SYSTEM, "rust"),
        Language::Python => (SYSTEM_PYTHON, "python"),
    };
    let mut user = prompt.to_string();
    for (path, text) in sources {
        user.push_str(&format!("\n\n## {path}\n\n```{fence}\n{text}```\n"));
    }
    json!({
        "model": config.model,
        "temperature": 0,
        "messages": [
            {"role": "system", "content": system},
            {"role": "user", "content": user},
        ],
    })
}

/// The program's sources, sorted, as (relative path, text): a crate's `src/**.rs`, a Python
/// program's `**.py` (not `__pycache__`).
fn sources(workspace: &Path, language: Language) -> Result<Vec<(String, String)>, LearnError> {
    let (root, extension) = match language {
        Language::Rust => (workspace.join("src"), "rs"),
        Language::Python => (workspace.to_path_buf(), "py"),
    };
    let mut out = Vec::new();
    let mut stack = vec![root];
    while let Some(dir) = stack.pop() {
        let entries = std::fs::read_dir(&dir).map_err(|e| LearnError::io(&dir, "list", e))?;
        for entry in entries {
            let path = entry.map_err(|e| LearnError::io(&dir, "list", e))?.path();
            if path.is_dir() {
                if path.file_name().is_some_and(|n| n != "__pycache__") {
                    stack.push(path);
                }
            } else if path.extension().is_some_and(|e| e == extension) {
                let rel = path
                    .strip_prefix(workspace)
                    .unwrap_or(&path)
                    .to_string_lossy()
                    .replace('\\', "/");
                out.push((rel, crate::error::read_to_string(&path)?));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The text of the first choice's message.
pub fn reply_text(body: &str) -> Result<String, String> {
    let v: Value = serde_json::from_str(body).map_err(|e| format!("the reply is not JSON: {e}"))?;
    v["choices"][0]["message"]["content"]
        .as_str()
        .map(str::to_string)
        .ok_or_else(|| "the reply has no choices[0].message.content".into())
}

/// The fenced blocks of `text` whose info string is one of `langs`.
fn fenced<'a>(text: &'a str, langs: &[&str]) -> Vec<&'a str> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(start) = rest.find("```") {
        let after = &rest[start + 3..];
        let Some(eol) = after.find('\n') else { break };
        let lang = after[..eol].trim();
        let body = &after[eol + 1..];
        let Some(end) = body
            .find("\n```")
            .map(|e| e + 1)
            .or_else(|| body.starts_with("```").then_some(0))
        else {
            break;
        };
        if langs.contains(&lang) {
            out.push(&body[..end]);
        }
        rest = &body[end + 3..];
    }
    out
}

/// Apply a model's reply to the workspace: a unified diff against `src/`, or a whole
/// `src/lib.rs` (a Python program: a diff against its `.py` files, or a whole `app.py`). Returns
/// a line saying what it did.
pub fn apply_reply(workspace: &Path, reply: &str) -> Result<String, String> {
    let python = is_python(workspace);
    let src_only = |p: &str| {
        if python {
            p.ends_with(".py")
        } else {
            p.starts_with("src/") && p.ends_with(".rs")
        }
    };
    let diffs = fenced(reply, &["diff", "patch"]);
    let bare = reply.contains("\n+++ ") || reply.starts_with("--- ");
    let diff = match (diffs.first(), bare) {
        (Some(d), _) => Some(d.to_string()),
        (None, true) => Some(reply.to_string()),
        (None, false) => None,
    };
    if let Some(diff) = diff {
        let written = crate::patch::apply(workspace, &diff, src_only)?;
        return Ok(format!(
            "applied a diff to {}",
            written
                .iter()
                .map(|p| p.strip_prefix(workspace).unwrap_or(p).display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if python {
        if let Some(file) = fenced(reply, &["python", "py"]).first() {
            if !file.contains("export") {
                return Err(
                    "the ```python block is not a whole program (no @export or exports)".into(),
                );
            }
            let path = workspace.join("app.py");
            std::fs::write(&path, file).map_err(|e| format!("cannot write app.py: {e}"))?;
            return Ok("replaced app.py".into());
        }
        return Err("the reply holds neither a unified diff nor a whole app.py".into());
    }
    if let Some(file) = fenced(reply, &["rust", "rs"]).first() {
        if !file.contains("export_program!") {
            return Err("the ```rust block is not a whole program (no export_program!)".into());
        }
        let path = workspace.join("src/lib.rs");
        std::fs::write(&path, file).map_err(|e| format!("cannot write src/lib.rs: {e}"))?;
        return Ok("replaced src/lib.rs".into());
    }
    Err("the reply holds neither a unified diff nor a whole src/lib.rs".into())
}

/// One round's turn of the chat agent.
pub(crate) fn edit(
    config: &ChatConfig,
    workspace: &Path,
    timeout: Duration,
    log_dir: &Path,
) -> Result<AgentRun, LearnError> {
    let started = Instant::now();
    let log = log_dir.join("agent.log");
    let prompt = crate::error::read_to_string(&workspace.join(crate::workspace::PROMPT_FILE))?;
    let language = if is_python(workspace) {
        Language::Python
    } else {
        Language::Rust
    };
    let body = request_body(config, language, &prompt, &sources(workspace, language)?);
    let url = format!("{}/chat/completions", config.base_url.trim_end_matches('/'));
    let mut text = format!("POST {url} (model {})\n", config.model);
    // A CA file that cannot be read fails the turn, saying why, before anything is sent.
    let outcome = match config
        .ca_file
        .as_deref()
        .map(hymes_loop::https::load_roots)
        .transpose()
    {
        Err(e) => AgentOutcome::Failed {
            reason: e.to_string(),
        },
        Ok(roots) => ask(
            config,
            &url,
            &body,
            roots.as_deref(),
            timeout,
            workspace,
            &mut text,
        ),
    };
    if let AgentOutcome::Failed { reason } = &outcome {
        text.push_str(&format!("failed: {reason}\n"));
    }
    crate::error::write(&log, &text)?;
    Ok(AgentRun {
        outcome,
        seconds: started.elapsed().as_secs_f64(),
        log,
        tail: tail(&text, 2000),
    })
}

/// The one chat request of a turn, its reply applied to `workspace`; what it said goes to `text`.
fn ask(
    config: &ChatConfig,
    url: &str,
    body: &serde_json::Value,
    roots: Option<&[ureq::tls::Certificate<'static>]>,
    timeout: Duration,
    workspace: &Path,
    text: &mut String,
) -> AgentOutcome {
    let agent = hymes_loop::https::agent(timeout, roots);
    let mut request = agent.post(url).header("content-type", "application/json");
    if let Some(key) = &config.api_key {
        request = request.header("authorization", &format!("Bearer {key}"));
    }
    match request.send(body.to_string().as_bytes()) {
        Ok(mut response) => {
            let status = response.status().as_u16();
            let read = response
                .body_mut()
                .with_config()
                .limit(config.max_reply_bytes)
                .read_to_string();
            match (status, read) {
                (200..=299, Ok(body)) => match reply_text(&body) {
                    Ok(reply) => {
                        text.push_str(&format!("reply:\n{reply}\n"));
                        match apply_reply(workspace, &reply) {
                            Ok(done) => {
                                text.push_str(&format!("{done}\n"));
                                AgentOutcome::Exited { code: Some(0) }
                            }
                            Err(reason) => AgentOutcome::Failed { reason },
                        }
                    }
                    Err(reason) => AgentOutcome::Failed { reason },
                },
                (_, Ok(body)) => AgentOutcome::Failed {
                    reason: format!("the server answered {status}: {}", tail(&body, 300)),
                },
                (_, Err(e)) => AgentOutcome::Failed {
                    reason: format!("the reply ({status}) is unreadable: {e}"),
                },
            }
        }
        Err(ureq::Error::Timeout(_)) => AgentOutcome::TimedOut {
            after_s: timeout.as_secs_f64(),
        },
        Err(e) => AgentOutcome::Failed {
            reason: format!("cannot reach {url}: {e}"),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A TLS chat server (the test CA's certificate) answering one request with `content` as
    /// the model's message; whether a request arrived.
    fn tls_chat(content: &str) -> (String, std::sync::mpsc::Receiver<bool>) {
        use std::io::{BufRead, Read, Write};
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let url = format!("https://{}/v1", listener.local_addr().unwrap());
        let body = serde_json::json!({"choices": [{"message": {"content": content}}]}).to_string();
        let (seen, arrived) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let Ok((stream, _)) = listener.accept() else {
                return;
            };
            stream
                .set_read_timeout(Some(Duration::from_secs(5)))
                .unwrap();
            let mut reader = std::io::BufReader::new(hymes_tests::tls::accept(stream));
            let mut length = 0;
            loop {
                let mut line = String::new();
                match reader.read_line(&mut line) {
                    Ok(n) if n > 0 && line != "\r\n" => {
                        if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
                            length = v.trim().parse().unwrap_or(0);
                        }
                    }
                    Ok(n) if n > 0 => break,
                    _ => {
                        let _ = seen.send(false);
                        return;
                    }
                }
            }
            let mut request = vec![0; length];
            let _ = reader.read_exact(&mut request);
            let _ = seen.send(true);
            let mut stream = reader.into_inner();
            let _ = write!(
                stream,
                "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
                body.len()
            );
            stream.conn.send_close_notify();
            let _ = stream.flush();
        });
        (url, arrived)
    }

    fn chat_workspace(name: &str) -> std::path::PathBuf {
        let dir =
            std::env::temp_dir().join(format!("hymes-chat-tls-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("src")).unwrap();
        std::fs::write(dir.join("src/lib.rs"), "fn a() {}\n").unwrap();
        std::fs::write(dir.join(crate::workspace::PROMPT_FILE), "fix it").unwrap();
        dir
    }

    #[test]
    fn the_chat_agent_speaks_https_trusting_the_ca_it_names() {
        let (url, arrived) = tls_chat("```rust\nfn b() {}\nexport_program!(P);\n```");
        let dir = chat_workspace("trusted");
        let config = ChatConfig {
            base_url: url,
            ca_file: Some(hymes_tests::tls::ca_file()),
            ..ChatConfig::default()
        };
        let run = edit(&config, &dir, Duration::from_secs(20), &dir).unwrap();
        assert!(
            matches!(run.outcome, AgentOutcome::Exited { code: Some(0) }),
            "{:?}",
            run.outcome
        );
        assert!(arrived.recv().unwrap());
        assert_eq!(
            std::fs::read_to_string(dir.join("src/lib.rs")).unwrap(),
            "fn b() {}\nexport_program!(P);\n"
        );
        // Without the CA, Mozilla's roots do not vouch for the server: nothing is sent.
        let (url, arrived) = tls_chat("```rust\nfn c() {}\nexport_program!(P);\n```");
        let config = ChatConfig {
            base_url: url,
            ..ChatConfig::default()
        };
        let run = edit(&config, &dir, Duration::from_secs(20), &dir).unwrap();
        let AgentOutcome::Failed { reason } = &run.outcome else {
            panic!("an untrusted server was asked: {:?}", run.outcome);
        };
        assert!(reason.contains("cannot reach"), "{reason}");
        assert!(!arrived.recv().unwrap(), "the request was not sent");
        assert_eq!(
            std::fs::read_to_string(dir.join("src/lib.rs")).unwrap(),
            "fn b() {}\nexport_program!(P);\n"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn debug_never_shows_the_key() {
        let c = ChatConfig {
            api_key: Some("sk-secret".into()),
            ..ChatConfig::default()
        };
        assert!(!format!("{c:?}").contains("sk-secret"));
        assert!(
            !request_body(&c, Language::Rust, "p", &[])
                .to_string()
                .contains("sk-secret")
        );
    }

    #[test]
    fn replies_are_a_diff_or_a_whole_file_or_refused() {
        let dir = std::env::temp_dir().join(format!("hymes-learn-chat-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("src")).unwrap();
        std::fs::write(dir.join("src/lib.rs"), "fn a() {}\nexport_program!(P);\n").unwrap();
        let diff = "Here you go:\n```diff\n--- a/src/lib.rs\n+++ b/src/lib.rs\n@@ -1 +1 @@\n-fn a() {}\n+fn b() {}\n```\n";
        assert_eq!(
            apply_reply(&dir, diff).unwrap(),
            "applied a diff to src/lib.rs"
        );
        assert!(
            std::fs::read_to_string(dir.join("src/lib.rs"))
                .unwrap()
                .starts_with("fn b")
        );
        let whole = "```rust\nfn c() {}\nexport_program!(P);\n```";
        assert_eq!(apply_reply(&dir, whole).unwrap(), "replaced src/lib.rs");
        assert_eq!(
            std::fs::read_to_string(dir.join("src/lib.rs")).unwrap(),
            "fn c() {}\nexport_program!(P);\n"
        );
        for (reply, why) in [
            ("I think it is fine.", "neither a unified diff"),
            ("```rust\nfn half() {}\n```", "not a whole program"),
            (
                "```diff\n--- /dev/null\n+++ b/build.rs\n@@ -0,0 +1 @@\n+fn main() {}\n```",
                "may not write",
            ),
        ] {
            let e = apply_reply(&dir, reply).unwrap_err();
            assert!(e.contains(why), "{reply:?}: {e}");
        }
        assert!(!dir.join("build.rs").exists());
        assert!(reply_text("{}").unwrap_err().contains("choices"));
        assert!(reply_text("nope").unwrap_err().contains("not JSON"));
    }

    #[test]
    fn a_python_programs_replies_edit_its_python_files() {
        let dir = std::env::temp_dir().join(format!("hymes-learn-chat-py-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("__pycache__")).unwrap();
        std::fs::write(
            dir.join("app.py"),
            "A = 1\n@export\nclass P(Program):\n    pass\n",
        )
        .unwrap();
        std::fs::write(dir.join("helpers.py"), "B = 2\n").unwrap();
        std::fs::write(dir.join("__pycache__/app.cpython.pyc"), "x").unwrap();
        let sent = sources(&dir, Language::Python).unwrap();
        let names: Vec<&str> = sent.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["app.py", "helpers.py"]);
        let body = request_body(&ChatConfig::default(), Language::Python, "p", &sent).to_string();
        assert!(
            body.contains("```python") && body.contains("Python program"),
            "{body}"
        );
        let diff =
            "```diff\n--- a/helpers.py\n+++ b/helpers.py\n@@ -1 +1 @@\n-B = 2\n+B = 3\n```\n";
        assert_eq!(
            apply_reply(&dir, diff).unwrap(),
            "applied a diff to helpers.py"
        );
        assert_eq!(
            std::fs::read_to_string(dir.join("helpers.py")).unwrap(),
            "B = 3\n"
        );
        let whole = "```python\nA = 2\n@export\nclass P(Program):\n    pass\n```";
        assert_eq!(apply_reply(&dir, whole).unwrap(), "replaced app.py");
        assert!(
            std::fs::read_to_string(dir.join("app.py"))
                .unwrap()
                .starts_with("A = 2")
        );
        for (reply, why) in [
            ("```python\nA = 3\n```", "not a whole program"),
            (
                "```rust\nfn main() {}\n```",
                "neither a unified diff nor a whole app.py",
            ),
            (
                "```diff\n--- /dev/null\n+++ b/pyproject.toml\n@@ -0,0 +1 @@\n+[x]\n```",
                "may not write",
            ),
        ] {
            let e = apply_reply(&dir, reply).unwrap_err();
            assert!(e.contains(why), "{reply:?}: {e}");
        }
        assert!(!dir.join("pyproject.toml").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
