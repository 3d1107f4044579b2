//! The inference kernels on the networks' shapes (candle's gemm against `nn::skinny`), and the process's
//! peak memory.

use super::*;

/// One product shape timed through candle's matmul (gemm) and through `nn::skinny`.
#[derive(Debug, Clone, Serialize)]
pub struct KernelTiming {
    pub rows: usize,
    pub depth: usize,
    pub columns: usize,
    pub gemm: Timing,
    pub skinny: Timing,
    /// The same product with the weight stored in bf16, then f16 (widened in the kernel).
    pub skinny_half: Vec<(String, Timing)>,
}

/// The batch-1 shapes of the `paper` networks: the UNet's deepest and middle levels (kernel 5 at 4 and 8
/// time steps, 1024 and 512 channels), its first level (16 steps), ResNet-18's layer4 and layer3 (9 and 25
/// positions), and a FiLM linear layer (one column).
pub(super) fn bench_kernels(runs: usize, bar: &ProgressBar) -> Result<Vec<KernelTiming>> {
    let dev = Device::Cpu;
    let mut r = rng::seeded(7);
    let shapes = [
        (1024, 5120, 4),
        (512, 2560, 8),
        (256, 1280, 16),
        (512, 4608, 9),
        (256, 2304, 25),
        (2048, 534, 1),
    ];
    shapes
        .iter()
        .map(|&(rows, depth, columns)| {
            let w = rng::randn(&mut r, (rows, depth), &dev)?;
            let x = rng::randn(&mut r, (depth, columns), &dev)?;
            let gemm = time_runs(runs, bar, || {
                w.matmul(&x)?;
                Ok(())
            })?;
            let (wv, xt) = (
                w.flatten_all()?.to_vec1::<f32>()?,
                x.t()?.flatten_all()?.to_vec1::<f32>()?,
            );
            let mut y = vec![0f32; rows * columns];
            let skinny = time_runs(runs, bar, || {
                crate::nn::skinny::matmul_wide(&wv, rows, depth, &xt, columns, &mut y);
                Ok(())
            })?;
            let mut skinny_half = Vec::new();
            for dtype in [DType::BF16, DType::F16] {
                let narrow = w.to_dtype(dtype)?;
                let timing = time_runs(runs, bar, || {
                    crate::nn::skinny::matmul_tensor(&narrow, &xt, columns)?;
                    Ok(())
                })?;
                skinny_half.push((crate::device::dtype_name(dtype), timing));
            }
            Ok(KernelTiming {
                rows,
                depth,
                columns,
                gemm,
                skinny,
                skinny_half,
            })
        })
        .collect()
}

/// Peak resident memory of this process (Linux `VmHWM`), in MiB.
pub fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}
