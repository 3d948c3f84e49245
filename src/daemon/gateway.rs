//! The gateway's per-cycle core, sans IO: feed it received frames and the time, send what it returns.
//!
//! Every cycle (`cycle(now)`): the latest GBX_SENSORS / GBX_STATUS become the synchronizer's inputs
//! (observer + synchronizer step), and GW_CSB_CMD, GW_SYNC_STATUS (gearbox bus) and ETC1 (vehicle bus,
//! ETC2 every 100 ms) are produced. TC1 from the vehicle bus is forwarded to the gearbox bus as it
//! arrives. The safe state — exhaust, dog enable off — is commanded at once when the inputs are stale
//! (no valid GBX_SENSORS for `stale_input_s`), implausible, or a bus failed, and left when valid
//! inputs return. The J1939 address claim runs on the vehicle bus; everything leaves through the
//! TX allowlist. Time is an argument (`Duration` since start), never read here.

use std::time::Duration;

use crate::can::frame::Frame;
use crate::can::j1939::{AddressClaimer, Name};
use crate::params::{rpm_to_rad_s, Params};
use crate::sync::{Controller, ShiftPhase, SyncInputs, SyncOutputs, SyncPhase};

use super::config::GatewayConfig;
use super::wire::{CsbCmd, Eec1, Etc1, Etc2, GbxSensors, GbxStatus, Msg, SyncStatus, Wire};

/// Which bus a frame came from or goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Vehicle,
    Gearbox,
}

/// Why the gateway commands the safe state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SafeReason {
    /// No GBX_SENSORS received yet.
    NoInput,
    /// No valid GBX_SENSORS for `stale_input_s`.
    StaleInput,
    /// The latest GBX_SENSORS had an implausible or unavailable speed.
    Implausible,
    /// A bus (socket) failed.
    BusFailed,
    /// Shutting down.
    Shutdown,
}

/// The settings of the core that a config reload may change.
#[derive(Debug, Clone, PartialEq)]
pub struct CoreSettings {
    pub cycle_s: f64,
    pub stale_input_s: f64,
    pub max_shaft_speed_rpm: f64,
    pub max_speed_step_rpm: f64,
    pub address: u8,
    pub name: u64,
    /// Vehicle and gearbox are one interface: TC1 is not forwarded (it is already there).
    pub same_bus: bool,
}

impl CoreSettings {
    pub fn from_config(c: &GatewayConfig) -> Self {
        Self {
            cycle_s: c.timing.cycle_s,
            stale_input_s: c.timing.stale_input_s,
            max_shaft_speed_rpm: c.plausibility.max_shaft_speed_rpm,
            max_speed_step_rpm: c.plausibility.max_speed_step_rpm,
            address: c.j1939.address,
            name: c.j1939.name,
            same_bus: c.interfaces.vehicle == c.interfaces.gearbox,
        }
    }
}

/// Counters of the core (reported in the statistics log line and `--json` summaries).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counters {
    pub cycles: u64,
    pub rx_frames: u64,
    /// Dropped on receive: unknown id, wrong length, bad checksum, repeated counter.
    pub rx_dropped: u64,
    pub implausible_frames: u64,
    pub tc1_forwarded: u64,
    pub tx_frames: u64,
    /// Refused by the TX allowlist or failed to encode (never expected).
    pub tx_refused: u64,
    pub safe_entries: u64,
    pub safe_cycles: u64,
}

/// A state change worth one log line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    SafeEntered(SafeReason),
    SafeLeft,
    AddressClaimed(u8),
    AddressLost,
}

/// Frames to send: (bus, frame). The shell reuses one buffer; pushing within capacity never allocates.
pub type Outbox = Vec<(Side, Frame)>;

/// Gearbox bus messages the gateway may send; vehicle bus messages by PGN.
const PGN_GW_CSB_CMD: u32 = 0xFF20;
const PGN_GW_SYNC_STATUS: u32 = 0xFF21;
const PGN_TC1: u32 = 256;
const PGN_ETC1: u32 = 61442;
const PGN_ETC2: u32 = 61445;
const PGN_ADDRESS_CLAIM: u32 = 60928;

/// The TX allowlist: only these PGNs leave, each on its own bus.
pub fn allowed(side: Side, frame: &Frame) -> bool {
    if !frame.is_extended() || !frame.is_data() || frame.len() != 8 {
        return false;
    }
    let pgn = crate::can::j1939::Id::from_raw(frame.id()).pgn();
    match side {
        Side::Gearbox => matches!(pgn, PGN_GW_CSB_CMD | PGN_GW_SYNC_STATUS | PGN_TC1),
        Side::Vehicle => matches!(pgn, PGN_ETC1 | PGN_ETC2 | PGN_ADDRESS_CLAIM),
    }
}

/// The gateway core.
pub struct GatewayCore {
    s: CoreSettings,
    wire: Wire,
    ctrl: Box<dyn Controller>,
    claimer: AddressClaimer,
    claimed: bool,
    sensors: Option<(Duration, GbxSensors)>,
    /// The previous GBX_SENSORS frame received (valid or not), for the speed-step check.
    prev_rx: Option<(Duration, GbxSensors)>,
    implausible: bool,
    status: Option<GbxStatus>,
    bus_failed: [bool; 2],
    safe: Option<SafeReason>,
    shutdown: bool,
    last_out: SyncOutputs,
    last_cmd: CsbCmd,
    counters: Counters,
    events: Vec<Event>,
    eec1: Option<Eec1>,
}

impl GatewayCore {
    /// A core over the contract wire layer with a controller (thesis synchronizer or a baseline).
    pub fn new(s: CoreSettings, wire: Wire, ctrl: Box<dyn Controller>) -> Self {
        let claimer = AddressClaimer::new(Name(s.name), s.address, (128, 247));
        Self {
            s,
            wire,
            ctrl,
            claimer,
            claimed: false,
            sensors: None,
            prev_rx: None,
            implausible: false,
            status: None,
            bus_failed: [false; 2],
            safe: Some(SafeReason::NoInput),
            shutdown: false,
            last_out: SyncOutputs::default(),
            last_cmd: CsbCmd::SAFE,
            counters: Counters::default(),
            events: Vec::with_capacity(8),
            eec1: None,
        }
    }

    pub fn settings(&self) -> &CoreSettings {
        &self.s
    }
    pub fn counters(&self) -> Counters {
        self.counters
    }
    pub fn safe_reason(&self) -> Option<SafeReason> {
        self.safe
    }
    pub fn last_outputs(&self) -> &SyncOutputs {
        &self.last_out
    }
    pub fn last_command(&self) -> CsbCmd {
        self.last_cmd
    }
    pub fn controller_name(&self) -> &'static str {
        self.ctrl.name()
    }
    /// The J1939 address in use on the vehicle bus, once claimed.
    pub fn address(&self) -> Option<u8> {
        self.claimer.address()
    }
    /// Engine speed from the latest EEC1 (for logs).
    pub fn engine_rpm(&self) -> Option<f64> {
        self.eec1.and_then(|e| e.engine_rpm)
    }
    /// State changes since the last call (the shell logs them).
    pub fn drain_events(&mut self) -> std::vec::Drain<'_, Event> {
        self.events.drain(..)
    }

    /// Is a synchronization in progress (loading, exhausting or dog enabled)?
    pub fn synchronizing(&self) -> bool {
        matches!(
            self.last_out.phase,
            SyncPhase::Waiting | SyncPhase::Loading | SyncPhase::Exhausting | SyncPhase::DogEnabled
        )
    }

    /// Swap settings and (optionally) the controller, keeping inputs and codec state (config reload).
    /// Refused while a synchronization runs: the new controller's observer would start from ambient.
    pub fn reconfigure(
        &mut self,
        s: CoreSettings,
        ctrl: Option<Box<dyn Controller>>,
    ) -> Result<(), String> {
        if self.synchronizing() {
            return Err(format!(
                "a synchronization is in progress (phase {:?}); reload again when it is done",
                self.last_out.phase
            ));
        }
        if s.address != self.s.address || s.name != self.s.name {
            return Err("changing the J1939 address or NAME needs a restart".into());
        }
        if s.same_bus != self.s.same_bus {
            return Err("changing the interfaces needs a restart".into());
        }
        self.s = s;
        if let Some(c) = ctrl {
            self.ctrl = c;
        }
        Ok(())
    }

    /// Start-up: the address claim on the vehicle bus.
    pub fn start(&mut self, now: Duration, out: &mut Outbox) {
        let f = self.claimer.start(now);
        self.emit(Side::Vehicle, f, out);
    }

    /// A bus failed (socket error) or recovered.
    pub fn set_bus_failed(&mut self, side: Side, failed: bool) {
        self.bus_failed[side as usize] = failed;
    }

    /// One received frame.
    pub fn on_frame(&mut self, now: Duration, side: Side, frame: &Frame, out: &mut Outbox) {
        self.counters.rx_frames += 1;
        if side == Side::Vehicle || self.s.same_bus {
            if let Some(resp) = self.claimer.handle(now, frame) {
                self.emit(Side::Vehicle, resp, out);
            }
        }
        let tc1 = self.wire.is_tc1(frame);
        let msg = match self.wire.receive(frame) {
            Ok(Some(m)) => m,
            Ok(None) => return,
            Err(_) => {
                // Address claims and other J1939 traffic are not in the DBC: not an error of theirs.
                if !matches!(
                    crate::can::j1939::Id::from_raw(frame.id()).pgn(),
                    PGN_ADDRESS_CLAIM | 59904
                ) {
                    self.counters.rx_dropped += 1;
                }
                return;
            }
        };
        match msg {
            Msg::Sensors(m) if side == Side::Gearbox || self.s.same_bus => {
                let ok = self.plausible(now, &m);
                self.prev_rx = Some((now, m));
                if ok {
                    self.sensors = Some((now, m));
                    self.implausible = false;
                } else {
                    self.counters.implausible_frames += 1;
                    self.implausible = true;
                }
            }
            Msg::Status(m) if side == Side::Gearbox || self.s.same_bus => self.status = Some(m),
            Msg::Eec1(m) => self.eec1 = Some(m),
            Msg::Tc1(_) if side == Side::Vehicle && tc1 && !self.s.same_bus => {
                self.counters.tc1_forwarded += 1;
                self.emit(Side::Gearbox, *frame, out);
            }
            _ => {}
        }
    }

    fn plausible(&self, now: Duration, m: &GbxSensors) -> bool {
        let max = self.s.max_shaft_speed_rpm;
        let (Some(wi), Some(wo)) = (m.input_rpm, m.output_rpm) else {
            return false;
        };
        if !(wi.is_finite() && wo.is_finite() && wi <= max && wo <= max) {
            return false;
        }
        // A jump against the previous frame is only meaningful if that frame is recent.
        if let Some((t, p)) = &self.prev_rx {
            if now.saturating_sub(*t).as_secs_f64() <= self.s.stale_input_s {
                let step = self.s.max_speed_step_rpm;
                let jump = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() > step);
                if jump(p.input_rpm, wi) || jump(p.output_rpm, wo) {
                    return false;
                }
            }
        }
        true
    }

    /// Why the inputs are not usable now, if they are not.
    fn unsafe_reason(&self, now: Duration) -> Option<SafeReason> {
        if self.shutdown {
            return Some(SafeReason::Shutdown);
        }
        if self.bus_failed.iter().any(|&b| b) {
            return Some(SafeReason::BusFailed);
        }
        let Some((t, _)) = self.sensors else {
            return Some(SafeReason::NoInput);
        };
        if self.implausible {
            return Some(SafeReason::Implausible);
        }
        if now.saturating_sub(t).as_secs_f64() >= self.s.stale_input_s - 1e-9 {
            return Some(SafeReason::StaleInput);
        }
        None
    }

    fn inputs(&self, usable: bool) -> SyncInputs {
        let s = self.sensors.map(|x| x.1).unwrap_or_default();
        let st = self.status.unwrap_or_default();
        let gear = |g: Option<i16>| g.map_or(0, |g| g.clamp(0, 255) as u8);
        SyncInputs {
            w_is_rad_s: rpm_to_rad_s(s.input_rpm.unwrap_or(0.0)),
            w_os_rad_s: rpm_to_rad_s(s.output_rpm.unwrap_or(0.0)),
            p_sensor_pa: s.chamber_kpa.map(|k| k * 1000.0),
            // Unusable inputs withdraw the request: the synchronizer aborts and exhausts, so its
            // observer keeps integrating the duty that is really applied (exhaust).
            requested_gear: if usable { gear(st.requested_gear) } else { 0 },
            current_gear: gear(st.current_gear),
            phase: st
                .shift_phase
                .map_or(ShiftPhase::NotAvailable, ShiftPhase::from_code),
            split_shifting: st.split_shifting.unwrap_or(false),
            range_shifting: st.range_shifting.unwrap_or(false),
            split_pos: st.split_position.unwrap_or(0.0),
            range_pos: st.range_position.unwrap_or(0.0),
        }
    }

    /// One control cycle at `now`.
    pub fn cycle(&mut self, now: Duration, out: &mut Outbox) {
        self.counters.cycles += 1;
        self.claimer.poll(now);
        match (self.claimed, self.claimer.may_transmit(), self.claimer.address()) {
            (false, true, Some(a)) => {
                self.claimed = true;
                self.events.push(Event::AddressClaimed(a));
            }
            (true, false, _) => {
                self.claimed = false;
                self.events.push(Event::AddressLost);
            }
            _ => {}
        }
        let reason = self.unsafe_reason(now);
        match (self.safe, reason) {
            (None, Some(r)) => {
                self.counters.safe_entries += 1;
                self.events.push(Event::SafeEntered(r));
            }
            (Some(_), None) => self.events.push(Event::SafeLeft),
            _ => {}
        }
        self.safe = reason;
        let inp = self.inputs(reason.is_none());
        let o = self.ctrl.step(now.as_secs_f64(), &inp);
        self.last_out = o;
        let cmd = if reason.is_some() {
            self.counters.safe_cycles += 1;
            CsbCmd::SAFE
        } else {
            CsbCmd {
                duty_pct: (o.duty * 100.0).clamp(0.0, 100.0),
                dog_enable: o.dog_enable as u8,
                sync_mode: o.mode as u8,
                sync_phase: o.phase as u8,
            }
        };
        self.last_cmd = cmd;
        let sa = self.s.address;
        match self.wire.encode_cmd(sa, &cmd) {
            Ok(f) => self.emit(Side::Gearbox, f, out),
            Err(_) => self.counters.tx_refused += 1,
        }
        let ss = SyncStatus {
            est_chamber_kpa: Some(o.p_est_pa / 1000.0),
            mismatch_rad_s: (inp.requested_gear != 0).then_some(o.dw_rad_s),
            sync_time_ms: o.t_sync_s.map(|t| t * 1000.0),
        };
        match self.wire.encode_sync_status(sa, &ss) {
            Ok(f) => self.emit(Side::Gearbox, f, out),
            Err(_) => self.counters.tx_refused += 1,
        }
        self.vehicle_frames(now, out);
    }

    /// ETC1 every cycle, ETC2 every 100 ms, from the gearbox sensors and status.
    fn vehicle_frames(&mut self, _now: Duration, out: &mut Outbox) {
        if !self.claimer.may_transmit() {
            return;
        }
        let Some(sa) = self.claimer.address() else {
            return;
        };
        let fresh = matches!(
            self.safe,
            None | Some(SafeReason::Implausible) | Some(SafeReason::Shutdown)
        );
        let s = if fresh {
            self.sensors.map(|x| x.1).unwrap_or_default()
        } else {
            GbxSensors::default()
        };
        let st = self.status;
        let shifting = st.and_then(|st| st.shift_phase).map(|p| (p != 0) as u8);
        let etc1 = Etc1 {
            shift_in_process: shifting,
            output_rpm: s.output_rpm,
            input_rpm: s.input_rpm,
        };
        match self.wire.encode_etc1(sa, &etc1) {
            Ok(f) => self.emit(Side::Vehicle, f, out),
            Err(_) => self.counters.tx_refused += 1,
        }
        let every = ((0.100 / self.s.cycle_s).round() as u64).max(1);
        if self.counters.cycles % every == 1 % every {
            let ratio = match (s.input_rpm, s.output_rpm, shifting) {
                (Some(i), Some(o), Some(0)) if o > 1.0 => Some(i / o),
                _ => None,
            };
            let etc2 = Etc2 {
                selected_gear: st.and_then(|s| s.requested_gear),
                actual_ratio: ratio,
                current_gear: st.and_then(|s| s.current_gear),
            };
            match self.wire.encode_etc2(sa, &etc2) {
                Ok(f) => self.emit(Side::Vehicle, f, out),
                Err(_) => self.counters.tx_refused += 1,
            }
        }
    }

    /// Shutting down (or a fatal error): command exhaust + enable off now, and from now on.
    pub fn safe_frames(&mut self, out: &mut Outbox) {
        self.shutdown = true;
        self.last_cmd = CsbCmd::SAFE;
        if let Ok(f) = self.wire.encode_cmd(self.s.address, &CsbCmd::SAFE) {
            self.emit(Side::Gearbox, f, out);
        }
    }

    fn emit(&mut self, side: Side, f: Frame, out: &mut Outbox) {
        if allowed(side, &f) {
            self.counters.tx_frames += 1;
            out.push((side, f));
        } else {
            self.counters.tx_refused += 1;
        }
    }
}

/// Build the controller named in the configuration from its parameter and look-up table files.
pub fn thesis_controller(
    params: &Params,
    lut: &crate::sync::lut::Lut,
    rig: crate::params::Rig,
) -> Result<Box<dyn Controller>, crate::sync::SyncError> {
    Ok(Box::new(crate::sync::synchronizer::Thesis::thesis(
        params, lut, rig,
    )?))
}

/// What a configuration reload (SIGHUP) changes.
#[derive(Debug, Clone, PartialEq)]
pub struct ReloadPlan {
    pub settings: CoreSettings,
    /// The parameter or look-up table file changed: build a new controller.
    pub new_controller: bool,
    /// Human-readable list of what changes, for the log line.
    pub changes: Vec<String>,
}

/// Decide whether `new` can replace the running `old` configuration without a restart.
/// Interfaces, DBC files, J1939 identity and pins need a restart; timing, plausibility, parameters
/// and look-up tables are applied live.
pub fn reload_plan(old: &GatewayConfig, new: &GatewayConfig) -> Result<ReloadPlan, String> {
    let mut refuse = Vec::new();
    if old.interfaces != new.interfaces {
        refuse.push("interfaces");
    }
    if old.files.vehicle_dbc != new.files.vehicle_dbc || old.files.gearbox_dbc != new.files.gearbox_dbc {
        refuse.push("DBC files");
    }
    if old.j1939 != new.j1939 {
        refuse.push("j1939 address, NAME or source-address pins");
    }
    if old.record != new.record {
        refuse.push("record settings");
    }
    if old.timing.cycle_s != new.timing.cycle_s {
        refuse.push("timing.cycle_s");
    }
    if !refuse.is_empty() {
        return Err(format!("changing {} needs a restart", refuse.join(", ")));
    }
    let mut changes = Vec::new();
    if old.timing != new.timing {
        changes.push("timing".to_string());
    }
    if old.plausibility != new.plausibility {
        changes.push("plausibility".to_string());
    }
    // Parameter and table files are re-read on every reload: their contents may have changed.
    changes.push("gearbox parameters and look-up table (re-read)".to_string());
    Ok(ReloadPlan {
        settings: CoreSettings::from_config(new),
        new_controller: true,
        changes,
    })
}
