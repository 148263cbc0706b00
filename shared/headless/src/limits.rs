//! The force − pattern error split by where the machine was: near one of its limits
//! (the true load using most of the lift, drag or relief-stall capacity, or shortly
//! before or after it did) or clear of them. Near a limit the pattern may ask more than
//! the machine can give, or the soil may push more than the pattern while the
//! hydraulics unload it; clear of them the force is the modulation's to shape. The
//! split tells which of the two an RMS is made of (issue 14's "which physical limit").

/// The share of a limit's capacity from which the machine counts as near it (estimate:
/// the reflex's release level, config/control.toml `[reflex] release`).
pub const NEAR_LIMIT_UTILISATION: f64 = 0.8;

/// How long before and after a sample near a limit the error still counts as the
/// limit's (s): the hydraulics' response to a strike, issue 14's 150 ms.
pub const NEAR_LIMIT_WINDOW_S: f64 = 0.15;

/// One sample of the dig: the force's error against the pattern, the pattern's sd, and
/// the largest of the true load's lift, drag and stall ratios.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    error_n: f64,
    sd_n: f64,
    utilisation: f64,
}

/// The dig's samples, split once the cycle is over ([`LimitSplit::finish`]).
#[derive(Debug, Clone, Default)]
pub struct LimitSplit {
    samples: Vec<Sample>,
}

/// What [`LimitSplit::finish`] found.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LimitShares {
    /// RMS of estimate − pattern over the samples clear of the limits (None: no sample
    /// was).
    pub force_rmse_clear_n: Option<f64>,
    /// RMS of the pattern's sd over the same samples.
    pub pattern_sd_clear_rms_n: Option<f64>,
    /// Share of the dig's samples near a limit.
    pub near_limits_share: f64,
    /// Share of the dig's squared error in those samples.
    pub near_limits_error_share: f64,
}

impl LimitSplit {
    /// Adds one dig sample (one per step, in order).
    pub fn push(&mut self, error_n: f64, sd_n: f64, utilisation: f64) {
        self.samples.push(Sample {
            error_n,
            sd_n,
            utilisation,
        });
    }

    /// The split, for samples `step_s` apart: a sample is near the limits when one within
    /// [`NEAR_LIMIT_WINDOW_S`] of it (either side) reached [`NEAR_LIMIT_UTILISATION`].
    pub fn finish(&self, step_s: f64) -> LimitShares {
        let n = self.samples.len();
        let reach = (NEAR_LIMIT_WINDOW_S / step_s).round() as usize;
        // Near: a sample at the limits at most `reach` samples before or after.
        let at_limit: Vec<bool> = self
            .samples
            .iter()
            .map(|s| s.utilisation >= NEAR_LIMIT_UTILISATION)
            .collect();
        let mut near = vec![false; n];
        let mut last: Option<usize> = None;
        for i in 0..n {
            if at_limit[i] {
                last = Some(i);
            }
            near[i] = last.is_some_and(|j| i - j <= reach);
        }
        let mut next: Option<usize> = None;
        for i in (0..n).rev() {
            if at_limit[i] {
                next = Some(i);
            }
            near[i] |= next.is_some_and(|j| j - i <= reach);
        }
        // Summed in step order, as the whole dig's RMS is (a cut clear of its limits
        // gives that RMS to the bit).
        let (mut clear_sq, mut clear_sd_sq, mut clear_n) = (0.0, 0.0, 0usize);
        let (mut near_sq, mut all_sq, mut near_n) = (0.0, 0.0, 0usize);
        for (s, &near) in self.samples.iter().zip(&near) {
            let sq = s.error_n * s.error_n;
            all_sq += sq;
            if near {
                near_sq += sq;
                near_n += 1;
            } else {
                clear_sq += sq;
                clear_sd_sq += s.sd_n * s.sd_n;
                clear_n += 1;
            }
        }
        let rms = |sum: f64| (clear_n > 0).then(|| (sum / clear_n as f64).sqrt());
        LimitShares {
            force_rmse_clear_n: rms(clear_sq),
            pattern_sd_clear_rms_n: rms(clear_sd_sq),
            near_limits_share: if n > 0 { near_n as f64 / n as f64 } else { 0.0 },
            near_limits_error_share: if all_sq > 0.0 { near_sq / all_sq } else { 0.0 },
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn errors_around_a_limit_count_as_the_limits_and_the_rest_as_clear() {
        let mut split = LimitSplit::default();
        // 1 s at 1 kHz: 10 kN of error everywhere but 100 kN for 20 ms at the limit.
        for k in 0..1000 {
            let at = (500..520).contains(&k);
            split.push(
                if at { 100e3 } else { 10e3 },
                20e3,
                if at { 0.9 } else { 0.3 },
            );
        }
        let s = split.finish(1e-3);
        // The window: 150 samples either side of the 20 at the limit.
        let near = 20 + 2 * 150;
        assert!((s.near_limits_share - near as f64 / 1000.0).abs() < 1e-12);
        assert!((s.force_rmse_clear_n.unwrap() - 10e3).abs() < 1e-6);
        assert!((s.pattern_sd_clear_rms_n.unwrap() - 20e3).abs() < 1e-6);
        let near_sq = 20.0 * 100e3f64.powi(2) + 300.0 * 10e3f64.powi(2);
        let all_sq = near_sq + 680.0 * 10e3f64.powi(2);
        assert!((s.near_limits_error_share - near_sq / all_sq).abs() < 1e-12);
    }

    #[test]
    fn a_cut_clear_of_its_limits_is_all_clear_and_one_always_near_has_no_clear_rms() {
        let mut clear = LimitSplit::default();
        let mut near = LimitSplit::default();
        for _ in 0..100 {
            clear.push(5e3, 20e3, NEAR_LIMIT_UTILISATION - 1e-9);
            near.push(5e3, 20e3, NEAR_LIMIT_UTILISATION);
        }
        let c = clear.finish(1e-3);
        assert_eq!(c.near_limits_share, 0.0);
        assert_eq!(c.near_limits_error_share, 0.0);
        assert!((c.force_rmse_clear_n.unwrap() - 5e3).abs() < 1e-9);
        let n = near.finish(1e-3);
        assert_eq!(n.near_limits_share, 1.0);
        assert_eq!(n.force_rmse_clear_n, None);
        let empty = LimitSplit::default().finish(1e-3);
        assert_eq!(empty.near_limits_share, 0.0);
        assert_eq!(empty.force_rmse_clear_n, None);
    }
}
