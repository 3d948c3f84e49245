//! Calibration of the verdicts against the null distribution of the fitted nominal model: the quantiles of
//! χ² (likelihood-ratio thresholds), the dispersion of the residuals (a quasi-likelihood scale for
//! correlated or over-dispersed residuals), and a parametric bootstrap of the whiteness statistics with the
//! recording's own noise, sampling-instant scatter and quantisation.

use super::fit::{Ctx, SegResid};
use super::locate::{whiteness, Whiteness, SIGNALS};
use super::segment::Segment;
use serde::Serialize;

/// Quantile of the standard normal distribution (Acklam's rational approximation, |error| < 1.2e-9).
pub fn normal_quantile(p: f64) -> f64 {
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let lo = 0.02425;
    if p < lo {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - lo {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -normal_quantile(1.0 - p)
    }
}

/// Upper quantile of χ²(k): the value exceeded with probability `alpha` (Wilson–Hilferty).
pub fn chi2_upper(k: usize, alpha: f64) -> f64 {
    let k = k.max(1) as f64;
    let z = normal_quantile(1.0 - alpha);
    let c = 2.0 / (9.0 * k);
    (k * (1.0 - c + z * c.sqrt()).powi(3)).max(0.0)
}

/// Lags of the long-run variance factor.
const DISPERSION_LAGS: usize = 10;

/// Dispersion of noise-normalised residuals: their variance times the long-run variance factor
/// 1 + 2 Σ (1 − l/(L+1)) ρ_l (Bartlett window, L = 10 lags), pooled over segments and signals, at least 1.
/// Under a right model with right noise it is 1; a log-likelihood difference divided by it is the
/// quasi-likelihood difference, whose null distribution is again χ²/2.
pub fn dispersion(res: &[SegResid]) -> f64 {
    let parts = dispersion_parts(res);
    let num: f64 = parts
        .iter()
        .map(|(n, v, l)| *n as f64 * v * l.max(1.0))
        .sum();
    let den: f64 = parts.iter().map(|(n, _, _)| *n as f64).sum();
    if den > 0.0 {
        (num / den).max(1.0)
    } else {
        1.0
    }
}

/// Per signal (input speed, pressure, output speed; those present): sample count, variance and long-run
/// variance factor of the noise-normalised residuals (see [`dispersion`]).
pub fn dispersion_parts(res: &[SegResid]) -> Vec<(usize, f64, f64)> {
    let mut out = Vec::new();
    for sig in 0..3 {
        let series: Vec<&[f64]> = res
            .iter()
            .map(|r| match sig {
                0 => &r.w[..],
                1 => &r.p[..],
                _ => &r.os[..],
            })
            .filter(|v| v.len() > DISPERSION_LAGS)
            .collect();
        let n: usize = series.iter().map(|s| s.len()).sum();
        if n == 0 {
            continue;
        }
        let mut c = [0.0; DISPERSION_LAGS + 1];
        for x in &series {
            for (l, cl) in c.iter_mut().enumerate() {
                *cl += (l..x.len()).map(|i| x[i] * x[i - l]).sum::<f64>();
            }
        }
        if c[0] <= 0.0 {
            continue;
        }
        let var = c[0] / n as f64;
        let lrf: f64 = 1.0
            + 2.0
                * (1..=DISPERSION_LAGS)
                    .map(|l| (1.0 - l as f64 / (DISPERSION_LAGS as f64 + 1.0)) * c[l] / c[0])
                    .sum::<f64>();
        out.push((n, var, lrf));
    }
    out
}

/// Least significant bits of the contract's signals (0.125 rpm, 0.05 kPa).
const LSB_SPEED_RAD_S: f64 = 0.125 * std::f64::consts::PI / 30.0;
const LSB_PRESSURE_PA: f64 = 50.0;
/// Bootstrap replicates of the whiteness statistics.
pub const REPLICATES: usize = 40;
/// Standard deviations above the bootstrap mean a statistic must lie to count as structure.
const CRIT_SD: f64 = 4.0;
/// Practical floor of the low-frequency ratio: twice the power in 100 ms block means that white residuals
/// carry, whatever the bootstrap says. (Null bench sessions of dogsync's own plant, whose integrator and
/// sampling differ from the model's, give 1.45–1.5 against a bootstrap mean of 1.0; recordings with a
/// countershaft ripple outside the library 7 and more.)
pub const LOW_FREQ_FLOOR: f64 = 2.0;

/// Null distribution of the whiteness statistics of one signal.
#[derive(Debug, Clone, Serialize)]
pub struct NullWhiteness {
    /// Signal name (one of [`crate::locate::SIGNALS`]).
    pub signal: &'static str,
    /// Critical Ljung–Box Q (bootstrap mean + 4 sd, at least the χ² 99 % quantile).
    pub ljung_box_crit: f64,
    /// Bootstrap mean of the Ljung–Box Q.
    pub ljung_box_mean: f64,
    /// Critical low-frequency ratio (bootstrap mean + 4 sd, at least [`LOW_FREQ_FLOOR`]).
    pub low_freq_crit: f64,
    /// Bootstrap mean of the low-frequency ratio.
    pub low_freq_mean: f64,
    /// Number of bootstrap replicates.
    pub replicates: usize,
}

fn quantise(x: f64, lsb: f64) -> f64 {
    (x / lsb).round() * lsb
}

/// Parametric bootstrap of the whiteness statistics under the fitted model: the simulated signals of the
/// residuals `res` (fitted on `segs`) re-sampled with the estimated sensor noise, the sampling-instant
/// scatter (the model's own slope times a normal time error) and the contract's quantisation, normalised
/// as the recording's residuals are.
pub fn null_whiteness(
    ctx: &Ctx,
    segs: &[Segment],
    res: &[SegResid],
    replicates: usize,
    seed: u64,
) -> Vec<NullWhiteness> {
    let mut rng = dogsync_base::rng::Rng::new(seed);
    let noise = ctx.noise;
    let mut stats: Vec<Vec<Whiteness>> = Vec::with_capacity(replicates);
    for _ in 0..replicates {
        let mut reps: Vec<SegResid> = Vec::with_capacity(segs.len());
        for (seg, r) in segs.iter().zip(res) {
            let n = seg.len();
            let mut one = |y: &[f64], sd: f64, lsb: f64, norm: &dyn Fn(usize) -> f64| -> Vec<f64> {
                (0..n)
                    .map(|k| {
                        let i = seg.i0 + k;
                        let dt = 0.01;
                        let slope = if k + 1 < n && k > 0 {
                            (y[k + 1] - y[k - 1]) / (2.0 * dt)
                        } else if k + 1 < n {
                            (y[k + 1] - y[k]) / dt
                        } else if k > 0 {
                            (y[k] - y[k - 1]) / dt
                        } else {
                            0.0
                        };
                        let ys = y[k] + sd * rng.normal() + slope * noise.jitter_s * rng.normal();
                        (quantise(ys, lsb) - y[k]) / norm(i)
                    })
                    .collect()
            };
            let w = one(&r.sim.w_is, noise.w_is, LSB_SPEED_RAD_S, &|i| ctx.sd_w(i));
            let p = match noise.p {
                Some(sp) if !r.p.is_empty() => one(&r.sim.p, sp, LSB_PRESSURE_PA, &|i| {
                    ctx.sd_p(i).unwrap_or(sp)
                }),
                _ => Vec::new(),
            };
            let os = match noise.w_os {
                Some(so) if !r.os.is_empty() => one(&r.sim.w_os, so, LSB_SPEED_RAD_S, &|_| so),
                _ => Vec::new(),
            };
            reps.push(SegResid {
                w,
                p,
                os,
                os_gap: Vec::new(),
                sim: Default::default(),
            });
        }
        stats.push(whiteness(&reps));
    }
    let mut out = Vec::new();
    for sig in SIGNALS {
        let q: Vec<f64> = stats
            .iter()
            .filter_map(|w| w.iter().find(|x| x.signal == sig))
            .map(|x| x.ljung_box_q)
            .collect();
        let lf: Vec<f64> = stats
            .iter()
            .filter_map(|w| w.iter().find(|x| x.signal == sig))
            .map(|x| x.low_freq_ratio)
            .collect();
        if q.is_empty() {
            continue;
        }
        let ms = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len().max(2) - 1) as f64)
                .sqrt();
            (m, s)
        };
        let (qm, qs) = ms(&q);
        let (lm, ls) = ms(&lf);
        let q99 = stats[0]
            .iter()
            .find(|x| x.signal == sig)
            .map(|x| x.q99)
            .unwrap_or(0.0);
        out.push(NullWhiteness {
            signal: sig,
            ljung_box_crit: (qm + CRIT_SD * qs).max(q99),
            ljung_box_mean: qm,
            low_freq_crit: (lm + CRIT_SD * ls).max(LOW_FREQ_FLOOR),
            low_freq_mean: lm,
            replicates,
        });
    }
    out
}

/// Residual structure beyond the null distribution in some signal: Ljung–Box Q and the low-frequency
/// ratio both above their critical values.
pub fn structured(w: &[Whiteness], null: &[NullWhiteness]) -> bool {
    w.iter().any(|x| {
        null.iter()
            .find(|n| n.signal == x.signal)
            .is_some_and(|n| x.ljung_box_q > n.ljung_box_crit && x.low_freq_ratio > n.low_freq_crit)
    })
}

/// Excess low-frequency structure (ratio − 1) of the worst signal, for comparing models.
pub fn excess(w: &[Whiteness]) -> f64 {
    w.iter().map(|x| x.low_freq_ratio - 1.0).fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_tables() {
        assert!((normal_quantile(0.975) - 1.959964).abs() < 1e-5);
        assert!((normal_quantile(0.001) + 3.090232).abs() < 1e-5);
        // χ²(1) 99.9 % = 10.83, χ²(2) 99 % = 9.21, χ²(20) 99 % = 37.57
        assert!(
            (chi2_upper(1, 0.001) - 10.83).abs() < 0.35,
            "{}",
            chi2_upper(1, 0.001)
        );
        assert!((chi2_upper(2, 0.01) - 9.21).abs() < 0.15);
        assert!((chi2_upper(20, 0.01) - 37.57).abs() < 0.2);
    }

    #[test]
    fn dispersion_is_one_for_white_noise_and_larger_for_a_random_walk_component() {
        let mut rng = dogsync_base::rng::Rng::new(9);
        let white: Vec<f64> = (0..5000).map(|_| rng.normal()).collect();
        let r = SegResid {
            w: white.clone(),
            ..Default::default()
        };
        let d = dispersion(&[r]);
        assert!((d - 1.0).abs() < 0.1, "{d}");
        // AR(1) with ρ = 0.5: long-run factor (1 + ρ)/(1 − ρ) = 3, minus the window's taper
        let mut x = 0.0;
        let ar: Vec<f64> = white
            .iter()
            .map(|e| {
                x = 0.5 * x + e * (0.75f64).sqrt();
                x
            })
            .collect();
        let d = dispersion(&[SegResid {
            w: ar,
            ..Default::default()
        }]);
        assert!((2.2..3.2).contains(&d), "{d}");
    }
}
