//! Residual-structure probes for physics outside the library that no fitted effect can stand in for: a
//! torque ripple locked to the countershaft's rotation and a breakaway (stick-slip) torque at low shaft
//! speed. Each probe regresses the input-shaft speed residual of the final model on the disturbance's
//! speed signature. The gain is judged twice: against its null distribution for residuals of the
//! recording's dispersion (variance × long-run factor, so that residuals left correlated by sampling or an
//! imperfect integrator count for less), and against the same regression on reference signatures the
//! disturbance does not produce (non-integer orders of the countershaft angle; friction bumps at higher
//! speeds): a misfit of the library's physics raises those as much as the probe's, a disturbance of the
//! probe's shape stands out of them.
//!
//! Ripple: a torque A·sin(nθ + φ) on the countershaft moves its speed by −A·cos(nθ + φ)/(J·n·ω_cs).
//! Stick-slip: a friction T_s·exp(−(ω_cs/ω_s)²) decelerates the countershaft by T_s/J while it turns
//! slower than ω_s, so the speed falls behind the nominal model by T_s/J·∫exp(−(ω_cs/ω_s)²) dt.

use super::calibrate::{dispersion, normal_quantile};
use super::fit::SegResid;
use super::segment::Segment;
use super::Recording;
use serde::Serialize;
use std::collections::BTreeMap;

/// Orders (per countershaft revolution) of the ripple probe.
pub const RIPPLE_ORDERS: [f64; 3] = [1.0, 2.0, 3.0];
/// Reference orders of the ripple probe: at least 0.4 from every tested order.
pub const RIPPLE_REFERENCE_ORDERS: [f64; 10] = [0.4, 0.6, 1.4, 1.6, 2.4, 2.6, 3.4, 3.6, 4.4, 4.6];
/// Countershaft speed below which the ripple's small-signal speed signature no longer holds (rad/s).
const RIPPLE_MIN_RAD_S: f64 = 3.0;
/// Breakaway speed scales of the stick-slip probe (countershaft, rad/s).
pub const STICK_SCALES: [f64; 3] = [1.5, 2.5, 4.0];
/// Centres of the reference friction bumps of the stick-slip probe (countershaft, rad/s).
pub const STICK_REFERENCE_CENTRES: [f64; 12] = [
    10.0, 14.0, 18.0, 23.0, 28.0, 34.0, 40.0, 48.0, 56.0, 66.0, 78.0, 92.0,
];
/// Reference signatures a probe needs before it is judged (fewer carry too little of the null).
const MIN_REFERENCES: usize = 5;
/// Regressor energy (in units of the normalised residual) below which a signature is not in the recording.
const MIN_ENERGY: f64 = 1e-9;

/// What a structure probe found.
#[derive(Debug, Clone, Serialize)]
pub struct StructureProbe {
    /// "countershaft_ripple" or "stick_slip".
    pub id: &'static str,
    /// The best-fitting shape and its magnitude (`per_rev`, `amplitude_nm`; `speed_rad_s`, `breakaway_nm`).
    pub params: BTreeMap<&'static str, f64>,
    /// Log-likelihood gain of the best signature (residuals in units of the noise).
    pub gain: f64,
    /// Mean gain of the reference signatures, per two regressors (at least 1: white residuals at the noise).
    pub reference_gain: f64,
    /// Dispersion of the detrended speed residual (variance × long-run factor, at least 1).
    pub dispersion: f64,
    /// The gain (twice the gain for the one-sided stick-slip test) over the dispersion; it must exceed
    /// [`threshold`](Self::threshold), and the gain must also exceed [`REFERENCE_FACTOR`] × the
    /// reference gain.
    pub ratio: f64,
    /// The value [`ratio`](Self::ratio) must exceed: its quantile at level `alpha` under the null.
    pub threshold: f64,
    /// Reference signatures the recording carries.
    pub references: usize,
    /// Whether the probe names its disturbance: enough references, a best signature, the ratio over the
    /// threshold and the gain over [`REFERENCE_FACTOR`] × the reference gain.
    pub flagged: bool,
    /// Stretches [start, end] in s where the fitted signature is largest (the part of each of the three
    /// segments carrying most of its energy where it exceeds a fifth of its peak), largest first.
    pub times_s: Vec<[f64; 2]>,
    /// The segments (0-based) of those stretches.
    pub segments: Vec<usize>,
    /// RMS of the speed residual over those stretches (units of the noise).
    pub rms_ratio: f64,
    /// Samples in those stretches.
    pub samples: usize,
}

/// The countershaft angle at every sample: the measured input shaft speed over the split ratio,
/// integrated over the whole recording (trapezoids; the angle is continuous across the stretches that are
/// not modelled).
pub fn countershaft_angle(rec: &Recording, i_sp: f64) -> Vec<f64> {
    let mut th = Vec::with_capacity(rec.len());
    let mut acc = 0.0;
    for i in 0..rec.len() {
        if i > 0 {
            let dt = (rec.t[i] - rec.t[i - 1]).max(0.0);
            acc += 0.5 * (rec.w_is[i] + rec.w_is[i - 1]) / i_sp * dt;
        }
        th.push(acc);
    }
    th
}

/// Regressors per segment (each a vector over the segment's samples), already divided by the samples'
/// standard deviations like the residual.
type Columns = Vec<Vec<Vec<f64>>>;

/// Project `x` off the per-segment basis (constant, and a time ramp when `ramp`) over the samples `keep`
/// marks (all when `None`); the others are set to zero.
fn detrend(x: &mut [f64], t: &[f64], ramp: bool, keep: Option<&[bool]>) {
    let kept = |k: usize| keep.is_none_or(|m| m[k]);
    let n = (0..x.len()).filter(|&k| kept(k)).count();
    if n == 0 {
        x.iter_mut().for_each(|v| *v = 0.0);
        return;
    }
    let nf = n as f64;
    let tm = (0..x.len()).filter(|&k| kept(k)).map(|k| t[k]).sum::<f64>() / nf;
    let xm = (0..x.len()).filter(|&k| kept(k)).map(|k| x[k]).sum::<f64>() / nf;
    let (mut stt, mut stx) = (0.0, 0.0);
    for k in (0..x.len()).filter(|&k| kept(k)) {
        stt += (t[k] - tm).powi(2);
        stx += (t[k] - tm) * (x[k] - xm);
    }
    let slope = if ramp && stt > 0.0 { stx / stt } else { 0.0 };
    for k in 0..x.len() {
        x[k] = if kept(k) {
            x[k] - xm - slope * (t[k] - tm)
        } else {
            0.0
        };
    }
}

/// Least squares of the residual `r` (per segment) on the columns `x` (one or two): gain ½ r'X(X'X)⁻¹X'r
/// and the coefficients.
fn regress(r: &[Vec<f64>], x: &[Vec<Vec<f64>>]) -> Option<(f64, Vec<f64>)> {
    let k = x.len();
    let mut a = vec![vec![0.0; k]; k];
    let mut b = vec![0.0; k];
    for (s, rs) in r.iter().enumerate() {
        for (i, xi) in x.iter().enumerate() {
            b[i] += xi[s].iter().zip(rs).map(|(u, v)| u * v).sum::<f64>();
            for (j, xj) in x.iter().enumerate() {
                a[i][j] += xi[s].iter().zip(&xj[s]).map(|(u, v)| u * v).sum::<f64>();
            }
        }
    }
    match k {
        1 => {
            if a[0][0] <= MIN_ENERGY {
                return None;
            }
            let c = b[0] / a[0][0];
            Some((0.5 * b[0] * c, vec![c]))
        }
        2 => {
            let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
            if a[0][0] <= MIN_ENERGY || a[1][1] <= MIN_ENERGY || det <= 1e-12 * a[0][0] * a[1][1] {
                return None;
            }
            let c0 = (a[1][1] * b[0] - a[0][1] * b[1]) / det;
            let c1 = (a[0][0] * b[1] - a[1][0] * b[0]) / det;
            Some((0.5 * (c0 * b[0] + c1 * b[1]), vec![c0, c1]))
        }
        _ => None,
    }
}

/// Input-shaft speed residuals of `res` (normalised) with their segments' sample times.
fn speed_residuals(
    rec: &Recording,
    segs: &[Segment],
    res: &[SegResid],
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let r: Vec<Vec<f64>> = res.iter().map(|s| s.w.clone()).collect();
    let t: Vec<Vec<f64>> = segs.iter().map(|s| rec.t[s.i0..s.i1].to_vec()).collect();
    (r, t)
}

/// Where a fitted signature lies: the stretches (the part of a segment where it exceeds a fifth of its
/// peak) of the three segments that carry most of its energy, largest first; those segments; and the RMS
/// of the residual `r` over the stretches with their sample count; empty when no signature was fitted.
#[derive(Default)]
struct Stretches {
    times_s: Vec<[f64; 2]>,
    segments: Vec<usize>,
    rms_ratio: f64,
    samples: usize,
}

fn stretches(rec: &Recording, segs: &[Segment], r: &[Vec<f64>], fitted: &[Vec<f64>]) -> Stretches {
    let mut e: Vec<(f64, usize)> = fitted
        .iter()
        .enumerate()
        .map(|(s, f)| (f.iter().map(|v| v * v).sum::<f64>(), s))
        .collect();
    e.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut out = Stretches {
        times_s: Vec::new(),
        segments: Vec::new(),
        rms_ratio: 0.0,
        samples: 0,
    };
    let mut ss = 0.0;
    for &(en, s) in e.iter().take(3) {
        if en <= 0.0 {
            continue;
        }
        let f = &fitted[s];
        let peak = f.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let first = f.iter().position(|v| v.abs() >= 0.2 * peak).unwrap_or(0);
        let last = f
            .iter()
            .rposition(|v| v.abs() >= 0.2 * peak)
            .unwrap_or(f.len() - 1);
        out.times_s
            .push([rec.t[segs[s].i0 + first], rec.t[segs[s].i0 + last]]);
        out.segments.push(s);
        ss += r[s][first..=last].iter().map(|v| v * v).sum::<f64>();
        out.samples += last + 1 - first;
    }
    if out.samples > 0 {
        out.rms_ratio = (ss / out.samples as f64).sqrt();
    }
    out
}

/// The ripple probe on the input-shaft speed residual `res` of the final model (normalised by `sd_w`,
/// the standard deviation of every sample), at family-wise level `alpha`.
pub fn ripple_probe(
    rec: &Recording,
    segs: &[Segment],
    res: &[SegResid],
    sd_w: &dyn Fn(usize) -> f64,
    i_sp: f64,
    j: f64,
    alpha: f64,
) -> StructureProbe {
    let th = countershaft_angle(rec, i_sp);
    let (mut r, t) = speed_residuals(rec, segs, res);
    for (rs, ts) in r.iter_mut().zip(&t) {
        detrend(rs, ts, false, None);
    }
    let columns = |order: f64| -> Columns {
        let mut cs: Vec<Vec<f64>> = Vec::with_capacity(segs.len());
        let mut sn: Vec<Vec<f64>> = Vec::with_capacity(segs.len());
        for (seg, ts) in segs.iter().zip(&t) {
            let (mut c, mut s) = (Vec::with_capacity(seg.len()), Vec::with_capacity(seg.len()));
            for (i, &th_i) in th.iter().enumerate().take(seg.i1).skip(seg.i0) {
                let w = rec.w_is[i] / i_sp;
                if w > RIPPLE_MIN_RAD_S {
                    let sd = sd_w(i);
                    let ph = order * th_i;
                    c.push(ph.cos() / w / sd);
                    s.push(ph.sin() / w / sd);
                } else {
                    c.push(0.0);
                    s.push(0.0);
                }
            }
            detrend(&mut c, ts, false, None);
            detrend(&mut s, ts, false, None);
            cs.push(c);
            sn.push(s);
        }
        vec![cs, sn]
    };
    let refs: Vec<f64> = RIPPLE_REFERENCE_ORDERS
        .iter()
        .filter_map(|&o| regress(&r, &columns(o)).map(|(g, _)| g))
        .collect();
    let reference_gain = (refs.iter().sum::<f64>() / refs.len().max(1) as f64).max(1.0);
    let mut best: Option<(f64, f64, Vec<f64>, Columns)> = None;
    for &o in &RIPPLE_ORDERS {
        let x = columns(o);
        if let Some((g, c)) = regress(&r, &x) {
            if best.as_ref().is_none_or(|b| g > b.0) {
                best = Some((g, o, c, x));
            }
        }
    }
    // gain / dispersion is χ²(2)/2 under the null: P(> g) = e^(−g) per order, Bonferroni over the orders
    let phi = speed_dispersion(&r);
    let threshold = -(alpha / RIPPLE_ORDERS.len() as f64).ln();
    let mut params = BTreeMap::new();
    let (gain, st) = match &best {
        Some((g, o, c, x)) => {
            // speed ripple coefficient [rad/s · rad/s of the input shaft] → torque amplitude
            let amp = (c[0] * c[0] + c[1] * c[1]).sqrt() * j * o / i_sp;
            params.insert("per_rev", *o);
            params.insert("amplitude_nm", amp);
            let fitted: Vec<Vec<f64>> = (0..segs.len())
                .map(|s| {
                    (0..x[0][s].len())
                        .map(|k| c[0] * x[0][s][k] + c[1] * x[1][s][k])
                        .collect()
                })
                .collect();
            (*g, Some(stretches(rec, segs, &r, &fitted)))
        }
        None => (0.0, None),
    };
    let st = st.unwrap_or_default();
    let ratio = gain / phi;
    StructureProbe {
        id: "countershaft_ripple",
        params,
        gain,
        reference_gain,
        dispersion: phi,
        ratio,
        threshold,
        references: refs.len(),
        flagged: refs.len() >= MIN_REFERENCES
            && best.is_some()
            && ratio > threshold
            && gain > REFERENCE_FACTOR * reference_gain,
        times_s: st.times_s,
        segments: st.segments,
        rms_ratio: st.rms_ratio,
        samples: st.samples,
    }
}

/// The speed lost to an extra friction `bump(ω_cs)` [per N m of magnitude] up to every sample of a segment
/// along the model's trajectory `w_model` (input shaft, rad/s): the input-shaft speed (rad/s) per N m, never
/// more than the model's speed (friction stops a shaft, it does not reverse it), divided by the samples'
/// standard deviations.
fn friction_column(
    rec: &Recording,
    seg: &Segment,
    w_model: &[f64],
    sd_w: &dyn Fn(usize) -> f64,
    i_sp: f64,
    j: f64,
    bump: &dyn Fn(f64) -> f64,
) -> Vec<f64> {
    let mut out = Vec::with_capacity(seg.len());
    let mut lost = 0.0;
    for (k, i) in (seg.i0..seg.i1).enumerate() {
        if k > 0 {
            let dt = (rec.t[i] - rec.t[i - 1]).max(0.0);
            let w0 = w_model[k - 1].max(0.0) / i_sp;
            let w1 = w_model[k].max(0.0) / i_sp;
            if w0 > 0.0 || w1 > 0.0 {
                lost += 0.5 * (bump(w0) + bump(w1)) * dt / j;
            }
        }
        out.push(-(lost * i_sp).min(w_model[k].max(0.0)) / sd_w(i));
    }
    out
}

/// The dispersion of the input-shaft speed residuals (see [`dispersion`]): at least 1.
fn speed_dispersion(r: &[Vec<f64>]) -> f64 {
    let only: Vec<SegResid> = r
        .iter()
        .map(|w| SegResid {
            w: w.clone(),
            p: Vec::new(),
            os: Vec::new(),
            os_gap: Vec::new(),
            sim: Default::default(),
        })
        .collect();
    dispersion(&only)
}

/// How much a probe's gain must exceed the mean gain of its reference signatures: a disturbance outside
/// the library stands out of the recording's own structure, not only out of white noise.
pub const REFERENCE_FACTOR: f64 = 2.0;

/// The stick-slip probe on the input-shaft speed residual `res` of the final model, at family-wise level
/// `alpha`: a one-sided test (friction only decelerates) of a breakaway torque T_s·exp(−(ω_cs/ω_s)²) for
/// each scale in [`STICK_SCALES`] against the residual's dispersion, and against friction bumps centred at
/// higher speeds.
pub fn stick_slip_probe(
    rec: &Recording,
    segs: &[Segment],
    res: &[SegResid],
    sd_w: &dyn Fn(usize) -> f64,
    i_sp: f64,
    j: f64,
    alpha: f64,
) -> StructureProbe {
    let (mut r, t) = speed_residuals(rec, segs, res);
    for (rs, ts) in r.iter_mut().zip(&t) {
        detrend(rs, ts, true, None);
    }
    let phi = speed_dispersion(&r);
    // the model's trajectory (the measured speed where the residuals carry none)
    let w_model: Vec<Vec<f64>> = segs
        .iter()
        .zip(res)
        .map(|(s, x)| {
            if x.sim.w_is.len() == s.len() {
                x.sim.w_is.clone()
            } else {
                rec.w_is[s.i0..s.i1].to_vec()
            }
        })
        .collect();
    let column = |bump: &dyn Fn(f64) -> f64| -> Columns {
        vec![segs
            .iter()
            .zip(&t)
            .zip(&w_model)
            .map(|((seg, ts), wm)| {
                let mut c = friction_column(rec, seg, wm, sd_w, i_sp, j, bump);
                detrend(&mut c, ts, true, None);
                c
            })
            .collect()]
    };
    let refs: Vec<f64> = STICK_REFERENCE_CENTRES
        .iter()
        .filter_map(|&wc| {
            let width = 2.5 + 0.25 * wc;
            regress(&r, &column(&|w: f64| (-((w - wc) / width).powi(2)).exp())).map(|(g, _)| g)
        })
        .collect();
    // twice the gain of a single regressor: 1 on average for white residuals
    let reference_gain = (2.0 * refs.iter().sum::<f64>() / refs.len().max(1) as f64).max(1.0);
    let mut best: Option<(f64, f64, f64, Columns)> = None;
    for &ws in &STICK_SCALES {
        let x = column(&|w: f64| (-(w / ws).powi(2)).exp());
        if let Some((g, c)) = regress(&r, &x) {
            // friction decelerates: only a positive breakaway torque counts
            let g = if c[0] > 0.0 { g } else { 0.0 };
            if best.as_ref().is_none_or(|b| g > b.0) {
                best = Some((g, ws, c[0], x));
            }
        }
    }
    // 2·gain / dispersion is χ²(1) under the null; one-sided, Bonferroni over the scales
    let z = normal_quantile(1.0 - alpha / STICK_SCALES.len() as f64);
    let threshold = z * z;
    let mut params = BTreeMap::new();
    let (gain, st) = match &best {
        Some((g, ws, c, x)) => {
            params.insert("speed_rad_s", *ws);
            params.insert("breakaway_nm", *c);
            let fitted: Vec<Vec<f64>> = x[0]
                .iter()
                .map(|col| col.iter().map(|v| c * v).collect())
                .collect();
            (*g, Some(stretches(rec, segs, &r, &fitted)))
        }
        None => (0.0, None),
    };
    let st = st.unwrap_or_default();
    let ratio = 2.0 * gain / phi;
    StructureProbe {
        id: "stick_slip",
        params,
        gain,
        reference_gain,
        dispersion: phi,
        ratio,
        threshold,
        references: refs.len(),
        flagged: refs.len() >= MIN_REFERENCES
            && gain > 0.0
            && ratio > threshold
            && 2.0 * gain > REFERENCE_FACTOR * reference_gain,
        times_s: st.times_s,
        segments: st.segments,
        rms_ratio: st.rms_ratio,
        samples: st.samples,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SD: f64 = 0.05;
    const I_SP: f64 = 0.95;
    const J: f64 = 0.19;

    /// Gaussian noise from a 64-bit LCG (Box–Muller).
    struct Noise(u64);
    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (u, v) = (self.uniform(), self.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
    }

    /// Six coast-downs of the input shaft from 180 rad/s to rest (8 s each, the last 0.8 s at rest),
    /// separated by 1 s spin-ups that are not modelled.
    fn coast_downs() -> (Recording, Vec<Segment>) {
        let mut t = Vec::new();
        let mut w = Vec::new();
        let mut segs = Vec::new();
        let mut time = 0.0;
        for _ in 0..6 {
            for k in 0..100 {
                t.push(time);
                w.push(180.0 * k as f64 / 100.0);
                time += 0.01;
            }
            let i0 = t.len();
            for k in 0..800 {
                t.push(time);
                w.push((180.0 - 25.0 * k as f64 * 0.01).max(0.0));
                time += 0.01;
            }
            segs.push(Segment { i0, i1: t.len() });
        }
        let n = t.len();
        let rec = Recording {
            t,
            w_is: w,
            w_os: vec![0.0; n],
            p: None,
            clutch_pct: vec![100.0; n],
            cmd: vec![(0.0, 0.0)],
            split_high: Some(false),
            status: None,
            t0_abs: 0.0,
        };
        (rec, segs)
    }

    /// Normalised residuals: white noise plus `signal(i)` [rad/s of the input shaft] at every sample.
    fn residuals(
        rec: &Recording,
        segs: &[Segment],
        seed: u64,
        signal: &dyn Fn(usize) -> f64,
    ) -> Vec<SegResid> {
        let mut nz = Noise(seed);
        segs.iter()
            .map(|s| SegResid {
                w: (s.i0..s.i1).map(|i| nz.normal() + signal(i) / SD).collect(),
                p: Vec::new(),
                os: Vec::new(),
                os_gap: Vec::new(),
                sim: crate::simulate::SimOut {
                    w_is: rec.w_is[s.i0..s.i1].to_vec(),
                    ..Default::default()
                },
            })
            .collect()
    }

    #[test]
    fn a_ripple_locked_to_the_countershaft_is_flagged_and_white_residuals_are_not() {
        let (rec, segs) = coast_downs();
        let sd = |_: usize| SD;
        // a 0.4 N m torque ripple, twice per countershaft revolution: speed −A·cos(2θ)/(J·2·ω_cs)
        let th = countershaft_angle(&rec, I_SP);
        let amp = 0.4;
        let ripple = |i: usize| {
            let w = rec.w_is[i] / I_SP;
            if w > 1.0 {
                -I_SP * amp * (2.0 * th[i] + 0.7).cos() / (J * 2.0 * w)
            } else {
                0.0
            }
        };
        let res = residuals(&rec, &segs, 7, &ripple);
        let p = ripple_probe(&rec, &segs, &res, &sd, I_SP, J, 1e-3);
        assert!(p.flagged, "{p:?}");
        assert_eq!(p.params["per_rev"], 2.0);
        assert!((p.params["amplitude_nm"] / amp - 1.0).abs() < 0.2, "{p:?}");
        assert!(!p.times_s.is_empty() && p.rms_ratio > 1.0);
        for seed in 1..=20 {
            let white = residuals(&rec, &segs, seed, &|_| 0.0);
            let p = ripple_probe(&rec, &segs, &white, &sd, I_SP, J, 1e-3);
            assert!(!p.flagged, "seed {seed}: {p:?}");
            assert!(p.ratio < p.threshold);
        }
    }

    #[test]
    fn a_breakaway_torque_at_low_speed_is_flagged_and_white_residuals_are_not() {
        let (rec, segs) = coast_downs();
        let sd = |_: usize| SD;
        // 0.3 N m of breakaway friction below 2.5 rad/s: the shaft falls behind the nominal model by the
        // speed the extra torque took (integrated on 1 ms steps between the samples)
        let (ts, ws) = (0.3, 2.5);
        let mut lost = vec![0.0; rec.len()];
        for s in &segs {
            let mut acc = 0.0;
            for (i, lost_i) in lost.iter_mut().enumerate().take(s.i1).skip(s.i0 + 1) {
                let steps = 10;
                for q in 0..steps {
                    let f = (q as f64 + 0.5) / steps as f64;
                    let w = (rec.w_is[i - 1] * (1.0 - f) + rec.w_is[i] * f) / I_SP;
                    if w > 0.0 {
                        acc += ts / J * (-(w / ws).powi(2)).exp() * 0.001;
                    }
                }
                *lost_i = if rec.w_is[i] > 0.0 { -acc * I_SP } else { 0.0 };
            }
        }
        let res = residuals(&rec, &segs, 11, &|i| lost[i]);
        let p = stick_slip_probe(&rec, &segs, &res, &sd, I_SP, J, 1e-3);
        assert!(p.flagged, "{p:?}");
        assert!(p.params["breakaway_nm"] > 0.0);
        assert!(!p.times_s.is_empty());
        for seed in 1..=20 {
            let white = residuals(&rec, &segs, seed, &|_| 0.0);
            let p = stick_slip_probe(&rec, &segs, &white, &sd, I_SP, J, 1e-3);
            assert!(!p.flagged, "seed {seed}: {p:?}");
        }
        // extra friction can only decelerate: the opposite sign is not a breakaway torque
        let res = residuals(&rec, &segs, 11, &|i| -lost[i]);
        let p = stick_slip_probe(&rec, &segs, &res, &sd, I_SP, J, 1e-3);
        assert!(!p.flagged, "{p:?}");
    }
}
