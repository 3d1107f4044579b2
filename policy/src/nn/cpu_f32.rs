//! What the inference kernels on tensors (`im2col.rs`, `norm.rs`) share: when they may run instead of
//! candle's own operations, and how they read a tensor's elements.

use candle_core::{DType, Device, Result, Storage, Tensor};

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
