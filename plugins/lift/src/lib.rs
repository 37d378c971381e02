//! # Lift: raise the end effector to a height the program names
//!
//! A program for any instruction and any arm, from proprioception alone: the target is
//! [`LIFT_M`] above where the end effector was when the episode started (bound in memory as
//! `target height`), the one stage steers the end effector straight up to it and is done once
//! the end effector is within [`REACHED_M`] of that height. It needs no keypoints, so it runs where
//! no perception reaches the program (LIBERO through `hymes serve`: the openpi client's messages
//! carry cameras, the state and the prompt, nothing that names a point).
//!
//! It also counts: `requests` starts at 1 at `init` and each `update` adds one, so under
//! `hymes serve`, where each request after an episode's first brings one update, the counter is
//! the request's number within the episode. The server's tests read it back to see that every
//! session keeps its own memory.

use hymes_sdk::*;

struct Lift;

/// How far above its starting height the program lifts the end effector, metres: clear of a
/// table-top scene's objects (LIBERO's bowls and plates stand a few cm tall).
const LIFT_M: f64 = 0.10;
/// Reached: the end effector within this distance below the target height, metres (LIBERO's
/// operational-space controller settles within a few mm; the arena's joints within about 1 cm).
const REACHED_M: f64 = 0.015;

fn target(memory: &Memory) -> Option<Vec3> {
    Some(vec3(
        memory.number("start x")?,
        memory.number("start y")?,
        memory.number("target height")?,
    ))
}

impl Program for Lift {
    fn init(_instruction: String, obs: Observation) -> Result<Memory, String> {
        let ee = obs.proprio.ee_position;
        if ![ee.x, ee.y, ee.z].iter().all(|v| v.is_finite()) {
            return Err("the end effector's position is not finite".into());
        }
        let height = ee.z + LIFT_M;
        let mut memory = Memory::new([stage("lift", "")
            .check(ee_above(height - REACHED_M))
            .without_question()
            .build()]);
        memory.bind_number("start x", ee.x);
        memory.bind_number("start y", ee.y);
        memory.bind_number("target height", height);
        memory.set_counter("requests", 1);
        Ok(memory)
    }

    fn select(
        memory: &Memory,
        _obs: Observation,
        _instruction: &str,
    ) -> Result<Constraint, String> {
        Ok(match (memory.is_done(), target(memory)) {
            (false, Some(t)) => Constraint::from(reach(t)),
            _ => Constraint::none(),
        })
    }

    fn verify(memory: &Memory, evidence: Evidence) -> Result<Judgment, String> {
        let height = memory
            .number("target height")
            .ok_or("no target height in memory")?;
        let z = evidence
            .proprio
            .last()
            .map(|p| p.ee_position.z)
            .ok_or("no proprioception in the evidence")?;
        Ok(judge_rule(
            z >= height - REACHED_M,
            &evidence,
            &format!("end effector at {height:.3} m"),
        ))
    }

    fn update(memory: &mut Memory, event: bool, _obs: Observation) -> Result<(), String> {
        memory.increment("requests");
        if event {
            memory.advance();
        }
        Ok(())
    }
}

export_program!(Lift);
