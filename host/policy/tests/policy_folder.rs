//! Loading policy folders through ONNX Runtime: the good one loads and runs, each bad one gets a
//! typed error naming the problem (run scripts/setup-onnxruntime first, or set ORT_DYLIB_PATH).

use std::path::{Path, PathBuf};

use hymes_policy::policy::{
    GraphError, MANIFEST_FILE, Manifest, ManifestError, Policy, PolicyError, sha256_hex,
};
use hymes_policy::toy::bimodal_demos;
use hymes_policy::train::{
    LanguageConfig, TrainConfig, VELOCITY_FILE, VOCABULARY_FILE, train, write_policy,
};
use hymes_policy::{FieldError, VelocityField, Vocabulary};

fn folder(tag: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("hymes-policy-folder-{tag}-{}", std::process::id()));
    let demos = bimodal_demos(0, 4);
    let config = TrainConfig {
        steps: 2,
        batch: 4,
        hidden: 8,
        layers: 1,
        horizon: 4,
        ..TrainConfig::default()
    };
    write_policy(
        &train(&demos, &config).expect("train"),
        &demos,
        "tiny",
        &dir,
    )
    .expect("write");
    dir
}

fn edit_manifest(dir: &Path, edit: impl FnOnce(&mut Manifest)) {
    let mut m = Manifest::load(dir).expect("manifest");
    edit(&mut m);
    std::fs::write(dir.join(MANIFEST_FILE), m.to_toml()).expect("write");
}

#[test]
fn good_folder_loads_and_runs_batched() {
    let dir = folder("good");
    let mut policy = Policy::load(&dir).unwrap_or_else(|e| panic!("{e}"));
    let n = policy.horizon() * policy.action_dim();
    let mut out = vec![0.0; 3 * n];
    policy
        .velocity(
            &vec![0.1; 3 * n],
            &[0.0, 0.5, 0.9],
            &[0.0, 0.25, 0.5],
            &mut out,
        )
        .expect("run");
    assert!(out.iter().all(|v| v.is_finite()));
    let short = policy.velocity(&vec![0.1; n], &[0.0, 0.5], &[0.0, 0.5], &mut out);
    assert!(matches!(short, Err(FieldError::Shape { what: "x", .. })));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn garbage_graph_is_a_load_error() {
    let dir = folder("garbage");
    let bytes = b"\x08\x07garbage that is no ONNX model";
    std::fs::write(dir.join(VELOCITY_FILE), bytes).expect("write");
    edit_manifest_digest(&dir, bytes);
    match Policy::load(&dir) {
        Err(PolicyError::Graph(GraphError::Load { file, .. })) => {
            assert!(file.ends_with(VELOCITY_FILE))
        }
        other => panic!("expected a graph load error, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}

fn edit_manifest_digest(dir: &Path, bytes: &[u8]) {
    let path = dir.join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&path).expect("read");
    let m = Manifest::parse(&text, &path).expect("parse");
    std::fs::write(&path, text.replace(&m.velocity.sha256, &sha256_hex(bytes))).expect("write");
}

#[test]
fn tampered_graph_is_a_digest_error() {
    let dir = folder("tampered");
    std::fs::write(dir.join(VELOCITY_FILE), b"swapped").expect("write");
    let err = Policy::load(&dir).expect_err("tampered");
    assert!(err.to_string().contains("sha256"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn wrong_input_name_is_named() {
    let dir = folder("name");
    edit_manifest(&dir, |m| m.velocity.x = "noisy_actions".into());
    match Policy::load(&dir) {
        Err(PolicyError::Graph(GraphError::MissingName {
            name, available, ..
        })) => {
            assert_eq!(name, "noisy_actions");
            assert!(available.contains("x"), "{available}");
        }
        other => panic!("expected a missing-name error, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn shape_disagreeing_with_manifest_is_a_signature_error() {
    let dir = folder("shape");
    edit_manifest(&dir, |m| {
        m.actions.horizon = 5;
    });
    match Policy::load(&dir) {
        Err(PolicyError::Graph(GraphError::Signature { name, .. })) => assert_eq!(name, "x"),
        other => panic!("expected a signature error, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A tiny language-conditioned folder (encoder.onnx, vocab.txt and a [language] section).
fn language_folder(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "hymes-policy-folder-words-{tag}-{}",
        std::process::id()
    ));
    let mut demos = bimodal_demos(0, 4);
    for e in &mut demos.episodes {
        e.instruction = Some("go left".into());
    }
    let vocabulary = Vocabulary::from_texts(["go left", "go right"]).expect("vocabulary");
    let config = TrainConfig {
        steps: 2,
        batch: 4,
        hidden: 8,
        layers: 1,
        horizon: 4,
        language: Some(LanguageConfig {
            vocabulary: (0..vocabulary.len() as i64)
                .filter_map(|id| vocabulary.token(id).map(String::from))
                .collect(),
            max_tokens: 3,
            embedding_dim: 2,
            token_dropout: 0.0,
            number_dropout: 0.0,
            stage_label_share: 0.5,
            stage_label_lag: 0,
        }),
        ..TrainConfig::default()
    };
    write_policy(
        &train(&demos, &config).expect("train"),
        &demos,
        "tiny-words",
        &dir,
    )
    .expect("write");
    dir
}

#[test]
fn language_folder_loads_and_encodes_one_instruction_per_episode() {
    let dir = language_folder("good");
    let mut policy = Policy::load(&dir).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(policy.tokens("Go right, go!"), Some(vec![2, 4, 2]));
    let context = policy
        .encode_instructed(&[0.0, 0.5], &["go left", "something new"])
        .expect("encode");
    assert_eq!(context.len(), 2 * policy.context_dim());
    let wrong = policy.encode_instructed(&[0.0, 0.5], &["go left"]);
    assert!(
        matches!(wrong, Err(PolicyError::Instructions { batch: 2, got: 1 })),
        "{wrong:?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn missing_altered_or_malformed_vocabulary_is_refused_naming_it() {
    let dir = language_folder("bad");
    let vocab = dir.join(VOCABULARY_FILE);
    let good = std::fs::read_to_string(&vocab).expect("vocab");
    // Altered: the digest no longer matches.
    std::fs::write(&vocab, good.replace("left", "up")).expect("write");
    let err = Policy::load(&dir).expect_err("altered vocabulary");
    assert!(
        matches!(&err, PolicyError::Manifest(ManifestError::Digest { file, .. }) if file.ends_with(VOCABULARY_FILE)),
        "{err}"
    );
    // Malformed, with a matching digest: the line is named.
    let malformed = "<pad>\n<unk>\ngo\ngo\n";
    std::fs::write(&vocab, malformed).expect("write");
    edit_manifest_with(&dir, |m| {
        if let Some(l) = &mut m.language {
            l.sha256 = sha256_hex(malformed.as_bytes());
        }
    });
    let err = Policy::load(&dir).expect_err("malformed vocabulary");
    assert!(
        err.to_string().contains("vocab.txt")
            && err.to_string().contains("line 4: `go` appears twice"),
        "{err}"
    );
    // Missing.
    std::fs::remove_file(&vocab).expect("remove");
    let err = Policy::load(&dir).expect_err("missing vocabulary");
    assert!(
        matches!(&err, PolicyError::Manifest(ManifestError::Io { path, .. }) if path.ends_with(VOCABULARY_FILE)),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Rewrites the manifest without checking the digests (`Manifest::load` would refuse it).
fn edit_manifest_with(dir: &Path, edit: impl FnOnce(&mut Manifest)) {
    let path = dir.join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&path).expect("manifest");
    let mut m = Manifest::parse(&text, &path).expect("parses");
    edit(&mut m);
    std::fs::write(path, m.to_toml()).expect("write");
}
