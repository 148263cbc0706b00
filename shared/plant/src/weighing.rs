//! The one weighing rule of a cycle (DESIGN §9, thesis §3.2): once the bucket has dug,
//! the payload is what it holds the first time the tip is [`WEIGH_HEIGHT_M`] above the
//! ground as it is then. Every way of measuring a cycle uses it — the plant's truth
//! ([`crate::open_loop::CycleMeter`]), the ground-truth channel of a run, the expert
//! demonstrations and their segmentation from estimated states — so that their payloads
//! and cycle times mean the same. What counts as having dug is the caller's to say: each
//! input knows it differently (the plant's cut depth, a contact force on the channel, the
//! estimated tip below the scanned ground).

/// Height of the tip above the ground at which the payload is weighed (m; thesis §3.2,
/// DESIGN §8).
pub const WEIGH_HEIGHT_M: f64 = 0.5;

/// The weighing of one cycle: feed it sample after sample; it keeps the first sample's
/// value taken at the weighing height after digging.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weighing<T> {
    dug: bool,
    weighed: Option<T>,
}

impl<T: Copy> Default for Weighing<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Copy> Weighing<T> {
    /// A cycle that has not dug yet.
    pub const fn new() -> Self {
        Self {
            dug: false,
            weighed: None,
        }
    }

    /// One sample: whether the bucket digs in it, the tip's height above the ground (m),
    /// and what to keep if this is the weighing (payload, time, …). Returns true from
    /// the weighing on.
    pub fn sample(&mut self, digs: bool, height_m: f64, value: impl FnOnce() -> T) -> bool {
        self.dug |= digs;
        if self.dug && self.weighed.is_none() && height_m >= WEIGH_HEIGHT_M {
            self.weighed = Some(value());
        }
        self.weighed.is_some()
    }

    /// Weighs now if it has not been (a cycle out of time: what is in the bucket counts).
    pub fn force(&mut self, value: impl FnOnce() -> T) {
        if self.weighed.is_none() {
            self.weighed = Some(value());
        }
    }

    /// The bucket has dug in some sample so far.
    pub fn has_dug(&self) -> bool {
        self.dug
    }

    /// What was kept at the weighing.
    pub fn weighed(&self) -> Option<T> {
        self.weighed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weighs_the_first_sample_high_enough_after_digging() {
        let mut w = Weighing::new();
        // High before digging (the approach) does not count.
        assert!(!w.sample(false, 0.8, || 1));
        assert!(!w.sample(true, -0.2, || 2));
        assert!(!w.sample(false, 0.49, || 3));
        assert!(w.sample(false, 0.5, || 4));
        assert!(w.sample(false, 0.9, || 5));
        assert_eq!(w.weighed(), Some(4));
    }

    #[test]
    fn a_cycle_out_of_time_is_weighed_once() {
        let mut w = Weighing::new();
        w.sample(true, 0.1, || 1);
        w.force(|| 7);
        w.force(|| 8);
        assert_eq!(w.weighed(), Some(7));
        assert!(w.has_dug());
    }
}
