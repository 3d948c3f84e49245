//! `dogsync bench --json`: the project's performance figures in one run, side by side with their
//! peers where one exists (SciPy LSODA engagement simulation, cantools decode). Each figure calls
//! the owning module's public API. A figure whose peer is not installed (or cannot be installed
//! with pip) is `null`, with the reason under `"notes"`. `dogsync bench --diagnose-blind N --seed S
//! --json` runs the blind diagnosis benchmark instead ([`crate::cli::blind`]).

use anyhow::Context;
use dogsync_can::logfmt::LogRecorder;
use dogsync_can::Codec;
use dogsync_physics::map::{self, Grid, MapSpec};
use dogsync_physics::numerical::{engage, Case, Options, Start};
use dogsync_physics::params::{Params, Rig};
use serde_json::{json, Map, Value};
use std::hint::black_box;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print one JSON object (the only output format).
    #[arg(long)]
    pub json: bool,
    /// Skip the slow figures (map, diagnosis) for a quick check.
    #[arg(long)]
    pub quick: bool,
    /// Instead of the performance figures: the blind diagnosis benchmark on N recordings made by the
    /// independent generator (docs/diagnosis-blind-benchmark.md).
    #[arg(long, value_name = "N")]
    pub diagnose_blind: Option<u64>,
    /// Seed of the blind benchmark (development seeds 1000–1999, judging seeds ≥ 100000).
    #[arg(long, default_value_t = 100_000)]
    pub seed: u64,
    /// Length of each blind recording (s).
    #[arg(long, default_value_t = 60.0)]
    pub blind_length_s: f64,
    /// Write each blind case's candump log to this directory (case-<index>.log).
    #[arg(long, value_name = "DIR")]
    pub blind_logs: Option<std::path::PathBuf>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn engagement_us(p: &Params) -> anyhow::Result<f64> {
    let g = p.gear(4)?;
    let case = Case::at_t1(g, Rig::Bench, 0.0, 20.0, 3.0e5);
    let o = Options::default();
    let mut v = Vec::with_capacity(101);
    for _ in 0..101 {
        let t = Instant::now();
        black_box(engage(p, black_box(&case), &o));
        v.push(t.elapsed().as_secs_f64() * 1e6);
    }
    Ok(median(v))
}

/// The SciPy LSODA peer (benches/peer_scipy.py) on the same case as `engagement_us`, rtol 1e-3
/// (already within 4e-4 of the reference probability, docs/physics-validation.md); median of 11 (ms).
fn lsoda_ms(p: &Params) -> anyhow::Result<f64> {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let have = || {
        Command::new("python3")
            .args(["-c", "import scipy, numpy"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if !have() {
        tracing::info!("SciPy is missing; installing it with pip for the LSODA peer");
        let _ = Command::new("python3")
            .args(["-m", "pip", "install", "--quiet", "scipy"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        if !have() {
            anyhow::bail!(
                "python3 with scipy and numpy is not available (pip install scipy failed)"
            );
        }
    }
    let g = p.gear(4)?;
    let o = Options::default();
    let case = Case::at_t1(g, Rig::Bench, 0.0, 20.0, 3.0e5);
    let pp = json!({
        "sigma": p.numerics.sigma, "k_f": p.dog.k_f_n_m, "d_f": p.dog.d_f_ns_m, "m2": p.dog.m2_kg,
        "f_act": p.dog.f_act_n, "arm": p.face_friction_arm(), "p_amb": p.pneumatics.p_amb_pa,
        "p_sup": p.pneumatics.p_sup_pa, "kappa": p.pneumatics.kappa, "r_gas": p.pneumatics.r_gas_j_kgk,
        "t_sup": p.pneumatics.t_sup_k, "v_csb": p.pneumatics.v_csb_m3, "a_load": p.pneumatics.a_load_m2,
        "a_exh": p.pneumatics.a_exh_m2, "v1": p.dog.v1_m_s,
        "p_min": dogsync_physics::analytical::p_min(p), "z": p.dog.z_teeth as f64,
    });
    // Started at t1: the peer's clock starts there too.
    let c = json!({
        "t1": 0.0, "t_end": o.t_end_s - p.dog.t_fly_s, "dw0": case.dw0_rad_s, "w2": case.w2_rad_s,
        "p0": case.p0_pa, "u": 0.0, "j1": p.j1(&case.gear), "j2": p.j2(&case.gear, case.rig),
        "i_ma": case.gear.i_ma, "a": p.losses.a_nm, "b": p.losses.b_nms_rad, "cb": p.losses.c_csb_nm_pa,
    });
    let req = json!({"params": pp, "cases": [c], "repeat": 11, "rtol": 1e-3, "atol": 1e-6});
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/peer_scipy.py");
    let mut child = Command::new("python3")
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| anyhow::anyhow!("python3 {}: {e}", script.display()))?;
    child
        .stdin
        .take()
        .context("no stdin")?
        .write_all(req.to_string().as_bytes())?;
    let out = child.wait_with_output()?;
    if !out.status.success() {
        anyhow::bail!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
    }
    let v: Value = serde_json::from_slice(&out.stdout)?;
    v["results"][0]["median_s"]
        .as_f64()
        .map(|s| s * 1e3)
        .with_context(|| format!("{} printed no results[0].median_s", script.display()))
}

/// The thesis synchronizer's `step` (observer + look-up algorithm) over the cycles of 20 mixed
/// closed-loop shifts (vehicle), replayed 3 times: (p50, p99) (ns) per step.
fn controller_step_ns(p: &Params) -> anyhow::Result<(f64, f64)> {
    use dogsync::sim::{self, Scenario};
    use dogsync_sync::{baselines, curves, timing};
    let lut = curves::generate(
        p,
        &[Rig::Vehicle],
        &curves::CurveSettings::thesis(p),
        &|_, _| {},
    )?;
    let mut ctl = baselines::by_name("thesis", p, &lut, Rig::Vehicle)?
        .context("the thesis algorithm is registered")?;
    let rec = sim::record_inputs(p, &mut *ctl, &sim::scenario(p, Scenario::Mixed, 20, 7))?;
    let mut c = baselines::by_name("thesis", p, &lut, Rig::Vehicle)?
        .context("the thesis algorithm is registered")?;
    let mut ns = Vec::new();
    black_box(timing::time_steps(&mut *c, &rec, 3, &mut ns));
    let q = timing::quantiles(&mut ns).context("no controller cycles were recorded")?;
    Ok((q.p50, q.p99))
}

fn map_s(p: &Params) -> anyhow::Result<f64> {
    let spec = MapSpec {
        gear: p.gear(4)?,
        rig: Rig::Bench,
        w_is4_rpm: 0.0,
        start: Start::T1,
        dw: Grid::parse("0:60:400", "dw")?,
        p: Grid::parse("1.1e5:8.9e5:198", "p")?,
        options: Options::default(),
    };
    spec.validate(p)?;
    let t = Instant::now();
    black_box(map::compute(p, &spec, &|_| {}));
    Ok(t.elapsed().as_secs_f64())
}

/// Contract traffic for the decode figures: GBX_SENSORS, GBX_STATUS, EEC1, GW_CSB_CMD frames.
fn contract_frames(n: usize) -> anyhow::Result<Vec<dogsync_can::Frame>> {
    use dogsync_can::wire::{GbxSensors, Wire, IO_UNIT_SA};
    let mut w = Wire::contract();
    let mut v = Vec::with_capacity(n);
    let mut k = 0u64;
    while v.len() < n {
        let rpm = 1200.0 + 400.0 * (k as f64 * 0.01).sin();
        v.push(w.encode_sensors(
            IO_UNIT_SA,
            &GbxSensors {
                input_rpm: Some(rpm),
                output_rpm: Some(rpm / 3.0),
                chamber_kpa: Some(250.0),
                clutch_pct: Some(0.0),
            },
        )?);
        let c = &mut w.codec;
        v.push(c.encode("EEC1", &[("EngSpeed", rpm)])?);
        v.push(c.encode(
            "GW_CSB_CMD",
            &[
                ("CsbSolenoidDuty", 40.0),
                ("DogEnable", 1.0),
                ("SyncMode", 2.0),
                ("SyncPhase", 2.0),
            ],
        )?);
        k += 1;
    }
    v.truncate(n);
    Ok(v)
}

fn decode_fps(frames: &[dogsync_can::Frame]) -> f64 {
    let c = Codec::contract();
    let t = Instant::now();
    let mut n = 0usize;
    for f in frames {
        if let Ok(d) = c.decode(f) {
            n += d.iter().filter(|(_, v)| v.is_some()).count();
        }
    }
    black_box(n);
    frames.len() as f64 / t.elapsed().as_secs_f64()
}

fn cantools_fps(frames: &[dogsync_can::Frame]) -> anyhow::Result<f64> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let script = root.join("benches/cantools_decode.py");
    let dir = std::env::temp_dir().join(format!("dogsync-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let log = dir.join("bench.log");
    {
        let mut w = LogRecorder::create(&log, None)?;
        for (i, f) in frames.iter().enumerate() {
            w.write(
                Duration::from_micros(1_700_000_000_000_000 + 3333 * i as u64),
                "vcan0",
                f,
            )?;
        }
        w.flush()?;
    }
    let out = std::process::Command::new("python3")
        .arg(&script)
        .arg(&log)
        .arg(root.join("dbc/vehicle.dbc"))
        .arg(root.join("dbc/gearbox.dbc"))
        .output()
        .map_err(|e| anyhow::anyhow!("python3: {e}"))?;
    let _ = std::fs::remove_dir_all(&dir);
    if !out.status.success() {
        anyhow::bail!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
    }
    let v: Value = serde_json::from_slice(&out.stdout)?;
    v["decode_fps"]
        .as_f64()
        .context("cantools_decode.py printed no decode_fps")
}

fn diagnose_s(p: &Params) -> anyhow::Result<f64> {
    use dogsync_plant::bench::{generate, to_candump, BenchConfig};
    let cfg = BenchConfig::from_toml_str("[session]\nseed = 11\nduration_s = 60.0\n", "bench")?;
    let (frames, _) = generate(p, &cfg);
    let log = to_candump(&frames, "vcan1")?;
    let t = Instant::now();
    let (rec, _) = dogsync_diagnose::Recording::from_candump(&log[..], "bench")?;
    black_box(dogsync_diagnose::judge::diagnose(&rec, p)?);
    Ok(t.elapsed().as_secs_f64())
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let _ = a.json;
    if let Some(n) = a.diagnose_blind {
        if !(a.blind_length_s.is_finite() && (5.0..=600.0).contains(&a.blind_length_s)) {
            anyhow::bail!(
                "--blind-length-s = {} must be within [5, 600] s",
                a.blind_length_s
            );
        }
        let v = crate::cli::blind::run(n, a.seed, a.blind_length_s, a.blind_logs.as_deref())?;
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let p = Params::thesis();
    let mut out = Map::new();
    let mut notes = Map::new();
    let mut put = |k: &str, v: anyhow::Result<f64>| match v {
        Ok(x) => {
            out.insert(k.into(), json!(x));
        }
        Err(why) => {
            out.insert(k.into(), Value::Null);
            notes.insert(k.into(), json!(why.to_string()));
        }
    };
    put("engagement_sim_us_median", engagement_us(&p));
    put("peer_lsoda_ms_median", lsoda_ms(&p));
    if a.quick {
        put("map_400x198_s", Err(anyhow::anyhow!("skipped (--quick)")));
    } else {
        put("map_400x198_s", map_s(&p));
    }
    match controller_step_ns(&p) {
        Ok((p50, p99)) => {
            put("controller_step_ns_p50", Ok(p50));
            put("controller_step_ns_p99", Ok(p99));
        }
        Err(e) => {
            let why = e.to_string();
            put("controller_step_ns_p50", Err(anyhow::anyhow!("{why}")));
            put("controller_step_ns_p99", Err(anyhow::anyhow!("{why}")));
        }
    }
    let frames = contract_frames(300_000).context("encoding the decode benchmark's frames")?;
    put("decode_frames_per_s", Ok(decode_fps(&frames)));
    put(
        "peer_cantools_frames_per_s",
        cantools_fps(&frames[..100_000]),
    );
    if a.quick {
        put("diagnose_60s_s", Err(anyhow::anyhow!("skipped (--quick)")));
    } else {
        put("diagnose_60s_s", diagnose_s(&p));
    }
    out.insert("notes".into(), Value::Object(notes));
    println!("{}", serde_json::to_string_pretty(&Value::Object(out))?);
    Ok(())
}
