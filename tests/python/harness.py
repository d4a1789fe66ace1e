"""Drive the packaged FMUs through fmpy's FMI 2.0 co-simulation API.

Scenarios come from tests/scenarios.json (the transmissions) and
tests/drivetrain_scenarios.json (the drivetrain), with the semantics stated
there: inputs are piecewise constant, a value set at communication point t
is in force over the following step, and the outputs at t are read after the
inputs of t are set.

`MODELS` holds one profile per FMU of the crate: what the shared contract
tests (test_fmi_calls, test_robustness, test_model_exchange,
test_model_description) need to drive it, so that each contract test is
written once and runs for every FMU it applies to.
"""

import json
import math
import os
import pathlib
import re
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from cosim import driver, metric  # noqa: E402
from cosim.driver import Log, callbacks, unique, variables_of  # noqa: E402,F401

# Absolute: some tests and the Dask workers run from other directories.
FMU = pathlib.Path(os.environ.get("DHT_FMU", ROOT / "fmu" / "DigitalHydrostaticTransmission.fmu")).resolve()
SCENARIOS = json.loads((ROOT / "tests" / "scenarios.json").read_text())
DRIVETRAIN_SCENARIOS = json.loads((ROOT / "tests" / "drivetrain_scenarios.json").read_text())
RAMP_SCENARIOS = json.loads((ROOT / "tests" / "input_ramp_scenarios.json").read_text())
REFERENCE = ROOT / "tests" / "reference"
DIGITAL = "DigitalHydrostaticTransmission"
HST = "HydrostaticTransmission"
DRIVETRAIN = "Drivetrain"
CONTROLLER = "DriveController"

# The start-up's pump speed: q_p w_p = 723e-6 m3/s.
STARTUP_PUMP_SPEED = 151.42476590302803


class Model:
    """One of the FMUs built from the crate, and what the shared contract
    tests need to drive it. Every attribute is described where the
    profiles below set it; `None` marks what does not apply to a model
    (a test that needs it is not run for that model)."""

    def __init__(self, ident, **profile):
        self.id = ident
        # All FMUs are packaged side by side; DHT_FMU names the digital one.
        self.fmu = FMU if ident == DIGITAL else FMU.parent / f"{ident}.fmu"
        defaults = dict(
            kind="transmission",
            # The scenario of the accuracy tests (large and small steps,
            # tolerance, the default experiment), and its reference trace.
            startup=None, reference=None,
            # Set (in initialisation mode) by `started` in the contract
            # tests: inputs and parameters that make the model do something.
            start_inputs=None, start_parameters={},
            # The communication step of the contract tests.
            dt=1e-3,
            # Whether the model integrates a continuous state with the
            # FMU's solver (tolerance, max_internal_steps, ...), and whether
            # it offers Model Exchange (its model description must say so).
            solver=True, model_exchange=True,
            # An output that moves at every step once started.
            probe=None,
            # Outputs the accuracy tests compare with the reference.
            accuracy=[],
            # (parameters to set, output, predicate): read in
            # initialisation mode, it is the initial state already.
            init_check=None,
            # (parameter, value tried after initialisation, value kept).
            fixed_parameter=None,
            # (input, another value, its start value): a reset takes the
            # input back to its start value.
            reset_probe=None,
            # (Real input, its value once started), and a second Real input
            # for the all-or-nothing check.
            real_input=None, other_input=None,
            # A variable that is not a Real (getReal of it is refused).
            not_real=None,
            # (input, value beyond its bounds, the clamped value): every
            # bounded Real input of the model is in this list.
            clamps=[],
            # (parameter, bad value): each refused, the old value kept.
            bad_parameters=[],
            # Substrings of the debug log of the start-up, and over how many
            # contract steps (dt) they are all logged.
            startup_events=[], event_steps=30,
            # An input change and its undo; a schedule of input changes
            # over a run (contract step index -> inputs); the inputs that
            # make a second instance differ.
            change={}, undo={}, schedule={}, perturbation={},
            # (input, rate, outputs): an input ramped by its derivative over
            # one step against the same ramp fed as a staircase.
            ramp=None,
            # Outputs that are states: their output derivatives are their
            # der(...) variables; `rate_output` is one whose derivative is
            # along the trajectory (by its der(...) in the model).
            state_outputs=[], rate_output=None,
            # Co-Simulation directional derivatives: the inputs set at
            # initialisation, the outputs with direct feedthrough, the
            # Real inputs, and (output, input, sign) of one entry.
            cs_dd=None,
            # Model Exchange: the states (in order), a state at which the
            # directional derivatives are checked, and a stuck body's
            # break-away in event mode.
            me=None,
            # The energy balance: (supplied, spent, stored).
            energy=None,
            # (start values, output, expected final value or None for the
            # reference's, rel): fmpy's simulate_fmu of the default experiment.
            default_run=None,
            # (max_internal_steps, contract steps before, the step that
            # needs more internal steps than that).
            work_cap=None,
            # The large-step test takes fine (1 ms) steps until here, where
            # the scenario's last input change is, and large ones after.
            coarse_from=0.0,
        )
        unknown = set(profile) - set(defaults)
        if unknown:
            raise TypeError(f"unknown profile fields {unknown}")
        defaults.update(profile)
        for k, v in defaults.items():
            setattr(self, k, v)
        if self.start_inputs is None and self.startup is not None:
            self.start_inputs = dict(self.startup["inputs"])

    # The scenario's name (the transmissions' is its reference's too).
    @property
    def startup_name(self):
        return self.startup["name"]

    @property
    def md(self):
        return model_description(self.fmu)

    def has(self, name):
        return name in variables_of(self.fmu)

    def __repr__(self):
        return self.id


def _named(doc, name):
    for s in doc["scenarios"]:
        if s["name"] == name:
            return s
    raise KeyError(name)


def scenario(name):
    """A scenario of tests/scenarios.json (the transmissions')."""
    return _named(SCENARIOS, name)


def scenario_names():
    return [s["name"] for s in SCENARIOS["scenarios"]]


def ramp_scenario(name):
    """A scenario of tests/input_ramp_scenarios.json (ramps linear in time)."""
    return _named(RAMP_SCENARIOS, name)


def ramp_scenario_names():
    return [s["name"] for s in RAMP_SCENARIOS["scenarios"]]


def drivetrain_scenario(name):
    """A scenario of tests/drivetrain_scenarios.json; its reference trace
    is drivetrain_<name>."""
    return _named(DRIVETRAIN_SCENARIOS, name)


def drivetrain_scenario_names():
    return [s["name"] for s in DRIVETRAIN_SCENARIOS["scenarios"]]


_TRANSMISSION_LOSSES = ["E_load", "E_relief", "E_valve", "E_leakage", "E_friction"]
_TRANSMISSION_CLAMPS = [("valve_opening", 1.5, 1.0), ("valve_opening", 1.7, 1.0), ("valve_opening", -0.2, 0.0),
                        ("pump_speed", -10.0, 0.0), ("load_torque", -5.0, 0.0)]
# The line, motor, relief and valve parameters both transmissions have.
_TRANSMISSION_BAD = [
    ("pump_line_volume", 0.0), ("motor_line_volume", -1e-6), ("bulk_modulus", 0.0), ("bulk_modulus", -1.0),
    # below the declared floors: an output (the stored energy, a loss)
    # would overflow where every state is finite
    ("bulk_modulus", 9e5), ("emotor_rated_efficiency", 0.4), ("inverter_efficiency", 1e-300),
    ("motor_inertia", 0.0), ("motor_inertia", -5e-3), ("motor_displacement", -1e-6),
    ("relief_time_constant", -0.1), ("relief_time_constant", -0.2), ("pump_leakage", -1e-12),
    ("valve_conductance", -7e-7), ("makeup_conductance", -1.0), ("laminar_pressure", 0.0),
    ("relief_pressure", float("nan")), ("relief_gain", float("inf")),
]
_TRANSMISSION_STATES = ["pump_pressure", "motor_pressure", "motor_speed", "relief_lag_flow", "E_pump", "E_load",
                        "E_relief", "E_valve", "E_leakage", "E_friction", "E_makeup"]


def _transmission(ident, startup, change, undo, clamps, bad, me_inputs, me_overrides, me_parameters):
    return Model(
        ident,
        startup=startup, reference=startup["name"],
        probe="pump_pressure",
        accuracy=["pump_pressure", "motor_pressure", "motor_speed", "E_pump"],
        init_check=({}, "pump_pressure", lambda p: p > 0),
        fixed_parameter=("relief_pressure", 1e7, 19e6),
        reset_probe=("pump_speed", 100.0, 1475 * 2 * math.pi / 60),
        real_input=("load_torque", 60.0), other_input="valve_opening",
        not_real="relief_inertial",
        clamps=_TRANSMISSION_CLAMPS + clamps,
        bad_parameters=_TRANSMISSION_BAD + bad,
        startup_events=["motor stiction switched", "relief valve switched"], event_steps=30,
        change=change, undo=undo,
        # Less flow and load, then full flow throttled.
        schedule={600: {**change, "load_torque": 40.0}, 800: {**undo, "valve_opening": 0.4}},
        perturbation={"load_torque": 30.0, **change},
        ramp=("pump_speed", -2000.0, ["pump_pressure", "motor_speed", "E_pump"]),
        state_outputs=["motor_speed", "pump_pressure", "motor_pressure"], rate_output="E_pump",
        cs_dd=dict(inputs={"valve_opening": 0.7}, outputs=["valve_flow", "pump_flow", "pump_torque"],
                   knowns=["pump_speed", "valve_opening", "load_torque"] + me_inputs,
                   sign=("valve_flow", "valve_opening", 1.0)),
        me=dict(
            states=_TRANSMISSION_STATES,
            start_inputs={"pump_speed": startup["inputs"]["pump_speed"]},
            # A state in the middle of the start-up transient, away from
            # switchings (the states beyond the first eleven at 1: energies in J, the
            # swash plate's position).
            time=0.02,
            x0=[2.1e7, 2.05e7, 80.0, 5e-5, 300.0, 100.0, 10.0, 20.0, 40.0, 5.0, 0.0],
            x_rest=1.0,
            scale=[1e5, 1e5, 1.0, 1e-6], scale_rest=1.0,
            parameters=me_parameters,
            knowns=["pump_speed", "valve_opening", "load_torque"] + me_inputs,
            # Inside the valve opening's range (and the displacement
            # command's), away from the clamp.
            overrides=me_overrides,
            # Push the motor line above M/q_s = 126 bar: the stiction
            # indicator flips.
            breakaway=({"pump_speed": startup["inputs"]["pump_speed"]}, "motor_pressure", 130e5, "motor_speed"),
        ),
        energy=(["E_pump", "E_makeup"], _TRANSMISSION_LOSSES, "E_stored"),
        default_run=({"pump_speed": startup["inputs"]["pump_speed"]}, "motor_speed", None, 1e-5),
        work_cap=(40, 100, 1.0),
    )


_DRIVETRAIN_STATES = ["shaft_twist", "wheel_speed", "distance", "E_in", "E_damper", "E_gear", "E_rolling",
                      "E_brake", "E_grade"]

MODELS = {
    DIGITAL: _transmission(
        DIGITAL, scenario("startup"), {"pump4_on": False}, {"pump4_on": True}, [],
        [("pump2_displacement", 0.0), ("switching_time_constant", -1e-3), ("unloading_valve_rated_flow", 9e-7)],
        [], {"valve_opening": 0.8}, {}),
    HST: _transmission(
        HST, scenario("hst_startup"), {"displacement_command": 0.47}, {"displacement_command": 1.0},
        [("displacement_command", 1.3, 1.0), ("displacement_command", -0.5, 0.0)],
        [("max_displacement", 0.0), ("displacement_time_constant", -0.05)],
        ["displacement_command"], {"valve_opening": 0.8, "displacement_command": 0.8},
        # An ideal displacement actuator, so that the command moves the
        # derivatives at once and its column is not trivially zero.
        {"displacement_time_constant": 0.0}),
    # docs/Drivetrain.md. Its start-up (ramp_flat) raises the motor speed in
    # 20 ms steps over the first second; the contract tests start it with a
    # motor speed step on a slight grade instead, which winds up the shaft
    # and sets off its oscillation at once.
    DRIVETRAIN: Model(
        DRIVETRAIN, kind="drivetrain",
        startup=drivetrain_scenario("ramp_flat"), reference="drivetrain_ramp_flat",
        start_inputs={"motor_speed": 100.0, "road_grade": 0.05},
        probe="shaft_twist",
        accuracy=["shaft_torque", "vehicle_speed", "shaft_twist", "E_in"],
        init_check=({"initial_vehicle_speed": 1.2}, "vehicle_speed", lambda v: abs(v - 1.2) < 1e-12),
        fixed_parameter=("vehicle_mass", 3000.0, 2500.0),
        reset_probe=("motor_speed", 50.0, 0.0),
        real_input=("motor_speed", 100.0), other_input="brake_command",
        not_real="max_internal_steps",
        clamps=[("brake_command", 1.5, 1.0), ("brake_command", -0.2, 0.0),
                ("road_grade", 1.3, 1.0), ("road_grade", -2.0, -1.0)],
        bad_parameters=[
            ("shaft_stiffness", 0.0), ("shaft_stiffness", -400.0), ("shaft_damping", -1.0),
            ("gear_ratio", 0.0), ("gear_efficiency", 0.4), ("gear_efficiency", 1.1),
            ("wheel_radius", 0.0), ("wheel_radius", 0.04), ("wheel_radius", 6.0),
            ("vehicle_mass", 0.0), ("vehicle_mass", -2500.0),
            ("wheel_inertia", -2.0), ("rolling_resistance", -0.01), ("rolling_resistance", 0.6),
            ("brake_torque_max", -1.0), ("initial_vehicle_speed", 60.0), ("initial_vehicle_speed", -60.0),
            ("vehicle_mass", float("nan")), ("shaft_stiffness", float("inf")),
        ],
        # ramp_flat: the wheels break away at 21 ms, the shaft torque first
        # turns negative at 1.06 s (tests/reference/drivetrain_events.json).
        startup_events=["wheel stiction switched", "sign of the shaft torque switched"], event_steps=1200,
        change={"road_grade": 0.15, "brake_command": 0.3}, undo={"road_grade": 0.05, "brake_command": 0.0},
        schedule={600: {"road_grade": 0.15, "motor_speed": 60.0}, 800: {"road_grade": 0.0, "brake_command": 0.4}},
        perturbation={"motor_speed": 80.0, "road_grade": 0.15, "brake_command": 0.3},
        ramp=("motor_speed", -2000.0, ["shaft_twist", "vehicle_speed", "E_in"]),
        state_outputs=["shaft_twist", "wheel_speed", "distance"], rate_output="E_in",
        cs_dd=dict(inputs={"brake_command": 0.3}, outputs=["torque_on_motor", "shaft_torque"],
                   knowns=["motor_speed", "road_grade", "brake_command"],
                   sign=("torque_on_motor", "motor_speed", -1.0)),
        me=dict(
            states=_DRIVETRAIN_STATES,
            # Rolling forwards with the motor driving: the modes (wheels
            # turning forwards, shaft torque positive) hold at x0 too.
            start_inputs={"motor_speed": 100.0},
            parameters={"initial_vehicle_speed": 0.9},
            time=0.5,
            x0=[0.02, 3.0, 1.0, 100.0, 10.0, 5.0, 20.0, 3.0, 1.0],
            x_rest=1.0,
            scale=[1e-3, 1.0, 1.0, 1.0], scale_rest=1.0,
            knowns=["motor_speed", "road_grade", "brake_command"],
            overrides={"motor_speed": 80.0, "road_grade": 0.05, "brake_command": 0.3},
            # Stuck wheels at rest; a shaft twist whose torque exceeds the
            # rolling resistance and the gear's friction breaks them away.
            breakaway=({}, "shaft_twist", 0.1, "wheel_speed"),
        ),
        energy=(["E_in"], ["E_damper", "E_gear", "E_rolling", "E_brake", "E_grade"], "E_stored"),
        # On the flat at a held 120 rad/s the vehicle settles at r w_m / i
        # = 1.44 m/s (the shaft's oscillation has long decayed at 10 s).
        default_run=({"motor_speed": 120.0}, "vehicle_speed", 0.3 * 120.0 / 25.0, 1e-6),
        work_cap=(40, 100, 1.0),
        coarse_from=1.0,
    ),
    # docs/DriveController.md: sampled, Co-Simulation only, no solver.
    CONTROLLER: Model(
        CONTROLLER, kind="controller", solver=False, model_exchange=False,
        # Its start-up: the default scenario with the vehicle at rest (no
        # reference trace: test_controller checks it against the rules).
        startup={"name": "default", "t_stop": 42.0, "parameters": {}, "inputs": {"vehicle_speed": 0.0},
                 "changes": [], "ramps": []},
        start_inputs={"vehicle_speed": 0.0},
        # Its own sample period: every contract step takes one sample.
        dt=1e-2,
        # The speed demand ramps from the start.
        start_parameters={"t_drive_off": 0.0},
        probe="speed_setpoint",
        init_check=None,
        fixed_parameter=("sample_period", 0.02, 0.01),
        reset_probe=("vehicle_speed", 0.7, 0.0),
        real_input=("vehicle_speed", 0.0), other_input="vehicle_speed",
        not_real="pump_code",
        clamps=[],
        bad_parameters=[
            ("sample_period", 0.0), ("sample_period", -0.01), ("cruise_speed", 11.0), ("cruise_speed", -1.0),
            ("ramp_time", -1.0), ("t_drive_off", -1.0), ("climb_grade", 1.5), ("descent_grade", -1.5),
            ("volumetric_efficiency_estimate", 0.05), ("volumetric_efficiency_estimate", 1.2),
            ("pump_speed_nominal", 0.0), ("smallest_displacement", 0.0), ("motor_displacement", -1e-6),
            ("gear_ratio", 0.0), ("wheel_radius", 0.0), ("wheel_radius", 6.0),
            ("speed_gain", -1.0), ("speed_integral_gain", -1.0),
            ("stop_speed", -0.05), ("brake_release_delay", -0.3), ("brake_margin", -0.1), ("brake_gain", -2.0),
            ("sample_period", float("nan")), ("cruise_speed", float("inf")),
        ],
        # The default scenario's first 1.5 s: the drive off at 1 s, the
        # pumps switching in, the brake let go after 0.3 s.
        startup_events=["drive phase switched", "pump code switched", "brake switched"], event_steps=150,
        change={"vehicle_speed": 0.5}, undo={"vehicle_speed": 0.0},
        schedule={600: {"vehicle_speed": 0.8}, 800: {"vehicle_speed": 1.5}},
        perturbation={"vehicle_speed": 0.5},
        default_run=({}, "speed_setpoint", 1.2, 1e-12),
    ),
}


def fmu_for(sc):
    """The FMU a scenario is written for (its "model", the digital one by default)."""
    return MODELS[sc.get("model", DIGITAL)].fmu


def model_description(fmu):
    """The FMU's modelDescription, read once per FMU."""
    return driver.model_description(fmu)


class Instance(driver.Instance):
    """cosim's instance, of the digital FMU unless told otherwise."""

    def __init__(self, fmu=FMU, name="instance", logging_on=False, kind="cs"):
        super().__init__(fmu, name, logging_on, kind)

    @property
    def unzipdir(self):
        return driver.unzipped(self.path)

    def outputs(self):
        """Every output's value (Real, Integer and Boolean, in the model
        description's order) as one list of floats, to compare runs."""
        groups = {"Real": [], "Integer": [], "Boolean": []}
        for v in self.md.modelVariables:
            if v.causality == "output":
                groups[v.type].append(v.valueReference)
        f = self.fmu
        values = []
        if groups["Real"]:
            values += list(f.getReal(groups["Real"]))
        if groups["Integer"]:
            values += [float(x) for x in f.getInteger(groups["Integer"])]
        if groups["Boolean"]:
            values += [float(bool(x)) for x in f.getBoolean(groups["Boolean"])]
        return values


def real_outputs(fmu=FMU):
    """The FMU's Real outputs, in its model description's order."""
    return [v.name for v in model_description(fmu).modelVariables
            if v.causality == "output" and v.type == "Real"]


# The accuracy metric (cosim/metric.py, shared with the study and the
# coupled drive).
FLOOR, span, deviation = metric.FLOOR, metric.span, metric.deviation


def load_reference(name):
    for suffix in (".csv", ".csv.gz"):
        path = REFERENCE / (name + suffix)
        if path.exists():
            # (deletechars: keep the "." of the coupled traces' "drivetrain.x".)
            data = np.genfromtxt(path, delimiter=",", names=True, deletechars="")
            return {n: data[n] for n in data.dtype.names}
    raise FileNotFoundError(f"no reference trace for {name} in {REFERENCE}")


def input_schedule(sc, dt):
    """Inputs to set at each communication point index: {k: {name: value}}."""
    n = int(round(sc["t_stop"] / dt))
    sched = {}
    for c in sc["changes"]:
        sched.setdefault(int(round(c["t"] / dt)), {}).update(c["inputs"])
    for r in sc["ramps"]:
        k0, k1 = int(round(r["t0"] / dt)), int(round(r["t1"] / dt))
        for k in range(k0, k1 + 1):
            tk = k * dt
            sched.setdefault(k, {})[r["input"]] = r["from"] + (r["to"] - r["from"]) * (tk - r["t0"]) / (r["t1"] - r["t0"])
    return n, sched


def logged_events(sc, fmu, tolerance=None):
    """(time of the event, time of the doStep that logged it, indicator) of
    every switching `fmu` logs (debug, logEvents) over scenario `sc` at
    1 ms steps, and its solver_events count at the end."""
    inst = Instance(fmu, logging_on=True)
    f = inst.fmu
    inst.initialize(sc["parameters"], sc["inputs"], tolerance=tolerance)
    n, sched = input_schedule(sc, 1e-3)
    out, seen = [], 0
    for k in range(n):
        if k in sched:
            inst.set(sched[k])
        f.doStep(k * 1e-3, 1e-3)
        for _, _, msg in inst.log.messages[seen:]:
            m = re.match(r"t = ([-0-9.e+]+) s: (.*) switched", msg)
            if m:
                out.append((float(m.group(1)), k * 1e-3, m.group(2)))
        seen = len(inst.log.messages)
    count = f.getInteger([inst.vr("solver_events")])[0]
    inst.free()
    return out, count


def _coarse_grid(sc, dt, coarse_from, fine=1e-3):
    """Communication points every `fine` until `coarse_from`, every `dt`
    after, with the scenario's inputs of each (its changes must all fall on
    the fine part or on the coarse grid)."""
    n_fine, fine_sched = input_schedule(sc, fine)
    k0 = int(round(coarse_from / fine))
    m = int(round((sc["t_stop"] - coarse_from) / dt))
    times = [k * fine for k in range(k0)] + [coarse_from + j * dt for j in range(m + 1)]
    ks = [int(round(t / fine)) for t in times]
    sched = {}
    for j, k in enumerate(ks):
        lo = ks[j - 1] if j else -1
        for kk in sorted(x for x in fine_sched if lo < x <= k):
            sched.setdefault(j, {}).update(fine_sched[kk])
    return times, sched


def simulate(sc, outputs, dt=1e-3, tolerance=None, fmu=None, steps_per_point=1, coarse_from=None):
    """Run scenario `sc`, returning {name: array} on the grid k*dt.

    `steps_per_point` > 1 splits every communication interval into that many
    doSteps (to exercise small communication steps); `dt` may also be larger
    than the scenario's own grid as long as input changes fall on it.
    `coarse_from` (> 0): 1 ms steps until then and steps of `dt` after, so
    that large steps can follow a scenario whose inputs change often early
    on; the result's "time" holds the communication points.
    """
    inst = Instance(fmu or fmu_for(sc))
    f = inst.fmu
    inst.initialize(sc["parameters"], sc["inputs"], tolerance=tolerance)
    vrs = [inst.vr(o) for o in outputs]
    if coarse_from:
        times, sched = _coarse_grid(sc, dt, coarse_from)
        out = np.empty((len(times), len(outputs)))
        for j, t in enumerate(times):
            if j in sched:
                inst.set(sched[j])
            out[j] = f.getReal(vrs)
            if j + 1 < len(times):
                f.doStep(currentCommunicationPoint=t, communicationStepSize=times[j + 1] - t)
        inst.free()
        res = {o: out[:, i] for i, o in enumerate(outputs)}
        res["time"] = np.array(times)
        return res
    n, sched = input_schedule(sc, dt)
    out = np.empty((n + 1, len(outputs)))
    t = 0.0
    h = dt / steps_per_point
    for k in range(n + 1):
        if k in sched:
            inst.set(sched[k])
        out[k] = f.getReal(vrs)
        if k == n:
            break
        for j in range(steps_per_point):
            f.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            t = (k * steps_per_point + j + 1) * h
    inst.free()
    res = {o: out[:, i] for i, o in enumerate(outputs)}
    res["time"] = np.arange(n + 1) * dt
    return res


def _ramp_at(r, t):
    """A linear ramp's value at t in [t0, t1] (the reference's expression)."""
    return r["from"] + (r["to"] - r["from"]) * (t - r["t0"]) / (r["t1"] - r["t0"])


def simulate_ramped(sc, outputs, dt=1e-3, rates=True, fmu=None):
    """Run a scenario of tests/input_ramp_scenarios.json in Co-Simulation
    with communication steps dt, returning {name: array} on the grid k*dt.
    At each communication point every ramp inside [t0, t1] gets its value
    there and, with `rates`, its slope by fmi2SetRealInputDerivatives for
    the step that follows (none once t1 is reached); without `rates` the
    values are held over each step. dt must divide the ramps' t0 and t1."""
    ramps = sc["ramps"]
    for r in ramps:
        for key in ("t0", "t1"):
            if abs(r[key] / dt - round(r[key] / dt)) > 1e-9:
                raise ValueError(f"dt = {dt:g} s does not divide the ramp's {key} = {r[key]:g} s")
    inst = Instance(fmu or fmu_for(sc))
    f = inst.fmu
    inst.initialize(sc["parameters"], sc["inputs"], tolerance=None)
    vrs = [inst.vr(o) for o in outputs]
    n = int(round(sc["t_stop"] / dt))
    out = np.empty((n + 1, len(outputs)))
    for k in range(n + 1):
        t = k * dt
        values, slopes = {}, {}
        for r in ramps:
            if r["t0"] <= t + 1e-12 and t <= r["t1"] + 1e-12:
                tk = min(max(t, r["t0"]), r["t1"])
                values[r["input"]] = r["to"] if abs(tk - r["t1"]) < 1e-12 else _ramp_at(r, tk)
                if rates and t < r["t1"] - 1e-12:
                    slopes[r["input"]] = (r["to"] - r["from"]) / (r["t1"] - r["t0"])
        if values:
            inst.set(values)
        if slopes:
            f.setRealInputDerivatives([inst.vr(v) for v in slopes], [1] * len(slopes), list(slopes.values()))
        out[k] = f.getReal(vrs)
        if k < n:
            f.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
    inst.free()
    res = {o: out[:, i] for i, o in enumerate(outputs)}
    res["time"] = np.arange(n + 1) * dt
    return res


def _inputs_at_start(sc, fmu):
    """The FMU's inputs ({name: variable}) and their values at the start:
    the start values, overridden by the scenario's."""
    inputs = {name: v for name, v in variables_of(fmu).items() if v.causality == "input"}
    cur = {
        name: (str(v.start).lower() in ("true", "1")) if v.type == "Boolean" else float(v.start)
        for name, v in inputs.items()
    }
    cur.update(sc["inputs"])
    return inputs, cur


def _signal(inputs, rows):
    """Rows (t, {input: value}) as the structured array fmpy takes."""
    names = list(inputs)
    dtype = [("time", np.float64)] + [
        (name, np.bool_ if inputs[name].type == "Boolean" else np.float64) for name in names
    ]
    return np.array([(t,) + tuple(v[name] for name in names) for t, v in rows], dtype=dtype)


def ramp_input_table(sc, fmu):
    """A scenario of tests/input_ramp_scenarios.json as an fmpy input
    signal: a row at each ramp's ends and none repeated, so that fmpy
    interpolates every Real input linearly (its ramps do not overlap)."""
    inputs, cur = _inputs_at_start(sc, fmu)
    rows = [(0.0, dict(cur))]
    for r in sorted(sc["ramps"], key=lambda r: r["t0"]):
        if rows[-1][0] < r["t0"]:
            rows.append((r["t0"], dict(cur)))
        cur[r["input"]] = r["to"]
        rows.append((r["t1"], dict(cur)))
    rows.append((sc["t_stop"], dict(cur)))
    return _signal(inputs, rows)


def save_trace(res, outputs, name):
    """Writes a Co-Simulation result to DHT_TRACES/`name`.csv, if that is
    set, for the second importer (tests/fmi_import), which must agree."""
    traces = os.environ.get("DHT_TRACES")
    if traces:
        cols = ["time"] + list(outputs)
        np.savetxt(
            pathlib.Path(traces) / f"{name}.csv",
            np.column_stack([res[c] for c in cols]),
            delimiter=",", header=",".join(cols), comments="", fmt="%.17g",
        )


def input_table(sc, dt, fmu):
    """The scenario's inputs as an fmpy input signal: piecewise constant,
    each change a pair of rows at the same time (a discontinuity, so fmpy
    makes it a time event and holds the value over the following interval)."""
    n, sched = input_schedule(sc, dt)
    inputs, cur = _inputs_at_start(sc, fmu)
    rows = [(0.0, dict(cur))]
    for k in sorted(k for k in sched if k > 0):
        t = k * dt
        rows.append((t, dict(cur)))
        cur.update(sched[k])
        rows.append((t, dict(cur)))
    rows.append((n * dt, dict(cur)))
    if 0 in sched:
        rows[0][1].update(sched[0])
    return _signal(inputs, rows)


def simulate_me(sc, outputs, dt=1e-3, rtol=1e-8, fmu=None, table=None):
    """Run scenario `sc` as Model Exchange with fmpy's CVode; outputs
    interpolated onto the grid k*dt (the post-event value at event times).
    `table`: the input signal (default: the scenario's inputs held
    piecewise constant, input_table)."""
    from fmpy import simulate_fmu

    fmu = fmu or fmu_for(sc)
    n = int(round(sc["t_stop"] / dt))
    res = simulate_fmu(
        str(fmu), fmi_type="ModelExchange", solver="CVode", relative_tolerance=rtol,
        stop_time=sc["t_stop"], output_interval=dt, start_values=dict(sc["parameters"]),
        input=input_table(sc, dt, fmu) if table is None else table, output=outputs,
    )
    t = res["time"]
    grid = np.arange(n + 1) * dt
    # Rightmost row at or before each grid time: after any event there.
    idx = np.searchsorted(t, grid + 1e-12, side="right") - 1
    out = {}
    for o in outputs:
        v = res[o].astype(float)
        lo = np.clip(idx, 0, len(t) - 1)
        hi = np.clip(idx + 1, 0, len(t) - 1)
        span = np.where(t[hi] > t[lo], t[hi] - t[lo], 1.0)
        w = np.clip((grid - t[lo]) / span, 0.0, 1.0)
        out[o] = np.where(t[hi] > t[lo], v[lo] + w * (v[hi] - v[lo]), v[lo])
    out["time"] = grid
    return out
