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
    /// A `--map` argument is not of the form `rec_iface=live_iface`, or maps a recorded interface twice.
    #[error("--map {arg}: {why}")]
    BadMap {
        /// The argument given.
        arg: String,
        /// What is wrong with it.
        why: String,
    },
    /// The candump log cannot be read or parsed.
    #[error("reading the log")]
    Read(#[from] CandumpError),
    /// A log file cannot be read or parsed in its format (`dogsync_can::logfmt`).
    #[error(transparent)]
    Log(#[from] dogsync_can::logfmt::LogError),
    /// A bus refused a frame during playback.
    #[error("sending frame {frame} to {target}")]
    Send {
        /// The interface it was sent to.
        target: String,
        /// Number of the frame in the playback (1 = first).
        frame: u64,
        /// The bus error.
        source: BusError,
    },
    /// A signal name in no message of the DBC files; `close` are the nearest `Message.Signal` names.
    #[error("unknown signal {name:?} ({})", if close.is_empty() { "no similar names in the DBC".to_string() } else { format!("close matches: {}", close.join(", ")) })]
    UnknownSignal {
        /// The signal name given.
        name: String,
        /// The nearest `Message.Signal` names.
        close: Vec<String>,
    },
    /// A bare signal name that several messages define; `candidates` are the `Message.Signal` forms.
    #[error("signal {name:?} is in several messages; write one of: {}", candidates.join(", "))]
    AmbiguousSignal {
        /// The signal name given.
        name: String,
        /// The `Message.Signal` names it could mean.
        candidates: Vec<String>,
    },
    /// Invalid input (session file, episode or contract encoding); the text says what and where.
    #[error("{0}")]
    Invalid(String),
    /// A session file value is out of its range.
    #[error("invalid session {origin}: {problem}")]
    Session {
        /// The session file, as given.
        origin: String,
        /// Which value, and its range.
        problem: session::SessionError,
    },
}
