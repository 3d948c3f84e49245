//! The shells around the pure layers: the gateway and plant daemons over CAN, replay of
//! recordings, and the in-process closed loop of plant and synchronizer. The daemons' cores are sans
//! IO (`step(now, …)`, time an argument); tokio, SocketCAN and systemd enter only in their cycle
//! loops, the replay's playback and the TC1 fast path thread. May use every library crate below but
//! `dogsync-diagnose` and `dogsync-blindgen` (the command-line interface's alone): `dogsync-base`
//! (PRNG, SVG), `dogsync-physics` (parameters and engagement models), `dogsync-can` (frames, DBC
//! codec, J1939, candump and other log formats, buses, TX gate, contract messages), `dogsync-sync`
//! (observer, synchronizer, curves) and `dogsync-plant` (gearbox plant). The command-line interface
//! is the binary's own and uses this library as `dogsync::`.
//!
//! Read first: [`daemon::config::GatewayConfig`] → [`daemon::gateway::cycle_loop::prepare`] →
//! [`daemon::gateway::core::GatewayCore`] (one control cycle of the gateway) →
//! [`daemon::gateway::cycle_loop::run`]; then [`daemon::plant::core::PlantCore`] (the truck side it
//! talks to) and [`sim::run_shift`] (one shift closed in-process, no CAN).
//!
//! - [`daemon`]: what both daemons share: the typed configuration with its overrides and problems
//!   ([`daemon::config`]), the plant's scenarios ([`daemon::scenario`]), the two buses
//!   ([`daemon::side`]), cycle statistics, systemd notification and [`daemon::DaemonError`].
//!   - [`daemon::gateway`]: the gateway's core with its safe-state authority
//!     ([`daemon::gateway::safety`]), settings and counters ([`daemon::gateway::settings`]), the
//!     tokio cycle loop, and the TC1 fast path ([`daemon::gateway::tc1_forward`],
//!     [`daemon::gateway::tc1_path`]).
//!   - [`daemon::plant`]: the plant's core (engine, shift console and gearbox I/O unit around
//!     `dogsync_plant::Plant`) and its cycle loop.
//! - [`replay`]: playback of a recording onto buses with its timing ([`replay::play`]), offline
//!   re-computation of the gateway's decisions on recorded inputs ([`replay::offline`]), signal
//!   series for plots ([`replay::series`]), and closed-loop recordings through the gateway's own
//!   core ([`replay::closed_loop`], scheduled by a session file, [`replay::session`]);
//!   [`replay::ReplayError`].
//! - [`sim`]: the closed loop of plant and synchronizer at the control cycle, shift scenarios, per-shift
//!   results and the `sim` command's summary ([`sim::Summary`]).
//! - [`gearbox_file`]: gearbox parameter files with an optional `[effects]` table
//!   ([`gearbox_file::GearboxFile`]).
//!
//! Unit tests share their helpers with the integration tests (`testkit`, the file
//! `tests/common/kit.rs`).
#![deny(missing_docs)]
pub mod daemon;
pub mod gearbox_file;
pub mod replay;
pub mod sim;
#[cfg(test)]
#[path = "../tests/common/kit.rs"]
pub(crate) mod testkit;
// The test kit names this library `dogsync::`, as the integration tests do.
#[cfg(test)]
extern crate self as dogsync;
