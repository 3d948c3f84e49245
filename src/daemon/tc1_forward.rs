//! The TC1 fast path's decision, sans IO: is one frame received on the vehicle bus a TC1 to forward
//! to the gearbox bus, and if so, the frame the TX gate lets out.
//!
//! The gateway forwards TC1 (the shift console's gear request) as it arrives. In the core
//! ([`super::gateway::GatewayCore`]) that waits behind the tokio loop's wake-up; the fast path
//! (`daemon::tc1_path`) forwards on a dedicated thread with blocking sockets instead, and this is
//! its decision. It gives every frame the same verdict as the core: the receive checks of the
//! codec (unknown/pinned source, not data, wrong length), the shift-console source address check
//! (`tc1_foreign_source`), and the TX gate's allowlist and length check ([`dogsync_can::gate::Gate`],
//! built from the same [`CoreSettings::gate_config`]). Counting goes to shared atomic
//! [`Tc1Counters`], which the main loop adds to the core's counters for its statistics and summary.
//!
//! Which frames belong to the fast path is [`Tc1Filter`]: every classic 29-bit data frame with
//! TC1's PGN (any priority, DA and SA). The fast path's socket receives exactly those (kernel
//! filter), the main loop's sockets everything else (the inverted filter, on both buses: the
//! fast path's forwarded copies on the gearbox bus are our own frames, which the main gearbox
//! socket would otherwise receive), and a core with `CoreSettings::forward_tc1 == false` ignores
//! them, so each frame is handled (and counted) once. A consequence: a TC1 that someone else puts
//! on the gearbox bus is not counted as `rx_wrong_bus` while the fast path runs.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use dogsync_can::codec::CodecError;
use dogsync_can::frame::Frame;
use dogsync_can::gate::{Gate, Rejection};
use dogsync_can::j1939::Id;
use dogsync_can::Codec;

use super::gateway::{CoreSettings, Counters};
use dogsync_can::wire::{Msg, Wire};

/// Why a frame is not forwarded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Tc1Drop {
    /// Not a TC1-PGN frame: not the fast path's (the main loop handles it; not counted here).
    #[error("frame 0x{id:X} is not a TC1 frame")]
    NotTc1 { id: u32 },
    /// The codec refused it on receive (unknown or pinned source, not data, wrong length).
    #[error("TC1 refused on receive: {0}")]
    Receive(CodecError),
    /// From another source address than the shift console's.
    #[error("TC1 from source address 0x{sa:02X}, not the shift console's 0x{console:02X}")]
    ForeignSource { sa: u8, console: u8 },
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

/// Counts of the fast path, shared between its thread and the main loop (relaxed atomics: each is
/// an independent tally).
#[derive(Debug, Default)]
pub struct Tc1Counters {
    pub rx_frames: AtomicU64,
    pub forwarded: AtomicU64,
    pub foreign_source: AtomicU64,
    pub rx_unknown: AtomicU64,
    pub rx_not_data: AtomicU64,
    pub rx_wrong_length: AtomicU64,
    pub tx_not_allowed: AtomicU64,
    pub tx_wrong_length: AtomicU64,
    pub tx_out_of_limits: AtomicU64,
    pub tx_send_failed: AtomicU64,
    /// Frames lost by the fast path's receiver (reported by the bus).
    pub rx_overrun: AtomicU64,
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
    pub fn add_to(&self, c: &mut Counters) {
        c.rx_frames += get(&self.rx_frames);
        c.tc1_forwarded += get(&self.forwarded);
        c.tx_frames += get(&self.forwarded);
        let d = &mut c.drops;
        d.tc1_foreign_source += get(&self.foreign_source);
        d.rx_unknown += get(&self.rx_unknown);
        d.rx_not_data += get(&self.rx_not_data);
        d.rx_wrong_length += get(&self.rx_wrong_length);
        d.tx_not_allowed += get(&self.tx_not_allowed);
        d.tx_wrong_length += get(&self.tx_wrong_length);
        d.tx_out_of_limits += get(&self.tx_out_of_limits);
        d.tx_send_failed += get(&self.tx_send_failed);
        d.rx_overrun += get(&self.rx_overrun);
    }
    /// Forwarded frames not written to the recording.
    pub fn record_write_errors(&self) -> u64 {
        get(&self.record_write_errors)
    }
}

/// The fast path's decision: one vehicle-bus frame in, the frame to send on the gearbox bus or why
/// not. Pure: time is an argument, counters are atomics.
pub struct Tc1Forwarder {
    wire: Wire,
    gate: Gate,
    filter: Tc1Filter,
    console: u8,
    counters: Arc<Tc1Counters>,
}

impl Tc1Forwarder {
    /// The forwarder of a core with settings `s` over the wire layer `wire` (a clone of the core's:
    /// the same DBC messages and source-address pins).
    pub fn new(s: &CoreSettings, wire: Wire) -> Result<Tc1Forwarder, Tc1Drop> {
        let gate = Gate::new(&s.gate_config(), &wire.codec).map_err(Tc1Drop::Gate)?;
        let filter = Tc1Filter::from_codec(&wire.codec).map_err(Tc1Drop::Receive)?;
        Ok(Tc1Forwarder {
            wire,
            gate,
            filter,
            console: s.shift_console_sa,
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
                bump(match e {
                    CodecError::NotData { .. } => &c.rx_not_data,
                    CodecError::WrongLength { .. } => &c.rx_wrong_length,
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
        match self.gate.check(now, frame) {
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
    use crate::daemon::gateway::{GatewayCore, Outbox, Side};
    use dogsync_base::rng::Rng;
    use dogsync_can::wire::Tc1;
    use dogsync_sync::{Controller, SyncInputs, SyncOutputs};

    struct Idle;
    impl Controller for Idle {
        fn name(&self) -> &'static str {
            "idle"
        }
        fn step(&mut self, _now_s: f64, _inp: &SyncInputs) -> SyncOutputs {
            SyncOutputs::default()
        }
    }

    fn config() -> GatewayConfig {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/gateway.toml");
        load_with_env(&p, Default::default()).unwrap()
    }

    fn tc1(sa: u8, gear: i16) -> Frame {
        Wire::contract()
            .encode_tc1(
                sa,
                &Tc1 {
                    requested_gear: Some(gear),
                },
            )
            .unwrap()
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
        let mut fw = Tc1Forwarder::new(&s, Wire::contract()).unwrap();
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
        let mut fw = Tc1Forwarder::new(&s, Wire::contract()).unwrap();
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
        let mut fw = Tc1Forwarder::new(&s, Wire::new(codec).unwrap()).unwrap();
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

    /// The fast path and the core give every frame the same verdict: for random TC1-PGN frames
    /// (random priority, DA, SA, length, payload; RTR), the forwarder's counters equal the core's
    /// TC1 counts and what it forwards equals the core's forwarded frames.
    #[test]
    fn same_verdicts_and_counts_as_the_core_on_random_frames() {
        let cfg = config();
        let s = CoreSettings::from_config(&cfg);
        let mut fw = Tc1Forwarder::new(&s, Wire::contract()).unwrap();
        let mut core = GatewayCore::new(s.clone(), Wire::contract(), Box::new(Idle)).unwrap();
        let mut rng = Rng::new(7);
        let mut pick = |n: u32| (rng.uniform() * n as f64) as u32 % n;
        let mut out = Outbox::new();
        let mut forwarded = Vec::new();
        let mut core_fwd = Vec::new();
        for k in 0..4000u64 {
            let now = Duration::from_millis(k);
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
            c.tc1_forwarded > 500 && c.drops.tc1_foreign_source > 500,
            "{c:?}"
        );
        assert!(
            c.drops.rx_wrong_length > 100 && c.drops.rx_not_data > 50,
            "{c:?}"
        );
        // The RTR frames are not the fast path's (the main loop's socket gets them).
        let not_data = c.drops.rx_not_data;
        assert_eq!(sum.drops.rx_not_data, 0);
        assert_eq!(sum.rx_frames, c.rx_frames - not_data);
        assert_eq!(sum.tc1_forwarded, c.tc1_forwarded);
        assert_eq!(sum.tx_frames, c.tx_frames);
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
