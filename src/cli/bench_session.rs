//! `dogsync bench-session --config FILE --out LOG`: generate a bench session (neutral, output shaft held,
//! spin-ups, coast-downs, brake pulses) with the effects hidden in the scenario, as a candump log.

use anyhow::Context;
use dogsync_physics::params::Params;
use dogsync_plant::bench::{generate, to_candump, BenchConfig};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Bench scenario (TOML: [session], [sensors], [truth], [effects]; see config/bench/).
    #[arg(long)]
    pub config: PathBuf,
    /// candump log to write (`candump -l` form).
    #[arg(long)]
    pub out: PathBuf,
    /// Gearbox parameter file (default: the embedded config/gearbox.toml).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Interface name written in the log.
    #[arg(long, default_value = "vcan1")]
    pub iface: String,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let p = match &a.params {
        Some(f) => Params::load(f)?,
        None => Params::thesis(),
    };
    let cfg = BenchConfig::load(&a.config)?;
    let (frames, sum) = generate(&p, &cfg);
    let bytes = to_candump(&frames, &a.iface)?;
    std::fs::write(&a.out, &bytes).with_context(|| format!("cannot write {}", a.out.display()))?;
    tracing::info!(
        out = %a.out.display(),
        frames = frames.len(),
        spinups = sum.spinups,
        pulses = sum.pulses,
        standstills = sum.standstills,
        "Wrote the bench session."
    );
    Ok(())
}
