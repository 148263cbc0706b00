//! What the log tests share.

use exc_messages::{Header, MachineState, Name};

/// A machine state numbered `seq`, stamped `seq` ms, its boom angle `seq` mrad.
pub fn state(seq: u64) -> MachineState {
    MachineState {
        header: Header {
            seq,
            stamp_ns: 1_000_000 * seq,
            source: Name::new("test"),
        },
        joint_angle_rad: [seq as f64 * 1e-3, 0.0, 0.0],
        ..Default::default()
    }
}
