//! Coulomb resistance with stiction, in both directions (docs/model.md §5,
//! docs/Drivetrain.md "Stiction"): a body `J dv/dt = d - R sgn(v) - ...`
//! with a resisting torque R >= 0 and a driving torque d. A stuck body
//! (v = 0) stays stuck while |d| <= R and breaks away in the direction of d;
//! a turning one that reaches v = 0 sticks if |d| <= R and otherwise
//! reverses. The direction is a mode, so that the equation is smooth inside
//! a mode, and its switchings are located events. The motor shaft and the
//! vehicle's wheels both follow this law.

use crate::solver::DEADBAND;

/// Which way the body moves, or that stiction holds it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Motion {
    /// Held by stiction at v = 0.
    #[default]
    Stuck,
    Forward,
    Backward,
}

impl Motion {
    /// sgn(v): +1 forwards, -1 backwards, 0 stuck.
    pub fn sign(self) -> f64 {
        match self {
            Motion::Stuck => 0.0,
            Motion::Forward => 1.0,
            Motion::Backward => -1.0,
        }
    }

    pub fn stuck(self) -> bool {
        self == Motion::Stuck
    }

    /// Whether the stiction indicator is watched rising (true) or falling.
    pub fn rising(self) -> bool {
        self != Motion::Forward
    }
}

/// The scales of one body's stiction indicator (order one at the body's
/// typical torque and speed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stiction {
    pub per_torque: f64,
    pub per_speed: f64,
}

impl Stiction {
    /// The indicator: while stuck, the driving torque's excess over the
    /// resisting one, |d| - R (it breaks away when this rises through 0);
    /// while moving, the speed (it sticks or reverses when this crosses 0).
    /// `free`: R is identically 0, so the mode acts on nothing and the speed
    /// is not watched (a free body's decaying speed would cross zero
    /// without end); the indicator is then a constant on the allowed side.
    #[inline(always)]
    pub fn indicator(&self, d: f64, r: f64, v: f64, motion: Motion, free: bool) -> f64 {
        match motion {
            Motion::Stuck => (d.abs() - r) * self.per_torque,
            _ if free => motion.sign(),
            _ => v * self.per_speed,
        }
    }

    /// The motion after the stiction indicator's event, and whether the
    /// speed is to be set to 0 (the body reached rest there). A stuck
    /// body breaks away in the direction of d; a moving one reached rest,
    /// however far past zero the event's point lies (an importer that
    /// locates events coarsely, or not at all, stops past the crossing),
    /// and sticks if |d| <= R, and otherwise goes on through zero in the
    /// direction of d. (|d| within the integrator's deadband above R
    /// sticks: deciding ties the other way, it would go on through zero
    /// with d falling back below R at once, and reach rest again without
    /// time advancing.) A body whose mode went stale while it moved
    /// freely is aligned before anything resists it (`aligned`), so it
    /// never comes here moving against its mode.
    pub fn after_event(&self, d: f64, r: f64, motion: Motion) -> (Motion, bool) {
        let tie = DEADBAND / self.per_torque;
        let m = if motion.stuck() || d.abs() > r + tie {
            if d >= 0.0 {
                Motion::Forward
            } else {
                Motion::Backward
            }
        } else {
            Motion::Stuck
        };
        (m, !motion.stuck())
    }

    /// The motion of a free body (R identically 0, so its direction mode
    /// acts on nothing and its speed's zero crossings are not watched) at
    /// speed v: the direction it moves in. Called before new inputs take
    /// effect, so that a resistance they bring acts against the motion.
    pub fn aligned(v: f64, motion: Motion) -> Motion {
        if motion.stuck() || v * motion.sign() >= 0.0 {
            motion
        } else if v > 0.0 {
            Motion::Forward
        } else {
            Motion::Backward
        }
    }

    /// The motion of a body at rest under these torques.
    pub fn at_rest(&self, d: f64, r: f64) -> Motion {
        self.after_event(d, r, Motion::Forward).0
    }

    /// The motion of a body starting at speed v.
    pub fn initial(&self, d: f64, r: f64, v: f64) -> Motion {
        if v > 0.0 {
            Motion::Forward
        } else if v < 0.0 {
            Motion::Backward
        } else {
            self.at_rest(d, r)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Stiction = Stiction {
        per_torque: 0.1,
        per_speed: 0.1,
    };

    #[test]
    fn a_body_sticks_reverses_breaks_away_and_aligns_when_free() {
        // Reaching rest with |d| <= R: sticks, speed set to 0.
        assert_eq!(
            S.after_event(0.5, 1.0, Motion::Forward),
            (Motion::Stuck, true)
        );
        // Reaching rest driven back beyond R: reverses.
        assert_eq!(
            S.after_event(-2.0, 1.0, Motion::Forward),
            (Motion::Backward, true)
        );
        // A tie sticks.
        assert_eq!(
            S.after_event(1.0 + 1e-10, 1.0, Motion::Forward),
            (Motion::Stuck, true)
        );
        // Stuck: breaks away in the direction of d.
        assert_eq!(
            S.after_event(-1.5, 1.0, Motion::Stuck),
            (Motion::Backward, false)
        );
        // A free body moving against its stale mode takes its direction;
        // one moving with it, or at rest, keeps its mode.
        assert_eq!(Stiction::aligned(-3.0, Motion::Forward), Motion::Backward);
        assert_eq!(Stiction::aligned(3.0, Motion::Backward), Motion::Forward);
        assert_eq!(Stiction::aligned(3.0, Motion::Forward), Motion::Forward);
        assert_eq!(Stiction::aligned(0.0, Motion::Backward), Motion::Backward);
        assert_eq!(Stiction::aligned(0.0, Motion::Stuck), Motion::Stuck);
        assert_eq!(S.initial(0.0, 1.0, 2.0), Motion::Forward);
        assert_eq!(S.initial(0.5, 1.0, 0.0), Motion::Stuck);
        // Free: the speed is not watched.
        assert_eq!(S.indicator(0.0, 0.0, -5.0, Motion::Forward, true), 1.0);
        assert_eq!(S.indicator(0.0, 0.0, -5.0, Motion::Forward, false), -0.5);
    }
}
