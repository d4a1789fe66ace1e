//! Physics only: each model's derivatives, Jacobian, event indicators and
//! outputs, knowing nothing of FMI or of the integrator. One component, one
//! file; `transmission` assembles the transmission of docs/model.md from
//! its components, `drivetrain` the drivetrain of docs/Drivetrain.md from
//! its own. [`Physics`] is what a simulation needs of a model.

pub mod controller;
pub mod drive;
pub mod driveshaft;
pub mod drivetrain;
pub mod gearbox;
pub mod lines;
pub mod orifice;
pub mod pump;
pub mod relief;
pub mod shaft;
pub mod stiction;
pub mod transmission;
pub mod vehicle;

#[cfg(test)]
mod tests;

use crate::solver::{HybridSystem, Vector};
use crate::variables::Slots;
use serde::{de::DeserializeOwned, Serialize};
use std::fmt::Debug;

/// A row of a model's Model Exchange Jacobian: the derivative of a state
/// derivative (by its index in the state vector) or of a Real output or
/// local (by value reference).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unknown {
    Derivative(usize),
    Output(u32),
}

/// What a simulation needs of a model, beyond the solver's view of it
/// (`HybridSystem`): its values by value reference, its initial state, its
/// outputs, and the Model Exchange extras. A model's continuous states for
/// an importer are x, then the quadratures q, then its `extra_states`.
pub trait Physics<const N: usize, const Q: usize, const E: usize>:
    HybridSystem<N, Q, E, Mode: Copy + PartialEq + Debug + Serialize + DeserializeOwned>
    + Clone
    + PartialEq
    + Debug
    + Serialize
    + DeserializeOwned
{
    type Parameters: Slots + Clone + PartialEq + Debug + Serialize + DeserializeOwned;
    type Inputs: Slots + Clone + PartialEq + Debug + Serialize + DeserializeOwned;
    type Outputs: Slots;
    type Locals: Slots;

    /// Nominal magnitudes of x (the integrator's absolute tolerances are the
    /// relative one times these) and of q, for Model Exchange importers.
    const STATE_SCALE: [f64; N];
    const QUADRATURE_SCALE: [f64; Q];
    const EVENT_NAMES: [&'static str; E];
    /// The Real inputs that enter the right-hand side smoothly, in the
    /// column order of `gradient`'s input part.
    const REAL_INPUTS: &'static [u32];

    /// A fresh model of `MODELS[index]`, at its start values.
    fn of_model(index: usize) -> Self;
    fn parameters(&self) -> &Self::Parameters;
    fn parameters_mut(&mut self) -> &mut Self::Parameters;
    /// The inputs in force.
    fn inputs(&self) -> &Self::Inputs;
    /// New inputs in force from time t on, with the rates of
    /// `REAL_INPUTS` (in that order; all 0 for piecewise constant inputs).
    fn set_inputs(&mut self, t: f64, inputs: &Self::Inputs, rates: &[f64]);
    fn set_mode(&mut self, mode: Self::Mode);
    /// Before new inputs take effect at t, with the state x there: a body
    /// that moves freely (nothing resists it, so its direction mode acts
    /// on nothing and its speed's zero crossings are not watched) takes
    /// the direction it moves in, so that a resistance the new inputs
    /// bring acts against its motion (docs/model.md §5). Nothing else
    /// changes. (By default a model has no such body.)
    fn align_free_motion(&mut self, _t: f64, _x: &Vector<N>) {}
    /// Recompute what is derived from the parameters.
    fn refresh(&mut self);
    /// What the parameters must satisfy together (each is checked against
    /// its declared range when set): checked when initialisation ends.
    fn check_parameters(&self) -> Result<(), String>;
    /// The initial state at t0 from the parameters and inputs; sets the modes.
    fn initialize(&mut self, t0: f64) -> Vector<N>;
    /// The outputs at (t, x) with the quadratures q and the largest
    /// tracked states since the last communication point, `peaks`.
    fn outputs(&self, t: f64, x: &Vector<N>, q: &Vector<Q>, peaks: &Vector<N>) -> Self::Outputs;
    fn locals(&self, t: f64, x: &Vector<N>) -> Self::Locals;
    /// The cap on one communication step's internal steps.
    fn max_internal_steps(&self) -> u64;
    /// Value references of the solver's work counters among the outputs
    /// (steps, right-hand sides, Jacobians, events), which the simulation
    /// fills in.
    const SOLVER_COUNTERS: [u32; 4];
    /// Checks of a state that came from outside, beyond finite numbers and
    /// declared ranges (which the simulation checks): is it a state of
    /// model `MODELS[model]`, consistent with the modes and the clock at
    /// `now`? In Model Exchange (`importer_owns_x`) the importer sets x as
    /// it likes (a finite-difference column of a stuck shaft's speed), so
    /// x is not checked against the modes there.
    fn check(
        &self,
        model: usize,
        now: f64,
        x: &Vector<N>,
        mode: &Self::Mode,
        importer_owns_x: bool,
    ) -> Result<(), String>;
    /// A line for the event log: the modes now.
    fn describe_mode(mode: &Self::Mode) -> String;

    /// Model Exchange: make hidden lags that a continuous input drives into
    /// states of the importer's. (By default a model has none: this and the
    /// three below then do nothing.)
    fn for_model_exchange(&mut self) {}
    /// The importer's states beyond x and the energies.
    fn extra_states(&self) -> &[f64] {
        &[]
    }
    /// Takes the importer's extra states (as many as `extra_states` has).
    fn set_extra_states(&mut self, _v: &[f64]) {}
    /// The extra states' derivatives at time t.
    fn extra_derivatives(&self, _t: f64, _out: &mut [f64]) {}
    /// The gradient of `unknown` by the importer's states (into `gx`) and
    /// by `REAL_INPUTS` (into `gu`); false if it is not one.
    #[allow(clippy::too_many_arguments)]
    fn gradient(
        &self,
        t: f64,
        x: &Vector<N>,
        q: &Vector<Q>,
        unknown: Unknown,
        gx: &mut [f64],
        gu: &mut [f64],
    ) -> bool;
}
