//! The instance core, in no FMI version's types: the lifecycle and its
//! modes, logging, the FMU-state registry and serialized form, the panic
//! barrier, get/set by value reference, and a status of its own. The FMI
//! 2.0 adapters (`crate::fmi2`) translate their C types to and from these;
//! an FMI 3.0 adapter would sit beside them on the same core.

pub mod log;
pub mod registry;
pub mod snapshot;
pub mod values;

use crate::variables::MODELS;
use log::Log;
use registry::Registry;
use serde::{de::DeserializeOwned, Serialize};
use std::fmt::Debug;
use std::panic::{catch_unwind, AssertUnwindSafe};
use values::{Taken, Values};

/// A call's outcome, as FMI's statuses have it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Ok,
    Warning,
    Discard,
    Error,
    Fatal,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Interface {
    CoSimulation,
    ModelExchange,
}

/// The instance's place in its lifecycle, as bits so that each operation
/// can name the modes it is allowed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[repr(u32)]
pub enum Mode {
    Instantiated = 1,
    InitializationMode = 2,
    StepComplete = 4,
    StepFailed = 8,
    Terminated = 16,
    Error = 32,
    EventMode = 64,
    ContinuousTimeMode = 128,
}

const ANY: u32 = 255;
const ME_RUNNING: u32 = Mode::EventMode as u32 | Mode::ContinuousTimeMode as u32;
const INITIALIZED: u32 =
    Mode::StepComplete as u32 | Mode::StepFailed as u32 | Mode::Terminated as u32 | ME_RUNNING;
const CONFIGURING: u32 = Mode::Instantiated as u32 | Mode::InitializationMode as u32;
const STEP_COMPLETE: u32 = Mode::StepComplete as u32;
const READABLE: u32 = Mode::InitializationMode as u32 | INITIALIZED | Mode::Error as u32;
const SETTABLE: u32 = CONFIGURING | STEP_COMPLETE | ME_RUNNING;
const EVENT_MODE: u32 = Mode::EventMode as u32;
const CT_MODE: u32 = Mode::ContinuousTimeMode as u32;
const ME_READABLE: u32 =
    Mode::InitializationMode as u32 | ME_RUNNING | Mode::Terminated as u32 | Mode::Error as u32;

/// Every operation an adapter may call, with the modes the lifecycle
/// allows it in (FMI 2.0 section 4.2.4 and 3.2.3): one table, so that no
/// adapter spells modes out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    Any,
    SetupExperiment,
    EnterInitialization,
    ExitInitialization,
    Terminate,
    GetValues,
    SetValues,
    /// Discrete values that may not change in continuous-time mode.
    SetDiscreteValues,
    SetInputDerivatives,
    GetOutputDerivatives,
    DoStep,
    GetStatus,
    DirectionalDerivative,
    EnterEventMode,
    NewDiscreteStates,
    EnterContinuousTimeMode,
    CompletedIntegratorStep,
    SetTime,
    SetContinuousStates,
    GetModelExchangeValues,
    /// The states' nominals: constants of the model, so also readable
    /// before initialisation, where an importer sets its tolerances.
    GetNominals,
}

impl Op {
    pub fn allowed(self) -> u32 {
        match self {
            Op::Any => ANY,
            Op::SetupExperiment | Op::EnterInitialization => Mode::Instantiated as u32,
            Op::ExitInitialization => Mode::InitializationMode as u32,
            Op::Terminate => {
                STEP_COMPLETE | Mode::StepFailed as u32 | Mode::Error as u32 | ME_RUNNING
            }
            Op::GetValues => READABLE,
            Op::SetValues => SETTABLE,
            Op::SetDiscreteValues => SETTABLE & !CT_MODE,
            Op::SetInputDerivatives => CONFIGURING | STEP_COMPLETE,
            Op::GetOutputDerivatives => {
                STEP_COMPLETE
                    | Mode::StepFailed as u32
                    | Mode::Terminated as u32
                    | Mode::Error as u32
            }
            Op::DoStep => STEP_COMPLETE,
            Op::GetStatus => INITIALIZED,
            Op::DirectionalDerivative => Mode::InitializationMode as u32 | INITIALIZED,
            Op::EnterEventMode => ME_RUNNING,
            Op::NewDiscreteStates | Op::EnterContinuousTimeMode => EVENT_MODE,
            Op::CompletedIntegratorStep | Op::SetContinuousStates => CT_MODE,
            Op::SetTime => ME_RUNNING,
            Op::GetModelExchangeValues => ME_READABLE,
            Op::GetNominals => ME_READABLE | Mode::Instantiated as u32,
        }
    }

    /// The one interface whose instances may call it, where there is one:
    /// the modes alone do not say so in the modes both interfaces share
    /// (initialisation, terminated, error).
    pub fn only_for(self) -> Option<Interface> {
        match self {
            Op::DoStep | Op::SetInputDerivatives | Op::GetOutputDerivatives | Op::GetStatus => {
                Some(Interface::CoSimulation)
            }
            Op::EnterEventMode
            | Op::NewDiscreteStates
            | Op::EnterContinuousTimeMode
            | Op::CompletedIntegratorStep
            | Op::SetTime
            | Op::SetContinuousStates
            | Op::GetModelExchangeValues
            | Op::GetNominals => Some(Interface::ModelExchange),
            _ => None,
        }
    }
}

/// Switchings recorded during the last step, for the event log.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EventRecord {
    pub count: usize,
    pub first: [(usize, f64); 8],
}

impl EventRecord {
    pub fn push(&mut self, k: usize, t: f64) {
        if self.count < self.first.len() {
            self.first[self.count] = (k, t);
        }
        self.count += 1;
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
    /// What the importer could do about it ("" when the reason says).
    pub advice: &'static str,
}

/// What fmi2NewDiscreteStates reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EventUpdate {
    pub values_changed: bool,
    pub modes_changed: bool,
}

/// What the core asks of the model an instance runs: one simulation run,
/// whose whole state is the value itself (an FMU state is a copy).
pub trait Component: Values + Clone + PartialEq + Debug + Serialize + DeserializeOwned {
    /// A fresh instance of `MODELS[model]` for `interface`, at its defaults.
    fn new(model: usize, interface: Interface) -> Self;
    fn interface(&self) -> Interface;
    fn time(&self) -> f64;
    fn setup(
        &mut self,
        tolerance: Option<f64>,
        start: f64,
        stop: Option<f64>,
    ) -> Result<Taken, String>;
    fn exit_initialization(&mut self) -> Result<(), String>;
    fn do_step(&mut self, t: f64, h: f64) -> Result<(), StepFailure>;
    /// `do_step`'s common case alone (see `Simulation::step_within`): it
    /// cannot panic. The time reached, where it applied.
    fn step_within(&mut self, t: f64, h: f64) -> Option<f64>;
    fn events(&self) -> &EventRecord;
    fn event_name(&self, k: usize) -> &'static str;
    fn describe_modes(&self) -> String;
    /// Field-by-field checks of a state that came from outside.
    fn validate(&self) -> Result<(), String>;
    /// The first derivative of a Real input over the next step.
    fn set_input_derivative(&mut self, vr: u32, order: i32, value: f64) -> Result<(), String>;
    /// The time derivative of a Real output at the communication time.
    fn output_derivative(&mut self, vr: u32, order: i32) -> Result<f64, String>;

    // Model Exchange.
    fn set_time(&mut self, t: f64) -> Result<(), String>;
    fn set_continuous_states(&mut self, x: &[f64]) -> Result<(), String>;
    fn continuous_states(&mut self, out: &mut [f64]) -> Result<(), String>;
    fn nominals(&self, out: &mut [f64]) -> Result<(), String>;
    fn derivatives(&mut self, out: &mut [f64]) -> Result<(), String>;
    fn event_indicators(&mut self, out: &mut [f64]) -> Result<(), String>;
    fn update_discrete_states(&mut self) -> Result<EventUpdate, String>;
    /// Discrete inputs set in event mode act at once, so that outputs and
    /// derivatives read there before the event iteration see them.
    fn take_discrete_inputs(&mut self);
    fn event_pending(&mut self) -> bool;
    fn directional_derivative(
        &mut self,
        unknowns: &[u32],
        knowns: &[u32],
        seed: &[f64],
        out: &mut [f64],
    ) -> Result<(), String>;
}

/// The whole of an instance at one moment, as an FMU state keeps it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(bound(serialize = "C: Component", deserialize = "C: Component"))]
pub struct Snapshot<C> {
    pub component: C,
    pub mode: Mode,
    pub last_successful_time: f64,
}

pub struct Instance<C: Component> {
    pub log: Log,
    pub mode: Mode,
    pub component: C,
    pub last_successful_time: f64,
    states: Registry<Snapshot<C>>,
}

/// fmi2SetupExperiment's start and stop times, checked alike for every
/// model: a tolerance (if any) that is one, a finite start, and a stop
/// (if any) not before it. What a model does with the tolerance is its own.
pub fn check_experiment(
    tolerance: Option<f64>,
    start: f64,
    stop: Option<f64>,
) -> Result<(), String> {
    if let Some(t) = tolerance.filter(|t| !(t.is_finite() && *t > 0.0)) {
        return Err(format!("tolerance {t:?} must be a positive finite number"));
    }
    if !start.is_finite() {
        return Err(format!("start time {start:?} is not finite"));
    }
    if let Some(stop) = stop {
        if stop.is_nan() {
            return Err("stop time NaN is not a number".into());
        }
        if stop < start {
            return Err(format!("stop time {stop:?} is before start time {start:?}"));
        }
    }
    Ok(())
}

/// Whether a step's communication point `t` is the FMU's time `now`, to a
/// master's rounding: within 1e-9 of the time (1e-9 s near t = 0), but no
/// more than a millionth of the step `h` and never less than 16 rounding
/// steps of the time. That is enough: the FMU's time after a step is the
/// master's point plus the step, so a master that forms its points another
/// way (t0 + k h) differs from it by a rounding or two, never by a sum of
/// them. (1e-9 |t| alone let a point 1 ms off pass at t = 1e6.) False for a
/// non-finite `t`. (Comparisons rather than f64::min and max, the usual
/// case first: this runs on every doStep.)
#[inline(always)]
pub fn is_now(now: f64, t: f64, h: f64) -> bool {
    let a = now.abs();
    let d = (t - now).abs();
    d <= 16.0 * f64::EPSILON * a || (d <= 1e-9 * if a > 1.0 { a } else { 1.0 } && d <= 1e-6 * h)
}

/// Why a Co-Simulation step to `t_end` may not be taken under the
/// experiment's `stop` time, if it may not: FMI 2.0 (2.1.6) wants an
/// error once the importer computes past a defined stop time. A master's
/// rounding is not past it: a time summed over a million steps can be off
/// by 1e-10 of itself, so 1e-9 of the stop time is slack. Model Exchange is not
/// checked: an importer's integrator may evaluate past its output times
/// (CVode does, and fmpy sets the stop time) before it interpolates back.
#[inline(always)]
pub fn past_stop(stop: Option<f64>, t_end: f64) -> Option<String> {
    match stop {
        Some(stop) if t_end > stop + 1e-9 * stop.abs().max(1.0) => Some(format!(
            "the step would end at t = {t_end:?}, past the stop time {stop:?} of the experiment's setup"
        )),
        _ => None,
    }
}

/// Why an instance of `MODELS[model]` for `interface` cannot be made, if
/// it cannot.
pub fn refusal(model: usize, interface: Interface) -> Option<String> {
    (interface == Interface::ModelExchange && !MODELS[model].model_exchange)
        .then(|| format!("{} offers Co-Simulation only", MODELS[model].identifier))
}

impl<C: Component> Instance<C> {
    pub fn new(model: usize, interface: Interface, log: Log) -> Self {
        Instance {
            log,
            mode: Mode::Instantiated,
            component: C::new(model, interface),
            last_successful_time: 0.0,
            states: Registry::default(),
        }
    }

    pub fn fail(&self, status: Status, message: &str) -> Status {
        self.log.fail(status, message)
    }

    pub fn snapshot(&self) -> Snapshot<C> {
        Snapshot {
            component: self.component.clone(),
            mode: self.mode,
            last_successful_time: self.last_successful_time,
        }
    }

    pub fn restore(&mut self, s: &Snapshot<C>) {
        self.component.clone_from(&s.component);
        self.mode = s.mode;
        self.last_successful_time = s.last_successful_time;
    }

    pub fn states(&mut self) -> &mut Registry<Snapshot<C>> {
        &mut self.states
    }

    pub fn state(&self, p: *mut Snapshot<C>) -> Option<&Snapshot<C>> {
        self.states.get(p)
    }

    // The lifecycle's transitions, so that no adapter names a mode.

    pub fn enter_initialization(&mut self) {
        self.mode = Mode::InitializationMode;
    }

    /// Leaves initialisation: the state at the start time is fixed, and
    /// the instance steps (Co-Simulation) or is in event mode (Model
    /// Exchange).
    pub fn exit_initialization(&mut self) -> Result<(), String> {
        self.component.exit_initialization()?;
        self.mode = match self.component.interface() {
            Interface::ModelExchange => Mode::EventMode,
            Interface::CoSimulation => Mode::StepComplete,
        };
        self.last_successful_time = self.component.time();
        self.log_events();
        Ok(())
    }

    pub fn terminate(&mut self) {
        self.mode = Mode::Terminated;
    }

    /// A doStep the integrator could not finish: the state stays at the
    /// last communication point, and only a state restore or reset leads on.
    pub fn step_failed(&mut self) {
        self.mode = Mode::StepFailed;
    }

    pub fn has_failed_a_step(&self) -> bool {
        self.mode == Mode::StepFailed
    }

    /// Whether a doStep may run now.
    #[inline(always)]
    pub fn can_step(&self) -> bool {
        self.mode == Mode::StepComplete
    }

    pub fn enter_event_mode(&mut self) {
        self.mode = Mode::EventMode;
    }

    /// After Boolean or Integer inputs were set: in event mode they act at
    /// once (in continuous-time mode they wait for the next event).
    pub fn discrete_inputs_set(&mut self) {
        if self.mode == Mode::EventMode {
            self.component.take_discrete_inputs();
        }
    }

    pub fn enter_continuous_time_mode(&mut self) {
        self.mode = Mode::ContinuousTimeMode;
    }

    /// Back to a fresh instance of the same model and interface.
    pub fn reset(&mut self) {
        let model = self.component.model_index();
        self.component = C::new(model, self.component.interface());
        self.mode = Mode::Instantiated;
        self.last_successful_time = 0.0;
    }

    /// The switchings of the last step, to the event log.
    pub fn log_events(&self) {
        let events = *self.component.events();
        if events.count == 0 || !self.log.events_enabled() {
            return;
        }
        for &(k, t) in events.first.iter().take(events.count) {
            self.log.log(
                Status::Ok,
                "logEvents",
                &format!(
                    "t = {} s: {} switched",
                    log::time(t),
                    self.component.event_name(k)
                ),
            );
        }
        if events.count > events.first.len() {
            self.log.log(
                Status::Ok,
                "logEvents",
                &format!(
                    "... and {} more switchings in this step",
                    events.count - events.first.len()
                ),
            );
        }
    }
}

fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_owned()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".to_owned()
    }
}

/// Runs `f` on the instance behind `ptr` if the lifecycle allows `op` in
/// its mode; a panic becomes an error and puts the instance in the error
/// mode. `function` names the call in messages. `ptr` is the importer's
/// handle: the standard obliges it to pass only live instances.
#[allow(clippy::not_unsafe_ptr_arg_deref)]
pub fn guarded<C: Component>(
    ptr: *mut Instance<C>,
    function: &str,
    op: Op,
    f: impl FnOnce(&mut Instance<C>) -> Status,
) -> Status {
    if ptr.is_null() {
        return Status::Error;
    }
    let r = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: ptr came from the adapter's instantiate and has not been
        // freed (the importer's obligation under the standard).
        let inst = unsafe { &mut *ptr };
        // The interface first: a call no state of this instance allows is
        // not one "in the wrong state".
        if let Some(only) = op.only_for() {
            let own = inst.component.interface();
            if own != only {
                return inst.fail(
                    Status::Error,
                    &format!("{function} is for {only:?} instances; this one is {own:?}"),
                );
            }
        }
        if inst.mode as u32 & op.allowed() == 0 {
            return inst.fail(
                Status::Error,
                &format!("{function} is not allowed in state {:?}", inst.mode),
            );
        }
        f(inst)
    }));
    match r {
        Ok(s) => s,
        Err(p) => {
            let text = panic_text(p.as_ref());
            let _ = catch_unwind(AssertUnwindSafe(|| {
                let inst = unsafe { &mut *ptr };
                inst.mode = Mode::Error;
                inst.fail(
                    Status::Error,
                    &format!("{function}: internal error (panic: {text})"),
                );
            }));
            Status::Error
        }
    }
}

/// A panic barrier for calls without an instance.
pub fn barrier<T>(fallback: T, f: impl FnOnce() -> T) -> T {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or(fallback)
}
