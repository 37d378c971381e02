//! The loop: Edit(P, traces, verdicts), round by round.
//!
//! ```text
//! round 0   copy the crate -> build -> pack (no parent) -> run on development seeds, traced
//! round r   workspace (copy of the current crate, PROMPT.md, DIGEST.md, SDK.md)
//!           -> agent (time-bounded, no inherited secrets) -> build (time-bounded)
//!           -> hymes-eval's validation on the same development seeds, the current program as
//!              the reference (load, limits, determinism, scores, reference with the margin as
//!              its minimum gain)
//!           -> keep if the report passes: pack with lineage
//! end       held-out run of the first and the last kept program on evaluation seeds
//! ```
//!
//! A candidate that does not build is rejected, and the end of its build's output (the
//! compiler's errors, bounded) goes into the next round's digest, so the agent sees why.
//!
//! The current program's rollouts the agent reads are the run that validated it (its trace is
//! kept in its round's folder): the loop is deterministic (the determinism check holds every
//! kept program to it), so running it again on the same seeds would repeat them step for step.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use hymes_artifact::{BuildInfo, Digest, Edit, Manifest};

use crate::LearnError;
use crate::agent::Agent;
use crate::report::Report;
use crate::state::{Fingerprint, Heldout, Kept, Round, STATE_FORMAT, State};
use crate::validation::{Evaluation, Plan, Reference, Validator};
use crate::workspace;

/// First development seed (EVALUATION.md rule 4); evaluation seeds are below it.
pub const FIRST_DEVELOPMENT_SEED: u64 = 10_000;

/// What `hymes learn` was asked.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The program crate to start from.
    pub program: PathBuf,
    /// The output folder (state, rounds, artifacts, report).
    pub out: PathBuf,
    pub rounds: u32,
    /// Development seeds `seed..seed + episodes` of every task, for the rollouts and validation.
    pub seed: u64,
    pub episodes: u32,
    /// Evaluation seeds `eval_seed..eval_seed + eval_episodes`, for the held-out run only.
    pub eval_seed: u64,
    pub eval_episodes: u32,
    /// How much higher a candidate's TSR must be than the current program's, 0..1.
    pub margin: f64,
    pub agent_timeout: Duration,
    pub build_timeout: Duration,
    /// `policy` or `expert`, for the state's fingerprint.
    pub actor: String,
    /// Cargo's target folder for every build (default: `target/` in the output folder).
    pub target_dir: Option<PathBuf>,
}

impl Settings {
    /// Refuse settings that would break the rules of an honest comparison or cannot run.
    pub fn check(&self) -> Result<(), LearnError> {
        let bad = |flag, reason: String| Err(LearnError::Setting { flag, reason });
        if self.seed < FIRST_DEVELOPMENT_SEED {
            return bad(
                "--seed",
                format!(
                    "{}: learning runs on development seeds, {FIRST_DEVELOPMENT_SEED} and up \
                     (EVALUATION.md rule 4)",
                    self.seed
                ),
            );
        }
        if self.eval_seed + u64::from(self.eval_episodes) > FIRST_DEVELOPMENT_SEED {
            return bad(
                "--eval-seed",
                format!(
                    "{}..{}: evaluation seeds are below {FIRST_DEVELOPMENT_SEED}",
                    self.eval_seed,
                    self.eval_seed + u64::from(self.eval_episodes)
                ),
            );
        }
        if self.episodes == 0 {
            return bad("--episodes", "at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.margin) {
            return bad(
                "--margin",
                format!("{}: a TSR difference, 0..1", self.margin),
            );
        }
        Ok(())
    }
}

/// Builds a program crate into a component.
pub trait Builder {
    /// Build `crate_dir` with `target_dir` as cargo's target folder within `timeout`; the
    /// component's path, or why it did not build.
    fn build(
        &self,
        crate_dir: &Path,
        target_dir: &Path,
        timeout: Duration,
    ) -> Result<PathBuf, String>;
}

/// Build the program crate `crate_dir` in `target` and copy its component to `component`:
/// `Ok(Err(why))` when it does not build. Holds an exclusive lock on the target folder from the
/// build until the copy is made: every workspace's program crate has the same name, so cargo
/// writes each run's component to the same path there, and two runs sharing the folder would
/// otherwise copy each other's candidates.
fn build_locked(
    builder: &dyn Builder,
    crate_dir: &Path,
    target: &Path,
    timeout: Duration,
    component: &Path,
) -> Result<Result<(), String>, LearnError> {
    std::fs::create_dir_all(target).map_err(|e| LearnError::io(target, "create", e))?;
    let lock_path = target.join(".hymes-learn.lock");
    let lock = std::fs::File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock_path)
        .map_err(|e| LearnError::io(&lock_path, "open", e))?;
    lock.lock()
        .map_err(|e| LearnError::io(&lock_path, "lock", e))?;
    let built = match builder.build(crate_dir, target, timeout) {
        Ok(built) => built,
        Err(why) => return Ok(Err(why)),
    };
    std::fs::copy(&built, component).map_err(|e| LearnError::io(&built, "copy", e))?;
    drop(lock);
    Ok(Ok(()))
}

/// A path under `out`, as the state file records it.
fn rel(out: &Path, p: &Path) -> String {
    p.strip_prefix(out)
        .unwrap_or(p)
        .to_string_lossy()
        .into_owned()
}

fn round_dir(out: &Path, round: u32) -> PathBuf {
    out.join(format!("round-{round:03}"))
}

/// The program's name and version: a crate's `[package]` name and version, from its (standalone)
/// manifest; a Python program's `[project]` in its pyproject.toml, else `fallback` and 0.1.0.
fn package(dir: &Path, fallback: &str) -> Result<(String, semver::Version), LearnError> {
    if workspace::language(dir)? == workspace::Language::Python {
        let path = dir.join("pyproject.toml");
        let project = match std::fs::read_to_string(&path) {
            Ok(text) => text
                .parse::<toml::Table>()
                .map_err(|e| LearnError::Manifest {
                    path: path.clone(),
                    reason: e.message().to_string(),
                })?
                .get("project")
                .cloned(),
            Err(_) => None,
        };
        let name = project
            .as_ref()
            .and_then(|p| p.get("name"))
            .and_then(|v| v.as_str())
            .unwrap_or(fallback)
            .to_string();
        let version = project
            .as_ref()
            .and_then(|p| p.get("version"))
            .and_then(|v| v.as_str())
            .and_then(|v| semver::Version::parse(v).ok())
            .unwrap_or(semver::Version::new(0, 1, 0));
        return Ok((name, version));
    }
    let path = dir.join("Cargo.toml");
    let t: toml::Table =
        crate::error::read_to_string(&path)?
            .parse()
            .map_err(|e: toml::de::Error| LearnError::Manifest {
                path: path.clone(),
                reason: e.message().to_string(),
            })?;
    let p = t.get("package");
    let name = p.and_then(|p| p.get("name")).and_then(|v| v.as_str());
    let version = p
        .and_then(|p| p.get("version"))
        .and_then(|v| v.as_str())
        .and_then(|v| semver::Version::parse(v).ok());
    match (name, version) {
        (Some(n), Some(v)) => Ok((n.to_string(), v)),
        _ => Err(LearnError::Manifest {
            path,
            reason: "no [package] name and semver version".into(),
        }),
    }
}

/// Pack `component` with `lineage` and `parent`, write it to `to`; its digest. `name`: the
/// program's name when its sources do not say one (a Python program without a pyproject.toml).
#[allow(clippy::too_many_arguments)]
fn pack(
    component: &Path,
    source: &Path,
    name: &str,
    tasks: Vec<String>,
    round: u32,
    parent: Option<(&str, &[Edit])>,
    to: &Path,
) -> Result<String, LearnError> {
    let lineage = parent.map_or(&[][..], |(_, l)| l);
    let (name, mut version) = package(source, name)?;
    version.patch += u64::from(round);
    let bytes = std::fs::read(component).map_err(|e| LearnError::io(component, "read", e))?;
    let parent = parent
        .map(|(p, _)| {
            p.parse::<Digest>()
                .map_err(|e| LearnError::Evaluation(format!("parent digest {p}: {e}")))
        })
        .transpose()?;
    // The manifest names the interface the component exports (read as pack loads it). It passed
    // the validation's bounded compile (its code is in the user's cache, when that is on), so
    // loading it here is safe.
    let manifest = |interface| Manifest {
        name,
        version,
        interface,
        tasks,
        build: BuildInfo {
            toolchain: None,
            source: Some(format!("hymes learn, round {round}")),
            command: Some("hymes build <round folder>/workspace".into()),
        },
        parent,
        lineage: lineage.to_vec(),
    };
    let (artifact, _) = hymes_artifact::pack_as_exported(&bytes, manifest)?;
    crate::error::write(to, &artifact)?;
    Ok(Digest::of_artifact(&artifact)?.to_string())
}

/// Everything the loop drives.
pub struct Learner<'a> {
    pub settings: Settings,
    pub agent: &'a Agent,
    pub builder: &'a dyn Builder,
    /// Validates every program (hymes-eval).
    pub validator: &'a Validator,
    /// Called with a line at each step of long work.
    pub progress: &'a dyn Fn(&str),
}

impl std::fmt::Debug for Learner<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Learner")
            .field("settings", &self.settings)
            .field("agent", self.agent)
            .finish_non_exhaustive()
    }
}

impl Learner<'_> {
    fn fingerprint(&self) -> Result<Fingerprint, LearnError> {
        let program = self
            .settings
            .program
            .canonicalize()
            .map_err(|e| LearnError::io(&self.settings.program, "resolve", e))?;
        Ok(Fingerprint {
            program: program.to_string_lossy().into_owned(),
            tasks: self.validator.tasks(),
            seed: self.settings.seed,
            episodes: self.settings.episodes,
            actor: self.settings.actor.clone(),
            agent: self.agent.describe(),
            margin: self.settings.margin,
        })
    }

    fn plan(&self, record: Option<PathBuf>) -> Plan {
        Plan {
            seed: self.settings.seed,
            episodes: self.settings.episodes,
            record,
        }
    }

    /// Absolute: cargo runs in each workspace.
    fn target(&self) -> PathBuf {
        let dir = self
            .settings
            .target_dir
            .clone()
            .unwrap_or_else(|| self.settings.out.join("target"));
        std::path::absolute(&dir).unwrap_or(dir)
    }

    /// The starting program's folder name (a Python program's name when nothing says another).
    fn program_name(&self) -> String {
        std::path::absolute(&self.settings.program)
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "program".into())
    }

    /// Build `crate_dir` and copy its component to `component` ([`build_locked`]).
    fn build_into(
        &self,
        crate_dir: &Path,
        component: &Path,
    ) -> Result<Result<(), String>, LearnError> {
        build_locked(
            self.builder,
            crate_dir,
            &self.target(),
            self.settings.build_timeout,
            component,
        )
    }

    /// Run the loop; resumes from the state in the output folder when there is one.
    pub fn run(&self) -> Result<Report, LearnError> {
        self.settings.check()?;
        let out = &self.settings.out;
        std::fs::create_dir_all(out).map_err(|e| LearnError::io(out, "create", e))?;
        let out = out
            .canonicalize()
            .map_err(|e| LearnError::io(out, "resolve", e))?;
        let fingerprint = self.fingerprint()?;
        let mut state = match State::load(&out)? {
            Some(s) => {
                if let Some(field) = s.fingerprint.difference(&fingerprint) {
                    return Err(LearnError::State {
                        path: out.join(crate::state::STATE_FILE),
                        reason: format!(
                            "holds a learn run whose {field} differs from this one's: use another \
                             --out, or the same settings to go on"
                        ),
                    });
                }
                (self.progress)(&format!(
                    "resuming {}: {} round(s) finished, current TSR {:.3}",
                    out.display(),
                    s.finished(),
                    s.current.evaluation.overall().tsr
                ));
                s
            }
            None => self.start(&out, fingerprint)?,
        };
        for round in state.finished() + 1..=self.settings.rounds {
            let (r, kept) = self.round(&out, &state, round)?;
            (self.progress)(&format!(
                "round {round}/{}: {} ({})",
                self.settings.rounds,
                if r.kept { "KEPT" } else { "rejected" },
                r.reason
            ));
            if let Some(kept) = kept {
                state.current = kept;
            }
            state.rounds.push(r);
            state.save(&out)?;
        }
        let wanted = (self.settings.eval_seed, self.settings.eval_episodes);
        let fresh = state
            .heldout
            .as_ref()
            .is_some_and(|h| (h.seed, h.episodes) == wanted && h.program == state.current.digest);
        if self.settings.eval_episodes > 0 && !fresh {
            state.heldout = Some(self.heldout(&out, &state)?);
            state.save(&out)?;
        }
        let report = Report::of(&state, &self.settings);
        report.write(&out)?;
        Ok(report)
    }

    /// Round 0: the program learning starts from, built, packed and run.
    fn start(&self, out: &Path, fingerprint: Fingerprint) -> Result<State, LearnError> {
        let dir = round_dir(out, 0);
        let _ = std::fs::remove_dir_all(&dir);
        let source = dir.join("workspace");
        workspace::copy_program(&self.settings.program, &source)?;
        (self.progress)(&format!(
            "round 0: building {}",
            self.settings.program.display()
        ));
        let component = dir.join("program.wasm");
        self.build_into(&source, &component)?.map_err(|e| {
            LearnError::Evaluation(format!("the starting program does not build: {e}"))
        })?;
        (self.progress)(&format!(
            "round 0: running it on {} episode(s) of {} task(s), development seeds {}..",
            self.settings.episodes,
            fingerprint.tasks.len(),
            self.settings.seed
        ));
        let evaluation = self.validator.validate(
            &component,
            &rel(out, &component),
            &self.plan(Some(dir.join("rollouts.mcap"))),
            None,
        )?;
        if !evaluation.loaded() {
            return Err(LearnError::Evaluation(format!(
                "the starting program does not load: {}",
                evaluation.failed_checks().join("; ")
            )));
        }
        let artifact = dir.join("artifact.wasm");
        let digest = pack(
            &component,
            &source,
            &self.program_name(),
            self.validator.tasks(),
            0,
            None,
            &artifact,
        )?;
        let o = evaluation.overall();
        (self.progress)(&format!(
            "round 0: TSR {:.3}, CSR {:.3} ({digest})",
            o.tsr, o.csr
        ));
        let kept = Kept {
            round: 0,
            source: rel(out, &source),
            artifact: rel(out, &artifact),
            digest,
            evaluation,
            lineage: vec![],
        };
        let state = State {
            format: STATE_FORMAT,
            fingerprint,
            initial: kept.clone(),
            current: kept,
            rounds: vec![],
            heldout: None,
        };
        state.save(out)?;
        Ok(state)
    }

    fn edit(&self, out: &Path, parent: &Kept, candidate: &Evaluation, round: u32) -> Edit {
        let (p, c) = (parent.evaluation.overall(), candidate.overall());
        let traces = [&parent.evaluation.trace, &candidate.trace]
            .into_iter()
            .flatten()
            .map(|t| rel(out, t))
            .collect();
        Edit {
            editor: self.agent.editor(),
            traces,
            scores: [
                ("tsr", c.tsr),
                ("csr", c.csr),
                ("parent-tsr", p.tsr),
                ("parent-csr", p.csr),
                ("round", f64::from(round)),
                ("episodes", c.episodes as f64),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
            note: Some(format!(
                "hymes learn round {round}: TSR {:.3} -> {:.3} on development seeds {}..{}",
                p.tsr,
                c.tsr,
                self.settings.seed,
                self.settings.seed + u64::from(self.settings.episodes) - 1
            )),
        }
    }

    /// One round: its record, and the program it kept.
    fn round(
        &self,
        out: &Path,
        state: &State,
        round: u32,
    ) -> Result<(Round, Option<Kept>), LearnError> {
        let started = Instant::now();
        let dir = round_dir(out, round);
        // A round a crash cut short starts again from nothing.
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| LearnError::io(&dir, "remove", e))?;
        }
        let current = &state.current;
        let ws = dir.join("workspace");
        workspace::copy_program(&out.join(&current.source), &ws)?;
        let rejected = state.rounds.last().filter(|r| !r.kept);
        let digest = crate::digest::digest(
            &current.evaluation,
            rejected.map(|r| r.reason.as_str()),
            rejected.and_then(|r| r.build_log.as_deref()),
        );
        crate::error::write(&ws.join(workspace::DIGEST_FILE), &digest)?;
        crate::error::write(&ws.join(workspace::SDK_FILE), workspace::sdk_docs(&ws)?)?;
        let language = workspace::language(&ws)?;
        let prompt = crate::prompt::prompt(&self.settings, language, current, round, &digest);
        crate::error::write(&ws.join(workspace::PROMPT_FILE), prompt)?;
        let mut record = Round {
            round,
            parent: current.digest.clone(),
            agent: None,
            changed: vec![],
            candidate: None,
            kept: false,
            reason: String::new(),
            artifact: None,
            build_log: None,
            seconds: 0.0,
        };
        let finish = |mut r: Round, reason: String| {
            r.reason = reason;
            r.seconds = started.elapsed().as_secs_f64();
            Ok((r, None))
        };
        (self.progress)(&format!(
            "round {round}/{}: the agent edits {} (bound {:.0} s)",
            self.settings.rounds,
            ws.display(),
            self.settings.agent_timeout.as_secs_f64()
        ));
        let turn = self
            .agent
            .edit(&ws, round, self.settings.agent_timeout, &dir)?;
        let refusal = turn.refusal();
        record.agent = Some(turn);
        if let Some(why) = refusal {
            return finish(record, why);
        }
        record.changed = workspace::changed_files(&out.join(&current.source), &ws)?;
        if record.changed.is_empty() {
            return finish(record, "the agent changed nothing".into());
        }
        if let Some(why) = crate::confine::refusal(&ws, language, &record.changed) {
            return finish(
                record,
                format!("the candidate reaches outside its workspace: {why}"),
            );
        }
        (self.progress)(&format!(
            "round {round}/{}: building the candidate ({} changed)",
            self.settings.rounds,
            record.changed.join(", ")
        ));
        let component = dir.join("candidate.wasm");
        match self.build_into(&ws, &component)? {
            Ok(()) => {}
            Err(e) => {
                // The first line, and the compiler's first error when the output has one.
                let mut lines = e.lines().filter(|l| !l.trim().is_empty());
                let first = lines.next().unwrap_or_default();
                let reason = match lines.find(|l| l.starts_with("error")) {
                    Some(error) => format!("the candidate does not build: {first}: {error}"),
                    None => format!("the candidate does not build: {first}"),
                };
                record.build_log = Some(build_log(&e));
                return finish(record, reason);
            }
        }
        (self.progress)(&format!(
            "round {round}/{}: validating the candidate on the development seeds",
            self.settings.rounds
        ));
        // The current program is the reference, on the same seeds: hymes-eval's `reference`
        // check asks the candidate's TSR to beat its by the margin.
        let candidate = self.validator.validate(
            &component,
            &rel(out, &component),
            &self.plan(Some(dir.join("rollouts.mcap"))),
            Some(Reference {
                path: &out.join(&current.artifact),
                name: &current.artifact,
                margin: self.settings.margin,
            }),
        )?;
        let (now, was) = (candidate.overall(), current.evaluation.overall());
        let passed = candidate.report.passed;
        let failed = candidate.failed_checks();
        record.candidate = Some(candidate.clone());
        if !passed {
            return finish(record, format!("it fails a check: {}", failed.join("; ")));
        }
        let artifact = dir.join("artifact.wasm");
        let mut lineage = current.lineage.clone();
        lineage.push(self.edit(out, current, &candidate, round));
        let digest = pack(
            &component,
            &ws,
            &self.program_name(),
            self.validator.tasks(),
            round,
            Some((&current.digest, &lineage)),
            &artifact,
        )?;
        // The latest kept program, where a user looks first.
        let best = out.join("program.wasm");
        std::fs::copy(&artifact, &best).map_err(|e| LearnError::io(&best, "write", e))?;
        record.kept = true;
        record.artifact = Some(rel(out, &artifact));
        record.reason = format!(
            "TSR {:.3} -> {:.3}, CSR {:.3} -> {:.3}, every check passes",
            was.tsr, now.tsr, was.csr, now.csr
        );
        record.seconds = started.elapsed().as_secs_f64();
        let kept = Kept {
            round,
            source: rel(out, &ws),
            artifact: rel(out, &artifact),
            digest,
            evaluation: candidate,
            lineage,
        };
        Ok((record, Some(kept)))
    }

    fn heldout(&self, out: &Path, state: &State) -> Result<Heldout, LearnError> {
        let plan = |name: &str| Plan {
            seed: self.settings.eval_seed,
            episodes: self.settings.eval_episodes,
            record: Some(out.join("heldout").join(name)),
        };
        let run = |k: &Kept, name: &str| {
            self.validator
                .validate(&out.join(&k.artifact), &k.artifact, &plan(name), None)
        };
        (self.progress)(&format!(
            "held-out: the first and the last kept program on evaluation seeds {}..{}",
            self.settings.eval_seed,
            self.settings.eval_seed + u64::from(self.settings.eval_episodes)
        ));
        let initial = run(&state.initial, "initial.mcap")?;
        let last = if state.current.round == 0 {
            initial.clone()
        } else {
            run(&state.current, "last.mcap")?
        };
        Ok(Heldout {
            program: state.current.digest.clone(),
            seed: self.settings.eval_seed,
            episodes: self.settings.eval_episodes,
            initial,
            last,
        })
    }
}

/// Lines and bytes of a failed build's output the next digest shows (its end: where cargo
/// prints the errors and the summary).
pub const BUILD_LOG_LINES: usize = 60;
pub const BUILD_LOG_BYTES: usize = 4096;

/// The end of `text`: at most [`BUILD_LOG_LINES`] lines and [`BUILD_LOG_BYTES`] bytes, cut at a
/// line (or a character) boundary.
fn build_log(text: &str) -> String {
    let text = escaped(text);
    let lines: Vec<&str> = text.trim_end().lines().collect();
    let mut kept = lines[lines.len().saturating_sub(BUILD_LOG_LINES)..].join("\n");
    if kept.len() > BUILD_LOG_BYTES {
        let mut cut = kept.len() - BUILD_LOG_BYTES;
        while !kept.is_char_boundary(cut) {
            cut += 1;
        }
        let tail = &kept[cut..];
        let tail = tail.find('\n').map_or(tail, |i| &tail[i + 1..]);
        kept = tail.to_string();
    }
    kept
}

/// `text` with every control character but newlines and tabs, and the invisible characters that
/// reorder text, as `\u{..}` escapes (a compiler quotes the source it read; the agent and the
/// terminal get the log).
fn escaped(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        let invisible = matches!(c, '\u{200b}'..='\u{200f}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}' | '\u{feff}');
        if (c.is_control() && c != '\n' && c != '\t') || invisible {
            out.push_str(&format!("\\u{{{:x}}}", u32::from(c)));
        } else {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_build_log_is_escaped() {
        let log = build_log("error: \u{1b}]0;owned\u{7}here\r\nnext \u{202e}txt\nend");
        assert!(!log.chars().any(|c| c.is_control() && c != '\n'), "{log:?}");
        assert!(log.contains("\\u{1b}]0;owned\\u{7}here\\u{d}"), "{log}");
        assert!(log.contains("\\u{202e}txt"), "{log}");
        assert_eq!(log.lines().count(), 3);
    }

    #[test]
    fn a_build_log_keeps_the_end_within_its_bounds() {
        let long: Vec<String> = (0..200).map(|i| format!("line {i}")).collect();
        let log = build_log(&long.join("\n"));
        assert_eq!(log.lines().count(), BUILD_LOG_LINES);
        assert!(
            log.ends_with("line 199") && log.starts_with("line 140"),
            "{log}"
        );
        let wide = format!(
            "error: start\n{}\nerror[E0425]: the end ü",
            "é".repeat(5000)
        );
        let log = build_log(&wide);
        assert!(log.len() <= BUILD_LOG_BYTES, "{}", log.len());
        assert_eq!(log, "error[E0425]: the end ü");
        assert_eq!(build_log("one line\n"), "one line");
    }

    /// Writes its crate's name where cargo would put every workspace's component (one path for
    /// all: the crates share a name), then takes a while.
    struct SlowBuilder;

    impl Builder for SlowBuilder {
        fn build(&self, crate_dir: &Path, target: &Path, _: Duration) -> Result<PathBuf, String> {
            let out = target.join("program.wasm");
            let name = crate_dir
                .file_name()
                .unwrap()
                .to_string_lossy()
                .into_owned();
            std::fs::write(&out, &name).unwrap();
            std::thread::sleep(Duration::from_millis(100));
            if name == "broken" {
                return Err("error: it does not build".into());
            }
            Ok(out)
        }
    }

    #[test]
    fn runs_sharing_a_target_folder_each_get_their_own_candidate() {
        let dir = std::env::temp_dir().join(format!("hymes-learn-lock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let target = dir.join("target");
        let builds: Vec<_> = ["a", "b", "c", "broken"]
            .into_iter()
            .map(|name| {
                let (target, dir) = (target.clone(), dir.clone());
                std::thread::spawn(move || {
                    let component = dir.join(format!("{name}.wasm"));
                    let built = build_locked(
                        &SlowBuilder,
                        &dir.join(name),
                        &target,
                        Duration::from_secs(5),
                        &component,
                    )
                    .unwrap();
                    (name, built, std::fs::read_to_string(&component).ok())
                })
            })
            .collect();
        for b in builds {
            let (name, built, copied) = b.join().unwrap();
            if name == "broken" {
                assert_eq!(built, Err("error: it does not build".into()));
                assert_eq!(copied, None);
            } else {
                assert_eq!(built, Ok(()));
                assert_eq!(
                    copied.as_deref(),
                    Some(name),
                    "{name} got another run's component"
                );
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
