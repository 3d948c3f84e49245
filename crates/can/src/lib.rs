//! CAN layer: frames, J1939 identifiers and address claim, the DBC-driven codec, CAN log files
//! (candump, ASC, BLF, MF4), the async bus trait with SocketCAN / in-memory / candump
//! implementations, controller health, and the TX safety gate.
//!
//! May use `dogsync-base` only (no physics, no synchronizer): the layer every daemon, recording tool
//! and diagnosis sits on. Pure core — no tokio, no sockets, time is an argument: `frame`, `j1939`,
//! `dbc`, `codec`, `wire`, `candump` and `logfmt` (parsing and formatting), `gate`, `health`,
//! `schedule`. The I/O shell: `bus` (tokio, SocketCAN) and `fault` (a fault-injecting bus for tests).
//!
//! Read first: [`Codec`] (`Codec::contract()`, `receive`, `encode`), [`wire::Wire`] (the typed
//! contract messages over it), [`gate::Gate`] with [`gate::Permit`], and the [`bus::Bus`] trait.
//!
//! - [`frame`]: [`Frame`], classic and FD, 11/29-bit; the FD length ↔ DLC tables
//!   ([`frame::len_to_dlc`]).
//! - [`j1939`]: identifiers (priority, PGN, addresses), NAME, [`j1939::AddressClaimer`].
//! - [`dbc`]: DBC files → [`dbc::MessageDef`] / [`dbc::SignalDef`] with precomputed layouts.
//! - [`codec`]: decode and encode by DBC, rolling counters, TSC1 checksums, replay windows,
//!   per-message [`codec::RxStats`].
//! - [`wire`]: [`wire::Msg`] and the per-message structs of shared/spec/can-interface.md, and
//!   [`wire::BenchFrame`] (a bench session's frames in physical units).
//! - [`gate`]: the TX safety gate (allowlist, limits, safe values unless permitted).
//! - [`health`]: the controller's state from SocketCAN error frames, kernel queue drops.
//! - [`candump`]: candump's log and screen forms ([`candump::Record`]); [`logfmt`]: ASC, BLF, MF4,
//!   format detection, [`logfmt::LogReader`] / [`logfmt::LogWriter`] over all four and the
//!   [`logfmt::LogRecorder`] of `--record`; [`logfmt::types`]: what the formats share
//!   ([`logfmt::Format`], [`logfmt::LogError`] and its per-format reasons, [`logfmt::ChannelMap`]).
//! - [`schedule`]: drift-free playback timing of a log.
//! - [`bus`]: [`bus::Bus`], `SocketCanBus`, `VirtualBus`, `CandumpBus`, the `Recorder`.
//! - [`fault`]: the sans-IO [`fault::FaultInjector`] and [`fault::FaultBus`] around any bus, for tests.
//!
//! A gateway cycle in miniature (in-memory buses; the same code runs on `SocketCanBus`):
//! ```
//! use dogsync_can::{bus::{Bus, VirtualBus}, gate::{Gate, GateConfig, Permit}, Codec};
//! # tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap().block_on(async {
//! let gearbox = VirtualBus::new("vcan1", 256);
//! let (mut io_unit, mut gw) = (gearbox.endpoint(), gearbox.endpoint());
//! let mut io_codec = Codec::contract();
//! let mut gw_codec = Codec::contract();
//! let mut gate = Gate::new(&GateConfig::contract(), &gw_codec).unwrap();
//!
//! // The I/O unit sends sensors; counter and checksum are filled in by the codec.
//! let f = io_codec.encode("GBX_SENSORS", &[("InputShaftSpeed", 1200.0), ("OutputShaftSpeed", 400.0)]).unwrap();
//! io_unit.send(&f).await.unwrap();
//!
//! // The gateway receives (checksum/counter checked), decides, commands, gates.
//! let rx = gw.recv().await.unwrap();
//! let d = gw_codec.receive(&rx.frame).unwrap();
//! assert_eq!(d.get("InputShaftSpeed"), Some(Some(1200.0)));
//! assert_eq!(d.get("CsbChamberPressure"), Some(None)); // not sent: "not available"
//! let cmd = gw_codec
//!     .encode("GW_CSB_CMD", &[("CsbSolenoidDuty", 60.0), ("DogEnable", 0.0), ("SyncMode", 2.0), ("SyncPhase", 2.0)])
//!     .unwrap();
//! // Valid inputs: the receive side permits actuation, the command passes.
//! let out = gate.check(&cmd, Permit::ALL).unwrap();
//! gw.send(&out).await.unwrap();
//!
//! // The receive side no longer permits it (e.g. 31 ms without a valid input): the gate refuses
//! // loading and supplies exhaust + enable off.
//! assert!(gate.check(&cmd, Permit::deny("inputs are stale")).is_err());
//! for f in gate.safe_frames() {
//!     gw.send(&f).await.unwrap();
//! }
//! let first = io_unit.recv().await.unwrap();
//! assert_eq!(io_codec.receive(&first.frame).unwrap().get("CsbSolenoidDuty"), Some(Some(60.0)));
//! let safe = io_unit.recv().await.unwrap();
//! assert_eq!(io_codec.receive(&safe.frame).unwrap().get("CsbSolenoidDuty"), Some(Some(0.0)));
//! # });
//! ```
#![deny(missing_docs)]
pub mod bus;
pub mod candump;
pub mod codec;
pub mod dbc;
pub mod fault;
#[cfg(test)]
mod fixture;
pub mod frame;
pub mod gate;
pub mod health;
pub mod j1939;
pub mod logfmt;
pub mod schedule;
pub mod wire;

pub use codec::Codec;
pub use frame::Frame;

/// Errors that combine the layers (loading a codec from files).
#[derive(Debug, thiserror::Error)]
pub enum CanError {
    /// A DBC file could not be loaded.
    #[error(transparent)]
    Dbc(#[from] dbc::DbcError),
    /// The loaded DBC files do not make a valid codec.
    #[error(transparent)]
    Codec(#[from] codec::CodecError),
}
