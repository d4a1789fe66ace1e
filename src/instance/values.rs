//! Get and set by value reference: the variable table says what each
//! reference is; this checks every call against it (type, causality,
//! finiteness, declared range, parameters fixed after initialisation) and
//! hands the component only values it may take. A list is taken all or
//! nothing: every value is checked before any is stored.

use crate::variables::{variable, variable_in, Causality, Slots, VarType, Variable, MODELS};

/// How a value that was set was taken.
#[derive(Debug, Clone, PartialEq)]
pub enum Taken {
    Exactly,
    /// Brought into the declared range; the text says how.
    Clamped(String),
}

/// What a get call may evaluate once for all the values it reads (the
/// outputs of the communication time, say).
pub trait Scratch: Default {}

impl Scratch for () {}

/// What a component stores and reads, variable by variable. The core
/// calls it only with variables of its model and of the right type, and
/// `write_*` only with checked values for parameters and inputs.
pub trait Values {
    type Scratch: Scratch;
    fn model_index(&self) -> usize;
    fn initialized(&self) -> bool;
    fn read_real(&mut self, v: &Variable, s: &mut Self::Scratch) -> Option<f64>;
    fn read_integer(&mut self, v: &Variable, s: &mut Self::Scratch) -> Option<i32>;
    fn read_boolean(&mut self, v: &Variable, s: &mut Self::Scratch) -> Option<bool>;
    fn write_real(&mut self, v: &Variable, x: f64);
    fn write_integer(&mut self, v: &Variable, x: i32);
    fn write_boolean(&mut self, v: &Variable, x: bool);
}

/// The variable behind `vr` in model `model`, or the reason there is none.
pub fn lookup(model: usize, vr: u32) -> Result<&'static Variable, String> {
    variable_in(model, vr).ok_or_else(|| match variable(vr) {
        Some(v) => format!(
            "value reference {vr} ({}) is not a variable of {}",
            v.name, MODELS[model].identifier
        ),
        None => format!("unknown value reference {vr}"),
    })
}

/// The variable behind `vr`, if it is one of type `ty`.
pub fn typed(model: usize, vr: u32, ty: VarType) -> Result<&'static Variable, String> {
    let v = lookup(model, vr)?;
    if v.var_type != ty {
        let article = if ty == VarType::Integer { "an" } else { "a" };
        return Err(format!(
            "{} (value reference {vr}) is not {article} {ty:?}",
            v.name
        ));
    }
    Ok(v)
}

/// A variable the importer may set now: not calculated, and not a
/// parameter once initialised (all are fixed).
fn settable(v: &Variable, initialized: bool) -> Result<(), String> {
    match v.causality {
        Causality::Output | Causality::Local => Err(format!(
            "{} is calculated by the FMU and cannot be set",
            v.name
        )),
        Causality::Parameter if initialized => Err(format!(
            "{} is a fixed parameter and cannot change after initialisation",
            v.name
        )),
        _ => Ok(()),
    }
}

/// Whether x lies in v's declared range (finite, within its bounds, above
/// its minimum where it must be positive).
pub fn in_declared_range(v: &Variable, x: f64) -> bool {
    x.is_finite() && x >= v.min && x <= v.max && !(v.positive && x <= v.min)
}

/// A Real or Integer variable's value in `slots`, as a Real (None where
/// it has no slot there).
pub fn value_in(slots: &dyn Slots, v: &Variable) -> Option<f64> {
    match v.var_type {
        VarType::Real => slots.real(v.vr),
        VarType::Integer => slots.integer(v.vr).map(f64::from),
        VarType::Boolean => None,
    }
}

/// Every value a state from outside (a deserialized FMU state) holds for
/// the parameters and inputs among `vars` lies in its variable's declared
/// range: `held(v)` gives up to two values held for v, each with what
/// holds it (None where nothing does). Returns the first that does not.
pub fn check_held_values<'a>(
    vars: impl Iterator<Item = &'a Variable>,
    held: impl Fn(&Variable) -> [(Option<f64>, &'static str); 2],
) -> Result<(), String> {
    for v in vars.filter(|v| matches!(v.causality, Causality::Parameter | Causality::Input)) {
        for (value, what) in held(v) {
            let Some(x) = value else { continue };
            if !in_declared_range(v, x) {
                let x = match v.var_type {
                    VarType::Integer => format!("{}", x as i64),
                    _ => format!("{x:?}"),
                };
                return Err(format!(
                    "{what} {} = {x} is out of its declared range",
                    v.name
                ));
            }
        }
    }
    Ok(())
}

/// A value for a log message: the shortest form that reads back exactly
/// (1e300, not 301 digits), with its unit unless it has none.
fn with_unit(x: f64, unit: &str) -> String {
    if unit.is_empty() || unit == "1" {
        format!("{x:?}")
    } else {
        format!("{x:?} {unit}")
    }
}

/// Checks a Real against the table. Parameters out of their declared range
/// are refused (no physical meaning); inputs are clamped with a note, as a
/// master's extrapolated signal may overshoot a bound.
pub fn check_real(v: &Variable, value: f64, initialized: bool) -> Result<(f64, Taken), String> {
    if !value.is_finite() {
        return Err(format!(
            "{} = {value:?} is not a finite number; value kept",
            v.name
        ));
    }
    settable(v, initialized)?;
    if in_declared_range(v, value) {
        return Ok((value, Taken::Exactly));
    }
    if v.causality == Causality::Input {
        let c = value.clamp(v.min, v.max);
        return Ok((
            c,
            Taken::Clamped(format!(
                "{} = {} is outside [{:?}, {:?}]; clamped to {c:?}",
                v.name,
                with_unit(value, v.unit),
                v.min,
                v.max
            )),
        ));
    }
    let bound = if v.positive {
        format!("> {:?}", v.min)
    } else {
        format!(">= {:?}", v.min)
    };
    Err(format!(
        "{} = {} is out of range (must be {bound}{}); value kept",
        v.name,
        with_unit(value, v.unit),
        if v.max.is_finite() {
            format!(" and <= {:?}", v.max)
        } else {
            String::new()
        }
    ))
}

pub fn check_integer(v: &Variable, value: i32, initialized: bool) -> Result<(i32, Taken), String> {
    settable(v, initialized)?;
    let x = value as f64;
    if x < v.min || x > v.max {
        return Err(format!(
            "{} = {value} is out of range [{}, {}]; value kept",
            v.name, v.min, v.max
        ));
    }
    Ok((value, Taken::Exactly))
}

pub fn check_boolean(
    v: &Variable,
    value: bool,
    initialized: bool,
) -> Result<(bool, Taken), String> {
    settable(v, initialized)?;
    Ok((value, Taken::Exactly))
}

/// The reason a reference cannot be read as type `ty`.
#[cold]
#[inline(never)]
fn not_readable(model: usize, vr: u32, ty: VarType) -> String {
    match typed(model, vr, ty) {
        Err(e) => e,
        Ok(v) => format!("{} has no {ty:?} value", v.name),
    }
}

macro_rules! getter {
    ($name:ident, $read:ident, $ty:ty, $vt:expr) => {
        /// Values for a list of references, or the reason none is given.
        /// (A master reads its outputs at every communication point, so
        /// the loop is kept lean: the reasons are found out of line.)
        pub fn $name<C: Values>(c: &mut C, vrs: &[u32], out: &mut [$ty]) -> Result<(), String> {
            let model = c.model_index();
            let mut scratch = C::Scratch::default();
            for (slot, &vr) in out.iter_mut().zip(vrs) {
                let value = match variable_in(model, vr) {
                    Some(v) if v.var_type == $vt => c.$read(v, &mut scratch),
                    _ => None,
                };
                match value {
                    Some(x) => *slot = x,
                    None => return Err(not_readable(model, vr, $vt)),
                }
            }
            Ok(())
        }
    };
}

getter!(get_reals, read_real, f64, VarType::Real);
getter!(get_integers, read_integer, i32, VarType::Integer);
getter!(get_booleans, read_boolean, bool, VarType::Boolean);

/// Sets a list all or nothing; returns the clamping notes.
fn set_all<C: Values, S: Copy, T: Copy>(
    c: &mut C,
    vrs: &[u32],
    values: &[S],
    ty: VarType,
    convert: impl Fn(S) -> T,
    check: impl Fn(&Variable, T, bool) -> Result<(T, Taken), String>,
    write: impl Fn(&mut C, &Variable, T),
) -> Result<Vec<String>, String> {
    let (model, initialized) = (c.model_index(), c.initialized());
    // Two passes over the whole list, checking everything before storing
    // anything; no allocation unless a value is clamped (the note). The
    // values are converted as they are read, so that an adapter need not
    // convert its list piecewise (a piece stored before a later one fails).
    let mut notes = Vec::new();
    for (&vr, &value) in vrs.iter().zip(values) {
        let v = typed(model, vr, ty)?;
        if let (_, Taken::Clamped(n)) = check(v, convert(value), initialized)? {
            notes.push(n);
        }
    }
    for (&vr, &value) in vrs.iter().zip(values) {
        if let Ok(v) = typed(model, vr, ty) {
            if let Ok((x, _)) = check(v, convert(value), initialized) {
                write(c, v, x);
            }
        }
    }
    Ok(notes)
}

pub fn set_reals<C: Values>(c: &mut C, vrs: &[u32], values: &[f64]) -> Result<Vec<String>, String> {
    set_all(
        c,
        vrs,
        values,
        VarType::Real,
        |x| x,
        check_real,
        C::write_real,
    )
}

pub fn set_integers<C: Values>(
    c: &mut C,
    vrs: &[u32],
    values: &[i32],
) -> Result<Vec<String>, String> {
    set_all(
        c,
        vrs,
        values,
        VarType::Integer,
        |x| x,
        check_integer,
        C::write_integer,
    )
}

pub fn set_booleans<C: Values>(
    c: &mut C,
    vrs: &[u32],
    values: &[bool],
) -> Result<Vec<String>, String> {
    set_booleans_as(c, vrs, values, |b| b)
}

/// As [`set_booleans`], from an interface's own representation of a
/// Boolean (FMI 2.0's is an integer), with `is_true` saying which it is.
pub fn set_booleans_as<C: Values, S: Copy>(
    c: &mut C,
    vrs: &[u32],
    values: &[S],
    is_true: impl Fn(S) -> bool,
) -> Result<Vec<String>, String> {
    set_all(
        c,
        vrs,
        values,
        VarType::Boolean,
        is_true,
        check_boolean,
        C::write_boolean,
    )
}
