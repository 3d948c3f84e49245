//! Physics of the dog clutch engagement with a countershaft brake (thesis Chapter 2): the typed
//! parameters ([`params::Params`], thesis Tables 6–8 and the 12-gear table), the brake chamber
//! pneumatics (eq 39–44), the analytical (eq 24) and numerical (eq 30–45) engagement models, the
//! reverse-time model, probability maps and the bench engagement statistics. Pure: no I/O but reading
//! a parameter file, no tokio; may use only `dogsync-base`.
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
