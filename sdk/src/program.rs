//! The [`Program`] trait and the [`crate::export_program!`] macro that turns it into a component.

use crate::{Constraint, Evidence, Judgment, Memory, Observation, RewardValue, Trajectory};

/// A memory program: the paper's P = (C, V, U) plus `init`. The memory lives on the host; the SDK
/// hands each function the current one (and, to `update`, a memory to write). Keep nothing else in
/// statics: the host may run a call in a fresh instance.
pub trait Program {
    /// s_1 = Init(l, o_1): build the plan from the instruction and the first observation.
    fn init(instruction: String, observation: Observation) -> Result<Memory, String>;

    /// R_t = C(s_t, o_t, l). Default: the active stage's constraint (none once the plan is done).
    fn select(
        memory: &Memory,
        _observation: Observation,
        _instruction: &str,
    ) -> Result<Constraint, String> {
        Ok(memory
            .stage()
            .map(|s| s.constraint.clone())
            .unwrap_or_else(Constraint::none))
    }

    /// d_r = V(o_W, a_W; s_t). Default: the active stage's verification rule, see [`crate::judge`].
    fn verify(memory: &Memory, evidence: Evidence) -> Result<Judgment, String> {
        Ok(match memory.stage() {
            Some(stage) => crate::judge(&stage.verify, &evidence),
            None => Judgment {
                done: true,
                proprio: true,
                reason: "plan complete".into(),
            },
        })
    }

    /// s_{t+1} = U(s_t, e_t, o_t): write the changes into `memory`. Default: advance to the next
    /// stage when the event fired. On an error the host keeps s_t.
    fn update(memory: &mut Memory, event: bool, _observation: Observation) -> Result<(), String> {
        if event {
            memory.advance();
        }
        Ok(())
    }

    /// A custom differentiable reward over the chunk's end-effector trajectory. Default: none.
    fn reward(
        key: String,
        _params: Vec<f64>,
        _trajectory: Trajectory,
    ) -> Result<RewardValue, String> {
        Err(format!(
            "this program supplies no reward (asked for {key:?})"
        ))
    }
}

/// Export a [`Program`] implementation as the component's `hymes:program` exports.
///
/// Use it once, at the crate root of a `cdylib` program crate: `hymes_sdk::export_program!(MyProgram);`
#[macro_export]
macro_rules! export_program {
    ($program:ty) => {
        const _: () = {
            use $crate::bindings::hymes::program::types as wire;

            struct HymesExport;

            impl $crate::bindings::exports::hymes::program::program::Guest for HymesExport {
                fn init(
                    instruction: ::std::string::String,
                    names: ::std::vec::Vec<::std::string::String>,
                    observation: wire::Observation,
                ) -> ::std::result::Result<wire::Memory, ::std::string::String> {
                    $crate::__panic_hook();
                    $crate::glue::init::<$program>(instruction, names, observation)
                }
                fn select(
                    sync: wire::Sync,
                    observation: wire::Observation,
                ) -> ::std::result::Result<wire::Constraint, ::std::string::String> {
                    $crate::__panic_hook();
                    $crate::glue::select::<$program>(sync, observation)
                }
                fn verify(
                    sync: wire::Sync,
                    evidence: wire::Evidence,
                ) -> ::std::result::Result<wire::Judgment, ::std::string::String> {
                    $crate::__panic_hook();
                    $crate::glue::verify::<$program>(sync, evidence)
                }
                fn update(
                    sync: wire::Sync,
                    event: bool,
                    observation: wire::Observation,
                ) -> ::std::result::Result<wire::MemoryPatch, ::std::string::String> {
                    $crate::__panic_hook();
                    $crate::glue::update::<$program>(sync, event, observation)
                }
            }

            impl $crate::bindings::exports::hymes::program::reward::Guest for HymesExport {
                fn reward(
                    key: ::std::string::String,
                    params: ::std::vec::Vec<f64>,
                    trajectory: $crate::Trajectory,
                ) -> ::std::result::Result<$crate::RewardValue, ::std::string::String> {
                    $crate::__panic_hook();
                    <$program as $crate::Program>::reward(key, params, trajectory)
                }
            }

    $crate::bindings::__export_world!(HymesExport with_types_in $crate::bindings);
        };
    };
}

/// Route panics to the host's log (the host reports them as `panic: <message>`). Called by
/// [`crate::export_program!`] on entry to every export; cheap after the first call.
#[doc(hidden)]
pub fn __panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        std::panic::set_hook(Box::new(|info| {
            let message = info.payload_as_str().unwrap_or("(no message)");
            let at = info
                .location()
                .map(|l| format!(" at {}:{}", l.file(), l.line()))
                .unwrap_or_default();
            crate::error(&format!("{PANIC_LOG_PREFIX}{message}{at}"));
        }))
    });
}

/// Must equal `hymes_runtime::PANIC_LOG_PREFIX`.
const PANIC_LOG_PREFIX: &str = "panic: ";
