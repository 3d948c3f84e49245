//! `dogsync decode LOG [--dbc FILE…] --csv|--json`: every frame of a candump log decoded by the
//! DBC, one row per signal: `t,interface,message,signal,value` ("not available" left empty / null).
//! Filters by message, signal, interface and time window. Streams: constant memory on any log size.

use anyhow::{bail, Context};
use dogsync_can::candump::{ReadOptions, Record};
use dogsync_can::codec::{Codec, RxFault};
use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("format").required(true).args(["csv", "json"])))]
pub struct Args {
    /// Log: candump (`candump -l`/`-L` or the screen form; `-` reads stdin), Vector ASC/BLF or
    /// ASAM MF4 (found from the content).
    pub log: PathBuf,
    /// Channel number of a Vector/ASAM log and its interface, e.g. `--channel 1=can0` (repeat or
    /// comma-separate; unmapped channel N is can{N-1}).
    #[arg(long = "channel")]
    pub channels: Vec<String>,
    /// DBC file(s); default: the contract's dbc/vehicle.dbc and dbc/gearbox.dbc (compiled in).
    #[arg(long, num_args = 1..)]
    pub dbc: Vec<PathBuf>,
    /// CSV with header `t,interface,message,signal,value`.
    #[arg(long)]
    pub csv: bool,
    /// One JSON object per row (keys t, interface, message, signal, value).
    #[arg(long)]
    pub json: bool,
    /// Only these messages (repeat or comma-separate).
    #[arg(long = "message", value_delimiter = ',')]
    pub messages: Vec<String>,
    /// Only these signals (repeat or comma-separate).
    #[arg(long = "signal", value_delimiter = ',')]
    pub signals: Vec<String>,
    /// Only frames recorded on this interface.
    #[arg(long)]
    pub interface: Option<String>,
    /// Start of the time window, seconds after the first frame (or absolute with --absolute).
    #[arg(long)]
    pub from: Option<f64>,
    /// End of the time window (inclusive), same reference as --from.
    #[arg(long)]
    pub to: Option<f64>,
    /// --from/--to are absolute timestamps as in the log (seconds since the epoch).
    #[arg(long)]
    pub absolute: bool,
    /// Stop at the first malformed line (default: skip it, count it, report it).
    #[arg(long)]
    pub strict: bool,
    /// Drop frames with a wrong checksum, a repeated counter or a counter outside the replay window,
    /// as a receiver does (default:
    /// decode them and only count them).
    #[arg(long)]
    pub check: bool,
    /// Only accept MESSAGE from source address SA (hex or decimal), e.g. `--pin EEC1=0x00`.
    #[arg(long = "pin")]
    pub pins: Vec<String>,
    /// J1939 semantics for every DBC (PGN matching of 29-bit ids, all-ones raw value = not
    /// available), also for files that do not say `BA_ "ProtocolType" "J1939";`.
    #[arg(long)]
    pub j1939: bool,
    /// Longest accepted line in bytes.
    #[arg(long, default_value_t = 512)]
    pub max_line: usize,
    /// Write here instead of stdout.
    #[arg(long, short)]
    pub out: Option<PathBuf>,
}

/// Parse `0x03`, `3`.
fn parse_u8(s: &str) -> Option<u8> {
    match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u8::from_str_radix(h, 16).ok(),
        None => s.parse().ok(),
    }
}

/// Load the codec for `--dbc` (or the contract) and apply `--pin`.
pub fn load_codec(dbc: &[PathBuf], pins: &[String]) -> anyhow::Result<Codec> {
    load_codec_as(dbc, pins, false)
}

/// [`load_codec`]; `j1939` applies J1939 semantics to DBC files that do not declare them.
pub fn load_codec_as(dbc: &[PathBuf], pins: &[String], j1939: bool) -> anyhow::Result<Codec> {
    let mut codec = if dbc.is_empty() {
        Codec::contract()
    } else {
        Codec::from_files_as(dbc, j1939)?
    };
    for p in pins {
        let (m, sa) = p
            .split_once('=')
            .with_context(|| format!("--pin {p}: expected MESSAGE=SA"))?;
        let sa =
            parse_u8(sa).with_context(|| format!("--pin {p}: {sa} is not an address 0..255"))?;
        codec.pin_source(m, sa)?;
    }
    Ok(codec)
}

fn fmt_t(out: &mut Vec<u8>, t: Option<Duration>) {
    if let Some(t) = t {
        let _ = write!(out, "{}.{:06}", t.as_secs(), t.subsec_micros());
    }
}

fn json_str(out: &mut Vec<u8>, s: &str) {
    // Interface, message and signal names: escape just in case.
    let _ = write!(out, "{}", serde_json::Value::String(s.to_string()));
}

#[derive(Default, Debug)]
struct Summary {
    lines: u64,
    frames: u64,
    decoded_frames: u64,
    rows: u64,
    unknown: u64,
    not_data: u64,
    wrong_length: u64,
    /// Multiplexor values that select no signal (not decodable, as in cantools).
    unknown_mux: u64,
    bad_checksum: u64,
    repeated_counter: u64,
    counter_window: u64,
    dropped: u64,
    outside_window: u64,
    malformed_lines: u64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut codec = load_codec_as(&args.dbc, &args.pins, args.j1939)?;
    // Validate filters against the DBC: a typo must not silently produce an empty output.
    for m in &args.messages {
        codec.message_id(m)?;
    }
    for s in &args.signals {
        if !codec.messages().iter().any(|m| m.signal_index(s).is_some()) {
            bail!("--signal {s}: no message in the DBC has a signal named {s}");
        }
    }
    let msg_ok: Vec<bool> = codec
        .messages()
        .iter()
        .map(|m| args.messages.is_empty() || args.messages.contains(&m.name))
        .collect();
    let sig_ok: Vec<Vec<bool>> = codec
        .messages()
        .iter()
        .map(|m| {
            m.signals
                .iter()
                .map(|s| args.signals.is_empty() || args.signals.contains(&s.name))
                .collect()
        })
        .collect();
    let opts = ReadOptions {
        strict: args.strict,
        max_line: args.max_line,
    };
    let mut reader = if args.log.as_os_str() == "-" {
        let input = Box::new(std::io::BufReader::with_capacity(1 << 16, std::io::stdin()));
        dogsync_can::logfmt::Log::candump(input, opts, "standard input")
    } else {
        super::logs::open(&args.log, opts.strict, opts.max_line, &args.channels)?
    };
    let sink: Box<dyn Write> = match &args.out {
        Some(p) => {
            Box::new(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?)
        }
        None => Box::new(std::io::stdout().lock()),
    };
    let mut sink = std::io::BufWriter::with_capacity(1 << 16, sink);
    if args.csv {
        sink.write_all(b"t,interface,message,signal,value\n")?;
    }
    let mut s = Summary::default();
    let mut t0: Option<Duration> = None;
    let window = (args.from, args.to);
    let mut row: Vec<u8> = Vec::with_capacity(256);
    for rec in reader.by_ref() {
        let rec: Record = rec.with_context(|| format!("reading {}", args.log.display()))?;
        s.frames += 1;
        if let Some(t) = rec.t {
            t0.get_or_insert(t);
        }
        if let Some(want) = &args.interface {
            if rec.iface.as_str() != want {
                continue;
            }
        }
        if window.0.is_some() || window.1.is_some() {
            let Some(t) = rec.t else {
                s.outside_window += 1;
                continue;
            };
            let x = if args.absolute {
                t.as_secs_f64()
            } else {
                (t - t0.unwrap_or(t)).as_secs_f64()
            };
            if window.0.is_some_and(|a| x < a) || window.1.is_some_and(|b| x > b) {
                s.outside_window += 1;
                continue;
            }
        }
        if let Err(e) = codec.receive(&rec.frame).map(|_| ()) {
            // (its counter, whether it failed a protection check: dropped only with --check)
            let (n, protection) = match e.rx_fault() {
                Some(RxFault::UnknownFrame) => (&mut s.unknown, false),
                Some(RxFault::NotData) => (&mut s.not_data, false),
                Some(RxFault::WrongLength) => (&mut s.wrong_length, false),
                Some(RxFault::UnknownMux) => (&mut s.unknown_mux, false),
                Some(RxFault::BadChecksum) => (&mut s.bad_checksum, true),
                Some(RxFault::RepeatedCounter) => (&mut s.repeated_counter, true),
                Some(RxFault::CounterOutOfWindow) => (&mut s.counter_window, true),
                None => return Err(e.into()),
            };
            *n += 1;
            if !protection || args.check {
                s.dropped += u64::from(protection);
                continue;
            }
        }
        let d = codec.decode(&rec.frame)?;
        let mi = d.id.0 as usize;
        if !msg_ok[mi] {
            continue;
        }
        s.decoded_frames += 1;
        for (i, sig) in d.message.signals.iter().enumerate() {
            if !sig_ok[mi][i] || !d.present(i) {
                continue;
            }
            let v = d.value(i);
            row.clear();
            if args.csv {
                fmt_t(&mut row, rec.t);
                let _ = write!(row, ",{},{},{},", rec.iface, d.message.name, sig.name);
                if let Some(v) = v {
                    let _ = write!(row, "{v}");
                }
                row.push(b'\n');
            } else {
                row.extend_from_slice(b"{\"t\":");
                if rec.t.is_some() {
                    fmt_t(&mut row, rec.t);
                } else {
                    row.extend_from_slice(b"null");
                }
                row.extend_from_slice(b",\"interface\":");
                json_str(&mut row, rec.iface.as_str());
                row.extend_from_slice(b",\"message\":");
                json_str(&mut row, &d.message.name);
                row.extend_from_slice(b",\"signal\":");
                json_str(&mut row, &sig.name);
                row.extend_from_slice(b",\"value\":");
                match v {
                    Some(v) if v.is_finite() => {
                        let _ = write!(row, "{v}");
                    }
                    _ => row.extend_from_slice(b"null"),
                }
                row.extend_from_slice(b"}\n");
            }
            sink.write_all(&row)?;
            s.rows += 1;
        }
    }
    sink.flush()?;
    let st = reader.stats();
    s.lines = st.lines;
    s.malformed_lines = st.skipped;
    tracing::info!(
        lines = s.lines,
        frames = s.frames,
        decoded_frames = s.decoded_frames,
        rows = s.rows,
        unknown = s.unknown,
        not_data = s.not_data,
        wrong_length = s.wrong_length,
        unknown_mux = s.unknown_mux,
        bad_checksum = s.bad_checksum,
        repeated_counter = s.repeated_counter,
        counter_window = s.counter_window,
        dropped = s.dropped,
        malformed_lines = s.malformed_lines,
        "Decoded the log."
    );
    Ok(())
}
