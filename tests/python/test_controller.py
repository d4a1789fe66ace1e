"""The drive controller (docs/DriveController.md) against its page: the
sampling rule (every sample_period from the start time, the first when
initialisation ends, a sample at the end of a doStep with that step's
input, outputs held between samples) with communication steps smaller and
larger than the sample period; the scenario's six phases at their times;
the pump code and its bits; the flow demand and the anti-windup; the
brake; Model Exchange refused; parameters out of range refused. (The FMI
contract tests of test_fmi_calls, test_robustness and
test_model_description run for it too.)

The scenario (speed demand, grade, phase) is computed here from the page's
table, independently of the FMU."""

import math

import numpy as np
import pytest
from fmpy.fmi2 import FMU2Model, fmi2Error

import harness
from test_fmi_calls import status_of

MODEL = harness.MODELS[harness.CONTROLLER]
VARS = harness.variables_of(MODEL.fmu)
DEFAULTS = {n: float(v.start) for n, v in VARS.items() if v.causality == "parameter"}
T = DEFAULTS["sample_period"]
REALS = ["brake_command", "road_grade", "speed_setpoint", "flow_demand"]
INTEGERS = ["pump_code", "drive_phase"]
BOOLEANS = ["pump1_on", "pump2_on", "pump3_on", "pump4_on"]


def params(**kw):
    p = dict(DEFAULTS)
    p.update(kw)
    return p


def ramp(dt, d):
    """The share of a ramp of duration d done dt after it began."""
    if d > 0:
        return min(max(dt / d, 0.0), 1.0)
    return 1.0 if dt >= 0 else 0.0


def demand(p, t):
    """docs/DriveController.md "The scenario": (phase, v*, grade, whether a
    drive off or restart began less than brake_release_delay ago)."""
    if t < p["t_drive_off"]:
        return 0, 0.0, 0.0, False
    if t < p["t_climb"]:
        return (1, p["cruise_speed"] * ramp(t - p["t_drive_off"], p["ramp_time"]), 0.0,
                t < p["t_drive_off"] + p["brake_release_delay"])
    climbed = p["climb_grade"] * ramp(p["t_crest"] - p["t_climb"], p["grade_ramp_time"])
    if t < p["t_crest"]:
        return 2, p["cruise_speed"], p["climb_grade"] * ramp(t - p["t_climb"], p["grade_ramp_time"]), False
    if t < p["t_stop"]:
        s = ramp(t - p["t_crest"], p["grade_ramp_time"])
        return 3, p["cruise_speed"], climbed + (p["descent_grade"] - climbed) * s, False
    if t < p["t_restart"]:
        v = p["cruise_speed"] * (1 - ramp(t - p["t_stop"], p["ramp_time"]))
        return (4 if v > 0 else 5), v, p["descent_grade"], False
    return (6, p["cruise_speed"] * ramp(t - p["t_restart"], p["ramp_time"]), p["descent_grade"],
            t < p["t_restart"] + p["brake_release_delay"])


def kv(p):
    """Oil per metre travelled, q_s i / r."""
    return p["motor_displacement"] * p["gear_ratio"] / p["wheel_radius"]


def level(p):
    """The flow of one level of the pump code, w_p q_1."""
    return p["pump_speed_nominal"] * p["smallest_displacement"]


class Controller:
    """A controller instance: set its parameters and input, step it, read
    every output as a dict."""

    def __init__(self, start=0.0, v0=0.0, name="ctl", **parameters):
        self.inst = harness.Instance(MODEL.fmu, name=name)
        self.f = self.inst.fmu
        self.p = params(**parameters)
        self.f.setupExperiment(startTime=start)
        self.f.enterInitializationMode()
        self.inst.set(parameters)
        self.inst.set({"vehicle_speed": v0})
        self.f.exitInitializationMode()
        self.t = start

    def set(self, v):
        self.inst.set({"vehicle_speed": v})

    def step(self, h):
        self.f.doStep(self.t, h)
        self.t += h

    def out(self):
        f, vr = self.f, self.inst.vr
        o = dict(zip(REALS, f.getReal([vr(n) for n in REALS])))
        o.update(zip(INTEGERS, f.getInteger([vr(n) for n in INTEGERS])))
        o.update(zip(BOOLEANS, f.getBoolean([vr(n) for n in BOOLEANS])))
        return o

    def free(self):
        self.inst.free()


def run(h, t_stop, speed=lambda t: 0.0, **kw):
    """The outputs after each doStep of h (and after initialisation), the
    input set at each communication point from speed(t)."""
    c = Controller(**kw)
    n = int(round(t_stop / h))
    rows = [(0.0, c.out())]
    for k in range(n):
        c.set(speed(k * h))
        c.step(h)
        rows.append(((k + 1) * h, c.out()))
    c.free()
    return rows


def last_sample(t, start=0.0, period=T):
    """The time of the last sample at or before t (to rounding)."""
    k = math.floor((t - start) / period + 1e-9)
    return start + k * period


# ------------------------------------------------------------------ sampling

def test_the_first_sample_is_taken_when_initialisation_ends():
    # Standing, the vehicle at rest: the brake holds it, no pump delivers.
    c = Controller()
    o = c.out()
    assert (o["brake_command"], o["pump_code"], o["drive_phase"], o["speed_setpoint"], o["road_grade"]) == \
        (1.0, 0, 0, 0.0, 0.0)
    c.free()
    # With the input set before initialisation ends: it is sampled then.
    c = Controller(v0=-0.3, speed_integral_gain=0.0)
    p = c.p
    o = c.out()
    assert o["flow_demand"] == pytest.approx(kv(p) * p["speed_gain"] * 0.3, rel=1e-12)
    assert o["pump_code"] == round(o["flow_demand"] / level(p)) > 0
    # Rolling backwards faster than stop_speed: not held, but braked by the
    # overspeed law (e_b = -v, its integral after one sample).
    assert o["brake_command"] == pytest.approx(p["brake_gain"] * 0.3 + p["brake_integral_gain"] * 0.3 * T,
                                               rel=1e-12)
    c.free()


def test_outputs_read_in_initialization_mode_are_the_first_samples():
    # A master initialising the coupled FMUs passes the controller's outputs
    # on in Initialization Mode: they must be those the first sample gives,
    # from what is set so far (before, the start values: brake 0).
    for v0, gain in ((0.0, None), (-0.3, 0.0), (0.5, None)):
        inst = harness.Instance(MODEL.fmu, name="init")
        f, vr = inst.fmu, inst.vr
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        if gain is not None:
            inst.set({"speed_integral_gain": gain})
        inst.set({"vehicle_speed": v0})
        names = REALS + INTEGERS + BOOLEANS
        def read():
            return (f.getReal([vr(n) for n in REALS]), f.getInteger([vr(n) for n in INTEGERS]),
                    f.getBoolean([vr(n) for n in BOOLEANS]))
        during = read()
        if v0 == 0.0:
            assert during[0][0] == 1.0  # standing: the brake already holds
        f.exitInitializationMode()
        assert read() == during, f"v0 = {v0}: {names}"
        inst.free()


@pytest.mark.parametrize("start", [0.0, 5.0, 0.003])
def test_samples_are_taken_every_period_from_the_start_time(start):
    p = params()
    c = Controller(start=start)
    phase, vs, grade, _ = demand(p, start)
    o = c.out()
    assert (o["drive_phase"], o["speed_setpoint"], o["road_grade"]) == (phase, pytest.approx(vs, abs=1e-15), grade)
    # 1 ms steps through the drive off: the demand moves only at the
    # samples start + k T, and is the page's demand there.
    for k in range(3000):
        c.step(1e-3)
        ts = last_sample(c.t, start)
        phase, vs, grade, _ = demand(p, ts)
        o = c.out()
        assert o["drive_phase"] == phase, (c.t, ts)
        assert o["speed_setpoint"] == pytest.approx(vs, rel=1e-12, abs=1e-15), (c.t, ts)
    c.free()


@pytest.mark.parametrize("h", [1e-3, 4e-3, 1e-2, 2.5e-2, 0.1, 0.73])
def test_outputs_hold_between_samples_and_follow_the_last_one(h):
    """Steps smaller and larger than the sample period, the speed demand
    ramping (drive off at 0): after each step every output is that of the
    last sample at or before its end."""
    p = params(t_drive_off=0.0)
    rows = run(h, 3.0, speed=lambda t: 0.5, t_drive_off=0.0)
    prev = None
    for t, o in rows[1:]:
        ts = last_sample(t)
        _, vs, _, _ = demand(p, ts)
        assert o["speed_setpoint"] == pytest.approx(vs, rel=1e-12), (t, ts)
        if prev is not None and last_sample(prev[0]) == ts:
            assert o == prev[1], t  # no sample in the step: everything held
        prev = (t, o)


def test_the_outputs_that_hold_between_samples_are_declared_discrete():
    # FMI 2.0: a variable that changes only at discrete instants is
    # "discrete"; the solver models' Real outputs are "continuous"
    for ident in harness.MODELS:
        md = harness.model_description(harness.MODELS[ident].fmu)
        sampled = ident == "DriveController"
        for v in md.modelVariables:
            if v.causality in ("output", "local"):
                want = "discrete" if sampled or v.type != "Real" else "continuous"
                assert v.variability == want, (ident, v.name, v.variability)


def test_a_sample_at_the_end_of_a_step_takes_that_steps_input():
    """A new speed at every communication point: the sample at the end of
    each step reads the input set at its start (flow demand with no
    integral: k_v v*/eta_v + k_v K_p (v* - v)); between samples (steps of
    T/2), the outputs ignore the input."""
    kw = dict(t_drive_off=0.0, ramp_time=0.0, speed_integral_gain=0.0)
    p = params(**kw)
    want = lambda v: kv(p) * (p["cruise_speed"] / p["volumetric_efficiency_estimate"]  # noqa: E731
                              + p["speed_gain"] * (p["cruise_speed"] - v))
    rng = np.random.default_rng(7)
    for h in (T, T / 2, T / 5):
        c = Controller(**kw)
        held = c.out()
        for k in range(int(round(1.0 / h))):
            v = float(rng.uniform(1.0, 1.4))
            c.set(v)
            c.step(h)
            o = c.out()
            if abs(c.t / T - round(c.t / T)) < 1e-9:
                assert o["flow_demand"] == pytest.approx(want(v), rel=1e-12), (h, c.t)
                held = o
            else:
                assert o == held, (h, c.t)
        c.free()
    # A step over several samples: all of them read the input of that step.
    c = Controller(**kw)
    c.set(1.1)
    c.step(0.095)
    assert c.out()["flow_demand"] == pytest.approx(want(1.1), rel=1e-12)
    c.free()


def test_large_and_small_communication_steps_give_the_same_samples():
    """The default scenario's 42 s with the input changing every second:
    steps of 1 ms, T, 50 ms and 1 s see the same outputs at each second."""
    speed = lambda t: [0.0, 0.3, 0.9, 1.25, 1.1, 0.7][int(round(t)) % 6] if t >= 1 else 0.0  # noqa: E731
    runs = {}
    for h in (1e-3, T, 0.05, 1.0):
        per = int(round(1.0 / h))
        c = Controller()
        out = [c.out()]
        for k in range(int(round(42.0 / h))):
            c.set(speed(math.floor(k * h + 1e-9)))
            c.step(h)
            if (k + 1) % per == 0:
                out.append(c.out())
        c.free()
        runs[h] = out
    for h in (1e-3, 0.05, 1.0):
        assert len(runs[h]) == len(runs[T]) == 43
        for s, (a, b) in enumerate(zip(runs[h], runs[T])):
            assert a == pytest.approx(b, rel=1e-12, abs=1e-15), (h, s)


# ------------------------------------------------------------------ the scenario

@pytest.mark.parametrize("kw", [{}, dict(t_drive_off=0.5, cruise_speed=2.0, ramp_time=1.0, t_climb=3.0,
                                         climb_grade=0.2, grade_ramp_time=2.0, t_crest=6.0, descent_grade=-0.05,
                                         t_stop=9.0, t_restart=12.0)], ids=["defaults", "other"])
def test_the_scenarios_six_phases_at_their_times(kw):
    p = params(**kw)
    stop = p["t_restart"] + p["ramp_time"] + 2.0
    # The vehicle follows the demand (a perfect drive), so the brake lets go.
    c = Controller(**kw)
    seen = {}
    rows = [(0.0, c.out())]
    for k in range(int(round(stop / T))):
        c.set(rows[-1][1]["speed_setpoint"])
        c.step(T)
        rows.append((c.t, c.out()))
    c.free()
    for k, (t, o) in enumerate(rows):
        ts = k * T
        phase, vs, grade, _ = demand(p, ts)
        assert o["drive_phase"] == phase, ts
        assert o["speed_setpoint"] == pytest.approx(vs, rel=1e-12, abs=1e-15), ts
        assert o["road_grade"] == pytest.approx(grade, rel=1e-12, abs=1e-15), ts
        seen.setdefault(o["drive_phase"], ts)
    assert list(seen) == [0, 1, 2, 3, 4, 5, 6]
    starts = [0.0, p["t_drive_off"], p["t_climb"], p["t_crest"], p["t_stop"], p["t_stop"] + p["ramp_time"],
              p["t_restart"]]
    assert [seen[i] for i in range(7)] == pytest.approx(starts, abs=1e-9)
    # The levels: cruise after the ramps, the climb's and the descent's grades.
    at = dict((round(t / T), o) for t, o in rows)
    o = at[round((p["t_climb"] - T) / T)]
    assert o["speed_setpoint"] == p["cruise_speed"]
    o = at[round((p["t_crest"] - T) / T)]
    assert o["road_grade"] == pytest.approx(p["climb_grade"])
    o = at[round((p["t_restart"] - T) / T)]
    assert (o["speed_setpoint"], o["road_grade"]) == (0.0, pytest.approx(p["descent_grade"]))
    assert rows[-1][1]["speed_setpoint"] == p["cruise_speed"]


# ------------------------------------------------------------------ pump code and flow demand

def test_pump_code_is_the_rounded_flow_demand_and_its_bits_are_the_pumps():
    """Over the whole default scenario with a vehicle that lags the demand
    (every level of the code is met): pump i delivers when bit i-1 of
    pump_code is set, and pump_code = round(Q* / (w_p q_1)) in 0..15."""
    p = params()
    c = Controller()
    v, codes = 0.0, set()
    for k in range(int(round(42.0 / T))):
        c.set(v)
        c.step(T)
        o = c.out()
        code = o["pump_code"]
        codes.add(code)
        assert [o[f"pump{i + 1}_on"] for i in range(4)] == [bool(code >> i & 1) for i in range(4)], c.t
        want = min(max(math.floor(o["flow_demand"] / level(p) + 0.5), 0), 15)
        assert code == want, (c.t, o["flow_demand"] / level(p))
        # A crude vehicle: it follows its demand with a lag of 0.5 s.
        v += (o["speed_setpoint"] - v) * T / 0.5
    c.free()
    assert {0, 15} <= codes and len(codes) >= 8, codes


def test_flow_demand_is_feed_forward_plus_pi_on_the_speed_error():
    p = params()
    rng = np.random.default_rng(3)
    c = Controller(start=5.0)  # cruising: v* = cruise
    integral = None
    for k in range(200):
        v = float(rng.uniform(1.1, 1.3))
        c.set(v)
        c.step(T)
        o = c.out()
        e = p["cruise_speed"] - v
        # Q* = k_v v*/eta_v + k_v (K_p e + K_i I): the integral I it implies
        # grows by e T per sample (the code is off its limits here).
        assert 0 < o["pump_code"] < 15
        i_now = (o["flow_demand"] / kv(p) - p["cruise_speed"] / p["volumetric_efficiency_estimate"]
                 - p["speed_gain"] * e) / p["speed_integral_gain"]
        if integral is not None:
            assert i_now - integral == pytest.approx(e * T, rel=1e-6, abs=1e-12), k
        integral = i_now
    c.free()


def test_each_gain_declares_the_unit_its_law_gives_it():
    """Q* = k_v (v*/eta_v + K_p e + K_i integral of e) in m3/s with k_v in
    m3/m makes K_p e a speed and K_i a rate: K_p is dimensionless, K_i in
    1/s (they were declared 1/s and 1/s2); b = K_b e_b + K_bi integral of
    e_b is dimensionless. Checked on the declared base units, and K_p
    measured to act without a time factor at two sample periods."""
    md = harness.model_description(MODEL.fmu)
    base = {u.name: u.baseUnit for u in md.unitDefinitions}
    dims = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

    def of(name):
        b = base[VARS[name].unit]
        return np.array([getattr(b, d, 0) or 0 for d in dims]) if b is not None else np.zeros(len(dims))

    metre, second = np.eye(len(dims))[1], np.eye(len(dims))[2]
    speed, distance = metre - second, metre
    assert np.array_equal(of("speed_gain") + speed, speed)
    assert np.array_equal(of("speed_integral_gain") + distance, speed)
    assert np.array_equal(of("brake_gain") + speed, np.zeros(len(dims)))
    assert np.array_equal(of("brake_integral_gain") + distance, np.zeros(len(dims)))
    p = params()
    for period in (0.01, 0.1):
        q = []
        for gain in (2.0, 3.0):
            c = Controller(start=5.0, v0=1.0, sample_period=period, speed_gain=gain, speed_integral_gain=0.0)
            q.append(c.out()["flow_demand"])
            c.free()
        assert q[1] - q[0] == pytest.approx(kv(p) * (p["cruise_speed"] - 1.0), rel=1e-9), period


def test_anti_windup_holds_the_integral_at_the_limits():
    p = params()
    c = Controller()

    def integral(o, e):
        """The integral of the speed error a flow demand implies."""
        return (o["flow_demand"] / kv(p) - o["speed_setpoint"] / p["volumetric_efficiency_estimate"]
                - p["speed_gain"] * e) / p["speed_integral_gain"]

    # The vehicle does not move: after the drive off the code saturates at
    # 15, and the integral holds instead of winding up.
    for _ in range(700):
        c.step(T)
    held = []
    for _ in range(100):
        c.step(T)
        held.append(c.out())
    assert all(o["pump_code"] == 15 for o in held)
    assert len({o["flow_demand"] for o in held}) == 1  # v* and e constant, the integral held
    # (The output is computed with the integral updated by the sample's
    # error, e T on top of the one held: docs/DriveController.md.)
    i_held = integral(held[-1], p["cruise_speed"]) - p["cruise_speed"] * T
    assert 0 < i_held < 0.5  # what it gathered below the limit, early in the drive off
    # The vehicle now overruns the demand: the code leaves its limit at the
    # next sample (a wound-up integral of ~7 m would keep it at 15 for
    # seconds).
    c.set(p["cruise_speed"] + 0.4)
    c.step(T)
    o = c.out()
    assert o["pump_code"] < 15
    # And at the lower limit: far too fast, the code at 0, the integral held.
    c.set(p["cruise_speed"] + 3.0)
    zeros = []
    for _ in range(200):
        c.step(T)
        zeros.append(c.out())
    assert all(o["pump_code"] == 0 for o in zeros)
    assert len({o["flow_demand"] for o in zeros[1:]}) == 1
    # Back at the demand: the integral is where it was (but the one
    # sample's -0.4 T off the limit), not 2 s of -3 m/s lower.
    c.set(p["cruise_speed"])
    c.step(T)
    i_back = integral(c.out(), 0.0)
    assert i_held - 0.4 * T - 1e-9 <= i_back <= i_held + 1e-9
    c.free()


def test_the_speed_integral_is_reset_while_the_brake_holds_the_vehicle():
    p = params()
    # From 30 s the stop's ramp still demands speed with the vehicle at
    # rest, so the integral grows until the hold; then restarted: right
    # after the release delay, with the vehicle still at rest, the flow
    # demand is that of an integral that starts from 0 at the restart's
    # first sample.
    c = Controller(start=30.0)
    c.set(0.0)
    for _ in range(599):
        c.step(T)
    o = c.out()  # 35.99 s
    assert (o["drive_phase"], o["brake_command"], o["pump_code"]) == (5, 1.0, 0)
    c.step(T)
    c.step(T)  # the restart's second sample, 36.01 s
    _, vs, _, _ = demand(p, 36.0 + T)
    o = c.out()
    e = vs - 0.0
    base = kv(p) * (vs / p["volumetric_efficiency_estimate"] + p["speed_gain"] * e)
    # The integral over two samples at most (36.0 and 36.01 s).
    assert base <= o["flow_demand"] <= base + kv(p) * p["speed_integral_gain"] * 2 * e * T + 1e-15
    c.free()


# ------------------------------------------------------------------ the brake

@pytest.mark.parametrize("v,full", [(0.0, True), (0.04, True), (-0.04, True), (0.06, False), (-0.2, False)])
def test_the_brake_holds_at_standstill_with_no_demand(v, full):
    for start in (0.0, 32.0):  # standing (phase 0) and the hold (phase 5)
        c = Controller(start=start, v0=v)
        for _ in range(50):
            c.step(T)
            b = c.out()["brake_command"]
            assert (b == 1.0) == full, (start, v, b)
        c.free()


@pytest.mark.parametrize("delay", [0.3, 0.5])
def test_the_brake_stays_on_for_the_release_delay_after_a_drive_off_or_restart(delay):
    p = params(brake_release_delay=delay)
    for t0, start in ((p["t_drive_off"], 0.5), (p["t_restart"], 35.0)):
        c = Controller(start=start, brake_release_delay=delay)
        while c.t < t0 + delay + 0.2:
            c.step(T)
            ts = last_sample(c.t, start)
            b = c.out()["brake_command"]
            if ts < t0 + delay - 1e-9:
                assert b == 1.0, (t0, ts)  # standing, then releasing
            else:
                assert b == 0.0, (t0, ts)  # the vehicle below the demand: no brake
        c.free()


@pytest.mark.parametrize("x", [-0.05, 0.0, 0.1, 0.3, 0.6])
def test_the_brake_is_proportional_to_the_overspeed_beyond_the_margin(x):
    """With no integral gain: b = clamp(K_b (v - v* - m), 0, 1), the margin
    m while v* > 0, none once v* = 0."""
    p = params(brake_integral_gain=0.0)
    for start, margin in ((5.0, p["brake_margin"]), (32.0, 0.0)):
        _, vs, _, _ = demand(p, start)
        # (Stopped, above stop_speed: not held.)
        v = vs + margin + x if vs > 0 else p["stop_speed"] + 0.01 + max(x, 0.0)
        c = Controller(start=start, v0=v, brake_integral_gain=0.0)
        for _ in range(20):
            c.step(T)
            want = min(max(p["brake_gain"] * (v - vs - margin), 0.0), 1.0)
            assert c.out()["brake_command"] == pytest.approx(want, rel=1e-12, abs=1e-15), (start, x)
        c.free()


@pytest.mark.parametrize("x", [-0.05, 0.1, 0.3, 0.6])
def test_a_vehicle_rolling_backwards_is_braked(x):
    """The drive only goes forwards: rolling back by x beyond the margin is
    overspeed, e_b = -v - m, in the stand and the hold (v* = 0, no margin;
    v = -(stop_speed + 0.01 + max(x, 0)), clear of the hold at rest) and in
    the climb (v* > 0, margin m; v = -(m + x), so x < 0 is not braked)."""
    p = params(brake_integral_gain=0.0)
    for start, margin in ((0.5, 0.0), (32.0, 0.0), (12.0, p["brake_margin"])):
        _, vs, _, _ = demand(p, start)
        extra = p["stop_speed"] + 0.01 if vs == 0 else 0.0
        v = -(margin + extra + max(x, 0.0) if vs == 0 else margin + x)
        c = Controller(start=start, v0=v, brake_integral_gain=0.0)
        for _ in range(20):
            c.step(T)
            want = min(max(p["brake_gain"] * (-v - margin), 0.0), 1.0)
            assert c.out()["brake_command"] == pytest.approx(want, rel=1e-12, abs=1e-15), (start, x)
        c.free()


def test_the_brake_integrates_the_overspeed_and_holds_at_its_limits():
    """b = clamp(K_b e_b + K_bi I_b): a constant overspeed raises the brake
    by K_bi e_b T per sample; the integral is kept >= 0 (no underspeed
    stored to unwind) and holds at the limit (within the one sample's
    increment of it that the FMU stops short by: see the next test)."""
    p = params()
    x = 0.3
    c = Controller(start=5.0)
    # Below the demand for a second: nothing stored.
    c.set(p["cruise_speed"] - 0.3)
    for _ in range(100):
        c.step(T)
        assert c.out()["brake_command"] == 0.0
    c.set(p["cruise_speed"] + p["brake_margin"] + x)
    b = []
    for _ in range(300):
        c.step(T)
        b.append(c.out()["brake_command"])
    # The first sample: the proportional part and one sample's integral.
    assert b[0] == pytest.approx(p["brake_gain"] * x + p["brake_integral_gain"] * x * T, rel=1e-9)
    inc = p["brake_integral_gain"] * x * T
    steps = np.diff(b)
    rising = int(np.argmax(steps < inc / 2))  # where it stops rising
    assert rising > 50
    np.testing.assert_allclose(steps[:rising], inc, rtol=1e-6)
    # Then held, at the limit.
    assert np.all(np.array(b[rising + 1:]) == b[-1])
    assert 1.0 - inc <= b[-1] <= 1.0
    # At 1 for a while: the integral held, so a smaller overspeed lowers the
    # brake at the next sample.
    c.set(p["cruise_speed"] + p["brake_margin"] + x / 5)
    c.step(T)
    assert c.out()["brake_command"] < 1.0
    c.free()


# (Once a bug: the anti-windup refused the update that would take the law
# beyond 1 and kept the old integral, so the command held at 0.999.)
def test_the_brake_reaches_its_limit_before_the_integral_holds():
    p = params()
    c = Controller(start=5.0, v0=p["cruise_speed"] + p["brake_margin"] + 0.3)
    for _ in range(300):
        c.step(T)
    assert c.out()["brake_command"] == 1.0
    c.free()


# ------------------------------------------------------------------ the FMI side

def test_model_exchange_is_refused_at_instantiation():
    md = harness.model_description(MODEL.fmu)
    assert md.modelExchange is None
    log = harness.Log()
    name = harness.unique("me")
    me = FMU2Model(guid=md.guid, unzipDirectory=harness.driver.unzipped(MODEL.fmu),
                   modelIdentifier=MODEL.id, instanceName=name)
    with pytest.raises(Exception, match="Failed to instantiate"):
        me.instantiate(callbacks=harness.callbacks(log, name))
    assert [(s, m) for s, _, m in log.messages] == [(fmi2Error, "fmi2Instantiate: DriveController offers "
                                                                "Co-Simulation only")]


@pytest.mark.parametrize("name,bad", [("sample_period", 0.0), ("sample_period", -0.01), ("cruise_speed", 10.5),
                                      ("climb_grade", 1.2), ("descent_grade", -1.01),
                                      ("volumetric_efficiency_estimate", 0.05), ("brake_gain", -1.0),
                                      ("brake_integral_gain", -1.0), ("ramp_time", float("nan"))])
def test_parameters_out_of_range_are_refused_with_the_reason(name, bad):
    inst = harness.Instance(MODEL.fmu)
    f = inst.fmu
    assert status_of(lambda: f.setReal([inst.vr(name)], [bad])) == fmi2Error
    assert name in inst.log.text()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    assert status_of(lambda: f.setReal([inst.vr(name)], [bad])) == fmi2Error
    assert inst.get([name]) == [DEFAULTS[name]]
    f.exitInitializationMode()
    f.doStep(0.0, T)
    inst.free()


def test_a_tolerance_has_nothing_to_act_on():
    """No solver: any tolerance gives the same samples."""
    outs = []
    for tol in (1e-4, 1e-8, None):
        inst = harness.Instance(MODEL.fmu)
        inst.fmu.setupExperiment(tolerance=tol, startTime=0.0)
        inst.fmu.enterInitializationMode()
        inst.fmu.exitInitializationMode()
        for k in range(300):
            inst.fmu.doStep(k * T, T)
        outs.append(inst.outputs())
        inst.free()
    assert outs[0] == outs[1] == outs[2]


@pytest.mark.parametrize("tol", [0.0, -1.0, float("nan")])
def test_a_tolerance_that_is_none_is_refused(tol):
    """As by the models with a solver: fmi2Error with the reason, and the
    instance can still be set up and run."""
    inst = harness.Instance(MODEL.fmu)
    assert status_of(lambda: inst.fmu.setupExperiment(tolerance=tol, startTime=0.0)) == fmi2Error
    assert "must be a positive finite number" in inst.log.text()
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
    inst.fmu.doStep(0.0, T)
    inst.free()


def test_the_phases_must_begin_in_order():
    inst = harness.Instance(MODEL.fmu, name="order")
    f = inst.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    inst.set({"t_climb": 0.5})  # before t_drive_off = 1 s
    from test_fmi_calls import status_of
    from fmpy.fmi2 import fmi2Error
    assert status_of(lambda: f.exitInitializationMode()) == fmi2Error
    assert "must begin in order" in inst.log.text()
    inst.free()


@pytest.mark.parametrize("kw", [dict(t_climb=3.5), dict(t_restart=30.5), dict(ramp_time=7.5)])
def test_a_speed_ramp_must_end_before_the_next_phase(kw):
    """The drive-off's ramp (1 s + 3 s) before the climb (8 s), the stop's
    (28 s + 3 s) before the restart (36 s): cut short, the demand would jump
    (at t_climb = 3.5 s from 1.0 to 1.2 m/s, at t_restart = 30.5 s from
    0.2 m/s to 0)."""
    from test_fmi_calls import status_of
    from fmpy.fmi2 import fmi2Error
    inst = harness.Instance(MODEL.fmu, name="ramps")
    f = inst.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    inst.set(kw)
    assert status_of(lambda: f.exitInitializationMode()) == fmi2Error
    assert "must end by" in inst.log.text()
    inst.free()
    # At the limit, accepted.
    c = Controller(ramp_time=4.0, t_restart=32.0)
    c.step(T)
    c.free()
