//! The plant simulator: the physical world the controller digs in when there is no machine.
//!
//! It replaces the CM Labs Vortex simulator the thesis used (thesis §4.1; DESIGN §8).
//!
//! * [`soil`] — soil presets (clay, gravel, sand, from `config/soil.toml`), the Fundamental
//!   Earthmoving Equation (Reece 1964; McKyes 1985) plus the terms a real bucket adds
//!   (cutting-lip penetration, the heap ahead of the lip as surcharge), the bucket's heap
//!   by medium (repose angle, Culmann's critical height), and Zelenin's empirical band to
//!   check them against.
//! * [`terrain`] — the height profile z(x) in the digging plane, cut by the bucket's
//!   cutting edge and refilled by spill with exact volume bookkeeping, and the obstacles
//!   (pipe, boulder) bedded in it, met by the bucket's lip and shell in compliant contact.
//! * [`machine`], [`base`], [`world`] — the arm's dynamics and hydraulics (on
//!   `exc-model`), the base that tips and slides when the loads exceed its hold, and the
//!   plant that joins them with soil and terrain; [`sensors`], [`lidar`] — what the
//!   machine's sensors would report.
//! * [`scenario`], [`trajectory`], [`open_loop`] — the scenario files of DESIGN §9, taught
//!   paths, and one headless open-loop cycle.
//!
//! What it is not: no I/O beyond reading a config file on request, no clocks, no threads,
//! no globals. Everything is a pure function or a value stepped by its caller; the sim
//! process and the headless runner own time and transport.
//!
//! Conventions: SI units everywhere (the unit is in every name), the machine frame of
//! DESIGN §3 (x forward, z up, origin at the boom foot pin, ≈ 2 m above flat ground), and
//! forces are the forces *on the tool* unless a doc says otherwise.
//!
//! ```
//! use exc_plant::soil::{CutGeometry, SoilPresets, digging_resistance};
//!
//! let presets = SoilPresets::from_toml_str(
//!     r#"
//!     [preset.sand]
//!     density_kg_per_m3 = 1700.0
//!     cohesion_pa = 0.0
//!     adhesion_pa = 0.0
//!     internal_friction_deg = 32.0
//!     soil_tool_friction_deg = 21.0
//!     swell_factor = 1.12
//!     repose_angle_deg = 33.0
//!     loose_cohesion_pa = 0.0
//!     zelenin_blow_count_min = 1.0
//!     zelenin_blow_count_max = 4.0
//!     "#,
//!     "example",
//! )?;
//! let sand = presets.get("sand")?;
//! let cut = CutGeometry {
//!     depth_m: 0.3,
//!     width_m: 1.5,
//!     rake_angle_rad: 45f64.to_radians(),
//!     surcharge_pa: 0.0,
//!     lip_thickness_m: 0.035,
//! };
//! let force = digging_resistance(sand, &cut)?;
//! assert!(force.total_n > force.fee_n);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod base;
pub mod lidar;
pub mod machine;
pub mod open_loop;
pub mod scenario;
pub mod sensors;
pub mod simulator;
pub mod soil;
pub mod terrain;
pub mod trajectory;
pub mod weighing;
pub mod world;

/// A plant that cannot be built or cannot go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// Parameters, scenario or trajectory unusable (the text names the key or file).
    #[error("{0}")]
    Config(String),
    /// The simulation left the physically meaningful range (NaN, solver failure): the
    /// plant never returns a silent number.
    #[error("plant diverged: {0}")]
    Diverged(String),
}
