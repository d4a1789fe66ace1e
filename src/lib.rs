//! A "digital" hydrostatic transmission as an FMI 2.0 co-simulation FMU.
//!
//! Layers, each with one reason to change:
//! - [`variables`]: the interface table, generated from
//!   `modelDescription/variables.toml`;
//! - [`model`]: the physics of `MODEL.md` (derivatives, Jacobian, event
//!   indicators, outputs), knowing nothing of FMI or of the solver;
//! - [`solver`]: a generic Rosenbrock integrator for stiff hybrid systems;
//! - [`simulation`]: one simulation run (the whole instance state in one
//!   plain struct), joining model and solver;
//! - [`fmi2`]: the C ABI, state machine, value checks and logging.

pub mod fmi2;
pub mod model;
pub mod simulation;
pub mod solver;
pub mod variables;
