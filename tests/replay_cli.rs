//! `dogsync replay` (to a candump file target, --map, --loop, timing) and `dogsync plot` end to end.
use std::path::{Path, PathBuf};
mod common;
use common::dogsync;

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dogsync-replay-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// (time s, iface, ID#DATA) of a candump -l file.
fn lines(p: &Path) -> Vec<(f64, String, String)> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .map(|l| {
            let mut it = l.split_whitespace();
            let t = it.next().unwrap().trim_matches(|c| c == '(' || c == ')');
            (
                t.parse().unwrap(),
                it.next().unwrap().to_string(),
                it.next().unwrap().to_string(),
            )
        })
        .collect()
}

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/bench-null-10s.log");

#[test]
fn replay_to_files_maps_interfaces_loops_and_keeps_scaled_timing() {
    let d = tmpdir("files");
    let log = d.join("in.log");
    // 0.4 s, two interfaces, 10 ms apart.
    let mut text = String::new();
    for k in 0..41u64 {
        let iface = if k % 2 == 0 { "can0" } else { "can1" };
        text.push_str(&format!(
            "(1702468800.{:06}) {iface} {:03X}#{:02X}\n",
            k * 10_000,
            0x100 + k,
            k
        ));
    }
    std::fs::write(&log, &text).unwrap();
    let a = d.join("a.log");
    let b = d.join("b.log");
    let (code, out, err) = dogsync([
        "replay",
        log.to_str().unwrap(),
        "--to",
        &format!("file:{}", a.display()),
        "--map",
        &format!("can1=file:{}", b.display()),
        "--speed",
        "4",
        "--loop",
        "2",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let j: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(j["frames"], 82);
    assert_eq!(j["passes"], 2);
    let la = lines(&a);
    let lb = lines(&b);
    assert_eq!((la.len(), lb.len()), (42, 40));
    let want_a: Vec<String> = (0..41u64)
        .filter(|k| k % 2 == 0)
        .map(|k| format!("{:03X}#{:02X}", 0x100 + k, k))
        .collect();
    let got_a: Vec<String> = la.iter().map(|l| l.2.clone()).collect();
    assert_eq!(got_a, [want_a.clone(), want_a].concat());
    // The schedule (pure): pass 1 spans 0.4 s / 4 = 0.1 s, pass 2 starts one mean gap (2.5 ms)
    // later, so the last frame is due at 0.2025 s; the replay never finishes before it.
    let due = |pass: u64, k: u64| pass as f64 * 0.1025 + k as f64 * 0.0025;
    let expected = j["expected_s"].as_f64().unwrap();
    assert!(
        (expected - due(1, 40)).abs() < 1e-6,
        "expected_s {expected}"
    );
    assert!(j["took_s"].as_f64().unwrap() >= expected, "{j}");
    // The recorder's stamps follow the schedule. Every frame is sent at its due time plus its own
    // lateness (measured by the replay when the send returned, after the recorder stamped it), so a
    // stamp's offset from the first one is off its due offset by at most the largest lateness the
    // replay reports — whatever the load on the machine — but would be off by whole gaps if the
    // replay drifted, skipped the loop gap or ignored the speed. 0.2 ms covers the stamps' 1 µs
    // resolution and the wall clock's rate against the monotonic one.
    let late_s = j["lateness_us"]["max"].as_f64().unwrap() * 1e-6;
    let tol = late_s + 0.0002;
    let t0 = la[0].0;
    let stamped = |l: &[(f64, String, String)], odd: u64| -> Vec<(f64, f64)> {
        l.iter()
            .enumerate()
            .map(|(i, x)| {
                let (pass, n) = ((i / (l.len() / 2)) as u64, (i % (l.len() / 2)) as u64);
                (x.0 - t0, due(pass, 2 * n + odd))
            })
            .collect()
    };
    for (got, want) in stamped(&la, 0).into_iter().chain(stamped(&lb, 1)) {
        assert!(
            (got - want).abs() <= tol,
            "frame due at {want:.4} s stamped at {got:.6} s (largest lateness {late_s:.6} s): {j}"
        );
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn replay_refuses_bad_arguments_clearly() {
    let (code, _, err) = dogsync(["replay", GOLDEN, "--to", "mem", "--speed", "0"]);
    assert_ne!(code, 0);
    assert!(err.contains("--speed 0"), "{err}");
    let (code, _, err) = dogsync(["replay", GOLDEN, "--to", "mem", "--map", "vcan1"]);
    assert_ne!(code, 0);
    assert!(err.contains("rec_iface=live_iface"), "{err}");
    let (code, _, err) = dogsync(["replay", "/nonexistent.log", "--to", "mem"]);
    assert_ne!(code, 0);
    assert!(err.contains("/nonexistent.log"), "{err}");
}

#[test]
fn plot_writes_one_panel_per_signal() {
    let d = tmpdir("plot");
    let out = d.join("p.svg");
    let (code, _, err) = dogsync([
        "plot",
        GOLDEN,
        "--signals",
        "GBX_SENSORS.InputShaftSpeed,CsbSolenoidDuty,CsbChamberPressure",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(
        svg.starts_with("<svg") || svg.starts_with("<?xml"),
        "{}",
        &svg[..80]
    );
    for s in [
        "GBX_SENSORS.InputShaftSpeed (1000 values)",
        "GW_CSB_CMD.CsbSolenoidDuty (1000 values)",
        "GBX_SENSORS.CsbChamberPressure",
    ] {
        assert!(svg.contains(s), "missing panel {s}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn plot_unknown_signal_lists_close_matches() {
    let (code, _, err) = dogsync([
        "plot",
        GOLDEN,
        "--signals",
        "InputShaftSpd",
        "--out",
        "/tmp/never.svg",
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("unknown signal \"InputShaftSpd\""), "{err}");
    assert!(err.contains("GBX_SENSORS.InputShaftSpeed"), "{err}");
    assert!(!Path::new("/tmp/never.svg").exists());
}
