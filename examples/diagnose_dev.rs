//! Accuracy of `diagnose` on randomly drawn bench sessions of dogsync's own plant (`plant::bench`): the
//! five nominal parameters drawn within ±15 % of config/gearbox.toml, a pressure sensor or not, and no
//! effect / one library effect / a pair / an effect outside the library (countershaft ripple), each
//! magnitude log-uniform from the concealed one of config/bench/ to 4× that. Development figures of the
//! method (the blind benchmark is `dogsync bench --diagnose-blind`, with its own generator).
//!
//! `cargo run --release --example diagnose_dev -- N SEED` prints one line per case and a
//! JSON summary (`CASE=3,7` runs only those cases of the draw, printing their scenario).

use dogsync_base::rng::Rng;
use dogsync_diagnose::judge::diagnose;
use dogsync_diagnose::Recording;
use dogsync_physics::params::Params;
use dogsync_plant::bench::{generate, to_candump, BenchConfig};
use std::collections::BTreeMap;

/// (toml table for magnitude factor f, [(json param, true value)]) for one effect.
fn effect(id: &str, f: f64, sensor: bool) -> (String, Vec<(&'static str, f64)>) {
    let dt = if sensor { 1.0 } else { 3.0 };
    let params = match id {
        "valve_dead_time" => vec![("load_s", 0.0003 * f * dt), ("exhaust_s", 0.0002 * f * dt)],
        "spring_preload" => vec![("dp_pa", 4000.0 * f)],
        "quadratic_drag" => vec![("c_nms2", 6.5e-5 * f)],
        "pressure_sensor_lag" => vec![("tau_s", 0.00027 * f)],
        "speed_sensor_lag" => vec![("tau_s", 0.0008 * f)],
        "chamber_leak" => vec![("area_m2", 1.0e-5 * f * if sensor { 1.0 } else { 2.0 })],
        "supply_pressure_offset" => vec![("dp_pa", -1500.0 * f * if sensor { 1.0 } else { 4.0 })],
        "thermal_chamber" => vec![("tau_s", 0.0006 * f)],
        "output_shaft_load" => vec![("torque_nm", 0.06 * f)],
        // outside the library: its parameters are not scored
        "countershaft_ripple" => vec![],
        _ => unreachable!(),
    };
    let mut table = format!("[effects.{id}]\n");
    if id == "countershaft_ripple" {
        table += &format!("amplitude_nm = {}\nper_rev = 1.0\n", 3.0 * f);
    }
    for (k, v) in &params {
        table += &format!("{k} = {v}\n");
    }
    (table, params)
}

const ALL: [&str; 9] = [
    "valve_dead_time",
    "spring_preload",
    "quadratic_drag",
    "pressure_sensor_lag",
    "speed_sensor_lag",
    "chamber_leak",
    "supply_pressure_offset",
    "thermal_chamber",
    "output_shaft_load",
];

fn main() {
    // RUST_LOG=dogsync_diagnose=debug prints every candidate's figures
    tracing_subscriber_init();
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let p = Params::thesis();
    let mut rng = Rng::new(seed);
    let mut confusion: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    let (mut right, mut nulls, mut null_fp) = (0usize, 0usize, 0usize);
    let mut mag_err: Vec<f64> = Vec::new();
    let mut secs = Vec::new();
    for case in 0..n {
        let sensor = rng.uniform() < 0.5;
        let kind = rng.uniform();
        let lib: Vec<&str> = ALL
            .iter()
            .copied()
            .filter(|e| sensor || !matches!(*e, "pressure_sensor_lag" | "thermal_chamber"))
            .collect();
        let pick = |rng: &mut Rng, not: &[&str]| loop {
            let e = lib[(rng.uniform() * lib.len() as f64) as usize % lib.len()];
            if !not.contains(&e) {
                return e;
            }
        };
        let hidden: Vec<&str> = if kind < 0.25 {
            vec![]
        } else if kind < 0.7 {
            vec![pick(&mut rng, &[])]
        } else if kind < 0.85 {
            let a = pick(&mut rng, &[]);
            vec![a, pick(&mut rng, &[a])]
        } else {
            vec!["countershaft_ripple"]
        };
        let mut toml = format!(
            "[session]\nseed = {}\npressure_sensor = {sensor}\n{}[truth]\n",
            seed * 1000 + case as u64,
            if hidden.contains(&"output_shaft_load") {
                "output_rpm = 300.0\n"
            } else {
                ""
            }
        );
        let d = |rng: &mut Rng| 1.0 + rng.range(-0.15, 0.15);
        toml += &format!(
            "a_nm = {}\nb_nms_rad = {}\nc_csb_nm_pa = {}\na_load_m2 = {}\na_exh_m2 = {}\n",
            p.losses.a_nm * d(&mut rng),
            p.losses.b_nms_rad * d(&mut rng),
            p.losses.c_csb_nm_pa * d(&mut rng),
            p.pneumatics.a_load_m2 * d(&mut rng),
            p.pneumatics.a_exh_m2 * d(&mut rng)
        );
        let mut truth: Vec<(String, Vec<(&str, f64)>)> = Vec::new();
        for h in &hidden {
            let f = (4f64.ln() * rng.uniform()).exp();
            let (t, v) = effect(h, f, sensor);
            toml += &t;
            truth.push((h.to_string(), v));
        }
        if let Ok(only) = std::env::var("CASE") {
            if only
                .split(',')
                .all(|c| c.parse::<usize>().ok() != Some(case))
            {
                continue;
            }
            eprintln!("{toml}");
        }
        let cfg = BenchConfig::from_toml_str(&toml, "dev case").expect("case");
        let (frames, _) = generate(&p, &cfg);
        let log = to_candump(&frames, "vcan1").expect("encode");
        let t0 = std::time::Instant::now();
        let (rec, _) = Recording::from_candump(&log[..], "dev").expect("read");
        let dg = match diagnose(&rec, &p) {
            Ok(d) => d,
            Err(e) => {
                println!("case {case}: error {e}");
                continue;
            }
        };
        let s = t0.elapsed().as_secs_f64();
        secs.push(s);
        let want = if hidden.is_empty() {
            "none".to_string()
        } else if hidden == ["countershaft_ripple"] {
            "unexplained".to_string()
        } else {
            let mut v: Vec<&str> = hidden.clone();
            v.sort();
            v.join("+")
        };
        let got = match dg.verdict {
            "effect" => {
                let mut v: Vec<&str> = dg.effects.iter().map(|e| e.id.as_str()).collect();
                v.sort();
                v.join("+")
            }
            v => v.to_string(),
        };
        let mut ok = want == got;
        let mut errs = Vec::new();
        if ok && dg.verdict == "effect" {
            for (id, vals) in &truth {
                let e = dg.effects.iter().find(|e| &e.id == id).expect("named");
                for (k, v) in vals {
                    let est = e.params.get(k).copied().unwrap_or(f64::NAN);
                    let rel = (est - v) / v;
                    errs.push(rel);
                    if rel.is_nan() || rel.abs() > 0.25 {
                        ok = false;
                    }
                }
            }
            mag_err.extend(errs.iter().map(|x| x.abs()));
        }
        if hidden.is_empty() {
            nulls += 1;
            if dg.verdict == "effect" {
                null_fp += 1;
            }
        }
        if ok {
            right += 1;
        }
        *confusion
            .entry(want.clone())
            .or_default()
            .entry(got.clone())
            .or_default() += 1;
        let undet: Vec<&str> = dg
            .nominal
            .values()
            .filter(|i| !i.determined)
            .map(|i| i.name)
            .collect();
        println!(
            "case {case:3} sensor {sensor:5} want {want:40} got {got:40} {} mag {:?} alt {:?} undetermined {:?} {s:.2} s",
            if ok { "RIGHT" } else { "wrong" },
            errs.iter().map(|x| format!("{:+.0}%", x * 100.0)).collect::<Vec<_>>(),
            dg.alternatives.iter().map(|a| a.id.as_str()).collect::<Vec<_>>(),
            undet
        );
    }
    mag_err.sort_by(|a, b| a.total_cmp(b));
    let med = mag_err.get(mag_err.len() / 2).copied().unwrap_or(f64::NAN);
    secs.sort_by(|a, b| a.total_cmp(b));
    println!(
        "{}",
        serde_json::json!({
            "cases": n, "seed": seed,
            "right_rate": right as f64 / n as f64,
            "null_false_positive_rate": if nulls > 0 { null_fp as f64 / nulls as f64 } else { 0.0 },
            "nulls": nulls,
            "magnitude_abs_rel_error_median": med,
            "seconds_per_case_median": secs.get(secs.len() / 2),
            "seconds_per_case_max": secs.last(),
            "confusion": confusion,
        })
    );
}

fn tracing_subscriber_init() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
}
