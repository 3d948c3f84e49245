//! ASAM MDF 4 files with CAN bus logging groups (ASAM MDF bus logging: channel groups whose
//! structure channel is `CAN_DataFrame`, `CAN_RemoteFrame` or `CAN_ErrorFrame`, with members
//! `BusChannel`, `ID`, `IDE`, `DLC`, `DataLength`, `DataBytes`, `EDL`, `BRS`, `ESI`, …), as
//! asammdf, python-can and data loggers write them.
//!
//! Read: sorted and unsorted data groups; data in DT, DL lists, HL and DZ blocks (deflate, and
//! transposed deflate); `DataBytes` fixed or variable length (VLSD signal data); a float or
//! integer master with an identity or linear conversion. The file is read into memory. Times are
//! the header's start (ns, UTC) plus the master value, rounded to the nanosecond. Other groups
//! (signals of other kinds) are passed over.
//!
//! Written: one unsorted data group with the three CAN groups (record ids 1, 2, 3), a float64
//! master in seconds from a start time on a whole nanosecond, fixed 64-byte `DataBytes`; the file
//! is marked unfinished (`UnFinMF`) until [`Writer::finish`] fills in counts and lengths.

use super::types::{ChannelMap, Format, LogError};
use crate::candump::{Form, IfName, ReadStats, Record};
use crate::frame::{is_fd_len, Frame};
use std::borrow::Cow;
use std::io::{Read, Seek, SeekFrom, Write};
use std::time::Duration;

const FMT: Format = Format::Mf4;
/// Largest decompressed data accepted (a bound on memory for damaged files).
pub const MAX_DATA: usize = 1 << 31;

use super::types::Malformed;
pub use super::types::RecordError;

fn err(at: u64, reason: impl Into<String>) -> LogError {
    LogError::at(FMT, at, reason)
}

struct Block<'a> {
    at: u64,
    id: [u8; 2],
    links: Vec<u64>,
    data: &'a [u8],
}

impl Block<'_> {
    fn link(&self, i: usize) -> u64 {
        self.links.get(i).copied().unwrap_or(0)
    }
    fn d_u8(&self, o: usize) -> Result<u8, LogError> {
        self.data.get(o).copied().ok_or_else(|| self.short(o + 1))
    }
    fn d_u16(&self, o: usize) -> Result<u16, LogError> {
        let b = self.data.get(o..o + 2).ok_or_else(|| self.short(o + 2))?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn d_u32(&self, o: usize) -> Result<u32, LogError> {
        let b = self.data.get(o..o + 4).ok_or_else(|| self.short(o + 4))?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn d_u64(&self, o: usize) -> Result<u64, LogError> {
        let b = self.data.get(o..o + 8).ok_or_else(|| self.short(o + 8))?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    fn d_f64(&self, o: usize) -> Result<f64, LogError> {
        Ok(f64::from_bits(self.d_u64(o)?))
    }
    fn short(&self, need: usize) -> LogError {
        err(
            self.at,
            format!(
                "##{} block has {} data bytes, needs {need}",
                String::from_utf8_lossy(&self.id),
                self.data.len()
            ),
        )
    }
}

fn block<'a>(buf: &'a [u8], at: u64, want: &[&[u8; 2]]) -> Result<Block<'a>, LogError> {
    let a = usize::try_from(at).map_err(|_| err(at, "link beyond the file"))?;
    let h = buf.get(a..a.saturating_add(24)).ok_or_else(|| {
        err(
            at,
            format!(
                "a link points to byte {at}, beyond the file's {} bytes",
                buf.len()
            ),
        )
    })?;
    if &h[..2] != b"##" {
        return Err(err(at, "no block here (a link points into other data)"));
    }
    let id = [h[2], h[3]];
    if !want.is_empty() && !want.iter().any(|w| **w == id) {
        let names: Vec<String> = want
            .iter()
            .map(|w| format!("##{}", String::from_utf8_lossy(&w[..])))
            .collect();
        return Err(err(
            at,
            format!(
                "found a ##{} block where {} was expected",
                String::from_utf8_lossy(&id),
                names.join(" or ")
            ),
        ));
    }
    let len = u64::from_le_bytes(h[8..16].try_into().unwrap_or([0; 8]));
    let nl = u64::from_le_bytes(h[16..24].try_into().unwrap_or([0; 8]));
    if len < 24 || len > (buf.len() - a) as u64 {
        return Err(err(
            at + 8,
            format!(
                "block length {len} does not fit in the file ({} bytes left)",
                buf.len() - a
            ),
        ));
    }
    if nl > (len - 24) / 8 {
        return Err(err(
            at + 16,
            format!("{nl} links do not fit in a block of {len} bytes"),
        ));
    }
    let len = len as usize;
    let nl = nl as usize;
    let links = (0..nl)
        .map(|i| {
            let o = a + 24 + 8 * i;
            u64::from_le_bytes(buf[o..o + 8].try_into().unwrap_or([0; 8]))
        })
        .collect();
    Ok(Block {
        at,
        id,
        links,
        data: &buf[a + 24 + 8 * nl..a + len],
    })
}

fn text(buf: &[u8], at: u64) -> Result<String, LogError> {
    if at == 0 {
        return Ok(String::new());
    }
    let b = block(buf, at, &[b"TX", b"MD"])?;
    let end = b.data.iter().position(|&c| c == 0).unwrap_or(b.data.len());
    Ok(String::from_utf8_lossy(&b.data[..end]).into_owned())
}

/// The bytes of a data block chain (DT/SD/RD, DZ, DL, HL), concatenated.
fn data_of<'a>(buf: &'a [u8], at: u64, depth: u32) -> Result<Cow<'a, [u8]>, LogError> {
    if at == 0 {
        return Ok(Cow::Borrowed(&[]));
    }
    if depth > 4 {
        return Err(err(at, "data block lists nest too deep"));
    }
    let b = block(buf, at, &[])?;
    match &b.id {
        b"DT" | b"SD" | b"RD" | b"DV" => Ok(Cow::Borrowed(b.data)),
        b"DZ" => {
            let org_len = b.d_u64(8)?;
            let zip = b.d_u8(2)?;
            let param = b.d_u32(4)? as usize;
            let zlen = b.d_u64(16)? as usize;
            let z = b
                .data
                .get(24..24usize.saturating_add(zlen))
                .ok_or_else(|| {
                    err(
                        at + 48,
                        format!("compressed length {zlen} exceeds the ##DZ block"),
                    )
                })?;
            if org_len as usize > MAX_DATA {
                return Err(err(
                    at + 32,
                    format!("uncompressed length {org_len} is larger than {MAX_DATA}"),
                ));
            }
            let mut out = Vec::with_capacity((org_len as usize).min(1 << 26));
            flate2::read::ZlibDecoder::new(z)
                .take(org_len + 1)
                .read_to_end(&mut out)
                .map_err(|source| LogError::At {
                    format: FMT,
                    offset: at + 48,
                    reason: Malformed::Mf4Deflate { source },
                })?;
            if out.len() as u64 != org_len {
                return Err(err(
                    at + 32,
                    format!(
                        "##DZ block decompresses to {} bytes, not the {org_len} it states",
                        out.len()
                    ),
                ));
            }
            match zip {
                0 => {}
                1 => {
                    if param == 0 {
                        return Err(err(at + 28, "transposition with 0 columns"));
                    }
                    let rows = out.len() / param;
                    let n = rows * param;
                    let mut t = vec![0u8; out.len()];
                    for c in 0..param {
                        for r in 0..rows {
                            t[r * param + c] = out[c * rows + r];
                        }
                    }
                    t[n..].copy_from_slice(&out[n..]);
                    out = t;
                }
                z => {
                    return Err(err(
                        at + 26,
                        format!("zip type {z} is not deflate (0) or transposed deflate (1)"),
                    ))
                }
            }
            Ok(Cow::Owned(out))
        }
        b"DL" => {
            let mut out = Vec::new();
            let mut cur = Some(b);
            let mut hops = 0;
            while let Some(dl) = cur {
                let count = dl.d_u32(4)? as usize;
                if count + 1 > dl.links.len() {
                    return Err(err(
                        dl.at,
                        format!(
                            "##DL block lists {count} blocks but has {} links",
                            dl.links.len()
                        ),
                    ));
                }
                for &l in &dl.links[1..1 + count] {
                    out.extend_from_slice(&data_of(buf, l, depth + 1)?);
                    if out.len() > MAX_DATA {
                        return Err(err(dl.at, "data larger than 2 GiB"));
                    }
                }
                let next = dl.link(0);
                hops += 1;
                if hops > 1_000_000 {
                    return Err(err(dl.at, "##DL chain does not end"));
                }
                cur = if next == 0 {
                    None
                } else {
                    Some(block(buf, next, &[b"DL"])?)
                };
            }
            Ok(Cow::Owned(out))
        }
        b"HL" => data_of(buf, b.link(0), depth + 1),
        other => Err(err(
            at,
            format!(
                "a data link points to a ##{} block",
                String::from_utf8_lossy(other)
            ),
        )),
    }
}

/// A member of a CAN group: where its value is in the record.
#[derive(Debug, Clone, Copy, Default)]
struct Field {
    byte: usize,
    bit: u32,
    bits: u32,
    big_endian: bool,
    /// Variable-length (VLSD): the record holds an offset into `sd`.
    vlsd: bool,
    sd: u64,
    present: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Data,
    Remote,
    Error,
}

#[derive(Debug, Default, Clone, Copy)]
struct Master {
    field: Field,
    float: bool,
    a: f64,
    b: f64,
}

struct Group {
    kind: Kind,
    at: u64,
    record_id: u64,
    cycles: u64,
    size: usize,
    master: Master,
    ch: Field,
    id: Field,
    ide: Field,
    dlc: Field,
    len: Field,
    bytes: Field,
    edl: Field,
    brs: Field,
    esi: Field,
}

fn field_of(cn: &Block<'_>) -> Result<Field, LogError> {
    let typ = cn.d_u8(0)?;
    let dt = cn.d_u8(2)?;
    let bit = cn.d_u8(3)? as u32;
    let byte = cn.d_u32(4)? as usize;
    let bits = cn.d_u32(8)?;
    if bit > 7 {
        return Err(err(cn.at, format!("bit offset {bit} is larger than 7")));
    }
    if dt == 10 || dt == 6 || dt == 7 {
        // byte array
        if bits % 8 != 0 || bits > 8 * 4096 {
            return Err(err(cn.at, format!("byte array of {bits} bits")));
        }
    } else if !matches!(dt, 0..=5) {
        return Err(err(
            cn.at,
            format!("data type {dt} is not a number or byte array"),
        ));
    } else if bits == 0 || bits > 64 {
        return Err(err(cn.at, format!("{bits}-bit number")));
    }
    Ok(Field {
        byte,
        bit,
        bits,
        big_endian: dt == 1 || dt == 3 || dt == 5,
        vlsd: typ == 1,
        sd: cn.link(5),
        present: true,
    })
}

fn uint(rec: &[u8], f: &Field) -> Option<u64> {
    let nbytes = (f.bit + f.bits).div_ceil(8) as usize;
    let b = rec.get(f.byte..f.byte + nbytes)?;
    let mut v: u128 = 0;
    if f.big_endian {
        for &x in b {
            v = (v << 8) | x as u128;
        }
    } else {
        for &x in b.iter().rev() {
            v = (v << 8) | x as u128;
        }
    }
    let v = v >> f.bit;
    let mask = if f.bits >= 64 {
        u64::MAX as u128
    } else {
        (1u128 << f.bits) - 1
    };
    Some((v & mask) as u64)
}

/// Reads a whole MF4 file; yields its CAN frames in time order.
#[derive(Debug)]
pub struct Reader {
    recs: std::vec::IntoIter<Record>,
    stats: ReadStats,
    pending_err: Option<LogError>,
}

impl Reader {
    /// A reader over the whole MF4 file in `buf`; `channels` maps channel numbers to interface names.
    pub fn new(buf: &[u8], channels: ChannelMap) -> Result<Reader, LogError> {
        let (recs, err) = read_all(buf, &channels)?;
        Ok(Reader {
            stats: ReadStats {
                lines: recs.len() as u64,
                records: 0,
                skipped: 0,
            },
            recs: recs.into_iter(),
            pending_err: err,
        })
    }
    /// What the reader has seen so far.
    pub fn stats(&self) -> ReadStats {
        self.stats
    }
}

impl Iterator for Reader {
    type Item = Result<Record, LogError>;
    fn next(&mut self) -> Option<Self::Item> {
        match self.recs.next() {
            Some(r) => {
                self.stats.records += 1;
                Some(Ok(r))
            }
            None => self.pending_err.take().map(Err),
        }
    }
}

/// Every CAN frame of the file, sorted by time; an error in the data (after the structure was
/// read) comes with the frames before it.
fn read_all(
    buf: &[u8],
    channels: &ChannelMap,
) -> Result<(Vec<Record>, Option<LogError>), LogError> {
    if buf.len() < 64 {
        return Err(err(
            buf.len() as u64,
            "the file ends inside its 64-byte identification block",
        ));
    }
    if &buf[..8] == b"UnFinMF " {
        return Err(err(0, "the MF4 file is not finalized (its writer stopped before completing it); finalize it with the tool that wrote it"));
    }
    if &buf[..8] != b"MDF     " {
        return Err(err(0, "the file does not start with the MDF signature"));
    }
    let ver = u16::from_le_bytes([buf[28], buf[29]]);
    if !(400..500).contains(&ver) {
        return Err(err(
            28,
            format!("MDF version {ver} is not 4.x (MDF 3 files are not read)"),
        ));
    }
    let hd = block(buf, 64, &[b"HD"])?;
    let start_ns = hd.d_u64(0)?;
    let start = Duration::from_nanos(start_ns);
    let mut out: Vec<Record> = Vec::new();
    let mut dg_at = hd.link(0);
    let mut seen = 0usize;
    let mut any_can = false;
    while dg_at != 0 {
        seen += 1;
        if seen > 100_000 {
            return Err(err(dg_at, "data group chain does not end"));
        }
        let dg = block(buf, dg_at, &[b"DG"])?;
        let rid = dg.d_u8(0)? as usize;
        if !matches!(rid, 0 | 1 | 2 | 4 | 8) {
            return Err(err(
                dg.at + 24 + 8 * dg.links.len() as u64,
                format!("record id size {rid} is not 0, 1, 2, 4 or 8"),
            ));
        }
        // channel groups of this data group
        let mut groups: Vec<Group> = Vec::new();
        let mut sizes: Vec<(u64, Option<usize>)> = Vec::new(); // record id → record length (None = VLSD)
        let mut cg_at = dg.link(1);
        let mut ncg = 0;
        while cg_at != 0 {
            ncg += 1;
            if ncg > 65_536 {
                return Err(err(cg_at, "channel group chain does not end"));
            }
            let cg = block(buf, cg_at, &[b"CG"])?;
            let rec_id = cg.d_u64(0)?;
            let flags = cg.d_u16(16)?;
            let size = cg.d_u32(24)? as usize + cg.d_u32(28)? as usize;
            sizes.push((rec_id, if flags & 1 != 0 { None } else { Some(size) }));
            if flags & 1 == 0 {
                if let Some(g) = can_group(buf, &cg, size)? {
                    groups.push(g);
                }
            }
            cg_at = cg.link(0);
        }
        if groups.is_empty() {
            dg_at = dg.link(0);
            continue;
        }
        any_can = true;
        let data = data_of(buf, dg.link(2), 0)?;
        // split into records per group
        let mut per: Vec<Vec<&[u8]>> = groups.iter().map(|_| Vec::new()).collect();
        let mut p = 0usize;
        let mut data_err = None;
        if rid == 0 {
            if sizes.len() != 1 {
                return Err(err(
                    dg.at,
                    "several channel groups in a data group without record ids",
                ));
            }
            let g = &groups[0];
            let n = data.len().checked_div(g.size).unwrap_or(0);
            if (n as u64) < g.cycles {
                data_err = Some(err(
                    dg.link(2),
                    format!(
                        "the data holds {n} records of channel group at byte {}, which states {}",
                        g.at, g.cycles
                    ),
                ));
            }
            for i in 0..(n as u64).min(g.cycles) as usize {
                per[0].push(&data[i * g.size..(i + 1) * g.size]);
            }
        } else {
            while p < data.len() {
                let Some(idb) = data.get(p..p + rid) else {
                    data_err = Some(err(
                        dg.link(2),
                        format!("the data ends inside a record id at byte {p} of the data"),
                    ));
                    break;
                };
                let mut id = 0u64;
                for &x in idb.iter().rev() {
                    id = (id << 8) | x as u64;
                }
                let Some(&(_, sz)) = sizes.iter().find(|(r, _)| *r == id) else {
                    data_err = Some(err(
                        dg.link(2),
                        format!("record id {id} at byte {p} of the data names no channel group"),
                    ));
                    break;
                };
                let body = p + rid;
                let len = match sz {
                    Some(s) => s,
                    None => match data.get(body..body + 4) {
                        Some(b) => 4 + u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize,
                        None => usize::MAX,
                    },
                };
                let Some(rec) = body.checked_add(len).and_then(|e| data.get(body..e)) else {
                    data_err = Some(err(
                        dg.link(2),
                        format!("the data ends inside a record at byte {p} of the data"),
                    ));
                    break;
                };
                if let Some(gi) = groups.iter().position(|g| g.record_id == id) {
                    per[gi].push(rec);
                }
                p = body + len;
            }
        }
        for (g, recs) in groups.iter().zip(&per) {
            let sd = if g.bytes.vlsd {
                Some(data_of(buf, g.bytes.sd, 0)?)
            } else {
                None
            };
            for rec in recs {
                match decode(g, rec, sd.as_deref(), channels, start) {
                    Ok(r) => out.push(r),
                    Err(reason) => {
                        data_err.get_or_insert(LogError::Record {
                            format: FMT,
                            offset: g.at,
                            reason,
                        });
                        break;
                    }
                }
            }
        }
        if let Some(e) = data_err {
            out.sort_by_key(|r| r.t);
            return Ok((out, Some(e)));
        }
        dg_at = dg.link(0);
    }
    if !any_can {
        return Err(err(64, "the file has no CAN bus logging group (no channel group with a CAN_DataFrame, CAN_RemoteFrame or CAN_ErrorFrame channel)"));
    }
    out.sort_by_key(|r| r.t);
    Ok((out, None))
}

/// The CAN group described by this channel group, if it is one.
fn can_group(buf: &[u8], cg: &Block<'_>, size: usize) -> Result<Option<Group>, LogError> {
    let mut master = None;
    let mut kind = None;
    let mut members: Vec<(String, Field)> = Vec::new();
    let mut cn_at = cg.link(1);
    let mut n = 0;
    while cn_at != 0 {
        n += 1;
        if n > 100_000 {
            return Err(err(cn_at, "channel chain does not end"));
        }
        let cn = block(buf, cn_at, &[b"CN"])?;
        let name = text(buf, cn.link(2))?;
        let typ = cn.d_u8(0)?;
        if typ == 2 || typ == 3 {
            let f = field_of(&cn)?;
            let dt = cn.d_u8(2)?;
            let (a, b) = conversion(buf, cn.link(4))?;
            master = Some(Master {
                field: f,
                float: dt == 4 || dt == 5,
                a,
                b,
            });
        }
        let base = name.rsplit(['.', '/', '\\']).next().unwrap_or("");
        let k = match base {
            "CAN_DataFrame" => Some(Kind::Data),
            "CAN_RemoteFrame" => Some(Kind::Remote),
            "CAN_ErrorFrame" => Some(Kind::Error),
            _ => None,
        };
        if let Some(k) = k {
            kind = Some(k);
            // members: the composition's channels
            let mut m_at = cn.link(1);
            let mut m = 0;
            while m_at != 0 {
                m += 1;
                if m > 1000 {
                    return Err(err(m_at, "structure member chain does not end"));
                }
                let mb = block(buf, m_at, &[b"CN", b"CA"])?;
                if &mb.id == b"CA" {
                    break;
                }
                let mname = text(buf, mb.link(2))?;
                members.push((
                    mname.rsplit('.').next().unwrap_or("").to_string(),
                    field_of(&mb)?,
                ));
                m_at = mb.link(0);
            }
        } else if let Some((grp, member)) = name.rsplit_once('.') {
            // flat form: channels named CAN_DataFrame.ID and so on
            let g = grp.rsplit(['.', '/']).next().unwrap_or("");
            if matches!(g, "CAN_DataFrame" | "CAN_RemoteFrame" | "CAN_ErrorFrame") {
                kind.get_or_insert(match g {
                    "CAN_DataFrame" => Kind::Data,
                    "CAN_RemoteFrame" => Kind::Remote,
                    _ => Kind::Error,
                });
                members.push((member.to_string(), field_of(&cn)?));
            }
        }
        cn_at = cn.link(0);
    }
    let Some(kind) = kind else { return Ok(None) };
    let master = master.ok_or_else(|| err(cg.at, "CAN group has no master (time) channel"))?;
    let get = |n: &str| {
        members
            .iter()
            .find(|(m, _)| m == n)
            .map(|(_, f)| *f)
            .unwrap_or_default()
    };
    let g = Group {
        kind,
        at: cg.at,
        record_id: cg.d_u64(0)?,
        cycles: cg.d_u64(8)?,
        size,
        master,
        ch: get("BusChannel"),
        id: get("ID"),
        ide: get("IDE"),
        dlc: get("DLC"),
        len: get("DataLength"),
        bytes: get("DataBytes"),
        edl: get("EDL"),
        brs: get("BRS"),
        esi: get("ESI"),
    };
    if !g.id.present {
        return Err(err(cg.at, "CAN group has no ID member"));
    }
    for f in [
        &g.master.field,
        &g.ch,
        &g.id,
        &g.ide,
        &g.dlc,
        &g.len,
        &g.edl,
        &g.brs,
        &g.esi,
    ] {
        if f.present && !f.vlsd && f.byte + (f.bit + f.bits).div_ceil(8) as usize > size {
            return Err(err(
                cg.at,
                format!(
                    "a member at byte {} lies outside the {size}-byte record",
                    f.byte
                ),
            ));
        }
    }
    if g.bytes.present && !g.bytes.vlsd && g.bytes.byte + (g.bytes.bits / 8) as usize > size {
        return Err(err(cg.at, "DataBytes lie outside the record"));
    }
    if kind == Kind::Data && !g.bytes.present {
        return Err(err(cg.at, "CAN_DataFrame group has no DataBytes member"));
    }
    Ok(Some(g))
}

/// (offset, factor) of an identity or linear conversion.
fn conversion(buf: &[u8], at: u64) -> Result<(f64, f64), LogError> {
    if at == 0 {
        return Ok((0.0, 1.0));
    }
    let cc = block(buf, at, &[b"CC"])?;
    match cc.d_u8(0)? {
        0 => Ok((0.0, 1.0)),
        1 => Ok((cc.d_f64(24)?, cc.d_f64(32)?)),
        t => Err(err(
            at,
            format!("time conversion of type {t} (only identity and linear are read)"),
        )),
    }
}

fn decode(
    g: &Group,
    rec: &[u8],
    sd: Option<&[u8]>,
    channels: &ChannelMap,
    start: Duration,
) -> Result<Record, RecordError> {
    let m = &g.master;
    let raw = uint(rec, &m.field).ok_or(RecordError::TimeOutside)?;
    let v = if m.float {
        match m.field.bits {
            64 => f64::from_bits(raw),
            32 => f32::from_bits(raw as u32) as f64,
            bits => return Err(RecordError::FloatTime { bits }),
        }
    } else {
        raw as f64
    };
    let secs = m.a + m.b * v;
    // relative to the header's start; may be negative (python-can's writer starts at "now")
    let ns = start.as_nanos() as i128
        + if secs.is_finite() && secs.abs() < 1e12 {
            (secs * 1e9).round() as i128
        } else {
            i128::MAX / 2
        };
    if !(0..=u64::MAX as i128).contains(&ns) {
        return Err(RecordError::NotSince1970 { secs, start });
    }
    let t = Duration::from_nanos(ns as u64);
    let get = |f: &Field, def: u64| -> Result<u64, RecordError> {
        if !f.present {
            return Ok(def);
        }
        uint(rec, f).ok_or(RecordError::MemberOutside)
    };
    let ch = get(&g.ch, 1)?;
    let raw_id = get(&g.id, 0)?;
    let ide = if g.ide.present {
        get(&g.ide, 0)? != 0
    } else {
        raw_id & 0x8000_0000 != 0 || (raw_id & 0x1FFF_FFFF) > 0x7FF
    };
    let id = (raw_id & 0x1FFF_FFFF) as u32;
    let dlc = get(&g.dlc, 0)? as usize;
    let edl = get(&g.edl, 0)? != 0;
    let bytes: &[u8] = if g.bytes.present {
        if g.bytes.vlsd {
            let off = uint(
                rec,
                &Field {
                    bits: 64,
                    bit: 0,
                    ..g.bytes
                },
            )
            .ok_or(RecordError::BytesOffsetOutside)? as usize;
            let sd = sd.unwrap_or(&[]);
            let l = sd
                .get(off..off + 4)
                .ok_or(RecordError::BytesOffsetBeyond { offset: off })?;
            let l = u32::from_le_bytes([l[0], l[1], l[2], l[3]]) as usize;
            sd.get(off + 4..off + 4 + l)
                .ok_or(RecordError::BytesRunBeyond { offset: off })?
        } else {
            &rec[g.bytes.byte..g.bytes.byte + (g.bytes.bits / 8) as usize]
        }
    } else {
        &[]
    };
    let fd_len = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
    let len = if g.len.present {
        get(&g.len, 0)? as usize
    } else if edl {
        fd_len[dlc & 15]
    } else {
        dlc.min(8)
    };
    let frame = match g.kind {
        Kind::Remote => Frame::new_remote(id, ide, dlc.min(8) as u8),
        Kind::Error => {
            let n = len.min(8).min(bytes.len());
            Frame::new_error(id, &bytes[..n])
        }
        Kind::Data => {
            if len > bytes.len() {
                return Err(RecordError::LengthExceedsBytes {
                    len,
                    bytes: bytes.len(),
                });
            }
            if edl {
                if !is_fd_len(len) {
                    return Err(RecordError::FdLength { len });
                }
                Frame::new_fd(
                    id,
                    ide,
                    &bytes[..len],
                    get(&g.brs, 0)? != 0,
                    get(&g.esi, 0)? != 0,
                )
            } else {
                Frame::new(id, ide, &bytes[..len.min(8)])
            }
        }
    }?;
    let ch = u16::try_from(ch).map_err(|_| RecordError::Channel { channel: ch })?;
    let iface = channels
        .iface(ch)
        .map_err(|e| RecordError::Iface(Box::new(e)))?;
    Ok(Record {
        t: Some(t),
        iface,
        frame,
        form: Form::Log,
    })
}

// ---------------------------------------------------------------------------------------------
// writer

const DATA_REC: usize = 80; // t f64, BusChannel, ID+IDE, DLC, DataLength, flags, 64 bytes
const RTR_REC: usize = 16;

struct Out {
    buf: Vec<u8>,
}

impl Out {
    fn at(&self) -> u64 {
        self.buf.len() as u64
    }
    /// Append a block; returns its position.
    fn block(&mut self, id: &[u8; 2], links: &[u64], data: &[u8]) -> u64 {
        let at = self.at();
        let len = 24 + 8 * links.len() + data.len();
        self.buf.extend_from_slice(b"##");
        self.buf.extend_from_slice(id);
        self.buf.extend_from_slice(&[0; 4]);
        self.buf.extend_from_slice(&(len as u64).to_le_bytes());
        self.buf
            .extend_from_slice(&(links.len() as u64).to_le_bytes());
        for l in links {
            self.buf.extend_from_slice(&l.to_le_bytes());
        }
        self.buf.extend_from_slice(data);
        while !self.buf.len().is_multiple_of(8) {
            self.buf.push(0);
        }
        at
    }
    fn tx(&mut self, s: &str) -> u64 {
        let mut d = s.as_bytes().to_vec();
        d.push(0);
        self.block(b"TX", &[], &d)
    }
    fn patch(&mut self, at: u64, v: u64) {
        let a = at as usize;
        self.buf[a..a + 8].copy_from_slice(&v.to_le_bytes());
    }
}

/// One channel: (name, type, sync, data type, bit offset, byte offset, bit count).
struct Ch<'a>(&'a str, u8, u8, u8, u8, u32, u32);

fn cn_data(c: &Ch<'_>) -> Vec<u8> {
    let mut d = Vec::with_capacity(72);
    d.extend_from_slice(&[c.1, c.2, c.3, c.4]);
    d.extend_from_slice(&c.5.to_le_bytes());
    d.extend_from_slice(&c.6.to_le_bytes());
    d.extend_from_slice(&0u32.to_le_bytes()); // flags
    d.extend_from_slice(&0u32.to_le_bytes()); // invalidation bit
    d.extend_from_slice(&[0, 0, 0, 0]); // precision, reserved, attachments
    d.extend_from_slice(&[0u8; 48]);
    d
}

/// Channels are written last-first so each block's `next` link is known.
fn channel_chain(o: &mut Out, chans: &[Ch<'_>], compositions: &[u64], source: u64) -> u64 {
    let mut next = 0u64;
    for (i, c) in chans.iter().enumerate().rev() {
        let name = o.tx(c.0);
        let comp = compositions.get(i).copied().unwrap_or(0);
        next = o.block(b"CN", &[next, comp, name, source, 0, 0, 0, 0], &cn_data(c));
    }
    next
}

/// MF4 writer (see the module doc for the layout).
pub struct Writer<W: Write + Seek> {
    out: W,
    channels: ChannelMap,
    start: Option<Duration>,
    /// Where the header's start time, the three cycle counters and the DT length are.
    hd_time_at: u64,
    cycles_at: [u64; 3],
    dt_at: u64,
    counts: [u64; 3],
    data_len: u64,
    buf: Vec<u8>,
    finished: bool,
}

impl<W: Write + Seek> Writer<W> {
    /// A writer of MF4 to `out`; `channels` maps interface names to channel numbers.
    pub fn new(mut out: W, channels: ChannelMap) -> Result<Writer<W>, LogError> {
        let mut o = Out { buf: Vec::new() };
        // identification block (unfinished until finish())
        let mut id = Vec::with_capacity(64);
        id.extend_from_slice(b"UnFinMF 4.10    dogsync ");
        id.extend_from_slice(&[0; 4]);
        id.extend_from_slice(&410u16.to_le_bytes());
        id.extend_from_slice(&[0; 30]);
        id.extend_from_slice(&0x5u16.to_le_bytes()); // cycle counters and last DT length to update
        id.extend_from_slice(&[0; 2]);
        o.buf.extend_from_slice(&id);
        // HD: links dg, fh, ch, at, ev, md; data start ns, tz, dst, flags, class, flags, res, angle, distance
        let hd_at = o.at();
        let mut hd = Vec::new();
        hd.extend_from_slice(&0u64.to_le_bytes());
        hd.extend_from_slice(&0i16.to_le_bytes());
        hd.extend_from_slice(&0i16.to_le_bytes());
        hd.extend_from_slice(&[0, 0, 0, 0]);
        hd.extend_from_slice(&[0u8; 16]);
        o.block(b"HD", &[0; 6], &hd);
        let hd_time_at = hd_at + 24 + 48;
        let md = o.block(b"MD", &[], b"<FHcomment><TX>CAN bus log</TX><tool_id>dogsync</tool_id><tool_vendor>dogsync</tool_vendor><tool_version>1</tool_version></FHcomment>\0");
        let mut fh = Vec::new();
        fh.extend_from_slice(&0u64.to_le_bytes());
        fh.extend_from_slice(&[0u8; 8]);
        let fh_at = o.block(b"FH", &[0, md], &fh);
        o.patch(hd_at + 24 + 8, fh_at);
        let si_name = o.tx("CAN");
        let si = o.block(b"SI", &[si_name, si_name, 0], &[2, 2, 0, 0, 0, 0, 0, 0]);
        let acq = o.tx("CAN");

        let mut cgs = [0u64; 3];
        let mut cycles_at = [0u64; 3];
        for (k, gname) in ["CAN_DataFrame", "CAN_RemoteFrame", "CAN_ErrorFrame"]
            .iter()
            .enumerate()
        {
            let n = |m: &str| format!("{gname}.{m}");
            let names: Vec<String> = [
                "BusChannel",
                "ID",
                "IDE",
                "DLC",
                "DataLength",
                "Dir",
                "EDL",
                "BRS",
                "ESI",
                "DataBytes",
            ]
            .iter()
            .map(|m| n(m))
            .collect();
            let mut members = vec![
                Ch(&names[0], 0, 0, 0, 0, 8, 8),
                Ch(&names[1], 0, 0, 0, 0, 9, 29),
                Ch(&names[2], 0, 0, 0, 7, 12, 1),
                Ch(&names[3], 0, 0, 0, 0, 13, 4),
                Ch(&names[4], 0, 0, 0, 0, 14, 8),
                Ch(&names[5], 0, 0, 0, 0, 15, 1),
            ];
            let size = if k == 1 { RTR_REC } else { DATA_REC };
            if k != 1 {
                members.push(Ch(&names[6], 0, 0, 0, 1, 15, 1));
                members.push(Ch(&names[7], 0, 0, 0, 2, 15, 1));
                members.push(Ch(&names[8], 0, 0, 0, 3, 15, 1));
                members.push(Ch(&names[9], 0, 0, 10, 0, 16, 512));
            }
            let first_member = channel_chain(&mut o, &members, &[], 0);
            let top = [
                Ch("t", 2, 1, 4, 0, 0, 64),
                Ch(gname, 0, 0, 10, 0, 8, ((size - 8) * 8) as u32),
            ];
            let first = channel_chain(&mut o, &top, &[0, first_member], 0);
            let mut cg = Vec::new();
            cg.extend_from_slice(&(k as u64 + 1).to_le_bytes()); // record id
            cg.extend_from_slice(&0u64.to_le_bytes()); // cycles
            cg.extend_from_slice(&0x2u16.to_le_bytes()); // bus event
            cg.extend_from_slice(&(b'.' as u16).to_le_bytes());
            cg.extend_from_slice(&[0; 4]);
            cg.extend_from_slice(&(size as u32).to_le_bytes());
            cg.extend_from_slice(&0u32.to_le_bytes());
            let at = o.block(b"CG", &[0, first, acq, si, 0, 0], &cg);
            cgs[k] = at;
            cycles_at[k] = at + 24 + 48 + 8;
        }
        // chain the groups
        o.patch(cgs[0] + 24, cgs[1]);
        o.patch(cgs[1] + 24, cgs[2]);
        let dg_at = o.at();
        o.block(b"DG", &[0, cgs[0], 0, 0], &[1, 0, 0, 0, 0, 0, 0, 0]);
        o.patch(hd_at + 24, dg_at);
        let dt_at = o.at();
        o.patch(dg_at + 24 + 16, dt_at);
        // DT header; its length is completed by finish()
        o.buf.extend_from_slice(b"##DT\0\0\0\0");
        o.buf.extend_from_slice(&24u64.to_le_bytes());
        o.buf.extend_from_slice(&0u64.to_le_bytes());
        out.write_all(&o.buf)?;
        Ok(Writer {
            out,
            channels,
            start: None,
            hd_time_at,
            cycles_at,
            dt_at,
            counts: [0; 3],
            data_len: 0,
            buf: Vec::with_capacity(1 << 16),
            finished: false,
        })
    }

    /// Append the frame `f` seen on `iface` at `t` (since the UNIX epoch).
    pub fn write(&mut self, t: Duration, iface: IfName, f: &Frame) -> Result<(), LogError> {
        if t.as_nanos() > u64::MAX as u128 {
            return Err(LogError::Unsupported {
                format: FMT,
                what: format!(
                    "a frame at {} s since 1970, after 2554 (nanoseconds in 64 bits)",
                    t.as_secs()
                ),
            });
        }
        let start = *self.start.get_or_insert(t);
        let rel = t.checked_sub(start).ok_or_else(|| LogError::Unsupported {
            format: FMT,
            what: format!("a frame at {t:?}, before the log's start at {start:?}"),
        })?;
        let ch = self.channels.channel(iface);
        let ch = u8::try_from(ch).map_err(|_| LogError::Unsupported {
            format: FMT,
            what: format!("bus channel {ch} (at most 255 in this writer)"),
        })?;
        let k = if f.is_rtr() {
            1
        } else if f.is_error() {
            2
        } else {
            0
        };
        let mut r = [0u8; 1 + DATA_REC];
        r[0] = k as u8 + 1;
        r[1..9].copy_from_slice(&rel.as_secs_f64().to_le_bytes());
        r[9] = ch;
        let idv = f.id()
            | if f.is_extended() && !f.is_error() {
                0x8000_0000
            } else {
                0
            };
        r[10..14].copy_from_slice(&idv.to_le_bytes());
        r[14] = if f.is_fd() {
            crate::frame::len_to_dlc(f.len())
        } else {
            f.dlc()
        };
        r[15] = f.len() as u8;
        r[16] = if f.is_fd() {
            0x2 | if f.brs() { 0x4 } else { 0 } | if f.esi() { 0x8 } else { 0 }
        } else {
            0
        };
        r[17..17 + f.len()].copy_from_slice(f.data());
        let n = 1 + if k == 1 { RTR_REC } else { DATA_REC };
        self.buf.extend_from_slice(&r[..n]);
        self.counts[k] += 1;
        self.data_len += n as u64;
        if self.buf.len() >= 1 << 16 {
            self.out.write_all(&self.buf)?;
            self.buf.clear();
        }
        Ok(())
    }

    /// Write the buffered records and fill in counts and lengths: the file is complete (and
    /// marked finalized); writing may go on.
    pub fn sync(&mut self) -> Result<(), LogError> {
        if self.finished {
            return Ok(());
        }
        self.out.write_all(&self.buf)?;
        self.buf.clear();
        self.patch()
    }

    /// Complete the blocks (sizes, links) and flush; later calls do nothing.
    pub fn finish(&mut self) -> Result<(), LogError> {
        if self.finished {
            return Ok(());
        }
        self.out.write_all(&self.buf)?;
        self.buf.clear();
        let pad = (8 - (self.data_len % 8) as usize) % 8;
        self.out.write_all(&[0u8; 8][..pad])?;
        self.patch()?;
        self.finished = true;
        Ok(())
    }

    fn patch(&mut self) -> Result<(), LogError> {
        let mut put = |at: u64, b: &[u8]| -> std::io::Result<()> {
            self.out.seek(SeekFrom::Start(at))?;
            self.out.write_all(b)
        };
        put(self.dt_at + 8, &(24 + self.data_len).to_le_bytes())?;
        for k in 0..3 {
            put(self.cycles_at[k], &self.counts[k].to_le_bytes())?;
        }
        let start = self.start.unwrap_or_default();
        put(self.hd_time_at, &(start.as_nanos() as u64).to_le_bytes())?;
        // time flags: offsets valid (UTC, no zone offset)
        put(self.hd_time_at + 12, &[2])?;
        put(0, b"MDF     ")?;
        put(60, &[0, 0])?;
        self.out.seek(SeekFrom::End(0))?;
        self.out.flush()?;
        Ok(())
    }

    /// The underlying writer.
    pub fn into_inner(self) -> W {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture;
    use std::io::Cursor;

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
        let fr = fixture::mixed();
        let bytes = write(&fr);
        let back: Vec<Record> = Reader::new(&bytes, ChannelMap::default())
            .unwrap()
            .map(|r| r.unwrap())
            .collect();
        fixture::assert_read_back(fixture::MF4, &back, &fr);
    }

    #[test]
    fn truncations_and_damage_are_errors_naming_bytes() {
        let bytes = write(&fixture::mixed());
        for cut in (0..bytes.len()).step_by(3) {
            match Reader::new(&bytes[..cut], ChannelMap::default()) {
                Err(e) => assert!(e.to_string().contains("byte"), "{e}"),
                Ok(r) => {
                    for x in r {
                        if let Err(e) = x {
                            assert!(e.to_string().contains("byte"), "{e}");
                        }
                    }
                }
            }
        }
        let mut b = bytes.clone();
        b[0..8].copy_from_slice(b"UnFinMF ");
        assert!(Reader::new(&b, ChannelMap::default())
            .unwrap_err()
            .to_string()
            .contains("not finalized"));
    }

    #[test]
    fn complete_after_every_sync() {
        let fr = fixture::mixed();
        let mut w = Writer::new(Cursor::new(Vec::new()), ChannelMap::default()).unwrap();
        for (k, (t, i, f)) in fr.iter().enumerate() {
            w.write(*t, *i, f).unwrap();
            w.sync().unwrap();
            let bytes = w.out.get_ref().clone();
            let n = Reader::new(&bytes, ChannelMap::default())
                .unwrap()
                .collect::<Result<Vec<_>, _>>()
                .unwrap()
                .len();
            assert_eq!(n, k + 1);
        }
        w.finish().unwrap();
        let bytes = w.into_inner().into_inner();
        assert_eq!(
            Reader::new(&bytes, ChannelMap::default()).unwrap().count(),
            fr.len()
        );
    }

    #[test]
    fn transposed_deflate_is_undone() {
        // a DZ block with 3 columns over 7 bytes: rows 0..2 transposed, the last byte as is
        let plain: Vec<u8> = (1..=7).collect();
        let rows = 2;
        let mut tr = vec![0u8; 7];
        for c in 0..3 {
            for r in 0..rows {
                tr[c * rows + r] = plain[r * 3 + c];
            }
        }
        tr[6] = 7;
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(&tr).unwrap();
        let zd = z.finish().unwrap();
        let mut o = Out { buf: vec![0; 8] };
        let mut d = Vec::new();
        d.extend_from_slice(b"DT");
        d.push(1);
        d.push(0);
        d.extend_from_slice(&3u32.to_le_bytes());
        d.extend_from_slice(&7u64.to_le_bytes());
        d.extend_from_slice(&(zd.len() as u64).to_le_bytes());
        d.extend_from_slice(&zd);
        let at = o.block(b"DZ", &[], &d);
        assert_eq!(&*data_of(&o.buf, at, 0).unwrap(), &plain[..]);
    }

    #[test]
    fn deflate_data_that_does_not_decompress_carries_the_decompressors_error() {
        let mut o = Out { buf: vec![0; 8] };
        let mut d = Vec::new();
        d.extend_from_slice(b"DT");
        d.push(0);
        d.push(0);
        d.extend_from_slice(&0u32.to_le_bytes());
        d.extend_from_slice(&7u64.to_le_bytes());
        d.extend_from_slice(&8u64.to_le_bytes());
        d.extend_from_slice(&[1, 2, 3, 4, 5, 6, 7, 8]);
        let at = o.block(b"DZ", &[], &d);
        let e = data_of(&o.buf, at, 0).unwrap_err();
        let LogError::At {
            format: Format::Mf4,
            offset,
            reason: r @ Malformed::Mf4Deflate { .. },
        } = &e
        else {
            panic!("{e:?}")
        };
        assert_eq!(*offset, at + 48);
        let inflate = std::error::Error::source(r)
            .and_then(|s| s.downcast_ref::<std::io::Error>())
            .expect("the decompressor's error is the source");
        assert_eq!(
            e.to_string(),
            format!(
                "MF4 file, byte {}: deflate data does not decompress: {inflate}",
                at + 48
            )
        );
    }
}
