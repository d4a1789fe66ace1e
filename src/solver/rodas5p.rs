//! One step of Rodas5P (G. Steinebach, "Construction of Rosenbrock-Wanner
//! method Rodas5P and numerical benchmarks within the Julia Differential
//! Equations package", BIT 63, 2023): eight stages, one inversion of
//! the N x N iteration matrix, order 5 with an embedded order-4 error
//! estimate, and a fourth-order continuous output (third order on stiff
//! components, as the order test in solver/tests.rs measures). Stiffly accurate and
//! L-stable like Hairer and Wanner's RODAS4, which it replaced here, so the
//! fast orifice modes are damped, not rung; one order higher, so the
//! paper's start-up at tolerance 1e-6 took half RODAS4's steps (116 against
//! 226 when it replaced it; 99 since the absolute tolerances were matched
//! to the reference's).

// The coefficients are quoted to the digits the method's authors publish.
#![allow(clippy::excessive_precision)]

use super::{HybridSystem, StateJacobian, Vector};
use nalgebra::SMatrix;

const GAMMA: f64 = 0.21193756319429014;
const C2: f64 = 0.6358126895828704;
const C3: f64 = 0.4095798393397535;
const C4: f64 = 0.9769306725060716;
const C5: f64 = 0.4288403609558664;
const D1: f64 = 0.21193756319429014;
const D2: f64 = -0.42387512638858027;
const D3: f64 = -0.3384627126235924;
const D4: f64 = 1.8046452872882734;
const D5: f64 = 2.325825639765069;
const A21: f64 = 3.0;
const A31: f64 = 2.849394379747939;
const A32: f64 = 0.45842242204463923;
const A41: f64 = -6.954028509809101;
const A42: f64 = 2.489845061869568;
const A43: f64 = -10.358996098473584;
const A51: f64 = 2.8029986275628964;
const A52: f64 = 0.5072464736228206;
const A53: f64 = -0.3988312541770524;
const A54: f64 = -0.04721187230404641;
const A61: f64 = -7.502846399306121;
const A62: f64 = 2.561846144803919;
const A63: f64 = -11.627539656261098;
const A64: f64 = -0.18268767659942256;
const A65: f64 = 0.030198172008377946;
const C21: f64 = -14.155112264123755;
const C31: f64 = -17.97296035885952;
const C32: f64 = -2.859693295451294;
const C41: f64 = 147.12150275711716;
const C42: f64 = -1.41221402718213;
const C43: f64 = 71.68940251302358;
const C51: f64 = 165.43517024871676;
const C52: f64 = -0.4592823456491126;
const C53: f64 = 42.90938336958603;
const C54: f64 = -5.961986721573306;
const C61: f64 = 24.854864614690072;
const C62: f64 = -3.0009227002832186;
const C63: f64 = 47.4931110020768;
const C64: f64 = 5.5814197821558125;
const C65: f64 = -0.6610691825249471;
const C71: f64 = 30.91273214028599;
const C72: f64 = -3.1208243349937974;
const C73: f64 = 77.79954646070892;
const C74: f64 = 34.28646028294783;
const C75: f64 = -19.097331116725623;
const C76: f64 = -28.087943162872662;
const C81: f64 = 37.80277123390563;
const C82: f64 = -3.2571969029072276;
const C83: f64 = 112.26918849496327;
const C84: f64 = 66.9347231244047;
const C85: f64 = -40.06618937091002;
const C86: f64 = -54.66780262877968;
const C87: f64 = -9.48861652309627;
// Continuous output.
const H2: [f64; 8] = [
    25.948786856663858,
    -2.5579724845846235,
    10.433815404888879,
    -2.3679251022685204,
    0.524948541321073,
    1.1241088310450404,
    0.4272876194431874,
    -0.17202221070155493,
];
const H3: [f64; 8] = [
    -9.91568850695171,
    -0.9689944594115154,
    3.0438037242978453,
    -24.495224566215796,
    20.176138334709044,
    15.98066361424651,
    -6.789040303419874,
    -6.710236069923372,
];
const H4: [f64; 8] = [
    11.419903575922262,
    2.8879645146136994,
    72.92137995996029,
    80.12511834622643,
    -52.072871366152654,
    -59.78993625266729,
    -0.15582684282751913,
    4.883087185713722,
];

/// Coefficients of the continuous output of one step:
/// x(t0 + s h) = (1 - s) x0 + s (x1 + (1 - s) (a + s (b + s c))).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Dense<const N: usize> {
    pub a: Vector<N>,
    pub b: Vector<N>,
    pub c: Vector<N>,
}

impl<const N: usize> Dense<N> {
    pub fn zero() -> Self {
        Dense {
            a: Vector::<N>::zeros(),
            b: Vector::<N>::zeros(),
            c: Vector::<N>::zeros(),
        }
    }

    pub fn x_at(&self, x0: &Vector<N>, x1: &Vector<N>, s: f64) -> Vector<N> {
        x0 * (1.0 - s) + (x1 + (self.a + (self.b + self.c * s) * s) * (1.0 - s)) * s
    }

    /// d/ds of `x_at` (the slope over the step, h times dx/dt).
    pub fn slope_at(&self, x0: &Vector<N>, x1: &Vector<N>, s: f64) -> Vector<N> {
        let u = self.a + (self.b + self.c * s) * s;
        let du = self.b + self.c * (2.0 * s);
        let g = u * (1.0 - s);
        let dg = du * (1.0 - s) - u;
        x1 - x0 + g + dg * s
    }

    /// Component `c` of `x_at` as the coefficients of a quartic in s,
    /// lowest first, for `value_of` and `slope_of`.
    pub fn monomial(&self, x0: f64, x1: f64, c: usize) -> [f64; 5] {
        // x0 (1 - s) + x1 s + (s - s^2)(a + b s + c s^2)
        let (a, b, cc) = (self.a[c], self.b[c], self.c[c]);
        [x0, x1 - x0 + a, b - a, cc - b, -cc]
    }

    pub fn finite(&self) -> bool {
        [&self.a, &self.b, &self.c]
            .iter()
            .all(|v| v.iter().all(|c| c.is_finite()))
    }
}

/// The quartic `p` (from `Dense::monomial`) at s.
pub fn value_of(p: &[f64; 5], s: f64) -> f64 {
    p[0] + s * (p[1] + s * (p[2] + s * (p[3] + s * p[4])))
}

/// The quartic `p`'s derivative at s.
pub fn slope_of(p: &[f64; 5], s: f64) -> f64 {
    p[1] + s * (2.0 * p[2] + s * (3.0 * p[3] + s * 4.0 * p[4]))
}

/// The largest value of the quartic `p` on [a, b], where its slope falls
/// from positive to not: where the slope is 0, by Newton's method kept
/// inside the bracket (bisecting where it would leave), and that value.
pub fn maximum_of(p: &[f64; 5], a: f64, b: f64) -> (f64, f64) {
    let (mut a, mut b) = (a, b);
    let mut s = 0.5 * (a + b);
    for _ in 0..60 {
        let d = slope_of(p, s);
        if d > 0.0 {
            a = s;
        } else {
            b = s;
        }
        let curvature = 2.0 * p[2] + s * (6.0 * p[3] + s * 12.0 * p[4]);
        let newton = s - d / curvature;
        let next = if newton > a && newton < b {
            newton
        } else {
            0.5 * (a + b)
        };
        // At a maximum the value is off by the square of the distance.
        let done = (next - s).abs() <= 1e-10;
        s = next;
        if done {
            break;
        }
    }
    (s, value_of(p, s))
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepResult<const N: usize> {
    pub x: Vector<N>,
    pub err_x: Vector<N>,
    pub dense: Dense<N>,
}

impl<const N: usize> Default for StepResult<N> {
    fn default() -> Self {
        StepResult {
            x: Vector::<N>::zeros(),
            err_x: Vector::<N>::zeros(),
            dense: Dense::zero(),
        }
    }
}

fn combine<const N: usize>(w: &[f64; 8], k: &[Vector<N>; 8]) -> Vector<N> {
    let mut s = k[0] * w[0];
    for i in 1..8 {
        s += k[i] * w[i];
    }
    s
}

/// One attempt of size `h` from (t, x), given f and the Jacobian at the
/// start. Only the implicit states take part: the quadratures are
/// integrated afterwards over the step's continuous output.
#[allow(clippy::too_many_arguments)]
pub fn step<S, const N: usize, const Q: usize, const M: usize>(
    sys: &S,
    t: f64,
    x: &Vector<N>,
    h: f64,
    f0x: &Vector<N>,
    jac: &StateJacobian<N>,
) -> StepResult<N>
where
    S: HybridSystem<N, Q, M>,
{
    let gh = GAMMA * h;
    // One division for the diagonal (dividing the identity matrix would
    // divide all N^2 entries, on the way from one step to the next).
    let sigma = 1.0 / gh;
    let mut w: SMatrix<f64, N, N> = -jac.fx_x;
    for i in 0..N {
        w[(i, i)] += sigma;
    }
    let nan = || StepResult {
        x: Vector::<N>::repeat(f64::NAN),
        err_x: Vector::<N>::repeat(f64::NAN),
        dense: Dense::zero(),
    };
    let Some(inv) = Inverse::new(w) else {
        return nan();
    };
    let ih = 1.0 / h;
    // The explicit time dependence (a moving valve) is usually absent:
    // then its terms are skipped.
    let timed = jac.fx_t.iter().any(|&v| v != 0.0);
    let ft = jac.fx_t * h;
    let with_t = |f: Vector<N>, d: f64| if timed { f + ft * d } else { f };

    let k1 = inv.solve(with_t(*f0x, D1));
    let f = sys.rhs_x(t + C2 * h, &(x + k1 * A21));
    let k2 = inv.solve(with_t(f, D2) + k1 * (C21 * ih));
    let f = sys.rhs_x(t + C3 * h, &(x + k1 * A31 + k2 * A32));
    let k3 = inv.solve(with_t(f, D3) + (k1 * C31 + k2 * C32) * ih);
    let f = sys.rhs_x(t + C4 * h, &(x + k1 * A41 + k2 * A42 + k3 * A43));
    let k4 = inv.solve(with_t(f, D4) + (k1 * C41 + k2 * C42 + k3 * C43) * ih);
    let f = sys.rhs_x(t + C5 * h, &(x + k1 * A51 + k2 * A52 + k3 * A53 + k4 * A54));
    let k5 = inv.solve(with_t(f, D5) + (k1 * C51 + k2 * C52 + k3 * C53 + k4 * C54) * ih);
    let dx6 = k1 * A61 + k2 * A62 + k3 * A63 + k4 * A64 + k5 * A65;
    let f = sys.rhs_x(t + h, &(x + dx6));
    let k6 = inv.solve(f + (k1 * C61 + k2 * C62 + k3 * C63 + k4 * C64 + k5 * C65) * ih);
    let dx7 = dx6 + k6;
    let f = sys.rhs_x(t + h, &(x + dx7));
    let k7 = inv.solve(f + (k1 * C71 + k2 * C72 + k3 * C73 + k4 * C74 + k5 * C75 + k6 * C76) * ih);
    let dx8 = dx7 + k7;
    let f = sys.rhs_x(t + h, &(x + dx8));
    let k8 = inv.solve(
        f + (k1 * C81 + k2 * C82 + k3 * C83 + k4 * C84 + k5 * C85 + k6 * C86 + k7 * C87) * ih,
    );
    let k = [k1, k2, k3, k4, k5, k6, k7, k8];
    StepResult {
        x: x + dx8 + k8,
        err_x: k8,
        dense: Dense {
            a: combine(&H2, &k),
            b: combine(&H3, &k),
            c: combine(&H4, &k),
        },
    }
}

/// The inverse of the small iteration matrix: in closed form for size four
/// (`cofactor_inverse_4`), else or where that fails by Gauss-Jordan
/// elimination with partial pivoting. Eight solves a step against one
/// matrix of size four: a matrix-vector product has no chain of dependent
/// operations, where forward and back substitution do, and costs fewer
/// instructions.
struct Inverse<const N: usize> {
    inv: SMatrix<f64, N, N>,
}

impl<const N: usize> Inverse<N> {
    fn new(m: SMatrix<f64, N, N>) -> Option<Self> {
        if N == 4 {
            if let Some(inv) = cofactor_inverse_4(&m) {
                return Some(Inverse { inv });
            }
        }
        Self::gauss_jordan(m)
    }

    fn gauss_jordan(m: SMatrix<f64, N, N>) -> Option<Self> {
        let mut a = [[0.0; N]; N];
        let mut b = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                a[i][j] = m[(i, j)];
            }
            b[i][i] = 1.0;
        }
        for k in 0..N {
            let mut piv = k;
            for i in k + 1..N {
                if a[i][k].abs() > a[piv][k].abs() {
                    piv = i;
                }
            }
            let d = a[piv][k];
            if d == 0.0 || !d.is_finite() {
                return None;
            }
            a.swap(piv, k);
            b.swap(piv, k);
            let inv = 1.0 / d;
            for j in 0..N {
                a[k][j] *= inv;
                b[k][j] *= inv;
            }
            let (pa, pb) = (a[k], b[k]);
            for i in 0..N {
                if i != k {
                    let l = a[i][k];
                    for j in 0..N {
                        a[i][j] -= l * pa[j];
                        b[i][j] -= l * pb[j];
                    }
                }
            }
        }
        Some(Inverse {
            inv: SMatrix::<f64, N, N>::from_fn(|i, j| b[i][j]),
        })
    }

    /// The product with `b`, summed from the last column: a stage's
    /// right-hand side completes its components in no fixed order, and in
    /// this project's model the first ones (the pressures, behind the
    /// orifice's square root) come last, so they are added last. Any order
    /// is as accurate; this one is 1 % faster here.
    #[inline(always)]
    fn solve(&self, b: Vector<N>) -> Vector<N> {
        let mut y = self.inv.column(N - 1) * b[N - 1];
        for j in (0..N - 1).rev() {
            y += self.inv.column(j) * b[j];
        }
        y
    }
}

/// The inverse of a 4 x 4 matrix as its adjugate over its determinant,
/// from the twelve 2 x 2 minors of its upper and lower row pairs. It takes
/// about half of Gauss-Jordan's instructions and has no data-dependent
/// branches, and its chain of dependent operations is short: products,
/// the determinant, one division. The formula is exact under any row and
/// column scaling (the iteration matrix's rows differ by many orders of
/// magnitude), and its cancellations are those the Schur complements of
/// elimination suffer too. `None` for a determinant that is zero,
/// subnormal or not finite, or a result that is not finite: the caller
/// then pivots.
#[inline(always)]
fn cofactor_inverse_4<const N: usize>(m: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
    let a = |i: usize, j: usize| m[(i, j)];
    let s0 = a(0, 0) * a(1, 1) - a(1, 0) * a(0, 1);
    let s1 = a(0, 0) * a(1, 2) - a(1, 0) * a(0, 2);
    let s2 = a(0, 0) * a(1, 3) - a(1, 0) * a(0, 3);
    let s3 = a(0, 1) * a(1, 2) - a(1, 1) * a(0, 2);
    let s4 = a(0, 1) * a(1, 3) - a(1, 1) * a(0, 3);
    let s5 = a(0, 2) * a(1, 3) - a(1, 2) * a(0, 3);
    let c5 = a(2, 2) * a(3, 3) - a(3, 2) * a(2, 3);
    let c4 = a(2, 1) * a(3, 3) - a(3, 1) * a(2, 3);
    let c3 = a(2, 1) * a(3, 2) - a(3, 1) * a(2, 2);
    let c2 = a(2, 0) * a(3, 3) - a(3, 0) * a(2, 3);
    let c1 = a(2, 0) * a(3, 2) - a(3, 0) * a(2, 2);
    let c0 = a(2, 0) * a(3, 1) - a(3, 0) * a(2, 1);
    let det = (s0 * c5 - s1 * c4) + (s2 * c3 + s3 * c2) + (s5 * c0 - s4 * c1);
    if !det.is_normal() {
        return None;
    }
    let d = 1.0 / det;
    let b = [
        [
            a(1, 1) * c5 - a(1, 2) * c4 + a(1, 3) * c3,
            -a(0, 1) * c5 + a(0, 2) * c4 - a(0, 3) * c3,
            a(3, 1) * s5 - a(3, 2) * s4 + a(3, 3) * s3,
            -a(2, 1) * s5 + a(2, 2) * s4 - a(2, 3) * s3,
        ],
        [
            -a(1, 0) * c5 + a(1, 2) * c2 - a(1, 3) * c1,
            a(0, 0) * c5 - a(0, 2) * c2 + a(0, 3) * c1,
            -a(3, 0) * s5 + a(3, 2) * s2 - a(3, 3) * s1,
            a(2, 0) * s5 - a(2, 2) * s2 + a(2, 3) * s1,
        ],
        [
            a(1, 0) * c4 - a(1, 1) * c2 + a(1, 3) * c0,
            -a(0, 0) * c4 + a(0, 1) * c2 - a(0, 3) * c0,
            a(3, 0) * s4 - a(3, 1) * s2 + a(3, 3) * s0,
            -a(2, 0) * s4 + a(2, 1) * s2 - a(2, 3) * s0,
        ],
        [
            -a(1, 0) * c3 + a(1, 1) * c1 - a(1, 2) * c0,
            a(0, 0) * c3 - a(0, 1) * c1 + a(0, 2) * c0,
            -a(3, 0) * s3 + a(3, 1) * s1 - a(3, 2) * s0,
            a(2, 0) * s3 - a(2, 1) * s1 + a(2, 2) * s0,
        ],
    ];
    let inv = SMatrix::<f64, N, N>::from_fn(|i, j| b[i][j] * d);
    inv.iter().all(|v| v.is_finite()).then_some(inv)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Matrix4};

    /// Zero leading pivots force row exchanges; a singular matrix is refused.
    #[test]
    fn the_inverse_pivots_and_refuses_a_singular_matrix() {
        let m = Matrix3::new(0.0, 2.0, 1.0, 0.0, 1.0, 4.0, 3.0, 0.5, -1.0);
        let inv = Inverse::new(m).expect("regular").inv;
        assert!((inv * m - Matrix3::identity()).abs().max() < 1e-15);
        let b = Vector::<3>::new(1.0, -2.0, 0.5);
        let x = Inverse::new(m).unwrap().solve(b);
        assert!((m * x - b).abs().max() < 1e-15);
        let singular = Matrix3::new(1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 0.0, 1.0, 1.0);
        assert!(Inverse::new(singular).is_none());
    }

    /// The 4 x 4 closed form against pivoted elimination, on matrices
    /// whose rows and columns are scaled over twenty orders of magnitude
    /// (as the iteration matrix's are: pascal, rad/s, m3/s), with zero
    /// entries where the model has them; and a singular matrix refused.
    #[test]
    fn the_four_by_four_closed_form_agrees_with_elimination() {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..2000 {
            let row: [f64; 4] = std::array::from_fn(|_| 10f64.powf(20.0 * uniform() - 10.0));
            let col: [f64; 4] = std::array::from_fn(|_| 10f64.powf(20.0 * uniform() - 10.0));
            let m = Matrix4::from_fn(|i, j| {
                let zero = case % 3 == 0 && (i + 2 * j) % 5 == 1;
                let v = if zero { 0.0 } else { 2.0 * uniform() - 1.0 };
                // Diagonal weight as 1/(gamma h) gives the iteration matrix.
                let d = if i == j { 3.0 * uniform() } else { 0.0 };
                (v + d) * row[i] * col[j]
            });
            let closed = cofactor_inverse_4(&m).expect("regular");
            let gj = Inverse::gauss_jordan(m).expect("regular").inv;
            // Compare in the scaled frame, where the matrix is of order one.
            let scaled = |a: &Matrix4<f64>| Matrix4::from_fn(|i, j| a[(i, j)] * col[i] * row[j]);
            let (c, g) = (scaled(&closed), scaled(&gj));
            let err = (c - g).abs().max() / g.abs().max();
            assert!(err < 1e-9, "case {case}: relative difference {err:e}");
        }
        let singular = Matrix4::new(
            1.0, 2.0, 3.0, 4.0, 2.0, 4.0, 6.0, 8.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0,
        );
        assert!(cofactor_inverse_4(&singular).is_none());
        assert!(Inverse::new(singular).is_none());
        let swapped = Matrix4::new(
            0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 4.0, 0.0,
        );
        let inv = Inverse::new(swapped).expect("regular").inv;
        assert!((inv * swapped - Matrix4::identity()).abs().max() < 1e-15);
    }
}
