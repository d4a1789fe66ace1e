//! One simulation run of a model: parameters and inputs as the importer
//! set them, the continuous state, the integrator and the clock. The whole
//! instance state is this one plain struct, so saving or restoring an FMU
//! state is a copy. It is generic over the model's [`Physics`]; `me.rs` is
//! its Model Exchange side.

mod component;
mod me;
pub mod sampled;

pub use component::{Component, TransmissionSimulation};

use crate::instance::values::{self, Scratch, Taken, Values};
use crate::instance::{EventRecord, FailureKind, Interface, StepFailure};
use crate::model::Physics;
use crate::solver::{Integrator, SolverError, Vector};
use crate::variables::{Causality, Slots, VarType, Variable, MODELS, VARIABLES};

/// Room for the rates of a model's Real inputs.
pub const MAX_RATES: usize = 8;

/// The tightest and loosest tolerances the integrator accepts.
pub const TOLERANCE_RANGE: (f64, f64) = (1e-12, 1e-2);

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(bound(serialize = "P: Physics<N, Q, E>", deserialize = "P: Physics<N, Q, E>"))]
pub struct Simulation<P, const N: usize, const Q: usize, const E: usize>
where
    P: Physics<N, Q, E>,
{
    /// Which FMU this is: an index into `MODELS`.
    pub model_index: usize,
    pub model: P,
    /// Inputs as last set; they reach the model at the next step or output read.
    pub(crate) pending: P::Inputs,
    /// An input was set since they last reached the model (saves comparing
    /// all inputs on every step).
    pub(crate) inputs_touched: bool,
    /// The rates of the Real inputs (`P::REAL_INPUTS` order) as the master
    /// last set them for the next step (fmi2SetRealInputDerivatives), and
    /// as in force.
    pub(crate) pending_rates: [f64; MAX_RATES],
    pub(crate) rates: [f64; MAX_RATES],
    /// Some rate in force is not 0 (checked on every step; cheaper than
    /// comparing the rates).
    ramping: bool,
    pub start_time: f64,
    pub stop_time: Option<f64>,
    pub tolerance: f64,
    /// The communication time, and the state and modes there: sampled
    /// from the integrator (which may have run ahead) when first needed
    /// after a step, so a doStep whose outputs nobody reads costs nothing
    /// more than the integration.
    pub time: f64,
    /// The last communication step's size (0 before the first): after a
    /// restart the integrator's first step is no longer, since the
    /// master changes inputs at about that scale.
    pub last_step: f64,
    pub x: Vector<N>,
    pub q: Vector<Q>,
    pub modes: P::Mode,
    sampled: bool,
    pub integrator: Integrator<N, Q, P::Mode>,
    pub initialized: bool,
    /// Model Exchange: the importer integrates; modes switch only in event
    /// mode, and x, q, modes are set by the importer, never sampled.
    pub model_exchange: bool,
    /// The switchings the communication time passed in the last step,
    /// for the event log.
    pub events: EventRecord,
    /// Switchings the integrator located ahead of the communication time
    /// (it steps past it), in time order: reported when the communication
    /// time passes them, forgotten if an input change there restarts it.
    pub ahead: EventRecord,
    /// The switchings reported since initialisation (`solver_events`).
    pub reported: u64,
    /// Model Exchange: where the last event iteration left the modes (see
    /// `update_discrete_states`).
    pub(crate) settled: Option<Settled<P::Inputs, N>>,
    /// Model Exchange: the time and the Real inputs (`P::REAL_INPUTS`
    /// order) at the last accepted integrator step or settled event
    /// iteration, and the inputs' rates over the last accepted step as
    /// the importer moved them, so that where an indicator heads includes
    /// the inputs' motion (`indicator_rates`).
    pub(crate) accepted: Option<(f64, [f64; MAX_RATES])>,
    pub(crate) drift: [f64; MAX_RATES],
}

/// The time, states and inputs at which an event iteration settled the
/// modes.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Settled<I, const N: usize> {
    pub time: f64,
    pub x: Vector<N>,
    pub extra: Vec<f64>,
    pub inputs: I,
}

impl<P, const N: usize, const Q: usize, const E: usize> Simulation<P, N, Q, E>
where
    P: Physics<N, Q, E>,
{
    /// A fresh instance of model `MODELS[index]` (which must run `P`).
    pub fn new(index: usize, interface: Interface) -> Self {
        let tol = MODELS[index].default_tolerance;
        let mut model = P::of_model(index);
        let model_exchange = interface == Interface::ModelExchange;
        if model_exchange {
            model.for_model_exchange();
        }
        let mode = model.mode();
        let mut s = Simulation {
            model_index: index,
            pending: model.inputs().clone(),
            model,
            inputs_touched: false,
            pending_rates: [0.0; MAX_RATES],
            rates: [0.0; MAX_RATES],
            ramping: false,
            start_time: 0.0,
            stop_time: None,
            tolerance: tol,
            time: 0.0,
            last_step: 0.0,
            x: Vector::<N>::zeros(),
            q: Vector::<Q>::zeros(),
            modes: mode,
            sampled: true,
            integrator: Self::integrator_for(tol, 0.0, mode),
            initialized: false,
            model_exchange,
            events: EventRecord::default(),
            ahead: EventRecord::default(),
            reported: 0,
            settled: None,
            accepted: None,
            drift: [0.0; MAX_RATES],
        };
        s.prepare_initial_state();
        s
    }

    fn integrator_for(tol: f64, t: f64, mode: P::Mode) -> Integrator<N, Q, P::Mode> {
        Integrator::new(
            tol,
            Vector::<N>::from(P::STATE_SCALE) * tol,
            t,
            Vector::<N>::zeros(),
            Vector::<Q>::zeros(),
            mode,
        )
    }

    /// fmi2SetupExperiment's arguments; `None` tolerance means the default.
    pub fn setup(
        &mut self,
        tolerance: Option<f64>,
        start: f64,
        stop: Option<f64>,
    ) -> Result<Taken, String> {
        crate::instance::check_experiment(tolerance, start, stop)?;
        let mut taken = Taken::Exactly;
        let tol = match tolerance {
            None => MODELS[self.model_index].default_tolerance,
            Some(t) => {
                let c = t.clamp(TOLERANCE_RANGE.0, TOLERANCE_RANGE.1);
                if c != t {
                    taken = Taken::Clamped(format!(
                        "tolerance {t:e} is outside [{:e}, {:e}]; using {c:e}",
                        TOLERANCE_RANGE.0, TOLERANCE_RANGE.1
                    ));
                }
                c
            }
        };
        self.tolerance = tol;
        self.start_time = start;
        self.stop_time = stop;
        self.time = start;
        self.integrator = Self::integrator_for(tol, start, self.modes);
        self.prepare_initial_state();
        Ok(taken)
    }

    /// The state at the start time from the parameters and inputs now set
    /// (recomputed while the importer may still change them).
    fn prepare_initial_state(&mut self) {
        // The parameters may have been set since the model was built; every
        // coefficient derived from them must follow before the first step.
        self.model.refresh();
        let t0 = self.start_time;
        self.rates = [0.0; MAX_RATES];
        self.ramping = false;
        self.model
            .set_inputs(t0, &self.pending.clone(), &self.rates);
        self.time = t0;
        self.x = self.model.initialize(t0);
        self.q = Vector::<Q>::zeros();
        self.modes = self.model.mode();
        self.sampled = true;
    }

    /// Brings `x`, `q` and `modes` up to the communication time.
    fn sample_now(&mut self) {
        if !self.sampled {
            let s = self.integrator.sample(self.time);
            self.x = s.x;
            self.q = s.q;
            self.modes = s.mode.unwrap_or(self.model.mode());
            self.sampled = true;
        }
    }

    pub fn interface(&self) -> Interface {
        if self.model_exchange {
            Interface::ModelExchange
        } else {
            Interface::CoSimulation
        }
    }

    /// Leave initialisation: the state at the start time is fixed from here.
    pub fn initialize(&mut self) -> Result<(), String> {
        self.model.check_parameters()?;
        self.prepare_initial_state();
        self.integrator = Self::integrator_for(self.tolerance, self.time, self.modes);
        self.integrator.max_steps = self.model.max_internal_steps();
        self.integrator.reset(self.time, self.x, self.q, self.modes);
        // Make the modes consistent with the initial state before the first step.
        // (Not events: the initial modes are part of the initial state.)
        self.integrator
            .settle(&mut self.model, |_| ())
            .map_err(|e| Self::describe_failure(&e))?;
        self.x = self.integrator.x;
        self.modes = self.model.mode();
        if let Some(i) = self.x.iter().position(|v| !v.is_finite()) {
            let name = nth_name(crate::variables::MODELS[self.model_index].states, i);
            return Err(format!(
                "the initial state is not finite: {name} = {:?}",
                self.x[i]
            ));
        }
        self.integrator.mark_peaks(self.time, Some(self.x));
        self.initialized = true;
        Ok(())
    }

    /// New inputs take effect at the communication time: the integrator
    /// restarts there from the sampled state, dropping what it computed
    /// ahead under the old inputs.
    #[inline]
    pub(crate) fn sync_inputs(&mut self) {
        // The common case, nothing set since the last step, stays inline.
        if self.inputs_touched {
            self.apply_inputs();
        }
    }

    #[cold]
    fn apply_inputs(&mut self) {
        self.inputs_touched = false;
        if &self.pending == self.model.inputs() && self.pending_rates == self.rates {
            return;
        }
        if !self.initialized {
            self.prepare_initial_state();
            // The initial state holds the inputs' values; rates set before
            // the first step are for that step, which applies them (a read
            // here must not drop them, nor a later set revive them).
            self.inputs_touched = self.pending_rates != self.rates;
            return;
        }
        if self.model_exchange {
            // Continuous (Real) inputs act at once; the discrete ones (pump
            // commands) and the modes change in event mode only, but for a
            // free body's direction, which acts on nothing until the new
            // inputs resist it.
            let mut now = self.model.inputs().clone();
            for v in self.own_variables(Causality::Input, VarType::Real) {
                if let (Some(slot), Some(x)) = (now.real_mut(v.vr), self.pending.real(v.vr)) {
                    *slot = x;
                }
            }
            self.inputs_touched = now != self.pending;
            self.model.align_free_motion(self.time, &self.x);
            self.modes = self.model.mode();
            self.model.set_inputs(self.time, &now, &[]);
            return;
        }
        self.sample_now();
        self.model.set_mode(self.modes);
        self.model.align_free_motion(self.time, &self.x);
        self.modes = self.model.mode();
        self.restart_here(true);
        self.rates = self.pending_rates;
        self.ramping = self.rates.iter().any(|&r| r != 0.0);
        self.model
            .set_inputs(self.time, &self.pending.clone(), &self.rates);
        // A changed input can contradict a mode (a load step that frees a
        // stuck shaft): settle now, so outputs read before the next step
        // see it. A failure here surfaces again at the next doStep. Each
        // switching is an event at the communication time, logged and
        // counted with the next step's (`report_events`).
        let (ahead, t) = (&mut self.ahead, self.time);
        if self
            .integrator
            .settle(&mut self.model, |k| ahead.push(k, t))
            .is_ok()
        {
            self.x = self.integrator.x;
            self.modes = self.model.mode();
        }
    }

    /// This model's variables of one causality and type.
    fn own_variables(
        &self,
        causality: Causality,
        ty: VarType,
    ) -> impl Iterator<Item = &'static Variable> {
        let model = self.model_index;
        VARIABLES
            .iter()
            .filter(move |v| v.causality == causality && v.var_type == ty && v.in_model(model))
    }

    /// Put the integrator and the model's modes back at the communication
    /// time. The peaks of the step that ended there stand until the next
    /// step starts, where the integrator still holds that step
    /// (`keep_peaks`); after a failed step it does not, and they are the
    /// state's there.
    fn restart_here(&mut self, keep_peaks: bool) {
        self.sample_now();
        // What the integrator located ahead under the old inputs is gone;
        // what inputs switched here stands (the modes keep it).
        let before = std::mem::take(&mut self.ahead);
        for &(k, t) in before.first.iter().take(before.count) {
            if t <= self.time {
                self.ahead.push(k, t);
            }
        }
        let peaks = keep_peaks.then(|| self.integrator.peaks::<P, E>(self.time, &self.x));
        self.model.set_mode(self.modes);
        self.integrator.reset(self.time, self.x, self.q, self.modes);
        // The old step size is no guide after an input change: the
        // solution it was sized for may now change faster. (Unbounded, a
        // state that moves linearly under held inputs, such as a stuck
        // vehicle's shaft twist, lets the error control grow the step
        // without limit, and the next restart would start from there.)
        if self.last_step > 0.0 {
            self.integrator.h = self.integrator.h.min(self.last_step);
        }
        if let Some(p) = peaks {
            self.integrator.carry_peaks(p);
        }
    }

    /// Runs `f` on the simulation as it stands at the communication time:
    /// inputs applied, state sampled, and the model in the modes of that
    /// time (its own modes are those where the integrator has reached).
    pub(crate) fn at_time<R>(&mut self, f: impl FnOnce(&Self) -> R) -> R {
        self.sync_inputs();
        self.sample_now();
        let ahead = self.model.mode();
        self.model.set_mode(self.modes);
        let r = f(self);
        self.model.set_mode(ahead);
        r
    }

    /// The locals (state derivatives) at the communication time.
    pub fn locals(&mut self) -> P::Locals {
        self.at_time(|s| s.model.locals(s.time, &s.x))
    }

    /// The outputs at the communication time; the solver's counters in
    /// the outputs that have them.
    pub fn outputs(&mut self) -> P::Outputs {
        let mut out = self.at_time(|s| {
            // Model Exchange has no communication step: its peaks are now.
            let peaks = if s.model_exchange {
                s.x
            } else {
                s.integrator.peaks::<P, E>(s.time, &s.x)
            };
            s.model.outputs(s.time, &s.x, &s.q, &peaks)
        });
        let st = self.integrator.stats;
        let count = |n: u64| i32::try_from(n).unwrap_or(i32::MAX);
        let counts = [
            st.steps + st.rejected,
            st.rhs_evals,
            st.jacobian_evals,
            self.reported,
        ];
        for (vr, n) in P::SOLVER_COUNTERS.into_iter().zip(counts) {
            if let Some(slot) = out.integer_mut(vr) {
                *slot = count(n);
            }
        }
        out
    }

    /// Checks every field of a state that came from outside (a deserialized
    /// FMU state): values in their declared ranges, finite numbers, modes
    /// that agree with the state. Returns the first problem found.
    pub fn validate(&self) -> Result<(), String> {
        if MODELS.get(self.model_index).is_none() {
            return Err("the state names no model".into());
        }
        // Every field, the other models' of the same physics too: this
        // model never sets them, but a state from outside may carry
        // anything there.
        let params = self.model.parameters();
        let inputs = self.model.inputs();
        values::check_held_values(VARIABLES.iter(), |v| match v.causality {
            Causality::Parameter => [(values::value_in(params, v), "parameter"), (None, "")],
            Causality::Input => [
                (values::value_in(&self.pending, v), "input"),
                (values::value_in(inputs, v), "active input"),
            ],
            _ => [(None, ""), (None, "")],
        })?;
        let all_finite = |name: &str, vals: &[f64]| {
            if vals.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(format!("{name} is not finite"))
            }
        };
        // The integrator first: sampling reads its fields (an index among
        // them), and a corrupt one must be refused, not panic.
        self.integrator
            .validate()
            .map_err(|e| format!("integrator: {e}"))?;
        let mut now = self.clone();
        now.sample_now();
        all_finite("the state", now.x.as_slice())?;
        // The cached state too, sampled or not: nothing non-finite is kept.
        all_finite("the cached state", self.x.as_slice())?;
        all_finite("the cached energy integrals", self.q.as_slice())?;
        all_finite("the energy integrals", now.q.as_slice())?;
        all_finite("the clock", &[self.time, self.start_time, self.last_step])?;
        all_finite("the input rates", &self.rates)?;
        all_finite("the input rates set", &self.pending_rates)?;
        let n = P::REAL_INPUTS.len().min(MAX_RATES);
        if self.rates[n..]
            .iter()
            .chain(&self.pending_rates[n..])
            .any(|&r| r != 0.0)
            || self.ramping != self.rates.iter().any(|&r| r != 0.0)
        {
            return Err("the input rates are corrupt".into());
        }
        if self.last_step < 0.0 {
            return Err("the last communication step is negative".into());
        }
        all_finite("the input drift", &self.drift)?;
        if let Some((t, u)) = &self.accepted {
            all_finite("the last accepted step's inputs", &[*t])?;
            all_finite("the last accepted step's inputs", u)?;
        }
        if self.drift[n..].iter().any(|&r| r != 0.0)
            || self
                .accepted
                .is_some_and(|(_, u)| u[n..].iter().any(|&v| v != 0.0))
        {
            return Err("the input drift is corrupt".into());
        }
        if let Some(s) = &self.settled {
            all_finite("the settled event's time and state", &[s.time])?;
            all_finite("the settled event's time and state", s.x.as_slice())?;
            all_finite("the settled event's time and state", &s.extra)?;
            if s.extra.len() > self.model.extra_states().len() {
                return Err("the settled event's state is corrupt".into());
            }
        }
        if let Some(stop) = self.stop_time {
            if stop.is_nan() || stop < self.start_time {
                return Err("the stop time is NaN or before the start time".into());
            }
        }
        if self.time < self.start_time {
            return Err("the clock runs backwards".into());
        }
        if !(TOLERANCE_RANGE.0..=TOLERANCE_RANGE.1).contains(&self.tolerance) {
            return Err(format!(
                "tolerance {:?} is outside the accepted range",
                self.tolerance
            ));
        }
        // The model as at the communication time, and as where the
        // integrator has reached.
        let m = self.model_index;
        let me = self.model_exchange;
        self.model.check(m, self.time, &now.x, &now.modes, me)?;
        let ahead = self.integrator.t.max(self.time);
        self.model
            .check(m, ahead, &self.integrator.x, &self.model.mode(), me)?;
        let limit = crate::solver::COUNTER_LIMIT;
        if [
            self.events.count as u64,
            self.ahead.count as u64,
            self.reported,
        ]
        .iter()
        .any(|&n| n > limit)
        {
            return Err("the event counters are corrupt".into());
        }
        for &(k, t) in self.events.first.iter().chain(&self.ahead.first) {
            if !(t.is_finite() && (k < E || k == usize::MAX)) {
                return Err("the event record is corrupt".into());
            }
        }
        Ok(())
    }

    /// The name of event indicator k (or of a re-check that switched).
    pub fn event_name(k: usize) -> &'static str {
        P::EVENT_NAMES.get(k).copied().unwrap_or("mode re-check")
    }

    /// The integrator's failure in the model's words: a switching that
    /// chatters by its name, which a Co-Simulation user knows, not only by
    /// the indicator's number.
    pub(crate) fn describe_failure(e: &SolverError) -> String {
        match *e {
            SolverError::Chattering { t, indicator } => format!(
                "the {} switching (event indicator {indicator}) keeps switching without time \
                 advancing at t = {t:?} s",
                Self::event_name(indicator)
            ),
            _ => e.to_string(),
        }
    }

    pub fn describe_modes(&self) -> String {
        P::describe_mode(&self.modes)
    }

    /// Advance from the communication point `t` by `h`. On failure the
    /// state before the call is kept, and the time the integrator reached
    /// is reported.
    #[inline]
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), StepFailure> {
        if self.step_within(t, h).is_some() {
            return Ok(());
        }
        if !(h > 0.0 && h <= f64::MAX && self.is_now(t, h) && t + h > self.time)
            || crate::instance::past_stop(self.stop_time, t + h).is_some()
        {
            return Err(self.refusal(t, h));
        }
        self.last_step = h;
        self.integrate_to(t + h)
    }

    /// The common case of `do_step`, and nothing else: a valid step while
    /// nothing was set since the last one and the integrator's last step
    /// already covers the new point. Returns the time reached, if it
    /// applied. It cannot panic (comparisons, stores and, with ramped inputs,
    /// clamps to the table's bounds, which are ordered), so the FMI
    /// layer may try it before setting up its panic barrier.
    #[inline(always)]
    pub fn step_within(&mut self, t: f64, h: f64) -> Option<f64> {
        let t_end = t + h;
        let applies = !self.inputs_touched
            && h > 0.0
            && t_end <= self.integrator.t
            && self.stop_time.is_none_or(|stop| t_end <= stop)
            && self.is_now(t, h)
            && t_end > self.time
            // (A switching to report goes the long way, which logs it.)
            && (self.ahead.count == 0 || self.ahead.first[0].1 > t_end);
        if applies {
            self.integrator.mark_peaks(self.time, None);
            self.events.count = 0;
            self.move_within(t_end);
            return Some(t_end);
        }
        None
    }

    /// Moves the communication time to `t_end`, inside the integrator's
    /// last step: the state there is sampled when first needed.
    #[inline(always)]
    fn move_within(&mut self, t_end: f64) {
        if self.ramping {
            self.end_ramps(t_end);
        }
        self.time = t_end;
        self.sampled = false;
    }

    /// After a step over which inputs ramped: they hold the values they
    /// reached (within their declared bounds), and their rates are 0 again
    /// until the master sets new ones.
    #[cold]
    fn end_ramps(&mut self, t_end: f64) {
        let dt = t_end - self.time;
        for (i, &vr) in P::REAL_INPUTS.iter().enumerate() {
            let rate = self.rates[i];
            if rate == 0.0 {
                continue;
            }
            if let (Some(slot), Some(v)) =
                (self.pending.real_mut(vr), crate::variables::variable(vr))
            {
                *slot = (*slot + rate * dt).clamp(v.min, v.max);
            }
        }
        self.pending_rates = [0.0; MAX_RATES];
        self.inputs_touched = true;
    }

    /// Whether `t`, the point of a step `h`, is the FMU's time, to rounding.
    #[inline(always)]
    fn is_now(&self, t: f64, h: f64) -> bool {
        crate::instance::is_now(self.time, t, h)
    }

    #[cold]
    #[inline(never)]
    fn refusal(&self, t: f64, h: f64) -> StepFailure {
        let reason = if !(h.is_finite() && h > 0.0) {
            format!("communication step {h:?} must be positive and finite")
        } else if !self.is_now(t, h) {
            format!(
                "communication point {t:?} does not match the FMU's time {:?}",
                self.time
            )
        } else if let Some(past) = crate::instance::past_stop(self.stop_time, t + h) {
            past
        } else {
            format!("step {h:?} is too small to advance from t = {t:?}")
        };
        StepFailure {
            kind: FailureKind::Refused,
            reason,
            time_reached: self.time,
            advice: "",
        }
    }

    /// Moves the switchings located ahead, up to `t_end` (to rounding) into the
    /// step's record. (The record keeps the times of the first eight; any
    /// beyond them are reported with the step that passes the eighth.)
    fn report_events(&mut self, t_end: f64) {
        if self.ahead.count == 0 {
            return;
        }
        let slack = 1e-12 * t_end.abs().max(1.0);
        let p = self.ahead;
        let known = p.count.min(p.first.len());
        let due = p.first[..known]
            .iter()
            .take_while(|e| e.1 <= t_end + slack)
            .count();
        let due = if due == known { p.count } else { due };
        for &(k, t) in &p.first[..due.min(known)] {
            self.events.push(k, t);
        }
        self.events.count += due.saturating_sub(known);
        self.reported += due as u64;
        self.ahead = EventRecord::default();
        for &(k, t) in &p.first[due.min(known)..known] {
            self.ahead.push(k, t);
        }
    }

    #[inline(never)]
    fn integrate_to(&mut self, t_end: f64) -> Result<(), StepFailure> {
        self.sync_inputs();
        // The state at the communication point, taken before the integrator
        // steps on: a failed step keeps it, and the internal step that
        // covered it may be gone by then. The peaks start there.
        self.sample_now();
        self.integrator.mark_peaks(self.time, Some(self.x));
        self.events.count = 0;
        // What inputs switched here leads the record (`apply_inputs`).
        let now = self.time;
        let switched_here = self.ahead.first[..self.ahead.count.min(self.ahead.first.len())]
            .iter()
            .take_while(|e| e.1 <= now)
            .count();
        let ahead = &mut self.ahead;
        let r = self
            .integrator
            .advance_to(&mut self.model, t_end, |k, te| ahead.push(k, te));
        let (reason, reached, advice) = match r {
            Ok(()) => {
                // Accepted steps are finite (checked in the integrator), and
                // so is their continuous output; GetReal checks again.
                self.report_events(t_end);
                self.move_within(t_end);
                return Ok(());
            }
            Err(SolverError::TooManySteps { t }) => (
                format!(
                    "the step needs more than max_internal_steps = {} internal steps",
                    self.model.max_internal_steps()
                ),
                t,
                "Raise max_internal_steps, or take shorter communication steps",
            ),
            Err(e) => (
                Self::describe_failure(&e),
                e.time(),
                "With inputs coupled to another FMU's outputs, a smaller communication step may keep \
                 the coupling stable (the recommended step: README, \"Coupling to a drivetrain\", in the \
                 project's repository)",
            ),
        };
        // Keep the state at the communication point; start over from it,
        // with what the inputs switched there and nothing the failed step
        // located (not even at its start: its modes are undone).
        self.ahead.count = switched_here;
        self.restart_here(false);
        Err(StepFailure {
            kind: FailureKind::Integration,
            reason,
            time_reached: reached,
            advice,
        })
    }
}

impl<P, const N: usize, const Q: usize, const E: usize> Simulation<P, N, Q, E>
where
    P: Physics<N, Q, E>,
{
    /// fmi2SetRealInputDerivatives: the first derivative of Real input `vr`
    /// over the next step (docs/model.md §12).
    pub fn set_input_derivative(&mut self, vr: u32, order: i32, value: f64) -> Result<(), String> {
        let v = crate::instance::values::typed(self.model_index, vr, VarType::Real)?;
        let i = P::REAL_INPUTS
            .iter()
            .position(|&r| r == vr)
            .filter(|_| v.causality == Causality::Input)
            .ok_or_else(|| format!("{} is not a Real input", v.name))?;
        if order != 1 {
            return Err(format!(
                "{}: derivative of order {order}; inputs are interpolated to first order only",
                v.name
            ));
        }
        if !value.is_finite() {
            return Err(format!(
                "the derivative of {} = {value:?} is not a finite number; value kept",
                v.name
            ));
        }
        self.pending_rates[i] = value;
        self.inputs_touched = true;
        Ok(())
    }

    /// fmi2GetRealOutputDerivatives: the first time derivative of Real
    /// output `vr` at the communication time, with the inputs' rates set
    /// for the next step. A state's or an integral's is its right-hand
    /// side; any other's a difference along the trajectory (states,
    /// quadratures, time and ramping inputs moved together) over 1e-7
    /// max(|t|, 1) s, at most 1e-6 s, and at least 64 rounding steps of the
    /// time. The difference is one-sided, forwards: what a master
    /// extrapolates over the next step is the right derivative, and it
    /// differs from the left one where an input sits at its clamp
    /// (valve_opening = 1, say).
    pub fn output_derivative(&mut self, vr: u32, order: i32) -> Result<f64, String> {
        let v = crate::instance::values::typed(self.model_index, vr, VarType::Real)?;
        if v.causality != Causality::Output {
            return Err(format!("{} is not an output", v.name));
        }
        if order != 1 {
            return Err(format!(
                "{}: derivative of order {order}; outputs have first derivatives only (maxOutputDerivativeOrder = 1)",
                v.name
            ));
        }
        let states = MODELS[self.model_index].states;
        let d = self.at_time(|s| {
            let (dx, dq) = s.model.rhs(s.time, &s.x);
            // A state's, an integral's (Model Exchange's states after the
            // N implicit ones) exactly: a difference of an integral loses
            // digits as it grows.
            match states.iter().position(|&st| st == vr) {
                Some(i) if i < N => return dx[i],
                Some(i) if i < N + Q => return dq[i - N],
                _ => {}
            }
            // Short against the fastest dynamics (1e-7 |t| was 0.1 s at
            // t = 1e6, longer than a valve's lag), yet many rounding steps
            // of the time, and one it represents exactly: time, state and
            // ramping inputs move by the same amount.
            let want = (1e-7 * s.time.abs().max(1.0))
                .min(1e-6)
                .max(64.0 * f64::EPSILON * s.time.abs());
            let h = (s.time + want) - s.time;
            let at = |k: f64| {
                let (t, x, q) = (s.time + k * h, s.x + dx * (k * h), s.q + dq * (k * h));
                // The peaks of a step that starts here: the running maximum
                // from now, which holds while its state falls.
                s.model
                    .outputs(t, &x, &q, &x.sup(&s.x))
                    .real(vr)
                    .unwrap_or(0.0)
            };
            one_sided_slope(at(0.0), at(1.0), at(2.0), h)
        });
        if d.is_finite() {
            Ok(d)
        } else {
            Err(format!("the derivative of {} is not finite", v.name))
        }
    }
}

/// The name of the i-th of `vrs` (a model's states or derivatives), for a
/// message.
pub(crate) fn nth_name(vrs: &[u32], i: usize) -> &'static str {
    vrs.get(i).map_or("?", |&r| crate::variables::name_of(r))
}

/// The slope at 0 from values at 0, h and 2h (h may be negative): one-sided
/// and of second order, exact for a quadratic, where a central difference
/// would straddle a bound. Formed from the differences, so that a flat
/// output (a peak while its pressure falls) has slope 0 exactly: 4 f1 -
/// 3 f0 - f2 rounds, and over h = 1e-7 s a few rounding steps of 1e7 Pa
/// came out as +-0.04 Pa/s.
pub(crate) fn one_sided_slope(f0: f64, f1: f64, f2: f64, h: f64) -> f64 {
    (4.0 * (f1 - f0) - (f2 - f0)) / (2.0 * h)
}

/// What a get call evaluates at most once however many values it reads.
pub struct Evaluated<P, const N: usize, const Q: usize, const E: usize>
where
    P: Physics<N, Q, E>,
{
    outputs: Option<P::Outputs>,
    locals: Option<P::Locals>,
}

impl<P, const N: usize, const Q: usize, const E: usize> Default for Evaluated<P, N, Q, E>
where
    P: Physics<N, Q, E>,
{
    fn default() -> Self {
        Evaluated {
            outputs: None,
            locals: None,
        }
    }
}

impl<P, const N: usize, const Q: usize, const E: usize> Scratch for Evaluated<P, N, Q, E> where
    P: Physics<N, Q, E>
{
}

impl<P, const N: usize, const Q: usize, const E: usize> Simulation<P, N, Q, E>
where
    P: Physics<N, Q, E>,
{
    /// The struct a variable's value is read from: its outputs and locals
    /// evaluated once per call.
    fn read<T>(
        &mut self,
        v: &Variable,
        e: &mut Evaluated<P, N, Q, E>,
        get: impl Fn(&dyn Slots) -> Option<T>,
    ) -> Option<T> {
        match v.causality {
            Causality::Parameter => get(self.model.parameters()),
            Causality::Input => get(&self.pending),
            Causality::Output => {
                let o = match e.outputs {
                    Some(ref o) => o,
                    None => e.outputs.insert(self.outputs()),
                };
                get(o)
            }
            Causality::Local => {
                let l = match e.locals {
                    Some(ref l) => l,
                    None => e.locals.insert(self.locals()),
                };
                get(l)
            }
        }
    }

    /// Stores a checked value in the parameter or input slot of `v`; a
    /// parameter resets the state at the start time, an input waits for
    /// the next step or output read.
    fn store<T>(
        &mut self,
        v: &Variable,
        value: T,
        slot: impl Fn(&mut dyn Slots) -> Option<&mut T>,
    ) {
        let stored = match v.causality {
            Causality::Parameter => slot(self.model.parameters_mut()).map(|s| *s = value),
            Causality::Input => slot(&mut self.pending).map(|s| *s = value),
            Causality::Output | Causality::Local => None,
        };
        debug_assert!(stored.is_some(), "{} has no slot", v.name);
        match v.causality {
            Causality::Parameter => self.prepare_initial_state(),
            Causality::Input => self.inputs_touched = true,
            _ => {}
        }
    }
}

impl<P, const N: usize, const Q: usize, const E: usize> Values for Simulation<P, N, Q, E>
where
    P: Physics<N, Q, E>,
{
    type Scratch = Evaluated<P, N, Q, E>;

    fn model_index(&self) -> usize {
        self.model_index
    }
    fn initialized(&self) -> bool {
        self.initialized
    }
    fn read_real(&mut self, v: &Variable, e: &mut Self::Scratch) -> Option<f64> {
        self.read(v, e, |s| s.real(v.vr))
    }
    fn read_integer(&mut self, v: &Variable, e: &mut Self::Scratch) -> Option<i32> {
        self.read(v, e, |s| s.integer(v.vr))
    }
    fn read_boolean(&mut self, v: &Variable, e: &mut Self::Scratch) -> Option<bool> {
        self.read(v, e, |s| s.boolean(v.vr))
    }
    fn write_real(&mut self, v: &Variable, x: f64) {
        self.store(v, x, |s| s.real_mut(v.vr))
    }
    fn write_integer(&mut self, v: &Variable, x: i32) {
        self.store(v, x, |s| s.integer_mut(v.vr))
    }
    fn write_boolean(&mut self, v: &Variable, x: bool) {
        self.store(v, x, |s| s.boolean_mut(v.vr))
    }
}

#[cfg(test)]
mod tests;
