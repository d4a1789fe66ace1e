//! One simulation run of the model: parameters and inputs as the importer
//! set them, the continuous state, the integrator and the clock. The whole
//! instance state is this one plain struct, so saving or restoring an FMU
//! state is a copy.

mod me;
pub use me::{EventUpdate, NOMINALS};

use crate::model::{self, Model, Modes, Pump, NE, NQ, NX, STATE_SCALE};
use crate::solver::{Integrator, SolverError, Vector};
use crate::variables::{
    variable_in, Causality, Inputs, Locals, Outputs, Parameters, VarType, Variable, MODELS,
};

/// The tightest and loosest tolerances the integrator accepts.
pub const TOLERANCE_RANGE: (f64, f64) = (1e-12, 1e-2);

/// How a value that was set was taken.
#[derive(Debug, Clone, PartialEq)]
pub enum Taken {
    Exactly,
    /// Brought into the declared range; the text says how.
    Clamped(String),
}

/// Switchings recorded during the last step, for the event log.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EventRecord {
    pub count: usize,
    pub first: [(usize, f64); 8],
}

impl EventRecord {
    fn push(&mut self, k: usize, t: f64) {
        if self.count < self.first.len() {
            self.first[self.count] = (k, t);
        }
        self.count += 1;
    }

    pub fn name(k: usize) -> &'static str {
        model::EVENT_NAMES
            .get(k)
            .copied()
            .unwrap_or("mode re-check")
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FailureKind {
    /// The call's arguments were refused; nothing was attempted.
    Refused,
    /// The integrator could not complete the step.
    Integration,
}

#[derive(Clone, Debug)]
pub struct StepFailure {
    pub kind: FailureKind,
    pub reason: String,
    pub time_reached: f64,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Simulation {
    /// Which FMU this is: an index into `MODELS`.
    pub model_index: usize,
    pub model: Model,
    /// Inputs as last set; they reach the model at the next step or output read.
    pub(crate) pending: Inputs,
    /// An input was set since they last reached the model (saves comparing
    /// all inputs on every step).
    pub(crate) inputs_touched: bool,
    pub start_time: f64,
    pub stop_time: Option<f64>,
    pub tolerance: f64,
    /// The communication time, and the state and modes there: sampled
    /// from the integrator (which may have run ahead) when first needed
    /// after a step, so a doStep whose outputs nobody reads costs nothing
    /// more than the integration.
    pub time: f64,
    pub x: Vector<NX>,
    pub q: Vector<NQ>,
    pub modes: Modes,
    sampled: bool,
    pub integrator: Integrator<NX, NQ, Modes>,
    pub initialized: bool,
    /// Model Exchange: the importer integrates; modes switch only in event
    /// mode, and x, q, modes are set by the importer, never sampled.
    pub model_exchange: bool,
    pub events: EventRecord,
}

impl Default for Simulation {
    fn default() -> Self {
        Self::new(0)
    }
}

/// The pump of model `MODELS[index]`.
pub fn pump_of(index: usize) -> Option<Pump> {
    MODELS.get(index).and_then(|m| Pump::of_model(m.identifier))
}

impl Simulation {
    /// A fresh instance of model `MODELS[index]` (which must exist).
    pub fn new(index: usize) -> Self {
        let pump = pump_of(index).expect("every model in the table has a pump");
        let tol = MODELS[index].default_tolerance;
        let mut s = Simulation {
            model_index: index,
            model: Model::new(pump, Parameters::for_model(index), Inputs::for_model(index)),
            pending: Inputs::for_model(index),
            inputs_touched: false,
            start_time: 0.0,
            stop_time: None,
            tolerance: tol,
            time: 0.0,
            x: Vector::<NX>::zeros(),
            q: Vector::<NQ>::zeros(),
            modes: Modes::default(),
            sampled: true,
            integrator: Self::integrator_for(tol, 0.0),
            initialized: false,
            model_exchange: false,
            events: EventRecord::default(),
        };
        s.prepare_initial_state();
        s
    }

    fn integrator_for(tol: f64, t: f64) -> Integrator<NX, NQ, Modes> {
        Integrator::new(
            tol,
            Vector::<NX>::from(STATE_SCALE) * tol,
            t,
            Vector::<NX>::zeros(),
            Vector::<NQ>::zeros(),
            Modes::default(),
        )
    }

    /// fmi2SetupExperiment's arguments; `None` tolerance means the default.
    pub fn setup(
        &mut self,
        tolerance: Option<f64>,
        start: f64,
        stop: Option<f64>,
    ) -> Result<Taken, String> {
        if !start.is_finite() {
            return Err(format!("start time {start} is not finite"));
        }
        if let Some(stop) = stop {
            if stop.is_nan() || stop < start {
                return Err(format!("stop time {stop} is before start time {start}"));
            }
        }
        let mut taken = Taken::Exactly;
        let tol = match tolerance {
            None => MODELS[self.model_index].default_tolerance,
            Some(t) if !(t.is_finite() && t > 0.0) => {
                return Err(format!("tolerance {t} must be a positive finite number"));
            }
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
        self.integrator = Self::integrator_for(tol, start);
        self.prepare_initial_state();
        Ok(taken)
    }

    /// The state at the start time from the parameters and inputs now set
    /// (recomputed while the importer may still change them).
    fn prepare_initial_state(&mut self) {
        self.model.inputs = self.pending.clone();
        self.time = self.start_time;
        self.x = self.model.initialize(self.start_time);
        self.q = Vector::<NQ>::zeros();
        self.modes = self.model.modes;
        self.sampled = true;
    }

    /// Brings `x`, `q` and `modes` up to the communication time.
    fn sample_now(&mut self) {
        if !self.sampled {
            let s = self.integrator.sample(self.time);
            self.x = s.x;
            self.q = s.q;
            self.modes = s.mode.unwrap_or(self.model.modes);
            self.sampled = true;
        }
    }

    /// Leave initialisation: the state at the start time is fixed from here.
    pub fn initialize(&mut self) -> Result<(), String> {
        self.prepare_initial_state();
        self.integrator = Self::integrator_for(self.tolerance, self.time);
        self.integrator.max_steps = self.model.params.max_internal_steps.max(1) as u64;
        self.integrator.reset(self.time, self.x, self.q, self.modes);
        // Make the modes consistent with the initial state before the first step.
        self.integrator
            .settle(&mut self.model)
            .map_err(|e| e.to_string())?;
        self.x = self.integrator.x;
        self.modes = self.model.modes;
        if !self.x.iter().all(|v| v.is_finite()) {
            return Err("the initial state is not finite".into());
        }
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
        if self.pending == self.model.inputs {
            return;
        }
        if !self.initialized {
            self.prepare_initial_state();
            return;
        }
        if self.model_exchange {
            // Continuous (Real) inputs act at once; the discrete ones (pump
            // commands) and the modes change in event mode only.
            let mut now = self.model.inputs.clone();
            for v in crate::variables::VARIABLES
                .iter()
                .filter(|v| v.causality == Causality::Input && v.var_type == VarType::Real)
            {
                if let (Some(slot), Some(x)) = (now.real_mut(v.vr), self.pending.real(v.vr)) {
                    *slot = x;
                }
            }
            self.inputs_touched = now != self.pending;
            self.model.set_inputs(self.time, &now);
            return;
        }
        self.restart_here();
        self.model.set_inputs(self.time, &self.pending);
        // A changed input can contradict a mode (a load step that frees a
        // stuck shaft): settle now, so outputs read before the next step
        // see it. A failure here surfaces again at the next doStep.
        if self.integrator.settle(&mut self.model).is_ok() {
            self.x = self.integrator.x;
            self.modes = self.model.modes;
        }
    }

    /// Put the integrator and the model's modes back at the communication time.
    fn restart_here(&mut self) {
        self.sample_now();
        self.model.modes = self.modes;
        self.integrator.reset(self.time, self.x, self.q, self.modes);
    }

    /// Runs `f` on the simulation as it stands at the communication time:
    /// inputs applied, state sampled, and the model in the modes of that
    /// time (its own modes are those where the integrator has reached).
    pub(crate) fn at_time<R>(&mut self, f: impl FnOnce(&Self) -> R) -> R {
        self.sync_inputs();
        self.sample_now();
        let ahead = self.model.modes;
        self.model.modes = self.modes;
        let r = f(self);
        self.model.modes = ahead;
        r
    }

    /// The locals (state derivatives) at the communication time.
    pub fn locals(&mut self) -> Locals {
        self.at_time(|s| s.model.locals(s.time, &s.x))
    }

    pub fn outputs(&mut self) -> Outputs {
        let mut out = self.at_time(|s| s.model.outputs(s.time, &s.x, &s.q));
        let st = self.integrator.stats;
        let count = |n: u64| i32::try_from(n).unwrap_or(i32::MAX);
        out.solver_steps = count(st.steps + st.rejected);
        out.solver_rhs_evaluations = count(st.rhs_evals);
        out.solver_jacobian_evaluations = count(st.jacobian_evals);
        out.solver_events = count(st.events);
        out
    }

    pub fn get_boolean(&mut self, vr: u32) -> Option<bool> {
        let v = self.variable(vr)?;
        match v.causality {
            Causality::Parameter => self.model.params.boolean(vr),
            Causality::Input => self.pending.boolean(vr),
            Causality::Output => self.outputs().boolean(vr),
            Causality::Local => self.locals().boolean(vr),
        }
    }

    /// Values for a list of references, or the reason none is given. The
    /// outputs are evaluated once for the whole list.
    pub fn get_reals(&mut self, vrs: &[u32], out: &mut [f64]) -> Result<(), String> {
        // A master reads its outputs at every communication point, so the
        // loop is kept lean: the reasons for a refusal are found out of line.
        let mut outputs: Option<Outputs> = None;
        let mut locals: Option<Locals> = None;
        for (slot, &vr) in out.iter_mut().zip(vrs) {
            let value = match self.variable(vr) {
                Some(v) if v.var_type == VarType::Real => match v.causality {
                    Causality::Parameter => self.model.params.real(vr),
                    Causality::Input => self.pending.real(vr),
                    Causality::Output => {
                        let o = match outputs {
                            Some(ref o) => o,
                            None => outputs.insert(self.outputs()),
                        };
                        o.real(vr)
                    }
                    Causality::Local => {
                        let l = match locals {
                            Some(ref l) => l,
                            None => locals.insert(self.locals()),
                        };
                        l.real(vr)
                    }
                },
                _ => None,
            };
            match value {
                Some(x) => *slot = x,
                None => return Err(self.not_a_real(vr)),
            }
        }
        Ok(())
    }

    #[cold]
    #[inline(never)]
    fn not_a_real(&self, vr: u32) -> String {
        match self.lookup(vr) {
            Err(e) => e,
            Ok(v) if v.var_type != VarType::Real => format!(
                "{} (value reference {vr}) is a {:?}, not a Real",
                v.name, v.var_type
            ),
            Ok(v) => format!("{} has no Real value", v.name),
        }
    }

    /// Sets a list of values all or nothing: if one is refused, none is
    /// taken. Returns the clamping notes of the values taken.
    pub fn set_all<T: Copy>(
        &mut self,
        vrs: &[u32],
        values: &[T],
        mut set: impl FnMut(&mut Self, u32, T) -> Result<Taken, String>,
    ) -> Result<Vec<String>, String> {
        let saved = (self.model.params.clone(), self.pending.clone());
        let mut notes = Vec::new();
        for (&vr, &value) in vrs.iter().zip(values) {
            match set(self, vr, value) {
                Ok(Taken::Exactly) => {}
                Ok(Taken::Clamped(n)) => notes.push(n),
                Err(e) => {
                    let changed_params = self.model.params != saved.0;
                    (self.model.params, self.pending) = saved;
                    if changed_params {
                        self.prepare_initial_state();
                    }
                    return Err(e);
                }
            }
        }
        Ok(notes)
    }

    /// The variable with value reference `vr` in this instance's model.
    fn variable(&self, vr: u32) -> Option<&'static Variable> {
        variable_in(self.model_index, vr)
    }

    /// As `variable`, with the reason when there is none.
    fn lookup(&self, vr: u32) -> Result<&'static Variable, String> {
        self.variable(vr)
            .ok_or_else(|| match crate::variables::variable(vr) {
                Some(v) => format!(
                    "value reference {vr} ({}) is not a variable of {}",
                    v.name, MODELS[self.model_index].identifier
                ),
                None => format!("unknown value reference {vr}"),
            })
    }

    /// The variable behind `vr`, if it is one of type `ty`.
    fn typed(&self, vr: u32, ty: VarType) -> Result<&'static Variable, String> {
        let v = self.lookup(vr)?;
        if v.var_type != ty {
            let article = if ty == VarType::Integer { "an" } else { "a" };
            return Err(format!(
                "{} (value reference {vr}) is not {article} {ty:?}",
                v.name
            ));
        }
        Ok(v)
    }

    /// Refuses a parameter once initialised: all are fixed.
    fn not_fixed(&self, v: &Variable) -> Result<(), String> {
        if v.causality == Causality::Parameter && self.initialized {
            return Err(format!(
                "{} is a fixed parameter and cannot change after initialisation",
                v.name
            ));
        }
        Ok(())
    }

    /// Stores a checked value in the parameter or input slot of `v` (the
    /// calculated variables are refused); a parameter resets the state at
    /// the start time, an input waits for the next step or output read.
    fn store<T>(
        &mut self,
        v: &Variable,
        value: T,
        parameter: impl FnOnce(&mut Parameters) -> Option<&mut T>,
        input: impl FnOnce(&mut Inputs) -> Option<&mut T>,
    ) -> Result<(), String> {
        let slot = match v.causality {
            Causality::Output | Causality::Local => {
                return Err(format!(
                    "{} is calculated by the FMU and cannot be set",
                    v.name
                ))
            }
            Causality::Parameter => parameter(&mut self.model.params),
            Causality::Input => input(&mut self.pending),
        };
        *slot.ok_or_else(|| format!("{} is not settable", v.name))? = value;
        self.inputs_touched |= v.causality == Causality::Input;
        if v.causality == Causality::Parameter {
            self.prepare_initial_state();
        }
        Ok(())
    }

    /// Checks a Real against the table's declared bounds. Parameters out of
    /// range are refused (no physical meaning); inputs are clamped with a
    /// warning, as a master's extrapolated signal may overshoot a bound.
    pub fn set_real(&mut self, vr: u32, value: f64) -> Result<Taken, String> {
        let v = self.typed(vr, VarType::Real)?;
        if !value.is_finite() {
            return Err(format!(
                "{} = {value} is not a finite number; value kept",
                v.name
            ));
        }
        self.not_fixed(v)?;
        let mut taken = Taken::Exactly;
        let mut value = value;
        let below = value < v.min || (v.positive && value <= v.min);
        let above = value > v.max;
        match v.causality {
            Causality::Parameter if below || above => {
                let bound = if v.positive {
                    format!("> {}", v.min)
                } else {
                    format!(">= {}", v.min)
                };
                return Err(format!(
                    "{} = {value} {} is out of range (must be {bound}{}); value kept",
                    v.name,
                    v.unit,
                    if v.max.is_finite() {
                        format!(" and <= {}", v.max)
                    } else {
                        String::new()
                    }
                ));
            }
            Causality::Input if below || above => {
                let c = value.clamp(v.min, v.max);
                taken = Taken::Clamped(format!(
                    "{} = {value} {} is outside [{}, {}]; clamped to {c}",
                    v.name, v.unit, v.min, v.max
                ));
                value = c;
            }
            _ => {}
        }
        self.store(v, value, |p| p.real_mut(vr), |i| i.real_mut(vr))?;
        Ok(taken)
    }

    pub fn get_integer(&mut self, vr: u32) -> Option<i32> {
        let v = self.variable(vr)?;
        match v.causality {
            Causality::Parameter => self.model.params.integer(vr),
            Causality::Input => self.pending.integer(vr),
            Causality::Output => self.outputs().integer(vr),
            Causality::Local => self.locals().integer(vr),
        }
    }

    pub fn set_integer(&mut self, vr: u32, value: i32) -> Result<Taken, String> {
        let v = self.typed(vr, VarType::Integer)?;
        self.not_fixed(v)?;
        let x = value as f64;
        if x < v.min || x > v.max {
            return Err(format!(
                "{} = {value} is out of range [{}, {}]; value kept",
                v.name, v.min, v.max
            ));
        }
        self.store(v, value, |p| p.integer_mut(vr), |i| i.integer_mut(vr))?;
        Ok(Taken::Exactly)
    }

    /// Checks every field of a state that came from outside (a deserialized
    /// FMU state): values in their declared ranges, finite numbers, modes
    /// that agree with the state. Returns the first problem found.
    pub fn validate(&self) -> Result<(), String> {
        use crate::variables::VARIABLES;
        if pump_of(self.model_index) != Some(self.model.pump) {
            return Err("the state belongs to another model".into());
        }
        // Every field, the other model's too: this model never sets them,
        // but a state from outside may carry anything there.
        for v in VARIABLES
            .iter()
            .filter(|v| v.causality != Causality::Output)
        {
            // Inputs are checked as set and as in force.
            let sources: &[(&Inputs, &str)] = &[
                (&self.pending, "input"),
                (&self.model.inputs, "active input"),
            ];
            let values: Vec<(Option<f64>, &str)> = match (v.causality, v.var_type) {
                (Causality::Parameter, VarType::Real) => {
                    vec![(self.model.params.real(v.vr), "parameter")]
                }
                (Causality::Parameter, VarType::Integer) => {
                    vec![(self.model.params.integer(v.vr).map(f64::from), "parameter")]
                }
                (Causality::Input, VarType::Real) => {
                    sources.iter().map(|(i, w)| (i.real(v.vr), *w)).collect()
                }
                (Causality::Input, VarType::Integer) => sources
                    .iter()
                    .map(|(i, w)| (i.integer(v.vr).map(f64::from), *w))
                    .collect(),
                _ => continue,
            };
            for (value, what) in values {
                let x = value.ok_or_else(|| format!("{} is missing", v.name))?;
                if !x.is_finite() || x < v.min || x > v.max || (v.positive && x <= v.min) {
                    return Err(format!(
                        "{what} {} = {x} is out of its declared range",
                        v.name
                    ));
                }
            }
        }
        let all_finite = |name: &str, vals: &[f64]| {
            if vals.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(format!("{name} is not finite"))
            }
        };
        let mut now = self.clone();
        now.sample_now();
        let (x, modes) = (now.x, now.modes);
        all_finite("the state", x.as_slice())?;
        // The cached state too, sampled or not: nothing non-finite is kept.
        all_finite("the cached state", self.x.as_slice())?;
        all_finite("the cached energy integrals", self.q.as_slice())?;
        all_finite("the energy integrals", now.q.as_slice())?;
        all_finite(
            "the clock",
            &[self.time, self.start_time, self.model.valves.t_ref],
        )?;
        if let Some(stop) = self.stop_time {
            if stop.is_nan() || stop < self.start_time {
                return Err("the stop time is before the start time".into());
            }
        }
        if self.time < self.start_time || self.model.valves.t_ref > self.time {
            return Err("the clock runs backwards".into());
        }
        if !(TOLERANCE_RANGE.0..=TOLERANCE_RANGE.1).contains(&self.tolerance) {
            return Err(format!(
                "tolerance {} is outside the accepted range",
                self.tolerance
            ));
        }
        if self
            .model
            .valves
            .y_ref
            .iter()
            .any(|y| !(0.0..=1.0).contains(y))
        {
            return Err("a valve position is outside [0, 1]".into());
        }
        if (modes.stuck && x[model::WS] != 0.0)
            || (self.model.modes.stuck && self.integrator.x[model::WS] != 0.0)
        {
            return Err("the shaft is held by stiction but turning".into());
        }
        if x[model::WS] < 0.0 {
            return Err("the motor turns backwards".into());
        }
        let m = &self.model;
        if m.k != model::Coefficients::of(m.pump, &m.params, &m.inputs, &m.valves) {
            return Err("the derived coefficients disagree with the parameters".into());
        }
        self.integrator
            .validate()
            .map_err(|e| format!("integrator: {e}"))?;
        for &(k, t) in &self.events.first {
            if !(t.is_finite() && (k < NE || k == usize::MAX)) {
                return Err("the event record is corrupt".into());
            }
        }
        Ok(())
    }

    pub fn set_boolean(&mut self, vr: u32, value: bool) -> Result<Taken, String> {
        let v = self.typed(vr, VarType::Boolean)?;
        self.not_fixed(v)?;
        self.store(v, value, |p| p.boolean_mut(vr), |i| i.boolean_mut(vr))?;
        Ok(Taken::Exactly)
    }

    /// Advance from the communication point `t` by `h`. On failure the
    /// state before the call is kept, and the time the integrator reached
    /// is reported.
    #[inline]
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), StepFailure> {
        let t_end = t + h;
        // One comparison chain for the common case; the reasons are worked
        // out only for a refused call.
        let fine = h > 0.0 && h <= f64::MAX && self.is_now(t) && t_end > self.time;
        if !fine {
            return Err(self.refusal(t, h));
        }
        if !self.inputs_touched && t_end <= self.integrator.t {
            self.move_within(t_end);
            return Ok(());
        }
        self.integrate_to(t_end)
    }

    /// The common case of `do_step`, and nothing else: a valid step while
    /// nothing was set since the last one and the integrator's last step
    /// already covers the new point. Returns whether it applied. It cannot
    /// panic (comparisons and stores only), so the FMI layer may try it
    /// before setting up its panic barrier.
    #[inline(always)]
    pub fn step_within(&mut self, t: f64, h: f64) -> bool {
        let t_end = t + h;
        let applies = !self.inputs_touched
            && h > 0.0
            && t_end <= self.integrator.t
            && self.is_now(t)
            && t_end > self.time;
        if applies {
            self.move_within(t_end);
        }
        applies
    }

    /// Moves the communication time to `t_end`, inside the integrator's
    /// last step: the state there is sampled when first needed.
    #[inline(always)]
    fn move_within(&mut self, t_end: f64) {
        self.events.count = 0;
        self.time = t_end;
        self.sampled = false;
    }

    /// Whether `t` is the FMU's time, to rounding (a master may sum its
    /// steps differently). False for a non-finite `t`. (`if` rather than
    /// f64::max: the time is finite, and this runs on every doStep.)
    #[inline(always)]
    fn is_now(&self, t: f64) -> bool {
        let a = self.time.abs();
        let scale = if a > 1.0 { a } else { 1.0 };
        (t - self.time).abs() <= 1e-9 * scale
    }

    #[cold]
    #[inline(never)]
    fn refusal(&self, t: f64, h: f64) -> StepFailure {
        let reason = if !(h.is_finite() && h > 0.0) {
            format!("communication step {h} must be positive and finite")
        } else if !self.is_now(t) {
            format!(
                "communication point {t} does not match the FMU's time {}",
                self.time
            )
        } else {
            format!("step {h} is too small to advance from t = {t}")
        };
        StepFailure {
            kind: FailureKind::Refused,
            reason,
            time_reached: self.time,
        }
    }

    #[inline(never)]
    fn integrate_to(&mut self, t_end: f64) -> Result<(), StepFailure> {
        self.sync_inputs();
        // The state at the communication point, taken before the integrator
        // steps on: a failed step keeps it, and the internal step that
        // covered it may be gone by then.
        self.sample_now();
        self.events.count = 0;
        let events = &mut self.events;
        let r = self
            .integrator
            .advance_to(&mut self.model, t_end, |k, te| events.push(k, te));
        let (reason, reached) = match r {
            Ok(()) => {
                // Accepted steps are finite (checked in the integrator), and
                // so is their continuous output; GetReal checks again.
                self.time = t_end;
                self.sampled = false;
                return Ok(());
            }
            Err(SolverError::TooManySteps { t }) => (
                format!(
                    "the step needs more than max_internal_steps = {} internal steps",
                    self.model.params.max_internal_steps
                ),
                t,
            ),
            Err(e) => (e.to_string(), e.time()),
        };
        // Keep the state at the communication point; start over from it.
        self.restart_here();
        Err(StepFailure {
            kind: FailureKind::Integration,
            reason,
            time_reached: reached,
        })
    }
}

const _: () = assert!(NE == model::EVENT_NAMES.len());
