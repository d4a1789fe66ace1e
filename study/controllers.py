"""The supply-and-control strategies, the paper's four and (e), a fair
fixed-pump baseline, as sampled controllers outside the FMU.

Each controller maps (t, motor-speed demand, measured outputs) to the FMU's
actuator inputs at a fixed period; the load torque is the duty cycle's
disturbance and no controller sees it.  All five share one speed loop
(`FlowDemand`): feedforward of the flow the motor swallows at the demanded
speed, plus an estimate of the leakage from the measured line pressures, plus
a PI on the speed error.  They differ only in how that flow demand is
realised, which is what the paper asks about:

(a) `DigitalFixedSpeed`: the digital pump at 50 Hz, flow in steps of the
    smallest pump (2 cm3/rev, about 10 rad/s of motor speed per step);
(b) `DigitalVariableSpeed`: the same pump on the test stand's inverter
    (10..50 Hz), the code for the coarse part and the shaft speed for the
    rest;
(c) `VariableDisplacement`: an axial piston pump at 50 Hz, swash plate
    commanded continuously (HydrostaticTransmission.fmu);
(d) `ValveThrottle`: fixed full flow at 50 Hz, the proportional valve
    throttles and the relief valve takes the excess (a circuit no one would
    build: kept as the worst case);
(e) `OpenCentre`: the fair fixed-pump baseline, full flow at 50 Hz with the
    excess unloaded through an open-centre (bypass) valve at a pressure
    margin over the load; see its docstring for how the FMU stands in for it.

Controller period: 10 ms, the communication step.  The transmission's
fastest modes are the hydraulic spring of the lines against the motor
inertia and relief valve (about 20 Hz, a 49 ms period, in the paper's start-up) and the on/off valves'
20 ms lag; the speed loops below cross over near 0.6 Hz, some 150 samples
per crossover period, so the sampling adds about a degree of phase there,
and switching a valve faster than its own 20 ms lag buys nothing.  10 ms is also a
common PLC cycle for a drive like this, and it keeps the 84 s cycle at 8400
communication steps.  The controllers have no computation delay: the command
computed from the sample at t is in force from t.

Measurements: motor speed and both line pressures (the test stand has the
transducers), noise-free.  The controllers know the nominal data of
docs/model.md §14 (displacements, leakage conductances, valve conductance),
not the FMU's actual parameters, so a swept parameter, the loss models'
slip (which replaces the leakage conductances, docs/model.md §9) and every
Monte Carlo draw are a model mismatch for them that the speed loop's
integrator takes up.
"""

import math
from dataclasses import dataclass

RPM = 2 * math.pi / 60
W_50HZ = 1475 * RPM  # rad/s: the induction motor's rated speed on 50 Hz (1475 rpm)
W_10HZ = W_50HZ / 5  # the inverter's lower limit, 10 Hz (slip taken as scaling with speed)
Q_S = 4.76e-6  # m3/rad, motor displacement
CM3_REV = 1e-6 / (2 * math.pi)  # m3/rad per cm3/rev
PUMP_DISPLACEMENTS = tuple(d * CM3_REV for d in (2, 4, 8, 16))  # pump1..pump4, m3/rad
D_MAX = 30 * CM3_REV  # the variable pump's maximum displacement: the sum of the four
G_GEAR = 5.4e-12  # m3/(s.Pa): gear pumps' pump-line leakage
G_PISTON = 2.7e-12  # m3/(s.Pa): the axial piston pump's
G_MOTOR = 5.4e-12  # m3/(s.Pa): motor-line leakage
G_R = 7.23e-7  # m3/(s.Pa^0.5): distribution valve fully open
PERIOD = 0.01  # s

PUMP_INPUTS = ("pump1_on", "pump2_on", "pump3_on", "pump4_on")


def code_displacement(code, displacements=PUMP_DISPLACEMENTS):
    """Displacement (m3/rad) delivering with pump code `code`: bit i-1 set
    means pump i delivers."""
    return sum(d for i, d in enumerate(displacements) if code >> i & 1)


def code_inputs(code):
    return {name: bool(code >> i & 1) for i, name in enumerate(PUMP_INPUTS)}


def toggles(a, b):
    """How many on/off valves change state between codes a and b."""
    return bin(a ^ b).count("1")


class SpeedPI:
    """PI on the speed error, in rad/s of motor speed (its output times q_s
    is a flow).

    Anti-windup by clamping (conditional integration): the integrator holds
    while the actuator is at a limit and the error would drive it further
    into it, so the loop comes off a limit (a full-flow acceleration, a
    closed valve) without the overshoot of an integral that kept growing.
    The integral is also bounded by `i_limit` as a last resort.
    """

    def __init__(self, kp, ki, period=PERIOD, i_limit=50.0):
        self.kp, self.ki, self.period, self.i_limit = kp, ki, period, i_limit
        self.integral = 0.0

    def reset(self):
        self.integral = 0.0

    def candidate(self, error):
        """The integral after this sample if it may integrate."""
        return max(-self.i_limit, min(self.i_limit, self.integral + self.ki * error * self.period))

    def output(self, error, integral):
        return self.kp * error + integral


class FlowDemand:
    """Flow the supply must deliver for the motor to follow the demand:
    q_s * (w_demand + PI(w_demand - w)) + leakage estimate.

    The leakage estimate G_pump p_p + G_motor p_s uses the measured
    pressures (for the digital pump G_pump is that of the pumps that
    deliver, `DigitalPump`); without it the integrator alone would have to find the 10..30 %
    of the flow that leakage takes at high load, which is slow.

    Gains (kp = 0.05, ki = 4 /s, the same for all five strategies): the
    feedforward and the leakage estimate do nearly all the work and the PI
    only trims, so the loop crosses over near ki/(2 pi) = 0.6 Hz.  kp must
    stay small because the flow-to-speed path has the lightly damped 20 Hz
    mode of the line compliance against the motor: with kp = 0.5 the loop
    sustained a 20 Hz limit cycle of +-4 rad/s (b, c); from 0.05 down, the
    hold error no longer improves (tried over kp 0..0.2, ki 2..15 on the full
    cycle).
    `step(w_demand, meas, q_min, q_max, leakage=None)` returns the flow
    demand clamped to what the actuator can give and whether it is at a
    limit; the caller passes the actuator's range, which is what the
    anti-windup needs, and may pass its own leakage estimate instead of
    `leakage(meas)` (the digital pump's, of the pumps that deliver).
    Below `w_stop` the demand is a stop: zero flow and a reset integrator, so
    a standing machine neither creeps on a stale integral nor wastes flow
    holding a pressure it does not need.
    """

    def __init__(self, kp=0.05, ki=4.0, period=PERIOD, g_pump=G_GEAR, g_motor=G_MOTOR, q_s=Q_S, w_stop=0.5):
        self.pi = SpeedPI(kp, ki, period)
        self.g_pump, self.g_motor, self.q_s, self.w_stop = g_pump, g_motor, q_s, w_stop

    def reset(self):
        self.pi.reset()

    def leakage(self, meas, pump_share=1.0):
        """G_pump p_p + G_motor p_s; `pump_share` of G_pump where only some
        of the pumps deliver."""
        return (self.g_pump * pump_share * max(meas["pump_pressure"], 0.0)
                + self.g_motor * max(meas["motor_pressure"], 0.0))

    def step(self, w_demand, meas, q_min, q_max, leakage=None):
        if w_demand < self.w_stop:
            self.pi.reset()
            return 0.0, 0
        e = w_demand - meas["motor_speed"]
        leak = self.leakage(meas) if leakage is None else leakage
        base = self.q_s * w_demand + leak
        cand = self.pi.candidate(e)
        q = base + self.q_s * self.pi.output(e, cand)
        limit = 1 if q > q_max else -1 if q < q_min else 0
        if limit * e <= 0:  # not pushing further into a limit: integrate
            self.pi.integral = cand
        q = base + self.q_s * self.pi.output(e, self.pi.integral)
        return min(max(q, q_min), q_max), limit


class CodeQuantizer:
    """Pump code for a displacement demand, with hysteresis and a minimum
    dwell.

    The code nearest the demand is taken only once the demand has left the
    present code's band by more than `hysteresis` steps of the smallest pump
    beyond the half step (so a demand hovering at a half step does not make
    the valves chatter), and not until `dwell` has passed since the last
    change (40 ms, twice the valves' 20 ms lag, lets a valve travel 86 % of
    its stroke before it may be asked to go back; it caps the switching rate
    at 25 Hz).  The speed loop's integrator then dithers between the two
    neighbouring codes when the demand lies between them, which is how a
    digital pump at constant speed gives an average flow between its steps.
    """

    def __init__(self, displacements=PUMP_DISPLACEMENTS, hysteresis=0.1, dwell=0.04):
        self.disp = [code_displacement(c, displacements) for c in range(1 << len(displacements))]
        self.step_size = min(displacements)
        self.hysteresis, self.dwell = hysteresis, dwell
        self.code, self.t_change = 0, -math.inf

    def reset(self, code=0):
        self.code, self.t_change = code, -math.inf

    def nearest(self, displacement):
        return min(range(len(self.disp)), key=lambda c: (abs(self.disp[c] - displacement), c))

    def __call__(self, t, displacement):
        if t - self.t_change < self.dwell - 1e-9:
            return self.code
        if abs(self.disp[self.code] - displacement) > (0.5 + self.hysteresis) * self.step_size:
            new = self.nearest(displacement)
            if new != self.code:
                self.code, self.t_change = new, t
        return self.code


class Ramp:
    """The inverter's speed ramp: the shaft speed moves toward its set point
    at no more than `rate` (rad/s^2) and stays within [w_min, w_max].

    Default: 0 to 50 Hz in 0.5 s (309 rad/s^2, 100 Hz/s), the same for
    acceleration and deceleration.  The Altivar's ramps are settable; 0.5 s is
    short but within what an 11 kW motor can follow with four gear pumps on its
    shaft, and a slower ramp only lengthens the code-change transients of (b).
    """

    def __init__(self, w_min=W_10HZ, w_max=W_50HZ, ramp_time=0.5, period=PERIOD, w0=W_50HZ):
        self.w_min, self.w_max, self.period = w_min, w_max, period
        self.rate = W_50HZ / ramp_time
        self.w0 = min(max(w0, w_min), w_max)
        self.speed = self.w0

    def reset(self):
        self.speed = self.w0

    def __call__(self, target):
        target = min(max(target, self.w_min), self.w_max)
        dw = self.rate * self.period
        self.speed = min(max(target, self.speed - dw), self.speed + dw)
        return self.speed


@dataclass
class Command:
    """What a controller sent, for the record (the FMU inputs plus the
    flow demand behind them)."""

    inputs: dict
    flow_demand: float
    code: int = 0  # pump code (digital); 0 otherwise
    continuous: float = math.nan  # the continuous command: speed, displacement or opening


class Controller:
    fmu = "digital"
    label = ""
    continuous_name = ""  # which continuous command `Command.continuous` holds

    def __init__(self, period=PERIOD):
        self.period = period

    def reset(self):
        pass

    def initial(self):
        """Inputs before the first measurement (initialisation mode): the
        machine starts from a stop."""
        raise NotImplementedError

    def step(self, t, w_demand, meas):
        raise NotImplementedError


class DigitalPump(Controller):
    """What (a) and (b) share: the pump-line leakage estimate of the pumps
    that deliver.

    Each gear pump leaks from its own outlet only while it delivers, in
    proportion to its size (docs/model.md §9.2), so the nominal G_p, which
    the paper measured with all four delivering, is scaled by the present
    code's share of the 30 cm3/rev.  With the full G_p at every code the
    estimate overstated the leakage (2.5 times at code 6) and grew with the
    measured pressure: a positive feedback from pressure to flow that, under
    the creep's heavy load, kept (b) in a 1.4 Hz limit cycle of +-4 rad/s
    (2.0 rad/s RMS on the creep, against 0.06 with this estimate; measured
    2026-12-16).  The code is the one in force, whose valves may still be on
    their way: the estimate lags by their 20 ms, which the PI takes up.
    """

    def leakage(self, meas):
        return self.demand.leakage(meas, self.quantizer.disp[self.quantizer.code] / D_MAX)


class DigitalFixedSpeed(DigitalPump):
    """(a) The digital pump at constant shaft speed (50 Hz), valve fully open:
    the pump code closest to the flow demand, through `CodeQuantizer`."""

    label = "(a) digital pump, 50 Hz"

    def __init__(self, period=PERIOD, pump_speed=W_50HZ, kp=0.05, ki=4.0, hysteresis=0.1, dwell=0.04,
                 displacements=PUMP_DISPLACEMENTS):
        super().__init__(period)
        self.pump_speed = pump_speed
        self.demand = FlowDemand(kp, ki, period)
        self.quantizer = CodeQuantizer(displacements, hysteresis, dwell)
        self.q_max = max(self.quantizer.disp) * pump_speed

    def reset(self):
        self.demand.reset()
        self.quantizer.reset()

    def initial(self):
        return {**code_inputs(0), "pump_speed": self.pump_speed, "valve_opening": 1.0}

    def step(self, t, w_demand, meas):
        q, _ = self.demand.step(w_demand, meas, 0.0, self.q_max, leakage=self.leakage(meas))
        code = self.quantizer(t, q / self.pump_speed)
        return Command({**code_inputs(code), "pump_speed": self.pump_speed, "valve_opening": 1.0}, q, code)


class DigitalVariableSpeed(DigitalPump):
    """(b) The digital pump on the inverter: the smallest code that can
    deliver the flow demand at 50 Hz, and the shaft speed that makes that code
    deliver exactly the demand.

    Why the smallest code at the highest speed: it leaves the fine part of
    the flow to the continuous speed, so the flow has no steps once the ramp
    has arrived; it keeps the delivering gear pumps fast, where their
    volumetric efficiency is best, and the induction motor near its rated
    point, where motor and inverter losses are lowest (docs/model.md §9.6:
    the study runs with those losses on); and the
    speed stays in the upper part of its range (c/(c+1) of 50 Hz and above
    for code c), so a code change needs only a short ramp.  The other choice,
    the largest code at low speed, would run the motor in its worst region.

    The target code moves up as soon as the demand exceeds what it can give
    at 50 Hz, and down only once the code below could give the demand at
    `downshift` (95 %) of 50 Hz, so a demand near a boundary does not shuttle
    the code.  The inverter cannot jump, so while the ramp is under way the
    code actually applied is the nearest one for the speed the shaft has now
    (`CodeQuantizer`, with its hysteresis and dwell): during a transition the
    flow error is then at most about half a pump step, and none once the speed
    has arrived.  Flows below what the smallest pump gives at 10 Hz are
    dithered between code 0 and 1 by the speed loop, as in (a).  With no
    flow demanded (a stop) the shaft idles at 10 Hz.
    """

    label = "(b) digital pump + inverter"
    continuous_name = "pump_speed"

    def __init__(self, period=PERIOD, kp=0.05, ki=4.0, hysteresis=0.1, dwell=0.04, ramp_time=0.5,
                 w_min=W_10HZ, w_max=W_50HZ, downshift=0.95, displacements=PUMP_DISPLACEMENTS):
        super().__init__(period)
        self.demand = FlowDemand(kp, ki, period)
        self.quantizer = CodeQuantizer(displacements, hysteresis, dwell)
        self.ramp = Ramp(w_min, w_max, ramp_time, period, w0=w_max)
        self.w_max, self.downshift = w_max, downshift
        self.q_max = max(self.quantizer.disp) * w_max
        self.by_size = sorted(range(1, len(self.quantizer.disp)), key=lambda c: self.quantizer.disp[c])
        self.target = 0

    def reset(self):
        self.demand.reset()
        self.quantizer.reset()
        self.ramp.reset()
        self.target = 0

    def initial(self):
        return {**code_inputs(0), "pump_speed": self.ramp.speed, "valve_opening": 1.0}

    def target_code(self, q):
        """Smallest code able to deliver q at w_max, with the downshift
        hysteresis around the present target."""
        disp = self.quantizer.disp
        if q <= 0.0:
            self.target = 0
            return 0
        by_size = self.by_size
        up = next((c for c in by_size if disp[c] * self.w_max >= q), by_size[-1])
        down = next((c for c in by_size if disp[c] * self.w_max * self.downshift >= q), by_size[-1])
        if self.target == 0 or disp[up] > disp[self.target]:
            self.target = up  # the present code cannot deliver q even at full speed
        elif disp[down] < disp[self.target]:
            self.target = down
        return self.target

    def step(self, t, w_demand, meas):
        q, _ = self.demand.step(w_demand, meas, 0.0, self.q_max, leakage=self.leakage(meas))
        target = self.target_code(q)
        # a standing machine idles at the inverter's lowest speed: the idling
        # pumps' circulation and drag and the motor's no-load losses fall
        # with the speed (0.5 to 1.2 kW at 28 to 50 Hz, 4.6 kJ over the cycle)
        w_set = q / self.quantizer.disp[target] if target else self.ramp.w_min
        w = self.ramp(w_set)
        code = self.quantizer(t, q / w)
        return Command({**code_inputs(code), "pump_speed": w, "valve_opening": 1.0}, q, code, w)


class VariableDisplacement(Controller):
    """(c) The axial piston pump at 50 Hz: displacement command = flow demand /
    (w_p D_max), clamped to 0..1.  The swash plate's own 50 ms lag is the
    FMU's; the leakage estimate uses the piston pump's smaller G_p."""

    fmu = "variable"
    label = "(c) variable-displacement pump"
    continuous_name = "displacement_command"

    def __init__(self, period=PERIOD, pump_speed=W_50HZ, kp=0.05, ki=4.0, d_max=D_MAX):
        super().__init__(period)
        self.pump_speed, self.d_max = pump_speed, d_max
        self.demand = FlowDemand(kp, ki, period, g_pump=G_PISTON)

    def reset(self):
        self.demand.reset()

    def initial(self):
        return {"displacement_command": 0.0, "pump_speed": self.pump_speed, "valve_opening": 1.0}

    def step(self, t, w_demand, meas):
        q_max = self.pump_speed * self.d_max
        q, _ = self.demand.step(w_demand, meas, 0.0, q_max)
        cmd = q / q_max
        return Command({"displacement_command": cmd, "pump_speed": self.pump_speed, "valve_opening": 1.0}, q, 0, cmd)


class ValveThrottle(Controller):
    """(d) Fixed full flow: all four pumps at 50 Hz, the proportional valve
    meters the flow the motor needs and the relief valve takes the rest.

    The opening is the flow demand (speed PI + feedforward + motor-line
    leakage) divided by what the fully open valve passes at the measured
    pressure drop, u = Q / (G_r sqrt(p_p - p_s)): the orifice law inverted, so
    the PI sees a loop gain that does not change with the pressure drop.
    `opening` fixes the valve instead (e.g. 1.0: the plain start-up of the
    core FMU, used to check the runner against the reference traces).
    At a stop the valve closes and the whole flow goes over the relief valve,
    as it would in a circuit with a fixed pump and no unloading valve.
    """

    label = "(d) full flow, throttled, excess over the relief valve"
    continuous_name = "valve_opening"

    def __init__(self, period=PERIOD, pump_speed=W_50HZ, kp=0.05, ki=4.0, g_r=G_R, opening=None,
                 min_drop=1e4):
        super().__init__(period)
        self.pump_speed, self.g_r, self.opening, self.min_drop = pump_speed, g_r, opening, min_drop
        self.demand = FlowDemand(kp, ki, period)
        self.all_on = code_inputs(15)

    def reset(self):
        self.demand.reset()

    def initial(self):
        u = 0.0 if self.opening is None else self.opening
        return {**self.all_on, "pump_speed": self.pump_speed, "valve_opening": u}

    def step(self, t, w_demand, meas):
        if self.opening is not None:
            return Command({**self.all_on, "pump_speed": self.pump_speed, "valve_opening": self.opening},
                           math.nan, 15, self.opening)
        drop = max(meas["pump_pressure"] - meas["motor_pressure"], self.min_drop)
        q_open = self.g_r * math.sqrt(drop)  # what the valve passes fully open now
        leak = self.demand.g_motor * max(meas["motor_pressure"], 0.0)  # pump leakage is upstream of the valve
        q, _ = self.demand.step(w_demand, meas, 0.0, q_open, leakage=leak)
        u = q / q_open
        return Command({**self.all_on, "pump_speed": self.pump_speed, "valve_opening": u}, q, 15, u)


class OpenCentre(Controller):
    """(e) Fixed full flow, the excess unloaded through an open-centre
    (bypass) valve at a pressure margin over the load: all four gear pumps
    turn at 50 Hz and deliver 30 cm3/rev; a pressure-compensating bypass
    holds the pump pressure `margin` above the motor line and sends to tank
    whatever the metering valve does not pass.

    The FMU has no such valve: its only path from the pump line to tank is
    the relief valve, whose opening pressure is a fixed parameter (it cannot
    follow the load during a run).  So the FMU models the metered part of
    the circuit and the runner adds the bypassed part from the FMU's own
    outputs (`runner.open_centre`).  In the FMU the four pumps deliver all
    the time (pump code 15), and `pump_speed` is not the shaft speed but the
    stand-in for the compensator's metered flow: `pump_speed * 30 cm3/rev` is
    the flow the bypass lets into the pump line, the flow demand of the
    shared speed loop.  The distribution valve's opening is set so that it
    passes that flow, less the pumps' estimated leakage (which is upstream
    of it), at the margin: `u = (Q - G_p p_p) / (G_r sqrt(margin))` (fully
    open above G_r sqrt(margin), where the drop grows beyond the margin as
    it would).  The pumps' leakage at the pump-line pressure stays in the FMU
    (`pump_leakage` = the four pumps' slip, docs/model.md §9.2); their
    friction at 50 Hz, the bypassed flow's power and the electric motor are
    evaluated by the runner with the formulas of docs/model.md §9.2 and §9.6.
    """

    label = "(e) fixed pump, open-centre bypass"
    continuous_name = "valve_opening"

    def __init__(self, period=PERIOD, pump_speed=W_50HZ, kp=0.05, ki=4.0, g_r=G_R, margin=10e5,
                 displacements=PUMP_DISPLACEMENTS):
        super().__init__(period)
        self.pump_speed, self.g_r, self.margin = pump_speed, g_r, margin
        self.d_total = sum(displacements)
        self.q_full = self.d_total * pump_speed
        self.demand = FlowDemand(kp, ki, period)
        self.all_on = code_inputs(15)

    def reset(self):
        self.demand.reset()

    def initial(self):
        return {**self.all_on, "pump_speed": 0.0, "valve_opening": 0.0}

    def step(self, t, w_demand, meas):
        q, _ = self.demand.step(w_demand, meas, 0.0, self.q_full)
        # the valve passes the metered flow less the pumps' leakage, which is upstream of it
        q_valve = max(q - self.demand.g_pump * max(meas["pump_pressure"], 0.0), 0.0)
        u = min(1.0, q_valve / (self.g_r * math.sqrt(self.margin)))
        return Command({**self.all_on, "pump_speed": q / self.d_total, "valve_opening": u}, q, 15, u)


class FixedInputs(Controller):
    """The paper's own run: fixed inputs, no speed loop (its 20 dm3/min case,
    figures 7 and 8: pumps 1-3, 14 cm3/rev, at the shaft speed that gives 20
    dm3/min, valve fully open; tests/scenarios.json "flow_20lpm").  The test
    stand set that speed with its inverter, so with the loss models on the
    runner turns `inverter` on for it as for (b)."""

    label = "(paper) pumps 1-3 at 20 dm3/min, open loop"

    def __init__(self, period=PERIOD, code=7, flow=20e-3 / 60, valve_opening=1.0,
                 displacements=PUMP_DISPLACEMENTS):
        super().__init__(period)
        self.code = code
        self.pump_speed = flow / code_displacement(code, displacements)
        self.valve_opening = valve_opening

    def initial(self):
        return {**code_inputs(self.code), "pump_speed": self.pump_speed, "valve_opening": self.valve_opening}

    def step(self, t, w_demand, meas):
        return Command(self.initial(), self.pump_speed * code_displacement(self.code), self.code)


STRATEGIES = {
    "a": DigitalFixedSpeed,
    "b": DigitalVariableSpeed,
    "c": VariableDisplacement,
    "d": ValveThrottle,
    "e": OpenCentre,
    "p": FixedInputs,
}


def make(strategy, **kwargs):
    return STRATEGIES[strategy](**kwargs)
