//! A loaded program and its typed calls: init, select (C), verify (V), update (U), reward.
//!
//! Each call resets the fuel budget and the epoch deadline, runs, then classifies a trap into a
//! [`ProgramError`] and checks the output ([`crate::validate`]). A trap poisons a wasmtime store,
//! so after any trap the store is dropped and the next call instantiates afresh from the
//! [`InstancePre`](wasmtime::component::InstancePre); the memory lives on the host, so nothing is lost.

use wasmtime::component::{Component, ComponentExportIndex, Instance, TypedFunc};
use wasmtime::{Engine, Store, Trap};

use crate::bindings::v0_1_0::hymes::program::types::{
    Constraint, Evidence, Judgment, Memory, Observation, RewardValue, Trajectory,
};
use crate::bindings::v0_1_0::{MemoryProgram, MemoryProgramPre};
use crate::guest_state::{GuestState, LogLine};
use crate::interface::{PACKAGE, ProgramInfo};
use crate::sandbox::{EPOCH_TICK, one_line};
use crate::validate::Check;
use crate::{Limits, ProgramError};

type RewardFunc = TypedFunc<(String, Vec<f64>, Trajectory), (Result<RewardValue, String>,)>;

/// What the last call cost and logged.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct CallStats {
    /// The function called.
    pub function: &'static str,
    /// Fuel it used (about one unit per WebAssembly instruction).
    pub fuel_used: u64,
    /// The program's linear memory after the call, bytes (its peak: memory never shrinks).
    pub memory_bytes: usize,
    /// Lines it logged.
    pub logs: Vec<LogLine>,
    /// Lines past the per-call cap, dropped.
    pub logs_dropped: usize,
}

struct Live {
    store: Store<GuestState>,
    bindings: MemoryProgram,
    reward: Option<RewardFunc>,
}

/// A program ready to run: compiled, inspected, linked. Calls take `&mut self`; a program serves
/// one episode at a time (load it once per worker to run episodes in parallel).
pub struct Program {
    engine: Engine,
    pre: MemoryProgramPre<GuestState>,
    reward_index: Option<ComponentExportIndex>,
    info: ProgramInfo,
    limits: Limits,
    live: Option<Live>,
    last: CallStats,
}

impl std::fmt::Debug for Program {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Program")
            .field("info", &self.info)
            .field("last", &self.last)
            .finish_non_exhaustive()
    }
}

impl Program {
    pub(crate) fn new(
        engine: Engine,
        pre: wasmtime::component::InstancePre<GuestState>,
        component: Component,
        info: ProgramInfo,
        limits: Limits,
    ) -> Result<Program, ProgramError> {
        let pre = MemoryProgramPre::new(pre).map_err(|e| ProgramError::InterfaceMismatch {
            found: format!(
                "exports that do not match {PACKAGE}@{}: {}",
                info.interface,
                one_line(&e)
            ),
            supported: crate::interface::supported_list(),
        })?;
        let reward_index = if info.has_reward {
            let iface = component.get_export_index(
                None,
                format!("{PACKAGE}/reward@{}", info.interface).as_str(),
            );
            iface.and_then(|i| component.get_export_index(Some(&i), "reward"))
        } else {
            None
        };
        Ok(Program {
            engine,
            pre,
            reward_index,
            info,
            limits,
            live: None,
            last: CallStats::default(),
        })
    }

    /// A fresh instance of the same compiled program: shares the compiled code, has its own
    /// store (so its own guest memory, statics included). Cheap: nothing is compiled. The loop
    /// gives each episode its own instance, so no episode can see another's leftovers.
    pub fn instance(&self) -> Program {
        Program {
            engine: self.engine.clone(),
            pre: self.pre.clone(),
            reward_index: self.reward_index,
            info: self.info.clone(),
            limits: self.limits.clone(),
            live: None,
            last: CallStats::default(),
        }
    }

    /// What the component declares.
    pub fn info(&self) -> &ProgramInfo {
        &self.info
    }

    /// The limits calls run under.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Cost and logs of the last call.
    pub fn last_call(&self) -> &CallStats {
        &self.last
    }

    /// s_1 = Init(l, o_1).
    pub fn init(
        &mut self,
        instruction: &str,
        observation: &Observation,
    ) -> Result<Memory, ProgramError> {
        const F: &str = "init";
        let out = self.call(F, |b, s| {
            b.hymes_program_program()
                .call_init(s, instruction, observation)
        })?;
        let memory = out.map_err(|message| ProgramError::Refused {
            function: F,
            message,
        })?;
        Check::new(F, &self.limits).memory(&memory)?;
        Ok(memory)
    }

    /// R_t = C(s_t, o_t, l). Keypoint targets must name keypoints of `observation`.
    pub fn select(
        &mut self,
        memory: &Memory,
        observation: &Observation,
        instruction: &str,
    ) -> Result<Constraint, ProgramError> {
        const F: &str = "select";
        let out = self.call(F, |b, s| {
            b.hymes_program_program()
                .call_select(s, memory, observation, instruction)
        })?;
        let constraint = out.map_err(|message| ProgramError::Refused {
            function: F,
            message,
        })?;
        Check::new(F, &self.limits).constraint(
            &constraint,
            "constraint",
            Some(&observation.keypoints),
        )?;
        if constraint.custom.is_some() && self.reward_index.is_none() {
            return Err(ProgramError::InvalidOutput {
                function: F,
                field: "constraint.custom".into(),
                reason: "asks for the program's own reward, but it exports no `reward`".into(),
            });
        }
        Ok(constraint)
    }

    /// d_r = V(o_W, a_W; s_t).
    pub fn verify(
        &mut self,
        memory: &Memory,
        evidence: &Evidence,
    ) -> Result<Judgment, ProgramError> {
        const F: &str = "verify";
        let out = self.call(F, |b, s| {
            b.hymes_program_program().call_verify(s, memory, evidence)
        })?;
        let judgment = out.map_err(|message| ProgramError::Refused {
            function: F,
            message,
        })?;
        Check::new(F, &self.limits).text("judgment.reason", &judgment.reason)?;
        Ok(judgment)
    }

    /// s_{t+1} = U(s_t, e_t, o_t).
    pub fn update(
        &mut self,
        memory: &Memory,
        event: bool,
        observation: &Observation,
    ) -> Result<Memory, ProgramError> {
        const F: &str = "update";
        let out = self.call(F, |b, s| {
            b.hymes_program_program()
                .call_update(s, memory, event, observation)
        })?;
        let next = out.map_err(|message| ProgramError::Refused {
            function: F,
            message,
        })?;
        Check::new(F, &self.limits).memory(&next)?;
        Ok(next)
    }

    /// Whether the program exports its own reward.
    pub fn has_reward(&self) -> bool {
        self.reward_index.is_some()
    }

    /// The program's own reward and its gradient on a trajectory.
    pub fn reward(
        &mut self,
        key: &str,
        params: &[f64],
        trajectory: &Trajectory,
    ) -> Result<RewardValue, ProgramError> {
        const F: &str = "reward";
        if self.reward_index.is_none() {
            return Err(ProgramError::Missing { function: F });
        }
        let args = (key.to_string(), params.to_vec(), trajectory.clone());
        let (out,) = self.call_reward(args)?;
        let value = out.map_err(|message| ProgramError::Refused {
            function: F,
            message,
        })?;
        Check::new(F, &self.limits).reward(&value, trajectory.ee.len())?;
        Ok(value)
    }

    fn call_reward(
        &mut self,
        args: (String, Vec<f64>, Trajectory),
    ) -> Result<(Result<RewardValue, String>,), ProgramError> {
        self.call_live("reward", |live| {
            let func = live
                .reward
                .ok_or_else(|| wasmtime::format_err!("reward export vanished"))?;
            func.call(&mut live.store, args)
        })
    }

    fn call<R>(
        &mut self,
        function: &'static str,
        f: impl FnOnce(&MemoryProgram, &mut Store<GuestState>) -> wasmtime::Result<R>,
    ) -> Result<R, ProgramError> {
        self.call_live(function, |live| f(&live.bindings, &mut live.store))
    }

    /// Run `f` on a live instance under fresh per-call bounds; classify a failure.
    fn call_live<R>(
        &mut self,
        function: &'static str,
        f: impl FnOnce(&mut Live) -> wasmtime::Result<R>,
    ) -> Result<R, ProgramError> {
        if self.live.is_none() || self.limits.fresh_store_per_call {
            self.live = None;
            self.live = Some(self.instantiate(function)?);
        }
        let Some(live) = self.live.as_mut() else {
            return Err(ProgramError::Trap {
                function,
                message: "no live instance".into(),
            });
        };
        live.store.set_epoch_deadline(deadline_ticks(&self.limits));
        let data = live.store.data_mut();
        data.logs.clear();
        data.logs_dropped = 0;
        data.limiter.hit = false;
        data.random = crate::guest_state::RANDOM_SEED;
        if let Err(e) = live.store.set_fuel(self.limits.fuel) {
            return Err(ProgramError::Trap {
                function,
                message: one_line(&e),
            });
        }

        let result = f(live);

        let remaining = live.store.get_fuel().unwrap_or(0);
        let data = live.store.data_mut();
        self.last = CallStats {
            function,
            fuel_used: self.limits.fuel.saturating_sub(remaining),
            memory_bytes: data.limiter.current_bytes,
            logs: std::mem::take(&mut data.logs),
            logs_dropped: data.logs_dropped,
        };
        match result {
            Ok(value) => Ok(value),
            Err(e) => {
                let error = classify(function, &e, data, &self.last.logs, &self.limits);
                // The store is poisoned after a trap: drop it, the next call starts afresh.
                self.live = None;
                Err(error)
            }
        }
    }

    fn instantiate(&self, function: &'static str) -> Result<Live, ProgramError> {
        let mut store = Store::new(
            &self.engine,
            GuestState::new(
                self.limits.memory_bytes,
                self.limits.max_log_lines,
                self.limits.max_string_len,
            ),
        );
        store.limiter(|s| &mut s.limiter);
        store.epoch_deadline_trap();
        store.set_epoch_deadline(deadline_ticks(&self.limits));
        let fail = |store: &mut Store<GuestState>, e: wasmtime::Error| {
            let data = store.data_mut();
            let logs = std::mem::take(&mut data.logs);
            classify(function, &e, data, &logs, &self.limits)
        };
        if let Err(e) = store.set_fuel(self.limits.fuel) {
            return Err(fail(&mut store, e));
        }
        let instance: Instance = match self.pre.instance_pre().instantiate(&mut store) {
            Ok(i) => i,
            Err(e) => return Err(fail(&mut store, e)),
        };
        let bindings = match MemoryProgram::new(&mut store, &instance) {
            Ok(b) => b,
            Err(e) => return Err(fail(&mut store, e)),
        };
        let reward = match &self.reward_index {
            Some(index) => match instance.get_typed_func(&mut store, index) {
                Ok(func) => Some(func),
                Err(e) => return Err(fail(&mut store, e)),
            },
            None => None,
        };
        Ok(Live {
            store,
            bindings,
            reward,
        })
    }
}

/// The epoch deadline of a call, in ticks from now (one extra: the current tick is partly gone).
fn deadline_ticks(limits: &Limits) -> u64 {
    let ticks = limits.deadline.as_nanos().div_ceil(EPOCH_TICK.as_nanos());
    u64::try_from(ticks).unwrap_or(u64::MAX).saturating_add(1)
}

/// Turn a wasmtime error from a call into the bound it hit; `logs` are the call's log lines (the
/// SDK's panic hook logs the panic message there).
fn classify(
    function: &'static str,
    error: &wasmtime::Error,
    state: &GuestState,
    logs: &[LogLine],
    limits: &Limits,
) -> ProgramError {
    if state.limiter.hit {
        return ProgramError::MemoryLimit {
            function,
            limit_bytes: limits.memory_bytes,
        };
    }
    let panic_message = || {
        logs.iter()
            .rev()
            .find_map(|l| l.message.strip_prefix(crate::PANIC_LOG_PREFIX))
            .map(str::to_string)
    };
    match error.downcast_ref::<Trap>() {
        Some(Trap::OutOfFuel) => ProgramError::OutOfFuel {
            function,
            budget: limits.fuel,
        },
        Some(Trap::Interrupt) => ProgramError::Deadline {
            function,
            limit: limits.deadline,
        },
        Some(Trap::StackOverflow) => ProgramError::StackOverflow {
            function,
            limit_bytes: limits.stack_bytes,
        },
        Some(Trap::UnreachableCodeReached) => ProgramError::Panic {
            function,
            message: panic_message()
                .unwrap_or_else(|| "the program aborted (`unreachable` executed)".into()),
        },
        _ => match panic_message() {
            Some(message) => ProgramError::Panic { function, message },
            None => ProgramError::Trap {
                function,
                message: one_line(error),
            },
        },
    }
}
