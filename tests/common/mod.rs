//! Helpers shared by the gateway integration tests (`mod common;` in each).

use dogsync_sync::{Controller, SyncInputs, SyncOutputs, SyncPhase};

/// Loads with dog enable on whenever a gear is requested: makes the gateway's own safety logic
/// (stale inputs, gate, safe state) visible in the commands.
pub struct AlwaysLoad;

impl Controller for AlwaysLoad {
    fn name(&self) -> &'static str {
        "always-load"
    }
    fn step(&mut self, _now_s: f64, inp: &SyncInputs) -> SyncOutputs {
        let on = inp.requested_gear != 0;
        SyncOutputs {
            duty: if on { 1.0 } else { 0.0 },
            dog_enable: on,
            phase: if on {
                SyncPhase::Loading
            } else {
                SyncPhase::Idle
            },
            p_est_pa: 2.0e5,
            ..Default::default()
        }
    }
}
