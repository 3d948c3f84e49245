//! dogsync: dog-clutch synchronization with a countershaft brake — physics, controller, CAN gateway.
//!
//! Pure core (no tokio, no sockets): [`params`], [`physics`]. Thin shells live in `cli` and the daemons.
pub mod can;
pub mod cli;
pub mod daemon;
pub mod diagnose;
pub mod fault;
pub mod fuzz_targets;
pub mod params;
pub mod physics;
pub mod plant;
pub mod replay;
pub mod rng;
pub mod sim;
pub mod svg;
pub mod sync;
