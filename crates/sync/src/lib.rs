//! Synchronizer of the main gearbox (thesis Chapter 3): the pressure observer, the look-up curves, the
//! thesis' look-up algorithm with its two sub-algorithms, three prior-art baselines behind the same
//! [`Controller`] interface, and the stuck-sensor detector. Pure and sans-IO: `step(now, inputs) ->
//! outputs`, time is an argument, no allocation per cycle. May use `dogsync-physics`
//! only; no CAN, no tokio, no sockets, no I/O but loading and writing a look-up table.
//!
//! Read first: [`SyncInputs`] → [`Controller::step`] → [`SyncOutputs`], then [`Synchronizer`] (the
//! frame every algorithm shares) and [`lut::GearCurves`] (what the algorithm looks up).
//!
//! - [`synchronizer`]: the frame ([`Synchronizer`]: observer, mismatch (3), selector (80), stage
//!   timing, aborts) and the thesis policy ([`synchronizer::ThesisPolicy`], Figure 54).
//! - [`observer`]: [`observer::PressureObserver`], p̂ integrated from the commanded duty (eq 39–44).
//! - [`lut`]: the versioned, parameter-hashed look-up table file ([`lut::Lut`]) and its curve types.
//! - [`curves`]: generation of the look-up curves from the physics (`dogsync curves`).
//! - [`baselines`]: the prior-art window, gradient and lead-time policies and
//!   [`baselines::by_name`].
//! - [`stuck`]: [`stuck::StuckSensorDetector`], a frozen input-shaft speed judged against the physics.
//! - [`timing`]: step-time measurement of a controller (benchmarks only, reads the wall clock).
//! - here: [`ShiftPhase`] (GBX_STATUS) and the split/range positions of a gear, [`SyncError`].
#![deny(missing_docs)]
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
    /// The table file could not be read or written.
    #[error("cannot access look-up table {path}")]
    Io {
        /// The table file.
        path: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    #[error(
        "look-up table {path} is not valid JSON for format {}: {source}",
        lut::LUT_FORMAT_VERSION
    )]
    /// The table file is not valid JSON of this format.
    LutParse {
        /// The table file.
        path: String,
        /// The JSON error, with line and column.
        source: serde_json::Error,
    },
    /// The table has another format version than this build reads.
    #[error("look-up table {path} has format version {found}, this build reads version {expected}; regenerate it with `dogsync curves`")]
    LutVersion {
        /// The table file.
        path: String,
        /// Version in the file.
        found: u32,
        /// Version this build reads ([`lut::LUT_FORMAT_VERSION`]).
        expected: u32,
    },
    /// The table was generated from other parameters than the loaded ones.
    #[error("look-up table {path} was generated from parameters with hash {lut}, but the loaded parameters hash to {params}; regenerate it with `dogsync curves`")]
    LutHashMismatch {
        /// The table file.
        path: String,
        /// Parameter hash stamped in the table.
        lut: String,
        /// Hash of the loaded parameters.
        params: String,
    },
    /// The table lacks the curves of a gear on a rig.
    #[error("look-up table {path} has no curves for gear {gear} on the {rig:?} rig")]
    LutMissingGear {
        /// The table file.
        path: String,
        /// The missing gear.
        gear: u8,
        /// The rig it is missing for.
        rig: Rig,
    },
    /// A gear number not in the gear table.
    #[error("gear {0} is not in the gear table")]
    UnknownGear(u8),
    /// Generating the curves of a gear failed.
    #[error("curve generation for gear {gear} ({rig:?}) failed: {what}")]
    Curves {
        /// The gear.
        gear: u8,
        /// The rig.
        rig: Rig,
        /// What failed.
        what: String,
    },
}

/// Shift phase of the gearbox I/O unit's sequencer (GBX_STATUS ShiftPhase, can-interface.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum ShiftPhase {
    /// 0: in gear.
    #[default]
    InGear = 0,
    /// 1: opening the main clutch.
    OpeningClutch = 1,
    /// 2: main shift moving to neutral.
    ToNeutral = 2,
    /// 3: in neutral (split/range shifting).
    InNeutral = 3,
    /// 4: waiting for the dog enable.
    WaitingForDog = 4,
    /// 5: sliding dog moving.
    DogMoving = 5,
    /// 6: engaged.
    Engaged = 6,
    /// 7: tooth-on-tooth (dog blocked on the faces).
    ToothOnTooth = 7,
    /// 8: closing the main clutch.
    ClosingClutch = 8,
    /// 15: not available.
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
