//! The DDPM / DDIM baselines' schedule (`docs/spec/policy.md` section 7): squaredcos_cap_v2 betas over 100 training
//! steps, epsilon prediction, and diffusers' DDIM timestep spacing.

/// The discrete diffusion schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct DdpmSchedule {
    pub betas: Vec<f64>,
    pub alphas: Vec<f64>,
    pub alphas_cumprod: Vec<f64>,
}

impl DdpmSchedule {
    /// squaredcos_cap_v2 ("Glide cosine") with `n` training steps.
    pub fn squaredcos_cap_v2(n: usize) -> Self {
        let alpha_bar = |t: f64| {
            ((t + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        let betas: Vec<f64> = (0..n)
            .map(|k| {
                let (t1, t2) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
                (1.0 - alpha_bar(t2) / alpha_bar(t1)).min(0.999)
            })
            .collect();
        let alphas: Vec<f64> = betas.iter().map(|b| 1.0 - b).collect();
        let mut alphas_cumprod = Vec::with_capacity(n);
        let mut acc = 1.0;
        for a in &alphas {
            acc *= a;
            alphas_cumprod.push(acc);
        }
        Self {
            betas,
            alphas,
            alphas_cumprod,
        }
    }

    pub fn train_steps(&self) -> usize {
        self.betas.len()
    }

    /// Posterior variance of the DDPM step at `k` ("fixed_small"), floored at 1e-20.
    pub fn posterior_variance(&self, k: usize) -> f64 {
        let prev = if k == 0 {
            1.0
        } else {
            self.alphas_cumprod[k - 1]
        };
        (self.betas[k] * (1.0 - prev) / (1.0 - self.alphas_cumprod[k])).max(1e-20)
    }

    /// diffusers' DDIM `set_timesteps` (steps_offset 0): stride r = train_steps / n, k_j = j r for j = n-1..0.
    pub fn ddim_timesteps(&self, n: usize) -> Vec<usize> {
        let r = self.train_steps() / n;
        (0..n).rev().map(|j| j * r).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ddim_timesteps_for_8_and_15_steps() {
        let s = DdpmSchedule::squaredcos_cap_v2(100);
        assert_eq!(s.ddim_timesteps(8), vec![84, 72, 60, 48, 36, 24, 12, 0]);
        let t15 = s.ddim_timesteps(15);
        assert_eq!(t15.len(), 15);
        assert_eq!(t15[0], 84);
        assert_eq!(t15[1], 78);
        assert_eq!(*t15.last().unwrap(), 0);
        assert!(t15.windows(2).all(|w| w[0] - w[1] == 6));
    }

    #[test]
    fn squaredcos_betas_match_the_closed_form() {
        let s = DdpmSchedule::squaredcos_cap_v2(100);
        let ab = |t: f64| {
            ((t + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        assert!((s.betas[0] - (1.0 - ab(0.01) / ab(0.0))).abs() < 1e-15);
        assert_eq!(s.betas[99], 0.999, "the cap bites at the last step");
        assert!(s.betas.windows(2).all(|w| w[1] >= w[0]));
        // alphas_cumprod equals the cosine alpha-bar ratio until the cap
        assert!((s.alphas_cumprod[49] - ab(0.5) / ab(0.0)).abs() < 1e-12);
        assert!(s.alphas_cumprod[99] < 1e-4);
        assert!(s.posterior_variance(0) >= 1e-20);
    }
}
