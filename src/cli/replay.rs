//! `dogsync replay LOG --to IFACE [--speed X] [--loop] [--map rec_iface=live_iface]`: re-inject a
//! candump log onto SocketCAN (or `mem` / `file:PATH` targets) with the recorded timing scaled by
//! X, drift-free (every frame due at an offset from one start instant). Prints lateness figures.
//!
//! `dogsync replay LOG --offline --json`: re-run the pressure observer and synchronizer on the
//! recorded inputs as fast as possible and compare with what was recorded.

use anyhow::{bail, Context};
use dogsync::replay::play::{play_pass, PlayStats, Routing, TokioClock};
use dogsync::replay::ReplayError;
use dogsync_can::bus::{AnyBus, CandumpBus, SocketCanBus, VirtualBus};
use dogsync_can::candump::ReadOptions;
use dogsync_can::schedule::Schedule;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Log to replay: candump (`candump -l`/`-L`, or the screen form with timestamps), Vector
    /// ASC/BLF or ASAM MF4 (found from the content).
    pub log: PathBuf,
    /// Channel number of a Vector/ASAM log and its interface, e.g. `--channel 1=can0` (repeat or
    /// comma-separate; unmapped channel N is can{N-1}).
    #[arg(long = "channel")]
    pub channels: Vec<String>,
    /// Target bus for frames (SocketCAN interface such as `vcan0`; `file:PATH` writes a candump
    /// log with the replay's wall-clock times; `mem` discards, for timing runs).
    #[arg(long, required_unless_present = "offline")]
    pub to: Option<String>,
    /// Playback speed factor: 2 plays twice as fast as recorded.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Repeat the log: forever, or N passes (`--loop 3`).
    #[arg(long = "loop", num_args = 0..=1, default_missing_value = "0", value_name = "N")]
    pub repeat: Option<u64>,
    /// Send frames recorded on REC to LIVE instead of --to (repeat or comma-separate).
    #[arg(long = "map", value_delimiter = ',', value_name = "REC=LIVE")]
    pub maps: Vec<String>,
    /// Offline: re-run observer and synchronizer on the recorded inputs, compare with the log.
    #[arg(long, conflicts_with_all = ["to", "repeat", "maps"])]
    pub offline: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Stop at the first malformed line (default: skip it, count it, report it).
    #[arg(long)]
    pub strict: bool,
    /// Longest accepted line in bytes.
    #[arg(long, default_value_t = 512)]
    pub max_line: usize,
    /// Offline: DBC file(s); default: the contract's (compiled in).
    #[arg(long, num_args = 1..)]
    pub dbc: Vec<PathBuf>,
    /// Offline: gearbox parameters (default: the thesis values).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Offline: synchronizer (thesis | window | gradient | leadtime).
    #[arg(long, default_value = "thesis")]
    pub algorithm: String,
    /// Offline: rig the look-up curves are for.
    #[arg(long, value_enum, default_value_t = dogsync_physics::params::Rig::Vehicle)]
    pub rig: dogsync_physics::params::Rig,
    /// Offline: look-up table file; default `<lut-dir>/gearbox-<hash>.json`, generated if absent.
    #[arg(long)]
    pub lut: Option<PathBuf>,
    #[arg(long, default_value = "config/lut")]
    pub lut_dir: PathBuf,
}

fn open_target(name: &str) -> anyhow::Result<AnyBus> {
    if name == "mem" {
        return Ok(AnyBus::Memory(VirtualBus::new("mem", 1).endpoint()));
    }
    if let Some(p) = name.strip_prefix("file:") {
        return Ok(AnyBus::Candump(
            CandumpBus::record(std::path::Path::new(p), "replay0", None)
                .with_context(|| format!("--to {name}"))?,
        ));
    }
    Ok(AnyBus::SocketCan(SocketCanBus::open(name).with_context(
        || format!("opening CAN interface {name}"),
    )?))
}

/// Play the log onto the bus (`--offline` is [`super::replay_offline::run`], chosen by the caller).
pub fn run(args: Args) -> anyhow::Result<()> {
    let to = args.to.clone().unwrap_or_default();
    let routing = Routing::new(&to, &args.maps)?;
    let Some(mut schedule) = Schedule::new(args.speed) else {
        bail!("--speed {}: must be a positive number", args.speed);
    };
    let opts = ReadOptions {
        strict: args.strict,
        max_line: args.max_line,
    };
    // Fail early on a missing log, before opening sockets.
    super::logs::open(&args.log, opts.strict, opts.max_line, &args.channels)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let stop = Arc::new(AtomicBool::new(false));
    let (stats, skipped) = rt.block_on(async {
        let mut targets = routing
            .targets
            .iter()
            .map(|t| open_target(t))
            .collect::<anyhow::Result<Vec<_>>>()?;
        {
            let stop = stop.clone();
            tokio::spawn(async move {
                if tokio::signal::ctrl_c().await.is_ok() {
                    stop.store(true, Ordering::Relaxed);
                }
            });
        }
        tracing::info!(log = %args.log.display(), targets = ?routing.targets, speed = args.speed, "Replaying the log.");
        let mut clock = TokioClock::start();
        let mut stats = PlayStats::default();
        let mut skipped = 0u64;
        let passes = args.repeat.map_or(1, |n| if n == 0 { u64::MAX } else { n });
        for pass in 0..passes {
            let mut reader = super::logs::open(&args.log, opts.strict, opts.max_line, &args.channels)?;
            let recs = reader.by_ref().map(|r| r.map_err(ReplayError::from));
            let is_stopped = || stop.load(Ordering::Relaxed);
            play_pass(
                recs,
                &mut targets,
                &routing,
                &mut schedule,
                &mut clock,
                &mut stats,
                &is_stopped,
            )
            .await?;
            skipped += reader.stats().skipped;
            if pass == 0 && reader.stats().records == 0 {
                bail!("{} holds no frames", args.log.display());
            }
            if is_stopped() {
                break;
            }
            schedule.next_pass();
        }
        drop(targets); // flushes file targets
        anyhow::Ok((stats, skipped))
    })?;
    let took = stats.finished.as_secs_f64();
    let expected = stats.last_due.as_secs_f64();
    let l = &stats.lateness;
    let sent: serde_json::Map<String, serde_json::Value> = routing
        .targets
        .iter()
        .zip(&stats.sent)
        .map(|(t, n)| (t.clone(), (*n).into()))
        .collect();
    let summary = serde_json::json!({
        "frames": stats.frames(),
        "sent": sent,
        "passes": stats.passes,
        "speed": args.speed,
        "log_span_s": stats.log_span_s,
        "expected_s": expected,
        "took_s": took,
        "end_error_ms": (took - expected) * 1e3,
        "lateness_us": {
            "mean": l.mean_us(),
            "p50": l.quantile_us(0.5),
            "p99": l.quantile_us(0.99),
            "max": l.max_us(),
        },
        "untimed_frames": stats.untimed,
        "malformed_lines": skipped,
    });
    if args.json {
        println!("{summary}");
    } else {
        println!(
            "replay: {} frames in {} pass(es), log span {:.3} s at speed {} -> due {:.3} s, took {:.3} s (end error {:+.3} ms); lateness mean {:.0} us, p99 {:.0} us, max {:.0} us; {} malformed lines skipped",
            stats.frames(),
            stats.passes,
            stats.log_span_s,
            args.speed,
            expected,
            took,
            (took - expected) * 1e3,
            l.mean_us(),
            l.quantile_us(0.99),
            l.max_us(),
            skipped
        );
    }
    Ok(())
}
