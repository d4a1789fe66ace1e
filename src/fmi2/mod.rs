//! The FMI 2.0 adapters: thin C functions over the version-neutral
//! instance core (`crate::instance`). Only this module knows FMI 2.0's
//! types; each file holds one part of the standard's interface:
//! `common` the life cycle, `values` get and set, `cs` Co-Simulation,
//! `me` Model Exchange, `state` the FMU state.

#![allow(
    non_snake_case,
    non_upper_case_globals,
    clippy::missing_safety_doc,
    clippy::not_unsafe_ptr_arg_deref
)]

pub mod common;
pub mod cs;
pub mod me;
pub mod state;
pub mod types;
pub mod values;

/// Every exported function, for tests, examples and fuzz targets that
/// call the very functions an importer calls.
pub mod exports {
    pub use super::common::*;
    pub use super::cs::*;
    pub use super::me::*;
    pub use super::state::*;
    pub use super::values::*;
}

use crate::instance::{self, Op, Status};
use crate::simulation::Component;
use std::ffi::{CStr, CString};
use types::*;

pub(crate) type Instance = instance::Instance<Component>;

/// What fmi2Instantiate hands out as the fmi2Component. fmi2FreeInstance
/// frees the instance but keeps this handle, marked freed: a call on a
/// freed instance (an importer's use after free, or a second
/// fmi2FreeInstance) then finds the mark and is refused with fmi2Error,
/// where reading the freed instance would crash. A freed handle is reused
/// only after `REUSE_AFTER` later frees, so that the memory stays bounded
/// and reachable (no leak), and a stale handle is caught for as long as
/// that; the mark also turns away most pointers that are no handle at all,
/// except in fmi2DoStep's fast path, which reads the instance pointer
/// without it (a freed handle's is NULL; a pointer that is no handle is
/// the importer's undefined behaviour, and may crash it there).
#[repr(C)]
pub(crate) struct Handle {
    /// NULL once freed.
    instance: *mut Instance,
    mark: u64,
}

const LIVE: u64 = 0x4448_5469_6e73_7431;
const FREED: u64 = 0x4448_5466_7265_6564;

/// Freed handles, oldest first (as addresses: a raw pointer is not Send).
/// The one process-wide state of the crate, and no model state: an
/// allocator of 16-byte handles, touched only by fmi2Instantiate and
/// fmi2FreeInstance, through which instances cannot affect each other.
static FREED_HANDLES: std::sync::Mutex<std::collections::VecDeque<usize>> =
    std::sync::Mutex::new(std::collections::VecDeque::new());
const REUSE_AFTER: usize = 64;

fn freed_handles() -> std::sync::MutexGuard<'static, std::collections::VecDeque<usize>> {
    // A panic while it was held cannot leave the queue inconsistent.
    FREED_HANDLES.lock().unwrap_or_else(|e| e.into_inner())
}

/// Run by the loader when the library is unloaded (dlclose) or the
/// process exits: a Rust static is never dropped, so without it an
/// importer that unloads the library with its last instance (fmpy's
/// freeInstance does) would lose the queue and its handles each time. Only freed
/// instances' handles are in it, which no legal call uses any more; after
/// an unload no call could reach them anyway.
#[cfg(target_os = "linux")]
#[used]
#[link_section = ".fini_array"]
static RELEASE_FREED_HANDLES: extern "C" fn() = release_freed_handles;

#[cfg(target_os = "linux")]
extern "C" fn release_freed_handles() {
    let queue = std::mem::take(&mut *freed_handles());
    for a in queue {
        // SAFETY: every address in the queue came from Box::into_raw in
        // new_handle, and taking it out of the queue makes it ours alone.
        drop(unsafe { Box::from_raw(a as *mut Handle) });
    }
}

pub(crate) fn new_handle(inst: Instance) -> fmi2Component {
    let instance = Box::into_raw(Box::new(inst));
    let old = {
        let mut q = freed_handles();
        if q.len() > REUSE_AFTER {
            q.pop_front()
        } else {
            None
        }
    };
    let h = match old {
        Some(a) => a as *mut Handle,
        None => Box::into_raw(Box::new(Handle {
            instance: std::ptr::null_mut(),
            mark: FREED,
        })),
    };
    // SAFETY: a new handle, or a freed one that nothing else holds now.
    unsafe {
        (*h).instance = instance;
        (*h).mark = LIVE;
    }
    h as fmi2Component
}

/// The live instance behind `c`; NULL for NULL, a freed instance or a
/// pointer that is no handle.
#[inline(always)]
pub(crate) fn instance_of(c: fmi2Component) -> *mut Instance {
    // SAFETY: a non-NULL c is a handle from new_handle (the importer's
    // obligation under the standard), and handles are freed only when the
    // library is unloaded, after which no call can reach them.
    match unsafe { (c as *const Handle).as_ref() } {
        Some(h) if h.mark == LIVE => h.instance,
        _ => std::ptr::null_mut(),
    }
}

/// `instance_of` without the mark, for doStep's fast path (a few
/// instructions a doStep, a percent of a start-up): a freed handle's
/// instance is NULL all the same.
#[inline(always)]
pub(crate) fn instance_of_handle(c: fmi2Component) -> *mut Instance {
    // SAFETY: as in `instance_of`.
    match unsafe { (c as *const Handle).as_ref() } {
        Some(h) => h.instance,
        None => std::ptr::null_mut(),
    }
}

/// Frees the instance behind `c`, if it is live, and marks the handle
/// freed; the handle itself waits for reuse.
pub(crate) unsafe fn free_handle(c: fmi2Component) {
    if let Some(h) = (c as *mut Handle).as_mut() {
        if h.mark == LIVE {
            h.mark = FREED;
            let inst = std::mem::replace(&mut h.instance, std::ptr::null_mut());
            drop(Box::from_raw(inst));
            freed_handles().push_back(c as usize);
        }
    }
}

pub(crate) fn status(s: Status) -> fmi2Status {
    match s {
        Status::Ok => fmi2OK,
        Status::Warning => fmi2Warning,
        Status::Discard => fmi2Discard,
        Status::Error => fmi2Error,
        Status::Fatal => fmi2Fatal,
    }
}

/// The core's panic barrier and lifecycle check around one call.
pub(crate) fn call(
    c: fmi2Component,
    function: &str,
    op: Op,
    f: impl FnOnce(&mut Instance) -> Status,
) -> fmi2Status {
    status(instance::guarded(instance_of(c), function, op, f))
}

/// No list of this interface comes near this many bytes (a model has a
/// few hundred variables, a serialized state a few kilobytes): a count
/// beyond it is an importer's garbage, refused rather than allocated for
/// or read (a slice longer than isize::MAX bytes is not even valid Rust).
const MAX_LIST_BYTES: usize = 1 << 28;

fn plausible<T>(n: usize) -> bool {
    n.checked_mul(std::mem::size_of::<T>().max(1))
        .is_some_and(|bytes| bytes <= MAX_LIST_BYTES)
}

pub(crate) unsafe fn slice<'a, T>(p: *const T, n: usize) -> Option<&'a [T]> {
    if n == 0 {
        Some(&[])
    } else if p.is_null() || !plausible::<T>(n) {
        None
    } else {
        Some(std::slice::from_raw_parts(p, n))
    }
}

pub(crate) unsafe fn slice_mut<'a, T>(p: *mut T, n: usize) -> Option<&'a mut [T]> {
    if n == 0 {
        Some(&mut [])
    } else if p.is_null() || !plausible::<T>(n) {
        None
    } else {
        Some(std::slice::from_raw_parts_mut(p, n))
    }
}

pub(crate) unsafe fn text(p: fmi2String) -> Option<String> {
    if p.is_null() {
        None
    } else {
        Some(CStr::from_ptr(p).to_string_lossy().into_owned())
    }
}

pub(crate) fn null_array(inst: &Instance, function: &str) -> Status {
    inst.fail(
        Status::Error,
        &format!("{function}: NULL array with a non-zero count, or a count no list has"),
    )
}

/// A call whose pointer for its one answer is NULL, named by argument.
pub(crate) fn null_pointer(inst: &Instance, function: &str, argument: &str) -> Status {
    inst.fail(
        Status::Error,
        &format!("{function}: {argument} is NULL; nothing done"),
    )
}

/// A list set or checked: OK, a warning for each clamped value, or the
/// error.
pub(crate) fn noted(inst: &Instance, function: &str, r: Result<Vec<String>, String>) -> Status {
    match r {
        Ok(notes) if notes.is_empty() => Status::Ok,
        Ok(notes) => {
            for n in &notes {
                inst.log.log(
                    Status::Warning,
                    "logStatusWarning",
                    &format!("{function}: {n}"),
                );
            }
            Status::Warning
        }
        Err(e) => inst.fail(Status::Error, &format!("{function}: {e}")),
    }
}

/// A call that is done or refused with a reason.
pub(crate) fn done(inst: &Instance, function: &str, r: Result<(), String>) -> Status {
    match r {
        Ok(()) => Status::Ok,
        Err(e) => inst.fail(Status::Error, &format!("{function}: {e}")),
    }
}

/// Messages reach the importer's logger through a "%s" format, so that a
/// '%' in them is text.
pub(crate) fn log_to(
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

/// The core's log sink: the importer's callback, with the instance's name.
pub(crate) fn sink(callbacks: &fmi2CallbackFunctions, name: CString) -> instance::log::Sink {
    let (logger, env) = (callbacks.logger, callbacks.componentEnvironment);
    Box::new(move |s, category, message| log_to(logger, env, &name, status(s), category, message))
}

#[cfg(test)]
mod tests;
