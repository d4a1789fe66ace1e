//! Prints a start-up trace straight from the simulation (no FMI), for debugging.
use dht::simulation::{EventRecord, Simulation};
use dht::variables::vr;

fn main() {
    let tol: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1e-6);
    let mut s = Simulation::new();
    s.setup(Some(tol), 0.0, None).unwrap();
    s.set_real(vr::PUMP_SPEED, 151.42476590302803).unwrap();
    s.initialize().unwrap();
    for k in 0..60 {
        let t = k as f64 * 1e-3;
        s.do_step(t, 1e-3).unwrap();
        let e = s.events;
        for &(i, te) in e.first.iter().take(e.count) {
            println!("  event {} at {te:.12}", EventRecord::name(i));
        }
        println!(
            "t={:.3} pp={:.6e} ps={:.6e} w={:.6} qz={:.4e} modes={:?} h={:.3e} steps={}",
            s.time,
            s.x[0],
            s.x[1],
            s.x[2],
            s.x[3],
            s.model.modes,
            s.integrator.h,
            s.integrator.stats.steps
        );
    }
}
