//! Warm-starting the consistency student from the teacher (`docs/spec/policy.md` 2.4): every tensor copied, and each
//! FiLM Linear weight widened with zero columns for the s-embedding, so the student starts as one DDIM/Euler
//! step of the teacher.

use std::collections::HashMap;

use candle_core::{Result, Tensor};

/// The student's tensors from the teacher's: `cond_encoder.1.weight` (out x (dsed + obs)) becomes
/// out x (dsed + dsed + obs) with the new columns, right after the first `dsed`, all zero.
pub fn student_from_teacher(
    teacher: &HashMap<String, Tensor>,
    step_embed_dim: usize,
) -> Result<HashMap<String, Tensor>> {
    teacher
        .iter()
        .map(|(name, t)| {
            let value = if name.ends_with("cond_encoder.1.weight") {
                let (out, cols) = t.dims2()?;
                if cols < step_embed_dim {
                    candle_core::bail!(
                        "{name}: {cols} input columns, fewer than the step embedding"
                    );
                }
                let zeros = Tensor::zeros((out, step_embed_dim), t.dtype(), t.device())?;
                let time = t.narrow(1, 0, step_embed_dim)?;
                let obs = t.narrow(1, step_embed_dim, cols - step_embed_dim)?;
                Tensor::cat(&[&time, &zeros, &obs], 1)?
            } else {
                t.copy()?
            };
            Ok((name.clone(), value))
        })
        .collect()
}
