//! Devices and precisions by name, as the CLIs take them.

use anyhow::{bail, Context, Result};
use candle_core::{DType, Device};

/// `cpu` or `cuda:N` (`cuda` = `cuda:0`); CUDA needs the crate's `cuda` feature.
pub fn parse(name: &str) -> Result<Device> {
    match name {
        "cpu" => Ok(Device::Cpu),
        "cuda" => parse("cuda:0"),
        other => match other.strip_prefix("cuda:") {
            Some(n) => {
                let ordinal: usize = n.parse().with_context(|| format!("bad device `{other}`"))?;
                Device::new_cuda(ordinal).with_context(|| {
                    format!(
                        "device `{other}` (built with the `cuda` feature? `cargo build -F cuda`)"
                    )
                })
            }
            None => bail!("unknown device `{other}`: cpu or cuda:N"),
        },
    }
}

/// `f32`, `bf16` or `f16`.
pub fn parse_dtype(name: &str) -> Result<DType> {
    match name {
        "f32" => Ok(DType::F32),
        "bf16" => Ok(DType::BF16),
        "f16" => Ok(DType::F16),
        other => bail!("unknown dtype `{other}`: f32, bf16 or f16"),
    }
}

/// A dtype as `--dtype` spells it (`parse_dtype`'s inverse): `f32`, `bf16`, `f16`.
pub fn dtype_name(dtype: DType) -> String {
    format!("{dtype:?}").to_lowercase()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names() {
        assert!(parse("cpu").unwrap().is_cpu());
        assert!(parse("gpu").is_err());
        assert!(parse("cuda:x").is_err());
        assert_eq!(parse_dtype("bf16").unwrap(), DType::BF16);
        assert!(parse_dtype("f64").is_err());
        for dtype in [DType::F32, DType::BF16, DType::F16] {
            assert_eq!(parse_dtype(&dtype_name(dtype)).unwrap(), dtype);
        }
    }
}
