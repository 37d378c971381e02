//! One connection's session: its episodes, each with its own program instance, memory, schedule
//! and PACE vote. Runs on the blocking pool (program and policy calls are synchronous).
//!
//! Episodes on one connection: openpi's clients keep one websocket for a whole evaluation and
//! say nothing when an episode ends (`reset()` sends nothing). A session starts a new episode on
//! its first request, when the prompt changes, when the request carries `hymes/reset: true`, and
//! after the episode before it ended (its request budget, `--episode-requests`).

use std::sync::Arc;
use std::time::Instant;

use hymes_env::{Perception as _, SimulatedDetector};
use hymes_loop::record::{EpisodeMeta, EpisodeOutcome, Failure, StepRecord};
use hymes_loop::{ServedEpisode, ServedError, ServedStep, TraceWriter};
use hymes_policy::PolicyObservation;
use hymes_remote::codec::{self, Array};
use rmpv::Value;
use sha2::{Digest, Sha256};

use crate::observation::{self, Request};
use crate::{Engine, POLICY_SERVER, ServeEvent};

/// What a request comes to.
#[derive(Debug)]
pub(crate) enum Outcome {
    /// The reply frame.
    Reply(Vec<u8>),
    /// The episode ended (a text frame); the session goes on, the next request starts another.
    EpisodeEnded(String),
    /// The session ends with this text frame.
    Fatal(String),
}

pub(crate) struct Session {
    pub(crate) id: u64,
    engine: Arc<Engine>,
    episode: Option<ServedEpisode>,
    /// The current episode's tracker: what the program sees of the client's reports.
    tracker: SimulatedDetector,
    /// Episodes started, the current one's number (from 1).
    episodes: u32,
    /// The current episode has ended: the next request starts another.
    ended: bool,
    /// Requests served in the current episode.
    served: u32,
    /// Rows sent in the current episode (what the client has executed when it asks again).
    rows: u32,
    /// Steps recorded and the episode's failure, when the session records a trace.
    trace: Option<Trace>,
}

struct Trace {
    writer: TraceWriter,
    /// Whether an episode is open in the trace.
    open: bool,
    steps: u32,
    failure: Option<Failure>,
}

impl Session {
    pub(crate) fn new(id: u64, engine: Arc<Engine>) -> Session {
        let trace = engine.record.as_ref().and_then(|dir| {
            let path = dir.join(format!("session-{id}.mcap"));
            match TraceWriter::create(&path, &engine.run_meta) {
                Ok(writer) => Some(Trace {
                    writer,
                    open: false,
                    steps: 0,
                    failure: None,
                }),
                Err(e) => {
                    tracing::error!(session = id, "cannot record {}: {e}", path.display());
                    None
                }
            }
        });
        Session {
            id,
            tracker: SimulatedDetector::new(engine.detector, 0),
            engine,
            episode: None,
            episodes: 0,
            ended: false,
            served: 0,
            rows: 0,
            trace,
        }
    }

    /// One request frame.
    pub(crate) fn handle(&mut self, bytes: &[u8]) -> Outcome {
        let started = Instant::now();
        let engine = Arc::clone(&self.engine);
        let mut request = match observation::read(
            bytes,
            &engine.space,
            &engine.spec.needs,
            &*engine.perception,
        ) {
            Ok(r) => r,
            Err(e) => {
                self.end_episode("bad request");
                return Outcome::Fatal(format!("hymes: bad request: {e}"));
            }
        };
        if request.prompt.len() > engine.max_prompt_bytes {
            self.end_episode("bad request");
            return Outcome::Fatal(format!(
                "hymes: bad request: `prompt`: {} bytes, more than the {} allowed \
                 (--max-prompt-bytes)",
                request.prompt.len(),
                engine.max_prompt_bytes
            ));
        }
        let new_episode = match &self.episode {
            None => true,
            Some(e) => self.ended || request.reset || e.instruction() != request.prompt,
        };
        if new_episode {
            self.end_episode(if self.ended { "ended" } else { "new episode" });
            self.begin_episode();
        } else if let Some(n) = engine.episode_requests
            && self.served >= n
        {
            self.end_episode("request budget");
            self.ended = true;
            return Outcome::EpisodeEnded(format!(
                "hymes: episode ended: {n} requests served (--episode-requests); the next request starts a new episode"
            ));
        }
        request.observation.step = self.rows;
        request.observation.time_s = f64::from(self.rows) / engine.space.control_hz();
        let percept = self.tracker.perceive(self.rows, &request.view);
        request.observation.keypoints = percept
            .keypoints
            .iter()
            .map(hymes_loop::convert::keypoint)
            .collect();
        if new_episode && let Err(e) = self.start_episode(&request) {
            return Outcome::Fatal(format!("hymes: session {} ended: {e}", self.id));
        }
        let Some(episode) = self.episode.as_mut() else {
            return Outcome::Fatal("hymes: internal error: no episode".into());
        };
        let instruction = episode.policy_instruction().to_string();
        let shown = PolicyObservation {
            vector: &request.vector,
            state: &request.state,
            frames: &request.frames,
            instruction: &instruction,
        };
        let stepped = engine.pool.with(|policy| {
            episode.step(
                request.observation.clone(),
                shown,
                policy,
                &request.adapter,
                &engine.envelope,
                &request.hold,
            )
        });
        match stepped {
            Ok((step, closed)) => {
                if let Some(record) = closed {
                    self.record(&record);
                }
                self.served += 1;
                self.rows += step.rows as u32;
                let reply = self.reply(&step, started);
                self.emit(&request, &step);
                Outcome::Reply(reply)
            }
            Err(e) => {
                let kind = match &e {
                    ServedError::Program { kind, .. } => kind.clone(),
                    ServedError::Ground(_) => "ground".into(),
                    ServedError::Policy(_) => "policy".into(),
                    ServedError::PolicyServer(_) => "policy-server".into(),
                };
                if let Some(t) = self.trace.as_mut() {
                    t.failure = Some(Failure {
                        control_step: self.served,
                        kind,
                        message: e.to_string(),
                    });
                }
                if let ServedError::PolicyServer(why) = &e {
                    // The server behind the policy failed, not this session: the episode ends,
                    // the session goes on, and its next request is a new episode (the remote
                    // policy reconnects on its next call).
                    self.end_episode("policy-server");
                    self.ended = true;
                    return Outcome::EpisodeEnded(format!(
                        "{POLICY_SERVER}{}: {why}; episode {} of session {} ended and this request's observation got no actions (hold the arm); the session stays open: the next request starts a new episode, served once the policy server is back",
                        engine.policy, self.episodes, self.id
                    ));
                }
                self.end_episode("failure");
                Outcome::Fatal(format!("hymes: session {} ended: {e}", self.id))
            }
        }
    }

    /// A new episode's counters and tracker (nothing reported yet exists for it).
    fn begin_episode(&mut self) {
        self.episodes += 1;
        self.ended = false;
        self.served = 0;
        self.rows = 0;
        let seed = episode_seed(self.engine.seed, self.id, self.episodes);
        self.tracker = SimulatedDetector::new(self.engine.detector, seed ^ TRACKER_STREAM);
    }

    /// The episode's program instance, started on the first request's observation.
    fn start_episode(&mut self, request: &Request) -> Result<(), ServedError> {
        let instance = self.engine.program.as_ref().map(|p| {
            p.lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .instance()
        });
        let seed = episode_seed(self.engine.seed, self.id, self.episodes);
        let episode = ServedEpisode::start(
            instance,
            &request.prompt,
            request.observation.clone(),
            &self.engine.spec,
            seed,
            self.engine.served.clone(),
        )?;
        if let Some(t) = self.trace.as_mut() {
            let meta = EpisodeMeta {
                index: self.episodes - 1,
                task: "served".into(),
                category: "served".into(),
                instruction: request.prompt.clone(),
                seed,
                mode: self.engine.mode(),
                stages: Vec::new(),
                first_observation: episode.first_observation().clone(),
                initial_memory: Some(Arc::clone(episode.initial_memory())),
            };
            match t.writer.begin_episode(&meta) {
                Ok(()) => {
                    t.open = true;
                    t.steps = 0;
                    t.failure = None;
                }
                Err(e) => tracing::error!(session = self.id, "trace: {e}"),
            }
        }
        self.episode = Some(episode);
        Ok(())
    }

    fn record(&mut self, record: &StepRecord) {
        if let Some(t) = self.trace.as_mut()
            && t.open
        {
            if let Err(e) = t.writer.step(record) {
                tracing::error!(session = self.id, "trace: {e}");
            }
            t.steps += 1;
        }
    }

    /// Ends the current episode. Its trace holds every step the next request closed; the last
    /// chunk sent, whose state never came back (no verify, no update), is not a step of it.
    pub(crate) fn end_episode(&mut self, why: &str) {
        let Some(episode) = self.episode.take() else {
            return;
        };
        let Some(t) = self.trace.as_mut().filter(|t| t.open) else {
            return;
        };
        t.open = false;
        let outcome = EpisodeOutcome {
            index: self.episodes.saturating_sub(1),
            task: "served".into(),
            category: "served".into(),
            seed: episode_seed(self.engine.seed, self.id, self.episodes),
            mode: self.engine.mode(),
            // A served episode has no scorer: nothing here says whether the task succeeded.
            csr: 0.0,
            tsr: 0.0,
            stages: Vec::new(),
            memory_stage: None,
            control_steps: t.steps,
            arena_steps: self.rows,
            ended: why.into(),
            failure: t.failure.take(),
            transitions: episode.transitions().to_vec(),
            fuel_peak: 0,
            episode_fuel: episode.episode_fuel(),
            memory_peak: 0,
            held_chunks: 0,
            clamped_chunks: 0,
            digest: String::new(),
        };
        if let Err(e) = t.writer.end_episode(&outcome) {
            tracing::error!(session = self.id, "trace: {e}");
        }
    }

    /// The session is over: the episode ends and the trace is finished.
    pub(crate) fn close(mut self, why: &str) {
        self.end_episode(why);
        if let Some(t) = self.trace.take()
            && let Err(e) = t.writer.finish()
        {
            tracing::error!(session = self.id, "trace: {e}");
        }
    }

    fn reply(&self, step: &ServedStep, started: Instant) -> Vec<u8> {
        let dim = self.engine.space.action_dim();
        let actions: Vec<f32> = step.actions.iter().map(|v| *v as f32).collect();
        let memory = &step.memory;
        let stage = memory.plan.get(memory.active as usize);
        let counters = Value::Map(
            memory
                .counters
                .iter()
                .map(|c| (Value::from(c.name.as_str()), Value::from(c.value)))
                .collect(),
        );
        let hymes = codec::message(vec![
            ("session", Value::from(self.id)),
            ("mode", Value::from(self.engine.mode().as_str())),
            ("episode", Value::from(self.episodes)),
            ("request", Value::from(self.served)),
            ("stage", Value::from(memory.active)),
            (
                "stage_name",
                stage.map_or(Value::Nil, |s| Value::from(s.name.as_str())),
            ),
            ("plan_done", Value::from(step.plan_done)),
            ("event", Value::from(step.event)),
            ("lambda", step.lambda.map_or(Value::Nil, Value::from)),
            ("counters", counters),
        ]);
        let timing = codec::message(vec![(
            "infer_ms",
            Value::from(started.elapsed().as_secs_f64() * 1e3),
        )]);
        codec::to_bytes(&codec::message(vec![
            (
                "actions",
                Array::f32(vec![step.rows, dim], &actions).to_value(),
            ),
            ("server_timing", timing),
            ("hymes", hymes),
        ]))
    }

    fn emit(&self, request: &Request, step: &ServedStep) {
        let Some(events) = &self.engine.events else {
            return;
        };
        let memory = &step.memory;
        let event = ServeEvent::Request {
            session: self.id,
            episode: self.episodes,
            request: self.served,
            prompt: request.prompt.clone(),
            schema: request.schema.clone(),
            state: request.state.clone(),
            ee_position: [
                request.observation.proprio.ee_position.x,
                request.observation.proprio.ee_position.y,
                request.observation.proprio.ee_position.z,
            ],
            stage: memory.active,
            plan_done: step.plan_done,
            steered: step.lambda.is_some(),
            keypoints: request.observation.keypoints.clone(),
            lambda: step.lambda,
            baseline: self.engine.program.is_none(),
            memory: Arc::clone(memory),
            actions: step.actions.clone(),
        };
        if let Ok(tx) = events.lock() {
            let _ = tx.send(event);
        }
    }
}

/// Sets the tracker's error stream apart from the episode's noise stream (same episode seed).
const TRACKER_STREAM: u64 = 0x6b65_7970_6f69_6e74;

/// The noise seed of a session's episode.
fn episode_seed(base: u64, session: u64, episode: u32) -> u64 {
    let mut h = Sha256::new();
    h.update(base.to_le_bytes());
    h.update(session.to_le_bytes());
    h.update(episode.to_le_bytes());
    let d = h.finalize();
    u64::from_le_bytes([d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]])
}
