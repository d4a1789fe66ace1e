//! The FMU state: get, set, free, and the serialized form.

use super::types::*;
use super::{call, null_array, null_pointer, slice, slice_mut};
use crate::instance::snapshot;
use crate::instance::values::Values as _;
use crate::instance::{Component as _, Op, Snapshot, Status};
use crate::simulation::Component;

type State = Snapshot<Component>;

#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status {
    call(c, "fmi2GetFMUstate", Op::Any, |inst| {
        if s.is_null() {
            return inst.fail(Status::Error, "fmi2GetFMUstate: NULL FMUstate pointer");
        }
        let mut slot = *s as *mut State;
        let snap = inst.snapshot();
        inst.states().keep(&mut slot, snap);
        *s = slot as fmi2FMUstate;
        Status::Ok
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: fmi2Component, s: fmi2FMUstate) -> fmi2Status {
    call(c, "fmi2SetFMUstate", Op::Any, |inst| {
        match inst.state(s as *mut State) {
            Some(snap) if snap.component.interface() != inst.component.interface() => inst.fail(
                Status::Error,
                "fmi2SetFMUstate: the state belongs to an instance of the other interface (Model Exchange / Co-Simulation); state unchanged",
            ),
            Some(snap) => {
                let snap = snap.clone();
                inst.restore(&snap);
                Status::Ok
            }
            None => inst.fail(
                Status::Error,
                "fmi2SetFMUstate: not an FMU state of this instance (NULL, freed, or from another instance); state unchanged",
            ),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status {
    call(c, "fmi2FreeFMUstate", Op::Any, |inst| {
        if s.is_null() || (*s).is_null() {
            return Status::Ok; // nothing to free, as for free(NULL)
        }
        if inst.states().free(*s as *mut State) {
            *s = std::ptr::null_mut();
            Status::Ok
        } else {
            inst.fail(
                Status::Error,
                "fmi2FreeFMUstate: not an FMU state of this instance",
            )
        }
    })
}

/// The serialized form of one of this instance's states.
fn serialized(inst: &super::Instance, s: fmi2FMUstate, function: &str) -> Result<Vec<u8>, Status> {
    let Some(snap) = inst.state(s as *mut State) else {
        return Err(inst.fail(
            Status::Error,
            &format!("{function}: not an FMU state of this instance"),
        ));
    };
    snapshot::serialize(snap).map_err(|e| inst.fail(Status::Error, &format!("{function}: {e}")))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: fmi2Component,
    s: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    const F: &str = "fmi2SerializedFMUstateSize";
    call(c, F, Op::Any, |inst| {
        if size.is_null() {
            return null_pointer(inst, F, "size");
        }
        match serialized(inst, s, F) {
            Ok(bytes) => {
                *size = bytes.len();
                Status::Ok
            }
            Err(status) => status,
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
    const F: &str = "fmi2SerializeFMUstate";
    call(c, F, Op::Any, |inst| {
        let bytes = match serialized(inst, s, F) {
            Ok(b) => b,
            Err(status) => return status,
        };
        if size < bytes.len() {
            return inst.fail(
                Status::Error,
                &format!("{F}: buffer of {size} bytes, {} needed", bytes.len()),
            );
        }
        let Some(out) = slice_mut(buffer as *mut u8, bytes.len()) else {
            return null_array(inst, F);
        };
        out.copy_from_slice(&bytes);
        Status::Ok
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: fmi2Component,
    buffer: *const fmi2Byte,
    size: usize,
    s: *mut fmi2FMUstate,
) -> fmi2Status {
    const F: &str = "fmi2DeSerializeFMUstate";
    call(c, F, Op::Any, |inst| {
        if s.is_null() {
            return inst.fail(Status::Error, &format!("{F}: NULL FMUstate pointer"));
        }
        let Some(bytes) = slice(buffer as *const u8, size) else {
            return null_array(inst, F);
        };
        match snapshot::deserialize::<Component>(bytes, inst.component.model_index()) {
            Ok(snap) => {
                let mut slot = *s as *mut State;
                inst.states().keep(&mut slot, snap);
                *s = slot as fmi2FMUstate;
                Status::Ok
            }
            Err(e) => inst.fail(
                Status::Error,
                &format!("{F}: refused ({e}); no FMU state was changed"),
            ),
        }
    })
}
