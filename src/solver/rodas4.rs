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
/// x(t0 + s h) = (1 - s) x0 + s (x1 + (1 - s) (a + s b)).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Dense<const N: usize> {
    pub ax: Vector<N>,
    pub bx: Vector<N>,
}

impl<const N: usize> Dense<N> {
    pub fn x_at(&self, x0: &Vector<N>, x1: &Vector<N>, s: f64) -> Vector<N> {
        x0 * (1.0 - s) + (x1 + (self.ax + self.bx * s) * (1.0 - s)) * s
    }
}

pub struct StepResult<const N: usize> {
    pub x: Vector<N>,
    pub err_x: Vector<N>,
    pub dense: Dense<N>,
}

impl<const N: usize> StepResult<N> {
    pub fn finite(&self) -> bool {
        self.x.iter().all(|v| v.is_finite())
    }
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
    jac: &Jacobian<N, Q>,
) -> StepResult<N>
where
    S: HybridSystem<N, Q, M>,
{
    let gh = GAMMA * h;
    let w: SMatrix<f64, N, N> = SMatrix::<f64, N, N>::identity() / gh - jac.fx_x;
    let nan = || StepResult {
        x: Vector::<N>::repeat(f64::NAN),
        err_x: Vector::<N>::repeat(f64::NAN),
        dense: Dense {
            ax: Vector::<N>::zeros(),
            bx: Vector::<N>::zeros(),
        },
    };
    let Some(lu) = Lu::new(w) else {
        return nan();
    };
    let ih = 1.0 / h;

    let k1 = lu.solve(f0x + jac.fx_t * (h * D1));
    let f = sys.rhs_x(t + C2 * h, &(x + k1 * A21));
    let k2 = lu.solve(f + jac.fx_t * (h * D2) + k1 * (C21 * ih));
    let f = sys.rhs_x(t + C3 * h, &(x + k1 * A31 + k2 * A32));
    let k3 = lu.solve(f + jac.fx_t * (h * D3) + (k1 * C31 + k2 * C32) * ih);
    let f = sys.rhs_x(t + C4 * h, &(x + k1 * A41 + k2 * A42 + k3 * A43));
    let k4 = lu.solve(f + jac.fx_t * (h * D4) + (k1 * C41 + k2 * C42 + k3 * C43) * ih);
    let dx5 = k1 * A51 + k2 * A52 + k3 * A53 + k4 * A54;
    let f = sys.rhs_x(t + h, &(x + dx5));
    let k5 = lu.solve(f + (k1 * C51 + k2 * C52 + k3 * C53 + k4 * C54) * ih);
    let dx6 = dx5 + k5;
    let f = sys.rhs_x(t + h, &(x + dx6));
    let k6 = lu.solve(f + (k1 * C61 + k2 * C62 + k3 * C63 + k4 * C64 + k5 * C65) * ih);

    StepResult {
        x: x + dx6 + k6,
        err_x: k6,
        dense: Dense {
            ax: k1 * E21 + k2 * E22 + k3 * E23 + k4 * E24 + k5 * E25,
            bx: k1 * E31 + k2 * E32 + k3 * E33 + k4 * E34 + k5 * E35,
        },
    }
}

/// LU decomposition with partial pivoting of a small fixed-size matrix,
/// on the stack, in plain arrays (so the fixed loop bounds let the compiler
/// drop the index checks).
struct Lu<const N: usize> {
    /// Row i of L (below the diagonal) and U (on and above it).
    lu: [[f64; N]; N],
    perm: [usize; N],
    /// Reciprocals of the pivots: six solves a step multiply instead of divide.
    inv_diag: [f64; N],
}

impl<const N: usize> Lu<N> {
    fn new(m: SMatrix<f64, N, N>) -> Option<Self> {
        let mut a = [[0.0; N]; N];
        for (i, row) in a.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = m[(i, j)];
            }
        }
        let mut perm = [0usize; N];
        for (i, p) in perm.iter_mut().enumerate() {
            *p = i;
        }
        let mut inv_diag = [0.0; N];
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
            perm.swap(piv, k);
            let inv = 1.0 / d;
            inv_diag[k] = inv;
            let pivot_row = a[k];
            for row in a.iter_mut().skip(k + 1) {
                let l = row[k] * inv;
                row[k] = l;
                for j in k + 1..N {
                    row[j] -= l * pivot_row[j];
                }
            }
        }
        Some(Lu {
            lu: a,
            perm,
            inv_diag,
        })
    }

    fn solve(&self, b: Vector<N>) -> Vector<N> {
        let mut y = [0.0; N];
        for i in 0..N {
            let s: f64 = self.lu[i][..i]
                .iter()
                .zip(&y[..i])
                .map(|(l, v)| l * v)
                .sum();
            y[i] = b[self.perm[i]] - s;
        }
        for i in (0..N).rev() {
            let s: f64 = self.lu[i][i + 1..]
                .iter()
                .zip(&y[i + 1..])
                .map(|(u, v)| u * v)
                .sum();
            y[i] = (y[i] - s) * self.inv_diag[i];
        }
        Vector::<N>::from(y)
    }
}
