//! Drift-free playback timing: moved to [`crate::can::schedule`] (the project's one scheduler, used by
//! `dogsync replay --to` and `can::bus::CandumpBus`); re-exported here for the daemons.
pub use crate::can::schedule::Schedule;
