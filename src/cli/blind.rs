//! `dogsync bench --diagnose-blind N --seed S --json`: the diagnosis judged on recordings it has never
//! seen, made by the independent generator `dogsync-blindgen` (its own physics, integrator, sequencer,
//! synchronizer and frame encoder). Each case's candump text goes through the same reader and the same
//! `diagnose` call as `dogsync diagnose LOG --json [--rig vehicle]`, and the verdict is compared with
//! what was hidden. Seeds 1000–1999 are for developing the method; judging seeds are ≥ 100000.

use dogsync_base::error::Chain;
use dogsync_blindgen::case::{generate, Case, Class};
use dogsync_blindgen::session::Kind;
use dogsync_diagnose::judge::diagnose_rig;
use dogsync_diagnose::Recording;
use dogsync_physics::params::{Params, Rig};
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// Relative tolerance on every magnitude of a named effect.
pub const MAGNITUDE_TOLERANCE: f64 = 0.25;

/// Log time base of the generated recordings (the project's bench logs use the same).
const EPOCH_S: u64 = 1_702_468_800;

/// What the diagnosis said about one case.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub verdict: String,
    /// Named effects: id and parameters.
    pub named: Vec<(String, BTreeMap<String, f64>)>,
    pub right: bool,
    /// (effect id, parameter, relative error) of every true effect that was named.
    pub errors: Vec<(String, String, f64)>,
    pub diagnose_s: f64,
    pub generate_s: f64,
    pub dropped_frames: u64,
    pub skipped_lines: u64,
    pub error: Option<String>,
}

/// The label of what a case hides.
pub fn truth_label(c: &Case) -> String {
    match c.class {
        Class::Null => "none".into(),
        Class::Outside => format!("outside:{}", c.effects[0].id),
        _ => {
            let mut ids: Vec<&str> = c.effects.iter().map(|e| e.id).collect();
            ids.sort();
            ids.join("+")
        }
    }
}

/// The label of a verdict.
pub fn verdict_label(o: &Outcome) -> String {
    match o.verdict.as_str() {
        "effect" => {
            let mut ids: Vec<&str> = o.named.iter().map(|x| x.0.as_str()).collect();
            ids.sort();
            ids.dedup();
            if ids.is_empty() {
                "effect:(none listed)".into()
            } else {
                ids.join("+")
            }
        }
        v => v.into(),
    }
}

/// The effects a diagnosis named, each with its estimated parameters.
pub type Named = Vec<(String, BTreeMap<String, f64>)>;

/// A hidden effect's parameter as estimated: (effect, parameter, relative error; infinite when
/// the diagnosis did not estimate it).
pub type ParamError = (String, String, f64);

/// Compare a diagnosis (its JSON) with the case: right = `none` for a null, `unexplained` for an effect
/// outside the library, else exactly the hidden effects named with every parameter within ±25 %.
pub fn judge(c: &Case, d: &Value) -> (String, Named, bool, Vec<ParamError>) {
    let verdict = d["verdict"].as_str().unwrap_or("missing").to_string();
    let mut named = Vec::new();
    if verdict == "effect" {
        for e in d["effects"].as_array().into_iter().flatten() {
            let id = e["id"].as_str().unwrap_or("").to_string();
            let mut ps = BTreeMap::new();
            if let Some(m) = e["params"].as_object() {
                for (k, v) in m {
                    if let Some(x) = v.as_f64() {
                        ps.insert(k.clone(), x);
                    }
                }
            }
            named.push((id, ps));
        }
    }
    let mut errors = Vec::new();
    for e in &c.effects {
        if let Some((_, ps)) = named.iter().find(|n| n.0 == e.id) {
            for (k, truth) in &e.params {
                if let Some(est) = ps.get(*k) {
                    errors.push((e.id.to_string(), k.to_string(), (est - truth) / truth.abs()));
                } else {
                    errors.push((e.id.to_string(), k.to_string(), f64::INFINITY));
                }
            }
        }
    }
    let right = match c.class {
        Class::Null => verdict == "none",
        Class::Outside => verdict == "unexplained",
        _ => {
            let mut want: Vec<&str> = c.effects.iter().map(|e| e.id).collect();
            want.sort();
            let mut got: Vec<&str> = named.iter().map(|n| n.0.as_str()).collect();
            got.sort();
            got.dedup();
            verdict == "effect"
                && want == got
                && errors.iter().all(|x| x.2.abs() <= MAGNITUDE_TOLERANCE)
        }
    };
    (verdict, named, right, errors)
}

/// The candump text of a case (what `dogsync diagnose` would read from a file).
pub fn candump(c: &Case) -> String {
    dogsync_blindgen::wire::candump(&c.recorded.frames, EPOCH_S)
}

/// Run the diagnosis on one generated case as the CLI does.
pub fn diagnose_case(c: &Case, p: &Params, generate_s: f64) -> Outcome {
    let text = candump(c);
    let t = Instant::now();
    let rig = match c.setup.kind {
        Kind::Bench => Rig::Bench,
        Kind::Vehicle => Rig::Vehicle,
    };
    let res = Recording::from_candump(text.as_bytes(), "generated case")
        .and_then(|(rec, st)| diagnose_rig(&rec, p, rig).map(|d| (d, st)));
    let diagnose_s = t.elapsed().as_secs_f64();
    match res {
        Ok((d, st)) => {
            let v = serde_json::to_value(&d).unwrap_or(Value::Null);
            let (verdict, named, right, errors) = judge(c, &v);
            Outcome {
                verdict,
                named,
                right,
                errors,
                diagnose_s,
                generate_s,
                dropped_frames: st.dropped_frames,
                skipped_lines: st.skipped_lines,
                error: None,
            }
        }
        Err(e) => Outcome {
            verdict: "error".into(),
            named: vec![],
            right: false,
            errors: vec![],
            diagnose_s,
            generate_s,
            dropped_frames: 0,
            skipped_lines: 0,
            error: Some(Chain(&e).to_string()),
        },
    }
}

fn quantile(v: &mut [f64], q: f64) -> Value {
    if v.is_empty() {
        return Value::Null;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    json!(v[i])
}

fn rate(k: usize, n: usize) -> Value {
    if n == 0 {
        Value::Null
    } else {
        json!(k as f64 / n as f64)
    }
}

/// Where a seed belongs: development (1000–1999), judging (≥ 100000) or neither.
pub fn seed_kind(seed: u64) -> &'static str {
    match seed {
        1000..=1999 => "development",
        s if s >= 100_000 => "judging",
        _ => "other",
    }
}

/// The benchmark: `n` cases of seed `seed`, recordings of `length_s`; with `logs` each case's candump
/// log is written there as `case-<index>.log`.
pub fn run(n: u64, seed: u64, length_s: f64, logs: Option<&Path>) -> anyhow::Result<Value> {
    let p = Params::thesis();
    if let Some(dir) = logs {
        std::fs::create_dir_all(dir)?;
    }
    let mut rows = Vec::new();
    for i in 0..n {
        let t = Instant::now();
        let c = generate(seed, i, length_s);
        let generate_s = t.elapsed().as_secs_f64();
        if let Some(dir) = logs {
            std::fs::write(dir.join(format!("case-{i}.log")), candump(&c))?;
        }
        let o = diagnose_case(&c, &p, generate_s);
        tracing::info!(case = i, truth = %truth_label(&c), verdict = %verdict_label(&o), right = o.right, diagnose_s = o.diagnose_s, "Judged a blind case.");
        rows.push((c, o));
    }
    Ok(summary(seed, length_s, &rows))
}

/// The JSON report of judged cases.
pub fn summary(seed: u64, length_s: f64, rows: &[(Case, Outcome)]) -> Value {
    let n = rows.len();
    let right = rows.iter().filter(|r| r.1.right).count();
    let mut confusion: BTreeMap<String, BTreeMap<String, u64>> = BTreeMap::new();
    let mut by_class: BTreeMap<String, BTreeMap<String, u64>> = BTreeMap::new();
    let mut groups: BTreeMap<String, BTreeMap<String, (usize, usize)>> = BTreeMap::new();
    let mut mag: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut list = Vec::new();
    for (c, o) in rows {
        *confusion
            .entry(truth_label(c))
            .or_default()
            .entry(verdict_label(o))
            .or_default() += 1;
        let col = match o.verdict.as_str() {
            "effect" if o.right => "right_effects",
            "effect" if c.class == Class::Single || c.class == Class::Pair => "wrong_effects",
            "effect" => "named_an_effect",
            v => v,
        };
        *by_class
            .entry(c.class.name().into())
            .or_default()
            .entry(col.into())
            .or_default() += 1;
        let ratio = c
            .effects
            .iter()
            .map(|e| e.magnitude / e.smallest)
            .fold(f64::NAN, f64::min);
        let ratio_bin = if ratio.is_nan() {
            "no_effect"
        } else if ratio < 2.0 {
            "1_to_2x_smallest"
        } else {
            "2_to_4x_smallest"
        };
        for (g, key) in [
            ("class", c.class.name().to_string()),
            ("recording", c.setup.kind.name().to_string()),
            ("pressure_sensor", c.setup.pressure_sensor.to_string()),
            ("magnitude", ratio_bin.to_string()),
        ] {
            let e = groups.entry(g.into()).or_default().entry(key).or_default();
            e.0 += o.right as usize;
            e.1 += 1;
        }
        for (id, par, err) in &o.errors {
            mag.entry(format!("{id}.{par}")).or_default().push(*err);
        }
        list.push(json!({
            "index": c.index, "case_seed": c.seed, "recording": c.setup.kind.name(),
            "pressure_sensor": c.setup.pressure_sensor, "split_high": c.setup.split_high,
            "class": c.class.name(), "truth": truth_label(c),
            "effects": c.effects.iter().map(|e| json!({
                "id": e.id, "in_library": e.in_library,
                "params": e.params.iter().map(|(k, v)| (k.to_string(), json!(v))).collect::<Map<_, _>>(),
                "smallest_revealed": e.smallest, "magnitude_over_smallest": e.magnitude / e.smallest,
            })).collect::<Vec<_>>(),
            "nominal_truth": {"a": c.truth.a_nm, "b": c.truth.b_nms, "c_csb": c.truth.c_csb, "A_load": c.truth.a_load_m2, "A_exh": c.truth.a_exh_m2},
            "nuisance": {"speed_noise_rpm": c.setup.speed_noise_rpm, "pressure_noise_kpa": c.setup.pressure_noise_kpa,
                "sample_jitter_s": c.setup.sample_jitter_s, "stamp_jitter_s": c.setup.stamp_jitter_s, "frame_loss": c.setup.loss,
                "output_rpm": c.setup.output_rpm, "clutch_travel_s": c.setup.clutch_travel_s, "clutch_kiss_pct": c.setup.clutch_kiss_pct},
            "frames_sent": c.recorded.sent, "frames_lost_on_bus": c.recorded.lost,
            "verdict": o.verdict, "predicted": verdict_label(o),
            "named": o.named.iter().map(|(id, ps)| json!({"id": id, "params": ps})).collect::<Vec<_>>(),
            "right": o.right, "diagnose_s": o.diagnose_s, "generate_s": o.generate_s,
            "codec_dropped_frames": o.dropped_frames, "skipped_lines": o.skipped_lines, "error": o.error,
        }));
    }
    let nulls: Vec<&(Case, Outcome)> = rows.iter().filter(|r| r.0.class == Class::Null).collect();
    let null_fp = nulls.iter().filter(|r| r.1.verdict == "effect").count();
    let null_unexpl = nulls
        .iter()
        .filter(|r| r.1.verdict == "unexplained")
        .count();
    let mut magnitude_errors = Map::new();
    for (k, mut v) in mag {
        let mut absv: Vec<f64> = v.iter().map(|x| x.abs()).collect();
        let within = absv.iter().filter(|x| **x <= MAGNITUDE_TOLERANCE).count();
        magnitude_errors.insert(k, json!({
            "n": v.len(), "median_relative": quantile(&mut v, 0.5), "median_abs_relative": quantile(&mut absv, 0.5),
            "p90_abs_relative": quantile(&mut absv, 0.9), "max_abs_relative": quantile(&mut absv, 1.0),
            "within_25_percent": within,
        }));
    }
    let mut d: Vec<f64> = rows.iter().map(|r| r.1.diagnose_s).collect();
    let mut g: Vec<f64> = rows.iter().map(|r| r.1.generate_s).collect();
    let mean = |v: &[f64]| {
        if v.is_empty() {
            Value::Null
        } else {
            json!(v.iter().sum::<f64>() / v.len() as f64)
        }
    };
    let d_mean = if d.is_empty() {
        0.0
    } else {
        d.iter().sum::<f64>() / d.len() as f64
    };
    let per60 = d_mean * 60.0 / length_s;
    let groups_json: Map<String, Value> = groups
        .into_iter()
        .map(|(g, m)| {
            (
                g,
                Value::Object(
                    m.into_iter()
                        .map(|(k, (r, t))| {
                            (k, json!({"right": r, "cases": t, "right_rate": rate(r, t)}))
                        })
                        .collect(),
                ),
            )
        })
        .collect();
    let right_rate = if n == 0 { 0.0 } else { right as f64 / n as f64 };
    let fp_rate = if nulls.is_empty() {
        0.0
    } else {
        null_fp as f64 / nulls.len() as f64
    };
    json!({
        "benchmark": "diagnose_blind",
        "seed": seed,
        "seed_kind": seed_kind(seed),
        "cases": n,
        "recording_s": length_s,
        "right": right,
        "right_rate": right_rate,
        "nulls": nulls.len(),
        "nulls_named_an_effect": null_fp,
        "nulls_unexplained": null_unexpl,
        "null_false_positive_rate": fp_rate,
        "confusion_matrix": confusion,
        "confusion_by_class": by_class,
        "right_rate_by": groups_json,
        "magnitude_errors": magnitude_errors,
        "seconds_per_case": {
            "diagnose_mean": mean(&d), "diagnose_median": quantile(&mut d.clone(), 0.5), "diagnose_max": quantile(&mut d, 1.0),
            "diagnose_per_60s_recording_mean": per60,
            "generate_mean": mean(&g), "generate_max": quantile(&mut g, 1.0),
        },
        "codec": {
            "dropped_frames": rows.iter().map(|r| r.1.dropped_frames).sum::<u64>(),
            "skipped_lines": rows.iter().map(|r| r.1.skipped_lines).sum::<u64>(),
            "frames_sent": rows.iter().map(|r| r.0.recorded.sent).sum::<u64>(),
            "frames_lost_on_bus": rows.iter().map(|r| r.0.recorded.lost).sum::<u64>(),
        },
        "targets": {"cases_min": 200, "right_rate_min": 0.9, "null_false_positive_rate_max": 0.05, "diagnose_s_per_60s_max": 5.0},
        "met": {
            "cases": n >= 200,
            "right_rate": right_rate >= 0.9,
            "null_false_positive_rate": fp_rate <= 0.05,
            "diagnose_s_per_60s": per60 <= 5.0,
        },
        "case_list": list,
    })
}
