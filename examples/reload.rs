//! Loads the FMU's shared library, makes, steps and frees instances of
//! every model, unloads it, again and again, as an importer that unloads
//! the library with its last instance does (fmpy's freeInstance). Run under valgrind
//! memcheck by `cargo xtask test`: what the library keeps across calls
//! must go with it when it is unloaded.
//!
//!     reload <path of libdht.so> [loads]

use dht::fmi2::types::*;
use dht::variables::MODELS;
use std::ffi::{c_char, CString};

type Instantiate = unsafe extern "C" fn(
    fmi2String,
    fmi2Type,
    fmi2String,
    fmi2String,
    *const fmi2CallbackFunctions,
    fmi2Boolean,
    fmi2Boolean,
) -> fmi2Component;
type Setup = unsafe extern "C" fn(fmi2Component, fmi2Boolean, f64, f64, fmi2Boolean, f64) -> i32;
type Init = unsafe extern "C" fn(fmi2Component) -> i32;
type DoStep = unsafe extern "C" fn(fmi2Component, f64, f64, fmi2Boolean) -> i32;
type Free = unsafe extern "C" fn(fmi2Component);

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args.next().expect("usage: reload <libdht.so> [loads]");
    let loads: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(4);
    let callbacks = fmi2CallbackFunctions::NONE;
    let name = c"reload";
    for _ in 0..loads {
        // SAFETY: the library is this crate's own cdylib, whose
        // initialisers and finalisers are sound to run.
        let lib = unsafe { libloading::Library::new(&path) }.expect("load the library");
        unsafe {
            let instantiate = *lib.get::<Instantiate>(b"fmi2Instantiate").unwrap();
            let setup = *lib.get::<Setup>(b"fmi2SetupExperiment").unwrap();
            let enter = *lib.get::<Init>(b"fmi2EnterInitializationMode").unwrap();
            let exit = *lib.get::<Init>(b"fmi2ExitInitializationMode").unwrap();
            let do_step = *lib.get::<DoStep>(b"fmi2DoStep").unwrap();
            let free = *lib.get::<Free>(b"fmi2FreeInstance").unwrap();
            // More instances alive at once than are ever reused, so that
            // the library holds freed handles when it is unloaded.
            let mut live = Vec::new();
            for k in 0..80 {
                let guid = CString::new(MODELS[k % MODELS.len()].guid).unwrap();
                let c = instantiate(
                    name.as_ptr() as *const c_char,
                    fmi2CoSimulation,
                    guid.as_ptr(),
                    c"".as_ptr(),
                    &callbacks,
                    fmi2False,
                    fmi2False,
                );
                assert!(!c.is_null());
                setup(c, 1, 1e-6, 0.0, 0, 0.0);
                enter(c);
                exit(c);
                for j in 0..5 {
                    do_step(c, j as f64 * 1e-3, 1e-3, 1);
                }
                live.push(c);
            }
            for c in live {
                free(c);
            }
        }
        lib.close().expect("unload the library");
    }
    println!("{loads} loads");
}
