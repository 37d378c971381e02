//! Demonstrations on disk: one JSON-lines file per episode, streamable line by line.
//!
//! ```text
//! {"format":"hymes-arena-demo","version":2,"task":"count-sauce-cookies-drainer","category":"counting",
//!  "seed":1000000,"instruction":"...","control_hz":30.0,"obs_dim":128,"action_dim":6,
//!  "obs_layout":[["joints_rad",0,5],...],"stages":["pick tomato sauce",...]}      <- header, line 1
//! {"t":0,"obs":[...128 f32...],"action":[...6 f64...],"stage":0}               <- one line per step
//! ...
//! {"end":{"steps":252,"csr":1.0,"tsr":1.0}}                                      <- last line
//! ```
//!
//! `obs` is the policy observation before the step (layout in the header, see
//! [`POLICY_OBS_LAYOUT`]), `action` the joint-position command then sent (five joints then the jaw,
//! radians), `stage` the index of the stage active at that moment (the sub-instruction a program
//! would give; it equals the number of stages once all are done). The observation holds no
//! instruction (version 1 held a 16-number hash embedding of it): a trainer conditions on the
//! header's `instruction` or on the active stage's name, `header.stages[stage]`, as text.
//! A file without its end line was cut short and reads as an error.
//!
//! Demonstrations come from the experts on [`Task::demo_variant`] configurations and seeds from
//! [`DEMO_SEED_BASE`] on, never the evaluation's seeds or its memory configurations.

use std::{
    fs::File,
    io::{BufRead, BufReader, BufWriter, Write},
    path::{Path, PathBuf},
};

use hymes_env::PhysicsVariation;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::{
    arena::{Arena, CONTROL_HZ},
    expert::Expert,
    observation::{POLICY_OBS_DIM, POLICY_OBS_LAYOUT},
    physics::Physics,
    tasks::Task,
};

pub const DEMO_FORMAT: &str = "hymes-arena-demo";
pub const DEMO_VERSION: u32 = 2;
/// Demonstration seeds start here; evaluation uses 0..episodes.
pub const DEMO_SEED_BASE: u64 = 1_000_000;

/// Line 1 of a demo file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoHeader {
    pub format: String,
    pub version: u32,
    pub task: String,
    pub category: String,
    pub seed: u64,
    pub instruction: String,
    pub control_hz: f64,
    pub obs_dim: usize,
    pub action_dim: usize,
    pub obs_layout: Vec<(String, usize, usize)>,
    pub stages: Vec<String>,
}

/// One control step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoStep {
    pub t: u32,
    pub obs: Vec<f32>,
    pub action: Vec<f64>,
    pub stage: usize,
}

/// The last line's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoSummary {
    pub steps: u32,
    pub csr: f64,
    pub tsr: f64,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(untagged)]
enum Line {
    Step(DemoStep),
    End { end: DemoSummary },
}

/// What went wrong reading or writing a demo file.
#[derive(Debug, Error)]
pub enum DemoError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} line {line}: not a demo record: {source}")]
    Json {
        path: PathBuf,
        line: usize,
        source: serde_json::Error,
    },
    #[error("{path}: not a {DEMO_FORMAT} file: {reason}")]
    Header { path: PathBuf, reason: String },
    #[error("{path} line {line}: {field} has {got} values, the header says {expected}")]
    Dims {
        path: PathBuf,
        line: usize,
        field: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("{path} line {line}: step {got} out of order (expected {expected})")]
    Order {
        path: PathBuf,
        line: usize,
        expected: u32,
        got: u32,
    },
    #[error("{path}: ends without its end line (cut short)")]
    Truncated { path: PathBuf },
    #[error("{path} line {line}: data after the end line")]
    Trailing { path: PathBuf, line: usize },
}

impl DemoHeader {
    pub fn for_episode(arena: &Arena) -> Self {
        let task = arena.task();
        Self {
            format: DEMO_FORMAT.into(),
            version: DEMO_VERSION,
            task: task.id.clone(),
            category: task.category.as_str().into(),
            seed: arena.seed(),
            instruction: task.instruction.clone(),
            control_hz: CONTROL_HZ,
            obs_dim: POLICY_OBS_DIM,
            action_dim: 6,
            obs_layout: POLICY_OBS_LAYOUT
                .iter()
                .map(|(n, s, l)| (n.to_string(), *s, *l))
                .collect(),
            stages: arena.stages().iter().map(|s| s.name.clone()).collect(),
        }
    }
}

/// Writes one demo file, line by line.
#[derive(Debug)]
pub struct DemoWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl DemoWriter {
    pub fn create(path: &Path, header: &DemoHeader) -> Result<Self, DemoError> {
        let io = |source| DemoError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::create(path).map_err(io)?;
        let mut w = Self {
            path: path.to_path_buf(),
            out: BufWriter::new(file),
        };
        w.line(header)?;
        Ok(w)
    }

    fn line<T: Serialize>(&mut self, value: &T) -> Result<(), DemoError> {
        let io = |source| DemoError::Io {
            path: self.path.clone(),
            source,
        };
        serde_json::to_writer(&mut self.out, value).map_err(|e| io(e.into()))?;
        self.out.write_all(b"\n").map_err(io)
    }

    pub fn write_step(&mut self, step: &DemoStep) -> Result<(), DemoError> {
        self.line(step)
    }

    /// Write the end line and flush.
    pub fn finish(mut self, summary: &DemoSummary) -> Result<(), DemoError> {
        self.line(&Line::End {
            end: summary.clone(),
        })?;
        self.out.flush().map_err(|source| DemoError::Io {
            path: self.path.clone(),
            source,
        })
    }
}

/// Reads a demo file as a stream of steps; `summary` is set once the end line is read.
#[derive(Debug)]
pub struct DemoReader {
    path: PathBuf,
    lines: std::io::Lines<BufReader<File>>,
    header: DemoHeader,
    line_no: usize,
    next_t: u32,
    summary: Option<DemoSummary>,
}

impl DemoReader {
    pub fn open(path: &Path) -> Result<Self, DemoError> {
        let io = |source| DemoError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut lines = BufReader::new(File::open(path).map_err(io)?).lines();
        let bad = |reason: String| DemoError::Header {
            path: path.to_path_buf(),
            reason,
        };
        let first = lines
            .next()
            .ok_or_else(|| bad("empty file".into()))?
            .map_err(io)?;
        let header: DemoHeader = serde_json::from_str(&first).map_err(|e| bad(e.to_string()))?;
        if header.format != DEMO_FORMAT {
            return Err(bad(format!("format is {:?}", header.format)));
        }
        if header.version != DEMO_VERSION {
            return Err(bad(format!(
                "version {} (this reader reads {DEMO_VERSION})",
                header.version
            )));
        }
        Ok(Self {
            path: path.to_path_buf(),
            lines,
            header,
            line_no: 1,
            next_t: 0,
            summary: None,
        })
    }

    pub fn header(&self) -> &DemoHeader {
        &self.header
    }

    /// The end line, once the stream is read to it.
    pub fn summary(&self) -> Option<&DemoSummary> {
        self.summary.as_ref()
    }

    fn read_step(&mut self, text: &str) -> Result<Option<DemoStep>, DemoError> {
        let path = self.path.clone();
        let line = self.line_no;
        if self.summary.is_some() {
            return Err(DemoError::Trailing { path, line });
        }
        match serde_json::from_str::<Line>(text).map_err(|source| DemoError::Json {
            path: path.clone(),
            line,
            source,
        })? {
            Line::End { end } => {
                self.summary = Some(end);
                Ok(None)
            }
            Line::Step(step) => {
                let dims = |field, expected, got| DemoError::Dims {
                    path: path.clone(),
                    line,
                    field,
                    expected,
                    got,
                };
                if step.obs.len() != self.header.obs_dim {
                    return Err(dims("obs", self.header.obs_dim, step.obs.len()));
                }
                if step.action.len() != self.header.action_dim {
                    return Err(dims("action", self.header.action_dim, step.action.len()));
                }
                if step.t != self.next_t {
                    return Err(DemoError::Order {
                        path,
                        line,
                        expected: self.next_t,
                        got: step.t,
                    });
                }
                self.next_t += 1;
                Ok(Some(step))
            }
        }
    }
}

impl Iterator for DemoReader {
    type Item = Result<DemoStep, DemoError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let text = match self.lines.next() {
                None if self.summary.is_none() => {
                    self.summary = Some(DemoSummary {
                        steps: 0,
                        csr: 0.0,
                        tsr: 0.0,
                    });
                    return Some(Err(DemoError::Truncated {
                        path: self.path.clone(),
                    }));
                }
                None => return None,
                Some(Err(source)) => {
                    return Some(Err(DemoError::Io {
                        path: self.path.clone(),
                        source,
                    }));
                }
                Some(Ok(text)) => text,
            };
            self.line_no += 1;
            if text.trim().is_empty() {
                continue;
            }
            match self.read_step(&text) {
                Ok(Some(step)) => return Some(Ok(step)),
                Ok(None) => continue,
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

/// The file name of a demo episode: `<task id>-<seed>.jsonl`.
pub fn demo_file_name(task: &Task, seed: u64) -> String {
    format!("{}-{seed}.jsonl", task.id)
}

/// Run the expert on `task`'s demo configuration with `seed` under `physics` (nominal, or the
/// episode's varied constants) and write the episode to `path`. Returns the summary (the file is
/// written whatever the outcome; callers keep successes).
pub fn record_demo(
    task: &Task,
    seed: u64,
    physics: PhysicsVariation,
    path: &Path,
) -> Result<DemoSummary, DemoError> {
    record_configuration(&task.demo_variant(), seed, physics, path)
}

/// As [`record_demo`], on `task` exactly as given (not its demo variant): demonstrations of the
/// evaluation configuration itself, e.g. two pours under the instruction that says twice.
pub fn record_configuration(
    task: &Task,
    seed: u64,
    physics: PhysicsVariation,
    path: &Path,
) -> Result<DemoSummary, DemoError> {
    let mut arena = Arena::with_physics(task, seed, Physics::of(physics, task, seed));
    let mut expert = Expert::new(&arena);
    let mut writer = DemoWriter::create(path, &DemoHeader::for_episode(&arena))?;
    while !arena.is_done() && !expert.is_finished() {
        let action = expert.act(&arena);
        let stage = arena.stage_progress().iter().filter(|d| **d).count();
        let step = DemoStep {
            t: arena.step_index(),
            obs: arena.policy_observation().to_vec(),
            action: action.to_vec(),
            stage,
        };
        writer.write_step(&step)?;
        arena.step(&action);
    }
    let summary = DemoSummary {
        steps: arena.step_index(),
        csr: arena.csr(),
        tsr: arena.tsr(),
    };
    writer.finish(&summary)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use std::fs;

    use super::*;

    fn recorded() -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("demo.jsonl");
        let task = Task::by_id("count-sauce-cookies-drainer").expect("registered");
        let summary =
            record_demo(&task, DEMO_SEED_BASE, PhysicsVariation::Varied, &path).expect("records");
        assert_eq!(summary.tsr, 1.0);
        (dir, path)
    }

    #[test]
    fn a_recorded_demo_reads_back_step_by_step() {
        let (_dir, path) = recorded();
        let mut reader = DemoReader::open(&path).expect("opens");
        assert_eq!(reader.header().task, "count-sauce-cookies-drainer");
        assert_eq!(
            reader
                .header()
                .stages
                .iter()
                .filter(|s| s.starts_with("pour"))
                .count(),
            1,
            "demos pour once"
        );
        let steps: Vec<DemoStep> = reader
            .by_ref()
            .collect::<Result<_, _>>()
            .expect("every line reads");
        let summary = reader.summary().expect("end line").clone();
        assert_eq!(steps.len() as u32, summary.steps);
        assert_eq!(steps[0].obs.len(), POLICY_OBS_DIM);
        assert!(steps.windows(2).all(|w| w[0].stage <= w[1].stage));
    }

    #[test]
    fn corrupt_files_give_clear_errors() {
        let (_dir, path) = recorded();
        let text = fs::read_to_string(&path).expect("reads");
        let lines: Vec<&str> = text.lines().collect();
        let write = |name: &str, body: String| {
            let p = path.with_file_name(name);
            fs::write(&p, body).expect("writes");
            p
        };
        let all_errors = |p: &Path| -> Vec<String> {
            match DemoReader::open(p) {
                Err(e) => vec![e.to_string()],
                Ok(r) => r.filter_map(Result::err).map(|e| e.to_string()).collect(),
            }
        };
        let cut = write("cut.jsonl", lines[..lines.len() - 1].join("\n"));
        assert!(
            all_errors(&cut).iter().any(|e| e.contains("cut short")),
            "{:?}",
            all_errors(&cut)
        );
        let garbage = write("garbage.jsonl", format!("{}\n{{\"t\": \"x\"\n", lines[0]));
        assert!(
            all_errors(&garbage)
                .iter()
                .any(|e| e.contains("line 2: not a demo record"))
        );
        let short = lines[1].replacen("\"obs\":[", "\"obs\":[1.0,", 1);
        let dims = write("dims.jsonl", format!("{}\n{short}\n", lines[0]));
        assert!(
            all_errors(&dims)
                .iter()
                .any(|e| e.contains("obs has 129 values")),
            "{:?}",
            all_errors(&dims)
        );
        let header = write("header.jsonl", "{\"format\":\"something else\"}\n".into());
        assert!(all_errors(&header)[0].contains("not a hymes-arena-demo file"));
        let empty = write("empty.jsonl", String::new());
        assert!(all_errors(&empty)[0].contains("empty file"));
    }
}
