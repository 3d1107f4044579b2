//! `y = W x` for a wide weight matrix and a handful of columns: the batch-1 shape of the UNet's convolutions
//! (a 1024 x 5120 weight against 4 time steps), of its FiLM layers (one column) and of ResNet-18's last
//! stages (9 to 25 positions).
//!
//! There the whole cost is reading W once from memory (268 MB per evaluation of the `paper` UNet in f32), and
//! `gemm` reaches only 5-10 GB/s on these shapes because it repacks W and fills 6-column tiles with 4
//! columns. This kernel streams each row of W once, against every column held in cache, and splits the rows
//! between threads: about the memory bandwidth. W may be stored in f16 or bf16 (`WeightElem`): each 8 weights
//! are widened to f32 in registers and everything is accumulated in f32, so half the bytes are read for a
//! result within the weights' own rounding. AVX2 + FMA + F16C where the CPU has them (checked at run time),
//! otherwise plain loops that the compiler vectorises as it can.

use candle_core::{DType, Result, Tensor};
use half::{bf16, f16};
use rayon::prelude::*;

use super::cpu_f32;

/// Columns up to which the kernel beats `gemm` here for f32 weights (`policy bench` prints both for the
/// networks' shapes).
pub const MAX_COLUMNS: usize = 16;

/// Columns up to which half-width weights go through this kernel: past `MAX_COLUMNS` it is slower than
/// `gemm` on f32, but widening the whole weight for `gemm` first costs more still.
pub const MAX_COLUMNS_HALF: usize = 32;

/// Rows of W per parallel task: large enough that a task outweighs its scheduling.
const ROWS_PER_TASK: usize = 16;

/// How one stored weight becomes an f32: exactly for f32, by the IEEE conversion for f16, and by appending 16
/// zero bits for bf16 (which is the top half of an f32).
pub trait WeightElem: Copy + Send + Sync + 'static {
    fn widen(self) -> f32;

    /// Eight consecutive weights from `p`, widened.
    ///
    /// # Safety
    /// `p` must point at 8 readable elements, and the CPU must have AVX2 and F16C.
    #[cfg(target_arch = "x86_64")]
    unsafe fn load8(p: *const Self) -> std::arch::x86_64::__m256;
}

impl WeightElem for f32 {
    fn widen(self) -> f32 {
        self
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn load8(p: *const Self) -> std::arch::x86_64::__m256 {
        std::arch::x86_64::_mm256_loadu_ps(p)
    }
}

impl WeightElem for f16 {
    fn widen(self) -> f32 {
        self.to_f32()
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn load8(p: *const Self) -> std::arch::x86_64::__m256 {
        use std::arch::x86_64::*;
        _mm256_cvtph_ps(_mm_loadu_si128(p.cast()))
    }
}

impl WeightElem for bf16 {
    fn widen(self) -> f32 {
        self.to_f32()
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn load8(p: *const Self) -> std::arch::x86_64::__m256 {
        use std::arch::x86_64::*;
        let wide = _mm256_cvtepu16_epi32(_mm_loadu_si128(p.cast()));
        _mm256_castsi256_ps(_mm256_slli_epi32(wide, 16))
    }
}

/// Whether a weight of `dtype` times `n` columns should go through this kernel.
pub fn suits(dtype: DType, n: usize) -> bool {
    match dtype {
        DType::F32 => n <= MAX_COLUMNS,
        DType::F16 | DType::BF16 => n <= MAX_COLUMNS_HALF,
        _ => false,
    }
}

/// `y` (m x n) for a CPU weight tensor whose first dimension is m (f32, f16 or bf16; the rest flattened into
/// k) against `xt` (n x k, one column per row).
pub fn matmul_tensor(weight: &Tensor, xt: &[f32], n: usize) -> Result<Vec<f32>> {
    let m = weight.dim(0)?;
    let k = weight.elem_count() / m.max(1);
    if xt.len() != n * k {
        candle_core::bail!(
            "skinny: {n} columns of depth {k} need {} values, got {}",
            n * k,
            xt.len()
        );
    }
    let mut y = vec![0f32; m * n];
    match weight.dtype() {
        DType::F32 => {
            cpu_f32::with_slice::<f32, _>(weight, |w| matmul_wide(w, m, k, xt, n, &mut y))?
        }
        DType::F16 => {
            cpu_f32::with_slice::<f16, _>(weight, |w| matmul_wide(w, m, k, xt, n, &mut y))?
        }
        DType::BF16 => {
            cpu_f32::with_slice::<bf16, _>(weight, |w| matmul_wide(w, m, k, xt, n, &mut y))?
        }
        other => candle_core::bail!("skinny: weights in {other:?} are not supported"),
    }
    Ok(y)
}

/// `rows W^T` as a tensor (n x m): the layers whose input rows are the kernel's columns (a linear layer's
/// batch, a transposed convolution's positions), `rows` an f32 CPU tensor (n x k) and `weight` (m x k).
pub fn rows_times_transposed(rows: &Tensor, weight: &Tensor) -> Result<Tensor> {
    let n = rows.dim(0)?;
    let y = cpu_f32::with_slice(rows, |xt: &[f32]| matmul_tensor(weight, xt, n))??;
    // The kernel gives (m, n).
    Tensor::from_vec(y, (weight.dim(0)?, n), rows.device())?.t()
}

/// y (m x n, row-major) = W (m x k, row-major) times X, where X is given transposed: `xt` (n x k, row-major,
/// one column of X per row). Panics if a slice is shorter than its shape says (a programming error, not input).
pub fn matmul_wide<W: WeightElem>(
    w: &[W],
    m: usize,
    k: usize,
    xt: &[f32],
    n: usize,
    y: &mut [f32],
) {
    matmul_wide_on(best_path(), w, m, k, xt, n, y)
}

/// The instruction sets a kernel may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Path {
    Portable,
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

/// The fastest path this CPU runs.
pub fn best_path() -> Path {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
            && std::arch::is_x86_feature_detected!("f16c")
        {
            return Path::Avx2;
        }
    }
    Path::Portable
}

/// `matmul_wide` on a given path (tests run every path this CPU has). Panics if `path` is not one the CPU runs.
pub fn matmul_wide_on<W: WeightElem>(
    path: Path,
    w: &[W],
    m: usize,
    k: usize,
    xt: &[f32],
    n: usize,
    y: &mut [f32],
) {
    assert!(w.len() >= m * k && xt.len() >= n * k && y.len() >= m * n);
    if m == 0 || n == 0 {
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if path == Path::Avx2 {
        assert_eq!(best_path(), Path::Avx2, "this CPU lacks AVX2, FMA or F16C");
    }
    let w = &w[..m * k];
    y[..m * n]
        .par_chunks_mut(ROWS_PER_TASK * n)
        .zip(w.par_chunks(ROWS_PER_TASK * k))
        .for_each(|(y_rows, w_rows)| match path {
            Path::Portable => rows_portable(w_rows, k, &xt[..n * k], n, y_rows),
            // SAFETY: the CPU has AVX2, FMA and F16C (asserted above); `rows_avx2` reads only inside the
            // slices it is given.
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => unsafe { rows_avx2(w_rows, k, &xt[..n * k], n, y_rows) },
        });
}

fn rows_portable<W: WeightElem>(w: &[W], k: usize, xt: &[f32], n: usize, y: &mut [f32]) {
    for (w_row, y_row) in w.chunks_exact(k).zip(y.chunks_exact_mut(n)) {
        for (x_col, out) in xt.chunks_exact(k).zip(y_row.iter_mut()) {
            *out = dot(w_row, x_col);
        }
    }
}

/// A dot product in 8 independent partial sums (so the loop vectorises without reassociating floats).
fn dot<W: WeightElem>(a: &[W], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (a8, b8) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = a8
        .remainder()
        .iter()
        .zip(b8.remainder())
        .map(|(x, y)| x.widen() * y)
        .sum();
    for (x, y) in a8.zip(b8) {
        for l in 0..8 {
            acc[l] += x[l].widen() * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Two rows of W against up to four columns at a time: 8 accumulators, each W load used four times and
/// each X load twice.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,f16c")]
unsafe fn rows_avx2<W: WeightElem>(w: &[W], k: usize, xt: &[f32], n: usize, y: &mut [f32]) {
    use std::arch::x86_64::*;

    let z = || _mm256_setzero_ps();
    let m = w.len() / k;
    let k8 = k / 8 * 8;
    let mut o = 0;
    while o < m {
        let two = o + 1 < m;
        let w0 = w.as_ptr().add(o * k);
        let w1 = if two { w.as_ptr().add((o + 1) * k) } else { w0 };
        let mut j0 = 0;
        while j0 < n {
            let nj = (n - j0).min(4);
            // Both rows' sums over the first k8 of the depth, for columns j0 .. j0 + nj.
            let (sums0, sums1) = if nj == 1 {
                // A last single column (a FiLM layer's only one; ResNet's 9th of 9 positions): its own loop,
                // rather than the four-column one with the column repeated (four times the multiplications).
                let (s0, s1) = two_rows_one_column(w0, w1, xt.as_ptr().add(j0 * k), k8);
                ([s0, 0.0, 0.0, 0.0], [s1, 0.0, 0.0, 0.0])
            } else {
                let x = |jj: usize| xt.as_ptr().add((j0 + jj.min(nj - 1)) * k);
                let (x0, x1, x2, x3) = (x(0), x(1), x(2), x(3));
                // Named accumulators, not an array: indexing one at run time would keep it on the stack.
                // The loads use `wrapping_add` (in bounds: c < k8 <= k on rows that exist) because `add`
                // carries a debug precondition check that, in the test profile, costs more than the
                // arithmetic.
                let (mut a0, mut a1, mut a2, mut a3) = (z(), z(), z(), z());
                let (mut b0, mut b1, mut b2, mut b3) = (z(), z(), z(), z());
                let mut c = 0;
                while c < k8 {
                    let (v0, v1) = (W::load8(w0.wrapping_add(c)), W::load8(w1.wrapping_add(c)));
                    let (u0, u1) = (
                        _mm256_loadu_ps(x0.wrapping_add(c)),
                        _mm256_loadu_ps(x1.wrapping_add(c)),
                    );
                    let (u2, u3) = (
                        _mm256_loadu_ps(x2.wrapping_add(c)),
                        _mm256_loadu_ps(x3.wrapping_add(c)),
                    );
                    a0 = _mm256_fmadd_ps(v0, u0, a0);
                    a1 = _mm256_fmadd_ps(v0, u1, a1);
                    a2 = _mm256_fmadd_ps(v0, u2, a2);
                    a3 = _mm256_fmadd_ps(v0, u3, a3);
                    b0 = _mm256_fmadd_ps(v1, u0, b0);
                    b1 = _mm256_fmadd_ps(v1, u1, b1);
                    b2 = _mm256_fmadd_ps(v1, u2, b2);
                    b3 = _mm256_fmadd_ps(v1, u3, b3);
                    c += 8;
                }
                (
                    [hsum(a0), hsum(a1), hsum(a2), hsum(a3)],
                    [hsum(b0), hsum(b1), hsum(b2), hsum(b3)],
                )
            };
            // The depth past k8, one product at a time.
            for jj in 0..nj {
                let xs = std::slice::from_raw_parts(xt.as_ptr().add((j0 + jj) * k), k);
                let tail = |wr: *const W| -> f32 {
                    (k8..k).map(|i| (*wr.add(i)).widen() * xs[i]).sum::<f32>()
                };
                y[o * n + j0 + jj] = sums0[jj] + tail(w0);
                if two {
                    y[(o + 1) * n + j0 + jj] = sums1[jj] + tail(w1);
                }
            }
            j0 += nj;
        }
        o += 2;
    }
}

/// Rows `w0` and `w1` of W against one column `x`, over the first `k8` (a multiple of 8) of the depth: four
/// accumulators per row, so the additions of one row do not wait on each other.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,f16c")]
unsafe fn two_rows_one_column<W: WeightElem>(
    w0: *const W,
    w1: *const W,
    x: *const f32,
    k8: usize,
) -> (f32, f32) {
    use std::arch::x86_64::*;
    let z = || _mm256_setzero_ps();
    let (mut a0, mut a1, mut a2, mut a3) = (z(), z(), z(), z());
    let (mut b0, mut b1, mut b2, mut b3) = (z(), z(), z(), z());
    let k32 = k8 / 32 * 32;
    let mut c = 0;
    while c < k32 {
        let (u0, u1) = (
            _mm256_loadu_ps(x.wrapping_add(c)),
            _mm256_loadu_ps(x.wrapping_add(c + 8)),
        );
        let (u2, u3) = (
            _mm256_loadu_ps(x.wrapping_add(c + 16)),
            _mm256_loadu_ps(x.wrapping_add(c + 24)),
        );
        a0 = _mm256_fmadd_ps(W::load8(w0.wrapping_add(c)), u0, a0);
        a1 = _mm256_fmadd_ps(W::load8(w0.wrapping_add(c + 8)), u1, a1);
        a2 = _mm256_fmadd_ps(W::load8(w0.wrapping_add(c + 16)), u2, a2);
        a3 = _mm256_fmadd_ps(W::load8(w0.wrapping_add(c + 24)), u3, a3);
        b0 = _mm256_fmadd_ps(W::load8(w1.wrapping_add(c)), u0, b0);
        b1 = _mm256_fmadd_ps(W::load8(w1.wrapping_add(c + 8)), u1, b1);
        b2 = _mm256_fmadd_ps(W::load8(w1.wrapping_add(c + 16)), u2, b2);
        b3 = _mm256_fmadd_ps(W::load8(w1.wrapping_add(c + 24)), u3, b3);
        c += 32;
    }
    while c < k8 {
        let u0 = _mm256_loadu_ps(x.wrapping_add(c));
        a0 = _mm256_fmadd_ps(W::load8(w0.wrapping_add(c)), u0, a0);
        b0 = _mm256_fmadd_ps(W::load8(w1.wrapping_add(c)), u0, b0);
        c += 8;
    }
    let total = |p, q, r, t| hsum(_mm256_add_ps(_mm256_add_ps(p, q), _mm256_add_ps(r, t)));
    (total(a0, a1, a2, a3), total(b0, b1, b2, b3))
}

/// The sum of a vector's eight lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn hsum(v: std::arch::x86_64::__m256) -> f32 {
    use std::arch::x86_64::*;
    let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    let s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
    _mm_cvtss_f32(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition in f64, on the weights as stored (widened exactly).
    fn reference<W: WeightElem>(w: &[W], m: usize, k: usize, xt: &[f32], n: usize) -> Vec<f32> {
        let mut y = vec![0f32; m * n];
        for o in 0..m {
            for j in 0..n {
                y[o * n + j] = (0..k)
                    .map(|i| w[o * k + i].widen() as f64 * xt[j * k + i] as f64)
                    .sum::<f64>() as f32;
            }
        }
        y
    }

    fn values(len: usize, mul: usize) -> Vec<f32> {
        (0..len)
            .map(|i| ((i * mul % 97) as f32 - 48.0) / 48.0)
            .collect()
    }

    fn paths() -> Vec<Path> {
        let mut all = vec![Path::Portable];
        if best_path() != Path::Portable {
            all.push(best_path());
        }
        all
    }

    // Odd row counts (a last single row), column counts that are not multiples of 4, depths with and without
    // a tail past the last 8, and more rows than one task.
    const SHAPES: [(usize, usize, usize); 8] = [
        (1, 1, 1),
        (3, 7, 5),
        (5, 8, 4),
        (33, 45, 3),
        (40, 130, 9),
        (64, 576, 16),
        (7, 19, 32),
        (17, 1031, 1),
    ];

    fn agrees_on_every_path<W: WeightElem>(narrow: impl Fn(f32) -> W) {
        for path in paths() {
            for &(m, k, n) in &SHAPES {
                let w: Vec<W> = values(m * k, 31).into_iter().map(&narrow).collect();
                let xt = values(n * k, 17);
                let mut y = vec![f32::NAN; m * n];
                matmul_wide_on(path, &w, m, k, &xt, n, &mut y);
                let want = reference(&w, m, k, &xt, n);
                for (i, (a, e)) in y.iter().zip(&want).enumerate() {
                    assert!(
                        (a - e).abs() < 1e-4 * (1.0 + e.abs()),
                        "{path:?} ({m},{k},{n}) at {i}: {a} vs {e}"
                    );
                }
            }
        }
    }

    #[test]
    fn f32_weights_agree_with_the_definition_for_odd_shapes_on_every_path() {
        agrees_on_every_path(|v| v);
    }

    #[test]
    fn f16_weights_agree_with_the_definition_of_their_widened_values() {
        agrees_on_every_path(f16::from_f32);
    }

    #[test]
    fn bf16_weights_agree_with_the_definition_of_their_widened_values() {
        agrees_on_every_path(bf16::from_f32);
    }

    #[test]
    fn the_tensor_entry_point_reads_each_dtype_and_refuses_others() {
        let (m, k, n) = (9, 21, 3);
        let w = Tensor::from_vec(values(m * k, 13), (m, k), &candle_core::Device::Cpu).unwrap();
        let xt = values(n * k, 7);
        let full = matmul_tensor(&w, &xt, n).unwrap();
        for dtype in [DType::F16, DType::BF16] {
            let half = matmul_tensor(&w.to_dtype(dtype).unwrap(), &xt, n).unwrap();
            let worst = full
                .iter()
                .zip(&half)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            // One rounding of each weight (2^-9 relative for bf16) over 21 terms of size <= 1.
            assert!(worst < 21.0 * 2f32.powi(-8), "{dtype:?}: {worst}");
            assert!(
                worst > 0.0,
                "{dtype:?} rounded nothing: the widening path did not run"
            );
        }
        assert!(matmul_tensor(&w.to_dtype(DType::F64).unwrap(), &xt, n).is_err());
        assert!(matmul_tensor(&w, &xt[1..], n).is_err());
    }
}
