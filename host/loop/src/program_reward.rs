//! A program's own reward (`custom` constraints) as the guided sampler asks for it: called in the
//! episode's program instance at each denoising step, under the sandbox's bounds and checks.
//!
//! A failure of the program's reward (a trap, a refusal, an invalid gradient, a budget) must end
//! that episode, not the batch it samples beside: the sampler would stop every row at the first
//! error. So the first failure is kept for the episode and the sampler gets a zero reward (no
//! steering) from then on; once sampling returns, the worker ends the episode with that failure,
//! before its chunk runs.

use hymes_policy::{RewardProvider, RewardValue, Trajectory, TrajectoryGrad};
use hymes_runtime::types as wit;
use hymes_runtime::{Program, ProgramError};
use nalgebra::Vector3;

/// [`RewardProvider`] over one episode's program instance.
#[derive(Debug)]
pub(crate) struct ProgramReward<'p> {
    program: &'p mut Program,
    /// The first failure of the program's reward in this sampling call.
    pub(crate) failed: Option<ProgramError>,
}

impl<'p> ProgramReward<'p> {
    pub(crate) fn new(program: &'p mut Program) -> Self {
        ProgramReward {
            program,
            failed: None,
        }
    }
}

fn zero(steps: usize) -> RewardValue {
    RewardValue {
        value: 0.0,
        grad: TrajectoryGrad {
            ee: vec![Vector3::zeros(); steps],
            gripper: vec![0.0; steps],
        },
    }
}

impl RewardProvider for ProgramReward<'_> {
    fn reward(
        &mut self,
        key: &str,
        params: &[f64],
        trajectory: &Trajectory,
    ) -> Result<RewardValue, String> {
        let steps = trajectory.ee.len();
        if self.failed.is_some() {
            return Ok(zero(steps));
        }
        let wire = wit::Trajectory {
            ee: trajectory
                .ee
                .iter()
                .map(|p| wit::Vec3 {
                    x: p.x,
                    y: p.y,
                    z: p.z,
                })
                .collect(),
            gripper: trajectory.gripper.clone(),
        };
        match self.program.reward(key, params, &wire) {
            Ok(r) => Ok(RewardValue {
                value: r.value,
                grad: TrajectoryGrad {
                    ee: r
                        .grad_ee
                        .iter()
                        .map(|g| Vector3::new(g.x, g.y, g.z))
                        .collect(),
                    gripper: r.grad_gripper,
                },
            }),
            Err(e) => {
                self.failed = Some(e);
                Ok(zero(steps))
            }
        }
    }
}
