//! Four FMI 2.0 FMUs in one binary: a "digital" hydrostatic transmission
//! and the traditional one it is compared with, a drivetrain to couple to
//! their shafts (each Co-Simulation and Model Exchange), and a sampled
//! drive controller (Co-Simulation only).
//!
//! Layers, each with one reason to change:
//! - [`variables`]: the interface table, generated from
//!   `modelDescription/variables.toml`;
//! - [`model`]: the physics of `docs/model.md`, `docs/Drivetrain.md` and
//!   `docs/DriveController.md` (derivatives, Jacobian, event indicators,
//!   outputs), one component a file, knowing nothing of FMI or of the
//!   solver;
//! - [`solver`]: a generic Rosenbrock integrator for stiff hybrid systems;
//! - [`simulation`]: one simulation run (the whole instance state in one
//!   plain struct), joining model and solver; its Model Exchange side;
//! - [`instance`]: the version-neutral instance core: lifecycle, logging,
//!   FMU states, panic barrier, get/set by value reference;
//! - [`fmi2`]: the thin FMI 2.0 C adapters over the core.

pub mod fmi2;
pub mod instance;
pub mod model;
pub mod simulation;
pub mod solver;
pub mod variables;
