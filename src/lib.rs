//! dogsync: the shells around the pure layers — the gateway and plant daemons ([`daemon::gateway`],
//! [`daemon::plant`]: sans-IO cores and their tokio loops over any [`dogsync_can::bus::Bus`]),
//! replay of recordings (live and offline, through the gateway's own core), and the in-process
//! closed loop of plant and synchronizer (`sim`). Unit tests share their helpers with the
//! integration tests (`testkit`, the file `tests/common/kit.rs`).
//!
//! The layers below, each its own crate: `dogsync-base` (PRNG, SVG), `dogsync-physics` (parameters and
//! engagement models), `dogsync-can` (frames, DBC codec, J1939, candump, buses, TX gate, contract
//! messages), `dogsync-sync` (observer, synchronizer, curves), `dogsync-plant` (gearbox plant),
//! `dogsync-diagnose` (model-mismatch diagnosis). The command-line interface is the binary's own.
pub mod daemon;
pub mod gearbox_file;
pub mod replay;
pub mod sim;
#[cfg(test)]
#[path = "../tests/common/kit.rs"]
pub(crate) mod testkit;
