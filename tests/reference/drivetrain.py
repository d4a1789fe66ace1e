#!/usr/bin/env python3
"""Independent reference implementation (test oracle) of the drivetrain of
docs/Drivetrain.md, alone and coupled to a transmission of docs/model.md
(the digital one, or the traditional one where a scenario's
"transmission" names HydrostaticTransmission) as ONE ODE (tau_e = -T_s
substituted exactly, motor_speed = w_s).

Written from docs/Drivetrain.md and docs/model.md only; it
shares no code with the Rust FMUs.  It reuses reference.py's transmission
Model, its simulation driver (segments between located, Newton-polished
events, event iteration, exact sampling on the 1 ms grid) and its Coulomb /
stiction logic (coulomb_decide), which the wheels follow as the motor shaft
does.

Usage (from the repository root):
    python tests/reference/drivetrain.py                  # all scenarios
    python tests/reference/drivetrain.py --only NAME ...  # some of them
    python tests/reference/drivetrain.py --check          # Jacobians vs FD, power balances
    python tests/reference/drivetrain.py --convergence    # rtol 1e-8 / 1e-10 / 1e-11
    python tests/reference/drivetrain.py --outdir /tmp/x  # write elsewhere

Scenarios: tests/drivetrain_scenarios.json (model "Drivetrain": inputs
motor_speed, road_grade, brake_command, piecewise constant / ramps as in
tests/scenarios.json), written to tests/reference/drivetrain_<name>.csv;
tests/coupled_scenarios.json (transmission inputs and the drivetrain's
road_grade and brake_command), written to tests/reference/<name>.csv with
the transmission's columns, external_torque, and the drivetrain's outputs
prefixed "drivetrain.".  Events go to drivetrain_events.json and
coupled_events.json beside the CSVs.

Method
------
* Drivetrain states x = [theta, w_w, distance, E_in, E_damper, E_gear,
  E_rolling, E_brake, E_grade]; modes (wheels: 0 stuck, +1 forwards, -1
  backwards; the sign of T_s).  Inside a mode |T_s| and |w_w| are smooth
  (they are T_s, w_w times the mode's sign), so the right-hand side is.
* Events: wheels stuck -> break-away when |d_w| - R_w rises through 0 (one
  function per direction); turning -> w_w reaches 0 (then sticks or
  reverses); the sign of T_s.  R_g = (1 - eta_g) i |T_s| is continuous
  through T_s = 0, so that switch leaves the right-hand side continuous
  (its Jacobian jumps there).
* Coupled: x = [transmission states (E_shaft included), drivetrain states];
  the transmission's tau_e is the function -T_s(x) of the state and the
  drivetrain's w_m is the transmission's w_s (0 while the shaft is stuck);
  the Jacobian is the two blocks plus the chain-rule terms through tau_e and
  w_m; the events and the event iteration are both subsystems' at once (the
  rates that decide ties include the other side's motion).
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reference as ref  # noqa: E402
from reference import (EPS, SHAFT, W, coulomb_decide, forced_coulomb,  # noqa: E402
                       sgn_eff, shaft_kind)

HERE = ref.HERE
DT_SCENARIOS = os.path.join(HERE, "..", "drivetrain_scenarios.json")
CP_SCENARIOS = os.path.join(HERE, "..", "coupled_scenarios.json")
G = 9.80665

# docs/Drivetrain.md "Parameters (defaults)"
DT_DEFAULTS = {
    "shaft_stiffness": 400.0,
    "shaft_damping": 2.0,
    "gear_ratio": 25.0,
    "gear_efficiency": 0.95,
    "wheel_radius": 0.3,
    "vehicle_mass": 2500.0,
    "wheel_inertia": 2.0,
    "rolling_resistance": 0.02,
    "brake_torque_max": 3000.0,
    "initial_vehicle_speed": 0.0,
}
DT_INPUTS = ["motor_speed", "road_grade", "brake_command"]
DT_INPUT_DEFAULTS = {"motor_speed": 0.0, "road_grade": 0.0, "brake_command": 0.0}
DT_COLUMNS = ["time", "torque_on_motor", "shaft_torque", "vehicle_speed",
              "wheel_speed", "gearbox_input_speed", "shaft_twist", "distance",
              "E_in", "E_damper", "E_gear", "E_rolling", "E_brake", "E_grade",
              "E_stored"]
TH, WW, DIST, EIN, EDAMP, EGEAR, EROLL, EBRAKE, EGRADE = range(9)
WHEEL, TSPOS = 0, 1


class Drivetrain:
    """docs/Drivetrain.md.  offset: where its states start in a larger state
    vector (the coupled system); wm_fn / wm_rate_fn: the motor speed and its
    rate as functions of that vector (None: the input motor_speed, piecewise
    constant)."""
    kind = "Drivetrain"

    def __init__(self, params, offset=0):
        p = dict(DT_DEFAULTS)
        for k, v in params.items():
            if k not in p:
                raise KeyError("unknown parameter %r of Drivetrain" % k)
            p[k] = v
        self.p = p
        self.k = p["shaft_stiffness"]
        self.c = p["shaft_damping"]
        self.i = p["gear_ratio"]
        self.eta = p["gear_efficiency"]
        self.r = p["wheel_radius"]
        self.m = p["vehicle_mass"]
        # J = wheel_inertia + m r^2, at the wheel axle
        self.J = p["wheel_inertia"] + self.m * self.r ** 2
        self.cr = p["rolling_resistance"]
        self.Tbmax = p["brake_torque_max"]
        self.v0 = p["initial_vehicle_speed"]
        self.o = offset
        self.nx = 9
        self.nominal = np.array([1.0, 10.0, 10.0] + [1e4] * 6)
        self.input_names = DT_INPUTS
        self.input_defaults = DT_INPUT_DEFAULTS
        self.columns = DT_COLUMNS
        self.peak_slots = []
        self.wm_fn = None
        self.wm_rate_fn = None

    # ---- inputs -----------------------------------------------------------
    def make_inputs(self, d):
        """(w_m, F_a, F_r, T_b): grade s = road_grade within [-1, 1], cos a = 1/sqrt(1+s^2),
        sin a = s cos a, F_a = m g sin a, F_r = c_r m g cos a;
        T_b = clamp(brake_command, 0, 1) T_bmax."""
        s = min(max(float(d["road_grade"]), -1.0), 1.0)  # its declared range
        ca = 1.0 / math.sqrt(1.0 + s * s)
        sa = s * ca
        b = min(max(float(d["brake_command"]), 0.0), 1.0)
        return (float(d.get("motor_speed", 0.0)), self.m * G * sa,
                self.cr * self.m * G * ca, b * self.Tbmax)

    def free(self, inp):
        """R_w identically 0 (docs/Drivetrain.md, Stiction): no mesh loss
        (eta_g = 1), no rolling resistance, no brake.  Moving wheels are then
        not watched; their mode takes the sign of w_w before inputs that may
        make something resist them take effect (align_free)."""
        return self.eta == 1.0 and inp[2] == 0.0 and inp[3] == 0.0

    def initial_state(self, inp):
        x = np.zeros(self.nx)
        x[WW] = self.v0 / self.r       # theta = 0, w_w = v0 / r
        return x

    def initial_modes(self):
        w0 = self.v0 / self.r
        return (0 if w0 == 0.0 else (1 if w0 > 0.0 else -1), True)

    def align_free(self, x, modes, inp):
        """Free wheels (R_w identically 0) are not watched: their direction
        mode takes the sign of w_w before new inputs take effect
        (docs/Drivetrain.md, Stiction)."""
        w = x[self.o + WW]
        if modes[WHEEL] != 0 and self.free(inp) and w != 0.0:
            return (1 if w > 0.0 else -1, modes[TSPOS])
        return modes

    def on_input_change(self, x, inp):
        pass

    def fix(self, x, modes):
        if modes[WHEEL] == 0:
            x[self.o + WW] = 0.0

    # ---- algebraic quantities ----------------------------------------------
    def wm(self, x, inp):
        return self.wm_fn(x) if self.wm_fn is not None else inp[0]

    def ww(self, x, modes):
        return 0.0 if modes[WHEEL] == 0 else x[self.o + WW]

    def Ts(self, x, wm, modes):
        """T_s = k theta + c (w_m - i w_w)."""
        return self.k * x[self.o + TH] + self.c * (wm - self.i * self.ww(x, modes))

    def wheel_terms(self, x, inp, modes, wm=None):
        """(T_s, d_w, R_w, R_g): d_w = i T_s - r F_a, R_w = R_g + r F_r + T_b,
        R_g = (1 - eta_g) i |T_s| (|T_s| by the sign mode)."""
        if wm is None:
            wm = self.wm(x, inp)
        Ts = self.Ts(x, wm, modes)
        # |T_s| by the sign mode while the wheels turn; while they are stuck
        # R_g acts on nothing but the break-away test, and the sign of T_s is
        # not tracked by events (a stuck vehicle's shaft torque may decay to
        # 0 through a chatter of crossings): abs() there
        if modes[WHEEL] == 0:
            aTs = abs(Ts)
        else:
            aTs = Ts if modes[TSPOS] else -Ts
        Rg = (1.0 - self.eta) * self.i * aTs
        Rw = Rg + self.r * inp[2] + inp[3]
        return Ts, self.i * Ts - self.r * inp[1], Rw, Rg

    def rhs(self, t, x, inp, modes):
        o = self.o
        wm = self.wm(x, inp)
        ww = self.ww(x, modes)
        Ts, dw, Rw, Rg = self.wheel_terms(x, inp, modes, wm)
        sg = modes[WHEEL]
        f = np.zeros(self.nx)
        f[TH] = wm - self.i * ww
        # J dw_w/dt = i T_s - r F_a - R_w sgn(w_w); stuck: 0
        f[WW] = 0.0 if sg == 0 else (dw - Rw * sg) / self.J
        aww = ww * sg
        v = wm - self.i * ww
        f[DIST] = self.r * ww
        f[EIN] = Ts * wm
        f[EDAMP] = self.c * v * v
        f[EGEAR] = Rg * aww
        f[EROLL] = self.r * inp[2] * aww
        f[EBRAKE] = inp[3] * aww
        f[EGRADE] = self.r * inp[1] * ww
        return f

    def jac_parts(self, x, inp, modes):
        """(J_dd, column d f / d w_m)."""
        wm = self.wm(x, inp)
        ww = self.ww(x, modes)
        Ts, dw, Rw, Rg = self.wheel_terms(x, inp, modes, wm)
        sg = modes[WHEEL]
        st = 1.0 if modes[TSPOS] else -1.0
        n = self.nx
        Jd = np.zeros((n, n))
        cw = np.zeros(n)
        moving = sg != 0
        # dT_s / d(theta, w_w, w_m)
        gT = np.zeros(n)
        gT[TH] = self.k
        if moving:
            gT[WW] = -self.c * self.i
        gTm = self.c
        v = wm - self.i * ww
        aww = ww * sg
        ge = (1.0 - self.eta) * self.i * st       # dR_g/dT_s
        if moving:
            Jd[TH, WW] = -self.i
        cw[TH] = 1.0
        if moving:
            a = (self.i - ge * sg) / self.J       # d(dw_w/dt)/dT_s
            Jd[WW] = a * gT
            cw[WW] = a * gTm
            Jd[DIST, WW] = self.r
        Jd[EIN] = wm * gT
        cw[EIN] = wm * gTm + Ts
        if moving:
            Jd[EDAMP, WW] = -2.0 * self.c * self.i * v
        cw[EDAMP] = 2.0 * self.c * v
        Jd[EGEAR] = ge * aww * gT
        cw[EGEAR] = ge * aww * gTm
        if moving:
            Jd[EGEAR, WW] += Rg * sg
            Jd[EROLL, WW] = self.r * inp[2] * sg
            Jd[EBRAKE, WW] = inp[3] * sg
            Jd[EGRADE, WW] = self.r * inp[1]
        return Jd, cw

    def jac(self, t, x, inp, modes):
        return self.jac_parts(x, inp, modes)[0]

    # ---- events -------------------------------------------------------------
    def wm_rate(self, x, dx):
        return self.wm_rate_fn(x, dx) if self.wm_rate_fn is not None else 0.0

    def rates(self, x, dx, inp, modes):
        """(dT_s/dt, dd_w/dt, dR_w/dt)."""
        o = self.o
        rT = self.k * dx[o + TH] + self.c * (self.wm_rate(x, dx) - self.i * dx[o + WW])
        if modes[WHEEL] == 0:
            st = 1.0 if self.Ts(x, self.wm(x, inp), modes) >= 0.0 else -1.0
        else:
            st = 1.0 if modes[TSPOS] else -1.0
        return rT, self.i * rT, (1.0 - self.eta) * self.i * st * rT

    def events_for(self, inp, modes):
        evs = []
        o = self.o

        def mk(g, direction, kind):
            pre = -direction * 1e-300

            def fun(t, x):
                v = g(x)
                return pre if v == 0.0 else v
            fun.terminal = True
            fun.direction = direction
            evs.append((kind, fun))

        sw = modes[WHEEL]
        if sw != 0 and self.free(inp):
            pass                # R_w = 0: the direction mode acts on nothing
        elif sw == 0:
            mk(lambda x: (lambda T, d, R, Rg: d - R)(*self.wheel_terms(x, inp, modes)),
               1.0, "wheel_breakaway")
            mk(lambda x: (lambda T, d, R, Rg: -d - R)(*self.wheel_terms(x, inp, modes)),
               1.0, "wheel_breakaway_backward")
        elif sw > 0:
            mk(lambda x: x[o + WW], -1.0, "wheel_stick")
        else:
            mk(lambda x: x[o + WW], 1.0, "wheel_stick_backward")
        if sw == 0:
            pass                # stuck: the sign of T_s acts on nothing
        elif modes[TSPOS]:
            mk(lambda x: self.Ts(x, self.wm(x, inp), modes), -1.0, "torque_negative")
        else:
            mk(lambda x: self.Ts(x, self.wm(x, inp), modes), 1.0, "torque_positive")
        return evs

    def event_g_and_rate(self, kind, x, dx, inp, modes):
        Ts, d, R, _ = self.wheel_terms(x, inp, modes)
        rT, rd, rR = self.rates(x, dx, inp, modes)
        if kind == "wheel_breakaway":
            return d - R, rd - rR
        if kind == "wheel_breakaway_backward":
            return -d - R, -rd - rR
        if kind.startswith("wheel_stick"):
            return x[self.o + WW], dx[self.o + WW]
        if kind.startswith("torque_"):
            return Ts, rT
        raise ValueError(kind)

    def owns(self, kind):
        return kind is not None and (kind.startswith("wheel_") or kind.startswith("torque_"))

    def apply_forced(self, t, x, inp, modes, forced):
        if forced.startswith("torque_"):
            val = forced == "torque_positive"
            if modes[TSPOS] != val:
                return (modes[WHEEL], val), [forced], TSPOS
            return modes, [], TSPOS
        Ts, d, R, _ = self.wheel_terms(x, inp, modes)
        new = forced_coulomb(modes[WHEEL], forced, d, R, abs(d) + abs(R))
        sw = []
        if new != modes[WHEEL]:
            sw.append(shaft_kind(modes[WHEEL], new, "wheel_"))
            if forced.startswith("wheel_stick"):
                x[self.o + WW] = 0.0
            modes = (new, modes[TSPOS])
        return modes, sw, WHEEL

    def decide(self, t, x, dx, inp, modes, fidx, plain):
        ts = max(1.0, abs(t))
        wm = self.wm(x, inp)
        Ts = self.Ts(x, wm, modes)
        rT, _, _ = self.rates(x, dx, inp, modes)
        refT = (abs(self.k * x[self.o + TH]) + abs(self.c * wm)
                + abs(self.c * self.i * self.ww(x, modes)))
        tol = 64.0 * EPS * (ts * abs(rT) + refT)
        sg = sgn_eff(Ts, 0.0 if (plain or fidx == TSPOS) else rT, tol)
        tsp = modes[TSPOS] if sg == 0 else sg > 0
        m2 = (modes[WHEEL], tsp)
        Ts, d, R, _ = self.wheel_terms(x, inp, m2, wm)
        _, rd, rR = self.rates(x, dx, inp, m2)
        new_w = coulomb_decide(modes[WHEEL], x[self.o + WW], dx[self.o + WW], d, R, 0.0,
                               rd, rR, ts, abs(d) + abs(self.r * inp[1]) + R + refT,
                               use_rates=not (plain or fidx == WHEEL),
                               keep_on_tie=(fidx == WHEEL), free=self.free(inp))
        return (new_w, tsp)

    def mode_kinds(self, old, new):
        kinds = []
        if new[WHEEL] != old[WHEEL]:
            kinds.append(shaft_kind(old[WHEEL], new[WHEEL], "wheel_"))
        if new[TSPOS] != old[TSPOS]:
            kinds.append("torque_positive" if new[TSPOS] else "torque_negative")
        return kinds

    def zero_on_switch(self, x, old, new):
        if new[WHEEL] != old[WHEEL] and old[WHEEL] != 0:
            x[self.o + WW] = 0.0

    def settle(self, t, x, inp, modes, forced=None):
        return ref.settle(self, t, x, inp, modes, forced)

    # ---- outputs --------------------------------------------------------------
    def stored(self, x):
        o = self.o
        return 0.5 * self.J * x[o + WW] ** 2 + 0.5 * self.k * x[o + TH] ** 2

    def outputs(self, t, x, inp, modes):
        o = self.o
        ww = self.ww(x, modes)
        Ts = self.Ts(x, self.wm(x, inp), modes)
        return [t, 0.0 - Ts, Ts, self.r * ww, ww, self.i * ww, x[o + TH], x[o + DIST],
                x[o + EIN], x[o + EDAMP], x[o + EGEAR], x[o + EROLL], x[o + EBRAKE],
                x[o + EGRADE], self.stored(x)]


class Coupled:
    """A transmission (docs/model.md; the digital one unless the scenario's
    "transmission" names HydrostaticTransmission) with the drivetrain on its
    shaft port, one ODE: tau_e = -T_s, w_m = w_s (docs/Drivetrain.md
    "Causality")."""
    kind = "Coupled"

    def __init__(self, params, transmission=ref.DIGITAL):
        if transmission not in (ref.DIGITAL, ref.HST):
            raise ValueError("transmission must be %s or %s, not %r" % (ref.DIGITAL, ref.HST, transmission))
        pt = {k: v for k, v in params.items() if k not in DT_DEFAULTS}
        pd = {k: v for k, v in params.items() if k in DT_DEFAULTS}
        self.t = ref.Model(pt, transmission, shaft_port=True)
        self.d = Drivetrain(pd, offset=self.t.nx)
        self.nt = self.t.nx
        self.nx = self.t.nx + self.d.nx
        self.nominal = np.concatenate([self.t.nominal, self.d.nominal])
        self.input_names = ([n for n in self.t.input_names if n != "external_torque"]
                            + ["road_grade", "brake_command"])
        self.input_defaults = {}
        self.columns = (self.t.columns + ["external_torque"]
                        + ["drivetrain." + c for c in self.d.columns[1:]])
        self.peak_slots = self.t.peak_slots
        self._mt, self._md = self.t.initial_modes(), self.d.initial_modes()
        self.t.tau_fn = lambda x, mt: 0.0 - self.d.Ts(x, self._wm(x), self._md)   # (0.0 -: no -0.0)
        self.t.tau_rate_fn = self._tau_rate
        self.d.wm_fn = self._wm
        self.d.wm_rate_fn = lambda x, dx: 0.0 if self._mt[SHAFT] == 0 else dx[W]

    def _wm(self, x):
        return 0.0 if self._mt[SHAFT] == 0 else x[W]

    def _tau_rate(self, x, dx, mt):
        return -self.d.rates(x, dx, None, self._md)[0]

    def _set(self, modes):
        self._mt, self._md = modes

    # ---- inputs ----------------------------------------------------------
    def make_inputs(self, d):
        return (self.t.make_inputs(dict(d, external_torque=0.0)),
                self.d.make_inputs(dict(d, motor_speed=0.0)))

    def initial_state(self, inp):
        return np.concatenate([self.t.initial_state(inp[0]), self.d.initial_state(inp[1])])

    def initial_modes(self):
        return (self.t.initial_modes(), self.d.initial_modes())

    def align_free(self, x, modes, inp):
        return (self.t.align_free(x, modes[0], inp[0]),
                self.d.align_free(x, modes[1], inp[1]))

    def on_input_change(self, x, inp):
        self.t.on_input_change(x, inp[0])

    def fix(self, x, modes):
        self.t.fix(x, modes[0])
        self.d.fix(x, modes[1])

    # ---- right-hand side -------------------------------------------------
    def rhs(self, t, x, inp, modes):
        self._set(modes)
        return np.concatenate([self.t.rhs(t, x, inp[0], modes[0]),
                               self.d.rhs(t, x, inp[1], modes[1])])

    def jac(self, t, x, inp, modes):
        self._set(modes)
        nt = self.nt
        J = np.zeros((self.nx, self.nx))
        J[:nt, :nt] = self.t.jac(t, x, inp[0], modes[0])
        Jd, cw = self.d.jac_parts(x, inp[1], modes[1])
        J[nt:, nt:] = Jd
        moving = modes[0][SHAFT] != 0
        if moving:                          # w_m = w_s
            J[nt:, W] += cw
        # tau_e = -T_s(theta, w_w, w_s)
        gtau = np.zeros(self.nx)
        gtau[nt + TH] = -self.d.k
        if modes[1][WHEEL] != 0:
            gtau[nt + WW] = self.d.c * self.d.i
        if moving:
            gtau[W] = -self.d.c
        J[:nt, :] += np.outer(self.t.dtau_column(x, inp[0], modes[0]), gtau)
        return J

    # ---- events ------------------------------------------------------------
    def events_for(self, inp, modes):
        evs = []
        for kind, fn in (self.t.events_for(inp[0], modes[0])
                         + self.d.events_for(inp[1], modes[1])):
            def g(t, x, fn=fn):
                self._set(modes)
                return fn(t, x)
            g.terminal, g.direction = fn.terminal, fn.direction
            evs.append((kind, g))
        return evs

    def event_g_and_rate(self, kind, x, dx, inp, modes):
        self._set(modes)
        if self.d.owns(kind):
            return self.d.event_g_and_rate(kind, x, dx, inp[1], modes[1])
        return self.t.event_g_and_rate(kind, x, dx, inp[0], modes[0])

    def apply_forced(self, t, x, inp, modes, forced):
        self._set(modes)
        if self.d.owns(forced):
            md, sw, f = self.d.apply_forced(t, x, inp[1], modes[1], forced)
            return (modes[0], md), sw, ("d", f)
        mt, sw, f = self.t.apply_forced(t, x, inp[0], modes[0], forced)
        return (mt, modes[1]), sw, ("t", f)

    def decide(self, t, x, dx, inp, modes, fidx, plain):
        self._set(modes)
        ft = fidx[1] if fidx is not None and fidx[0] == "t" else None
        fd = fidx[1] if fidx is not None and fidx[0] == "d" else None
        mt = self.t.decide(t, x, dx, inp[0], modes[0], ft, plain)
        md = self.d.decide(t, x, dx, inp[1], modes[1], fd, plain)
        return (mt, md)

    def mode_kinds(self, old, new):
        return self.t.mode_kinds(old[0], new[0]) + self.d.mode_kinds(old[1], new[1])

    def zero_on_switch(self, x, old, new):
        self.t.zero_on_switch(x, old[0], new[0])
        self.d.zero_on_switch(x, old[1], new[1])

    def settle(self, t, x, inp, modes, forced=None):
        return ref.settle(self, t, x, inp, modes, forced)

    # ---- outputs -------------------------------------------------------------
    def outputs(self, t, x, inp, modes):
        self._set(modes)
        return (self.t.outputs(t, x, inp[0], modes[0])
                + [self.t.tau(x, inp[0], modes[0])]
                + self.d.outputs(t, x, inp[1], modes[1])[1:])


# --------------------------------------------------------------------------
# Balances
# --------------------------------------------------------------------------
def dt_balance(out, columns, prefix=""):
    """docs/Drivetrain.md: E_in = E_damper + E_gear + E_rolling + E_brake +
    E_grade + E_stored(t) - E_stored(0)."""
    c = {n: i for i, n in enumerate(columns)}

    def col(n):
        return out[:, c[prefix + n]]
    D = col("E_in") - (col("E_damper") + col("E_gear") + col("E_rolling") + col("E_brake")
                       + col("E_grade") + col("E_stored") - col("E_stored")[0])
    scale = np.max(np.abs(col("E_in")) + np.abs(col("E_grade")) + np.abs(col("E_stored")))
    d = float(np.max(np.abs(D)))
    return d, d / scale if scale > 0 else 0.0


def coupled_balances(out, columns):
    tb = ref.balance_defect(out, columns)
    db = dt_balance(out, columns, "drivetrain.")
    c = {n: i for i, n in enumerate(columns)}
    link = float(np.max(np.abs(out[:, c["E_shaft"]] - out[:, c["drivetrain.E_in"]])))
    return tb, db, link


# --------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------
def system_of(scn):
    if scn.get("model") == "Drivetrain":
        return Drivetrain(scn.get("parameters", {}))
    if scn.get("model") == "Coupled":
        return Coupled(scn.get("parameters", {}), scn.get("transmission", ref.DIGITAL))
    raise ValueError("scenario %r: model must be Drivetrain or Coupled" % scn["name"])


def sim(scn, dt, rtol=1e-10, sampling="exact"):
    return ref.simulate(scn, dt, rtol, sampling, system=system_of(scn))


def run_file(path, csv_prefix, evname, names, rtol, outdir):
    doc = ref.load_scenarios(path)
    dt = doc["dt"]
    allev = {}
    evpath = os.path.join(outdir, evname)
    if names and os.path.exists(evpath):
        with open(evpath) as fh:
            allev = json.load(fh)
    ran = False
    for scn in doc["scenarios"]:
        if names and scn["name"] not in names:
            continue
        ran = True
        t0 = time.time()
        system = system_of(scn)
        out, st = ref.simulate(scn, dt, rtol, "exact", system=system)
        el = time.time() - t0
        evs = ", ".join("%s %d" % kv for kv in sorted(st.events.items()))
        print("%-26s %7.1f s  segments %4d  events: %s" % (scn["name"], el, st.segments,
                                                          evs or "none"))
        if isinstance(system, Coupled):
            (ta, tr), (da, dr), link = coupled_balances(out, system.columns)
            print("%-26s  transmission balance %.3e J (rel %.3e); drivetrain balance "
                  "%.3e J (rel %.3e); E_shaft - E_in %.3e J" % ("", ta, tr, da, dr, link))
        else:
            da, dr = dt_balance(out, system.columns)
            print("%-26s  drivetrain balance defect max %.3e J (rel %.3e)" % ("", da, dr))
        print("%-26s  solve_ivp calls %d, nfev %d, njev %d, zero-length %d"
              % ("", st.solve_calls, st.nfev, st.njev, st.zero_length))
        sys.stdout.flush()
        ref.write_csv(os.path.join(outdir, csv_prefix + scn["name"] + ".csv"), out,
                      system.columns)
        allev[scn["name"]] = st.event_list
    if ran:
        with open(evpath, "w") as fh:
            json.dump(allev, fh, indent=1)


# --------------------------------------------------------------------------
# Self-checks
# --------------------------------------------------------------------------
def check():
    rng = np.random.default_rng(7)
    ok = True
    worst = 0.0
    # drivetrain alone: Jacobian (incl. the w_m column) and power balance
    for params in ({}, {"gear_efficiency": 0.9, "shaft_damping": 5.0}):
        m = Drivetrain(params)
        for trial in range(30):
            x = np.zeros(m.nx)
            x[TH] = rng.uniform(-0.5, 0.5)
            x[WW] = rng.uniform(-8, 8)
            x[2:] = rng.uniform(0, 1e4, m.nx - 2)
            inp = m.make_inputs({"motor_speed": rng.uniform(-150, 150),
                                 "road_grade": rng.uniform(-0.3, 0.3),
                                 "brake_command": rng.uniform(0, 1)})
            for modes in [(w, s) for w in (0, 1, -1) for s in (True, False)]:
                e, where = ref.fd_jacobian_error(m, x, inp, modes)
                worst = max(worst, e)
                if e > 1e-6:
                    ok = False
                    print("drivetrain Jacobian mismatch modes %s at %s" % (modes, where))
                # d f / d w_m by differences
                _, cw = m.jac_parts(x, inp, modes)
                h = 1e-3
                fp = m.rhs(0, x, (inp[0] + h,) + inp[1:], modes)
                fm = m.rhs(0, x, (inp[0] - h,) + inp[1:], modes)
                cn = (fp - fm) / (2 * h)
                e2 = float(np.max(np.abs(cn - cw)) / (np.max(np.abs(cw)) + 1e-30))
                worst = max(worst, e2)
                if e2 > 1e-6:
                    ok = False
                    print("drivetrain d/dw_m mismatch modes %s: %s vs %s" % (modes, cw, cn))
                f = m.rhs(0, x, inp, modes)
                xs = x.copy()
                m.fix(xs, modes)
                dEst = m.J * xs[WW] * f[WW] + m.k * x[TH] * f[TH]
                bal = f[EIN] - (f[EDAMP] + f[EGEAR] + f[EROLL] + f[EBRAKE] + f[EGRADE] + dEst)
                mag = abs(f[EIN]) + abs(f[EGRADE]) + abs(dEst) + abs(f[EBRAKE]) + 1e-30
                if abs(bal) > 1e-12 * mag:
                    ok = False
                    print("drivetrain power balance mismatch", modes, bal, mag)
    print("drivetrain: Jacobian vs central differences, max row-relative error %.2e"
          % worst)
    # coupled: Jacobian and the overall power balance
    worst = 0.0
    for kind, params in ((ref.DIGITAL, {}), (ref.DIGITAL, {"motor_losses": True, "relief_opening_lag": True}),
                         (ref.HST, {"pump_losses": True, "motor_losses": True})):
        m = Coupled(params, kind)
        nt = m.nt
        for trial in range(6):
            x = np.zeros(m.nx)
            x[ref.PP] = rng.uniform(-1e5, 2.2e7)
            x[ref.PS] = x[ref.PP] + rng.uniform(-3e6, 3e6)
            while min(abs(abs(v) - 1e4) for v in (x[0] - x[1], x[0], x[1])) < 50.0:
                x[ref.PS] += 137.0
            x[W] = rng.uniform(-150, 150)
            x[ref.QZ] = rng.uniform(0, 1e-3)
            x[ref.Y0:ref.Y0 + m.t.ny] = rng.uniform(0, 1, m.t.ny)
            x[nt + TH] = rng.uniform(-0.5, 0.5)
            x[nt + WW] = rng.uniform(-8, 8)
            command = ({"displacement_command": rng.uniform(0, 1)} if kind == ref.HST else
                       {"pump1_on": True, "pump2_on": False, "pump3_on": True, "pump4_on": True})
            inp = m.make_inputs({**command, "pump_speed": rng.uniform(0, 160),
                                 "valve_opening": rng.uniform(0, 1),
                                 "load_torque": rng.uniform(0, 60),
                                 "road_grade": rng.uniform(-0.3, 0.3),
                                 "brake_command": rng.uniform(0, 1)})
            for mt in [(s,) + tuple(bool(b >> k & 1) for k in range(3))
                       for s in (0, 1, -1) for b in (0, 5)]:
                for md in ((0, True), (1, False), (-1, True)):
                    modes = (mt, md)
                    if m.t.opening_lag:
                        m._set(modes)
                        drive = m.t.Kz * (x[0] - m.t.po) if mt[1] else 0.0
                        if abs(drive - x[ref.QZ]) < 1e-6:
                            continue
                    steps = [1e-4 * max(abs(x[j]), m.nominal[j] * 1e-3) for j in range(m.nx)]
                    steps[0] = min(steps[0], 1.0)
                    steps[1] = min(steps[1], 1.0)
                    e, where = ref.fd_jacobian_error(m, x, inp, modes, steps=steps)
                    worst = max(worst, e)
                    if e > 1e-6:
                        ok = False
                        print("coupled Jacobian mismatch %s %s modes %s at %s" % (kind, params, modes, where))
                    f = m.rhs(0, x, inp, modes)
                    xs = x.copy()
                    m.fix(xs, modes)
                    ie = m.t.ie
                    dEt = (m.t.I * xs[W] * f[W] + m.t.Cp * x[0] * f[0] + m.t.Cs * x[1] * f[1])
                    dEd = m.d.J * xs[nt + WW] * f[nt + WW] + m.d.k * x[nt + TH] * f[nt + TH]

                    def g(n):
                        return f[ie[n]] if n in ie else 0.0
                    lhs = g("E_pump") + g("E_makeup")
                    rhs = (g("E_load") + g("E_relief") + g("E_valve") + g("E_leakage")
                           + g("E_friction") + g("E_motor_friction") + dEt + dEd
                           + f[nt + EDAMP] + f[nt + EGEAR] + f[nt + EROLL] + f[nt + EBRAKE]
                           + f[nt + EGRADE])
                    mag = abs(g("E_pump")) + abs(g("E_valve")) + abs(f[nt + EIN]) + abs(dEt) + abs(dEd) + 1e-30
                    link = g("E_shaft") - f[nt + EIN]
                    if abs(lhs - rhs) > 1e-12 * mag or abs(link) > 1e-12 * mag:
                        ok = False
                        print("coupled power balance mismatch", modes, lhs - rhs, link, mag)
    print("coupled: Jacobian (with the chain rule through tau_e = -T_s and w_m = w_s) vs "
          "central differences, max row-relative error %.2e" % worst)
    # every scenario names known inputs and parameters
    for path in (DT_SCENARIOS, CP_SCENARIOS):
        for scn in ref.load_scenarios(path)["scenarios"]:
            try:
                ref.check_input_names(scn, system_of(scn))
                for ch in scn.get("changes", []):
                    t = ch["t"]
                    if abs(round(t / 0.02) * 0.02 - t) > 1e-9:
                        print("scenario %s: change at %r not a multiple of 0.02 s"
                              % (scn["name"], t))
            except (KeyError, ValueError) as e:
                ok = False
                print("scenario %s: %s" % (scn["name"], e))
    print("SELF-CHECK", "PASSED" if ok else "FAILED")
    return ok


def convergence(names):
    for path in (DT_SCENARIOS, CP_SCENARIOS):
        doc = ref.load_scenarios(path)
        for scn in doc["scenarios"]:
            if names and scn["name"] not in names:
                continue
            ref.convergence_table(scn["name"], scn, doc["dt"], sim, system_of(scn).columns)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="+", metavar="NAME")
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument("--check", action="store_true")
    ap.add_argument("--convergence", action="store_true")
    ap.add_argument("--outdir", default=HERE)
    a = ap.parse_args()
    if a.only:
        known = [scn["name"] for path in (DT_SCENARIOS, CP_SCENARIOS)
                 for scn in ref.load_scenarios(path)["scenarios"]]
        for n in a.only:
            if n not in known:
                raise SystemExit("unknown scenario %r (known: %s)" % (n, ", ".join(known)))
    if a.check:
        if a.only:
            # The self-checks are of the equations, not of scenarios.
            ap.error("--check runs the self-checks of every model; it takes no --only")
        sys.exit(0 if check() else 1)
    if a.convergence:
        convergence(a.only)
        return
    t0 = time.time()
    os.makedirs(a.outdir, exist_ok=True)
    run_file(DT_SCENARIOS, "drivetrain_", "drivetrain_events.json", a.only, a.rtol, a.outdir)
    run_file(CP_SCENARIOS, "", "coupled_events.json", a.only, a.rtol, a.outdir)
    print("total %.1f s" % (time.time() - t0))


if __name__ == "__main__":
    main()
