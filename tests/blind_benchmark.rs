//! The blind diagnosis benchmark's machinery (not its accuracy): the JSON report of
//! `dogsync bench --diagnose-blind N --seed S --json` on one fixed judging seed has every key and its
//! counts add up; the independent generator is reproducible by seed; its recordings decode through the
//! project's reader with no codec error; and a null case's physics is plausible.

use dogsync_blindgen::case::{generate, Class};
use dogsync_blindgen::session::Kind;
use dogsync_diagnose::Recording;
use serde_json::Value;
use std::process::Command;

/// The judging seed CI runs (≥ 100000: never developed on).
const CI_SEED: u64 = 100_000;

fn text(seed: u64, index: u64, length_s: f64) -> (dogsync_blindgen::case::Case, String) {
    let c = generate(seed, index, length_s);
    let t = dogsync_blindgen::wire::candump(&c.recorded.frames, 1_702_468_800);
    (c, t)
}

#[test]
fn the_report_has_every_key_and_its_counts_add_up() {
    let out = Command::new(env!("CARGO_BIN_EXE_dogsync"))
        .args([
            "bench",
            "--diagnose-blind",
            "4",
            "--seed",
            &CI_SEED.to_string(),
            "--blind-length-s",
            "30",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in [
        "confusion_matrix",
        "confusion_by_class",
        "right_rate",
        "right",
        "null_false_positive_rate",
        "nulls",
        "magnitude_errors",
        "seconds_per_case",
        "codec",
        "targets",
        "met",
        "case_list",
        "right_rate_by",
    ] {
        assert!(v.get(k).is_some(), "missing key {k}");
    }
    assert_eq!(v["seed"], CI_SEED);
    assert_eq!(v["seed_kind"], "judging");
    let n = v["cases"].as_u64().unwrap();
    assert_eq!(n, 4);
    let list = v["case_list"].as_array().unwrap();
    assert_eq!(list.len() as u64, n);
    let sum = |m: &Value| -> u64 {
        m.as_object()
            .unwrap()
            .values()
            .flat_map(|r| r.as_object().unwrap().values())
            .map(|x| x.as_u64().unwrap())
            .sum()
    };
    assert_eq!(sum(&v["confusion_matrix"]), n);
    assert_eq!(sum(&v["confusion_by_class"]), n);
    let right = list.iter().filter(|c| c["right"] == true).count() as u64;
    assert_eq!(v["right"].as_u64().unwrap(), right);
    assert!((v["right_rate"].as_f64().unwrap() - right as f64 / n as f64).abs() < 1e-12);
    let nulls: Vec<&Value> = list.iter().filter(|c| c["class"] == "none").collect();
    assert_eq!(v["nulls"].as_u64().unwrap(), nulls.len() as u64);
    let fp = nulls.iter().filter(|c| c["verdict"] == "effect").count();
    let want = if nulls.is_empty() {
        0.0
    } else {
        fp as f64 / nulls.len() as f64
    };
    assert!((v["null_false_positive_rate"].as_f64().unwrap() - want).abs() < 1e-12);
    for g in ["class", "recording", "pressure_sensor", "magnitude"] {
        let t: u64 = v["right_rate_by"][g]
            .as_object()
            .unwrap()
            .values()
            .map(|x| x["cases"].as_u64().unwrap())
            .sum();
        assert_eq!(t, n, "group {g}");
    }
    for c in list {
        assert_eq!(c["codec_dropped_frames"], 0, "{c}");
        assert_eq!(c["skipped_lines"], 0, "{c}");
        assert!(c["diagnose_s"].as_f64().unwrap() > 0.0);
        // a right verdict is the one its class asks for
        if c["right"] == true {
            match c["class"].as_str().unwrap() {
                "none" => assert_eq!(c["verdict"], "none"),
                "outside" => assert_eq!(c["verdict"], "unexplained"),
                _ => assert_eq!(c["verdict"], "effect"),
            }
        }
    }
    assert_eq!(v["codec"]["dropped_frames"], 0);
    let s = &v["seconds_per_case"];
    for k in [
        "diagnose_mean",
        "diagnose_max",
        "diagnose_per_60s_recording_mean",
        "generate_mean",
    ] {
        assert!(s[k].as_f64().unwrap() > 0.0, "{k}");
    }
}

#[test]
fn the_generator_is_reproducible_by_seed() {
    let (a, ta) = text(CI_SEED, 1, 8.0);
    let (b, tb) = text(CI_SEED, 1, 8.0);
    assert_eq!(ta, tb);
    assert_eq!(a.effects, b.effects);
    let (_, tc) = text(CI_SEED + 1, 1, 8.0);
    assert_ne!(ta, tc);
}

#[test]
fn generated_recordings_decode_with_no_codec_error() {
    // both recording kinds, with and without the pressure sensor
    let mut seen = std::collections::HashSet::new();
    for i in 0..40 {
        let (c, t) = text(CI_SEED, i, 6.0);
        if !seen.insert((c.setup.kind, c.setup.pressure_sensor)) {
            continue;
        }
        let (rec, st) = Recording::from_candump(t.as_bytes(), "generated").unwrap();
        assert_eq!(st.dropped_frames, 0, "case {i}: {st:?}");
        assert_eq!(st.skipped_lines, 0, "case {i}");
        assert_eq!(st.frames as usize, c.recorded.frames.len());
        assert_eq!(rec.p.is_some(), c.setup.pressure_sensor, "case {i}");
        assert_eq!(rec.split_high, Some(c.setup.split_high));
        let lost = c.recorded.lost as f64 / c.recorded.sent as f64;
        assert!(lost <= 0.02, "{lost}");
        if seen.len() == 4 {
            return;
        }
    }
    panic!("not every kind drawn: {seen:?}");
}

#[test]
fn a_null_bench_case_is_plausible_physics() {
    // the first null bench session with a pressure sensor among the judging seed's cases
    let (c, t) = (0..200)
        .map(|i| (i, dogsync_blindgen::case::draw(CI_SEED, i, 30.0)))
        .find(|(_, c)| {
            c.class == Class::Null && c.setup.kind == Kind::Bench && c.setup.pressure_sensor
        })
        .map(|(i, _)| text(CI_SEED, i, 30.0))
        .unwrap();
    let (rec, _) = Recording::from_candump(t.as_bytes(), "generated").unwrap();
    let p = rec.p.as_ref().unwrap();
    let duty = |t: f64| rec.cmd.iter().rev().find(|x| x.0 <= t).map_or(0.0, |x| x.1);
    let j_red = 0.1936
        + (0.1 + 0.0182)
            * if rec.split_high == Some(true) {
                0.741f64.powi(2)
            } else {
                0.95f64.powi(2)
            };
    let i_sp = if rec.split_high == Some(true) {
        0.741
    } else {
        0.95
    };
    let (mut pulses, mut faster) = (0, 0);
    let (mut coast_ratio, mut coasts) = (0.0, 0);
    let mut p_max: f64 = 0.0;
    for (k, &pk) in p.iter().enumerate().take(rec.t.len() - 10).skip(50) {
        let open = (k - 5..k + 5).all(|j| rec.clutch_pct[j] >= 99.9);
        let w = rec.w_is[k] / i_sp;
        if !open || w < 30.0 {
            continue;
        }
        // deceleration of the countershaft over ±50 ms
        let dec = -(rec.w_is[k + 5] - rec.w_is[k - 5]) / i_sp / (rec.t[k + 5] - rec.t[k - 5]);
        let loaded = (k - 5..k + 5).all(|j| duty(rec.t[j]) > 0.5) && pk > 5.0e5;
        let quiet = k >= 40 && (k - 40..k + 5).all(|j| duty(rec.t[j]) < 0.5) && pk < 1.055e5;
        if loaded {
            pulses += 1;
            // a brake pulse slows the shaft more than twice as fast as the losses alone
            if dec > 2.0 * (c.truth.a_nm + c.truth.b_nms * w) / j_red {
                faster += 1;
            }
            p_max = p_max.max(pk);
        }
        if quiet {
            coasts += 1;
            coast_ratio += dec / ((c.truth.a_nm + c.truth.b_nms * w) / j_red);
        }
    }
    assert!(
        pulses >= 5 && faster == pulses,
        "{faster} of {pulses} loaded samples decelerate fast"
    );
    assert!(p_max > 5.0e5 && p_max < 9.2e5, "{p_max}");
    assert!(coasts >= 50, "{coasts}");
    // on a coast-down the deceleration is the loss law with the true a, b (eq 37) on J_cs,red
    let mean = coast_ratio / coasts as f64;
    assert!(
        (mean - 1.0).abs() < 0.05,
        "coast deceleration / loss law = {mean}"
    );
    // at rest with the valve exhausting the chamber reads ambient
    let amb: Vec<f64> = (0..rec.t.len())
        .filter(|&k| k > 100 && (k - 100..=k).all(|j| duty(rec.t[j]) < 0.5))
        .map(|k| p[k])
        .collect();
    let m = amb.iter().sum::<f64>() / amb.len() as f64;
    assert!((m - 1.04e5).abs() < 300.0, "{m}");
}

#[test]
fn the_generator_draws_around_the_configured_values() {
    // the generator carries its own copy of config/gearbox.toml's values; they must not drift apart
    use dogsync_blindgen::plant::{k, Nominal};
    let p = dogsync_physics::params::Params::thesis();
    let n = Nominal::CONFIG;
    for (mine, cfg) in [
        (n.a_nm, p.losses.a_nm),
        (n.b_nms, p.losses.b_nms_rad),
        (n.c_csb, p.losses.c_csb_nm_pa),
        (n.a_load_m2, p.pneumatics.a_load_m2),
        (n.a_exh_m2, p.pneumatics.a_exh_m2),
        (k::V_CSB, p.pneumatics.v_csb_m3),
        (k::P_AMB, p.pneumatics.p_amb_pa),
        (k::P_SUP, p.pneumatics.p_sup_pa),
        (k::T_SUP, p.pneumatics.t_sup_k),
        (k::KAPPA, p.pneumatics.kappa),
        (k::R_GAS, p.pneumatics.r_gas_j_kgk),
        (k::J_CS, p.inertia.j_cs_kgm2),
        (k::J_CL, p.inertia.j_cl_kgm2),
        (k::J_IS, p.inertia.j_is_kgm2),
        (k::J2_BENCH, p.inertia.j2_bench_kgm2),
        (k::M_VEH, p.inertia.m_veh_kg),
        (k::F_ACT, p.dog.f_act_n),
        (k::T_FLY, p.dog.t_fly_s),
        (k::SIGMA, p.numerics.sigma),
        (k::IDLE_RPM, p.engine.idle_rpm),
    ] {
        assert!((mine - cfg).abs() <= 1e-12 * cfg.abs(), "{mine} vs {cfg}");
    }
    for g in &p.gears {
        let mine = dogsync_blindgen::session::gear(g.gear as i32);
        assert!(
            (mine.i_sp - g.i_sp).abs() < 1e-12
                && (mine.i_ma - g.i_ma).abs() < 1e-12
                && (mine.i_ra - g.i_ra).abs() < 1e-12,
            "gear {}",
            g.gear
        );
    }
}
