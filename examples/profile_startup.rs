//! The paper's start-up, 2000 doSteps of 1 ms at tolerance 1e-6, through
//! the C functions: for profiling (`valgrind --tool=callgrind`).
//!
//!     profile_startup [runs] [read]
//!
//! `read` also reads contract version 1's 17 Real outputs (value
//! references 9 to 25) after
//! every doStep, as a master recording them would.
use dht::fmi2::exports::*;
use dht::fmi2::types::*;
use dht::variables::transmission::vr;

fn main() {
    let runs: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let read = std::env::args().nth(2).is_some_and(|a| a == "read");
    let outputs: Vec<u32> = (vr::PUMP_PRESSURE..=vr::E_MAKEUP).collect();
    let mut values = [0.0; 17];
    let mut best = f64::INFINITY;
    let mut steps = 0;
    // Through pointers, as an importer calls them (dlopen): neither is
    // inlined here, whatever the compiler would do in one binary.
    let do_step = std::hint::black_box(fmi2DoStep as unsafe extern "C" fn(_, _, _, _) -> _);
    let get_real = std::hint::black_box(fmi2GetReal as unsafe extern "C" fn(_, _, _, _) -> _);
    for _ in 0..runs {
        let t0 = std::time::Instant::now();
        let c = instantiate_model(0, fmi2CoSimulation, "p");
        unsafe {
            fmi2SetupExperiment(c, 1, 1e-6, 0.0, 0, 0.0);
            fmi2EnterInitializationMode(c);
            fmi2SetReal(c, &vr::PUMP_SPEED, 1, &151.42476590302803);
            fmi2ExitInitializationMode(c);
            for k in 0..2000 {
                do_step(c, k as f64 * 1e-3, 1e-3, 1);
                if read {
                    get_real(c, outputs.as_ptr(), outputs.len(), values.as_mut_ptr());
                }
            }
            fmi2GetInteger(c, &vr::SOLVER_STEPS, 1, &mut steps);
            fmi2FreeInstance(c);
        }
        best = best.min(t0.elapsed().as_secs_f64());
    }
    if std::env::var_os("PROFILE_TIME").is_some() {
        println!("{:.2} us, {steps} step attempts", best * 1e6);
    }
}
