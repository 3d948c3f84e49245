//! `dogsync identify LOG --json`: the thesis' identification (eq 49–56) on a bench recording, refined by
//! fitting the full model to the time series, with uncertainties.

use dogsync_diagnose::identify::identify;
use dogsync_diagnose::report::identify_json;
use dogsync_diagnose::Recording;
use dogsync_physics::params::Params;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Log of a bench session: candump, Vector ASC/BLF or ASAM MF4 (found from the content).
    pub log: PathBuf,
    /// Channel number of a Vector/ASAM log and its interface, e.g. `--channel 1=can0`.
    #[arg(long = "channel")]
    pub channels: Vec<String>,
    /// JSON on stdout (otherwise a short text summary).
    #[arg(long)]
    pub json: bool,
    /// Gearbox parameter file (default: the embedded config/gearbox.toml).
    #[arg(long)]
    pub params: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let p = match &a.params {
        Some(f) => Params::load(f)?,
        None => Params::thesis(),
    };
    let (rec, stats) = Recording::load_with(&a.log, super::logs::channel_map(&a.channels)?)?;
    let id = identify(&rec, &p)?;
    let mut v = identify_json(&id, &rec, &p);
    v["log"] = serde_json::to_value(&stats)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "a = {:.4} N m, b = {:.5} N m s/rad, c_csb = {:.4e} N m/Pa, A_load = {:.4e} m², A_exh = {:.4e} m² ({} segments)",
            id.refined.params.a,
            id.refined.params.b,
            id.refined.params.c_csb,
            id.refined.params.a_load,
            id.refined.params.a_exh,
            id.segments.len()
        );
    }
    Ok(())
}
