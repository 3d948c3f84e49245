//! Vector ASC logs (CANoe/CANalyzer "ASCII logging"): header (`date`, `base hex|dec  timestamps
//! absolute|relative`, `Begin Triggerblock <date>`), classic lines
//! `   1.234567 1  18FEF100x       Rx   d 8 01 02 03 04 05 06 07 08 …`, remote (`r [dlc]`),
//! `ErrorFrame`, and CAN FD lines `   1.234567 CANFD   1 Rx   123  [name] 1 0 f 64 <data> …`.
//!
//! Timestamps are seconds since the trigger block's (else the `date` line's) start, read exactly to
//! the nanosecond; the header date (millisecond resolution, taken as UTC) makes them absolute. Lines
//! that are other events (statistics, chip status, comments, J1939 TP) are passed over; a line that
//! starts like a frame but does not parse is malformed (skipped and counted, or the error in strict
//! mode). The direction (Rx/Tx) is not kept.

use super::types::{
    check_vector_time, civil_from_days, days_from_civil, ChannelMap, Format, LogError,
};
use crate::candump::{Form, IfName, ReadStats, Record, KEPT_ERRORS};
use crate::frame::{is_fd_len, Frame};
use std::io::{BufRead, Write};
use std::time::Duration;

/// Longest line read (longer ones are malformed; memory stays bounded).
pub const MAX_LINE: usize = 4096;

/// Does this start of a file look like an ASC log?
pub fn looks_like_asc(head: &[u8]) -> bool {
    let s = String::from_utf8_lossy(&head[..head.len().min(2048)]);
    let mut seen = 0;
    for l in s.lines().take(12) {
        let l = l.trim().to_ascii_lowercase();
        if l.starts_with("date ")
            || l.starts_with("base hex")
            || l.starts_with("base dec")
            || l.starts_with("begin triggerblock")
            || l.contains("internal events logged")
        {
            seen += 1;
        }
    }
    seen >= 1 && (s.trim_start().to_ascii_lowercase().starts_with("date ") || seen >= 2)
}

const MONTHS: [(&str, u32); 16] = [
    ("jan", 1),
    ("feb", 2),
    ("mar", 3),
    ("apr", 4),
    ("may", 5),
    ("jun", 6),
    ("jul", 7),
    ("aug", 8),
    ("sep", 9),
    ("oct", 10),
    ("nov", 11),
    ("dec", 12),
    ("mär", 3),
    ("mai", 5),
    ("okt", 10),
    ("dez", 12),
];
const MONTH_NAMES: [&str; 12] = [
    "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
];
const DAY_NAMES: [&str; 7] = ["Sun", "Mon", "Tue", "Wed", "Thu", "Fri", "Sat"];

pub use super::types::{AscLineError, BadDate};

/// `Wed Dec 13 12:00:00.000 pm 2023` / `Wed Dec 13 12:00:00 2023` / `Mi Dez 13 …` → time since
/// the epoch (taken as UTC).
pub fn parse_date(s: &str) -> Result<Duration, BadDate> {
    let toks: Vec<&str> = s.split_whitespace().collect();
    let bad = || BadDate {
        text: s.to_string(),
    };
    // weekday is optional
    let start = if toks.first().is_some_and(|t| {
        t.chars().all(|c| c.is_alphabetic())
            && toks
                .get(1)
                .is_some_and(|t| t.chars().all(|c| c.is_alphabetic()))
    }) {
        1
    } else {
        0
    };
    let mon_t = toks.get(start).ok_or_else(bad)?.to_lowercase();
    let mon = MONTHS
        .iter()
        .find(|(n, _)| mon_t.starts_with(n))
        .map(|(_, m)| *m)
        .ok_or_else(bad)?;
    let day: u32 = toks
        .get(start + 1)
        .ok_or_else(bad)?
        .parse()
        .map_err(|_| bad())?;
    let hms = toks.get(start + 2).ok_or_else(bad)?;
    let mut rest = start + 3;
    let ampm = match toks.get(rest).map(|t| t.to_ascii_lowercase()) {
        Some(a) if a == "am" || a == "pm" => {
            rest += 1;
            Some(a == "pm")
        }
        _ => None,
    };
    let year: i64 = toks.get(rest).ok_or_else(bad)?.parse().map_err(|_| bad())?;
    if toks.len() > rest + 1 || !(1970..=9999).contains(&year) || !(1..=31).contains(&day) {
        return Err(bad());
    }
    let (hms, frac) = match hms.split_once('.') {
        Some((a, b)) => (a, b),
        None => (*hms, ""),
    };
    let p: Vec<&str> = hms.split(':').collect();
    if p.len() != 3 {
        return Err(bad());
    }
    let mut h: u64 = p[0].parse().map_err(|_| bad())?;
    let m: u64 = p[1].parse().map_err(|_| bad())?;
    let sec: u64 = p[2].parse().map_err(|_| bad())?;
    if let Some(pm) = ampm {
        if !(1..=12).contains(&h) {
            return Err(bad());
        }
        h = h % 12 + if pm { 12 } else { 0 };
    }
    if h > 23 || m > 59 || sec > 60 {
        return Err(bad());
    }
    let nanos = parse_frac(frac).ok_or_else(bad)?;
    let days = days_from_civil(year, mon, day);
    let secs = days as u64 * 86_400 + h * 3600 + m * 60 + sec;
    Ok(Duration::new(secs, nanos))
}

/// Fractional digits (up to 9) → nanoseconds.
fn parse_frac(frac: &str) -> Option<u32> {
    if frac.len() > 9 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let mut v: u32 = 0;
    for (i, b) in frac
        .bytes()
        .chain(std::iter::repeat(b'0'))
        .take(9)
        .enumerate()
    {
        let _ = i;
        v = v * 10 + (b - b'0') as u32;
    }
    Some(v)
}

/// `12.345678` (seconds, up to 9 decimals) → duration.
fn parse_secs(s: &str) -> Option<Duration> {
    let (i, f) = s.split_once('.')?;
    if i.is_empty() || i.len() > 12 || !i.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some(Duration::new(i.parse().ok()?, parse_frac(f)?))
}

/// Format a date as the ASC header has it (24-hour form, milliseconds).
pub fn format_date(t: Duration) -> String {
    let secs = t.as_secs();
    let (y, mo, d, wd) = civil_from_days((secs / 86_400) as i64);
    let s = secs % 86_400;
    format!(
        "{} {} {:02} {:02}:{:02}:{:02}.{:03} {}",
        DAY_NAMES[wd as usize],
        MONTH_NAMES[mo as usize - 1],
        d,
        s / 3600,
        s / 60 % 60,
        s % 60,
        t.subsec_millis(),
        y
    )
}

/// Streaming ASC reader.
pub struct Reader<R> {
    inner: R,
    buf: Vec<u8>,
    strict: bool,
    channels: ChannelMap,
    hex: bool,
    relative: bool,
    start: Duration,
    last: Duration,
    offset: u64,
    stats: ReadStats,
    first_errors: Vec<String>,
    done: bool,
    /// Cache: last channel number and its interface.
    cache: Option<(u16, IfName)>,
}

enum Line {
    Frame(Record),
    Other,
}

impl<R: BufRead> Reader<R> {
    /// A reader of ASC text from `inner`; `strict` fails on the first malformed line instead of skipping it; `channels` maps channel numbers to interface names.
    pub fn new(inner: R, strict: bool, channels: ChannelMap) -> Reader<R> {
        Reader {
            inner,
            buf: Vec::new(),
            strict,
            channels,
            hex: true,
            relative: false,
            start: Duration::ZERO,
            last: Duration::ZERO,
            offset: 0,
            stats: ReadStats::default(),
            first_errors: Vec::new(),
            done: false,
            cache: None,
        }
    }
    /// What the reader has seen so far.
    pub fn stats(&self) -> ReadStats {
        self.stats
    }
    /// The first malformed lines skipped (lenient mode), with the reason.
    pub fn first_errors(&self) -> &[String] {
        &self.first_errors
    }

    /// One line into buf; Ok(None) at EOF; Ok(Some((too_long, bytes consumed with the newline))).
    fn read_line(&mut self) -> std::io::Result<Option<(bool, u64)>> {
        self.buf.clear();
        let mut too_long = false;
        let mut any = false;
        let mut consumed = 0u64;
        loop {
            let avail = match self.inner.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if avail.is_empty() {
                return Ok(any.then_some((too_long, consumed)));
            }
            any = true;
            let (chunk, found) = match avail.iter().position(|&b| b == b'\n') {
                Some(p) => (&avail[..p], true),
                None => (avail, false),
            };
            if !too_long {
                if self.buf.len() + chunk.len() > MAX_LINE {
                    too_long = true;
                    self.buf.clear();
                } else {
                    self.buf.extend_from_slice(chunk);
                }
            }
            let used = chunk.len() + found as usize;
            self.inner.consume(used);
            consumed += used as u64;
            if found {
                return Ok(Some((too_long, consumed)));
            }
        }
    }

    fn iface(&mut self, ch: u16) -> Result<IfName, AscLineError> {
        if let Some((c, i)) = self.cache {
            if c == ch {
                return Ok(i);
            }
        }
        let i = self
            .channels
            .iface(ch)
            .map_err(|e| AscLineError::Channel(Box::new(e)))?;
        self.cache = Some((ch, i));
        Ok(i)
    }

    fn parse(&mut self, line: &str) -> Result<Line, AscLineError> {
        let t = line.trim();
        if t.is_empty() || t.starts_with("//") {
            return Ok(Line::Other);
        }
        let lower = t.to_ascii_lowercase();
        if let Some(rest) = lower.strip_prefix("date ") {
            let _ = rest;
            self.start = parse_date(&t[5..])?;
            return Ok(Line::Other);
        }
        if lower.starts_with("base ") {
            let toks: Vec<&str> = lower.split_whitespace().collect();
            match toks.get(1) {
                Some(&"hex") => self.hex = true,
                Some(&"dec") => self.hex = false,
                _ => {
                    return Err(AscLineError::Base {
                        text: t.to_string(),
                    })
                }
            }
            if let Some(p) = toks.iter().position(|&x| x == "timestamps") {
                self.relative = toks.get(p + 1) == Some(&"relative");
            }
            return Ok(Line::Other);
        }
        if lower.starts_with("begin triggerblock") {
            let d = t["begin triggerblock".len()..].trim();
            if !d.is_empty() {
                self.start = parse_date(d)?;
            }
            self.last = Duration::ZERO;
            return Ok(Line::Other);
        }
        let mut toks = t.split_whitespace();
        let ts_tok = toks.next().unwrap_or("");
        let Some(ts) = parse_secs(ts_tok) else {
            // header and trailer words, anything not starting with a time: not a frame
            return Ok(Line::Other);
        };
        let ch_tok = toks.next().unwrap_or("");
        let rel = if self.relative { self.last + ts } else { ts };
        if ch_tok.eq_ignore_ascii_case("canfd") {
            let rec = self.parse_fd(rel, &mut toks, t)?;
            self.last = rel;
            return Ok(rec);
        }
        let Ok(ch) = ch_tok.parse::<u16>() else {
            return Ok(Line::Other); // "Start of measurement", "J1939TP …", …
        };
        let a = toks.next().unwrap_or("");
        if a.eq_ignore_ascii_case("errorframe") {
            let frame = Frame::new_error(0, &[])?;
            self.last = rel;
            return Ok(Line::Frame(self.record(rel, ch, frame)?));
        }
        let dir = toks.next().unwrap_or("");
        if dir != "Rx" && dir != "Tx" {
            return Ok(Line::Other); // "1  Statistic: …", "1 Status: …"
        }
        let (id, ext) = self.parse_id(a)?;
        let kind = toks.next().ok_or(AscLineError::EndsAfterDirection)?;
        let frame = match kind {
            "r" | "R" => {
                let dlc = match toks.next() {
                    Some(d) => self.num(d, "DLC")?,
                    None => 0,
                };
                if dlc > 8 {
                    return Err(AscLineError::RemoteDlc { dlc });
                }
                Frame::new_remote(id, ext, dlc as u8)?
            }
            "d" | "D" => {
                let dlc = self.num(toks.next().ok_or(AscLineError::NoDlc)?, "DLC")?;
                if dlc > 15 {
                    return Err(AscLineError::DlcTooLarge { dlc });
                }
                let n = (dlc as usize).min(8);
                let mut data = [0u8; 8];
                for (i, d) in data.iter_mut().enumerate().take(n) {
                    let tok = toks
                        .next()
                        .ok_or(AscLineError::MissingBytes { dlc, found: i })?;
                    *d = self.byte(tok)?;
                }
                Frame::new(id, ext, &data[..n])?
            }
            other => {
                return Err(AscLineError::FrameType {
                    text: other.to_string(),
                })
            }
        };
        self.last = rel;
        Ok(Line::Frame(self.record(rel, ch, frame)?))
    }

    fn parse_fd<'a>(
        &mut self,
        rel: Duration,
        toks: &mut impl Iterator<Item = &'a str>,
        _line: &str,
    ) -> Result<Line, AscLineError> {
        let ch: u16 = toks
            .next()
            .and_then(|c| c.parse().ok())
            .ok_or(AscLineError::FdNoChannel)?;
        let dir = toks.next().unwrap_or("");
        if dir != "Rx" && dir != "Tx" {
            return Ok(Line::Other);
        }
        let id_tok = toks
            .next()
            .ok_or(AscLineError::FdEndsAfter { what: "direction" })?;
        if id_tok.eq_ignore_ascii_case("errorframe") {
            let frame = Frame::new_error(0, &[])?;
            return Ok(Line::Frame(self.record(rel, ch, frame)?));
        }
        let (id, ext) = self.parse_id(id_tok)?;
        let mut next = toks
            .next()
            .ok_or(AscLineError::FdEndsAfter { what: "identifier" })?;
        if next != "0" && next != "1" {
            // symbolic name
            next = toks.next().ok_or(AscLineError::FdEndsAfter {
                what: "message name",
            })?;
        }
        let brs = match next {
            "0" => false,
            "1" => true,
            o => {
                return Err(AscLineError::FdBrs {
                    text: o.to_string(),
                })
            }
        };
        let esi = match toks.next() {
            Some("0") => false,
            Some("1") => true,
            o => {
                return Err(AscLineError::FdEsi {
                    text: o.unwrap_or("").to_string(),
                })
            }
        };
        let dlc = u8::from_str_radix(toks.next().ok_or(AscLineError::FdNoDlc)?, 16)
            .map_err(|_| AscLineError::FdDlcNotHex)?;
        if dlc > 15 {
            return Err(AscLineError::FdDlcTooLarge { dlc });
        }
        let len: usize = toks
            .next()
            .and_then(|l| l.parse().ok())
            .ok_or(AscLineError::FdNoLength)?;
        if !is_fd_len(len) {
            return Err(AscLineError::FdLength { len });
        }
        let mut data = [0u8; 64];
        for (i, d) in data.iter_mut().enumerate().take(len) {
            let tok = toks
                .next()
                .ok_or(AscLineError::FdMissingBytes { len, found: i })?;
            *d = self.byte(tok)?;
        }
        // message duration, length, flags (hex): EDL is bit 12, remote bit 4
        let _dur = toks.next();
        let _mlen = toks.next();
        let flags = toks.next().and_then(|f| u32::from_str_radix(f, 16).ok());
        let edl = flags.is_none_or(|f| f & 0x1000 != 0);
        let frame = if edl {
            Frame::new_fd(id, ext, &data[..len], brs, esi)?
        } else if flags.is_some_and(|f| f & 0x10 != 0) {
            Frame::new_remote(id, ext, dlc.min(8))?
        } else {
            Frame::new(id, ext, &data[..len])?
        };
        Ok(Line::Frame(self.record(rel, ch, frame)?))
    }

    fn record(&mut self, rel: Duration, ch: u16, frame: Frame) -> Result<Record, AscLineError> {
        Ok(Record {
            t: Some(self.start + rel),
            iface: self.iface(ch)?,
            frame,
            form: Form::Log,
        })
    }

    fn num(&self, s: &str, what: &'static str) -> Result<u32, AscLineError> {
        let r = if self.hex {
            u32::from_str_radix(s, 16)
        } else {
            s.parse()
        };
        r.map_err(|_| AscLineError::NotANumber {
            what,
            text: s.to_string(),
            hex: self.hex,
        })
    }
    fn byte(&self, s: &str) -> Result<u8, AscLineError> {
        let v = self.num(s, "data byte")?;
        u8::try_from(v).map_err(|_| AscLineError::ByteTooLarge {
            text: s.to_string(),
        })
    }
    fn parse_id(&self, s: &str) -> Result<(u32, bool), AscLineError> {
        let (digits, ext) = match s.strip_suffix(['x', 'X']) {
            Some(d) => (d, true),
            None => (s, false),
        };
        let id = self.num(digits, "identifier")?;
        let max = if ext { 0x1FFF_FFFF } else { 0x7FF };
        if id > max {
            return Err(AscLineError::IdTooLarge {
                text: s.to_string(),
                max,
            });
        }
        Ok((id, ext))
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<Record, LogError>;
    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            let start = self.offset;
            let (too_long, consumed) = match self.read_line() {
                Err(e) => {
                    self.done = true;
                    return Some(Err(LogError::Io(e)));
                }
                Ok(None) => {
                    self.done = true;
                    return None;
                }
                Ok(Some(t)) => t,
            };
            self.offset += consumed;
            self.stats.lines += 1;
            let line_no = self.stats.lines;
            let res = if too_long {
                Err(AscLineError::TooLong { max: MAX_LINE })
            } else {
                match std::str::from_utf8(&self.buf) {
                    Ok(s) => {
                        let s = s.to_owned();
                        self.parse(&s)
                    }
                    Err(_) => {
                        // Windows code page text (comments, names): parse the ASCII view
                        let s: String = self
                            .buf
                            .iter()
                            .map(|&b| if b < 0x80 { b as char } else { '?' })
                            .collect();
                        self.parse(&s)
                    }
                }
            };
            match res {
                Ok(Line::Frame(r)) => {
                    self.stats.records += 1;
                    return Some(Ok(r));
                }
                Ok(Line::Other) => {}
                Err(reason) => {
                    let e = LogError::Line {
                        format: Format::Asc,
                        line: line_no,
                        offset: start,
                        reason,
                    };
                    if self.strict {
                        self.done = true;
                        return Some(Err(e));
                    }
                    self.stats.skipped += 1;
                    if self.first_errors.len() < KEPT_ERRORS {
                        tracing::warn!(error = %e, "Skipped a malformed ASC line.");
                        self.first_errors.push(e.to_string());
                    }
                }
            }
        }
        None
    }
}

/// ASC writer (hex base, absolute timestamps with microseconds — the form CANoe writes).
pub struct Writer<W: Write> {
    out: W,
    channels: ChannelMap,
    start: Option<Duration>,
    line: Vec<u8>,
    finished: bool,
}

impl<W: Write> Writer<W> {
    /// A writer of ASC text to `out`; `channels` maps interface names to channel numbers.
    pub fn new(out: W, channels: ChannelMap) -> Writer<W> {
        Writer {
            out,
            channels,
            start: None,
            line: Vec::with_capacity(128),
            finished: false,
        }
    }

    fn header(&mut self, t: Duration) -> std::io::Result<Duration> {
        // start on a whole millisecond (the date's resolution) so absolute times come back exactly
        let start = Duration::from_millis(t.as_millis() as u64);
        let d = format_date(start);
        write!(
            self.out,
            "date {d}\nbase hex  timestamps absolute\ninternal events logged\n// version 9.0.0\nBegin Triggerblock {d}\n   0.000000 Start of measurement\n"
        )?;
        self.start = Some(start);
        Ok(start)
    }

    /// Append the frame `f` seen on `iface` at `t` (since the UNIX epoch).
    pub fn write(&mut self, t: Duration, iface: IfName, f: &Frame) -> Result<(), LogError> {
        check_vector_time(Format::Asc, t)?;
        let start = match self.start {
            Some(s) => s,
            None => self.header(t)?,
        };
        let rel = t.checked_sub(start).ok_or_else(|| LogError::Unsupported {
            format: Format::Asc,
            what: format!("a frame at {:?}, before the log's start at {:?}", t, start),
        })?;
        let ch = self.channels.channel(iface);
        let l = &mut self.line;
        l.clear();
        use std::fmt::Write as _;
        let mut s = String::with_capacity(128);
        let ts = format!("{}.{:06}", rel.as_secs(), rel.subsec_micros());
        let id = if f.is_extended() && !f.is_error() {
            format!("{:X}x", f.id())
        } else {
            format!("{:X}", f.id())
        };
        if f.is_error() {
            let _ = write!(s, "{ts:>11} {ch}  ErrorFrame");
        } else if f.is_fd() {
            let mut flags = 0x1000u32;
            if f.brs() {
                flags |= 0x2000;
            }
            if f.esi() {
                flags |= 0x4000;
            }
            let dlc = crate::frame::len_to_dlc(f.len());
            let _ = write!(
                s,
                "{ts:>11} CANFD {ch:>3} Rx   {id:>8} {:>32} {} {} {dlc:x} {:>2}",
                "",
                f.brs() as u8,
                f.esi() as u8,
                f.len()
            );
            for b in f.data() {
                let _ = write!(s, " {b:02X}");
            }
            let _ = write!(
                s,
                " {:>8} {:>4} {flags:>8X} {:>8} {:>8} {:>8} {:>8} {:>8}",
                0, 0, 0, 0, 0, 0, 0
            );
        } else if f.is_rtr() {
            let _ = write!(s, "{ts:>11} {ch}  {id:<15} Rx   r {:x}", f.dlc());
        } else {
            let _ = write!(s, "{ts:>11} {ch}  {id:<15} Rx   d {:x}", f.len());
            for b in f.data() {
                let _ = write!(s, " {b:02X}");
            }
        }
        s.push('\n');
        l.extend_from_slice(s.as_bytes());
        self.out.write_all(l)?;
        Ok(())
    }

    /// Write out buffered lines (a reader takes a log without `End TriggerBlock`).
    pub fn sync(&mut self) -> Result<(), LogError> {
        self.out.flush()?;
        Ok(())
    }

    /// The writer's output.
    pub fn into_inner(self) -> W {
        self.out
    }

    /// Write the trailer and flush; later calls do nothing.
    pub fn finish(&mut self) -> Result<(), LogError> {
        if self.finished {
            return Ok(());
        }
        if self.start.is_none() {
            self.header(Duration::ZERO)?;
        }
        self.out.write_all(b"End TriggerBlock\n")?;
        self.out.flush()?;
        self.finished = true;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(s: &str) -> Vec<Result<Record, LogError>> {
        Reader::new(s.as_bytes(), true, ChannelMap::default()).collect()
    }

    #[test]
    fn dates() {
        let t = parse_date("Wed Dec 13 12:00:00.005 pm 2023").unwrap();
        assert_eq!(t, Duration::new(1_702_468_800, 5_000_000));
        assert_eq!(
            parse_date("Wed Dec 13 12:00:00.005 am 2023")
                .unwrap()
                .as_secs(),
            1_702_425_600
        );
        assert_eq!(
            parse_date("Mi Dez 13 12:00:00 2023").unwrap().as_secs(),
            1_702_468_800
        );
        assert_eq!(format_date(t), "Wed Dec 13 12:00:00.005 2023");
        assert!(parse_date("Wed Foo 13 12:00:00 2023").is_err());
        assert!(parse_date("Wed Dec 13 25:00:00 2023").is_err());
    }

    #[test]
    fn reads_classic_remote_error_fd_and_skips_events() {
        let log = "date Wed Dec 13 12:00:00.000 pm 2023\nbase hex  timestamps absolute\ninternal events logged\n\
Begin Triggerblock Wed Dec 13 12:00:00.000 pm 2023\n   0.000000 Start of measurement\n\
   0.001000 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%\n\
   0.010000 1  0CFF1080x       Rx   d 8 C0 12 00 00 20 08 00 10  Length = 0 BitCount = 0 ID = 218042496x\n\
   0.020000 2  123             Tx   r 4\n\
   0.030000 1  ErrorFrame\n\
   0.040000 CANFD   2 Rx        1A0  EngineData                       1 0 9 12 01 02 03 04 05 06 07 08 09 0A 0B 0C        0    0     3000        0        0        0        0        0\n\
   0.050000 1  CAN 1 Status:chip status error active\nEnd TriggerBlock\n";
        let recs: Vec<Record> = read(log).into_iter().map(|r| r.unwrap()).collect();
        assert_eq!(recs.len(), 4);
        let t0 = 1_702_468_800u64;
        assert_eq!(recs[0].t, Some(Duration::new(t0, 10_000_000)));
        assert_eq!(recs[0].iface.as_str(), "can0");
        assert_eq!(
            recs[0].frame,
            Frame::new_extended(0x0CFF1080, &[0xC0, 0x12, 0, 0, 0x20, 8, 0, 0x10]).unwrap()
        );
        assert_eq!(recs[1].frame, Frame::new_remote(0x123, false, 4).unwrap());
        assert_eq!(recs[1].iface.as_str(), "can1");
        assert!(recs[2].frame.is_error());
        let fd = recs[3].frame;
        assert!(fd.is_fd() && fd.brs() && !fd.esi());
        assert_eq!(fd.data(), &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]);
    }

    #[test]
    fn malformed_frame_lines_name_line_and_offset() {
        let log =
            "date Wed Dec 13 12:00:00.000 2023\n   0.010000 1  0CFF1080x       Rx   d 8 C0 12\n";
        let r = read(log);
        let e = r[0].as_ref().unwrap_err().to_string();
        assert!(
            e.contains("line 2") && e.contains("byte 34") && e.contains("only 2 data bytes"),
            "{e}"
        );
        let r = read("date Wed Dec 13 12:00:00.000 2023\n   0.01 1  800 Rx d 1 00\n");
        assert!(r[0]
            .as_ref()
            .unwrap_err()
            .to_string()
            .contains("larger than 0x7FF"));
    }

    /// The error of a malformed line carries its line, byte offset and the offending values.
    #[test]
    fn malformed_line_errors_carry_position_and_values() {
        let log =
            "date Wed Dec 13 12:00:00.000 2023\n   0.010000 1  0CFF1080x       Rx   d 8 C0 12\n";
        match &read(log)[0] {
            Err(LogError::Line {
                format: Format::Asc,
                line: 2,
                offset: 34,
                reason: AscLineError::MissingBytes { dlc: 8, found: 2 },
            }) => {}
            other => panic!("{other:?}"),
        }
        match &read("date Wed Dec 13 12:00:00.000 2023\n   0.01 1  800 Rx d 1 00\n")[0] {
            Err(LogError::Line {
                reason: AscLineError::IdTooLarge { text, max: 0x7FF },
                ..
            }) => assert_eq!(text, "800"),
            other => panic!("{other:?}"),
        }
        match &read("base dec timestamps absolute\n   0.01 1  12 Rx d 1 300\n")[0] {
            Err(LogError::Line {
                line: 2,
                reason: AscLineError::ByteTooLarge { text },
                ..
            }) => assert_eq!(text, "300"),
            other => panic!("{other:?}"),
        }
        assert_eq!(
            parse_date("Wed Foo 13 12:00:00 2023"),
            Err(BadDate {
                text: "Wed Foo 13 12:00:00 2023".into()
            })
        );
    }

    #[test]
    fn offsets_after_an_overlong_line_are_the_file_offsets() {
        let head = "date Wed Dec 13 12:00:00.000 2023\n";
        let long = format!("// {}\n", "x".repeat(MAX_LINE + 100));
        let bad = "   0.010000 1  0CFF1080x       Rx   d 8 C0 12\n";
        let log = format!("{head}{long}{bad}");
        let mut r = Reader::new(log.as_bytes(), false, ChannelMap::default());
        assert!(r.next().is_none());
        assert_eq!(r.stats().skipped, 2);
        let want = format!("line 3 (byte {})", head.len() + long.len());
        assert!(
            r.first_errors()[1].contains(&want),
            "{:?} lacks {want}",
            r.first_errors()
        );
        assert!(
            r.first_errors()[0].contains(&format!("line 2 (byte {})", head.len())),
            "{:?}",
            r.first_errors()
        );
    }

    #[test]
    fn relative_timestamps_and_decimal_base() {
        let log = "date Wed Dec 13 12:00:00.000 2023\nbase dec  timestamps relative\n   0.5 1  100 Rx d 2 10 255\n   0.25 1  100 Rx d 1 1\n";
        let recs: Vec<Record> = read(log).into_iter().map(|r| r.unwrap()).collect();
        assert_eq!(recs[0].frame.id(), 100);
        assert_eq!(recs[0].frame.data(), &[10, 255]);
        assert_eq!(
            recs[1].t.unwrap() - recs[0].t.unwrap(),
            Duration::from_millis(250)
        );
    }

    #[test]
    fn write_then_read_is_exact_to_the_microsecond() {
        let fr = crate::fixture::mixed();
        let mut w = Writer::new(Vec::new(), ChannelMap::default());
        for (t, i, f) in &fr {
            w.write(*t, *i, f).unwrap();
        }
        w.finish().unwrap();
        let text = String::from_utf8(w.out).unwrap();
        let back: Vec<Record> = read(&text).into_iter().map(|r| r.unwrap()).collect();
        crate::fixture::assert_read_back(crate::fixture::ASC, &back, &fr);
    }
}
