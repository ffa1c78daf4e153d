//! The catheter as a planar pseudo-rigid-body (PRB) chain lying on a plate.
//!
//! `N` rigid links of length `l = L / N` joined by torsional springs `k = E I / l`,
//! `I = pi d^4 / 64`, clamped at the rack. The tip carries the four magnets, moment `m_t`
//! along the last link. With joint angles `q` and link angles `phi_j = phi_0 + sum_{i<=j} q_i`
//! the potential energy is
//!
//!   U(q) = sum_i k q_i^2 / 2  -  m_tip(phi_N) . B(p_tip(q)).
//!
//! The catheter is overdamped (it moves in fluid on a plate), so each joint follows
//! `c dq_i/dt = g_i` with `g = -dU/dq`, except where Coulomb friction with the plate holds it:
//! the plate can resist a torque `f_i = mu w (L - s_i)^2 / 2` at joint `i` (wet weight `w` per
//! metre of the part of the catheter beyond the joint, all of it sliding about the joint), so
//!
//!   c dq_i/dt = sign(g_i) max(|g_i| - f_i, 0).
//!
//! That stick-slip threshold per joint is a Prandtl–Ishlinskii-like elasto-plastic hysteresis
//! (rate independent, with memory of past reversals). The polymer is also viscoelastic: each
//! joint has a Maxwell arm (a spring `k_v` in series with a dashpot) beside its spring, a
//! standard linear solid whose rest angle creeps after the joint, `dr/dt = (q - r) / T`, and
//! adds `-k_v (q - r)` to `g`. It remembers the last seconds of motion (rate-dependent
//! hysteresis); the paper names friction and viscoelasticity as the sources of its loops. The energy also has several minima when
//! the field turns far from the tip's direction, so the chain can snap through as well.
//!
//! `dU/dq_i` has two magnetic parts: the torque `(m x B)_z` (every joint turns the tip) and the
//! gradient force `(grad (m . B)) . dp_tip/dq_i` with `dp_tip/dq_i = z x (p_tip - p_i)`.

use super::field::FieldSample;

/// Number of links of the chain.
pub const LINKS: usize = 5;

/// Physical parameters of the catheter (SI).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CatheterParams {
    /// Free length in m (the paper's 10 cm catheter).
    pub length_m: f64,
    /// Outer diameter in m.
    pub diameter_m: f64,
    /// Young's modulus in Pa (paper: 200 kPa).
    pub youngs_pa: f64,
    /// Density in kg/m^3 (paper: 1100).
    pub density_kg_m3: f64,
    /// Density of the fluid it lies in, kg/m^3 (water): buoyancy leaves the wet weight.
    pub fluid_density_kg_m3: f64,
    /// Magnetic moment of the four tip magnets, A m^2.
    pub tip_moment_am2: f64,
    /// Relaxation time c / k of one joint, s (sets the 1-5 Hz dynamics).
    pub relax_time_s: f64,
    /// Coulomb friction coefficient with the plate (0: no hysteresis from friction).
    pub plate_mu: f64,
    /// Viscoelastic creep: stiffness of each joint's Maxwell arm relative to `k` (0: elastic).
    pub creep_ratio: f64,
    /// Relaxation time of the Maxwell arm, s.
    pub creep_time_s: f64,
}

impl Default for CatheterParams {
    fn default() -> Self {
        // Four N52 cylinders of 1 mm x 1 mm: 4 * 1.15e6 A/m * pi * 0.5^2 * 1 mm^3 = 3.6e-3 A m^2.
        let cyl_m3 = core::f64::consts::PI * 0.5e-3 * 0.5e-3 * 1e-3;
        CatheterParams {
            length_m: 0.100,
            diameter_m: 0.003,
            youngs_pa: 200e3,
            density_kg_m3: 1100.0,
            fluid_density_kg_m3: 1000.0,
            tip_moment_am2: 4.0 * 1.15e6 * cyl_m3,
            relax_time_s: 0.06,
            plate_mu: 0.0,
            creep_ratio: 0.0,
            creep_time_s: 1.5,
        }
    }
}

impl CatheterParams {
    /// Bending stiffness E I in N m^2.
    pub fn bending_stiffness_nm2(&self) -> f64 {
        let d = self.diameter_m;
        self.youngs_pa * core::f64::consts::PI * d * d * d * d / 64.0
    }
    /// Link length in m.
    pub fn link_m(&self) -> f64 {
        self.length_m / LINKS as f64
    }
    /// Joint spring constant k = E I / l in N m / rad.
    pub fn joint_stiffness(&self) -> f64 {
        self.bending_stiffness_nm2() / self.link_m()
    }
    /// Wet weight per metre (gravity minus buoyancy), N/m.
    pub fn wet_weight_n_per_m(&self) -> f64 {
        let a = core::f64::consts::PI * self.diameter_m * self.diameter_m / 4.0;
        (self.density_kg_m3 - self.fluid_density_kg_m3).max(0.0) * a * 9.81
    }
    /// Friction torque the plate can resist at joint `i`, N m.
    pub fn friction_torque(&self, i: usize) -> f64 {
        let beyond = self.length_m - i as f64 * self.link_m();
        self.plate_mu * self.wet_weight_n_per_m() * beyond * beyond / 2.0
    }
}

/// Where the chain is clamped and which way it points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clamp {
    /// Clamp position in m (plate frame).
    pub pos_m: [f64; 2],
    /// Direction of the unbent catheter, rad.
    pub angle_rad: f64,
}

/// The state of the chain: its joint angles and the rest angles of the creep elements.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Chain {
    /// Joint angles q_i in rad.
    pub q: [f64; LINKS],
    /// Rest angles r_i of the viscoelastic (Maxwell) arms, rad.
    pub r: [f64; LINKS],
    /// The last sub-step's generalised force and joint step (see [`Chain::relax`]).
    last_g: [f64; LINKS],
    last_dq: [f64; LINKS],
}

/// Joint positions and the tip's pose for a given `q`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Positions of the joints (index 0 is the clamp) and of the tip (index LINKS), m.
    pub points_m: [[f64; 2]; LINKS + 1],
    /// Angle of the last link (the tip's direction), rad.
    pub tip_angle_rad: f64,
}

impl Chain {
    /// Forward kinematics.
    pub fn pose(&self, p: &CatheterParams, clamp: &Clamp) -> Pose {
        let l = p.link_m();
        let mut pts = [[0.0; 2]; LINKS + 1];
        pts[0] = clamp.pos_m;
        let mut phi = clamp.angle_rad;
        for i in 0..LINKS {
            phi += self.q[i];
            pts[i + 1] = [pts[i][0] + l * libm::cos(phi), pts[i][1] + l * libm::sin(phi)];
        }
        Pose { points_m: pts, tip_angle_rad: phi }
    }

    /// Generalised forces g = -dU/dq at this pose, given the field sample at the tip.
    pub fn forces(&self, p: &CatheterParams, pose: &Pose, field: &FieldSample) -> [f64; LINKS] {
        let k = p.joint_stiffness();
        let (s, c) = (libm::sin(pose.tip_angle_rad), libm::cos(pose.tip_angle_rad));
        let m = [p.tip_moment_am2 * c, p.tip_moment_am2 * s];
        let b = field.b_t;
        // (m x B)_z: the magnetic torque, the same on every joint.
        let torque = m[0] * b[1] - m[1] * b[0];
        // grad(m . B) with m held fixed: F_b = sum_a m_a dB_a/dx_b.
        let g = field.grad_t_per_m;
        let force = [m[0] * g[0][0] + m[1] * g[1][0], m[0] * g[0][1] + m[1] * g[1][1]];
        let tip = pose.points_m[LINKS];
        let mut out = [0.0; LINKS];
        for (i, o) in out.iter_mut().enumerate() {
            let arm = [tip[0] - pose.points_m[i][0], tip[1] - pose.points_m[i][1]];
            // F . (z x arm) = arm_x F_y - arm_y F_x
            let moment = arm[0] * force[1] - arm[1] * force[0];
            let creep = p.creep_ratio * k * (self.q[i] - self.r[i]);
            *o = -k * self.q[i] - creep + torque + moment;
        }
        out
    }

    /// One step of the overdamped stick-slip dynamics `c dq_i/dt = g_i` (beyond the plate's
    /// friction) and of the creep arms, `dr_i/dt = (q_i - r_i) / T_creep`.
    ///
    /// The step is explicit while it is stable. An overdamped joint never overshoots, so a
    /// force that changed sign since the last step says the step was too long for the local
    /// stiffness `s_i = -dg_i/dq_i` (near the magnets at full extension the magnetic stiffness
    /// exceeds the `2 c / dt` that explicit Euler tolerates, and the chain flipped between two
    /// shapes every sub-step). Then the step is the linearly implicit one,
    /// `dq_i = dt g_i / (c + dt s_i)`, with `s_i` the secant over the last step, which lands
    /// short of the equilibrium instead of past it; where the force keeps its sign the step is
    /// the explicit one. The twin's tests hold the tip still at rest and free of back-and-forth
    /// between sub-steps while the servos move near full extension.
    pub fn relax(&mut self, p: &CatheterParams, g: &[f64; LINKS], dt_s: f64) {
        let c = p.joint_stiffness() * p.relax_time_s;
        let a = dt_s / p.creep_time_s;
        #[allow(clippy::needless_range_loop)] // q, r, g and the friction share the index
        for i in 0..LINKS {
            self.r[i] += a * (self.q[i] - self.r[i]);
            let f = p.friction_torque(i);
            let excess = g[i].abs() - f;
            let mut dq = 0.0;
            if excess > 0.0 {
                let overshot = g[i] * self.last_g[i] < 0.0 && self.last_dq[i] != 0.0;
                dq = if overshot {
                    let stiffness = ((self.last_g[i] - g[i]) / self.last_dq[i]).max(0.0);
                    dt_s * excess * g[i].signum() / (c + dt_s * stiffness)
                } else {
                    dt_s / c * excess * g[i].signum()
                };
                self.q[i] += dq;
            }
            self.last_g[i] = g[i];
            self.last_dq[i] = dq;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magnitudes_match_the_physics_notes() {
        let p = CatheterParams::default();
        // PHYSICS.md: EI ~ 8e-7 N m^2 for d = 3 mm; m_tip ~ 3.6e-3 A m^2.
        assert!((p.bending_stiffness_nm2() - 7.95e-7).abs() < 0.05e-7);
        assert!((p.tip_moment_am2 - 3.6e-3).abs() < 0.05e-3);
    }

    #[test]
    fn straight_chain_reaches_its_length() {
        let p = CatheterParams::default();
        let clamp = Clamp { pos_m: [0.0, 0.0], angle_rad: -core::f64::consts::FRAC_PI_2 };
        let pose = Chain::default().pose(&p, &clamp);
        assert!((pose.points_m[LINKS][1] + 0.1).abs() < 1e-12);
        assert!(pose.points_m[LINKS][0].abs() < 1e-12);
    }

    #[test]
    fn uniform_field_bends_the_tip_towards_it_and_springs_resist() {
        let p = CatheterParams::default();
        let clamp = Clamp { pos_m: [0.0, 0.0], angle_rad: -core::f64::consts::FRAC_PI_2 };
        // 5 mT along +x: the tip turns from -y towards +x.
        let field = FieldSample { b_t: [5e-3, 0.0], grad_t_per_m: [[0.0; 2]; 2] };
        let mut ch = Chain::default();
        for _ in 0..5000 {
            let pose = ch.pose(&p, &clamp);
            let g = ch.forces(&p, &pose, &field);
            ch.relax(&p, &g, 0.002);
        }
        let pose = ch.pose(&p, &clamp);
        let tip_angle = pose.tip_angle_rad + core::f64::consts::FRAC_PI_2;
        assert!(tip_angle > 0.3 && tip_angle < core::f64::consts::FRAC_PI_2, "{tip_angle}");
        // Equilibrium: every joint carries the same torque, k q_i = m B sin(angle to field).
        let t = p.tip_moment_am2 * 5e-3 * libm::cos(pose.tip_angle_rad + core::f64::consts::FRAC_PI_2);
        for q in ch.q {
            assert!((p.joint_stiffness() * q - t).abs() < 1e-3 * t.abs(), "{q}");
        }
    }
}
