//! Fitting the model to the recorded time series (Levenberg–Marquardt on noise-normalised residuals of
//! every measured signal), and the statistics that judge a fit: fit %, AIC/BIC, whiteness, duty
//! cross-correlation.

use super::effects::Field;
use super::segment::Segment;
use super::simulate::{simulate_sd, ModelConsts, ModelParams, SimOut};
use super::Recording;
use rayon::prelude::*;
use serde::Serialize;

/// Sensor noise (standard deviations) estimated from the recording itself.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Noise {
    /// Input shaft speed (rad/s).
    pub w_is: f64,
    /// Chamber pressure (Pa), when a sensor is fitted.
    pub p: Option<f64>,
    /// Output shaft speed (rad/s), when the output shaft turns.
    pub w_os: Option<f64>,
    /// Standard deviation of the sampling instant around the frame's time stamp (s) (estimated from the
    /// nominal model's residuals, see [`estimate_jitter`]; 0 before). A sample taken δ late reads
    /// y + ẏ·δ: on a fast transient that is far above the sensor noise, so every residual is weighted
    /// with its own standard deviation √(σ² + σ_j² ẏ²).
    pub jitter_s: f64,
}

/// Robust noise level of a sampled signal: MAD of the time-weighted second difference.
fn mad_sigma(t: &[f64], x: &[f64], idx: &[usize]) -> f64 {
    let mut e: Vec<f64> = Vec::new();
    for &i in idx {
        if i == 0 || i + 1 >= x.len() {
            continue;
        }
        let (h1, h2) = (t[i] - t[i - 1], t[i + 1] - t[i]);
        if h1 <= 0.0 || h2 <= 0.0 {
            continue;
        }
        let r = h2 / h1;
        let d = x[i + 1] - x[i] - (x[i] - x[i - 1]) * r;
        e.push(d / (1.0 + (1.0 + r).powi(2) + r * r).sqrt());
    }
    if e.is_empty() {
        return 0.0;
    }
    e.sort_by(|a, b| a.total_cmp(b));
    let med = e[e.len() / 2];
    let mut dev: Vec<f64> = e.iter().map(|v| (v - med).abs()).collect();
    dev.sort_by(|a, b| a.total_cmp(b));
    1.4826 * dev[dev.len() / 2]
}

/// Fewest modelled samples with the output shaft turning for its speed to be modelled.
const OS_MOVING_MIN: usize = 50;

/// Estimate the sensor noise from the modelled stretches (samples at standstill excluded for speeds).
pub fn estimate_noise(rec: &Recording, segs: &[Segment]) -> Noise {
    // quiet samples: exhaust commanded for a while (chamber at rest, smooth coast-down)
    let ctx = super::segment::duty_context(rec);
    let idx: Vec<usize> = segs
        .iter()
        .flat_map(|s| s.i0 + 1..s.i1 - 1)
        .filter(|&i| (i - 1..=i + 1).all(|k| ctx[k].0 == 0.0 && ctx[k].1 > 0.8))
        .collect();
    let moving: Vec<usize> = idx
        .iter()
        .copied()
        .filter(|&i| rec.w_is[i - 1] > 2.0 && rec.w_is[i + 1] > 2.0)
        .collect();
    // quantisation alone (0.125 rpm, 0.05 kPa) gives a floor of lsb/sqrt(12)
    let q_w = 0.125 * std::f64::consts::PI / 30.0 / 12f64.sqrt();
    let w_is = mad_sigma(&rec.t, &rec.w_is, &moving).max(q_w);
    let p = rec
        .p
        .as_ref()
        .map(|p| mad_sigma(&rec.t, p, &idx).max(50.0 / 12f64.sqrt()));
    let all: Vec<usize> = segs.iter().flat_map(|s| s.i0 + 1..s.i1 - 1).collect();
    let os_moving: Vec<usize> = all
        .iter()
        .copied()
        .filter(|&i| rec.w_os[i - 1] > 2.0 && rec.w_os[i + 1] > 2.0)
        .collect();
    // a turning output shaft in a tenth of the modelled samples is enough to see a load on it (closed-loop
    // sessions with more launches from standstill than upshifts); stretches at rest add nothing
    let w_os = if os_moving.len() >= OS_MOVING_MIN && os_moving.len() * 10 >= all.len() {
        Some(mad_sigma(&rec.t, &rec.w_os, &os_moving).max(q_w))
    } else {
        None
    };
    Noise {
        w_is,
        p,
        w_os,
        jitter_s: 0.0,
    }
}

/// Largest one-sided slope of a sampled signal at every sample (|dy/dt|, the local rate a sampling
/// instant error multiplies).
pub fn slopes(t: &[f64], x: &[f64]) -> Vec<f64> {
    let n = x.len();
    (0..n)
        .map(|i| {
            let mut m: f64 = 0.0;
            if i > 0 && t[i] > t[i - 1] {
                m = m.max(((x[i] - x[i - 1]) / (t[i] - t[i - 1])).abs());
            }
            if i + 1 < n && t[i + 1] > t[i] {
                m = m.max(((x[i + 1] - x[i]) / (t[i + 1] - t[i])).abs());
            }
            m
        })
        .collect()
}

/// The sampling-instant scatter σ_j from the first differences of the residuals of a fitted model (in
/// physical units): d_k = r_k − r_(k−1) has variance 2σ² + σ_j² (ẏ_k² + ẏ_(k−1)²) when the model is
/// right, while a smooth model error hardly enters a first difference. Maximum likelihood over σ_j
/// (golden section on log σ_j in [1 µs, 3 ms]) with every sample's contribution d²/v capped at 9 (3 sd),
/// so that a few sharp misfits (an unmodelled dead time at the onsets) do not inflate it.
pub fn estimate_jitter(ctx: &Ctx, m: &ModelParams, segs: &[Segment]) -> f64 {
    let rec = ctx.rec;
    let res = ctx.resid_all(m, segs);
    // (d², 2σ², g) per difference
    let mut q: Vec<(f64, f64, f64)> = Vec::new();
    let mut push = |r: &[f64], sd: f64, slope: &[f64], i0: usize| {
        for k in 1..r.len() {
            let g = slope[i0 + k].powi(2) + slope[i0 + k - 1].powi(2);
            let d = r[k] - r[k - 1];
            q.push((d * d, 2.0 * sd * sd, g));
        }
    };
    for (seg, s) in segs.iter().zip(&res) {
        let rw: Vec<f64> = (0..seg.len())
            .map(|k| rec.w_is[seg.i0 + k] - s.sim.w_is[k])
            .collect();
        push(&rw, ctx.noise.w_is, &ctx.slope_w, seg.i0);
        if let (Some(p), Some(sp), Some(sl)) = (&rec.p, ctx.noise.p, &ctx.slope_p) {
            let rp: Vec<f64> = (0..seg.len()).map(|k| p[seg.i0 + k] - s.sim.p[k]).collect();
            push(&rp, sp, sl, seg.i0);
        }
    }
    if q.len() < 30 {
        return 0.0;
    }
    let nll = |lj: f64| -> f64 {
        let j2 = (lj.exp()).powi(2);
        q.iter()
            .map(|&(d2, s2, g)| {
                let v = s2 + j2 * g;
                v.ln() + (d2 / v).min(9.0)
            })
            .sum()
    };
    let (mut lo, mut hi) = ((1e-6f64).ln(), (3e-3f64).ln());
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (hi - phi * (hi - lo), lo + phi * (hi - lo));
    let (mut f1, mut f2) = (nll(x1), nll(x2));
    for _ in 0..60 {
        if f1 < f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - phi * (hi - lo);
            f1 = nll(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + phi * (hi - lo);
            f2 = nll(x2);
        }
    }
    let best = 0.5 * (lo + hi);
    // at the lower end of the range: no jitter to speak of
    if best < (2e-6f64).ln() {
        0.0
    } else {
        best.exp()
    }
}

/// Everything a fit needs.
pub struct Ctx<'a> {
    /// The recording.
    pub rec: &'a Recording,
    /// Constants of the model (inertias, split, pneumatics).
    pub consts: &'a ModelConsts,
    /// Sensor noise levels that normalise the residuals.
    pub noise: Noise,
    /// Measured slopes |dy/dt| per sample (see [`slopes`]).
    pub slope_w: Vec<f64>,
    /// Measured pressure slopes |dp/dt| per sample, with a pressure sensor.
    pub slope_p: Option<Vec<f64>>,
    /// The output shaft as one free coast-down over the whole recording (see [`OutputLine`]).
    pub os_line: Option<OutputLine>,
    /// With [`Ctx::os_line`]: the output speed samples outside every modelled stretch that each stretch
    /// answers for (first sample of the stretch → sample indices), see [`Ctx::with_segments`].
    pub os_gaps: Vec<(usize, Vec<usize>)>,
}

/// Output shaft speed samples of a whole recording that one straight line explains within the sensor
/// noise: the shaft coasts on its own inertia throughout (on the bench in neutral), so its speed is
/// w0 − (T/J_os)(t − t_ref) for a load torque T, with the single initial speed w0 profiled over every
/// sample of the recording instead of one offset per modelled stretch (which would discard what the
/// stretches together say about a slow deceleration).
#[derive(Debug, Clone, Copy)]
pub struct OutputLine {
    /// Reference time of the line (s).
    pub t_ref: f64,
    /// Number of samples, Σ w_os and Σ (t − t_ref) over them.
    pub n: usize,
    /// Σ w_os (rad/s).
    pub sum_w: f64,
    /// Σ (t − t_ref) (s).
    pub sum_dt: f64,
}

/// Most the RMS of the output speed about its straight line may exceed the sensor noise for the output
/// to count as coasting freely throughout (a shaft driven back to speed between stretches gives a
/// sawtooth far above it).
pub const OUTPUT_LINE_RMS_RATIO: f64 = 1.3;

/// Output speed above which a sample belongs to an [`OutputLine`] (rad/s).
const OUTPUT_LINE_MIN_RAD_S: f64 = 2.0;

/// [`OutputLine`] of a recording when its output shaft coasts freely throughout: more than half of all
/// samples turning (above 2 rad/s), all of them, and their RMS about the least-squares line at most
/// [`OUTPUT_LINE_RMS_RATIO`] × the noise (robust second-difference estimate).
pub fn output_line(rec: &Recording) -> Option<OutputLine> {
    let n_all = rec.len();
    let idx: Vec<usize> = (0..n_all)
        .filter(|&i| rec.w_os[i] > OUTPUT_LINE_MIN_RAD_S)
        .collect();
    if idx.len() < 100 || idx.len() * 2 <= n_all || idx.len() < n_all.saturating_sub(n_all / 50) {
        return None;
    }
    let t_ref = rec.t[idx[0]];
    let n = idx.len() as f64;
    let tm = idx.iter().map(|&i| rec.t[i] - t_ref).sum::<f64>() / n;
    let wm = idx.iter().map(|&i| rec.w_os[i]).sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for &i in &idx {
        let dt = rec.t[i] - t_ref - tm;
        sxy += dt * (rec.w_os[i] - wm);
        sxx += dt * dt;
    }
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    let rms = (idx
        .iter()
        .map(|&i| (rec.w_os[i] - wm - slope * (rec.t[i] - t_ref - tm)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let inner: Vec<usize> = idx
        .iter()
        .copied()
        .filter(|&i| i > 0 && i + 1 < n_all)
        .collect();
    let q_w = 0.125 * std::f64::consts::PI / 30.0 / 12f64.sqrt();
    let sigma = mad_sigma(&rec.t, &rec.w_os, &inner).max(q_w);
    (rms <= OUTPUT_LINE_RMS_RATIO * sigma).then_some(OutputLine {
        t_ref,
        n: idx.len(),
        sum_w: wm * n,
        sum_dt: tm * n,
    })
}

/// Residuals of one segment, per signal, normalised by the noise (initial speeds profiled out).
#[derive(Debug, Clone, Default)]
pub struct SegResid {
    /// Input shaft speed residuals.
    pub w: Vec<f64>,
    /// Chamber pressure residuals (empty without a sensor).
    pub p: Vec<f64>,
    /// Output shaft speed residuals (empty unless the output coasts freely).
    pub os: Vec<f64>,
    /// Output shaft speed residuals of the samples between the modelled stretches that this stretch
    /// answers for, when the output coasts freely throughout (see [`Ctx::with_segments`]); counted in
    /// the SSE, not in the per-sample statistics.
    pub os_gap: Vec<f64>,
    /// The simulation the residuals were taken from.
    pub sim: SimOut,
}

impl SegResid {
    /// Sum of the squared normalised residuals.
    pub fn sse(&self) -> f64 {
        self.w
            .iter()
            .chain(&self.p)
            .chain(&self.os)
            .chain(&self.os_gap)
            .map(|r| r * r)
            .sum()
    }
    /// Number of residuals.
    pub fn n(&self) -> usize {
        self.w.len() + self.p.len() + self.os.len() + self.os_gap.len()
    }
}

impl<'a> Ctx<'a> {
    /// A fit context for `rec` (computes the measured slopes once).
    pub fn new(rec: &'a Recording, consts: &'a ModelConsts, noise: Noise) -> Self {
        Ctx {
            rec,
            consts,
            noise,
            slope_w: slopes(&rec.t, &rec.w_is),
            slope_p: rec.p.as_ref().map(|p| slopes(&rec.t, p)),
            os_line: if consts.free_output {
                output_line(rec)
            } else {
                None
            },
            os_gaps: Vec::new(),
        }
    }

    /// The same context with the recording's modelled stretches `segs` (all of them, in time order):
    /// when the output shaft coasts freely throughout ([`OutputLine`]), its speed samples outside the
    /// stretches (clutch closed, standstill) follow the same coast-down, so each stretch also answers
    /// for those before it (the last one also for those after it). A load on the output shaft is then
    /// fitted on every sample of the line, as its initial speed already is, not on the modelled third.
    pub fn with_segments(mut self, segs: &[Segment]) -> Self {
        self.os_gaps = match self.os_line {
            Some(_) if !segs.is_empty() => {
                let n = self.rec.len();
                let turning = |i: &usize| self.rec.w_os[*i] > OUTPUT_LINE_MIN_RAD_S;
                let mut prev_end = 0;
                let mut out = Vec::with_capacity(segs.len());
                for (k, s) in segs.iter().enumerate() {
                    let mut own: Vec<usize> =
                        (prev_end..s.i0.max(prev_end)).filter(turning).collect();
                    if k + 1 == segs.len() {
                        own.extend((s.i1..n).filter(turning));
                    }
                    prev_end = prev_end.max(s.i1);
                    out.push((s.i0, own));
                }
                out
            }
            _ => Vec::new(),
        };
        self
    }

    /// The same context with another noise model (e.g. with the jitter estimated).
    pub fn with_noise(&self, noise: Noise) -> Ctx<'a> {
        Ctx {
            rec: self.rec,
            consts: self.consts,
            noise,
            slope_w: self.slope_w.clone(),
            slope_p: self.slope_p.clone(),
            os_line: self.os_line,
            os_gaps: self.os_gaps.clone(),
        }
    }

    /// Standard deviation of the input shaft speed sample i (sensor noise and sampling jitter).
    #[inline]
    pub fn sd_w(&self, i: usize) -> f64 {
        let j = self.noise.jitter_s * self.slope_w[i];
        (self.noise.w_is * self.noise.w_is + j * j).sqrt()
    }

    /// Standard deviation of the chamber pressure sample i, with a sensor.
    #[inline]
    pub fn sd_p(&self, i: usize) -> Option<f64> {
        let sp = self.noise.p?;
        let sl = self.slope_p.as_ref()?;
        let j = self.noise.jitter_s * sl[i];
        Some((sp * sp + j * j).sqrt())
    }

    /// Simulate a segment and form its residuals. The initial countershaft speed and output speed are
    /// nuisance parameters: their least-squares correction is applied through the simulated sensitivity.
    pub fn resid(&self, m: &ModelParams, seg: &Segment) -> SegResid {
        let mut sim = simulate_sd(self.consts, m, self.rec, seg, self.noise.p);
        let rec = self.rec;
        let mut w: Vec<f64> = (0..seg.len())
            .map(|k| rec.w_is[seg.i0 + k] - sim.w_is[k])
            .collect();
        let (num, den) = w
            .iter()
            .zip(&sim.g_w0)
            .fold((0.0, 0.0), |(n, d), (r, g)| (n + r * g, d + g * g));
        if den > 0.0 {
            let delta = num / den;
            for (k, r) in w.iter_mut().enumerate() {
                *r -= delta * sim.g_w0[k];
                sim.w_is[k] += delta * sim.g_w0[k];
            }
        }
        for (k, r) in w.iter_mut().enumerate() {
            *r /= self.sd_w(seg.i0 + k);
        }
        let p = match (&rec.p, self.noise.p) {
            (Some(p), Some(_)) => (0..seg.len())
                .map(|k| {
                    let i = seg.i0 + k;
                    (p[i] - sim.p[k]) / self.sd_p(i).unwrap_or(1.0)
                })
                .collect(),
            _ => Vec::new(),
        };
        let mut os_gap = Vec::new();
        let os = match (self.noise.w_os, self.os_line) {
            (Some(so), Some(l)) => {
                // one coast-down over the whole recording, its initial speed profiled over all samples
                let rate = if m.out_torque_nm > 0.0 {
                    m.out_torque_nm / self.consts.j_os
                } else {
                    0.0
                };
                let w0 = (l.sum_w + rate * l.sum_dt) / l.n as f64;
                let model = |i: usize| (w0 - rate * (rec.t[i] - l.t_ref)).max(0.0);
                if let Ok(g) = self.os_gaps.binary_search_by_key(&seg.i0, |x| x.0) {
                    os_gap = self.os_gaps[g]
                        .1
                        .iter()
                        .map(|&i| (rec.w_os[i] - model(i)) / so)
                        .collect();
                }
                (0..seg.len())
                    .map(|k| {
                        let i = seg.i0 + k;
                        sim.w_os[k] = model(i);
                        (rec.w_os[i] - model(i)) / so
                    })
                    .collect()
            }
            // a stretch with the output shaft at rest (a launch from standstill) has nothing to say
            // about a load on it: no residual rather than a run of zeros
            (Some(_), None)
                if (seg.i0..seg.i1).filter(|&i| rec.w_os[i] > 2.0).count() * 2 < seg.len() =>
            {
                Vec::new()
            }
            (Some(so), None) => {
                let mut r: Vec<f64> = (0..seg.len())
                    .map(|k| rec.w_os[seg.i0 + k] - sim.w_os[k])
                    .collect();
                let off = r.iter().sum::<f64>() / r.len() as f64;
                for (k, v) in r.iter_mut().enumerate() {
                    *v -= off;
                    sim.w_os[k] += off;
                    *v /= so;
                }
                r
            }
            (None, _) => Vec::new(),
        };
        SegResid {
            w,
            p,
            os,
            os_gap,
            sim,
        }
    }

    /// Residuals of many segments (parallel over segments).
    pub fn resid_all(&self, m: &ModelParams, segs: &[Segment]) -> Vec<SegResid> {
        segs.par_iter().map(|s| self.resid(m, s)).collect()
    }

    /// Sum of squared normalised residuals and their count.
    pub fn sse(&self, m: &ModelParams, segs: &[Segment]) -> (f64, usize) {
        let r = self.resid_all(m, segs);
        (
            r.iter().map(|s| s.sse()).sum(),
            r.iter().map(|s| s.n()).sum(),
        )
    }

    fn resid_vec(&self, m: &ModelParams, segs: &[Segment]) -> Vec<f64> {
        self.resid_all(m, segs)
            .into_iter()
            .flat_map(|s| s.w.into_iter().chain(s.p).chain(s.os).chain(s.os_gap))
            .collect()
    }
}

/// Result of a fit.
#[derive(Debug, Clone)]
pub struct FitResult {
    /// The fitted model parameters.
    pub params: ModelParams,
    /// The fields that were free in the fit.
    pub free: Vec<Field>,
    /// Standard errors of the free parameters (same order), physical units.
    pub se: Vec<f64>,
    /// Normalised SSE on the fitted segments.
    pub sse: f64,
    /// Number of residuals.
    pub n: usize,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
}

// Row operations read one row of the matrix while they write another: indices, not iterators.
#[allow(clippy::needless_range_loop)]
fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for c in 0..n {
        let piv = (c..n).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[piv][c].abs() < 1e-300 {
            return None;
        }
        a.swap(c, piv);
        b.swap(c, piv);
        for r in c + 1..n {
            let f = a[r][c] / a[c][c];
            for k in c..n {
                a[r][k] -= f * a[c][k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    if x.iter().all(|v| v.is_finite()) {
        Some(x)
    } else {
        None
    }
}

fn invert(a: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let mut cols = Vec::with_capacity(n);
    for c in 0..n {
        let e: Vec<f64> = (0..n).map(|i| if i == c { 1.0 } else { 0.0 }).collect();
        cols.push(solve(a.to_vec(), e)?);
    }
    Some(
        (0..n)
            .map(|i| (0..n).map(|j| cols[j][i]).collect())
            .collect(),
    )
}

/// Levenberg–Marquardt fit of the `free` fields on `segs`, starting from `start`.
pub fn fit(
    ctx: &Ctx,
    segs: &[Segment],
    start: &ModelParams,
    free: &[Field],
    max_iter: usize,
) -> FitResult {
    let k = free.len();
    let scales: Vec<(f64, f64, f64)> = free.iter().map(|f| f.scale_bounds()).collect();
    let to_model = |x: &[f64]| {
        let mut m = start.clone();
        for (i, f) in free.iter().enumerate() {
            let (s, lo, hi) = scales[i];
            f.set(&mut m, (x[i] * s).clamp(lo, hi));
        }
        m
    };
    let mut x: Vec<f64> = free
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let (s, lo, hi) = scales[i];
            f.get(start).clamp(lo, hi) / s
        })
        .collect();
    let mut r = ctx.resid_vec(&to_model(&x), segs);
    let mut sse: f64 = r.iter().map(|v| v * v).sum();
    let n = r.len();
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let mut jac: Vec<Vec<f64>> = Vec::new();
    let mut jtj = vec![vec![0.0; k]; k];
    for it in 0..max_iter {
        iterations = it + 1;
        // forward-difference Jacobian, stepping inward at an upper bound
        jac = (0..k)
            .into_par_iter()
            .map(|i| {
                let (s, _, hi) = scales[i];
                let mut h = 1e-4 * x[i].abs().max(1.0);
                if (x[i] + h) * s > hi {
                    h = -h;
                }
                let mut xp = x.clone();
                xp[i] += h;
                let rp = ctx.resid_vec(&to_model(&xp), segs);
                rp.iter().zip(&r).map(|(a, b)| (a - b) / h).collect()
            })
            .collect();
        for a in 0..k {
            for b in a..k {
                let v: f64 = jac[a].iter().zip(&jac[b]).map(|(p, q)| p * q).sum();
                jtj[a][b] = v;
                jtj[b][a] = v;
            }
        }
        let g: Vec<f64> = (0..k)
            .map(|a| jac[a].iter().zip(&r).map(|(p, q)| p * q).sum())
            .collect();
        // parameters held at a bound by a gradient pointing outwards stay there (active set)
        let active: Vec<bool> = (0..k)
            .map(|i| {
                let (s, lo, hi) = scales[i];
                (x[i] * s <= lo && g[i] > 0.0) || (x[i] * s >= hi && g[i] < 0.0)
            })
            .collect();
        let mut improved = false;
        for _ in 0..8 {
            let mut a = jtj.clone();
            let mut rhs: Vec<f64> = g.iter().map(|v| -v).collect();
            // a fixed parameter's row and column are cleared together: indices, not iterators
            #[allow(clippy::needless_range_loop)]
            for d in 0..k {
                a[d][d] += lambda * jtj[d][d].max(1e-12);
                if active[d] {
                    for e in 0..k {
                        a[d][e] = 0.0;
                        a[e][d] = 0.0;
                    }
                    a[d][d] = 1.0;
                    rhs[d] = 0.0;
                }
            }
            let Some(dx) = solve(a, rhs) else {
                lambda *= 10.0;
                continue;
            };
            let xn: Vec<f64> = x
                .iter()
                .zip(&dx)
                .enumerate()
                .map(|(i, (a, b))| {
                    let (s, lo, hi) = scales[i];
                    (a + b).clamp(lo / s, hi / s)
                })
                .collect();
            let rn = ctx.resid_vec(&to_model(&xn), segs);
            let ssen: f64 = rn.iter().map(|v| v * v).sum();
            if ssen < sse {
                let sse_prev = sse;
                let rel = (sse - ssen) / sse.max(1e-300);
                let moved = x
                    .iter()
                    .zip(&xn)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                x = xn;
                r = rn;
                sse = ssen;
                lambda = (lambda / 3.0).max(1e-9);
                improved = true;
                // converged: a relative change below 1e-6, a step below 1e-6 of the scale, or a gain of
                // log-likelihood below 0.01 (statistically nothing)
                if rel < 1e-6 || moved < 1e-6 || sse_prev - ssen < 0.02 {
                    improved = false; // converged
                }
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    // covariance from the last Jacobian, scaled by the residual variance
    let dof = (n as f64 - k as f64).max(1.0);
    let s2 = (sse / dof).max(1e-12);
    let se = if jac.is_empty() {
        vec![f64::NAN; k]
    } else {
        match invert(&jtj) {
            Some(inv) => (0..k)
                .map(|i| (inv[i][i].max(0.0) * s2).sqrt() * scales[i].0)
                .collect(),
            None => vec![f64::INFINITY; k],
        }
    };
    FitResult {
        params: to_model(&x),
        free: free.to_vec(),
        se,
        sse,
        n,
        iterations,
    }
}

/// Autocorrelation of a series at lags 1..=max_lag.
pub fn autocorr(x: &[f64], max_lag: usize) -> Vec<f64> {
    let n = x.len();
    if n < 3 {
        return vec![];
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let c0: f64 = x.iter().map(|v| (v - mean).powi(2)).sum();
    (1..=max_lag.min(n - 1))
        .map(|l| {
            let c: f64 = (l..n).map(|i| (x[i] - mean) * (x[i - l] - mean)).sum();
            if c0 > 0.0 {
                c / c0
            } else {
                0.0
            }
        })
        .collect()
}

/// Ljung–Box statistic over segments (autocorrelations pooled), with its lag count.
pub fn ljung_box(series: &[Vec<f64>], max_lag: usize) -> (f64, usize) {
    // pooled autocorrelation: sum over segments of lagged products / total variance
    let mut c = vec![0.0; max_lag + 1];
    let mut n = 0usize;
    for x in series {
        if x.len() <= max_lag {
            continue;
        }
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        for l in 0..=max_lag {
            c[l] += (l..x.len())
                .map(|i| (x[i] - mean) * (x[i - l] - mean))
                .sum::<f64>();
        }
        n += x.len();
    }
    if n == 0 || c[0] <= 0.0 {
        return (0.0, max_lag);
    }
    let nf = n as f64;
    let q = (1..=max_lag)
        .map(|l| (c[l] / c[0]).powi(2) / (nf - l as f64))
        .sum::<f64>()
        * nf
        * (nf + 2.0);
    (q, max_lag)
}

/// Upper 1 % quantile of χ²(k) (Wilson–Hilferty).
pub fn chi2_q99(k: usize) -> f64 {
    let k = k as f64;
    let z = 2.326;
    k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3)
}

/// Fit % (as MATLAB's compare): 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖).
pub fn fit_percent(y: &[f64], yhat: &[f64]) -> f64 {
    let n = y.len() as f64;
    if n == 0.0 {
        return f64::NAN;
    }
    let mean = y.iter().sum::<f64>() / n;
    let num: f64 = y.iter().zip(yhat).map(|(a, b)| (a - b).powi(2)).sum();
    let den: f64 = y.iter().map(|a| (a - mean).powi(2)).sum();
    if den <= 0.0 {
        return f64::NAN;
    }
    100.0 * (1.0 - (num / den).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solve_and_invert_small_systems() {
        let a = vec![vec![4.0, 1.0], vec![1.0, 3.0]];
        let x = solve(a.clone(), vec![1.0, 2.0]).unwrap();
        assert!((x[0] - 1.0 / 11.0).abs() < 1e-12 && (x[1] - 7.0 / 11.0).abs() < 1e-12);
        let inv = invert(&a).unwrap();
        assert!((inv[0][0] - 3.0 / 11.0).abs() < 1e-12 && (inv[0][1] + 1.0 / 11.0).abs() < 1e-12);
    }

    #[test]
    fn white_noise_passes_ljung_box_and_a_sine_fails() {
        let mut rng = dogsync_base::rng::Rng::new(3);
        let w: Vec<f64> = (0..2000).map(|_| rng.normal()).collect();
        let (q, k) = ljung_box(&[w], 20);
        assert!(q < chi2_q99(k), "{q}");
        let s: Vec<f64> = (0..2000).map(|i| (i as f64 * 0.05).sin()).collect();
        let (q, k) = ljung_box(&[s], 20);
        assert!(q > 10.0 * chi2_q99(k), "{q}");
        // chi² 99 % quantile for 20 dof is 37.57
        assert!((chi2_q99(20) - 37.57).abs() < 0.3);
    }

    /// A 60 s recording whose output shaft coasts from 250 rpm under `torque` on the bench's output
    /// inertia (re-driven to 250 rpm every 6 s when `redriven`), sampled every 10 ms with 0.5 rpm noise;
    /// the input shaft at rest, the clutch open throughout.
    fn output_rec(torque: f64, redriven: bool, seed: u64) -> (Recording, ModelConsts) {
        let p = dogsync_physics::params::Params::thesis();
        let c = ModelConsts::for_rig(&p, false, dogsync_physics::params::Rig::Bench);
        let mut rng = dogsync_base::rng::Rng::new(seed);
        let n = 6000;
        let rpm = std::f64::consts::PI / 30.0;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
        let w_os = t
            .iter()
            .map(|&t| {
                let since = if redriven { t % 6.0 } else { t };
                250.0 * rpm - torque / c.j_os * since + 0.5 * rpm * rng.normal()
            })
            .collect();
        let rec = Recording {
            w_is: vec![0.0; n],
            w_os,
            p: None,
            clutch_pct: vec![100.0; n],
            cmd: vec![(f64::NEG_INFINITY, 0.0)],
            split_high: Some(false),
            status: None,
            t0_abs: 0.0,
            t,
        };
        (rec, c)
    }

    #[test]
    fn a_freely_coasting_output_is_one_line_and_a_redriven_one_is_not() {
        let (rec, _) = output_rec(0.004, false, 1);
        let l = output_line(&rec).expect("free coast-down");
        assert_eq!(l.n, rec.len());
        let mean_w = rec.w_os.iter().sum::<f64>() / rec.len() as f64;
        assert!((l.sum_w / l.n as f64 - mean_w).abs() < 1e-9);
        // a shaft driven back to speed every 6 s under a load that takes 10 rpm off in between
        let p = dogsync_physics::params::Params::thesis();
        let c = ModelConsts::for_rig(&p, false, dogsync_physics::params::Rig::Bench);
        let t_saw = 10.0 * std::f64::consts::PI / 30.0 * c.j_os / 6.0;
        let (saw, _) = output_rec(t_saw, true, 2);
        assert!(output_line(&saw).is_none());
        // a held output shaft
        let mut held = rec.clone();
        held.w_os.iter_mut().for_each(|w| *w = 0.0);
        assert!(output_line(&held).is_none());
    }

    /// 0.5 rpm on both speed sensors, no pressure sensor, no timing scatter.
    fn half_rpm_speed_noise() -> Noise {
        let w = 0.5 * std::f64::consts::PI / 30.0;
        Noise {
            w_is: w,
            p: None,
            w_os: Some(w),
            jitter_s: 0.0,
        }
    }

    #[test]
    fn the_output_load_is_fitted_from_the_whole_coast_down() {
        // 0.004 N m on J2·i_ra² takes a quarter rpm off over the minute: seen only across the stretches
        let torque = 0.004;
        let (rec, c) = output_rec(torque, false, 3);
        let segs: Vec<Segment> = (0..10)
            .map(|k| Segment {
                i0: k * 600 + 100,
                i1: k * 600 + 400,
            })
            .collect();
        let noise = half_rpm_speed_noise();
        let ctx = Ctx::new(&rec, &c, noise);
        assert!(ctx.os_line.is_some());
        let start = ModelParams::nominal(&dogsync_physics::params::Params::thesis());
        let fr = fit(&ctx, &segs, &start, &[Field::OutTorque], 20);
        let est = Field::OutTorque.get(&fr.params);
        assert!((est - torque).abs() < 0.15 * torque, "{est}");
        assert!(fr.se[0] < 0.1 * torque, "{}", fr.se[0]);
        // with one offset per stretch the same samples hardly tell the load apart from none
        let ctx_seg = Ctx {
            os_line: None,
            ..ctx.with_noise(noise)
        };
        let fr_seg = fit(&ctx_seg, &segs, &start, &[Field::OutTorque], 20);
        assert!(
            fr_seg.se[0] > 3.0 * fr.se[0],
            "{} vs {}",
            fr_seg.se[0],
            fr.se[0]
        );
    }

    #[test]
    fn a_free_output_line_is_fitted_on_its_samples_between_the_stretches_too() {
        // ten stretches of 300 samples in 6000 (a third of the recording, as on the bench): every
        // sample of the free coast-down counts towards the load, the samples between the stretches
        // each owned by one stretch
        let torque = 0.004;
        let segs: Vec<Segment> = (0..10)
            .map(|k| Segment {
                i0: k * 600 + 100,
                i1: k * 600 + 300,
            })
            .collect();
        let noise = half_rpm_speed_noise();
        let start = ModelParams::nominal(&dogsync_physics::params::Params::thesis());
        let (mut err_seg, mut err_all) = (0.0, 0.0);
        for seed in 0..12 {
            let (rec, c) = output_rec(torque, false, 40 + seed);
            let only = Ctx::new(&rec, &c, noise);
            let all = Ctx::new(&rec, &c, noise).with_segments(&segs);
            // every turning sample of the recording is in exactly one stretch's residuals
            let r = all.resid_all(&start, &segs);
            let n_os: usize = r.iter().map(|x| x.os.len() + x.os_gap.len()).sum();
            assert_eq!(n_os, rec.len());
            let a = fit(&only, &segs, &start, &[Field::OutTorque], 20);
            let b = fit(&all, &segs, &start, &[Field::OutTorque], 20);
            // a third of the samples: the standard error is about √3 times the whole line's
            assert!(b.se[0] < 0.75 * a.se[0], "{} vs {}", b.se[0], a.se[0]);
            err_seg += (Field::OutTorque.get(&a.params) - torque).powi(2);
            err_all += (Field::OutTorque.get(&b.params) - torque).powi(2);
            // the training half owns only its stretches' gaps
            let half: Vec<Segment> = segs.iter().step_by(2).copied().collect();
            let n_half: usize = all
                .resid_all(&start, &half)
                .iter()
                .map(|x| x.os.len() + x.os_gap.len())
                .sum();
            assert!(
                n_half < rec.len() * 6 / 10 && n_half > rec.len() * 4 / 10,
                "{n_half}"
            );
        }
        let (rms_seg, rms_all) = ((err_seg / 12.0).sqrt(), (err_all / 12.0).sqrt());
        assert!(rms_all < 0.15 * torque, "{rms_all}");
        assert!(rms_all < 0.75 * rms_seg, "{rms_all} vs {rms_seg}");
        // without a free line (held or redriven output) nothing is owned between the stretches
        let (_, c) = output_rec(0.0, false, 2);
        let (saw, _) = output_rec(10.0 * std::f64::consts::PI / 30.0 * c.j_os / 6.0, true, 2);
        assert!(Ctx::new(&saw, &c, noise)
            .with_segments(&segs)
            .os_gaps
            .is_empty());
    }

    #[test]
    fn the_output_speed_is_modelled_when_it_turns_in_a_tenth_of_the_stretches() {
        // ten stretches of 300 samples; the output turns (250 rpm) in the last `turning` of them, at rest
        // in the others (a launch from standstill)
        let rec_with = |turning: usize| {
            let (mut rec, _) = output_rec(0.0, false, 7);
            for (i, w) in rec.w_os.iter_mut().enumerate() {
                if i < (10 - turning) * 600 {
                    *w = 0.0;
                }
            }
            rec
        };
        let segs: Vec<Segment> = (0..10)
            .map(|k| Segment {
                i0: k * 600 + 100,
                i1: k * 600 + 400,
            })
            .collect();
        for (turning, modelled) in [(0, false), (2, true), (3, true), (10, true)] {
            let n = estimate_noise(&rec_with(turning), &segs);
            assert_eq!(n.w_os.is_some(), modelled, "{turning} of 10 turning");
            if let Some(so) = n.w_os {
                let want = 0.5 * std::f64::consts::PI / 30.0;
                assert!((so - want).abs() < 0.2 * want, "{so} for {turning} of 10");
            }
        }
        // one short stretch: turning throughout it, but in fewer samples than OS_MOVING_MIN
        let turning_in = |i0: usize, i1: usize| {
            let mut r = rec_with(0);
            r.w_os[i0..i1].iter_mut().for_each(|w| *w = 30.0);
            r
        };
        let short = [Segment { i0: 5500, i1: 5540 }];
        assert!(estimate_noise(&turning_in(5490, 5550), &short)
            .w_os
            .is_none());
        let longer = [Segment {
            i0: 5500,
            i1: 5500 + OS_MOVING_MIN + 10,
        }];
        assert!(estimate_noise(&turning_in(5490, 5600), &longer)
            .w_os
            .is_some());
    }

    #[test]
    fn mad_sigma_recovers_white_noise_on_a_smooth_curve() {
        let mut rng = dogsync_base::rng::Rng::new(5);
        let t: Vec<f64> = (0..3000)
            .map(|i| i as f64 * 0.01 + rng.range(-2e-4, 2e-4))
            .collect();
        let x: Vec<f64> = t
            .iter()
            .map(|t| 100.0 - 5.0 * t + 0.2 * rng.normal())
            .collect();
        let idx: Vec<usize> = (1..2999).collect();
        let s = mad_sigma(&t, &x, &idx);
        assert!((s - 0.2).abs() < 0.015, "{s}");
    }
}
