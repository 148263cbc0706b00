//! What the live view shares with the log: each channel's schema and each sample's JSON
//! as the recorder writes them, and the decimation that keeps a viewer from asking for
//! more than it can show.
//!
//! A viewer (`exc-foxglove`) must never slow the 1 kHz loop. It reads the bus like the
//! recorder (a subscriber never blocks a publisher: a full queue overwrites its oldest
//! samples and the loss is counted), and forwards each channel at most at a configured
//! rate ([`Decimator`]): a 1 kHz channel at 50 Hz is every 20th state, plenty for a plot,
//! and fifty times less for the viewer's network and the app to carry.

use std::collections::BTreeMap;

use exc_messages::Sample;
use exc_messages::channels::ChannelInfo;

use crate::schema::{encode_cloud, schema_for};

/// A channel's schema as the log has it: (schema name, schema encoding, schema bytes).
pub fn channel_schema(info: &ChannelInfo) -> (&'static str, &'static str, Vec<u8>) {
    schema_for(info.kind)
}

/// `sample` as the JSON the log holds, into `out` (cleared first).
pub fn encode_sample(sample: Sample<'_>, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
    out.clear();
    match sample {
        Sample::Message(message) => message.write_json(out),
        Sample::Cloud(cloud, points) => serde_json::to_writer(out, &encode_cloud(cloud, points)),
    }
}

/// `HOST:PORT` (an IPv6 host in brackets) as the live view binds it.
pub fn parse_bind(text: &str) -> Result<(String, u16), String> {
    text.rsplit_once(':')
        .and_then(|(host, port)| {
            let host = host.trim_start_matches('[').trim_end_matches(']');
            (!host.is_empty()).then_some((host.to_owned(), port.parse::<u16>().ok()?))
        })
        .ok_or_else(|| format!("{text:?}: expected HOST:PORT, e.g. 127.0.0.1:8765"))
}

/// Why a decimator cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("max rate {0} Hz: must be finite and in (0, 1000]")]
pub struct RateError(pub f64);

/// Forwards each channel at most every `1 / max_rate_hz` (by the arrival time the caller
/// gives, a wall clock), and counts what it forwarded and what it thinned out.
#[derive(Debug, Clone)]
pub struct Decimator {
    min_interval_ns: u64,
    channels: BTreeMap<&'static str, ChannelTally>,
}

/// One channel's counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ChannelTally {
    /// When the last forwarded sample arrived (ns).
    last_ns: Option<u64>,
    /// Samples forwarded.
    pub forwarded: u64,
    /// Samples thinned out by the rate limit.
    pub decimated: u64,
}

impl Decimator {
    /// A decimator to at most `max_rate_hz` per channel.
    pub fn new(max_rate_hz: f64) -> Result<Self, RateError> {
        if !(max_rate_hz.is_finite() && max_rate_hz > 0.0 && max_rate_hz <= 1000.0) {
            return Err(RateError(max_rate_hz));
        }
        Ok(Self {
            min_interval_ns: (1e9 / max_rate_hz).round() as u64,
            channels: BTreeMap::new(),
        })
    }

    /// Whether a sample of `channel` arriving at `now_ns` is forwarded: the first one is,
    /// then one each interval (a slower channel passes whole).
    pub fn admit(&mut self, channel: &'static str, now_ns: u64) -> bool {
        let tally = self.channels.entry(channel).or_default();
        let due = tally
            .last_ns
            .is_none_or(|last| now_ns.saturating_sub(last) >= self.min_interval_ns);
        if due {
            tally.last_ns = Some(now_ns);
            tally.forwarded += 1;
        } else {
            tally.decimated += 1;
        }
        due
    }

    /// Every channel's counts, by name.
    pub fn tallies(&self) -> &BTreeMap<&'static str, ChannelTally> {
        &self.channels
    }

    /// Samples forwarded and thinned out, over every channel.
    pub fn totals(&self) -> (u64, u64) {
        self.channels
            .values()
            .fold((0, 0), |(f, d), t| (f + t.forwarded, d + t.decimated))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exc_messages::channels;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_1khz_channel_is_thinned_to_the_rate_and_a_slow_one_passes_whole() {
        let mut d = Decimator::new(50.0).unwrap();
        let (fast, slow) = ("machine_state", "supervisor/status");
        let mut forwarded = 0;
        for k in 0..1000u64 {
            forwarded += u64::from(d.admit(fast, k * MS));
            if k % 100 == 0 {
                assert!(d.admit(slow, k * MS), "a 10 Hz channel passes");
            }
        }
        // One second of 1 kHz at 50 Hz: 50 forwarded, the rest counted as thinned.
        assert_eq!(forwarded, 50);
        assert_eq!(d.tallies()[fast].decimated, 950);
        assert_eq!(d.tallies()[slow].forwarded, 10);
        assert_eq!(d.tallies()[slow].decimated, 0);
    }

    #[test]
    fn bind_addresses_are_host_and_port() {
        assert_eq!(parse_bind("127.0.0.1:8765"), Ok(("127.0.0.1".into(), 8765)));
        assert_eq!(parse_bind("[::1]:0"), Ok(("::1".into(), 0)));
        for bad in ["8765", ":8765", "localhost:", "host:99999", "host:port"] {
            assert!(parse_bind(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn rates_it_cannot_mean_are_refused() {
        for rate in [0.0, -1.0, f64::NAN, f64::INFINITY, 1001.0] {
            assert!(Decimator::new(rate).is_err(), "{rate}");
        }
        assert!(Decimator::new(1000.0).is_ok());
    }

    #[test]
    fn the_live_json_is_the_logs() {
        let state = exc_messages::MachineState::default();
        let mut live = Vec::new();
        encode_sample(Sample::Message(&state), &mut live).unwrap();
        let mut bytes = std::io::Cursor::new(Vec::new());
        let mut log = crate::McapLog::new(&mut bytes, &[]).unwrap();
        log.write_message(&channels::MACHINE_STATE, &state).unwrap();
        log.finish(&[]).unwrap();
        let read = crate::read_log(bytes.get_ref()).unwrap();
        let live: serde_json::Value = serde_json::from_slice(&live).unwrap();
        assert_eq!(read.messages[0].json, live);
        let (name, encoding, schema) = channel_schema(channels::find("machine_state").unwrap());
        assert_eq!((name, encoding), ("exc.MachineState", "jsonschema"));
        assert!(serde_json::from_slice::<serde_json::Value>(&schema).is_ok());
    }
}
