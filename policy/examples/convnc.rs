use candle_core::{Device, Tensor};
fn main() {
    let dev = Device::Cpu;
    let x = Tensor::randn(0f64, 1., (8, 2, 6), &dev).unwrap(); // (C, B, L) as if transposed
    let xt = x.transpose(0, 1).unwrap(); // (B, C, L) non-contiguous
    let w = Tensor::randn(0f64, 1., (3, 8, 3), &dev).unwrap();
    let a = xt.conv1d(&w, 1, 1, 1, 1).unwrap();
    let b = xt.contiguous().unwrap().conv1d(&w, 1, 1, 1, 1).unwrap();
    println!("non-contiguous input diff {:?}", (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f64>());
    let k = Tensor::randn(0f64, 1., (8, 2, 6), &dev).unwrap().transpose(0, 1).unwrap(); // non-contiguous kernel (2,8,6)
    let y = Tensor::randn(0f64, 1., (1, 8, 10), &dev).unwrap();
    let a = y.conv1d(&k, 0, 1, 1, 1).unwrap();
    let b = y.conv1d(&k.contiguous().unwrap(), 0, 1, 1, 1).unwrap();
    println!("non-contiguous kernel diff {:?}", (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f64>());
}
