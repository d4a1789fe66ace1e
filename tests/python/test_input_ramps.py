"""Inputs that ramp linearly in time (tests/input_ramp_scenarios.json)
against a reference that integrates them as ramps, not as a staircase
(tests/reference/reference.py, its LinearRamps): in Co-Simulation with
each ramp's slope passed by fmi2SetRealInputDerivatives, at communication
steps of 1 to 50 ms, and in Model Exchange under CVode with fmpy
interpolating the inputs linearly."""

import numpy as np
import pytest

import harness
from harness import deviation
from test_model_exchange import instantaneous_peaks
from test_reference import OUTPUTS

# A fifth of the reference tests' bound (1e-4 of range, test_reference.py);
# measured (2026-12-17): 1.4e-6 to 3.3e-6 in Co-Simulation at 1 to 50 ms,
# 6.2e-6 and 7.0e-6 in Model Exchange; held inputs at 10 ms miss by 1.2e-2
# and 2.4e-2.
BOUND = 2e-5
PEAKS = ("pump_pressure_peak", "motor_pressure_peak")


def on_grid(ref, dt):
    """The reference (1 ms rows) at the communication points k*dt, its
    peak rows taken over each communication step (the largest of the 1 ms
    rows in (t_{k-1}, t_k], docs/model.md §10a)."""
    s = int(round(dt / 1e-3))
    out = {n: v[::s] for n, v in ref.items()}
    for p in PEAKS:
        v = ref[p]
        out[p] = np.array([v[0]] + [v[max(k * s - s + 1, 0):k * s + 1].max()
                                    for k in range(1, len(out["time"]))])
    return out


def worst(res, ref):
    devs = {o: deviation(res, ref, o)[0] for o in OUTPUTS if o in ref}
    name = max(devs, key=devs.get)
    return devs[name], name


@pytest.mark.parametrize("dt", [1e-3, 1e-2, 5e-2])
@pytest.mark.parametrize("name", harness.ramp_scenario_names())
def test_co_simulation_with_input_derivatives_follows_the_ramps(name, dt):
    """Inside a step the FMU moves each input along the slope it was given,
    so the result does not depend on the communication step: at 50 ms as at
    1 ms it stays within the reference tests' bound of the continuous ramp."""
    sc = harness.ramp_scenario(name)
    ref = on_grid(harness.load_reference(name), dt)
    res = harness.simulate_ramped(sc, OUTPUTS, dt)
    assert len(res["time"]) == len(ref["time"])
    dev, which = worst(res, ref)
    assert dev < BOUND, (which, dev)


@pytest.mark.parametrize("name", harness.ramp_scenario_names())
def test_held_inputs_miss_the_ramps(name):
    """The same values held over each 10 ms step (no derivatives) are a
    staircase, which the reference tells apart from the ramp by more than
    ten times the bound: the test above can fail."""
    sc = harness.ramp_scenario(name)
    ref = on_grid(harness.load_reference(name), 1e-2)
    dev, _ = worst(harness.simulate_ramped(sc, OUTPUTS, 1e-2, rates=False), ref)
    assert dev > 10 * BOUND, dev


@pytest.fixture
def cvode_sets_the_inputs(monkeypatch):
    """fmpy 0.3.32's CVode right-hand side sets the time and the states but
    not the inputs (only its root function does, at the times it checks for
    roots), so an input that varies between events is seen late, by up to
    one internal step: with these ramps 5.7e-3 of range off. Patched here to
    set the continuous inputs at every time it evaluates the derivatives, as
    a Model Exchange importer must."""
    from fmpy.sundials import CVodeSolver

    unpatched = CVodeSolver.f

    def f(self, t, y, ydot, user_data):
        self.set_time(t)
        self.input.apply(t, discrete=False)
        return unpatched(self, t, y, ydot, user_data)
    monkeypatch.setattr(CVodeSolver, "f", f)


@pytest.mark.parametrize("name", harness.ramp_scenario_names())
def test_model_exchange_with_interpolated_inputs_follows_the_ramps(name, cvode_sets_the_inputs):
    sc = harness.ramp_scenario(name)
    fmu = harness.fmu_for(sc)
    ref = instantaneous_peaks(harness.load_reference(name))
    res = harness.simulate_me(sc, OUTPUTS, fmu=fmu, table=harness.ramp_input_table(sc, fmu))
    dev, which = worst(res, ref)
    assert dev < BOUND, (which, dev)
