"""One run: a strategy's controller driving a packaged FMU through a duty
cycle with fmpy's FMU2Slave, and the metrics of that run.

A run instantiates the FMU once, sets it up with the FMU's default tolerance
(none passed to fmi2SetupExperiment), sets the parameter overrides and the
controller's start-from-a-stop inputs in initialisation mode, then at every
communication point t_k = k h (h = the controller period): reads the
outputs, gives the controller the speed demand and the measurements, sets its
commands and the duty cycle's load torque, and steps to t_k + h.  Inputs are
held over the step (zero-order hold), so a load ramp of the cycle reaches
the FMU as a 10 ms staircase.  Row k of the series holds the outputs
measured at t_k and the commands decided from them.

Every variable is looked up by name in the FMU's modelDescription.xml; value
references are not assumed.  The outputs recorded are every Real output the
model description declares (`outputs`), so a new output of the FMU is in the
series without a change here.  Peaks are taken from the FMU's peak outputs
(`pump_pressure_peak`, `motor_pressure_peak`: the maximum of the continuous
solution over each step), not from the samples.
"""

import math
import os
import pathlib
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from cosim.driver import FMUError, Instance, model_description

from . import controllers, duty_cycle, losses

ROOT = pathlib.Path(__file__).resolve().parents[1]
# The model each kind of run needs, and the environment variable that may
# name another archive of it (a wrong one is refused by name, not by a
# missing variable minutes later).
MODEL_NAMES = {"digital": "DigitalHydrostaticTransmission", "variable": "HydrostaticTransmission"}
ENV_VARS = {"digital": "DHT_FMU", "variable": "HT_FMU"}
# Absolute: the Dask workers may run from another directory.
FMUS = {kind: pathlib.Path(os.environ.get(ENV_VARS[kind], ROOT / "fmu" / f"{name}.fmu")).resolve()
        for kind, name in MODEL_NAMES.items()}

# The energy terms of the hydraulic balance (docs/model.md §10) that are
# losses, and those of the wire (pump shaft and electric drive).
LOSSES = ("E_relief", "E_valve", "E_leakage", "E_friction", "E_motor_friction")
WIRE_LOSSES = ("E_pump_friction", "E_idle", "E_motor_loss", "E_inverter_loss")
ENERGIES = ("E_pump", "E_load", "E_shaft", "E_makeup") + LOSSES + WIRE_LOSSES + ("E_pump_shaft", "E_electric")
MEASURED = ("motor_speed", "pump_pressure", "motor_pressure")  # what the controllers may see

# How far a continuous command must move back before it counts as a
# reversal: 1 % of its span, so the PI's sub-percent corrections do not count.
REVERSAL_DEADBAND = {"pump_speed": 0.01 * controllers.W_50HZ, "displacement_command": 0.01, "valve_opening": 0.01}


# FMU parameters whose values go into the metrics (the sweep varies them).
REPORTED_PARAMETERS = ("relief_pressure", "relief_time_constant", "pump_leakage")
ACTUATOR_PARAMETER = {"digital": "switching_time_constant", "variable": "displacement_time_constant"}


def outputs(path):
    """The FMU's Real outputs, in the order of its model description: the
    runner records every one of them."""
    md = model_description(path)
    return tuple(v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real")


@dataclass
class Case:
    """One (strategy, duty cycle, overrides) run.  Plain data, so it pickles
    to a Dask worker; `parameters` are FMU parameters by name (and the
    study's own of `losses.STUDY_PARAMETERS`), `controller` keyword
    arguments of the strategy's controller class.  `losses`: the loss
    models of docs/model.md §9 on (the study's runs) or the paper's model."""

    strategy: str
    cycle: str = "full"
    speed_scale: float = 1.0
    load_scale: float = 1.0
    load_level: float = None
    parameters: dict = field(default_factory=dict)
    controller: dict = field(default_factory=dict)
    tag: str = ""
    losses: bool = True
    sample: int = None  # Monte Carlo draw

    def duty(self):
        return duty_cycle.get(self.cycle).scaled(self.speed_scale, self.load_scale, self.load_level)


def fmu_path(kind, fmus=None):
    unknown = set(fmus or {}) - set(FMUS)
    if unknown:
        raise FMUError(f"no kind of FMU {', '.join(sorted(unknown))} (the study runs {', '.join(FMUS)})")
    return pathlib.Path((fmus or {}).get(kind, FMUS[kind]))


def check_fmu(kind, fmus=None):
    """The FMU a run of `kind` takes, refused with the reason if it is not
    there, not an FMU, or another model than that kind's."""
    path = fmu_path(kind, fmus)
    if not path.exists():
        raise FMUError(f"{path} not found: build it with `cargo xtask fmu`, or name it with {ENV_VARS[kind]}")
    try:
        name = model_description(path).modelName
    except Exception as e:
        raise FMUError(f"{path} is not an FMU ({type(e).__name__}: {e})") from None
    if name != MODEL_NAMES[kind]:
        raise FMUError(f"{path} is the model {name}; the {kind} runs need {MODEL_NAMES[kind]} ({ENV_VARS[kind]})")
    return path


def check_overrides(case, kind, fmus=None):
    """Refuse a parameter override that neither transmission FMU nor the
    study has: `fmu_parameters` passes a run only the overrides its FMU
    has (a sweep sets the digital pump's switching time for the variable
    pump's runs too), so a misspelt name would otherwise be dropped in
    every run without a word."""
    known = set(losses.STUDY_PARAMETERS)
    for other in FMUS:
        try:
            md = model_description(check_fmu(other, fmus))
        except FMUError:
            if other == kind:
                raise
            continue  # the other kind's FMU is not needed for this run
        known |= {v.name for v in md.modelVariables if v.causality == "parameter"}
    unknown = sorted(set(case.parameters) - known)
    if unknown:
        raise FMUError(f"{case.strategy}: no parameter {', '.join(map(repr, unknown))} in either transmission "
                       "FMU or the study")


def fmu_parameters(case, variables):
    """The FMU parameters of a run: the loss models' switches, the
    strategy's own (the inverter for (b); for (e) the stand-in of
    `controllers.OpenCentre`), then the case's overrides, each only where
    the FMU has it."""
    p = dict(losses.ON) if case.losses else {}
    if case.strategy in ("b", "p") and case.losses:
        p["inverter"] = True
    p.update({k: v for k, v in case.parameters.items() if k not in losses.STUDY_PARAMETERS})
    if case.strategy == "e":
        # the pumps' friction, the bypass and the electric motor are the runner's
        # (open_centre); the four pumps' slip becomes the pump line's leakage
        if case.losses:
            value = {k: float(p.get(k, variables[k].start)) for k in ("gear_pump_slip", "oil_viscosity",
                                                                "pump1_displacement", "pump2_displacement",
                                                                "pump3_displacement", "pump4_displacement")}
            d_total = sum(value[f"pump{i}_displacement"] for i in range(1, 5))
            p["pump_leakage"] = value["gear_pump_slip"] * d_total / value["oil_viscosity"]
        p["pump_losses"] = False
        p["drive_losses"] = False
    return {k: v for k, v in p.items() if k in variables}


def start_value(v):
    """A model variable's start value as a Python value of its type (fmpy
    keeps it as the XML's string)."""
    if v.type == "Boolean":
        return str(v.start).lower() in ("true", "1")
    if v.type == "Integer":
        return int(v.start)
    return float(v.start)


def controller_arguments(case):
    kw = dict(case.controller)
    if case.strategy == "e" and "bypass_margin" in case.parameters:
        kw.setdefault("margin", case.parameters["bypass_margin"])
    return kw


# --- a run -----------------------------------------------------------------

@dataclass
class Result:
    case: Case
    metrics: dict
    series: dict = None
    messages: list = None


def run(case, fmus=None, keep_series=True):
    """Simulate `case`; returns a Result with the metrics and, if
    `keep_series`, the time series (arrays on the communication grid)."""
    wall0 = time.perf_counter()
    ctrl = controllers.make(case.strategy, **controller_arguments(case))
    h = ctrl.period
    cyc = case.duty()
    n = int(round(cyc.duration / h))
    tgrid = np.arange(n + 1) * h
    w_dem = cyc.speed(tgrid)
    load = cyc.load(tgrid)

    check_overrides(case, ctrl.fmu, fmus)
    path = check_fmu(ctrl.fmu, fmus)
    names = outputs(path)
    inst = Instance(path, name="study")
    f = inst.fmu
    try:
        params = fmu_parameters(case, inst.vars)
        out_vr = [inst.var(o).valueReference for o in names]
        meas_idx = [names.index(m) for m in MEASURED]
        load_vr = inst.var("load_torque").valueReference
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        inst.set(params)
        # every parameter's value in this run, for the metrics and for (e)
        values = {v.name: (params[v.name] if v.name in params else start_value(v)) for v in inst.md.modelVariables
                  if v.causality == "parameter"}
        parameters = {k: float(values[k]) for k in REPORTED_PARAMETERS if k in values}
        act = ACTUATOR_PARAMETER[ctrl.fmu]
        parameters["actuator_time_constant"] = float(values[act])
        ctrl.reset()
        first = ctrl.initial()
        inst.set({**first, "load_torque": load[0]})
        f.exitInitializationMode()

        y = np.empty((n + 1, len(names)))
        code = np.zeros(n + 1, dtype=np.int64)
        cont = np.full(n + 1, np.nan)
        qdem = np.full(n + 1, np.nan)
        wp = np.full(n + 1, np.nan)
        applied = {k: v for k, v in first.items()}
        real_names = [k for k, v in first.items() if not isinstance(v, bool)]
        real_vr = [inst.var(k).valueReference for k in real_names] + [load_vr]
        bool_names = [k for k, v in first.items() if isinstance(v, bool)]
        bool_vr = [inst.var(k).valueReference for k in bool_names]
        code_prev = sum(1 << i for i, k in enumerate(controllers.PUMP_INPUTS) if first.get(k))
        for k in range(n + 1):
            row = f.getReal(out_vr)
            y[k] = row
            if k == n:
                code[k], cont[k], qdem[k], wp[k] = code[k - 1], cont[k - 1], qdem[k - 1], wp[k - 1]
                break
            t = k * h
            cmd = ctrl.step(t, float(w_dem[k]), {m: row[i] for m, i in zip(MEASURED, meas_idx)})
            inp = cmd.inputs
            if bool_names and any(inp[b] != applied[b] for b in bool_names):
                f.setBoolean(bool_vr, [inp[b] for b in bool_names])
            f.setReal(real_vr, [inp[r] for r in real_names] + [float(load[k])])
            applied = inp
            code[k] = cmd.code if ctrl.fmu == "digital" else 0
            cont[k], qdem[k] = cmd.continuous, cmd.flow_demand
            wp[k] = inp.get("pump_speed", np.nan)
            f.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    except Exception as e:
        msgs = "\n".join(m for _, _, m in inst.messages())
        inst.free()
        raise FMUError(f"{case.strategy} on {cyc.name}: {e}\n{msgs}") from e
    messages = list(inst.messages())
    inst.free()

    series = {o: y[:, i] for i, o in enumerate(names)}
    series.update(time=tgrid, speed_demand=w_dem, load_torque=load, code=code, command=cont, flow_demand=qdem,
                  pump_speed=wp, kind=cyc.kind(tgrid))
    series["E_bypass"] = np.zeros(n + 1)
    if case.strategy == "e":
        open_centre(series, ctrl, values, case.losses)
    m = metrics(series, case, ctrl, code_prev)
    m.update(parameters)
    if ctrl.fmu == "digital":
        m["switching_throttle_bound"] = switching_throttle_bound(series, values, code_prev)
        m["E_unloading"] = idling(series, values, code_prev)[1]
    if case.sample is not None:
        m["sample"] = case.sample
    m["wall_time"] = time.perf_counter() - wall0
    m["fmu_warnings"] = sum(1 for s, _, _ in messages if s >= 1)
    return Result(case, m, series if keep_series else None, messages)


def switching_throttle_bound(s, p, code0=0):
    """An upper bound (J) on what the on/off valves' switchings would cost
    if they throttled (docs/model.md §13 leaves it out): while a valve
    moves, the flow q_i w_p T_v is in transit between the pump line and tank
    (the integral of 1 - y_i switching on, of y_i switching off), and a
    valve throttles it from no more than the pump line's pressure, so each
    toggle costs at most p_p q_i w_p T_v, at the pressure and speed of the
    step it is commanded in."""
    q = [float(p[f"pump{i + 1}_displacement"]) for i in range(4)]
    tv = float(p["switching_time_constant"])
    codes = np.concatenate([[code0], s["code"]]).astype(np.int64)
    total = 0.0
    for k in np.flatnonzero(codes[1:] != codes[:-1]):
        flipped = int(codes[k + 1] ^ codes[k])
        disp = sum(q[i] for i in range(4) if flipped >> i & 1)
        total += max(float(s["pump_pressure"][k]), 0.0) * disp * float(s["pump_speed"][k]) * tv
    return total


def idling(s, p, code0=0):
    """The idling pumps' energy (J), rebuilt from the commands of a digital
    run: ``(E_idle, E_unloading)``, E_idle as the FMU integrates it
    (docs/model.md §9.3) and E_unloading its first term, the unloading
    valves' throttling Q_u dp_u. E_idle is a pump-shaft loss, so the flow
    the idling pumps circulate is in no E_hydraulic; the report needs its
    throttling on its own, which the FMU does not output.

    Per communication step the code and the pump speed are held, so each
    valve's 1 - y_i relaxes exponentially (time constant T_v) towards its
    command, and the integrals of (1 - y_i) and (1 - y_i)^3 over the step
    are closed forms. Both are 0 without the pump loss model."""
    if not p.get("pump_losses"):
        return 0.0, 0.0
    q = [float(p[f"pump{i + 1}_displacement"]) for i in range(4)]
    tv = float(p["switching_time_constant"])
    unload = float(p["unloading_valve_pressure_drop"]) / float(p["unloading_valve_rated_flow"]) ** 2
    coulomb = float(p["gear_pump_coulomb"])
    drag = float(p["gear_pump_viscous"]) * float(p["oil_viscosity"])
    pc = float(p["gear_pump_drag_pressure"])
    t = s["time"]
    # 1 - y_i at the start of each step; y_i(0) = s_i of the initial code
    u = np.array([0.0 if code0 >> i & 1 else 1.0 for i in range(4)])
    e_idle = e_unload = 0.0
    for k in range(len(t) - 1):
        h, w, code = float(t[k + 1] - t[k]), float(s["pump_speed"][k]), int(s["code"][k])
        a = np.array([0.0 if code >> i & 1 else 1.0 for i in range(4)])
        d = u - a if tv > 0 else np.zeros(4)

        def lag(m):  # the integral of exp(-m tau / T_v) over the step
            return tv / m * -math.expm1(-m * h / tv) if tv > 0 else 0.0

        i1 = a * h + d * lag(1)
        i3 = a ** 3 * h + 3 * a ** 2 * d * lag(1) + 3 * a * d ** 2 * lag(2) + d ** 3 * lag(3)
        wq = w * np.array(q)
        throttling = float(np.sum(wq * unload * wq ** 2 * i3))
        e_unload += throttling
        e_idle += throttling * (1 + coulomb) + float(np.sum(wq * (drag * w + pc) * i1))
        u = a + d * (math.exp(-h / tv) if tv > 0 else 0.0)
    return e_idle, e_unload


def open_centre(s, ctrl, p, with_losses=True):
    """The open-centre baseline's bypass and its pump shaft and wire, added
    to the series of the FMU run that stands in for its metered part
    (`controllers.OpenCentre`): per communication step k,

    - the pump-line pressure's integral I_k over the step: E_pump's
      increment over the metered flow Q_k (exact, Q_k being constant over
      the step), or the samples' trapezoid where Q_k = 0;
    - the bypass pressure: the pump pressure, but never below the margin
      (the bypass valve's spring), p_b = max(I_k / h, margin);
    - E_bypass += (Q_full - Q_k) p_b h: the excess flow unloaded at p_b;
    - the four pumps' friction at 50 Hz and p_b (docs/model.md §9.2), the
      shaft torque's step mean from the pumps' hydraulic and friction
      power, and the motor's loss at it (docs/model.md §9.6, direct on line).

    E_pump stays the FMU's (the metered flow's); E_pump_shaft and E_electric
    include E_bypass, so E_electric = E_pump + E_bypass + E_pump_friction +
    E_motor_loss.  Without the loss models only E_bypass is added.
    """
    t = s["time"]
    h = np.diff(t)
    w = ctrl.pump_speed
    d_total = sum(p[f"pump{i}_displacement"] for i in range(1, 5))
    q_full = d_total * w
    dE = np.diff(s["E_pump"])
    q = s["pump_flow"][1:]  # during step k: read at its end, before the next command
    trap = 0.5 * (s["pump_pressure"][1:] + s["pump_pressure"][:-1]) * h
    integral = np.where(q > 1e-9, dE / np.maximum(q, 1e-9), trap)
    p_b = np.maximum(integral / h, ctrl.margin)
    bypass = (q_full - q) * p_b * h
    s["E_bypass"] = np.concatenate([[0.0], np.cumsum(bypass)])
    s["bypass_pressure"] = np.concatenate([[p_b[0]], p_b])
    if not with_losses:
        s["E_pump_shaft"] = s["E_pump"] + s["E_bypass"]
        s["E_electric"] = s["E_pump_shaft"]
        return
    mu = p["oil_viscosity"]
    friction = losses.gear_friction_torque(p, mu, d_total, p_b, w) * w * h
    torque = (dE + bypass + friction) / (w * h)
    motor = losses.emotor_loss(p, w, torque) * h
    zero = np.zeros_like(s["E_pump"])
    s["E_pump_friction"] = np.concatenate([[0.0], np.cumsum(friction)])
    s["E_idle"] = zero
    s["E_motor_loss"] = np.concatenate([[0.0], np.cumsum(motor)])
    s["E_inverter_loss"] = zero.copy()
    s["E_pump_shaft"] = s["E_pump"] + s["E_bypass"] + s["E_pump_friction"]
    s["E_electric"] = s["E_pump_shaft"] + s["E_motor_loss"]
    s["pump_shaft_torque"] = np.concatenate([[torque[0]], torque])


def reversals(x, deadband):
    """Direction changes of a command, each counted once the command has moved
    back by more than `deadband` from its last extreme."""
    count, direction, extreme = 0, 0, None
    for v in x:
        if not math.isfinite(v):
            continue
        if extreme is None:
            extreme = v
            continue
        if direction >= 0 and v < extreme - deadband:
            count += direction > 0
            direction, extreme = -1, v
        elif direction <= 0 and v > extreme + deadband:
            count += direction < 0
            direction, extreme = 1, v
        elif direction > 0:
            extreme = max(extreme, v)
        elif direction < 0:
            extreme = min(extreme, v)
    return int(count)


def balance_defect(s):
    """Worst defect of E_pump + E_makeup = E_load + E_shaft + losses + E_stored
    - E_stored(0) over the run (docs/model.md §10), relative to max(E_pump,
    1 J) at the same time."""
    supplied = s["E_pump"] + s["E_makeup"]
    spent = s["E_load"] + s["E_shaft"] + sum(s[n] for n in LOSSES) + s["E_stored"] - s["E_stored"][0]
    return float(np.max(np.abs(supplied - spent) / np.maximum(np.abs(s["E_pump"]), 1.0)))


def wire_defect(s):
    """Worst defect of E_electric = E_pump + E_bypass + E_pump_friction + E_idle
    + E_motor_loss + E_inverter_loss, relative to max(E_electric, 1 J)."""
    parts = s["E_pump"] + s["E_bypass"] + sum(s[n] for n in WIRE_LOSSES)
    return float(np.max(np.abs(s["E_electric"] - parts) / np.maximum(np.abs(s["E_electric"]), 1.0)))


def metrics(s, case, ctrl, code0=0):
    t = s["time"]
    h = t[1] - t[0]
    e = s["speed_demand"] - s["motor_speed"]
    m = {
        "strategy": case.strategy,
        "label": ctrl.label,
        "cycle": case.cycle if isinstance(case.cycle, str) else case.cycle.name,
        "speed_scale": case.speed_scale,
        "load_scale": case.load_scale,
        "load_level": case.load_level,
        "tag": case.tag,
        "losses": case.losses,
        "duration": float(t[-1]),
    }
    for name in ENERGIES + ("E_bypass",):
        m[name] = float(s[name][-1])
    m["E_hydraulic"] = m["E_pump"] + m["E_bypass"]  # all the pumps' hydraulic work, the bypassed flow's too
    m["dE_stored"] = float(s["E_stored"][-1] - s["E_stored"][0])
    useful = m["E_load"] + m["E_shaft"]
    m["efficiency"] = useful / m["E_hydraulic"] if m["E_hydraulic"] > 0 else 0.0
    m["wire_efficiency"] = useful / m["E_electric"] if m["E_electric"] > 0 else 0.0
    m["balance_defect"] = balance_defect(s)
    m["wire_defect"] = wire_defect(s)
    m["mean_pump_power"] = m["E_hydraulic"] / m["duration"]
    m["mean_electric_power"] = m["E_electric"] / m["duration"]
    m["speed_rms"] = float(np.sqrt(np.mean(e ** 2)))
    m["speed_max_abs"] = float(np.max(np.abs(e)))
    m["speed_iae"] = float(np.sum(np.abs(e[:-1])) * h)
    for kind in duty_cycle.KINDS:
        sel = s["kind"] == kind
        m[f"speed_rms_{kind}"] = float(np.sqrt(np.mean(e[sel] ** 2))) if np.any(sel) else math.nan
        m[f"speed_max_{kind}"] = float(np.max(np.abs(e[sel]))) if np.any(sel) else math.nan
    for name in ("pump_pressure", "motor_pressure"):
        # the FMU's peak output: the largest value of the continuous solution
        # over the step that ends at t_k, so no peak falls between samples
        peak = s[f"{name}_peak"]
        k = int(np.argmax(peak))
        m[f"peak_{name}"] = float(peak[k])
        m[f"peak_{name}_time"] = float(t[k])  # the end of the step holding the peak
        m[f"peak_{name}_kind"] = str(s["kind"][max(k - 1, 0)])
        m[f"sampled_peak_{name}"] = float(np.max(s[name]))
    codes = np.concatenate([[code0], s["code"]])
    m["initial_code"] = int(code0)
    flips = codes[:-1] ^ codes[1:]
    m["valve_toggles_each"] = [int(np.count_nonzero(flips >> i & 1)) for i in range(4)]
    m["valve_toggles"] = sum(m["valve_toggles_each"])
    m["code_changes"] = int(np.count_nonzero(np.diff(codes)))
    name = ctrl.continuous_name
    m["command_reversals"] = reversals(s["command"], REVERSAL_DEADBAND[name]) if name else 0
    m["command_name"] = name
    return m


def as_dict(case):
    return asdict(case)
