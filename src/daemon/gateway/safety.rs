//! The gateway's one safe-state authority, sans IO: the receive side decides whether actuation is
//! allowed, the TX gate only reads that decision (as opendbc's `controls_allowed`).
//!
//! It keeps, per required input message ([`Input`]), its liveness — the arrival time of the last
//! frame that passed every check and how many good frames followed each other since the last bad
//! one — with that input's own timeout, and the latched faults (a foreign sender of our command, a
//! failed socket, a CAN controller that is bus-off, shutting down). Its [`Verdict`] at an instant is either a reason for the safe
//! state (exhaust, dog enable off) or the actuation the shift phase permits:
//!
//! - an input is live when its last good frame is at most its timeout old and at least
//!   [`RECOVER_FRAMES`] good frames followed each other since its last fault (start-up included);
//! - DogEnable may be 1 only while a live GBX_STATUS reports ShiftPhase 4 (waiting for dog enable)
//!   or 5 (dog moving); the CSB may be loaded (duty > 0) only in ShiftPhase 3, 4, 5 (main gearbox in
//!   neutral, clutch open).
//!
//! The core commands what the verdict allows and hands the same verdict to the TX gate as a
//! [`dogsync_can::gate::Permit`]; the rule exists once. Time is an argument, never read.

use std::time::Duration;

/// Good frames in a row an input needs after any fault (lost, stale, n/a, implausible, start-up)
/// before it is live again. Three frames span 20 ms at the contract's 10 ms period, as long as the
/// loss timeout's three periods: an input must be continuously good for as long as it takes to
/// declare it lost, so one good frame between bad ones never re-enables actuation, and the speed-step
/// check has compared two consecutive frames. Cost: at most 30 ms more before a shift may actuate
/// again, small against a shift (≥ 0.6 s) and shorter than the I/O unit's 50 ms command timeout.
pub const RECOVER_FRAMES: u32 = 3;

/// ShiftPhase codes in which the CSB may be loaded: 3 in neutral, 4 waiting for dog enable,
/// 5 dog moving (main gearbox in neutral, clutch open).
pub(crate) const LOAD_PHASES: [u8; 3] = [3, 4, 5];
/// ShiftPhase codes in which DogEnable may be 1: 4 waiting for dog enable, 5 dog moving.
pub(crate) const ENABLE_PHASES: [u8; 2] = [4, 5];

/// A required input message of the synchronizer. (Its inputs all come from the gearbox bus: the
/// requested gear is GBX_STATUS's; EEC1 is only logged and TC1 only forwarded.)
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Input {
    /// GBX_SENSORS: shaft speeds, chamber pressure, clutch position.
    Sensors = 0,
    /// GBX_STATUS: requested and current gear, shift phase, split/range.
    Status = 1,
}

/// Every required input.
pub(crate) const INPUTS: [Input; 2] = [Input::Sensors, Input::Status];

impl Input {
    /// The contract's message name.
    pub fn message(self) -> &'static str {
        match self {
            Input::Sensors => "GBX_SENSORS",
            Input::Status => "GBX_STATUS",
        }
    }
}

/// Why one frame of a required input is not a usable input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InputFault {
    /// GBX_SENSORS: a shaft speed is "not available".
    SpeedNotAvailable,
    /// GBX_SENSORS: a shaft speed is above `plausibility.max_shaft_speed_rpm`.
    SpeedTooHigh,
    /// GBX_SENSORS: a shaft speed is more than `plausibility.max_speed_step_rpm` away from the last
    /// accepted frame's.
    SpeedStep,
    /// GBX_STATUS: ShiftPhase, RequestedGear or CurrentGear is "not available".
    StatusNotAvailable,
    /// GBX_STATUS: a ShiftPhase code outside the contract's table (9–14).
    PhaseUndefined,
}

/// Why the gateway commands the safe state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SafeReason {
    /// No valid GBX_SENSORS received yet.
    NoInput,
    /// No valid GBX_SENSORS for `stale_input_s`.
    StaleInput,
    /// The latest GBX_SENSORS failed a plausibility check.
    Implausible,
    /// The input shaft speed is frozen where the physics requires it to change (`sync::stuck`).
    SensorStuck,
    /// No valid GBX_STATUS received yet.
    NoStatus,
    /// No valid GBX_STATUS for its timeout.
    StaleStatus,
    /// The latest GBX_STATUS was not valid (n/a or undefined values).
    InvalidStatus,
    /// An input came back but fewer than [`RECOVER_FRAMES`] good frames followed each other yet.
    Recovering,
    /// Another node sends our GW_CSB_CMD (latched until restart).
    ForeignCommand,
    /// A bus (socket) failed.
    BusFailed,
    /// A CAN controller is bus-off (its SocketCAN error frame), until it restarts or its frames
    /// resume (`dogsync_can::health`).
    BusOff,
    /// Shutting down.
    Shutdown,
}

impl SafeReason {
    pub(crate) fn describe(self) -> &'static str {
        match self {
            SafeReason::NoInput => "no valid GBX_SENSORS received yet",
            SafeReason::StaleInput => {
                "inputs are stale (no valid GBX_SENSORS within stale_input_s)"
            }
            SafeReason::Implausible => "the gearbox sensors are implausible",
            SafeReason::SensorStuck => {
                "the input shaft speed is stuck (constant while the free shaft must decelerate)"
            }
            SafeReason::NoStatus => "no valid GBX_STATUS received yet",
            SafeReason::StaleStatus => {
                "the shift status is stale (no valid GBX_STATUS within its timeout)"
            }
            SafeReason::InvalidStatus => "the shift status is not valid (n/a or undefined values)",
            SafeReason::Recovering => "an input is back but not yet 3 consecutive good frames long",
            SafeReason::ForeignCommand => {
                "another node sends GW_CSB_CMD on the gearbox bus (until restart)"
            }
            SafeReason::BusFailed => "a CAN socket failed",
            SafeReason::BusOff => "a CAN controller is bus-off",
            SafeReason::Shutdown => "the gateway is shutting down",
        }
    }
}

/// The interlocks, each of which can be switched off for the mutation test only: the matrix
/// (`tests/safety_matrix.rs`) must fail with any one of them off. Not part of the configuration;
/// [`Interlocks::ALL`] everywhere else, and kept across reloads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Interlocks {
    /// A GBX_SENSORS older than its timeout is not live.
    pub sensors_liveness: bool,
    /// A GBX_STATUS older than its timeout is not live.
    pub status_liveness: bool,
    /// An n/a or implausible frame is a fault of its input.
    pub input_faults: bool,
    /// After a fault, [`RECOVER_FRAMES`] good frames in a row (off: one).
    pub recovery_frames: bool,
    /// DogEnable only in `ENABLE_PHASES`.
    pub enable_phase: bool,
    /// Duty > 0 only in `LOAD_PHASES`.
    pub load_phase: bool,
    /// A foreign GW_CSB_CMD latches the safe state.
    pub foreign_command: bool,
    /// Frames on the wrong bus are refused before the replay window (core).
    pub bus_before_window: bool,
    /// The speed step is judged against the last accepted frame (off: the last received, the
    /// one-frame debounce).
    pub step_reference: bool,
}

impl Interlocks {
    /// Every interlock on (the shipped gateway).
    pub const ALL: Interlocks = Interlocks {
        sensors_liveness: true,
        status_liveness: true,
        input_faults: true,
        recovery_frames: true,
        enable_phase: true,
        load_phase: true,
        foreign_command: true,
        bus_before_window: true,
        step_reference: true,
    };

    /// Every switch by name, for the mutation test.
    pub const NAMES: [&'static str; 9] = [
        "sensors_liveness",
        "status_liveness",
        "input_faults",
        "recovery_frames",
        "enable_phase",
        "load_phase",
        "foreign_command",
        "bus_before_window",
        "step_reference",
    ];

    /// All on except the one named (`None` for an unknown name).
    pub fn all_but(name: &str) -> Option<Interlocks> {
        let mut i = Interlocks::ALL;
        let s = match name {
            "sensors_liveness" => &mut i.sensors_liveness,
            "status_liveness" => &mut i.status_liveness,
            "input_faults" => &mut i.input_faults,
            "recovery_frames" => &mut i.recovery_frames,
            "enable_phase" => &mut i.enable_phase,
            "load_phase" => &mut i.load_phase,
            "foreign_command" => &mut i.foreign_command,
            "bus_before_window" => &mut i.bus_before_window,
            "step_reference" => &mut i.step_reference,
            _ => return None,
        };
        *s = false;
        Some(i)
    }
}

impl Default for Interlocks {
    fn default() -> Self {
        Interlocks::ALL
    }
}

/// What the authority allows at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Verdict {
    /// Why everything is off (the safe state), if it is.
    pub reason: Option<SafeReason>,
    /// Duty > 0 allowed (never with a reason).
    pub load: bool,
    /// DogEnable = 1 allowed (never with a reason).
    pub enable: bool,
}

impl Verdict {
    /// Why an actuating value is refused: the safe state's reason, else the phase interlock.
    pub fn why(&self) -> &'static str {
        match self.reason {
            Some(r) => r.describe(),
            None if !self.enable && !self.load => {
                "the shift phase permits neither load nor dog enable"
            }
            None if !self.enable => "the shift phase does not permit dog enable",
            None => "the shift phase does not permit load",
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Liveness {
    /// Arrival of the last good frame.
    last_good: Option<Duration>,
    /// Good frames in a row since the last fault (or since the input was lost).
    streak: u32,
    /// The fault of the last bad frame, until the input is live again.
    fault: Option<InputFault>,
}

/// The safe-state authority.
#[derive(Debug, Clone)]
pub struct Authority {
    timeout: [Duration; 2],
    live: [Liveness; 2],
    /// Latest valid ShiftPhase (from a good GBX_STATUS).
    phase: Option<u8>,
    foreign_command: bool,
    bus_failed: [bool; 2],
    bus_off: [bool; 2],
    shutdown: bool,
    stuck: bool,
    locks: Interlocks,
}

impl Authority {
    /// `sensors` / `status`: the timeouts of GBX_SENSORS and GBX_STATUS.
    pub fn new(sensors: Duration, status: Duration, locks: Interlocks) -> Self {
        Authority {
            timeout: [sensors, status],
            live: [Liveness::default(); 2],
            phase: None,
            foreign_command: false,
            bus_failed: [false; 2],
            bus_off: [false; 2],
            shutdown: false,
            stuck: false,
            locks,
        }
    }

    /// New timeouts (configuration reload); the state is kept.
    pub(crate) fn set_timeouts(&mut self, sensors: Duration, status: Duration) {
        self.timeout = [sensors, status];
    }

    /// The interlocks switched on.
    pub fn interlocks(&self) -> Interlocks {
        self.locks
    }

    /// The timeout of `input`.
    pub fn timeout(&self, input: Input) -> Duration {
        self.timeout[input as usize]
    }

    /// A frame of `input` arrived at `now` and passed every check. `phase`: GBX_STATUS's ShiftPhase.
    pub fn good(&mut self, input: Input, now: Duration, phase: Option<u8>) {
        let timeout = self.timeout[input as usize];
        let l = &mut self.live[input as usize];
        // consecutive: no loss in between
        if l.last_good.is_some_and(|t| now.saturating_sub(t) > timeout) {
            l.streak = 0;
        }
        l.last_good = Some(now);
        l.streak = l.streak.saturating_add(1);
        let need = if self.locks.recovery_frames {
            RECOVER_FRAMES
        } else {
            1
        };
        if l.streak >= need {
            l.fault = None;
        }
        if input == Input::Status {
            self.phase = phase;
        }
    }

    /// A frame of `input` arrived at `now` and failed a check.
    pub fn bad(&mut self, input: Input, fault: InputFault) {
        if !self.locks.input_faults {
            return;
        }
        let l = &mut self.live[input as usize];
        l.streak = 0;
        l.fault = Some(fault);
        if input == Input::Status {
            self.phase = None;
        }
    }

    /// Another node sends our command: latched.
    pub(crate) fn foreign_command(&mut self) {
        if self.locks.foreign_command {
            self.foreign_command = true;
        }
    }

    pub(crate) fn set_bus_failed(&mut self, side: usize, failed: bool) {
        self.bus_failed[side.min(1)] = failed;
    }
    pub(crate) fn any_bus_failed(&self) -> bool {
        self.bus_failed.iter().any(|&b| b)
    }
    /// The CAN controller of bus `side` is bus-off (or works again).
    pub(crate) fn set_bus_off(&mut self, side: usize, off: bool) {
        self.bus_off[side.min(1)] = off;
    }
    pub(crate) fn any_bus_off(&self) -> bool {
        self.bus_off.iter().any(|&b| b)
    }
    pub(crate) fn shut_down(&mut self) {
        self.shutdown = true;
    }
    pub(crate) fn set_stuck(&mut self, stuck: bool) {
        self.stuck = stuck;
    }

    /// Is `input` live at `now`? Otherwise why not.
    fn input_reason(&self, input: Input, now: Duration) -> Option<SafeReason> {
        let l = &self.live[input as usize];
        let (none, stale, invalid) = match input {
            Input::Sensors => (
                SafeReason::NoInput,
                SafeReason::StaleInput,
                SafeReason::Implausible,
            ),
            Input::Status => (
                SafeReason::NoStatus,
                SafeReason::StaleStatus,
                SafeReason::InvalidStatus,
            ),
        };
        let Some(t) = l.last_good else {
            return Some(if l.fault.is_some() { invalid } else { none });
        };
        if l.fault.is_some() {
            return Some(invalid);
        }
        let checked = match input {
            Input::Sensors => self.locks.sensors_liveness,
            Input::Status => self.locks.status_liveness,
        };
        if checked && now.saturating_sub(t) > self.timeout[input as usize] {
            return Some(stale);
        }
        let need = if self.locks.recovery_frames {
            RECOVER_FRAMES
        } else {
            1
        };
        if l.streak < need {
            return Some(SafeReason::Recovering);
        }
        None
    }

    /// Why `input` is not live at `now`, if it is not (the sensors' reason alone, for logs/replay).
    pub(crate) fn reason_of(&self, input: Input, now: Duration) -> Option<SafeReason> {
        self.input_reason(input, now)
    }

    /// The verdict at `now`.
    pub fn verdict(&self, now: Duration) -> Verdict {
        let reason = if self.shutdown {
            Some(SafeReason::Shutdown)
        } else if self.any_bus_failed() {
            Some(SafeReason::BusFailed)
        } else if self.any_bus_off() {
            Some(SafeReason::BusOff)
        } else if self.foreign_command {
            Some(SafeReason::ForeignCommand)
        } else if let Some(r) = self.input_reason(Input::Sensors, now) {
            Some(r)
        } else if self.stuck {
            Some(SafeReason::SensorStuck)
        } else {
            self.input_reason(Input::Status, now)
        };
        if reason.is_some() {
            return Verdict {
                reason,
                load: false,
                enable: false,
            };
        }
        let phase = self.phase;
        let within = |set: &[u8]| phase.is_some_and(|p| set.contains(&p));
        Verdict {
            reason: None,
            load: !self.locks.load_phase || within(&LOAD_PHASES),
            enable: !self.locks.enable_phase || within(&ENABLE_PHASES),
        }
    }

    /// The earliest instant after which a live input is no longer (its last good frame + its
    /// timeout + 1 µs), if any is live.
    pub fn deadline(&self) -> Option<Duration> {
        INPUTS
            .iter()
            .filter_map(|&i| {
                let l = &self.live[i as usize];
                l.last_good
                    .map(|t| t + self.timeout[i as usize] + Duration::from_micros(1))
            })
            .min()
    }

    /// Forget the inputs (nothing is live until new good frames arrive), e.g. after a bus outage.
    pub(crate) fn reset_inputs(&mut self) {
        self.live = [Liveness::default(); 2];
        self.phase = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(x: u64) -> Duration {
        Duration::from_millis(x)
    }

    fn live_both(a: &mut Authority, t0: u64, n: u64, phase: u8) -> u64 {
        let mut t = t0;
        for _ in 0..n {
            a.good(Input::Sensors, ms(t), None);
            a.good(Input::Status, ms(t), Some(phase));
            t += 10;
        }
        t - 10
    }

    #[test]
    fn actuation_needs_three_good_frames_of_each_input_and_the_right_phase() {
        let mut a = Authority::new(ms(30), ms(30), Interlocks::ALL);
        assert_eq!(a.verdict(ms(0)).reason, Some(SafeReason::NoInput));
        let t = live_both(&mut a, 0, 2, 4);
        assert_eq!(a.verdict(ms(t)).reason, Some(SafeReason::Recovering));
        let t = live_both(&mut a, t + 10, 1, 4);
        let v = a.verdict(ms(t));
        assert_eq!((v.reason, v.load, v.enable), (None, true, true));
        // phase 3: load only; phase 0: nothing
        a.good(Input::Status, ms(t + 10), Some(3));
        let v = a.verdict(ms(t + 10));
        assert_eq!((v.reason, v.load, v.enable), (None, true, false));
        a.good(Input::Status, ms(t + 20), Some(0));
        let v = a.verdict(ms(t + 20));
        assert_eq!((v.reason, v.load, v.enable), (None, false, false));
        assert_eq!(
            v.why(),
            "the shift phase permits neither load nor dog enable"
        );
    }

    #[test]
    fn each_input_goes_stale_after_its_own_timeout() {
        let mut a = Authority::new(ms(30), ms(50), Interlocks::ALL);
        live_both(&mut a, 0, 3, 4); // last at 20 ms
        assert_eq!(a.verdict(ms(50)).reason, None);
        assert_eq!(a.verdict(ms(51)).reason, Some(SafeReason::StaleInput));
        assert_eq!(a.deadline(), Some(ms(50) + Duration::from_micros(1)));
        for k in 0..5 {
            a.good(Input::Sensors, ms(30 + 10 * k), None);
        }
        assert_eq!(
            a.verdict(ms(70)).reason,
            None,
            "status 50 ms old: not stale"
        );
        assert_eq!(a.verdict(ms(71)).reason, Some(SafeReason::StaleStatus));
    }

    #[test]
    fn a_bad_frame_restarts_the_count_and_a_gap_breaks_the_streak() {
        let mut a = Authority::new(ms(30), ms(30), Interlocks::ALL);
        let t = live_both(&mut a, 0, 3, 4);
        a.bad(Input::Sensors, InputFault::SpeedStep);
        assert_eq!(a.verdict(ms(t + 1)).reason, Some(SafeReason::Implausible));
        a.good(Input::Sensors, ms(t + 10), None);
        a.good(Input::Sensors, ms(t + 20), None);
        assert_eq!(a.verdict(ms(t + 20)).reason, Some(SafeReason::Implausible));
        a.good(Input::Status, ms(t + 20), Some(4));
        a.good(Input::Sensors, ms(t + 30), None);
        a.good(Input::Status, ms(t + 30), Some(4));
        assert_eq!(a.verdict(ms(t + 30)).reason, None);
        // a 40 ms gap: the next good frame starts a new streak
        a.good(Input::Sensors, ms(t + 70), None);
        a.good(Input::Status, ms(t + 70), Some(4));
        assert_eq!(a.verdict(ms(t + 70)).reason, Some(SafeReason::Recovering));
    }

    #[test]
    fn a_bus_off_controller_is_the_safe_state_whatever_the_inputs_until_it_works_again() {
        let mut a = Authority::new(ms(30), ms(30), Interlocks::ALL);
        let t = live_both(&mut a, 0, 3, 4);
        assert_eq!(a.verdict(ms(t)).reason, None);
        a.set_bus_off(1, true);
        let t = live_both(&mut a, t + 10, 10, 4);
        let v = a.verdict(ms(t));
        assert_eq!(
            (v.reason, v.load, v.enable),
            (Some(SafeReason::BusOff), false, false)
        );
        // a failed socket is named first; bus-off again once it is reopened
        a.set_bus_failed(0, true);
        assert_eq!(a.verdict(ms(t)).reason, Some(SafeReason::BusFailed));
        a.set_bus_failed(0, false);
        assert_eq!(a.verdict(ms(t)).reason, Some(SafeReason::BusOff));
        a.set_bus_off(1, false);
        assert_eq!(a.verdict(ms(t)).reason, None);
        assert!(!a.any_bus_off());
    }

    #[test]
    fn a_foreign_command_latches_and_switches_turn_rules_off() {
        let mut a = Authority::new(ms(30), ms(30), Interlocks::ALL);
        let t = live_both(&mut a, 0, 5, 4);
        a.foreign_command();
        let t = live_both(&mut a, t + 10, 100, 4);
        assert_eq!(a.verdict(ms(t)).reason, Some(SafeReason::ForeignCommand));
        let mut off = Authority::new(ms(30), ms(30), Interlocks::all_but("enable_phase").unwrap());
        let t = live_both(&mut off, 0, 3, 0);
        assert!(off.verdict(ms(t)).enable && !off.verdict(ms(t)).load);
        assert!(Interlocks::NAMES
            .iter()
            .all(|n| Interlocks::all_but(n).is_some()));
        assert_eq!(Interlocks::all_but("nope"), None);
    }
}
