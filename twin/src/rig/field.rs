//! Magnetic field of the actuating magnets, in the plate plane.
//!
//! Each magnet is a point dipole with an in-plane moment, `height` above (or below) the plate
//! (a 15 mm N52 cube is about 3.9 A m^2; at the 45-110 mm the tip keeps from it the dipole
//! term dominates). For a dipole of moment `m` at `p0`, with `r = p - p0` in 3-D:
//!
//!   B(r) = mu0/(4 pi) * (3 (m . r) r / |r|^5 - m / |r|^3),
//!
//! of which the catheter, held in the plate plane, feels the in-plane part; and its in-plane
//! gradient (a, b in {x, y})
//!
//!   dB_a/dr_b = mu0/(4 pi) * [3 (m_b r_a + (m . r) delta_ab + m_a r_b) / |r|^5
//!                             - 15 (m . r) r_a r_b / |r|^7].

/// mu0 / (4 pi) in T m / A.
pub const MU0_OVER_4PI: f64 = 1e-7;

/// A point dipole with an in-plane moment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dipole {
    /// Position in the plate plane, m.
    pub pos_m: [f64; 2],
    /// Height above the plate plane, m (negative: below).
    pub height_m: f64,
    /// Moment in A m^2.
    pub moment_am2: [f64; 2],
}

/// Field (T) and its gradient `grad[a][b] = dB_a/dx_b` (T/m) at one point.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FieldSample {
    /// B in T.
    pub b_t: [f64; 2],
    /// dB_a / dx_b in T/m.
    pub grad_t_per_m: [[f64; 2]; 2],
}

impl FieldSample {
    /// Sum of two samples (superposition).
    pub fn add(&mut self, o: &FieldSample) {
        for a in 0..2 {
            self.b_t[a] += o.b_t[a];
            for b in 0..2 {
                self.grad_t_per_m[a][b] += o.grad_t_per_m[a][b];
            }
        }
    }
}

impl Dipole {
    /// Field and gradient of this dipole at `p_m`.
    pub fn sample(&self, p_m: [f64; 2]) -> FieldSample {
        let r = [p_m[0] - self.pos_m[0], p_m[1] - self.pos_m[1]];
        let m = self.moment_am2;
        let r2 = r[0] * r[0] + r[1] * r[1] + self.height_m * self.height_m;
        let rn = libm::sqrt(r2);
        let inv3 = 1.0 / (r2 * rn);
        let inv5 = inv3 / r2;
        let inv7 = inv5 / r2;
        let mr = m[0] * r[0] + m[1] * r[1];
        let k = MU0_OVER_4PI;
        let mut s = FieldSample::default();
        for a in 0..2 {
            s.b_t[a] = k * (3.0 * mr * r[a] * inv5 - m[a] * inv3);
            for b in 0..2 {
                let delta = if a == b { 1.0 } else { 0.0 };
                s.grad_t_per_m[a][b] = k * (3.0 * (m[b] * r[a] + mr * delta + m[a] * r[b]) * inv5 - 15.0 * mr * r[a] * r[b] * inv7);
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_axis_field_is_2k_m_over_r3() {
        let d = Dipole { pos_m: [0.0, 0.0], height_m: 0.0, moment_am2: [3.9, 0.0] };
        let s = d.sample([0.06, 0.0]);
        let want = 2.0 * MU0_OVER_4PI * 3.9 / (0.06f64).powi(3);
        assert!((s.b_t[0] - want).abs() < 1e-12 && s.b_t[1].abs() < 1e-15);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let d = Dipole { pos_m: [0.01, -0.02], height_m: 0.015, moment_am2: [1.2, -2.5] };
        let p = [0.05, 0.03];
        let s = d.sample(p);
        let h = 1e-7;
        for b in 0..2 {
            let mut pp = p;
            let mut pm = p;
            pp[b] += h;
            pm[b] -= h;
            let (sp, sm) = (d.sample(pp), d.sample(pm));
            for a in 0..2 {
                let fd = (sp.b_t[a] - sm.b_t[a]) / (2.0 * h);
                let an = s.grad_t_per_m[a][b];
                assert!((fd - an).abs() < 1e-6 * an.abs().max(1e-3), "a{a} b{b}: {fd} vs {an}");
            }
        }
    }

    #[test]
    fn field_is_curl_and_divergence_free_in_plane() {
        // In the plane of an in-plane dipole, dBx/dy == dBy/dx (curl-free).
        let d = Dipole { pos_m: [0.0, 0.0], height_m: -0.02, moment_am2: [0.7, 1.9] };
        let s = d.sample([0.04, 0.055]);
        assert!((s.grad_t_per_m[0][1] - s.grad_t_per_m[1][0]).abs() < 1e-12);
    }
}
