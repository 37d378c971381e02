//! The agent's workspace: a copy of the program crate it may edit, made standalone, and beside
//! the sources what it needs to read:
//!
//! | file | what |
//! |---|---|
//! | `PROMPT.md` | the request: what to do, how the edit is judged, the scores, the digest (also on stdin) |
//! | `DIGEST.md` | the failure digest alone ([`crate::digest`]) |
//! | `SDK.md` | the hymes-sdk's module docs, from the SDK the crate builds against (a Python program: the Python SDK's README) |
//! | `Cargo.toml` | the crate's manifest with workspace inheritance resolved and path dependencies absolute, in a `[workspace]` of its own (a Rust crate) |
//!
//! A Python program (a folder with an `app.py` or a `pyproject.toml`, built by `hymes build`) is
//! copied as it is.
//!
//! A crate of a workspace (`plugins/drafts/counting`) inherits its package fields, dependencies,
//! lints and release profile from the workspace's root; the copy spells them out, so it builds
//! where it stands, and takes the root's `Cargo.lock`, so it builds the same dependencies.

use std::path::{Path, PathBuf};

use toml::{Table, Value};

use crate::LearnError;
use crate::error::{read_to_string, write};

/// The prompt's file name in the workspace.
pub const PROMPT_FILE: &str = "PROMPT.md";
/// The failure digest's.
pub const DIGEST_FILE: &str = "DIGEST.md";
/// The SDK docs'.
pub const SDK_FILE: &str = "SDK.md";

/// Files of ours in the workspace, not the program's: not compared, not copied on.
pub const OURS: &[&str] = &[PROMPT_FILE, DIGEST_FILE, SDK_FILE];

fn bad(path: &Path, reason: impl Into<String>) -> LearnError {
    LearnError::Manifest {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn parse_toml(path: &Path) -> Result<Table, LearnError> {
    read_to_string(path)?
        .parse::<Table>()
        .map_err(|e| bad(path, format!("not TOML: {}", e.message())))
}

/// The nearest folder above `crate_dir` whose Cargo.toml has a `[workspace]`.
fn workspace_root(crate_dir: &Path) -> Result<Option<(PathBuf, Table)>, LearnError> {
    for dir in crate_dir.ancestors().skip(1) {
        let manifest = dir.join("Cargo.toml");
        if manifest.is_file() {
            let table = parse_toml(&manifest)?;
            if table.contains_key("workspace") {
                return Ok(Some((dir.to_path_buf(), table)));
            }
        }
    }
    Ok(None)
}

fn is_inherited(v: &Value) -> bool {
    v.as_table()
        .and_then(|t| t.get("workspace"))
        .and_then(Value::as_bool)
        .unwrap_or(false)
}

/// A dependency with its `path` made absolute against `base`.
fn absolute_path(mut dep: Value, base: &Path) -> Value {
    if let Some(t) = dep.as_table_mut()
        && let Some(p) = t.get("path").and_then(Value::as_str)
    {
        let abs = base.join(p);
        let abs = abs.canonicalize().unwrap_or(abs);
        t.insert(
            "path".into(),
            Value::String(abs.to_string_lossy().into_owned()),
        );
    }
    dep
}

/// The crate's manifest, standalone: see the module docs.
pub fn standalone_manifest(crate_dir: &Path) -> Result<String, LearnError> {
    let path = crate_dir.join("Cargo.toml");
    if !path.is_file() {
        return Err(bad(
            crate_dir,
            "has no Cargo.toml: pass the folder of a program crate",
        ));
    }
    let crate_dir = crate_dir
        .canonicalize()
        .map_err(|e| LearnError::io(crate_dir, "resolve", e))?;
    let mut manifest = parse_toml(&path)?;
    let own_root = manifest.contains_key("workspace");
    let root = if own_root {
        None
    } else {
        workspace_root(&crate_dir)?
    };
    let ws = root
        .as_ref()
        .and_then(|(_, t)| t.get("workspace"))
        .and_then(Value::as_table);
    let inherited = |section: &str, key: &str| -> Result<Value, LearnError> {
        ws.and_then(|w| w.get(section))
            .and_then(Value::as_table)
            .and_then(|t| t.get(key))
            .cloned()
            .ok_or_else(|| {
                bad(
                    &path,
                    format!(
                        "{key} = {{ workspace = true }} but no workspace.{section}.{key} above it"
                    ),
                )
            })
    };
    if let Some(package) = manifest.get_mut("package").and_then(Value::as_table_mut) {
        let keys: Vec<String> = package
            .iter()
            .filter(|(_, v)| is_inherited(v))
            .map(|(k, _)| k.clone())
            .collect();
        for k in keys {
            package.insert(k.clone(), inherited("package", &k)?);
        }
    } else {
        return Err(bad(&path, "no [package]: a program is one crate"));
    }
    for section in ["dependencies", "dev-dependencies", "build-dependencies"] {
        let Some(deps) = manifest.get_mut(section).and_then(Value::as_table_mut) else {
            continue;
        };
        let names: Vec<String> = deps.keys().cloned().collect();
        for name in names {
            let Some(dep) = deps.get(&name).cloned() else {
                continue;
            };
            let resolved = if is_inherited(&dep) {
                let base = inherited("dependencies", &name)?;
                let root_dir = root
                    .as_ref()
                    .map(|(d, _)| d.as_path())
                    .unwrap_or(&crate_dir);
                let mut table = match absolute_path(base, root_dir) {
                    Value::String(v) => {
                        let mut t = Table::new();
                        t.insert("version".into(), Value::String(v));
                        t
                    }
                    Value::Table(t) => t,
                    other => {
                        return Err(bad(
                            &path,
                            format!("workspace.dependencies.{name} is {other}, not a table"),
                        ));
                    }
                };
                // The member's own keys (features, optional) add to the workspace's.
                if let Some(own) = dep.as_table() {
                    for (k, v) in own.iter().filter(|(k, _)| *k != "workspace") {
                        if k == "features"
                            && let (Some(Value::Array(mine)), Some(theirs)) =
                                (table.get_mut("features"), v.as_array())
                        {
                            mine.extend(theirs.iter().cloned());
                            continue;
                        }
                        table.insert(k.clone(), v.clone());
                    }
                }
                Value::Table(table)
            } else {
                absolute_path(dep, &crate_dir)
            };
            deps.insert(name, resolved);
        }
    }
    if manifest.get("lints").is_some_and(is_inherited) {
        let lints = ws.and_then(|w| w.get("lints")).cloned().ok_or_else(|| {
            bad(
                &path,
                "lints.workspace = true but no workspace.lints above it",
            )
        })?;
        manifest.insert("lints".into(), lints);
    }
    if !manifest.contains_key("profile")
        && let Some(profile) = root.as_ref().and_then(|(_, t)| t.get("profile"))
    {
        manifest.insert("profile".into(), profile.clone());
    }
    if !own_root {
        manifest.insert("workspace".into(), Value::Table(Table::new()));
    }
    let text = toml::to_string(&manifest).map_err(|e| bad(&path, e.to_string()))?;
    Ok(format!(
        "# Made standalone by hymes learn: workspace inheritance resolved, path dependencies \
         absolute.\n{text}"
    ))
}

/// The Cargo.lock the crate builds with: its own, else its workspace root's.
fn lock_file(crate_dir: &Path) -> Result<Option<PathBuf>, LearnError> {
    let own = crate_dir.join("Cargo.lock");
    if own.is_file() {
        return Ok(Some(own));
    }
    let dir = crate_dir
        .canonicalize()
        .map_err(|e| LearnError::io(crate_dir, "resolve", e))?;
    Ok(workspace_root(&dir)?
        .map(|(root, _)| root.join("Cargo.lock"))
        .filter(|p| p.is_file()))
}

fn skipped(name: &str) -> bool {
    name == "target" || name == "__pycache__" || name.starts_with('.') || OURS.contains(&name)
}

/// The language a program folder is written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Language {
    /// A program crate (a Cargo.toml), built by cargo for wasm32-wasip2.
    Rust,
    /// A Python program (an `app.py` or a `pyproject.toml`, no Cargo.toml), built with
    /// componentize-py.
    Python,
}

/// What `dir` holds, or why it is no program.
pub fn language(dir: &Path) -> Result<Language, LearnError> {
    if dir.join("Cargo.toml").is_file() {
        Ok(Language::Rust)
    } else if dir.join("app.py").is_file() || dir.join("pyproject.toml").is_file() {
        Ok(Language::Python)
    } else {
        Err(bad(
            dir,
            "has no Cargo.toml, app.py or pyproject.toml: pass the folder of a program crate or \
             of a Python program",
        ))
    }
}

/// Copy the program at `from` to `to` (which must not exist): a crate made standalone
/// ([`copy_crate`]), a Python program as it is.
pub fn copy_program(from: &Path, to: &Path) -> Result<(), LearnError> {
    match language(from)? {
        Language::Rust => copy_crate(from, to),
        Language::Python => copy_tree(from, to),
    }
}

/// The Python SDK's README, for a Python program's agent.
const PYTHON_SDK_DOCS: &str = include_str!("../../../sdk/python/README.md");

fn copy_tree(from: &Path, to: &Path) -> Result<(), LearnError> {
    std::fs::create_dir_all(to).map_err(|e| LearnError::io(to, "create", e))?;
    let entries = std::fs::read_dir(from).map_err(|e| LearnError::io(from, "list", e))?;
    for entry in entries {
        let entry = entry.map_err(|e| LearnError::io(from, "list", e))?;
        let name = entry.file_name();
        let name_text = name.to_string_lossy();
        if skipped(&name_text) {
            continue;
        }
        let kind = entry
            .file_type()
            .map_err(|e| LearnError::io(entry.path(), "stat", e))?;
        let (src, dst) = (entry.path(), to.join(&name));
        if kind.is_dir() {
            copy_tree(&src, &dst)?;
        } else if kind.is_file() {
            std::fs::copy(&src, &dst).map_err(|e| LearnError::io(&src, "copy", e))?;
        }
        // Links are not followed: an agent's link must not pull files from elsewhere.
    }
    Ok(())
}

/// Copy the program crate at `from` to `to` (which must not exist), standalone.
pub fn copy_crate(from: &Path, to: &Path) -> Result<(), LearnError> {
    let manifest = standalone_manifest(from)?;
    let lock = lock_file(from)?;
    copy_tree(from, to)?;
    write(&to.join("Cargo.toml"), manifest)?;
    if let Some(lock) = lock {
        std::fs::copy(&lock, to.join("Cargo.lock"))
            .map_err(|e| LearnError::io(&lock, "copy", e))?;
    }
    Ok(())
}

/// Every file of the program (ours and build output left out), relative path -> bytes.
pub fn program_files(dir: &Path) -> Result<Vec<(String, Vec<u8>)>, LearnError> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<(String, Vec<u8>)>) -> Result<(), LearnError> {
        let entries = std::fs::read_dir(dir).map_err(|e| LearnError::io(dir, "list", e))?;
        for entry in entries {
            let entry = entry.map_err(|e| LearnError::io(dir, "list", e))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if skipped(&name) || name == "Cargo.lock" {
                continue;
            }
            let path = entry.path();
            if path.is_dir() {
                walk(root, &path, out)?;
            } else if path.is_file() {
                let rel = path
                    .strip_prefix(root)
                    .unwrap_or(&path)
                    .to_string_lossy()
                    .into_owned();
                let bytes = std::fs::read(&path).map_err(|e| LearnError::io(&path, "read", e))?;
                out.push((rel, bytes));
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out)?;
    out.sort();
    Ok(out)
}

/// The files that differ between two program folders.
pub fn changed_files(a: &Path, b: &Path) -> Result<Vec<String>, LearnError> {
    let (a, b) = (program_files(a)?, program_files(b)?);
    let mut names: Vec<&String> = a.iter().chain(&b).map(|(n, _)| n).collect();
    names.sort();
    names.dedup();
    Ok(names
        .into_iter()
        .filter(|n| {
            a.iter().find(|(m, _)| m == *n).map(|(_, x)| x)
                != b.iter().find(|(m, _)| m == *n).map(|(_, x)| x)
        })
        .cloned()
        .collect())
}

/// The module docs (`//!` lines) of the hymes-sdk the crate at `dir` depends on, as Markdown;
/// for a Python program, the Python SDK's README.
pub fn sdk_docs(dir: &Path) -> Result<String, LearnError> {
    if language(dir)? == Language::Python {
        return Ok(PYTHON_SDK_DOCS.to_string());
    }
    let manifest = parse_toml(&dir.join("Cargo.toml"))?;
    let sdk = manifest
        .get("dependencies")
        .and_then(|d| d.get("hymes-sdk"))
        .and_then(|d| d.get("path"))
        .and_then(Value::as_str)
        .map(PathBuf::from);
    let Some(sdk) = sdk else {
        return Ok(
            "The crate names no hymes-sdk by path: see the hymes-sdk crate's docs.\n".into(),
        );
    };
    let src = sdk.join("src");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&src)
        .map_err(|e| LearnError::io(&src, "list", e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "rs"))
        .collect();
    files.sort();
    // lib.rs first: the crate's own docs.
    files.sort_by_key(|p| p.file_name().is_none_or(|n| n != "lib.rs"));
    let mut out = format!(
        "# hymes-sdk\n\nThe SDK's module docs; its source is {}.\n",
        src.display()
    );
    for f in files {
        let text = read_to_string(&f)?;
        let docs: Vec<&str> = text
            .lines()
            .map_while(|l| l.trim_start().strip_prefix("//!"))
            .map(|l| l.strip_prefix(' ').unwrap_or(l))
            .collect();
        if docs.is_empty() {
            continue;
        }
        let name = f.file_name().map(|n| n.to_string_lossy().into_owned());
        out.push_str(&format!("\n## {}\n\n", name.unwrap_or_default()));
        for l in docs {
            out.push_str(l);
            out.push('\n');
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    #[test]
    fn a_workspace_member_is_made_standalone() {
        let text = standalone_manifest(&repo().join("plugins/drafts/counting")).unwrap();
        let t: Table = text.parse().unwrap();
        assert_eq!(
            t["package"]["name"].as_str(),
            Some("hymes-plugin-counting-draft")
        );
        assert_eq!(t["package"]["edition"].as_str(), Some("2024"));
        let sdk = t["dependencies"]["hymes-sdk"]["path"].as_str().unwrap();
        assert!(
            Path::new(sdk).is_absolute() && Path::new(sdk).join("src/lib.rs").is_file(),
            "{sdk}"
        );
        assert!(t["lints"]["rust"].get("unsafe_code").is_some());
        assert!(t["workspace"].as_table().unwrap().is_empty());
        assert!(t["profile"]["release"].get("opt-level").is_some());
    }

    #[test]
    fn a_copy_has_the_lock_and_sdk_docs_and_no_build_output() {
        let to = std::env::temp_dir().join(format!("hymes-learn-ws-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&to);
        copy_crate(&repo().join("plugins/drafts/observe-pick"), &to).unwrap();
        assert!(to.join("Cargo.lock").is_file());
        assert!(to.join("src/lib.rs").is_file());
        assert!(!to.join("target").exists());
        let docs = sdk_docs(&to).unwrap();
        assert!(
            docs.contains("# hymes-sdk") && docs.contains("export_program!"),
            "{docs}"
        );
        assert_eq!(changed_files(&to, &to).unwrap(), Vec::<String>::new());
        // A copy of the copy is the same program.
        let again = to.with_extension("again");
        let _ = std::fs::remove_dir_all(&again);
        copy_crate(&to, &again).unwrap();
        assert_eq!(changed_files(&to, &again).unwrap(), Vec::<String>::new());
        std::fs::write(again.join("src/lib.rs"), "changed").unwrap();
        assert_eq!(
            changed_files(&to, &again).unwrap(),
            vec!["src/lib.rs".to_string()]
        );
    }

    #[test]
    fn not_a_crate_is_refused_by_name() {
        let e = standalone_manifest(&repo().join("host/learn/src")).unwrap_err();
        assert!(e.to_string().contains("has no Cargo.toml"), "{e}");
    }
}
