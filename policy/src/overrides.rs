//! Departures of a student's policy config from its teacher's (`policy distill --bins/--dsm-weight/--dropout/
//! --ema`): applied before distillation, recovered from the two checkpoints for the comparison report.

use anyhow::{bail, Result};

use crate::config::PolicyConfig;

/// Departures of a student from its teacher's config (for ablations); the student's checkpoint records them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StudentOverrides {
    /// Karras bins N of the student's mesh.
    pub bins: Option<usize>,
    /// Weight of the DSM term (policy.md 3.6, beta of the paper's Eq. 8; 1 by default, 0 switches it off).
    pub dsm_weight: Option<f64>,
    /// Dropout probability at every residual block of the student (`DistillConfig::dropout`).
    pub dropout: Option<f64>,
    /// Deploy the EMA of the student's weights (`DistillConfig::eval_ema`).
    pub eval_ema: bool,
}

impl StudentOverrides {
    pub(crate) fn apply(&self, config: &mut PolicyConfig) -> Result<()> {
        if let Some(b) = self.bins {
            if b < 2 {
                bail!("a mesh of {b} bins: the student needs at least 2");
            }
            config.edm.bins = b;
        }
        if let Some(w) = self.dsm_weight {
            if !(w.is_finite() && w >= 0.0) {
                bail!("DSM weight {w}: needs a finite weight >= 0");
            }
            config.distill.dsm_weight = w;
        }
        if let Some(p) = self.dropout {
            if !(0.0..1.0).contains(&p) {
                bail!("dropout {p}: needs a probability in [0, 1)");
            }
            config.distill.dropout = p;
        }
        config.distill.eval_ema |= self.eval_ema;
        Ok(())
    }

    /// The overrides that made `student`'s config from `teacher`'s: what `policy distill` was given.
    pub fn between(teacher: &PolicyConfig, student: &PolicyConfig) -> Self {
        let changed = |t: f64, s: f64| (t != s).then_some(s);
        Self {
            bins: (teacher.edm.bins != student.edm.bins).then_some(student.edm.bins),
            dsm_weight: changed(teacher.distill.dsm_weight, student.distill.dsm_weight),
            dropout: changed(teacher.distill.dropout, student.distill.dropout),
            eval_ema: student.distill.eval_ema && !teacher.distill.eval_ema,
        }
    }

    /// As `policy distill` options, each with a leading space ("" for none).
    pub fn cli_args(&self) -> String {
        let mut args = String::new();
        if let Some(b) = self.bins {
            args += &format!(" --bins {b}");
        }
        if let Some(w) = self.dsm_weight {
            args += &format!(" --dsm-weight {w:?}");
        }
        if let Some(p) = self.dropout {
            args += &format!(" --dropout {p:?}");
        }
        if self.eval_ema {
            args += " --ema";
        }
        args
    }
}
