//! The paper's start-up, 2000 doSteps of 1 ms at tolerance 1e-6, through
//! the C functions: for profiling (`valgrind --tool=callgrind`).
use dht::fmi2::exports::*;
use dht::fmi2::types::*;
use dht::variables::{vr, GUID};

fn main() {
    let runs: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let guid = std::ffi::CString::new(GUID).unwrap();
    let callbacks = fmi2CallbackFunctions::NONE;
    for _ in 0..runs {
        unsafe {
            let c = fmi2Instantiate(
                c"p".as_ptr(),
                fmi2CoSimulation,
                guid.as_ptr(),
                c"".as_ptr(),
                &callbacks,
                0,
                0,
            );
            fmi2SetupExperiment(c, 1, 1e-6, 0.0, 0, 0.0);
            fmi2EnterInitializationMode(c);
            fmi2SetReal(c, &vr::PUMP_SPEED, 1, &151.42476590302803);
            fmi2ExitInitializationMode(c);
            for k in 0..2000 {
                fmi2DoStep(c, k as f64 * 1e-3, 1e-3, 1);
            }
            fmi2FreeInstance(c);
        }
    }
}
