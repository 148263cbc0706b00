//! `exc bench ipc`: one-way latency of the 1 kHz machine state between two processes.
//!
//! What is measured: the time from just before a [`MachineState`] is handed to the
//! transport in one process to the moment the receiving process has it in hand, at the
//! real rate (1 kHz) and the real size, over three transports in the same run:
//!
//! * `iceoryx2-event`: the project's bus as every process uses it — publish (sample +
//!   wake-up event), and a receiver sleeping in a [`ProcessLoop`] WaitSet;
//! * `iceoryx2-poll`: the same publisher, a receiver spinning on the bus's `receive()`
//!   (near the floor of shared memory: each call also drains the wake-up socket, one
//!   non-blocking syscall; it burns a core, so only this bench does it);
//! * `uds`: the same bytes as a Unix datagram, read by a blocking `recv` (the baseline
//!   DESIGN §12 asks for).
//!
//! How: for each transport this process starts `exc bench-peer` as the receiver, waits
//! until it prints `ready`, then sends `seconds × 1000` messages on absolute
//! CLOCK_MONOTONIC deadlines. Each message carries its send time in `header.stamp_ns`;
//! the receiver subtracts it from its own CLOCK_MONOTONIC at receipt (the clock is
//! system-wide, so the difference is valid across processes), and prints nearest-rank
//! percentiles as one JSON line. `lost` is sent − received. The receiver stops after
//! `count` messages or [`IDLE`] without data, so a lost message never hangs the bench.

use std::io::{BufRead, BufReader, Write};
use std::mem::{offset_of, size_of};
use std::os::fd::AsRawFd;
use std::os::unix::fs::DirBuilderExt;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

use exc_bus::{Bus, Flow, ProcessLoop, RealtimeClock, ServicePrefix, monotonic_ns, shutdown};
use exc_messages::{MachineState, channels};

/// Send period: the machine state's rate, 1 kHz.
const PERIOD_NS: u64 = 1_000_000;
/// The receiver stops after this long without data once data has flowed.
const IDLE: Duration = Duration::from_secs(1);
/// The receiver gives up if the first message takes longer than this.
const FIRST_MESSAGE: Duration = Duration::from_secs(10);
/// How long the receiver may take to open its endpoint.
const READY_TIMEOUT: Duration = Duration::from_secs(10);
/// How long the receiver may take to report and exit once sending is over.
const REPORT_TIMEOUT: Duration = Duration::from_secs(10);
/// Most latencies preallocated by the receiver (an hour at 1 kHz).
const MAX_PREALLOCATED: u64 = 3_600_000;
/// Size of every message on every transport.
const MESSAGE_BYTES: usize = size_of::<MachineState>();
/// Where the send time sits in a datagram (the raw bytes of a `MachineState`).
const STAMP_OFFSET: usize = offset_of!(MachineState, header.stamp_ns);

/// A way of getting the machine state from one process to another.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// iceoryx2 through the bus; the receiver sleeps in a WaitSet until notified.
    Iceoryx2Event,
    /// iceoryx2 through the bus; the receiver spins on `receive()`.
    Iceoryx2Poll,
    /// A Unix datagram socket; the receiver blocks in `recv`.
    Uds,
}

impl Transport {
    /// The name on the command line and in the table.
    pub fn name(self) -> &'static str {
        match self {
            Self::Iceoryx2Event => "iceoryx2-event",
            Self::Iceoryx2Poll => "iceoryx2-poll",
            Self::Uds => "uds",
        }
    }
}

/// Nearest-rank percentiles of one-way latency, in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Percentiles {
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
}

/// One transport's figures (the `P` of DESIGN §14).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyReport {
    /// Median one-way latency.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Worst message.
    pub max_us: f64,
    /// Messages received (and measured).
    pub samples: u64,
    /// Messages sent but not received.
    pub lost: u64,
}

/// `exc bench ipc` results, one entry per transport.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IpcReport {
    /// iceoryx2, receiver woken by an event.
    pub iceoryx2_event: LatencyReport,
    /// iceoryx2, receiver busy-polling.
    pub iceoryx2_poll: LatencyReport,
    /// Unix datagram socket.
    pub uds: LatencyReport,
}

/// What the receiver prints when it is done: one JSON line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct PeerResult {
    received: u64,
    /// `None` when nothing arrived.
    latency: Option<Percentiles>,
}

/// Runs the three transports in turn, `seconds` of 1 kHz traffic each.
pub fn run(seconds: f64) -> anyhow::Result<IpcReport> {
    // Ctrl-C stops the send loop (and so the bench) instead of killing us mid-run with a
    // receiver and its endpoint left behind.
    shutdown::install()?;
    let count = ((seconds * 1000.0).round() as u64).max(1);
    Ok(IpcReport {
        iceoryx2_event: measure(Transport::Iceoryx2Event, count)?,
        iceoryx2_poll: measure(Transport::Iceoryx2Poll, count)?,
        uds: measure(Transport::Uds, count)?,
    })
}

/// Prints the report as a short table on stdout.
pub fn print_table(report: &IpcReport) {
    println!("one-way latency at 1 kHz, MachineState of {MESSAGE_BYTES} bytes");
    println!(
        "{:<16} {:>9} {:>9} {:>9} {:>9} {:>8} {:>6}",
        "transport", "p50 µs", "p99 µs", "p99.9 µs", "max µs", "samples", "lost"
    );
    for (transport, p) in [
        (Transport::Iceoryx2Event, &report.iceoryx2_event),
        (Transport::Iceoryx2Poll, &report.iceoryx2_poll),
        (Transport::Uds, &report.uds),
    ] {
        println!(
            "{:<16} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>8} {:>6}",
            transport.name(),
            p.p50_us,
            p.p99_us,
            p.p999_us,
            p.max_us,
            p.samples,
            p.lost
        );
    }
}

/// The receiving side (`exc bench-peer`): opens `endpoint`, prints `ready`, takes up to
/// `count` messages and prints a [`PeerResult`] line.
pub fn receive(transport: Transport, endpoint: &str, count: u64) -> anyhow::Result<()> {
    let result = match transport {
        Transport::Iceoryx2Event => receive_woken(endpoint, count),
        Transport::Iceoryx2Poll => receive_polling(endpoint, count),
        Transport::Uds => receive_datagrams(Path::new(endpoint), count),
    }
    .with_context(|| format!("bench receiver over {}", transport.name()))?;
    say(&serde_json::to_string(&result)?)
}

// ---------------------------------------------------------------------------------------
// Sending side

/// One transport: start the receiver, send `count` messages, collect its figures.
fn measure(transport: Transport, count: u64) -> anyhow::Result<LatencyReport> {
    let fail = || format!("bench over {}", transport.name());
    let result = match transport {
        Transport::Iceoryx2Event | Transport::Iceoryx2Poll => {
            // The publisher may exist before the receiver: it connects on the first send.
            let bus = Bus::with_prefix("bench-send", unique_prefix()?).with_context(fail)?;
            let mut publisher = bus.publisher(&channels::MACHINE_STATE).with_context(fail)?;
            let message = MachineState::default();
            let outcome = Peer::spawn(transport, bus.prefix().as_str(), count).and_then(|peer| {
                // `publish` sets the header; the stamp is read as the last thing before it.
                pace(count, |_| {
                    Ok(publisher.publish(message, monotonic_ns()).map(drop)?)
                })?;
                peer.finish()
            });
            // The receiver is reaped by now. If it died, its node is still in shared
            // memory: remove it here rather than at the next run. The publisher and our
            // node drop at the end of this block, and the services under the prefix go
            // with them.
            if outcome.is_err() {
                bus.cleanup_dead_nodes();
            }
            outcome.with_context(fail)?
        }
        Transport::Uds => {
            let dir = PrivateDir::create().with_context(fail)?;
            let path = dir.path().join("machine_state.sock");
            let endpoint = path
                .to_str()
                .with_context(|| format!("temporary path {} is not UTF-8", path.display()))?;
            let peer = Peer::spawn(transport, endpoint, count).with_context(fail)?;
            let socket = UnixDatagram::unbound().context("cannot create a Unix datagram socket")?;
            socket
                .connect(&path)
                .with_context(|| format!("cannot connect to {}", path.display()))?;
            let mut message = MachineState::default();
            pace(count, |seq| {
                message.header.seq = seq;
                message.header.stamp_ns = monotonic_ns();
                send_datagram(&socket, &message).context("cannot send a datagram")
            })
            .with_context(fail)?;
            peer.finish().with_context(fail)?
            // `dir` (and the socket file in it) is removed here, after the receiver exited.
        }
    };
    let latency = result
        .latency
        .with_context(|| format!("no message arrived over {}", transport.name()))?;
    Ok(LatencyReport {
        p50_us: latency.p50_us,
        p99_us: latency.p99_us,
        p999_us: latency.p999_us,
        max_us: latency.max_us,
        samples: result.received,
        lost: count.saturating_sub(result.received),
    })
}

/// The `P` of DESIGN §14 from measured latencies (ns; sorted in place) of `sent`
/// messages; `None` when nothing arrived.
pub(super) fn latency_report(latencies_ns: &mut [u64], sent: u64) -> Option<LatencyReport> {
    let received = latencies_ns.len() as u64;
    let p = percentiles(latencies_ns)?;
    Some(LatencyReport {
        p50_us: p.p50_us,
        p99_us: p.p99_us,
        p999_us: p.p999_us,
        max_us: p.max_us,
        samples: received,
        lost: sent.saturating_sub(received),
    })
}

/// Calls `send(seq)` for `seq` in `0..count`, one per absolute 1 ms deadline (a late send
/// does not shift the ones after it).
pub(super) fn pace(
    count: u64,
    mut send: impl FnMut(u64) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let start_ns = monotonic_ns() + PERIOD_NS;
    for seq in 0..count {
        exc_bus::sleep_until_ns(start_ns + seq * PERIOD_NS);
        if shutdown::requested() {
            bail!("interrupted after {seq} of {count} messages");
        }
        send(seq).with_context(|| format!("message {seq}"))?;
    }
    Ok(())
}

/// Sends the raw bytes of `message` as one datagram.
fn send_datagram(socket: &UnixDatagram, message: &MachineState) -> std::io::Result<()> {
    loop {
        // SAFETY: `message` points to a live `MachineState` of `MESSAGE_BYTES` bytes that
        // stays borrowed for the call; the kernel only copies them and keeps no pointer.
        // We go through libc rather than `UnixDatagram::send(&[u8])` because the struct has
        // padding, and a `&[u8]` over padding bytes would be undefined behaviour.
        let sent = unsafe {
            libc::send(
                socket.as_raw_fd(),
                std::ptr::from_ref(message).cast(),
                MESSAGE_BYTES,
                0,
            )
        };
        if sent < 0 {
            let error = std::io::Error::last_os_error();
            if error.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(error);
        }
        if sent as usize != MESSAGE_BYTES {
            return Err(std::io::Error::other(format!(
                "short datagram: {sent} of {MESSAGE_BYTES} bytes"
            )));
        }
        return Ok(());
    }
}

/// A service prefix no other run uses: `bench-<pid>-<monotonic ns>`.
fn unique_prefix() -> anyhow::Result<ServicePrefix> {
    let text = format!("bench-{}-{}", std::process::id(), monotonic_ns());
    ServicePrefix::new(&text).context("cannot make a service prefix for the bench")
}

/// A running receiver. Dropping it kills and reaps the process.
struct Peer {
    child: Option<Child>,
    lines: mpsc::Receiver<std::io::Result<String>>,
}

impl Peer {
    /// Starts `exc bench-peer` and waits until it says `ready`.
    fn spawn(transport: Transport, endpoint: &str, count: u64) -> anyhow::Result<Self> {
        let exe =
            std::env::current_exe().context("cannot find the exc binary to start the receiver")?;
        let mut child = exc_bus::without_inherited_fds(&mut Command::new(&exe))
            .args([
                "bench-peer",
                "--transport",
                transport.name(),
                "--endpoint",
                endpoint,
            ])
            .arg("--count")
            .arg(count.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("cannot start {} bench-peer", exe.display()))?;
        let Some(stdout) = child.stdout.take() else {
            let _ = child.kill();
            let _ = child.wait();
            bail!("the receiver has no stdout pipe");
        };
        // A thread reads the receiver's lines so that waiting for one can time out.
        let (sender, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                if sender.send(line).is_err() {
                    break;
                }
            }
        });
        let mut peer = Self {
            child: Some(child),
            lines,
        };
        let line = peer.next_line(READY_TIMEOUT, "get ready")?;
        if line != "ready" {
            bail!("the receiver printed {line:?} instead of \"ready\"");
        }
        Ok(peer)
    }

    /// The receiver's next line on stdout.
    fn next_line(&mut self, timeout: Duration, what: &str) -> anyhow::Result<String> {
        match self.lines.recv_timeout(timeout) {
            Ok(Ok(line)) => Ok(line),
            Ok(Err(error)) => Err(error).context("cannot read the receiver's output"),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                bail!("the receiver did not {what} within {timeout:?}")
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                // Its stdout closed: it has exited, or is about to.
                match self.reap(Duration::from_secs(1))? {
                    Some(status) => bail!("the receiver exited ({status}) before it could {what}"),
                    None => bail!("the receiver closed its output before it could {what}"),
                }
            }
        }
    }

    /// Waits up to `within` for the receiver to exit; its status if it did.
    fn reap(&mut self, within: Duration) -> anyhow::Result<Option<ExitStatus>> {
        let Some(child) = self.child.as_mut() else {
            bail!("the receiver was already reaped");
        };
        let deadline = Instant::now() + within;
        loop {
            if let Some(status) = child.try_wait().context("cannot wait for the receiver")? {
                self.child = None;
                return Ok(Some(status));
            }
            if Instant::now() > deadline {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Reads the receiver's result and reaps it.
    fn finish(mut self) -> anyhow::Result<PeerResult> {
        let line = self.next_line(IDLE + REPORT_TIMEOUT, "report")?;
        let result: PeerResult = serde_json::from_str(&line)
            .with_context(|| format!("the receiver printed {line:?}, not a result"))?;
        match self.reap(REPORT_TIMEOUT)? {
            Some(status) if status.success() => Ok(result),
            Some(status) => bail!("the receiver exited with {status} after reporting"),
            None => bail!("the receiver did not exit within {REPORT_TIMEOUT:?} of reporting"),
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// A fresh directory only we can enter (mode 0700), removed with its contents on drop.
struct PrivateDir {
    path: PathBuf,
}

impl PrivateDir {
    fn create() -> anyhow::Result<Self> {
        let path = std::env::temp_dir().join(format!(
            "exc-bench-{}-{}",
            std::process::id(),
            monotonic_ns()
        ));
        // `create` (not `create_all`) fails if the name exists: nobody can hand us theirs.
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&path)
            .with_context(|| format!("cannot create the private directory {}", path.display()))?;
        Ok(Self { path })
    }

    fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for PrivateDir {
    fn drop(&mut self) {
        if let Err(error) = std::fs::remove_dir_all(&self.path) {
            tracing::warn!(%error, path = %self.path.display(), "cannot remove the bench directory");
        }
    }
}

// ---------------------------------------------------------------------------------------
// Receiving side

/// Prints one line on stdout for the sending side and flushes it.
fn say(line: &str) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}")
        .and_then(|()| out.flush())
        .context("cannot write to stdout")
}

fn latency_buffer(count: u64) -> Vec<u64> {
    Vec::with_capacity(count.min(MAX_PREALLOCATED) as usize)
}

fn result_of(mut latencies_ns: Vec<u64>) -> PeerResult {
    PeerResult {
        received: latencies_ns.len() as u64,
        latency: percentiles(&mut latencies_ns),
    }
}

/// iceoryx2, sleeping in the bus's WaitSet loop until the publisher's event wakes it.
fn receive_woken(prefix: &str, count: u64) -> anyhow::Result<PeerResult> {
    let bus = Bus::with_prefix("bench-recv", ServicePrefix::new(prefix)?)?;
    let clock = RealtimeClock;
    let subscriber = bus.subscriber(&channels::MACHINE_STATE)?;
    let process = ProcessLoop::new(&bus, &clock)?;
    let data = process.on_data_within(&subscriber, IDLE)?;
    let mut latencies_ns = latency_buffer(count);
    let mut failure = None;
    say("ready")?;
    let ready = Instant::now();
    process.run(|wake| {
        if wake.is(&data) {
            loop {
                match subscriber.receive() {
                    Ok(Some(message)) => {
                        let now_ns = monotonic_ns();
                        latencies_ns.push(now_ns.saturating_sub(message.header.stamp_ns));
                    }
                    Ok(None) => break,
                    Err(error) => {
                        failure = Some(error);
                        return Flow::Stop;
                    }
                }
            }
        } else if wake.missed_deadline(&data)
            && (!latencies_ns.is_empty() || ready.elapsed() > FIRST_MESSAGE)
        {
            return Flow::Stop;
        }
        if latencies_ns.len() as u64 >= count {
            Flow::Stop
        } else {
            Flow::Continue
        }
    })?;
    if let Some(error) = failure {
        return Err(error.into());
    }
    Ok(result_of(latencies_ns))
}

/// iceoryx2, spinning on `receive()` without ever sleeping. This keeps one core at 100 %
/// for the whole measurement: it shows the floor of shared memory, and it is why no
/// process of the set polls (DESIGN §2).
fn receive_polling(prefix: &str, count: u64) -> anyhow::Result<PeerResult> {
    let bus = Bus::with_prefix("bench-recv", ServicePrefix::new(prefix)?)?;
    let subscriber = bus.subscriber(&channels::MACHINE_STATE)?;
    let mut latencies_ns = latency_buffer(count);
    say("ready")?;
    let ready_ns = monotonic_ns();
    let mut last_ns = ready_ns;
    while (latencies_ns.len() as u64) < count {
        if let Some(message) = subscriber.poll()? {
            last_ns = monotonic_ns();
            latencies_ns.push(last_ns.saturating_sub(message.header.stamp_ns));
            continue;
        }
        let now_ns = monotonic_ns();
        let waited = if latencies_ns.is_empty() {
            FIRST_MESSAGE
        } else {
            IDLE
        };
        if now_ns - last_ns > waited.as_nanos() as u64 || shutdown::requested() {
            break;
        }
        std::hint::spin_loop();
    }
    Ok(result_of(latencies_ns))
}

/// A Unix datagram socket at `path`, read with a blocking `recv`.
fn receive_datagrams(path: &Path, count: u64) -> anyhow::Result<PeerResult> {
    let socket = UnixDatagram::bind(path)
        .with_context(|| format!("cannot bind a Unix datagram socket at {}", path.display()))?;
    // The timeout only ends the wait when data stops; it costs nothing while data flows.
    socket
        .set_read_timeout(Some(IDLE))
        .context("cannot set the socket's read timeout")?;
    let mut latencies_ns = latency_buffer(count);
    // One byte more than a message, so an oversized datagram shows as such.
    let mut buffer = [0u8; MESSAGE_BYTES + 1];
    say("ready")?;
    let ready = Instant::now();
    while (latencies_ns.len() as u64) < count {
        match socket.recv(&mut buffer) {
            Ok(len) => {
                let now_ns = monotonic_ns();
                let stamp_ns = stamp_of(&buffer[..len]).with_context(|| {
                    format!("datagram of {len} bytes, expected {MESSAGE_BYTES}")
                })?;
                latencies_ns.push(now_ns.saturating_sub(stamp_ns));
            }
            Err(error)
                if matches!(
                    error.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                if !latencies_ns.is_empty() || ready.elapsed() > FIRST_MESSAGE {
                    break;
                }
            }
            Err(error) if error.kind() == std::io::ErrorKind::Interrupted => {}
            Err(error) => return Err(error).context("cannot receive a datagram"),
        }
    }
    let _ = std::fs::remove_file(path);
    Ok(result_of(latencies_ns))
}

/// The send time in the raw bytes of a `MachineState`, if `datagram` is one.
fn stamp_of(datagram: &[u8]) -> Option<u64> {
    if datagram.len() != MESSAGE_BYTES {
        return None;
    }
    let bytes = datagram.get(STAMP_OFFSET..STAMP_OFFSET + 8)?;
    Some(u64::from_ne_bytes(bytes.try_into().ok()?))
}

// ---------------------------------------------------------------------------------------
// Statistics

/// Nearest-rank percentiles (the smallest value with at least p % of the samples at or
/// below it) of latencies in nanoseconds; sorts them in place. `None` when empty.
fn percentiles(latencies_ns: &mut [u64]) -> Option<Percentiles> {
    latencies_ns.sort_unstable();
    let max_ns = *latencies_ns.last()?;
    let us = |ns: u64| ns as f64 / 1000.0;
    Some(Percentiles {
        p50_us: us(nearest_rank(latencies_ns, 500)),
        p99_us: us(nearest_rank(latencies_ns, 990)),
        p999_us: us(nearest_rank(latencies_ns, 999)),
        max_us: us(max_ns),
    })
}

/// The value of rank ⌈q/1000 · n⌉ in `sorted` (non-empty), `per_mille` in 1..=1000.
fn nearest_rank(sorted: &[u64], per_mille: u64) -> u64 {
    let n = sorted.len() as u64;
    let rank = (per_mille * n).div_ceil(1000).clamp(1, n);
    // rank is in 1..=n, so the index is in bounds.
    sorted[(rank - 1) as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles_of_known_vectors() {
        // 1..=1000 µs, shuffled: rank k holds k µs.
        let mut ns: Vec<u64> = (1..=1000u64).rev().map(|us| us * 1000).collect();
        ns.swap(3, 700);
        let p = percentiles(&mut ns).expect("non-empty");
        assert_eq!(
            p,
            Percentiles {
                p50_us: 500.0,
                p99_us: 990.0,
                p999_us: 999.0,
                max_us: 1000.0
            }
        );
        // Three samples: ranks ⌈1.5⌉ = 2, ⌈2.97⌉ = 3, ⌈2.997⌉ = 3.
        let p = percentiles(&mut [5_000, 1_000, 3_000]).expect("non-empty");
        assert_eq!(
            (p.p50_us, p.p99_us, p.p999_us, p.max_us),
            (3.0, 5.0, 5.0, 5.0)
        );
        // One sample is every percentile.
        let p = percentiles(&mut [1_500]).expect("non-empty");
        assert_eq!((p.p50_us, p.max_us), (1.5, 1.5));
        assert_eq!(percentiles(&mut []), None);
    }

    #[test]
    fn report_has_the_json_shape_of_design_14() {
        let p = LatencyReport {
            p50_us: 14.0,
            p99_us: 54.0,
            p999_us: 80.5,
            max_us: 300.0,
            samples: 4999,
            lost: 1,
        };
        let report = IpcReport {
            iceoryx2_event: p,
            iceoryx2_poll: p,
            uds: p,
        };
        let json = serde_json::to_value(report).expect("serialisable");
        let expected = serde_json::json!({
            "p50_us": 14.0, "p99_us": 54.0, "p999_us": 80.5, "max_us": 300.0,
            "samples": 4999, "lost": 1
        });
        assert_eq!(
            json,
            serde_json::json!({"iceoryx2_event": expected, "iceoryx2_poll": expected, "uds": expected})
        );
        assert!(json["uds"]["samples"].is_u64() && json["uds"]["p50_us"].is_f64());
    }

    #[test]
    fn peer_result_round_trips_through_its_json_line() {
        let result = PeerResult {
            received: 3,
            latency: percentiles(&mut [1, 2, 3]),
        };
        let line = serde_json::to_string(&result).expect("serialisable");
        assert!(!line.contains('\n'));
        assert_eq!(
            serde_json::from_str::<PeerResult>(&line).expect("parses"),
            result
        );
    }

    #[test]
    fn transport_names_match_the_command_line() {
        use clap::ValueEnum;
        for transport in Transport::value_variants() {
            let value = transport.to_possible_value().expect("not skipped");
            assert_eq!(value.get_name(), transport.name());
        }
    }

    #[test]
    fn stamp_is_read_back_from_the_raw_bytes() {
        let mut message = MachineState::default();
        message.header.stamp_ns = 0x0123_4567_89ab_cdef;
        let (left, right) = UnixDatagram::pair().expect("socket pair");
        send_datagram(&left, &message).expect("sent");
        let mut buffer = [0u8; MESSAGE_BYTES + 1];
        let len = right.recv(&mut buffer).expect("received");
        assert_eq!(stamp_of(&buffer[..len]), Some(message.header.stamp_ns));
        assert_eq!(stamp_of(&buffer[..len - 1]), None);
    }
}
