//! The arena policy, unsteered, on every registry task: TSR and CSR on the task's demo variant
//! (the configuration its demonstrations were recorded on: motor competence) and on the
//! evaluation task (seeds 0..episodes: where the task needs memory, an unsteered Markovian policy
//! should fail).
//!
//! The closed loop is the one `hymes bench` runs and host/policy/tests/arena_policy.rs tests:
//! sample an 8-step chunk from `arena.policy_observation()`, pass it through the SO-101 safety
//! envelope, execute its first 4 rows, repeat until the arena's step limit.
//!
//! The policy is told the task instruction, or with `--sub-instructions` the name of the stage
//! the arena says is active (what a program that tracks the stages perfectly would give it: the
//! motor ceiling of stage conditioning). `--seed FIRST` starts the seeds there (development
//! seeds: 10000).
//!
//! ```text
//! scripts/setup-onnxruntime
//! cargo run --release -p hymes-policy --example arena_eval \
//!     [-- --policy DIR] [--task ID ...] [--episodes N] [--seed FIRST] [--sub-instructions] [--verbose]
//! ```

use std::path::PathBuf;
use std::time::Instant;

use hymes_arena::catalog::Kind;
use hymes_arena::tasks::Task;
use hymes_arena::{Arena, Check, GroundTruth, Item, registry};
use hymes_policy::{Episode, GuidedSampler, Policy, Rng, SafetyEnvelope, Verdict};

/// Rows executed from each sampled chunk.
const EXECUTE: usize = 4;

#[derive(Debug, Default, Clone, Copy)]
struct Score {
    episodes: usize,
    tsr: f64,
    csr: f64,
    /// Share of the stages whose check came true at some step, in any order.
    met: f64,
    clamped_chunks: usize,
    chunks: usize,
}

impl Score {
    fn add(&mut self, run: &Run) {
        let (arena, chunks, clamped) = (&run.arena, run.chunks, run.clamped);
        self.episodes += 1;
        self.tsr += arena.tsr();
        self.csr += arena.csr();
        self.met += run.met.iter().filter(|m| **m).count() as f64 / run.met.len().max(1) as f64;
        self.chunks += chunks;
        self.clamped_chunks += clamped;
    }

    fn tsr(&self) -> f64 {
        self.tsr / self.episodes.max(1) as f64
    }

    fn csr(&self) -> f64 {
        self.csr / self.episodes.max(1) as f64
    }

    fn met(&self) -> f64 {
        self.met / self.episodes.max(1) as f64
    }
}

/// Whether `check` holds in `truth` (the arena's own stage checks, read off its ground truth).
fn holds(check: &Check, truth: &GroundTruth) -> bool {
    let item = |i: &Item| truth.items.iter().find(|t| t.name == i.name());
    let held = |i: &Item| truth.held.as_deref() == Some(i.name());
    let rail = |h: &Item| match (h.kind(), item(h).and_then(|t| t.opening_m)) {
        (Kind::Handle { travel_m, .. }, Some(open)) => open / travel_m,
        _ => 0.0,
    };
    let pours = |t: &Item| truth.pours.get(t.name()).copied().unwrap_or(0);
    match check {
        Check::Holding(i) => held(i),
        Check::Lifted(i, z) => held(i) && item(i).is_some_and(|t| t.position_m[2] > *z),
        Check::Inside(i, c) => item(i).is_some_and(|t| t.support == format!("in {}", c.name())),
        Check::RestingNear {
            item: i,
            xy_m,
            radius_m,
        } => item(i).is_some_and(|t| {
            let (dx, dy) = (t.position_m[0] - xy_m[0], t.position_m[1] - xy_m[1]);
            t.support == "table" && dx.hypot(dy) <= *radius_m
        }),
        Check::PoursAtLeast(t, n) => pours(t) >= *n,
        Check::PoursExactly(t, n) => pours(t) == *n,
        Check::PressesAtLeast(n) => truth.presses >= *n,
        Check::PressesExactly(n) => truth.presses == *n,
        Check::Opened(h) => rail(h) >= 0.8,
        Check::Shut(h) => rail(h) <= 0.1,
        // Only the button's goal uses it, never a stage this example scores.
        Check::AtRest { .. } => false,
        Check::Untouched(i, p) => {
            !held(i)
                && item(i).is_some_and(|t| {
                    t.position_m
                        .iter()
                        .zip(p)
                        .all(|(a, b)| (a - b).abs() < 1e-6)
                })
        }
    }
}

/// One episode's outcome.
struct Run {
    arena: Arena,
    chunks: usize,
    clamped: usize,
    /// Per stage: its check came true (after having been false) at some step, in any order. An
    /// ordered stage done out of order, or a skill repeated the wrong number of times, still
    /// counts: this is motor competence, not task success.
    met: Vec<bool>,
}

/// One unsteered episode to the step limit.
fn episode(
    policy: &mut Policy,
    task: &Task,
    seed: u64,
    noise_seed: u64,
    sub_instructions: bool,
) -> Run {
    let m = policy.manifest.clone();
    let norm = m.action_normalization();
    let envelope = SafetyEnvelope::so101();
    let mut sampler = GuidedSampler::new(m.sampling.steps, m.sampling.time_convention);
    let mut rng = Rng::new(noise_seed);
    let mut arena = Arena::new(task, seed);
    let (mut chunks, mut clamped) = (0, 0);
    let checks: Vec<Check> = arena.stages().iter().map(|st| st.check.clone()).collect();
    let mut met = vec![false; checks.len()];
    let mut was_false = vec![false; checks.len()];
    let mut observe = |arena: &Arena| {
        let truth = arena.ground_truth();
        for (k, c) in checks.iter().enumerate() {
            if holds(c, &truth) {
                met[k] |= was_false[k];
            } else {
                was_false[k] = true;
            }
        }
    };
    observe(&arena);
    while !arena.is_done() {
        let obs: Vec<f64> = arena
            .policy_observation()
            .iter()
            .map(|v| f64::from(*v))
            .collect();
        // The task instruction, or with --sub-instructions the arena's own active stage (the
        // sub-instruction a program that tracks the stages perfectly would give).
        let done = arena.stage_progress().iter().filter(|d| **d).count();
        let instruction = match arena.stages().get(done) {
            Some(stage) if sub_instructions => stage.name.clone(),
            _ => task.instruction.clone(),
        };
        let context = policy
            .encode_instructed(&obs, &[&instruction])
            .expect("encode");
        let noise = rng.normals(m.actions.horizon * m.actions.dim);
        let mut episodes = [Episode {
            context: &context,
            noise: &noise,
            guidance: None,
            provider: None,
        }];
        let sample = sampler
            .sample(policy, &mut episodes)
            .expect("sample")
            .remove(0);
        let safe = envelope.apply(&arena.joints(), &norm.denormalize(&sample.chunk));
        chunks += 1;
        if safe.verdict != Verdict::Passed {
            clamped += 1;
        }
        for row in safe.chunk.chunks(6).take(EXECUTE) {
            if arena.is_done() {
                break;
            }
            let mut a = [0.0; 6];
            a.copy_from_slice(row);
            arena.step(&a);
            observe(&arena);
        }
    }
    Run {
        arena,
        chunks,
        clamped,
        met,
    }
}

/// What a run scores: its seeds and what the policy is told.
#[derive(Debug, Clone, Copy)]
struct Protocol {
    first_seed: u64,
    episodes: u32,
    sub_instructions: bool,
    verbose: bool,
}

fn score(policy: &mut Policy, task: &Task, p: Protocol) -> Score {
    let (episodes, verbose) = (p.episodes, p.verbose);
    let mut s = Score::default();
    for seed in p.first_seed..p.first_seed + u64::from(episodes) {
        let run = episode(policy, task, seed, 500 + seed, p.sub_instructions);
        let arena = &run.arena;
        if verbose {
            let names = |pick: &dyn Fn(usize) -> bool| -> String {
                let v: Vec<&str> = arena
                    .stages()
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| pick(*k))
                    .map(|(_, st)| st.name.as_str())
                    .collect();
                v.join(", ")
            };
            let progress = arena.stage_progress();
            eprintln!(
                "  {} seed {seed}: tsr {} csr {:.2}, done [{}], met in any order [{}], holding {:?}",
                task.id,
                arena.tsr(),
                arena.csr(),
                names(&|k| progress[k]),
                names(&|k| run.met[k]),
                arena.ground_truth().held
            );
        }
        s.add(&run);
    }
    s
}

fn main() {
    let mut policy_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/arena-policy");
    let mut only: Vec<String> = Vec::new();
    let mut verbose = false;
    let mut sub_instructions = false;
    let mut first_seed = 0u64;
    let mut episodes: Option<u32> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--policy" => policy_dir = args.next().expect("--policy DIR").into(),
            "--task" => only.push(args.next().expect("--task ID")),
            "--verbose" => verbose = true,
            "--sub-instructions" => sub_instructions = true,
            "--seed" => {
                first_seed = args
                    .next()
                    .and_then(|n| n.parse().ok())
                    .expect("--seed FIRST");
            }
            "--episodes" => {
                episodes = Some(
                    args.next()
                        .and_then(|n| n.parse().ok())
                        .expect("--episodes N"),
                );
            }
            other => panic!(
                "unknown argument {other:?} (use --policy DIR, --task ID, --episodes N, --seed FIRST, --sub-instructions, --verbose)"
            ),
        }
    }
    let mut policy = Policy::load(&policy_dir).unwrap_or_else(|e| panic!("{e}"));
    let mut tasks: Vec<(String, Task)> =
        registry().into_iter().map(|t| (t.id.clone(), t)).collect();
    // The single-object transfer the policy's first demonstrations show (not a registry task).
    let single = Task::by_id("transfer-butter-cheese-plate")
        .expect("task")
        .with_objects(&[Item::Butter]);
    tasks.push((single.id.clone(), single));
    if !only.is_empty() {
        tasks.retain(|(id, _)| only.contains(id));
    }
    println!(
        "policy: {}, seeds {first_seed}.., told {}",
        policy_dir.display(),
        if sub_instructions {
            "the active stage's name (the arena's own progress)"
        } else {
            "the task instruction"
        }
    );
    println!(
        "| task | episodes | demo variant TSR | CSR | checks met | evaluation TSR | CSR | checks met |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let started = Instant::now();
    let (mut chunks, mut clamped) = (0, 0);
    for (id, task) in &tasks {
        let demo = task.demo_variant();
        let n = episodes.unwrap_or(task.episodes);
        let protocol = Protocol {
            first_seed,
            episodes: n,
            sub_instructions,
            verbose,
        };
        let eval = score(&mut policy, task, protocol);
        let (d, same) = if demo == *task {
            (eval, " (=)")
        } else {
            (score(&mut policy, &demo, protocol), "")
        };
        chunks += eval.chunks + if same.is_empty() { d.chunks } else { 0 };
        clamped += eval.clamped_chunks + if same.is_empty() { d.clamped_chunks } else { 0 };
        println!(
            "| {id} | {n} | {:.2}{same} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
            d.tsr(),
            d.csr(),
            d.met(),
            eval.tsr(),
            eval.csr(),
            eval.met()
        );
    }
    println!(
        "{chunks} chunks sampled ({clamped} clamped by the safety envelope) in {:.1} s",
        started.elapsed().as_secs_f64()
    );
}
