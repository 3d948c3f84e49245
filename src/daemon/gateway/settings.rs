//! The gateway core's settings (the part of the configuration a reload may change, plus identity)
//! and its counters, shared by the core, the TC1 fast path and the loop.

use std::time::Duration;

use dogsync_can::gate::{AllowRule, GateConfig};
use dogsync_can::health::ErrorCounts;
use dogsync_can::wire::IO_UNIT_SA;

use crate::daemon::config::GatewayConfig;
use crate::daemon::gateway::safety::Interlocks;

/// The settings of the core (the part of the configuration a reload may change, plus identity).
#[derive(Debug, Clone, PartialEq)]
pub struct CoreSettings {
    /// Control cycle period (s).
    pub cycle_s: f64,
    /// GBX_SENSORS is stale after this long without a valid one.
    pub stale_input: Duration,
    /// Plausibility: highest shaft speed accepted (rpm).
    pub max_shaft_speed_rpm: f64,
    /// Plausibility: largest speed step between two frames accepted (rpm).
    pub max_speed_step_rpm: f64,
    /// Preferred J1939 source address on the vehicle bus.
    pub address: u8,
    /// J1939 NAME claimed with the address (64 bits).
    pub name: u64,
    /// TC1 is accepted (and forwarded) only from this SA; default 0x05 (the contract's console).
    pub shift_console_sa: u8,
    /// The gearbox I/O unit's SA (`j1939.io_unit_sa`, default 0x80) and the engine's (default
    /// 0x00): never taken as alternative J1939 addresses.
    pub io_unit_sa: u8,
    /// The engine's SA (see `io_unit_sa`).
    pub engine_sa: u8,
    /// GBX_STATUS is stale after this long without a valid one (contract: 10 ms period, the same
    /// three periods as GBX_SENSORS' 30 ms).
    pub stale_status: Duration,
    /// Vehicle and gearbox are one interface: TC1 is not forwarded (it is already there).
    pub same_bus: bool,
    /// The core forwards TC1 (default). `false`: the TC1 fast path (`daemon::gateway::tc1_path`) forwards
    /// it, and the core ignores TC1-PGN frames ([`crate::daemon::gateway::tc1_forward::Tc1Filter`]) on both buses
    /// (the originals are the fast path's, the gearbox bus's copies its own).
    /// Not part of the configuration; kept across reloads.
    pub forward_tc1: bool,
    /// The safety interlocks, all on ([`Interlocks::ALL`]). Only the mutation test switches one
    /// off; not part of the configuration, kept across reloads.
    pub interlocks: Interlocks,
}

/// Default source address of the shift console (contract).
pub(crate) const SHIFT_CONSOLE_SA: u8 = 0x05;

impl CoreSettings {
    /// The settings a configuration gives (TC1 forwarded by the core, every interlock on).
    pub fn from_config(c: &GatewayConfig) -> Self {
        let stale = Duration::from_millis((c.timing.stale_input_s * 1000.0).round() as u64);
        Self {
            cycle_s: c.timing.cycle_s,
            stale_input: stale,
            stale_status: stale,
            max_shaft_speed_rpm: c.plausibility.max_shaft_speed_rpm,
            max_speed_step_rpm: c.plausibility.max_speed_step_rpm,
            address: c.j1939.address,
            name: c.j1939.name,
            shift_console_sa: c.j1939.shift_console_sa.unwrap_or(SHIFT_CONSOLE_SA),
            io_unit_sa: c.j1939.io_unit_sa.unwrap_or(IO_UNIT_SA),
            engine_sa: c.j1939.engine_sa.unwrap_or(0x00),
            same_bus: c.interfaces.vehicle == c.interfaces.gearbox,
            forward_tc1: true,
            interlocks: Interlocks::ALL,
        }
    }

    /// The TX gate of these settings: the contract's allowlist with the gateway's address, the
    /// console's SA for forwarded TC1, and Cannot Claim from the null address.
    pub(crate) fn gate_config(&self) -> GateConfig {
        let mut g = GateConfig::contract();
        for a in g.allow.iter_mut() {
            match a.message.as_str() {
                "TC1" => a.sa = Some(self.shift_console_sa),
                "AddressClaim" => a.sa = Some(self.address),
                _ => a.sa = Some(self.address),
            }
        }
        g.allow.push(AllowRule {
            message: "AddressClaim".into(),
            sa: Some(dogsync_can::j1939::ADDR_NULL),
            da: None,
        });
        g
    }
}

/// Dropped or rejected frames, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Drops {
    /// Received: no DBC message matches (or a pinned source address did not).
    pub rx_unknown: u64,
    /// Received: remote or error frame.
    pub rx_not_data: u64,
    /// Received: data length not the DBC's.
    pub rx_wrong_length: u64,
    /// Received: checksum does not match.
    pub rx_bad_checksum: u64,
    /// Received: the same counter value as the previous frame.
    pub rx_repeated_counter: u64,
    /// Received: counter outside the replay window (replayed, out of order, or a restarted
    /// sender before resynchronisation; `can::codec::CounterWindow`).
    pub rx_counter_window: u64,
    /// Received on the other bus than the contract puts that message on.
    pub rx_wrong_bus: u64,
    /// GBX_SENSORS with a "not available" shaft speed.
    pub rx_speed_not_available: u64,
    /// GBX_SENSORS with a shaft speed above the plausibility limit.
    pub rx_speed_too_high: u64,
    /// GBX_SENSORS with a shaft speed jump above the plausibility limit.
    pub rx_speed_step: u64,
    /// Frames lost by a receiver that fell behind (reported by the bus).
    pub rx_overrun: u64,
    /// Received frames stamped before the gateway started (not frames of this run).
    pub rx_before_start: u64,
    /// Frames the kernel dropped at a full socket receive queue (SO_RXQ_OVFL).
    pub rx_queue_overflow: u64,
    /// TC1 from another source address than the shift console's (not forwarded).
    pub tc1_foreign_source: u64,
    /// TC1 not addressed to the gateway's claimed address (not forwarded).
    pub tc1_wrong_destination: u64,
    /// TC1 beyond the forwarding rate limit (not forwarded).
    pub tc1_rate_limited: u64,
    /// GBX_STATUS with ShiftPhase, RequestedGear or CurrentGear n/a, or an undefined ShiftPhase.
    pub rx_status_invalid: u64,
    /// GW_CSB_CMD sent by another node on the gearbox bus (the safe state until restart).
    pub rx_foreign_command: u64,
    /// Refused by the TX gate: not on the allowlist.
    pub tx_not_allowed: u64,
    /// Refused by the TX gate: wrong length.
    pub tx_wrong_length: u64,
    /// Refused by the TX gate: a value outside its limit.
    pub tx_out_of_limits: u64,
    /// Refused by the TX gate: an actuating value while the gate is in its safe state (the gate's
    /// safe frame was sent instead).
    pub tx_unsafe: u64,
    /// A frame could not be encoded (never expected).
    pub tx_encode_failed: u64,
    /// A send failed on the bus (socket error).
    pub tx_send_failed: u64,
}

impl Drops {
    /// All drops and rejections.
    pub fn total(&self) -> u64 {
        self.rx_unknown
            + self.rx_not_data
            + self.rx_queue_overflow
            + self.rx_wrong_length
            + self.rx_bad_checksum
            + self.rx_repeated_counter
            + self.rx_counter_window
            + self.rx_wrong_bus
            + self.rx_speed_not_available
            + self.rx_speed_too_high
            + self.rx_speed_step
            + self.rx_overrun
            + self.rx_before_start
            + self.tc1_foreign_source
            + self.tc1_wrong_destination
            + self.tc1_rate_limited
            + self.rx_status_invalid
            + self.rx_foreign_command
            + self.tx_not_allowed
            + self.tx_wrong_length
            + self.tx_out_of_limits
            + self.tx_unsafe
            + self.tx_encode_failed
            + self.tx_send_failed
    }
}

/// Counters of the core (reported in the statistics log lines and the final summary).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counters {
    /// Control cycles run.
    pub cycles: u64,
    /// Frames received on both buses.
    pub rx_frames: u64,
    /// GBX_SENSORS accepted as inputs.
    pub sensors_accepted: u64,
    /// GBX_STATUS accepted as inputs.
    pub status_accepted: u64,
    /// Cycles whose load the shift phase did not permit (the command exhausted instead).
    pub load_interlocked: u64,
    /// Cycles whose dog enable the shift phase did not permit (the command had it off).
    pub enable_interlocked: u64,
    /// TC1 frames forwarded to the gearbox bus by the core.
    pub tc1_forwarded: u64,
    /// Address claims and requests (J1939 network management), not decoded further.
    pub j1939_management: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// Times the safe state was entered.
    pub safe_entries: u64,
    /// Cycles spent in the safe state.
    pub safe_cycles: u64,
    /// Times the stuck-sensor detector found the input shaft speed frozen (rising edges).
    pub stuck_detections: u64,
    /// Frames of counter-carrying messages that never arrived, inferred from counter steps
    /// (`can::codec::RxStats::missed`): a single lost frame is counted here, not only as a gap.
    pub rx_missed_frames: u64,
    /// What the SocketCAN error frames of both buses reported (`can::health`).
    pub can_errors: ErrorCounts,
    /// Dropped or rejected frames, by reason.
    pub drops: Drops,
}

/// How often a failed socket is reopened.
pub(crate) const REOPEN_INTERVAL: Duration = Duration::from_millis(100);
