"""The packaged FMU, driven by fmpy, against the independent scipy reference
(tests/reference/reference.py, Radau at rtol 1e-10 with located events)."""

import json

import numpy as np
import pytest

import harness

# Every Real output, as the model description lists them (both FMUs have
# the same ones).
OUTPUTS = harness.real_outputs()
# docs/model.md §10: where the pump's work goes.
LOSSES = ["E_load", "E_shaft", "E_relief", "E_valve", "E_leakage", "E_friction", "E_motor_friction"]

deviation = harness.deviation


_results = {}


def run(name):
    if name not in _results:
        _results[name] = harness.simulate(harness.scenario(name), OUTPUTS)
        harness.save_trace(_results[name], OUTPUTS, f"fmpy_{name}")
    return _results[name]


@pytest.mark.parametrize("name", harness.scenario_names())
def test_outputs_match_the_reference(name):
    ref = harness.load_reference(name)
    res = run(name)
    assert len(res["time"]) == len(ref["time"])
    np.testing.assert_allclose(res["time"], ref["time"], atol=1e-9)
    bad = []
    for o in OUTPUTS:
        dev, k = deviation(res, ref, o)
        if dev > 1e-4:
            bad.append(f"{o}: {dev:.2e} of range at t = {ref['time'][k]:.3f} s "
                       f"(fmu {res[o][k]:.9g}, reference {ref[o][k]:.9g})")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("name", harness.scenario_names())
def test_energy_balance_closes(name):
    res = run(name)
    supplied = res["E_pump"] + res["E_makeup"]
    spent = sum(res[n] for n in LOSSES) + res["E_stored"] - res["E_stored"][0]
    defect = np.abs(supplied - spent)
    scale = np.maximum(np.abs(res["E_pump"]), 1.0)
    worst = np.argmax(defect / scale)
    # At tolerance 1e-6 the pressures are held to 1e-6 of themselves plus
    # 10 Pa (1e-6 of their 100 bar nominal), and early in a run, where most
    # of the pump's work is still stored as 1/2 C p^2, the balance inherits
    # twice their relative error: a few 1e-6, bounded by 1e-5.
    assert defect[worst] <= 1e-5 * scale[worst], (
        f"energy balance defect {defect[worst]:.3e} J at t = {res['time'][worst]:.3f} s "
        f"(E_pump {res['E_pump'][worst]:.6g} J)"
    )
    assert np.all(res["E_makeup"] <= 1e-9)
    # The pump shaft and the wire: exact by definition, to rounding.
    np.testing.assert_allclose(res["E_pump_shaft"], res["E_pump"] + res["E_pump_friction"] + res["E_idle"],
                               rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(res["E_electric"],
                               res["E_pump_shaft"] + res["E_motor_loss"] + res["E_inverter_loss"],
                               rtol=1e-12, atol=1e-9)
    useful = res["E_load"] + res["E_shaft"]
    for name, den in [("efficiency", res["E_pump"]), ("wire_efficiency", res["E_electric"])]:
        eff = np.where(den > 0, useful / np.where(den > 0, den, 1), 0)
        np.testing.assert_allclose(res[name], eff, rtol=1e-12, atol=1e-15)

# The FMU's event names (docs/model.md §11) and the reference's kinds.
EVENT_KINDS = {
    "motor stiction": ("breakaway", "stick", "reverse"),
    "relief valve": ("relief_",),
    "pump-line make-up valve": ("makeup_p_",),
    "motor-line make-up valve": ("makeup_s_",),
}
# Crossings the reference (rtol 1e-10) itself places less precisely than
# 1e-7 s: duty_cycle's motor line reaches tank pressure 0.13 ms after the
# pump line's make-up opened, so slowly that the reference at rtol 1e-12
# puts it 4.8e-6 s earlier (14.3535285 s, where the FMU has it).
LOOSE_EVENTS = {("duty_cycle", 14.35353): 1e-5}


@pytest.mark.parametrize("name", harness.scenario_names())
def test_the_logged_events_are_the_references(name):
    """The switchings the FMU logs and counts (solver_events) are those of
    the reference (tests/reference/events.json): those it locates (cause
    "event") and those an input change makes at its communication point
    (cause "input": a load step that frees a stuck shaft), of the same
    indicator, in time order, to 1e-7 s at tolerance 1e-10, each logged by
    the doStep whose step it falls in (an input's by the step that starts
    there); none logged that does not happen."""
    sc = harness.scenario(name)
    events, count = harness.logged_events(sc, harness.fmu_for(sc), tolerance=1e-10)
    # A switching the reference settles with the initial state (cause
    # "init") the FMU locates in its first step, at t = 0: the free shaft of
    # free_shaft_backwards breaks away at once as p_s rises from 0.
    ref = [e for e in json.loads((harness.REFERENCE / "events.json").read_text())[name]
           if e["cause"] in ("event", "input") or (e["cause"] == "init" and e["t"] == 0.0)]
    assert count == len(events)
    times = [e[0] for e in events]
    assert times == sorted(times), events
    for te, tstep, _ in events:
        assert tstep - 1e-9 <= te <= tstep + 1e-3 + 1e-9, (te, tstep)
    assert len(events) == len(ref), ([(e[0], e[2]) for e in events], [(e["t"], e["kind"]) for e in ref])
    for (te, _, what), r in zip(events, ref):
        assert r["kind"].startswith(EVENT_KINDS[what]), (te, what, r)
        atol = next((a for (n, t), a in LOOSE_EVENTS.items() if n == name and abs(t - r["t"]) < 1e-4), 1e-7)
        assert abs(te - r["t"]) <= atol, (what, te, r)


# A load step that slows the motor to rest at the default tolerance, all
# loss models on (found in a random 1000 s duty cycle): the shaft's speed
# crossed zero and came back within one integrator step of a few
# milliseconds, so that neither end of the step saw the crossing. The
# shaft then ran backwards for 2 ms in its forward mode, the Coulomb load
# pushing it on, E_load falling, and ended 3.1e-3 rad/s off the run at
# tolerance 1e-8. The same load step on the traditional FMU did the same.
SLOW_TO_REST = {
    harness.DIGITAL: ({"pump1_on": False, "pump2_on": False, "pump3_on": True, "pump4_on": False,
                       "load_torque": 21.800173647934564, "valve_opening": 0.47525588532211466,
                       "pump_speed": 182.79789006990575},
                      {"pump1_on": True, "pump3_on": False, "load_torque": 54.51799345073755,
                       "valve_opening": 0.8711189165378628, "pump_speed": 244.7429306798174}),
    harness.HST: ({"displacement_command": 4 / 15, "load_torque": 20.0, "pump_speed": 245.0},
                  {"load_torque": 85.0}),
}
SLOW_TO_REST_LOSSES = {harness.DIGITAL: {"pump_losses": True, "motor_losses": True, "drive_losses": True,
                                         "inverter": True},
                       harness.HST: {"motor_losses": True}}


@pytest.mark.parametrize("ident", list(SLOW_TO_REST))
def test_a_shaft_slowing_to_rest_within_one_step_does_not_turn_backwards(ident):
    losses = SLOW_TO_REST_LOSSES[ident]
    first, second = SLOW_TO_REST[ident]
    fmu = harness.MODELS[ident].fmu

    def run(tolerance, dt):
        inst = harness.Instance(fmu)
        inst.initialize(losses, first, tolerance=tolerance)
        names = ["motor_speed", "E_load", "E_motor_friction"]
        t, rows = 0.0, []
        while t < 2.0 - 1e-9:
            inst.fmu.doStep(t, 1e-3)
            t += 1e-3
        inst.set(second)
        while t < 2.1 - 1e-9:
            inst.fmu.doStep(t, dt)
            t += dt
            rows.append(inst.get(names))
        inst.free()
        return np.array(rows)

    tight = run(1e-8, 1e-3)
    for dt in (1e-3, 1e-4):
        loose = run(1e-6, dt)
        w, e_load, e_friction = loose.T
        # d = q_s p_s >= 0 cannot drive the shaft backwards: it sticks.
        assert w.min() >= 0.0, (dt, w.min())
        assert np.diff(e_load).min() >= 0.0 and np.diff(e_friction).min() >= 0.0, dt
        assert abs(w[-1] - tight[-1, 0]) < 1e-4 * 150.0, (dt, w[-1], tight[-1, 0])
