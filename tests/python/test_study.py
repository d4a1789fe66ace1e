"""The efficiency study (study/): its controllers one by one, its runs of
every strategy through the packaged FMUs on the short duty cycle with the
loss models on (both energy balances, the peaks, the open-centre baseline's
bypass), the Monte Carlo's draws and statistics, the Dask sweep against the
same runs done serially, and the written report with its intervals.

Expected values are worked out here from the paper's data (docs/model.md §14), read from the FMU's modelDescription.xml, or come from the
independent reference trace tests/reference/startup.csv, never from the
code under test.
"""

import json
import math
import pathlib
import re
import sys
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import harness  # noqa: E402
from study import analysis, controllers, duty_cycle, losses, runner, sweep  # noqa: E402
from study import study as study_main  # noqa: E402
from study import report as study_report  # noqa: E402

# The paper's data, restated here so that the tests do not take it from the study.
CM3_REV = 1e-6 / (2 * math.pi)
STEP = 2 * CM3_REV  # the smallest pump, m3/rad
PUMPS = [2 * CM3_REV, 4 * CM3_REV, 8 * CM3_REV, 16 * CM3_REV]
W50 = 1475 * 2 * math.pi / 60  # rad/s
QS = 4.76e-6
H = 0.01
STRATEGIES = ["a", "b", "c", "d", "e"]
G_R = 7.23e-7
HAVE_VARIABLE = (ROOT / "fmu" / "HydrostaticTransmission.fmu").exists()


def disp(code):
    return sum(d for i, d in enumerate(PUMPS) if code >> i & 1)


def needs_fmu(strategy):
    if strategy == "c" and not HAVE_VARIABLE:
        return pytest.mark.skip(reason="fmu/HydrostaticTransmission.fmu not built yet")
    return []


# --- duty cycles -----------------------------------------------------------

@pytest.mark.parametrize("name,lo,hi", [("full", 60.0, 1e9), ("short", 8.0, 10.0)])
def test_duty_cycles_cover_every_kind_within_range(name, lo, hi):
    cyc = duty_cycle.CYCLES[name]
    assert lo <= cyc.duration <= hi
    t = np.arange(0.0, cyc.duration, H)
    assert set(cyc.kind(t)) == {"stop", "accelerate", "hold", "load_change", "decelerate", "creep"}
    w, load = cyc.speed(t), cyc.load(t)
    assert w.min() == 0.0 and w.max() <= 105.0
    assert 10.0 <= load.min() and load.max() <= 80.0
    creep = cyc.kind(t) == "creep"
    assert 0 < w[creep].max() <= 15.0
    assert np.any(np.abs(np.diff(load)) > 20.0)  # a load step, not only ramps
    assert np.any(np.diff(load) < 0) and np.any(np.diff(load) > 0)


# --- controllers, each on its own ------------------------------------------

def test_pump_code_bits_are_the_pumps():
    for code in range(16):
        on = controllers.code_inputs(code)
        assert [on[f"pump{i}_on"] for i in range(1, 5)] == [bool(code >> i & 1) for i in range(4)]
        assert controllers.code_displacement(code) == pytest.approx(disp(code), rel=1e-12)


def test_pump_code_meets_the_flow_demand():
    h = 0.1  # the quantizer's default hysteresis, in steps
    for d in np.linspace(0.0, 30 * CM3_REV, 601):
        q = controllers.CodeQuantizer()
        code = q(0.0, d)
        err = abs(disp(code) - d)
        assert err <= (0.5 + h) * STEP + 1e-18, (d / CM3_REV, code)
        if (0.5 + h) * STEP < d <= disp(15):
            assert err <= 0.5 * STEP + 1e-18, (d / CM3_REV, code)  # the nearest code


def test_pump_code_does_not_chatter_and_keeps_its_dwell():
    q = controllers.CodeQuantizer()
    assert q(0.0, disp(3)) == 3
    rng = np.random.default_rng(1)
    # hovering around the half step between codes 3 and 4, within the band
    codes = [q(0.1 + k * H, disp(3) + STEP * rng.uniform(0.3, 0.59)) for k in range(300)]
    assert set(codes) == {3}
    # a demand jumping between far values every sample: changes at least 40 ms apart
    q.reset()
    times, last = [], None
    for k in range(300):
        c = q(k * H, disp(2) if k % 2 else disp(12))
        if c != last:
            times.append(k * H)
            last = c
    gaps = np.diff(times)
    assert len(gaps) > 10 and gaps.min() >= 0.04 - 1e-9


def test_inverter_speed_stays_in_10_to_50_hz_and_obeys_the_ramp():
    ctrl = controllers.DigitalVariableSpeed()
    ctrl.reset()
    rng = np.random.default_rng(2)
    speeds = []
    for k in range(2000):
        w_dem = rng.choice([0.0, 3.0, 20.0, 60.0, 110.0]) if k % 37 == 0 else (w_dem if k else 0.0)
        meas = {"motor_speed": rng.uniform(0, 110), "pump_pressure": rng.uniform(0, 2e7),
                "motor_pressure": rng.uniform(0, 2e7)}
        speeds.append(ctrl.step(k * H, w_dem, meas).inputs["pump_speed"])
    speeds = np.array(speeds)
    assert speeds.min() >= W50 / 5 - 1e-9 and speeds.max() <= W50 + 1e-9
    assert np.abs(np.diff(speeds)).max() <= W50 / 0.5 * H * (1 + 1e-9)  # 0 -> 50 Hz in 0.5 s


def test_inverter_settles_on_the_smallest_code_at_the_highest_speed():
    w_dem = 50.0
    q = QS * w_dem  # no leakage at zero pressure, no speed error
    code = math.ceil(q / (STEP * W50))
    speed = q / disp(code)
    ctrl = controllers.DigitalVariableSpeed()
    ctrl.reset()
    meas = {"motor_speed": w_dem, "pump_pressure": 0.0, "motor_pressure": 0.0}
    for k in range(200):
        cmd = ctrl.step(k * H, w_dem, meas)
    on = [cmd.inputs[f"pump{i}_on"] for i in range(1, 5)]
    assert on == [bool(code >> i & 1) for i in range(4)]
    assert cmd.inputs["pump_speed"] == pytest.approx(speed, rel=1e-9)
    assert W50 * (code - 1) / code < speed <= W50


def test_inverter_idles_at_10_hz_when_the_machine_stands():
    ctrl = controllers.DigitalVariableSpeed()
    ctrl.reset()
    meas = {"motor_speed": 60.0, "pump_pressure": 1e7, "motor_pressure": 1e7}
    for k in range(100):
        ctrl.step(k * H, 60.0, meas)
    meas = {"motor_speed": 0.0, "pump_pressure": 0.0, "motor_pressure": 0.0}
    for k in range(100, 300):
        cmd = ctrl.step(k * H, 0.0, meas)
    assert cmd.code == 0 and cmd.inputs["pump_speed"] == pytest.approx(W50 / 5, rel=1e-12)


def test_digital_leakage_estimate_is_the_delivering_pumps():
    # each gear pump leaks only while it delivers, in proportion to its size
    meas = {"motor_speed": 0.0, "pump_pressure": 1.5e7, "motor_pressure": 1e7}
    for ctrl in (controllers.DigitalFixedSpeed(), controllers.DigitalVariableSpeed()):
        for code in (0, 1, 6, 15):
            ctrl.quantizer.reset(code)
            want = controllers.G_GEAR * disp(code) / disp(15) * 1.5e7 + controllers.G_MOTOR * 1e7
            assert ctrl.leakage(meas) == pytest.approx(want, rel=1e-12)


CREEP = duty_cycle._cycle("creep", "the full cycle's creep alone", [
    (0.0, 0.5, "stop", (0, 0), (25, 25), "standing"),
    (0.5, 2.0, "accelerate", (0, 8), (80, 80), "start against a heavy resistance"),
    (2.0, 6.0, "creep", (8, 8), (80, 80), "creep"),
])


def test_digital_pump_creeps_without_a_limit_cycle():
    # an estimate of the leakage of all four pumps, whichever deliver, fed the
    # measured pressure back into the flow: (b) held a 1.4 Hz limit cycle of
    # +-4 rad/s on the creep (2.0 rad/s RMS). (a) cannot show it: below one
    # pump step (about 10 rad/s) it dithers between codes 0 and 1 by 2.8 rad/s
    # RMS, with or without that fault; the estimate itself is checked for
    # both controllers above.
    s = runner.run(runner.Case("b", CREEP)).series
    e = (s["motor_speed"] - s["speed_demand"])[s["time"] > 3.0]
    assert np.sqrt(np.mean(e ** 2)) < 0.5


def test_speed_pi_anti_windup():
    fd = controllers.FlowDemand(kp=0.05, ki=4.0, period=H)
    meas = {"motor_speed": 40.0, "pump_pressure": 0.0, "motor_pressure": 0.0}
    # at the upper limit with the error pushing further: the integral holds
    for _ in range(100):
        q, limit = fd.step(60.0, meas, 0.0, 1e-4)
        assert q == 1e-4 and limit == 1
    assert fd.pi.integral == 0.0
    # free of the limits: it integrates ki * e * h per sample
    for _ in range(10):
        fd.step(60.0, meas, 0.0, 1.0)
    assert fd.pi.integral == pytest.approx(10 * 4.0 * 20.0 * H, rel=1e-12)
    i0 = fd.pi.integral
    # at the limit but the error pulling back out of it: it integrates
    meas_fast = dict(meas, motor_speed=70.0)
    fd.step(60.0, meas_fast, 0.0, 1e-4)
    assert fd.pi.integral == pytest.approx(i0 - 4.0 * 10.0 * H, rel=1e-12)
    # a stop resets it and asks for nothing
    assert fd.step(0.0, meas, 0.0, 1.0) == (0.0, 0) and fd.pi.integral == 0.0


def test_digital_fixed_speed_command():
    ctrl = controllers.DigitalFixedSpeed()
    ctrl.reset()
    pp, ps, w = 1.2e7, 1.1e7, 60.0
    # from a stop no pump delivers, so none leaks from the pump line yet
    q = QS * w + 5.4e-12 * ps
    code = min(range(16), key=lambda c: abs(disp(c) - q / W50))
    cmd = ctrl.step(0.0, w, {"motor_speed": w, "pump_pressure": pp, "motor_pressure": ps})
    assert [cmd.inputs[f"pump{i}_on"] for i in range(1, 5)] == [bool(code >> i & 1) for i in range(4)]
    assert cmd.inputs["pump_speed"] == pytest.approx(W50, rel=1e-12) and cmd.inputs["valve_opening"] == 1.0
    assert cmd.flow_demand == pytest.approx(q, rel=1e-12)


def test_variable_displacement_command():
    ctrl = controllers.VariableDisplacement()
    ctrl.reset()
    pp, ps, w = 1.0e7, 0.9e7, 50.0
    expected = (QS * w + 2.7e-12 * pp + 5.4e-12 * ps) / (W50 * 30 * CM3_REV)
    cmd = ctrl.step(0.0, w, {"motor_speed": w, "pump_pressure": pp, "motor_pressure": ps})
    assert cmd.inputs["displacement_command"] == pytest.approx(expected, rel=1e-12)
    assert cmd.inputs["pump_speed"] == pytest.approx(W50, rel=1e-12)
    cmd = ctrl.step(H, 500.0, {"motor_speed": 0.0, "pump_pressure": pp, "motor_pressure": ps})
    assert cmd.inputs["displacement_command"] == 1.0


def test_valve_throttle_opening():
    ctrl = controllers.ValveThrottle()
    ctrl.reset()
    pp, ps, w = 2.0e7, 1.0e7, 50.0
    expected = (QS * w + 5.4e-12 * ps) / (7.23e-7 * math.sqrt(pp - ps))
    cmd = ctrl.step(0.0, w, {"motor_speed": w, "pump_pressure": pp, "motor_pressure": ps})
    assert cmd.inputs["valve_opening"] == pytest.approx(expected, rel=1e-12)
    assert all(cmd.inputs[f"pump{i}_on"] for i in range(1, 5))
    assert ctrl.step(H, 0.0, {"motor_speed": 3.0, "pump_pressure": pp, "motor_pressure": ps}).inputs["valve_opening"] == 0.0


def test_open_centre_command():
    margin = 8e5
    ctrl = controllers.OpenCentre(margin=margin)
    ctrl.reset()
    pp, ps, w = 1.2e7, 1.1e7, 40.0
    q = QS * w + 5.4e-12 * (pp + ps)
    cmd = ctrl.step(0.0, w, {"motor_speed": w, "pump_pressure": pp, "motor_pressure": ps})
    assert all(cmd.inputs[f"pump{i}_on"] for i in range(1, 5))
    # pump_speed stands in for the metered flow of the four pumps together
    assert cmd.inputs["pump_speed"] * disp(15) == pytest.approx(q, rel=1e-12)
    # the valve passes it less the pumps' leakage, which is upstream of it
    assert cmd.inputs["valve_opening"] == pytest.approx((q - 5.4e-12 * pp) / (G_R * math.sqrt(margin)), rel=1e-12)
    # above what the valve passes at the margin it opens fully; never beyond full flow
    cmd = ctrl.step(H, 500.0, {"motor_speed": 0.0, "pump_pressure": pp, "motor_pressure": ps})
    assert cmd.inputs["valve_opening"] == 1.0 and cmd.inputs["pump_speed"] == pytest.approx(W50, rel=1e-12)
    assert ctrl.step(2 * H, 0.0, {"motor_speed": 0.0, "pump_pressure": pp, "motor_pressure": ps}).inputs[
        "pump_speed"] == 0.0


def test_paper_open_loop_inputs_give_20_dm3_per_min():
    cmd = controllers.FixedInputs().step(0.0, 0.0, {})
    on = [cmd.inputs[f"pump{i}_on"] for i in range(1, 5)]
    assert on == [True, True, True, False]
    assert cmd.inputs["pump_speed"] * disp(7) == pytest.approx(20e-3 / 60, rel=1e-12)
    # tests/scenarios.json's flow_20lpm has the same shaft speed
    scen = {x["name"]: x for x in json.loads((ROOT / "tests" / "scenarios.json").read_text())["scenarios"]}
    assert cmd.inputs["pump_speed"] == pytest.approx(scen["flow_20lpm"]["inputs"]["pump_speed"], rel=1e-9)


# --- the Monte Carlo's draws and statistics ----------------------------------

def declared(path):
    """{name: (min, max, start)} of the FMU's Real variables, from its
    modelDescription.xml (declared types resolved)."""
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    types = {t.get("name"): t.find("Real") for t in root.iter("SimpleType")}
    out = {}
    for v in root.iter("ScalarVariable"):
        r = v.find("Real")
        if r is None:
            continue
        t = types.get(r.get("declaredType"))
        get = lambda k: r.get(k) if r.get(k) is not None else (t.get(k) if t is not None else None)
        lo, hi = get("min"), get("max")
        out[v.get("name")] = (float(lo) if lo else -math.inf, float(hi) if hi else math.inf,
                              float(r.get("start")) if r.get("start") else None, v.get("causality"))
    return out


def fmu_declarations():
    d = declared(runner.FMUS["digital"])
    if HAVE_VARIABLE:
        d.update(declared(runner.FMUS["variable"]))
    return d


def test_monte_carlo_has_its_count_and_stays_within_the_declared_ranges():
    n = 60
    cases = sweep.monte_carlo(n, "short")
    assert len(cases) == n * len(STRATEGIES)
    assert sorted({c.sample for c in cases}) == list(range(n))
    for i in range(n):  # one draw shared by every strategy
        draw = [c for c in cases if c.sample == i]
        assert sorted(c.strategy for c in draw) == STRATEGIES
        assert all(c.parameters == draw[0].parameters for c in draw)
    decl = fmu_declarations()
    seen = set()
    for c in cases:
        for k, v in c.parameters.items():
            if k in decl:
                lo, hi, _, causality = decl[k]
                assert causality == "parameter", k
                assert lo <= v <= hi, (k, v, lo, hi)
                seen.add(k)
    # every loss model's coefficients vary, the paper's data do not
    for k in ("oil_viscosity", "gear_pump_slip", "gear_pump_coulomb", "unloading_valve_pressure_drop",
              "motor_slip", "motor_coulomb", "emotor_rated_efficiency", "inverter_efficiency"):
        assert k in seen, k
    for k in ("pump_leakage", "motor_leakage", "relief_pressure", "motor_displacement"):
        assert k not in seen, k
    # the motor's loss shares leave the additional load losses a non-negative share
    for c in cases:
        assert sum(c.parameters[k] for k in ("emotor_stator_copper_share", "emotor_rotor_copper_share",
                                             "emotor_iron_share", "emotor_friction_share")) <= 1 + 1e-12


def test_monte_carlo_ranges_are_the_published_ones():
    cases = sweep.monte_carlo(300, "short", strategies=("a",))
    v = lambda k: np.array([c.parameters[k] for c in cases])
    # VG 46 at 40 +- 5 degC, at 870 kg/m3
    assert 0.032 <= v("oil_viscosity").min() and v("oil_viscosity").max() <= 0.051
    assert v("oil_viscosity").max() - v("oil_viscosity").min() > 0.015
    # the piston pump's slip: 0.3 to 1.3 times its default
    slip = v("piston_pump_slip") / 2.262e-8
    assert 0.3 - 1e-9 <= slip.min() < 0.4 and 1.2 < slip.max() <= 1.3 + 1e-9
    # unloading poppet valves: 3-8 bar at rated flow
    assert 3e5 <= v("unloading_valve_pressure_drop").min() and v("unloading_valve_pressure_drop").max() <= 8e5
    assert v("unloading_valve_pressure_drop").max() - v("unloading_valve_pressure_drop").min() > 4e5
    # IE3 11 kW 4-pole 91.4 % less 15 % of its losses, up to IE4's 93.3 %
    assert 1 - 1.15 * 0.086 - 1e-4 <= v("emotor_rated_efficiency").min()
    assert v("emotor_rated_efficiency").max() <= 0.933
    # gear pumps: hydro-mechanical efficiency within 80..93 % at 50 and 190 bar, 1475 rpm (docs/model.md 9.2)
    mu, w = v("oil_viscosity"), W50
    for p, bound in ((190e5, 0.93), (50e5, 0.80)):
        loss_nominal = 0.05 * p + 1e5 * 0.04 * w + 1e5  # the defaults at mu = 0.04
        k = v("gear_pump_coulomb") / 0.05
        eta = p / (p + k * loss_nominal)
        if bound > 0.9:
            assert eta.max() <= bound + 1e-9 and eta.max() > bound - 0.01
        else:
            assert eta.min() >= bound - 1e-9 and eta.min() < bound + 0.01
    assert np.allclose(v("gear_pump_viscous") / 1e5, v("gear_pump_coulomb") / 0.05)
    assert mu.std() > 0


def test_rescaled_motor_loss_shares_add_up_to_no_more_than_1():
    """Shares divided by their sum can add up to 1 + 2e-16, which the FMU
    refuses (its check sums them in the same order): this draw did."""
    draw = dict(zip(losses.SHARES, [0.41819046740122845, 0.23269683454435294,
                                    0.2604607009241554, 0.0903100530808496]))
    out = losses.to_parameters(draw, sweep.fmu_variables())
    total = 0.0
    for k in losses.SHARES:
        total += out[k]
    assert total <= 1.0
    assert total == pytest.approx(1.0, abs=1e-11)


def test_the_switching_throttle_bound_counts_each_toggle_at_its_pressure():
    """docs/model.md §13's switching loss, bounded: p_p q_i w_p T_v for each
    pump a code change toggles, at the step it is commanded in."""
    q = [1e-6 * (i + 1) for i in range(4)]
    p = {**{f"pump{i + 1}_displacement": q[i] for i in range(4)}, "switching_time_constant": 0.02}
    s = {"code": np.array([0, 1, 1, 3, 2]), "pump_pressure": np.array([1e7, 1e7, 2e7, 3e7, -1e5]),
         "pump_speed": np.array([150.0, 150.0, 100.0, 100.0, 100.0])}
    want = (1e7 * q[0] * 150 + 3e7 * q[1] * 100) * 0.02  # 0 -> 1 at k = 1, 1 -> 3 at k = 3; 3 -> 2 at p_p < 0
    assert runner.switching_throttle_bound(s, p) == pytest.approx(want, rel=1e-12)
    # A first code other than the start's is a toggle too.
    assert runner.switching_throttle_bound(s, p, code0=4) == pytest.approx(want + 1e7 * q[2] * 150 * 0.02, rel=1e-12)


def test_intervals_and_paired_differences():
    ms = []
    for i in range(101):
        ms.append({"tag": "mc", "sample": i, "strategy": "a", "E_electric": 100.0 + i, "E_hydraulic": 1.0})
        ms.append({"tag": "mc", "sample": i, "strategy": "c", "E_electric": 50.0, "E_hydraulic": 1.0})
    ms.append({"tag": "mc", "sample": 101, "strategy": "a", "E_electric": 1e9, "E_hydraulic": 1.0})
    ms.append({"tag": "mc", "sample": 101, "strategy": "c", "error": "boom"})  # a failed run drops its draw
    d = analysis.differences(ms, {"a": {"E_electric": 150.0, "E_hydraulic": 1.0},
                                  "c": {"E_electric": 50.0, "E_hydraulic": 1.0}}, pairs=[("a", "c")])
    s = d[("a", "c", "E_electric")]
    assert s["n"] == 101
    assert s["lo"] == pytest.approx(55.0) and s["hi"] == pytest.approx(145.0) and s["median"] == 100.0
    assert s["nominal"] == 100.0 and s["nominal_inside"]
    assert s["relative"]["lo"] == pytest.approx(55.0 / 50.0)
    d = analysis.differences(ms, {"a": {"E_electric": 250.0, "E_hydraulic": 1.0},
                                  "c": {"E_electric": 50.0, "E_hydraulic": 1.0}}, pairs=[("a", "c")])
    assert not d[("a", "c", "E_electric")]["nominal_inside"]
    # the ends' Monte Carlo error brackets them; every draw has a > c
    assert s["lo_range"][0] <= s["lo"] <= s["lo_range"][1] and s["hi_range"][0] <= s["hi"] <= s["hi_range"][1]
    assert s["above"] == 1.0
    x = np.linspace(0, 1, 50)
    assert analysis.rank_correlation(x, np.exp(3 * x)) == pytest.approx(1.0)
    assert analysis.rank_correlation(x, -x ** 3) == pytest.approx(-1.0)


def test_an_interval_ends_confidence_range_covers_it_as_often_as_it_says():
    # 200 draws of known distributions, 400 times: the 5th and 95th
    # percentiles' ranges hold the true ones in about 90 % of the sets (a
    # percentile bootstrap held them in 83 to 89 %)
    rng = np.random.default_rng(1)
    for draw, q05, q95 in ((lambda: rng.normal(size=200), -1.6448536, 1.6448536),
                           (lambda: rng.uniform(size=200), 0.05, 0.95)):
        held = np.zeros(2)
        for _ in range(400):
            (a, b), (c, d) = analysis.end_ranges(draw())
            held += (a <= q05 <= b, c <= q95 <= d)
        assert np.all(held / 400 >= 0.87), held / 400


def test_a_verdict_whose_end_could_cross_zero_says_so():
    s = {"n": 200, "lo": 0.1e3, "hi": 5e3, "median": 2e3, "above": 0.96,
         "lo_range": (-0.2e3, 0.4e3), "hi_range": (4e3, 6e3)}
    v = study_report._diff_verdict(s, "b", "c", "energy")
    assert "at least 95 %" in v and "narrowly" in v and "96.0 %" in v
    s.update(lo=-0.1e3, lo_range=(-0.4e3, 0.2e3), above=0.93)
    v = study_report._diff_verdict(s, "b", "c", "energy")
    assert "contains zero" in v and "narrowly" in v
    s.update(lo=-1e3, lo_range=(-1.5e3, -0.5e3), above=0.7)
    v = study_report._diff_verdict(s, "b", "c", "energy")
    assert "contains zero" in v and "narrowly" not in v and "70.0 %" in v


# --- runs through the FMUs -------------------------------------------------

_runs = {}


def short_run(strategy):
    if strategy not in _runs:
        _runs[strategy] = runner.run(runner.Case(strategy, "short"))
    return _runs[strategy]


def test_outputs_are_the_model_descriptions():
    for kind in runner.FMUS:
        path = runner.FMUS[kind]
        if not path.exists():
            continue
        want = [k for k, (_, _, _, c) in declared(path).items() if c == "output"]
        assert list(runner.outputs(path)) == want
        for new in ("E_electric", "E_idle", "pump_pressure_peak", "wire_efficiency"):
            assert new in want


@pytest.mark.parametrize("strategy", [pytest.param(s, marks=needs_fmu(s)) for s in STRATEGIES])
def test_energy_balances_close(strategy):
    r = short_run(strategy)
    s = r.series
    # docs/model.md 10, with every new term
    supplied = s["E_pump"] + s["E_makeup"]
    spent = (s["E_load"] + s["E_shaft"] + s["E_relief"] + s["E_valve"] + s["E_leakage"] + s["E_friction"]
             + s["E_motor_friction"] + s["E_stored"] - s["E_stored"][0])
    rel = np.abs(supplied - spent) / np.maximum(np.abs(s["E_pump"]), 1.0)
    assert rel.max() <= 1e-5, f"defect {rel.max():.2e} at t = {s['time'][rel.argmax()]:.2f} s"
    # the wire: E_electric = E_pump + E_pump_friction + E_idle + E_motor_loss + E_inverter_loss (+ the bypass of (e))
    wire = s["E_pump"] + s["E_pump_friction"] + s["E_idle"] + s["E_motor_loss"] + s["E_inverter_loss"] + s["E_bypass"]
    rel = np.abs(s["E_electric"] - wire) / np.maximum(np.abs(s["E_electric"]), 1.0)
    assert rel.max() <= 1e-9
    m = r.metrics
    assert m["balance_defect"] <= 1e-5 and m["wire_defect"] <= 1e-9
    assert m["E_electric"] == s["E_electric"][-1]
    assert m["wire_efficiency"] == pytest.approx((s["E_load"][-1] + s["E_shaft"][-1]) / s["E_electric"][-1], rel=1e-12)
    # the loss models are on: every unit loses something, the inverter only in (b)
    assert m["E_pump_friction"] > 0 and m["E_motor_loss"] > 0 and m["E_motor_friction"] > 0
    assert (m["E_inverter_loss"] > 0) == (strategy == "b")
    assert (m["E_idle"] > 0) == (strategy in ("a", "b"))
    assert (m["E_bypass"] > 0) == (strategy == "e")
    # the run did drive the machine through the cycle: moving when asked, standing when stopped
    moving = s["kind"] == "hold"
    assert np.median(np.abs(s["motor_speed"][moving] - s["speed_demand"][moving])) < 8.0
    assert np.all(s["motor_speed"][(s["time"] > 6.7) & (s["time"] < 7.0)] < 0.5)
    assert s["E_load"][-1] > 1e4


@pytest.mark.parametrize("strategy", [pytest.param(s, marks=needs_fmu(s)) for s in STRATEGIES])
def test_peaks_come_from_the_peak_outputs(strategy):
    r = short_run(strategy)
    s, m = r.series, r.metrics
    for name in ("pump_pressure", "motor_pressure"):
        peak = s[f"{name}_peak"]
        # a step's peak is at least both its end points
        assert np.all(peak[1:] >= np.maximum(s[name][1:], s[name][:-1]) - 1e-6 * np.abs(peak[1:]) - 1.0)
        assert m[f"peak_{name}"] == peak.max() >= s[name].max()
        k = int(np.argmax(peak))
        assert m[f"peak_{name}_time"] == pytest.approx(s["time"][k])


@pytest.mark.parametrize("strategy", ["a", "b"])
def test_idling_energy_rebuilt_from_the_commands_is_the_fmus(strategy):
    # The report's unloading-valve throttling is the first term of E_idle,
    # rebuilt from the held codes and speeds: the whole rebuilt E_idle must be
    # the one the FMU integrated, with the valves' lags and without them.
    for tv in (None, 0.0):
        case = runner.Case(strategy, "short", parameters={} if tv is None else {"switching_time_constant": tv})
        r = runner.run(case)
        p = {k: v[2] for k, v in fmu_declarations().items()}
        p.update(pump_losses=True, **case.parameters)
        e_idle, e_unloading = runner.idling(r.series, p, r.metrics["initial_code"])
        assert e_idle == pytest.approx(r.metrics["E_idle"], rel=1e-8)
        assert e_unloading == r.metrics["E_unloading"]
        # the throttling is a part of it, and grows with the flow idled
        assert 0.1 * e_idle < e_unloading < e_idle
    assert runner.idling(r.series, {**p, "pump_losses": False}) == (0.0, 0.0)


@pytest.mark.skipif(not HAVE_VARIABLE, reason="fmu/HydrostaticTransmission.fmu not built yet")
def test_open_centre_bypass_and_electric_motor():
    r = short_run("e")
    s, m = r.series, r.metrics
    margin = losses.BYPASS_MARGIN
    q_full = disp(15) * W50
    # the bypassed flow at the pump pressure (never below the margin), from the samples' trapezoid
    q = s["pump_flow"][1:]
    p = np.maximum(0.5 * (s["pump_pressure"][1:] + s["pump_pressure"][:-1]), margin)
    e_bypass = np.sum((q_full - q) * p * H)
    assert m["E_bypass"] == pytest.approx(e_bypass, rel=0.02)
    assert np.all(q <= q_full * (1 + 1e-12))
    # the metered part: the pump pressure a margin over the motor line while the valve is not fully open
    metering = (s["command"] > 0.05) & (s["command"] < 0.95) & (s["kind"] == "hold")
    drop = (s["pump_pressure"] - s["motor_pressure"])[np.roll(metering, 1)]
    assert np.median(drop) == pytest.approx(margin, rel=0.1)
    # the runner's electric motor map is the FMU's: check it on a run the FMU charged itself
    a = short_run("a").series
    vals = {k: float(v[2]) for k, v in fmu_declarations().items() if k.startswith("emotor_")}
    fmu_loss = a["electric_power"] - W50 * a["pump_shaft_torque"]
    ours = losses.emotor_loss(vals, W50, a["pump_shaft_torque"])
    np.testing.assert_allclose(ours, fmu_loss, rtol=1e-9, atol=1e-6)


def test_throttle_strategy_held_open_reproduces_the_reference_startup():
    # tests/scenarios.json "startup": all pumps on, valve 1, load 60, 2 s, the paper's model (no losses)
    cyc = duty_cycle.constant(2.0, 0.0, 60.0)
    r = runner.run(runner.Case("d", cyc, controller={"opening": 1.0, "pump_speed": 151.42476590302803},
                               losses=False))
    ref = np.genfromtxt(ROOT / "tests" / "reference" / "startup.csv", delimiter=",", names=True)
    s = r.series
    k = np.searchsorted(ref["time"], s["time"] - 1e-9)
    np.testing.assert_allclose(ref["time"][k], s["time"], atol=1e-12)
    bad = []
    # the reference's peaks are over its own 1 ms steps, the runner's over 10 ms
    names = [n for n in runner.outputs(runner.FMUS["digital"]) if n in ref.dtype.names and not n.endswith("_peak")]
    assert len(names) >= 25
    for name in names:
        dev, _ = harness.deviation(s, ref, name, k)
        if dev > 1e-4:
            bad.append(f"{name}: {dev:.2e} of range")
    assert not bad, bad


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    yield c
    c.close()


def test_dask_sweep_matches_serial_runs(cluster):
    from distributed import Client

    cases = [runner.Case(s, "short", load_level=L, speed_scale=v, tag="load-speed")
             for s, L, v in [("a", 30.0, 1.0), ("b", 50.0, 0.6), ("d", 30.0, 0.6), ("e", 40.0, 1.0)]
             + ([("c", 50.0, 1.0)] if HAVE_VARIABLE else [])]
    cases.append(runner.Case("a", "short", parameters={"switching_time_constant": 0.005}, tag="dynamics"))
    cases += [c for c in sweep.monte_carlo(2, "short", strategies=("b", "e"))]
    with Client(cluster) as client:
        distributed = sweep.run(cases, client, progress=None)
    serial = [runner.run(c, keep_series=False).metrics for c in cases]
    assert len(distributed) == len(serial)
    for d, s, c in zip(distributed, serial, cases):
        assert "error" not in d, d.get("error")
        d, s = dict(d), dict(s)
        d.pop("wall_time"), s.pop("wall_time")
        assert d == s, c
    assert [m["actuator_time_constant"] for m in serial if m["tag"] == "dynamics"] == [0.005]
    assert serial[0]["E_pump"] != serial[1]["E_pump"]
    # two draws give two answers
    assert serial[-4]["E_electric"] != serial[-2]["E_electric"] and serial[-4]["sample"] == 0


def test_report_is_written_with_its_intervals(cluster, tmp_path):
    if not HAVE_VARIABLE:
        pytest.skip("fmu/HydrostaticTransmission.fmu not built yet")
    assert study_main.main(["--quick", "--out", str(tmp_path), "--scheduler", cluster.scheduler_address]) == 0
    text = (tmp_path / "report.md").read_text()
    for png in ("speed.png", "pressures.png", "losses.png", "sweep.png", "paper_20lpm.png", "monte_carlo.png",
                "mc_sensitivity.png"):
        assert (tmp_path / png).stat().st_size > 10000
        assert f"]({png})" in text
    labels = ("(a) digital pump", "(b) digital pump + inverter", "(c) variable-displacement", "(d) full flow",
              "(e) fixed pump, open-centre")
    for label in labels:
        rows = [ln for ln in text.splitlines() if ln.startswith("| " + label)]
        assert len(rows) >= 5, label  # the cycle's and the paper case's tables
        # the energy row is consistent with itself: efficiency = E_load / E_hydraulic
        cells = [c.strip() for c in rows[0].strip("|").split("|")]
        e_load, e_hyd = float(cells[1]), float(cells[10])
        eff = float(cells[11].rstrip(" %"))
        assert eff == pytest.approx(100 * e_load / e_hyd, abs=0.2), rows[0]
        # the wire row: E_electric = E_hydraulic + pump friction + idling + motor + inverter
        cells = [c.strip() for c in rows[1].strip("|").split("|")]
        parts = [float(cells[i]) for i in (1, 2, 3, 5, 6)]
        assert float(cells[7]) == pytest.approx(sum(parts), abs=0.3), rows[1]
    for q in range(1, 5):
        assert re.search(rf"^### {q}\. ", text, re.M)
    assert "**Answer:**" in text and "leaves out" in text and "90 % interval" in text
    # the Monte Carlo: its sample count, and its intervals contain the nominal run
    data = json.loads((tmp_path / "metrics.json").read_text())
    mc = [m for m in data["monte_carlo"] if m["tag"] == "mc"]
    assert len(mc) >= 200 and len({m["sample"] for m in mc}) * len(STRATEGIES) == len(mc)
    assert not [m for m in data["monte_carlo"] if "error" in m]
    for where in ("cycle", "paper"):
        summary = data["monte_carlo_summary"][where]
        for x, y in (("a", "c"), ("b", "c")):
            for q in ("E_electric", "E_hydraulic"):
                s = summary[f"{x}-{y}-{q}"]
                assert s["lo"] <= s["median"] <= s["hi"]
                assert s["lo"] <= s["nominal"] <= s["hi"], (where, x, y, q, s)
                # and the report prints it
                assert f"{q} ({x}) − ({y})" in text
    # each strategy's interval holds its nominal run's electric energy too
    main = data["main"]
    # the assumptions the Monte Carlo does not span, one at a time: more
    # churning on the piston pump or less on the gear pumps narrows the
    # gap, and so does less gear-pump slip; less piston-pump slip widens it
    alt = data["alternatives"]
    assert [r["label"].split(" (")[0] for r in alt] == [
        "nominal coefficients", "the piston pump churns as much as the gear pumps",
        "the gear pumps churn as little as the piston pump", "the piston pump slips a quarter as much",
        "the gear pumps slip half as much", "warm oil: 26 mPa.s instead of 40"]
    nominal = alt[0]
    assert nominal["a-c"] == pytest.approx(main["a"]["E_electric"] - main["c"]["E_electric"])
    assert nominal["b-c"] == pytest.approx(main["b"]["E_electric"] - main["c"]["E_electric"])
    for r, wider in zip(alt[1:5], (False, False, True, False)):
        for pair in ("a-c", "b-c"):
            assert (r[pair] > nominal[pair]) == wider, (r["label"], pair, r[pair], nominal[pair])
    assert "### What the answer rests on" in text and alt[1]["label"] in text
    # the warm oil is run, not extrapolated, and the omissions cite the run
    assert "Oil temperature" in text and "run directly" in text and "extrapolation" not in text
    for st in STRATEGIES:
        e = [m["E_electric"] for m in mc if m["strategy"] == st]
        lo, hi = np.quantile(e, [0.05, 0.95])
        assert lo <= main[st]["E_electric"] <= hi, st


@pytest.mark.parametrize("argv", [["--draws", "0"], ["--workers", "-2"], ["--draws", "-5"]])
def test_the_study_refuses_a_bad_count_before_it_runs(argv, capsys):
    """--draws 0 meant the default, -5 an empty Monte Carlo reported as
    done, --workers -2 a cluster of no workers that hung: each is now
    refused at once, with the reason."""
    from study import study
    with pytest.raises(SystemExit) as e:
        study.main(argv)
    assert e.value.code == 2
    assert "must be at least 1" in capsys.readouterr().err


def test_the_study_and_the_drive_refuse_what_they_cannot_write_or_run_before_they_run(capsys):
    """An --out that cannot be made failed only after all the runs; a drive
    step of 0 divided by zero, of 100 s ran to NaN figures with exit 0."""
    from study import study
    from cosim import drive
    assert study.main(["--out", "/dev/null/x"]) == 2
    assert "cannot write the report" in capsys.readouterr().err
    for step in ("0", "100", "nan"):
        with pytest.raises(SystemExit) as e:
            drive.main(["--step", step])
        assert e.value.code == 2
        assert "--step must be between" in capsys.readouterr().err


def test_the_study_refuses_a_wrong_fmu_and_a_misspelt_override_by_name(tmp_path, monkeypatch, capsys):
    """The Drivetrain named where a transmission belongs, or a text file,
    ended in a traceback about a missing variable or a bad zip; a misspelt
    parameter override was dropped in every run without a word (each run
    passes only the overrides its FMU has)."""
    from study import runner, study
    drivetrain = harness.ROOT / "fmu" / "Drivetrain.fmu"
    text = tmp_path / "not.fmu"
    text.write_text("not an archive")
    for path, says in ((drivetrain, "is the model Drivetrain; the digital runs need DigitalHydrostaticTransmission"),
                       (text, "is not an FMU"), (tmp_path / "none.fmu", "not found")):
        with pytest.raises(runner.FMUError, match=re.escape(says)):
            runner.run(runner.Case("a", "short"), {"digital": str(path)})
        monkeypatch.setitem(runner.FMUS, "digital", path)
        assert study.main(["--quick", "--out", str(tmp_path / "out")]) == 2
        assert says in capsys.readouterr().err
        monkeypatch.undo()
    with pytest.raises(runner.FMUError, match="no kind of FMU digitl"):
        runner.run(runner.Case("a", "short"), {"digitl": str(drivetrain)})
    with pytest.raises(runner.FMUError, match="no parameter 'relief_presure'"):
        runner.run(runner.Case("a", "short", parameters={"relief_presure": 1.6e7}))
    # A name only the other transmission has is passed over, as before.
    assert runner.run(runner.Case("c", "short", parameters={"switching_time_constant": 0.01}),
                      keep_series=False).metrics["strategy"] == "c"


@pytest.mark.parametrize("script,argv,says", [
    ("reference.py", ["--rtol", "0"], "--rtol must be between 0 and 1"),
    ("reference.py", ["--rtol", "2"], "--rtol must be between 0 and 1"),
    ("reference.py", ["--convergence", "--only", "no_such"], "no_such"),
    ("reference.py", ["--check", "--only", "startup"], "it takes no --only"),
    ("drivetrain.py", ["--check", "--only", "ramp_flat"], "it takes no --only"),
    ("drivetrain.py", ["--only", "no_such"], "unknown scenario 'no_such'"),
])
def test_the_reference_scripts_refuse_arguments_they_would_ignore(script, argv, says):
    """--check ran every self-check whatever --only named; an unknown
    --convergence name was a bare StopIteration; an rtol of 0 or 2 ran."""
    import subprocess
    r = subprocess.run([sys.executable, str(harness.ROOT / "tests" / "reference" / script), *argv],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and says in r.stdout + r.stderr, (r.returncode, r.stdout[-500:], r.stderr[-500:])
