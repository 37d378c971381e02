use super::*;

const DIGEST: &str = "0000000000000000000000000000000000000000000000000000000000000000";

fn valid() -> String {
    format!(
        r#"
format = "hymes-policy/1"
name = "test"

[actions]
space = "ee-delta"
horizon = 2
dim = 7
delta_scale_m = 0.01
gripper = {{ index = 6, closed = 1.0, open = -1.0 }}

[sampling]
steps = 10
time_convention = "noise-at-one"

[observation]
dim = 2

[normalization]
action_mean = [0, 0, 0, 0, 0, 0, 0]
action_std = [1, 1, 1, 1, 1, 1, 1]
observation_mean = [0, 0]
observation_std = [1, 2]

[velocity]
file = "velocity.onnx"
sha256 = "{DIGEST}"
x = "x"
time = "time"
context = "context"
output = "velocity"
"#
    )
}

fn parse(text: &str) -> Result<Manifest, ManifestError> {
    Manifest::parse(text, Path::new("policy.toml"))
}

fn invalid_field(text: &str) -> String {
    match parse(text) {
        Err(ManifestError::Invalid { field, .. }) => field,
        other => panic!("expected an invalid-field error, got {other:?}"),
    }
}

#[test]
fn valid_manifest_parses_and_round_trips() {
    let m = parse(&valid()).expect("valid");
    assert_eq!(m.actions.space, ActionSpace::EeDelta);
    assert_eq!(m.sampling.time_convention, TimeConvention::NoiseAtOne);
    assert_eq!(m.context_dim(), 2);
    assert_eq!(parse(&m.to_toml()).expect("round trip"), m);
    assert!(matches!(
        m.adapter(Vector3::zeros()),
        ActionAdapter::EeDelta(EeDelta { scale: 0.01, .. })
    ));
}

#[test]
fn malformed_toml_and_unknown_fields_are_parse_errors() {
    assert!(matches!(
        parse("format = "),
        Err(ManifestError::Parse { .. })
    ));
    let unknown = valid().replace("name = \"test\"", "name = \"test\"\nspeed = 3");
    let err = parse(&unknown).expect_err("unknown field");
    assert!(err.to_string().contains("speed"), "{err}");
    let space = valid().replace("\"ee-delta\"", "\"cartesian\"");
    assert!(matches!(parse(&space), Err(ManifestError::Parse { .. })));
}

#[test]
fn other_format_is_named() {
    let err = parse(&valid().replace("hymes-policy/1", "hymes-policy/9")).expect_err("format");
    assert!(matches!(&err, ManifestError::Format { found, .. } if found == "hymes-policy/9"));
}

#[test]
fn bad_values_name_their_field() {
    assert_eq!(
        invalid_field(&valid().replace("horizon = 2", "horizon = 0")),
        "actions.horizon"
    );
    assert_eq!(
        invalid_field(&valid().replace("steps = 10", "steps = 0")),
        "sampling.steps"
    );
    assert_eq!(
        invalid_field(&valid().replace("dim = 7", "dim = 2")),
        "actions.dim"
    );
    assert_eq!(
        invalid_field(&valid().replace("index = 6", "index = 7")),
        "actions.gripper.index"
    );
    assert_eq!(
        invalid_field(&valid().replace("delta_scale_m = 0.01", "delta_scale_m = -1.0")),
        "actions.delta_scale_m"
    );
    assert_eq!(
        invalid_field(&valid().replace("observation_std = [1, 2]", "observation_std = [1, 0]")),
        "normalization.observation"
    );
    assert_eq!(
        invalid_field(&valid().replace("action_mean = [0, 0, 0, 0, 0, 0, 0]", "action_mean = [0]")),
        "normalization.action"
    );
    assert_eq!(
        invalid_field(&valid().replace("\"velocity.onnx\"", "\"../velocity.onnx\"")),
        "velocity"
    );
    assert_eq!(invalid_field(&valid().replace(DIGEST, "abc")), "velocity");
}

#[test]
fn load_checks_files_and_digests() {
    let dir = std::env::temp_dir().join(format!("hymes-manifest-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    assert!(matches!(
        Manifest::load(&dir.join("nowhere")),
        Err(ManifestError::Io { .. })
    ));
    std::fs::write(dir.join(MANIFEST_FILE), valid()).expect("write");
    // The graph is missing.
    assert!(matches!(
        Manifest::load(&dir),
        Err(ManifestError::Io { .. })
    ));
    // The graph is there but is not what the manifest hashed.
    std::fs::write(dir.join("velocity.onnx"), b"not a graph").expect("write");
    match Manifest::load(&dir) {
        Err(ManifestError::Digest { actual, .. }) => assert_eq!(actual, sha256_hex(b"not a graph")),
        other => panic!("expected a digest error, got {other:?}"),
    }
    let fixed = valid().replace(DIGEST, &sha256_hex(b"not a graph"));
    std::fs::write(dir.join(MANIFEST_FILE), fixed).expect("write");
    assert!(Manifest::load(&dir).is_ok());
    std::fs::remove_dir_all(&dir).ok();
}

fn with_language(encoder: bool, language: &str) -> String {
    let encoder = if encoder {
        format!(
            "[encoder]\nfile = \"encoder.onnx\"\nsha256 = \"{DIGEST}\"\ninput = \"observation\"\noutput = \"context\"\ncontext_dim = 10\n\n"
        )
    } else {
        String::new()
    };
    valid().replace("[velocity]", &format!("{encoder}{language}\n[velocity]"))
}

#[test]
fn language_section_parses_and_pins_its_vocabulary() {
    let text = with_language(
        true,
        &format!(
            "[language]\nvocabulary = \"vocab.txt\"\nsha256 = \"{DIGEST}\"\nmax_tokens = 8\ninput = \"tokens\"\n"
        ),
    );
    let m = parse(&text).expect("valid");
    let l = m.language.as_ref().expect("language");
    assert_eq!((l.max_tokens, l.input.as_str()), (8, "tokens"));
    assert!(m.graphs().contains(&("vocab.txt", DIGEST)));
    assert_eq!(parse(&m.to_toml()).expect("round trip"), m);
}

#[test]
fn bad_language_sections_name_the_field() {
    let section = |vocabulary: &str, max_tokens: usize, input: &str| {
        format!(
            "[language]\nvocabulary = \"{vocabulary}\"\nsha256 = \"{DIGEST}\"\nmax_tokens = {max_tokens}\ninput = \"{input}\"\n"
        )
    };
    assert_eq!(
        invalid_field(&with_language(false, &section("vocab.txt", 8, "tokens"))),
        "language"
    );
    assert_eq!(
        invalid_field(&with_language(true, &section("vocab.txt", 0, "tokens"))),
        "language.max_tokens"
    );
    assert_eq!(
        invalid_field(&with_language(true, &section("../vocab.txt", 8, "tokens"))),
        "language"
    );
    assert_eq!(
        invalid_field(&with_language(
            true,
            &section("vocab.txt", 8, "observation")
        )),
        "language.input"
    );
}
