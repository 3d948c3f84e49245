//! Diagnosis: identify the thesis model from a bench recording (eq 49–56), locate where simulation and
//! recording differ, name the missing physics from a library of candidate effects, model it and show the
//! fit improve on held-out data.
//!
//! May use `dogsync-base`, `dogsync-physics` (including the `[effects]` schema) and `dogsync-can`
//! (reading recordings, the bench frame type); not the plant; no tokio, no sockets.
//!
//! Input is only what a recording holds ([`Recording`]): sensor frames and the commanded duty. Nothing
//! here can read what a bench scenario hid.

pub mod calibrate;
pub mod effects;
pub mod engagement_fit;
pub mod fit;
pub mod identify;
pub mod judge;
pub mod locate;
pub mod recording;
pub mod report;
pub mod segment;
pub mod simulate;
pub mod structure;

pub use recording::Recording;

/// Errors of the diagnosis.
#[derive(Debug, thiserror::Error)]
pub enum DiagnoseError {
    #[error("recording has no usable stretch: no stretch with the clutch fully open in neutral of at least 0.5 s")]
    NoSegments,
    /// Fewer modelled stretches than the hold-out check needs.
    #[error("recording has no usable stretch: {found} modelled stretch(es); at least {need} are needed to hold one out")]
    FewSegments { found: usize, need: usize },
    #[error("recording is too short or empty: {origin}: {frames} GBX_SENSORS frames (need at least {need})")]
    Empty {
        origin: String,
        frames: usize,
        need: usize,
    },
    #[error("cannot read recording {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("identification failed: {0}")]
    Identify(#[from] IdentifyError),
    #[error("cannot write {path}: {reason}")]
    Write { path: String, reason: String },
    #[error("statistics: {0}")]
    Stats(#[from] dogsync_physics::engagement_stats::EngagementStatsError),
    #[error("statistics: {}: {reason}", file.display())]
    StatsGear {
        file: std::path::PathBuf,
        reason: dogsync_physics::params::ParamsError,
    },
}

/// Why the parameters could not be identified from a recording.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    /// Too few samples of one kind (`what`) for a direct estimate.
    #[error("only {found} {what} (need {need})")]
    TooFewSamples {
        what: &'static str,
        found: usize,
        need: usize,
    },
    /// The identified parameters leave their valid ranges (`problems` name each).
    #[error("the identified parameters are not physical: {}", problems.join("; "))]
    Unphysical { problems: Vec<String> },
    #[error("the identified effects are not physical: {0}")]
    UnphysicalEffects(dogsync_physics::effects::EffectError),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_recording_names_its_origin_and_frame_count() {
        let log = "(1.000000) vcan1 123#00\n(1.010000) vcan1 124#00\n";
        match Recording::from_candump(log.as_bytes(), "short.log") {
            Err(DiagnoseError::Empty {
                origin,
                frames,
                need,
            }) => {
                assert_eq!((origin.as_str(), frames, need), ("short.log", 0, 50));
            }
            other => panic!("{other:?}"),
        }
    }
}
