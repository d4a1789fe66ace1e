//! The electric drive of the pump shaft (docs/model.md §9.6): an 11 kW,
//! 4-pole induction motor, direct on line or through an inverter. Its
//! losses are accounting only: the pump speed is imposed.
//!
//! The motor's map is the usual loss separation, in shares of the rated
//! loss P_Ln = P_n (1/eta_n - 1):
//! `l(n, tau) = k_cs (i0^2 + (1 - i0^2) tau^2) + k_cr tau^2 + k_fe n^1.5
//!  + k_fw n^2 + k_ll tau^2`, n = w/w_n, tau = |T|/T_n, held at its edge
//! outside 0.1 <= n <= 1.2, 0 <= tau <= 1.5. The inverter's losses are
//! `P_Lin (a0 + a1 i + a2 i^2)` in the motor current `i`.

use crate::variables::transmission::Parameters;

/// The map's domain; outside it the map is held at its edge.
pub const SPEED_MIN: f64 = 0.1;
pub const SPEED_MAX: f64 = 1.2;
pub const TORQUE_MAX: f64 = 1.5;

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Drive {
    pub on: bool,
    pub inverter: bool,
    pub rated_speed: f64,
    pub rated_torque: f64,
    /// P_Ln and P_Lin.
    pub motor_loss: f64,
    pub inverter_loss: f64,
    pub k_cs: f64,
    pub k_cr: f64,
    pub k_fe: f64,
    pub k_fw: f64,
    pub k_ll: f64,
    /// i0^2.
    pub i0_2: f64,
    pub a0: f64,
    pub a1: f64,
    pub a2: f64,
}

/// The drive's losses and their partial derivatives by the shaft speed
/// and torque.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DriveEval {
    pub motor: f64,
    pub inverter: f64,
    pub dmotor_dw: f64,
    pub dmotor_dt: f64,
    pub dinverter_dt: f64,
}

impl Drive {
    pub fn of(p: &Parameters) -> Self {
        let (pn, wn, eta) = (
            p.emotor_rated_power,
            p.emotor_rated_speed,
            p.emotor_rated_efficiency,
        );
        let motor_loss = pn * (1.0 / eta - 1.0);
        let k_ll = 1.0
            - p.emotor_stator_copper_share
            - p.emotor_rotor_copper_share
            - p.emotor_iron_share
            - p.emotor_friction_share;
        Drive {
            on: p.drive_losses,
            inverter: p.inverter,
            rated_speed: wn,
            rated_torque: pn / wn,
            motor_loss,
            inverter_loss: (pn + motor_loss) * (1.0 / p.inverter_efficiency - 1.0),
            k_cs: p.emotor_stator_copper_share,
            k_cr: p.emotor_rotor_copper_share,
            k_fe: p.emotor_iron_share,
            k_fw: p.emotor_friction_share,
            k_ll,
            i0_2: p.emotor_magnetizing_current * p.emotor_magnetizing_current,
            a0: p.inverter_fixed_loss_share,
            a1: p.inverter_linear_loss_share,
            a2: 1.0 - p.inverter_fixed_loss_share - p.inverter_linear_loss_share,
        }
    }

    /// What the parameters must satisfy together, where the model uses
    /// them: shares the switched-off drive never reads contradict nothing.
    pub fn check(p: &Parameters) -> Result<(), String> {
        if !p.drive_losses {
            return Ok(());
        }
        let shares = p.emotor_stator_copper_share
            + p.emotor_rotor_copper_share
            + p.emotor_iron_share
            + p.emotor_friction_share;
        if shares > 1.0 {
            return Err(format!(
                "the electric motor's loss shares (emotor_stator_copper_share + emotor_rotor_copper_share \
                 + emotor_iron_share + emotor_friction_share) add up to {shares:?}, more than 1"
            ));
        }
        let inv = p.inverter_fixed_loss_share + p.inverter_linear_loss_share;
        if p.inverter && inv > 1.0 {
            return Err(format!(
                "the inverter's loss shares (inverter_fixed_loss_share + inverter_linear_loss_share) \
                 add up to {inv:?}, more than 1"
            ));
        }
        Ok(())
    }

    /// The losses at shaft speed `w` and torque `t`.
    pub fn eval(&self, w: f64, t: f64) -> DriveEval {
        if !self.on {
            return DriveEval::default();
        }
        let n_raw = w / self.rated_speed;
        let tau_raw = t.abs() / self.rated_torque;
        let n = n_raw.clamp(SPEED_MIN, SPEED_MAX);
        let tau = tau_raw.clamp(0.0, TORQUE_MAX);
        // Held at the edge: no slope beyond it.
        let n_in = (SPEED_MIN..=SPEED_MAX).contains(&n_raw);
        let tau_in = tau_raw <= TORQUE_MAX;
        let load = self.k_cs * (1.0 - self.i0_2) + self.k_cr + self.k_ll;
        let l =
            self.k_cs * self.i0_2 + load * tau * tau + self.k_fe * n * n.sqrt() + self.k_fw * n * n;
        let dl_dn = 1.5 * self.k_fe * n.sqrt() + 2.0 * self.k_fw * n;
        let dl_dtau = 2.0 * load * tau;
        let dtau_dt = if tau_in {
            t.signum() / self.rated_torque
        } else {
            0.0
        };
        let mut e = DriveEval {
            motor: self.motor_loss * l,
            dmotor_dw: if n_in {
                self.motor_loss * dl_dn / self.rated_speed
            } else {
                0.0
            },
            dmotor_dt: self.motor_loss * dl_dtau * dtau_dt,
            ..DriveEval::default()
        };
        if self.inverter {
            let i = (self.i0_2 + (1.0 - self.i0_2) * tau * tau).sqrt();
            let di_dtau = if i > 0.0 {
                (1.0 - self.i0_2) * tau / i
            } else {
                0.0
            };
            e.inverter = self.inverter_loss * (self.a0 + self.a1 * i + self.a2 * i * i);
            e.dinverter_dt = self.inverter_loss * (self.a1 + 2.0 * self.a2 * i) * di_dtau * dtau_dt;
        }
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The defaults give the documented part-load efficiencies of an IE3
    /// 11 kW 4-pole motor at rated speed.
    #[test]
    fn the_default_map_has_the_documented_part_load_efficiencies() {
        let p = Parameters {
            drive_losses: true,
            ..Parameters::default()
        };
        let d = Drive::of(&p);
        let eta = |load: f64| {
            let t = load * d.rated_torque;
            let ps = t * d.rated_speed;
            ps / (ps + d.eval(d.rated_speed, t).motor)
        };
        for (load, want) in [(1.0, 0.914), (0.75, 0.917), (0.5, 0.911), (0.25, 0.870)] {
            assert!((eta(load) - want).abs() < 5e-4, "{load}: {}", eta(load));
        }
    }

    /// The default drive with its losses on, through the inverter.
    fn on_the_inverter() -> Drive {
        Drive::of(&Parameters {
            drive_losses: true,
            inverter: true,
            ..Parameters::default()
        })
    }

    #[test]
    fn the_map_is_held_at_its_edge_and_its_slopes_are_right() {
        let d = on_the_inverter();
        let far = d.eval(3.0 * d.rated_speed, 9.0 * d.rated_torque);
        let edge = d.eval(SPEED_MAX * d.rated_speed, TORQUE_MAX * d.rated_torque);
        assert_eq!((far.motor, far.inverter), (edge.motor, edge.inverter));
        assert_eq!(
            (far.dmotor_dw, far.dmotor_dt, far.dinverter_dt),
            (0.0, 0.0, 0.0)
        );
        // Below a tenth of rated speed too (docs/model.md §9.6).
        let slow = d.eval(0.02 * d.rated_speed, d.rated_torque);
        let low_edge = d.eval(SPEED_MIN * d.rated_speed, d.rated_torque);
        assert_eq!(slow.motor, low_edge.motor);
        assert_eq!(slow.dmotor_dw, 0.0);
        for (w, t) in [(100.0, 30.0), (154.0, -50.0), (20.0, 5.0)] {
            let e = d.eval(w, t);
            let (hw, ht) = (1e-5 * w, 1e-5 * t.abs());
            let dw = (d.eval(w + hw, t).motor - d.eval(w - hw, t).motor) / (2.0 * hw);
            let dt = (d.eval(w, t + ht).motor - d.eval(w, t - ht).motor) / (2.0 * ht);
            let di = (d.eval(w, t + ht).inverter - d.eval(w, t - ht).inverter) / (2.0 * ht);
            assert!((dw - e.dmotor_dw).abs() < 1e-6 * dw.abs().max(1e-3));
            assert!((dt - e.dmotor_dt).abs() < 1e-6 * dt.abs().max(1e-3));
            assert!((di - e.dinverter_dt).abs() < 1e-6 * di.abs().max(1e-3));
        }
    }

    /// A shaft that drives the motor back (a pump line below tank) loads it
    /// as much as one it drives: the losses see the torque's size.
    #[test]
    fn the_losses_see_the_torques_size_not_its_sign() {
        let d = on_the_inverter();
        for (w, t) in [(154.0, 30.0), (60.0, 0.5), (154.0, 200.0)] {
            let (a, b) = (d.eval(w, t), d.eval(w, -t));
            assert_eq!(
                (a.motor, a.inverter, a.dmotor_dw),
                (b.motor, b.inverter, b.dmotor_dw)
            );
            assert_eq!(
                (a.dmotor_dt, a.dinverter_dt),
                (-b.dmotor_dt, -b.dinverter_dt)
            );
        }
    }
}
