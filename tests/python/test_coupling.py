"""The coupled drive: fmu/DriveSystem.ssp in fmpy's SSP master, and the
project's own master (cosim.master) against the monolithic reference of the
transmission and the drivetrain as one ODE (tests/reference/drivetrain.py,
tests/reference/coupled_open_loop.csv)."""

import json
import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd
from fmpy.ssp.simulation import simulate_ssp

import harness
from cosim import drive
from cosim import me_master as cosim_me
from cosim.master import MasterError, System, simulate

SSP = harness.ROOT / "fmu" / "DriveSystem.ssp"

# The error bounds at the recommended 1 ms step (README, "Coupling to a
# drivetrain"; measured: 4.7e-4 and 4.1e-4, docs/coupling.md).
BOUND_1MS = {("gauss-seidel", True): 1e-3, ("jacobi", True): 1e-3}


def test_the_ssp_is_valid_and_connects_what_the_fmus_have():
    read_ssd(str(SSP), validate=True)  # against the SSP 1.0 schema
    root = ET.parse(drive.SSD).getroot()
    kinds = {}
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", drive.NS):
        fmu = drive.FMUS / comp.get("source").split("/")[-1]
        vars_ = harness.variables_of(fmu)
        for c in comp.iterfind("ssd:Connectors/ssd:Connector", drive.NS):
            v = vars_.get(c.get("name"))
            assert v is not None, f"{comp.get('name')}.{c.get('name')} is no variable of {fmu.name}"
            assert v.causality == c.get("kind"), c.get("name")
            assert c[0].tag.endswith(v.type), c.get("name")
            kinds[(comp.get("name"), c.get("name"))] = (v.causality, v.type)
        for p in comp.iterfind(".//ssv:Parameter", drive.NS):
            assert p.get("name") in vars_
    conns = list(root.iterfind("ssd:System/ssd:Connections/ssd:Connection", drive.NS))
    assert len(conns) == 9
    for c in conns:
        a = kinds[(c.get("startElement"), c.get("startConnector"))]
        b = kinds[(c.get("endElement"), c.get("endConnector"))]
        assert (a[0], b[0]) == ("output", "input") and a[1] == b[1]


def test_every_connector_unit_is_defined_in_the_ssd_as_in_its_fmu():
    """SSP 1.0 (SystemStructureCommon, ssc:Real/@unit): a connector's unit
    refers to a Unit of the file's Units element; its base exponents must
    be those of the FMU variable's own unit."""
    root = ET.parse(drive.SSD).getroot()
    exps = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
    defined = {}
    for u in root.iterfind("ssd:Units/ssc:Unit", drive.NS):
        b = u.find("ssc:BaseUnit", drive.NS)
        defined[u.get("name")] = tuple(int(b.get(e, "0")) for e in exps)
    used = 0
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", drive.NS):
        fmu = drive.FMUS / comp.get("source").split("/")[-1]
        md = harness.model_description(fmu)
        # fmpy reads a BaseUnit with no exponent (the unit "1") as None
        base = {u.name: tuple(int(getattr(u.baseUnit, e, 0) or 0) for e in exps) for u in md.unitDefinitions}
        vars_ = {v.name: v for v in md.modelVariables}
        for c in comp.iterfind("ssd:Connectors/ssd:Connector", drive.NS):
            unit = c[0].get("unit")
            if unit is None:
                continue
            used += 1
            assert unit in defined, f"{comp.get('name')}.{c.get('name')}: unit {unit} is not in the SSD's Units"
            v = vars_[c.get("name")]
            assert v.unit == unit, (c.get("name"), v.unit, unit)
            assert defined[unit] == base[unit], (unit, defined[unit], base[unit])
    assert used >= 20


def test_fmpy_runs_the_drive_of_the_ssp():
    # fmpy's simulate_ssp does not apply the SSD's parameter bindings
    # (load_torque = 0, the pumps off): they are passed as its parameter set.
    ps = drive.fmpy_parameter_set()
    assert {p.name: p.value for p in ps.parameters} == {
        "transmission.load_torque": 0.0, **{f"transmission.pump{i}_on": False for i in range(1, 5)}}
    r = simulate_ssp(str(SSP), stop_time=42.0, step_size=1e-3, parameter_set=ps)
    t, v, vd = r["time"], r["drivetrain.vehicle_speed"], r["controller.speed_setpoint"]

    def during(a, b):
        return (t >= a) & (t <= b)
    # Follows the demand on the flat and on the climb.
    for a, b in [(6.0, 8.0), (13.0, 17.5)]:
        assert np.max(np.abs(v[during(a, b)] - vd[during(a, b)])) < 0.08, (a, b)
    # Overruns downhill, held by the brake at the demand plus its margin.
    down = during(23.0, 27.5)
    assert np.all(v[down] > vd[down] + 0.05) and np.all(v[down] < vd[down] + 0.2)
    assert np.all(r["controller.brake_command"][down] > 0.1)
    # Stops on the grade and is held there, then restarts.
    assert np.all(v[during(32.0, 36.0)] == 0.0)
    assert np.all(r["controller.brake_command"][during(32.0, 36.0)] == 1.0)
    assert v[t >= 41.0][0] > 1.0
    # What the transmission gives the shaft port, the drivetrain takes in.
    e_in, e_shaft = r["drivetrain.E_in"][-1], r["transmission.E_shaft"][-1]
    assert e_in == pytest.approx(e_shaft, rel=2e-3)
    # fmpy passes no value in initialisation: with the pumps started on by
    # their start values and switched off at t = 0, the pump line rose to
    # 204 bar over the relief valve (26.6 J) while the vehicle stood.
    assert r["transmission.E_relief"][-1] < 0.1


@pytest.mark.parametrize("method,extrapolate", list(BOUND_1MS))
def test_the_own_master_matches_the_monolithic_reference_at_1_ms(method, extrapolate):
    res, _ = drive.run_open_loop(1e-3, method, extrapolate)
    assert res.failed is None, res.failed
    errs = drive.errors(res.values, drive.reference(), 1e-3)
    bound = BOUND_1MS[(method, extrapolate)]
    assert max(errs.values()) < bound, errs
    assert res.fmu_seconds > 0 and res.master_seconds > 0


# The other coupled scenarios (tests/coupled_scenarios.json), each against
# its own monolithic reference at 1 ms, with input extrapolation (measured:
# coupled_loaded_losses 1.0e-3 and 7.6e-4, coupled_traditional 4.2e-4 and
# 3.3e-4, Gauss-Seidel and Jacobi; docs/coupling.md), and the events each
# was made to cover, taken from the reference's own event list.
OTHER_SCENARIOS = {
    "coupled_loaded_losses": ({("gauss-seidel", True): 2e-3, ("jacobi", True): 2e-3},
                              {"stick", "breakaway", "breakaway_backward", "wheel_reverse_backward",
                               "makeup_s_on", "wheel_stick"}),
    "coupled_traditional": ({("gauss-seidel", True): 1e-3, ("jacobi", True): 1e-3},
                            {"makeup_s_on", "wheel_stick", "wheel_breakaway", "stick", "breakaway"}),
}


@pytest.mark.parametrize("name", list(OTHER_SCENARIOS))
def test_the_other_coupled_scenarios_match_their_monolithic_references(name):
    """The motor's stiction under a Coulomb load with every loss model on,
    and the traditional transmission: each co-simulated at 1 ms within its
    bound, and with Gauss-Seidel at least twice as close at 0.5 ms (second
    order with extrapolation)."""
    bounds, kinds = OTHER_SCENARIOS[name]
    events = json.loads((harness.ROOT / "tests" / "reference" / "coupled_events.json").read_text())[name]
    assert kinds <= {e["kind"] for e in events}, "the scenario no longer covers what it was made for"
    ref = drive.reference(name)
    worst_at = {}
    for (method, ex), bound in bounds.items():
        res, _ = drive.run_open_loop(1e-3, method, ex, name=name)
        assert res.failed is None, res.failed
        errs = drive.errors(res.values, ref, 1e-3)
        assert max(errs.values()) < bound, (method, errs)
        worst_at[method] = max(errs.values())
    res, _ = drive.run_open_loop(5e-4, "gauss-seidel", True, name=name)
    assert res.failed is None, res.failed
    finer = max(drive.errors(res.values, ref, 5e-4).values())
    assert finer < 0.5 * worst_at["gauss-seidel"], (finer, worst_at)


def worst(step, method, extrapolate):
    res, _ = drive.run_open_loop(step, method, extrapolate)
    assert res.failed is None, f"h = {step}: {res.failed}"
    return max(drive.errors(res.values, drive.reference(), step).values())


def test_the_error_falls_as_the_step_shrinks():
    # First order with held inputs, second order with extrapolated ones.
    e = [worst(h, "gauss-seidel", False) for h in (2e-3, 1e-3, 5e-4)]
    assert e[1] < 0.7 * e[0] and e[2] < 0.7 * e[1], e
    f = [worst(h, "gauss-seidel", True) for h in (1e-3, 5e-4)]
    assert f[1] < 0.5 * f[0], f


def test_a_coupling_too_coarse_to_be_stable_is_discarded():
    """At 10 ms the held coupling cannot resolve the motor's inertia on the
    shaft spring (272 rad/s): the transmission refuses the step that would
    blow up (fmi2Discard) instead of returning NaN, and the run ends."""
    res, _ = drive.run_open_loop(1e-2, "jacobi", False)
    assert res.failed is not None and "discard" in res.failed
    vals = res.values["t.motor_speed"][: res.steps + 1]
    assert np.all(np.isfinite(vals))


@pytest.mark.parametrize("fraction", [1.0, 0.25, 1 / 16])
def test_the_recommended_step_holds_for_a_smaller_motor_inertia(fraction):
    """README, "Coupling to a drivetrain": coupled, `motor_inertia` is the
    motor's own, smaller than the default (the paper's motor and load), and
    the stable step shrinks faster than sqrt(I). The recommended step,
    min(I / (2c), 0.5 sqrt(I / k)), runs the open-loop drive to its end in
    every master variant at a quarter of the default inertia, where 1 ms
    does not with Gauss-Seidel and extrapolation, and with Gauss-Seidel and extrapolation at
    the default and at a sixteenth."""
    inertia = drive.default_motor_inertia() * fraction
    h = drive.recommended_step(inertia)
    assert h < 1.5e-3 * math.sqrt(fraction)
    variants = drive.VARIANTS if fraction == 0.25 else [("gauss-seidel", True)]
    for method, ex in variants:
        assert drive.runs_to_the_end(h, method, ex, inertia), (fraction, h, method, ex)
    if fraction == 0.25:
        assert not drive.runs_to_the_end(1e-3, "gauss-seidel", True, inertia)


def test_the_recommended_step_takes_the_vehicles_inertia_at_the_motor():
    """The fastest mode is the motor's and the vehicle's inertias (J' =
    (J_w + m r^2) / i^2 at the motor) on the shaft: their reduced inertia
    I J' / (I + J') sets the step. With the defaults J' is 67 times I and
    the step 1.33 ms; a 150 kg vehicle geared 40:1 (J' = 8.5e-3 kg.m2, as
    light as the motor) needs 0.83 ms, which the motor's inertia alone
    (1.35 ms) did not say."""
    i0 = drive.default_motor_inertia()
    assert drive.load_inertia() == pytest.approx(0.3632, rel=1e-3)
    assert drive.recommended_step(i0) == pytest.approx(1.330e-3, rel=1e-3)
    light = drive.load_inertia({"vehicle_mass": 150.0, "wheel_inertia": 0.1, "gear_ratio": 40.0})
    assert light == pytest.approx(8.5e-3, rel=1e-9)
    c, k = (drive.default_of("Drivetrain.fmu", n) for n in ("shaft_damping", "shaft_stiffness"))
    i_e = i0 * light / (i0 + light)
    assert drive.recommended_step(i0, load=light) == pytest.approx(min(i_e / (2 * c), 0.5 * math.sqrt(i_e / k)))
    assert drive.recommended_step(i0, load=light) == pytest.approx(0.826e-3, rel=1e-3)
    # The motor's inertia alone, as before.
    assert min(i0 / (2 * c), 0.5 * math.sqrt(i0 / k)) == pytest.approx(1.35e-3, rel=1e-3)


# Coupled in Model Exchange (cosim.me_master: both FMUs' states as one ODE,
# no communication step) at the references' own tolerance, rtol 1e-10
# (measured: 2.3e-10, 6.2e-9 and 4.2e-10 of range; docs/coupling.md).
ME_BOUND = 1e-7


@pytest.mark.parametrize("name", [s["name"] for s in drive.coupled_scenarios()])
def test_model_exchange_coupling_matches_the_monolithic_reference(name):
    res = drive.run_model_exchange(name, 1e-10)
    assert res.failed is None, res.failed
    errs = drive.errors(res.values, drive.reference(name), 1e-3)
    assert max(errs.values()) < ME_BOUND, errs
    # The switchings (stiction, valves, the shaft torque's sign) were
    # located as state events.
    assert res.state_events >= 5, res.state_events


def test_model_exchange_coupling_reports_a_refused_call():
    system, sched, t_stop = drive.open_loop()
    system.parameters["d"]["gear_efficiency"] = 2.0
    res = cosim_me.simulate_me(system, t_stop, 1e-3, schedule=sched, record=drive.COMPARED)
    assert res.failed is not None and "gear_efficiency" in res.failed, res.failed
    assert np.all(np.isnan(res.values["t.motor_speed"]))


def test_model_exchange_coupling_applies_a_scheduled_change_at_a_step_event(monkeypatch):
    """A scheduled input change is applied at the first event at or after
    its time, whatever caused it: here the FMUs' fmi2CompletedIntegratorStep
    asks for event mode on the steps that end on the schedule's times, so
    those are step events, not time events."""
    from fmpy.fmi2 import FMU2Model

    system, sched, _ = drive.open_loop()
    times = {t for changes in sched.values() for t, _ in changes if t > 0}
    set_time, completed = FMU2Model.setTime, FMU2Model.completedIntegratorStep

    def remember(self, t):
        self.now = t
        return set_time(self, t)

    def asks(self, *a):
        _, terminate = completed(self, *a)
        return any(abs(self.now - t) < 1e-12 for t in times), terminate

    monkeypatch.setattr(FMU2Model, "setTime", remember)
    monkeypatch.setattr(FMU2Model, "completedIntegratorStep", asks)
    res = cosim_me.simulate_me(system, 1.5, 1e-3, schedule=sched, rtol=1e-6,
                               record={"d": ["vehicle_speed", "brake_command"], "t": ["pump_flow"]})
    assert res.failed is None, res.failed
    # The pumps started at 0.5 s, the brake released at 1 s: the vehicle moves.
    assert res["t.pump_flow"][600] > 1e-4 and res["d.brake_command"][-1] == 0.0
    assert res["d.vehicle_speed"][-1] > 0.05


@pytest.mark.parametrize("method,extrapolate", [("jacobi", False), ("jacobi", True), ("gauss-seidel", False)])
def test_the_master_passes_the_torque_the_drivetrain_gives_at_the_motor_speed_set_there(method, extrapolate):
    """The drivetrain's torque_on_motor depends directly on its
    motor_speed input (the shaft damper): at each communication point the
    master sets that input first and only then reads the torque it passes
    to the transmission, in the order of the FMUs' ModelStructure. Read
    before (as fmpy's simulate_ssp does), the torque passed was a step
    stale: with Jacobi at 1 ms up to 2.4 N.m off what the drivetrain
    gives there."""
    system, sched, t_stop = drive.open_loop()
    res = simulate(system, 2.0, 1e-3, method=method, extrapolate=extrapolate, order=["t", "d"],
                   schedule=sched, record={"t": ["external_torque", "motor_speed"],
                                           "d": ["torque_on_motor", "motor_speed"]})
    assert res.failed is None, res.failed
    assert np.array_equal(res["t.external_torque"], res["d.torque_on_motor"])
    assert np.array_equal(res["t.motor_speed"], res["d.motor_speed"])
    assert np.max(np.abs(res["d.torque_on_motor"])) > 10.0  # the drive did pull


def test_an_algebraic_loop_between_fmus_is_refused_with_the_outputs_named():
    """Two drivetrains, each one's torque (which depends directly on its
    motor_speed) feeding the other's motor_speed: no order of the
    exchange can read either output after its input is set."""
    loop = System({"a": drive.FMUS / "Drivetrain.fmu", "b": drive.FMUS / "Drivetrain.fmu"},
                  [("a.torque_on_motor", "b.motor_speed"), ("b.torque_on_motor", "a.motor_speed")])
    with pytest.raises(MasterError, match="algebraic loop.*torque_on_motor"):
        simulate(loop, 0.01, 1e-3)


def test_the_master_refuses_a_setup_mistake_before_it_runs():
    """A typing mistake in the system, its step or what it records is
    one MasterError naming it, raised before any FMU is instantiated:
    not a run of NaN arrays that only `Result.failed` explains, nor a
    ZeroDivisionError."""
    system, sched, t_stop = drive.open_loop()
    fmus, links = system.fmus, system.connections
    cases = [
        (lambda: simulate(system, t_stop, 0.0), "step must be > 0"),
        (lambda: simulate(system, t_stop, float("nan")), "step = nan"),
        (lambda: simulate(system, 5e-4, 1e-3), "shorter than one step"),
        (lambda: simulate(System(fmus, [("t.motor_sped", "d.motor_speed")]), 0.01, 1e-3),
         "'t' has no variable 'motor_sped'"),
        (lambda: simulate(System(fmus, [("x.motor_speed", "d.motor_speed")]), 0.01, 1e-3), "no FMU 'x'"),
        (lambda: simulate(System(fmus, links, {"d": {"gear_eficiency": 0.9}}), 0.01, 1e-3),
         "parameters: 'd' has no variable 'gear_eficiency'"),
        (lambda: simulate(system, 0.01, 1e-3, record={"t": ["motor_sped"]}), "record: 't' has no"),
        (lambda: simulate(system, 0.01, 1e-3, schedule={"t": [(0.0, {"pump_sped": 1.0})]}), "schedule: 't'"),
        (lambda: simulate(System({"t": "fmu/Nope.fmu"}, []), 0.01, 1e-3), "not found"),
        (lambda: simulate(System({"t": drive.ROOT / "README.md"}, []), 0.01, 1e-3), "not an FMU"),
        (lambda: simulate(System(fmus, [("t.motor_speed", "d.motor_sped")]), 0.01, 1e-3), "motor_sped"),
        (lambda: cosim_me.simulate_me(System(fmus, links, {"d": {"gear_eficiency": 0.9}}), 0.01, 1e-3),
         "gear_eficiency"),
        (lambda: cosim_me.simulate_me(system, 0.01, 0.0), "step must be > 0"),
    ]
    for run, says in cases:
        with pytest.raises(MasterError, match=re.escape(says)):
            run()
