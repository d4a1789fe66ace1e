"""The drivetrain (docs/Drivetrain.md), driven by fmpy, against its
independent scipy reference (tests/reference/drivetrain.py: Radau with
located events, tests/reference/drivetrain_<name>.csv from
tests/drivetrain_scenarios.json), in Co-Simulation and as Model Exchange
under fmpy's CVode; its energy balance, its outputs as the documented
functions of its state, a non-finite motor speed refused, the wheels'
stiction on a grade, the output derivatives. (The FMI contract tests of
test_fmi_calls, test_robustness, test_model_exchange and
test_model_description run for it too.)"""


import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Error

import harness
from test_fmi_calls import _derivative_calls, status_of

MODEL = harness.MODELS[harness.DRIVETRAIN]
OUTPUTS = harness.real_outputs(MODEL.fmu)
NAMES = harness.drivetrain_scenario_names()
LOSSES = ["E_damper", "E_gear", "E_rolling", "E_brake", "E_grade"]
G = 9.80665

_cs, _me = {}, {}


def reference(name):
    return harness.load_reference(f"drivetrain_{name}")


def run(name):
    """The scenario in Co-Simulation at 1 ms steps (written to DHT_TRACES
    for the second importer, tests/fmi_import, which must agree)."""
    if name not in _cs:
        _cs[name] = harness.simulate(harness.drivetrain_scenario(name), OUTPUTS)
        harness.save_trace(_cs[name], OUTPUTS, f"fmpy_drivetrain_{name}")
    return _cs[name]


def run_me(name):
    if name not in _me:
        _me[name] = harness.simulate_me(harness.drivetrain_scenario(name), OUTPUTS)
    return _me[name]


def off_the_reference(res, ref, bound=1e-4):
    return [f"{o}: {d:.2e} of range at t = {ref['time'][k]:.3f} s (fmu {res[o][k]:.9g}, reference {ref[o][k]:.9g})"
            for o in OUTPUTS for d, k in [harness.deviation(res, ref, o)] if d > bound]


def test_every_scenario_is_for_the_drivetrain_and_has_a_reference():
    assert set(NAMES) == {"ramp_flat", "brake_grade_rollback", "downhill_overrun", "reversal", "other_vehicle",
                          "free_wheels"}
    for name in NAMES:
        assert harness.drivetrain_scenario(name)["model"] == harness.DRIVETRAIN
        assert set(OUTPUTS) <= set(reference(name)), name


@pytest.mark.parametrize("name", NAMES)
def test_co_simulation_matches_the_reference(name):
    ref = reference(name)
    res = run(name)
    assert len(res["time"]) == len(ref["time"])
    np.testing.assert_allclose(res["time"], ref["time"], atol=1e-9)
    bad = off_the_reference(res, ref)
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("name", NAMES)
def test_cvode_on_the_model_exchange_interface_matches_the_reference(name):
    ref = reference(name)
    bad = off_the_reference(run_me(name), ref)
    assert not bad, "\n".join(bad)


def energy_defect(res):
    """E_in - (E_damper + E_gear + E_rolling + E_brake + E_grade + E_stored(t)
    - E_stored(0)) (docs/Drivetrain.md "Energy accounting"), and the scale it
    is judged against: the sum of the magnitudes of its terms."""
    spent = sum(res[n] for n in LOSSES) + res["E_stored"] - res["E_stored"][0]
    scale = np.abs(res["E_in"]) + sum(np.abs(res[n]) for n in LOSSES) + res["E_stored"] + res["E_stored"][0]
    return res["E_in"] - spent, np.maximum(scale, 1.0)


@pytest.mark.parametrize("name", NAMES)
def test_energy_balance_closes(name):
    # At tolerance 1e-6 the energies are held to about 1e-6 of themselves.
    res = run(name)
    defect, scale = energy_defect(res)
    worst = int(np.argmax(np.abs(defect) / scale))
    assert abs(defect[worst]) <= 1e-5 * scale[worst], (
        f"energy balance defect {defect[worst]:.3e} J at t = {res['time'][worst]:.3f} s")
    # The losses only grow (but for the solver's error, a few nJ here).
    for n in ["E_damper", "E_gear", "E_rolling", "E_brake"]:
        assert np.all(np.diff(res[n]) >= -1e-6 * max(res[n].max(), 1.0)), n
        assert res[n][0] == 0.0, n


@pytest.mark.parametrize("name", NAMES)
def test_energy_balance_closes_in_model_exchange(name):
    # CVode holds each energy integral to its absolute tolerance, rtol times
    # its nominal (10 kJ): at rtol 1e-8 that is 1e-4 J, as much as the bound
    # where a run has only a few J in all (other_vehicle at t = 0.24 s), so
    # this check runs at rtol 1e-9 (1e-5 J): the worst then is 3e-5
    # (other_vehicle), 4e-6 or less in the other scenarios.
    res = harness.simulate_me(harness.drivetrain_scenario(name), OUTPUTS, rtol=1e-9)
    defect, scale = energy_defect(res)
    assert np.max(np.abs(defect) / scale) < 1e-4


@pytest.mark.parametrize("name", NAMES)
def test_the_outputs_are_the_documented_functions_of_the_state(name):
    """docs/Drivetrain.md "Equations": torque_on_motor = -T_s, T_s = k theta
    + c (w_m - i w_w) with the motor speed in force, v = r w_w, the gearbox
    input i w_w, E_stored = J w_w^2/2 + k theta^2/2, J = J_w + m r^2."""
    sc = harness.drivetrain_scenario(name)
    p = {n: float(v.start) for n, v in harness.variables_of(MODEL.fmu).items() if v.causality == "parameter"}
    p.update(sc["parameters"])
    k, c, i, r = p["shaft_stiffness"], p["shaft_damping"], p["gear_ratio"], p["wheel_radius"]
    J = p["wheel_inertia"] + p["vehicle_mass"] * r ** 2
    res = run(name)
    n, sched = harness.input_schedule(sc, 1e-3)
    w_m = np.empty(n + 1)
    cur = sc["inputs"]["motor_speed"]
    for j in range(n + 1):
        cur = sched.get(j, {}).get("motor_speed", cur)
        w_m[j] = cur
    theta, w_w = res["shaft_twist"], res["wheel_speed"]
    np.testing.assert_array_equal(res["torque_on_motor"], -res["shaft_torque"])
    np.testing.assert_allclose(res["shaft_torque"], k * theta + c * (w_m - i * w_w), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(res["vehicle_speed"], r * w_w, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(res["gearbox_input_speed"], i * w_w, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(res["E_stored"], J * w_w ** 2 / 2 + k * theta ** 2 / 2, rtol=1e-12, atol=1e-12)
    assert res["vehicle_speed"][0] == p["initial_vehicle_speed"]
    assert res["shaft_twist"][0] == 0.0 and res["distance"][0] == 0.0


def started_ramp(t_stop, name="ramp_flat", tolerance=None, inst_name="dt"):
    """An instance run through scenario `name` up to t_stop at 1 ms steps,
    with the inputs of t_stop set."""
    sc = harness.drivetrain_scenario(name)
    inst = harness.Instance(MODEL.fmu, name=inst_name)
    f = inst.fmu
    inst.initialize(sc["parameters"], sc["inputs"], tolerance=tolerance)
    _, sched = harness.input_schedule(sc, 1e-3)
    kk = int(round(t_stop / 1e-3))
    for k in range(kk):
        if k in sched:
            inst.set(sched[k])
        f.doStep(k * 1e-3, 1e-3)
    if kk in sched:
        inst.set(sched[kk])
    return inst, kk * 1e-3


def test_a_non_finite_motor_speed_is_refused_and_the_state_kept():
    inst, t = started_ramp(1.5)
    twin, _ = started_ramp(1.5, inst_name="twin")
    f = inst.fmu
    before = inst.outputs()
    w = inst.get(["motor_speed", "road_grade"])
    set_der, _ = _derivative_calls(f)
    for bad in (float("nan"), float("inf"), float("-inf")):
        inst.log.clear()
        assert status_of(lambda: f.setReal([inst.vr("motor_speed")], [bad])) == fmi2Error
        assert "not a finite number" in inst.log.text()
        # With a good value beside it, the whole list is refused.
        assert status_of(lambda: f.setReal([inst.vr("road_grade"), inst.vr("motor_speed")], [0.2, bad])) \
            == fmi2Error
        assert status_of(lambda: set_der([inst.vr("motor_speed")], [1], [bad])) == fmi2Error
        assert inst.get(["motor_speed", "road_grade"]) == w
        assert inst.outputs() == before
    # It goes on exactly as an instance that was never sent them.
    for k in range(200):
        for x in (inst, twin):
            x.fmu.doStep(t + k * 1e-3, 1e-3)
        assert inst.outputs() == twin.outputs()
    inst.free()
    twin.free()


def test_the_wheels_stick_on_a_grade():
    """brake_grade_rollback, on a 10 % grade: the brake holds the vehicle;
    released, it rolls back until the shaft's spring and the wheels'
    stiction (rolling resistance and gear friction as static friction)
    hold it, the motor at rest; the motor turns backwards and it rolls
    down; the brake applied again stops it and holds it."""
    sc = harness.drivetrain_scenario("brake_grade_rollback")
    ref = reference("brake_grade_rollback")
    res = run("brake_grade_rollback")
    t, v = res["time"], res["vehicle_speed"]

    def during(a, b):
        return (t >= a) & (t < b)

    # Held exactly, both by the brake and by the spring: no creep.
    for a, b in [(0.0, 1.0), (1.20, 1.64), (2.64, 3.4)]:
        assert np.all(v[during(a, b)] == 0.0), (a, b)
        assert np.all(res["wheel_speed"][during(a, b)] == 0.0), (a, b)
        assert np.ptp(res["E_grade"][during(a, b)]) == 0.0, (a, b)
        assert np.ptp(res["distance"][during(a, b)]) == 0.0, (a, b)
    # The motor at rest, the spring holds its twist; turning backwards from
    # 1.62 s, it winds the spring up until the wheels break away (1.641 s).
    assert np.ptp(res["shaft_twist"][during(1.20, 1.62)]) <= 1e-15
    assert np.all(np.diff(res["shaft_twist"][during(1.62, 1.64)]) < 0.0)
    # Rolling back in between, as the reference does (stuck where it is).
    assert np.all(v[during(1.01, 1.09)] < 0.0) and np.all(v[during(1.70, 2.6)] < 0.0)
    np.testing.assert_array_equal(v[during(0.0, 3.4)] == 0.0, ref["vehicle_speed"][during(0.0, 3.4)] == 0.0)
    # Held by the spring (1.2-1.64 s): the driving torque at the wheels
    # i T_s - r F_a within the resisting set R_w = R_g + r F_r.
    p = {n: float(v.start) for n, v in harness.variables_of(MODEL.fmu).items() if v.causality == "parameter"}
    i, r, m = p["gear_ratio"], p["wheel_radius"], p["vehicle_mass"]
    s = sc["inputs"]["road_grade"]
    cos_a = 1 / np.sqrt(1 + s * s)
    F_a, F_r = m * G * s * cos_a, p["rolling_resistance"] * m * G * cos_a
    held = during(1.20, 1.64)
    T_s = res["shaft_torque"][held]
    d_w = i * T_s - r * F_a
    R_w = (1 - p["gear_efficiency"]) * i * np.abs(T_s) + r * F_r
    assert np.all(np.abs(d_w) <= R_w)
    # Not by the brake: it is released then, and dissipates nothing.
    assert np.ptp(res["E_brake"][held]) == 0.0
    assert np.all(res["E_grade"][during(1.2, 1.64)] < 0.0)  # it rolled back down a little


# (Once a bug: a switching the integrator located in its look-ahead past
# the communication point was logged and counted, though an input change
# at a later point discarded it; brake_grade_rollback showed it.)


@pytest.mark.parametrize("name", NAMES)
def test_the_logged_events_are_the_references(name):
    """The switchings the FMU logs (debug, logEvents) and counts
    (solver_events) are those of the reference
    (tests/reference/drivetrain_events.json: the located ones and those an
    input change makes at its communication point, a brake released on a
    grade, not those the initial state makes), to 1e-7 s at tolerance
    1e-10, in time order; none logged that does not happen, and each logged
    by the doStep whose step it falls in (an input's by the step that
    starts there)."""
    import json

    events, count = harness.logged_events(harness.drivetrain_scenario(name), MODEL.fmu, tolerance=1e-10)
    every = json.loads((harness.REFERENCE / "drivetrain_events.json").read_text())[name]
    ref = sorted(e["t"] for e in every if e["cause"] == "event" or (e["cause"] == "input" and e["t"] > 0.0))
    # The initial state's shaft torque sign (downhill_overrun: T_s = 0 at
    # the start) is settled in the first step, and logged there; others
    # the initialisation settles without a log line. So a switching logged
    # at t = 0 must be one of the reference's at its initial state, of the
    # same kind, none beyond them.
    at_start = [what for te, _, what in events if te == 0.0]
    kind = {"wheel stiction": "wheel", "sign of the shaft torque": "torque"}
    initial = [e["kind"] for e in every if e["cause"] == "init" and e["t"] == 0.0]
    assert len(at_start) <= len(initial), (at_start, initial)
    for what in at_start:
        assert any(k.startswith(kind[what]) for k in initial), (what, initial)
    located = [e for e in events if e[0] > 0.0]
    times = [e[0] for e in located]
    assert count == len(events)
    assert times == sorted(times), events
    for te, tstep, what in located:
        # Logged by the doStep from tstep, the one whose step it falls in.
        assert tstep - 1e-9 <= te <= tstep + 1e-3 + 1e-9, (te, tstep, what)
    assert len(times) == len(ref), (times, ref)
    np.testing.assert_allclose(times, ref, atol=1e-7)


@pytest.mark.parametrize("t_point", [0.5, 1.1, 1.5, 2.5])
@pytest.mark.parametrize("rate", [0.0, 500.0])
def test_the_output_derivative_of_torque_on_motor_is_its_rate(t_point, rate):
    """fmi2GetRealOutputDerivatives of torque_on_motor (and the shaft
    torque, the vehicle speed) against finite differences of the FMU's own
    trajectory over 10 and 20 us, with the motor speed held or ramping by
    its input derivative (the damper passes the ramp straight to the
    torque: -c times the rate). At tolerance 1e-10, so that the
    differences are not those of the solver's error."""
    outs = ["torque_on_motor", "shaft_torque", "vehicle_speed"]
    inst, t = started_ramp(t_point, tolerance=1e-10)
    f = inst.fmu
    set_der, get_der = _derivative_calls(f)
    h = 1e-5
    s0 = f.getFMUstate()
    y = []
    for j, step in enumerate((None, h, 2 * h)):
        f.setFMUstate(s0)
        if rate:
            set_der([inst.vr("motor_speed")], [1], [rate])
        if j == 0:
            d = np.array(get_der([inst.vr(o) for o in outs], [1] * len(outs)))
        else:
            f.doStep(t, step)
        y.append(np.array(inst.get(outs)))
    fd = (-3 * y[0] + 4 * y[1] - y[2]) / (2 * h)
    assert d[0] == -d[1]
    np.testing.assert_allclose(d[:2], fd[:2], rtol=1e-5)
    np.testing.assert_allclose(d[2], fd[2], rtol=1e-4)
    if rate:
        f.setFMUstate(s0)
        (d0,) = get_der([inst.vr("torque_on_motor")], [1])
        c = float(inst.var("shaft_damping").start)
        assert d[0] - d0 == pytest.approx(-c * rate, rel=1e-8)
    f.freeFMUstate(s0)
    inst.free()


def test_output_derivatives_are_refused_beyond_the_first_order():
    inst, _ = started_ramp(0.5)
    _, get_der = _derivative_calls(inst.fmu)
    with pytest.raises(FMICallException):
        get_der([inst.vr("torque_on_motor")], [2])
    assert "first derivatives only" in inst.log.text()
    inst.free()
