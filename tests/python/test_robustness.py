"""Every FMI 2.0 co-simulation promise: FMU state, bad input, faults, many
instances. Each refused call is checked for its status, its logged reason
and the intact state afterwards. Tests that take `model` run for each FMU."""

import random
import struct
import threading

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Discard, fmi2Error, fmi2LastSuccessfulTime, fmi2DoStepStatus

import harness
from test_fmi_calls import started, status_of
from test_reference import OUTPUTS

LOSSES = ["E_load", "E_relief", "E_valve", "E_leakage", "E_friction"]


def run_steps(inst, k0, k1, dt=1e-3, schedule=None):
    """doSteps k0..k1-1 (inputs from `schedule` at each k), outputs after each."""
    rows = []
    for k in range(k0, k1):
        if schedule and k in schedule:
            inst.set(schedule[k])
        inst.fmu.doStep(k * dt, dt)
        rows.append(inst.get(OUTPUTS))
    return np.array(rows)


def sched(model):
    """Input changes during a run: less flow and load, then full flow throttled."""
    return {600: {**model.change, "load_torque": 40.0}, 800: {**model.undo, "valve_opening": 0.4}}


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
    before = inst.get(OUTPUTS)
    inst.log.clear()
    with pytest.raises(FMICallException) as e:
        inst.fmu.deSerializeFMUstate(blob)
    assert e.value.status == fmi2Error
    assert reason in inst.log.text(), inst.log.text()
    assert inst.get(OUTPUTS) == before


def test_a_state_of_the_other_model_is_refused():
    digital = started(name="digital")
    hst = started(harness.MODELS["HydrostaticTransmission"], name="hst")
    run_steps(digital, 0, 50)
    run_steps(hst, 0, 50)
    refuses(hst, digital.fmu.serializeFMUstate(digital.fmu.getFMUstate()), "another model")
    refuses(digital, hst.fmu.serializeFMUstate(hst.fmu.getFMUstate()), "another model")
    digital.free()
    hst.free()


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
    inst.free()
    reference_run.free()


def test_foreign_or_freed_state_pointers_are_refused(model):
    a, b = started(model, name="a"), started(model, name="b")
    s = a.fmu.getFMUstate()
    assert status_of(lambda: b.fmu.setFMUstate(s)) == fmi2Error
    assert "not an FMU state of this instance" in b.log.text()
    a.fmu.freeFMUstate(s)
    assert status_of(lambda: a.fmu.setFMUstate(s)) == fmi2Error
    a.fmu.doStep(0.0, 1e-3)
    a.free()
    b.free()


# ------------------------------------------------------------------ bad values

@pytest.mark.parametrize("name,bad", [
    ("pump_line_volume", 0.0), ("motor_line_volume", -1e-6), ("bulk_modulus", 0.0),
    ("motor_inertia", -5e-3), ("pump2_displacement", 0.0), ("motor_displacement", -1e-6),
    ("relief_time_constant", -0.2), ("switching_time_constant", -1e-3), ("pump_leakage", -1e-12),
    ("valve_conductance", -7e-7), ("makeup_conductance", -1.0), ("laminar_pressure", 0.0),
    ("relief_pressure", float("nan")), ("relief_gain", float("inf")),
    ("max_displacement", 0.0), ("displacement_time_constant", -0.05),
])
def test_non_physical_parameters_are_refused(name, bad, model):
    if not model.has(name):
        pytest.skip(f"{model} has no {name}")
    inst = harness.Instance(model.fmu)
    old = None
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    old = inst.get([name])[0]
    assert status_of(lambda: inst.fmu.setReal([inst.vr(name)], [bad])) == fmi2Error
    assert name in inst.log.text()
    assert inst.get([name])[0] == old
    inst.fmu.exitInitializationMode()
    inst.fmu.doStep(0.0, 1e-3)
    inst.free()


@pytest.mark.parametrize("name,value,clamped", [
    ("valve_opening", 1.7, 1.0), ("valve_opening", -0.2, 0.0),
    ("pump_speed", -10.0, 0.0), ("load_torque", -5.0, 0.0),
    ("displacement_command", 1.3, 1.0), ("displacement_command", -0.5, 0.0),
])
def test_inputs_beyond_their_bounds_are_clamped_with_a_warning(name, value, clamped, model):
    if not model.has(name):
        pytest.skip(f"{model} has no {name}")
    inst = started(model)
    inst.fmu.setReal([inst.vr(name)], [value])
    assert inst.get([name])[0] == clamped
    assert any(s == 1 and "clamped" in m for s, _, m in inst.log.messages)
    inst.fmu.doStep(0.0, 1e-3)
    inst.free()


def test_integer_parameter_checks(model):
    inst = harness.Instance(model.fmu)
    vr = inst.vr("max_internal_steps")
    assert inst.fmu.getInteger  # present
    assert status_of(lambda: inst.fmu.setInteger([vr], [0])) == fmi2Error
    assert "out of range" in inst.log.text()
    assert status_of(lambda: inst.fmu.setReal([vr], [5.0])) == fmi2Error
    assert status_of(lambda: inst.fmu.setInteger([inst.vr("pump_speed")], [5])) == fmi2Error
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
    f.doStep(0.0, 1e-3)
    inst.free()


def test_every_call_in_a_wrong_state_is_refused(model):
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    for call in (lambda: f.doStep(0.0, 1e-3), lambda: f.exitInitializationMode(), lambda: f.terminate(),
                 lambda: f.getStatus(fmi2DoStepStatus), lambda: f.getReal([1])):
        inst.log.clear()
        assert status_of(call) == fmi2Error
        assert "not allowed in state" in inst.log.text()
    inst.free()


# ------------------------------------------------------------------ faults

def test_a_step_beyond_the_work_cap_is_discarded_and_recoverable(model):
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setInteger([inst.vr("max_internal_steps")], [40])
    inst.set(model.startup["inputs"])
    f.exitInitializationMode()
    for k in range(100):
        f.doStep(k * 1e-3, 1e-3)
    saved = f.getFMUstate()
    # No output is read at 0.1 before the failing step: the step itself must
    # keep the state there (the integrator has run past it and overwritten
    # the internal step that covered it).
    # The rest of the start-up transient needs far more than 40 steps.
    assert status_of(lambda: f.doStep(0.1, 1.0)) == fmi2Discard
    text = inst.log.text()
    assert "max_internal_steps = 40" in text and "reached t =" in text
    assert f.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(0.1)
    kept = inst.get(OUTPUTS)
    assert status_of(lambda: f.doStep(0.1, 1e-3)) == fmi2Error  # stepFailed: no more steps
    f.setFMUstate(saved)
    assert inst.get(OUTPUTS) == kept  # the state was kept at the last communication point
    f.doStep(0.1, 1e-3)  # restored: it continues
    f.reset()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    assert f.getInteger([inst.vr("max_internal_steps")])[0] == 100000
    f.doStep(0.0, 0.5)
    inst.free()


# ------------------------------------------------------------------ many instances

def solo(load, model=harness.MODELS[harness.DIGITAL]):
    inst = started(model, name=f"solo{load}")
    inst.set({"load_torque": load})
    out = run_steps(inst, 0, 300)
    inst.free()
    return out


def test_dozens_of_instances_interleaved_match_solo_runs():
    loads = [20.0 + 2.0 * i for i in range(36)]
    insts = []
    for i, load in enumerate(loads):
        inst = started(name=f"i{i}")
        inst.set({"load_torque": load})
        insts.append(inst)
    rows = [[] for _ in insts]
    for k in range(300):
        for i, inst in enumerate(insts):
            inst.fmu.doStep(k * 1e-3, 1e-3)
            rows[i].append(inst.get(OUTPUTS))
    for i in (0, 17, 35):
        assert np.array_equal(np.array(rows[i]), solo(loads[i]))
    for inst in insts:
        inst.free()


def test_instances_in_parallel_threads_match_solo_runs():
    """Both models at once: one binary's instances of either, in threads."""
    hst = harness.MODELS["HydrostaticTransmission"]
    loads = [30.0, 45.0, 60.0, 75.0, 90.0, 10.0, 50.0, 65.0]
    model_of = {load: hst if i % 2 else harness.MODELS[harness.DIGITAL] for i, load in enumerate(loads)}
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

def test_soak_ten_minutes_of_random_duty(model):
    """600 s of random pump codes (or displacements), loads, valve openings and
    shaft speeds at 10 ms communication steps: every output finite, the
    balance closed."""
    rng = random.Random(2026)
    inst = started(model)
    f = inst.fmu
    dt, n = 1e-2, 60000
    names = ["E_pump", "E_makeup", "E_stored"] + LOSSES
    e_stored0 = inst.get(["E_stored"])[0]
    for k in range(n):
        if k % 37 == 0:
            code = rng.randrange(16)
            if model.has("pump1_on"):
                inst.set({f"pump{i + 1}_on": bool(code >> i & 1) for i in range(4)})
            else:
                inst.set({"displacement_command": code / 15})
        if k % 101 == 0:
            inst.set({"load_torque": rng.uniform(0, 100), "valve_opening": rng.uniform(0, 1)})
        if k % 293 == 0:
            inst.set({"pump_speed": rng.uniform(0.2, 1.0) * 154.46})
        f.doStep(k * dt, dt)
        if k % 1000 == 999 or k == n - 1:
            out = inst.get(OUTPUTS)
            assert all(np.isfinite(out)), f"non-finite output at t = {(k + 1) * dt}"
            e = dict(zip(names, inst.get(names)))
            defect = e["E_pump"] + e["E_makeup"] - sum(e[x] for x in LOSSES) - (e["E_stored"] - e_stored0)
            assert abs(defect) <= 1e-6 * max(e["E_pump"], 1.0), (k, defect, e["E_pump"])
    assert inst.get(["E_pump"])[0] > 1e5
    inst.free()
