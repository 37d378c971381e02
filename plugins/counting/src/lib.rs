//! # Counting: press a button, or pour, N times
//!
//! The memory program for the arena's counting tasks. N comes from the instruction ("press the
//! button three times") or, when the instruction gives none, from the cue card perception reads in
//! the first observation. The plan is one grasp stage for pours, then N identical act stages, then a
//! final place stage for pours. The policy cannot tell the 1st press from the 2nd (its observation
//! is the same); the program's counter can.
//!
//! Build and check it:
//!
//! ```text
//! hymes build plugins/counting -o counting.wasm
//! hymes check counting.wasm
//! ```

use hymes_sdk::*;

/// What is being repeated.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Action {
    Press,
    Pour,
}

struct Counting;

/// Height of a pressed button top, metres: the fingertip must go below it.
const PRESS_DEPTH_Z_M: f64 = 0.035;
/// Above this height the fingertip has left the button and the press re-arms.
const LIFTED_Z_M: f64 = 0.08;

fn action(instruction: &str) -> Action {
    if instruction.to_lowercase().contains("pour") {
        Action::Pour
    } else {
        Action::Press
    }
}

/// The keypoint named in the instruction after `prefix` ("over the cookies" -> "cookies"), or `fallback`.
fn target_after(instruction: &str, keypoints: &[Keypoint], fallback: &str) -> String {
    let lower = instruction.to_lowercase();
    keypoints
        .iter()
        .map(|k| k.name.as_str())
        .find(|name| lower.contains(&name.to_lowercase()))
        .unwrap_or(fallback)
        .to_string()
}

fn press_stage(i: u32, button: &str) -> Stage {
    stage(&format!("press {}", i + 1), &format!("press the {button}"))
        .steer(
            reach(button)
                .last()
                .and(gripper(GripperState::Closed).weight(0.1)),
        )
        .check(ee_below(PRESS_DEPTH_Z_M))
        .check(ee_near(button, 0.04))
        .ask(&format!("Is the {button} pressed down right now?"))
        .into()
}

fn pour_stage(i: u32, over: &str) -> Stage {
    stage(&format!("pour {}", i + 1), &format!("pour over the {over}"))
        .steer(reach(over).last().and(keep_above(0.12)))
        .check(ee_near(over, 0.08))
        .ask(&format!("Is the bottle being tipped over the {over}?"))
        .into()
}

impl Program for Counting {
    fn init(instruction: String, obs: Observation) -> Result<Memory, String> {
        let count = parse_count(&instruction)
            .or_else(|| obs.cue.as_deref().and_then(parse_count))
            .ok_or_else(|| format!("no count in the instruction {instruction:?} nor in a cue"))?;
        if count == 0 || count > 16 {
            return Err(format!("count {count} is outside 1..=16"));
        }
        let mut plan: Vec<Stage> = Vec::new();
        match action(&instruction) {
            Action::Press => {
                let button = target_after(&instruction, &obs.keypoints, "button");
                plan.extend((0..count).map(|i| press_stage(i, &button)));
            }
            Action::Pour => {
                let bottle = "tomato sauce";
                let over = target_after(&instruction, &obs.keypoints, "cookies");
                plan.push(
                    stage("pick bottle", &format!("pick up the {bottle}"))
                        .steer(reach(bottle).last())
                        .check(gripper_below(0.3))
                        .check(ee_near(bottle, 0.05))
                        .ask(&format!("Is the robot holding the {bottle}?"))
                        .into(),
                );
                plan.extend((0..count).map(|i| pour_stage(i, &over)));
                plan.push(
                    stage("place bottle", "place the bottle in the bowl drainer")
                        .steer(reach("bowl drainer").last())
                        .check(gripper_above(0.7))
                        .check(ee_near("bowl drainer", 0.08))
                        .ask("Is the bottle in the bowl drainer?")
                        .into(),
                );
            }
        }
        let mut memory = Memory::new(plan);
        memory.set_counter("target", i64::from(count));
        memory.set_counter("done", 0);
        memory.set_latch("armed", true);
        Ok(memory)
    }

    /// Re-arm a press only once the fingertip has lifted: one touch is one press.
    fn verify(memory: Memory, evidence: Evidence) -> Result<Judgment, String> {
        let Some(stage) = memory.stage() else {
            return Ok(Judgment {
                done: true,
                proprio: true,
                reason: "all done".into(),
            });
        };
        let mut judgment = judge(&stage.verify, &evidence);
        if stage.name.starts_with("press") && !memory.latch("armed") {
            judgment = Judgment {
                done: false,
                proprio: false,
                reason: "not re-armed: lift first".into(),
            };
        }
        Ok(judgment)
    }

    fn update(mut memory: Memory, event: bool, obs: Observation) -> Result<Memory, String> {
        let pressing = memory.stage().is_some_and(|s| s.name.starts_with("press"));
        if event {
            if pressing || memory.stage().is_some_and(|s| s.name.starts_with("pour")) {
                let done = memory.increment("done");
                info(&format!(
                    "repetition {done} of {}",
                    memory.counter("target")
                ));
            }
            if pressing {
                memory.set_latch("armed", false);
            }
            memory.advance();
        } else if obs.proprio.ee_position.z >= LIFTED_Z_M {
            memory.set_latch("armed", true);
        }
        Ok(memory)
    }
}

export_program!(Counting);
