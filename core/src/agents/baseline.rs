//! The classical baseline: a damped Gauss–Newton (Jacobian) controller on the surrogate.
//! At each step it linearises the surrogate's settled map `θ ↦ x(θ)` at the command it holds
//! (central differences, 1 deg), and moves by `Δθ = k (JᵀJ + μ I)⁻¹ Jᵀ (xg - x)`, clipped to
//! ±5 deg per servo, with `x` the observed position. What a control engineer would try first
//! with a learned model at hand; it needs no training.

use super::Controller;
use crate::env::{Observation, SurrogatePlant};
use crate::linalg::solve2;
use crate::rig::{ServoCommand, MAX_STEP_DEG};

/// The Jacobian controller.
#[derive(Clone, Debug)]
pub struct JacobianController {
    model: SurrogatePlant,
    /// Gain `k` (1 = a full Newton step).
    pub gain: f64,
    /// Damping `μ`, mm²/deg².
    pub damping: f64,
}

impl JacobianController {
    /// On this surrogate, gain 0.6, damping 1e-3.
    pub fn new(model: SurrogatePlant) -> Self {
        JacobianController { model, gain: 0.6, damping: 1e-3 }
    }

    /// `∂x/∂(θ1, θ3)` at `c`, mm/deg, columns θ1 and θ3.
    pub fn jacobian(&mut self, c: ServoCommand) -> [[f64; 2]; 2] {
        const H: f64 = 1.0;
        let mut col = |d1: f64, d3: f64| {
            let plus = ServoCommand::new(c.servo1_deg + d1, c.servo3_deg + d3).clamped();
            let minus = ServoCommand::new(c.servo1_deg - d1, c.servo3_deg - d3).clamped();
            let span = (plus.servo1_deg - minus.servo1_deg) + (plus.servo3_deg - minus.servo3_deg);
            let (p, m) = (self.model.settled_mm(plus), self.model.settled_mm(minus));
            [(p[0] - m[0]) / span, (p[1] - m[1]) / span]
        };
        let j1 = col(H, 0.0);
        let j3 = col(0.0, H);
        [[j1[0], j3[0]], [j1[1], j3[1]]]
    }
}

impl Controller for JacobianController {
    fn name(&self) -> &str {
        "baseline"
    }
    fn act(&mut self, o: &Observation) -> [f64; 2] {
        let j = self.jacobian(o.command);
        let e = [o.goal_mm[0] - o.position_mm[0], o.goal_mm[1] - o.position_mm[1]];
        // (JᵀJ + μI) Δ = Jᵀ e, 2 x 2.
        let a = j[0][0] * j[0][0] + j[1][0] * j[1][0] + self.damping;
        let b = j[0][0] * j[0][1] + j[1][0] * j[1][1];
        let d = j[0][1] * j[0][1] + j[1][1] * j[1][1] + self.damping;
        let r0 = j[0][0] * e[0] + j[1][0] * e[1];
        let r1 = j[0][1] * e[0] + j[1][1] * e[1];
        let (step, _) = solve2([[a, b], [b, d]], [r0, r1]);
        step.map(|s| (self.gain * s).clamp(-MAX_STEP_DEG, MAX_STEP_DEG))
    }
}
