//! What the hand-written CPU kernels share: when the inference kernels (`im2col.rs`, `norm.rs`) may run
//! instead of candle's own operations, and how kernels read a tensor's elements, from a tensor or, inside a
//! custom op (`channel.rs`, the in-place AdamW), from its storage.

use candle_core::{CpuStorage, DType, Device, Layout, Result, Storage, Tensor};

/// Whether every tensor lives on the CPU in f32 and none carries a gradient: then no backward pass needs
/// candle's graph, and a hand-written kernel may compute the result.
pub fn inference(tensors: &[&Tensor]) -> bool {
    tensors
        .iter()
        .all(|t| matches!(t.device(), Device::Cpu) && t.dtype() == DType::F32 && !t.track_op())
}

/// Runs `f` on a CPU f32 tensor's elements in row-major order (copied first only if not contiguous).
pub fn with_slice<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("expected a CPU tensor, got one on {:?}", t.device());
    };
    let data = &cpu.as_slice::<f32>()?[layout.start_offset()..][..t.elem_count()];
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
