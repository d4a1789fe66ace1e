//! Instantiate / step / get, serialize, deserialize and set FMU states /
//! refuse bad calls / free, in cycles, through the C functions. Run under
//! valgrind memcheck by `cargo xtask test`: any leak fails it.

use dht::fmi2::types::*;
use dht::variables::{vr, GUID};
use std::ffi::c_void;

extern "C" {
    fn fmi2Instantiate(
        n: fmi2String,
        t: fmi2Type,
        g: fmi2String,
        r: fmi2String,
        f: *const fmi2CallbackFunctions,
        v: fmi2Boolean,
        l: fmi2Boolean,
    ) -> fmi2Component;
    fn fmi2SetupExperiment(
        c: fmi2Component,
        td: fmi2Boolean,
        t: f64,
        s: f64,
        sd: fmi2Boolean,
        st: f64,
    ) -> fmi2Status;
    fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status;
    fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status;
    fn fmi2DoStep(c: fmi2Component, t: f64, h: f64, n: fmi2Boolean) -> fmi2Status;
    fn fmi2SetReal(c: fmi2Component, vr: *const u32, n: usize, v: *const f64) -> fmi2Status;
    fn fmi2GetFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status;
    fn fmi2SetFMUstate(c: fmi2Component, s: fmi2FMUstate) -> fmi2Status;
    fn fmi2FreeFMUstate(c: fmi2Component, s: *mut fmi2FMUstate) -> fmi2Status;
    fn fmi2SerializedFMUstateSize(c: fmi2Component, s: fmi2FMUstate, n: *mut usize) -> fmi2Status;
    fn fmi2SerializeFMUstate(
        c: fmi2Component,
        s: fmi2FMUstate,
        b: *mut fmi2Byte,
        n: usize,
    ) -> fmi2Status;
    fn fmi2DeSerializeFMUstate(
        c: fmi2Component,
        b: *const fmi2Byte,
        n: usize,
        s: *mut fmi2FMUstate,
    ) -> fmi2Status;
    fn fmi2Reset(c: fmi2Component) -> fmi2Status;
    fn fmi2FreeInstance(c: fmi2Component);
}

fn main() {
    let cycles: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let callbacks = fmi2CallbackFunctions {
        logger: None,
        allocateMemory: None,
        freeMemory: None,
        stepFinished: None,
        componentEnvironment: std::ptr::null_mut(),
    };
    let guid = std::ffi::CString::new(GUID).unwrap();
    for cycle in 0..cycles {
        unsafe {
            let c = fmi2Instantiate(
                c"cyc".as_ptr(),
                fmi2CoSimulation,
                guid.as_ptr(),
                c"".as_ptr(),
                &callbacks,
                0,
                0,
            );
            assert!(!c.is_null());
            // A refused instantiation allocates nothing that stays.
            let bad = fmi2Instantiate(
                c"bad".as_ptr(),
                fmi2CoSimulation,
                c"{nope}".as_ptr(),
                c"".as_ptr(),
                &callbacks,
                0,
                0,
            );
            assert!(bad.is_null());
            fmi2SetupExperiment(c, 1, 1e-6, 0.0, 0, 0.0);
            fmi2EnterInitializationMode(c);
            assert_eq!(fmi2SetReal(c, &vr::LOAD_TORQUE, 1, &f64::NAN), fmi2Error);
            fmi2ExitInitializationMode(c);
            for k in 0..50 {
                fmi2DoStep(c, k as f64 * 1e-3, 1e-3, 1);
            }
            let mut s: fmi2FMUstate = std::ptr::null_mut();
            assert_eq!(fmi2GetFMUstate(c, &mut s), fmi2OK);
            let mut n = 0usize;
            fmi2SerializedFMUstateSize(c, s, &mut n);
            let mut buf = vec![0i8; n];
            assert_eq!(fmi2SerializeFMUstate(c, s, buf.as_mut_ptr(), n), fmi2OK);
            let mut d: fmi2FMUstate = std::ptr::null_mut();
            assert_eq!(fmi2DeSerializeFMUstate(c, buf.as_ptr(), n, &mut d), fmi2OK);
            assert_eq!(
                fmi2DeSerializeFMUstate(c, buf.as_ptr(), n / 2, &mut d),
                fmi2Error
            );
            assert_eq!(fmi2SetFMUstate(c, d), fmi2OK);
            assert_eq!(fmi2SetFMUstate(c, 8usize as *mut c_void), fmi2Error);
            fmi2DoStep(c, 0.05, 1e-3, 1);
            assert_eq!(fmi2FreeFMUstate(c, &mut s), fmi2OK);
            if cycle % 2 == 0 {
                // Leave `d` for fmi2FreeInstance to free.
                assert_eq!(fmi2FreeFMUstate(c, &mut d), fmi2OK);
            }
            fmi2Reset(c);
            fmi2FreeInstance(c);
        }
    }
    println!("{cycles} cycles");
}
