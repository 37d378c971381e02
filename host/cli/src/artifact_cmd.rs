//! The artifact commands: `pack`, `inspect`, `keygen`, `sign`, `verify`, and the trust check other
//! commands run before loading a program (`check --trust`). Exit codes as everywhere: 0 ok, 1 the
//! artifact is bad or refused (one line saying why), 2 the command could not run.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use hymes_artifact::{Artifact, Manifest, SecretKey, TrustError, TrustPolicy, Verified};
use hymes_runtime::{Limits, ProgramInfo};

#[derive(Debug, clap::Args)]
pub struct PackArgs {
    /// The program component (`hymes build` makes one).
    program: PathBuf,
    /// The manifest, TOML (see the hymes-artifact crate docs for the fields).
    #[arg(long)]
    manifest: PathBuf,
    /// Where to write the artifact.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// The artifact.
    artifact: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
pub struct KeygenArgs {
    /// Directory for `<key-id>.key` (mode 0600) and `<key-id>.pub`.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct SignArgs {
    /// The packed artifact.
    artifact: PathBuf,
    /// The secret key file (`hymes keygen` makes one).
    #[arg(long)]
    key: PathBuf,
    /// Where to write the signed artifact.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct VerifyArgs {
    /// The signed artifact.
    artifact: PathBuf,
    /// Directory of trusted public keys (`*.pub`).
    #[arg(long)]
    trust: PathBuf,
}

pub fn pack(args: PackArgs) -> Result<ExitCode> {
    let component = read(&args.program)?;
    let text = std::fs::read_to_string(&args.manifest)
        .with_context(|| format!("cannot read {}", args.manifest.display()))?;
    let packed = Manifest::from_toml(&text)
        .and_then(|m| hymes_artifact::pack(&component, &m).map(|(bytes, info)| (m, bytes, info)));
    let (manifest, bytes, info) = match packed {
        Ok(packed) => packed,
        Err(e) => return refuse(&args.program, e),
    };
    write(&args.output, &bytes)?;
    println!(
        "packed {} {} (hymes:program@{}) into {}",
        manifest.name,
        manifest.version,
        info.interface,
        args.output.display()
    );
    println!("digest {}", hymes_artifact::Digest::of_artifact(&bytes)?);
    Ok(ExitCode::SUCCESS)
}

pub fn keygen(args: KeygenArgs) -> Result<ExitCode> {
    let key = SecretKey::generate()?;
    let (secret, public) = key.write_pair(&args.output)?;
    println!("key id      {}", key.public().key_id());
    println!("secret key  {} (keep private)", secret.display());
    println!(
        "public key  {} (copy into trust directories)",
        public.display()
    );
    Ok(ExitCode::SUCCESS)
}

pub fn sign(args: SignArgs) -> Result<ExitCode> {
    let bytes = read(&args.artifact)?;
    let key = SecretKey::read(&args.key)?;
    let signed = match hymes_artifact::sign(&bytes, &key) {
        Ok(signed) => signed,
        Err(e) => return refuse(&args.artifact, e),
    };
    write(&args.output, &signed)?;
    println!(
        "signed {} with key {} into {}",
        hymes_artifact::Digest::of_artifact(&signed)?,
        key.public().key_id(),
        args.output.display()
    );
    Ok(ExitCode::SUCCESS)
}

pub fn verify(args: VerifyArgs) -> Result<ExitCode> {
    let bytes = read(&args.artifact)?;
    match admit(&bytes, &args.trust)? {
        Ok(verified) => {
            println!(
                "ok: {} {} {} signed by trusted key {}",
                verified.manifest.name,
                verified.manifest.version,
                verified.digest,
                verified.signed_by.join(", ")
            );
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => refuse(&args.artifact, e),
    }
}

/// The trust check of the policy in `dir`; the outer error is "could not run" (exit 2).
pub fn admit(bytes: &[u8], dir: &Path) -> Result<Result<Verified, TrustError>> {
    let policy = TrustPolicy::from_dir(dir).context("cannot load the trust policy")?;
    Ok(policy.check(bytes))
}

pub fn inspect(args: InspectArgs) -> Result<ExitCode> {
    let bytes = read(&args.artifact)?;
    let artifact = match Artifact::read(&bytes) {
        Ok(a) => a,
        Err(e) => return refuse(&args.artifact, e),
    };
    let loaded = crate::compile_child::load_bounded(&bytes, Limits::default())?;
    let (info, load_error) = match loaded {
        Ok(program) => (Some(program.info().clone()), None),
        Err(e) => (None, Some(e)),
    };
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json(&artifact, info.as_ref(), load_error.as_deref()))?
        );
    } else {
        print!("{}", text(&artifact, info.as_ref(), load_error.as_deref()));
    }
    Ok(if load_error.is_some() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// `inspect`'s text: one `key  value` line per fact.
pub fn text(artifact: &Artifact, info: Option<&ProgramInfo>, load_error: Option<&str>) -> String {
    let mut out = String::new();
    let mut line = |key: &str, value: String| out.push_str(&format!("{key:<11}{value}\n"));
    match &artifact.manifest {
        Some(m) => {
            line("name", m.name.clone());
            line("version", m.version.to_string());
            line(
                "interface",
                format!("hymes:program@{} (manifest)", m.interface),
            );
            line("tasks", or_none(&m.tasks.join(", ")));
            line("parent", m.parent.map_or("none".into(), |d| d.to_string()));
            let build = [
                ("toolchain", &m.build.toolchain),
                ("source", &m.build.source),
                ("command", &m.build.command),
            ]
            .into_iter()
            .filter_map(|(k, v)| v.as_ref().map(|v| format!("{k} {v}")))
            .collect::<Vec<_>>()
            .join("; ");
            line("build", or_none(&build));
            line("lineage", format!("{} edit(s)", m.lineage.len()));
            for (i, edit) in m.lineage.iter().enumerate() {
                line("", format!("{}. {}", i + 1, edit_summary(edit)));
            }
        }
        None => line("manifest", "none (not packed)".into()),
    }
    line("digest", artifact.digest.to_string());
    match (info, load_error) {
        (Some(info), _) => {
            line("component", format!("hymes:program@{}", info.interface));
            line("exports", or_none(&info.exports.join(", ")));
            line("imports", or_none(&info.imports.join(", ")));
        }
        (None, error) => line(
            "component",
            format!("does not load: {}", error.unwrap_or("unknown")),
        ),
    }
    let checked = artifact.checked_signatures();
    line("signatures", checked.len().to_string());
    for (s, ok) in checked {
        line(
            "",
            format!(
                "{} {}",
                s.key_id,
                if ok { "verifies" } else { "DOES NOT VERIFY" }
            ),
        );
    }
    out
}

/// `inspect --json`.
pub fn json(
    artifact: &Artifact,
    info: Option<&ProgramInfo>,
    load_error: Option<&str>,
) -> serde_json::Value {
    let signatures: Vec<_> = artifact
        .checked_signatures()
        .into_iter()
        .map(|(s, ok)| {
            serde_json::json!({
                "key-id": s.key_id, "public-key": s.public_key, "signature": s.signature, "verifies": ok,
            })
        })
        .collect();
    serde_json::json!({
        "digest": artifact.digest,
        "manifest": artifact.manifest,
        "component": info.map(|i| serde_json::json!({
            "interface": i.interface.to_string(), "exports": i.exports, "imports": i.imports,
            "has-reward": i.has_reward,
        })),
        "load-error": load_error,
        "signatures": signatures,
    })
}

fn or_none(text: &str) -> String {
    if text.is_empty() {
        "none".into()
    } else {
        text.into()
    }
}

fn refuse(path: &Path, e: impl std::fmt::Display) -> Result<ExitCode> {
    println!("{}: {e}", path.display());
    Ok(ExitCode::from(1))
}

fn read(path: &Path) -> Result<Vec<u8>> {
    crate::compile_child::read_component(path)
}

fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

/// One lineage edit in a line: who, from how many traces, its scores, its note.
pub fn edit_summary(edit: &hymes_artifact::Edit) -> String {
    let scores: Vec<String> = edit
        .scores
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    format!(
        "{} from {} trace(s){}{}",
        edit.editor,
        edit.traces.len(),
        if scores.is_empty() {
            String::new()
        } else {
            format!(", {}", scores.join(", "))
        },
        edit.note
            .as_ref()
            .map_or(String::new(), |n| format!(": {n}"))
    )
}
