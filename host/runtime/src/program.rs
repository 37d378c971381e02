//! A loaded program and its typed calls: init, select (C), verify (V), update (U), reward.
//!
//! The program holds the episode's memory s_t on the host side ([`Program::memory`]): `init` sets
//! it, `update` replaces it, every call hands it to the guest in the form its interface version
//! wants. A 0.1.0 program gets the whole memory, instruction and keypoint names at every call and
//! returns the whole memory from `update`; a 0.2.0 or 0.3.0 program keeps a copy of what it was
//! last given and gets only what changed (`sync`), and `update` returns a patch. Each version's
//! calls live in its module of `crate::versions`; this file speaks only the host's types.
//!
//! Each call resets the fuel budget and the epoch deadline, runs, then classifies a trap into a
//! [`ProgramError`] and checks the output ([`crate::validate`]). A trap poisons a wasmtime store,
//! so after any trap the store is dropped and the next call instantiates afresh from the
//! [`InstancePre`](wasmtime::component::InstancePre), sending everything again; the memory lives on
//! the host, so nothing is lost. A call that fails leaves the memory as it was.

use wasmtime::component::{Component, ComponentExportIndex, Instance, TypedFunc};
use wasmtime::{Engine, Store, Trap};

use crate::footprint::Footprint;
use crate::guest_state::{GuestState, LogLine};
use crate::interface::{PACKAGE, ProgramInfo};
use crate::limits::RESULT_FUEL_PER_BYTE;
use crate::sandbox::{EPOCH_TICK, one_line};
use crate::types::{
    Constraint, Evidence, Judgment, Keypoint, Memory, MemoryPatch, Observation, RewardValue,
    Trajectory,
};
use crate::validate::Check;
use crate::versions::{Guest, Held, Link, Next, Sync};
use crate::{Limits, ProgramError};

// The reward function has the same shape in every version; the typed function checks shapes.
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

/// What an instance holds from the host (0.2.0 and newer keep it): the memory (when `memory` is
/// true, the host's current one), the keypoint names and the instruction it was last sent.
#[derive(Debug, Default)]
struct Synced {
    memory: bool,
    names: Option<Vec<String>>,
    instruction: Option<String>,
}

struct Live {
    store: Store<GuestState>,
    guest: Box<dyn Guest>,
    reward: Option<RewardFunc>,
    synced: Synced,
}

/// Whether `names` are the keypoints' names, in order.
fn same_names(names: Option<&[String]>, keypoints: &[Keypoint]) -> bool {
    names.is_some_and(|n| {
        n.len() == keypoints.len() && n.iter().zip(keypoints).all(|(a, k)| *a == k.name)
    })
}

/// A program ready to run: compiled, inspected, linked. Calls take `&mut self`; a program serves
/// one episode at a time (load it once per worker to run episodes in parallel).
pub struct Program {
    engine: Engine,
    link: std::sync::Arc<dyn Link>,
    reward_index: Option<ComponentExportIndex>,
    info: ProgramInfo,
    limits: Limits,
    live: Option<Live>,
    last: CallStats,
    /// s_t, once `init` or `set_memory` gave one.
    memory: Option<Memory>,
    /// What this instance's calls have used of the episode's budgets.
    episode: EpisodeUse,
}

/// Fuel and wall time one instance's calls used in all: one episode's use.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct EpisodeUse {
    /// Fuel of every call, instantiations and host-side charges included.
    pub fuel: u64,
    /// Wall time of every call.
    pub wall: std::time::Duration,
    /// Calls made.
    pub calls: u64,
}

impl std::fmt::Debug for Program {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Program")
            .field("info", &self.info)
            .field("last", &self.last)
            .field("memory", &self.memory)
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
        let mismatch = |e: wasmtime::Error| ProgramError::InterfaceMismatch {
            found: format!(
                "exports that do not match {PACKAGE}@{}: {}",
                info.interface,
                one_line(&e)
            ),
            supported: crate::interface::supported_list(),
        };
        let link = crate::versions::link(info.interface, pre)
            .ok_or_else(|| ProgramError::InterfaceMismatch {
                found: format!("{PACKAGE}@{}", info.interface),
                supported: crate::interface::supported_list(),
            })?
            .map_err(mismatch)?;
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
            link,
            reward_index,
            info,
            limits,
            live: None,
            last: CallStats::default(),
            memory: None,
            episode: EpisodeUse::default(),
        })
    }

    /// A fresh instance of the same compiled program: shares the compiled code, has its own
    /// store (so its own guest memory, statics included). Cheap: nothing is compiled. The loop
    /// gives each episode its own instance, so no episode can see another's leftovers.
    pub fn instance(&self) -> Program {
        Program {
            engine: self.engine.clone(),
            link: self.link.clone(),
            reward_index: self.reward_index,
            info: self.info.clone(),
            limits: self.limits.clone(),
            live: None,
            last: CallStats::default(),
            memory: None,
            episode: EpisodeUse::default(),
        }
    }

    /// What this instance's calls used of the episode's budgets ([`Limits::episode_fuel`],
    /// [`Limits::episode_deadline`]). A new [`Program::instance`] starts at zero.
    pub fn episode_use(&self) -> EpisodeUse {
        self.episode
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

    /// The memory s_t the next call works on: set by [`Program::init`] and
    /// [`Program::set_memory`], replaced by [`Program::update`].
    pub fn memory(&self) -> Option<&Memory> {
        self.memory.as_ref()
    }

    /// Give the program a memory (a recorded one, to replay; a test's). It is checked as a
    /// program's output is; the instance gets it with its next call.
    pub fn set_memory(&mut self, memory: Memory) -> Result<(), ProgramError> {
        Check::new("set_memory", &self.limits).memory(&memory)?;
        self.memory = Some(memory);
        if let Some(live) = self.live.as_mut() {
            live.synced.memory = false;
        }
        Ok(())
    }

    /// s_1 = Init(l, o_1): the program's first memory, which it then holds.
    pub fn init(
        &mut self,
        instruction: &str,
        observation: &Observation,
    ) -> Result<&Memory, ProgramError> {
        const F: &str = "init";
        let names: Vec<String> = observation
            .keypoints
            .iter()
            .map(|k| k.name.clone())
            .collect();
        let out = self.call(F, |g, s| g.init(s, instruction, &names, observation))?;
        let result = out
            .map_err(|message| self.refused(F, &message))
            .and_then(|memory| {
                Check::new(F, &self.limits).memory(&memory)?;
                Ok(memory)
            });
        match result {
            Ok(memory) => {
                if let Some(live) = self.live.as_mut() {
                    live.synced = Synced {
                        memory: true,
                        names: Some(names),
                        instruction: Some(instruction.to_string()),
                    };
                }
                Ok(self.memory.insert(memory))
            }
            Err(e) => Err(self.unsynced(e)),
        }
    }

    /// R_t = C(s_t, o_t, l). Keypoint targets must name keypoints of `observation`.
    pub fn select(
        &mut self,
        observation: &Observation,
        instruction: &str,
    ) -> Result<Constraint, ProgramError> {
        const F: &str = "select";
        let memory = self
            .memory
            .take()
            .ok_or(ProgramError::NoMemory { function: F })?;
        let result = self.select_with(&memory, observation, instruction);
        self.memory = Some(memory);
        let result = result.and_then(|constraint| {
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
        });
        result.map_err(|e| self.unsynced(e))
    }

    fn select_with(
        &mut self,
        memory: &Memory,
        observation: &Observation,
        instruction: &str,
    ) -> Result<Constraint, ProgramError> {
        const F: &str = "select";
        let sync = self.sync(F, memory, &observation.keypoints, Some(instruction))?;
        let held = Held {
            memory,
            instruction,
            sync: &sync,
        };
        let out = self.call(F, |g, s| g.select(s, &held, observation))?;
        if out.is_ok() {
            self.synced(sync);
        }
        out.map_err(|message| self.refused(F, &message))
    }

    /// d_r = V(o_W, a_W; s_t).
    pub fn verify(&mut self, evidence: &Evidence) -> Result<Judgment, ProgramError> {
        const F: &str = "verify";
        let memory = self
            .memory
            .take()
            .ok_or(ProgramError::NoMemory { function: F })?;
        let result = self.verify_with(&memory, evidence);
        self.memory = Some(memory);
        let result = result.and_then(|judgment| {
            Check::new(F, &self.limits).judgment(&judgment)?;
            Ok(judgment)
        });
        result.map_err(|e| self.unsynced(e))
    }

    fn verify_with(
        &mut self,
        memory: &Memory,
        evidence: &Evidence,
    ) -> Result<Judgment, ProgramError> {
        const F: &str = "verify";
        let sync = self.sync(F, memory, &evidence.keypoints, None)?;
        let held = Held {
            memory,
            instruction: "",
            sync: &sync,
        };
        let out = self.call(F, |g, s| g.verify(s, &held, evidence))?;
        if out.is_ok() {
            self.synced(sync);
        }
        out.map_err(|message| self.refused(F, &message))
    }

    /// s_{t+1} = U(s_t, e_t, o_t): the program's memory becomes s_{t+1}. On an error it stays s_t.
    pub fn update(
        &mut self,
        event: bool,
        observation: &Observation,
    ) -> Result<&Memory, ProgramError> {
        const F: &str = "update";
        let mut memory = self
            .memory
            .take()
            .ok_or(ProgramError::NoMemory { function: F })?;
        let result = self.update_with(&mut memory, event, observation);
        match result {
            Ok(()) => Ok(self.memory.insert(memory)),
            Err(e) => {
                self.memory = Some(memory);
                Err(self.unsynced(e))
            }
        }
    }

    fn update_with(
        &mut self,
        memory: &mut Memory,
        event: bool,
        observation: &Observation,
    ) -> Result<(), ProgramError> {
        const F: &str = "update";
        let max_error_bytes = self.limits.max_error_bytes;
        let refused = |message: String| refused(F, &message, max_error_bytes);
        let sync = self.sync(F, memory, &observation.keypoints, None)?;
        let held = Held {
            memory,
            instruction: "",
            sync: &sync,
        };
        let next = self
            .call(F, |g, s| g.update(s, &held, event, observation))?
            .map_err(refused)?;
        let check = Check::new(F, &self.limits);
        match next {
            Next::Whole(next) => {
                check.memory(&next)?;
                *memory = next;
            }
            Next::Patch(patch) => apply_patch(&check, memory, patch)?,
        }
        self.synced(sync);
        Ok(())
    }

    /// What a call must send so that the instance holds `memory`, the names of `keypoints` and
    /// `instruction` (when given); 0.1.0 sends everything anyway and ignores it. Starts the
    /// instance when there is none.
    fn sync(
        &mut self,
        function: &'static str,
        memory: &Memory,
        keypoints: &[Keypoint],
        instruction: Option<&str>,
    ) -> Result<Sync, ProgramError> {
        let live = self.live_for(function)?;
        let held = &live.synced;
        Ok(Sync {
            memory: (!held.memory).then(|| memory.clone()),
            names: (!same_names(held.names.as_deref(), keypoints))
                .then(|| keypoints.iter().map(|k| k.name.clone()).collect()),
            instruction: instruction
                .filter(|i| held.instruction.as_deref() != Some(*i))
                .map(str::to_string),
        })
    }

    /// A call succeeded: the instance now holds the current memory and what `sync` sent.
    fn synced(&mut self, sync: Sync) {
        if let Some(live) = self.live.as_mut() {
            live.synced.memory = true;
            if sync.names.is_some() {
                live.synced.names = sync.names;
            }
            if sync.instruction.is_some() {
                live.synced.instruction = sync.instruction;
            }
        }
    }

    /// A call failed: the instance may hold anything now, so the next call sends everything.
    fn unsynced(&mut self, error: ProgramError) -> ProgramError {
        if let Some(live) = self.live.as_mut() {
            live.synced = Synced::default();
        }
        error
    }

    /// The program declined with `message`: kept cut and escaped.
    fn refused(&self, function: &'static str, message: &str) -> ProgramError {
        refused(function, message, self.limits.max_error_bytes)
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
        let value = out.map_err(|message| self.refused(F, &message))?;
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

    fn call<R: Footprint>(
        &mut self,
        function: &'static str,
        f: impl FnOnce(&dyn Guest, &mut Store<GuestState>) -> wasmtime::Result<R>,
    ) -> Result<R, ProgramError> {
        self.call_live(function, |live| f(live.guest.as_ref(), &mut live.store))
    }

    /// The live instance; a fresh one when there is none (or every call, with
    /// [`Limits::fresh_store_per_call`]), which holds nothing from the host yet. A fresh store
    /// starts with `fuel` (what the call may use): instantiating is paid from the call's budget.
    fn live_for(&mut self, function: &'static str) -> Result<&mut Live, ProgramError> {
        let fresh = self.limits.fresh_store_per_call
            && self.live.as_ref().is_some_and(|l| l.store.data().calls > 0);
        if self.live.is_none() || fresh {
            self.live = None;
            let budget = self.call_budget(function)?;
            let started = std::time::Instant::now();
            match self.instantiate(function, budget) {
                Ok(live) => self.live = Some(live),
                Err(e) => {
                    // A failed instantiation counts against the episode as a failed call does
                    // (its whole budget: the store, and what it used, are gone).
                    self.episode.fuel = self.episode.fuel.saturating_add(budget.fuel);
                    self.episode.wall = self.episode.wall.saturating_add(started.elapsed());
                    return Err(self.episode_bound(e, budget));
                }
            }
        }
        self.live.as_mut().ok_or(ProgramError::Trap {
            function,
            message: "no live instance".into(),
        })
    }

    /// What the next call may use: the per-call bounds, cut to what the episode has left.
    fn call_budget(&self, function: &'static str) -> Result<Budget, ProgramError> {
        let fuel_left = self.limits.episode_fuel.saturating_sub(self.episode.fuel);
        if fuel_left == 0 {
            return Err(ProgramError::EpisodeFuel {
                function,
                budget: self.limits.episode_fuel,
            });
        }
        let time_left = self
            .limits
            .episode_deadline
            .saturating_sub(self.episode.wall);
        if time_left.is_zero() {
            return Err(ProgramError::EpisodeDeadline {
                function,
                limit: self.limits.episode_deadline,
            });
        }
        Ok(Budget {
            fuel: self.limits.fuel.min(fuel_left),
            deadline: self.limits.deadline.min(time_left),
        })
    }

    /// A per-call bound hit under a budget the episode had cut: the episode's bound, not the call's.
    fn episode_bound(&self, error: ProgramError, budget: Budget) -> ProgramError {
        match error {
            ProgramError::OutOfFuel { function, .. } if budget.fuel < self.limits.fuel => {
                ProgramError::EpisodeFuel {
                    function,
                    budget: self.limits.episode_fuel,
                }
            }
            ProgramError::Deadline { function, .. } if budget.deadline < self.limits.deadline => {
                ProgramError::EpisodeDeadline {
                    function,
                    limit: self.limits.episode_deadline,
                }
            }
            other => other,
        }
    }

    /// Run `f` on a live instance under fresh per-call bounds (cut to what the episode has left);
    /// charge the result's bytes; classify a failure.
    fn call_live<R: Footprint>(
        &mut self,
        function: &'static str,
        f: impl FnOnce(&mut Live) -> wasmtime::Result<R>,
    ) -> Result<R, ProgramError> {
        let started = std::time::Instant::now();
        let budget = self.call_budget(function)?;
        let limits = self.limits.clone();
        let live = self.live_for(function)?;
        // A store no call has run on holds this call's budget, less what instantiating it used.
        let fresh = live.store.data().calls == 0;
        live.store.data_mut().calls += 1;
        live.store
            .set_epoch_deadline(deadline_ticks(budget.deadline));
        let data = live.store.data_mut();
        data.logs.clear();
        data.logs_dropped = 0;
        data.limiter.hit = false;
        data.random = crate::guest_state::RANDOM_SEED;
        if !fresh && let Err(e) = live.store.set_fuel(budget.fuel) {
            return Err(ProgramError::Trap {
                function,
                message: one_line(&e),
            });
        }

        let result = f(live);

        let remaining = live.store.get_fuel().unwrap_or(0);
        let mut fuel_used = budget.fuel.saturating_sub(remaining);
        // The result's bytes, lifted out of the guest by the host, are the call's work too.
        let result = result.and_then(|value| {
            let charge = u64::try_from(value.footprint())
                .unwrap_or(u64::MAX)
                .saturating_mul(RESULT_FUEL_PER_BYTE);
            fuel_used = fuel_used.saturating_add(charge);
            if fuel_used > budget.fuel {
                fuel_used = budget.fuel;
                return Err(wasmtime::Error::from(Trap::OutOfFuel));
            }
            Ok(value)
        });
        let data = live.store.data_mut();
        let stats = CallStats {
            function,
            fuel_used,
            memory_bytes: data.limiter.current_bytes,
            logs: std::mem::take(&mut data.logs),
            logs_dropped: data.logs_dropped,
        };
        let outcome = result.map_err(|e| {
            classify(
                function,
                &e,
                data,
                &stats.logs,
                &Limits {
                    fuel: budget.fuel,
                    deadline: budget.deadline,
                    ..limits
                },
            )
        });
        self.last = stats;
        self.episode.fuel = self.episode.fuel.saturating_add(fuel_used);
        self.episode.wall = self.episode.wall.saturating_add(started.elapsed());
        self.episode.calls += 1;
        match outcome {
            Ok(value) => Ok(value),
            Err(e) => {
                // The store is poisoned after a trap: drop it, the next call starts afresh.
                self.live = None;
                Err(self.episode_bound(e, budget))
            }
        }
    }

    fn instantiate(&self, function: &'static str, budget: Budget) -> Result<Live, ProgramError> {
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
        store.set_epoch_deadline(deadline_ticks(budget.deadline));
        let limits = Limits {
            fuel: budget.fuel,
            deadline: budget.deadline,
            ..self.limits.clone()
        };
        let fail = |store: &mut Store<GuestState>, e: wasmtime::Error| {
            let data = store.data_mut();
            let logs = std::mem::take(&mut data.logs);
            classify(function, &e, data, &logs, &limits)
        };
        if let Err(e) = store.set_fuel(budget.fuel) {
            return Err(fail(&mut store, e));
        }
        let instance: Instance = match self.link.instance_pre().instantiate(&mut store) {
            Ok(i) => i,
            Err(e) => return Err(fail(&mut store, e)),
        };
        let guest = match self.link.bind(&mut store, &instance) {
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
            guest,
            reward,
            synced: Synced::default(),
        })
    }
}

/// The program declined with `message`: kept cut to `max_bytes` and escaped.
fn refused(function: &'static str, message: &str, max_bytes: usize) -> ProgramError {
    ProgramError::Refused {
        function,
        message: crate::text::bounded(message, max_bytes),
    }
}

/// Apply an `update`'s patch to `memory` once every part of it passed its checks; on an error
/// `memory` is unchanged.
pub(crate) fn apply_patch(
    check: &Check<'_>,
    memory: &mut Memory,
    patch: MemoryPatch,
) -> Result<(), ProgramError> {
    let MemoryPatch {
        active,
        plan,
        bindings,
        counters,
        latches,
    } = patch;
    if let Some(plan) = &plan {
        check.plan(plan)?;
    }
    check.active(active, plan.as_ref().map_or(memory.plan.len(), Vec::len))?;
    if let Some(bindings) = &bindings {
        check.bindings(bindings)?;
    }
    if let Some(counters) = &counters {
        check.counters(counters)?;
    }
    if let Some(latches) = &latches {
        check.latches(latches)?;
    }
    // The memory the patch makes, in all.
    let total = [
        plan.as_ref().map_or(memory.plan.owned(), Footprint::owned),
        bindings
            .as_ref()
            .map_or(memory.bindings.owned(), Footprint::owned),
        counters
            .as_ref()
            .map_or(memory.counters.owned(), Footprint::owned),
        latches
            .as_ref()
            .map_or(memory.latches.owned(), Footprint::owned),
    ]
    .into_iter()
    .fold(std::mem::size_of::<Memory>(), usize::saturating_add);
    check.total("memory", total)?;
    memory.active = active;
    if let Some(plan) = plan {
        memory.plan = plan;
    }
    if let Some(bindings) = bindings {
        memory.bindings = bindings;
    }
    if let Some(counters) = counters {
        memory.counters = counters;
    }
    if let Some(latches) = latches {
        memory.latches = latches;
    }
    Ok(())
}

/// What one call may use.
#[derive(Debug, Clone, Copy)]
struct Budget {
    fuel: u64,
    deadline: std::time::Duration,
}

/// The epoch deadline of a call, in ticks from now (one extra: the current tick is partly gone).
fn deadline_ticks(deadline: std::time::Duration) -> u64 {
    let ticks = deadline.as_nanos().div_ceil(EPOCH_TICK.as_nanos());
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
    // Log lines are escaped already; cut to the error bound like any error string.
    let panic_message = || {
        logs.iter()
            .rev()
            .find_map(|l| l.message.strip_prefix(crate::PANIC_LOG_PREFIX))
            .map(|m| crate::text::bounded(m, limits.max_error_bytes))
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
            // wasmtime's text names the program's functions (its name section: the program's words).
            None => ProgramError::Trap {
                function,
                message: crate::text::bounded(&one_line(error), limits.max_error_bytes),
            },
        },
    }
}
