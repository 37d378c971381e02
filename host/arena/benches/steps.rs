//! Simulator steps per second: `cargo bench -p hymes-arena --bench steps`.
//!
//! One iteration is one control step of an expert episode (the expert's action is precomputed, so
//! the time is the simulator's: velocity limit, forward kinematics, interaction rules, stage checks).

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
    }
    group.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
