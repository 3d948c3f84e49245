//! Identification of the thesis' unknown parameters from a bench recording (Section 2.3.2, eq 49–56),
//! then refined by fitting the full model to the time series.

use super::effects::nominal_fields;
use super::fit::{estimate_jitter, estimate_noise, fit, Ctx, FitResult, Noise};
use super::segment::{segments, Segment};
use super::simulate::{simulate, ModelConsts, ModelParams};
use super::{DiagnoseError, IdentifyError, Recording};
use dogsync_physics::params::Params;
use rayon::prelude::*;
use serde::Serialize;

/// An estimate with its standard error.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Est {
    /// The estimate (physical units).
    pub value: f64,
    /// Its standard error.
    pub se: f64,
    /// Number of observations behind it.
    pub n: usize,
}

/// Direct estimates of eq 49–56.
#[derive(Debug, Clone, Serialize)]
pub struct Direct {
    /// a, b from the coast-down regression (49–52).
    pub a: Est,
    /// b from the coast-down regression (49–52).
    pub b: Est,
    /// c_csb, mean of (54).
    pub c_csb: Est,
    /// Effective cross-sections, means of (55), (56); None without a pressure sensor.
    pub a_load: Option<Est>,
    /// Effective exhaust cross-section, mean of (56).
    pub a_exh: Option<Est>,
    /// Whether c_csb used the measured pressure or the nominal chamber model's.
    pub pressure_source: &'static str,
}

/// The result of `identify`.
#[derive(Debug, Clone)]
pub struct Identified {
    /// Constants of the model.
    pub consts: ModelConsts,
    /// The modelled stretches.
    pub segments: Vec<Segment>,
    /// Sensor noise levels estimated from the recording.
    pub noise: Noise,
    /// The direct estimates (eq 49–56).
    pub direct: Direct,
    /// The simulation fit started from the direct estimates.
    pub refined: FitResult,
    /// 95 % intervals of the five nominal parameters (profile likelihood where the standard error is large).
    pub intervals: Vec<ParamInterval>,
}

/// A nominal parameter with its 95 % interval, and whether the recording determines it.
#[derive(Debug, Clone, Serialize)]
pub struct ParamInterval {
    /// Parameter name, as in the JSON output.
    pub name: &'static str,
    /// Identified value.
    pub value: f64,
    /// Standard error from the curvature at the optimum.
    pub se: f64,
    /// 95 % interval; an end is None when the likelihood does not rise enough before the search limit
    /// (the recording does not bound the parameter on that side).
    pub lo: Option<f64>,
    /// Upper end of the interval, if the recording bounds it.
    pub hi: Option<f64>,
    /// True when both ends exist and the half-width is at most half the value.
    pub determined: bool,
    /// "curvature" (Wald, ±1.96 standard errors) or "profile likelihood".
    pub method: &'static str,
    /// The value in the parameter file the diagnosis started from.
    pub configured: f64,
}

/// Relative standard error below which the curvature interval is used (the likelihood is quadratic there).
const WALD_REL: f64 = 0.03;
/// χ²(1) 95 % quantile.
const CHI2_1_95: f64 = 3.841;

/// 95 % intervals of the nominal parameters of a fit: ±1.96 standard errors where they are small, else the
/// profile likelihood (the parameter stepped away from its estimate with the other free parameters refitted,
/// until the normalised SSE rose by 3.84 times the residual variance), searched out to a factor of 4 from
/// the estimate and the parameter's bounds.
pub fn nominal_intervals(
    ctx: &Ctx,
    segs: &[Segment],
    fr: &FitResult,
    configured: &ModelParams,
) -> Vec<ParamInterval> {
    let dof = (fr.n as f64 - fr.free.len() as f64).max(1.0);
    let s2 = (fr.sse / dof).max(1.0);
    let target = CHI2_1_95 * s2;
    let fields = nominal_fields();
    let out: Vec<ParamInterval> = fields
        .par_iter()
        .map(|&f| {
            let v = f.get(&fr.params);
            let se = fr
                .free
                .iter()
                .position(|x| *x == f)
                .map(|k| fr.se[k])
                .unwrap_or(f64::NAN);
            let (_, lo_b, hi_b) = f.scale_bounds();
            let rel = se / v.abs().max(1e-300);
            let (lo, hi, method) = if se.is_finite() && rel < WALD_REL {
                (
                    Some((v - 1.96 * se).max(lo_b)),
                    Some((v + 1.96 * se).min(hi_b)),
                    "curvature",
                )
            } else {
                let others: Vec<_> = fr.free.iter().copied().filter(|x| *x != f).collect();
                let delta = |x: f64| -> f64 {
                    let mut m = fr.params.clone();
                    f.set(&mut m, x);
                    let r = fit(ctx, segs, &m, &others, 8);
                    r.sse - fr.sse
                };
                let side = |dir: f64| -> Option<f64> {
                    let limit = if dir > 0.0 {
                        (4.0 * v).min(hi_b)
                    } else {
                        (v / 4.0).max(lo_b)
                    };
                    let mut d = if se.is_finite() {
                        (1.96 * se).max(0.05 * v.abs())
                    } else {
                        0.25 * v.abs()
                    };
                    let (mut d_in, mut f_in) = (0.0f64, 0.0f64);
                    for _ in 0..6 {
                        let x = v + dir * d;
                        let x_c = if dir > 0.0 {
                            x.min(limit)
                        } else {
                            x.max(limit)
                        };
                        let dd = (x_c - v).abs();
                        let fx = delta(x_c);
                        if fx >= target {
                            // between d_in (below target) and dd: interpolate on √Δ (linear for a
                            // quadratic likelihood)
                            let (a, b) = (f_in.max(0.0).sqrt(), fx.sqrt());
                            let t = ((target.sqrt() - a) / (b - a).max(1e-12)).clamp(0.0, 1.0);
                            return Some(v + dir * (d_in + t * (dd - d_in)));
                        }
                        if dd >= (limit - v).abs() * (1.0 - 1e-9) {
                            return None;
                        }
                        d_in = dd;
                        f_in = fx;
                        // step to where a quadratic through the origin would reach the target
                        let grow = if fx > 0.0 {
                            (target / fx).sqrt().clamp(1.3, 3.0)
                        } else {
                            3.0
                        };
                        d = dd * grow;
                    }
                    None
                };
                (side(-1.0), side(1.0), "profile likelihood")
            };
            let determined = match (lo, hi) {
                (Some(l), Some(h)) => (h - l) / 2.0 <= 0.5 * v.abs(),
                _ => false,
            };
            ParamInterval {
                name: f.json_name(),
                value: v,
                se,
                lo,
                hi,
                determined,
                method,
                configured: f.get(configured),
            }
        })
        .collect();
    out
}

/// Slope of a local least-squares line through samples i−w..=i+w.
fn local_slope(t: &[f64], x: &[f64], i: usize, w: usize) -> f64 {
    let (a, b) = (i - w, i + w);
    let n = (b - a + 1) as f64;
    let tm = t[a..=b].iter().sum::<f64>() / n;
    let xm = x[a..=b].iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for k in a..=b {
        sxy += (t[k] - tm) * (x[k] - xm);
        sxx += (t[k] - tm).powi(2);
    }
    sxy / sxx
}

fn mean_se(v: &[f64]) -> Est {
    let n = v.len();
    if n == 0 {
        return Est {
            value: f64::NAN,
            se: f64::NAN,
            n,
        };
    }
    let m = v.iter().sum::<f64>() / n as f64;
    let var = if n > 1 {
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        f64::NAN
    };
    Est {
        value: m,
        se: (var / n as f64).sqrt(),
        n,
    }
}

/// The direct procedure of eq 49–56.
pub fn direct(
    rec: &Recording,
    c: &ModelConsts,
    segs: &[Segment],
    nominal: &ModelParams,
) -> Result<Direct, DiagnoseError> {
    let ctx = super::segment::duty_context(rec);
    let w_cs: Vec<f64> = rec.w_is.iter().map(|w| w / c.i_sp).collect();
    let p_amb = c.pn.p_amb_pa;
    // (49)–(52): coast-down, chamber at ambient for a while, countershaft turning
    let wc = 5usize;
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for s in segs {
        if s.len() < 2 * wc + 1 {
            continue;
        }
        for i in s.i0 + wc..s.i1 - wc {
            let quiet = (i - wc..=i + wc).all(|k| ctx[k].0 == 0.0 && ctx[k].1 > 0.8);
            let turning = (i - wc..=i + wc).all(|k| w_cs[k] > 3.0);
            let ambient = match &rec.p {
                Some(p) => (i - wc..=i + wc).all(|k| p[k] - p_amb < 3e3),
                None => true,
            };
            if quiet && turning && ambient {
                xs.push(w_cs[i]);
                ys.push(-c.j * local_slope(&rec.t, &w_cs, i, wc));
            }
        }
    }
    if xs.len() < 20 {
        return Err(IdentifyError::TooFewSamples {
            what: "coast-down samples with the chamber at ambient",
            found: xs.len(),
            need: 20,
        }
        .into());
    }
    let n = xs.len() as f64;
    let xm = xs.iter().sum::<f64>() / n;
    let ym = ys.iter().sum::<f64>() / n;
    let sxx: f64 = xs.iter().map(|x| (x - xm).powi(2)).sum();
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - xm) * (y - ym)).sum();
    let b = sxy / sxx;
    let a = ym - b * xm;
    let s2 = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| (y - a - b * x).powi(2))
        .sum::<f64>()
        / (n - 2.0);
    // samples overlap in their derivative windows: the effective count is about n / (2 wc + 1)
    let infl = (2 * wc + 1) as f64;
    let se_b = (s2 / sxx * infl).sqrt();
    let se_a = (s2 * infl * (1.0 / n + xm * xm / sxx)).sqrt();

    // (53)–(54): brake pulses
    let (p_series, source): (Vec<f64>, &'static str) = match &rec.p {
        Some(p) => (p.clone(), "measured"),
        None => {
            let mut v = vec![p_amb; rec.len()];
            for s in segs {
                let sim = simulate(c, nominal, rec, s);
                v[s.i0..s.i1].copy_from_slice(&sim.p_true);
            }
            (v, "nominal chamber model")
        }
    };
    let wb = 2usize;
    let mut cs = Vec::new();
    for s in segs {
        if s.len() < 2 * wb + 1 {
            continue;
        }
        for i in s.i0 + wb..s.i1 - wb {
            let dp = p_series[i] - p_amb;
            let turning = (i - wb..=i + wb).all(|k| w_cs[k] > 5.0);
            if dp > 1.0e5 && turning {
                let dw = local_slope(&rec.t, &w_cs, i, wb);
                cs.push((-c.j * dw - (a + b * w_cs[i])) / dp);
            }
        }
    }
    if cs.len() < 5 {
        return Err(IdentifyError::TooFewSamples {
            what: "brake-pulse samples above 1 bar gauge",
            found: cs.len(),
            need: 5,
        }
        .into());
    }
    let c_csb = mean_se(&cs);

    // (55)–(56): chamber load and exhaust, with a sensor
    let (a_load, a_exh) = match &rec.p {
        Some(p) => {
            let pn = &c.pn;
            let k = pn.r_gas_j_kgk * pn.t_sup_k / pn.v_csb_m3;
            let (mut al, mut ae) = (Vec::new(), Vec::new());
            for s in segs {
                for i in s.i0 + 1..s.i1 - 1 {
                    let dpdt = (p[i + 1] - p[i - 1]) / (rec.t[i + 1] - rec.t[i - 1]);
                    let all_load = (i - 1..=i + 1).all(|j| ctx[j].0 >= 1.0);
                    let all_exh = (i - 1..=i + 1).all(|j| ctx[j].0 == 0.0 && ctx[j].1 < 0.6);
                    if all_load && p[i] > p_amb + 2e4 && p[i] < 0.8 * pn.p_sup_pa {
                        al.push(dpdt / (k * pn.p_sup_pa * c.psi(p[i] / pn.p_sup_pa)));
                    }
                    if all_exh && p[i] > p_amb + 5e4 {
                        ae.push(-dpdt / (k * p[i] * c.psi(p_amb / p[i])));
                    }
                }
            }
            (
                (al.len() >= 3).then(|| mean_se(&al)),
                (ae.len() >= 3).then(|| mean_se(&ae)),
            )
        }
        None => (None, None),
    };
    Ok(Direct {
        a: Est {
            value: a,
            se: se_a,
            n: xs.len(),
        },
        b: Est {
            value: b,
            se: se_b,
            n: xs.len(),
        },
        c_csb,
        a_load,
        a_exh,
        pressure_source: source,
    })
}

/// Identify from a bench recording: segmentation, noise, direct estimates, refinement on all segments.
pub fn identify(rec: &Recording, p: &Params) -> Result<Identified, DiagnoseError> {
    identify_rig(rec, p, dogsync_physics::params::Rig::Bench)
}

/// Identify from a recording made on `rig` (bench or vehicle: the output-side inertia).
pub fn identify_rig(
    rec: &Recording,
    p: &Params,
    rig: dogsync_physics::params::Rig,
) -> Result<Identified, DiagnoseError> {
    let consts = ModelConsts::for_rig(p, rec.split_high.unwrap_or(false), rig);
    let segs = segments(rec, p.dog.t_fly_s);
    if segs.is_empty() {
        return Err(DiagnoseError::NoSegments);
    }
    let noise = estimate_noise(rec, &segs);
    let nominal = ModelParams::nominal(p);
    // Recorded synchronizations are short (clutch open → face contact) and rarely coast with the chamber
    // at ambient for long: when the direct procedure has too little to work on, the time-series fit
    // starts from the configured parameters instead (and says so).
    let d = match direct(rec, &consts, &segs, &nominal) {
        Ok(d) => d,
        Err(DiagnoseError::Identify(why)) => {
            tracing::info!(reason = %why, "The direct eq 49-56 estimates are not available; the fit starts from the configured parameters.");
            let cfg = |v: f64| Est {
                value: v,
                se: f64::NAN,
                n: 0,
            };
            Direct {
                a: cfg(nominal.a),
                b: cfg(nominal.b),
                c_csb: cfg(nominal.c_csb),
                a_load: None,
                a_exh: None,
                pressure_source:
                    "not estimated (too few stretches for eq 49-56): configured values",
            }
        }
        Err(e) => return Err(e),
    };
    let mut start = nominal.clone();
    start.a = d.a.value.max(0.0);
    start.b = d.b.value.max(0.0);
    start.c_csb = d.c_csb.value.max(1e-7);
    if let Some(e) = d.a_load {
        if e.value.is_finite() && e.value > 0.0 {
            start.a_load = e.value;
        }
    }
    if let Some(e) = d.a_exh {
        if e.value.is_finite() && e.value > 0.0 {
            start.a_exh = e.value;
        }
    }
    let ctx = Ctx::new(rec, &consts, noise).with_segments(&segs);
    let free = nominal_fields();
    let first = fit(&ctx, &segs, &start, &free, 30);
    // the sampling jitter from the first fit's residuals, then the fit again with every residual
    // weighted by its own standard deviation
    let noise = Noise {
        jitter_s: estimate_jitter(&ctx, &first.params, &segs),
        ..noise
    };
    let ctx = ctx.with_noise(noise);
    let refined = fit(&ctx, &segs, &first.params, &free, 30);
    let intervals = nominal_intervals(&ctx, &segs, &refined, &nominal);
    for iv in intervals.iter().filter(|iv| !iv.determined) {
        tracing::info!(parameter = iv.name, value = iv.value, lo = ?iv.lo, hi = ?iv.hi, "The recording does not determine this nominal parameter; its interval is reported.");
    }
    Ok(Identified {
        consts,
        segments: segs,
        noise,
        direct: d,
        refined,
        intervals,
    })
}
