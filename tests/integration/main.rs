//! Workspace-level integration tests, one module per area (one binary, as wasmtime does).

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

mod arena_programs;
mod budgets;
mod episode_loop;
mod hostile;
mod programs;
mod remote;
mod sandbox;
mod versions;

/// The arena through the loop's seams, as the loop sees it.
pub(crate) mod seams {
    use hymes_arena::{ArenaSimulator, Task};
    use hymes_env::{Perception, PerceptionConfig, SimulatedDetector};
    use hymes_runtime::types::Observation;

    /// o_1 of `task` at `seed`: the environment's proprioception and what the default simulated
    /// detector reports of the first camera view (nothing not yet seen).
    pub(crate) fn first_observation(task: &Task, seed: u64) -> Observation {
        let (env, _) = ArenaSimulator::new(vec![task.clone()])
            .start(&task.spec(), seed)
            .unwrap();
        let env: &dyn hymes_env::Environment = &env;
        // Biased and noisy, but no missed or false detection in the one frame a program's plan
        // is built from: the tests on it check the program's logic, not a detector's luck.
        let detector = PerceptionConfig {
            miss_rate: 0.0,
            false_sighting_rate: 0.0,
            ..PerceptionConfig::default()
        };
        let percept = SimulatedDetector::new(detector, seed).perceive(0, &env.camera());
        hymes_loop::convert::observation(env.step_index(), env.time_s(), &env.proprio(), &percept)
    }
}
