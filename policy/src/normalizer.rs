//! Linear normalisation of states and actions (`docs/spec/policy.md` 6.3): min-max to [-1, 1] per dimension for
//! positions, base pose and gripper; identity for rotations (6-D) and quaternions. y = x scale + offset.

use candle_core::{Result, Tensor};
use serde::{Deserialize, Serialize};

/// How one dimension is normalised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormMode {
    MinMax,
    Identity,
}

impl NormMode {
    /// The project's rule by dimension name (`bus::layout`): rotations and quaternions pass through.
    pub fn for_name(name: &str) -> Self {
        if name.contains("quat") || name.contains("rot") {
            NormMode::Identity
        } else {
            NormMode::MinMax
        }
    }
}

/// Per-dimension affine map, fitted on a dataset and stored with the checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    pub names: Vec<String>,
    pub scale: Vec<f64>,
    pub offset: Vec<f64>,
    /// The fitted data's range, kept for inspection (`replay stats`, the README table).
    pub min: Vec<f64>,
    pub max: Vec<f64>,
}

/// Ranges below this are treated as constant: scale 1, offset -min (maps to 0).
const RANGE_EPS: f64 = 1e-7;

#[derive(Debug, thiserror::Error)]
pub enum NormalizerError {
    #[error("no rows to fit a normaliser on")]
    Empty,
    #[error("row {row} has {got} values, expected {expected}")]
    Width {
        row: usize,
        got: usize,
        expected: usize,
    },
    #[error("row {row}, `{name}` is {value}: not finite")]
    NotFinite {
        row: usize,
        name: String,
        value: f64,
    },
}

impl Normalizer {
    /// Fits to `rows` (each one vector of `names.len()` values).
    pub fn fit(names: &[&str], rows: &[Vec<f64>]) -> std::result::Result<Self, NormalizerError> {
        if rows.is_empty() {
            return Err(NormalizerError::Empty);
        }
        let d = names.len();
        let mut min = vec![f64::INFINITY; d];
        let mut max = vec![f64::NEG_INFINITY; d];
        for (r, row) in rows.iter().enumerate() {
            if row.len() != d {
                return Err(NormalizerError::Width {
                    row: r,
                    got: row.len(),
                    expected: d,
                });
            }
            for (i, &v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Err(NormalizerError::NotFinite {
                        row: r,
                        name: names[i].to_string(),
                        value: v,
                    });
                }
                min[i] = min[i].min(v);
                max[i] = max[i].max(v);
            }
        }
        let (mut scale, mut offset) = (vec![1.0; d], vec![0.0; d]);
        for i in 0..d {
            if NormMode::for_name(names[i]) == NormMode::Identity {
                continue;
            }
            let range = max[i] - min[i];
            if range < RANGE_EPS {
                offset[i] = -min[i];
            } else {
                scale[i] = 2.0 / range;
                offset[i] = -1.0 - scale[i] * min[i];
            }
        }
        Ok(Self {
            names: names.iter().map(|s| s.to_string()).collect(),
            scale,
            offset,
            min,
            max,
        })
    }

    pub fn dim(&self) -> usize {
        self.names.len()
    }

    fn vectors(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let d = self.dim();
        let to = |v: &[f64]| {
            Tensor::from_vec(
                v.iter().map(|&x| x as f32).collect::<Vec<_>>(),
                d,
                x.device(),
            )?
            .to_dtype(x.dtype())
        };
        Ok((to(&self.scale)?, to(&self.offset)?))
    }

    /// x (..., D) -> normalised.
    pub fn normalize(&self, x: &Tensor) -> Result<Tensor> {
        let (scale, offset) = self.vectors(x)?;
        x.broadcast_mul(&scale)?.broadcast_add(&offset)
    }

    /// normalised (..., D) -> x.
    pub fn unnormalize(&self, y: &Tensor) -> Result<Tensor> {
        let (scale, offset) = self.vectors(y)?;
        y.broadcast_sub(&offset)?.broadcast_div(&scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn min_max_maps_to_unit_range_and_rotations_pass_through() {
        let names = ["base_x", "arm_rot_r11", "gripper"];
        let rows = vec![
            vec![-2.0, 0.3, 0.0],
            vec![4.0, -0.9, 1.0],
            vec![1.0, 0.1, 0.5],
        ];
        let n = Normalizer::fit(&names, &rows).unwrap();
        let x = Tensor::new(&[[-2.0f32, 0.3, 0.0], [4.0, -0.9, 1.0]], &Device::Cpu).unwrap();
        let y: Vec<Vec<f32>> = n.normalize(&x).unwrap().to_vec2().unwrap();
        assert_eq!(y, vec![vec![-1.0, 0.3, -1.0], vec![1.0, -0.9, 1.0]]);
        let back: Vec<Vec<f32>> = n
            .unnormalize(&n.normalize(&x).unwrap())
            .unwrap()
            .to_vec2()
            .unwrap();
        for (a, b) in back
            .iter()
            .flatten()
            .zip([-2.0f32, 0.3, 0.0, 4.0, -0.9, 1.0])
        {
            assert!((a - b).abs() < 1e-6);
        }
    }

    #[test]
    fn constant_dimensions_map_to_zero() {
        let n = Normalizer::fit(&["base_theta"], &[vec![0.7], vec![0.7]]).unwrap();
        assert_eq!((n.scale[0], n.offset[0]), (1.0, -0.7));
    }

    #[test]
    fn bad_rows_are_errors() {
        assert!(matches!(
            Normalizer::fit(&["a"], &[]),
            Err(NormalizerError::Empty)
        ));
        assert!(matches!(
            Normalizer::fit(&["a"], &[vec![1.0, 2.0]]),
            Err(NormalizerError::Width { .. })
        ));
        let err = Normalizer::fit(&["base_x"], &[vec![f64::NAN]]).unwrap_err();
        assert!(err.to_string().contains("base_x"));
    }
}
