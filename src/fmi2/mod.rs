//! The FMI 2.0 co-simulation C ABI: instance life cycle, the state machine
//! of the standard (section 4.2.4), argument checks, logging through the
//! importer's callback, and the panic barrier. It reaches the model only
//! through [`Simulation`] and the variable table.

#![allow(non_upper_case_globals)]

/// The exported C functions; public so that tests, examples and fuzz
/// targets call the very functions an importer calls.
pub mod exports;
pub mod state;
pub mod types;

use crate::simulation::{EventRecord, Simulation};
use crate::variables::LOG_CATEGORIES;
use std::ffi::CString;
use std::panic::{catch_unwind, AssertUnwindSafe};
use types::*;

/// The states of the FMI 2.0 co-simulation state machine, as bits so that
/// each function can name the states it is allowed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[repr(u32)]
pub enum State {
    Instantiated = 1,
    InitializationMode = 2,
    StepComplete = 4,
    StepFailed = 8,
    Terminated = 16,
    Error = 32,
    /// Model Exchange.
    EventMode = 64,
    ContinuousTimeMode = 128,
}

pub const ANY: u32 = 255;
pub const ME_RUNNING: u32 = State::EventMode as u32 | State::ContinuousTimeMode as u32;
pub const INITIALIZED: u32 =
    State::StepComplete as u32 | State::StepFailed as u32 | State::Terminated as u32 | ME_RUNNING;
pub const CONFIGURING: u32 = State::Instantiated as u32 | State::InitializationMode as u32;

pub struct Instance {
    name: CString,
    logger: Option<fmi2CallbackLogger>,
    environment: fmi2ComponentEnvironment,
    /// Bit i: log category LOG_CATEGORIES[i] is on.
    categories: u32,
    pub state: State,
    pub sim: Simulation,
    pub last_successful_time: f64,
    /// The FMU states this instance handed out and has not freed: only
    /// these are accepted back, so a stale or foreign pointer is refused.
    states: Vec<*mut state::Snapshot>,
}

impl Drop for Instance {
    fn drop(&mut self) {
        for p in self.states.drain(..) {
            // SAFETY: every pointer here came from Box::into_raw and is live.
            drop(unsafe { Box::from_raw(p) });
        }
    }
}

fn category_bit(name: &str) -> Option<u32> {
    LOG_CATEGORIES
        .iter()
        .position(|c| *c == name)
        .map(|i| 1 << i)
}

fn status_category(status: fmi2Status) -> &'static str {
    match status {
        fmi2Warning => "logStatusWarning",
        fmi2Discard => "logStatusDiscard",
        fmi2Error | fmi2Fatal => "logStatusError",
        _ => "logEvents",
    }
}

impl Instance {
    fn new(
        name: CString,
        callbacks: &fmi2CallbackFunctions,
        logging_on: bool,
        model_exchange: bool,
        model_index: usize,
    ) -> Self {
        let mut sim = Simulation::new(model_index);
        sim.model_exchange = model_exchange;
        Instance {
            name,
            logger: callbacks.logger,
            environment: callbacks.componentEnvironment,
            categories: if logging_on { u32::MAX } else { 0 },
            state: State::Instantiated,
            sim,
            last_successful_time: 0.0,
            states: Vec::new(),
        }
    }

    pub fn snapshot(&self) -> state::Snapshot {
        state::Snapshot {
            sim: self.sim.clone(),
            state: self.state,
            last_successful_time: self.last_successful_time,
        }
    }

    pub fn restore(&mut self, s: &state::Snapshot) {
        self.sim.clone_from(&s.sim);
        self.state = s.state;
        self.last_successful_time = s.last_successful_time;
    }

    /// Stores `snap` in the FMU state `*slot` if that is one of ours, else in
    /// a new one, which `*slot` then points to.
    pub(crate) fn keep_state(&mut self, slot: &mut *mut state::Snapshot, snap: state::Snapshot) {
        if self.owns_state(*slot) {
            // SAFETY: owned and live (checked above).
            unsafe { **slot = snap };
        } else {
            let p = Box::into_raw(Box::new(snap));
            self.states.push(p);
            *slot = p;
        }
    }

    pub(crate) fn owns_state(&self, p: *mut state::Snapshot) -> bool {
        !p.is_null() && self.states.contains(&p)
    }

    /// The FMU state behind `p`, if this instance made it and has not freed it.
    pub(crate) fn state_ref(&self, p: *mut state::Snapshot) -> Option<&state::Snapshot> {
        // SAFETY: owned and live.
        self.owns_state(p).then(|| unsafe { &*p })
    }

    pub(crate) fn free_state(&mut self, p: *mut state::Snapshot) -> bool {
        match self.states.iter().position(|&q| q == p) {
            Some(i) => {
                self.states.swap_remove(i);
                // SAFETY: it was ours and is removed from the list first.
                drop(unsafe { Box::from_raw(p) });
                true
            }
            None => false,
        }
    }

    /// Warnings, discards and errors are always reported (they explain a
    /// status); debug messages only for the categories switched on.
    pub fn log(&self, status: fmi2Status, category: &str, message: &str) {
        let debug_on = category_bit(category).is_some_and(|b| self.categories & b != 0)
            || category_bit("logAll").is_some_and(|b| self.categories & b != 0);
        if status == fmi2OK && !debug_on {
            return;
        }
        log_to(
            self.logger,
            self.environment,
            &self.name,
            status,
            category,
            message,
        );
    }

    pub fn fail(&self, status: fmi2Status, message: &str) -> fmi2Status {
        self.log(status, status_category(status), message);
        status
    }

    pub fn events_enabled(&self) -> bool {
        ["logEvents", "logAll"]
            .iter()
            .any(|c| category_bit(c).is_some_and(|b| self.categories & b != 0))
    }

    pub fn log_events(&self, events: &EventRecord) {
        if events.count == 0 || !self.events_enabled() {
            return;
        }
        for &(k, t) in events.first.iter().take(events.count) {
            self.log(
                fmi2OK,
                "logEvents",
                &format!("t = {t:.9} s: {} switched", EventRecord::name(k)),
            );
        }
        if events.count > events.first.len() {
            self.log(
                fmi2OK,
                "logEvents",
                &format!(
                    "... and {} more switchings in this step",
                    events.count - events.first.len()
                ),
            );
        }
    }

    fn set_debug_logging(&mut self, on: bool, categories: &[String]) -> Result<(), String> {
        if categories.is_empty() {
            self.categories = if on { u32::MAX } else { 0 };
            return Ok(());
        }
        let mut mask = 0;
        for c in categories {
            mask |= category_bit(c).ok_or_else(|| {
                format!(
                    "unknown log category \"{c}\"; known: {}",
                    LOG_CATEGORIES.join(", ")
                )
            })?;
        }
        if on {
            self.categories |= mask;
        } else {
            self.categories &= !mask;
        }
        Ok(())
    }
}

/// The message always goes through a "%s" format: a '%' in it is text.
fn log_to(
    logger: Option<fmi2CallbackLogger>,
    env: fmi2ComponentEnvironment,
    name: &CString,
    status: fmi2Status,
    category: &str,
    message: &str,
) {
    let Some(logger) = logger else { return };
    let clean = |s: &str| CString::new(s.replace('\0', " ")).unwrap_or_default();
    let category = clean(category);
    let message = clean(message);
    unsafe {
        logger(
            env,
            name.as_ptr(),
            status,
            category.as_ptr(),
            c"%s".as_ptr(),
            message.as_ptr(),
        );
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

/// Runs `f` on the instance behind `c` if the state machine allows
/// `function` in the instance's state; a panic becomes fmi2Error and puts
/// the instance in the error state.
fn guarded(
    c: fmi2Component,
    function: &str,
    allowed: u32,
    f: impl FnOnce(&mut Instance) -> fmi2Status,
) -> fmi2Status {
    if c.is_null() {
        return fmi2Error;
    }
    let ptr = c as *mut Instance;
    let r = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: c came from fmi2Instantiate and has not been freed (the
        // importer's obligation under the standard).
        let inst = unsafe { &mut *ptr };
        if inst.state as u32 & allowed == 0 {
            return inst.fail(
                fmi2Error,
                &format!("{function} is not allowed in state {:?}", inst.state),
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
                inst.state = State::Error;
                inst.fail(
                    fmi2Error,
                    &format!("{function}: internal error (panic: {text})"),
                );
            }));
            fmi2Error
        }
    }
}

/// A panic barrier for functions without an instance.
fn barrier<T>(fallback: T, f: impl FnOnce() -> T) -> T {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or(fallback)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn instance() -> *mut Instance {
        let callbacks = fmi2CallbackFunctions {
            logger: None,
            allocateMemory: None,
            freeMemory: None,
            stepFinished: None,
            componentEnvironment: std::ptr::null_mut(),
        };
        Box::into_raw(Box::new(Instance::new(
            c"t".into(),
            &callbacks,
            false,
            false,
            0,
        )))
    }

    #[test]
    fn a_panic_becomes_fmi2error_and_the_error_state() {
        let p = instance();
        let s = guarded(p as fmi2Component, "fmi2Test", ANY, |_| panic!("boom"));
        assert_eq!(s, fmi2Error);
        let inst = unsafe { Box::from_raw(p) };
        assert_eq!(inst.state, State::Error);
    }

    #[test]
    fn calls_outside_their_states_are_refused() {
        let p = instance();
        let mut ran = false;
        let s = guarded(
            p as fmi2Component,
            "fmi2DoStep",
            State::StepComplete as u32,
            |_| {
                ran = true;
                fmi2OK
            },
        );
        assert_eq!((s, ran), (fmi2Error, false));
        assert_eq!(
            guarded(std::ptr::null_mut(), "fmi2DoStep", ANY, |_| fmi2OK),
            fmi2Error
        );
        drop(unsafe { Box::from_raw(p) });
    }
}
