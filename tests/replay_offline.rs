//! Offline replay: live run == replay (the recorded GW_CSB_CMD decisions are reproduced exactly),
//! the golden closed-loop fixture, and a tampered command located as the first divergence.
use dogsync::replay::closed_loop::{self, Episode};
use dogsync::replay::offline::{Offline, Report};
use dogsync_can::candump::{self, ReadOptions};
use dogsync_can::Codec;
use dogsync_physics::params::{rpm_to_rad_s, Params, Rig};
use dogsync_sync::curves::{generate, CurveSettings};
use dogsync_sync::lut::Lut;
use dogsync_sync::synchronizer::Thesis;
use std::time::Duration;

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/closed-loop.log");

fn lut(p: &Params) -> Lut {
    generate(p, &[Rig::Bench], &CurveSettings::thesis(p), &|_, _| {}).unwrap()
}

fn offline(p: &Params, lut: &Lut, log: &[u8]) -> Report {
    let ctl = Box::new(Thesis::thesis(p, lut, Rig::Bench).unwrap());
    let mut codec = Codec::contract();
    let mut off = Offline::new(&mut codec, ctl, &p.pneumatics).unwrap();
    let opts = ReadOptions {
        strict: true,
        ..Default::default()
    };
    for rec in candump::Reader::new(log, opts) {
        let rec = rec.unwrap();
        off.feed_on(rec.t.unwrap(), Some(rec.iface.as_str()), &rec.frame);
    }
    off.finish()
}

#[test]
fn live_closed_loop_replayed_offline_reproduces_every_command() {
    let p = Params::thesis();
    let lut = lut(&p);
    let g5 = p.gear(5).unwrap();
    let eps = [
        Episode::launch(3, 0.3, 2.5, 5),
        Episode::upshift(5, 7, rpm_to_rad_s(1600.0) / g5.total(), 0.4, 3.0, 6),
    ];
    let live = Box::new(Thesis::thesis(&p, &lut, Rig::Bench).unwrap());
    let t0 = Duration::from_secs(1_750_000_000) + Duration::from_micros(123_456);
    let frames = closed_loop::run(&p, live, Rig::Bench, true, &eps, t0).unwrap();
    let log = closed_loop::to_candump(&frames);
    // The live run synchronized for real: load phases and dog enables were commanded.
    let codec = Codec::contract();
    let (mut loads, mut enables, mut cmds) = (0, 0, 0);
    for (_, _, f) in &frames {
        if let Ok(d) = codec.decode(f) {
            if d.message.name == "GW_CSB_CMD" {
                cmds += 1;
                loads += (d.get("CsbSolenoidDuty").flatten().unwrap() > 0.0) as u32;
                enables += (d.get("DogEnable").flatten() == Some(1.0)) as u32;
            }
        }
    }
    assert!(loads > 0 && enables > 0, "loads {loads}, enables {enables}");
    let r = offline(&p, &lut, &log);
    assert_eq!(r.decisions.compared, cmds);
    assert_eq!(r.decisions.all, cmds, "{r:?}");
    assert_eq!(r.first_divergence, None);
    // The recorded GW_SYNC_STATUS estimate is the recomputed one to the wire resolution.
    let e = r.estimate_recorded_vs_recomputed.unwrap();
    assert!(e.max_abs_kpa <= 0.025 + 1e-9, "{e:?}");
    // The observer is open loop against the plant's own pneumatics: close but not exact.
    let s = r.estimate_vs_sensor.unwrap();
    assert!(s.rms_kpa > 0.0 && s.rms_kpa < 10.0, "{s:?}");
}

#[test]
fn golden_fixture_replays_without_divergence() {
    let p = Params::thesis();
    let lut = lut(&p);
    let log = std::fs::read(GOLDEN).unwrap();
    let r = offline(&p, &lut, &log);
    assert_eq!(r.cycle_source, "GW_CSB_CMD");
    // every recorded GW_CSB_CMD is a cycle, and every one agrees
    let cmds = String::from_utf8_lossy(&log)
        .matches(" vcan1 0CFF2003#")
        .count() as u64;
    assert!(cmds > 600, "{cmds} commands in the fixture");
    assert_eq!(r.decisions.compared, cmds);
    assert_eq!(r.decisions.all, cmds);
    assert_eq!(r.first_divergence, None);
    let o = r.observer_on_recorded_duty_vs_sensor.unwrap();
    assert!(o.samples > 500 && o.rms_kpa < 5.0, "{o:?}");
}

#[test]
fn a_tampered_command_is_the_first_divergence() {
    let p = Params::thesis();
    let lut = lut(&p);
    let text = std::fs::read_to_string(GOLDEN).unwrap();
    // Replace the 100th GW_CSB_CMD (a cycle with duty 0) by one commanding 60 %, with a valid
    // counter and checksum.
    let mut codec = Codec::contract();
    let mut n = 0;
    let mut when = String::new();
    let mut out = String::new();
    for line in text.lines() {
        let mut l = line.to_string();
        if line.contains(" 0CFF2003#") {
            n += 1;
            let rec = candump::parse_line(line).unwrap().unwrap();
            let counter = rec.frame.data()[7] & 0x0F;
            if n == 100 {
                assert_eq!(rec.frame.data()[0], 0, "{line}");
                let f = codec
                    .encode(
                        "GW_CSB_CMD",
                        &[("CsbSolenoidDuty", 60.0), ("DogEnable", 0.0)],
                    )
                    .unwrap();
                let f = dogsync_can::codec::stamp_tsc1(&f, counter);
                let mut v = Vec::new();
                candump::format_line(rec.t.unwrap(), "vcan1", &f, &mut v);
                l = String::from_utf8(v).unwrap().trim_end().to_string();
                when = line[1..18].to_string();
            }
        }
        out.push_str(&l);
        out.push('\n');
    }
    let r = offline(&p, &lut, out.as_bytes());
    let d = r.first_divergence.clone().expect("a divergence");
    assert_eq!(d.signal, "GW_CSB_CMD.CsbSolenoidDuty");
    assert_eq!((d.recorded, d.recomputed), (60.0, 0.0));
    let t_first: f64 = text[1..18].parse().unwrap();
    let t_when: f64 = when.parse().unwrap();
    assert!((d.t - (t_when - t_first)).abs() < 1e-6, "{d:?} at {when}");
    assert_eq!(
        r.decisions.compared - r.decisions.all,
        1,
        "{:?}",
        r.decisions
    );
}

/// The golden log with `edit` applied to each line (seconds since the first frame, the first
/// frame's time, the line) → the lines to write instead.
fn edited(edit: &mut dyn FnMut(f64, Duration, &str) -> Vec<String>) -> String {
    let text = std::fs::read_to_string(GOLDEN).unwrap();
    let mut t0 = None;
    let mut out = String::new();
    for line in text.lines() {
        let rec = candump::parse_line(line).unwrap().unwrap();
        let t = rec.t.unwrap();
        let t0 = *t0.get_or_insert(t);
        for l in edit((t - t0).as_secs_f64(), t0, line) {
            out.push_str(&l);
            out.push('\n');
        }
    }
    out
}

fn overlaps(spans: &[[f64; 2]], a: f64, b: f64) -> Vec<[f64; 2]> {
    spans
        .iter()
        .copied()
        .filter(|s| s[1] >= a && s[0] < b)
        .collect()
}

#[test]
fn without_gbx_status_for_3_4_s_the_replay_commands_no_load_and_no_dog_enable() {
    // GBX_STATUS removed from 1.10 s to 4.5 s (the first shift's dog is enabled at 1.093 s, the
    // second shift loads at 3.753 s in the recording). Before GBX_STATUS had a timeout, DogEnable
    // stayed 1 from 1.213 s for 318 cycles into the next shift, with 2 safe cycles.
    let p = Params::thesis();
    let lut = lut(&p);
    let reference = offline(&p, &lut, &std::fs::read(GOLDEN).unwrap());
    assert_eq!(
        reference.enable_spans.len(),
        2,
        "{:?}",
        reference.enable_spans
    );
    assert_eq!(reference.load_spans.len(), 2, "{:?}", reference.load_spans);
    let log = edited(&mut |t, _, l| {
        if l.contains(" 0CFF1180#") && (1.10..4.5).contains(&t) {
            vec![]
        } else {
            vec![l.to_string()]
        }
    });
    let r = offline(&p, &lut, log.as_bytes());
    // the status is stale 30 ms after its last frame (1.0915 s): safe from the next cycle on
    let stale_from = 1.0915 + 0.030 + 0.010;
    assert!(
        overlaps(&r.enable_spans, stale_from, 4.5).is_empty(),
        "DogEnable while GBX_STATUS is missing: {:?}",
        r.enable_spans
    );
    assert!(
        overlaps(&r.load_spans, stale_from, 4.5).is_empty(),
        "load while GBX_STATUS is missing: {:?}",
        r.load_spans
    );
    // safe from the stale status until it is back (and 3 frames long) at 4.5 s
    assert!(r.safe_cycles >= 330, "{} safe cycles", r.safe_cycles);
}

#[test]
fn spoofed_gearbox_frames_on_the_vehicle_bus_change_nothing_in_the_replay() {
    // GBX_STATUS (all n/a, counter +1, valid checksum) on the vehicle interface every 2 ms from
    // 1.10 to 4.5 s, and GBX_SENSORS the same way every 5 ms. Before the bus was checked first,
    // the 2 ms GBX_STATUS made the core refuse 354 genuine gearbox frames (DogEnable diverged at
    // 1.213 s, no brake at 3.753 s); at 5 ms only 17 of 250 genuine GBX_SENSORS got through.
    let p = Params::thesis();
    let lut = lut(&p);
    let reference = offline(&p, &lut, &std::fs::read(GOLDEN).unwrap());
    for (id, every_s) in [(0x0CFF_1180u32, 0.002), (0x0CFF_1080, 0.005)] {
        let mut codec = Codec::contract();
        let name = if id == 0x0CFF_1180 {
            "GBX_STATUS"
        } else {
            "GBX_SENSORS"
        };
        let mut next = 1.10;
        let mut inserted = 0u64;
        let log = edited(&mut |t, t0, l| {
            let mut v = Vec::new();
            while next < 4.5 && next <= t {
                let f = codec.encode(name, &[]).unwrap(); // every signal n/a
                assert_eq!(f.id(), id);
                let mut b = Vec::new();
                let at = t0 + Duration::from_micros((next * 1e6).round() as u64);
                candump::format_line(at, "vcan0", &f, &mut b);
                v.push(String::from_utf8(b).unwrap().trim_end().to_string());
                inserted += 1;
                next += every_s;
            }
            v.push(l.to_string());
            v
        });
        assert!(inserted > 600, "{inserted}");
        let r = offline(&p, &lut, log.as_bytes());
        let (d, d0) = (r.gateway_drops, reference.gateway_drops);
        assert_eq!(d.rx_wrong_bus - d0.rx_wrong_bus, inserted, "{name}");
        assert_eq!(
            d.rx_counter_window, d0.rx_counter_window,
            "{name}: genuine frames refused"
        );
        assert_eq!(
            r.decisions.all, r.decisions.compared,
            "{name}: {:?}",
            r.first_divergence
        );
        assert_eq!(r.first_divergence, None, "{name}");
        assert_eq!(r.enable_spans, reference.enable_spans, "{name}");
        assert_eq!(r.load_spans, reference.load_spans, "{name}");
    }
}
