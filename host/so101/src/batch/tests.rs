use super::*;
use crate::limits::{HOME_RAD, JOINT_LIMITS_RAD};
use crate::{tcp_jacobian, tcp_position};

/// splitmix64: a reproducible stream of uniforms in [lo, hi).
struct Uniform(u64);

impl Uniform {
    fn next(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        lo + (hi - lo) * ((z >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// Random configurations inside the joint limits and far outside them, then edge cases: zeros,
/// home, every limit corner pattern, multiples of pi/2 and pi.
fn configurations() -> Vec<Joints> {
    let mut u = Uniform(7);
    let mut qs = Vec::new();
    for _ in 0..500 {
        qs.push(std::array::from_fn(|i| {
            u.next(JOINT_LIMITS_RAD[i].0, JOINT_LIMITS_RAD[i].1)
        }));
    }
    for _ in 0..300 {
        qs.push(std::array::from_fn(|_| u.next(-20.0, 20.0)));
    }
    qs.push([0.0; 5]);
    qs.push([-0.0; 5]);
    qs.push(HOME_RAD);
    for pattern in 0..32u32 {
        qs.push(std::array::from_fn(|i| {
            let (lo, hi) = JOINT_LIMITS_RAD[i];
            if pattern >> i & 1 == 0 { lo } else { hi }
        }));
    }
    for k in -8..=8 {
        let a = f64::from(k) * std::f64::consts::FRAC_PI_2;
        qs.push([a; 5]);
        qs.push([a, -a, a, -a, a]);
        qs.push([a + 1e-12, a - 1e-9, a, a * 0.5, a * 0.25]);
    }
    qs.push([1e-300, -1e-300, 5e-324, 1e-8, -1e-8]);
    qs.push([1e4, -3e4, 99_999.0, -1e5, 7.5e4]);
    qs
}

type Row = (Vector3<f64>, JacobianColumns);

fn batch(qs: &[Joints]) -> Vec<Row> {
    let mut p = vec![Vector3::zeros(); qs.len()];
    let mut j = vec![[Vector3::zeros(); ARM_JOINTS]; qs.len()];
    tcp_kinematics(qs, &mut p, &mut j);
    p.into_iter().zip(j).collect()
}

fn batch_f32(qs: &[Joints]) -> Vec<Row> {
    let mut p = vec![Vector3::zeros(); qs.len()];
    let mut j = vec![[Vector3::zeros(); ARM_JOINTS]; qs.len()];
    tcp_kinematics_f32(qs, &mut p, &mut j);
    p.into_iter().zip(j).collect()
}

fn sin_cos_of(x: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (mut s, mut c) = (vec![0.0; x.len()], vec![0.0; x.len()]);
    sin_cos(x, &mut s, &mut c);
    (s, c)
}

#[test]
fn sin_cos_matches_std_to_the_last_places() {
    let mut u = Uniform(3);
    let mut xs: Vec<f64> = (0..20_000).map(|_| u.next(-10.0, 10.0)).collect();
    xs.extend((0..5_000).map(|_| u.next(-REDUCTION_LIMIT, REDUCTION_LIMIT)));
    xs.extend((0..1_000).map(|_| u.next(-1e-6, 1e-6)));
    for k in -64..=64 {
        let a = f64::from(k) * std::f64::consts::FRAC_PI_4;
        xs.extend([a, a + 1e-15, a - 1e-15, f64::from(k) * std::f64::consts::PI]);
    }
    xs.extend([
        0.0,
        -0.0,
        5e-324,
        REDUCTION_LIMIT,
        -REDUCTION_LIMIT,
        1e6,
        -3.3e9,
        1e300,
    ]);
    let (s, c) = sin_cos_of(&xs);
    for (i, &x) in xs.iter().enumerate() {
        let (rs, rc) = x.sin_cos();
        assert!((s[i] - rs).abs() <= 4e-16, "sin({x}) = {} vs {rs}", s[i]);
        assert!((c[i] - rc).abs() <= 4e-16, "cos({x}) = {} vs {rc}", c[i]);
    }
}

#[test]
fn sin_cos_of_non_finite_is_nan() {
    let (s, c) = sin_cos_of(&[f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1.0]);
    for l in 0..3 {
        assert!(s[l].is_nan() && c[l].is_nan(), "lane {l}");
    }
    assert_eq!((s[3], c[3]), 1.0f64.sin_cos());
}

#[test]
fn batch_agrees_with_the_reference_chain() {
    let qs = configurations();
    for (q, (p, j)) in qs.iter().zip(batch(&qs)) {
        let want_p = tcp_position(q);
        let want_j = tcp_jacobian(q);
        assert!((p - want_p).amax() < 1e-12, "q = {q:?}: {p} vs {want_p}");
        for (i, col) in j.iter().enumerate() {
            let want = want_j.column(i);
            assert!(
                (col - want).amax() < 1e-12,
                "q = {q:?}, joint {i}: {col} vs {want}"
            );
        }
    }
}

#[test]
fn every_batch_length_and_position_in_a_block_gives_the_same_row() {
    let qs = configurations();
    let whole = batch(&qs);
    let whole_f32 = batch_f32(&qs);
    for n in 0..=17 {
        for start in [0, 1, 3, 7, 17] {
            let part = &qs[start..start + n];
            assert_eq!(
                batch(part),
                whole[start..start + n],
                "n = {n}, start = {start}"
            );
            assert_eq!(
                batch_f32(part),
                whole_f32[start..start + n],
                "f32, n = {n}, start = {start}"
            );
            let mut p = vec![Vector3::zeros(); n];
            tcp_positions(part, &mut p);
            let want: Vec<_> = whole[start..start + n].iter().map(|k| k.0).collect();
            assert_eq!(p, want);
        }
    }
}

#[test]
fn every_instruction_set_gives_the_same_bits() {
    let qs = configurations();
    type Blocks<T> = fn(&Chain<T>, &[Joints], &mut [Vector3<f64>], Out<'_>);
    fn run<T>(chain: &Chain<T>, qs: &[Joints], blocks: Blocks<T>) -> Vec<Row> {
        let mut p = vec![Vector3::zeros(); qs.len()];
        let mut j = vec![[Vector3::zeros(); ARM_JOINTS]; qs.len()];
        blocks(chain, qs, &mut p, Out::Columns(&mut j));
        p.into_iter().zip(j).collect()
    }
    // The baseline build (SSE2 on x86-64), other block widths, against the dispatched path
    // (AVX2 where the CPU has it), in both precisions.
    let dispatched = batch(&qs);
    assert_eq!(run(&CHAIN, &qs, blocks::<f64, 4>), dispatched);
    assert_eq!(run(&CHAIN, &qs, blocks::<f64, 8>), dispatched);
    let single = batch_f32(&qs);
    assert_eq!(run(&CHAIN_F32, &qs, blocks::<f32, 8>), single);
    assert_eq!(run(&CHAIN_F32, &qs, blocks::<f32, 4>), single);
}

#[test]
fn single_precision_agrees_with_the_reference_chain() {
    let qs = configurations();
    let mut worst = [0.0f64; 2];
    for (q, (p, j)) in qs.iter().zip(batch_f32(&qs)) {
        // Within the joint limits the error is the f32 rounding of the chain; far outside (up
        // to 20 rad, and the 1e4..1e5 edge cases) the f32 rounding of the angle itself adds to it.
        let within = q
            .iter()
            .zip(&JOINT_LIMITS_RAD)
            .all(|(x, (lo, hi))| (lo..=hi).contains(&x));
        let bound = if within { 3e-7 } else { 2e-6 };
        let abs = q.iter().all(|x| x.abs() <= 20.0) || within;
        let mut err = (p - tcp_position(q)).amax();
        let want_j = tcp_jacobian(q);
        for (i, col) in j.iter().enumerate() {
            err = err.max((col - want_j.column(i)).amax());
        }
        if abs {
            assert!(err < bound, "q = {q:?}: error {err:e}");
            worst[usize::from(!within)] = worst[usize::from(!within)].max(err);
        } else {
            // Huge angles: only the numbers' sanity (the reference rounds them differently).
            assert!(
                p.iter().chain(j.iter().flatten()).all(|x| x.abs() < 1.0),
                "q = {q:?}"
            );
        }
    }
    assert!(worst[0] > 0.0, "single precision should round somewhere");
}

#[test]
fn single_precision_sin_cos_is_within_two_tenths_of_a_millionth() {
    let mut u = Uniform(5);
    let mut xs: Vec<f32> = (0..20_000).map(|_| u.next(-10.0, 10.0) as f32).collect();
    xs.extend((0..5_000).map(|_| u.next(-8192.0, 8192.0) as f32));
    xs.extend([0.0, -0.0, 1e-30, 8192.0, -8192.0, 1e5, -3.3e9, f32::MAX]);
    for k in -64..=64 {
        xs.push(k as f32 * std::f32::consts::FRAC_PI_4);
    }
    let (mut s, mut c) = (vec![0.0; xs.len()], vec![0.0; xs.len()]);
    sin_cos(&xs, &mut s, &mut c);
    for (i, &x) in xs.iter().enumerate() {
        let (rs, rc) = f64::from(x).sin_cos();
        assert!(
            (f64::from(s[i]) - rs).abs() <= 2e-7,
            "sin({x}) = {} vs {rs}",
            s[i]
        );
        assert!(
            (f64::from(c[i]) - rc).abs() <= 2e-7,
            "cos({x}) = {} vs {rc}",
            c[i]
        );
    }
    let (mut s, mut c) = ([0.0; 3], [0.0; 3]);
    sin_cos(
        &[f32::NAN, f32::INFINITY, f32::NEG_INFINITY],
        &mut s,
        &mut c,
    );
    assert!(s.iter().chain(&c).all(|x| x.is_nan()));
}

#[test]
fn batch_jacobian_matches_finite_differences() {
    let h = 1e-6;
    for q in configurations().iter().step_by(7) {
        let (_, j) = batch(std::slice::from_ref(q))[0];
        for (i, analytic) in j.iter().enumerate() {
            let (mut plus, mut minus) = (*q, *q);
            plus[i] += h;
            minus[i] -= h;
            let mut p = [Vector3::zeros(); 2];
            tcp_positions(&[plus, minus], &mut p);
            let numeric = (p[0] - p[1]) / (2.0 * h);
            assert!((analytic - numeric).amax() < 1e-8, "q = {q:?}, joint {i}");
        }
    }
}

#[test]
fn non_finite_joints_give_nan_not_a_panic() {
    let mut q = HOME_RAD;
    q[2] = f64::NAN;
    let both = batch(&[HOME_RAD, q]);
    assert!(both[1].0.iter().any(|x| x.is_nan()));
    assert_eq!(both[0], batch(&[HOME_RAD])[0]);
}

#[test]
#[should_panic(expected = "one output per configuration")]
fn mismatched_lengths_panic() {
    tcp_kinematics(&[HOME_RAD], &mut [], &mut []);
}

#[test]
fn packed_jacobians_are_the_single_precision_ones_unpacked() {
    let qs = configurations();
    for n in [0, 1, 7, 8, 9, 16, 17, qs.len()] {
        let part = &qs[..n];
        let blocks = n.div_ceil(PACKED_ROWS);
        let mut p = vec![Vector3::zeros(); n];
        let mut packed = vec![[[f32::NAN; PACKED_ROWS]; 3]; blocks * ARM_JOINTS];
        tcp_kinematics_packed(part, &mut p, &mut packed);
        let want = batch_f32(part);
        for (r, (want_p, want_j)) in want.iter().enumerate() {
            assert_eq!(p[r], *want_p, "n = {n}, row {r}");
            for (i, col) in want_j.iter().enumerate() {
                let got = &packed[r / PACKED_ROWS * ARM_JOINTS + i];
                let got = Vector3::new(
                    f64::from(got[0][r % PACKED_ROWS]),
                    f64::from(got[1][r % PACKED_ROWS]),
                    f64::from(got[2][r % PACKED_ROWS]),
                );
                assert_eq!(got, *col, "n = {n}, row {r}, joint {i}");
            }
        }
        // Padding rows hold the zero configuration's columns: finite, never left unwritten.
        assert!(packed.iter().flatten().flatten().all(|x| x.is_finite()));
    }
}

#[test]
#[should_panic(expected = "one packed column per joint and block")]
fn packed_needs_a_column_per_joint_and_block() {
    tcp_kinematics_packed(
        &[HOME_RAD; 9],
        &mut [Vector3::zeros(); 9],
        &mut [[[0.0; 8]; 3]; 5],
    );
}
