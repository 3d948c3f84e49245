//! `dogsync curves`: generate the synchronizer's look-up tables for every gear (bench and vehicle)
//! from the physics parameters, in parallel with a progress bar, plus SVG plots of the zones.

use anyhow::Context;
use dogsync::gearbox_file::GearboxFile;
use dogsync_base::svg::{Figure, Panel};
use dogsync_physics::params::{Params, Rig};
use dogsync_sync::curves::{self, CurveSettings};
use dogsync_sync::lut::{self, GearCurves, Lut, Polyline};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Physics parameter file (TOML); the embedded thesis parameters if omitted. A file written by
    /// `diagnose --write-params` is taken as it is; of its `[effects]` only a supply pressure offset
    /// enters the tables (a log line names the others).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Directory of the table file `gearbox-<params hash>.json`.
    #[arg(long, default_value = "config/lut")]
    pub out: PathBuf,
    /// Directory of the SVG plots (one per gear and rig); none if empty.
    #[arg(long, default_value = "out/curves")]
    pub plots: PathBuf,
    /// Only this rig (default: both).
    #[arg(long, value_enum)]
    pub rig: Option<Rig>,
    /// Coarse resolution (fast; for tests).
    #[arg(long)]
    pub coarse: bool,
}

/// Read a parameter file (its `[effects]` table split off) or the embedded defaults.
pub fn load_file(path: Option<&Path>) -> anyhow::Result<GearboxFile> {
    Ok(match path {
        Some(p) => GearboxFile::load(p)?,
        None => GearboxFile::thesis(),
    })
}

/// Say in one log line which effects of the file the look-up curves cannot take in (all but a supply
/// pressure offset, which is folded into p_sup).
pub fn tell_not_taken_in(f: &GearboxFile) {
    let not = f.not_taken_in();
    let sup = f.effects.supply_pressure_offset.is_some();
    if !not.is_empty() {
        tracing::info!(
            file = %f.origin,
            effects = %not.join(", "),
            supply_offset_in_p_sup = sup,
            "the look-up curves cannot take in these effects of the parameter file (physics the numerical model lacks); they are generated from its parameters alone"
        );
    } else if sup {
        tracing::info!(
            file = %f.origin,
            "the supply pressure offset of the parameter file's [effects] is taken in as p_sup_pa"
        );
    }
}

/// The parameters of a file (or the embedded defaults) for the look-up curves and the synchronizer:
/// an `[effects]` supply offset folded into p_sup, the other effects named in a log line and left out.
pub fn load_params(path: Option<&Path>) -> anyhow::Result<Params> {
    let f = load_file(path)?;
    tell_not_taken_in(&f);
    Ok(f.curve_params())
}

/// Generate a table with a progress bar on a terminal (hidden otherwise).
pub fn generate(p: &Params, rigs: &[Rig], coarse: bool) -> anyhow::Result<Lut> {
    let s = if coarse {
        CurveSettings::coarse(p)
    } else {
        CurveSettings::thesis(p)
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({elapsed})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_message("look-up curves");
    let t = std::time::Instant::now();
    let lut = curves::generate(p, rigs, &s, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    tracing::info!(
        gears = p.gears.len(),
        rigs = rigs.len(),
        seconds = t.elapsed().as_secs_f64(),
        hash = %lut.params_hash,
        "generated the look-up curves"
    );
    Ok(lut)
}

/// The table for these parameters: `dir/gearbox-<hash>.json` if it exists (refusing a mismatch),
/// else generated on the fly. Returns the table and where it came from.
pub fn load_or_generate(
    p: &Params,
    file: Option<&Path>,
    dir: &Path,
) -> anyhow::Result<(Lut, String)> {
    load_or_generate_at(p, file, dir, false)
}

/// [`load_or_generate`], generating at coarse resolution (fast; for tests) when `coarse`.
pub fn load_or_generate_at(
    p: &Params,
    file: Option<&Path>,
    dir: &Path,
    coarse: bool,
) -> anyhow::Result<(Lut, String)> {
    if let Some(f) = file {
        let l = Lut::load(f, p)?;
        return Ok((l, f.display().to_string()));
    }
    let path = lut::default_path(dir, p);
    if path.exists() {
        let l = Lut::load(&path, p)?;
        Ok((l, path.display().to_string()))
    } else {
        tracing::info!(path = %path.display(), "no look-up table for these parameters; generating it in memory");
        let l = generate(p, &[Rig::Bench, Rig::Vehicle], coarse)?;
        Ok((
            l,
            if coarse {
                "generated in memory (coarse)".into()
            } else {
                "generated in memory".into()
            },
        ))
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let p = load_params(a.params.as_deref())?;
    let rigs: Vec<Rig> = match a.rig {
        Some(r) => vec![r],
        None => vec![Rig::Bench, Rig::Vehicle],
    };
    let lut = generate(&p, &rigs, a.coarse)?;
    let path = lut::default_path(&a.out, &p);
    lut.save(&path)?;
    println!(
        "Wrote the look-up table for {} gears on {} rig(s) to {} (parameter hash {}).",
        p.gears.len(),
        rigs.len(),
        path.display(),
        lut.params_hash
    );
    if !a.plots.as_os_str().is_empty() {
        std::fs::create_dir_all(&a.plots)
            .with_context(|| format!("creating {}", a.plots.display()))?;
        for c in &lut.curves {
            let f = a
                .plots
                .join(format!("curves_gear{:02}_{:?}.svg", c.gear, c.rig).to_lowercase());
            plot(c, &f)?;
        }
        println!(
            "Wrote {} zone plots to {}.",
            lut.curves.len(),
            a.plots.display()
        );
    }
    for c in lut.curves.iter().filter(|c| c.gear == 1 || c.gear == 5) {
        let nm = &c.not_moving;
        println!(
            "Gear {} ({:?}): uncertain border at ambient {:.2} rad/s (Δω_opt {:.2}), starting curve from {:.2} rad/s, {} moving windows, limit curve from {:.2} rad/s.",
            c.gear,
            c.rig,
            nm.zone_t1.dw_rad_s.first().copied().unwrap_or(f64::NAN),
            c.dw_opt_rad_s,
            nm.starting_curve.dw_rad_s.first().copied().unwrap_or(f64::NAN),
            c.moving.len(),
            c.moving[0].limit_curve.dw_rad_s.first().copied().unwrap_or(f64::NAN),
        );
    }
    Ok(())
}

/// SVG plots of one gear's zones (like thesis Figures 41–47 and 50–51). Pressures in bar.
fn plot(c: &GearCurves, path: &Path) -> anyhow::Result<()> {
    let bar = |l: &Polyline| {
        l.points()
            .into_iter()
            .map(|(d, q)| (d, q / 1e5))
            .collect::<Vec<_>>()
    };
    let nm = &c.not_moving;
    let p1 = Panel::new(
        &format!(
            "gear {} ({:?}), not moving: zones and curves",
            c.gear, c.rig
        ),
        "mismatch speed Δω [rad/s]",
        "chamber pressure p [bar]",
    )
    .line("uncertain zone border at t1", bar(&nm.zone_t1))
    .line("uncertain zone border at t0", bar(&nm.zone_t0))
    .line("synchronized state (59) at t1", bar(&nm.sync_t1))
    .line("optimal starting zone", bar(&nm.start_zone))
    .line("exhaust zone", bar(&nm.exhaust_zone))
    .line("exhaust curve", bar(&nm.exhaust_curve.polyline()))
    .line("starting curve", bar(&nm.starting_curve.polyline()));
    let mut p2 = Panel::new(
        &format!(
            "gear {} ({:?}), moving: uncertain zones and limit curves per vehicle-speed window",
            c.gear, c.rig
        ),
        "mismatch speed Δω [rad/s]",
        "chamber pressure p [bar]",
    );
    let mut p3 = Panel::new(
        "synchronization time curves",
        "mismatch speed Δω [rad/s]",
        "t_sync [s]",
    );
    for w in &c.moving {
        let tag = format!("{:.0} rpm", w.w_is_after_rpm);
        if !w.zone_t1.is_empty() {
            p2 = p2
                .line(&format!("zone t1, {tag}"), bar(&w.zone_t1))
                .line(&format!("zone t0, {tag}"), bar(&w.zone_t0));
        }
        p2 = p2
            .line(&format!("zero-speed curve, {tag}"), bar(&w.zero_speed))
            .line(
                &format!("limit curve, {tag}"),
                bar(&w.limit_curve.polyline()),
            );
        p3 = p3.line(
            &tag,
            w.t_sync_s
                .x
                .iter()
                .copied()
                .zip(w.t_sync_s.y.iter().copied())
                .collect(),
        );
    }
    Figure::new(&format!(
        "dogsync look-up curves, gear {} {:?}",
        c.gear, c.rig
    ))
    .panel(p1)
    .panel(p2)
    .panel(p3)
    .save(path)
    .with_context(|| format!("cannot write plot {}", path.display()))
}
