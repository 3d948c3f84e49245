//! Diagnosis: identify the thesis model from a bench recording (eq 49–56), locate where simulation and
//! recording differ, name the missing physics from a library of candidate effects, model it and show the
//! fit improve on held-out data.
//!
//! May use `dogsync-base`, `dogsync-physics`, `dogsync-can` (reading recordings) and `dogsync-plant`
//! (the bench frame type); no tokio, no sockets.
//!
//! Input is only what a recording holds ([`Recording`]): sensor frames and the commanded duty. Nothing
//! here can read what a bench scenario hid.

pub mod calibrate;
pub mod effects;
pub mod fit;
pub mod identify;
pub mod judge;
pub mod locate;
pub mod recording;
pub mod report;
pub mod segment;
pub mod simulate;
pub mod stats;

pub use recording::Recording;

/// Errors of the diagnosis.
#[derive(Debug, thiserror::Error)]
pub enum DiagnoseError {
    #[error("recording has no usable stretch: {0}")]
    NoSegments(String),
    #[error("recording is too short or empty: {0}")]
    Empty(String),
    #[error("cannot read recording {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("identification failed: {0}")]
    Identify(String),
    #[error("cannot write {path}: {reason}")]
    Write { path: String, reason: String },
    #[error("statistics: {0}")]
    Stats(String),
}
