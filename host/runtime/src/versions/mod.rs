//! The host side of each frozen interface version, one module each, behind one internal pair of
//! traits ([`Link`] for a compiled component, [`Guest`] for a live instance), the way an
//! extension host versions its APIs: the host works in [`crate::types`], which are the newest
//! version's types (aliased, so the newest version converts nothing), and each older version
//! converts its values up to them and the host's values down to its own, at the boundary.
//!
//! | module      | interface               | what the calls carry                                   |
//! |-------------|-------------------------|--------------------------------------------------------|
//! | [`v0_1_0`]  | `hymes:program@0.1.0`   | the whole memory, instruction and named keypoints, every call; `update` returns the whole memory |
//! | [`v0_2_0`]  | `hymes:program@0.2.0`   | what changed (`sync`), unnamed keypoints; `update` returns a patch |
//! | [`v0_3_0`]  | `hymes:program@0.3.0`   | as 0.2.0; a VLM answer says the step it was asked at   |
//! | [`v0_4_0`]  | `hymes:program@0.4.0`   | as 0.3.0; keypoints and the window's proprioception as columns |
//!
//! A new version is a new module here, a row in [`crate::SUPPORTED`] and an arm in [`link`]; the
//! host's types move to it, and the previous newest gets conversions like the others'.

use wasmtime::Store;
use wasmtime::component::{Instance, InstancePre};

use crate::guest_state::GuestState;
use crate::interface::Version;
use crate::types::{Constraint, Evidence, Judgment, Memory, MemoryPatch, Observation};

mod conv;
pub(crate) mod v0_1_0;
pub(crate) mod v0_2_0;
pub(crate) mod v0_3_0;
pub(crate) mod v0_4_0;

pub(crate) use conv::Conv;
/// The newest version's `sync`: what an instance lacks of the host's state.
pub(crate) use v0_4_0::hymes::program::types::Sync;

/// What a call hands the guest, in the host's types; each version takes the part it speaks: 0.1.0
/// the whole memory and the instruction, 0.2.0 and newer the `sync`.
pub(crate) struct Held<'a> {
    /// The host's memory s_t.
    pub memory: &'a Memory,
    /// The task instruction.
    pub instruction: &'a str,
    /// What this instance lacks of the memory, keypoint names and instruction.
    pub sync: &'a Sync,
}

/// What `update` answered: 0.1.0 returns the whole memory, 0.2.0 and newer a patch.
pub(crate) enum Next {
    Whole(Memory),
    Patch(MemoryPatch),
}

/// A wasmtime call's answer: the program's value or the message it declined with.
pub(crate) type Answer<T> = wasmtime::Result<Result<T, String>>;

/// A live instance's exports, whatever its interface version, in the host's types.
pub(crate) trait Guest: Send + std::marker::Sync {
    /// s_1 = Init(l, o_1); `names` are `observation`'s keypoint names, in order.
    fn init(
        &self,
        store: &mut Store<GuestState>,
        instruction: &str,
        names: &[String],
        observation: &Observation,
    ) -> Answer<Memory>;

    /// R_t = C(s_t, o_t, l).
    fn select(
        &self,
        store: &mut Store<GuestState>,
        held: &Held<'_>,
        observation: &Observation,
    ) -> Answer<Constraint>;

    /// d_r = V(o_W, a_W; s_t).
    fn verify(
        &self,
        store: &mut Store<GuestState>,
        held: &Held<'_>,
        evidence: &Evidence,
    ) -> Answer<Judgment>;

    /// s_{t+1} = U(s_t, e_t, o_t).
    fn update(
        &self,
        store: &mut Store<GuestState>,
        held: &Held<'_>,
        event: bool,
        observation: &Observation,
    ) -> Answer<Next>;
}

/// A compiled component linked for its interface version: instantiates [`Guest`]s.
pub(crate) trait Link: Send + std::marker::Sync {
    fn instance_pre(&self) -> &InstancePre<GuestState>;

    /// The typed exports of `instance`, an instance of [`Link::instance_pre`].
    fn bind(
        &self,
        store: &mut Store<GuestState>,
        instance: &Instance,
    ) -> wasmtime::Result<Box<dyn Guest>>;
}

/// `pre` linked for `version`'s exports; `None` for a version this host has no module for.
pub(crate) fn link(
    version: Version,
    pre: InstancePre<GuestState>,
) -> Option<wasmtime::Result<std::sync::Arc<dyn Link>>> {
    fn arc<L: Link + 'static>(
        l: wasmtime::Result<L>,
    ) -> wasmtime::Result<std::sync::Arc<dyn Link>> {
        l.map(|l| std::sync::Arc::new(l) as std::sync::Arc<dyn Link>)
    }
    Some(match (version.major, version.minor) {
        (0, 1) => arc(v0_1_0::Linked::new(pre)),
        (0, 2) => arc(v0_2_0::Linked::new(pre)),
        (0, 3) => arc(v0_3_0::Linked::new(pre)),
        (0, 4) => arc(v0_4_0::Linked::new(pre)),
        _ => return None,
    })
}

/// The [`Link`] and [`Guest`] impls every version has, over its generated `MemoryProgramPre` and
/// `MemoryProgram`; the version module supplies `Guest for MemoryProgram`'s calls.
macro_rules! linked {
    () => {
        /// This version's pre-instantiated component.
        pub(crate) struct Linked(MemoryProgramPre<crate::guest_state::GuestState>);

        impl Linked {
            pub(crate) fn new(
                pre: wasmtime::component::InstancePre<crate::guest_state::GuestState>,
            ) -> wasmtime::Result<Self> {
                MemoryProgramPre::new(pre).map(Linked)
            }
        }

        impl crate::versions::Link for Linked {
            fn instance_pre(
                &self,
            ) -> &wasmtime::component::InstancePre<crate::guest_state::GuestState> {
                self.0.instance_pre()
            }

            fn bind(
                &self,
                store: &mut wasmtime::Store<crate::guest_state::GuestState>,
                instance: &wasmtime::component::Instance,
            ) -> wasmtime::Result<Box<dyn crate::versions::Guest>> {
                Ok(Box::new(MemoryProgram::new(store, instance)?))
            }
        }

        impl From<hymes::program::host::Level> for crate::guest_state::LogLevel {
            fn from(level: hymes::program::host::Level) -> Self {
                use hymes::program::host::Level;
                match level {
                    Level::Debug => crate::guest_state::LogLevel::Debug,
                    Level::Info => crate::guest_state::LogLevel::Info,
                    Level::Warn => crate::guest_state::LogLevel::Warn,
                    Level::Error => crate::guest_state::LogLevel::Error,
                }
            }
        }
    };
}
pub(crate) use linked;

/// Keypoints without their names, observations and evidence as 0.2.0 and 0.3.0 carry them (one
/// `sighting` record each; 0.4.0 sends columns); the module supplies `verdict`, the VLM answer in
/// its own form.
macro_rules! sightings {
    () => {
        /// A keypoint without its name (0.2.0 and newer send names once, in `sync`).
        fn sighting(k: &crate::types::Keypoint) -> wire::Sighting {
            wire::Sighting {
                position: k.position.clone().conv(),
                visible: k.visible,
                confidence: k.confidence,
            }
        }

        /// An observation as this version carries it.
        pub(crate) fn wire_observation(o: &crate::types::Observation) -> wire::Observation {
            wire::Observation {
                step: o.step,
                time_s: o.time_s,
                proprio: o.proprio.clone().conv(),
                keypoints: o.keypoints.iter().map(sighting).collect(),
                cue: o.cue.clone(),
            }
        }

        /// Evidence as this version carries it.
        pub(crate) fn wire_evidence(e: &crate::types::Evidence) -> wire::Evidence {
            wire::Evidence {
                step: e.step,
                proprio: e.proprio.clone().conv(),
                chunks: e.chunks.clone().conv(),
                keypoints: e.keypoints.iter().map(sighting).collect(),
                vlm: e.vlm.as_ref().map(verdict),
            }
        }
    };
}
pub(crate) use sightings;

/// What 0.2.0 and 0.3.0 exchange in an older version's own types, and their calls: the `sync` a
/// call sends, the patch `update` returns (0.4.0's are the host's types), each answer converted
/// up. The module supplies `wire_observation` and `wire_evidence` ([`sightings!`]).
macro_rules! patched {
    () => {
        impl Guest for MemoryProgram {
            fn init(
                &self,
                store: &mut Store<GuestState>,
                instruction: &str,
                names: &[String],
                observation: &Observation,
            ) -> Answer<Memory> {
                Ok(self
                    .hymes_program_program()
                    .call_init(store, instruction, names, &wire_observation(observation))?
                    .map(Conv::conv))
            }

            fn select(
                &self,
                store: &mut Store<GuestState>,
                held: &Held<'_>,
                observation: &Observation,
            ) -> Answer<Constraint> {
                Ok(self
                    .hymes_program_program()
                    .call_select(store, &sync(held.sync), &wire_observation(observation))?
                    .map(Conv::conv))
            }

            fn verify(
                &self,
                store: &mut Store<GuestState>,
                held: &Held<'_>,
                evidence: &Evidence,
            ) -> Answer<Judgment> {
                Ok(self
                    .hymes_program_program()
                    .call_verify(store, &sync(held.sync), &wire_evidence(evidence))?
                    .map(Conv::conv))
            }

            fn update(
                &self,
                store: &mut Store<GuestState>,
                held: &Held<'_>,
                event: bool,
                observation: &Observation,
            ) -> Answer<Next> {
                Ok(self
                    .hymes_program_program()
                    .call_update(
                        store,
                        &sync(held.sync),
                        event,
                        &wire_observation(observation),
                    )?
                    .map(|p| Next::Patch(p.conv())))
            }
        }

        fn sync(s: &super::Sync) -> wire::Sync {
            wire::Sync {
                memory: s.memory.clone().conv(),
                names: s.names.clone(),
                instruction: s.instruction.clone(),
            }
        }

        impl Conv<host::MemoryPatch> for wire::MemoryPatch {
            fn conv(self) -> host::MemoryPatch {
                host::MemoryPatch {
                    active: self.active,
                    plan: self.plan.conv(),
                    bindings: self.bindings.conv(),
                    counters: self.counters.conv(),
                    latches: self.latches.conv(),
                }
            }
        }
    };
}
pub(crate) use patched;

#[cfg(test)]
mod tests {
    use crate::types as host;
    use crate::versions::{Conv, v0_1_0, v0_2_0, v0_3_0};

    #[test]
    fn a_memory_survives_the_round_trip_through_every_older_version() {
        let stage = host::Stage {
            name: "press 1".into(),
            instruction: "press the button".into(),
            constraint: host::Constraint {
                terms: vec![host::Term {
                    kind: host::TermKind::Avoid(host::Sphere {
                        center: host::Target::Keypoint("cup".into()),
                        radius_m: 0.05,
                    }),
                    weight: 0.5,
                    steps: host::Steps::Range(host::StepRange { start: 1, end: 4 }),
                }],
                custom: Some(host::ProgramReward {
                    key: "k".into(),
                    params: vec![1.0],
                    weight: 1.0,
                }),
            },
            verify: host::Verification {
                question: Some("done?".into()),
                rule: vec![host::ProprioCheck::EeNear(host::Via {
                    target: host::Target::Point(host::Vec3 {
                        x: 1.0,
                        y: 2.0,
                        z: 3.0,
                    }),
                    radius_m: 0.1,
                })],
                k: 2,
                w: 3,
            },
        };
        let memory = host::Memory {
            plan: vec![stage.clone(), stage],
            active: 1,
            bindings: vec![host::Binding {
                name: "b".into(),
                value: host::Value::Text("plate 2".into()),
            }],
            counters: vec![host::Counter {
                name: "c".into(),
                value: -3,
            }],
            latches: vec![host::Latch {
                name: "l".into(),
                value: true,
            }],
        };
        let v1: v0_1_0::hymes::program::types::Memory = memory.clone().conv();
        let back: host::Memory = v1.conv();
        assert_eq!(back, memory);
        let v2: v0_2_0::hymes::program::types::Memory = memory.clone().conv();
        let back: host::Memory = v2.conv();
        assert_eq!(back, memory);
        let v3: v0_3_0::hymes::program::types::Memory = memory.clone().conv();
        let back: host::Memory = v3.conv();
        assert_eq!(back, memory);
    }
}
