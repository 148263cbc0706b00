//! The supervisor process on the bus: it issues the enable lease once every critical
//! process and the machine state are live, and halts — latched, with the reason — when a
//! critical process falls silent, the state stream freezes, or the estimated force passes
//! the limit. Each test prints its detection time.

#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use exc_bus::{Bus, Publisher, ServicePrefix, monotonic_ns};
use exc_messages::{
    ForceEstimate, HaltReason, Heartbeat, MachineState, ProcessState, SupervisorState, Validity,
    channels,
};
use exc_system_tests::{Proc, binary, unique_prefix, workspace};

/// The critical processes of config/supervisor.toml, faked: one bus per name.
struct FakeSet {
    beats: Vec<Publisher<Heartbeat>>,
    state: Publisher<MachineState>,
    estimate: Publisher<ForceEstimate>,
    /// Publish NaN as the boom's head pressure.
    nan: bool,
    _buses: Vec<Bus>,
}

impl FakeSet {
    fn new(prefix: &str) -> Self {
        let buses: Vec<Bus> = ["sensor-driver", "controller", "planner"]
            .iter()
            .map(|name| Bus::with_prefix(name, ServicePrefix::new(prefix).unwrap()).unwrap())
            .collect();
        let beats = buses
            .iter()
            .map(|b| b.publisher(&channels::HEARTBEAT).unwrap())
            .collect();
        let state = buses[0].publisher(&channels::MACHINE_STATE).unwrap();
        let estimate = buses[1].publisher(&channels::FORCE_ESTIMATE).unwrap();
        Self {
            beats,
            state,
            estimate,
            nan: false,
            _buses: buses,
        }
    }

    /// One millisecond of a healthy set; `skip` names a process whose heartbeat stops.
    fn step(&mut self, k: u64, silent: Option<usize>, freeze_state: bool, force_n: f64) {
        let now = monotonic_ns();
        if k.is_multiple_of(50) {
            for (i, beat) in self.beats.iter_mut().enumerate() {
                if Some(i) != silent {
                    let h = Heartbeat {
                        pid: std::process::id(),
                        state: ProcessState::Running,
                        ..Default::default()
                    };
                    beat.publish(h, now).unwrap();
                }
            }
        }
        if !freeze_state {
            let mut s = MachineState {
                joint_angle_rad: [0.3, -1.4, -0.5],
                valid: Validity::ALL,
                ..Default::default()
            };
            if self.nan {
                s.head_pressure_pa[0] = f64::NAN;
            }
            self.state.publish(s, now).unwrap();
        }
        let e = ForceEstimate {
            valid: true,
            force_norm_n: force_n,
            ..Default::default()
        };
        self.estimate.publish(e, now).unwrap();
    }
}

struct Watch {
    leases: exc_bus::Subscriber<exc_messages::EnableLease>,
    statuses: exc_bus::Subscriber<exc_messages::SupervisorStatus>,
    _bus: Bus,
}

fn start(prefix: &str) -> (Proc, FakeSet, Watch) {
    let config = workspace().join("config");
    let bus = Bus::with_prefix("test-watch", ServicePrefix::new(prefix).unwrap()).unwrap();
    let watch = Watch {
        leases: bus.subscriber(&channels::ENABLE_LEASE).unwrap(),
        statuses: bus.subscriber(&channels::SUPERVISOR_STATUS).unwrap(),
        _bus: bus,
    };
    let set = FakeSet::new(prefix);
    let proc = Proc::start(
        &binary("exc-supervisor"),
        &["--config", config.to_str().unwrap()],
        prefix,
    );
    (proc, set, watch)
}

/// Runs the fake set (1 ms steps) until the supervisor enables, then applies `fault` from
/// step `k0` and returns the halt's status and the detection time from the fault.
fn halt_after(
    name: &str,
    fault: impl Fn(u64, &mut FakeSet),
) -> (exc_messages::SupervisorStatus, Duration) {
    let prefix = unique_prefix(name);
    let (_proc, mut set, watch) = start(&prefix);
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut k = 0;
    let mut enabled = false;
    while !enabled {
        assert!(Instant::now() < deadline, "never enabled");
        set.step(k, None, false, 50e3);
        k += 1;
        std::thread::sleep(Duration::from_millis(1));
        while let Some(l) = watch.leases.receive().unwrap() {
            enabled |= l.enabled && l.valid_until_ns > monotonic_ns();
        }
    }
    let since = Instant::now();
    let deadline = since + Duration::from_secs(10);
    loop {
        assert!(Instant::now() < deadline, "{name}: no halt");
        fault(k, &mut set);
        k += 1;
        std::thread::sleep(Duration::from_millis(1));
        while let Some(s) = watch.statuses.receive().unwrap() {
            if s.state == SupervisorState::Halted {
                let detected = since.elapsed();
                // The lease stops with the halt.
                std::thread::sleep(Duration::from_millis(20));
                let last = watch.leases.latest().unwrap().unwrap();
                assert!(!last.enabled, "{name}: lease after the halt");
                println!(
                    "{name}: {:?} ({}) detected {:.1} ms after the fault",
                    s.halt_reason,
                    s.halt_detail.as_str(),
                    detected.as_secs_f64() * 1e3
                );
                return (s, detected);
            }
        }
    }
}

#[test]
fn a_silent_critical_process_halts_within_its_heartbeat_deadline() {
    let (status, detected) = halt_after("sup-silent", |k, set| set.step(k, Some(1), false, 50e3));
    assert_eq!(status.halt_reason, HaltReason::ProcessSilent);
    assert_eq!(status.halt_detail.as_str(), "controller");
    // Deadline 350 ms after the last beat, which came up to 50 ms before the fault.
    assert!(detected < Duration::from_millis(600), "{detected:?}");
}

#[test]
fn a_frozen_state_stream_halts_as_stale() {
    let (status, detected) = halt_after("sup-stale", |k, set| set.step(k, None, true, 50e3));
    assert_eq!(status.halt_reason, HaltReason::StaleState);
    assert!(detected < Duration::from_millis(200), "{detected:?}");
}

#[test]
fn a_nan_in_the_state_halts_as_invalid_data() {
    let (status, detected) = halt_after("sup-nan", |k, set| {
        set.nan = true;
        set.step(k, None, false, 50e3)
    });
    assert_eq!(status.halt_reason, HaltReason::InvalidData);
    assert_eq!(status.halt_detail.as_str(), "state not finite");
    // Tolerated 5 ms (config/supervisor.toml), then latched.
    assert!(detected < Duration::from_millis(200), "{detected:?}");
}

#[test]
fn an_estimated_force_over_the_limit_halts_at_once() {
    let (status, detected) = halt_after("sup-force", |k, set| set.step(k, None, false, 400e3));
    assert_eq!(status.halt_reason, HaltReason::ForceOverload);
    assert!(status.halt_detail.as_str().contains("400.0 kN"));
    assert!(detected < Duration::from_millis(100), "{detected:?}");
}
