use super::*;
use crate::Sighting;

fn view(items: &[(&str, [f64; 3])]) -> CameraView {
    CameraView {
        in_view: items.iter().map(|(n, p)| Sighting::new(*n, *p)).collect(),
        text: None,
    }
}

/// The default detector without missed or false detections (to read the position error alone).
fn always_right() -> PerceptionConfig {
    PerceptionConfig {
        miss_rate: 0.0,
        false_sighting_rate: 0.0,
        ..PerceptionConfig::default()
    }
}

const TRUTH: [f64; 3] = [0.25, -0.05, 0.03];

/// The position error of a static object `name` in view for `steps` steps, per axis.
fn errors(config: PerceptionConfig, seed: u64, name: &str, steps: u32) -> [Vec<f64>; 3] {
    let mut d = SimulatedDetector::new(config, seed);
    let mut out: [Vec<f64>; 3] = Default::default();
    for step in 0..steps {
        let p = d.perceive(step, &view(&[(name, TRUTH)]));
        for (axis, e) in out.iter_mut().enumerate() {
            e.push(p.keypoints[0].position_m[axis] - TRUTH[axis]);
        }
    }
    out
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

fn sd(x: &[f64]) -> f64 {
    let m = mean(x);
    (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
}

fn lag_one(x: &[f64]) -> f64 {
    let m = mean(x);
    let num: f64 = x.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum();
    let den: f64 = x.iter().map(|v| (v - m).powi(2)).sum();
    num / den
}

#[test]
fn an_item_exists_only_once_seen_and_is_remembered_where_it_was_reported() {
    let mut d = SimulatedDetector::new(always_right(), 1);
    let p = d.perceive(0, &view(&[("plate", [0.2, 0.0, 0.01])]));
    assert_eq!(p.keypoints.len(), 1);
    let p = d.perceive(
        1,
        &view(&[("butter", [0.3, 0.1, 0.02]), ("plate", [0.2, 0.0, 0.01])]),
    );
    let names: Vec<&str> = p.keypoints.iter().map(|k| k.name.as_str()).collect();
    assert_eq!(names, ["plate", "butter"], "first-seen order");
    let seen = p.keypoints[1].clone();
    // the butter goes out of view and moves: perception keeps its last report
    let p = d.perceive(2, &view(&[("plate", [0.2, 0.0, 0.01])]));
    let butter = &p.keypoints[1];
    assert!(!butter.visible);
    assert_eq!(butter.position_m, seen.position_m);
    assert!(butter.confidence < seen.confidence);
    let later = d.perceive(900, &view(&[]));
    assert!(later.keypoints[1].confidence < butter.confidence);
    assert!(later.keypoints.iter().all(|k| !k.visible));
}

#[test]
fn each_object_has_its_own_bias_for_the_episode() {
    // The mean error of a static object over a long episode is its bias: not zero, about the
    // bias's size across objects and seeds, and the same all episode long.
    let mut means = Vec::new();
    for seed in 0..20 {
        for name in ["cup", "plate"] {
            for e in errors(always_right(), seed, name, 3000) {
                means.push(mean(&e));
            }
        }
    }
    let rms = (means.iter().map(|m| m * m).sum::<f64>() / means.len() as f64).sqrt();
    assert!(
        (rms - 0.005).abs() < 0.001,
        "rms of the per-object means {rms}"
    );
    let far = means.iter().filter(|m| m.abs() > 0.001).count();
    assert!(
        far > means.len() * 3 / 4,
        "{far} of {} means away from 0",
        means.len()
    );
    // Without the correlated noise, the error is the bias alone, constant.
    let bias_only = PerceptionConfig {
        noise_m: 0.0,
        ..always_right()
    };
    for e in errors(bias_only, 3, "cup", 500) {
        assert!(e.iter().all(|v| *v == e[0] && *v != 0.0), "{:?}", &e[..3]);
    }
    // Another seed, another bias; another object, another bias.
    assert_ne!(
        errors(bias_only, 3, "cup", 1)[0],
        errors(bias_only, 4, "cup", 1)[0]
    );
    assert_ne!(
        errors(bias_only, 3, "cup", 1)[0],
        errors(bias_only, 3, "plate", 1)[0]
    );
}

#[test]
fn the_noise_is_correlated_in_time_at_its_size() {
    let no_bias = PerceptionConfig {
        bias_m: 0.0,
        ..always_right()
    };
    let (mut rho, mut sds) = (Vec::new(), Vec::new());
    for seed in 0..6 {
        for e in errors(no_bias, seed, "bowl", 6000) {
            rho.push(lag_one(&e));
            sds.push(sd(&e));
        }
    }
    let (rho, sd) = (mean(&rho), mean(&sds));
    assert!((rho - 0.9).abs() < 0.02, "lag-one autocorrelation {rho}");
    assert!((sd - 0.005).abs() < 0.0005, "stationary sd {sd}");
    // Correlation 0 is the old detector: a fresh draw every step.
    let rho0 = lag_one(&errors(PerceptionConfig::independent_noise(0.005), 1, "bowl", 6000)[0]);
    assert!(rho0.abs() < 0.05, "{rho0}");
}

#[test]
fn an_object_first_seen_late_starts_from_the_stationary_distribution() {
    let no_bias = PerceptionConfig {
        bias_m: 0.0,
        ..always_right()
    };
    let first: Vec<f64> = (0..300)
        .map(|k| {
            let mut d = SimulatedDetector::new(no_bias, 11);
            let name = format!("block {k}");
            d.perceive(5000, &view(&[(&name, TRUTH)])).keypoints[0].position_m[0] - TRUTH[0]
        })
        .collect();
    let s = sd(&first);
    assert!((s - 0.005).abs() < 0.0007, "sd of first errors {s}");
    // and after a gap out of view, the error is still at the stationary size, partly forgotten
    let mut d = SimulatedDetector::new(no_bias, 11);
    let at0 = d.perceive(0, &view(&[("cup", TRUTH)])).keypoints[0].position_m;
    d.perceive(1, &view(&[]));
    let at1000 = d.perceive(1000, &view(&[("cup", TRUTH)])).keypoints[0].position_m;
    assert_ne!(at0, at1000);
}

#[test]
fn missed_and_false_sightings_come_at_their_rates() {
    let mut d = SimulatedDetector::new(PerceptionConfig::default(), 5);
    let n = 40_000;
    let mut missed = 0;
    for step in 0..n {
        let p = d.perceive(step, &view(&[("cup", TRUTH)]));
        missed += usize::from(!p.keypoints[0].visible);
    }
    let miss = missed as f64 / f64::from(n);
    assert!((miss - 0.05).abs() < 0.005, "miss rate {miss}");

    // Out of view from now on: 1 % of steps report it visible, near its last genuine report,
    // confident. (No noise or bias here, so a genuine report is the truth.)
    let mut d = SimulatedDetector::new(PerceptionConfig::with_noise(0.0), 5);
    let mut step = 0;
    while d
        .perceive(step, &view(&[("cup", TRUTH)]))
        .keypoints
        .is_empty()
    {
        step += 1;
    }
    let anchor = TRUTH;
    let mut false_sightings = 0;
    let mut previous = d.perceive(step, &view(&[("cup", TRUTH)])).keypoints[0].position_m;
    for step in step + 1..step + 1 + n {
        let k = d.perceive(step, &view(&[])).keypoints[0].clone();
        if k.visible {
            false_sightings += 1;
            let off = ((k.position_m[0] - anchor[0]).powi(2)
                + (k.position_m[1] - anchor[1]).powi(2))
            .sqrt();
            assert!((0.02..=0.06).contains(&off), "offset {off}");
            assert_eq!(k.position_m[2], anchor[2]);
            assert_eq!(k.confidence, 0.95);
        } else {
            assert_eq!(
                k.position_m, previous,
                "a hidden track keeps its last report"
            );
            assert!(k.confidence <= 0.5);
        }
        previous = k.position_m;
    }
    let rate = f64::from(false_sightings) / f64::from(n);
    assert!((rate - 0.01).abs() < 0.002, "false sighting rate {rate}");

    // A missed item never reported stays unreported.
    let mut d = SimulatedDetector::new(
        PerceptionConfig {
            miss_rate: 1.0,
            false_sighting_rate: 1.0,
            ..PerceptionConfig::default()
        },
        5,
    );
    for step in 0..50 {
        assert!(
            d.perceive(step, &view(&[("cup", TRUTH)]))
                .keypoints
                .is_empty()
        );
    }
}

#[test]
fn the_seed_fixes_every_report_and_zero_noise_is_exact() {
    let run = |config: PerceptionConfig, seed| {
        let mut d = SimulatedDetector::new(config, seed);
        (0..300u32)
            .map(|step| {
                let items = if step % 50 < 30 {
                    view(&[("cup", TRUTH), ("plate", [0.2, 0.1, 0.0])])
                } else {
                    view(&[("plate", [0.2, 0.1, 0.0])])
                };
                d.perceive(step, &items)
            })
            .collect::<Vec<_>>()
    };
    let config = PerceptionConfig::default();
    assert_eq!(run(config, 7), run(config, 7));
    assert_ne!(run(config, 7), run(config, 8));
    // One object's reports do not depend on which others are in view.
    let mut alone = SimulatedDetector::new(config, 7);
    let mut together = SimulatedDetector::new(config, 7);
    for step in 0..200 {
        let a = alone.perceive(step, &view(&[("cup", TRUTH)]));
        let b = together.perceive(step, &view(&[("plate", TRUTH), ("cup", TRUTH)]));
        assert_eq!(
            Some(&a.keypoints[0]),
            b.keypoints.iter().find(|k| k.name == "cup")
        );
    }
    // Perceiving the same step again reports the same.
    let mut d = SimulatedDetector::new(config, 7);
    d.perceive(0, &view(&[("cup", TRUTH)]));
    assert_eq!(
        d.perceive(1, &view(&[("cup", TRUTH)])),
        d.perceive(1, &view(&[("cup", TRUTH)]))
    );

    // Noise and bias 0: every genuine sighting is exact (a false one is 2-6 cm away).
    let exact = PerceptionConfig::with_noise(0.0);
    assert_eq!((exact.miss_rate, exact.false_sighting_rate), (0.05, 0.01));
    let mut visible = 0;
    for p in run(exact, 7) {
        for k in p.keypoints.iter().filter(|k| k.visible && k.name == "cup") {
            let off = (k.position_m[0] - TRUTH[0]).hypot(k.position_m[1] - TRUTH[1]);
            assert!(off == 0.0 || (0.02..=0.06).contains(&off), "{off}");
            visible += usize::from(off == 0.0);
        }
    }
    assert!(visible > 150, "{visible}");
    for (step, p) in run(PerceptionConfig::exact(), 7).iter().enumerate() {
        let cup = p.keypoints.iter().find(|k| k.name == "cup").expect("seen");
        assert_eq!(cup.visible, step % 50 < 30, "step {step}");
        assert_eq!(cup.position_m, TRUTH);
    }
}

#[test]
fn settings_without_the_newer_fields_read_as_what_those_runs_had() {
    let old = r#"{"noise_m": 0.005, "visible_confidence": 0.95, "hidden_confidence": 0.5,
        "half_life_steps": 300}"#;
    let config: PerceptionConfig = serde_json::from_str(old).expect("reads");
    assert_eq!(config, PerceptionConfig::independent_noise(0.005));
    let back: PerceptionConfig =
        serde_json::from_str(&serde_json::to_string(&PerceptionConfig::default()).expect("json"))
            .expect("reads back");
    assert_eq!(back, PerceptionConfig::default());
}

#[test]
fn a_sighting_with_its_own_confidence_keeps_it_while_in_view() {
    let mut d = SimulatedDetector::new(PerceptionConfig::exact(), 3);
    let mut seen = view(&[("cup", TRUTH)]);
    seen.in_view[0].confidence = Some(0.4);
    let p = d.perceive(0, &seen);
    assert_eq!(p.keypoints[0].confidence, 0.4);
    assert_eq!(p.keypoints[0].position_m, TRUTH);
    // Out of view, the track's confidence is the tracker's, decaying from `hidden_confidence`.
    let p = d.perceive(1, &view(&[]));
    assert!(!p.keypoints[0].visible);
    assert!(p.keypoints[0].confidence <= PerceptionConfig::exact().hidden_confidence);
    // Without one, an item in view gets `visible_confidence`.
    let p = d.perceive(2, &view(&[("cup", TRUTH)]));
    assert_eq!(
        p.keypoints[0].confidence,
        PerceptionConfig::exact().visible_confidence
    );
}
