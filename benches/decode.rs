//! Decode throughput, side by side with cantools decoding the same log with the same DBC in the
//! same run. `cargo bench --bench decode [-- FRAMES]`.
//!
//! Log: synthetic contract traffic (all nine contract messages at their periods, realistic values),
//! written with dogsync's candump writer. Measured: (1) decode only — frames already in memory,
//! every signal of every frame computed; (2) parse + decode — candump text lines to values.
//! cantools runs the same two loops on the same file (benches/cantools_decode.py).
use dogsync_can::candump::{self, ReadOptions, Writer};
use dogsync_can::{Codec, Frame};
use std::hint::black_box;
use std::time::{Duration, Instant};

fn make_log(path: &std::path::Path, frames: usize) -> Vec<Frame> {
    let mut codec = Codec::contract();
    let mut w = Writer::create(path, None).expect("create log");
    let mut out = Vec::with_capacity(frames);
    let mut rng = dogsync_base::rng::Rng::new(1);
    let mut tick = 0u64;
    'outer: loop {
        let t = Duration::new(1_702_468_800, 0) + Duration::from_millis(10 * tick);
        let rpm = 1200.0 + 400.0 * ((tick as f64) * 0.01).sin();
        let mut batch = vec![
            codec.encode("EEC1", &[("EngSpeed", rpm)]),
            codec.encode(
                "GBX_SENSORS",
                &[
                    ("InputShaftSpeed", rpm),
                    ("OutputShaftSpeed", rpm / 3.0),
                    ("CsbChamberPressure", 100.0 + 300.0 * rng.uniform()),
                    ("ClutchPosition", 0.0),
                ],
            ),
            codec.encode(
                "GBX_STATUS",
                &[
                    ("RequestedGear", 5.0),
                    ("CurrentGear", 4.0),
                    ("ShiftPhase", 5.0),
                    ("SplitShifting", 0.0),
                    ("RangeShifting", 0.0),
                    ("MainShiftPosition", 1.0),
                    ("SplitPosition", -1.0),
                    ("RangePosition", -1.0),
                ],
            ),
            codec.encode(
                "GW_CSB_CMD",
                &[
                    ("CsbSolenoidDuty", 40.0),
                    ("DogEnable", 1.0),
                    ("SyncMode", 2.0),
                    ("SyncPhase", 2.0),
                ],
            ),
            codec.encode(
                "GW_SYNC_STATUS",
                &[
                    ("EstChamberPressure", 250.0),
                    ("MismatchSpeed", 12.5),
                    ("SyncTimeCurve", 120.0),
                ],
            ),
            codec.encode(
                "ETC1",
                &[
                    ("TransShiftInProcess", 1.0),
                    ("TransOutputShaftSpeed", rpm / 3.0),
                    ("TransInputShaftSpeed", rpm),
                ],
            ),
        ];
        if tick.is_multiple_of(5) {
            batch.push(codec.encode("TC1", &[("TransRqedGear", 5.0)]));
        }
        if tick.is_multiple_of(10) {
            batch.push(codec.encode("CCVS1", &[("WheelBasedVehicleSpeed", 42.0)]));
            batch.push(codec.encode(
                "ETC2",
                &[
                    ("TransSelectedGear", 5.0),
                    ("TransActualGearRatio", 9.5),
                    ("TransCurrentGear", 4.0),
                ],
            ));
        }
        for f in batch {
            let f = f.expect("encode");
            let iface = if f.id() & 0xFF00_0000 == 0x0C00_0000 && (f.id() >> 8) & 0xFF00 == 0xFF00 {
                "vcan1"
            } else {
                "vcan0"
            };
            w.write(t, iface, &f).expect("write");
            out.push(f);
            if out.len() == frames {
                break 'outer;
            }
        }
        tick += 1;
    }
    w.flush().expect("flush");
    out
}

fn decode_all(codec: &Codec, frames: &[Frame]) -> f64 {
    let mut acc = 0.0;
    for f in frames {
        if let Ok(d) = codec.decode(f) {
            for (_, v) in d.iter() {
                acc += v.unwrap_or(0.0);
            }
        }
    }
    acc
}

fn best_of<F: FnMut() -> f64>(n: usize, mut f: F) -> f64 {
    (0..n)
        .map(|_| {
            let t = Instant::now();
            black_box(f());
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn python() -> Option<String> {
    if let Ok(p) = std::env::var("DOGSYNC_PYTHON") {
        return Some(p);
    }
    let target = std::env::var("CARGO_TARGET_DIR").unwrap_or_else(|_| "target".into());
    for p in [
        "python3".to_string(),
        format!("{target}/pyenv-can/bin/python"),
    ] {
        let ok = std::process::Command::new(&p)
            .args(["-c", "import cantools"])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        if ok {
            return Some(p);
        }
    }
    None
}

fn main() {
    let frames: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(200_000);
    let dir = std::env::temp_dir().join(format!("dogsync-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("bench.log");
    let mem = make_log(&log, frames);
    let text = std::fs::read(&log).unwrap();
    let codec = Codec::contract();
    let signals: usize = mem
        .iter()
        .map(|f| codec.decode(f).map(|d| d.iter().count()).unwrap_or(0))
        .sum();

    let t_dec = best_of(7, || decode_all(&codec, &mem));
    let t_parse = best_of(5, || {
        let r = candump::Reader::new(text.as_slice(), ReadOptions::default());
        let mut acc = 0.0;
        for rec in r {
            let rec = rec.expect("bench log parses");
            if let Ok(d) = codec.decode(&rec.frame) {
                for (_, v) in d.iter() {
                    acc += v.unwrap_or(0.0);
                }
            }
        }
        acc
    });
    let t_parse_only = best_of(5, || {
        let r = candump::Reader::new(text.as_slice(), ReadOptions::default());
        r.map(|rec| rec.expect("bench log parses").frame.len() as f64)
            .sum()
    });
    let mut enc = Codec::contract();
    let cmd = enc.message_id("GW_CSB_CMD").unwrap();
    let n_enc = 1_000_000usize;
    let t_enc_names = best_of(3, || {
        let mut acc = 0.0;
        for i in 0..n_enc {
            let f = enc
                .encode(
                    "GW_CSB_CMD",
                    &[
                        ("CsbSolenoidDuty", (i % 250) as f64 * 0.4),
                        ("DogEnable", 1.0),
                        ("SyncMode", 2.0),
                        ("SyncPhase", 2.0),
                    ],
                )
                .unwrap();
            acc += f.data()[0] as f64;
        }
        acc
    });
    let t_enc_idx = best_of(3, || {
        let mut acc = 0.0;
        for i in 0..n_enc {
            let v = [
                Some((i % 250) as f64 * 0.4),
                Some(1.0),
                Some(2.0),
                Some(2.0),
            ];
            acc += enc.encode_indexed(cmd, &v).unwrap().data()[0] as f64;
        }
        acc
    });
    let ours_dec = frames as f64 / t_dec;
    let ours_parse = frames as f64 / t_parse;

    let manifest = env!("CARGO_MANIFEST_DIR");
    let py = python();
    let cantools: Option<serde_json::Value> = py.as_ref().and_then(|py| {
        let out = std::process::Command::new(py)
            .arg(format!("{manifest}/benches/cantools_decode.py"))
            .arg(&log)
            .arg(format!("{manifest}/dbc/vehicle.dbc"))
            .arg(format!("{manifest}/dbc/gearbox.dbc"))
            .output()
            .ok()?;
        if !out.status.success() {
            eprintln!(
                "cantools helper failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            return None;
        }
        serde_json::from_slice(&out.stdout).ok()
    });

    println!("decode benchmark: {frames} frames ({signals} signal values) of contract traffic, dbc/vehicle.dbc + dbc/gearbox.dbc");
    println!(
        "{:<18} {:>16} {:>16} {:>8}",
        "", "dogsync frames/s", "cantools frames/s", "ratio"
    );
    let row =
        |name: &str, ours: f64, key: &str| match cantools.as_ref().and_then(|c| c[key].as_f64()) {
            Some(c) => println!("{name:<18} {ours:>16.3e} {c:>16.3e} {:>7.0}x", ours / c),
            None => println!("{name:<18} {ours:>16.3e} {:>16} {:>8}", "n/a", "-"),
        };
    row("decode only", ours_dec, "decode_fps");
    row("parse only", frames as f64 / t_parse_only, "parse_fps");
    row("parse + decode", ours_parse, "parse_decode_fps");
    if let Some(c) = &cantools {
        println!(
            "cantools {} on {} frames of the same log",
            c["version"].as_str().unwrap_or("?"),
            c["frames"]
        );
    } else {
        println!("cantools not available (pip install cantools, or set DOGSYNC_PYTHON)");
    }
    println!("target: >= 50x cantools, i.e. >= 5.5e6 frames/s decode");
    println!(
        "encode GW_CSB_CMD (counter + checksum): {:.0} ns/frame by signal names, {:.0} ns/frame by index",
        t_enc_names / n_enc as f64 * 1e9,
        t_enc_idx / n_enc as f64 * 1e9
    );
    std::fs::remove_dir_all(&dir).ok();
}
