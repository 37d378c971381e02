//! The bundled programs: plugins/ built, packed with their manifests and embedded in the binary,
//! so `hymes bench` and `hymes run` work from any directory and after `cargo install` without
//! building anything.
//!
//! Each crate of plugins/ has a `manifest.toml` beside its Cargo.toml (name, version, interface,
//! the `tasks` it serves: task ids or families, its lineage). `scripts/pack-bundled` builds every
//! crate with `hymes build` (paths remapped, so the bytes do not depend on the checkout's
//! location), packs it with [`pack_plugins`] (a refined program's `parent` is the digest of its
//! first draft in `plugins/drafts/<same dir>`) and writes the artifacts to `host/eval/bundled/`,
//! which this module embeds. A test (`host/cli/tests/bundled.rs`) rebuilds plugins/ and fails
//! when an embedded artifact is not that build packed, so they cannot go stale silently.
//!
//! Which program serves a task is the manifests' word: among the bundled programs whose `tasks`
//! name the task (by id or family, [`crate::serves`]), the one no other of them names as its
//! parent (the newest in the lineage). Its first draft P(0), for the ablation, is its parent.

use std::path::Path;
use std::sync::OnceLock;

use hymes_arena::Task;
use hymes_artifact::{Artifact, Digest, Manifest};

use crate::EvalError;
use crate::load::Candidate;

/// The packed artifacts `scripts/pack-bundled` writes, by file name (`<manifest name>.wasm`).
const FILES: [(&str, &[u8]); 11] = [
    ("counting.wasm", include_bytes!("../bundled/counting.wasm")),
    (
        "counting-draft.wasm",
        include_bytes!("../bundled/counting-draft.wasm"),
    ),
    ("lift.wasm", include_bytes!("../bundled/lift.wasm")),
    (
        "microwave.wasm",
        include_bytes!("../bundled/microwave.wasm"),
    ),
    (
        "microwave-draft.wasm",
        include_bytes!("../bundled/microwave-draft.wasm"),
    ),
    (
        "observe-pick.wasm",
        include_bytes!("../bundled/observe-pick.wasm"),
    ),
    (
        "observe-pick-draft.wasm",
        include_bytes!("../bundled/observe-pick-draft.wasm"),
    ),
    ("put-back.wasm", include_bytes!("../bundled/put-back.wasm")),
    (
        "put-back-draft.wasm",
        include_bytes!("../bundled/put-back-draft.wasm"),
    ),
    ("transfer.wasm", include_bytes!("../bundled/transfer.wasm")),
    (
        "transfer-draft.wasm",
        include_bytes!("../bundled/transfer-draft.wasm"),
    ),
];

/// One bundled program: a packed artifact and what its manifest says.
#[derive(Debug, Clone, PartialEq)]
pub struct BundledProgram {
    /// Its file name, `<manifest name>.wasm` (reports and traces name it so).
    pub file: String,
    pub bytes: Vec<u8>,
    pub manifest: Manifest,
    /// The artifact's content digest (what a child's manifest names as `parent`).
    pub digest: Digest,
}

impl BundledProgram {
    /// As a program to load.
    pub fn candidate(&self) -> Candidate {
        Candidate::new(self.file.clone(), self.bytes.clone())
    }
}

/// A set of packed programs, each serving the tasks its manifest names.
#[derive(Debug, Clone, PartialEq)]
pub struct Bundled {
    programs: Vec<BundledProgram>,
}

/// The programs embedded in this binary (read once).
pub fn bundled() -> Result<&'static Bundled, EvalError> {
    static READ: OnceLock<Result<Bundled, String>> = OnceLock::new();
    READ.get_or_init(|| {
        Bundled::from_artifacts(
            FILES
                .iter()
                .map(|(file, bytes)| (file.to_string(), bytes.to_vec()))
                .collect(),
        )
        .map_err(|e| e.to_string())
    })
    .as_ref()
    .map_err(|e| EvalError::Bundled(e.clone()))
}

impl Bundled {
    /// Packed artifacts by file name; each must carry a manifest, and no two the same name.
    pub fn from_artifacts(files: Vec<(String, Vec<u8>)>) -> Result<Bundled, EvalError> {
        let mut programs: Vec<BundledProgram> = Vec::with_capacity(files.len());
        for (file, bytes) in files {
            let artifact = Artifact::read(&bytes).map_err(|e| {
                EvalError::Bundled(format!("{file} is not a readable artifact: {e}"))
            })?;
            let manifest = artifact.manifest.ok_or_else(|| {
                EvalError::Bundled(format!("{file} carries no manifest: pack it"))
            })?;
            if let Some(other) = programs.iter().find(|p| p.manifest.name == manifest.name) {
                return Err(EvalError::Bundled(format!(
                    "{file} and {} are both named {:?}",
                    other.file, manifest.name
                )));
            }
            programs.push(BundledProgram {
                file,
                bytes,
                manifest,
                digest: artifact.digest,
            });
        }
        Ok(Bundled { programs })
    }

    /// Every program, in file order.
    pub fn programs(&self) -> &[BundledProgram] {
        &self.programs
    }

    /// The program that serves `task`: of those whose manifest names it, the one no other of
    /// them names as its parent.
    pub fn serving(&self, task: &Task) -> Result<&BundledProgram, EvalError> {
        let named: Vec<&BundledProgram> = self
            .programs
            .iter()
            .filter(|p| crate::serves(&p.manifest.tasks, task))
            .collect();
        let newest: Vec<&BundledProgram> = named
            .iter()
            .copied()
            .filter(|p| {
                !named
                    .iter()
                    .any(|q| q.manifest.parent.as_ref() == Some(&p.digest))
            })
            .collect();
        match newest.as_slice() {
            [one] => Ok(one),
            [] => Err(EvalError::Serving(format!(
                "no bundled program serves {} (family {}): pass --program",
                task.id,
                crate::family(task)
            ))),
            many => Err(EvalError::Serving(format!(
                "bundled programs {} all serve {} and none is the others' parent",
                many.iter()
                    .map(|p| p.file.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
                task.id
            ))),
        }
    }

    /// The first draft P(0) of the program serving `task`: its parent among the bundled ones.
    pub fn draft_serving(&self, task: &Task) -> Result<&BundledProgram, EvalError> {
        let refined = self.serving(task)?;
        let parent = refined.manifest.parent.as_ref().ok_or_else(|| {
            EvalError::Serving(format!(
                "{} (serving {}) names no parent: it has no first draft",
                refined.file, task.id
            ))
        })?;
        self.programs
            .iter()
            .find(|p| &p.digest == parent)
            .ok_or_else(|| {
                EvalError::Serving(format!(
                    "{} names its parent {parent}, which is not among the bundled programs",
                    refined.file
                ))
            })
    }

    /// The program whose bytes have this sha256 (hex, as reports and traces give it).
    pub fn by_sha256(&self, hex: &str) -> Option<&BundledProgram> {
        let hex = hex
            .trim()
            .trim_start_matches("sha256:")
            .to_ascii_lowercase();
        self.programs
            .iter()
            .find(|p| hymes_policy::policy::sha256_hex(&p.bytes) == hex)
    }
}

/// A crate of plugins/ and the manifest it is packed with.
#[derive(Debug, Clone, PartialEq)]
pub struct PluginCrate {
    /// Its folder, relative to plugins/ (`counting`, `drafts/counting`).
    pub dir: String,
    /// Its `manifest.toml`.
    pub manifest: Manifest,
}

/// The member crates of `plugins` (its Cargo.toml's `workspace.members`, in order), each with its
/// `manifest.toml`.
pub fn plugin_crates(plugins: &Path) -> Result<Vec<PluginCrate>, EvalError> {
    let read = |path: &Path| {
        std::fs::read_to_string(path)
            .map_err(|e| EvalError::Bundled(format!("cannot read {}: {e}", path.display())))
    };
    let workspace = plugins.join("Cargo.toml");
    let text = read(&workspace)?;
    let value: toml::Value = toml::from_str(&text)
        .map_err(|e| EvalError::Bundled(format!("{}: {e}", workspace.display())))?;
    let members = value
        .get("workspace")
        .and_then(|w| w.get("members"))
        .and_then(|m| m.as_array())
        .ok_or_else(|| {
            EvalError::Bundled(format!("{} has no workspace.members", workspace.display()))
        })?;
    let mut out = Vec::with_capacity(members.len());
    for member in members {
        let dir = member.as_str().ok_or_else(|| {
            EvalError::Bundled(format!(
                "{}: a member that is not a string",
                workspace.display()
            ))
        })?;
        let path = plugins.join(dir).join("manifest.toml");
        let manifest = Manifest::from_toml(&read(&path)?)
            .map_err(|e| EvalError::Bundled(format!("{}: {e}", path.display())))?;
        out.push(PluginCrate {
            dir: dir.to_string(),
            manifest,
        });
    }
    Ok(out)
}

/// Packs every crate of `plugins` with its manifest, the component of each from `component`
/// (its built `.wasm`); a refined program's `parent` is set to the digest of its first draft
/// (`drafts/<dir>`). Returns `(<manifest name>.wasm, artifact)` in plugins/'s member order.
pub fn pack_plugins(
    plugins: &Path,
    component: impl Fn(&PluginCrate) -> Result<Vec<u8>, String>,
) -> Result<Vec<(String, Vec<u8>)>, EvalError> {
    let crates = plugin_crates(plugins)?;
    let pack = |c: &PluginCrate, parent: Option<Digest>| -> Result<(String, Vec<u8>), EvalError> {
        let bytes = component(c)
            .map_err(|e| EvalError::Bundled(format!("no component for {}: {e}", c.dir)))?;
        let mut manifest = c.manifest.clone();
        manifest.parent = parent;
        let (packed, _) = hymes_artifact::pack(&bytes, &manifest)
            .map_err(|e| EvalError::Bundled(format!("cannot pack {}: {e}", c.dir)))?;
        Ok((format!("{}.wasm", manifest.name), packed))
    };
    let mut drafts = Vec::new();
    for c in crates.iter().filter(|c| c.dir.starts_with("drafts/")) {
        let (file, bytes) = pack(c, None)?;
        let digest =
            Digest::of_artifact(&bytes).map_err(|e| EvalError::Bundled(format!("{file}: {e}")))?;
        drafts.push((c.dir.clone(), file, bytes, digest));
    }
    let mut out = Vec::with_capacity(crates.len());
    for c in &crates {
        if let Some((_, file, bytes, _)) = drafts.iter().find(|d| d.0 == c.dir) {
            out.push((file.clone(), bytes.clone()));
            continue;
        }
        let parent = drafts
            .iter()
            .find(|d| d.0 == format!("drafts/{}", c.dir))
            .map(|d| d.3);
        out.push(pack(c, parent)?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hymes_arena::registry;

    fn embedded(file: &str) -> (String, Vec<u8>) {
        let (name, bytes) = FILES
            .iter()
            .find(|(f, _)| *f == file)
            .expect("an embedded file");
        (name.to_string(), bytes.to_vec())
    }

    fn counting_task() -> Task {
        registry()
            .into_iter()
            .find(|t| crate::family(t) == "counting")
            .expect("a counting task")
    }

    #[test]
    fn bytes_that_are_no_packed_artifact_are_refused_naming_the_file() {
        let e = Bundled::from_artifacts(vec![("junk.wasm".into(), b"not wasm".to_vec())])
            .expect_err("junk");
        assert!(
            e.to_string()
                .contains("junk.wasm is not a readable artifact"),
            "{e}"
        );
        let e = Bundled::from_artifacts(vec![embedded("lift.wasm"), embedded("lift.wasm")])
            .expect_err("twice");
        assert!(e.to_string().contains("both named \"lift\""), "{e}");
    }

    #[test]
    fn a_task_no_manifest_names_has_no_program() {
        let only_lift = Bundled::from_artifacts(vec![embedded("lift.wasm")]).expect("lift");
        let e = only_lift
            .serving(&counting_task())
            .expect_err("nothing serves it");
        assert!(
            e.to_string().contains("no bundled program serves")
                && e.to_string().contains("counting"),
            "{e}"
        );
    }

    #[test]
    fn the_refined_program_serves_and_its_parent_is_the_draft() {
        let task = counting_task();
        let both = Bundled::from_artifacts(vec![
            embedded("counting-draft.wasm"),
            embedded("counting.wasm"),
        ])
        .expect("both");
        assert_eq!(both.serving(&task).expect("serves").file, "counting.wasm");
        assert_eq!(
            both.draft_serving(&task).expect("a draft").file,
            "counting-draft.wasm"
        );
        // Without its draft the refined program still serves (its parent is simply elsewhere),
        // but the ablation cannot find P(0).
        let refined = Bundled::from_artifacts(vec![embedded("counting.wasm")]).expect("one");
        assert_eq!(
            refined.serving(&task).expect("serves").file,
            "counting.wasm"
        );
        let e = refined.draft_serving(&task).expect_err("no draft");
        assert!(
            e.to_string().contains("not among the bundled programs"),
            "{e}"
        );
        // The draft alone names no parent.
        let draft = Bundled::from_artifacts(vec![embedded("counting-draft.wasm")]).expect("one");
        let e = draft.draft_serving(&task).expect_err("no parent");
        assert!(e.to_string().contains("names no parent"), "{e}");
    }

    #[test]
    fn two_programs_serving_a_task_with_no_lineage_between_them_are_an_error() {
        let (_, bytes) = embedded("counting.wasm");
        let mut manifest = Artifact::read(&bytes)
            .expect("reads")
            .manifest
            .expect("a manifest");
        manifest.name = "counting-fork".into();
        manifest.parent = None;
        let (fork, _) = hymes_artifact::pack(&bytes, &manifest).expect("repacks");
        let two = Bundled::from_artifacts(vec![
            embedded("counting.wasm"),
            ("counting-fork.wasm".into(), fork),
        ])
        .expect("two");
        let e = two.serving(&counting_task()).expect_err("ambiguous");
        assert!(
            e.to_string()
                .contains("counting.wasm, counting-fork.wasm all serve"),
            "{e}"
        );
    }

    #[test]
    fn a_bundled_program_is_found_by_its_sha256() {
        let all = bundled().expect("embedded");
        let p = &all.programs()[0];
        let hex = hymes_policy::policy::sha256_hex(&p.bytes);
        assert_eq!(
            all.by_sha256(&format!("sha256:{}", hex.to_uppercase())),
            Some(p)
        );
        assert_eq!(all.by_sha256("00"), None);
    }
}
