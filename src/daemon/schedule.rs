//! Drift-free playback timing: moved to [`dogsync_can::schedule`] (the project's one scheduler, used by
//! `dogsync replay --to` and `can::bus::CandumpBus`); re-exported here for the daemons.
pub use dogsync_can::schedule::Schedule;
