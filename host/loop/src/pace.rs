//! PACE: periodic completion queries, the per-query judgment and the k-of-w vote.

use std::collections::VecDeque;

/// The k-of-w vote of paper eq. 11 over the judgments of one stage.
#[derive(Debug, Clone, PartialEq)]
pub struct Vote {
    k: u32,
    w: u32,
    window: VecDeque<bool>,
}

impl Vote {
    /// A vote that fires when at least `k` of the last `w` judgments are true. `k` is clamped to
    /// 1..=w and `w` to at least 1, so a vote always can fire.
    pub fn new(k: u32, w: u32) -> Vote {
        let w = w.max(1);
        Vote {
            k: k.clamp(1, w),
            w,
            window: VecDeque::with_capacity(w as usize),
        }
    }

    /// Record judgment d_r; true when the event fires.
    pub fn push(&mut self, done: bool) -> bool {
        if self.window.len() == self.w as usize {
            self.window.pop_front();
        }
        self.window.push_back(done);
        self.yes() >= self.k
    }

    /// Judgments in the window that said done.
    pub fn yes(&self) -> u32 {
        self.window.iter().filter(|d| **d).count() as u32
    }

    /// The window, oldest first.
    pub fn window(&self) -> impl Iterator<Item = bool> + '_ {
        self.window.iter().copied()
    }

    /// Forget every judgment (on stage advance).
    pub fn reset(&mut self) {
        self.window.clear();
    }

    /// (k, w).
    pub fn params(&self) -> (u32, u32) {
        (self.k, self.w)
    }
}

/// Which evidence streams count (the paper's ablation: vision-only, proprio-only, both).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sources {
    Both,
    ProprioOnly,
    VisionOnly,
}

/// PACE settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PaceConfig {
    /// A completion query every this many control steps.
    pub query_every: u32,
    pub sources: Sources,
}

impl Default for PaceConfig {
    fn default() -> Self {
        PaceConfig {
            query_every: 1,
            sources: Sources::Both,
        }
    }
}

/// One query's evidence as the program's `verify` and the VLM reported it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evidence {
    /// The program's judgment d_r (its rule OR the VLM, by its own logic).
    pub program_done: bool,
    /// e_prop as the program evaluated its proprioceptive rule.
    pub proprio: bool,
    /// e_vlm, when the VLM has answered for this stage.
    pub vlm: Option<bool>,
}

/// What one query decided.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PaceDecision {
    /// d_r under the configured sources.
    pub judgment: bool,
    /// e_t: the vote fired.
    pub event: bool,
    /// Yes votes in the window after this judgment, and the window's (k, w).
    pub yes: u32,
    pub k: u32,
    pub w: u32,
}

/// PACE for one episode: when to query, the judgment under the configured sources, the vote.
#[derive(Debug, Clone)]
pub struct Pace {
    config: PaceConfig,
    vote: Vote,
    stage: Option<u32>,
}

impl Pace {
    pub fn new(config: PaceConfig) -> Pace {
        Pace {
            config,
            vote: Vote::new(3, 5),
            stage: None,
        }
    }

    /// Whether a completion query is due at `step`.
    pub fn due(&self, step: u32) -> bool {
        step.is_multiple_of(self.config.query_every.max(1))
    }

    /// Which sources count.
    pub fn sources(&self) -> Sources {
        self.config.sources
    }

    /// Judge one query for stage `stage` with vote (k, w); a new stage starts a fresh vote.
    pub fn judge(&mut self, stage: u32, k: u32, w: u32, evidence: Evidence) -> PaceDecision {
        if self.stage != Some(stage) || self.vote.params() != Vote::new(k, w).params() {
            self.stage = Some(stage);
            self.vote = Vote::new(k, w);
        }
        let judgment = match self.config.sources {
            Sources::Both => evidence.program_done || evidence.vlm == Some(true),
            Sources::ProprioOnly => evidence.proprio,
            Sources::VisionOnly => evidence.vlm == Some(true),
        };
        let event = self.vote.push(judgment);
        let (k, w) = self.vote.params();
        let decision = PaceDecision {
            judgment,
            event,
            yes: self.vote.yes(),
            k,
            w,
        };
        if event {
            // The vote resets upon stage advancement.
            self.vote.reset();
            self.stage = None;
        }
        decision
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vote_fires_on_k_of_the_last_w() {
        let mut v = Vote::new(3, 5);
        let fired: Vec<bool> = [true, false, true, false, true]
            .iter()
            .map(|d| v.push(*d))
            .collect();
        assert_eq!(fired, [false, false, false, false, true]);
        let mut v = Vote::new(3, 5);
        // Old yes votes slide out of the window.
        for d in [true, true, false, false, false, false, false] {
            v.push(d);
        }
        assert_eq!(v.yes(), 0);
        assert!(!v.push(true));
        assert_eq!(Vote::new(9, 5).params(), (5, 5));
        assert_eq!(Vote::new(0, 0).params(), (1, 1));
    }

    fn evidence(program_done: bool, proprio: bool, vlm: Option<bool>) -> Evidence {
        Evidence {
            program_done,
            proprio,
            vlm,
        }
    }

    #[test]
    fn sources_select_the_judgment() {
        let e = evidence(false, true, Some(false));
        let mut both = Pace::new(PaceConfig::default());
        assert!(!both.judge(0, 1, 1, e).judgment);
        let mut prop = Pace::new(PaceConfig {
            sources: Sources::ProprioOnly,
            ..PaceConfig::default()
        });
        assert!(prop.judge(0, 1, 1, e).judgment);
        let mut vis = Pace::new(PaceConfig {
            sources: Sources::VisionOnly,
            ..PaceConfig::default()
        });
        assert!(!vis.judge(0, 1, 1, e).judgment);
        assert!(
            vis.judge(0, 1, 1, evidence(false, false, Some(true)))
                .judgment
        );
        assert!(
            both.judge(0, 1, 1, evidence(false, false, Some(true)))
                .judgment
        );
    }

    #[test]
    fn vote_resets_on_advance_and_on_a_new_stage() {
        let mut pace = Pace::new(PaceConfig::default());
        let yes = evidence(true, true, None);
        assert!(!pace.judge(0, 2, 3, yes).event);
        let d = pace.judge(0, 2, 3, yes);
        assert!(d.event && d.yes == 2);
        // After the event the next stage starts from an empty window.
        let d = pace.judge(1, 2, 3, yes);
        assert!(!d.event);
        assert_eq!(d.yes, 1);
        // Switching stage without an event also starts afresh.
        let d = pace.judge(2, 2, 3, yes);
        assert_eq!(d.yes, 1);
    }

    #[test]
    fn queries_are_periodic() {
        let pace = Pace::new(PaceConfig {
            query_every: 4,
            ..PaceConfig::default()
        });
        let due: Vec<u32> = (0..12).filter(|s| pace.due(*s)).collect();
        assert_eq!(due, [0, 4, 8]);
        assert!(
            Pace::new(PaceConfig {
                query_every: 0,
                ..PaceConfig::default()
            })
            .due(3)
        );
    }
}
