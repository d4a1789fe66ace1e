//! Co-Simulation: doStep and its status, and the input and output
//! derivatives of masters that extrapolate.

use super::types::*;
use super::{call, null_array, null_pointer, slice, slice_mut, Instance};
use crate::instance::{Component as _, FailureKind, Op, Status, StepFailure};

#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: fmi2Component,
    currentCommunicationPoint: fmi2Real,
    communicationStepSize: fmi2Real,
    _noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
) -> fmi2Status {
    let (t, h) = (currentCommunicationPoint, communicationStepSize);
    // Most doSteps of a run end inside the integrator's last step: a few
    // comparisons that cannot panic, answered before the panic barrier
    // (whose frame costs about a sixth of a settled start-up: measured).
    // SAFETY: as in `call`: a live instance, which no other call holds.
    if let Some(inst) = unsafe { super::instance_of_handle(c).as_mut() } {
        if inst.can_step() {
            if let Some(now) = inst.component.step_within(t, h) {
                inst.last_successful_time = now;
                return fmi2OK;
            }
        }
    }
    do_step(c, t, h)
}

/// Every other doStep: the barrier, the lifecycle check, the integrator.
#[inline(never)]
fn do_step(c: fmi2Component, t: f64, h: f64) -> fmi2Status {
    call(c, "fmi2DoStep", Op::DoStep, |inst| {
        match inst.component.do_step(t, h) {
            Ok(()) => {
                inst.last_successful_time = inst.component.time();
                if inst.component.events().count > 0 {
                    inst.log_events();
                }
                Status::Ok
            }
            Err(f) => step_failed(inst, f, t, h),
        }
    })
}

#[cold]
#[inline(never)]
fn step_failed(inst: &mut Instance, f: StepFailure, t: f64, h: f64) -> Status {
    if f.kind == FailureKind::Integration {
        // The state is kept at the last communication point; the importer
        // may restore a saved state or reset.
        inst.step_failed();
        inst.fail(
            Status::Discard,
            &format!(
                "fmi2DoStep from t = {t:?} by {h:?}: {} (the integrator reached t = {:?}); the state is kept at t = {:?} \
                 and the instance is in stepFailed: restore a saved state with fmi2SetFMUstate, or fmi2Reset. {}",
                f.reason,
                f.time_reached,
                inst.component.time(),
                f.advice
            ),
        )
    } else {
        inst.fail(Status::Error, &format!("fmi2DoStep: {}", f.reason))
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: fmi2Component) -> fmi2Status {
    call(c, "fmi2CancelStep", Op::Any, |inst| {
        inst.fail(
            Status::Error,
            "fmi2CancelStep: doStep never runs asynchronously here (canRunAsynchronuously = false)",
        )
    })
}

/// The status getters: `answer` fills the value for the kinds this FMU
/// provides (returning true); any other kind is fmi2Discard.
unsafe fn status_of<T>(
    c: fmi2Component,
    function: &str,
    kind: fmi2StatusKind,
    value: *mut T,
    answer: impl FnOnce(&Instance, fmi2StatusKind, &mut T) -> bool,
) -> fmi2Status {
    call(c, function, Op::GetStatus, |inst| {
        if value.is_null() {
            return null_pointer(inst, function, "value");
        }
        if answer(inst, kind, &mut *value) {
            Status::Ok
        } else {
            inst.fail(
                Status::Discard,
                &format!("{function}: status kind {kind} is not provided"),
            )
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Status,
) -> fmi2Status {
    status_of(c, "fmi2GetStatus", s, value, |inst, kind, v| {
        if kind != fmi2DoStepStatus {
            return false;
        }
        *v = if inst.has_failed_a_step() {
            fmi2Discard
        } else {
            fmi2OK
        };
        true
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Real,
) -> fmi2Status {
    status_of(c, "fmi2GetRealStatus", s, value, |inst, kind, v| {
        if kind != fmi2LastSuccessfulTime {
            return false;
        }
        *v = inst.last_successful_time;
        true
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Integer,
) -> fmi2Status {
    status_of(c, "fmi2GetIntegerStatus", s, value, |_, _, _| false)
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    status_of(c, "fmi2GetBooleanStatus", s, value, |_, kind, v| {
        if kind != fmi2Terminated {
            return false;
        }
        *v = fmi2False;
        true
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2String,
) -> fmi2Status {
    status_of(c, "fmi2GetStringStatus", s, value, |_, _, _| false)
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    n: usize,
    order: *const fmi2Integer,
    value: *const fmi2Real,
) -> fmi2Status {
    const F: &str = "fmi2SetRealInputDerivatives";
    call(c, F, Op::SetInputDerivatives, |inst| {
        let (Some(vrs), Some(orders), Some(values)) =
            (slice(vr, n), slice(order, n), slice(value, n))
        else {
            return null_array(inst, F);
        };
        // All or nothing: a copy takes them, and replaces the instance
        // only if every one is taken.
        let mut next = inst.component.clone();
        for ((&r, &o), &x) in vrs.iter().zip(orders).zip(values) {
            if let Err(e) = next.set_input_derivative(r, o, x) {
                return inst.fail(Status::Error, &format!("{F}: {e}"));
            }
        }
        inst.component = next;
        Status::Ok
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    n: usize,
    order: *const fmi2Integer,
    value: *mut fmi2Real,
) -> fmi2Status {
    const F: &str = "fmi2GetRealOutputDerivatives";
    call(c, F, Op::GetOutputDerivatives, |inst| {
        let (Some(vrs), Some(orders), Some(out)) =
            (slice(vr, n), slice(order, n), slice_mut(value, n))
        else {
            return null_array(inst, F);
        };
        for ((&r, &o), slot) in vrs.iter().zip(orders).zip(out.iter_mut()) {
            match inst.component.output_derivative(r, o) {
                Ok(d) => *slot = d,
                Err(e) => return inst.fail(Status::Error, &format!("{F}: {e}")),
            }
        }
        Status::Ok
    })
}
