//! The UNet's module tree against the reference: parameter counts and PyTorch names (`docs/spec/policy.md` 5.4, 5.5).

use policy::nn::inventory::ParamInventory;
use policy::nn::{ConditionalUnet1D, UnetConfig};

fn reference_config(down_dims: Vec<usize>, s_conditioning: bool) -> UnetConfig {
    UnetConfig {
        input_dim: 10,
        obs_dim: 274,
        down_dims,
        kernel_size: 5,
        n_groups: 8,
        step_embed_dim: 128,
        s_conditioning,
        prefix_conditioning: false,
        dropout_down_up: 0.0,
        dropout_mid: 0.2,
    }
}

fn count(config: &UnetConfig) -> (usize, ParamInventory) {
    let inv = ParamInventory::default();
    ConditionalUnet1D::new(config, inv.builder()).unwrap();
    (inv.count(), inv)
}

#[test]
fn parameter_counts_match_the_reference_networks() {
    assert_eq!(
        count(&reference_config(vec![256, 512, 1024], false)).0,
        66_923_402
    );
    assert_eq!(
        count(&reference_config(vec![512, 1024, 2048], false)).0,
        255_612_042
    );
    assert_eq!(
        count(&reference_config(vec![512, 1024, 2048], true)).0,
        259_282_058
    );
}

#[test]
fn parameter_names_follow_the_pytorch_state_dict() {
    let (_, inv) = count(&reference_config(vec![256, 512, 1024], true));
    let shapes = inv.shapes();
    for (name, shape) in [
        ("diffusion_step_encoder.1.weight", vec![512, 128]),
        ("diffusion_step_encoder.3.bias", vec![128]),
        ("down_modules.0.0.blocks.0.block.0.weight", vec![256, 10, 5]),
        ("down_modules.0.0.blocks.0.block.1.weight", vec![256]),
        (
            "down_modules.0.0.cond_encoder.1.weight",
            vec![512, 128 + 128 + 274],
        ),
        ("down_modules.0.0.residual_conv.weight", vec![256, 10, 1]),
        ("down_modules.0.2.conv.weight", vec![256, 256, 3]),
        ("mid_modules.1.blocks.1.block.0.bias", vec![1024]),
        ("up_modules.0.0.blocks.0.block.0.weight", vec![512, 2048, 5]),
        ("up_modules.1.2.conv.weight", vec![256, 256, 4]),
        ("final_conv.0.block.0.weight", vec![256, 256, 5]),
        ("final_conv.1.weight", vec![10, 256, 1]),
    ] {
        assert_eq!(shapes.get(name), Some(&shape), "{name}");
    }
    assert!(
        !shapes.contains_key("down_modules.2.2.conv.weight"),
        "no downsample on the last level"
    );
    assert!(
        !shapes.contains_key("down_modules.0.1.residual_conv.weight"),
        "identity residual"
    );
}
