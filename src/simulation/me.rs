//! Model Exchange and directional derivatives: the same model, seen as
//! states, derivatives and event indicators for the importer's integrator.

use super::Simulation;
use crate::model::{self, NE, NQ, NS, NU, NX};
use crate::solver::{HybridSystem, Vector, DEADBAND};
use crate::variables::{variable_in, DERIVATIVE_VRS, STATE_VRS};

/// Nominal magnitudes of the states, so that states divided by them are of
/// order one: the integrator's scales for x, then 10 kJ for the energies
/// and 1 J for the small make-up work. Importers scale their absolute
/// tolerances by these.
pub const NOMINALS: [f64; NS] = {
    let mut n = [1e4; NS];
    let mut i = 0;
    while i < NX {
        n[i] = model::STATE_SCALE[i];
        i += 1;
    }
    n[NX + model::E_MAKEUP] = 1.0;
    n
};

/// What fmi2NewDiscreteStates reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EventUpdate {
    pub values_changed: bool,
    pub modes_changed: bool,
}

fn count(name: &str, n: usize, want: usize) -> Result<(), String> {
    if n == want {
        Ok(())
    } else {
        Err(format!("{name}: {n} values given, this model has {want}"))
    }
}

impl Simulation {
    pub fn set_time(&mut self, t: f64) -> Result<(), String> {
        if !t.is_finite() {
            return Err(format!("time {t} is not finite"));
        }
        self.time = t;
        Ok(())
    }

    pub fn set_continuous_states(&mut self, xs: &[f64]) -> Result<(), String> {
        count("fmi2SetContinuousStates", xs.len(), NS)?;
        if let Some(i) = xs.iter().position(|v| !v.is_finite()) {
            return Err(format!("state {i} = {} is not finite; states kept", xs[i]));
        }
        self.x = Vector::<NX>::from_column_slice(&xs[..NX]);
        self.q = Vector::<NQ>::from_column_slice(&xs[NX..]);
        Ok(())
    }

    pub fn continuous_states(&mut self, out: &mut [f64]) -> Result<(), String> {
        count("fmi2GetContinuousStates", out.len(), NS)?;
        self.sample_now();
        out[..NX].copy_from_slice(self.x.as_slice());
        out[NX..].copy_from_slice(self.q.as_slice());
        Ok(())
    }

    pub fn nominals(&self, out: &mut [f64]) -> Result<(), String> {
        count("fmi2GetNominalsOfContinuousStates", out.len(), NS)?;
        out.copy_from_slice(&NOMINALS);
        Ok(())
    }

    pub fn derivatives(&mut self, out: &mut [f64]) -> Result<(), String> {
        count("fmi2GetDerivatives", out.len(), NS)?;
        self.sync_inputs();
        let (dx, de) = self.model.rhs(self.time, &self.x);
        out[..NX].copy_from_slice(dx.as_slice());
        out[NX..].copy_from_slice(de.as_slice());
        if out.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err("a derivative is not finite".into())
        }
    }

    pub fn event_indicators(&mut self, out: &mut [f64]) -> Result<(), String> {
        count("fmi2GetEventIndicators", out.len(), NE)?;
        self.sync_inputs();
        out.copy_from_slice(self.model.indicators(self.time, &self.x).as_slice());
        Ok(())
    }

    /// Event iteration (fmi2NewDiscreteStates): inputs set in event mode
    /// take effect, and every mode the state contradicts switches (a shaft
    /// that reaches rest sticks and its speed is set to exactly 0). The
    /// importer stops at a located zero crossing, within its root tolerance
    /// on either side of it, so an indicator within `NEAR` of zero that is
    /// moving towards its forbidden side counts as crossed.
    pub fn update_discrete_states(&mut self) -> Result<EventUpdate, String> {
        const NEAR: f64 = 1e-7;
        self.sync_inputs();
        if self.pending != self.model.inputs {
            // The discrete inputs held since continuous-time mode.
            self.model.set_inputs(self.time, &self.pending);
        }
        self.inputs_touched = false;
        let (x0, modes0) = (self.x, self.modes);
        let mut switched = [false; NE];
        for _ in 0..=NE {
            let g = self.model.indicators(self.time, &self.x);
            let (dx, _) = self.model.rhs(self.time, &self.x);
            // The indicators are affine in the state: this is their rate.
            let rate = self.model.indicators(self.time, &(self.x + dx)) - g;
            let w = self.model.watch();
            let side = |k: usize| w[k].sign();
            let Some(k) = (0..NE).find(|&k| {
                let (sg, sr) = (side(k) * g[k], side(k) * rate[k]);
                !switched[k] && (sg > DEADBAND || (sg > -NEAR && sr > 0.0))
            }) else {
                break;
            };
            self.model.switch(k, self.time, &mut self.x);
            switched[k] = true;
        }
        self.modes = self.model.modes;
        Ok(EventUpdate {
            values_changed: self.x != x0,
            modes_changed: self.modes != modes0,
        })
    }

    /// After an accepted integrator step: whether the state already
    /// contradicts a mode (an event the importer's root finder passed over).
    pub fn event_pending(&mut self) -> bool {
        self.sync_inputs();
        let g = self.model.indicators(self.time, &self.x);
        let w = self.model.watch();
        (0..NE).any(|k| w[k].sign() * g[k] > DEADBAND)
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
        self.at_time(|s| s.directional_in_modes(unknowns, knowns, seed, out))
    }

    fn directional_in_modes(
        &self,
        unknowns: &[u32],
        knowns: &[u32],
        seed: &[f64],
        out: &mut [f64],
    ) -> Result<(), String> {
        let mut cols = [0usize; 64];
        if knowns.len() > cols.len() {
            return Err(format!("at most {} knowns at once", cols.len()));
        }
        for (c, &k) in cols.iter_mut().zip(knowns) {
            *c = if let Some(i) = STATE_VRS.iter().position(|&s| s == k) {
                i
            } else if let Some(i) = model::REAL_INPUTS
                .iter()
                .position(|&s| s == k && variable_in(self.model_index, s).is_some())
            {
                NS + i
            } else {
                let names: Vec<&str> = model::REAL_INPUTS
                    .iter()
                    .filter_map(|&s| variable_in(self.model_index, s))
                    .map(|v| v.name)
                    .collect();
                return Err(format!(
                    "value reference {k} is not a continuous state or a Real input ({})",
                    names.join(", ")
                ));
            };
        }
        let (a, b) = self.model.full_jacobian(self.time, &self.x);
        for (o, &u) in out.iter_mut().zip(unknowns) {
            let (gx, gu) = if let Some(i) = DERIVATIVE_VRS.iter().position(|&d| d == u) {
                let mut gx = [0.0; NS];
                let mut gu = [0.0; NU];
                for (j, g) in gx.iter_mut().enumerate() {
                    *g = a[(i, j)];
                }
                for (j, g) in gu.iter_mut().enumerate() {
                    *g = b[(i, j)];
                }
                (gx, gu)
            } else {
                self.model
                    .output_gradient(self.time, &self.x, &self.q, u)
                    .ok_or_else(|| {
                        format!("value reference {u} is not a state derivative or a Real output")
                    })?
            };
            *o = cols[..knowns.len()]
                .iter()
                .zip(seed)
                .map(|(&c, &s)| if c < NS { gx[c] * s } else { gu[c - NS] * s })
                .sum();
        }
        Ok(())
    }
}

const _: () = assert!(NS == STATE_VRS.len() && NE == crate::variables::NUMBER_OF_EVENT_INDICATORS);
const _: () = assert!(model::NX + model::NQ == NS);
