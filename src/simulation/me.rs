//! Model Exchange and directional derivatives: the same model, seen as
//! states, derivatives and event indicators for the importer's integrator.
//! The importer's state vector is x, then the quadratures q, then the
//! model's extra states (as the variable table lists them).

use super::Simulation;
use super::MAX_RATES;
use crate::instance::values::in_declared_range;
use crate::instance::values::Values;
use crate::instance::EventUpdate;
use crate::model::{Physics, Unknown};
use crate::solver::{Vector, DEADBAND};
use crate::variables::{variable_in, Causality, Slots, VarType, Variable, MODELS};

/// Whether an indicator that stands at `sg` on its watched side (positive
/// is forbidden) and moves at `sr` towards it contradicts its mode. The
/// importer stops at a located zero crossing within its root tolerance on
/// either side of it, so within `NEAR` of zero the direction decides: an
/// indicator heading for its forbidden side counts as crossed, and one
/// heading back from it, as a mode just switched early leaves it, does not
/// (else the next check would switch it back, and the crossing switch it
/// again, within a microsecond).
fn crossed(sg: f64, sr: f64) -> bool {
    const NEAR: f64 = 1e-7;
    if sr > 0.0 {
        sg > -NEAR
    } else if sr < 0.0 {
        sg > NEAR
    } else {
        sg > DEADBAND
    }
}

fn count(n: usize, want: usize, what: &str) -> Result<(), String> {
    if n == want {
        Ok(())
    } else {
        Err(format!("{n} values given, this model has {want} {what}"))
    }
}

/// A value reference in a message: with its variable's name and kind when
/// this model has one, so that a refusal says what was asked for.
fn reference(model: usize, vr: u32) -> String {
    match variable_in(model, vr) {
        Some(v) => format!(
            "value reference {vr} ({}, a {:?} {:?})",
            v.name, v.var_type, v.causality
        ),
        None => format!("value reference {vr} (no variable of this model)"),
    }
}

/// Room for a model's states and Real inputs in the directional
/// derivatives, which allocate nothing.
const MAX_STATES: usize = 64;
const MAX_INPUTS: usize = 16;

impl<P, const N: usize, const Q: usize, const E: usize> Simulation<P, N, Q, E>
where
    P: Physics<N, Q, E>,
{
    /// How many continuous states the importer sees.
    pub fn state_count(&self) -> usize {
        MODELS[self.model_index].states.len()
    }

    /// `n` values are this model's ME states, and this instance has them
    /// (a Co-Simulation one keeps a pump's lag in closed form instead; the
    /// core refuses its ME calls, this keeps the slices in bounds anyway).
    fn state_layout(&self, n: usize) -> Result<(), String> {
        count(n, self.state_count(), "continuous states")?;
        if N + Q + self.model.extra_states().len() != n {
            return Err("this instance has no Model Exchange states".into());
        }
        Ok(())
    }

    pub fn set_time(&mut self, t: f64) -> Result<(), String> {
        if !t.is_finite() {
            return Err(format!("time {t:?} is not finite"));
        }
        if t < self.start_time {
            return Err(format!(
                "time {t:?} is before the start time {:?}",
                self.start_time
            ));
        }
        self.time = t;
        Ok(())
    }

    pub fn set_continuous_states(&mut self, xs: &[f64]) -> Result<(), String> {
        self.state_layout(xs.len())?;
        if let Some(i) = xs.iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "state {i} ({}) = {} is not finite; states kept",
                super::nth_name(MODELS[self.model_index].states, i),
                xs[i]
            ));
        }
        self.x = Vector::<N>::from_column_slice(&xs[..N]);
        self.q = Vector::<Q>::from_column_slice(&xs[N..N + Q]);
        self.model.set_extra_states(&xs[N + Q..]);
        Ok(())
    }

    pub fn continuous_states(&mut self, out: &mut [f64]) -> Result<(), String> {
        self.state_layout(out.len())?;
        // An ideal swash plate's state is its command, set perhaps just now.
        self.sync_inputs();
        self.sample_now();
        out[..N].copy_from_slice(self.x.as_slice());
        out[N..N + Q].copy_from_slice(self.q.as_slice());
        out[N + Q..].copy_from_slice(self.model.extra_states());
        Ok(())
    }

    /// Nominal magnitudes of the states, so that states divided by them are
    /// of order one: the table's, as modelDescription.xml declares them
    /// (the integrator's scales for x and the quadratures' own, a test
    /// checks). Importers scale their absolute tolerances by these.
    pub fn nominals(&self, out: &mut [f64]) -> Result<(), String> {
        count(out.len(), self.state_count(), "continuous states")?;
        out.copy_from_slice(MODELS[self.model_index].state_nominals);
        Ok(())
    }

    pub fn derivatives(&mut self, out: &mut [f64]) -> Result<(), String> {
        self.state_layout(out.len())?;
        self.sync_inputs();
        let (dx, dq) = self.model.rhs(self.time, &self.x);
        out[..N].copy_from_slice(dx.as_slice());
        out[N..N + Q].copy_from_slice(dq.as_slice());
        self.model.extra_derivatives(self.time, &mut out[N + Q..]);
        match out.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(i) => Err(format!(
                "{} = {} is not finite",
                super::nth_name(MODELS[self.model_index].derivatives, i),
                out[i]
            )),
        }
    }

    pub fn event_indicators(&mut self, out: &mut [f64]) -> Result<(), String> {
        count(out.len(), E, "event indicators")?;
        self.sync_inputs();
        out.copy_from_slice(self.model.indicators(self.time, &self.x).as_slice());
        match out.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(i) => Err(format!(
                "event indicator {i} ({}) = {} is not finite",
                Self::event_name(i),
                out[i]
            )),
        }
    }

    /// Event iteration (fmi2NewDiscreteStates): inputs set in event mode
    /// take effect, and every mode the state contradicts switches (a shaft
    /// that reaches rest sticks and its speed is set to exactly 0); see
    /// `crossed` for what counts as contradicted.
    ///
    /// Called again with time, states and inputs as it left them, it
    /// changes nothing: the iteration is at its fixed point (FMI 2.0, 3.1),
    /// as a master that iterates several FMUs' events at one instant
    /// needs. Judged again, a mode switched a little early could switch
    /// back: a shaft broken away just short of its root (its driving
    /// torque still rising to the load) starts at w_s = 0 with a
    /// deceleration of some 1e-7 rad/s2 that the rising torque reverses
    /// within a microsecond, and would stick again, then break away again,
    /// without time advancing.
    pub fn update_discrete_states(&mut self) -> Result<EventUpdate, String> {
        if self.settled.as_ref().is_some_and(|s| {
            s.time == self.time
                && s.x == self.x
                && s.extra == self.model.extra_states()
                && s.inputs == self.pending
        }) {
            return Ok(EventUpdate {
                values_changed: false,
                modes_changed: false,
            });
        }
        // The discrete inputs held since continuous-time mode.
        self.take_discrete_inputs();
        let (x0, modes0) = (self.x, self.modes);
        let mut switched = [false; E];
        for _ in 0..=E {
            let g = self.model.indicators(self.time, &self.x);
            let rate = self.indicator_rates(&g);
            let w = self.model.watch();
            let Some(k) = (0..E)
                .find(|&k| !switched[k] && crossed(w[k].sign() * g[k], w[k].sign() * rate[k]))
            else {
                break;
            };
            self.model.switch(k, self.time, &mut self.x);
            switched[k] = true;
        }
        self.modes = self.model.mode();
        // The next step's reference; an input set in event mode jumped
        // here, so it is no drift.
        self.accept(false);
        self.settled = Some(super::Settled {
            time: self.time,
            x: self.x,
            extra: self.model.extra_states().to_vec(),
            inputs: self.pending.clone(),
        });
        Ok(EventUpdate {
            values_changed: self.x != x0,
            modes_changed: self.modes != modes0,
        })
    }

    /// Event mode: discrete inputs set there act at once (the modes still
    /// switch in the event iteration).
    pub fn take_discrete_inputs(&mut self) {
        if !(self.model_exchange && self.initialized) {
            return;
        }
        self.sync_inputs();
        if &self.pending != self.model.inputs() {
            self.model.set_inputs(self.time, &self.pending.clone(), &[]);
        }
        self.inputs_touched = false;
    }

    /// After an accepted integrator step: whether the state already
    /// contradicts a mode (an event the importer's root finder passed
    /// over), or a discrete input set in continuous-time mode waits for
    /// the event iteration that applies it (FMI 2.0 sets them in event
    /// mode only; fmpy sets them at every root-function call). Asked for
    /// here, it acts at the end of this step, not at whatever event comes
    /// next for another reason.
    pub fn event_pending(&mut self) -> bool {
        self.sync_inputs();
        self.accept(true);
        if self.initialized && &self.pending != self.model.inputs() {
            return true;
        }
        let g = self.model.indicators(self.time, &self.x);
        let w = self.model.watch();
        let beyond = |k: usize| w[k].sign() * g[k] > DEADBAND;
        if !(0..E).any(beyond) {
            return false;
        }
        // Only then is the rate worth a right-hand side.
        let rate = self.indicator_rates(&g);
        (0..E).any(|k| beyond(k) && crossed(w[k].sign() * g[k], w[k].sign() * rate[k]))
    }

    /// The indicators' rates of change along the state's motion and the
    /// Real inputs', each input at its rate over the last accepted step:
    /// an input the importer drives continuously (a coupled drivetrain's
    /// torque on the shaft) may be what carries an indicator across, as
    /// it breaks a stuck shaft away, and held it would leave the
    /// direction to the states' noise. Over a microsecond, far below the
    /// model's time constants: the indicators are piecewise affine in the
    /// state, with kinks (|d|, |T_s|) that a longer step could reach past.
    fn indicator_rates(&self, g: &Vector<E>) -> Vector<E> {
        const H: f64 = 1e-6;
        let (dx, _) = self.model.rhs(self.time, &self.x);
        let x = self.x + dx * H;
        let n = P::REAL_INPUTS.len().min(MAX_RATES);
        if self.drift[..n].iter().all(|&r| r == 0.0) {
            return (self.model.indicators(self.time, &x) - g) / H;
        }
        let mut moved = self.model.clone();
        let mut inputs = moved.inputs().clone();
        for (&vr, &rate) in P::REAL_INPUTS.iter().zip(&self.drift) {
            if let (Some(slot), Some(v)) = (inputs.real_mut(vr), crate::variables::variable(vr)) {
                *slot = (*slot + rate * H).clamp(v.min, v.max);
            }
        }
        moved.set_inputs(self.time, &inputs, &[]);
        (moved.indicators(self.time, &x) - g) / H
    }

    /// An accepted point at the current time (an integrator step the
    /// importer completed, if `step`; else a settled event iteration): the
    /// Real inputs there, and after a step their rates over it.
    fn accept(&mut self, step: bool) {
        let mut u = [0.0; MAX_RATES];
        for (slot, &vr) in u.iter_mut().zip(P::REAL_INPUTS) {
            *slot = self.model.inputs().real(vr).unwrap_or(0.0);
        }
        if let Some((t0, u0)) = self.accepted.filter(|_| step) {
            let dt = self.time - t0;
            if dt > 0.0 {
                let n = P::REAL_INPUTS.len().min(MAX_RATES);
                for ((d, a), b) in self.drift[..n].iter_mut().zip(&u).zip(&u0) {
                    *d = (a - b) / dt;
                }
                if !self.drift.iter().all(|d| d.is_finite()) {
                    self.drift = [0.0; MAX_RATES];
                }
            }
        }
        self.accepted = Some((self.time, u));
    }

    /// fmi2GetDirectionalDerivative: the analytic Jacobian of derivatives,
    /// outputs and locals (unknowns) by states and Real inputs (knowns),
    /// applied to `seed`.
    pub fn directional_derivative(
        &mut self,
        unknowns: &[u32],
        knowns: &[u32],
        seed: &[f64],
        out: &mut [f64],
    ) -> Result<(), String> {
        if !self.initialized {
            return self.initial_directional(unknowns, knowns, seed, out);
        }
        self.at_time(|s| s.directional_in_modes(unknowns, knowns, seed, out))
    }

    /// fmi2GetDirectionalDerivative in Initialization Mode (FMI 2.0, 2.1.9):
    /// the unknowns are the initial unknowns, the knowns the Real inputs and
    /// parameters. The initial state itself depends on them (the pump line
    /// starts at the pressure that passes the pumps' flow through the
    /// valve), so the Jacobian at a fixed state is not what is asked; this
    /// differentiates the values as the getters compute them, by central
    /// differences on copies of the instance (one-sided, of second order,
    /// at a declared bound). Initialisation only: the cost does not matter.
    fn initial_directional(
        &self,
        unknowns: &[u32],
        knowns: &[u32],
        seed: &[f64],
        out: &mut [f64],
    ) -> Result<(), String> {
        let model = self.model_index;
        let spec = &MODELS[model];
        let unknown_vars = unknowns
            .iter()
            .map(|&u| match variable_in(model, u) {
                Some(v)
                    if v.var_type == VarType::Real
                        && matches!(v.causality, Causality::Output | Causality::Local) =>
                {
                    Ok(v)
                }
                _ => Err(format!(
                    "{} is not a Real output, state or state derivative",
                    reference(model, u)
                )),
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut known_vars = Vec::new();
        for &k in knowns {
            let v = match variable_in(model, k) {
                Some(v)
                    if v.var_type == VarType::Real
                        && matches!(v.causality, Causality::Input | Causality::Parameter) =>
                {
                    v
                }
                Some(v) if spec.states.contains(&k) => {
                    return Err(format!(
                        "{} is a state, which in Initialization Mode is an unknown, not a known",
                        v.name
                    ))
                }
                _ => {
                    return Err(format!(
                        "{} is not a Real input or parameter",
                        reference(model, k)
                    ))
                }
            };
            let at = match v.causality {
                Causality::Parameter => self.model.parameters().real(k),
                _ => self.pending.real(k),
            };
            known_vars.push((v, at.unwrap_or(f64::NAN)));
        }
        out.fill(0.0);
        let values = |v: &Variable, x: f64| -> Vec<f64> {
            let mut c = self.clone();
            c.write_real(v, x);
            let mut e = Default::default();
            unknown_vars
                .iter()
                .map(|u| c.read_real(u, &mut e).unwrap_or(f64::NAN))
                .collect()
        };
        for (&(v, u), &s) in known_vars.iter().zip(seed) {
            if s == 0.0 {
                continue;
            }
            let d = 1e-6 * if u != 0.0 { u.abs() } else { 1.0 };
            let fits = |x: f64| in_declared_range(v, x);
            let slope: Vec<f64> = if fits(u - d) && fits(u + d) {
                let (a, b) = (values(v, u - d), values(v, u + d));
                a.iter().zip(&b).map(|(a, b)| (b - a) / (2.0 * d)).collect()
            } else {
                // At a bound: into the declared range only.
                let d = if fits(u + d) { d } else { -d };
                let (f0, f1, f2) = (values(v, u), values(v, u + d), values(v, u + 2.0 * d));
                (0..f0.len())
                    .map(|i| super::one_sided_slope(f0[i], f1[i], f2[i], d))
                    .collect()
            };
            for (o, g) in out.iter_mut().zip(slope) {
                *o += s * g;
            }
        }
        if out.iter().all(|o| o.is_finite()) {
            Ok(())
        } else {
            Err("the initial values' derivatives are not finite here".into())
        }
    }

    fn directional_in_modes(
        &self,
        unknowns: &[u32],
        knowns: &[u32],
        seed: &[f64],
        out: &mut [f64],
    ) -> Result<(), String> {
        let spec = &MODELS[self.model_index];
        let ns = spec.states.len();
        let inputs = P::REAL_INPUTS;
        debug_assert!(ns <= MAX_STATES && inputs.len() <= MAX_INPUTS);
        let mut cols = [0usize; 64];
        if knowns.len() > cols.len() {
            return Err(format!("at most {} knowns at once", cols.len()));
        }
        let model = self.model_index;
        for (c, &k) in cols.iter_mut().zip(knowns) {
            *c = if let Some(i) = spec.states.iter().position(|&s| s == k) {
                i
            } else if let Some(i) = inputs
                .iter()
                .position(|&s| s == k && variable_in(model, s).is_some())
            {
                MAX_STATES + i
            } else {
                let names: Vec<&str> = inputs
                    .iter()
                    .filter_map(|&s| variable_in(model, s))
                    .map(|v| v.name)
                    .collect();
                return Err(format!(
                    "{} is not a continuous state or a Real input ({})",
                    reference(model, k),
                    names.join(", ")
                ));
            };
        }
        let (mut gx, mut gu) = ([0.0; MAX_STATES], [0.0; MAX_INPUTS]);
        for (o, &u) in out.iter_mut().zip(unknowns) {
            let unknown = match spec.derivatives.iter().position(|&d| d == u) {
                Some(i) => Unknown::Derivative(i),
                None => Unknown::Output(u),
            };
            gx.fill(0.0);
            gu.fill(0.0);
            let known = variable_in(model, u).is_some()
                && self.model.gradient(
                    self.time,
                    &self.x,
                    &self.q,
                    unknown,
                    &mut gx[..ns],
                    &mut gu[..inputs.len()],
                );
            if !known {
                return Err(format!(
                    "{} is not a state, state derivative or Real output",
                    reference(model, u)
                ));
            }
            *o = cols[..knowns.len()]
                .iter()
                .zip(seed)
                .map(|(&c, &s)| {
                    if c < MAX_STATES {
                        gx[c] * s
                    } else {
                        gu[c - MAX_STATES] * s
                    }
                })
                .sum();
        }
        Ok(())
    }
}
