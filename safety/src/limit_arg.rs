//! A safety limit from the command line (`--max-step-m`, `--dt`, ...): a positive, finite number. NaN
//! compares false with everything, so a check `step > limit` against it never refuses: taken as given,
//! `--max-step-m nan` would turn the check off without a word.

/// The clap value parser of every daemon limit.
pub fn positive_finite(text: &str) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|e| format!("`{text}` is not a number: {e}"))?;
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(format!(
            "`{text}`: a limit must be a positive, finite number"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_positive_finite_limits_are_taken() {
        assert_eq!(positive_finite("0.5"), Ok(0.5));
        for bad in ["nan", "NaN", "inf", "-inf", "0", "-1", "", "x"] {
            assert!(positive_finite(bad).is_err(), "{bad:?} taken");
        }
    }
}
