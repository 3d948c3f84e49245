//! The two daemons, each in its folder: [`gateway`] (the CAN gateway with the synchronizer) and
//! [`plant`] (the simulated truck side it talks to, for closed-loop tests). Each is a pure per-cycle
//! core, sans IO, and the tokio cycle loop that drives it over any `Bus` (`cli::gateway` /
//! `cli::plant` start them).
//!
//! What both share sits here: the typed configuration ([`config`]), the plant's scenarios
//! ([`scenario`]), the two buses and the outbox ([`side`]), the loops' clock ([`clock`]), their cycle
//! statistics ([`cycle_stats`]), systemd notification ([`notify`]), the playback timer
//! ([`schedule`]) and [`DaemonError`]. Imports point one way only: a daemon's modules use these shared
//! ones and each other within their folder without a circle, the shared modules use no daemon's, and
//! neither daemon's code uses the other's (only the plant core's tests run it against the gateway
//! core; `tools/module-cycles.py`, run by `tests/module_cycles.rs`, checks it).

pub mod clock;
pub mod config;
pub mod cycle_stats;
pub mod gateway;
pub mod notify;
pub mod plant;
pub mod scenario;
pub mod schedule;
pub mod side;

/// Errors of the daemon configuration, scenarios and cores.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A configuration file cannot be read.
    #[error("cannot read configuration {path}")]
    ConfigRead {
        /// The file, as given.
        path: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A configuration file is not TOML.
    #[error("cannot read configuration {path}")]
    ConfigParse {
        /// The file, as given.
        path: String,
        /// The TOML error, with line and column.
        #[source]
        source: toml::de::Error,
    },
    /// A configuration has one or more invalid keys or files; every problem is listed.
    #[error("invalid configuration {path} ({} problem{}):\n  - {}", problems.len(), if problems.len() == 1 { "" } else { "s" }, problems.iter().map(ToString::to_string).collect::<Vec<_>>().join("\n  - "))]
    ConfigInvalid {
        /// The file, as given.
        path: String,
        /// Each problem, with its key and where its value came from.
        problems: Vec<config::ConfigProblem>,
    },
    /// A scenario file cannot be read.
    #[error("cannot read scenario {path}")]
    ScenarioRead {
        /// The file, as given.
        path: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A scenario file is not TOML of the scenario schema.
    #[error("cannot read scenario {path}")]
    ScenarioParse {
        /// The file, as given.
        path: String,
        /// The TOML error, naming the key.
        #[source]
        source: toml::de::Error,
    },
    /// The contract DBC files do not give the TX gate its allowlist.
    #[error("CAN contract: TX gate: {0}")]
    TxGate(dogsync_can::gate::Rejection),
    /// The configured J1939 source address cannot be claimed (not in the claimable range).
    #[error("CAN contract: j1939.address: {0}")]
    Address(dogsync_can::j1939::J1939Error),
    /// The contract DBC files do not define TC1 as the gateway forwards it.
    #[error("CAN contract: TC1: {0}")]
    Tc1(dogsync_can::codec::CodecError),
    /// The TC1 fast path cannot be set up: the TX gate or the codec refuses TC1 as the contract has it.
    #[error("CAN contract: TC1 fast path: {0}")]
    Tc1FastPath(gateway::tc1_forward::Tc1Drop),
    /// The contract DBC files lack a message or signal the daemons exchange.
    #[error("CAN contract")]
    Wire(#[from] dogsync_can::wire::WireError),
    /// The contract DBC files do not load.
    #[error("{daemon} set-up: loading the DBC files")]
    Dbc {
        /// The daemon being set up (`gateway` or `plant`).
        daemon: &'static str,
        /// Why the files do not load.
        #[source]
        source: dogsync_can::CanError,
    },
    /// A configured source address cannot be pinned on a message.
    #[error("gateway set-up: {key}: pinning {message}")]
    PinSource {
        /// The configuration key of the address (`j1939.engine_sa`).
        key: &'static str,
        /// The message the address is pinned on.
        message: &'static str,
        /// Why the codec refuses the pin.
        #[source]
        source: dogsync_can::codec::CodecError,
    },
    /// The gearbox parameter file does not load.
    #[error("{daemon} set-up: files.gearbox_params {}", path.display())]
    Params {
        /// The daemon being set up (`gateway` or `plant`).
        daemon: &'static str,
        /// The file.
        path: std::path::PathBuf,
        /// Why it does not load.
        #[source]
        source: dogsync_physics::params::ParamsError,
    },
    /// The look-up table file does not load.
    #[error("gateway set-up: look-up table {}", path.display())]
    Lut {
        /// The file.
        path: std::path::PathBuf,
        /// Why it does not load.
        #[source]
        source: dogsync_sync::SyncError,
    },
    /// The look-up table cannot be generated from the parameters.
    #[error("gateway set-up: generating the look-up table")]
    LutGenerate(#[source] dogsync_sync::SyncError),
    /// The gearbox plant model refuses its configuration.
    #[error("plant set-up: cannot build the gearbox plant")]
    Plant(#[source] dogsync_plant::PlantError),
    /// The configured synchronizer cannot be built.
    #[error("gateway set-up: building the synchronizer")]
    Synchronizer(#[source] dogsync_sync::SyncError),
    /// `controller.algorithm` names no synchronizer.
    #[error("gateway set-up: controller.algorithm: {name:?} is not an algorithm")]
    Algorithm {
        /// The configured name.
        name: String,
    },
    /// The stuck-sensor detector refuses the parameters.
    #[error("gateway set-up: building the stuck-sensor detector")]
    StuckDetector(#[source] dogsync_sync::stuck::StuckError),
    /// The TC1 fast path thread does not start.
    #[error("gateway set-up: starting the TC1 fast path thread")]
    Thread(#[source] std::io::Error),
    /// A CAN bus cannot be opened.
    #[error("CAN bus {iface}")]
    Bus {
        /// The interface, or which bus it is.
        iface: String,
        /// Why it does not open.
        #[source]
        source: dogsync_can::bus::BusError,
    },
    /// A scenario file is invalid; every problem is listed.
    #[error("invalid scenario {path}:\n  - {}", problems.iter().map(ToString::to_string).collect::<Vec<_>>().join("\n  - "))]
    ScenarioInvalid {
        /// The file, as given.
        path: String,
        /// Each problem, naming its step or key.
        problems: Vec<scenario::ScenarioProblem>,
    },
}

impl DaemonError {
    /// Whether the command line prints this error's causes on its own line after `": "` (as
    /// [`dogsync_base::error::Chain`] does) rather than each below it: the read and bus errors,
    /// whose message has always ended with the reason.
    pub fn causes_on_its_line(&self) -> bool {
        matches!(
            self,
            DaemonError::ConfigRead { .. }
                | DaemonError::ConfigParse { .. }
                | DaemonError::ScenarioRead { .. }
                | DaemonError::ScenarioParse { .. }
                | DaemonError::Bus { .. }
        )
    }
}
