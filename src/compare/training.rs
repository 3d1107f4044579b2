//! How each compared checkpoint was trained: its `report.json` (`policy::fit::FitReport`) and the `policy`
//! command that gives it again.

use std::path::Path;

use policy::checkpoint::{Checkpoint, NetworkKind};
use policy::config::PolicyConfig;
use policy::fit::FitReport;
use policy::overrides::StudentOverrides;

/// The training report of the checkpoint in `ckpt`, where its run wrote one.
pub(super) fn training(ckpt: &Path) -> Option<FitReport> {
    serde_json::from_str(&std::fs::read_to_string(ckpt.join("report.json")).ok()?).ok()
}

/// The policy config a checkpoint directory records, read without its weights.
fn recorded_config(dir: &Path) -> Option<PolicyConfig> {
    Checkpoint::read_meta(dir).ok().map(|meta| meta.config)
}

/// `policy distill`'s options for where the student's config departs from its teacher's (the ablations).
fn student_override_args(student: &PolicyConfig, teacher_dir: &Path) -> Option<String> {
    let teacher = recorded_config(teacher_dir)?;
    Some(StudentOverrides::between(&teacher, student).cli_args())
}

/// The `policy` command that trained the checkpoint in `ckpt`, from its report `t`. A student's report names
/// its teacher (one written before reports did is taken to come from `teacher`), and the options by which
/// its config departs from that teacher's are listed.
pub(super) fn training_command(ckpt: &Path, t: &FitReport, teacher: &Path) -> String {
    let o = &t.options;
    let recorded = recorded_config(ckpt);
    let config = recorded.as_ref().map_or("?", |c| c.name.as_str());
    let head = match t.kind {
        NetworkKind::ConsistencyStudent => {
            let teacher = t.teacher.as_deref().unwrap_or(teacher);
            let overrides = recorded
                .as_ref()
                .and_then(|student| student_override_args(student, teacher))
                .unwrap_or_default();
            format!("policy distill --teacher {}{overrides}", teacher.display())
        }
        NetworkKind::Ddpm => format!("policy train --config {config} --method ddpm"),
        NetworkKind::EdmTeacher => format!("policy train --config {config} --method edm"),
    };
    let mut line = format!(
        "{head} --dataset {} --out {} --steps {} --batch-size {} --lr {} --warmup-steps {} --seed {}",
        t.dataset.display(),
        ckpt.display(),
        o.steps,
        o.batch_size,
        o.lr,
        o.warmup_steps,
        o.seed,
    );
    if o.validation_every_kth_episode != 10 {
        line += &format!(
            " --validation-every-kth-episode {}",
            o.validation_every_kth_episode
        );
    }
    // A run stopped before the end of its schedule is a different model from the whole run.
    if let Some(stop) = o.stop_after.filter(|stop| *stop < o.steps) {
        line += &format!(" --stop-after {stop}");
    }
    line
}
