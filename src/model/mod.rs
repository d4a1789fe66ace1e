//! The physics of `MODEL.md`: the seed paper's equations 1-5 with the
//! documented completions. Nothing here knows of FMI or of the integrator:
//! it maps parameters, inputs, discrete modes and the continuous state to
//! derivatives, their Jacobian, event indicators and outputs.

use crate::solver::{HybridSystem, Jacobian, StateJacobian, Vector, Watch};
use crate::variables::{Inputs, Locals, Outputs, Parameters};
use nalgebra::SMatrix;

/// Continuous states: p_p, p_s, w_s, Q_z.
pub const NX: usize = 4;
/// Quadratures: the energy integrals.
pub const NQ: usize = 7;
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

/// Nominal magnitudes of the states: 100 bar, about 1000 rpm, 60 l/min
/// (the pumps' full flow is 43 l/min). The integrator's absolute
/// tolerances are the relative one times these, as the reference's are,
/// and Model Exchange importers scale theirs by the same nominals.
pub const STATE_SCALE: [f64; NX] = [1e7, 1e7, 100.0, 1e-3];
// Reciprocals: the indicators are evaluated at every step.
const PER_PRESSURE: f64 = 1e-6;
const PER_SPEED: f64 = 0.1;
const PER_TORQUE: f64 = 0.1;

/// The discrete state, switched only at located events.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Modes {
    /// The motor shaft is held by stiction (w_s = 0).
    pub stuck: bool,
    /// p_p is above the relief valve's opening pressure.
    pub relief_open: bool,
    /// The pump line draws make-up oil from tank (p_p < 0).
    pub makeup_p: bool,
    /// The motor line draws make-up oil from tank (p_s < 0).
    pub makeup_s: bool,
}

/// Which pump feeds the pump line; everything downstream is one code.
///
/// Either pump is a set of up to four displacement elements: element i adds
/// y_i q_i to the displacement, and its position y_i lags its command s_i
/// with the pump's time constant. The digital pump's elements are the four
/// gear pumps behind their on/off valves (s_i in {0, 1}, T_v); the variable
/// pump is one element, the swash plate (s in [0, 1], D_max, T_d).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Pump {
    /// Four switched fixed-displacement gear pumps (DigitalHydrostaticTransmission).
    Switched,
    /// One variable-displacement axial piston pump (HydrostaticTransmission).
    Variable,
}

impl Pump {
    /// The pump of the FMU with this model identifier.
    pub fn of_model(identifier: &str) -> Option<Pump> {
        match identifier {
            "DigitalHydrostaticTransmission" => Some(Pump::Switched),
            "HydrostaticTransmission" => Some(Pump::Variable),
            _ => None,
        }
    }

    /// The elements' commands s_i.
    pub fn commands(self, i: &Inputs) -> [f64; 4] {
        match self {
            Pump::Switched => {
                [i.pump1_on, i.pump2_on, i.pump3_on, i.pump4_on].map(|b| if b { 1.0 } else { 0.0 })
            }
            Pump::Variable => [i.displacement_command.clamp(0.0, 1.0), 0.0, 0.0, 0.0],
        }
    }

    /// The elements' displacements q_i.
    pub fn displacements(self, p: &Parameters) -> [f64; 4] {
        match self {
            Pump::Switched => [
                p.pump1_displacement,
                p.pump2_displacement,
                p.pump3_displacement,
                p.pump4_displacement,
            ],
            Pump::Variable => [p.max_displacement, 0.0, 0.0, 0.0],
        }
    }

    /// The time constant of the elements' lag (0: they follow at once).
    pub fn time_constant(self, p: &Parameters) -> f64 {
        match self {
            Pump::Switched => p.switching_time_constant,
            Pump::Variable => p.displacement_time_constant,
        }
    }
}

/// The displacement elements' positions y_i in closed form: with the commands
/// s_i constant since `t_ref`, y_i(t) = s_i + (y_i(t_ref) - s_i) exp(-(t - t_ref)/T).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Valves {
    pub y_ref: [f64; 4],
    pub t_ref: f64,
}

/// The regularised signed square root of MODEL.md item 4 and its derivative.
pub fn orifice(x: f64, dp_t: f64) -> (f64, f64) {
    orifice_with::<true>(x, &Laminar::of(dp_t))
}

/// The constants of the laminar cubic, computed once per parameter set.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Laminar {
    pub dp_t: f64,
    pub inv_dp_t2: f64,
    pub inv_4_sqrt_dp_t: f64,
}

impl Laminar {
    pub fn of(dp_t: f64) -> Self {
        Laminar {
            dp_t,
            inv_dp_t2: 1.0 / (dp_t * dp_t),
            inv_4_sqrt_dp_t: 0.25 / dp_t.sqrt(),
        }
    }
}

/// `orifice`, with the derivative only when `D` (the right-hand side needs
/// none; the Jacobian does).
#[inline(always)]
fn orifice_with<const D: bool>(x: f64, l: &Laminar) -> (f64, f64) {
    let a = x.abs();
    if a >= l.dp_t {
        let r = a.sqrt();
        (r.copysign(x), if D { 0.5 / r } else { 0.0 })
    } else {
        let z2 = x * x * l.inv_dp_t2;
        (
            x * (5.0 - z2) * l.inv_4_sqrt_dp_t,
            if D {
                (5.0 - 3.0 * z2) * l.inv_4_sqrt_dp_t
            } else {
                0.0
            },
        )
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Model {
    pub pump: Pump,
    pub params: Parameters,
    pub inputs: Inputs,
    pub modes: Modes,
    pub valves: Valves,
    /// Derived from `params` by `refresh`: the right-hand side multiplies
    /// by these instead of dividing at every evaluation.
    pub k: Coefficients,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Coefficients {
    pub c_p: f64,
    pub c_s: f64,
    pub inv_c_p: f64,
    pub inv_c_s: f64,
    pub inv_inertia: f64,
    pub inv_t_z: f64,
    /// The relief valve is the inertial one with a lag (eq. 5, T_z > 0).
    pub inertial: bool,
    /// The pump's element commands s_i, displacements q_i and lag time constant.
    pub commands: [f64; 4],
    pub displacements: [f64; 4],
    pub lag: f64,
    /// The commanded displacement sum(s_i q_i), and whether every element
    /// already sits at its command (then y_i = s_i and no exp is needed).
    pub disp_commanded: f64,
    pub valves_settled: bool,
    pub laminar: Laminar,
}

impl Coefficients {
    pub fn of(pump: Pump, p: &Parameters, inputs: &Inputs, valves: &Valves) -> Self {
        let s = pump.commands(inputs);
        let q = pump.displacements(p);
        let c_p = p.pump_line_volume / p.bulk_modulus;
        let c_s = p.motor_line_volume / p.bulk_modulus;
        Coefficients {
            c_p,
            c_s,
            inv_c_p: 1.0 / c_p,
            inv_c_s: 1.0 / c_s,
            inv_inertia: 1.0 / p.motor_inertia,
            inertial: p.relief_inertial && p.relief_time_constant > 0.0,
            inv_t_z: if p.relief_time_constant > 0.0 {
                1.0 / p.relief_time_constant
            } else {
                0.0
            },
            commands: s,
            displacements: q,
            lag: pump.time_constant(p),
            disp_commanded: dot(&s, &q),
            valves_settled: valves.y_ref == s,
            laminar: Laminar::of(p.laminar_pressure),
        }
    }
}

/// Flows and their partial derivatives at one point, shared by the
/// right-hand side, the Jacobian and the outputs so that they cannot
/// disagree.
struct Flows {
    q_p: f64,
    dq_p_dt: f64,
    disp: f64,
    q_r: f64,
    dq_r: f64,
    /// The valve's orifice term and conductance, q_r = g_r f_r.
    f_r: f64,
    g_r: f64,
    q_mp: f64,
    dq_mp: f64,
    q_ms: f64,
    dq_ms: f64,
    /// Relief flow in effect, and its derivatives by p_p and by the state Q_z.
    q_z: f64,
    dq_z_dp: f64,
    dq_z_dqz: f64,
    /// Relief flow the inertial valve tends to, and its derivative by p_p.
    q_z_target: f64,
    dq_z_target: f64,
}

impl Model {
    pub fn new(pump: Pump, params: Parameters, inputs: Inputs) -> Self {
        let valves = Valves {
            y_ref: pump.commands(&inputs),
            t_ref: 0.0,
        };
        Model {
            k: Coefficients::of(pump, &params, &inputs, &valves),
            pump,
            params,
            inputs,
            modes: Modes::default(),
            valves,
        }
    }

    /// Recompute the coefficients after the parameters changed.
    pub fn refresh(&mut self) {
        self.k = Coefficients::of(self.pump, &self.params, &self.inputs, &self.valves);
    }

    fn opening(&self) -> f64 {
        self.inputs.valve_opening.clamp(0.0, 1.0)
    }

    fn inertial_relief(&self) -> bool {
        self.k.inertial
    }

    /// Whether every element sits at its command at time t (y_i = s_i):
    /// ideal switching; no element still moving; or 40 time constants on,
    /// where the remaining lag (e^-40 of a stroke) is below rounding.
    /// (Most often the first test decides; it runs on every evaluation.)
    #[inline(always)]
    fn lag_over(&self, t: f64) -> bool {
        self.k.valves_settled || self.k.lag <= 0.0 || t - self.valves.t_ref > 40.0 * self.k.lag
    }

    /// Element positions y_i and their rates at time t.
    pub fn valve_positions(&self, t: f64) -> ([f64; 4], [f64; 4]) {
        let s = self.k.commands;
        let tv = self.k.lag;
        if self.lag_over(t) {
            return (s, [0.0; 4]);
        }
        let decay = (-(t - self.valves.t_ref) / tv).exp();
        let mut y = [0.0; 4];
        let mut dy = [0.0; 4];
        for i in 0..4 {
            let d = (self.valves.y_ref[i] - s[i]) * decay;
            y[i] = s[i] + d;
            dy[i] = -d / tv;
        }
        (y, dy)
    }

    /// New inputs from time t on. The elements' lag is re-referenced at t
    /// under the old commands first, so y_i stays continuous.
    pub fn set_inputs(&mut self, t: f64, inputs: &Inputs) {
        let (y, _) = self.valve_positions(t);
        self.valves = Valves { y_ref: y, t_ref: t };
        self.inputs = inputs.clone();
        self.refresh();
    }

    /// The paper's initial state (MODEL.md item 8) at time t0, with y_i = s_i.
    pub fn initialize(&mut self, t0: f64) -> Vector<NX> {
        self.valves = Valves {
            y_ref: self.pump.commands(&self.inputs),
            t_ref: t0,
        };
        self.refresh();
        let (y, _) = self.valve_positions(t0);
        let q_p0: f64 = self.inputs.pump_speed * dot(&y, &self.k.displacements);
        let g = self.opening() * self.params.valve_conductance;
        let p_o = self.params.relief_pressure;
        let p_p = if q_p0 <= 0.0 {
            0.0
        } else if g <= 0.0 {
            p_o
        } else {
            (q_p0 / g).powi(2).min(p_o)
        };
        let x = Vector::<NX>::from([p_p, 0.0, 0.0, 0.0]);
        self.modes = Modes {
            stuck: self.params.motor_displacement * x[PS] <= self.inputs.load_torque,
            relief_open: p_p > p_o,
            makeup_p: p_p < 0.0,
            makeup_s: false,
        };
        x
    }

    fn flows(&self, t: f64, x: &Vector<NX>) -> Flows {
        self.flows_with::<true>(t, x)
    }

    /// The flows, with their derivatives only when `D`.
    #[inline(always)]
    fn flows_with<const D: bool>(&self, t: f64, x: &Vector<NX>) -> Flows {
        let p = &self.params;
        let (disp, disp_rate) = if self.lag_over(t) {
            (self.k.disp_commanded, 0.0)
        } else {
            let (y, dy) = self.valve_positions(t);
            let q = &self.k.displacements;
            (dot(&y, q), dot(&dy, q))
        };
        let w_p = self.inputs.pump_speed;
        let lam = &self.k.laminar;
        let (fr, dfr) = orifice_with::<D>(x[PP] - x[PS], lam);
        let g_r = self.opening() * p.valve_conductance;
        let (q_mp, dq_mp) = if self.modes.makeup_p {
            let (f, df) = orifice_with::<D>(-x[PP], lam);
            (p.makeup_conductance * f, -p.makeup_conductance * df)
        } else {
            (0.0, 0.0)
        };
        let (q_ms, dq_ms) = if self.modes.makeup_s {
            let (f, df) = orifice_with::<D>(-x[PS], lam);
            (p.makeup_conductance * f, -p.makeup_conductance * df)
        } else {
            (0.0, 0.0)
        };
        let (q_z_target, dq_z_target) = if self.modes.relief_open {
            (p.relief_gain * (x[PP] - p.relief_pressure), p.relief_gain)
        } else {
            (0.0, 0.0)
        };
        let (q_z, dq_z_dp, dq_z_dqz) = if self.inertial_relief() {
            (x[QZ], 0.0, 1.0)
        } else {
            (q_z_target, dq_z_target, 0.0)
        };
        Flows {
            q_p: w_p * disp,
            dq_p_dt: w_p * disp_rate,
            disp,
            q_r: g_r * fr,
            dq_r: g_r * dfr,
            f_r: fr,
            g_r,
            q_mp,
            dq_mp,
            q_ms,
            dq_ms,
            q_z,
            dq_z_dp,
            dq_z_dqz,
            q_z_target,
            dq_z_target,
        }
    }

    /// The state derivatives (eqs. 1-3 and 5) from the flows at x.
    fn state_rates(&self, f: &Flows, x: &Vector<NX>) -> Vector<NX> {
        let p = &self.params;
        let k = &self.k;
        let (pp, ps, ws) = (x[PP], x[PS], x[WS]);
        let dw = if self.modes.stuck {
            0.0
        } else {
            (p.motor_displacement * ps - self.inputs.load_torque - p.motor_viscous_friction * ws)
                * k.inv_inertia
        };
        let dqz = if self.inertial_relief() {
            (f.q_z_target - x[QZ]) * k.inv_t_z
        } else {
            0.0
        };
        Vector::<NX>::from([
            // The valve flow, behind a square root, arrives last: the other
            // terms are summed and scaled meanwhile, and it enters through
            // one product with its conductance already over the capacitance.
            (f.q_p - p.pump_leakage * pp - f.q_z + f.q_mp) * k.inv_c_p
                - f.f_r * (f.g_r * k.inv_c_p),
            (f.q_ms - p.motor_displacement * ws - p.motor_leakage * ps) * k.inv_c_s
                + f.f_r * (f.g_r * k.inv_c_s),
            dw,
            dqz,
        ])
    }

    fn capacitances(&self) -> (f64, f64) {
        (self.k.c_p, self.k.c_s)
    }

    pub fn stored_energy(&self, x: &Vector<NX>) -> f64 {
        let (c_p, c_s) = self.capacitances();
        0.5 * (self.params.motor_inertia * x[WS] * x[WS]
            + c_p * x[PP] * x[PP]
            + c_s * x[PS] * x[PS])
    }

    pub fn outputs(&self, t: f64, x: &Vector<NX>, e: &Vector<NQ>) -> Outputs {
        let f = self.flows_with::<false>(t, x);
        Outputs {
            pump_pressure: x[PP],
            motor_pressure: x[PS],
            motor_speed: x[WS],
            relief_flow: f.q_z,
            pump_flow: f.q_p,
            valve_flow: f.q_r,
            pump_torque: x[PP] * f.disp,
            motor_torque: self.params.motor_displacement * x[PS],
            E_pump: e[E_PUMP],
            E_load: e[E_LOAD],
            E_relief: e[E_RELIEF],
            E_valve: e[E_VALVE],
            E_leakage: e[E_LEAKAGE],
            E_friction: e[E_FRICTION],
            E_stored: self.stored_energy(x),
            efficiency: if e[E_PUMP] > 0.0 {
                e[E_LOAD] / e[E_PUMP]
            } else {
                0.0
            },
            E_makeup: e[E_MAKEUP],
            // The solver's counters are not physics: the simulation fills them.
            solver_steps: 0,
            solver_rhs_evaluations: 0,
            solver_jacobian_evaluations: 0,
            solver_events: 0,
        }
    }
}

impl Model {
    /// The relief valve's lag state and every state derivative.
    pub fn locals(&self, t: f64, x: &Vector<NX>) -> Locals {
        let (dx, de) = self.rhs(t, x);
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
        }
    }
}

impl Model {
    /// The state part of the Jacobian from the flows and their partials.
    fn state_jacobian(&self, f: &Flows) -> StateJacobian<NX> {
        let p = &self.params;
        let k = &self.k;
        let mut j = SMatrix::<f64, NX, NX>::zeros();
        j[(PP, PP)] = (-p.pump_leakage - f.dq_r - f.dq_z_dp + f.dq_mp) * k.inv_c_p;
        j[(PP, PS)] = f.dq_r * k.inv_c_p;
        j[(PP, QZ)] = -f.dq_z_dqz * k.inv_c_p;
        j[(PS, PP)] = f.dq_r * k.inv_c_s;
        j[(PS, PS)] = (-f.dq_r - p.motor_leakage + f.dq_ms) * k.inv_c_s;
        j[(PS, WS)] = -p.motor_displacement * k.inv_c_s;
        if !self.modes.stuck {
            j[(WS, PS)] = p.motor_displacement * k.inv_inertia;
            j[(WS, WS)] = -p.motor_viscous_friction * k.inv_inertia;
        }
        if self.inertial_relief() {
            j[(QZ, PP)] = f.dq_z_target * k.inv_t_z;
            j[(QZ, QZ)] = -k.inv_t_z;
        }
        let mut fx_t = Vector::<NX>::zeros();
        fx_t[PP] = f.dq_p_dt * k.inv_c_p;
        StateJacobian { fx_x: j, fx_t }
    }
}

impl HybridSystem<NX, NQ, NE> for Model {
    type Mode = Modes;

    fn mode(&self) -> Modes {
        self.modes
    }

    fn rhs(&self, t: f64, x: &Vector<NX>) -> (Vector<NX>, Vector<NQ>) {
        let p = &self.params;
        let f = self.flows_with::<false>(t, x);
        let m = self.inputs.load_torque;
        let (pp, ps, ws) = (x[PP], x[PS], x[WS]);
        let de = Vector::<NQ>::from([
            pp * f.q_p,
            m * ws,
            pp * f.q_z,
            (pp - ps) * f.q_r,
            p.pump_leakage * pp * pp + p.motor_leakage * ps * ps,
            p.motor_viscous_friction * ws * ws,
            pp * f.q_mp + ps * f.q_ms,
        ]);
        (self.state_rates(&f, x), de)
    }

    // Inlined into the Rosenbrock stages: as a call, the stage's state and
    // derivatives would pass through memory on the step's critical path.
    #[inline(always)]
    fn rhs_x(&self, t: f64, x: &Vector<NX>) -> Vector<NX> {
        self.state_rates(&self.flows_with::<false>(t, x), x)
    }

    // `flows_with` rather than `flows`, to be inlined here too; `flows`
    // stays a call for the Model Exchange and output-gradient users.
    #[inline(always)]
    fn jacobian_x(&self, t: f64, x: &Vector<NX>) -> StateJacobian<NX> {
        self.state_jacobian(&self.flows_with::<true>(t, x))
    }

    fn jacobian(&self, t: f64, x: &Vector<NX>) -> Jacobian<NX, NQ> {
        let p = &self.params;
        let f = self.flows(t, x);
        let (pp, ps, ws) = (x[PP], x[PS], x[WS]);
        let StateJacobian { fx_x: j, fx_t } = self.state_jacobian(&f);
        let mut jq = SMatrix::<f64, NQ, NX>::zeros();
        jq[(E_PUMP, PP)] = f.q_p;
        jq[(E_LOAD, WS)] = self.inputs.load_torque;
        jq[(E_RELIEF, PP)] = f.q_z + pp * f.dq_z_dp;
        jq[(E_RELIEF, QZ)] = pp * f.dq_z_dqz;
        jq[(E_VALVE, PP)] = f.q_r + (pp - ps) * f.dq_r;
        jq[(E_VALVE, PS)] = -f.q_r - (pp - ps) * f.dq_r;
        jq[(E_LEAKAGE, PP)] = 2.0 * p.pump_leakage * pp;
        jq[(E_LEAKAGE, PS)] = 2.0 * p.motor_leakage * ps;
        jq[(E_FRICTION, WS)] = 2.0 * p.motor_viscous_friction * ws;
        jq[(E_MAKEUP, PP)] = f.q_mp + pp * f.dq_mp;
        jq[(E_MAKEUP, PS)] = f.q_ms + ps * f.dq_ms;
        let mut fq_t = Vector::<NQ>::zeros();
        fq_t[E_PUMP] = pp * f.dq_p_dt;
        Jacobian {
            fx_x: j,
            fq_x: jq,
            fx_t,
            fq_t,
        }
    }

    fn indicators(&self, _t: f64, x: &Vector<NX>) -> Vector<NE> {
        let p = &self.params;
        let stiction = if self.modes.stuck {
            (p.motor_displacement * x[PS] - self.inputs.load_torque) * PER_TORQUE
        } else {
            x[WS] * PER_SPEED
        };
        Vector::<NE>::from([
            stiction,
            (x[PP] - p.relief_pressure) * PER_PRESSURE,
            x[PP] * PER_PRESSURE,
            x[PS] * PER_PRESSURE,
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
            // Stuck: breaks away when q_s p_s rises above M. Moving: sticks
            // when w_s falls through zero.
            side(self.modes.stuck, true),
            side(self.modes.relief_open, false),
            side(self.modes.makeup_p, true),
            side(self.modes.makeup_s, true),
        ]
    }

    fn switch(&mut self, k: usize, _t: f64, x: &mut Vector<NX>) {
        match k {
            EV_STICTION => {
                self.modes.stuck = !self.modes.stuck;
                if self.modes.stuck {
                    x[WS] = 0.0;
                }
            }
            EV_RELIEF => self.modes.relief_open = !self.modes.relief_open,
            EV_MAKEUP_P => self.modes.makeup_p = !self.modes.makeup_p,
            EV_MAKEUP_S => self.modes.makeup_s = !self.modes.makeup_s,
            _ => {}
        }
    }
}

fn dot(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests;

/// Real inputs that enter the right-hand side smoothly, in the column order
/// of [`Model::input_jacobian`] (a model without one has a zero column).
pub const NU: usize = 4;
pub const REAL_INPUTS: [u32; NU] = [
    crate::variables::vr::PUMP_SPEED,
    crate::variables::vr::VALVE_OPENING,
    crate::variables::vr::LOAD_TORQUE,
    crate::variables::vr::DISPLACEMENT_COMMAND,
];
/// Continuous states seen from outside (Model Exchange): x then the energies.
pub const NS: usize = NX + NQ;

impl Model {
    /// Partial derivatives of all state derivatives (x then energies) by the
    /// full state and by the Real inputs, in the current modes.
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
        (a, self.input_jacobian(t, x))
    }

    /// Partial derivatives of the state derivatives by pump_speed,
    /// valve_opening and load_torque. The valve opening is clamped to [0, 1];
    /// at the bounds this is the derivative from inside the range.
    pub fn input_jacobian(&self, t: f64, x: &Vector<NX>) -> SMatrix<f64, NS, NU> {
        let p = &self.params;
        let (c_p, c_s) = self.capacitances();
        let f = self.flows(t, x);
        let (pp, ps, ws) = (x[PP], x[PS], x[WS]);
        let mut b = SMatrix::<f64, NS, NU>::zeros();
        // pump_speed: Q_p = w_p * disp.
        b[(PP, 0)] = f.disp / c_p;
        b[(NX + E_PUMP, 0)] = pp * f.disp;
        // valve_opening: Q_r = u G_r f(dp).
        let u_ok = (0.0..=1.0).contains(&self.inputs.valve_opening);
        let dqr_du = if u_ok {
            p.valve_conductance * orifice(pp - ps, p.laminar_pressure).0
        } else {
            0.0
        };
        b[(PP, 1)] = -dqr_du / c_p;
        b[(PS, 1)] = dqr_du / c_s;
        b[(NX + E_VALVE, 1)] = (pp - ps) * dqr_du;
        // load_torque: I dw/dt = ... - M.
        if !self.modes.stuck {
            b[(WS, 2)] = -1.0 / p.motor_inertia;
        }
        b[(NX + E_LOAD, 2)] = ws;
        // displacement_command: through the lag it moves no derivative at
        // once; an ideal actuator (T_d = 0) passes it straight to Q_p.
        let dqp_ds = self.inputs.pump_speed * self.displacement_gain();
        b[(PP, 3)] = dqp_ds / c_p;
        b[(NX + E_PUMP, 3)] = pp * dqp_ds;
        b
    }

    /// d(displacement)/d(displacement_command) now: nonzero only for a
    /// variable pump with an ideal actuator and a command inside [0, 1].
    fn displacement_gain(&self) -> f64 {
        let s = self.inputs.displacement_command;
        if self.pump == Pump::Variable && self.k.lag <= 0.0 && (0.0..=1.0).contains(&s) {
            self.params.max_displacement
        } else {
            0.0
        }
    }

    /// The gradient of the Real output or local with value reference `vr`
    /// by the full state and by the Real inputs, or None if `vr` is not one.
    pub fn output_gradient(
        &self,
        t: f64,
        x: &Vector<NX>,
        e: &Vector<NQ>,
        vr: u32,
    ) -> Option<([f64; NS], [f64; NU])> {
        use crate::variables::vr as v;
        let p = &self.params;
        let f = self.flows(t, x);
        let (c_p, c_s) = self.capacitances();
        let (mut gx, mut gu) = ([0.0; NS], [0.0; NU]);
        let u_ok = (0.0..=1.0).contains(&self.inputs.valve_opening);
        match vr {
            v::PUMP_PRESSURE => gx[PP] = 1.0,
            v::MOTOR_PRESSURE => gx[PS] = 1.0,
            v::MOTOR_SPEED => gx[WS] = 1.0,
            v::RELIEF_LAG_FLOW => gx[QZ] = 1.0,
            v::RELIEF_FLOW => {
                gx[PP] = f.dq_z_dp;
                gx[QZ] = f.dq_z_dqz;
            }
            v::PUMP_FLOW => {
                gu[0] = f.disp;
                gu[3] = self.inputs.pump_speed * self.displacement_gain();
            }
            v::VALVE_FLOW => {
                gx[PP] = f.dq_r;
                gx[PS] = -f.dq_r;
                if u_ok {
                    gu[1] = p.valve_conductance * orifice(x[PP] - x[PS], p.laminar_pressure).0;
                }
            }
            v::PUMP_TORQUE => {
                gx[PP] = f.disp;
                gu[3] = x[PP] * self.displacement_gain();
            }
            v::MOTOR_TORQUE => gx[PS] = p.motor_displacement,
            v::E_PUMP => gx[NX + E_PUMP] = 1.0,
            v::E_LOAD => gx[NX + E_LOAD] = 1.0,
            v::E_RELIEF => gx[NX + E_RELIEF] = 1.0,
            v::E_VALVE => gx[NX + E_VALVE] = 1.0,
            v::E_LEAKAGE => gx[NX + E_LEAKAGE] = 1.0,
            v::E_FRICTION => gx[NX + E_FRICTION] = 1.0,
            v::E_MAKEUP => gx[NX + E_MAKEUP] = 1.0,
            v::E_STORED => {
                gx[PP] = c_p * x[PP];
                gx[PS] = c_s * x[PS];
                gx[WS] = p.motor_inertia * x[WS];
            }
            v::EFFICIENCY => {
                if e[E_PUMP] > 0.0 {
                    gx[NX + E_LOAD] = 1.0 / e[E_PUMP];
                    gx[NX + E_PUMP] = -e[E_LOAD] / (e[E_PUMP] * e[E_PUMP]);
                }
            }
            _ => return None,
        }
        Some((gx, gu))
    }
}
