//! Fault injection for the closed loop: a sans-IO [`FaultInjector`] that turns one frame into what a
//! faulty bus or node would deliver (dropped, delayed, duplicated, replayed, bit-flipped, wrong DLC,
//! spoofed source address, stuck or implausible sensor value), counting every fault it injects;
//! and [`FaultBus`], a [`Bus`] wrapper applying it to received frames.
//!
//! Seeded ([`dogsync_base::rng::Rng`]), time is an argument: runs are reproducible.

use crate::bus::{Bus, BusError, Received};
use crate::codec::stamp_tsc1;
use crate::frame::Frame;
use crate::j1939::Id;
use dogsync_base::rng::Rng;
use std::collections::VecDeque;
use std::time::Duration;

/// Errors of the fault layer.
#[derive(Debug, thiserror::Error)]
pub enum FaultError {
    /// A fault probability outside [0, 1].
    #[error("fault probability {name} = {p} must be in [0, 1]")]
    Probability {
        /// Which probability.
        name: &'static str,
        /// Its value.
        p: f64,
    },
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
    /// Probability of each [`FaultKind`], in declaration order; their sum at most 1.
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

    /// When the earliest delayed frame is due.
    pub fn next_due(&self) -> Option<Duration> {
        self.pending.iter().map(|(t, _)| *t).min()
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

/// One frame as a [`FaultBus`] delivered it to its reader.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Delivered {
    /// When the reader got it: time since the bus's start instant (tokio clock).
    pub t: Duration,
    /// The frame as delivered.
    pub frame: Frame,
    /// The fault that produced this frame (`None`: the original, unchanged; the first copy of a
    /// [`FaultKind::Duplicate`] is the original, the second is tagged `Duplicate`; a frame
    /// released after [`FaultKind::Delay`] is tagged `Delay`).
    pub fault: Option<FaultKind>,
}

/// Scripted fault of one frame by its time (since the start) and content: `Some(kind)` overrides
/// the injector's random pick (`Some(None)`: deliver unchanged), `None` leaves the pick to it.
pub type Script = Box<dyn FnMut(Duration, &Frame) -> Option<Option<FaultKind>> + Send>;

/// The state a test shares with the [`FaultBus`]es it created (behind [`FaultHandle`]): the
/// injector, which frames it may touch, a script, the interface state, and the delivery log.
pub struct FaultControl {
    /// The random fault injector.
    pub injector: FaultInjector,
    /// Identifiers whose frames get faults; the others pass unchanged (empty: every frame).
    pub ids: Vec<u32>,
    /// A script that overrides the injector per frame.
    pub script: Option<Script>,
    /// The interface is down: received frames are lost (counted in `lost_down`) and sends fail
    /// with `ENETDOWN`, as on a SocketCAN interface that was set down.
    pub down: bool,
    /// Frames lost while the interface was down.
    pub lost_down: u64,
    /// Every frame delivered to the reader, in order.
    pub log: Vec<Delivered>,
}

/// Shared handle of a [`FaultControl`].
pub type FaultHandle = std::sync::Arc<std::sync::Mutex<FaultControl>>;

impl FaultControl {
    /// Control with `injector`, faults on every identifier, no script, interface up.
    pub fn new(injector: FaultInjector) -> FaultControl {
        FaultControl {
            injector,
            ids: Vec::new(),
            script: None,
            down: false,
            lost_down: 0,
            log: Vec::new(),
        }
    }
    /// Faults only on frames with these identifiers.
    pub fn only(mut self, ids: &[u32]) -> FaultControl {
        self.ids = ids.to_vec();
        self
    }
    /// With a script.
    pub fn scripted(mut self, script: Script) -> FaultControl {
        self.script = Some(script);
        self
    }
    /// The shared handle.
    pub fn handle(self) -> FaultHandle {
        std::sync::Arc::new(std::sync::Mutex::new(self))
    }
}

/// A [`Bus`] whose received frames pass through the [`FaultInjector`] of a shared
/// [`FaultControl`] (sent frames are untouched, but fail while the interface is down). Time is
/// the tokio clock since `t0` (exact under paused time); a delayed frame is delivered when it is
/// due. Several buses may share one control (a reopened interface, a restarted daemon).
pub struct FaultBus<B> {
    inner: B,
    ctl: FaultHandle,
    t0: tokio::time::Instant,
    /// Delivered frames not yet taken by the reader, with their fault.
    ready: VecDeque<(Received, Option<FaultKind>)>,
    scratch: Vec<Frame>,
}

impl<B: Bus> FaultBus<B> {
    /// Wrap `inner`; `t0` is the instant the delivery times count from.
    pub fn new(inner: B, ctl: FaultHandle, t0: tokio::time::Instant) -> FaultBus<B> {
        FaultBus {
            inner,
            ctl,
            t0,
            ready: VecDeque::new(),
            scratch: Vec::new(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, FaultControl> {
        self.ctl.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Move what the injector produced at `now` (tagged per output) to the ready queue and log.
    fn deliver(&mut self, now: Duration, t: Duration, received: Option<Frame>) {
        let mut out = std::mem::take(&mut self.scratch);
        out.clear();
        let mut tags: Vec<Option<FaultKind>> = Vec::new();
        {
            let mut c = self.lock();
            c.injector.release(now, &mut out);
            tags.resize(out.len(), Some(FaultKind::Delay));
            if let Some(f) = received {
                let eligible = c.ids.is_empty() || c.ids.contains(&f.id());
                let kind = if !eligible {
                    None
                } else {
                    let scripted = c.script.as_mut().and_then(|s| s(now, &f));
                    match scripted {
                        Some(k) => k,
                        None => c.injector.pick(),
                    }
                };
                let first = out.len();
                if eligible {
                    c.injector.inject(now, &f, kind, &mut out);
                } else {
                    out.push(f);
                }
                for j in first..out.len() {
                    let tag = match kind {
                        Some(FaultKind::Duplicate) if j == first => None,
                        k => k,
                    };
                    tags.push(tag);
                }
            }
        }
        for (f, tag) in out.drain(..).zip(tags) {
            self.ready.push_back((Received { frame: f, t }, tag));
        }
        self.scratch = out;
    }
}

impl<B: Bus> Bus for FaultBus<B> {
    async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        if self.lock().down {
            return Err(BusError::Io {
                iface: self.inner.name().to_string(),
                source: std::io::Error::from_raw_os_error(libc::ENETDOWN),
            });
        }
        self.inner.send(frame).await
    }

    async fn recv(&mut self) -> Result<Received, BusError> {
        loop {
            if let Some((r, fault)) = self.ready.pop_front() {
                // Logged when the reader takes it: the log is exactly what the reader got.
                let t = self.t0.elapsed();
                self.lock().log.push(Delivered {
                    t,
                    frame: r.frame,
                    fault,
                });
                return Ok(r);
            }
            let due = self.lock().injector.next_due();
            // Cancel-safe: the inner recv is, and nothing changes before it returns.
            let got = match due {
                Some(d) => tokio::select! {
                    r = self.inner.recv() => Some(r?),
                    _ = tokio::time::sleep_until(self.t0 + d) => None,
                },
                None => Some(self.inner.recv().await?),
            };
            let now = self.t0.elapsed();
            match got {
                Some(r) => {
                    let lost = {
                        let mut c = self.lock();
                        if c.down {
                            c.lost_down += 1;
                        }
                        c.down
                    };
                    if !lost {
                        self.deliver(now, r.t, Some(r.frame));
                    }
                }
                None => self.deliver(now, crate::bus::now_since_epoch(), None),
            }
        }
    }

    fn name(&self) -> &str {
        self.inner.name()
    }
}
