//! A generic integrator for stiff hybrid systems: an embedded Rosenbrock
//! method of order 4(3) (Hairer and Wanner's RODAS4 coefficients) with step
//! size control, continuous output and located state events.
//!
//! The solver knows nothing of the physics. A system has `N` implicit states
//! `x`, `Q` quadratures `q` (components whose derivative depends on `t` and
//! `x` only: they ride along explicitly and never enlarge the linear solve)
//! and `M` event indicators whose sign the current discrete mode says must
//! not change. Everything lives in fixed-size nalgebra arrays: a step
//! allocates nothing.

mod rodas4;

use nalgebra::{SMatrix, SVector};
pub use rodas4::Dense;

pub type Vector<const N: usize> = SVector<f64, N>;

/// Partial derivatives of the right-hand side at (t, x).
#[derive(Clone, Copy, Debug)]
pub struct Jacobian<const N: usize, const Q: usize> {
    pub fx_x: SMatrix<f64, N, N>,
    pub fq_x: SMatrix<f64, Q, N>,
    pub fx_t: Vector<N>,
    pub fq_t: Vector<Q>,
}

/// How an event indicator is watched in the current mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Watch {
    /// The indicator fires when it becomes positive.
    Rising,
    /// The indicator fires when it becomes negative.
    Falling,
    Off,
}

impl Watch {
    fn sign(self) -> f64 {
        match self {
            Watch::Rising => 1.0,
            Watch::Falling => -1.0,
            Watch::Off => 0.0,
        }
    }
}

pub trait HybridSystem<const N: usize, const Q: usize, const M: usize> {
    /// The discrete state (which side of each switching the system is on).
    type Mode: Copy;
    fn mode(&self) -> Self::Mode;
    /// Derivatives of the states and of the quadratures, in the current mode.
    fn rhs(&self, t: f64, x: &Vector<N>) -> (Vector<N>, Vector<Q>);
    /// The exact Jacobian of `rhs` in the current mode.
    fn jacobian(&self, t: f64, x: &Vector<N>) -> Jacobian<N, Q>;
    /// Event indicators, scaled to be of order one.
    fn indicators(&self, t: f64, x: &Vector<N>) -> Vector<M>;
    fn watch(&self) -> [Watch; M];
    /// Switch the mode for indicator `k` at time `t`; may re-initialise `x`.
    fn switch(&mut self, k: usize, t: f64, x: &mut Vector<N>);
}

/// Work counters, cumulative over the integrator's life.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Stats {
    pub steps: u64,
    pub rejected: u64,
    pub rhs_evals: u64,
    pub jacobian_evals: u64,
    pub events: u64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SolverError {
    /// The error test could not be met with a step above the minimum.
    StepTooSmall { t: f64, h: f64 },
    /// More internal steps than `max_steps` in one call.
    TooManySteps { t: f64 },
    /// Modes keep switching without time advancing.
    Chattering { t: f64, indicator: usize },
    /// A state became NaN or infinite.
    NotFinite { t: f64 },
}

impl SolverError {
    pub fn time(&self) -> f64 {
        match *self {
            SolverError::StepTooSmall { t, .. }
            | SolverError::TooManySteps { t }
            | SolverError::Chattering { t, .. }
            | SolverError::NotFinite { t } => t,
        }
    }
}

impl std::fmt::Display for SolverError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SolverError::StepTooSmall { t, h } => write!(
                f,
                "the integrator could not meet its tolerance at t = {t} s (step size fell to {h:e} s)"
            ),
            SolverError::TooManySteps { t } => {
                write!(f, "the integrator exceeded its step budget at t = {t} s")
            }
            SolverError::Chattering { t, indicator } => write!(
                f,
                "event indicator {indicator} keeps switching without time advancing at t = {t} s"
            ),
            SolverError::NotFinite { t } => {
                write!(f, "the state became NaN or infinite at t = {t} s")
            }
        }
    }
}

/// The whole integrator state: plain data, so an FMU state is a copy of it.
///
/// The integrator runs ahead of the communication points: it steps freely
/// (never shortening a step to land on a communication point) and answers
/// for any time inside its last step from the continuous output. `t`, `x`,
/// `q` are where it has reached; `[t_a, t]` is the last step.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Integrator<const N: usize, const Q: usize, Mo> {
    pub rtol: f64,
    pub atol_x: Vector<N>,
    pub atol_q: Vector<Q>,
    /// Step size for the next step; 0 lets the integrator choose one.
    pub h: f64,
    pub h_min: f64,
    /// Most steps one `advance_to` may take.
    pub max_steps: u64,
    err_old: f64,
    h_old: f64,
    first: bool,
    rejected_last: bool,
    pub stats: Stats,
    pub t: f64,
    pub x: Vector<N>,
    pub q: Vector<Q>,
    pub t_a: f64,
    x_a: Vector<N>,
    q_a: Vector<Q>,
    /// The step's end as the method computed it, before any switching there.
    x_b: Vector<N>,
    q_b: Vector<Q>,
    dense: Dense<N, Q>,
    /// The mode in force inside the last step.
    mode_a: Mo,
    /// The derivatives at (t, x), kept from the error check for the next step.
    fx: Vector<N>,
    fq: Vector<Q>,
    f_valid: bool,
}

/// The state at a time inside the integrator's last step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample<const N: usize, const Q: usize, Mo> {
    pub x: Vector<N>,
    pub q: Vector<Q>,
    /// The mode in force there; `None` at the integrator's own time, where
    /// the system's current mode holds.
    pub mode: Option<Mo>,
}

/// Indicator values below this (they are of order one) count as zero when
/// deciding whether a freshly switched mode is already inconsistent, so a
/// mode switched at a located root is not switched straight back.
const DEADBAND: f64 = 1e-9;
const MAX_SWITCHES_AT_ONE_TIME: u32 = 16;

impl<const N: usize, const Q: usize, Mo: Copy> Integrator<N, Q, Mo> {
    pub fn new(
        rtol: f64,
        atol_x: Vector<N>,
        atol_q: Vector<Q>,
        t: f64,
        x: Vector<N>,
        q: Vector<Q>,
        mode: Mo,
    ) -> Self {
        let zero_n = Vector::<N>::zeros();
        let zero_q = Vector::<Q>::zeros();
        Integrator {
            rtol,
            atol_x,
            atol_q,
            h: 0.0,
            h_min: 1e-14,
            max_steps: 1_000_000,
            err_old: 1.0,
            h_old: 0.0,
            first: true,
            rejected_last: false,
            stats: Stats::default(),
            t,
            x,
            q,
            t_a: t,
            x_a: x,
            q_a: q,
            x_b: x,
            q_b: q,
            dense: Dense {
                ax: zero_n,
                bx: zero_n,
                aq: zero_q,
                bq: zero_q,
            },
            mode_a: mode,
            fx: zero_n,
            fq: zero_q,
            f_valid: false,
        }
    }

    /// Start again from (t, x, q) in `mode`, keeping the step size but
    /// forgetting the error history and the last step: where the
    /// right-hand side jumps (an input change).
    pub fn reset(&mut self, t: f64, x: Vector<N>, q: Vector<Q>, mode: Mo) {
        let keep = (
            self.rtol,
            self.atol_x,
            self.atol_q,
            self.h,
            self.h_min,
            self.max_steps,
            self.stats,
        );
        *self = Self::new(keep.0, keep.1, keep.2, t, x, q, mode);
        (self.h, self.h_min, self.max_steps, self.stats) = (keep.3, keep.4, keep.5, keep.6);
    }

    /// The state at `t`, which must lie in the last step `[t_a, self.t]`.
    pub fn sample(&self, t: f64) -> Sample<N, Q, Mo> {
        if t >= self.t {
            return Sample {
                x: self.x,
                q: self.q,
                mode: None,
            };
        }
        let span = self.t - self.t_a;
        let s = if span > 0.0 {
            ((t - self.t_a) / span).clamp(0.0, 1.0)
        } else {
            1.0
        };
        Sample {
            x: self.dense.x_at(&self.x_a, &self.x_b, s),
            q: self.dense.q_at(&self.q_a, &self.q_b, s),
            mode: Some(self.mode_a),
        }
    }

    /// Checks the fields of an integrator state that came from outside.
    pub fn validate(&self) -> Result<(), String> {
        let ok = |x: f64| x.is_finite() && x >= 0.0;
        if !(ok(self.rtol) && self.rtol > 0.0) {
            return Err("relative tolerance".into());
        }
        if !self
            .atol_x
            .iter()
            .chain(self.atol_q.iter())
            .all(|&a| ok(a) && a > 0.0)
        {
            return Err("absolute tolerances".into());
        }
        if !(ok(self.h) && ok(self.h_min) && ok(self.h_old) && ok(self.err_old)) {
            return Err("step size history".into());
        }
        if self.max_steps == 0 {
            return Err("step budget".into());
        }
        let d = &self.dense;
        let finite = [&self.x, &self.x_a, &self.x_b, &d.ax, &d.bx, &self.fx]
            .iter()
            .all(|v| v.iter().all(|c| c.is_finite()))
            && [&self.q, &self.q_a, &self.q_b, &d.aq, &d.bq, &self.fq]
                .iter()
                .all(|v| v.iter().all(|c| c.is_finite()));
        if !finite || !self.t.is_finite() || !self.t_a.is_finite() || self.t_a > self.t {
            return Err("last step".into());
        }
        Ok(())
    }

    /// Forget the error history: the next step starts afresh.
    pub fn restart(&mut self) {
        self.first = true;
        self.rejected_last = false;
    }

    /// Reciprocal error weights 1 / (atol + rtol max(|y0|, |y1|)) of a step.
    fn weights(
        &self,
        x0: &Vector<N>,
        x1: &Vector<N>,
        q0: &Vector<Q>,
        q1: &Vector<Q>,
    ) -> (Vector<N>, Vector<Q>) {
        let mut wx = Vector::<N>::zeros();
        for i in 0..N {
            wx[i] = 1.0 / (self.atol_x[i] + self.rtol * x0[i].abs().max(x1[i].abs()));
        }
        let mut wq = Vector::<Q>::zeros();
        for i in 0..Q {
            wq[i] = 1.0 / (self.atol_q[i] + self.rtol * q0[i].abs().max(q1[i].abs()));
        }
        (wx, wq)
    }

    fn error_norm(w: &(Vector<N>, Vector<Q>), ex: &Vector<N>, eq: &Vector<Q>) -> f64 {
        let mut s = 0.0;
        for i in 0..N {
            s += (ex[i] * w.0[i]).powi(2);
        }
        for i in 0..Q {
            s += (eq[i] * w.1[i]).powi(2);
        }
        (s / (N + Q) as f64).sqrt()
    }

    fn initial_step<S, const M: usize>(&self, sys: &S, span: f64) -> f64
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        let (f, _) = sys.rhs(self.t, &self.x);
        let mut d0 = 0.0;
        let mut d1 = 0.0;
        for i in 0..N {
            let sk = self.atol_x[i] + self.rtol * self.x[i].abs();
            d0 += (self.x[i] / sk).powi(2);
            d1 += (f[i] / sk).powi(2);
        }
        let (d0, d1) = ((d0 / N as f64).sqrt(), (d1 / N as f64).sqrt());
        let h = if d0 < 1e-5 || d1 < 1e-5 {
            1e-6
        } else {
            0.01 * d0 / d1
        };
        h.min(span).max(self.h_min * 10.0)
    }

    /// Switch every mode the state contradicts at the integrator's time,
    /// until the modes agree with the state. Returns whether any switched.
    pub fn settle<S, const M: usize>(&mut self, sys: &mut S) -> Result<bool, SolverError>
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        self.settle_others(sys, None)
    }

    /// As `settle`, leaving alone the indicator `just` that was switched at
    /// its located root: the retaken step may end a rounding error short of
    /// that root, which must not switch it straight back.
    fn settle_others<S, const M: usize>(
        &mut self,
        sys: &mut S,
        just: Option<usize>,
    ) -> Result<bool, SolverError>
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        let mut switched = false;
        for _ in 0..MAX_SWITCHES_AT_ONE_TIME {
            let g = sys.indicators(self.t, &self.x);
            let w = sys.watch();
            let Some(k) = (0..M).find(|&k| Some(k) != just && w[k].sign() * g[k] > DEADBAND) else {
                if switched {
                    self.restart();
                }
                return Ok(switched);
            };
            sys.switch(k, self.t, &mut self.x);
            self.f_valid = false;
            self.stats.events += 1;
            switched = true;
        }
        let g = sys.indicators(self.t, &self.x);
        let w = sys.watch();
        let k = (0..M).find(|&k| w[k].sign() * g[k] > DEADBAND).unwrap_or(0);
        Err(SolverError::Chattering {
            t: self.t,
            indicator: k,
        })
    }

    /// Step until the integrator has reached `t_end` (it may pass it),
    /// switching modes at located events; `on_event(k, t)` is told of each
    /// switching (`k == usize::MAX` for a re-check that switched). On error
    /// the integrator holds the last consistent point it reached.
    pub fn advance_to<S, const M: usize>(
        &mut self,
        sys: &mut S,
        t_end: f64,
        mut on_event: impl FnMut(usize, f64),
    ) -> Result<(), SolverError>
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        let mut steps = 0u64;
        let mut switches_here = 0u32;
        while self.t < t_end {
            steps += 1;
            if steps > self.max_steps {
                return Err(SolverError::TooManySteps { t: self.t });
            }
            if self.h <= 0.0 || !self.h.is_finite() {
                self.h = self.initial_step(sys, t_end - self.t);
            }
            let (t0, x0, q0) = (self.t, self.x, self.q);
            let mut h = self.h;
            let (f0x, f0q) = if self.f_valid {
                (self.fx, self.fq)
            } else {
                self.stats.rhs_evals += 1;
                sys.rhs(t0, &x0)
            };
            let jac = sys.jacobian(t0, &x0);
            self.stats.jacobian_evals += 1;

            // Error-controlled attempts.
            let r = loop {
                let r = rodas4::step(sys, t0, &x0, &q0, h, &f0x, &f0q, &jac);
                self.stats.rhs_evals += 6;
                // The continuous output answers for the communication
                // points, so its error is controlled as well: the step's
                // interpolant must agree at mid-step with the cubic Hermite
                // one through both ends and their slopes.
                let (f1x, f1q) = sys.rhs(t0 + h, &r.x);
                let mid_x = r.dense.x_at(&x0, &r.x, 0.5);
                let mid_q = r.dense.q_at(&q0, &r.q, 0.5);
                let herm_x = (x0 + r.x) * 0.5 + (f0x - f1x) * (h / 8.0);
                let herm_q = (q0 + r.q) * 0.5 + (f0q - f1q) * (h / 8.0);
                let w = self.weights(&x0, &r.x, &q0, &r.q);
                let err_dense = Self::error_norm(&w, &(mid_x - herm_x), &(mid_q - herm_q));
                let err = Self::error_norm(&w, &r.err_x, &r.err_q).max(err_dense);
                (self.fx, self.fq) = (f1x, f1q);
                let ok = err.is_finite() && err <= 1.0 && r.finite();
                let fac = if err.is_finite() {
                    (err.sqrt().sqrt() / 0.9).clamp(1.0 / 6.0, 5.0)
                } else {
                    6.0
                };
                if ok {
                    let mut fac = fac;
                    if !self.first {
                        let pred =
                            (self.h_old / h) * (err * err / self.err_old).sqrt().sqrt() / 0.9;
                        fac = fac.max(pred.clamp(1.0 / 6.0, 5.0));
                    }
                    let mut h_new = h / fac;
                    if self.rejected_last {
                        h_new = h_new.min(h);
                    }
                    self.first = false;
                    self.rejected_last = false;
                    self.h_old = h;
                    self.err_old = err.max(1e-2);
                    self.h = h_new;
                    self.stats.steps += 1;
                    self.f_valid = true;
                    break r;
                }
                self.stats.rejected += 1;
                self.rejected_last = true;
                h /= fac;
                self.h = h;
                if h < self.h_min.max(t0.abs() * 1e-15) {
                    return Err(SolverError::StepTooSmall { t: t0, h });
                }
            };

            // Events: an indicator now on the side its mode forbids.
            let t1 = t0 + h;
            let w = sys.watch();
            let g1 = sys.indicators(t1, &r.x);
            if (0..M).any(|k| w[k].sign() * g1[k] > 0.0) {
                let g0 = sys.indicators(t0, &x0);
                let mut first: Option<(f64, usize)> = None;
                for k in 0..M {
                    let sign = w[k].sign();
                    if sign * g1[k] <= 0.0 {
                        continue;
                    }
                    let theta = if sign * g0[k] >= 0.0 {
                        0.0
                    } else {
                        locate(|th| {
                            sign * sys.indicators(t0 + th * h, &r.dense.x_at(&x0, &r.x, th))[k]
                        })
                    };
                    if first.is_none_or(|(th, _)| theta < th) {
                        first = Some((theta, k));
                    }
                }
                let (theta, k) = first.expect("an indicator fired");
                if theta * h > 1e-13 * t0.abs().max(1.0) {
                    // Retake the step to end on the event: full accuracy there.
                    let h_ev = theta * h;
                    let re = rodas4::step(sys, t0, &x0, &q0, h_ev, &f0x, &f0q, &jac);
                    self.stats.rhs_evals += 5;
                    if !re.finite() {
                        return Err(SolverError::NotFinite { t: t0 });
                    }
                    self.keep_step(sys.mode(), t0, &x0, &q0, t0 + h_ev, &re.x, &re.q, &re.dense);
                    switches_here = 0;
                } else {
                    switches_here += 1;
                    if switches_here > MAX_SWITCHES_AT_ONE_TIME {
                        return Err(SolverError::Chattering {
                            t: t0,
                            indicator: k,
                        });
                    }
                }
                sys.switch(k, self.t, &mut self.x);
                self.f_valid = false;
                self.stats.events += 1;
                on_event(k, self.t);
                if self.settle_others(sys, Some(k))? {
                    on_event(usize::MAX, self.t);
                }
                self.restart();
                continue;
            }
            switches_here = 0;
            self.keep_step(sys.mode(), t0, &x0, &q0, t1, &r.x, &r.q, &r.dense);
        }
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn keep_step(
        &mut self,
        mode: Mo,
        t0: f64,
        x0: &Vector<N>,
        q0: &Vector<Q>,
        t1: f64,
        x1: &Vector<N>,
        q1: &Vector<Q>,
        dense: &Dense<N, Q>,
    ) {
        self.t_a = t0;
        self.x_a = *x0;
        self.q_a = *q0;
        self.x_b = *x1;
        self.q_b = *q1;
        self.dense = *dense;
        self.mode_a = mode;
        self.t = t1;
        self.x = *x1;
        self.q = *q1;
    }
}

/// The first root of `g` on (0, 1], where g(0) < 0 < g(1), to within 1e-13
/// of the step; returns the right end of the final bracket, so the located
/// point is already past the switching.
fn locate(g: impl Fn(f64) -> f64) -> f64 {
    let (mut a, mut b) = (0.0f64, 1.0f64);
    let (mut ga, mut gb) = (g(a), g(b));
    if gb <= 0.0 {
        return 1.0;
    }
    // Illinois variant of regula falsi, falling back to bisection.
    let mut side = 0i8;
    for _ in 0..200 {
        if b - a < 1e-13 {
            break;
        }
        let mut c = (a * gb - b * ga) / (gb - ga);
        if !(c > a && c < b) {
            c = 0.5 * (a + b);
        }
        let gc = g(c);
        if gc > 0.0 {
            b = c;
            gb = gc;
            if side == 1 {
                ga *= 0.5;
            }
            side = 1;
        } else {
            a = c;
            ga = gc;
            if side == -1 {
                gb *= 0.5;
            }
            side = -1;
        }
    }
    b
}

#[cfg(test)]
mod tests;
