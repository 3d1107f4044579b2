//! `meta/stats.json`: per-feature min, max, mean, std and count (LeRobot's layout), merged one episode at a
//! time so appending never rereads earlier episodes. Images get per-channel statistics of values in 0..1,
//! shaped [3, 1, 1] as LeRobot writes them.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Running sums of one feature, per component.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Running {
    pub count: u64,
    pub sum: Vec<f64>,
    pub sum_sq: Vec<f64>,
    pub min: Vec<f64>,
    pub max: Vec<f64>,
}

impl Running {
    pub fn push(&mut self, values: &[f64]) {
        if self.sum.is_empty() {
            self.sum = vec![0.0; values.len()];
            self.sum_sq = vec![0.0; values.len()];
            self.min = vec![f64::INFINITY; values.len()];
            self.max = vec![f64::NEG_INFINITY; values.len()];
        }
        for (i, &v) in values.iter().enumerate() {
            self.sum[i] += v;
            self.sum_sq[i] += v * v;
            self.min[i] = self.min[i].min(v);
            self.max[i] = self.max[i].max(v);
        }
        self.count += 1;
    }

    pub fn merge(&mut self, other: &Running) {
        if other.count == 0 {
            return;
        }
        if self.count == 0 {
            *self = other.clone();
            return;
        }
        for i in 0..self.sum.len() {
            self.sum[i] += other.sum[i];
            self.sum_sq[i] += other.sum_sq[i];
            self.min[i] = self.min[i].min(other.min[i]);
            self.max[i] = self.max[i].max(other.max[i]);
        }
        self.count += other.count;
    }

    pub fn mean(&self) -> Vec<f64> {
        self.sum
            .iter()
            .map(|s| s / self.count.max(1) as f64)
            .collect()
    }

    pub fn std(&self) -> Vec<f64> {
        let n = self.count.max(1) as f64;
        self.sum
            .iter()
            .zip(&self.sum_sq)
            .map(|(s, q)| (q / n - (s / n).powi(2)).max(0.0).sqrt())
            .collect()
    }
}

/// One feature's entry in stats.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureStats {
    pub min: serde_json::Value,
    pub max: serde_json::Value,
    pub mean: serde_json::Value,
    pub std: serde_json::Value,
    pub count: Vec<u64>,
}

/// A statistic's values in order, however nested (images' are shaped [3, 1, 1]); a non-number is NaN.
pub fn flat_values(v: &serde_json::Value) -> Vec<f64> {
    fn walk(v: &serde_json::Value, out: &mut Vec<f64>) {
        match v {
            serde_json::Value::Array(a) => a.iter().for_each(|x| walk(x, out)),
            other => out.push(other.as_f64().unwrap_or(f64::NAN)),
        }
    }
    let mut out = Vec::new();
    walk(v, &mut out);
    out
}

/// Running statistics of every feature.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Stats {
    pub features: BTreeMap<String, (Running, bool)>,
}

impl Stats {
    /// Adds one sample of `feature`; `image` marks per-channel image statistics.
    pub fn push(&mut self, feature: &str, values: &[f64], image: bool) {
        self.features
            .entry(feature.to_string())
            .or_insert_with(|| (Running::default(), image))
            .0
            .push(values);
    }

    /// Adds one image's per-channel sums (an image is many samples of three channels).
    pub fn push_image(&mut self, feature: &str, rgb: &[u8]) {
        let mut r = Running::default();
        for p in rgb.chunks_exact(3) {
            r.push(&[
                p[0] as f64 / 255.0,
                p[1] as f64 / 255.0,
                p[2] as f64 / 255.0,
            ]);
        }
        self.features
            .entry(feature.to_string())
            .or_insert_with(|| (Running::default(), true))
            .0
            .merge(&r);
    }

    /// How many frames these statistics cover (the samples of the `index` feature), if any.
    pub fn frames(&self) -> Option<u64> {
        self.features.get("index").map(|(r, _)| r.count)
    }

    pub fn merge(&mut self, other: &Stats) {
        for (name, (running, image)) in &other.features {
            self.features
                .entry(name.clone())
                .or_insert_with(|| (Running::default(), *image))
                .0
                .merge(running);
        }
    }

    pub fn to_json(&self) -> BTreeMap<String, FeatureStats> {
        let shape = |v: Vec<f64>, image: bool| {
            if image {
                serde_json::json!(v.iter().map(|c| vec![vec![*c]]).collect::<Vec<_>>())
            } else {
                serde_json::json!(v)
            }
        };
        self.features
            .iter()
            .map(|(name, (r, image))| {
                (
                    name.clone(),
                    FeatureStats {
                        min: shape(r.min.clone(), *image),
                        max: shape(r.max.clone(), *image),
                        mean: shape(r.mean(), *image),
                        std: shape(r.std(), *image),
                        count: vec![r.count],
                    },
                )
            })
            .collect()
    }

    /// Rebuilds the running sums from a stats.json (so the next episode merges into them).
    pub fn from_json(json: &BTreeMap<String, FeatureStats>) -> Self {
        let features = json
            .iter()
            .map(|(name, s)| {
                let image = matches!(&s.mean, serde_json::Value::Array(a) if a.first().is_some_and(|x| x.is_array()));
                let count = s.count.first().copied().unwrap_or(0);
                let n = count as f64;
                let (mean, std) = (flat_values(&s.mean), flat_values(&s.std));
                let running = Running {
                    count,
                    sum: mean.iter().map(|m| m * n).collect(),
                    sum_sq: mean.iter().zip(&std).map(|(m, s)| (s * s + m * m) * n).collect(),
                    min: flat_values(&s.min),
                    max: flat_values(&s.max),
                };
                (name.clone(), (running, image))
            })
            .collect();
        Self { features }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merging_matches_pushing_everything_at_once() {
        let (mut a, mut b, mut all) = (Running::default(), Running::default(), Running::default());
        for (i, v) in [1.0, 2.0, 4.0, 8.0, -3.0].iter().enumerate() {
            if i < 2 {
                a.push(&[*v])
            } else {
                b.push(&[*v])
            }
            all.push(&[*v]);
        }
        a.merge(&b);
        assert_eq!(a.count, all.count);
        assert!((a.mean()[0] - all.mean()[0]).abs() < 1e-12);
        assert!((a.std()[0] - all.std()[0]).abs() < 1e-12);
        assert_eq!((a.min[0], a.max[0]), (-3.0, 8.0));
    }

    #[test]
    fn stats_survive_a_json_round_trip() {
        let mut s = Stats::default();
        s.push("observation.state", &[1.0, 2.0], false);
        s.push("observation.state", &[3.0, -2.0], false);
        s.push_image("observation.images.base", &[255, 0, 0, 0, 255, 0]);
        let back = Stats::from_json(&s.to_json());
        let (a, b) = (
            &s.features["observation.state"].0,
            &back.features["observation.state"].0,
        );
        assert_eq!(a.count, b.count);
        for i in 0..2 {
            assert!((a.mean()[i] - b.mean()[i]).abs() < 1e-12);
            assert!((a.std()[i] - b.std()[i]).abs() < 1e-9);
        }
        assert!(
            back.features["observation.images.base"].1,
            "image flag kept"
        );
    }
}
