//! `dogsync sync-session --config FILE --out LOG`: record closed-loop synchronizations (launches and
//! upshifts: the thesis synchronizer against the plant with the effects hidden in the file's `[effects]`,
//! through the contract codec, with sensor noise and jitter) as a candump log.

use anyhow::Context;
use dogsync::replay::closed_loop::to_candump;
use dogsync::replay::session::{record, SyncSessionConfig};
use dogsync_physics::params::Params;
use dogsync_sync::synchronizer::Thesis;
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Session file (TOML: [session], [sensors], [effects]; see config/sync/).
    #[arg(long)]
    pub config: PathBuf,
    /// candump log to write (`candump -l` form).
    #[arg(long)]
    pub out: PathBuf,
    /// Gearbox parameter file (default: the embedded config/gearbox.toml).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Look-up table (default: config/lut/gearbox-<hash>.json, else generated in memory).
    #[arg(long)]
    pub lut: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let p = match &a.params {
        Some(f) => Params::load(f)?,
        None => Params::thesis(),
    };
    let cfg = SyncSessionConfig::load(&a.config)?;
    let (lut, from) = crate::cli::curves::load_or_generate(
        &p,
        a.lut.as_deref(),
        std::path::Path::new("config/lut"),
    )?;
    let ctl = Thesis::thesis(&p, &lut, cfg.session.rig)?;
    let t0 = Duration::from_secs(dogsync_plant::bench::LOG_EPOCH_S);
    let frames = record(&p, Box::new(ctl), &cfg, t0)?;
    std::fs::write(&a.out, to_candump(&frames))
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    tracing::info!(
        out = %a.out.display(),
        frames = frames.len(),
        lut = %from,
        "Wrote the closed-loop synchronization session."
    );
    Ok(())
}
