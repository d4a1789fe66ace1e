//! A generic integrator for stiff hybrid systems: an embedded Rosenbrock
//! method of order 5(4) (Steinebach's Rodas5P) with step size control, a
//! fourth-order continuous output whose defect is controlled too (fourth
//! order for the slow components; on stiff ones it drops to third, which
//! the defect control makes up for in step count), and located state
//! events.
//!
//! The solver knows nothing of the physics. A system has `N` implicit states
//! `x`, `Q` quadratures `q` (components whose derivative depends on `t` and
//! `x` only: they are integrated over each accepted step's continuous
//! output and never enter the Rosenbrock stages) and `M` event indicators
//! whose sign the current discrete mode says must not change. Everything
//! lives in fixed-size nalgebra arrays: a step allocates nothing.

mod rodas5p;

use nalgebra::{SMatrix, SVector};
pub use rodas5p::Dense;

pub type Vector<const N: usize> = SVector<f64, N>;

/// Partial derivatives of the right-hand side at (t, x). The integrator
/// uses the state rows; the quadrature rows serve the system's users (the
/// Model Exchange directional derivatives).
#[derive(Clone, Copy, Debug)]
pub struct Jacobian<const N: usize, const Q: usize> {
    pub fx_x: SMatrix<f64, N, N>,
    pub fq_x: SMatrix<f64, Q, N>,
    pub fx_t: Vector<N>,
    pub fq_t: Vector<Q>,
}

/// The derivatives of the state derivatives by the state and by time.
pub struct StateJacobian<const N: usize> {
    pub fx_x: SMatrix<f64, N, N>,
    pub fx_t: Vector<N>,
}

/// How an event indicator is watched in the current mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Watch {
    /// The indicator fires when it becomes positive.
    Rising,
    /// The indicator fires when it becomes negative.
    Falling,
}

impl Watch {
    /// +1 for Rising, -1 for Falling: the indicator times this is
    /// positive on the forbidden side.
    pub fn sign(self) -> f64 {
        match self {
            Watch::Rising => 1.0,
            Watch::Falling => -1.0,
        }
    }
}

pub trait HybridSystem<const N: usize, const Q: usize, const M: usize> {
    /// The discrete state (which side of each switching the system is on).
    type Mode: Copy;
    /// The states whose largest value since a mark the integrator tracks
    /// along its continuous output (see `Integrator::peaks`).
    const TRACK_MAXIMA: [bool; N] = [false; N];
    fn mode(&self) -> Self::Mode;
    /// Derivatives of the states and of the quadratures, in the current mode.
    fn rhs(&self, t: f64, x: &Vector<N>) -> (Vector<N>, Vector<Q>);
    /// The state derivatives alone (the Rosenbrock stages need no more).
    fn rhs_x(&self, t: f64, x: &Vector<N>) -> Vector<N> {
        self.rhs(t, x).0
    }
    /// The exact Jacobian of `rhs` in the current mode.
    fn jacobian(&self, t: f64, x: &Vector<N>) -> Jacobian<N, Q>;
    /// Its state part alone (the Rosenbrock stages need no more).
    fn jacobian_x(&self, t: f64, x: &Vector<N>) -> StateJacobian<N> {
        let j = self.jacobian(t, x);
        StateJacobian {
            fx_x: j.fx_x,
            fx_t: j.fx_t,
        }
    }
    /// Event indicators, scaled to be of order one.
    fn indicators(&self, t: f64, x: &Vector<N>) -> Vector<M>;
    fn watch(&self) -> [Watch; M];
    /// Switch the mode for indicator `k` at time `t`; may re-initialise `x`.
    fn switch(&mut self, k: usize, t: f64, x: &mut Vector<N>);
}

/// The most a deserialized counter may hold (about 4.6e18: a billion
/// right-hand sides a second would take over a century to reach it).
pub const COUNTER_LIMIT: u64 = 1 << 62;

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
    /// A state became NaN or infinite, or blew up (`BLOW_UP`), or an integral
    /// overflowed.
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
                "the integrator could not meet its tolerance at t = {t:?} s (step size fell to {h:e} s)"
            ),
            SolverError::TooManySteps { t } => {
                write!(f, "the integrator exceeded its step budget at t = {t:?} s")
            }
            SolverError::Chattering { t, indicator } => write!(
                f,
                "event indicator {indicator} keeps switching without time advancing at t = {t:?} s"
            ),
            SolverError::NotFinite { t } => {
                write!(f, "the state became NaN, infinite or blew up, or an integral overflowed, at t = {t:?} s")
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
///
/// Only the implicit states take part in the Rosenbrock stages and the
/// error control. The quadratures are integrated over each accepted step
/// by five-point Gauss-Lobatto quadrature of their integrands along the
/// step's continuous output, which also gives them a continuous output.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Integrator<const N: usize, const Q: usize, Mo> {
    pub rtol: f64,
    pub atol_x: Vector<N>,
    /// Step size for the next step; 0 lets the integrator choose one.
    pub h: f64,
    pub h_min: f64,
    /// Most steps one `advance_to` may take.
    pub max_steps: u64,
    /// The fifth root of the last accepted step's error (the predictive
    /// controller needs only that; one pow per step is enough).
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
    dense: Dense<N>,
    /// The quadratures' integrand at s = 0, the inner Lobatto nodes and 1:
    /// over the last step in `quads[quad_now]` (`sample` integrates the
    /// quartic through them), over the step being attempted in the other
    /// (kept by flipping `quad_now`: no copy on the way from one step to
    /// the next).
    quads: [[Vector<Q>; 5]; 2],
    quad_now: usize,
    /// The mode in force inside the last step.
    mode_a: Mo,
    /// The derivatives at (t, x), kept from the error check for the next step.
    fx: Vector<N>,
    fq: Vector<Q>,
    f_valid: bool,
    peaks: Peaks<N>,
    /// The step being attempted (scratch, not part of the state).
    #[serde(skip)]
    trial: Trial<N, Q>,
}

/// The largest value of each tracked state over [mark, now] of the
/// continuous solution: from the steps kept since the mark (`run`), and
/// from the part of the last step after the mark, whose interior maxima
/// (`step_max[k]` at `step_max_s[k]`, in time order, -inf where there is
/// none) were located when it was kept, where its slope turns from rising
/// to falling. A step's continuous output is a quartic, so it has at most
/// two, and each is kept: the part of the step a peak is asked for may
/// hold the smaller one only.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Peaks<const N: usize> {
    pub mark: f64,
    /// The state at the mark, where the caller knew it: valid while
    /// `mark_x_at` is the mark (so that a new mark costs one store).
    pub mark_x: Vector<N>,
    pub mark_x_at: f64,
    pub run: Vector<N>,
    pub step_max: [Vector<N>; 2],
    pub step_max_s: [Vector<N>; 2],
}

impl<const N: usize> Peaks<N> {
    fn new(t: f64, x: Vector<N>) -> Self {
        Peaks {
            mark: t,
            mark_x: x,
            mark_x_at: t,
            run: Vector::<N>::from_element(f64::NEG_INFINITY),
            step_max: [Vector::<N>::from_element(f64::NEG_INFINITY); 2],
            step_max_s: [Vector::<N>::zeros(); 2],
        }
    }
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
pub const DEADBAND: f64 = 1e-9;
const MAX_SWITCHES_AT_ONE_TIME: u32 = 16;

impl<const N: usize, const Q: usize, Mo: Copy> Integrator<N, Q, Mo> {
    pub fn new(rtol: f64, atol_x: Vector<N>, t: f64, x: Vector<N>, q: Vector<Q>, mode: Mo) -> Self {
        let zero_n = Vector::<N>::zeros();
        let zero_q = Vector::<Q>::zeros();
        Integrator {
            rtol,
            atol_x,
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
            dense: Dense::zero(),
            quads: [[zero_q; 5]; 2],
            quad_now: 0,
            mode_a: mode,
            fx: zero_n,
            fq: zero_q,
            f_valid: false,
            peaks: Peaks::new(t, x),
            trial: Trial::default(),
        }
    }

    fn quad(&self) -> &[Vector<Q>; 5] {
        &self.quads[self.quad_now]
    }

    /// Start again from (t, x, q) in `mode`, keeping the step size but
    /// forgetting the error history and the last step: where the
    /// right-hand side jumps (an input change).
    pub fn reset(&mut self, t: f64, x: Vector<N>, q: Vector<Q>, mode: Mo) {
        let keep = (
            self.rtol,
            self.atol_x,
            self.h,
            self.h_min,
            self.max_steps,
            self.stats,
        );
        // (The peaks start again at t.)
        *self = Self::new(keep.0, keep.1, t, x, q, mode);
        (self.h, self.h_min, self.max_steps, self.stats) = (keep.2, keep.3, keep.4, keep.5);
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
            q: self.q_a + quad_integral(self.quad(), s) * span,
            mode: Some(self.mode_a),
        }
    }

    /// The state alone at `t` in the last step.
    fn state_at(&self, t: f64) -> Vector<N> {
        if t >= self.t {
            self.x
        } else {
            self.dense.x_at(&self.x_a, &self.x_b, self.fraction(t))
        }
    }

    /// Checks the fields of an integrator state that came from outside.
    pub fn validate(&self) -> Result<(), String> {
        let ok = |x: f64| x.is_finite() && x >= 0.0;
        if !(ok(self.rtol) && self.rtol > 0.0) {
            return Err("relative tolerance".into());
        }
        if !self.atol_x.iter().all(|&a| ok(a) && a > 0.0) {
            return Err("absolute tolerances".into());
        }
        if !(ok(self.h) && ok(self.h_min) && ok(self.h_old) && ok(self.err_old)) {
            return Err("step size history".into());
        }
        if self.max_steps == 0 {
            return Err("step budget".into());
        }
        // Counters far beyond any run: adding to them must not overflow.
        let st = &self.stats;
        if [
            st.steps,
            st.rejected,
            st.rhs_evals,
            st.jacobian_evals,
            st.events,
        ]
        .iter()
        .any(|&n| n > COUNTER_LIMIT)
        {
            return Err("counters".into());
        }
        let d = &self.dense;
        let finite = d.finite()
            && [&self.x, &self.x_a, &self.x_b, &self.fx]
                .iter()
                .all(|v| v.iter().all(|c| c.is_finite()))
            && [&self.q, &self.q_a, &self.fq]
                .into_iter()
                .chain(self.quads.iter().flatten())
                .all(|v| v.iter().all(|c| c.is_finite()));
        if !finite
            || self.quad_now > 1
            || !self.t.is_finite()
            || !self.t_a.is_finite()
            || self.t_a > self.t
        {
            return Err("last step".into());
        }
        let p = &self.peaks;
        let no_nan = |v: &Vector<N>| v.iter().all(|c| !c.is_nan() && *c < f64::INFINITY);
        if !(p.mark.is_finite()
            && p.mark_x_at.is_finite()
            && p.mark_x.iter().all(|c| c.is_finite())
            && no_nan(&p.run)
            && p.step_max.iter().all(no_nan)
            && p.step_max_s
                .iter()
                .flatten()
                .all(|s| (0.0..=1.0).contains(s)))
        {
            return Err("peaks".into());
        }
        Ok(())
    }

    /// The attempted step's end is finite and has not blown up: each state
    /// within BLOW_UP times its nominal magnitude (the absolute tolerance
    /// over the relative one). False for NaN.
    #[inline(always)]
    fn trial_sound(&self) -> bool {
        let x = &self.trial.r.x;
        (0..N).all(|i| x[i].abs() * self.rtol <= BLOW_UP * self.atol_x[i])
    }

    /// Forget the error history: the next step starts afresh.
    pub fn restart(&mut self) {
        self.first = true;
        self.rejected_last = false;
    }

    /// The weights of the error norm over a step from x0 to x1.
    fn error_weights(&self, x0: &Vector<N>, x1: &Vector<N>) -> Vector<N> {
        Vector::<N>::from_fn(|i, _| {
            1.0 / (self.atol_x[i] + self.rtol * x0[i].abs().max(x1[i].abs()))
        })
    }

    fn initial_step<S, const M: usize>(&self, sys: &S, span: f64) -> f64
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        let f = sys.rhs_x(self.t, &self.x);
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
    /// until the modes agree with the state, telling `on_switch` the
    /// indicator of each switching. Returns whether any switched.
    pub fn settle<S, const M: usize>(
        &mut self,
        sys: &mut S,
        on_switch: impl FnMut(usize),
    ) -> Result<bool, SolverError>
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        self.settle_others(sys, None, on_switch)
    }

    /// As `settle`, leaving alone the indicator `just` that was switched at
    /// its located root: the retaken step may end a rounding error short of
    /// that root, which must not switch it straight back.
    fn settle_others<S, const M: usize>(
        &mut self,
        sys: &mut S,
        just: Option<usize>,
        mut on_switch: impl FnMut(usize),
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
            on_switch(k);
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
    /// the integrator may hold a step it cannot use (`keep_step` keeps a
    /// step whose quadrature overflowed before it fails), so the caller
    /// starts again from a point of its own.
    ///
    /// Each step: its start (`step_start`), error-controlled attempts until
    /// one is accepted (`controlled_step`), then either the earliest event
    /// inside it (`first_crossing`, `end_at_event`) or the whole step kept.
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
            let start = self.step_start(sys);
            self.controlled_step(sys, &start)?;
            let Some((theta, k)) = Self::first_crossing(sys, &start, &self.trial) else {
                switches_here = 0;
                self.keep_step(sys, &start)?;
                (self.fx, self.fq, self.f_valid) = (self.trial.f1x, self.trial.f1q, true);
                continue;
            };
            let h = self.trial.h;
            // A step to the event, unless it is where the step began to
            // rounding: within 1e-13 s, or far from t = 0 a few rounding
            // steps of the time (1e-13 |t| would be 100 us at t = 1e9, a
            // switching that much early).
            if theta * h > 1e-13_f64.max(16.0 * f64::EPSILON * start.t0.abs()) {
                self.end_at_event(sys, &start, theta * h)?;
                switches_here = 0;
            } else {
                // The event is where the step began: switch without a step.
                switches_here += 1;
                if switches_here > MAX_SWITCHES_AT_ONE_TIME {
                    return Err(SolverError::Chattering {
                        t: start.t0,
                        indicator: k,
                    });
                }
            }
            sys.switch(k, self.t, &mut self.x);
            self.f_valid = false;
            self.stats.events += 1;
            on_event(k, self.t);
            if self.settle_others(sys, Some(k), |_| ())? {
                on_event(usize::MAX, self.t);
            }
            self.restart();
        }
        Ok(())
    }

    /// Where a step begins: the state, its derivatives (kept from the last
    /// step's error check when valid) and the Jacobian.
    #[inline(always)]
    fn step_start<S, const M: usize>(&mut self, sys: &S) -> Start<N, Q>
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        let (t0, x0) = (self.t, self.x);
        let (f0x, f0q) = if self.f_valid {
            (self.fx, self.fq)
        } else {
            self.stats.rhs_evals += 1;
            sys.rhs(t0, &x0)
        };
        let jac = sys.jacobian_x(t0, &x0);
        self.stats.jacobian_evals += 1;
        Start {
            t0,
            x0,
            f0x,
            f0q,
            jac,
        }
    }

    /// Attempts of size `self.h` from `s`, cut after each rejection, until
    /// one meets the tolerance (left in `self.trial`); sets the next
    /// step's size.
    #[inline(always)]
    fn controlled_step<S, const M: usize>(
        &mut self,
        sys: &S,
        s: &Start<N, Q>,
    ) -> Result<(), SolverError>
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        let mut h = self.h;
        loop {
            // The predictive controller's history, formed before the error
            // is known: the new step waits on multiplications only.
            let history = self.h_old / (h * self.err_old * SAFETY);
            let err2 = self.attempt(sys, s, h);
            // (No square root on the way to the next step: the test holds
            // for the squared norm as for the norm.)
            let root = tenth_root(err2);
            let sound = self.trial_sound();
            if err2 <= 1.0 && sound {
                self.accepted(h, root, history);
                return Ok(());
            }
            h = self.rejected(h, err2);
            if h < self.h_min.max(s.t0.abs() * 1e-15) {
                // However small the step, the state blows up: say so.
                return Err(if sound {
                    SolverError::StepTooSmall { t: s.t0, h }
                } else {
                    SolverError::NotFinite { t: s.t0 }
                });
            }
        }
    }

    /// One Rosenbrock step of size h into `self.trial`, with its end's
    /// right-hand side and the quadratures' nodes; returns its squared
    /// error norm.
    #[inline(always)]
    fn attempt<S, const M: usize>(&mut self, sys: &S, s: &Start<N, Q>, h: f64) -> f64
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        self.step_with_nodes(sys, s, h);
        // The continuous output answers for the communication points, so
        // its error is controlled as well, by its defect (slope against the
        // right-hand side there) at the inner Lobatto nodes; the same
        // evaluations give the quadrature.
        let a = &self.trial;
        let w = self.error_weights(&s.x0, &a.r.x);
        // Squared norms: one root per attempt instead of four.
        let norm2 = |e: &Vector<N>| e.component_mul(&w).norm_squared() / N as f64;
        let mut dense2 = 0.0f64;
        for (&node, fx) in LOBATTO.iter().zip(&a.fx_nodes) {
            let defect = a.r.dense.slope_at(&s.x0, &a.r.x, node) - fx * h;
            dense2 = dense2.max(norm2(&defect));
        }
        norm2(&a.r.err_x).max(dense2 * (DEFECT_SHARE * DEFECT_SHARE))
    }

    /// An attempt of size h was accepted with error root `root` (the tenth
    /// root of its squared norm): the next step's size.
    #[inline(always)]
    fn accepted(&mut self, h: f64, root: f64, history: f64) {
        let mut fac = (root * (1.0 / SAFETY)).clamp(FAC_MIN, FAC_MAX);
        if !self.first {
            let pred = (root * root) * history;
            fac = fac.max(pred.clamp(FAC_MIN, FAC_MAX));
        }
        let mut h_new = h / fac;
        if self.rejected_last {
            h_new = h_new.min(h);
        }
        self.first = false;
        self.rejected_last = false;
        self.h_old = h;
        self.err_old = root.max(ERR_OLD_FLOOR);
        self.h = h_new;
        self.stats.steps += 1;
    }

    /// An attempt of size h failed with squared error norm `err2`: the
    /// size to try next.
    fn rejected(&mut self, h: f64, err2: f64) -> f64 {
        self.stats.rejected += 1;
        self.rejected_last = true;
        // A rejected step usually ran into something the asymptotic h^5
        // law does not describe (a switching just behind it, a new
        // transient), where the error falls more slowly: cut by the cube
        // root instead, so one retry mostly suffices. (A step rejected for
        // a non-finite result may show a small or zero error: its weights
        // vanish. It is cut like one with an infinite error, so a
        // rejection always shrinks h.)
        let cut = if err2 > 1.0 && err2.is_finite() {
            (err2.powf(1.0 / 6.0) / SAFETY).clamp(FAC_MIN, FAC_MAX)
        } else {
            CUT_NOT_FINITE
        };
        self.h = h / cut;
        self.h
    }

    /// The earliest switching inside an accepted attempt, as a fraction of
    /// it and its indicator: an indicator on the side its mode forbids at
    /// the inner Lobatto nodes or the end. Watching the nodes too catches
    /// an indicator that crosses and comes back within one step (a shaft
    /// that slows through zero and is driven forwards again, both in a
    /// step of a few milliseconds at a loose tolerance), which the ends
    /// alone do not see; it is located between the last point where every
    /// indicator was allowed and the first where one is not.
    #[inline(always)]
    fn first_crossing<S, const M: usize>(
        sys: &S,
        s: &Start<N, Q>,
        a: &Trial<N, Q>,
    ) -> Option<(f64, usize)>
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        let w = sys.watch();
        let forbidden = |g: &Vector<M>| (0..M).any(|k| w[k].sign() * g[k] > 0.0);
        // The first of the nodes (in time order) and the end on a
        // forbidden side bounds the earliest crossing; `before` is the last
        // point before it, where every indicator is allowed.
        let mut at = (1.0, sys.indicators(s.t0 + a.h, &a.r.x));
        let mut before = 0.0;
        for (j, &node) in LOBATTO.iter().enumerate() {
            let g = sys.indicators(s.t0 + node * a.h, &a.x_nodes[j]);
            if forbidden(&g) {
                at = (node, g);
                break;
            }
            before = node;
        }
        let (th1, g1) = at;
        if !forbidden(&g1) {
            return None;
        }
        // The start matters only when the crossing may lie before the first node.
        let g0 = (before == 0.0).then(|| sys.indicators(s.t0, &s.x0));
        let mut first: Option<(f64, usize)> = None;
        for k in 0..M {
            let sign = w[k].sign();
            if sign * g1[k] <= 0.0 {
                continue;
            }
            // Already on the forbidden side at the start: the switching is
            // there. At the boundary itself (an indicator a switching just
            // set to 0, within the deadband) it is where the indicator
            // crosses to the forbidden side inside the step, if it first
            // leaves the boundary the other way.
            let theta = if g0.is_some_and(|g0| sign * g0[k] > DEADBAND) {
                0.0
            } else {
                let span = th1 - before;
                before
                    + span
                        * locate(|u| {
                            let th = before + u * span;
                            sign * sys
                                .indicators(s.t0 + th * a.h, &a.r.dense.x_at(&s.x0, &a.r.x, th))[k]
                        })
            };
            if first.is_none_or(|(th, _)| theta < th) {
                first = Some((theta, k));
            }
        }
        first
    }

    /// Retakes the step from `s` to end on the event at `s.t0 + h`, for
    /// full accuracy there, and keeps it.
    fn end_at_event<S, const M: usize>(
        &mut self,
        sys: &S,
        s: &Start<N, Q>,
        h: f64,
    ) -> Result<(), SolverError>
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        self.step_with_nodes(sys, s, h);
        if !self.trial_sound() {
            return Err(SolverError::NotFinite { t: s.t0 });
        }
        self.keep_step(sys, s)
    }

    /// One Rosenbrock step of size h from `s` into `self.trial`, with the
    /// right-hand sides beyond its stages: at its end, and at the inner
    /// Lobatto nodes (the state derivatives there, and the quadratures'
    /// integrand at s = 0, the nodes and 1 into the spare `quads`). Counts
    /// the evaluations: the stages', the end's and the nodes'.
    #[inline(always)]
    fn step_with_nodes<S, const M: usize>(&mut self, sys: &S, s: &Start<N, Q>, h: f64)
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        let a = &mut self.trial;
        a.h = h;
        a.r = rodas5p::step(sys, s.t0, &s.x0, h, &s.f0x, &s.jac);
        (a.f1x, a.f1q) = sys.rhs(s.t0 + h, &a.r.x);
        let g = &mut self.quads[1 - self.quad_now];
        g[0] = s.f0q;
        for (j, &node) in LOBATTO.iter().enumerate() {
            a.x_nodes[j] = a.r.dense.x_at(&s.x0, &a.r.x, node);
            let (fx, fq) = sys.rhs(s.t0 + node * h, &a.x_nodes[j]);
            a.fx_nodes[j] = fx;
            g[j + 1] = fq;
        }
        g[4] = a.f1q;
        self.stats.rhs_evals += 11;
    }

    /// Keep the step in `self.trial` from `s`: the state, its continuous
    /// output, and the quadratures integrated over it from their integrand
    /// at the step's start, inner Lobatto nodes and end. Fails, the step
    /// kept, if a quadrature overflows (finite states over an absurd step,
    /// 1e306 s say): the caller goes back to its communication point.
    fn keep_step<S, const M: usize>(&mut self, sys: &S, s: &Start<N, Q>) -> Result<(), SolverError>
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        let tracking = S::TRACK_MAXIMA.contains(&true);
        if tracking {
            self.fold_last_step_peaks::<S, M>();
        }
        let (t0, h) = (s.t0, self.trial.h);
        // Over the whole step the integral is five-point Gauss-Lobatto
        // quadrature, exact for degree 7; inside it, `sample` integrates the
        // quartic through the same values, as accurate as the states'
        // continuous output. Together they keep the energy balance closed
        // inside steps as well as at their ends.
        self.quad_now = 1 - self.quad_now;
        let g = &self.quads[self.quad_now];
        self.q_a = self.q;
        self.q +=
            ((g[0] + g[4]) * (1.0 / 20.0) + (g[1] + g[3]) * (49.0 / 180.0) + g[2] * (16.0 / 45.0))
                * h;
        let r = &self.trial.r;
        self.t_a = t0;
        self.x_a = s.x0;
        self.x_b = r.x;
        self.dense = r.dense;
        self.mode_a = sys.mode();
        self.t = t0 + h;
        self.x = r.x;
        if tracking {
            self.locate_step_maxima::<S, M>(&s.f0x);
        }
        // (One sum: not finite if any quadrature is not, nor if together
        // they come near overflowing, which is as useless.)
        if self.q.sum().is_finite() {
            Ok(())
        } else {
            Err(SolverError::NotFinite { t: t0 })
        }
    }

    /// Sets the peaks' mark at `t` (inside or at the end of the last
    /// step), with the state there if the caller has it: from here on
    /// `peaks` answers for [t, now]. (`run` is left as it is: while the
    /// mark is inside the last step no kept step follows it, and `run`
    /// counts only once the mark is before the last step. This runs on
    /// every communication step.)
    #[inline(always)]
    pub fn mark_peaks(&mut self, t: f64, x: Option<Vector<N>>) {
        self.peaks.mark = t;
        if let Some(x) = x {
            self.peaks.mark_x = x;
            self.peaks.mark_x_at = t;
        }
    }

    /// After `reset` at t: `peaks` goes on answering for the maxima
    /// `before` t as well, until the next mark (an input set at a
    /// communication point restarts the integrator there, and the peaks of
    /// the step that ended there stand). As if a kept step had gone before:
    /// the mark just before t, and `before` its maxima.
    pub fn carry_peaks(&mut self, before: Vector<N>) {
        self.peaks.run = before;
        self.peaks.mark = self.t_a.next_down();
    }

    /// The largest value of each tracked state over [mark, t] of the
    /// continuous solution, `x_t` the state at t (inside the last step);
    /// the other states' entries are their values at t.
    pub fn peaks<S, const M: usize>(&self, t: f64, x_t: &Vector<N>) -> Vector<N>
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        let (from, s_from) = self.last_step_from_mark();
        let s_t = self.fraction(t);
        let fresh = self.peaks.mark >= self.t_a;
        let mut m = *x_t;
        for c in (0..N).filter(|&c| S::TRACK_MAXIMA[c]) {
            let mut v = m[c].max(from[c]);
            if !fresh {
                v = v.max(self.peaks.run[c]);
            }
            for k in 0..2 {
                let s = self.peaks.step_max_s[k][c];
                if s > s_from && s < s_t {
                    v = v.max(self.peaks.step_max[k][c]);
                }
            }
            m[c] = v;
        }
        m
    }

    /// Where the last step's part after the mark starts: its state, and
    /// its fraction of the step.
    fn last_step_from_mark(&self) -> (Vector<N>, f64) {
        if self.peaks.mark <= self.t_a {
            (self.x_a, 0.0)
        } else {
            let x = if self.peaks.mark_x_at == self.peaks.mark {
                self.peaks.mark_x
            } else {
                self.state_at(self.peaks.mark)
            };
            (x, self.fraction(self.peaks.mark))
        }
    }

    fn fraction(&self, t: f64) -> f64 {
        let span = self.t - self.t_a;
        if span > 0.0 {
            ((t - self.t_a) / span).clamp(0.0, 1.0)
        } else {
            1.0
        }
    }

    /// Before the last step is replaced: its part after the mark into
    /// `run`, for the tracked states (one scalar pass: this runs on every
    /// kept step).
    fn fold_last_step_peaks<S, const M: usize>(&mut self)
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        if self.peaks.mark > self.t {
            return;
        }
        // A mark inside the last step: no kept step after it yet.
        let fresh = self.peaks.mark >= self.t_a;
        let (from, s_from) = self.last_step_from_mark();
        for c in (0..N).filter(|&c| S::TRACK_MAXIMA[c]) {
            let mut m = from[c].max(self.x_b[c]).max(self.x[c]);
            if !fresh {
                m = m.max(self.peaks.run[c]);
            }
            for k in 0..2 {
                if self.peaks.step_max_s[k][c] > s_from {
                    m = m.max(self.peaks.step_max[k][c]);
                }
            }
            self.peaks.run[c] = m;
        }
        // (The mark's state stays valid: it is the mark's, wherever the
        // last step is.)
    }

    /// The interior maxima of the step just kept, for the tracked states:
    /// where the slope (`f0x` at s = 0, then the trial's at the Lobatto
    /// nodes and at 1) turns from rising to falling, located on the
    /// continuous output's slope, one component at a time in the output's
    /// monomial form.
    fn locate_step_maxima<S, const M: usize>(&mut self, f0x: &Vector<N>)
    where
        S: HybridSystem<N, Q, M, Mode = Mo>,
    {
        const AT: [f64; 5] = [0.0, LOBATTO[0], LOBATTO[1], LOBATTO[2], 1.0];
        let a = &self.trial;
        let slopes = [f0x, &a.fx_nodes[0], &a.fx_nodes[1], &a.fx_nodes[2], &a.f1x];
        for c in (0..N).filter(|&c| S::TRACK_MAXIMA[c]) {
            self.peaks.step_max[0][c] = f64::NEG_INFINITY;
            self.peaks.step_max[1][c] = f64::NEG_INFINITY;
            // Bit j: rising at AT[j]; a maximum lies after each rising
            // point followed by one that is not (usually none: no branch
            // per pair). Of five points at most two such pairs, in time
            // order.
            let rising = (0..5).fold(0u32, |m, j| m | (u32::from(slopes[j][c] > 0.0) << j));
            let mut turns = rising & !(rising >> 1) & 0b1111;
            let mut k = 0;
            while turns != 0 {
                let j = turns.trailing_zeros() as usize;
                turns &= turns - 1;
                let p = self.dense.monomial(self.x_a[c], self.x_b[c], c);
                let (s, v) = rodas5p::maximum_of(&p, AT[j], AT[j + 1]);
                self.peaks.step_max[k][c] = v;
                self.peaks.step_max_s[k][c] = s;
                k += 1;
            }
        }
    }
}

/// Where a step begins (see `advance_to`).
struct Start<const N: usize, const Q: usize> {
    t0: f64,
    x0: Vector<N>,
    f0x: Vector<N>,
    f0q: Vector<Q>,
    jac: StateJacobian<N>,
}

/// An attempted step of size h: the method's result, the right-hand side
/// at its end and the state derivatives at the inner Lobatto nodes (the
/// quadratures' integrand is in the integrator's spare `quads`).
#[derive(Clone, Copy, Debug)]
struct Trial<const N: usize, const Q: usize> {
    h: f64,
    r: rodas5p::StepResult<N>,
    f1x: Vector<N>,
    f1q: Vector<Q>,
    fx_nodes: [Vector<N>; 3],
    /// The continuous output at the inner Lobatto nodes, where the
    /// indicators are watched as well as at the step's end.
    x_nodes: [Vector<N>; 3],
}

/// Scratch: two integrators in the same state are equal whatever their
/// last attempts left here.
impl<const N: usize, const Q: usize> PartialEq for Trial<N, Q> {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl<const N: usize, const Q: usize> Default for Trial<N, Q> {
    fn default() -> Self {
        Trial {
            h: 0.0,
            r: Default::default(),
            f1x: Vector::<N>::zeros(),
            f1q: Vector::<Q>::zeros(),
            fx_nodes: [Vector::<N>::zeros(); 3],
            x_nodes: [Vector::<N>::zeros(); 3],
        }
    }
}

/// A state this many times its nominal magnitude has blown up (an
/// unstable coupling, inputs far outside anything physical): no physics of
/// these models goes there (1e16 Pa, 1e11 rad/s), and beyond it outputs
/// such as stored energies would overflow. A step that gets there is
/// rejected like a non-finite one.
const BLOW_UP: f64 = 1e9;

/// The step size controller's safety factor: the next step is this
/// fraction of the size predicted to just meet the tolerance (an error of
/// about 0.9^5, 0.6 of it, under the step's h^5 error law).
const SAFETY: f64 = 0.9;
/// The bounds of the factor a step is divided by: it grows at most
/// sixfold from one step to the next, and an attempt rejected for its
/// error shrinks at most fivefold (a non-finite one by `CUT_NOT_FINITE`).
const FAC_MIN: f64 = 1.0 / 6.0;
const FAC_MAX: f64 = 5.0;
/// The cut of a step whose result was not finite.
const CUT_NOT_FINITE: f64 = 6.0;
/// The share of the continuous output's largest defect that stands for its
/// error: the error inside a step is the defect integrated from its start,
/// and a defect that changes sign once over the step (it integrates to
/// about the step's own error) peaks at about three times that integral.
const DEFECT_SHARE: f64 = 1.0 / 3.0;

/// The smallest error root the predictive controller remembers: the fifth
/// root of 1e-2.
const ERR_OLD_FLOOR: f64 = 0.39810717055349726;

/// x^(1/10) to within 2e-6 relative, for the step size controller: it is
/// on the path from one step to the next, and `powf` is slow. Exact powers
/// of two and a quintic fitted to m^(1/10) on the mantissa's [1, 2).
fn tenth_root(x: f64) -> f64 {
    if !(x >= f64::MIN_POSITIVE && x.is_finite()) {
        return x.powf(0.1);
    }
    const TWO_TO_TENTHS: [f64; 10] = [
        1.0,
        1.0717734625362931,
        1.148_698_354_997_035,
        1.2311444133449163,
        1.3195079107728942,
        std::f64::consts::SQRT_2,
        1.515716566510398,
        1.624504792712471,
        1.7411011265922482,
        1.8660659830736148,
    ];
    let bits = x.to_bits();
    let e = ((bits >> 52) as i64) - 1023;
    let u = f64::from_bits((bits & ((1u64 << 52) - 1)) | (1023u64 << 52)) - 1.5;
    // Estrin's scheme: half the dependent operations of Horner's.
    let u2 = u * u;
    let m = (1.0413792776440156 + u * 0.06942632583274976)
        + u2 * (-0.02078900895497788 + u * 0.008758157913050664)
        + (u2 * u2) * (-0.004699728546557606 + u * 0.0025137769782691416);
    let (q, r) = (e.div_euclid(10), e.rem_euclid(10));
    f64::from_bits(((q + 1023) as u64) << 52) * TWO_TO_TENTHS[r as usize] * m
}

/// The inner nodes of five-point Gauss-Lobatto quadrature on [0, 1]:
/// 1/2 - sqrt(21)/14, 1/2, 1/2 + sqrt(21)/14.
const LOBATTO: [f64; 3] = [0.17267316464601146, 0.5, 0.8273268353539885];

/// Rows: the coefficients of s, s^2, s^3, s^4 of the quartic through
/// values at s = 0, LOBATTO, 1 (columns); the constant term is the first
/// value. (The inverse of that Vandermonde matrix.)
const LOBATTO_QUARTIC: [[f64; 5]; 4] = [
    [
        -10.0,
        13.513004977448475,
        -16.0 / 3.0,
        2.8203283558848575,
        -1.0,
    ],
    [
        30.0,
        -56.87234826567881,
        128.0 / 3.0,
        -24.79431840098795,
        9.0,
    ],
    [
        -35.0,
        76.02600995489709,
        -224.0 / 3.0,
        54.64065671176984,
        -21.0,
    ],
    [14.0, -98.0 / 3.0, 112.0 / 3.0, -98.0 / 3.0, 14.0],
];

/// The integral from 0 to s of the quartic through the values `g` at
/// s = 0, LOBATTO, 1, as the values' weights times the values: five scalar
/// polynomials in s, then one sum over the vectors (cheaper than forming the
/// quartic's vector coefficients for each sample, and nothing to keep).
fn quad_integral<const Q: usize>(g: &[Vector<Q>; 5], s: f64) -> Vector<Q> {
    let m = &LOBATTO_QUARTIC;
    let w = |j: usize| {
        let first = if j == 0 { 1.0 } else { 0.0 };
        s * (first
            + s * (m[0][j] * 0.5
                + s * (m[1][j] * (1.0 / 3.0) + s * (m[2][j] * 0.25 + s * (m[3][j] * 0.2)))))
    };
    g[0] * w(0) + g[1] * w(1) + g[2] * w(2) + g[3] * w(3) + g[4] * w(4)
}

/// A root of `g` on (0, 1], where g(0) <= 0 < g(1) (g(0) may sit a
/// deadband above 0, on a boundary a switching just set), to within 1e-13
/// of the step: the crossing when g crosses once in the step, any one of
/// them when it crosses an odd number of times (regula falsi keeps a
/// bracket, not the first root). Returns the right end of the final
/// bracket, so the located point is already past the switching.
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
