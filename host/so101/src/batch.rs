//! TCP positions and positional Jacobians of many joint configurations in one pass of the chain.
//!
//! Guided sampling needs, at every integration step, the TCP and `d p_tcp / d q` of every row of
//! an action chunk. The reference functions ([`tcp_position`](crate::tcp_position),
//! [`tcp_jacobian`](crate::tcp_jacobian)) walk nalgebra isometries with quaternions, one row at a
//! time, and each walks the chain again. Here:
//!
//! - the fixed joint origins are precomputed once as a plain 3x3 rotation and a translation;
//! - the joint's own turn about local z changes only the first two columns of its frame
//!   (`c R0 + s R1`, `-s R0 + c R1`); the z column (the Jacobian's axis) and the origin stay;
//! - the TCP falls out of the same frames that give the Jacobian columns `z_i x (p_tcp - p_i)`;
//! - rows go in blocks in structure-of-arrays form (every scalar below is one number per row of
//!   the block), so LLVM turns each operation into SIMD instructions; sin and cos are a
//!   branch-free polynomial that vectorises the same way (`sin_cos_kernel`);
//! - the same chain runs in f64 ([`tcp_kinematics`], [`tcp_positions`]) or in f32
//!   ([`tcp_kinematics_f32`]: twice the rows an instruction, Cephes' single-precision sin and cos
//!   polynomials), generic over the number type;
//! - on x86-64 the blocks are compiled twice and picked at run time: with AVX2 and FMA (four rows
//!   an instruction in f64, eight in f32) where the CPU has them, else for the baseline SSE2. The
//!   f64 chain uses no fused multiply-add; the f32 one fuses its products and sums (a quarter
//!   faster), and a fused multiply-add is correctly rounded with or without the instruction
//!   (without it, it is a library call: on x86-64 CPUs from before 2013 the f32 path runs about
//!   4.6 us for 8 rows instead of 0.15 us). So in both precisions every build gives the same bits
//!   (a test checks it). An AVX-512 build of eight f64 rows a block measured slower on the
//!   development machine.
//!
//! The f64 results agree with the reference functions to rounding (about 1e-15 m; the tests hold
//! them to 1e-12); the f32 ones to 3e-7 inside the joint limits (measured worst 1e-7).

use std::ops::{Add, Mul, Neg, Sub};
use std::sync::LazyLock;

use nalgebra::{Rotation3, Vector3};

use crate::Joints;
use crate::description::{ARM_JOINTS, JOINT_ORIGINS, Origin, TCP_ORIGIN};

/// One configuration's positional Jacobian as its five columns (joint i's is `[i]`), metres per
/// radian; the same numbers as [`tcp_jacobian`](crate::tcp_jacobian)'s matrix.
pub type JacobianColumns = [Vector3<f64>; ARM_JOINTS];

/// TCP position (metres) and Jacobian of every configuration in `q`, into `positions_m` and
/// `jacobians` (same lengths as `q`).
///
/// Panics when the lengths differ.
pub fn tcp_kinematics(
    q: &[Joints],
    positions_m: &mut [Vector3<f64>],
    jacobians: &mut [JacobianColumns],
) {
    with_columns::<f64, 4>(&CHAIN, q, positions_m, jacobians);
}

/// [`tcp_kinematics`] computed in single precision, eight rows an AVX2 instruction instead of
/// four: within 3e-7 of it (metres, metres per radian) inside the joint limits, 2e-6 for joint
/// positions up to 20 rad (where the f32 rounding of the angle itself adds to the error).
/// Inputs and outputs stay f64. Meant for guidance gradients, which steer a policy that
/// computes in f32 anyway.
///
/// Panics when the lengths differ.
pub fn tcp_kinematics_f32(
    q: &[Joints],
    positions_m: &mut [Vector3<f64>],
    jacobians: &mut [JacobianColumns],
) {
    with_columns::<f32, 8>(&CHAIN_F32, q, positions_m, jacobians);
}

/// Positions and unpacked Jacobians through `chain`, `L` rows a block.
fn with_columns<T: Real, const L: usize>(
    chain: &Chain<T>,
    q: &[Joints],
    positions_m: &mut [Vector3<f64>],
    jacobians: &mut [JacobianColumns],
) {
    assert!(
        positions_m.len() == q.len() && jacobians.len() == q.len(),
        "one output per configuration"
    );
    dispatch::<T, L>(chain, q, positions_m, Out::Columns(jacobians));
}

/// Rows in a block of [`tcp_kinematics_packed`].
pub const PACKED_ROWS: usize = 8;

/// One joint's Jacobian column for a block of [`PACKED_ROWS`] configurations as the f32 chain
/// leaves it: `[axis][row]`, metres per radian.
pub type PackedColumn = [[f32; PACKED_ROWS]; 3];

/// [`tcp_kinematics_f32`] with the Jacobians left as the chain computes them, eight rows a block:
/// block b's column of joint i (rows 8b..8b+8) is `jacobians[b * ARM_JOINTS + i]`; rows past the
/// end of `q` hold the zero configuration's. The same numbers as [`tcp_kinematics_f32`], without
/// unpacking them row by row: for callers that go on to compute with many rows at once (guidance
/// pulls its gradient back through them).
///
/// Panics unless `positions_m.len() == q.len()` and
/// `jacobians.len() == q.len().div_ceil(PACKED_ROWS) * ARM_JOINTS`.
pub fn tcp_kinematics_packed(
    q: &[Joints],
    positions_m: &mut [Vector3<f64>],
    jacobians: &mut [PackedColumn],
) {
    assert!(
        positions_m.len() == q.len()
            && jacobians.len() == q.len().div_ceil(PACKED_ROWS) * ARM_JOINTS,
        "one position per configuration, one packed column per joint and block"
    );
    dispatch::<f32, PACKED_ROWS>(&CHAIN_F32, q, positions_m, Out::Packed(jacobians));
}

/// TCP position of every configuration in `q`, into `positions_m` (same length), metres.
///
/// Panics when the lengths differ.
pub fn tcp_positions(q: &[Joints], positions_m: &mut [Vector3<f64>]) {
    assert!(positions_m.len() == q.len(), "one output per configuration");
    dispatch::<f64, 4>(&CHAIN, q, positions_m, Out::None);
}

/// Where the blocks put the Jacobians.
enum Out<'a> {
    None,
    Columns(&'a mut [JacobianColumns]),
    Packed(&'a mut [PackedColumn]),
}

fn dispatch<T: Real, const L: usize>(
    chain: &Chain<T>,
    q: &[Joints],
    positions: &mut [Vector3<f64>],
    jacobians: Out<'_>,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA, checked on the line above; that is the only
            // requirement of a `target_feature` function.
            #[allow(unsafe_code)]
            return unsafe { blocks_avx2::<T, L>(chain, q, positions, jacobians) };
        }
    }
    blocks::<T, L>(chain, q, positions, jacobians);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn blocks_avx2<T: Real, const L: usize>(
    chain: &Chain<T>,
    q: &[Joints],
    positions: &mut [Vector3<f64>],
    jacobians: Out<'_>,
) {
    blocks::<T, L>(chain, q, positions, jacobians);
}

/// Every row of `q`, `L` at a time (the last block padded with zeros).
#[inline(always)]
fn blocks<T: Real, const L: usize>(
    chain: &Chain<T>,
    q: &[Joints],
    positions: &mut [Vector3<f64>],
    mut jacobians: Out<'_>,
) {
    // Where the Jacobians go says whether to compute them.
    let jacobian = !matches!(jacobians, Out::None);
    for start in (0..q.len()).step_by(L) {
        let rows = &q[start..(start + L).min(q.len())];
        let lanes: [F<T, L>; ARM_JOINTS] = std::array::from_fn(|i| {
            F(std::array::from_fn(|l| {
                rows.get(l).map_or(T::ZERO, |q| T::of(q[i]))
            }))
        });
        let block = chain.block::<L>(&lanes, jacobian);
        for l in 0..rows.len() {
            let at =
                |v: &V3<T, L>| Vector3::new(v[0].0[l].into(), v[1].0[l].into(), v[2].0[l].into());
            positions[start + l] = at(&block.p);
            if let Out::Columns(jacobians) = &mut jacobians {
                jacobians[start + l] = std::array::from_fn(|i| at(&block.j[i]));
            }
        }
        if let Out::Packed(packed) = &mut jacobians {
            let first = start / L * ARM_JOINTS;
            for (out, col) in packed[first..first + ARM_JOINTS].iter_mut().zip(&block.j) {
                *out = std::array::from_fn(|a| {
                    std::array::from_fn(|l| {
                        col[a].0.get(l).map_or(0.0, |&x| {
                            let x: f64 = x.into();
                            x as f32
                        })
                    })
                });
            }
        }
    }
}

/// A number the chain is computed in: f64 (to rounding) or f32 (twice the rows an instruction).
trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Neg<Output = Self>
    + Into<f64>
    + 'static
{
    const ZERO: Self;
    /// The nearest number of this type.
    fn of(x: f64) -> Self;
    /// `a * b + c`: fused (one rounding) in f32, two roundings in f64. Fused is correctly
    /// rounded whether the CPU has an FMA instruction or not, so every build gives the same
    /// bits; without one (x86-64 before 2013) it is a slow library call.
    fn madd(a: Self, b: Self, c: Self) -> Self;
    /// The branch-free polynomial sin and cos, valid up to [`Real::beyond_reduction`].
    fn sin_cos_kernel(x: Self) -> (Self, Self);
    /// Whether |x| is past the kernel's argument reduction (such numbers go through std).
    fn beyond_reduction(x: Self) -> bool;
    /// sin and cos through f64's std, rounded to this type.
    fn std_sin_cos(x: Self) -> (Self, Self);
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    #[inline(always)]
    fn of(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn madd(a: Self, b: Self, c: Self) -> Self {
        a * b + c
    }
    #[inline(always)]
    fn sin_cos_kernel(x: Self) -> (Self, Self) {
        sin_cos_kernel(x)
    }
    #[inline(always)]
    fn beyond_reduction(x: Self) -> bool {
        x.abs() > REDUCTION_LIMIT
    }
    fn std_sin_cos(x: Self) -> (Self, Self) {
        x.sin_cos()
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    #[inline(always)]
    fn of(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn madd(a: Self, b: Self, c: Self) -> Self {
        a.mul_add(b, c)
    }
    #[inline(always)]
    fn sin_cos_kernel(x: Self) -> (Self, Self) {
        sin_cos_kernel_f32(x)
    }
    #[inline(always)]
    fn beyond_reduction(x: Self) -> bool {
        x.abs() > REDUCTION_LIMIT_F32
    }
    fn std_sin_cos(x: Self) -> (Self, Self) {
        let (s, c) = f64::from(x).sin_cos();
        (s as f32, c as f32)
    }
}

/// One number per row of a block.
#[derive(Debug, Clone, Copy)]
struct F<T, const L: usize>([T; L]);

impl<T: Real, const L: usize> F<T, L> {
    #[inline(always)]
    fn splat(x: T) -> Self {
        F([x; L])
    }
}

impl<T: Real, const L: usize> F<T, L> {
    /// `self * b + c` lane by lane ([`Real::madd`]).
    #[inline(always)]
    fn madd(self, b: Self, c: Self) -> Self {
        F(std::array::from_fn(|l| T::madd(self.0[l], b.0[l], c.0[l])))
    }
}

impl<T: Real, const L: usize> Neg for F<T, L> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        F(self.0.map(|x| -x))
    }
}

impl<T: Real, const L: usize> Add for F<T, L> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        F(std::array::from_fn(|l| self.0[l] + o.0[l]))
    }
}

impl<T: Real, const L: usize> Sub for F<T, L> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        F(std::array::from_fn(|l| self.0[l] - o.0[l]))
    }
}

impl<T: Real, const L: usize> Mul for F<T, L> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        F(std::array::from_fn(|l| self.0[l] * o.0[l]))
    }
}

type V3<T, const L: usize> = [F<T, L>; 3];

#[inline(always)]
fn cross<T: Real, const L: usize>(a: &V3<T, L>, b: &V3<T, L>) -> V3<T, L> {
    [
        a[1].madd(b[2], -(a[2] * b[1])),
        a[2].madd(b[0], -(a[0] * b[2])),
        a[0].madd(b[1], -(a[1] * b[0])),
    ]
}

/// `R v` for a rotation given by its columns and a constant vector.
#[inline(always)]
fn rotate<T: Real, const L: usize>(cols: &[V3<T, L>; 3], v: &[T; 3]) -> V3<T, L> {
    let [x, y, z] = v.map(F::splat);
    [
        cols[2][0].madd(z, cols[1][0].madd(y, cols[0][0] * x)),
        cols[2][1].madd(z, cols[1][1].madd(y, cols[0][1] * x)),
        cols[2][2].madd(z, cols[1][2].madd(y, cols[0][2] * x)),
    ]
}

#[inline(always)]
fn add<T: Real, const L: usize>(a: &V3<T, L>, b: &V3<T, L>) -> V3<T, L> {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// A fixed frame placement as plain numbers: the rotation's columns and the translation.
#[derive(Debug, Clone, Copy)]
struct Fixed<T> {
    cols: [[T; 3]; 3],
    t: [T; 3],
}

impl<T: Real> Fixed<T> {
    fn new(origin: &Origin) -> Self {
        let [roll, pitch, yaw] = origin.rpy_rad;
        // The reference chain's convention (UnitQuaternion::from_euler_angles): Rz Ry Rx.
        let m = Rotation3::from_euler_angles(roll, pitch, yaw).into_inner();
        Self {
            cols: std::array::from_fn(|c| std::array::from_fn(|r| T::of(m[(r, c)]))),
            t: origin.xyz_m.map(T::of),
        }
    }
}

#[derive(Debug)]
struct Chain<T> {
    joints: [Fixed<T>; ARM_JOINTS],
    tcp: Fixed<T>,
}

impl<T: Real> Chain<T> {
    /// The chain's constants, rounded once from the f64 description.
    fn new() -> Self {
        Self {
            joints: JOINT_ORIGINS.map(|o| Fixed::new(&o)),
            tcp: Fixed::new(&TCP_ORIGIN),
        }
    }
}

static CHAIN: LazyLock<Chain<f64>> = LazyLock::new(Chain::new);
static CHAIN_F32: LazyLock<Chain<f32>> = LazyLock::new(Chain::new);

/// One block's results: TCP position and, when asked for, the Jacobian's columns.
struct Block<T, const L: usize> {
    p: V3<T, L>,
    j: [V3<T, L>; ARM_JOINTS],
}

impl<T: Real> Chain<T> {
    /// `T_i = T_{i-1} * Origin_i * Rz(q_i)` for L rows; frames as rotation columns and origin.
    /// The Jacobian's columns only when `jacobian` (zeros otherwise).
    #[inline(always)]
    fn block<const L: usize>(&self, q: &[F<T, L>; ARM_JOINTS], jacobian: bool) -> Block<T, L> {
        let zero = F::splat(T::ZERO);
        let angles: [[T; L]; ARM_JOINTS] = q.map(|f| f.0);
        let mut sines = [[T::ZERO; L]; ARM_JOINTS];
        let mut cosines = [[T::ZERO; L]; ARM_JOINTS];
        sin_cos(
            angles.as_flattened(),
            sines.as_flattened_mut(),
            cosines.as_flattened_mut(),
        );
        let mut axes = [[zero; 3]; ARM_JOINTS];
        let mut origins = [[zero; 3]; ARM_JOINTS];
        // Joint 0 hangs off the base: its frame before the turn is the fixed origin itself.
        let first = &self.joints[0];
        let mut turned: [V3<T, L>; 3] = first.cols.map(|c| c.map(F::splat));
        let mut p: V3<T, L> = first.t.map(F::splat);
        let mut cols;
        let mut i = 0;
        loop {
            axes[i] = turned[2];
            origins[i] = p;
            // R_i = R'_i Rz(q_i): only x and y change.
            let (s, c) = (F(sines[i]), F(cosines[i]));
            let (tx, ty) = (&turned[0], &turned[1]);
            let x: V3<T, L> = [
                c.madd(tx[0], s * ty[0]),
                c.madd(tx[1], s * ty[1]),
                c.madd(tx[2], s * ty[2]),
            ];
            let y: V3<T, L> = [
                c.madd(ty[0], -(s * tx[0])),
                c.madd(ty[1], -(s * tx[1])),
                c.madd(ty[2], -(s * tx[2])),
            ];
            cols = [x, y, turned[2]];
            i += 1;
            if i == ARM_JOINTS {
                break;
            }
            // p_i = p_{i-1} + R_{i-1} t_i, R'_i = R_{i-1} Origin_i.
            let fixed = &self.joints[i];
            p = add(&p, &rotate(&cols, &fixed.t));
            turned = [
                rotate(&cols, &fixed.cols[0]),
                rotate(&cols, &fixed.cols[1]),
                rotate(&cols, &fixed.cols[2]),
            ];
        }
        let tcp = add(&p, &rotate(&cols, &self.tcp.t));
        let mut j = [[zero; 3]; ARM_JOINTS];
        if jacobian {
            for (col, (z, o)) in j.iter_mut().zip(axes.iter().zip(&origins)) {
                let lever: V3<T, L> = [tcp[0] - o[0], tcp[1] - o[1], tcp[2] - o[2]];
                *col = cross(z, &lever);
            }
        }
        Block { p: tcp, j }
    }
}

/// Beyond this |x| the polynomial's argument reduction loses accuracy; such numbers use std.
const REDUCTION_LIMIT: f64 = 1.0e5;

/// sin and cos of every number in `x`, as a loop of one branch-free kernel so that LLVM's loop
/// vectoriser runs it a register's width of numbers an instruction; numbers past the kernel's
/// reduction go through std afterwards.
#[inline(always)]
fn sin_cos<T: Real>(x: &[T], sin: &mut [T], cos: &mut [T]) {
    for ((x, s), c) in x.iter().zip(&mut *sin).zip(&mut *cos) {
        (*s, *c) = T::sin_cos_kernel(*x);
    }
    if x.iter().any(|v| T::beyond_reduction(*v)) {
        for ((x, s), c) in x.iter().zip(sin).zip(cos) {
            if T::beyond_reduction(*x) {
                (*s, *c) = T::std_sin_cos(*x);
            }
        }
    }
}

/// fdlibm's sin and cos kernels on |r| <= pi/4 after a three-part Cody-Waite reduction by pi/2,
/// with the quadrant applied by bit operations: no branch. Valid for |x| up to
/// [`REDUCTION_LIMIT`]; there it agrees with `f64::sin_cos` to about one unit in the last place
/// (the tests hold it to 4e-16). NaN stays NaN.
// The constants are fdlibm's, written as published (more digits than an f64 holds).
#[allow(clippy::excessive_precision)]
#[inline(always)]
fn sin_cos_kernel(x: f64) -> (f64, f64) {
    // Round x * 2/pi to the nearest integer n: adding 1.5 * 2^52 leaves n in the low mantissa
    // bits (n mod 4 in the lowest two, as 2^51 is a multiple of 4).
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    // pi/2 in three parts of 33 bits (fdlibm's pio2_1, pio2_2, pio2_3): n * part is exact.
    const PIO2_1: f64 = 1.570_796_326_734_125_614_17;
    const PIO2_2: f64 = 6.077_100_506_303_965_976_60e-11;
    const PIO2_3: f64 = 2.022_266_248_711_166_455_80e-21;
    const S: [f64; 6] = [
        -1.666_666_666_666_663_243_48e-1,
        8.333_333_333_322_489_461_24e-3,
        -1.984_126_982_985_794_931_34e-4,
        2.755_731_370_707_006_767_89e-6,
        -2.505_076_025_340_686_341_95e-8,
        1.589_690_995_211_550_102_21e-10,
    ];
    const C: [f64; 6] = [
        4.166_666_666_666_660_190_37e-2,
        -1.388_888_888_887_410_957_49e-3,
        2.480_158_728_947_672_941_78e-5,
        -2.755_731_435_139_066_330_35e-7,
        2.087_572_321_298_174_827_90e-9,
        -1.135_964_755_778_819_482_65e-11,
    ];
    let shifted = x * std::f64::consts::FRAC_2_PI + SHIFT;
    let quadrant = shifted.to_bits();
    let n = shifted - SHIFT;
    let r = ((x - n * PIO2_1) - n * PIO2_2) - n * PIO2_3;
    let z = r * r;
    let ps = S[0] + z * (S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5]))));
    let pc = C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5]))));
    let sin_r = (r + r * z * ps).to_bits();
    let cos_r = ((1.0 - 0.5 * z) + z * z * pc).to_bits();
    // Quadrant n mod 4: (sin, cos) = (s, c), (c, -s), (-s, -c), (-c, s).
    let swap = (quadrant & 1).wrapping_neg();
    let sin = (sin_r & !swap) | (cos_r & swap);
    let cos = (cos_r & !swap) | (sin_r & swap);
    (
        f64::from_bits(sin ^ ((quadrant & 2) << 62)),
        f64::from_bits(cos ^ ((quadrant.wrapping_add(1) & 2) << 62)),
    )
}

/// Beyond this |x| the single-precision reduction loses accuracy (n pi/2's two leading parts
/// stop being exact); such numbers go through f64's std.
const REDUCTION_LIMIT_F32: f32 = 8192.0;

/// Cephes' single-precision sin and cos polynomials on |r| <= pi/4, after the same branch-free
/// reduction by pi/2 as [`sin_cos_kernel`] (three parts, the first two exact for |n| < 2^13).
/// Valid for |x| up to [`REDUCTION_LIMIT_F32`]; there it is within 2e-7 of the exact sin and cos
/// of the f32 argument. NaN stays NaN.
#[allow(clippy::excessive_precision)]
#[inline(always)]
fn sin_cos_kernel_f32(x: f32) -> (f32, f32) {
    // 1.5 * 2^23: n lands in the low mantissa bits (n mod 4 in the lowest two).
    const SHIFT: f32 = 12_582_912.0;
    const PIO2_1: f32 = 1.570_312_5;
    const PIO2_2: f32 = 4.837_512_969_970_703_125e-4;
    const PIO2_3: f32 = 7.549_789_954_891_882_16e-8;
    let shifted = x.mul_add(std::f32::consts::FRAC_2_PI, SHIFT);
    let quadrant = shifted.to_bits();
    let n = shifted - SHIFT;
    let r = (-n).mul_add(PIO2_3, (-n).mul_add(PIO2_2, (-n).mul_add(PIO2_1, x)));
    let z = r * r;
    let ps = z.mul_add(
        z.mul_add(-1.951_529_589_1e-4, 8.332_160_873_6e-3),
        -1.666_665_461_1e-1,
    );
    let pc = z.mul_add(
        z.mul_add(2.443_315_711_809_948e-5, -1.388_731_625_493_765e-3),
        4.166_664_568_298_827e-2,
    );
    let sin_r = (r * z).mul_add(ps, r).to_bits();
    let cos_r = (z * z).mul_add(pc, (-0.5f32).mul_add(z, 1.0)).to_bits();
    let swap = (quadrant & 1).wrapping_neg();
    let sin = (sin_r & !swap) | (cos_r & swap);
    let cos = (cos_r & !swap) | (sin_r & swap);
    (
        f32::from_bits(sin ^ ((quadrant & 2) << 30)),
        f32::from_bits(cos ^ ((quadrant.wrapping_add(1) & 2) << 30)),
    )
}

#[cfg(test)]
mod tests;
