//! Layout and serialisation checks of the contract.

use std::mem::{align_of, size_of};

use super::*;

/// Sizes are part of the contract: a change breaks every running peer and every reader of
/// old shared memory, so it must be deliberate. iceoryx2 also refuses to connect ports whose
/// type name, size or alignment differ.
#[test]
fn sizes_and_alignment_are_as_documented() {
    assert_eq!(size_of::<Name>(), 32);
    assert_eq!(align_of::<Name>(), 1);
    assert_eq!(size_of::<Header>(), 48);
    assert_eq!(size_of::<CanFrame>(), 16);
    assert_eq!(size_of::<CanFrameBatch>(), 48 + 8 + 32 * 16);
    assert_eq!(size_of::<LidarPoint>(), 16);
    assert_eq!(size_of::<Validity>(), 4);
    for align in [
        align_of::<Header>(),
        align_of::<CanFrameBatch>(),
        align_of::<MachineState>(),
        align_of::<TerrainFeatures>(),
        align_of::<NominalPlan>(),
        align_of::<JointCommand>(),
        align_of::<ForceEstimate>(),
        align_of::<SupervisorStatus>(),
        align_of::<ControllerStatus>(),
        align_of::<SupervisorRequest>(),
        align_of::<EnableLease>(),
        align_of::<Heartbeat>(),
        align_of::<SimGroundTruth>(),
        align_of::<RecorderStatus>(),
        align_of::<PointCloudHeader>(),
    ] {
        assert_eq!(align, 8);
    }
    // Fixed size and small enough that a 1 kHz channel with a one-second buffer stays in
    // the low megabytes of shared memory.
    assert!(
        size_of::<MachineState>() <= 512,
        "{}",
        size_of::<MachineState>()
    );
    // A plan is published once a cycle (1 Hz buffers hold a few); its force pattern
    // (2 × 256 samples) is most of it.
    assert!(
        size_of::<NominalPlan>() <= 8192,
        "{}",
        size_of::<NominalPlan>()
    );
    assert!(size_of::<SimGroundTruth>() <= 512);
}

#[test]
fn every_typed_channel_is_listed_once() {
    let names: Vec<_> = channels::ALL.iter().map(|c| c.name).collect();
    let mut unique = names.clone();
    unique.sort_unstable();
    unique.dedup();
    assert_eq!(names.len(), unique.len(), "duplicate channel name");
    assert_eq!(
        channels::MACHINE_STATE.info().kind,
        channels::ChannelKind::MachineState
    );
    assert_eq!(channels::HEARTBEAT.info().name, "heartbeat");
    assert_eq!(channels::RECORDER_STATUS.info().name, "recorder/status");
}

#[test]
fn prefix_validation_and_service_names() {
    let prefix = channels::ServicePrefix::new("test-42/a").unwrap();
    assert_eq!(
        prefix.service_name("machine_state"),
        "test-42/a/machine_state"
    );
    assert_eq!(
        prefix.channel_of("test-42/a/can/from_machine"),
        Some("can/from_machine")
    );
    assert_eq!(prefix.channel_of("test-42/ab/machine_state"), None);
    for bad in ["", "/x", "x/", "a//b", "sp ace", "ü"] {
        assert!(channels::ServicePrefix::new(bad).is_err(), "{bad:?}");
    }
}

#[test]
fn json_reads_back_to_the_same_message() {
    let state = MachineState {
        header: Header {
            seq: 7,
            stamp_ns: 1_000_000,
            source: Name::new("sensor-driver"),
        },
        joint_angle_rad: [0.5, -1.0, -0.25],
        valid: Validity::ALL,
        ..Default::default()
    };
    let json = serde_json::to_value(state).unwrap();
    assert_eq!(json["header"]["source"], "sensor-driver");
    assert_eq!(json["valid"]["joints"], true);
    let back: MachineState = serde_json::from_value(json).unwrap();
    assert_eq!(back, state);

    let mut batch = CanFrameBatch::default();
    batch
        .frames
        .push(CanFrame {
            id: 0x18FF_1001,
            extended: true,
            len: 8,
            data: [1, 2, 3, 4, 5, 6, 7, 8],
        })
        .unwrap();
    let json = serde_json::to_value(batch).unwrap();
    assert_eq!(json["frames"].as_array().unwrap().len(), 1);

    let status = SupervisorStatus {
        halt_reason: HaltReason::ForceOverload,
        ..Default::default()
    };
    let json = serde_json::to_value(status).unwrap();
    assert_eq!(json["halt_reason"], "force_overload");
}

#[test]
fn schemas_describe_the_json() {
    let schema = serde_json::to_value(schemars::schema_for!(MachineState)).unwrap();
    let props = &schema["properties"];
    assert!(props.get("joint_angle_rad").is_some());
    assert!(props.get("header").is_some());
    let schema = serde_json::to_value(schemars::schema_for!(NominalPlan)).unwrap();
    assert!(schema.to_string().contains("maxItems"));
}

#[test]
fn a_ground_profile_interpolates_and_holds_its_ends() {
    let p = GroundProfile {
        x0_m: 5.0,
        step_m: 0.5,
        z_m: FixedVec::from_slice(&[-2.0, -1.0, -1.0]).unwrap(),
        observed: FixedVec::default(),
    };
    assert_eq!(p.z_at(5.25), Some(-1.5));
    assert!(
        (0..3).all(|k| p.observed(k)),
        "without flags every cell was seen"
    );
    let holed = GroundProfile {
        observed: FixedVec::from_slice(&[true, false, true]).unwrap(),
        ..p
    };
    assert!(holed.observed(0) && !holed.observed(1) && holed.observed(2));
    assert!(!holed.observed(3), "no cell beyond the flags");
    assert_eq!(p.z_at(5.75), Some(-1.0));
    assert_eq!(p.z_at(0.0), Some(-2.0));
    assert_eq!(p.z_at(99.0), Some(-1.0));
    assert_eq!(GroundProfile::default().z_at(5.0), None);
    let one = GroundProfile {
        z_m: FixedVec::from_slice(&[-2.0]).unwrap(),
        ..p
    };
    assert_eq!(one.z_at(7.0), Some(-2.0));
    // A plan from before the profile (its JSON without `ground`) still reads.
    let mut json = serde_json::to_value(NominalPlan::default()).unwrap();
    json.as_object_mut().unwrap().remove("ground");
    let plan: NominalPlan = serde_json::from_value(json).unwrap();
    assert_eq!(plan.ground, GroundProfile::default());
    // ... and one from before the observed flags.
    let mut json = serde_json::to_value(p).unwrap();
    json.as_object_mut().unwrap().remove("observed");
    let old: GroundProfile = serde_json::from_value(json).unwrap();
    assert_eq!(old, p);
}
