//! `y = W x` for a wide weight matrix and a handful of columns: the batch-1 shape of the UNet's convolutions
//! (a 1024 x 5120 weight against 4 time steps) and of ResNet-18's last stages (9 to 25 positions).
//!
//! There the whole cost is reading W once from memory (268 MB per evaluation of the `paper` UNet), and
//! `gemm` reaches only 5-10 GB/s on these shapes because it repacks W and fills 6-column tiles with 4
//! columns. This kernel streams each row of W once, against every column held in cache, and splits the rows
//! between threads: about the memory bandwidth. AVX2 + FMA where the CPU has them (checked at run time),
//! otherwise plain loops that the compiler vectorises as it can.

use rayon::prelude::*;

/// Columns up to which the kernel beats `gemm` here (`policy bench` prints both for the networks' shapes).
pub const MAX_COLUMNS: usize = 16;

/// Rows of W per parallel task: large enough that a task outweighs its scheduling.
const ROWS_PER_TASK: usize = 16;

/// y (m x n, row-major) = W (m x k, row-major) times X, where X is given transposed: `xt` (n x k, row-major,
/// one column of X per row). Panics if a slice is shorter than its shape says (a programming error, not input).
pub fn matmul_wide(w: &[f32], m: usize, k: usize, xt: &[f32], n: usize, y: &mut [f32]) {
    assert!(w.len() >= m * k && xt.len() >= n * k && y.len() >= m * n);
    if m == 0 || n == 0 {
        return;
    }
    let w = &w[..m * k];
    y[..m * n]
        .par_chunks_mut(ROWS_PER_TASK * n)
        .zip(w.par_chunks(ROWS_PER_TASK * k))
        .for_each(|(y_rows, w_rows)| rows(w_rows, k, &xt[..n * k], n, y_rows));
}

fn rows(w: &[f32], k: usize, xt: &[f32], n: usize, y: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA (checked just above); `rows_avx2` reads only inside the
            // slices it is given.
            unsafe { rows_avx2(w, k, xt, n, y) };
            return;
        }
    }
    rows_portable(w, k, xt, n, y);
}

fn rows_portable(w: &[f32], k: usize, xt: &[f32], n: usize, y: &mut [f32]) {
    for (w_row, y_row) in w.chunks_exact(k).zip(y.chunks_exact_mut(n)) {
        for (x_col, out) in xt.chunks_exact(k).zip(y_row.iter_mut()) {
            *out = dot(w_row, x_col);
        }
    }
}

/// A dot product in 8 independent partial sums (so the loop vectorises without reassociating floats).
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (a8, b8) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = a8
        .remainder()
        .iter()
        .zip(b8.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in a8.zip(b8) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Two rows of W against up to four columns at a time: 8 accumulators, each W load used four times and
/// each X load twice.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn rows_avx2(w: &[f32], k: usize, xt: &[f32], n: usize, y: &mut [f32]) {
    use std::arch::x86_64::*;

    #[inline(always)]
    unsafe fn hsum(v: __m256) -> f32 {
        let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        let s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
        _mm_cvtss_f32(s)
    }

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
            let x = |jj: usize| xt.as_ptr().add((j0 + jj.min(nj - 1)) * k);
            let (x0, x1, x2, x3) = (x(0), x(1), x(2), x(3));
            // Named accumulators, not an array: indexing one at run time would keep it on the stack. The loads
            // use `wrapping_add` (in bounds: c < k8 <= k on rows that exist) because `add` carries a debug
            // precondition check that, in the test profile, costs more than the arithmetic.
            let (mut a0, mut a1, mut a2, mut a3) = (z(), z(), z(), z());
            let (mut b0, mut b1, mut b2, mut b3) = (z(), z(), z(), z());
            let mut c = 0;
            while c < k8 {
                let (v0, v1) = (
                    _mm256_loadu_ps(w0.wrapping_add(c)),
                    _mm256_loadu_ps(w1.wrapping_add(c)),
                );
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
            let sums0 = [hsum(a0), hsum(a1), hsum(a2), hsum(a3)];
            let sums1 = [hsum(b0), hsum(b1), hsum(b2), hsum(b3)];
            for jj in 0..nj {
                let xs = std::slice::from_raw_parts(x(jj), k);
                let tail =
                    |wr: *const f32| -> f32 { (k8..k).map(|i| *wr.add(i) * xs[i]).sum::<f32>() };
                y[o * n + j0 + jj] = sums0[jj] + tail(w0);
                if two {
                    y[(o + 1) * n + j0 + jj] = sums1[jj] + tail(w1);
                }
            }
            j0 += 4;
        }
        o += 2;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(w: &[f32], m: usize, k: usize, xt: &[f32], n: usize) -> Vec<f32> {
        let mut y = vec![0f32; m * n];
        for o in 0..m {
            for j in 0..n {
                y[o * n + j] = (0..k).map(|i| w[o * k + i] * xt[j * k + i]).sum();
            }
        }
        y
    }

    fn values(len: usize, mul: usize) -> Vec<f32> {
        (0..len)
            .map(|i| ((i * mul % 97) as f32 - 48.0) / 48.0)
            .collect()
    }

    #[test]
    fn agrees_with_the_definition_for_odd_shapes() {
        // Odd row counts (a last single row), column counts that are not multiples of 4, depths with and
        // without a tail past the last 8, and more rows than one task.
        for &(m, k, n) in &[
            (1, 1, 1),
            (3, 7, 5),
            (5, 8, 4),
            (33, 45, 3),
            (40, 130, 9),
            (64, 576, 16),
            (7, 19, 32),
        ] {
            let (w, xt) = (values(m * k, 31), values(n * k, 17));
            let mut y = vec![f32::NAN; m * n];
            matmul_wide(&w, m, k, &xt, n, &mut y);
            let want = reference(&w, m, k, &xt, n);
            for (i, (a, e)) in y.iter().zip(&want).enumerate() {
                assert!(
                    (a - e).abs() < 1e-4 * (1.0 + e.abs()),
                    "({m},{k},{n}) at {i}: {a} vs {e}"
                );
            }
            let mut portable = vec![f32::NAN; m * n];
            rows_portable(&w, k, &xt, n, &mut portable);
            for (a, e) in portable.iter().zip(&want) {
                assert!((a - e).abs() < 1e-4 * (1.0 + e.abs()));
            }
        }
    }
}
