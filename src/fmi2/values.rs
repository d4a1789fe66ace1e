//! Get and set by value reference, and the directional derivatives.

use super::types::*;
use super::{call, done, noted, null_array, slice, slice_mut, Instance};
use crate::instance::values::{self as v};
use crate::instance::{Component as _, Op, Status};

/// Every get: the lists checked, then read through the core.
unsafe fn get<T: Copy + Default, U>(
    c: fmi2Component,
    function: &str,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut U,
    read: impl Fn(&mut Instance, &[u32], &mut [T]) -> Result<(), String>,
    convert: impl Fn(T) -> U,
) -> fmi2Status {
    call(c, function, Op::GetValues, |inst| {
        let (Some(vrs), Some(out)) = (slice(vr, nvr), slice_mut(value, nvr)) else {
            return null_array(inst, function);
        };
        // Read into a buffer of the core's type, at most a few at once on
        // the stack, so that no call allocates.
        let mut buf = [T::default(); 32];
        for (vrs, out) in vrs.chunks(buf.len()).zip(out.chunks_mut(buf.len())) {
            if let Err(e) = read(inst, vrs, &mut buf[..vrs.len()]) {
                return inst.fail(Status::Error, &format!("{function}: {e}"));
            }
            for (o, &b) in out.iter_mut().zip(&buf) {
                *o = convert(b);
            }
        }
        Status::Ok
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Real,
) -> fmi2Status {
    const F: &str = "fmi2GetReal";
    call(c, F, Op::GetValues, |inst| {
        let (Some(vrs), Some(out)) = (slice(vr, nvr), slice_mut(value, nvr)) else {
            return null_array(inst, F);
        };
        match v::get_reals(&mut inst.component, vrs, out) {
            Ok(()) if out.iter().all(|v| v.is_finite()) => Status::Ok,
            Ok(()) => {
                // Name the first: an output can overflow where every state
                // is finite (a stored energy under an extreme parameter).
                let (vr, x) = vrs
                    .iter()
                    .zip(out.iter())
                    .find(|(_, x)| !x.is_finite())
                    .map_or((0, f64::NAN), |(&vr, &x)| (vr, x));
                let name = crate::variables::name_of(vr);
                inst.fail(
                    Status::Error,
                    &format!("{F}: {name} (value reference {vr}) is {x}, not finite"),
                )
            }
            Err(e) => inst.fail(Status::Error, &format!("{F}: {e}")),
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
    get(
        c,
        "fmi2GetBoolean",
        vr,
        nvr,
        value,
        |inst, vrs, out| v::get_booleans(&mut inst.component, vrs, out),
        |b| if b { fmi2True } else { fmi2False },
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Integer,
) -> fmi2Status {
    get(
        c,
        "fmi2GetInteger",
        vr,
        nvr,
        value,
        |inst, vrs, out| v::get_integers(&mut inst.component, vrs, out),
        |i| i,
    )
}

/// No variable is a String: a list that names one is refused.
unsafe fn no_strings(
    c: fmi2Component,
    function: &str,
    op: Op,
    vr: *const fmi2ValueReference,
    nvr: usize,
    values_present: bool,
) -> fmi2Status {
    call(c, function, op, |inst| {
        let Some(vrs) = slice(vr, nvr) else {
            return null_array(inst, function);
        };
        if !values_present && nvr > 0 {
            return null_array(inst, function);
        }
        match vrs.first() {
            None => Status::Ok,
            Some(r) => inst.fail(
                Status::Error,
                &format!("{function}: no String variable has value reference {r}"),
            ),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetString(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2String,
) -> fmi2Status {
    no_strings(c, "fmi2GetString", Op::GetValues, vr, nvr, !value.is_null())
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetString(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2String,
) -> fmi2Status {
    no_strings(c, "fmi2SetString", Op::SetValues, vr, nvr, !value.is_null())
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Real,
) -> fmi2Status {
    const F: &str = "fmi2SetReal";
    call(c, F, Op::SetValues, |inst| {
        let (Some(vrs), Some(vals)) = (slice(vr, nvr), slice(value, nvr)) else {
            return null_array(inst, F);
        };
        let r = v::set_reals(&mut inst.component, vrs, vals);
        noted(inst, F, r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetBoolean(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Boolean,
) -> fmi2Status {
    const F: &str = "fmi2SetBoolean";
    call(c, F, Op::SetValues, |inst| {
        let (Some(vrs), Some(vals)) = (slice(vr, nvr), slice(value, nvr)) else {
            return null_array(inst, F);
        };
        // Model Exchange: discrete inputs set in continuous-time mode (fmpy
        // sets every input at every root-function call) are held and take
        // effect at the next event iteration; in event mode, at once.
        let r = v::set_booleans_as(&mut inst.component, vrs, vals, |x| x != fmi2False);
        if r.is_ok() {
            inst.discrete_inputs_set();
        }
        noted(inst, F, r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Integer,
) -> fmi2Status {
    const F: &str = "fmi2SetInteger";
    call(c, F, Op::SetDiscreteValues, |inst| {
        let (Some(vrs), Some(vals)) = (slice(vr, nvr), slice(value, nvr)) else {
            return null_array(inst, F);
        };
        let r = v::set_integers(&mut inst.component, vrs, vals);
        if r.is_ok() {
            inst.discrete_inputs_set();
        }
        noted(inst, F, r)
    })
}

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
    const F: &str = "fmi2GetDirectionalDerivative";
    call(c, F, Op::DirectionalDerivative, |inst| {
        let (Some(u), Some(k), Some(seed), Some(out)) = (
            slice(vUnknown_ref, nUnknown),
            slice(vKnown_ref, nKnown),
            slice(dvKnown, nKnown),
            slice_mut(dvUnknown, nUnknown),
        ) else {
            return null_array(inst, F);
        };
        let name = crate::variables::name_of;
        if let Some(i) = seed.iter().position(|s| !s.is_finite()) {
            return inst.fail(
                Status::Error,
                &format!(
                    "{F}: the seed of {} is {:?}, not finite",
                    name(k[i]),
                    seed[i]
                ),
            );
        }
        match inst.component.directional_derivative(u, k, seed, out) {
            Ok(()) => match out.iter().position(|v| !v.is_finite()) {
                None => Status::Ok,
                Some(i) => inst.fail(
                    Status::Error,
                    &format!(
                        "{F}: the derivative of {} is {:?}, not finite",
                        name(u[i]),
                        out[i]
                    ),
                ),
            },
            r => done(inst, F, r),
        }
    })
}
