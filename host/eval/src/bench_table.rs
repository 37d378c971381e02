//! The bench's tables: CSR and TSR per task, per category and overall for each arm that ran
//! (baseline, HyMeS, oracle), the real-robot analogues apart; as text, JSON and chart groups; and
//! the ablation's rows (Table 3).

use hymes_arena::{Category, Task};
use hymes_loop::Arm;
use hymes_loop::record::EpisodeOutcome;
use serde::Serialize;

/// CSR and TSR of a set of episodes, as fractions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Score {
    pub csr: f64,
    pub tsr: f64,
}

/// The mean CSR and TSR of `outcomes` (zero for none).
pub fn score<'a>(outcomes: impl IntoIterator<Item = &'a EpisodeOutcome>) -> Score {
    let (mut n, mut csr, mut tsr) = (0.0, 0.0, 0.0);
    for o in outcomes {
        n += 1.0;
        csr += o.csr;
        tsr += o.tsr;
    }
    if n == 0.0 {
        return Score::default();
    }
    Score {
        csr: csr / n,
        tsr: tsr / n,
    }
}

/// One score per arm that ran (JSON: `baseline`, `hymes`, `oracle`; an arm that did not run is
/// left out).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct ArmScores {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baseline: Option<Score>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hymes: Option<Score>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle: Option<Score>,
}

impl ArmScores {
    pub fn get(&self, arm: Arm) -> Option<Score> {
        match arm {
            Arm::Baseline => self.baseline,
            Arm::Hymes => self.hymes,
            Arm::Oracle => self.oracle,
        }
    }

    fn slot(&mut self, arm: Arm) -> &mut Option<Score> {
        match arm {
            Arm::Baseline => &mut self.baseline,
            Arm::Hymes => &mut self.hymes,
            Arm::Oracle => &mut self.oracle,
        }
    }
}

#[derive(Debug, Serialize)]
pub struct Row {
    pub task: String,
    pub category: String,
    pub episodes: usize,
    #[serde(flatten)]
    pub scores: ArmScores,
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
    let row = |t: &Task| Row {
        task: t.id.clone(),
        category: t.category.as_str().into(),
        episodes: runs
            .first()
            .map_or(0, |(_, o)| o.iter().filter(|o| o.task == t.id).count()),
        scores: scores(&|o| o.task == t.id),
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
        Arm::Oracle => "oracle",
    }
}

/// The table as text: per task, per category, overall; the real-robot analogues apart.
pub fn render(t: &Table) -> String {
    let pct = |x: f64| format!("{:5.1}", 100.0 * x);
    let mut out = String::new();
    let line = |out: &mut String, name: &str, category: &str, eps: String, s: &ArmScores| {
        out.push_str(&format!("{name:<40} {category:<13} {eps:>4}"));
        for arm in &t.arms {
            let s = s.get(*arm).unwrap_or_default();
            out.push_str(&format!("   {}  {}", pct(s.csr), pct(s.tsr)));
        }
        out.push('\n');
    };
    let header = |out: &mut String| {
        out.push_str(&format!("{:<40} {:<13} {:>4}", "task", "category", "eps"));
        for arm in &t.arms {
            out.push_str(&format!("   {:^12}", heading(*arm)));
        }
        out.push_str(&format!("\n{:<59}", ""));
        for _ in &t.arms {
            out.push_str(&format!("   {:>5}  {:>5}", "CSR", "TSR"));
        }
        out.push('\n');
    };
    // The header, then one line per task.
    let tasks = |out: &mut String, rows: &[Row]| {
        header(out);
        for r in rows {
            line(out, &r.task, &r.category, r.episodes.to_string(), &r.scores);
        }
    };
    let episodes = |rows: &[Row]| rows.iter().map(|r| r.episodes).sum::<usize>().to_string();
    if !t.rows.is_empty() {
        tasks(&mut out, &t.rows);
        out.push('\n');
        for c in &t.categories {
            let name = format!("[{}]", c.category);
            line(&mut out, &name, "", String::new(), &c.scores);
        }
        line(&mut out, "[overall]", "", episodes(&t.rows), &t.overall);
    }
    if let Some(real) = &t.real {
        out.push_str("\nreal-robot analogues (not part of the overall row):\n");
        tasks(&mut out, &real.rows);
        line(&mut out, "[real]", "", episodes(&real.rows), &real.overall);
    }
    out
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
}

/// The ablation's rows as text: variant, episodes, CSR and TSR in percent.
pub fn render_ablation(rows: &[AblationRow]) -> String {
    let mut out = format!(
        "{:<16} {:>4}   {:>5}  {:>5}\n",
        "variant", "eps", "CSR", "TSR"
    );
    for r in rows {
        out.push_str(&format!(
            "{:<16} {:>4}   {:5.1}  {:5.1}\n",
            r.variant,
            r.episodes,
            100.0 * r.csr,
            100.0 * r.tsr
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

    fn outcome(task: &str, category: &str, csr: f64, tsr: f64) -> EpisodeOutcome {
        EpisodeOutcome {
            index: 0,
            task: task.into(),
            category: category.into(),
            seed: 0,
            mode: Mode::Hymes,
            csr,
            tsr,
            stages: vec![],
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
            t.rows[0].scores.hymes,
            Some(Score {
                csr: 0.75,
                tsr: 0.5
            })
        );
        assert_eq!(t.rows[0].scores.oracle, None, "the oracle arm did not run");
        assert_eq!(t.categories.len(), 1);
        assert_eq!(
            t.overall.baseline,
            Some(Score {
                csr: 0.75,
                tsr: 0.5
            })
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
        assert_eq!(t.arms, Arm::ALL);
        assert_eq!(t.rows[0].scores.oracle, Some(Score { csr: 1.0, tsr: 1.0 }));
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
        assert!(overall.trim_end().ends_with("100.0  100.0"), "{overall}");
        assert_eq!(
            t.tsr_groups().last().map(|g| g.1.clone()),
            Some(vec![0.0, 0.5, 1.0])
        );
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
        assert_eq!(t.overall.baseline, Some(Score::default()));
        assert_eq!(t.overall.hymes, Some(Score::default()));
        assert!(t.rows.iter().all(|r| r.category != "real"));
        let real_table = t.real.as_ref().expect("a real table");
        assert_eq!(real_table.overall.hymes, Some(Score { csr: 1.0, tsr: 1.0 }));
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
