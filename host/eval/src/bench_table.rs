//! The bench's tables: CSR and TSR per task, per category and overall for each arm that ran
//! (baseline, HyMeS, HyMeS with stage prompts, the memoryless hierarchical baseline, oracle), each
//! TSR with its 95 % Wilson interval; where each failed baseline episode stalled and which tasks
//! are motor-limited (EVALUATION.md rule 3); the real-robot analogues apart; as text, JSON and
//! chart groups; and the ablation's rows (Table 3).

use hymes_arena::{Category, Task};
use hymes_loop::Arm;
use hymes_loop::record::EpisodeOutcome;
use serde::Serialize;

/// CSR and TSR of a set of episodes, as fractions, with the episode count and TSR's 95 %
/// Wilson interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Score {
    pub csr: f64,
    pub tsr: f64,
    /// Episodes scored.
    pub episodes: usize,
    /// TSR's 95 % Wilson score interval, `[low, high]` (`[0, 1]` for no episodes).
    pub tsr_95: [f64; 2],
}

/// The 95 % Wilson score interval of `successes` in `n` trials: `[low, high]` within 0..=1
/// (`[0, 1]` when `n` is 0). Unlike the normal approximation it stays inside 0..=1 and is not
/// empty at 0 or n successes.
pub fn wilson_95(successes: f64, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    const Z: f64 = 1.959_963_984_540_054;
    let n = n as f64;
    let p = (successes / n).clamp(0.0, 1.0);
    let z2 = Z * Z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At 0 or n successes the bound on that side is exactly 0 or 1 (rounding aside).
    let low = if p <= 0.0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let high = if p >= 1.0 {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    [low, high]
}

/// The mean CSR and TSR of `outcomes` (zero for none), with TSR's interval.
pub fn score<'a>(outcomes: impl IntoIterator<Item = &'a EpisodeOutcome>) -> Score {
    let (mut n, mut csr, mut tsr) = (0usize, 0.0, 0.0);
    for o in outcomes {
        n += 1;
        csr += o.csr;
        tsr += o.tsr;
    }
    if n == 0 {
        return Score {
            tsr_95: wilson_95(0.0, 0),
            ..Score::default()
        };
    }
    Score {
        csr: csr / n as f64,
        tsr: tsr / n as f64,
        episodes: n,
        tsr_95: wilson_95(tsr, n),
    }
}

/// One score per arm that ran (JSON: `baseline`, `hymes`, `hymes-prompted`, `hierarchical`,
/// `oracle`; an arm that did not run is left out).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct ArmScores {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baseline: Option<Score>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hymes: Option<Score>,
    #[serde(rename = "hymes-prompted", skip_serializing_if = "Option::is_none")]
    pub hymes_prompted: Option<Score>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hierarchical: Option<Score>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle: Option<Score>,
}

impl ArmScores {
    pub fn get(&self, arm: Arm) -> Option<Score> {
        match arm {
            Arm::Baseline => self.baseline,
            Arm::Hymes => self.hymes,
            Arm::HymesPrompted => self.hymes_prompted,
            Arm::Hierarchical => self.hierarchical,
            Arm::Oracle => self.oracle,
        }
    }

    fn slot(&mut self, arm: Arm) -> &mut Option<Score> {
        match arm {
            Arm::Baseline => &mut self.baseline,
            Arm::Hymes => &mut self.hymes,
            Arm::HymesPrompted => &mut self.hymes_prompted,
            Arm::Hierarchical => &mut self.hierarchical,
            Arm::Oracle => &mut self.oracle,
        }
    }
}

/// Where one failed baseline episode stalled (EVALUATION.md rule 3).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stall {
    pub seed: u64,
    /// The first ordered stage it did not complete (`None`: it completed every stage and still
    /// missed the goal, e.g. a pour too many).
    pub stage: Option<String>,
    /// Whether that stage is at or past the task's first memory-dependent decision.
    pub memory_dependent: bool,
}

/// The stall of a failed episode, or None for a success.
pub fn stall(o: &EpisodeOutcome) -> Option<Stall> {
    if o.tsr >= 1.0 {
        return None;
    }
    let done = o.stages.iter().take_while(|(_, d)| *d).count();
    Some(Stall {
        seed: o.seed,
        stage: o.stages.get(done).map(|(name, _)| name.clone()),
        memory_dependent: o.memory_stage.is_some_and(|m| done >= m as usize),
    })
}

/// More than this share of a task's failed baseline episodes stalling before its first
/// memory-dependent decision makes it motor-limited (EVALUATION.md rule 3).
pub const MOTOR_LIMITED_SHARE: f64 = 0.3;

#[derive(Debug, Serialize)]
pub struct Row {
    pub task: String,
    pub category: String,
    pub episodes: usize,
    #[serde(flatten)]
    pub scores: ArmScores,
    /// The task keeps its state in view: it has no aliasing witness and no memory-dependent
    /// decision, so it is exempt from `motor_limited` (it stays in its category and overall).
    pub no_witness: bool,
    /// More than 30 % of the baseline's failures stalled before the task's first
    /// memory-dependent decision: its baseline fails at motions, and the row says nothing about
    /// memory. False when the baseline did not run or the task has no witness.
    pub motor_limited: bool,
    /// The baseline's failed episodes and where each stalled (empty when it did not run).
    pub baseline_stalls: Vec<Stall>,
}

#[derive(Debug, Serialize)]
pub struct CategoryRow {
    pub category: String,
    #[serde(flatten)]
    pub scores: ArmScores,
}

/// The real-robot analogue tasks: their own table, never pooled into `overall`.
#[derive(Debug, Serialize)]
pub struct RealTable {
    pub rows: Vec<Row>,
    pub overall: ArmScores,
}

#[derive(Debug, Serialize)]
pub struct Table {
    /// The arms that ran, in table order.
    #[serde(skip)]
    pub arms: Vec<Arm>,
    /// The simulated memory tasks (the paper's 12 tasks, 160 episodes in its protocol).
    pub rows: Vec<Row>,
    pub categories: Vec<CategoryRow>,
    /// Over the simulated tasks' episodes only.
    pub overall: ArmScores,
    /// The real-robot analogues, when the run had any.
    pub real: Option<RealTable>,
}

/// A bench report: how it was made, then its table.
#[derive(Debug, Serialize)]
pub struct BenchReport<'a> {
    pub protocol: &'a hymes_loop::Protocol,
    #[serde(flatten)]
    pub table: &'a Table,
}

/// The table of `tasks` from each arm's outcomes (`runs`, in table order).
pub fn table(tasks: &[Task], runs: &[(Arm, Vec<EpisodeOutcome>)]) -> Table {
    let scores = |pred: &dyn Fn(&EpisodeOutcome) -> bool| {
        let mut out = ArmScores::default();
        for (arm, outcomes) in runs {
            *out.slot(*arm) = Some(score(outcomes.iter().filter(|o| pred(o))));
        }
        out
    };
    let is_real = |category: &str| category == Category::Real.as_str();
    let baseline = runs.iter().find(|(arm, _)| *arm == Arm::Baseline);
    let row = |t: &Task| {
        let mine = |o: &&EpisodeOutcome| o.task == t.id;
        let stalls: Vec<Stall> = baseline
            .map(|(_, o)| o.iter().filter(mine).filter_map(stall).collect())
            .unwrap_or_default();
        // The witness is the task's: any of its episodes (any arm) says whether it has one.
        let no_witness = runs
            .iter()
            .flat_map(|(_, o)| o.iter().filter(mine))
            .next()
            .is_some_and(|o| o.memory_stage.is_none());
        let before = stalls.iter().filter(|s| !s.memory_dependent).count();
        Row {
            task: t.id.clone(),
            category: t.category.as_str().into(),
            episodes: runs
                .first()
                .map_or(0, |(_, o)| o.iter().filter(mine).count()),
            scores: scores(&|o| o.task == t.id),
            no_witness,
            motor_limited: !no_witness
                && !stalls.is_empty()
                && before as f64 > MOTOR_LIMITED_SHARE * stalls.len() as f64,
            baseline_stalls: stalls,
        }
    };
    let (real, sim): (Vec<&Task>, Vec<&Task>) =
        tasks.iter().partition(|t| t.category == Category::Real);
    let mut categories: Vec<&str> = sim.iter().map(|t| t.category.as_str()).collect();
    categories.dedup();
    Table {
        arms: runs.iter().map(|(arm, _)| *arm).collect(),
        rows: sim.iter().map(|t| row(t)).collect(),
        categories: categories
            .into_iter()
            .map(|c| CategoryRow {
                category: c.into(),
                scores: scores(&|o| o.category == c),
            })
            .collect(),
        overall: scores(&|o| !is_real(&o.category)),
        real: (!real.is_empty()).then(|| RealTable {
            rows: real.iter().map(|t| row(t)).collect(),
            overall: scores(&|o| is_real(&o.category)),
        }),
    }
}

/// How a table heads an arm's columns.
pub fn heading(arm: Arm) -> &'static str {
    match arm {
        Arm::Baseline => "baseline",
        Arm::Hymes => "HyMeS",
        Arm::HymesPrompted => "HyMeS+prompts",
        Arm::Hierarchical => "hierarchical",
        Arm::Oracle => "oracle",
    }
}

/// The table as text: per task, per category, overall; the real-robot analogues apart. Each
/// arm shows CSR, TSR and TSR's 95 % interval in percent; a task row ends with its flags
/// (`motor-limited`, `no witness`).
pub fn render(t: &Table) -> String {
    let pct = |x: f64| format!("{:5.1}", 100.0 * x);
    let interval = |s: &Score| format!("{:>3.0}-{:<3.0}", 100.0 * s.tsr_95[0], 100.0 * s.tsr_95[1]);
    let mut out = String::new();
    let line =
        |out: &mut String, name: &str, category: &str, eps: String, s: &ArmScores, flags: &str| {
            out.push_str(&format!("{name:<40} {category:<13} {eps:>4}"));
            for arm in &t.arms {
                let s = s.get(*arm).unwrap_or_default();
                out.push_str(&format!(
                    "   {}  {} {}",
                    pct(s.csr),
                    pct(s.tsr),
                    interval(&s)
                ));
            }
            if !flags.is_empty() {
                out.push_str("   ");
                out.push_str(flags);
            }
            out.push('\n');
        };
    let header = |out: &mut String| {
        out.push_str(&format!("{:<40} {:<13} {:>4}", "task", "category", "eps"));
        for arm in &t.arms {
            out.push_str(&format!("   {:^20}", heading(*arm)));
        }
        out.push_str(&format!("\n{:<59}", ""));
        for _ in &t.arms {
            out.push_str(&format!("   {:>5}  {:>5} {:^7}", "CSR", "TSR", "95%"));
        }
        out.push('\n');
    };
    let flags = |r: &Row| {
        let mut f = Vec::new();
        if r.motor_limited {
            f.push("motor-limited");
        }
        if r.no_witness {
            f.push("no witness");
        }
        f.join(", ")
    };
    // The header, then one line per task.
    let tasks = |out: &mut String, rows: &[Row]| {
        header(out);
        for r in rows {
            line(
                out,
                &r.task,
                &r.category,
                r.episodes.to_string(),
                &r.scores,
                &flags(r),
            );
        }
    };
    let episodes = |rows: &[Row]| rows.iter().map(|r| r.episodes).sum::<usize>().to_string();
    if !t.rows.is_empty() {
        tasks(&mut out, &t.rows);
        out.push('\n');
        for c in &t.categories {
            let name = format!("[{}]", c.category);
            line(&mut out, &name, "", String::new(), &c.scores, "");
        }
        line(&mut out, "[overall]", "", episodes(&t.rows), &t.overall, "");
    }
    if let Some(real) = &t.real {
        out.push_str("\nreal-robot analogues (not part of the overall row):\n");
        tasks(&mut out, &real.rows);
        line(
            &mut out,
            "[real]",
            "",
            episodes(&real.rows),
            &real.overall,
            "",
        );
    }
    out
}

/// Where the baseline's failed episodes stalled, a line per task that has failures (rule 3):
/// how many failed, how many of them before the first memory-dependent decision, the stages
/// they stalled at, and the flag. Empty when the baseline did not run.
pub fn render_stalls(t: &Table) -> String {
    let rows = t
        .rows
        .iter()
        .chain(t.real.iter().flat_map(|r| r.rows.iter()));
    let mut out = String::new();
    for r in rows.filter(|r| !r.baseline_stalls.is_empty()) {
        let before = r
            .baseline_stalls
            .iter()
            .filter(|s| !s.memory_dependent)
            .count();
        let mut at: Vec<(String, usize)> = Vec::new();
        for s in &r.baseline_stalls {
            let name = s
                .stage
                .clone()
                .unwrap_or_else(|| "after the last stage".into());
            match at.iter_mut().find(|(n, _)| *n == name) {
                Some((_, k)) => *k += 1,
                None => at.push((name, 1)),
            }
        }
        let at: Vec<String> = at.into_iter().map(|(n, k)| format!("{n} x{k}")).collect();
        let verdict = if r.no_witness {
            "no witness (exempt)"
        } else if r.motor_limited {
            "MOTOR-LIMITED"
        } else {
            "memory"
        };
        out.push_str(&format!(
            "  {:<40} {:>3} failed, {:>3} before the memory decision: {verdict}; stalled at {}\n",
            r.task,
            r.baseline_stalls.len(),
            before,
            at.join(", ")
        ));
    }
    if out.is_empty() {
        return out;
    }
    format!("baseline failures, where they stalled (rule 3):\n{out}")
}

/// One row of the ablation (the paper's Table 3): a program variant and PACE sources under an
/// arm, over the ablation's tasks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AblationRow {
    pub variant: String,
    pub arm: Arm,
    /// `refined`, `first draft P(0)`, or `none` (the baseline).
    pub program: String,
    /// PACE's sources; none for the baseline.
    pub sources: Option<String>,
    pub episodes: usize,
    pub csr: f64,
    pub tsr: f64,
    /// TSR's 95 % Wilson interval.
    pub tsr_95: [f64; 2],
}

/// The ablation's rows as text: variant, episodes, CSR and TSR in percent, TSR's interval.
pub fn render_ablation(rows: &[AblationRow]) -> String {
    let mut out = format!(
        "{:<16} {:>4}   {:>5}  {:>5}  {:^7}\n",
        "variant", "eps", "CSR", "TSR", "95%"
    );
    for r in rows {
        out.push_str(&format!(
            "{:<16} {:>4}   {:5.1}  {:5.1}  {:>3.0}-{:<3.0}\n",
            r.variant,
            r.episodes,
            100.0 * r.csr,
            100.0 * r.tsr,
            100.0 * r.tsr_95[0],
            100.0 * r.tsr_95[1]
        ));
    }
    out
}

impl Table {
    /// TSR per category, overall and real, one value per arm in table order (the chart's groups).
    pub fn tsr_groups(&self) -> Vec<(String, Vec<f64>)> {
        let tsr = |s: &ArmScores| {
            self.arms
                .iter()
                .map(|a| s.get(*a).unwrap_or_default().tsr)
                .collect::<Vec<f64>>()
        };
        self.categories
            .iter()
            .map(|c| (c.category.clone(), tsr(&c.scores)))
            .chain((!self.rows.is_empty()).then(|| ("overall".to_string(), tsr(&self.overall))))
            .chain(
                self.real
                    .as_ref()
                    .map(|r| ("real".to_string(), tsr(&r.overall))),
            )
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hymes_arena::registry;
    use hymes_loop::record::Mode;
    use hymes_loop::{Actor, LoopConfig};

    pub(super) fn outcome(task: &str, category: &str, csr: f64, tsr: f64) -> EpisodeOutcome {
        EpisodeOutcome {
            index: 0,
            task: task.into(),
            category: category.into(),
            seed: 0,
            mode: Mode::Hymes,
            csr,
            tsr,
            stages: vec![],
            memory_stage: None,
            control_steps: 0,
            arena_steps: 0,
            ended: "goal".into(),
            failure: None,
            transitions: vec![],
            fuel_peak: 0,
            episode_fuel: 0,
            memory_peak: 0,
            held_chunks: 0,
            clamped_chunks: 0,
            digest: String::new(),
        }
    }

    #[test]
    fn table_averages_per_task_category_and_overall() {
        let tasks: Vec<Task> = registry().into_iter().take(2).collect();
        let (a, b) = (&tasks[0].id, &tasks[1].id);
        let c = tasks[0].category.as_str();
        let base = vec![outcome(a, c, 0.5, 0.0), outcome(b, c, 1.0, 1.0)];
        let ours = vec![
            outcome(a, c, 1.0, 1.0),
            outcome(a, c, 0.5, 0.0),
            outcome(b, c, 1.0, 1.0),
        ];
        let t = table(&tasks, &[(Arm::Baseline, base), (Arm::Hymes, ours)]);
        assert_eq!(t.rows[0].episodes, 1);
        assert_eq!(
            t.rows[0].scores.hymes.map(|s| (s.csr, s.tsr)),
            Some((0.75, 0.5))
        );
        assert_eq!(t.rows[0].scores.oracle, None, "the oracle arm did not run");
        assert_eq!(t.categories.len(), 1);
        assert_eq!(
            t.overall.baseline.map(|s| (s.csr, s.tsr)),
            Some((0.75, 0.5))
        );
        let third = 2.0 / 3.0;
        assert!((t.overall.hymes.expect("ran").tsr - third).abs() < 1e-12);
        let json = serde_json::to_value(&t).expect("json");
        for key in ["rows", "categories", "overall"] {
            assert!(json.get(key).is_some(), "{key}");
        }
        assert!(json["rows"][0]["baseline"]["csr"].is_number());
        assert!(json["rows"][0].get("oracle").is_none());
    }

    #[test]
    fn the_oracle_arm_has_its_column_in_every_table() {
        let tasks = registry();
        let (sim, real) = (
            &tasks[0],
            tasks.iter().find(|t| t.category == Category::Real),
        );
        let real = real.expect("a real task");
        let runs: Vec<(Arm, Vec<EpisodeOutcome>)> = [(Arm::Baseline, 0.0), (Arm::Hymes, 0.5)]
            .into_iter()
            .chain([(Arm::Oracle, 1.0)])
            .map(|(arm, tsr)| {
                let outcomes = vec![
                    outcome(&sim.id, sim.category.as_str(), tsr, tsr),
                    outcome(&real.id, "real", tsr, tsr),
                ];
                (arm, outcomes)
            })
            .collect();
        let t = table(&tasks, &runs);
        assert_eq!(
            t.rows[0].scores.oracle.map(|s| (s.csr, s.tsr)),
            Some((1.0, 1.0))
        );
        assert_eq!(t.categories[0].scores.oracle.map(|s| s.tsr), Some(1.0));
        assert_eq!(t.overall.oracle.map(|s| s.tsr), Some(1.0));
        let real_table = t.real.as_ref().expect("a real table");
        assert_eq!(real_table.overall.oracle.map(|s| s.tsr), Some(1.0));
        let json = serde_json::to_value(&t).expect("json");
        assert_eq!(json["rows"][0]["oracle"]["tsr"], 1.0);
        assert_eq!(json["overall"]["oracle"]["tsr"], 1.0);
        assert_eq!(json["real"]["rows"][0]["oracle"]["tsr"], 1.0);
        let text = render(&t);
        let head = text.lines().next().expect("a header");
        assert!(
            head.find("baseline") < head.find("HyMeS") && head.find("HyMeS") < head.find("oracle"),
            "{head}"
        );
        let overall = text
            .lines()
            .find(|l| l.starts_with("[overall]"))
            .expect("an overall line");
        assert!(
            overall.trim_end().ends_with("100.0  100.0  21-100"),
            "{overall}"
        );
        assert_eq!(
            t.tsr_groups().last().map(|g| g.1.clone()),
            Some(vec![0.0, 0.5, 1.0])
        );
        assert_eq!(t.arms, [Arm::Baseline, Arm::Hymes, Arm::Oracle]);
    }

    #[test]
    fn the_overall_row_is_the_simulated_tasks_and_the_real_analogues_a_table_of_their_own() {
        let tasks = registry();
        let sim: Vec<&Task> = tasks
            .iter()
            .filter(|t| t.category != Category::Real)
            .collect();
        assert_eq!(sim.iter().map(|t| t.episodes).sum::<u32>(), 160);
        let real = tasks
            .iter()
            .find(|t| t.category == Category::Real)
            .expect("a real task");
        let (s0, cat) = (&sim[0].id, sim[0].category.as_str());
        // The simulated task fails in both arms, the real one succeeds: pooling would give 0.5.
        let base = vec![
            outcome(s0, cat, 0.0, 0.0),
            outcome(&real.id, "real", 1.0, 1.0),
        ];
        let runs = [(Arm::Baseline, base.clone()), (Arm::Hymes, base.clone())];
        let t = table(&tasks, &runs);
        assert_eq!(t.overall.baseline.map(|s| (s.csr, s.tsr)), Some((0.0, 0.0)));
        assert_eq!(t.overall.hymes.map(|s| (s.csr, s.tsr)), Some((0.0, 0.0)));
        assert!(t.rows.iter().all(|r| r.category != "real"));
        let real_table = t.real.as_ref().expect("a real table");
        assert_eq!(
            real_table.overall.hymes.map(|s| (s.csr, s.tsr)),
            Some((1.0, 1.0))
        );
        assert_eq!(real_table.rows.len(), 3);
        let protocol = hymes_loop::Protocol::new(&LoopConfig::default(), Actor::Policy, vec![])
            .with_arms(&[Arm::Baseline, Arm::Hymes]);
        let json = serde_json::to_value(BenchReport {
            protocol: &protocol,
            table: &t,
        })
        .expect("json");
        for key in ["protocol", "rows", "categories", "overall", "real"] {
            assert!(json.get(key).is_some(), "{key}");
        }
        assert_eq!(json["protocol"]["perception"]["noise_m"], 0.005);
        assert_eq!(json["protocol"]["pace"]["sources"], "all");
        assert_eq!(json["protocol"]["arms"][1]["arm"], "hymes");
        assert_eq!(json["real"]["overall"]["hymes"]["tsr"], 1.0);
        // without real tasks there is no real table
        assert!(table(&tasks[..1], &runs).real.is_none());
    }
}

#[cfg(test)]
mod rule3 {
    use super::*;
    use hymes_arena::registry;
    use hymes_loop::record::Mode;

    /// A failed (or won) episode of `task` that completed `done` of its four stages, the
    /// memory decision at stage `memory`.
    fn episode(
        task: &str,
        seed: u64,
        done: usize,
        memory: Option<u32>,
        won: bool,
    ) -> EpisodeOutcome {
        let names = ["pick bottle", "pour 1", "pour 2", "place bottle"];
        let tsr = if won { 1.0 } else { 0.0 };
        EpisodeOutcome {
            index: seed as u32,
            seed,
            mode: Mode::Baseline,
            stages: names
                .iter()
                .enumerate()
                .map(|(k, n)| ((*n).to_string(), k < done))
                .collect(),
            memory_stage: memory,
            ended: "step limit".into(),
            ..super::tests::outcome(task, "counting", done as f64 / 4.0, tsr)
        }
    }

    #[test]
    fn wilson_intervals_hold_the_rate_and_stay_inside_0_and_1() {
        let [lo, hi] = wilson_95(5.0, 10);
        assert!(
            (lo - 0.2366).abs() < 1e-3 && (hi - 0.7634).abs() < 1e-3,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson_95(0.0, 10);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.2775).abs() < 1e-3, "{hi}");
        let [lo, hi] = wilson_95(10.0, 10);
        assert!((lo - 0.7225).abs() < 1e-3 && hi == 1.0, "{lo} {hi}");
        assert_eq!(wilson_95(0.0, 0), [0.0, 1.0]);
        // Three times the episodes: about 1/sqrt(3) the width.
        let w = |n: usize| {
            let [lo, hi] = wilson_95(0.5 * n as f64, n);
            hi - lo
        };
        assert!((w(480) / w(160) - 3f64.sqrt().recip()).abs() < 0.01);
    }

    #[test]
    fn a_task_whose_baseline_stalls_before_memory_matters_is_motor_limited() {
        let task = &registry()[3];
        let id = task.id.as_str();
        // 10 baseline episodes: 2 won, 8 failed; 3 of the failures before the memory stage (2).
        let mut base: Vec<EpisodeOutcome> =
            (0..2).map(|s| episode(id, s, 4, Some(2), true)).collect();
        base.extend((2..5).map(|s| episode(id, s, 1, Some(2), false)));
        base.extend((5..10).map(|s| episode(id, s, 2, Some(2), false)));
        let t = table(std::slice::from_ref(task), &[(Arm::Baseline, base.clone())]);
        let row = &t.rows[0];
        assert_eq!(row.baseline_stalls.len(), 8);
        assert_eq!(row.baseline_stalls[0].stage.as_deref(), Some("pour 1"));
        assert!(!row.baseline_stalls[0].memory_dependent);
        assert_eq!(row.baseline_stalls[7].stage.as_deref(), Some("pour 2"));
        assert!(row.baseline_stalls[7].memory_dependent);
        assert!(row.motor_limited, "3 of 8 is more than 30 %");
        assert!(!row.no_witness);
        // 2 of 8 before the memory stage: not motor-limited.
        base[2] = episode(id, 2, 3, Some(2), false);
        let t = table(std::slice::from_ref(task), &[(Arm::Baseline, base.clone())]);
        assert!(!t.rows[0].motor_limited);
        let text = render(&t);
        assert!(!text.contains("motor-limited"), "{text}");
        let stalls = render_stalls(&t);
        assert!(
            stalls.contains("8 failed,   2 before the memory decision: memory"),
            "{stalls}"
        );
        // Every stage completed and the goal missed (a pour too many) is a memory failure.
        assert_eq!(
            stall(&episode(id, 0, 4, Some(2), false)).map(|s| s.memory_dependent),
            Some(true)
        );
        // A task without a witness is exempt, whatever its stalls.
        let none: Vec<EpisodeOutcome> = (0..4).map(|s| episode(id, s, 0, None, false)).collect();
        let t = table(std::slice::from_ref(task), &[(Arm::Baseline, none)]);
        assert!(t.rows[0].no_witness && !t.rows[0].motor_limited);
        assert!(render(&t).contains("no witness"));
        let json = serde_json::to_value(&t).expect("json");
        assert_eq!(json["rows"][0]["no_witness"], true);
        assert_eq!(json["rows"][0]["motor_limited"], false);
        assert!(json["rows"][0]["baseline"]["tsr_95"].is_array());
    }
}
