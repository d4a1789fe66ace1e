use super::*;
use nalgebra::{Matrix2, Vector1, Vector2};

/// The event methods of a system without events, over N states.
macro_rules! no_events {
    ($n:literal) => {
        fn indicators(&self, _t: f64, _x: &Vector<$n>) -> Vector<0> {
            Vector::<0>::zeros()
        }
        fn watch(&self) -> [Watch; 0] {
            []
        }
        fn switch(&mut self, _k: usize, _t: f64, _x: &mut Vector<$n>) {}
    };
}

/// x' = A x with a stiff and a slow mode, plus the quadrature q' = x0^2.
struct Linear {
    a: Matrix2<f64>,
}

impl HybridSystem<2, 1, 0> for Linear {
    type Mode = ();
    fn mode(&self) {}
    fn rhs(&self, _t: f64, x: &Vector<2>) -> (Vector<2>, Vector<1>) {
        (self.a * x, Vector1::new(x[0] * x[0]))
    }
    fn jacobian(&self, _t: f64, x: &Vector<2>) -> Jacobian<2, 1> {
        Jacobian {
            fx_x: self.a,
            fq_x: SMatrix::<f64, 1, 2>::new(2.0 * x[0], 0.0),
            fx_t: Vector2::zeros(),
            fq_t: Vector1::zeros(),
        }
    }
    no_events!(2);
}

#[test]
fn stiff_linear_system_meets_its_tolerance() {
    // Eigenvalues -1 and -1e4: a stiffness ratio like the orifice's.
    let mut sys = Linear {
        a: Matrix2::new(-1.0, 0.0, 1e4, -1e4),
    };
    for rtol in [1e-4, 1e-6, 1e-8] {
        let mut integ = Integrator::new(
            rtol,
            Vector2::repeat(rtol),
            0.0,
            Vector2::new(1.0, 0.0),
            Vector1::zeros(),
            (),
        );
        let mut worst: f64 = 0.0;
        for k in 1..=100 {
            let t = k as f64 * 0.02;
            integ.advance_to(&mut sys, t, |_, _| {}).unwrap();
            // The continuous output between steps is accurate too.
            let s = integ.sample(t);
            worst = worst.max((s.x[0] - (-t).exp()).abs());
        }
        assert!(
            worst < 20.0 * rtol,
            "rtol {rtol}: continuous output off by {worst}"
        );
        let s = integ.sample(2.0);
        let (x, q) = (s.x, s.q);
        let e = (-2.0f64).exp();
        // x1 follows x0 after the fast transient: x1 = 1e4/(1e4-1) (e^-t - e^-1e4t).
        let x1 = 1e4 / (1e4 - 1.0) * e;
        let qe = (1.0 - (-4.0f64).exp()) / 2.0;
        assert!(
            (x[0] - e).abs() < 20.0 * rtol,
            "rtol {rtol}: x0 {}",
            x[0] - e
        );
        assert!(
            (x[1] - x1).abs() < 20.0 * rtol,
            "rtol {rtol}: x1 {}",
            x[1] - x1
        );
        assert!(
            (q[0] - qe).abs() < 20.0 * rtol,
            "rtol {rtol}: q {}",
            q[0] - qe
        );
        // Implicit: the fast mode does not force tiny steps.
        assert!(integ.stats.steps < 2000, "{:?}", integ.stats);
    }
}

/// A ball-like switch: x' = v, v' = -1 while `free`; when x reaches 0 it
/// sticks (v = 0, no motion) until time 3, when a push frees it.
struct Stick {
    free: bool,
}

impl HybridSystem<2, 0, 1> for Stick {
    type Mode = bool;
    fn mode(&self) -> bool {
        self.free
    }
    fn rhs(&self, t: f64, x: &Vector<2>) -> (Vector<2>, Vector<0>) {
        if self.free {
            (
                Vector2::new(x[1], if t >= 3.0 { 1.0 } else { -1.0 }),
                Vector::<0>::zeros(),
            )
        } else {
            (Vector2::zeros(), Vector::<0>::zeros())
        }
    }
    fn jacobian(&self, _t: f64, _x: &Vector<2>) -> Jacobian<2, 0> {
        let mut j = Matrix2::zeros();
        if self.free {
            j[(0, 1)] = 1.0;
        }
        Jacobian {
            fx_x: j,
            fq_x: SMatrix::<f64, 0, 2>::zeros(),
            fx_t: Vector2::zeros(),
            fq_t: Vector::<0>::zeros(),
        }
    }
    fn indicators(&self, t: f64, x: &Vector<2>) -> Vector<1> {
        Vector1::new(if self.free { x[0] } else { t - 3.0 })
    }
    fn watch(&self) -> [Watch; 1] {
        [if self.free {
            Watch::Falling
        } else {
            Watch::Rising
        }]
    }
    fn switch(&mut self, _k: usize, _t: f64, x: &mut Vector<2>) {
        self.free = !self.free;
        if !self.free {
            x[1] = 0.0;
        }
    }
}

#[test]
fn events_are_located_and_switch_modes() {
    let mut sys = Stick { free: true };
    // x(0) = 0.5, v(0) = 0: reaches 0 at t = 1.
    let mut integ = Integrator::new(
        1e-8,
        Vector2::repeat(1e-8),
        0.0,
        Vector2::new(0.5, 0.0),
        Vector::<0>::zeros(),
        true,
    );
    let mut events = Vec::new();
    integ
        .advance_to(&mut sys, 4.0, |k, te| events.push((k, te)))
        .unwrap();
    let x = integ.sample(4.0).x;
    assert_eq!(events.len(), 2, "{events:?}");
    assert!((events[0].1 - 1.0).abs() < 1e-9, "{events:?}");
    assert!((events[1].1 - 3.0).abs() < 1e-9, "{events:?}");
    // Freed at 3 with v = 0 and v' = 1: x = (t-3)^2/2.
    assert!((x[0] - 0.5).abs() < 1e-7, "{x:?}");
    assert!((x[1] - 1.0).abs() < 1e-7, "{x:?}");
}

#[test]
fn locate_finds_the_root_from_the_right() {
    let r = locate(|s| s - 0.3);
    assert!(r >= 0.3 && r - 0.3 < 1e-12);
    let r = locate(|s| (s - 0.7f64).powi(3));
    assert!(r >= 0.7 && r - 0.7 < 1e-4);
}

/// The quadrature inside a step integrates the quartic through the five
/// Lobatto values exactly; over the whole step the weights are exact for
/// degree 7.
#[test]
fn lobatto_quadrature_is_exact_for_its_degrees() {
    let poly = |c: &[f64], s: f64| c.iter().rev().fold(0.0, |acc, &a| acc * s + a);
    let integral = |c: &[f64], s: f64| {
        c.iter()
            .enumerate()
            .map(|(k, &a)| a * s.powi(k as i32 + 1) / (k as f64 + 1.0))
            .sum::<f64>()
    };
    let nodes = [0.0, LOBATTO[0], LOBATTO[1], LOBATTO[2], 1.0];
    let quartic = [0.3, -1.2, 2.5, 0.7, -1.9];
    let g = nodes.map(|s| Vector1::new(poly(&quartic, s)));
    for s in [0.1, 0.37, 0.5, 0.93, 1.0] {
        let q = quad_integral(&g, s)[0];
        assert!((q - integral(&quartic, s)).abs() < 1e-13, "at {s}: {q}");
    }
    let septic = [0.3, -1.2, 2.5, 0.7, -1.9, 0.4, 1.1, -0.8];
    let w = [
        1.0 / 20.0,
        49.0 / 180.0,
        16.0 / 45.0,
        49.0 / 180.0,
        1.0 / 20.0,
    ];
    let q: f64 = nodes
        .iter()
        .zip(w)
        .map(|(&s, w)| w * poly(&septic, s))
        .sum();
    assert!((q - integral(&septic, 1.0)).abs() < 1e-14, "{q}");
}

/// x' = 1 until t = 0.5, where the right-hand side turns infinite (as a
/// wild parameter set can make it). An attempt across it gives non-finite
/// values whose weighted error can read as zero; it must still shrink the
/// step, and the integrator must give up with an error instead of growing
/// the step for ever (the fuzzer found that hang).
struct Blows;

impl HybridSystem<1, 0, 0> for Blows {
    type Mode = ();
    fn mode(&self) {}
    fn rhs(&self, t: f64, _x: &Vector<1>) -> (Vector<1>, Vector<0>) {
        let f = if t > 0.5 { f64::INFINITY } else { 1.0 };
        (Vector1::new(f), Vector::<0>::zeros())
    }
    fn jacobian(&self, _t: f64, _x: &Vector<1>) -> Jacobian<1, 0> {
        Jacobian {
            fx_x: SMatrix::<f64, 1, 1>::zeros(),
            fq_x: SMatrix::<f64, 0, 1>::zeros(),
            fx_t: Vector1::zeros(),
            fq_t: Vector::<0>::zeros(),
        }
    }
    no_events!(1);
}

#[test]
fn a_non_finite_attempt_shrinks_the_step_and_ends_in_an_error() {
    let (done, finished) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut integ = Integrator::new(
            1e-6,
            Vector1::new(1e-6),
            0.0,
            Vector1::zeros(),
            Vector::<0>::zeros(),
            (),
        );
        let r = integ.advance_to(&mut Blows, 1.0, |_, _| {});
        let _ = done.send((r.is_err(), integ.t));
    });
    let (failed, reached) = finished
        .recv_timeout(std::time::Duration::from_secs(20))
        .expect("advance_to returns instead of looping");
    assert!(failed, "the step across the blow-up is refused");
    assert!(
        (0.4..=0.5).contains(&reached),
        "it holds the last good point, {reached}"
    );
}

/// The controller's tenth root against `powf`, over every binade the
/// errors can reach and at the edges where it hands over to `powf`.
#[test]
fn tenth_root_is_within_its_stated_accuracy() {
    // At powers of two the mantissa is 1: the table's entries alone.
    for k in -25..25 {
        let x = 2f64.powi(k);
        let rel = (tenth_root(x) / x.powf(0.1) - 1.0).abs();
        assert!(rel < 2e-6, "2^{k}: {rel:e}");
    }
    let mut x = 1e-300;
    let mut worst = 0.0f64;
    while x < 1e300 {
        let rel = (tenth_root(x) / x.powf(0.1) - 1.0).abs();
        worst = worst.max(rel);
        x *= 1.0137;
    }
    assert!(worst < 2e-6, "worst relative error {worst:e}");
    for x in [0.0, 1e-310, f64::INFINITY] {
        assert_eq!(tenth_root(x), x.powf(0.1));
    }
    assert!(tenth_root(f64::NAN).is_nan());
}

#[test]
fn the_monomial_form_is_the_continuous_output() {
    use super::rodas5p::{slope_of, value_of, Dense};
    let d = Dense::<2> {
        a: Vector::<2>::new(0.3, -1.0),
        b: Vector::<2>::new(-2.0, 0.5),
        c: Vector::<2>::new(1.5, 4.0),
    };
    let (x0, x1) = (Vector::<2>::new(1.0, -3.0), Vector::<2>::new(2.0, 7.0));
    for c in 0..2 {
        let p = d.monomial(x0[c], x1[c], c);
        for s in [0.0, 0.1, 0.37, 0.8, 1.0] {
            assert!((value_of(&p, s) - d.x_at(&x0, &x1, s)[c]).abs() < 1e-14);
            assert!((slope_of(&p, s) - d.slope_at(&x0, &x1, s)[c]).abs() < 1e-13);
        }
    }
}

#[test]
fn the_maximum_of_a_quartic_is_found_inside_its_bracket() {
    use super::rodas5p::{maximum_of, slope_of, value_of};
    // p(s) = 1 + 2 s - 5 s^2 + s^3 + 0.5 s^4, rising at 0 and falling at 1:
    // a quartic with an interior maximum.
    let p = [1.0, 2.0, -5.0, 1.0, 0.5];
    assert!(slope_of(&p, 0.0) > 0.0 && slope_of(&p, 1.0) <= 0.0);
    let (s, v) = maximum_of(&p, 0.0, 1.0);
    assert!(
        slope_of(&p, s).abs() < 1e-9,
        "slope {} at {s}",
        slope_of(&p, s)
    );
    let brute = (0..=100_000)
        .map(|i| value_of(&p, i as f64 / 100_000.0))
        .fold(f64::NEG_INFINITY, f64::max);
    assert!((v - brute).abs() < 1e-9 && v >= brute - 1e-12);
}

/// A valid integrator state to corrupt one field of.
fn fresh_state() -> Integrator<2, 1, ()> {
    Integrator::new(
        1e-6,
        Vector2::new(1e-6, 1e-6),
        0.0,
        Vector2::new(1.0, 0.0),
        Vector1::zeros(),
        (),
    )
}

/// Every serialized field is checked, the spare quadrature buffer too: a
/// NaN there would make an accepted state unequal to its own round trip
/// (found by the deserialize_state fuzz target).
#[test]
fn validate_refuses_a_nan_in_either_quadrature_buffer() {
    let integ = fresh_state();
    assert!(integ.validate().is_ok());
    for half in 0..2 {
        for node in 0..5 {
            let mut bad = integ;
            bad.quads[half][node][0] = f64::NAN;
            assert!(bad.validate().is_err(), "buffer {half}, node {node}");
        }
    }
}

#[test]
fn validate_refuses_a_quadrature_index_or_counter_out_of_range() {
    let integ = fresh_state();
    assert!(integ.validate().is_ok());
    let mut bad = integ;
    bad.quad_now = 2;
    assert!(bad.validate().is_err());
    let mut bad = integ;
    bad.stats.rhs_evals = u64::MAX;
    assert!(bad.validate().is_err());
    let mut edge = integ;
    edge.stats.rhs_evals = COUNTER_LIMIT;
    assert!(edge.validate().is_ok());
}

#[test]
fn validate_refuses_a_peaks_mark_that_is_not_finite() {
    let integ = fresh_state();
    let mut bad = integ;
    bad.peaks.mark_x_at = f64::NAN;
    assert!(bad.validate().is_err());
    let mut bad = integ;
    bad.peaks.mark_x_at = 1.0;
    bad.peaks.mark_x[0] = f64::NAN;
    assert!(bad.validate().is_err(), "a NaN would break the round trip");
}

/// x' = -lam (x - g) + x^2 - g^2 + g', g = 1 + sin t: nonlinear,
/// non-autonomous (the d_i terms take part), x = g from x(0) = 1 for any
/// lam (stiff at 1e6); q' = x^2 + t x.
struct Prothero {
    lam: f64,
}

/// The exact (x, q) of `Prothero` from x(0) = 1, q(0) = 0.
fn pr_exact(t: f64) -> (f64, f64) {
    let (s, c) = t.sin_cos();
    let q = 1.5 * t - (2.0 * t).sin() / 4.0 + 2.0 * (1.0 - c) + 0.5 * t * t + s - t * c;
    (1.0 + s, q)
}

impl HybridSystem<1, 1, 0> for Prothero {
    type Mode = ();
    fn mode(&self) {}
    fn rhs(&self, t: f64, x: &Vector<1>) -> (Vector<1>, Vector<1>) {
        let (g, y) = (1.0 + t.sin(), x[0]);
        let f = -self.lam * (y - g) + y * y - g * g + t.cos();
        (Vector1::new(f), Vector1::new(y * y + t * y))
    }
    fn jacobian(&self, t: f64, x: &Vector<1>) -> Jacobian<1, 1> {
        let (g, dg) = (1.0 + t.sin(), t.cos());
        Jacobian {
            fx_x: SMatrix::<f64, 1, 1>::new(-self.lam + 2.0 * x[0]),
            fq_x: SMatrix::<f64, 1, 1>::new(2.0 * x[0] + t),
            fx_t: Vector1::new((self.lam - 2.0 * g) * dg - t.sin()),
            fq_t: Vector1::new(x[0]),
        }
    }
    no_events!(1);
}

/// One step of size h from the exact state at t = 0.3: the errors of the
/// solution, of the embedded solution (x1 - k8), of the estimate k8 itself
/// and the largest of the continuous output inside the step.
fn local_errors(sys: &Prothero, h: f64) -> [f64; 4] {
    let (t0, x0) = (0.3, Vector1::new(pr_exact(0.3).0));
    let jac = sys.jacobian_x(t0, &x0);
    let r = rodas5p::step(sys, t0, &x0, h, &sys.rhs_x(t0, &x0), &jac);
    let x1 = pr_exact(t0 + h).0;
    let dense = [0.2, 0.4, 0.5, 0.7, 0.9]
        .map(|s| (r.dense.x_at(&x0, &r.x, s)[0] - pr_exact(t0 + s * h).0).abs());
    let embedded = r.x[0] - r.err_x[0] - x1;
    let dense = dense.into_iter().fold(0.0, f64::max);
    [(r.x[0] - x1).abs(), embedded.abs(), r.err_x[0].abs(), dense]
}

/// n steps of 2/n through the integrator (a tolerance no step fails, the
/// step size set before each): the errors at the end of the state and the
/// quadrature, and the largest of both from `sample` inside the steps.
fn fixed_step_errors(lam: f64, n: usize) -> [f64; 4] {
    let (mut sys, h) = (Prothero { lam }, 2.0 / n as f64);
    let mut integ = Integrator::new(
        1.0,
        Vector1::new(1e3),
        0.0,
        Vector1::new(1.0),
        Vector1::zeros(),
        (),
    );
    let (mut dx, mut dq) = (0.0f64, 0.0f64);
    for _ in 0..n {
        integ.h = h;
        let target = integ.t + h;
        integ.advance_to(&mut sys, target, |_, _| {}).unwrap();
        assert_eq!(integ.t, target, "one step of the size asked for");
        for s in [0.2, 0.5, 0.9] {
            let t = integ.t_a + s * h;
            let (smp, (xe, qe)) = (integ.sample(t), pr_exact(t));
            dx = dx.max((smp.x[0] - xe).abs());
            dq = dq.max((smp.q[0] - qe).abs());
        }
    }
    assert_eq!((integ.stats.steps, integ.stats.rejected), (n as u64, 0));
    let (xe, qe) = pr_exact(integ.t);
    [(integ.x[0] - xe).abs(), (integ.q[0] - qe).abs(), dx, dq]
}

/// log2 of successive error ratios as h halves, each within [lo, hi].
fn assert_orders(what: &str, errs: &[[f64; 4]], lo: [f64; 4], hi: [f64; 4]) {
    for w in errs.windows(2) {
        for i in 0..4 {
            let o = (w[0][i] / w[1][i]).log2();
            assert!(
                o >= lo[i] && o <= hi[i],
                "{what}[{i}]: order {o:.2}, errors {errs:?}"
            );
        }
    }
}

/// Not stiff (lam = 1): one step's error is h^6 (order 5), the embedded
/// solution's and k8's h^5 (order 4), the continuous output's h^5
/// (order 4); through the integrator the state, its samples and the
/// Gauss-Lobatto quadratures along the continuous output all converge
/// with order 5. Stiff (lam = 1e6): the step's error is lam^-1 h^3, the
/// continuous output's h^4 whatever lam, the defect control's concern.
#[test]
fn the_method_its_estimate_continuous_output_and_quadrature_have_their_orders() {
    let local = |lam, k| local_errors(&Prothero { lam }, 0.1 / 2f64.powi(k));
    let errs: Vec<_> = (0..4).map(|k| local(1.0, k)).collect();
    assert_orders("local", &errs, [5.7, 4.7, 4.6, 4.7], [6.6, 5.3, 5.3, 5.3]);
    let errs: Vec<_> = (0..5).map(|k| fixed_step_errors(1.0, 10 << k)).collect();
    assert_orders("global", &errs, [4.8; 4], [5.6; 4]);
    let errs: Vec<_> = (0..4).map(|k| local(1e6, k)).collect();
    assert!(errs[0][0] < 1e-11 && errs[0][2] < 1e-10, "{:?}", errs[0]);
    assert_orders("stiff", &errs, [2.8, 2.8, 2.8, 3.8], [3.5, 3.5, 3.5, 4.4]);
}

/// p'' = -p from p = 1, an event at every zero of p (the mode flips, the
/// states' right-hand side does not change); q0' = p^2, and q1' = 1 in
/// mode `up`, 3 in the other: a step's quadrature counted twice at an
/// event, or in the wrong mode, shows in q1.
struct Flip {
    up: bool,
}

impl HybridSystem<2, 2, 1> for Flip {
    type Mode = bool;
    fn mode(&self) -> bool {
        self.up
    }
    fn rhs(&self, _t: f64, x: &Vector<2>) -> (Vector<2>, Vector<2>) {
        let rate = if self.up { 1.0 } else { 3.0 };
        (Vector2::new(x[1], -x[0]), Vector2::new(x[0] * x[0], rate))
    }
    fn jacobian(&self, _t: f64, x: &Vector<2>) -> Jacobian<2, 2> {
        Jacobian {
            fx_x: Matrix2::new(0.0, 1.0, -1.0, 0.0),
            fq_x: Matrix2::new(2.0 * x[0], 0.0, 0.0, 0.0),
            fx_t: Vector2::zeros(),
            fq_t: Vector2::zeros(),
        }
    }
    fn indicators(&self, _t: f64, x: &Vector<2>) -> Vector<1> {
        Vector1::new(x[0])
    }
    fn watch(&self) -> [Watch; 1] {
        [if self.up {
            Watch::Falling
        } else {
            Watch::Rising
        }]
    }
    fn switch(&mut self, _k: usize, _t: f64, _x: &mut Vector<2>) {
        self.up = !self.up;
    }
}

/// Events at the zeros of cos t, each in the step that holds it, the
/// quadratures across them exact to the event times' error; also when the
/// first attempt (5 s, over the first zero) is rejected.
#[test]
fn events_at_every_zero_and_quadratures_across_them() {
    use std::f64::consts::PI;
    for (rtol, h0) in [(1e-6, 0.0), (1e-9, 0.0), (1e-8, 5.0)] {
        let mut sys = Flip { up: true };
        let mut integ = Integrator::new(
            rtol,
            Vector2::repeat(rtol),
            0.0,
            Vector2::new(1.0, 0.0),
            Vector2::zeros(),
            true,
        );
        integ.h = h0;
        let (mut events, mut worst) = (Vec::new(), 0.0f64);
        for k in 1..=100 {
            let t = k as f64 * 0.1;
            integ
                .advance_to(&mut sys, t, |k, te| events.push((k, te)))
                .unwrap();
            let s = integ.sample(t);
            let q0 = t / 2.0 + (2.0 * t).sin() / 4.0;
            worst = worst.max((s.q[0] - q0).abs()).max((s.x[0] - t.cos()).abs());
        }
        let zeros = [0.5, 1.5, 2.5].map(|k| k * PI);
        assert_eq!(events.len(), 3, "rtol {rtol}: {events:?}");
        for ((k, te), z) in events.iter().zip(zeros) {
            assert!(
                *k == 0 && (te - z).abs() < 10.0 * rtol,
                "rtol {rtol}: {te} for {z}"
            );
        }
        // Up on [0, pi/2] and [3 pi/2, 5 pi/2], at rate 3 the rest of [0, 10].
        let up = zeros[0] + zeros[2] - zeros[1];
        let q1 = integ.sample(10.0).q[1];
        assert!(
            (q1 - (up + 3.0 * (10.0 - up))).abs() < 10.0 * rtol,
            "rtol {rtol}: q1 {q1}"
        );
        assert!(worst < 20.0 * rtol, "rtol {rtol}: {worst:e}");
        assert!(h0 == 0.0 || integ.stats.rejected > 0, "{:?}", integ.stats);
    }
}

/// x' = 1 and the indicators x - 0.6, x - 0.3 (each fires once, rising),
/// q' = 1 plus 1 for each passed.
struct Thresholds {
    passed: [bool; 2],
}

impl HybridSystem<1, 1, 2> for Thresholds {
    type Mode = [bool; 2];
    fn mode(&self) -> [bool; 2] {
        self.passed
    }
    fn rhs(&self, _t: f64, _x: &Vector<1>) -> (Vector<1>, Vector<1>) {
        let rate = 1.0 + self.passed.iter().filter(|&&p| p).count() as f64;
        (Vector1::new(1.0), Vector1::new(rate))
    }
    fn jacobian(&self, _t: f64, _x: &Vector<1>) -> Jacobian<1, 1> {
        let zero = SMatrix::<f64, 1, 1>::zeros();
        let (fx_t, fq_t) = (Vector1::zeros(), Vector1::zeros());
        Jacobian {
            fx_x: zero,
            fq_x: zero,
            fx_t,
            fq_t,
        }
    }
    fn indicators(&self, _t: f64, x: &Vector<1>) -> Vector<2> {
        Vector2::new(x[0] - 0.6, x[0] - 0.3)
    }
    fn watch(&self) -> [Watch; 2] {
        self.passed
            .map(|p| if p { Watch::Falling } else { Watch::Rising })
    }
    fn switch(&mut self, k: usize, _t: f64, _x: &mut Vector<1>) {
        self.passed[k] = !self.passed[k];
    }
}

/// One step over both crossings: the earlier is taken first.
#[test]
fn the_earliest_of_two_crossings_in_one_step_comes_first() {
    let mut sys = Thresholds { passed: [false; 2] };
    let mut integ = Integrator::new(
        1e-6,
        Vector1::new(1e-6),
        0.0,
        Vector1::zeros(),
        Vector1::zeros(),
        [false; 2],
    );
    integ.h = 1.0;
    let mut events = Vec::new();
    integ
        .advance_to(&mut sys, 1.0, |k, te| events.push((k, te)))
        .unwrap();
    assert_eq!(events.len(), 2, "{events:?}");
    assert!(
        events[0].0 == 1 && (events[0].1 - 0.3).abs() < 1e-12,
        "{events:?}"
    );
    assert!(
        events[1].0 == 0 && (events[1].1 - 0.6).abs() < 1e-12,
        "{events:?}"
    );
    let q = integ.sample(1.0).q[0];
    assert!((q - (0.3 + 2.0 * 0.3 + 3.0 * 0.4)).abs() < 1e-12, "{q}");
}

/// x' = 2 (t - 1) from x(0) = 0.75, so x = (t - 1)^2 - 0.25, watched
/// falling through 0 while `up`: it dips below 0 on (0.5, 1.5) and is
/// back above it at both ends of a step from 0 to 2 (the integrator takes
/// it whole: a quadratic is integrated exactly). Once passed, x is held.
struct Dip {
    up: bool,
}

impl HybridSystem<1, 0, 1> for Dip {
    type Mode = bool;
    fn mode(&self) -> bool {
        self.up
    }
    fn rhs(&self, t: f64, _x: &Vector<1>) -> (Vector<1>, Vector<0>) {
        let rate = if self.up { 2.0 * (t - 1.0) } else { 0.0 };
        (Vector1::new(rate), Vector::<0>::zeros())
    }
    fn jacobian(&self, _t: f64, _x: &Vector<1>) -> Jacobian<1, 0> {
        Jacobian {
            fx_x: SMatrix::<f64, 1, 1>::zeros(),
            fq_x: SMatrix::<f64, 0, 1>::zeros(),
            fx_t: Vector1::new(if self.up { 2.0 } else { 0.0 }),
            fq_t: Vector::<0>::zeros(),
        }
    }
    fn indicators(&self, _t: f64, x: &Vector<1>) -> Vector<1> {
        Vector1::new(if self.up { x[0] } else { 1.0 })
    }
    fn watch(&self) -> [Watch; 1] {
        [Watch::Falling]
    }
    fn switch(&mut self, _k: usize, _t: f64, _x: &mut Vector<1>) {
        self.up = false;
    }
}

/// A crossing and its return inside one step are seen (at the step's
/// inner nodes) and the first located: the ends alone, both above 0, saw
/// nothing, and a shaft slowing through zero and driven on again in one
/// step turned backwards in its forward mode.
#[test]
fn an_indicator_that_crosses_and_returns_within_one_step_switches() {
    let mut sys = Dip { up: true };
    let mut integ = Integrator::new(
        1e-6,
        Vector1::new(1e-6),
        0.0,
        Vector1::new(0.75),
        Vector::<0>::zeros(),
        true,
    );
    integ.h = 2.0;
    let mut events = Vec::new();
    integ
        .advance_to(&mut sys, 2.0, |k, te| events.push((k, te)))
        .unwrap();
    assert_eq!(events.len(), 1, "{events:?}");
    assert!((events[0].1 - 0.5).abs() < 1e-9, "{events:?}");
    assert!(
        integ.x[0].abs() < 1e-9,
        "held at the crossing: {}",
        integ.x[0]
    );
}

/// x = -(u^2 - 1)^2 + u / 10 with u = t - 1.5, tracked for its maxima:
/// over [0, 3] its continuous output (exact: x is a quartic) has two,
/// near u = -1 (-0.1) and u = 1 (+0.1).
struct TwoHumps;

impl HybridSystem<1, 0, 0> for TwoHumps {
    type Mode = ();
    const TRACK_MAXIMA: [bool; 1] = [true];
    fn mode(&self) {}
    fn rhs(&self, t: f64, _x: &Vector<1>) -> (Vector<1>, Vector<0>) {
        let u = t - 1.5;
        (
            Vector1::new(-4.0 * u * (u * u - 1.0) + 0.1),
            Vector::<0>::zeros(),
        )
    }
    fn jacobian(&self, t: f64, _x: &Vector<1>) -> Jacobian<1, 0> {
        let u = t - 1.5;
        Jacobian {
            fx_x: SMatrix::<f64, 1, 1>::zeros(),
            fq_x: SMatrix::<f64, 0, 1>::zeros(),
            fx_t: Vector1::new(4.0 - 12.0 * u * u),
            fq_t: Vector::<0>::zeros(),
        }
    }
    no_events!(1);
}

/// One step over both humps: the peak over part of it is the hump inside
/// that part, whichever hump is the larger, and also after a mark between them.
#[test]
fn each_of_two_maxima_in_one_step_counts_for_its_own_part_of_it() {
    let exact = |t: f64| {
        let u: f64 = t - 1.5;
        -(u * u - 1.0).powi(2) + u / 10.0
    };
    // The humps' tops, where x' = 0 (Newton from u = -1 and u = 1).
    let top = |mut u: f64| {
        for _ in 0..20 {
            u -= (-4.0 * u * (u * u - 1.0) + 0.1) / (4.0 - 12.0 * u * u);
        }
        exact(u + 1.5)
    };
    let (low, high) = (top(-1.0), top(1.0));
    let mut integ = Integrator::new(
        1.0,
        Vector1::new(1e3),
        0.0,
        Vector1::new(exact(0.0)),
        Vector::<0>::zeros(),
        (),
    );
    integ.h = 3.0;
    integ.advance_to(&mut TwoHumps, 3.0, |_, _| {}).unwrap();
    assert_eq!(integ.stats.steps, 1, "{:?}", integ.stats);
    let peak =
        |integ: &Integrator<1, 0, ()>, t: f64| integ.peaks::<TwoHumps, 0>(t, &integ.sample(t).x)[0];
    // [0, 1.5] holds the lower hump only, [0, 3] both.
    assert!(
        (peak(&integ, 1.5) - low).abs() < 1e-9,
        "{} for {low}",
        peak(&integ, 1.5)
    );
    assert!(
        (peak(&integ, 3.0) - high).abs() < 1e-9,
        "{} for {high}",
        peak(&integ, 3.0)
    );
    // From a mark between them on, the upper one only; and from before the
    // lower one to between them, the lower one, as the larger lies beyond.
    integ.mark_peaks(1.5, None);
    assert!((peak(&integ, 3.0) - high).abs() < 1e-9);
    assert!((peak(&integ, 2.0) - exact(2.0)).abs() < 1e-9);
    integ.mark_peaks(0.3, None);
    assert!(
        (peak(&integ, 1.2) - low).abs() < 1e-9,
        "{} for {low}",
        peak(&integ, 1.2)
    );
}
