//! The diagnosis: the nominal model (all five parameters identified) against the recording, every
//! candidate effect refitted jointly with the nominal parameters on the training segments and judged on the
//! held-out ones, forward selection of pairs and triples with a full refit, and a verdict calibrated against
//! the null distribution that never names an effect to fill a silence.
//!
//! Calibration: an effect must raise the held-out log-likelihood by more than half the χ²(k) quantile at
//! the family-wise level [`ALPHA`] over the candidates tried, after dividing by the dispersion of the
//! extended model's held-out residuals (a quasi-likelihood: residuals correlated by sampling, quantisation
//! or an imperfect integrator count for less). Residual structure (`unexplained`) is judged against a
//! parametric bootstrap of the fitted nominal model with the recording's own noise, sampling scatter and
//! quantisation ([`super::calibrate`]), not against fixed thresholds.

use super::calibrate::{
    chi2_upper, dispersion, excess, null_whiteness, structured, NullWhiteness, REPLICATES,
};
use super::effects::{nominal_fields, Effect, Field, Needs, LIBRARY, PROBES};
use super::fit::{fit, fit_percent, Ctx, FitResult, SegResid};
use super::identify::{Identified, ParamInterval};
use super::locate::{duty_xcorr, locate, whiteness, DutyXcorr, Located, Whiteness};
use super::segment::{split_train_heldout, Segment};
use super::simulate::ModelParams;
use super::structure::{ripple_probe, stick_slip_probe, StructureProbe};
use super::{DiagnoseError, Recording};
use dogsync_physics::params::{rad_s_to_rpm, Params};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;

/// Family-wise probability of accepting an effect on a null recording at one selection step (shared out
/// over the candidates tried, Bonferroni).
pub const ALPHA: f64 = 0.01;
/// Family-wise level of the structure probes: a verdict `unexplained` overrules a named effect or `none`,
/// and slow model-form differences (integrator, chamber thermodynamics) leave drift-like residue that a
/// probe absorbs, so the probes are held to a tenfold stricter level than an effect.
pub const PROBE_ALPHA: f64 = ALPHA / 10.0;
/// Level of the ripple probe's dispersion test: looser than [`PROBE_ALPHA`] because the probe must also
/// stand out of its reference orders (a second condition); on 53 null development recordings the largest
/// gain over the dispersion was 4.7 against the threshold of 6.9 this level gives.
pub const RIPPLE_ALPHA: f64 = 3.0 * PROBE_ALPHA;
/// Parameter significance (|value| / standard error) an effect must reach.
pub const Z_MIN: f64 = 3.0;
/// Levenberg–Marquardt iterations of a model's refit on all segments, started from its training optimum.
const ALL_ITERS: usize = 12;
/// Candidates within this many log-likelihood units (score) of the winner are reported as alternatives
/// (evidence ratio below e³ ≈ 20).
pub const ALT_MARGIN: f64 = 3.0;
/// Most effects named together (forward selection stops earlier when no addition passes).
pub const MAX_EFFECTS: usize = 3;
/// Candidates tried as an addition at each forward step after the first (the best singles).
const FORWARD_POOL: usize = 5;

/// Held-out figures of a model.
#[derive(Debug, Clone, Serialize)]
pub struct Heldout {
    /// RMS of the noise-normalised residual of all signals (1 = sensor noise).
    pub rmse: f64,
    /// RMS of the input shaft speed residual (rpm).
    pub rmse_speed_rpm: f64,
    /// RMS of the chamber pressure residual (kPa), with a sensor.
    pub rmse_pressure_kpa: Option<f64>,
    /// Fit % of the input shaft speed, 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖).
    pub fit_percent_speed: f64,
    /// Fit % of the chamber pressure, with a sensor.
    pub fit_percent_pressure: Option<f64>,
    /// Sum of the squared normalised residuals.
    pub sse: f64,
    /// Number of residuals.
    pub n: usize,
}

/// A candidate as tried.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// Effect identifier, or identifiers joined with `+` for a multi-effect model.
    pub id: String,
    /// Fitted parameters by JSON name.
    pub params: BTreeMap<&'static str, f64>,
    /// Standard errors of the parameters.
    pub uncertainty: BTreeMap<&'static str, f64>,
    /// 95 % intervals (±1.96 standard errors, clipped to the physical range).
    pub interval: BTreeMap<&'static str, [f64; 2]>,
    /// Smallest |value| / standard error of the added effects' parameters (the largest within one effect).
    pub z: f64,
    /// Held-out log-likelihood gain over the model it extends (both fitted on the training segments).
    pub heldout_loglik_gain: f64,
    /// Log-likelihood ratio over the model it extends, both fitted on all segments.
    pub loglik_gain: f64,
    /// Dispersion of the extended model's held-out residuals (1 = white at the sensor noise).
    pub dispersion: f64,
    /// The held-out gain divided by the dispersion.
    pub heldout_quasi_gain: f64,
    /// The likelihood ratio divided by the dispersion, and the threshold it must pass.
    pub quasi_gain: f64,
    /// The threshold the quasi-likelihood gain must pass.
    pub threshold: f64,
    /// Quasi-log-likelihood gain on all segments minus one per parameter (ranking of candidates).
    pub score: f64,
    /// AIC and BIC differences on the training segments (negative = better, quasi-likelihood).
    pub delta_aic: f64,
    /// BIC difference on the training segments (negative = better).
    pub delta_bic: f64,
    /// Held-out normalised RMS of the model it extends.
    pub heldout_rmse_before: f64,
    /// Held-out normalised RMS with the candidate.
    pub heldout_rmse_after: f64,
    /// Whether the candidate passed every test.
    pub accepted: bool,
    /// Levenberg–Marquardt iterations of the best start.
    pub iterations: usize,
}

/// An effect named by the diagnosis.
#[derive(Debug, Clone, Serialize)]
pub struct NamedEffect {
    /// Effect identifier.
    pub id: String,
    /// Fitted parameters by JSON name.
    pub params: BTreeMap<&'static str, f64>,
    /// Standard errors of the parameters.
    pub uncertainty: BTreeMap<&'static str, f64>,
    /// 95 % intervals of the parameters.
    pub interval: BTreeMap<&'static str, [f64; 2]>,
    /// Held-out normalised RMS without the effect.
    pub heldout_rmse_before: f64,
    /// Held-out normalised RMS with the effect.
    pub heldout_rmse_after: f64,
    /// Held-out input shaft speed RMS without the effect (rpm).
    pub heldout_rmse_speed_rpm_before: f64,
    /// Held-out input shaft speed RMS with the effect (rpm).
    pub heldout_rmse_speed_rpm_after: f64,
    /// Held-out chamber pressure RMS without the effect (kPa), with a sensor.
    pub heldout_rmse_pressure_kpa_before: Option<f64>,
    /// Held-out chamber pressure RMS with the effect (kPa), with a sensor.
    pub heldout_rmse_pressure_kpa_after: Option<f64>,
    /// Held-out fit % of the input shaft speed without the effect.
    pub fit_percent_before: f64,
    /// Held-out fit % of the input shaft speed with the effect.
    pub fit_percent_after: f64,
    /// Held-out log-likelihood gain of the effect.
    pub heldout_loglik_gain: f64,
    /// The held-out gain divided by the dispersion.
    pub heldout_quasi_gain: f64,
    /// The threshold the quasi-likelihood gain had to pass.
    pub threshold: f64,
    /// AIC difference on the training segments (negative = better).
    pub delta_aic: f64,
    /// BIC difference on the training segments (negative = better).
    pub delta_bic: f64,
    /// Residual whiteness per signal with the effect.
    pub whiteness_after: Vec<Whiteness>,
    /// The nominal parameters refitted together with the effect.
    pub nominal_refit: BTreeMap<&'static str, f64>,
    /// What the effect is, in a sentence.
    pub physics: &'static str,
    /// What an engineer does about it.
    pub action: &'static str,
}

/// A candidate the recording does not tell apart from a named effect (or, with `unexplained`, one that
/// explains part of the structure), with the evidence for it.
#[derive(Debug, Clone, Serialize)]
pub struct Alternative {
    /// Effect identifier.
    pub id: String,
    /// The named effect it competes with ("" when none was named).
    pub instead_of: String,
    /// Fitted parameters by JSON name.
    pub params: BTreeMap<&'static str, f64>,
    /// 95 % intervals of the parameters.
    pub interval: BTreeMap<&'static str, [f64; 2]>,
    /// Held-out log-likelihood gain.
    pub heldout_loglik_gain: f64,
    /// Its ranking score (quasi-log-likelihood gain minus one per parameter).
    pub score: f64,
    /// Score of the named effect minus this one's (log-likelihood units).
    pub score_gap: f64,
    /// exp(score gap): how much more likely the named effect is.
    pub evidence_ratio: f64,
    /// Smallest |value| / standard error of its parameters.
    pub z: f64,
}

/// A library effect not tried, and why (the recording cannot show it).
#[derive(Debug, Clone, Serialize)]
pub struct Skipped {
    /// Effect identifier.
    pub id: &'static str,
    /// Why it was not tried.
    pub reason: &'static str,
}

/// The whole diagnosis (serialised as the `diagnose --json` output).
#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    /// `effect` (effects named), `unexplained` (structure left that the library does not explain) or `none`.
    pub verdict: &'static str,
    /// The effects named, in order of selection.
    pub effects: Vec<NamedEffect>,
    /// Where the nominal model misfits most.
    pub located: Vec<Located>,
    /// The verdict in sentences.
    pub explanation: String,
    /// Look-alikes of the named effects within [`ALT_MARGIN`], with their evidence.
    pub alternatives: Vec<Alternative>,
    /// Residual whiteness per signal of the nominal model.
    pub whiteness: Vec<Whiteness>,
    /// Null distribution of the whiteness statistics (parametric bootstrap of the fitted nominal model).
    pub null_whiteness: Vec<NullWhiteness>,
    /// Cross-correlation of the nominal residuals with the duty changes.
    pub duty_xcorr: Vec<DutyXcorr>,
    /// Single-effect candidates as tried.
    pub candidates: Vec<Candidate>,
    /// Multi-effect models tried by the forward selection.
    pub pairs: Vec<Candidate>,
    /// Library effects not tried.
    pub skipped: Vec<Skipped>,
    /// Residual-structure probes for physics outside the library (countershaft ripple, stick-slip) on the
    /// final model's input-shaft speed residual.
    pub structure_probes: Vec<StructureProbe>,
    /// The five nominal parameters identified from all segments, with 95 % intervals and whether the
    /// recording determines them.
    pub nominal: BTreeMap<&'static str, ParamInterval>,
    /// Held-out figures of the nominal model.
    pub nominal_heldout: Heldout,
    /// Held-out figures of the final model.
    pub final_heldout: Heldout,
    /// Residual whiteness per signal of the final model.
    pub final_whiteness: Vec<Whiteness>,
    /// Sensor noise levels estimated from the recording.
    pub noise: super::fit::Noise,
    /// Whether the recording has the chamber pressure sensor.
    pub pressure_sensor: bool,
    /// Number of modelled stretches.
    pub segments: usize,
    /// Stretches used for fitting.
    pub train_segments: usize,
    /// Stretches held out for judging.
    pub heldout_segments: usize,
    /// Wall-clock time of the diagnosis (s).
    pub seconds: f64,
    /// The final model's parameters (nominal and effects), for `--write-params`.
    #[serde(skip)]
    pub model: ModelParams,
    /// Models for the plot: (nominal on all segments, final on all segments).
    #[serde(skip)]
    pub plot: Option<PlotData>,
}

/// What the SVG needs.
#[derive(Debug, Clone)]
pub struct PlotData {
    /// The modelled stretches.
    pub segments: Vec<Segment>,
    /// Residuals of the nominal model per stretch.
    pub nominal: Vec<SegResid>,
    /// Residuals of the final model per stretch.
    pub extended: Vec<SegResid>,
    /// Stretches to draw (at most two, those that misfit most).
    pub focus: Vec<usize>,
}

type ParamMaps = (
    BTreeMap<&'static str, f64>,
    BTreeMap<&'static str, f64>,
    BTreeMap<&'static str, [f64; 2]>,
);

fn param_map(fr: &FitResult, effect: &Effect) -> ParamMaps {
    let mut v = BTreeMap::new();
    let mut u = BTreeMap::new();
    let mut iv = BTreeMap::new();
    for (name, f, _) in effect.params {
        if let Some(k) = fr.free.iter().position(|x| x == f) {
            let x = f.get(&fr.params);
            let se = fr.se[k];
            let (_, lo, hi) = f.scale_bounds();
            v.insert(*name, x);
            u.insert(*name, se);
            iv.insert(*name, [(x - 1.96 * se).max(lo), (x + 1.96 * se).min(hi)]);
        }
    }
    (v, u, iv)
}

fn nominal_map(m: &ModelParams) -> BTreeMap<&'static str, f64> {
    nominal_fields()
        .iter()
        .map(|f| (f.json_name(), f.get(m)))
        .collect()
}

fn heldout(ctx: &Ctx, m: &ModelParams, segs: &[Segment]) -> (Heldout, Vec<SegResid>) {
    let r = ctx.resid_all(m, segs);
    let sse: f64 = r.iter().map(|s| s.sse()).sum();
    let n: usize = r.iter().map(|s| s.n()).sum();
    let rec = ctx.rec;
    let (mut yw, mut hw, mut yp, mut hp) = (vec![], vec![], vec![], vec![]);
    let mut sw = 0.0;
    let mut nw = 0usize;
    let mut sp = 0.0;
    for (seg, s) in segs.iter().zip(&r) {
        for k in 0..seg.len() {
            yw.push(rec.w_is[seg.i0 + k]);
            hw.push(s.sim.w_is[k]);
            sw += (rec.w_is[seg.i0 + k] - s.sim.w_is[k]).powi(2);
            nw += 1;
        }
        if let (Some(p), Some(_)) = (&rec.p, ctx.noise.p) {
            for k in 0..seg.len() {
                yp.push(p[seg.i0 + k]);
                hp.push(s.sim.p[k]);
                sp += (p[seg.i0 + k] - s.sim.p[k]).powi(2);
            }
        }
    }
    let has_p = !yp.is_empty();
    (
        Heldout {
            rmse: (sse / n.max(1) as f64).sqrt(),
            rmse_speed_rpm: rad_s_to_rpm((sw / nw.max(1) as f64).sqrt()),
            rmse_pressure_kpa: has_p.then(|| (sp / yp.len() as f64).sqrt() / 1000.0),
            fit_percent_speed: fit_percent(&yw, &hw),
            fit_percent_pressure: has_p.then(|| fit_percent(&yp, &hp)),
            sse,
            n,
        },
        r,
    )
}

/// A fitted model: its effects, training fit and held-out figures.
#[derive(Clone)]
struct Tried {
    effects: Vec<&'static Effect>,
    /// Fit on the training segments (judged on the held-out ones).
    fr: FitResult,
    /// The same model refitted on all segments from the training optimum (the likelihood-ratio test,
    /// the parameters and their standard errors).
    fa: FitResult,
    /// Residuals of `fa` on all segments (its dispersion scales the likelihood ratio).
    all_res: Vec<SegResid>,
    held: Heldout,
    held_res: Vec<SegResid>,
    /// Significance of each effect (largest |value|/se among its parameters, all-segment fit), in
    /// `effects` order.
    z_each: Vec<f64>,
}

impl Tried {
    fn train_sse(&self) -> f64 {
        self.fr.sse
    }
}

fn try_model(
    ctx: &Ctx,
    train: &[Segment],
    held: &[Segment],
    all: &[Segment],
    start: &ModelParams,
    effects: &[&'static Effect],
    extra_starts: &[ModelParams],
) -> Tried {
    let mut free = nominal_fields();
    let mut new_fields: Vec<(Field, f64)> = Vec::new();
    for e in effects {
        for (_, f, s0) in e.params {
            if f.get(start) == 0.0 {
                new_fields.push((*f, *s0));
            }
            free.push(*f);
        }
    }
    // multi-start over the new effect parameters: start value ×{1/100, 1/10, 1, 10} (±scale for 0)
    let mut starts: Vec<ModelParams> = [0.01, 0.1, 1.0, 10.0]
        .iter()
        .map(|mult| {
            let mut m = start.clone();
            for (f, s0) in &new_fields {
                let (scale, lo, hi) = f.scale_bounds();
                let v = if *s0 == 0.0 {
                    (mult - 1.0) * scale * 2.0
                } else {
                    s0 * mult
                };
                f.set(&mut m, v.clamp(lo, hi));
            }
            m
        })
        .collect();
    if new_fields.is_empty() {
        starts.truncate(1);
    }
    starts.extend(extra_starts.iter().cloned());
    let n_starts = starts.len();
    // a few iterations from every start, then the best one to convergence
    let fr = starts[..n_starts]
        .par_iter()
        .map(|m| fit(ctx, train, m, &free, if n_starts > 1 { 6 } else { 40 }))
        .min_by(|a, b| a.sse.total_cmp(&b.sse))
        .expect("one start");
    let fr = if n_starts > 1 && fr.iterations >= 6 {
        fit(ctx, train, &fr.params, &free, 34)
    } else {
        fr
    };
    // the likelihood-ratio test uses every segment: refit from the training optimum (close to the
    // all-segment one, so a few iterations converge)
    let fa = fit(ctx, all, &fr.params, &free, ALL_ITERS);
    let (h, r) = heldout(ctx, &fr.params, held);
    let all_res = ctx.resid_all(&fa.params, all);
    let z_each = effects
        .iter()
        .map(|e| {
            e.params
                .iter()
                .filter_map(|(_, f, _)| {
                    let k = free.iter().position(|x| x == f)?;
                    let se = fa.se[k];
                    Some(if se > 0.0 && se.is_finite() {
                        f.get(&fa.params).abs() / se
                    } else {
                        0.0
                    })
                })
                .fold(0.0, f64::max)
        })
        .collect();
    Tried {
        effects: effects.to_vec(),
        fr,
        fa,
        all_res,
        held: h,
        held_res: r,
        z_each,
    }
}

/// A start that shares what one effect alone absorbed between it and the effects already named: each named
/// effect's parameters at half their value in `cur`, the added effect's at half of its own single fit
/// (`single`). Look-alikes each absorb the other when fitted alone (a dead time takes a speed-sensor lag's
/// delay, a thermal chamber a leak's pressure loss); continued from the first effect's optimum, the added
/// one sits at its bound of zero where the gradient holds it, so the joint optimum is also approached
/// from between the two.
fn shared_start(
    cur: &ModelParams,
    named: &[&'static Effect],
    added: &'static Effect,
    single: &ModelParams,
) -> ModelParams {
    let mut m = cur.clone();
    for e in named {
        for (_, f, _) in e.params {
            let (_, lo, hi) = f.scale_bounds();
            f.set(&mut m, (0.5 * f.get(cur)).clamp(lo, hi));
        }
    }
    for (_, f, _) in added.params {
        let (_, lo, hi) = f.scale_bounds();
        f.set(&mut m, (0.5 * f.get(single)).clamp(lo, hi));
    }
    m
}

/// The model a candidate extends.
struct Base<'a> {
    held: &'a Heldout,
    train_sse: f64,
    n_train: usize,
    /// Its SSE fitted on all segments.
    all_sse: f64,
}

/// Judge `t` against `base`: the effects added are `t.effects[n_old..]`, `tests` candidates were tried at
/// this step (for the family-wise level), log-likelihoods divided by the dispersion `phi`.
fn judge_model(t: &Tried, base: &Base, n_old: usize, tests: usize, phi: f64) -> Candidate {
    let added = &t.effects[n_old..];
    let k: usize = added.iter().map(|e| e.params.len()).sum();
    let kf = k as f64;
    let gain = (base.held.sse - t.held.sse) / 2.0;
    let gain_q = gain / phi;
    let train_gain_q = (base.train_sse - t.train_sse()) / (2.0 * phi);
    // nested likelihood ratio on all segments, both models fitted there
    let lr = (base.all_sse - t.fa.sse) / 2.0;
    let lr_q = lr / phi;
    let d_aic = -2.0 * train_gain_q + 2.0 * kf;
    let d_bic = -2.0 * train_gain_q + kf * (base.n_train.max(2) as f64).ln();
    let threshold = chi2_upper(k, ALPHA / tests.max(1) as f64) / 2.0;
    let z = t.z_each[n_old..]
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let z = if z.is_finite() { z } else { 0.0 };
    let last = t.effects.last().expect("effect");
    let (params, uncertainty, interval) = param_map(&t.fa, last);
    Candidate {
        id: added.iter().map(|e| e.id).collect::<Vec<_>>().join("+"),
        params,
        uncertainty,
        interval,
        z,
        heldout_loglik_gain: gain,
        loglik_gain: lr,
        dispersion: phi,
        heldout_quasi_gain: gain_q,
        quasi_gain: lr_q,
        threshold,
        // ranked on the model's own dispersion: of two models with the same likelihood, the one that leaves
        // whiter residuals (the right signature) ranks higher
        score: (lr_q - kf) / dispersion(&t.all_res),
        delta_aic: d_aic,
        delta_bic: d_bic,
        heldout_rmse_before: base.held.rmse,
        heldout_rmse_after: t.held.rmse,
        iterations: t.fr.iterations,
        accepted: accept(lr_q, threshold, z, gain),
    }
}

/// The acceptance rule of an effect: the quasi-likelihood ratio on all segments (`lr_q`, both models
/// fitted there) above its threshold, the effect's parameter at least [`Z_MIN`] standard errors from zero
/// (`z`), and a model fitted on the training segments alone that predicts the held-out ones better than the
/// model it extends (`heldout_gain` > 0: the improvement generalises).
pub fn accept(lr_q: f64, threshold: f64, z: f64, heldout_gain: f64) -> bool {
    lr_q > threshold && z > Z_MIN && heldout_gain > 0.0
}

/// One step of the chosen chain.
struct Step {
    tried: Tried,
    cand: Candidate,
    before: Heldout,
}

fn alternative(c: &Candidate, best: &Candidate) -> Alternative {
    let gap = best.score - c.score;
    Alternative {
        id: c.id.clone(),
        instead_of: best.id.clone(),
        params: c.params.clone(),
        interval: c.interval.clone(),
        heldout_loglik_gain: c.heldout_loglik_gain,
        score: c.score,
        score_gap: gap,
        evidence_ratio: gap.exp(),
        z: c.z,
    }
}

/// Run the diagnosis on a bench recording.
pub fn diagnose(rec: &Recording, p: &Params) -> Result<Diagnosis, DiagnoseError> {
    diagnose_rig(rec, p, dogsync_physics::params::Rig::Bench)
}

/// Run the diagnosis on a recording made on `rig` (the output-side inertia of `output_shaft_load`).
pub fn diagnose_rig(
    rec: &Recording,
    p: &Params,
    rig: dogsync_physics::params::Rig,
) -> Result<Diagnosis, DiagnoseError> {
    let t_start = std::time::Instant::now();
    let id: Identified = super::identify::identify_rig(rec, p, rig)?;
    let id_secs = t_start.elapsed().as_secs_f64();
    let pressure = rec.p.is_some();
    let segs = id.segments.clone();
    if segs.len() < 2 {
        return Err(DiagnoseError::FewSegments {
            found: segs.len(),
            need: 2,
        });
    }
    let ctx = Ctx::new(rec, &id.consts, id.noise).with_segments(&segs);
    // locate on the nominal model identified from all segments
    let nominal_all = ctx.resid_all(&id.refined.params, &segs);
    let w_split = {
        let mut v: Vec<f64> = segs
            .iter()
            .flat_map(|s| rec.w_is[s.i0..s.i1].iter().copied())
            .filter(|w| *w > 1.0)
            .collect();
        v.sort_by(|a, b| a.total_cmp(b));
        v.get(v.len() / 2).copied().unwrap_or(100.0)
    };
    let phases = super::segment::phases(rec, w_split);
    let located = locate(rec, &segs, &nominal_all, &phases);
    let white_nominal = whiteness(&nominal_all);
    let null_white = null_whiteness(
        &ctx,
        &segs,
        &nominal_all,
        REPLICATES,
        0x5eed ^ rec.len() as u64,
    );
    let nominal_structured = structured(&white_nominal, &null_white);
    let xcorr = duty_xcorr(rec, &segs, &nominal_all);

    let (tr, ho) = split_train_heldout(segs.len());
    let train: Vec<Segment> = tr.iter().map(|&k| segs[k]).collect();
    let held: Vec<Segment> = ho.iter().map(|&k| segs[k]).collect();
    let nom_fields = nominal_fields();
    let nominal_train = fit(&ctx, &train, &id.refined.params, &nom_fields, 30);
    let (nom_held, nom_held_res) = heldout(&ctx, &nominal_train.params, &held);
    let n_train = nominal_train.n;
    // the nominal model on all segments (continued from the identification so that it is converged as
    // far as the extended models' refits are)
    let nominal_all_fit = fit(&ctx, &segs, &id.refined.params, &nom_fields, ALL_ITERS);
    let nom_base = Base {
        held: &nom_held,
        train_sse: nominal_train.sse,
        n_train,
        all_sse: nominal_all_fit.sse,
    };

    // applicable candidates
    let turning = id.noise.w_os.is_some();
    let mut skipped = Vec::new();
    let applicable: Vec<&'static Effect> = LIBRARY
        .iter()
        .filter(|e| match e.needs {
            Needs::Nothing => true,
            Needs::PressureSensor if pressure => true,
            Needs::PressureSensor => {
                skipped.push(Skipped {
                    id: e.id,
                    reason: "needs a chamber pressure sensor (0xFFFF in the recording)",
                });
                false
            }
            Needs::TurningOutputShaft if turning => true,
            Needs::TurningOutputShaft => {
                skipped.push(Skipped {
                    id: e.id,
                    reason: "the output shaft is held in this recording",
                });
                false
            }
            Needs::Statistics => {
                skipped.push(Skipped {
                    id: e.id,
                    reason: "applies to engagement statistics (diagnose --stats)",
                });
                false
            }
        })
        .collect();

    let singles: Vec<Tried> = applicable
        .par_iter()
        .map(|e| {
            try_model(
                &ctx,
                &train,
                &held,
                &segs,
                &nominal_train.params,
                &[*e],
                &[],
            )
        })
        .collect();
    let n_app = singles.len();
    let cands: Vec<Candidate> = singles
        .iter()
        .map(|t| judge_model(t, &nom_base, 0, n_app, 1.0))
        .collect();
    let mut order: Vec<usize> = (0..n_app).collect();
    order.sort_by(|&a, &b| cands[b].score.total_cmp(&cands[a].score));
    let debug = tracing::enabled!(tracing::Level::DEBUG);
    if debug {
        tracing::debug!("identified in {:.2} s; singles at {:.2} s; nominal structured {nominal_structured} white {:?} null {:?}", id_secs, t_start.elapsed().as_secs_f64(), white_nominal.iter().map(|w| (w.ljung_box_q, w.low_freq_ratio, w.rms_ratio)).collect::<Vec<_>>(), null_white.iter().map(|n| (n.ljung_box_crit, n.low_freq_crit)).collect::<Vec<_>>());
        for &k in &order {
            let c = &cands[k];
            tracing::debug!("  {:24} acc {} lr {:8.1} gq {:8.1} thr {:5.1} phi {:5.2} score {:8.1} z {:6.1} dbic {:8.1} rmse {:.3}->{:.3} {:?}", c.id, c.accepted, c.quasi_gain, c.heldout_quasi_gain, c.threshold, c.dispersion, c.score, c.z, c.delta_bic, c.heldout_rmse_before, c.heldout_rmse_after, c.params);
        }
    }

    let mut chain: Vec<Step> = Vec::new();
    let mut pairs_out: Vec<Candidate> = Vec::new();
    let mut alternatives: Vec<Alternative> = Vec::new();
    // first effect: the best accepted single by score; accepted look-alikes close to it are alternatives
    if let Some(&best) = order.iter().find(|&&k| cands[k].accepted) {
        for &k in &order {
            if k != best && cands[k].accepted {
                alternatives.push(alternative(&cands[k], &cands[best]));
            }
        }
        chain.push(Step {
            tried: singles[best].clone(),
            cand: cands[best].clone(),
            before: nom_held.clone(),
        });
    } else if order.len() >= 2 {
        // no single effect suffices: the two most promising together (each may be too small alone)
        let (a, b) = (order[0], order[1]);
        if cands[a].heldout_loglik_gain > 0.0 && cands[b].heldout_loglik_gain > 0.0 {
            let t = try_model(
                &ctx,
                &train,
                &held,
                &segs,
                &nominal_train.params,
                &[singles[a].effects[0], singles[b].effects[0]],
                &[shared_start(
                    &singles[a].fr.params,
                    &singles[a].effects,
                    singles[b].effects[0],
                    &singles[b].fr.params,
                )],
            );
            let c = judge_model(&t, &nom_base, 0, n_app * (n_app - 1) / 2, 1.0);
            pairs_out.push(c.clone());
            if tracing::enabled!(tracing::Level::DEBUG) {
                tracing::debug!(
                    "  fallback pair {} acc {} lr {:.1} gq {:.1} thr {:.1} z {:.1}",
                    c.id,
                    c.accepted,
                    c.quasi_gain,
                    c.heldout_quasi_gain,
                    c.threshold,
                    c.z
                );
            }
            if c.accepted {
                let mut ca = cands[a].clone();
                ca.id = singles[a].effects[0].id.to_string();
                // judged jointly with the second (the pair's gain is confirmed below)
                ca.threshold = 0.0;
                chain.push(Step {
                    tried: singles[a].clone(),
                    cand: ca,
                    before: nom_held.clone(),
                });
                let before = singles[a].held.clone();
                chain.push(Step {
                    tried: t,
                    cand: c,
                    before,
                });
            }
        }
    }
    // forward selection: add the best accepted effect among the most promising remaining singles, with
    // all parameters refitted, while one passes on the held-out segments
    while !chain.is_empty() && chain.len() < MAX_EFFECTS {
        let cur = &chain.last().expect("chain").tried;
        let pool: Vec<usize> = order
            .iter()
            .copied()
            .filter(|&k| !cur.effects.iter().any(|e| e.id == singles[k].effects[0].id))
            .take(FORWARD_POOL)
            .collect();
        if pool.is_empty() {
            break;
        }
        let tries: Vec<Tried> = pool
            .par_iter()
            .map(|&k| {
                let mut eff = cur.effects.clone();
                eff.push(singles[k].effects[0]);
                let shared = shared_start(
                    &cur.fr.params,
                    &cur.effects,
                    singles[k].effects[0],
                    &singles[k].fr.params,
                );
                try_model(&ctx, &train, &held, &segs, &cur.fr.params, &eff, &[shared])
            })
            .collect();
        let base = Base {
            held: &cur.held,
            train_sse: cur.train_sse(),
            n_train,
            all_sse: cur.fa.sse,
        };
        let n_old = cur.effects.len();
        let judged: Vec<Candidate> = tries
            .iter()
            .map(|t| {
                let mut c = judge_model(t, &base, n_old, pool.len(), 1.0);
                // the effects already named must stay significant in the larger model
                if t.z_each[..n_old].iter().any(|z| *z < Z_MIN) {
                    c.accepted = false;
                }
                c
            })
            .collect();
        let best = (0..tries.len())
            .filter(|&j| judged[j].accepted)
            .max_by(|&a, &b| judged[a].score.total_cmp(&judged[b].score));
        for (t, c) in tries.iter().zip(&judged) {
            let mut c = c.clone();
            c.id = t.effects.iter().map(|e| e.id).collect::<Vec<_>>().join("+");
            pairs_out.push(c);
        }
        if debug {
            for (t, c) in tries.iter().zip(&judged) {
                tracing::debug!("  step {} {:40} acc {} lr {:8.1} gq {:8.1} thr {:5.1} phi {:5.2} score {:8.1} z {:6.1} zold {:?} {:?}", chain.len(), t.effects.iter().map(|e| e.id).collect::<Vec<_>>().join("+"), c.accepted, c.quasi_gain, c.heldout_quasi_gain, c.threshold, c.dispersion, c.score, c.z, &t.z_each, c.params);
            }
        }
        let Some(j) = best else { break };
        for (i, c) in judged.iter().enumerate() {
            if i != j && c.accepted {
                alternatives.push(alternative(c, &judged[j]));
            }
        }
        let before = cur.held.clone();
        let t = tries.into_iter().nth(j).expect("best");
        chain.push(Step {
            tried: t,
            cand: judged[j].clone(),
            before,
        });
    }

    // confirmation: the chain was selected on the plain likelihood; every step's held-out gain must still
    // pass its threshold after dividing by the dispersion of the final model's held-out residuals (what is
    // left correlated or over-dispersed after all named effects counts for less); the chain ends before
    // the first step that does not
    while let Some(last) = chain.last() {
        // the dispersion of the final model fitted on all segments, where the likelihood ratios are taken
        let phi = dispersion(&last.tried.all_res);
        let parts = debug.then(|| super::calibrate::dispersion_parts(&last.tried.all_res));
        let keep = chain
            .iter()
            .position(|st| st.cand.loglik_gain / phi <= st.cand.threshold)
            .unwrap_or(chain.len());
        for st in chain.iter_mut() {
            st.cand.dispersion = phi;
            st.cand.heldout_quasi_gain = st.cand.heldout_loglik_gain / phi;
            st.cand.quasi_gain = st.cand.loglik_gain / phi;
        }
        if keep == chain.len() {
            break;
        }
        if debug {
            tracing::debug!(
                "  confirmation: dispersion {phi:.2} {:?} (nominal {:?}), chain cut to {keep}",
                parts,
                super::calibrate::dispersion_parts(&ctx.resid_all(&nominal_all_fit.params, &segs))
            );
        }
        chain.truncate(keep);
    }
    let named: Vec<String> = chain
        .iter()
        .map(|st| st.tried.effects.last().expect("effect").id.to_string())
        .collect();
    alternatives.retain_mut(|a| {
        a.evidence_ratio = a.score_gap.exp();
        named.contains(&a.instead_of) && !named.contains(&a.id) && a.score_gap < ALT_MARGIN
    });
    let final_tried: Option<&Tried> = chain.last().map(|s| &s.tried);
    let final_params = final_tried
        .map(|t| t.fa.params.clone())
        .unwrap_or_else(|| id.refined.params.clone());
    let (final_held, final_res) = match final_tried {
        Some(t) => (t.held.clone(), t.held_res.clone()),
        None => (nom_held.clone(), nom_held_res.clone()),
    };
    let final_white = whiteness(&final_res);
    let extended_all = ctx.resid_all(&final_params, &segs);
    let final_white_all = whiteness(&extended_all);

    // structure probes (physics outside the library) on top of the final model, judged like an effect;
    // and, when effects were named, alone against the nominal model: a probe that explains the recording
    // better than the first named effect does means that effect only stood in for it
    let (probe_base, probe_start, probe_effects, probe_phi) = match final_tried {
        Some(t) => (
            Base {
                held: &t.held,
                train_sse: t.train_sse(),
                n_train,
                all_sse: t.fa.sse,
            },
            t.fr.params.clone(),
            t.effects.clone(),
            dispersion(&t.all_res),
        ),
        None => (
            Base {
                held: &nom_held,
                train_sse: nominal_train.sse,
                n_train,
                all_sse: nominal_all_fit.sse,
            },
            nominal_train.params.clone(),
            Vec::new(),
            dispersion(&ctx.resid_all(&nominal_all_fit.params, &segs)),
        ),
    };
    let n_old = probe_effects.len();
    let on_top: Vec<Candidate> = PROBES
        .par_iter()
        .map(|e| {
            let mut eff = probe_effects.clone();
            eff.push(e);
            let t = try_model(&ctx, &train, &held, &segs, &probe_start, &eff, &[]);
            // in the same family as the library's candidates (Bonferroni over both), at PROBE_ALPHA
            let tests = ((n_app + PROBES.len()) as f64 * ALPHA / PROBE_ALPHA).round() as usize;
            let mut c = judge_model(&t, &probe_base, n_old, tests, probe_phi);
            c.id = e.id.to_string();
            c
        })
        .collect();
    let alone: Vec<Candidate> = match chain.first() {
        Some(first) => PROBES
            .par_iter()
            .map(|e| {
                let t = try_model(&ctx, &train, &held, &segs, &nominal_train.params, &[e], &[]);
                let tests = ((n_app + PROBES.len()) as f64 * ALPHA / PROBE_ALPHA).round() as usize;
                let mut c = judge_model(&t, &nom_base, 0, tests, 1.0);
                c.accepted = c.accepted && c.score > first.cand.score;
                c
            })
            .collect(),
        None => Vec::new(),
    };
    if debug {
        for c in on_top.iter().chain(&alone) {
            tracing::debug!("  probe {:24} acc {} lr {:8.1} gq {:8.1} thr {:5.1} phi {:5.2} score {:8.1} z {:6.1} {:?}", c.id, c.accepted, c.quasi_gain, c.heldout_quasi_gain, c.threshold, c.dispersion, c.score, c.z, c.params);
        }
    }
    let probe_hits: Vec<Candidate> = on_top
        .into_iter()
        .chain(alone)
        .filter(|c| c.accepted)
        .collect();
    // disturbances outside the library that no fitted parameter can absorb, looked for in the final
    // model's speed residual against reference signatures of the same recording
    let sd_w = |i: usize| ctx.sd_w(i);
    let structure_probes = vec![
        ripple_probe(
            rec,
            &segs,
            &extended_all,
            &sd_w,
            id.consts.i_sp,
            id.consts.j,
            RIPPLE_ALPHA,
        ),
        stick_slip_probe(
            rec,
            &segs,
            &extended_all,
            &sd_w,
            id.consts.i_sp,
            id.consts.j,
            PROBE_ALPHA,
        ),
    ];
    if debug {
        for sp in &structure_probes {
            tracing::debug!(
                "  structure {:20} flagged {} ratio {:8.2} thr {:6.2} gain {:8.1} ref {:6.2} ({}) {:?}",
                sp.id,
                sp.flagged,
                sp.ratio,
                sp.threshold,
                sp.gain,
                sp.reference_gain,
                sp.references,
                sp.params
            );
        }
    }
    let structure_hits: Vec<&StructureProbe> =
        structure_probes.iter().filter(|sp| sp.flagged).collect();

    // named effects with before/after figures; parameters and intervals from the final (full) model
    let mut effects = Vec::new();
    if let Some(ft) = final_tried {
        for (pos, st) in chain.iter().enumerate() {
            let e = ft.effects[pos];
            let after = &st.tried.held;
            let (params, uncertainty, interval) = param_map(&ft.fa, e);
            effects.push(NamedEffect {
                id: e.id.to_string(),
                params,
                uncertainty,
                interval,
                heldout_rmse_before: st.before.rmse,
                heldout_rmse_after: after.rmse,
                heldout_rmse_speed_rpm_before: st.before.rmse_speed_rpm,
                heldout_rmse_speed_rpm_after: after.rmse_speed_rpm,
                heldout_rmse_pressure_kpa_before: st.before.rmse_pressure_kpa,
                heldout_rmse_pressure_kpa_after: after.rmse_pressure_kpa,
                fit_percent_before: st
                    .before
                    .fit_percent_pressure
                    .unwrap_or(st.before.fit_percent_speed),
                fit_percent_after: after
                    .fit_percent_pressure
                    .unwrap_or(after.fit_percent_speed),
                heldout_loglik_gain: st.cand.heldout_loglik_gain,
                heldout_quasi_gain: st.cand.heldout_quasi_gain,
                threshold: st.cand.threshold,
                delta_aic: st.cand.delta_aic,
                delta_bic: st.cand.delta_bic,
                whiteness_after: whiteness(&st.tried.held_res),
                nominal_refit: nominal_map(&ft.fa.params),
                physics: e.physics,
                action: e.action,
            });
        }
    }

    // structure left beyond the null distribution after the named effects, and not mostly removed by them:
    // the effects found are part of the story at best
    let residual_left = structured(&final_white_all, &null_white);
    if debug {
        tracing::debug!("final white {:?} residual_left {residual_left} excess final {:.3} nominal {:.3}; {:.2} s", final_white_all.iter().map(|w| (w.ljung_box_q, w.low_freq_ratio, w.rms_ratio)).collect::<Vec<_>>(), excess(&final_white_all), excess(&white_nominal), t_start.elapsed().as_secs_f64());
    }
    let mostly_unexplained =
        residual_left && excess(&final_white_all) > 0.5 * excess(&white_nominal);
    let verdict = if !probe_hits.is_empty() || !structure_hits.is_empty() {
        "unexplained"
    } else if !effects.is_empty() && !mostly_unexplained {
        "effect"
    } else if !effects.is_empty() || nominal_structured {
        "unexplained"
    } else {
        "none"
    };
    if verdict == "unexplained" && !effects.is_empty() {
        // what was fitted stays visible as partial explanations
        for st in &chain {
            alternatives.push(Alternative {
                id: st.cand.id.clone(),
                instead_of: String::new(),
                params: st.cand.params.clone(),
                interval: st.cand.interval.clone(),
                heldout_loglik_gain: st.cand.heldout_loglik_gain,
                score: st.cand.score,
                score_gap: 0.0,
                evidence_ratio: 1.0,
                z: st.cand.z,
            });
        }
        effects.clear();
    }
    for c in &probe_hits {
        alternatives.push(Alternative {
            id: c.id.clone(),
            instead_of: String::new(),
            params: c.params.clone(),
            interval: c.interval.clone(),
            heldout_loglik_gain: c.heldout_loglik_gain,
            score: c.score,
            score_gap: 0.0,
            evidence_ratio: 1.0,
            z: c.z,
        });
    }
    let mut explanation = explain(
        verdict,
        &effects,
        &alternatives,
        &located,
        &xcorr,
        &cands,
        &nom_held,
        residual_left,
        &id.intervals,
    );
    for c in &probe_hits {
        let physics = PROBES
            .iter()
            .find(|e| e.id == c.id)
            .map_or("", |e| e.physics);
        explanation += &format!(
            " The residual follows {} ({}: {}; quasi-log-likelihood ratio {:.1} against {:.1}): physics outside the library.",
            physics,
            c.id,
            c.params
                .iter()
                .map(|(k, v)| format!("{k} = {v:.3e}"))
                .collect::<Vec<_>>()
                .join(", "),
            c.quasi_gain,
            c.threshold
        );
    }

    for sp in &structure_hits {
        explanation += &format!(
            " The input shaft speed residual follows {} ({}: {}; gain {:.1}, test statistic {:.1} against {:.1} at the residual's dispersion {:.2}, {:.1}× the reference signatures' gain){}: physics outside the library.",
            structure_physics(sp.id),
            sp.id,
            sp.params
                .iter()
                .map(|(k, v)| format!("{k} = {v:.3e}"))
                .collect::<Vec<_>>()
                .join(", "),
            sp.gain,
            sp.ratio,
            sp.threshold,
            sp.dispersion,
            if sp.id == "stick_slip" { 2.0 * sp.gain } else { sp.gain } / sp.reference_gain,
            match sp.times_s.first() {
                Some([a, b]) => format!(", most at {a:.2}–{b:.2} s"),
                None => String::new(),
            }
        );
    }

    // the probes' alternatives and stretches, after the explanation of the library's part
    for sp in &structure_hits {
        alternatives.push(Alternative {
            id: sp.id.to_string(),
            instead_of: String::new(),
            params: sp.params.clone(),
            interval: BTreeMap::new(),
            heldout_loglik_gain: sp.gain,
            score: sp.gain / sp.reference_gain,
            score_gap: 0.0,
            evidence_ratio: 1.0,
            z: sp.ratio.sqrt(),
        });
    }
    let mut located = located;
    for sp in &structure_hits {
        located.push(Located {
            signal: "input_shaft_speed",
            phase: structure_phase(sp.id),
            rms_ratio: sp.rms_ratio,
            mean_ratio: 0.0,
            samples: sp.samples,
            segments: sp.segments.clone(),
            times_s: sp.times_s.clone(),
        });
    }
    let mut focus: Vec<usize> = located
        .iter()
        .flat_map(|l| l.segments.iter().copied())
        .collect();
    focus.dedup();
    if focus.is_empty() {
        focus.push(0);
    }
    focus.truncate(2);

    Ok(Diagnosis {
        verdict,
        effects,
        located,
        explanation,
        alternatives,
        whiteness: white_nominal,
        null_whiteness: null_white,
        duty_xcorr: xcorr,
        candidates: cands,
        pairs: pairs_out,
        skipped,
        structure_probes,
        nominal: id
            .intervals
            .iter()
            .map(|iv| (iv.name, iv.clone()))
            .collect(),
        nominal_heldout: nom_held,
        final_heldout: final_held,
        final_whiteness: final_white,
        noise: id.noise,
        pressure_sensor: pressure,
        segments: segs.len(),
        train_segments: train.len(),
        heldout_segments: held.len(),
        seconds: t_start.elapsed().as_secs_f64(),
        model: if verdict == "effect" {
            final_params
        } else {
            id.refined.params.clone()
        },
        plot: Some(PlotData {
            segments: segs,
            nominal: nominal_all,
            extended: extended_all,
            focus,
        }),
    })
}

/// Phase name of a structure probe's located stretches.
fn structure_phase(id: &str) -> &'static str {
    match id {
        "countershaft_ripple" => "countershaft ripple",
        _ => "coast-down below the breakaway speed",
    }
}

/// What a structure probe's disturbance is, for the explanation.
fn structure_physics(id: &str) -> &'static str {
    match id {
        "countershaft_ripple" => {
            "a torque ripple locked to the countershaft's rotation (an eccentric or damaged gear, a bearing)"
        }
        _ => "a breakaway friction at low countershaft speed (stick-slip in a bearing or seal)",
    }
}

fn fmt_params(p: &BTreeMap<&'static str, f64>, u: &BTreeMap<&'static str, f64>) -> String {
    p.iter()
        .map(|(k, v)| {
            format!(
                "{k} = {v:.4e} ± {:.1e}",
                u.get(k).copied().unwrap_or(f64::NAN)
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

#[allow(clippy::too_many_arguments)]
fn explain(
    verdict: &str,
    effects: &[NamedEffect],
    alternatives: &[Alternative],
    located: &[Located],
    xcorr: &[DutyXcorr],
    cands: &[Candidate],
    nom: &Heldout,
    residual_left: bool,
    intervals: &[ParamInterval],
) -> String {
    let mut s = String::new();
    let undetermined: Vec<String> = intervals
        .iter()
        .filter(|i| !i.determined)
        .map(|i| {
            let end = |x: Option<f64>| x.map_or("unbounded".to_string(), |v| format!("{v:.3e}"));
            format!(
                "{} ({:.3e}, 95 % interval {} … {})",
                i.name,
                i.value,
                end(i.lo),
                end(i.hi)
            )
        })
        .collect();
    if !undetermined.is_empty() {
        s += &format!(
            "The recording does not determine {}. ",
            undetermined.join(", ")
        );
    }
    if let Some(l) = located.first() {
        s += &format!(
            "{} the {} during {} (residual {:.2}× the sensor noise over {} samples",
            if verdict == "none" {
                "The nominal model's largest local deviation is in"
            } else {
                "The nominal model misfits most"
            },
            l.signal.replace('_', " "),
            l.phase,
            l.rms_ratio,
            l.samples
        );
        if let Some(w) = l.times_s.first() {
            s += &format!(", e.g. at {:.2}–{:.2} s", w[0], w[1]);
        }
        s += "). ";
    } else {
        s += &format!(
            "The nominal model fits every phase to within the sensor noise (held-out residual {:.2}× noise). ",
            nom.rmse
        );
    }
    for x in xcorr
        .iter()
        .filter(|x| x.significant && x.delay_estimate_s.abs() >= 0.002)
    {
        s += &format!(
            "The measured {} lags the model by about {:.0} ms after duty changes. ",
            x.signal.replace('_', " "),
            x.delay_estimate_s * 1000.0
        );
    }
    match verdict {
        "effect" => {
            for (i, e) in effects.iter().enumerate() {
                s += &format!(
                    "{} {}: {} ({}); held-out residual {:.3} → {:.3} × noise, log-likelihood gain {:.1}. {}. ",
                    if i == 0 { "Explained by" } else { "Together with" },
                    e.id,
                    e.physics,
                    fmt_params(&e.params, &e.uncertainty),
                    e.heldout_rmse_before,
                    e.heldout_rmse_after,
                    e.heldout_loglik_gain,
                    capitalise(e.action)
                );
            }
            for a in alternatives.iter().filter(|a| !a.instead_of.is_empty()) {
                s += &format!(
                    "{} fits almost as well as {} ({}; held-out log-likelihood gain {:.1}, {:.1}× less likely): the recording does not tell them apart with certainty. ",
                    a.id,
                    a.instead_of,
                    a.params
                        .iter()
                        .map(|(k, v)| format!("{k} = {v:.4e}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                    a.heldout_loglik_gain,
                    a.evidence_ratio
                );
            }
            if residual_left {
                s += "Some residual structure remains after these effects. ";
            }
        }
        "none" => {
            let best = cands
                .iter()
                .max_by(|a, b| a.loglik_gain.total_cmp(&b.loglik_gain));
            s += "No candidate effect passes the likelihood-ratio test on all segments with a fit that also improves the held-out segments";
            if let Some(b) = best {
                s += &format!(
                    " (best: {}, quasi-log-likelihood ratio {:.1}, needs {:.1}; held-out gain {:.1})",
                    b.id, b.quasi_gain, b.threshold, b.heldout_quasi_gain
                );
            }
            s += "; the nominal model is adequate for this recording.";
        }
        _ => {
            s += "Residual structure remains beyond what the sensor noise, sampling scatter and quantisation give (parametric bootstrap of the fitted model) that no candidate in the library explains on held-out data; look at the located stretches above.";
            let partial: Vec<&str> = alternatives
                .iter()
                .filter(|a| a.instead_of.is_empty())
                .map(|a| a.id.as_str())
                .collect();
            if !partial.is_empty() {
                s += &format!(
                    " {} explain part of it at most (see alternatives).",
                    partial.join(" and ")
                );
            }
        }
    }
    s.trim().to_string()
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_effect_needs_the_likelihood_ratio_its_significance_and_a_held_out_improvement() {
        let thr = chi2_upper(1, ALPHA / 9.0) / 2.0;
        assert!(accept(thr + 0.1, thr, Z_MIN + 0.1, 0.5));
        // each condition alone vetoes
        assert!(!accept(thr - 0.1, thr, 10.0, 5.0));
        assert!(!accept(3.0 * thr, thr, Z_MIN - 0.1, 5.0));
        assert!(!accept(3.0 * thr, thr, 10.0, -0.1));
        // the family-wise threshold rises with the candidates tried
        assert!(chi2_upper(1, ALPHA / 12.0) > chi2_upper(1, ALPHA / 9.0));
    }

    #[test]
    fn a_shared_start_halves_the_named_effects_and_takes_half_of_the_added_single_fit() {
        use super::super::effects::by_id;
        let p = Params::thesis();
        let mut cur = ModelParams::nominal(&p);
        cur.dead_load_s = 8e-4;
        cur.dead_exh_s = 6e-4;
        cur.a = 5.5;
        let mut single = ModelParams::nominal(&p);
        single.tau_w_s = 6e-4;
        single.a = 7.0;
        let dead = by_id("valve_dead_time").unwrap();
        let lag = by_id("speed_sensor_lag").unwrap();
        let m = shared_start(&cur, &[dead], lag, &single);
        assert_eq!((m.dead_load_s, m.dead_exh_s), (4e-4, 3e-4));
        assert_eq!(m.tau_w_s, 3e-4);
        // the nominal parameters stay those of the current model
        assert_eq!(m.a, 5.5);
        // a parameter with a lower bound above zero stays inside it
        let thermal = by_id("thermal_chamber").unwrap();
        let mut th = ModelParams::nominal(&p);
        th.thermal_tau_s = 1.2e-5;
        let m = shared_start(&th, &[thermal], lag, &single);
        assert_eq!(m.thermal_tau_s, Field::ThermalTau.scale_bounds().1);
    }

    #[test]
    fn probes_are_outside_the_library_and_never_named() {
        for p in PROBES {
            assert!(LIBRARY.iter().all(|e| e.id != p.id), "{}", p.id);
            assert!(super::super::effects::by_id(p.id).is_none(), "{}", p.id);
            for (_, f, _) in p.params {
                let (_, lo, hi) = f.scale_bounds();
                assert!(lo < 0.0 && hi > 0.0, "a drift may go either way");
            }
        }
    }
}
