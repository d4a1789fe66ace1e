//! The serialized form of an FMU state: `MAGIC`, the format version (u32
//! LE), the model's GUID (u32 LE length and bytes), the payload length (u64
//! LE), the payload (postcard of the [`Snapshot`]) and an FNV-1a 64
//! checksum (u64 LE) of all that precedes it. A blob is refused, with the
//! reason, if any part is off, and its decoded fields are then checked one
//! by one.

use super::{Component, Interface, Mode, Snapshot};
use crate::variables::MODELS;

pub const MAGIC: &[u8; 8] = b"DHTSTATE";
/// Bump whenever `Snapshot` (or anything in it) changes shape.
pub const FORMAT_VERSION: u32 = 5;

fn fnv1a_64(data: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for &b in data {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

pub fn serialize<C: Component>(s: &Snapshot<C>) -> Result<Vec<u8>, String> {
    let payload =
        postcard::to_allocvec(s).map_err(|e| format!("cannot encode the FMU state: {e}"))?;
    let guid = MODELS
        .get(s.component.model_index())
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
pub fn deserialize<C: Component>(data: &[u8], model_index: usize) -> Result<Snapshot<C>, String> {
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
    let (snap, rest): (Snapshot<C>, &[u8]) =
        postcard::take_from_bytes(payload).map_err(|e| format!("payload does not decode: {e}"))?;
    if !rest.is_empty() {
        return Err("payload has trailing bytes".into());
    }
    if snap.component.model_index() != model_index {
        return Err("the state belongs to another model (its payload says so)".into());
    }
    check(&snap)?;
    Ok(snap)
}

/// Field-by-field checks of a decoded snapshot.
pub fn check<C: Component>(s: &Snapshot<C>) -> Result<(), String> {
    s.component.validate()?;
    let running = matches!(
        s.mode,
        Mode::StepComplete
            | Mode::StepFailed
            | Mode::Terminated
            | Mode::EventMode
            | Mode::ContinuousTimeMode
    );
    let me_mode = matches!(s.mode, Mode::EventMode | Mode::ContinuousTimeMode);
    let cs_mode = matches!(s.mode, Mode::StepComplete | Mode::StepFailed);
    let me = s.component.interface() == Interface::ModelExchange;
    if (me_mode && !me) || (cs_mode && me) {
        return Err(format!(
            "state machine state {:?} belongs to the other interface",
            s.mode
        ));
    }
    let configuring = matches!(s.mode, Mode::Instantiated | Mode::InitializationMode);
    let initialized = s.component.initialized();
    if (running && !initialized) || (configuring && initialized) {
        return Err(format!(
            "state machine state {:?} disagrees with the simulation",
            s.mode
        ));
    }
    if !s.last_successful_time.is_finite() || s.last_successful_time > s.component.time() {
        return Err("last successful time is inconsistent".into());
    }
    Ok(())
}

/// The property any bytes must have as a serialized state, both as they
/// are and sealed with a valid header and checksum (so the decoder and the
/// field checks behind the checksum are reached): refused, or accepted with
/// its checks passed and unchanged by a serialize/deserialize round trip.
/// The first byte picks the instance's model. Panics where it does not
/// hold: the deserialize_state fuzz target's assertion, and its regression
/// test's.
pub fn assert_refused_or_round_trips<C: Component>(data: &[u8]) {
    let model = data.first().map_or(0, |b| *b as usize % MODELS.len());
    for blob in [data.to_vec(), seal(data, MODELS[model].guid)] {
        if let Ok(snap) = deserialize::<C>(&blob, model) {
            check(&snap).expect("an accepted state passes its checks");
            let again = deserialize::<C>(&serialize(&snap).unwrap(), model)
                .expect("a re-serialized state is accepted");
            assert_eq!(again, snap);
        }
    }
}
