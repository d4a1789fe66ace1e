use super::*;
use crate::instance::log::Log;
use crate::instance::{Interface, Mode};

fn instance() -> *mut Instance {
    instance_for(Interface::CoSimulation)
}

fn instance_for(interface: Interface) -> *mut Instance {
    Box::into_raw(Box::new(Instance::new(0, interface, Log::new(None, false))))
}

#[test]
fn a_panic_becomes_fmi2error_and_the_error_state() {
    let p = instance();
    let s = call(p as fmi2Component, "fmi2Test", Op::Any, |_| panic!("boom"));
    assert_eq!(s, fmi2Error);
    let inst = unsafe { Box::from_raw(p) };
    assert_eq!(inst.mode, Mode::Error);
}

#[test]
fn calls_outside_their_states_are_refused() {
    let p = instance();
    let mut ran = false;
    let s = call(p as fmi2Component, "fmi2DoStep", Op::DoStep, |_| {
        ran = true;
        Status::Ok
    });
    assert_eq!((s, ran), (fmi2Error, false));
    assert_eq!(
        call(std::ptr::null_mut(), "fmi2DoStep", Op::Any, |_| Status::Ok),
        fmi2Error
    );
    drop(unsafe { Box::from_raw(p) });
}

/// In the modes both interfaces share (initialisation, terminated, error)
/// only the interface tells a Model Exchange call from a Co-Simulation one:
/// the fuzzer reached a Co-Simulation instance's missing ME states through
/// fmi2GetContinuousStates in initialisation mode.
#[test]
fn calls_of_the_other_interface_are_refused() {
    let p = instance();
    unsafe { (*p).mode = Mode::InitializationMode };
    let mut ran = false;
    let s = call(
        p as fmi2Component,
        "fmi2GetContinuousStates",
        Op::GetModelExchangeValues,
        |_| {
            ran = true;
            Status::Ok
        },
    );
    assert_eq!((s, ran), (fmi2Error, false));
    // The mode is kept: a refused call changes nothing.
    assert_eq!(unsafe { (*p).mode }, Mode::InitializationMode);
    let me = instance_for(Interface::ModelExchange);
    unsafe { (*me).mode = Mode::InitializationMode };
    let s = call(
        me as fmi2Component,
        "fmi2SetRealInputDerivatives",
        Op::SetInputDerivatives,
        |_| Status::Ok,
    );
    assert_eq!(s, fmi2Error);
    let s = call(
        me as fmi2Component,
        "fmi2GetContinuousStates",
        Op::GetModelExchangeValues,
        |_| Status::Ok,
    );
    assert_eq!(s, fmi2OK);
    drop(unsafe { Box::from_raw(p) });
    drop(unsafe { Box::from_raw(me) });
}

/// A count no list of this interface has (an importer's garbage) is
/// refused with a reason, not allocated for: fmi2SetDebugLogging with a
/// one-element array and a count of 2^40 aborted the process on an
/// allocation of 26 TB, one of 2^64 - 1 panicked; the instance goes on.
#[test]
fn an_implausible_count_is_refused_and_the_instance_goes_on() {
    let p = instance() as fmi2Component;
    let names = [c"logAll".as_ptr()];
    for n in [1usize << 40, usize::MAX] {
        let s = unsafe { common::fmi2SetDebugLogging(p, fmi2True, n, names.as_ptr()) };
        assert_eq!(s, fmi2Error, "{n}");
        assert_eq!(unsafe { (*(p as *mut Instance)).mode }, Mode::Instantiated);
    }
    let s = unsafe { common::fmi2SetDebugLogging(p, fmi2True, 1, names.as_ptr()) };
    assert_eq!(s, fmi2OK);
    unsafe { common::fmi2FreeInstance(p) };
}
