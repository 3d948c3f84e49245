//! The diagnosis: nominal model against the recording, every candidate effect refitted with the nominal
//! parameters it trades off against on the training segments and judged on the held-out ones, pairs when
//! one effect does not suffice, and a verdict that never names an effect to fill a silence.

use super::effects::{nominal_fields, Effect, Field, Needs, LIBRARY};
use super::fit::{fit, fit_percent, Ctx, FitResult, SegResid};
use super::identify::Identified;
use super::locate::{duty_xcorr, locate, whiteness, DutyXcorr, Located, Whiteness};
use super::segment::{split_train_heldout, Segment};
use super::simulate::ModelParams;
use super::{DiagnoseError, Recording};
use dogsync_physics::params::{rad_s_to_rpm, Params};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;

/// Held-out log-likelihood gain an effect must reach (in units of ½ Σ r²/σ²).
pub const GAIN_MIN: f64 = 12.0;
/// Relative held-out RMSE reduction an effect must bring (practical significance).
pub const REL_MIN: f64 = 0.02;
/// Parameter significance (|value| / standard error) an effect must reach.
pub const Z_MIN: f64 = 3.0;

/// Held-out figures of a model.
#[derive(Debug, Clone, Serialize)]
pub struct Heldout {
    /// RMS of the noise-normalised residual of all signals (1 = sensor noise).
    pub rmse: f64,
    pub rmse_speed_rpm: f64,
    pub rmse_pressure_kpa: Option<f64>,
    pub fit_percent_speed: f64,
    pub fit_percent_pressure: Option<f64>,
    pub sse: f64,
    pub n: usize,
}

/// A candidate as tried.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    pub id: String,
    pub params: BTreeMap<&'static str, f64>,
    pub uncertainty: BTreeMap<&'static str, f64>,
    /// Largest |value| / standard error of the effect's parameters.
    pub z: f64,
    /// Held-out log-likelihood gain over the model it extends.
    pub heldout_loglik_gain: f64,
    /// AIC and BIC differences on the training segments (negative = better).
    pub delta_aic: f64,
    pub delta_bic: f64,
    pub heldout_rmse_before: f64,
    pub heldout_rmse_after: f64,
    pub accepted: bool,
    /// Levenberg–Marquardt iterations of the best start.
    pub iterations: usize,
}

/// An effect named by the diagnosis.
#[derive(Debug, Clone, Serialize)]
pub struct NamedEffect {
    pub id: String,
    pub params: BTreeMap<&'static str, f64>,
    pub uncertainty: BTreeMap<&'static str, f64>,
    pub heldout_rmse_before: f64,
    pub heldout_rmse_after: f64,
    pub heldout_rmse_speed_rpm_before: f64,
    pub heldout_rmse_speed_rpm_after: f64,
    pub heldout_rmse_pressure_kpa_before: Option<f64>,
    pub heldout_rmse_pressure_kpa_after: Option<f64>,
    pub fit_percent_before: f64,
    pub fit_percent_after: f64,
    pub heldout_loglik_gain: f64,
    pub delta_aic: f64,
    pub delta_bic: f64,
    pub whiteness_after: Vec<Whiteness>,
    /// The nominal parameters refitted together with the effect.
    pub nominal_refit: BTreeMap<&'static str, f64>,
    pub physics: &'static str,
    pub action: &'static str,
}

#[derive(Debug, Clone, Serialize)]
pub struct Skipped {
    pub id: &'static str,
    pub reason: &'static str,
}

/// The whole diagnosis (serialised as the `diagnose --json` output).
#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    pub verdict: &'static str,
    pub effects: Vec<NamedEffect>,
    pub located: Vec<Located>,
    pub explanation: String,
    pub whiteness: Vec<Whiteness>,
    pub duty_xcorr: Vec<DutyXcorr>,
    pub candidates: Vec<Candidate>,
    pub pairs: Vec<Candidate>,
    pub skipped: Vec<Skipped>,
    pub nominal: BTreeMap<&'static str, f64>,
    pub nominal_heldout: Heldout,
    pub final_heldout: Heldout,
    pub final_whiteness: Vec<Whiteness>,
    pub noise: super::fit::Noise,
    pub pressure_sensor: bool,
    pub segments: usize,
    pub train_segments: usize,
    pub heldout_segments: usize,
    pub seconds: f64,
    /// Models for the plot: (nominal on all segments, final on all segments).
    #[serde(skip)]
    pub plot: Option<PlotData>,
}

/// What the SVG needs.
#[derive(Debug, Clone)]
pub struct PlotData {
    pub segments: Vec<Segment>,
    pub nominal: Vec<SegResid>,
    pub extended: Vec<SegResid>,
    pub focus: Vec<usize>,
}

fn param_map(
    free: &[Field],
    fr: &FitResult,
    effect: &Effect,
) -> (BTreeMap<&'static str, f64>, BTreeMap<&'static str, f64>) {
    let mut v = BTreeMap::new();
    let mut u = BTreeMap::new();
    for (name, f, _) in effect.params {
        if let Some(k) = free.iter().position(|x| x == f) {
            v.insert(*name, f.get(&fr.params));
            u.insert(*name, fr.se[k]);
        }
    }
    (v, u)
}

fn nominal_map(m: &ModelParams, pressure: bool) -> BTreeMap<&'static str, f64> {
    nominal_fields(pressure)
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

struct Tried {
    effects: Vec<&'static Effect>,
    fr: FitResult,
    held: Heldout,
    held_res: Vec<SegResid>,
    z: f64,
    train_sse: f64,
    k_extra: usize,
}

fn try_model(
    ctx: &Ctx,
    train: &[Segment],
    held: &[Segment],
    start: &ModelParams,
    effects: &[&'static Effect],
    pressure: bool,
) -> Tried {
    let mut free = nominal_fields(pressure);
    let mut k_extra = 0;
    let mut new_fields: Vec<(Field, f64)> = Vec::new();
    for e in effects {
        for (_, f, s0) in e.params {
            if f.get(start) == 0.0 {
                new_fields.push((*f, *s0));
            }
            free.push(*f);
            k_extra += 1;
        }
    }
    // multi-start over the new effect parameters: start value ×{1/100, 1/10, 1, 10} (±scale for 0)
    let starts: Vec<ModelParams> = [0.01, 0.1, 1.0, 10.0]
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
    let n_starts = if new_fields.is_empty() {
        1
    } else {
        starts.len()
    };
    let fr = starts[..n_starts]
        .par_iter()
        .map(|m| fit(ctx, train, m, &free, 40))
        .min_by(|a, b| a.sse.total_cmp(&b.sse))
        .expect("one start");
    let (h, r) = heldout(ctx, &fr.params, held);
    // significance of the last effect's parameters
    let last = effects.last().expect("at least one effect");
    let z = last
        .params
        .iter()
        .filter_map(|(_, f, _)| {
            let k = free.iter().position(|x| x == f)?;
            let se = fr.se[k];
            Some(if se > 0.0 {
                f.get(&fr.params).abs() / se
            } else {
                0.0
            })
        })
        .fold(0.0, f64::max);
    Tried {
        effects: effects.to_vec(),
        train_sse: fr.sse,
        fr,
        held: h,
        held_res: r,
        z,
        k_extra,
    }
}

fn candidate(t: &Tried, base_held: &Heldout, base_train_sse: f64, n_train: usize) -> Candidate {
    let e = t.effects.last().expect("effect");
    let (params, uncertainty) = param_map(&t.fr.free, &t.fr, e);
    let k = e.params.len() as f64;
    let gain = (base_held.sse - t.held.sse) / 2.0;
    let d_aic = (t.train_sse - base_train_sse) + 2.0 * k;
    let d_bic = (t.train_sse - base_train_sse) + k * (n_train as f64).ln();
    Candidate {
        id: t.effects.iter().map(|e| e.id).collect::<Vec<_>>().join("+"),
        params,
        uncertainty,
        z: t.z,
        heldout_loglik_gain: gain,
        delta_aic: d_aic,
        delta_bic: d_bic,
        heldout_rmse_before: base_held.rmse,
        heldout_rmse_after: t.held.rmse,
        iterations: t.fr.iterations,
        accepted: gain > GAIN_MIN
            && t.z > Z_MIN
            && d_bic < 0.0
            && t.held.rmse < (1.0 - REL_MIN) * base_held.rmse,
    }
}

/// Residual structure left: not white, or clearly above the noise, in some signal.
fn structured(w: &[Whiteness]) -> bool {
    w.iter()
        .any(|x| x.rms_ratio > 1.2 || x.ljung_box_q > 8.0 * x.q99)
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
    let pressure = rec.p.is_some();
    let segs = id.segments.clone();
    if segs.len() < 2 {
        return Err(DiagnoseError::NoSegments(format!(
            "{} modelled stretch(es); at least 2 are needed to hold one out",
            segs.len()
        )));
    }
    let ctx = Ctx::new(rec, &id.consts, id.noise);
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
    let xcorr = duty_xcorr(rec, &segs, &nominal_all);

    let (tr, ho) = split_train_heldout(segs.len());
    let train: Vec<Segment> = tr.iter().map(|&k| segs[k]).collect();
    let held: Vec<Segment> = ho.iter().map(|&k| segs[k]).collect();
    let nom_fields = nominal_fields(pressure);
    let nominal_train = fit(&ctx, &train, &id.refined.params, &nom_fields, 30);
    let (nom_held, nom_held_res) = heldout(&ctx, &nominal_train.params, &held);
    let n_train = nominal_train.n;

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
        .map(|e| try_model(&ctx, &train, &held, &nominal_train.params, &[*e], pressure))
        .collect();
    let cands: Vec<Candidate> = singles
        .iter()
        .map(|t| candidate(t, &nom_held, nominal_train.sse, n_train))
        .collect();
    let mut order: Vec<usize> = (0..singles.len()).collect();
    order.sort_by(|&a, &b| {
        cands[b]
            .heldout_loglik_gain
            .total_cmp(&cands[a].heldout_loglik_gain)
    });

    // the chosen chain of effects: (tried, candidate, base held-out, base train sse)
    let mut chain: Vec<(usize, Candidate, Heldout)> = Vec::new();
    let mut pairs_out = Vec::new();
    let mut final_tried: Option<Tried> = None;
    if let Some(&best) = order.first() {
        if cands[best].accepted {
            chain.push((best, cands[best].clone(), nom_held.clone()));
            // a second effect on top of the first, among the next promising ones
            let base = &singles[best];
            let others: Vec<usize> = order
                .iter()
                .skip(1)
                .copied()
                .filter(|&k| cands[k].heldout_loglik_gain > GAIN_MIN)
                .take(3)
                .collect();
            let pairs: Vec<Tried> = others
                .par_iter()
                .map(|&k| {
                    try_model(
                        &ctx,
                        &train,
                        &held,
                        &base.fr.params,
                        &[base.effects[0], singles[k].effects[0]],
                        pressure,
                    )
                })
                .collect();
            let mut best_pair: Option<(usize, Candidate)> = None;
            for (j, t) in pairs.iter().enumerate() {
                let c = candidate(t, &base.held, base.train_sse, n_train);
                if c.accepted
                    && best_pair
                        .as_ref()
                        .map(|b| c.heldout_loglik_gain > b.1.heldout_loglik_gain)
                        .unwrap_or(true)
                {
                    best_pair = Some((j, c.clone()));
                }
                pairs_out.push(c);
            }
            match best_pair {
                Some((j, c)) => {
                    let t = pairs.into_iter().nth(j).expect("pair");
                    chain.push((usize::MAX, c, base.held.clone()));
                    final_tried = Some(t);
                }
                None => {}
            }
        } else if order.len() >= 2 && structured(&white_nominal) {
            // no single effect suffices: try the two most promising together
            let (a, b) = (order[0], order[1]);
            let t = try_model(
                &ctx,
                &train,
                &held,
                &nominal_train.params,
                &[singles[a].effects[0], singles[b].effects[0]],
                pressure,
            );
            let gain = (nom_held.sse - t.held.sse) / 2.0;
            let k = (singles[a].k_extra + singles[b].k_extra) as f64;
            let d_bic = (t.train_sse - nominal_train.sse) + k * (n_train as f64).ln();
            let za = singles[a].z;
            let mut c = candidate(&t, &nom_held, nominal_train.sse, n_train);
            c.heldout_loglik_gain = gain;
            c.delta_bic = d_bic;
            c.accepted = gain > 2.0 * GAIN_MIN
                && t.z > Z_MIN
                && za > Z_MIN
                && d_bic < 0.0
                && t.held.rmse < (1.0 - REL_MIN) * nom_held.rmse;
            pairs_out.push(c.clone());
            if c.accepted {
                let ca = candidate(&singles[a], &nom_held, nominal_train.sse, n_train);
                chain.push((a, ca, nom_held.clone()));
                chain.push((usize::MAX, c, nom_held.clone()));
                final_tried = Some(t);
            }
        }
    }
    let final_model: &Tried = match (&final_tried, chain.first()) {
        (Some(t), _) => t,
        (None, Some((k, _, _))) => &singles[*k],
        (None, None) => &singles[0], // unused below when the chain is empty
    };

    let (final_held, final_res) = if chain.is_empty() {
        (nom_held.clone(), nom_held_res.clone())
    } else {
        (final_model.held.clone(), final_model.held_res.clone())
    };
    let final_white = whiteness(&final_res);

    // named effects with before/after figures
    let mut effects = Vec::new();
    for (pos, (k, c, before)) in chain.iter().enumerate() {
        let t: &Tried = if *k == usize::MAX {
            final_model
        } else {
            &singles[*k]
        };
        let e = t.effects[pos.min(t.effects.len() - 1)];
        let after = if pos + 1 == chain.len() {
            final_held.clone()
        } else {
            t.held.clone()
        };
        let (params, uncertainty) = param_map(&final_model.fr.free, &final_model.fr, e);
        effects.push(NamedEffect {
            id: e.id.to_string(),
            params,
            uncertainty,
            heldout_rmse_before: before.rmse,
            heldout_rmse_after: after.rmse,
            heldout_rmse_speed_rpm_before: before.rmse_speed_rpm,
            heldout_rmse_speed_rpm_after: after.rmse_speed_rpm,
            heldout_rmse_pressure_kpa_before: before.rmse_pressure_kpa,
            heldout_rmse_pressure_kpa_after: after.rmse_pressure_kpa,
            fit_percent_before: before
                .fit_percent_pressure
                .unwrap_or(before.fit_percent_speed),
            fit_percent_after: after
                .fit_percent_pressure
                .unwrap_or(after.fit_percent_speed),
            heldout_loglik_gain: c.heldout_loglik_gain,
            delta_aic: c.delta_aic,
            delta_bic: c.delta_bic,
            whiteness_after: if pos + 1 == chain.len() {
                final_white.clone()
            } else {
                whiteness(&t.held_res)
            },
            nominal_refit: nominal_map(&final_model.fr.params, pressure),
            physics: e.physics,
            action: e.action,
        });
    }

    let residual_left = structured(&final_white);
    let verdict = if !effects.is_empty() {
        "effect"
    } else if residual_left || !located.is_empty() && structured(&white_nominal) {
        "unexplained"
    } else {
        "none"
    };
    let explanation = explain(
        verdict,
        &effects,
        &located,
        &xcorr,
        &cands,
        &nom_held,
        residual_left,
    );

    // plot data: nominal and final model on all segments, focus on the worst located segments
    let final_params = if chain.is_empty() {
        id.refined.params.clone()
    } else {
        final_model.fr.params.clone()
    };
    let extended_all = ctx.resid_all(&final_params, &segs);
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
        whiteness: white_nominal,
        duty_xcorr: xcorr,
        candidates: cands,
        pairs: pairs_out,
        skipped,
        nominal: nominal_map(&id.refined.params, pressure),
        nominal_heldout: nom_held,
        final_heldout: final_held,
        final_whiteness: final_white,
        noise: id.noise,
        pressure_sensor: pressure,
        segments: segs.len(),
        train_segments: train.len(),
        heldout_segments: held.len(),
        seconds: t_start.elapsed().as_secs_f64(),
        plot: Some(PlotData {
            segments: segs,
            nominal: nominal_all,
            extended: extended_all,
            focus,
        }),
    })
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

fn explain(
    verdict: &str,
    effects: &[NamedEffect],
    located: &[Located],
    xcorr: &[DutyXcorr],
    cands: &[Candidate],
    nom: &Heldout,
    residual_left: bool,
) -> String {
    let mut s = String::new();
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
            if residual_left {
                s += "Some residual structure remains after these effects. ";
            }
        }
        "none" => {
            let best = cands
                .iter()
                .max_by(|a, b| a.heldout_loglik_gain.total_cmp(&b.heldout_loglik_gain));
            s += "No candidate effect beats the nominal model on the held-out segments";
            if let Some(b) = best {
                s += &format!(
                    " (best: {}, log-likelihood gain {:.1}, needs {:.0})",
                    b.id, b.heldout_loglik_gain, GAIN_MIN
                );
            }
            s += "; the nominal model is adequate for this recording.";
        }
        _ => {
            s += "Residual structure remains that no candidate in the library explains on held-out data; look at the located stretches above.";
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
