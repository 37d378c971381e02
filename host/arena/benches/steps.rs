//! Simulator steps per second: `cargo bench -p hymes-arena --bench steps`.
//!
//! `step/*`: one element is one control step of an expert episode (the expert's actions are
//! precomputed, so the time is the simulator's: velocity limit, forward kinematics, interaction
//! rules, stage checks). `step+observe/*` adds the policy's observation and the camera view at every
//! step, as the steering loop does. `render` is one 224x224 frame.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use hymes_arena::{Arena, Expert, Task};

fn steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("arena");
    for id in [
        "count-sauce-cookies-drainer",
        "occlusion-cookies-chocolate-microwave",
    ] {
        let Some(task) = Task::by_id(id) else {
            continue;
        };
        // record the expert's actions once
        let mut arena = Arena::new(&task, 0);
        let mut expert = Expert::new(&arena);
        let mut actions = Vec::new();
        while !arena.is_done() && !expert.is_finished() {
            let a = expert.act(&arena);
            arena.step(&a);
            actions.push(a);
        }
        group.throughput(Throughput::Elements(actions.len() as u64));
        group.bench_function(format!("step/{id}"), |b| {
            b.iter(|| {
                let mut arena = Arena::new(&task, 0);
                for a in &actions {
                    arena.step(a);
                }
                arena.csr()
            });
        });
        group.bench_function(format!("step+observe/{id}"), |b| {
            b.iter(|| {
                let mut arena = Arena::new(&task, 0);
                let mut sum = 0.0f32;
                for a in &actions {
                    arena.step(a);
                    sum += arena.policy_observation()[0];
                    sum += arena.camera().in_view.len() as f32;
                }
                sum
            });
        });
    }
    if let Some(task) = Task::by_id("real-observe-pick") {
        let arena = Arena::new(&task, 0);
        group.throughput(Throughput::Elements(1));
        group.bench_function("render", |b| b.iter(|| arena.render().rgb.len()));
    }
    group.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
