//! PACE: periodic completion queries, the per-query judgment and the k-of-w vote.

use std::collections::VecDeque;

use hymes_runtime::types::{
    Evidence as WitEvidence, Keypoint, Proprio, ProprioCheck, Target, Vec3, Verification, Via,
};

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

/// The paper's default vote: a stage event when 3 of the last 5 judgments say done (rule 5). The
/// SDK's `DEFAULT_K`/`DEFAULT_W` (sdk/src/plan.rs) are the same numbers (a test checks).
pub const DEFAULT_K: u32 = 3;
/// See [`DEFAULT_K`].
pub const DEFAULT_W: u32 = 5;

/// One PACE evidence source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// The robot's own sensing: gripper and end-effector checks against fixed values or points.
    Proprio,
    /// Checks against perceived keypoints (an object's position is perception, rule 1).
    Perception,
    /// The VLM's verdict on the stage's question.
    Vision,
}

/// The set of enabled PACE evidence sources (never empty).
///
/// Text forms (`FromStr`, `Display`, serde): `all` (the default: proprio, perception and vision),
/// `both` (proprio + vision, the paper's ablation arm), `proprio-only`, `vision-only`,
/// `perception` (perception only), or a comma list of `proprio`, `perception`, `vision` such as
/// `proprio,perception`. `Display` writes the preset's name where one fits, else the list.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sources {
    proprio: bool,
    perception: bool,
    vision: bool,
}

impl Sources {
    /// Every source: the program's own judgment d_r counts as it is.
    pub const ALL: Sources = Sources {
        proprio: true,
        perception: true,
        vision: true,
    };
    /// Proprioception and vision (the paper's "both").
    pub const BOTH: Sources = Sources {
        proprio: true,
        perception: false,
        vision: true,
    };
    pub const PROPRIO_ONLY: Sources = Sources {
        proprio: true,
        perception: false,
        vision: false,
    };
    pub const VISION_ONLY: Sources = Sources {
        proprio: false,
        perception: false,
        vision: true,
    };
    pub const PERCEPTION: Sources = Sources {
        proprio: false,
        perception: true,
        vision: false,
    };

    /// The set of the given sources; None when it is empty.
    pub fn of(sources: &[Source]) -> Option<Sources> {
        let has = |s| sources.contains(&s);
        let set = Sources {
            proprio: has(Source::Proprio),
            perception: has(Source::Perception),
            vision: has(Source::Vision),
        };
        (set.proprio || set.perception || set.vision).then_some(set)
    }

    /// Whether `source` is enabled.
    pub fn contains(self, source: Source) -> bool {
        match source {
            Source::Proprio => self.proprio,
            Source::Perception => self.perception,
            Source::Vision => self.vision,
        }
    }

    /// Every source enabled (the program's d_r is the judgment).
    pub fn is_all(self) -> bool {
        self == Sources::ALL
    }

    const PRESETS: [(&'static str, Sources); 5] = [
        ("all", Sources::ALL),
        ("both", Sources::BOTH),
        ("proprio-only", Sources::PROPRIO_ONLY),
        ("vision-only", Sources::VISION_ONLY),
        ("perception", Sources::PERCEPTION),
    ];
}

impl Default for Sources {
    fn default() -> Self {
        Sources::ALL
    }
}

/// A `Sources` text that is none of the accepted forms.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown PACE sources {word:?}: expected all, both, proprio-only, vision-only, perception, \
     or a comma list of proprio, perception, vision (e.g. proprio,perception)"
)]
pub struct SourcesError {
    /// The word that was not understood (the whole text, or one item of a list).
    pub word: String,
}

impl std::str::FromStr for Sources {
    type Err = SourcesError;

    fn from_str(text: &str) -> Result<Sources, SourcesError> {
        let text = text.trim();
        if let Some((_, preset)) = Sources::PRESETS.iter().find(|(name, _)| *name == text) {
            return Ok(*preset);
        }
        let mut list = Vec::new();
        for word in text.split(',') {
            list.push(match word.trim() {
                "proprio" => Source::Proprio,
                "perception" => Source::Perception,
                "vision" => Source::Vision,
                other => {
                    return Err(SourcesError {
                        word: other.to_string(),
                    });
                }
            });
        }
        Sources::of(&list).ok_or_else(|| SourcesError { word: text.into() })
    }
}

impl std::fmt::Display for Sources {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some((name, _)) = Sources::PRESETS.iter().find(|(_, s)| s == self) {
            return f.write_str(name);
        }
        let words: Vec<&str> = [
            (self.proprio, "proprio"),
            (self.perception, "perception"),
            (self.vision, "vision"),
        ]
        .iter()
        .filter_map(|(on, w)| on.then_some(*w))
        .collect();
        f.write_str(&words.join(","))
    }
}

impl serde::Serialize for Sources {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for Sources {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Sources, D::Error> {
        let text = String::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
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
            sources: Sources::ALL,
        }
    }
}

/// What a stage's verification rule says on one query, split by source: the checks on the
/// robot's own sensing (proprio) and the checks naming a keypoint (perception). Each part is the
/// AND of its checks; None when the rule has no check of that kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RuleEvidence {
    pub proprio: Option<bool>,
    pub perception: Option<bool>,
}

fn distance(a: &Vec3, b: &Vec3) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2) + (a.z - b.z).powi(2)).sqrt()
}

/// Evaluate the stage's `rule` (its `verification.rule`) on the latest proprioception and the
/// latest keypoints, as the SDK's `check` does (at-or-below / at-or-above, within the radius),
/// split by source. `gripper-below/above`, `ee-below/above` and `ee-near` a fixed point are
/// proprio; `ee-near` a keypoint is perception, and false when perception reports no such
/// keypoint (a last-seen keypoint counts at its last reported position, as for the program).
pub fn rule_evidence(
    rule: &[ProprioCheck],
    latest: &Proprio,
    keypoints: &[Keypoint],
) -> RuleEvidence {
    let mut out = RuleEvidence::default();
    let ee = &latest.ee_position;
    for check in rule {
        let (part, holds) = match check {
            ProprioCheck::GripperBelow(max) => (&mut out.proprio, latest.gripper <= *max),
            ProprioCheck::GripperAbove(min) => (&mut out.proprio, latest.gripper >= *min),
            ProprioCheck::EeBelow(h) => (&mut out.proprio, ee.z <= *h),
            ProprioCheck::EeAbove(h) => (&mut out.proprio, ee.z >= *h),
            ProprioCheck::EeNear(via) => match &via.target {
                Target::Point(p) => (&mut out.proprio, distance(ee, p) <= via.radius_m),
                Target::Keypoint(name) => (
                    &mut out.perception,
                    keypoints
                        .iter()
                        .find(|k| &k.name == name)
                        .is_some_and(|k| distance(ee, &k.position) <= via.radius_m),
                ),
            },
        };
        *part = Some(part.unwrap_or(true) && holds);
    }
    out
}

/// One query's evidence, for [`Pace::judge`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evidence {
    /// The program's judgment d_r (its `verify` saw every source); the judgment under
    /// [`Sources::ALL`].
    pub program_done: bool,
    /// The stage's rule on this query's evidence, by source ([`rule_evidence`]).
    pub rule: RuleEvidence,
    /// e_vlm: the VLM verdict passed to `verify` on this query (its `done`), when there is one.
    pub vlm: Option<bool>,
}

impl Evidence {
    /// The evidence of one query as the loop (and replay) has it: the stage's `verification`,
    /// the program's d_r (`judgment.done`) and exactly what `verify` received. The rule is
    /// evaluated on the window's latest proprioception and its keypoints; with no proprioception
    /// in the window every part the rule has is false. e_vlm is `evidence.vlm`'s `done`.
    pub fn of_query(
        verification: &Verification,
        program_done: bool,
        evidence: &WitEvidence,
    ) -> Evidence {
        let rule = match evidence.proprio.last() {
            Some(latest) => rule_evidence(&verification.rule, latest, &evidence.keypoints),
            None => {
                let mut none = RuleEvidence::default();
                for check in &verification.rule {
                    match check {
                        ProprioCheck::EeNear(Via {
                            target: Target::Keypoint(_),
                            ..
                        }) => none.perception = Some(false),
                        _ => none.proprio = Some(false),
                    }
                }
                none
            }
        };
        Evidence {
            program_done,
            rule,
            vlm: evidence.vlm.as_ref().map(|v| v.done),
        }
    }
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
            vote: Vote::new(DEFAULT_K, DEFAULT_W),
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

    /// Judge one query for stage `stage` with vote (k, w) (the stage's `verification.k/w`); a new
    /// stage starts a fresh vote. The judgment is [`judgment_under`] under the configured sources.
    pub fn judge(&mut self, stage: u32, k: u32, w: u32, evidence: Evidence) -> PaceDecision {
        if self.stage != Some(stage) || self.vote.params() != Vote::new(k, w).params() {
            self.stage = Some(stage);
            self.vote = Vote::new(k, w);
        }
        let judgment = judgment_under(self.config.sources, &evidence);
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

/// d_r under `sources`. With every source, the program's own d_r (its `verify` saw all the
/// evidence). Otherwise the host decides from exactly the enabled sources: the rule part is the
/// AND of the enabled rule parts that exist (none: no rule part), and the judgment is "the rule
/// part holds" OR "vision is enabled and the VLM said done". So proprio-only never looks at
/// keypoints or the VLM, vision-only never at the rule, perception never at proprio checks or
/// the VLM.
pub fn judgment_under(sources: Sources, evidence: &Evidence) -> bool {
    if sources.is_all() {
        return evidence.program_done;
    }
    let parts = [
        (sources.proprio, evidence.rule.proprio),
        (sources.perception, evidence.rule.perception),
    ];
    let rule = parts
        .iter()
        .filter(|(on, _)| *on)
        .filter_map(|(_, part)| *part)
        .reduce(|a, b| a && b);
    rule == Some(true) || (sources.vision && evidence.vlm == Some(true))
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
            rule: RuleEvidence {
                proprio: Some(proprio),
                perception: None,
            },
            vlm,
        }
    }

    fn v3(x: f64, y: f64, z: f64) -> Vec3 {
        Vec3 { x, y, z }
    }

    fn proprio(gripper: f64, ee: Vec3) -> Proprio {
        Proprio {
            joints_rad: vec![0.0; 5],
            ee_position: ee,
            gripper,
        }
    }

    fn keypoint(name: &str, at: Vec3) -> Keypoint {
        Keypoint {
            name: name.into(),
            position: at,
            visible: true,
            confidence: 0.9,
        }
    }

    fn near(target: Target, radius_m: f64) -> ProprioCheck {
        ProprioCheck::EeNear(Via { target, radius_m })
    }

    #[test]
    fn the_rule_splits_into_proprio_and_perception() {
        let plate = [keypoint("plate", v3(0.3, 0.0, 0.02))];
        let at_plate = proprio(0.1, v3(0.3, 0.0, 0.03));
        let rule = [
            ProprioCheck::GripperBelow(0.2),
            ProprioCheck::EeBelow(0.05),
            near(Target::Keypoint("plate".into()), 0.02),
        ];
        assert_eq!(
            rule_evidence(&rule, &at_plate, &plate),
            RuleEvidence {
                proprio: Some(true),
                perception: Some(true)
            }
        );
        // Each part is the AND of its own checks only.
        let open = proprio(0.9, v3(0.3, 0.0, 0.03));
        assert_eq!(
            rule_evidence(&rule, &open, &plate),
            RuleEvidence {
                proprio: Some(false),
                perception: Some(true)
            }
        );
        // A keypoint perception does not report: that part is false, proprio unaffected.
        assert_eq!(
            rule_evidence(&rule, &at_plate, &[]),
            RuleEvidence {
                proprio: Some(true),
                perception: Some(false)
            }
        );
        // ee-near a fixed point is the robot's own sensing; no keypoint check: no perception part.
        let fixed = [
            near(Target::Point(v3(0.3, 0.0, 0.03)), 0.01),
            ProprioCheck::GripperAbove(0.05),
            ProprioCheck::EeAbove(0.0),
        ];
        assert_eq!(
            rule_evidence(&fixed, &at_plate, &plate),
            RuleEvidence {
                proprio: Some(true),
                perception: None
            }
        );
        let only_kp = [near(Target::Keypoint("plate".into()), 0.005)];
        assert_eq!(
            rule_evidence(&only_kp, &at_plate, &plate),
            RuleEvidence {
                proprio: None,
                perception: Some(false)
            }
        );
        assert_eq!(
            rule_evidence(&[], &at_plate, &plate),
            RuleEvidence::default()
        );
    }

    /// Evidence where exactly `source` says `says` and every other source (and the program's
    /// d_r) says the opposite, computed through [`rule_evidence`] on a real rule.
    fn alone(source: Option<Source>, says: bool) -> Evidence {
        let rule = [
            ProprioCheck::GripperBelow(0.2),
            near(Target::Keypoint("plate".into()), 0.02),
        ];
        let plate = [keypoint("plate", v3(0.3, 0.0, 0.02))];
        let yes = |s| (source == s) == says;
        let gripper = if yes(Some(Source::Proprio)) { 0.1 } else { 0.9 };
        let ee = if yes(Some(Source::Perception)) {
            v3(0.3, 0.0, 0.03)
        } else {
            v3(0.1, 0.2, 0.2)
        };
        Evidence {
            program_done: yes(None),
            rule: rule_evidence(&rule, &proprio(gripper, ee), &plate),
            vlm: Some(yes(Some(Source::Vision))),
        }
    }

    #[test]
    fn each_preset_uses_exactly_its_sources() {
        let sources = [
            None,
            Some(Source::Proprio),
            Some(Source::Perception),
            Some(Source::Vision),
        ];
        // (preset, the sources whose lone "yes" makes the judgment true).
        let presets = [
            ("all", vec![None]),
            ("both", vec![Some(Source::Proprio), Some(Source::Vision)]),
            ("proprio-only", vec![Some(Source::Proprio)]),
            ("vision-only", vec![Some(Source::Vision)]),
            ("perception", vec![Some(Source::Perception)]),
            (
                "perception,vision",
                vec![Some(Source::Perception), Some(Source::Vision)],
            ),
        ];
        for (name, counted) in presets {
            let s: Sources = name.parse().unwrap();
            for source in sources {
                let yes = judgment_under(s, &alone(source, true));
                assert_eq!(
                    yes,
                    counted.contains(&source),
                    "{name}: {source:?} alone says yes"
                );
                if counted.len() == 1 && counted[0] == source {
                    // The only counted source says no, all the others yes: no.
                    assert!(
                        !judgment_under(s, &alone(source, false)),
                        "{name}: {source:?} says no"
                    );
                }
            }
        }
        // Two rule parts enabled: their AND (one alone is not enough).
        let pp: Sources = "proprio,perception".parse().unwrap();
        assert!(!judgment_under(pp, &alone(Some(Source::Proprio), true)));
        assert!(!judgment_under(pp, &alone(Some(Source::Perception), true)));
        assert!(judgment_under(pp, &alone(Some(Source::Vision), false)));
        // An enabled part the rule lacks is not evidence: proprio-only on a keypoint-only rule.
        let kp_only = Evidence {
            program_done: true,
            rule: RuleEvidence {
                proprio: None,
                perception: Some(true),
            },
            vlm: Some(true),
        };
        assert!(!judgment_under(Sources::PROPRIO_ONLY, &kp_only));
        assert!(judgment_under(Sources::PERCEPTION, &kp_only));
        // Pace::judge applies the configured sources.
        let mut pace = Pace::new(PaceConfig {
            sources: Sources::VISION_ONLY,
            ..PaceConfig::default()
        });
        assert!(
            pace.judge(0, 1, 1, alone(Some(Source::Vision), true))
                .judgment
        );
        assert!(
            !pace
                .judge(0, 1, 1, alone(Some(Source::Proprio), true))
                .judgment
        );
    }

    #[test]
    fn sources_parse_and_print_round_trip() {
        for (name, s) in Sources::PRESETS {
            assert_eq!(name.parse::<Sources>(), Ok(s));
            assert_eq!(s.to_string(), name);
            let json = serde_json::to_string(&s).unwrap();
            assert_eq!(json, format!("{name:?}"));
            assert_eq!(serde_json::from_str::<Sources>(&json).unwrap(), s);
        }
        let all = [Source::Proprio, Source::Perception, Source::Vision];
        for mask in 1..8u8 {
            let list: Vec<Source> = (0..3)
                .filter(|&i| mask & (1 << i) != 0)
                .map(|i| all[i])
                .collect();
            let s = Sources::of(&list).unwrap();
            assert_eq!(s.to_string().parse::<Sources>(), Ok(s), "{s}");
            for source in all {
                assert_eq!(s.contains(source), list.contains(&source));
            }
        }
        assert_eq!(Sources::of(&[]), None);
        assert_eq!("vision, proprio".parse::<Sources>(), Ok(Sources::BOTH));
        assert_eq!(
            "proprio,vision,perception".parse::<Sources>(),
            Ok(Sources::ALL)
        );
        let pp: Sources = "proprio,perception".parse().unwrap();
        assert_eq!(pp.to_string(), "proprio,perception");
        assert_eq!(Sources::default(), Sources::ALL);
        assert_eq!(PaceConfig::default().sources, Sources::ALL);
    }

    #[test]
    fn a_bad_sources_word_is_named_with_the_accepted_forms() {
        for (text, word) in [
            ("proprio,lidar", "lidar"),
            ("everything", "everything"),
            ("", ""),
            ("vision,", ""),
            ("Both", "Both"),
        ] {
            let e = text.parse::<Sources>().unwrap_err();
            assert_eq!(e.word, word, "{text:?}");
            let message = e.to_string();
            assert!(message.contains(&format!("{word:?}")), "{message}");
            for form in ["all", "both", "proprio-only", "vision-only", "perception"] {
                assert!(message.contains(form), "{message}");
            }
        }
        assert!(serde_json::from_str::<Sources>("\"lidar\"").is_err());
    }

    #[test]
    fn the_default_vote_is_three_of_five_as_in_the_sdk() {
        assert_eq!((DEFAULT_K, DEFAULT_W), (3, 5));
        assert_eq!(Pace::new(PaceConfig::default()).vote.params(), (3, 5));
        let sdk = include_str!("../../../sdk/src/plan.rs");
        assert!(sdk.contains(&format!("pub const DEFAULT_K: u32 = {DEFAULT_K};")));
        assert!(sdk.contains(&format!("pub const DEFAULT_W: u32 = {DEFAULT_W};")));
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
