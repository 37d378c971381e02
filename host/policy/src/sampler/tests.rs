use nalgebra::Vector3;

use super::*;
use crate::adapter::{ActionAdapter, EeAbsolute, GripperChannel};
use crate::constraint::{Constraint, GripperState, Steps, Term, TermKind};
use crate::field::check_shapes;
use crate::normalization::Normalization;

const H: usize = 4;
const D: usize = 4;

/// The exact flow that carries every noise sample to the data point `a` (the context, one per
/// episode), written in either convention.
#[derive(Debug)]
struct ToPoint(TimeConvention);

impl VelocityField for ToPoint {
    fn horizon(&self) -> usize {
        H
    }
    fn action_dim(&self) -> usize {
        D
    }
    fn context_dim(&self) -> usize {
        H * D
    }
    fn velocity(
        &mut self,
        x: &[f32],
        time: &[f32],
        context: &[f32],
        out: &mut [f32],
    ) -> Result<(), FieldError> {
        check_shapes(self, x, time, context, out)?;
        let n = H * D;
        for (i, o) in out.iter_mut().enumerate() {
            let t = time[i / n];
            *o = match self.0 {
                // v = a - eps with x = (1 - tau) eps + tau a.
                TimeConvention::NoiseAtZero => (context[i] - x[i]) / (1.0 - t),
                // u = eps - a with x = t eps + (1 - t) a.
                TimeConvention::NoiseAtOne => (x[i] - context[i]) / t,
            };
        }
        Ok(())
    }
}

fn adapter() -> ActionAdapter {
    ActionAdapter::EeAbsolute(EeAbsolute {
        gripper: Some(GripperChannel {
            index: 3,
            closed: 0.0,
            open: 1.0,
        }),
    })
}

fn reach() -> Constraint {
    Constraint::of([
        Term::new(
            TermKind::Reach {
                target: Vector3::new(0.5, -0.5, 0.5),
            },
            Steps::All,
        ),
        Term::new(TermKind::Gripper(GripperState::Open), Steps::All),
    ])
}

fn noise(seed: u32) -> Vec<f32> {
    (0..H * D)
        .map(|i| (((i as u32 * 7 + seed * 13) % 11) as f32 - 5.0) / 5.0)
        .collect()
}

fn run(convention: TimeConvention, lambda: f64, options: GuidanceOptions) -> (Vec<f32>, f64) {
    let data = vec![0.1f32; H * D];
    let (adapter, constraint, norm) = (adapter(), reach(), Normalization::identity(D));
    let objective = Objective {
        constraint: &constraint,
        adapter: &adapter,
        normalization: &norm,
    };
    let noise = noise(1);
    let mut episodes = [Episode {
        context: &data,
        noise: &noise,
        guidance: Some(Guidance {
            objective,
            lambda,
            options,
        }),
        provider: None,
    }];
    let mut sampler = GuidedSampler::new(10, convention);
    let mut out = sampler
        .sample(&mut ToPoint(convention), &mut episodes)
        .expect("sample");
    let s = out.remove(0);
    let reward = s.reward.expect("steered");
    (s.chunk, reward)
}

fn guidance_raises_reward(convention: TimeConvention) {
    let (plain, r0) = run(convention, 0.0, GuidanceOptions::default());
    // Without guidance the exact flow lands on the data point.
    assert!(plain.iter().all(|x| (x - 0.1).abs() < 1e-4), "{plain:?}");
    let (_, r1) = run(convention, 1.0, GuidanceOptions::default());
    let (_, r2) = run(convention, 3.0, GuidanceOptions::default());
    assert!(
        r1 > r0 + 1e-3,
        "{convention:?}: guided R {r1} not above unguided {r0}"
    );
    assert!(
        r2 > r1,
        "{convention:?}: stronger guidance R {r2} not above {r1}"
    );
}

#[test]
fn guidance_raises_reward_paper_convention() {
    guidance_raises_reward(TimeConvention::NoiseAtZero);
}

#[test]
fn guidance_raises_reward_openpi_convention() {
    guidance_raises_reward(TimeConvention::NoiseAtOne);
}

#[test]
fn vls_options_guide_only_first_steps_and_xyz() {
    let convention = TimeConvention::NoiseAtOne;
    let (plain, _) = run(convention, 0.0, GuidanceOptions::default());
    let opts = GuidanceOptions {
        first_steps: Some(2),
        position_only: true,
        normalize: true,
    };
    let (vls, _) = run(convention, 1.0, opts);
    for t in 0..H {
        for k in 0..D {
            let moved = (vls[t * D + k] - plain[t * D + k]).abs() > 1e-5;
            assert_eq!(
                moved,
                t < 2 && k < 3,
                "row {t} col {k}: {} vs {}",
                vls[t * D + k],
                plain[t * D + k]
            );
        }
    }
}

#[test]
fn normalised_gradient_bounds_the_push() {
    // Each step moves at most |dt| * lambda with a unit-norm gradient; 10 steps of 0.1 * lambda.
    let convention = TimeConvention::NoiseAtZero;
    let (plain, _) = run(convention, 0.0, GuidanceOptions::default());
    let opts = GuidanceOptions {
        normalize: true,
        ..Default::default()
    };
    let (guided, _) = run(convention, 0.05, opts);
    let dist: f32 = plain
        .iter()
        .zip(&guided)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f32>()
        .sqrt();
    assert!(dist > 0.0 && dist <= 0.05 + 1e-5, "{dist}");
}

#[test]
fn batch_mixes_guided_and_unguided_episodes() {
    let convention = TimeConvention::NoiseAtZero;
    let (adapter, constraint, norm) = (adapter(), reach(), Normalization::identity(D));
    let objective = Objective {
        constraint: &constraint,
        adapter: &adapter,
        normalization: &norm,
    };
    let (data_a, data_b) = (vec![0.1f32; H * D], vec![-0.2f32; H * D]);
    let (noise_a, noise_b) = (noise(1), noise(2));
    let guidance = Guidance {
        objective,
        lambda: 3.0,
        options: GuidanceOptions::default(),
    };
    let mut episodes = [
        Episode {
            context: &data_a,
            noise: &noise_a,
            guidance: Some(guidance),
            provider: None,
        },
        Episode {
            context: &data_b,
            noise: &noise_b,
            guidance: None,
            provider: None,
        },
    ];
    let mut sampler = GuidedSampler::new(10, convention);
    let out = sampler
        .sample(&mut ToPoint(convention), &mut episodes)
        .expect("sample");
    assert!(out[0].reward.is_some() && out[1].reward.is_none());
    assert!(out[1].chunk.iter().all(|x| (x + 0.2).abs() < 1e-4));
    let (single, _) = run(convention, 3.0, GuidanceOptions::default());
    assert_eq!(out[0].chunk, single);
}

#[test]
fn custom_reward_steers_through_the_provider() {
    let convention = TimeConvention::NoiseAtOne;
    let data = vec![0.0f32; H * D];
    let noise = noise(3);
    let adapter = adapter();
    let norm = Normalization::identity(D);
    let constraint = Constraint {
        terms: vec![],
        custom: Some(crate::constraint::CustomReward {
            key: "up".into(),
            params: vec![],
            weight: 1.0,
        }),
    };
    let objective = Objective {
        constraint: &constraint,
        adapter: &adapter,
        normalization: &norm,
    };
    let mut calls = 0;
    // R = sum_t z_t: push the end effector up.
    let mut provider =
        |_: &str, _: &[f64], t: &crate::Trajectory| -> Result<crate::RewardValue, String> {
            calls += 1;
            Ok(crate::RewardValue {
                value: t.ee.iter().map(|p| p.z).sum(),
                grad: crate::TrajectoryGrad {
                    ee: vec![Vector3::z(); t.len()],
                    gripper: vec![],
                },
            })
        };
    let mut episodes = [Episode {
        context: &data,
        noise: &noise,
        guidance: Some(Guidance {
            objective,
            lambda: 1.0,
            options: GuidanceOptions::default(),
        }),
        provider: Some(&mut provider),
    }];
    let out = GuidedSampler::new(10, convention)
        .sample(&mut ToPoint(convention), &mut episodes)
        .expect("sample");
    // The exact flow snaps to the data at the last step; that step's push, 0.1 per chunk step, stays.
    assert!((out[0].reward.expect("steered") - 0.4).abs() < 1e-4);
    assert_eq!(calls, 11);
}

#[test]
fn bad_episode_shapes_are_typed_errors() {
    let convention = TimeConvention::NoiseAtZero;
    let short = vec![0.0f32; 3];
    let data = vec![0.0f32; H * D];
    let mut episodes = [Episode {
        context: &data,
        noise: &short,
        guidance: None,
        provider: None,
    }];
    let err = GuidedSampler::new(10, convention).sample(&mut ToPoint(convention), &mut episodes);
    assert!(matches!(
        err,
        Err(SampleError::Shape {
            what: "noise",
            got: 3,
            ..
        })
    ));
    let err = GuidedSampler::new(0, convention).sample(&mut ToPoint(convention), &mut episodes);
    assert!(matches!(err, Err(SampleError::NoSteps)));
}

/// Counts its calls; never expected to be called.
#[derive(Debug, Default)]
struct Counting(usize);

impl VelocityField for Counting {
    fn horizon(&self) -> usize {
        H
    }
    fn action_dim(&self) -> usize {
        D
    }
    fn context_dim(&self) -> usize {
        H * D
    }
    fn velocity(
        &mut self,
        _: &[f32],
        _: &[f32],
        _: &[f32],
        out: &mut [f32],
    ) -> Result<(), FieldError> {
        self.0 += 1;
        out.fill(0.0);
        Ok(())
    }
}

#[test]
fn a_bad_constraint_fails_before_any_field_call() {
    let (adapter, norm) = (adapter(), Normalization::identity(D));
    let constraint = Constraint::of([Term::new(
        TermKind::Reach {
            target: Vector3::new(0.5, f64::NAN, 0.5),
        },
        Steps::All,
    )]);
    let data = vec![0.0f32; H * D];
    let noise = noise(1);
    let guidance = Guidance {
        objective: Objective {
            constraint: &constraint,
            adapter: &adapter,
            normalization: &norm,
        },
        lambda: 1.0,
        options: GuidanceOptions::vls(),
    };
    let mut episodes = [
        Episode {
            context: &data,
            noise: &noise,
            guidance: None,
            provider: None,
        },
        Episode {
            context: &data,
            noise: &noise,
            guidance: Some(guidance),
            provider: None,
        },
    ];
    let mut field = Counting::default();
    let err = GuidedSampler::new(10, TimeConvention::NoiseAtZero)
        .sample(&mut field, &mut episodes)
        .expect_err("a NaN target");
    assert!(
        matches!(
            err,
            SampleError::Constraint {
                episode: 1,
                source: ConstraintError::BadTarget { index: 0 }
            }
        ),
        "{err}"
    );
    assert_eq!(
        field.0, 0,
        "the field was called before the constraint was checked"
    );
}
