"""The coupled drive: the digital transmission on the drivetrain's shaft,
run by the project's own master (cosim.master).

    python -m cosim.drive [--out DIR] [--step H] [--no-convergence] [--quick]

writes to DIR (default out/drivetrain):
- drive.csv, drive.png: the closed-loop drive of fmu/DriveSystem.ssp
  (controller, transmission, drivetrain, as ssp/SystemStructure.ssd
  connects them), Gauss-Seidel with input extrapolation at step H (1 ms):
  speed, torques, pressures and energies over its six phases;
- coupling.md, coupling.png: the open-loop coupled scenario of
  tests/coupled_scenarios.json against its monolithic reference
  (tests/reference/coupled_open_loop.csv, one ODE at tight tolerance), for
  communication steps from 1e-4 to 2e-2 s, Jacobi and Gauss-Seidel, with
  and without input extrapolation: the error table and plot, the stable
  range, the observed order, and the CPU cost per simulated second (the
  FMUs' share and the master's); then every coupled scenario against its
  own reference, co-simulated and coupled in Model Exchange
  (cosim.me_master, one ODE of both FMUs' states).

`cargo xtask drivetrain` builds the FMUs and runs this.
"""

import argparse
import functools
import json
import math
import pathlib
import platform
import time
import types
import xml.etree.ElementTree as ET

import numpy as np

from .master import System, simulate
from .me_master import simulate_me
from .metric import span

ROOT = pathlib.Path(__file__).resolve().parents[1]
FMUS = ROOT / "fmu"
SSD = ROOT / "ssp" / "SystemStructure.ssd"
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}

# The drivetrain's inputs that the open-loop scenario sets (the rest of its
# inputs are the transmission's).
DRIVETRAIN_INPUTS = ("road_grade", "brake_command")
# Compared with the monolithic reference: the coupled quantities.
COMPARED = {"t": ["motor_speed", "pump_pressure", "motor_pressure", "E_shaft"],
            "d": ["torque_on_motor", "vehicle_speed", "E_in"]}
VARIANTS = [("jacobi", False), ("jacobi", True), ("gauss-seidel", False), ("gauss-seidel", True)]
STEPS = [1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2]


def closed_loop():
    """The system of ssp/SystemStructure.ssd: its components, connections
    and the parameter bindings, read from the SSD itself."""
    root = ET.parse(SSD).getroot()
    fmus, params = {}, {}
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        name = comp.get("name")
        fmus[name] = FMUS / pathlib.Path(comp.get("source")).name
        for p in comp.iterfind(".//ssv:Parameter", NS):
            real, boolean = p.find("ssv:Real", NS), p.find("ssv:Boolean", NS)
            if real is not None:
                params.setdefault(name, {})[p.get("name")] = float(real.get("value"))
            elif boolean is not None:
                params.setdefault(name, {})[p.get("name")] = boolean.get("value") in ("true", "1")
    conns = [(f"{c.get('startElement')}.{c.get('startConnector')}", f"{c.get('endElement')}.{c.get('endConnector')}")
             for c in root.iterfind("ssd:System/ssd:Connections/ssd:Connection", NS)]
    stop = float(root.find("ssd:DefaultExperiment", NS).get("stopTime"))
    return System(fmus, conns, params), stop


def fmpy_parameter_set():
    """The SSD's parameter bindings in the form fmpy's simulate_ssp takes as
    its parameter_set (it does not apply the SSD's own bindings)."""
    system, _ = closed_loop()
    return types.SimpleNamespace(parameters=[
        types.SimpleNamespace(name=f"{comp}.{name}", value=value)
        for comp, values in system.parameters.items() for name, value in values.items()])


OPEN_LOOP = "coupled_open_loop"
# The drivetrain's parameters (docs/Drivetrain.md), which a coupled
# scenario's "parameters" may name beside the transmission's.
DRIVETRAIN_PARAMETERS = ("shaft_stiffness", "shaft_damping", "gear_ratio", "gear_efficiency", "wheel_radius",
                         "vehicle_mass", "wheel_inertia", "rolling_resistance", "brake_torque_max",
                         "initial_vehicle_speed")
TRANSMISSIONS = {"DigitalHydrostaticTransmission": "DigitalHydrostaticTransmission.fmu",
                 "HydrostaticTransmission": "HydrostaticTransmission.fmu"}


def coupled_scenarios():
    return json.loads((ROOT / "tests" / "coupled_scenarios.json").read_text())["scenarios"]


def open_loop(name=OPEN_LOOP):
    """The transmission and the drivetrain of the scenario `name` of
    tests/coupled_scenarios.json (the digital transmission unless its
    "transmission" names the other), their inputs scheduled:
    (system, schedule, t_stop)."""
    found = [s for s in coupled_scenarios() if s["name"] == name]
    if not found:
        raise ValueError(f"no coupled scenario {name!r} (known: {', '.join(s['name'] for s in coupled_scenarios())})")
    sc = found[0]
    fmu = TRANSMISSIONS[sc.get("transmission", "DigitalHydrostaticTransmission")]
    system = System({"t": FMUS / fmu, "d": FMUS / "Drivetrain.fmu"},
                    [("t.motor_speed", "d.motor_speed"), ("d.torque_on_motor", "t.external_torque")],
                    {"t": {k: v for k, v in sc["parameters"].items() if k not in DRIVETRAIN_PARAMETERS},
                     "d": {k: v for k, v in sc["parameters"].items() if k in DRIVETRAIN_PARAMETERS}})
    sched = {"t": [], "d": []}
    for t, values in [(0.0, sc["inputs"])] + [(c["t"], c["inputs"]) for c in sc["changes"]]:
        for side, keep in (("d", True), ("t", False)):
            part = {k: v for k, v in values.items() if (k in DRIVETRAIN_INPUTS) == keep}
            if part:
                sched[side].append((t, part))
    return system, sched, sc["t_stop"]


def reference(name=OPEN_LOOP):
    path = ROOT / "tests" / "reference" / f"{name}.csv"
    data = np.genfromtxt(path, delimiter=",", names=True, deletechars="")
    return {n: data[n] for n in data.dtype.names}


def errors(res, ref, step):
    """The largest deviation of each compared output from the reference,
    as a fraction of its range over the run (cosim.metric), at the
    communication points both have (the reference's grid is 1 ms)."""
    out = {}
    for inst, names in COMPARED.items():
        for n in names:
            col = n if inst == "t" else f"drivetrain.{n}"
            x, r = res[f"{inst}.{n}"], ref[col]
            # the grids are aligned by striding, so one must be a whole multiple of the other
            ratio = step / 1e-3 if step >= 1e-3 else 1e-3 / step
            if abs(ratio - round(ratio)) > 1e-9 * ratio:
                raise ValueError(f"a step of {step:g} s is neither a multiple nor a divisor of the reference's 1 ms")
            if step >= 1e-3:
                r = r[::int(round(ratio))]
            else:
                x = x[::int(round(ratio))]
            m = min(len(x), len(r))
            out[n] = float(np.max(np.abs(x[:m] - r[:m]))) / span(ref, col)
    return out


def run_open_loop(step, method, extrapolate, tolerance=None, name=OPEN_LOOP):
    system, sched, t_stop = open_loop(name)
    res = simulate(system, t_stop, step, method=method, extrapolate=extrapolate, order=["t", "d"],
                   schedule=sched, record=COMPARED, tolerance=tolerance)
    return res, t_stop


def _worst(row, res, ref, step):
    """`row` with the worst output ("which") and its error ("worst") of a
    run that did not fail."""
    if res.failed is None:
        e = errors(res.values, ref, step)
        row["which"] = max(e, key=e.get)
        row["worst"] = e[row["which"]]
    return row


def run_model_exchange(name=OPEN_LOOP, rtol=1e-10):
    """The coupled scenario `name` with both FMUs in Model Exchange,
    integrated as one ODE by cosim.me_master at relative tolerance rtol,
    recorded on the reference's 1 ms grid."""
    system, sched, t_stop = open_loop(name)
    return simulate_me(system, t_stop, 1e-3, schedule=sched, record=COMPARED, rtol=rtol)


# The relative tolerances of the Model Exchange coupling's table: an
# importer's default, and tighter.
ME_RTOLS = (1e-6, 1e-8, 1e-10)


def model_exchange(rtols=ME_RTOLS):
    """Every coupled scenario in Model Exchange at each rtol, against its
    monolithic reference: [{"name", "rtol", "failed", "worst", "which",
    "steps", "events", "fmu_s", "master_s", "t_stop"}]."""
    rows = []
    for sc in coupled_scenarios():
        ref = reference(sc["name"])
        for rtol in rtols:
            res = run_model_exchange(sc["name"], rtol)
            row = {"name": sc["name"], "rtol": rtol, "failed": res.failed, "steps": res.steps,
                   "events": res.events, "fmu_s": res.fmu_seconds, "master_s": res.master_seconds,
                   "t_stop": sc["t_stop"]}
            rows.append(_worst(row, res, ref, 1e-3))
            print(f"  {sc['name']}, Model Exchange, rtol {rtol:g}: "
                  + (f"worst {row['worst']:.2e} ({row['which']}), {res.steps} steps, {res.events} events"
                     if res.failed is None else f"failed ({res.failed[:80]})"), flush=True)
    return rows


def convergence(steps, variants, tolerance=1e-8):
    ref = reference()
    rows = []
    for step in steps:
        for method, ex in variants:
            res, t_stop = run_open_loop(step, method, ex, tolerance)
            row = {"step": step, "method": method, "extrapolate": ex, "failed": res.failed,
                   "fmu_s": res.fmu_seconds / t_stop, "master_s": res.master_seconds / t_stop}
            if res.failed is None:
                row["errors"] = errors(res.values, ref, step)
                row["worst"] = max(row["errors"].values())
            rows.append(row)
            print(f"  h = {step:g} s, {method}{' + extrapolation' if ex else ''}: "
                  + (f"worst {row['worst']:.2e}" if res.failed is None else f"failed ({res.failed[:80]})"),
                  flush=True)
    return rows


def other_scenarios(steps, variants, tolerance=1e-8):
    """The coupled scenarios other than the open-loop drive (the motor's
    stiction under a load with every loss model on, the traditional
    transmission), each against its own monolithic reference:
    [{"name", "step", "method", "extrapolate", "failed", "worst", "which"}]."""
    rows = []
    for sc in coupled_scenarios():
        if sc["name"] == OPEN_LOOP:
            continue
        ref = reference(sc["name"])
        for step in steps:
            for method, ex in variants:
                res, _ = run_open_loop(step, method, ex, tolerance, sc["name"])
                row = _worst({"name": sc["name"], "step": step, "method": method, "extrapolate": ex,
                              "failed": res.failed}, res, ref, step)
                rows.append(row)
                print(f"  {sc['name']}, h = {step:g} s, {label(method, ex)}: "
                      + (f"worst {row['worst']:.2e} ({row['which']})" if res.failed is None
                         else f"failed ({res.failed[:80]})"), flush=True)
    return rows


# The transmission's motor_inertia at which the stable step is bisected, as
# fractions of its default (the paper's motor and load; coupled, a user sets
# the motor's own, smaller).
INERTIA_FRACTIONS = (1.0, 0.25)


@functools.lru_cache(maxsize=None)
def _start_values(fmu):
    from fmpy import read_model_description
    md = read_model_description(str(FMUS / fmu))
    return {v.name: v.start for v in md.modelVariables if v.start is not None}


def default_of(fmu, name):
    return float(_start_values(fmu)[name])


def default_motor_inertia():
    return default_of("DigitalHydrostaticTransmission.fmu", "motor_inertia")


def load_inertia(drivetrain=None):
    """The vehicle's inertia seen at the motor, J' = (J_w + m r^2) / i^2,
    from the Drivetrain FMU's defaults and the parameters `drivetrain`
    overrides (0.36 kg.m2 with the defaults)."""
    p = {n: default_of("Drivetrain.fmu", n) for n in ("wheel_inertia", "vehicle_mass", "wheel_radius", "gear_ratio")}
    p.update({n: float(v) for n, v in (drivetrain or {}).items() if n in p})
    return (p["wheel_inertia"] + p["vehicle_mass"] * p["wheel_radius"] ** 2) / p["gear_ratio"] ** 2


def recommended_step(inertia, damping=None, stiffness=None, load=None):
    """The largest communication step the README recommends for a motor
    inertia I on the drivetrain's shaft of damping c and stiffness k (the
    Drivetrain FMU's defaults unless given) that drives a vehicle of
    inertia J' at the motor (`load_inertia()` unless given):
    min(I_e / (2 c), 0.5 sqrt(I_e / k)) with the two inertias' reduced
    inertia I_e = I J' / (I + J'), whose mode on the shaft is the fastest:
    half a damper's time constant and half the inverse of the spring's
    frequency. Every master variant runs at it at the default inertia (the
    bisected limits lie above it) and at a quarter of it, and Gauss-Seidel
    with extrapolation at a sixteenth, and with a vehicle as light as the
    motor (tests/python/test_coupling.py)."""
    c = default_of("Drivetrain.fmu", "shaft_damping") if damping is None else damping
    k = default_of("Drivetrain.fmu", "shaft_stiffness") if stiffness is None else stiffness
    j = load_inertia() if load is None else load
    i_e = inertia * j / (inertia + j)
    return min(i_e / (2 * c) if c > 0 else math.inf, 0.5 * math.sqrt(i_e / k))


def runs_to_the_end(step, method, ex, inertia, tolerance=1e-8):
    system, sched, t_stop = open_loop()
    system.parameters["t"]["motor_inertia"] = inertia
    res = simulate(system, t_stop, step, method=method, extrapolate=ex, order=["t", "d"],
                   schedule=sched, record={"t": ["motor_speed"]}, tolerance=tolerance)
    return res.failed is None


def stability_limits(variants, rows, rel=0.02):
    """The largest communication step at which each variant runs the
    open-loop drive to its end (a coupling that blows up ends in
    fmi2Discard), bisected to `rel` between the steps of the grid, at the
    default motor inertia and at fractions of it. Bisection presumes one
    limit: every step below it runs (the grid shows no failure below a
    step that ran). Returns {(method, ex): [(fraction, lo, hi)]}."""
    i0 = default_motor_inertia()
    out = {}
    for method, ex in variants:
        mine = [r for r in rows if r["method"] == method and r["extrapolate"] == ex]
        ok = [r["step"] for r in mine if r["failed"] is None]
        bad = [r["step"] for r in mine if r["failed"]]
        lo0 = max(ok) if ok else None
        hi0 = min((b for b in bad if lo0 is None or b > lo0), default=None)
        out[(method, ex)] = []
        for f in INERTIA_FRACTIONS:
            if lo0 is None or hi0 is None:
                break
            # A smaller inertia: the limit falls; start from a bracket that holds it.
            lo, hi = (lo0, hi0) if f == 1.0 else (lo0 * f / 2, hi0)
            while not runs_to_the_end(lo, method, ex, i0 * f):
                lo, hi = lo / 2, lo
            while hi / lo > 1 + rel:
                mid = math.sqrt(lo * hi)
                lo, hi = (mid, hi) if runs_to_the_end(mid, method, ex, i0 * f) else (lo, mid)
            out[(method, ex)].append((f, lo, hi))
            print(f"  {label(method, ex)}, motor_inertia x {f:g}: stable up to {lo * 1e3:.3g} ms, "
                  f"not at {hi * 1e3:.3g} ms", flush=True)
    return out


def observed_order(rows, method, ex):
    """The slope of log(worst error) against log(step) over the steps where
    the variant is stable and its error above 1e-6 of range, clear of the
    floor that the FMUs' own tolerance (1e-8) and the reference's set."""
    pts = [(r["step"], r["worst"]) for r in rows
           if r["method"] == method and r["extrapolate"] == ex and r["failed"] is None and r["worst"] > 1e-6]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def label(method, ex):
    return ("Jacobi" if method == "jacobi" else "Gauss-Seidel") + (" + extrapolation" if ex else "")


def write_convergence(rows, out, tolerance, limits=None, others=None, me=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = sorted({r["step"] for r in rows})
    lines = ["# Co-simulation against the monolithic reference", "",
             f"The open-loop coupled drive (tests/coupled_scenarios.json, 10 s: drive off, climb, overrun "
             f"downhill, stop, restart) co-simulated by cosim.master (FMU tolerance {tolerance:g}), against "
             f"tests/reference/coupled_open_loop.csv (the transmission and the drivetrain as one ODE, "
             f"Radau at rtol 1e-10). Error: the largest deviation over the run of motor speed, the line "
             f"pressures, the shaft torque, the vehicle speed and the energies through the shaft (E_shaft, "
             f"E_in), as a fraction of each one's range; the worst of them is tabled (here always "
             f"{' or '.join(sorted({max(r['errors'], key=r['errors'].get) for r in rows if r['failed'] is None}))}"
             f"). The observed order is the least-squares slope of log(error) against "
             f"log(step) over the stable steps whose error is above 1e-6 of range, clear of the floor "
             f"that the FMUs' tolerance and the reference's set. \"failed\": the run ended in fmi2Discard "
             f"(a coupling that blows up, which the FMUs refuse with the state kept).", "",
             f"Machine: {platform.processor() or platform.machine()}, {platform.system()}, "
             f"Python {platform.python_version()}; written by `cargo xtask drivetrain` "
             f"(out/drivetrain/coupling.md; docs/coupling.md is its copy) on {time.strftime('%Y-%m-%d')}.", "",
             "| step (s) | " + " | ".join(label(m, e) for m, e in VARIANTS) + " |",
             "| --- | " + " | ".join("---" for _ in VARIANTS) + " |"]
    for s in steps:
        cells = []
        for m, e in VARIANTS:
            r = next(r for r in rows if r["step"] == s and r["method"] == m and r["extrapolate"] == e)
            cells.append("failed" if r["failed"] else f"{r['worst']:.1e}")
        lines.append(f"| {s:g} | " + " | ".join(cells) + " |")
    lines += ["", "| variant | stable at every step of the grid up to (s) | observed order | CPU per simulated s at 1 ms: FMUs | master |",
              "| --- | --- | --- | --- | --- |"]
    for m, e in VARIANTS:
        ok = [r["step"] for r in rows if r["method"] == m and r["extrapolate"] == e and r["failed"] is None]
        largest = max(ok) if ok else float("nan")
        unstable = [r["step"] for r in rows if r["method"] == m and r["extrapolate"] == e and r["failed"]]
        stable_up = max((s for s in ok if not any(u < s for u in unstable)), default=float("nan"))
        order = observed_order(rows, m, e)
        at1 = next((r for r in rows if r["step"] == 1e-3 and r["method"] == m and r["extrapolate"] == e), None)
        cpu = (f"{at1['fmu_s'] * 1e3:.0f} ms | {at1['master_s'] * 1e3:.0f} ms" if at1 else "- | -")
        lines.append(f"| {label(m, e)} | {stable_up:g} (runs at {largest:g}) | "
                     f"{'-' if order is None else f'{order:.2f}'} | {cpu} |")
    lines += ["", "The FMUs' share is the CPU time inside their functions (doStep, get, set, the derivatives); "
              "the master's is the rest of the run (Python: the exchange, the bookkeeping)."]
    if limits:
        fr = INERTIA_FRACTIONS
        lines += ["", "The stable limits lie between the grid's steps. Bisected (to 2 %, each step run "
                  "over the whole drive), with the transmission's `motor_inertia` at its default I_0 "
                  "and at fractions of it, the largest step that runs to the end:", "",
                  "| variant | " + " | ".join(f"I_0 x {f:g}" for f in fr) + " |",
                  "| --- | " + " | ".join("---" for _ in fr) + " |"]
        for m, e in VARIANTS:
            cells = [f"{lo * 1e3:.3g} ms" for _, lo, _ in limits.get((m, e), [])]
            cells += ["-"] * (len(fr) - len(cells))
            lines.append(f"| {label(m, e)} | " + " | ".join(cells) + " |")
        ratios = [v[0][1] / v[1][1] for v in limits.values() if len(v) > 1 and fr[:2] == (1.0, 0.25)]
        if ratios:
            lines += ["", f"A quarter of the inertia cuts the stable step by {min(ratios):.1f} to "
                      f"{max(ratios):.1f}, not by the 2 that sqrt(k / I) alone would give: the shaft damper's "
                      "rate c / I, which goes with 1 / I, is as large as the spring's frequency sqrt(k / I) "
                      "(README, \"Coupling to a drivetrain\", gives a step that holds for both)."]
    if others:
        names = list(dict.fromkeys(r["name"] for r in others))
        steps_o = sorted({r["step"] for r in others}, reverse=True)
        about = {s["name"]: s["description"] for s in coupled_scenarios()}
        lines += ["", "## The other coupled scenarios", "",
                  "Each against its own monolithic reference (tests/reference/<name>.csv, made as the one "
                  "above), the same error measure (the worst output in brackets):", ""]
        lines += [f"- `{n}`: {about[n]}" for n in names]
        lines += ["", "| scenario | step (s) | " + " | ".join(label(m, e) for m, e in VARIANTS) + " |",
                  "| --- | --- | " + " | ".join("---" for _ in VARIANTS) + " |"]
        for n in names:
            for st in steps_o:
                cells = []
                for m, e in VARIANTS:
                    r = next((r for r in others if r["name"] == n and r["step"] == st and r["method"] == m
                              and r["extrapolate"] == e), None)
                    cells.append("-" if r is None else "failed" if r["failed"]
                                 else f"{r['worst']:.1e} ({r['which']})")
                lines.append(f"| {n} | {st:g} | " + " | ".join(cells) + " |")
        lines += ["", "Their largest errors come in the few milliseconds after a step of the inputs or a "
                  "break-away, where the coupled torque changes fastest (the motor line's collapse when the "
                  "pumps stop, the restart on a grade)."]
    if me:
        lines += ["", "## Coupled in Model Exchange", "",
                  "The same scenarios with both FMUs in Model Exchange, as a modelling tool runs imported "
                  "FMUs: `cosim.me_master` integrates their states as one ODE (scipy's Radau, each state's "
                  "absolute tolerance rtol times its nominal), passes motor_speed and the shaft torque at "
                  "every evaluation of the right-hand side, locates the event indicators' sign changes on "
                  "the step's dense output to 1e-12 of the time, and iterates both FMUs' events together. There is "
                  "no communication step, so what is left is the integrator's error. The same error "
                  "measure as above, on the reference's 1 ms grid (the worst output in brackets); CPU per "
                  "simulated second:", "",
                  "| scenario | rtol | worst error | integrator steps | events | CPU per simulated s: FMUs | master |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in me:
            err = "failed" if r["failed"] else f"{r['worst']:.1e} ({r['which']})"
            lines.append(f"| {r['name']} | {r['rtol']:g} | {err} | {r['steps']} | {r['events']} | "
                         f"{r['fmu_s'] / r['t_stop'] * 1e3:.0f} ms | {r['master_s'] / r['t_stop'] * 1e3:.0f} ms |")
        tight = [r for r in me if r["rtol"] == min(ME_RTOLS) and not r["failed"]]
        if len(tight) == len(coupled_scenarios()) and {r["rtol"] for r in me} >= set(ME_RTOLS):
            lines += ["", f"At rtol {min(ME_RTOLS):g}, the references' own tolerance, every scenario agrees "
                      f"with its reference to {max(r['worst'] for r in tight):.1e} of range or better. At looser "
                      "tolerances "
                      "`coupled_loaded_losses` is the one far off: twice its motor stands or creeps (at some "
                      "1e-8 rad/s after the brake at 5.5 s) with both lines within a micropascal of tank "
                      "pressure, far below the absolute tolerances (0.1 Pa and 1e-6 rad/s at rtol 1e-8, a "
                      "hundred times more at 1e-6), so the integrator's noise decides the instant it breaks "
                      "away backwards at 5.18 s (at rtol 1e-6) and where it sticks on the restart at 6.5 s "
                      "(at 1e-6 and 1e-8)."]
    lines += ["", "![The worst error against the communication step](coupling.png)"]
    (out / "coupling.md").write_text("\n".join(lines) + "\n")

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for m, e in VARIANTS:
        pts = [(r["step"], r["worst"]) for r in rows
               if r["method"] == m and r["extrapolate"] == e and r["failed"] is None]
        if pts:
            ax.loglog(*zip(*pts), marker="o", label=label(m, e))
    xs = np.array([1e-4, 2e-2])
    for p, ls in ((1, ":"), (2, "--")):
        ax.loglog(xs, 3e-3 * (xs / 1e-3) ** p, color="grey", ls=ls, lw=0.8, label=f"order {p}")
    ax.set_xlabel("communication step (s)")
    ax.set_ylabel("worst error (fraction of range)")
    ax.set_title("Coupled drive: co-simulation against the monolithic reference")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "coupling.png", dpi=120)
    plt.close(fig)


RECORD = {
    "controller": ["speed_setpoint", "pump_code", "brake_command", "road_grade", "drive_phase"],
    "transmission": ["motor_speed", "pump_pressure", "motor_pressure", "pump_pressure_peak", "motor_torque",
                     "external_torque", "E_pump", "E_relief", "E_valve", "E_leakage", "E_makeup", "E_shaft"],
    "drivetrain": ["vehicle_speed", "torque_on_motor", "distance", "E_in", "E_damper", "E_gear", "E_rolling",
                   "E_brake", "E_grade", "E_stored"],
}


def run_drive(step=1e-3, method="gauss-seidel", extrapolate=True):
    system, stop = closed_loop()
    # The controller first, then the transmission, then the drivetrain:
    # each takes what the one before it computed over the step.
    return simulate(system, stop, step, method=method, extrapolate=extrapolate,
                    order=["controller", "transmission", "drivetrain"], record=RECORD), stop


def write_drive(res, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ["time"] + [f"{i}.{v}" for i, vs in RECORD.items() for v in vs]
    np.savetxt(out / "drive.csv", np.column_stack([res[k] for k in keys]), delimiter=",",
               header=",".join(keys), comments="", fmt="%.10g")
    t = res["time"]
    fig, axs = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    axs[0].plot(t, res["drivetrain.vehicle_speed"] * 3.6, label="vehicle speed")
    axs[0].plot(t, res["controller.speed_setpoint"] * 3.6, "--", label="demand")
    ax2 = axs[0].twinx()
    ax2.plot(t, res["controller.road_grade"] * 100, color="grey", lw=0.8, label="grade")
    ax2.set_ylabel("grade (%)")
    axs[0].set_ylabel("km/h")
    axs[0].legend(loc="upper left", fontsize=8)
    axs[1].plot(t, res["transmission.motor_torque"], label="motor's hydraulic torque q_s p_s")
    axs[1].plot(t, res["drivetrain.torque_on_motor"], label="torque_on_motor (-T_s)")
    axs[1].plot(t, res["controller.brake_command"] * 100, label="brake command (%)")
    axs[1].set_ylabel("N.m")
    axs[1].legend(fontsize=8)
    axs[2].plot(t, res["transmission.pump_pressure"] * 1e-5, label="pump line")
    axs[2].plot(t, res["transmission.motor_pressure"] * 1e-5, label="motor line")
    axs[2].plot(t, res["transmission.pump_pressure_peak"] * 1e-5, lw=0.6, label="pump line, peak per step")
    axs[2].set_ylabel("bar")
    axs[2].legend(fontsize=8)
    for k, lab in [("transmission.E_pump", "pump (hydraulic)"), ("transmission.E_relief", "relief"),
                   ("transmission.E_shaft", "into the drivetrain"), ("drivetrain.E_brake", "brake"),
                   ("drivetrain.E_grade", "grade (potential)"), ("drivetrain.E_rolling", "rolling")]:
        axs[3].plot(t, res[k] * 1e-3, label=lab)
    axs[3].set_ylabel("kJ")
    axs[3].set_xlabel("time (s)")
    axs[3].legend(fontsize=8)
    fig.suptitle("Digital transmission driving a 2.5 t vehicle: drive off, climb, overrun, stop, hold, restart")
    fig.tight_layout()
    fig.savefig(out / "drive.png", dpi=110)
    plt.close(fig)


def summary(res):
    """A few numbers of the drive, for the README's account of overrunning."""
    t = res["time"]
    down = (t > 22.0) & (t < 28.0)
    v = res["drivetrain.vehicle_speed"]
    return {
        "downhill speed (m/s)": float(np.mean(v[down])),
        "downhill demand (m/s)": float(np.mean(res["controller.speed_setpoint"][down])),
        "downhill pump code": float(np.mean(res["controller.pump_code"][down])),
        "downhill motor line (bar)": float(np.mean(res["transmission.motor_pressure"][down]) * 1e-5),
        "downhill motor torque q_s p_s (N.m)": float(np.mean(res["transmission.motor_torque"][down])),
        "downhill brake command": float(np.mean(res["controller.brake_command"][down])),
        "brake energy (kJ)": float(res["drivetrain.E_brake"][-1] * 1e-3),
        "grade energy (kJ)": float(res["drivetrain.E_grade"][-1] * 1e-3),
        "pump energy (kJ)": float(res["transmission.E_pump"][-1] * 1e-3),
        "stopped at (s)": float(t[np.argmax((t > 28.0) & (np.abs(v) < 1e-9))]),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "out" / "drivetrain"))
    ap.add_argument("--step", type=float, default=1e-3)
    ap.add_argument("--no-convergence", action="store_true")
    ap.add_argument("--quick", action="store_true", help="convergence at three steps only")
    a = ap.parse_args(argv)
    # The convergence grid's range: below it the 42 s drive takes hours and
    # gigabytes; above it the coupling is unstable long before.
    if not 1e-4 <= a.step <= 0.1:
        ap.error(f"--step must be between 1e-4 and 0.1 s (1e-3 recommended; the coupling is stable up to "
                 f"about 2 ms), not {a.step:g}")
    out = pathlib.Path(a.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        ap.error(f"cannot write to --out {out}: {e}")
    print(f"closed-loop drive, Gauss-Seidel with input extrapolation, h = {a.step:g} s", flush=True)
    res, stop = run_drive(a.step)
    if res.failed:
        raise SystemExit(f"the drive failed: {res.failed}")
    write_drive(res, out)
    s = summary(res)
    s["CPU per simulated s, FMUs (ms)"] = res.fmu_seconds / stop * 1e3
    s["CPU per simulated s, master (ms)"] = res.master_seconds / stop * 1e3
    (out / "drive.json").write_text(json.dumps(s, indent=1) + "\n")
    for k, v in s.items():
        print(f"  {k}: {v:.4g}")
    if not a.no_convergence:
        steps = [5e-4, 1e-3, 2e-3] if a.quick else STEPS
        tol = 1e-8
        print("convergence against the monolithic reference:", flush=True)
        rows = convergence(steps, VARIANTS, tol)
        (out / "convergence.json").write_text(json.dumps(rows, indent=1) + "\n")
        limits = None
        if not a.quick:
            print("the largest stable step, bisected:", flush=True)
            limits = stability_limits(VARIANTS, rows)
            (out / "stability.json").write_text(json.dumps(
                [{"method": m, "extrapolate": e, "inertia_fraction": f, "stable": lo, "unstable": hi}
                 for (m, e), v in limits.items() for f, lo, hi in v], indent=1) + "\n")
        print("the other coupled scenarios:", flush=True)
        others = other_scenarios([1e-3, 5e-4], VARIANTS, tol)
        (out / "others.json").write_text(json.dumps(others, indent=1) + "\n")
        print("coupled in Model Exchange:", flush=True)
        me = model_exchange([1e-8] if a.quick else ME_RTOLS)
        (out / "model_exchange.json").write_text(json.dumps(me, indent=1) + "\n")
        write_convergence(rows, out, tol, limits, others, me)
    print(f"wrote {out}/drive.csv, drive.png" + ("" if a.no_convergence else ", coupling.md, coupling.png"))


if __name__ == "__main__":
    main()
