use candle_core::{DType, Device, Tensor, Var, Module};
fn main() {
    let dev = Device::Cpu;
    for (b, cin, cout, k, l, pad) in [(1,2,3,1,4,0),(2,2,3,1,4,0),(2,8,3,1,8,0),(2,8,3,3,8,1),(1,8,3,3,8,1), (2, 16, 8, 1, 8, 0), (2, 8, 8, 5, 8, 2)] {
        let w = Var::from_tensor(&Tensor::randn(0f64, 1., (cout, cin, k), &dev).unwrap()).unwrap();
        let x = Tensor::randn(0f64, 1., (b, cin, l), &dev).unwrap();
        let probe = Tensor::randn(0f64, 1., (b, cout, l), &dev).unwrap();
        let f = |w: &Tensor| x.conv1d(w, pad, 1, 1, 1).unwrap().mul(&probe).unwrap().sum_all().unwrap();
        let g = f(w.as_tensor()).backward().unwrap();
        let ga: Vec<f64> = g.get(w.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let base: Vec<f64> = w.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        let mut maxerr = 0f64;
        for i in 0..base.len() {
            let mut p = base.clone(); p[i] += 1e-6;
            let mut m = base.clone(); m[i] -= 1e-6;
            let lp = f(&Tensor::from_vec(p, (cout, cin, k), &dev).unwrap()).to_scalar::<f64>().unwrap();
            let lm = f(&Tensor::from_vec(m, (cout, cin, k), &dev).unwrap()).to_scalar::<f64>().unwrap();
            maxerr = maxerr.max(((lp - lm) / 2e-6 - ga[i]).abs());
        }
        println!("b{b} cin{cin} cout{cout} k{k} l{l} pad{pad}: max err {maxerr:.2e}");
    }
    let _ = DType::F32; let _ = candle_nn::Linear::new(Tensor::zeros((1,1), DType::F32, &dev).unwrap(), None).forward(&Tensor::zeros((1,1), DType::F32, &dev).unwrap());
}
