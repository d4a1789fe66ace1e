//! The benchmark table: the packaged FMU, through its FMI C functions, on
//! the paper's start-up (2 s) and the 30 s duty cycle, at communication
//! steps 1e-4, 1e-3, 1e-2 s and tolerances 1e-4, 1e-6, 1e-8; with the
//! scipy reference timed at the same tolerances when DHT_PYTHON names a
//! Python with scipy. `cargo xtask bench` runs it and writes the table to
//! target/bench/table.md.

mod support;

use std::fmt::Write as _;
use std::time::Instant;
use support::*;

/// Best wall time of `f` over repetitions filling at least `budget` seconds.
fn best_time(budget: f64, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    let mut best = f64::INFINITY;
    let mut reps = 0;
    while reps < 3 || start.elapsed().as_secs_f64() < budget {
        let t0 = Instant::now();
        f();
        best = best.min(t0.elapsed().as_secs_f64());
        reps += 1;
    }
    best
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn scipy_seconds(python: &str, scenario: &str, rtol: f64, sampling: &str) -> Option<f64> {
    let out = std::process::Command::new(python)
        .arg(root().join("benches/scipy_time.py"))
        .args([
            "--scenario",
            scenario,
            "--rtol",
            &rtol.to_string(),
            "--sampling",
            sampling,
        ])
        .args(["--repeat", if sampling == "exact" { "1" } else { "7" }])
        .output()
        .ok()?;
    String::from_utf8_lossy(&out.stdout).trim().parse().ok()
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let fmu = load();
    let budget = if quick { 0.05 } else { 0.3 };
    let mut md = String::new();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap().trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let _ = writeln!(
        md,
        "Machine: {cpu}, {} cores; one thread; wall time of the best of repeated runs (on one thread, its CPU time; \"CPU\" below means it).\n",
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    );
    let _ = writeln!(
        md,
        "| scenario | comm. step [s] | tolerance | CPU per simulated s [ms] | per doStep [µs] | median / worst doStep [µs] | internal steps | RHS evals | Jacobians | events | worst deviation from reference (of range) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
    // (tolerance, doSteps alone, doSteps reading every output) at 1 ms.
    let mut startup_1ms: Vec<(f64, f64, f64)> = Vec::new();
    for name in ["startup", "duty_cycle"] {
        let sc = scenario(&fmu, name);
        let reference = reference(name);
        for dt in [1e-4, 1e-3, 1e-2] {
            for tol in [1e-4, 1e-6, 1e-8] {
                let n = (sc.t_stop / dt).round();
                let t = best_time(budget, || {
                    fmu.run(&sc, dt, tol, Reads::None, false);
                });
                let counted = fmu.run(&sc, dt, tol, Reads::Record, false);
                let acc = accuracy(&fmu, &counted, &reference, dt);
                // Each doStep's time is its least over five runs: the
                // worst doStep is then the FMU's, not an interrupt's.
                let mut each = fmu.run(&sc, dt, tol, Reads::None, true).step_times;
                for _ in 1..5 {
                    let again = fmu.run(&sc, dt, tol, Reads::None, true).step_times;
                    for (a, b) in each.iter_mut().zip(again) {
                        *a = a.min(b);
                    }
                }
                let worst = percentile(&mut each, 1.0);
                let median = percentile(&mut each, 0.5);
                if name == "startup" && dt == 1e-3 {
                    let t_read = best_time(budget, || {
                        fmu.run(&sc, dt, tol, Reads::Discard, false);
                    });
                    startup_1ms.push((tol, t, t_read));
                }
                let _ = writeln!(
                    md,
                    "| {name} | {dt:e} | {tol:e} | {:.3} | {:.3} | {:.3} / {:.1} | {} | {} | {} | {} | {:.1e} |",
                    t / sc.t_stop * 1e3,
                    t / n * 1e6,
                    median * 1e6,
                    worst * 1e6,
                    counted.steps,
                    counted.rhs,
                    counted.jac,
                    counted.events,
                    acc
                );
                eprint!(".");
            }
        }
    }
    eprintln!();

    // The start-up at 1 ms and 1e-6, as timed for the table above.
    let &(_, t2, t_read) = startup_1ms
        .iter()
        .find(|r| r.0 == 1e-6)
        .expect("the start-up at 1e-6 was timed");

    // Linear growth: the start-up run on to 200 s against 2 s.
    let mut long = scenario(&fmu, "startup");
    let steps_2s = (long.t_stop / 1e-3).round();
    long.t_stop = 200.0;
    let t200 = best_time(budget, || {
        fmu.run(&long, 1e-3, 1e-6, Reads::None, false);
    });
    let _ = writeln!(
        md,
        "\nCost against simulated time (start-up, 1 ms, 1e-6): 2 s in {:.3} ms, 200 s in {:.3} ms: {:.3} ms and {:.3} ms per simulated second.",
        t2 * 1e3,
        t200 * 1e3,
        t2 / 2.0 * 1e3,
        t200 / 200.0 * 1e3
    );

    // The issues' bounds: the start-up with the defaults against the cost
    // recorded before the contract's second version (README of the
    // previous release: 0.035 ms on this machine class, through the C
    // functions), and with every loss model on.
    const BEFORE_V2_MS: f64 = 0.035;
    let mut lossy = scenario(&fmu, "startup");
    for flag in ["pump_losses", "motor_losses", "drive_losses", "inverter"] {
        lossy
            .initial
            .insert(0, (fmu.vrs[flag], serde_json::Value::Bool(true)));
    }
    let t_lossy = best_time(budget, || {
        fmu.run(&lossy, 1e-3, 1e-6, Reads::None, false);
    });
    let lossy_run = fmu.run(&lossy, 1e-3, 1e-6, Reads::Record, false);
    let _ = writeln!(
        md,
        "\nStart-up, 1 ms, 1e-6, defaults: {:.3} ms ({:+.0} % against {BEFORE_V2_MS} ms before contract v2); with every loss model on (pump, motor, electric motor, inverter): {:.3} ms ({:+.0} % against the defaults; {} internal steps).",
        t2 * 1e3,
        (t2 * 1e3 / BEFORE_V2_MS - 1.0) * 100.0,
        t_lossy * 1e3,
        (t_lossy / t2 - 1.0) * 100.0,
        lossy_run.steps
    );

    // doStep plus reading every output, as a master reading all of them each step.
    let _ = writeln!(
        md,
        "With all {} Real outputs read at every communication point: {:.3} µs per doStep (start-up, 1 ms, 1e-6).",
        fmu.outputs.len(),
        t_read / steps_2s * 1e6
    );

    if let Ok(python) = std::env::var("DHT_PYTHON") {
        // Like against like: the two integrators alone; then both producing
        // all outputs at every 1 ms point, scipy from its dense output or
        // stopping there (as the reference makes its traces).
        let _ = writeln!(md, "\nAgainst the scipy reference (Radau, analytic Jacobian, events by restart), start-up 2 s, in ms (the FMU's best wall time on one thread, scipy's best process time):\n");
        let _ = writeln!(md, "| tolerance | FMU, doSteps only | scipy, integrating only | ratio | FMU, reading all outputs every 1 ms | scipy, all outputs from dense output | ratio | scipy, stopping every 1 ms | ratio |");
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
        for (tol, t, t_read) in startup_1ms {
            let none = scipy_seconds(&python, "startup", tol, "none");
            let dense = scipy_seconds(&python, "startup", tol, "dense");
            let exact = if quick {
                None
            } else {
                scipy_seconds(&python, "startup", tol, "exact")
            };
            let fmt = |s: Option<f64>| {
                s.map(|s| format!("{:.1}", s * 1e3))
                    .unwrap_or_else(|| "n/a".into())
            };
            let ratio = |s: Option<f64>, t: f64| {
                s.map(|s| format!("{:.0}", s / t))
                    .unwrap_or_else(|| "n/a".into())
            };
            let _ = writeln!(
                md,
                "| {tol:e} | {:.3} | {} | {} | {:.3} | {} | {} | {} | {} |",
                t * 1e3,
                fmt(none),
                ratio(none, t),
                t_read * 1e3,
                fmt(dense),
                ratio(dense, t_read),
                fmt(exact),
                ratio(exact, t_read)
            );
        }
    }
    print!("{md}");
    let dir = root().join("target/bench");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("table.md"), &md).unwrap();
}
