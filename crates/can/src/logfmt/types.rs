//! What every log format module shares: the [`Format`] names, the errors ([`LogError`] and the
//! per-format reasons it carries, [`ChannelError`]), the [`ChannelMap`] between Vector/ASAM channel
//! numbers and interface names, and the calendar arithmetic of the Vector headers (dates up to 9999).

use crate::candump::{CandumpError, IfName};
use std::path::Path;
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
    /// The file is malformed at a byte offset.
    #[error("{format}, byte {offset}: {reason}")]
    At {
        /// The log format.
        format: Format,
        /// Byte offset in the file.
        offset: u64,
        /// What is wrong.
        reason: Malformed,
    },
    /// A text line is malformed.
    #[error("{format}, line {line} (byte {offset}): {reason}")]
    Line {
        /// The log format.
        format: Format,
        /// Line number, 1-based.
        line: u64,
        /// Byte offset of the line.
        offset: u64,
        /// What is wrong with it.
        reason: AscLineError,
    },
    /// A record of an MF4 CAN channel group (the group's block at `offset`) does not decode.
    #[error("{format}, byte {offset}: a record of this CAN group: {reason}")]
    Record {
        /// The log format.
        format: Format,
        /// Byte offset of the channel group's block.
        offset: u64,
        /// Why the record does not decode.
        reason: RecordError,
    },
    /// A candump log's error.
    #[error(transparent)]
    Candump(#[from] CandumpError),
    /// Reading or writing the file failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// The log file cannot be opened, created or read to its end.
    #[error("{}: {reason}", path.display())]
    File {
        /// The file, as given.
        path: std::path::PathBuf,
        /// The operating system's error (printed in this message, so not also the error's
        /// source: a report would print it twice).
        reason: std::io::Error,
    },
    /// A channel mapping is malformed, or a channel or interface has none.
    #[error(transparent)]
    Channel(#[from] ChannelError),
    /// The format cannot hold a frame or time stamp.
    #[error("a {format} cannot hold {what}")]
    Unsupported {
        /// The log format.
        format: Format,
        /// What it cannot hold.
        what: String,
    },
    /// The file holds no CAN frames of any known format.
    #[error("{path}: {summary}; {looks}")]
    NotFrames {
        /// The file.
        path: String,
        /// What was found.
        summary: String,
        /// What the file looks like instead.
        looks: String,
    },
}

/// A header date that is not of the ASC form.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("date {text:?} is not of the form 'Wed Dec 13 12:00:00.000 2023'")]
pub struct BadDate {
    /// The date as written.
    pub text: String,
}

/// Why one ASC line that starts like a frame (or a header line) does not parse.
#[derive(Debug, thiserror::Error)]
pub enum AscLineError {
    /// The line is longer than the reader takes.
    #[error("longer than {max} bytes")]
    TooLong {
        /// Longest line read (bytes).
        max: usize,
    },
    /// The header date is malformed.
    #[error(transparent)]
    Date(#[from] BadDate),
    /// The `base` line names neither hex nor dec.
    #[error("base line {text:?} names neither hex nor dec")]
    Base {
        /// The line's base word.
        text: String,
    },
    /// The fields do not make a valid frame.
    #[error(transparent)]
    Frame(#[from] crate::frame::FrameError),
    /// The channel number has no interface name.
    #[error(transparent)]
    Channel(Box<LogError>),
    /// A frame line ends after its direction (`Rx`/`Tx`).
    #[error("frame line ends after its direction")]
    EndsAfterDirection,
    /// A frame line without a DLC.
    #[error("frame line has no DLC")]
    NoDlc,
    /// A remote frame's DLC above 8.
    #[error("remote frame DLC {dlc} is larger than 8")]
    RemoteDlc {
        /// The DLC given.
        dlc: u32,
    },
    /// A DLC above 15.
    #[error("DLC {dlc} is larger than 15")]
    DlcTooLarge {
        /// The DLC given.
        dlc: u32,
    },
    /// Fewer data bytes than the DLC announces.
    #[error("DLC {dlc} but only {found} data bytes")]
    MissingBytes {
        /// The DLC given.
        dlc: u32,
        /// Data bytes on the line.
        found: usize,
    },
    /// A frame type other than `d` (data) or `r` (remote).
    #[error("frame type {text:?} is neither d (data) nor r (remote)")]
    FrameType {
        /// The type as written.
        text: String,
    },
    /// A `CANFD` line without a channel number.
    #[error("CANFD line has no channel number")]
    FdNoChannel,
    /// A CAN FD line that stops after `what` (direction, identifier, message name).
    #[error("CANFD line ends after its {what}")]
    FdEndsAfter {
        /// The last field present.
        what: &'static str,
    },
    /// A `CANFD` line's BRS flag is neither 0 nor 1.
    #[error("CANFD BRS {text:?} is neither 0 nor 1")]
    FdBrs {
        /// The flag as written.
        text: String,
    },
    /// A `CANFD` line's ESI flag is neither 0 nor 1.
    #[error("CANFD ESI {text:?} is neither 0 nor 1")]
    FdEsi {
        /// The flag as written.
        text: String,
    },
    /// A `CANFD` line without a DLC.
    #[error("CANFD line has no DLC")]
    FdNoDlc,
    /// A `CANFD` line's DLC is not a hex digit.
    #[error("CANFD DLC is not a hex digit")]
    FdDlcNotHex,
    /// A `CANFD` line's DLC above 15.
    #[error("CANFD DLC {dlc} is larger than 15")]
    FdDlcTooLarge {
        /// The DLC given.
        dlc: u8,
    },
    /// A `CANFD` line without its data length.
    #[error("CANFD line has no data length")]
    FdNoLength,
    /// A `CANFD` data length that is not a CAN FD length.
    #[error("CANFD data length {len} is not a CAN FD length")]
    FdLength {
        /// The data length given (bytes).
        len: usize,
    },
    /// Fewer data bytes than the `CANFD` data length announces.
    #[error("data length {len} but only {found} data bytes")]
    FdMissingBytes {
        /// The data length given (bytes).
        len: usize,
        /// Data bytes on the line.
        found: usize,
    },
    /// A number in the file's base (`base hex|dec`); `what` names the field.
    #[error("{what} {text:?} is not a {} number", if *hex { "hexadecimal" } else { "decimal" })]
    NotANumber {
        /// The field.
        what: &'static str,
        /// The number as written.
        text: String,
        /// Whether the file's base is hexadecimal.
        hex: bool,
    },
    /// A data byte above 255.
    #[error("data byte {text:?} is larger than 255")]
    ByteTooLarge {
        /// The byte as written.
        text: String,
    },
    /// An identifier too large for its kind (11- or 29-bit).
    #[error("identifier {text} is larger than 0x{max:X}")]
    IdTooLarge {
        /// The identifier as written.
        text: String,
        /// Largest identifier of its kind.
        max: u32,
    },
}

/// Why one record of a CAN channel group does not decode to a frame.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The time value lies outside the record.
    #[error("time value outside the record")]
    TimeOutside,
    /// A float time channel of a width other than 32 or 64 bits.
    #[error("{bits}-bit float time")]
    FloatTime {
        /// Its width (bits).
        bits: u32,
    },
    /// The time does not give a time since 1970.
    #[error("time {secs} s after the start of {start:?} is not a time since 1970")]
    NotSince1970 {
        /// The record's time (s).
        secs: f64,
        /// The file's start time (since 1970).
        start: Duration,
    },
    /// A member of the CAN frame structure lies outside the record.
    #[error("member outside the record")]
    MemberOutside,
    /// The DataBytes offset lies outside the record.
    #[error("DataBytes offset outside the record")]
    BytesOffsetOutside,
    /// The DataBytes offset points beyond the signal data.
    #[error("DataBytes offset {offset} beyond the signal data")]
    BytesOffsetBeyond {
        /// The offset (bytes).
        offset: usize,
    },
    /// The data bytes run beyond the signal data.
    #[error("DataBytes at {offset} run beyond the signal data")]
    BytesRunBeyond {
        /// Their offset (bytes).
        offset: usize,
    },
    /// The DataLength exceeds the data bytes present.
    #[error("DataLength {len} but {bytes} data bytes")]
    LengthExceedsBytes {
        /// The DataLength (bytes).
        len: usize,
        /// Data bytes present.
        bytes: usize,
    },
    /// A CAN FD DataLength that is not a CAN FD length.
    #[error("CAN FD DataLength {len} is not a CAN FD length")]
    FdLength {
        /// The DataLength (bytes).
        len: usize,
    },
    /// The fields do not make a valid frame.
    #[error(transparent)]
    Frame(#[from] crate::frame::FrameError),
    /// A bus channel number above 65535.
    #[error("bus channel {channel} is larger than 65535")]
    Channel {
        /// The channel number.
        channel: u64,
    },
    /// The channel number has no interface name.
    #[error(transparent)]
    Iface(Box<LogError>),
}

/// A `--map`/channel mapping that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ChannelError {
    /// A mapping that is not `CHANNEL=INTERFACE`.
    #[error("channel mapping {spec:?} is not CHANNEL=INTERFACE (for example 1=can0)")]
    NotAPair {
        /// The mapping as given.
        spec: String,
    },
    /// The channel of a mapping is not a number 0–65535.
    #[error("channel {text:?} in {spec:?} is not a channel number 0..65535")]
    NotANumber {
        /// The channel as given.
        text: String,
        /// The mapping as given.
        spec: String,
    },
    /// A channel mapped twice.
    #[error("channel {channel} is mapped twice ({first} and {second})")]
    ChannelTwice {
        /// The channel.
        channel: u16,
        /// Its first interface.
        first: IfName,
        /// Its second interface.
        second: IfName,
    },
    /// An interface mapped to two channels.
    #[error("interface {iface} is mapped to two channels ({first} and {second})")]
    IfaceTwice {
        /// The interface.
        iface: IfName,
        /// Its first channel.
        first: u16,
        /// Its second channel.
        second: u16,
    },
}

impl LogError {
    pub(crate) fn at(format: Format, offset: u64, reason: impl Into<String>) -> LogError {
        LogError::At {
            format,
            offset,
            reason: Malformed::Mf4(reason.into()),
        }
    }

    pub(crate) fn blf_at(offset: u64, problem: BlfProblem) -> LogError {
        LogError::At {
            format: Format::Blf,
            offset,
            reason: Malformed::Blf(problem),
        }
    }
}

/// Size of a BLF file header (bytes).
pub(crate) const BLF_HEADER_SIZE: usize = 144;
/// Largest BLF object or log container content accepted (bytes; a bound on memory for damaged files).
pub(crate) const BLF_MAX_OBJECT: usize = 16 << 20;

/// What is malformed at the byte offset of a [`LogError::At`] (printed in its message, so not
/// also the error's source).
#[derive(Debug, thiserror::Error)]
pub enum Malformed {
    /// A BLF file's header, object or log container.
    #[error(transparent)]
    Blf(#[from] BlfProblem),
    /// An MF4 file's blocks (the reader's description).
    #[error("{0}")]
    Mf4(String),
    /// An MF4 `##DZ` block's deflate data does not decompress.
    #[error("deflate data does not decompress: {source}")]
    Mf4Deflate {
        /// The decompressor's error.
        #[source]
        source: std::io::Error,
    },
}

/// What is wrong with a BLF file at the offset of its [`LogError::At`]: the file header, an object
/// outside any log container, or a log container.
#[derive(Debug, thiserror::Error)]
pub enum BlfProblem {
    /// The file does not start with `LOGG`.
    #[error("the file does not start with the BLF signature LOGG")]
    NoSignature,
    /// The file ends inside its header.
    #[error("the file ends inside its {size}-byte header")]
    HeaderCut {
        /// Header size (bytes): the standard size, or the one the header gives.
        size: usize,
    },
    /// The header gives a size no BLF header has.
    #[error("header size {size} is not a BLF header size")]
    HeaderSize {
        /// The size given (bytes).
        size: usize,
    },
    /// The header gives a size below that of a BLF header.
    #[error(
        "header size {size} is shorter than the {} bytes of a BLF header",
        BLF_HEADER_SIZE
    )]
    HeaderTooShort {
        /// The size given (bytes).
        size: usize,
    },
    /// The header's start time (a Windows SYSTEMTIME) is no date.
    #[error("start time {time:?} is not a date")]
    StartTime {
        /// Year, month, day of week, day, hour, minute, second, millisecond.
        time: [u16; 8],
    },
    /// The file ends inside an object header.
    #[error("the file ends {present} bytes into an object header")]
    ObjectHeaderCut {
        /// Bytes of the header present.
        present: usize,
    },
    /// No `LOBJ` where an object should start.
    #[error("no object signature LOBJ here")]
    NoObjectSignature,
    /// An object's size is below its header or above 16 MiB.
    #[error("object size {size} is out of range (16..={})", BLF_MAX_OBJECT)]
    ObjectSize {
        /// The size given (bytes).
        size: usize,
    },
    /// The file ends inside an object.
    #[error("the file ends inside an object of {size} bytes that starts at byte {start}")]
    ObjectCut {
        /// The object's size (bytes).
        size: usize,
        /// Byte offset of the object in the file.
        start: u64,
    },
    /// A log container smaller than its own header.
    #[error("log container shorter than its 16-byte header")]
    ContainerTooShort,
    /// A log container's uncompressed size is above 16 MiB.
    #[error("uncompressed size {size} is larger than {}", BLF_MAX_OBJECT)]
    UncompressedSize {
        /// The size given (bytes).
        size: usize,
    },
    /// One object continues over more than 16 MiB of containers.
    #[error("an object spans more than 16 MiB of containers")]
    ObjectSpan,
    /// A log container's zlib data does not decompress.
    #[error("zlib data of the log container does not decompress: {source}")]
    Zlib {
        /// The decompressor's error.
        #[source]
        source: std::io::Error,
    },
    /// A log container decompresses to more than 16 MiB.
    #[error("log container decompresses to more than 16 MiB")]
    Inflated,
    /// A compression method BLF does not use.
    #[error("compression method {method} is not one BLF uses (0 none, 2 zlib)")]
    Compression {
        /// The method given.
        method: u16,
    },
    /// An object outside any container follows an object a container left unfinished.
    #[error("an object was left unfinished at the end of the previous log container")]
    Unfinished,
    /// An object inside the log container at the error's offset.
    #[error("in the log container there, at byte {at} of its content: {problem}")]
    InContainer {
        /// Byte offset in the container's (uncompressed) content.
        at: usize,
        /// What is wrong with the object there.
        problem: ObjectProblem,
    },
}

/// What is wrong with an object inside a BLF log container ([`BlfProblem::InContainer`]).
#[derive(Debug, thiserror::Error)]
pub enum ObjectProblem {
    /// No `LOBJ` where an object should start.
    #[error("no object signature LOBJ here")]
    NoSignature,
    /// An object's size is below its header or above 16 MiB.
    #[error("object size {size} is out of range")]
    Size {
        /// The size given (bytes).
        size: usize,
    },
    /// A log container inside a log container.
    #[error("a log container inside a log container")]
    NestedContainer,
    /// The object header's size does not fit its version or the object.
    #[error(
        "header size {header} does not fit a version {version} header in an object of {size} bytes"
    )]
    HeaderSize {
        /// The header size given (bytes).
        header: usize,
        /// The header version (1: 32 bytes, 2: 40 bytes).
        version: u16,
        /// The object's size (bytes).
        size: usize,
    },
    /// An object with fewer data bytes than its type needs.
    #[error("{what} object of {got} data bytes, needs {need}")]
    TooShort {
        /// The object type, e.g. `CAN FD message`.
        what: &'static str,
        /// Data bytes present.
        got: usize,
        /// Data bytes the type needs.
        need: usize,
    },
    /// A CAN FD object's data length is not a CAN FD length.
    #[error("CAN FD data length {len} is not a CAN FD length")]
    FdLength {
        /// The length given (bytes).
        len: usize,
    },
    /// A CAN FD 64 object's data length is above 64.
    #[error("CAN FD data length {len} is larger than 64")]
    FdTooLong {
        /// The length given (bytes).
        len: usize,
    },
    /// The object's identifier, flags and data make no valid frame.
    #[error("{0}")]
    Frame(#[source] crate::frame::FrameError),
    /// The object's channel has no interface name.
    #[error("{0}")]
    Channel(#[source] Box<LogError>),
    /// The file ends inside the object.
    #[error("the file ends inside an object ({present} bytes of it present)")]
    Cut {
        /// Bytes of the object present.
        present: usize,
    },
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
}
