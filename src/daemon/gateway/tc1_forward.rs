//! The TC1 fast path's decision, sans IO: is one frame received on the vehicle bus a TC1 to forward
//! to the gearbox bus, and if so, the frame the TX gate lets out.
//!
//! The gateway forwards TC1 (the shift console's gear request) as it arrives. In the core
//! ([`crate::daemon::gateway::core::GatewayCore`]) that waits behind the tokio loop's wake-up; the fast path
//! (`daemon::gateway::tc1_path`) forwards on a dedicated thread with blocking sockets instead, and this is
//! its decision. It gives every frame the same verdict as the core: the receive checks of the
//! codec (unknown/pinned source, not data, wrong length), the shift-console source address check
//! (`tc1_foreign_source`), the destination and rate checks of `Tc1Policy` (only a TC1 addressed
//! to the gateway's claimed address, read from the core's `ClaimedAddress`; the copy with the
//! contract's priority; `tc1_wrong_destination`, `tc1_rate_limited`), and the TX gate's allowlist and
//! length check ([`dogsync_can::gate::Gate`], built from the same `CoreSettings::gate_config`). Counting goes to shared atomic
//! `Tc1Counters`, which the main loop adds to the core's counters for its statistics and summary.
//!
//! Which frames belong to the fast path is [`Tc1Filter`]: every classic 29-bit data frame with
//! TC1's PGN (any priority, DA and SA). The fast path's socket receives exactly those (kernel
//! filter), the main loop's sockets everything else (the inverted filter, on both buses: the
//! fast path's forwarded copies on the gearbox bus are our own frames, which the main gearbox
//! socket would otherwise receive), and a core with `CoreSettings::forward_tc1 == false` ignores
//! them, so each frame is handled (and counted) once. A consequence: a TC1 that someone else puts
//! on the gearbox bus is not counted as `rx_wrong_bus` while the fast path runs.

use std::sync::atomic::{AtomicU16, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use dogsync_can::codec::{CodecError, RxFault};
use dogsync_can::frame::Frame;
use dogsync_can::gate::{Gate, Permit, Rejection};
use dogsync_can::j1939::Id;
use dogsync_can::Codec;

use crate::daemon::gateway::settings::{CoreSettings, Counters};
use dogsync_can::wire::{Msg, Wire};

/// Why a frame is not forwarded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Tc1Drop {
    /// Not a TC1-PGN frame: not the fast path's (the main loop handles it; not counted here).
    #[error("frame 0x{id:X} is not a TC1 frame")]
    NotTc1 {
        /// The frame's 29-bit identifier.
        id: u32,
    },
    /// The codec refused it on receive (unknown or pinned source, not data, wrong length).
    #[error("TC1 refused on receive: {0}")]
    Receive(CodecError),
    /// From another source address than the shift console's.
    #[error("TC1 from source address 0x{sa:02X}, not the shift console's 0x{console:02X}")]
    ForeignSource {
        /// The frame's source address.
        sa: u8,
        /// The shift console's address (configured).
        console: u8,
    },
    /// Not addressed to the gateway's claimed address.
    #[error("TC1 to 0x{da:02X}, the gateway holds {}", ours.map_or("no address".to_string(), |a| format!("0x{a:02X}")))]
    WrongDestination {
        /// The frame's destination address.
        da: u8,
        /// The gateway's claimed address (None while unclaimed).
        ours: Option<u8>,
    },
    /// Beyond the forwarding rate limit.
    #[error("TC1 beyond the forwarding rate limit (2 in a row, then one per 25 ms)")]
    RateLimited,
    /// The TX gate refused the forwarded copy.
    #[error("TC1 refused by the TX gate: {0}")]
    Gate(Rejection),
}

/// The frames of the fast path: classic 29-bit data frames whose identifier matches `id` under
/// `mask` (TC1's PGN bits), as a SocketCAN filter would match them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tc1Filter {
    /// TC1's identifier with only the PGN bits (EDP, DP, PF and, for PDU2, PS).
    pub id: u32,
    /// The PGN bits: `0x03FF_0000` for a PDU1 PGN (DA excluded), `0x03FF_FF00` for PDU2.
    pub mask: u32,
}

impl Tc1Filter {
    /// TC1's PGN from the codec's DBC.
    pub fn from_codec(codec: &Codec) -> Result<Tc1Filter, CodecError> {
        let m = codec.message(codec.message_id("TC1")?);
        let j = Id::from_raw(m.id);
        let mask = if j.is_pdu1() {
            0x03FF_0000
        } else {
            0x03FF_FF00
        };
        Ok(Tc1Filter {
            id: m.id & mask,
            mask,
        })
    }

    /// Is `f` one of the fast path's frames?
    pub fn matches(&self, f: &Frame) -> bool {
        f.is_extended() && f.is_data() && !f.is_fd() && f.id() & self.mask == self.id
    }

    /// The SocketCAN filter (`can_id`, `can_mask`) passing exactly [`Tc1Filter::matches`]
    /// frames: the EFF flag set, the RTR flag clear, the PGN bits equal.
    pub fn socketcan(&self) -> (u32, u32) {
        const EFF: u32 = 0x8000_0000;
        const RTR: u32 = 0x4000_0000;
        (self.id | EFF, self.mask | EFF | RTR)
    }
}

/// The address the gateway holds (or is claiming) on the vehicle bus, shared with the fast path's
/// thread: written by the core whenever its claim changes, read per TC1 frame. `None` while no
/// address is held (before the claim, after "cannot claim").
#[derive(Debug, Clone, Default)]
pub(crate) struct ClaimedAddress(Arc<AtomicU16>);

const NO_ADDRESS: u16 = 0x100;

impl ClaimedAddress {
    pub fn new() -> Self {
        ClaimedAddress(Arc::new(AtomicU16::new(NO_ADDRESS)))
    }
    pub fn set(&self, a: Option<u8>) {
        self.0
            .store(a.map_or(NO_ADDRESS, u16::from), Ordering::Relaxed);
    }
    pub fn get(&self) -> Option<u8> {
        u8::try_from(self.0.load(Ordering::Relaxed)).ok()
    }
}

/// Forwarded TC1 frames: at most [`TC1_BURST`] in a row, then one per [`TC1_MIN_INTERVAL`]
/// (twice the contract's 50 ms rate: a console sending on change as well as periodically fits).
pub(crate) const TC1_MIN_INTERVAL: Duration = Duration::from_millis(25);
/// See [`TC1_MIN_INTERVAL`].
pub(crate) const TC1_BURST: u32 = 2;

/// Why a TC1 from the console is not forwarded (beyond the receive and source checks).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Tc1Refusal {
    /// Not addressed to the address the gateway holds now (another DA, global, or no address held).
    WrongDestination { da: u8, ours: Option<u8> },
    /// More than the rate limit allows.
    RateLimited,
}

/// What the gateway does with a console's TC1, the same in the core and in the fast path: only
/// one addressed to the gateway's claimed address is forwarded, as the contract's identifier
/// (its priority and the gateway's configured address as DA on the private bus, the console's
/// SA, the data unchanged), rate-limited by a token bucket.
#[derive(Debug, Clone)]
pub(crate) struct Tc1Policy {
    /// The forwarded copy's identifier.
    id: u32,
    /// Accumulated allowance (µs of TC1_MIN_INTERVAL each frame costs), at most TC1_BURST frames.
    credit_us: u64,
    last: Option<Duration>,
}

impl Tc1Policy {
    /// `dbc_id`: TC1's identifier in the DBC (its priority is the normalised one); `gateway`: the
    /// configured address (the DA on the gearbox bus); `console`: the console's SA.
    pub fn new(dbc_id: u32, gateway: u8, console: u8) -> Tc1Policy {
        let j = Id::from_raw(dbc_id);
        let id = Id::new(j.priority(), j.pgn(), gateway, console)
            .map(Id::raw)
            .unwrap_or(dbc_id);
        Tc1Policy {
            id,
            credit_us: Self::full(),
            last: None,
        }
    }

    fn cost() -> u64 {
        TC1_MIN_INTERVAL.as_micros() as u64
    }
    fn full() -> u64 {
        Self::cost() * u64::from(TC1_BURST)
    }

    /// The frame to forward, or why not. `ours`: the address held now.
    pub fn decide(
        &mut self,
        now: Duration,
        frame: &Frame,
        ours: Option<u8>,
    ) -> Result<Frame, Tc1Refusal> {
        let da = Id::from_raw(frame.id()).da();
        if ours != Some(da) {
            return Err(Tc1Refusal::WrongDestination { da, ours });
        }
        if let Some(t) = self.last {
            let dt = now.saturating_sub(t).as_micros() as u64;
            self.credit_us = (self.credit_us + dt).min(Self::full());
        }
        self.last = Some(now.max(self.last.unwrap_or_default()));
        if self.credit_us < Self::cost() {
            return Err(Tc1Refusal::RateLimited);
        }
        self.credit_us -= Self::cost();
        Frame::new_extended(self.id, frame.data()).map_err(|_| Tc1Refusal::RateLimited)
    }
}

/// Counts of the fast path, shared between its thread and the main loop (relaxed atomics: each is
/// an independent tally).
#[derive(Debug, Default)]
pub(crate) struct Tc1Counters {
    pub rx_frames: AtomicU64,
    pub forwarded: AtomicU64,
    pub foreign_source: AtomicU64,
    pub wrong_destination: AtomicU64,
    pub rate_limited: AtomicU64,
    pub rx_unknown: AtomicU64,
    pub rx_not_data: AtomicU64,
    pub rx_wrong_length: AtomicU64,
    pub tx_not_allowed: AtomicU64,
    pub tx_wrong_length: AtomicU64,
    pub tx_out_of_limits: AtomicU64,
    pub tx_send_failed: AtomicU64,
    /// Frames lost by the fast path's receiver (reported by the bus).
    pub rx_overrun: AtomicU64,
    /// Frames the kernel dropped at the fast path's full socket receive queue (SO_RXQ_OVFL).
    pub rx_queue_overflow: AtomicU64,
    /// Forwarded frames that could not be written to the recording.
    pub record_write_errors: AtomicU64,
}

fn get(a: &AtomicU64) -> u64 {
    a.load(Ordering::Relaxed)
}

pub(crate) fn bump(a: &AtomicU64) {
    a.fetch_add(1, Ordering::Relaxed);
}

impl Tc1Counters {
    /// Add the fast path's counts to the core's: the run's counters as if the core had forwarded.
    pub(crate) fn add_to(&self, c: &mut Counters) {
        c.rx_frames += get(&self.rx_frames);
        c.tc1_forwarded += get(&self.forwarded);
        c.tx_frames += get(&self.forwarded);
        let d = &mut c.drops;
        d.tc1_foreign_source += get(&self.foreign_source);
        d.tc1_wrong_destination += get(&self.wrong_destination);
        d.tc1_rate_limited += get(&self.rate_limited);
        d.rx_unknown += get(&self.rx_unknown);
        d.rx_not_data += get(&self.rx_not_data);
        d.rx_wrong_length += get(&self.rx_wrong_length);
        d.tx_not_allowed += get(&self.tx_not_allowed);
        d.tx_wrong_length += get(&self.tx_wrong_length);
        d.tx_out_of_limits += get(&self.tx_out_of_limits);
        d.tx_send_failed += get(&self.tx_send_failed);
        d.rx_overrun += get(&self.rx_overrun);
        d.rx_queue_overflow += get(&self.rx_queue_overflow);
    }
    /// Forwarded frames not written to the recording.
    pub fn record_write_errors(&self) -> u64 {
        get(&self.record_write_errors)
    }
}

/// The fast path's decision: one vehicle-bus frame in, the frame to send on the gearbox bus or why
/// not. Pure: time is an argument, counters are atomics.
pub(crate) struct Tc1Forwarder {
    wire: Wire,
    gate: Gate,
    filter: Tc1Filter,
    console: u8,
    policy: Tc1Policy,
    to: ClaimedAddress,
    counters: Arc<Tc1Counters>,
}

impl Tc1Forwarder {
    /// The forwarder of a core with settings `s` over the wire layer `wire` (a clone of the core's:
    /// the same DBC messages and source-address pins); `to`: the core's claimed address
    /// ([`crate::daemon::gateway::core::GatewayCore::tc1_destination`]).
    pub fn new(s: &CoreSettings, wire: Wire, to: ClaimedAddress) -> Result<Tc1Forwarder, Tc1Drop> {
        let gate = Gate::new(&s.gate_config(), &wire.codec).map_err(Tc1Drop::Gate)?;
        let filter = Tc1Filter::from_codec(&wire.codec).map_err(Tc1Drop::Receive)?;
        let id = wire
            .codec
            .message_id("TC1")
            .map(|i| wire.codec.message(i).id)
            .map_err(Tc1Drop::Receive)?;
        Ok(Tc1Forwarder {
            wire,
            gate,
            filter,
            console: s.shift_console_sa,
            policy: Tc1Policy::new(id, s.address, s.shift_console_sa),
            to,
            counters: Arc::new(Tc1Counters::default()),
        })
    }

    /// The counters (shared: clone the `Arc` for the main loop).
    pub fn counters(&self) -> &Arc<Tc1Counters> {
        &self.counters
    }

    /// Which frames are the fast path's.
    pub fn filter(&self) -> Tc1Filter {
        self.filter
    }

    /// One frame received on the vehicle bus at `now`: the frame to send on the gearbox bus, or
    /// why it is not forwarded (counted, except [`Tc1Drop::NotTc1`]).
    pub fn forward(&mut self, now: Duration, frame: &Frame) -> Result<Frame, Tc1Drop> {
        if !self.filter.matches(frame) {
            return Err(Tc1Drop::NotTc1 { id: frame.id() });
        }
        let c = &*self.counters;
        bump(&c.rx_frames);
        match self.wire.receive_at(now, frame) {
            Ok(Some(Msg::Tc1(_))) => {}
            Ok(_) => return Err(Tc1Drop::NotTc1 { id: frame.id() }),
            Err(e) => {
                bump(match e.rx_fault() {
                    Some(RxFault::NotData) => &c.rx_not_data,
                    Some(RxFault::WrongLength) => &c.rx_wrong_length,
                    _ => &c.rx_unknown,
                });
                return Err(Tc1Drop::Receive(e));
            }
        }
        let sa = Id::from_raw(frame.id()).sa();
        if sa != self.console {
            bump(&c.foreign_source);
            return Err(Tc1Drop::ForeignSource {
                sa,
                console: self.console,
            });
        }
        let frame = match self.policy.decide(now, frame, self.to.get()) {
            Ok(f) => f,
            Err(Tc1Refusal::WrongDestination { da, ours }) => {
                bump(&c.wrong_destination);
                return Err(Tc1Drop::WrongDestination { da, ours });
            }
            Err(Tc1Refusal::RateLimited) => {
                bump(&c.rate_limited);
                return Err(Tc1Drop::RateLimited);
            }
        };
        // TC1 has no actuating signal: no permit needed
        match self
            .gate
            .check(&frame, Permit::deny("TC1 is not actuating"))
        {
            Ok(f) => {
                bump(&c.forwarded);
                Ok(f)
            }
            Err(e) => {
                bump(match e {
                    Rejection::WrongLength { .. } => &c.tx_wrong_length,
                    Rejection::OutOfLimits { .. } => &c.tx_out_of_limits,
                    _ => &c.tx_not_allowed,
                });
                Err(Tc1Drop::Gate(e))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::config::{load_with_env, GatewayConfig};
    use crate::testkit::tc1;

    fn config() -> GatewayConfig {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/gateway.toml");
        load_with_env(&p, Default::default()).unwrap()
    }

    /// The gateway holds 0x03.
    fn at_03() -> ClaimedAddress {
        let a = ClaimedAddress::new();
        a.set(Some(0x03));
        a
    }

    #[test]
    fn filter_is_tc1s_pgn_any_priority_da_and_sa() {
        let f = Tc1Filter::from_codec(&Codec::contract()).unwrap();
        // TC1 = PGN 0x0100 (PDU1): PF 0x01, DA and SA free.
        assert_eq!((f.id, f.mask), (0x0001_0000, 0x03FF_0000));
        assert_eq!(f.socketcan(), (0x8001_0000, 0xC3FF_0000));
        let ok = |id| Frame::new_extended(id, &[0; 8]).unwrap();
        assert!(f.matches(&ok(0x0C01_0305)));
        assert!(f.matches(&ok(0x1801_FF21)), "other priority, DA and SA");
        assert!(!f.matches(&ok(0x0C02_0305)), "PF 0x02");
        assert!(!f.matches(&ok(0x0D01_0305)), "data page set");
        assert!(!f.matches(&Frame::new_standard(0x105, &[0; 8]).unwrap()));
        assert!(!f.matches(&Frame::new_remote(0x0C01_0305, true, 8).unwrap()));
    }

    #[test]
    fn forwards_the_consoles_tc1_unchanged_and_counts() {
        let s = CoreSettings::from_config(&config());
        let mut fw = Tc1Forwarder::new(&s, Wire::contract(), at_03()).unwrap();
        let f = tc1(0x05, 3);
        assert_eq!(f.id(), 0x0C01_0305);
        assert_eq!(fw.forward(Duration::ZERO, &f), Ok(f));
        assert_eq!(fw.forward(Duration::from_millis(50), &f), Ok(f));
        let c = fw.counters();
        assert_eq!(c.forwarded.load(Ordering::Relaxed), 2);
        assert_eq!(c.rx_frames.load(Ordering::Relaxed), 2);
        let mut sum = Counters::default();
        c.add_to(&mut sum);
        assert_eq!((sum.tc1_forwarded, sum.tx_frames, sum.rx_frames), (2, 2, 2));
        assert_eq!(sum.drops.total(), 0);
    }

    #[test]
    fn foreign_source_wrong_length_and_other_frames_are_not_forwarded() {
        let s = CoreSettings::from_config(&config());
        let mut fw = Tc1Forwarder::new(&s, Wire::contract(), at_03()).unwrap();
        let t = Duration::ZERO;
        assert_eq!(
            fw.forward(t, &tc1(0x21, 3)),
            Err(Tc1Drop::ForeignSource {
                sa: 0x21,
                console: 0x05
            })
        );
        let short = Frame::new_extended(0x0C01_0305, &[0xFF; 5]).unwrap();
        assert!(matches!(
            fw.forward(t, &short),
            Err(Tc1Drop::Receive(CodecError::WrongLength { .. }))
        ));
        // ETC1 is not the fast path's: not counted at all.
        let etc1 = Frame::new_extended(0x0CF0_0203, &[0xFF; 8]).unwrap();
        assert_eq!(
            fw.forward(t, &etc1),
            Err(Tc1Drop::NotTc1 { id: 0x0CF0_0203 })
        );
        let mut sum = Counters::default();
        fw.counters().add_to(&mut sum);
        assert_eq!(sum.rx_frames, 2);
        assert_eq!(sum.tc1_forwarded, 0);
        assert_eq!(sum.drops.tc1_foreign_source, 1);
        assert_eq!(sum.drops.rx_wrong_length, 1);
        assert_eq!(sum.drops.total(), 2);
        // The error names what was wrong.
        let e = fw.forward(t, &tc1(0x21, 3)).unwrap_err().to_string();
        assert!(e.contains("0x21") && e.contains("0x05"), "{e}");
    }

    #[test]
    fn a_pinned_console_address_refuses_other_sources_like_the_core() {
        let mut cfg = config();
        cfg.j1939.shift_console_sa = Some(0x07);
        let s = CoreSettings::from_config(&cfg);
        let mut codec = Codec::contract();
        codec.pin_source("TC1", 0x07).unwrap();
        let mut fw = Tc1Forwarder::new(&s, Wire::new(codec).unwrap(), at_03()).unwrap();
        let f = tc1(0x07, 2);
        assert_eq!(
            fw.forward(Duration::ZERO, &f),
            Ok(f),
            "the TX gate allows SA 0x07"
        );
        assert!(matches!(
            fw.forward(Duration::ZERO, &tc1(0x05, 2)),
            Err(Tc1Drop::Receive(CodecError::UnknownFrame { .. }))
        ));
    }

    #[test]
    fn only_tc1_to_the_claimed_address_is_forwarded_as_the_contracts_id() {
        let s = CoreSettings::from_config(&config());
        let to = ClaimedAddress::new();
        let mut fw = Tc1Forwarder::new(&s, Wire::contract(), to.clone()).unwrap();
        let f = tc1(0x05, 3);
        // no address held (before the claim, or after "cannot claim"): nothing forwarded
        assert_eq!(
            fw.forward(Duration::ZERO, &f),
            Err(Tc1Drop::WrongDestination {
                da: 0x03,
                ours: None
            })
        );
        to.set(Some(0x81));
        assert!(matches!(
            fw.forward(Duration::from_millis(50), &f),
            Err(Tc1Drop::WrongDestination {
                da: 0x03,
                ours: Some(0x81)
            })
        ));
        // to 0x81 at priority 0: the contract's id on the gearbox bus
        let p0 = Frame::new_extended(0x0001_8105, f.data()).unwrap();
        let out = fw.forward(Duration::from_millis(100), &p0).unwrap();
        assert_eq!((out.id(), out.data()), (0x0C01_0305, f.data()));
        let e = fw
            .forward(Duration::from_millis(150), &f)
            .unwrap_err()
            .to_string();
        assert!(e.contains("0x03") && e.contains("0x81"), "{e}");
        let mut sum = Counters::default();
        fw.counters().add_to(&mut sum);
        assert_eq!((sum.tc1_forwarded, sum.drops.tc1_wrong_destination), (1, 3));
    }
}
