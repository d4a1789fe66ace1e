//! The relief (overflow) valve of the pump line (docs/model.md §6): the
//! paper's non-inertial eq. 4 or its inertial eq. 5, whose lag state is the
//! flow Q_z; or, with `relief_opening_lag`, the lag acts on the valve's
//! opening z and the flow follows the orifice law. The opening at
//! p_p = p_o is a located event: `open` says which side of it the valve is
//! on; `below_tank` says p_p < 0 (the pump line's make-up mode).

use super::orifice::{orifice_with, Laminar};
use crate::variables::transmission::Parameters;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Variant {
    /// Eq. 4: Q_z = K_z max(p_p - p_o, 0), no state.
    #[default]
    Direct,
    /// Eq. 5: T_z dQ_z/dt = K_z max(p_p - p_o, 0) - Q_z, Q_z the state.
    Lagged,
    /// §6.3, non-inertial: z = K_z max(p_p - p_o, 0), Q_z = z f(max(p_p, 0))/sqrt(p_o).
    DirectOpening,
    /// §6.3, inertial: T dz/dt = K_z max(p_p - p_o, 0) - z, z the state,
    /// T = T_z opening and T_c closing.
    LaggedOpening,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Relief {
    pub variant: Variant,
    pub gain: f64,
    pub opening_pressure: f64,
    /// 1/T_z (0 for a direct valve).
    pub inv_t: f64,
    /// 1/T_c, the closing rate of a lagged opening (1/T_z when T_c = 0).
    pub inv_t_closing: f64,
    /// 1/sqrt(p_o): the orifice law's scale.
    pub inv_sqrt_po: f64,
}

/// The valve's flow and its lag state's rate at one point, with their
/// partial derivatives by p_p and by the state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReliefEval {
    pub q: f64,
    pub dq_dp: f64,
    pub dq_ds: f64,
    pub rate: f64,
    pub drate_dp: f64,
    pub drate_ds: f64,
}

impl Relief {
    pub fn of(p: &Parameters) -> Self {
        // An inertial valve with T_z = 0 is the non-inertial one.
        let lagged = p.relief_inertial && p.relief_time_constant > 0.0;
        let variant = match (lagged, p.relief_opening_lag) {
            (false, false) => Variant::Direct,
            (true, false) => Variant::Lagged,
            (false, true) => Variant::DirectOpening,
            (true, true) => Variant::LaggedOpening,
        };
        let inv_t = if lagged {
            1.0 / p.relief_time_constant
        } else {
            0.0
        };
        Relief {
            variant,
            gain: p.relief_gain,
            opening_pressure: p.relief_pressure,
            inv_t,
            inv_t_closing: if p.relief_closing_time_constant > 0.0 {
                1.0 / p.relief_closing_time_constant
            } else {
                inv_t
            },
            inv_sqrt_po: 1.0 / p.relief_pressure.sqrt(),
        }
    }

    /// What the parameters must satisfy together.
    pub fn check(p: &Parameters) -> Result<(), String> {
        if !p.relief_opening_lag {
            return Ok(());
        }
        // The orifice law divides by sqrt(p_o): from about 1e-60 Pa the
        // flow it gives overflows the integrator on the first step. A
        // relief valve set below 1e-5 bar is no valve at all.
        if p.relief_pressure < 1.0 {
            return Err(format!(
                "relief_opening_lag needs relief_pressure of at least 1 Pa (1e-5 bar; \
                 the orifice law is scaled by 1/sqrt(p_o)), not {:?} Pa",
                p.relief_pressure
            ));
        }
        // At the valve's equilibrium its opening sits where the rate
        // switches from 1/T_z to 1/T_c: the rate is continuous there but
        // its slope jumps by T_z / T_c, and an integrator then chatters
        // between the two. At T_c = 1e-11 s a 1 ms step took 70 000
        // internal steps (measured, T_z = 0.2 s); a microsecond is still
        // a hundred times faster than a real valve's spring reseats it.
        let lagged = p.relief_inertial && p.relief_time_constant > 0.0;
        let t_c = p.relief_closing_time_constant;
        if lagged && t_c > 0.0 && t_c < 1e-6 {
            return Err(format!(
                "relief_closing_time_constant must be 0 (the opening time constant) or at least \
                 1e-6 s with relief_opening_lag, relief_inertial and relief_time_constant > 0, \
                 not {t_c:?} s: a faster reseating makes the integrator chatter between the \
                 opening and the closing rate"
            ));
        }
        Ok(())
    }

    /// Whether the valve has a lag state (the local `relief_lag_flow`).
    pub fn has_state(&self) -> bool {
        matches!(self.variant, Variant::Lagged | Variant::LaggedOpening)
    }

    /// The flow K_z max(p_p - p_o, 0) the valve tends to, and its
    /// derivative by p_p.
    #[inline(always)]
    fn target(&self, pp: f64, open: bool) -> (f64, f64) {
        if open {
            (self.gain * (pp - self.opening_pressure), self.gain)
        } else {
            (0.0, 0.0)
        }
    }

    /// The orifice law's f(max(p_p, 0)) / sqrt(p_o) and its derivative.
    #[inline(always)]
    fn through<const D: bool>(&self, pp: f64, below_tank: bool, lam: &Laminar) -> (f64, f64) {
        if below_tank {
            (0.0, 0.0)
        } else {
            let (f, df) = orifice_with::<D>(pp, lam);
            (f * self.inv_sqrt_po, df * self.inv_sqrt_po)
        }
    }

    #[inline(always)]
    pub fn eval<const D: bool>(
        &self,
        pp: f64,
        state: f64,
        open: bool,
        below_tank: bool,
        lam: &Laminar,
    ) -> ReliefEval {
        let (target, dtarget) = self.target(pp, open);
        // The paper's inertial valve, the default, without the jump
        // table's indirect branch on every evaluation.
        let lagged = || ReliefEval {
            q: state,
            dq_dp: 0.0,
            dq_ds: 1.0,
            rate: (target - state) * self.inv_t,
            drate_dp: dtarget * self.inv_t,
            drate_ds: -self.inv_t,
        };
        if self.variant == Variant::Lagged {
            return lagged();
        }
        match self.variant {
            Variant::Direct => ReliefEval {
                q: target,
                dq_dp: dtarget,
                ..ReliefEval::default()
            },
            Variant::Lagged => lagged(),
            Variant::DirectOpening => {
                let (phi, dphi) = self.through::<D>(pp, below_tank, lam);
                ReliefEval {
                    q: target * phi,
                    dq_dp: dtarget * phi + target * dphi,
                    ..ReliefEval::default()
                }
            }
            Variant::LaggedOpening => {
                let (phi, dphi) = self.through::<D>(pp, below_tank, lam);
                // A spring reseats the valve faster than it opens; the
                // rate is 0 where the two meet, so this needs no event.
                let inv = if target >= state {
                    self.inv_t
                } else {
                    self.inv_t_closing
                };
                ReliefEval {
                    q: state * phi,
                    dq_dp: state * dphi,
                    dq_ds: phi,
                    rate: (target - state) * inv,
                    drate_dp: dtarget * inv,
                    drate_ds: -inv,
                }
            }
        }
    }

    /// The event indicator's value: positive above the opening pressure.
    #[inline(always)]
    pub fn margin(&self, pp: f64) -> f64 {
        pp - self.opening_pressure
    }
}
