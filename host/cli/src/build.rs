//! `hymes build <dir> -o <out.wasm>`: cargo for wasm32-wasip2, bounded in time, so nobody
//! types target triples. The crate must be a `cdylib` depending on `hymes-sdk`. A folder with an
//! `app.py` or a `pyproject.toml` (and no Cargo.toml) is a Python program, built with
//! componentize-py ([`crate::build_python`]).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

/// The target programs are built for: cargo emits a component directly.
pub const TARGET: &str = "wasm32-wasip2";

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The program: a crate (a folder with a Cargo.toml) or a Python program (a folder with an
    /// app.py or a pyproject.toml).
    crate_dir: PathBuf,
    /// Where to write the component.
    #[arg(short, long)]
    out: PathBuf,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 600)]
    timeout_s: u64,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let timeout = Duration::from_secs(args.timeout_s);
    if crate::build_python::is_python_program(&args.crate_dir) {
        crate::build_python::build(&args.crate_dir, &args.out, timeout)?;
        let size = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
        println!("built {} ({} KiB)", args.out.display(), size.div_ceil(1024));
        return Ok(ExitCode::SUCCESS);
    }
    let built = build_component(&args.crate_dir, None, timeout)?;
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    std::fs::copy(&built, &args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    let size = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    println!("built {} ({} KiB)", args.out.display(), size.div_ceil(1024));
    Ok(ExitCode::SUCCESS)
}

/// Build the crate (or workspace) at `crate_dir` for [`TARGET`] in release mode, into `target_dir`
/// when given (else cargo's default); return the path of the last component built.
pub fn build_component(
    crate_dir: &Path,
    target_dir: Option<&Path>,
    timeout: Duration,
) -> Result<PathBuf> {
    build_components(crate_dir, target_dir, timeout)?
        .pop()
        .with_context(|| {
            format!(
                "{} built no cdylib: add `[lib] crate-type = [\"cdylib\"]`",
                crate_dir.display()
            )
        })
}

/// As [`build_component`], but cargo (and so every build script and proc macro of the crate)
/// sees only the variables named in `env` of this process's environment: for building code an
/// agent wrote (`hymes learn`), which must not read the secrets of whoever runs it. Cargo's
/// output is still shown, and a failed build's error ends with its last [`ERROR_TAIL_LINES`]
/// lines (the compiler's errors), so the agent can be told why.
pub fn build_component_in_env(
    crate_dir: &Path,
    target_dir: Option<&Path>,
    timeout: Duration,
    env: &[&str],
) -> Result<PathBuf> {
    build_with(crate_dir, target_dir, timeout, Some(env))?
        .pop()
        .with_context(|| format!("{} built no cdylib", crate_dir.display()))
}

/// As [`build_component`], every component a workspace builds, in cargo's order.
pub fn build_components(
    crate_dir: &Path,
    target_dir: Option<&Path>,
    timeout: Duration,
) -> Result<Vec<PathBuf>> {
    build_with(crate_dir, target_dir, timeout, None)
}

/// Lines of cargo's output a failed [`build_component_in_env`] error carries.
pub const ERROR_TAIL_LINES: usize = 60;

fn build_with(
    crate_dir: &Path,
    target_dir: Option<&Path>,
    timeout: Duration,
    env: Option<&[&str]>,
) -> Result<Vec<PathBuf>> {
    let manifest = crate_dir.join("Cargo.toml");
    if !manifest.is_file() {
        bail!(
            "{} has no Cargo.toml: pass the folder of a program crate (or of a Python program, \
             with an app.py or a pyproject.toml)",
            crate_dir.display()
        );
    }
    let crate_dir = crate_dir
        .canonicalize()
        .with_context(|| format!("cannot resolve {}", crate_dir.display()))?;
    let manifest = crate_dir.join("Cargo.toml");
    // rustup picks the toolchain (rust-toolchain.toml) from the working directory.
    ensure_target(&crate_dir)?;
    let mut command = Command::new(cargo());
    if let Some(names) = env {
        command.env_clear().envs(
            names
                .iter()
                .filter_map(|k| std::env::var_os(k).map(|v| (*k, v))),
        );
    }
    let mut child = command
        .current_dir(&crate_dir)
        .args([
            "build",
            "--release",
            "--target",
            TARGET,
            "--message-format=json-render-diagnostics",
        ])
        .arg("--manifest-path")
        .arg(&manifest)
        // Programs ship: no debug info in the component.
        .env("CARGO_PROFILE_RELEASE_DEBUG", "false")
        .env("CARGO_PROFILE_RELEASE_STRIP", "debuginfo")
        .envs(target_dir.map(|d| ("CARGO_TARGET_DIR", d.as_os_str())))
        .stdout(Stdio::piped())
        // Only the agent's builds are captured: cargo draws no colours or progress on a pipe.
        .stderr(if env.is_some() {
            Stdio::piped()
        } else {
            Stdio::inherit()
        })
        .spawn()
        .context("cannot run cargo")?;
    let stdout = child.stdout.take().context("cargo has no stdout")?;
    // Read cargo's messages on a thread so a full pipe never stalls the build.
    let reader = std::thread::spawn(move || std::io::read_to_string(stdout));
    // Its diagnostics (rendered on stderr): passed on as they come, the last lines kept.
    let errors = child.stderr.take().map(|stderr| {
        std::thread::spawn(move || {
            use std::io::BufRead as _;
            let mut tail = std::collections::VecDeque::new();
            for line in std::io::BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                eprintln!("{line}");
                if tail.len() == ERROR_TAIL_LINES {
                    tail.pop_front();
                }
                tail.push_back(line);
            }
            Vec::from(tail).join("\n")
        })
    });
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().context("cannot wait for cargo")? {
            break status;
        }
        if started.elapsed() > timeout {
            // Best effort: the child may have exited in between.
            let _ = child.kill();
            let _ = child.wait();
            bail!(
                "building {} took longer than {}s",
                crate_dir.display(),
                timeout.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let messages = reader
        .join()
        .map_err(|_| anyhow::anyhow!("cargo reader panicked"))??;
    let errors = errors.map(|t| t.join().unwrap_or_default());
    if !status.success() {
        match errors.filter(|e| !e.trim().is_empty()) {
            Some(tail) => bail!(
                "cargo could not build {} ({status})\n{tail}",
                crate_dir.display()
            ),
            None => bail!("cargo could not build {} ({status})", crate_dir.display()),
        }
    }
    Ok(find_components(&messages))
}

/// The `.wasm` files of the cdylib artifacts in cargo's JSON messages.
fn find_components(messages: &str) -> Vec<PathBuf> {
    messages
        .lines()
        .filter_map(|line| serde_json::from_str::<serde_json::Value>(line).ok())
        .filter(|m| m["reason"] == "compiler-artifact")
        .filter(|m| {
            m["target"]["kind"]
                .as_array()
                .is_some_and(|k| k.iter().any(|k| k == "cdylib"))
        })
        .filter_map(|m| {
            m["filenames"]
                .as_array()?
                .iter()
                .filter_map(|f| f.as_str())
                .find(|f| f.ends_with(".wasm"))
                .map(PathBuf::from)
        })
        .collect()
}

fn cargo() -> String {
    std::env::var("CARGO").unwrap_or_else(|_| "cargo".into())
}

/// Install the wasm32-wasip2 target through rustup when it is missing (a fresh machine).
pub fn ensure_target(dir: &Path) -> Result<()> {
    let sysroot = Command::new("rustc")
        .current_dir(dir)
        .args(["--print", "sysroot"])
        .output();
    let installed = sysroot
        .ok()
        .filter(|o| o.status.success())
        .is_some_and(|o| {
            let root = String::from_utf8_lossy(&o.stdout).trim().to_string();
            Path::new(&root).join("lib/rustlib").join(TARGET).is_dir()
        });
    if installed {
        return Ok(());
    }
    eprintln!("installing the {TARGET} target (once)...");
    let status = Command::new("rustup")
        .current_dir(dir)
        .args(["target", "add", TARGET])
        .status()
        .context("the wasm32-wasip2 target is missing and rustup is not available to add it")?;
    if !status.success() {
        bail!("`rustup target add {TARGET}` failed ({status})");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::find_components;

    #[test]
    fn finds_the_cdylib_among_cargo_messages() {
        let messages = r#"{"reason":"compiler-artifact","target":{"kind":["lib"]},"filenames":["/t/libsdk.rlib"]}
not json
{"reason":"compiler-artifact","target":{"kind":["cdylib","rlib"]},"filenames":["/t/p.wasm","/t/libp.rlib"]}
{"reason":"build-finished","success":true}"#;
        assert_eq!(
            find_components(messages),
            vec![std::path::PathBuf::from("/t/p.wasm")]
        );
        assert!(find_components("{\"reason\":\"build-finished\"}").is_empty());
    }
}
