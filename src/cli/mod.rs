//! Command-line subcommands. Each subcommand lives in its own module with its `Args` and `run`.
//! `anyhow` is used only here, at the binary edge.
pub mod bench;
pub mod bench_session;
pub mod blind;
pub mod cansock_echo;
pub mod convert;
pub mod curves;
pub mod decode;
pub mod diagnose;
pub mod gateway;
pub mod identify;
pub mod logs;
pub mod map;
pub mod plant;
pub mod plot;
pub mod prob;
pub mod replay;
pub mod replay_offline;
pub mod sim;
pub mod stats;
pub mod sync_session;
pub mod validate;
