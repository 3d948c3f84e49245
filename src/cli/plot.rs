//! `dogsync plot LOG --signals A,B,… --out FILE.svg [--dbc FILE…]`: signals of a CAN log (candump,
//! Vector ASC/BLF, ASAM MF4) over time, one panel per signal (like `cantools plot`). Names are `Message.Signal` or a bare
//! `Signal`; an unknown or ambiguous name is refused with the close matches.

use anyhow::{bail, Context};
use dogsync::replay::series;
use dogsync::replay::ReplayError;
use dogsync_base::svg::{Figure, Panel};
use dogsync_can::candump::ReadOptions;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Log: candump (`candump -l`/`-L`, or the screen form with timestamps), Vector ASC/BLF or
    /// ASAM MF4 (found from the content).
    pub log: PathBuf,
    /// Signals to plot, `Message.Signal` or `Signal` (comma-separated or repeated).
    #[arg(long, value_delimiter = ',', required = true)]
    pub signals: Vec<String>,
    /// SVG file to write.
    #[arg(long, short)]
    pub out: PathBuf,
    /// DBC file(s); default: the contract's dbc/vehicle.dbc and dbc/gearbox.dbc (compiled in).
    #[arg(long, num_args = 1..)]
    pub dbc: Vec<PathBuf>,
    /// Stop at the first malformed line (default: skip it, count it, report it).
    #[arg(long)]
    pub strict: bool,
    /// Channel number of a Vector/ASAM log and its interface, e.g. `--channel 1=can0`.
    #[arg(long = "channel")]
    pub channels: Vec<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let codec = crate::cli::decode::load_codec(&args.dbc, &[])?;
    let wanted = series::resolve(&codec, &args.signals)?;
    let opts = ReadOptions {
        strict: args.strict,
        ..Default::default()
    };
    let mut reader = super::logs::open(&args.log, opts.strict, opts.max_line, &args.channels)?;
    let recs = reader.by_ref().map(|r| r.map_err(ReplayError::from));
    let (data, na) = series::collect(&codec, &wanted, recs)?;
    let stats = reader.stats();
    if data.iter().all(|s| s.is_empty()) {
        bail!(
            "none of the signals has a value in {} ({} frames read)",
            args.log.display(),
            stats.records
        );
    }
    let mut fig = Figure::new(&format!("{}", args.log.display()));
    for (((r, name), pts), na) in wanted.iter().zip(data).zip(&na) {
        let s = codec.message(r.msg).signals[r.sig as usize].clone();
        let unit = if s.unit.is_empty() {
            "-".to_string()
        } else {
            s.unit.clone()
        };
        let title = if *na > 0 {
            format!("{name} ({} values, {na} not available)", pts.len())
        } else {
            format!("{name} ({} values)", pts.len())
        };
        fig = fig.panel(Panel::new(&title, "t [s]", &unit).line(name, pts));
    }
    fig.save(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    tracing::info!(out = %args.out.display(), signals = wanted.len(), frames = stats.records, malformed = stats.skipped, "Wrote the plot.");
    Ok(())
}
