//! Locating a misfit: which signal, which phase, which segments and times; residual whiteness and the
//! cross-correlation with the duty that reveals unmodelled delays.

use super::fit::{chi2_q99, ljung_box, SegResid};
use super::segment::{Phase, Segment};
use super::Recording;
use serde::Serialize;
use std::collections::BTreeMap;

/// A stretch where the residual exceeds the sensor noise.
#[derive(Debug, Clone, Serialize)]
pub struct Located {
    /// "input_shaft_speed", "chamber_pressure" or "output_shaft_speed".
    pub signal: &'static str,
    /// Phase of the samples ([`crate::segment::Phase::name`]).
    pub phase: &'static str,
    /// RMS of the residual in units of the sensor noise (1 = noise only).
    pub rms_ratio: f64,
    /// Mean residual (measured − model) in units of the noise.
    pub mean_ratio: f64,
    /// Number of samples in the phase.
    pub samples: usize,
    /// Segment numbers (0-based, in time order) where this phase misfits most.
    pub segments: Vec<usize>,
    /// Time windows [start, end] in s from the start of the recording with the largest misfit.
    pub times_s: Vec<[f64; 2]>,
}

/// Residual whiteness of one signal.
#[derive(Debug, Clone, Serialize)]
pub struct Whiteness {
    /// Signal name (one of [`SIGNALS`]).
    pub signal: &'static str,
    /// Ljung–Box statistic over lags 1..=20, pooled over segments.
    pub ljung_box_q: f64,
    /// Its 99 % quantile under white residuals.
    pub q99: f64,
    /// Whether Q is below its 99 % quantile.
    pub white: bool,
    /// Lag-1 autocorrelation.
    pub lag1: f64,
    /// RMS of the residual in units of the sensor noise.
    pub rms_ratio: f64,
    /// Power of the residual's 100 ms block means (times the block length) over the residual's power: 1 for
    /// white residuals, larger when slow structure is left (a drift, a periodic or stick-slip disturbance).
    pub low_freq_ratio: f64,
}

/// Samples per block of [`Whiteness::low_freq_ratio`].
const BLOCK: usize = 10;

fn low_freq_ratio(series: &[Vec<f64>]) -> f64 {
    let (mut pb, mut nb, mut p, mut n) = (0.0, 0usize, 0.0, 0usize);
    for x in series {
        for b in x.chunks_exact(BLOCK) {
            let m = b.iter().sum::<f64>() / BLOCK as f64;
            pb += BLOCK as f64 * m * m;
            nb += 1;
            p += b.iter().map(|v| v * v).sum::<f64>();
            n += BLOCK;
        }
    }
    if nb == 0 || p <= 0.0 {
        return 1.0;
    }
    (pb / nb as f64) / (p / n as f64)
}

/// Cross-correlation of a residual with the duty changes.
#[derive(Debug, Clone, Serialize)]
pub struct DutyXcorr {
    /// Signal name (one of [`SIGNALS`]).
    pub signal: &'static str,
    /// Lag of the largest |correlation| of the residual with duty changes (0…200 ms).
    pub peak_lag_s: f64,
    /// That largest correlation.
    pub peak_corr: f64,
    /// |corr| significant against 3/sqrt(n).
    pub significant: bool,
    /// Delay of the measured signal's rate behind the model's (sub-sample, by correlating rates).
    pub delay_estimate_s: f64,
}

/// The residual signals, in report order.
pub const SIGNALS: [&str; 3] = [
    "input_shaft_speed",
    "chamber_pressure",
    "output_shaft_speed",
];

fn sig_res(r: &SegResid, s: usize) -> &[f64] {
    match s {
        0 => &r.w,
        1 => &r.p,
        _ => &r.os,
    }
}

/// Misfit by (signal, phase), strongest first; only entries clearly above the noise.
pub fn locate(
    rec: &Recording,
    segs: &[Segment],
    res: &[SegResid],
    phases: &[Phase],
) -> Vec<Located> {
    // (signal, phase) -> (sum r², sum r, n, per segment excess, sample indices with |r| > 2)
    type Acc = (f64, f64, usize, BTreeMap<usize, f64>, Vec<(usize, f64)>);
    let mut acc: BTreeMap<(usize, Phase), Acc> = BTreeMap::new();
    for (si, (seg, r)) in segs.iter().zip(res).enumerate() {
        for sig in 0..3 {
            let v = sig_res(r, sig);
            if v.is_empty() {
                continue;
            }
            for (k, x) in v.iter().enumerate() {
                let i = seg.i0 + k;
                let e = acc.entry((sig, phases[i])).or_default();
                e.0 += x * x;
                e.1 += x;
                e.2 += 1;
                *e.3.entry(si).or_default() += x * x - 1.0;
                e.4.push((i, x * x));
            }
        }
    }
    let mut out: Vec<(f64, Located)> = Vec::new();
    for ((sig, ph), (s2, s1, n, per_seg, mut pts)) in acc {
        if n < 10 {
            continue;
        }
        let rms = (s2 / n as f64).sqrt();
        let mean = s1 / n as f64;
        let excess = s2 - n as f64;
        // clearly above noise: RMS 15 % over it and an excess that noise would not give (≈ 4 sd of χ²)
        if rms < 1.15 || excess < 4.0 * (2.0 * n as f64).sqrt() {
            continue;
        }
        let mut segs_sorted: Vec<(usize, f64)> = per_seg.into_iter().collect();
        segs_sorted.sort_by(|a, b| b.1.total_cmp(&a.1));
        let seg_list: Vec<usize> = segs_sorted.iter().take(5).map(|x| x.0).collect();
        pts.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut windows: Vec<[f64; 2]> = Vec::new();
        for (i, _) in pts.iter().take(200) {
            let t = rec.t[*i];
            if let Some(w) = windows
                .iter_mut()
                .find(|w| t >= w[0] - 0.05 && t <= w[1] + 0.05)
            {
                w[0] = w[0].min(t);
                w[1] = w[1].max(t);
            } else if windows.len() < 5 {
                windows.push([t, t]);
            }
        }
        for w in windows.iter_mut() {
            w[0] = (w[0] * 1000.0).round() / 1000.0;
            w[1] = (w[1] * 1000.0).round() / 1000.0;
        }
        windows.sort_by(|a, b| a[0].total_cmp(&b[0]));
        out.push((
            excess,
            Located {
                signal: SIGNALS[sig],
                phase: ph.name(),
                rms_ratio: rms,
                mean_ratio: mean,
                samples: n,
                segments: seg_list,
                times_s: windows,
            },
        ));
    }
    out.sort_by(|a, b| b.0.total_cmp(&a.0));
    out.into_iter().take(6).map(|x| x.1).collect()
}

/// Whiteness per measured signal.
pub fn whiteness(res: &[SegResid]) -> Vec<Whiteness> {
    let mut out = Vec::new();
    for (sig, &signal) in SIGNALS.iter().enumerate() {
        let series: Vec<Vec<f64>> = res
            .iter()
            .map(|r| sig_res(r, sig).to_vec())
            .filter(|v| !v.is_empty())
            .collect();
        if series.is_empty() {
            continue;
        }
        let (q, k) = ljung_box(&series, 20);
        let (q1, _) = ljung_box(&series, 1);
        let n: usize = series.iter().map(|s| s.len()).sum();
        let s2: f64 = series.iter().flatten().map(|x| x * x).sum();
        let lag1 = (q1 / (n as f64 * (n as f64 + 2.0)) * (n as f64 - 1.0)).sqrt();
        let q99 = chi2_q99(k);
        out.push(Whiteness {
            signal,
            ljung_box_q: q,
            q99,
            white: q < q99,
            lag1,
            rms_ratio: (s2 / n as f64).sqrt(),
            low_freq_ratio: low_freq_ratio(&series),
        });
    }
    out
}

/// Cross-correlation of residuals with duty changes, and a delay estimate from the signal rates.
pub fn duty_xcorr(rec: &Recording, segs: &[Segment], res: &[SegResid]) -> Vec<DutyXcorr> {
    let max_lag = 20usize;
    let mut out = Vec::new();
    // the input shaft speed and the chamber pressure
    for (sig, &signal) in SIGNALS.iter().enumerate().take(2) {
        // residual (pressure) or its first difference (speed integrates the brake torque)
        let mut num = vec![0.0; max_lag + 1];
        let (mut sxx, mut syy) = (0.0, 0.0);
        let mut n = 0usize;
        // rate correlation measured vs model over lags −max..max (in samples)
        let mut rate = vec![0.0; 2 * max_lag + 1];
        let mut any = false;
        for (seg, r) in segs.iter().zip(res) {
            let v = sig_res(r, sig);
            if v.is_empty() {
                continue;
            }
            any = true;
            let x: Vec<f64> = if sig == 0 {
                (0..v.len())
                    .map(|k| if k == 0 { 0.0 } else { v[k] - v[k - 1] })
                    .collect()
            } else {
                v.to_vec()
            };
            let du: Vec<f64> = (0..seg.len())
                .map(|k| {
                    let i = seg.i0 + k;
                    if k == 0 {
                        0.0
                    } else {
                        rec.duty_at(rec.t[i]) - rec.duty_at(rec.t[i - 1])
                    }
                })
                .collect();
            for k in 0..x.len() {
                sxx += x[k] * x[k];
                syy += du[k] * du[k];
                n += 1;
                for l in 0..=max_lag {
                    if k >= l {
                        num[l] += x[k] * du[k - l];
                    }
                }
            }
            // rates of the measured and the simulated signal
            let (meas, simv): (Vec<f64>, Vec<f64>) = if sig == 0 {
                (rec.w_is[seg.i0..seg.i1].to_vec(), r.sim.w_is.clone())
            } else {
                match &rec.p {
                    Some(p) => (p[seg.i0..seg.i1].to_vec(), r.sim.p.clone()),
                    None => continue,
                }
            };
            let d = |v: &[f64]| -> Vec<f64> {
                (0..v.len())
                    .map(|k| if k == 0 { 0.0 } else { v[k] - v[k - 1] })
                    .collect()
            };
            let (dm, ds) = (d(&meas), d(&simv));
            for (li, lag) in (-(max_lag as i64)..=max_lag as i64).enumerate() {
                let mut s = 0.0;
                for (k, dmk) in dm.iter().enumerate() {
                    let j = k as i64 - lag;
                    if j >= 0 && (j as usize) < ds.len() {
                        s += dmk * ds[j as usize];
                    }
                }
                rate[li] += s;
            }
        }
        if !any || sxx <= 0.0 || syy <= 0.0 {
            continue;
        }
        let corr: Vec<f64> = num.iter().map(|c| c / (sxx * syy).sqrt()).collect();
        let (lag, c) = corr
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .map(|(l, c)| (l, *c))
            .unwrap_or((0, 0.0));
        // sub-sample peak of the rate correlation (parabola through the top three)
        let (ipk, _) = rate
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap_or((max_lag, &0.0));
        let mut frac = 0.0;
        if ipk > 0 && ipk + 1 < rate.len() {
            let (a, b, cc) = (rate[ipk - 1], rate[ipk], rate[ipk + 1]);
            let den = a - 2.0 * b + cc;
            if den.abs() > 0.0 {
                frac = 0.5 * (a - cc) / den;
            }
        }
        let dt = 0.01;
        out.push(DutyXcorr {
            signal,
            peak_lag_s: lag as f64 * dt,
            peak_corr: c,
            significant: c.abs() > 3.0 / (n as f64).sqrt(),
            delay_estimate_s: ((ipk as f64 - max_lag as f64 + frac) * dt * 1e4).round() / 1e4,
        });
    }
    out
}
