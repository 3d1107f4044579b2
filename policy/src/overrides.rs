//! Departures of a student's policy config from its teacher's (`policy distill --bins/--dsm-weight/--dropout/
//! --ema/--objective`): applied before distillation, recovered from the two checkpoints for the comparison report.

use anyhow::{bail, Result};

use crate::config::PolicyConfig;
use crate::ctm::Objective;

/// Departures of a student from its teacher's config (for ablations); the student's checkpoint records them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StudentOverrides {
    /// Karras bins N of the student's mesh.
    pub bins: Option<usize>,
    /// Weight of the DSM term (docs/spec/policy.md 3.6, beta of the paper's Eq. 8; 1 by default, 0 switches it off).
    pub dsm_weight: Option<f64>,
    /// Dropout probability at every residual block of the student (`DistillConfig::dropout`).
    pub dropout: Option<f64>,
    /// Deploy the EMA of the student's weights (`DistillConfig::eval_ema`).
    pub eval_ema: bool,
    /// The consistency objective (`docs/spec/policy.md`: CTM-local by default; plain consistency distillation trains
    /// only the jumps to sigma_min, the only ones the samplers take).
    pub objective: Option<Objective>,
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
        if let Some(o) = self.objective {
            config.distill.objective = o;
        }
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
            objective: (teacher.distill.objective != student.distill.objective)
                .then_some(student.distill.objective),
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
        if let Some(o) = self.objective {
            let name = clap::ValueEnum::to_possible_value(&o).expect("every objective has a name");
            args += &format!(" --objective {}", name.get_name());
        }
        args
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_survive_the_round_trip_to_the_command_line() {
        let teacher = PolicyConfig::preset("tiny").unwrap();
        let overrides = StudentOverrides {
            bins: Some(20),
            dsm_weight: Some(2.0),
            objective: Some(Objective::ConsistencyDistillation),
            ..Default::default()
        };
        let mut student = teacher.clone();
        overrides.apply(&mut student).unwrap();
        assert_eq!(
            student.distill.objective,
            Objective::ConsistencyDistillation
        );
        let recovered = StudentOverrides::between(&teacher, &student);
        assert_eq!(recovered, overrides);
        assert_eq!(
            recovered.cli_args(),
            " --bins 20 --dsm-weight 2.0 --objective consistency-distillation"
        );
        // The teacher's own objective is no departure.
        assert_eq!(StudentOverrides::between(&teacher, &teacher).cli_args(), "");
    }
}
