//! The bounded predictive wait (DESIGN §2): on a stream whose next sample time is known
//! (a 1 kHz state or command), sleep until shortly before it, then poll for at most a
//! configured window, then block as always. It saves the wake-up latency of the event
//! path (a sleeping thread woken by the sample: 20–90 µs on this machine) at the cost of
//! the polling, which `exc bench loop` measures.
//!
//! [`ArrivalPredictor`] is the pure part: it learns the stream's schedule from arrival
//! times (an early arrival re-anchors it at once; a late one — the receiver woke late —
//! pulls it only slowly), and says when to wake for the next sample.

use std::time::Duration;

use crate::BusError;

/// Settings of a predictive wait on one input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PredictiveWait {
    /// The input's period (its sample rate's inverse).
    pub period: Duration,
    /// How long before the predicted arrival the loop wakes (covers the timer's own
    /// wake-up latency).
    pub lead: Duration,
    /// The longest the loop polls after waking before it blocks again (from the wake,
    /// so `window - lead` is the lateness still caught by polling).
    pub window: Duration,
}

impl PredictiveWait {
    /// Checks the settings: a positive period, a lead within the window, a window within
    /// half a period (polling longer than that is busy waiting, not prediction).
    pub fn new(period: Duration, lead: Duration, window: Duration) -> Result<Self, BusError> {
        Self::check(period, lead, window)
            .map_err(|why| BusError::Setting(format!("predictive wait: {why}")))
    }

    fn check(period: Duration, lead: Duration, window: Duration) -> Result<Self, String> {
        if period.is_zero() {
            return Err("the period must be positive".into());
        }
        if lead > window {
            return Err(format!(
                "the lead ({} µs) must not exceed the window ({} µs)",
                lead.as_micros(),
                window.as_micros()
            ));
        }
        if window.is_zero() || window > period / 2 {
            return Err(format!(
                "the window ({} µs) must be in (0, {} µs], half the period",
                window.as_micros(),
                (period / 2).as_micros()
            ));
        }
        Ok(Self {
            period,
            lead,
            window,
        })
    }
}

impl PredictiveWait {
    /// From a command-line value `LEAD_US/WINDOW_US` (e.g. `80/250`) on a stream of
    /// `period`; the error names the value and what is wrong with it.
    pub fn parse_us(text: &str, period: Duration) -> Result<Self, BusError> {
        let bad = |why: &str| {
            BusError::Setting(format!(
                "predictive wait {text:?}: {why} (expected LEAD_US/WINDOW_US, e.g. 80/250)"
            ))
        };
        let (lead, window) = text.split_once('/').ok_or_else(|| bad("no '/'"))?;
        let us = |part: &str| {
            part.trim()
                .parse::<u64>()
                .map(Duration::from_micros)
                .map_err(|_| bad(&format!("{part:?} is not a whole number of µs")))
        };
        Self::check(period, us(lead)?, us(window)?).map_err(|why| bad(&why))
    }
}

/// `LEAD_US/WINDOW_US` on a 1 kHz stream (the machine state and joint command channels),
/// as the processes' `--predictive-wait` takes it.
impl std::str::FromStr for PredictiveWait {
    type Err = BusError;

    fn from_str(text: &str) -> Result<Self, BusError> {
        Self::parse_us(text, Duration::from_millis(1))
    }
}

/// `LEAD_US/WINDOW_US`, as [`PredictiveWait::from_str`](std::str::FromStr) reads it.
impl std::fmt::Display for PredictiveWait {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.lead.as_micros(), self.window.as_micros())
    }
}

/// How fast a late arrival pulls the expected schedule later (a fraction per sample): a
/// clock drifting against ours is followed, one late wake-up barely moves it.
const LATE_PULL: u64 = 16;
/// After this many periods without a sample the input counts as silent: no more wakes
/// are planned (no polling for a stream that stopped) until it comes back.
const SILENT_PERIODS: u64 = 4;

/// One planned wake (ns on the clock of the arrivals).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlannedWake {
    /// When to wake and start polling.
    pub wake_ns: u64,
    /// The expected arrival.
    pub arrival_ns: u64,
    /// When to give up polling and block.
    pub until_ns: u64,
}

/// The expected schedule of a periodic input, learned from its arrivals (ns, any
/// monotonic clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArrivalPredictor {
    wait: PredictiveWait,
    /// Expected arrival of the last sample seen.
    expected_ns: Option<u64>,
    /// The arrival last polled for (caught or not): not polled for again.
    polled_ns: Option<u64>,
}

impl ArrivalPredictor {
    /// Knows nothing yet: waits for a first arrival.
    pub fn new(wait: PredictiveWait) -> Self {
        Self {
            wait,
            expected_ns: None,
            polled_ns: None,
        }
    }

    /// The settings.
    pub fn wait(&self) -> PredictiveWait {
        self.wait
    }

    /// A sample arrived at `arrival_ns`.
    pub fn observe(&mut self, arrival_ns: u64) {
        let period = self.wait.period.as_nanos() as u64;
        let Some(expected) = self.expected_ns else {
            self.expected_ns = Some(arrival_ns);
            return;
        };
        // The scheduled arrival nearest to this one (samples may have been lost).
        let slot = if arrival_ns >= expected {
            expected + (arrival_ns - expected + period / 2) / period * period
        } else {
            expected.saturating_sub((expected - arrival_ns + period / 2) / period * period)
        };
        self.expected_ns = Some(if arrival_ns <= slot {
            arrival_ns
        } else {
            slot + (arrival_ns - slot) / LATE_PULL
        });
    }

    /// The wake for the next sample whose polling window has not closed at `now_ns`;
    /// the same until [`Self::polled`] is told of it or its window closes. None before
    /// the first arrival and while the input is silent.
    pub fn plan(&self, now_ns: u64) -> Option<PlannedWake> {
        let expected = self.expected_ns?;
        let period = self.wait.period.as_nanos() as u64;
        let (lead, window) = (
            self.wait.lead.as_nanos() as u64,
            self.wait.window.as_nanos() as u64,
        );
        let mut next = expected + period;
        if let Some(polled) = self.polled_ns
            && polled >= next
        {
            next = polled + period;
        }
        let closes = next - lead + window;
        if now_ns > closes {
            next += (now_ns - closes).div_ceil(period) * period;
        }
        (next <= expected + SILENT_PERIODS * period).then_some(PlannedWake {
            wake_ns: next - lead,
            arrival_ns: next,
            until_ns: next - lead + window,
        })
    }

    /// The loop polled for the sample expected at `arrival_ns`.
    pub fn polled(&mut self, arrival_ns: u64) {
        self.polled_ns = Some(arrival_ns);
    }
}

/// What the predictive wait did over a loop's life.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PredictionStats {
    /// Samples caught by polling.
    pub caught: u64,
    /// Windows that closed without the sample (the loop then blocked).
    pub missed: u64,
    /// Time spent polling (ns).
    pub polled_ns: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const US: u64 = 1_000;

    fn predictor() -> ArrivalPredictor {
        let wait = PredictiveWait::new(
            Duration::from_millis(1),
            Duration::from_micros(50),
            Duration::from_micros(200),
        )
        .unwrap();
        ArrivalPredictor::new(wait)
    }

    #[test]
    fn wakes_a_lead_before_the_next_scheduled_arrival() {
        let mut p = predictor();
        assert_eq!(p.plan(0), None, "nothing is known before a first sample");
        p.observe(10 * MS);
        let planned = p.plan(10 * MS + 5 * US).unwrap();
        assert_eq!(
            planned,
            PlannedWake {
                wake_ns: 11 * MS - 50 * US,
                arrival_ns: 11 * MS,
                until_ns: 11 * MS + 150 * US
            }
        );
        // Other wake-ups before it (heartbeats, plans) plan the same wake.
        assert_eq!(p.plan(10 * MS + 600 * US), Some(planned));
    }

    #[test]
    fn an_early_sample_reanchors_a_late_one_pulls_slowly() {
        let mut p = predictor();
        p.observe(10 * MS + 80 * US); // the first was seen late (an event wake-up)
        p.observe(11 * MS + 2 * US); // caught by polling: the schedule is earlier
        assert_eq!(
            p.plan(11 * MS + 10 * US).unwrap().arrival_ns,
            12 * MS + 2 * US
        );
        p.observe(12 * MS + 162 * US); // one late wake-up
        let next = p.plan(12 * MS + 170 * US).unwrap().arrival_ns;
        assert_eq!(next, 13 * MS + 2 * US + 10 * US, "moved by 1/16 of 160 µs");
    }

    #[test]
    fn a_sample_polled_for_is_not_polled_for_twice_and_silence_stops_the_polling() {
        let mut p = predictor();
        p.observe(10 * MS);
        assert_eq!(p.plan(10 * MS + 900 * US).unwrap().arrival_ns, 11 * MS);
        // The window closed without the sample.
        p.polled(11 * MS);
        assert_eq!(p.plan(11 * MS + 150 * US).unwrap().arrival_ns, 12 * MS);
        // A window that closed while the loop was busy elsewhere is skipped.
        assert_eq!(p.plan(12 * MS + 151 * US).unwrap().arrival_ns, 13 * MS);
        // Four periods without a sample: the input is silent, nothing is planned.
        assert_eq!(p.plan(13 * MS + 500 * US).unwrap().arrival_ns, 14 * MS);
        assert_eq!(p.plan(14 * MS + 500 * US), None);
        // It comes back: the schedule follows it again.
        p.observe(16 * MS - 3 * US);
        assert_eq!(p.plan(16 * MS).unwrap().arrival_ns, 17 * MS - 3 * US);
    }

    #[test]
    fn settings_are_checked() {
        let ms = Duration::from_millis(1);
        let us = Duration::from_micros;
        assert!(PredictiveWait::new(Duration::ZERO, us(10), us(20)).is_err());
        let e = PredictiveWait::new(ms, us(300), us(200)).unwrap_err();
        assert!(e.to_string().contains("lead (300 µs)"), "{e}");
        assert!(PredictiveWait::new(ms, us(10), us(600)).is_err());
        assert!(PredictiveWait::new(ms, us(10), Duration::ZERO).is_err());
        assert!(PredictiveWait::new(ms, us(0), us(500)).is_ok());
        let parsed = PredictiveWait::parse_us("80/250", ms).unwrap();
        assert_eq!((parsed.lead, parsed.window), (us(80), us(250)));
        assert_eq!(
            parsed.to_string().parse::<PredictiveWait>().unwrap(),
            parsed
        );
        for bad in ["80", "x/250", "80/-1", "300/200", "80/900"] {
            let e = PredictiveWait::parse_us(bad, ms).unwrap_err().to_string();
            assert!(e.contains(&format!("{bad:?}")), "{e}");
        }
    }
}
