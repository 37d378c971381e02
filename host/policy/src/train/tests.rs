use super::*;
use crate::toy::bimodal_demos;

fn small() -> TrainConfig {
    TrainConfig {
        seed: 9,
        steps: 200,
        batch: 32,
        hidden: 32,
        layers: 2,
        horizon: 4,
        ..TrainConfig::default()
    }
}

#[test]
fn same_seed_reproduces_losses_and_graph_bit_for_bit() {
    let demos = bimodal_demos(2, 20);
    let a = train(&demos, &small()).expect("train");
    let b = train(&demos, &small()).expect("train");
    assert_eq!(a.losses, b.losses);
    assert_eq!(
        export_velocity(&a.mlp).expect("export"),
        export_velocity(&b.mlp).expect("export")
    );
    let c = train(
        &demos,
        &TrainConfig {
            seed: 10,
            ..small()
        },
    )
    .expect("train");
    assert_ne!(a.losses, c.losses);
}

#[test]
fn loss_goes_down() {
    let t = train(&bimodal_demos(2, 20), &small()).expect("train");
    let mean = |s: &[f32]| s.iter().sum::<f32>() / s.len() as f32;
    let (first, last) = (mean(&t.losses[..20]), mean(&t.losses[180..]));
    assert!(last < 0.6 * first, "loss {first} -> {last}");
}

#[test]
fn writes_a_loadable_manifest_and_a_loss_curve() {
    let dir = std::env::temp_dir().join(format!("hymes-train-write-{}", std::process::id()));
    let demos = bimodal_demos(2, 4);
    let t = train(
        &demos,
        &TrainConfig {
            steps: 5,
            ..small()
        },
    )
    .expect("train");
    let written = write_policy(&t, &demos, "toy", &dir).expect("write");
    assert_eq!(crate::policy::Manifest::load(&dir).expect("load"), written);
    let svg = std::fs::read_to_string(dir.join(LOSS_FILE)).expect("svg");
    assert!(svg.starts_with("<svg") && svg.contains("flow-matching loss"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_settings_and_demos_are_errors() {
    let demos = bimodal_demos(2, 4);
    assert!(matches!(
        train(
            &demos,
            &TrainConfig {
                steps: 0,
                ..small()
            }
        ),
        Err(TrainError::Config(_))
    ));
    let mut broken = demos.clone();
    broken.episodes[1].actions[2] = vec![0.0; 2];
    let err = train(&broken, &small()).expect_err("bad demos");
    assert!(err.to_string().contains("episode 1 step 2"), "{err}");
    broken = demos.clone();
    broken.episodes[0].observations[0][0] = f64::NAN;
    assert!(train(&broken, &small()).is_err());
    broken = demos;
    broken.format = "other".into();
    assert!(train(&broken, &small()).is_err());
}

#[test]
fn demos_folder_round_trips_and_reports_bad_json() {
    let dir = std::env::temp_dir().join(format!("hymes-demos-{}", std::process::id()));
    let demos = bimodal_demos(2, 3);
    demos.save(&dir).expect("save");
    assert_eq!(Demos::load(&dir).expect("load"), demos);
    std::fs::write(dir.join(DEMOS_FILE), "{\"format\": ").expect("write");
    assert!(matches!(Demos::load(&dir), Err(DemosError::Parse { .. })));
    std::fs::remove_dir_all(&dir).ok();
    assert!(matches!(Demos::load(&dir), Err(DemosError::Io { .. })));
}

#[test]
fn a_lagged_stage_label_reaches_back_at_most_lag_steps_and_never_forward() {
    let mut rng = crate::rng::Rng::new(3);
    assert_eq!(
        language::label_step(40, 0, &mut rng),
        40,
        "no lag: the step itself"
    );
    let drawn: Vec<usize> = (0..2000)
        .map(|_| language::label_step(40, 12, &mut rng))
        .collect();
    assert!(drawn.iter().all(|s| (28..=40).contains(s)), "{drawn:?}");
    for s in 28..=40 {
        assert!(drawn.contains(&s), "step {s} never drawn");
    }
    assert!((0..200).all(|_| language::label_step(3, 12, &mut rng) <= 3));
}

#[test]
fn ema_weights_are_an_average_the_same_seed_reproduces() {
    let demos = bimodal_demos(2, 20);
    let plain = train(&demos, &small()).expect("train");
    let with_ema = TrainConfig {
        ema_decay: Some(0.99),
        ..small()
    };
    let a = train(&demos, &with_ema).expect("train");
    let b = train(&demos, &with_ema).expect("train");
    // The same draws: the optimiser's path is unchanged, only the exported weights differ.
    assert_eq!(a.losses, plain.losses);
    let (ga, gb) = (
        export_velocity(&a.mlp).expect("export"),
        export_velocity(&b.mlp).expect("export"),
    );
    assert_eq!(ga, gb, "EMA training is as reproducible as plain training");
    assert_ne!(ga, export_velocity(&plain.mlp).expect("export"));
    // The average of trained weights still fits: its flow-matching loss on the data, with the
    // same noise draws, is near the last step's and far below the initial weights'.
    let fresh = Mlp::new(plain.mlp.shape, &mut Rng::new(9)).expect("init");
    let (ema_loss, plain_loss, fresh_loss) = (
        held_loss(&demos, &a, &a.mlp),
        held_loss(&demos, &a, &plain.mlp),
        held_loss(&demos, &a, &fresh),
    );
    assert!(
        ema_loss < 1.5 * plain_loss && ema_loss < 0.6 * fresh_loss,
        "ema {ema_loss}, last step {plain_loss}, initial {fresh_loss}"
    );
    for bad in [1.0, -0.1, f64::NAN] {
        let err = train(
            &demos,
            &TrainConfig {
                ema_decay: Some(bad),
                ..small()
            },
        )
        .expect_err("bad decay");
        assert!(err.to_string().contains("ema_decay"), "{err}");
    }
}

/// The flow-matching loss of `mlp` on 512 examples of `demos` with fixed noise.
fn held_loss(demos: &Demos, t: &Trained, mlp: &Mlp) -> f32 {
    let config = &t.config;
    let examples = demos.examples(config.horizon);
    let mut rng = Rng::new(1234);
    let (b, n, o) = (
        512,
        config.horizon * demos.action_dim,
        demos.observation_dim,
    );
    let (mut x, mut target, mut ctx, mut tau) = (
        vec![0f32; b * n],
        vec![0f32; b * n],
        vec![0f32; b * o],
        vec![0f32; b],
    );
    for i in 0..b {
        let e = &examples[rng.below(examples.len())];
        let chunk = t.actions.normalize(&e.chunk);
        ctx[i * o..(i + 1) * o].copy_from_slice(&t.observations.normalize(&e.observation));
        tau[i] = rng.uniform() as f32;
        for j in 0..n {
            let eps = rng.normal() as f32;
            x[i * n + j] = config.time_convention.interpolate(tau[i], eps, chunk[j]);
            target[i * n + j] = config.time_convention.target(eps, chunk[j]);
        }
    }
    let dev = Device::Cpu;
    let v = mlp
        .forward(
            &Tensor::from_slice(&x, (b, n), &dev).expect("x"),
            &Tensor::from_slice(&tau, (b, 1), &dev).expect("tau"),
            &Tensor::from_slice(&ctx, (b, o), &dev).expect("ctx"),
        )
        .expect("forward");
    (v - Tensor::from_slice(&target, (b, n), &dev).expect("target"))
        .and_then(|d| d.sqr())
        .and_then(|d| d.mean_all())
        .and_then(|d| d.to_scalar::<f32>())
        .expect("loss")
}
