//! What the hand-written CPU kernels share: when the inference kernels (`im2col.rs`, `norm.rs`, `linear.rs`)
//! may run instead of candle's own operations, and how kernels read a tensor's elements, from a tensor or,
//! inside a custom op (`channel.rs`, the in-place AdamW), from its storage. Activations are always f32;
//! weights may be stored narrower (`store::frozen_builder`).

use candle_core::{CpuStorage, DType, Device, Layout, Result, Storage, Tensor, WithDType};

/// Whether every tensor lives on the CPU in f32 and none carries a gradient: then no backward pass needs
/// candle's graph, and a hand-written kernel may compute the result.
pub fn inference(tensors: &[&Tensor]) -> bool {
    tensors
        .iter()
        .all(|t| matches!(t.device(), Device::Cpu) && t.dtype() == DType::F32 && !t.track_op())
}

/// Whether an f32 activation `x` may meet `weight` (f32, f16 or bf16) in a hand-written kernel: both on the
/// CPU, neither carrying a gradient.
pub fn inference_with_weight(x: &Tensor, weight: &Tensor) -> bool {
    inference(&[x])
        && matches!(weight.device(), Device::Cpu)
        && matches!(weight.dtype(), DType::F32 | DType::F16 | DType::BF16)
        && !weight.track_op()
}

/// A weight in the activations' dtype, for candle's own operations (a copy only where the weight is stored
/// narrower).
pub fn widened(weight: &Tensor, like: &Tensor) -> Result<Tensor> {
    weight.to_dtype(like.dtype())
}

/// Runs `f` on a CPU tensor's elements (of type `T`, which must be its dtype) in row-major order (copied first
/// only if not contiguous).
pub fn with_slice<T: WithDType, R>(t: &Tensor, f: impl FnOnce(&[T]) -> R) -> Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("expected a CPU tensor, got one on {:?}", t.device());
    };
    let data = &cpu.as_slice::<T>()?[layout.start_offset()..][..t.elem_count()];
    Ok(f(data))
}

/// A custom op's f32 operand as a slice; `op` names the op in the error for anything else.
pub fn storage_slice<'a>(s: &'a CpuStorage, l: &Layout, op: &str) -> Result<&'a [f32]> {
    match (s, l.contiguous_offsets()) {
        (CpuStorage::F32(v), Some((a, b))) => Ok(&v[a..b]),
        _ => candle_core::bail!("{op}: needs contiguous f32 tensors"),
    }
}

/// The mutable form of `storage_slice`, for in-place ops.
pub fn storage_slice_mut<'a>(s: &'a mut CpuStorage, l: &Layout, op: &str) -> Result<&'a mut [f32]> {
    match (s, l.contiguous_offsets()) {
        (CpuStorage::F32(v), Some((a, b))) => Ok(&mut v[a..b]),
        _ => candle_core::bail!("{op}: needs contiguous f32 tensors"),
    }
}
