"""Every FMI 2.0 co-simulation promise: FMU state, bad input, faults, many
instances. Each refused call is checked for its status, its logged reason
and the intact state afterwards. Tests that take `model` run for each FMU,
`solver_model` for each with a continuous solver; harness.MODELS holds
what each test needs of a model."""

import random
import struct
import threading

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Discard, fmi2Error, fmi2LastSuccessfulTime, fmi2DoStepStatus

import harness
from test_fmi_calls import started, status_of

LOSSES = ["E_load", "E_relief", "E_valve", "E_leakage", "E_friction"]


def run_steps(inst, k0, k1, dt=None, schedule=None):
    """doSteps k0..k1-1 of `dt` (the model's contract step by default;
    inputs from `schedule` at each k), every output after each."""
    dt = dt or step_of(inst)
    rows = []
    for k in range(k0, k1):
        if schedule and k in schedule:
            inst.set(schedule[k])
        inst.fmu.doStep(k * dt, dt)
        rows.append(inst.outputs())
    return np.array(rows)


def _model_of_instance(inst):
    return next(m for m in harness.MODELS.values() if m.fmu == inst.path)


def step_of(inst):
    return _model_of_instance(inst).dt


def sched(model):
    """Input changes during a run (for a transmission: less flow and load,
    then full flow throttled)."""
    return model.schedule


# ------------------------------------------------------------------ FMU state

def test_restoring_a_state_replays_bit_for_bit(model):
    SCHED = sched(model)
    inst = started(model)
    run_steps(inst, 0, 500, schedule=SCHED)
    s = inst.fmu.getFMUstate()
    first = run_steps(inst, 500, 1000, schedule=SCHED)
    inst.fmu.setFMUstate(s)
    again = run_steps(inst, 500, 1000, schedule=SCHED)
    assert np.array_equal(first, again)
    # The same state can be restored more than once.
    inst.fmu.setFMUstate(s)
    assert np.array_equal(first, run_steps(inst, 500, 1000, schedule=SCHED))
    inst.fmu.freeFMUstate(s)
    inst.free()


def test_a_serialized_state_continues_identically_in_a_fresh_instance(model):
    SCHED = sched(model)
    a = started(model, name="a")
    run_steps(a, 0, 700, schedule=SCHED)
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    expected = run_steps(a, 700, 1200, schedule=SCHED)
    b = harness.Instance(model.fmu, name="b")
    s = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(s)
    assert np.array_equal(run_steps(b, 700, 1200, schedule=SCHED), expected)
    a.free()
    b.free()


def test_a_state_serialized_in_any_step_of_the_start_up_continues_identically(solver_model):
    # Early on the pressures peak inside the integrator's steps: a state
    # taken there must carry the peak of the step under way
    model = solver_model
    a = started(model, name="a")
    blobs, rows = [], []
    for k in range(0, 300, 3):
        blobs.append(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
        rows.append(run_steps(a, k, k + 3))
    a.free()
    b = harness.Instance(model.fmu, name="b")
    for j, (blob, expected) in enumerate(zip(blobs, rows)):
        b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
        assert np.array_equal(run_steps(b, 3 * j, 3 * j + 3), expected), f"state of step {3 * j}"
    b.free()


def test_the_closing_time_constant_acts_only_with_the_opening_lag():
    # docs/model.md §6.3: T_c is the lagged valve's; eq. 5's valve has T_z only
    sc = harness.scenario("load_steps")
    outputs = harness.real_outputs()

    def run(**parameters):
        return harness.simulate({**sc, "parameters": {**sc["parameters"], **parameters}}, outputs)

    base = run()
    same = run(relief_closing_time_constant=0.04)
    assert all(np.array_equal(base[o], same[o]) for o in outputs)
    lagged = run(relief_opening_lag=True)
    faster = run(relief_opening_lag=True, relief_closing_time_constant=0.04)
    assert not np.array_equal(lagged["relief_flow"], faster["relief_flow"])


# The loss models and the relief valve's lag, for a parameter that only
# they read.
OPTIONS = {"pump_losses": True, "motor_losses": True, "drive_losses": True, "inverter": True,
           "relief_opening_lag": True}
# What cannot change the trajectory by the model's own equations: the rotor
# copper share and the additional load losses (1 minus the other shares)
# both scale with tau^2 (docs/model.md 9.6), so only their sum counts.
NO_EFFECT = {"emotor_rotor_copper_share"}


# The controller's stop threshold: 0.3 m/s against the 0.1 m/s the
# schedule feeds it after the stop.
CHANGE = {"stop_speed": 0.3}


def _changed(v):
    """A value of parameter `v` 7 % from its start, inside its range."""
    if v.name in CHANGE:
        return CHANGE[v.name]
    s = float(v.start)
    new = s * 1.07 if s != 0.0 else 0.01
    return s * 0.93 if v.max is not None and new > float(v.max) else new


def _run_with(model, parameters, steps, schedule):
    inst = started(model, parameters)
    out = run_steps(inst, 0, steps, schedule=schedule)
    blob = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    inst.free()
    return out, blob


def test_every_parameter_reaches_the_physics_and_survives_serialization(model):
    """Each Real parameter, 7 % off its start, changes the trajectory (with
    the options that read it on, or off), and a state serialized with it
    deserializes. (The drivetrain once derived its coefficients from the
    defaults and ignored every parameter it was given.)"""
    vars_ = harness.variables_of(model.fmu)
    options = {k: v for k, v in OPTIONS.items() if k in vars_}
    schedule = dict(model.schedule)
    if "pump_speed" in vars_:
        schedule[900] = {"pump_speed": 0.0}  # the lines fall to tank: make-up, laminar flow
    if "vehicle_speed" in vars_ and vars_["vehicle_speed"].causality == "input":
        schedule[3400] = {"vehicle_speed": 0.1}  # crawling while the demand is 0 (34 s)
    # 1.2 s of physics; the controller's whole 42 s drive, to reach every phase
    steps = 4300 if model.dt >= 1e-2 else 1200
    base = {on: _run_with(model, options if on else {}, steps, schedule)[0] for on in (True, False)}
    dead = []
    for v in vars_.values():
        if v.causality != "parameter" or v.type != "Real" or v.name in NO_EFFECT:
            continue
        for on in (True, False):
            out, blob = _run_with(model, {**(options if on else {}), v.name: _changed(v)}, steps, schedule)
            fresh = harness.Instance(model.fmu, name="fresh")
            fresh.fmu.setFMUstate(fresh.fmu.deSerializeFMUstate(blob))
            fresh.free()
            if not np.array_equal(out, base[on]):
                break
        else:
            dead.append(v.name)
    assert not dead, f"{model.id}: no effect of {dead}"


def checksum(data):
    h = 0xCBF29CE484222325
    for byte in data:
        h ^= byte
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def reseal(body):
    """A blob whose checksum is right for `body` (so only `body` is judged)."""
    return body + struct.pack("<Q", checksum(body))


def refuses(inst, blob, reason):
    """Deserializing `blob` fails with `reason` and changes nothing."""
    before = inst.outputs()
    inst.log.clear()
    with pytest.raises(FMICallException) as e:
        inst.fmu.deSerializeFMUstate(blob)
    assert e.value.status == fmi2Error
    assert reason in inst.log.text(), inst.log.text()
    assert inst.outputs() == before


def test_a_state_of_the_other_model_is_refused():
    digital = started(name="digital")
    hst = started(harness.MODELS["HydrostaticTransmission"], name="hst")
    run_steps(digital, 0, 50)
    run_steps(hst, 0, 50)
    refuses(hst, digital.fmu.serializeFMUstate(digital.fmu.getFMUstate()), "another model")
    refuses(digital, hst.fmu.serializeFMUstate(hst.fmu.getFMUstate()), "another model")
    digital.free()
    hst.free()


def test_a_state_of_any_other_model_is_refused():
    """Every ordered pair of the four models: one binary, four GUIDs."""
    insts = {m: started(p, name=m) for m, p in harness.MODELS.items()}
    blobs = {}
    for m, inst in insts.items():
        run_steps(inst, 0, 50)
        blobs[m] = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    for a, inst in insts.items():
        for b, blob in blobs.items():
            if a != b:
                refuses(inst, blob, "another model")
    for inst in insts.values():
        inst.free()


def test_bad_blobs_are_refused_and_the_instance_keeps_its_state(model):
    inst = started(model)
    run_steps(inst, 0, 300)
    good = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    reference_run = started(model, name="reference")
    run_steps(reference_run, 0, 300)

    for n in (0, 5, 12, 40, len(good) // 2, len(good) - 1):
        refuses(inst, good[:n], "truncated")
    refuses(inst, good + b"\0", "unexpected bytes")
    rng = random.Random(1)
    for _ in range(20):
        i = rng.randrange(len(good))
        bad = bytearray(good)
        bad[i] ^= 1 << rng.randrange(8)
        with pytest.raises(FMICallException):
            inst.fmu.deSerializeFMUstate(bytes(bad))
    assert "checksum mismatch" in inst.log.text() or "bad header" in inst.log.text()
    body = good[:-8]
    refuses(inst, b"NOTSTATE" + good[8:], "bad header")
    older = body[:8] + struct.pack("<I", 0) + body[12:]
    refuses(inst, reseal(older), "format version 0")
    glen = struct.unpack("<I", body[12:16])[0]
    foreign = body[:16] + b"{" + b"f" * (glen - 2) + b"}" + body[16 + glen:]
    refuses(inst, reseal(foreign), "another model")
    # A resealed payload that no longer decodes into valid fields.
    payload_at = 16 + glen + 8
    garbled = bytearray(body)
    for i in range(payload_at, len(garbled)):
        garbled[i] = 0xFF
    refuses(inst, reseal(bytes(garbled)), "payload")
    # After all that, the instance continues exactly as one that saw none of it.
    assert np.array_equal(run_steps(inst, 300, 600), run_steps(reference_run, 300, 600))
    # The good blob itself is taken, and replays the same.
    s = inst.fmu.deSerializeFMUstate(good)
    inst.fmu.setFMUstate(s)
    reference_run.fmu.setFMUstate(reference_run.fmu.deSerializeFMUstate(good))
    assert np.array_equal(run_steps(inst, 300, 400), run_steps(reference_run, 300, 400))
    inst.free()
    reference_run.free()


def test_foreign_or_freed_state_pointers_are_refused(model):
    a, b = started(model, name="a"), started(model, name="b")
    s = a.fmu.getFMUstate()
    assert status_of(lambda: b.fmu.setFMUstate(s)) == fmi2Error
    assert "not an FMU state of this instance" in b.log.text()
    a.fmu.freeFMUstate(s)
    assert status_of(lambda: a.fmu.setFMUstate(s)) == fmi2Error
    a.fmu.doStep(0.0, model.dt)
    a.free()
    b.free()


# ------------------------------------------------------------------ bad values

@pytest.mark.parametrize("model,name,bad", [
    pytest.param(m, name, bad, id=f"{m}-{name}={bad}")
    for m in harness.MODELS.values() for name, bad in m.bad_parameters])
def test_non_physical_parameters_are_refused(name, bad, model):
    inst = harness.Instance(model.fmu)
    old = None
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    old = inst.get([name])[0]
    assert status_of(lambda: inst.fmu.setReal([inst.vr(name)], [bad])) == fmi2Error
    assert name in inst.log.text()
    assert inst.get([name])[0] == old
    inst.fmu.exitInitializationMode()
    inst.fmu.doStep(0.0, model.dt)
    inst.free()


@pytest.mark.parametrize("model,name,value,clamped", [
    pytest.param(m, name, value, clamped, id=f"{m}-{name}={value}")
    for m in harness.MODELS.values() for name, value, clamped in m.clamps])
def test_inputs_beyond_their_bounds_are_clamped_with_a_warning(name, value, clamped, model):
    inst = started(model)
    inst.fmu.setReal([inst.vr(name)], [value])
    assert inst.get([name])[0] == clamped
    assert any(s == 1 and "clamped" in m for s, _, m in inst.log.messages)
    inst.fmu.doStep(0.0, model.dt)
    inst.free()


def test_log_messages_write_extreme_numbers_short(model):
    """A value of 1e300 is logged as 1e300, not as its 301 digits."""
    inst = started(model)
    inst.log.clear()
    for name, _, _ in model.clamps[:1]:
        inst.fmu.setReal([inst.vr(name)], [-1e300])
    assert status_of(lambda: inst.fmu.doStep(1e300, model.dt)) == fmi2Error
    text = inst.log.text()
    assert "1e300" in text, text
    assert all(len(m) < 300 for _, _, m in inst.log.messages), text
    inst.free()


def test_every_bounded_input_has_its_clamp_checked(model):
    """The clamp cases above cover each Real input with a declared bound,
    both ways where it has both; the unbounded ones take any finite value."""
    covered = {}
    for name, value, clamped in model.clamps:
        covered.setdefault(name, set()).add("max" if value > clamped else "min")
    inst = started(model)
    for v in harness.model_description(model.fmu).modelVariables:
        if v.causality != "input" or v.type != "Real":
            continue
        bounds = {b for b in ("min", "max") if getattr(v, b) is not None}
        assert covered.get(v.name, set()) == bounds, v.name
        if not bounds:
            inst.log.clear()
            for x in (-1e6, 1e6):
                inst.fmu.setReal([v.valueReference], [x])
                assert inst.get([v.name])[0] == x
            assert "clamped" not in inst.log.text()
    inst.free()


def test_integer_parameter_checks(model):
    inst = harness.Instance(model.fmu)
    if model.solver:
        vr = inst.vr("max_internal_steps")
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        assert inst.fmu.getInteger([vr]) == [100000]
        inst.fmu.setInteger([vr], [40])  # a legal value is taken
        assert inst.fmu.getInteger([vr]) == [40]
        assert status_of(lambda: inst.fmu.setInteger([vr], [0])) == fmi2Error
        assert "out of range" in inst.log.text()
        assert status_of(lambda: inst.fmu.setReal([vr], [5.0])) == fmi2Error
    # An Integer for a Real, and a Real or an Integer for an output.
    assert status_of(lambda: inst.fmu.setInteger([inst.vr(model.real_input[0])], [5])) == fmi2Error
    if model.has("pump_speed"):
        assert status_of(lambda: inst.fmu.setInteger([inst.vr("pump_speed")], [5])) == fmi2Error
    out = next(v for v in inst.md.modelVariables if v.causality == "output" and v.type == "Integer")
    assert status_of(lambda: inst.fmu.setInteger([out.valueReference], [1])) == fmi2Error
    real_out = next(v for v in inst.md.modelVariables if v.causality == "output" and v.type == "Real")
    assert status_of(lambda: inst.fmu.setReal([real_out.valueReference], [1.0])) == fmi2Error
    inst.free()


def test_null_arrays_and_unknown_references(model):
    inst = started(model)
    f = inst.fmu
    assert status_of(lambda: f.fmi2GetReal(f.component, None, 3, None)) == fmi2Error
    assert "NULL array" in inst.log.text()
    assert status_of(lambda: f.fmi2SetBoolean(f.component, None, 1, None)) == fmi2Error
    assert status_of(lambda: f.getReal([0])) == fmi2Error
    assert status_of(lambda: f.getBoolean([10**9])) == fmi2Error
    assert f.fmi2GetReal(f.component, None, 0, None) == 0  # zero count: nothing to do
    # A NULL pointer for a call's one answer is named, not called an array.
    inst.log.clear()
    assert status_of(lambda: f.fmi2GetRealStatus(f.component, fmi2LastSuccessfulTime, None)) == fmi2Error
    assert "fmi2GetRealStatus: value is NULL" in inst.log.text()
    f.doStep(0.0, model.dt)
    inst.free()


def test_calls_on_a_freed_instance_are_refused(model):
    """FMI 2.0 leaves a call on a freed instance undefined; here it is
    refused (each of these crashed the process before), and freeing it
    again does nothing: `inst.free()` below frees it a second time."""
    inst = started(model)
    f = inst.fmu
    f.fmi2FreeInstance(f.component)
    probe = inst.vr(model.probe)
    for call in (lambda: f.getReal([probe]), lambda: f.doStep(0.0, model.dt), lambda: f.reset(),
                 lambda: f.setupExperiment(startTime=0.0), lambda: f.terminate()):
        assert status_of(call) == fmi2Error
    inst.free()


def test_calls_before_initialisation_are_refused(model):
    """Stepping, leaving or ending initialisation, and reading, all before
    fmi2EnterInitializationMode: each refused with its reason."""
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    for call in (lambda: f.doStep(0.0, 1e-3), lambda: f.exitInitializationMode(), lambda: f.terminate(),
                 lambda: f.getStatus(fmi2DoStepStatus), lambda: f.getReal([inst.vr(model.probe)])):
        inst.log.clear()
        assert status_of(call) == fmi2Error
        assert "not allowed in state" in inst.log.text()
    inst.free()


# ------------------------------------------------------------------ faults

def test_a_step_beyond_the_work_cap_is_discarded_and_recoverable(solver_model):
    model = solver_model
    cap, before, big = model.work_cap
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setInteger([inst.vr("max_internal_steps")], [cap])
    inst.set(model.start_inputs)
    f.exitInitializationMode()
    for k in range(before):
        f.doStep(k * 1e-3, 1e-3)
    t = before * 1e-3
    saved = f.getFMUstate()
    # No output is read at t before the failing step: the step itself must
    # keep the state there (the integrator has run past it and overwritten
    # the internal step that covered it).
    # The rest of the start-up transient (the shaft's oscillation) needs
    # far more than `cap` steps.
    assert status_of(lambda: f.doStep(t, big)) == fmi2Discard
    text = inst.log.text()
    assert f"max_internal_steps = {cap}" in text and "reached t =" in text
    # What to do about it: the budget's own remedy, and how to go on.
    assert "Raise max_internal_steps" in text and "coupling" not in text
    assert "stepFailed: restore a saved state with fmi2SetFMUstate, or fmi2Reset" in text
    assert f.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(t)
    kept = inst.get(harness.real_outputs(model.fmu))
    assert status_of(lambda: f.doStep(t, 1e-3)) == fmi2Error  # stepFailed: no more steps
    f.setFMUstate(saved)
    # the state was kept at the last communication point
    assert inst.get(harness.real_outputs(model.fmu)) == kept
    f.doStep(t, 1e-3)  # restored: it continues
    f.reset()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    assert f.getInteger([inst.vr("max_internal_steps")])[0] == 100000
    f.doStep(0.0, 0.5)
    inst.free()


# ------------------------------------------------------------------ many instances

def vary(model, load):
    """Inputs that make runs of `model` differ by `load` (10..100)."""
    name = model.real_input[0]
    return {name: load / 50.0 if model.kind == "controller" else load}


def solo(load, model=harness.MODELS[harness.DIGITAL]):
    inst = started(model, name=f"solo{load}")
    inst.set(vary(model, load))
    out = run_steps(inst, 0, 300)
    inst.free()
    return out


def test_dozens_of_instances_interleaved_match_solo_runs(model):
    loads = [20.0 + 2.0 * i for i in range(36)]
    insts = []
    for i, load in enumerate(loads):
        inst = started(model, name=f"i{i}")
        inst.set(vary(model, load))
        insts.append(inst)
    rows = [[] for _ in insts]
    for k in range(300):
        for i, inst in enumerate(insts):
            inst.fmu.doStep(k * model.dt, model.dt)
            rows[i].append(inst.outputs())
    for i in (0, 17, 35):
        assert np.array_equal(np.array(rows[i]), solo(loads[i], model))
    for inst in insts:
        inst.free()


def test_instances_in_parallel_threads_match_solo_runs():
    """All four models at once: one binary's instances of each, in threads."""
    models = list(harness.MODELS.values())
    loads = [30.0, 45.0, 60.0, 75.0, 90.0, 10.0, 50.0, 65.0]
    model_of = {load: models[i % len(models)] for i, load in enumerate(loads)}
    expected = {load: solo(load, model_of[load]) for load in loads}
    results = {}

    def work(load):
        results[load] = solo(load, model_of[load])

    threads = [threading.Thread(target=work, args=(load,)) for load in loads]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for load in loads:
        assert np.array_equal(results[load], expected[load])


# ------------------------------------------------------------------ soak

def _transmission_duty(rng, k, model):
    """Random pump codes (or displacements), loads, valve openings and
    shaft speeds."""
    u = {}
    if k % 37 == 0:
        code = rng.randrange(16)
        if model.has("pump1_on"):
            u.update({f"pump{i + 1}_on": bool(code >> i & 1) for i in range(4)})
        else:
            u["displacement_command"] = code / 15
    if k % 101 == 0:
        u.update({"load_torque": rng.uniform(0, 100), "valve_opening": rng.uniform(0, 1)})
    if k % 293 == 0:
        u["pump_speed"] = rng.uniform(0.2, 1.0) * 154.46
    return u


def _drivetrain_duty(rng, k, model):
    """Random motor speeds both ways (now and then held at rest), grades
    and brake commands."""
    u = {}
    if k % 41 == 0:
        u["motor_speed"] = 0.0 if rng.random() < 0.2 else rng.uniform(-120.0, 150.0)
    if k % 157 == 0:
        u["road_grade"] = rng.uniform(-0.3, 0.3)
    if k % 97 == 0:
        u["brake_command"] = 0.0 if rng.random() < 0.6 else rng.uniform(0.0, 1.0)
    return u


DUTY = {"transmission": _transmission_duty, "drivetrain": _drivetrain_duty}


def test_soak_ten_minutes_of_random_duty(solver_model):
    """600 s of random inputs at 10 ms communication steps (for a
    transmission: pump codes or displacements, loads, valve openings and
    shaft speeds): every output finite, the balance closed."""
    model = solver_model
    rng = random.Random(2026)
    inst = started(model)
    f = inst.fmu
    dt, n = 1e-2, 60000
    supplied, spent, stored = model.energy
    names = supplied + spent + [stored]
    outputs = harness.real_outputs(model.fmu)
    e_stored0 = inst.get([stored])[0]
    for k in range(n):
        u = DUTY[model.kind](rng, k, model)
        if u:
            inst.set(u)
        f.doStep(k * dt, dt)
        if k % 1000 == 999 or k == n - 1:
            out = inst.get(outputs)
            assert all(np.isfinite(out)), f"non-finite output at t = {(k + 1) * dt}"
            e = dict(zip(names, inst.get(names)))
            defect = sum(e[x] for x in supplied) - sum(e[x] for x in spent) - (e[stored] - e_stored0)
            assert abs(defect) <= 1e-6 * max(e[supplied[0]], 1.0), (k, defect, e[supplied[0]])
    assert inst.get([supplied[0]])[0] > 1e5
    inst.free()
