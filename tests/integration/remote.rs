//! The episode loop with a remote policy (hymes-remote's toy velocity server): arena episodes
//! run end to end against a server, the program steering and the frames, state and instructions
//! reaching it; a server that goes away, closes, answers nonsense or is slow ends only the
//! episodes it was serving, as typed `policy-server` failures, and the run goes on.

use std::time::Duration;

use hymes_arena::{ArenaSimulator, Task};
use hymes_loop::record::{EpisodeOutcome, Mode};
use hymes_loop::{Actor, Arm, LoopConfig, LoopError, RunSetup, jobs, run};
use hymes_policy::PolicySource;
use hymes_remote::toy::{Fault, FaultKind, ToyConfig, ToyServer};

fn task() -> Task {
    Task {
        step_limit: 48,
        ..Task::by_id("transfer-butter-cheese-plate").unwrap()
    }
}

/// `episodes` episodes of [`task`] with `policy` (the transfer program steering when `hymes`),
/// `batch` episodes a lockstep batch, one worker.
fn run_with(
    policy: &PolicySource,
    episodes: u32,
    batch: usize,
    hymes: bool,
) -> Result<Vec<EpisodeOutcome>, LoopError> {
    run_arm(
        policy,
        episodes,
        batch,
        if hymes { Arm::Hymes } else { Arm::Baseline },
    )
}

/// [`run_with`] under `arm` (its prompt, judge and stage choice).
fn run_arm(
    policy: &PolicySource,
    episodes: u32,
    batch: usize,
    arm: Arm,
) -> Result<Vec<EpisodeOutcome>, LoopError> {
    let hymes = arm != Arm::Baseline;
    let task = task();
    let simulator = ArenaSimulator::new(vec![task.clone()]);
    let mut config = LoopConfig {
        workers: 1,
        batch,
        record_steps: true,
        ..LoopConfig::default()
    };
    arm.configure(&mut config);
    let program = hymes.then(|| crate::programs::load("transfer", false));
    let setup = RunSetup {
        simulator: &simulator,
        backends: hymes_loop::Backends::standard(policy, &config),
        program: program.as_ref(),
        mode: if hymes { Mode::Hymes } else { Mode::Baseline },
        actor: Actor::Policy,
        config: &config,
    };
    let mut steered = 0;
    let outcomes = run(setup, &jobs(&[task.spec()], Some(episodes), 0), |f| {
        steered += f
            .steps
            .iter()
            .filter(|s| s.lambda.is_some_and(|l| l > 0.0))
            .count();
    })?;
    // The program's constraint steered the remote chunks (and nothing steers the baseline).
    assert_eq!(steered > 0, hymes, "{steered} steered control steps");
    Ok(outcomes)
}

/// [`run_with`] the toy `server`'s address; the run must go on whatever the server does.
fn episodes(server: &ToyServer, episodes: u32, batch: usize, hymes: bool) -> Vec<EpisodeOutcome> {
    run_with(
        &PolicySource::Url(server.url.clone()),
        episodes,
        batch,
        hymes,
    )
    .expect("the run goes on")
}

#[test]
fn a_remote_policy_runs_arena_episodes_with_the_program_steering() {
    let server = ToyServer::start(ToyConfig::default()).unwrap();
    let outcomes = episodes(&server, 2, 2, true);
    assert_eq!(outcomes.len(), 2);
    for o in &outcomes {
        assert!(o.failure.is_none(), "{:?}", o.failure);
        assert!(o.control_steps > 0);
    }
    let stats = server.stats();
    // One prefix per control step of the batch, N = 10 velocity calls per prefix, no sample.
    assert!(stats.prefixes > 0);
    assert_eq!(stats.velocities, 10 * stats.prefixes);
    assert_eq!(stats.samples, 0);
    // The paper's protocol: the policy is told the task instruction at every step, whatever
    // stage the program is in; the program acts through guidance alone.
    let instruction = task().instruction;
    assert!(
        stats.prompts.iter().all(|p| *p == instruction),
        "{:?}",
        stats
            .prompts
            .iter()
            .filter(|p| **p != instruction)
            .take(4)
            .collect::<Vec<_>>()
    );
}

#[test]
fn the_prompted_arms_tell_the_policy_the_stages_words_and_the_others_the_task_instruction() {
    let instruction = task().instruction;
    for arm in Arm::ALL {
        let server = ToyServer::start(ToyConfig::default()).unwrap();
        let outcomes = run_arm(&PolicySource::Url(server.url.clone()), 1, 1, arm).unwrap();
        assert!(
            outcomes[0].failure.is_none(),
            "{arm}: {:?}",
            outcomes[0].failure
        );
        let prompts = server.stats().prompts;
        assert!(!prompts.is_empty(), "{arm}");
        let stage_words = prompts.iter().filter(|p| **p == "pick butter").count();
        let task_words = prompts.iter().filter(|p| **p == instruction).count();
        match arm {
            Arm::HymesPrompted | Arm::Hierarchical => {
                assert!(
                    stage_words > 0,
                    "{arm}: {:?}",
                    &prompts[..prompts.len().min(4)]
                );
            }
            Arm::Baseline | Arm::Hymes | Arm::Oracle => {
                assert_eq!(
                    task_words,
                    prompts.len(),
                    "{arm}: every step the task's words"
                );
            }
        }
    }
}

#[test]
fn a_server_killed_mid_episode_ends_the_episodes_typed_and_the_run_goes_on() {
    let server = ToyServer::start(ToyConfig {
        fault: Some(Fault {
            at: 25,
            kind: FaultKind::Kill,
        }),
        ..ToyConfig::default()
    })
    .unwrap();
    // Three blocks of one: the first dies mid-episode, the later ones cannot connect.
    let outcomes = episodes(&server, 3, 1, false);
    assert_eq!(outcomes.len(), 3);
    for o in &outcomes {
        let f = o.failure.as_ref().expect("every episode fails");
        assert_eq!(f.kind, "policy-server", "{f:?}");
        assert_eq!(o.ended, "failure");
    }
    let first = outcomes[0].failure.as_ref().unwrap();
    assert!(first.message.contains("closed the connection"), "{first:?}");
    assert_eq!(first.control_step, 2, "{first:?}");
    let later = outcomes[2].failure.as_ref().unwrap();
    assert!(later.message.contains("cannot connect"), "{later:?}");
}

#[test]
fn a_fault_ends_only_the_episodes_it_served_and_the_next_block_reconnects() {
    for kind in [
        FaultKind::Close,
        FaultKind::Malformed,
        FaultKind::WrongShape,
        FaultKind::NonFinite,
        FaultKind::Error,
    ] {
        let server = ToyServer::start(ToyConfig {
            fault: Some(Fault { at: 5, kind }),
            ..ToyConfig::default()
        })
        .unwrap();
        let outcomes = episodes(&server, 2, 1, false);
        let kinds: Vec<Option<&str>> = outcomes
            .iter()
            .map(|o| o.failure.as_ref().map(|f| f.kind.as_str()))
            .collect();
        assert_eq!(kinds, vec![Some("policy-server"), None], "{kind:?}");
    }
}

#[test]
fn a_slow_server_past_the_timeout_ends_the_episode_typed() {
    let server = ToyServer::start(ToyConfig {
        fault: Some(Fault {
            at: 5,
            kind: FaultKind::Slow(Duration::from_millis(1500)),
        }),
        ..ToyConfig::default()
    })
    .unwrap();
    // A remote policy folder with a short timeout.
    let dir = std::env::temp_dir().join(format!("hymes-remote-folder-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("policy.toml"),
        format!(
            "format = \"hymes-policy/1\"\nname = \"toy\"\n\n[remote]\nurl = \"{}\"\ntimeout_ms = 300\nspace = \"joint-positions\"\n",
            server.url
        ),
    )
    .unwrap();
    let outcomes = run_with(&PolicySource::Folder(dir.clone()), 2, 1, false).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let f = outcomes[0].failure.as_ref().expect("timed out");
    assert_eq!(f.kind, "policy-server");
    assert!(f.message.contains("within 300 ms"), "{f:?}");
    assert!(outcomes[1].failure.is_none(), "{:?}", outcomes[1].failure);
}

#[test]
fn a_batch_over_the_servers_limit_and_an_unreachable_server_are_clear_errors() {
    let server = ToyServer::start(ToyConfig {
        max_batch: 2,
        ..ToyConfig::default()
    })
    .unwrap();
    let e = run_with(&PolicySource::Url(server.url.clone()), 1, 4, false).unwrap_err();
    assert!(e.to_string().contains("at most 2 (use --batch 2)"), "{e}");
    drop(server);
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .unwrap()
        .port();
    let e = run_with(
        &PolicySource::Url(format!("ws://127.0.0.1:{port}")),
        1,
        1,
        false,
    )
    .unwrap_err();
    assert!(e.to_string().contains("cannot connect"), "{e}");
}
