//! Random sequences of FMI calls with random arguments, through the C
//! functions. Nothing may panic (the fuzzer's panic hook aborts even on a
//! panic the FMU would catch), and no call may return fmi2OK with a NaN.
//! The calls are in `fuzz/harness/fmi_calls.rs`, shared with the replay
//! of old failures in `tests/fuzz_regressions.rs`.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../harness/fmi_calls.rs"]
mod harness;

fuzz_target!(|data: &[u8]| harness::run(data));
