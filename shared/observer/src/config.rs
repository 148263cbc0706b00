//! Typed, validated configuration of the momentum observer.

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

use crate::ObserverError;

/// Keys of the per-joint bandwidths, for error messages (`bandwidth_hz[0]` is the boom).
const BANDWIDTH_KEYS: [&str; 3] = ["bandwidth_hz[0]", "bandwidth_hz[1]", "bandwidth_hz[2]"];

/// Gains and thresholds of the observer, read from the controller's TOML section.
///
/// Every key is required when parsed; unknown keys are refused. [`ObserverConfig::default`]
/// holds the reference values (20 Hz on every joint at 1 kHz).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObserverConfig {
    /// Bandwidth of each joint's first-order estimate `[boom, arm, bucket]` (Hz, > 0);
    /// the gain is K_O = 2π f (s⁻¹) and must satisfy 0 < K_O `step_s` < 2 (DESIGN §4:
    /// 20 Hz → K_O ≈ 126 s⁻¹, K_O T ≈ 0.126 at 1 kHz; f < 318 Hz at 1 kHz).
    pub bandwidth_hz: [f64; 3],
    /// Sample period T of the controller loop, one [`crate::MomentumObserver::step`] per
    /// sample (s, (0, 0.1]; 0.001 at 1 kHz).
    pub step_s: f64,
    /// Below this |det J| (m²) the tip wrench is computed by damped least squares and
    /// flagged `near_singular` ((0, 100]; det J = L_boom L_arm sin θ_arm, 20.6 m² at most
    /// for the reference machine; the reference 2.0 m² is ≈ 5.6° from a straight or
    /// folded arm, outside the joint limits, where |det J| ≥ 8.8 m²).
    pub singular_det_m2: f64,
    /// Damping λ₀ of the least squares at an exactly singular Jacobian (m, (0, 10]); it
    /// fades to zero as |det J| rises to `singular_det_m2`, so the wrench is continuous.
    pub singular_damping_m: f64,
    /// Bandwidth (Hz, [0, 500]; 0 = off) of a first-order low-pass on the *published*
    /// estimate. The residual itself stays unfiltered (it feeds the observer's integral),
    /// but it carries the joint-rate noise straight through: r holds K_O M θ̇, so a gyro's
    /// white noise σ appears as ≈ K_O M σ (tens of kN at the tip for a 2 mrad/s gyro on a
    /// boom). A second pole at f divides that white noise by ≈ √(π f T)⁻¹ and adds a lag of
    /// 1/(2π f).
    pub output_lowpass_hz: f64,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            bandwidth_hz: [20.0; 3],
            step_s: 0.001,
            singular_det_m2: 2.0,
            singular_damping_m: 0.5,
            output_lowpass_hz: 0.0,
        }
    }
}

impl ObserverConfig {
    /// Checks every value; the error names the key at fault.
    pub fn validate(&self) -> Result<(), ObserverError> {
        let range = |key: &'static str, value: f64, lo: f64, hi: f64, allowed: &'static str| {
            if value.is_finite() && value > lo && value <= hi {
                Ok(())
            } else {
                Err(ObserverError::Config {
                    key,
                    value,
                    allowed,
                })
            }
        };
        range("step_s", self.step_s, 0.0, 0.1, "(0, 0.1] s")?;
        range(
            "singular_det_m2",
            self.singular_det_m2,
            0.0,
            100.0,
            "(0, 100] m²",
        )?;
        range(
            "singular_damping_m",
            self.singular_damping_m,
            0.0,
            10.0,
            "(0, 10] m",
        )?;
        if !(self.output_lowpass_hz.is_finite() && (0.0..=500.0).contains(&self.output_lowpass_hz))
        {
            return Err(ObserverError::Config {
                key: "output_lowpass_hz",
                value: self.output_lowpass_hz,
                allowed: "[0, 500] Hz (0 = off)",
            });
        }
        for (key, &f) in BANDWIDTH_KEYS.iter().zip(&self.bandwidth_hz) {
            range(key, f, 0.0, f64::MAX, "> 0 Hz")?;
            let k_o_t = TAU * f * self.step_s;
            if k_o_t >= 2.0 {
                return Err(ObserverError::Unstable {
                    key,
                    bandwidth_hz: f,
                    step_s: self.step_s,
                    k_o_t,
                });
            }
        }
        Ok(())
    }

    /// The observer gain K_O = 2π f per joint (s⁻¹).
    pub fn gain_per_s(&self) -> [f64; 3] {
        self.bandwidth_hz.map(|f| TAU * f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_values_are_valid_and_give_the_design_gain() {
        let c = ObserverConfig::default();
        c.validate().expect("reference config");
        // DESIGN §4: 20 Hz → ≈ 126 s⁻¹.
        assert!((c.gain_per_s()[1] - 125.66).abs() < 0.01);
    }

    #[test]
    fn unstable_or_non_positive_gains_are_refused_with_the_key() {
        // K_O T = 2π · 320 Hz · 1 ms = 2.01 ≥ 2.
        let mut c = ObserverConfig::default();
        c.bandwidth_hz[1] = 320.0;
        let e = c.validate().expect_err("K_O T ≥ 2");
        assert_eq!(e.key(), Some("bandwidth_hz[1]"));
        assert!(e.to_string().contains("bandwidth_hz[1]"), "{e}");
        assert!(matches!(e, ObserverError::Unstable { k_o_t, .. } if k_o_t > 2.0));
        // Just below the bound is accepted (K_O T = 1.997).
        c.bandwidth_hz[1] = 317.8;
        c.validate().expect("K_O T < 2");
        for bad in [0.0, -5.0, f64::NAN, f64::INFINITY] {
            let mut c = ObserverConfig::default();
            c.bandwidth_hz[2] = bad;
            let e = c.validate().expect_err("K_O T ≤ 0 or not finite");
            assert_eq!(e.key(), Some("bandwidth_hz[2]"), "{bad}");
        }
        // The same bandwidth becomes unstable at a longer period.
        let c = ObserverConfig {
            step_s: 0.02,
            ..ObserverConfig::default()
        };
        assert_eq!(
            c.validate().expect_err("2π 20 Hz 20 ms = 2.5").key(),
            Some("bandwidth_hz[0]")
        );
        for (key, c) in [
            (
                "step_s",
                ObserverConfig {
                    step_s: 0.0,
                    ..ObserverConfig::default()
                },
            ),
            (
                "singular_det_m2",
                ObserverConfig {
                    singular_det_m2: f64::NAN,
                    ..ObserverConfig::default()
                },
            ),
            (
                "singular_damping_m",
                ObserverConfig {
                    singular_damping_m: -0.1,
                    ..ObserverConfig::default()
                },
            ),
        ] {
            assert_eq!(c.validate().expect_err(key).key(), Some(key));
        }
    }

    #[test]
    fn toml_parses_and_unknown_keys_are_refused() {
        let text = "bandwidth_hz = [10.0, 20.0, 40.0]\nstep_s = 0.001\n\
                    singular_det_m2 = 2.0\nsingular_damping_m = 0.5\noutput_lowpass_hz = 0.0\n";
        let ok: ObserverConfig = toml::from_str(text).expect("valid");
        assert_eq!(ok.bandwidth_hz, [10.0, 20.0, 40.0]);
        ok.validate().expect("valid values");
        let bad = toml::from_str::<ObserverConfig>(&format!("{text}k_o = 3.0\n"))
            .expect_err("unknown key");
        assert!(bad.to_string().contains("k_o"), "{bad}");
    }
}
