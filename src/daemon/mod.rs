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
    Tc1FastPath(gateway::tc1_forward::Tc1Drop),
    #[error("CAN contract: {0}")]
    Wire(#[from] dogsync_can::wire::WireError),
    #[error("gateway set-up: {0}")]
    Setup(String),
    #[error("CAN bus {iface}: {reason}")]
    Bus { iface: String, reason: String },
    #[error("invalid scenario {path}:\n  - {}", problems.join("\n  - "))]
    ScenarioInvalid { path: String, problems: Vec<String> },
}
