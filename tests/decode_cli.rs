//! `dogsync decode` end to end: CSV header and rows, n/a as empty/null, filters, strict mode, errors.
mod common;
use common::dogsync;
use std::ffi::OsStr;

const LOG: &str = "\
(1702468800.010000) vcan1 0CFF1080#A00F0000E01F0030
(1702468800.020000) vcan1 0CFF1080#A00F0000FFFF0031
(1702468800.020000) vcan0 0CF00400#FFFFFF401FFFFFFF
not a candump line
(1702468800.030000) vcan0 18FEF122#FF0032FFFFFFFFFF
  vcan0  0CF00401   [8]  FF FF FF 40 1F FF FF FF
(1702468800.040000) vcan0 123#11
(1702468800.050000) vcan1 0CFF1080#A00F0000E01F0041
";

fn run(args: &[&str]) -> (i32, String, String) {
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("dogsync-decode-cli-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("in.log");
    std::fs::write(&log, LOG).unwrap();
    let head = [OsStr::new("decode"), log.as_os_str()];
    let r = dogsync(head.into_iter().chain(args.iter().map(OsStr::new)));
    std::fs::remove_dir_all(&dir).ok();
    r
}

#[test]
fn csv_rows_with_exact_header_and_empty_na() {
    let (code, out, err) = run(&["--csv", "--message", "GBX_SENSORS"]);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines[0], "t,interface,message,signal,value");
    assert_eq!(
        lines[1],
        "1702468800.010000,vcan1,GBX_SENSORS,InputShaftSpeed,500"
    );
    assert_eq!(
        lines[3],
        "1702468800.010000,vcan1,GBX_SENSORS,CsbChamberPressure,408"
    );
    assert_eq!(
        lines[9],
        "1702468800.020000,vcan1,GBX_SENSORS,CsbChamberPressure,"
    );
    // Third GBX_SENSORS frame repeats counter 1 and is still decoded (counted, not dropped).
    assert_eq!(lines.len(), 1 + 3 * 6);
    assert!(err.contains("repeated_counter=1"), "{err}");
    assert!(
        err.contains("malformed_lines=1") && err.contains("line 4"),
        "{err}"
    );
}

#[test]
fn check_drops_bad_frames_like_a_receiver() {
    let (code, out, _) = run(&["--csv", "--message", "GBX_SENSORS", "--check"]);
    assert_eq!(code, 0);
    assert_eq!(out.lines().count(), 1 + 2 * 6);
}

#[test]
fn json_signal_and_time_filters_and_pgn_matching() {
    let (code, out, err) = run(&[
        "--json",
        "--signal",
        "EngSpeed,WheelBasedVehicleSpeed",
        "--from",
        "0.005",
        "--to",
        "0.015",
    ]);
    assert_eq!(code, 0, "{err}");
    let rows: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 1, "{out}");
    assert_eq!(rows[0]["message"], "EEC1");
    assert_eq!(rows[0]["value"], 1000.0);
    assert_eq!(rows[0]["interface"], "vcan0");
    // Without a window: CCVS1 from SA 0x22 matches on PGN; the screen-form line has no time.
    let (_, out, _) = run(&["--json", "--signal", "EngSpeed,WheelBasedVehicleSpeed"]);
    let rows: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[1]["value"], 50.0);
    assert!(rows[2]["t"].is_null());
}

#[test]
fn strict_stops_and_bad_filters_are_errors() {
    let (code, _, err) = run(&["--csv", "--strict"]);
    assert_ne!(code, 0);
    assert!(err.contains("line 4"), "{err}");
    let (code, _, err) = run(&["--csv", "--signal", "NoSuchSignal"]);
    assert_ne!(code, 0);
    assert!(err.contains("NoSuchSignal"), "{err}");
    let (code, _, _) = run(&[]);
    assert_ne!(code, 0, "one of --csv/--json is required");
}

/// A counter jump outside the replay window (frames 1…8 of a sender missing from the log) is counted
/// as `counter_window` and decoded (dropped with `--check`), never a fatal error.
#[test]
fn counter_outside_the_replay_window_is_counted_not_fatal() {
    use dogsync_can::wire::{GbxSensors, Wire};
    let mut wire = Wire::contract();
    let m = GbxSensors {
        input_rpm: Some(500.0),
        output_rpm: Some(0.0),
        chamber_kpa: Some(100.0),
        clutch_pct: Some(100.0),
    };
    let frames: Vec<_> = (0..12)
        .map(|_| wire.encode_sensors(0x80, &m).unwrap())
        .collect();
    let mut log = Vec::new();
    // counters 0, then 9, 10, 11: the jump 0 → 9 is outside +1…+3
    for (k, i) in [0usize, 9, 10, 11].into_iter().enumerate() {
        let t = std::time::Duration::from_millis(1_702_468_800_000 + 10 * k as u64);
        dogsync_can::candump::format_line(t, "vcan1", &frames[i], &mut log);
    }
    let dir = std::env::temp_dir().join(format!("dogsync-decode-window-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("w.log");
    std::fs::write(&path, &log).unwrap();
    let go = |extra: &[&str]| {
        let head = [OsStr::new("decode"), path.as_os_str()];
        let tail = ["--csv", "--signal", "InputShaftSpeed"].iter().chain(extra);
        dogsync(head.into_iter().chain(tail.map(OsStr::new)))
    };
    let (code, out, err) = go(&[]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(out.lines().count(), 1 + 4, "{out}");
    assert!(err.contains("counter_window=1"), "{err}");
    let (code, out, err) = go(&["--check"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("dropped="), "{err}");
    let rows = out.lines().count() - 1;
    assert!(rows < 4, "--check must drop the out-of-window frame: {out}");
    std::fs::remove_dir_all(&dir).ok();
}

/// The golden closed-loop log converted to ASC, BLF and MF4 decodes to exactly the rows of the
/// candump original (channels mapped back to its interfaces), through content detection.
#[test]
fn asc_blf_mf4_logs_decode_like_the_candump_original() {
    let golden =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/closed-loop.log");
    let dir = std::env::temp_dir().join(format!("dogsync-decode-formats-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let os = |s: &str| std::ffi::OsString::from(s);
    let (c, want, err) = dogsync([&os("decode"), golden.as_os_str(), &os("--csv")]);
    assert_eq!(c, 0, "{err}");
    assert!(want.lines().count() > 1000);
    for ext in ["asc", "blf", "mf4"] {
        // a misleading name: the format is found from the content
        let conv = dir.join(format!("closed-loop-{ext}.data"));
        let named = dir.join(format!("closed-loop.{ext}"));
        let (c, _, err) = dogsync([&os("convert"), golden.as_os_str(), named.as_os_str()]);
        assert_eq!(c, 0, "{ext}: {err}");
        std::fs::rename(&named, &conv).unwrap();
        let (c, got, err) = dogsync([
            &os("decode"),
            conv.as_os_str(),
            &os("--csv"),
            &os("--channel"),
            &os("1=vcan0,2=vcan1"),
        ]);
        assert_eq!(c, 0, "{ext}: {err}");
        assert!(got == want, "{ext}: rows differ from the candump original");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The mixed-frame golden log (classic, extended, remote, FD and error frames on two interfaces)
/// converted to ASC, BLF and MF4 and back is the original line for line; ASC keeps an error frame
/// without its class and data.
#[test]
fn mixed_frames_convert_to_every_format_and_back_unchanged() {
    let golden = common::repo("tests/data/mixed-frames.log");
    let want = std::fs::read_to_string(&golden).unwrap();
    let dir = std::env::temp_dir().join(format!("dogsync-convert-mixed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for ext in ["asc", "blf", "mf4"] {
        let conv = dir.join(format!("mixed.{ext}"));
        let back = dir.join(format!("mixed-{ext}.log"));
        let (c, _, err) = dogsync([OsStr::new("convert"), golden.as_os_str(), conv.as_os_str()]);
        assert_eq!(c, 0, "{ext}: {err}");
        let (c, _, err) = dogsync([
            OsStr::new("convert"),
            conv.as_os_str(),
            back.as_os_str(),
            OsStr::new("--channel"),
            OsStr::new("1=vcan0,2=vcan1"),
        ]);
        assert_eq!(c, 0, "{ext}: {err}");
        let got = std::fs::read_to_string(&back).unwrap();
        assert_eq!(got.lines().count(), want.lines().count(), "{ext}: {got}");
        for (g, w) in got.lines().zip(want.lines()) {
            // an error frame: the error flag in an 8-digit identifier
            let w = match w.rsplit_once(' ') {
                Some((head, frame))
                    if ext == "asc" && frame.find('#') == Some(8) && frame.starts_with('2') =>
                {
                    format!("{head} 20000000#")
                }
                _ => w.to_string(),
            };
            assert_eq!(g, w, "{ext}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A file with no frames at all is an error that says what it looks like, not an empty output.
#[test]
fn a_file_that_is_no_log_is_an_error_saying_what_it_looks_like() {
    let dir = std::env::temp_dir().join(format!("dogsync-decode-nolog-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("signals.log");
    std::fs::write(&csv, "t,interface,message,signal,value\n1.0,can0,EEC1,EngineSpeed,800\n2.0,can0,EEC1,EngineSpeed,810\n").unwrap();
    let (c, out, err) = dogsync([
        std::ffi::OsStr::new("decode"),
        csv.as_os_str(),
        std::ffi::OsStr::new("--csv"),
    ]);
    assert_ne!(c, 0);
    assert!(
        err.contains("3 of 3 lines are not frames") && err.contains("comma-separated values"),
        "{err}"
    );
    assert!(out.lines().count() <= 1, "{out}");
    std::fs::remove_dir_all(&dir).ok();
}
