//! `hymes build <dir>` for a Python program: a folder with an `app.py` (or a `pyproject.toml`
//! naming the module), built with componentize-py `--stub-wasi` into a component that imports
//! nothing but `hymes:program`, bounded in time.
//!
//! ```text
//! <dir>/app.py             # hymes: interface 0.4.0     (optional; default the newest)
//!                          # hymes: world memory-program (optional; default with-reward)
//! <dir>/pyproject.toml     [tool.hymes] app = "app", interface = "0.4.0", world = "..."
//! ```
//!
//! The build stages a folder with the interface's WIT (embedded in this binary), the Python SDK
//! (`sdk/python/hymes_sdk`, embedded too, so a program is built against the SDK of the `hymes`
//! that runs it) and a small entry module that imports the program and hands componentize-py its
//! `Program` (and `Reward`) export classes: the SDK's, for a class decorated with
//! `@hymes_sdk.export`, or the program's own `Program` class written on the bindings alone.
//! componentize-py comes from the venv `scripts/setup-componentize-py` makes (the pin in
//! `sdk/python/build-requirements.txt`), or from `$HYMES_COMPONENTIZE_PY`. The new component is
//! then compiled into the user's compiled-code cache (see [`precompile`]), so loading it later
//! costs milliseconds, not the 12-19 s (or, on a loaded machine, more than the 30 s load bound)
//! a compile of an 18 MB component takes.

use std::ffi::OsString;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use hymes_runtime::CodeCache;
use sha2::{Digest, Sha256};

use crate::compile_child::{COMPILE_MEMORY_MIB, compile_bounded};

/// The environment variable naming a componentize-py executable to use instead of the venv's.
pub const COMPONENTIZE_PY_ENV: &str = "HYMES_COMPONENTIZE_PY";

/// The pins `scripts/setup-componentize-py` installs; its venv is named by their hash.
const BUILD_REQUIREMENTS: &str = include_str!("../../../sdk/python/build-requirements.txt");

/// The interface versions a Python program can ask for, oldest first, with their WIT.
const INTERFACES: &[(&str, &str)] = &[
    ("0.1.0", include_str!("../../../wit/v0.1.0/program.wit")),
    ("0.2.0", include_str!("../../../wit/v0.2.0/program.wit")),
    ("0.3.0", include_str!("../../../wit/v0.3.0/program.wit")),
    ("0.4.0", include_str!("../../../wit/v0.4.0/program.wit")),
];

/// The worlds a program can target.
const WORLDS: &[&str] = &["memory-program", "memory-program-with-reward"];

/// The Python SDK's modules, as this binary carries them.
const SDK: &[(&str, &str)] = &[
    (
        "__init__.py",
        include_str!("../../../sdk/python/hymes_sdk/__init__.py"),
    ),
    (
        "_glue.py",
        include_str!("../../../sdk/python/hymes_sdk/_glue.py"),
    ),
    (
        "_wire.py",
        include_str!("../../../sdk/python/hymes_sdk/_wire.py"),
    ),
    (
        "constraint.py",
        include_str!("../../../sdk/python/hymes_sdk/constraint.py"),
    ),
    (
        "log.py",
        include_str!("../../../sdk/python/hymes_sdk/log.py"),
    ),
    (
        "memory.py",
        include_str!("../../../sdk/python/hymes_sdk/memory.py"),
    ),
    (
        "plan.py",
        include_str!("../../../sdk/python/hymes_sdk/plan.py"),
    ),
    (
        "sandbox.py",
        include_str!("../../../sdk/python/hymes_sdk/sandbox.py"),
    ),
    (
        "scene.py",
        include_str!("../../../sdk/python/hymes_sdk/scene.py"),
    ),
    (
        "skills.py",
        include_str!("../../../sdk/python/hymes_sdk/skills.py"),
    ),
    (
        "text.py",
        include_str!("../../../sdk/python/hymes_sdk/text.py"),
    ),
    (
        "verify.py",
        include_str!("../../../sdk/python/hymes_sdk/verify.py"),
    ),
];

/// The module componentize-py is pointed at: it imports the program, then names the exports.
const ENTRY: &str = r#"# Written by `hymes build`: the component's entry module.
import hymes_sdk
from hymes_sdk import _glue, sandbox
import {app} as _app

if _glue._registered:
    Program = _glue.ProgramExport
    Reward = _glue.RewardExport
    _glue.exports()
elif hasattr(_app, "Program"):
    Program = _glue.wrap_raw(_app.Program)
    if hasattr(_app, "Reward"):
        Reward = _glue.wrap_raw(_app.Reward)
else:
    raise SystemExit(
        "{app}.py exports no program: decorate its class with @hymes_sdk.export "
        "(or define a Program class on the bindings)"
    )
sandbox.cache_sources()
"#;

/// The name of the entry module.
const ENTRY_MODULE: &str = "hymes_entry";

/// What a Python program asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PythonProgram {
    /// The folder.
    pub dir: PathBuf,
    /// The module that holds the program (`app` for `app.py`).
    pub app: String,
    /// The interface version, e.g. `0.3.0`.
    pub interface: String,
    /// The world, `memory-program` or `memory-program-with-reward`.
    pub world: String,
}

/// Whether `dir` holds a Python program (an `app.py` or a `pyproject.toml`, and no Cargo.toml).
pub fn is_python_program(dir: &Path) -> bool {
    !dir.join("Cargo.toml").is_file()
        && (dir.join("app.py").is_file() || dir.join("pyproject.toml").is_file())
}

/// The newest interface version.
pub fn newest_interface() -> &'static str {
    INTERFACES[INTERFACES.len() - 1].0
}

impl PythonProgram {
    /// Read what the program in `dir` asks for: `[tool.hymes]` in its pyproject.toml, then the
    /// `# hymes: KEY VALUE` lines at the top of its module, then the defaults.
    pub fn read(dir: &Path) -> Result<PythonProgram> {
        let mut app = None;
        let mut interface = None;
        let mut world = None;
        let pyproject = dir.join("pyproject.toml");
        if pyproject.is_file() {
            let text = std::fs::read_to_string(&pyproject)
                .with_context(|| format!("cannot read {}", pyproject.display()))?;
            let doc: toml::Table = text
                .parse()
                .with_context(|| format!("{} is not valid TOML", pyproject.display()))?;
            if let Some(hymes) = doc
                .get("tool")
                .and_then(|t| t.get("hymes"))
                .and_then(|h| h.as_table())
            {
                for (key, value) in hymes {
                    let value = value.as_str().with_context(|| {
                        format!("{}: tool.hymes.{key} must be a string", pyproject.display())
                    })?;
                    match key.as_str() {
                        "app" => app = Some(value.to_string()),
                        "interface" => interface = Some(value.to_string()),
                        "world" => world = Some(value.to_string()),
                        other => bail!(
                            "{}: unknown key tool.hymes.{other} (known: app, interface, world)",
                            pyproject.display()
                        ),
                    }
                }
            }
        }
        let app = app.unwrap_or_else(|| "app".to_string());
        if app.is_empty()
            || !app.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            || app.starts_with(|c: char| c.is_ascii_digit())
        {
            bail!("the program module {app:?} is not a Python module name");
        }
        if app == ENTRY_MODULE || app == "hymes_sdk" || app == "wit_world" {
            bail!("the program module may not be called {app:?} (hymes build uses that name)");
        }
        let module = dir.join(format!("{app}.py"));
        let source = std::fs::read_to_string(&module).with_context(|| {
            format!(
                "{} has no {app}.py (the program's module; pyproject.toml's [tool.hymes] app \
                 names another)",
                dir.display()
            )
        })?;
        for (key, value) in header(&source) {
            match key {
                "interface" => {
                    interface.get_or_insert(value.to_string());
                }
                "world" => {
                    world.get_or_insert(value.to_string());
                }
                other => bail!(
                    "{}: unknown `# hymes: {other}` line (known: interface, world)",
                    module.display()
                ),
            }
        }
        let interface = interface.unwrap_or_else(|| newest_interface().to_string());
        if !INTERFACES.iter().any(|(v, _)| *v == interface) {
            bail!(
                "{} asks for interface {interface}; this hymes builds Python programs for {}",
                dir.display(),
                INTERFACES
                    .iter()
                    .map(|(v, _)| *v)
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        let world = world.unwrap_or_else(|| "memory-program-with-reward".to_string());
        if !WORLDS.contains(&world.as_str()) {
            bail!(
                "{} asks for world {world:?}; a program is one of {}",
                dir.display(),
                WORLDS.join(", ")
            );
        }
        Ok(PythonProgram {
            dir: dir.to_path_buf(),
            app,
            interface,
            world,
        })
    }
}

/// The `# hymes: KEY VALUE` lines among a module's leading comments (up to its first line of
/// code).
fn header(source: &str) -> Vec<(&str, &str)> {
    source
        .lines()
        .map(str::trim)
        .take_while(|l| l.is_empty() || l.starts_with('#'))
        .filter_map(|l| l.strip_prefix('#')?.trim().strip_prefix("hymes:"))
        .filter_map(|rest| {
            let rest = rest.trim();
            let (key, value) = rest.split_once(char::is_whitespace)?;
            Some((key.trim(), value.trim()))
        })
        .collect()
}

/// An environment to read variables from (the process's, or a test's).
type Env<'a> = &'a dyn Fn(&str) -> Option<OsString>;

fn process_env(key: &str) -> Option<OsString> {
    std::env::var_os(key)
}

/// The venv `scripts/setup-componentize-py` makes, as it names it.
fn venv_dir(env: Env<'_>) -> Option<PathBuf> {
    let get = |key: &str| env(key).filter(|v| !v.is_empty());
    if let Some(venv) = get("HYMES_COMPONENTIZE_PY_VENV") {
        return Some(PathBuf::from(venv));
    }
    let cache = get("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| get("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    let digest = Sha256::digest(BUILD_REQUIREMENTS.as_bytes());
    let hash: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    Some(
        cache
            .join("hymes")
            .join(format!("componentize-py-{}", &hash[..12])),
    )
}

/// The componentize-py to run: `$HYMES_COMPONENTIZE_PY`, else the setup script's venv.
pub fn componentize_py() -> Result<PathBuf> {
    componentize_py_in(&process_env)
}

fn componentize_py_in(env: Env<'_>) -> Result<PathBuf> {
    if let Some(path) = env(COMPONENTIZE_PY_ENV).filter(|v| !v.is_empty()) {
        let path = PathBuf::from(path);
        if !path.is_file() {
            bail!(
                "${COMPONENTIZE_PY_ENV} names {}, which is not a file",
                path.display()
            );
        }
        return Ok(path);
    }
    let venv = venv_dir(env);
    let exe = venv.as_ref().map(|v| v.join("bin/componentize-py"));
    match exe {
        Some(exe)
            if exe.is_file()
                && venv
                    .as_ref()
                    .is_some_and(|v| v.join(".hymes-componentize-py-complete").is_file()) =>
        {
            Ok(exe)
        }
        _ => bail!(
            "componentize-py is not installed (looked for {}): run scripts/setup-componentize-py \
             (it makes that venv, with componentize-py 0.25.1), or point ${COMPONENTIZE_PY_ENV} \
             at a componentize-py 0.25.1",
            venv.map(|v| v.display().to_string())
                .unwrap_or_else(|| "a venv under $XDG_CACHE_HOME or $HOME, neither set".into())
        ),
    }
}

/// A folder removed when dropped.
struct Staging(PathBuf);

impl Drop for Staging {
    fn drop(&mut self) {
        // Best effort: a leftover folder in the temp dir is harmless.
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn stage(program: &PythonProgram) -> Result<Staging> {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("hymes-build-py-{}-{n}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).with_context(|| format!("cannot clear {}", dir.display()))?;
    }
    let staging = Staging(dir.clone());
    let wit = INTERFACES
        .iter()
        .find(|(v, _)| *v == program.interface)
        .map(|(_, wit)| *wit)
        .context("unknown interface")?;
    let write = |path: PathBuf, text: &str| -> Result<()> {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("cannot create {}", parent.display()))?;
        }
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
    };
    write(dir.join("wit/program.wit"), wit)?;
    for (name, text) in SDK {
        write(dir.join("sdk/hymes_sdk").join(name), text)?;
    }
    write(
        dir.join("entry").join(format!("{ENTRY_MODULE}.py")),
        &ENTRY.replace("{app}", &program.app),
    )?;
    Ok(staging)
}

/// Build the Python program in `dir` into the component `out`, within `timeout`.
pub fn build(dir: &Path, out: &Path, timeout: Duration) -> Result<()> {
    build_in_env(dir, out, timeout, None)
}

/// As [`build`], componentize-py seeing only the variables `env` names (when given) of this
/// process's environment: `hymes learn` builds an agent's candidate so (the program's module runs
/// at build time, and must not read this process's secrets).
pub fn build_in_env(dir: &Path, out: &Path, timeout: Duration, env: Option<&[&str]>) -> Result<()> {
    let program = PythonProgram::read(dir)?;
    let tool = componentize_py()?;
    let staging = stage(&program)?;
    let dir = program
        .dir
        .canonicalize()
        .with_context(|| format!("cannot resolve {}", program.dir.display()))?;
    let out = absolute(out)?;
    if let Some(parent) = out.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let mut command = Command::new(&tool);
    if let Some(allowed) = env {
        command.env_clear();
        for key in allowed {
            if let Some(value) = std::env::var_os(key) {
                command.env(key, value);
            }
        }
    }
    let mut child = command
        .current_dir(&staging.0)
        .arg("-d")
        .arg(staging.0.join("wit"))
        .args(["-w", &program.world, "componentize", ENTRY_MODULE])
        .arg("-p")
        .arg(staging.0.join("entry"))
        .arg("-p")
        .arg(&dir)
        .arg("-p")
        .arg(staging.0.join("sdk"))
        .arg("-o")
        .arg(&out)
        .arg("--stub-wasi")
        // Only the program's folder and the SDK: not a venv the caller happens to have active.
        .env_remove("VIRTUAL_ENV")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot run {}", tool.display()))?;
    let mut stdout = child
        .stdout
        .take()
        .context("componentize-py has no stdout")?;
    let mut stderr = child
        .stderr
        .take()
        .context("componentize-py has no stderr")?;
    // Read both pipes on threads so a full pipe never stalls the build.
    let out_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stdout.read_to_string(&mut s);
        s
    });
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child
            .try_wait()
            .context("cannot wait for componentize-py")?
        {
            break status;
        }
        if started.elapsed() > timeout {
            // Best effort: the child may have exited in between.
            let _ = child.kill();
            let _ = child.wait();
            bail!(
                "building {} took longer than {}s",
                dir.display(),
                timeout.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let said = out_reader.join().unwrap_or_default() + &err_reader.join().unwrap_or_default();
    if !status.success() {
        bail!(
            "componentize-py could not build {} ({status}):\n{}",
            dir.display(),
            python_error(&said)
        );
    }
    let left = timeout.saturating_sub(started.elapsed());
    precompile(&out, left.max(PRECOMPILE_AT_LEAST))
}

/// The least time the compile into the code cache gets, whatever is left of the build's bound.
const PRECOMPILE_AT_LEAST: Duration = Duration::from_secs(120);

/// Compile the new component into the user's compiled-code cache (in a bounded child, as every
/// load does): an 18 MB Python component takes 12-19 s to compile on a quiet machine, more on a
/// loaded one, and every command that loads a program bounds a compile by 30 s
/// (`Limits::compile_timeout`). Compiled here, under the build's own time bound, every later
/// `check`, `run`, `bench` or `validate` of it loads the cached code in milliseconds. With the
/// cache off (`HYMES_NO_CACHE`) there is nothing to fill.
fn precompile(out: &Path, bound: Duration) -> Result<()> {
    let cache = match CodeCache::from_env() {
        Ok(Some(cache)) => cache,
        Ok(None) => return Ok(()),
        Err(e) => {
            eprintln!("warning: {e}; the component was not compiled ahead");
            return Ok(());
        }
    };
    let bytes = std::fs::read(out).with_context(|| format!("cannot read {}", out.display()))?;
    match compile_bounded(&bytes, bound, COMPILE_MEMORY_MIB, Some(cache.dir()))? {
        Ok(()) => Ok(()),
        Err(line) => bail!("built {}, but it does not compile: {line}", out.display()),
    }
}

fn absolute(path: &Path) -> Result<PathBuf> {
    if path.is_absolute() {
        return Ok(path.to_path_buf());
    }
    Ok(std::env::current_dir()
        .context("cannot read the current directory")?
        .join(path))
}

/// What a failed componentize-py says that a program author needs: the Python traceback of the
/// program's import (componentize-py's own traceback, its Rust backtrace and wasm frames left
/// out).
fn python_error(said: &str) -> String {
    // componentize-py reports a failed import as an AssertionError carrying the app's traceback.
    let said = match said.find("AssertionError: ") {
        Some(at) => &said[at + "AssertionError: ".len()..],
        None => said,
    };
    let mut kept = Vec::new();
    for line in said.lines() {
        let trimmed = line.trim_start();
        if trimmed.starts_with("Caused by:") || trimmed.starts_with("Stack backtrace:") {
            break;
        }
        kept.push(line.trim_end());
    }
    let text = kept.join("\n");
    let text = text.trim();
    if text.is_empty() {
        "(componentize-py said nothing)".to_string()
    } else {
        text.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn program_dir(name: &str, files: &[(&str, &str)]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hymes-py-read-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for (file, text) in files {
            std::fs::write(dir.join(file), text).unwrap();
        }
        dir
    }

    #[test]
    fn a_program_asks_for_its_interface_and_world() {
        let dir = program_dir(
            "header",
            &[(
                "app.py",
                "#!/usr/bin/env python\n# hymes: interface 0.2.0\n# hymes: world memory-program\nimport x\n# hymes: interface 9.9.9\n",
            )],
        );
        let p = PythonProgram::read(&dir).unwrap();
        assert_eq!(
            (p.app.as_str(), p.interface.as_str(), p.world.as_str()),
            ("app", "0.2.0", "memory-program")
        );
        assert!(is_python_program(&dir));

        let dir = program_dir("default", &[("app.py", "import hymes_sdk\n")]);
        let p = PythonProgram::read(&dir).unwrap();
        assert_eq!(
            (p.interface.as_str(), p.world.as_str()),
            ("0.4.0", "memory-program-with-reward")
        );

        let dir = program_dir(
            "pyproject",
            &[
                (
                    "pyproject.toml",
                    "[project]\nname = \"p\"\n[tool.hymes]\napp = \"counting\"\ninterface = \"0.2.0\"\n",
                ),
                ("counting.py", "# hymes: interface 0.3.0\n"),
            ],
        );
        let p = PythonProgram::read(&dir).unwrap();
        assert_eq!(
            (p.app.as_str(), p.interface.as_str()),
            ("counting", "0.2.0")
        );
    }

    #[test]
    fn what_a_program_asks_for_wrongly_is_named() {
        let dir = program_dir("bad-version", &[("app.py", "# hymes: interface 0.9.0\n")]);
        let e = PythonProgram::read(&dir).unwrap_err().to_string();
        assert!(
            e.contains("asks for interface 0.9.0") && e.contains("0.1.0, 0.2.0, 0.3.0, 0.4.0"),
            "{e}"
        );
        let dir = program_dir("bad-world", &[("app.py", "# hymes: world robot\n")]);
        let e = PythonProgram::read(&dir).unwrap_err().to_string();
        assert!(e.contains("asks for world \"robot\""), "{e}");
        let dir = program_dir("bad-key", &[("app.py", "# hymes: colour blue\n")]);
        let e = PythonProgram::read(&dir).unwrap_err().to_string();
        assert!(e.contains("unknown `# hymes: colour` line"), "{e}");
        let dir = program_dir(
            "no-module",
            &[("pyproject.toml", "[tool.hymes]\napp = \"prog\"\n")],
        );
        let e = PythonProgram::read(&dir).unwrap_err().to_string();
        assert!(e.contains("has no prog.py"), "{e}");
        let dir = program_dir(
            "bad-name",
            &[("pyproject.toml", "[tool.hymes]\napp = \"my-prog\"\n")],
        );
        let e = PythonProgram::read(&dir).unwrap_err().to_string();
        assert!(e.contains("not a Python module name"), "{e}");
        let dir = program_dir(
            "bad-toml",
            &[("pyproject.toml", "[tool.hymes\n"), ("app.py", "")],
        );
        let e = format!("{:#}", PythonProgram::read(&dir).unwrap_err());
        assert!(e.contains("is not valid TOML"), "{e}");
    }

    /// An environment of `vars` alone.
    fn env_of(vars: &'static [(&'static str, &'static str)]) -> impl Fn(&str) -> Option<OsString> {
        move |key| {
            vars.iter()
                .find(|(k, _)| *k == key)
                .map(|(_, v)| OsString::from(v))
        }
    }

    #[test]
    fn a_missing_componentize_py_names_the_setup_script() {
        let e = componentize_py_in(&env_of(&[(
            "HYMES_COMPONENTIZE_PY_VENV",
            "/nonexistent/hymes-venv",
        )]))
        .unwrap_err()
        .to_string();
        assert!(e.contains("run scripts/setup-componentize-py"), "{e}");
        assert!(e.contains("/nonexistent/hymes-venv"), "{e}");
        let e = componentize_py_in(&env_of(&[(COMPONENTIZE_PY_ENV, "/nonexistent/cpy")]))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("names /nonexistent/cpy, which is not a file"),
            "{e}"
        );
    }

    #[test]
    fn the_venv_is_named_as_the_setup_script_names_it() {
        // scripts/setup-componentize-py: the first 12 hex digits of sha256(build-requirements.txt).
        let digest = Sha256::digest(BUILD_REQUIREMENTS.as_bytes());
        let hash: String = digest.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            venv_dir(&env_of(&[
                ("XDG_CACHE_HOME", "/cache"),
                ("HOME", "/home/u")
            ])),
            Some(PathBuf::from(format!(
                "/cache/hymes/componentize-py-{}",
                &hash[..12]
            )))
        );
        assert_eq!(
            venv_dir(&env_of(&[("HOME", "/home/u")])),
            Some(PathBuf::from(format!(
                "/home/u/.cache/hymes/componentize-py-{}",
                &hash[..12]
            )))
        );
        assert_eq!(venv_dir(&env_of(&[])), None);
    }

    #[test]
    fn the_python_traceback_is_what_a_failed_build_reports() {
        let said = "Traceback (most recent call last):\n  File \"/x/bin/componentize-py\", line 8, in <module>\n    sys.exit(script())\n             ^^^^^^^^\nAssertionError: Traceback (most recent call last):\n  File \"/1/app.py\", line 3, in <module>\n    1 / 0\nZeroDivisionError: division by zero\n\n\nCaused by:\n    ZeroDivisionError: division by zero\n\nStack backtrace:\n   0: anyhow\n";
        let e = python_error(said);
        assert!(
            e.starts_with("Traceback (most recent call last):\n  File \"/1/app.py\", line 3"),
            "{e}"
        );
        assert!(e.ends_with("ZeroDivisionError: division by zero"), "{e}");
        assert!(
            !e.contains("anyhow") && !e.contains("sys.exit") && !e.contains("Caused"),
            "{e}"
        );
        assert_eq!(python_error("link error: x\n"), "link error: x");
        assert_eq!(python_error(""), "(componentize-py said nothing)");
    }
}
