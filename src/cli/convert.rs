//! `dogsync convert IN OUT`: a CAN log from one format to another — candump, Vector ASC, Vector
//! BLF, ASAM MF4 — read by content, written by the extension of OUT (`.asc`, `.blf`, `.mf4`, else
//! candump). Channel numbers and interface names map by `--channel N=IFACE` both ways.

use anyhow::Context;
use dogsync_can::logfmt::{self, OpenOptions};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Log to read (candump, ASC, BLF or MF4; the format is found from the content).
    pub input: PathBuf,
    /// Log to write; its extension names the format: .asc, .blf, .mf4, anything else candump.
    pub output: PathBuf,
    /// Channel number and interface, e.g. `--channel 1=can0` (repeat or comma-separate); applies to
    /// reading and to writing. Unmapped channel N reads as can{N-1}; an unmapped interface whose
    /// name ends in k is written as channel k+1.
    #[arg(long = "channel")]
    pub channels: Vec<String>,
    /// Stop at the first malformed line of a text log (default: skip it, count it, report it).
    #[arg(long)]
    pub strict: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let map = super::logs::channel_map(&a.channels)?;
    let opts = OpenOptions {
        strict: a.strict,
        max_line: 0,
        channels: map.clone(),
    };
    let n = logfmt::convert(&a.input, &a.output, &opts, map)
        .with_context(|| format!("converting {} to {}", a.input.display(), a.output.display()))?;
    tracing::info!(frames = n, input = %a.input.display(), output = %a.output.display(), "Converted the log.");
    println!("{n} frames written to {}", a.output.display());
    Ok(())
}
