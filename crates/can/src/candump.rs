//! candump logs: a streaming reader for both forms people have — `candump -l/-L` files
//! `(sec.usec) iface ID#DATA` and the default screen form `  vcan0  0CFF1080   [8]  A0 0F …` — including
//! CAN FD (`##` + flags nibble), RTR and error frames; and a writer of the `-l` form with rotation by size.
//!
//! The reader keeps constant memory (one reusable line buffer, capped length). A malformed line is an
//! error naming its line number and the reason; by default it is skipped and counted, in strict mode
//! reading stops there.

use super::frame::{Frame, FrameError};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// candump errors.
#[derive(Debug, thiserror::Error)]
pub enum CandumpError {
    /// A line is malformed.
    #[error("line {line}: {reason}")]
    Line {
        /// Line number, 1-based.
        line: u64,
        /// What is wrong.
        reason: LineError,
    },
    /// A line exceeds the line cap.
    #[error("line {line}: longer than the {cap}-byte line cap")]
    TooLong {
        /// Line number, 1-based.
        line: u64,
        /// The cap (bytes).
        cap: usize,
    },
    /// Reading the log failed.
    #[error("reading candump log")]
    Io(#[from] std::io::Error),
    /// An interface name that is empty or longer than 15 bytes.
    #[error("interface name {name:?} is empty or longer than 15 bytes")]
    IfName {
        /// The name.
        name: String,
    },
}

/// Why one candump line (or one `ID#DATA` frame text) does not parse; the texts quoted are the
/// offending tokens of the line. [`CandumpError::Line`] carries it as `reason` and prints it in its
/// own message (so it is not also the error's `source`: a report would print it twice).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    /// The identifier is not hexadecimal.
    #[error("identifier {text:?} is not hexadecimal")]
    IdNotHex {
        /// The identifier as written.
        text: String,
    },
    /// An 11-bit identifier above 0x7FF.
    #[error("11-bit identifier 0x{id:X} is larger than 0x7FF")]
    StandardIdTooLarge {
        /// The identifier.
        id: u32,
    },
    /// A 29-bit identifier with bits above 28 set.
    #[error("29-bit identifier 0x{id:X} has bits above 28 set")]
    ExtendedIdTooLarge {
        /// The identifier.
        id: u32,
    },
    /// The identifier has neither 3 (11-bit) nor 8 (29-bit) hex digits.
    #[error("identifier has {digits} hex digits; candump uses 3 (11-bit) or 8 (29-bit)")]
    IdDigits {
        /// Hex digits it has.
        digits: usize,
    },
    /// The data has an odd number of hex digits.
    #[error("odd number of hex digits in the data")]
    OddHexDigits,
    /// The data is not hexadecimal.
    #[error("data {text:?} is not hexadecimal")]
    DataNotHex {
        /// The data as written.
        text: String,
    },
    /// More than 64 data bytes.
    #[error("more than 64 data bytes")]
    TooManyBytes,
    /// No `#` between identifier and data.
    #[error("frame has no '#' between identifier and data")]
    NoHash,
    /// A CAN FD frame (`##`) without its flags nibble.
    #[error("CAN FD frame lacks the flags nibble after '##'")]
    NoFdFlags,
    /// The CAN FD flags after `##` are not one hex digit.
    #[error("CAN FD flags after '##' must be one hex digit")]
    BadFdFlags,
    /// An error frame marked CAN FD.
    #[error("an error frame cannot be CAN FD")]
    ErrorFrameFd,
    /// An error frame marked as a remote request.
    #[error("an error frame cannot be a remote request")]
    ErrorFrameRemote,
    /// The length of a remote request is not one digit 0–8.
    #[error("remote request length must be one digit 0-8")]
    RemoteLenDigit,
    /// `_` not followed by one raw DLC digit 9–F.
    #[error("'_' must be followed by one raw DLC digit 9-F")]
    RawDlcSuffix,
    /// More than 8 data bytes in a classic frame.
    #[error("{bytes} data bytes in a classic frame (max 8; CAN FD uses '##')")]
    ClassicTooLong {
        /// Data bytes given.
        bytes: usize,
    },
    /// The fields do not make a valid frame.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// The timestamp has no `.`.
    #[error("timestamp has no '.'")]
    TimeNoDot,
    /// The timestamp's seconds are not a number.
    #[error("timestamp seconds {text:?} are not a number")]
    TimeSeconds {
        /// The seconds as written.
        text: String,
    },
    /// The timestamp's fraction is not 1–9 digits.
    #[error("timestamp fraction {text:?} must be 1-9 digits")]
    TimeFraction {
        /// The fraction as written.
        text: String,
    },
    /// The timestamp's seconds overflow.
    #[error("timestamp seconds overflow")]
    TimeOverflow,
    /// The timestamp's `(` is not closed.
    #[error("timestamp '(' is not closed")]
    TimeNotClosed,
    /// A date timestamp (`candump -tA`), which is not read.
    #[error("date timestamps (candump -tA) are not supported; use -l, -L or -ta")]
    DateTimestamp,
    /// The interface name is not UTF-8.
    #[error("interface name is not UTF-8")]
    IfaceNotUtf8,
    /// The interface name is empty or longer than 15 bytes.
    #[error("interface name {name:?} is empty or longer than 15 bytes")]
    IfName {
        /// The name as written.
        name: String,
    },
    /// No interface name after the timestamp.
    #[error("no interface name after the timestamp")]
    NoIface,
    /// No frame after the interface name.
    #[error("no frame after the interface name")]
    NoFrame,
    /// Text after the frame.
    #[error("unexpected text {text:?} after the frame")]
    AfterFrame {
        /// The text.
        text: String,
    },
    /// A log-form line without its `(sec.usec)` timestamp.
    #[error("log form line without a '(sec.usec)' timestamp")]
    NoTimestamp,
    /// A screen-form token that is not there (`what` names it).
    #[error("missing {what}")]
    Missing {
        /// The missing token.
        what: &'static str,
    },
    /// A screen-form line without `[len]` after the identifier.
    #[error("expected '[len]' after the identifier, found {text:?}")]
    NoLength {
        /// What stands there instead.
        text: String,
    },
    /// The screen-form `[len]` is not a number.
    #[error("length {text:?} is not a number")]
    LengthNotNumber {
        /// The length as written.
        text: String,
    },
    /// A remote request on a CAN FD or error frame.
    #[error("remote request on a CAN FD or error frame")]
    RemoteNotClassic,
    /// A malformed `remote request` token.
    #[error("malformed 'remote request'")]
    MalformedRemote,
    /// A remote request longer than 8 bytes.
    #[error("remote request length {len} is larger than 8")]
    RemoteTooLong {
        /// The length given.
        len: usize,
    },
    /// A screen-form data byte that is not two hex digits.
    #[error("data byte {text:?} is not two hex digits")]
    ByteNotTwoDigits {
        /// The byte as written.
        text: String,
    },
    /// A screen-form data byte that is not hexadecimal.
    #[error("data byte {text:?} is not hexadecimal")]
    ByteNotHex {
        /// The byte as written.
        text: String,
    },
    /// The screen-form `[len]` and the data bytes disagree.
    #[error("[{len}] announces {len} bytes but the line has {found}")]
    LengthMismatch {
        /// Bytes announced by `[len]`.
        len: usize,
        /// Bytes on the line.
        found: usize,
    },
    /// Text after the data bytes.
    #[error("unexpected text {text:?} after the data bytes")]
    AfterData {
        /// The text.
        text: String,
    },
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// An interface name stored inline (Linux IFNAMSIZ: at most 15 bytes), so records are `Copy`.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct IfName {
    buf: [u8; 15],
    len: u8,
}

impl IfName {
    /// Build from a string; fails when empty, longer than 15 bytes, or containing whitespace.
    pub fn new(s: &str) -> Result<IfName, CandumpError> {
        let b = s.as_bytes();
        if b.is_empty() || b.len() > 15 || b.iter().any(|c| c.is_ascii_whitespace()) {
            return Err(CandumpError::IfName {
                name: s.to_string(),
            });
        }
        let mut buf = [0u8; 15];
        buf[..b.len()].copy_from_slice(b);
        Ok(IfName {
            buf,
            len: b.len() as u8,
        })
    }
    /// Build from 1..=15 printable ASCII bytes (no whitespace), as checked by the caller.
    #[inline]
    fn from_printable_ascii(b: &[u8]) -> IfName {
        debug_assert!(!b.is_empty() && b.len() <= 15 && b.iter().all(|c| c.is_ascii_graphic()));
        let mut buf = [0u8; 15];
        buf[..b.len()].copy_from_slice(b);
        IfName {
            buf,
            len: b.len() as u8,
        }
    }
    /// The name.
    pub fn as_str(&self) -> &str {
        // Built only from a &str, cut at a char boundary by construction (whole string).
        std::str::from_utf8(&self.buf[..self.len as usize]).unwrap_or("?")
    }
}

impl std::fmt::Debug for IfName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}
impl std::fmt::Display for IfName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One frame of a log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record {
    /// Timestamp as recorded (absolute for `-l`; screen form has one only with `-t…`).
    pub t: Option<Duration>,
    /// The interface the frame was on.
    pub iface: IfName,
    /// The frame.
    pub frame: Frame,
    /// Which form the line was in.
    pub form: Form,
}

/// The two candump line forms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Form {
    /// `(sec.usec) iface ID#DATA` (`candump -l` / `-L`).
    Log,
    /// `  iface  ID   [n]  XX XX …` (default terminal output).
    Screen,
}

const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// Hex digit values; 0xFF = not a hex digit.
static HEX_LUT: [u8; 256] = {
    let mut t = [0xFFu8; 256];
    let mut i = 0;
    while i < 10 {
        t[b'0' as usize + i] = i as u8;
        i += 1;
    }
    let mut i = 0;
    while i < 6 {
        t[b'A' as usize + i] = 10 + i as u8;
        t[b'a' as usize + i] = 10 + i as u8;
        i += 1;
    }
    t
};

#[inline]
fn hex(c: u8) -> Option<u8> {
    let v = HEX_LUT[c as usize];
    (v != 0xFF).then_some(v)
}

fn hex_u32(s: &[u8]) -> Option<u32> {
    if s.is_empty() || s.len() > 8 {
        return None;
    }
    let mut v = 0u32;
    for &c in s {
        v = (v << 4) | hex(c)? as u32;
    }
    Some(v)
}

type Res<T> = Result<T, LineError>;

/// `s` without its first byte when that is `c` (a byte compare, not a `memcmp` call).
#[inline]
fn strip_first(s: &[u8], c: u8) -> Option<&[u8]> {
    match s {
        [f, rest @ ..] if *f == c => Some(rest),
        _ => None,
    }
}

/// `s` without its last byte when that is `c`, else `s`.
#[inline]
fn trim_last(s: &[u8], c: u8) -> &[u8] {
    match s {
        [rest @ .., l] if *l == c => rest,
        _ => s,
    }
}

/// Position of the first `x` in `s`, eight bytes at a time (the lowest zero byte of `word ^ x…x` is
/// found exactly by the borrow trick; higher false positives do not matter).
#[inline]
fn find_byte(s: &[u8], x: u8) -> Option<usize> {
    const LO: u64 = 0x0101_0101_0101_0101;
    const HI: u64 = 0x8080_8080_8080_8080;
    let pat = LO * x as u64;
    let mut chunks = s.chunks_exact(8);
    let mut base = 0;
    for c in &mut chunks {
        let w = u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) ^ pat;
        let z = w.wrapping_sub(LO) & !w & HI;
        if z != 0 {
            return Some(base + (z.trailing_zeros() / 8) as usize);
        }
        base += 8;
    }
    chunks
        .remainder()
        .iter()
        .position(|&c| c == x)
        .map(|p| base + p)
}

/// Identifier text: 3 hex digits = 11-bit, 8 = 29-bit (or an error frame with CAN_ERR_FLAG set).
fn parse_id(s: &[u8]) -> Res<(u32, IdKind)> {
    let v = hex_u32(s).ok_or_else(|| LineError::IdNotHex { text: text(s) })?;
    match s.len() {
        3 => {
            if v > 0x7FF {
                return Err(LineError::StandardIdTooLarge { id: v });
            }
            Ok((v, IdKind::Standard))
        }
        8 => {
            if v & CAN_ERR_FLAG != 0 {
                Ok((v & 0x1FFF_FFFF, IdKind::Error))
            } else if v > 0x1FFF_FFFF {
                Err(LineError::ExtendedIdTooLarge { id: v })
            } else {
                Ok((v, IdKind::Extended))
            }
        }
        n => Err(LineError::IdDigits { digits: n }),
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum IdKind {
    Standard,
    Extended,
    Error,
}

/// Hex bytes with optional `.` separators between bytes.
fn parse_hex_bytes(s: &[u8], out: &mut [u8; 64]) -> Res<usize> {
    // Fast path: plain pairs, as candump writes them.
    if s.len().is_multiple_of(2) && s.len() <= 128 {
        let mut bad = 0u8;
        for (o, p) in out.iter_mut().zip(s.chunks_exact(2)) {
            let (h, l) = (HEX_LUT[p[0] as usize], HEX_LUT[p[1] as usize]);
            bad |= h | l;
            *o = (h << 4) | (l & 0xF);
        }
        if bad & 0xF0 == 0 {
            return Ok(s.len() / 2);
        }
    }
    let mut n = 0;
    let mut i = 0;
    while i < s.len() {
        if s[i] == b'.' {
            i += 1;
            continue;
        }
        if i + 1 >= s.len() {
            return Err(LineError::OddHexDigits);
        }
        let (Some(h), Some(l)) = (hex(s[i]), hex(s[i + 1])) else {
            return Err(LineError::DataNotHex { text: text(s) });
        };
        if n == 64 {
            return Err(LineError::TooManyBytes);
        }
        out[n] = (h << 4) | l;
        n += 1;
        i += 2;
    }
    Ok(n)
}

/// `ID#DATA`, `ID#R[len]`, `ID##<flags>DATA` as in can-utils' `parse_canframe`.
pub fn parse_frame(s: &str) -> Result<Frame, LineError> {
    parse_frame_bytes(s.as_bytes())
}

fn parse_frame_bytes(s: &[u8]) -> Res<Frame> {
    let hash = s.iter().position(|&c| c == b'#').ok_or(LineError::NoHash)?;
    let (id, kind) = parse_id(&s[..hash])?;
    let rest = &s[hash + 1..];
    let ext = kind != IdKind::Standard;
    let mut data = [0u8; 64];
    if let Some(fd) = strip_first(rest, b'#') {
        let (&f, body) = fd.split_first().ok_or(LineError::NoFdFlags)?;
        let flags = hex(f).ok_or(LineError::BadFdFlags)?;
        if kind == IdKind::Error {
            return Err(LineError::ErrorFrameFd);
        }
        let n = parse_hex_bytes(body, &mut data)?;
        return Frame::new_fd(id, ext, &data[..n], flags & 1 != 0, flags & 2 != 0)
            .map_err(LineError::Frame);
    }
    if let Some(r) = strip_first(rest, b'R').or_else(|| strip_first(rest, b'r')) {
        if kind == IdKind::Error {
            return Err(LineError::ErrorFrameRemote);
        }
        let r = match r.iter().position(|&c| c == b'_') {
            Some(p) => &r[..p],
            None => r,
        };
        let dlc = match r {
            [] => 0,
            [d] if d.is_ascii_digit() && *d <= b'8' => d - b'0',
            _ => return Err(LineError::RemoteLenDigit),
        };
        return Frame::new_remote(id, ext, dlc).map_err(LineError::Frame);
    }
    // Classic data, optionally with the `_X` raw-DLC suffix for 8-byte frames.
    let body = match rest.iter().position(|&c| c == b'_') {
        Some(p) => {
            let sfx = &rest[p + 1..];
            if sfx.len() != 1 || hex(sfx[0]).is_none_or(|d| d < 9) {
                return Err(LineError::RawDlcSuffix);
            }
            &rest[..p]
        }
        None => rest,
    };
    let n = parse_hex_bytes(body, &mut data)?;
    if n > 8 {
        return Err(LineError::ClassicTooLong { bytes: n });
    }
    match kind {
        IdKind::Error => Frame::new_error(id, &data[..n]),
        _ => Frame::new(id, ext, &data[..n]),
    }
    .map_err(LineError::Frame)
}

/// `(sec.frac)`; the fraction may have 1..=9 digits (candump writes 6).
fn parse_time(s: &[u8]) -> Res<Duration> {
    let dot = s
        .iter()
        .position(|&c| c == b'.')
        .ok_or(LineError::TimeNoDot)?;
    let (sec, frac) = (&s[..dot], &s[dot + 1..]);
    if sec.is_empty() || sec.len() > 19 || !sec.iter().all(u8::is_ascii_digit) {
        return Err(LineError::TimeSeconds { text: text(sec) });
    }
    if frac.is_empty() || frac.len() > 9 || !frac.iter().all(u8::is_ascii_digit) {
        return Err(LineError::TimeFraction { text: text(frac) });
    }
    let secs = sec
        .iter()
        .try_fold(0u64, |a, &c| {
            a.checked_mul(10)?.checked_add((c - b'0') as u64)
        })
        .ok_or(LineError::TimeOverflow)?;
    let mut nanos = frac.iter().fold(0u32, |a, &c| a * 10 + (c - b'0') as u32);
    for _ in frac.len()..9 {
        nanos *= 10;
    }
    Ok(Duration::new(secs, nanos))
}

fn tokens(s: &[u8]) -> impl Iterator<Item = &[u8]> {
    s.split(|c| *c == b' ' || *c == b'\t')
        .filter(|t| !t.is_empty())
}

fn ifname(tok: &[u8]) -> Res<IfName> {
    let s = std::str::from_utf8(tok).map_err(|_| LineError::IfaceNotUtf8)?;
    IfName::new(s).map_err(|_| LineError::IfName {
        name: s.to_string(),
    })
}

/// Parse one line in either form. `Ok(None)` for blank lines and `#` comments.
pub fn parse_line(line: &str) -> Result<Option<Record>, LineError> {
    parse_line_bytes(line.as_bytes())
}

/// 10^(9 − n): scales a timestamp fraction of n digits to nanoseconds.
const FRAC_SCALE: [u32; 10] = [
    1_000_000_000,
    100_000_000,
    10_000_000,
    1_000_000,
    100_000,
    10_000,
    1_000,
    100,
    10,
    1,
];

/// Fast path for the common `(sec.usec) iface ID#DATA` line with single spaces and nothing after
/// the frame, in one pass over the timestamp and interface; `None` means "use the general parser"
/// (which gives the precise reason for anything malformed).
#[inline]
fn parse_log_fast(b: &[u8]) -> Option<Res<Record>> {
    if b.first() != Some(&b'(') {
        return None;
    }
    // seconds: 1..=18 digits (the general parser handles 19 with its overflow check)
    let mut i = 1;
    let mut secs = 0u64;
    while let Some(&c) = b.get(i) {
        let d = c.wrapping_sub(b'0');
        if d > 9 {
            break;
        }
        if i > 18 {
            return None;
        }
        secs = secs * 10 + d as u64;
        i += 1;
    }
    if i == 1 || b.get(i) != Some(&b'.') {
        return None;
    }
    i += 1;
    let f0 = i;
    let mut frac = 0u32;
    while let Some(&c) = b.get(i) {
        let d = c.wrapping_sub(b'0');
        if d > 9 {
            break;
        }
        if i - f0 == 9 {
            return None;
        }
        frac = frac * 10 + d as u32;
        i += 1;
    }
    let n_frac = i - f0;
    if n_frac == 0 || b.get(i) != Some(&b')') || b.get(i + 1) != Some(&b' ') {
        return None;
    }
    let t = Duration::new(secs, frac * FRAC_SCALE[n_frac]);
    i += 2;
    // interface: 1..=15 printable ASCII bytes up to one space
    let i0 = i;
    while let Some(&c) = b.get(i) {
        if c == b' ' {
            break;
        }
        if c <= b' ' || c >= 0x7F || i - i0 == 15 {
            return None;
        }
        i += 1;
    }
    if i == i0 || b.get(i) != Some(&b' ') {
        return None;
    }
    let iface = IfName::from_printable_ascii(&b[i0..i]);
    let frame = &b[i + 1..];
    let frame = trim_last(frame, b'\r');
    if frame.is_empty() || frame.iter().any(|&c| c == b' ' || c == b'\t') {
        return None;
    }
    Some(parse_frame_bytes(frame).map(|frame| Record {
        t: Some(t),
        iface,
        frame,
        form: Form::Log,
    }))
}

fn parse_line_bytes(line: &[u8]) -> Res<Option<Record>> {
    let line = trim_last(line, b'\n');
    if let Some(r) = parse_log_fast(line) {
        return r.map(Some);
    }
    let mut line = line;
    while let [rest @ .., b'\n' | b'\r'] = line {
        line = rest;
    }
    let trimmed = {
        let start = line
            .iter()
            .position(|c| !c.is_ascii_whitespace())
            .unwrap_or(line.len());
        &line[start..]
    };
    if trimmed.is_empty() || trimmed[0] == b'#' {
        return Ok(None);
    }
    let mut t = None;
    let mut body = trimmed;
    if trimmed[0] == b'(' {
        let close = trimmed
            .iter()
            .position(|&c| c == b')')
            .ok_or(LineError::TimeNotClosed)?;
        let inner = &trimmed[1..close];
        if inner.contains(&b' ') || inner.contains(&b'-') {
            return Err(LineError::DateTimestamp);
        }
        t = Some(parse_time(inner)?);
        body = &trimmed[close + 1..];
    }
    let mut it = tokens(body);
    let iface_tok = it.next().ok_or(LineError::NoIface)?;
    let second = it.next().ok_or(LineError::NoFrame)?;
    if second.contains(&b'#') {
        // Log form; candump may add a direction flag R/T.
        let iface = ifname(iface_tok)?;
        let frame = parse_frame_bytes(second)?;
        match it.next() {
            None => {}
            Some(b"R" | b"T") if it.next().is_none() => {}
            Some(x) => return Err(LineError::AfterFrame { text: text(x) }),
        }
        if t.is_none() {
            return Err(LineError::NoTimestamp);
        }
        return Ok(Some(Record {
            t,
            iface,
            frame,
            form: Form::Log,
        }));
    }
    parse_screen(t, iface_tok, second, &mut it).map(Some)
}

fn parse_screen<'a>(
    t: Option<Duration>,
    iface_tok: &[u8],
    mut id_tok: &'a [u8],
    it: &mut impl Iterator<Item = &'a [u8]>,
) -> Res<Record> {
    let iface = ifname(iface_tok)?;
    let (mut brs, mut esi) = (false, false);
    if id_tok == b"TX" || id_tok == b"RX" {
        // candump -x: direction, then BRS and ESI markers ('B'/'E' or '-').
        let b = it.next().ok_or(LineError::Missing {
            what: "BRS flag after TX/RX",
        })?;
        let e = it.next().ok_or(LineError::Missing {
            what: "ESI flag after TX/RX",
        })?;
        brs = b == b"B";
        esi = e == b"E";
        id_tok = it.next().ok_or(LineError::Missing {
            what: "identifier after the -x flags",
        })?;
    }
    let (id, kind) = parse_id(id_tok)?;
    let len_tok = it.next().ok_or(LineError::Missing {
        what: "'[len]' after the identifier",
    })?;
    let inner = len_tok
        .strip_prefix(b"[")
        .and_then(|s| s.strip_suffix(b"]"))
        .ok_or_else(|| LineError::NoLength {
            text: text(len_tok),
        })?;
    if inner.is_empty() || inner.len() > 2 || !inner.iter().all(u8::is_ascii_digit) {
        return Err(LineError::LengthNotNumber { text: text(inner) });
    }
    let fd = inner.len() == 2;
    let len = inner
        .iter()
        .fold(0usize, |a, &c| a * 10 + (c - b'0') as usize);
    let ext = kind != IdKind::Standard;
    let mut data = [0u8; 64];
    let mut n = 0;
    let mut trailing: Option<&[u8]> = None;
    for tok in it.by_ref() {
        if n == len {
            trailing = Some(tok);
            break;
        }
        if tok == b"remote" {
            if fd || kind == IdKind::Error {
                return Err(LineError::RemoteNotClassic);
            }
            if n != 0 || it.next() != Some(b"request".as_slice()) {
                return Err(LineError::MalformedRemote);
            }
            if len > 8 {
                return Err(LineError::RemoteTooLong { len });
            }
            return Ok(Record {
                t,
                iface,
                frame: Frame::new_remote(id, ext, len as u8).map_err(LineError::Frame)?,
                form: Form::Screen,
            });
        }
        let [h, l] = tok else {
            return Err(LineError::ByteNotTwoDigits { text: text(tok) });
        };
        let (Some(h), Some(l)) = (hex(*h), hex(*l)) else {
            return Err(LineError::ByteNotHex { text: text(tok) });
        };
        if n == 64 {
            return Err(LineError::TooManyBytes);
        }
        data[n] = (h << 4) | l;
        n += 1;
    }
    if n != len {
        return Err(LineError::LengthMismatch { len, found: n });
    }
    if let Some(tr) = trailing {
        // candump -a adds the ASCII view in quotes; -e adds an ERRORFRAME explanation.
        if !(tr.starts_with(b"'") || tr.starts_with(b"ERRORFRAME")) {
            return Err(LineError::AfterData { text: text(tr) });
        }
    }
    let frame = match (kind, fd) {
        (IdKind::Error, _) => Frame::new_error(id, &data[..n]),
        (_, true) => Frame::new_fd(id, ext, &data[..n], brs, esi),
        (_, false) => Frame::new(id, ext, &data[..n]),
    }
    .map_err(LineError::Frame)?;
    Ok(Record {
        t,
        iface,
        frame,
        form: Form::Screen,
    })
}

/// Reader options.
#[derive(Debug, Clone, Copy)]
pub struct ReadOptions {
    /// Stop at the first malformed line instead of skipping it.
    pub strict: bool,
    /// Longest accepted line in bytes (longer lines are errors).
    pub max_line: usize,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            strict: false,
            max_line: 512,
        }
    }
}

/// What a reader has seen so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ReadStats {
    /// Lines read.
    pub lines: u64,
    /// Frames parsed.
    pub records: u64,
    /// Malformed lines skipped (lenient mode).
    pub skipped: u64,
}

/// Streaming candump reader: yields records; malformed lines are skipped and counted (the first
/// few are logged with their line number and reason) unless strict.
pub struct Reader<R> {
    inner: R,
    buf: Vec<u8>,
    opts: ReadOptions,
    stats: ReadStats,
    first_errors: Vec<String>,
    done: bool,
}

/// How many skipped-line errors are kept (and logged) for the summary.
pub const KEPT_ERRORS: usize = 10;

impl<R: BufRead> Reader<R> {
    /// Wrap a buffered reader.
    pub fn new(inner: R, opts: ReadOptions) -> Reader<R> {
        Reader {
            inner,
            buf: Vec::with_capacity(opts.max_line.min(1 << 16)),
            opts,
            stats: ReadStats::default(),
            first_errors: Vec::new(),
            done: false,
        }
    }
    /// Counters so far.
    pub fn stats(&self) -> ReadStats {
        self.stats
    }
    /// The first [`KEPT_ERRORS`] skipped-line messages.
    pub fn first_errors(&self) -> &[String] {
        &self.first_errors
    }

    /// Read one line into `buf` (without the newline); `Ok(false)` at EOF; `Ok(true)` with
    /// `too_long` set when the line exceeded the cap (its bytes are discarded, memory stays bounded).
    fn read_line(&mut self, too_long: &mut bool) -> std::io::Result<bool> {
        self.buf.clear();
        *too_long = false;
        let mut any = false;
        loop {
            let avail = match self.inner.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if avail.is_empty() {
                return Ok(any);
            }
            any = true;
            let (chunk, found) = match find_byte(avail, b'\n') {
                Some(p) => (&avail[..p], Some(p)),
                None => (avail, None),
            };
            if !*too_long {
                if self.buf.len() + chunk.len() > self.opts.max_line {
                    *too_long = true;
                    self.buf.clear();
                } else {
                    self.buf.extend_from_slice(chunk);
                }
            }
            let used = found.map_or(avail.len(), |p| p + 1);
            self.inner.consume(used);
            if found.is_some() {
                return Ok(true);
            }
        }
    }

    fn fail(&mut self, err: CandumpError) -> Option<Result<Record, CandumpError>> {
        if self.opts.strict {
            self.done = true;
            return Some(Err(err));
        }
        self.stats.skipped += 1;
        if self.first_errors.len() < KEPT_ERRORS {
            tracing::warn!(error = %err, "Skipped a malformed candump line.");
            self.first_errors.push(err.to_string());
        }
        None
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<Record, CandumpError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            // fast branch: the whole line is inside the reader's buffer, parse it in place (no copy)
            if let Ok(avail) = self.inner.fill_buf() {
                if let Some(p) = find_byte(avail, b'\n').filter(|&p| p <= self.opts.max_line) {
                    let parsed = parse_line_bytes(&avail[..p]);
                    self.inner.consume(p + 1);
                    self.stats.lines += 1;
                    match parsed {
                        Ok(Some(rec)) => {
                            self.stats.records += 1;
                            return Some(Ok(rec));
                        }
                        Ok(None) => continue,
                        Err(reason) => {
                            let line = self.stats.lines;
                            if let Some(r) = self.fail(CandumpError::Line { line, reason }) {
                                return Some(r);
                            }
                            continue;
                        }
                    }
                }
            }
            let mut too_long = false;
            match self.read_line(&mut too_long) {
                Err(e) => {
                    self.done = true;
                    return Some(Err(CandumpError::Io(e)));
                }
                Ok(false) => {
                    self.done = true;
                    return None;
                }
                Ok(true) => {}
            }
            self.stats.lines += 1;
            let line = self.stats.lines;
            if too_long {
                let cap = self.opts.max_line;
                if let Some(r) = self.fail(CandumpError::TooLong { line, cap }) {
                    return Some(r);
                }
                continue;
            }
            match parse_line_bytes(&self.buf) {
                Ok(Some(rec)) => {
                    self.stats.records += 1;
                    return Some(Ok(rec));
                }
                Ok(None) => {}
                Err(reason) => {
                    if let Some(r) = self.fail(CandumpError::Line { line, reason }) {
                        return Some(r);
                    }
                }
            }
        }
        None
    }
}

/// Open a log file for streaming.
pub fn open(
    path: &Path,
    opts: ReadOptions,
) -> Result<Reader<std::io::BufReader<std::fs::File>>, CandumpError> {
    let f = std::fs::File::open(path).map_err(|e| {
        CandumpError::Io(std::io::Error::new(
            e.kind(),
            format!("{}: {e}", path.display()),
        ))
    })?;
    Ok(Reader::new(
        std::io::BufReader::with_capacity(1 << 16, f),
        opts,
    ))
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// Append the frame in candump's `ID#DATA` form (as can-utils' `sprint_canframe`).
pub fn format_frame(frame: &Frame, out: &mut Vec<u8>) {
    let id = if frame.is_error() {
        frame.id() | CAN_ERR_FLAG
    } else {
        frame.id()
    };
    if frame.is_extended() || frame.is_error() {
        for i in (0..8).rev() {
            out.push(HEX[((id >> (4 * i)) & 0xF) as usize]);
        }
    } else {
        for i in (0..3).rev() {
            out.push(HEX[((id >> (4 * i)) & 0xF) as usize]);
        }
    }
    out.push(b'#');
    if frame.is_rtr() {
        out.push(b'R');
        if frame.dlc() > 0 {
            out.push(HEX[frame.dlc() as usize & 0xF]);
        }
        return;
    }
    if frame.is_fd() {
        out.push(b'#');
        let flags = 0x4 | frame.brs() as u8 | (frame.esi() as u8) << 1; // FDF | BRS | ESI
        out.push(HEX[flags as usize]);
    }
    for &b in frame.data() {
        out.push(HEX[(b >> 4) as usize]);
        out.push(HEX[(b & 0xF) as usize]);
    }
}

/// Append one `candump -l` line: `(SSSSSSSSSS.uuuuuu) iface ID#DATA\n`.
pub fn format_line(t: Duration, iface: &str, frame: &Frame, out: &mut Vec<u8>) {
    use std::io::Write as _;
    let _ = write!(
        out,
        "({:010}.{:06}) {} ",
        t.as_secs(),
        t.subsec_micros(),
        iface
    );
    format_frame(frame, out);
    out.push(b'\n');
}

/// Writer of `candump -l` files, rotating to `stem.1.ext`, `stem.2.ext`, … when a file would exceed
/// `max_bytes`.
pub struct Writer {
    base: PathBuf,
    max_bytes: Option<u64>,
    out: std::io::BufWriter<std::fs::File>,
    written: u64,
    index: u32,
    line: Vec<u8>,
    files: Vec<PathBuf>,
    last_flush: Option<Duration>,
}

/// The writer flushes to the file at least this often in record time, so a crash loses at most
/// about this much of a recording.
pub const FLUSH_INTERVAL: Duration = Duration::from_secs(1);

impl Writer {
    /// Create (truncate) `path`; rotate when a file would grow past `max_bytes`. Always candump,
    /// whatever the extension ([`crate::logfmt::LogRecorder`] records by extension).
    pub fn create(path: &Path, max_bytes: Option<u64>) -> std::io::Result<Writer> {
        let f = std::fs::File::create(path)
            .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", path.display())))?;
        Ok(Writer {
            base: path.to_path_buf(),
            max_bytes,
            out: std::io::BufWriter::with_capacity(1 << 16, f),
            written: 0,
            index: 0,
            line: Vec::with_capacity(256),
            files: vec![path.to_path_buf()],
            last_flush: None,
        })
    }

    /// Path of rotated file number `n` (0 = the base path).
    pub fn rotated_path(base: &Path, n: u32) -> PathBuf {
        if n == 0 {
            return base.to_path_buf();
        }
        let stem = base
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let name = match base.extension() {
            Some(ext) => format!("{stem}.{n}.{}", ext.to_string_lossy()),
            None => format!("{stem}.{n}"),
        };
        base.with_file_name(name)
    }

    /// Append one frame.
    pub fn write(&mut self, t: Duration, iface: &str, frame: &Frame) -> std::io::Result<()> {
        self.line.clear();
        format_line(t, iface, frame, &mut self.line);
        if let Some(max) = self.max_bytes {
            if self.written > 0 && self.written + self.line.len() as u64 > max {
                self.rotate()?;
            }
        }
        self.out.write_all(&self.line)?;
        self.written += self.line.len() as u64;
        match self.last_flush {
            None => self.last_flush = Some(t),
            Some(l) if t.saturating_sub(l) >= FLUSH_INTERVAL => {
                self.out.flush()?;
                self.last_flush = Some(t);
            }
            Some(_) => {}
        }
        Ok(())
    }

    fn rotate(&mut self) -> std::io::Result<()> {
        self.out.flush()?;
        self.index += 1;
        let p = Self::rotated_path(&self.base, self.index);
        let f = std::fs::File::create(&p)
            .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", p.display())))?;
        self.out = std::io::BufWriter::with_capacity(1 << 16, f);
        self.written = 0;
        tracing::info!(file = %p.display(), "Rotated the candump recording to a new file.");
        self.files.push(p);
        Ok(())
    }

    /// Flush buffered lines to the file.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    /// Files written so far, in order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

impl Drop for Writer {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(line: &str) -> Record {
        parse_line(line).unwrap().unwrap()
    }

    #[test]
    fn log_form_contract_example() {
        let r = rec("(1702468800.010000) vcan1 0CFF1080#A00F0000E01F00A5");
        assert_eq!(r.t, Some(Duration::new(1702468800, 10_000_000)));
        assert_eq!(r.iface.as_str(), "vcan1");
        assert_eq!(r.form, Form::Log);
        assert!(r.frame.is_extended());
        assert_eq!(r.frame.id(), 0x0CFF1080);
        assert_eq!(r.frame.data(), &[0xA0, 0x0F, 0, 0, 0xE0, 0x1F, 0x00, 0xA5]);
    }

    #[test]
    fn log_form_variants() {
        let r = rec("(0.5) can0 123#");
        assert_eq!(
            (r.frame.id(), r.frame.len(), r.frame.is_extended()),
            (0x123, 0, false)
        );
        assert_eq!(r.t, Some(Duration::from_millis(500)));
        let r = rec("(1.000001) can0 123#11.22.33 R");
        assert_eq!(r.frame.data(), &[0x11, 0x22, 0x33]);
        let r = rec("(1.0) can0 00000123#R4");
        assert!(r.frame.is_rtr() && r.frame.is_extended());
        assert_eq!(r.frame.dlc(), 4);
        let r = rec("(1.0) can0 123#R");
        assert_eq!(r.frame.dlc(), 0);
        let r = rec("(1.0) can0 20000080#0000000000000000");
        assert!(r.frame.is_error());
        assert_eq!(r.frame.id(), 0x80);
        let r = rec("(1.0) can0 123##311223344556677889900AABB");
        assert!(r.frame.is_fd() && r.frame.brs() && r.frame.esi());
        assert_eq!(r.frame.len(), 12);
        let r = rec("(1.0) can0 1122334455667788_C"
            .replace("1122", "123#1122")
            .as_str());
        assert_eq!(r.frame.len(), 8);
    }

    #[test]
    fn screen_form_variants() {
        let r = rec("  vcan0  0CFF1080   [8]  A0 0F 00 00 E0 1F 00 A5");
        assert_eq!(r.form, Form::Screen);
        assert_eq!(r.t, None);
        assert_eq!(r.frame.id(), 0x0CFF1080);
        assert_eq!(r.frame.data()[7], 0xA5);
        let r = rec(" (1702468800.010000)  vcan0  123   [2]  01 02   '..'");
        assert_eq!(r.t.unwrap().as_secs(), 1702468800);
        assert_eq!(r.frame.data(), &[1, 2]);
        let r = rec("  vcan0  123   [4]  remote request");
        assert!(r.frame.is_rtr());
        assert_eq!(r.frame.dlc(), 4);
        let r = rec("  can0  123  [12]  00 11 22 33 44 55 66 77 88 99 AA BB");
        assert!(r.frame.is_fd() && r.frame.len() == 12);
        let r = rec("  can0  TX B -  123  [02]  00 11");
        assert!(r.frame.is_fd() && r.frame.brs() && !r.frame.esi());
        let r = rec("  can0  20000004   [8]  00 04 00 00 00 00 00 00   ERRORFRAME");
        assert!(r.frame.is_error());
        let r = rec("  vcan0  123   [0] ");
        assert_eq!(r.frame.len(), 0);
    }

    #[test]
    fn blank_and_comments_are_not_records() {
        assert_eq!(parse_line(""), Ok(None));
        assert_eq!(parse_line("   \r\n"), Ok(None));
        assert_eq!(parse_line("# comment"), Ok(None));
    }

    #[test]
    fn malformed_lines_give_reasons() {
        let cases = [
            ("(1.0) can0 12#00", "hex digits"),
            ("(1.0) can0 123#0", "odd"),
            ("(1.0) can0 800#00", "0x7FF"),
            ("(1.0) can0 123#001122334455667788", "classic"),
            ("(1.0) can0 123##", "flags"),
            ("(1.0) can0 123##000112233445566778899", "CAN FD length"),
            ("(1.0 can0 123#00", "not closed"),
            ("(x.0) can0 123#00", "seconds"),
            ("(1.0) can0", "no frame"),
            ("(1.0) can0 123#00 junk", "unexpected"),
            ("can0 123#00", "timestamp"),
            ("  vcan0  123   [3]  01 02", "announces 3"),
            ("  vcan0  123   [2]  01 0G", "hexadecimal"),
            ("  vcan0  123   8  01", "[len]"),
            ("(1.0) averyveryverylongname 123#00", "15 bytes"),
            ("(2023-12-13 10:00:00.000000) can0 123#00", "-tA"),
            ("(1.0) can0 5FFFFFFF#00", "bits above 28"),
        ];
        for (line, want) in cases {
            let e = parse_line(line).unwrap_err().to_string();
            assert!(e.contains(want), "{line:?}: {e:?} should mention {want:?}");
        }
    }

    /// The reason of a malformed line carries the offending values, and the reader's error the
    /// line number, for callers that act on them rather than print them.
    #[test]
    fn malformed_line_errors_carry_values_and_line_numbers() {
        assert_eq!(
            parse_line("(1.0) can0 800#00"),
            Err(LineError::StandardIdTooLarge { id: 0x800 })
        );
        assert_eq!(
            parse_line("(1.0) can0 12#00"),
            Err(LineError::IdDigits { digits: 2 })
        );
        assert_eq!(
            parse_line("  vcan0  123   [3]  01 02"),
            Err(LineError::LengthMismatch { len: 3, found: 2 })
        );
        assert_eq!(
            parse_line("(1.0) can0 123#00 junk"),
            Err(LineError::AfterFrame {
                text: "junk".into()
            })
        );
        assert_eq!(
            parse_line("(1.0) can0 123#001122334455667788"),
            Err(LineError::ClassicTooLong { bytes: 9 })
        );
        let text = "(1.0) can0 123#00\n\n(2.0) can0 123#0G\n";
        let mut r = Reader::new(
            text.as_bytes(),
            ReadOptions {
                strict: true,
                ..ReadOptions::default()
            },
        );
        assert!(r.next().unwrap().is_ok());
        match r.next() {
            Some(Err(CandumpError::Line {
                line: 3,
                reason: LineError::DataNotHex { text },
            })) => assert_eq!(text, "0G"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn find_byte_agrees_with_position() {
        let mut rng = dogsync_base::rng::Rng::new(7);
        for len in 0..40 {
            for _ in 0..50 {
                let s: Vec<u8> = (0..len)
                    .map(|_| {
                        [b'\n', b'a', 0x0A ^ 0x80, 0xFF, 0x09][(rng.uniform() * 5.0) as usize % 5]
                    })
                    .collect();
                assert_eq!(
                    find_byte(&s, b'\n'),
                    s.iter().position(|&c| c == b'\n'),
                    "{s:?}"
                );
            }
        }
    }

    /// Lines inside the reader's buffer take the in-place branch, lines across its boundary the
    /// copying one: both give the same records, counts, line numbers and reasons, and the cap.
    #[test]
    fn buffer_boundaries_do_not_change_what_is_read() {
        let mut text = String::new();
        for k in 0..60 {
            match k % 7 {
                3 => text.push_str("bad line here\n"),
                5 => text.push_str(&format!("({k}.5) can0 {}#00\n", "1".repeat(40))),
                6 => text.push_str("# comment\n\n"),
                _ => text.push_str(&format!(
                    "({k}.000100) vcan{} 1{:02X}#0011{k:02X}\r\n",
                    k % 3,
                    k
                )),
            }
        }
        text.push_str("(99.0) can0 7FF#01"); // last line without a newline
        let opts = ReadOptions {
            strict: false,
            max_line: 48,
        };
        let read = |cap: usize| {
            let mut r = Reader::new(
                std::io::BufReader::with_capacity(cap, text.as_bytes()),
                opts,
            );
            let recs: Vec<Record> = r.by_ref().map(|x| x.unwrap()).collect();
            (recs, r.stats(), r.first_errors().to_vec())
        };
        let big = read(1 << 16);
        // 60 lines: 9 malformed, 8 over the cap, 8 comment + blank pairs, 35 frames; plus the last
        assert_eq!(big.0.len(), 36, "{:?}", big.1);
        assert_eq!(
            big.1,
            ReadStats {
                lines: 69,
                records: 36,
                skipped: 17
            }
        );
        assert_eq!(big.0.last().unwrap().frame.id(), 0x7FF);
        assert!(big.2[0].starts_with("line 4:"), "{:?}", big.2);
        assert!(
            big.2[1].contains("line 6") && big.2[1].contains("48"),
            "{:?}",
            big.2
        );
        for cap in [1, 7, 13, 31, 64] {
            assert_eq!(read(cap), big, "buffer capacity {cap}");
        }
    }

    #[test]
    fn reader_skips_and_counts_or_stops_when_strict() {
        let text = "(1.0) can0 123#00\nbad line here\n\n(2.0) can0 124#01\n(3.0) can0 zz#\n(4.0) can0 125#02";
        let r = Reader::new(text.as_bytes(), ReadOptions::default());
        let mut r = r;
        let ids: Vec<u32> = r.by_ref().map(|x| x.unwrap().frame.id()).collect();
        assert_eq!(ids, vec![0x123, 0x124, 0x125]);
        assert_eq!(
            r.stats(),
            ReadStats {
                lines: 6,
                records: 3,
                skipped: 2
            }
        );
        assert!(
            r.first_errors()[0].starts_with("line 2:"),
            "{:?}",
            r.first_errors()
        );
        assert!(r.first_errors()[1].starts_with("line 5:"));

        let mut r = Reader::new(
            text.as_bytes(),
            ReadOptions {
                strict: true,
                ..Default::default()
            },
        );
        assert!(r.next().unwrap().is_ok());
        let e = r.next().unwrap().unwrap_err().to_string();
        assert!(e.starts_with("line 2:"), "{e}");
        assert!(r.next().is_none(), "strict stops at the first bad line");
    }

    #[test]
    fn overlong_lines_are_capped_and_reading_continues() {
        let long = format!("(1.0) can0 123#{}\n", "00".repeat(5000));
        let text = format!("(0.5) can0 001#\n{long}(2.0) can0 002#\n");
        let mut r = Reader::new(
            std::io::BufReader::with_capacity(64, text.as_bytes()),
            ReadOptions {
                strict: false,
                max_line: 100,
            },
        );
        let ids: Vec<u32> = r.by_ref().map(|x| x.unwrap().frame.id()).collect();
        assert_eq!(ids, vec![1, 2]);
        assert!(r.first_errors()[0].contains("line 2") && r.first_errors()[0].contains("100-byte"));
        assert!(r.buf.capacity() <= 4096, "buffer stayed bounded");
    }

    #[test]
    fn format_line_pads_the_seconds_to_ten_digits() {
        let frame =
            Frame::new_extended(0x0CFF1080, &[0xA0, 0x0F, 0, 0, 0xE0, 0x1F, 0, 0xA5]).unwrap();
        let mut out = Vec::new();
        format_line(Duration::from_micros(1_500_000), "can0", &frame, &mut out);
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "(0000000001.500000) can0 0CFF1080#A00F0000E01F00A5\n"
        );
    }

    #[test]
    fn random_lines_never_panic() {
        let mut rng = dogsync_base::rng::Rng::new(5);
        let alphabet = b"0123456789ABCDEFabcdef#R.()_ []'\t-xTXvcan";
        let seeds = [
            "(1702468800.010000) vcan1 0CFF1080#A00F0000E01F00A5",
            "  vcan0  0CFF1080   [8]  A0 0F 00 00 E0 1F 00 A5",
            "(1.0) can0 123##311223344556677889900AABB",
        ];
        for i in 0..200_000 {
            let line: String = if i % 2 == 0 {
                // Mutate a valid line.
                let mut b = seeds[i % 3].as_bytes().to_vec();
                for _ in 0..1 + (rng.uniform() * 4.0) as usize {
                    let p = (rng.uniform() * b.len() as f64) as usize % b.len();
                    match (rng.uniform() * 3.0) as u8 {
                        0 => {
                            b[p] = alphabet
                                [(rng.uniform() * alphabet.len() as f64) as usize % alphabet.len()]
                        }
                        1 => {
                            b.remove(p);
                            if b.is_empty() {
                                b.push(b'(');
                            }
                        }
                        _ => b.insert(p, alphabet[p % alphabet.len()]),
                    }
                }
                String::from_utf8_lossy(&b).into_owned()
            } else {
                let n = (rng.uniform() * 80.0) as usize;
                (0..n)
                    .map(|_| {
                        alphabet[(rng.uniform() * alphabet.len() as f64) as usize % alphabet.len()]
                            as char
                    })
                    .collect()
            };
            let _ = parse_line(&line);
        }
        // Arbitrary bytes through the reader.
        let bytes: Vec<u8> = (0..100_000)
            .map(|_| (rng.uniform() * 256.0) as u8)
            .collect();
        let r = Reader::new(bytes.as_slice(), ReadOptions::default());
        assert_eq!(
            r.filter(|x| x.is_err()).count(),
            0,
            "lenient reader only yields records"
        );
    }

    #[test]
    fn writer_rotates_by_size_and_files_read_back() {
        let dir = std::env::temp_dir().join(format!("dogsync-candump-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let base = dir.join("rec.log");
        let mut w = Writer::create(&base, Some(200)).unwrap();
        let f = Frame::new_extended(0x0CFF1080, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        for i in 0..20u64 {
            w.write(Duration::from_millis(10 * i), "vcan1", &f).unwrap();
        }
        w.flush().unwrap();
        let files = w.files().to_vec();
        drop(w);
        // "(0000000000.000000) vcan1 0CFF1080#0102030405060708\n" is 52 bytes: 3 per 200-byte file.
        assert_eq!(files.len(), 7, "{files:?}");
        assert_eq!(files[1], dir.join("rec.1.log"));
        let mut n = 0;
        for p in &files {
            assert!(std::fs::metadata(p).unwrap().len() <= 200);
            for r in open(
                p,
                ReadOptions {
                    strict: true,
                    ..Default::default()
                },
            )
            .unwrap()
            {
                let r = r.unwrap();
                assert_eq!(r.t, Some(Duration::from_millis(10 * n)));
                assert_eq!(r.frame, f);
                n += 1;
            }
        }
        assert_eq!(n, 20);
        // Lines reach the file within FLUSH_INTERVAL of record time, without an explicit flush.
        let p = dir.join("live.log");
        let mut w = Writer::create(&p, None).unwrap();
        w.write(Duration::from_secs(10), "vcan1", &f).unwrap();
        w.write(Duration::from_millis(10_500), "vcan1", &f).unwrap();
        assert_eq!(std::fs::metadata(&p).unwrap().len(), 0, "buffered");
        w.write(Duration::from_secs(11), "vcan1", &f).unwrap();
        assert_eq!(
            std::fs::metadata(&p).unwrap().len(),
            3 * 52,
            "flushed after 1 s"
        );
        drop(w);
        std::fs::remove_dir_all(&dir).ok();
    }
}
