//! The gateway's per-cycle core, sans IO: feed it received frames and the time, send what it returns.
//!
//! Every cycle (`cycle(now)`): the latest valid GBX_SENSORS / GBX_STATUS become the synchronizer's
//! inputs (pressure observer + synchronizer step), and GW_CSB_CMD, GW_SYNC_STATUS (gearbox bus) and
//! ETC1 (vehicle bus; ETC2 every 100 ms) are produced. TC1 from the vehicle bus is forwarded to the
//! gearbox bus as it arrives (only when addressed to the gateway's claimed address, rate-limited).
//! Whether actuation is allowed is decided in one place, the receive side's safe-state authority
//! ([`crate::daemon::gateway::safety::Authority`]): the safe state — exhaust, dog enable off — is commanded at once
//! when a required input (GBX_SENSORS, GBX_STATUS) is not live (lost, stale, n/a, implausible, fewer
//! than 3 good frames since), another node sends our GW_CSB_CMD, a bus failed, a CAN controller is
//! bus-off (its SocketCAN error frames, `dogsync_can::health`), or at shutdown; with live inputs the
//! shift phase limits load and dog enable. The TX safety gate
//! ([`dogsync_can::gate::Gate`]) every frame leaves through only reads that decision (a
//! [`dogsync_can::gate::Permit`]). Frames are checked against the bus the contract puts their
//! message on before their counter enters the replay window. The J1939 address claim (PGN 60928)
//! runs on the vehicle bus. Every dropped or rejected frame is counted by reason ([`Drops`](super::settings::Drops)). Time
//! is an argument (`Duration` since the start), never read here.

use std::time::Duration;

use dogsync_can::bus::RxFilter;
use dogsync_can::codec::{CodecError, RxFault};
use dogsync_can::frame::Frame;
use dogsync_can::gate::{Gate, GateStats, Permit, Rejection};
use dogsync_can::health::{BusHealth, ControllerState, ErrorFrame, Transition};
use dogsync_can::j1939::{
    AddressClaimer, ClaimState, Id, Name, ADDR_NULL, PGN_ADDRESS_CLAIMED, PGN_REQUEST,
};
use dogsync_physics::params::rpm_to_rad_s;
use dogsync_sync::stuck::{StuckInputs, StuckSensorDetector};
use dogsync_sync::{Controller, ShiftPhase, SyncInputs, SyncOutputs, SyncPhase};

use crate::daemon::config::GatewayConfig;
use crate::daemon::gateway::safety::{Authority, Input, Verdict};
pub use crate::daemon::gateway::safety::{InputFault, SafeReason};
use crate::daemon::gateway::settings::{CoreSettings, Counters};
use crate::daemon::gateway::tc1_forward::{ClaimedAddress, Tc1Filter, Tc1Policy, Tc1Refusal};
use crate::daemon::side::{Outbox, Side};
use crate::daemon::DaemonError;
use dogsync_can::wire::{
    CsbCmd, Eec1, Etc1, Etc2, GbxSensors, GbxStatus, Kind, Msg, SyncStatus, Wire,
};

/// A state change worth one log line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Event {
    SafeEntered(SafeReason),
    SafeLeft,
    AddressClaimed(u8),
    /// Another ECU with a higher-priority NAME took our address; `None`: no address left.
    AddressLost(Option<u8>),
    /// The CAN controller of a bus changed state (error frames, restart, reopened socket).
    BusState(Side, Transition),
}

/// The gateway's own messages on the vehicle bus, sent from its claimed J1939 address.
const OWN_VEHICLE_MESSAGES: [&str; 3] = ["AddressClaim", "ETC1", "ETC2"];

/// The command of the safe state (the same content as the TX gate's safe frame: exhaust, enable
/// off, SyncMode 0, SyncPhase 0).
pub(crate) const SAFE_CMD: CsbCmd = CsbCmd {
    duty_pct: 0.0,
    dog_enable: 0,
    sync_mode: 0,
    sync_phase: 0,
};

/// The gateway core.
pub struct GatewayCore {
    s: CoreSettings,
    wire: Wire,
    gate: Gate,
    /// The TC1 fast path's frames (ignored unless `s.forward_tc1`).
    tc1_filter: Tc1Filter,
    ctrl: Box<dyn Controller>,
    claimer: AddressClaimer,
    claimed: Option<u8>,
    /// The address TC1 must be sent to (shared with the TC1 fast path).
    tc1_to: ClaimedAddress,
    tc1: Tc1Policy,
    /// The one safe-state authority.
    auth: Authority,
    /// Permit bits of CsbSolenoidDuty and DogEnable in the TX gate.
    duty_bit: u8,
    enable_bit: u8,
    /// Latest valid GBX_SENSORS and when it arrived.
    sensors: Option<(Duration, GbxSensors)>,
    /// The reference of the speed-step check: the last accepted GBX_SENSORS (a rejected frame never
    /// becomes it), dropped when the input fell silent.
    step_ref: Option<GbxSensors>,
    /// Arrival of the last GBX_SENSORS frame received (any content) and that frame, for the silence
    /// that drops the reference (and, with the `step_reference` interlock off, the old reference).
    last_rx: Option<(Duration, GbxSensors)>,
    /// Latest valid GBX_STATUS.
    status: Option<GbxStatus>,
    eec1: Option<Eec1>,
    bus_failed: [bool; 2],
    /// The controller of each bus, from its error frames; `bus_off` holds the safe state.
    health: [BusHealth; 2],
    bus_off: [bool; 2],
    shutdown: bool,
    /// The state last commanded (for the entry/exit events).
    safe: Option<SafeReason>,
    last_out: SyncOutputs,
    last_cmd: CsbCmd,
    counters: Counters,
    events: Vec<Event>,
    /// Stuck input-shaft sensor detector (`with_stuck_detector`), the arrival time of the
    /// GBX_SENSORS it judged last, and its verdict.
    stuck: Option<StuckSensorDetector>,
    stuck_fed: Option<Duration>,
    sensor_stuck: bool,
}

impl GatewayCore {
    /// A core over the contract wire layer with a controller (thesis synchronizer or a baseline).
    pub fn new(
        s: CoreSettings,
        wire: Wire,
        ctrl: Box<dyn Controller>,
    ) -> Result<Self, DaemonError> {
        let gate = Gate::new(&s.gate_config(), &wire.codec).map_err(DaemonError::TxGate)?;
        let bit = |sig: &str| {
            gate.permit_bits("GW_CSB_CMD", &[sig])
                .map_err(DaemonError::TxGate)
        };
        let (duty_bit, enable_bit) = (bit("CsbSolenoidDuty")?, bit("DogEnable")?);
        let mut claimer = AddressClaimer::new(Name(s.name), s.address, (128, 247))
            .map_err(DaemonError::Address)?;
        // the gearbox I/O unit's address is not an alternative (nor the console's or the engine's)
        claimer.reserve(&[s.io_unit_sa, s.shift_console_sa, s.engine_sa]);
        let tc1_filter = Tc1Filter::from_codec(&wire.codec).map_err(DaemonError::Tc1)?;
        let tc1_id = wire
            .codec
            .message_id("TC1")
            .map(|id| wire.codec.message(id).id)
            .map_err(DaemonError::Tc1)?;
        let tc1 = Tc1Policy::new(tc1_id, s.address, s.shift_console_sa);
        let auth = Authority::new(s.stale_input, s.stale_status, s.interlocks);
        Ok(Self {
            s,
            wire,
            gate,
            tc1_filter,
            ctrl,
            claimer,
            claimed: None,
            tc1_to: ClaimedAddress::new(),
            tc1,
            auth,
            duty_bit,
            enable_bit,
            sensors: None,
            step_ref: None,
            last_rx: None,
            status: None,
            eec1: None,
            bus_failed: [false; 2],
            health: [BusHealth::default(), BusHealth::default()],
            bus_off: [false; 2],
            shutdown: false,
            safe: Some(SafeReason::NoInput),
            last_out: SyncOutputs::default(),
            last_cmd: SAFE_CMD,
            counters: Counters::default(),
            events: Vec::with_capacity(8),
            stuck: None,
            stuck_fed: None,
            sensor_stuck: false,
        })
    }

    /// Also judge the input shaft speed with a stuck-sensor detector (`sync::stuck`): a frozen
    /// value while the free shaft must decelerate is a safe-state reason like an implausible one.
    pub fn with_stuck_detector(mut self, d: StuckSensorDetector) -> Self {
        self.stuck = Some(d);
        self
    }

    /// Feed the stuck-sensor detector the latest accepted GBX_SENSORS (once per frame, at its
    /// arrival time) with the latest GBX_STATUS and the observer's estimate.
    fn judge_stuck(&mut self) {
        let (Some(d), Some((t, m))) = (self.stuck.as_mut(), self.sensors) else {
            return;
        };
        if self.stuck_fed == Some(t) {
            return;
        }
        self.stuck_fed = Some(t);
        let st = self.status.unwrap_or_default();
        let before = d.detections();
        let v = d.step(
            t,
            &StuckInputs {
                input_rpm: m.input_rpm,
                clutch_pct: m.clutch_pct,
                shift_phase: st.shift_phase,
                split_shifting: st.split_shifting,
                p_est_pa: self.last_out.p_est_pa,
            },
        );
        self.counters.stuck_detections += d.detections() - before;
        self.sensor_stuck = v.is_stuck();
        self.auth.set_stuck(self.sensor_stuck);
    }

    /// The settings the core runs with (from the configuration).
    pub fn settings(&self) -> &CoreSettings {
        &self.s
    }
    /// The counters so far, with the codec's missed frames and both buses' error counts.
    pub fn counters(&self) -> Counters {
        Counters {
            rx_missed_frames: self.wire.codec.missed_frames(),
            can_errors: {
                let mut c = *self.health[0].counts();
                c.add(self.health[1].counts());
                c
            },
            ..self.counters
        }
    }
    /// Why the last cycle commanded the safe state, if it did.
    pub fn safe_reason(&self) -> Option<SafeReason> {
        self.safe
    }
    /// The synchronizer's outputs of the last cycle.
    pub fn last_outputs(&self) -> &SyncOutputs {
        &self.last_out
    }
    /// The command sent in the last cycle (the safe command in the safe state).
    pub fn last_command(&self) -> CsbCmd {
        self.last_cmd
    }
    pub(crate) fn controller_name(&self) -> &'static str {
        self.ctrl.name()
    }
    /// The J1939 address in use on the vehicle bus, once claimed.
    pub fn address(&self) -> Option<u8> {
        self.claimer.address()
    }
    /// The latest valid GBX_SENSORS, if the input is live at `now` (fresh, no fault since).
    pub(crate) fn fresh_sensors(&self, now: Duration) -> Option<GbxSensors> {
        let (_, s) = self.sensors?;
        self.auth
            .reason_of(Input::Sensors, now)
            .is_none()
            .then_some(s)
    }
    /// What the safe-state authority allows at `now`.
    pub fn verdict(&self, now: Duration) -> Verdict {
        self.auth.verdict(now)
    }
    /// What the core reads on the vehicle bus, as receive filters for that bus's socket: J1939
    /// address management (address claims, requests) and the contract's EEC1 and CCVS1 (and TC1
    /// when the core forwards it itself). Everything else there — other nodes' traffic, gearbox
    /// messages on the wrong bus — the core would only count; a socket with these filters never
    /// wakes it for them (a flood of foreign frames costs the gateway nothing). Empty (receive
    /// everything) when one bus carries both sides.
    pub(crate) fn vehicle_rx_filters(&self) -> Vec<RxFilter> {
        if self.s.same_bus {
            return Vec::new();
        }
        let mut v = vec![
            RxFilter {
                id: PGN_ADDRESS_CLAIMED << 8,
                mask: 0x03FF_0000,
            },
            RxFilter {
                id: PGN_REQUEST << 8,
                mask: 0x03FF_0000,
            },
        ];
        let mut kinds = vec![Kind::Eec1, Kind::Ccvs1];
        if self.s.forward_tc1 {
            kinds.push(Kind::Tc1);
        }
        for k in kinds {
            match self.wire.rx_filter(k) {
                Some(f) => v.push(f),
                None => return Vec::new(),
            }
        }
        v
    }

    /// The address TC1 must be addressed to, shared with the TC1 fast path (updated by the core
    /// whenever its claim changes).
    pub(crate) fn tc1_destination(&self) -> ClaimedAddress {
        self.tc1_to.clone()
    }
    /// Engine speed from the latest EEC1 (for logs).
    pub fn engine_rpm(&self) -> Option<f64> {
        self.eec1.and_then(|e| e.engine_rpm)
    }
    /// Per-message TX gate counts.
    pub fn gate_stats(&self) -> Vec<GateStats> {
        self.gate.stats()
    }
    /// State changes since the last call (the shell logs them).
    pub(crate) fn drain_events(&mut self) -> std::vec::Drain<'_, Event> {
        self.events.drain(..)
    }
    /// The bus reported lost frames (receiver overrun).
    pub(crate) fn note_overrun(&mut self, lost: u64) {
        self.counters.drops.rx_overrun += lost;
    }
    /// A received frame was stamped before the gateway started (`gateway::cycle_loop::arrival`).
    pub(crate) fn note_too_old(&mut self) {
        self.counters.rx_frames += 1;
        self.counters.drops.rx_before_start += 1;
    }
    /// A send failed on the bus.
    pub(crate) fn note_send_failed(&mut self) {
        self.counters.drops.tx_send_failed += 1;
    }

    /// Is a synchronization in progress (waiting, loading, exhausting or dog enabled)?
    pub fn synchronizing(&self) -> bool {
        matches!(
            self.last_out.phase,
            SyncPhase::Waiting | SyncPhase::Loading | SyncPhase::Exhausting | SyncPhase::DogEnabled
        )
    }

    /// Swap settings and (optionally) the controller, keeping inputs and codec state (config reload).
    /// Refused while a synchronization runs (a new controller's observer would start from ambient)
    /// and for settings that need a restart.
    pub(crate) fn reconfigure(
        &mut self,
        s: CoreSettings,
        ctrl: Option<Box<dyn Controller>>,
    ) -> Result<(), ReloadRefused> {
        if self.synchronizing() {
            return Err(ReloadRefused::Synchronizing {
                phase: self.last_out.phase,
            });
        }
        let restart = |what: &'static str| ReloadRefused::NeedsRestart { fields: vec![what] };
        if s.address != self.s.address || s.name != self.s.name {
            return Err(restart("the J1939 address or NAME"));
        }
        if s.same_bus != self.s.same_bus {
            return Err(restart("the interfaces"));
        }
        if s.cycle_s != self.s.cycle_s {
            return Err(restart("timing.cycle_s"));
        }
        if s.shift_console_sa != self.s.shift_console_sa {
            return Err(restart("j1939.shift_console_sa"));
        }
        // The gate keeps its counters (one GW_CSB_CMD counter sequence); the authority its state,
        // with the new timeouts.
        self.auth.set_timeouts(s.stale_input, s.stale_status);
        let (forward_tc1, interlocks) = (self.s.forward_tc1, self.s.interlocks);
        self.s = CoreSettings {
            forward_tc1,
            interlocks,
            ..s
        };
        if let Some(c) = ctrl {
            self.ctrl = c;
        }
        Ok(())
    }

    /// Start-up: the address claim on the vehicle bus.
    pub fn start(&mut self, now: Duration, out: &mut Outbox) {
        let f = self.claimer.start(now);
        self.tc1_to.set(self.claimer.address());
        self.emit(now, Side::Vehicle, f, out);
    }

    /// A bus (socket) failed or recovered. On failure the safe frames are produced at once (the
    /// shell sends them on whatever bus still works); on recovery the receive counters restart.
    pub(crate) fn set_bus_failed(
        &mut self,
        now: Duration,
        side: Side,
        failed: bool,
        out: &mut Outbox,
    ) {
        let was = self.bus_failed[side as usize];
        self.bus_failed[side as usize] = failed;
        self.auth.set_bus_failed(side as usize, failed);
        if failed && !was {
            self.safe_now(now, SafeReason::BusFailed, out);
        } else if !failed && was {
            // like a start: the counters restart, and the inputs must be live again (3 frames)
            self.wire.codec.reset_rx();
            self.auth.reset_inputs();
            // The interface was down and is up again: its controller restarted.
            if let Some(t) = self.health[side as usize].reopened() {
                self.on_bus_state(now, side, t, out);
            }
        }
    }

    /// The controller of `side`'s bus, as its error frames tell.
    pub(crate) fn bus_health(&self, side: Side) -> &BusHealth {
        &self.health[side as usize]
    }

    /// Frames the kernel dropped at a full socket receive queue (reported by the bus).
    pub(crate) fn note_queue_overflow(&mut self, lost: u64) {
        self.counters.drops.rx_queue_overflow += lost;
    }

    /// A controller state change: logged (an event) and, for bus-off, an input of the safe-state
    /// authority: the safe state at once, held until the controller works again (restarted,
    /// frames resumed, socket reopened); then, as after a reopened socket, the receive counters
    /// restart and the inputs must be live again (3 good frames).
    fn on_bus_state(&mut self, now: Duration, side: Side, t: Transition, out: &mut Outbox) {
        self.events.push(Event::BusState(side, t));
        let off = t.to == ControllerState::BusOff;
        let sides: &[Side] = if self.s.same_bus {
            &[Side::Vehicle, Side::Gearbox]
        } else {
            std::slice::from_ref(&side)
        };
        let was = self.bus_off[side as usize];
        for &s in sides {
            self.bus_off[s as usize] = off;
            self.auth.set_bus_off(s as usize, off);
        }
        if off && !was {
            self.safe_now(now, SafeReason::BusOff, out);
        } else if !off && was {
            self.wire.codec.reset_rx();
            self.auth.reset_inputs();
        }
    }

    /// A SocketCAN error frame on `side`'s bus: counted, and the state change it reports.
    fn on_error_frame(&mut self, now: Duration, side: Side, e: &ErrorFrame, out: &mut Outbox) {
        if let Some(t) = self.health[side as usize].on_error_frame(now, e) {
            self.on_bus_state(now, side, t, out);
        }
    }

    /// Is this side's bus marked failed?
    pub fn bus_failed(&self, side: Side) -> bool {
        self.bus_failed[side as usize]
    }

    /// One received frame.
    pub fn on_frame(&mut self, now: Duration, side: Side, frame: &Frame, out: &mut Outbox) {
        // With the TC1 fast path, TC1 is its: the originals on the vehicle bus (forwarded and
        // counted there) and its forwarded copies on the gearbox bus (our own frames).
        if !self.s.forward_tc1 && !self.s.same_bus && self.tc1_filter.matches(frame) {
            return;
        }
        self.counters.rx_frames += 1;
        if let Some(e) = ErrorFrame::of(frame) {
            self.on_error_frame(now, side, &e, out);
            return;
        }
        if let Some(t) = self.health[side as usize].on_frame(now) {
            self.on_bus_state(now, side, t, out);
        }
        let on_vehicle = side == Side::Vehicle || self.s.same_bus;
        let on_gearbox = side == Side::Gearbox || self.s.same_bus;
        if frame.is_extended() && frame.is_data() {
            let pgn = Id::from_raw(frame.id()).pgn();
            if pgn == PGN_ADDRESS_CLAIMED || pgn == PGN_REQUEST {
                self.counters.j1939_management += 1;
                if on_vehicle {
                    let before = self.claimer.state();
                    let resp = self.claimer.handle(now, frame);
                    self.follow_claim();
                    if let Some(resp) = resp {
                        self.emit(now, Side::Vehicle, resp, out);
                    }
                    self.claim_changes(before);
                }
                return;
            }
        }
        // The bus first: a frame on the other bus than the contract puts its message on never
        // reaches that message's replay window (so a vehicle-bus node cannot move the gearbox
        // bus's counters), and our own command from another node is a foreign sender.
        let kind = self.wire.kind(frame);
        if let Some(k) = kind {
            let home = if k.on_gearbox_bus() {
                on_gearbox
            } else {
                on_vehicle
            };
            if k == Kind::Cmd && on_gearbox {
                self.foreign_command(now, out);
                return;
            }
            if (!home || k.is_gateways()) && self.s.interlocks.bus_before_window {
                self.counters.drops.rx_wrong_bus += 1;
                return;
            }
        }
        let msg = match self.wire.receive_at(now, frame) {
            Ok(Some(m)) => m,
            Ok(None) => return,
            Err(e) => {
                self.count_rx_error(&e);
                return;
            }
        };
        match msg {
            Msg::Sensors(m) if on_gearbox => self.take_sensors(now, m),
            Msg::Status(m) if on_gearbox => self.take_status(now, m),
            Msg::Eec1(m) if on_vehicle => self.eec1 = Some(m),
            Msg::Ccvs1(_) if on_vehicle => {}
            Msg::Tc1(_) if on_vehicle => self.forward_tc1(now, frame, out),
            // A message on the wrong bus (with the bus check after the window: the mutation test).
            _ => self.counters.drops.rx_wrong_bus += 1,
        }
    }

    /// A console's TC1: forwarded to the gearbox bus only from the console, addressed to our
    /// claimed address, normalised and rate-limited ([`Tc1Policy`]).
    fn forward_tc1(&mut self, now: Duration, frame: &Frame, out: &mut Outbox) {
        if Id::from_raw(frame.id()).sa() != self.s.shift_console_sa {
            self.counters.drops.tc1_foreign_source += 1;
            return;
        }
        if self.s.same_bus {
            return;
        }
        match self.tc1.decide(now, frame, self.claimer.address()) {
            Ok(f) => {
                self.counters.tc1_forwarded += 1;
                self.emit(now, Side::Gearbox, f, out);
            }
            Err(Tc1Refusal::WrongDestination { .. }) => {
                self.counters.drops.tc1_wrong_destination += 1
            }
            Err(Tc1Refusal::RateLimited) => self.counters.drops.tc1_rate_limited += 1,
        }
    }

    /// Another node sends GW_CSB_CMD on the gearbox bus: all actuation off until restart, at once.
    fn foreign_command(&mut self, now: Duration, out: &mut Outbox) {
        self.counters.drops.rx_foreign_command += 1;
        self.auth.foreign_command();
        if self.auth.verdict(now).reason == Some(SafeReason::ForeignCommand) {
            self.safe_now(now, SafeReason::ForeignCommand, out);
        }
    }

    fn count_rx_error(&mut self, e: &CodecError) {
        let d = &mut self.counters.drops;
        *match e.rx_fault() {
            Some(RxFault::NotData) => &mut d.rx_not_data,
            Some(RxFault::WrongLength) => &mut d.rx_wrong_length,
            Some(RxFault::BadChecksum) => &mut d.rx_bad_checksum,
            Some(RxFault::RepeatedCounter) => &mut d.rx_repeated_counter,
            Some(RxFault::CounterOutOfWindow) => &mut d.rx_counter_window,
            // a frame that selects no multiplexed signal matches no message either
            Some(RxFault::UnknownFrame | RxFault::UnknownMux) | None => &mut d.rx_unknown,
        } += 1;
    }

    /// A decoded GBX_SENSORS: checked, then the input of the next cycles (or a fault).
    fn take_sensors(&mut self, now: Duration, m: GbxSensors) {
        // a silence (no frame at all for the timeout) drops the step reference: start afresh
        if self
            .last_rx
            .is_some_and(|(t, _)| now.saturating_sub(t) > self.s.stale_input)
        {
            self.step_ref = None;
        }
        let verdict = if self.s.interlocks.input_faults {
            self.check_sensors(now, &m)
        } else {
            Ok(())
        };
        self.last_rx = Some((now, m));
        match verdict {
            Ok(()) => {
                self.sensors = Some((now, m));
                self.step_ref = Some(m);
                self.counters.sensors_accepted += 1;
                self.auth.good(Input::Sensors, now, None);
            }
            Err(f) => {
                let d = &mut self.counters.drops;
                match f {
                    // the sensor says it has no value: no continuity to judge a step against, the
                    // next available value starts afresh (still three good frames to recover)
                    InputFault::SpeedNotAvailable => {
                        d.rx_speed_not_available += 1;
                        self.step_ref = None;
                    }
                    InputFault::SpeedTooHigh => d.rx_speed_too_high += 1,
                    InputFault::SpeedStep => d.rx_speed_step += 1,
                    _ => {}
                }
                self.auth.bad(Input::Sensors, f);
            }
        }
    }

    /// A decoded GBX_STATUS: valid (ShiftPhase from the contract's table, both gears available),
    /// then the input of the next cycles; otherwise a fault of the input.
    fn take_status(&mut self, now: Duration, m: GbxStatus) {
        let verdict = if self.s.interlocks.input_faults {
            Self::check_status(&m)
        } else {
            Ok(())
        };
        match verdict {
            Ok(()) => {
                self.status = Some(m);
                self.counters.status_accepted += 1;
                self.auth.good(Input::Status, now, m.shift_phase);
            }
            Err(f) => {
                self.counters.drops.rx_status_invalid += 1;
                self.auth.bad(Input::Status, f);
            }
        }
    }

    /// ShiftPhase 0–8 (not n/a, not 9–14) and RequestedGear, CurrentGear available.
    pub(crate) fn check_status(m: &GbxStatus) -> Result<(), InputFault> {
        match (m.shift_phase, m.requested_gear, m.current_gear) {
            (Some(p), Some(_), Some(_)) if p <= 8 => Ok(()),
            (Some(p), Some(_), Some(_)) if p < 15 => Err(InputFault::PhaseUndefined),
            _ => Err(InputFault::StatusNotAvailable),
        }
    }

    /// Every input check of one GBX_SENSORS frame, in order; the first failing one is reported.
    pub(crate) fn check_sensors(&self, now: Duration, m: &GbxSensors) -> Result<(), InputFault> {
        let (wi, wo) = Self::check_available(m)?;
        self.check_max_speed(wi, wo)?;
        self.check_speed_step(now, wi, wo)?;
        Ok(())
    }

    /// Both shaft speeds present (not "not available") and finite.
    fn check_available(m: &GbxSensors) -> Result<(f64, f64), InputFault> {
        match (m.input_rpm, m.output_rpm) {
            (Some(a), Some(b)) if a.is_finite() && b.is_finite() => Ok((a, b)),
            _ => Err(InputFault::SpeedNotAvailable),
        }
    }

    /// Neither shaft above `plausibility.max_shaft_speed_rpm`.
    fn check_max_speed(&self, wi: f64, wo: f64) -> Result<(), InputFault> {
        let max = self.s.max_shaft_speed_rpm;
        if wi > max || wo > max {
            Err(InputFault::SpeedTooHigh)
        } else {
            Ok(())
        }
    }

    /// No jump above `plausibility.max_speed_step_rpm` from the last *accepted* frame: a rejected
    /// frame never becomes the reference, so a held implausible value stays rejected until the
    /// speeds are back near the last plausible ones, or the input fell silent for `stale_input_s`
    /// (then it starts afresh; [`GatewayCore::take_sensors`] drops the reference).
    fn check_speed_step(&self, now: Duration, wi: f64, wo: f64) -> Result<(), InputFault> {
        let reference = if self.s.interlocks.step_reference {
            self.step_ref
        } else {
            // the one-frame debounce: against the previous frame received, whatever it was
            self.last_rx
                .filter(|(t, _)| now.saturating_sub(*t) <= self.s.stale_input)
                .map(|(_, m)| m)
        };
        if let Some(p) = reference {
            let step = self.s.max_speed_step_rpm;
            let jump = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() > step);
            if jump(p.input_rpm, wi) || jump(p.output_rpm, wo) {
                return Err(InputFault::SpeedStep);
            }
        }
        Ok(())
    }

    fn inputs(&self, usable: bool) -> SyncInputs {
        let s = self.sensors.map(|x| x.1).unwrap_or_default();
        let st = self.status.unwrap_or_default();
        let gear = |g: Option<i16>| g.map_or(0, |g| g.clamp(0, 255) as u8);
        let d = SyncInputs::default();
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
            split_pos: st.split_position.unwrap_or(d.split_pos),
            range_pos: st.range_position.unwrap_or(d.range_pos),
        }
    }

    /// The TX gate allows the gateway's own vehicle-bus messages from the address it claims now
    /// (after losing 0x03 in a contention the claim and ETC1/ETC2 go on from the new address); with
    /// no address left, only the "cannot claim" address claim from the null address (J1939-81).
    /// Called after `AddressClaimer::handle`, the only place the address changes (`poll` only
    /// confirms the address being claimed), so not in the cycle.
    fn follow_claim(&mut self) {
        self.tc1_to.set(self.claimer.address());
        match (self.claimer.address(), self.claimer.state()) {
            (Some(a), _) => self.gate.set_source(&OWN_VEHICLE_MESSAGES, a),
            (None, ClaimState::CannotClaim) => self.gate.set_source(&["AddressClaim"], ADDR_NULL),
            _ => 0,
        };
    }

    fn claim_changes(&mut self, before: ClaimState) {
        let after = self.claimer.state();
        if before == after {
            return;
        }
        let now_addr = self
            .claimer
            .may_transmit()
            .then(|| self.claimer.address())
            .flatten();
        match (self.claimed, now_addr) {
            (Some(a), b) if b != Some(a) => {
                self.events.push(Event::AddressLost(self.claimer.address()));
                self.claimed = None;
                if let Some(b) = b {
                    self.claimed = Some(b);
                    self.events.push(Event::AddressClaimed(b));
                }
            }
            (None, Some(b)) => {
                self.claimed = Some(b);
                self.events.push(Event::AddressClaimed(b));
            }
            _ => {}
        }
        if matches!(after, ClaimState::CannotClaim) && self.claimed.is_some() {
            self.claimed = None;
            self.events.push(Event::AddressLost(None));
        }
    }

    /// One control cycle at `now`.
    pub fn cycle(&mut self, now: Duration, out: &mut Outbox) {
        self.counters.cycles += 1;
        let before = self.claimer.state();
        if let Some(f) = self.claimer.poll(now) {
            self.emit(now, Side::Vehicle, f, out);
        }
        if self.claimed.is_none() {
            if let (true, Some(a)) = (self.claimer.may_transmit(), self.claimer.address()) {
                self.claimed = Some(a);
                self.events.push(Event::AddressClaimed(a));
            }
        } else {
            self.claim_changes(before);
        }
        self.judge_stuck();
        let v = self.auth.verdict(now);
        let reason = v.reason;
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
        let o = self.ctrl.step(now, &inp);
        self.last_out = o;
        let cmd = if reason.is_some() {
            self.counters.safe_cycles += 1;
            SAFE_CMD
        } else {
            // the shift phase's interlocks: no load outside 3–5, no dog enable outside 4–5
            let duty = (o.duty * 100.0).clamp(0.0, 100.0);
            let load = duty > 0.0 && !v.load;
            let enable = o.dog_enable && !v.enable;
            self.counters.load_interlocked += u64::from(load);
            self.counters.enable_interlocked += u64::from(enable);
            CsbCmd {
                duty_pct: if v.load { duty } else { 0.0 },
                dog_enable: u8::from(o.dog_enable && v.enable),
                sync_mode: o.mode as u8,
                sync_phase: o.phase as u8,
            }
        };
        self.send_cmd(now, cmd, out);
        let ss = SyncStatus {
            est_chamber_kpa: Some(o.p_est_pa / 1000.0),
            mismatch_rad_s: (inp.requested_gear != 0).then_some(o.dw_rad_s),
            sync_time_ms: o.t_sync_s.map(|t| t * 1000.0),
        };
        match self.wire.encode_sync_status(self.s.address, &ss) {
            Ok(f) => self.emit(now, Side::Gearbox, f, out),
            Err(_) => self.counters.drops.tx_encode_failed += 1,
        }
        self.vehicle_frames(now, out);
    }

    fn send_cmd(&mut self, now: Duration, cmd: CsbCmd, out: &mut Outbox) {
        self.last_cmd = cmd;
        match self.wire.encode_cmd(self.s.address, &cmd) {
            Ok(f) => self.emit(now, Side::Gearbox, f, out),
            Err(_) => self.counters.drops.tx_encode_failed += 1,
        }
    }

    /// ETC1 every cycle, ETC2 every 100 ms, from the gearbox sensors and status.
    fn vehicle_frames(&mut self, now: Duration, out: &mut Outbox) {
        if !self.claimer.may_transmit() {
            return;
        }
        let Some(sa) = self.claimer.address() else {
            return;
        };
        // Speeds only from valid, fresh sensors; "not available" otherwise.
        let s = match self.safe {
            None | Some(SafeReason::Shutdown) => self.sensors.map(|x| x.1).unwrap_or_default(),
            _ => GbxSensors::default(),
        };
        let st = self.status;
        let shifting = st.and_then(|st| st.shift_phase).map(|p| (p != 0) as u8);
        let etc1 = Etc1 {
            shift_in_process: shifting,
            output_rpm: s.output_rpm,
            input_rpm: s.input_rpm,
        };
        match self.wire.encode_etc1(sa, &etc1) {
            Ok(f) => self.emit(now, Side::Vehicle, f, out),
            Err(_) => self.counters.drops.tx_encode_failed += 1,
        }
        let every = ((0.100 / self.s.cycle_s).round() as u64).max(1);
        if (self.counters.cycles - 1).is_multiple_of(every) {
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
                Ok(f) => self.emit(now, Side::Vehicle, f, out),
                Err(_) => self.counters.drops.tx_encode_failed += 1,
            }
        }
    }

    /// Command the safe state now (outside the cycle), e.g. when a socket failed.
    fn safe_now(&mut self, now: Duration, reason: SafeReason, out: &mut Outbox) {
        if self.safe.is_none() {
            self.counters.safe_entries += 1;
            self.events.push(Event::SafeEntered(reason));
        }
        self.safe = Some(reason);
        self.send_cmd(now, SAFE_CMD, out);
    }

    /// When a live input becomes stale (its last good frame + its timeout + 1 µs) while the core is
    /// not in its safe state: the loop wakes then and calls [`GatewayCore::check_stale`], so the
    /// safe state does not wait for the next cycle.
    pub fn stale_deadline(&self) -> Option<Duration> {
        if self.safe.is_some() {
            return None;
        }
        self.auth.deadline()
    }

    /// Between cycles (and before each one): if an input has gone stale at `now`, command exhaust
    /// and enable off at once (one GW_CSB_CMD, the contract's "at once"); the cycles keep the safe
    /// state until the inputs are live again.
    /// Returns whether it entered the safe state. The loop calls it at
    /// [`GatewayCore::stale_deadline`] and before every [`GatewayCore::cycle`]; the offline replay
    /// calls it before every recorded cycle, so live and replay emit the same frames.
    pub fn check_stale(&mut self, now: Duration, out: &mut Outbox) -> bool {
        match self.stale_deadline() {
            Some(dl) if now >= dl => {
                // Stale at least; an earlier reason (e.g. implausible sensors since the last
                // cycle) is named instead. Either way the deadline is gone once safe.
                let reason = self
                    .auth
                    .verdict(now)
                    .reason
                    .unwrap_or(SafeReason::StaleInput);
                self.safe_now(now, reason, out);
                true
            }
            _ => false,
        }
    }

    /// When the address claim has a delayed frame to send (the Cannot Claim answer to a request,
    /// J1939-81's pseudo-random 0–153 ms): the loop wakes then and calls
    /// [`GatewayCore::poll_claim`].
    pub(crate) fn claim_due(&self) -> Option<Duration> {
        self.claimer.due()
    }

    /// Send the address claim's delayed frame if it is due.
    pub(crate) fn poll_claim(&mut self, now: Duration, out: &mut Outbox) {
        if let Some(f) = self.claimer.poll(now) {
            self.emit(now, Side::Vehicle, f, out);
        }
    }

    /// Shutting down: command exhaust + enable off now, and from now on.
    pub fn safe_frames(&mut self, now: Duration, out: &mut Outbox) {
        self.shutdown = true;
        self.auth.shut_down();
        self.safe_now(now, SafeReason::Shutdown, out);
    }

    /// Every frame leaves through the TX gate, under the authority's permit at `now`. An actuating
    /// frame the gate refuses is replaced by the gate's safe frame.
    fn emit(&mut self, now: Duration, side: Side, f: Frame, out: &mut Outbox) {
        let v = self.auth.verdict(now);
        let permit = Permit {
            allow: if v.load { self.duty_bit } else { 0 }
                | if v.enable { self.enable_bit } else { 0 },
            why: v.why(),
        };
        match self.gate.check(&f, permit) {
            Ok(f) => {
                self.counters.tx_frames += 1;
                out.push((side, f));
            }
            Err(e) => {
                let d = &mut self.counters.drops;
                match e {
                    Rejection::NotAllowed { .. } | Rejection::Config(_) => d.tx_not_allowed += 1,
                    Rejection::WrongLength { .. } => d.tx_wrong_length += 1,
                    Rejection::OutOfLimits { .. } => d.tx_out_of_limits += 1,
                    Rejection::Unsafe { .. } => {
                        d.tx_unsafe += 1;
                        for sf in self.gate.safe_frames() {
                            self.counters.tx_frames += 1;
                            out.push((side, sf));
                        }
                        self.last_cmd = SAFE_CMD;
                    }
                }
            }
        }
    }
}

/// The contract's input timeout: the gateway commands the safe state when no valid GBX_SENSORS
/// arrived for 30 ms. No configuration (at start or by a reload) may exceed it.
pub(crate) const CONTRACT_STALE_INPUT_S: f64 = 0.030;

/// Why a configuration reload is refused (the running configuration stays).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReloadRefused {
    /// A synchronization is running; its settings do not change under it.
    #[error("a synchronization is in progress (phase {phase:?}); reload again when it is done")]
    Synchronizing {
        /// The synchronizer's phase when the reload came.
        phase: SyncPhase,
    },
    /// Settings that differ and only take effect at start-up.
    #[error("changing {} needs a restart", fields.join(", "))]
    NeedsRestart {
        /// The configuration keys that differ.
        fields: Vec<&'static str>,
    },
    /// The new stale-input timeout is longer than the wire contract allows.
    #[error("timing.stale_input_s = {value} s is above the contract's {CONTRACT_STALE_INPUT_S} s (no valid GBX_SENSORS for 30 ms -> exhaust, dog enable off)")]
    AboveContract {
        /// The configured timeout (s).
        value: f64,
    },
}

/// What a configuration reload (SIGHUP) changes.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ReloadPlan {
    pub settings: CoreSettings,
    /// Human-readable list of what changes, for the log line.
    pub changes: Vec<String>,
}

/// Decide whether `new` can replace the running `old` configuration without a restart.
/// Interfaces, DBC files, J1939 identity and pins, recording and the cycle time need a restart;
/// stale timeout, statistics interval, plausibility limits, parameters and look-up tables
/// (re-read on every reload) are applied live.
pub(crate) fn reload_plan(
    old: &GatewayConfig,
    new: &GatewayConfig,
) -> Result<ReloadPlan, ReloadRefused> {
    // (a loaded file is validated; this also holds for a configuration applied directly)
    if new.timing.stale_input_s > CONTRACT_STALE_INPUT_S {
        return Err(ReloadRefused::AboveContract {
            value: new.timing.stale_input_s,
        });
    }
    let mut refuse = Vec::new();
    if old.interfaces != new.interfaces {
        refuse.push("interfaces");
    }
    if old.files.vehicle_dbc != new.files.vehicle_dbc
        || old.files.gearbox_dbc != new.files.gearbox_dbc
    {
        refuse.push("files.vehicle_dbc/gearbox_dbc");
    }
    if old.j1939 != new.j1939 {
        refuse.push("j1939 (address, NAME, source-address pins)");
    }
    if old.record != new.record {
        refuse.push("record");
    }
    if old.timing.cycle_s != new.timing.cycle_s {
        refuse.push("timing.cycle_s");
    }
    if !refuse.is_empty() {
        return Err(ReloadRefused::NeedsRestart { fields: refuse });
    }
    let mut changes = Vec::new();
    if old.timing.stale_input_s != new.timing.stale_input_s {
        changes.push(format!(
            "timing.stale_input_s {} -> {}",
            old.timing.stale_input_s, new.timing.stale_input_s
        ));
    }
    if old.timing.stats_interval_s != new.timing.stats_interval_s {
        changes.push(format!(
            "timing.stats_interval_s {} -> {}",
            old.timing.stats_interval_s, new.timing.stats_interval_s
        ));
    }
    if old.plausibility != new.plausibility {
        changes.push("plausibility".to_string());
    }
    if old.controller != new.controller {
        changes.push(format!(
            "controller {} ({:?} rig) -> {} ({:?} rig)",
            old.controller.algorithm,
            old.controller.rig,
            new.controller.algorithm,
            new.controller.rig
        ));
    }
    if old.files.gearbox_params != new.files.gearbox_params
        || old.files.lookup_table != new.files.lookup_table
    {
        changes.push("files.gearbox_params/lookup_table".to_string());
    }
    // Parameter and table files are re-read on every reload: their contents may have changed.
    changes.push("controller rebuilt from the parameter and look-up table files".to_string());
    Ok(ReloadPlan {
        settings: CoreSettings::from_config(new),
        changes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::config::{DaemonConfig, GatewayConfig};
    use crate::daemon::gateway::safety::RECOVER_FRAMES;
    use crate::testkit::{actuating_cmd, tc1, AlwaysLoad};
    use dogsync_can::health::Cause;

    fn core() -> GatewayCore {
        let s = CoreSettings::from_config(&GatewayConfig::reference());
        GatewayCore::new(s, Wire::contract(), Box::new(AlwaysLoad::AMBIENT)).unwrap()
    }

    fn ms(x: u64) -> Duration {
        Duration::from_millis(x)
    }

    #[test]
    fn the_vehicle_filters_pass_exactly_what_the_core_reads_there() {
        for forward_tc1 in [true, false] {
            let mut s = CoreSettings::from_config(&GatewayConfig::reference());
            s.forward_tc1 = forward_tc1;
            let g = GatewayCore::new(s, Wire::contract(), Box::new(AlwaysLoad::AMBIENT)).unwrap();
            let filters = g.vehicle_rx_filters();
            assert!(!filters.is_empty());
            let wire = Wire::contract();
            // PGNs of the contract, J1939 management, and others (ET1, AMB, EBC1, DM1), each
            // with random priority, data page bit, PS (destination or group extension) and SA
            let pf_ps: [(u32, Option<u32>); 12] = [
                (0xF0, Some(0x04)),
                (0xFE, Some(0xF1)),
                (0x01, None),
                (0xEE, None),
                (0xEA, None),
                (0xF0, Some(0x02)),
                (0xF0, Some(0x05)),
                (0xFF, Some(0x10)),
                (0xFF, Some(0x11)),
                (0xFE, Some(0xEE)),
                (0xFE, Some(0xF5)),
                (0xFE, Some(0xCA)),
            ];
            let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
            let mut next = || {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                x
            };
            for _ in 0..20_000 {
                let r = next();
                let (pf, ps) = pf_ps[(r % 12) as usize];
                let ps = ps.unwrap_or(((r >> 8) & 0xFF) as u32);
                let dp = ((r >> 16) & 1) as u32;
                let prio = ((r >> 20) & 7) as u32;
                let id =
                    (prio << 26) | (dp << 24) | (pf << 16) | (ps << 8) | ((r >> 32) & 0xFF) as u32;
                let f = Frame::new_extended(id, &[0; 8]).unwrap();
                let pgn = Id::from_raw(id).pgn();
                let read = pgn == PGN_ADDRESS_CLAIMED
                    || pgn == PGN_REQUEST
                    || matches!(wire.kind(&f), Some(Kind::Eec1 | Kind::Ccvs1))
                    || (forward_tc1 && wire.kind(&f) == Some(Kind::Tc1));
                let passes = filters.iter().any(|x| x.passes(id));
                assert_eq!(passes, read, "{id:08X} (forward_tc1 {forward_tc1})");
            }
        }
        // one bus for both sides: no filter
        let mut s = CoreSettings::from_config(&GatewayConfig::reference());
        s.same_bus = true;
        let g = GatewayCore::new(s, Wire::contract(), Box::new(AlwaysLoad::AMBIENT)).unwrap();
        assert!(g.vehicle_rx_filters().is_empty());
    }

    fn sensors(w: &mut Wire, rpm: f64) -> Frame {
        w.encode_sensors(
            0x80,
            &GbxSensors {
                input_rpm: Some(rpm),
                output_rpm: Some(100.0),
                chamber_kpa: None,
                clutch_pct: Some(100.0),
            },
        )
        .unwrap()
    }

    /// Waiting for dog enable (phase 4): the phase that permits load and dog enable.
    fn status(w: &mut Wire) -> Frame {
        w.encode_status(
            0x80,
            &GbxStatus {
                requested_gear: Some(1),
                current_gear: Some(0),
                shift_phase: Some(4),
                ..Default::default()
            },
        )
        .unwrap()
    }

    /// Feed RECOVER_FRAMES good cycles from `t0` (ms): the inputs are live afterwards. Returns the
    /// time of the last one.
    fn warm(g: &mut GatewayCore, io: &mut Wire, t0: u64, rpm: f64) -> u64 {
        let mut t = t0;
        for k in 0..RECOVER_FRAMES as u64 {
            t = t0 + 10 * k;
            let c = step(g, io, t, rpm);
            assert_eq!(
                c.is_safe(),
                k + 1 < RECOVER_FRAMES as u64,
                "warm-up cycle {k}: {c:?}"
            );
        }
        t
    }

    fn cmd_of(out: &Outbox) -> CsbCmd {
        let dec = Wire::contract();
        let cmds: Vec<CsbCmd> = out
            .iter()
            .filter_map(|(side, f)| match (side, dec.decode(f)) {
                (Side::Gearbox, Ok(Some(Msg::Cmd(c)))) => Some(c),
                _ => None,
            })
            .collect();
        assert_eq!(cmds.len(), 1, "one GW_CSB_CMD per cycle: {out:?}");
        cmds[0]
    }

    /// Feed sensors + status at `t` and run a cycle at `t + 5 ms`; returns the command.
    fn step(g: &mut GatewayCore, io: &mut Wire, t: u64, rpm: f64) -> CsbCmd {
        let mut out = Outbox::new();
        g.on_frame(ms(t), Side::Gearbox, &sensors(io, rpm), &mut out);
        g.on_frame(ms(t), Side::Gearbox, &status(io), &mut out);
        out.clear();
        g.cycle(ms(t + 5), &mut out);
        cmd_of(&out)
    }

    #[test]
    fn address_claim_first_then_etc1_every_cycle_and_etc2_every_100_ms() {
        let mut g = core();
        let mut out = Outbox::new();
        g.start(Duration::ZERO, &mut out);
        assert_eq!(out.len(), 1);
        let (side, ac) = out[0];
        assert_eq!(side, Side::Vehicle);
        assert_eq!(ac.id(), 0x18EEFF03);
        assert_eq!(
            u64::from_le_bytes(ac.data().try_into().unwrap()),
            0x8000_0300_0050_0003
        );
        let mut io = Wire::contract();
        let dec = Wire::contract();
        let (mut etc1, mut etc2) = (0, 0);
        for k in 0..30u64 {
            let mut out = Outbox::new();
            g.on_frame(
                ms(10 * k),
                Side::Gearbox,
                &sensors(&mut io, 1200.0),
                &mut out,
            );
            g.on_frame(ms(10 * k), Side::Gearbox, &status(&mut io), &mut out);
            out.clear();
            g.cycle(ms(10 * k + 5), &mut out);
            for (side, f) in &out {
                match dec.decode(f).unwrap() {
                    Some(Msg::Etc1(e)) => {
                        assert_eq!(*side, Side::Vehicle);
                        assert_eq!(f.id(), 0x0CF00203);
                        etc1 += 1;
                        // speeds once the inputs are live (3 good frames)
                        if k + 1 >= RECOVER_FRAMES as u64 {
                            assert_eq!(e.input_rpm, Some(1200.0));
                            assert_eq!(e.output_rpm, Some(100.0));
                            assert_eq!(e.shift_in_process, Some(1), "phase 4 is shifting");
                        }
                    }
                    Some(Msg::Etc2(e)) => {
                        assert_eq!(f.id(), 0x18F00503);
                        assert_eq!(e.selected_gear, Some(1));
                        assert_eq!(e.current_gear, Some(0));
                        assert_eq!(e.actual_ratio, None, "no ratio while shifting");
                        etc2 += 1;
                    }
                    _ => {}
                }
            }
        }
        assert_eq!(etc1, 30);
        assert_eq!(etc2, 3);
        assert_eq!(
            g.drain_events().collect::<Vec<_>>()[0],
            Event::AddressClaimed(0x03)
        );
    }

    #[test]
    fn address_claim_contention_is_answered_and_a_lost_address_is_reported() {
        let mut g = core();
        let mut out = Outbox::new();
        g.start(Duration::ZERO, &mut out);
        out.clear();
        g.cycle(ms(1), &mut out);
        assert_eq!(g.drain_events().next(), Some(Event::AddressClaimed(0x03)));
        // A higher (lower-priority) NAME claims 0x03: we defend it with our own claim.
        let weaker = Frame::new_extended(0x18EEFF03, &u64::MAX.to_le_bytes()).unwrap();
        out.clear();
        g.on_frame(ms(5), Side::Vehicle, &weaker, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].1.id(), 0x18EEFF03);
        assert_eq!(g.address(), Some(0x03));
        // A lower (higher-priority) NAME claims 0x03: we move (arbitrary address capable) to 0x81,
        // the first alternative that is not the gearbox I/O unit's 0x80.
        let stronger = Frame::new_extended(0x18EEFF03, &1u64.to_le_bytes()).unwrap();
        out.clear();
        g.on_frame(ms(10), Side::Vehicle, &stronger, &mut out);
        assert_eq!(g.address(), Some(0x81));
        assert_eq!(
            g.drain_events().next(),
            Some(Event::AddressLost(Some(0x81)))
        );
        // The gate follows the claim: the new claim goes out from SA 0x81.
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!((out[0].0, out[0].1.id()), (Side::Vehicle, 0x18EEFF81));
        assert_eq!(out[0].1.data(), &g.s.name.to_le_bytes());
        assert_eq!(g.counters().drops.tx_not_allowed, 0);
        assert_eq!(g.counters().j1939_management, 2);
        // After the 250 ms contention window the new address is held: ETC1 (and ETC2) come from
        // 0x81, GW_CSB_CMD on the private gearbox bus keeps the configured 0x03.
        out.clear();
        g.cycle(ms(300), &mut out);
        assert_eq!(g.drain_events().next(), Some(Event::AddressClaimed(0x81)));
        let etc1: Vec<u32> = out
            .iter()
            .filter(|(s, _)| *s == Side::Vehicle)
            .map(|(_, f)| f.id())
            .collect();
        assert!(etc1.contains(&0x0CF00281), "{etc1:X?}");
        assert!(etc1.iter().all(|id| id & 0xFF == 0x81), "{etc1:X?}");
        assert_eq!(cmd_of(&out), SAFE_CMD, "no sensors yet: safe");
        let cmd_id = out
            .iter()
            .find(|(s, _)| *s == Side::Gearbox)
            .unwrap()
            .1
            .id();
        assert_eq!(cmd_id & 0xFF, 0x03);
        assert_eq!(g.counters().drops.tx_not_allowed, 0);
    }

    #[test]
    fn with_no_address_left_the_gateway_says_cannot_claim_and_goes_quiet_on_the_vehicle_bus() {
        let mut g = core();
        let mut out = Outbox::new();
        g.start(Duration::ZERO, &mut out);
        g.cycle(ms(1), &mut out);
        // Stronger ECUs (one NAME each) take every address the gateway moves to: 0x03, then 0x81,
        // 0x82, … 247 (0x80 is the I/O unit's, never tried).
        let mut t = 10;
        let mut moves = 0u64;
        while let Some(a) = g.address() {
            let name = (1 + moves).to_le_bytes();
            let stronger = Frame::new_extended(0x18EE_FF00 | u32::from(a), &name);
            out.clear();
            g.on_frame(ms(t), Side::Vehicle, &stronger.unwrap(), &mut out);
            t += 1;
            moves += 1;
            assert!(moves <= 200, "the claimer never gave up");
        }
        assert_eq!(moves, 1 + (247 - 129 + 1));
        // the last answer is the cannot-claim frame from the null address, let through
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!((out[0].0, out[0].1.id()), (Side::Vehicle, 0x18EE_FFFE));
        assert_eq!(g.counters().drops.tx_not_allowed, 0);
        // a request for the address claim is answered the same way, after J1939-81's
        // pseudo-random 0–153 ms
        out.clear();
        let req = Frame::new_extended(0x18EA_FF10, &[0x00, 0xEE, 0x00]).unwrap();
        g.on_frame(ms(t), Side::Vehicle, &req, &mut out);
        assert!(out.is_empty(), "not at once: {out:?}");
        let due = g.claim_due().expect("answer scheduled");
        assert!(due >= ms(t) && due <= ms(t + 153), "{due:?}");
        g.poll_claim(due, &mut out);
        assert_eq!(
            out.iter().map(|(_, f)| f.id()).collect::<Vec<_>>(),
            [0x18EE_FFFE]
        );
        assert_eq!(g.claim_due(), None);
        // no ETC1/ETC2 any more; the gearbox bus goes on
        out.clear();
        g.cycle(ms(t + 300), &mut out);
        assert!(out.iter().all(|(s, _)| *s == Side::Gearbox), "{out:?}");
        cmd_of(&out);
    }

    #[test]
    fn stale_sensors_force_exhaust_within_40_ms_and_recover() {
        let mut g = core();
        let mut io = Wire::contract();
        let mut out = Outbox::new();
        g.start(Duration::ZERO, &mut out);
        warm(&mut g, &mut io, 0, 600.0);
        for k in RECOVER_FRAMES as u64..30 {
            let c = step(&mut g, &mut io, 10 * k, 600.0);
            assert_eq!(c.duty_pct, 100.0, "cycle {k}");
            assert_eq!(c.dog_enable, 1);
            assert_eq!(g.safe_reason(), None);
        }
        let last_sensor = ms(290);
        // Sensors stop: the first safe command comes no later than 40 ms after the last valid frame.
        let mut first_safe = None;
        for k in 30..40u64 {
            out.clear();
            let t = ms(10 * k + 5);
            g.cycle(t, &mut out);
            if cmd_of(&out).is_safe() && first_safe.is_none() {
                first_safe = Some(t);
            }
        }
        // 305: 15 ms, 315: 25 ms, 325: 35 ms > 30 ms → safe.
        assert_eq!(first_safe.unwrap() - last_sensor, ms(35));
        assert_eq!(g.safe_reason(), Some(SafeReason::StaleInput));
        // Sensors return (the sender paused: its next counters). After the silence the first
        // frame of each message only starts the replay window's resynchronisation, the second is
        // accepted, and three good frames in a row make the inputs live: loading again 30 ms later.
        for t in [400, 410, 420] {
            assert!(step(&mut g, &mut io, t, 600.0).is_safe(), "{t} ms");
        }
        assert_eq!(g.safe_reason(), Some(SafeReason::Recovering));
        let c = step(&mut g, &mut io, 430, 600.0);
        assert_eq!(c.duty_pct, 100.0);
        assert_eq!(
            g.counters().drops.rx_counter_window,
            2,
            "GBX_SENSORS and GBX_STATUS"
        );
        assert_eq!(g.counters().safe_entries, 1);
        let ev: Vec<Event> = g.drain_events().collect();
        assert!(
            ev.contains(&Event::SafeEntered(SafeReason::StaleInput)),
            "{ev:?}"
        );
        assert_eq!(ev.last(), Some(&Event::SafeLeft));
    }

    #[test]
    fn the_stale_deadline_commands_exhaust_between_cycles_exactly_once() {
        let mut g = core();
        let mut io = Wire::contract();
        let mut out = Outbox::new();
        g.start(Duration::ZERO, &mut out);
        let last = warm(&mut g, &mut io, 0, 600.0);
        assert_eq!(step(&mut g, &mut io, last + 10, 600.0).duty_pct, 100.0);
        // The last valid sensors at 30 ms: stale from 60.001 ms on.
        let dl = g.stale_deadline().unwrap();
        assert_eq!(dl, ms(60) + Duration::from_micros(1));
        out.clear();
        assert!(!g.check_stale(ms(60), &mut out), "30 ms old is not stale");
        assert!(out.is_empty());
        assert!(g.check_stale(dl, &mut out));
        let c = cmd_of(&out);
        assert!(c.is_safe(), "{c:?}");
        assert_eq!(g.safe_reason(), Some(SafeReason::StaleInput));
        assert_eq!(g.stale_deadline(), None, "no deadline while safe");
        out.clear();
        assert!(!g.check_stale(dl + ms(1), &mut out), "entered once");
        assert!(out.is_empty());
        // The next cycle keeps the safe state without a second entry.
        g.cycle(ms(65), &mut out);
        assert!(cmd_of(&out).is_safe());
        assert_eq!(g.counters().safe_entries, 1);
        // Valid sensors return (after the silence: one frame to resynchronise, three good ones):
        // the deadline runs again from them.
        assert!(step(&mut g, &mut io, 70, 600.0).is_safe());
        assert_eq!(g.stale_deadline(), None, "still safe");
        let last = warm(&mut g, &mut io, 80, 600.0);
        assert_eq!(
            g.stale_deadline(),
            Some(ms(last + 30) + Duration::from_micros(1))
        );
    }

    #[test]
    fn the_stale_deadline_is_consumed_when_another_fault_came_first() {
        // Implausible sensors after the last valid ones, no cycle before the deadline: the check
        // at the deadline enters the safe state (naming the fault) and no deadline is left, so a
        // loop waking at the deadline cannot spin.
        let mut g = core();
        let mut io = Wire::contract();
        let mut out = Outbox::new();
        g.start(Duration::ZERO, &mut out);
        let last = warm(&mut g, &mut io, 0, 600.0);
        out.clear();
        g.on_frame(
            ms(last + 8),
            Side::Gearbox,
            &sensors(&mut io, 4500.0),
            &mut out,
        );
        let dl = g.stale_deadline().unwrap();
        assert_eq!(dl, ms(last + 30) + Duration::from_micros(1));
        out.clear();
        assert!(g.check_stale(dl, &mut out));
        assert!(cmd_of(&out).is_safe());
        assert_eq!(g.safe_reason(), Some(SafeReason::Implausible));
        assert_eq!(g.stale_deadline(), None);
    }

    #[test]
    fn implausible_speeds_are_safe_at_once_counted_and_recover() {
        let mut g = core();
        let mut io = Wire::contract();
        warm(&mut g, &mut io, 0, 600.0);
        // Above the 4000 rpm limit (and a jump).
        assert!(step(&mut g, &mut io, 30, 4500.0).is_safe());
        assert_eq!(g.safe_reason(), Some(SafeReason::Implausible));
        // 1200: 600 rpm from the last accepted 600 rpm (the rejected 4500 is no reference): a jump.
        assert!(step(&mut g, &mut io, 40, 1200.0).is_safe());
        // Held at 1200: still a jump from 600, however long (no one-frame debounce).
        for t in [50, 60, 70, 80] {
            assert!(step(&mut g, &mut io, t, 1200.0).is_safe(), "{t} ms");
        }
        // Back near 600: plausible again; live after three good frames in a row.
        assert!(step(&mut g, &mut io, 90, 700.0).is_safe());
        assert!(step(&mut g, &mut io, 100, 750.0).is_safe());
        assert_eq!(step(&mut g, &mut io, 110, 800.0).duty_pct, 100.0);
        let d = g.counters().drops;
        assert_eq!(d.rx_speed_too_high, 1);
        assert_eq!(d.rx_speed_step, 5);
        assert_eq!(g.counters().sensors_accepted, 6);
        // A not-available input speed.
        let mut out = Outbox::new();
        let f = io
            .encode_sensors(
                0x80,
                &GbxSensors {
                    input_rpm: None,
                    output_rpm: Some(100.0),
                    ..Default::default()
                },
            )
            .unwrap();
        g.on_frame(ms(120), Side::Gearbox, &f, &mut out);
        g.cycle(ms(125), &mut out);
        assert!(cmd_of(&out).is_safe());
        assert_eq!(g.counters().drops.rx_speed_not_available, 1);
    }

    #[test]
    fn bad_checksum_and_repeated_counter_are_dropped_and_counted() {
        let mut g = core();
        let mut io = Wire::contract();
        let mut out = Outbox::new();
        let f = sensors(&mut io, 600.0);
        g.on_frame(ms(0), Side::Gearbox, &f, &mut out);
        g.on_frame(ms(1), Side::Gearbox, &f, &mut out); // repeated counter
        let mut bad = sensors(&mut io, 600.0);
        bad.data_mut()[0] ^= 0x01; // bit flip: checksum no longer matches
        g.on_frame(ms(10), Side::Gearbox, &bad, &mut out);
        let short = Frame::new_extended(0x0CFF1080, &f.data()[..6]).unwrap();
        g.on_frame(ms(11), Side::Gearbox, &short, &mut out);
        let unknown = Frame::new_extended(0x0CFF3080, &[0; 8]).unwrap();
        g.on_frame(ms(12), Side::Gearbox, &unknown, &mut out);
        // GBX_SENSORS on the vehicle bus is not an input (and never reaches the replay window).
        g.on_frame(ms(20), Side::Vehicle, &sensors(&mut io, 600.0), &mut out);
        let d = g.counters().drops;
        assert_eq!(d.rx_repeated_counter, 1);
        assert_eq!(d.rx_bad_checksum, 1);
        assert_eq!(d.rx_wrong_length, 1);
        assert_eq!(d.rx_unknown, 1);
        assert_eq!(d.rx_wrong_bus, 1);
        assert_eq!(g.counters().sensors_accepted, 1);
        assert_eq!(g.counters().rx_frames, 6);
        // nothing accepted after the first frame: nothing inferred missing
        assert_eq!(g.counters().rx_missed_frames, 0);
        assert!(out.is_empty());
        // Only the first frame counts as input (one good frame: recovering), stale 31 ms after it.
        g.cycle(ms(30), &mut out);
        assert_eq!(
            g.safe_reason(),
            Some(SafeReason::Recovering),
            "30 ms old is not stale yet"
        );
        out.clear();
        g.cycle(ms(31), &mut out);
        assert_eq!(g.safe_reason(), Some(SafeReason::StaleInput));
    }

    #[test]
    fn frames_lost_before_the_gateway_are_counted_as_missed() {
        let mut g = core();
        let mut io = Wire::contract();
        let mut out = Outbox::new();
        let mut t = 0;
        // counters 0, 1, (2 lost), 3, 4, (5, 6 lost), 7: three frames never arrived
        for k in 0..8u64 {
            let f = sensors(&mut io, 600.0);
            if ![2, 5, 6].contains(&k) {
                g.on_frame(ms(t), Side::Gearbox, &f, &mut out);
            }
            t += 10;
        }
        let c = g.counters();
        assert_eq!((c.sensors_accepted, c.rx_missed_frames), (5, 3));
        assert_eq!(
            c.drops.total(),
            0,
            "a lost frame is not a drop: {:?}",
            c.drops
        );
        // four lost (step 5, outside the replay window): resynchronised, not counted as 4
        for k in 8..14u64 {
            let f = sensors(&mut io, 600.0);
            if !(8..12).contains(&k) {
                g.on_frame(ms(t), Side::Gearbox, &f, &mut out);
            }
            t += 10;
        }
        assert_eq!(g.counters().rx_missed_frames, 3);
    }

    #[test]
    fn tc1_is_forwarded_unchanged_only_from_the_console() {
        let mut g = core();
        let mut out = Outbox::new();
        g.start(Duration::ZERO, &mut out);
        out.clear();
        let from_console = tc1(0x05, 2);
        g.on_frame(Duration::ZERO, Side::Vehicle, &from_console, &mut out);
        assert_eq!(out, vec![(Side::Gearbox, from_console)]);
        // From SA 0x06: counted, not forwarded.
        out.clear();
        let other = tc1(0x06, 2);
        g.on_frame(ms(1), Side::Vehicle, &other, &mut out);
        assert!(out.is_empty());
        assert_eq!(g.counters().drops.tc1_foreign_source, 1);
        assert_eq!(g.counters().tc1_forwarded, 1);
    }

    #[test]
    fn failed_socket_is_safe_at_once_and_recovers() {
        let mut g = core();
        let mut io = Wire::contract();
        let last = warm(&mut g, &mut io, 0, 600.0);
        let mut out = Outbox::new();
        g.set_bus_failed(ms(last + 7), Side::Vehicle, true, &mut out);
        assert!(cmd_of(&out).is_safe(), "safe frame at once");
        assert!(step(&mut g, &mut io, last + 10, 600.0).is_safe());
        assert_eq!(g.safe_reason(), Some(SafeReason::BusFailed));
        out.clear();
        g.set_bus_failed(ms(last + 18), Side::Vehicle, false, &mut out);
        assert!(out.is_empty());
        // After recovery the receive counters restart (the I/O unit's counter continues anyway)
        // and the inputs must be live again, as at a start.
        assert_eq!(
            g.safe_reason(),
            Some(SafeReason::BusFailed),
            "until the next cycle"
        );
        warm(&mut g, &mut io, last + 20, 600.0);
    }

    fn err_frame(class: u32, ctrl: u8) -> Frame {
        Frame::new_error(class, &[0, ctrl, 0, 0, 0, 0, 0, 0]).unwrap()
    }

    fn bus_states(g: &mut GatewayCore) -> Vec<(Side, ControllerState, ControllerState, Cause)> {
        g.drain_events()
            .filter_map(|e| match e {
                Event::BusState(s, t) => Some((s, t.from, t.to, t.cause)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn bus_off_holds_the_safe_state_until_the_restart_although_sensors_arrive() {
        use dogsync_can::health::class;
        let mut g = core();
        let mut io = Wire::contract();
        let last = warm(&mut g, &mut io, 0, 600.0);
        let drops = g.counters().drops.total();
        let mut out = Outbox::new();
        g.on_frame(
            ms(last + 7),
            Side::Gearbox,
            &err_frame(class::BUS_OFF, 0),
            &mut out,
        );
        assert!(cmd_of(&out).is_safe(), "safe frame at once");
        assert_eq!(g.safe_reason(), Some(SafeReason::BusOff));
        assert_eq!(g.verdict(ms(last + 7)).reason, Some(SafeReason::BusOff));
        assert_eq!(g.bus_health(Side::Gearbox).state(), ControllerState::BusOff);
        // valid sensors keep arriving (e.g. queued before the bus-off): the safe state holds
        for t in (last + 10..500).step_by(10) {
            assert!(step(&mut g, &mut io, t, 600.0).is_safe(), "{t} ms");
            assert_eq!(g.safe_reason(), Some(SafeReason::BusOff), "{t} ms");
        }
        out.clear();
        g.on_frame(
            ms(503),
            Side::Gearbox,
            &err_frame(class::RESTARTED, 0),
            &mut out,
        );
        assert!(out.is_empty(), "nothing sent for the restart");
        // as after a reopened socket: the inputs must be live again (3 good frames)
        warm(&mut g, &mut io, 510, 600.0);
        assert_eq!(
            bus_states(&mut g),
            vec![
                (
                    Side::Gearbox,
                    ControllerState::ErrorActive,
                    ControllerState::BusOff,
                    Cause::ErrorFrame { counters: None }
                ),
                (
                    Side::Gearbox,
                    ControllerState::BusOff,
                    ControllerState::ErrorActive,
                    Cause::Restarted
                ),
            ]
        );
        let c = g.counters();
        assert_eq!(
            (
                c.can_errors.error_frames,
                c.can_errors.bus_off,
                c.can_errors.restarts
            ),
            (2, 1, 1)
        );
        assert_eq!(
            c.drops.total(),
            drops,
            "error frames are counted, not dropped"
        );
        assert_eq!(c.safe_entries, 1);
    }

    #[test]
    fn frames_that_keep_arriving_a_second_after_a_bus_off_end_it_without_a_restart_report() {
        use dogsync_can::health::{class, BUS_OFF_HOLD};
        let mut g = core();
        let mut io = Wire::contract();
        let last = warm(&mut g, &mut io, 0, 600.0);
        let mut out = Outbox::new();
        let off = last + 7;
        g.on_frame(
            ms(off),
            Side::Vehicle,
            &err_frame(class::BUS_OFF, 0),
            &mut out,
        );
        assert!(cmd_of(&out).is_safe(), "safe frame at once");
        assert_eq!(BUS_OFF_HOLD, ms(1000));
        let mut t = last + 10;
        while t < off + 1000 {
            assert!(step(&mut g, &mut io, t, 600.0).is_safe(), "{t} ms");
            t += 10;
        }
        // the first frame at or after the bus-off + 1 s on that bus ends it
        g.on_frame(ms(off + 1000), Side::Vehicle, &status(&mut io), &mut out);
        warm(&mut g, &mut io, t, 600.0);
        let s = bus_states(&mut g);
        assert_eq!(s.len(), 2, "{s:?}");
        assert_eq!((s[1].0, s[1].3), (Side::Vehicle, Cause::FramesResumed));
    }

    #[test]
    fn error_passive_is_reported_and_counted_but_not_a_safe_state() {
        use dogsync_can::health::{class, ctrl};
        let mut g = core();
        let mut io = Wire::contract();
        let last = warm(&mut g, &mut io, 0, 600.0);
        let mut out = Outbox::new();
        let passive = Frame::new_error(
            class::CONTROLLER | class::COUNTERS,
            &[0, ctrl::TX_PASSIVE, 0, 0, 0, 0, 130, 2],
        )
        .unwrap();
        for k in 0..5 {
            g.on_frame(ms(last + 3 + k), Side::Gearbox, &passive, &mut out);
        }
        g.on_frame(
            ms(last + 8),
            Side::Gearbox,
            &err_frame(class::BUS_ERROR | class::PROTOCOL, 0),
            &mut out,
        );
        assert!(out.is_empty(), "nothing sent for error-passive");
        assert_eq!(step(&mut g, &mut io, last + 10, 600.0).duty_pct, 100.0);
        assert_eq!(g.verdict(ms(last + 15)).reason, None);
        assert_eq!(
            bus_states(&mut g),
            vec![(
                Side::Gearbox,
                ControllerState::ErrorActive,
                ControllerState::ErrorPassive,
                Cause::ErrorFrame {
                    counters: Some((130, 2))
                }
            )]
        );
        let e = g.counters().can_errors;
        assert_eq!(
            (
                e.error_frames,
                e.error_passive,
                e.bus_errors,
                e.protocol_violations
            ),
            (6, 1, 1, 1)
        );
    }

    #[test]
    fn a_reopened_socket_ends_a_bus_off_and_queue_drops_are_counted() {
        use dogsync_can::health::class;
        let mut g = core();
        let mut io = Wire::contract();
        let last = warm(&mut g, &mut io, 0, 600.0);
        let mut out = Outbox::new();
        g.on_frame(
            ms(last + 3),
            Side::Gearbox,
            &err_frame(class::BUS_OFF, 0),
            &mut out,
        );
        g.set_bus_failed(ms(last + 5), Side::Gearbox, true, &mut out);
        assert_eq!(g.verdict(ms(last + 5)).reason, Some(SafeReason::BusFailed));
        g.set_bus_failed(ms(last + 105), Side::Gearbox, false, &mut out);
        warm(&mut g, &mut io, last + 110, 600.0);
        assert_eq!(
            bus_states(&mut g).last().map(|s| s.3),
            Some(Cause::Reopened)
        );
        g.note_queue_overflow(17);
        g.note_queue_overflow(3);
        assert_eq!(g.counters().drops.rx_queue_overflow, 20);
        assert!(g.counters().drops.total() >= 20);
    }

    #[test]
    fn gate_replaces_a_command_that_would_actuate_on_stale_input() {
        // A controller that ignores the withdrawn request and keeps loading: the core's own
        // safe command and the gate's both stop it.
        struct Rogue;
        impl Controller for Rogue {
            fn name(&self) -> &'static str {
                "rogue"
            }
            fn step(&mut self, _: Duration, _: &SyncInputs) -> SyncOutputs {
                SyncOutputs {
                    duty: 1.0,
                    dog_enable: true,
                    ..Default::default()
                }
            }
        }
        let s = CoreSettings::from_config(&GatewayConfig::reference());
        let mut g = GatewayCore::new(s, Wire::contract(), Box::new(Rogue)).unwrap();
        let mut out = Outbox::new();
        g.cycle(ms(0), &mut out);
        assert!(cmd_of(&out).is_safe(), "no input yet");
        // The gate refuses an actuating GW_CSB_CMD while its inputs are stale and sends its safe frame.
        let mut w = Wire::contract();
        let loading = actuating_cmd(&mut w, 0x03, 2);
        out.clear();
        g.emit(ms(1), Side::Gearbox, loading, &mut out);
        assert!(cmd_of(&out).is_safe());
        assert_eq!(g.counters().drops.tx_unsafe, 1);
        // Frames not on the allowlist never leave.
        out.clear();
        let eec1 = Frame::new_extended(0x0CF00400, &[0; 8]).unwrap();
        g.emit(ms(2), Side::Vehicle, eec1, &mut out);
        assert!(out.is_empty());
        assert_eq!(g.counters().drops.tx_not_allowed, 1);
    }

    #[test]
    fn shutdown_sends_the_safe_command_and_stays_safe() {
        let mut g = core();
        let mut io = Wire::contract();
        let last = warm(&mut g, &mut io, 0, 600.0);
        let mut out = Outbox::new();
        g.safe_frames(ms(last + 8), &mut out);
        let c = cmd_of(&out);
        assert_eq!(c, SAFE_CMD);
        assert!(step(&mut g, &mut io, last + 10, 600.0).is_safe());
        assert_eq!(g.safe_reason(), Some(SafeReason::Shutdown));
    }

    #[test]
    fn counters_of_sent_commands_are_one_sequence() {
        let mut g = core();
        let mut io = Wire::contract();
        let mut rx = Wire::contract();
        let mut out = Outbox::new();
        for k in 0..40u64 {
            out.clear();
            if k % 9 != 8 {
                g.on_frame(
                    ms(10 * k),
                    Side::Gearbox,
                    &sensors(&mut io, 600.0),
                    &mut out,
                );
            }
            g.cycle(ms(10 * k + 5), &mut out);
            for (side, f) in &out {
                if *side == Side::Gearbox {
                    rx.receive(f).expect("counter and checksum valid");
                }
            }
        }
    }

    #[test]
    fn reload_plan_refuses_what_needs_a_restart() {
        let a = GatewayConfig::reference();
        let mut b = a.clone();
        b.interfaces.gearbox = "can9".into();
        assert_eq!(
            reload_plan(&a, &b).unwrap_err().to_string(),
            "changing interfaces needs a restart"
        );
        let mut b = a.clone();
        b.timing.cycle_s = 0.005;
        b.record.rotate_bytes += 1;
        assert_eq!(
            reload_plan(&a, &b),
            Err(ReloadRefused::NeedsRestart {
                fields: vec!["record", "timing.cycle_s"]
            })
        );
        // the synchronizer may change on a reload (it is rebuilt anyway), and the change is named
        let mut d = a.clone();
        d.controller.algorithm = "window".into();
        let changes = reload_plan(&a, &d).unwrap().changes;
        assert!(
            changes
                .iter()
                .any(|c| c == "controller thesis (Vehicle rig) -> window (Vehicle rig)"),
            "{changes:?}"
        );
        let mut c = a.clone();
        c.timing.stale_input_s = 0.025;
        let plan = reload_plan(&a, &c).unwrap();
        assert_eq!(plan.settings.stale_input, ms(25));
        assert!(
            plan.changes[0].contains("stale_input_s"),
            "{:?}",
            plan.changes
        );
        // Applied to a core: the new stale timeout is in force.
        let mut g = core();
        g.reconfigure(plan.settings, None).unwrap();
        let mut io = Wire::contract();
        let last = warm(&mut g, &mut io, 0, 600.0);
        let mut out = Outbox::new();
        g.cycle(ms(last + 25), &mut out);
        assert!(!cmd_of(&out).is_safe());
        out.clear();
        g.cycle(ms(last + 26), &mut out);
        assert!(cmd_of(&out).is_safe(), "26 ms > 25 ms");
        // Above the contract's 30 ms: refused, whatever else changes.
        let mut e = a.clone();
        e.timing.stale_input_s = 1.0;
        let why = reload_plan(&a, &e).unwrap_err();
        assert_eq!(why, ReloadRefused::AboveContract { value: 1.0 });
        let why = why.to_string();
        assert!(
            why.contains("timing.stale_input_s") && why.contains("0.03"),
            "{why}"
        );
        e.timing.stale_input_s = 0.031;
        assert!(reload_plan(&a, &e).is_err());
    }

    // --- Reliability: replay window and stuck-sensor detector in the core. ---

    fn status_free(w: &mut Wire) -> Frame {
        w.encode_status(
            0x80,
            &GbxStatus {
                requested_gear: Some(1),
                current_gear: Some(0),
                shift_phase: Some(3),
                split_shifting: Some(false),
                range_shifting: Some(false),
                ..Default::default()
            },
        )
        .unwrap()
    }

    fn step_free(g: &mut GatewayCore, io: &mut Wire, t: u64, rpm: f64) -> CsbCmd {
        let mut out = Outbox::new();
        g.on_frame(ms(t), Side::Gearbox, &sensors(io, rpm), &mut out);
        g.on_frame(ms(t), Side::Gearbox, &status_free(io), &mut out);
        out.clear();
        g.cycle(ms(t + 5), &mut out);
        cmd_of(&out)
    }

    fn with_detector() -> GatewayCore {
        let p = dogsync_physics::params::Params::thesis();
        let d = StuckSensorDetector::new(&p, dogsync_sync::stuck::StuckConfig::default()).unwrap();
        core().with_stuck_detector(d)
    }

    #[test]
    fn a_stuck_input_speed_on_the_free_shaft_is_the_safe_state_and_counted() {
        let p = dogsync_physics::params::Params::thesis();
        let d = StuckSensorDetector::new(&p, dogsync_sync::stuck::StuckConfig::default()).unwrap();
        // The loss torque alone (AlwaysLoad reports ambient pressure) must change the speed by
        // 4 rpm; 10 ms cycles.
        let need_s = (4.0 / d.min_decel_rpm_s(p.pneumatics.p_amb_pa)).max(0.05);
        let mut g = with_detector();
        let mut io = Wire::contract();
        // A decelerating shaft: never judged stuck (loading once the inputs are live).
        for k in 0..50u64 {
            let c = step_free(&mut g, &mut io, 10 * k, 1500.0 - 2.0 * k as f64);
            assert_eq!(c.is_safe(), k + 1 < RECOVER_FRAMES as u64, "cycle {k}");
        }
        // Frozen at 1400 rpm from t = 0.5 s.
        let mut first_safe = None;
        for k in 50..200u64 {
            let c = step_free(&mut g, &mut io, 10 * k, 1400.0);
            if c.is_safe() && first_safe.is_none() {
                first_safe = Some(k);
                assert_eq!(g.safe_reason(), Some(SafeReason::SensorStuck));
            }
        }
        let k = first_safe.expect("the stuck sensor gives the safe state") as f64;
        let t = (k - 50.0) * 0.01;
        assert!(
            t >= need_s - 1e-9 && t <= need_s + 0.02,
            "after {t} s, bound {need_s} s"
        );
        assert_eq!(g.counters().stuck_detections, 1);
        // The value moves again: the load resumes.
        assert!(!step_free(&mut g, &mut io, 2000, 1300.0).is_safe());
        assert_eq!(g.safe_reason(), None);
    }

    #[test]
    fn replayed_sensor_frames_are_rejected_and_counted_by_the_replay_window() {
        let mut g = core();
        let mut io = Wire::contract();
        let mut out = Outbox::new();
        let mut sent = Vec::new();
        for k in 0..20u64 {
            let f = sensors(&mut io, 1000.0 + k as f64);
            g.on_frame(ms(10 * k), Side::Gearbox, &f, &mut out);
            g.on_frame(ms(10 * k), Side::Gearbox, &status(&mut io), &mut out);
            sent.push(f);
            // The frame of 5 cycles ago again, 3 ms later: rejected, counted.
            if k >= 5 {
                g.on_frame(
                    ms(10 * k + 3),
                    Side::Gearbox,
                    &sent[k as usize - 5],
                    &mut out,
                );
            }
            out.clear();
            g.cycle(ms(10 * k + 5), &mut out);
            assert_eq!(
                cmd_of(&out).is_safe(),
                k + 1 < RECOVER_FRAMES as u64,
                "cycle {k}"
            );
        }
        let c = g.counters();
        assert_eq!(c.drops.rx_counter_window, 15);
        assert_eq!(c.sensors_accepted, 20);
        // The input is the newest real frame, not a replay.
        let mut out = Outbox::new();
        g.cycle(ms(196), &mut out);
        let e = out
            .iter()
            .find_map(|(_, f)| match Wire::contract().decode(f) {
                Ok(Some(Msg::Etc1(e))) => Some(e),
                _ => None,
            });
        if let Some(e) = e {
            assert_eq!(e.input_rpm, Some(1019.0));
        }
    }

    // --- The safe-state authority in the core: every required input, interlocks, foreign sender. ---

    fn status_with(w: &mut Wire, phase: Option<u8>) -> Frame {
        match phase {
            Some(p) => w
                .encode_status(
                    0x80,
                    &GbxStatus {
                        requested_gear: Some(1),
                        current_gear: Some(0),
                        shift_phase: Some(p),
                        ..Default::default()
                    },
                )
                .unwrap(),
            // ShiftPhase n/a (15) is outside the DBC's value range: the codec fills a signal
            // not given with its "not available" pattern
            None => w
                .codec
                .encode(
                    "GBX_STATUS",
                    &[("RequestedGear", 1.0), ("CurrentGear", 0.0)],
                )
                .unwrap(),
        }
    }

    /// Sensors and a status with `phase` at `t`, a cycle at `t + 5`.
    fn step_phase(g: &mut GatewayCore, io: &mut Wire, t: u64, phase: Option<u8>) -> CsbCmd {
        let mut out = Outbox::new();
        g.on_frame(ms(t), Side::Gearbox, &sensors(io, 600.0), &mut out);
        g.on_frame(ms(t), Side::Gearbox, &status_with(io, phase), &mut out);
        out.clear();
        g.cycle(ms(t + 5), &mut out);
        cmd_of(&out)
    }

    #[test]
    fn a_lost_gbx_status_is_the_safe_state_after_its_own_timeout() {
        let mut g = core();
        let mut io = Wire::contract();
        let last = warm(&mut g, &mut io, 0, 600.0);
        // sensors go on, GBX_STATUS stops: 30 ms after the last one the safe state
        let mut out = Outbox::new();
        for t in (last + 10..last + 100).step_by(10) {
            out.clear();
            g.on_frame(ms(t), Side::Gearbox, &sensors(&mut io, 600.0), &mut out);
            g.cycle(ms(t + 5), &mut out);
            let stale = t + 5 > last + 30;
            assert_eq!(cmd_of(&out).is_safe(), stale, "{t} ms");
        }
        assert_eq!(g.safe_reason(), Some(SafeReason::StaleStatus));
        assert_eq!(
            g.stale_deadline(),
            None,
            "safe: no deadline until the inputs are live"
        );
    }

    #[test]
    fn an_invalid_gbx_status_is_safe_at_the_next_cycle_and_three_valid_ones_recover() {
        for bad in [None, Some(9), Some(14)] {
            let mut g = core();
            let mut io = Wire::contract();
            let last = warm(&mut g, &mut io, 0, 600.0);
            let c = step_phase(&mut g, &mut io, last + 10, bad);
            assert!(c.is_safe(), "{bad:?}");
            assert_eq!(g.safe_reason(), Some(SafeReason::InvalidStatus));
            assert_eq!(g.counters().drops.rx_status_invalid, 1);
            assert!(step_phase(&mut g, &mut io, last + 20, Some(4)).is_safe());
            assert!(step_phase(&mut g, &mut io, last + 30, Some(4)).is_safe());
            let c = step_phase(&mut g, &mut io, last + 40, Some(4));
            assert_eq!((c.duty_pct, c.dog_enable), (100.0, 1), "{bad:?}");
        }
        // n/a gears are invalid too
        let mut g = core();
        let mut io = Wire::contract();
        let last = warm(&mut g, &mut io, 0, 600.0);
        let mut out = Outbox::new();
        let f = io
            .encode_status(
                0x80,
                &GbxStatus {
                    requested_gear: None,
                    current_gear: Some(0),
                    shift_phase: Some(4),
                    ..Default::default()
                },
            )
            .unwrap();
        g.on_frame(ms(last + 10), Side::Gearbox, &f, &mut out);
        g.cycle(ms(last + 15), &mut out);
        assert_eq!(g.safe_reason(), Some(SafeReason::InvalidStatus));
    }

    #[test]
    fn dog_enable_only_in_phases_4_and_5_and_load_only_in_3_to_5() {
        let mut g = core();
        let mut io = Wire::contract();
        let mut t = warm(&mut g, &mut io, 0, 600.0);
        // AlwaysLoad asks for load and enable in every cycle with a requested gear
        let mut seen = Vec::new();
        for phase in 0..=8u8 {
            t += 10;
            let c = step_phase(&mut g, &mut io, t, Some(phase));
            seen.push((phase, c.duty_pct > 0.0, c.dog_enable == 1));
        }
        let want: Vec<(u8, bool, bool)> = (0..=8)
            .map(|p| (p, (3..=5).contains(&p), (4..=5).contains(&p)))
            .collect();
        assert_eq!(seen, want);
        let c = g.counters();
        assert_eq!(g.safe_reason(), None, "interlocked, not the safe state");
        assert_eq!((c.load_interlocked, c.enable_interlocked), (6, 7));
        // the gate refuses an enable the phase does not permit, whatever the controller says
        let mut w = Wire::contract();
        let enable = w
            .encode_cmd(
                0x03,
                &CsbCmd {
                    duty_pct: 0.0,
                    dog_enable: 1,
                    sync_mode: 1,
                    sync_phase: 4,
                },
            )
            .unwrap();
        let mut out = Outbox::new();
        t += 10;
        g.on_frame(ms(t), Side::Gearbox, &sensors(&mut io, 600.0), &mut out);
        g.on_frame(
            ms(t),
            Side::Gearbox,
            &status_with(&mut io, Some(3)),
            &mut out,
        );
        out.clear();
        g.emit(ms(t + 1), Side::Gearbox, enable, &mut out);
        assert!(cmd_of(&out).is_safe());
        assert_eq!(g.counters().drops.tx_unsafe, 1);
    }

    #[test]
    fn gearbox_frames_on_the_vehicle_bus_never_touch_the_gearbox_replay_window() {
        // Every 2 ms a node on the vehicle bus sends GBX_STATUS and GBX_SENSORS with a counter of
        // its own (all n/a, valid checksum): the genuine gearbox frames are all accepted.
        let mut g = core();
        let mut io = Wire::contract();
        let mut spoof = Wire::contract();
        let mut out = Outbox::new();
        let mut spoofed = 0;
        for k in 0..100u64 {
            let t = 10 * k;
            for j in 0..5 {
                let f = if j % 2 == 0 {
                    spoof.codec.encode("GBX_STATUS", &[]).unwrap() // all n/a
                } else {
                    spoof.encode_sensors(0x80, &GbxSensors::default()).unwrap()
                };
                g.on_frame(
                    ms(t) + Duration::from_micros(2000 * j + 1),
                    Side::Vehicle,
                    &f,
                    &mut out,
                );
                spoofed += 1;
            }
            let c = step(&mut g, &mut io, t, 600.0);
            if k >= 2 {
                assert_eq!((c.duty_pct, c.dog_enable), (100.0, 1), "cycle {k}");
            }
        }
        let c = g.counters();
        assert_eq!(c.drops.rx_wrong_bus, spoofed);
        assert_eq!(c.drops.rx_counter_window + c.drops.rx_repeated_counter, 0);
        assert_eq!((c.sensors_accepted, c.status_accepted), (100, 100));
    }

    #[test]
    fn another_sender_of_our_command_turns_actuation_off_until_restart() {
        let mut g = core();
        let mut io = Wire::contract();
        let last = warm(&mut g, &mut io, 0, 600.0);
        let mut other = Wire::contract();
        let foreign = actuating_cmd(&mut other, 0x27, 4);
        let mut out = Outbox::new();
        g.on_frame(ms(last + 3), Side::Gearbox, &foreign, &mut out);
        assert!(cmd_of(&out).is_safe(), "the safe frame at once");
        assert_eq!(g.safe_reason(), Some(SafeReason::ForeignCommand));
        for k in 1..50 {
            assert!(step(&mut g, &mut io, last + 10 * k, 600.0).is_safe());
        }
        assert_eq!(g.safe_reason(), Some(SafeReason::ForeignCommand));
        assert_eq!(g.counters().drops.rx_foreign_command, 1);
        // our own SA too: we never receive our own frames, so it is someone else's
        let own_sa = other.encode_cmd(0x03, &SAFE_CMD).unwrap();
        out.clear();
        g.on_frame(ms(last + 600), Side::Gearbox, &own_sa, &mut out);
        assert_eq!(g.counters().drops.rx_foreign_command, 2);
        // on the vehicle bus it cannot reach the I/O unit: a wrong-bus frame
        g.on_frame(ms(last + 601), Side::Vehicle, &own_sa, &mut out);
        assert_eq!(g.counters().drops.rx_foreign_command, 2);
        assert_eq!(g.counters().drops.rx_wrong_bus, 1);
    }

    #[test]
    fn tc1_only_to_our_claimed_address_at_normalised_priority_and_rate_limited() {
        let mut g = core();
        let mut out = Outbox::new();
        g.start(Duration::ZERO, &mut out);
        let data = [0xFF, 0xFF, 128, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF];
        let tc1 = |id: u32| Frame::new_extended(id, &data).unwrap();
        let fwd = |g: &mut GatewayCore, t: u64, id: u32| {
            let mut out = Outbox::new();
            g.on_frame(ms(t), Side::Vehicle, &tc1(id), &mut out);
            out.iter().map(|(_, f)| f.id()).collect::<Vec<u32>>()
        };
        assert_eq!(fwd(&mut g, 100, 0x0C01_0305), [0x0C01_0305]);
        // to 0x04 and to the global address: not ours
        assert!(fwd(&mut g, 200, 0x0C01_0405).is_empty());
        assert!(fwd(&mut g, 300, 0x0C01_FF05).is_empty());
        // priority 0 (or 7) to us: forwarded at the contract's priority 3
        assert_eq!(fwd(&mut g, 400, 0x0001_0305), [0x0C01_0305]);
        assert_eq!(fwd(&mut g, 500, 0x1C01_0305), [0x0C01_0305]);
        assert_eq!(g.counters().drops.tc1_wrong_destination, 2);
        // a flood, one every ms: 2 in a row, then one per 25 ms
        let mut n = 0;
        for k in 0..100u64 {
            let mut out = Outbox::new();
            let t = ms(10_000) + Duration::from_micros(1000 * k);
            g.on_frame(t, Side::Vehicle, &tc1(0x0C01_0305), &mut out);
            n += out.len();
        }
        assert_eq!(n, 2 + 99 / 25, "{n}");
        assert_eq!(g.counters().drops.tc1_rate_limited, 100 - n as u64);
        // after losing 0x03 to a stronger NAME, TC1 to 0x03 is the new owner's
        let stronger = Frame::new_extended(0x18EEFF03, &1u64.to_le_bytes()).unwrap();
        let mut out = Outbox::new();
        g.on_frame(ms(20_000), Side::Vehicle, &stronger, &mut out);
        assert_eq!(g.address(), Some(0x81));
        assert!(fwd(&mut g, 20_100, 0x0C01_0305).is_empty());
        // to our new address: forwarded as the contract's TC1 to 0x03 on the private bus
        assert_eq!(fwd(&mut g, 20_200, 0x0C01_8105), [0x0C01_0305]);
    }
}

/// The TC1 fast path ([`crate::daemon::gateway::tc1_forward`]) against the core it stands in for.
#[cfg(test)]
mod tc1_fast_path_tests {
    use super::*;
    use crate::daemon::config::{load_with_env, GatewayConfig};
    use crate::daemon::gateway::tc1_forward::Tc1Forwarder;
    use crate::testkit::{tc1, Idle};
    use dogsync_base::rng::Rng;

    fn config() -> GatewayConfig {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/gateway.toml");
        load_with_env(&p, Default::default()).unwrap()
    }

    /// The fast path and the core give every frame the same verdict: for random TC1-PGN frames
    /// (random priority, DA, SA, length, payload; RTR), the forwarder's counters equal the core's
    /// TC1 counts and what it forwards equals the core's forwarded frames.
    #[test]
    fn same_verdicts_and_counts_as_the_core_on_random_frames() {
        let cfg = config();
        let s = CoreSettings::from_config(&cfg);
        let mut core = GatewayCore::new(s.clone(), Wire::contract(), Box::new(Idle)).unwrap();
        let mut out = Outbox::new();
        core.start(Duration::ZERO, &mut out);
        out.clear();
        // the forwarder reads the core's claimed address
        let mut fw = Tc1Forwarder::new(&s, Wire::contract(), core.tc1_destination()).unwrap();
        let mut rng = Rng::new(7);
        let mut pick = |n: u32| (rng.uniform() * n as f64) as u32 % n;
        let mut forwarded = Vec::new();
        let mut core_fwd = Vec::new();
        for k in 0..4000u64 {
            // 0–20 ms apart: some faster than the rate limit
            let now = Duration::from_millis(10 * k + u64::from(pick(11)));
            let prio = pick(8);
            let da = [0x03, 0xFF, pick(256)][pick(3) as usize];
            let sa = [0x05, 0x05, pick(256)][pick(3) as usize];
            let id = (prio << 26) | (0x01 << 16) | (da << 8) | sa;
            let len = [8, 8, pick(9)][pick(3) as usize] as usize;
            let data: Vec<u8> = (0..len).map(|_| pick(256) as u8).collect();
            let f = if pick(20) == 0 {
                Frame::new_remote(id, true, 8).unwrap()
            } else {
                Frame::new_extended(id, &data).unwrap()
            };
            if let Ok(g) = fw.forward(now, &f) {
                forwarded.push(g);
            }
            core.on_frame(now, Side::Vehicle, &f, &mut out);
            core_fwd.extend(out.drain(..).map(|(side, g)| {
                assert_eq!(side, Side::Gearbox);
                g
            }));
        }
        assert_eq!(forwarded, core_fwd);
        let mut sum = Counters::default();
        fw.counters().add_to(&mut sum);
        let c = core.counters();
        assert!(
            c.tc1_forwarded > 200 && c.drops.tc1_foreign_source > 500,
            "{c:?}"
        );
        assert!(
            c.drops.tc1_wrong_destination > 500 && c.drops.tc1_rate_limited > 10,
            "{c:?}"
        );
        assert_eq!(
            sum.drops.tc1_wrong_destination,
            c.drops.tc1_wrong_destination
        );
        assert_eq!(sum.drops.tc1_rate_limited, c.drops.tc1_rate_limited);
        assert!(
            c.drops.rx_wrong_length > 100 && c.drops.rx_not_data > 50,
            "{c:?}"
        );
        // The RTR frames are not the fast path's (the main loop's socket gets them).
        let not_data = c.drops.rx_not_data;
        assert_eq!(sum.drops.rx_not_data, 0);
        assert_eq!(sum.rx_frames, c.rx_frames - not_data);
        assert_eq!(sum.tc1_forwarded, c.tc1_forwarded);
        // (the core also sent its address claim at the start)
        assert_eq!(sum.tx_frames, c.tx_frames - 1);
        assert_eq!(sum.drops.tc1_foreign_source, c.drops.tc1_foreign_source);
        assert_eq!(sum.drops.rx_wrong_length, c.drops.rx_wrong_length);
        assert_eq!(sum.drops.total(), c.drops.total() - not_data);
    }

    #[test]
    fn a_core_without_tc1_forwarding_ignores_the_fast_paths_frames() {
        let mut s = CoreSettings::from_config(&config());
        s.forward_tc1 = false;
        let mut core = GatewayCore::new(s, Wire::contract(), Box::new(Idle)).unwrap();
        let mut out = Outbox::new();
        core.on_frame(Duration::ZERO, Side::Vehicle, &tc1(0x05, 3), &mut out);
        core.on_frame(Duration::ZERO, Side::Vehicle, &tc1(0x21, 3), &mut out);
        assert!(out.is_empty());
        let c = core.counters();
        assert_eq!((c.rx_frames, c.tc1_forwarded, c.drops.total()), (0, 0, 0));
        // On the gearbox bus TC1 is the fast path's forwarded copy: ignored too.
        core.on_frame(Duration::ZERO, Side::Gearbox, &tc1(0x05, 3), &mut out);
        assert_eq!(core.counters().drops.total(), 0);
        // Every other frame is still the core's.
        let etc1 = Frame::new_extended(0x0CF0_0203, &[0xFF; 8]).unwrap();
        core.on_frame(Duration::ZERO, Side::Gearbox, &etc1, &mut out);
        assert_eq!(core.counters().rx_frames, 1);
        assert_eq!(core.counters().drops.rx_wrong_bus, 1);
    }
}
