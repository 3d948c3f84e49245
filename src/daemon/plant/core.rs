//! The plant daemon's core, sans IO: the whole truck side the gateway talks to — engine (EEC1,
//! CCVS1), shift console (TC1) on the vehicle bus and the gearbox I/O unit (GBX_SENSORS, GBX_STATUS,
//! consuming GW_CSB_CMD) on the gearbox bus — around the gearbox plant [`dogsync_plant::Plant`].
//!
//! Feed it received frames (`on_frame(now, side, frame)`) and call `cycle(now, out)` every
//! `cycle_s`; send what it puts in the outbox. Time is an argument (`Duration` since the start,
//! which is also scenario time), never read here.
//!
//! - The shift console sends the scenario's requested gear in TC1 every `tc1_period_s` (only with a
//!   scenario). The I/O unit shifts to the gear of the latest valid TC1 it receives *on the gearbox
//!   bus*, i.e. as forwarded by the gateway (on one shared bus it hears the console directly).
//! - GW_CSB_CMD is received through the contract codec (length, checksum, counter checked) and, when
//!   `gateway_sa` is set, only from that source address. A valid command is applied at the instant it
//!   arrives (the plant is advanced to that instant first). When no valid command arrived for
//!   `command_timeout_s`, the plant is advanced to exactly that deadline and then exhausts with the
//!   dog enable off until the next valid command (counted in `command_timeouts`).
//! - Every rejected frame is counted by reason ([`Rejected`]).
//! - Per shift (each change of the requested gear) the core keeps what happened ([`ShiftRecord`]):
//!   engaged, tooth-on-tooth, load phases and dog-enable edges as applied by the I/O unit,
//!   synchronization time, |Δω| at face contact.

use dogsync_base::error::Chain;
use std::time::Duration;

use serde::Serialize;

use dogsync_can::codec::{CodecError, RxFault};
use dogsync_can::frame::Frame;
use dogsync_can::j1939::Id;
use dogsync_physics::params::{rad_s_to_rpm, Params, Rig};
use dogsync_plant::{Contact, Initial, Plant, PlantConfig as PlantModelConfig, PlantInputs};
use dogsync_plant::{PlantError, PlantOutputs};
use dogsync_sync::ShiftPhase;

use crate::daemon::config::PlantConfig;
use crate::daemon::scenario::Scenario;
use crate::daemon::DaemonError;
use dogsync_can::wire::{Ccvs1, CsbCmd, Eec1, Msg, Tc1, Wire};

use super::io_unit::{io_unit_sensors, io_unit_status, IoUnit};

/// Which bus a frame came from or goes to, and the outbox of frames to send (shared with the gateway).
use crate::daemon::side::{Outbox, Side};

/// PGN of GW_CSB_CMD (source-address pin check before decoding).
const PGN_GW_CSB_CMD: u32 = 0xFF20;

/// The settings of the core, from `config/plant.toml`.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantSettings {
    /// Plant integration period and GBX_SENSORS/GBX_STATUS/EEC1 period (s).
    pub cycle_s: f64,
    /// No valid GW_CSB_CMD for this long puts the I/O unit in the safe state (s).
    pub command_timeout_s: f64,
    /// CCVS1 period (s).
    pub ccvs1_period_s: f64,
    /// TC1 period (s).
    pub tc1_period_s: f64,
    /// Source address the engine's frames are sent with.
    pub engine_sa: u8,
    /// Source address the shift console's TC1 is sent with.
    pub shift_console_sa: u8,
    /// Source address the gearbox I/O unit's frames are sent with.
    pub io_unit_sa: u8,
    /// Accept GW_CSB_CMD only from this SA.
    pub gateway_sa: Option<u8>,
    /// Which output side is simulated: the vehicle or the test bench.
    pub rig: Rig,
    /// Seed of the random tooth position at each engagement.
    pub seed: u64,
    /// Vehicle acceleration while driving in gear with the clutch closed (m/s²).
    pub drive_accel_m_s2: f64,
    /// The vehicle stops accelerating when the engine reaches this speed in gear (rpm).
    pub drive_max_engine_rpm: f64,
    /// Torque capacity of the closed clutch (N m).
    pub clutch_torque_nm: f64,
    /// Vehicle and gearbox are one interface: the I/O unit hears the shift console's TC1 directly.
    pub same_bus: bool,
}

impl PlantSettings {
    /// The settings a configuration gives.
    pub fn from_config(c: &PlantConfig) -> Self {
        Self {
            cycle_s: c.timing.cycle_s,
            command_timeout_s: c.timing.command_timeout_s,
            ccvs1_period_s: c.timing.ccvs1_period_s,
            tc1_period_s: c.timing.tc1_period_s,
            engine_sa: c.j1939.engine_sa,
            shift_console_sa: c.j1939.shift_console_sa,
            io_unit_sa: c.j1939.io_unit_sa,
            gateway_sa: c.j1939.gateway_sa,
            rig: c.plant.rig,
            seed: c.plant.seed,
            drive_accel_m_s2: c.plant.drive_accel_m_s2,
            drive_max_engine_rpm: c.plant.drive_max_engine_rpm,
            clutch_torque_nm: c.plant.clutch_torque_nm,
            same_bus: c.interfaces.vehicle == c.interfaces.gearbox,
        }
    }

    /// The contract defaults (`config/plant.toml` of the repository).
    pub fn contract() -> Self {
        Self::from_config(&<PlantConfig as crate::daemon::config::DaemonConfig>::reference())
    }
}

/// Rejected received frames, by reason (both buses).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Rejected {
    /// No DBC message has this id.
    pub unknown: u64,
    /// Remote or error frame.
    pub not_data: u64,
    /// Data length not the DBC's.
    pub wrong_length: u64,
    /// Checksum does not match.
    pub bad_checksum: u64,
    /// The same counter value as the previous frame.
    pub repeated_counter: u64,
    /// Counter outside the codec's replay window (a replayed or out-of-order frame, or a
    /// restarted sender before the window resynchronised; `can::codec::CounterWindow`).
    pub out_of_window: u64,
    /// GW_CSB_CMD from another source address than the pinned `gateway_sa`.
    pub wrong_source: u64,
    /// TC1 requesting a gear the plant does not have (reverse, > 12).
    pub unsupported_gear: u64,
}

impl Rejected {
    /// Rejected frames of every reason.
    pub fn total(&self) -> u64 {
        self.unknown
            + self.not_data
            + self.wrong_length
            + self.bad_checksum
            + self.repeated_counter
            + self.out_of_window
            + self.wrong_source
            + self.unsupported_gear
    }

    fn count(&mut self, e: &CodecError) {
        *match e.rx_fault() {
            Some(RxFault::NotData) => &mut self.not_data,
            Some(RxFault::WrongLength) => &mut self.wrong_length,
            Some(RxFault::BadChecksum) => &mut self.bad_checksum,
            Some(RxFault::RepeatedCounter) => &mut self.repeated_counter,
            Some(RxFault::CounterOutOfWindow) => &mut self.out_of_window,
            // a frame that selects no multiplexed signal matches no message either
            Some(RxFault::UnknownFrame | RxFault::UnknownMux) | None => &mut self.unknown,
        } += 1;
    }
}

/// Counters of the core.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct PlantCounters {
    /// Cycles run.
    pub cycles: u64,
    /// Frames received on both buses.
    pub rx_frames: u64,
    /// Valid GW_CSB_CMD frames taken as the command.
    pub commands_accepted: u64,
    /// Valid TC1 frames received on the gearbox bus (forwarded by the gateway).
    pub tc1_received: u64,
    /// Times the commands stopped for `command_timeout_s` after having been received.
    pub command_timeouts: u64,
    /// Cycles in which the I/O unit held the safe state for lack of a valid command.
    pub timeout_cycles: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// GBX_SENSORS / GBX_STATUS frames not sent because of a scenario silence window.
    pub silenced_frames: u64,
    /// Frames that could not be encoded (never expected; logged once).
    pub tx_encode_errors: u64,
}

/// What happened in one shift (one change of the requested gear).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShiftRecord {
    /// The requested gear.
    pub requested: u8,
    /// Gear engaged before the request.
    pub from: u8,
    /// Scenario time of the request (s).
    pub t_request_s: f64,
    /// The I/O unit started the shift (it had the request).
    pub started: bool,
    /// The requested gear engaged.
    pub engaged: bool,
    /// Any face contact that ended in a permanent tooth-on-tooth.
    pub tooth_on_tooth: bool,
    /// Face contacts (attempts).
    pub attempts: u32,
    /// Rising edges of the applied solenoid duty (0 → > 0).
    pub load_phases: u32,
    /// Rising edges of the applied dog enable.
    pub enable_edges: u32,
    /// Synchronization mode the gateway reported (GW_CSB_CMD SyncMode: 1 not moving, 2 moving).
    pub sync_mode: Option<u8>,
    /// From the main gearbox in neutral with the clutch open (ShiftPhase 3) to the first face contact (s).
    pub sync_s: Option<f64>,
    /// |Δω1| at the first face contact (rad/s).
    pub dw_contact_rad_s: Option<f64>,
    /// Chamber pressure at the first face contact (kPa, absolute).
    pub p_contact_kpa: Option<f64>,
    /// Post-engagement torsional peak of the engaging contact (eq 1) (N m).
    pub torsional_peak_nm: Option<f64>,
    /// Scenario time when the gear engaged (s).
    pub t_engaged_s: Option<f64>,
    /// Why the gear was not engaged (None when engaged).
    pub why: Option<String>,
    #[serde(skip)]
    t_neutral_s: Option<f64>,
    #[serde(skip)]
    last_phase: ShiftPhase,
}

/// One command timeout: the last valid command, when the I/O unit went safe, when commands resumed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Timeout {
    /// Scenario time of the last valid command (s).
    pub last_cmd_s: f64,
    /// Scenario time the I/O unit went safe (s).
    pub safe_at_s: f64,
    /// Scenario time commands resumed (s; None if they did not).
    pub resumed_s: Option<f64>,
}

/// The summary printed at the end of a scenario (`dogsync plant --json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantSummary {
    /// Name of the scenario played, if any.
    pub scenario: Option<String>,
    /// Each shift, in order.
    pub shifts: Vec<ShiftRecord>,
    /// Every requested gear engaged (false when nothing was requested but the scenario asked).
    pub engaged_all: bool,
    /// Times the commands stopped for `command_timeout_s`.
    pub command_timeouts: u64,
    /// Each command timeout (at most the first 100).
    pub timeouts: Vec<Timeout>,
    /// Rejected received frames, by reason.
    pub rejected: Rejected,
    /// Gear engaged at the end.
    pub final_gear: u8,
    /// Scenario time at the end (s).
    pub end_s: f64,
    /// Load phases / dog enables applied while no shift was requested.
    pub load_phases_outside_shifts: u32,
    /// Rising edges of the dog enable while no shift was requested.
    pub enable_edges_outside_shifts: u32,
    /// The core's counters.
    pub counters: PlantCounters,
}

/// A state change worth one log line (drained by the shell).
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum PlantEvent {
    ShiftRequested { gear: u8, t_s: f64 },
    Contact { gear: u8, contact: Contact },
    Engaged { gear: u8, t_s: f64 },
    CommandTimeout { t_s: f64, last_cmd_s: f64 },
    CommandsResumed { t_s: f64 },
}

/// The plant daemon core.
pub struct PlantCore {
    s: PlantSettings,
    tx: Wire,
    rx_vehicle: Wire,
    rx_gearbox: Wire,
    /// The gearbox I/O unit: the plant and the inputs it applies now (duty, enable, its requested
    /// gear).
    io: IoUnit,
    scenario: Option<Scenario>,
    /// The latest valid command and when it arrived.
    cmd: Option<(Duration, CsbCmd)>,
    timed_out: bool,
    /// The gear the I/O unit was asked for (forwarded TC1), and the console's request.
    io_request: u8,
    console_request: u8,
    next_ccvs1: Duration,
    next_tc1: Duration,
    counters: PlantCounters,
    rejected: Rejected,
    shifts: Vec<ShiftRecord>,
    outside_load: u32,
    outside_enable: u32,
    timeouts: Vec<Timeout>,
    events: Vec<PlantEvent>,
    /// Final drive ratio and wheel radius (CCVS1 vehicle speed from the output shaft).
    i_fd: f64,
    r_wh_m: f64,
}

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

impl PlantCore {
    /// A plant at the scenario's initial state (standing in neutral without a scenario).
    pub fn new(
        s: PlantSettings,
        p: &Params,
        wire: Wire,
        scenario: Option<Scenario>,
    ) -> Result<Self, DaemonError> {
        let (gear0, kmh0) = scenario
            .as_ref()
            .map(|sc| (sc.initial.gear, sc.initial.vehicle_speed_kmh))
            .unwrap_or((0, 0.0));
        let w_os = kmh0 / 3.6 / p.inertia.r_wh_m * p.inertia.i_fd;
        let init = if gear0 == 0 {
            // split/range already in the positions of the first gear asked for
            let first = scenario
                .as_ref()
                .and_then(|sc| sc.steps.iter().find_map(|st| st.gear.filter(|&g| g != 0)))
                .unwrap_or(1);
            Initial::Neutral {
                gear_positions: first,
                w_os_rad_s: w_os,
            }
        } else {
            Initial::InGear {
                gear: gear0,
                w_os_rad_s: w_os,
            }
        };
        let cfg = PlantModelConfig {
            rig: s.rig,
            seed: s.seed,
            pressure_sensor: s.rig == Rig::Bench,
            drive_accel_m_s2: s.drive_accel_m_s2,
            drive_max_engine_rpm: s.drive_max_engine_rpm,
            clutch_torque_nm: s.clutch_torque_nm,
            ..PlantModelConfig::default()
        };
        let plant = Plant::new(p, cfg, init).map_err(|e: PlantError| DaemonError::Plant(e))?;
        let mut io = IoUnit::new(plant, PlantInputs::default());
        io.advance(0.0);
        io.apply(PlantInputs {
            duty: 0.0,
            dog_enable: false,
            requested_gear: gear0,
        });
        let rx_vehicle = wire.clone();
        let rx_gearbox = wire.clone();
        Ok(Self {
            tx: wire,
            rx_vehicle,
            rx_gearbox,
            io,
            io_request: gear0,
            console_request: gear0,
            scenario,
            cmd: None,
            timed_out: false,
            next_ccvs1: Duration::ZERO,
            next_tc1: Duration::ZERO,
            counters: PlantCounters::default(),
            rejected: Rejected::default(),
            shifts: Vec::new(),
            outside_load: 0,
            outside_enable: 0,
            timeouts: Vec::new(),
            events: Vec::new(),
            i_fd: p.inertia.i_fd,
            r_wh_m: p.inertia.r_wh_m,
            s,
        })
    }

    /// The settings the core runs with.
    pub fn settings(&self) -> &PlantSettings {
        &self.s
    }
    /// The counters so far.
    pub fn counters(&self) -> PlantCounters {
        self.counters
    }
    /// Rejected received frames so far, by reason.
    pub fn rejected(&self) -> Rejected {
        self.rejected
    }
    /// The shifts so far.
    pub fn shifts(&self) -> &[ShiftRecord] {
        &self.shifts
    }
    /// The plant's latest outputs.
    pub fn outputs(&self) -> &PlantOutputs {
        self.io.outputs()
    }
    /// What the I/O unit applies now.
    pub fn applied(&self) -> PlantInputs {
        self.io.applied()
    }
    /// The I/O unit holds the safe state for lack of a valid command (or never had one).
    pub(crate) fn command_stale(&self) -> bool {
        self.cmd.is_none() || self.timed_out
    }
    pub(crate) fn drain_events(&mut self) -> std::vec::Drain<'_, PlantEvent> {
        self.events.drain(..)
    }
    /// The scenario's end time, if any.
    pub fn end(&self) -> Option<Duration> {
        self.scenario
            .as_ref()
            .map(|sc| Duration::from_secs_f64(sc.end_s))
    }
    /// The scenario has ended at `now`.
    pub fn finished(&self, now: Duration) -> bool {
        self.end().is_some_and(|e| now >= e)
    }

    /// A received frame. Commands are applied at `now`.
    pub fn on_frame(&mut self, now: Duration, side: Side, frame: &Frame) {
        self.counters.rx_frames += 1;
        if side == Side::Gearbox && frame.is_extended() {
            let id = Id::from_raw(frame.id());
            if id.pgn() == PGN_GW_CSB_CMD && self.s.gateway_sa.is_some_and(|g| g != id.sa()) {
                self.rejected.wrong_source += 1;
                return;
            }
        }
        let wire = match side {
            Side::Vehicle => &mut self.rx_vehicle,
            Side::Gearbox => &mut self.rx_gearbox,
        };
        let msg = match wire.receive_at(now, frame) {
            Ok(Some(m)) => m,
            Ok(None) => return,
            Err(e) => {
                self.rejected.count(&e);
                return;
            }
        };
        match (side, msg) {
            (Side::Gearbox, Msg::Cmd(c)) => {
                self.counters.commands_accepted += 1;
                self.advance_to(now);
                self.cmd = Some((now, c));
                if self.timed_out {
                    self.timed_out = false;
                    self.events
                        .push(PlantEvent::CommandsResumed { t_s: secs(now) });
                    if let Some(t) = self.timeouts.last_mut() {
                        t.resumed_s.get_or_insert(secs(now));
                    }
                }
                self.apply(self.io.command_inputs(&c));
                if let Some(r) = self.active_shift() {
                    if c.sync_mode != 0 && r.sync_mode.is_none() {
                        r.sync_mode = Some(c.sync_mode);
                    }
                }
            }
            (Side::Gearbox, Msg::Tc1(t)) => {
                let Some(g) = t.requested_gear else { return };
                if !(0..=crate::daemon::scenario::MAX_GEAR as i16).contains(&g) {
                    self.rejected.unsupported_gear += 1;
                    return;
                }
                self.counters.tc1_received += 1;
                self.io_request = g as u8;
            }
            // The gateway's other messages, and our own on a shared bus: nothing to do.
            _ => {}
        }
    }

    /// One plant cycle at `now`: advance the plant, run the scenario, emit this cycle's frames.
    pub fn cycle(&mut self, now: Duration, out: &mut Outbox) {
        self.counters.cycles += 1;
        let t = secs(now);
        if let Some(sc) = &self.scenario {
            let g = sc.requested_gear(t);
            if g != self.console_request {
                self.console_request = g;
                self.new_shift(g, t);
            }
        }
        self.advance_to(now);
        if self.scenario.is_none() && self.io_request != self.console_request {
            // no console of our own: a shift is what the I/O unit was asked for
            self.console_request = self.io_request;
            self.new_shift(self.io_request, t);
        }
        if self.command_stale() {
            self.counters.timeout_cycles += 1;
        }
        self.emit(now, out);
    }

    /// Advance the plant to `now` with the applied inputs; a command deadline inside the interval
    /// splits it (old inputs up to the deadline, safe state after).
    fn advance_to(&mut self, now: Duration) {
        if let Some((t_cmd, _)) = self.cmd {
            let deadline = t_cmd + Duration::from_secs_f64(self.s.command_timeout_s);
            if !self.timed_out && deadline <= now {
                self.step_plant(deadline);
                self.timed_out = true;
                self.counters.command_timeouts += 1;
                self.events.push(PlantEvent::CommandTimeout {
                    t_s: secs(deadline),
                    last_cmd_s: secs(t_cmd),
                });
                if self.timeouts.len() < 100 {
                    self.timeouts.push(Timeout {
                        last_cmd_s: secs(t_cmd),
                        safe_at_s: secs(deadline),
                        resumed_s: None,
                    });
                }
                self.apply(PlantInputs {
                    duty: 0.0,
                    dog_enable: false,
                    requested_gear: self.io_request,
                });
            }
        }
        self.io.request_gear(self.io_request);
        self.step_plant(now);
    }

    /// Advance the plant to `t` (not back in time) and book what it did.
    fn step_plant(&mut self, t: Duration) {
        if let Some(o) = self.io.advance(secs(t)) {
            Self::book(&mut self.shifts, &mut self.events, o);
        }
    }

    /// Apply new inputs, counting rising edges of duty and enable.
    fn apply(&mut self, new: PlantInputs) {
        let old = self.io.applied();
        let load = old.duty <= 0.0 && new.duty > 0.0;
        let enable = !old.dog_enable && new.dog_enable;
        self.io.apply(new);
        if !(load || enable) {
            return;
        }
        match self.active_shift() {
            Some(r) => {
                r.load_phases += load as u32;
                r.enable_edges += enable as u32;
            }
            None => {
                self.outside_load += load as u32;
                self.outside_enable += enable as u32;
            }
        }
    }

    /// The shift in progress: the latest one, until it is engaged and the clutch is closed again.
    fn active_shift(&mut self) -> Option<&mut ShiftRecord> {
        let in_gear = self.io.outputs().phase == ShiftPhase::InGear;
        self.shifts.last_mut().filter(|r| !(r.engaged && in_gear))
    }

    fn new_shift(&mut self, gear: u8, t: f64) {
        let now_phase = self.io.outputs().phase;
        if let Some(prev) = self.shifts.last_mut() {
            prev.close(now_phase, "a new gear was requested first");
        }
        self.shifts.push(ShiftRecord {
            requested: gear,
            from: self.io.outputs().current_gear,
            t_request_s: t,
            started: false,
            engaged: false,
            tooth_on_tooth: false,
            attempts: 0,
            load_phases: 0,
            enable_edges: 0,
            sync_mode: None,
            sync_s: None,
            dw_contact_rad_s: None,
            p_contact_kpa: None,
            torsional_peak_nm: None,
            t_engaged_s: None,
            why: None,
            t_neutral_s: None,
            last_phase: now_phase,
        });
        self.events
            .push(PlantEvent::ShiftRequested { gear, t_s: t });
    }

    /// Per-step bookkeeping of the active shift.
    fn book(shifts: &mut [ShiftRecord], events: &mut Vec<PlantEvent>, o: &PlantOutputs) {
        let Some(r) = shifts.last_mut() else {
            return;
        };
        if r.engaged {
            return;
        }
        if o.requested_gear == r.requested && o.phase != ShiftPhase::InGear {
            r.started = true;
        }
        if r.started && o.phase == ShiftPhase::InNeutral && r.t_neutral_s.is_none() {
            r.t_neutral_s = Some(o.t_s);
        }
        if let Some(c) = &o.contact {
            if r.started {
                r.attempts += 1;
                r.tooth_on_tooth |= !c.engaged;
                if r.dw_contact_rad_s.is_none() {
                    r.dw_contact_rad_s = Some(c.dw1_rad_s.abs());
                    r.p_contact_kpa = Some(c.p1_pa * 1e-3);
                    r.sync_s = r.t_neutral_s.map(|t| c.t1_s - t);
                }
                if c.engaged {
                    r.torsional_peak_nm = Some(c.torsional_peak_nm);
                }
                events.push(PlantEvent::Contact {
                    gear: r.requested,
                    contact: c.clone(),
                });
            }
        }
        if r.started && o.current_gear == r.requested && r.requested != 0 {
            r.engaged = true;
            r.t_engaged_s = Some(o.t_s);
            events.push(PlantEvent::Engaged {
                gear: r.requested,
                t_s: o.t_s,
            });
        }
        if r.started && r.requested == 0 && o.phase == ShiftPhase::InGear && o.current_gear == 0 {
            // a request for neutral is done when the clutch is closed in neutral
            r.engaged = true;
            r.t_engaged_s = Some(o.t_s);
        }
        r.last_phase = o.phase;
    }

    fn emit(&mut self, now: Duration, out: &mut Outbox) {
        let t = secs(now);
        let o = self.io.outputs();
        let sc = self.scenario.as_ref();
        let sensors = io_unit_sensors(o);
        let status = io_unit_status(o);
        let eec1 = Eec1 {
            engine_rpm: Some(rad_s_to_rpm(o.w_engine_rad_s).clamp(0.0, 8031.875)),
        };
        let kmh = o.w_os_rad_s / self.i_fd * self.r_wh_m * 3.6;
        let io = self.s.io_unit_sa;
        let mut frames: [(Side, Option<Result<Frame, CodecError>>); 5] = [
            (Side::Gearbox, None),
            (Side::Gearbox, None),
            (Side::Vehicle, None),
            (Side::Vehicle, None),
            (Side::Vehicle, None),
        ];
        if sc.is_some_and(|s| s.sensors_silent(t)) {
            self.counters.silenced_frames += 1;
        } else {
            frames[0].1 = Some(self.tx.encode_sensors(io, &sensors));
        }
        if sc.is_some_and(|s| s.status_silent(t)) {
            self.counters.silenced_frames += 1;
        } else {
            frames[1].1 = Some(self.tx.encode_status(io, &status));
        }
        frames[2].1 = Some(self.tx.encode_eec1(self.s.engine_sa, &eec1));
        if now >= self.next_ccvs1 {
            self.next_ccvs1 = next_due(self.next_ccvs1, now, self.s.ccvs1_period_s);
            frames[3].1 = Some(self.tx.encode_ccvs1(
                self.s.engine_sa,
                &Ccvs1 {
                    speed_kmh: Some(kmh.clamp(0.0, 250.996)),
                },
            ));
        }
        if self.scenario.is_some() && now >= self.next_tc1 {
            self.next_tc1 = next_due(self.next_tc1, now, self.s.tc1_period_s);
            if self.s.same_bus {
                self.io_request = self.console_request;
            }
            frames[4].1 = Some(self.tx.encode_tc1(
                self.s.shift_console_sa,
                &Tc1 {
                    requested_gear: Some(self.console_request as i16),
                },
            ));
        }
        for (side, f) in frames {
            match f {
                Some(Ok(f)) => {
                    self.counters.tx_frames += 1;
                    out.push((side, f));
                }
                Some(Err(e)) => {
                    if self.counters.tx_encode_errors == 0 {
                        tracing::error!(error = %Chain(&e), "The plant could not encode a frame; further failures are only counted.");
                    }
                    self.counters.tx_encode_errors += 1;
                }
                None => {}
            }
        }
    }

    /// The summary so far (at the end of the scenario: the result).
    pub fn summary(&self, now: Duration) -> PlantSummary {
        let mut shifts = self.shifts.clone();
        if let Some(last) = shifts.last_mut() {
            last.close(self.io.outputs().phase, "the scenario ended first");
        }
        let asked = self
            .scenario
            .as_ref()
            .map(|s| s.shift_requests())
            .unwrap_or(0);
        PlantSummary {
            scenario: self.scenario.as_ref().map(|s| s.name.clone()),
            engaged_all: shifts.iter().all(|r| r.engaged) && shifts.len() >= asked,
            shifts,
            command_timeouts: self.counters.command_timeouts,
            timeouts: self.timeouts.clone(),
            rejected: self.rejected,
            final_gear: self.io.outputs().current_gear,
            end_s: secs(now),
            load_phases_outside_shifts: self.outside_load,
            enable_edges_outside_shifts: self.outside_enable,
            counters: self.counters,
        }
    }
}

impl ShiftRecord {
    /// Fill `why` for a shift that did not engage.
    fn close(&mut self, phase: ShiftPhase, ended: &str) {
        if self.engaged || self.why.is_some() {
            return;
        }
        let g = self.requested;
        self.why = Some(if !self.started {
            format!(
                "the I/O unit never received the request for gear {g} (no TC1 with it on the gearbox bus: is the gateway forwarding TC1?)"
            )
        } else if self.tooth_on_tooth && phase == ShiftPhase::ToothOnTooth {
            format!(
                "tooth-on-tooth on all {} attempts into gear {g}",
                self.attempts
            )
        } else if self.enable_edges == 0 {
            format!(
                "the dog was never enabled for gear {g} ({} load phases applied; sequencer in phase {phase:?} when {ended})",
                self.load_phases
            )
        } else {
            format!("gear {g} not engaged: sequencer in phase {phase:?} when {ended}")
        });
    }
}

fn next_due(prev: Duration, now: Duration, period_s: f64) -> Duration {
    let p = Duration::from_secs_f64(period_s);
    let n = prev + p;
    if n <= now {
        now + p
    } else {
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn plant_outputs_map_onto_the_io_units_frames() {
        let p = Params::thesis();
        let cfg = PlantModelConfig {
            pressure_sensor: true,
            ..Default::default()
        };
        let init = Initial::InGear {
            gear: 3,
            w_os_rad_s: 40.0,
        };
        let mut plant = Plant::new(&p, cfg, init).unwrap();
        let o = plant.step(Duration::from_millis(10), &Default::default());
        let s = io_unit_sensors(&o);
        // 1 rad/s = 60 / 2π rpm
        assert!((s.output_rpm.unwrap() - 40.0 * 60.0 / std::f64::consts::TAU).abs() < 1e-9);
        assert_eq!(s.chamber_kpa, o.p_sensor_pa.map(|p| p / 1000.0));
        assert!(s.chamber_kpa.is_some());
        let st = io_unit_status(&o);
        assert_eq!(st.current_gear, Some(3));
        assert_eq!(st.shift_phase, Some(o.phase.code()));
        // The I/O unit's SA is the one in the DBC ids, and the frame decodes back to the mapping
        // within the contract's resolution (0.125 rpm, 0.05 kPa, 0.4 %).
        let mut w = Wire::contract();
        let f = w.encode_sensors(dogsync_can::wire::IO_UNIT_SA, &s).unwrap();
        let dbc_id = w.codec.encode("GBX_SENSORS", &[]).unwrap().id();
        assert_eq!(f.id(), dbc_id);
        match w.decode(&f).unwrap() {
            Some(Msg::Sensors(d)) => {
                assert!((d.input_rpm.unwrap() - s.input_rpm.unwrap()).abs() <= 0.0625);
                assert!((d.output_rpm.unwrap() - s.output_rpm.unwrap()).abs() <= 0.0625);
                assert!((d.chamber_kpa.unwrap() - s.chamber_kpa.unwrap()).abs() <= 0.025);
            }
            other => panic!("{other:?}"),
        }
        let f = w.encode_status(dogsync_can::wire::IO_UNIT_SA, &st).unwrap();
        assert_eq!(f.id(), w.codec.encode("GBX_STATUS", &[]).unwrap().id());
    }

    use crate::daemon::config::{DaemonConfig, GatewayConfig};
    use crate::daemon::gateway::core::GatewayCore;
    use crate::daemon::gateway::settings::CoreSettings;
    use crate::testkit::{committed_lut, thesis, Cores, Cycle, Link, Timing};

    const MS: Duration = Duration::from_millis(1);

    fn scenario(name: &str) -> Scenario {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenarios")
            .join(name);
        Scenario::load(&p).unwrap()
    }

    fn core(sc: Option<Scenario>) -> PlantCore {
        PlantCore::new(
            PlantSettings::contract(),
            &Params::thesis(),
            Wire::contract(),
            sc,
        )
        .unwrap()
    }

    /// Run a scenario closed loop with the gateway daemon's own core (settings of the repository's
    /// `config/gateway.toml`, thesis synchronizer): it receives the plant's frames as they are sent
    /// and cycles 3 ms later, when what it sent to the gearbox bus (forwarded TC1, GW_CSB_CMD,
    /// GW_SYNC_STATUS) arrives at the plant; `cut` silences the gateway in [a, b).
    fn closed_loop(sc: Scenario, cut: Option<(f64, f64)>) -> PlantSummary {
        struct Cut(Option<(f64, f64)>);
        impl Link for Cut {
            fn to_plant(&mut self, c: Cycle, side: Side, _frame: &Frame) -> bool {
                let t = c.t.as_secs_f64();
                side == Side::Gearbox && !self.0.is_some_and(|(a, b)| t >= a && t < b)
            }
        }
        let p = Params::thesis();
        let ctl = thesis(&p, &committed_lut(&p), Rig::Vehicle);
        let settings = CoreSettings::from_config(&GatewayConfig::reference());
        Cores {
            plant: PlantCore::new(PlantSettings::contract(), &p, Wire::contract(), Some(sc))
                .unwrap(),
            gateway: GatewayCore::new(settings, Wire::contract(), ctl).unwrap(),
            timing: Timing {
                to_gateway: Duration::ZERO,
                gateway_cycle: 3 * MS,
                to_plant: 3 * MS,
            },
        }
        .run(&mut Cut(cut))
    }

    fn cmd(w: &mut Wire, sa: u8, duty: f64, enable: u8) -> Frame {
        w.encode_cmd(
            sa,
            &CsbCmd {
                duty_pct: duty,
                dog_enable: enable,
                sync_mode: 1,
                sync_phase: 2,
            },
        )
        .unwrap()
    }

    #[test]
    fn launch_and_two_upshifts_with_the_thesis_synchronizer() {
        let s = closed_loop(scenario("launch_two_upshifts.toml"), None);
        assert!(s.engaged_all, "{s:#?}");
        assert_eq!(
            s.shifts.iter().map(|r| r.requested).collect::<Vec<_>>(),
            [1, 3, 5]
        );
        for (r, mode) in s.shifts.iter().zip([1, 2, 2]) {
            assert!(r.engaged && !r.tooth_on_tooth, "{r:?}");
            assert_eq!(
                (r.attempts, r.load_phases, r.enable_edges),
                (1, 1, 1),
                "{r:?}"
            );
            assert_eq!(
                r.sync_mode,
                Some(mode),
                "launch not moving, upshifts moving: {r:?}"
            );
            let ts = r.sync_s.unwrap();
            assert!(ts > 0.1 && ts < 1.0, "sync time {ts} s: {r:?}");
            let dw = r.dw_contact_rad_s.unwrap();
            assert!(dw < 8.0, "|dw| at contact {dw}: {r:?}");
            assert!(r.why.is_none());
        }
        assert_eq!(s.final_gear, 5);
        assert_eq!(s.command_timeouts, 0);
        assert_eq!(s.rejected.total(), 0);
        assert_eq!(s.load_phases_outside_shifts, 0);
        assert_eq!(s.enable_edges_outside_shifts, 0);
        // the vehicle drove off: 3 → 5 at a speed that needs the moving sub-algorithm
        assert_eq!(s.counters.cycles, 800);
    }

    #[test]
    fn frames_periods_source_addresses_and_valid_counters() {
        let mut c = core(Some(scenario("launch_two_upshifts.toml")));
        let mut rx = Wire::contract();
        let mut out = Outbox::new();
        let mut n: std::collections::HashMap<(Side, u32), u32> = Default::default();
        let mut tc1 = Vec::new();
        for k in 0..100u32 {
            out.clear();
            c.cycle(10 * k * MS, &mut out);
            for (side, f) in &out {
                *n.entry((*side, f.id())).or_default() += 1;
                let m = rx.receive(f).unwrap_or_else(|e| panic!("cycle {k}: {e}"));
                if let Some(Msg::Tc1(t)) = m {
                    tc1.push((k, t.requested_gear));
                }
            }
        }
        let count = |side, id| n.get(&(side, id)).copied().unwrap_or(0);
        assert_eq!(count(Side::Gearbox, 0x0CFF1080), 100, "GBX_SENSORS 10 ms");
        assert_eq!(count(Side::Gearbox, 0x0CFF1180), 100, "GBX_STATUS 10 ms");
        assert_eq!(count(Side::Vehicle, 0x0CF00400), 100, "EEC1 10 ms");
        assert_eq!(count(Side::Vehicle, 0x18FEF100), 10, "CCVS1 100 ms");
        assert_eq!(
            count(Side::Vehicle, 0x0C010305),
            20,
            "TC1 50 ms from SA 5 to DA 3"
        );
        assert_eq!(n.len(), 5, "{n:?}");
        assert_eq!(tc1[0], (0, Some(0)));
        assert_eq!(tc1[4], (20, Some(1)), "the request from 0.2 s on");
        // standing in neutral, engine at low idle: 600 rpm on EEC1
        let eec1 = out.iter().find(|(_, f)| f.id() == 0x0CF00400).unwrap().1;
        assert_eq!(
            Wire::contract().decode(&eec1).unwrap(),
            Some(Msg::Eec1(Eec1 {
                engine_rpm: Some(600.0)
            }))
        );
    }

    #[test]
    fn sensor_silence_window_of_the_scenario() {
        let mut c = core(Some(scenario("stale_sensors.toml")));
        let mut out = Outbox::new();
        let mut sensors = Vec::new();
        for k in 0..400u32 {
            out.clear();
            c.cycle(10 * k * MS, &mut out);
            if out.iter().any(|(_, f)| f.id() == 0x0CFF1080) {
                sensors.push(k);
            }
            assert!(
                out.iter().any(|(_, f)| f.id() == 0x0CFF1180),
                "status at {k}"
            );
        }
        let missing: Vec<u32> = (0..400).filter(|k| !sensors.contains(k)).collect();
        assert_eq!(missing, (328..338).collect::<Vec<_>>(), "3.28 s + 0.1 s");
        assert_eq!(c.counters().silenced_frames, 10);
    }

    #[test]
    fn command_timeout_exhausts_at_the_deadline_and_recovers() {
        let mut c = core(None);
        let mut gw = Wire::contract();
        let mut out = Outbox::new();
        assert!(c.command_stale(), "no command yet: safe");
        let mut p_prev = 0.0;
        for k in 0..100u32 {
            let now = 10 * k * MS;
            out.clear();
            c.cycle(now, &mut out);
            let t = k as f64 * 0.01;
            let p = c.outputs().p_true_pa;
            if (0.5..=0.8).contains(&t) {
                // last command at 0.493 s → deadline 0.543 s: loading until 0.54, exhausting from 0.55
                if t <= 0.54 {
                    assert_eq!(c.applied().duty, 1.0, "t {t}");
                    assert!(p > p_prev, "t {t}: loading, p {p} after {p_prev}");
                } else if t < 0.8 {
                    assert_eq!(c.applied().duty, 0.0, "t {t}");
                    assert!(!c.applied().dog_enable);
                    assert!(c.command_stale());
                    if t >= 0.56 {
                        assert!(p < p_prev, "t {t}: exhausting, p {p} after {p_prev}");
                    }
                }
            }
            p_prev = p;
            if !(0.495..0.8).contains(&t) {
                // exhaust until 0.45 s, then load
                let duty = if t < 0.445 { 0.0 } else { 100.0 };
                c.on_frame(now + 3 * MS, Side::Gearbox, &cmd(&mut gw, 0x03, duty, 1));
                // after the silence the first command only starts the replay window's two-frame
                // resynchronisation (a lone old frame is never the first one taken); the second is
                // taken
                if (t - 0.8).abs() < 1e-9 {
                    assert_eq!(c.rejected().out_of_window, 1);
                    assert!(c.command_stale());
                    continue;
                }
                assert_eq!(c.rejected().out_of_window, if t < 0.8 { 0 } else { 1 });
                assert!(!c.command_stale());
                assert_eq!(
                    (c.applied().duty, c.applied().dog_enable),
                    (duty / 100.0, true)
                );
            }
        }
        let ev: Vec<PlantEvent> = c.drain_events().collect();
        let timeouts: Vec<&PlantEvent> = ev
            .iter()
            .filter(|e| matches!(e, PlantEvent::CommandTimeout { .. }))
            .collect();
        assert_eq!(timeouts.len(), 1);
        let PlantEvent::CommandTimeout { t_s, last_cmd_s } = timeouts[0] else {
            unreachable!()
        };
        assert!((last_cmd_s - 0.493).abs() < 1e-9 && (t_s - 0.543).abs() < 1e-9);
        assert!(ev.iter().any(
            // the second command after the silence (the first resynchronises the counter)
            |e| matches!(e, PlantEvent::CommandsResumed { t_s } if (t_s - 0.813).abs() < 1e-9)
        ));
        assert_eq!(c.counters().command_timeouts, 1);
        let to = c.summary(Duration::from_secs(1)).timeouts;
        assert_eq!(to.len(), 1);
        assert!((to[0].safe_at_s - to[0].last_cmd_s - 0.050).abs() < 1e-9);
        assert!((to[0].resumed_s.unwrap() - 0.813).abs() < 1e-9);
        // no shift was asked for: both load edges (start, resume) are outside shifts
        let s = c.summary(Duration::from_secs(1));
        assert_eq!(
            (s.load_phases_outside_shifts, s.enable_edges_outside_shifts),
            (2, 2)
        );
    }

    #[test]
    fn rejected_frames_are_counted_by_reason_and_never_applied() {
        let mut st = PlantSettings::contract();
        st.gateway_sa = Some(0x03);
        let mut c = PlantCore::new(st, &Params::thesis(), Wire::contract(), None).unwrap();
        let mut gw = Wire::contract();
        let now = 5 * MS;
        // another source address than the pinned gateway's
        c.on_frame(now, Side::Gearbox, &cmd(&mut gw, 0x04, 100.0, 1));
        // wrong checksum
        let f = cmd(&mut gw, 0x03, 100.0, 1);
        let mut d = [0u8; 8];
        d.copy_from_slice(f.data());
        d[0] ^= 0x01;
        c.on_frame(
            now,
            Side::Gearbox,
            &Frame::new_extended(f.id(), &d).unwrap(),
        );
        // wrong length
        c.on_frame(
            now,
            Side::Gearbox,
            &Frame::new_extended(f.id(), &d[..7]).unwrap(),
        );
        // unknown id
        c.on_frame(
            now,
            Side::Gearbox,
            &Frame::new_extended(0x0CFF3003, &d).unwrap(),
        );
        // a TC1 asking for reverse (the plant has no reverse)
        let tc1 = gw
            .encode_tc1(
                0x05,
                &Tc1 {
                    requested_gear: Some(-1),
                },
            )
            .unwrap();
        c.on_frame(now, Side::Gearbox, &tc1);
        assert_eq!(c.applied().duty, 0.0, "nothing applied");
        assert!(c.command_stale());
        // a valid one is applied, the same frame again is a repeated counter
        let f = cmd(&mut gw, 0x03, 40.0, 0);
        c.on_frame(now, Side::Gearbox, &f);
        assert_eq!(c.applied().duty, 0.4);
        c.on_frame(
            now + MS,
            Side::Gearbox,
            &cmd(&mut Wire::contract(), 0x03, 100.0, 1),
        );
        let r = c.rejected();
        assert_eq!(
            r,
            Rejected {
                unknown: 1,
                not_data: 0,
                wrong_length: 1,
                bad_checksum: 1,
                repeated_counter: 0,
                out_of_window: 1,
                wrong_source: 1,
                unsupported_gear: 1,
            },
            "a fresh encoder 1 ms later is outside the replay window: {r:?}"
        );
        // the fresh encoder's frame had counter 0 after the accepted counter 2, 1 ms later: a
        // restarted gateway is not trusted before a silence (replay window) → not applied
        assert_eq!(c.applied().duty, 0.4);
        c.on_frame(now + 2 * MS, Side::Gearbox, &f);
        assert_eq!(c.rejected().repeated_counter, 1);
        assert_eq!(c.applied().duty, 0.4, "the repeated frame was not applied");
        assert_eq!(c.counters().commands_accepted, 1);
        // after 30 ms without an accepted command, two consecutive frames of the restarted
        // gateway resynchronise the window: the second is applied
        let mut g2 = Wire::contract();
        c.on_frame(now + 40 * MS, Side::Gearbox, &cmd(&mut g2, 0x03, 100.0, 1));
        assert_eq!(c.applied().duty, 0.4);
        c.on_frame(now + 50 * MS, Side::Gearbox, &cmd(&mut g2, 0x03, 100.0, 1));
        assert_eq!(c.applied().duty, 1.0);
        assert_eq!(c.counters().commands_accepted, 2);
        assert_eq!(c.rejected().out_of_window, 2);
    }

    #[test]
    fn without_the_forwarded_tc1_the_io_unit_does_not_shift_and_says_why() {
        let mut c = core(Some(scenario("launch_two_upshifts.toml")));
        let mut gw = Wire::contract();
        let mut out = Outbox::new();
        for k in 0..150u32 {
            let now = 10 * k * MS;
            out.clear();
            c.cycle(now, &mut out);
            c.on_frame(now + 3 * MS, Side::Gearbox, &cmd(&mut gw, 0x03, 0.0, 0));
            // TC1 only on the vehicle bus (a gateway that does not forward it)
        }
        let s = c.summary(1500 * MS);
        assert!(!s.engaged_all);
        assert_eq!(s.shifts.len(), 1);
        assert!(!s.shifts[0].started);
        let why = s.shifts[0].why.as_deref().unwrap();
        assert!(
            why.contains("never received the request for gear 1"),
            "{why}"
        );
        assert_eq!(c.outputs().phase, ShiftPhase::InGear);
        assert_eq!(c.outputs().requested_gear, 0);
    }

    #[test]
    fn scripted_commands_count_load_phases_and_enable_edges_per_shift() {
        let mut c = core(Some(scenario("launch_two_upshifts.toml")));
        let mut gw = Wire::contract();
        let mut rx = Wire::contract();
        let mut out = Outbox::new();
        for k in 0..300u32 {
            let now = 10 * k * MS;
            out.clear();
            c.cycle(now, &mut out);
            let phase = out
                .iter()
                .find_map(|(_, f)| match rx.receive(f) {
                    Ok(Some(Msg::Status(s))) => s.shift_phase,
                    _ => None,
                })
                .unwrap();
            for (_, f) in out.iter().filter(|(s, _)| *s == Side::Vehicle) {
                if rx.is_tc1(f) {
                    c.on_frame(now + MS, Side::Gearbox, f);
                }
            }
            // before the request a stray pulse; during the shift two load pulses, the dog
            // enabled once the sequencer waits for it
            let duty = if (5..8).contains(&k) || (30..35).contains(&k) || (40..45).contains(&k) {
                100.0
            } else {
                0.0
            };
            let enable = u8::from(phase == ShiftPhase::WaitingForDog.code() || phase == 5);
            c.on_frame(
                now + 3 * MS,
                Side::Gearbox,
                &cmd(&mut gw, 0x03, duty, enable),
            );
        }
        let s = c.summary(3 * Duration::from_secs(1));
        let r = &s.shifts[0];
        assert!(r.started, "{r:?}");
        assert_eq!((r.load_phases, r.enable_edges), (2, 1), "{r:?}");
        assert_eq!(r.sync_mode, Some(1));
        assert_eq!(s.load_phases_outside_shifts, 1);
        assert!(r.attempts >= 1, "the dog reached the faces: {r:?}");
        assert!(r.dw_contact_rad_s.is_some() && r.sync_s.is_some());
    }

    #[test]
    fn a_silent_gateway_trips_the_command_timeout_in_the_closed_loop() {
        // the gateway falls silent for 0.3 s during the launch's synchronization
        let s = closed_loop(scenario("launch_two_upshifts.toml"), Some((0.45, 0.75)));
        assert_eq!(s.command_timeouts, 1, "{s:#?}");
        // last command at 0.443 s → safe from 0.493 s: the cycles 0.50 … 0.76 s (after the silence
        // the replay window rejects the 0.753 s command and resynchronises on the 0.763 s one),
        // and the first cycle before any command
        assert_eq!(s.rejected.out_of_window, 1);
        assert_eq!(
            s.counters.timeout_cycles,
            27 + 1,
            "{:?} {:?}",
            s.counters,
            s.rejected
        );
    }
}
