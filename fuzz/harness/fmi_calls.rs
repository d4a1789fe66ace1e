//! Random sequences of FMI calls with random arguments, through the C
//! functions: the body of the `fmi_calls` fuzz target, and of
//! `tests/fuzz_regressions.rs`, which replays the inputs it once failed on.
//! Nothing may panic, and no call may return fmi2OK with a NaN (`run`
//! asserts the latter; a panic the FMU catches is the caller's to detect:
//! the fuzzer's panic hook aborts on it, the test counts it).

use dht::fmi2::exports::*;
use dht::fmi2::types::*;
use dht::variables::transmission::vr;
use dht::variables::{MODELS, VARIABLES};

struct Bytes<'a>(&'a [u8]);
impl Bytes<'_> {
    fn u8(&mut self) -> Option<u8> {
        let (&b, rest) = self.0.split_first()?;
        self.0 = rest;
        Some(b)
    }
    fn f64(&mut self) -> Option<f64> {
        // Mostly plausible numbers, sometimes raw bits (NaN, infinities, huge).
        let sel = self.u8()?;
        let mut b = [0u8; 8];
        for x in &mut b {
            *x = self.u8()?;
        }
        let raw = f64::from_le_bytes(b);
        Some(match sel % 4 {
            0 => raw,
            1 => (u64::from_le_bytes(b) % 100_000) as f64 * 1e-4,
            2 => -((u64::from_le_bytes(b) % 1000) as f64),
            _ => (u64::from_le_bytes(b) % 1000) as f64 * 1e-3,
        })
    }
}

/// Runs the calls that `data` encodes on a fresh instance.
pub fn run(data: &[u8]) {
    let mut d = Bytes(data);
    // The first byte picks the interface and the model.
    let first = d.u8().unwrap_or(0);
    let model = (first >> 1) as usize % MODELS.len();
    let kind = if first & 1 == 0 || !MODELS[model].model_exchange {
        fmi2CoSimulation
    } else {
        fmi2ModelExchange
    };
    let c = instantiate_model(model, kind, "f");
    assert!(!c.is_null());
    let (ns, ne) = (MODELS[model].states.len(), MODELS[model].event_indicators);
    let mut states: Vec<fmi2FMUstate> = Vec::new();
    let mut time = 0.0f64;
    let outputs: Vec<u32> = (vr::PUMP_PRESSURE..=vr::E_MAKEUP).collect();
    let cap = 2000i32;
    unsafe {
        fmi2SetInteger(c, &vr::MAX_INTERNAL_STEPS, 1, &cap);
        for _ in 0..64 {
            let Some(op) = d.u8() else { break };
            let pick_vr = |b: u8| -> u32 {
                if b < 250 {
                    VARIABLES[b as usize % VARIABLES.len()].vr
                } else {
                    b as u32 * 1000
                }
            };
            match op % 22 {
                0 => {
                    let (Some(b), Some(v)) = (d.u8(), d.f64()) else {
                        break;
                    };
                    fmi2SetReal(c, &pick_vr(b), 1, &v);
                }
                1 => {
                    let (Some(b), Some(v)) = (d.u8(), d.u8()) else {
                        break;
                    };
                    fmi2SetBoolean(c, &pick_vr(b), 1, &(v as i32 % 3));
                }
                2 => {
                    let (Some(b), Some(v)) = (d.u8(), d.f64()) else {
                        break;
                    };
                    let r = pick_vr(b);
                    let mut v = if v.is_finite() { v as i32 } else { -1 };
                    if r == vr::MAX_INTERNAL_STEPS {
                        v = v.min(cap); // keep each run fast
                    }
                    fmi2SetInteger(c, &r, 1, &v);
                }
                3 => {
                    let mut v = vec![0.0; outputs.len()];
                    if fmi2GetReal(c, outputs.as_ptr(), outputs.len(), v.as_mut_ptr()) == fmi2OK {
                        assert!(
                            v.iter().all(|x| x.is_finite()),
                            "fmi2OK with a non-finite output: {v:?}"
                        );
                    }
                    let mut b = 0;
                    fmi2GetBoolean(c, &vr::PUMP1_ON, 1, &mut b);
                    let mut i = 0;
                    fmi2GetInteger(c, &vr::MAX_INTERNAL_STEPS, 1, &mut i);
                }
                4 => {
                    let (Some(sel), Some(h)) = (d.u8(), d.f64()) else {
                        break;
                    };
                    let t = if sel % 8 == 0 { h } else { time };
                    let h = if h.abs() > 5.0 && h.is_finite() {
                        h % 5.0
                    } else {
                        h
                    };
                    if fmi2DoStep(c, t, h, 1) == fmi2OK {
                        time = t + h;
                    }
                }
                5 => {
                    fmi2EnterInitializationMode(c);
                }
                6 => {
                    fmi2ExitInitializationMode(c);
                }
                7 => {
                    fmi2Terminate(c);
                }
                8 => {
                    if fmi2Reset(c) == fmi2OK {
                        time = 0.0;
                    }
                }
                9 => {
                    let (Some(b), Some(tol), Some(t0)) = (d.u8(), d.f64(), d.f64()) else {
                        break;
                    };
                    if fmi2SetupExperiment(c, (b & 1) as i32, tol, t0, 0, 0.0) == fmi2OK
                        && t0.is_finite()
                    {
                        time = t0;
                    }
                }
                10 => {
                    let mut s: fmi2FMUstate = std::ptr::null_mut();
                    if fmi2GetFMUstate(c, &mut s) == fmi2OK {
                        states.push(s);
                    }
                }
                11 => {
                    let Some(b) = d.u8() else { break };
                    let s = states
                        .get(b as usize % (states.len() + 1))
                        .copied()
                        .unwrap_or(b as usize as fmi2FMUstate);
                    if fmi2SetFMUstate(c, s) == fmi2OK {
                        let mut t = 0.0;
                        if fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &mut t) == fmi2OK {
                            time = t;
                        }
                    }
                }
                12 => {
                    if !states.is_empty() {
                        let Some(b) = d.u8() else { break };
                        let mut s = states.swap_remove(b as usize % states.len());
                        fmi2FreeFMUstate(c, &mut s);
                    }
                }
                13 => {
                    let (Some(b), Some(cut), Some(flip)) = (d.u8(), d.u8(), d.u8()) else {
                        break;
                    };
                    if let Some(&s) = states.get(b as usize % states.len().max(1)) {
                        let mut n = 0usize;
                        if fmi2SerializedFMUstateSize(c, s, &mut n) == fmi2OK {
                            let mut buf = vec![0i8; n];
                            fmi2SerializeFMUstate(c, s, buf.as_mut_ptr(), n);
                            let len = if cut < 200 {
                                n
                            } else {
                                n * (cut as usize - 200) / 56
                            };
                            if flip > 128 && len > 0 {
                                buf[flip as usize % len] ^= 1 << (flip % 8);
                            }
                            let mut out: fmi2FMUstate = std::ptr::null_mut();
                            if fmi2DeSerializeFMUstate(c, buf.as_ptr(), len, &mut out) == fmi2OK {
                                states.push(out);
                            }
                        }
                    }
                }
                14 => {
                    let mut st = 0;
                    fmi2GetStatus(c, fmi2DoStepStatus, &mut st);
                    let mut t = 0.0;
                    fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &mut t);
                }
                16 => {
                    let Some(t) = d.f64() else { break };
                    fmi2SetTime(c, t);
                }
                17 => {
                    let mut x = vec![0.0; ns];
                    if fmi2GetContinuousStates(c, x.as_mut_ptr(), ns) == fmi2OK {
                        assert!(x.iter().all(|v| v.is_finite()));
                    }
                    let (Some(i), Some(v)) = (d.u8(), d.f64()) else {
                        break;
                    };
                    // (The controller has no states: the calls are refused.)
                    if ns > 0 {
                        x[i as usize % ns] += v;
                    }
                    let n = if i > 240 { 5 } else { ns };
                    fmi2SetContinuousStates(c, x.as_ptr(), n);
                }
                18 => {
                    let mut dx = vec![0.0; ns];
                    if fmi2GetDerivatives(c, dx.as_mut_ptr(), ns) == fmi2OK {
                        assert!(
                            dx.iter().all(|v| v.is_finite()),
                            "fmi2OK with a non-finite derivative"
                        );
                    }
                    let mut z = vec![0.0; ne];
                    fmi2GetEventIndicators(c, z.as_mut_ptr(), ne);
                }
                19 => {
                    let mut info = fmi2EventInfo::default();
                    fmi2EnterEventMode(c);
                    fmi2NewDiscreteStates(c, &mut info);
                    fmi2EnterContinuousTimeMode(c);
                    let (mut e, mut t) = (0, 0);
                    fmi2CompletedIntegratorStep(c, 1, &mut e, &mut t);
                }
                20 => {
                    let (Some(a), Some(b), Some(s)) = (d.u8(), d.u8(), d.f64()) else {
                        break;
                    };
                    let (u, k) = (pick_vr(a), pick_vr(b));
                    let mut out = 0.0;
                    if fmi2GetDirectionalDerivative(c, &u, 1, &k, 1, &s, &mut out) == fmi2OK {
                        assert!(
                            out.is_finite(),
                            "fmi2OK with a non-finite directional derivative"
                        );
                    }
                }
                _ => {
                    // A burst of ordinary steps.
                    for _ in 0..10 {
                        if fmi2DoStep(c, time, 1e-3, 1) != fmi2OK {
                            break;
                        }
                        time += 1e-3;
                    }
                }
            }
        }
        fmi2FreeInstance(c);
    }
}
