//! Network building blocks, with the module tree and parameter names of the PyTorch reference (so state dicts
//! converted to safetensors load by name).

pub mod activation;
pub mod blocks;
pub mod channel;
pub mod conv;
pub mod conv2d;
pub mod cpu_f32;
pub mod im2col;
pub mod init;
pub mod inventory;
pub mod linear;
pub mod mode;
pub mod norm;
pub mod observation;
pub mod resnet;
pub mod skinny;
pub mod store;
pub mod unet;
pub mod vision;

pub use mode::Mode;
pub use unet::{ConditionalUnet1D, UnetConfig};
