//! Issue 4 part 7, the bimodal toy: a policy trained on two equally likely modes samples both
//! about equally when unguided, and the guided mode at least 95% of the time when a reach
//! constraint points at it. Trains with candle, exports ONNX, samples through ONNX Runtime
//! (run scripts/setup-onnxruntime first, or set ORT_DYLIB_PATH).

use hymes_policy::policy::Policy;
use hymes_policy::toy::{TOY_MODES, bimodal_demos, toy_mode};
use hymes_policy::train::{Mlp, TrainConfig, train, write_policy};
use hymes_policy::{
    Constraint, Episode, Guidance, GuidanceOptions, GuidedSampler, Objective, Rng, Steps, Term,
    TermKind, VelocityField,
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
