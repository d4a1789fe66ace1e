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
use super::{barrier, guarded, log_to, Instance, State, ANY, CONFIGURING, INITIALIZED, ME_RUNNING};
use crate::simulation::{FailureKind, Taken};
use crate::variables::{model_by_guid, MODELS};
use std::ffi::{CStr, CString};
use std::os::raw::c_char;

const STEP_COMPLETE: u32 = State::StepComplete as u32;
const READABLE: u32 = State::InitializationMode as u32 | INITIALIZED | State::Error as u32;
const SETTABLE: u32 = CONFIGURING | STEP_COMPLETE | ME_RUNNING;
const EVENT_MODE: u32 = State::EventMode as u32;
const CT_MODE: u32 = State::ContinuousTimeMode as u32;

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
        if fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange {
            return refuse(&format!(
                "fmi2Instantiate: fmuType {fmuType} is neither Model Exchange (0) nor Co-Simulation (1)"
            ));
        }
        // One binary serves every model of the table; the GUID says which.
        let guid = text(fmuGUID);
        let Some(model_index) = guid.as_deref().and_then(model_by_guid) else {
            let known: Vec<String> = MODELS
                .iter()
                .map(|m| format!("{} {}", m.identifier, m.guid))
                .collect();
            return refuse(&format!(
                "fmi2Instantiate: GUID {} is not one of this binary's ({}); was the FMU rebuilt without its modelDescription.xml?",
                guid.unwrap_or_else(|| "(NULL)".into()),
                known.join(", ")
            ));
        };
        let inst = Box::new(Instance::new(
            cname,
            &callbacks,
            loggingOn != fmi2False,
            fmuType == fmi2ModelExchange,
            model_index,
        ));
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
                inst.state = if inst.sim.model_exchange {
                    State::EventMode
                } else {
                    State::StepComplete
                };
                inst.last_successful_time = inst.sim.time;
                if inst.sim.events.count > 0 {
                    inst.log_events(&inst.sim.events);
                }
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
        STEP_COMPLETE | State::StepFailed as u32 | State::Error as u32 | ME_RUNNING,
        |inst| {
            inst.state = State::Terminated;
            fmi2OK
        },
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: fmi2Component) -> fmi2Status {
    guarded(c, "fmi2Reset", ANY, |inst| {
        let me = inst.sim.model_exchange;
        inst.sim = crate::simulation::Simulation::new(inst.sim.model_index);
        inst.sim.model_exchange = me;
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
        // Model Exchange: discrete inputs set in continuous-time mode (fmpy
        // sets every input at every right-hand-side call) are held and take
        // effect at the next event iteration.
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
    guarded(c, "fmi2SetInteger", SETTABLE & !CT_MODE, |inst| {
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
    // Most doSteps of a run end inside the integrator's last step: answer
    // those without the panic barrier's frame (nothing on this path can
    // panic), and leave everything else to the guarded path.
    // SAFETY: as in `guarded`: c came from fmi2Instantiate, not yet freed.
    if let Some(inst) = unsafe { (c as *mut Instance).as_mut() } {
        if inst.state == State::StepComplete
            && inst
                .sim
                .step_within(currentCommunicationPoint, communicationStepSize)
        {
            inst.last_successful_time = inst.sim.time;
            return fmi2OK;
        }
    }
    do_step_guarded(c, currentCommunicationPoint, communicationStepSize)
}

// `extern "C"` (it cannot unwind: `guarded` catches panics), so the fast
// path above reaches it by a jump, without a frame of its own.
#[inline(never)]
extern "C" fn do_step_guarded(
    c: fmi2Component,
    currentCommunicationPoint: fmi2Real,
    communicationStepSize: fmi2Real,
) -> fmi2Status {
    guarded(c, "fmi2DoStep", STEP_COMPLETE, |inst| {
        match inst
            .sim
            .do_step(currentCommunicationPoint, communicationStepSize)
        {
            Ok(()) => {
                inst.last_successful_time = inst.sim.time;
                if inst.sim.events.count > 0 {
                    inst.log_events(&inst.sim.events);
                }
                fmi2OK
            }
            Err(f) => step_failed(inst, f, currentCommunicationPoint, communicationStepSize),
        }
    })
}

#[cold]
#[inline(never)]
fn step_failed(
    inst: &mut Instance,
    f: crate::simulation::StepFailure,
    t: f64,
    h: f64,
) -> fmi2Status {
    if f.kind == FailureKind::Integration {
        // The state is kept at the last communication point; the importer
        // may restore a saved state or reset.
        inst.state = State::StepFailed;
        inst.fail(
            fmi2Discard,
            &format!(
                "fmi2DoStep from t = {t} by {h}: {} (the integrator reached t = {}); the state is kept at t = {}",
                f.reason, f.time_reached, inst.sim.time
            ),
        )
    } else {
        inst.fail(fmi2Error, &format!("fmi2DoStep: {}", f.reason))
    }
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
        Some(snap) if snap.sim.model_exchange != inst.sim.model_exchange => inst.fail(
            fmi2Error,
            "fmi2SetFMUstate: the state belongs to an instance of the other interface (Model Exchange / Co-Simulation); state unchanged",
        ),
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
        match state::deserialize(bytes, inst.sim.model_index) {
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

unsupported!(fmi2SetRealInputDerivatives, "input derivatives are not used (canInterpolateInputs = false)",
    (_vr: *const fmi2ValueReference, _n: usize, _o: *const fmi2Integer, _v: *const fmi2Real));
unsupported!(fmi2GetRealOutputDerivatives, "output derivatives are not provided (maxOutputDerivativeOrder = 0)",
    (_vr: *const fmi2ValueReference, _n: usize, _o: *const fmi2Integer, _v: *mut fmi2Real));
#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: fmi2Component,
    vUnknown_ref: *const fmi2ValueReference,
    nUnknown: usize,
    vKnown_ref: *const fmi2ValueReference,
    nKnown: usize,
    dvKnown: *const fmi2Real,
    dvUnknown: *mut fmi2Real,
) -> fmi2Status {
    let allowed = State::InitializationMode as u32 | INITIALIZED;
    guarded(c, "fmi2GetDirectionalDerivative", allowed, |inst| {
        let (Some(u), Some(k), Some(seed), Some(out)) = (
            slice(vUnknown_ref, nUnknown),
            slice(vKnown_ref, nKnown),
            slice(dvKnown, nKnown),
            slice_mut(dvUnknown, nUnknown),
        ) else {
            return null_array(inst, "fmi2GetDirectionalDerivative");
        };
        if seed.iter().any(|s| !s.is_finite()) {
            return inst.fail(
                fmi2Error,
                "fmi2GetDirectionalDerivative: a seed is not finite",
            );
        }
        match inst.sim.directional_derivative(u, k, seed, out) {
            Ok(()) if out.iter().all(|v| v.is_finite()) => fmi2OK,
            Ok(()) => inst.fail(
                fmi2Error,
                "fmi2GetDirectionalDerivative: a derivative is not finite",
            ),
            Err(e) => inst.fail(fmi2Error, &format!("fmi2GetDirectionalDerivative: {e}")),
        }
    })
}

// ------------------------------------------------------------ Model Exchange

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterEventMode(c: fmi2Component) -> fmi2Status {
    guarded(c, "fmi2EnterEventMode", ME_RUNNING, |inst| {
        inst.state = State::EventMode;
        fmi2OK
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

#[no_mangle]
pub unsafe extern "C" fn fmi2NewDiscreteStates(
    c: fmi2Component,
    info: *mut fmi2EventInfo,
) -> fmi2Status {
    guarded(c, "fmi2NewDiscreteStates", EVENT_MODE, |inst| {
        if info.is_null() {
            return inst.fail(fmi2Error, "fmi2NewDiscreteStates: NULL eventInfo");
        }
        match inst.sim.update_discrete_states() {
            Ok(u) => {
                // The iteration runs to a fixed point inside, so one call settles it.
                *info = fmi2EventInfo {
                    newDiscreteStatesNeeded: fmi2False,
                    terminateSimulation: fmi2False,
                    nominalsOfContinuousStatesChanged: fmi2False,
                    valuesOfContinuousStatesChanged: if u.values_changed {
                        fmi2True
                    } else {
                        fmi2False
                    },
                    nextEventTimeDefined: fmi2False,
                    nextEventTime: 0.0,
                };
                if u.modes_changed && inst.events_enabled() {
                    let m = inst.sim.modes;
                    inst.log(
                        fmi2OK,
                        "logEvents",
                        &format!(
                            "t = {:.9} s: modes now stuck {}, relief open {}, make-up pump line {}, motor line {}",
                            inst.sim.time, m.stuck, m.relief_open, m.makeup_p, m.makeup_s
                        ),
                    );
                }
                fmi2OK
            }
            Err(e) => inst.fail(fmi2Error, &format!("fmi2NewDiscreteStates: {e}")),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterContinuousTimeMode(c: fmi2Component) -> fmi2Status {
    guarded(c, "fmi2EnterContinuousTimeMode", EVENT_MODE, |inst| {
        inst.state = State::ContinuousTimeMode;
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CompletedIntegratorStep(
    c: fmi2Component,
    _noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
    enterEventMode: *mut fmi2Boolean,
    terminateSimulation: *mut fmi2Boolean,
) -> fmi2Status {
    guarded(c, "fmi2CompletedIntegratorStep", CT_MODE, |inst| {
        if enterEventMode.is_null() || terminateSimulation.is_null() {
            return null_array(inst, "fmi2CompletedIntegratorStep");
        }
        inst.last_successful_time = inst.sim.time;
        *enterEventMode = if inst.sim.event_pending() {
            fmi2True
        } else {
            fmi2False
        };
        *terminateSimulation = fmi2False;
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetTime(c: fmi2Component, time: fmi2Real) -> fmi2Status {
    guarded(c, "fmi2SetTime", ME_RUNNING, |inst| {
        match inst.sim.set_time(time) {
            Ok(()) => fmi2OK,
            Err(e) => inst.fail(fmi2Error, &format!("fmi2SetTime: {e}")),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetContinuousStates(
    c: fmi2Component,
    x: *const fmi2Real,
    nx: usize,
) -> fmi2Status {
    guarded(c, "fmi2SetContinuousStates", CT_MODE, |inst| {
        let Some(x) = slice(x, nx) else {
            return null_array(inst, "fmi2SetContinuousStates");
        };
        match inst.sim.set_continuous_states(x) {
            Ok(()) => fmi2OK,
            Err(e) => inst.fail(fmi2Error, &format!("fmi2SetContinuousStates: {e}")),
        }
    })
}

/// The getters of Model Exchange share their argument checks.
unsafe fn me_get(
    c: fmi2Component,
    name: &str,
    allowed: u32,
    p: *mut fmi2Real,
    n: usize,
    f: impl FnOnce(&mut Instance, &mut [f64]) -> Result<(), String>,
) -> fmi2Status {
    guarded(c, name, allowed, |inst| {
        let Some(out) = slice_mut(p, n) else {
            return null_array(inst, name);
        };
        match f(inst, out) {
            Ok(()) => fmi2OK,
            Err(e) => inst.fail(fmi2Error, &format!("{name}: {e}")),
        }
    })
}

const ME_READABLE: u32 =
    State::InitializationMode as u32 | ME_RUNNING | State::Terminated as u32 | State::Error as u32;

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDerivatives(
    c: fmi2Component,
    x: *mut fmi2Real,
    nx: usize,
) -> fmi2Status {
    me_get(c, "fmi2GetDerivatives", ME_READABLE, x, nx, |i, o| {
        i.sim.derivatives(o)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetEventIndicators(
    c: fmi2Component,
    x: *mut fmi2Real,
    nx: usize,
) -> fmi2Status {
    me_get(c, "fmi2GetEventIndicators", ME_READABLE, x, nx, |i, o| {
        i.sim.event_indicators(o)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetContinuousStates(
    c: fmi2Component,
    x: *mut fmi2Real,
    nx: usize,
) -> fmi2Status {
    me_get(c, "fmi2GetContinuousStates", ME_READABLE, x, nx, |i, o| {
        i.sim.continuous_states(o)
    })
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
        ME_READABLE,
        x,
        nx,
        |i, o| i.sim.nominals(o),
    )
}
