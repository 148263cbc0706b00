//! Between two digging cycles: the load carried to the truck and poured, and the empty
//! bucket brought to the next plan's start. Joint-space moves with a minimum-jerk time
//! law; no force modulation (the bucket is out of the ground).

use exc_model::TipPose;
use nalgebra::Vector3;
use serde::Deserialize;

/// A tip pose in the configuration (machine frame).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    /// Forward of the boom foot (m).
    pub x_m: f64,
    /// Above the boom foot (m).
    pub z_m: f64,
    /// Bucket pin → tip direction (rad).
    pub phi_rad: f64,
}

impl PoseConfig {
    /// As a kinematics pose.
    pub fn pose(&self) -> TipPose {
        TipPose::new(self.x_m, self.z_m, self.phi_rad)
    }
}

/// The `[transfer]` table of `config/control.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransferConfig {
    /// Where the bucket pours: over the truck, opening down.
    pub dump_tip: PoseConfig,
    /// The bucket joint while the load is carried (curled: the opening up), rad.
    pub carry_bucket_rad: f64,
    /// From the plan's end to the dump pose's boom and arm, bucket curled (s).
    pub raise_s: f64,
    /// Opening the bucket to the dump pose (s).
    pub open_s: f64,
    /// Held open over the truck (s).
    pub pour_s: f64,
    /// From wherever the bucket is to the next plan's start (s).
    pub return_s: f64,
    /// The machine is where a move put it when its largest joint difference is below
    /// this (rad): a plan starting this close starts at once, the pour's time and the
    /// plan after a return start counting only once the joints have arrived.
    pub arrive_tolerance_rad: f64,
}

/// Longest wait for the joints to arrive after a move's reference has (s); then the
/// transfer goes on regardless (estimate: the slowest joint lags its reference by ≈ 2.5 s
/// at full flow, shared/plant's servo).
pub const MAX_SETTLE_S: f64 = 3.0;

impl TransferConfig {
    pub(crate) fn validate(&self) -> Result<(), String> {
        for (key, v) in [
            ("transfer.raise_s", self.raise_s),
            ("transfer.open_s", self.open_s),
            ("transfer.pour_s", self.pour_s),
            ("transfer.return_s", self.return_s),
        ] {
            if !(v.is_finite() && (0.05..=60.0).contains(&v)) {
                return Err(format!("`{key}` = {v} must be in [0.05, 60] s"));
            }
        }
        let t = self.arrive_tolerance_rad;
        if !(t.is_finite() && (0.001..=0.5).contains(&t)) {
            return Err(format!(
                "`transfer.arrive_tolerance_rad` = {t} must be in [0.001, 0.5]"
            ));
        }
        let d = self.dump_tip;
        if ![d.x_m, d.z_m, d.phi_rad, self.carry_bucket_rad]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(
                "`transfer.dump_tip` and `transfer.carry_bucket_rad` must be finite".into(),
            );
        }
        Ok(())
    }
}

/// A joint-space move from `from` to `to` over `duration_s`: the quintic that leaves
/// `from` at a given rate with zero acceleration and arrives at rest (zero velocity and
/// acceleration); from rest it is the minimum-jerk 10s³ − 15s⁴ + 6s⁵.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct JointMove {
    from: Vector3<f64>,
    to: Vector3<f64>,
    /// Coefficients of t, t³, t⁴, t⁵ per joint (the t² term is 0).
    coefficients: [Vector3<f64>; 4],
    duration_s: f64,
    elapsed_s: f64,
}

impl JointMove {
    /// From rest at `from` to rest at `to`.
    pub(crate) fn new(from: Vector3<f64>, to: Vector3<f64>, duration_s: f64) -> Self {
        Self::leaving_at(from, Vector3::zeros(), to, duration_s)
    }

    /// Leaving `from` at `rate` (rad/s), so that a reference in motion continues smoothly.
    /// A joint moving away from its target leaves from rest instead: continuing would
    /// overshoot (into its end stop, for a bucket still curling at a plan's end).
    pub(crate) fn leaving_at(
        from: Vector3<f64>,
        rate: Vector3<f64>,
        to: Vector3<f64>,
        duration_s: f64,
    ) -> Self {
        let t = duration_s;
        let d = to - from;
        let rate = rate.zip_map(&d, |r, d| if r * d > 0.0 { r } else { 0.0 });
        let coefficients = [
            rate,
            (20.0 * d - 12.0 * rate * t) / (2.0 * t.powi(3)),
            (-30.0 * d + 16.0 * rate * t) / (2.0 * t.powi(4)),
            (12.0 * d - 6.0 * rate * t) / (2.0 * t.powi(5)),
        ];
        Self {
            from,
            to,
            coefficients,
            duration_s,
            elapsed_s: 0.0,
        }
    }

    /// Advances by `dt_s` and returns the reference.
    pub(crate) fn step(&mut self, dt_s: f64) -> Vector3<f64> {
        self.elapsed_s = (self.elapsed_s + dt_s).min(self.duration_s);
        if self.done() {
            return self.to;
        }
        let t = self.elapsed_s;
        let [c1, c3, c4, c5] = self.coefficients;
        self.from + c1 * t + c3 * t.powi(3) + c4 * t.powi(4) + c5 * t.powi(5)
    }

    /// At the end (to rounding: a 2 s move of 1 ms steps ends on its 2000th).
    pub(crate) fn done(&self) -> bool {
        self.elapsed_s >= self.duration_s * (1.0 - 1e-9)
    }

    pub(crate) fn target(&self) -> Vector3<f64> {
        self.to
    }
}

/// Where the transfer is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Stage {
    /// Raising with the bucket curled.
    Raise(JointMove),
    /// Opening the bucket over the truck.
    Open(JointMove),
    /// Holding open, `left_s` of pouring to go once the bucket is there (`waited_s` for it).
    Pour {
        at: Vector3<f64>,
        left_s: f64,
        waited_s: f64,
    },
    /// Over the truck, waiting for the next plan.
    Done { at: Vector3<f64> },
    /// To the next plan's start; after the reference, `waited_s` for the joints.
    Return { to: JointMove, waited_s: f64 },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_move_starts_and_ends_at_rest_on_its_ends() {
        let from = Vector3::new(0.1, -1.0, -2.0);
        let to = Vector3::new(0.6, -1.2, -0.3);
        let mut m = JointMove::new(from, to, 2.0);
        let dt = 1e-3;
        let first = m.step(dt);
        // Minimum jerk: the first millisecond moves by ~10 (dt/T)³ of the distance.
        assert!((first - from).norm() < 1e-6, "{first}");
        let mut last = first;
        let mut steps = 1;
        while !m.done() {
            last = m.step(dt);
            steps += 1;
        }
        assert_eq!(steps, 2000);
        assert_eq!(last, to);
        // Halfway is halfway.
        let mut half = JointMove::new(from, to, 2.0);
        let mid = half.step(1.0);
        assert!((mid - (from + to) / 2.0).norm() < 1e-12);
    }

    #[test]
    fn a_move_leaving_at_a_rate_continues_it_and_still_arrives_at_rest() {
        let from = Vector3::new(0.1, -1.0, -2.0);
        let to = Vector3::new(0.6, -1.2, -0.3);
        let rate = Vector3::new(0.2, -0.1, 0.3);
        let mut m = JointMove::leaving_at(from, rate, to, 3.0);
        let dt = 1e-3;
        let a = m.step(dt);
        let b = m.step(dt);
        assert!(
            ((a - from) / dt - rate).amax() < 1e-3,
            "{}",
            (a - from) / dt
        );
        assert!(((b - a) / dt - rate).amax() < 2e-3);
        let mut last = (b, a);
        while !m.done() {
            last = (m.step(dt), last.0);
        }
        assert_eq!(last.0, to);
        assert!(((last.0 - last.1) / dt).amax() < 1e-3, "arrives at rest");
        // A joint whose rate points away from its target does not overshoot.
        let away = Vector3::new(0.0, 0.0, 0.3);
        let mut m = JointMove::leaving_at(from, away, to, 3.0);
        let mut lowest = f64::INFINITY;
        while !m.done() {
            lowest = lowest.min(m.step(dt)[2]);
        }
        assert!(lowest >= from[2] - 1e-12, "{lowest}");
    }
}
