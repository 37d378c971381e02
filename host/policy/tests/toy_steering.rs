//! Issue 4 part 7, the bimodal toy: a policy trained on two equally likely modes samples both
//! about equally when unguided, and the guided mode at least 95% of the time when a reach
//! constraint points at it. Trains with candle, exports ONNX, samples through ONNX Runtime
//! (run scripts/setup-onnxruntime first, or set ORT_DYLIB_PATH).

use hymes_policy::policy::Policy;
use hymes_policy::toy::{TOY_MODES, bimodal_demos, toy_mode};
use hymes_policy::train::{LanguageConfig, Mlp, TrainConfig, train, write_policy};
use hymes_policy::{
    Constraint, Episode, Guidance, GuidanceOptions, GuidedSampler, Objective, Rng, Steps, Term,
    TermKind, VelocityField, Vocabulary,
};
use nalgebra::Vector3;

fn config() -> TrainConfig {
    TrainConfig {
        seed: 3,
        steps: 1500,
        batch: 128,
        hidden: 64,
        layers: 2,
        horizon: 4,
        ..TrainConfig::default()
    }
}

fn trained_policy(dir: &std::path::Path) -> (Policy, Mlp) {
    let demos = bimodal_demos(1, 200);
    let trained = train(&demos, &config()).expect("training");
    write_policy(&trained, &demos, "toy-bimodal", dir).expect("write policy");
    let policy = Policy::load(dir).unwrap_or_else(|e| panic!("{e}"));
    (policy, trained.mlp)
}

/// Guidance scale on the raw gradient of R (m^2) in model space. A VLS-normalised gradient
/// (lambda about 6) also picks the mode every time, but its constant push overshoots the target
/// by 4-5 cm; the raw gradient fades as the chunk closes in (about 2 cm, as unguided).
const LAMBDA: f64 = 300.0;

/// Of `n` samples (guided toward mode 0 at `lambda`, when given): the share that went to mode 0
/// and the mean distance of their last point to mode 0's end, metres.
fn share_of_mode0(policy: &mut Policy, n: usize, lambda: Option<f64>) -> (f64, f64) {
    let m = policy.manifest.clone();
    let context = policy.encode(&vec![0.0; n]).expect("encode");
    let adapter = m.adapter(Vector3::zeros());
    let norm = m.action_normalization();
    let target = Vector3::from(TOY_MODES[0]);
    let constraint = Constraint::of([Term::new(TermKind::Reach { target }, Steps::Last)]);
    let objective = Objective {
        constraint: &constraint,
        adapter: &adapter,
        normalization: &norm,
    };
    let chunk = m.actions.horizon * m.actions.dim;
    let mut rng = Rng::new(11);
    let noise: Vec<Vec<f32>> = (0..n).map(|_| rng.normals(chunk)).collect();
    let mut episodes: Vec<Episode<'_>> = (0..n)
        .map(|i| Episode {
            context: &context[i..i + 1],
            noise: &noise[i],
            guidance: lambda.map(|lambda| Guidance {
                objective,
                lambda,
                options: GuidanceOptions::default(),
            }),
            provider: None,
        })
        .collect();
    let mut sampler = GuidedSampler::new(m.sampling.steps, m.sampling.time_convention);
    let samples = sampler.sample(policy, &mut episodes).expect("sample");
    let chunks: Vec<Vec<f64>> = samples.iter().map(|s| norm.denormalize(&s.chunk)).collect();
    let zero: Vec<&Vec<f64>> = chunks.iter().filter(|c| toy_mode(c) == 0).collect();
    let miss: f64 = zero
        .iter()
        .map(|c| (Vector3::new(c[chunk - 3], c[chunk - 2], c[chunk - 1]) - target).norm())
        .sum::<f64>()
        / zero.len().max(1) as f64;
    (zero.len() as f64 / n as f64, miss)
}

#[test]
fn bimodal_toy_unguided_splits_guided_picks_the_mode() {
    let dir = std::env::temp_dir().join(format!("hymes-toy-steering-{}", std::process::id()));
    let (mut policy, mut mlp) = trained_policy(&dir);

    // The exported graph reproduces candle's velocities through ONNX Runtime.
    let (h, d) = (policy.horizon(), policy.action_dim());
    let mut rng = Rng::new(5);
    let batch = 7;
    let x = rng.normals(batch * h * d);
    let time: Vec<f32> = (0..batch).map(|i| i as f32 / batch as f32).collect();
    let context = rng.normals(batch);
    let (mut via_ort, mut via_candle) = (vec![0.0; x.len()], vec![0.0; x.len()]);
    policy
        .velocity(&x, &time, &context, &mut via_ort)
        .expect("ort");
    mlp.velocity(&x, &time, &context, &mut via_candle)
        .expect("candle");
    let worst = via_ort
        .iter()
        .zip(&via_candle)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(worst < 1e-4, "ONNX and candle differ by {worst}");

    let (unguided, _) = share_of_mode0(&mut policy, 300, None);
    assert!(
        (0.35..=0.65).contains(&unguided),
        "unguided share of mode 0: {unguided}"
    );
    let (guided, miss_m) = share_of_mode0(&mut policy, 300, Some(LAMBDA));
    assert!(
        guided >= 0.95,
        "guided share of mode 0: {guided} (unguided {unguided})"
    );
    // Guidance picks the demonstrated mode rather than dragging the chunk somewhere new.
    assert!(
        miss_m < 0.03,
        "guided chunks end {miss_m} m from mode 0's end"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The bimodal toy with words: each episode says where it goes ("go left" to mode 0, "go right"
/// to mode 1). Trained with a language section, the exported encoder tokenizes and embeds the
/// instruction, and the unguided policy follows it; a word it never saw ("upward") reads as
/// `<unk>`, which leaves the choice open (both modes still sampled).
#[test]
fn language_conditioned_toy_follows_the_words() {
    let dir = std::env::temp_dir().join(format!("hymes-toy-language-{}", std::process::id()));
    let mut demos = bimodal_demos(1, 200);
    for (e, episode) in demos.episodes.iter_mut().enumerate() {
        let side = if e % 2 == 0 { "left" } else { "right" };
        episode.instruction = Some(format!("go {side}"));
        episode.sub_instructions = vec![format!("{side}"); episode.actions.len()];
    }
    let vocabulary = Vocabulary::from_texts(["go left", "go right", "upward"]).expect("vocabulary");
    let language = LanguageConfig {
        vocabulary: (0..vocabulary.len() as i64)
            .filter_map(|id| vocabulary.token(id).map(String::from))
            .collect(),
        max_tokens: 4,
        embedding_dim: 8,
        token_dropout: 0.1,
        number_dropout: 0.5,
        stage_label_share: 0.5,
        stage_label_lag: 0,
    };
    let trained = train(
        &demos,
        &TrainConfig {
            language: Some(language),
            ..config()
        },
    )
    .expect("training");
    let manifest = write_policy(&trained, &demos, "toy-words", &dir).expect("write policy");
    let l = manifest.language.as_ref().expect("a [language] section");
    assert_eq!(l.max_tokens, 4);
    assert_eq!(manifest.context_dim(), 1 + 8);
    let mut policy = Policy::load(&dir).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(policy.vocabulary(), Some(&vocabulary));

    let n = 200;
    let share = |policy: &mut Policy, text: &str| -> f64 {
        let m = policy.manifest.clone();
        let norm = m.action_normalization();
        let texts = vec![text; n];
        let context = policy
            .encode_instructed(&vec![0.0; n], &texts)
            .expect("encode");
        let c = m.context_dim();
        let chunk = m.actions.horizon * m.actions.dim;
        let mut rng = Rng::new(11);
        let noise: Vec<Vec<f32>> = (0..n).map(|_| rng.normals(chunk)).collect();
        let mut episodes: Vec<Episode<'_>> = (0..n)
            .map(|i| Episode {
                context: &context[i * c..(i + 1) * c],
                noise: &noise[i],
                guidance: None,
                provider: None,
            })
            .collect();
        let mut sampler = GuidedSampler::new(m.sampling.steps, m.sampling.time_convention);
        let samples = sampler.sample(policy, &mut episodes).expect("sample");
        samples
            .iter()
            .filter(|s| toy_mode(&norm.denormalize(&s.chunk)) == 0)
            .count() as f64
            / n as f64
    };
    let left = share(&mut policy, "Go LEFT.");
    let right = share(&mut policy, "go right");
    let unknown = share(&mut policy, "go upward");
    assert!(left >= 0.9, "\"go left\" went left {left} of the time");
    assert!(right <= 0.1, "\"go right\" went left {right} of the time");
    assert!(
        (0.1..=0.9).contains(&unknown),
        "an unseen word should leave both modes open, went left {unknown} of the time"
    );
    std::fs::remove_dir_all(&dir).ok();
}
