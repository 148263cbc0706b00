//! The bus in one process with two nodes: every message type round-trips, point clouds
//! arrive whole, loss is counted, the loop wakes on data and on missed deadlines, and
//! shared memory is private to the user.

#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use exc_bus::{Bus, Flow, LockstepClock, ProcessLoop, RealtimeClock, Replay, ServicePrefix};
use exc_messages::channels::{self, Channel};
use exc_messages::{
    EnableLease, Heartbeat, LidarPoint, MachineState, Message, PointCloudHeader, ProcessState,
    Validity, with_message_type,
};

fn unique_prefix(test: &str) -> ServicePrefix {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    ServicePrefix::new(&format!("bus-test-{test}-{}-{n}", std::process::id())).unwrap()
}

fn pair(test: &str) -> (Bus, Bus) {
    let prefix = unique_prefix(test);
    let a = Bus::with_prefix("test-pub", prefix.clone()).unwrap();
    let b = Bus::with_prefix("test-sub", prefix).unwrap();
    (a, b)
}

fn round_trip<T: Message + PartialEq>(a: &Bus, b: &Bus, name: &'static str, rate_hz: f64) {
    let subscriber = b
        .subscriber_by_name::<T>(name, rate_hz, Replay::None)
        .unwrap();
    let mut publisher = a.publisher(&Channel::<T>::new(name, rate_hz)).unwrap();
    let message = T::default();
    let seq = publisher.publish(message, 123_456).unwrap();
    let got = subscriber.receive().unwrap().expect("message arrives");
    assert_eq!(got.header().seq, seq);
    assert_eq!(got.header().stamp_ns, 123_456);
    assert_eq!(got.header().source.as_str(), "test-pub");
    let mut expected = message;
    *expected.header_mut() = *got.header();
    assert_eq!(got, expected, "{}", T::TYPE_NAME);
    assert!(subscriber.receive().unwrap().is_none());
}

#[test]
fn every_message_type_round_trips_through_the_bus() {
    let (a, b) = pair("roundtrip");
    for info in channels::ALL {
        with_message_type!(info.kind,
            T => round_trip::<T>(&a, &b, info.name, info.rate_hz),
            cloud => ());
    }
}

#[test]
fn a_state_with_values_arrives_unchanged() {
    let (a, b) = pair("values");
    let subscriber = b.subscriber(&channels::MACHINE_STATE).unwrap();
    let mut publisher = a.publisher(&channels::MACHINE_STATE).unwrap();
    let mut state = MachineState {
        joint_angle_rad: [0.61, -1.93, -0.52],
        head_pressure_pa: [12.5e6, 3.2e6, 8.1e6],
        valid: Validity::ALL,
        ..Default::default()
    };
    state.can_errors.checksum = 3;
    publisher.publish(state, 7).unwrap();
    let got = subscriber.receive().unwrap().unwrap();
    assert_eq!(got.joint_angle_rad, state.joint_angle_rad);
    assert_eq!(got.head_pressure_pa, state.head_pressure_pa);
    assert_eq!(got.valid, Validity::ALL);
    assert_eq!(got.can_errors.checksum, 3);
}

#[test]
fn point_clouds_arrive_whole_and_oversized_ones_are_refused() {
    let (a, b) = pair("cloud");
    let subscriber = b.cloud_subscriber(Replay::None).unwrap();
    let mut publisher = a.cloud_publisher().unwrap();
    let points: Vec<LidarPoint> = (0..3000)
        .map(|i| LidarPoint {
            x_m: i as f32 * 0.01,
            y_m: 0.0,
            z_m: -1.0,
            intensity: 0.5,
        })
        .collect();
    let header = PointCloudHeader {
        sensor_z_m: 2.5,
        ..Default::default()
    };
    publisher.publish(header, &points, 99).unwrap();
    let mut got = None;
    assert!(
        subscriber
            .receive_with(|h, p| got = Some((*h, p.to_vec())))
            .unwrap()
    );
    let (h, p) = got.unwrap();
    assert_eq!(h.header.stamp_ns, 99);
    assert_eq!(h.sensor_z_m, 2.5);
    assert_eq!(p, points);
    let too_many = vec![LidarPoint::default(); exc_messages::POINT_CLOUD_CAPACITY + 1];
    assert!(publisher.publish(header, &too_many, 100).is_err());
}

#[test]
fn overflow_is_counted_never_silent() {
    let (a, b) = pair("overflow");
    let subscriber = b.subscriber(&channels::NOMINAL_PLAN).unwrap(); // buffer 16
    let mut publisher = a.publisher(&channels::NOMINAL_PLAN).unwrap();
    publisher.publish(Default::default(), 0).unwrap();
    assert!(subscriber.receive().unwrap().is_some());
    for i in 1..=40 {
        publisher.publish(Default::default(), i).unwrap();
    }
    let mut received = 0;
    while subscriber.receive().unwrap().is_some() {
        received += 1;
    }
    assert_eq!(received, 16);
    assert_eq!(subscriber.lost(), 40 - 16);
    assert_eq!(subscriber.received(), 17);
}

/// Publishes for `publish_ms`, then goes silent, on a loop with a 30 ms input deadline
/// and a 5 ms housekeeping tick, for `run_ms`; returns (received, missed events seen by
/// the callback, housekeeping ticks, the loop's stats).
fn silent_after(
    name: &str,
    clock: &dyn exc_bus::Clock,
    publish_ms: u64,
    run_ms: u64,
) -> (u64, u64, u64, exc_bus::LoopStats) {
    let (a, b) = pair(name);
    let subscriber = b.subscriber(&channels::MACHINE_STATE).unwrap();
    let mut publisher = a.publisher(&channels::MACHINE_STATE).unwrap();
    let process = ProcessLoop::new(&b, clock).unwrap();
    let data = process
        .on_data_within(&subscriber, Duration::from_millis(30))
        .unwrap();
    let tick = process.every(Duration::from_millis(5)).unwrap();
    let (mut got, mut missed, mut ticks) = (0, 0, 0);
    let start = Instant::now();
    let stats = process
        .run(|wake| {
            if wake.is(&data) {
                while subscriber.receive().unwrap().is_some() {
                    got += 1;
                }
            }
            if wake.missed_deadline(&data) {
                missed += 1;
            }
            if wake.is(&tick) {
                ticks += 1;
                if start.elapsed() < Duration::from_millis(publish_ms) {
                    publisher.publish(MachineState::default(), 0).unwrap();
                }
            }
            if start.elapsed() > Duration::from_millis(run_ms) {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .unwrap();
    (got, missed, ticks, stats)
}

#[test]
fn loop_wakes_on_data_and_reports_missed_deadlines() {
    let clock = RealtimeClock;
    let (got, missed, ticks, stats) = silent_after("loop-data", &clock, 100, 250);
    assert!(got >= 10, "received {got}");
    assert!(missed >= 2, "missed deadlines {missed}");
    assert_eq!(stats.deadline_misses, missed);
    assert!(ticks >= 20, "ticks {ticks}");
    // How late: the input has been silent since ≈ 100 ms, the run ends at 250 ms.
    let late_ms = stats.worst_late_ns as f64 * 1e-6;
    assert!((90.0..=200.0).contains(&late_ms), "worst {late_ms:.1} ms");
    assert_eq!(stats.overruns, 0, "housekeeping ticks are no overruns");
}

#[test]
fn a_lockstep_loop_counts_no_wall_clock_misses_and_an_input_not_started_none() {
    // Machine time waits for the loop: the same silence is no miss.
    let clock = LockstepClock::new();
    let (_, missed, _, stats) = silent_after("loop-lockstep", &clock, 100, 250);
    assert!(
        missed >= 2,
        "the callback still sees the deadline ({missed})"
    );
    assert_eq!((stats.deadline_misses, stats.worst_late_ns), (0, 0));
    // Realtime, an input that never started is not late.
    let (got, missed, _, stats) = silent_after("loop-unstarted", &RealtimeClock, 0, 120);
    assert_eq!(got, 0);
    assert!(missed >= 2, "{missed}");
    assert_eq!(stats.deadline_misses, 0);
}

#[test]
fn data_that_arrives_while_a_callback_drains_its_queue_is_never_stranded() {
    // A receive consumes its subscriber's pending wake-ups before it looks: data
    // published during the drain is found by the drain, and data published after its
    // last receive must still wake the loop.
    let (a, b) = pair("mid-turn");
    let clock = RealtimeClock;
    let states = b.subscriber(&channels::MACHINE_STATE).unwrap();
    let mut publisher = a.publisher(&channels::MACHINE_STATE).unwrap();
    let process = ProcessLoop::new(&b, &clock).unwrap();
    let on_state = process.on_data(&states).unwrap();
    // Ticks, for giving up if the data's wake-up was lost.
    let _tick = process.every(Duration::from_millis(5)).unwrap();
    publisher.publish(MachineState::default(), 1).unwrap();
    let (mut stamps, mut data_wakes) = (Vec::new(), 0);
    let give_up = Instant::now() + Duration::from_secs(2);
    process
        .run(|wake| {
            if Instant::now() > give_up || stamps.len() >= 4 {
                return Flow::Stop;
            }
            if !wake.is(&on_state) {
                return Flow::Continue;
            }
            data_wakes += 1;
            while let Some(state) = states.receive().unwrap() {
                stamps.push(state.header.stamp_ns);
                if state.header.stamp_ns == 1 {
                    publisher.publish(MachineState::default(), 2).unwrap();
                }
            }
            if data_wakes == 1 {
                // After the drain's last receive, in the same callback.
                publisher.publish(MachineState::default(), 3).unwrap();
            } else if stamps.last() == Some(&3) {
                publisher.publish(MachineState::default(), 4).unwrap();
            }
            if stamps.len() >= 4 {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .unwrap();
    assert_eq!(stamps, [1, 2, 3, 4], "after {data_wakes} wakes on data");
}

/// iceoryx2 0.10's event can lose a wake-up for good (a notification racing the
/// listener's own `try_wait` leaves it marked notified with nothing in its socket, and no
/// notifier sends again while it is marked). Modelled here by taking the wake-up away:
/// the data waits in its queue with nothing to wake the loop, and the next tick finds it.
#[test]
fn data_whose_wake_up_was_lost_is_found_at_the_next_tick() {
    let (a, b) = pair("lost-wake");
    let clock = RealtimeClock;
    let leases = b.subscriber(&channels::ENABLE_LEASE).unwrap();
    let mut publisher = a.publisher(&channels::ENABLE_LEASE).unwrap();
    let process = ProcessLoop::new(&b, &clock)
        .unwrap()
        .with_period(Duration::from_millis(1))
        .unwrap();
    let on_lease = process.on_data(&leases).unwrap();
    publisher.publish(EnableLease::default(), 7).unwrap();
    assert!(
        leases.listener().try_wait(|_| {}).unwrap() > 0,
        "its wake-up, taken"
    );
    let (mut got, mut ticks) = (None, 0);
    let stats = process
        .run(|wake| {
            ticks += u32::from(wake.is_tick());
            if wake.is(&on_lease)
                && let Some(lease) = leases.receive().unwrap()
            {
                got = Some(lease.header.stamp_ns);
            }
            // Two seconds of ticks at most.
            if got.is_some() || ticks > 2000 {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .unwrap();
    assert_eq!(got, Some(7), "after {ticks} ticks");
    assert_eq!(stats.found_unwoken, 1);
    assert!(ticks <= 2, "found after {ticks} ticks");
}

/// Data found by looking (here: its wake-up taken away, so the sweep after each tick finds
/// it) is data for its input's deadline, which the WaitSet restarts only on a wake-up it
/// sees: no miss while it comes every millisecond, misses again once it stops.
#[test]
fn data_found_by_the_sweep_meets_its_deadline() {
    let (a, b) = pair("sweep-deadline");
    let clock = RealtimeClock;
    let states = b.subscriber(&channels::MACHINE_STATE).unwrap();
    let mut publisher = a.publisher(&channels::MACHINE_STATE).unwrap();
    let process = ProcessLoop::new(&b, &clock)
        .unwrap()
        .with_period(Duration::from_millis(1))
        .unwrap();
    let on_state = process
        .on_data_within(&states, Duration::from_millis(20))
        .unwrap();
    let (stream, end) = (Duration::from_millis(150), Duration::from_millis(220));
    let start = Instant::now();
    let (mut sent, mut got) = (0u64, 0u64);
    let mut misses_while_streaming = None;
    let stats = process
        .run(|wake| {
            let elapsed = start.elapsed();
            if wake.is_tick() && elapsed < stream {
                publisher.publish(MachineState::default(), sent).unwrap();
                sent += 1;
                states.listener().try_wait(|_| {}).unwrap();
            }
            if wake.is(&on_state) {
                got += states.drain(|_| {}).unwrap();
            }
            if elapsed >= stream && misses_while_streaming.is_none() {
                misses_while_streaming = Some(process.stats().deadline_misses);
            }
            if elapsed > end {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .unwrap();
    assert_eq!(got, sent, "every state found");
    assert!(stats.found_unwoken >= sent, "found by the sweep: {stats:?}");
    assert_eq!(misses_while_streaming, Some(0), "{stats:?}");
    assert!(
        stats.deadline_misses > 0,
        "the silence after it is a miss: {stats:?}"
    );
}

#[test]
fn a_loop_publishes_its_heartbeats() {
    let (_a, b) = pair("beats");
    let clock = RealtimeClock;
    let heartbeats = b.subscriber(&channels::HEARTBEAT).unwrap();
    let process = ProcessLoop::new(&b, &clock).unwrap();
    let _tick = process.every(Duration::from_millis(5)).unwrap();
    let start = Instant::now();
    process
        .run(|_| {
            if start.elapsed() > Duration::from_millis(150) {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .unwrap();
    // The loop published heartbeats: starting, running (at least one), stopping.
    let mut states = Vec::new();
    while let Some(beat) = heartbeats.receive().unwrap() {
        let beat: Heartbeat = beat;
        assert_eq!(beat.pid, std::process::id());
        states.push(beat.state);
    }
    assert_eq!(states.first(), Some(&ProcessState::Starting));
    assert_eq!(states.last(), Some(&ProcessState::Stopping));
    assert!(states.contains(&ProcessState::Running));
}

#[test]
fn a_late_subscriber_can_replay_the_last_second_and_others_do_not() {
    let (a, b) = pair("replay");
    let mut publisher = a.publisher(&channels::FORCE_ESTIMATE).unwrap();
    for i in 0..50 {
        publisher.publish(Default::default(), i).unwrap();
    }
    let info = channels::FORCE_ESTIMATE.info();
    let replaying = b.any_subscriber(info, Replay::LastSecond).unwrap();
    let fresh = b.subscriber(&channels::FORCE_ESTIMATE).unwrap();
    // History reaches a new subscriber when the publisher next sends.
    publisher.publish(Default::default(), 50).unwrap();
    let mut seqs = Vec::new();
    replaying
        .drain(&mut |sample| seqs.push(sample.header().seq))
        .unwrap();
    assert_eq!(seqs, (0..=50).collect::<Vec<_>>());
    let mut fresh_seqs = Vec::new();
    while let Some(message) = fresh.receive().unwrap() {
        fresh_seqs.push(message.header.seq);
    }
    assert_eq!(fresh_seqs, vec![50]);
}

/// The cycle keeps its schedule: every period is either ticked or counted as an overrun,
/// however loaded the machine is (iceoryx2 intervals alone lose ~7 % at 1 kHz).
#[test]
fn the_cycle_accounts_for_every_period() {
    let (_a, b) = pair("cycle");
    let clock = RealtimeClock;
    let process = ProcessLoop::new(&b, &clock)
        .unwrap()
        .with_period(Duration::from_millis(1))
        .unwrap();
    let start = Instant::now();
    let stats = process
        .run(|wake| {
            if wake.is_tick() && start.elapsed() >= Duration::from_millis(300) {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .unwrap();
    let periods = start.elapsed().as_secs_f64() / 1e-3;
    let accounted = (stats.ticks + stats.overruns) as f64;
    assert!(
        (accounted - periods).abs() <= 3.0,
        "{accounted} ticks + overruns in {periods:.1} periods ({stats:?})"
    );
}

#[test]
fn live_channels_and_counts_are_listed() {
    let (a, b) = pair("list");
    let _sub = b.subscriber(&channels::FORCE_ESTIMATE).unwrap();
    let _pub = a.publisher(&channels::FORCE_ESTIMATE).unwrap();
    let _pub2 = a.publisher(&channels::JOINT_COMMAND).unwrap();
    let live = a.live_channels().unwrap();
    let names: Vec<_> = live.iter().map(|i| i.name).collect();
    assert_eq!(names, vec!["force_estimate", "joint_command"]);
    let counts = a.service_counts(live[0]).unwrap();
    assert_eq!((counts.publishers, counts.subscribers), (1, 1));
    let (nodes, _dead) = a.list_nodes().unwrap();
    assert!(nodes.iter().any(|n| n == "test-pub"));
}

#[test]
fn shared_memory_is_private_to_the_user() {
    use std::os::unix::fs::PermissionsExt;
    // Other users must not read or write any segment of ours (issue: security).
    let (a, _b) = pair("perm");
    let _pub = a.publisher(&channels::MACHINE_STATE).unwrap();
    let mut checked = 0;
    for entry in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if !name.starts_with("iox2_") {
            continue;
        }
        let Ok(meta) = entry.metadata() else { continue };
        let mode = meta.permissions().mode() & 0o777;
        assert_eq!(mode & 0o077, 0, "{name} is accessible to others: {mode:o}");
        checked += 1;
    }
    assert!(checked > 0, "no iceoryx2 segment found in /dev/shm");
    // The set's own root (exc_bus::ROOT_ENV, else /tmp/exc-iceoryx2-<uid>), not iceoryx2's
    // shared /tmp/iceoryx2: closed to others, and nothing in it writable by them.
    use std::os::unix::fs::MetadataExt;
    let uid = std::fs::metadata("/proc/self").unwrap().uid();
    let root = std::env::var_os(exc_bus::ROOT_ENV)
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| format!("/tmp/exc-iceoryx2-{uid}").into());
    let mode = std::fs::metadata(&root).unwrap().permissions().mode() & 0o777;
    assert_eq!(
        mode & 0o077,
        0,
        "{} is open to others: {mode:o}",
        root.display()
    );
    for entry in walk(&root) {
        let mode = std::fs::symlink_metadata(&entry)
            .unwrap()
            .permissions()
            .mode()
            & 0o777;
        assert_eq!(mode & 0o002, 0, "{entry:?} is writable by others");
    }
}

/// Every path under `dir`.
fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = entry.path();
        if entry.file_type().is_ok_and(|t| t.is_dir()) {
            out.extend(walk(&path));
        }
        out.push(path);
    }
    out
}

#[test]
fn a_channel_has_one_writer_and_a_second_is_refused() {
    // Issue 13: a second process with the set's prefix published forged machine states
    // that the controller used.
    let (a, b) = pair("one-writer");
    let _writer = a.publisher(&channels::MACHINE_STATE).unwrap();
    let error = b
        .publisher(&channels::MACHINE_STATE)
        .err()
        .expect("refused");
    let text = error.to_string();
    assert!(
        text.contains("machine_state") && text.contains("already has its writer"),
        "{text}"
    );
    // Subscribers are any number; every process beats on the heartbeat channel.
    let _reader = b.subscriber(&channels::MACHINE_STATE).unwrap();
    let _beat_a = a.publisher(&channels::HEARTBEAT).unwrap();
    let _beat_b = b.publisher(&channels::HEARTBEAT).unwrap();
    // When the writer is gone, a new one may take its place (a restarted process).
    drop(_writer);
    let _again = b.publisher(&channels::MACHINE_STATE).unwrap();
}

/// A 1 kHz stream from another thread into a loop that waits predictively on it, with a
/// second input on the same loop; the stream stops after `publish_ms`.
#[test]
fn a_predictive_wait_loses_nothing_serves_other_inputs_and_stops_polling_a_silent_stream() {
    let (a, b) = pair("predict");
    let prefix = a.prefix().clone();
    let states = b.subscriber(&channels::MACHINE_STATE).unwrap();
    let beats = b.subscriber(&channels::ENABLE_LEASE).unwrap();
    let (sent_states, publish_ms) = (200u64, 200u64);
    let sender = std::thread::spawn(move || {
        let bus = Bus::with_prefix("test-sender", prefix).unwrap();
        let mut publisher = bus.publisher(&channels::MACHINE_STATE).unwrap();
        let mut other = bus.publisher(&channels::ENABLE_LEASE).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let start = exc_bus::monotonic_ns();
        for k in 0..sent_states {
            exc_bus::sleep_until_ns(start + k * 1_000_000);
            publisher.publish(MachineState::default(), k).unwrap();
            // Another input between the samples: it must wake the loop while it polls.
            if k % 10 == 5 {
                other
                    .publish(exc_messages::EnableLease::default(), k)
                    .unwrap();
            }
        }
    });
    let clock = RealtimeClock;
    let process = ProcessLoop::new(&b, &clock).unwrap();
    let on_state = process.on_data(&states).unwrap();
    let on_beat = process.on_data(&beats).unwrap();
    let _housekeeping = process.every(Duration::from_millis(10)).unwrap();
    let wait = predictive_1khz();
    process.predict(&on_state, Some(wait)).unwrap();
    assert!(
        process.predict(&on_beat, Some(wait)).is_err(),
        "one input per loop"
    );
    let (mut got, mut beats_got) = (0u64, 0u64);
    let mut polled_at_silence = None;
    let start = Instant::now();
    process
        .run(|wake| {
            if wake.is(&on_state) {
                got += states.drain(|_| {}).unwrap();
            }
            if wake.is(&on_beat) {
                beats_got += beats.drain(|_| {}).unwrap();
            }
            let elapsed = start.elapsed();
            if elapsed > Duration::from_millis(50 + publish_ms + 50) && polled_at_silence.is_none()
            {
                polled_at_silence = Some(process.prediction_stats());
            }
            if elapsed > Duration::from_millis(50 + publish_ms + 300) {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .unwrap();
    sender.join().unwrap();
    let stats = process.prediction_stats();
    assert_eq!(got, sent_states, "every state received");
    assert_eq!(beats_got, sent_states / 10, "the other input served");
    assert!(stats.caught + stats.missed > 0, "it polled: {stats:?}");
    // 250 ms of silence: at most a few windows (4 periods) were polled for after it.
    let at_silence = polled_at_silence.unwrap();
    assert_eq!(stats, at_silence, "no polling for a silent stream");
    // A window per sample at most, each 250 µs; a window's wall time includes any
    // preemption of the poller (two cores shared with a build: 366 µs on average once),
    // so the bound is two windows each. Polling through the periods would be ≥ 1 ms each.
    let windows = stats.caught + stats.missed;
    assert!(
        windows <= sent_states && stats.polled_ns < windows * 2 * 250_000,
        "polled at most a window per sample: {stats:?}"
    );
}

/// A predictive wait on a 1 kHz stream: 80 µs ahead, at most 250 µs of polling.
fn predictive_1khz() -> exc_bus::PredictiveWait {
    exc_bus::PredictiveWait::new(
        Duration::from_millis(1),
        Duration::from_micros(80),
        Duration::from_micros(250),
    )
    .unwrap()
}

/// The predictive wait finds a sample in its queue before its wake-up is sent and leaves
/// the wake-up to the WaitSet: every sample is handled once, and the input's deadline
/// sees every one of them (no miss while the stream runs).
#[test]
fn a_sample_found_by_polling_is_handled_once_and_still_meets_its_deadline() {
    let (a, b) = pair("predict-probe");
    let prefix = a.prefix().clone();
    let states = b.subscriber(&channels::MACHINE_STATE).unwrap();
    let sent_states = 300u64;
    let sender = std::thread::spawn(move || {
        let bus = Bus::with_prefix("test-sender", prefix).unwrap();
        let mut publisher = bus.publisher(&channels::MACHINE_STATE).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let start = exc_bus::monotonic_ns();
        for k in 0..sent_states {
            exc_bus::sleep_until_ns(start + k * 1_000_000);
            let mut state = MachineState::default();
            state.header.seq = k;
            publisher.publish(state, k).unwrap();
        }
    });
    let clock = RealtimeClock;
    let process = ProcessLoop::new(&b, &clock).unwrap();
    let on_state = process
        .on_data_within(&states, Duration::from_millis(5))
        .unwrap();
    let wait = predictive_1khz();
    process.predict(&on_state, Some(wait)).unwrap();
    // Wakes the loop to see that the stream is over (no deadline of its own).
    let _check = process.every(Duration::from_millis(1)).unwrap();
    let (mut got, mut wakes) = (0u64, 0u64);
    let mut last_at = None;
    // Misses when the last state came: a silence after the stream is one.
    let mut misses_while_streaming = None;
    process
        .run(|wake| {
            if wake.is(&on_state) {
                wakes += 1;
                got += states.drain(|_| {}).unwrap();
                last_at = Some(Instant::now());
                if got == sent_states && misses_while_streaming.is_none() {
                    misses_while_streaming = Some(process.stats().deadline_misses);
                }
            }
            // Stopped 2 ms after the last state (or wake-up).
            let stream_over = got == sent_states
                && last_at.is_some_and(|t| t.elapsed() > Duration::from_millis(2));
            if stream_over || last_at.is_some_and(|t| t.elapsed() > Duration::from_secs(2)) {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .unwrap();
    sender.join().unwrap();
    let stats = process.prediction_stats();
    assert_eq!(got, sent_states, "every state received once: {stats:?}");
    assert!(stats.caught > 0, "states found by polling: {stats:?}");
    // Each found sample's wake-up still reaches the WaitSet: a second wake, empty.
    assert!(
        wakes > sent_states,
        "{wakes} wakes for {sent_states} states"
    );
    assert_eq!(
        misses_while_streaming,
        Some(0),
        "no deadline missed while the stream ran: {stats:?}, {:?}, {wakes} wakes",
        process.stats()
    );
}

/// A lockstep loop that polls, on a set's wake-up board: it answers each message it gets
/// with the next one (sent while it polls), and after `idle_after` of them it goes quiet
/// long enough to block before a last one comes on its 5 ms tick. With `outsider`, a
/// reader not on the board listens too. Returns (received, wake-ups the publishing bus
/// skipped while it polled, whether the last message's wake-up was skipped).
fn polling_loop(test: &str, outsider: bool) -> (u64, u64, bool) {
    const BURST: u64 = 50;
    let prefix = unique_prefix(test);
    let a = Bus::with_prefix("test-pub", prefix.clone())
        .unwrap()
        .with_wake_board(true)
        .unwrap();
    let b = Bus::with_prefix("test-sub", prefix.clone())
        .unwrap()
        .with_wake_board(true)
        .unwrap();
    let c = Bus::with_prefix("test-outsider", prefix).unwrap();
    let _outside = outsider.then(|| c.subscriber(&channels::MACHINE_STATE).unwrap());
    let subscriber = b.subscriber(&channels::MACHINE_STATE).unwrap();
    let mut publisher = a.publisher(&channels::MACHINE_STATE).unwrap();
    let clock = LockstepClock::new();
    let process = ProcessLoop::new(&b, &clock)
        .unwrap()
        .polls_in_lockstep(true);
    let data = process.on_data(&subscriber).unwrap();
    let tick = process.every(Duration::from_millis(5)).unwrap();
    let (mut got, mut skipped_in_burst, mut last_skipped) = (0u64, 0, None);
    let mut quiet_since = None;
    let start = Instant::now();
    process
        .run(|wake| {
            // One message a wake: the answer is found by the loop, not by this receive.
            if wake.is(&data)
                && let Some(state) = subscriber.receive().unwrap()
            {
                assert_eq!(state.header.seq, got, "in order, none lost");
                got += 1;
                if got < BURST {
                    publisher.publish(MachineState::default(), got).unwrap();
                } else if got == BURST {
                    skipped_in_burst = a.wakeups_skipped();
                    quiet_since = Some(Instant::now());
                }
            }
            if wake.is(&tick) {
                if got == 0 && publisher.sent() == 0 {
                    publisher.publish(MachineState::default(), 0).unwrap();
                }
                // Quiet for well over the 2 ms the loop polls after data: it blocks.
                if quiet_since.is_some_and(|t| t.elapsed() > Duration::from_millis(20))
                    && publisher.sent() == BURST
                {
                    let before = a.wakeups_skipped();
                    publisher.publish(MachineState::default(), BURST).unwrap();
                    last_skipped = Some(a.wakeups_skipped() > before);
                }
            }
            if got > BURST || start.elapsed() > Duration::from_secs(10) {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .unwrap();
    std::fs::remove_file(b.wake_board_path()).unwrap();
    (
        got,
        skipped_in_burst,
        last_skipped.expect("the last message was sent"),
    )
}

#[test]
fn a_polling_lockstep_loop_is_woken_only_when_it_may_sleep_and_gets_every_message() {
    let (got, skipped, last_skipped) = polling_loop("wake-board", false);
    assert_eq!(
        got, 51,
        "every message, the last one after the loop blocked"
    );
    // The first answers go out from the wake-up's callback, before the loop polls.
    assert!(
        skipped >= 40,
        "wake-ups skipped while it polled: {skipped} of 49"
    );
    assert!(!last_skipped, "a loop that may sleep is woken");
}

#[test]
fn a_reader_off_the_board_is_always_woken() {
    let (got, skipped, last_skipped) = polling_loop("wake-board-outsider", true);
    assert_eq!(got, 51);
    assert_eq!(
        (skipped, last_skipped),
        (0, false),
        "a listener not polling is woken"
    );
}
