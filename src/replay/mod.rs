//! Replaying candump logs: re-injection onto buses with drift-free scaled timing ([`play`]),
//! offline re-computation of the observer and synchronizer on recorded inputs, and signal series
//! for plots ([`series`]).
pub mod closed_loop;
pub mod offline;
pub mod play;
pub mod series;
pub mod session;

use dogsync_can::bus::BusError;
use dogsync_can::candump::CandumpError;

/// Errors of replay, offline comparison and plotting.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("--map {arg}: {why}")]
    BadMap { arg: String, why: String },
    #[error("reading the log: {0}")]
    Read(#[from] CandumpError),
    #[error(transparent)]
    Log(#[from] dogsync_can::logfmt::LogError),
    #[error("sending frame {frame} to {target}: {source}")]
    Send {
        target: String,
        frame: u64,
        source: BusError,
    },
    /// A signal name in no message of the DBC files; `close` are the nearest `Message.Signal` names.
    #[error("unknown signal {name:?} ({})", if close.is_empty() { "no similar names in the DBC".to_string() } else { format!("close matches: {}", close.join(", ")) })]
    UnknownSignal { name: String, close: Vec<String> },
    /// A bare signal name that several messages define; `candidates` are the `Message.Signal` forms.
    #[error("signal {name:?} is in several messages; write one of: {}", candidates.join(", "))]
    AmbiguousSignal {
        name: String,
        candidates: Vec<String>,
    },
    #[error("{0}")]
    Invalid(String),
    #[error("invalid session {origin}: {problem}")]
    Session {
        origin: String,
        problem: session::SessionError,
    },
}
