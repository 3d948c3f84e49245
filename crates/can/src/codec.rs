//! DBC-driven codec: matches frames to messages (J1939 messages on PGN regardless of source address
//! unless pinned), decodes/encodes signals by the precomputed layouts of [`super::dbc`], fills the
//! TSC1-style counter and checksum on encode and checks them on receive (wrong checksum, repeated
//! counter or a counter outside the replay window → dropped and counted, per message).
//!
//! Replay window (J1939-71 TSC1 style 4-bit counter, [`CounterWindow`]): a counter equal to the last
//! accepted one is "repeated"; otherwise a frame is accepted only as forward progress: its counter
//! 1…`max_step` ahead (mod 16) of the last accepted one and — with time ([`Codec::receive_at`]) —
//! a step of s > 1 (s − 1 frames lost) only when at least (s − 1)·`period_ms` + `period_ms`/2 have
//! passed since the last accepted frame. So a frame replayed 1…15 transmissions after its original,
//! in place of or next to the real one, is rejected ("out of window").
//!
//! After a silence — no accepted frame for more than `resync_after_ms` — even a counter 1…`max_step`
//! ahead is not accepted by itself: the receiver resynchronises by `resync_frames` consecutive
//! frames first (below), so a lone old frame 1–3 counts ahead cannot be the first input accepted
//! after an outage. (The daemons date frames by their arrival, so frames that waited in a socket
//! queue while the receiving process stalled are no silence.)
//!
//! Resynchronisation (a restarted sender, more than `max_step − 1` frames lost): with time, only
//! after a silence and then only by `resync_frames` consecutive frames (+1 each) that arrived after
//! the silence, so a replay cannot resynchronise the receiver while the real sender is alive, and a
//! lone replayed frame outside the window cannot be the first one accepted after an outage. Without time (offline tools), `resync_frames`
//! consecutive out-of-window frames resynchronise. Every rejection is counted (`out_of_window`,
//! `repeated_counter`), every resynchronisation too (`resyncs`).
//!
//! What a 4-bit counter cannot see: the frame sent exactly 16 transmissions before the expected
//! one carries the expected counter (the real frame is then rejected as repeated); without time,
//! `resync_frames` consecutive old frames look like a restarted sender.
//!
//! Plain struct, no I/O: `decode(&self, &Frame)` is pure; `encode` and `receive` update counters;
//! time is an argument (`receive_at`), never read.

use super::dbc::{self, MessageDef, Role, SignalDef};
use super::frame::Frame;
use super::j1939::{tsc1_checksum, Id};
use std::path::Path;

/// Why a value cannot be put into a signal of an encoded frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValueError {
    /// `None` given for a signal without a not-available pattern.
    #[error("has no not-available value")]
    NoNotAvailable,
    /// The value does not encode into the signal.
    #[error(transparent)]
    Encode(#[from] dbc::EncodeError),
    /// The encoded bytes do not make a valid frame.
    #[error(transparent)]
    Frame(#[from] super::frame::FrameError),
}

/// Codec errors: unknown frames, wrong lengths, bad values, failed protection checks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    /// No DBC message has this frame's identifier.
    #[error("no DBC message matches frame id 0x{id:X}{}", if *.extended { " (29-bit)" } else { " (11-bit)" })]
    UnknownFrame {
        /// The frame's identifier.
        id: u32,
        /// Whether it is 29-bit.
        extended: bool,
    },
    /// A remote request or error frame where a data frame is expected.
    #[error("frame 0x{id:X} is a remote request or error frame, not data")]
    NotData {
        /// The frame's identifier.
        id: u32,
    },
    /// The frame's length differs from the message's DBC length.
    #[error("{message} expects {expected} data bytes, frame 0x{id:X} has {got}")]
    WrongLength {
        /// The message's DBC name.
        message: String,
        /// The frame's identifier.
        id: u32,
        /// Data bytes the DBC gives.
        expected: u8,
        /// Data bytes the frame has.
        got: usize,
    },
    /// The TSC1-style checksum does not match the frame.
    #[error("{message}: wrong checksum {got} (expected {expected}) in frame 0x{id:X}")]
    BadChecksum {
        /// The message's DBC name.
        message: String,
        /// The frame's identifier.
        id: u32,
        /// Checksum in the frame.
        got: u8,
        /// Checksum computed from the frame.
        expected: u8,
    },
    /// The rolling counter repeats the last accepted one.
    #[error("{message}: repeated counter {counter} in frame 0x{id:X}")]
    RepeatedCounter {
        /// The message's DBC name.
        message: String,
        /// The frame's identifier.
        id: u32,
        /// The repeated counter.
        counter: u8,
    },
    /// The rolling counter is outside the replay window.
    #[error("{message}: counter {counter} after the last accepted {last} (step {step}) {why}, frame 0x{id:X}")]
    CounterOutOfWindow {
        /// The message's DBC name.
        message: String,
        /// The frame's identifier.
        id: u32,
        /// Counter in the frame.
        counter: u8,
        /// Last accepted counter.
        last: u8,
        /// Step from the last accepted counter (mod 16).
        step: u8,
        /// Which window rule it breaks.
        why: WindowViolation,
    },
    /// A multiplexor value that selects no signal.
    #[error("{message}: multiplexor {signal} = {value} selects no signal (frame 0x{id:X})")]
    UnknownMux {
        /// The message's DBC name.
        message: String,
        /// The frame's identifier.
        id: u32,
        /// The multiplexor signal.
        signal: String,
        /// Its raw value.
        value: u64,
    },
    /// No message of this name in the loaded DBC files.
    #[error("no message named {0} in the loaded DBC files")]
    UnknownMessage(String),
    /// The message has no signal of this name.
    #[error("message {message} has no signal named {signal}")]
    UnknownSignal {
        /// The message's DBC name.
        message: String,
        /// The signal asked for.
        signal: String,
    },
    /// A value cannot be encoded in the signal (not finite, out of range, not representable).
    #[error("message {message} signal {signal}: {reason}")]
    BadValue {
        /// The message's DBC name.
        message: String,
        /// The signal.
        signal: String,
        /// Why the value does not fit.
        reason: ValueError,
    },
    /// A checksum was given to encode; the codec computes it.
    #[error("message {message}: the checksum is computed by the codec and cannot be given")]
    ChecksumGiven {
        /// The message's DBC name.
        message: String,
    },
    /// Two messages of the loaded DBC files collide.
    #[error("message {a} and {b} both match {what}")]
    Duplicate {
        /// The first (message, or message and signal).
        a: String,
        /// The second.
        b: String,
        /// What both have (a name, an identifier).
        what: String,
    },
}

/// The kind of fault a received frame has: why [`Codec::receive`] (or [`Codec::decode`]) refused
/// it. Receivers count their dropped frames by it ([`CodecError::rx_fault`]), one counter a kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RxFault {
    /// No DBC message has the frame's identifier ([`CodecError::UnknownFrame`]).
    UnknownFrame,
    /// A remote request or error frame ([`CodecError::NotData`]).
    NotData,
    /// A data length other than the message's DBC length ([`CodecError::WrongLength`]).
    WrongLength,
    /// The TSC1-style checksum does not match ([`CodecError::BadChecksum`]).
    BadChecksum,
    /// The rolling counter repeats the last accepted one ([`CodecError::RepeatedCounter`]).
    RepeatedCounter,
    /// The rolling counter is outside the replay window ([`CodecError::CounterOutOfWindow`]).
    CounterOutOfWindow,
    /// A multiplexor value that selects no signal ([`CodecError::UnknownMux`]).
    UnknownMux,
}

impl CodecError {
    /// The receive fault this error reports; `None` for the errors of loading DBC files and of
    /// encoding, which receiving a frame never returns.
    pub fn rx_fault(&self) -> Option<RxFault> {
        Some(match self {
            Self::UnknownFrame { .. } => RxFault::UnknownFrame,
            Self::NotData { .. } => RxFault::NotData,
            Self::WrongLength { .. } => RxFault::WrongLength,
            Self::BadChecksum { .. } => RxFault::BadChecksum,
            Self::RepeatedCounter { .. } => RxFault::RepeatedCounter,
            Self::CounterOutOfWindow { .. } => RxFault::CounterOutOfWindow,
            Self::UnknownMux { .. } => RxFault::UnknownMux,
            Self::UnknownMessage(_)
            | Self::UnknownSignal { .. }
            | Self::BadValue { .. }
            | Self::ChecksumGiven { .. }
            | Self::Duplicate { .. } => return None,
        })
    }
}

/// Index of a message in a [`Codec`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MsgId(pub u16);

/// A (message, signal) pair resolved once for fast access by index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SigRef {
    /// The message.
    pub msg: MsgId,
    /// Index of the signal within the message.
    pub sig: u16,
}

/// Per-message receive statistics. Every received frame of the message is counted exactly once in
/// `accepted`, `bad_checksum`, `repeated_counter`, `out_of_window` or `wrong_length`; `resyncs`
/// counts the accepted frames that restarted the counter sequence.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RxStats {
    /// Frames accepted.
    pub accepted: u64,
    /// Frames with a wrong checksum.
    pub bad_checksum: u64,
    /// Frames repeating the last accepted counter.
    pub repeated_counter: u64,
    /// Frames with the wrong length.
    pub wrong_length: u64,
    /// Counter neither repeated nor 1…`max_step` ahead: replayed, or out of order.
    pub out_of_window: u64,
    /// Accepted frames that resynchronised the sequence (a jump confirmed or after a silence).
    pub resyncs: u64,
    /// Frames that never arrived, inferred from accepted counters 2…`max_step` ahead of the last:
    /// step − 1 skipped counter values less the damaged frames (bad checksum, wrong length)
    /// received in between (lost on the bus or in a queue). Not a rejection: nothing was received.
    /// A resynchronising jump says nothing about how many were lost and is not counted.
    pub missed: u64,
}

impl RxStats {
    /// Frames rejected for any reason.
    pub fn rejected(&self) -> u64 {
        self.bad_checksum + self.repeated_counter + self.wrong_length + self.out_of_window
    }
}

/// Why a counter is outside the replay window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WindowViolation {
    /// More than `max_step` ahead.
    Ahead {
        /// Largest step the window accepts.
        max_step: u8,
    },
    /// A step of s > 1 sooner than (s − 1) periods + half a period after the last accepted frame.
    Early {
        /// Time since the last accepted frame (ms).
        elapsed_ms: f64,
        /// Time the step needs (ms).
        needed_ms: f64,
    },
    /// After a silence: waiting for `resync_frames` consecutive frames.
    Resynchronising {
        /// Length of the silence (ms).
        silent_ms: f64,
        /// Consecutive frames so far.
        have: u8,
        /// Consecutive frames needed.
        need: u8,
    },
}

impl std::fmt::Display for WindowViolation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Ahead { max_step } => {
                write!(f, "is outside the window +1…+{max_step}: replayed or out of order")
            }
            Self::Early {
                elapsed_ms,
                needed_ms,
            } => write!(
                f,
                "came {elapsed_ms:.1} ms after it, lost frames need ≥ {needed_ms:.1} ms: replayed"
            ),
            Self::Resynchronising {
                silent_ms,
                have,
                need,
            } => write!(
                f,
                "follows {silent_ms:.1} ms without an accepted frame: {have} of {need} consecutive frames to resynchronise"
            ),
        }
    }
}

/// The receive-side replay window of messages with a TSC1-style 4-bit counter (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CounterWindow {
    /// Largest accepted forward step from the last accepted counter (1 = no frame may be lost),
    /// 1…15.
    pub max_step: u8,
    /// Consecutive frames outside the window, each +1 after the previous, that resynchronise
    /// (the last of them is accepted), ≥ 1.
    pub resync_frames: u8,
    /// With `receive_at`: after this long without an accepted frame the receiver resynchronises
    /// (by `resync_frames` consecutive frames); before it, never.
    pub resync_after_ms: u32,
    /// Transmission period of the counter messages, for the lost-frame timing rule (0 = off).
    pub period_ms: u32,
}

impl CounterWindow {
    /// The project's default for the contract's 10 ms messages: up to 2 lost frames (+1…+3),
    /// resynchronise by 2 consecutive frames after 30 ms (the contract's stale-input time) without
    /// an accepted one.
    pub const DEFAULT: CounterWindow = CounterWindow {
        max_step: 3,
        resync_frames: 2,
        resync_after_ms: 30,
        period_ms: 10,
    };
    /// The contract's minimum: only a repeated counter is rejected (any other step is accepted).
    pub const REPEAT_ONLY: CounterWindow = CounterWindow {
        max_step: 15,
        resync_frames: 1,
        resync_after_ms: 0,
        period_ms: 0,
    };
}

impl Default for CounterWindow {
    fn default() -> Self {
        Self::DEFAULT
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct RxState {
    last_counter: Option<u8>,
    /// Counter of the last frame with a valid checksum, accepted or not: a refused copy of it is
    /// counted as "repeated", not as out of window.
    last_seen: Option<u8>,
    /// Time of the last accepted frame (only known through `receive_at`).
    last_time: Option<std::time::Duration>,
    /// Frames outside the window that follow each other: (last counter, how many).
    chain: Option<(u8, u8, Option<std::time::Duration>)>,
    /// Frames of this message that arrived damaged (bad checksum, wrong length) since the last
    /// accepted one: each took a counter value, so they are not "missed".
    damaged_since: u64,
    stats: RxStats,
}

/// Decoded view of one frame; signal values are computed lazily (no allocation).
#[derive(Debug, Clone, Copy)]
pub struct Decoded<'a> {
    /// The message's index in the codec.
    pub id: MsgId,
    /// The message's DBC definition.
    pub message: &'a MessageDef,
    data: &'a [u8; 64],
}

impl<'a> Decoded<'a> {
    /// Value of signal `i` (`None` when "not available"). Multiplexed-out signals are `None` too.
    #[inline]
    pub fn value(&self, i: usize) -> Option<f64> {
        let s = self.message.signals.get(i)?;
        if s.mux.is_some() && !self.message.present(i, self.data) {
            return None;
        }
        s.to_phys(s.extract(self.data))
    }
    /// Raw bits of signal `i`.
    #[inline]
    pub fn raw(&self, i: usize) -> Option<u64> {
        self.message.signals.get(i).map(|s| s.extract(self.data))
    }
    /// Value by signal name: outer `None` = no such signal, inner `None` = not available.
    pub fn get(&self, name: &str) -> Option<Option<f64>> {
        self.message.signal_index(name).map(|i| self.value(i))
    }
    /// All present signals (multiplexed-out ones skipped) with their values.
    pub fn iter(&self) -> impl Iterator<Item = (&'a SignalDef, Option<f64>)> + '_ {
        let data = self.data;
        let m = self.message;
        m.signals
            .iter()
            .enumerate()
            .filter(move |(i, s)| s.mux.is_none() || m.present(*i, data))
            .map(move |(_, s)| (s, s.to_phys(s.extract(data))))
    }
    /// Is signal `i` present in this frame (not multiplexed out)?
    #[inline]
    pub fn present(&self, i: usize) -> bool {
        self.message
            .signals
            .get(i)
            .is_some_and(|s| s.mux.is_none() || self.message.present(i, self.data))
    }
}

/// A signal named or by index.
#[derive(Debug, Clone, Copy)]
enum Key<'v> {
    Name(&'v str),
    Index(usize),
}

/// Which message a frame key selects.
#[derive(Debug, Clone, Copy)]
struct Entry {
    key: u32,
    pinned_sa: Option<u8>,
    msg: u16,
}

/// The codec over a set of DBC messages.
#[derive(Debug, Clone)]
pub struct Codec {
    messages: Vec<MessageDef>,
    /// J1939 (29-bit) messages keyed by PGN, sorted.
    j1939: Vec<Entry>,
    /// 29-bit messages of databases without J1939 semantics, keyed by id, sorted.
    extended: Vec<Entry>,
    /// 11-bit messages keyed by id, sorted.
    standard: Vec<Entry>,
    tx_counter: Vec<u8>,
    rx: Vec<RxState>,
    unknown: u64,
    window: CounterWindow,
}

/// The contract DBC files, compiled in (same bytes as `dbc/*.dbc`).
pub const VEHICLE_DBC: &str = include_str!("../../../dbc/vehicle.dbc");
/// See [`VEHICLE_DBC`].
pub const GEARBOX_DBC: &str = include_str!("../../../dbc/gearbox.dbc");

impl Codec {
    /// Codec over already laid-out messages. Several 29-bit messages with one PGN are pinned to
    /// their DBC source addresses; unpinned J1939 messages match any source address.
    pub fn new(messages: Vec<MessageDef>) -> Result<Codec, CodecError> {
        let mut c = Codec {
            tx_counter: vec![0; messages.len()],
            rx: vec![RxState::default(); messages.len()],
            messages,
            j1939: Vec::new(),
            extended: Vec::new(),
            standard: Vec::new(),
            unknown: 0,
            window: CounterWindow::DEFAULT,
        };
        for (i, m) in c.messages.iter().enumerate() {
            if m.extended && !m.j1939 {
                c.extended.push(Entry {
                    key: m.id,
                    pinned_sa: None,
                    msg: i as u16,
                });
            } else if m.extended {
                c.j1939.push(Entry {
                    key: Id::from_raw(m.id).pgn(),
                    pinned_sa: None,
                    msg: i as u16,
                });
            } else {
                c.standard.push(Entry {
                    key: m.id,
                    pinned_sa: None,
                    msg: i as u16,
                });
            }
        }
        // Names select messages and signals (encode, filters): they must be unique (found by fuzzing).
        for (i, m) in c.messages.iter().enumerate() {
            if let Some(o) = c.messages[..i].iter().find(|o| o.name == m.name) {
                return Err(CodecError::Duplicate {
                    a: format!("{} ({})", o.name, o.origin),
                    b: format!("{} ({})", m.name, m.origin),
                    what: "the message name".into(),
                });
            }
            for (k, s) in m.signals.iter().enumerate() {
                if m.signals[..k].iter().any(|o| o.name == s.name) {
                    return Err(CodecError::Duplicate {
                        a: format!("{}.{}", m.name, s.name),
                        b: format!("{}.{}", m.name, s.name),
                        what: "the signal name".into(),
                    });
                }
            }
        }
        c.j1939.sort_by_key(|e| e.key);
        c.standard.sort_by_key(|e| e.key);
        c.extended.sort_by_key(|e| e.key);
        for (table, bits) in [(&c.standard, 11), (&c.extended, 29)] {
            for w in table.windows(2) {
                if w[0].key == w[1].key {
                    return Err(CodecError::Duplicate {
                        a: c.messages[w[0].msg as usize].name.clone(),
                        b: c.messages[w[1].msg as usize].name.clone(),
                        what: format!("{bits}-bit id 0x{:X}", w[0].key),
                    });
                }
            }
        }
        // Same PGN twice: pin each to its DBC source address.
        let n = c.j1939.len();
        for i in 0..n {
            let same = (i > 0 && c.j1939[i - 1].key == c.j1939[i].key)
                || (i + 1 < n && c.j1939[i + 1].key == c.j1939[i].key);
            if same {
                let m = c.j1939[i].msg as usize;
                c.j1939[i].pinned_sa = Some(Id::from_raw(c.messages[m].id).sa());
            }
        }
        c.check_pins()?;
        Ok(c)
    }

    fn check_pins(&self) -> Result<(), CodecError> {
        for (i, a) in self.j1939.iter().enumerate() {
            for b in &self.j1939[i + 1..] {
                if a.key == b.key && a.pinned_sa == b.pinned_sa {
                    return Err(CodecError::Duplicate {
                        a: self.messages[a.msg as usize].name.clone(),
                        b: self.messages[b.msg as usize].name.clone(),
                        what: format!(
                            "PGN 0x{:X} with source address {}",
                            a.key,
                            a.pinned_sa.map_or("any".into(), |s| format!("0x{s:02X}"))
                        ),
                    });
                }
            }
        }
        Ok(())
    }

    /// Codec over DBC files (messages of all files together).
    pub fn from_files<P: AsRef<Path>>(paths: &[P]) -> Result<Codec, super::CanError> {
        Self::from_files_as(paths, false)
    }

    /// Codec over DBC files; `force_j1939` applies J1939 semantics (PGN matching, all-ones = not
    /// available) to every message, also where a file does not say `ProtocolType` J1939.
    pub fn from_files_as<P: AsRef<Path>>(
        paths: &[P],
        force_j1939: bool,
    ) -> Result<Codec, super::CanError> {
        let mut all = Vec::new();
        for p in paths {
            all.extend(dbc::load_file_as(p.as_ref(), force_j1939)?);
        }
        Ok(Codec::new(all)?)
    }

    /// Codec over DBC texts `(origin, text)`.
    pub fn from_strs(texts: &[(&str, &str)]) -> Result<Codec, super::CanError> {
        let mut all = Vec::new();
        for (origin, text) in texts {
            all.extend(dbc::parse_str(text, origin)?);
        }
        Ok(Codec::new(all)?)
    }

    /// Codec over the compiled-in contract DBCs (vehicle + gearbox bus).
    pub fn contract() -> Codec {
        Codec::from_strs(&[
            ("dbc/vehicle.dbc", VEHICLE_DBC),
            ("dbc/gearbox.dbc", GEARBOX_DBC),
        ])
        .expect("the contract DBC files are valid (tested)")
    }

    /// Only accept `message` from source address `sa` (J1939 messages only).
    pub fn pin_source(&mut self, message: &str, sa: u8) -> Result<(), CodecError> {
        let id = self.message_id(message)?;
        for e in self.j1939.iter_mut() {
            if e.msg == id.0 {
                e.pinned_sa = Some(sa);
            }
        }
        self.check_pins()
    }

    /// All messages.
    pub fn messages(&self) -> &[MessageDef] {
        &self.messages
    }
    /// One message.
    pub fn message(&self, id: MsgId) -> &MessageDef {
        &self.messages[id.0 as usize]
    }
    /// Message index by name.
    pub fn message_id(&self, name: &str) -> Result<MsgId, CodecError> {
        self.messages
            .iter()
            .position(|m| m.name == name)
            .map(|i| MsgId(i as u16))
            .ok_or_else(|| CodecError::UnknownMessage(name.to_string()))
    }
    /// Resolve a (message, signal) pair once.
    pub fn signal_ref(&self, message: &str, signal: &str) -> Result<SigRef, CodecError> {
        let msg = self.message_id(message)?;
        let sig = self.messages[msg.0 as usize]
            .signal_index(signal)
            .ok_or_else(|| CodecError::UnknownSignal {
                message: message.to_string(),
                signal: signal.to_string(),
            })?;
        Ok(SigRef {
            msg,
            sig: sig as u16,
        })
    }

    /// The receive filter that passes every 29-bit frame [`Codec::lookup`] can match to `msg`
    /// (its PGN — PF and, for PDU2, PS — and data page; its SA too where pinned); `None` for an
    /// 11-bit or unknown message.
    pub fn rx_filter(&self, msg: MsgId) -> Option<crate::bus::RxFilter> {
        let e = self.j1939.iter().find(|e| e.msg == msg.0)?;
        let id = Id::from_raw(self.messages[e.msg as usize].id);
        let mut mask = if id.is_pdu1() {
            0x03FF_0000
        } else {
            0x03FF_FF00
        };
        let mut want = e.key << 8;
        if let Some(sa) = e.pinned_sa {
            mask |= 0xFF;
            want |= u32::from(sa);
        }
        Some(crate::bus::RxFilter { id: want, mask })
    }

    /// Which message a frame id matches, if any.
    #[inline]
    pub fn lookup(&self, id: u32, extended: bool) -> Option<MsgId> {
        if extended {
            if let Ok(i) = self.extended.binary_search_by_key(&id, |e| e.key) {
                return Some(MsgId(self.extended[i].msg));
            }
            let j = Id::from_raw(id);
            let pgn = j.pgn();
            let start = self.j1939.partition_point(|e| e.key < pgn);
            let mut any = None;
            for e in &self.j1939[start..] {
                if e.key != pgn {
                    break;
                }
                match e.pinned_sa {
                    Some(sa) if sa == j.sa() => return Some(MsgId(e.msg)),
                    None => any = Some(MsgId(e.msg)),
                    _ => {}
                }
            }
            any
        } else {
            let i = self.standard.binary_search_by_key(&id, |e| e.key).ok()?;
            Some(MsgId(self.standard[i].msg))
        }
    }

    /// Decode a frame without counter/checksum checks (pure).
    #[inline]
    pub fn decode<'a>(&'a self, frame: &'a Frame) -> Result<Decoded<'a>, CodecError> {
        if !frame.is_data() {
            return Err(CodecError::NotData { id: frame.id() });
        }
        let id = self
            .lookup(frame.id(), frame.is_extended())
            .ok_or(CodecError::UnknownFrame {
                id: frame.id(),
                extended: frame.is_extended(),
            })?;
        let m = &self.messages[id.0 as usize];
        if frame.len() != dbc::frame_len(m.size) {
            return Err(CodecError::WrongLength {
                message: m.name.clone(),
                id: frame.id(),
                expected: m.size,
                got: frame.len(),
            });
        }
        let data = frame.padded();
        if let Some((i, value)) = m.unknown_mux(data) {
            return Err(CodecError::UnknownMux {
                message: m.name.clone(),
                id: frame.id(),
                signal: m.signals[i].name.clone(),
                value,
            });
        }
        Ok(Decoded {
            id,
            message: m,
            data,
        })
    }

    /// Fuzz entry: bytes 0..4 are a little-endian id word (bit 31 = 29-bit), the rest the payload
    /// (truncated to 64 bytes). Decodes every signal; returns how many decoded to a number.
    pub fn decode_bytes(&self, bytes: &[u8]) -> usize {
        if bytes.len() < 4 {
            return 0;
        }
        let w = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
        let ext = w & 0x8000_0000 != 0;
        let id = if ext { w & 0x1FFF_FFFF } else { w & 0x7FF };
        let payload = &bytes[4..bytes.len().min(68)];
        let frame = if payload.len() <= 8 {
            Frame::new(id, ext, payload)
        } else {
            let n = (9..=64)
                .rev()
                .find(|&n| n <= payload.len() && super::frame::is_fd_len(n))
                .unwrap_or(8);
            Frame::new_fd(id, ext, &payload[..n], false, false)
        };
        match frame {
            Ok(f) => match self.decode(&f) {
                Ok(d) => d.iter().filter(|(_, v)| v.is_some()).count(),
                Err(_) => 0,
            },
            Err(_) => 0,
        }
    }

    /// The receive replay window (default [`CounterWindow::DEFAULT`]).
    pub fn counter_window(&self) -> CounterWindow {
        self.window
    }

    /// Set the receive replay window; out-of-range fields are clamped (`max_step` 1…15,
    /// `resync_frames` ≥ 1).
    pub fn set_counter_window(&mut self, w: CounterWindow) {
        self.window = CounterWindow {
            max_step: w.max_step.clamp(1, 15),
            resync_frames: w.resync_frames.max(1),
            ..w
        };
    }

    /// Decode with protection: frames of messages with a TSC1 counter/checksum are dropped (error)
    /// when the checksum is wrong, the counter repeats the last accepted one, or it is outside the
    /// replay window ([`CounterWindow`]). Counted per message. No time: only the sequence rule
    /// resynchronises (offline tools); the daemons use [`Codec::receive_at`].
    pub fn receive<'a>(&'a mut self, frame: &'a Frame) -> Result<Decoded<'a>, CodecError> {
        self.receive_inner(None, frame)
    }

    /// [`Codec::receive`] at time `now` (any monotonic origin): with the lost-frame timing rule, and
    /// resynchronisation only after `resync_after_ms` without an accepted frame (module docs).
    pub fn receive_at<'a>(
        &'a mut self,
        now: std::time::Duration,
        frame: &'a Frame,
    ) -> Result<Decoded<'a>, CodecError> {
        self.receive_inner(Some(now), frame)
    }

    fn receive_inner<'a>(
        &'a mut self,
        now: Option<std::time::Duration>,
        frame: &'a Frame,
    ) -> Result<Decoded<'a>, CodecError> {
        let id = match self.lookup(frame.id(), frame.is_extended()) {
            Some(id) if frame.is_data() => id,
            Some(_) => return Err(CodecError::NotData { id: frame.id() }),
            None => {
                self.unknown += 1;
                return Err(CodecError::UnknownFrame {
                    id: frame.id(),
                    extended: frame.is_extended(),
                });
            }
        };
        let i = id.0 as usize;
        let m = &self.messages[i];
        let st = &mut self.rx[i];
        if frame.len() != dbc::frame_len(m.size) {
            st.stats.wrong_length += 1;
            st.damaged_since += 1;
            return Err(CodecError::WrongLength {
                message: m.name.clone(),
                id: frame.id(),
                expected: m.size,
                got: frame.len(),
            });
        }
        if m.tsc1.is_some() {
            let d = frame.data();
            let counter = d[7] & 0xF;
            let got = d[7] >> 4;
            let expected = tsc1_checksum(frame.id(), &d[..7], counter);
            if got != expected {
                st.stats.bad_checksum += 1;
                st.damaged_since += 1;
                return Err(CodecError::BadChecksum {
                    message: m.name.clone(),
                    id: frame.id(),
                    got,
                    expected,
                });
            }
            let w = self.window;
            let seen = st.last_seen.replace(counter);
            if let Some(last) = st.last_counter {
                let step = counter.wrapping_sub(last) & 0xF;
                let elapsed = match (now, st.last_time) {
                    (Some(t), Some(t0)) => Some(t.saturating_sub(t0).as_secs_f64() * 1e3),
                    _ => None,
                };
                let silent = elapsed.filter(|&e| e > f64::from(w.resync_after_ms));
                let period = f64::from(w.period_ms);
                let needed = (f64::from(step) - 0.5) * period;
                let violation = if silent.is_some()
                    && w.resync_after_ms == 0
                    && (1..=w.max_step).contains(&step)
                {
                    // no silence rule (`resync_after_ms` 0): forward progress is accepted as it is
                    None
                } else if let Some(silent_ms) = silent {
                    // after a silence, only `resync_frames` consecutive frames resynchronise
                    // (also for a step inside the window)
                    Some(WindowViolation::Resynchronising {
                        silent_ms,
                        have: 0,
                        need: w.resync_frames,
                    })
                } else if step > w.max_step {
                    Some(WindowViolation::Ahead {
                        max_step: w.max_step,
                    })
                } else {
                    match elapsed {
                        Some(e) if step > 1 && e < needed => Some(WindowViolation::Early {
                            elapsed_ms: e,
                            needed_ms: needed,
                        }),
                        _ => None,
                    }
                };
                // Repeated: the last accepted counter again without a silence (after one, that
                // counter only starts a resynchronisation: a sender that went on for a multiple of
                // 16 frames, or the last frame replayed), or a refused copy of the frame just seen
                // (not a second resynchronisation step).
                if (step == 0 && silent.is_none()) || (violation.is_some() && seen == Some(counter))
                {
                    st.stats.repeated_counter += 1;
                    return Err(CodecError::RepeatedCounter {
                        message: m.name.clone(),
                        id: frame.id(),
                        counter,
                    });
                }
                if let Some(mut why) = violation {
                    // With time, only frames after a silence may resynchronise, and consecutive
                    // ones must follow each other within `resync_after_ms`.
                    let counts = now.is_none() || silent.is_some();
                    let close = |tc: Option<std::time::Duration>| match (now, tc) {
                        (Some(t), Some(tc)) => {
                            t.saturating_sub(tc).as_secs_f64() * 1e3 <= f64::from(w.resync_after_ms)
                        }
                        _ => true,
                    };
                    let n = match st.chain {
                        Some((c, n, tc)) if counts && (c + 1) & 0xF == counter && close(tc) => {
                            n + 1
                        }
                        _ if counts => 1,
                        _ => 0,
                    };
                    if n < w.resync_frames {
                        st.chain = (n > 0).then_some((counter, n, now));
                        st.stats.out_of_window += 1;
                        if let WindowViolation::Resynchronising { have, .. } = &mut why {
                            *have = n;
                        }
                        return Err(CodecError::CounterOutOfWindow {
                            message: m.name.clone(),
                            id: frame.id(),
                            counter,
                            last,
                            step,
                            why,
                        });
                    }
                    st.stats.resyncs += 1;
                } else if step >= 2 {
                    st.stats.missed += u64::from(step - 1).saturating_sub(st.damaged_since);
                }
            }
            st.damaged_since = 0;
            st.chain = None;
            st.last_counter = Some(counter);
            if now.is_some() {
                st.last_time = now;
            }
        }
        st.stats.accepted += 1;
        self.decode(frame)
    }

    /// Receive statistics of one message.
    pub fn rx_stats(&self, id: MsgId) -> RxStats {
        self.rx[id.0 as usize].stats
    }
    /// Frames inferred missing over all messages ([`RxStats::missed`]).
    pub fn missed_frames(&self) -> u64 {
        self.rx.iter().map(|s| s.stats.missed).sum()
    }
    /// Frames that matched no message in [`Codec::receive`].
    pub fn unknown_frames(&self) -> u64 {
        self.unknown
    }
    /// Forget the last received counter of every message (e.g. after a bus outage).
    pub fn reset_rx(&mut self) {
        for s in self.rx.iter_mut() {
            s.last_counter = None;
            s.last_time = None;
            s.chain = None;
            s.damaged_since = 0;
        }
    }

    /// Encode `message` from `(signal, value)` pairs; see [`Codec::encode_opt`].
    pub fn encode(&mut self, message: &str, values: &[(&str, f64)]) -> Result<Frame, CodecError> {
        let id = self.message_id(message)?;
        self.encode_iter(
            id,
            None,
            values.iter().map(|&(n, v)| (Key::Name(n), Some(v))),
        )
    }

    /// Encode with optional values (`None` = "not available"). Signals not given are "not
    /// available" (all ones) when they can be, else 0; unused bits are 1 (J1939). The counter (+1 per
    /// call, unless given) and checksum are filled in. The id is the DBC id.
    pub fn encode_opt(
        &mut self,
        message: &str,
        values: &[(&str, Option<f64>)],
    ) -> Result<Frame, CodecError> {
        let id = self.message_id(message)?;
        self.encode_iter(id, None, values.iter().map(|&(n, v)| (Key::Name(n), v)))
    }

    /// As [`Codec::encode_opt`] with another source address in the J1939 id.
    pub fn encode_from(
        &mut self,
        message: &str,
        sa: u8,
        values: &[(&str, Option<f64>)],
    ) -> Result<Frame, CodecError> {
        let id = self.message_id(message)?;
        self.encode_iter(id, Some(sa), values.iter().map(|&(n, v)| (Key::Name(n), v)))
    }

    /// Encode by message index and signal-indexed values (`values[i]` for signal i; `None` = n/a;
    /// the counter and checksum entries are ignored). Allocation-free path for the cyclic loop.
    pub fn encode_indexed(
        &mut self,
        id: MsgId,
        values: &[Option<f64>],
    ) -> Result<Frame, CodecError> {
        let m = &self.messages[id.0 as usize];
        if values.len() > m.signals.len() {
            return Err(CodecError::UnknownSignal {
                message: m.name.clone(),
                signal: format!("#{}", values.len() - 1),
            });
        }
        let keep: u64 = m
            .signals
            .iter()
            .enumerate()
            .filter(|(_, s)| s.role == Role::Plain)
            .fold(0, |acc, (i, _)| acc | (1u64 << i.min(63)));
        self.encode_iter(
            id,
            None,
            values
                .iter()
                .enumerate()
                .filter(move |(i, _)| *i < 64 && keep & (1 << i) != 0)
                .map(|(i, v)| (Key::Index(i), *v)),
        )
    }

    fn encode_iter<'v>(
        &mut self,
        id: MsgId,
        sa: Option<u8>,
        values: impl Iterator<Item = (Key<'v>, Option<f64>)>,
    ) -> Result<Frame, CodecError> {
        let i = id.0 as usize;
        let m = &self.messages[i];
        let mut data = m.template;
        let mut counter_given = None;
        for (key, v) in values {
            let s_i = match key {
                Key::Index(i) if i < m.signals.len() => i,
                Key::Index(i) => {
                    return Err(CodecError::UnknownSignal {
                        message: m.name.clone(),
                        signal: format!("#{i}"),
                    })
                }
                Key::Name(name) => {
                    m.signal_index(name)
                        .ok_or_else(|| CodecError::UnknownSignal {
                            message: m.name.clone(),
                            signal: name.to_string(),
                        })?
                }
            };
            let s = &m.signals[s_i];
            if s.role == Role::Checksum {
                return Err(CodecError::ChecksumGiven {
                    message: m.name.clone(),
                });
            }
            let raw = match v {
                None if s.na_capable => s.mask,
                None => {
                    return Err(CodecError::BadValue {
                        message: m.name.clone(),
                        signal: s.name.clone(),
                        reason: ValueError::NoNotAvailable,
                    })
                }
                Some(v) => s.to_raw(v).map_err(|e| CodecError::BadValue {
                    message: m.name.clone(),
                    signal: s.name.clone(),
                    reason: e.into(),
                })?,
            };
            if s.role == Role::Counter {
                counter_given = Some(raw as u8);
            }
            s.insert(&mut data, raw);
        }
        let mut fid = m.id;
        if let (Some(sa), true) = (sa, m.extended) {
            fid = Id::from_raw(fid).with_sa(sa).raw();
        }
        if let Some((ci, ki)) = m.tsc1 {
            let counter = counter_given.unwrap_or(self.tx_counter[i]) & 0xF;
            self.tx_counter[i] = (counter + 1) & 0xF;
            m.signals[ci].insert(&mut data, counter as u64);
            let ck = tsc1_checksum(fid, &data[..7], counter);
            m.signals[ki].insert(&mut data, ck as u64);
        }
        let payload = &data[..dbc::frame_len(m.size)];
        let r = if m.size <= 8 {
            Frame::new(fid, m.extended, payload)
        } else {
            Frame::new_fd(fid, m.extended, payload, false, false)
        };
        r.map_err(|e| CodecError::BadValue {
            message: m.name.clone(),
            signal: "(frame)".into(),
            reason: e.into(),
        })
    }
}

/// Fuzz entry point: decode arbitrary bytes with the contract codec (see [`Codec::decode_bytes`]
/// for the byte layout). Pure, never panics; returns how many signals decoded to a number.
pub fn decode(bytes: &[u8]) -> usize {
    static CODEC: std::sync::OnceLock<Codec> = std::sync::OnceLock::new();
    CODEC.get_or_init(Codec::contract).decode_bytes(bytes)
}

/// Stamp `counter` and the TSC1 checksum into byte 7 of an 8-byte frame (for layers that must
/// re-sequence frames, e.g. the TX gate). Frames shorter than 8 bytes are returned unchanged.
pub fn stamp_tsc1(frame: &Frame, counter: u8) -> Frame {
    if frame.len() != 8 {
        return *frame;
    }
    let mut f = *frame;
    let c = counter & 0xF;
    let ck = tsc1_checksum(f.id(), &f.data()[..7], c);
    f.data_mut()[7] = c | (ck << 4);
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn c() -> Codec {
        Codec::contract()
    }

    #[test]
    fn encode_by_name_gives_hand_computed_bytes() {
        let mut codec = c();
        let f = codec
            .encode(
                "GBX_SENSORS",
                &[
                    ("InputShaftSpeed", 500.0), // 4000 = 0x0FA0
                    ("OutputShaftSpeed", 0.0),
                    ("CsbChamberPressure", 408.0), // 8160 = 0x1FE0
                    ("ClutchPosition", 0.0),
                ],
            )
            .unwrap();
        assert_eq!(f.id(), 0x0CFF1080);
        assert!(f.is_extended());
        // First transmission: counter 0; checksum over the contract example bytes with counter 0:
        // s = 435 - 5 + 411 = 841 -> ((841>>6)&3 = 1) + 105 + 841 = 947 & 7 = 3.
        assert_eq!(f.data(), &[0xA0, 0x0F, 0x00, 0x00, 0xE0, 0x1F, 0x00, 0x30]);
        let f2 = codec
            .encode("GBX_SENSORS", &[("InputShaftSpeed", 500.0)])
            .unwrap();
        assert_eq!(f2.data()[7] & 0xF, 1, "counter increments per transmission");
        // Unspecified n/a-capable signals are all ones.
        assert_eq!(&f2.data()[2..7], &[0xFF; 5]);
    }

    #[test]
    fn decode_matches_contract_scales_and_na() {
        let codec = c();
        let f = Frame::new_extended(
            0x0CFF1080,
            &[0xA0, 0x0F, 0x00, 0x00, 0xFF, 0xFF, 0xFA, 0x30],
        )
        .unwrap();
        let d = codec.decode(&f).unwrap();
        assert_eq!(d.message.name, "GBX_SENSORS");
        assert_eq!(d.get("InputShaftSpeed"), Some(Some(500.0)));
        assert_eq!(
            d.get("CsbChamberPressure"),
            Some(None),
            "0xFFFF: no sensor fitted"
        );
        assert_eq!(d.get("ClutchPosition"), Some(Some(100.0)));
        assert_eq!(d.get("Counter"), Some(Some(0.0)));
        assert_eq!(d.get("Nope"), None);
        // TC1: offset -125; 125 raw = neutral.
        let f = Frame::new_extended(0x0C010305, &[0xFF, 0xFF, 125, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF])
            .unwrap();
        assert_eq!(
            codec.decode(&f).unwrap().get("TransRqedGear"),
            Some(Some(0.0))
        );
        // ETC1 TransShiftInProcess 2-bit n/a = 3.
        let f = Frame::new_extended(0x0CF00203, &[0x30, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(
            codec.decode(&f).unwrap().get("TransShiftInProcess"),
            Some(None)
        );
        // GW_SYNC_STATUS mismatch offset -256, 1/128 rad/s.
        let f =
            Frame::new_extended(0x18FF2103, &[0, 0, 0x80, 0x80, 0xFF, 0xFF, 0xFF, 0xFF]).unwrap();
        let d = codec.decode(&f).unwrap();
        assert_eq!(d.get("MismatchSpeed"), Some(Some(1.0)));
        assert_eq!(d.get("SyncTimeCurve"), Some(None));
    }

    #[test]
    fn address_claim_frames_decode_as_name_fields() {
        use crate::j1939::{AddressClaimer, Name};
        let name = Name::from_fields(true, 0, 0, 0, 0xFF, 0, 0, 0x7FF, 0x12345);
        let mut c = AddressClaimer::new(name, 0x03, (128, 247)).unwrap();
        let f = c.start(std::time::Duration::ZERO);
        let codec = Codec::contract();
        let d = codec.decode(&f).unwrap();
        assert_eq!(d.message.name, "AC");
        assert_eq!(d.get("IdentityNumber"), Some(Some(0x12345 as f64)));
        assert_eq!(d.get("ManufacturerCode"), Some(Some(2047.0)));
        // The DBC range [0|255] makes 0xFF a value here, not "not available".
        assert_eq!(d.get("Function"), Some(Some(255.0)));
        assert_eq!(d.get("ArbitraryAddressCapable"), Some(Some(1.0)));
        // Cannot Claim (SA 0xFE) is the same PGN.
        let cc = Frame::new_extended(0x18EEFFFE, f.data()).unwrap();
        assert_eq!(codec.decode(&cc).unwrap().message.name, "AC");
    }

    #[test]
    fn j1939_matches_on_pgn_regardless_of_sa_unless_pinned() {
        let mut codec = c();
        let data = [0xFF, 0xFF, 0xFF, 0x40, 0x1F, 0xFF, 0xFF, 0xFF]; // EngSpeed 0x1F40*0.125 = 1000
        for id in [0x0CF00400u32, 0x0CF00401, 0x18F004EE] {
            let f = Frame::new_extended(id, &data).unwrap();
            let d = codec.decode(&f).unwrap();
            assert_eq!(d.message.name, "EEC1", "{id:08X}");
            assert_eq!(d.get("EngSpeed"), Some(Some(1000.0)));
        }
        // TC1 is PDU1: other DA still matches the PGN.
        let f = Frame::new_extended(0x0C01FF05, &[0; 8]).unwrap();
        assert_eq!(codec.decode(&f).unwrap().message.name, "TC1");
        codec.pin_source("EEC1", 0x00).unwrap();
        let f = Frame::new_extended(0x0CF00401, &data).unwrap();
        assert!(matches!(
            codec.decode(&f),
            Err(CodecError::UnknownFrame { .. })
        ));
        let f = Frame::new_extended(0x0CF00400, &data).unwrap();
        assert!(codec.decode(&f).is_ok());
        // 11-bit frames never match 29-bit messages.
        let f = Frame::new_standard(0x400, &data).unwrap();
        assert!(codec.decode(&f).is_err());
    }

    #[test]
    fn receive_drops_bad_checksum_and_repeated_counter_and_counts() {
        let mut tx = c();
        let mut rx = c();
        let m = rx.message_id("GBX_SENSORS").unwrap();
        let f0 = tx
            .encode("GBX_SENSORS", &[("InputShaftSpeed", 1200.0)])
            .unwrap();
        let f1 = tx
            .encode("GBX_SENSORS", &[("InputShaftSpeed", 1201.0)])
            .unwrap();
        assert_eq!(
            rx.receive(&f0).unwrap().get("InputShaftSpeed"),
            Some(Some(1200.0))
        );
        assert!(matches!(
            rx.receive(&f0),
            Err(CodecError::RepeatedCounter { counter: 0, .. })
        ));
        let mut bad = f1;
        bad.data_mut()[0] ^= 1;
        assert!(matches!(
            rx.receive(&bad),
            Err(CodecError::BadChecksum { .. })
        ));
        assert!(rx.receive(&f1).is_ok());
        let short = Frame::new_extended(0x0CFF1080, &[0; 7]).unwrap();
        assert!(matches!(
            rx.receive(&short),
            Err(CodecError::WrongLength {
                expected: 8,
                got: 7,
                ..
            })
        ));
        assert_eq!(
            rx.rx_stats(m),
            RxStats {
                accepted: 2,
                bad_checksum: 1,
                repeated_counter: 1,
                wrong_length: 1,
                ..RxStats::default()
            }
        );
        // Messages without counter are never dropped for repeats.
        let e = tx.encode("EEC1", &[("EngSpeed", 800.0)]).unwrap();
        assert!(rx.receive(&e).is_ok() && rx.receive(&e).is_ok());
    }

    /// `n` consecutive GBX_SENSORS frames (counters 0, 1, …, wrapping) with distinct speeds.
    fn sensor_frames(n: usize) -> Vec<Frame> {
        let mut tx = c();
        (0..n)
            .map(|k| {
                tx.encode("GBX_SENSORS", &[("InputShaftSpeed", 1000.0 + k as f64)])
                    .unwrap()
            })
            .collect()
    }

    #[test]
    fn replay_window_rejects_frames_replayed_1_to_12_back_and_counts_them() {
        let f = sensor_frames(40);
        let mut rejected = Vec::new();
        for k in 0..=16usize {
            let mut rx = c();
            let m = rx.message_id("GBX_SENSORS").unwrap();
            for fr in &f[..=20] {
                rx.receive(fr).unwrap();
            }
            // f[20 - k] again: its counter is 16 - k steps ahead of the last accepted (mod 16).
            match rx.receive(&f[20 - k]) {
                Ok(_) => {}
                Err(CodecError::RepeatedCounter { .. }) => {
                    assert!(k == 0 || k == 16, "k {k}");
                    rejected.push(k)
                }
                Err(CodecError::CounterOutOfWindow {
                    step, last, why, ..
                }) => {
                    assert_eq!(usize::from(step), 16 - k, "k {k}");
                    assert_eq!(last, 20 % 16);
                    assert_eq!(why, WindowViolation::Ahead { max_step: 3 });
                    rejected.push(k)
                }
                Err(e) => panic!("{e}"),
            }
            let st = rx.rx_stats(m);
            assert_eq!(st.accepted + st.rejected(), 22, "every frame counted once");
        }
        // Without time, window +1…+3: 13, 14, 15 back look like 3, 2, 1 frames lost.
        let expect: Vec<usize> = (0..=12).chain([16]).collect();
        assert_eq!(rejected, expect);
    }

    #[test]
    fn with_time_replays_next_to_or_instead_of_the_real_frame_are_rejected() {
        let f = sensor_frames(40);
        let ms = |x: u64| Duration::from_millis(x);
        let fresh = || {
            let mut rx = c();
            for (i, fr) in f[..=20].iter().enumerate() {
                rx.receive_at(ms(10 * i as u64), fr).unwrap();
            }
            rx
        };
        let (mut next_to, mut instead) = (Vec::new(), Vec::new());
        for k in 1..=15usize {
            // 4 ms after the last real frame, between two real ones.
            let mut rx = fresh();
            if rx.receive_at(ms(204), &f[20 - k]).is_ok() {
                next_to.push(k);
            }
            // In place of f[21] (lost), when it was due: f[21 - k] for k = 2…15.
            if k >= 2 {
                let mut rx = fresh();
                match rx.receive_at(ms(210), &f[21 - k]) {
                    Ok(_) => instead.push(k),
                    Err(e) if 17 - k <= 3 => {
                        assert!(e.to_string().contains("came 10.0 ms after it"), "{e}")
                    }
                    Err(_) => {}
                }
                // The real sequence goes on: f[22] is accepted (two lost frames, 20 ms later).
                assert!(rx.receive_at(ms(220), &f[22]).is_ok());
            }
        }
        // Only the frame sent 16 transmissions before the expected one passes (4-bit counter).
        assert_eq!(next_to, [15]);
        assert!(instead.is_empty(), "{instead:?}");
    }

    #[test]
    fn up_to_two_lost_frames_are_accepted_more_resynchronise_after_two_frames() {
        let f = sensor_frames(30);
        let mut rx = c();
        let m = rx.message_id("GBX_SENSORS").unwrap();
        for i in [0, 1, 3, 6] {
            rx.receive(&f[i]).unwrap(); // steps 1, 2, 3
        }
        // Three lost (f7, f8, f9): step 4 is outside the window; without time, f11 (second of
        // f10, f11 in a row) resynchronises.
        let e = rx.receive(&f[10]).unwrap_err();
        assert!(
            e.to_string().contains(
                "counter 10 after the last accepted 6 (step 4) is outside the window +1…+3"
            ),
            "{e}"
        );
        let d = rx.receive(&f[11]).unwrap();
        assert_eq!(d.get("InputShaftSpeed"), Some(Some(1011.0)));
        rx.receive(&f[12]).unwrap();
        let st = rx.rx_stats(m);
        assert_eq!((st.accepted, st.out_of_window, st.resyncs), (6, 1, 1));
    }

    #[test]
    fn receive_at_resynchronises_only_after_a_silence_by_two_frames() {
        let f = sensor_frames(40);
        let g = sensor_frames(5); // a restarted sender: counters 0, 1, 2, …
        let ms = |x: u64| Duration::from_millis(x);
        let mut rx = c();
        let m = rx.message_id("GBX_SENSORS").unwrap();
        for (i, fr) in f.iter().enumerate().take(6) {
            rx.receive_at(ms(10 * i as u64), fr).unwrap();
        }
        // Two lost: f8 30 ms after f5 (step 3, ≥ 25 ms) is accepted, not a silence.
        rx.receive_at(ms(80), &f[8]).unwrap();
        rx.receive_at(ms(90), &f[9]).unwrap();
        // Three lost: 40 ms without an accepted frame; f13 waits, f14 resynchronises.
        let e = rx.receive_at(ms(130), &f[13]).unwrap_err();
        assert!(e.to_string().contains("1 of 2 consecutive frames"), "{e}");
        rx.receive_at(ms(140), &f[14]).unwrap();
        // The sender restarts (counter 0) after 100 ms: 0 after 14 is 2 ahead, inside the window,
        // but after a silence only two consecutive frames resynchronise: g0 waits, g1 is accepted.
        let e = rx.receive_at(ms(240), &g[0]).unwrap_err();
        assert!(e.to_string().contains("1 of 2 consecutive frames"), "{e}");
        rx.receive_at(ms(250), &g[1]).unwrap();
        // The last frame replayed after a silence is a repeated counter …
        assert!(matches!(
            rx.receive_at(ms(400), &g[1]),
            Err(CodecError::RepeatedCounter { counter: 1, .. })
        ));
        // … and an old frame 1 ahead after the silence is not accepted by itself either (it was,
        // before the two-frame rule: a 4-bit counter cannot tell it from the resumed sender); the
        // real g2 after it is a repeated counter, g3 completes the resynchronisation.
        assert!(matches!(
            rx.receive_at(ms(500), &f[2]),
            Err(CodecError::CounterOutOfWindow { .. })
        ));
        assert!(matches!(
            rx.receive_at(ms(510), &g[2]),
            Err(CodecError::RepeatedCounter { .. })
        ));
        let d = rx.receive_at(ms(520), &g[3]).unwrap();
        assert_eq!(d.get("InputShaftSpeed"), Some(Some(1003.0)));
        let st = rx.rx_stats(m);
        assert_eq!(
            (
                st.accepted,
                st.out_of_window,
                st.repeated_counter,
                st.resyncs
            ),
            (11, 3, 2, 3)
        );
        // Missing frames inferred: f6, f7 (f8 came 3 ahead); the resynchronising steps (f9 → f14,
        // f14 → g1, g1 → g3) are not counted (a resynchronisation says nothing about how many were
        // lost).
        assert_eq!((st.missed, rx.missed_frames()), (2, 2));
    }

    #[test]
    fn a_copy_of_a_refused_frame_is_a_repeated_counter() {
        // Five frames lost (step 6, outside the window), then a duplicate of that frame: the
        // original is out of window, its copy is a repeated counter (a receiver comparing with
        // the previous frame on the bus counts it the same way); the next +1 resynchronises.
        let f = sensor_frames(12);
        let ms = |x: u64| Duration::from_millis(x);
        let mut rx = c();
        let m = rx.message_id("GBX_SENSORS").unwrap();
        rx.receive_at(ms(0), &f[0]).unwrap();
        rx.receive_at(ms(10), &f[1]).unwrap();
        assert!(matches!(
            rx.receive_at(ms(70), &f[7]),
            Err(CodecError::CounterOutOfWindow { .. })
        ));
        assert!(matches!(
            rx.receive_at(ms(71), &f[7]),
            Err(CodecError::RepeatedCounter { counter: 7, .. })
        ));
        rx.receive_at(ms(80), &f[8]).unwrap();
        let st = rx.rx_stats(m);
        assert_eq!(
            (
                st.accepted,
                st.out_of_window,
                st.repeated_counter,
                st.resyncs
            ),
            (3, 1, 1, 1)
        );
    }

    #[test]
    fn a_receiver_stalled_past_the_silence_resynchronises_on_the_queued_frames() {
        // The receiving process stalls 45 ms; the sender's frames, queued meanwhile, are read
        // together, stamped when read (the daemons date them by their arrival instead, so they
        // see no silence): a silence to the receiver, so the first one only starts the two-frame
        // resynchronisation and the rest are accepted.
        let f = sensor_frames(10);
        let ms = |x: u64| Duration::from_millis(x);
        let mut rx = c();
        let m = rx.message_id("GBX_SENSORS").unwrap();
        rx.receive_at(ms(0), &f[0]).unwrap();
        rx.receive_at(ms(10), &f[1]).unwrap();
        let got: Vec<bool> = f[2..6]
            .iter()
            .enumerate()
            .map(|(k, fr)| {
                rx.receive_at(ms(55) + Duration::from_micros(k as u64 * 20), fr)
                    .is_ok()
            })
            .collect();
        assert_eq!(got, [false, true, true, true]);
        let st = rx.rx_stats(m);
        assert_eq!((st.accepted, st.out_of_window, st.resyncs), (5, 1, 1));
    }

    #[test]
    fn interleaved_replays_never_resynchronise_and_bursts_only_without_time() {
        let f = sensor_frames(300);
        let mut rx = c();
        let m = rx.message_id("GBX_SENSORS").unwrap();
        // Every real frame is followed by a replay of the one 5 transmissions older.
        let mut values = Vec::new();
        for i in 0..300 {
            values.push(rx.receive(&f[i]).unwrap().get("InputShaftSpeed"));
            if i >= 5 {
                assert!(rx.receive(&f[i - 5]).is_err(), "replay at {i}");
            }
        }
        assert_eq!(values[299], Some(Some(1299.0)));
        let st = rx.rx_stats(m);
        assert_eq!((st.accepted, st.out_of_window, st.resyncs), (300, 295, 0));
        // With time: a burst of 3 consecutive old frames 2–4 ms after every real frame never
        // resynchronises (the real sender is alive); every real frame is accepted.
        let mut rx = c();
        for i in 0..300usize {
            let t = Duration::from_millis(10 * i as u64);
            rx.receive_at(t, &f[i]).unwrap();
            if i >= 8 {
                for (j, old) in f[i - 8..i - 5].iter().enumerate() {
                    let tj = t + Duration::from_millis(2 + j as u64);
                    assert!(rx.receive_at(tj, old).is_err(), "burst at {i}");
                }
            }
        }
        let st = rx.rx_stats(m);
        assert_eq!(
            (st.accepted, st.out_of_window, st.resyncs),
            (300, 3 * 292, 0)
        );
        // Known limit without time: two consecutive old frames look like a restarted sender.
        let mut rx = c();
        for fr in &f[..20] {
            rx.receive(fr).unwrap();
        }
        let r: Vec<bool> = f[10..12].iter().map(|fr| rx.receive(fr).is_ok()).collect();
        assert_eq!(r, [false, true]);
        assert_eq!(rx.rx_stats(m).resyncs, 1);
    }

    #[test]
    fn repeat_only_window_is_the_contract_minimum() {
        let f = sensor_frames(20);
        let mut rx = c();
        rx.set_counter_window(CounterWindow::REPEAT_ONLY);
        for fr in &f[..=10] {
            rx.receive(fr).unwrap();
        }
        assert!(
            rx.receive(&f[4]).is_ok(),
            "a replay 6 back passes the contract's check"
        );
        assert!(rx.receive(&f[4]).is_err(), "but not the same counter twice");
        // Out-of-range settings are clamped.
        rx.set_counter_window(CounterWindow {
            max_step: 0,
            resync_frames: 0,
            resync_after_ms: 5,
            period_ms: 10,
        });
        assert_eq!(rx.counter_window().max_step, 1);
        assert_eq!(rx.counter_window().resync_frames, 1);
    }

    #[test]
    fn counter_wraps_and_all_16_values_are_accepted_in_sequence() {
        let mut tx = c();
        let mut rx = c();
        for k in 0..40u32 {
            let f = tx
                .encode(
                    "GW_CSB_CMD",
                    &[("CsbSolenoidDuty", 40.0), ("DogEnable", 1.0)],
                )
                .unwrap();
            assert_eq!(u32::from(f.data()[7] & 0xF), k % 16);
            let d = rx.receive(&f).unwrap();
            assert_eq!(d.get("CsbSolenoidDuty"), Some(Some(40.0)));
        }
    }

    #[test]
    fn encode_errors_name_what_is_wrong() {
        let mut codec = c();
        assert!(matches!(
            codec.encode("NOPE", &[]),
            Err(CodecError::UnknownMessage(_))
        ));
        let e = codec.encode("GW_CSB_CMD", &[("Duty", 1.0)]).unwrap_err();
        assert!(e.to_string().contains("Duty"));
        let e = codec
            .encode("GW_CSB_CMD", &[("CsbSolenoidDuty", 120.0)])
            .unwrap_err();
        assert!(e.to_string().contains("CsbSolenoidDuty") && e.to_string().contains("outside"));
        assert!(matches!(
            codec.encode("GW_CSB_CMD", &[("Checksum", 1.0)]),
            Err(CodecError::ChecksumGiven { .. })
        ));
        // None for a signal with n/a is fine; SyncTimeCurve 0xFFFF.
        let f = codec
            .encode_opt("GW_SYNC_STATUS", &[("SyncTimeCurve", None)])
            .unwrap();
        assert_eq!(&f.data()[4..6], &[0xFF, 0xFF]);
        // encode_from changes the SA only.
        let f = codec.encode_from("ETC1", 0x27, &[]).unwrap();
        assert_eq!(f.id(), 0x0CF00227);
    }

    #[test]
    fn encode_decode_roundtrip_on_random_values() {
        let mut codec = c();
        let mut rng = dogsync_base::rng::Rng::new(3);
        for _ in 0..2000 {
            for mi in 0..codec.messages().len() {
                let m = codec.messages()[mi].clone();
                let mut vals: Vec<(&str, f64)> = Vec::new();
                for s in &m.signals {
                    if s.role != Role::Plain {
                        continue;
                    }
                    // Random raw value that is not the n/a pattern and inside the DBC range.
                    let hi = if s.na_capable { s.mask - 1 } else { s.mask } as f64;
                    let raw = (rng.uniform() * (hi + 1.0)).floor();
                    let v = s.scale.to_phys(raw);
                    if v < s.min || v > s.max {
                        continue;
                    }
                    vals.push((s.name.as_str(), v));
                }
                let f = codec.encode(&m.name, &vals).unwrap();
                let d = codec.decode(&f).unwrap();
                for (n, v) in &vals {
                    assert_eq!(d.get(n), Some(Some(*v)), "{}.{}", m.name, n);
                }
            }
        }
    }

    #[test]
    fn decode_never_panics_on_random_bytes() {
        let codec = c();
        let mut rng = dogsync_base::rng::Rng::new(99);
        let ids = [
            0x8CFF1080u32,
            0x8CF00400,
            0x98FF2103,
            0x0000_0123,
            0x8C010305,
        ];
        let mut n = 0usize;
        for i in 0..200_000 {
            let len = (rng.uniform() * 72.0) as usize;
            let mut b: Vec<u8> = (0..len).map(|_| (rng.uniform() * 256.0) as u8).collect();
            if i % 2 == 0 && b.len() >= 12 {
                b[..4].copy_from_slice(&ids[i % ids.len()].to_le_bytes());
                b.truncate(12);
            }
            n += codec.decode_bytes(&b);
            assert_eq!(decode(&b), codec.decode_bytes(&b));
        }
        assert!(n > 0, "some random frames must decode");
    }

    #[test]
    fn every_receive_error_has_its_fault_kind_and_no_other_error_has_one() {
        type Is = fn(&CodecError) -> bool;
        let err = |r: Result<Decoded<'_>, CodecError>| r.map(|_| ()).unwrap_err();
        let mut tx = c();
        let mut rx = c();
        let f = tx
            .encode("GBX_SENSORS", &[("InputShaftSpeed", 1000.0)])
            .unwrap();
        let mut flipped = f.data().to_vec();
        flipped[0] ^= 0x01;
        let mut seen: Vec<(CodecError, Is, RxFault)> = vec![
            (
                err(rx.receive(&Frame::new_extended(0x0CFF3003, f.data()).unwrap())),
                |e| matches!(e, CodecError::UnknownFrame { .. }),
                RxFault::UnknownFrame,
            ),
            (
                err(rx.receive(&Frame::new_remote(f.id(), true, 8).unwrap())),
                |e| matches!(e, CodecError::NotData { .. }),
                RxFault::NotData,
            ),
            (
                err(rx.receive(&Frame::new_extended(f.id(), &f.data()[..7]).unwrap())),
                |e| matches!(e, CodecError::WrongLength { .. }),
                RxFault::WrongLength,
            ),
            (
                err(rx.receive(&Frame::new_extended(f.id(), &flipped).unwrap())),
                |e| matches!(e, CodecError::BadChecksum { .. }),
                RxFault::BadChecksum,
            ),
        ];
        rx.receive(&f).unwrap();
        seen.push((
            err(rx.receive(&f)),
            |e| matches!(e, CodecError::RepeatedCounter { .. }),
            RxFault::RepeatedCounter,
        ));
        // counter 7 after the accepted 0: outside the window +1…+3
        let ahead = sensor_frames(8).pop().unwrap();
        seen.push((
            err(rx.receive(&ahead)),
            |e| matches!(e, CodecError::CounterOutOfWindow { .. }),
            RxFault::CounterOutOfWindow,
        ));
        let mux = "VERSION \"\"\n\nBS_:\n\nBU_: A\n\nBO_ 100 M: 2 A\n SG_ Sel M : 0|8@1+ (1,0) [0|0] \"\" A\n SG_ V m1 : 8|8@1+ (1,0) [0|0] \"\" A\n";
        let mut m = Codec::from_strs(&[("t", mux)]).unwrap();
        seen.push((
            err(m.receive(&Frame::new_standard(100, &[2, 42]).unwrap())),
            |e| matches!(e, CodecError::UnknownMux { .. }),
            RxFault::UnknownMux,
        ));
        for (e, is, kind) in &seen {
            assert!(is(e), "{kind:?}: the frame gave {e:?}");
            assert_eq!(e.rx_fault(), Some(*kind), "{e:?}");
        }
        // the errors of loading DBC files and of encoding are no receive faults
        let two = "VERSION \"\"\n\nBS_:\n\nBU_: A\n\nBO_ 1 One: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\n\nBO_ 1 Two: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\n";
        let others = [
            tx.encode("NOPE", &[]).unwrap_err(),
            tx.encode("GW_CSB_CMD", &[("Duty", 1.0)]).unwrap_err(),
            tx.encode("GW_CSB_CMD", &[("CsbSolenoidDuty", 120.0)])
                .unwrap_err(),
            tx.encode("GW_CSB_CMD", &[("Checksum", 1.0)]).unwrap_err(),
            Codec::new(dbc::parse_str_as(two, "t", false).unwrap()).unwrap_err(),
        ];
        assert!(
            matches!(
                &others,
                [
                    CodecError::UnknownMessage(_),
                    CodecError::UnknownSignal { .. },
                    CodecError::BadValue { .. },
                    CodecError::ChecksumGiven { .. },
                    CodecError::Duplicate { .. },
                ]
            ),
            "{others:?}"
        );
        for e in &others {
            assert_eq!(e.rx_fault(), None, "{e:?}");
        }
    }
}

#[cfg(test)]
mod contract_tests {
    use super::*;

    /// The wire contract (shared/spec/can-interface.md) transcribed independently of the DBC files:
    /// (message, id, [(signal, start, length, factor, offset)]).
    #[allow(clippy::type_complexity)]
    const CONTRACT: &[(&str, u32, &[(&str, u16, u8, f64, f64)])] = &[
        ("EEC1", 0x0CF00400, &[("EngSpeed", 24, 16, 0.125, 0.0)]),
        (
            "CCVS1",
            0x18FEF100,
            &[("WheelBasedVehicleSpeed", 8, 16, 1.0 / 256.0, 0.0)],
        ),
        ("TC1", 0x0C010305, &[("TransRqedGear", 16, 8, 1.0, -125.0)]),
        (
            "ETC1",
            0x0CF00203,
            &[
                ("TransShiftInProcess", 4, 2, 1.0, 0.0),
                ("TransOutputShaftSpeed", 8, 16, 0.125, 0.0),
                ("TransInputShaftSpeed", 40, 16, 0.125, 0.0),
            ],
        ),
        (
            "ETC2",
            0x18F00503,
            &[
                ("TransSelectedGear", 0, 8, 1.0, -125.0),
                ("TransActualGearRatio", 8, 16, 0.001, 0.0),
                ("TransCurrentGear", 24, 8, 1.0, -125.0),
            ],
        ),
        (
            "GBX_SENSORS",
            0x0CFF1080,
            &[
                ("InputShaftSpeed", 0, 16, 0.125, 0.0),
                ("OutputShaftSpeed", 16, 16, 0.125, 0.0),
                ("CsbChamberPressure", 32, 16, 0.05, 0.0),
                ("ClutchPosition", 48, 8, 0.4, 0.0),
                ("Counter", 56, 4, 1.0, 0.0),
                ("Checksum", 60, 4, 1.0, 0.0),
            ],
        ),
        (
            "GBX_STATUS",
            0x0CFF1180,
            &[
                ("RequestedGear", 0, 8, 1.0, -125.0),
                ("CurrentGear", 8, 8, 1.0, -125.0),
                ("ShiftPhase", 16, 4, 1.0, 0.0),
                ("SplitShifting", 20, 2, 1.0, 0.0),
                ("RangeShifting", 22, 2, 1.0, 0.0),
                ("MainShiftPosition", 24, 8, 0.01, -1.25),
                ("SplitPosition", 32, 8, 0.01, -1.25),
                ("RangePosition", 40, 8, 0.01, -1.25),
                ("Counter", 56, 4, 1.0, 0.0),
                ("Checksum", 60, 4, 1.0, 0.0),
            ],
        ),
        (
            "GW_CSB_CMD",
            0x0CFF2003,
            &[
                ("CsbSolenoidDuty", 0, 8, 0.4, 0.0),
                ("DogEnable", 8, 2, 1.0, 0.0),
                ("SyncMode", 10, 2, 1.0, 0.0),
                ("SyncPhase", 12, 4, 1.0, 0.0),
                ("Counter", 56, 4, 1.0, 0.0),
                ("Checksum", 60, 4, 1.0, 0.0),
            ],
        ),
        (
            "GW_SYNC_STATUS",
            0x18FF2103,
            &[
                ("EstChamberPressure", 0, 16, 0.05, 0.0),
                ("MismatchSpeed", 16, 16, 1.0 / 128.0, -256.0),
                ("SyncTimeCurve", 32, 16, 1.0, 0.0),
            ],
        ),
    ];

    #[test]
    fn dbc_files_describe_exactly_the_contract() {
        // The files on disk, not only the compiled-in copies.
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
        let codec = Codec::from_files(&[
            format!("{root}/dbc/vehicle.dbc"),
            format!("{root}/dbc/gearbox.dbc"),
        ])
        .unwrap();
        for (name, id, sigs) in CONTRACT {
            let m = &codec.messages()[codec.message_id(name).unwrap().0 as usize];
            assert_eq!((m.id, m.extended, m.size), (*id, true, 8), "{name}");
            for (sname, start, len, factor, offset) in sigs.iter() {
                let s = &m.signals[m
                    .signal_index(sname)
                    .unwrap_or_else(|| panic!("{name}.{sname}"))];
                assert_eq!(
                    (s.start_bit, s.size, s.order),
                    (*start, *len, dbc::Order::Little),
                    "{name}.{sname}"
                );
                assert_eq!(s.kind, dbc::Kind::Unsigned, "{name}.{sname}");
                assert!(
                    (s.scale.factor() - factor).abs() < 1e-12,
                    "{name}.{sname} factor"
                );
                assert!(
                    (s.scale.offset() - offset).abs() < 1e-12,
                    "{name}.{sname} offset"
                );
            }
            if sigs.iter().any(|s| s.0 == "Checksum") {
                assert!(m.tsc1.is_some(), "{name} has TSC1 protection");
            }
        }
        // Units on the physical signals.
        let unit = |m: &str, s: &str| {
            let r = codec.signal_ref(m, s).unwrap();
            codec.message(r.msg).signals[r.sig as usize].unit.clone()
        };
        assert_eq!(unit("EEC1", "EngSpeed"), "rpm");
        assert_eq!(unit("CCVS1", "WheelBasedVehicleSpeed"), "km/h");
        assert_eq!(unit("GBX_SENSORS", "CsbChamberPressure"), "kPa");
        assert_eq!(unit("GW_CSB_CMD", "CsbSolenoidDuty"), "%");
        assert_eq!(unit("GW_SYNC_STATUS", "MismatchSpeed"), "rad/s");
        assert_eq!(unit("GW_SYNC_STATUS", "SyncTimeCurve"), "ms");
        // The compiled-in copies are the same files.
        assert_eq!(
            VEHICLE_DBC,
            std::fs::read_to_string(format!("{root}/dbc/vehicle.dbc")).unwrap()
        );
        assert_eq!(
            GEARBOX_DBC,
            std::fs::read_to_string(format!("{root}/dbc/gearbox.dbc")).unwrap()
        );
    }

    #[test]
    fn without_j1939_29_bit_ids_match_exactly_and_never_collide() {
        // two ids of one PGN and source address (priority differs): distinct messages, not a collision
        let text = "VERSION \"\"\n\nBS_:\n\nBU_: A\n\nBO_ 2147483649 One: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\n\n\
BO_ 2214592513 Two: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\n";
        let c = Codec::from_strs(&[("t", text)]).unwrap();
        let one = Frame::new_extended(0x1, &[7; 8]).unwrap();
        let two = Frame::new_extended(0x0400_0001, &[7; 8]).unwrap();
        assert_eq!(c.decode(&one).unwrap().message.name, "One");
        assert_eq!(c.decode(&two).unwrap().message.name, "Two");
        // another source address is another id
        assert!(matches!(
            c.decode(&Frame::new_extended(0x2, &[0; 8]).unwrap()),
            Err(CodecError::UnknownFrame { .. })
        ));
        // with J1939 asked for, they share PGN 0 and SA 1: refused as a collision
        let forced = Codec::new(dbc::parse_str_as(text, "t", true).unwrap());
        assert!(matches!(forced, Err(CodecError::Duplicate { .. })));
    }

    #[test]
    fn unknown_multiplexor_value_is_refused() {
        let text = "VERSION \"\"\n\nBS_:\n\nBU_: A\n\nBO_ 100 M: 2 A\n SG_ Sel M : 0|8@1+ (1,0) [0|0] \"\" A\n SG_ V m1 : 8|8@1+ (1,0) [0|0] \"\" A\n";
        let c = Codec::from_strs(&[("t", text)]).unwrap();
        let f = Frame::new_standard(100, &[1, 42]).unwrap();
        let d = c.decode(&f).unwrap();
        assert_eq!(d.get("V"), Some(Some(42.0)));
        let e = c
            .decode(&Frame::new_standard(100, &[2, 42]).unwrap())
            .unwrap_err();
        assert!(matches!(e, CodecError::UnknownMux { value: 2, .. }), "{e}");
    }
}
