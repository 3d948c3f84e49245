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
pub mod types;

pub use types::{
    BlfProblem, ChannelError, ChannelMap, Format, LogError, Malformed, ObjectProblem,
    MAX_VECTOR_TIME,
};

use crate::candump::{self, IfName, ReadOptions, ReadStats, Record};
use crate::frame::Frame;
use std::io::{BufRead, BufReader, Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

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
    /// A candump log.
    Candump(candump::Reader<Box<dyn BufRead + Send>>),
    /// A Vector ASC log.
    Asc(asc::Reader<BufReader<std::fs::File>>),
    /// A Vector BLF log.
    Blf(blf::Reader<BufReader<std::fs::File>>),
    /// An ASAM MDF 4 (MF4) log.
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
    let file_err = |reason: std::io::Error| LogError::File {
        path: path.to_path_buf(),
        reason,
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
    /// A candump log.
    Candump(candump::Writer),
    /// A Vector ASC log.
    Asc(asc::Writer<std::io::BufWriter<std::fs::File>>),
    /// A Vector BLF log.
    Blf(blf::Writer<std::io::BufWriter<std::fs::File>>),
    /// An ASAM MDF 4 (MF4) log.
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
        let file_err = |reason: std::io::Error| LogError::File {
            path: path.to_path_buf(),
            reason,
        };
        Ok(match fmt {
            Format::Candump => {
                // the candump writer's error already names the file
                LogWriter::Candump(candump::Writer::create(path, max_bytes).map_err(LogError::Io)?)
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

/// A recording of frames as they pass: candump (`candump -l`, rotating to `stem.1.ext`, … past
/// `max_bytes`) unless the path ends in `.asc`, `.blf` or `.mf4`, which record in that format (one
/// file, not rotated). Either way the file is complete up to the last [`FLUSH_INTERVAL`] of record
/// time while recording goes on, and after [`LogRecorder::flush`].
pub struct LogRecorder {
    inner: Sink,
    last_flush: Option<Duration>,
    files: Vec<PathBuf>,
}

enum Sink {
    Candump(candump::Writer),
    Other(Box<LogWriter>),
}

pub use candump::FLUSH_INTERVAL;

impl LogRecorder {
    /// Create (truncate) `path` in the format its extension names (candump for any other).
    pub fn create(path: &Path, max_bytes: Option<u64>) -> std::io::Result<LogRecorder> {
        let inner = match Format::from_extension(path).filter(|f| *f != Format::Candump) {
            None => Sink::Candump(candump::Writer::create(path, max_bytes)?),
            Some(fmt) => {
                if max_bytes.is_some() {
                    tracing::info!(file = %path.display(), format = %fmt, "A recording in this format is one file; rotation by size applies to candump recordings only.");
                }
                let w = LogWriter::create(path, None, ChannelMap::default())
                    .map_err(std::io::Error::other)?;
                Sink::Other(Box::new(w))
            }
        };
        Ok(LogRecorder {
            inner,
            last_flush: None,
            files: vec![path.to_path_buf()],
        })
    }

    /// Append one frame.
    pub fn write(&mut self, t: Duration, iface: &str, frame: &Frame) -> std::io::Result<()> {
        let o = match &mut self.inner {
            Sink::Candump(w) => return w.write(t, iface, frame),
            Sink::Other(o) => o,
        };
        o.write(t, iface, frame).map_err(std::io::Error::other)?;
        match self.last_flush {
            None => self.last_flush = Some(t),
            Some(l) if t.saturating_sub(l) >= FLUSH_INTERVAL => {
                o.sync().map_err(std::io::Error::other)?;
                self.last_flush = Some(t);
            }
            Some(_) => {}
        }
        Ok(())
    }

    /// Write out what is buffered: the file read now is complete.
    pub fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.inner {
            Sink::Candump(w) => w.flush(),
            Sink::Other(o) => o.sync().map_err(std::io::Error::other),
        }
    }

    /// Files written so far, in order.
    pub fn files(&self) -> &[PathBuf] {
        match &self.inner {
            Sink::Candump(w) => w.files(),
            Sink::Other(_) => &self.files,
        }
    }
}

impl Drop for LogRecorder {
    fn drop(&mut self) {
        if let Sink::Other(o) = &mut self.inner {
            let _ = o.finish();
        }
    }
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
    fn recorder_records_other_formats_by_extension() {
        let dir =
            std::env::temp_dir().join(format!("dogsync-logfmt-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = Frame::new_extended(0x0CFF1080, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        for ext in ["asc", "blf", "mf4"] {
            let p = dir.join(format!("rec.{ext}"));
            let mut w = LogRecorder::create(&p, Some(1000)).unwrap();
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
    fn a_missing_log_names_the_file_and_keeps_the_os_error() {
        let p = std::env::temp_dir().join(format!("dogsync-missing-{}.blf", std::process::id()));
        let e = open(&p, &OpenOptions::default())
            .err()
            .expect("no such file");
        let LogError::File { path, reason } = &e else {
            panic!("{e:?}")
        };
        assert_eq!(path, &p);
        assert_eq!(reason.kind(), std::io::ErrorKind::NotFound);
        assert_eq!(e.to_string(), format!("{}: {reason}", p.display()));
        assert!(std::error::Error::source(&e).is_none(), "printed once");
        let dir = std::env::temp_dir().join(format!("dogsync-no-dir-{}", std::process::id()));
        let out = dir.join("x.asc");
        let e = LogWriter::create(&out, None, ChannelMap::default())
            .err()
            .expect("no such directory");
        assert!(
            matches!(&e, LogError::File { path, reason } if path == &out && reason.kind() == std::io::ErrorKind::NotFound),
            "{e:?}"
        );
        // a candump recording into a missing directory names the file once
        let out = dir.join("x.log");
        let e = LogWriter::create(&out, None, ChannelMap::default())
            .err()
            .expect("no such directory");
        let text = dogsync_base::error::Chain(&e).to_string();
        assert_eq!(text.matches("x.log").count(), 1, "{text}");
        assert!(text.starts_with(&format!("{}: ", out.display())), "{text}");
    }

    #[test]
    fn a_recorder_write_error_keeps_the_log_error() {
        let dir =
            std::env::temp_dir().join(format!("dogsync-logfmt-record-err-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = Frame::new_extended(0x0CFF1080, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        let p = dir.join("rec.blf");
        let mut w = LogRecorder::create(&p, None).unwrap();
        let t = Duration::new(1_702_468_800, 0);
        w.write(t, "vcan1", &f).unwrap();
        // a frame before the first one's millisecond: the BLF writer refuses it
        let e = w
            .write(t - Duration::from_secs(1), "vcan1", &f)
            .unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::Other);
        let inner = e.get_ref().and_then(|i| i.downcast_ref::<LogError>());
        assert!(
            matches!(
                inner,
                Some(LogError::Unsupported {
                    format: Format::Blf,
                    ..
                })
            ),
            "{e:?}"
        );
        assert_eq!(e.to_string(), inner.unwrap().to_string());
        assert_eq!(
            e.to_string(),
            "a BLF log cannot hold a frame at 1702468799s, before the log's start at 1702468800s"
        );
        drop(w);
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
