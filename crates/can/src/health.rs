//! CAN controller health from SocketCAN error frames (linux/can/error.h) and kernel receive-queue
//! drops (SO_RXQ_OVFL), sans IO: [`ErrorFrame`] decodes one error frame, [`BusHealth`] follows the
//! controller state (error active / warning / passive / bus-off) and counts what the frames report,
//! [`QueueDrops`] turns the socket's cumulative drop counter into increments.
//!
//! A bus-off controller neither sends nor receives: the bus counts as down from the bus-off error
//! frame until the controller reports its restart (`CAN_ERR_RESTARTED`, sent by the kernel after
//! `restart-ms` / systemd-networkd's `RestartSec=` or a manual `ip link set canX type can restart`),
//! reports error-active again, or the socket is reopened. A driver that reports neither is covered
//! too: when frames keep arriving for [`BusHealth::hold`] after the last bus-off report, the
//! controller evidently works again.

use std::time::Duration;

use crate::frame::Frame;

/// Error classes: the error frame's identifier bits (linux/can/error.h).
pub mod class {
    /// TX timeout (by the netdevice driver).
    pub const TX_TIMEOUT: u32 = 0x0001;
    /// Lost arbitration (bit position in `data[0]`).
    pub const LOST_ARBITRATION: u32 = 0x0002;
    /// Controller problems (`data[1]`, [`super::ctrl`]).
    pub const CONTROLLER: u32 = 0x0004;
    /// Protocol violations (`data[2]`, `data[3]`).
    pub const PROTOCOL: u32 = 0x0008;
    /// Transceiver status (`data[4]`).
    pub const TRANSCEIVER: u32 = 0x0010;
    /// No acknowledge on transmission.
    pub const NO_ACK: u32 = 0x0020;
    /// Bus off.
    pub const BUS_OFF: u32 = 0x0040;
    /// Bus error (may flood).
    pub const BUS_ERROR: u32 = 0x0080;
    /// Controller restarted.
    pub const RESTARTED: u32 = 0x0100;
    /// TX error counter in `data[6]`, RX error counter in `data[7]`.
    pub const COUNTERS: u32 = 0x0200;
}

/// Controller status bits: `data[1]` of a [`class::CONTROLLER`] error frame.
pub mod ctrl {
    /// The controller's receive buffer overflowed.
    pub const RX_OVERFLOW: u8 = 0x01;
    /// The controller's transmit buffer overflowed.
    pub const TX_OVERFLOW: u8 = 0x02;
    /// Receive error counter reached the warning level (96).
    pub const RX_WARNING: u8 = 0x04;
    /// Transmit error counter reached the warning level (96).
    pub const TX_WARNING: u8 = 0x08;
    /// Receive error counter reached error-passive (128).
    pub const RX_PASSIVE: u8 = 0x10;
    /// Transmit error counter reached error-passive (128).
    pub const TX_PASSIVE: u8 = 0x20;
    /// Recovered to error-active.
    pub const ACTIVE: u8 = 0x40;
}

/// One SocketCAN error frame, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ErrorFrame {
    /// The error class bits ([`class`]).
    pub class: u32,
    /// The detail bytes (zero-padded to 8).
    pub data: [u8; 8],
}

impl ErrorFrame {
    /// The error frame in `frame`, `None` for any other frame.
    pub fn of(frame: &Frame) -> Option<ErrorFrame> {
        if !frame.is_error() {
            return None;
        }
        let mut data = [0u8; 8];
        let d = frame.data();
        let n = d.len().min(8);
        data[..n].copy_from_slice(&d[..n]);
        Some(ErrorFrame {
            class: frame.id(),
            data,
        })
    }
    fn has(&self, c: u32) -> bool {
        self.class & c != 0
    }
    /// The controller status bits ([`ctrl`]), 0 without [`class::CONTROLLER`].
    pub fn ctrl(&self) -> u8 {
        if self.has(class::CONTROLLER) {
            self.data[1]
        } else {
            0
        }
    }
    /// (TX, RX) error counters, when the frame carries them.
    pub fn error_counters(&self) -> Option<(u8, u8)> {
        self.has(class::COUNTERS)
            .then_some((self.data[6], self.data[7]))
    }
    /// The controller state this frame reports, if it reports one.
    pub fn state(&self) -> Option<ControllerState> {
        let c = self.ctrl();
        if self.has(class::BUS_OFF) {
            Some(ControllerState::BusOff)
        } else if self.has(class::RESTARTED) || c & ctrl::ACTIVE != 0 {
            Some(ControllerState::ErrorActive)
        } else if c & (ctrl::RX_PASSIVE | ctrl::TX_PASSIVE) != 0 {
            Some(ControllerState::ErrorPassive)
        } else if c & (ctrl::RX_WARNING | ctrl::TX_WARNING) != 0 {
            Some(ControllerState::ErrorWarning)
        } else {
            None
        }
    }
}

/// The CAN controller's fault-confinement state (ISO 11898-1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerState {
    /// Normal operation: both error counters below 96.
    ErrorActive,
    /// An error counter at or above 96.
    ErrorWarning,
    /// An error counter at or above 128: the controller sends only passive error flags.
    ErrorPassive,
    /// The transmit error counter passed 255: the controller is off the bus.
    BusOff,
}

impl ControllerState {
    /// The state as logs name it: `error-active`, `error-warning`, `error-passive`, `bus-off`.
    pub fn name(self) -> &'static str {
        match self {
            ControllerState::ErrorActive => "error-active",
            ControllerState::ErrorWarning => "error-warning",
            ControllerState::ErrorPassive => "error-passive",
            ControllerState::BusOff => "bus-off",
        }
    }
}

/// What made the state change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    /// An error frame reported the new state (with the controller's error counters if it had them).
    ErrorFrame {
        /// The controller's (transmit, receive) error counters (`data[6]`, `data[7]`), if reported.
        counters: Option<(u8, u8)>,
    },
    /// The controller reported its restart after a bus-off.
    Restarted,
    /// Frames kept arriving for [`BusHealth::hold`] after the bus-off without a restart report.
    FramesResumed,
    /// The socket was reopened (the interface was down and is up again).
    Reopened,
}

/// A state change: worth one log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transition {
    /// State before.
    pub from: ControllerState,
    /// State after.
    pub to: ControllerState,
    /// What made it change.
    pub cause: Cause,
}

/// What the error frames of one bus reported, counted (each frame counts once in `error_frames`
/// and once in every class it carries).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ErrorCounts {
    /// Error frames received.
    pub error_frames: u64,
    /// Error frames reporting bus-off.
    pub bus_off: u64,
    /// Error frames reporting a restart after bus-off.
    pub restarts: u64,
    /// Entries into error-passive (RX or TX).
    pub error_passive: u64,
    /// Entries into error-warning (RX or TX).
    pub error_warning: u64,
    /// Frames lost in the controller (RX/TX buffer overflow).
    pub controller_overflow: u64,
    /// Error frames with the protocol-violation class (bit, form, stuff errors …).
    pub protocol_violations: u64,
    /// Error frames with the bus-error class.
    pub bus_errors: u64,
    /// Error frames with the lost-arbitration class.
    pub lost_arbitration: u64,
    /// Error frames with the no-acknowledgement class.
    pub no_ack: u64,
    /// Error frames with the transmit-timeout class.
    pub tx_timeouts: u64,
    /// Error frames with the transceiver class (CAN_H / CAN_L wiring).
    pub transceiver: u64,
}

impl ErrorCounts {
    /// Add `o` to these counts.
    pub fn add(&mut self, o: &ErrorCounts) {
        self.error_frames += o.error_frames;
        self.bus_off += o.bus_off;
        self.restarts += o.restarts;
        self.error_passive += o.error_passive;
        self.error_warning += o.error_warning;
        self.controller_overflow += o.controller_overflow;
        self.protocol_violations += o.protocol_violations;
        self.bus_errors += o.bus_errors;
        self.lost_arbitration += o.lost_arbitration;
        self.no_ack += o.no_ack;
        self.tx_timeouts += o.tx_timeouts;
        self.transceiver += o.transceiver;
    }
}

/// The state and counts of one CAN controller, from the error frames received on its interface.
#[derive(Debug, Clone)]
pub struct BusHealth {
    state: ControllerState,
    counts: ErrorCounts,
    /// Time of the last bus-off report, while bus-off.
    bus_off_at: Option<Duration>,
    hold: Duration,
}

/// Default [`BusHealth::hold`].
pub const BUS_OFF_HOLD: Duration = Duration::from_secs(1);

impl Default for BusHealth {
    fn default() -> Self {
        BusHealth::new(BUS_OFF_HOLD)
    }
}

impl BusHealth {
    /// Error-active, nothing counted. `hold`: how long frames must keep arriving after a bus-off
    /// without a restart report before the controller counts as working again.
    pub fn new(hold: Duration) -> BusHealth {
        BusHealth {
            state: ControllerState::ErrorActive,
            counts: ErrorCounts::default(),
            bus_off_at: None,
            hold,
        }
    }
    /// The controller's current state.
    pub fn state(&self) -> ControllerState {
        self.state
    }
    /// Whether the controller is bus-off.
    pub fn is_bus_off(&self) -> bool {
        self.state == ControllerState::BusOff
    }
    /// What the error frames reported so far.
    pub fn counts(&self) -> &ErrorCounts {
        &self.counts
    }
    /// How long frames must keep arriving after a bus-off before the bus counts as recovered.
    pub fn hold(&self) -> Duration {
        self.hold
    }

    /// One error frame received at `now`: counted, and the state change it reports, if any.
    pub fn on_error_frame(&mut self, now: Duration, e: &ErrorFrame) -> Option<Transition> {
        let c = &mut self.counts;
        c.error_frames += 1;
        let has = |b: u32| e.class & b != 0;
        c.bus_off += has(class::BUS_OFF) as u64;
        c.restarts += has(class::RESTARTED) as u64;
        c.protocol_violations += has(class::PROTOCOL) as u64;
        c.bus_errors += has(class::BUS_ERROR) as u64;
        c.lost_arbitration += has(class::LOST_ARBITRATION) as u64;
        c.no_ack += has(class::NO_ACK) as u64;
        c.tx_timeouts += has(class::TX_TIMEOUT) as u64;
        c.transceiver += has(class::TRANSCEIVER) as u64;
        c.controller_overflow += (e.ctrl() & (ctrl::RX_OVERFLOW | ctrl::TX_OVERFLOW) != 0) as u64;
        let to = e.state()?;
        if to == ControllerState::BusOff {
            self.bus_off_at = Some(now);
        }
        // While bus-off, only a restart (or error-active) ends it; a late warning/passive report
        // from before the bus-off does not.
        if self.is_bus_off()
            && matches!(
                to,
                ControllerState::ErrorWarning | ControllerState::ErrorPassive
            )
        {
            return None;
        }
        let cause = if self.is_bus_off() && has(class::RESTARTED) {
            Cause::Restarted
        } else {
            Cause::ErrorFrame {
                counters: e.error_counters(),
            }
        };
        self.go(to, cause)
    }

    /// Any other frame received at `now`: after a bus-off without a restart report, frames that
    /// keep arriving for [`BusHealth::hold`] mean the controller works again.
    pub fn on_frame(&mut self, now: Duration) -> Option<Transition> {
        let at = self.bus_off_at?;
        if now.saturating_sub(at) >= self.hold {
            self.go(ControllerState::ErrorActive, Cause::FramesResumed)
        } else {
            None
        }
    }

    /// The socket was reopened: the interface went down and came up, which restarts the
    /// controller (error-active).
    pub fn reopened(&mut self) -> Option<Transition> {
        self.go(ControllerState::ErrorActive, Cause::Reopened)
    }

    fn go(&mut self, to: ControllerState, cause: Cause) -> Option<Transition> {
        let from = self.state;
        if from == to {
            return None;
        }
        self.state = to;
        match to {
            ControllerState::BusOff => {}
            ControllerState::ErrorPassive => self.counts.error_passive += 1,
            ControllerState::ErrorWarning => self.counts.error_warning += 1,
            ControllerState::ErrorActive => {}
        }
        if to != ControllerState::BusOff {
            self.bus_off_at = None;
        }
        Some(Transition { from, to, cause })
    }
}

/// The kernel's count of frames dropped at a socket's receive queue (the SO_RXQ_OVFL control
/// message: a cumulative 32-bit count since the socket was opened) turned into increments.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QueueDrops {
    last: u32,
    total: u64,
}

impl QueueDrops {
    /// A new socket: nothing dropped yet.
    pub fn new() -> QueueDrops {
        QueueDrops::default()
    }
    /// The cumulative count read with a frame; returns the frames dropped since the last reading
    /// (the counter wraps at 2^32).
    pub fn update(&mut self, cumulative: u32) -> u64 {
        let d = cumulative.wrapping_sub(self.last) as u64;
        self.last = cumulative;
        self.total += d;
        d
    }
    /// Frames dropped since the socket was opened.
    pub fn total(&self) -> u64 {
        self.total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ef(class: u32, data: [u8; 8]) -> ErrorFrame {
        ErrorFrame::of(&Frame::new_error(class, &data).unwrap()).unwrap()
    }
    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }
    const BUS_OFF: [u8; 8] = [0; 8];
    fn passive(tx: u8, rx: u8) -> ErrorFrame {
        ef(
            class::CONTROLLER | class::COUNTERS,
            [0, ctrl::TX_PASSIVE, 0, 0, 0, 0, tx, rx],
        )
    }

    #[test]
    fn only_error_frames_are_error_frames() {
        assert_eq!(
            ErrorFrame::of(&Frame::new_extended(class::BUS_OFF, &[0; 8]).unwrap()),
            None
        );
        let e = ef(
            class::CONTROLLER | class::COUNTERS,
            [0, 0x10, 0, 0, 0, 0, 7, 130],
        );
        assert_eq!(e.ctrl(), ctrl::RX_PASSIVE);
        assert_eq!(e.error_counters(), Some((7, 130)));
        assert_eq!(e.state(), Some(ControllerState::ErrorPassive));
        // data[1] without the controller class is not a controller status
        assert_eq!(
            ef(class::PROTOCOL, [0, 0x10, 2, 0, 0, 0, 0, 0]).state(),
            None
        );
    }

    #[test]
    fn bus_off_then_restart_is_two_transitions_and_counted() {
        let mut h = BusHealth::default();
        let t = h
            .on_error_frame(ms(10), &ef(class::BUS_OFF, BUS_OFF))
            .unwrap();
        assert_eq!(
            (t.from, t.to),
            (ControllerState::ErrorActive, ControllerState::BusOff)
        );
        assert!(h.is_bus_off());
        // a second bus-off report changes nothing but the counts
        assert_eq!(h.on_error_frame(ms(20), &ef(class::BUS_OFF, BUS_OFF)), None);
        // a late error-passive report does not end the bus-off
        assert_eq!(h.on_error_frame(ms(25), &passive(200, 0)), None);
        assert!(h.is_bus_off());
        let t = h
            .on_error_frame(ms(110), &ef(class::RESTARTED, [0; 8]))
            .unwrap();
        assert_eq!(t.to, ControllerState::ErrorActive);
        assert_eq!(t.cause, Cause::Restarted);
        let c = h.counts();
        assert_eq!(
            (c.error_frames, c.bus_off, c.restarts, c.error_passive),
            (4, 2, 1, 0)
        );
    }

    #[test]
    fn warning_passive_and_back_to_active() {
        let mut h = BusHealth::default();
        let w = ef(class::CONTROLLER, [0, ctrl::RX_WARNING, 0, 0, 0, 0, 0, 0]);
        assert_eq!(
            h.on_error_frame(ms(1), &w).unwrap().to,
            ControllerState::ErrorWarning
        );
        let t = h.on_error_frame(ms(2), &passive(128, 3)).unwrap();
        assert_eq!(t.to, ControllerState::ErrorPassive);
        assert_eq!(
            t.cause,
            Cause::ErrorFrame {
                counters: Some((128, 3))
            }
        );
        // the same state reported again: counted as a frame, no transition, no second entry
        assert_eq!(h.on_error_frame(ms(3), &passive(130, 3)), None);
        let a = ef(class::CONTROLLER, [0, ctrl::ACTIVE, 0, 0, 0, 0, 0, 0]);
        assert_eq!(
            h.on_error_frame(ms(4), &a).unwrap().to,
            ControllerState::ErrorActive
        );
        let c = h.counts();
        assert_eq!(
            (c.error_frames, c.error_warning, c.error_passive, c.bus_off),
            (4, 1, 1, 0)
        );
    }

    #[test]
    fn every_class_is_counted_and_bus_errors_change_no_state() {
        let mut h = BusHealth::default();
        let all = class::TX_TIMEOUT
            | class::LOST_ARBITRATION
            | class::PROTOCOL
            | class::TRANSCEIVER
            | class::NO_ACK
            | class::BUS_ERROR;
        for i in 0..1000 {
            assert_eq!(h.on_error_frame(ms(i), &ef(all, [0; 8])), None);
        }
        let o = ef(class::CONTROLLER, [0, ctrl::RX_OVERFLOW, 0, 0, 0, 0, 0, 0]);
        assert_eq!(h.on_error_frame(ms(1000), &o), None);
        let c = *h.counts();
        assert_eq!(c.error_frames, 1001);
        for (name, v) in [
            ("tx_timeouts", c.tx_timeouts),
            ("lost_arbitration", c.lost_arbitration),
            ("protocol_violations", c.protocol_violations),
            ("transceiver", c.transceiver),
            ("no_ack", c.no_ack),
            ("bus_errors", c.bus_errors),
        ] {
            assert_eq!(v, 1000, "{name}");
        }
        assert_eq!(c.controller_overflow, 1);
        assert_eq!(h.state(), ControllerState::ErrorActive);
        let mut sum = ErrorCounts::default();
        sum.add(&c);
        sum.add(&c);
        assert_eq!((sum.error_frames, sum.bus_errors), (2002, 2000));
    }

    #[test]
    fn frames_end_a_bus_off_only_after_the_hold_since_the_last_report() {
        let mut h = BusHealth::new(ms(1000));
        assert_eq!(h.on_frame(ms(5)), None, "not bus-off: nothing to end");
        h.on_error_frame(ms(100), &ef(class::BUS_OFF, BUS_OFF));
        assert_eq!(h.on_frame(ms(600)), None);
        // reported again: the hold starts over
        h.on_error_frame(ms(700), &ef(class::BUS_OFF, BUS_OFF));
        assert_eq!(h.on_frame(ms(1699)), None);
        let t = h.on_frame(ms(1700)).unwrap();
        assert_eq!(
            (t.to, t.cause),
            (ControllerState::ErrorActive, Cause::FramesResumed)
        );
        assert_eq!(h.on_frame(ms(5000)), None);
    }

    #[test]
    fn reopening_ends_a_bus_off() {
        let mut h = BusHealth::default();
        assert_eq!(h.reopened(), None);
        h.on_error_frame(ms(1), &ef(class::BUS_OFF, BUS_OFF));
        let t = h.reopened().unwrap();
        assert_eq!(
            (t.from, t.to, t.cause),
            (
                ControllerState::BusOff,
                ControllerState::ErrorActive,
                Cause::Reopened
            )
        );
        assert_eq!(h.on_frame(ms(10_000)), None);
    }

    #[test]
    fn queue_drops_are_increments_of_the_cumulative_count_across_the_wrap() {
        let mut q = QueueDrops::new();
        assert_eq!(q.update(0), 0);
        assert_eq!(q.update(5), 5);
        assert_eq!(q.update(5), 0);
        assert_eq!(q.update(17), 12);
        let mut w = QueueDrops {
            last: u32::MAX - 2,
            total: 0,
        };
        assert_eq!(w.update(4), 7);
        assert_eq!(q.total(), 17);
        assert_eq!(w.total(), 7);
    }
}
