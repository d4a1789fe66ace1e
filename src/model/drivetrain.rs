//! The drivetrain of docs/Drivetrain.md, assembled from its components: the
//! compliant drive shaft (`driveshaft`), the reduction gearbox (`gearbox`),
//! and the vehicle with its road, brake and wheels (`vehicle`), whose
//! stiction follows the same law as the motor shaft's (`stiction`). It takes
//! the hydraulic motor's speed and returns the torque its shaft puts on the
//! motor. This file owns the state layout, the equations that join the
//! components, the inputs over a step and the energy accounting.

use super::driveshaft::DriveShaft;
use super::gearbox::Gearbox;
use super::stiction::{Motion, Stiction};
use super::vehicle::{RoadEval, Vehicle, STICTION};
use super::{Physics, Unknown};
use crate::solver::{HybridSystem, Jacobian, StateJacobian, Vector, Watch};
use crate::variables::drivetrain::{nominal, vr, Inputs, Locals, Outputs, Parameters};
use crate::variables::{ModelKind, MODELS};
use nalgebra::SMatrix;

/// States: the shaft's twist theta and the wheels' speed w_w.
pub const NX: usize = 2;
/// Quadratures: the distance and the energy integrals.
pub const NQ: usize = 7;
/// Event indicators: the wheels' stiction, the sign of the shaft torque.
pub const NE: usize = 2;

pub const TH: usize = 0;
pub const WW: usize = 1;

pub const DIST: usize = 0;
pub const E_IN: usize = 1;
pub const E_DAMPER: usize = 2;
pub const E_GEAR: usize = 3;
pub const E_ROLLING: usize = 4;
pub const E_BRAKE: usize = 5;
pub const E_GRADE: usize = 6;

pub const EV_WHEELS: usize = 0;
pub const EV_TORQUE: usize = 1;

pub const EVENT_NAMES: [&str; NE] = ["wheel stiction", "sign of the shaft torque"];

/// Nominal magnitudes, the table's: 1 rad of twist (400 N.m), 10 rad/s at
/// the wheels (3 m/s), 10 m, 10 kJ.
pub const STATE_SCALE: [f64; NX] = [nominal::SHAFT_TWIST, nominal::WHEEL_SPEED];
const QUADRATURE_SCALE: [f64; NQ] = [
    nominal::DISTANCE,
    nominal::E_IN,
    nominal::E_DAMPER,
    nominal::E_GEAR,
    nominal::E_ROLLING,
    nominal::E_BRAKE,
    nominal::E_GRADE,
];
/// Scales the shaft torque's indicator: per 100 N.m.
const PER_SHAFT_TORQUE: f64 = 1e-2;

/// The Real inputs, all smooth: the column order of the input Jacobian.
pub const NU: usize = 3;
pub const REAL_INPUTS: [u32; NU] = [vr::MOTOR_SPEED, vr::ROAD_GRADE, vr::BRAKE_COMMAND];
const U_MOTOR: usize = 0;
const U_GRADE: usize = 1;
const U_BRAKE: usize = 2;

/// The discrete state, switched only at located events.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Modes {
    /// The wheels held by stiction, or which way they turn.
    pub wheels: Motion,
    /// T_s >= 0, which makes |T_s| smooth inside a mode. Not tracked while
    /// the wheels are stuck, where the gearbox's friction acts on nothing
    /// but the break-away test (|T_s| is then taken as it is).
    pub torque_positive: bool,
}

/// The inputs' rates over a communication step (as the transmission's).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Ramp {
    pub t0: f64,
    pub rates: [f64; NU],
    pub on: bool,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Coefficients {
    pub shaft: DriveShaft,
    pub gearbox: Gearbox,
    pub vehicle: Vehicle,
}

impl Coefficients {
    pub fn of(p: &Parameters) -> Self {
        Coefficients {
            shaft: DriveShaft::of(p),
            gearbox: Gearbox::of(p),
            vehicle: Vehicle::of(p),
        }
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Drivetrain {
    pub params: Parameters,
    pub inputs: Inputs,
    pub modes: Modes,
    pub ramp: Ramp,
    pub k: Coefficients,
}

/// The torques at one point, with what the Jacobian needs.
#[derive(Clone, Copy, Debug)]
struct Torques {
    motor_speed: f64,
    /// w_w as the mode has it (0 while stuck).
    ww: f64,
    /// w_m - i w_w, the shaft's slip.
    slip: f64,
    /// T_s and the sign the mode gives it (|T_s| = sign T_s).
    ts: f64,
    ts_sign: f64,
    /// R_g, the road and the brake, and the wheels' driving and resisting
    /// torques d_w = i T_s - r F_a and R_w = R_g + r F_r + T_b.
    gear: f64,
    road: RoadEval,
    driving: f64,
    resisting: f64,
}

impl Drivetrain {
    pub fn new(params: Parameters, inputs: Inputs) -> Self {
        let mut d = Drivetrain {
            k: Coefficients::of(&params),
            params,
            inputs,
            modes: Modes::default(),
            ramp: Ramp::default(),
        };
        d.refresh();
        d
    }

    pub fn of_model(index: usize) -> Self {
        Drivetrain::new(Parameters::for_model(index), Inputs::for_model(index))
    }

    pub fn refresh(&mut self) {
        self.k = Coefficients::of(&self.params);
    }

    /// The smooth inputs at time t: (w_m, s, b), each bounded as declared.
    #[inline(always)]
    fn smooth(&self, t: f64) -> [f64; NU] {
        let i = &self.inputs;
        let u = [i.motor_speed, i.road_grade, i.brake_command];
        if !self.ramp.on {
            return u;
        }
        let dt = t - self.ramp.t0;
        let r = &self.ramp.rates;
        [
            u[U_MOTOR] + r[U_MOTOR] * dt,
            (u[U_GRADE] + r[U_GRADE] * dt).clamp(-1.0, 1.0),
            (u[U_BRAKE] + r[U_BRAKE] * dt).clamp(0.0, 1.0),
        ]
    }

    /// The rates in force at time t, 0 for an input held at its bound.
    fn input_rates(&self, t: f64) -> [f64; NU] {
        if !self.ramp.on {
            return [0.0; NU];
        }
        let u = self.smooth(t);
        let mut r = self.ramp.rates;
        // Held at a bound it was moving beyond.
        let held = |u: f64, r: f64, lo: f64, hi: f64| (u >= hi && r > 0.0) || (u <= lo && r < 0.0);
        if held(u[U_GRADE], r[U_GRADE], -1.0, 1.0) {
            r[U_GRADE] = 0.0;
        }
        if held(u[U_BRAKE], r[U_BRAKE], 0.0, 1.0) {
            r[U_BRAKE] = 0.0;
        }
        r
    }

    pub fn set_inputs(&mut self, t: f64, inputs: &Inputs, rates: &[f64]) {
        let mut ramp = Ramp {
            t0: t,
            ..Ramp::default()
        };
        for (r, &x) in ramp.rates.iter_mut().zip(rates) {
            *r = x;
        }
        ramp.on = ramp.rates.iter().any(|&r| r != 0.0);
        self.inputs = inputs.clone();
        self.ramp = ramp;
    }

    #[inline(always)]
    fn torques(&self, t: f64, x: &Vector<NX>) -> Torques {
        let k = &self.k;
        let [wm, s, b] = self.smooth(t);
        let stuck = self.modes.wheels.stuck();
        let ww = if stuck { 0.0 } else { x[WW] };
        let slip = wm - k.gearbox.ratio * ww;
        let ts = k.shaft.torque(x[TH], slip);
        let ts_sign = if stuck {
            if ts >= 0.0 {
                1.0
            } else {
                -1.0
            }
        } else if self.modes.torque_positive {
            1.0
        } else {
            -1.0
        };
        let gear = k.gearbox.friction(ts * ts_sign);
        let road = k.vehicle.road(s, b);
        Torques {
            motor_speed: wm,
            ww,
            slip,
            ts,
            ts_sign,
            gear,
            road,
            driving: k.gearbox.ratio * ts - road.grade,
            resisting: gear + road.rolling + road.brake,
        }
    }

    /// The wheels are free when nothing resists them: no mesh loss, no
    /// rolling resistance, no brake.
    fn free(&self, f: &Torques) -> bool {
        f.resisting == 0.0 && self.k.gearbox.loss_per_torque == 0.0
    }

    fn state_rates(&self, f: &Torques) -> Vector<NX> {
        let sign = self.modes.wheels.sign();
        Vector::<NX>::new(
            f.slip,
            if self.modes.wheels.stuck() {
                0.0
            } else {
                (f.driving - f.resisting * sign) * self.k.vehicle.inv_inertia
            },
        )
    }

    /// The integrands of docs/Drivetrain.md "Energy accounting".
    fn powers(&self, f: &Torques) -> Vector<NQ> {
        let r = self.k.vehicle.radius;
        let abs_ww = f.ww * self.modes.wheels.sign();
        Vector::<NQ>::from([
            r * f.ww,
            f.ts * f.motor_speed,
            self.k.shaft.damping * f.slip * f.slip,
            f.gear * abs_ww,
            f.road.rolling * abs_ww,
            f.road.brake * abs_ww,
            f.road.grade * f.ww,
        ])
    }

    /// The initial state (theta = 0, w_w from initial_vehicle_speed) at t0;
    /// sets the modes consistent with it.
    pub fn initialize(&mut self, t0: f64) -> Vector<NX> {
        self.ramp.t0 = t0;
        let ww0 = self.params.initial_vehicle_speed / self.k.vehicle.radius;
        let x = Vector::<NX>::new(0.0, ww0);
        // The modes as if moving, then as stiction decides at rest.
        self.modes = Modes {
            wheels: Motion::Forward,
            torque_positive: true,
        };
        let f = self.torques(t0, &x);
        self.modes.torque_positive = f.ts >= 0.0;
        let f = self.torques(t0, &x);
        self.modes.wheels = STICTION.initial(f.driving, f.resisting, ww0);
        x
    }

    pub fn outputs(&self, t: f64, x: &Vector<NX>, q: &Vector<NQ>) -> Outputs {
        let f = self.torques(t, x);
        let i = self.k.gearbox.ratio;
        Outputs {
            torque_on_motor: 0.0 - f.ts,
            shaft_torque: f.ts,
            vehicle_speed: self.k.vehicle.radius * f.ww,
            // The state itself (0 while stuck in the FMU's own integration;
            // in Model Exchange what the importer set, as for any state).
            wheel_speed: x[WW],
            gearbox_input_speed: i * f.ww,
            shaft_twist: x[TH],
            distance: q[DIST],
            E_in: q[E_IN],
            E_damper: q[E_DAMPER],
            E_gear: q[E_GEAR],
            E_rolling: q[E_ROLLING],
            E_brake: q[E_BRAKE],
            E_grade: q[E_GRADE],
            E_stored: self.stored_energy(x),
            // The simulation fills in its counters.
            solver_steps: 0,
            solver_rhs_evaluations: 0,
            solver_jacobian_evaluations: 0,
            solver_events: 0,
        }
    }

    pub fn stored_energy(&self, x: &Vector<NX>) -> f64 {
        let ww = if self.modes.wheels.stuck() {
            0.0
        } else {
            x[WW]
        };
        self.k.vehicle.kinetic(ww) + self.k.shaft.elastic(x[TH])
    }

    pub fn locals(&self, t: f64, x: &Vector<NX>) -> Locals {
        let (dx, dq) = self.rhs(t, x);
        Locals {
            der_shaft_twist: dx[TH],
            der_wheel_speed: dx[WW],
            der_distance: dq[DIST],
            der_E_in: dq[E_IN],
            der_E_damper: dq[E_DAMPER],
            der_E_gear: dq[E_GEAR],
            der_E_rolling: dq[E_ROLLING],
            der_E_brake: dq[E_BRAKE],
            der_E_grade: dq[E_GRADE],
        }
    }

    /// Partial derivatives of T_s by (theta, w_w) and by w_m.
    fn torque_partials(&self) -> ([f64; NX], f64) {
        let c = self.k.shaft.damping;
        let moving = !self.modes.wheels.stuck();
        let dww = if moving {
            -c * self.k.gearbox.ratio
        } else {
            0.0
        };
        ([self.k.shaft.stiffness, dww], c)
    }

    /// Partial derivatives of every state derivative (x, then the
    /// quadratures) by x and by the inputs, in the current modes.
    fn partials(&self, t: f64, x: &Vector<NX>) -> (SMatrix<f64, NS, NX>, SMatrix<f64, NS, NU>) {
        let f = self.torques(t, x);
        let k = &self.k;
        let i = k.gearbox.ratio;
        let r = k.vehicle.radius;
        let sign = self.modes.wheels.sign();
        let moving = !self.modes.wheels.stuck();
        let (gt, gtm) = self.torque_partials();
        // dR_g/dT_s, and d(dw_w/dt)/dT_s.
        let ge = k.gearbox.loss_per_torque * f.ts_sign;
        let a = (i - ge * sign) * k.vehicle.inv_inertia;
        let abs_ww = f.ww * sign;
        let mut jx = SMatrix::<f64, NS, NX>::zeros();
        let mut ju = SMatrix::<f64, NS, NU>::zeros();
        let q = |j: usize| NX + j;
        // dtheta/dt = w_m - i w_w.
        if moving {
            jx[(TH, WW)] = -i;
        }
        ju[(TH, U_MOTOR)] = 1.0;
        if moving {
            for c in 0..NX {
                jx[(WW, c)] = a * gt[c];
            }
            ju[(WW, U_MOTOR)] = a * gtm;
            let inv = k.vehicle.inv_inertia;
            ju[(WW, U_GRADE)] = -(f.road.dgrade_ds + sign * f.road.drolling_ds) * inv;
            ju[(WW, U_BRAKE)] = -sign * f.road.dbrake_db * inv;
            jx[(q(DIST), WW)] = r;
        }
        for c in 0..NX {
            jx[(q(E_IN), c)] = f.motor_speed * gt[c];
            jx[(q(E_GEAR), c)] = ge * abs_ww * gt[c];
        }
        ju[(q(E_IN), U_MOTOR)] = f.motor_speed * gtm + f.ts;
        ju[(q(E_DAMPER), U_MOTOR)] = 2.0 * k.shaft.damping * f.slip;
        ju[(q(E_GEAR), U_MOTOR)] = ge * abs_ww * gtm;
        if moving {
            jx[(q(E_DAMPER), WW)] = -2.0 * k.shaft.damping * i * f.slip;
            jx[(q(E_GEAR), WW)] += f.gear * sign;
            jx[(q(E_ROLLING), WW)] = f.road.rolling * sign;
            jx[(q(E_BRAKE), WW)] = f.road.brake * sign;
            jx[(q(E_GRADE), WW)] = f.road.grade;
        }
        ju[(q(E_ROLLING), U_GRADE)] = f.road.drolling_ds * abs_ww;
        ju[(q(E_BRAKE), U_BRAKE)] = f.road.dbrake_db * abs_ww;
        ju[(q(E_GRADE), U_GRADE)] = f.road.dgrade_ds * f.ww;
        (jx, ju)
    }

    /// The explicit time derivative of every state derivative: the inputs'
    /// ramps through their partial derivatives.
    fn time_partials(&self, t: f64, ju: &SMatrix<f64, NS, NU>) -> Vector<NS> {
        let rates = self.input_rates(t);
        let mut ft = Vector::<NS>::zeros();
        for (c, &rate) in rates.iter().enumerate() {
            if rate != 0.0 {
                for row in 0..NS {
                    ft[row] += ju[(row, c)] * rate;
                }
            }
        }
        ft
    }

    /// The gradient of a Real output or local by the importer's states and
    /// the inputs, or None if `v` is not one.
    fn output_gradient(
        &self,
        t: f64,
        x: &Vector<NX>,
        _q: &Vector<NQ>,
        v: u32,
    ) -> Option<([f64; NS], [f64; NU])> {
        let (mut gx, mut gu) = ([0.0; NS], [0.0; NU]);
        let (gt, gtm) = self.torque_partials();
        let moving = !self.modes.wheels.stuck();
        let i = self.k.gearbox.ratio;
        let r = self.k.vehicle.radius;
        let ww_by = |gx: &mut [f64; NS], s: f64| {
            if moving {
                gx[WW] = s;
            }
        };
        match v {
            vr::SHAFT_TORQUE | vr::TORQUE_ON_MOTOR => {
                let s = if v == vr::SHAFT_TORQUE { 1.0 } else { -1.0 };
                gx[TH] = s * gt[TH];
                gx[WW] = s * gt[WW];
                gu[U_MOTOR] = s * gtm;
            }
            vr::VEHICLE_SPEED => ww_by(&mut gx, r),
            vr::WHEEL_SPEED => gx[WW] = 1.0,
            vr::GEARBOX_INPUT_SPEED => ww_by(&mut gx, i),
            vr::SHAFT_TWIST => gx[TH] = 1.0,
            vr::DISTANCE => gx[NX + DIST] = 1.0,
            vr::E_IN => gx[NX + E_IN] = 1.0,
            vr::E_DAMPER => gx[NX + E_DAMPER] = 1.0,
            vr::E_GEAR => gx[NX + E_GEAR] = 1.0,
            vr::E_ROLLING => gx[NX + E_ROLLING] = 1.0,
            vr::E_BRAKE => gx[NX + E_BRAKE] = 1.0,
            vr::E_GRADE => gx[NX + E_GRADE] = 1.0,
            vr::E_STORED => {
                gx[TH] = self.k.shaft.stiffness * x[TH];
                ww_by(&mut gx, self.k.vehicle.inertia * x[WW]);
            }
            _ => {
                // The derivatives, as locals.
                let row = [
                    vr::DER_SHAFT_TWIST,
                    vr::DER_WHEEL_SPEED,
                    vr::DER_DISTANCE,
                    vr::DER_E_IN,
                    vr::DER_E_DAMPER,
                    vr::DER_E_GEAR,
                    vr::DER_E_ROLLING,
                    vr::DER_E_BRAKE,
                    vr::DER_E_GRADE,
                ]
                .iter()
                .position(|&d| d == v)?;
                let (jx, ju) = self.partials(t, x);
                for c in 0..NX {
                    gx[c] = jx[(row, c)];
                }
                for c in 0..NU {
                    gu[c] = ju[(row, c)];
                }
            }
        }
        Some((gx, gu))
    }
}

/// The continuous states a drivetrain shows an importer: x and the
/// quadratures.
pub const NS: usize = NX + NQ;

impl HybridSystem<NX, NQ, NE> for Drivetrain {
    type Mode = Modes;

    fn mode(&self) -> Modes {
        self.modes
    }

    #[inline(always)]
    fn rhs(&self, t: f64, x: &Vector<NX>) -> (Vector<NX>, Vector<NQ>) {
        let f = self.torques(t, x);
        (self.state_rates(&f), self.powers(&f))
    }

    #[inline(always)]
    fn rhs_x(&self, t: f64, x: &Vector<NX>) -> Vector<NX> {
        self.state_rates(&self.torques(t, x))
    }

    fn jacobian(&self, t: f64, x: &Vector<NX>) -> Jacobian<NX, NQ> {
        let (jx, ju) = self.partials(t, x);
        let ft = self.time_partials(t, &ju);
        Jacobian {
            fx_x: jx.fixed_rows::<NX>(0).into(),
            fq_x: jx.fixed_rows::<NQ>(NX).into(),
            fx_t: ft.fixed_rows::<NX>(0).into(),
            fq_t: ft.fixed_rows::<NQ>(NX).into(),
        }
    }

    fn jacobian_x(&self, t: f64, x: &Vector<NX>) -> StateJacobian<NX> {
        let (jx, ju) = self.partials(t, x);
        let ft = self.time_partials(t, &ju);
        StateJacobian {
            fx_x: jx.fixed_rows::<NX>(0).into(),
            fx_t: ft.fixed_rows::<NX>(0).into(),
        }
    }

    fn indicators(&self, t: f64, x: &Vector<NX>) -> Vector<NE> {
        let f = self.torques(t, x);
        let wheels = self.modes.wheels;
        let free = self.free(&f);
        let torque = if wheels.stuck() {
            // Not tracked while stuck: a constant on the allowed side of
            // the falling watch.
            1.0
        } else {
            f.ts * PER_SHAFT_TORQUE
        };
        Vector::<NE>::new(
            STICTION.indicator(f.driving, f.resisting, x[WW], wheels, free),
            torque,
        )
    }

    fn watch(&self) -> [Watch; NE] {
        [
            if self.modes.wheels.rising() {
                Watch::Rising
            } else {
                Watch::Falling
            },
            if self.modes.torque_positive || self.modes.wheels.stuck() {
                Watch::Falling
            } else {
                Watch::Rising
            },
        ]
    }

    fn switch(&mut self, k: usize, t: f64, x: &mut Vector<NX>) {
        match k {
            EV_WHEELS => {
                let f = self.torques(t, x);
                let (wheels, rest) =
                    STICTION.after_event(f.driving, f.resisting, self.modes.wheels);
                if rest {
                    x[WW] = 0.0;
                }
                self.modes.wheels = wheels;
                // Breaking away, the torque's sign is tracked from here.
                if !wheels.stuck() {
                    self.modes.torque_positive = self.torques(t, x).ts >= 0.0;
                }
            }
            EV_TORQUE => self.modes.torque_positive = !self.modes.torque_positive,
            _ => {}
        }
    }
}

impl Physics<NX, NQ, NE> for Drivetrain {
    type Parameters = Parameters;
    type Inputs = Inputs;
    type Outputs = Outputs;
    type Locals = Locals;

    const STATE_SCALE: [f64; NX] = STATE_SCALE;
    const QUADRATURE_SCALE: [f64; NQ] = QUADRATURE_SCALE;
    const EVENT_NAMES: [&'static str; NE] = EVENT_NAMES;
    const REAL_INPUTS: &'static [u32] = &REAL_INPUTS;
    const SOLVER_COUNTERS: [u32; 4] = [
        vr::SOLVER_STEPS,
        vr::SOLVER_RHS_EVALUATIONS,
        vr::SOLVER_JACOBIAN_EVALUATIONS,
        vr::SOLVER_EVENTS,
    ];

    fn of_model(index: usize) -> Self {
        Drivetrain::of_model(index)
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
        Drivetrain::set_inputs(self, t, inputs, rates)
    }
    fn set_mode(&mut self, mode: Modes) {
        self.modes = mode;
    }
    fn align_free_motion(&mut self, t: f64, x: &Vector<NX>) {
        if self.free(&self.torques(t, x)) {
            self.modes.wheels = Stiction::aligned(x[WW], self.modes.wheels);
        }
    }
    fn refresh(&mut self) {
        Drivetrain::refresh(self)
    }
    fn check_parameters(&self) -> Result<(), String> {
        Ok(())
    }
    fn initialize(&mut self, t0: f64) -> Vector<NX> {
        Drivetrain::initialize(self, t0)
    }
    fn outputs(&self, t: f64, x: &Vector<NX>, q: &Vector<NQ>, _peaks: &Vector<NX>) -> Outputs {
        Drivetrain::outputs(self, t, x, q)
    }
    fn locals(&self, t: f64, x: &Vector<NX>) -> Locals {
        Drivetrain::locals(self, t, x)
    }
    fn max_internal_steps(&self) -> u64 {
        self.params.max_internal_steps.max(1) as u64
    }
    fn check(
        &self,
        model: usize,
        _now: f64,
        x: &Vector<NX>,
        mode: &Modes,
        importer_owns_x: bool,
    ) -> Result<(), String> {
        if MODELS.get(model).map(|m| m.kind) != Some(ModelKind::Drivetrain) {
            return Err("the state belongs to another model".into());
        }
        if mode.wheels.stuck() && x[WW] != 0.0 && !importer_owns_x {
            return Err("the wheels are held by stiction but turning".into());
        }
        if !(self.ramp.t0.is_finite() && self.ramp.rates.iter().all(|r| r.is_finite()))
            || self.ramp.on != self.ramp.rates.iter().any(|&r| r != 0.0)
        {
            return Err("the inputs' rates are corrupt".into());
        }
        if self.k != Coefficients::of(&self.params) {
            return Err("the derived coefficients disagree with the parameters".into());
        }
        Ok(())
    }
    fn describe_mode(m: &Modes) -> String {
        format!(
            "wheels {:?}, shaft torque {}",
            m.wheels,
            if m.torque_positive {
                "positive"
            } else {
                "negative"
            }
        )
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
                let (jx, ju) = self.partials(t, x);
                let mut rx = [0.0; NS];
                for c in 0..NX {
                    rx[c] = jx[(i, c)];
                }
                (rx, std::array::from_fn::<f64, NU, _>(|c| ju[(i, c)]))
            }
            Unknown::Derivative(_) => return false,
            Unknown::Output(v) => match self.output_gradient(t, x, q, v) {
                Some(g) => g,
                None => return false,
            },
        };
        let n = gx.len().min(NS);
        gx[..n].copy_from_slice(&rx[..n]);
        let m = gu.len().min(NU);
        gu[..m].copy_from_slice(&ru[..m]);
        true
    }
}
