//! `dogsync diagnose LOG --json` (time series) and `dogsync diagnose --stats FILE --json` (engagement
//! statistics): locate where the model and the recording differ, name the missing physics, show the fit
//! improve on held-out data.

use anyhow::bail;
use dogsync_diagnose::judge::diagnose_rig;
use dogsync_diagnose::report::diagnosis_svg;
use dogsync_diagnose::Recording;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Log (bench session or recorded synchronizations): candump, Vector ASC/BLF or ASAM MF4.
    pub log: Option<PathBuf>,
    /// Channel number of a Vector/ASAM log and its interface, e.g. `--channel 1=can0`.
    #[arg(long = "channel")]
    pub channels: Vec<String>,
    /// Diagnose engagement statistics (CSV as ../shared/data/engagement_statistics.csv) instead of a log.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// JSON on stdout (otherwise the explanation as text).
    #[arg(long)]
    pub json: bool,
    /// SVG to write (default: LOG with extension .diagnose.svg; not written in --stats mode).
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// Do not write the SVG.
    #[arg(long)]
    pub no_svg: bool,
    /// Gearbox parameter file (default: the embedded config/gearbox.toml).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Write a gearbox parameter file (format of config/gearbox.toml) with the identified nominal values
    /// (a named supply pressure offset in p_sup_pa) and the other named effects in `[effects]`, for
    /// `dogsync curves --params FILE` and `dogsync sim --plant-params FILE`.
    #[arg(long)]
    pub write_params: Option<PathBuf>,
    /// Where the recording was made: the output-side inertia `output_shaft_load` acts on.
    #[arg(long, value_enum, default_value = "bench")]
    pub rig: dogsync_physics::params::Rig,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let f = super::curves::load_file(a.params.as_deref())?;
    if f.effects.any() {
        tracing::info!(
            file = %f.origin,
            effects = %dogsync::gearbox_file::effect_ids(&f.effects).join(", "),
            "the diagnosis starts from the nominal model: the parameter file's [effects] are not used (a supply offset is folded into p_sup)"
        );
    }
    let p = f.curve_params();
    if let Some(file) = &a.stats {
        if a.log.is_some() {
            bail!("give either a LOG or --stats FILE, not both");
        }
        let v = dogsync_diagnose::engagement_fit::diagnose_stats(file, &p)?;
        if a.json {
            println!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            println!("{}", v["explanation"].as_str().unwrap_or(""));
        }
        return Ok(());
    }
    let Some(log) = &a.log else {
        bail!("give a LOG to diagnose, or --stats FILE");
    };
    let (rec, stats) = Recording::load_with(log, super::logs::channel_map(&a.channels)?)?;
    let d = diagnose_rig(&rec, &p, a.rig)?;
    let svg = a
        .svg
        .clone()
        .unwrap_or_else(|| log.with_extension("diagnose.svg"));
    if !a.no_svg {
        diagnosis_svg(&d, &rec, &svg)?;
        tracing::info!(svg = %svg.display(), "Wrote the diagnosis figure.");
    }
    if let Some(f) = &a.write_params {
        let text = dogsync_diagnose::report::params_toml(&d, &p, &log.display().to_string())?;
        std::fs::write(f, text)
            .map_err(|e| anyhow::anyhow!("cannot write the parameter file {}: {e}", f.display()))?;
        tracing::info!(file = %f.display(), "Wrote the identified gearbox parameters.");
    }
    let mut v = serde_json::to_value(&d)?;
    v["log"] = serde_json::to_value(&stats)?;
    if !a.no_svg {
        v["svg"] = serde_json::Value::String(svg.display().to_string());
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("verdict: {}\n{}", d.verdict, d.explanation);
    }
    Ok(())
}
