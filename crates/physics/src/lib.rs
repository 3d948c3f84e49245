//! Physics of the dog clutch engagement with a countershaft brake (thesis Chapter 2, restored in
//! shared/spec/model.md). Pure: no tokio, no sockets, no I/O but reading a parameter file or the bench
//! statistics CSV; may use only `dogsync-base` of the workspace (plus serde/toml/config for the
//! parameter file, clap for value enums, rayon for the maps). Every layer above — synchronizer, plant,
//! diagnosis, the gateway — takes its physics from here.
//!
//! Read first: [`params::Params`] (Tables 6–8 and the 12-gear table, units in the field names, loaded
//! and checked from `config/gearbox.toml`), then [`numerical::Case`] → [`numerical::engage`] →
//! [`numerical::Outcome`].
//!
//! - [`params`]: typed parameters, reduced inertias J1/J2, the factor K (eq 12, 17, 36), unit helpers.
//! - [`effects`]: the `[effects]` schema ([`effects::HiddenEffects`]): physical extensions of the
//!   thesis model that the plant simulates and the diagnosis names and fits.
//! - [`pneumatics`]: orifice flows and the isothermal chamber, ṗ = f(p, u) (eq 39–44).
//! - [`chamber`]: exact pressure trajectories p(t) and the integrals I, J under a duty schedule
//!   (master curves, [`chamber::Schedule`]); what makes the numerical model event-driven.
//! - [`analytical`]: closed forms from face contact on (eq 2, 12, 17, 21, 24–26).
//! - [`numerical`]: the numerical model (eq 30–45, 57): [`numerical::engage`] for one engagement,
//!   [`numerical::FreeFly`] for the input side in neutral (the plant's and the look-up curves' step).
//! - [`reverse`]: the reverse-time model (eq 61–68), [`numerical::FreeFly::carry_back`].
//! - [`reference`](mod@reference): an adaptive Dormand–Prince integration of the thesis formulation (with the sigmoid
//!   sgn, eq 58), the slow yardstick the fast model is tested against.
//! - [`map`]: engagement probability maps over a (Δω, p) grid (Section 2.4).
//! - [`engagement_stats`]: both models against the thesis' bench statistics (Tables 9–11, eq 27–29).
#![deny(missing_docs)]
pub mod analytical;
pub mod chamber;
pub mod effects;
pub mod engagement_stats;
pub mod map;
pub mod numerical;
pub mod params;
pub mod pneumatics;
pub mod reference;
pub mod reverse;
