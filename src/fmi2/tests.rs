use super::*;
use crate::instance::log::Log;
use crate::instance::{Interface, Mode};

fn instance() -> fmi2Component {
    instance_for(Interface::CoSimulation)
}

fn instance_for(interface: Interface) -> fmi2Component {
    new_handle(Instance::new(0, interface, Log::new(None, false)))
}

/// The live instance behind a handle.
fn inner<'a>(c: fmi2Component) -> &'a mut Instance {
    unsafe { instance_of(c).as_mut() }.expect("a live instance")
}

#[test]
fn a_panic_becomes_fmi2error_and_the_error_state() {
    let p = instance();
    let s = call(p, "fmi2Test", Op::Any, |_| panic!("boom"));
    assert_eq!(s, fmi2Error);
    assert_eq!(inner(p).mode, Mode::Error);
    unsafe { common::fmi2FreeInstance(p) };
}

#[test]
fn calls_outside_their_states_are_refused() {
    let p = instance();
    let mut ran = false;
    let s = call(p, "fmi2DoStep", Op::DoStep, |_| {
        ran = true;
        Status::Ok
    });
    assert_eq!((s, ran), (fmi2Error, false));
    assert_eq!(
        call(std::ptr::null_mut(), "fmi2DoStep", Op::Any, |_| Status::Ok),
        fmi2Error
    );
    unsafe { common::fmi2FreeInstance(p) };
}

/// In the modes both interfaces share (initialisation, terminated, error)
/// only the interface tells a Model Exchange call from a Co-Simulation one:
/// the fuzzer reached a Co-Simulation instance's missing ME states through
/// fmi2GetContinuousStates in initialisation mode.
#[test]
fn calls_of_the_other_interface_are_refused() {
    let p = instance();
    inner(p).mode = Mode::InitializationMode;
    let mut ran = false;
    let s = call(
        p,
        "fmi2GetContinuousStates",
        Op::GetModelExchangeValues,
        |_| {
            ran = true;
            Status::Ok
        },
    );
    assert_eq!((s, ran), (fmi2Error, false));
    // The mode is kept: a refused call changes nothing.
    assert_eq!(inner(p).mode, Mode::InitializationMode);
    let me = instance_for(Interface::ModelExchange);
    inner(me).mode = Mode::InitializationMode;
    let s = call(
        me,
        "fmi2SetRealInputDerivatives",
        Op::SetInputDerivatives,
        |_| Status::Ok,
    );
    assert_eq!(s, fmi2Error);
    let s = call(
        me,
        "fmi2GetContinuousStates",
        Op::GetModelExchangeValues,
        |_| Status::Ok,
    );
    assert_eq!(s, fmi2OK);
    unsafe { common::fmi2FreeInstance(p) };
    unsafe { common::fmi2FreeInstance(me) };
}

/// A count no list of this interface has (an importer's garbage) is
/// refused with a reason, not allocated for: fmi2SetDebugLogging with a
/// one-element array and a count of 2^40 aborted the process on an
/// allocation of 26 TB, one of 2^64 - 1 panicked; the instance goes on.
#[test]
fn an_implausible_count_is_refused_and_the_instance_goes_on() {
    let p = instance();
    let names = [c"logAll".as_ptr()];
    for n in [1usize << 40, usize::MAX] {
        let s = unsafe { common::fmi2SetDebugLogging(p, fmi2True, n, names.as_ptr()) };
        assert_eq!(s, fmi2Error, "{n}");
        assert_eq!(inner(p).mode, Mode::Instantiated);
    }
    let s = unsafe { common::fmi2SetDebugLogging(p, fmi2True, 1, names.as_ptr()) };
    assert_eq!(s, fmi2OK);
    unsafe { common::fmi2FreeInstance(p) };
}

/// A call on a freed instance, a second fmi2FreeInstance among them, is
/// refused instead of reading freed memory (each crashed the process:
/// fmi2GetReal, fmi2DoStep and fmi2Terminate with SIGSEGV,
/// fmi2SetupExperiment and a second free in glibc's heap checks).
#[test]
fn calls_on_a_freed_instance_are_refused() {
    use crate::fmi2::exports::*;
    let p = instance();
    unsafe { fmi2FreeInstance(p) };
    let vr = [0u32];
    let mut out = [0.0];
    unsafe {
        assert_eq!(fmi2GetReal(p, vr.as_ptr(), 1, out.as_mut_ptr()), fmi2Error);
        assert_eq!(fmi2DoStep(p, 0.0, 1e-3, fmi2True), fmi2Error);
        assert_eq!(
            fmi2SetupExperiment(p, fmi2False, 0.0, 0.0, fmi2False, 0.0),
            fmi2Error
        );
        assert_eq!(fmi2Reset(p), fmi2Error);
        assert_eq!(fmi2Terminate(p), fmi2Error);
        fmi2FreeInstance(p);
    }
    assert!(instance_of(p).is_null());
    assert!(instance_of(std::ptr::null_mut()).is_null());
}

/// A freed handle is not handed out again at once: a stale one is still
/// refused after many instances came and went (the memory is reused only
/// after `REUSE_AFTER` later frees, so it stays bounded and is no leak).
#[test]
fn a_freed_handle_is_refused_while_others_come_and_go() {
    use crate::fmi2::exports::*;
    let p = instance();
    unsafe { fmi2FreeInstance(p) };
    for _ in 0..REUSE_AFTER / 2 {
        let q = instance();
        assert_ne!(q, p);
        unsafe { fmi2FreeInstance(q) };
    }
    assert!(instance_of(p).is_null());
    assert_eq!(unsafe { fmi2Reset(p) }, fmi2Error);
}

/// A list is set all or nothing, however long: fmi2SetBoolean converted
/// its list in pieces of 32 and stored each before checking the next, so a
/// bad 33rd value reference was refused with the first 32 already set.
#[test]
fn a_long_boolean_list_with_a_bad_entry_sets_nothing() {
    use crate::variables::transmission::vr;
    for n in [2, 33, 100] {
        let p = instance();
        inner(p).mode = Mode::InitializationMode;
        let mut vrs = vec![vr::PUMP1_ON; n];
        vrs[n - 1] = 999_999;
        let off = vec![fmi2False; n];
        let s = unsafe { values::fmi2SetBoolean(p, vrs.as_ptr(), n, off.as_ptr()) };
        assert_eq!(s, fmi2Error, "{n} values");
        let mut on = fmi2False;
        let s = unsafe { values::fmi2GetBoolean(p, &vr::PUMP1_ON, 1, &mut on) };
        assert_eq!((s, on), (fmi2OK, fmi2True), "{n} values: pump 1 switched");
        // And the same list without the bad entry is taken.
        vrs[n - 1] = vr::PUMP1_ON;
        let s = unsafe { values::fmi2SetBoolean(p, vrs.as_ptr(), n, off.as_ptr()) };
        assert_eq!(s, fmi2OK);
        let s = unsafe { values::fmi2GetBoolean(p, &vr::PUMP1_ON, 1, &mut on) };
        assert_eq!((s, on), (fmi2OK, fmi2False));
        unsafe { common::fmi2FreeInstance(p) };
    }
}

/// A call of the other interface is refused as such, whatever the mode:
/// fmi2DoStep on a Model Exchange instance in event mode said "not allowed
/// in state EventMode", as if another state would allow it.
#[test]
fn a_call_of_the_other_interface_is_refused_for_its_interface_not_its_state() {
    use std::sync::{Arc, Mutex};
    let said = Arc::new(Mutex::new(String::new()));
    let sink = said.clone();
    let log = Log::new(
        Some(Box::new(move |_, _, m: &str| {
            *sink.lock().unwrap() = m.to_owned()
        })),
        true,
    );
    let me = new_handle(Instance::new(0, Interface::ModelExchange, log));
    inner(me).mode = Mode::EventMode;
    let s = call(me, "fmi2DoStep", Op::DoStep, |_| Status::Ok);
    assert_eq!(s, fmi2Error);
    let m = said.lock().unwrap().clone();
    assert!(
        m.contains("fmi2DoStep is for CoSimulation instances"),
        "{m}"
    );
    unsafe { common::fmi2FreeInstance(me) };
}
