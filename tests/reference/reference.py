#!/usr/bin/env python3
"""Independent reference implementation (test oracle) of the two
hydrostatic transmission models: the "digital" one of shared/MODEL.md
(DigitalHydrostaticTransmission, four switched gear pumps) and the
variable-displacement one of docs/HydrostaticTransmission.md
(HydrostaticTransmission).  A scenario's optional "model" field selects
the model (default DigitalHydrostaticTransmission).

Written from the physics contracts (MODEL.md, docs/HydrostaticTransmission.md)
and tests/scenarios.json only; it shares no code with the Rust FMUs.

Environment used to produce the committed CSVs (see requirements.txt):
    Python 3.11.7, numpy 2.4.6, scipy 1.17.1
    (python3 -m venv /tmp/refvenv && /tmp/refvenv/bin/pip install -r requirements.txt)

Usage (from the repository root):
    python tests/reference/reference.py                 # all scenarios
    python tests/reference/reference.py --only startup  # some scenarios
    python tests/reference/reference.py --rtol 1e-10    # tolerance (default)
    python tests/reference/reference.py --check         # self-checks (Jacobian vs FD, ...)
    python tests/reference/reference.py --convergence   # rtol 1e-8 / 1e-10 / 1e-11 study
    python tests/reference/reference.py --only startup --outdir /tmp/x  # write elsewhere

Method
------
* States x = [p_p, p_s, w_s, Q_z, y_1..y_4, E_pump, E_load, E_relief,
  E_valve, E_leakage, E_friction, E_makeup]; the energies are quadratures
  integrated with the same solver (solve_ivp, Radau, analytic Jacobian).
* Discrete modes (stuck, relief_open, makeup_p, makeup_s).  Inside a
  segment the right-hand side depends on the mode, not on the sign of the
  state, so it is smooth (apart from the C1 joint of f at |dp| = dp_t).
  Switching surfaces are located with terminal solve_ivp events, the event
  time is then polished by Newton iterations on an exact (non-interpolated)
  re-integration from the start of the step that contained it, and the
  integration restarts from the event state with the new modes.  After every
  event and every input change all modes are re-evaluated at the same instant
  until none changes (event iteration); the switch of the event that fired
  is applied first.  A switching function within a few ulps of zero is
  decided by the sign of its time derivative (so a located event leads to the
  mode on the far side), and an event function that sits at exactly 0 (e.g.
  p_p = 0 with all pumps idle from t = 0) is not taken as a crossing.
* Modes: stiction stuck/moving (while stuck dw_s/dt = 0 and w_s = 0 exactly;
  break-away when q_s p_s - M crosses 0 upwards; a moving shaft whose w_s
  falls to 0 with q_s p_s <= M sticks, w_s := 0); relief closed/open at
  p_p = p_o (inertial: T_z dQ_z/dt = K_z (p_p - p_o)[open] - Q_z; non-inertial
  or T_z = 0: Q_z = K_z (p_p - p_o)[open], algebraic); make-up valve of each
  line active while its pressure is below 0.
* Valve positions y_i are states (T_v dy_i/dt = s_i - y_i); with
  switching_time_constant = 0 they are held at y_i = s_i, set at every input
  change.
* HydrostaticTransmission: the one swash-plate position y_d takes the place
  of y_1..y_4 (states x = [p_p, p_s, w_s, Q_z, y_d, E_...]), with
  T_d dy_d/dt = s - y_d, s = clamp(displacement_command, 0, 1)
  (displacement_time_constant = 0: y_d = s, set at every input change),
  Q_p = w_p D_max y_d, pump_torque = p_p D_max y_d, and its own defaults
  (max_displacement, displacement_time_constant, pump_leakage 2.7e-12).
  It is the same code with one actuator state of displacement D_max instead
  of four of q_1..q_4; everything downstream of the pump is shared.  Its CSVs
  have the same columns except that "yd" replaces "y1".."y4".
* Inputs: a change at t_k is in force from t_k; each change (and every ramp
  sample) starts a new segment, and the outputs written at t_k use the inputs
  of t_k and the state at t_k.
* Extra output E_makeup = integral of (p_p Q_mp + p_s Q_ms) (<= 0), so that
  E_pump + E_makeup = E_load + E_relief + E_valve + E_leakage + E_friction
  + E_stored(t) - E_stored(0) exactly; the script prints the largest defect.
* Output sampling: by default ("exact") the integration is stopped at every
  1 ms grid point (the grid points are integration end points, not
  interpolated), so the CSV values carry the full step accuracy; with
  --sampling dense, grid points inside a segment are taken from solve_ivp's
  dense output instead (Radau's collocation polynomial, one order lower).
  simulate(..., sampling="none") integrates the same segments without
  sampling between them (rows left NaN): the solver's own cost, for the
  benchmark table's like-for-like timing; it makes no CSV.
"""

import argparse
import gzip
import json
import math
import os
import re
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

HERE = os.path.dirname(os.path.abspath(__file__))
SCENARIOS = os.path.join(HERE, "..", "scenarios.json")
EPS = np.finfo(float).eps

# --------------------------------------------------------------------------
# Parameters (MODEL.md, "Parameters"); displacements are the exact
# cm3/rev / (2 pi) conversions of 2, 4, 8, 16 cm3/rev.
# --------------------------------------------------------------------------
TWO_PI = 2.0 * math.pi
DEFAULTS = {
    "pump1_displacement": 2e-6 / TWO_PI,
    "pump2_displacement": 4e-6 / TWO_PI,
    "pump3_displacement": 8e-6 / TWO_PI,
    "pump4_displacement": 16e-6 / TWO_PI,
    "motor_displacement": 4.76e-6,
    "motor_inertia": 5.4e-3,
    "motor_viscous_friction": 0.03,
    "bulk_modulus": 1.5e9,
    "pump_line_volume": 150e-6,
    "motor_line_volume": 230e-6,
    "pump_leakage": 5.4e-12,
    "motor_leakage": 5.4e-12,
    "valve_conductance": 7.23e-7,
    "relief_pressure": 19e6,
    "relief_gain": 0.52e-9,
    "relief_time_constant": 0.2,
    "relief_inertial": True,
    "switching_time_constant": 0.02,
    "laminar_pressure": 1e4,
    "makeup_conductance": 1e-5,
}
INPUT_NAMES = ["pump1_on", "pump2_on", "pump3_on", "pump4_on",
               "pump_speed", "valve_opening", "load_torque"]

# The variable-displacement pump (docs/HydrostaticTransmission.md): no
# pump1..4_displacement, no switching_time_constant; max_displacement =
# 30 cm3/rev, displacement_time_constant, and its own pump_leakage default.
DIGITAL = "DigitalHydrostaticTransmission"
HST = "HydrostaticTransmission"
HST_DEFAULTS = {k: v for k, v in DEFAULTS.items()
                if not re.fullmatch(r"pump\d_displacement", k)
                and k != "switching_time_constant"}
HST_DEFAULTS.update({
    "max_displacement": 4.7746482927568605e-6,
    "displacement_time_constant": 0.05,
    "pump_leakage": 2.7e-12,
})
HST_INPUT_NAMES = ["displacement_command", "pump_speed", "valve_opening",
                   "load_torque"]
MODELS = {DIGITAL: (DEFAULTS, INPUT_NAMES), HST: (HST_DEFAULTS, HST_INPUT_NAMES)}

# state indices: p_p, p_s, w_s, Q_z, then the ny actuator positions (digital:
# y_1..y_4, HydrostaticTransmission: y_d) at Y0 .. Y0+ny-1, then the 7
# energy quadratures at E0 + EPUMP .. E0 + EMAKEUP, E0 = Y0 + ny (a model's
# E0, nx and nominal scales are attributes of the Model)
PP, PS, W, QZ, Y0 = 0, 1, 2, 3, 4
EPUMP, ELOAD, ERELIEF, EVALVE, ELEAK, EFRIC, EMAKEUP = range(7)
NE = 7

OUT_COLUMNS = ["time", "pump_pressure", "motor_pressure", "motor_speed",
               "relief_flow", "pump_flow", "valve_flow", "pump_torque",
               "motor_torque", "E_pump", "E_load", "E_relief", "E_valve",
               "E_leakage", "E_friction", "E_makeup", "E_stored", "efficiency"]
COLUMNS = OUT_COLUMNS + ["y1", "y2", "y3", "y4"]          # digital model
HST_COLUMNS = OUT_COLUMNS + ["yd"]                        # HydrostaticTransmission


def scenario_model(scn):
    m = scn.get("model", DIGITAL)
    if m not in MODELS:
        raise ValueError("scenario %r: unknown model %r (known: %s)"
                         % (scn.get("name"), m, ", ".join(MODELS)))
    return m

# modes: (stuck, relief_open, makeup_p_active, makeup_s_active)
STUCK, RELIEF, MUP, MUS = range(4)
MODE_KINDS = {  # (mode index, new value) -> event kind
    (STUCK, False): "breakaway", (STUCK, True): "stick",
    (RELIEF, True): "relief_open", (RELIEF, False): "relief_close",
    (MUP, True): "makeup_p_on", (MUP, False): "makeup_p_off",
    (MUS, True): "makeup_s_on", (MUS, False): "makeup_s_off",
}


def sgn_eff(g, gdot, tol):
    """Sign of a switching function, ties (|g| <= tol) decided by its rate."""
    if g > tol:
        return 1
    if g < -tol:
        return -1
    if gdot > 0.0:
        return 1
    if gdot < 0.0:
        return -1
    return 0


class Model:
    def __init__(self, params, kind=DIGITAL):
        defaults, self.input_names = MODELS[kind]
        self.kind = kind
        p = dict(defaults)
        for k, v in params.items():
            if k not in p:
                raise KeyError("unknown parameter %r of %s" % (k, kind))
            p[k] = v
        self.p = p
        if kind == HST:
            # one actuator: the swash plate, y_d a fraction of D_max
            self.q = np.array([p["max_displacement"]], float)
            # actuator time constant: T_d
            self.Tv = p["displacement_time_constant"]
            self.columns = HST_COLUMNS
        else:
            self.q = np.array([p["pump%d_displacement" % i] for i in range(1, 5)], float)
            # actuator time constant: T_v
            self.Tv = p["switching_time_constant"]
            self.columns = COLUMNS
        self.ny = len(self.q)
        self.E0 = Y0 + self.ny
        self.nx = self.E0 + NE
        # nominal scales (atol = rtol * nominal)
        self.nominal = np.array([1e7, 1e7, 100.0, 1e-3] + [1.0] * self.ny + [1e4] * NE)
        self.qs = p["motor_displacement"]
        self.I = p["motor_inertia"]
        self.R0 = p["motor_viscous_friction"]
        Ec = p["bulk_modulus"]
        self.Cp = p["pump_line_volume"] / Ec
        self.Cs = p["motor_line_volume"] / Ec
        self.Gp = p["pump_leakage"]
        self.Gs = p["motor_leakage"]
        self.Gr = p["valve_conductance"]
        self.po = p["relief_pressure"]
        self.Kz = p["relief_gain"]
        self.Tz = p["relief_time_constant"]
        # an inertial valve with T_z = 0 is the non-inertial one
        self.inertial = bool(p["relief_inertial"]) and self.Tz > 0.0
        self.dpt = p["laminar_pressure"]
        self.Gmu = p["makeup_conductance"]
        self.sqdpt = math.sqrt(self.dpt)

    # ---- valve characteristic ------------------------------------------
    def f(self, x):
        if abs(x) >= self.dpt:
            return math.copysign(math.sqrt(abs(x)), x)
        return x * (5.0 - (x / self.dpt) ** 2) / (4.0 * self.sqdpt)

    def fp(self, x):
        if abs(x) >= self.dpt:
            return 0.5 / math.sqrt(abs(x))
        return (5.0 - 3.0 * (x / self.dpt) ** 2) / (4.0 * self.sqdpt)

    # ---- inputs -------------------------------------------------------
    def make_inputs(self, d):
        if self.kind == HST:
            s = np.array([min(max(float(d["displacement_command"]), 0.0), 1.0)])
        else:
            s = np.array([1.0 if d["pump%d_on" % i] else 0.0 for i in range(1, 5)])
        u = min(max(float(d["valve_opening"]), 0.0), 1.0)
        return (s, float(d["pump_speed"]), u, float(d["load_torque"]))

    def initial_state(self, inp):
        s, wp, u, M = inp
        x = np.zeros(self.nx)
        x[Y0:Y0 + self.ny] = s
        Qp = wp * float(np.dot(s, self.q))
        if Qp > 0.0:
            if u > 0.0:
                pp = (Qp / (u * self.Gr)) ** 2
                x[PP] = min(pp, self.po)
            else:
                x[PP] = self.po
        else:
            x[PP] = 0.0
        return x

    # ---- algebraic quantities -------------------------------------------
    def relief_flow(self, x, modes):
        if self.inertial:
            return x[QZ]
        return self.Kz * (x[PP] - self.po) if modes[RELIEF] else 0.0

    def rhs(self, t, x, inp, modes):
        s, wp, u, M = inp
        stuck, ropen, mup, mus = modes
        pp, ps = x[PP], x[PS]
        w = 0.0 if stuck else x[W]
        y = x[Y0:Y0 + self.ny]
        qsum = float(np.dot(y, self.q))
        Qp = wp * qsum
        d = pp - ps
        Qr = u * self.Gr * self.f(d)
        Qz = self.relief_flow(x, modes)
        Qmp = self.Gmu * self.f(-pp) if mup else 0.0
        Qms = self.Gmu * self.f(-ps) if mus else 0.0
        dx = np.zeros(self.nx)
        dx[PP] = (Qp - self.Gp * pp - Qr - Qz + Qmp) / self.Cp
        dx[PS] = (Qr - self.qs * w - self.Gs * ps + Qms) / self.Cs
        dx[W] = 0.0 if stuck else (self.qs * ps - M - self.R0 * w) / self.I
        if self.inertial:
            drive = self.Kz * (pp - self.po) if ropen else 0.0
            dx[QZ] = (drive - x[QZ]) / self.Tz
        if self.Tv > 0.0:
            dx[Y0:Y0 + self.ny] = (s - y) / self.Tv
        E = self.E0
        dx[E + EPUMP] = pp * Qp
        dx[E + ELOAD] = M * w
        dx[E + ERELIEF] = pp * Qz
        dx[E + EVALVE] = d * Qr
        dx[E + ELEAK] = self.Gp * pp * pp + self.Gs * ps * ps
        dx[E + EFRIC] = self.R0 * w * w
        dx[E + EMAKEUP] = pp * Qmp + ps * Qms
        return dx

    def jac(self, t, x, inp, modes):
        s, wp, u, M = inp
        stuck, ropen, mup, mus = modes
        pp, ps = x[PP], x[PS]
        w = 0.0 if stuck else x[W]
        y = x[Y0:Y0 + self.ny]
        Qp = wp * float(np.dot(y, self.q))
        d = pp - ps
        fd = self.f(d)
        Qr = u * self.Gr * fd
        dQr = u * self.Gr * self.fp(d)          # dQr/dpp = -dQr/dps
        J = np.zeros((self.nx, self.nx))
        E = self.E0
        A, B = 1.0 / self.Cp, 1.0 / self.Cs
        # relief
        if self.inertial:
            Qz = x[QZ]
            dQz_pp = 0.0
        else:
            Qz = self.Kz * (pp - self.po) if ropen else 0.0
            dQz_pp = self.Kz if ropen else 0.0
        if mup:
            Qmp = self.Gmu * self.f(-pp)
            dQmp = -self.Gmu * self.fp(-pp)
        else:
            Qmp = dQmp = 0.0
        if mus:
            Qms = self.Gmu * self.f(-ps)
            dQms = -self.Gmu * self.fp(-ps)
        else:
            Qms = dQms = 0.0
        # pump line
        J[PP, PP] = A * (-self.Gp - dQr - dQz_pp + dQmp)
        J[PP, PS] = A * dQr
        if self.inertial:
            J[PP, QZ] = -A
        J[PP, Y0:Y0 + self.ny] = A * wp * self.q
        # motor line
        J[PS, PP] = B * dQr
        J[PS, PS] = B * (-dQr - self.Gs + dQms)
        if not stuck:
            J[PS, W] = -B * self.qs
            J[W, PS] = self.qs / self.I
            J[W, W] = -self.R0 / self.I
        if self.inertial:
            if ropen:
                J[QZ, PP] = self.Kz / self.Tz
            J[QZ, QZ] = -1.0 / self.Tz
        if self.Tv > 0.0:
            for i in range(self.ny):
                J[Y0 + i, Y0 + i] = -1.0 / self.Tv
        # energies
        J[E + EPUMP, PP] = Qp
        J[E + EPUMP, Y0:Y0 + self.ny] = pp * wp * self.q
        if not stuck:
            J[E + ELOAD, W] = M
            J[E + EFRIC, W] = 2.0 * self.R0 * w
        if self.inertial:
            J[E + ERELIEF, PP] = Qz
            J[E + ERELIEF, QZ] = pp
        else:
            J[E + ERELIEF, PP] = Qz + pp * dQz_pp
        J[E + EVALVE, PP] = Qr + d * dQr
        J[E + EVALVE, PS] = -(Qr + d * dQr)
        J[E + ELEAK, PP] = 2.0 * self.Gp * pp
        J[E + ELEAK, PS] = 2.0 * self.Gs * ps
        J[E + EMAKEUP, PP] = Qmp + pp * dQmp
        J[E + EMAKEUP, PS] = Qms + ps * dQms
        return J

    # ---- switching functions ----------------------------------------------
    def switch_g(self, idx, x, inp):
        """Switching function of mode idx (the mode is 'on' where it is > 0)."""
        M = inp[3]
        if idx == RELIEF:
            return x[PP] - self.po
        if idx == MUP:
            return -x[PP]
        if idx == MUS:
            return -x[PS]
        raise ValueError(idx)

    def events_for(self, inp, modes):
        """Terminal solve_ivp events of the current modes: list of (kind, fun)."""
        evs = []
        M = inp[3]
        po, qs = self.po, self.qs

        def mk(g, direction, kind):
            # An exact zero counts as the side before the crossing, so that a
            # switching function that sits at exactly 0 (e.g. p_p = 0 with all
            # pumps idle and the lines at rest) is not a crossing.
            pre = -direction * 1e-300

            def fun(t, x):
                v = g(t, x)
                return pre if v == 0.0 else v
            fun.terminal = True
            fun.direction = direction
            evs.append((kind, fun))

        if modes[STUCK]:
            mk(lambda t, x: qs * x[PS] - M, 1.0, "breakaway")
        else:
            mk(lambda t, x: x[W], -1.0, "stick")
        if modes[RELIEF]:
            mk(lambda t, x: x[PP] - po, -1.0, "relief_close")
        else:
            mk(lambda t, x: x[PP] - po, 1.0, "relief_open")
        if modes[MUP]:
            mk(lambda t, x: x[PP], 1.0, "makeup_p_off")
        else:
            mk(lambda t, x: x[PP], -1.0, "makeup_p_on")
        if modes[MUS]:
            mk(lambda t, x: x[PS], 1.0, "makeup_s_off")
        else:
            mk(lambda t, x: x[PS], -1.0, "makeup_s_on")
        return evs

    def event_g_and_rate(self, kind, x, dx, inp):
        M = inp[3]
        if kind == "breakaway":
            return self.qs * x[PS] - M, self.qs * dx[PS]
        if kind == "stick":
            return x[W], dx[W]
        if kind.startswith("relief"):
            return x[PP] - self.po, dx[PP]
        if kind.startswith("makeup_p"):
            return x[PP], dx[PP]
        if kind.startswith("makeup_s"):
            return x[PS], dx[PS]
        raise ValueError(kind)

    def settle(self, t, x, inp, modes, forced=None):
        """Event iteration: re-evaluate all modes at one instant until none
        changes.  Returns (x, modes, list of kinds that switched).

        A switching function g decides by its sign; only when |g| is at the
        level of the event-location accuracy (Newton-polished event times are
        exact to a few ulps of t, so |g| <= 64 eps (max(1,t) |dg/dt| + |ref|),
        ref = the constant subtracted in g) does its rate dg/dt decide.
        Should the decision ever cycle (it cannot when the right-hand side is
        continuous across the surface, which it is for every switch here) the
        plain sign decides.

        forced: the kind of a located event; its switch is applied first and
        is only undone if the sign of its g is decisively contrary."""
        x = x.copy()
        modes = tuple(modes)
        switched = []
        fidx = None
        if forced is not None:
            fidx, fval = next(k for k, v in MODE_KINDS.items() if v == forced)
            if modes[fidx] != fval:
                modes = tuple(fval if i == fidx else m for i, m in enumerate(modes))
                switched.append(forced)
                if fidx == STUCK and fval:
                    x[W] = 0.0
        M = inp[3]
        ts = max(1.0, abs(t))

        def tol(gd, ref):
            return 64.0 * EPS * (ts * abs(gd) + abs(ref))

        for it in range(60):
            plain = it >= 40
            dx = self.rhs(t, x, inp, modes)
            new = list(modes)
            for idx, g, gd, ref in ((RELIEF, x[PP] - self.po, dx[PP], self.po),
                                    (MUP, -x[PP], -dx[PP], 0.0),
                                    (MUS, -x[PS], -dx[PS], 0.0)):
                sg = sgn_eff(g, 0.0 if (plain or idx == fidx) else gd, tol(gd, ref))
                # (sg == 0: keep the current mode)
                if sg > 0:
                    new[idx] = True
                elif sg < 0:
                    new[idx] = False
            # stiction: the shaft may move iff w > 0, or w = 0 and it is
            # accelerated, i.e. q_s p_s - M > 0 (a tie decided by the rate)
            gd = self.qs * dx[PS]
            tie_rate = 0.0 if (plain or fidx == STUCK) else gd
            if modes[STUCK]:
                g = self.qs * x[PS] - M
                if sgn_eff(g, tie_rate, tol(gd, M)) > 0:
                    new[STUCK] = False
            elif x[W] <= tol(dx[W], 0.0):
                g = self.qs * x[PS] - M - self.R0 * x[W]
                sg = sgn_eff(g, tie_rate, tol(gd, M))
                # a forced break-away is kept on a tie; otherwise a shaft at
                # w = 0 that is not accelerated (q_s p_s <= M) sticks
                if sg < 0 or (sg == 0 and fidx != STUCK):
                    new[STUCK] = True
            new = tuple(new)
            if new == modes:
                break
            for i in range(4):
                if new[i] != modes[i]:
                    switched.append(MODE_KINDS[(i, new[i])])
            modes = new
            if modes[STUCK]:
                x[W] = 0.0
        else:
            raise RuntimeError("event iteration does not converge at t=%r" % t)
        if modes[STUCK]:
            x[W] = 0.0
        return x, modes, switched

    # ---- outputs ---------------------------------------------------------
    def stored(self, x):
        return (0.5 * self.I * x[W] ** 2 + 0.5 * self.Cp * x[PP] ** 2
                + 0.5 * self.Cs * x[PS] ** 2)

    def outputs(self, t, x, inp, modes):
        s, wp, u, M = inp
        pp, ps = x[PP], x[PS]
        w = 0.0 if modes[STUCK] else x[W]
        y = x[Y0:Y0 + self.ny]
        qsum = float(np.dot(y, self.q))
        E = self.E0
        Epump = x[E + EPUMP]
        return [t, pp, ps, w, self.relief_flow(x, modes), wp * qsum,
                u * self.Gr * self.f(pp - ps), pp * qsum, self.qs * ps,
                Epump, x[E + ELOAD], x[E + ERELIEF], x[E + EVALVE],
                x[E + ELEAK], x[E + EFRIC], x[E + EMAKEUP], self.stored(x),
                (x[E + ELOAD] / Epump) if Epump > 0.0 else 0.0] + list(y)


# --------------------------------------------------------------------------
# Input schedule
# --------------------------------------------------------------------------
def build_schedule(scn, dt, N):
    """Returns dict k -> {input: value} of the inputs set at t_k."""
    sched = {}
    for ch in scn.get("changes", []):
        k = int(round(ch["t"] / dt))
        if abs(k * dt - ch["t"]) > 1e-9:
            raise ValueError("change time not on the grid: %r" % ch["t"])
        sched.setdefault(k, {}).update(ch["inputs"])
    for r in scn.get("ramps", []):
        k0, k1 = int(round(r["t0"] / dt)), int(round(r["t1"] / dt))
        for k in range(k0, k1 + 1):
            tk = k * dt
            v = r["from"] + (r["to"] - r["from"]) * (tk - r["t0"]) / (r["t1"] - r["t0"])
            if k == k1:
                v = r["to"]
            sched.setdefault(k, {})[r["input"]] = v
    return {k: v for k, v in sched.items() if 0 <= k <= N}


# --------------------------------------------------------------------------
# Simulation driver
# --------------------------------------------------------------------------
class Stats:
    def __init__(self):
        self.segments = 1
        self.events = {}
        self.event_list = []
        self.solve_calls = 0
        self.nfev = 0
        self.njev = 0
        self.zero_length = 0

    def add(self, t, kinds, cause):
        for kd in kinds:
            self.events[kd] = self.events.get(kd, 0) + 1
            self.event_list.append({"t": t, "kind": kd, "cause": cause})


def check_input_names(scn, model):
    """Every input a scenario sets must be an input of its model, and the
    start values must set all of them."""
    used = set(scn["inputs"])
    for ch in scn.get("changes", []):
        used |= set(ch["inputs"])
    used |= {r["input"] for r in scn.get("ramps", [])}
    bad = sorted(used - set(model.input_names))
    if bad:
        raise ValueError("scenario %r: %s not input(s) of %s"
                         % (scn["name"], ", ".join(bad), model.kind))
    missing = [k for k in model.input_names if k not in scn["inputs"]]
    if missing:
        raise ValueError("scenario %r: no start value for %s"
                         % (scn["name"], ", ".join(missing)))


def simulate(scn, dt, rtol=1e-10, sampling="exact"):
    N = int(round(scn["t_stop"] / dt))
    model = Model(scn.get("parameters", {}), scenario_model(scn))
    atol = rtol * model.nominal
    check_input_names(scn, model)
    sched = build_schedule(scn, dt, N)
    stats = Stats()

    inputs = {k: scn["inputs"][k] for k in model.input_names}
    inputs.update(sched.get(0, {}))
    inp = model.make_inputs(inputs)
    x = model.initial_state(inp)
    modes = (True, False, False, False)      # w_s(0) = 0: at rest
    x, modes, sw = model.settle(0.0, x, inp, modes)
    stats.add(0.0, sw, "init")

    out = np.full((N + 1, len(model.columns)), np.nan)
    out[0] = model.outputs(0.0, x, inp, modes)
    if sampling == "exact":
        stops = list(range(1, N + 1))
    else:
        stops = sorted(set(k for k in sched if k > 0) | {N})

    def integrate(t0, t1, x0, inp, modes, events=None, first_step=None,
                  dense=False):
        stats.solve_calls += 1
        kw = {}
        if first_step is not None and first_step > 0.0:
            kw["first_step"] = min(first_step, t1 - t0)
        res = solve_ivp(lambda t, y: model.rhs(t, y, inp, modes), (t0, t1), x0,
                        method="Radau", rtol=rtol, atol=atol,
                        jac=lambda t, y: model.jac(t, y, inp, modes),
                        events=events, dense_output=dense, **kw)
        stats.nfev += res.nfev
        stats.njev += res.njev
        if res.status < 0:
            raise RuntimeError("solve_ivp failed at t=%g: %s" % (t0, res.message))
        return res

    t = 0.0
    h = None
    k_done = 0
    for kstop in stops:
        tb = kstop * dt
        n_zero = 0
        while t < tb:
            evs = model.events_for(inp, modes)
            use_events = [fn for _, fn in evs]
            if n_zero >= 2:      # repeated zero-length segment: step off it
                print("warning: repeated zero-length segment at t=%r, stepping 1 ns "
                      "without events" % t)
                tiny = min(1e-9, tb - t)
                res = integrate(t, t + tiny, x, inp, modes)
                t, x = t + tiny, res.y[:, -1].copy()
                n_zero = 0
                continue
            res = integrate(t, tb, x, inp, modes, events=use_events,
                            first_step=h, dense=(sampling == "dense"))
            if len(res.t) >= 3:
                hh = float(np.max(np.diff(res.t[:-1])))
            else:
                hh = float(res.t[-1] - res.t[0])
            if hh > 0.0 and (h is None or len(res.t) >= 3):
                h = hh
            if res.status == 1:
                # which event fired first
                best = None
                for (kind, fn), te_list in zip(evs, res.t_events):
                    if len(te_list) and (best is None or te_list[0] < best[1]):
                        best = (kind, te_list[0])
                kind, te = best
                t_old, y_old = res.t[-2], res.y[:, -2].copy()
                te, xe = refine_event(model, integrate, kind, t_old, y_old, te,
                                      t, tb, inp, modes)
                if sampling == "dense":
                    sample_dense(model, res.sol, t, te, dt, k_done, kstop, out,
                                 inp, modes)
                xe2, modes2, sw = model.settle(te, xe, inp, modes, forced=kind)
                stats.add(float(te), sw, "event")
                if sw:
                    stats.segments += 1
                if te - t <= 1e-13 * max(1.0, abs(t)) and not sw:
                    n_zero += 1
                    stats.zero_length += 1
                else:
                    n_zero = 0
                t, x, modes = te, xe2, modes2
            else:
                if sampling == "dense":
                    sample_dense(model, res.sol, t, tb, dt, k_done, kstop, out,
                                 inp, modes)
                t, x = tb, res.y[:, -1].copy()
        t = tb  # exactly
        if modes[STUCK]:
            x[W] = 0.0
        # inputs set at t_kstop
        if kstop in sched:
            newd = dict(inputs)
            newd.update(sched[kstop])
            if newd != inputs:
                inputs = newd
                inp = model.make_inputs(inputs)
                if model.Tv == 0.0:
                    x[Y0:Y0 + model.ny] = inp[0]
                x, modes, sw = model.settle(tb, x, inp, modes)
                stats.add(float(tb), sw, "input")
                stats.segments += 1
        out[kstop] = model.outputs(tb, x, inp, modes)
        k_done = kstop
    return out, stats


def sample_dense(model, sol, ta, tb, dt, k_done, kstop, out, inp, modes):
    """Fill grid points k_done < k < kstop with ta < t_k <= tb from dense output."""
    for k in range(max(k_done + 1, int(math.floor(ta / dt))), kstop):
        tk = k * dt
        if ta < tk <= tb:
            xk = sol(tk)
            if modes[STUCK]:
                xk[W] = 0.0
            out[k] = model.outputs(tk, xk, inp, modes)


def refine_event(model, integrate, kind, t_old, y_old, te, t_lo, t_hi, inp, modes):
    """Polish an event time located on the dense output: Newton iterations on
    the switching function evaluated by exact re-integration from the start
    (t_old, y_old) of the step that contained the event."""
    lo = max(t_old, t_lo)

    def state_at(tt):
        if tt <= t_old:
            return y_old.copy()
        r = integrate(t_old, tt, y_old, inp, modes, first_step=tt - t_old)
        return r.y[:, -1].copy()

    xe = state_at(te)
    for _ in range(10):
        dx = model.rhs(te, xe, inp, modes)
        g, gd = model.event_g_and_rate(kind, xe, dx, inp)
        if gd == 0.0 or not np.isfinite(gd):
            break
        tn = min(max(te - g / gd, lo), t_hi)
        if abs(tn - te) <= 4.0 * EPS * max(1.0, abs(te)):
            break
        te = tn
        xe = state_at(te)
    return te, xe


# --------------------------------------------------------------------------
# Reporting
# --------------------------------------------------------------------------
def balance_defect(out, columns=COLUMNS):
    c = {n: i for i, n in enumerate(columns)}
    lhs = out[:, c["E_pump"]] + out[:, c["E_makeup"]]
    rhs = (out[:, c["E_load"]] + out[:, c["E_relief"]] + out[:, c["E_valve"]]
           + out[:, c["E_leakage"]] + out[:, c["E_friction"]]
           + out[:, c["E_stored"]] - out[0, c["E_stored"]])
    D = lhs - rhs
    scale = np.max(np.abs(out[:, c["E_pump"]]) + np.abs(out[:, c["E_makeup"]])
                   + np.abs(out[:, c["E_stored"]]))
    return float(np.max(np.abs(D))), float(np.max(np.abs(D)) / scale if scale > 0 else 0.0)


def write_csv(path, out, columns=COLUMNS):
    lines = [",".join(columns)]
    for row in out:
        lines.append(",".join(repr(float(v)) for v in row))
    data = "\n".join(lines) + "\n"
    if path.endswith(".gz"):
        with gzip.open(path, "wt") as fh:
            fh.write(data)
    else:
        with open(path, "w") as fh:
            fh.write(data)
    return len(data)


def load_scenarios():
    with open(SCENARIOS) as fh:
        return json.load(fh)


def run(names, rtol, sampling, write=True, outdir=HERE):
    doc = load_scenarios()
    dt = doc["dt"]
    allev = {}
    evpath = os.path.join(outdir, "events.json")
    if names and os.path.exists(evpath):
        with open(evpath) as fh:
            allev = json.load(fh)
    results = {}
    known = [scn["name"] for scn in doc["scenarios"]]
    for n in names or ():
        if n not in known:
            raise SystemExit("unknown scenario %r (known: %s)" % (n, ", ".join(known)))
    for scn in doc["scenarios"]:
        if names and scn["name"] not in names:
            continue
        t0 = time.time()
        out, st = simulate(scn, dt, rtol, sampling)
        el = time.time() - t0
        columns = Model({}, scenario_model(scn)).columns
        dabs, drel = balance_defect(out, columns)
        results[scn["name"]] = out
        evs = ", ".join("%s %d" % kv for kv in sorted(st.events.items()))
        print("%-20s %7.1f s  segments %4d  events: %s" % (scn["name"], el, st.segments, evs or "none"))
        print("%-20s  solve_ivp calls %d, nfev %d, njev %d, zero-length %d; "
              "energy balance defect max %.3e J (rel %.3e)"
              % ("", st.solve_calls, st.nfev, st.njev, st.zero_length, dabs, drel))
        sys.stdout.flush()
        if write:
            path = os.path.join(outdir, scn["name"] + ".csv")
            size = write_csv(path, out, columns)
            if size > 3_000_000:
                os.remove(path)
                write_csv(path + ".gz", out, columns)
            elif os.path.exists(path + ".gz"):
                os.remove(path + ".gz")
            allev[scn["name"]] = st.event_list
    if write:
        with open(evpath, "w") as fh:
            json.dump(allev, fh, indent=1)
    return results


# --------------------------------------------------------------------------
# Self-checks
# --------------------------------------------------------------------------
def check():
    rng = np.random.default_rng(1)
    worst = 0.0
    ok = True
    cases = [(DIGITAL, params) for params in (
        {}, {"relief_inertial": False}, {"switching_time_constant": 0.0},
        {"relief_time_constant": 0.0})]
    cases += [(HST, params) for params in (
        {}, {"relief_inertial": False}, {"displacement_time_constant": 0.0},
        {"relief_time_constant": 0.0})]
    for kind, params in cases:
        m = Model(params, kind)
        E = m.E0
        for trial in range(40):
            x = np.zeros(m.nx)
            x[PP] = rng.choice([rng.uniform(-2e5, 2.5e7), rng.uniform(-2e4, 2e4)])
            x[PS] = x[PP] + rng.choice([rng.uniform(-3e6, 3e6), rng.uniform(-2e4, 2e4)])
            x[W] = rng.uniform(0, 150)
            x[QZ] = rng.uniform(0, 1e-3)
            x[Y0:Y0 + m.ny] = rng.uniform(0, 1, m.ny)
            # keep away from the C1 joints of f (|.| = dp_t), where the
            # second derivative jumps and a difference quotient is not exact
            while min(abs(abs(v) - m.dpt) for v in (x[PP] - x[PS], x[PP], x[PS])) < 50.0:
                x[PS] += 137.0
            x[E:] = rng.uniform(0, 1e4, NE)
            if kind == HST:      # s = clamped displacement command
                cmd = rng.uniform(0, 1, 1)
            else:                # s_i in {0, 1}
                cmd = rng.integers(0, 2, 4).astype(float)
            inp = (cmd, rng.uniform(0, 160), rng.uniform(0, 1), rng.uniform(0, 90))
            for mi in range(16):
                modes = tuple(bool(mi >> b & 1) for b in range(4))
                J = m.jac(0.0, x, inp, modes)
                Jn = np.zeros_like(J)
                for j in range(m.nx):
                    hj = 1e-4 * max(abs(x[j]), m.nominal[j] * 1e-3)
                    if j in (PP, PS):
                        hj = min(hj, 1.0)
                    def cd(hh):
                        xp, xm = x.copy(), x.copy()
                        xp[j] += hh
                        xm[j] -= hh
                        return (m.rhs(0, xp, inp, modes) - m.rhs(0, xm, inp, modes)) / (2 * hh)
                    # Richardson-extrapolated central difference
                    Jn[:, j] = (4.0 * cd(0.5 * hj) - cd(hj)) / 3.0
                # compare column-scaled, row-scaled
                scale = np.abs(J) + np.abs(Jn)
                rowmax = np.max(scale, axis=1, keepdims=True)
                err = np.abs(J - Jn) / np.maximum(rowmax, 1e-300)
                e = float(np.max(err))
                worst = max(worst, e)
                if e > float(os.environ.get("JTOL", "1e-6")):
                    ok = False
                    i, j = np.unravel_index(np.argmax(err), err.shape)
                    print("Jacobian mismatch %s params=%s modes=%s at (%d,%d): %g vs %g"
                          % (kind, params, modes, i, j, J[i, j], Jn[i, j]))
                # pointwise power balance of the rhs
                dx = m.rhs(0.0, x, inp, modes)
                xs = x.copy()
                if modes[STUCK]:
                    xs[W] = 0.0
                dEst = (m.I * xs[W] * dx[W] + m.Cp * x[PP] * dx[PP] + m.Cs * x[PS] * dx[PS])
                bal = dx[E + EPUMP] + dx[E + EMAKEUP] - (
                    dx[E + ELOAD] + dx[E + ERELIEF] + dx[E + EVALVE]
                    + dx[E + ELEAK] + dx[E + EFRIC] + dEst)
                mag = (abs(dx[E + EPUMP]) + abs(dx[E + EVALVE]) + abs(dx[E + ELOAD])
                       + abs(dEst) + 1e-30)
                if abs(bal) > 1e-12 * mag:
                    ok = False
                    print("power balance mismatch", bal, mag)
    print("Jacobian vs central differences (both models): max row-relative error %.2e"
          % worst)
    # f is C1 at the laminar joint and odd
    m = Model({})
    for x0 in (m.dpt, -m.dpt):
        a, b = m.f(x0 * (1 - 1e-12)), m.f(x0 * (1 + 1e-12))
        da, db = m.fp(x0 * (1 - 1e-12)), m.fp(x0 * (1 + 1e-12))
        if abs(a - b) > 1e-9 * abs(a) or abs(da - db) > 1e-9 * abs(da):
            ok = False
            print("f not C1 at", x0)
    print("f C1 at +-dp_t: ok")
    # initial pressure of the paper's start-up: (723e-6 / 7.23e-7)^2 = 1e6 Pa
    doc = load_scenarios()
    for name in ("startup", "hst_startup"):
        s0 = next((s for s in doc["scenarios"] if s["name"] == name), None)
        if s0 is None:
            print("%s: no such scenario" % name)
            ok = False
            continue
        m = Model(s0.get("parameters", {}), scenario_model(s0))
        inp = m.make_inputs(s0["inputs"])
        x0 = m.initial_state(inp)
        print("%s: Q_p(0) = %.9e m3/s, p_p(0) = %.9e Pa"
              % (name, inp[1] * float(np.dot(inp[0], m.q)), x0[PP]))
        if abs(x0[PP] - 1e6) > 1e-3:
            ok = False
    # every scenario: known model, parameters and input names
    for scn in doc["scenarios"]:
        try:
            check_input_names(scn, Model(scn.get("parameters", {}), scenario_model(scn)))
        except (KeyError, ValueError) as e:
            ok = False
            print("scenario %s: %s" % (scn["name"], e))
    print("scenarios: models, parameters and input names: %s"
          % ("ok" if ok else "see above"))
    # HydrostaticTransmission: defaults (docs/HydrostaticTransmission.md) and
    # the clamp of the displacement command
    d, h = Model({}), Model({}, HST)
    if (abs(h.q[0] - d.q.sum()) > 4 * EPS * h.q[0] or h.Gp != 2.7e-12
            or h.Tv != 0.05 or h.ny != 1 or h.nx != 12):
        ok = False
        print("HydrostaticTransmission defaults wrong: D_max %r (digital sum %r), "
              "G_p %r, T_d %r" % (h.q[0], d.q.sum(), h.Gp, h.Tv))
    base = {"pump_speed": 150.0, "valve_opening": 1.0, "load_torque": 60.0}
    for cmd, want in ((1.3, 1.0), (-0.5, 0.0), (0.25, 0.25), (1.0, 1.0), (0.0, 0.0)):
        got = h.make_inputs(dict(base, displacement_command=cmd))[0]
        if got.tolist() != [want]:
            ok = False
            print("displacement_command %r gives s = %r, not %r" % (cmd, got, want))
    # everything downstream of the pump is the digital model's: with equal
    # leakage, y_d = a and y_1..y_4 = a give the same derivatives of p_p, p_s,
    # w_s, Q_z and the energies (up to the rounding of sum q_i vs D_max; the
    # actuators' own lags T_d and T_v differ and are not compared)
    d2, h2 = Model({"pump_leakage": 2.7e-12}), Model({}, HST)
    worst_x = 0.0
    for trial in range(200):
        a = rng.uniform(0, 1)
        xh = np.zeros(h2.nx)
        xh[:4] = [rng.uniform(-1e5, 2.5e7), rng.uniform(-1e5, 2.5e7),
                  rng.uniform(0, 150), rng.uniform(0, 1e-3)]
        xh[Y0] = a
        xd = np.zeros(d2.nx)
        xd[:4] = xh[:4]
        xd[Y0:Y0 + 4] = a
        wp, u, M = rng.uniform(0, 160), rng.uniform(0, 1), rng.uniform(0, 90)
        sc = rng.uniform(0, 1)
        for mi in range(16):
            modes = tuple(bool(mi >> b & 1) for b in range(4))
            fh = h2.rhs(0.0, xh, (np.array([sc]), wp, u, M), modes)
            fd = d2.rhs(0.0, xd, (np.full(4, sc), wp, u, M), modes)
            a1 = np.concatenate([fh[:Y0], fh[h2.E0:]])
            a2 = np.concatenate([fd[:Y0], fd[d2.E0:]])
            den = np.abs(a1) + np.abs(a2) + 1e-300
            den = np.maximum(den, 1e-12 * np.max(den))
            worst_x = max(worst_x, float(np.max(np.abs(a1 - a2) / den)))
    print("HydrostaticTransmission vs digital with equal displacement: max rel. "
          "derivative difference %.2e" % worst_x)
    if worst_x > 1e-12:
        ok = False
    print("SELF-CHECK", "PASSED" if ok else "FAILED")
    return ok


def convergence(names=("startup", "idle_restart", "valve_throttle")):
    doc = load_scenarios()
    dt = doc["dt"]
    for name in names:
        scn = next(s for s in doc["scenarios"] if s["name"] == name)
        runs = {}
        for rtol, samp in ((1e-8, "exact"), (1e-10, "exact"), (1e-11, "exact"),
                           (1e-10, "dense")):
            t0 = time.time()
            runs[(rtol, samp)], st = simulate(scn, dt, rtol, samp)
            print("%s rtol %.0e %-5s: %.1f s, %d events" % (name, rtol, samp,
                                                         time.time() - t0, len(st.event_list)))
        columns = Model({}, scenario_model(scn)).columns
        ref = runs[(1e-11, "exact")]
        rng = np.max(ref, axis=0) - np.min(ref, axis=0)
        print("%s: max |difference| / range of output, against rtol 1e-11 (exact sampling)" % name)
        print("  %-15s %12s %12s %12s" % ("output", "1e-8", "1e-10", "1e-10 dense"))
        worst = {}
        for j, col in enumerate(columns[1:], start=1):
            vals = []
            for key in ((1e-8, "exact"), (1e-10, "exact"), (1e-10, "dense")):
                r = rng[j] if rng[j] > 0 else 1.0
                v = float(np.max(np.abs(runs[key][:, j] - ref[:, j])) / r)
                vals.append(v)
                worst[key] = max(worst.get(key, 0.0), v)
            print("  %-15s %12.3e %12.3e %12.3e" % (col, *vals))
        print("  %-15s %12.3e %12.3e %12.3e" % ("WORST", worst[(1e-8, "exact")],
                                                worst[(1e-10, "exact")], worst[(1e-10, "dense")]))
        sys.stdout.flush()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="+", metavar="NAME")
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument("--sampling", choices=("exact", "dense"), default="exact")
    ap.add_argument("--check", action="store_true")
    ap.add_argument("--convergence", action="store_true")
    ap.add_argument("--outdir", default=HERE,
                    help="where the CSVs and events.json go (default: next to this script)")
    a = ap.parse_args()
    if a.rtol > 1e-10:
        print("note: rtol %g is looser than the 1e-10 the reference CSVs are made with" % a.rtol)
    if a.check:
        sys.exit(0 if check() else 1)
    if a.convergence:
        convergence(a.only or ("startup", "idle_restart", "valve_throttle"))
        return
    t0 = time.time()
    os.makedirs(a.outdir, exist_ok=True)
    run(a.only, a.rtol, a.sampling, outdir=a.outdir)
    print("total %.1f s" % (time.time() - t0))


if __name__ == "__main__":
    main()
