//! The bench's whole teacher training step (encoder included), as `policy train` takes it.

use super::*;

/// The batch size of the whole-step training row: `scripts/compare.sh`'s.
pub(super) const FULL_TRAIN_BATCH: usize = 16;

/// One teacher training step as `policy train --method edm` takes it, on random images, states and actions.
pub(super) fn full_teacher_step(
    cfg: &PolicyConfig,
    runs: usize,
    bar: &ProgressBar,
) -> Result<Timing> {
    let dev = Device::Cpu;
    let vars = VarMap::new();
    let vb = SeededVarMap::builder(&vars, 7, DType::F32, &dev);
    let net = ConditionalUnet1D::new(&cfg.teacher_unet(), vb.pp("model"))?;
    let encoder = ObservationEncoder::new(cfg, vb)?;
    let mut opt = crate::optim::AdamW::new(&vars, OptimConfig::default())?;
    let mut r = rng::seeded(8);
    let (b, size) = (FULL_TRAIN_BATCH, cfg.observation.image_size);
    let mut uniform = |shape: &[usize]| -> Result<Tensor> {
        Ok(rng::randn(&mut r, shape, &dev)?.clamp(-1f32, 1f32)?)
    };
    let mut images = Vec::new();
    let mut states = Vec::new();
    for _ in 0..cfg.n_obs_steps {
        let per_camera = (0..cfg.observation.cameras.len())
            .map(|_| uniform(&[b, 3, size, size]))
            .collect::<Result<Vec<_>>>()?;
        images.push(per_camera);
        states.push(uniform(&[b, cfg.observation.state_dim])?);
    }
    let actions = uniform(&[b, cfg.horizon, cfg.action_dim])?;
    let c = huber_c(cfg.horizon, cfg.action_dim);
    let mut step_rng = rng::seeded(9);
    time_runs(runs, bar, || {
        let obs = encoder.encode_window(&images, &states, Crop::Random(&mut step_rng))?;
        let loss = teacher_loss(
            &net,
            &cfg.edm,
            &actions,
            &obs,
            cfg.distill.distance,
            c,
            cfg.prefix_rows,
            &mut step_rng,
        )?;
        opt.backward_step(&loss)?;
        Ok(())
    })
}
