//! Model-mismatch diagnosis: identify the thesis model from a bench recording (eq 49–56), locate where
//! simulation and recording differ, name the missing physics from a library of candidate effects, model
//! it and show the fit improve on held-out data. May use `dogsync-base`, `dogsync-physics` (including the
//! `[effects]` schema, [`dogsync_physics::effects`]) and `dogsync-can` (reading recordings of any log
//! format, the bench frame type); not the plant; no tokio, no sockets; I/O only reading the recording
//! and writing reports.
//!
//! Input is only what a recording holds ([`Recording`]): sensor frames and the commanded duty. Nothing
//! here can read what a bench scenario hid.
//!
//! Read first: [`Recording`] → [`identify::identify`] → [`judge::diagnose`] → [`judge::Diagnosis`]
//! (the `diagnose --json` output).
//!
//! - [`recording`]: the measured time series in SI units, built from decoded frames.
//! - [`segment`]: the modelled stretches and the phase of every sample.
//! - [`simulate`]: the input side in neutral plus the chamber under the recorded duty (eq 30, 37–44),
//!   with the candidate effects as optional extensions ([`simulate::ModelParams`]).
//! - [`identify`]: the direct estimates (eq 49–56) refined by a fit of the time series.
//! - [`fit`]: Levenberg–Marquardt on noise-normalised residuals, fit %, whiteness statistics.
//! - [`effects`]: the candidate library ([`effects::Effect`]).
//! - [`locate`]: which signal, phase, stretches and times misfit; whiteness; duty cross-correlation.
//! - [`calibrate`]: thresholds, dispersion and the bootstrap null of the whiteness statistics.
//! - [`judge`]: candidates refitted and judged on held-out stretches, forward selection, the verdict.
//! - [`structure`]: residual-structure probes for physics outside the library (countershaft torque
//!   ripple, stick-slip breakaway torque).
//! - [`report`]: the `identify` JSON and the diagnosis SVG.
//! - [`engagement_fit`]: the same questions asked of engagement statistics (`diagnose --stats`).
#![deny(missing_docs)]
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
    /// The recording has no stretch the model covers.
    #[error("recording has no usable stretch: no stretch with the clutch fully open in neutral of at least 0.5 s")]
    NoSegments,
    /// Fewer modelled stretches than the hold-out check needs.
    #[error("recording has no usable stretch: {found} modelled stretch(es); at least {need} are needed to hold one out")]
    FewSegments {
        /// Modelled stretches found.
        found: usize,
        /// Stretches needed.
        need: usize,
    },
    /// The recording is empty or too short.
    #[error("recording is too short or empty: {origin}: {frames} GBX_SENSORS frames (need at least {need})")]
    Empty {
        /// The recording.
        origin: String,
        /// GBX_SENSORS frames it has.
        frames: usize,
        /// GBX_SENSORS frames needed.
        need: usize,
    },
    /// A recording could not be read.
    #[error("cannot read recording {path}")]
    Read {
        /// The recording.
        path: String,
        /// What went wrong.
        #[source]
        source: ReadError,
    },
    /// The identification failed.
    #[error("identification failed")]
    Identify(#[from] IdentifyError),
    /// An output file could not be written.
    #[error("cannot write {path}")]
    Write {
        /// The output file.
        path: String,
        /// What went wrong.
        #[source]
        source: WriteError,
    },
    /// The engagement statistics could not be evaluated.
    #[error("statistics")]
    Stats(#[from] dogsync_physics::engagement_stats::EngagementStatsError),
    /// A gear of the statistics file is not in the gear table.
    #[error("statistics: {}: {reason}", file.display())]
    StatsGear {
        /// The statistics file.
        file: std::path::PathBuf,
        /// The parameter error.
        reason: dogsync_physics::params::ParamsError,
    },
}

/// Why a recording could not be read ([`DiagnoseError::Read`]).
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The log file does not open or does not parse.
    #[error(transparent)]
    Log(#[from] dogsync_can::logfmt::LogError),
    /// The contract codec lacks a message the recording is read by.
    #[error(transparent)]
    Codec(#[from] dogsync_can::codec::CodecError),
    /// A frame of the log has no time stamp.
    #[error("frame {frame} has no time stamp (record with candump -l or -t a)")]
    NoTimeStamp {
        /// The frame's number in the log, 1-based.
        frame: u64,
    },
}

impl From<dogsync_can::candump::CandumpError> for ReadError {
    fn from(e: dogsync_can::candump::CandumpError) -> Self {
        ReadError::Log(e.into())
    }
}

/// Why an output file could not be written ([`DiagnoseError::Write`]).
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The figure could not be saved.
    #[error(transparent)]
    Svg(#[from] dogsync_base::svg::SvgError),
    /// The parameter file does not serialize.
    #[error(transparent)]
    Toml(#[from] toml::ser::Error),
}

/// Why the parameters could not be identified from a recording.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    /// Too few samples of one kind (`what`) for a direct estimate.
    #[error("only {found} {what} (need {need})")]
    TooFewSamples {
        /// What was counted.
        what: &'static str,
        /// How many there are.
        found: usize,
        /// How many are needed.
        need: usize,
    },
    /// The identified parameters leave their valid ranges (`problems` name each).
    #[error(
        "the identified parameters are not physical: {}",
        dogsync_physics::params::join_problems(problems, "; ")
    )]
    Unphysical {
        /// One problem per parameter out of range.
        problems: Vec<dogsync_physics::params::ParamProblem>,
    },
    /// The identified effect parameters leave their valid ranges.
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
