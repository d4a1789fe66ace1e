//! One run of a sampled controller (docs/DriveController.md "Sampling"):
//! samples every `sample_period` from the start time, each with the input as
//! the last communication point left it; the outputs hold between samples.
//! Co-Simulation only: there is no continuous state to hand an importer.

use crate::instance::values::{self, Scratch, Taken, Values};
use crate::instance::{EventRecord, EventUpdate, FailureKind, Interface, StepFailure};
use crate::model::controller::{self, Memory};
use crate::variables::drive_controller::{Inputs, Outputs, Parameters};
use crate::variables::{Causality, Slots, Variable, VARIABLES};

/// The events a controller logs (debug, `logEvents`).
pub const EVENT_NAMES: [&str; 3] = ["drive phase", "pump code", "brake"];

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SampledSimulation {
    pub model_index: usize,
    pub params: Parameters,
    /// The input as last set; a sample reads it.
    pub inputs: Inputs,
    pub start_time: f64,
    pub stop_time: Option<f64>,
    pub time: f64,
    pub initialized: bool,
    /// The samples taken (the next is at start_time + samples * period).
    pub samples: u64,
    pub memory: Memory,
    /// The outputs of the last sample (before the first: the start values).
    pub outputs: Outputs,
    pub events: EventRecord,
}

/// Nothing to evaluate per call: the outputs are held.
#[derive(Default)]
pub struct Held;

impl Scratch for Held {}

const NOT_ME: &str = "this model is Co-Simulation only";

/// The most samples one doStep takes (about a tenth of a second of CPU).
pub const MAX_SAMPLES_PER_STEP: f64 = 1e6;

impl SampledSimulation {
    pub fn new(index: usize) -> Self {
        SampledSimulation {
            model_index: index,
            params: Parameters::for_model(index),
            inputs: Inputs::for_model(index),
            start_time: 0.0,
            stop_time: None,
            time: 0.0,
            initialized: false,
            samples: 0,
            memory: Memory::default(),
            outputs: Outputs::for_model(index),
            events: EventRecord::default(),
        }
    }

    fn sample_time(&self, k: u64) -> f64 {
        self.start_time + k as f64 * self.params.sample_period
    }

    fn sample(&mut self) {
        let t = self.sample_time(self.samples);
        let (out, memory) =
            controller::sample(&self.params, &self.memory, t, self.inputs.vehicle_speed);
        let before = &self.outputs;
        for (k, changed) in [
            out.drive_phase != before.drive_phase,
            out.pump_code != before.pump_code,
            (out.brake_command > 0.0) != (before.brake_command > 0.0),
        ]
        .into_iter()
        .enumerate()
        {
            if changed && self.samples > 0 {
                self.events.push(k, t);
            }
        }
        self.outputs = out;
        self.memory = memory;
        self.samples += 1;
    }

    /// fmi2SetupExperiment's arguments, checked as for every model; a
    /// tolerance has nothing to act on here.
    pub fn setup(
        &mut self,
        tolerance: Option<f64>,
        start: f64,
        stop: Option<f64>,
    ) -> Result<Taken, String> {
        crate::instance::check_experiment(tolerance, start, stop)?;
        self.start_time = start;
        self.stop_time = stop;
        self.time = start;
        Ok(Taken::Exactly)
    }

    /// The first sample, when initialisation ends.
    pub fn initialize(&mut self) -> Result<(), String> {
        controller::check(&self.params)?;
        self.samples = 0;
        self.memory = Memory::default();
        self.events.count = 0;
        self.sample();
        self.events.count = 0;
        self.initialized = true;
        Ok(())
    }

    /// Whether `t`, the point of a step `h`, is the FMU's time, to rounding.
    fn is_now(&self, t: f64, h: f64) -> bool {
        crate::instance::is_now(self.time, t, h)
    }

    /// Advance from `t` by `h`: every sample in (t, t + h], the one at the
    /// end included (to rounding), with the input of this step.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), StepFailure> {
        // The step first: whether t is now depends on h.
        let wrong = if !(h.is_finite() && h > 0.0) {
            Some(format!(
                "communication step {h:?} must be positive and finite"
            ))
        } else if !self.is_now(t, h) {
            Some(format!(
                "communication point {t:?} does not match the FMU's time {:?}",
                self.time
            ))
        } else {
            None
        };
        if let Some(reason) = wrong {
            return Err(StepFailure {
                kind: FailureKind::Refused,
                reason,
                time_reached: self.time,
                advice: "",
            });
        }
        let end = self.time + h;
        if let Some(reason) = crate::instance::past_stop(self.stop_time, end) {
            return Err(StepFailure {
                kind: FailureKind::Refused,
                reason,
                time_reached: self.time,
                advice: "",
            });
        }
        if end <= self.time {
            return Err(StepFailure {
                kind: FailureKind::Refused,
                reason: format!("step {h:?} is too small to advance from t = {t:?}"),
                time_reached: self.time,
                advice: "",
            });
        }
        // A sample at the step's end counts though the master's sum of
        // steps rounds a little short of it; but never a sample a
        // noticeable part of a period ahead, which 1e-9 |t| alone would
        // allow at large times (a whole 10 ms period at t = 1e7 s), though
        // at least a few of the time's own rounding steps.
        let slack = (1e-9 * end.abs().max(1.0))
            .min(1e-3 * self.params.sample_period)
            .max(8.0 * f64::EPSILON * end.abs());
        // A step over millions of samples is a master's mistake (or a
        // period set far too small); taking it would hang the caller.
        let due = ((end + slack - self.start_time) / self.params.sample_period).floor() + 1.0
            - self.samples as f64;
        if due > MAX_SAMPLES_PER_STEP {
            return Err(StepFailure {
                kind: FailureKind::Refused,
                reason: format!(
                    "a step of {h:?} s takes {due:?} samples of {:?} s, more than {MAX_SAMPLES_PER_STEP} in one doStep: take shorter steps or a longer sample_period; the state is kept",
                    self.params.sample_period
                ),
                time_reached: self.time,
                advice: "",
            });
        }
        self.events.count = 0;
        while self.sample_time(self.samples) <= end + slack {
            self.sample();
        }
        self.time = end;
        Ok(())
    }

    pub fn validate(&self) -> Result<(), String> {
        // The parameters and the input in their declared ranges (a sample
        // with a NaN among them would output NaN); once initialised, in the
        // order the phases need (before, a master may be midway through
        // setting them).
        let model = self.model_index;
        values::check_held_values(VARIABLES.iter().filter(|v| v.in_model(model)), |v| {
            let (slots, what): (&dyn Slots, _) = match v.causality {
                Causality::Parameter => (&self.params, "parameter"),
                _ => (&self.inputs, "input"),
            };
            [(values::value_in(slots, v), what), (None, "")]
        })?;
        if self.initialized {
            controller::check(&self.params)?;
        }
        let p = &self.params;
        let finite = [
            self.time,
            self.start_time,
            self.memory.integral,
            self.memory.brake_integral,
            p.sample_period,
        ]
        .iter()
        .all(|x| x.is_finite());
        if !finite
            || self.samples > crate::solver::COUNTER_LIMIT
            || self.events.count as u64 > crate::solver::COUNTER_LIMIT
            || p.sample_period <= 0.0
            || self.memory.brake_integral < 0.0
            || self.time < self.start_time
        {
            return Err("the controller's clock or memory is corrupt".into());
        }
        // The next sample lies after the time reached.
        if self.initialized
            && (self.sample_time(self.samples) <= self.time - 1e-9 * self.time.abs().max(1.0)
                || self.samples == 0)
        {
            return Err("the controller's sample count disagrees with its clock".into());
        }
        let o = &self.outputs;
        if !(0..=15).contains(&o.pump_code)
            || !(0.0..=1.0).contains(&o.brake_command)
            || ![o.road_grade, o.speed_setpoint, o.flow_demand]
                .iter()
                .all(|x| x.is_finite())
        {
            return Err("the controller's outputs are corrupt".into());
        }
        Ok(())
    }

    /// No Real input has derivatives here: the input is sampled, not
    /// integrated.
    pub fn set_input_derivative(&mut self, _vr: u32, _order: i32, _v: f64) -> Result<(), String> {
        Err("this model samples its input and takes no input derivatives (canInterpolateInputs = false)".into())
    }

    pub fn output_derivative(&mut self, _vr: u32, _order: i32) -> Result<f64, String> {
        Err("the outputs are held between samples: no output derivatives (maxOutputDerivativeOrder = 0)".into())
    }

    /// No fast path: every doStep goes through `do_step`.
    pub fn step_within(&mut self, _t: f64, _h: f64) -> Option<f64> {
        None
    }

    pub fn event_name(k: usize) -> &'static str {
        EVENT_NAMES.get(k).copied().unwrap_or("sample")
    }

    pub fn describe_modes(&self) -> String {
        let o = &self.outputs;
        format!(
            "phase {}, pump code {}, brake {}",
            o.drive_phase, o.pump_code, o.brake_command
        )
    }

    pub fn interface(&self) -> Interface {
        Interface::CoSimulation
    }

    // Model Exchange: refused (fmi2Instantiate refuses it already).
    pub fn set_time(&mut self, _t: f64) -> Result<(), String> {
        Err(NOT_ME.into())
    }
    pub fn set_continuous_states(&mut self, _x: &[f64]) -> Result<(), String> {
        Err(NOT_ME.into())
    }
    pub fn continuous_states(&mut self, _out: &mut [f64]) -> Result<(), String> {
        Err(NOT_ME.into())
    }
    pub fn nominals(&self, _out: &mut [f64]) -> Result<(), String> {
        Err(NOT_ME.into())
    }
    pub fn derivatives(&mut self, _out: &mut [f64]) -> Result<(), String> {
        Err(NOT_ME.into())
    }
    pub fn event_indicators(&mut self, _out: &mut [f64]) -> Result<(), String> {
        Err(NOT_ME.into())
    }
    pub fn update_discrete_states(&mut self) -> Result<EventUpdate, String> {
        Err(NOT_ME.into())
    }
    pub fn event_pending(&mut self) -> bool {
        false
    }
    pub fn directional_derivative(
        &mut self,
        _unknowns: &[u32],
        _knowns: &[u32],
        _seed: &[f64],
        _out: &mut [f64],
    ) -> Result<(), String> {
        Err("this model has no continuous state and no directional derivatives".into())
    }
}

impl Values for SampledSimulation {
    type Scratch = Held;

    fn model_index(&self) -> usize {
        self.model_index
    }
    fn initialized(&self) -> bool {
        self.initialized
    }
    fn read_real(&mut self, v: &Variable, _: &mut Held) -> Option<f64> {
        match self.before_first_sample(v) {
            Some(out) => out.real(v.vr),
            None => self.slots(v).real(v.vr),
        }
    }
    fn read_integer(&mut self, v: &Variable, _: &mut Held) -> Option<i32> {
        match self.before_first_sample(v) {
            Some(out) => out.integer(v.vr),
            None => self.slots(v).integer(v.vr),
        }
    }
    fn read_boolean(&mut self, v: &Variable, _: &mut Held) -> Option<bool> {
        match self.before_first_sample(v) {
            Some(out) => out.boolean(v.vr),
            None => self.slots(v).boolean(v.vr),
        }
    }
    fn write_real(&mut self, v: &Variable, x: f64) {
        if let Some(s) = self.slots_mut(v).and_then(|s| s.real_mut(v.vr)) {
            *s = x;
        }
    }
    fn write_integer(&mut self, v: &Variable, x: i32) {
        if let Some(s) = self.slots_mut(v).and_then(|s| s.integer_mut(v.vr)) {
            *s = x;
        }
    }
    fn write_boolean(&mut self, v: &Variable, x: bool) {
        if let Some(s) = self.slots_mut(v).and_then(|s| s.boolean_mut(v.vr)) {
            *s = x;
        }
    }
}

impl SampledSimulation {
    /// Before initialisation ends, an output reads what the first sample
    /// will give, from the parameters and the input set so far: the
    /// outputs are calculated (FMI 2.0 computes them in Initialization
    /// Mode), and a master passes them on to the inputs it initialises.
    /// None once sampled, or for a variable that is no output; the start
    /// values while the parameters do not yet agree with each other.
    fn before_first_sample(&self, v: &Variable) -> Option<Outputs> {
        if self.initialized || v.causality != Causality::Output {
            return None;
        }
        if controller::check(&self.params).is_err() {
            return None;
        }
        let t = self.start_time;
        let (out, _) = controller::sample(
            &self.params,
            &Memory::default(),
            t,
            self.inputs.vehicle_speed,
        );
        Some(out)
    }

    fn slots(&self, v: &Variable) -> &dyn Slots {
        match v.causality {
            Causality::Parameter => &self.params,
            Causality::Input => &self.inputs,
            Causality::Output | Causality::Local => &self.outputs,
        }
    }

    fn slots_mut(&mut self, v: &Variable) -> Option<&mut dyn Slots> {
        match v.causality {
            Causality::Parameter => Some(&mut self.params),
            Causality::Input => Some(&mut self.inputs),
            Causality::Output | Causality::Local => None,
        }
    }
}
