//! `dogsync stats --data FILE`: both models against the thesis' bench statistics (Tables 9–11):
//! per class mean model P, frequency, interval half-width, inside/outside, binomial log-likelihood.

use anyhow::Context;
use dogsync_base::svg::{Figure, Panel};
use dogsync_physics::engagement_stats::{
    self as stats, ClassMean, ClassResult, Clip, StatsOptions,
};
use serde_json::json;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// CSV `gear,class_low_rad_s,class_high_rad_s,trials,successes` (thesis: data/engagement_statistics.csv).
    #[arg(long, default_value = "data/engagement_statistics.csv")]
    pub data: PathBuf,
    /// Parameter file (default: the embedded config/gearbox.toml).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Draw model curves and measured frequencies (with their intervals) per gear to this SVG.
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// How a class' model P is formed: uniform average over the class (default) or P at its midpoint.
    #[arg(long, value_enum, default_value = "uniform")]
    pub mean: MeanArg,
    /// Points per class of the uniform average (midpoint rule).
    #[arg(long, default_value_t = stats::POINTS_PER_CLASS)]
    pub points: usize,
    /// Clip of P in the log-likelihood: `half-trial` ([1/(2N), 1 − 1/(2N)], default) or a number ε
    /// ([ε, 1 − ε], 0 < ε < 0.5).
    #[arg(long, default_value = "half-trial")]
    pub clip: String,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MeanArg {
    Uniform,
    Midpoint,
}

fn options(a: &Args) -> anyhow::Result<StatsOptions> {
    let clip = if a.clip == "half-trial" {
        Clip::HalfTrial
    } else {
        let e: f64 = a.clip.parse().map_err(|_| {
            anyhow::anyhow!(
                "--clip {:?}: expected `half-trial` or a number in (0, 0.5)",
                a.clip
            )
        })?;
        Clip::Eps(e)
    };
    let mean = match a.mean {
        MeanArg::Uniform => ClassMean::Uniform { points: a.points },
        MeanArg::Midpoint => ClassMean::Midpoint,
    };
    let o = StatsOptions { mean, clip };
    o.validate()?;
    Ok(o)
}

fn summary(v: &[ClassResult]) -> serde_json::Value {
    json!({
        "loglik": v.iter().map(|c| c.loglik).sum::<f64>(),
        "outside_ci": v.iter().filter(|c| !c.inside_ci).count(),
        "classes": v,
    })
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let p = super::prob::load_params(a.params.as_deref())?;
    let classes = stats::load_csv(&a.data)?;
    let o = options(&a)?;
    let r = stats::report_with(&p, &classes, &o)?;
    let mut gears: Vec<u8> = classes.iter().map(|c| c.gear).collect();
    gears.dedup();
    let per_gear: Vec<_> = gears
        .iter()
        .map(|&g| {
            let la: f64 = r.analytical.iter().filter(|c| c.gear == g).map(|c| c.loglik).sum();
            let ln: f64 = r.numerical.iter().filter(|c| c.gear == g).map(|c| c.loglik).sum();
            json!({
                "gear": g,
                "analytical_loglik": la,
                "numerical_loglik": ln,
                "loglik_gain": ln - la,
                "analytical_outside_ci": r.analytical.iter().filter(|c| c.gear == g && !c.inside_ci).count(),
                "numerical_outside_ci": r.numerical.iter().filter(|c| c.gear == g && !c.inside_ci).count(),
                "classes": r.analytical.iter().filter(|c| c.gear == g).count(),
            })
        })
        .collect();
    let an = summary(&r.analytical);
    let nu = summary(&r.numerical);
    let gain = nu["loglik"].as_f64().unwrap_or(0.0) - an["loglik"].as_f64().unwrap_or(0.0);
    let out = json!({
        "analytical": an,
        "numerical": nu,
        "per_gear": per_gear,
        "loglik_gain": gain,
        "classes": classes.len(),
        "setup": "bench J2, not moving (w2 = 0), no brake, chamber at ambient; numerical with friction losses on the gear wheel J1 (eq 30), from face contact t1",
        "class_mean": match o.mean {
            ClassMean::Uniform { points } => format!("uniform average over the class, midpoint rule with {points} points"),
            ClassMean::Midpoint => "P at the class midpoint".to_string(),
        },
        "loglik_convention": match o.clip {
            Clip::HalfTrial => "sum k ln P + (N-k) ln(1-P), P clipped to [1/(2N), 1-1/(2N)] (half a trial) so that P = 1 with a failure is finite".to_string(),
            Clip::Eps(e) => format!("sum k ln P + (N-k) ln(1-P), P clipped to [{e}, 1-{e}]"),
        },
        "delta_conf": p.stats.delta_conf,
    });
    if let Some(path) = &a.svg {
        let mut fig = Figure::new("Engagement probability: models and bench statistics");
        for &g in &gears {
            let gr = p.gear(g)?;
            let hi = classes
                .iter()
                .filter(|c| c.gear == g)
                .map(|c| c.hi_rad_s)
                .fold(0.0, f64::max);
            let xs: Vec<f64> = (0..=200).map(|k| hi * k as f64 / 200.0).collect();
            let o = dogsync_physics::numerical::Options {
                brake: false,
                ..Default::default()
            };
            let ana: Vec<(f64, f64)> = xs
                .iter()
                .map(|&x| {
                    (
                        x,
                        dogsync_physics::analytical::prob(
                            &p,
                            &gr,
                            dogsync_physics::params::Rig::Bench,
                            x,
                        ),
                    )
                })
                .collect();
            let num: Vec<(f64, f64)> = xs
                .iter()
                .map(|&x| {
                    let c = dogsync_physics::numerical::Case::at_t1(
                        gr,
                        dogsync_physics::params::Rig::Bench,
                        0.0,
                        x,
                        p.pneumatics.p_amb_pa,
                    );
                    (x, dogsync_physics::numerical::engage(&p, &c, &o).p_engage)
                })
                .collect();
            let sel: Vec<&ClassResult> = r.analytical.iter().filter(|c| c.gear == g).collect();
            let mid = |c: &ClassResult| 0.5 * (c.lo_rad_s + c.hi_rad_s);
            fig = fig.panel(
                Panel::new(
                    &format!("gear {g}, test bench"),
                    "mismatch speed at face contact [rad/s]",
                    "P",
                )
                .line("analytical", ana)
                .line("numerical (losses)", num)
                .points(
                    "measured",
                    sel.iter().map(|c| (mid(c), c.frequency)).collect(),
                )
                .points(
                    "interval low",
                    sel.iter()
                        .map(|c| (mid(c), c.frequency - c.ci_half_width))
                        .collect(),
                )
                .points(
                    "interval high",
                    sel.iter()
                        .map(|c| (mid(c), c.frequency + c.ci_half_width))
                        .collect(),
                ),
            );
        }
        fig.save(path)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "analytical: loglik {:.2}, {} of {} classes outside; numerical: loglik {:.2}, {} outside; gain {:.2}",
            out["analytical"]["loglik"].as_f64().unwrap_or(0.0),
            out["analytical"]["outside_ci"],
            classes.len(),
            out["numerical"]["loglik"].as_f64().unwrap_or(0.0),
            out["numerical"]["outside_ci"],
            gain
        );
    }
    Ok(())
}
