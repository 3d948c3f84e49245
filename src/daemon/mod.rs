//! The gateway and plant daemons: typed configuration, scenarios, and the pure per-cycle cores that
//! the tokio shells in `cli::gateway` / `cli::plant` drive over a `Bus`.

pub mod config;
pub mod cycle_stats;
pub mod gateway;
pub mod gateway_loop;
pub mod notify;
pub mod plant_core;
pub mod plant_loop;
pub mod safety;
pub mod scenario;
pub mod schedule;
pub mod tc1_forward;
pub mod tc1_path;

/// Errors of the daemon configuration, scenarios and cores.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error("cannot read configuration {path}: {reason}")]
    ConfigRead { path: String, reason: String },
    #[error("invalid configuration {path} ({} problem{}):\n  - {}", problems.len(), if problems.len() == 1 { "" } else { "s" }, problems.iter().map(ToString::to_string).collect::<Vec<_>>().join("\n  - "))]
    ConfigInvalid {
        path: String,
        problems: Vec<config::ConfigProblem>,
    },
    #[error("cannot read scenario {path}: {reason}")]
    ScenarioRead { path: String, reason: String },
    /// The contract DBC files do not give the TX gate its allowlist.
    #[error("CAN contract: TX gate: {0}")]
    TxGate(dogsync_can::gate::Rejection),
    #[error("CAN contract: j1939.address: {0}")]
    Address(dogsync_can::j1939::J1939Error),
    #[error("CAN contract: TC1: {0}")]
    Tc1(dogsync_can::codec::CodecError),
    #[error("CAN contract: TC1 fast path: {0}")]
    Tc1FastPath(tc1_forward::Tc1Drop),
    #[error("CAN contract: {0}")]
    Wire(#[from] dogsync_can::wire::WireError),
    #[error("gateway set-up: {0}")]
    Setup(String),
    #[error("CAN bus {iface}: {reason}")]
    Bus { iface: String, reason: String },
    #[error("invalid scenario {path}:\n  - {}", problems.join("\n  - "))]
    ScenarioInvalid { path: String, problems: Vec<String> },
}
