//! Criterion benchmarks of the packaged FMU through its FMI C functions.

mod support;

use criterion::{criterion_group, criterion_main, Criterion};
use support::*;

fn benches(c: &mut Criterion) {
    let fmu = load();
    let startup = scenario(&fmu, "startup");
    let duty = scenario(&fmu, "duty_cycle");
    let mut g = c.benchmark_group("fmu");
    g.sample_size(20);
    g.bench_function("startup 2 s, 1 ms, tol 1e-6", |b| {
        b.iter(|| fmu.run(&startup, 1e-3, 1e-6, Reads::None, false))
    });
    g.bench_function("startup 2 s, 1 ms, tol 1e-6, reading all outputs", |b| {
        b.iter(|| fmu.run(&startup, 1e-3, 1e-6, Reads::Discard, false))
    });
    g.bench_function("startup 2 s, 0.1 ms, tol 1e-6", |b| {
        b.iter(|| fmu.run(&startup, 1e-4, 1e-6, Reads::None, false))
    });
    g.bench_function("duty cycle 30 s, 1 ms, tol 1e-6", |b| {
        b.iter(|| fmu.run(&duty, 1e-3, 1e-6, Reads::None, false))
    });
    g.finish();
    // One doStep at a settled operating point, the steady-state cost.
    let inst = fmu.start(&startup, 1e-6);
    let mut t = 0.0;
    for _ in 0..3000 {
        fmu.do_step(&inst, t, 1e-3);
        t += 1e-3;
    }
    c.bench_function("one doStep, settled, 1 ms, tol 1e-6", |b| {
        b.iter(|| {
            fmu.do_step(&inst, t, 1e-3);
            t += 1e-3;
        })
    });
}

criterion_group!(fmu_benches, benches);
criterion_main!(fmu_benches);
