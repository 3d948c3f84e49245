//! `dogsync sim`: closed loop of the gearbox plant and a synchronizer at 10 ms, in-process.
//! Without a scenario: one launch from neutral and one upshift, told in sentences, with an SVG of
//! the trajectories on the (Δω, p̂) plane over the zones.

use super::curves::{load_or_generate, load_or_generate_at, load_params, tell_not_taken_in};
use anyhow::{bail, Context};
use dogsync::gearbox_file::{effect_ids, GearboxFile};
use dogsync::sim::{self, Kind, Scenario, Shift, ShiftResult};
use dogsync_physics::params::{rpm_to_rad_s, Params, Rig};
use dogsync_sync::baselines;
use dogsync_sync::lut::Lut;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Shift family; omit for the demonstration (one launch, one upshift).
    #[arg(long, value_enum)]
    pub scenario: Option<Scenario>,
    /// Number of shifts of the scenario.
    #[arg(long, default_value_t = 200)]
    pub shifts: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// thesis | window | gradient | leadtime
    #[arg(long, default_value = "thesis")]
    pub algorithm: String,
    #[arg(long, value_enum, default_value_t = Rig::Vehicle)]
    pub rig: Rig,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Physics parameter file (TOML); embedded thesis parameters if omitted.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Look-up table file; default `<lut-dir>/gearbox-<hash>.json`, generated in memory if absent.
    #[arg(long)]
    pub lut: Option<PathBuf>,
    #[arg(long, default_value = "config/lut")]
    pub lut_dir: PathBuf,
    /// Also print every shift that suffered a tooth-on-tooth (one JSON line each, to stderr).
    #[arg(long)]
    pub failures: bool,
    /// SVG of the demonstration's trajectories.
    #[arg(long, default_value = "out/sim.svg")]
    pub svg: PathBuf,
    /// Parameter file of the plant (e.g. written by `diagnose --write-params`): run the closed loop on a
    /// plant with its parameters and `[effects]`, once with the synchronizer on the nominal parameters
    /// and tables (`--params`, `--lut`) and once on tables regenerated from FILE, and print both side by
    /// side per scenario (default: the launch and the upshift family, `--shifts` each).
    #[arg(long, value_name = "FILE")]
    pub plant_params: Option<PathBuf>,
    /// Generate the tables of `--plant-params` at coarse resolution when none is in `--lut-dir` (fast;
    /// for tests).
    #[arg(long, requires = "plant_params")]
    pub coarse: bool,
}

fn controller(
    a: &Args,
    p: &Params,
    lut: &Lut,
) -> anyhow::Result<Box<dyn dogsync_sync::Controller>> {
    match baselines::by_name(&a.algorithm, p, lut, a.rig)? {
        Some(c) => Ok(c),
        None => bail!(
            "unknown algorithm {:?}; use one of {}",
            a.algorithm,
            baselines::ALGORITHMS.join(", ")
        ),
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let p = load_params(a.params.as_deref())?;
    let (lut, origin) = load_or_generate(&p, a.lut.as_deref(), &a.lut_dir)?;
    tracing::debug!(origin = %origin, "look-up table");
    if let Some(file) = &a.plant_params {
        return compare_plants(&a, file, &p, &lut, &origin);
    }
    let mut ctl = controller(&a, &p, &lut)?;
    let Some(sc) = a.scenario else {
        return demo(&a, &p, &lut, ctl.as_mut(), &origin);
    };
    if a.shifts == 0 {
        bail!("--shifts must be at least 1");
    }
    let shifts = sim::scenario(&p, sc, a.shifts, a.seed);
    let t = std::time::Instant::now();
    let rs = sim::run_all(&p, ctl.as_mut(), a.rig, &shifts)?;
    if a.failures {
        for r in rs.iter().filter(|r| r.tooth_on_tooth) {
            eprintln!("{}", serde_json::to_string(r)?);
        }
    }
    let name = format!("{sc:?}").to_lowercase();
    let s = sim::summarize(&rs, &a.algorithm, &name, a.rig, a.seed);
    tracing::info!(
        shifts = s.shifts,
        seconds = t.elapsed().as_secs_f64(),
        "closed-loop simulation finished"
    );
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!(
            "{} {} shifts ({} launches, {} upshifts) with the {} algorithm on the {:?} rig, seed {}:",
            s.shifts, name, s.launches, s.upshifts, s.algorithm, s.rig, s.seed
        );
        println!(
            "  {} shifts suffered a tooth-on-tooth; at most {} load phase(s) per synchronization.",
            s.tooth_on_tooth, s.actuations_per_sync_max
        );
        println!(
            "  Mismatch at face contact: mean {:.2} rad/s, p95 {:.2} rad/s; torsional peak mean {:.0} N m.",
            s.mean_abs_dw_contact_rad_s, s.p95_abs_dw_contact_rad_s, s.torsional_peak_nm_mean
        );
        println!(
            "  Synchronization time: mean {:.3} s (launches {:.3} s, upshifts {:.3} s).",
            s.mean_sync_time_s, s.launch_mean_sync_time_s, s.upshift_mean_sync_time_s
        );
    }
    Ok(())
}

/// `sim --plant-params FILE`: the same shifts on the plant of FILE (parameters and effects) with the
/// nominal synchronizer and with the one on FILE's regenerated tables, side by side.
fn compare_plants(
    a: &Args,
    file: &std::path::Path,
    p: &Params,
    lut: &Lut,
    origin: &str,
) -> anyhow::Result<()> {
    if a.shifts == 0 {
        bail!("--shifts must be at least 1");
    }
    let f = GearboxFile::load(file)?;
    tell_not_taken_in(&f);
    let fp = f.curve_params();
    let (flut, forigin) = load_or_generate_at(&fp, None, &a.lut_dir, a.coarse)?;
    let mut nominal = controller(a, p, lut)?;
    let mut fitted = controller(a, &fp, &flut)?;
    let families = match a.scenario {
        Some(sc) => vec![sc],
        None => vec![Scenario::Launch, Scenario::Upshift],
    };
    let t = std::time::Instant::now();
    let mut rows = Vec::new();
    for sc in families {
        rows.push(sim::compare(
            &f.params,
            &f.effects,
            nominal.as_mut(),
            fitted.as_mut(),
            &a.algorithm,
            a.rig,
            sc,
            a.shifts,
            a.seed,
        )?);
    }
    tracing::info!(
        shifts = rows.iter().map(|r| 2 * r.shifts).sum::<usize>(),
        seconds = t.elapsed().as_secs_f64(),
        "closed-loop comparison finished"
    );
    let effects = effect_ids(&f.effects);
    let nominal_params = a
        .params
        .as_ref()
        .map_or("config/gearbox.toml (embedded)".to_string(), |x| {
            x.display().to_string()
        });
    if a.json {
        let v = serde_json::json!({
            "plant_params": f.origin,
            "plant_effects": f.effects,
            "effects": effects,
            "not_taken_in_by_tables": f.not_taken_in(),
            "algorithm": a.algorithm,
            "rig": a.rig,
            "nominal": {"params": nominal_params, "tables": origin, "params_hash": p.hash_hex()},
            "fitted": {"params": f.origin, "tables": forigin, "params_hash": fp.hash_hex()},
            "scenarios": rows,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "Closed loop on the plant of {} ({}), {} algorithm on the {:?} rig, seed {}:",
        f.origin,
        if effects.is_empty() {
            "no effects".to_string()
        } else {
            format!("effects {}", effects.join(", "))
        },
        a.algorithm,
        a.rig,
        a.seed
    );
    println!("  nominal: synchronizer on {nominal_params}, tables {origin}");
    println!("  fitted:  synchronizer on {}, tables {forigin}", f.origin);
    println!(
        "  {:<9} {:>6}  {:>17}  {:>25}  {:>21}",
        "scenario", "shifts", "tooth-on-tooth", "mean |Δω| contact [rad/s]", "mean sync time [s]"
    );
    println!(
        "  {:<9} {:>6}  {:>8} {:>8}  {:>12} {:>12}  {:>10} {:>10}",
        "", "", "nominal", "fitted", "nominal", "fitted", "nominal", "fitted"
    );
    for r in &rows {
        println!(
            "  {:<9} {:>6}  {:>8} {:>8}  {:>12.3} {:>12.3}  {:>10.3} {:>10.3}",
            r.scenario,
            r.shifts,
            r.nominal.tooth_on_tooth,
            r.fitted.tooth_on_tooth,
            r.nominal.mean_abs_dw_contact_rad_s,
            r.fitted.mean_abs_dw_contact_rad_s,
            r.nominal.mean_sync_time_s,
            r.fitted.mean_sync_time_s
        );
    }
    Ok(())
}

fn bar(pa: f64) -> f64 {
    pa / 1e5
}

fn tell(r: &ShiftResult, what: &str) {
    let s = &r.shift;
    let mode = match r.mode {
        1 => "not-moving",
        2 => "moving",
        _ => "no",
    };
    println!("{what}");
    let t_n = r.t_neutral_s.unwrap_or(f64::NAN);
    let load: Vec<_> = r
        .trace
        .iter()
        .filter(|x| x.duty > 0.5 && x.t_s >= t_n)
        .collect();
    let en = r.trace.iter().find(|x| x.dog_enable && x.t_s >= t_n);
    let gate = if s.kind == Kind::Launch {
        "clutch was open"
    } else {
        "main gearbox reached neutral"
    };
    println!(
        "  The {gate} at t = {t_n:.2} s; the synchronizer ran the {mode} sub-algorithm (mismatch then {:.1} rad/s).",
        r.trace.iter().find(|x| x.t_s >= t_n).map_or(f64::NAN, |x| x.dw_rad_s)
    );
    if let (Some(a), Some(b)) = (load.first(), load.last()) {
        println!(
            "  It loaded the brake chamber from t = {:.2} s to {:.2} s ({} load phase) up to p̂ = {:.2} bar,",
            a.t_s,
            b.t_s + sim::CYCLE_S,
            r.actuations_max,
            bar(r.trace.iter().filter(|x| x.t_s >= t_n).map(|x| x.p_est_pa).fold(0.0, f64::max))
        );
    } else {
        println!("  It did not need to load the brake chamber,");
    }
    if let Some(e) = en {
        println!(
            "  and enabled the sliding dog at t = {:.2} s with Δω = {:.2} rad/s and p̂ = {:.2} bar (true {:.2} bar).",
            e.t_s,
            e.dw_rad_s,
            bar(e.p_est_pa),
            bar(e.p_true_pa)
        );
    }
    for c in &r.contacts {
        println!(
            "  The dog reached the faces at t = {:.2} s with Δω1 = {:.2} rad/s, p1 = {:.2} bar (model engagement probability {:.2}, ξ = {:.3} rad);",
            c.t1_s,
            c.dw1_rad_s,
            bar(c.p1_pa),
            c.p_engage,
            c.xi_rad
        );
        if c.engaged {
            println!(
                "  it engaged {:.3} s later at Δω3 = {:.2} rad/s, with a torsional peak of {:.0} N m (eq 1).",
                c.t_phase_s, c.dw3_rad_s, c.torsional_peak_nm
            );
        } else {
            println!("  it stayed tooth-on-tooth and the sequencer retried.");
        }
    }
    if let Some(ts) = r.sync_time_s {
        println!(
            "  Synchronization time {ts:.2} s; gear {} in at t = {:.2} s.",
            s.to,
            r.t_done_s.unwrap_or(f64::NAN)
        );
    }
}

fn demo(
    a: &Args,
    p: &Params,
    lut: &Lut,
    ctl: &mut dyn dogsync_sync::Controller,
    origin: &str,
) -> anyhow::Result<()> {
    println!(
        "dogsync closed loop: gearbox plant ({:?} rig) and the {} synchronizer at a {} ms cycle, look-up table {}.",
        a.rig,
        ctl.name(),
        (sim::CYCLE_S * 1e3).round(),
        origin
    );
    let launch = sim::launch(1, a.seed);
    let g5 = p.gear(5)?;
    let up = Shift {
        kind: Kind::Upshift,
        from: 5,
        to: 7,
        w_os_rad_s: rpm_to_rad_s(1600.0) / g5.total(),
        seed: a.seed.wrapping_add(1),
    };
    let (r1, t) = sim::run_shift(p, ctl, a.rig, &launch, 0.0, true)?;
    let (r2, _) = sim::run_shift(p, ctl, a.rig, &up, t, true)?;
    tell(&r1, "Launch from neutral into gear 1, vehicle at rest:");
    tell(
        &r2,
        &format!(
            "Upshift 5 → 7 (main and range stage) at {:.0} km/h, engine at 1600 rpm in gear 5:",
            up.w_os_rad_s / p.inertia.i_fd * p.inertia.r_wh_m * 3.6
        ),
    );
    plot(a, p, lut, &r1, &r2)?;
    println!(
        "Trajectories on the (Δω, p̂) plane over the zones: {}",
        a.svg.display()
    );
    Ok(())
}

fn plot(a: &Args, p: &Params, lut: &Lut, r1: &ShiftResult, r2: &ShiftResult) -> anyhow::Result<()> {
    use dogsync_base::svg::{Figure, Panel};
    let b = |l: &dogsync_sync::lut::Polyline| {
        l.points()
            .into_iter()
            .map(|(d, q)| (d, bar(q)))
            .collect::<Vec<_>>()
    };
    let traj = |r: &ShiftResult| -> Vec<(f64, f64)> {
        let t_n = r.t_neutral_s.unwrap_or(0.0);
        let end = r.contacts.first().map(|c| c.t1_s);
        r.trace
            .iter()
            .filter(|x| x.t_s >= t_n - 0.02)
            .take_while(|x| end.is_none_or(|_| x.phase <= 5))
            .map(|x| (x.dw_rad_s, bar(x.p_est_pa)))
            .collect()
    };
    let c1 = lut.gear(r1.shift.to, a.rig).context("launch gear curves")?;
    let nm = &c1.not_moving;
    let contact_pts = |r: &ShiftResult| {
        r.contacts
            .iter()
            .map(|c| (c.dw1_rad_s, bar(c.p1_pa)))
            .collect::<Vec<_>>()
    };
    let enable_pts = |r: &ShiftResult| {
        r.trace
            .iter()
            .find(|x| x.dog_enable)
            .map(|x| vec![(x.dw_rad_s, bar(x.p_est_pa))])
            .unwrap_or_default()
    };
    let p1 = Panel::new(
        &format!(
            "launch into gear {} ({:?}): not-moving sub-algorithm",
            r1.shift.to, a.rig
        ),
        "mismatch speed Δω [rad/s]",
        "estimated chamber pressure p̂ [bar]",
    )
    .line("uncertain zone border (t1)", b(&nm.zone_t1))
    .line("optimal starting zone", b(&nm.start_zone))
    .line("exhaust curve", b(&nm.exhaust_curve.polyline()))
    .line("starting curve", b(&nm.starting_curve.polyline()))
    .line("trajectory (Δω, p̂)", traj(r1))
    .points("dog enabled", enable_pts(r1))
    .points("face contact (Δω1, p1)", contact_pts(r1));
    let c2 = lut
        .gear(r2.shift.to, a.rig)
        .context("upshift gear curves")?;
    let w2 = r2.shift.w_os_rad_s * p.gear(r2.shift.to)?.i_ra;
    let mw = c2.moving_window(w2).context("moving window")?;
    let mut p2 = Panel::new(
        &format!(
            "upshift {} → {} ({:?}): moving sub-algorithm, window from {:.0} rpm",
            r2.shift.from, r2.shift.to, a.rig, mw.w_is_after_rpm
        ),
        "mismatch speed Δω [rad/s]",
        "estimated chamber pressure p̂ [bar]",
    );
    if !mw.zone_t1.is_empty() {
        p2 = p2
            .line("uncertain zone (t1)", b(&mw.zone_t1))
            .line("uncertain starting zone (t0)", b(&mw.zone_t0));
    }
    let p2 = p2
        .line("zero-speed curve", b(&mw.zero_speed))
        .line("limit curve", b(&mw.limit_curve.polyline()))
        .line("trajectory (Δω, p̂)", traj(r2))
        .points("dog enabled", enable_pts(r2))
        .points("face contact (Δω1, p1)", contact_pts(r2));
    let ts = |r: &ShiftResult, f: &dyn Fn(&sim::Sample) -> f64| {
        r.trace.iter().map(|x| (x.t_s, f(x))).collect::<Vec<_>>()
    };
    let p3 = Panel::new(
        &format!("upshift {} → {} over time", r2.shift.from, r2.shift.to),
        "time [s]",
        "bar / duty / position / (rad/s)/50",
    )
    .line("p̂ [bar]", ts(r2, &|x| bar(x.p_est_pa)))
    .line("p true [bar]", ts(r2, &|x| bar(x.p_true_pa)))
    .line("duty", ts(r2, &|x| x.duty))
    .line("range position", ts(r2, &|x| x.range_pos))
    .line("main position", ts(r2, &|x| x.main_pos))
    .line("Δω / 50", ts(r2, &|x| x.dw_rad_s / 50.0));
    if let Some(d) = a.svg.parent() {
        if !d.as_os_str().is_empty() {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
    }
    Figure::new("dogsync sim: synchronization trajectories over the look-up zones (like thesis Figures 55–56)")
        .panel(p1)
        .panel(p2)
        .panel(p3)
        .save(&a.svg)?;
    Ok(())
}
