//! The mixed-frame recording the log-format tests share: classic, extended, remote, FD (with and
//! without bit-rate switch and error state) and error frames on two interfaces, with times that
//! differ below the microsecond and an hour's gap. `tests/data/mixed-frames.log` is this recording
//! as candump writes it (the tools tier cross-checks it in python-can and asammdf); the test here
//! keeps the two equal and rewrites the file when `DOGSYNC_REGENERATE=1`.

use crate::candump::{self, IfName, Record};
use crate::frame::Frame;
use crate::logfmt::{asc, blf, mf4, ChannelMap, Format};
use std::io::Cursor;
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

/// `(t, iface, frame)` as a log of `format` written by dogsync and read back with the default
/// channel map keeps it: candump and ASC keep whole microseconds, ASC keeps no error class or
/// data, and the channel formats number `vcanK` as channel K+1, read back as `canK`.
pub(crate) fn kept(
    format: Format,
    t: Duration,
    iface: IfName,
    f: &Frame,
) -> (Duration, String, Frame) {
    let micros = |t: Duration| Duration::from_micros(t.as_micros() as u64);
    let channel = |i: IfName| i.as_str().replacen("vcan", "can", 1);
    match format {
        Format::Candump => (micros(t), iface.as_str().to_string(), *f),
        Format::Asc if f.is_error() => {
            (micros(t), channel(iface), Frame::new_error(0, &[]).unwrap())
        }
        Format::Asc => (micros(t), channel(iface), *f),
        Format::Blf | Format::Mf4 => (t, channel(iface), *f),
    }
}

/// Assert that `back`, read from a `format` log of `written`, is `written` as the format keeps it.
pub(crate) fn assert_read_back(
    format: Format,
    back: &[Record],
    written: &[(Duration, IfName, Frame)],
) {
    assert_eq!(back.len(), written.len(), "{format}: records read back");
    for (k, (r, (t, i, f))) in back.iter().zip(written).enumerate() {
        let (t, iface, frame) = kept(format, *t, *i, f);
        assert_eq!(r.t, Some(t), "{format}: record {k}: time");
        assert_eq!(r.iface.as_str(), iface, "{format}: record {k}: interface");
        assert_eq!(r.frame, frame, "{format}: record {k}: frame");
    }
}

/// `fr` written as a complete `format` log by dogsync's writer (default channel map).
pub(crate) fn write(format: Format, fr: &[(Duration, IfName, Frame)]) -> Vec<u8> {
    let channels = ChannelMap::default;
    let cursor = || Cursor::new(Vec::new());
    match format {
        Format::Candump => {
            let mut out = Vec::new();
            for (t, i, f) in fr {
                candump::format_line(*t, i.as_str(), f, &mut out);
            }
            out
        }
        Format::Asc => {
            let mut w = asc::Writer::new(Vec::new(), channels());
            fr.iter().for_each(|(t, i, f)| w.write(*t, *i, f).unwrap());
            w.finish().unwrap();
            w.into_inner()
        }
        Format::Blf => {
            let mut w = blf::Writer::new(cursor(), channels()).unwrap();
            fr.iter().for_each(|(t, i, f)| w.write(*t, *i, f).unwrap());
            w.finish().unwrap();
            w.into_inner().into_inner()
        }
        Format::Mf4 => {
            let mut w = mf4::Writer::new(cursor(), channels()).unwrap();
            fr.iter().for_each(|(t, i, f)| w.write(*t, *i, f).unwrap());
            w.finish().unwrap();
            w.into_inner().into_inner()
        }
    }
}

/// The records of a whole `format` log in `bytes` (default channel map); a damaged log panics.
pub(crate) fn read(format: Format, bytes: &[u8]) -> Vec<Record> {
    let channels = ChannelMap::default;
    match format {
        Format::Candump => candump::Reader::new(bytes, candump::ReadOptions::default())
            .map(|r| r.unwrap())
            .collect(),
        Format::Asc => asc::Reader::new(bytes, true, channels())
            .map(|r| r.unwrap())
            .collect(),
        Format::Blf => blf::Reader::new(bytes, channels())
            .unwrap()
            .map(|r| r.unwrap())
            .collect(),
        Format::Mf4 => mf4::Reader::new(bytes, channels())
            .unwrap()
            .map(|r| r.unwrap())
            .collect(),
    }
}

/// Write `fr` as a `format` log, read it back and assert it is `fr` as the format keeps it.
pub(crate) fn assert_round_trip(format: Format, fr: &[(Duration, IfName, Frame)]) {
    assert_read_back(format, &read(format, &write(format, fr)), fr);
}

/// [`mixed`] as candump writes it.
pub(crate) fn mixed_as_candump() -> String {
    String::from_utf8(write(Format::Candump, &mixed())).unwrap()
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
