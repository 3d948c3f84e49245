//! The mixed-frame recording the log-format tests share: classic, extended, remote, FD (with and
//! without bit-rate switch and error state) and error frames on two interfaces, with times that
//! differ below the microsecond and an hour's gap. `tests/data/mixed-frames.log` is this recording
//! as candump writes it (the tools tier cross-checks it in python-can and asammdf); the test here
//! keeps the two equal and rewrites the file when `DOGSYNC_REGENERATE=1`.

use crate::candump::{self, IfName, Record};
use crate::frame::Frame;
use std::time::Duration;

/// The golden file of [`mixed`], relative to the repository root.
pub(crate) const GOLDEN: &str = "tests/data/mixed-frames.log";

/// The first frame's time.
pub(crate) const T0: Duration = Duration::new(1_702_468_800, 100_000);

/// The recording: (time, interface, frame), in time order.
#[rustfmt::skip]
pub(crate) fn mixed() -> Vec<(Duration, IfName, Frame)> {
    let a = IfName::new("vcan0").unwrap();
    let b = IfName::new("vcan1").unwrap();
    let at = |us: u64, ns: u64| T0 + Duration::from_micros(us) + Duration::from_nanos(ns);
    let count = |n: u8| (0..n).collect::<Vec<u8>>();
    vec![
        (at(0, 0), a, Frame::new_standard(0x123, &[0xDE, 0xAD, 0xBE, 0xEF])),
        (at(0, 1), b, Frame::new_extended(0x18FEF100, &[1, 2, 3, 4, 5, 6, 7, 8])),
        (at(100, 7), a, Frame::new_remote(0x7FF, false, 0)),
        (at(200, 0), b, Frame::new_remote(0x1ABCDEF0, true, 3)),
        (at(300, 0), b, Frame::new_remote(0x123, false, 8)),
        (at(400, 0), a, Frame::new_fd(0x1A0, false, &count(12), true, false)),
        (at(500, 999), b, Frame::new_fd(0x18DA00F1, true, &count(64), true, true)),
        (at(600, 0), a, Frame::new_fd(0x0C1, false, &[9; 48], false, true)),
        (at(5_000, 0), a, Frame::new_error(0x04, &[0, 4, 0, 0, 0, 0, 0, 0])),
        (at(6_000, 0), a, Frame::new_standard(0x001, &[])),
        (at(3_600_000_000, 7), b, Frame::new_standard(0x7FF, &[])),
    ]
    .into_iter()
    .map(|(t, i, f)| (t, i, f.unwrap()))
    .collect()
}

/// What a log format keeps of a recording written by dogsync and read back with the default
/// channel map.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Keeps {
    /// The format's name in messages.
    pub name: &'static str,
    /// Whole microseconds only (else nanoseconds).
    pub micros: bool,
    /// Channel numbers: `vcanK` is written as channel K+1 and read back as `canK`.
    pub channels: bool,
    /// Error frames keep their class and data.
    pub error_class: bool,
}

/// candump: microseconds, interface names, error class and data.
pub(crate) const CANDUMP: Keeps = Keeps {
    name: "candump",
    micros: true,
    channels: false,
    error_class: true,
};
/// ASC: microseconds, channels, error frames without class or data.
pub(crate) const ASC: Keeps = Keeps {
    name: "ASC",
    micros: true,
    channels: true,
    error_class: false,
};
/// BLF: nanoseconds, channels, everything of the frame.
pub(crate) const BLF: Keeps = Keeps {
    name: "BLF",
    micros: false,
    channels: true,
    error_class: true,
};
/// MF4: as BLF.
pub(crate) const MF4: Keeps = Keeps { name: "MF4", ..BLF };

/// `(t, iface, frame)` as a format that `keeps` this much gives it back.
pub(crate) fn kept(
    keeps: Keeps,
    t: Duration,
    iface: IfName,
    f: &Frame,
) -> (Duration, String, Frame) {
    let t = if keeps.micros {
        Duration::from_micros(t.as_micros() as u64)
    } else {
        t
    };
    let iface = if keeps.channels {
        iface.as_str().replacen("vcan", "can", 1)
    } else {
        iface.as_str().to_string()
    };
    let f = if f.is_error() && !keeps.error_class {
        Frame::new_error(0, &[]).unwrap()
    } else {
        *f
    };
    (t, iface, f)
}

/// Assert that `back`, read from a log of `written`, is `written` as the format keeps it.
pub(crate) fn assert_read_back(
    keeps: Keeps,
    back: &[Record],
    written: &[(Duration, IfName, Frame)],
) {
    let name = keeps.name;
    assert_eq!(back.len(), written.len(), "{name}: records read back");
    for (k, (r, (t, i, f))) in back.iter().zip(written).enumerate() {
        let (t, iface, frame) = kept(keeps, *t, *i, f);
        assert_eq!(r.t, Some(t), "{name}: record {k}: time");
        assert_eq!(r.iface.as_str(), iface, "{name}: record {k}: interface");
        assert_eq!(r.frame, frame, "{name}: record {k}: frame");
    }
}

/// [`mixed`] as candump writes it.
pub(crate) fn mixed_as_candump() -> String {
    let mut out = Vec::new();
    for (t, i, f) in mixed() {
        candump::format_line(t, i.as_str(), &f, &mut out);
    }
    String::from_utf8(out).unwrap()
}

#[test]
fn candump_round_trip_line_by_line_and_through_the_reader() {
    let fr = mixed();
    let text = mixed_as_candump();
    let back: Vec<Record> = text
        .lines()
        .map(|l| candump::parse_line(l).unwrap().unwrap())
        .collect();
    assert_read_back(CANDUMP, &back, &fr);
    let back: Vec<Record> = candump::Reader::new(text.as_bytes(), candump::ReadOptions::default())
        .map(|r| r.unwrap())
        .collect();
    assert_read_back(CANDUMP, &back, &fr);
}

#[test]
fn golden_file_is_the_recording_as_candump_writes_it() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(GOLDEN);
    let want = mixed_as_candump();
    if std::env::var_os("DOGSYNC_REGENERATE").is_some_and(|v| v == "1") {
        std::fs::write(&path, &want).unwrap();
    }
    let have = std::fs::read_to_string(&path).unwrap();
    assert!(
        have == want,
        "{GOLDEN} is not fixture::mixed() as candump writes it \
         (DOGSYNC_REGENERATE=1 cargo test -p dogsync-can golden_file rewrites it):\n{have}\n---\n{want}"
    );
}
