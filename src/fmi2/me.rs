//! Model Exchange: time, states, derivatives, event indicators and the
//! event iteration.

use super::types::*;
use super::{call, done, null_array, null_pointer, slice, slice_mut, Instance};
use crate::instance::{Component as _, Op, Status};

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterEventMode(c: fmi2Component) -> fmi2Status {
    call(c, "fmi2EnterEventMode", Op::EnterEventMode, |inst| {
        inst.enter_event_mode();
        Status::Ok
    })
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct fmi2EventInfo {
    pub newDiscreteStatesNeeded: fmi2Boolean,
    pub terminateSimulation: fmi2Boolean,
    pub nominalsOfContinuousStatesChanged: fmi2Boolean,
    pub valuesOfContinuousStatesChanged: fmi2Boolean,
    pub nextEventTimeDefined: fmi2Boolean,
    pub nextEventTime: fmi2Real,
}

fn boolean(b: bool) -> fmi2Boolean {
    if b {
        fmi2True
    } else {
        fmi2False
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2NewDiscreteStates(
    c: fmi2Component,
    info: *mut fmi2EventInfo,
) -> fmi2Status {
    const F: &str = "fmi2NewDiscreteStates";
    call(c, F, Op::NewDiscreteStates, |inst| {
        if info.is_null() {
            return inst.fail(Status::Error, &format!("{F}: NULL eventInfo"));
        }
        match inst.component.update_discrete_states() {
            Ok(u) => {
                // The iteration runs to a fixed point inside, so one call settles it.
                *info = fmi2EventInfo {
                    valuesOfContinuousStatesChanged: boolean(u.values_changed),
                    ..fmi2EventInfo::default()
                };
                if u.modes_changed && inst.log.events_enabled() {
                    inst.log.log(
                        Status::Ok,
                        "logEvents",
                        &format!(
                            "t = {} s: modes now {}",
                            crate::instance::log::time(inst.component.time()),
                            inst.component.describe_modes()
                        ),
                    );
                }
                Status::Ok
            }
            Err(e) => inst.fail(Status::Error, &format!("{F}: {e}")),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterContinuousTimeMode(c: fmi2Component) -> fmi2Status {
    call(
        c,
        "fmi2EnterContinuousTimeMode",
        Op::EnterContinuousTimeMode,
        |inst| {
            inst.enter_continuous_time_mode();
            Status::Ok
        },
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CompletedIntegratorStep(
    c: fmi2Component,
    _noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
    enterEventMode: *mut fmi2Boolean,
    terminateSimulation: *mut fmi2Boolean,
) -> fmi2Status {
    const F: &str = "fmi2CompletedIntegratorStep";
    call(c, F, Op::CompletedIntegratorStep, |inst| {
        if enterEventMode.is_null() || terminateSimulation.is_null() {
            return null_pointer(inst, F, "enterEventMode or terminateSimulation");
        }
        inst.last_successful_time = inst.component.time();
        *enterEventMode = boolean(inst.component.event_pending());
        *terminateSimulation = fmi2False;
        Status::Ok
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetTime(c: fmi2Component, time: fmi2Real) -> fmi2Status {
    call(c, "fmi2SetTime", Op::SetTime, |inst| {
        let r = inst.component.set_time(time);
        if r.is_ok() {
            // Time moved back within a completed step (a root search): the
            // last completed point is no longer behind the state.
            inst.last_successful_time = inst.last_successful_time.min(time);
        }
        done(inst, "fmi2SetTime", r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetContinuousStates(
    c: fmi2Component,
    x: *const fmi2Real,
    nx: usize,
) -> fmi2Status {
    const F: &str = "fmi2SetContinuousStates";
    call(c, F, Op::SetContinuousStates, |inst| {
        let Some(x) = slice(x, nx) else {
            return null_array(inst, F);
        };
        let r = inst.component.set_continuous_states(x);
        done(inst, F, r)
    })
}

/// The getters of Model Exchange share their argument checks.
unsafe fn me_get(
    c: fmi2Component,
    name: &str,
    op: Op,
    p: *mut fmi2Real,
    n: usize,
    f: impl FnOnce(&mut Instance, &mut [f64]) -> Result<(), String>,
) -> fmi2Status {
    call(c, name, op, |inst| {
        let Some(out) = slice_mut(p, n) else {
            return null_array(inst, name);
        };
        let r = f(inst, out);
        done(inst, name, r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDerivatives(
    c: fmi2Component,
    x: *mut fmi2Real,
    nx: usize,
) -> fmi2Status {
    me_get(
        c,
        "fmi2GetDerivatives",
        Op::GetModelExchangeValues,
        x,
        nx,
        |i, o| i.component.derivatives(o),
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetEventIndicators(
    c: fmi2Component,
    x: *mut fmi2Real,
    nx: usize,
) -> fmi2Status {
    me_get(
        c,
        "fmi2GetEventIndicators",
        Op::GetModelExchangeValues,
        x,
        nx,
        |i, o| i.component.event_indicators(o),
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetContinuousStates(
    c: fmi2Component,
    x: *mut fmi2Real,
    nx: usize,
) -> fmi2Status {
    me_get(
        c,
        "fmi2GetContinuousStates",
        Op::GetModelExchangeValues,
        x,
        nx,
        |i, o| i.component.continuous_states(o),
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetNominalsOfContinuousStates(
    c: fmi2Component,
    x: *mut fmi2Real,
    nx: usize,
) -> fmi2Status {
    me_get(
        c,
        "fmi2GetNominalsOfContinuousStates",
        Op::GetNominals,
        x,
        nx,
        |i, o| i.component.nominals(o),
    )
}
