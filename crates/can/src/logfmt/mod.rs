//! CAN log files other than candump: Vector ASC (text), Vector BLF (binary) and ASAM MDF4 bus logging
//! (`CAN_DataFrame` channel groups), read and written without outside crates (see docs/log-formats.md),
//! plus content-based detection and one reader/writer over all four formats.
//!
//! All readers yield the candump [`Record`] (absolute timestamp, interface, [`Frame`]) so every command
//! that takes a log takes any of them. Vector and ASAM logs number their buses (channel 1, 2, …);
//! a [`ChannelMap`] turns channel numbers into interface names and back. A malformed or truncated
//! file is an error naming its byte offset (and line, for ASC); nothing here panics on input.

pub mod asc;
pub mod blf;
pub mod mf4;

use crate::candump::{self, CandumpError, IfName, ReadOptions, ReadStats, Record};
use crate::frame::Frame;
use std::io::{BufRead, BufReader, Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A log file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// can-utils candump (`-l` or screen form).
    Candump,
    /// Vector ASCII log (`.asc`).
    Asc,
    /// Vector binary log (`.blf`).
    Blf,
    /// ASAM MDF 4 with CAN bus logging groups (`.mf4`).
    Mf4,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::Candump => "candump log",
            Format::Asc => "ASC log",
            Format::Blf => "BLF log",
            Format::Mf4 => "MF4 file",
        })
    }
}

impl Format {
    /// The format a file name asks for by its extension (`.log`/`.candump` = candump).
    pub fn from_extension(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "asc" => Some(Format::Asc),
            "blf" => Some(Format::Blf),
            "mf4" | "mdf" => Some(Format::Mf4),
            "log" | "candump" | "txt" => Some(Format::Candump),
            _ => None,
        }
    }
}

/// Errors of log reading and writing.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{format}, byte {offset}: {reason}")]
    At {
        format: Format,
        offset: u64,
        reason: String,
    },
    #[error("{format}, line {line} (byte {offset}): {reason}")]
    Line {
        format: Format,
        line: u64,
        offset: u64,
        reason: asc::AscLineError,
    },
    /// A record of an MF4 CAN channel group (the group's block at `offset`) does not decode.
    #[error("{format}, byte {offset}: a record of this CAN group: {reason}")]
    Record {
        format: Format,
        offset: u64,
        reason: mf4::RecordError,
    },
    #[error(transparent)]
    Candump(#[from] CandumpError),
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Channel(#[from] ChannelError),
    #[error("a {format} cannot hold {what}")]
    Unsupported { format: Format, what: String },
    #[error("{path}: {summary}; {looks}")]
    NotFrames {
        path: String,
        summary: String,
        looks: String,
    },
}

/// A `--map`/channel mapping that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ChannelError {
    #[error("channel mapping {spec:?} is not CHANNEL=INTERFACE (for example 1=can0)")]
    NotAPair { spec: String },
    #[error("channel {text:?} in {spec:?} is not a channel number 0..65535")]
    NotANumber { text: String, spec: String },
    #[error("channel {channel} is mapped twice ({first} and {second})")]
    ChannelTwice {
        channel: u16,
        first: IfName,
        second: IfName,
    },
    #[error("interface {iface} is mapped to two channels ({first} and {second})")]
    IfaceTwice {
        iface: IfName,
        first: u16,
        second: u16,
    },
}

impl LogError {
    pub(crate) fn at(format: Format, offset: u64, reason: impl Into<String>) -> LogError {
        LogError::At {
            format,
            offset,
            reason: reason.into(),
        }
    }
}

/// Channel numbers (1-based, as Vector and ASAM tools count them) ↔ interface names.
///
/// Unmapped channel N ≥ 1 reads as `can{N-1}` (channel 0, which some writers use, as `ch0`); an unmapped interface is written as channel k+1 when its
/// name ends in the number k (`vcan0` → 1, `can1` → 2) and that channel is free, else as the lowest
/// free channel.
#[derive(Debug, Clone, Default)]
pub struct ChannelMap {
    given: Vec<(u16, IfName)>,
    assigned: Vec<(IfName, u16)>,
}

impl ChannelMap {
    /// `1=can0,2=can1` (also accepts repeated use through [`ChannelMap::add`]).
    pub fn parse(spec: &str) -> Result<ChannelMap, LogError> {
        let mut m = ChannelMap::default();
        for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            m.add_spec(part)?;
        }
        Ok(m)
    }

    /// One `N=NAME` pair.
    pub fn add_spec(&mut self, part: &str) -> Result<(), LogError> {
        let (n, name) = part.split_once('=').ok_or_else(|| ChannelError::NotAPair {
            spec: part.to_string(),
        })?;
        let ch: u16 = n
            .trim()
            .parse()
            .ok()
            .ok_or_else(|| ChannelError::NotANumber {
                text: n.trim().to_string(),
                spec: part.to_string(),
            })?;
        let iface = IfName::new(name.trim())?;
        self.add(ch, iface)
    }

    /// Map channel `ch` to `iface`; a channel or interface given twice is an error.
    pub fn add(&mut self, ch: u16, iface: IfName) -> Result<(), LogError> {
        if let Some((_, i)) = self.given.iter().find(|(c, _)| *c == ch) {
            return Err(ChannelError::ChannelTwice {
                channel: ch,
                first: *i,
                second: iface,
            }
            .into());
        }
        if let Some((c, _)) = self.given.iter().find(|(_, i)| *i == iface) {
            return Err(ChannelError::IfaceTwice {
                iface,
                first: *c,
                second: ch,
            }
            .into());
        }
        self.given.push((ch, iface));
        Ok(())
    }

    /// The interface of channel `ch`.
    pub fn iface(&self, ch: u16) -> Result<IfName, LogError> {
        if let Some((_, i)) = self.given.iter().find(|(c, _)| *c == ch) {
            return Ok(*i);
        }
        if ch == 0 {
            // some writers count from 0 (python-can's MF4 writer): a name of its own, not can0's
            return IfName::new("ch0").map_err(LogError::from);
        }
        IfName::new(&format!("can{}", ch - 1)).map_err(LogError::from)
    }

    /// The channel number interface `iface` is written as.
    pub fn channel(&mut self, iface: IfName) -> u16 {
        if let Some((c, _)) = self.given.iter().find(|(_, i)| *i == iface) {
            return *c;
        }
        if let Some((_, c)) = self.assigned.iter().find(|(i, _)| *i == iface) {
            return *c;
        }
        let taken = |c: u16, m: &ChannelMap| {
            m.given.iter().any(|(g, _)| *g == c) || m.assigned.iter().any(|(_, a)| *a == c)
        };
        let s = iface.as_str();
        let digits = s.len() - s.trim_end_matches(|c: char| c.is_ascii_digit()).len();
        let want = s[s.len() - digits..]
            .parse::<u16>()
            .ok()
            .and_then(|k| k.checked_add(1))
            .filter(|&c| !taken(c, self));
        let ch = want.unwrap_or_else(|| {
            (1..=u16::MAX)
                .find(|&c| !taken(c, self))
                .unwrap_or(u16::MAX)
        });
        self.assigned.push((iface, ch));
        ch
    }
}

/// Which format `head` (the first bytes of a file) is in, by content. Text that is not ASC is
/// taken as candump (whose reader then says what it found).
pub fn detect(head: &[u8]) -> Format {
    if head.starts_with(b"LOGG") {
        return Format::Blf;
    }
    if head.starts_with(b"MDF     ") || head.starts_with(b"UnFinMF ") {
        return Format::Mf4;
    }
    if asc::looks_like_asc(head) {
        return Format::Asc;
    }
    Format::Candump
}

/// What a file that yields no frames looks like, in a few words.
pub fn describe(head: &[u8]) -> String {
    if head.is_empty() {
        return "nothing of it is a CAN frame of candump, ASC, BLF or MF4".into();
    }
    if head.starts_with(b"\x1f\x8b") {
        return "it looks like gzip-compressed data (decompress it first)".into();
    }
    let text = head
        .iter()
        .take(4096)
        .all(|&b| b == b'\n' || b == b'\r' || b == b'\t' || (0x20..0x7f).contains(&b) || b >= 0x80);
    if !text {
        let n = head.len().min(8);
        let hex: Vec<String> = head[..n].iter().map(|b| format!("{b:02X}")).collect();
        return format!("it looks like binary data (starts with {}), not a CAN log this tool reads (candump, ASC, BLF, MF4)", hex.join(" "));
    }
    let s = String::from_utf8_lossy(head);
    let first = s
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("");
    let shown: String = first.chars().take(60).collect();
    let commas = first.matches(',').count();
    let kind = if commas >= 2 {
        "comma-separated values"
    } else if first.starts_with('{') || first.starts_with('[') {
        "JSON"
    } else if first.starts_with("BO_") || first.starts_with("VERSION") || s.contains("\nBO_ ") {
        "a DBC database"
    } else if first.starts_with('[') || first.contains(" = ") {
        "a configuration file"
    } else {
        "text that is not a CAN log"
    };
    format!("it looks like {kind}; its first line reads {shown:?}")
}

/// Options for [`open`].
#[derive(Debug, Clone, Default)]
pub struct OpenOptions {
    /// candump / ASC: stop at the first malformed line instead of skipping it.
    pub strict: bool,
    /// candump: longest accepted line (0 = the candump default).
    pub max_line: usize,
    /// Channel ↔ interface names.
    pub channels: ChannelMap,
}

/// A reader over any of the formats.
pub enum LogReader {
    Candump(candump::Reader<Box<dyn BufRead + Send>>),
    Asc(asc::Reader<BufReader<std::fs::File>>),
    Blf(blf::Reader<BufReader<std::fs::File>>),
    Mf4(mf4::Reader),
}

/// A reader that also says, at the end, when (nearly) nothing in the file was a frame.
pub struct Log {
    reader: LogReader,
    path: PathBuf,
    head: Vec<u8>,
    ended: bool,
}

/// Open a log, its format detected from its content.
pub fn open(path: &Path, opts: &OpenOptions) -> Result<Log, LogError> {
    let file_err = |e: std::io::Error| {
        LogError::Io(std::io::Error::new(
            e.kind(),
            format!("{}: {e}", path.display()),
        ))
    };
    let mut f = std::fs::File::open(path).map_err(file_err)?;
    let mut head = vec![0u8; 4096];
    let mut n = 0;
    while n < head.len() {
        match f.read(&mut head[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(file_err(e)),
        }
    }
    head.truncate(n);
    f.rewind().map_err(file_err)?;
    let buf = BufReader::with_capacity(1 << 16, f);
    let reader = match detect(&head) {
        Format::Candump => {
            let mut ro = ReadOptions {
                strict: opts.strict,
                ..ReadOptions::default()
            };
            if opts.max_line > 0 {
                ro.max_line = opts.max_line;
            }
            LogReader::Candump(candump::Reader::new(Box::new(buf), ro))
        }
        Format::Asc => LogReader::Asc(asc::Reader::new(buf, opts.strict, opts.channels.clone())),
        Format::Blf => LogReader::Blf(blf::Reader::new(buf, opts.channels.clone())?),
        Format::Mf4 => {
            let mut v = Vec::new();
            let mut b = buf;
            b.read_to_end(&mut v).map_err(file_err)?;
            LogReader::Mf4(mf4::Reader::new(&v, opts.channels.clone())?)
        }
    };
    Ok(Log {
        reader,
        path: path.to_path_buf(),
        head,
        ended: false,
    })
}

impl Log {
    /// A candump log from any stream (standard input: no detection, candump only).
    pub fn candump(inner: Box<dyn BufRead + Send>, opts: ReadOptions, name: &str) -> Log {
        Log {
            reader: LogReader::Candump(candump::Reader::new(inner, opts)),
            path: PathBuf::from(name),
            head: Vec::new(),
            ended: false,
        }
    }

    /// The detected format.
    pub fn format(&self) -> Format {
        match self.reader {
            LogReader::Candump(_) => Format::Candump,
            LogReader::Asc(_) => Format::Asc,
            LogReader::Blf(_) => Format::Blf,
            LogReader::Mf4(_) => Format::Mf4,
        }
    }
    /// Counters so far (lines for text formats, objects or records for binary ones).
    pub fn stats(&self) -> ReadStats {
        match &self.reader {
            LogReader::Candump(r) => r.stats(),
            LogReader::Asc(r) => r.stats(),
            LogReader::Blf(r) => r.stats(),
            LogReader::Mf4(r) => r.stats(),
        }
    }
    /// The first skipped-line messages (candump and ASC in lenient mode).
    pub fn first_errors(&self) -> &[String] {
        match &self.reader {
            LogReader::Candump(r) => r.first_errors(),
            LogReader::Asc(r) => r.first_errors(),
            _ => &[],
        }
    }
}

impl Iterator for Log {
    type Item = Result<Record, LogError>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.ended {
            return None;
        }
        let item = match &mut self.reader {
            LogReader::Candump(r) => r.next().map(|x| x.map_err(LogError::from)),
            LogReader::Asc(r) => r.next(),
            LogReader::Blf(r) => r.next(),
            LogReader::Mf4(r) => r.next(),
        };
        match item {
            Some(Err(e)) => {
                self.ended = true;
                Some(Err(e))
            }
            Some(ok) => Some(ok),
            None => {
                self.ended = true;
                let s = self.stats();
                // candump/ASC: no frame at all among malformed lines, or more malformed than good.
                if s.skipped > 0 && s.skipped >= s.records {
                    let summary = format!(
                        "{} of {} lines are not frames of a {} and {} are",
                        s.skipped,
                        s.lines,
                        self.format(),
                        s.records
                    );
                    return Some(Err(LogError::NotFrames {
                        path: self.path.display().to_string(),
                        summary,
                        looks: describe(&self.head),
                    }));
                }
                None
            }
        }
    }
}

/// A log writer for any of the formats.
pub enum LogWriter {
    Candump(candump::Writer),
    Asc(asc::Writer<std::io::BufWriter<std::fs::File>>),
    Blf(blf::Writer<std::io::BufWriter<std::fs::File>>),
    Mf4(mf4::Writer<std::fs::File>),
}

impl LogWriter {
    /// Create `path` in the format its extension names (candump for any other). `max_bytes`
    /// (rotation) is for candump logs only.
    pub fn create(
        path: &Path,
        max_bytes: Option<u64>,
        channels: ChannelMap,
    ) -> Result<LogWriter, LogError> {
        let fmt = Format::from_extension(path).unwrap_or(Format::Candump);
        if fmt != Format::Candump && max_bytes.is_some() {
            return Err(LogError::Unsupported {
                format: fmt,
                what: "rotation by size (record to a .log file to rotate)".into(),
            });
        }
        let file_err = |e: std::io::Error| {
            LogError::Io(std::io::Error::new(
                e.kind(),
                format!("{}: {e}", path.display()),
            ))
        };
        Ok(match fmt {
            Format::Candump => {
                LogWriter::Candump(candump::Writer::create(path, max_bytes).map_err(file_err)?)
            }
            Format::Asc => LogWriter::Asc(asc::Writer::new(
                std::io::BufWriter::new(std::fs::File::create(path).map_err(file_err)?),
                channels,
            )),
            Format::Blf => LogWriter::Blf(blf::Writer::new(
                std::io::BufWriter::new(std::fs::File::create(path).map_err(file_err)?),
                channels,
            )?),
            Format::Mf4 => LogWriter::Mf4(mf4::Writer::new(
                std::fs::File::create(path).map_err(file_err)?,
                channels,
            )?),
        })
    }

    /// Append one frame.
    pub fn write(&mut self, t: Duration, iface: &str, frame: &Frame) -> Result<(), LogError> {
        match self {
            LogWriter::Candump(w) => w.write(t, iface, frame).map_err(LogError::from),
            LogWriter::Asc(w) => w.write(t, IfName::new(iface)?, frame),
            LogWriter::Blf(w) => w.write(t, IfName::new(iface)?, frame),
            LogWriter::Mf4(w) => w.write(t, IfName::new(iface)?, frame),
        }
    }

    /// Write out what is buffered so that the file read now is complete (BLF: the pending
    /// container and the header; MF4: records, counts and lengths); writing may go on.
    pub fn sync(&mut self) -> Result<(), LogError> {
        match self {
            LogWriter::Candump(w) => w.flush().map_err(LogError::from),
            LogWriter::Asc(w) => w.sync(),
            LogWriter::Blf(w) => w.sync(),
            LogWriter::Mf4(w) => w.sync(),
        }
    }

    /// Write everything out; binary formats finish their headers (the file is complete after this).
    pub fn finish(&mut self) -> Result<(), LogError> {
        match self {
            LogWriter::Candump(w) => w.flush().map_err(LogError::from),
            LogWriter::Asc(w) => w.finish(),
            LogWriter::Blf(w) => w.finish(),
            LogWriter::Mf4(w) => w.finish(),
        }
    }
}

/// Latest time the Vector formats can date (their headers hold four-digit years): 10000-01-01.
pub const MAX_VECTOR_TIME: Duration = Duration::from_secs(253_402_300_800);

pub(crate) fn check_vector_time(format: Format, t: Duration) -> Result<(), LogError> {
    if t >= MAX_VECTOR_TIME {
        return Err(LogError::Unsupported {
            format,
            what: format!(
                "a frame at {} s since 1970, after the year 9999",
                t.as_secs()
            ),
        });
    }
    Ok(())
}

/// Days since 1970-01-01 of a civil date (proleptic Gregorian).
pub(crate) fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m as i64 + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146097 + doe - 719468
}

/// Civil date (year, month 1-12, day 1-31, weekday 0 = Sunday) of a day count since 1970-01-01.
pub(crate) fn civil_from_days(z: i64) -> (i64, u32, u32, u32) {
    let wd = (z + 4).rem_euclid(7) as u32;
    let z = z + 719468;
    let era = z.div_euclid(146097);
    let doe = z - era * 146097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d, wd)
}

/// Convert one log to another (by extension of `out`); returns the frames written.
pub fn convert(
    input: &Path,
    out: &Path,
    opts: &OpenOptions,
    out_channels: ChannelMap,
) -> Result<u64, LogError> {
    let log = open(input, opts)?;
    let mut w = LogWriter::create(out, None, out_channels)?;
    let mut n = 0;
    for rec in log {
        let rec = rec?;
        let Some(t) = rec.t else {
            return Err(LogError::Unsupported {
                format: Format::from_extension(out).unwrap_or(Format::Candump),
                what: format!(
                    "frame {} of {} without a timestamp (candump's screen form without -t; record with candump -l)",
                    n + 1,
                    input.display()
                ),
            });
        };
        w.write(t, rec.iface.as_str(), &rec.frame)?;
        n += 1;
    }
    w.finish()?;
    Ok(n)
}

#[allow(dead_code)]
fn _assert_traits() {
    fn is_read<T: BufRead>() {}
    fn is_write<T: Write>() {}
    is_read::<BufReader<std::fs::File>>();
    is_write::<std::fs::File>();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channel_mapping_errors_name_the_channel_and_interfaces() {
        let can = |s: &str| IfName::new(s).unwrap();
        match ChannelMap::parse("1=can0,1=can1") {
            Err(LogError::Channel(e)) => {
                assert_eq!(
                    e,
                    ChannelError::ChannelTwice {
                        channel: 1,
                        first: can("can0"),
                        second: can("can1")
                    }
                );
                assert_eq!(e.to_string(), "channel 1 is mapped twice (can0 and can1)");
            }
            other => panic!("{other:?}"),
        }
        match ChannelMap::parse("1=can0,2=can0") {
            Err(LogError::Channel(ChannelError::IfaceTwice {
                iface,
                first,
                second,
            })) => {
                assert_eq!((iface, first, second), (can("can0"), 1, 2))
            }
            other => panic!("{other:?}"),
        }
        match ChannelMap::parse("x=can0") {
            Err(LogError::Channel(ChannelError::NotANumber { text, spec })) => {
                assert_eq!((text.as_str(), spec.as_str()), ("x", "x=can0"))
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn civil_round_trip() {
        for d in [-1000i64, 0, 1, 59, 365, 11_000, 19_704, 40_000] {
            let (y, m, dd, _) = civil_from_days(d);
            assert_eq!(days_from_civil(y, m, dd), d);
        }
        assert_eq!(days_from_civil(2023, 12, 13), 19_704);
        assert_eq!(civil_from_days(19_704).3, 3); // a Wednesday
    }

    #[test]
    fn channel_map_both_ways() {
        let mut m = ChannelMap::parse("2=vehicle").unwrap();
        assert_eq!(m.iface(2).unwrap().as_str(), "vehicle");
        assert_eq!(m.iface(1).unwrap().as_str(), "can0");
        assert_eq!(m.iface(0).unwrap().as_str(), "ch0");
        assert_eq!(m.channel(IfName::new("vehicle").unwrap()), 2);
        assert_eq!(m.channel(IfName::new("vcan0").unwrap()), 1);
        // vcan1 would be channel 2, which is taken: the lowest free one
        assert_eq!(m.channel(IfName::new("vcan1").unwrap()), 3);
        assert_eq!(m.channel(IfName::new("vcan0").unwrap()), 1);
        assert!(ChannelMap::parse("1=a,1=b").is_err());
        assert!(ChannelMap::parse("x=a").is_err());
        assert!(ChannelMap::parse("1").is_err());
    }

    #[test]
    fn candump_writer_records_other_formats_by_extension() {
        let dir =
            std::env::temp_dir().join(format!("dogsync-logfmt-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = Frame::new_extended(0x0CFF1080, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        for ext in ["asc", "blf", "mf4"] {
            let p = dir.join(format!("rec.{ext}"));
            let mut w = candump::Writer::create(&p, Some(1000)).unwrap();
            for k in 0..50u64 {
                w.write(
                    Duration::new(1_702_468_800, 0) + Duration::from_millis(10 * k),
                    "vcan1",
                    &f,
                )
                .unwrap();
            }
            w.flush().unwrap();
            // complete after a flush, while the recorder still runs
            let got: Vec<Record> = open(&p, &OpenOptions::default())
                .unwrap()
                .map(|r| r.unwrap())
                .collect();
            assert_eq!(got.len(), 50, "{ext}");
            assert_eq!(got[49].iface.as_str(), "can1", "{ext}");
            assert_eq!(got[49].frame, f);
            drop(w);
            assert_eq!(
                open(&p, &OpenOptions::default()).unwrap().count(),
                50,
                "{ext}"
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn detect_and_describe() {
        assert_eq!(detect(b"LOGG\x90\0\0\0"), Format::Blf);
        assert_eq!(detect(b"MDF     4.10    "), Format::Mf4);
        assert_eq!(
            detect(b"date Wed Dec 13 12:00:00.000 2023\nbase hex  timestamps absolute\n"),
            Format::Asc
        );
        assert_eq!(detect(b"(1.000000) can0 123#00\n"), Format::Candump);
        assert!(describe(b"t,a,b\n1,2,3\n").contains("comma-separated"));
        assert!(describe(b"\x00\x01\x02").contains("binary"));
    }
}
