"""Model Exchange coupling: the FMUs of a `cosim.master.System` integrated
as one ODE, as a modelling tool (OpenModelica, Simulink, Dymola) runs
imported Model Exchange FMUs beside its own equations.

Every FMU's continuous states form one vector, integrated by scipy's
Radau (implicit, order 5, its Jacobian by finite differences of the
coupled right-hand side). Each evaluation of the right-hand side sets the
time and the states of every FMU, passes every connected output to its
input (as many passes as there are FMUs, for chains of direct
feedthrough), and reads the derivatives. So the inputs are exact functions
of the states at every point, with no communication step: what remains is
the integrator's own error.

Events, as FMI 2.0 (section 3.2) asks of an importer:
- state events: after each accepted step the event indicators of every
  FMU are compared with the step's start; where one has changed sign, the
  crossing is located by bisection on the step's dense output (to 1e-12
  of the time: 1e-12 s up to t = 1 s), and the event is handled just
  after it;
- time events: the scheduled input changes, and any FMU's nextEventTime;
- step events: fmi2CompletedIntegratorStep asking for event mode.
At an event every FMU enters event mode; the connections are passed and
fmi2NewDiscreteStates is called until no FMU needs another iteration and
the passed inputs no longer change; then continuous-time mode, the states
read back, and the integrator restarted.

    from cosim.master import System
    from cosim.me_master import simulate_me
    res = simulate_me(system, t_stop=10.0, dt=1e-3, schedule=..., record={"d": ["vehicle_speed"]})

`record` is read on the grid k*dt (at an event time, after the event).
`Result.fmu_seconds` is the CPU time inside the FMUs' functions.
"""

import ctypes
import time as _time

import numpy as np
from fmpy.fmi2 import fmi2Real
from scipy.integrate import Radau

from .driver import Instance
from .master import MasterError, Result, _Clock, _failure, _recorders, _Wiring, check_setup

# The resolution in time, relative above 1 s: the bisection's, and how
# near a scheduled time or a grid point counts as at it. Then how many
# iterations the event handling may take before it is taken for a loop of
# events.
EVENT_RESOLUTION = 1e-12
MAX_EVENT_ITERATIONS = 100


def _slack(t):
    """Times within this of t are t (rounding of sums of steps)."""
    return EVENT_RESOLUTION * max(1.0, abs(t))


_PReal = ctypes.POINTER(fmi2Real)


class _Member:
    """One Model Exchange instance and its part of the state vector."""

    def __init__(self, clock, inst, offset):
        self.clock, self.inst, self.fmu = clock, inst, inst.fmu
        self.nx = inst.md.numberOfContinuousStates
        self.nz = inst.md.numberOfEventIndicators
        self.sl = slice(offset, offset + self.nx)
        self.x, self.dx = np.zeros(self.nx), np.zeros(self.nx)
        self.z, self.nominal = np.zeros(self.nz), np.ones(self.nx)
        self.px, self.pdx, self.pz, self.pnom = (
            a.ctypes.data_as(_PReal) for a in (self.x, self.dx, self.z, self.nominal))

    def call(self, fn, *args):
        return self.clock.call(fn, *args)

    def set_states(self, t, y):
        self.x[:] = y[self.sl]
        self.call(self.fmu.setTime, t)
        self.call(self.fmu.setContinuousStates, self.px, self.nx)

    def states(self):
        self.call(self.fmu.getContinuousStates, self.px, self.nx)
        return self.x.copy()

    def nominals(self):
        self.call(self.fmu.getNominalsOfContinuousStates, self.pnom, self.nx)
        return self.nominal.copy()

    def derivatives(self):
        self.call(self.fmu.getDerivatives, self.pdx, self.nx)
        return self.dx

    def indicators(self):
        if self.nz:
            self.call(self.fmu.getEventIndicators, self.pz, self.nz)
        return self.z.copy()


class _Coupled:
    """The FMUs as one ODE: states, derivatives, event indicators.
    `wiring` passes every connection, `continuous` the Real ones only
    (FMI 2.0 sets discrete inputs in event mode alone)."""

    def __init__(self, members, wiring, continuous):
        self.members, self.wiring, self.continuous = members, wiring, continuous
        self.names = list(members)
        self.n = sum(m.nx for m in members.values())

    def connect(self, discrete=False):
        w = self.wiring if discrete else self.continuous
        for _ in range(len(self.names)):
            w.write(self.names, w.read())

    def set(self, t, y):
        for m in self.members.values():
            m.set_states(t, y)
        self.connect()

    def _stacked(self, part):
        y = np.empty(self.n)
        for m in self.members.values():
            y[m.sl] = part(m)
        return y

    def rhs(self, t, y):
        self.set(t, y)
        dy = self._stacked(_Member.derivatives)
        if not np.all(np.isfinite(dy)):
            raise MasterError(f"t = {t:.9g} s: a derivative is not finite")
        return dy

    def indicators(self, t, y):
        self.set(t, y)
        return np.concatenate([m.indicators() for m in self.members.values()])

    def states(self):
        return self._stacked(_Member.states)

    def nominals(self):
        return self._stacked(_Member.nominals)


def _crossed(z0, z1):
    return (z0 > 0) != (z1 > 0)


def simulate_me(system, t_stop, dt, schedule=None, record=None, rtol=1e-8, start_time=0.0,
                max_step=np.inf):
    """Integrate `system` (a cosim.master.System of Model Exchange FMUs)
    from `start_time` to `t_stop`, recording on the grid k*dt.

    schedule: {instance: [(t, {input: value}), ...]}, external inputs
      changed at time t exactly (a time event);
    record: {instance: [variables]};
    rtol: the integrator's relative tolerance; each state's absolute
      tolerance is rtol times its nominal (fmi2GetNominalsOfContinuousStates);
    max_step: the integrator's largest step (s).

    A mistake in the set-up (cosim.master.check_setup) or a run that is
    not a whole number of dt raises MasterError before it starts. A call
    that fails ends the run: `Result.failed` says why, and the values
    recorded so far are kept. `Result.steps` counts the accepted
    integrator steps; `Result.events` the events handled, and
    `Result.state_events` those of them an indicator's crossing caused.
    """
    check_setup(system, t_stop, dt, start_time, schedule, record)
    n_grid = int(round((t_stop - start_time) / dt))
    if n_grid < 1 or abs(n_grid * dt - (t_stop - start_time)) > 1e-9 * max(1.0, abs(t_stop)):
        raise MasterError(f"the run from {start_time:g} to {t_stop:g} s is not a whole number of dt = {dt:g} s")
    clock = _Clock()
    cpu0 = _time.process_time()
    names = list(system.fmus)
    insts, failed = {}, None
    grid = start_time + np.arange(n_grid + 1) * dt
    out, steps, events, state_events, k_next = {}, 0, 0, 0, 0
    t = start_time
    plan = {}
    for n, changes in (schedule or {}).items():
        for tc, values in changes:
            plan.setdefault(float(tc), {}).setdefault(n, {}).update(values)
    try:
        offset, members = 0, {}
        for n in names:
            insts[n] = clock.call(Instance, system.fmus[n], n, False, "me")
            members[n] = _Member(clock, insts[n], offset)
            offset += members[n].nx
        wiring = _Wiring(clock, insts, system.connections)
        reals = [c for c, ln in zip(system.connections, wiring.links) if ln.vtype == "Real"]
        sys_ = _Coupled(members, wiring, _Wiring(clock, insts, reals))
        recorders = _recorders(clock, insts, record)
        out = {key: np.full(n_grid + 1, np.nan) for _, keys in recorders for key in keys}

        def sample(k):
            for g, keys in recorders:
                for key, v in zip(keys, g.get()):
                    out[key][k] = v

        for n in names:
            f = insts[n].fmu
            clock.call(f.setupExperiment, rtol, start_time)
            clock.call(f.enterInitializationMode)
            clock.call(insts[n].set, system.parameters.get(n, {}))
        for n, values in plan.get(start_time, {}).items():
            clock.call(insts[n].set, values)
        sys_.connect(discrete=True)
        for n in names:
            clock.call(insts[n].fmu.exitInitializationMode)

        def handle_event(t, inputs=None, enter=True):
            """Event mode at t for every FMU (entered unless `enter` is
            false: after initialisation they are in it), `inputs` set, the
            event iteration, then continuous-time mode. Returns the states,
            the earliest next time event, and whether a nominal changed."""
            if enter:
                for m in members.values():
                    m.call(m.fmu.enterEventMode)
            for n, values in (inputs or {}).items():
                clock.call(insts[n].set, values)
            nominals_changed = False
            for _ in range(MAX_EVENT_ITERATIONS):
                before = wiring.read()
                sys_.connect(discrete=True)
                needed, t_next = False, np.inf
                for m in members.values():
                    r = m.call(m.fmu.newDiscreteStates)
                    if r[1]:
                        raise MasterError(f"t = {t:.9g} s: {m.inst.md.modelName} asks to terminate")
                    needed |= r[0]
                    nominals_changed |= r[2]
                    if r[4] and r[5] > t:
                        t_next = min(t_next, r[5])
                if not needed and wiring.read() == before:
                    break
            else:
                raise MasterError(f"t = {t:.9g} s: no end to the event iteration")
            for m in members.values():
                m.call(m.fmu.enterContinuousTimeMode)
            return sys_.states(), t_next, nominals_changed

        y, t_fmu_event, _ = handle_event(t, enter=False)
        atol = rtol * sys_.nominals()
        sys_.set(t, y)
        sample(0)
        k_next = 1
        # The scheduled changes not yet applied, in time order: each is
        # applied at the first event at or after its time (less rounding),
        # whatever caused that event.
        times = sorted(tc for tc in plan if tc > start_time)
        i_next = 0
        while t < t_stop - _slack(t_stop):
            t_sched = times[i_next] if i_next < len(times) else np.inf
            t_bound = min(t_sched, t_fmu_event, t_stop)
            solver = Radau(sys_.rhs, t, y, t_bound, rtol=rtol, atol=atol, max_step=max_step)
            z0 = sys_.indicators(t, y)
            reason = None
            while solver.status == "running":
                t0 = solver.t
                msg = solver.step()
                if solver.status == "failed":
                    raise MasterError(f"t = {t0:.9g} s: the integrator failed: {msg}")
                steps += 1
                t1, y1 = solver.t, solver.y.copy()
                z1 = sys_.indicators(t1, y1)
                dense = None
                if np.any(_crossed(z0, z1)):
                    # The earliest crossing: bisect on "some indicator has
                    # changed sign", keeping the side after it.
                    dense = solver.dense_output()
                    lo, hi = t0, t1
                    while hi - lo > _slack(hi):
                        mid = 0.5 * (lo + hi)
                        if np.any(_crossed(z0, sys_.indicators(mid, dense(mid)))):
                            hi = mid
                        else:
                            lo = mid
                    t1, y1, reason = hi, dense(hi), "state"
                while k_next <= n_grid and grid[k_next] < t1 - _slack(t1):
                    if dense is None:
                        dense = solver.dense_output()
                    sys_.set(grid[k_next], dense(grid[k_next]))
                    sample(k_next)
                    k_next += 1
                sys_.set(t1, y1)
                if reason is None:
                    # Every FMU hears of every accepted step (each keeps
                    # its inputs' rates over it).
                    done = [m.call(m.fmu.completedIntegratorStep) for m in members.values()]
                    if any(terminate for _, terminate in done):
                        raise MasterError(f"t = {t1:.9g} s: an FMU asks to terminate")
                    if any(enter for enter, _ in done):
                        reason = "step"
                    elif solver.status == "finished":
                        reason = "time" if t1 < t_stop - _slack(t_stop) else None
                if reason is not None:
                    break
                z0 = z1
            t, y = t1, y1
            if reason is not None:
                events += 1
                state_events += reason == "state"
                due = {}
                while i_next < len(times) and times[i_next] <= t + _slack(t):
                    for n, values in plan[times[i_next]].items():
                        due.setdefault(n, {}).update(values)
                    i_next += 1
                y, t_fmu_event, renominal = handle_event(t, due)
                if renominal:
                    atol = rtol * sys_.nominals()
            if k_next <= n_grid and abs(grid[k_next] - t) <= _slack(t):
                sys_.set(t, y)
                sample(k_next)
                k_next += 1
    except MasterError:
        raise  # a connection no run could make (its types, an algebraic loop)
    except Exception as e:  # a refused or failed call ends the run
        failed = _failure(t, e, insts)
    finally:
        for inst in insts.values():
            clock.call(inst.free)
    total = _time.process_time() - cpu0
    out["time"] = grid
    res = Result(out, clock.fmu, max(0.0, total - clock.fmu), steps, failed)
    res.events, res.state_events = events, state_events
    return res
