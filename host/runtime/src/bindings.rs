//! Host bindings of each frozen interface version, and the conversions between them. The host
//! works in 0.1.0's types (the loop, traces and reports speak them); a 0.2.0 program's values are
//! converted at the boundary ([`Conv`]), field by field, moving rather than copying.

/// `hymes:program@0.1.0`, world `memory-program`.
pub mod v0_1_0 {
    wasmtime::component::bindgen!({
        path: "../../wit/v0.1.0",
        world: "memory-program",
        additional_derives: [PartialEq, serde::Serialize, serde::Deserialize],
    });
}

/// `hymes:program@0.2.0`, world `memory-program`.
pub mod v0_2_0 {
    wasmtime::component::bindgen!({
        path: "../../wit/v0.2.0",
        world: "memory-program",
        additional_derives: [PartialEq],
    });
}

use v0_1_0::hymes::program::types as v1;
use v0_2_0::hymes::program::types as v2;

/// A value of one version's type as the other version's type of the same shape.
pub(crate) trait Conv<T> {
    fn conv(self) -> T;
}

macro_rules! same {
    ($($t:ty),*) => {$(
        impl Conv<$t> for $t {
            fn conv(self) -> $t {
                self
            }
        }
    )*};
}
same!(f64, f32, u32, i64, bool, String);

impl<A: Conv<B>, B> Conv<Vec<B>> for Vec<A> {
    fn conv(self) -> Vec<B> {
        self.into_iter().map(Conv::conv).collect()
    }
}

impl<A: Conv<B>, B> Conv<Option<B>> for Option<A> {
    fn conv(self) -> Option<B> {
        self.map(Conv::conv)
    }
}

/// Records whose fields are the same in both versions.
macro_rules! record {
    ($($name:ident { $($field:ident),* })*) => {$(
        impl Conv<v2::$name> for v1::$name {
            fn conv(self) -> v2::$name {
                v2::$name { $($field: self.$field.conv()),* }
            }
        }
        impl Conv<v1::$name> for v2::$name {
            fn conv(self) -> v1::$name {
                v1::$name { $($field: self.$field.conv()),* }
            }
        }
    )*};
}

/// Variants and enums whose cases are the same in both versions.
macro_rules! variant {
    ($($name:ident { $($case:ident $(($x:ident))?),* })*) => {$(
        impl Conv<v2::$name> for v1::$name {
            fn conv(self) -> v2::$name {
                match self { $(v1::$name::$case $(($x))? => v2::$name::$case $(($x.conv()))?),* }
            }
        }
        impl Conv<v1::$name> for v2::$name {
            fn conv(self) -> v1::$name {
                match self { $(v2::$name::$case $(($x))? => v1::$name::$case $(($x.conv()))?),* }
            }
        }
    )*};
}

record! {
    Vec3 { x, y, z }
    Proprio { joints_rad, ee_position, gripper }
    Binding { name, value }
    Counter { name, value }
    Latch { name, value }
    StepRange { start, end }
    Via { target, radius_m }
    Sphere { center, radius_m }
    Term { kind, weight, steps }
    ProgramReward { key, params, weight }
    Constraint { terms, custom }
    Verification { question, rule, k, w }
    Stage { name, instruction, constraint, verify }
    Memory { plan, active, bindings, counters, latches }
    VlmVerdict { question, done, confidence }
    Chunk { horizon, dim, values }
    Judgment { done, proprio, reason }
    Trajectory { ee, gripper }
    RewardValue { value, grad_ee, grad_gripper }
}

variant! {
    Value { Text(x), Number(x), Point(x) }
    Steps { All, Last, First(x), Range(x) }
    Target { Keypoint(x), Point(x) }
    GripperState { Open, Closed }
    TermKind { Reach(x), ViaPoint(x), KeepAbove(x), Avoid(x), Gripper(x) }
    ProprioCheck { GripperBelow(x), GripperAbove(x), EeNear(x), EeBelow(x), EeAbove(x) }
}

/// A keypoint without its name (0.2.0 sends names once, in `sync`).
pub(crate) fn sighting(k: &v1::Keypoint) -> v2::Sighting {
    v2::Sighting {
        position: k.position.conv(),
        visible: k.visible,
        confidence: k.confidence,
    }
}

/// An observation as 0.2.0 carries it.
pub(crate) fn observation(o: &v1::Observation) -> v2::Observation {
    v2::Observation {
        step: o.step,
        time_s: o.time_s,
        proprio: o.proprio.clone().conv(),
        keypoints: o.keypoints.iter().map(sighting).collect(),
        cue: o.cue.clone(),
    }
}

/// Evidence as 0.2.0 carries it.
pub(crate) fn evidence(e: &v1::Evidence) -> v2::Evidence {
    v2::Evidence {
        step: e.step,
        proprio: e.proprio.clone().conv(),
        chunks: e.chunks.clone().conv(),
        keypoints: e.keypoints.iter().map(sighting).collect(),
        vlm: e.vlm.clone().conv(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_memory_survives_the_round_trip_through_0_2_0() {
        let stage = v1::Stage {
            name: "press 1".into(),
            instruction: "press the button".into(),
            constraint: v1::Constraint {
                terms: vec![v1::Term {
                    kind: v1::TermKind::Avoid(v1::Sphere {
                        center: v1::Target::Keypoint("cup".into()),
                        radius_m: 0.05,
                    }),
                    weight: 0.5,
                    steps: v1::Steps::Range(v1::StepRange { start: 1, end: 4 }),
                }],
                custom: Some(v1::ProgramReward {
                    key: "k".into(),
                    params: vec![1.0],
                    weight: 1.0,
                }),
            },
            verify: v1::Verification {
                question: Some("done?".into()),
                rule: vec![v1::ProprioCheck::EeNear(v1::Via {
                    target: v1::Target::Point(v1::Vec3 {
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
        let memory = v1::Memory {
            plan: vec![stage.clone(), stage],
            active: 1,
            bindings: vec![v1::Binding {
                name: "b".into(),
                value: v1::Value::Text("plate 2".into()),
            }],
            counters: vec![v1::Counter {
                name: "c".into(),
                value: -3,
            }],
            latches: vec![v1::Latch {
                name: "l".into(),
                value: true,
            }],
        };
        let wire: v2::Memory = memory.clone().conv();
        let back: v1::Memory = wire.conv();
        assert_eq!(back, memory);
    }
}
