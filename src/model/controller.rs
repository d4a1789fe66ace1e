//! The drive controller of docs/DriveController.md: the coupled drive's
//! scenario (speed demand and road grade over time) and a sampled speed
//! controller for the digital pump's four on/off valves and the service
//! brake. It has no continuous state, only what it keeps from one sample to
//! the next (`Memory`), and it knows nothing of FMI or of sampling times:
//! the simulation calls `sample` at each sample.

use crate::variables::drive_controller::{Outputs, Parameters};

/// What the controller keeps between samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Memory {
    /// The integral of the speed error (m).
    pub integral: f64,
    /// The integral of the brake's overspeed (m), >= 0.
    pub brake_integral: f64,
}

/// The scenario at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Demand {
    pub phase: i32,
    pub speed: f64,
    pub grade: f64,
    /// A drive-off or restart began less than brake_release_delay ago.
    pub releasing: bool,
}

/// The share of a ramp of duration `d` done `dt` after it began (a ramp of
/// no duration is a step).
fn ramp(dt: f64, d: f64) -> f64 {
    if d > 0.0 {
        (dt / d).clamp(0.0, 1.0)
    } else if dt >= 0.0 {
        1.0
    } else {
        0.0
    }
}

/// The scenario's speed demand and grade at time t (docs/DriveController.md
/// "The scenario").
pub fn demand(p: &Parameters, t: f64) -> Demand {
    let cruise = p.cruise_speed;
    let releasing = |t0: f64| t >= t0 && t < t0 + p.brake_release_delay;
    let climb = |t: f64| p.climb_grade * ramp(t - p.t_climb, p.grade_ramp_time);
    let (phase, speed, grade, rel) = if t < p.t_drive_off {
        (0, 0.0, 0.0, false)
    } else if t < p.t_climb {
        let v = cruise * ramp(t - p.t_drive_off, p.ramp_time);
        (1, v, 0.0, releasing(p.t_drive_off))
    } else if t < p.t_crest {
        (2, cruise, climb(t), false)
    } else if t < p.t_stop {
        let s = ramp(t - p.t_crest, p.grade_ramp_time);
        let from = climb(p.t_crest);
        (3, cruise, from + (p.descent_grade - from) * s, false)
    } else if t < p.t_restart {
        let v = cruise * (1.0 - ramp(t - p.t_stop, p.ramp_time));
        (if v > 0.0 { 4 } else { 5 }, v, p.descent_grade, false)
    } else {
        let v = cruise * ramp(t - p.t_restart, p.ramp_time);
        (6, v, p.descent_grade, releasing(p.t_restart))
    };
    Demand {
        phase,
        speed,
        grade,
        releasing: rel,
    }
}

/// What the parameters must satisfy together: the phases in their order,
/// and each speed ramp ended by the time the next phase's demand takes over
/// (else the demand would jump: to cruise at the climb, to 0 at the
/// restart). A ramp that ends there to rounding is taken: 0.6 s + 1.1 s
/// is 1.7000000000000002 s, and its jump at 1.7 s would be 1e-16 of the
/// cruise speed.
pub fn check(p: &Parameters) -> Result<(), String> {
    let times = [
        ("t_drive_off", p.t_drive_off),
        ("t_climb", p.t_climb),
        ("t_crest", p.t_crest),
        ("t_stop", p.t_stop),
        ("t_restart", p.t_restart),
    ];
    for w in times.windows(2) {
        if w[1].1 < w[0].1 {
            return Err(format!(
                "the drive's phases must begin in order: {} = {:?} s is before {} = {:?} s",
                w[1].0, w[1].1, w[0].0, w[0].1
            ));
        }
    }
    for (from, t0, next, t1) in [
        ("t_drive_off", p.t_drive_off, "t_climb", p.t_climb),
        ("t_stop", p.t_stop, "t_restart", p.t_restart),
    ] {
        let end = t0 + p.ramp_time;
        if end - t1 > 1e-12 * p.ramp_time.max(t1.abs()) {
            return Err(format!(
                "the speed ramp must end by {next} = {t1:?} s, else the demand would jump \
                 there: from {from} = {t0:?} s, ramp_time = {:?} s ends at {end:?} s; \
                 shorten ramp_time or move {next}",
                p.ramp_time
            ));
        }
    }
    Ok(())
}

/// The oil per metre travelled, k_v = q_s i / r (m3/m).
fn oil_per_metre(p: &Parameters) -> f64 {
    p.motor_displacement * p.gear_ratio / p.wheel_radius
}

/// One sample at time t with the measured speed v (every `p.sample_period`):
/// the outputs, and the memory for the next sample.
pub fn sample(p: &Parameters, m: &Memory, t: f64, v: f64) -> (Outputs, Memory) {
    let d = demand(p, t);
    let kv = oil_per_metre(p);
    let step = p.pump_speed_nominal * p.smallest_displacement;
    let e = d.speed - v;
    let stopped = d.speed == 0.0 && v.abs() < p.stop_speed;
    let flow = |integral: f64| {
        kv * d.speed / p.volumetric_efficiency_estimate
            + kv * (p.speed_gain * e + p.speed_integral_gain * integral)
    };
    // The output from the integral updated; the update kept unless the
    // code is beyond a limit and the error would drive it further
    // (anti-windup), and reset while the brake holds the vehicle at rest,
    // where it has nothing to correct.
    let (q, integral) = if stopped {
        (flow(0.0), 0.0)
    } else {
        let updated = m.integral + e * p.sample_period;
        let q = flow(updated);
        let levels = q / step;
        let held = (levels > 15.0 && e > 0.0) || (levels < 0.0 && e < 0.0);
        (q, if held { m.integral } else { updated })
    };
    let code = (q / step).round().clamp(0.0, 15.0) as i32;
    // The brake: a PI law on the overspeed beyond the margin (no margin
    // once the demand is 0, so that the vehicle stops), full while it
    // holds the vehicle or lets a drive off build pressure. The drive only
    // goes forwards, so rolling backwards beyond the margin is overspeed
    // too: a vehicle rolling back on a grade is braked, not let go.
    let margin = if d.speed > 0.0 { p.brake_margin } else { 0.0 };
    let e_b = (v - d.speed - margin).max(-v - margin);
    let brake_law = |i: f64| p.brake_gain * e_b + p.brake_integral_gain * i;
    let (brake, brake_integral) = if stopped || d.releasing {
        (1.0, 0.0)
    } else {
        let updated = (m.brake_integral + e_b * p.sample_period).max(0.0);
        let b = brake_law(updated);
        let held = (b > 1.0 && e_b > 0.0) || (b < 0.0 && e_b < 0.0);
        (
            b.clamp(0.0, 1.0),
            if held { m.brake_integral } else { updated },
        )
    };
    let out = Outputs {
        pump1_on: code & 1 != 0,
        pump2_on: code & 2 != 0,
        pump3_on: code & 4 != 0,
        pump4_on: code & 8 != 0,
        brake_command: brake,
        road_grade: d.grade,
        speed_setpoint: d.speed,
        pump_code: code,
        flow_demand: q,
        drive_phase: d.phase,
    };
    (
        out,
        Memory {
            integral,
            brake_integral,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scenario_runs_its_six_phases() {
        let p = Parameters::default();
        let at = |t: f64| demand(&p, t);
        assert_eq!((at(0.5).phase, at(0.5).speed), (0, 0.0));
        assert!(at(1.1).releasing && at(1.1).speed > 0.0);
        assert!((at(2.5).speed - 0.6).abs() < 1e-12);
        assert!((at(10.0).grade - 0.06).abs() < 1e-12);
        assert!((at(20.0).grade - 0.0).abs() < 1e-12 && at(20.0).phase == 3);
        assert!((at(25.0).grade + 0.12).abs() < 1e-12);
        assert_eq!(at(29.5).phase, 4);
        assert_eq!((at(32.0).phase, at(32.0).speed), (5, 0.0));
        assert!(at(36.1).releasing && at(36.1).phase == 6);
    }

    #[test]
    fn a_speed_ramp_that_ends_at_the_next_phase_to_rounding_is_taken() {
        // 0.6 + 1.1 = 1.7000000000000002: refused before, with "ramp_time
        // = 1.1 s is longer than 1.1 s".
        let p = Parameters {
            t_drive_off: 0.6,
            ramp_time: 1.1,
            t_climb: 1.7,
            ..Parameters::default()
        };
        assert_eq!(check(&p), Ok(()));
        let late = Parameters {
            t_climb: 1.69,
            ..p.clone()
        };
        let e = check(&late).unwrap_err();
        assert!(
            e.contains("must end by t_climb = 1.69 s") && e.contains("ends at 1.7"),
            "{e}"
        );
    }

    #[test]
    fn the_code_follows_the_flow_demand_and_the_brake_holds_at_rest() {
        let p = Parameters::default();
        // Cruising at the demand: the feed-forward's code, no brake.
        let (o, _) = sample(&p, &Memory::default(), 10.0, 1.2);
        let kv = oil_per_metre(&p);
        let want = (kv * 1.2 / 0.85 / (p.pump_speed_nominal * p.smallest_displacement)).round();
        assert_eq!(o.pump_code, want as i32);
        assert_eq!(o.brake_command, 0.0);
        assert_eq!(
            [o.pump1_on, o.pump2_on, o.pump3_on, o.pump4_on],
            [0, 1, 2, 3].map(|b| o.pump_code >> b & 1 == 1)
        );
        // Standing before the drive off: brake on, pumps off.
        let (o, m) = sample(
            &p,
            &Memory {
                integral: 0.3,
                brake_integral: 0.0,
            },
            0.5,
            0.0,
        );
        assert_eq!((o.pump_code, o.brake_command, m.integral), (0, 1.0, 0.0));
        // Overrunning downhill: the brake acts on the overspeed, and its
        // integral grows with it.
        let (o, m) = sample(&p, &Memory::default(), 25.0, 1.6);
        let e_b = 1.6 - 1.2 - 0.1;
        assert!((m.brake_integral - e_b * 0.01).abs() < 1e-15);
        assert!((o.brake_command - (2.0 * e_b + e_b * 0.01)).abs() < 1e-12);
        // Stopping (v* = 0): no margin.
        let (o, _) = sample(&p, &Memory::default(), 33.0, 0.2);
        assert!((o.brake_command - (2.0 * 0.2 + 0.2 * 0.01)).abs() < 1e-12);
    }
}
