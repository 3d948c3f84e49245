//! `dogsync map`: engagement probability map over a (Δω, p) grid (thesis Section 2.4), written as
//! `map.csv`, `map.json` and `map.svg` in `--out DIR`; `--json` prints `{"points": …, "seconds": …}`.
//! A progress bar is drawn only when stderr is a terminal.

use anyhow::Context;
use dogsync_base::svg::{Figure, Heat, Panel};
use dogsync_physics::analytical;
use dogsync_physics::map::{self, Grid, MapSpec};
use dogsync_physics::numerical::{Options, Start};
use dogsync_physics::params::Rig;
use serde_json::json;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gear 1..=12.
    #[arg(long)]
    pub gear: u8,
    #[arg(long, value_enum)]
    pub rig: Rig,
    /// Input shaft speed after the shift ω_is,4 [rpm] (0: not moving).
    #[arg(long = "w-is4-rpm", default_value_t = 0.0)]
    pub w_is4_rpm: f64,
    /// Start at t0 (free fly first) or t1 (face contact, as the thesis' figures).
    #[arg(long, value_enum, default_value = "t1")]
    pub start: Start,
    /// Mismatch speed grid LO:HI:N [rad/s], N points including both ends.
    #[arg(long, allow_hyphen_values = true)]
    pub dw: String,
    /// Chamber pressure grid LO:HI:N [Pa], N points including both ends.
    #[arg(long)]
    pub p: String,
    /// Output directory (created).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long)]
    pub no_losses: bool,
    #[arg(long)]
    pub no_brake: bool,
    /// Parameter file (default: the embedded config/gearbox.toml).
    #[arg(long)]
    pub params: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let p = super::prob::load_params(a.params.as_deref())?;
    let spec = MapSpec {
        gear: p.gear(a.gear)?,
        rig: a.rig,
        w_is4_rpm: a.w_is4_rpm,
        start: a.start,
        dw: Grid::parse(&a.dw, "--dw")?,
        p: Grid::parse(&a.p, "--p")?,
        options: Options {
            losses: !a.no_losses,
            brake: !a.no_brake,
            ..Options::default()
        },
    };
    spec.validate(&p)?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let points = spec.dw.n * spec.p.n;
    tracing::info!(points, gear = a.gear, rig = ?a.rig, w_is4_rpm = a.w_is4_rpm, threads = rayon::current_num_threads(), "computing the engagement probability map");
    let bar = if std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(spec.p.n as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} pressure rows {elapsed} (eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Some(b)
    } else {
        None
    };
    let t0 = Instant::now();
    let m = map::compute(&p, &spec, &|n| {
        if let Some(b) = &bar {
            b.inc(n)
        }
    });
    let seconds = t0.elapsed().as_secs_f64();
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let csv = a.out.join("map.csv");
    std::fs::write(&csv, m.to_csv()).with_context(|| format!("cannot write {}", csv.display()))?;
    let summary = json!({
        "points": points,
        "seconds": seconds,
        "us_per_point": 1e6 * seconds / points as f64,
        "threads": rayon::current_num_threads(),
        "gear": a.gear,
        "rig": a.rig,
        "w_is4_rpm": a.w_is4_rpm,
        "w2_rad_s": spec.w2_rad_s(),
        "start": a.start,
        "losses": spec.options.losses,
        "brake": spec.options.brake,
        "dw": spec.dw,
        "p": spec.p,
        "P_min": analytical::p_min(&p),
        "uncertain_fraction": m.uncertain_fraction(),
        "files": ["map.csv", "map.json", "map.svg"],
        "params_hash": p.hash_hex(),
    });
    let full = json!({
        "summary": summary,
        "dw_rad_s": m.dw_rad_s,
        "p_pa": m.p_pa,
        "P": m.p_pa.iter().enumerate().map(|(ip, _)| (0..m.dw_rad_s.len()).map(|i| m.at(i, ip)).collect::<Vec<f64>>()).collect::<Vec<_>>(),
    });
    let js = a.out.join("map.json");
    std::fs::write(&js, serde_json::to_string(&full)?)
        .with_context(|| format!("cannot write {}", js.display()))?;
    let rig = match a.rig {
        Rig::Bench => "test bench",
        Rig::Vehicle => "vehicle",
    };
    let fig = Figure::new(&format!(
        "Engagement probability map, gear {}, {rig}, w_is4 = {} rpm, start {:?}",
        a.gear, a.w_is4_rpm, a.start
    ))
    .size(900.0, 520.0)
    .panel(
        Panel::new(
            "P(dw, p)",
            "mismatch speed dw [rad/s]",
            "brake chamber pressure [bar]",
        )
        .heat(Heat {
            x: m.dw_rad_s.clone(),
            y: m.p_pa.iter().map(|v| v / 1e5).collect(),
            z: m.prob.clone(),
            z_label: "P".into(),
        }),
    );
    fig.save(&a.out.join("map.svg"))?;
    tracing::info!(seconds, points, out = %a.out.display(), "map written");
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "{points} points in {seconds:.3} s; uncertain fraction {:.3}; files in {}",
            m.uncertain_fraction(),
            a.out.display()
        );
    }
    Ok(())
}
