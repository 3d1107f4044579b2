//! EDM / consistency-model quantities (`docs/spec/policy.md` sections 1.2-1.5): the Karras mesh, the boundary
//! preconditioning, c_noise, the Karras loss weight and the elementwise distance.

use serde::{Deserialize, Serialize};

/// The EDM constants of the teacher and student.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Edm {
    pub sigma_min: f64,
    pub sigma_max: f64,
    pub sigma_data: f64,
    pub rho: f64,
    /// Mesh size N (`bins`).
    pub bins: usize,
    /// Log-normal training sigmas: ln sigma ~ N(p_mean, p_std^2).
    pub p_mean: f64,
    pub p_std: f64,
}

impl Default for Edm {
    fn default() -> Self {
        Self {
            sigma_min: 0.02,
            sigma_max: 80.0,
            sigma_data: 0.5,
            rho: 7.0,
            bins: 80,
            p_mean: -1.2,
            p_std: 1.2,
        }
    }
}

/// The preconditioning coefficients at one noise level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scalings {
    pub c_in: f64,
    pub c_skip: f64,
    pub c_out: f64,
    pub c_noise: f64,
}

impl Edm {
    /// sigma at Karras position `p` in [0, 1] (0 = sigma_max), clamped to [sigma_min, sigma_max].
    pub fn karras_position(&self, p: f64) -> f64 {
        let (a, b) = (
            self.sigma_max.powf(1.0 / self.rho),
            self.sigma_min.powf(1.0 / self.rho),
        );
        (a + p * (b - a))
            .powf(self.rho)
            .clamp(self.sigma_min, self.sigma_max)
    }

    /// Mesh sigma for index `i` (0 = noisiest). Indices up to and past N - 1 clamp to sigma_min (the CTM
    /// sampler uses i = N).
    pub fn sigma(&self, i: usize) -> f64 {
        self.karras_position(i as f64 / (self.bins - 1) as f64)
    }

    /// The mesh sigma_0 .. sigma_{N-1}.
    pub fn mesh(&self) -> Vec<f64> {
        (0..self.bins).map(|i| self.sigma(i)).collect()
    }

    /// The boundary ("consistency model") preconditioning, for the teacher too: D(x, sigma_min) = x exactly.
    pub fn scalings(&self, sigma: f64) -> Scalings {
        let sd2 = self.sigma_data * self.sigma_data;
        let norm = (sigma * sigma + sd2).sqrt();
        let shifted = sigma - self.sigma_min;
        Scalings {
            c_in: 1.0 / norm,
            c_skip: sd2 / (shifted * shifted + sd2),
            c_out: shifted * self.sigma_data / norm,
            c_noise: c_noise(sigma),
        }
    }

    /// Karras loss weight lambda(sigma) = (sigma^2 + sigma_d^2) / (sigma sigma_d)^2.
    pub fn loss_weight(&self, sigma: f64) -> f64 {
        let sd = self.sigma_data;
        (sigma * sigma + sd * sd) / (sigma * sd).powi(2)
    }
}

/// The network's noise input: 250 ln(sigma + 1e-44) (1000 x EDM's 1/4 ln sigma, as the reference code).
pub fn c_noise(sigma: f64) -> f64 {
    250.0 * (sigma + 1e-44).ln()
}

/// The automatic constant of the distance, c = 0.00054 sqrt(T_p D_a).
pub fn huber_c(horizon: usize, action_dim: usize) -> f64 {
    0.00054 * ((horizon * action_dim) as f64).sqrt()
}

/// Distance variants (`docs/spec/policy.md` "distance").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Distance {
    /// The reference code's per-element sqrt(e^4 + c^2) - c.
    #[default]
    ElementwiseSquaredHuber,
    /// The paper's vector pseudo-Huber sqrt(||e||^2 + c^2) - c per sample.
    PseudoHuber,
    /// Plain squared error.
    L2,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mesh_matches_the_reference_values() {
        let edm = Edm::default();
        let expected = [
            (0, 80.0),
            (1, 75.2069),
            (2, 70.6620),
            (26, 13.0179),
            (27, 12.0148),
            (40, 3.8589),
            (53, 0.99397),
            (54, 0.88502),
            (77, 0.029570),
            (78, 0.024390),
            (79, 0.02),
            (80, 0.02),
        ];
        for (i, s) in expected {
            let got = edm.sigma(i);
            // docs/spec/policy.md gives 4-5 significant digits (sigma_77 = 0.0295746 is written 0.029570).
            assert!(
                (got - s).abs() / s < 2e-4,
                "sigma_{i} = {got}, expected {s}"
            );
        }
        let mesh = edm.mesh();
        assert_eq!(mesh.len(), 80);
        assert!(mesh.windows(2).all(|w| w[0] > w[1]));
    }

    #[test]
    fn boundary_scalings_make_d_the_identity_at_sigma_min() {
        let edm = Edm::default();
        let s = edm.scalings(edm.sigma_min);
        assert_eq!(s.c_skip, 1.0);
        assert_eq!(s.c_out, 0.0);
        // closed forms at sigma = 1
        let s = edm.scalings(1.0);
        let norm = (1.0f64 + 0.25).sqrt();
        assert!((s.c_in - 1.0 / norm).abs() < 1e-15);
        assert!((s.c_skip - 0.25 / (0.98f64.powi(2) + 0.25)).abs() < 1e-15);
        assert!((s.c_out - 0.98 * 0.5 / norm).abs() < 1e-15);
        assert_eq!(s.c_noise, 0.0);
    }

    #[test]
    fn c_noise_range_and_loss_weights() {
        assert!((c_noise(0.02) - (-978.0)).abs() < 0.1);
        assert!((c_noise(80.0) - 1095.5).abs() < 0.1);
        let edm = Edm::default();
        assert!((edm.loss_weight(0.02) - 2504.0).abs() < 1e-9);
        assert!((edm.loss_weight(0.5) - 8.0).abs() < 1e-12);
        assert!((edm.loss_weight(1.0) - 5.0).abs() < 1e-12);
        assert!((edm.loss_weight(80.0) - 4.0).abs() < 1e-3);
    }

    #[test]
    fn distance_constant() {
        assert!((huber_c(16, 10) - 0.0068305197).abs() < 1e-9);
    }

    #[test]
    fn dsm_karras_positions_cover_the_noisy_seventy_percent() {
        let edm = Edm::default();
        assert!((edm.karras_position(0.7) - 0.7588).abs() < 1e-4);
        assert_eq!(edm.karras_position(0.0), 80.0);
    }
}
