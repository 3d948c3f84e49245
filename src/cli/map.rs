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
    /// Input shaft speed after the shift ω_is,4 (rpm) (0: not moving).
    #[arg(long = "w-is4-rpm", default_value_t = 0.0)]
    pub w_is4_rpm: f64,
    /// Start at t0 (free fly first) or t1 (face contact, as the thesis' figures).
    #[arg(long, value_enum, default_value = "t1")]
    pub start: Start,
    /// Mismatch speed grid LO:HI:N (rad/s), N points including both ends.
    #[arg(long, allow_hyphen_values = true)]
    pub dw: String,
    /// Chamber pressure grid LO:HI:N (Pa), N points including both ends.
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
    /// Compute a map whose estimated time or output size is over the limits (10 minutes, 1 GiB).
    #[arg(long)]
    pub allow_large: bool,
}

/// Largest map run without --allow-large: estimated seconds and output bytes.
const MAX_SECONDS: f64 = 600.0;
const MAX_BYTES: f64 = 1024.0 * 1024.0 * 1024.0;

/// Time and size of the whole map, estimated from an 8 x 8 probe over the same ranges.
fn estimate(p: &dogsync_physics::params::Params, spec: &MapSpec) -> (f64, f64, f64) {
    let mut probe = spec.clone();
    probe.dw.n = spec.dw.n.min(8);
    probe.p.n = spec.p.n.min(8);
    let n = (probe.dw.n * probe.p.n) as f64;
    let t0 = Instant::now();
    let m = map::compute(p, &probe, &|_| {});
    let per_point = t0.elapsed().as_secs_f64() / n;
    // map.csv, plus map.json holding the values again
    let bytes_per_point = 2.0 * m.to_csv().len() as f64 / n;
    let points = (spec.dw.n * spec.p.n) as f64;
    (per_point, points * per_point, points * bytes_per_point)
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
    let points_f = (spec.dw.n * spec.p.n) as f64;
    if points_f > 64.0 {
        let (per_point, secs, bytes) = estimate(&p, &spec);
        if (secs > MAX_SECONDS || bytes > MAX_BYTES) && !a.allow_large {
            anyhow::bail!(
                "a map of {} points would take about {} and write about {:.1} GB (probe: {:.0} µs per point on {} threads); \
                 the limits are {} minutes and 1 GiB: use a coarser grid, or --allow-large to run it anyway",
                spec.dw.n * spec.p.n,
                human_time(secs),
                bytes / 1e9,
                per_point * 1e6,
                rayon::current_num_threads(),
                MAX_SECONDS / 60.0
            );
        }
    }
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

fn human_time(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.0} minutes", s / 60.0)
    } else if s < 172_800.0 {
        format!("{:.1} hours", s / 3600.0)
    } else {
        format!("{:.0} days", s / 86_400.0)
    }
}
