//! Statistics mode (`diagnose --stats FILE`): engagement statistics (thesis Tables 9–11) against the
//! analytical model as the nominal one; locate the classes outside their confidence interval, test the
//! `friction_loss` effect (the numerical model with the countershaft losses a + b ω_cs), fit a and b from
//! the statistics alone where the likelihood allows it, and report the log-likelihood gain.
//!
//! Reuses `physics::engagement_stats` (class means, intervals, binomial log-likelihood) and the numerical model.

use super::DiagnoseError;
use dogsync_physics::analytical;
use dogsync_physics::engagement_stats::{evaluate, load_csv, Class, ClassResult};
use dogsync_physics::numerical::{self, Case, Options};
use dogsync_physics::params::{Params, Rig};
use rayon::prelude::*;
use serde_json::{json, Value};
use std::path::Path;

/// Points per class for the class means while fitting (the report uses the physics default).
const FIT_POINTS: usize = 40;

fn numerical_results(p: &Params, classes: &[Class], points: usize) -> Vec<ClassResult> {
    let o = Options {
        brake: false,
        ..Options::default()
    };
    classes
        .par_iter()
        .map(|c| {
            let g = p.gear(c.gear).expect("gear checked");
            evaluate(c, p.stats.delta_conf, points, |dw| {
                let case = Case::at_t1(g, Rig::Bench, 0.0, dw, p.pneumatics.p_amb_pa);
                numerical::engage(p, &case, &o).p_engage
            })
        })
        .collect()
}

fn loglik(v: &[ClassResult]) -> f64 {
    v.iter().map(|c| c.loglik).sum()
}

fn with_losses(p: &Params, a: f64, b: f64) -> Params {
    let mut q = p.clone();
    q.losses.a_nm = a.max(0.0);
    q.losses.b_nms_rad = b.max(0.0);
    q
}

/// Golden-section maximum of f on [lo, hi].
fn golden_max(mut lo: f64, mut hi: f64, iters: usize, f: impl Fn(f64) -> f64) -> (f64, f64) {
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let mut x1 = hi - r * (hi - lo);
    let mut x2 = lo + r * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..iters {
        if f1 > f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - r * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + r * (hi - lo);
            f2 = f(x2);
        }
    }
    if f1 > f2 {
        (x1, f1)
    } else {
        (x2, f2)
    }
}

/// Diagnose engagement statistics.
pub fn diagnose_stats(file: &Path, p: &Params) -> Result<Value, DiagnoseError> {
    let t0 = std::time::Instant::now();
    let classes = load_csv(file)?;
    for c in &classes {
        p.gear(c.gear).map_err(|reason| DiagnoseError::StatsGear {
            file: file.to_path_buf(),
            reason,
        })?;
    }
    let delta = p.stats.delta_conf;
    let points = dogsync_physics::engagement_stats::POINTS_PER_CLASS;
    // nominal: the analytical model (no losses)
    let ana: Vec<ClassResult> = classes
        .iter()
        .map(|c| {
            let g = p.gear(c.gear).expect("gear checked");
            evaluate(c, delta, points, |dw| {
                analytical::prob(p, &g, Rig::Bench, dw)
            })
        })
        .collect();
    let located: Vec<Value> = ana
        .iter()
        .filter(|c| !c.inside_ci)
        .map(|c| {
            json!({
                "gear": c.gear, "class_rad_s": [c.lo_rad_s, c.hi_rad_s],
                "frequency": c.frequency, "p_model": c.p_model, "ci_half_width": c.ci_half_width,
                "excess": (c.p_model - c.frequency).abs() - c.ci_half_width,
            })
        })
        .collect();
    // friction_loss with the configured (bench-identified) a, b
    let num = numerical_results(p, &classes, points);
    let (l_ana, l_num) = (loglik(&ana), loglik(&num));
    let fixed: Vec<Value> = ana
        .iter()
        .zip(&num)
        .filter(|(a, n)| !a.inside_ci && n.inside_ci)
        .map(|(a, _)| json!({"gear": a.gear, "class_rad_s": [a.lo_rad_s, a.hi_rad_s]}))
        .collect();
    let still_out: Vec<Value> = num
        .iter()
        .filter(|c| !c.inside_ci)
        .map(|c| json!({"gear": c.gear, "class_rad_s": [c.lo_rad_s, c.hi_rad_s]}))
        .collect();
    let per_gear: Vec<Value> = {
        let mut gears: Vec<u8> = classes.iter().map(|c| c.gear).collect();
        gears.dedup();
        gears
            .iter()
            .map(|&g| {
                let la: f64 = ana.iter().filter(|c| c.gear == g).map(|c| c.loglik).sum();
                let ln: f64 = num.iter().filter(|c| c.gear == g).map(|c| c.loglik).sum();
                json!({"gear": g, "loglik_gain": ln - la})
            })
            .collect()
    };

    // fit a (b at its configured value) from the statistics alone, then judge b by the curvature
    let ll_ab = |a: f64, b: f64| {
        loglik(&numerical_results(
            &with_losses(p, a, b),
            &classes,
            FIT_POINTS,
        ))
    };
    let b0 = p.losses.b_nms_rad;
    let (a_hat, l_hat) = golden_max(0.0, 4.0 * p.losses.a_nm.max(1.0), 14, |a| ll_ab(a, b0));
    let ha = 0.05 * a_hat.max(0.5);
    let hb = 0.5 * b0.max(0.02);
    let (lap, lam) = (ll_ab(a_hat + ha, b0), ll_ab((a_hat - ha).max(0.0), b0));
    let (lbp, lbm) = (ll_ab(a_hat, b0 + hb), ll_ab(a_hat, (b0 - hb).max(0.0)));
    let lab = ll_ab(a_hat + ha, b0 + hb);
    let d2a = (lap - 2.0 * l_hat + lam) / (ha * ha);
    let d2b = (lbp - 2.0 * l_hat + lbm) / (hb * hb);
    let dab = (lab - lap - lbp + l_hat) / (ha * hb);
    // observed information matrix I = −H; standard errors from its inverse
    let (i11, i22, i12) = (-d2a, -d2b, -dab);
    let det = i11 * i22 - i12 * i12;
    let se_a_joint = if det > 0.0 {
        (i22 / det).sqrt()
    } else {
        f64::INFINITY
    };
    let se_b_joint = if det > 0.0 {
        (i11 / det).sqrt()
    } else {
        f64::INFINITY
    };
    let se_a_cond = if i11 > 0.0 {
        (1.0 / i11).sqrt()
    } else {
        f64::INFINITY
    };
    let a_identifiable = se_a_cond.is_finite() && se_a_cond < 0.5 * a_hat.abs().max(1e-9);
    let b_identifiable = se_b_joint.is_finite() && se_b_joint < 0.5 * b0;
    let accepted = l_num - l_ana > 12.0 && !fixed.is_empty();

    let verdict = if accepted {
        "effect"
    } else if located.is_empty() {
        "none"
    } else {
        "unexplained"
    };
    let explanation = format!(
        "The analytical model leaves {} of {} classes outside their confidence interval ({}). {}",
        located.len(),
        classes.len(),
        ana.iter()
            .filter(|c| !c.inside_ci)
            .map(|c| format!("gear {} {:.2}–{:.2} rad/s", c.gear, c.lo_rad_s, c.hi_rad_s))
            .collect::<Vec<_>>()
            .join(", "),
        if accepted {
            format!(
                "Explained by friction_loss: the numerical model with the countershaft losses a = {:.3} N m, b = {:.4} N m s/rad raises the binomial log-likelihood by {:.1} and brings {} of them inside ({} outside remain). From the statistics alone a = {:.2} ± {:.2} N m (b held at {:.4}); b is {}identifiable from these data{}.",
                p.losses.a_nm,
                p.losses.b_nms_rad,
                l_num - l_ana,
                fixed.len(),
                still_out.len(),
                a_hat,
                se_a_cond,
                b0,
                if b_identifiable { "" } else { "not " },
                if b_identifiable {
                    String::new()
                } else {
                    format!(" (the mismatch speeds are small, so b·ω_cs is a fraction of a: joint standard error of b {:.2} vs b = {:.4})", se_b_joint, b0)
                }
            )
        } else {
            "No candidate explains them.".to_string()
        }
    );
    let effects = if accepted {
        vec![json!({
            "id": "friction_loss",
            "params": {"a_nm": p.losses.a_nm, "b_nms": p.losses.b_nms_rad},
            "loglik_gain": l_num - l_ana,
            "heldout_rmse_before": Value::Null,
            "heldout_rmse_after": Value::Null,
            "classes_fixed": fixed,
            "outside_ci_after": still_out,
            "fitted_from_statistics": {
                "a_nm": a_hat, "a_se": se_a_cond, "a_se_joint": se_a_joint,
                "b_nms_held": b0, "b_se_joint": se_b_joint,
                "a_identifiable": a_identifiable, "b_identifiable": b_identifiable,
                "loglik": l_hat, "points_per_class": FIT_POINTS,
            },
            "physics": super::effects::by_id("friction_loss").map(|e| e.physics),
        })]
    } else {
        vec![]
    };
    Ok(json!({
        "verdict": verdict,
        "effects": effects,
        "located": located,
        "explanation": explanation,
        "analytical": {"loglik": l_ana, "outside_ci": located.len()},
        "numerical": {"loglik": l_num, "outside_ci": still_out.len()},
        "loglik_gain": l_num - l_ana,
        "classes_fixed": fixed.len(),
        "per_gear": per_gear,
        "classes": classes.len(),
        "seconds": t0.elapsed().as_secs_f64(),
    }))
}
