//! What [`crate::export_program!`] runs around a [`Program`]'s functions: the copy of the host's
//! memory, keypoint names and instruction that `hymes:program@0.3.0` (as 0.2.0) asks a program
//! to keep, and the conversions between the interface's values and the SDK's.

use std::cell::RefCell;

use crate::bindings::hymes::program::types as wire;
use crate::{Evidence, Keypoint, Memory, Name, Observation, Program, types::Written};

/// What the host last gave this instance.
#[derive(Default)]
struct Held {
    memory: Option<Memory>,
    names: Vec<Name>,
    instruction: String,
}

thread_local! {
    static HELD: RefCell<Held> = RefCell::new(Held::default());
}

impl Held {
    fn take(&mut self, sync: wire::Sync) {
        if let Some(memory) = sync.memory {
            self.memory = Some(Memory::from(memory));
        }
        if let Some(names) = sync.names {
            self.names = names.into_iter().map(Name::from).collect();
        }
        if let Some(instruction) = sync.instruction {
            self.instruction = instruction;
        }
    }

    fn keypoints(&self, sightings: Vec<wire::Sighting>) -> Result<Vec<Keypoint>, String> {
        if sightings.len() != self.names.len() {
            return Err(format!(
                "{} keypoints for {} keypoint names",
                sightings.len(),
                self.names.len()
            ));
        }
        Ok(sightings
            .into_iter()
            .zip(&self.names)
            .map(|(s, name)| Keypoint {
                name: name.clone(),
                position: s.position,
                visible: s.visible,
                confidence: s.confidence,
            })
            .collect())
    }

    fn observation(&self, o: wire::Observation) -> Result<Observation, String> {
        Ok(Observation {
            step: o.step,
            time_s: o.time_s,
            proprio: o.proprio,
            keypoints: self.keypoints(o.keypoints)?,
            cue: o.cue,
        })
    }

    fn evidence(&self, e: wire::Evidence) -> Result<Evidence, String> {
        Ok(Evidence {
            step: e.step,
            proprio: e.proprio,
            chunks: e.chunks,
            keypoints: self.keypoints(e.keypoints)?,
            vlm: e.vlm,
        })
    }

    fn memory(&self) -> Result<&Memory, String> {
        self.memory.as_ref().ok_or_else(no_memory)
    }

    fn memory_mut(&mut self) -> Result<&mut Memory, String> {
        self.memory.as_mut().ok_or_else(no_memory)
    }
}

fn no_memory() -> String {
    "the host sent no memory (init was not called)".to_string()
}

impl From<wire::Memory> for Memory {
    fn from(m: wire::Memory) -> Self {
        Memory {
            plan: m.plan,
            active: m.active,
            bindings: m.bindings,
            counters: m.counters,
            latches: m.latches,
            written: Written::default(),
        }
    }
}

impl From<Memory> for wire::Memory {
    fn from(m: Memory) -> Self {
        wire::Memory {
            plan: m.plan,
            active: m.active,
            bindings: m.bindings,
            counters: m.counters,
            latches: m.latches,
        }
    }
}

impl Memory {
    /// What `update` wrote, for the host.
    fn patch(&self) -> wire::MemoryPatch {
        let w = self.written;
        wire::MemoryPatch {
            active: self.active,
            plan: w.plan.then(|| self.plan.clone()),
            bindings: w.bindings.then(|| self.bindings.clone()),
            counters: w.counters.then(|| self.counters.clone()),
            latches: w.latches.then(|| self.latches.clone()),
        }
    }
}

#[doc(hidden)]
pub fn init<P: Program>(
    instruction: String,
    names: Vec<String>,
    observation: wire::Observation,
) -> Result<wire::Memory, String> {
    HELD.with_borrow_mut(|held| {
        // Whatever the instance held before belongs to another episode.
        *held = Held {
            memory: None,
            names: names.into_iter().map(Name::from).collect(),
            instruction: instruction.clone(),
        };
        let observation = held.observation(observation)?;
        let mut memory = P::init(instruction, observation)?;
        memory.written = Written::default();
        held.memory = Some(memory.clone());
        Ok(memory.into())
    })
}

#[doc(hidden)]
pub fn select<P: Program>(
    sync: wire::Sync,
    observation: wire::Observation,
) -> Result<wire::Constraint, String> {
    HELD.with_borrow_mut(|held| {
        held.take(sync);
        let observation = held.observation(observation)?;
        P::select(held.memory()?, observation, &held.instruction)
    })
}

#[doc(hidden)]
pub fn verify<P: Program>(
    sync: wire::Sync,
    evidence: wire::Evidence,
) -> Result<wire::Judgment, String> {
    HELD.with_borrow_mut(|held| {
        held.take(sync);
        let evidence = held.evidence(evidence)?;
        P::verify(held.memory()?, evidence)
    })
}

#[doc(hidden)]
pub fn update<P: Program>(
    sync: wire::Sync,
    event: bool,
    observation: wire::Observation,
) -> Result<wire::MemoryPatch, String> {
    HELD.with_borrow_mut(|held| {
        held.take(sync);
        let observation = held.observation(observation)?;
        let memory = held.memory_mut()?;
        memory.written = Written::default();
        // On an error the host sends the memory again with the next call.
        P::update(memory, event, observation)?;
        Ok(memory.patch())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Constraint, stage};

    /// Counts events; latches "seen low" when the tool is below 5 cm.
    struct Counter;

    impl Program for Counter {
        fn init(_instruction: String, _observation: Observation) -> Result<Memory, String> {
            let mut memory = Memory::new([stage("a", "a"), stage("b", "b")]);
            memory.set_counter("events", 0);
            memory.set_latch("low", false);
            Ok(memory)
        }

        fn select(
            memory: &Memory,
            observation: Observation,
            instruction: &str,
        ) -> Result<Constraint, String> {
            let names: Vec<&str> = observation
                .keypoints
                .iter()
                .map(|k| k.name.as_str())
                .collect();
            Err(format!(
                "{instruction} | {} | {} | {}",
                memory.active(),
                memory.counter("events"),
                names.join(",")
            ))
        }

        fn update(
            memory: &mut Memory,
            event: bool,
            observation: Observation,
        ) -> Result<(), String> {
            memory.set_latch("low", observation.proprio.ee_position.z < 0.05);
            if event {
                memory.increment("events");
                memory.advance();
            }
            Ok(())
        }
    }

    fn sighting(x: f64) -> wire::Sighting {
        wire::Sighting {
            position: crate::vec3(x, 0.0, 0.0),
            visible: true,
            confidence: 1.0,
        }
    }

    fn observation(z: f64, keypoints: usize) -> wire::Observation {
        wire::Observation {
            step: 0,
            time_s: 0.0,
            proprio: wire::Proprio {
                joints_rad: vec![0.0; 5],
                ee_position: crate::vec3(0.2, 0.0, z),
                gripper: 1.0,
            },
            keypoints: (0..keypoints).map(|i| sighting(i as f64)).collect(),
            cue: None,
        }
    }

    fn nothing() -> wire::Sync {
        wire::Sync {
            memory: None,
            names: None,
            instruction: None,
        }
    }

    #[test]
    fn the_program_keeps_what_it_was_sent_and_returns_only_what_changed() {
        let names = vec!["button".to_string(), "cup".to_string()];
        let first = init::<Counter>("press".into(), names, observation(0.2, 2)).unwrap();
        assert_eq!(first.plan.len(), 2);

        // Nothing sent: the program answers from what it holds.
        let said = select::<Counter>(nothing(), observation(0.2, 2)).unwrap_err();
        assert_eq!(said, "press | 0 | 0 | button,cup");

        // Nothing changed: only the cursor comes back.
        let patch = update::<Counter>(nothing(), false, observation(0.2, 2)).unwrap();
        assert_eq!(
            (patch.active, patch.plan.is_none(), patch.bindings.is_none()),
            (0, true, true)
        );
        assert!(
            patch.counters.is_none() && patch.latches.is_none(),
            "{patch:?}"
        );

        // An event and a latch that flips: counters and latches come back, whole.
        let patch = update::<Counter>(nothing(), true, observation(0.01, 2)).unwrap();
        assert_eq!(patch.active, 1);
        assert_eq!(patch.counters.as_ref().map(|c| c[0].value), Some(1));
        assert_eq!(patch.latches.as_ref().map(|l| l[0].value), Some(true));
        assert!(patch.plan.is_none() && patch.bindings.is_none());
        let said = select::<Counter>(nothing(), observation(0.01, 2)).unwrap_err();
        assert_eq!(said, "press | 1 | 1 | button,cup");

        // The host sends a memory, names and an instruction: the program takes them.
        let mut sent = first.clone();
        sent.active = 0;
        let sync = wire::Sync {
            memory: Some(sent),
            names: Some(vec!["plate".into()]),
            instruction: Some("again".into()),
        };
        let said = select::<Counter>(sync, observation(0.2, 1)).unwrap_err();
        assert_eq!(said, "again | 0 | 0 | plate");

        // Keypoints that do not match the names are refused, not guessed.
        let e = select::<Counter>(nothing(), observation(0.2, 3)).unwrap_err();
        assert_eq!(e, "3 keypoints for 1 keypoint names");
    }
}
