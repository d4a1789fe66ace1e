//! The simulation on its own: FMU states, input restarts, a failed step,
//! and Model Exchange under legal call sequences (time moving back).

use super::component::TransmissionSimulation as Sim;
use super::Component;
use crate::instance::snapshot::{deserialize, serialize};
use crate::instance::values::{get_reals, set_booleans, set_integers, set_reals};
use crate::instance::{FailureKind, Interface, Mode, Snapshot};
use crate::model::shaft::Motion;
use crate::model::transmission::{NQ, NX, WS};
use crate::variables::transmission::vr;

const DIGITAL: usize = 0;
const VARIABLE: usize = 1;

/// The index in MODELS of the model of this kind.
fn model_of(kind: crate::variables::ModelKind) -> usize {
    crate::variables::MODELS
        .iter()
        .position(|m| m.kind == kind)
        .unwrap()
}

fn started(model: usize) -> Sim {
    let mut sim = Sim::new(model, Interface::CoSimulation);
    set_reals(&mut sim, &[vr::PUMP_SPEED], &[151.42476590302803]).unwrap();
    sim.initialize().unwrap();
    sim
}

fn running() -> Snapshot<Component> {
    let mut sim = started(DIGITAL);
    for k in 0..50 {
        sim.do_step(k as f64 * 1e-3, 1e-3).unwrap();
    }
    Snapshot {
        component: Component::Transmission(sim),
        mode: Mode::StepComplete,
        last_successful_time: 0.05,
    }
}

fn sim_of(s: &mut Snapshot<Component>) -> &mut Sim {
    let Component::Transmission(sim) = &mut s.component else {
        panic!("a transmission's snapshot")
    };
    sim
}

fn read(sim: &mut Sim, v: u32) -> f64 {
    let mut out = [0.0];
    get_reals(sim, &[v], &mut out).unwrap();
    out[0]
}

#[test]
fn a_state_round_trips_exactly() {
    let s = running();
    let back: Snapshot<Component> = deserialize(&serialize(&s).unwrap(), DIGITAL).unwrap();
    assert_eq!(back, s);
    // And continues identically.
    let (mut a, mut b) = (s, back);
    for k in 50..400 {
        sim_of(&mut a).do_step(k as f64 * 1e-3, 1e-3).unwrap();
        sim_of(&mut b).do_step(k as f64 * 1e-3, 1e-3).unwrap();
    }
    assert_eq!(a, b);
}

fn refused(s: &Snapshot<Component>, why: &str) {
    let e = deserialize::<Component>(&serialize(s).unwrap(), DIGITAL).unwrap_err();
    assert!(e.contains(why), "{e}");
}

#[test]
fn decoded_fields_are_checked_one_by_one() {
    let good = running();
    let edit = |f: &dyn Fn(&mut Snapshot<Component>)| {
        let mut s = good.clone();
        f(&mut s);
        s
    };
    refused(
        &edit(&|s| sim_of(s).model.params.bulk_modulus = -1.0),
        "bulk_modulus",
    );
    refused(
        &edit(&|s| sim_of(s).model.inputs.valve_opening = f64::NAN),
        "valve_opening",
    );
    refused(
        &edit(&|s| sim_of(s).integrator.x[1] = f64::INFINITY),
        "integrator",
    );
    refused(
        &edit(&|s| sim_of(s).model.modes.motion = crate::model::shaft::Motion::Stuck),
        "stiction",
    );
    refused(&edit(&|s| sim_of(s).tolerance = 0.5), "tolerance");
    refused(&edit(&|s| sim_of(s).rates[0] = f64::NAN), "input rates");
    refused(&edit(&|s| sim_of(s).pending_rates[7] = 1.0), "input rates");
    refused(&edit(&|s| sim_of(s).rates[1] = 1.0), "input rates");
    refused(
        &edit(&|s| sim_of(s).drift[0] = f64::INFINITY),
        "input drift",
    );
    refused(&edit(&|s| sim_of(s).drift[7] = 1.0), "input drift");
    refused(
        &edit(&|s| sim_of(s).accepted = Some((0.01, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]))),
        "input drift",
    );
    refused(
        &edit(&|s| sim_of(s).accepted = Some((f64::NAN, [0.0; 8]))),
        "accepted",
    );
    refused(&edit(&|s| sim_of(s).integrator.h = -1.0), "integrator");
    refused(&edit(&|s| s.mode = Mode::Instantiated), "disagrees");
    refused(
        &edit(&|s| s.last_successful_time = 7.0),
        "last successful time",
    );
    refused(
        &edit(&|s| {
            sim_of(s).model.elements = crate::model::pump::Elements::Lagging {
                y_ref: [1.0, 1.0, 1.5, 1.0],
                t_ref: 0.0,
            }
        }),
        "position",
    );
    // Finite, but an output from it overflows (the stored energy goes
    // with p^2): every doStep after would return fmi2OK unreadable.
    refused(
        &edit(&|s| {
            let sim = sim_of(s);
            sim.sample_now();
            sim.x[0] = 1e170;
            sim.integrator.reset(sim.time, sim.x, sim.q, sim.modes);
        }),
        "E_stored would be inf",
    );
    // The other model's fields too, though this one never reads them
    // (the fuzzer found a NaN there accepted).
    refused(
        &edit(&|s| sim_of(s).model.params.max_displacement = f64::NAN),
        "max_displacement",
    );
    refused(
        &edit(&|s| sim_of(s).model.inputs.displacement_command = 3.0),
        "displacement_command",
    );
    // And a payload that says it is another model's.
    let s = edit(&|s| sim_of(s).model_index = VARIABLE);
    let e = deserialize::<Component>(&serialize(&s).unwrap(), DIGITAL).unwrap_err();
    assert!(e.contains("another model"), "{e}");
}

/// The controller's state is checked the same way, and a payload whose
/// physics is not its model's is refused (the fuzzer found a controller's
/// state with NaN parameters accepted as the drivetrain's).
#[test]
fn a_controller_state_is_checked_and_must_be_its_models() {
    use super::sampled::SampledSimulation;
    use crate::variables::ModelKind;
    let controller = model_of(ModelKind::DriveController);
    let drivetrain = model_of(ModelKind::Drivetrain);
    let snap = |c: SampledSimulation| Snapshot {
        component: Component::Controller(c),
        mode: Mode::Instantiated,
        last_successful_time: 0.0,
    };
    let fresh = SampledSimulation::new(controller);
    let blob = |c: SampledSimulation| serialize(&snap(c)).unwrap();
    assert!(deserialize::<Component>(&blob(fresh.clone()), controller).is_ok());
    let mut bad = fresh.clone();
    bad.params.t_drive_off = f64::NAN;
    let e = deserialize::<Component>(&blob(bad), controller).unwrap_err();
    assert!(e.contains("t_drive_off"), "{e}");
    let mut bad = fresh.clone();
    bad.inputs.vehicle_speed = f64::INFINITY;
    let e = deserialize::<Component>(&blob(bad), controller).unwrap_err();
    assert!(e.contains("vehicle_speed"), "{e}");
    let mut elsewhere = fresh;
    elsewhere.model_index = drivetrain;
    let e = deserialize::<Component>(&blob(elsewhere), drivetrain).unwrap_err();
    assert!(e.contains("physics"), "{e}");
}

/// A doStep over more than a million of the controller's samples is
/// refused with the state kept (the fuzzer hung on a period of 1e-300 s).
#[test]
fn a_controller_step_over_too_many_samples_is_refused() {
    use super::sampled::{SampledSimulation, MAX_SAMPLES_PER_STEP};
    use crate::variables::ModelKind;
    let model = model_of(ModelKind::DriveController);
    let mut c = SampledSimulation::new(model);
    c.params.sample_period = 1e-9;
    c.initialize().unwrap();
    let before = c.clone();
    let e = c.do_step(0.0, 1.0).unwrap_err();
    assert_eq!(e.kind, FailureKind::Refused);
    assert!(e.reason.contains("samples"), "{}", e.reason);
    assert_eq!(c, before);
    // Just under the limit is taken.
    c.do_step(0.0, (MAX_SAMPLES_PER_STEP - 2.0) * 1e-9).unwrap();
    assert!(c.samples as f64 > MAX_SAMPLES_PER_STEP - 2.0);
}

/// An input set at a communication point restarts the integrator there,
/// from that point's state: the new input acts from there, and an input
/// moved by a rounding step changes nothing beyond the tolerance.
#[test]
fn an_input_change_restarts_at_the_communication_point() {
    let mut a = started(DIGITAL);
    let mut b = started(DIGITAL);
    for k in 0..300 {
        let t = k as f64 * 1e-3;
        let mut ahead = 0.0;
        if k == 150 {
            set_booleans(&mut a, &[vr::PUMP4_ON], &[false]).unwrap();
            assert!(a.inputs_touched);
            ahead = a.integrator.t;
        }
        a.do_step(t, 1e-3).unwrap();
        b.do_step(t, 1e-3).unwrap();
        if k == 150 {
            // The integrator had run ahead of 0.151 under the old input;
            // it restarted at 0.15 and its steps since start there.
            assert!(ahead > 0.151, "{ahead}");
            assert!(a.integrator.t_a >= 0.15, "{}", a.integrator.t_a);
            assert!(!a.inputs_touched);
        }
    }
    let (qa, qb) = (read(&mut a, vr::PUMP_FLOW), read(&mut b, vr::PUMP_FLOW));
    assert!(qa < 0.7 * qb, "pump 4 off: {qa} against {qb}");
    // The restart is from the state at the communication point, not from
    // where the integrator had run ahead: an input moved by a rounding step
    // restarts there too, and the run then stays within the tolerance of
    // one never restarted. (Restarted from the state ahead,
    // at the point's time, it ran ahead of it by the lead, up to 1e-1 of
    // the pressure.)
    let mut e = started(DIGITAL);
    let mut f = started(DIGITAL);
    let mut worst = 0.0f64;
    for k in 0..300 {
        let t = k as f64 * 1e-3;
        if k == 150 {
            set_reals(
                &mut e,
                &[vr::PUMP_SPEED],
                &[151.42476590302803 * (1.0 + 1e-15)],
            )
            .unwrap();
            assert!(e.inputs_touched);
        }
        e.do_step(t, 1e-3).unwrap();
        f.do_step(t, 1e-3).unwrap();
        for (r, scale) in [(vr::PUMP_PRESSURE, 1e7), (vr::MOTOR_SPEED, 100.0)] {
            worst = worst.max((read(&mut e, r) - read(&mut f, r)).abs() / scale);
        }
    }
    assert!(
        worst < 1e-4,
        "restarted run off by {worst:e} of the nominals"
    );
}

/// The start-up's pumps against 200 N.m, which holds the shaft, for 0.3 s
/// of 1 ms steps, with `budget` internal steps a doStep: the instance and
/// its time.
fn held_shaft(budget: Option<i32>) -> (Sim, f64) {
    let mut sim = Sim::new(DIGITAL, Interface::CoSimulation);
    set_reals(
        &mut sim,
        &[vr::PUMP_SPEED, vr::LOAD_TORQUE],
        &[151.42476590302803, 200.0],
    )
    .unwrap();
    if let Some(n) = budget {
        set_integers(&mut sim, &[vr::MAX_INTERNAL_STEPS], &[n]).unwrap();
    }
    sim.initialize().unwrap();
    for k in 0..300 {
        sim.do_step(k as f64 * 1e-3, 1e-3).unwrap();
    }
    assert_eq!(read(&mut sim, vr::MOTOR_SPEED), 0.0, "held by 200 N.m");
    (sim, 0.3)
}

/// A load step that frees a stuck shaft switches it at the communication
/// point: that is an event there, logged and counted with the step that
/// starts there, even when the inputs are set again at the same point
/// (with a read between, which applies the first). It was neither.
#[test]
fn a_switching_an_input_makes_is_reported_with_the_next_step() {
    let (mut sim, t) = held_shaft(None);
    let before = sim.reported;
    set_reals(&mut sim, &[vr::LOAD_TORQUE], &[20.0]).unwrap();
    assert_eq!(read(&mut sim, vr::MOTOR_SPEED), 0.0);
    set_reals(&mut sim, &[vr::LOAD_TORQUE], &[25.0]).unwrap();
    sim.do_step(t, 1e-3).unwrap();
    let e = sim.events;
    let logged = &e.first[..e.count.min(8)];
    assert_eq!(logged.first(), Some(&(0, t)), "{logged:?}");
    assert_eq!(logged.iter().filter(|&&(_, te)| te == t).count(), 1);
    assert_eq!(sim.reported, before + e.count as u64);
    assert!(read(&mut sim, vr::MOTOR_SPEED) > 0.0);
}

/// A step that fails after an input's switching keeps that switching, to
/// be reported by the step that then succeeds, and nothing of what the
/// failed step located.
#[test]
fn a_failed_step_keeps_the_switching_an_input_made() {
    let (mut sim, t) = held_shaft(Some(20));
    set_reals(&mut sim, &[vr::LOAD_TORQUE], &[20.0]).unwrap();
    let f = sim.do_step(t, 0.5).unwrap_err();
    assert_eq!(f.kind, FailureKind::Integration, "{}", f.reason);
    sim.do_step(t, 1e-4).unwrap();
    let e = sim.events;
    let logged = &e.first[..e.count.min(8)];
    assert_eq!(logged.first(), Some(&(0, t)), "{logged:?}");
    assert!(
        logged[1..].iter().all(|&(_, te)| te > t && te <= t + 1e-4),
        "{logged:?}"
    );
}

/// A doStep the integrator cannot finish keeps the state of the last
/// communication point, even when nobody read it there.
#[test]
fn a_discarded_step_keeps_the_state_of_the_communication_point() {
    let mut sim = Sim::new(DIGITAL, Interface::CoSimulation);
    set_reals(&mut sim, &[vr::PUMP_SPEED], &[151.42476590302803]).unwrap();
    set_integers(&mut sim, &[vr::MAX_INTERNAL_STEPS], &[3]).unwrap();
    sim.initialize().unwrap();
    let mut t = 0.0;
    // Small steps while the budget suffices.
    while sim.do_step(t, 1e-4).is_ok() {
        t += 1e-4;
        assert!(t < 0.1, "the budget of 3 steps never ran out");
    }
    let mut kept = sim.clone();
    let before = (
        read(&mut kept, vr::MOTOR_SPEED),
        read(&mut kept, vr::PUMP_PRESSURE),
    );
    let f = sim.do_step(t, 0.5).unwrap_err();
    assert_eq!(f.kind, FailureKind::Integration);
    assert_eq!(sim.time, kept.time);
    let after = (
        read(&mut sim, vr::MOTOR_SPEED),
        read(&mut sim, vr::PUMP_PRESSURE),
    );
    assert_eq!(before, after);
}

fn model_exchange(model: usize) -> Sim {
    let mut sim = Sim::new(model, Interface::ModelExchange);
    set_reals(&mut sim, &[vr::PUMP_SPEED], &[151.42476590302803]).unwrap();
    sim.initialize().unwrap();
    sim
}

fn states_of(sim: &mut Sim) -> Vec<f64> {
    let mut x = vec![0.0; sim.state_count()];
    sim.continuous_states(&mut x).unwrap();
    x
}

fn derivatives_of(sim: &mut Sim) -> Vec<f64> {
    let mut dx = vec![0.0; sim.state_count()];
    sim.derivatives(&mut dx).unwrap();
    dx
}

/// The traditional FMU's swash plate follows a continuous command, which
/// an importer may set between events and then move time back past
/// (a rejected step, a root search): the lag is a state of its own, so
/// nothing is extrapolated backwards. (Before, pump_flow read 0.2975 m3/s
/// here, 400 times full flow, and the state was refused when serialized.)
#[test]
fn model_exchange_time_may_move_back_past_a_continuous_input_change() {
    let mut sim = model_exchange(VARIABLE);
    let x = states_of(&mut sim);
    let y_d = NX + NQ;
    assert_eq!(x.len(), y_d + 1, "p_p, p_s, w_s, Q_z, the energies, y_d");
    assert_eq!(x[y_d], 1.0);
    sim.set_time(0.3).unwrap();
    let at_03 = derivatives_of(&mut sim);
    sim.set_time(0.5).unwrap();
    set_reals(&mut sim, &[vr::DISPLACEMENT_COMMAND], &[0.0]).unwrap();
    let _ = derivatives_of(&mut sim);
    sim.set_time(0.3).unwrap();
    let flow = read(&mut sim, vr::PUMP_FLOW);
    let full = 151.42476590302803 * sim.model.params.max_displacement;
    assert!((0.0..=full * (1.0 + 1e-12)).contains(&flow), "{flow}");
    assert!((flow - full).abs() < 1e-12 * full, "y_d is still 1: {flow}");
    let back = derivatives_of(&mut sim);
    // Only the swash plate's rate moved: it now heads for 0.
    assert_eq!(&back[..y_d], &at_03[..y_d]);
    assert_eq!(back[y_d], -1.0 / 0.05);
    let snap = Snapshot {
        component: Component::Transmission(sim),
        mode: Mode::ContinuousTimeMode,
        last_successful_time: 0.0,
    };
    deserialize::<Component>(&serialize(&snap).unwrap(), VARIABLE).unwrap();
}

/// The digital FMU's on/off commands change only at events; a continuous
/// input set between them must not re-reference the valves' lag, so time
/// may move back to any point after the last event.
#[test]
fn model_exchange_time_may_move_back_after_a_continuous_input_change_digital() {
    let mut sim = model_exchange(DIGITAL);
    assert_eq!(sim.state_count(), NX + NQ);
    set_booleans(&mut sim, &[vr::PUMP4_ON], &[false]).unwrap();
    sim.update_discrete_states().unwrap();
    sim.set_time(0.01).unwrap();
    let at_001 = derivatives_of(&mut sim);
    sim.set_time(0.02).unwrap();
    set_reals(&mut sim, &[vr::VALVE_OPENING], &[0.9]).unwrap();
    let _ = derivatives_of(&mut sim);
    set_reals(&mut sim, &[vr::VALVE_OPENING], &[1.0]).unwrap();
    sim.set_time(0.01).unwrap();
    assert_eq!(derivatives_of(&mut sim), at_001);
    let snap = Snapshot {
        component: Component::Transmission(sim),
        mode: Mode::ContinuousTimeMode,
        last_successful_time: 0.0,
    };
    deserialize::<Component>(&serialize(&snap).unwrap(), DIGITAL).unwrap();
}

/// A pump command set in continuous-time mode (which FMI 2.0 does not
/// allow, and fmpy does) waits for an event iteration, and the next
/// completed integrator step asks for it.
#[test]
fn model_exchange_a_command_set_between_events_asks_for_one() {
    let mut sim = model_exchange(DIGITAL);
    sim.set_time(0.1).unwrap();
    assert!(!sim.event_pending());
    let before = read(&mut sim, vr::PUMP_FLOW);
    set_booleans(&mut sim, &[vr::PUMP4_ON], &[false]).unwrap();
    assert_eq!(read(&mut sim, vr::PUMP_FLOW), before, "not yet in force");
    assert!(sim.event_pending());
    sim.update_discrete_states().unwrap();
    assert!(!sim.event_pending());
    sim.set_time(0.2).unwrap();
    assert!(read(&mut sim, vr::PUMP_FLOW) < before);
}

/// A clock set back past the event that switched a pump off finds the
/// valves where they stood at that event, not the closed form run
/// backwards (which left [0, 1]: 1.35 times the full flow at 10 ms before).
#[test]
fn model_exchange_time_set_back_past_a_switching_event_holds_the_valves() {
    let mut sim = model_exchange(DIGITAL);
    sim.set_time(0.02).unwrap();
    let before = read(&mut sim, vr::PUMP_FLOW);
    set_booleans(&mut sim, &[vr::PUMP4_ON], &[false]).unwrap();
    sim.update_discrete_states().unwrap();
    for t in [0.01, 0.019, 0.02] {
        sim.set_time(t).unwrap();
        let flow = read(&mut sim, vr::PUMP_FLOW);
        assert!(
            (flow - before).abs() <= 1e-12 * before,
            "{t}: {flow} {before}"
        );
    }
    sim.set_time(0.03).unwrap();
    assert!(read(&mut sim, vr::PUMP_FLOW) < before);
}

/// An indicator switched early, just short of zero and heading for its
/// forbidden side, leaves the new mode's indicator just beyond zero and
/// heading back: that is no contradiction, or the mode would switch back
/// at the next check and again at the crossing.
#[test]
fn model_exchange_an_early_switch_is_not_switched_back() {
    let mut sim = model_exchange(DIGITAL);
    let mut x = states_of(&mut sim);
    x[1] = 2e7;
    sim.set_continuous_states(&x).unwrap();
    sim.update_discrete_states().unwrap();
    assert!(!sim.modes.motion.stuck());
    // The motor line 2e-9 of its indicator's scale above tank pressure,
    // falling: the motor turns at 50 rad/s and the pump line feeds little.
    x[0] = 1e5;
    x[1] = 2e-3;
    x[WS] = 50.0;
    sim.set_continuous_states(&x).unwrap();
    assert!(derivatives_of(&mut sim)[1] < 0.0);
    assert!(!sim.event_pending());
    let u = sim.update_discrete_states().unwrap();
    assert!(u.modes_changed && sim.modes.makeup_s);
    assert!(
        !sim.event_pending(),
        "the early switch counts as contradicted"
    );
    let u = sim.update_discrete_states().unwrap();
    assert!(!u.modes_changed && sim.modes.makeup_s);
}

/// The event iteration is a fixed point (FMI 2.0, 3.1): a shaft that
/// breaks away just short of its root (as an importer's root finder
/// leaves it, the torque still rising to the load) starts at w_s = 0 with
/// a tiny deceleration, and repeating the iteration at that instant must
/// not stick it again, nor break it away after that.
#[test]
fn model_exchange_a_break_away_just_short_of_its_root_is_not_undone() {
    use crate::model::transmission::NE;
    let mut sim = model_exchange(DIGITAL);
    let mut x = states_of(&mut sim);
    x[0] = 2e7;
    let shaft = |sim: &mut Sim, x: &[f64]| {
        sim.set_continuous_states(x).unwrap();
        let mut g = [0.0; NE];
        sim.event_indicators(&mut g).unwrap();
        g[0]
    };
    let (mut lo, mut hi) = (0.0, 2e7);
    for _ in 0..200 {
        x[1] = 0.5 * (lo + hi);
        if shaft(&mut sim, &x) < 0.0 {
            lo = x[1];
        } else {
            hi = x[1];
        }
    }
    x[1] = lo;
    let g = shaft(&mut sim, &x);
    assert!((-1e-9..0.0).contains(&g), "{g}");
    assert!(sim.modes.motion.stuck());
    assert!(derivatives_of(&mut sim)[1] > 0.0, "the torque rises");
    let u = sim.update_discrete_states().unwrap();
    assert!(u.modes_changed && sim.modes.motion == Motion::Forward);
    let dw = derivatives_of(&mut sim)[WS];
    assert!(dw < 0.0 && dw > -1e-3, "it starts decelerating: {dw}");
    for pass in 0..3 {
        let u = sim.update_discrete_states().unwrap();
        assert!(
            !u.modes_changed && !u.values_changed && sim.modes.motion == Motion::Forward,
            "pass {pass}: {:?}",
            sim.modes.motion
        );
    }
    assert!(!sim.event_pending());
    // An input set at that instant is judged anew: a load beyond the
    // torque sticks the shaft again.
    set_reals(&mut sim, &[vr::LOAD_TORQUE], &[200.0]).unwrap();
    let u = sim.update_discrete_states().unwrap();
    assert!(u.modes_changed && sim.modes.motion.stuck());
}

/// A stuck shaft that a continuous input carries across its break-away,
/// as a coupled drivetrain's torque does: the importer stops just past
/// the root, far inside 1e-7 of zero, where the states do not move the
/// indicator at all. The torque's motion over the last accepted step says
/// where it heads, and the shaft breaks away at this event (held, the
/// indicator's rate would be 0, and the shaft would break away only at
/// some later step, once its excess had grown past 1e-9).
#[test]
fn model_exchange_an_input_carries_a_stuck_shaft_across_its_break_away() {
    let mut sim = model_exchange(DIGITAL);
    let pumps = [vr::PUMP1_ON, vr::PUMP2_ON, vr::PUMP3_ON, vr::PUMP4_ON];
    set_booleans(&mut sim, &pumps, &[false; 4]).unwrap();
    set_reals(&mut sim, &[vr::EXTERNAL_TORQUE], &[-40.0]).unwrap();
    sim.update_discrete_states().unwrap();
    // At rest with both lines at tank pressure, long after the pumps'
    // valves shut: no state moves.
    sim.set_time(10.0).unwrap();
    let mut x = states_of(&mut sim);
    x[..NX].fill(0.0);
    sim.set_continuous_states(&x).unwrap();
    assert!(!sim.event_pending());
    assert!(sim.modes.motion.stuck());
    let d = derivatives_of(&mut sim);
    assert!(d[..NX].iter().all(|&d| d == 0.0), "{d:?}");
    // An accepted step over which the torque grew by 10 N.m backwards.
    sim.set_time(10.01).unwrap();
    set_reals(&mut sim, &[vr::EXTERNAL_TORQUE], &[-50.0]).unwrap();
    assert!(!sim.event_pending());
    // The root: 1e-9 N.m beyond the 60 N.m load.
    sim.set_time(10.0101).unwrap();
    set_reals(&mut sim, &[vr::EXTERNAL_TORQUE], &[-60.000000001]).unwrap();
    let mut g = [0.0; crate::model::transmission::NE];
    sim.event_indicators(&mut g).unwrap();
    assert!(g[0] > 0.0 && g[0] < 1e-9, "{}", g[0]);
    let u = sim.update_discrete_states().unwrap();
    assert!(
        u.modes_changed && sim.modes.motion == Motion::Backward,
        "{:?}",
        sim.modes.motion
    );
}

/// A state whose event indicators are not finite (a shaft twist near the
/// largest double on its spring) gives an error, never infinities with
/// fmi2OK.
#[test]
fn model_exchange_non_finite_event_indicators_are_refused() {
    use super::component::DrivetrainSimulation;
    use crate::model::drivetrain::NE;
    let mut sim = DrivetrainSimulation::new(
        model_of(crate::variables::ModelKind::Drivetrain),
        Interface::ModelExchange,
    );
    sim.initialize().unwrap();
    let mut x = vec![0.0; sim.state_count()];
    sim.continuous_states(&mut x).unwrap();
    x[0] = 1.7e308;
    sim.set_continuous_states(&x).unwrap();
    let mut g = [0.0; NE];
    let e = sim.event_indicators(&mut g).unwrap_err();
    assert!(e.contains("not finite"), "{e}");
}

/// Event iteration: a shaft at rest with more than its load on it breaks
/// away in the event mode that follows; one that reaches rest with less
/// sticks, its speed set to exactly 0.
#[test]
fn model_exchange_event_iteration_switches_the_stiction_mode() {
    let mut sim = model_exchange(DIGITAL);
    assert!(sim.modes.motion.stuck());
    let mut x = states_of(&mut sim);
    x[1] = 2e7; // q_s p_s = 95 N.m > 60 N.m
    sim.set_continuous_states(&x).unwrap();
    assert!(sim.event_pending());
    let u = sim.update_discrete_states().unwrap();
    assert!(u.modes_changed && !sim.modes.motion.stuck());
    x[1] = 1e6; // 4.8 N.m
    x[WS] = -1e-6;
    sim.set_continuous_states(&x).unwrap();
    assert!(sim.event_pending());
    let u = sim.update_discrete_states().unwrap();
    assert!(u.modes_changed && u.values_changed && sim.modes.motion.stuck());
    assert_eq!(states_of(&mut sim)[WS], 0.0);
}

/// The nominals an importer reads (the table's, as modelDescription.xml
/// declares them) are the scales the FMU's own integrator works with.
#[test]
fn the_declared_nominals_are_the_integrators_scales() {
    use super::component::DrivetrainSimulation;
    use crate::model::{drivetrain::Drivetrain, transmission::Transmission, Physics};
    use crate::variables::ModelKind;
    fn check<P: Physics<N, Q, E>, const N: usize, const Q: usize, const E: usize>(
        nominals: &[f64],
    ) {
        assert_eq!(&nominals[..N], &P::STATE_SCALE);
        assert_eq!(&nominals[N..N + Q], &P::QUADRATURE_SCALE);
        assert!(nominals[N + Q..].iter().all(|&n| n == 1.0), "{nominals:?}");
    }
    for model in [DIGITAL, VARIABLE] {
        let sim = model_exchange(model);
        let mut n = vec![0.0; sim.state_count()];
        sim.nominals(&mut n).unwrap();
        check::<Transmission, NX, NQ, { crate::model::transmission::NE }>(&n);
    }
    let drivetrain = model_of(ModelKind::Drivetrain);
    let sim = DrivetrainSimulation::new(drivetrain, Interface::ModelExchange);
    let mut n = vec![0.0; sim.state_count()];
    sim.nominals(&mut n).unwrap();
    use crate::model::drivetrain as d;
    check::<Drivetrain, { d::NX }, { d::NQ }, { d::NE }>(&n);
}

/// With an ideal swash plate (T_d = 0) the traditional FMU's 18th state is
/// no lag, but it is still the importer's `displacement`: it reads the
/// commanded fraction, as the variable does, whatever the importer sets.
#[test]
fn model_exchange_an_ideal_swash_plates_state_is_its_command() {
    let mut sim = Sim::new(VARIABLE, Interface::ModelExchange);
    set_reals(&mut sim, &[vr::PUMP_SPEED], &[151.42476590302803]).unwrap();
    set_reals(&mut sim, &[vr::DISPLACEMENT_TIME_CONSTANT], &[0.0]).unwrap();
    sim.initialize().unwrap();
    set_reals(&mut sim, &[vr::DISPLACEMENT_COMMAND], &[0.5]).unwrap();
    let mut x = states_of(&mut sim);
    let y = x.len() - 1;
    assert_eq!((x[y], read(&mut sim, vr::DISPLACEMENT)), (0.5, 0.5));
    assert_eq!(derivatives_of(&mut sim)[y], 0.0);
    x[y] = 1.0;
    sim.set_continuous_states(&x).unwrap();
    assert_eq!(states_of(&mut sim)[y], 0.5);
    assert_eq!(read(&mut sim, vr::DISPLACEMENT), 0.5);
}

/// Stuck wheels on the flat hold a wound-up shaft alike whichever way it is
/// wound: the gearbox's friction (which the break-away test counts) grows
/// with |T_s|, not T_s. (A mutant that took T_s as it is, for a shaft wound
/// backwards, survived every test but the 10-minute soak.)
#[test]
fn stuck_wheels_break_away_alike_either_way() {
    use super::component::DrivetrainSimulation;
    use crate::model::drivetrain::{EV_WHEELS, NE, TH};
    use crate::variables::drivetrain::vr as dvr;
    use crate::variables::ModelKind;
    let model = model_of(ModelKind::Drivetrain);
    let indicator = |efficiency: f64, twist: f64| {
        let mut sim = DrivetrainSimulation::new(model, Interface::ModelExchange);
        set_reals(&mut sim, &[dvr::GEAR_EFFICIENCY], &[efficiency]).unwrap();
        sim.initialize().unwrap();
        assert!(sim.modes.wheels.stuck());
        let mut x = vec![0.0; sim.state_count()];
        sim.continuous_states(&mut x).unwrap();
        x[TH] = twist;
        sim.set_continuous_states(&x).unwrap();
        let mut g = [0.0; NE];
        sim.event_indicators(&mut g).unwrap();
        g[EV_WHEELS]
    };
    for twist in [0.05, 0.5, 2.0] {
        let forwards = indicator(0.95, twist);
        assert_eq!(forwards, indicator(0.95, -twist), "twist {twist}");
        assert!(forwards < indicator(1.0, twist), "no gear friction counted");
    }
}

/// An importer that locates events coarsely, or not at all, stops past a
/// shaft's zero crossing: however far past, the shaft reached rest, and
/// with less than its load on it, it sticks. (It used to reverse beyond
/// 1e-5 rad/s past zero, so a fixed-step importer saw it chatter.)
#[test]
fn model_exchange_a_shaft_stopped_past_its_zero_crossing_sticks() {
    use crate::model::shaft::Motion;
    for past in [1e-6, 2e-5, 1e-3, 0.1] {
        let mut sim = model_exchange(DIGITAL);
        let mut x = states_of(&mut sim);
        x[1] = 2e7;
        sim.set_continuous_states(&x).unwrap();
        sim.update_discrete_states().unwrap();
        assert_eq!(sim.modes.motion, Motion::Forward);
        x[1] = 2e6; // q_s p_s = 9.5 N.m, below the 60 N.m load
        x[WS] = -past;
        sim.set_continuous_states(&x).unwrap();
        assert!(sim.event_pending());
        let u = sim.update_discrete_states().unwrap();
        assert!(u.values_changed && sim.modes.motion.stuck(), "{past}");
        assert_eq!(states_of(&mut sim)[WS], 0.0);
    }
}

/// The drivetrain's wheels alike: braked to rest past zero, they stick.
#[test]
fn model_exchange_wheels_stopped_past_their_zero_crossing_stick() {
    use super::component::DrivetrainSimulation;
    use crate::model::drivetrain::WW;
    use crate::model::shaft::Motion;
    use crate::variables::drivetrain::vr as dvr;
    use crate::variables::ModelKind;
    let model = model_of(ModelKind::Drivetrain);
    for past in [1e-6, 1e-3, 0.1] {
        let mut sim = DrivetrainSimulation::new(model, Interface::ModelExchange);
        set_reals(&mut sim, &[dvr::INITIAL_VEHICLE_SPEED], &[1.0]).unwrap();
        sim.initialize().unwrap();
        assert_eq!(sim.modes.wheels, Motion::Forward);
        set_reals(&mut sim, &[dvr::BRAKE_COMMAND], &[1.0]).unwrap();
        let mut x = vec![0.0; sim.state_count()];
        sim.continuous_states(&mut x).unwrap();
        x[WW] = -past;
        sim.set_continuous_states(&x).unwrap();
        assert!(sim.event_pending());
        sim.update_discrete_states().unwrap();
        assert!(sim.modes.wheels.stuck(), "{past}");
        sim.continuous_states(&mut x).unwrap();
        assert_eq!(x[WW], 0.0);
    }
}

/// A free shaft (no load, no Coulomb friction of its own) is not watched,
/// so its direction mode may be stale: turning backwards under a
/// `Forward` mode. A load set then resists the way it turns, in both
/// interfaces, and the shaft is not stopped.
#[test]
fn a_free_shaft_takes_its_direction_before_a_load_resists_it() {
    use crate::model::shaft::Motion;
    // Model Exchange: the importer's state turns backwards.
    let mut sim = model_exchange(DIGITAL);
    set_reals(&mut sim, &[vr::LOAD_TORQUE], &[0.0]).unwrap();
    let mut x = states_of(&mut sim);
    x[1] = 2e7;
    sim.set_continuous_states(&x).unwrap();
    sim.update_discrete_states().unwrap();
    assert_eq!(sim.modes.motion, Motion::Forward);
    x[1] = 1e6;
    x[WS] = -5.0;
    sim.set_continuous_states(&x).unwrap();
    assert!(!sim.event_pending(), "a free shaft's speed is not watched");
    let free = derivatives_of(&mut sim)[WS];
    set_reals(&mut sim, &[vr::LOAD_TORQUE], &[60.0]).unwrap();
    let loaded = derivatives_of(&mut sim)[WS];
    assert_eq!(sim.modes.motion, Motion::Backward);
    assert!(
        loaded > free,
        "the load drives it on backwards: {loaded} {free}"
    );
    assert!(!sim.event_pending());
    assert_eq!(states_of(&mut sim)[WS], -5.0);
    // Co-Simulation: driven forwards, then backwards by the shaft port
    // with nothing resisting, then loaded.
    let mut sim = started(DIGITAL);
    set_reals(&mut sim, &[vr::LOAD_TORQUE], &[0.0]).unwrap();
    let mut t = 0.0;
    while read(&mut sim, vr::MOTOR_SPEED) < 20.0 {
        sim.do_step(t, 1e-3).unwrap();
        t += 1e-3;
        assert!(t < 1.0);
    }
    set_reals(&mut sim, &[vr::PUMP_SPEED], &[0.0]).unwrap();
    set_reals(&mut sim, &[vr::EXTERNAL_TORQUE], &[-200.0]).unwrap();
    while read(&mut sim, vr::MOTOR_SPEED) > -5.0 {
        sim.do_step(t, 1e-3).unwrap();
        t += 1e-3;
        assert!(t < 2.0);
    }
    let turning = read(&mut sim, vr::MOTOR_SPEED);
    assert_eq!(
        sim.modes.motion,
        Motion::Forward,
        "stale, as nothing resisted it"
    );
    set_reals(&mut sim, &[vr::LOAD_TORQUE], &[60.0]).unwrap();
    sim.do_step(t, 1e-6).unwrap();
    assert_eq!(sim.modes.motion, Motion::Backward);
    let after = read(&mut sim, vr::MOTOR_SPEED);
    assert!(after < 0.9 * turning, "not stopped: {after} from {turning}");
}

/// `wheel_speed` is a state and an output: in Model Exchange it reads what
/// the importer set, stuck wheels too (their dynamics take it as 0), as
/// the transmission's `motor_speed` does.
#[test]
fn model_exchange_a_state_that_is_an_output_reads_as_set() {
    use super::component::DrivetrainSimulation;
    use crate::model::drivetrain::WW;
    use crate::variables::drivetrain::vr as dvr;
    use crate::variables::ModelKind;
    let mut sim =
        DrivetrainSimulation::new(model_of(ModelKind::Drivetrain), Interface::ModelExchange);
    sim.initialize().unwrap();
    assert!(sim.modes.wheels.stuck());
    let mut x = vec![0.0; sim.state_count()];
    sim.continuous_states(&mut x).unwrap();
    x[WW] = 0.02;
    sim.set_continuous_states(&x).unwrap();
    let mut out = [0.0];
    get_reals(&mut sim, &[dvr::WHEEL_SPEED], &mut out).unwrap();
    assert_eq!(out[0], 0.02);
    let mut t = Sim::new(DIGITAL, Interface::ModelExchange);
    t.initialize().unwrap();
    assert!(t.modes.motion.stuck());
    let mut x = states_of(&mut t);
    x[WS] = 0.02;
    t.set_continuous_states(&x).unwrap();
    assert_eq!(read(&mut t, vr::MOTOR_SPEED), 0.02);
}

/// An input derivative set before the first step ramps that step, whether
/// or not an output was read in between, and only that one: a later set
/// of another input must not bring it back.
#[test]
fn an_input_rate_set_in_initialization_survives_a_read_and_ends_with_its_step() {
    let run = |read_first: bool| {
        let mut sim = Sim::new(DIGITAL, Interface::CoSimulation);
        set_reals(&mut sim, &[vr::PUMP_SPEED], &[151.42476590302803]).unwrap();
        sim.set_input_derivative(vr::PUMP_SPEED, 1, 100.0).unwrap();
        if read_first {
            read(&mut sim, vr::MOTOR_SPEED);
        }
        sim.initialize().unwrap();
        sim.do_step(0.0, 1e-2).unwrap();
        let after_first = read(&mut sim, vr::PUMP_SPEED);
        let load = read(&mut sim, vr::LOAD_TORQUE);
        set_reals(&mut sim, &[vr::LOAD_TORQUE], &[load]).unwrap();
        sim.do_step(1e-2, 1e-2).unwrap();
        (after_first, read(&mut sim, vr::PUMP_SPEED))
    };
    let ramped = 151.42476590302803 + 100.0 * 1e-2;
    for read_first in [false, true] {
        let (first, second) = run(read_first);
        assert!((first - ramped).abs() < 1e-9, "{read_first}: {first}");
        assert_eq!(second, first, "{read_first}: the rate came back");
    }
}

/// At a large start time a step of one period takes one sample: the
/// rounding slack must not reach a sample ahead (1e-9 |t| is a whole
/// 10 ms period at 1e7 s). A step too small to move the time is refused.
#[test]
fn a_controller_far_from_time_zero_samples_once_a_period() {
    use super::sampled::SampledSimulation;
    use crate::variables::ModelKind;
    let model = model_of(ModelKind::DriveController);
    for start in [0.0, 1e3, 1e7, 1e9, 1e12] {
        let mut c = SampledSimulation::new(model);
        c.setup(Some(1e-6), start, None).unwrap();
        c.initialize().unwrap();
        let period = c.params.sample_period;
        for k in 1..=3 {
            c.do_step(c.time, period).unwrap();
            assert_eq!(c.samples, 1 + k, "start {start}, step {k}");
        }
        let before = c.clone();
        let e = c.do_step(c.time, 1e-300).unwrap_err();
        assert!(e.reason.contains("too small"), "{}", e.reason);
        assert_eq!(c, before);
    }
}

/// The start-up from start time `t0`: the simulation `steps` ms in, and every
/// switching's indicator and time (less t0) on the way.
fn startup_from(t0: f64, steps: usize) -> (Sim, Vec<(usize, f64)>) {
    let mut sim = Sim::new(DIGITAL, Interface::CoSimulation);
    sim.setup(Some(1e-6), t0, None).unwrap();
    set_reals(&mut sim, &[vr::PUMP_SPEED], &[151.42476590302803]).unwrap();
    sim.initialize().unwrap();
    let mut events = Vec::new();
    for k in 0..steps {
        sim.do_step(t0 + k as f64 * 1e-3, 1e-3).unwrap();
        let e = sim.events;
        events.extend(e.first[..e.count.min(8)].iter().map(|&(i, t)| (i, t - t0)));
    }
    (sim, events)
}

/// Far from t = 0 a switching is where it is near it, to the time's
/// rounding: a step to it is taken unless it is a few rounding steps
/// away (1e-13 |t| put the relief valve's reseating 47.5 us early at 1e9).
#[test]
fn switchings_far_from_time_zero_are_where_they_are_near_it() {
    let (_, near) = startup_from(0.0, 30);
    assert!(near.len() >= 2, "{near:?}");
    for t0 in [1e6, 5e8, 1e9] {
        let (_, far) = startup_from(t0, 30);
        assert_eq!(far.len(), near.len(), "t0 = {t0}: {far:?} against {near:?}");
        for (a, b) in far.iter().zip(&near) {
            assert_eq!(a.0, b.0, "t0 = {t0}");
            assert!((a.1 - b.1).abs() < 4e-6, "t0 = {t0}: {a:?} against {b:?}");
        }
    }
}

/// An output that is not a state has the same derivative far from t = 0 as
/// near it: its difference step does not grow with the time (1e-7 |t| was
/// 0.1 s at 1e6 and missed valve_flow's slope by a quarter).
#[test]
fn output_derivatives_far_from_time_zero_are_those_near_it() {
    let slopes = |t0: f64| {
        let (mut sim, _) = startup_from(t0, 10);
        [vr::VALVE_FLOW, vr::RELIEF_FLOW, vr::EFFICIENCY]
            .map(|v| sim.output_derivative(v, 1).unwrap())
    };
    let near = slopes(0.0);
    assert!(near.iter().all(|d| d.abs() > 1e-6), "{near:?}");
    for t0 in [1e3, 1e6, 1e9] {
        for (a, b) in slopes(t0).iter().zip(&near) {
            assert!(
                (a - b).abs() <= 1e-3 * b.abs().max(1e-9),
                "t0 = {t0}: {a} against {b}"
            );
        }
    }
}

/// A communication point off by a good part of the step is refused far
/// from t = 0 as near it (1e-9 |t| let one 0.9 ms off pass at 1e6), while a
/// master's rounding passes.
#[test]
fn a_communication_point_off_by_part_of_a_step_is_refused_far_from_time_zero() {
    for t0 in [0.0, 1e6, 1e9] {
        let (mut sim, _) = startup_from(t0, 30);
        let now = sim.time;
        let e = sim.do_step(now + 0.9e-3, 1e-3).unwrap_err();
        assert!(
            e.reason.contains("does not match"),
            "t0 = {t0}: {}",
            e.reason
        );
        let e = sim.do_step(now - 0.9e-3, 1e-3).unwrap_err();
        assert!(
            e.reason.contains("does not match"),
            "t0 = {t0}: {}",
            e.reason
        );
        assert_eq!(sim.time, now);
        let rounded = now + 2.0 * (now.next_up() - now);
        sim.do_step(rounded, 1e-3).unwrap();
    }
}

/// A step whose states stay finite but whose energy integrals overflow
/// (1e306 s of a drivetrain at rest) is not accepted: the step fails and
/// the state stays at its communication point.
#[test]
fn a_step_whose_integrals_overflow_is_not_accepted() {
    use super::component::DrivetrainSimulation;
    use crate::variables::drivetrain::vr as dvr;
    let mut sim = DrivetrainSimulation::new(
        model_of(crate::variables::ModelKind::Drivetrain),
        Interface::CoSimulation,
    );
    sim.initialize().unwrap();
    set_reals(&mut sim, &[dvr::MOTOR_SPEED], &[100.0]).unwrap();
    for k in 0..2000 {
        sim.do_step(k as f64 * 1e-3, 1e-3).unwrap();
    }
    let watched = [dvr::VEHICLE_SPEED, dvr::DISTANCE, dvr::E_IN, dvr::E_ROLLING];
    let mut values = [[0.0; 4]; 2];
    get_reals(&mut sim, &watched, &mut values[0]).unwrap();
    let t = sim.time;
    match sim.do_step(t, 1e306) {
        Err(e) => {
            assert_eq!(e.kind, FailureKind::Integration, "{}", e.reason);
            assert_eq!(sim.time, t);
            get_reals(&mut sim, &watched, &mut values[1]).unwrap();
            assert_eq!(values[1], values[0]);
        }
        Ok(()) => {
            get_reals(&mut sim, &watched, &mut values[1]).unwrap();
            assert!(values[1].iter().all(|v| v.is_finite()), "{values:?}");
        }
    }
}

/// Co-Simulation's directional derivatives of the traditional transmission
/// by its swash plate's position, and of the position's rate, are Model
/// Exchange's: the position lags its command in both, in closed form here
/// (they were 0 with fmi2OK).
#[test]
fn a_lagging_swash_plate_has_its_partial_derivatives_in_co_simulation() {
    let mut sim = started(VARIABLE);
    set_reals(&mut sim, &[vr::DISPLACEMENT_COMMAND], &[0.6]).unwrap();
    for k in 0..20 {
        sim.do_step(k as f64 * 1e-3, 1e-3).unwrap();
    }
    set_reals(&mut sim, &[vr::DISPLACEMENT_COMMAND], &[0.3]).unwrap();
    for k in 20..30 {
        sim.do_step(k as f64 * 1e-3, 1e-3).unwrap();
    }
    let lag = read(&mut sim, vr::DISPLACEMENT_TIME_CONSTANT);
    assert!(lag > 0.0);
    let dd = |sim: &mut Sim, unknown: u32, known: u32| {
        let mut out = [0.0];
        sim.directional_derivative(&[unknown], &[known], &[1.0], &mut out)
            .unwrap();
        out[0]
    };
    let by_command = dd(&mut sim, vr::DER_DISPLACEMENT, vr::DISPLACEMENT_COMMAND);
    let by_position = dd(&mut sim, vr::DER_DISPLACEMENT, vr::DISPLACEMENT);
    assert!((by_command - 1.0 / lag).abs() < 1e-12 / lag, "{by_command}");
    assert!(
        (by_position + 1.0 / lag).abs() < 1e-12 / lag,
        "{by_position}"
    );
    // The flow follows the position: w_p D_max.
    let speed = read(&mut sim, vr::PUMP_SPEED);
    let d_max = read(&mut sim, vr::MAX_DISPLACEMENT);
    let flow = dd(&mut sim, vr::PUMP_FLOW, vr::DISPLACEMENT);
    assert!(
        (flow - speed * d_max).abs() < 1e-9 * speed * d_max,
        "{flow}"
    );
}

/// A switching that chatters is named, as a Co-Simulation user knows it,
/// not only by its indicator's number (the message said "event indicator
/// 0 keeps switching").
#[test]
fn a_chattering_switching_is_named() {
    use crate::solver::SolverError;
    let e = SolverError::Chattering {
        t: 2.5,
        indicator: 0,
    };
    let m = Sim::describe_failure(&e);
    assert!(
        m.contains("the motor stiction switching (event indicator 0)") && m.contains("2.5"),
        "{m}"
    );
    let other = SolverError::TooManySteps { t: 1.0 };
    assert_eq!(Sim::describe_failure(&other), other.to_string());
}

/// A flat output's one-sided slope is 0 exactly, as a running maximum's
/// must be while its pressure falls (4 f1 - 3 f0 - f2 gave rounding steps
/// of 1e7 Pa over 2e-7 s, up to +-0.04 Pa/s, negative among them); and the
/// slope is still exact for a quadratic.
#[test]
fn a_flat_output_has_slope_zero_exactly() {
    use super::one_sided_slope;
    for k in 0..50 {
        let c = 1.2e7 + k as f64 * 0.37;
        for h in [1e-7, -1e-7, 1e-3] {
            assert_eq!(one_sided_slope(c, c, c, h), 0.0, "{c} {h}");
        }
    }
    let f = |t: f64| 3.0 + 2.0 * t - 5.0 * t * t;
    let h = 0.25;
    assert!((one_sided_slope(f(0.0), f(h), f(2.0 * h), h) - 2.0).abs() < 1e-14);
}
