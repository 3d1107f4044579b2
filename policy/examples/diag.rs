use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use policy::denoiser::teacher_denoise;
use policy::loss::teacher_loss;
use policy::nn::init::SeededVarMap;
use policy::nn::{ConditionalUnet1D, Mode, UnetConfig};
use policy::rng;
use policy::schedule::karras::{huber_c, Distance, Edm};
use policy::train::{step, OptimConfig};
use rand::Rng;
const DEV: Device = Device::Cpu;
const HORIZON: usize = 4;
const DIM: usize = 2;
const MODES: [[f32; 2]; 2] = [[0.6, 0.3], [-0.5, -0.4]];
include!("/tmp/helpers.rs");
fn main() {
    let steps: usize = std::env::args().nth(1).unwrap().parse().unwrap();
    let lr: f64 = std::env::args().nth(2).unwrap().parse().unwrap();
    let vars = VarMap::new();
    let net = ConditionalUnet1D::new(&config(false), SeededVarMap::builder(&vars, 3, DType::F32, &DEV)).unwrap();
    let cfg = OptimConfig { lr, warmup_steps: 50, ..Default::default() };
    let mut opt = cfg.adamw(&vars).unwrap();
    let mut r = rng::seeded(4);
    let obs = Tensor::zeros((64, 2), DType::F32, &DEV).unwrap();
    let c = huber_c(HORIZON, DIM);
    let t = std::time::Instant::now();
    let mut acc = 0.0;
    for k in 0..steps {
        let x0 = data(&mut r, 64);
        let loss = teacher_loss(&net, &Edm::default(), &x0, &obs, Distance::ElementwiseSquaredHuber, c, &mut r).unwrap();
        acc += loss.to_scalar::<f32>().unwrap();
        step(&mut opt, &cfg, k, steps, &loss).unwrap();
        if (k + 1) % 200 == 0 { println!("step {} loss {:.4} {:.1}ms/step", k + 1, acc / 200.0, t.elapsed().as_secs_f64() * 1e3 / (k + 1) as f64); acc = 0.0; }
    }
    let edm = Edm::default();
    for sigma in [0.05, 0.2, 0.5, 1.0, 3.0] {
        let x0 = data(&mut r, 256);
        let noise = rng::randn(&mut r, x0.shape(), &DEV).unwrap();
        let x = (&x0 + (noise * sigma).unwrap()).unwrap();
        let d = teacher_denoise(&net, &edm, &x, &vec![sigma; 256], &Tensor::zeros((256, 2), DType::F32, &DEV).unwrap(), &mut Mode::Eval).unwrap();
        let err = (d - &x0).unwrap().sqr().unwrap().mean_all().unwrap().to_scalar::<f32>().unwrap();
        println!("sigma {sigma}: denoise mse {err:.5}");
    }
}
