//! The bench's runs: each arm (baseline, HyMeS, oracle; the ablation's program variants and PACE
//! sources) over a task set with the same policy, seeds and protocol, the programs chosen by
//! their manifests ([`crate::Bundled::serving`]).

use hymes_arena::{ArenaSimulator, Task};
use hymes_artifact::TrustPolicy;
use hymes_loop::record::{EpisodeOutcome, Identity, Mode};
use hymes_loop::{
    Actor, Arm, Backends, LoopConfig, Protocol, RunSetup, Sources, TaskProtocol, jobs,
};
use hymes_policy::PolicySource;

use crate::EvalError;
use crate::bundled::Bundled;
use crate::load::{Compiler, Loaded, load_trusted};

/// Which program of a task's lineage an arm runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// The program that serves the task (the newest in its lineage).
    Refined,
    /// Its first draft P(0): its parent.
    Draft,
}

/// One run of a comparison: a label, its arm, its program variant and PACE sources.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmRun {
    pub label: String,
    pub arm: Arm,
    pub variant: Variant,
    pub sources: Sources,
}

impl ArmRun {
    pub fn new(label: &str, arm: Arm, variant: Variant, sources: Sources) -> ArmRun {
        ArmRun {
            label: label.into(),
            arm,
            variant,
            sources,
        }
    }
}

/// The arms asked for, each once, in the order tables show them (baseline, hymes,
/// hymes-prompted, hierarchical, oracle).
pub fn in_table_order(arms: &[Arm]) -> Vec<Arm> {
    let mut out = arms.to_vec();
    out.sort();
    out.dedup();
    out
}

/// The main table's runs: one per arm in table order; the steered arms with `pace`'s sources.
pub fn table_runs(arms: &[Arm], pace: Sources) -> Vec<ArmRun> {
    in_table_order(arms)
        .into_iter()
        .map(|arm| {
            let sources = match arm {
                Arm::Baseline => Sources::ALL,
                _ => pace,
            };
            ArmRun::new(arm.as_str(), arm, Variant::Refined, sources)
        })
        .collect()
}

/// Table 3's runs: its five variants are HyMeS arms (one-shot P(0), vision-only, proprio-only,
/// both, full); the baseline and the oracle (the refined program, every source, the oracle
/// judging its stages: the ceiling) frame them when asked for.
pub fn ablation_runs(arms: &[Arm]) -> Vec<ArmRun> {
    let mut out = Vec::new();
    for arm in in_table_order(arms) {
        match arm {
            Arm::Baseline => out.push(ArmRun::new(
                "baseline",
                Arm::Baseline,
                Variant::Refined,
                Sources::ALL,
            )),
            Arm::Hymes => out.extend([
                ArmRun::new("one-shot P(0)", Arm::Hymes, Variant::Draft, Sources::ALL),
                ArmRun::new(
                    "vision-only",
                    Arm::Hymes,
                    Variant::Refined,
                    Sources::VISION_ONLY,
                ),
                ArmRun::new(
                    "proprio-only",
                    Arm::Hymes,
                    Variant::Refined,
                    Sources::PROPRIO_ONLY,
                ),
                ArmRun::new("both", Arm::Hymes, Variant::Refined, Sources::BOTH),
                ArmRun::new("full", Arm::Hymes, Variant::Refined, Sources::ALL),
            ]),
            other => out.push(ArmRun::new(
                other.as_str(),
                other,
                Variant::Refined,
                Sources::ALL,
            )),
        }
    }
    out
}

/// The loaded programs of a bench and which one serves each task in each variant; each distinct
/// program is loaded once.
#[derive(Debug)]
pub struct BenchPrograms {
    loaded: Vec<Loaded>,
    /// (task id, variant, index into `loaded`).
    chosen: Vec<(String, Variant, usize)>,
}

impl BenchPrograms {
    /// The programs of `bundled` serving `tasks` in each of `variants`, admitted under `trust`
    /// and loaded with `compiler`.
    pub fn from_bundled(
        bundled: &Bundled,
        tasks: &[Task],
        variants: &[Variant],
        trust: Option<&TrustPolicy>,
        compiler: &dyn Compiler,
    ) -> Result<BenchPrograms, EvalError> {
        let mut out = BenchPrograms {
            loaded: Vec::new(),
            chosen: Vec::new(),
        };
        let mut digests: Vec<hymes_artifact::Digest> = Vec::new();
        for task in tasks {
            for &variant in variants {
                let program = match variant {
                    Variant::Refined => bundled.serving(task)?,
                    Variant::Draft => bundled.draft_serving(task)?,
                };
                let index = match digests.iter().position(|d| *d == program.digest) {
                    Some(i) => i,
                    None => {
                        out.loaded
                            .push(load_trusted(&program.candidate(), trust, compiler)?);
                        digests.push(program.digest);
                        digests.len() - 1
                    }
                };
                out.chosen.push((task.id.clone(), variant, index));
            }
        }
        Ok(out)
    }

    /// `program` serving every one of `tasks` as their refined program (a bench of a program
    /// from outside the bundled set: `hymes bench --program`; it has no draft).
    pub fn single(program: Loaded, tasks: &[Task]) -> BenchPrograms {
        BenchPrograms {
            loaded: vec![program],
            chosen: tasks
                .iter()
                .map(|t| (t.id.clone(), Variant::Refined, 0))
                .collect(),
        }
    }

    /// The program `task` runs in `variant`, if one was loaded for it.
    pub fn program(&self, task: &str, variant: Variant) -> Option<&Loaded> {
        self.index(task, variant).map(|i| &self.loaded[i])
    }

    fn index(&self, task: &str, variant: Variant) -> Option<usize> {
        self.chosen
            .iter()
            .find(|(t, v, _)| t == task && *v == variant)
            .map(|(_, _, i)| *i)
    }
}

/// What every run of a bench shares.
#[derive(Debug, Clone, Copy)]
pub struct BenchSetup<'a> {
    pub tasks: &'a [Task],
    /// Episodes per task (None: each task's protocol count).
    pub episodes: Option<u32>,
    /// First seed of every task.
    pub seed: u64,
    pub programs: &'a BenchPrograms,
    pub policy: &'a PolicySource,
    pub actor: Actor,
    /// The loop's settings; each run sets its own PACE sources and judge.
    pub config: &'a LoopConfig,
}

/// Runs `setup.tasks` under one arm; outcomes in job order. `on_episode` is called as each
/// episode ends (a progress bar).
pub fn run_arm(
    arm: &ArmRun,
    setup: &BenchSetup<'_>,
    mut on_episode: impl FnMut(),
) -> Result<Vec<EpisodeOutcome>, EvalError> {
    let mut config = setup.config.clone();
    config.pace.sources = arm.sources;
    arm.arm.configure(&mut config);
    let simulator = ArenaSimulator::new(setup.tasks.to_vec()).with_physics(config.physics);
    let specs: Vec<_> = setup.tasks.iter().map(Task::spec).collect();
    let all = jobs(&specs, setup.episodes, setup.seed);
    let mode = arm.arm.mode();
    // One loop run per program: every episode of a run shares one loaded program.
    let mut groups: Vec<(Option<usize>, Vec<hymes_loop::Job>)> = Vec::new();
    for job in &all {
        let program = match mode {
            Mode::Baseline => None,
            Mode::Hymes => Some(setup.programs.index(&job.task.id, arm.variant).ok_or_else(
                || {
                    EvalError::Serving(format!(
                        "no program was loaded for {} ({:?})",
                        job.task.id, arm.variant
                    ))
                },
            )?),
        };
        match groups.iter_mut().find(|(p, _)| *p == program) {
            Some((_, g)) => g.push(job.clone()),
            None => groups.push((program, vec![job.clone()])),
        }
    }
    let mut outcomes = Vec::with_capacity(all.len());
    for (program, jobs) in &groups {
        let run = RunSetup {
            simulator: &simulator,
            backends: Backends::standard(setup.policy, &config),
            program: program.map(|i| &setup.programs.loaded[i].program),
            mode,
            actor: setup.actor,
            config: &config,
        };
        outcomes.extend(hymes_loop::run(run, jobs, |_| on_episode())?);
    }
    outcomes.sort_by_key(|o| o.index);
    Ok(outcomes)
}

/// The protocol of a bench over `setup.tasks` (EVALUATION.md rule 6): seeds, episodes, step
/// limits, the policy's and the refined program's digests per task, and the loop's settings.
pub fn bench_protocol(setup: &BenchSetup<'_>, policy: &Identity) -> Protocol {
    let per_task = setup
        .tasks
        .iter()
        .map(|t| {
            let n = setup.episodes.unwrap_or(t.episodes);
            TaskProtocol {
                id: t.id.clone(),
                category: t.category.as_str().into(),
                episodes: n,
                seeds: [setup.seed, setup.seed + u64::from(n.max(1)) - 1],
                step_limit: t.step_limit,
                policy: policy.clone(),
                program: setup
                    .programs
                    .program(&t.id, Variant::Refined)
                    .map(|l| l.identity.clone()),
            }
        })
        .collect();
    Protocol::new(setup.config, setup.actor, per_task)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arms_run_once_each_in_table_order() {
        let asked = [Arm::Oracle, Arm::Baseline, Arm::Oracle];
        assert_eq!(in_table_order(&asked), [Arm::Baseline, Arm::Oracle]);
        assert_eq!(in_table_order(&Arm::ALL), Arm::ALL);
        let runs = table_runs(&asked, Sources::BOTH);
        assert_eq!(runs.len(), 2);
        assert_eq!(
            runs[0].sources,
            Sources::ALL,
            "the baseline has no PACE to restrict"
        );
        assert_eq!(runs[1].sources, Sources::BOTH);
    }

    #[test]
    fn the_ablation_frames_its_five_variants_with_the_arms_asked_for() {
        let labels: Vec<String> = ablation_runs(&Arm::ALL)
            .into_iter()
            .map(|r| r.label)
            .collect();
        assert_eq!(
            labels,
            [
                "baseline",
                "one-shot P(0)",
                "vision-only",
                "proprio-only",
                "both",
                "full",
                "hymes-prompted",
                "hierarchical",
                "oracle"
            ]
        );
        let only = ablation_runs(&[Arm::Hymes]);
        assert_eq!(only.len(), 5);
        assert_eq!(
            only.iter().filter(|r| r.variant == Variant::Draft).count(),
            1
        );
    }
}
