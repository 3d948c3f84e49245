//! The gateway daemon: the per-cycle core ([`core::GatewayCore`], sans IO) with its safe-state
//! authority ([`safety`]) and settings and counters ([`settings`]); the tokio cycle loop that drives
//! it over the vehicle and gearbox buses ([`cycle_loop`]); and the TC1 fast path, its pure decision
//! ([`tc1_forward`]) and the thread that moves the frames ([`tc1_path`]).

pub mod core;
pub mod cycle_loop;
pub mod safety;
pub mod settings;
pub mod tc1_forward;
pub mod tc1_path;
