//! Inputs the fuzzers once failed on (`tests/fuzz_regressions/`, named
//! `<target>-<what it broke>.bin`), replayed as the fuzz targets run them,
//! so a fixed failure stays fixed without a fuzzer:
//! - `deserialize_state`: an arbitrary serialized state is refused or
//!   accepted, never a panic, and an accepted one passes its checks and
//!   survives a round trip;
//! - `fmi_calls`: a sequence of FMI calls panics nowhere (not even where
//!   the FMU's barrier would catch it), returns no NaN with fmi2OK, and
//!   ends (each replay runs under a deadline, so one that hangs fails).
use dht::instance::snapshot::assert_refused_or_round_trips;
use dht::simulation::Component;
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Once};
use std::time::Duration;

#[path = "../fuzz/harness/fmi_calls.rs"]
mod fmi_calls;

fn inputs(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_regressions");
    let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&format!("{target}-"))
        })
        .collect();
    found.sort();
    assert!(!found.is_empty(), "no {target} inputs in {}", dir.display());
    found
        .into_iter()
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect()
}

thread_local! {
    /// Panics on this thread, caught or not.
    static PANICS: Cell<u32> = const { Cell::new(0) };
}

/// Counts every panic on the thread it happens on (the FMU runs on the
/// caller's), then reports it as the default hook does.
fn count_panics() {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            PANICS.with(|p| p.set(p.get() + 1));
            default(info);
        }));
    });
}

#[test]
fn deserialize_state_crashes_stay_fixed() {
    for (name, data) in inputs("deserialize_state") {
        let run = std::panic::catch_unwind(|| assert_refused_or_round_trips::<Component>(&data));
        assert!(run.is_ok(), "{name} panics");
    }
}

#[test]
fn fmi_calls_failures_stay_fixed() {
    count_panics();
    for (name, data) in inputs("fmi_calls") {
        let (done, wait) = mpsc::channel();
        // On a thread of its own, so that a call sequence that hangs again
        // fails the test instead of stalling it.
        std::thread::spawn(move || {
            let ran = std::panic::catch_unwind(|| fmi_calls::run(&data));
            let _ = done.send((ran.is_ok(), PANICS.with(Cell::get)));
        });
        match wait.recv_timeout(Duration::from_secs(60)) {
            Ok((finished, panics)) => {
                assert!(finished, "{name}: the calls failed a check");
                assert_eq!(panics, 0, "{name}: a call panicked (caught or not)");
            }
            Err(_) => panic!("{name}: the calls did not end within 60 s"),
        }
    }
}
