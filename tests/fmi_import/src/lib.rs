//! A second importer for the packaged FMU: the Rust `fmi` crate. The tests
//! in `tests/` drive the same scenarios as the fmpy tests and check that
//! both importers see the same trajectories, and that both match the
//! independent reference.
