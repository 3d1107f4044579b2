//! Our im2col conv2d against candle's, forward and forward+backward, on the `lite` trunk's layer shapes:
//! `cargo run --release -p policy --example conv2d_speed [BATCH]`.

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use policy::nn::conv2d::Conv2d;
use policy::nn::init::SeededVarMap;
fn main() -> anyhow::Result<()> {
    let dev = Device::Cpu;
    let b: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(64);
    for (c_in, c_out, hw) in [(3usize, 16usize, 76usize), (16, 32, 38), (32, 64, 19)] {
        let vars = VarMap::new();
        let conv = Conv2d::new(
            c_in,
            c_out,
            3,
            2,
            1,
            SeededVarMap::builder(&vars, 0, DType::F32, &dev),
        )?;
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (b, c_in, hw, hw), &dev)?)?;
        for label in ["ours", "candle"] {
            let mut best = (f64::MAX, f64::MAX);
            for _ in 0..3 {
                let t = std::time::Instant::now();
                let y = if label == "ours" {
                    conv.forward(x.as_tensor())?
                } else {
                    x.as_tensor().conv2d(conv.weight(), 1, 2, 1, 1)?
                };
                let f = t.elapsed().as_secs_f64();
                let _g = y.sqr()?.sum_all()?.backward()?;
                let fb = t.elapsed().as_secs_f64();
                best = (best.0.min(f), best.1.min(fb));
            }
            println!(
                "{c_in}->{c_out} @{hw}: {label} fwd {:.1} ms fwd+bwd {:.1} ms",
                best.0 * 1e3,
                best.1 * 1e3
            );
        }
    }
    Ok(())
}
