use dht::simulation::Simulation;
use dht::variables::vr;
use std::time::Instant;
fn main() {
    let tol: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1e-6);
    let mut best = f64::INFINITY;
    let mut steps = 0;
    for _ in 0..20 {
        let mut s = Simulation::new();
        s.setup(Some(tol), 0.0, None).unwrap();
        s.set_real(vr::PUMP_SPEED, 151.42476590302803).unwrap();
        s.initialize().unwrap();
        let t0 = Instant::now();
        for k in 0..2000 {
            s.do_step(k as f64 * 1e-3, 1e-3).unwrap();
        }
        best = best.min(t0.elapsed().as_secs_f64());
        steps = s.integrator.stats.steps;
    }
    println!(
        "tol {tol:e}: {:.1} us for 2000 doSteps ({:.3} us/doStep), {steps} internal steps",
        best * 1e6,
        best * 1e6 / 2000.0
    );
}
