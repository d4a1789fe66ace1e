"""The project's own co-simulation master: FMI 2.0 Co-Simulation FMUs
(fmpy's `FMU2Slave`) connected output to input, stepped at a fixed
communication step, Jacobi or Gauss-Seidel, with optional input
extrapolation from the FMUs' output derivatives.

- Jacobi: at each communication point every input takes its source's
  output there, then every FMU steps. With `extrapolate`, a Real input also
  takes the source's output derivative there (fmi2GetRealOutputDerivatives
  into fmi2SetRealInputDerivatives), so that the FMU sees it linear over
  the step.
- Gauss-Seidel: the FMUs step in `order`; an input whose source has
  already stepped takes its output at the end of the step. With
  `extrapolate` such an input is interpolated over the step instead (its
  value at the start, and the slope to the end), and one whose source has
  not stepped yet is extrapolated as in Jacobi.

An input gets a derivative only where its FMU declares canInterpolateInputs
and its source maxOutputDerivativeOrder >= 1; Boolean and Integer values
are held. The outputs are recorded at every communication point, after its
inputs are set from the outputs there. They are passed in the order of the
FMUs' declared dependencies (ModelStructure): an output with direct
feedthrough is read once the inputs it depends on are set, as OMSimulator
does (fmpy's simulate_ssp passes it as it was before them). Connections in
which an output depends directly on an input it feeds (an algebraic loop)
are refused.

    from cosim.master import System, simulate
    drive = System({"t": "fmu/DigitalHydrostaticTransmission.fmu", "d": "fmu/Drivetrain.fmu"},
                   [("t.motor_speed", "d.motor_speed"), ("d.torque_on_motor", "t.external_torque")])
    res = simulate(drive, t_stop=10.0, step=1e-3, method="gauss-seidel", order=["t", "d"],
                   record={"d": ["vehicle_speed"]})
    res["d.vehicle_speed"], res.fmu_seconds, res.master_seconds

`Result.fmu_seconds` is the CPU time spent inside the FMUs' functions,
`master_seconds` the rest of the run (the master's own work).
"""

import math
import numbers
import time as _time
from dataclasses import dataclass

import numpy as np
from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

from .driver import Instance, model_description


class MasterError(RuntimeError):
    pass


class System:
    """FMUs by instance name, connections ("src.output", "dst.input"), and
    values set during initialisation: {instance: {name: value}}."""

    def __init__(self, fmus, connections, parameters=None):
        self.fmus = dict(fmus)
        self.connections = list(connections)
        self.parameters = {k: dict(v) for k, v in (parameters or {}).items()}


@dataclass
class Result:
    values: dict
    fmu_seconds: float
    master_seconds: float
    steps: int
    failed: str = None

    def __getitem__(self, key):
        return self.values[key]


class _Clock:
    """CPU time inside FMU calls."""

    def __init__(self):
        self.fmu = 0.0

    def call(self, fn, *args):
        c0 = _time.process_time()
        try:
            return fn(*args)
        finally:
            self.fmu += _time.process_time() - c0


class _Group:
    """Values of one type of one FMU, read or written in one call."""

    TYPES = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}

    def __init__(self, clock, fmu, vtype, vrs):
        self.clock, self.fmu, self.vtype, self.n = clock, fmu, vtype, len(vrs)
        self.vr = (fmi2ValueReference * self.n)(*vrs)
        self.buf = (self.TYPES[vtype] * self.n)()
        self.order = (fmi2Integer * self.n)(*([1] * self.n))
        self.dbuf = (fmi2Real * self.n)()

    def get(self):
        self.clock.call(getattr(self.fmu, f"fmi2Get{self.vtype}"), self.fmu.component, self.vr, self.n, self.buf)
        return list(self.buf)

    def set(self, values):
        for i, v in enumerate(values):
            self.buf[i] = v
        self.clock.call(getattr(self.fmu, f"fmi2Set{self.vtype}"), self.fmu.component, self.vr, self.n, self.buf)

    def get_derivatives(self):
        self.clock.call(self.fmu.fmi2GetRealOutputDerivatives, self.fmu.component, self.vr, self.n,
                        self.order, self.dbuf)
        return list(self.dbuf)

    def set_derivatives(self, values):
        for i, v in enumerate(values):
            self.dbuf[i] = v
        self.clock.call(self.fmu.fmi2SetRealInputDerivatives, self.fmu.component, self.vr, self.n,
                        self.order, self.dbuf)


@dataclass
class _Link:
    src: str
    dst: str
    vtype: str
    src_vr: int
    dst_vr: int
    # Slope-capable: a Real whose source has output derivatives and whose
    # sink takes input derivatives.
    slope: bool
    src_name: str
    dst_name: str
    # The names of the source FMU's inputs its output depends on directly
    # (None: all of them).
    depends_on: object
    src_index: int = 0
    # The rank in which the exchange passes it: after every link into an
    # input its output depends on.
    level: int = 0


def _feedthrough(inst, output):
    """The names of the inputs `output` depends on directly, from the
    FMU's ModelStructure; None where it does not say (all of them)."""
    for u in inst.md.outputs:
        if u.variable.name == output:
            if u.dependencies is None:
                return None
            return {v.name for v in u.dependencies if v.causality == "input"}
    return None


def _levels(links):
    """Each link's level: 0 for an output that depends on no connected
    input, else one more than the links into the inputs it depends on. A
    cycle is an algebraic loop, which this master does not solve."""
    into = {}
    for j, ln in enumerate(links):
        into.setdefault(ln.dst, []).append(j)
    state = [0] * len(links)  # 0 new, 1 being ranked, 2 ranked

    def rank(j, path):
        if state[j] == 2:
            return links[j].level
        if state[j] == 1:
            loop = " -> ".join(f"{links[k].src}.{links[k].src_name}" for k in path[path.index(j):])
            raise MasterError(f"the connections form an algebraic loop ({loop}): "
                              "an output depends directly on an input it feeds")
        state[j] = 1
        ln = links[j]
        before = [k for k in into.get(ln.src, [])
                  if ln.depends_on is None or links[k].dst_name in ln.depends_on]
        ln.level = 1 + max((rank(k, path + [j]) for k in before), default=-1)
        state[j] = 2
        return ln.level

    for j in range(len(links)):
        rank(j, [])
    return max((ln.level for ln in links), default=0) + 1


class _Wiring:
    """The connections grouped for few calls: per source and type, one
    read of every connected output; per sink and type, one write (and per
    level of the exchange, one write of the links of that level)."""

    def __init__(self, clock, insts, connections):
        self.links = []
        for a, b in connections:
            (src, o), (dst, i) = (_split(a), _split(b))
            for n in (src, dst):
                if n not in insts:
                    raise MasterError(f"{a} -> {b}: no FMU {n!r}")
            vo, vi = insts[src].var(o), insts[dst].var(i)
            if vo.causality != "output" or vi.causality != "input":
                raise MasterError(f"{a} -> {b}: a connection joins an output to an input")
            if vo.type != vi.type:
                raise MasterError(f"{a} -> {b}: {vo.type} to {vi.type}")
            cs_src, cs_dst = insts[src].md.coSimulation, insts[dst].md.coSimulation
            slope = (vo.type == "Real" and cs_src is not None and cs_dst is not None
                     and (cs_src.maxOutputDerivativeOrder or 0) >= 1
                     and bool(cs_dst.canInterpolateInputs))
            self.links.append(_Link(src, dst, vo.type, vo.valueReference, vi.valueReference, slope,
                                    src_name=o, dst_name=i,
                                    depends_on=_feedthrough(insts[src], o)))
        n_levels = _levels(self.links)
        by_src = {}
        for ln in self.links:
            vrs = by_src.setdefault((ln.src, ln.vtype), [])
            if ln.src_vr not in vrs:
                vrs.append(ln.src_vr)
            ln.src_index = vrs.index(ln.src_vr)
        self.sources = {k: _Group(clock, insts[k[0]].fmu, k[1], vrs) for k, vrs in by_src.items()}
        # Output derivatives are read only where a link uses them: a
        # source group has them for all its Reals or for none.
        self.slope_sources = {(ln.src, ln.vtype) for ln in self.links if ln.slope}
        self.sinks = self._sinks(clock, insts, self.links)
        self.levels = []
        for level in range(n_levels):
            lns = [ln for ln in self.links if ln.level == level]
            self.levels.append((lns, self._sinks(clock, insts, lns)))

    @staticmethod
    def _sinks(clock, insts, links):
        """Per sink and type, one write of `links`' inputs, and of their
        slopes."""
        by_dst = {}
        for ln in links:
            by_dst.setdefault((ln.dst, ln.vtype), []).append(ln)
        sinks = {k: (_Group(clock, insts[k[0]].fmu, k[1], [ln.dst_vr for ln in lns]), lns)
                 for k, lns in by_dst.items()}
        slopes = {k: _Group(clock, insts[k[0]].fmu, "Real", [ln.dst_vr for ln in lns if ln.slope])
                  for k, (_, lns) in sinks.items() if any(ln.slope for ln in lns)}
        return sinks, slopes

    def read(self, fmus=None, keys=None):
        return {k: g.get() for k, g in self.sources.items()
                if (fmus is None or k[0] in fmus) and (keys is None or k in keys)}

    def settle(self, extrapolate=False, step=1.0):
        """Set every input from its source's output there (and its slope,
        with `extrapolate`), level by level: an output that depends
        directly on an input (the drivetrain's damper torque on its
        motor_speed) is read only once that input is set, so that what it
        passes on is what it is there. Returns the outputs the inputs were
        set from."""
        start = {}
        for lns, sinks in self.levels:
            now = self.read(keys={(ln.src, ln.vtype) for ln in lns})
            for ln in lns:
                key = (ln.src, ln.vtype)
                start.setdefault(key, list(now[key]))[ln.src_index] = now[key][ln.src_index]
            self.write(None, start, extrapolate=extrapolate, step=step, sinks=sinks)
        return start

    def write(self, fmus, start, end=None, extrapolate=False, step=1.0, sinks=None):
        """Set the inputs of `fmus` (None: all) from the sources' values at
        the step's start, or at its end where `end` has them; with
        `extrapolate`, slopes as the module says. `sinks`: only those
        (one level's), instead of every input."""
        derivatives = {}
        groups, slope_groups = sinks or self.sinks
        for key, (g, lns) in groups.items():
            if fmus is not None and key[0] not in fmus:
                continue
            values, slopes = [], []
            for ln in lns:
                s = (ln.src, ln.vtype)
                at_end = end.get(s) if end is not None else None
                x0 = start[s][ln.src_index]
                if at_end is not None and not (extrapolate and ln.slope):
                    values.append(at_end[ln.src_index])
                else:
                    values.append(x0)
                if extrapolate and ln.slope:
                    if at_end is not None:
                        slopes.append((at_end[ln.src_index] - x0) / step)
                    else:
                        if s not in derivatives:
                            derivatives[s] = self.sources[s].get_derivatives()
                        slopes.append(derivatives[s][ln.src_index])
            g.set(values)
            if slopes:
                slope_groups[key].set_derivatives(slopes)


def _recorders(clock, insts, record):
    """{instance: [variables]} as one read per instance and type:
    [(group, ["instance.variable", ...])]."""
    groups = {}
    for n, vs in (record or {}).items():
        for v in vs:
            var = insts[n].var(v)
            vrs, keys = groups.setdefault((n, var.type), ([], []))
            vrs.append(var.valueReference)
            keys.append(f"{n}.{v}")
    return [(_Group(clock, insts[n].fmu, ty, vrs), keys) for (n, ty), (vrs, keys) in groups.items()]


def _failure(t, e, insts):
    """Why a run ended at time t: the exception and each FMU's last words."""
    said = "; ".join(f"{n}: {m}" for n, inst in insts.items() for _, _, m in inst.log.messages[-2:])
    return f"t = {t:.6g} s: {type(e).__name__}: {e}" + (f" ({said})" if said else "")


def _split(name):
    inst, _, var = name.partition(".")
    if not var:
        raise MasterError(f"{name!r}: write 'instance.variable'")
    return inst, var


def check_setup(system, t_stop, step, start_time=0.0, schedule=None, record=None):
    """Refuse, with MasterError, what no run of `system` could do: a step
    that is not a positive finite number or longer than the run, a missing
    FMU, and an instance or variable name that is not in the FMUs' model
    descriptions (connections, parameters, schedule, record). Run before
    any FMU is loaded, so that a typing mistake is one line, not a run of
    NaN arrays ended by `Result.failed`."""
    for what, x in (("step", step), ("t_stop", t_stop), ("start_time", start_time)):
        if not isinstance(x, numbers.Real) or not math.isfinite(x):
            raise MasterError(f"{what} = {x!r}: a finite number of seconds, please")
    if step <= 0:
        raise MasterError(f"step = {step!r} s: the communication step must be > 0")
    if t_stop - start_time < step * (1 - 1e-9):
        raise MasterError(f"the run from {start_time:g} to {t_stop:g} s is shorter than one step ({step:g} s)")
    variables = {}
    for n, path in system.fmus.items():
        try:
            variables[n] = {v.name: v for v in model_description(path).modelVariables}
        except FileNotFoundError as e:
            raise MasterError(f"FMU {n!r}: {e}") from None
        except Exception as e:
            raise MasterError(f"FMU {n!r}: {path} is not an FMU fmpy can read ({type(e).__name__}: {e})") from None

    def known(inst, name, where):
        if inst not in variables:
            raise MasterError(f"{where}: no FMU {inst!r} (the system has {', '.join(variables)})")
        if name not in variables[inst]:
            raise MasterError(f"{where}: {inst!r} has no variable {name!r}")

    for a, b in system.connections:
        for end in (a, b):
            known(*_split(end), f"connection {a} -> {b}")
    for n, values in system.parameters.items():
        for name in values:
            known(n, name, "parameters")
    for n, changes in (schedule or {}).items():
        for _, values in changes:
            for name in values:
                known(n, name, "schedule")
    for n, names in (record or {}).items():
        for name in names:
            known(n, name, "record")


def simulate(system, t_stop, step, method="jacobi", extrapolate=False, order=None,
             schedule=None, record=None, tolerance=None, start_time=0.0):
    """Run `system` from `start_time` to `t_stop` at communication step `step`.

    schedule: {instance: [(t, {input: value}), ...]}, external inputs set at
      the first communication point at or after t (piecewise constant);
    record: {instance: [variables]}, recorded at every communication point;
    order: the Gauss-Seidel stepping order (default: the FMUs' own).

    A mistake in the set-up (check_setup) raises MasterError before the
    run. A call that fails ends the run: `Result.failed` says why, and the
    values recorded so far are kept.
    """
    if method not in ("jacobi", "gauss-seidel"):
        raise MasterError(f"unknown method {method!r} (jacobi, gauss-seidel)")
    check_setup(system, t_stop, step, start_time, schedule, record)
    names = list(system.fmus)
    order = list(order or names)
    if sorted(order) != sorted(names):
        raise MasterError(f"order {order} must name each FMU once")
    clock = _Clock()
    cpu0 = _time.process_time()
    insts, out, k, failed = {}, {}, 0, None
    n_steps = int(round((t_stop - start_time) / step))
    try:
        for n in names:
            insts[n] = clock.call(Instance, system.fmus[n], n)
        wiring = _Wiring(clock, insts, system.connections)
        plan = {}
        for n, changes in (schedule or {}).items():
            for t, values in changes:
                j = max(0, int(np.ceil((t - start_time) / step - 1e-9)))
                plan.setdefault(j, {}).setdefault(n, {}).update(values)
        recorders = _recorders(clock, insts, record)
        out = {key: np.full(n_steps + 1, np.nan) for _, keys in recorders for key in keys}
        for n in names:
            f = insts[n].fmu
            clock.call(f.setupExperiment, tolerance, start_time)
            clock.call(f.enterInitializationMode)
            clock.call(insts[n].set, system.parameters.get(n, {}))
            clock.call(insts[n].set, plan.get(0, {}).get(n, {}))
        # Connected inputs take their sources' initial values before
        # initialisation ends.
        wiring.settle()
        for n in names:
            clock.call(insts[n].fmu.exitInitializationMode)
        t = start_time
        for k in range(n_steps + 1):
            for n, values in plan.get(k, {}).items():
                if k > 0:
                    clock.call(insts[n].set, values)
            # Every input from the outputs at t (what is recorded there),
            # with Jacobi's slopes: Gauss-Seidel's first FMU extrapolates
            # from outputs whose derivatives see their own inputs' slopes
            # (a damper's feedthrough), and the FMUs after it replace
            # theirs with the interpolation to the end of the step. An
            # output with direct feedthrough (the drivetrain's damper
            # torque from motor_speed) is read once the inputs it depends
            # on are set: read before, it would be a step stale.
            start = wiring.settle(extrapolate=extrapolate, step=step)
            for g, keys in recorders:
                for key, x in zip(keys, g.get()):
                    out[key][k] = x
            if k == n_steps:
                break
            if method == "jacobi":
                for n in names:
                    clock.call(insts[n].fmu.doStep, t, step)
            else:
                end = {}
                for n in order:
                    if end:
                        wiring.write([n], start, end, extrapolate, step)
                    clock.call(insts[n].fmu.doStep, t, step)
                    end.update(wiring.read([n]))
            t = start_time + (k + 1) * step
    except MasterError:
        raise  # a connection no run could make (its types, an algebraic loop)
    except Exception as e:  # a refused or failed call ends the run
        failed = _failure(start_time + k * step, e, insts)
    finally:
        for inst in insts.values():
            clock.call(inst.free)
    total = _time.process_time() - cpu0
    out["time"] = start_time + np.arange(n_steps + 1) * step
    return Result(out, clock.fmu, max(0.0, total - clock.fmu), k, failed)
