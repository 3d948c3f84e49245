//! Fuzz entry points: one function per target, shared by the cargo-fuzz harness in `fuzz/` (nightly,
//! libFuzzer; `fuzz/fuzz_targets/<name>.rs` calls `dogsync_fuzz_targets::<name>`) and the stable-Rust
//! tier in the root package's `tests/fuzz_stable.rs` and `tests/fuzz_regressions.rs` (committed corpus,
//! seeded mutations, found inputs). Not part of the product library: the root package takes it as a
//! dev-dependency only.
//!
//! Each function takes arbitrary bytes and must return without panicking. Beyond "no panic" each
//! checks properties of what it parsed (round trips, ranges), and panics with a message if one fails:
//! a panic here is a found bug, never product behaviour.

use dogsync_can::candump::Record;
use dogsync_can::candump::{self, ReadOptions, Reader};
use dogsync_can::codec::Codec;
use dogsync_can::frame::Frame;
use dogsync_can::j1939::{AddressClaimer, Id, Name};
use dogsync_can::logfmt::{asc, blf, mf4, ChannelMap, LogError};
use std::cell::RefCell;
use std::time::Duration;

/// A fuzz target: its name and its entry.
pub type Target = (&'static str, fn(&[u8]));

/// Every target by name, as `(name, entry)`; the names are the `fuzz/fuzz_targets/*.rs` file stems
/// and the `fuzz/corpus/*` directory names.
pub const TARGETS: &[Target] = &[
    ("candump_line", candump_line),
    ("dbc_parse", dbc_parse),
    ("frame_decode", frame_decode),
    ("j1939_id", j1939_id),
    ("params_toml", params_toml),
    ("daemon_config", daemon_config),
    ("log_asc", log_asc),
    ("log_blf", log_blf),
    ("log_mf4", log_mf4),
];

/// Lossy text the way the DBC loader reads files (UTF-8, else byte-per-char Latin-1).
fn text(data: &[u8]) -> String {
    match std::str::from_utf8(data) {
        Ok(s) => s.to_string(),
        Err(_) => data.iter().map(|&b| b as char).collect(),
    }
}

/// candump lines (both forms, several lines, bytes that are not UTF-8) through the streaming reader,
/// with a short line cap. Every parsed record must survive `format_line` → `parse_line` unchanged
/// (frame, interface; timestamp to the microsecond), and the reader's counters must add up.
pub fn candump_line(data: &[u8]) {
    let opts = ReadOptions {
        strict: false,
        max_line: 200,
    };
    let mut reader = Reader::new(std::io::Cursor::new(data), opts);
    let mut records = 0u64;
    let mut out = Vec::with_capacity(256);
    for r in reader.by_ref() {
        let rec = match r {
            Ok(rec) => rec,
            Err(e) => panic!("lenient reader returned an error: {e}"),
        };
        records += 1;
        let t = rec.t.unwrap_or(Duration::ZERO);
        out.clear();
        candump::format_line(t, rec.iface.as_str(), &rec.frame, &mut out);
        let line = std::str::from_utf8(&out).expect("format_line writes ASCII");
        let back = match candump::parse_line(line) {
            Ok(Some(b)) => b,
            other => panic!("formatted line {line:?} of {rec:?} does not parse back: {other:?}"),
        };
        assert_eq!(back.frame, rec.frame, "frame changed through {line:?}");
        assert_eq!(back.iface, rec.iface, "interface changed through {line:?}");
        let micros = Duration::new(t.as_secs(), t.subsec_micros() * 1000);
        assert_eq!(back.t, Some(micros), "timestamp changed through {line:?}");
    }
    let s = reader.stats();
    assert_eq!(s.records, records, "record count");
    assert!(s.records + s.skipped <= s.lines, "counters: {s:?}");
    // Strict mode stops at the first problem and never yields after an error.
    let strict = ReadOptions {
        strict: true,
        max_line: 200,
    };
    let mut seen_err = false;
    for r in Reader::new(std::io::Cursor::new(data), strict) {
        assert!(!seen_err, "strict reader continued after an error");
        seen_err = r.is_err();
    }
}

/// DBC text through the project's loader (can-dbc, then our layout and codec). For every message of
/// a DBC that loads: encoding with defaults gives a frame of the DBC length (a size that is no CAN
/// FD length in the next FD length) and id that decodes, and a frame carrying the fuzz bytes
/// decodes without panicking.
pub fn dbc_parse(data: &[u8]) {
    let t = text(data);
    let Ok(msgs) = dogsync_can::dbc::parse_str(&t, "fuzz") else {
        return;
    };
    let Ok(mut codec) = Codec::new(msgs) else {
        return;
    };
    let names: Vec<(String, u32, bool, u8)> = codec
        .messages()
        .iter()
        .map(|m| (m.name.clone(), m.id, m.extended, m.size))
        .collect();
    for (name, id, ext, size) in names {
        if let Ok(f) = codec.encode_opt(&name, &[]) {
            assert_eq!(
                f.len(),
                dogsync_can::dbc::frame_len(size),
                "{name}: encoded length"
            );
            assert_eq!(f.id(), id, "{name}: encoded id");
            let d = codec
                .decode(&f)
                .unwrap_or_else(|e| panic!("{name}: own frame does not decode: {e}"));
            for (_, v) in d.iter() {
                let _ = v;
            }
        }
        let mut payload = [0u8; 64];
        let n = dogsync_can::dbc::frame_len(size);
        for (i, b) in payload.iter_mut().take(n).enumerate() {
            *b = data.get(i).copied().unwrap_or(0xFF);
        }
        let f = if n <= 8 {
            Frame::new(id, ext, &payload[..n])
        } else {
            Frame::new_fd(id, ext, &payload[..n], false, false)
        };
        if let Ok(f) = f {
            if let Ok(d) = codec.decode(&f) {
                let _ = d.iter().count();
            }
            let _ = codec.receive(&f);
        }
    }
}

thread_local! {
    static CONTRACT: RefCell<Codec> = RefCell::new(Codec::contract());
}

/// Arbitrary id + flags + DLC + bytes through the contract codec: `decode` (pure) and `receive`
/// (counter/checksum state). Byte 0 selects the frame kind, bytes 1..5 the id word (bit 31 =
/// 29-bit), byte 5 the DLC/length, the rest the payload. Decoded values are finite or "not
/// available"; `receive` never accepts a frame `decode` rejects; every rejection is counted.
pub fn frame_decode(data: &[u8]) {
    if data.len() < 6 {
        return;
    }
    let kind = data[0];
    let w = u32::from_le_bytes([data[1], data[2], data[3], data[4]]);
    let ext = w & 0x8000_0000 != 0;
    let id = if ext { w & 0x1FFF_FFFF } else { w & 0x7FF };
    let len = data[5] as usize;
    let body = &data[6..];
    let mut payload = [0u8; 64];
    let n = len.min(64).min(body.len());
    payload[..n].copy_from_slice(&body[..n]);
    let frame = match kind % 4 {
        0 => Frame::new(id, ext, &payload[..len.min(8)]),
        1 => Frame::new_fd(
            id,
            ext,
            &payload[..len.min(64)],
            kind & 4 != 0,
            kind & 8 != 0,
        ),
        2 => Frame::new_remote(id, ext, data[5]),
        _ => Frame::new_error(id, &payload[..len.min(8)]),
    };
    CONTRACT.with(|c| {
        let mut c = c.borrow_mut();
        let _ = c.decode_bytes(data);
        let Ok(frame) = frame else { return };
        let before = c.unknown_frames();
        let pure_ok = match c.decode(&frame) {
            Ok(d) => {
                for (s, v) in d.iter() {
                    if let Some(v) = v {
                        assert!(v.is_finite() || s.kind != dogsync_can::dbc::Kind::Unsigned);
                    }
                }
                true
            }
            Err(_) => false,
        };
        let stats_before = c
            .lookup(frame.id(), frame.is_extended())
            .map(|m| c.rx_stats(m));
        let got = c.receive(&frame).is_ok();
        assert!(
            !got || pure_ok,
            "receive accepted {frame:?} which decode rejects"
        );
        match (c.lookup(frame.id(), frame.is_extended()), stats_before) {
            (Some(m), Some(b)) if frame.is_data() => {
                let a = c.rx_stats(m);
                let total = |s: dogsync_can::codec::RxStats| s.accepted + s.rejected();
                assert_eq!(
                    total(a),
                    total(b) + 1,
                    "receive of {frame:?} not counted once"
                );
            }
            (None, _) => assert_eq!(c.unknown_frames(), before + 1, "unknown not counted"),
            _ => {}
        }
    });
}

/// J1939 identifier handling: any 32-bit word gives fields in range, and rebuilding the identifier
/// from its fields with `Id::new` gives the same 29 bits. Then the address-claim state machine is fed
/// the remaining bytes as a sequence of received frames at increasing times.
pub fn j1939_id(data: &[u8]) {
    for chunk in data.chunks(4) {
        let mut b = [0u8; 4];
        b[..chunk.len()].copy_from_slice(chunk);
        let raw = u32::from_le_bytes(b);
        let id = Id::from_raw(raw);
        assert_eq!(id.raw(), raw & 0x1FFF_FFFF);
        assert!(id.priority() <= 7);
        assert!(id.pgn() <= 0x3FFFF, "pgn {:X}", id.pgn());
        let da = if id.is_pdu1() { id.da() } else { 0xFF };
        if id.is_pdu1() {
            assert_eq!(id.pgn() & 0xFF, 0, "PDU1 PGN carries the DA");
        } else {
            assert_eq!(id.da(), 0xFF, "PDU2 is broadcast");
        }
        let rebuilt = Id::new(id.priority(), id.pgn(), da, id.sa())
            .unwrap_or_else(|e| panic!("fields of {raw:08X} do not rebuild: {e}"));
        assert_eq!(rebuilt, id, "rebuild of {raw:08X}");
        assert_eq!(id.with_sa(0x42).sa(), 0x42);
        assert_eq!(id.with_sa(0x42).pgn(), id.pgn());
        let _ = Id::new(b[0], raw >> 8, b[1], b[2]);
    }
    if data.len() < 10 {
        return;
    }
    let name = Name(u64::from_le_bytes([
        data[0], data[1], data[2], data[3], data[4], data[5], data[6], data[7],
    ]));
    // Any preferred address: 0xFE/0xFF must be refused with an error naming it, the rest build.
    let preferred = data[8];
    let mut ac = match AddressClaimer::new(name, preferred, (data[9].min(preferred), data[9])) {
        Ok(ac) => {
            assert!(preferred < 0xFE, "claimer built for address {preferred:#x}");
            ac
        }
        Err(e) => {
            assert!(preferred >= 0xFE, "address {preferred:#x} refused: {e}");
            assert!(e.to_string().contains(&format!("0x{preferred:02X}")), "{e}");
            return;
        }
    };
    let mut now = Duration::from_millis(data[8] as u64);
    let _ = ac.start(now);
    for c in data[10..].chunks(13) {
        if c.len() < 5 {
            break;
        }
        let raw = u32::from_le_bytes([c[0], c[1], c[2], c[3]]) & 0x1FFF_FFFF;
        let dt = c[4] as u64 * 3;
        now += Duration::from_millis(dt);
        ac.poll(now);
        if let Ok(f) = Frame::new_extended(raw, &c[5..]) {
            if let Some(reply) = ac.handle(now, &f) {
                assert!(reply.is_extended() && reply.len() == 8, "reply {reply:?}");
                assert_eq!(Id::from_raw(reply.id()).pgn(), 0xEE00, "reply is a claim");
            }
        }
        if let Some(a) = ac.address() {
            assert!(a != 0xFE && a != 0xFF, "claimed address {a}");
        }
    }
}

/// Gearbox parameter TOML through `Params::from_toml_str` (the `config` crate with
/// `deny_unknown_fields`, then validation) and through the `[effects]`-splitting loader. A file that
/// loads has no validation problems and every gear of its table gives finite, positive inertias; a file
/// with effects that loads has valid effects.
pub fn params_toml(data: &[u8]) {
    let t = text(data);
    if let Ok(f) = dogsync::gearbox_file::GearboxFile::from_toml_str(&t, "fuzz") {
        assert!(f.params.problems().is_empty(), "loaded with problems");
        assert!(
            f.effects.validate("effects").is_ok(),
            "loaded with invalid effects"
        );
        assert!(f.curve_params().pneumatics.p_sup_pa.is_finite());
    }
    let Ok(p) = dogsync_physics::params::Params::from_toml_str(&t, "fuzz") else {
        return;
    };
    assert!(p.problems().is_empty(), "loaded with problems");
    for g in 1..=12u8 {
        if let Ok(gear) = p.gear(g) {
            let j1 = p.j1(&gear);
            assert!(j1.is_finite() && j1 > 0.0, "j1 of gear {g} = {j1}");
        }
    }
    let _ = p.hash_hex();
}

/// Gateway / plant daemon configuration through the pure loader `daemon::config::from_sources`
/// (TOML text + environment-override layering → typed config → validation). Input: byte 0 selects
/// the daemon (bit 0: gateway / plant) and how referenced files are checked (bit 1 set: on disk,
/// [`Disk`](dogsync::daemon::config::Disk); clear: an in-memory snapshot of the repository's DBC,
/// parameter and scenario files taken once per process, [`MemoryFiles`](dogsync::daemon::config::MemoryFiles),
/// so an input costs no file I/O). Either way the file is "in" the repository's `config/`, so the
/// repository's relative paths resolve to real files and a config can load. Then TOML text up to
/// the first NUL byte; after it, one override per line `KEY=VALUE` (the `DOGSYNC__` prefix is
/// added when missing, the key upper-cased, as `process_env` does).
///
/// Properties: loading never panics; an error names the file; a configuration that loads satisfies
/// the validated ranges independently restated here, and survives `toml::to_string` → load (no
/// overrides) unchanged.
pub fn daemon_config(data: &[u8]) {
    use dogsync::daemon::config::{
        from_sources, Disk, Files, GatewayConfig, PlantConfig, ENV_PREFIX, ENV_SEPARATOR,
    };
    use std::collections::BTreeMap;
    use std::sync::Arc;
    let Some((&sel, rest)) = data.split_first() else {
        return;
    };
    let (toml_bytes, env_bytes) = match rest.iter().position(|&b| b == 0) {
        Some(i) => (&rest[..i], &rest[i + 1..]),
        None => (rest, &[][..]),
    };
    let toml_text = text(toml_bytes);
    let pre = format!("{ENV_PREFIX}{ENV_SEPARATOR}");
    let mut env = BTreeMap::new();
    for line in text(env_bytes).lines() {
        let Some((k, v)) = line.split_once('=') else {
            continue;
        };
        let mut k = k.trim().to_uppercase();
        if !k.starts_with(&pre) {
            k = format!("{pre}{k}");
        }
        env.insert(k, v.to_string());
    }
    let dir = repository().join("config");
    let files: Arc<dyn Files> = if sel & 2 != 0 {
        Arc::new(Disk)
    } else {
        repository_files(&dir)
    };
    let origin = dir.join(if sel & 1 == 0 {
        "gateway.toml"
    } else {
        "plant.toml"
    });
    let named = |e: &dogsync::daemon::DaemonError| {
        let m = e.to_string();
        assert!(
            m.contains(&origin.display().to_string()),
            "error does not name the file: {m}"
        );
    };
    let unicast = |what: &str, sa: u8| assert!(sa <= 253, "{what} = {sa:#x} loaded");
    if sel & 1 == 0 {
        match from_sources::<GatewayConfig>(&toml_text, &origin, env, files.clone()) {
            Err(e) => named(&e),
            Ok(c) => {
                let t = &c.timing;
                assert!((0.001..=0.1).contains(&t.cycle_s), "cycle_s {}", t.cycle_s);
                assert!(t.stale_input_s >= 2.0 * t.cycle_s && t.stale_input_s <= 0.030);
                assert!((1.0..=8031.875).contains(&c.plausibility.max_shaft_speed_rpm));
                assert!((1.0..=8031.875).contains(&c.plausibility.max_speed_step_rpm));
                assert!(c.record.rotate_bytes >= 4096);
                assert!(
                    dogsync_sync::baselines::ALGORITHMS.contains(&c.controller.algorithm.as_str()),
                    "controller.algorithm {:?} loaded",
                    c.controller.algorithm
                );
                unicast("j1939.address", c.j1939.address);
                for sa in [
                    c.j1939.engine_sa,
                    c.j1939.shift_console_sa,
                    c.j1939.io_unit_sa,
                ]
                .into_iter()
                .flatten()
                {
                    unicast("pinned source address", sa);
                    assert_ne!(sa, c.j1939.address, "pin equal to the own address loaded");
                }
                // The NAME is written as the "0x…" text the loader accepts (TOML integers are i64).
                let mut tree = serde_json::to_value(&c).expect("config serializes");
                tree["j1939"]["name"] = serde_json::Value::String(format!("0x{:X}", c.j1939.name));
                if let Ok(back) = toml::to_string(&tree) {
                    match from_sources::<GatewayConfig>(
                        &back,
                        &origin,
                        BTreeMap::new(),
                        files.clone(),
                    ) {
                        Ok(c2) => assert_eq!(c2, c, "gateway config changed through {back:?}"),
                        Err(e) => panic!("written gateway config {back:?} does not load: {e}"),
                    }
                }
            }
        }
    } else {
        match from_sources::<PlantConfig>(&toml_text, &origin, env, files.clone()) {
            Err(e) => named(&e),
            Ok(c) => {
                let t = &c.timing;
                assert!((0.0005..=0.1).contains(&t.cycle_s), "cycle_s {}", t.cycle_s);
                assert!((0.002..=1.0).contains(&t.command_timeout_s));
                assert!(c.record.rotate_bytes >= 4096);
                for sa in [
                    c.j1939.engine_sa,
                    c.j1939.shift_console_sa,
                    c.j1939.io_unit_sa,
                ] {
                    unicast("plant source address", sa);
                }
                if let Ok(back) = toml::to_string(&c) {
                    match from_sources::<PlantConfig>(
                        &back,
                        &origin,
                        BTreeMap::new(),
                        files.clone(),
                    ) {
                        Ok(c2) => assert_eq!(c2, c, "plant config changed through {back:?}"),
                        Err(e) => panic!("written plant config {back:?} does not load: {e}"),
                    }
                }
            }
        }
    }
}

/// The repository's root directory (this crate is `fuzz/targets/` in it), resolved once.
fn repository() -> &'static std::path::Path {
    use std::sync::OnceLock;
    static ROOT: OnceLock<std::path::PathBuf> = OnceLock::new();
    ROOT.get_or_init(|| {
        let here = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        std::fs::canonicalize(&here).unwrap_or(here)
    })
}

/// The files the repository's two daemon configurations reference, resolved from `config_dir` the
/// way the loader resolves them, snapshotted once per process (the DBC and parameter parsers have
/// their own targets; loading them for every input cost ~1 ms).
fn repository_files(
    config_dir: &std::path::Path,
) -> std::sync::Arc<dyn dogsync::daemon::config::Files> {
    use dogsync::daemon::config::{DaemonConfig, GatewayConfig, MemoryFiles, PlantConfig};
    use std::sync::{Arc, OnceLock};
    static FILES: OnceLock<Arc<MemoryFiles>> = OnceLock::new();
    FILES
        .get_or_init(|| {
            let mut g = GatewayConfig::reference();
            g.resolve_paths(config_dir);
            let mut p = PlantConfig::reference();
            p.resolve_paths(config_dir);
            let mut files = vec![
                g.files.vehicle_dbc,
                g.files.gearbox_dbc,
                g.files.gearbox_params,
                p.files.vehicle_dbc,
                p.files.gearbox_dbc,
                p.files.gearbox_params,
            ];
            files.extend(g.files.lookup_table);
            files.extend(p.files.scenario);
            files.sort();
            files.dedup();
            let root = config_dir.parent().unwrap_or(config_dir).to_path_buf();
            Arc::new(MemoryFiles::snapshot(
                &files,
                &[config_dir.to_path_buf(), root],
            ))
        })
        .clone()
}

// ---- CAN log formats (ASC, BLF, MF4) ----

fn check_err(e: &LogError) {
    let s = e.to_string();
    assert!(
        s.contains("byte") || s.contains("line"),
        "error without a place: {s}"
    );
}

/// One log format as the round-trip targets see it: its reader over arbitrary bytes, its writer
/// into memory, and what of a record survives writing and reading again.
trait LogFormat {
    type Writer: LogSink;
    /// The records the reader takes from `data`; `None` when it refuses the file at once. A reader
    /// error must name a place (byte, line).
    fn read(data: &[u8]) -> Option<Vec<Record>>;
    fn writer() -> Self::Writer;
    /// Read what the writer wrote: every record, no error.
    fn read_back(bytes: &[u8]) -> Vec<Record>;
    /// `b` is what the format keeps of `a`.
    fn assert_kept(a: &Record, b: &Record);
    /// The reader yields records in time order (else in the order written).
    const TIME_ORDER: bool = false;
}

/// A log writer into memory.
trait LogSink {
    fn write(&mut self, rec: &Record) -> Result<(), LogError>;
    fn finish_into(self) -> Vec<u8>;
}

/// What a binary reader takes: `None` when it refuses the file at once (the error must name a
/// place), else its records up to its first error.
fn read_binary<R: Iterator<Item = Result<Record, LogError>>>(
    r: Result<R, LogError>,
) -> Option<Vec<Record>> {
    match r {
        Ok(r) => Some(until_error(r)),
        Err(e) => {
            check_err(&e);
            None
        }
    }
}

/// Every record of a log the writer wrote: no error.
fn every_record(r: impl Iterator<Item = Result<Record, LogError>>) -> Vec<Record> {
    r.map(|x| x.unwrap()).collect()
}

/// Records up to the reader's first error, which must name a place.
fn until_error(r: impl Iterator<Item = Result<Record, LogError>>) -> Vec<Record> {
    let mut recs = Vec::new();
    for x in r {
        match x {
            Ok(rec) => recs.push(rec),
            Err(e) => {
                check_err(&e);
                break;
            }
        }
    }
    recs
}

/// A log format's bytes through its reader; the frames read survive the writer and the reader.
/// (Frames the writer refuses, e.g. before an ASC log's start, are left out.)
fn log_round_trip<F: LogFormat>(data: &[u8]) {
    let Some(recs) = F::read(data) else {
        return;
    };
    let mut w = F::writer();
    let mut kept = Vec::new();
    let mut names = ChannelMap::default();
    for rec in &recs {
        if w.write(rec).is_ok() {
            kept.push(renamed(rec, &mut names));
        }
    }
    let bytes = w.finish_into();
    let back = F::read_back(&bytes);
    assert_eq!(back.len(), kept.len());
    if F::TIME_ORDER {
        kept.sort_by_key(|r| r.t);
    }
    for (a, b) in kept.iter().zip(&back) {
        F::assert_kept(a, b);
    }
}

/// The record as it reads back: the writer numbers its interface as `names` does, the reader
/// names that number as the default map does.
fn renamed(rec: &Record, names: &mut ChannelMap) -> Record {
    let ch = names.channel(rec.iface);
    let iface = ChannelMap::default().iface(ch).unwrap_or(rec.iface);
    Record { iface, ..*rec }
}

struct Asc;
struct Blf;
struct Mf4;

impl LogSink for asc::Writer<Vec<u8>> {
    fn write(&mut self, rec: &Record) -> Result<(), LogError> {
        asc::Writer::write(self, rec.t.unwrap_or_default(), rec.iface, &rec.frame)
    }
    fn finish_into(mut self) -> Vec<u8> {
        self.finish().unwrap();
        self.into_inner()
    }
}

impl LogSink for blf::Writer<std::io::Cursor<Vec<u8>>> {
    fn write(&mut self, rec: &Record) -> Result<(), LogError> {
        blf::Writer::write(self, rec.t.unwrap_or_default(), rec.iface, &rec.frame)
    }
    fn finish_into(mut self) -> Vec<u8> {
        self.finish().unwrap();
        self.into_inner().into_inner()
    }
}

impl LogSink for mf4::Writer<std::io::Cursor<Vec<u8>>> {
    fn write(&mut self, rec: &Record) -> Result<(), LogError> {
        mf4::Writer::write(self, rec.t.unwrap_or_default(), rec.iface, &rec.frame)
    }
    fn finish_into(mut self) -> Vec<u8> {
        self.finish().unwrap();
        self.into_inner().into_inner()
    }
}

/// ASC text: the lenient reader never errs and its counters add up; the strict one stops at its
/// first error (naming the line) and reads no more than the lenient one. Time survives to the
/// microsecond; error frames keep their kind.
impl LogFormat for Asc {
    type Writer = asc::Writer<Vec<u8>>;
    fn read(data: &[u8]) -> Option<Vec<Record>> {
        let mut recs = Vec::new();
        let mut r = asc::Reader::new(data, false, ChannelMap::default());
        for x in &mut r {
            match x {
                Ok(rec) => recs.push(rec),
                Err(e) => panic!("lenient ASC reader returned an error: {e}"),
            }
        }
        let s = r.stats();
        assert!(s.records + s.skipped <= s.lines, "{s:?}");
        let mut strict = asc::Reader::new(data, true, ChannelMap::default());
        let mut n = 0;
        while let Some(x) = strict.next() {
            match x {
                Ok(_) => n += 1,
                Err(e) => {
                    check_err(&e);
                    assert!(
                        strict.next().is_none(),
                        "strict reader went on after an error"
                    );
                    break;
                }
            }
        }
        assert!(n <= recs.len());
        Some(recs)
    }
    fn writer() -> Self::Writer {
        asc::Writer::new(Vec::new(), ChannelMap::default())
    }
    fn read_back(bytes: &[u8]) -> Vec<Record> {
        every_record(asc::Reader::new(bytes, true, ChannelMap::default()))
    }
    fn assert_kept(a: &Record, b: &Record) {
        let t = a.t.unwrap_or_default();
        assert_eq!(
            b.t,
            Some(Duration::new(t.as_secs(), t.subsec_micros() * 1000))
        );
        assert_eq!(a.frame.is_error(), b.frame.is_error());
        if !a.frame.is_error() {
            assert_eq!(a.frame, b.frame);
        }
        assert_eq!(a.iface, b.iface);
    }
}

/// BLF bytes: records survive exactly.
impl LogFormat for Blf {
    type Writer = blf::Writer<std::io::Cursor<Vec<u8>>>;
    fn read(data: &[u8]) -> Option<Vec<Record>> {
        read_binary(blf::Reader::new(data, ChannelMap::default()))
    }
    fn writer() -> Self::Writer {
        blf::Writer::new(std::io::Cursor::new(Vec::new()), ChannelMap::default()).unwrap()
    }
    fn read_back(bytes: &[u8]) -> Vec<Record> {
        every_record(blf::Reader::new(bytes, ChannelMap::default()).unwrap())
    }
    fn assert_kept(a: &Record, b: &Record) {
        assert_eq!((a.t, a.frame, a.iface), (b.t, b.frame, b.iface));
    }
}

/// MF4 bytes: read back in time order, time to 1 µs (the writer's float master).
impl LogFormat for Mf4 {
    type Writer = mf4::Writer<std::io::Cursor<Vec<u8>>>;
    const TIME_ORDER: bool = true;
    fn read(data: &[u8]) -> Option<Vec<Record>> {
        read_binary(mf4::Reader::new(data, ChannelMap::default()))
    }
    fn writer() -> Self::Writer {
        mf4::Writer::new(std::io::Cursor::new(Vec::new()), ChannelMap::default()).unwrap()
    }
    fn read_back(bytes: &[u8]) -> Vec<Record> {
        every_record(mf4::Reader::new(bytes, ChannelMap::default()).unwrap())
    }
    fn assert_kept(a: &Record, b: &Record) {
        let (ta, tb) = (
            a.t.unwrap().as_nanos() as i128,
            b.t.unwrap().as_nanos() as i128,
        );
        assert!((ta - tb).abs() <= 1000, "time {ta} -> {tb}");
        assert_eq!((a.frame, a.iface), (b.frame, b.iface));
    }
}

/// ASC text through the lenient and the strict reader; every frame read survives the writer and
/// the reader again (frame, interface, time to the microsecond).
pub fn log_asc(data: &[u8]) {
    log_round_trip::<Asc>(data)
}

/// BLF bytes through the reader; frames read survive the writer and the reader exactly.
pub fn log_blf(data: &[u8]) {
    log_round_trip::<Blf>(data)
}

/// MF4 bytes through the reader; frames read survive the writer and the reader (time to 1 µs:
/// the writer's float master).
pub fn log_mf4(data: &[u8]) {
    log_round_trip::<Mf4>(data)
}
