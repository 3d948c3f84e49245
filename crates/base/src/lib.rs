//! Leaf utilities the other layers may use (`dogsync-blindgen` deliberately does not). Depends on no
//! other dogsync crate (only `thiserror`); no tokio, no sockets, no I/O beyond writing a figure to a path
//! the caller names.
//!
//! - [`rng`]: [`rng::Rng`], a seeded SplitMix64 generator, so seeded runs (benchmarks, blind cases,
//!   plant noise) are reproducible across platforms and versions.
//! - [`svg`]: [`svg::Figure`] of stacked [`svg::Panel`]s with line, point and heat-map series; every
//!   command that draws uses it so the plots look alike.
//! - [`error`]: [`error::Chain`], an error and its sources on one line (logs, report fields).
#![deny(missing_docs)]
pub mod error;
pub mod rng;
pub mod svg;
