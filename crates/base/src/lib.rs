//! Leaf utilities every layer may use: a seeded, platform-independent PRNG ([`rng::Rng`]) for
//! reproducible runs, and a dependency-free SVG figure writer ([`svg::Figure`]). Depends on nothing of
//! dogsync; no I/O beyond writing a figure to a path the caller names.
pub mod rng;
pub mod svg;
