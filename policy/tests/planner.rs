//! The planner's one rule for when a chunk is due on simulated time (`ChunkPlanner::due_every`), on the
//! committed checkpoint: on an episode's first frame, then every n_action_steps frames, and again on the
//! first frame after a reset.

use candle_core::{DType, Device};
use policy::checkpoint::Checkpoint;
use policy::planner::ChunkPlanner;
use policy::sampler::{InitialNoise, SamplerKind};

#[test]
fn a_chunk_is_due_on_the_first_frame_then_every_n_action_steps_frames() {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../checkpoints/lite-cp-lift-cube");
    let ckpt = Checkpoint::load(&dir, &Device::Cpu).unwrap();
    let config = ckpt.meta.config.clone();
    let mut planner = ChunkPlanner::new(
        &ckpt,
        SamplerKind::Cp1,
        InitialNoise::Unit,
        0,
        DType::F32,
        &Device::Cpu,
    )
    .unwrap();
    let size = config.observation.image_size;
    let image = vec![128u8; size * size * 3];
    let cameras = config.observation.cameras.len();
    let state = vec![0.0; bus::layout::STATE_DIM];
    let frame = |planner: &mut ChunkPlanner, k: usize| {
        let images = (0..cameras).map(|_| image.as_slice());
        planner.push(k as f64 * 0.1, images, &state).unwrap();
    };
    let n = 3;
    assert!(planner.due_every(n), "due before any chunk");
    let mut planned_at = Vec::new();
    for k in 0..10 {
        frame(&mut planner, k);
        if planner.due_every(n) {
            planner.plan(0.1, 0, std::time::Duration::ZERO).unwrap();
            planned_at.push(k);
        }
    }
    assert_eq!(planned_at, [0, 3, 6, 9]);
    planner.reset(1);
    assert!(planner.due_every(n), "due again after a reset");
}
