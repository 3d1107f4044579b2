//! Distillation: the consistency student from an EDM teacher (CTM-local, docs/spec/policy.md 2-3), warm-started
//! from the teacher's raw weights.

use super::*;

/// The teacher's raw (non-EMA) weights, which distillation starts from (docs/spec/policy.md 2.4): from the training
/// state when the teacher directory has one, else the checkpoint's weights.
fn raw_teacher_tensors(
    dir: &Path,
    ckpt: &Checkpoint,
    device: &Device,
) -> Result<HashMap<String, Tensor>> {
    let path = dir.join(STATE_TENSORS);
    if !path.is_file() {
        return Ok(ckpt.tensors.clone());
    }
    let state = candle_core::safetensors::load(&path, device)
        .with_context(|| format!("{} is not a readable training state", path.display()))?;
    let raw: HashMap<String, Tensor> = state
        .into_iter()
        .filter_map(|(k, v)| k.strip_prefix("var.").map(|n| (n.to_string(), v)))
        .collect();
    if raw.len() != ckpt.tensors.len() {
        bail!(
            "{}: {} raw weights for a checkpoint of {} tensors",
            path.display(),
            raw.len(),
            ckpt.tensors.len()
        );
    }
    Ok(raw)
}

/// Distils the EDM teacher at `teacher_dir` into a consistency student (CTM-local).
#[allow(clippy::too_many_arguments)]
pub fn distill(
    teacher_dir: &Path,
    dataset: &Path,
    overrides: &StudentOverrides,
    options: &FitOptions,
    out: &Path,
    resume: bool,
    device: &Device,
    bar: &indicatif::ProgressBar,
) -> Result<FitReport> {
    options.check()?;
    let teacher_ckpt = Checkpoint::load(teacher_dir, device)?;
    if teacher_ckpt.meta.kind != NetworkKind::EdmTeacher {
        bail!(
            "{}: a {:?} checkpoint; distillation needs an EDM teacher",
            teacher_dir.display(),
            teacher_ckpt.meta.kind
        );
    }
    let mut config = teacher_ckpt.meta.config.clone();
    overrides.apply(&mut config)?;
    let raw = raw_teacher_tensors(teacher_dir, &teacher_ckpt, device)?;
    let unet: HashMap<String, Tensor> =
        crate::checkpoint::checked_unet_tensors(&raw, &config.teacher_unet())?;
    let teacher = ConditionalUnet1D::new(
        &config.teacher_unet(),
        frozen_builder(unet.clone(), DType::F32, device),
    )?;
    // The frozen encoder: the teacher's raw one (docs/spec/policy.md 2.4).
    let encoder_tensors: HashMap<String, Tensor> = raw
        .iter()
        .filter(|(k, _)| k.starts_with("obs_encoder."))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let encoder = ObservationEncoder::new(
        &config,
        frozen_builder(encoder_tensors.clone(), DType::F32, device),
    )?;

    let data = DemoData::load(dataset, &config, &indicatif::ProgressBar::hidden())?;
    let (train, val) = data.split_validation(options.validation_every_kth_episode);
    let job = Job {
        config: config.clone(),
        kind: NetworkKind::ConsistencyStudent,
        options: options.clone(),
        // The teacher's normalisers: the student predicts in the teacher's normalised space.
        normalizers: teacher_ckpt.normalizers.clone(),
        train: &train,
        val: val.as_ref(),
        out,
        device: device.clone(),
    };
    let student_vars = VarMap::new();
    for (name, t) in crate::warm_start::student_from_teacher(&unet, config.unet.step_embed_dim)? {
        student_vars
            .data()
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(format!("model.{name}"), Var::from_tensor(&t)?);
    }
    let student = ConditionalUnet1D::new(
        &config.student_unet(),
        SeededVarMap::builder(&student_vars, options.seed, DType::F32, device).pp("model"),
    )?;
    let mut trainer = Trainer::new(&student_vars, &job.run_config(config.distill.eval_ema))?;
    if resume {
        job.resume(&mut trainer)?;
    }
    let cfg = CtmLossConfig {
        objective: config.distill.objective,
        distance: config.distill.distance,
        ctm_weight: config.distill.ctm_weight,
        dsm_weight: config.distill.dsm_weight,
        ..CtmLossConfig::default()
    };
    let loss_of = |batch: &Batch, crop: Crop, r: &mut rand::rngs::StdRng| {
        let obs = encoder
            .encode_window(&batch.images, &batch.states, crop)?
            .detach();
        // phi = a stop-gradient copy of the current student (target decay 0, docs/spec/policy.md 3.4).
        let target_tensors: HashMap<String, Tensor> = frozen_tensors(&student_vars)
            .into_iter()
            .filter_map(|(k, v)| k.strip_prefix("model.").map(|n| (n.to_string(), v)))
            .collect();
        let target = ConditionalUnet1D::new(
            &config.student_unet(),
            frozen_builder(target_tensors, DType::F32, device),
        )?;
        let d = Distillation {
            student: &student,
            target: &target,
            teacher: &teacher,
            edm: config.edm,
            prefix_rows: config.prefix_rows,
        };
        Ok(d.loss(&batch.actions, &obs, &cfg, r)?.total)
    };
    let report = job.fit(&mut trainer, bar, &encoder_tensors, loss_of)?;
    let fit = FitReport {
        teacher: Some(teacher_dir.to_path_buf()),
        ..job.report(report)?
    };
    write_report(out, dataset, fit)
}
