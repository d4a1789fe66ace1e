//! The exported fmi2* functions. Each checks its arguments and the state
//! machine, then delegates to the simulation; nothing here panics across
//! the boundary (see `guarded`).
#![allow(
    non_snake_case,
    non_upper_case_globals,
    clippy::missing_safety_doc,
    clippy::not_unsafe_ptr_arg_deref
)]

use super::state::{self, Snapshot};
use super::types::*;
use super::{barrier, guarded, log_to, Instance, State, ANY, CONFIGURING, INITIALIZED};
use crate::simulation::{FailureKind, Taken};
use crate::variables::{GUID, MODEL_IDENTIFIER};
use std::ffi::{CStr, CString};
use std::os::raw::c_char;

const STEP_COMPLETE: u32 = State::StepComplete as u32;
const READABLE: u32 = State::InitializationMode as u32 | INITIALIZED | State::Error as u32;
const SETTABLE: u32 = CONFIGURING | STEP_COMPLETE;

unsafe fn slice<'a, T>(p: *const T, n: usize) -> Option<&'a [T]> {
    if n == 0 {
        Some(&[])
    } else if p.is_null() {
        None
    } else {
        Some(std::slice::from_raw_parts(p, n))
    }
}

unsafe fn slice_mut<'a, T>(p: *mut T, n: usize) -> Option<&'a mut [T]> {
    if n == 0 {
        Some(&mut [])
    } else if p.is_null() {
        None
    } else {
        Some(std::slice::from_raw_parts_mut(p, n))
    }
}

unsafe fn text(p: fmi2String) -> Option<String> {
    if p.is_null() {
        None
    } else {
        Some(CStr::from_ptr(p).to_string_lossy().into_owned())
    }
}

fn null_array(inst: &Instance, function: &str) -> fmi2Status {
    inst.fail(
        fmi2Error,
        &format!("{function}: NULL array with a non-zero count"),
    )
}

#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instanceName: fmi2String,
    fmuType: fmi2Type,
    fmuGUID: fmi2String,
    _fmuResourceLocation: fmi2String,
    functions: *const fmi2CallbackFunctions,
    _visible: fmi2Boolean,
    loggingOn: fmi2Boolean,
) -> fmi2Component {
    barrier(std::ptr::null_mut(), || {
        if functions.is_null() {
            return std::ptr::null_mut();
        }
        let callbacks = *functions;
        let name = text(instanceName).unwrap_or_default();
        let cname = CString::new(name.clone()).unwrap_or_default();
        let refuse = |message: &str| {
            log_to(
                callbacks.logger,
                callbacks.componentEnvironment,
                &cname,
                fmi2Error,
                "logStatusError",
                message,
            );
            std::ptr::null_mut()
        };
        if name.is_empty() {
            return refuse("fmi2Instantiate: the instance name must not be empty");
        }
        if fmuType != fmi2CoSimulation {
            return refuse(&format!(
                "fmi2Instantiate: {MODEL_IDENTIFIER} supports Co-Simulation only (fmuType {fmuType} requested)"
            ));
        }
        match text(fmuGUID) {
            Some(g) if g == GUID => {}
            g => {
                return refuse(&format!(
                    "fmi2Instantiate: GUID {} does not match this binary's {GUID}; was the FMU rebuilt without its modelDescription.xml?",
                    g.unwrap_or_else(|| "(NULL)".into())
                ))
            }
        }
        let inst = Box::new(Instance::new(cname, &callbacks, loggingOn != fmi2False));
        Box::into_raw(inst) as fmi2Component
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: fmi2Component) {
    if c.is_null() {
        return;
    }
    barrier((), || drop(Box::from_raw(c as *mut Instance)));
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: fmi2Component,
    loggingOn: fmi2Boolean,
    nCategories: usize,
    categories: *const fmi2String,
) -> fmi2Status {
    guarded(c, "fmi2SetDebugLogging", ANY, |inst| {
        let Some(cats) = slice(categories, nCategories) else {
            return null_array(inst, "fmi2SetDebugLogging");
        };
        let mut names = Vec::with_capacity(cats.len());
        for &p in cats {
            match text(p) {
                Some(s) => names.push(s),
                None => return inst.fail(fmi2Error, "fmi2SetDebugLogging: NULL category name"),
            }
        }
        match inst.set_debug_logging(loggingOn != fmi2False, &names) {
            Ok(()) => fmi2OK,
            Err(e) => inst.fail(fmi2Error, &format!("fmi2SetDebugLogging: {e}")),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: fmi2Component,
    toleranceDefined: fmi2Boolean,
    tolerance: fmi2Real,
    startTime: fmi2Real,
    stopTimeDefined: fmi2Boolean,
    stopTime: fmi2Real,
) -> fmi2Status {
    guarded(
        c,
        "fmi2SetupExperiment",
        State::Instantiated as u32,
        |inst| {
            let tol = (toleranceDefined != fmi2False).then_some(tolerance);
            let stop = (stopTimeDefined != fmi2False).then_some(stopTime);
            match inst.sim.setup(tol, startTime, stop) {
                Ok(Taken::Exactly) => {
                    inst.last_successful_time = startTime;
                    fmi2OK
                }
                Ok(Taken::Clamped(note)) => {
                    inst.last_successful_time = startTime;
                    inst.fail(fmi2Warning, &format!("fmi2SetupExperiment: {note}"))
                }
                Err(e) => inst.fail(fmi2Error, &format!("fmi2SetupExperiment: {e}")),
            }
        },
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status {
    guarded(
        c,
        "fmi2EnterInitializationMode",
        State::Instantiated as u32,
        |inst| {
            inst.state = State::InitializationMode;
            fmi2OK
        },
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status {
    guarded(
        c,
        "fmi2ExitInitializationMode",
        State::InitializationMode as u32,
        |inst| match inst.sim.initialize() {
            Ok(()) => {
                inst.state = State::StepComplete;
                inst.last_successful_time = inst.sim.time;
                inst.log_events(&inst.sim.events);
                fmi2OK
            }
            Err(e) => inst.fail(fmi2Error, &format!("fmi2ExitInitializationMode: {e}")),
        },
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: fmi2Component) -> fmi2Status {
    guarded(
        c,
        "fmi2Terminate",
        STEP_COMPLETE | State::StepFailed as u32 | State::Error as u32,
        |inst| {
            inst.state = State::Terminated;
            fmi2OK
        },
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: fmi2Component) -> fmi2Status {
    guarded(c, "fmi2Reset", ANY, |inst| {
        inst.sim = crate::simulation::Simulation::new();
        inst.state = State::Instantiated;
        inst.last_successful_time = 0.0;
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Real,
) -> fmi2Status {
    guarded(c, "fmi2GetReal", READABLE, |inst| {
        let (Some(vrs), Some(out)) = (slice(vr, nvr), slice_mut(value, nvr)) else {
            return null_array(inst, "fmi2GetReal");
        };
        match inst.sim.get_reals(vrs, out) {
            Ok(()) if out.iter().all(|v| v.is_finite()) => fmi2OK,
            Ok(()) => inst.fail(fmi2Error, "fmi2GetReal: a value is not finite"),
            Err(e) => inst.fail(fmi2Error, &format!("fmi2GetReal: {e}")),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBoolean(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    guarded(c, "fmi2GetBoolean", READABLE, |inst| {
        let (Some(vrs), Some(out)) = (slice(vr, nvr), slice_mut(value, nvr)) else {
            return null_array(inst, "fmi2GetBoolean");
        };
        for (slot, &r) in out.iter_mut().zip(vrs) {
            match inst.sim.get_boolean(r) {
                Some(b) => *slot = if b { fmi2True } else { fmi2False },
                None => {
                    return inst.fail(
                        fmi2Error,
                        &format!("fmi2GetBoolean: value reference {r} is not a Boolean variable"),
                    )
                }
            }
        }
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Integer,
) -> fmi2Status {
    guarded(c, "fmi2GetInteger", READABLE, |inst| {
        let (Some(vrs), Some(out)) = (slice(vr, nvr), slice_mut(value, nvr)) else {
            return null_array(inst, "fmi2GetInteger");
        };
        for (slot, &r) in out.iter_mut().zip(vrs) {
            match inst.sim.get_integer(r) {
                Some(v) => *slot = v,
                None => {
                    return inst.fail(
                        fmi2Error,
                        &format!("fmi2GetInteger: value reference {r} is not an Integer variable"),
                    )
                }
            }
        }
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetString(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2String,
) -> fmi2Status {
    guarded(c, "fmi2GetString", READABLE, |inst| {
        let (Some(vrs), Some(_)) = (slice(vr, nvr), slice_mut(value, nvr)) else {
            return null_array(inst, "fmi2GetString");
        };
        match vrs.first() {
            None => fmi2OK,
            Some(r) => inst.fail(
                fmi2Error,
                &format!("fmi2GetString: no String variable has value reference {r}"),
            ),
        }
    })
}

fn set_status(inst: &Instance, function: &str, r: Result<Vec<String>, String>) -> fmi2Status {
    match r {
        Ok(notes) if notes.is_empty() => fmi2OK,
        Ok(notes) => {
            for n in &notes {
                inst.log(fmi2Warning, "logStatusWarning", &format!("{function}: {n}"));
            }
            fmi2Warning
        }
        Err(e) => inst.fail(fmi2Error, &format!("{function}: {e}")),
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Real,
) -> fmi2Status {
    guarded(c, "fmi2SetReal", SETTABLE, |inst| {
        let (Some(vrs), Some(vals)) = (slice(vr, nvr), slice(value, nvr)) else {
            return null_array(inst, "fmi2SetReal");
        };
        let r = inst.sim.set_all(vrs, vals, |s, r, v| s.set_real(r, v));
        set_status(inst, "fmi2SetReal", r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetBoolean(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Boolean,
) -> fmi2Status {
    guarded(c, "fmi2SetBoolean", SETTABLE, |inst| {
        let (Some(vrs), Some(vals)) = (slice(vr, nvr), slice(value, nvr)) else {
            return null_array(inst, "fmi2SetBoolean");
        };
        let r = inst
            .sim
            .set_all(vrs, vals, |s, r, v| s.set_boolean(r, v != fmi2False));
        set_status(inst, "fmi2SetBoolean", r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Integer,
) -> fmi2Status {
    guarded(c, "fmi2SetInteger", SETTABLE, |inst| {
        let (Some(vrs), Some(vals)) = (slice(vr, nvr), slice(value, nvr)) else {
            return null_array(inst, "fmi2SetInteger");
        };
        let r = inst.sim.set_all(vrs, vals, |s, r, v| s.set_integer(r, v));
        set_status(inst, "fmi2SetInteger", r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetString(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2String,
) -> fmi2Status {
    guarded(c, "fmi2SetString", SETTABLE, |inst| {
        let (Some(vrs), Some(_)) = (slice(vr, nvr), slice(value, nvr)) else {
            return null_array(inst, "fmi2SetString");
        };
        match vrs.first() {
            None => fmi2OK,
            Some(r) => inst.fail(
                fmi2Error,
                &format!("fmi2SetString: no String variable has value reference {r}"),
            ),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: fmi2Component,
    currentCommunicationPoint: fmi2Real,
    communicationStepSize: fmi2Real,
    _noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
) -> fmi2Status {
    guarded(c, "fmi2DoStep", STEP_COMPLETE, |inst| {
        match inst
            .sim
            .do_step(currentCommunicationPoint, communicationStepSize)
        {
            Ok(()) => {
                inst.last_successful_time = inst.sim.time;
                inst.log_events(&inst.sim.events);
                fmi2OK
            }
            Err(f) if f.kind == FailureKind::Integration => {
                // The state is kept at the last communication point; the
                // importer may restore a saved state or reset.
                inst.state = State::StepFailed;
                inst.fail(
                    fmi2Discard,
                    &format!(
                        "fmi2DoStep from t = {currentCommunicationPoint} by {communicationStepSize}: {} (the integrator reached t = {}); the state is kept at t = {}",
                        f.reason, f.time_reached, inst.sim.time
                    ),
                )
            }
            Err(f) => inst.fail(fmi2Error, &format!("fmi2DoStep: {}", f.reason)),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: fmi2Component) -> fmi2Status {
    guarded(c, "fmi2CancelStep", ANY, |inst| {
        inst.fail(
            fmi2Error,
            "fmi2CancelStep: doStep never runs asynchronously here (canRunAsynchronuously = false)",
        )
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Status,
) -> fmi2Status {
    guarded(c, "fmi2GetStatus", INITIALIZED, |inst| {
        if value.is_null() {
            return null_array(inst, "fmi2GetStatus");
        }
        match s {
            fmi2DoStepStatus => {
                *value = if inst.state == State::StepFailed {
                    fmi2Discard
                } else {
                    fmi2OK
                };
                fmi2OK
            }
            _ => inst.fail(
                fmi2Discard,
                &format!("fmi2GetStatus: status kind {s} is not provided"),
            ),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Real,
) -> fmi2Status {
    guarded(c, "fmi2GetRealStatus", INITIALIZED, |inst| {
        if value.is_null() {
            return null_array(inst, "fmi2GetRealStatus");
        }
        match s {
            fmi2LastSuccessfulTime => {
                *value = inst.last_successful_time;
                fmi2OK
            }
            _ => inst.fail(
                fmi2Discard,
                &format!("fmi2GetRealStatus: status kind {s} is not provided"),
            ),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    _v: *mut fmi2Integer,
) -> fmi2Status {
    guarded(c, "fmi2GetIntegerStatus", INITIALIZED, |inst| {
        inst.fail(
            fmi2Discard,
            &format!("fmi2GetIntegerStatus: status kind {s} is not provided"),
        )
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    guarded(c, "fmi2GetBooleanStatus", INITIALIZED, |inst| {
        if value.is_null() {
            return null_array(inst, "fmi2GetBooleanStatus");
        }
        match s {
            fmi2Terminated => {
                *value = fmi2False;
                fmi2OK
            }
            _ => inst.fail(
                fmi2Discard,
                &format!("fmi2GetBooleanStatus: status kind {s} is not provided"),
            ),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    _v: *mut fmi2String,
) -> fmi2Status {
    guarded(c, "fmi2GetStringStatus", INITIALIZED, |inst| {
        inst.fail(
            fmi2Discard,
            &format!("fmi2GetStringStatus: status kind {s} is not provided"),
        )
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status {
    guarded(c, "fmi2GetFMUstate", ANY, |inst| {
        if s.is_null() {
            return inst.fail(fmi2Error, "fmi2GetFMUstate: NULL FMUstate pointer");
        }
        let mut slot = *s as *mut Snapshot;
        let snap = inst.snapshot();
        inst.keep_state(&mut slot, snap);
        *s = slot as fmi2FMUstate;
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: fmi2Component, s: fmi2FMUstate) -> fmi2Status {
    guarded(c, "fmi2SetFMUstate", ANY, |inst| {
        match inst.state_ref(s as *mut Snapshot) {
        Some(snap) => {
            let snap = snap.clone();
            inst.restore(&snap);
            fmi2OK
        }
        None => inst.fail(
            fmi2Error,
            "fmi2SetFMUstate: not an FMU state of this instance (NULL, freed, or from another instance); state unchanged",
        ),
    }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status {
    guarded(c, "fmi2FreeFMUstate", ANY, |inst| {
        if s.is_null() || (*s).is_null() {
            return fmi2OK; // nothing to free, as for free(NULL)
        }
        if inst.free_state(*s as *mut Snapshot) {
            *s = std::ptr::null_mut();
            fmi2OK
        } else {
            inst.fail(
                fmi2Error,
                "fmi2FreeFMUstate: not an FMU state of this instance",
            )
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: fmi2Component,
    s: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    guarded(c, "fmi2SerializedFMUstateSize", ANY, |inst| {
        if size.is_null() {
            return null_array(inst, "fmi2SerializedFMUstateSize");
        }
        let Some(snap) = inst.state_ref(s as *mut Snapshot) else {
            return inst.fail(
                fmi2Error,
                "fmi2SerializedFMUstateSize: not an FMU state of this instance",
            );
        };
        match state::serialize(snap) {
            Ok(bytes) => {
                *size = bytes.len();
                fmi2OK
            }
            Err(e) => inst.fail(fmi2Error, &format!("fmi2SerializedFMUstateSize: {e}")),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: fmi2Component,
    s: fmi2FMUstate,
    buffer: *mut fmi2Byte,
    size: usize,
) -> fmi2Status {
    guarded(c, "fmi2SerializeFMUstate", ANY, |inst| {
        let Some(snap) = inst.state_ref(s as *mut Snapshot) else {
            return inst.fail(
                fmi2Error,
                "fmi2SerializeFMUstate: not an FMU state of this instance",
            );
        };
        let bytes = match state::serialize(snap) {
            Ok(b) => b,
            Err(e) => return inst.fail(fmi2Error, &format!("fmi2SerializeFMUstate: {e}")),
        };
        if size < bytes.len() {
            return inst.fail(
                fmi2Error,
                &format!(
                    "fmi2SerializeFMUstate: buffer of {size} bytes, {} needed",
                    bytes.len()
                ),
            );
        }
        let Some(out) = slice_mut(buffer as *mut u8, bytes.len()) else {
            return null_array(inst, "fmi2SerializeFMUstate");
        };
        out.copy_from_slice(&bytes);
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: fmi2Component,
    buffer: *const fmi2Byte,
    size: usize,
    s: *mut fmi2FMUstate,
) -> fmi2Status {
    guarded(c, "fmi2DeSerializeFMUstate", ANY, |inst| {
        if s.is_null() {
            return inst.fail(fmi2Error, "fmi2DeSerializeFMUstate: NULL FMUstate pointer");
        }
        let Some(bytes) = slice(buffer as *const u8, size) else {
            return null_array(inst, "fmi2DeSerializeFMUstate");
        };
        match state::deserialize(bytes) {
            Ok(snap) => {
                let mut slot = *s as *mut Snapshot;
                inst.keep_state(&mut slot, snap);
                *s = slot as fmi2FMUstate;
                fmi2OK
            }
            Err(e) => inst.fail(
                fmi2Error,
                &format!("fmi2DeSerializeFMUstate: refused ({e}); no FMU state was changed"),
            ),
        }
    })
}

/// Functions this version declares unsupported in modelDescription.xml:
/// exported because importers resolve every symbol, refused with a reason.
macro_rules! unsupported {
    ($name:ident, $why:expr, ($($arg:ident : $ty:ty),*)) => {
        #[no_mangle]
        pub unsafe extern "C" fn $name(c: fmi2Component, $($arg: $ty),*) -> fmi2Status {
            $(let _ = $arg;)*
            guarded(c, stringify!($name), ANY, |inst| {
                inst.fail(fmi2Error, concat!(stringify!($name), ": ", $why))
            })
        }
    };
}

unsupported!(fmi2GetDirectionalDerivative, "directional derivatives are not provided yet (providesDirectionalDerivative = false)",
    (_u: *const fmi2ValueReference, _nu: usize, _z: *const fmi2ValueReference, _nz: usize, _dz: *const fmi2Real, _dv: *mut fmi2Real));
unsupported!(fmi2SetRealInputDerivatives, "input derivatives are not used (canInterpolateInputs = false)",
    (_vr: *const fmi2ValueReference, _n: usize, _o: *const fmi2Integer, _v: *const fmi2Real));
unsupported!(fmi2GetRealOutputDerivatives, "output derivatives are not provided (maxOutputDerivativeOrder = 0)",
    (_vr: *const fmi2ValueReference, _n: usize, _o: *const fmi2Integer, _v: *mut fmi2Real));
// Model Exchange: not declared in this version's modelDescription.xml.
unsupported!(
    fmi2EnterEventMode,
    "Model Exchange is not provided by this FMU",
    ()
);
unsupported!(fmi2NewDiscreteStates, "Model Exchange is not provided by this FMU", (_e: *mut std::os::raw::c_void));
unsupported!(
    fmi2EnterContinuousTimeMode,
    "Model Exchange is not provided by this FMU",
    ()
);
unsupported!(fmi2CompletedIntegratorStep, "Model Exchange is not provided by this FMU", (_n: fmi2Boolean, _e: *mut fmi2Boolean, _t: *mut fmi2Boolean));
unsupported!(fmi2SetTime, "Model Exchange is not provided by this FMU", (_t: fmi2Real));
unsupported!(fmi2SetContinuousStates, "Model Exchange is not provided by this FMU", (_x: *const fmi2Real, _n: usize));
unsupported!(fmi2GetDerivatives, "Model Exchange is not provided by this FMU", (_x: *mut fmi2Real, _n: usize));
unsupported!(fmi2GetEventIndicators, "Model Exchange is not provided by this FMU", (_x: *mut fmi2Real, _n: usize));
unsupported!(fmi2GetContinuousStates, "Model Exchange is not provided by this FMU", (_x: *mut fmi2Real, _n: usize));
unsupported!(fmi2GetNominalsOfContinuousStates, "Model Exchange is not provided by this FMU", (_x: *mut fmi2Real, _n: usize));
