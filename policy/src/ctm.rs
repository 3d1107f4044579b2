//! CTM-local index sampling (`docs/spec/policy.md` 3.1): t on the mesh, s uniformly between t and the end, u one mesh
//! step after t unless the draw lands on t itself (about 15 % of samples).

use rand::rngs::StdRng;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::schedule::karras::Edm;

/// Mesh indices of one training sample (0 = noisiest).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CtmIndices {
    pub t: usize,
    pub u: usize,
    pub s: usize,
}

/// Which consistency objective (`docs/spec/policy.md` "consistency objective").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// u one mesh step after t (the default).
    #[default]
    CtmLocal,
    /// Consistency distillation: s = sigma_min, u one step after t.
    ConsistencyDistillation,
}

impl CtmIndices {
    pub fn draw(rng: &mut StdRng, bins: usize, objective: Objective) -> Self {
        let t = rng.random_range(0..bins);
        let s = match objective {
            Objective::CtmLocal => rng.random_range(t..=bins),
            Objective::ConsistencyDistillation => bins,
        };
        let u = rng.random_range(t..=s).min(t + 1);
        Self { t, u, s }
    }

    pub fn sigmas(&self, edm: &Edm) -> (f64, f64, f64) {
        (edm.sigma(self.t), edm.sigma(self.u), edm.sigma(self.s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn u_equals_t_about_fifteen_percent_of_the_time() {
        let mut rng = crate::rng::seeded(7);
        let n = 200_000;
        let mut same = 0;
        for _ in 0..n {
            let i = CtmIndices::draw(&mut rng, 80, Objective::CtmLocal);
            assert!(i.t <= i.u && i.u <= i.s && i.s <= 80 && i.t < 80);
            assert!(i.u <= i.t + 1);
            same += (i.u == i.t) as usize;
        }
        let frac = same as f64 / n as f64;
        assert!((frac - 0.153).abs() < 0.005, "u = t in {frac}");
    }

    #[test]
    fn sigmas_are_ordered() {
        let edm = Edm::default();
        let mut rng = crate::rng::seeded(1);
        for _ in 0..1000 {
            let (t, u, s) = CtmIndices::draw(&mut rng, 80, Objective::CtmLocal).sigmas(&edm);
            assert!(s <= u && u <= t);
        }
    }
}
