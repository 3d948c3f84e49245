//! Closed-loop synchronizations recorded by dogsync itself, diagnosed end to end: the thesis
//! synchronizer (the gateway's controller, deciding from decoded frames) against the plant with an effect
//! hidden in the PLANT's config (`config/sync/*.toml`, `[effects]`), launches from standstill (not
//! moving) and upshifts (moving), every frame through the contract codec with 0.5 rpm / 0.3 kPa noise,
//! 0.125 rpm / 0.05 kPa quantisation, ±0.5 ms sampling and ±50 µs time-stamp jitter, written as a candump
//! log, read back and diagnosed. The test knows what was hidden (it reads the session file); the
//! diagnosis only gets the log bytes.

mod common;

use common::{committed_lut, thesis};
use dogsync::replay::closed_loop::to_candump;
use dogsync::replay::session::{record, SyncSessionConfig};
use dogsync_diagnose::judge::{diagnose_rig, Diagnosis};
use dogsync_diagnose::Recording;
use dogsync_physics::params::Params;
use dogsync_sync::lut::Lut;
use std::path::Path;
use std::sync::OnceLock;
use std::time::Duration;

fn lut() -> &'static Lut {
    static L: OnceLock<Lut> = OnceLock::new();
    L.get_or_init(|| committed_lut(&Params::thesis()))
}

fn session(name: &str) -> SyncSessionConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/sync")
        .join(format!("{name}.toml"));
    SyncSessionConfig::load(&path).unwrap()
}

/// Record the session, write it as candump, read it back through the codec, diagnose.
fn run(name: &str) -> (SyncSessionConfig, Diagnosis) {
    let p = Params::thesis();
    let cfg = session(name);
    let frames = record(
        &p,
        thesis(&p, lut(), cfg.session.rig),
        &cfg,
        Duration::from_secs(1_702_468_800),
    )
    .unwrap();
    let log = to_candump(&frames);
    let (rec, stats) = Recording::from_candump(&log[..], name).unwrap();
    assert_eq!((stats.dropped_frames, stats.skipped_lines), (0, 0));
    assert!(rec.duration_s() > 59.0, "{}", rec.duration_s());
    assert_eq!(rec.p.is_some(), cfg.session.pressure_sensor);
    let d = diagnose_rig(&rec, &p, cfg.session.rig).unwrap();
    eprintln!(
        "{name}: verdict {} effects {:?} segments {} jitter {:.3} ms ({:.2} s)\n  {}",
        d.verdict,
        d.effects
            .iter()
            .map(|e| (e.id.clone(), e.params.clone(), e.uncertainty.clone()))
            .collect::<Vec<_>>(),
        d.segments,
        d.noise.jitter_s * 1e3,
        d.seconds,
        d.explanation
    );
    // every launch and upshift of the minute is a modelled synchronization (≈ 1.7 s per episode)
    assert!(d.segments >= 30, "{} segments", d.segments);
    (cfg, d)
}

fn assert_named(d: &Diagnosis, id: &str, not: &[&str]) {
    assert_eq!(d.verdict, "effect", "{}", d.explanation);
    assert_eq!(d.effects[0].id, id, "{}", d.explanation);
    for n in not {
        assert!(
            d.effects.iter().all(|e| e.id != *n),
            "{n} named too: {}",
            d.explanation
        );
    }
    let e = &d.effects[0];
    assert!(
        e.heldout_rmse_after < 0.9 * e.heldout_rmse_before || e.heldout_loglik_gain > 50.0,
        "{e:?}"
    );
}

fn within(got: f64, want: f64, rel: f64, what: &str) {
    assert!(
        (got - want).abs() <= rel * want.abs(),
        "{what}: {got} vs hidden {want} (tolerance {:.0} %)",
        rel * 100.0
    );
}

#[test]
fn null_synchronizations_on_the_bench_yield_none_with_white_residuals() {
    let (cfg, d) = run("null");
    assert_eq!(d.verdict, "none", "{}", d.explanation);
    assert!(d.effects.is_empty());
    // the sampling-jitter model: uniform ±0.5 ms has σ = 0.289 ms; estimated from the residuals alone
    within(
        d.noise.jitter_s,
        cfg.sensors.sample_jitter_s / 3f64.sqrt(),
        0.15,
        "sampling jitter",
    );
    // with it the nominal residuals are white in both signals and at the noise level
    for w in &d.whiteness {
        assert!(w.ljung_box_q < w.q99, "{w:?}");
        assert!((0.85..1.15).contains(&w.rms_ratio), "{w:?}");
    }
    // both kinds of synchronization are in the recording
    assert!(cfg.session.moving_fraction > 0.0 && cfg.session.moving_fraction < 1.0);
}

#[test]
fn null_synchronizations_in_the_vehicle_without_sensor_yield_none() {
    let (_, d) = run("null_vehicle");
    assert_eq!(d.verdict, "none", "{}", d.explanation);
    assert!(d.skipped.iter().any(|s| s.id == "pressure_sensor_lag"));
}

#[test]
fn valve_dead_time_is_named_from_synchronizations_not_pressure_sensor_lag() {
    let (cfg, d) = run("dead_time");
    assert_named(&d, "valve_dead_time", &["pressure_sensor_lag"]);
    let h = cfg.effects.valve_dead_time.unwrap();
    within(
        d.effects[0].params["load_s"],
        h.load_s,
        0.15,
        "load dead time",
    );
    within(
        d.effects[0].params["exhaust_s"],
        h.exhaust_s,
        0.15,
        "exhaust dead time",
    );
}

#[test]
fn valve_dead_time_is_named_in_the_vehicle_without_a_pressure_sensor() {
    let (cfg, d) = run("dead_time_vehicle");
    assert_named(&d, "valve_dead_time", &["speed_sensor_lag"]);
    let h = cfg.effects.valve_dead_time.unwrap();
    within(
        d.effects[0].params["load_s"],
        h.load_s,
        0.15,
        "load dead time",
    );
    within(
        d.effects[0].params["exhaust_s"],
        h.exhaust_s,
        0.15,
        "exhaust dead time",
    );
}

#[test]
fn pressure_sensor_lag_is_named_from_synchronizations_not_valve_dead_time() {
    let (cfg, d) = run("pressure_lag");
    assert_named(&d, "pressure_sensor_lag", &["valve_dead_time"]);
    within(
        d.effects[0].params["tau_s"],
        cfg.effects.pressure_sensor_lag.unwrap().tau_s,
        0.15,
        "pressure sensor lag",
    );
}

#[test]
fn spring_preload_is_named_from_synchronizations() {
    let (cfg, d) = run("preload");
    assert_named(&d, "spring_preload", &[]);
    within(
        d.effects[0].params["dp_pa"],
        cfg.effects.spring_preload.unwrap().dp_pa,
        0.10,
        "preload",
    );
}

#[test]
fn chamber_leak_is_named_from_synchronizations_not_supply_offset() {
    let (cfg, d) = run("leak");
    assert_named(&d, "chamber_leak", &["supply_pressure_offset"]);
    within(
        d.effects[0].params["area_m2"],
        cfg.effects.chamber_leak.unwrap().area_m2,
        0.15,
        "leak area",
    );
}

#[test]
fn supply_offset_is_named_from_synchronizations_not_chamber_leak() {
    let (cfg, d) = run("supply");
    assert_named(&d, "supply_pressure_offset", &["chamber_leak"]);
    within(
        d.effects[0].params["dp_pa"],
        cfg.effects.supply_pressure_offset.unwrap().dp_pa,
        0.15,
        "supply offset",
    );
}

#[test]
fn output_shaft_load_is_named_from_moving_synchronizations_in_the_vehicle() {
    let (cfg, d) = run("output_load");
    assert_eq!(cfg.session.moving_fraction, 1.0);
    assert_named(&d, "output_shaft_load", &[]);
    within(
        d.effects[0].params["torque_nm"],
        cfg.effects.output_shaft_load.unwrap().torque_nm,
        0.10,
        "output-side load torque",
    );
}
