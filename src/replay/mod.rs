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
use dogsync_can::codec::CodecError;
use dogsync_can::wire::WireError;

/// What is wrong with a `--map` argument.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MapProblem {
    /// Not of the form `rec_iface=live_iface` (no `=`, or an empty side).
    #[error("expected rec_iface=live_iface")]
    Form,
    /// The recorded interface was mapped by an earlier `--map`.
    #[error("recorded interface {0} is mapped twice")]
    Twice(String),
}

/// Errors of replay, offline comparison and plotting.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A `--map` argument is not of the form `rec_iface=live_iface`, or maps a recorded interface twice.
    #[error("--map {arg}: {why}")]
    BadMap {
        /// The argument given.
        arg: String,
        /// What is wrong with it.
        why: MapProblem,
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
    /// A contract message of the closed loop cannot be encoded.
    #[error("encoding {message}")]
    Encode {
        /// The message (`TC1`, `GBX_SENSORS`, `GBX_STATUS`).
        message: &'static str,
        /// Why the codec refuses it.
        #[source]
        source: CodecError,
    },
    /// The DBC files lack a message or signal the offline replay reads.
    #[error("the DBC lacks {name}")]
    DbcLacks {
        /// The message (`GW_CSB_CMD`) or `Message.Signal` (`GW_CSB_CMD.DogEnable`).
        name: String,
        /// The codec's error.
        #[source]
        source: CodecError,
    },
    /// The DBC files lack a contract message or signal the gateway core exchanges.
    #[error("gateway core")]
    GatewayWire(#[source] WireError),
    /// The gateway core refuses the DBC files or its settings.
    #[error("gateway core")]
    GatewayCore(#[source] Box<crate::daemon::DaemonError>),
    /// The gearbox plant refuses an episode's configuration or initial state.
    #[error("plant")]
    Plant(#[source] dogsync_plant::PlantError),
    /// The I/O unit's sample time of an episode is not after its last one.
    #[error("I/O unit sample at {at:?} not after the last")]
    SampleOrder {
        /// The sample time (absolute log time).
        at: std::time::Duration,
    },
    /// A frame of a signal to plot has no time stamp.
    #[error("frame {frame} has no timestamp; plotting needs candump -l/-L or -t a logs")]
    Untimed {
        /// Number of the record in the log (1 = first).
        frame: usize,
    },
    /// A session file cannot be read.
    #[error("cannot read {}", path.display())]
    SessionRead {
        /// The file.
        path: std::path::PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A session file is not TOML of the session schema.
    #[error("invalid session {origin}")]
    SessionParse {
        /// The session file, as given.
        origin: String,
        /// The TOML error, naming the key.
        #[source]
        source: toml::de::Error,
    },
    /// A session file value is out of its range.
    #[error("invalid session {origin}: {problem}")]
    Session {
        /// The session file, as given.
        origin: String,
        /// Which value, and its range.
        problem: session::SessionError,
    },
}

impl ReplayError {
    /// Whether the command line prints this error's causes on its own line after `": "` (as
    /// [`dogsync_base::error::Chain`] does) rather than each below it: the errors whose message has
    /// always ended with the reason.
    pub fn causes_on_its_line(&self) -> bool {
        matches!(
            self,
            ReplayError::Encode { .. }
                | ReplayError::DbcLacks { .. }
                | ReplayError::GatewayWire(_)
                | ReplayError::GatewayCore(_)
                | ReplayError::Plant(_)
                | ReplayError::SessionRead { .. }
                | ReplayError::SessionParse { .. }
        )
    }
}
