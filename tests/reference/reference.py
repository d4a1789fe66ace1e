#!/usr/bin/env python3
"""Independent reference implementation (test oracle) of the two
hydrostatic transmission models: the "digital" one of docs/model.md
(DigitalHydrostaticTransmission, four switched gear pumps) and
the variable-displacement one of docs/HydrostaticTransmission.md and
docs/model.md §8 (HydrostaticTransmission).  A scenario's optional "model"
field selects the model (default DigitalHydrostaticTransmission).

Written from the physics contract (version 2, restated in docs/model.md),
docs/HydrostaticTransmission.md, tests/scenarios.json and
tests/input_ramp_scenarios.json (ramps linear in time rather than held
between their samples; class LinearRamps) only; it shares no
code with the Rust FMUs.  tests/reference/drivetrain.py builds on it (the
drivetrain of docs/Drivetrain.md, alone and coupled to the shaft port).

Environment used to produce the committed CSVs (see requirements.txt):
    Python 3.11.7, numpy 2.4.6, scipy 1.17.1
    (python3 -m venv /tmp/refvenv && /tmp/refvenv/bin/pip install -r requirements.txt)

Usage (from the repository root):
    python tests/reference/reference.py                 # all scenarios
    python tests/reference/reference.py --only startup  # some scenarios
    python tests/reference/reference.py --rtol 1e-10    # tolerance (default)
    python tests/reference/reference.py --check         # self-checks (Jacobian vs FD, ...)
    python tests/reference/reference.py --convergence   # rtol 1e-8 / 1e-10 / 1e-11 study
    python tests/reference/reference.py --convergence --only overrun losses_startup
    python tests/reference/reference.py --only startup --outdir /tmp/x  # write elsewhere

Method
------
* States x = [p_p, p_s, w_s, Q_z (or z), y_1..y_4, E_pump, E_load, E_relief,
  E_valve, E_leakage, E_friction, E_makeup, then the quadratures of the
  features a scenario uses: E_shaft (it sets external_torque),
  E_motor_friction (motor_losses), E_pump_friction and E_idle (pump_losses),
  E_motor_loss and E_inverter_loss (drive_losses, inverter)]; the energies
  are quadratures integrated with the same solver (solve_ivp, Radau,
  analytic Jacobian).  A quadrature of a feature that is off would be 0
  throughout and is not integrated, so a scenario without the new features
  has exactly the state vector (and so the steps and the CSV values) of
  contract version 1.
* Discrete modes (shaft, relief_open, makeup_p, makeup_s); shaft is the
  direction mode of docs/model.md §5: 0 stuck, +1 forwards, -1 backwards.
  Inside a segment the right-hand side depends on the mode, not on the sign
  of the state, so it is smooth (apart from the C1 joint of f at
  |dp| = dp_t): sgn(w_s) is the shaft mode, |p_s| in the motor's Coulomb
  friction and |p_p| in the pumps' friction are signed by the make-up modes
  (p < 0 exactly while a line's make-up valve draws), max(p_p, 0) of §6.3
  likewise.  Switching surfaces are located with terminal solve_ivp events,
  the event time is then polished by Newton iterations on an exact
  (non-interpolated) re-integration from the start of the step that
  contained it, and the integration restarts from the event state with the
  new modes.  After every event and every input change all modes are
  re-evaluated at the same instant until none changes (event iteration); the
  switch of the event that fired is applied first.  A switching function
  within a few ulps of zero is decided by the sign of its time derivative
  (so a located event leads to the mode on the far side), and an event
  function that sits at exactly 0 (e.g. p_p = 0 with all pumps idle from
  t = 0) is not taken as a crossing.
* Shaft (§5, §11): I dw_s/dt = q_s p_s + tau_e - R sgn(w_s) - R_0 w_s with
  R = M (+ R_m of §9.5) and d = q_s p_s + tau_e.  Stuck (w_s = 0 exactly,
  dw_s/dt = 0): break-away events when d - R or -d - R rises through 0
  (forwards / backwards).  Turning: an event when w_s reaches 0; there the
  shaft sticks if |d| <= R, else goes on through zero in the direction of d
  (the mode flips; w_s := 0 at the located zero either way).  Recorded
  kinds: breakaway, breakaway_backward, stick, reverse_backward,
  reverse_forward.  E_load = M |w_s|, E_shaft = -tau_e w_s,
  E_motor_friction = R_m |w_s|; efficiency = (E_load + E_shaft) / E_pump.
* Relief valve (§6): closed/open at p_p = p_o.  Inertial: T_z dQ_z/dt =
  K_z (p_p - p_o)[open] - Q_z; non-inertial or T_z = 0: Q_z = K_z (p_p -
  p_o)[open], algebraic.  Opening lag (§6.3, relief_opening_lag): the state
  is the opening z, T dz/dt = K_z (p_p - p_o)[open] - z with T = T_z while
  opening (drive >= z) and T_c = relief_closing_time_constant (0: T_z) while
  closing (no event: the rate is 0 where they meet), Q_z = z f(p_p) /
  sqrt(p_o) (0 while the pump line's make-up valve draws); non-inertial:
  z = K_z (p_p - p_o)[open].  Make-up valve of each line active while its
  pressure is below 0.
* Loss models (§9, each off by default): the gear pumps' slip replaces G_p
  (y_i C_s,g q_i p_p / mu), their friction and the idling pumps' unloading
  valve drop and drag enter E_pump_friction / E_idle only (the pump speed is
  imposed); the axial piston pump's slip and friction likewise; the motor's
  slip replaces G_s, its viscous term R_0, its Coulomb term joins R; the
  electric motor map and the inverter (n, tau clamped into the map's range)
  give E_motor_loss, E_inverter_loss and electric_power.
  E_pump_shaft = E_pump + E_pump_friction + E_idle, E_electric = E_pump_shaft
  + E_motor_loss + E_inverter_loss, wire_efficiency = (E_load + E_shaft) /
  E_electric.
* Peak pressures (§10a): row k of pump_pressure_peak / motor_pressure_peak
  holds the largest p_p / p_s of the continuous solution over (t_{k-1}, t_k]:
  the row's end points, every event state inside, and every interior
  maximum, found as a non-terminal solve_ivp event (dp/dt crossing 0 from +
  to -) and polished by Newton on dp/dt (rate (J f)_j) by exact
  re-integration from the start of its step; row 0 the initial pressures.
* Valve positions y_i are states (T_v dy_i/dt = s_i - y_i); with
  switching_time_constant = 0 they are held at y_i = s_i, set at every input
  change.
* HydrostaticTransmission: the one swash-plate position y_d takes the place
  of y_1..y_4 (states x = [p_p, p_s, w_s, Q_z, y_d, E_...]), with
  T_d dy_d/dt = s - y_d, s = clamp(displacement_command, 0, 1)
  (displacement_time_constant = 0: y_d = s, set at every input change),
  Q_p = w_p D_max y_d, pump_torque = p_p D_max y_d, and its own defaults
  (max_displacement, displacement_time_constant, pump_leakage 2.7e-12, the
  piston pump's loss coefficients).  Everything downstream of the pump is
  shared.  Its CSVs have the same columns except that "yd" replaces
  "y1".."y4".
* Inputs: a change at t_k is in force from t_k; each change (and every ramp
  sample) starts a new segment, and the outputs written at t_k use the inputs
  of t_k and the state at t_k.  external_torque absent from a scenario is 0.
* Balances (§10), printed per scenario: E_pump + E_makeup = E_load + E_shaft
  + E_relief + E_valve + E_leakage + E_friction + E_motor_friction
  + E_stored(t) - E_stored(0) (exact for the continuous solution: the defect
  is the integration error), and the pump shaft / wire sums (exact by
  definition, to rounding).  --check verifies the pointwise power balance of
  the right-hand side, the pump shaft and wire powers against the outputs,
  and the Jacobian against differences for every variant and mode.
* CSV columns: those of contract version 1 in their order, then E_shaft,
  E_motor_friction, E_pump_friction, E_idle, E_motor_loss, E_inverter_loss,
  E_pump_shaft, E_electric, pump_shaft_torque, electric_power,
  wire_efficiency, pump_pressure_peak, motor_pressure_peak.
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
# Scenarios whose ramps are linear in time ("linear_ramps": an importer
# passes their slopes by fmi2SetRealInputDerivatives): their own file, so
# that the tests that feed every scenario of scenarios.json as a staircase
# do not meet them.
RAMP_SCENARIOS = os.path.join(HERE, "..", "input_ramp_scenarios.json")
EPS = np.finfo(float).eps

# --------------------------------------------------------------------------
# Parameters (docs/model.md §14: the paper's data; §6.3, §9); displacements
# are the exact cm3/rev / (2 pi) conversions of 2, 4, 8, 16 cm3/rev.
# --------------------------------------------------------------------------
TWO_PI = 2.0 * math.pi
# docs/model.md §9.6: w_n = 1475 rpm, written "154.46 rad/s" there; taken as
# the exact conversion (the pump_speed start value, 154.46163880).
RPM_1475 = 1475.0 * TWO_PI / 60.0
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
    # §6.3 relief valve with opening lag
    "relief_opening_lag": False,
    "relief_closing_time_constant": 0.0,
    # §9.1 oil
    "oil_viscosity": 0.040,
    # §9.2, §9.3 gear pumps (digital FMU)
    "pump_losses": False,
    "gear_pump_slip": 4.524e-8,
    "gear_pump_coulomb": 0.05,
    "gear_pump_viscous": 1.0e5,
    "gear_pump_drag_pressure": 1e5,
    "unloading_valve_pressure_drop": 5e5,
    "unloading_valve_rated_flow": 5e-4,
    # §9.5 hydraulic motor
    "motor_losses": False,
    "motor_slip": 4.538e-8,
    "motor_viscous": 1.576e5,
    "motor_coulomb": 0.04,
    "motor_drag_pressure": 2e5,
    # §9.6 electric motor and inverter
    "drive_losses": False,
    "inverter": False,
    "emotor_rated_power": 11e3,
    "emotor_rated_speed": RPM_1475,
    "emotor_rated_efficiency": 0.914,
    "emotor_stator_copper_share": 0.35,
    "emotor_rotor_copper_share": 0.20,
    "emotor_iron_share": 0.22,
    "emotor_friction_share": 0.08,
    "emotor_magnetizing_current": 0.4,
    "inverter_efficiency": 0.975,
    "inverter_fixed_loss_share": 0.1,
    "inverter_linear_loss_share": 0.45,
}
GEAR_PUMP_PARAMS = ("gear_pump_slip", "gear_pump_coulomb", "gear_pump_viscous",
                    "gear_pump_drag_pressure", "unloading_valve_pressure_drop",
                    "unloading_valve_rated_flow")
INPUT_NAMES = ["pump1_on", "pump2_on", "pump3_on", "pump4_on",
               "pump_speed", "valve_opening", "load_torque", "external_torque"]
# inputs a scenario may leave out (the shaft port's external_torque,
# start 0, docs/model.md §5; the scenarios written before the shaft port have none)
INPUT_DEFAULTS = {"external_torque": 0.0}

# The variable-displacement pump (docs/HydrostaticTransmission.md): no
# pump1..4_displacement, no switching_time_constant; max_displacement =
# 30 cm3/rev, displacement_time_constant, and its own pump_leakage default;
# the axial piston pump's loss coefficients (docs/model.md §9.4) instead of
# the gear pumps'.
DIGITAL = "DigitalHydrostaticTransmission"
HST = "HydrostaticTransmission"
HST_DEFAULTS = {k: v for k, v in DEFAULTS.items()
                if not re.fullmatch(r"pump\d_displacement", k)
                and k != "switching_time_constant" and k not in GEAR_PUMP_PARAMS}
HST_DEFAULTS.update({
    "max_displacement": 4.7746482927568605e-6,
    "displacement_time_constant": 0.05,
    "pump_leakage": 2.7e-12,
    "piston_pump_slip": 2.262e-8,
    "piston_pump_coulomb_fixed": 0.01,
    "piston_pump_coulomb_stroke": 0.03,
    "piston_pump_viscous": 5e4,
    "piston_pump_drag_pressure": 1e5,
})
HST_INPUT_NAMES = ["displacement_command", "pump_speed", "valve_opening",
                   "load_torque", "external_torque"]
MODELS = {DIGITAL: (DEFAULTS, INPUT_NAMES), HST: (HST_DEFAULTS, HST_INPUT_NAMES)}

# state indices: p_p, p_s, w_s, Q_z (or the opening z of §6.3), then the ny
# actuator positions (digital: y_1..y_4, HydrostaticTransmission: y_d) at
# Y0 .. Y0+ny-1, then the energy quadratures from E0 = Y0 + ny on: the seven
# of the paper's model always, then only those of the features a scenario
# uses (see Model.energies).  A model's E0, nx, energy indices and nominal
# scales are attributes of the Model.
PP, PS, W, QZ, Y0 = 0, 1, 2, 3, 4
BASE_ENERGIES = ["E_pump", "E_load", "E_relief", "E_valve", "E_leakage",
                 "E_friction", "E_makeup"]
NE = len(BASE_ENERGIES)

OUT_COLUMNS = ["time", "pump_pressure", "motor_pressure", "motor_speed",
               "relief_flow", "pump_flow", "valve_flow", "pump_torque",
               "motor_torque", "E_pump", "E_load", "E_relief", "E_valve",
               "E_leakage", "E_friction", "E_makeup", "E_stored", "efficiency"]
# appended after the columns of contract version 1 (so that those keep their
# places): the shaft port, the loss models, the peak pressures
NEW_COLUMNS = ["E_shaft", "E_motor_friction", "E_pump_friction", "E_idle",
               "E_motor_loss", "E_inverter_loss", "E_pump_shaft", "E_electric",
               "pump_shaft_torque", "electric_power", "wire_efficiency",
               "pump_pressure_peak", "motor_pressure_peak"]
COLUMNS = OUT_COLUMNS + ["y1", "y2", "y3", "y4"] + NEW_COLUMNS   # digital model
HST_COLUMNS = OUT_COLUMNS + ["yd"] + NEW_COLUMNS                 # HydrostaticTransmission


def scenario_model(scn):
    m = scn.get("model", DIGITAL)
    if m not in MODELS:
        raise ValueError("scenario %r: unknown model %r (known: %s)"
                         % (scn.get("name"), m, ", ".join(MODELS)))
    return m


def scenario_uses(scn, name):
    """Does the scenario set input `name` anywhere?"""
    return (name in scn.get("inputs", {})
            or any(name in ch["inputs"] for ch in scn.get("changes", []))
            or any(r["input"] == name for r in scn.get("ramps", [])))


# modes: (shaft, relief_open, makeup_p_active, makeup_s_active); shaft is the
# direction mode of docs/model.md §5: 0 stuck, +1 turning forwards, -1 backwards
SHAFT, RELIEF, MUP, MUS = range(4)
MODE_KINDS = {  # (mode index, new value) -> event kind (the shaft: see shaft_kind)
    (RELIEF, True): "relief_open", (RELIEF, False): "relief_close",
    (MUP, True): "makeup_p_on", (MUP, False): "makeup_p_off",
    (MUS, True): "makeup_s_on", (MUS, False): "makeup_s_off",
}
# located events of a Coulomb/stiction direction mode and what they force
# first (the event iteration then decides, see coulomb_decide):
#   "breakaway"          stuck -> forwards      (|d| - R rising through 0, d > 0)
#   "breakaway_backward" stuck -> backwards     (|d| - R rising through 0, d < 0)
#   "stick"              forwards, w reaches 0  (sticks or reverses)
#   "stick_backward"     backwards, w reaches 0 (sticks or reverses)
# recorded switch kinds: breakaway, breakaway_backward, stick,
# reverse_backward (forwards -> backwards through 0), reverse_forward.


def shaft_kind(old, new, prefix=""):
    if old == 0:
        return prefix + ("breakaway" if new > 0 else "breakaway_backward")
    if new == 0:
        return prefix + "stick"
    return prefix + ("reverse_backward" if new < 0 else "reverse_forward")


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


def coulomb_decide(mode, v, vdot, d, R, visc, rate_d, rate_R, ts, ref,
                   use_rates, keep_on_tie, free=False):
    """Stiction with a direction mode, in both directions (docs/model.md §5;
    docs/Drivetrain.md "Stiction", the same law for the wheels):

        J dv/dt = d - R sgn(v) - visc v,   R >= 0,

    sgn(v) being the mode (0 stuck, +1, -1).  A stuck body (v = 0,
    dv/dt = 0) stays stuck while |d| <= R and breaks away in the direction of
    d when |d| exceeds R; a moving one that is at v = 0 goes on if it is
    accelerated onwards, reverses if d drives it back beyond R, and sticks
    otherwise.  rate_d, rate_R: time derivatives of d and R, used (when
    use_rates) to decide a tie |g| <= tol; ref: the size of the terms of g
    (for the tolerance).  keep_on_tie: a forced break-away is kept on a
    tie.  free: R is identically 0 (no load, no Coulomb friction): a moving
    body then never sticks (|d| <= 0 has no extent) and its direction mode
    acts on nothing, so it is kept as it is (no event locates the zero
    crossings of v, which would chatter as a free body's speed decays to 0);
    before inputs that may make R > 0 take effect, the system's align_free
    gives it the sign of v.
    Returns the new mode."""
    def tol(gd):
        return 64.0 * EPS * (ts * abs(gd) + abs(ref))
    if mode != 0 and free:
        return mode
    vt = 64.0 * EPS * ts * abs(vdot)
    if mode > 0 and v < -vt:
        mode = -1
    elif mode < 0 and v > vt:
        mode = 1
    rf = rate_d - rate_R            # rate of  d - R  (forwards)
    rb = -rate_d - rate_R           # rate of -d - R  (backwards)
    if mode == 0:
        if sgn_eff(d - R, rf if use_rates else 0.0, tol(rf)) > 0:
            return 1
        if sgn_eff(-d - R, rb if use_rates else 0.0, tol(rb)) > 0:
            return -1
        return 0
    if mode > 0:
        if v > 64.0 * EPS * ts * abs(vdot):
            return 1
        sg = sgn_eff(d - R - visc * v, rf if use_rates else 0.0, tol(rf))
        if sg > 0 or (sg == 0 and keep_on_tie):
            return 1
        if sgn_eff(-d - R, rb if use_rates else 0.0, tol(rb)) > 0:
            return -1
        return 0
    if v < -64.0 * EPS * ts * abs(vdot):
        return -1
    sg = sgn_eff(-d - R - visc * v, rb if use_rates else 0.0, tol(rb))
    if sg > 0 or (sg == 0 and keep_on_tie):
        return -1
    if sgn_eff(d - R, rf if use_rates else 0.0, tol(rf)) > 0:
        return 1
    return 0


def forced_coulomb(mode, kind, d, R, ref):
    """The mode a located stiction event leads to first: a break-away to its
    direction; a moving body reaching v = 0 reverses when d drives it back
    beyond R by more than the tolerance (sign of -d - R, resp. d - R), and
    sticks otherwise (a tie sticks; coulomb_decide may still release it)."""
    tol = 64.0 * EPS * abs(ref)
    if kind.endswith("breakaway"):
        return 1
    if kind.endswith("breakaway_backward"):
        return -1
    if kind.endswith("stick"):          # was forwards
        return -1 if -d - R > tol else 0
    if kind.endswith("stick_backward"):
        return 1 if d - R > tol else 0
    raise ValueError(kind)


class Model:
    """The transmission (either FMU).  shaft_port: integrate E_shaft (the
    scenario drives external_torque, or the shaft is coupled)."""

    def __init__(self, params, kind=DIGITAL, shaft_port=False):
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
        # an inertial valve with T_z = 0 is the non-inertial one (§6.2, §6.3)
        self.inertial = bool(p["relief_inertial"]) and self.Tz > 0.0
        # §6.3: the lag on the opening z, orifice law for the flow;
        # closing time constant T_c, 0 meaning T_z
        self.opening_lag = bool(p["relief_opening_lag"])
        Tc = p["relief_closing_time_constant"]
        self.Tc = Tc if Tc > 0.0 else self.Tz
        self.sqpo = math.sqrt(self.po)
        self.dpt = p["laminar_pressure"]
        self.Gmu = p["makeup_conductance"]
        self.sqdpt = math.sqrt(self.dpt)
        # §9 loss models
        mu = p["oil_viscosity"]
        self.mu = mu
        self.pump_losses = bool(p["pump_losses"])
        self.motor_losses = bool(p["motor_losses"])
        self.drive_losses = bool(p["drive_losses"])
        self.inverter = bool(p["inverter"]) and self.drive_losses
        if kind == HST:
            # §9.4 axial piston pump: Q_Lp = C_s,a D_max p_p / mu;
            # T_f = D_max ((C_f0 + C_fb beta) |p_p| + C_v,a mu w_p + p_c,a)
            self.Gpa = p["piston_pump_slip"] * self.q[0] / mu
            self.Cf0 = p["piston_pump_coulomb_fixed"]
            self.Cfb = p["piston_pump_coulomb_stroke"]
            self.Cva_mu = p["piston_pump_viscous"] * mu
            self.pca = p["piston_pump_drag_pressure"]
        else:
            # §9.2 gear pumps delivering: Q_L,i = y_i C_s,g q_i p_p / mu;
            # T_f,i = y_i q_i (C_f,g |p_p| + C_v,g mu w_p + p_c,g)
            self.Csg_mu = p["gear_pump_slip"] / mu
            self.Cfg = p["gear_pump_coulomb"]
            self.Cvg_mu = p["gear_pump_viscous"] * mu
            self.pcg = p["gear_pump_drag_pressure"]
            # §9.3 idling: dp_u,i = dp_ur (Q_u,i / Q_ur)^2
            self.dpur = p["unloading_valve_pressure_drop"]
            self.Qur = p["unloading_valve_rated_flow"]
        # §9.5 motor: Q_Ls = C_s,m q_s p_s / mu; C_v,m mu q_s w_s;
        # R_m = q_s (C_f,m |p_s| + p_c,m)
        if self.motor_losses:
            self.Gs = p["motor_slip"] * self.qs / mu
            self.R0 = p["motor_viscous"] * mu * self.qs
        self.Cfm = p["motor_coulomb"]
        self.pcm = p["motor_drag_pressure"]
        # §9.6 electric motor and inverter
        self.Pn = p["emotor_rated_power"]
        self.wn = p["emotor_rated_speed"]
        self.Tn = self.Pn / self.wn
        self.PLn = self.Pn * (1.0 / p["emotor_rated_efficiency"] - 1.0)
        self.kcs = p["emotor_stator_copper_share"]
        self.kcr = p["emotor_rotor_copper_share"]
        self.kfe = p["emotor_iron_share"]
        self.kfw = p["emotor_friction_share"]
        self.kll = 1.0 - self.kcs - self.kcr - self.kfe - self.kfw
        self.i0 = p["emotor_magnetizing_current"]
        self.PLin = (self.Pn + self.PLn) * (1.0 / p["inverter_efficiency"] - 1.0)
        self.a0 = p["inverter_fixed_loss_share"]
        self.a1 = p["inverter_linear_loss_share"]
        self.a2 = 1.0 - self.a0 - self.a1
        # energy quadratures: the paper's seven, then those of the features in
        # use (a quadrature of a feature that is off would be 0 throughout; it
        # is not integrated, so that a scenario without the new features has
        # exactly the state vector, and so the steps, of contract version 1)
        self.shaft_port = bool(shaft_port)
        en = list(BASE_ENERGIES)
        if self.shaft_port:
            en.append("E_shaft")
        if self.motor_losses:
            en.append("E_motor_friction")
        if self.pump_losses:
            en.append("E_pump_friction")
            if kind == DIGITAL:
                en.append("E_idle")
        if self.drive_losses:
            en.append("E_motor_loss")
            if self.inverter:
                en.append("E_inverter_loss")
        self.energies = en
        self.ie = {n: self.E0 + i for i, n in enumerate(en)}
        self.nx = self.E0 + len(en)
        (self.EPUMP, self.ELOAD, self.ERELIEF, self.EVALVE, self.ELEAK,
         self.EFRIC, self.EMAKEUP) = (self.ie[n] for n in BASE_ENERGIES)
        # nominal scales (atol = rtol * nominal)
        self.nominal = np.array([1e7, 1e7, 100.0, 1e-3] + [1.0] * self.ny
                                + [1e4] * len(en))
        # the transmission's external torque: the input, or (coupled) a
        # function of the whole state set by the coupled system
        self.tau_fn = None
        # (peak column, state, column of the state's value) of §10a
        c = self.columns.index
        self.peak_slots = [(c("pump_pressure_peak"), PP, c("pump_pressure")),
                           (c("motor_pressure_peak"), PS, c("motor_pressure"))]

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
        # Inputs beyond their declared ranges (docs/model.md §14) act at
        # the bound, as an FMU clamps them.
        u = min(max(float(d["valve_opening"]), 0.0), 1.0)
        wp = max(float(d["pump_speed"]), 0.0)
        return (s, wp, u, max(float(d["load_torque"]), 0.0),
                float(d.get("external_torque", 0.0)))

    def initial_state(self, inp):
        s, wp, u = inp[0], inp[1], inp[2]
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

    def initial_modes(self):
        return (0, False, False, False)      # w_s(0) = 0: at rest

    def align_free(self, x, modes, inp):
        """A free shaft (R identically 0) is not watched, so its direction
        mode may be stale; it takes the sign of w_s (docs/model.md §5: "once
        R is no longer 0").  Called with the inputs still in force."""
        if modes[SHAFT] != 0 and self.free(inp) and x[W] != 0.0:
            m = list(modes)
            m[SHAFT] = 1 if x[W] > 0.0 else -1
            return tuple(m)
        return modes

    def on_input_change(self, x, inp):
        if self.Tv == 0.0:
            x[Y0:Y0 + self.ny] = inp[0]

    def fix(self, x, modes):
        """A stuck shaft has w_s = 0 exactly (§11)."""
        if modes[SHAFT] == 0:
            x[W] = 0.0

    # ---- algebraic quantities -------------------------------------------
    def tau(self, x, inp, modes):
        """tau_e: the input, or the coupled drivetrain's torque."""
        if self.tau_fn is not None:
            return self.tau_fn(x, modes)
        return inp[4]

    def relief_terms(self, x, modes):
        """(Q_z, dQ_z/dp_p, dQ_z/dz) of §6 (dQ_z/dz for the lag state)."""
        pp = x[PP]
        ropen, mup = modes[RELIEF], modes[MUP]
        if not self.opening_lag:
            if self.inertial:                       # §6.2: Q_z the state
                return x[QZ], 0.0, 1.0
            if ropen:                               # §6.1
                return self.Kz * (pp - self.po), self.Kz, 0.0
            return 0.0, 0.0, 0.0
        # §6.3: Q_z = z f(max(p_p, 0)) / sqrt(p_o); max(p_p, 0) is p_p unless
        # the pump line's make-up valve is active (the mode of p_p < 0, §7),
        # so that Q_z is smooth inside a mode
        if mup:
            return 0.0, 0.0, 0.0
        fpp, fpd = self.f(pp) / self.sqpo, self.fp(pp) / self.sqpo
        if self.inertial:
            z = x[QZ]
            return z * fpp, z * fpd, fpp
        if ropen:                                   # z = K_z (p_p - p_o)
            z = self.Kz * (pp - self.po)
            return z * fpp, self.Kz * fpp + z * fpd, 0.0
        return 0.0, 0.0, 0.0

    def relief_flow(self, x, modes):
        return self.relief_terms(x, modes)[0]

    def lag_rate(self, x, modes):
        """(dz/dt, d/dp_p, d/dz) of the relief lag state (§6.2, §6.3)."""
        drive = self.Kz * (x[PP] - self.po) if modes[RELIEF] else 0.0
        dd = self.Kz if modes[RELIEF] else 0.0
        if not self.opening_lag:
            T = self.Tz
        else:
            # §6.3: T_z while it opens (K_z max(p_p - p_o, 0) >= z), T_c while
            # it closes; the rate is 0 where they meet (no event)
            T = self.Tz if drive >= x[QZ] else self.Tc
        return (drive - x[QZ]) / T, dd / T, -1.0 / T

    def pump_leak(self, pp, y):
        """(Q_Lp, dQ_Lp/dp_p, dQ_Lp/dy) of §4 / §9.2 / §9.4."""
        if not self.pump_losses:
            return self.Gp * pp, self.Gp, np.zeros(self.ny)
        if self.kind == HST:
            return self.Gpa * pp, self.Gpa, np.zeros(1)
        g = self.Csg_mu * self.q            # per element, times y_i
        G = float(np.dot(y, g))
        return G * pp, G, g * pp

    def pump_friction(self, pp, y, wp, mup):
        """(T_f, dT_f/dp_p, dT_f/dy): the delivering pumps' hydro-mechanical
        loss torque, §9.2 (sum over i) or §9.4; |p_p| by the make-up mode."""
        sp = -1.0 if mup else 1.0
        ap = sp * pp
        if self.kind == HST:
            D = self.q[0]
            Cf = self.Cf0 + self.Cfb * y[0]
            T = D * (Cf * ap + self.Cva_mu * wp + self.pca)
            return T, D * Cf * sp, np.array([D * self.Cfb * ap])
        c = self.Cfg * ap + self.Cvg_mu * wp + self.pcg
        qsum = float(np.dot(y, self.q))
        return qsum * c, qsum * self.Cfg * sp, self.q * c

    def pump_idle(self, y, wp):
        """(T_u, dT_u/dy): §9.3, sum over i of
        (1 - y_i) q_i (dp_u,i (1 + C_f,g) + C_v,g mu w_p + p_c,g),
        dp_u,i = dp_ur ((1 - y_i) w_p q_i / Q_ur)^2."""
        c = self.Cvg_mu * wp + self.pcg
        a = self.dpur * (wp * self.q / self.Qur) ** 2 * (1.0 + self.Cfg)
        r = 1.0 - y
        Tu = float(np.sum(self.q * (a * r ** 3 + c * r)))
        return Tu, -self.q * (3.0 * a * r ** 2 + c)

    def shaft_torque_terms(self, x, y, inp, modes):
        """pump_shaft_torque (§9.7) and its gradient (d/dp_p, d/dy)."""
        pp, wp = x[PP], inp[1]
        qsum = float(np.dot(y, self.q))
        T = pp * qsum
        dTp, dTy = qsum, pp * self.q
        if self.pump_losses:
            Tf, a, b = self.pump_friction(pp, y, wp, modes[MUP])
            T, dTp, dTy = T + Tf, dTp + a, dTy + b
            if self.kind == DIGITAL:
                Tu, b = self.pump_idle(y, wp)
                T, dTy = T + Tu, dTy + b
        return T, dTp, dTy

    def drive(self, T, wp):
        """§9.6: (P_Lm, P_Li, dP_Lm/dT, dP_Li/dT) of the electric motor and
        the inverter at pump shaft torque T and speed w_p; n and tau clamped
        into the map's range [0.1, 1.2] x [0, 1.5]."""
        n = min(max(wp / self.wn, 0.1), 1.2)
        tau = abs(T) / self.Tn
        clamped = tau > 1.5
        if clamped:
            tau = 1.5
        t2 = tau * tau
        i02 = self.i0 * self.i0
        ktau = self.kcs * (1.0 - i02) + self.kcr + self.kll
        l = self.kcs * i02 + ktau * t2 + self.kfe * n ** 1.5 + self.kfw * n * n
        PLm = self.PLn * l
        # d(tau^2)/dT = 2 T / T_n^2 unless clamped
        dt2 = 0.0 if clamped else 2.0 * T / (self.Tn * self.Tn)
        dPLm = self.PLn * ktau * dt2
        if not self.inverter:
            return PLm, 0.0, dPLm, 0.0
        cur = math.sqrt(i02 + (1.0 - i02) * t2)
        PLi = self.PLin * (self.a0 + self.a1 * cur + self.a2 * cur * cur)
        dcur = (1.0 - i02) * dt2 / (2.0 * cur)
        dPLi = self.PLin * (self.a1 + 2.0 * self.a2 * cur) * dcur
        return PLm, PLi, dPLm, dPLi

    def resisting(self, x, inp, modes):
        """(R, dR/dp_s) of §5: R = M (+ R_m of §9.5, |p_s| by the make-up mode)."""
        M = inp[3]
        if not self.motor_losses:
            return M, 0.0
        sps = -1.0 if modes[MUS] else 1.0
        return M + self.qs * (self.Cfm * sps * x[PS] + self.pcm), self.qs * self.Cfm * sps

    def free(self, inp):
        """R identically 0 (load_torque 0, no motor Coulomb friction)."""
        return inp[3] == 0.0 and not self.motor_losses

    def driving(self, x, inp, modes):
        """d = q_s p_s + tau_e (§5)."""
        if self.shaft_port:
            return self.qs * x[PS] + self.tau(x, inp, modes)
        return self.qs * x[PS]

    def rhs(self, t, x, inp, modes):
        s, wp, u, M = inp[0], inp[1], inp[2], inp[3]
        sh, ropen, mup, mus = modes
        pp, ps = x[PP], x[PS]
        w = 0.0 if sh == 0 else x[W]
        y = x[Y0:Y0 + self.ny]
        qsum = float(np.dot(y, self.q))
        Qp = wp * qsum
        d = pp - ps
        Qr = u * self.Gr * self.f(d)
        Qz = self.relief_terms(x, modes)[0]
        Qmp = self.Gmu * self.f(-pp) if mup else 0.0
        Qms = self.Gmu * self.f(-ps) if mus else 0.0
        QLp = self.pump_leak(pp, y)[0]
        QLs = self.Gs * ps
        dx = np.zeros(self.nx)
        dx[PP] = (Qp - QLp - Qr - Qz + Qmp) / self.Cp
        dx[PS] = (Qr - self.qs * w - QLs + Qms) / self.Cs
        R = self.resisting(x, inp, modes)[0]
        if sh == 0:
            dx[W] = 0.0
        elif sh > 0:
            dx[W] = (self.driving(x, inp, modes) - R - self.R0 * w) / self.I
        else:
            dx[W] = (self.driving(x, inp, modes) + R - self.R0 * w) / self.I
        if self.inertial:
            dx[QZ] = self.lag_rate(x, modes)[0]
        if self.Tv > 0.0:
            dx[Y0:Y0 + self.ny] = (s - y) / self.Tv
        aw = -w if sh < 0 else w          # |w_s|
        ie = self.ie
        dx[self.EPUMP] = pp * Qp
        dx[self.ELOAD] = M * aw
        dx[self.ERELIEF] = pp * Qz
        dx[self.EVALVE] = d * Qr
        dx[self.ELEAK] = QLp * pp + QLs * ps
        dx[self.EFRIC] = self.R0 * w * w
        dx[self.EMAKEUP] = pp * Qmp + ps * Qms
        if self.shaft_port:
            dx[ie["E_shaft"]] = -self.tau(x, inp, modes) * w
        if self.motor_losses:
            dx[ie["E_motor_friction"]] = (R - M) * aw
        if self.pump_losses:
            dx[ie["E_pump_friction"]] = wp * self.pump_friction(pp, y, wp, mup)[0]
            if self.kind == DIGITAL:
                dx[ie["E_idle"]] = wp * self.pump_idle(y, wp)[0]
        if self.drive_losses:
            T = self.shaft_torque_terms(x, y, inp, modes)[0]
            PLm, PLi, _, _ = self.drive(T, wp)
            dx[ie["E_motor_loss"]] = PLm
            if self.inverter:
                dx[ie["E_inverter_loss"]] = PLi
        return dx

    def jac(self, t, x, inp, modes):
        """Analytic Jacobian of rhs (tau_e held; the coupled system adds the
        terms through tau_e, see dtau_column)."""
        s, wp, u, M = inp[0], inp[1], inp[2], inp[3]
        sh, ropen, mup, mus = modes
        pp, ps = x[PP], x[PS]
        w = 0.0 if sh == 0 else x[W]
        y = x[Y0:Y0 + self.ny]
        Qp = wp * float(np.dot(y, self.q))
        d = pp - ps
        fd = self.f(d)
        Qr = u * self.Gr * fd
        dQr = u * self.Gr * self.fp(d)          # dQr/dpp = -dQr/dps
        J = np.zeros((self.nx, self.nx))
        A, B = 1.0 / self.Cp, 1.0 / self.Cs
        Qz, dQz_pp, dQz_z = self.relief_terms(x, modes)
        if not self.inertial:
            dQz_z = 0.0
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
        QLp, Gpe, dQLp_y = self.pump_leak(pp, y)
        YS = slice(Y0, Y0 + self.ny)
        # pump line
        J[PP, PP] = A * (-Gpe - dQr - dQz_pp + dQmp)
        J[PP, PS] = A * dQr
        if self.inertial:
            J[PP, QZ] = -A * dQz_z
        J[PP, YS] = A * wp * self.q
        if self.pump_losses:
            J[PP, YS] -= A * dQLp_y
        # motor line
        J[PS, PP] = B * dQr
        J[PS, PS] = B * (-dQr - self.Gs + dQms)
        R, dR = self.resisting(x, inp, modes)
        sg = float(sh)
        if sh != 0:
            J[PS, W] = -B * self.qs
            J[W, PS] = (self.qs - sg * dR) / self.I
            J[W, W] = -self.R0 / self.I
        if self.inertial:
            _, a, b = self.lag_rate(x, modes)
            J[QZ, PP] = a
            J[QZ, QZ] = b
        if self.Tv > 0.0:
            for i in range(self.ny):
                J[Y0 + i, Y0 + i] = -1.0 / self.Tv
        # energies
        ie = self.ie
        J[self.EPUMP, PP] = Qp
        J[self.EPUMP, YS] = pp * wp * self.q
        if sh != 0:
            J[self.ELOAD, W] = M * sg
            J[self.EFRIC, W] = 2.0 * self.R0 * w
        J[self.ERELIEF, PP] = Qz + pp * dQz_pp
        if self.inertial:
            J[self.ERELIEF, QZ] = pp * dQz_z
        J[self.EVALVE, PP] = Qr + d * dQr
        J[self.EVALVE, PS] = -(Qr + d * dQr)
        J[self.ELEAK, PP] = QLp + Gpe * pp
        J[self.ELEAK, YS] = dQLp_y * pp
        J[self.ELEAK, PS] = 2.0 * self.Gs * ps
        J[self.EMAKEUP, PP] = Qmp + pp * dQmp
        J[self.EMAKEUP, PS] = Qms + ps * dQms
        if self.shaft_port and sh != 0:
            J[ie["E_shaft"], W] = -self.tau(x, inp, modes)
        if self.motor_losses and sh != 0:
            k = ie["E_motor_friction"]
            J[k, PS] = dR * sg * w
            J[k, W] = (R - M) * sg
        if self.pump_losses:
            _, a, b = self.pump_friction(pp, y, wp, mup)
            k = ie["E_pump_friction"]
            J[k, PP] = wp * a
            J[k, YS] = wp * b
            if self.kind == DIGITAL:
                J[ie["E_idle"], YS] = wp * self.pump_idle(y, wp)[1]
        if self.drive_losses:
            T, dTp, dTy = self.shaft_torque_terms(x, y, inp, modes)
            _, _, a, b = self.drive(T, wp)
            k = ie["E_motor_loss"]
            J[k, PP] = a * dTp
            J[k, YS] = a * dTy
            if self.inverter:
                k = ie["E_inverter_loss"]
                J[k, PP] = b * dTp
                J[k, YS] = b * dTy
        return J

    def dtau_column(self, x, inp, modes):
        """d rhs / d tau_e (for the coupled system's chain rule)."""
        c = np.zeros(self.nx)
        sh = modes[SHAFT]
        if sh != 0:
            c[W] = 1.0 / self.I
            c[self.ie["E_shaft"]] = -x[W]
        return c

    # ---- switching functions ----------------------------------------------
    def events_for(self, inp, modes):
        """Terminal solve_ivp events of the current modes: list of (kind, fun)."""
        evs = []
        po = self.po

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

        sh = modes[SHAFT]
        if sh != 0 and self.free(inp):
            pass                # R = 0: the direction mode acts on nothing
        elif sh == 0:
            # §5, §11: break-away when |d| - R rises through 0, in the
            # direction of d
            mk(lambda t, x: self.driving(x, inp, modes) - self.resisting(x, inp, modes)[0],
               1.0, "breakaway")
            mk(lambda t, x: -self.driving(x, inp, modes) - self.resisting(x, inp, modes)[0],
               1.0, "breakaway_backward")
        elif sh > 0:
            mk(lambda t, x: x[W], -1.0, "stick")
        else:
            mk(lambda t, x: x[W], 1.0, "stick_backward")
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

    def tau_rate(self, x, dx, modes):
        """d tau_e / dt: 0 for the (piecewise constant) input; the coupled
        system sets tau_rate_fn."""
        fn = getattr(self, "tau_rate_fn", None)
        return fn(x, dx, modes) if fn is not None else 0.0

    def shaft_rates(self, x, dx, inp, modes):
        """Rates of d and R (for event polishing and ties)."""
        dR = self.resisting(x, inp, modes)[1]
        rd = self.qs * dx[PS]
        if self.shaft_port:
            rd = rd + self.tau_rate(x, dx, modes)
        return rd, dR * dx[PS]

    def event_g_and_rate(self, kind, x, dx, inp, modes):
        if kind in ("breakaway", "breakaway_backward"):
            d = self.driving(x, inp, modes)
            R = self.resisting(x, inp, modes)[0]
            rd, rR = self.shaft_rates(x, dx, inp, modes)
            if kind == "breakaway":
                return d - R, rd - rR
            return -d - R, -rd - rR
        if kind in ("stick", "stick_backward"):
            return x[W], dx[W]
        if kind.startswith("relief"):
            return x[PP] - self.po, dx[PP]
        if kind.startswith("makeup_p"):
            return x[PP], dx[PP]
        if kind.startswith("makeup_s"):
            return x[PS], dx[PS]
        raise ValueError(kind)

    # ---- event iteration ---------------------------------------------------
    def owns(self, kind):
        return kind is None or not kind.startswith("wheel_") and not kind.startswith("torque_")

    def apply_forced(self, t, x, inp, modes, forced):
        """Apply the switch of a located event (first step of settle).
        Returns (modes, switched kinds, mode index of the forced kind)."""
        if forced in ("breakaway", "breakaway_backward", "stick", "stick_backward"):
            d = self.driving(x, inp, modes)
            R = self.resisting(x, inp, modes)[0]
            new = forced_coulomb(modes[SHAFT], forced, d, R, abs(R) + abs(d))
            sw = []
            if new != modes[SHAFT]:
                sw.append(shaft_kind(modes[SHAFT], new))
                modes = (new,) + tuple(modes[1:])
                if forced.startswith("stick"):
                    x[W] = 0.0          # located at w_s = 0 (sticks or reverses)
            return modes, sw, SHAFT
        fidx, fval = next(k for k, v in MODE_KINDS.items() if v == forced)
        if modes[fidx] != fval:
            modes = tuple(fval if i == fidx else m for i, m in enumerate(modes))
            return modes, [forced], fidx
        return modes, [], fidx

    def decide(self, t, x, dx, inp, modes, fidx, plain):
        """New modes as the state at t says (one pass of the event
        iteration).  A switching function g decides by its sign; only when
        |g| is at the level of the event-location accuracy (Newton-polished
        event times are exact to a few ulps of t, so
        |g| <= 64 eps (max(1,t) |dg/dt| + |ref|), ref = the constant
        subtracted in g) does its rate dg/dt decide (not for the mode of the
        forced event, nor once the iteration has run long: plain)."""
        ts = max(1.0, abs(t))

        def tol(gd, ref):
            return 64.0 * EPS * (ts * abs(gd) + abs(ref))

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
        # the shaft (§5): its mode decided with the make-up modes already
        # updated (R_m's |p_s| follows the make-up mode of the motor line)
        m2 = tuple(new)
        d = self.driving(x, inp, m2)
        R = self.resisting(x, inp, m2)[0]
        rd, rR = self.shaft_rates(x, dx, inp, m2)
        ref = R + (abs(self.tau(x, inp, m2)) if self.shaft_port else 0.0)
        new[SHAFT] = coulomb_decide(
            modes[SHAFT], x[W], dx[W], d, R, self.R0, rd, rR, ts, ref,
            use_rates=not (plain or fidx == SHAFT), keep_on_tie=(fidx == SHAFT),
            free=self.free(inp))
        return tuple(new)

    def mode_kinds(self, old, new):
        kinds = []
        if new[SHAFT] != old[SHAFT]:
            kinds.append(shaft_kind(old[SHAFT], new[SHAFT]))
        for i in range(1, 4):
            if new[i] != old[i]:
                kinds.append(MODE_KINDS[(i, new[i])])
        return kinds

    def settle(self, t, x, inp, modes, forced=None):
        return settle(self, t, x, inp, modes, forced)

    # ---- outputs ---------------------------------------------------------
    def stored(self, x):
        return (0.5 * self.I * x[W] ** 2 + 0.5 * self.Cp * x[PP] ** 2
                + 0.5 * self.Cs * x[PS] ** 2)

    def outputs(self, t, x, inp, modes):
        """One CSV row; the peak pressures are filled in by the driver."""
        s, wp, u, M = inp[0], inp[1], inp[2], inp[3]
        pp, ps = x[PP], x[PS]
        w = 0.0 if modes[SHAFT] == 0 else x[W]
        y = x[Y0:Y0 + self.ny]
        qsum = float(np.dot(y, self.q))
        Epump = x[self.EPUMP]
        ie = self.ie

        def E(n):
            return x[ie[n]] if n in ie else 0.0
        Eshaft = E("E_shaft")
        Eps = Epump + E("E_pump_friction") + E("E_idle")
        Eel = Eps + E("E_motor_loss") + E("E_inverter_loss")
        T = self.shaft_torque_terms(x, y, inp, modes)[0]
        Pel = wp * T
        if self.drive_losses:
            PLm, PLi, _, _ = self.drive(T, wp)
            Pel = Pel + PLm + PLi
        return ([t, pp, ps, w, self.relief_flow(x, modes), wp * qsum,
                 u * self.Gr * self.f(pp - ps), pp * qsum, self.qs * ps,
                 Epump, x[self.ELOAD], x[self.ERELIEF], x[self.EVALVE],
                 x[self.ELEAK], x[self.EFRIC], x[self.EMAKEUP], self.stored(x),
                 ((x[self.ELOAD] + Eshaft) / Epump) if Epump > 0.0 else 0.0]
                + list(y)
                + [Eshaft, E("E_motor_friction"), E("E_pump_friction"), E("E_idle"),
                   E("E_motor_loss"), E("E_inverter_loss"), Eps, Eel, T, Pel,
                   ((x[self.ELOAD] + Eshaft) / Eel) if Eel > 0.0 else 0.0,
                   np.nan, np.nan])


def settle(system, t, x, inp, modes, forced=None):
    """Event iteration (docs/model.md §11): re-evaluate all modes at one
    instant until none changes.  Returns (x, modes, list of kinds that
    switched).  The switch of the located event (forced) is applied first
    and is only undone if the sign of its g is decisively contrary.  Should
    the decision ever cycle (it cannot when the right-hand side is continuous
    across the surface, which it is for every switch here) the plain sign
    decides after 40 passes."""
    x = x.copy()
    modes = tuple(modes)
    switched = []
    fidx = None
    if forced is not None:
        modes, sw, fidx = system.apply_forced(t, x, inp, modes, forced)
        switched += sw
    system.fix(x, modes)
    for it in range(60):
        plain = it >= 40
        dx = system.rhs(t, x, inp, modes)
        new = system.decide(t, x, dx, inp, modes, fidx, plain)
        if new == modes:
            break
        switched += system.mode_kinds(modes, new)
        # a shaft that stops or reverses at w = 0 has w set to exactly 0
        system.zero_on_switch(x, modes, new)
        modes = new
        system.fix(x, modes)
    else:
        raise RuntimeError("event iteration does not converge at t=%r" % t)
    system.fix(x, modes)
    return x, modes, switched


def _zero_on_switch_transmission(self, x, old, new):
    if new[SHAFT] != old[SHAFT] and old[SHAFT] != 0:
        x[W] = 0.0


Model.zero_on_switch = _zero_on_switch_transmission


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
# Simulation driver (any system with the Model's interface: the
# transmission, drivetrain.Drivetrain, drivetrain.Coupled)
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
        self.peaks = 0

    def add(self, t, kinds, cause):
        for kd in kinds:
            self.events[kd] = self.events.get(kd, 0) + 1
            self.event_list.append({"t": t, "kind": kd, "cause": cause})


def check_input_names(scn, model):
    """Every input a scenario sets must be an input of its model, and the
    start values must set all of them (but those with a default)."""
    used = set(scn["inputs"])
    for ch in scn.get("changes", []):
        used |= set(ch["inputs"])
    used |= {r["input"] for r in scn.get("ramps", [])}
    bad = sorted(used - set(model.input_names))
    if bad:
        raise ValueError("scenario %r: %s not input(s) of %s"
                         % (scn["name"], ", ".join(bad), model.kind))
    defaults = getattr(model, "input_defaults", INPUT_DEFAULTS)
    missing = [k for k in model.input_names
               if k not in scn["inputs"] and k not in defaults]
    if missing:
        raise ValueError("scenario %r: no start value for %s"
                         % (scn["name"], ", ".join(missing)))


def make_system(scn):
    """The transmission of a scenario of tests/scenarios.json; E_shaft is
    integrated when the scenario drives external_torque."""
    return Model(scn.get("parameters", {}), scenario_model(scn),
                 shaft_port=scenario_uses(scn, "external_torque"))


def peak_events(model, inp, modes):
    """Non-terminal events at the interior maxima of the peak-tracked states
    (docs/model.md §10a): their rate crosses 0 from + to -."""
    evs = []
    for _, j, _ in model.peak_slots:
        def fun(t, x, j=j):
            v = model.rhs(t, x, inp, modes)[j]
            return 1e-300 if v == 0.0 else v      # an exact 0: no crossing
        fun.terminal = False
        fun.direction = -1.0
        evs.append((j, fun))
    return evs


class LinearRamps:
    """A system whose ramped inputs are linear in time between their
    samples (a scenario of tests/input_ramp_scenarios.json: an importer
    passes each ramp's slope by fmi2SetRealInputDerivatives, or interpolates
    it), not held from one sample to the next as in tests/scenarios.json.

    It wraps the system: every call that has a time t takes the inputs at
    t, the ramps' values replaced by from + (to - from) (t - t0) / (t1 - t0)
    on [t0, t1] (the same expression as the schedule's samples, so at a
    sample both agree to the bit); the calls without a time (an event's
    rate, taken just after the right-hand side at the event time) use the
    time of the last call that had one. The schedule still starts a segment
    at each sample, which changes nothing but the solver's restarts."""

    def __init__(self, system, ramps):
        self._s = system
        self._ramps = [dict(r) for r in ramps]
        self._d = None
        self._t = 0.0

    def __getattr__(self, name):
        return getattr(self._s, name)

    def _at(self, t, inp):
        self._t = t
        live = [r for r in self._ramps if r["t0"] <= t <= r["t1"]]
        if not live or self._d is None:
            return inp
        d = dict(self._d)
        for r in live:
            d[r["input"]] = r["from"] + (r["to"] - r["from"]) * (t - r["t0"]) / (r["t1"] - r["t0"])
        return self._s.make_inputs(d)

    def make_inputs(self, d):
        self._d = dict(d)
        return self._s.make_inputs(d)

    def rhs(self, t, x, inp, modes):
        return self._s.rhs(t, x, self._at(t, inp), modes)

    def jac(self, t, x, inp, modes):
        return self._s.jac(t, x, self._at(t, inp), modes)

    def events_for(self, inp, modes):
        kinds = self._s.events_for(inp, modes)
        out = []
        for i, (kind, fn) in enumerate(kinds):
            def g(t, x, i=i):
                return self._s.events_for(self._at(t, inp), modes)[i][1](t, x)
            g.terminal, g.direction = fn.terminal, fn.direction
            out.append((kind, g))
        return out

    def event_g_and_rate(self, kind, x, dx, inp, modes):
        # the rate along the ramps too: the switching function's change with
        # the inputs, by a central difference over +-1 us (x held)
        t = self._t
        g, gd = self._s.event_g_and_rate(kind, x, dx, self._at(t, inp), modes)
        h = 1e-6
        gp = self._s.event_g_and_rate(kind, x, dx, self._at(t + h, inp), modes)[0]
        gm = self._s.event_g_and_rate(kind, x, dx, self._at(t - h, inp), modes)[0]
        self._t = t
        return g, gd + (gp - gm) / (2 * h)

    def apply_forced(self, t, x, inp, modes, forced):
        return self._s.apply_forced(t, x, self._at(t, inp), modes, forced)

    def settle(self, t, x, inp, modes, forced=None):
        # (settle's own calls of decide and event_g_and_rate go to the
        # wrapped system, with these inputs)
        return self._s.settle(t, x, self._at(t, inp), modes, forced)

    def outputs(self, t, x, inp, modes):
        return self._s.outputs(t, x, self._at(t, inp), modes)


def simulate(scn, dt, rtol=1e-10, sampling="exact", system=None):
    N = int(round(scn["t_stop"] / dt))
    model = system if system is not None else make_system(scn)
    if scn.get("linear_ramps"):
        model = LinearRamps(model, scn.get("ramps", []))
    atol = rtol * model.nominal
    check_input_names(scn, model)
    sched = build_schedule(scn, dt, N)
    stats = Stats()

    defaults = getattr(model, "input_defaults", INPUT_DEFAULTS)
    inputs = {k: scn["inputs"].get(k, defaults.get(k)) for k in model.input_names}
    inputs.update(sched.get(0, {}))
    inp = model.make_inputs(inputs)
    x = model.initial_state(inp)
    modes = model.initial_modes()
    x, modes, sw = model.settle(0.0, x, inp, modes)
    stats.add(0.0, sw, "init")

    out = np.full((N + 1, len(model.columns)), np.nan)
    out[0] = model.outputs(0.0, x, inp, modes)
    # peak candidates (t, slot, value) inside the rows' intervals (§10a)
    track = sampling != "none" and bool(model.peak_slots)
    cands = []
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

    def note(tt, xx):
        if track:
            for si, (_, j, _) in enumerate(model.peak_slots):
                cands.append((tt, si, xx[j]))

    def peaks_of(res, pevs, nterm, inp, modes):
        """Polish the interior maxima solve_ivp located on its dense output
        (Newton on the rate by exact re-integration from the start of the
        step that contains each) and note their values."""
        for si, ((j, _), te_list) in enumerate(zip(pevs, res.t_events[nterm:])):
            for tp in te_list:
                jj = int(np.searchsorted(res.t, tp, side="right")) - 1
                jj = min(max(jj, 0), len(res.t) - 2)
                tq, xq = refine_peak(model, integrate, j, res.t[jj],
                                     res.y[:, jj].copy(), tp, res.t[jj + 1],
                                     inp, modes)
                stats.peaks += 1
                cands.append((tq, si, xq))

    t = 0.0
    h = None
    k_done = 0
    for kstop in stops:
        tb = kstop * dt
        n_zero = 0
        while t < tb:
            evs = model.events_for(inp, modes)
            use_events = [fn for _, fn in evs]
            pevs = peak_events(model, inp, modes) if track else []
            if n_zero >= 2:      # repeated zero-length segment: step off it
                print("warning: repeated zero-length segment at t=%r, stepping 1 ns "
                      "without events" % t)
                tiny = min(1e-9, tb - t)
                res = integrate(t, t + tiny, x, inp, modes)
                t, x = t + tiny, res.y[:, -1].copy()
                note(t, x)
                n_zero = 0
                continue
            res = integrate(t, tb, x, inp, modes,
                            events=use_events + [fn for _, fn in pevs],
                            first_step=h, dense=(sampling == "dense"))
            if track:
                peaks_of(res, pevs, len(evs), inp, modes)
            if len(res.t) >= 3:
                hh = float(np.max(np.diff(res.t[:-1])))
            else:
                hh = float(res.t[-1] - res.t[0])
            if hh > 0.0 and (h is None or len(res.t) >= 3):
                h = hh
            if res.status == 1:
                # which (terminal) event fired first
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
                note(te, xe)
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
        model.fix(x, modes)
        # inputs set at t_kstop
        if kstop in sched:
            newd = dict(inputs)
            newd.update(sched[kstop])
            if newd != inputs:
                # a free body takes the direction it moves in before the new
                # inputs may make something resist it (docs/model.md §5)
                modes = model.align_free(x, modes, inp)
                inputs = newd
                inp = model.make_inputs(inputs)
                model.on_input_change(x, inp)
                x, modes, sw = model.settle(tb, x, inp, modes)
                stats.add(float(tb), sw, "input")
                stats.segments += 1
        out[kstop] = model.outputs(tb, x, inp, modes)
        k_done = kstop
    fill_peaks(model, out, cands, dt, N)
    return out, stats


def fill_peaks(model, out, cands, dt, N):
    """docs/model.md §10a: row k holds the largest value of the continuous
    solution over (t_{k-1}, t_k]: the row's end points (the states are
    continuous, so the left end is the limit) and every interior maximum
    and event state in between; row 0 the initial value."""
    for si, (col, j, src) in enumerate(model.peak_slots):
        v = out[:, src].copy()
        pk = v.copy()
        pk[1:] = np.maximum(v[1:], v[:-1])
        for tt, s2, val in cands:
            if s2 != si:
                continue
            k = int(math.ceil(tt / dt - 1e-9))
            k = min(max(k, 1), N)
            if val > pk[k]:
                pk[k] = val
        out[:, col] = pk


def sample_dense(model, sol, ta, tb, dt, k_done, kstop, out, inp, modes):
    """Fill grid points k_done < k < kstop with ta < t_k <= tb from dense output."""
    for k in range(max(k_done + 1, int(math.floor(ta / dt))), kstop):
        tk = k * dt
        if ta < tk <= tb:
            xk = sol(tk)
            model.fix(xk, modes)
            out[k] = model.outputs(tk, xk, inp, modes)


def _reintegration(integrate, t_old, y_old, inp, modes):
    """The state at any time tt of the step that began at (t_old, y_old),
    by exact re-integration from there (the refinements' Newton iterates)."""
    def state_at(tt):
        if tt <= t_old:
            return y_old.copy()
        r = integrate(t_old, tt, y_old, inp, modes, first_step=tt - t_old)
        return r.y[:, -1].copy()
    return state_at


def refine_event(model, integrate, kind, t_old, y_old, te, t_lo, t_hi, inp, modes):
    """Polish an event time located on the dense output: Newton iterations on
    the switching function evaluated by exact re-integration from the start
    (t_old, y_old) of the step that contained the event."""
    lo = max(t_old, t_lo)
    state_at = _reintegration(integrate, t_old, y_old, inp, modes)
    xe = state_at(te)
    for _ in range(10):
        dx = model.rhs(te, xe, inp, modes)
        g, gd = model.event_g_and_rate(kind, xe, dx, inp, modes)
        if gd == 0.0 or not np.isfinite(gd):
            break
        tn = min(max(te - g / gd, lo), t_hi)
        if abs(tn - te) <= 4.0 * EPS * max(1.0, abs(te)):
            break
        te = tn
        xe = state_at(te)
    return te, xe


def refine_peak(model, integrate, j, t_old, y_old, te, t_hi, inp, modes):
    """An interior maximum of state j: Newton on g = dx_j/dt (rate
    (J dx)_j) by exact re-integration from (t_old, y_old), the start of the
    step that contains it; returns (t, x_j(t))."""
    state_at = _reintegration(integrate, t_old, y_old, inp, modes)
    xe = state_at(te)
    for _ in range(8):
        dx = model.rhs(te, xe, inp, modes)
        gd = float(np.dot(model.jac(te, xe, inp, modes)[j], dx))
        if gd >= 0.0 or not np.isfinite(gd):
            break                 # not a maximum's neighbourhood: keep it
        tn = min(max(te - dx[j] / gd, t_old), t_hi)
        if abs(tn - te) <= 4.0 * EPS * max(1.0, abs(te)):
            break
        te = tn
        xe = state_at(te)
    return te, xe[j]


# --------------------------------------------------------------------------
# Reporting
# --------------------------------------------------------------------------
def balance_defect(out, columns=COLUMNS):
    """docs/model.md §10, the hydraulic and mechanical balance:
    E_pump + E_makeup = E_load + E_shaft + E_relief + E_valve + E_leakage
    + E_friction + E_motor_friction + E_stored(t) - E_stored(0).
    Returns (max |defect| in J, relative to the largest energy)."""
    c = {n: i for i, n in enumerate(columns)}
    lhs = out[:, c["E_pump"]] + out[:, c["E_makeup"]]
    rhs = (out[:, c["E_load"]] + out[:, c["E_shaft"]] + out[:, c["E_relief"]]
           + out[:, c["E_valve"]] + out[:, c["E_leakage"]] + out[:, c["E_friction"]]
           + out[:, c["E_motor_friction"]]
           + out[:, c["E_stored"]] - out[0, c["E_stored"]])
    D = lhs - rhs
    scale = np.max(np.abs(out[:, c["E_pump"]]) + np.abs(out[:, c["E_makeup"]])
                   + np.abs(out[:, c["E_stored"]]) + np.abs(out[:, c["E_shaft"]]))
    return float(np.max(np.abs(D))), float(np.max(np.abs(D)) / scale if scale > 0 else 0.0)


def wire_defect(out, columns=COLUMNS):
    """docs/model.md §10, the pump shaft and the wire (exact by definition,
    to rounding): E_pump_shaft = E_pump + E_pump_friction + E_idle and
    E_electric = E_pump_shaft + E_motor_loss + E_inverter_loss."""
    c = {n: i for i, n in enumerate(columns)}
    d1 = out[:, c["E_pump_shaft"]] - (out[:, c["E_pump"]] + out[:, c["E_pump_friction"]]
                                      + out[:, c["E_idle"]])
    d2 = out[:, c["E_electric"]] - (out[:, c["E_pump_shaft"]] + out[:, c["E_motor_loss"]]
                                    + out[:, c["E_inverter_loss"]])
    return float(max(np.max(np.abs(d1)), np.max(np.abs(d2))))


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


def load_scenarios(path=SCENARIOS):
    with open(path) as fh:
        return json.load(fh)


def all_scenarios():
    """tests/scenarios.json with tests/input_ramp_scenarios.json's scenarios
    appended (both on the same grid)."""
    doc = load_scenarios()
    ramps = load_scenarios(RAMP_SCENARIOS)
    if ramps["dt"] != doc["dt"]:
        raise SystemExit("%s: dt must be that of %s" % (RAMP_SCENARIOS, SCENARIOS))
    return dict(doc, scenarios=doc["scenarios"] + ramps["scenarios"])


def check_names(doc, names):
    """Refuse a scenario name `doc` does not have, listing those it has."""
    known = [scn["name"] for scn in doc["scenarios"]]
    for n in names or ():
        if n not in known:
            raise SystemExit("unknown scenario %r (known: %s)" % (n, ", ".join(known)))


def run(names, rtol, sampling, write=True, outdir=HERE):
    doc = all_scenarios()
    dt = doc["dt"]
    allev = {}
    evpath = os.path.join(outdir, "events.json")
    if names and os.path.exists(evpath):
        with open(evpath) as fh:
            allev = json.load(fh)
    results = {}
    check_names(doc, names)
    worst = [0.0, 0.0, 0.0]
    for scn in doc["scenarios"]:
        if names and scn["name"] not in names:
            continue
        t0 = time.time()
        out, st = simulate(scn, dt, rtol, sampling)
        el = time.time() - t0
        columns = make_system(scn).columns
        dabs, drel = balance_defect(out, columns)
        dw = wire_defect(out, columns)
        worst = [max(worst[0], dabs), max(worst[1], drel), max(worst[2], dw)]
        results[scn["name"]] = out
        evs = ", ".join("%s %d" % kv for kv in sorted(st.events.items()))
        print("%-24s %7.1f s  segments %4d  events: %s" % (scn["name"], el, st.segments, evs or "none"))
        print("%-24s  solve_ivp calls %d, nfev %d, njev %d, zero-length %d, peaks %d; "
              "energy balance defect max %.3e J (rel %.3e); wire %.3e J"
              % ("", st.solve_calls, st.nfev, st.njev, st.zero_length, st.peaks,
                 dabs, drel, dw))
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
    print("largest balance defects: hydraulic/mechanical %.3e J (rel %.3e), "
          "pump shaft and wire %.3e J" % tuple(worst))
    if write:
        with open(evpath, "w") as fh:
            json.dump(allev, fh, indent=1)
    return results


# --------------------------------------------------------------------------
# Self-checks
# --------------------------------------------------------------------------
def fd_jacobian_error(m, x, inp, modes, rhs=None, jac=None, steps=None):
    """Largest row-relative difference between the analytic Jacobian and a
    Richardson-extrapolated central difference of the rhs."""
    rhs = rhs or m.rhs
    jac = jac or m.jac
    J = jac(0.0, x, inp, modes)
    Jn = np.zeros_like(J)
    for j in range(len(x)):
        hj = steps[j] if steps is not None else 1e-4 * max(abs(x[j]), m.nominal[j] * 1e-3)

        def cd(hh):
            xp, xm = x.copy(), x.copy()
            xp[j] += hh
            xm[j] -= hh
            return (rhs(0, xp, inp, modes) - rhs(0, xm, inp, modes)) / (2 * hh)
        Jn[:, j] = (4.0 * cd(0.5 * hj) - cd(hj)) / 3.0
    scale = np.abs(J) + np.abs(Jn)
    rowmax = np.max(scale, axis=1, keepdims=True)
    # the difference quotient's own rounding noise, eps |f_i| / h_j: an
    # integrand with a large constant part (the electric motor's no-load
    # losses) and a small slope is not resolved better than that
    f0 = np.abs(rhs(0, x, inp, modes))
    hs = np.array([steps[j] if steps is not None else
                   1e-4 * max(abs(x[j]), m.nominal[j] * 1e-3) for j in range(len(x))])
    noise = 1e3 * EPS * f0[:, None] / hs[None, :]
    err = np.maximum(np.abs(J - Jn) - noise, 0.0) / np.maximum(rowmax, 1e-300)
    i, j = np.unravel_index(np.argmax(err), err.shape)
    return float(err[i, j]), (i, j, J[i, j], Jn[i, j])


def check_shaft_logic():
    """coulomb_decide / forced_coulomb on the cases of docs/model.md §5."""
    ok = True
    R = 60.0
    cases = [  # (mode, v, d, expected)
        (0, 0.0, 0.5 * R, 0), (0, 0.0, -0.5 * R, 0), (0, 0.0, 1.2 * R, 1),
        (0, 0.0, -1.2 * R, -1), (1, 0.0, 0.5 * R, 0), (1, 0.0, -1.5 * R, -1),
        (1, 0.0, 1.5 * R, 1), (1, 3.0, -5 * R, 1), (-1, 0.0, 0.5 * R, 0),
        (-1, 0.0, 1.5 * R, 1), (-1, 0.0, -1.5 * R, -1), (-1, -3.0, 5 * R, -1)]
    for mode, v, d, want in cases:
        got = coulomb_decide(mode, v, 0.0, d, R, 0.03, 0.0, 0.0, 1.0, R + abs(d),
                             use_rates=True, keep_on_tie=False)
        if got != want:
            ok = False
            print("shaft logic: mode %d v %g d %g gives %d, not %d" % (mode, v, d, got, want))
    # ties at |d| = R decided by the rate of |d| - R
    for mode, d, rd, want in ((0, R, 1.0, 1), (0, R, -1.0, 0), (0, -R, -1.0, -1),
                              (0, -R, 1.0, 0)):
        got = coulomb_decide(mode, 0.0, 0.0, d, R, 0.0, rd, 0.0, 1.0, 2 * R,
                             use_rates=True, keep_on_tie=False)
        if got != want:
            ok = False
            print("shaft tie: d %g rate %g gives %d, not %d" % (d, rd, got, want))
    for mode, kind, d, want in ((1, "stick", -1.5 * R, -1), (1, "stick", 0.0, 0),
                                (-1, "stick_backward", 1.5 * R, 1),
                                (-1, "stick_backward", -0.5 * R, 0),
                                (0, "breakaway", R, 1), (0, "breakaway_backward", -R, -1)):
        got = forced_coulomb(mode, kind, d, R, R + abs(d))
        if got != want:
            ok = False
            print("forced %s d %g gives %d, not %d" % (kind, d, got, want))
    print("shaft modes (stuck / forwards / backwards, break-away, reversal): %s"
          % ("ok" if ok else "FAILED"))
    return ok


def check():
    rng = np.random.default_rng(1)
    worst = 0.0
    ok = True
    variants = [{}, {"relief_inertial": False}, {"relief_time_constant": 0.0},
                {"relief_opening_lag": True},
                {"relief_opening_lag": True, "relief_closing_time_constant": 0.05},
                {"relief_opening_lag": True, "relief_inertial": False},
                {"pump_losses": True}, {"motor_losses": True},
                {"drive_losses": True}, {"drive_losses": True, "inverter": True},
                {"pump_losses": True, "motor_losses": True, "drive_losses": True,
                 "inverter": True, "relief_opening_lag": True,
                 "relief_closing_time_constant": 0.03}]
    cases = [(DIGITAL, dict(v)) for v in variants + [{"switching_time_constant": 0.0},
                                                     {"switching_time_constant": 0.0,
                                                      "pump_losses": True}]]
    cases += [(HST, dict(v)) for v in variants + [{"displacement_time_constant": 0.0}]]
    for kind, params in cases:
        for port in (False, True):
            m = Model(params, kind, shaft_port=port)
            ie = m.ie
            for trial in range(5):
                x = np.zeros(m.nx)
                x[PP] = rng.choice([rng.uniform(-2e5, 2.5e7), rng.uniform(-2e4, 2e4)])
                x[PS] = x[PP] + rng.choice([rng.uniform(-3e6, 3e6), rng.uniform(-2e4, 2e4)])
                x[W] = rng.uniform(-150, 150)
                x[QZ] = rng.uniform(0, 1e-3)
                x[Y0:Y0 + m.ny] = rng.uniform(0, 1, m.ny)
                # keep away from the C1 joints of f (|.| = dp_t), where the
                # second derivative jumps and a difference quotient is not exact
                while min(abs(abs(v) - m.dpt) for v in (x[PP] - x[PS], x[PP], x[PS])) < 50.0:
                    x[PS] += 137.0
                x[m.E0:] = rng.uniform(0, 1e4, m.nx - m.E0)
                if kind == HST:      # s = clamped displacement command
                    cmd = rng.uniform(0, 1, 1)
                else:                # s_i in {0, 1}
                    cmd = rng.integers(0, 2, 4).astype(float)
                inp = (cmd, rng.uniform(0, 160), rng.uniform(0, 1), rng.uniform(0, 90),
                       rng.uniform(-100, 100) if port else 0.0)
                for mi in range(24):
                    modes = ((0, 1, -1)[mi % 3],) + tuple(
                        bool(mi // 3 >> b & 1) for b in range(3))
                    # keep away from the kinks the contract leaves without
                    # events (§6.3 T_z / T_c where drive = z; §9.6 the map's
                    # edge tau = 1.5)
                    if m.opening_lag and m.inertial:
                        drive = m.Kz * (x[PP] - m.po) if modes[RELIEF] else 0.0
                        if abs(drive - x[QZ]) < 1e-6:
                            continue
                    if m.drive_losses:
                        T = m.shaft_torque_terms(x, x[Y0:Y0 + m.ny], inp, modes)[0]
                        if abs(abs(T) / m.Tn - 1.5) < 1e-3:
                            continue
                    steps = [1e-4 * max(abs(x[j]), m.nominal[j] * 1e-3) for j in range(m.nx)]
                    steps[PP] = min(steps[PP], 1.0)
                    steps[PS] = min(steps[PS], 1.0)
                    e, where = fd_jacobian_error(m, x, inp, modes, steps=steps)
                    worst = max(worst, e)
                    if e > float(os.environ.get("JTOL", "1e-6")):
                        ok = False
                        print("Jacobian mismatch %s params=%s port=%s modes=%s at (%d,%d): "
                              "%g vs %g" % ((kind, params, port, modes) + where))
                    # pointwise power balance of the rhs (§10)
                    dx = m.rhs(0.0, x, inp, modes)
                    xs = x.copy()
                    m.fix(xs, modes)
                    dEst = (m.I * xs[W] * dx[W] + m.Cp * x[PP] * dx[PP] + m.Cs * x[PS] * dx[PS])

                    def g(n):
                        return dx[ie[n]] if n in ie else 0.0
                    bal = g("E_pump") + g("E_makeup") - (
                        g("E_load") + g("E_shaft") + g("E_relief") + g("E_valve")
                        + g("E_leakage") + g("E_friction") + g("E_motor_friction") + dEst)
                    mag = (abs(g("E_pump")) + abs(g("E_valve")) + abs(g("E_load"))
                           + abs(g("E_shaft")) + abs(g("E_relief")) + abs(dEst) + 1e-30)
                    if abs(bal) > 1e-12 * mag:
                        ok = False
                        print("power balance mismatch", kind, params, modes, bal, mag)
                    # the pump shaft and the wire, pointwise: w_p pump_shaft_torque
                    # is the integrand of E_pump_shaft, electric_power E_electric's
                    row = dict(zip(m.columns, m.outputs(0.0, x, inp, modes)))
                    Ps = g("E_pump") + g("E_pump_friction") + g("E_idle")
                    Pe = Ps + g("E_motor_loss") + g("E_inverter_loss")
                    if (abs(inp[1] * row["pump_shaft_torque"] - Ps) > 1e-12 * (abs(Ps) + 1.0)
                            or abs(row["electric_power"] - Pe) > 1e-12 * (abs(Pe) + 1.0)):
                        ok = False
                        print("pump shaft / wire power mismatch", kind, params, modes)
                    if not m.pump_losses and row["pump_shaft_torque"] != row["pump_torque"]:
                        ok = False
                        print("pump_shaft_torque != pump_torque without pump losses")
    print("Jacobian vs central differences (both models, every variant, shaft "
          "port, 24 mode combinations): max row-relative error %.2e" % worst)
    print("pointwise power balance of the rhs (incl. E_shaft, E_motor_friction) and "
          "pump shaft / wire powers: %s" % ("ok" if ok else "see above"))
    ok = check_shaft_logic() and ok
    # f is C1 at the laminar joint and odd
    m = Model({})
    for x0 in (m.dpt, -m.dpt):
        a, b = m.f(x0 * (1 - 1e-12)), m.f(x0 * (1 + 1e-12))
        da, db = m.fp(x0 * (1 - 1e-12)), m.fp(x0 * (1 + 1e-12))
        if abs(a - b) > 1e-9 * abs(a) or abs(da - db) > 1e-9 * abs(da):
            ok = False
            print("f not C1 at", x0)
    print("f C1 at +-dp_t: ok")
    # the loss models' defaults reproduce the paper's coefficients (§9)
    ml = Model({"pump_losses": True, "motor_losses": True})
    hl = Model({"pump_losses": True}, HST)
    Gp_all = ml.pump_leak(1.0, np.ones(4))[1]
    checks = [("gear pumps' slip, all delivering", Gp_all, 5.4e-12, 1e-3),
              ("piston pump slip", hl.Gpa, 2.7e-12, 1e-3),
              ("motor slip", ml.Gs, 5.4e-12, 1e-3),
              ("motor viscous", ml.R0, 0.03, 1e-3),
              ("motor break-away at p_s = 0", ml.resisting(np.zeros(ml.nx), (0, 0, 0, 0.0, 0), (0, False, False, False))[0], 0.952, 1e-9)]
    for name, got, want, rt in checks:
        if abs(got - want) > rt * abs(want):
            ok = False
            print("default %s: %r, not %r" % (name, got, want))
    # §9.6: rated-point efficiency and the part loads the text quotes
    md = Model({"drive_losses": True})
    effs = []
    for load in (1.0, 0.75, 0.5, 0.25):
        PLm = md.drive(load * md.Tn, md.wn)[0]
        effs.append(load * md.Pn / (load * md.Pn + PLm))
    print("electric motor efficiency at 100/75/50/25 %% load: %s (docs: 91.4, 91.7, "
          "91.1, 87.0)" % ", ".join("%.1f" % (100 * e) for e in effs))
    if any(abs(100 * e - w) > 0.051 for e, w in zip(effs, (91.4, 91.7, 91.1, 87.0))):
        ok = False
        print("electric motor map does not give the documented efficiencies")
    print("loss model defaults (G_p, G_s, R_0 of the paper; motor map): %s"
          % ("ok" if ok else "see above"))
    # initial pressure of the paper's start-up: (723e-6 / 7.23e-7)^2 = 1e6 Pa
    doc = load_scenarios()
    for name in ("startup", "hst_startup"):
        s0 = next((s for s in doc["scenarios"] if s["name"] == name), None)
        if s0 is None:
            print("%s: no such scenario" % name)
            ok = False
            continue
        m = make_system(s0)
        inp = m.make_inputs(dict(INPUT_DEFAULTS, **s0["inputs"]))
        x0 = m.initial_state(inp)
        print("%s: Q_p(0) = %.9e m3/s, p_p(0) = %.9e Pa"
              % (name, inp[1] * float(np.dot(inp[0], m.q)), x0[PP]))
        if abs(x0[PP] - 1e6) > 1e-3:
            ok = False
    # every scenario: known model, parameters and input names; the linear
    # ramps' scenarios: ramps that do not overlap (ramp_input_table's rows)
    for scn in all_scenarios()["scenarios"]:
        try:
            check_input_names(scn, make_system(scn))
            if scn.get("linear_ramps"):
                spans = sorted((r["t0"], r["t1"]) for r in scn["ramps"])
                if any(b[0] < a[1] for a, b in zip(spans, spans[1:])):
                    raise ValueError("its linear ramps overlap")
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
    # actuators' own lags T_d and T_v differ and are not compared; the pump
    # loss models differ by design, §9.2-9.4, and are off)
    worst_x = 0.0
    for extra in ({}, {"motor_losses": True, "relief_opening_lag": True}):
        d2 = Model(dict(extra, pump_leakage=2.7e-12), shaft_port=True)
        h2 = Model(extra, HST, shaft_port=True)
        for trial in range(100):
            a = rng.uniform(0, 1)
            xh = np.zeros(h2.nx)
            xh[:4] = [rng.uniform(-1e5, 2.5e7), rng.uniform(-1e5, 2.5e7),
                      rng.uniform(-150, 150), rng.uniform(0, 1e-3)]
            xh[Y0] = a
            xd = np.zeros(d2.nx)
            xd[:4] = xh[:4]
            xd[Y0:Y0 + 4] = a
            wp, u, M, te = (rng.uniform(0, 160), rng.uniform(0, 1), rng.uniform(0, 90),
                            rng.uniform(-90, 90))
            sc = rng.uniform(0, 1)
            for mi in range(24):
                modes = ((0, 1, -1)[mi % 3],) + tuple(bool(mi // 3 >> b & 1) for b in range(3))
                fh = h2.rhs(0.0, xh, (np.array([sc]), wp, u, M, te), modes)
                fd = d2.rhs(0.0, xd, (np.full(4, sc), wp, u, M, te), modes)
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


DEFAULT_CONVERGENCE = ("startup", "idle_restart", "valve_throttle")


def convergence_table(name, scn, dt, sim, columns):
    """Max |difference| / range of every output against rtol 1e-11 (exact
    sampling), for rtol 1e-8, 1e-10 and 1e-10 with dense sampling.  sim(scn,
    dt, rtol, sampling) -> (out, stats).  Returns the worst of rtol 1e-10."""
    runs = {}
    for rtol, samp in ((1e-8, "exact"), (1e-10, "exact"), (1e-11, "exact"),
                       (1e-10, "dense")):
        t0 = time.time()
        runs[(rtol, samp)], st = sim(scn, dt, rtol, samp)
        print("%s rtol %.0e %-5s: %.1f s, %d events" % (name, rtol, samp,
                                                     time.time() - t0, len(st.event_list)))
    ref = runs[(1e-11, "exact")]
    rng = np.max(ref, axis=0) - np.min(ref, axis=0)
    print("%s: max |difference| / range of output, against rtol 1e-11 (exact sampling)" % name)
    print("  %-28s %12s %12s %12s" % ("output", "1e-8", "1e-10", "1e-10 dense"))
    worst = {}
    for j, col in enumerate(columns[1:], start=1):
        vals = []
        for key in ((1e-8, "exact"), (1e-10, "exact"), (1e-10, "dense")):
            r = rng[j] if rng[j] > 0 else 1.0
            v = float(np.max(np.abs(runs[key][:, j] - ref[:, j])) / r)
            vals.append(v)
            worst[key] = max(worst.get(key, 0.0), v)
        print("  %-28s %12.3e %12.3e %12.3e" % (col, *vals))
    print("  %-28s %12.3e %12.3e %12.3e" % ("WORST", worst[(1e-8, "exact")],
                                            worst[(1e-10, "exact")], worst[(1e-10, "dense")]))
    sys.stdout.flush()
    return worst[(1e-10, "exact")]


def convergence(names=DEFAULT_CONVERGENCE):
    doc = all_scenarios()
    dt = doc["dt"]
    check_names(doc, names)
    for name in names:
        scn = next(s for s in doc["scenarios"] if s["name"] == name)
        convergence_table(name, scn, dt, simulate, make_system(scn).columns)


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
    if not 0.0 < a.rtol < 1.0:
        ap.error("--rtol must be between 0 and 1, not %g" % a.rtol)
    if a.rtol > 1e-10:
        print("note: rtol %g is looser than the 1e-10 the reference CSVs are made with" % a.rtol)
    if a.check:
        if a.only:
            # The self-checks are of the equations, not of scenarios.
            ap.error("--check runs the self-checks of every model; it takes no --only")
        sys.exit(0 if check() else 1)
    if a.convergence:
        convergence(a.only or DEFAULT_CONVERGENCE)
        return
    t0 = time.time()
    os.makedirs(a.outdir, exist_ok=True)
    run(a.only, a.rtol, a.sampling, outdir=a.outdir)
    print("total %.1f s" % (time.time() - t0))


if __name__ == "__main__":
    main()
