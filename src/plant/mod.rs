//! Plants: simulated gearbox hardware for closed-loop runs and bench sessions.
pub mod bench;
