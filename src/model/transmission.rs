//! The transmission of docs/model.md, assembled from its components: the
//! pump's displacement elements and losses (`pump`), the distribution valve
//! and the orifice law (`orifice`), the relief valve (`relief`), the lines
//! and their make-up valves (`lines`), the motor's shaft (`shaft`) and the
//! electric drive (`drive`). Each component owns its flows and their
//! partial derivatives; this file owns the state layout, the conservation
//! equations that join them, the inputs over a step, and the energy
//! accounting. Nothing here knows of FMI or of the integrator.

use super::drive::{Drive, DriveEval};
use super::lines::Lines;
use super::orifice::{orifice_with, Laminar, Valve};
use super::pump::{Elements, LossEval, Pump, PumpCoefficients, ELEMENTS};
use super::relief::{Relief, ReliefEval};
use super::shaft::{Motion, Shaft, ShaftEval, STICTION};
use super::stiction::Stiction;
use super::{Physics, Unknown};
use crate::solver::{HybridSystem, Jacobian, StateJacobian, Vector, Watch};
use crate::variables::transmission::{nominal, vr, Inputs, Locals, Outputs, Parameters};
use crate::variables::{variable_in, ModelKind, MODELS};
use nalgebra::SMatrix;

/// Implicit continuous states: p_p, p_s, w_s, and the relief valve's lag state.
pub const NX: usize = 4;
/// Quadratures: the energy integrals.
pub const NQ: usize = 13;
/// Event indicators: stiction, relief valve, pump-line and motor-line make-up.
pub const NE: usize = 4;

pub const PP: usize = 0;
pub const PS: usize = 1;
pub const WS: usize = 2;
pub const QZ: usize = 3;

pub const E_PUMP: usize = 0;
pub const E_LOAD: usize = 1;
pub const E_RELIEF: usize = 2;
pub const E_VALVE: usize = 3;
pub const E_LEAKAGE: usize = 4;
pub const E_FRICTION: usize = 5;
pub const E_MAKEUP: usize = 6;
pub const E_SHAFT: usize = 7;
pub const E_MOTOR_FRICTION: usize = 8;
pub const E_PUMP_FRICTION: usize = 9;
pub const E_IDLE: usize = 10;
pub const E_MOTOR_LOSS: usize = 11;
pub const E_INVERTER_LOSS: usize = 12;

pub const EV_STICTION: usize = 0;
pub const EV_RELIEF: usize = 1;
pub const EV_MAKEUP_P: usize = 2;
pub const EV_MAKEUP_S: usize = 3;

pub const EVENT_NAMES: [&str; NE] = [
    "motor stiction",
    "relief valve",
    "pump-line make-up valve",
    "motor-line make-up valve",
];

/// Nominal magnitudes of the states, the table's (100 bar, about 1000 rpm,
/// 60 l/min: the pumps' full flow is 44 l/min at the default 1475 rpm).
/// The integrator's absolute tolerances are the relative one times these,
/// as the reference's are, and Model Exchange importers scale theirs by
/// the same nominals.
pub const STATE_SCALE: [f64; NX] = [
    nominal::PUMP_PRESSURE,
    nominal::MOTOR_PRESSURE,
    nominal::MOTOR_SPEED,
    nominal::RELIEF_LAG_FLOW,
];
/// Scales the line-pressure indicators to order one.
const PER_PRESSURE: f64 = 1e-6;

/// The discrete state, switched only at located events.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Modes {
    /// The motor shaft held by stiction, or which way it turns.
    pub motion: Motion,
    /// p_p is above the relief valve's opening pressure.
    pub relief_open: bool,
    /// The pump line draws make-up oil from tank (p_p < 0).
    pub makeup_p: bool,
    /// The motor line draws make-up oil from tank (p_s < 0).
    pub makeup_s: bool,
}

/// Real inputs that enter the right-hand side smoothly, in the column order
/// of the input Jacobian and of the input rates (a model without one has
/// a zero column).
pub const NU: usize = 5;
pub const REAL_INPUTS: [u32; NU] = [
    vr::PUMP_SPEED,
    vr::VALVE_OPENING,
    vr::LOAD_TORQUE,
    vr::DISPLACEMENT_COMMAND,
    vr::EXTERNAL_TORQUE,
];
const U_SPEED: usize = 0;
const U_OPENING: usize = 1;
const U_LOAD: usize = 2;
const U_COMMAND: usize = 3;
const U_EXTERNAL: usize = 4;

/// The inputs' rates over a communication step (docs/model.md §12): the
/// Real inputs are `u + u' (t - t0)` from `t0`, bounded as declared.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Ramp {
    pub t0: f64,
    pub rates: [f64; NU],
    pub on: bool,
}

/// The smooth inputs at one time.
#[derive(Clone, Copy, Debug)]
struct Smooth {
    speed: f64,
    opening: f64,
    load: f64,
    external: f64,
}

/// The components' constants, derived from the parameters and the inputs
/// by `refresh`: the right-hand side multiplies by these instead of
/// dividing at every evaluation.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Coefficients {
    pub pump: PumpCoefficients,
    pub relief: Relief,
    pub lines: Lines,
    pub shaft: Shaft,
    pub valve: Valve,
    pub drive: Drive,
    pub laminar: Laminar,
    /// The paper's model as it stands by default: inputs constant over
    /// the step, a pump-line leakage that does not follow the delivering
    /// displacement, no Coulomb friction of the motor's own, no loss
    /// accounting. The right-hand side then takes a path with those terms
    /// left out (it is the one the start-up benchmark measures).
    pub lean: bool,
}

impl Coefficients {
    pub fn of(
        pump: Pump,
        p: &Parameters,
        inputs: &Inputs,
        elements: &Elements,
        ramp: &Ramp,
    ) -> Self {
        let pump = PumpCoefficients::of(pump, p, inputs, elements, ramp.rates[U_COMMAND]);
        let shaft = Shaft::of(p);
        let drive = Drive::of(p);
        let lean = !ramp.on
            && pump.leak_per_disp == 0.0
            && !pump.losses.on
            && !drive.on
            && shaft.coulomb_per_pa == 0.0
            && shaft.coulomb_fixed == 0.0;
        Coefficients {
            pump,
            relief: Relief::of(p),
            lines: Lines::of(p),
            shaft,
            valve: Valve {
                conductance: p.valve_conductance,
            },
            drive,
            laminar: Laminar::of(p.laminar_pressure),
            lean,
        }
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Transmission {
    pub pump: Pump,
    pub params: Parameters,
    /// The inputs in force, and their rates over the step.
    pub inputs: Inputs,
    pub ramp: Ramp,
    pub modes: Modes,
    pub elements: Elements,
    /// Derived from the rest by `refresh`.
    pub k: Coefficients,
}

/// Flows and their partial derivatives at one point, shared by the
/// right-hand side, the Jacobian and the outputs so that they cannot
/// disagree.
struct Flows {
    u: Smooth,
    q_p: f64,
    dq_p_dt: f64,
    disp: f64,
    disp_rate: f64,
    /// The pump line's leakage conductance (it follows the delivering
    /// displacement with the gear pumps' loss model).
    g_p: f64,
    q_r: f64,
    dq_r: f64,
    /// The valve's orifice term and conductance, q_r = g_r f_r.
    f_r: f64,
    g_r: f64,
    q_mp: f64,
    dq_mp: f64,
    q_ms: f64,
    dq_ms: f64,
    relief: ReliefEval,
    shaft: ShaftEval,
}

/// What the pump shaft and the wire take, at one point (accounting only).
struct ShaftPower {
    losses: LossEval,
    /// pump_shaft_torque and its derivative by p_p.
    torque: f64,
    dtorque_dp: f64,
    drive: DriveEval,
}

impl Transmission {
    pub fn new(pump: Pump, params: Parameters, inputs: Inputs) -> Self {
        let elements = Elements::at_commands(pump, &inputs, 0.0);
        let ramp = Ramp::default();
        Transmission {
            k: Coefficients::of(pump, &params, &inputs, &elements, &ramp),
            pump,
            params,
            inputs,
            ramp,
            modes: Modes::default(),
            elements,
        }
    }

    /// A fresh transmission of model `MODELS[index]`, which must be one.
    pub fn of_model(index: usize) -> Self {
        let ModelKind::Transmission(pump) = MODELS[index].kind else {
            panic!("model {index} is not a transmission");
        };
        Self::new(
            pump.into(),
            Parameters::for_model(index),
            Inputs::for_model(index),
        )
    }

    /// Recompute the coefficients after the parameters changed.
    pub fn refresh(&mut self) {
        self.k = Coefficients::of(
            self.pump,
            &self.params,
            &self.inputs,
            &self.elements,
            &self.ramp,
        );
        // An ideal swash plate (T_d = 0) is where its command puts it: the
        // importer's state for it then reads that, as `displacement` does.
        if let Elements::States(y) = &mut self.elements {
            if self.k.pump.lag <= 0.0 {
                *y = self.pump.commands(&self.inputs);
            }
        }
    }

    /// Element positions y_i and their rates at time t.
    pub fn element_positions(&self, t: f64) -> ([f64; ELEMENTS], [f64; ELEMENTS]) {
        self.elements.positions(&self.k.pump, t)
    }

    /// New inputs, with their rates, from time t on. Where the elements'
    /// commands change (or ramp), their lag is re-referenced at t under the
    /// old commands first, so y_i stays continuous. (Only there: an
    /// importer's clock may move back to any time after the last command
    /// change, and the closed form must hold there.)
    pub fn set_inputs(&mut self, t: f64, inputs: &Inputs, rates: &[f64]) {
        let mut ramp = Ramp {
            t0: t,
            ..Ramp::default()
        };
        for (r, &x) in ramp.rates.iter_mut().zip(rates) {
            *r = x;
        }
        ramp.on = ramp.rates.iter().any(|&r| r != 0.0);
        let command_moves = ramp.rates[U_COMMAND] != 0.0 || self.ramp.rates[U_COMMAND] != 0.0;
        if command_moves || self.pump.commands(inputs) != self.k.pump.commands {
            self.elements = self.elements.rebased(&self.k.pump, t);
        }
        self.inputs = inputs.clone();
        self.ramp = ramp;
        self.refresh();
    }

    /// The smooth inputs at time t.
    #[inline(always)]
    fn smooth(&self, t: f64) -> Smooth {
        let i = &self.inputs;
        if !self.ramp.on {
            return Smooth {
                speed: i.pump_speed,
                opening: i.valve_opening,
                load: i.load_torque,
                external: i.external_torque,
            };
        }
        let dt = t - self.ramp.t0;
        let r = &self.ramp.rates;
        Smooth {
            speed: (i.pump_speed + r[U_SPEED] * dt).max(0.0),
            opening: i.valve_opening + r[U_OPENING] * dt,
            load: (i.load_torque + r[U_LOAD] * dt).max(0.0),
            external: i.external_torque + r[U_EXTERNAL] * dt,
        }
    }

    /// The inputs' rates in force at time t, where they are inside their
    /// bounds (a bounded input held at its bound does not move).
    fn input_rates(&self, t: f64) -> [f64; NU] {
        if !self.ramp.on {
            return [0.0; NU];
        }
        let u = self.smooth(t);
        let mut r = self.ramp.rates;
        if u.speed <= 0.0 {
            r[U_SPEED] = 0.0;
        }
        if !(0.0..=1.0).contains(&u.opening) {
            r[U_OPENING] = 0.0;
        }
        if u.load <= 0.0 {
            r[U_LOAD] = 0.0;
        }
        r
    }

    /// The paper's initial state (docs/model.md §8a) at time t0, with y_i = s_i.
    pub fn initialize(&mut self, t0: f64) -> Vector<NX> {
        self.elements = match self.elements {
            Elements::Lagging { .. } => Elements::at_commands(self.pump, &self.inputs, t0),
            Elements::States(_) => Elements::States(self.pump.commands(&self.inputs)),
        };
        self.ramp.t0 = t0;
        self.refresh();
        let u = self.smooth(t0);
        let q_p0: f64 = u.speed * self.elements.displacement(&self.k.pump, t0).0;
        let g = self.k.valve.at(u.opening);
        let p_o = self.params.relief_pressure;
        let p_p = if q_p0 <= 0.0 {
            0.0
        } else if g <= 0.0 {
            p_o
        } else {
            (q_p0 / g).powi(2).min(p_o)
        };
        let x = Vector::<NX>::from([p_p, 0.0, 0.0, 0.0]);
        let shaft = self.k.shaft.eval(x[PS], u.load, u.external, false);
        self.modes = Modes {
            motion: STICTION.at_rest(shaft.driving, shaft.resisting),
            relief_open: p_p > p_o,
            makeup_p: p_p < 0.0,
            makeup_s: false,
        };
        x
    }

    fn flows(&self, t: f64, x: &Vector<NX>) -> Flows {
        self.flows_with::<true, false>(t, x)
    }

    /// The flows, with their derivatives only when `D`; `LEAN` only where
    /// the coefficients are lean (`Coefficients::lean`), which leaves out
    /// what is 0 there.
    #[inline(always)]
    fn flows_with<const D: bool, const LEAN: bool>(&self, t: f64, x: &Vector<NX>) -> Flows {
        let k = &self.k;
        let m = &self.modes;
        let u = if LEAN {
            let i = &self.inputs;
            Smooth {
                speed: i.pump_speed,
                opening: i.valve_opening,
                load: i.load_torque,
                external: i.external_torque,
            }
        } else {
            self.smooth(t)
        };
        let (disp, disp_rate) = self.elements.displacement(&k.pump, t);
        let lam = &k.laminar;
        let (fr, dfr) = orifice_with::<D>(x[PP] - x[PS], lam);
        let g_r = k.valve.at(u.opening);
        let (q_mp, dq_mp) = k.lines.makeup::<D>(x[PP], m.makeup_p, lam);
        let (q_ms, dq_ms) = k.lines.makeup::<D>(x[PS], m.makeup_s, lam);
        Flows {
            q_p: u.speed * disp,
            dq_p_dt: u.speed * disp_rate,
            disp,
            disp_rate,
            g_p: if LEAN {
                k.pump.leak_fixed
            } else {
                k.pump.leakage(disp)
            },
            q_r: g_r * fr,
            dq_r: g_r * dfr,
            f_r: fr,
            g_r,
            q_mp,
            dq_mp,
            q_ms,
            dq_ms,
            relief: k
                .relief
                .eval::<D>(x[PP], x[QZ], m.relief_open, m.makeup_p, lam),
            shaft: if LEAN {
                ShaftEval {
                    driving: k.shaft.displacement * x[PS] + u.external,
                    resisting: u.load,
                    dresisting_dps: 0.0,
                    motor_friction: 0.0,
                }
            } else {
                k.shaft.eval(x[PS], u.load, u.external, m.makeup_s)
            },
            u,
        }
    }

    /// The state derivatives (eqs. 1-3 and 5) from the flows at x.
    #[inline(always)]
    fn state_rates(&self, f: &Flows, x: &Vector<NX>) -> Vector<NX> {
        let k = &self.k;
        let l = &k.lines;
        let (pp, ps, ws) = (x[PP], x[PS], x[WS]);
        Vector::<NX>::from([
            // The valve flow, behind a square root, arrives last: the other
            // terms are summed and scaled meanwhile, and it enters through
            // one product with its conductance already over the capacitance.
            (f.q_p - f.g_p * pp - f.relief.q + f.q_mp) * l.inv_c_p - f.f_r * (f.g_r * l.inv_c_p),
            (f.q_ms - k.shaft.displacement * ws - k.shaft.leakage * ps) * l.inv_c_s
                + f.f_r * (f.g_r * l.inv_c_s),
            k.shaft.acceleration(&f.shaft, ws, self.modes.motion),
            f.relief.rate,
        ])
    }

    /// The pump shaft's and the wire's powers at time t: accounting only,
    /// evaluated when a loss model is on.
    fn shaft_power(&self, t: f64, f: &Flows, pp: f64) -> ShaftPower {
        let k = &self.k;
        let (positions, _) = self.element_positions(t);
        let w = f.u.speed;
        let losses = k.pump.losses.eval(
            &positions,
            &k.pump.displacements,
            pp,
            self.modes.makeup_p,
            w,
        );
        let torque = pp * f.disp + losses.friction + losses.idle;
        ShaftPower {
            torque,
            dtorque_dp: f.disp + losses.dfriction_dp,
            drive: k.drive.eval(w, torque),
            losses,
        }
    }

    fn accounting(&self) -> bool {
        self.k.pump.losses.on || self.k.drive.on
    }

    /// The integrands of the energy integrals (docs/model.md §10).
    #[inline(always)]
    fn powers<const LEAN: bool>(&self, t: f64, f: &Flows, x: &Vector<NX>) -> Vector<NQ> {
        let k = &self.k;
        let (pp, ps, ws) = (x[PP], x[PS], x[WS]);
        // |w_s| as the mode has it: smooth inside a mode.
        let abs_ws = ws * self.modes.motion.sign();
        let mut e = Vector::<NQ>::zeros();
        e[E_PUMP] = pp * f.q_p;
        e[E_LOAD] = f.u.load * abs_ws;
        e[E_RELIEF] = pp * f.relief.q;
        e[E_VALVE] = (pp - ps) * f.q_r;
        e[E_LEAKAGE] = f.g_p * pp * pp + k.shaft.leakage * ps * ps;
        e[E_FRICTION] = k.shaft.viscous * ws * ws;
        e[E_MAKEUP] = pp * f.q_mp + ps * f.q_ms;
        e[E_SHAFT] = -f.u.external * ws;
        if LEAN {
            return e;
        }
        e[E_MOTOR_FRICTION] = f.shaft.motor_friction * abs_ws;
        if self.accounting() {
            let s = self.shaft_power(t, f, pp);
            e[E_PUMP_FRICTION] = f.u.speed * s.losses.friction;
            e[E_IDLE] = f.u.speed * s.losses.idle;
            e[E_MOTOR_LOSS] = s.drive.motor;
            e[E_INVERTER_LOSS] = s.drive.inverter;
        }
        e
    }

    pub fn stored_energy(&self, x: &Vector<NX>) -> f64 {
        self.k.shaft.kinetic(x[WS]) + self.k.lines.stored(x[PP], x[PS])
    }

    /// The outputs at (t, x) with the energies `e` and the largest
    /// pressures since the last communication point, `peaks`.
    pub fn outputs(&self, t: f64, x: &Vector<NX>, e: &Vector<NQ>, peaks: &Vector<NX>) -> Outputs {
        let f = self.flows_with::<false, false>(t, x);
        let (torque, power) = if self.accounting() {
            let s = self.shaft_power(t, &f, x[PP]);
            let p = s.torque * f.u.speed + s.drive.motor + s.drive.inverter;
            (s.torque, p)
        } else {
            let t = x[PP] * f.disp;
            (t, t * f.u.speed)
        };
        let ratio = |num: f64, den: f64| if den > 0.0 { num / den } else { 0.0 };
        let pump_shaft = e[E_PUMP] + e[E_PUMP_FRICTION] + e[E_IDLE];
        let electric = pump_shaft + e[E_MOTOR_LOSS] + e[E_INVERTER_LOSS];
        let useful = e[E_LOAD] + e[E_SHAFT];
        Outputs {
            pump_pressure: x[PP],
            motor_pressure: x[PS],
            motor_speed: x[WS],
            relief_flow: f.relief.q,
            pump_flow: f.q_p,
            valve_flow: f.q_r,
            pump_torque: x[PP] * f.disp,
            motor_torque: self.k.shaft.motor_torque(x[PS]),
            E_pump: e[E_PUMP],
            E_load: e[E_LOAD],
            E_relief: e[E_RELIEF],
            E_valve: e[E_VALVE],
            E_leakage: e[E_LEAKAGE],
            E_friction: e[E_FRICTION],
            E_stored: self.stored_energy(x),
            efficiency: ratio(useful, e[E_PUMP]),
            E_makeup: e[E_MAKEUP],
            E_shaft: e[E_SHAFT],
            pump_pressure_peak: peaks[PP],
            motor_pressure_peak: peaks[PS],
            E_motor_friction: e[E_MOTOR_FRICTION],
            E_pump_friction: e[E_PUMP_FRICTION],
            E_idle: e[E_IDLE],
            E_motor_loss: e[E_MOTOR_LOSS],
            E_inverter_loss: e[E_INVERTER_LOSS],
            E_pump_shaft: pump_shaft,
            E_electric: electric,
            pump_shaft_torque: torque,
            electric_power: power,
            wire_efficiency: ratio(useful, electric),
            // The solver's counters are not physics: the simulation fills them.
            solver_steps: 0,
            solver_rhs_evaluations: 0,
            solver_jacobian_evaluations: 0,
            solver_events: 0,
        }
    }

    /// The relief valve's lag state, the swash plate's position, and every
    /// state derivative.
    pub fn locals(&self, t: f64, x: &Vector<NX>) -> Locals {
        let (dx, de) = self.rhs(t, x);
        let (y, dy) = self.element_positions(t);
        Locals {
            relief_lag_flow: x[QZ],
            der_pump_pressure: dx[PP],
            der_motor_pressure: dx[PS],
            der_motor_speed: dx[WS],
            der_relief_lag_flow: dx[QZ],
            der_E_pump: de[E_PUMP],
            der_E_load: de[E_LOAD],
            der_E_relief: de[E_RELIEF],
            der_E_valve: de[E_VALVE],
            der_E_leakage: de[E_LEAKAGE],
            der_E_friction: de[E_FRICTION],
            der_E_makeup: de[E_MAKEUP],
            der_E_shaft: de[E_SHAFT],
            der_E_motor_friction: de[E_MOTOR_FRICTION],
            der_E_pump_friction: de[E_PUMP_FRICTION],
            der_E_idle: de[E_IDLE],
            der_E_motor_loss: de[E_MOTOR_LOSS],
            der_E_inverter_loss: de[E_INVERTER_LOSS],
            // (The digital pump's positions are in closed form, not variables.)
            displacement: y[0],
            der_displacement: dy[0],
        }
    }

    /// The state part of the Jacobian from the flows and their partials.
    #[inline(always)]
    fn state_jacobian(&self, t: f64, f: &Flows, x: &Vector<NX>) -> StateJacobian<NX> {
        let k = &self.k;
        let l = &k.lines;
        let r = &f.relief;
        let mut j = SMatrix::<f64, NX, NX>::zeros();
        j[(PP, PP)] = (-f.g_p - f.dq_r - r.dq_dp + f.dq_mp) * l.inv_c_p;
        j[(PP, PS)] = f.dq_r * l.inv_c_p;
        j[(PP, QZ)] = -r.dq_ds * l.inv_c_p;
        j[(PS, PP)] = f.dq_r * l.inv_c_s;
        j[(PS, PS)] = (-f.dq_r - k.shaft.leakage + f.dq_ms) * l.inv_c_s;
        j[(PS, WS)] = -k.shaft.displacement * l.inv_c_s;
        let [a_ps, a_ws, _, _] = k.shaft.acceleration_partials(&f.shaft, self.modes.motion);
        j[(WS, PS)] = a_ps;
        j[(WS, WS)] = a_ws;
        j[(QZ, PP)] = r.drate_dp;
        j[(QZ, QZ)] = r.drate_ds;
        // The explicit time dependence: the lags in closed form (and the
        // gear pumps' slip following them), and inputs that ramp.
        let mut fx_t = Vector::<NX>::zeros();
        fx_t[PP] = (f.dq_p_dt - k.pump.leak_per_disp * f.disp_rate * x[PP]) * l.inv_c_p;
        if self.ramp.on {
            let b = self.input_partials(f, x);
            let rates = self.input_rates(t);
            for (c, &rate) in rates.iter().enumerate() {
                // The command's ramp is in the closed form's rate already.
                if c != U_COMMAND {
                    for row in 0..NX {
                        fx_t[row] += b[(row, c)] * rate;
                    }
                }
            }
        }
        StateJacobian { fx_x: j, fx_t }
    }

    /// The partial derivatives of the state derivatives by the smooth
    /// inputs, at the inputs in force.
    fn input_partials(&self, f: &Flows, x: &Vector<NX>) -> SMatrix<f64, NX, NU> {
        let l = &self.k.lines;
        let (pp, ps) = (x[PP], x[PS]);
        let mut b = SMatrix::<f64, NX, NU>::zeros();
        // pump_speed: Q_p = w_p * disp.
        b[(PP, U_SPEED)] = f.disp * l.inv_c_p;
        // valve_opening: Q_r = u G_r f(dp).
        let dqr_du = self.k.valve.by_opening(f.u.opening) * f.f_r;
        b[(PP, U_OPENING)] = -dqr_du * l.inv_c_p;
        b[(PS, U_OPENING)] = dqr_du * l.inv_c_s;
        // load_torque and external_torque: I dw/dt = d - M sgn(w) - ...
        let [_, _, by_load, by_external] = self
            .k
            .shaft
            .acceleration_partials(&f.shaft, self.modes.motion);
        b[(WS, U_LOAD)] = by_load;
        b[(WS, U_EXTERNAL)] = by_external;
        // displacement_command: through the lag it moves no derivative at
        // once; an ideal actuator (T_d = 0) passes it straight to Q_p.
        let dqp_ds = f.u.speed * self.displacement_gain();
        b[(PP, U_COMMAND)] =
            (dqp_ds - self.k.pump.leak_per_disp * self.displacement_gain() * pp) * l.inv_c_p;
        let _ = ps;
        b
    }

    fn pressure_indicators(&self, x: &Vector<NX>) -> [f64; 3] {
        [
            self.k.relief.margin(x[PP]) * PER_PRESSURE,
            x[PP] * PER_PRESSURE,
            x[PS] * PER_PRESSURE,
        ]
    }
}

impl HybridSystem<NX, NQ, NE> for Transmission {
    type Mode = Modes;
    /// The pressures' peaks are outputs.
    const TRACK_MAXIMA: [bool; NX] = [true, true, false, false];

    fn mode(&self) -> Modes {
        self.modes
    }

    #[inline(always)]
    fn rhs(&self, t: f64, x: &Vector<NX>) -> (Vector<NX>, Vector<NQ>) {
        if self.k.lean {
            let f = self.flows_with::<false, true>(t, x);
            (self.state_rates(&f, x), self.powers::<true>(t, &f, x))
        } else {
            let f = self.flows_with::<false, false>(t, x);
            (self.state_rates(&f, x), self.powers::<false>(t, &f, x))
        }
    }

    // Inlined into the Rosenbrock stages: as a call, the stage's state and
    // derivatives would pass through memory on the step's critical path.
    #[inline(always)]
    fn rhs_x(&self, t: f64, x: &Vector<NX>) -> Vector<NX> {
        if self.k.lean {
            self.state_rates(&self.flows_with::<false, true>(t, x), x)
        } else {
            self.state_rates(&self.flows_with::<false, false>(t, x), x)
        }
    }

    // `flows_with` rather than `flows`, to be inlined here too; `flows`
    // stays a call for the Model Exchange and output-gradient users.
    #[inline(always)]
    fn jacobian_x(&self, t: f64, x: &Vector<NX>) -> StateJacobian<NX> {
        self.state_jacobian(t, &self.flows_with::<true, false>(t, x), x)
    }

    fn jacobian(&self, t: f64, x: &Vector<NX>) -> Jacobian<NX, NQ> {
        let k = &self.k;
        let f = self.flows(t, x);
        let (pp, ps, ws) = (x[PP], x[PS], x[WS]);
        let StateJacobian { fx_x: j, fx_t } = self.state_jacobian(t, &f, x);
        let r = &f.relief;
        let sign = self.modes.motion.sign();
        let mut jq = SMatrix::<f64, NQ, NX>::zeros();
        jq[(E_PUMP, PP)] = f.q_p;
        jq[(E_LOAD, WS)] = f.u.load * sign;
        jq[(E_RELIEF, PP)] = r.q + pp * r.dq_dp;
        jq[(E_RELIEF, QZ)] = pp * r.dq_ds;
        jq[(E_VALVE, PP)] = f.q_r + (pp - ps) * f.dq_r;
        jq[(E_VALVE, PS)] = -f.q_r - (pp - ps) * f.dq_r;
        jq[(E_LEAKAGE, PP)] = 2.0 * f.g_p * pp;
        jq[(E_LEAKAGE, PS)] = 2.0 * k.shaft.leakage * ps;
        jq[(E_FRICTION, WS)] = 2.0 * k.shaft.viscous * ws;
        jq[(E_MAKEUP, PP)] = f.q_mp + pp * f.dq_mp;
        jq[(E_MAKEUP, PS)] = f.q_ms + ps * f.dq_ms;
        jq[(E_SHAFT, WS)] = -f.u.external;
        jq[(E_MOTOR_FRICTION, PS)] = f.shaft.dresisting_dps * ws * sign;
        jq[(E_MOTOR_FRICTION, WS)] = f.shaft.motor_friction * sign;
        let mut fq_t = Vector::<NQ>::zeros();
        fq_t[E_PUMP] = pp * f.dq_p_dt;
        fq_t[E_LEAKAGE] = k.pump.leak_per_disp * f.disp_rate * pp * pp;
        if self.accounting() {
            let s = self.shaft_power(t, &f, pp);
            let w = f.u.speed;
            jq[(E_PUMP_FRICTION, PP)] = w * s.losses.dfriction_dp;
            jq[(E_MOTOR_LOSS, PP)] = s.drive.dmotor_dt * s.dtorque_dp;
            jq[(E_INVERTER_LOSS, PP)] = s.drive.dinverter_dt * s.dtorque_dp;
            // Through the positions in closed form: d/dt of the losses.
            let (_, dy) = self.element_positions(t);
            let l = &s.losses;
            let dfric_dt: f64 = (0..ELEMENTS).map(|i| l.dfriction_dy[i] * dy[i]).sum();
            let didle_dt: f64 = (0..ELEMENTS).map(|i| l.didle_dy[i] * dy[i]).sum();
            fq_t[E_PUMP_FRICTION] = w * dfric_dt;
            fq_t[E_IDLE] = w * didle_dt;
            let dtorque_dt = pp * f.disp_rate + dfric_dt + didle_dt;
            fq_t[E_MOTOR_LOSS] = s.drive.dmotor_dt * dtorque_dt;
            fq_t[E_INVERTER_LOSS] = s.drive.dinverter_dt * dtorque_dt;
        }
        if self.ramp.on {
            let bq = self.quadrature_input_partials(t, &f, x);
            let rates = self.input_rates(t);
            for (c, &rate) in rates.iter().enumerate() {
                if c != U_COMMAND {
                    for row in 0..NQ {
                        fq_t[row] += bq[(row, c)] * rate;
                    }
                }
            }
        }
        Jacobian {
            fx_x: j,
            fq_x: jq,
            fx_t,
            fq_t,
        }
    }

    fn indicators(&self, t: f64, x: &Vector<NX>) -> Vector<NE> {
        let [relief, makeup_p, makeup_s] = self.pressure_indicators(x);
        let u = self.smooth(t);
        let e = self
            .k
            .shaft
            .eval(x[PS], u.load, u.external, self.modes.makeup_s);
        Vector::<NE>::from([
            STICTION.indicator(
                e.driving,
                e.resisting,
                x[WS],
                self.modes.motion,
                self.k.shaft.free(u.load),
            ),
            relief,
            makeup_p,
            makeup_s,
        ])
    }

    fn watch(&self) -> [Watch; NE] {
        let side = |on: bool, rising_when_on: bool| {
            if on == rising_when_on {
                Watch::Rising
            } else {
                Watch::Falling
            }
        };
        [
            // Stuck: breaks away when |d| rises above R. Forwards: sticks
            // or reverses when w_s falls through zero; backwards, rises.
            if self.modes.motion.rising() {
                Watch::Rising
            } else {
                Watch::Falling
            },
            side(self.modes.relief_open, false),
            side(self.modes.makeup_p, true),
            side(self.modes.makeup_s, true),
        ]
    }

    fn switch(&mut self, k: usize, t: f64, x: &mut Vector<NX>) {
        match k {
            EV_STICTION => {
                let u = self.smooth(t);
                let e = self
                    .k
                    .shaft
                    .eval(x[PS], u.load, u.external, self.modes.makeup_s);
                // A turning shaft's event is its reaching rest: w_s is 0
                // there (the located point may be past it, by a rounding
                // error or by an importer's coarse step), whether it then
                // sticks or goes on through zero.
                let (motion, rest) =
                    STICTION.after_event(e.driving, e.resisting, self.modes.motion);
                if rest {
                    x[WS] = 0.0;
                }
                self.modes.motion = motion;
            }
            EV_RELIEF => self.modes.relief_open = !self.modes.relief_open,
            EV_MAKEUP_P => self.modes.makeup_p = !self.modes.makeup_p,
            EV_MAKEUP_S => self.modes.makeup_s = !self.modes.makeup_s,
            _ => {}
        }
    }
}

// ------------------------------------------------------------ Model Exchange

/// The most continuous states a transmission shows an importer: x, the
/// energies, and the swash plate's position.
pub const NS: usize = NX + NQ + 1;
/// Where the swash plate's position sits in the importer's state vector.
pub const Y0: usize = NX + NQ;

impl Transmission {
    /// Model Exchange: a continuous command (the swash plate's) changes
    /// between events, so its lag is a continuous state of the importer's;
    /// on/off commands change only at events, where the closed form is
    /// re-referenced, so the gear pumps' lags stay in closed form.
    pub fn for_model_exchange(&mut self) {
        if self.pump == Pump::Variable {
            self.elements = Elements::States(self.pump.commands(&self.inputs));
            self.refresh();
        }
    }

    fn position_is_state(&self) -> bool {
        matches!(self.elements, Elements::States(_)) && self.k.pump.lag > 0.0
    }

    /// Whether the swash plate's position lags its command: a state of the
    /// importer's in Model Exchange, in closed form in Co-Simulation. Its
    /// partial derivatives are the same in both, and Co-Simulation's
    /// directional derivatives need them too.
    fn position_lags(&self) -> bool {
        self.pump == Pump::Variable && self.k.pump.lag > 0.0
    }

    /// How many continuous states this transmission shows an importer.
    pub fn me_states(&self) -> usize {
        Y0 + usize::from(matches!(self.elements, Elements::States(_)))
    }

    /// Partial derivatives of every state derivative (x, the energies,
    /// the swash plate's position) by the full state and by the Real
    /// inputs, in the current modes.
    pub fn full_jacobian(
        &self,
        t: f64,
        x: &Vector<NX>,
    ) -> (SMatrix<f64, NS, NS>, SMatrix<f64, NS, NU>) {
        let j = self.jacobian(t, x);
        let mut a = SMatrix::<f64, NS, NS>::zeros();
        for r in 0..NX {
            for c in 0..NX {
                a[(r, c)] = j.fx_x[(r, c)];
            }
        }
        for r in 0..NQ {
            for c in 0..NX {
                a[(NX + r, c)] = j.fq_x[(r, c)];
            }
        }
        // The swash plate: Q_p = w_p D_max y_d, its leakage and losses,
        // and T_d dy_d/dt = s - y_d.
        if self.position_lags() {
            let f = self.flows(t, x);
            let w_p = f.u.speed;
            let q = self.k.pump.displacements[0];
            a[(PP, Y0)] = w_p * q * self.k.lines.inv_c_p;
            a[(NX + E_PUMP, Y0)] = x[PP] * w_p * q;
            if self.accounting() {
                let s = self.shaft_power(t, &f, x[PP]);
                let dloss = s.losses.dfriction_dy[0] + s.losses.didle_dy[0];
                let dtorque = x[PP] * q + dloss;
                a[(NX + E_PUMP_FRICTION, Y0)] = w_p * dloss;
                a[(NX + E_MOTOR_LOSS, Y0)] = s.drive.dmotor_dt * dtorque;
                a[(NX + E_INVERTER_LOSS, Y0)] = s.drive.dinverter_dt * dtorque;
            }
            a[(Y0, Y0)] = -1.0 / self.k.pump.lag;
        }
        (a, self.input_jacobian(t, x))
    }

    /// The quadratures' partial derivatives by the smooth inputs.
    fn quadrature_input_partials(&self, t: f64, f: &Flows, x: &Vector<NX>) -> SMatrix<f64, NQ, NU> {
        let (pp, ps, ws) = (x[PP], x[PS], x[WS]);
        let mut b = SMatrix::<f64, NQ, NU>::zeros();
        b[(E_PUMP, U_SPEED)] = pp * f.disp;
        let dqr_du = self.k.valve.by_opening(f.u.opening) * f.f_r;
        b[(E_VALVE, U_OPENING)] = (pp - ps) * dqr_du;
        b[(E_LOAD, U_LOAD)] = ws * self.modes.motion.sign();
        b[(E_SHAFT, U_EXTERNAL)] = -ws;
        let gain = self.displacement_gain();
        b[(E_PUMP, U_COMMAND)] = pp * f.u.speed * gain;
        b[(E_LEAKAGE, U_COMMAND)] = self.k.pump.leak_per_disp * gain * pp * pp;
        if self.accounting() {
            let s = self.shaft_power(t, f, pp);
            let w = f.u.speed;
            let l = &s.losses;
            b[(E_PUMP_FRICTION, U_SPEED)] = l.friction + w * l.dfriction_dw;
            b[(E_IDLE, U_SPEED)] = l.idle + w * l.didle_dw;
            let dtorque_dw = l.dfriction_dw + l.didle_dw;
            b[(E_MOTOR_LOSS, U_SPEED)] = s.drive.dmotor_dw + s.drive.dmotor_dt * dtorque_dw;
            b[(E_INVERTER_LOSS, U_SPEED)] = s.drive.dinverter_dt * dtorque_dw;
            // An ideal swash plate: the command is the position.
            if gain > 0.0 {
                let dloss =
                    (l.dfriction_dy[0] + l.didle_dy[0]) / self.params.max_displacement * gain;
                let dtorque = pp * gain + dloss;
                b[(E_PUMP_FRICTION, U_COMMAND)] = w * dloss;
                b[(E_MOTOR_LOSS, U_COMMAND)] = s.drive.dmotor_dt * dtorque;
                b[(E_INVERTER_LOSS, U_COMMAND)] = s.drive.dinverter_dt * dtorque;
            }
        }
        b
    }

    /// Partial derivatives of the state derivatives by the Real inputs
    /// (REAL_INPUTS' order). A bounded input at its bound has the
    /// derivative from inside the range. Beyond it (an input ramped past
    /// its bound) the clamped `valve_opening` and `displacement_command`
    /// have 0, where the clamp holds them; `pump_speed` and `load_torque`
    /// keep the derivative from inside.
    pub fn input_jacobian(&self, t: f64, x: &Vector<NX>) -> SMatrix<f64, NS, NU> {
        let f = self.flows(t, x);
        let bx = self.input_partials(&f, x);
        let bq = self.quadrature_input_partials(t, &f, x);
        let mut b = SMatrix::<f64, NS, NU>::zeros();
        for c in 0..NU {
            for r in 0..NX {
                b[(r, c)] = bx[(r, c)];
            }
            for r in 0..NQ {
                b[(NX + r, c)] = bq[(r, c)];
            }
        }
        // With the swash plate's position lagging, the command moves its rate.
        if self.position_lags() && (0.0..=1.0).contains(&self.inputs.displacement_command) {
            b[(Y0, U_COMMAND)] = 1.0 / self.k.pump.lag;
        }
        b
    }

    /// d(displacement)/d(displacement_command) now: nonzero only for a
    /// variable pump with an ideal actuator and a command inside [0, 1].
    fn displacement_gain(&self) -> f64 {
        let s = self.inputs.displacement_command;
        if self.pump == Pump::Variable && self.k.pump.lag <= 0.0 && (0.0..=1.0).contains(&s) {
            self.params.max_displacement
        } else {
            0.0
        }
    }

    /// The gradient of the Real output or local with value reference `v`
    /// by the full state and by the Real inputs, or None if `v` is not one.
    pub fn output_gradient(
        &self,
        t: f64,
        x: &Vector<NX>,
        e: &Vector<NQ>,
        v: u32,
    ) -> Option<([f64; NS], [f64; NU])> {
        let l = &self.k.lines;
        let f = self.flows(t, x);
        let (mut gx, mut gu) = ([0.0; NS], [0.0; NU]);
        // A position that lags moves the flow and torque through it.
        let position_lags = self.position_lags();
        let q0 = self.k.pump.displacements[0];
        let gain = self.displacement_gain();
        let w = f.u.speed;
        let ratio_gradient = |gx: &mut [f64; NS], num: &[usize], den: &[usize]| {
            let (n, d): (f64, f64) = (
                num.iter().map(|&i| e[i]).sum(),
                den.iter().map(|&i| e[i]).sum(),
            );
            if d > 0.0 {
                for &i in num {
                    gx[NX + i] += 1.0 / d;
                }
                for &i in den {
                    gx[NX + i] -= n / (d * d);
                }
            }
        };
        match v {
            vr::PUMP_PRESSURE | vr::PUMP_PRESSURE_PEAK => gx[PP] = 1.0,
            vr::MOTOR_PRESSURE | vr::MOTOR_PRESSURE_PEAK => gx[PS] = 1.0,
            vr::MOTOR_SPEED => gx[WS] = 1.0,
            vr::RELIEF_LAG_FLOW => gx[QZ] = 1.0,
            vr::RELIEF_FLOW => {
                gx[PP] = f.relief.dq_dp;
                gx[QZ] = f.relief.dq_ds;
            }
            vr::PUMP_FLOW => {
                gu[U_SPEED] = f.disp;
                gu[U_COMMAND] = w * gain;
                if position_lags {
                    gx[Y0] = w * q0;
                }
            }
            vr::VALVE_FLOW => {
                gx[PP] = f.dq_r;
                gx[PS] = -f.dq_r;
                gu[U_OPENING] = self.k.valve.by_opening(f.u.opening) * f.f_r;
            }
            vr::PUMP_TORQUE => {
                gx[PP] = f.disp;
                gu[U_COMMAND] = x[PP] * gain;
                if position_lags {
                    gx[Y0] = x[PP] * q0;
                }
            }
            vr::PUMP_SHAFT_TORQUE | vr::ELECTRIC_POWER => {
                let s = self.shaft_power(t, &f, x[PP]);
                let l = &s.losses;
                let dt_dw = l.dfriction_dw + l.didle_dw;
                let dt_dy0 = x[PP] * q0 + l.dfriction_dy[0] + l.didle_dy[0];
                let (dt_ds, dt_dy) = (
                    dt_dy0 / self.params.max_displacement * gain,
                    if position_lags { dt_dy0 } else { 0.0 },
                );
                if v == vr::PUMP_SHAFT_TORQUE {
                    gx[PP] = s.dtorque_dp;
                    gu[U_SPEED] = dt_dw;
                    gu[U_COMMAND] = dt_ds;
                    if position_lags {
                        gx[Y0] = dt_dy;
                    }
                } else {
                    // P_e = w T + P_Lm(w, T) + P_Li(w, T).
                    let by_t = w + s.drive.dmotor_dt + s.drive.dinverter_dt;
                    gx[PP] = by_t * s.dtorque_dp;
                    gu[U_SPEED] = s.torque + by_t * dt_dw + s.drive.dmotor_dw;
                    gu[U_COMMAND] = by_t * dt_ds;
                    if position_lags {
                        gx[Y0] = by_t * dt_dy;
                    }
                }
            }
            vr::MOTOR_TORQUE => gx[PS] = self.k.shaft.displacement,
            vr::E_PUMP => gx[NX + E_PUMP] = 1.0,
            vr::E_LOAD => gx[NX + E_LOAD] = 1.0,
            vr::E_RELIEF => gx[NX + E_RELIEF] = 1.0,
            vr::E_VALVE => gx[NX + E_VALVE] = 1.0,
            vr::E_LEAKAGE => gx[NX + E_LEAKAGE] = 1.0,
            vr::E_FRICTION => gx[NX + E_FRICTION] = 1.0,
            vr::E_MAKEUP => gx[NX + E_MAKEUP] = 1.0,
            vr::E_SHAFT => gx[NX + E_SHAFT] = 1.0,
            vr::E_MOTOR_FRICTION => gx[NX + E_MOTOR_FRICTION] = 1.0,
            vr::E_PUMP_FRICTION => gx[NX + E_PUMP_FRICTION] = 1.0,
            vr::E_IDLE => gx[NX + E_IDLE] = 1.0,
            vr::E_MOTOR_LOSS => gx[NX + E_MOTOR_LOSS] = 1.0,
            vr::E_INVERTER_LOSS => gx[NX + E_INVERTER_LOSS] = 1.0,
            vr::E_PUMP_SHAFT => {
                for i in [E_PUMP, E_PUMP_FRICTION, E_IDLE] {
                    gx[NX + i] = 1.0;
                }
            }
            vr::E_ELECTRIC => {
                for i in [
                    E_PUMP,
                    E_PUMP_FRICTION,
                    E_IDLE,
                    E_MOTOR_LOSS,
                    E_INVERTER_LOSS,
                ] {
                    gx[NX + i] = 1.0;
                }
            }
            vr::E_STORED => {
                gx[PP] = l.c_p * x[PP];
                gx[PS] = l.c_s * x[PS];
                gx[WS] = self.k.shaft.inertia * x[WS];
            }
            vr::EFFICIENCY => ratio_gradient(&mut gx, &[E_LOAD, E_SHAFT], &[E_PUMP]),
            vr::WIRE_EFFICIENCY => ratio_gradient(
                &mut gx,
                &[E_LOAD, E_SHAFT],
                &[
                    E_PUMP,
                    E_PUMP_FRICTION,
                    E_IDLE,
                    E_MOTOR_LOSS,
                    E_INVERTER_LOSS,
                ],
            ),
            vr::DISPLACEMENT if position_lags => gx[Y0] = 1.0,
            // With an ideal swash plate the position is the clamped command.
            vr::DISPLACEMENT => gu[U_COMMAND] = gain / self.params.max_displacement,
            _ => return None,
        }
        Some((gx, gu))
    }

    /// The Real inputs of this transmission's model, in column order, with
    /// their columns.
    pub fn real_inputs(model: usize) -> impl Iterator<Item = (usize, u32)> {
        REAL_INPUTS
            .into_iter()
            .enumerate()
            .filter(move |&(_, v)| variable_in(model, v).is_some())
    }

    /// The importer's states beyond x and the energies: the swash plate's
    /// position, when it is one.
    pub fn extra_states(&self) -> &[f64] {
        match &self.elements {
            Elements::States(y) => &y[..1],
            Elements::Lagging { .. } => &[],
        }
    }

    /// Takes the importer's extra states (as many as `extra_states` has);
    /// an ideal swash plate's stays at its command.
    pub fn set_extra_states(&mut self, v: &[f64]) {
        if !self.position_is_state() {
            return;
        }
        if let (Elements::States(y), Some(&y0)) = (&mut self.elements, v.first()) {
            y[0] = y0;
        }
    }

    /// The extra states' derivatives at time t.
    pub fn extra_derivatives(&self, t: f64, out: &mut [f64]) {
        if let Some(o) = out.first_mut() {
            *o = self.element_positions(t).1[0];
        }
    }
}

impl Physics<NX, NQ, NE> for Transmission {
    type Parameters = Parameters;
    type Inputs = Inputs;
    type Outputs = Outputs;
    type Locals = Locals;

    const STATE_SCALE: [f64; NX] = STATE_SCALE;
    /// The table's: 10 kJ for the energies, 1 J for the small make-up work.
    const QUADRATURE_SCALE: [f64; NQ] = [
        nominal::E_PUMP,
        nominal::E_LOAD,
        nominal::E_RELIEF,
        nominal::E_VALVE,
        nominal::E_LEAKAGE,
        nominal::E_FRICTION,
        nominal::E_MAKEUP,
        nominal::E_SHAFT,
        nominal::E_MOTOR_FRICTION,
        nominal::E_PUMP_FRICTION,
        nominal::E_IDLE,
        nominal::E_MOTOR_LOSS,
        nominal::E_INVERTER_LOSS,
    ];
    const EVENT_NAMES: [&'static str; NE] = EVENT_NAMES;
    const REAL_INPUTS: &'static [u32] = &REAL_INPUTS;
    const SOLVER_COUNTERS: [u32; 4] = [
        vr::SOLVER_STEPS,
        vr::SOLVER_RHS_EVALUATIONS,
        vr::SOLVER_JACOBIAN_EVALUATIONS,
        vr::SOLVER_EVENTS,
    ];

    fn of_model(index: usize) -> Self {
        Transmission::of_model(index)
    }
    fn parameters(&self) -> &Parameters {
        &self.params
    }
    fn parameters_mut(&mut self) -> &mut Parameters {
        &mut self.params
    }
    fn inputs(&self) -> &Inputs {
        &self.inputs
    }
    fn set_inputs(&mut self, t: f64, inputs: &Inputs, rates: &[f64]) {
        Transmission::set_inputs(self, t, inputs, rates)
    }
    fn set_mode(&mut self, mode: Modes) {
        self.modes = mode;
    }
    fn align_free_motion(&mut self, t: f64, x: &Vector<NX>) {
        if self.k.shaft.free(self.smooth(t).load) {
            self.modes.motion = Stiction::aligned(x[WS], self.modes.motion);
        }
    }
    fn refresh(&mut self) {
        Transmission::refresh(self)
    }
    fn check_parameters(&self) -> Result<(), String> {
        Relief::check(&self.params)?;
        Drive::check(&self.params)
    }
    fn initialize(&mut self, t0: f64) -> Vector<NX> {
        Transmission::initialize(self, t0)
    }
    fn outputs(&self, t: f64, x: &Vector<NX>, q: &Vector<NQ>, peaks: &Vector<NX>) -> Outputs {
        Transmission::outputs(self, t, x, q, peaks)
    }
    fn locals(&self, t: f64, x: &Vector<NX>) -> Locals {
        Transmission::locals(self, t, x)
    }
    fn max_internal_steps(&self) -> u64 {
        self.params.max_internal_steps.max(1) as u64
    }

    fn check(
        &self,
        model: usize,
        now: f64,
        x: &Vector<NX>,
        mode: &Modes,
        importer_owns_x: bool,
    ) -> Result<(), String> {
        if MODELS.get(model).map(|m| m.kind) != Some(ModelKind::Transmission(self.pump.kind())) {
            return Err("the state belongs to another model".into());
        }
        if mode.motion.stuck() && x[WS] != 0.0 && !importer_owns_x {
            return Err("the shaft is held by stiction but turning".into());
        }
        if !(self.ramp.t0.is_finite() && self.ramp.rates.iter().all(|r| r.is_finite()))
            || self.ramp.on != self.ramp.rates.iter().any(|&r| r != 0.0)
        {
            return Err("the inputs' rates are corrupt".into());
        }
        self.elements.check(now)?;
        let derived = Coefficients::of(
            self.pump,
            &self.params,
            &self.inputs,
            &self.elements,
            &self.ramp,
        );
        if self.k != derived {
            return Err("the derived coefficients disagree with the parameters".into());
        }
        self.check_parameters()
    }

    fn describe_mode(m: &Modes) -> String {
        format!(
            "shaft {:?}, relief open {}, make-up pump line {}, motor line {}",
            m.motion, m.relief_open, m.makeup_p, m.makeup_s
        )
    }

    fn for_model_exchange(&mut self) {
        Transmission::for_model_exchange(self)
    }
    fn extra_states(&self) -> &[f64] {
        Transmission::extra_states(self)
    }
    fn set_extra_states(&mut self, v: &[f64]) {
        Transmission::set_extra_states(self, v)
    }
    fn extra_derivatives(&self, t: f64, out: &mut [f64]) {
        Transmission::extra_derivatives(self, t, out)
    }

    fn gradient(
        &self,
        t: f64,
        x: &Vector<NX>,
        q: &Vector<NQ>,
        unknown: Unknown,
        gx: &mut [f64],
        gu: &mut [f64],
    ) -> bool {
        let (rx, ru) = match unknown {
            Unknown::Derivative(i) if i < NS => {
                let (a, b) = self.full_jacobian(t, x);
                (
                    std::array::from_fn::<f64, NS, _>(|c| a[(i, c)]),
                    std::array::from_fn::<f64, NU, _>(|c| b[(i, c)]),
                )
            }
            Unknown::Derivative(_) => return false,
            Unknown::Output(v) => match self.output_gradient(t, x, q, v) {
                Some(g) => g,
                None => return false,
            },
        };
        for (o, r) in gx.iter_mut().zip(rx) {
            *o = r;
        }
        for (o, r) in gu.iter_mut().zip(ru) {
            *o = r;
        }
        true
    }
}
