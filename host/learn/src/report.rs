//! The report: `report.json` (settings, every round with its verdict and reason, the kept
//! programs, the held-out run) and `tsr.svg` (TSR by round: the current program's line, each
//! candidate that was validated a point, kept or rejected).

use std::path::Path;

use hymes_eval::TaskScore;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::learner::Settings;
use crate::state::State;

/// One round in the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundLine {
    pub round: u32,
    pub kept: bool,
    pub reason: String,
    /// The candidate's scores over all tasks (none when it did not build or load).
    pub candidate: Option<TaskScore>,
    /// The current program's after this round.
    pub current: TaskScore,
    pub parent: String,
    pub artifact: Option<String>,
    pub agent: Option<crate::agent::AgentOutcome>,
    pub changed: Vec<String>,
    pub seconds: f64,
}

/// The held-out scores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeldoutLine {
    pub seeds: [u64; 2],
    /// How the held-out runs were made (EVALUATION.md rule 6).
    pub protocol: hymes_loop::Protocol,
    pub initial: Vec<TaskScore>,
    pub last: Vec<TaskScore>,
    pub last_program: String,
}

/// `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub hymes_version: String,
    pub program: String,
    pub agent: String,
    pub tasks: Vec<String>,
    pub development_seeds: [u64; 2],
    pub margin: f64,
    /// How the development runs were made (seeds, step limits, perception, VLM, PACE, digests).
    pub protocol: hymes_loop::Protocol,
    pub initial: TaskScore,
    pub last: TaskScore,
    pub last_artifact: String,
    pub rounds: Vec<RoundLine>,
    pub heldout: Option<HeldoutLine>,
}

impl Report {
    /// The report of a state.
    pub fn of(state: &State, settings: &Settings) -> Report {
        let mut current = state.initial.evaluation.overall();
        let rounds = state
            .rounds
            .iter()
            .map(|r| {
                let candidate = r.candidate.as_ref().map(|c| c.overall());
                if r.kept
                    && let Some(c) = &candidate
                {
                    current = c.clone();
                }
                RoundLine {
                    round: r.round,
                    kept: r.kept,
                    reason: r.reason.clone(),
                    candidate,
                    current: current.clone(),
                    parent: r.parent.clone(),
                    artifact: r.artifact.clone(),
                    agent: r.agent.as_ref().map(|a| a.outcome.clone()),
                    changed: r.changed.clone(),
                    seconds: r.seconds,
                }
            })
            .collect();
        let f = &state.fingerprint;
        Report {
            hymes_version: env!("CARGO_PKG_VERSION").into(),
            program: f.program.clone(),
            agent: f.agent.clone(),
            tasks: f.tasks.clone(),
            development_seeds: [f.seed, f.seed + u64::from(f.episodes.max(1)) - 1],
            margin: f.margin,
            protocol: state.initial.evaluation.report.settings.protocol.clone(),
            initial: state.initial.evaluation.overall(),
            last: state.current.evaluation.overall(),
            last_artifact: state.current.artifact.clone(),
            rounds,
            heldout: state.heldout.as_ref().map(|h| HeldoutLine {
                seeds: [
                    settings.eval_seed,
                    settings.eval_seed + u64::from(settings.eval_episodes.max(1)) - 1,
                ],
                protocol: h.last.report.settings.protocol.clone(),
                initial: h.initial.report.scores.clone(),
                last: h.last.report.scores.clone(),
                last_program: h.program.clone(),
            }),
        }
    }

    /// Write `report.json` and `tsr.svg` into `out`.
    pub fn write(&self, out: &Path) -> Result<(), LearnError> {
        let json = out.join("report.json");
        let text = serde_json::to_string_pretty(self).map_err(|e| LearnError::State {
            path: json.clone(),
            reason: e.to_string(),
        })?;
        crate::error::write(&json, text + "\n")?;
        let svg = out.join("tsr.svg");
        self.chart(&svg)
            .map_err(|reason| LearnError::Chart { path: svg, reason })
    }

    fn chart(&self, path: &Path) -> Result<(), String> {
        let e = |e: &dyn std::fmt::Display| e.to_string();
        let rounds = self.rounds.len() as u32;
        let root = SVGBackend::new(path, (160 + 60 * rounds.max(3), 400)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "hymes learn: TSR by round (development seeds)",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(44)
            .build_cartesian_2d(-0.5..(rounds as f64 + 0.5), 0.0..100.0)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_labels(rounds as usize + 1)
            .x_label_formatter(&|x| format!("{x:.0}"))
            .x_desc("round")
            .y_desc("TSR %")
            .draw()
            .map_err(|x| e(&x))?;
        let line: Vec<(f64, f64)> = std::iter::once((0.0, 100.0 * self.initial.tsr))
            .chain(
                self.rounds
                    .iter()
                    .map(|r| (f64::from(r.round), 100.0 * r.current.tsr)),
            )
            .collect();
        let blue = RGBColor(40, 90, 170);
        chart
            .draw_series(LineSeries::new(line, blue.stroke_width(2)))
            .map_err(|x| e(&x))?
            .label("current program")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], blue));
        let green = RGBColor(30, 150, 60);
        let red = RGBColor(200, 50, 40);
        for (kept, colour, label) in [
            (true, green, "kept candidate"),
            (false, red, "rejected candidate"),
        ] {
            let points: Vec<(f64, f64)> = self
                .rounds
                .iter()
                .filter(|r| r.kept == kept)
                // A round whose agent failed or whose candidate did not build has no point.
                .filter_map(|r| Some((f64::from(r.round), 100.0 * r.candidate.as_ref()?.tsr)))
                .collect();
            chart
                .draw_series(
                    points
                        .into_iter()
                        .map(|p| Circle::new(p, 5, colour.filled())),
                )
                .map_err(|x| e(&x))?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 8, y), 4, colour.filled()));
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))
    }
}
