//! The coding agent: any command, or the built-in OpenAI-compatible chat client ([`crate::chat`]).
//!
//! A command runs as `sh -c '<command>'` in the round's workspace (a copy of the program crate),
//! with the prompt in `PROMPT.md` there, on its standard input, and named by `HYMES_LEARN_PROMPT`:
//!
//! | agent | `--agent` |
//! |---|---|
//! | Claude Code | `'claude -p "$(cat PROMPT.md)" --allowedTools Edit,Write,Read'` |
//! | Codex | `'codex exec --full-auto -'` (the prompt on stdin) |
//! | aider | `'aider --yes --message-file PROMPT.md src/lib.rs'` |
//! | a script | `'python3 my_agent.py'` (reads stdin or `$HYMES_LEARN_PROMPT`) |
//!
//! It inherits no secrets: the environment is cleared but for an allow-list ([`ALLOWED_ENV`],
//! plus the names `--agent-env` adds, e.g. the agent's own API key) and `HYMES_LEARN_*`
//! (`PROMPT`, `ROUND`, `WORKSPACE`). It runs in a process group of its own; past its time bound
//! the whole group is killed (a shell's children too), and so is whatever it left running after
//! it exits.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::LearnError;
use crate::chat::ChatConfig;

/// Variables an agent command inherits (when set): enough to find programs, a home, a locale and
/// the Rust toolchain, nothing else.
pub const ALLOWED_ENV: &[&str] = &[
    "PATH",
    "HOME",
    "USER",
    "LOGNAME",
    "LANG",
    "LC_ALL",
    "LC_CTYPE",
    "TERM",
    "TMPDIR",
    "TZ",
    "SHELL",
    "CARGO_HOME",
    "RUSTUP_HOME",
    "RUSTUP_TOOLCHAIN",
];

/// Who edits the program.
#[derive(Clone, PartialEq)]
pub enum Agent {
    /// A shell command run in the workspace.
    Command {
        command: String,
        /// Further variables it inherits, by name (their values are never logged).
        env: Vec<String>,
    },
    /// The built-in client of an OpenAI-compatible chat-completions server.
    Chat(ChatConfig),
}

impl std::fmt::Debug for Agent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Agent::Command { command, env } => f
                .debug_struct("Command")
                .field("command", command)
                .field("env", env)
                .finish(),
            Agent::Chat(c) => f.debug_tuple("Chat").field(c).finish(),
        }
    }
}

impl Agent {
    /// `openai:<url>` (the chat client; model and key from `chat`), else a command.
    pub fn parse(spec: &str, chat: ChatConfig, env: Vec<String>) -> Result<Agent, LearnError> {
        let spec = spec.trim();
        if spec.is_empty() {
            return Err(LearnError::Setting {
                flag: "--agent",
                reason: "empty: give a command or openai:<url>".into(),
            });
        }
        if let Some(url) = spec.strip_prefix("openai:") {
            // https:// anywhere, plain http:// on this machine only (the key and the program's
            // sources travel in the request), as for `--vlm openai:`.
            if let Err(e) = hymes_loop::https::check_url(url) {
                return Err(LearnError::Setting {
                    flag: "--agent",
                    reason: format!("openai:{url}: {e}"),
                });
            }
            if let Some(path) = &chat.ca_file
                && let Err(e) = hymes_loop::https::load_roots(path)
            {
                return Err(LearnError::Setting {
                    flag: "--agent",
                    reason: e.to_string(),
                });
            }
            return Ok(Agent::Chat(ChatConfig {
                base_url: url.trim_end_matches('/').to_string(),
                ..chat
            }));
        }
        if let Some(bad) = env
            .iter()
            .find(|n| n.is_empty() || !n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))
        {
            return Err(LearnError::Setting {
                flag: "--agent-env",
                reason: format!("{bad:?} is not a variable name"),
            });
        }
        Ok(Agent::Command {
            command: spec.to_string(),
            env,
        })
    }

    /// The editor a kept program's lineage names: `agent:<program>` or `agent:openai:<model>`.
    pub fn editor(&self) -> String {
        match self {
            Agent::Command { command, .. } => {
                let first = command.split_whitespace().next().unwrap_or("command");
                let name = Path::new(first)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| first.to_string());
                format!("agent:{name}")
            }
            Agent::Chat(c) => format!("agent:openai:{}", c.model),
        }
    }

    /// What the report and the state file record (never a key).
    pub fn describe(&self) -> String {
        match self {
            Agent::Command { command, .. } => command.clone(),
            Agent::Chat(c) => format!("openai:{} model {}", c.base_url, c.model),
        }
    }

    /// Let the agent edit the crate in `workspace` (whose `PROMPT.md` is written), within
    /// `timeout`; its output goes to `log_dir`.
    pub fn edit(
        &self,
        workspace: &Path,
        round: u32,
        timeout: Duration,
        log_dir: &Path,
    ) -> Result<AgentRun, LearnError> {
        match self {
            Agent::Command { command, env } => {
                run_command(command, env, workspace, round, timeout, log_dir)
            }
            Agent::Chat(config) => crate::chat::edit(config, workspace, timeout, log_dir),
        }
    }
}

/// How the agent's turn ended.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum AgentOutcome {
    /// It exited with this status (None: killed by a signal).
    Exited { code: Option<i32> },
    /// Killed at the time bound.
    TimedOut { after_s: f64 },
    /// It could not run or its answer could not be used (the chat agent's reply had no edit).
    Failed { reason: String },
}

/// One turn of the agent.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AgentRun {
    pub outcome: AgentOutcome,
    pub seconds: f64,
    /// Where its output went.
    pub log: PathBuf,
    /// What it said last (the end of its output), for the report.
    pub tail: String,
}

impl AgentRun {
    /// Why this turn gives no candidate, or None when it may.
    pub fn refusal(&self) -> Option<String> {
        match &self.outcome {
            AgentOutcome::Exited { code: Some(0) } => None,
            AgentOutcome::Exited { code: Some(c) } => Some(format!("the agent exited with {c}")),
            AgentOutcome::Exited { code: None } => Some("the agent was killed by a signal".into()),
            AgentOutcome::TimedOut { after_s } => Some(format!(
                "the agent ran past its time bound ({after_s:.0} s) and was killed with its \
                 process group"
            )),
            AgentOutcome::Failed { reason } => Some(format!("the agent failed: {reason}")),
        }
    }
}

/// The last `n` bytes of `text`, cut at a character boundary.
pub(crate) fn tail(text: &str, n: usize) -> String {
    if text.len() <= n {
        return text.to_string();
    }
    let mut start = text.len() - n;
    while !text.is_char_boundary(start) {
        start += 1;
    }
    format!("...{}", &text[start..])
}

fn run_command(
    command: &str,
    extra_env: &[String],
    workspace: &Path,
    round: u32,
    timeout: Duration,
    log_dir: &Path,
) -> Result<AgentRun, LearnError> {
    std::fs::create_dir_all(log_dir).map_err(|e| LearnError::io(log_dir, "create", e))?;
    let log = log_dir.join("agent.log");
    let out = std::fs::File::create(&log).map_err(|e| LearnError::io(&log, "create", e))?;
    let err = out
        .try_clone()
        .map_err(|e| LearnError::io(&log, "open", e))?;
    let prompt_path = workspace.join(crate::workspace::PROMPT_FILE);
    let prompt = crate::error::read_to_string(&prompt_path)?;
    let mut cmd = Command::new("sh");
    cmd.arg("-c")
        .arg(command)
        .current_dir(workspace)
        .env_clear()
        .envs(
            ALLOWED_ENV
                .iter()
                .copied()
                .chain(extra_env.iter().map(String::as_str))
                .filter_map(|k| std::env::var_os(k).map(|v| (k, v))),
        )
        .env("HYMES_LEARN_PROMPT", &prompt_path)
        .env("HYMES_LEARN_ROUND", round.to_string())
        .env("HYMES_LEARN_WORKSPACE", workspace)
        .stdin(Stdio::piped())
        .stdout(out)
        .stderr(err);
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt as _;
        // Its own process group, so a timeout kills the shell's children too.
        cmd.process_group(0);
    }
    let started = Instant::now();
    let mut child = match cmd.spawn() {
        Ok(c) => c,
        Err(e) => {
            return Ok(AgentRun {
                outcome: AgentOutcome::Failed {
                    reason: format!("cannot run sh: {e}"),
                },
                seconds: 0.0,
                log,
                tail: String::new(),
            });
        }
    };
    // The prompt on stdin, from a thread: an agent that never reads it must not block us.
    let stdin = child.stdin.take();
    let feeder = std::thread::spawn(move || {
        if let Some(mut stdin) = stdin {
            // An agent that does not read its stdin closes the pipe: not an error.
            let _ = stdin.write_all(prompt.as_bytes());
        }
    });
    let outcome = loop {
        match child.try_wait() {
            Ok(Some(status)) => {
                break AgentOutcome::Exited {
                    code: status.code(),
                };
            }
            Ok(None) => {}
            Err(e) => {
                break AgentOutcome::Failed {
                    reason: format!("cannot wait for the agent: {e}"),
                };
            }
        }
        if started.elapsed() > timeout {
            kill_group(&mut child);
            break AgentOutcome::TimedOut {
                after_s: timeout.as_secs_f64(),
            };
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    // Whatever it left running (a background job of the shell) goes with it.
    kill_group(&mut child);
    // The feeder ends once the pipe's reader is gone.
    let _ = feeder.join();
    let text = std::fs::read(&log)
        .map(|b| String::from_utf8_lossy(&b).into_owned())
        .unwrap_or_default();
    Ok(AgentRun {
        outcome,
        seconds: started.elapsed().as_secs_f64(),
        log,
        tail: tail(&text, 2000),
    })
}

/// Kill the child's process group (Unix; elsewhere the child alone) and reap the child.
fn kill_group(child: &mut std::process::Child) {
    #[cfg(unix)]
    {
        if let Some(pid) = i32::try_from(child.id())
            .ok()
            .and_then(rustix::process::Pid::from_raw)
        {
            // ESRCH: the group is gone already.
            let _ = rustix::process::kill_process_group(pid, rustix::process::Signal::KILL);
        }
    }
    let _ = child.kill();
    let _ = child.wait();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn workspace(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("hymes-learn-agent-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(crate::workspace::PROMPT_FILE), "fix the program\n").unwrap();
        dir
    }

    fn command(c: &str) -> Agent {
        Agent::parse(c, ChatConfig::default(), vec![]).unwrap()
    }

    #[test]
    fn a_command_gets_the_prompt_on_stdin_and_in_a_file_and_no_secrets() {
        let dir = workspace("env");
        let run = command(
            "cat > stdin.txt; cat \"$HYMES_LEARN_PROMPT\" > file.txt; env > env.txt; echo done",
        )
        .edit(&dir, 3, Duration::from_secs(20), &dir.join("log"))
        .unwrap();
        assert_eq!(run.outcome, AgentOutcome::Exited { code: Some(0) });
        assert_eq!(run.refusal(), None);
        assert!(run.tail.contains("done"), "{}", run.tail);
        let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap();
        assert_eq!(read("stdin.txt"), "fix the program\n");
        assert_eq!(read("file.txt"), "fix the program\n");
        let env = read("env.txt");
        assert!(env.contains("HYMES_LEARN_ROUND=3"), "{env}");
        for line in env.lines() {
            let name = line.split('=').next().unwrap_or_default();
            assert!(
                ALLOWED_ENV.contains(&name)
                    || name.starts_with("HYMES_LEARN_")
                    // sh itself sets these.
                    || ["PWD", "SHLVL", "_", "OLDPWD"].contains(&name),
                "the agent inherited {name}"
            );
        }
    }

    #[test]
    fn a_hanging_agent_is_killed_with_its_children_at_the_bound() {
        let dir = workspace("hang");
        let started = Instant::now();
        // The shell's child keeps the group alive; it must die too, or it would write `late`.
        let run = command("(sleep 3; touch late) & sleep 30")
            .edit(&dir, 1, Duration::from_millis(500), &dir.join("log"))
            .unwrap();
        assert!(
            matches!(run.outcome, AgentOutcome::TimedOut { .. }),
            "{run:?}"
        );
        assert!(run.refusal().unwrap().contains("time bound"));
        assert!(started.elapsed() < Duration::from_secs(10));
        std::thread::sleep(Duration::from_secs(4));
        assert!(
            !dir.join("late").exists(),
            "a child of the agent outlived it"
        );
    }

    #[test]
    fn a_failing_agent_is_a_refusal_naming_its_status() {
        let dir = workspace("fail");
        let run = command("echo nope >&2; exit 3")
            .edit(&dir, 1, Duration::from_secs(20), &dir.join("log"))
            .unwrap();
        assert_eq!(run.outcome, AgentOutcome::Exited { code: Some(3) });
        assert_eq!(run.refusal().unwrap(), "the agent exited with 3");
        assert!(run.tail.contains("nope"));
    }

    #[test]
    fn bad_agent_specs_say_what_is_wrong() {
        let err = |s: &str, env: Vec<String>| {
            Agent::parse(s, ChatConfig::default(), env)
                .unwrap_err()
                .to_string()
        };
        assert!(err("  ", vec![]).contains("empty"));
        assert!(err("openai:localhost:8000", vec![]).contains("is not http(s)://"));
        assert!(err("openai:http://api.example.org/v1", vec![]).contains("another machine"));
        assert!(err("claude -p", vec!["A-B".into()]).contains("not a variable name"));
        assert_eq!(command("sh tests/learn/agent.sh fix").editor(), "agent:sh");
    }
}
