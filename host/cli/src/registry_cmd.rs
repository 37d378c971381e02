//! The registry commands: `push`, `pull`, `lineage`, and the `oci://` references every command
//! that loads a program accepts (`--program oci://...`). The work is hymes-registry's; this is
//! argument parsing and printing. A pulled artifact is checked against its digests by the
//! registry crate, then meets the same trust policy as a file before anything compiles it.
//! Exit codes: 0 ok, 1 the artifact is refused (tampered, too large, not trusted, not the locked
//! digest), 2 the command could not run (bad reference, registry down, HTTP errors).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::OnceLock;

use anyhow::{Context, Result};
use hymes_artifact::Artifact;
use hymes_registry::{Cache, Client, Lock, Options, Pulled, Reference, RegistryError};
use hymes_runtime::Limits;

#[derive(Debug, clap::Args)]
pub struct PushArgs {
    /// The signed artifact.
    artifact: PathBuf,
    /// Where: oci://<registry>/<repository>[:<tag>] (no tag: the manifest's version).
    reference: String,
}

#[derive(Debug, clap::Args)]
pub struct PullArgs {
    /// What: oci://<registry>/<repository>:<tag>, or ...@sha256:<hex> for exactly one manifest.
    reference: String,
    /// Where to write the artifact.
    #[arg(short, long)]
    output: PathBuf,
    /// Refuse an artifact that is not intact and signed by a key in this folder.
    #[arg(long)]
    trust: Option<PathBuf>,
    /// Record the digest the tag resolved to in this lock file (`--locked FILE` checks it).
    #[arg(long, conflicts_with = "locked")]
    lock: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct LineageArgs {
    /// The newest artifact: oci://<registry>/<repository>:<tag> or @sha256:<hex>.
    reference: String,
    /// Also say, for each generation, whether a key in this folder signed it.
    #[arg(long)]
    trust: Option<PathBuf>,
}

/// How `oci://` programs are fetched: the global `--insecure` and `--locked` options.
#[derive(Debug, Clone, Default)]
pub struct PullConfig {
    pub insecure: bool,
    pub locked: Option<PathBuf>,
}

static CONFIG: OnceLock<PullConfig> = OnceLock::new();

/// Set once by `main` from the global options.
pub fn configure(config: PullConfig) {
    let _ = CONFIG.set(config);
}

fn config() -> PullConfig {
    CONFIG.get().cloned().unwrap_or_default()
}

fn options() -> Options {
    Options {
        insecure: config().insecure,
        max_artifact_bytes: Limits::default().max_component_bytes as u64,
        ..Options::default()
    }
}

fn parse(text: &str) -> Result<Reference> {
    Ok(text.parse::<Reference>()?)
}

/// Pull an `oci://` program through the cache, checking `--locked`; prints the digest a tag
/// resolved to (stderr, so reports on stdout stay clean).
pub fn fetch_program(text: &str) -> Result<Vec<u8>> {
    let reference = parse(text)?;
    let cache = Cache::default_dir().map(Cache::new);
    let pulled = hymes_registry::pull(&reference, &options(), cache.as_ref())
        .with_context(|| format!("cannot pull {reference}"))?;
    if reference.digest.is_none() {
        eprintln!("resolved {reference} to {}", pulled.manifest_digest);
    }
    if let Some(path) = &config().locked {
        Lock::read(path)?.check(&reference, pulled.manifest_digest, path)?;
    }
    Ok(pulled.bytes)
}

pub fn push(args: PushArgs) -> Result<ExitCode> {
    let reference = parse(&args.reference)?;
    let bytes = crate::compile_child::read_component(&args.artifact)?;
    let client = Client::new(&reference, &options())?;
    let pushed = match client.push(&reference, &bytes) {
        Ok(pushed) => pushed,
        Err(RegistryError::Artifact(e)) => {
            println!("{}: {e}", args.artifact.display());
            return Ok(ExitCode::from(1));
        }
        Err(e) => return Err(e.into()),
    };
    println!("pushed {}", pushed.reference);
    println!(
        "artifact {} ({} bytes)",
        pushed.artifact_digest, pushed.size
    );
    Ok(ExitCode::SUCCESS)
}

pub fn pull(args: PullArgs) -> Result<ExitCode> {
    let reference = parse(&args.reference)?;
    let cache = Cache::default_dir().map(Cache::new);
    let pulled = match hymes_registry::pull(&reference, &options(), cache.as_ref()) {
        Ok(pulled) => pulled,
        Err(e) => return refused_or_failed(e),
    };
    println!("pulled {}", pulled.reference);
    if let Some(path) = &config().locked
        && let Err(e) = Lock::read(path)?.check(&reference, pulled.manifest_digest, path)
    {
        println!("{e}");
        return Ok(ExitCode::from(1));
    }
    if let Some(dir) = &args.trust {
        match crate::artifact_cmd::admit(&pulled.bytes, dir)? {
            Ok(v) => println!(
                "ok: {} {} {} signed by trusted key {}",
                v.manifest.name,
                v.manifest.version,
                v.digest,
                v.signed_by.join(", ")
            ),
            Err(e) => {
                println!("{reference}: refused by the trust policy: {e}");
                return Ok(ExitCode::from(1));
            }
        }
    }
    std::fs::write(&args.output, &pulled.bytes)
        .with_context(|| format!("cannot write {}", args.output.display()))?;
    if let Some(path) = &args.lock {
        let mut lock = Lock::read(path)?;
        lock.record(&reference, pulled.manifest_digest);
        lock.write(path)?;
        println!("locked {} in {}", pulled.manifest_digest, path.display());
    }
    println!("wrote {}", args.output.display());
    Ok(ExitCode::SUCCESS)
}

pub fn lineage(args: LineageArgs) -> Result<ExitCode> {
    let reference = parse(&args.reference)?;
    let cache = Cache::default_dir().map(Cache::new);
    let history = match hymes_registry::lineage(&reference, &options(), cache.as_ref()) {
        Ok(history) => history,
        Err(e) => return refused_or_failed(e),
    };
    for (i, generation) in history.generations.iter().enumerate() {
        print!(
            "{}",
            generation_text(
                i,
                &generation.pulled,
                &generation.artifact,
                args.trust.as_deref()
            )?
        );
    }
    if let Some(parent) = history.missing_parent {
        println!("parent {parent}: not in {}", reference.repository);
    }
    Ok(ExitCode::SUCCESS)
}

/// One generation: where it is, what it is, who signed it, and its edits.
fn generation_text(
    index: usize,
    pulled: &Pulled,
    artifact: &Artifact,
    trust: Option<&Path>,
) -> Result<String> {
    let mut out = String::new();
    let tag = pulled
        .manifest
        .annotations
        .get(hymes_registry::VERSION)
        .cloned()
        .unwrap_or_default();
    out.push_str(&format!(
        "{}. {} (version {tag})\n",
        index + 1,
        pulled.reference
    ));
    let mut line = |key: &str, value: String| out.push_str(&format!("   {key:<11}{value}\n"));
    line("artifact", artifact.digest.to_string());
    if let Some(m) = &artifact.manifest {
        line("name", format!("{} {}", m.name, m.version));
        line("parent", m.parent.map_or("none".into(), |d| d.to_string()));
        for edit in &m.lineage {
            line("edit", crate::artifact_cmd::edit_summary(edit));
            for trace in &edit.traces {
                line("", format!("trace {trace}"));
            }
        }
    }
    let signers: Vec<String> = artifact
        .checked_signatures()
        .into_iter()
        .map(|(s, ok)| format!("{}{}", s.key_id, if ok { "" } else { " (DOES NOT VERIFY)" }))
        .collect();
    line(
        "signed by",
        if signers.is_empty() {
            "nobody".into()
        } else {
            signers.join(", ")
        },
    );
    if let Some(dir) = trust {
        let verdict = match crate::artifact_cmd::admit(&pulled.bytes, dir)? {
            Ok(v) => format!("trusted ({})", v.signed_by.join(", ")),
            Err(e) => format!("refused: {e}"),
        };
        line("trust", verdict);
    }
    Ok(out)
}

/// A refused artifact is exit 1 with one line; a registry that could not be used is exit 2.
fn refused_or_failed(e: RegistryError) -> Result<ExitCode> {
    match e {
        RegistryError::DigestMismatch { .. }
        | RegistryError::TooLarge { .. }
        | RegistryError::NotAnArtifact { .. }
        | RegistryError::Artifact(_)
        | RegistryError::Locked { .. } => {
            println!("{e}");
            Ok(ExitCode::from(1))
        }
        other => Err(other.into()),
    }
}
