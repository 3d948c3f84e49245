//! Synchronizer of the main gearbox (thesis Chapter 3): pressure observer, look-up curves, the
//! thesis' look-up algorithm with its two sub-algorithms, and three prior-art baselines behind the
//! same [`Controller`] interface. Pure: `step(now, inputs) -> outputs`, no I/O, no allocation per cycle.
//!
//! May use `dogsync-base` and `dogsync-physics`; no CAN, no tokio, no I/O but loading a look-up table.
pub mod baselines;
pub mod curves;
pub mod lut;
pub mod observer;
pub mod stuck;
pub mod synchronizer;
pub mod timing;

pub use synchronizer::{Controller, SyncInputs, SyncMode, SyncOutputs, SyncPhase, Synchronizer};

use dogsync_physics::params::Rig;

/// Errors of the synchronizer module (tables, curve generation).
#[derive(Debug, thiserror::Error)]
pub enum SyncError {
    #[error("cannot access look-up table {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error(
        "look-up table {path} is not valid JSON for format {}: {source}",
        lut::LUT_FORMAT_VERSION
    )]
    LutParse {
        path: String,
        source: serde_json::Error,
    },
    #[error("look-up table {path} has format version {found}, this build reads version {expected}; regenerate it with `dogsync curves`")]
    LutVersion {
        path: String,
        found: u32,
        expected: u32,
    },
    #[error("look-up table {path} was generated from parameters with hash {lut}, but the loaded parameters hash to {params}; regenerate it with `dogsync curves`")]
    LutHashMismatch {
        path: String,
        lut: String,
        params: String,
    },
    #[error("look-up table {path} has no curves for gear {gear} on the {rig:?} rig")]
    LutMissingGear { path: String, gear: u8, rig: Rig },
    #[error("gear {0} is not in the gear table")]
    UnknownGear(u8),
    #[error("curve generation for gear {gear} ({rig:?}) failed: {what}")]
    Curves { gear: u8, rig: Rig, what: String },
}

/// Shift phase of the gearbox I/O unit's sequencer (GBX_STATUS ShiftPhase, can-interface.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum ShiftPhase {
    #[default]
    InGear = 0,
    OpeningClutch = 1,
    ToNeutral = 2,
    InNeutral = 3,
    WaitingForDog = 4,
    DogMoving = 5,
    Engaged = 6,
    ToothOnTooth = 7,
    ClosingClutch = 8,
    NotAvailable = 15,
}

impl ShiftPhase {
    /// Wire value 0..8 (15 = n/a).
    pub fn code(self) -> u8 {
        self as u8
    }
    /// Decode the wire value; unknown values are n/a.
    pub fn from_code(c: u8) -> Self {
        use ShiftPhase::*;
        match c {
            0 => InGear,
            1 => OpeningClutch,
            2 => ToNeutral,
            3 => InNeutral,
            4 => WaitingForDog,
            5 => DogMoving,
            6 => Engaged,
            7 => ToothOnTooth,
            8 => ClosingClutch,
            _ => NotAvailable,
        }
    }
}

/// Split position requested by a gear (−1 low split = odd gears, +1 high split = even gears).
pub fn split_pos_of(gear: u8) -> f64 {
    if gear % 2 == 1 {
        -1.0
    } else {
        1.0
    }
}

/// Range position requested by a gear (−1 low range = gears 1–6, +1 high range = 7–12).
pub fn range_pos_of(gear: u8) -> f64 {
    if gear <= 6 {
        -1.0
    } else {
        1.0
    }
}
