//! The pump (docs/model.md §3 and §8): a set of displacement elements, each
//! adding y_i q_i to the displacement, its position y_i lagging its command
//! s_i as `T dy_i/dt = s_i - y_i`. The digital pump's elements are the four
//! gear pumps behind their on/off valves (s_i in {0, 1}, T_v); the variable
//! pump is one element, the swash plate (s in [0, 1], D_max, T_d).

use crate::variables::transmission::{Inputs, Parameters};
use crate::variables::PumpKind;

/// The most displacement elements a pump has (the digital pump's four).
pub const ELEMENTS: usize = 4;

/// One value per displacement element.
pub type PerElement = [f64; ELEMENTS];

/// Which pump feeds the pump line; everything downstream is one code.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Pump {
    /// Four switched fixed-displacement gear pumps.
    #[default]
    Switched,
    /// One variable-displacement axial piston pump.
    Variable,
}

impl From<PumpKind> for Pump {
    fn from(k: PumpKind) -> Self {
        match k {
            PumpKind::Switched => Pump::Switched,
            PumpKind::Variable => Pump::Variable,
        }
    }
}

impl Pump {
    pub fn kind(self) -> PumpKind {
        match self {
            Pump::Switched => PumpKind::Switched,
            Pump::Variable => PumpKind::Variable,
        }
    }

    /// How many elements it has.
    pub fn elements(self) -> usize {
        match self {
            Pump::Switched => ELEMENTS,
            Pump::Variable => 1,
        }
    }

    /// The elements' commands s_i.
    pub fn commands(self, i: &Inputs) -> PerElement {
        match self {
            Pump::Switched => {
                [i.pump1_on, i.pump2_on, i.pump3_on, i.pump4_on].map(|b| if b { 1.0 } else { 0.0 })
            }
            Pump::Variable => [i.displacement_command.clamp(0.0, 1.0), 0.0, 0.0, 0.0],
        }
    }

    /// The elements' displacements q_i.
    pub fn displacements(self, p: &Parameters) -> PerElement {
        match self {
            Pump::Switched => [
                p.pump1_displacement,
                p.pump2_displacement,
                p.pump3_displacement,
                p.pump4_displacement,
            ],
            Pump::Variable => [p.max_displacement, 0.0, 0.0, 0.0],
        }
    }

    /// The time constant of the elements' lag (0: they follow at once).
    pub fn time_constant(self, p: &Parameters) -> f64 {
        match self {
            Pump::Switched => p.switching_time_constant,
            Pump::Variable => p.displacement_time_constant,
        }
    }
}

/// What the pump's flow needs, derived once per parameter set and input
/// change.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PumpCoefficients {
    pub commands: PerElement,
    pub displacements: PerElement,
    pub lag: f64,
    /// The commanded displacement sum(s_i q_i), and whether every element
    /// already sits at its command (then y_i = s_i and no exp is needed).
    pub disp_commanded: f64,
    pub settled: bool,
    /// d(s_i)/dt: a continuous command (the swash plate's) may ramp over a
    /// communication step when the master gives its derivative; the
    /// closed form then follows the ramp, clamped to [0, 1].
    pub command_rates: PerElement,
    pub ramping: bool,
    /// The pump line's leakage conductance is
    /// `leak_fixed + leak_per_disp sum(y_i q_i)`: the paper's G_p; or with
    /// the loss model the gear pumps' slip, each while it delivers and in
    /// proportion to its size (docs/model.md §9.2), or the piston pump's,
    /// whatever its stroke (§9.4).
    pub leak_fixed: f64,
    pub leak_per_disp: f64,
    pub losses: PumpLosses,
}

/// The pump's hydro-mechanical and idling losses (docs/model.md §9.2-9.4):
/// torques on the pump shaft, which the speed source supplies; they change
/// no state. All zero unless `pump_losses`.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PumpLosses {
    pub on: bool,
    pub pump: Pump,
    /// C_f: the Coulomb torque per unit of displacement and pressure (the
    /// piston pump's part that scales with its stroke).
    pub coulomb: f64,
    /// The piston pump's Coulomb part that does not scale with its stroke.
    pub coulomb_fixed: f64,
    /// C_v mu: the viscous torque per unit of displacement and speed.
    pub viscous: f64,
    /// p_c: the constant torque per unit of displacement.
    pub drag: f64,
    /// dp_ur / Q_ur^2: an idling pump's unloading valve.
    pub unloading: f64,
    /// D_max, for the piston pump's losses that do not shrink with stroke.
    pub max_displacement: f64,
}

/// The pump's loss torques at one point and their partial derivatives.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossEval {
    /// The delivering displacement's friction T_f and the idling pumps'
    /// torque T_u.
    pub friction: f64,
    pub idle: f64,
    /// d(T_f)/dp_p, d(T_f)/dw_p, d(T_u)/dw_p.
    pub dfriction_dp: f64,
    pub dfriction_dw: f64,
    pub didle_dw: f64,
    /// d(T_f)/dy_i and d(T_u)/dy_i.
    pub dfriction_dy: PerElement,
    pub didle_dy: PerElement,
}

impl PumpLosses {
    fn of(pump: Pump, p: &Parameters) -> Self {
        let (coulomb, coulomb_fixed, viscous, drag) = match pump {
            Pump::Switched => (
                p.gear_pump_coulomb,
                0.0,
                p.gear_pump_viscous,
                p.gear_pump_drag_pressure,
            ),
            Pump::Variable => (
                p.piston_pump_coulomb_stroke,
                p.piston_pump_coulomb_fixed,
                p.piston_pump_viscous,
                p.piston_pump_drag_pressure,
            ),
        };
        PumpLosses {
            on: p.pump_losses,
            pump,
            coulomb,
            coulomb_fixed,
            viscous: viscous * p.oil_viscosity,
            drag,
            unloading: p.unloading_valve_pressure_drop
                / (p.unloading_valve_rated_flow * p.unloading_valve_rated_flow),
            max_displacement: p.max_displacement,
        }
    }

    /// The loss torques with the elements at `y` (displacements `q`), the
    /// pump-line pressure `pp` (`below_tank`: pp < 0) and the pump speed `w`.
    pub fn eval(
        &self,
        y: &PerElement,
        q: &PerElement,
        pp: f64,
        below_tank: bool,
        w: f64,
    ) -> LossEval {
        if !self.on {
            return LossEval::default();
        }
        let sgn = if below_tank { -1.0 } else { 1.0 };
        let abs_p = pp * sgn;
        match self.pump {
            Pump::Switched => {
                // Delivering: y_i q_i (C_f |p_p| + C_v mu w_p + p_c).
                let disp = dot(y, q);
                let per = self.coulomb * abs_p + self.viscous * w + self.drag;
                let mut e = LossEval {
                    friction: disp * per,
                    dfriction_dp: disp * self.coulomb * sgn,
                    dfriction_dw: disp * self.viscous,
                    ..LossEval::default()
                };
                // Idling: (1 - y_i) q_i (dp_u (1 + C_f) + C_v mu w_p + p_c)
                // with dp_u = dp_ur ((1 - y_i) w_p q_i / Q_ur)^2, that is
                // (1 - y) q (a (1 - y)^2 + b).
                let b = self.viscous * w + self.drag;
                for i in 0..ELEMENTS {
                    let (u, qi) = (1.0 - y[i], q[i]);
                    let a = self.unloading * (w * qi) * (w * qi) * (1.0 + self.coulomb);
                    e.idle += u * qi * (a * u * u + b);
                    // da/dw = 2 a / w.
                    e.didle_dw += u
                        * qi
                        * (2.0 * self.unloading * w * qi * qi * (1.0 + self.coulomb) * u * u
                            + self.viscous);
                    e.dfriction_dy[i] = qi * per;
                    e.didle_dy[i] = -qi * (3.0 * a * u * u + b);
                }
                e
            }
            Pump::Variable => {
                // D_max ((C_f0 + C_fb beta) |p_p| + C_v mu w_p + p_c).
                let d = self.max_displacement;
                let beta = y[0];
                let c = self.coulomb_fixed + self.coulomb * beta;
                let mut dfriction_dy = [0.0; ELEMENTS];
                dfriction_dy[0] = d * self.coulomb * abs_p;
                LossEval {
                    friction: d * (c * abs_p + self.viscous * w + self.drag),
                    dfriction_dp: d * c * sgn,
                    dfriction_dw: d * self.viscous,
                    dfriction_dy,
                    ..LossEval::default()
                }
            }
        }
    }
}

impl PumpCoefficients {
    /// `command_rate`: the rate of a continuous command (ignored by the
    /// switched pump's on/off commands).
    pub fn of(
        pump: Pump,
        p: &Parameters,
        inputs: &Inputs,
        elements: &Elements,
        command_rate: f64,
    ) -> Self {
        let s = pump.commands(inputs);
        let rate = if pump == Pump::Variable {
            command_rate
        } else {
            0.0
        };
        let q = pump.displacements(p);
        let (leak_fixed, leak_per_disp) = match (p.pump_losses, pump) {
            (false, _) => (p.pump_leakage, 0.0),
            (true, Pump::Switched) => (0.0, p.gear_pump_slip / p.oil_viscosity),
            (true, Pump::Variable) => (
                p.piston_pump_slip * p.max_displacement / p.oil_viscosity,
                0.0,
            ),
        };
        PumpCoefficients {
            commands: s,
            displacements: q,
            lag: pump.time_constant(p),
            disp_commanded: dot(&s, &q),
            settled: rate == 0.0
                && match elements {
                    Elements::Lagging { y_ref, .. } => *y_ref == s,
                    Elements::States(_) => false,
                },
            command_rates: [rate, 0.0, 0.0, 0.0],
            ramping: rate != 0.0,
            leak_fixed,
            leak_per_disp,
            losses: PumpLosses::of(pump, p),
        }
    }

    /// The pump line's leakage conductance at displacement `disp`.
    #[inline(always)]
    pub fn leakage(&self, disp: f64) -> f64 {
        self.leak_fixed + self.leak_per_disp * disp
    }
}

/// Where the elements are.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Elements {
    /// Co-Simulation: in closed form under commands constant since
    /// `t_ref`, y_i(t) = s_i + (y_i(t_ref) - s_i) exp(-(t - t_ref)/T).
    /// (Co-Simulation's integrator clock only moves forwards; the digital
    /// pump's on/off commands keep this form in Model Exchange too, since
    /// they change only at events.)
    Lagging { y_ref: PerElement, t_ref: f64 },
    /// Model Exchange: the positions are continuous states of the
    /// importer's, whose clock may move back.
    States(PerElement),
}

impl Elements {
    /// At their commands at time t.
    pub fn at_commands(pump: Pump, inputs: &Inputs, t: f64) -> Self {
        Elements::Lagging {
            y_ref: pump.commands(inputs),
            t_ref: t,
        }
    }

    /// Whether every element sits at its command at time t (y_i = s_i):
    /// ideal switching; no element still moving; or 40 time constants on,
    /// where the remaining lag (e^-40 of a stroke) is below rounding.
    /// (Most often the first test decides; it runs on every evaluation.)
    #[inline(always)]
    fn at_rest(&self, k: &PumpCoefficients, t: f64) -> bool {
        k.settled
            || (!k.ramping
                && (k.lag <= 0.0
                    || matches!(*self, Elements::Lagging { t_ref, .. } if t - t_ref > 40.0 * k.lag)))
    }

    /// Element positions y_i and their rates at time t.
    pub fn positions(&self, k: &PumpCoefficients, t: f64) -> (PerElement, PerElement) {
        if self.at_rest(k, t) {
            return (k.commands, [0.0; ELEMENTS]);
        }
        let s = k.commands;
        let tv = k.lag;
        let mut y = [0.0; ELEMENTS];
        let mut dy = [0.0; ELEMENTS];
        match *self {
            // Before the reference time (a Model Exchange importer may set
            // its clock back past the event that switched a command) the
            // elements stand where they were at it: the closed form run
            // backwards would leave [0, 1].
            Elements::Lagging { y_ref, t_ref } if t < t_ref => return (y_ref, dy),
            Elements::Lagging { y_ref, t_ref } if k.ramping => {
                for i in 0..ELEMENTS {
                    (y[i], dy[i]) = ramped(y_ref[i], s[i], k.command_rates[i], tv, t - t_ref);
                }
            }
            Elements::Lagging { y_ref, t_ref } => {
                let decay = (-(t - t_ref) / tv).exp();
                for i in 0..ELEMENTS {
                    let d = (y_ref[i] - s[i]) * decay;
                    y[i] = s[i] + d;
                    dy[i] = -d / tv;
                }
            }
            Elements::States(_) if tv <= 0.0 => y = s,
            Elements::States(ys) => {
                for i in 0..ELEMENTS {
                    y[i] = ys[i];
                    dy[i] = (s[i] - ys[i]) / tv;
                }
            }
        }
        (y, dy)
    }

    /// The displacement sum(y_i q_i) at time t and its rate.
    #[inline(always)]
    pub fn displacement(&self, k: &PumpCoefficients, t: f64) -> (f64, f64) {
        if self.at_rest(k, t) {
            (k.disp_commanded, 0.0)
        } else {
            let (y, dy) = self.positions(k, t);
            (dot(&y, &k.displacements), dot(&dy, &k.displacements))
        }
    }

    /// Re-referenced at t under the commands in force until now, so that
    /// y_i stays continuous when the commands (or their ramp) change at t.
    pub fn rebased(&self, k: &PumpCoefficients, t: f64) -> Self {
        match self {
            Elements::Lagging { .. } => Elements::Lagging {
                y_ref: self.positions(k, t).0,
                t_ref: t,
            },
            Elements::States(_) => *self,
        }
    }

    /// The closed form's positions in [0, 1] and its reference time no
    /// later than `now`; an importer's states finite (its integrator may
    /// overshoot [0, 1] by its error).
    pub fn check(&self, now: f64) -> Result<(), String> {
        match *self {
            Elements::Lagging { y_ref, t_ref } => {
                if !t_ref.is_finite() || t_ref > now {
                    return Err("the clock runs backwards".into());
                }
                if y_ref.iter().any(|y| !(0.0..=1.0).contains(y)) {
                    return Err("a displacement element's position is outside [0, 1]".into());
                }
            }
            Elements::States(y) => {
                if y.iter().any(|v| !v.is_finite()) {
                    return Err("a displacement element's position is not finite".into());
                }
            }
        }
        Ok(())
    }
}

/// The position and rate at `tau` after a reference time of an element
/// that was at `y0` there, under a command ramping from `s0` at `rate`
/// and clamped to [0, 1], with lag `tv` (0: it follows at once). In closed
/// form: T y' = s0 + r tau - y gives y = s0 + r (tau - T) + (y0 - s0 + r T)
/// e^(-tau/T) until the ramp reaches a bound b at tau_b; from there the
/// lag decays to b.
fn ramped(y0: f64, s0: f64, rate: f64, tv: f64, tau: f64) -> (f64, f64) {
    let (bound, tau_b) = if rate > 0.0 {
        (1.0, (1.0 - s0) / rate)
    } else {
        (0.0, -s0 / rate)
    };
    let tau_b = tau_b.max(0.0);
    if tv <= 0.0 {
        return if tau < tau_b {
            (s0 + rate * tau, rate)
        } else {
            (bound, 0.0)
        };
    }
    let on_ramp = |tau: f64| {
        let c = (y0 - s0 + rate * tv) * (-tau / tv).exp();
        (s0 + rate * (tau - tv) + c, rate - c / tv)
    };
    if tau <= tau_b {
        return on_ramp(tau);
    }
    let (yb, _) = on_ramp(tau_b);
    let d = (yb - bound) * (-(tau - tau_b) / tv).exp();
    (bound + d, -d / tv)
}

pub(crate) fn dot(a: &PerElement, b: &PerElement) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pumps' friction grows with the size of p_p: a pump line held
    /// below tank by its make-up valve loads them as one above it would.
    #[test]
    fn the_pump_friction_sees_the_pressures_size_not_its_sign() {
        for (pump, model) in [(Pump::Switched, 0), (Pump::Variable, 1)] {
            let p = Parameters {
                pump_losses: true,
                ..Parameters::for_model(model)
            };
            let losses = PumpLosses::of(pump, &p);
            let (y, q) = ([1.0, 0.0, 0.6, 1.0], [3e-7, 6e-7, 1.3e-6, 2.5e-6]);
            for pp in [1.5e3, 2e5, 1.9e7] {
                let (a, b) = (
                    losses.eval(&y, &q, pp, false, 154.0),
                    losses.eval(&y, &q, -pp, true, 154.0),
                );
                assert!(a.friction > 0.0);
                assert_eq!(
                    (a.friction, a.idle, a.dfriction_dw),
                    (b.friction, b.idle, b.dfriction_dw)
                );
                assert_eq!(a.dfriction_dp, -b.dfriction_dp);
            }
        }
    }
}
