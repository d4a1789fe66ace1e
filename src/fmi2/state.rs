//! FMU states: snapshots of an instance, kept by the instance that made
//! them, and their serialized form.
//!
//! The serialized form is `MAGIC`, the format version (u32 LE), the model's GUID
//! (u32 LE length and bytes), the payload length (u64 LE), the payload
//! (postcard of `Snapshot`) and an FNV-1a 64 checksum (u64 LE) of all that
//! precedes it. A blob is refused, with the reason, if any part is off, and
//! its decoded fields are then checked one by one.

use super::State;
use crate::simulation::Simulation;
use crate::variables::MODELS;
use serde::{Deserialize, Serialize};

pub const MAGIC: &[u8; 8] = b"DHTSTATE";
/// Bump whenever `Snapshot` (or anything in it) changes shape.
pub const FORMAT_VERSION: u32 = 2;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    pub sim: Simulation,
    pub state: State,
    pub last_successful_time: f64,
}

fn fnv1a_64(data: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for &b in data {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

pub fn serialize(s: &Snapshot) -> Result<Vec<u8>, String> {
    let payload =
        postcard::to_allocvec(s).map_err(|e| format!("cannot encode the FMU state: {e}"))?;
    let guid = MODELS
        .get(s.sim.model_index)
        .ok_or("the FMU state names no model")?
        .guid;
    Ok(seal(&payload, guid))
}

/// Wraps an encoded payload in the header (with `guid`) and checksum.
pub fn seal(payload: &[u8], guid: &str) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + guid.len() + 40);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(guid.len() as u32).to_le_bytes());
    out.extend_from_slice(guid.as_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    let sum = fnv1a_64(&out);
    out.extend_from_slice(&sum.to_le_bytes());
    out
}

struct Reader<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
            .ok_or_else(|| {
                format!(
                    "truncated: the {what} needs {n} bytes at offset {}, the blob has {}",
                    self.at,
                    self.data.len()
                )
            })?;
        let s = &self.data[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().unwrap()))
    }
    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
}

/// Decodes a state for an instance of model `MODELS[model_index]`.
pub fn deserialize(data: &[u8], model_index: usize) -> Result<Snapshot, String> {
    let own = MODELS.get(model_index).ok_or("no such model")?.guid;
    let mut r = Reader { data, at: 0 };
    if r.take(MAGIC.len(), "header")? != MAGIC {
        return Err("not a serialized state of this FMU (bad header)".into());
    }
    let version = r.u32("format version")?;
    if version != FORMAT_VERSION {
        return Err(format!(
            "state format version {version}; this FMU reads version {FORMAT_VERSION} only"
        ));
    }
    let n = r.u32("GUID length")? as usize;
    if n > 256 {
        return Err(format!("GUID length {n} is implausible"));
    }
    let guid = r.take(n, "GUID")?;
    if guid != own.as_bytes() {
        return Err(format!(
            "the state belongs to another model (GUID {}, this FMU is {own})",
            String::from_utf8_lossy(guid)
        ));
    }
    let len = r.u64("payload length")?;
    let len = usize::try_from(len).map_err(|_| "payload length overflows".to_string())?;
    let payload = r.take(len, "payload")?;
    let body_end = r.at;
    let sum = r.u64("checksum")?;
    if r.at != data.len() {
        return Err(format!(
            "{} unexpected bytes after the checksum",
            data.len() - r.at
        ));
    }
    if fnv1a_64(&data[..body_end]) != sum {
        return Err("checksum mismatch: the state is corrupted".into());
    }
    let (snap, rest): (Snapshot, &[u8]) =
        postcard::take_from_bytes(payload).map_err(|e| format!("payload does not decode: {e}"))?;
    if !rest.is_empty() {
        return Err("payload has trailing bytes".into());
    }
    if snap.sim.model_index != model_index {
        return Err("the state belongs to another model (its payload says so)".into());
    }
    check(&snap)?;
    Ok(snap)
}

/// Field-by-field checks of a decoded snapshot.
pub fn check(s: &Snapshot) -> Result<(), String> {
    s.sim.validate()?;
    let running = matches!(
        s.state,
        State::StepComplete
            | State::StepFailed
            | State::Terminated
            | State::EventMode
            | State::ContinuousTimeMode
    );
    let me_state = matches!(s.state, State::EventMode | State::ContinuousTimeMode);
    let cs_state = matches!(s.state, State::StepComplete | State::StepFailed);
    if (me_state && !s.sim.model_exchange) || (cs_state && s.sim.model_exchange) {
        return Err(format!(
            "state machine state {:?} belongs to the other interface",
            s.state
        ));
    }
    let configuring = matches!(s.state, State::Instantiated | State::InitializationMode);
    if (running && !s.sim.initialized) || (configuring && s.sim.initialized) {
        return Err(format!(
            "state machine state {:?} disagrees with the simulation",
            s.state
        ));
    }
    if !s.last_successful_time.is_finite() || s.last_successful_time > s.sim.time {
        return Err("last successful time is inconsistent".into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::variables::vr;

    fn running() -> Snapshot {
        let mut sim = Simulation::new(0);
        sim.set_real(vr::PUMP_SPEED, 151.42476590302803).unwrap();
        sim.initialize().unwrap();
        for k in 0..50 {
            sim.do_step(k as f64 * 1e-3, 1e-3).unwrap();
        }
        Snapshot {
            sim,
            state: State::StepComplete,
            last_successful_time: 0.05,
        }
    }

    #[test]
    fn a_state_round_trips_exactly() {
        let s = running();
        let back = deserialize(&serialize(&s).unwrap(), 0).unwrap();
        assert_eq!(back, s);
        // And continues identically.
        let (mut a, mut b) = (s.sim, back.sim);
        for k in 50..400 {
            a.do_step(k as f64 * 1e-3, 1e-3).unwrap();
            b.do_step(k as f64 * 1e-3, 1e-3).unwrap();
        }
        assert_eq!(a, b);
    }

    fn refused(s: &Snapshot, why: &str) {
        let e = deserialize(&serialize(s).unwrap(), 0).unwrap_err();
        assert!(e.contains(why), "{e}");
    }

    #[test]
    fn decoded_fields_are_checked_one_by_one() {
        let good = running();
        let mut s = good.clone();
        s.sim.model.params.bulk_modulus = -1.0;
        refused(&s, "bulk_modulus");
        let mut s = good.clone();
        s.sim.model.inputs.valve_opening = f64::NAN;
        refused(&s, "valve_opening");
        let mut s = good.clone();
        s.sim.integrator.x[1] = f64::INFINITY;
        refused(&s, "integrator");
        let mut s = good.clone();
        s.sim.model.modes.stuck = true;
        refused(&s, "stiction");
        let mut s = good.clone();
        s.sim.tolerance = 0.5;
        refused(&s, "tolerance");
        let mut s = good.clone();
        s.sim.integrator.h = -1.0;
        refused(&s, "integrator");
        let mut s = good.clone();
        s.state = State::Instantiated;
        refused(&s, "disagrees");
        let mut s = good.clone();
        s.last_successful_time = 7.0;
        refused(&s, "last successful time");
        let mut s = good.clone();
        s.sim.model.valves.y_ref[2] = 1.5;
        refused(&s, "valve position");
        // The other model's fields too, though this one never reads them
        // (the fuzzer found a NaN there accepted).
        let mut s = good.clone();
        s.sim.model.params.max_displacement = f64::NAN;
        refused(&s, "max_displacement");
        let mut s = good.clone();
        s.sim.model.inputs.displacement_command = 3.0;
        refused(&s, "displacement_command");
        // And a payload that says it is another model's.
        let mut s = good;
        s.sim.model_index = 1;
        let e = deserialize(&serialize(&s).unwrap(), 0).unwrap_err();
        assert!(e.contains("another model"), "{e}");
    }
}
