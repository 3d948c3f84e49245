//! Test helpers written once for the unit tests in `src/` (`crate::testkit`, included from there by
//! path) and the integration tests (`tests/common`): controllers that make the gateway's own logic
//! visible, and contract frames in one call. Only the workspace crates' public APIs are used here,
//! so the file compiles in both places.
#![allow(dead_code)]

use dogsync_can::frame::Frame;
use dogsync_can::wire::{CsbCmd, Tc1, Wire};
use dogsync_sync::{Controller, SyncInputs, SyncOutputs, SyncPhase};
use std::time::Duration;

/// Loads with dog enable on whenever a gear is requested: makes the gateway's own safety logic
/// (stale inputs, gate, safe state) visible in the commands. Reports `p_est_pa` as its pressure
/// estimate.
#[derive(Debug, Clone, Copy)]
pub struct AlwaysLoad {
    pub p_est_pa: f64,
}

impl AlwaysLoad {
    /// Reporting ambient pressure (1.04 bar): the stuck-sensor bound is the loss torque's alone.
    pub const AMBIENT: Self = Self { p_est_pa: 1.04e5 };
    /// Reporting 2 bar.
    pub const AT_2_BAR: Self = Self { p_est_pa: 2.0e5 };
}

impl Controller for AlwaysLoad {
    fn name(&self) -> &'static str {
        "always-load"
    }
    fn step(&mut self, _now: Duration, inp: &SyncInputs) -> SyncOutputs {
        let on = inp.requested_gear != 0;
        SyncOutputs {
            duty: if on { 1.0 } else { 0.0 },
            dog_enable: on,
            phase: if on {
                SyncPhase::Loading
            } else {
                SyncPhase::Idle
            },
            p_est_pa: self.p_est_pa,
            ..Default::default()
        }
    }
}

/// Never actuates (the default outputs in every cycle).
#[derive(Debug, Clone, Copy)]
pub struct Idle;

impl Controller for Idle {
    fn name(&self) -> &'static str {
        "idle"
    }
    fn step(&mut self, _now: Duration, _inp: &SyncInputs) -> SyncOutputs {
        SyncOutputs::default()
    }
}

/// TC1 from `sa` requesting `gear`, as the contract encodes it.
pub fn tc1(sa: u8, gear: i16) -> Frame {
    Wire::contract()
        .encode_tc1(
            sa,
            &Tc1 {
                requested_gear: Some(gear),
            },
        )
        .unwrap()
}

/// An actuating GW_CSB_CMD from `sa` (duty 100 %, dog enable on, not moving, `sync_phase`), with
/// the counter of `w`.
pub fn actuating_cmd(w: &mut Wire, sa: u8, sync_phase: u8) -> Frame {
    w.encode_cmd(
        sa,
        &CsbCmd {
            duty_pct: 100.0,
            dog_enable: 1,
            sync_mode: 1,
            sync_phase,
        },
    )
    .unwrap()
}

/// The synchronizer table committed for `p` (`config/lut/gearbox-<params hash>.json` of the
/// repository), the one the closed loops run the thesis synchronizer on.
pub fn committed_lut(p: &dogsync_physics::params::Params) -> dogsync_sync::lut::Lut {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/lut")
        .join(format!("gearbox-{}.json", p.hash_hex()));
    dogsync_sync::lut::Lut::load(&path, p)
        .unwrap_or_else(|e| panic!("the committed table {}: {e}", path.display()))
}

/// The thesis synchronizer (as the `sim` command builds it) on `p` and `lut` for `rig`.
pub fn thesis(
    p: &dogsync_physics::params::Params,
    lut: &dogsync_sync::lut::Lut,
    rig: dogsync_physics::params::Rig,
) -> Box<dyn Controller> {
    Box::new(
        dogsync_sync::synchronizer::Thesis::thesis(p, lut, rig)
            .unwrap_or_else(|e| panic!("the thesis synchronizer on {rig:?}: {e}")),
    )
}
