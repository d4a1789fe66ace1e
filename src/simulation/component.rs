//! The models this binary runs, as one type for the instance core: each
//! variant is one physics' simulation, picked by the model's kind.

use super::sampled::{Held, SampledSimulation};
use super::Simulation;
use crate::instance::values::{Taken, Values};
use crate::instance::{self, EventRecord, EventUpdate, Interface, StepFailure};
use crate::model::drivetrain::{self, Drivetrain};
use crate::model::transmission::{self, Transmission};
use crate::variables::{Causality, ModelKind, VarType, Variable, MODELS, VARIABLES};

pub type TransmissionSimulation =
    Simulation<Transmission, { transmission::NX }, { transmission::NQ }, { transmission::NE }>;

pub type DrivetrainSimulation =
    Simulation<Drivetrain, { drivetrain::NX }, { drivetrain::NQ }, { drivetrain::NE }>;

/// (Not boxed: an instance holds one component for its life, and a box
/// would add a pointer chase to every call on the hot path.)
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Component {
    Transmission(TransmissionSimulation),
    Drivetrain(DrivetrainSimulation),
    Controller(SampledSimulation),
}

/// The scratch space of whichever simulation a get call reads.
#[derive(Default)]
pub struct AnyScratch {
    transmission: <TransmissionSimulation as Values>::Scratch,
    drivetrain: <DrivetrainSimulation as Values>::Scratch,
    controller: Held,
}

impl instance::values::Scratch for AnyScratch {}

/// Runs `$body` with `$s` bound to the simulation inside `$c`.
macro_rules! each {
    ($c:expr, $s:ident => $body:expr) => {
        match $c {
            Component::Transmission($s) => $body,
            Component::Drivetrain($s) => $body,
            Component::Controller($s) => $body,
        }
    };
}

impl Values for Component {
    type Scratch = AnyScratch;

    fn model_index(&self) -> usize {
        each!(self, s => s.model_index)
    }
    fn initialized(&self) -> bool {
        each!(self, s => s.initialized)
    }
    fn read_real(&mut self, v: &Variable, e: &mut AnyScratch) -> Option<f64> {
        match self {
            Component::Transmission(s) => s.read_real(v, &mut e.transmission),
            Component::Drivetrain(s) => s.read_real(v, &mut e.drivetrain),
            Component::Controller(s) => s.read_real(v, &mut e.controller),
        }
    }
    fn read_integer(&mut self, v: &Variable, e: &mut AnyScratch) -> Option<i32> {
        match self {
            Component::Transmission(s) => s.read_integer(v, &mut e.transmission),
            Component::Drivetrain(s) => s.read_integer(v, &mut e.drivetrain),
            Component::Controller(s) => s.read_integer(v, &mut e.controller),
        }
    }
    fn read_boolean(&mut self, v: &Variable, e: &mut AnyScratch) -> Option<bool> {
        match self {
            Component::Transmission(s) => s.read_boolean(v, &mut e.transmission),
            Component::Drivetrain(s) => s.read_boolean(v, &mut e.drivetrain),
            Component::Controller(s) => s.read_boolean(v, &mut e.controller),
        }
    }
    fn write_real(&mut self, v: &Variable, x: f64) {
        each!(self, s => s.write_real(v, x))
    }
    fn write_integer(&mut self, v: &Variable, x: i32) {
        each!(self, s => s.write_integer(v, x))
    }
    fn write_boolean(&mut self, v: &Variable, x: bool) {
        each!(self, s => s.write_boolean(v, x))
    }
}

impl instance::Component for Component {
    fn new(model: usize, interface: Interface) -> Self {
        match MODELS[model].kind {
            ModelKind::Transmission(_) => {
                Component::Transmission(Simulation::new(model, interface))
            }
            ModelKind::Drivetrain => Component::Drivetrain(Simulation::new(model, interface)),
            // Co-Simulation only: the core refuses Model Exchange for it.
            ModelKind::DriveController => Component::Controller(SampledSimulation::new(model)),
        }
    }
    fn interface(&self) -> Interface {
        match self {
            Component::Transmission(s) => s.interface(),
            Component::Drivetrain(s) => s.interface(),
            Component::Controller(s) => s.interface(),
        }
    }
    fn time(&self) -> f64 {
        each!(self, s => s.time)
    }
    fn setup(
        &mut self,
        tolerance: Option<f64>,
        start: f64,
        stop: Option<f64>,
    ) -> Result<Taken, String> {
        each!(self, s => s.setup(tolerance, start, stop))
    }
    fn exit_initialization(&mut self) -> Result<(), String> {
        each!(self, s => s.initialize())
    }
    #[inline]
    fn do_step(&mut self, t: f64, h: f64) -> Result<(), StepFailure> {
        each!(self, s => s.do_step(t, h))
    }
    #[inline(always)]
    fn step_within(&mut self, t: f64, h: f64) -> Option<f64> {
        each!(self, s => s.step_within(t, h))
    }
    fn events(&self) -> &EventRecord {
        each!(self, s => &s.events)
    }
    fn event_name(&self, k: usize) -> &'static str {
        match self {
            Component::Transmission(_) => TransmissionSimulation::event_name(k),
            Component::Drivetrain(_) => DrivetrainSimulation::event_name(k),
            Component::Controller(_) => SampledSimulation::event_name(k),
        }
    }
    fn describe_modes(&self) -> String {
        each!(self, s => s.describe_modes())
    }
    fn validate(&self) -> Result<(), String> {
        // The physics the payload holds must be its model's.
        let kind = MODELS.get(self.model_index()).map(|m| m.kind);
        let fits = matches!(
            (self, kind),
            (Component::Transmission(_), Some(ModelKind::Transmission(_)))
                | (Component::Drivetrain(_), Some(ModelKind::Drivetrain))
                | (Component::Controller(_), Some(ModelKind::DriveController))
        );
        if !fits {
            return Err("the state's physics is not its model's".into());
        }
        each!(self, s => s.validate())?;
        // Finite states can still make an output overflow (a twist of
        // 1e307 on the shaft's spring), which every doStep after would
        // return fmi2OK with and no getter could read: refused here.
        if self.initialized() {
            let model = self.model_index();
            let (mut c, mut scratch) = (self.clone(), AnyScratch::default());
            for v in VARIABLES.iter().filter(|v| {
                v.in_model(model)
                    && v.var_type == VarType::Real
                    && matches!(v.causality, Causality::Output | Causality::Local)
            }) {
                match c.read_real(v, &mut scratch) {
                    Some(x) if !x.is_finite() => {
                        return Err(format!("its {} would be {x}, not finite", v.name))
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }
    fn set_input_derivative(&mut self, vr: u32, order: i32, value: f64) -> Result<(), String> {
        each!(self, s => s.set_input_derivative(vr, order, value))
    }
    fn output_derivative(&mut self, vr: u32, order: i32) -> Result<f64, String> {
        each!(self, s => s.output_derivative(vr, order))
    }
    fn set_time(&mut self, t: f64) -> Result<(), String> {
        each!(self, s => s.set_time(t))
    }
    fn set_continuous_states(&mut self, x: &[f64]) -> Result<(), String> {
        each!(self, s => s.set_continuous_states(x))
    }
    fn continuous_states(&mut self, out: &mut [f64]) -> Result<(), String> {
        each!(self, s => s.continuous_states(out))
    }
    fn nominals(&self, out: &mut [f64]) -> Result<(), String> {
        each!(self, s => s.nominals(out))
    }
    fn derivatives(&mut self, out: &mut [f64]) -> Result<(), String> {
        each!(self, s => s.derivatives(out))
    }
    fn event_indicators(&mut self, out: &mut [f64]) -> Result<(), String> {
        each!(self, s => s.event_indicators(out))
    }
    fn update_discrete_states(&mut self) -> Result<EventUpdate, String> {
        each!(self, s => s.update_discrete_states())
    }
    fn event_pending(&mut self) -> bool {
        each!(self, s => s.event_pending())
    }
    fn take_discrete_inputs(&mut self) {
        match self {
            Component::Transmission(s) => s.take_discrete_inputs(),
            Component::Drivetrain(s) => s.take_discrete_inputs(),
            // Co-Simulation only: no event mode.
            Component::Controller(_) => {}
        }
    }
    fn directional_derivative(
        &mut self,
        unknowns: &[u32],
        knowns: &[u32],
        seed: &[f64],
        out: &mut [f64],
    ) -> Result<(), String> {
        each!(self, s => s.directional_derivative(unknowns, knowns, seed, out))
    }
}
