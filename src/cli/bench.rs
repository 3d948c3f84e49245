//! `dogsync bench --json`: the project's performance figures in one run, side by side with their
//! peers where one exists (cantools decode). Each figure calls the owning module's public API.
//! A figure whose code is not on this build (or whose peer is not installed) is `null`, with the
//! reason under `"notes"`.

use crate::can::candump::Writer;
use crate::can::Codec;
use crate::params::{Params, Rig};
use crate::physics::map::{self, Grid, MapSpec};
use crate::physics::numerical::{engage, Case, Options, Start};
use anyhow::Context;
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
fn contract_frames(n: usize) -> anyhow::Result<Vec<crate::can::Frame>> {
    let mut c = Codec::contract();
    let mut v = Vec::with_capacity(n);
    let mut k = 0u64;
    while v.len() < n {
        let rpm = 1200.0 + 400.0 * (k as f64 * 0.01).sin();
        v.push(c.encode(
            "GBX_SENSORS",
            &[
                ("InputShaftSpeed", rpm),
                ("OutputShaftSpeed", rpm / 3.0),
                ("CsbChamberPressure", 250.0),
                ("ClutchPosition", 0.0),
            ],
        )?);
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

fn decode_fps(frames: &[crate::can::Frame]) -> f64 {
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

fn cantools_fps(frames: &[crate::can::Frame]) -> Result<f64, String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let script = root.join("benches/cantools_decode.py");
    let dir = std::env::temp_dir().join(format!("dogsync-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let log = dir.join("bench.log");
    {
        let mut w = Writer::create(&log, None).map_err(|e| e.to_string())?;
        for (i, f) in frames.iter().enumerate() {
            w.write(
                Duration::from_micros(1_700_000_000_000_000 + 3333 * i as u64),
                "vcan0",
                f,
            )
            .map_err(|e| e.to_string())?;
        }
        w.flush().map_err(|e| e.to_string())?;
    }
    let out = std::process::Command::new("python3")
        .arg(&script)
        .arg(&log)
        .arg(root.join("dbc/vehicle.dbc"))
        .arg(root.join("dbc/gearbox.dbc"))
        .output()
        .map_err(|e| format!("python3: {e}"))?;
    let _ = std::fs::remove_dir_all(&dir);
    if !out.status.success() {
        return Err(format!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ));
    }
    let v: Value = serde_json::from_slice(&out.stdout).map_err(|e| e.to_string())?;
    v["decode_fps"]
        .as_f64()
        .ok_or_else(|| "cantools_decode.py printed no decode_fps".into())
}

fn diagnose_s(p: &Params) -> anyhow::Result<f64> {
    use crate::plant::bench::{generate, to_candump, BenchConfig};
    let cfg = BenchConfig::from_toml_str("[session]\nseed = 11\nduration_s = 60.0\n", "bench")?;
    let (frames, _) = generate(p, &cfg);
    let log = to_candump(&frames, "vcan1")?;
    let t = Instant::now();
    let (rec, _) = crate::diagnose::Recording::from_candump(&log[..], "bench")?;
    black_box(crate::diagnose::judge::diagnose(&rec, p)?);
    Ok(t.elapsed().as_secs_f64())
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let _ = a.json;
    let p = Params::thesis();
    let mut out = Map::new();
    let mut notes = Map::new();
    let mut put = |k: &str, v: Result<f64, String>| match v {
        Ok(x) => {
            out.insert(k.into(), json!(x));
        }
        Err(why) => {
            out.insert(k.into(), Value::Null);
            notes.insert(k.into(), json!(why));
        }
    };
    put(
        "engagement_sim_us_median",
        engagement_us(&p).map_err(|e| e.to_string()),
    );
    put(
        "peer_lsoda_ms_median",
        Err("benches/peer_scipy.py is not on this build".into()),
    );
    if a.quick {
        put("map_400x198_s", Err("skipped (--quick)".into()));
    } else {
        put("map_400x198_s", map_s(&p).map_err(|e| e.to_string()));
    }
    let why = "the synchronizer controller is not on this build".to_string();
    put("controller_step_ns_p50", Err(why.clone()));
    put("controller_step_ns_p99", Err(why));
    let frames = contract_frames(300_000).context("encoding the decode benchmark's frames")?;
    put("decode_frames_per_s", Ok(decode_fps(&frames)));
    put(
        "peer_cantools_frames_per_s",
        cantools_fps(&frames[..100_000]),
    );
    if a.quick {
        put("diagnose_60s_s", Err("skipped (--quick)".into()));
    } else {
        put("diagnose_60s_s", diagnose_s(&p).map_err(|e| e.to_string()));
    }
    out.insert("notes".into(), Value::Object(notes));
    println!("{}", serde_json::to_string_pretty(&Value::Object(out))?);
    Ok(())
}
