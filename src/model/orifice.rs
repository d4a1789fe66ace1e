//! The regularised signed square root of the orifices (docs/model.md §4):
//! `sign(x) sqrt(|x|)` above the laminar pressure dp_t, a C1 cubic below,
//! so that the flow reverses smoothly.

/// The constants of the laminar cubic, computed once per parameter set.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Laminar {
    pub dp_t: f64,
    pub inv_dp_t2: f64,
    pub inv_4_sqrt_dp_t: f64,
}

impl Laminar {
    pub fn of(dp_t: f64) -> Self {
        Laminar {
            dp_t,
            inv_dp_t2: 1.0 / (dp_t * dp_t),
            inv_4_sqrt_dp_t: 0.25 / dp_t.sqrt(),
        }
    }
}

/// f(x) and f'(x).
pub fn orifice(x: f64, dp_t: f64) -> (f64, f64) {
    orifice_with::<true>(x, &Laminar::of(dp_t))
}

/// f(x), and f'(x) only when `D` (the right-hand side needs none; the
/// Jacobian does).
#[inline(always)]
pub fn orifice_with<const D: bool>(x: f64, l: &Laminar) -> (f64, f64) {
    let a = x.abs();
    if a >= l.dp_t {
        let r = a.sqrt();
        (r.copysign(x), if D { 0.5 / r } else { 0.0 })
    } else {
        let z2 = x * x * l.inv_dp_t2;
        (
            x * (5.0 - z2) * l.inv_4_sqrt_dp_t,
            if D {
                (5.0 - 3.0 * z2) * l.inv_4_sqrt_dp_t
            } else {
                0.0
            },
        )
    }
}

/// The proportional distribution valve between the pump line and the
/// motor line: `Q_r = u G_r f(p_p - p_s)`, u the opening clamped to [0, 1].
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Valve {
    pub conductance: f64,
}

impl Valve {
    /// u G_r: the conductance at opening `u` (clamped).
    #[inline(always)]
    pub fn at(&self, u: f64) -> f64 {
        u.clamp(0.0, 1.0) * self.conductance
    }

    /// d(u G_r)/du: G_r inside [0, 1] and at its bounds (the derivative
    /// from inside the range); 0 beyond them (an opening ramped past a
    /// bound), where the clamp holds u G_r still.
    pub fn by_opening(&self, u: f64) -> f64 {
        if (0.0..=1.0).contains(&u) {
            self.conductance
        } else {
            0.0
        }
    }
}
