"""The FMI 2.0 layer through fmpy: instantiation checks, the state machine,
value checks, logging, step sizes and tolerances. Tests that take `model`
run for each FMU of the crate, `solver_model` for each that integrates a
continuous state (not the sampled controller); harness.MODELS holds what
each test needs of a model."""

import ctypes
import math

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2Error, fmi2LastSuccessfulTime, fmi2Warning

import harness
from test_reference import deviation

STARTUP = harness.scenario("startup")


def started(model=harness.MODELS[harness.DIGITAL], parameters=None, **kw):
    """An instance of `model`, initialised with its start inputs and
    parameters (for a transmission: its start-up scenario's inputs), and
    `parameters` set over them."""
    inst = harness.Instance(model.fmu, **kw)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set({**model.start_parameters, **(parameters or {})})
    inst.set(model.start_inputs)
    inst.fmu.exitInitializationMode()
    return inst


def status_of(call):
    try:
        return call()
    except FMICallException as e:
        return e.status


def succeeds(call):
    """Whether a call returns without an error status."""
    try:
        call()
        return True
    except FMICallException:
        return False


def time_of(inst):
    """The FMU's time, as fmi2GetRealStatus(fmi2LastSuccessfulTime) says."""
    return inst.fmu.getRealStatus(fmi2LastSuccessfulTime)


def test_wrong_guid_gives_null_and_a_reason(model):
    inst = harness.Instance(model.fmu)
    log = harness.Log()
    name = harness.unique("wrong")
    cb = harness.callbacks(log, name)
    other = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=inst.unzipdir,
                      modelIdentifier=model.id, instanceName=name)
    with pytest.raises(Exception, match="Failed to instantiate"):
        other.instantiate(callbacks=cb)
    assert "GUID" in log.text()
    inst.free()


def test_one_binary_serves_each_model_by_its_guid():
    """The other model's GUID under this model's binary name gives that model."""
    hst = harness.MODELS["HydrostaticTransmission"]
    digital = harness.Instance(name="digital")
    other = harness.Instance(hst.fmu, name="hst")
    cross = FMU2Slave(guid=other.md.guid, unzipDirectory=digital.unzipdir,
                      modelIdentifier=harness.DIGITAL, instanceName="cross")
    cross.instantiate(callbacks=harness.callbacks(harness.Log(), "cross"))
    cross.setupExperiment(startTime=0.0)
    cross.enterInitializationMode()
    vr = other.vr("displacement_command")
    cross.setReal([vr], [0.25])
    assert cross.getReal([vr]) == [0.25]
    cross.freeInstance()
    digital.free()
    other.free()


@pytest.mark.parametrize("ident", [harness.DRIVETRAIN, harness.CONTROLLER])
def test_the_digital_binary_serves_the_drivetrain_and_the_controller_by_their_guids(ident):
    m = harness.MODELS[ident]
    digital = harness.Instance(name="digital")
    other = harness.Instance(m.fmu, name=ident)
    name = harness.unique("cross")
    cross = FMU2Slave(guid=other.md.guid, unzipDirectory=digital.unzipdir,
                      modelIdentifier=harness.DIGITAL, instanceName=name)
    cross.instantiate(callbacks=harness.callbacks(harness.Log(), name))
    cross.setupExperiment(startTime=0.0)
    cross.enterInitializationMode()
    param, value, start = m.fixed_parameter
    vr = other.vr(param)
    assert cross.getReal([vr]) == [start]
    cross.setReal([vr], [value])
    assert cross.getReal([vr]) == [value]
    cross.freeInstance()
    digital.free()
    other.free()


def test_a_variable_of_the_other_model_is_refused_with_the_reason():
    digital = harness.Instance(name="digital")
    hst = started(harness.MODELS["HydrostaticTransmission"], name="hst")
    vr = digital.vr("pump1_on")
    assert status_of(lambda: hst.fmu.setBoolean([vr], [False])) == fmi2Error
    assert "is not a variable of HydrostaticTransmission" in hst.log.text()
    assert status_of(lambda: hst.fmu.getReal([digital.vr("switching_time_constant")])) == fmi2Error
    hst.fmu.doStep(0.0, 1e-3)
    digital.free()
    hst.free()


@pytest.mark.parametrize("ident,foreign", [
    (harness.DRIVETRAIN, "pump_speed"), (harness.DRIVETRAIN, "road_grade@" + harness.CONTROLLER),
    (harness.CONTROLLER, "motor_speed@" + harness.DRIVETRAIN),
    (harness.DIGITAL, "shaft_stiffness@" + harness.DRIVETRAIN),
])
def test_a_variable_of_another_model_is_refused_by_the_drivetrain_and_controller_too(ident, foreign):
    """By value reference: the drivetrain's and the controller's road_grade
    share a name but not a value reference."""
    name, _, owner = foreign.partition("@")
    owner = harness.MODELS[owner or harness.DIGITAL]
    vr = harness.variables_of(owner.fmu)[name].valueReference
    m = harness.MODELS[ident]
    inst = started(m)
    assert status_of(lambda: inst.fmu.getReal([vr])) == fmi2Error
    assert f"is not a variable of {ident}" in inst.log.text()
    assert status_of(lambda: inst.fmu.setReal([vr], [0.1])) == fmi2Error
    inst.fmu.doStep(0.0, m.dt)
    inst.free()


def test_state_machine_is_enforced(model):
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    probe = inst.vr(model.probe)
    # Before initialisation: no stepping, no reading.
    assert status_of(lambda: f.doStep(0.0, model.dt)) == fmi2Error
    assert "not allowed in state Instantiated" in inst.log.text()
    assert status_of(lambda: f.getReal([probe])) == fmi2Error
    assert status_of(lambda: f.exitInitializationMode()) == fmi2Error
    name, other, start = model.reset_probe
    inst.set({name: other})
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    assert status_of(lambda: f.setupExperiment(startTime=0.0)) == fmi2Error
    assert status_of(lambda: f.enterInitializationMode()) == fmi2Error
    if model.init_check:
        params, out, ok = model.init_check
        inst.set(params)
        p0 = f.getReal([inst.vr(out)])[0]
        assert ok(p0), (out, p0)
    f.exitInitializationMode()
    # A fixed parameter cannot change once initialised; the value is kept.
    param, value, kept = model.fixed_parameter
    assert status_of(lambda: f.setReal([inst.vr(param)], [value])) == fmi2Error
    assert "fixed parameter" in inst.log.text()
    assert f.getReal([inst.vr(param)])[0] == kept
    assert inst.get([name])[0] == other
    f.doStep(0.0, model.dt)
    f.terminate()
    assert status_of(lambda: f.doStep(model.dt, model.dt)) == fmi2Error
    # Reset returns to the start values.
    f.reset()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    assert f.getReal([inst.vr(name)])[0] == pytest.approx(start)
    assert time_of(inst) == 0.0
    inst.free()


def test_bad_values_are_refused_and_the_old_value_kept(model):
    inst = started(model)
    f = inst.fmu
    name, value = model.real_input
    vr = inst.vr(name)
    other = inst.vr(model.other_input)
    for bad in (float("nan"), float("inf"), float("-inf")):
        assert status_of(lambda: f.setReal([vr], [bad])) == fmi2Error
        assert f.getReal([vr])[0] == value
    assert "not a finite number" in inst.log.text()
    # Unknown reference and wrong type.
    assert status_of(lambda: f.setReal([9999], [1.0])) == fmi2Error
    assert status_of(lambda: f.getReal([inst.vr(model.not_real)])) == fmi2Error
    assert "not a Real" in inst.log.text()
    # All or nothing: one bad value in a list refuses the whole list.
    assert status_of(lambda: f.setReal([vr, other], [30.0, float("nan")])) == fmi2Error
    assert f.getReal([vr])[0] == value
    # An input beyond its declared range is clamped, with a warning.
    if model.clamps:
        bounded, beyond, clamped = model.clamps[0]
        inst.log.clear()
        f.setReal([inst.vr(bounded)], [beyond])
        assert f.getReal([inst.vr(bounded)])[0] == clamped
        assert [(s, m) for s, _, m in inst.log.messages if "clamped" in m][0][0] == fmi2Warning
    # The instance still steps normally.
    f.doStep(0.0, model.dt)
    inst.free()


def test_parameters_out_of_range_are_refused(model):
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    names = sorted({name for name, _ in model.bad_parameters})
    for name, bad in model.bad_parameters:
        assert status_of(lambda: f.setReal([inst.vr(name)], [bad])) == fmi2Error, name
    assert "out of range" in inst.log.text()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    for name in names:
        assert f.getReal([inst.vr(name)])[0] == float(inst.var(name).start), name
    if model.has("pump_line_volume"):
        assert f.getReal([inst.vr("pump_line_volume")])[0] == 150e-6
    f.exitInitializationMode()
    inst.free()


def test_log_messages_are_never_format_strings(model):
    inst = started(model)
    cats = (ctypes.c_char_p * 1)(b"%s%s%n%s")
    assert status_of(lambda: inst.fmu.fmi2SetDebugLogging(inst.fmu.component, 1, 1, cats)) == fmi2Error
    assert '"%s%s%n%s"' in inst.log.text()
    inst.free()


def test_event_log(model):
    """The start-up scenario (its inputs and their changes) logs its events
    when debug logging is on."""
    sc = model.startup
    if sc is not None:
        inst = harness.Instance(model.fmu, logging_on=True)
        inst.initialize(sc["parameters"], sc["inputs"])
        _, sched = harness.input_schedule(sc, model.dt)
    else:
        inst, sched = started(model, logging_on=True), {}
    for k in range(model.event_steps):
        if k in sched:
            inst.set(sched[k])
        inst.fmu.doStep(k * model.dt, model.dt)
    text = inst.log.text()
    for event in model.startup_events:
        assert event in text, f"{event!r} not logged:\n{text}"
    inst.free()


def test_doStep_arguments_are_checked_and_the_state_kept(model):
    inst = started(model)
    f = inst.fmu
    dt = model.dt
    f.doStep(0.0, dt)
    probe = inst.vr(model.probe)
    before = f.getReal([probe])
    everything = inst.outputs()
    assert status_of(lambda: f.doStep(0.5, dt)) == fmi2Error
    assert "does not match" in inst.log.text()
    assert status_of(lambda: f.doStep(dt, 0.0)) == fmi2Error
    assert status_of(lambda: f.doStep(dt, -dt)) == fmi2Error
    for bad in (float("nan"), float("inf")):
        assert status_of(lambda: f.doStep(dt, bad)) == fmi2Error
    assert f.getReal([probe]) == before
    assert inst.outputs() == everything
    assert time_of(inst) == pytest.approx(dt, abs=1e-15)
    f.doStep(dt, dt)
    assert f.getReal([probe]) != before
    assert time_of(inst) == pytest.approx(2 * dt)
    inst.free()


def test_cancel_step_is_refused(model):
    inst = started(model)
    f = inst.fmu
    assert status_of(lambda: f.fmi2CancelStep(f.component)) == fmi2Error
    assert "canRunAsynchronuously" in inst.log.text()
    inst.free()


def test_the_capability_flags_match_what_is_provided(model):
    md = harness.model_description(model.fmu)
    cs = md.coSimulation
    assert not cs.canRunAsynchronuously
    assert (md.modelExchange is not None) == model.model_exchange
    if model.solver:
        assert cs.canInterpolateInputs
        assert int(cs.maxOutputDerivativeOrder) == 1
    else:
        # A sampled controller: its input is sampled, its outputs held.
        assert not cs.canInterpolateInputs
        assert int(cs.maxOutputDerivativeOrder) == 0
    # What is declared works (each test below checks it in detail); what is
    # not is refused.
    inst = started(model)
    f = inst.fmu
    set_der, get_der = _derivative_calls(f)
    inp, out = inst.vr(model.real_input[0]), inst.vr(model.probe)
    assert succeeds(lambda: set_der([inp], [1], [0.5])) == bool(cs.canInterpolateInputs)
    assert succeeds(lambda: get_der([out], [1])) == (int(cs.maxOutputDerivativeOrder) >= 1)
    assert not succeeds(lambda: get_der([out], [int(cs.maxOutputDerivativeOrder) + 1]))
    if cs.canGetAndSetFMUstate:
        s = f.getFMUstate()
        if cs.canSerializeFMUstate:
            f.deSerializeFMUstate(f.serializeFMUstate(s))
        f.setFMUstate(s)
        f.freeFMUstate(s)
    assert succeeds(lambda: f.getDirectionalDerivative([out], [inp], [1.0])) == bool(cs.providesDirectionalDerivative)
    f.doStep(0.0, model.dt)
    inst.free()


def _derivative_calls(f):
    c = ctypes.c_uint
    def set_der(vrs, orders, values):
        n = len(vrs)
        return f.fmi2SetRealInputDerivatives(f.component, (c * n)(*vrs), n, (ctypes.c_int * n)(*orders),
                                             (ctypes.c_double * n)(*values))
    def get_der(vrs, orders):
        n = len(vrs)
        out = (ctypes.c_double * n)()
        f.fmi2GetRealOutputDerivatives(f.component, (c * n)(*vrs), n, (ctypes.c_int * n)(*orders), out)
        return list(out)
    return set_der, get_der


def test_input_derivatives_are_checked(model):
    inst = started(model)
    f = inst.fmu
    set_der, _ = _derivative_calls(f)
    # The ramped input (the pump speed, the motor speed) and a state output.
    speed = inst.vr(model.ramp[0] if model.ramp else model.real_input[0])
    out = inst.vr((model.state_outputs or [model.probe])[0])
    if not harness.model_description(model.fmu).coSimulation.canInterpolateInputs:
        # canInterpolateInputs = false: refused, whatever the order, and
        # the input keeps its value.
        for order in (1, 2):
            assert status_of(lambda: set_der([speed], [order], [1.0])) == fmi2Error
        assert "canInterpolateInputs = false" in inst.log.text()
        assert f.getReal([speed])[0] == model.real_input[1]
        f.doStep(0.0, model.dt)
        assert f.getReal([speed])[0] == model.real_input[1]
        inst.free()
        return
    assert status_of(lambda: set_der([speed], [1], [10.0])) == 0
    assert status_of(lambda: set_der([speed], [2], [1.0])) == fmi2Error
    assert "first order" in inst.log.text()
    assert status_of(lambda: set_der([out], [1], [1.0])) == fmi2Error
    assert status_of(lambda: set_der([speed], [1], [float("nan")])) == fmi2Error
    inst.free()


def test_output_derivatives_are_the_state_rates_and_are_checked(model):
    inst = started(model)
    f = inst.fmu
    _, get_der = _derivative_calls(f)
    for k in range(30):
        f.doStep(k * model.dt, model.dt)
    if int(harness.model_description(model.fmu).coSimulation.maxOutputDerivativeOrder) == 0:
        # maxOutputDerivativeOrder = 0: refused for every output and order.
        for name in harness.real_outputs(model.fmu):
            for order in (1, 2):
                assert status_of(lambda: get_der([inst.vr(name)], [order])) == fmi2Error, name
        assert "maxOutputDerivativeOrder = 0" in inst.log.text()
        inst.free()
        return
    names = model.state_outputs
    d = get_der([inst.vr(n) for n in names], [1] * len(names))
    want = inst.get([f"der({n})" for n in names])
    assert d == pytest.approx(want, rel=1e-12)
    # Any other Real output: the derivative along the trajectory.
    (e,) = get_der([inst.vr(model.rate_output)], [1])
    assert e == pytest.approx(inst.get([f"der({model.rate_output})"])[0], rel=1e-6)
    # Every Real output has one, finite, in one call.
    outs = harness.real_outputs(model.fmu)
    assert all(np.isfinite(get_der([inst.vr(o) for o in outs], [1] * len(outs))))
    assert status_of(lambda: get_der([inst.vr(names[0])], [2])) == fmi2Error
    assert "first derivatives only" in inst.log.text()
    # Inputs have no output derivatives.
    for v in harness.model_description(model.fmu).modelVariables:
        if v.causality == "input" and v.type == "Real":
            assert status_of(lambda: get_der([v.valueReference], [1])) == fmi2Error, v.name
    inst.free()


def test_a_peak_outputs_derivative_is_that_of_the_next_steps_peak():
    """The peak over a step that starts at the communication point rises
    with its pressure and holds while the pressure falls: its derivative is
    max(dp/dt, 0), not dp/dt (which a master would extrapolate below the
    peak it then reads)."""
    inst = started()
    f = inst.fmu
    _, get_der = _derivative_calls(f)
    signs = set()
    for k in range(400):
        f.doStep(k * 1e-3, 1e-3)
        for p in ("pump_pressure", "motor_pressure"):
            (dp,) = inst.get([f"der({p})"])
            (dpeak,) = get_der([inst.vr(f"{p}_peak")], [1])
            assert dpeak == pytest.approx(max(dp, 0.0), rel=1e-5, abs=1e-6 * abs(dp) + 1.0), (k, p)
            signs.add(dp > 0)
    assert signs == {True, False}  # both rising and falling pressures were met
    inst.free()


def test_output_derivatives_at_an_input_clamp_are_the_right_derivative(solver_model):
    """An input at its bound (the transmissions' valve_opening = 1, the
    drivetrain's brake_command = 0) with a rate set out of its range or
    into it: each Real output's derivative is the slope of the outputs over
    the next step, from doSteps of h and 2h (a left or two-sided slope is
    half of it, or wrong). The drivetrain's outputs feel brake_command only
    through its states, so there the check holds whatever the difference;
    the transmissions' valve_flow feels valve_opening at once."""
    model = solver_model
    md = harness.model_description(model.fmu)
    at_bound = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"
                and v.start is not None and float(v.start) in
                {float(b) for b in (v.min, v.max) if b is not None}]
    assert at_bound, model.id
    v = at_bound[0]
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    f.setupExperiment(tolerance=1e-10, startTime=0.0)
    f.enterInitializationMode()
    inst.set(model.start_parameters)
    inst.set({k: x for k, x in model.start_inputs.items() if k != v.name})
    f.exitInitializationMode()
    set_der, get_der = _derivative_calls(f)
    t = 0.0
    for _ in range(50):
        f.doStep(t, 0.01)
        t += 0.01
    saved = f.getFMUstate()
    outs = harness.real_outputs(model.fmu)
    vrs = [inst.vr(o) for o in outs]
    y0 = np.array(f.getReal(vrs))
    h = 1e-7
    for rate in (1.0, -1.0):
        f.setFMUstate(saved)
        set_der([v.valueReference], [1], [rate])
        d = np.array(get_der(vrs, [1] * len(vrs)))
        ys = []
        for hh in (h, 2 * h):
            f.setFMUstate(saved)
            set_der([v.valueReference], [1], [rate])
            f.doStep(t, hh)
            ys.append(np.array(f.getReal(vrs)))
        fd = (4 * ys[0] - 3 * y0 - ys[1]) / (2 * h)
        bad = [(o, d[k], fd[k]) for k, o in enumerate(outs)
               if abs(d[k] - fd[k]) > 1e-3 * max(abs(d[k]), abs(fd[k])) + 1e-6 * max(1.0, abs(y0[k]))]
        assert not bad, f"{v.name} = {v.start}, rate {rate:+}: (output, reported, slope) {bad[:4]}"
    f.freeFMUstate(saved)
    inst.free()


def test_an_input_with_a_derivative_ramps_over_the_step(solver_model):
    """A 10 ms step with an input ramping by its derivative (the pump
    speed, the drivetrain's motor speed) matches the same ramp fed as 100
    steps of 0.1 ms, and the input then holds the value it reached."""
    model = solver_model
    name, rate, outputs = model.ramp
    runs = {}
    for kind in ("ramp", "staircase"):
        inst = started(model)
        f = inst.fmu
        set_der, _ = _derivative_calls(f)
        for k in range(20):
            f.doStep(k * 1e-3, 1e-3)
        t, w0 = 0.02, inst.get([name])[0]
        if kind == "ramp":
            set_der([inst.vr(name)], [1], [rate])
            f.doStep(t, 0.01)
            assert inst.get([name])[0] == pytest.approx(w0 + rate * 0.01)
        else:
            for j in range(100):
                inst.set({name: w0 + rate * (j + 0.5) * 1e-4})
                f.doStep(t + j * 1e-4, 1e-4)
        runs[kind] = inst.get(outputs)
        inst.free()
    assert runs["ramp"] == pytest.approx(runs["staircase"], rel=2e-4)


@pytest.mark.parametrize("h", [1.0, 0.5, 0.1, 0.01])
def test_large_communication_steps(h, solver_model):
    model = solver_model
    ref = harness.load_reference(model.reference)
    res = harness.simulate(model.startup, model.accuracy, dt=h, coarse_from=model.coarse_from)
    idx = np.round(res["time"] / 1e-3).astype(int)
    for o in model.accuracy:
        err, _ = harness.deviation(res, ref, o, idx)
        assert err < 1e-4, f"h = {h}: {o} off by {err:.2e} of its range"


def test_small_communication_steps(solver_model):
    """1e-5 s steps over the start-up transient, compared at every 1 ms."""
    model = solver_model
    sc = dict(model.startup, t_stop=0.1)
    ref = harness.load_reference(model.reference)
    res = harness.simulate(sc, model.accuracy, steps_per_point=100)
    n = len(res["time"])
    for o in model.accuracy:
        err, _ = harness.deviation(res, ref, o, slice(0, n))
        assert err < 1e-4, f"{o} off by {err:.2e}"


def test_tolerance_is_honoured(solver_model):
    model = solver_model
    ref = harness.load_reference(model.reference)
    errs = {}
    for tol in (1e-4, 1e-6, 1e-8):
        res = harness.simulate(model.startup, model.accuracy, tolerance=tol)
        errs[tol] = max(deviation(res, ref, o)[0] for o in model.accuracy)
    assert errs[1e-8] < errs[1e-6] < errs[1e-4], errs
    assert errs[1e-8] < 1e-6, errs


def test_a_tolerance_out_of_range_is_clamped_with_a_warning(solver_model):
    """The warning, and the clamped tolerance is the one integrated with:
    the run equals one at the bound, bit for bit (a run with the tolerance
    as given passed the warning's check alone)."""
    model = solver_model

    def run(tol, warned):
        inst = harness.Instance(model.fmu)
        s = status_of(lambda: inst.fmu.setupExperiment(tolerance=tol, startTime=0.0))
        assert s == (fmi2Warning if warned else 0), (tol, s)
        assert ("outside [1e-12, 1e-2]" in inst.log.text()) == warned
        inst.fmu.enterInitializationMode()
        inst.set({**model.start_parameters})
        inst.set(model.start_inputs)
        inst.fmu.exitInitializationMode()
        for k in range(100):
            inst.fmu.doStep(k * model.dt, model.dt)
        out = inst.outputs()
        inst.free()
        return out

    for tol, bound in ((1.0, 1e-2), (1e-15, 1e-12)):
        assert run(tol, True) == run(bound, False), tol


def test_instances_do_not_interfere(model):
    a, b = started(model, name="a"), started(model, name="b")
    b.set(model.perturbation)
    solo = started(model, name="solo")
    for k in range(200):
        for inst in (a, b, solo):
            inst.fmu.doStep(k * model.dt, model.dt)
    assert a.outputs() == solo.outputs()
    assert b.outputs() != solo.outputs()
    if model.has("E_pump"):
        names = ["pump_pressure", "motor_speed", "E_pump"]
        assert a.get(names) == solo.get(names)
        assert b.get(names) != solo.get(names)
    for inst in (a, b, solo):
        inst.free()


def test_fmpy_simulate_fmu_runs_the_default_experiment(model):
    start_values, output, expected, rel = model.default_run
    res = simulate_fmu(str(model.fmu), start_values=start_values)
    de = harness.model_description(model.fmu).defaultExperiment
    assert res["time"][-1] == pytest.approx(float(de.stopTime))
    if model.kind == "transmission":
        assert res["time"][-1] == pytest.approx(2.0)
    if expected is None:
        expected = harness.load_reference(model.reference)[output][-1]
    assert res[output][-1] == pytest.approx(expected, rel=rel)


def test_a_step_past_the_stop_time_is_refused_and_the_state_kept(model):
    # FMI 2.0, 2.1.6: computing past a defined stop time is an error
    dt = model.dt
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    f.setupExperiment(startTime=0.0, stopTime=3 * dt)
    f.enterInitializationMode()
    inst.set({**model.start_parameters, **model.start_inputs})
    f.exitInitializationMode()
    t = 0.0
    for _ in range(2):
        f.doStep(t, dt)
        t += dt
    probe = inst.vr(model.probe)
    before, everything = f.getReal([probe]), inst.outputs()
    assert status_of(lambda: f.doStep(t, 2 * dt)) == fmi2Error
    assert "past the stop time" in inst.log.text()
    assert f.getReal([probe]) == before and inst.outputs() == everything
    assert time_of(inst) == pytest.approx(t, abs=1e-15)
    # to the stop time, with a master's rounding (a naive sum of steps)
    f.doStep(t, dt * (1 + 1e-8))
    assert time_of(inst) == pytest.approx(3 * dt)
    inst.free()


def _initial_values(model, known, value, unknowns):
    inst = harness.Instance(model.fmu)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set({**model.start_parameters, **model.start_inputs, known: value})
    out = inst.fmu.getReal([inst.vr(u) for u in unknowns])
    inst.free()
    return np.array(out)


def test_directional_derivatives_in_initialization_mode_are_those_of_the_initial_values(solver_model):
    # FMI 2.0, 2.1.9: in Initialization Mode the unknowns are the initial
    # unknowns, which depend on the inputs through the initial state
    model = solver_model
    md = harness.model_description(model.fmu)
    unknowns = [u.variable.name for u in md.initialUnknowns if u.variable.type == "Real"]
    inputs = [v.name for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    parameters = [v.name for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"
                  and float(v.start) != 0.0][:3]
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    inst.set({**model.start_parameters, **model.start_inputs})
    base = _initial_values(model, inputs[0], inst.fmu.getReal([inst.vr(inputs[0])])[0], unknowns)
    moved = 0
    for known in inputs + parameters:
        v = inst.var(known)
        u = f.getReal([v.valueReference])[0]
        dd = np.array(f.getDirectionalDerivative([inst.vr(x) for x in unknowns], [v.valueReference], [1.0]))
        d = 1e-5 * (abs(u) if u else 1.0)
        hi = float(v.max) if v.max is not None else math.inf
        lo = float(v.min) if v.min is not None else -math.inf
        if lo <= u - d and u + d <= hi:
            fd = (_initial_values(model, known, u + d, unknowns) - _initial_values(model, known, u - d, unknowns)) / (2 * d)
        else:
            d = d if u + 2 * d <= hi else -d
            f1, f2 = (_initial_values(model, known, u + k * d, unknowns) for k in (1, 2))
            fd = (-3 * base + 4 * f1 - f2) / (2 * d)
        # the differences' rounding: about 1e-16 |value| / (1e-5 |u|), on either side
        bound = 1e-4 * np.maximum(np.abs(fd), np.abs(dd)) + 1e-8 * (np.abs(base) + 1.0) / max(abs(u), 1.0)
        assert np.all(np.abs(dd - fd) <= bound), (known, [(n, a, b) for n, a, b, e in zip(unknowns, dd, fd, bound)
                                                          if abs(a - b) > e])
        moved += int(np.any(np.abs(fd) > 1e-9 * (np.abs(base) + 1.0)))
    assert moved > 0  # the initial values do depend on something here
    states = [u.variable.valueReference for u in md.derivatives]
    state_vrs = [inst.vars[d.variable.name.removeprefix("der(").removesuffix(")")].valueReference
                 for d in md.derivatives]
    assert states and status_of(lambda: f.getDirectionalDerivative(states[:1], state_vrs[:1], [1.0])) == fmi2Error
    assert "is a state, which in Initialization Mode is an unknown" in inst.log.text()
    inst.free()


@pytest.mark.parametrize("ident", [harness.DIGITAL, harness.HST])
@pytest.mark.parametrize("shares,unused,switches", [
    ({"emotor_stator_copper_share": 0.9}, {}, {"drive_losses": True}),
    # the inverter's are unused with the drive off, and with the drive on
    # direct on line
    ({"inverter_fixed_loss_share": 0.6, "inverter_linear_loss_share": 0.6}, {},
     {"drive_losses": True, "inverter": True}),
    ({"inverter_fixed_loss_share": 0.6, "inverter_linear_loss_share": 0.6}, {"drive_losses": True},
     {"drive_losses": True, "inverter": True}),
])
def test_contradicting_loss_shares_are_refused_where_the_model_reads_them(ident, shares, unused, switches):
    """Shares that add up to more than 1 are refused when initialisation
    ends, with the reason, if the loss model that reads them is on; with
    it off they contradict nothing and are accepted (docs/model.md 9.6).
    Once mended, initialisation ends."""
    model = harness.MODELS[ident]
    off = harness.Instance(model.fmu, name="off")
    off.fmu.setupExperiment(startTime=0.0)
    off.fmu.enterInitializationMode()
    off.set({**unused, **shares})
    off.fmu.exitInitializationMode()
    off.fmu.doStep(0.0, model.dt)
    off.free()
    on = harness.Instance(model.fmu, name="on")
    f = on.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    on.set({**switches, **shares})
    assert status_of(lambda: f.exitInitializationMode()) == fmi2Error
    assert "add up to" in on.log.text() and "more than 1" in on.log.text()
    on.set({k: 0.3 for k in shares})
    f.exitInitializationMode()
    f.doStep(0.0, model.dt)
    on.free()


@pytest.mark.parametrize("bad,mended,reason", [
    # From about 1e-60 Pa the orifice law's 1/sqrt(p_o) overflowed the
    # first step (fmi2Discard at t = 0).
    ({"relief_pressure": 1e-100}, {"relief_pressure": 1.0}, "at least 1 Pa"),
    # A 1 ms step then took 70 000 internal steps; at 1e-12 s it failed.
    ({"relief_closing_time_constant": 1e-11}, {"relief_closing_time_constant": 1e-6},
     "at least 1e-6 s"),
])
def test_a_relief_opening_lag_it_cannot_integrate_is_refused_with_the_reason(transmission, bad, mended, reason):
    """With the opening lag on, an opening pressure below 1 Pa and a
    closing time constant between 0 and a microsecond are refused when
    initialisation ends (docs/model.md 6.3); with the lag off they are
    not read and are accepted. Once mended, the valve-shut start-up,
    all flow over the relief, runs its 1 ms steps in a few internal
    steps each."""
    off = harness.Instance(transmission.fmu, name="off")
    off.fmu.setupExperiment(startTime=0.0)
    off.fmu.enterInitializationMode()
    off.set(bad)
    off.fmu.exitInitializationMode()
    off.free()
    on = harness.Instance(transmission.fmu, name="on")
    f = on.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    on.set({"relief_opening_lag": True, "valve_opening": 0.0, **bad})
    assert status_of(lambda: f.exitInitializationMode()) == fmi2Error
    assert reason in on.log.text(), on.log.text()
    # The value as set, in its shortest form (1e-100 was 101 digits).
    assert f"not {next(iter(bad.values()))!r} " in on.log.text(), on.log.text()
    on.set(mended)
    f.exitInitializationMode()
    for k in range(300):
        f.doStep(k * 1e-3, 1e-3)
    steps = f.getInteger([on.vr("solver_steps")])[0]
    assert steps < 300 * 20, steps
    on.free()
