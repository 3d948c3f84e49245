//! Test helpers written once for the unit tests in `src/` (`crate::testkit`, included from there by
//! path) and the integration tests (`tests/common`): controllers that make the gateway's own logic
//! visible, contract frames in one call, and the plant's and the gateway's cores cycling together
//! ([`Cores`]). Only public APIs are used here, this crate's as `dogsync::` (the library names
//! itself so in its unit tests), so the file compiles in both places.
#![allow(dead_code)]

use dogsync::daemon::gateway::core::GatewayCore;
use dogsync::daemon::gateway::settings::Counters;
use dogsync::daemon::plant::core::{PlantCore, PlantSummary};
use dogsync::daemon::side::{Outbox, Side};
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

/// The plant daemon's core and the gateway daemon's core closed over buses in process, as the
/// daemons run them but without tokio or sockets: plant cycle k at k · [`Cores::PERIOD`]; its
/// frames arrive at the gateway `timing.to_gateway` later, the gateway cycles
/// `timing.gateway_cycle` after the plant, and what the gateway sent (on receiving and in its
/// cycle) arrives at the plant `timing.to_plant` after the plant's cycle. A [`Link`] decides what
/// gets through and looks at the gateway on the way.
pub struct Cores {
    /// The truck side.
    pub plant: PlantCore,
    /// The gateway.
    pub gateway: GatewayCore,
    /// When frames arrive and the gateway cycles, from the plant's cycle.
    pub timing: Timing,
}

/// Offsets from the plant's cycle (see [`Cores`]).
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    /// The plant's frames arrive at the gateway.
    pub to_gateway: Duration,
    /// The gateway cycles.
    pub gateway_cycle: Duration,
    /// The gateway's frames arrive at the plant (not before the gateway's cycle).
    pub to_plant: Duration,
}

/// One plant cycle: its number and time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cycle {
    /// Cycles before this one.
    pub k: u64,
    /// k · [`Cores::PERIOD`].
    pub t: Duration,
}

/// What the gateway does in a plant cycle.
pub enum Gateway {
    /// Receives the plant's frames and cycles.
    Runs,
    /// Is down: the plant's frames of this cycle are lost, nothing is sent.
    Down,
    /// Is replaced by this gateway, which starts and runs.
    Restarts(Box<GatewayCore>),
}

/// The buses between the cores, and what a test checks on them. Every method has a default: all
/// frames get through, the gateway always runs, nothing is checked.
pub trait Link {
    /// What the gateway does in cycle `c`.
    fn gateway(&mut self, _c: Cycle) -> Gateway {
        Gateway::Runs
    }
    /// The plant's frames of cycle `c` on their way: what arrives at the gateway, in order.
    fn to_gateway(&mut self, _c: Cycle, sent: &Outbox, arrives: &mut Outbox) {
        arrives.extend_from_slice(sent);
    }
    /// The gateway received `frame` at `at`; its counters were `before`.
    fn received(
        &mut self,
        _c: Cycle,
        _at: Duration,
        _frame: &Frame,
        _before: &Counters,
        _g: &GatewayCore,
    ) {
    }
    /// The gateway's cycle at `now` sent `sent`.
    fn cycled(&mut self, _c: Cycle, _now: Duration, _g: &GatewayCore, _sent: &Outbox) {}
    /// Whether the gateway's frame on `side` arrives at the plant.
    fn to_plant(&mut self, _c: Cycle, _side: Side, _frame: &Frame) -> bool {
        true
    }
}

/// Every frame gets through, nothing is checked.
pub struct Wired;

impl Link for Wired {}

impl Cores {
    /// The plant's cycle of the contract (`config/plant.toml`, 10 ms).
    pub const PERIOD: Duration = Duration::from_millis(10);

    /// Start the gateway at 0 and cycle until the plant's scenario is finished; the plant's summary
    /// at that time.
    pub fn run(&mut self, link: &mut impl Link) -> PlantSummary {
        let mut sent = Outbox::new();
        let mut arrives = Outbox::new();
        let mut gout = Outbox::new();
        let mut to_plant = Outbox::new();
        self.gateway.start(Duration::ZERO, &mut to_plant);
        let mut c = Cycle {
            k: 0,
            t: Duration::ZERO,
        };
        loop {
            let t = c.t;
            if self.plant.finished(t) {
                return self.plant.summary(t);
            }
            sent.clear();
            self.plant.cycle(t, &mut sent);
            let up = match link.gateway(c) {
                Gateway::Runs => true,
                Gateway::Down => false,
                Gateway::Restarts(g) => {
                    self.gateway = *g;
                    self.gateway.start(t, &mut to_plant);
                    true
                }
            };
            arrives.clear();
            link.to_gateway(c, &sent, &mut arrives);
            if up {
                let at = t + self.timing.to_gateway;
                for (side, f) in &arrives {
                    let before = self.gateway.counters();
                    self.gateway.on_frame(at, *side, f, &mut to_plant);
                    link.received(c, at, f, &before, &self.gateway);
                }
                let now = t + self.timing.gateway_cycle;
                gout.clear();
                self.gateway.cycle(now, &mut gout);
                link.cycled(c, now, &self.gateway, &gout);
                to_plant.append(&mut gout);
            }
            let at = t + self.timing.to_plant;
            for (side, f) in to_plant.drain(..) {
                if link.to_plant(c, side, &f) {
                    self.plant.on_frame(at, side, &f);
                }
            }
            c.k += 1;
            c.t += Self::PERIOD;
        }
    }
}
