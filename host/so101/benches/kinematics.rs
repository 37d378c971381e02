//! TCP position and Jacobian of one 8-row chunk: the reference chain (nalgebra isometries, one
//! row and two walks of the chain at a time) against the batched one-pass path, in f64, in f32,
//! and in f32 with the Jacobians left packed. Run:
//! `cargo bench -p hymes-so101 --bench kinematics`. Figures: host/policy/BENCHMARKS.md.

use criterion::{Criterion, criterion_group, criterion_main};
use hymes_so101::{
    ARM_JOINTS, HOME_RAD, Joints, PACKED_ROWS, tcp_jacobian, tcp_kinematics, tcp_kinematics_f32,
    tcp_kinematics_packed, tcp_position,
};
use nalgebra::Vector3;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let rows: Vec<Joints> = (0..8)
        .map(|t| HOME_RAD.map(|q| q + 0.05 * f64::from(t)))
        .collect();
    let mut group = c.benchmark_group("tcp_kinematics/8_rows");
    group.bench_function("reference", |b| {
        b.iter(|| {
            black_box(&rows)
                .iter()
                .map(|q| (tcp_position(q), tcp_jacobian(q)))
                .collect::<Vec<_>>()
        })
    });
    let mut positions = vec![Vector3::zeros(); rows.len()];
    let mut jacobians = vec![[Vector3::zeros(); ARM_JOINTS]; rows.len()];
    group.bench_function("batch", |b| {
        b.iter(|| tcp_kinematics(black_box(&rows), &mut positions, &mut jacobians))
    });
    group.bench_function("batch_f32", |b| {
        b.iter(|| tcp_kinematics_f32(black_box(&rows), &mut positions, &mut jacobians))
    });
    let mut packed = vec![[[0.0; PACKED_ROWS]; 3]; rows.len().div_ceil(PACKED_ROWS) * ARM_JOINTS];
    group.bench_function("packed_f32", |b| {
        b.iter(|| tcp_kinematics_packed(black_box(&rows), &mut positions, &mut packed))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
