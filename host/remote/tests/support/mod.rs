//! What the remote tests share: the arm's pose, a reachable target, and one chunk integrated by
//! hymes through a remote policy.

use hymes_policy::constraint::{Constraint, Steps, Term, TermKind};
use hymes_policy::{
    Episode, FieldError, Guidance, GuidanceOptions, GuidedSampler, MotorPolicy, Objective,
    PolicyObservation, RgbFrame, SampleError, so101_adapter,
};
use hymes_remote::RemotePolicy;
use nalgebra::Vector3;

/// The SO-101's home pose (five joints, radians) and a half-open jaw.
pub const HOME: [f64; 6] = [0.0, -1.17, 0.66, 1.28, 0.0, 0.3];

/// Reach 6 cm in front of and 4 cm below where the arm is at [`HOME`]: reachable.
pub fn reach() -> Constraint {
    let home = hymes_so101::tcp_position(&[HOME[0], HOME[1], HOME[2], HOME[3], HOME[4]]);
    Constraint::of([Term::new(
        TermKind::Reach {
            target: home + Vector3::new(0.06, 0.0, -0.04),
        },
        Steps::All,
    )])
}

/// Conditions `policy` on [`HOME`], `frame` and `instruction`, then integrates `eps` through
/// the server (hymes's own Euler loop) steered by `lambda` toward [`reach`] (None: unsteered);
/// returns the model-space chunk and R on it.
pub fn integrate(
    policy: &mut RemotePolicy,
    frame: &RgbFrame,
    instruction: &str,
    eps: &[f32],
    lambda: Option<f64>,
) -> Result<(Vec<f32>, f64), FieldError> {
    let frames = [frame.clone()];
    let rows = [PolicyObservation {
        vector: &[],
        state: &HOME,
        frames: &frames,
        instruction,
    }];
    let context = policy.condition(&rows)?;
    let spec = policy.spec().clone();
    let (adapter, constraint) = (so101_adapter(), reach());
    let objective = Objective {
        constraint: &constraint,
        adapter: &adapter,
        normalization: &spec.normalization,
    };
    let mut episodes = [Episode {
        context: &context,
        noise: eps,
        guidance: lambda.map(|lambda| Guidance {
            objective,
            lambda,
            options: GuidanceOptions::default(),
        }),
        provider: None,
    }];
    let mut sampler = GuidedSampler::new(spec.steps, spec.convention);
    let mut out = sampler.sample(policy, &mut episodes).map_err(|e| match e {
        SampleError::Field(f) => f,
        other => FieldError::Backend(other.to_string()),
    })?;
    let x = out.remove(0).chunk;
    let r = objective.value(&x, spec.horizon, None).expect("R");
    Ok((x, r))
}
