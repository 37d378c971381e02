//! One chunk's sampling through ONNX Runtime, unguided vs guided with the same model and inputs,
//! and the velocity-field call itself. Run: `cargo bench -p hymes-policy --bench sampling`
//! (after scripts/setup-onnxruntime). Figures: host/policy/BENCHMARKS.md.
//!
//! Three models, 10 Euler steps, chunks of horizon 8:
//! - `arena-policy`: the committed arena policy itself (host/policy/assets/arena-policy: an MLP of
//!   3 x 256 over SO-101 joint positions), the model `hymes bench` runs;
//! - `so101`: a smaller synthetic MLP of 3 x 128 (random weights: timing does not depend on them)
//!   over the same 6 joint positions, a 128-number observation;
//! - `ee-delta`: the 3 x 128 MLP over 7 numbers, LIBERO style.
//!
//! In the joint spaces guidance goes through the SO-101 kinematics and Jacobian at every step.
//! Guided runs steer with reach + keep-above + gripper terms and VLS's options. Under
//! `cargo bench` the two sampling benchmarks are also timed in alternating pairs and the ratio
//! printed (`sample_chunk/<model>/paired`).

use criterion::{Criterion, criterion_group, criterion_main};
use hymes_policy::policy::{ActionSpace, Gripper, Policy};
use hymes_policy::train::{DEMOS_FORMAT, Demos, Mlp, MlpShape, TrainConfig, Trained, write_policy};
use hymes_policy::{
    Constraint, Episode, GripperState, Guidance, GuidanceOptions, GuidedSampler, Normalization,
    Objective, ObjectiveScratch, Rng, Steps, Term, TermKind, VelocityField,
};
use nalgebra::Vector3;
use std::hint::black_box;
use std::time::Instant;

const HORIZON: usize = 8;
const OBS: usize = 128;

fn policy(space: ActionSpace, dim: usize) -> Policy {
    let dir = std::env::temp_dir().join(format!(
        "hymes-bench-policy-{space:?}-{}",
        std::process::id()
    ));
    let shape = MlpShape {
        horizon: HORIZON,
        action_dim: dim,
        context_dim: OBS,
        frequencies: 6,
        hidden: 128,
        layers: 3,
    };
    let mut rng = Rng::new(1);
    let mlp = Mlp::new(shape, &mut rng).expect("mlp");
    let mut actions = Normalization::identity(dim);
    actions.std = vec![0.3; dim];
    let trained = Trained {
        mlp,
        embedding: None,
        losses: vec![1.0, 0.5],
        actions,
        observations: Normalization::identity(OBS),
        config: TrainConfig {
            horizon: HORIZON,
            ..TrainConfig::default()
        },
    };
    let demos = Demos {
        format: DEMOS_FORMAT.into(),
        action_space: space,
        action_dim: dim,
        observation_dim: OBS,
        delta_scale_m: None,
        gripper: (space == ActionSpace::EeDelta).then_some(Gripper {
            index: 6,
            closed: 1.0,
            open: -1.0,
        }),
        episodes: vec![],
    };
    write_policy(&trained, &demos, "bench", &dir).expect("write policy");
    Policy::load(&dir).unwrap_or_else(|e| panic!("{e}"))
}

/// Runs of each kind in the paired comparison.
const PAIRED_RUNS: usize = 1000;

/// Unguided and guided sampling timed in alternation (the order flipping every pair), medians
/// printed: on a shared machine the load drifts between criterion's two benchmarks, within a
/// pair it is nearly the same for both, so this ratio is the steadier one.
fn paired<R>(label: &str, runs: usize, mut sample: impl FnMut(bool) -> R) {
    let mut times = [Vec::with_capacity(runs), Vec::with_capacity(runs)];
    for i in 0..runs {
        for guided in [i % 2 == 1, i % 2 == 0] {
            let start = Instant::now();
            black_box(sample(guided));
            times[usize::from(guided)].push(start.elapsed().as_secs_f64() * 1e6);
        }
    }
    let [unguided, guided] = times.map(|mut t| {
        t.sort_by(f64::total_cmp);
        t[t.len() / 2]
    });
    println!(
        "sample_chunk/{label}/paired: unguided {unguided:.1} µs, guided {guided:.1} µs, \
         {:.3}x (medians of {runs} alternating runs each)",
        guided / unguided
    );
}

fn bench(c: &mut Criterion) {
    let arena = || {
        let dir = hymes_policy::arena_policy_dir();
        Policy::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
    };
    for (label, space, dim) in [
        ("arena-policy", ActionSpace::JointPositions, 6),
        ("so101", ActionSpace::JointPositions, 6),
        ("ee-delta", ActionSpace::EeDelta, 7),
    ] {
        let mut policy = if label == "arena-policy" {
            arena()
        } else {
            policy(space, dim)
        };
        let m = policy.manifest.clone();
        assert_eq!(
            (m.actions.space, m.actions.dim, m.actions.horizon),
            (space, dim, HORIZON),
            "{label}"
        );
        let obs = m.observation.dim;
        let norm = m.action_normalization();
        let adapter = m.adapter(Vector3::new(0.2, 0.0, 0.15));
        let constraint = Constraint::of([
            Term::new(
                TermKind::Reach {
                    target: Vector3::new(0.25, 0.1, 0.05),
                },
                Steps::Last,
            ),
            Term::new(TermKind::KeepAbove { height_m: 0.03 }, Steps::All),
            Term::new(TermKind::Gripper(GripperState::Open), Steps::All).weighted(0.1),
        ]);
        let objective = Objective {
            constraint: &constraint,
            adapter: &adapter,
            normalization: &norm,
        };
        let mut rng = Rng::new(2);
        let context = policy.encode(&vec![0.1; obs]).expect("encode");
        let noise = rng.normals(HORIZON * dim);
        let mut sampler = GuidedSampler::new(m.sampling.steps, m.sampling.time_convention);

        let mut group = c.benchmark_group(format!("sample_chunk/{label}"));
        group.bench_function("unguided", |b| {
            b.iter(|| {
                let mut episodes = [Episode {
                    context: &context,
                    noise: &noise,
                    guidance: None,
                    provider: None,
                }];
                sampler.sample(&mut policy, &mut episodes).expect("sample")
            })
        });
        group.bench_function("guided", |b| {
            b.iter(|| {
                let guidance = Guidance {
                    objective,
                    lambda: 1.0,
                    options: GuidanceOptions::vls(),
                };
                let mut episodes = [Episode {
                    context: &context,
                    noise: &noise,
                    guidance: Some(guidance),
                    provider: None,
                }];
                sampler.sample(&mut policy, &mut episodes).expect("sample")
            })
        });
        group.finish();
        if std::env::args().any(|a| a == "--bench") {
            paired(label, PAIRED_RUNS, |guided| {
                let guidance = guided.then_some(Guidance {
                    objective,
                    lambda: 1.0,
                    options: GuidanceOptions::vls(),
                });
                let mut episodes = [Episode {
                    context: &context,
                    noise: &noise,
                    guidance,
                    provider: None,
                }];
                sampler.sample(&mut policy, &mut episodes).expect("sample")
            });
        }

        // As the sampler calls it at every Euler step: its buffers kept from call to call.
        let x = rng.normals(HORIZON * dim);
        let mut grad = vec![0.0; x.len()];
        let mut scratch = ObjectiveScratch::default();
        c.bench_function(&format!("guidance_gradient/{label}"), |b| {
            b.iter(|| {
                objective
                    .evaluate_with(&x, HORIZON, &mut grad, None, &mut scratch)
                    .expect("evaluate")
            })
        });

        if space == ActionSpace::JointPositions {
            let mut group = c.benchmark_group(format!("velocity_call/{label}"));
            for batch in [1usize, 8] {
                let x = rng.normals(batch * HORIZON * dim);
                let time = vec![0.5; batch];
                let ctx: Vec<f32> = context
                    .iter()
                    .copied()
                    .cycle()
                    .take(batch * context.len())
                    .collect();
                let mut out = vec![0.0; x.len()];
                group.bench_function(format!("batch{batch}"), |b| {
                    b.iter(|| {
                        policy
                            .velocity(&x, &time, &ctx, &mut out)
                            .expect("velocity")
                    })
                });
            }
            group.finish();
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
