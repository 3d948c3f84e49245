//! Vector BLF (binary logging format): a 144-byte `LOGG` file header (start time as a Windows
//! SYSTEMTIME, millisecond resolution), then `LOBJ` objects, usually inside `LOG_CONTAINER` objects
//! whose content is zlib-compressed; an object may continue in the next container.
//!
//! Read: CAN_MESSAGE (1), CAN_MESSAGE2 (86), CAN_ERROR_EXT (73), CAN_FD_MESSAGE (100) and
//! CAN_FD_MESSAGE_64 (101); other objects are passed over. Object timestamps are in 10 µs or 1 ns
//! units (header flag) after the file's start time. Written: CAN_MESSAGE, CAN_FD_MESSAGE and
//! CAN_ERROR_EXT with nanosecond timestamps in zlib containers of at most 128 KiB.
//!
//! Error frames: BLF's CAN_ERROR_EXT holds the identifier and data of the damaged frame, not
//! SocketCAN's error class; they are read as error frames whose class field is that identifier.

use super::types::{
    check_vector_time, civil_from_days, days_from_civil, BlfProblem, ChannelMap, Format, LogError,
    ObjectProblem, BLF_HEADER_SIZE, BLF_MAX_OBJECT,
};
use crate::candump::{Form, IfName, ReadStats, Record};
use crate::frame::{is_fd_len, len_to_dlc, Frame};
use std::io::{Read, Seek, SeekFrom, Write};
use std::time::Duration;

const FILE_HEADER_SIZE: usize = BLF_HEADER_SIZE;
const LOG_CONTAINER: u32 = 10;
const CAN_MESSAGE: u32 = 1;
const CAN_MESSAGE2: u32 = 86;
const CAN_ERROR_EXT: u32 = 73;
const CAN_FD_MESSAGE: u32 = 100;
const CAN_FD_MESSAGE_64: u32 = 101;
/// Largest object or container content accepted (a bound on memory for damaged files).
pub const MAX_OBJECT: usize = BLF_MAX_OBJECT;
const CONTAINER_SIZE: usize = 128 * 1024;

fn u16_at(b: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([b[o], b[o + 1]])
}
fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}
fn u64_at(b: &[u8], o: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[o..o + 8]);
    u64::from_le_bytes(a)
}

/// SYSTEMTIME (year, month, weekday, day, hour, minute, second, ms) → time since the epoch.
fn systemtime_to_duration(st: [u16; 8]) -> Option<Duration> {
    let [y, mo, _wd, d, h, mi, s, ms] = st;
    if y == 0 && mo == 0 {
        return Some(Duration::ZERO);
    }
    if !(1970..=9999).contains(&y)
        || !(1..=12).contains(&mo)
        || !(1..=31).contains(&d)
        || h > 23
        || mi > 59
        || s > 60
        || ms > 999
    {
        return None;
    }
    let days = days_from_civil(y as i64, mo as u32, d as u32);
    Some(Duration::new(
        days as u64 * 86_400 + h as u64 * 3600 + mi as u64 * 60 + s as u64,
        ms as u32 * 1_000_000,
    ))
}

fn duration_to_systemtime(t: Duration) -> [u16; 8] {
    let secs = t.as_secs();
    let (y, mo, d, wd) = civil_from_days((secs / 86_400) as i64);
    let s = secs % 86_400;
    [
        y as u16,
        mo as u16,
        wd as u16,
        d as u16,
        (s / 3600) as u16,
        (s / 60 % 60) as u16,
        (s % 60) as u16,
        t.subsec_millis() as u16,
    ]
}

/// Streaming BLF reader.
pub struct Reader<R> {
    inner: R,
    channels: ChannelMap,
    start: Duration,
    /// File offset of the next outer object.
    offset: u64,
    /// Decompressed container bytes not yet parsed, and where they came from.
    stream: Vec<u8>,
    pos: usize,
    /// File offset of the container that filled `stream` last.
    container_at: u64,
    stats: ReadStats,
    done: bool,
}

fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

impl<R: Read> Reader<R> {
    /// Read the file header.
    pub fn new(mut inner: R, channels: ChannelMap) -> Result<Reader<R>, LogError> {
        let mut h = [0u8; FILE_HEADER_SIZE];
        let n = read_full(&mut inner, &mut h)?;
        if n < 4 || &h[..4] != b"LOGG" {
            return Err(LogError::blf_at(0, BlfProblem::NoSignature));
        }
        if n < 72 {
            return Err(LogError::blf_at(
                n as u64,
                BlfProblem::HeaderCut {
                    size: FILE_HEADER_SIZE,
                },
            ));
        }
        let hs = u32_at(&h, 4) as usize;
        if !(72..=1 << 20).contains(&hs) {
            return Err(LogError::blf_at(4, BlfProblem::HeaderSize { size: hs }));
        }
        let mut st = [0u16; 8];
        for (i, v) in st.iter_mut().enumerate() {
            *v = u16_at(&h, 40 + 2 * i);
        }
        let start = systemtime_to_duration(st)
            .ok_or_else(|| LogError::blf_at(40, BlfProblem::StartTime { time: st }))?;
        // rest of a longer header
        let mut skipped = n;
        let mut junk = [0u8; 256];
        while skipped < hs {
            let k = read_full(&mut inner, &mut junk[..(hs - skipped).min(256)])?;
            if k == 0 {
                return Err(LogError::blf_at(
                    skipped as u64,
                    BlfProblem::HeaderCut { size: hs },
                ));
            }
            skipped += k;
        }
        let offset = hs.max(n) as u64;
        if n > hs {
            return Err(LogError::blf_at(4, BlfProblem::HeaderTooShort { size: hs }));
        }
        Ok(Reader {
            inner,
            channels,
            start,
            offset,
            stream: Vec::new(),
            pos: 0,
            container_at: 0,
            stats: ReadStats::default(),
            done: false,
        })
    }

    /// What the reader has seen so far.
    pub fn stats(&self) -> ReadStats {
        self.stats
    }

    /// The measurement start in the header.
    pub fn start(&self) -> Duration {
        self.start
    }

    fn err_in_container(&self, at: usize, problem: ObjectProblem) -> LogError {
        LogError::blf_at(self.container_at, BlfProblem::InContainer { at, problem })
    }

    /// Next outer object; returns false at a clean end of file.
    fn next_outer(&mut self) -> Result<bool, LogError> {
        let at = self.offset;
        let mut base = [0u8; 16];
        let n = read_full(&mut self.inner, &mut base)?;
        if n == 0 {
            return Ok(false);
        }
        // padding left by some writers before the next object
        if n < 16 {
            if base[..n].iter().all(|&b| b == 0) {
                return Ok(false);
            }
            return Err(LogError::blf_at(
                at,
                BlfProblem::ObjectHeaderCut { present: n },
            ));
        }
        if &base[..4] != b"LOBJ" {
            return Err(LogError::blf_at(at, BlfProblem::NoObjectSignature));
        }
        let size = u32_at(&base, 8) as usize;
        let typ = u32_at(&base, 12);
        if !(16..=MAX_OBJECT).contains(&size) {
            return Err(LogError::blf_at(at + 8, BlfProblem::ObjectSize { size }));
        }
        let mut body = vec![0u8; size - 16];
        let k = read_full(&mut self.inner, &mut body)?;
        if k < body.len() {
            return Err(LogError::blf_at(
                at + 16 + k as u64,
                BlfProblem::ObjectCut { size, start: at },
            ));
        }
        let pad = size % 4;
        let mut p = [0u8; 4];
        let got = read_full(&mut self.inner, &mut p[..pad])?;
        self.offset = at + size as u64 + got as u64;
        self.stats.lines += 1;
        if typ == LOG_CONTAINER {
            if body.len() < 16 {
                return Err(LogError::blf_at(at + 16, BlfProblem::ContainerTooShort));
            }
            let method = u16_at(&body, 0);
            let usize_ = u32_at(&body, 8) as usize;
            if usize_ > MAX_OBJECT {
                return Err(LogError::blf_at(
                    at + 24,
                    BlfProblem::UncompressedSize { size: usize_ },
                ));
            }
            let content = &body[16..];
            // keep what is left of the previous container (an object may span two)
            self.stream.drain(..self.pos);
            self.pos = 0;
            if self.stream.len() > MAX_OBJECT {
                return Err(LogError::blf_at(at, BlfProblem::ObjectSpan));
            }
            match method {
                0 => self.stream.extend_from_slice(content),
                2 => {
                    let mut d = flate2::read::ZlibDecoder::new(content).take(MAX_OBJECT as u64 + 1);
                    let before = self.stream.len();
                    d.read_to_end(&mut self.stream)
                        .map_err(|source| LogError::blf_at(at + 32, BlfProblem::Zlib { source }))?;
                    if self.stream.len() - before > MAX_OBJECT {
                        return Err(LogError::blf_at(at + 32, BlfProblem::Inflated));
                    }
                }
                m => {
                    return Err(LogError::blf_at(
                        at + 16,
                        BlfProblem::Compression { method: m },
                    ))
                }
            }
            self.container_at = at;
        } else {
            // an object outside any container: parse it in place
            self.stream.drain(..self.pos);
            self.pos = 0;
            if !self.stream.is_empty() {
                return Err(LogError::blf_at(at, BlfProblem::Unfinished));
            }
            self.stream.extend_from_slice(&base);
            self.stream.extend_from_slice(&body);
            self.container_at = at;
        }
        Ok(true)
    }

    /// Parse the next object from `stream`: Ok(Some(record)), Ok(None) = need more data or skipped.
    fn next_inner(&mut self) -> Result<Option<Option<Record>>, LogError> {
        let s = &self.stream;
        let mut p = self.pos;
        // objects are 4-byte aligned by some writers and not by others: find the signature
        let mut k = 0;
        while p + k + 4 <= s.len() && k < 8 && &s[p + k..p + k + 4] != b"LOBJ" {
            k += 1;
        }
        if p + k + 4 > s.len() {
            if s.len() - p >= 8 {
                return Err(self.err_in_container(p, ObjectProblem::NoSignature));
            }
            return Ok(None);
        }
        if k == 8 {
            return Err(self.err_in_container(p, ObjectProblem::NoSignature));
        }
        p += k;
        if p + 16 > s.len() {
            self.pos = p;
            return Ok(None);
        }
        let hs = u16_at(s, p + 4) as usize;
        let ver = u16_at(s, p + 6);
        let size = u32_at(s, p + 8) as usize;
        let typ = u32_at(s, p + 12);
        if !(16..=MAX_OBJECT).contains(&size) {
            return Err(self.err_in_container(p + 8, ObjectProblem::Size { size }));
        }
        if p + size > s.len() {
            self.pos = p;
            return Ok(None); // continues in the next container
        }
        let obj = &s[p..p + size];
        self.pos = p + size;
        self.stats.lines += 1;
        if typ == LOG_CONTAINER {
            return Err(self.err_in_container(p, ObjectProblem::NestedContainer));
        }
        let want_hs = match ver {
            1 => 32,
            2 => 40,
            _ => return Ok(Some(None)), // unknown header: pass over, as Vector's reader does
        };
        if hs < want_hs || hs > size {
            return Err(self.err_in_container(
                p + 4,
                ObjectProblem::HeaderSize {
                    header: hs,
                    version: ver,
                    size,
                },
            ));
        }
        let flags = u32_at(obj, 16);
        // the time stamp is at byte 24 in both header versions (version 2 adds the original time after it)
        let ts_raw = u64_at(obj, 24);
        let ts = if flags == 1 {
            Duration::from_micros(ts_raw.saturating_mul(10))
        } else {
            Duration::from_nanos(ts_raw)
        };
        let d = &obj[hs..];
        let need = |n: usize, what: &'static str| -> Result<(), LogError> {
            if d.len() < n {
                Err(self.err_in_container(
                    p,
                    ObjectProblem::TooShort {
                        what,
                        got: d.len(),
                        need: n,
                    },
                ))
            } else {
                Ok(())
            }
        };
        let (ch, frame) = match typ {
            CAN_MESSAGE | CAN_MESSAGE2 => {
                need(16, "CAN message")?;
                let ch = u16_at(d, 0);
                let fl = d[2];
                let dlc = d[3];
                let id = u32_at(d, 4);
                let ext = id & 0x8000_0000 != 0;
                let id = id & 0x1FFF_FFFF;
                let f = if fl & 0x80 != 0 {
                    Frame::new_remote(id, ext, dlc.min(8))
                } else {
                    Frame::new(id, ext, &d[8..8 + (dlc as usize).min(8)])
                };
                (
                    ch,
                    f.map_err(|e| self.err_in_container(p, ObjectProblem::Frame(e)))?,
                )
            }
            CAN_ERROR_EXT => {
                need(32, "CAN error")?;
                let ch = u16_at(d, 0);
                let dlc = (d[10] as usize).min(8);
                let id = u32_at(d, 16) & 0x1FFF_FFFF;
                (
                    ch,
                    Frame::new_error(id, &d[24..24 + dlc])
                        .map_err(|e| self.err_in_container(p, ObjectProblem::Frame(e)))?,
                )
            }
            CAN_FD_MESSAGE => {
                need(84, "CAN FD message")?;
                let ch = u16_at(d, 0);
                let fl = d[2];
                let dlc = (d[3] & 0x0F) as usize;
                let id = u32_at(d, 4);
                let fdf = d[13];
                let valid = d[14] as usize;
                let ext = id & 0x8000_0000 != 0;
                let id = id & 0x1FFF_FFFF;
                let f = if fdf & 0x1 != 0 {
                    if !is_fd_len(valid) || valid > 64 {
                        return Err(
                            self.err_in_container(p, ObjectProblem::FdLength { len: valid })
                        );
                    }
                    Frame::new_fd(id, ext, &d[20..20 + valid], fdf & 0x2 != 0, fdf & 0x4 != 0)
                } else if fl & 0x80 != 0 {
                    Frame::new_remote(id, ext, dlc.min(8) as u8)
                } else {
                    Frame::new(id, ext, &d[20..20 + dlc.min(8)])
                };
                (
                    ch,
                    f.map_err(|e| self.err_in_container(p, ObjectProblem::Frame(e)))?,
                )
            }
            CAN_FD_MESSAGE_64 => {
                need(40, "CAN FD 64 message")?;
                let ch = d[0] as u16;
                let dlc = (d[1] & 0x0F) as usize;
                let valid = d[2] as usize;
                let id = u32_at(d, 4);
                let fl = u32_at(d, 12);
                let ext_off = d[35] as usize;
                let ext = id & 0x8000_0000 != 0;
                let id = id & 0x1FFF_FFFF;
                let end = if ext_off != 0 {
                    ext_off.saturating_sub(hs).min(d.len())
                } else {
                    d.len()
                };
                let avail = end.saturating_sub(40);
                let mut data = [0u8; 64];
                if valid > 64 {
                    return Err(self.err_in_container(p, ObjectProblem::FdTooLong { len: valid }));
                }
                let n = valid.min(avail);
                data[..n].copy_from_slice(&d[40..40 + n]);
                let f = if fl & 0x1000 != 0 {
                    if !is_fd_len(valid) {
                        return Err(
                            self.err_in_container(p, ObjectProblem::FdLength { len: valid })
                        );
                    }
                    Frame::new_fd(id, ext, &data[..valid], fl & 0x2000 != 0, fl & 0x4000 != 0)
                } else if fl & 0x10 != 0 {
                    Frame::new_remote(id, ext, dlc.min(8) as u8)
                } else {
                    Frame::new(id, ext, &data[..valid.min(8)])
                };
                (
                    ch,
                    f.map_err(|e| self.err_in_container(p, ObjectProblem::Frame(e)))?,
                )
            }
            _ => return Ok(Some(None)),
        };
        let iface = self
            .channels
            .iface(ch)
            .map_err(|e| self.err_in_container(p, ObjectProblem::Channel(Box::new(e))))?;
        Ok(Some(Some(Record {
            t: Some(self.start + ts),
            iface,
            frame,
            form: Form::Log,
        })))
    }
}

impl<R: Read> Iterator for Reader<R> {
    type Item = Result<Record, LogError>;
    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            match self.next_inner() {
                Ok(Some(Some(r))) => {
                    self.stats.records += 1;
                    return Some(Ok(r));
                }
                Ok(Some(None)) => continue,
                Ok(None) => match self.next_outer() {
                    Ok(true) => continue,
                    Ok(false) => {
                        self.done = true;
                        let left = self.stream.len() - self.pos;
                        if left > 0 && self.stream[self.pos..].iter().any(|&b| b != 0) {
                            return Some(Err(self.err_in_container(
                                self.pos,
                                ObjectProblem::Cut { present: left },
                            )));
                        }
                        return None;
                    }
                    Err(e) => {
                        self.done = true;
                        return Some(Err(e));
                    }
                },
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            }
        }
        None
    }
}

/// BLF writer; the header (sizes, object count, start and stop time) is completed by [`Writer::finish`].
pub struct Writer<W: Write + Seek> {
    out: W,
    channels: ChannelMap,
    start: Option<Duration>,
    stop: Duration,
    buf: Vec<u8>,
    file_size: u64,
    uncompressed: u64,
    objects: u32,
    finished: bool,
}

impl<W: Write + Seek> Writer<W> {
    /// A writer of BLF to `out`; `channels` maps interface names to channel numbers.
    pub fn new(mut out: W, channels: ChannelMap) -> Result<Writer<W>, LogError> {
        out.write_all(&[0u8; FILE_HEADER_SIZE])?;
        Ok(Writer {
            out,
            channels,
            start: None,
            stop: Duration::ZERO,
            buf: Vec::with_capacity(CONTAINER_SIZE + 256),
            file_size: FILE_HEADER_SIZE as u64,
            uncompressed: FILE_HEADER_SIZE as u64,
            objects: 0,
            finished: false,
        })
    }

    /// Append the frame `f` seen on `iface` at `t` (since the UNIX epoch).
    pub fn write(&mut self, t: Duration, iface: IfName, f: &Frame) -> Result<(), LogError> {
        check_vector_time(Format::Blf, t)?;
        let start = *self
            .start
            .get_or_insert(Duration::from_millis(t.as_millis() as u64));
        let rel = t.checked_sub(start).ok_or_else(|| LogError::Unsupported {
            format: Format::Blf,
            what: format!("a frame at {t:?}, before the log's start at {start:?}"),
        })?;
        if rel.as_nanos() > u64::MAX as u128 {
            return Err(LogError::Unsupported {
                format: Format::Blf,
                what: format!(
                    "a frame {} s after the log's start (at most 584 years in nanoseconds)",
                    rel.as_secs()
                ),
            });
        }
        self.stop = self.stop.max(t);
        let ch = self.channels.channel(iface);
        let id = f.id()
            | if f.is_extended() && !f.is_error() {
                0x8000_0000
            } else {
                0
            };
        let mut d = [0u8; 84];
        let (typ, n) = if f.is_error() {
            d[0..2].copy_from_slice(&ch.to_le_bytes());
            d[10] = f.len() as u8;
            d[16..20].copy_from_slice(&f.id().to_le_bytes());
            d[24..24 + f.len()].copy_from_slice(f.data());
            (CAN_ERROR_EXT, 32)
        } else if f.is_fd() {
            d[0..2].copy_from_slice(&ch.to_le_bytes());
            d[3] = len_to_dlc(f.len());
            d[4..8].copy_from_slice(&id.to_le_bytes());
            d[13] = 0x1 | if f.brs() { 0x2 } else { 0 } | if f.esi() { 0x4 } else { 0 };
            d[14] = f.len() as u8;
            d[20..20 + f.len()].copy_from_slice(f.data());
            (CAN_FD_MESSAGE, 84)
        } else {
            d[0..2].copy_from_slice(&ch.to_le_bytes());
            d[2] = if f.is_rtr() { 0x80 } else { 0 };
            d[3] = f.dlc();
            d[4..8].copy_from_slice(&id.to_le_bytes());
            d[8..8 + f.len()].copy_from_slice(f.data());
            (CAN_MESSAGE, 16)
        };
        let size = 32 + n;
        let b = &mut self.buf;
        b.extend_from_slice(b"LOBJ");
        b.extend_from_slice(&32u16.to_le_bytes());
        b.extend_from_slice(&1u16.to_le_bytes());
        b.extend_from_slice(&(size as u32).to_le_bytes());
        b.extend_from_slice(&typ.to_le_bytes());
        b.extend_from_slice(&2u32.to_le_bytes()); // nanosecond timestamps
        b.extend_from_slice(&[0u8; 4]);
        b.extend_from_slice(&(rel.as_nanos() as u64).to_le_bytes());
        b.extend_from_slice(&d[..n]);
        self.objects += 1;
        if self.buf.len() >= CONTAINER_SIZE {
            self.flush_container()?;
        }
        Ok(())
    }

    fn flush_container(&mut self) -> Result<(), LogError> {
        if self.buf.is_empty() {
            return Ok(());
        }
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(6));
        z.write_all(&self.buf)?;
        let data = z.finish()?;
        let size = 32 + data.len();
        let mut h = Vec::with_capacity(32);
        h.extend_from_slice(b"LOBJ");
        h.extend_from_slice(&16u16.to_le_bytes());
        h.extend_from_slice(&1u16.to_le_bytes());
        h.extend_from_slice(&(size as u32).to_le_bytes());
        h.extend_from_slice(&LOG_CONTAINER.to_le_bytes());
        h.extend_from_slice(&2u16.to_le_bytes());
        h.extend_from_slice(&[0u8; 6]);
        h.extend_from_slice(&(self.buf.len() as u32).to_le_bytes());
        h.extend_from_slice(&[0u8; 4]);
        self.out.write_all(&h)?;
        self.out.write_all(&data)?;
        let pad = size % 4;
        self.out.write_all(&[0u8; 3][..pad])?;
        self.file_size += (size + pad) as u64;
        self.uncompressed += 32 + self.buf.len() as u64;
        self.buf.clear();
        Ok(())
    }

    /// Write the pending container and the header: the file is complete; writing may go on.
    pub fn sync(&mut self) -> Result<(), LogError> {
        if self.finished {
            return Ok(());
        }
        self.finish()?;
        self.finished = false;
        Ok(())
    }

    /// Write the last container and the header's counts and flush; later calls do nothing.
    pub fn finish(&mut self) -> Result<(), LogError> {
        if self.finished {
            return Ok(());
        }
        self.flush_container()?;
        let start = self.start.unwrap_or_default();
        let mut h = [0u8; FILE_HEADER_SIZE];
        h[..4].copy_from_slice(b"LOGG");
        h[4..8].copy_from_slice(&(FILE_HEADER_SIZE as u32).to_le_bytes());
        h[8] = 0; // application: unknown
        h[12..16].copy_from_slice(&[4, 6, 1, 0]); // BL API version
        h[16..24].copy_from_slice(&self.file_size.to_le_bytes());
        h[24..32].copy_from_slice(&self.uncompressed.to_le_bytes());
        h[32..36].copy_from_slice(&self.objects.to_le_bytes());
        for (i, v) in duration_to_systemtime(start).iter().enumerate() {
            h[40 + 2 * i..42 + 2 * i].copy_from_slice(&v.to_le_bytes());
        }
        for (i, v) in duration_to_systemtime(self.stop.max(start))
            .iter()
            .enumerate()
        {
            h[56 + 2 * i..58 + 2 * i].copy_from_slice(&v.to_le_bytes());
        }
        self.out.seek(SeekFrom::Start(0))?;
        self.out.write_all(&h)?;
        self.out.seek(SeekFrom::End(0))?;
        self.out.flush()?;
        self.finished = true;
        Ok(())
    }

    /// The writer's output (after [`Writer::finish`]).
    pub fn into_inner(self) -> W {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture;
    use std::io::Cursor;

    /// The shared mixed recording, then enough frames to span several containers.
    fn frames() -> Vec<(Duration, IfName, Frame)> {
        let mut v = fixture::mixed();
        let (end, a, _) = v[v.len() - 1];
        for i in 0..20_000u32 {
            v.push((
                end + Duration::from_micros(100 + i as u64 * 100),
                a,
                Frame::new_extended(0x0CFF1080, &i.to_le_bytes()).unwrap(),
            ));
        }
        v
    }

    fn write(fr: &[(Duration, IfName, Frame)]) -> Vec<u8> {
        let mut w = Writer::new(Cursor::new(Vec::new()), ChannelMap::default()).unwrap();
        for (t, i, f) in fr {
            w.write(*t, *i, f).unwrap();
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    #[test]
    fn round_trip_exact_to_the_nanosecond() {
        let fr = frames();
        let bytes = write(&fr);
        let back: Vec<Record> = Reader::new(&bytes[..], ChannelMap::default())
            .unwrap()
            .map(|r| r.unwrap())
            .collect();
        fixture::assert_read_back(fixture::BLF, &back, &fr);
    }

    #[test]
    fn every_truncation_is_an_error_or_a_prefix() {
        let fr = &frames()[..40];
        let bytes = write(fr);
        for cut in 0..bytes.len() {
            match Reader::new(&bytes[..cut], ChannelMap::default()) {
                Err(e) => assert!(e.to_string().contains("byte"), "{e}"),
                Ok(r) => {
                    let v: Vec<_> = r.collect();
                    let ok = v.iter().take_while(|x| x.is_ok()).count();
                    assert!(v.len() - ok <= 1, "at most one error, at the end");
                    if ok == v.len() {
                        assert!(ok <= fr.len());
                    }
                    if let Some(Err(e)) = v.last() {
                        assert!(e.to_string().contains("byte"), "{e}");
                    }
                }
            }
        }
    }

    #[test]
    fn bad_signature_and_sizes_name_offsets() {
        let mut bytes = write(&frames()[..3]);
        assert!(Reader::new(&b"LOGX"[..], ChannelMap::default()).is_err());
        bytes[144] = b'X';
        let e = Reader::new(&bytes[..], ChannelMap::default())
            .unwrap()
            .next()
            .unwrap()
            .unwrap_err();
        assert!(e.to_string().contains("byte 144"), "{e}");
    }

    /// A valid file header (144 bytes).
    fn header() -> Vec<u8> {
        write(&fixture::mixed()[..1])[..FILE_HEADER_SIZE].to_vec()
    }

    /// An object: `LOBJ`, header size `hs`, version, type, then `data` after the header.
    fn obj(typ: u32, ver: u16, hs: usize, data: &[u8]) -> Vec<u8> {
        let mut o = vec![0u8; hs];
        o[..4].copy_from_slice(b"LOBJ");
        o[4..6].copy_from_slice(&(hs as u16).to_le_bytes());
        o[6..8].copy_from_slice(&ver.to_le_bytes());
        o[8..12].copy_from_slice(&((hs + data.len()) as u32).to_le_bytes());
        o[12..16].copy_from_slice(&typ.to_le_bytes());
        o.extend_from_slice(data);
        o
    }

    /// A log container (compression `method`, uncompressed size `size`) around `content`, padded.
    fn container(method: u16, size: u32, content: &[u8]) -> Vec<u8> {
        let mut body = vec![0u8; 16];
        body[..2].copy_from_slice(&method.to_le_bytes());
        body[8..12].copy_from_slice(&size.to_le_bytes());
        body.extend_from_slice(content);
        let mut o = obj(LOG_CONTAINER, 1, 16, &body);
        o.resize(o.len().div_ceil(4) * 4, 0);
        o
    }

    /// The first error reading `bytes`.
    fn first_error(bytes: &[u8]) -> LogError {
        match Reader::new(bytes, ChannelMap::default()) {
            Err(e) => e,
            Ok(mut r) => r.find_map(|x| x.err()).expect("an error"),
        }
    }

    /// `bytes` after the file header.
    fn file(bytes: &[u8]) -> Vec<u8> {
        let mut f = header();
        f.extend_from_slice(bytes);
        f
    }

    /// The problem of the object inside the log container at byte 144.
    fn in_container(e: &LogError) -> (usize, &ObjectProblem) {
        match e {
            LogError::At {
                offset: 144,
                reason: crate::logfmt::Malformed::Blf(BlfProblem::InContainer { at, problem }),
                ..
            } => (*at, problem),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn each_header_and_object_problem_is_typed_and_named_by_its_offset() {
        let text = |b: &[u8]| first_error(b).to_string();
        assert_eq!(
            text(b"LOGX"),
            "BLF log, byte 0: the file does not start with the BLF signature LOGG"
        );
        assert_eq!(
            text(&header()[..100]),
            "BLF log, byte 100: the file ends inside its 144-byte header"
        );
        let with_size = |hs: u32| {
            let mut h = header();
            h[4..8].copy_from_slice(&hs.to_le_bytes());
            h
        };
        assert_eq!(
            text(&with_size(50)),
            "BLF log, byte 4: header size 50 is not a BLF header size"
        );
        assert_eq!(
            text(&with_size(100)),
            "BLF log, byte 4: header size 100 is shorter than the 144 bytes of a BLF header"
        );
        let mut longer = with_size(200);
        longer.extend_from_slice(&[0; 6]);
        assert!(matches!(
            first_error(&longer),
            LogError::At {
                offset: 150,
                reason: crate::logfmt::Malformed::Blf(BlfProblem::HeaderCut { size: 200 }),
                ..
            }
        ));
        assert_eq!(
            text(&longer),
            "BLF log, byte 150: the file ends inside its 200-byte header"
        );
        let mut h = header();
        h[42..44].copy_from_slice(&13u16.to_le_bytes());
        let st: Vec<u16> = (0..8).map(|i| u16_at(&h, 40 + 2 * i)).collect();
        assert_eq!(
            text(&h),
            format!("BLF log, byte 40: start time {st:?} is not a date")
        );

        assert_eq!(
            text(&file(&[1; 5])),
            "BLF log, byte 144: the file ends 5 bytes into an object header"
        );
        let mut bad_sig = obj(CAN_MESSAGE, 1, 16, &[]);
        bad_sig[3] = b'X';
        assert_eq!(
            text(&file(&bad_sig)),
            "BLF log, byte 144: no object signature LOBJ here"
        );
        let mut small = obj(CAN_MESSAGE, 1, 16, &[]);
        small[8..12].copy_from_slice(&8u32.to_le_bytes());
        assert_eq!(
            text(&file(&small)),
            "BLF log, byte 152: object size 8 is out of range (16..=16777216)"
        );
        let cut = obj(CAN_MESSAGE, 1, 32, &[0; 68]);
        assert_eq!(
            text(&file(&cut[..26])),
            "BLF log, byte 170: the file ends inside an object of 100 bytes that starts at byte 144"
        );
    }

    #[test]
    fn each_log_container_problem_is_typed_and_named_by_its_offset() {
        let text = |b: &[u8]| first_error(&file(b)).to_string();
        assert_eq!(
            text(&obj(LOG_CONTAINER, 1, 16, &[0; 8])),
            "BLF log, byte 160: log container shorter than its 16-byte header"
        );
        assert_eq!(
            text(&container(0, MAX_OBJECT as u32 + 1, &[])),
            "BLF log, byte 168: uncompressed size 16777217 is larger than 16777216"
        );
        assert_eq!(
            text(&container(5, 0, &[])),
            "BLF log, byte 160: compression method 5 is not one BLF uses (0 none, 2 zlib)"
        );
        let e = first_error(&file(&container(2, 100, &[1, 2, 3, 4, 5, 6, 7, 8])));
        let LogError::At {
            offset: 176,
            reason: crate::logfmt::Malformed::Blf(p @ BlfProblem::Zlib { .. }),
            ..
        } = &e
        else {
            panic!("{e:?}")
        };
        let zlib = std::error::Error::source(p)
            .and_then(|s| s.downcast_ref::<std::io::Error>())
            .expect("the decompressor's error is the source");
        assert_eq!(
            e.to_string(),
            format!(
                "BLF log, byte 176: zlib data of the log container does not decompress: {zlib}"
            )
        );
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
        z.write_all(&vec![0u8; MAX_OBJECT + 1]).unwrap();
        let big = z.finish().unwrap();
        assert_eq!(
            text(&container(2, 0, &big)),
            "BLF log, byte 176: log container decompresses to more than 16 MiB"
        );
        // an object begun in a container, then an object outside any container
        let begun = obj(CAN_MESSAGE, 1, 32, &[0; 68]);
        let mut two = container(0, 20, &begun[..20]);
        let second_at = FILE_HEADER_SIZE + two.len();
        two.extend_from_slice(&obj(CAN_MESSAGE, 1, 32, &[0; 16]));
        assert_eq!(
            text(&two),
            format!("BLF log, byte {second_at}: an object was left unfinished at the end of the previous log container")
        );
        assert_eq!(
            text(&container(0, 20, &begun[..20])),
            "BLF log, byte 144: in the log container there, at byte 0 of its content: the file ends inside an object (20 bytes of it present)"
        );
    }

    #[test]
    fn each_problem_of_an_object_in_a_container_is_typed() {
        let err = |content: &[u8]| first_error(&file(&container(0, 0, content)));
        let prefix = "BLF log, byte 144: in the log container there, at byte";
        let e = err(&[b'X'; 12]);
        assert!(matches!(in_container(&e), (0, ObjectProblem::NoSignature)));
        assert_eq!(
            e.to_string(),
            format!("{prefix} 0 of its content: no object signature LOBJ here")
        );
        let mut small = obj(CAN_MESSAGE, 1, 16, &[]);
        small[8..12].copy_from_slice(&8u32.to_le_bytes());
        let e = err(&small);
        assert!(matches!(
            in_container(&e),
            (8, ObjectProblem::Size { size: 8 })
        ));
        assert_eq!(
            e.to_string(),
            format!("{prefix} 8 of its content: object size 8 is out of range")
        );
        let e = err(&obj(LOG_CONTAINER, 1, 16, &[]));
        assert_eq!(
            e.to_string(),
            format!("{prefix} 0 of its content: a log container inside a log container")
        );
        let e = err(&obj(CAN_MESSAGE, 1, 20, &[0; 28]));
        assert!(matches!(
            in_container(&e),
            (
                4,
                ObjectProblem::HeaderSize {
                    header: 20,
                    version: 1,
                    size: 48
                }
            )
        ));
        assert_eq!(
            e.to_string(),
            format!("{prefix} 4 of its content: header size 20 does not fit a version 1 header in an object of 48 bytes")
        );
        let e = err(&obj(CAN_MESSAGE, 1, 32, &[0; 8]));
        assert_eq!(
            e.to_string(),
            format!("{prefix} 0 of its content: CAN message object of 8 data bytes, needs 16")
        );
        // an 11-bit identifier that does not fit 11 bits
        let mut d = [0u8; 16];
        d[0] = 1;
        d[3] = 8;
        d[4..8].copy_from_slice(&0x800u32.to_le_bytes());
        let e = err(&obj(CAN_MESSAGE, 1, 32, &d));
        let (_, p) = in_container(&e);
        assert_eq!(
            std::error::Error::source(p).and_then(|s| s.downcast_ref::<crate::frame::FrameError>()),
            Some(&crate::frame::FrameError::IdTooLarge {
                id: 0x800,
                bits: 11
            })
        );
        assert_eq!(
            e.to_string(),
            format!("{prefix} 0 of its content: identifier 0x800 does not fit in 11 bits")
        );
        let mut d = [0u8; 84];
        d[13] = 1;
        d[14] = 13;
        let e = err(&obj(CAN_FD_MESSAGE, 1, 32, &d));
        assert!(matches!(
            in_container(&e),
            (0, ObjectProblem::FdLength { len: 13 })
        ));
        assert_eq!(
            e.to_string(),
            format!("{prefix} 0 of its content: CAN FD data length 13 is not a CAN FD length")
        );
        let mut d = [0u8; 40];
        d[2] = 65;
        let e = err(&obj(CAN_FD_MESSAGE_64, 1, 32, &d));
        assert!(matches!(
            in_container(&e),
            (0, ObjectProblem::FdTooLong { len: 65 })
        ));
        assert_eq!(
            e.to_string(),
            format!("{prefix} 0 of its content: CAN FD data length 65 is larger than 64")
        );
    }

    #[test]
    fn complete_after_every_sync() {
        let fr = &frames()[..30];
        let mut w = Writer::new(Cursor::new(Vec::new()), ChannelMap::default()).unwrap();
        for (k, (t, i, f)) in fr.iter().enumerate() {
            w.write(*t, *i, f).unwrap();
            if k % 7 == 6 {
                w.sync().unwrap();
                let bytes = w.out.get_ref().clone();
                let n = Reader::new(&bytes[..], ChannelMap::default())
                    .unwrap()
                    .collect::<Result<Vec<_>, _>>()
                    .unwrap()
                    .len();
                assert_eq!(n, k + 1);
            }
        }
        w.finish().unwrap();
        let bytes = w.into_inner().into_inner();
        assert_eq!(
            Reader::new(&bytes[..], ChannelMap::default())
                .unwrap()
                .count(),
            fr.len()
        );
    }
}
