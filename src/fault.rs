//! Fault injection for the closed loop: a sans-IO [`FaultInjector`] that turns one frame into what a
//! faulty bus or node would deliver (dropped, delayed, duplicated, replayed, bit-flipped, wrong DLC,
//! spoofed source address, stuck or implausible sensor value), counting every fault it injects;
//! and [`FaultBus`], a [`Bus`] wrapper applying it to received frames.
//!
//! Seeded ([`crate::rng::Rng`]), time is an argument: runs are reproducible.

use crate::can::bus::{Bus, BusError, Received};
use crate::can::codec::stamp_tsc1;
use crate::can::frame::Frame;
use crate::can::j1939::Id;
use crate::rng::Rng;
use std::collections::VecDeque;
use std::time::Duration;

/// Errors of the fault layer.
#[derive(Debug, thiserror::Error)]
pub enum FaultError {
    #[error("fault probability {name} = {p} must be in [0, 1]")]
    Probability { name: &'static str, p: f64 },
}

/// The kinds of fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub enum FaultKind {
    /// The frame is lost.
    Drop,
    /// The frame arrives `delay` later (after frames sent after it).
    Delay,
    /// The frame arrives twice (same counter).
    Duplicate,
    /// An older frame (2–15 frames back, valid counter and checksum) is re-sent instead.
    Replay,
    /// One bit of bytes 0–7 is flipped (the checksum no longer matches, or by chance still does).
    BitFlip,
    /// One byte shorter than sent.
    WrongDlc,
    /// Same PGN and data from another source address, counter/checksum valid for the new id.
    SpoofSa,
    /// The sensor payload freezes at an earlier value (counter/checksum still advance).
    Stuck,
    /// The 16-bit value at the configured offset becomes implausible (counter/checksum valid).
    Implausible,
}

/// All kinds, in counter order.
pub const KINDS: [FaultKind; 9] = [
    FaultKind::Drop,
    FaultKind::Delay,
    FaultKind::Duplicate,
    FaultKind::Replay,
    FaultKind::BitFlip,
    FaultKind::WrongDlc,
    FaultKind::SpoofSa,
    FaultKind::Stuck,
    FaultKind::Implausible,
];

impl FaultKind {
    fn index(self) -> usize {
        KINDS.iter().position(|k| *k == self).unwrap_or(0)
    }
}

/// Injected-fault counters, per kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultCounts(pub [u64; 9]);

impl FaultCounts {
    /// Faults of one kind.
    pub fn get(&self, k: FaultKind) -> u64 {
        self.0[k.index()]
    }
    /// All faults.
    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }
}

/// Random fault configuration: each frame gets at most one fault, kind `k` with probability `p[k]`.
#[derive(Debug, Clone)]
pub struct FaultConfig {
    pub p: [f64; 9],
    /// Delay of [`FaultKind::Delay`].
    pub delay: Duration,
    /// Source address used by [`FaultKind::SpoofSa`].
    pub spoof_sa: u8,
    /// Byte offset and raw little-endian value written by [`FaultKind::Implausible`].
    pub implausible: (usize, u16),
}

impl FaultConfig {
    /// No random faults (scripted use through [`FaultInjector::inject`]).
    pub fn none() -> FaultConfig {
        FaultConfig {
            p: [0.0; 9],
            delay: Duration::from_millis(25),
            spoof_sa: 0x81,
            implausible: (0, 0xFA00),
        }
    }
    /// Set the probability of one kind.
    pub fn with(mut self, k: FaultKind, p: f64) -> Result<FaultConfig, FaultError> {
        if !(0.0..=1.0).contains(&p) {
            return Err(FaultError::Probability { name: "p", p });
        }
        self.p[k.index()] = p;
        let total: f64 = self.p.iter().sum();
        if total > 1.0 + 1e-12 {
            return Err(FaultError::Probability {
                name: "sum of all kinds",
                p: total,
            });
        }
        Ok(self)
    }
}

/// Sans-IO fault injector for one stream of frames.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    rng: Rng,
    cfg: FaultConfig,
    pending: Vec<(Duration, Frame)>,
    history: VecDeque<Frame>,
    stuck: Option<Frame>,
    counts: FaultCounts,
    undetectable_flips: u64,
}

impl FaultInjector {
    /// Injector with its own seeded generator.
    pub fn new(seed: u64, cfg: FaultConfig) -> FaultInjector {
        FaultInjector {
            rng: Rng::new(seed),
            cfg,
            pending: Vec::new(),
            history: VecDeque::with_capacity(16),
            stuck: None,
            counts: FaultCounts::default(),
            undetectable_flips: 0,
        }
    }

    /// Counters of injected faults.
    pub fn counts(&self) -> FaultCounts {
        self.counts
    }

    /// Bit flips whose frame still had a valid TSC1 checksum (the contract's 3-bit checksum cannot
    /// catch every flip); such a frame is indistinguishable from a valid one.
    pub fn undetectable_flips(&self) -> u64 {
        self.undetectable_flips
    }

    /// Replace the random configuration.
    pub fn set_config(&mut self, cfg: FaultConfig) {
        self.cfg = cfg;
    }

    /// Frames held back by [`FaultKind::Delay`].
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Pick a fault for the next frame from the configured probabilities.
    pub fn pick(&mut self) -> Option<FaultKind> {
        let u = self.rng.uniform();
        let mut acc = 0.0;
        for k in KINDS {
            acc += self.cfg.p[k.index()];
            if u < acc {
                return Some(k);
            }
        }
        None
    }

    /// Deliver `frame` sent at `now` with a random fault (or none) into `out`, after releasing
    /// delayed frames that are due. Returns the fault applied.
    pub fn apply(
        &mut self,
        now: Duration,
        frame: &Frame,
        out: &mut Vec<Frame>,
    ) -> Option<FaultKind> {
        let k = self.pick();
        self.inject(now, frame, k, out);
        k
    }

    /// Release delayed frames due at `now` into `out`.
    pub fn release(&mut self, now: Duration, out: &mut Vec<Frame>) {
        let mut i = 0;
        while i < self.pending.len() {
            if self.pending[i].0 <= now {
                out.push(self.pending.remove(i).1);
            } else {
                i += 1;
            }
        }
    }

    fn restamp(frame: &Frame, data: &[u8]) -> Frame {
        let counter = frame.data().get(7).map_or(0, |b| b & 0xF);
        match frame.with_data(data) {
            Ok(f) if f.len() == 8 => stamp_tsc1(&f, counter),
            Ok(f) => f,
            Err(_) => *frame,
        }
    }

    /// Deliver `frame` with fault `kind` (`None` = unchanged) into `out`.
    pub fn inject(
        &mut self,
        now: Duration,
        frame: &Frame,
        kind: Option<FaultKind>,
        out: &mut Vec<Frame>,
    ) {
        self.release(now, out);
        if let Some(k) = kind {
            self.counts.0[k.index()] += 1;
        }
        match kind {
            None => out.push(*frame),
            Some(FaultKind::Drop) => {}
            Some(FaultKind::Delay) => self.pending.push((now + self.cfg.delay, *frame)),
            Some(FaultKind::Duplicate) => {
                out.push(*frame);
                out.push(*frame);
            }
            Some(FaultKind::Replay) => {
                let n = self.history.len();
                let back = 2 + (self.rng.next_u64() % 14) as usize;
                match n.checked_sub(back) {
                    Some(i) => out.push(self.history[i]),
                    // Not enough history yet: replay the oldest we have (or the frame itself twice).
                    None => out.push(self.history.front().copied().unwrap_or(*frame)),
                }
            }
            Some(FaultKind::BitFlip) => {
                let mut d = [0u8; 64];
                let len = frame.len();
                d[..len].copy_from_slice(frame.data());
                let nbits = (len.min(8) * 8).max(1) as u64;
                let bit = (self.rng.next_u64() % nbits) as usize;
                if len > 0 {
                    d[bit / 8] ^= 1 << (bit % 8);
                }
                let f = frame.with_data(&d[..len]).unwrap_or(*frame);
                if len == 8 && stamp_tsc1(&f, f.data()[7] & 0xF) == f {
                    self.undetectable_flips += 1;
                }
                out.push(f);
            }
            Some(FaultKind::WrongDlc) => {
                let len = frame.len();
                let f = frame
                    .with_data(&frame.data()[..len.saturating_sub(1)])
                    .unwrap_or(*frame);
                out.push(f);
            }
            Some(FaultKind::SpoofSa) => {
                let id = Id::from_raw(frame.id()).with_sa(self.cfg.spoof_sa).raw();
                match Frame::new_extended(id, frame.data()) {
                    Ok(f) => out.push(Self::restamp(&f, frame.data())),
                    Err(_) => out.push(*frame),
                }
            }
            Some(FaultKind::Stuck) => {
                let s = *self.stuck.get_or_insert(*frame);
                let mut d = [0u8; 8];
                let n = s.len().min(8).min(frame.len());
                d[..n].copy_from_slice(&s.data()[..n]);
                out.push(Self::restamp(frame, &d[..frame.len().min(8)]));
            }
            Some(FaultKind::Implausible) => {
                let (off, raw) = self.cfg.implausible;
                let mut d = [0u8; 8];
                let len = frame.len().min(8);
                d[..len].copy_from_slice(&frame.data()[..len]);
                if off + 2 <= len {
                    d[off..off + 2].copy_from_slice(&raw.to_le_bytes());
                }
                out.push(Self::restamp(frame, &d[..len]));
            }
        }
        if kind != Some(FaultKind::Stuck) {
            self.stuck = None;
        }
        if self.history.len() == 16 {
            self.history.pop_front();
        }
        self.history.push_back(*frame);
    }
}

/// A [`Bus`] whose received frames pass through a [`FaultInjector`] (sent frames are untouched).
/// Delayed frames are delivered with the next frame received after they are due.
pub struct FaultBus<B> {
    inner: B,
    inj: FaultInjector,
    ready: VecDeque<Received>,
    scratch: Vec<Frame>,
}

impl<B: Bus> FaultBus<B> {
    /// Wrap `inner`.
    pub fn new(inner: B, inj: FaultInjector) -> FaultBus<B> {
        FaultBus {
            inner,
            inj,
            ready: VecDeque::new(),
            scratch: Vec::new(),
        }
    }
    /// The injector (counters, reconfiguration).
    pub fn injector(&mut self) -> &mut FaultInjector {
        &mut self.inj
    }
}

impl<B: Bus> Bus for FaultBus<B> {
    async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.inner.send(frame).await
    }

    async fn recv(&mut self) -> Result<Received, BusError> {
        loop {
            if let Some(r) = self.ready.pop_front() {
                return Ok(r);
            }
            let r = self.inner.recv().await?;
            self.scratch.clear();
            let mut out = std::mem::take(&mut self.scratch);
            self.inj.apply(r.t, &r.frame, &mut out);
            for f in out.drain(..) {
                self.ready.push_back(Received { frame: f, t: r.t });
            }
            self.scratch = out;
        }
    }

    fn name(&self) -> &str {
        self.inner.name()
    }
}
