//! One step of RODAS4 (Hairer and Wanner, Solving ODEs II, section IV.7):
//! six stages, one LU decomposition of the N x N iteration matrix, an
//! embedded third-order error estimate and a third-order continuous output.
//! Stiffly accurate and L-stable, so the fast orifice modes are damped, not
//! rung.

// The coefficients are quoted to the digits Hairer and Wanner publish.
#![allow(clippy::excessive_precision)]

use super::{HybridSystem, Jacobian, Vector};
use nalgebra::SMatrix;

const GAMMA: f64 = 0.25;
const C2: f64 = 0.386;
const C3: f64 = 0.21;
const C4: f64 = 0.63;
const D1: f64 = 0.25;
const D2: f64 = -0.1043;
const D3: f64 = 0.1035;
const D4: f64 = -0.3620000000000023e-01;
const A21: f64 = 0.1544e+01;
const A31: f64 = 0.9466785280815826;
const A32: f64 = 0.2557011698983284;
const A41: f64 = 0.3314825187068521e+01;
const A42: f64 = 0.2896124015972201e+01;
const A43: f64 = 0.9986419139977817;
const A51: f64 = 0.1221224509226641e+01;
const A52: f64 = 0.6019134481288629e+01;
const A53: f64 = 0.1253708332932087e+02;
const A54: f64 = -0.6878860361058950;
const C21: f64 = -0.56688e+01;
const C31: f64 = -0.2430093356833875e+01;
const C32: f64 = -0.2063599157091915;
const C41: f64 = -0.1073529058151375;
const C42: f64 = -0.9594562251023355e+01;
const C43: f64 = -0.2047028614809616e+02;
const C51: f64 = 0.7496443313967647e+01;
const C52: f64 = -0.1024680431464352e+02;
const C53: f64 = -0.3399990352819905e+02;
const C54: f64 = 0.1170890893206160e+02;
const C61: f64 = 0.8083246795921522e+01;
const C62: f64 = -0.7981132988064893e+01;
const C63: f64 = -0.3152159432874371e+02;
const C64: f64 = 0.1631930543123136e+02;
const C65: f64 = -0.6058818238834054e+01;
// Continuous output.
const E21: f64 = 0.1012623508344586e+02;
const E22: f64 = -0.7487995877610167e+01;
const E23: f64 = -0.3480091861555747e+02;
const E24: f64 = -0.7992771707568823e+01;
const E25: f64 = 0.1025137723295662e+01;
const E31: f64 = -0.6762803392801253;
const E32: f64 = 0.6087714651680015e+01;
const E33: f64 = 0.1643084320892478e+02;
const E34: f64 = 0.2476722511418386e+02;
const E35: f64 = -0.6594389125716872e+01;

/// Coefficients of the continuous output of one step:
/// y(t0 + s h) = (1 - s) y0 + s (y1 + (1 - s) (a + s b)).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Dense<const N: usize, const Q: usize> {
    pub ax: Vector<N>,
    pub bx: Vector<N>,
    pub aq: Vector<Q>,
    pub bq: Vector<Q>,
}

impl<const N: usize, const Q: usize> Dense<N, Q> {
    pub fn x_at(&self, x0: &Vector<N>, x1: &Vector<N>, s: f64) -> Vector<N> {
        x0 * (1.0 - s) + (x1 + (self.ax + self.bx * s) * (1.0 - s)) * s
    }
    pub fn q_at(&self, q0: &Vector<Q>, q1: &Vector<Q>, s: f64) -> Vector<Q> {
        q0 * (1.0 - s) + (q1 + (self.aq + self.bq * s) * (1.0 - s)) * s
    }
}

pub struct StepResult<const N: usize, const Q: usize> {
    pub x: Vector<N>,
    pub q: Vector<Q>,
    pub err_x: Vector<N>,
    pub err_q: Vector<Q>,
    pub dense: Dense<N, Q>,
}

impl<const N: usize, const Q: usize> StepResult<N, Q> {
    pub fn finite(&self) -> bool {
        self.x.iter().chain(self.q.iter()).all(|v| v.is_finite())
    }
}

/// One attempt of size `h` from (t, x, q), given f and the Jacobian at the
/// start. The quadrature rows of the iteration matrix are
/// [-h gamma fq_x, I], so their stage increments follow from the state
/// increments without enlarging the LU decomposition.
#[allow(clippy::too_many_arguments)]
pub fn step<S, const N: usize, const Q: usize, const M: usize>(
    sys: &S,
    t: f64,
    x: &Vector<N>,
    q: &Vector<Q>,
    h: f64,
    f0x: &Vector<N>,
    f0q: &Vector<Q>,
    jac: &Jacobian<N, Q>,
) -> StepResult<N, Q>
where
    S: HybridSystem<N, Q, M>,
{
    let gh = GAMMA * h;
    let w: SMatrix<f64, N, N> = SMatrix::<f64, N, N>::identity() / gh - jac.fx_x;
    let lu = Lu::new(w);
    let nan = || StepResult {
        x: Vector::<N>::repeat(f64::NAN),
        q: Vector::<Q>::repeat(f64::NAN),
        err_x: Vector::<N>::repeat(f64::NAN),
        err_q: Vector::<Q>::repeat(f64::NAN),
        dense: Dense {
            ax: Vector::<N>::zeros(),
            bx: Vector::<N>::zeros(),
            aq: Vector::<Q>::zeros(),
            bq: Vector::<Q>::zeros(),
        },
    };
    let solve = |rx: Vector<N>, rq: Vector<Q>| -> Option<(Vector<N>, Vector<Q>)> {
        let kx = lu.as_ref()?.solve(rx);
        let kq = (rq + mul(&jac.fq_x, &kx)) * gh;
        Some((kx, kq))
    };
    let ih = 1.0 / h;

    let Some((k1x, k1q)) = solve(f0x + jac.fx_t * (h * D1), f0q + jac.fq_t * (h * D1)) else {
        return nan();
    };

    let u = x + k1x * A21;
    let (fx, fq) = sys.rhs(t + C2 * h, &u);
    let Some((k2x, k2q)) = solve(
        fx + jac.fx_t * (h * D2) + k1x * (C21 * ih),
        fq + jac.fq_t * (h * D2) + k1q * (C21 * ih),
    ) else {
        return nan();
    };

    let u = x + k1x * A31 + k2x * A32;
    let (fx, fq) = sys.rhs(t + C3 * h, &u);
    let Some((k3x, k3q)) = solve(
        fx + jac.fx_t * (h * D3) + (k1x * C31 + k2x * C32) * ih,
        fq + jac.fq_t * (h * D3) + (k1q * C31 + k2q * C32) * ih,
    ) else {
        return nan();
    };

    let u = x + k1x * A41 + k2x * A42 + k3x * A43;
    let (fx, fq) = sys.rhs(t + C4 * h, &u);
    let Some((k4x, k4q)) = solve(
        fx + jac.fx_t * (h * D4) + (k1x * C41 + k2x * C42 + k3x * C43) * ih,
        fq + jac.fq_t * (h * D4) + (k1q * C41 + k2q * C42 + k3q * C43) * ih,
    ) else {
        return nan();
    };

    let dx5 = k1x * A51 + k2x * A52 + k3x * A53 + k4x * A54;
    let dq5 = k1q * A51 + k2q * A52 + k3q * A53 + k4q * A54;
    let (fx, fq) = sys.rhs(t + h, &(x + dx5));
    let Some((k5x, k5q)) = solve(
        fx + (k1x * C51 + k2x * C52 + k3x * C53 + k4x * C54) * ih,
        fq + (k1q * C51 + k2q * C52 + k3q * C53 + k4q * C54) * ih,
    ) else {
        return nan();
    };

    let dx6 = dx5 + k5x;
    let dq6 = dq5 + k5q;
    let (fx, fq) = sys.rhs(t + h, &(x + dx6));
    let Some((k6x, k6q)) = solve(
        fx + (k1x * C61 + k2x * C62 + k3x * C63 + k4x * C64 + k5x * C65) * ih,
        fq + (k1q * C61 + k2q * C62 + k3q * C63 + k4q * C64 + k5q * C65) * ih,
    ) else {
        return nan();
    };

    StepResult {
        x: x + dx6 + k6x,
        q: q + dq6 + k6q,
        err_x: k6x,
        err_q: k6q,
        dense: Dense {
            ax: k1x * E21 + k2x * E22 + k3x * E23 + k4x * E24 + k5x * E25,
            bx: k1x * E31 + k2x * E32 + k3x * E33 + k4x * E34 + k5x * E35,
            aq: k1q * E21 + k2q * E22 + k3q * E23 + k4q * E24 + k5q * E25,
            bq: k1q * E31 + k2q * E32 + k3q * E33 + k4q * E34 + k5q * E35,
        },
    }
}

/// `a x` for a Q x N matrix: spelled out because nalgebra's generic
/// products need dimension bounds that const generics cannot state here.
fn mul<const Q: usize, const N: usize>(a: &SMatrix<f64, Q, N>, x: &Vector<N>) -> Vector<Q> {
    let mut y = Vector::<Q>::zeros();
    for i in 0..Q {
        let mut s = 0.0;
        for j in 0..N {
            s += a[(i, j)] * x[j];
        }
        y[i] = s;
    }
    y
}

/// LU decomposition with partial pivoting of a small fixed-size matrix,
/// on the stack.
struct Lu<const N: usize> {
    lu: SMatrix<f64, N, N>,
    perm: [usize; N],
    /// Reciprocals of the pivots: six solves a step multiply instead of divide.
    inv_diag: [f64; N],
}

impl<const N: usize> Lu<N> {
    fn new(mut a: SMatrix<f64, N, N>) -> Option<Self> {
        let mut perm = [0usize; N];
        for (i, p) in perm.iter_mut().enumerate() {
            *p = i;
        }
        for k in 0..N {
            let mut piv = k;
            for i in k + 1..N {
                if a[(i, k)].abs() > a[(piv, k)].abs() {
                    piv = i;
                }
            }
            let d = a[(piv, k)];
            if d == 0.0 || !d.is_finite() {
                return None;
            }
            if piv != k {
                a.swap_rows(piv, k);
                perm.swap(piv, k);
            }
            for i in k + 1..N {
                let l = a[(i, k)] / d;
                a[(i, k)] = l;
                for j in k + 1..N {
                    a[(i, j)] -= l * a[(k, j)];
                }
            }
        }
        let mut inv_diag = [0.0; N];
        for (k, d) in inv_diag.iter_mut().enumerate() {
            *d = 1.0 / a[(k, k)];
        }
        Some(Lu {
            lu: a,
            perm,
            inv_diag,
        })
    }

    fn solve(&self, b: Vector<N>) -> Vector<N> {
        let mut y = Vector::<N>::zeros();
        for i in 0..N {
            let mut s = b[self.perm[i]];
            for j in 0..i {
                s -= self.lu[(i, j)] * y[j];
            }
            y[i] = s;
        }
        for i in (0..N).rev() {
            let mut s = y[i];
            for j in i + 1..N {
                s -= self.lu[(i, j)] * y[j];
            }
            y[i] = s * self.inv_diag[i];
        }
        y
    }
}
