"""The same FMU as Model Exchange: fmpy's CVode integrates it through the
core scenarios; the ME state machine; analytic directional derivatives in
both interfaces against finite differences. Tests that take `me_model` run
for each FMU that offers Model Exchange (harness.MODELS[...].me says how to
drive it), `model` for every FMU."""

import ctypes

import numpy as np
import pytest
from fmpy.fmi2 import fmi2Error

import harness
from test_fmi_calls import status_of
from harness import deviation
from test_reference import OUTPUTS

STATES = ["pump_pressure", "motor_pressure", "motor_speed", "relief_lag_flow", "E_pump", "E_load",
          "E_relief", "E_valve", "E_leakage", "E_friction", "E_makeup"]
BASE_INPUTS = ["pump_speed", "valve_opening", "load_torque"]


def real_inputs(model):
    """The Real inputs the directional derivatives are checked by."""
    return model.me["knowns"]

_me = {}
NS = len(STATES)


def _arr(values=None, n=NS):
    a = (ctypes.c_double * n)()
    if values is not None:
        for i, v in enumerate(values):
            a[i] = v
    return a


def _ns(f):
    """How many states this instance has (17 for the digital FMU, whose
    first eleven are STATES; the traditional one adds the swash plate's
    `displacement`)."""
    return getattr(f, "ns", NS)


def get_states(f):
    a = _arr(n=_ns(f))
    f.getContinuousStates(a, _ns(f))
    return np.array(list(a))


def set_states(f, x):
    f.setContinuousStates(_arr(x, len(x)), len(x))


def get_derivatives(f):
    a = _arr(n=_ns(f))
    f.getDerivatives(a, _ns(f))
    return np.array(list(a))


def get_nominals(f):
    a = _arr(n=_ns(f))
    f.getNominalsOfContinuousStates(a, _ns(f))
    return np.array(list(a))


def me_run(name):
    if name not in _me:
        _me[name] = harness.simulate_me(harness.scenario(name), OUTPUTS)
    return _me[name]


def instantaneous_peaks(ref):
    """In Model Exchange there is no communication step: the peak outputs
    are the pressures themselves (docs/model.md §10a)."""
    ref = dict(ref)
    for o in OUTPUTS:
        if o.endswith("_peak"):
            ref[o] = ref[o.removesuffix("_peak")]
    return ref


@pytest.mark.parametrize("name", harness.scenario_names())
def test_cvode_on_the_model_exchange_fmu_matches_the_reference(name):
    ref = instantaneous_peaks(harness.load_reference(name))
    res = me_run(name)
    bad = [f"{o}: {d:.2e} of range at t = {ref['time'][k]:.3f} s"
           for o in OUTPUTS for d, k in [deviation(res, ref, o)] if d > 1e-4]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("name", ["startup", "idle_restart", "load_steps"])
def test_model_exchange_and_co_simulation_agree(name):
    """The two interfaces agree with each other, to 1e-4 of range: a
    consistency check, which a fault both share passes (the reference
    judges each: test_outputs_match_the_reference, and for Model Exchange
    test_cvode_on_the_model_exchange_fmu_matches_the_reference)."""
    me = me_run(name)
    cs = instantaneous_peaks(harness.simulate(harness.scenario(name), OUTPUTS))
    bad = [f"{o}: {d:.2e}" for o in OUTPUTS for d, _ in [deviation(me, cs, o)] if d > 1e-4]
    assert not bad, "\n".join(bad)


class ME:
    """An FMU2Model instance driven by hand."""

    def __init__(self, model=harness.MODELS[harness.DIGITAL]):
        inst = harness.Instance(model.fmu, name="me", kind="me")
        self.md, self.vars, self.log, self.fmu = inst.md, inst.vars, inst.log, inst.fmu
        self.states = [d.variable.derivative.name for d in self.md.derivatives]
        self.fmu.ns = len(self.states)

    def vr(self, n):
        return self.vars[n].valueReference


def started_me(model=harness.MODELS[harness.DIGITAL], params=None, inputs=None):
    """An ME instance in continuous-time mode, with the model's ME start
    inputs (for a transmission: the start-up's pump speed) unless told."""
    m = ME(model)
    f = m.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    for name, value in (params or {}).items():
        f.setReal([m.vr(name)], [value])
    for name, value in (model.me["start_inputs"] if inputs is None else inputs).items():
        f.setReal([m.vr(name)], [value])
    f.exitInitializationMode()
    f.newDiscreteStates()
    f.enterContinuousTimeMode()
    return m


def test_model_exchange_state_machine(me_model):
    model = me_model
    m = ME(model)
    f = m.fmu
    x = np.zeros(_ns(f))
    assert status_of(lambda: get_derivatives(f)) == fmi2Error
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    # Event mode: no continuous states may be set, no doStep.
    assert status_of(lambda: set_states(f, x)) == fmi2Error
    assert "not allowed in state EventMode" in m.log.text()
    do_step = f.dll.fmi2DoStep
    do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    do_step.restype = ctypes.c_int
    assert do_step(f.component, 0.0, 1e-3, 1) == fmi2Error
    f.newDiscreteStates()
    f.enterContinuousTimeMode()
    assert status_of(lambda: f.newDiscreteStates()) == fmi2Error
    assert status_of(lambda: f.enterContinuousTimeMode()) == fmi2Error
    # Wrong sizes and non-finite states are refused; the states are kept.
    before = get_states(f)
    assert status_of(lambda: set_states(f, x[:3])) == fmi2Error
    bad = before.copy()
    bad[2] = np.nan
    assert status_of(lambda: set_states(f, bad)) == fmi2Error
    assert "not finite" in m.log.text()
    assert list(get_states(f)) == list(before)
    assert all(n > 0 for n in get_nominals(f))
    f.terminate()
    f.freeInstance()


def test_model_exchange_calls_are_refused_by_a_co_simulation_instance(model):
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    ns = len(model.me["states"]) if model.me else 0
    x = _arr(n=max(ns, NS))
    get_der = f.dll.fmi2GetDerivatives
    get_der.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_size_t]
    set_time = f.dll.fmi2SetTime
    set_time.argtypes = [ctypes.c_void_p, ctypes.c_double]
    set_states = f.dll.fmi2SetContinuousStates
    set_states.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_size_t]
    new_discrete = f.dll.fmi2EnterEventMode
    new_discrete.argtypes = [ctypes.c_void_p]
    assert get_der(f.component, x, NS) == fmi2Error
    assert get_der(f.component, x, ns) == fmi2Error
    assert set_time(f.component, 0.1) == fmi2Error
    assert set_states(f.component, x, ns) == fmi2Error
    assert new_discrete(f.component) == fmi2Error
    assert "is for ModelExchange instances; this one is CoSimulation" in inst.log.text()
    assert "not allowed in state" not in inst.log.text()
    # The instance is unharmed: it steps from where it was.
    f.doStep(0.0, model.dt)
    inst.free()


def test_a_non_finite_output_is_refused_by_name(me_model):
    """States an importer sets may be finite while an output of them is
    not (a stored energy of a 1e200 state): fmi2GetReal then answers
    fmi2Error and names the variable; the others still read."""
    m = started_me(me_model)
    f = m.fmu
    x = get_states(f)
    x[0] = 1e200
    set_states(f, x)
    assert status_of(lambda: f.getReal([m.vr("E_stored")])) == fmi2Error
    assert "E_stored (value reference" in m.log.text() and "inf, not finite" in m.log.text()
    assert np.isfinite(f.getReal([m.vr("E_pump" if "E_pump" in m.vars else "E_in")])[0])
    f.terminate()
    f.freeInstance()


def test_the_states_nominals_are_declared_in_the_model_description(me_model):
    """Importers that scale their tolerances from modelDescription.xml
    (the nominal of each state, here through its declared type) get what
    fmi2GetNominalsOfContinuousStates gives: 1e7 Pa, not 1, for a pressure.
    FMI 2.0 allows the call from instantiation on (an importer sets its
    tolerances before initialising); it was refused there."""
    fresh = ME(me_model)  # instantiated: no set-up, no initialisation
    before = list(get_nominals(fresh.fmu))
    fresh.fmu.freeInstance()
    m = started_me(me_model)
    declared = {}
    for v in m.md.modelVariables:
        n = v.nominal if v.nominal is not None else getattr(v.declaredType, "nominal", None)
        if n is not None:
            declared[v.name] = float(n)
    missing = [s for s in m.states if s not in declared]
    assert not missing, f"states without a declared nominal: {missing}"
    assert list(get_nominals(m.fmu)) == [declared[s] for s in m.states] == before
    if me_model.kind == "transmission":
        assert declared["pump_pressure"] == 1e7 and declared["E_makeup"] == 1.0
    m.fmu.terminate()
    m.fmu.freeInstance()


def test_a_stuck_shaft_breaks_away_in_event_mode(me_model):
    """The transmission's motor shaft, the drivetrain's wheels: stuck at the
    start, they break away in event mode once the driving torque exceeds
    the resisting one (for a transmission: the motor line above M/q_s =
    126 bar; for the drivetrain: a shaft twist beyond the rolling
    resistance and the gear's friction)."""
    model = me_model
    inputs, push, value, speed = model.me["breakaway"]
    m = started_me(model, inputs=inputs)
    f = m.fmu
    i, j = m.states.index(push), m.states.index(speed)
    x = get_states(f)
    assert x[j] == 0.0
    x[i] = value
    set_states(f, x)
    assert get_derivatives(f)[j] == 0.0  # still stuck until the event
    f.enterEventMode()
    f.newDiscreteStates()
    f.enterContinuousTimeMode()
    assert get_derivatives(f)[j] > 0.0
    f.terminate()
    f.freeInstance()


def fd_check(get, set_known, knowns, unknowns, analytic, x0, scale):
    """Central finite differences of `get` against the analytic values."""
    worst = 0.0
    for j, k in enumerate(knowns):
        h = 1e-6 * scale[j]
        set_known(j, x0[j] + h)
        up = np.array(get())
        set_known(j, x0[j] - h)
        dn = np.array(get())
        set_known(j, x0[j])
        fd = (up - dn) / (2 * h)
        an = np.array(analytic(k))
        err = np.abs(fd - an) / np.maximum(np.abs(an), np.abs(fd).max() * 1e-6 + 1e-300)
        worst = max(worst, float(np.max(np.where(np.abs(fd - an) < 1e-9 * (1 + np.abs(an)), 0, err))))
    return worst


def test_directional_derivatives_model_exchange(me_model):
    model = me_model
    me = model.me
    # (For the traditional transmission: an ideal displacement actuator, so
    # that the command moves the derivatives at once and its column is not
    # trivially zero.)
    m = started_me(model, me.get("parameters", {}))
    f = m.fmu
    REAL_INPUTS = real_inputs(model)
    # A state away from switchings (for a transmission: in the middle of
    # the start-up transient).
    n0 = len(me["x0"])
    x0 = np.array(me["x0"] + [me["x_rest"]] * (len(m.states) - n0))
    f.setTime(me["time"])
    set_states(f, x0)
    # The modes made consistent with x0 (a transmission's motor turns there:
    # its shaft no longer stuck as at the start).
    f.enterEventMode()
    f.newDiscreteStates()
    f.enterContinuousTimeMode()
    assert list(get_states(f)) == list(x0)
    ders = [d.variable.valueReference for d in m.md.derivatives]
    outs = [m.vr(o) for o in harness.real_outputs(model.fmu)]
    assert m.states[:len(me["states"])] == me["states"]
    if model.kind == "transmission":
        assert m.states[:NS] == STATES
    state_vrs = [m.vr(s) for s in m.states]

    def set_state(j, v):
        x = x0.copy()
        x[j] = v
        set_states(f, x)

    def get():
        return list(get_derivatives(f)) + list(f.getReal(outs))

    def analytic(k):
        return f.getDirectionalDerivative(ders + outs, [k], [1.0])

    floor = me["scale"] + [me["scale_rest"]] * (len(x0) - len(me["scale"]))
    scale = np.maximum(np.abs(x0), floor)
    assert fd_check(get, set_state, state_vrs, None, analytic, x0, scale) < 1e-5
    # And by the Real inputs, inside their ranges, away from the clamps.
    u0 = np.array(f.getReal([m.vr(u) for u in REAL_INPUTS]))
    for j, u in enumerate(REAL_INPUTS):
        if u in me["overrides"]:
            u0[j] = me["overrides"][u]

    def set_input(j, v):
        u = u0.copy()
        u[j] = v
        f.setReal([m.vr(n) for n in REAL_INPUTS], list(u))

    set_input(0, u0[0])
    assert fd_check(get, set_input, [m.vr(u) for u in REAL_INPUTS], None, analytic, u0, np.abs(u0)) < 1e-5
    if model.has("displacement_command"):
        assert analytic(m.vr("displacement_command"))[0] > 0  # der(pump_pressure)
    # No column is trivially zero: each state and input moves something.
    for k in state_vrs[:len(me["states"])] + [m.vr(u) for u in REAL_INPUTS]:
        assert np.any(np.array(analytic(k)) != 0.0), k
    f.terminate()
    f.freeInstance()


def test_directional_derivatives_co_simulation(me_model):
    model = me_model
    dd = model.cs_dd
    REAL_INPUTS = dd["knowns"]
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    inst.set(model.start_inputs)
    inst.set(dd["inputs"])
    f.exitInitializationMode()
    for k in range(40):
        f.doStep(k * 1e-3, 1e-3)
    outs = [inst.vr(o) for o in dd["outputs"]]
    u0 = np.array(inst.get(REAL_INPUTS))

    def set_input(j, v):
        u = u0.copy()
        u[j] = v
        f.setReal([inst.vr(n) for n in REAL_INPUTS], list(u))

    def get():
        return f.getReal(outs)

    def analytic(k):
        return f.getDirectionalDerivative(outs, [k], [1.0])

    # Outputs with direct feedthrough, by the inputs at the current point.
    assert fd_check(get, set_input, [inst.vr(u) for u in REAL_INPUTS], None, analytic, u0, np.abs(u0)) < 1e-5
    out, by, sign = dd["sign"]
    assert sign * analytic(inst.vr(by))[dd["outputs"].index(out)] > 0
    inst.free()


@pytest.mark.parametrize("name", ["idle_restart", "hst_idle_restart"])
def test_energy_balance_closes_in_model_exchange(name):
    # Here the importer's integrator sets the accuracy: CVode at rtol 1e-8
    # holds the energies to its absolute tolerance, rtol times their
    # nominal (1e4 J), so the balance closes to about 1e-5, not 1e-6.
    res = me_run(name)
    supplied = res["E_pump"] + res["E_makeup"]
    spent = sum(res[n] for n in ["E_load", "E_relief", "E_valve", "E_leakage", "E_friction"])
    spent = spent + res["E_stored"] - res["E_stored"][0]
    assert np.max(np.abs(supplied - spent) / np.maximum(res["E_pump"], 1.0)) < 1e-5


def test_a_co_simulation_state_is_not_set_into_a_model_exchange_instance(me_model):
    model = me_model
    cs = harness.Instance(model.fmu, name="cs")
    cs.fmu.setupExperiment(startTime=0.0)
    cs.fmu.enterInitializationMode()
    cs.fmu.exitInitializationMode()
    cs.fmu.doStep(0.0, 1e-3)
    blob = cs.fmu.serializeFMUstate(cs.fmu.getFMUstate())
    m = started_me(model)
    s = m.fmu.deSerializeFMUstate(blob)
    before = get_states(m.fmu)
    assert status_of(lambda: m.fmu.setFMUstate(s)) == fmi2Error
    assert "other interface" in m.log.text()
    assert list(get_states(m.fmu)) == list(before)
    # Its own states restore fine, bit for bit.
    own = m.fmu.getFMUstate()
    set_states(m.fmu, before * 1.01)
    m.fmu.setFMUstate(own)
    assert list(get_states(m.fmu)) == list(before)
    m.fmu.terminate()
    m.fmu.freeInstance()
    cs.free()


def test_time_moving_back_past_a_continuous_input_change_keeps_the_lag_right():
    # The traditional FMU's swash plate lags a continuous command. An
    # importer may set it, then move time back (a rejected step, a root
    # search): pump_flow read 0.2975 m3/s there before, 400 times full flow,
    # and a state serialized then was refused.
    model = harness.MODELS["HydrostaticTransmission"]
    m = started_me(model)
    f = m.fmu
    full = model.startup["inputs"]["pump_speed"] * float(m.vars["max_displacement"].start)
    f.setTime(0.5)
    f.setReal([m.vr("displacement_command")], [0.0])
    get_derivatives(f)
    f.setTime(0.3)
    (q,) = f.getReal([m.vr("pump_flow")])
    assert q == pytest.approx(full, rel=1e-12)
    assert get_derivatives(f)[-1] == pytest.approx(-1.0 / 0.05)  # heading for 0
    blob = f.serializeFMUstate(f.getFMUstate())
    f.deSerializeFMUstate(blob)
    f.terminate()
    f.freeInstance()


def test_a_pump_command_set_in_event_mode_acts_at_once():
    # Ideal switching: the pump flow depends on the commands directly, and an
    # importer iterating in event mode reads it before fmi2NewDiscreteStates
    model = harness.MODELS[harness.DIGITAL]
    m = ME(model)
    f = m.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setReal([m.vr("switching_time_constant")], [0.0])
    for name, value in model.me["start_inputs"].items():
        f.setReal([m.vr(name)], [value])
    f.exitInitializationMode()
    f.newDiscreteStates()
    f.enterContinuousTimeMode()
    f.setTime(1e-3)
    f.enterEventMode()
    flow = m.vr("pump_flow")
    before, der_before = f.getReal([flow])[0], get_derivatives(f)
    f.setBoolean([m.vr("pump4_on")], [False])
    now, der_now = f.getReal([flow])[0], get_derivatives(f)
    assert now == pytest.approx(before * 14 / 30, rel=1e-12)
    assert der_now[0] != der_before[0]  # the pump line's pressure rate
    f.newDiscreteStates()
    assert f.getReal([flow])[0] == now
    f.enterContinuousTimeMode()
    # in continuous-time mode a command waits for the next event (fmpy sets
    # every input at every root-function call)
    f.setBoolean([m.vr("pump3_on")], [False])
    assert f.getReal([flow])[0] == now
    f.enterEventMode()
    f.newDiscreteStates()
    assert f.getReal([flow])[0] == pytest.approx(before * 6 / 30, rel=1e-12)


def test_a_state_serialized_after_legal_calls_deserializes(me_model):
    """What fmi2SerializeFMUstate accepts, fmi2DeSerializeFMUstate takes back,
    in the same instance and a fresh one: after time moved back within a
    completed integrator step to a root, and with a stuck shaft's (wheels')
    speed set off zero by the importer (a finite-difference column). Both
    were refused before. A time before the start is refused, the state kept."""
    model = me_model
    inputs, push, value, speed = model.me["breakaway"]

    def round_trip(f):
        blob = f.serializeFMUstate(f.getFMUstate())
        f.deSerializeFMUstate(blob)
        fresh = ME(model)
        fresh.fmu.deSerializeFMUstate(blob)
        fresh.fmu.freeInstance()

    m = started_me(model, inputs=inputs)
    f = m.fmu
    x0 = get_states(f)
    f.setTime(6e-3)
    set_states(f, x0 + 6e-3 * get_derivatives(f))
    get_derivatives(f)
    f.completedIntegratorStep()
    f.setTime(4.8e-3)
    set_states(f, x0 + 4.8e-3 * get_derivatives(f))
    f.enterEventMode()
    round_trip(f)
    f.terminate()
    f.freeInstance()

    m = started_me(model, inputs=inputs)
    f = m.fmu
    x = get_states(f)
    j = m.states.index(speed)
    assert x[j] == 0.0
    x[j] = 1e-12
    set_states(f, x)
    assert get_derivatives(f)[j] == 0.0  # stuck: its speed does not move
    round_trip(f)
    before = get_states(f)
    assert status_of(lambda: f.setTime(-1.0)) == fmi2Error
    assert np.array_equal(get_states(f), before)
    round_trip(f)
    f.terminate()
    f.freeInstance()
