//! The life cycle: instantiate, set up, initialise, terminate, reset, free.

use super::types::*;
use super::{call, done, log_to, null_array, sink, slice, text, Instance};
use crate::instance::log::Log;
use crate::instance::values::Taken;
use crate::instance::{barrier, refusal, Component as _, Interface, Op, Status};
use crate::variables::MODELS;
use std::ffi::CString;
use std::os::raw::c_char;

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
                &format!("fmi2Instantiate: {message}"),
            );
            std::ptr::null_mut()
        };
        if name.is_empty() {
            return refuse("the instance name must not be NULL or empty");
        }
        let interface = match fmuType {
            fmi2ModelExchange => Interface::ModelExchange,
            fmi2CoSimulation => Interface::CoSimulation,
            _ => {
                return refuse(&format!(
                    "fmuType {fmuType} is neither Model Exchange (0) nor Co-Simulation (1)"
                ))
            }
        };
        // One binary serves every model of the table; the GUID says which.
        let guid = text(fmuGUID);
        let Some(model) = guid
            .as_deref()
            .and_then(|g| MODELS.iter().position(|m| m.guid == g))
        else {
            let known: Vec<String> = MODELS
                .iter()
                .map(|m| format!("{} {}", m.identifier, m.guid))
                .collect();
            return refuse(&format!(
                "GUID {} is not one of this binary's ({}); was the FMU rebuilt without its modelDescription.xml?",
                guid.unwrap_or_else(|| "(NULL)".into()),
                known.join(", ")
            ));
        };
        if let Some(why) = refusal(model, interface) {
            return refuse(&why);
        }
        let log = Log::new(
            Some(sink(&callbacks, cname.clone())),
            loggingOn != fmi2False,
        );
        super::new_handle(Instance::new(model, interface, log))
    })
}

/// An instance of `MODELS[model]` with no logger, for Rust callers (tests,
/// examples, fuzz targets) that drive the C functions directly.
pub fn instantiate_model(model: usize, interface: fmi2Type, name: &str) -> fmi2Component {
    let guid = CString::new(MODELS[model].guid).unwrap();
    let name = CString::new(name).unwrap();
    let callbacks = fmi2CallbackFunctions::NONE;
    unsafe {
        fmi2Instantiate(
            name.as_ptr(),
            interface,
            guid.as_ptr(),
            c"".as_ptr(),
            &callbacks,
            fmi2False,
            fmi2False,
        )
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: fmi2Component) {
    barrier((), || super::free_handle(c));
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: fmi2Component,
    loggingOn: fmi2Boolean,
    nCategories: usize,
    categories: *const fmi2String,
) -> fmi2Status {
    const F: &str = "fmi2SetDebugLogging";
    call(c, F, Op::Any, |inst| {
        let Some(cats) = slice(categories, nCategories) else {
            return null_array(inst, F);
        };
        let mut names = Vec::new();
        for &p in cats {
            match text(p) {
                Some(s) => names.push(s),
                None => return inst.fail(Status::Error, &format!("{F}: NULL category name")),
            }
        }
        let r = inst.log.set_debug_logging(loggingOn != fmi2False, &names);
        done(inst, F, r)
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
    const F: &str = "fmi2SetupExperiment";
    call(c, F, Op::SetupExperiment, |inst| {
        let tol = (toleranceDefined != fmi2False).then_some(tolerance);
        let stop = (stopTimeDefined != fmi2False).then_some(stopTime);
        match inst.component.setup(tol, startTime, stop) {
            Ok(taken) => {
                inst.last_successful_time = startTime;
                match taken {
                    Taken::Exactly => Status::Ok,
                    Taken::Clamped(note) => inst.fail(Status::Warning, &format!("{F}: {note}")),
                }
            }
            Err(e) => inst.fail(Status::Error, &format!("{F}: {e}")),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status {
    call(
        c,
        "fmi2EnterInitializationMode",
        Op::EnterInitialization,
        |inst| {
            inst.enter_initialization();
            Status::Ok
        },
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status {
    const F: &str = "fmi2ExitInitializationMode";
    call(c, F, Op::ExitInitialization, |inst| {
        let r = inst.exit_initialization();
        done(inst, F, r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: fmi2Component) -> fmi2Status {
    call(c, "fmi2Terminate", Op::Terminate, |inst| {
        inst.terminate();
        Status::Ok
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: fmi2Component) -> fmi2Status {
    call(c, "fmi2Reset", Op::Any, |inst| {
        inst.reset();
        Status::Ok
    })
}
