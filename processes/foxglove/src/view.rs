//! The live view's channels: one Foxglove channel per bus channel, with the log's schema,
//! and each sample forwarded through the decimator.

use std::collections::HashMap;
use std::sync::Arc;

use anyhow::Context;

use exc_messages::Sample;
use exc_messages::channels::ChannelInfo;
use exc_record::live::{Decimator, channel_schema, encode_sample};

/// Lower this process's priority to `niceness`: on a computer the 1 kHz loop shares, the
/// scheduler then serves the loop first.
pub fn be_nice(niceness: i32) {
    // SAFETY: setpriority on this process only; a failure leaves the priority as it was.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, niceness) } != 0 {
        let error = std::io::Error::last_os_error();
        tracing::warn!("cannot lower the viewer's priority: {error}");
    }
}

/// The served channels and what went through them.
pub struct View {
    decimator: Decimator,
    channels: HashMap<&'static str, Arc<foxglove::RawChannel>>,
    buffer: Vec<u8>,
    encode_failures: u64,
}

impl View {
    pub fn new(decimator: Decimator) -> Self {
        Self {
            decimator,
            channels: HashMap::new(),
            buffer: Vec::new(),
            encode_failures: 0,
        }
    }

    /// Serves `info`'s channel (topic and schema as in the log).
    pub fn add(&mut self, info: &'static ChannelInfo) -> anyhow::Result<()> {
        let (name, encoding, schema) = channel_schema(info);
        let channel = foxglove::ChannelBuilder::new(exc_record::topic_of(info.name))
            .message_encoding("json")
            .schema(foxglove::Schema::new(name, encoding, schema))
            .build_raw()
            .with_context(|| format!("channel {}", info.name))?;
        self.channels.insert(info.name, channel);
        tracing::debug!(channel = info.name, "advertised");
        Ok(())
    }

    /// Forwards `sample` of `info`'s channel, arrived at `now_ns`, if its rate allows.
    pub fn offer(&mut self, info: &'static ChannelInfo, sample: Sample<'_>, now_ns: u64) {
        if self.decimator.admit(info.name, now_ns)
            && let Some(channel) = self.channels.get(info.name)
        {
            match encode_sample(sample, &mut self.buffer) {
                Ok(()) => channel.log(&self.buffer),
                Err(_) => self.encode_failures += 1,
            }
        }
    }

    /// Logs what was forwarded and thinned, and `lost`: what the bus dropped before this
    /// process read it.
    pub fn report(&self, lost: u64) {
        let (forwarded, decimated) = self.decimator.totals();
        let encode_failures = self.encode_failures;
        tracing::info!(forwarded, decimated, lost, encode_failures, "live view");
    }
}
