//! `dogsync prob`: engagement probability of one case with the analytical (eq 24) or numerical
//! (eq 30–45) model; `--json` prints `{"P": …, …}`.

use anyhow::{bail, Context};
use dogsync_physics::numerical::{self, Case, Duty, Options, Start};
use dogsync_physics::params::{rpm_to_rad_s, Params, Rig};
use dogsync_physics::{analytical, reference};
use serde_json::json;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Model {
    Analytical,
    Numerical,
    /// The thesis formulation (sigmoid sgn, spring-damper ODE) integrated at tight tolerance (slow).
    Reference,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long, value_enum)]
    pub model: Model,
    /// Gear 1..=12.
    #[arg(long)]
    pub gear: u8,
    #[arg(long, value_enum)]
    pub rig: Rig,
    /// Mismatch speed Δω = ω1 − ω2 at the start (rad/s) (at face contact for --start t1).
    #[arg(long, allow_hyphen_values = true)]
    pub dw: f64,
    /// Initial brake chamber pressure [Pa, absolute]; default ambient. Numerical model only.
    #[arg(long)]
    pub p: Option<f64>,
    /// Input shaft speed after the shift ω_is,4 [rpm]: sets ω2 = ω_is,4/(i_sp i_ma) (eq 46).
    #[arg(long = "w-is4-rpm", default_value_t = 0.0)]
    pub w_is4_rpm: f64,
    /// Start at t0 (free fly first) or t1 (face contact).
    #[arg(long, value_enum, default_value = "t1")]
    pub start: Start,
    /// Solenoid duty during the simulation (0 exhaust … 1 load).
    #[arg(long, default_value_t = 0.0)]
    pub u: f64,
    /// Switch off the countershaft friction loss (eq 37).
    #[arg(long)]
    pub no_losses: bool,
    /// Switch off the countershaft brake torque (eq 38).
    #[arg(long)]
    pub no_brake: bool,
    /// Parameter file (default: the embedded config/gearbox.toml).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Write the time series (numerical model) as CSV here.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

/// Load the parameter file, or the embedded thesis parameters.
pub fn load_params(path: Option<&Path>) -> anyhow::Result<Params> {
    match path {
        Some(p) => Ok(Params::load(p)?),
        None => Ok(Params::thesis()),
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let p = load_params(a.params.as_deref())?;
    let g = p.gear(a.gear)?;
    if !a.dw.is_finite() {
        bail!("--dw {} is not a finite mismatch speed", a.dw);
    }
    dogsync_physics::map::check_ranges(&[a.dw], a.w_is4_rpm)
        .map_err(|e| anyhow::anyhow!("--dw/--w-is4-rpm: {e}"))?;
    if let Some(pp) = a.p {
        let (lo, hi) = (0.5 * p.pneumatics.p_amb_pa, 2.0 * p.pneumatics.p_sup_pa);
        if !(lo..=hi).contains(&pp) {
            bail!("--p {pp}: outside the physical range {lo}..{hi} Pa (half ambient to twice the supply pressure)");
        }
    }
    let w2 = rpm_to_rad_s(a.w_is4_rpm) / (g.i_sp * g.i_ma);
    let p0 = a.p.unwrap_or(p.pneumatics.p_amb_pa);
    let pmin = analytical::p_min(&p);
    let mut out = json!({
        "model": format!("{:?}", a.model).to_lowercase(),
        "gear": a.gear,
        "rig": a.rig,
        "dw_rad_s": a.dw,
        "P_min": pmin,
        "dw_opt_rad_s": analytical::dw_opt(&p, &g, a.rig),
    });
    match a.model {
        Model::Analytical => {
            if a.start == Start::T0 {
                bail!("--start t0: the analytical model starts at face contact (t1); use --model numerical");
            }
            if a.p.is_some() || a.w_is4_rpm != 0.0 {
                tracing::warn!("the analytical model has no brake and no losses: --p and --w-is4-rpm are ignored");
            }
            let pr = analytical::prob(&p, &g, a.rig, a.dw);
            out["P"] = json!(pr);
            out["dw2_rad_s"] = json!(analytical::dw_after_impact(&p, &g, a.rig, a.dw));
            out["dphi_max_rad"] = json!(analytical::dphi_max(&p, &g, a.rig, a.dw));
        }
        Model::Numerical | Model::Reference => {
            let o = Options {
                losses: !a.no_losses,
                brake: !a.no_brake,
                ..Options::default()
            };
            let c = Case {
                gear: g,
                rig: a.rig,
                w2_rad_s: w2,
                start: a.start,
                dw0_rad_s: a.dw,
                p0_pa: p0,
                duty: Duty::Const(a.u),
            };
            c.validate(&p, &o).context("invalid case")?;
            out["p_pa"] = json!(p0);
            out["w_is4_rpm"] = json!(a.w_is4_rpm);
            out["w2_rad_s"] = json!(w2);
            out["start"] = json!(a.start);
            out["u"] = json!(a.u);
            out["losses"] = json!(o.losses);
            out["brake"] = json!(o.brake);
            if a.model == Model::Reference {
                let r = reference::engage(&p, &c, &o, 1e-9);
                out["P"] = json!(r.p_engage);
                out["dw1_rad_s"] = json!(r.dw1_rad_s);
                out["p1_pa"] = json!(r.p1_pa);
                out["dphi_max_rad"] = json!(r.dphi_max_rad);
                out["steps"] = json!(r.steps.0);
            } else {
                let (r, tr) = numerical::engage_trace(&p, &c, &o);
                out["P"] = json!(r.p_engage);
                out["dw1_rad_s"] = json!(r.dw1_rad_s);
                out["p1_pa"] = json!(r.p1_pa);
                out["dphi_max_rad"] = json!(r.dphi_max_rad);
                out["t_stop_s"] = json!(r.t_stop_s);
                out["stop"] = json!(r.stop);
                out["events"] = json!(r.events);
                if let Some(path) = &a.trace {
                    let mut s = String::from("t_s,w1_rad_s,w2_rad_s,p_pa,f_contact_n,dtheta_rad\n");
                    for k in 0..tr.t_s.len() {
                        s.push_str(&format!(
                            "{},{},{},{},{},{}\n",
                            tr.t_s[k],
                            tr.w1_rad_s[k],
                            tr.w2_rad_s[k],
                            tr.p_pa[k],
                            tr.f_contact_n[k],
                            tr.dtheta_rad[k]
                        ));
                    }
                    std::fs::write(path, s)
                        .with_context(|| format!("cannot write {}", path.display()))?;
                    out["trace"] = json!(path.display().to_string());
                }
            }
        }
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "P = {:.4} ({} model, gear {}, {:?}, dw = {} rad/s)",
            out["P"].as_f64().unwrap_or(f64::NAN),
            out["model"].as_str().unwrap_or(""),
            a.gear,
            a.rig,
            a.dw
        );
    }
    Ok(())
}
