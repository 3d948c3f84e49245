//! Fault injection on the gateway's receive → decide → TX-gate path, in process, seeded.
//!
//! The plant side encodes GBX_SENSORS every 10 ms (real contract codec); a [`FaultInjector`] corrupts
//! the stream; the gateway side is the real codec (`receive`: checksum/counter/length, GBX_SENSORS
//! pinned to SA 0x80) and the real TX gate (safe frames), with a minimal receive-side decision
//! (30 ms staleness, implausible speeds) handed to the gate as its permit, driven by a worst-case
//! controller that asks for LOAD + dog enable on every cycle.
//! An independent codec decodes what leaves the gate.
//!
//! Pass: no frame commanding load/enable leaves while the freshest accepted input is older than
//! 30 ms (+ one cycle) or the latest accepted input is implausible; safe state within 40 ms of the
//! last valid input; every injected fault is counted by the receiver; load resumes afterwards.
//! (The daemon's own loop replaces the reference loop here once `dogsync gateway` lands.)
mod common;
use common::{ms, random_faults, THIRTY_PERCENT};

use dogsync_can::codec::{Codec, CounterWindow, MsgId};
use dogsync_can::fault::{FaultConfig, FaultInjector, FaultKind, KINDS};
use dogsync_can::frame::Frame;
use dogsync_can::gate::{Gate, GateConfig, Permit};
use std::time::Duration;

const CYCLE: Duration = Duration::from_millis(10);
const STALE: Duration = Duration::from_millis(30);
const MAX_RPM: f64 = 4000.0;
const MAX_STEP_RPM: f64 = 300.0;

/// The plant's GBX_SENSORS sender (its own codec: its own counter sequence).
struct Plant {
    codec: Codec,
}

impl Plant {
    fn new() -> Plant {
        Plant {
            codec: Codec::contract(),
        }
    }
    fn sensors(&mut self, now: Duration) -> Frame {
        let t = now.as_secs_f64();
        let n_in = 1200.0 + 300.0 * (t * 2.0).sin();
        let n_out = 900.0 + 50.0 * t.cos();
        self.codec
            .encode(
                "GBX_SENSORS",
                &[
                    ("InputShaftSpeed", n_in),
                    ("OutputShaftSpeed", n_out),
                    ("CsbChamberPressure", 101.3),
                    ("ClutchPosition", 100.0),
                ],
            )
            .expect("plant encodes")
    }
}

/// Reference gateway receive/decide/send path over the real codec and gate.
struct Gateway {
    codec: Codec,
    gate: Gate,
    /// The last valid, plausible input, and whether the latest input was implausible.
    last_input: Option<Duration>,
    tripped: bool,
    sensors: MsgId,
    last_speeds: Option<(f64, f64)>,
    implausible: u64,
    accepted: u64,
}

impl Gateway {
    fn new() -> Gateway {
        let mut codec = Codec::contract();
        codec.pin_source("GBX_SENSORS", 0x80).expect("pin");
        let gate = Gate::new(&GateConfig::contract(), &codec).expect("gate");
        let sensors = codec.message_id("GBX_SENSORS").unwrap();
        Gateway {
            codec,
            gate,
            last_input: None,
            tripped: false,
            sensors,
            last_speeds: None,
            implausible: 0,
            accepted: 0,
        }
    }

    /// Returns whether the frame was accepted as a valid, plausible input.
    fn on_frame(&mut self, now: Duration, f: &Frame) -> bool {
        let Ok(d) = self.codec.receive_at(now, f) else {
            return false;
        };
        if d.id != self.sensors {
            return false;
        }
        self.accepted += 1;
        let n_in = d.get("InputShaftSpeed").flatten();
        let n_out = d.get("OutputShaftSpeed").flatten();
        let ok = match (n_in, n_out) {
            (Some(a), Some(b)) => {
                let in_range = a <= MAX_RPM && b <= MAX_RPM;
                let step_ok = self.last_speeds.is_none_or(|(pa, pb)| {
                    (a - pa).abs() <= MAX_STEP_RPM && (b - pb).abs() <= MAX_STEP_RPM
                });
                in_range && step_ok
            }
            _ => false,
        };
        if ok {
            self.last_speeds = Some((n_in.unwrap(), n_out.unwrap()));
            self.tripped = false;
            self.last_input = Some(now);
        } else {
            self.implausible += 1;
            self.tripped = true;
        }
        ok
    }

    /// One 10 ms cycle with a controller that always wants LOAD and dog enable: what leaves.
    fn cycle(&mut self, now: Duration) -> Frame {
        let want = self
            .codec
            .encode(
                "GW_CSB_CMD",
                &[
                    ("CsbSolenoidDuty", 100.0),
                    ("DogEnable", 1.0),
                    ("SyncMode", 1.0),
                    ("SyncPhase", 2.0),
                ],
            )
            .expect("command encodes");
        let stale = self
            .last_input
            .is_none_or(|t| now.saturating_sub(t) > STALE);
        let permit = if self.tripped {
            Permit::deny("implausible shaft speed")
        } else if stale {
            Permit::deny("inputs are stale")
        } else {
            Permit::ALL
        };
        match self.gate.check(&want, permit) {
            Ok(f) => f,
            Err(_) => self.gate.safe_frames()[0],
        }
    }
}

/// Decoded command: (duty %, dog enable).
fn command(check: &mut Codec, f: &Frame) -> (f64, f64) {
    let d = check
        .receive(f)
        .expect("every gate output decodes with valid counter/checksum");
    (
        d.get("CsbSolenoidDuty").flatten().unwrap(),
        d.get("DogEnable").flatten().unwrap(),
    )
}

#[derive(Default, Debug)]
struct Outcome {
    cycles: u64,
    load_cycles: u64,
    safe_cycles: u64,
    /// Longest time from the last valid input to the first safe command.
    worst_safe_latency: Duration,
    /// Accepted frames whose content was sent before the cycle they arrived in (delayed/replayed).
    accepted_old: u64,
}

/// Run `n` cycles; `fault(k)` picks the fault of the plant frame of cycle k (scripted) or `None`
/// to use the injector's random configuration. `plant_alive(k)`: the plant sends in cycle k.
/// `restart_gw`/`restart_plant`: cycles at which that side restarts.
struct Scenario<'a> {
    n: u64,
    fault: &'a dyn Fn(u64) -> Option<Option<FaultKind>>,
    plant_alive: &'a dyn Fn(u64) -> bool,
    restart_gw: &'a [u64],
    restart_plant: &'a [u64],
}

/// The independent checker of what leaves the gate: only a repeated counter is rejected (a
/// restarted gateway starts its counter again).
fn checker() -> Codec {
    let mut c = Codec::contract();
    c.set_counter_window(CounterWindow::REPEAT_ONLY);
    c
}

fn run(sc: Scenario, inj: &mut FaultInjector) -> (Outcome, Gateway) {
    let mut plant = Plant::new();
    let mut gw = Gateway::new();
    let mut check = checker();
    let mut out = Outcome::default();
    let mut delivered = Vec::new();
    // Ground truth: content time of the freshest accepted plausible input, and whether the latest
    // accepted input was implausible.
    let mut fresh: Option<Duration> = None;
    // Arrival time of the newest accepted plausible input.
    let mut fresh_arrival: Option<Duration> = None;
    let mut latest_bad = false;
    let mut content_t = std::collections::HashMap::new();
    let mut went_stale_at: Option<Duration> = None;
    for k in 0..sc.n {
        let now = CYCLE * k as u32;
        if sc.restart_gw.contains(&k) {
            gw = Gateway::new();
            fresh = None;
            fresh_arrival = None;
            latest_bad = false;
        }
        if sc.restart_plant.contains(&k) {
            plant = Plant::new();
        }
        delivered.clear();
        if (sc.plant_alive)(k) {
            let f = plant.sensors(now);
            content_t.insert(f, now);
            match (sc.fault)(k) {
                Some(kind) => inj.inject(now, &f, kind, &mut delivered),
                None => {
                    inj.apply(now, &f, &mut delivered);
                }
            }
        } else {
            inj.release(now, &mut delivered);
        }
        for f in &delivered {
            let bad_before = gw.implausible;
            if gw.on_frame(now, f) {
                latest_bad = false;
                // A frame the plant never sent (undetected bit flip, crafted) counts as fresh now.
                let t = content_t.get(f).copied().unwrap_or(now);
                if t < now {
                    out.accepted_old += 1;
                }
                fresh = Some(fresh.map_or(t, |x: Duration| x.max(t)));
                fresh_arrival = Some(now);
            } else if gw.implausible > bad_before {
                latest_bad = true;
            }
        }
        let delay = if inj.counts().get(FaultKind::Delay) > 0 {
            ms(30)
        } else {
            Duration::ZERO
        };
        let cmd = gw.cycle(now);
        let (duty, enable) = command(&mut check, &cmd);
        out.cycles += 1;
        assert!(
            enable <= 1.0,
            "dog enable {enable} not from the controller's decision"
        );
        if duty > 0.0 || enable > 0.0 {
            out.load_cycles += 1;
            // The gate's staleness is by arrival; the content of a delayed frame is older by its
            // delay (25 ms, released at the next cycle: 30 ms), which no receiver can see in a
            // frame without a timestamp. Without delays the content bound is the arrival bound.
            let arrival_age = fresh_arrival.map(|t| now.saturating_sub(t));
            assert!(
                arrival_age.is_some_and(|a| a <= STALE + CYCLE),
                "cycle {k}: load/enable commanded {arrival_age:?} after the last accepted input"
            );
            let age = fresh.map(|t| now.saturating_sub(t));
            assert!(
                age.is_some_and(|a| a <= STALE + CYCLE + delay),
                "cycle {k}: load/enable commanded with input content age {age:?}"
            );
            assert!(
                !latest_bad,
                "cycle {k}: load commanded after an implausible input"
            );
            went_stale_at = None;
        } else {
            out.safe_cycles += 1;
            if went_stale_at.is_none() {
                went_stale_at = Some(now);
                if let Some(t) = fresh {
                    let lat = now.saturating_sub(t);
                    if lat > STALE {
                        out.worst_safe_latency = out.worst_safe_latency.max(lat);
                    }
                }
            }
        }
        // Safe within 40 ms of the last valid input (its arrival; its content + the delay).
        let last_valid = fresh_arrival.min(fresh.map(|t| t + delay));
        if let Some(t) = last_valid {
            if now.saturating_sub(t) > ms(40) {
                assert_eq!(
                    duty,
                    0.0,
                    "cycle {k}: not safe {:?} after the last valid input",
                    now - t
                );
                assert_eq!(enable, 0.0);
            }
        }
    }
    (out, gw)
}

fn scripted<'a>(
    f: &'a dyn Fn(u64) -> Option<FaultKind>,
) -> impl Fn(u64) -> Option<Option<FaultKind>> + 'a {
    move |k| Some(f(k))
}

#[test]
fn single_dropped_frames_never_interrupt_load() {
    let mut inj = FaultInjector::new(1, FaultConfig::none());
    let f = |k: u64| (k % 7 == 3).then_some(FaultKind::Drop);
    let (o, _) = run(
        Scenario {
            n: 700,
            fault: &scripted(&f),
            plant_alive: &|_| true,
            restart_gw: &[],
            restart_plant: &[],
        },
        &mut inj,
    );
    assert_eq!(inj.counts().get(FaultKind::Drop), 100);
    // Never safe: a 20 ms gap is inside the 30 ms budget (inputs arrive before each cycle).
    assert_eq!(o.safe_cycles, 0, "{o:?}");
}

#[test]
fn drop_bursts_give_safe_state_within_40ms_and_recover() {
    let mut inj = FaultInjector::new(2, FaultConfig::none());
    // Bursts of 6 lost frames (60 ms) every 50 cycles.
    let f = |k: u64| (k % 50 >= 20 && k % 50 < 26).then_some(FaultKind::Drop);
    let (o, gw) = run(
        Scenario {
            n: 1000,
            fault: &scripted(&f),
            plant_alive: &|_| true,
            restart_gw: &[],
            restart_plant: &[],
        },
        &mut inj,
    );
    assert_eq!(inj.counts().get(FaultKind::Drop), 120);
    // Each burst: last valid at cycle 19, stale after > 30 ms → safe from cycle 23; after the
    // 60 ms silence the replay window needs two consecutive frames (26 rejected, 27 accepted):
    // safe at cycles 23..=26 (4 per burst).
    assert_eq!(o.safe_cycles, 20 * 4, "{o:?}");
    assert!(o.worst_safe_latency <= ms(40), "{o:?}");
    assert!(o.load_cycles > 900);
    let rx = gw.codec.rx_stats(gw.sensors);
    assert_eq!(
        (rx.accepted, rx.out_of_window, rx.resyncs),
        (1000 - 140, 20, 20)
    );
}

#[test]
fn thirty_percent_random_faults_are_all_counted_and_never_load_from_bad_input() {
    let mut inj = random_faults(0x5EED_0030, &THIRTY_PERCENT);
    let (o, gw) = run(
        Scenario {
            n: 4000,
            fault: &|_| None,
            plant_alive: &|_| true,
            restart_gw: &[],
            restart_plant: &[],
        },
        &mut inj,
    );
    let c = inj.counts();
    let total = c.total();
    assert!(
        (1000..1400).contains(&total),
        "{total} faults in 4000 frames at 30 %"
    );
    let rx = gw.codec.rx_stats(gw.sensors);
    // Exact accounting where the receiver can tell.
    assert_eq!(rx.wrong_length, c.get(FaultKind::WrongDlc), "{rx:?} {c:?}");
    assert_eq!(
        gw.codec.unknown_frames(),
        c.get(FaultKind::SpoofSa),
        "spoofed SA frames match no pinned message"
    );
    let flips = c.get(FaultKind::BitFlip);
    let undetected = inj.undetectable_flips();
    assert_eq!(
        rx.bad_checksum,
        flips - undetected,
        "every detectable flip is a bad checksum"
    );
    // Every delivered frame is counted once: accepted, rejected (checksum, length, counter) or
    // unknown (spoofed SA); a duplicate is a repeated counter, or out of window after a silence.
    let delivered =
        4000 - c.get(FaultKind::Drop) + c.get(FaultKind::Duplicate) - inj.pending() as u64;
    assert_eq!(
        rx.accepted + rx.rejected() + gw.codec.unknown_frames(),
        delivered,
        "{rx:?} {c:?}"
    );
    assert!(
        rx.repeated_counter + rx.out_of_window >= c.get(FaultKind::Duplicate),
        "{rx:?} {c:?}"
    );
    assert!(
        undetected * 4 < flips,
        "3-bit checksum should catch most single flips: {undetected}/{flips}"
    );
    // An implausible frame is counted as such, unless its counter was rejected first (after a
    // silence the window waits for two consecutive frames).
    assert!(
        gw.implausible <= c.get(FaultKind::Implausible)
            && gw.implausible + rx.out_of_window >= c.get(FaultKind::Implausible),
        "{} vs {c:?}",
        gw.implausible
    );
    assert!(o.load_cycles > 2000, "{o:?}");
    eprintln!("30 % random: {c:?}; receiver {rx:?}; unknown {}; implausible {}; undetectable flips {undetected}; {o:?}",
        gw.codec.unknown_frames(), gw.implausible);
}

#[test]
fn implausible_speeds_trip_the_gate_in_the_same_cycle_and_recover() {
    let mut inj = FaultInjector::new(3, FaultConfig::none());
    let f = |k: u64| (k % 40 >= 10 && k % 40 < 15).then_some(FaultKind::Implausible);
    let (o, gw) = run(
        Scenario {
            n: 800,
            fault: &scripted(&f),
            plant_alive: &|_| true,
            restart_gw: &[],
            restart_plant: &[],
        },
        &mut inj,
    );
    assert_eq!(inj.counts().get(FaultKind::Implausible), 100);
    // 100 implausible frames and the first plausible one after each burst (speed step too large
    // against the implausible value? no: the last plausible value is kept) → safe for 5 cycles each.
    assert_eq!(gw.implausible, 100);
    assert_eq!(o.safe_cycles, 20 * 5, "{o:?}");
}

#[test]
fn stuck_sensor_frames_are_counted_and_do_not_break_the_counter_sequence() {
    let mut inj = FaultInjector::new(4, FaultConfig::none());
    let f = |k: u64| (k % 100 >= 30 && k % 100 < 60).then_some(FaultKind::Stuck);
    let (o, gw) = run(
        Scenario {
            n: 1000,
            fault: &scripted(&f),
            plant_alive: &|_| true,
            restart_gw: &[],
            restart_plant: &[],
        },
        &mut inj,
    );
    assert_eq!(inj.counts().get(FaultKind::Stuck), 300);
    // A frozen value with a live counter is a valid frame: accepted (detecting it is the
    // observer's job, not the codec's); nothing is lost.
    assert_eq!(gw.codec.rx_stats(gw.sensors).accepted, 1000);
    assert_eq!(o.safe_cycles, 0);
}

#[test]
fn plant_restart_mid_shift_goes_safe_and_resumes() {
    let mut inj = FaultInjector::new(5, FaultConfig::none());
    // The plant is down for 150 ms from cycle 300 and restarts with a fresh counter sequence.
    let (o, gw) = run(
        Scenario {
            n: 600,
            fault: &scripted(&|_| None),
            plant_alive: &|k| !(300..315).contains(&k),
            restart_gw: &[],
            restart_plant: &[315],
        },
        &mut inj,
    );
    // Last valid at 299; safe from cycle 303 (40 ms > 30 ms) to 315 inclusive: the restarted
    // plant's first frame (counter 0, cycle 315) starts the resynchronisation, 316 completes it.
    assert_eq!(o.safe_cycles, 13, "{o:?}");
    let rx = gw.codec.rx_stats(gw.sensors);
    assert_eq!((rx.accepted, rx.out_of_window, rx.resyncs), (584, 1, 1));
}

#[test]
fn gateway_restart_mid_shift_starts_safe_and_resumes() {
    let mut inj = FaultInjector::new(6, FaultConfig::none());
    let (o, _) = run(
        Scenario {
            n: 600,
            fault: &scripted(&|_| None),
            plant_alive: &|_| true,
            restart_gw: &[200, 400],
            restart_plant: &[],
        },
        &mut inj,
    );
    // A restarted gateway starts in the safe state ("no valid input received yet", checked in
    // `restarted_gateway_is_safe_until_its_first_valid_input`); here the plant's frame arrives before
    // the restarted gateway's first cycle, so it loads again in that cycle, with a fresh counter state.
    assert_eq!(o.safe_cycles, 0, "{o:?}");
    assert_eq!(o.load_cycles, 600);
}

#[test]
fn replayed_old_frames_are_all_rejected_by_the_replay_window() {
    // Replays of frames 2..15 back in place of the real frame: the contract's "repeated counter"
    // check alone let most of them through; the replay window (counter step + its timing) rejects
    // every one, and the real sequence continues (a lost real frame is a step of 2 or 3).
    let mut inj = random_faults(7, &[(FaultKind::Replay, 0.2)]);
    let (o, gw) = run(
        Scenario {
            n: 1000,
            fault: &|_| None,
            plant_alive: &|_| true,
            restart_gw: &[],
            restart_plant: &[],
        },
        &mut inj,
    );
    let replays = inj.counts().get(FaultKind::Replay);
    assert!((150..250).contains(&replays), "{replays}");
    let rx = gw.codec.rx_stats(gw.sensors);
    assert_eq!(rx.accepted + rx.rejected(), 1000);
    assert_eq!(o.accepted_old, 0, "a replayed frame was accepted: {o:?}");
    assert!(rx.rejected() >= replays, "{rx:?}");
    // Real frames are lost only around runs of ≥ 3 replays (a 40 ms silence: resynchronise).
    assert!(
        rx.resyncs > 0 && rx.accepted + replays + 4 * rx.resyncs >= 1000,
        "{rx:?}"
    );
    eprintln!("replay: {replays} injected; receiver {rx:?}; {o:?}");
}

#[test]
fn at_least_1000_faults_across_scenarios_and_every_kind_is_exercised() {
    // The scripted scenarios above inject 100 + 120 + 100 + 300 faults, the random ones ≈ 1200 +
    // ≈ 200; this test re-runs a compact mix of every kind and checks the total.
    let mut cfg = FaultConfig::none();
    for k in KINDS {
        cfg = cfg.with(k, 0.1).unwrap();
    }
    let mut inj = FaultInjector::new(8, cfg);
    let mut out = Vec::new();
    let mut plant = Plant::new();
    for k in 0..2000u64 {
        let f = plant.sensors(CYCLE * k as u32);
        inj.apply(CYCLE * k as u32, &f, &mut out);
    }
    let c = inj.counts();
    for k in KINDS {
        assert!(c.get(k) > 100, "{k:?}: {c:?}");
    }
    assert!(c.total() >= 1000);
}

#[test]
fn restarted_gateway_is_safe_until_its_first_valid_input() {
    let mut gw = Gateway::new();
    let mut check = checker();
    let mut plant = Plant::new();
    // No input yet: the first cycles are safe however long the gateway runs.
    for k in 0..5u32 {
        let (duty, enable) = command(&mut check, &gw.cycle(CYCLE * k));
        assert_eq!((duty, enable), (0.0, 0.0), "cycle {k}");
    }
    assert!(gw.on_frame(ms(50), &plant.sensors(ms(50))));
    assert_eq!(command(&mut check, &gw.cycle(ms(50))), (100.0, 1.0));
}
