//! Moving values between two versions' types of the same shape, field by field (no copies).

/// A value of one version's type as another version's type of the same shape.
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
// The host's own types the newest version carries as they are.
same!(
    crate::types::Vec3,
    crate::types::Proprio,
    crate::types::Chunk
);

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

/// Records whose fields are the same in the version `$old` and the host's types `$new`, both ways.
macro_rules! record {
    ($old:ident <-> $new:ident: $($name:ident { $($field:ident),* })*) => {$(
        impl crate::versions::Conv<$new::$name> for $old::$name {
            fn conv(self) -> $new::$name {
                $new::$name { $($field: crate::versions::Conv::conv(self.$field)),* }
            }
        }
        impl crate::versions::Conv<$old::$name> for $new::$name {
            fn conv(self) -> $old::$name {
                $old::$name { $($field: crate::versions::Conv::conv(self.$field)),* }
            }
        }
    )*};
}
pub(crate) use record;

/// Records the host sends down to version `$old`, with the fields listed (the others are newer).
macro_rules! down {
    ($old:ident <- $new:ident: $($name:ident { $($field:ident),* })*) => {$(
        impl crate::versions::Conv<$old::$name> for $new::$name {
            fn conv(self) -> $old::$name {
                $old::$name { $($field: crate::versions::Conv::conv(self.$field)),* }
            }
        }
    )*};
}
pub(crate) use down;

/// Variants and enums whose cases are the same in `$old` and `$new`, both ways.
macro_rules! variant {
    ($old:ident <-> $new:ident: $($name:ident { $($case:ident $(($x:ident))?),* })*) => {$(
        impl crate::versions::Conv<$new::$name> for $old::$name {
            fn conv(self) -> $new::$name {
                match self {
                    $($old::$name::$case $(($x))? =>
                        $new::$name::$case $((crate::versions::Conv::conv($x)))?),*
                }
            }
        }
        impl crate::versions::Conv<$old::$name> for $new::$name {
            fn conv(self) -> $old::$name {
                match self {
                    $($new::$name::$case $(($x))? =>
                        $old::$name::$case $((crate::versions::Conv::conv($x)))?),*
                }
            }
        }
    )*};
}
pub(crate) use variant;

/// The records and variants every version so far shares with the host's types.
macro_rules! shared {
    ($old:ident <-> $new:ident) => {
        crate::versions::conv::record! { $old <-> $new:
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
            Chunk { horizon, dim, values }
            Judgment { done, proprio, reason }
            Trajectory { ee, gripper }
            RewardValue { value, grad_ee, grad_gripper }
        }
        crate::versions::conv::variant! { $old <-> $new:
            Value { Text(x), Number(x), Point(x) }
            Steps { All, Last, First(x), Range(x) }
            Target { Keypoint(x), Point(x) }
            GripperState { Open, Closed }
            TermKind { Reach(x), ViaPoint(x), KeepAbove(x), Avoid(x), Gripper(x) }
            ProprioCheck { GripperBelow(x), GripperAbove(x), EeNear(x), EeBelow(x), EeAbove(x) }
        }
    };
}
pub(crate) use shared;
