//! Inference-time convolution on the CPU in f32: one gather (im2col) and one matrix product, with the
//! weight used exactly as PyTorch stores it.
//!
//! candle 0.11.1's CPU `conv2d` re-lays its kernel out scalar by scalar on every call (2.4 M strided reads
//! for one of ResNet-18's 512-channel convolutions), converts the input to channels-last and scatters the
//! result back; at batch 1 those copies cost more than the arithmetic. Here the columns are gathered in the
//! weight's own (c_in, ky, kx) order, so `W (C_out, C_in K_h K_w) @ cols (C_in K_h K_w, B H_out W_out)` needs
//! no copy of the weight and lands channels-first. Only where no gradient is needed: training goes through
//! the differentiable versions in `conv.rs` and `conv2d.rs`.

use candle_core::{Result, Tensor};

use super::{cpu_f32, skinny};

/// The shape of one convolution: input channels and size, kernel, stride and zero padding per axis.
#[derive(Debug, Clone, Copy)]
pub struct Geometry {
    pub c_in: usize,
    pub h: usize,
    pub w: usize,
    pub kh: usize,
    pub kw: usize,
    pub sh: usize,
    pub sw: usize,
    pub ph: usize,
    pub pw: usize,
}

impl Geometry {
    /// A 1-D convolution over length `l` is the 2-D one with a 1-row image and a 1-row kernel.
    pub fn one_d(c_in: usize, l: usize, k: usize, stride: usize, padding: usize) -> Self {
        Self {
            c_in,
            h: 1,
            w: l,
            kh: 1,
            kw: k,
            sh: 1,
            sw: stride,
            ph: 0,
            pw: padding,
        }
    }

    /// A square-kernel 2-D convolution.
    pub fn square(
        c_in: usize,
        h: usize,
        w: usize,
        k: usize,
        stride: usize,
        padding: usize,
    ) -> Self {
        Self {
            c_in,
            h,
            w,
            kh: k,
            kw: k,
            sh: stride,
            sw: stride,
            ph: padding,
            pw: padding,
        }
    }

    pub fn out(&self) -> (usize, usize) {
        (
            (self.h + 2 * self.ph - self.kh) / self.sh + 1,
            (self.w + 2 * self.pw - self.kw) / self.sw + 1,
        )
    }

    fn is_pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.sh == 1 && self.sw == 1 && self.ph == 0 && self.pw == 0
    }
}

/// Whether the fast path applies: an f32 input and a weight (f32, f16 or bf16) on the CPU, through which no
/// gradient flows.
pub fn applies(x: &Tensor, weight: &Tensor) -> bool {
    cpu_f32::inference_with_weight(x, weight)
}

/// x: (B, C_in, H, W); weight: (C_out, C_in, K_h, K_w) or (C_out, C_in, K) in PyTorch's layout; bias (C_out).
/// Returns (B, C_out, H_out, W_out). The caller checks `applies`; shapes that do not fit are an error.
pub fn conv_forward(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    g: &Geometry,
) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    if (c, h, w) != (g.c_in, g.h, g.w)
        || weight.elem_count() != weight.dim(0)? * g.c_in * g.kh * g.kw
    {
        candle_core::bail!(
            "im2col: input {:?} and weight {:?} do not fit {g:?}",
            x.dims(),
            weight.dims()
        );
    }
    let c_out = weight.dim(0)?;
    let (h_out, w_out) = g.out();
    let n = b * h_out * w_out;
    let depth = g.c_in * g.kh * g.kw;
    let mut y = if skinny::suits(weight.dtype(), n) {
        // A few output positions: stream the weight once against all of them.
        let cols_t = cpu_f32::with_slice(x, |data| gather_rows(data, b, g))?;
        let y = skinny::matmul_tensor(weight, &cols_t, n)?;
        Tensor::from_vec(y, (c_out, n), x.device())?
    } else {
        let weight = cpu_f32::widened(weight, x)?;
        let cols = if g.is_pointwise() && b == 1 {
            x.reshape((g.c_in, n))?
        } else {
            let cols = cpu_f32::with_slice(x, |data| gather_columns(data, b, g))?;
            Tensor::from_vec(cols, (depth, n), x.device())?
        };
        weight.reshape((c_out, depth))?.matmul(&cols)?
    };
    if let Some(bias) = bias {
        y = y.broadcast_add(&bias.reshape((c_out, 1))?)?;
    }
    let y = y.reshape((c_out, b, h_out, w_out))?;
    if b == 1 {
        y.reshape((1, c_out, h_out, w_out))
    } else {
        y.permute((1, 0, 2, 3))?.contiguous()
    }
}

/// The column matrix (taps x positions), the right operand of `W @ cols`: row r = (c, ky, kx), in the
/// weight's own order, holds for every output position (image, i, j), in row-major order, the input at
/// (s_h i + ky - p_h, s_w j + kx - p_w), zero in the padding.
fn gather_columns(data: &[f32], b: usize, g: &Geometry) -> Vec<f32> {
    let (h_out, w_out) = g.out();
    let per_image = h_out * w_out;
    let n = b * per_image;
    let mut cols = vec![0f32; g.c_in * g.kh * g.kw * n];
    let plane = g.h * g.w;
    let mut rows = cols.chunks_exact_mut(n);
    for c in 0..g.c_in {
        for ky in 0..g.kh {
            for kx in 0..g.kw {
                let row = rows.next().expect("one row per tap");
                // Output columns whose tap kx lands inside the image: s_w j + kx - p_w in [0, w).
                let j_first = g.pw.saturating_sub(kx).div_ceil(g.sw);
                let j_end = ((g.w + g.pw).saturating_sub(kx)).div_ceil(g.sw).min(w_out);
                if j_end <= j_first {
                    continue; // every position of this tap falls in the padding
                }
                for bi in 0..b {
                    let src_plane = &data[(bi * g.c_in + c) * plane..][..plane];
                    for i in 0..h_out {
                        let Some(y) = (g.sh * i + ky).checked_sub(g.ph).filter(|&y| y < g.h) else {
                            continue; // a padding row: stays zero
                        };
                        let src = &src_plane[y * g.w..][..g.w];
                        let dst = &mut row[bi * per_image + i * w_out..][..w_out];
                        if g.sw == 1 {
                            let x0 = j_first + kx - g.pw;
                            dst[j_first..j_end].copy_from_slice(&src[x0..x0 + (j_end - j_first)]);
                        } else {
                            for (j, d) in dst.iter_mut().enumerate().take(j_end).skip(j_first) {
                                *d = src[g.sw * j + kx - g.pw];
                            }
                        }
                    }
                }
            }
        }
    }
    cols
}

/// The same matrix transposed (positions x taps), for `skinny::matmul_wide`: one row per output position,
/// built from runs of up to K_w neighbouring inputs.
fn gather_rows(data: &[f32], b: usize, g: &Geometry) -> Vec<f32> {
    let (h_out, w_out) = g.out();
    let taps = g.c_in * g.kh * g.kw;
    let mut cols = vec![0f32; b * h_out * w_out * taps];
    let mut rows = cols.chunks_exact_mut(taps);
    for bi in 0..b {
        for i in 0..h_out {
            for j in 0..w_out {
                let row = rows.next().expect("one row per position");
                // Taps kx with s_w j + kx - p_w in [0, w).
                let x0 = g.sw * j;
                let kx_first = g.pw.saturating_sub(x0);
                let kx_end = (g.w + g.pw).saturating_sub(x0).min(g.kw);
                if kx_end <= kx_first {
                    continue;
                }
                let (from, len) = (x0 + kx_first - g.pw, kx_end - kx_first);
                for c in 0..g.c_in {
                    for ky in 0..g.kh {
                        let Some(y) = (g.sh * i + ky).checked_sub(g.ph).filter(|&y| y < g.h) else {
                            continue;
                        };
                        let src = &data[((bi * g.c_in + c) * g.h + y) * g.w + from..][..len];
                        row[(c * g.kh + ky) * g.kw + kx_first..][..len].copy_from_slice(src);
                    }
                }
            }
        }
    }
    cols
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    /// The direct definition of a convolution, for comparison.
    fn reference(x: &[f32], b: usize, w: &[f32], c_out: usize, g: &Geometry) -> Vec<f32> {
        let (h_out, w_out) = g.out();
        let mut y = vec![0f32; b * c_out * h_out * w_out];
        for bi in 0..b {
            for o in 0..c_out {
                for i in 0..h_out {
                    for j in 0..w_out {
                        let mut acc = 0f32;
                        for c in 0..g.c_in {
                            for ky in 0..g.kh {
                                for kx in 0..g.kw {
                                    let (yy, xx) = (
                                        (g.sh * i + ky) as isize - g.ph as isize,
                                        (g.sw * j + kx) as isize - g.pw as isize,
                                    );
                                    if yy < 0 || xx < 0 || yy >= g.h as isize || xx >= g.w as isize
                                    {
                                        continue;
                                    }
                                    let xi =
                                        ((bi * g.c_in + c) * g.h + yy as usize) * g.w + xx as usize;
                                    let wi = ((o * g.c_in + c) * g.kh + ky) * g.kw + kx;
                                    acc += x[xi] * w[wi];
                                }
                            }
                        }
                        y[((bi * c_out + o) * h_out + i) * w_out + j] = acc;
                    }
                }
            }
        }
        y
    }

    fn check(b: usize, c_out: usize, g: Geometry) {
        let dev = Device::Cpu;
        let n_x = b * g.c_in * g.h * g.w;
        let n_w = c_out * g.c_in * g.kh * g.kw;
        let xs: Vec<f32> = (0..n_x)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 50.0)
            .collect();
        let ws: Vec<f32> = (0..n_w)
            .map(|i| ((i * 53 % 89) as f32 - 44.0) / 44.0)
            .collect();
        let x = Tensor::from_vec(xs.clone(), (b, g.c_in, g.h, g.w), &dev).unwrap();
        // Weights stored in each precision the kernels take, against the definition on the stored values.
        for dtype in [DType::F32, DType::F16, DType::BF16] {
            let w = Tensor::from_vec(ws.clone(), (c_out, g.c_in, g.kh, g.kw), &dev)
                .unwrap()
                .to_dtype(dtype)
                .unwrap();
            let stored = w
                .to_dtype(DType::F32)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            assert!(applies(&x, &w));
            let got = conv_forward(&x, &w, None, &g).unwrap();
            let (h_out, w_out) = g.out();
            assert_eq!(got.dims4().unwrap(), (b, c_out, h_out, w_out));
            let got = got.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let want = reference(&xs, b, &stored, c_out, &g);
            for (k, (a, e)) in got.iter().zip(&want).enumerate() {
                assert!(
                    (a - e).abs() < 1e-3 * (1.0 + e.abs()),
                    "{g:?} {dtype:?} b={b} at {k}: {a} vs {e}"
                );
            }
        }
    }

    #[test]
    fn matches_the_direct_definition() {
        // ResNet's stem (7x7 / 2 / 3), its 3x3 blocks at stride 1 and 2, 1x1 downsampling at stride 2, a
        // pointwise conv, odd sizes, and the UNet's 1-D kernels (5 / 1 / 2 and 3 / 2 / 1).
        check(1, 4, Geometry::square(3, 11, 11, 7, 2, 3));
        check(2, 5, Geometry::square(4, 9, 9, 3, 1, 1));
        check(2, 3, Geometry::square(4, 9, 7, 3, 2, 1));
        check(2, 6, Geometry::square(4, 7, 7, 1, 2, 0));
        check(1, 6, Geometry::square(4, 5, 5, 1, 1, 0));
        check(3, 6, Geometry::square(4, 5, 5, 1, 1, 0));
        check(2, 7, Geometry::one_d(6, 4, 5, 1, 2));
        check(1, 7, Geometry::one_d(6, 16, 5, 1, 2));
        check(2, 7, Geometry::one_d(6, 8, 3, 2, 1));
        // Past skinny::MAX_COLUMNS positions the product goes through gemm (for f32 weights: half-width
        // ones up to MAX_COLUMNS_HALF still stream; 25 positions is ResNet-18's third stage).
        check(1, 7, Geometry::one_d(6, 40, 5, 1, 2));
        check(1, 6, Geometry::square(4, 7, 7, 1, 1, 0));
        check(1, 5, Geometry::square(3, 5, 5, 3, 1, 1));
    }

    #[test]
    fn bias_is_added_per_output_channel() {
        let dev = Device::Cpu;
        let g = Geometry::square(2, 4, 4, 3, 1, 1);
        let x = Tensor::zeros((1, 2, 4, 4), DType::F32, &dev).unwrap();
        let w = Tensor::ones((3, 2, 3, 3), DType::F32, &dev).unwrap();
        let bias = Tensor::new(&[1f32, -2.0, 0.5], &dev).unwrap();
        let y = conv_forward(&x, &w, Some(&bias), &g).unwrap();
        let means = y
            .mean((2, 3))
            .unwrap()
            .squeeze(0)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(means, vec![1.0, -2.0, 0.5]);
    }
}
