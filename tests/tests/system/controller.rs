//! The controller process on the bus: it answers every machine-state sample with a joint
//! command and a force estimate stamped with the sample's time, follows the plan it is
//! sent (also one sent before it started), and holds — saying why — on a bad sample.

#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use exc_bus::{Bus, ServicePrefix};
use exc_headless::CycleSetup;
use exc_messages::{Header, MachineState, Validity, channels};
use exc_system_tests::{Proc, binary, unique_prefix, workspace};

#[test]
fn answers_each_state_follows_the_plan_and_holds_on_bad_data() {
    let prefix = unique_prefix("controller");
    let config = workspace().join("config");
    let bus = Bus::with_prefix("test-driver", ServicePrefix::new(&prefix).unwrap()).unwrap();
    let mut plans = bus.publisher(&channels::NOMINAL_PLAN).unwrap();
    let mut states = bus.publisher(&channels::MACHINE_STATE).unwrap();
    let commands = bus.subscriber(&channels::JOINT_COMMAND).unwrap();
    let estimates = bus.subscriber(&channels::FORCE_ESTIMATE).unwrap();

    // The plan goes out before the controller exists, and is re-offered as a planner does.
    let setup = CycleSetup::load(&config, "flat-clay", &[]).unwrap();
    let plan = setup.nominal_plan().unwrap();
    plans.publish(plan, 0).unwrap();
    let _controller = Proc::start(
        &binary("exc-controller"),
        &["--config", config.to_str().unwrap(), "--clock", "lockstep"],
        &prefix,
    );

    let start = setup.sim.start;
    let sample = |k: u64| MachineState {
        header: Header {
            seq: k,
            stamp_ns: k * 1_000_000,
            ..Default::default()
        },
        joint_angle_rad: start.into(),
        head_pressure_pa: [10e6, 8e6, 5e6],
        rod_pressure_pa: [0.5e6; 3],
        valid: Validity::ALL,
        ..Default::default()
    };
    // Send until the controller answers (it may still be starting), then step by step.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut first = None;
    let mut k = 1;
    while first.is_none() {
        assert!(Instant::now() < deadline, "the controller never answered");
        states.publish(sample(k), k * 1_000_000).unwrap();
        plans.publish(plan, k * 1_000_000).unwrap();
        std::thread::sleep(Duration::from_millis(20));
        first = commands.receive().unwrap().filter(|c| !c.hold);
        k += 1;
    }
    // The publisher numbers the samples; the command names the one it answers.
    let answer = |states: &mut exc_bus::Publisher<MachineState>, s: MachineState| {
        let seq = states.publish(s, s.header.stamp_ns).unwrap();
        let until = Instant::now() + Duration::from_secs(5);
        loop {
            assert!(Instant::now() < until, "no answer to state {seq}");
            if let Some(c) = commands.receive().unwrap()
                && c.state_seq == seq
            {
                return c;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    for _ in 0..50 {
        k += 1;
        // Its own plan again does not restart the cycle (the reference keeps moving).
        plans.publish(plan, k * 1_000_000).unwrap();
        let c = answer(&mut states, sample(k));
        assert!(!c.hold, "follows the plan: {}", c.hold_reason.as_str());
        assert_eq!(
            c.header.stamp_ns,
            k * 1_000_000,
            "stamped with the state's time"
        );
    }
    assert!(estimates.receive().unwrap().is_some_and(|e| e.valid));

    // A NaN pressure: hold, with the reason, and no estimate from it.
    k += 1;
    let mut bad = sample(k);
    bad.head_pressure_pa[1] = f64::NAN;
    let c = answer(&mut states, bad);
    assert!(c.hold);
    assert_eq!(c.hold_reason.as_str(), "state not finite");
    // Good data again: it follows again.
    k += 1;
    assert!(!answer(&mut states, sample(k)).hold);
}
