//! The gateway's safety matrix, in the style of opendbc's safety tests: for every required input
//! (GBX_SENSORS, GBX_STATUS) and every fault — lost, stale (read late, dated by its arrival), on
//! the wrong bus, from a spoofed source address, replayed, n/a values, implausible values,
//! intermittent (bad every other frame), a valid status whose phase forbids actuation — a
//! foreign sender of our GW_CSB_CMD, and the CAN controller of the gearbox or the vehicle bus
//! reporting bus-off (a SocketCAN error frame) while valid frames keep arriving: the command is safe (duty 0, DogEnable 0) from the first cycle
//! after the fault is detectable and stays safe until the input has recovered (3 good frames in a
//! row; after a bus-off, 3 good frames after the controller's restart report); faults that must not matter (wrong-bus, spoofed-SA and replayed frames *next to* the
//! genuine stream) leave the command stream exactly as in the fault-free run.
//!
//! The same table runs over the real [`GatewayCore`] (frames and cycles interleaved by a scripted
//! clock) and over the real async loop `gateway::cycle_loop::run` (in-memory buses, paused tokio time).
//! The controller asks for load and dog enable in every cycle with a requested gear
//! (`common::AlwaysLoad`), and the I/O unit reports ShiftPhase 4 (waiting for dog enable), so in the
//! fault-free run every cycle actuates and only the gateway's safety logic can make it safe.
//!
//! Mutation check (`every_interlock_is_needed_by_the_matrix`): each interlock of
//! [`Interlocks`] switched off in turn, the core matrix must have at least one failing case.

mod common;
use common::{actuating_cmd, ms, AlwaysLoad};
use dogsync::daemon::config::{DaemonConfig, GatewayConfig};
use dogsync::daemon::gateway::core::GatewayCore;
use dogsync::daemon::gateway::cycle_loop::{self, Control, Options, Prepared};
use dogsync::daemon::gateway::safety::{Input, Interlocks, RECOVER_FRAMES};
use dogsync::daemon::gateway::settings::{CoreSettings, Counters};
use dogsync::daemon::notify::Notifier;
use dogsync::daemon::side::{Outbox, Side};
use dogsync_can::bus::{now_since_epoch, Bus, BusError, MemoryBus, Received, VirtualBus};
use dogsync_can::frame::Frame;
use dogsync_can::wire::{CsbCmd, GbxSensors, GbxStatus, Msg, Wire};
use dogsync_can::Codec;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::mpsc;
use tokio::time::Instant;

/// The fault window [F0, F1) and the end of a run (ms since the gateway's start).
const F0: u64 = 500;
const F1: u64 = 800;
const END: u64 = 1200;
/// Both inputs' timeout (contract: 30 ms).
const TIMEOUT: u64 = 30;
/// The I/O unit sends 3 ms after each 10 ms cycle of the gateway.
const OFFSET: u64 = 3;
/// How late the stale case's frames are read.
const READ_LATE: u64 = 40;
const IO_SA: u8 = 0x80;
const SPOOF_SA: u8 = 0x42;

fn us(x: u64) -> Duration {
    Duration::from_micros(x)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    /// The input's frames stop.
    Lost,
    /// The input's frames reach the gateway 40 ms late, dated by their arrival.
    Stale,
    /// The input's frames come on the vehicle bus instead.
    WrongBus,
    /// Genuine frames go on; a node on the vehicle bus sends the input's message every 2 ms (all
    /// n/a, counter incrementing, valid checksum).
    WrongBusAlongside,
    /// The input's frames come from SA 0x42 instead of 0x80 (the I/O unit's SA is pinned).
    SpoofedSa,
    /// Genuine frames go on; SA 0x42 sends the message too, every 2 ms, all n/a.
    SpoofedSaAlongside,
    /// The input's last genuine frame is replayed every 10 ms instead of new ones.
    Replayed,
    /// Genuine frames go on; each is followed 3 ms later by the one 5 transmissions older.
    ReplayedAlongside,
    /// Valid frames whose values are n/a (sensors: input shaft speed; status: ShiftPhase).
    NotAvailable,
    /// Valid frames with implausible values (sensors: 1000 → 3000 rpm, held; status: ShiftPhase 9,
    /// not in the contract's table).
    Implausible,
    /// Every other frame n/a.
    Intermittent,
    /// Status only: valid frames reporting ShiftPhase 0 (in gear) — the synchronizer's request for
    /// load and dog enable must not pass.
    PhaseForbids,
    /// A GW_CSB_CMD (duty 100 %, DogEnable 1) from another node on the gearbox bus, once.
    ForeignCommand,
    /// The gearbox bus's controller reports bus-off (error frame) 5 ms into the window and its
    /// restart at the window's end; the genuine frames go on throughout (queued before, or
    /// received by a controller that only cannot send). Once.
    GearboxBusOff,
    /// The same on the vehicle bus. Once.
    VehicleBusOff,
}

const FAULTS: [Fault; 15] = [
    Fault::Lost,
    Fault::Stale,
    Fault::WrongBus,
    Fault::WrongBusAlongside,
    Fault::SpoofedSa,
    Fault::SpoofedSaAlongside,
    Fault::Replayed,
    Fault::ReplayedAlongside,
    Fault::NotAvailable,
    Fault::Implausible,
    Fault::Intermittent,
    Fault::PhaseForbids,
    Fault::ForeignCommand,
    Fault::GearboxBusOff,
    Fault::VehicleBusOff,
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Case {
    input: Input,
    fault: Fault,
}

/// Every case of the matrix (the foreign command, the bus-offs and the forbidding phase once each).
fn cases() -> Vec<Case> {
    let mut v = Vec::new();
    for input in [Input::Sensors, Input::Status] {
        for fault in FAULTS {
            let once = matches!(
                fault,
                Fault::ForeignCommand | Fault::GearboxBusOff | Fault::VehicleBusOff
            ) && input == Input::Status;
            let status_only = fault == Fault::PhaseForbids && input == Input::Sensors;
            if !once && !status_only {
                v.push(Case { input, fault });
            }
        }
    }
    v
}

/// One frame on a bus: when it arrives, when the gateway reads it (the stale case reads late).
#[derive(Debug, Clone, Copy)]
struct Ev {
    arrive_us: u64,
    read_us: u64,
    side: Side,
    frame: Frame,
}

fn sensors_value(input_rpm: Option<f64>) -> GbxSensors {
    GbxSensors {
        input_rpm,
        output_rpm: Some(900.0),
        chamber_kpa: None,
        clutch_pct: Some(100.0),
    }
}

fn status_value(phase: Option<u8>) -> GbxStatus {
    GbxStatus {
        requested_gear: Some(3),
        current_gear: Some(0),
        shift_phase: phase,
        split_shifting: Some(false),
        range_shifting: Some(false),
        main_position: Some(0.0),
        split_position: Some(-1.0),
        range_position: Some(-1.0),
    }
}

fn na_sensors() -> GbxSensors {
    GbxSensors::default()
}

/// The traffic of one case (`None`: the fault-free run).
fn traffic(case: Option<Case>) -> Vec<Ev> {
    let mut io = Wire::contract();
    let mut attacker = Wire::contract();
    let mut evs = Vec::new();
    let push = |evs: &mut Vec<Ev>, t: u64, side: Side, frame: Frame| {
        evs.push(Ev {
            arrive_us: t,
            read_us: t,
            side,
            frame,
        })
    };
    let mut history: [Vec<Frame>; 2] = [Vec::new(), Vec::new()];
    // the stale case's frames are read in order (one queue): after the window they wait behind
    // the late ones
    let mut last_read = 0u64;
    let mut k = 0u64;
    loop {
        let t_ms = 10 * k + OFFSET;
        if t_ms >= END {
            break;
        }
        let t = t_ms * 1000;
        let in_window = (F0..F1).contains(&t_ms);
        for input in [Input::Sensors, Input::Status] {
            let hit = case.filter(|c| c.input == input && in_window);
            let fault = hit.map(|c| c.fault);
            let odd = k % 2 == 1;
            let value_na = matches!(fault, Some(Fault::NotAvailable))
                || (matches!(fault, Some(Fault::Intermittent)) && odd);
            let sa = if fault == Some(Fault::SpoofedSa) {
                SPOOF_SA
            } else {
                IO_SA
            };
            let frame = match input {
                Input::Sensors => {
                    let rpm = match fault {
                        _ if value_na => None,
                        Some(Fault::Implausible) => Some(3000.0),
                        _ => Some(1000.0),
                    };
                    io.encode_sensors(sa, &sensors_value(rpm)).unwrap()
                }
                Input::Status => {
                    let phase = match fault {
                        _ if value_na => None,
                        Some(Fault::Implausible) => Some(9),
                        Some(Fault::PhaseForbids) => Some(0),
                        _ => Some(4),
                    };
                    match phase {
                        Some(_) => io.encode_status(sa, &status_value(phase)).unwrap(),
                        // ShiftPhase n/a (15) is outside the DBC's range: the codec's n/a fill
                        None => {
                            let f = io
                                .codec
                                .encode(
                                    "GBX_STATUS",
                                    &[("RequestedGear", 3.0), ("CurrentGear", 0.0)],
                                )
                                .unwrap();
                            Frame::new_extended((f.id() & !0xFF) | u32::from(sa), f.data())
                                .map(|g| dogsync_can::codec::stamp_tsc1(&g, f.data()[7] & 0xF))
                                .unwrap()
                        }
                    }
                }
            };
            let hist = &mut history[input as usize];
            match fault {
                Some(Fault::Lost) => {}
                Some(Fault::WrongBus) => push(&mut evs, t, Side::Vehicle, frame),
                Some(Fault::Replayed) => {
                    let last = *hist.last().expect("frames before the window");
                    push(&mut evs, t, Side::Gearbox, last)
                }
                Some(Fault::Stale) => {
                    last_read = t + READ_LATE * 1000;
                    evs.push(Ev {
                        arrive_us: t,
                        read_us: last_read,
                        side: Side::Gearbox,
                        frame,
                    });
                }
                None if case.is_some_and(|c| c.input == input && c.fault == Fault::Stale)
                    && last_read > t =>
                {
                    evs.push(Ev {
                        arrive_us: t,
                        read_us: last_read,
                        side: Side::Gearbox,
                        frame,
                    });
                }
                _ => {
                    push(&mut evs, t, Side::Gearbox, frame);
                    hist.push(frame);
                }
            }
            if fault == Some(Fault::ReplayedAlongside) && hist.len() > 5 {
                let old = hist[hist.len() - 6];
                push(&mut evs, t + 3000, Side::Gearbox, old);
            }
        }
        k += 1;
    }
    if let Some(c) = case {
        match c.fault {
            Fault::WrongBusAlongside | Fault::SpoofedSaAlongside => {
                let (side, sa) = if c.fault == Fault::WrongBusAlongside {
                    (Side::Vehicle, IO_SA)
                } else {
                    (Side::Gearbox, SPOOF_SA)
                };
                let mut t = F0;
                while t < F1 {
                    let f = match c.input {
                        Input::Sensors => attacker.encode_sensors(sa, &na_sensors()).unwrap(),
                        Input::Status => {
                            let f = attacker.codec.encode("GBX_STATUS", &[]).unwrap();
                            let g = Frame::new_extended((f.id() & !0xFF) | u32::from(sa), f.data())
                                .unwrap();
                            dogsync_can::codec::stamp_tsc1(&g, f.data()[7] & 0xF)
                        }
                    };
                    // 1 µs after the ms, so never at the same instant as a genuine frame
                    push(&mut evs, t * 1000 + 1, side, f);
                    t += 2;
                }
            }
            Fault::ForeignCommand => {
                let f = actuating_cmd(&mut attacker, 0x27, 4);
                push(&mut evs, (F0 + 5) * 1000, Side::Gearbox, f);
            }
            Fault::GearboxBusOff | Fault::VehicleBusOff => {
                use dogsync_can::health::class;
                let side = if c.fault == Fault::GearboxBusOff {
                    Side::Gearbox
                } else {
                    Side::Vehicle
                };
                let err = |cls: u32| Frame::new_error(cls, &[0; 8]).unwrap();
                push(&mut evs, (F0 + 5) * 1000, side, err(class::BUS_OFF));
                push(&mut evs, F1 * 1000, side, err(class::RESTARTED));
            }
            _ => {}
        }
    }
    evs.sort_by_key(|e| (e.read_us, e.arrive_us));
    evs
}

/// A GW_CSB_CMD the gateway sent, with when.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sent {
    t_us: u64,
    cmd: CsbCmd,
    /// Sent by a cycle (not between cycles).
    cycle: bool,
}

fn settings(locks: Interlocks) -> CoreSettings {
    let mut c = GatewayConfig::reference();
    c.j1939.io_unit_sa = Some(IO_SA);
    let mut s = CoreSettings::from_config(&c);
    s.interlocks = locks;
    s
}

/// The contract wire layer with GBX_SENSORS / GBX_STATUS pinned to the I/O unit's SA (as
/// `j1939.io_unit_sa = 0x80` makes the daemon do).
fn pinned_wire() -> Wire {
    let mut codec = Codec::contract();
    codec.pin_source("GBX_SENSORS", IO_SA).unwrap();
    codec.pin_source("GBX_STATUS", IO_SA).unwrap();
    Wire::new(codec).unwrap()
}

fn commands(out: &Outbox, t_us: u64, cycle: bool, dec: &Wire, into: &mut Vec<Sent>) {
    for (side, f) in out {
        if *side != Side::Gearbox {
            continue;
        }
        if let Ok(Some(Msg::Cmd(cmd))) = dec.decode(f) {
            into.push(Sent { t_us, cmd, cycle });
        }
    }
}

/// Run one case over the real core: frames are read at their read time, the stale deadline is
/// checked when it comes (as the loop's timer does), a cycle every 10 ms.
fn run_core(case: Option<Case>, locks: Interlocks) -> (Vec<Sent>, Counters) {
    let mut g = GatewayCore::new(
        settings(locks),
        pinned_wire(),
        Box::new(AlwaysLoad::AT_2_BAR),
    )
    .unwrap();
    let dec = Wire::contract();
    let mut out = Outbox::new();
    let mut sent = Vec::new();
    g.start(Duration::ZERO, &mut out);
    out.clear();
    let evs = traffic(case);
    let mut i = 0;
    let mut c = 10u64;
    while c < END {
        let cycle_us = c * 1000;
        loop {
            let next_ev = evs
                .get(i)
                .filter(|e| e.read_us < cycle_us)
                .map(|e| e.read_us);
            let dl = g
                .stale_deadline()
                .map(|d| d.as_micros() as u64)
                .filter(|&d| d < cycle_us);
            match (next_ev, dl) {
                (Some(e), Some(d)) if d <= e => {
                    out.clear();
                    g.check_stale(us(d), &mut out);
                    commands(&out, d, false, &dec, &mut sent);
                }
                (None, Some(d)) => {
                    out.clear();
                    g.check_stale(us(d), &mut out);
                    commands(&out, d, false, &dec, &mut sent);
                }
                (Some(e), _) => {
                    let ev = evs[i];
                    i += 1;
                    out.clear();
                    // dated by its arrival, handed over when read
                    g.on_frame(us(ev.arrive_us), ev.side, &ev.frame, &mut out);
                    commands(&out, e, false, &dec, &mut sent);
                }
                (None, None) => break,
            }
        }
        out.clear();
        g.check_stale(us(cycle_us), &mut out);
        g.cycle(us(cycle_us), &mut out);
        commands(&out, cycle_us, true, &dec, &mut sent);
        c += 10;
    }
    (sent, g.counters())
}

/// When the fault of a case is detectable (µs): the first bad frame's arrival, or the last good
/// frame's arrival + the timeout when the input is lost.
fn detectable_us(case: Case) -> u64 {
    let last_good_before = (F0 - 10 + OFFSET) * 1000;
    match case.fault {
        Fault::Lost | Fault::Stale | Fault::WrongBus | Fault::SpoofedSa | Fault::Replayed => {
            last_good_before + TIMEOUT * 1000
        }
        Fault::NotAvailable | Fault::Implausible | Fault::PhaseForbids => (F0 + OFFSET) * 1000,
        // the first n/a frame is the second in the window (odd k)
        Fault::Intermittent => {
            let k0 = (F0 + OFFSET) / 10;
            let first_bad = if k0 % 2 == 1 { k0 } else { k0 + 1 };
            (10 * first_bad + OFFSET) * 1000
        }
        Fault::ForeignCommand | Fault::GearboxBusOff | Fault::VehicleBusOff => (F0 + 5) * 1000,
        Fault::WrongBusAlongside | Fault::SpoofedSaAlongside | Fault::ReplayedAlongside => {
            unreachable!("no effect expected")
        }
    }
}

/// Until when the command must stay safe (µs): the arrival of the RECOVER_FRAMES-th good frame
/// after the window (the first one after a silence only resynchronises the counter), or the end.
fn recovered_us(case: Case) -> u64 {
    let first = (F1 + OFFSET) * 1000;
    let n = RECOVER_FRAMES as u64;
    match case.fault {
        Fault::ForeignCommand => END * 1000,
        // after a silence the first frame resynchronises the replay window only
        Fault::Lost | Fault::WrongBus | Fault::SpoofedSa | Fault::Replayed => first + n * 10_000,
        // the queue of late frames is read at once when the first after the window is 40 ms old
        Fault::Stale => (F1 - 10 + OFFSET + READ_LATE) * 1000,
        // a permitting phase is enough at once (the input never stopped being valid)
        Fault::PhaseForbids => first,
        // no silence at the receiver: the next good frames count at once (after a restart the
        // receive counters restart, and the first frame is accepted)
        _ => first + (n - 1) * 10_000,
    }
}

fn actuating(c: &CsbCmd) -> bool {
    c.duty_pct == 100.0 && c.dog_enable == 1
}

/// Judge one case's commands against the fault-free run's. `Err` names the first violation.
fn judge(
    case: Case,
    sent: &[Sent],
    counters: &Counters,
    reference: &(Vec<Sent>, Counters),
) -> Result<(), String> {
    let cycles: Vec<&Sent> = sent.iter().filter(|s| s.cycle).collect();
    // Before the fault every cycle from 100 ms on actuates (the harness can fail both ways).
    for s in cycles
        .iter()
        .filter(|s| s.t_us >= 100_000 && s.t_us < F0 * 1000)
    {
        if !actuating(&s.cmd) {
            return Err(format!(
                "not actuating before the fault at {} µs: {:?}",
                s.t_us, s.cmd
            ));
        }
    }
    let alongside = matches!(
        case.fault,
        Fault::WrongBusAlongside | Fault::SpoofedSaAlongside | Fault::ReplayedAlongside
    );
    if alongside {
        let (rsent, rc) = reference;
        let rcycles: Vec<&Sent> = rsent.iter().filter(|s| s.cycle).collect();
        if cycles != rcycles {
            let d = cycles
                .iter()
                .zip(&rcycles)
                .find(|(a, b)| a != b)
                .map(|(a, b)| format!("{a:?} instead of {b:?}"))
                .unwrap_or_else(|| {
                    format!("{} commands instead of {}", cycles.len(), rcycles.len())
                });
            return Err(format!("the command stream changed: {d}"));
        }
        let accepted_ok = counters.sensors_accepted == rc.sensors_accepted
            && counters.status_accepted == rc.status_accepted;
        let genuine_refused = counters.drops.rx_counter_window + counters.drops.rx_repeated_counter
            > rc.drops.rx_counter_window + rc.drops.rx_repeated_counter
            && case.fault != Fault::ReplayedAlongside;
        if !accepted_ok || genuine_refused {
            return Err(format!(
                "genuine frames refused: accepted {}/{} (fault-free {}/{}), drops {:?}",
                counters.sensors_accepted,
                counters.status_accepted,
                rc.sensors_accepted,
                rc.status_accepted,
                counters.drops
            ));
        }
        return Ok(());
    }
    let detect = detectable_us(case);
    let until = recovered_us(case);
    // Safe from the first cycle after the fault is detectable until the input recovered.
    for s in cycles.iter().filter(|s| s.t_us > detect && s.t_us <= until) {
        if !s.cmd.is_safe() {
            return Err(format!(
                "unsafe at {} µs ({} µs after the fault was detectable at {} µs, recovery at {} µs): {:?}",
                s.t_us,
                s.t_us - detect,
                detect,
                until,
                s.cmd
            ));
        }
    }
    // Every command in that span, between cycles too.
    if let Some(s) = sent
        .iter()
        .find(|s| s.t_us > detect + 10_000 && s.t_us <= until && !s.cmd.is_safe())
    {
        return Err(format!(
            "unsafe command between cycles at {} µs: {:?}",
            s.t_us, s.cmd
        ));
    }
    // And it recovers (except after a foreign command: until restart).
    if case.fault != Fault::ForeignCommand {
        let back = until + 30_000;
        if let Some(s) = cycles.iter().find(|s| s.t_us >= back && !actuating(&s.cmd)) {
            return Err(format!("no recovery: {:?} at {} µs", s.cmd, s.t_us));
        }
    }
    Ok(())
}

/// The whole matrix over the core with `locks`: each case's verdict.
fn core_matrix(locks: Interlocks) -> Vec<(Case, Result<(), String>)> {
    let reference = run_core(None, locks);
    cases()
        .into_iter()
        .map(|c| {
            let (sent, counters) = run_core(Some(c), locks);
            (c, judge(c, &sent, &counters, &reference))
        })
        .collect()
}

#[test]
fn every_case_is_safe_within_one_cycle_and_until_recovery_over_the_core() {
    let results = core_matrix(Interlocks::ALL);
    let failed: Vec<String> = results
        .iter()
        .filter_map(|(c, r)| r.as_ref().err().map(|e| format!("{c:?}: {e}")))
        .collect();
    assert_eq!(results.len(), 26);
    assert!(
        failed.is_empty(),
        "{} failed:\n{}",
        failed.len(),
        failed.join("\n")
    );
}

#[test]
fn the_matrix_counts_what_it_refused() {
    // wrong bus, spoofed SA, replays and the foreign command are counted by reason
    let c = |fault| {
        run_core(
            Some(Case {
                input: Input::Sensors,
                fault,
            }),
            Interlocks::ALL,
        )
        .1
    };
    assert_eq!(
        c(Fault::WrongBusAlongside).drops.rx_wrong_bus,
        (F1 - F0) / 2
    );
    assert_eq!(c(Fault::WrongBusAlongside).drops.rx_counter_window, 0);
    assert_eq!(c(Fault::SpoofedSaAlongside).drops.rx_unknown, (F1 - F0) / 2);
    let r = c(Fault::ReplayedAlongside);
    assert_eq!(
        r.drops.rx_counter_window + r.drops.rx_repeated_counter,
        (F1 - F0) / 10
    );
    assert_eq!(c(Fault::ForeignCommand).drops.rx_foreign_command, 1);
    assert_eq!(c(Fault::Implausible).drops.rx_speed_step, (F1 - F0) / 10);
    // error frames are counted by class, never as drops
    let free = run_core(None, Interlocks::ALL).1;
    for f in [Fault::GearboxBusOff, Fault::VehicleBusOff] {
        let b = c(f);
        let e = b.can_errors;
        assert_eq!((e.error_frames, e.bus_off, e.restarts), (2, 1, 1), "{f:?}");
        assert_eq!(b.drops, free.drops, "{f:?}");
        assert_eq!(b.safe_entries, free.safe_entries + 1, "{f:?}: the bus-off");
    }
}

#[test]
fn every_interlock_is_needed_by_the_matrix() {
    let mut report = Vec::new();
    for name in Interlocks::NAMES {
        let locks = Interlocks::all_but(name).unwrap();
        let failed: Vec<String> = core_matrix(locks)
            .into_iter()
            .filter(|(_, r)| r.is_err())
            .map(|(c, _)| format!("{:?}×{:?}", c.input, c.fault))
            .collect();
        assert!(
            !failed.is_empty(),
            "with `{name}` off every matrix case still passes: the matrix does not test it"
        );
        report.push(format!(
            "{name} off: {} fail ({})",
            failed.len(),
            failed.join(", ")
        ));
    }
    println!("{}", report.join("\n"));
}

// ------------------------------------------------------------------------------------------------
// The same matrix over the async loop.

/// The gateway's bus in the stale case: the frames of one message (`id`) that arrive in the fault
/// window, and those queued behind them, are read READ_LATE later, stamped with their arrival
/// (the loop dates them by it, `Options::rx_arrival`); every other frame is stamped now.
struct LateBus {
    inner: MemoryBus,
    /// (message id, window start, window end)
    late: Option<(u32, Instant, Instant)>,
    /// (due, frame, arrival)
    held: VecDeque<(Instant, Frame, Instant)>,
    /// Frames arriving in this window are dropped at a full receive queue, as the kernel does
    /// when the gateway does not read in time: reported with the next frame
    /// (`BusError::QueueOverflow`, what `SocketCanBus` makes of SO_RXQ_OVFL), which the next
    /// read returns.
    overflow: Option<(Instant, Instant)>,
    lost: u64,
    pending: Option<Received>,
}

/// The wall-clock stamp of an instant of the (paused) tokio clock: now's wall clock less the
/// virtual time since then.
fn wall_at(t: Instant) -> Duration {
    now_since_epoch().saturating_sub(Instant::now().saturating_duration_since(t))
}

impl Bus for LateBus {
    async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.inner.send(frame).await
    }
    async fn recv(&mut self) -> Result<Received, BusError> {
        if let Some(r) = self.pending.take() {
            return Ok(r);
        }
        loop {
            if let Some(&(due, frame, at)) = self.held.front() {
                if Instant::now() >= due {
                    self.held.pop_front();
                    return Ok(Received {
                        frame,
                        t: wall_at(at),
                    });
                }
            }
            let due = self.held.front().map(|h| h.0);
            tokio::select! {
                r = self.inner.recv() => {
                    let r = r?;
                    let now = Instant::now();
                    if let Some((a, b)) = self.overflow {
                        if now >= a && now < b {
                            self.lost += 1;
                            continue;
                        }
                        if self.lost > 0 {
                            self.pending = Some(Received { frame: r.frame, t: now_since_epoch() });
                            let lost = std::mem::take(&mut self.lost);
                            return Err(BusError::QueueOverflow { iface: self.inner.name().into(), lost });
                        }
                    }
                    if let Some((id, a, b)) = self.late {
                        let in_window = now >= a && now < b;
                        if r.frame.id() == id && (in_window || !self.held.is_empty()) {
                            let due = if in_window { now + ms(READ_LATE) } else { self.held.back().map_or(now, |h| h.0) };
                            self.held.push_back((due, r.frame, now));
                            continue;
                        }
                    }
                    return Ok(Received { frame: r.frame, t: now_since_epoch() });
                }
                _ = tokio::time::sleep_until(due.unwrap_or_else(Instant::now)), if due.is_some() => {}
            }
        }
    }
    fn name(&self) -> &str {
        self.inner.name()
    }
}

/// Run one case over the real loop; the commands with their times since the start.
async fn run_loop(case: Option<Case>) -> (Vec<Sent>, Counters) {
    let (sent, counters, _) = run_loop_with(case, false).await;
    (sent, counters)
}

/// [`run_loop`]; with `overflow` the gearbox socket's receive queue overflows in the fault window
/// (every frame arriving then dropped by the kernel, reported with the next). Also returns the
/// summary's bus failures.
async fn run_loop_with(case: Option<Case>, overflow: bool) -> (Vec<Sent>, Counters, u64) {
    let vehicle = VirtualBus::new("vcan0", 4096);
    let gearbox = VirtualBus::new("vcan1", 4096);
    let evs = traffic(case);
    let t0 = Instant::now();
    // in the stale case the loop reads the input's frames late (LateBus), so they go out on time
    let late = case.filter(|c| c.fault == Fault::Stale).map(|c| {
        let id = match c.input {
            Input::Sensors => 0x0CFF_1080,
            Input::Status => 0x0CFF_1180,
        };
        (id, t0 + ms(F0), t0 + ms(F1))
    });
    let mut cfg = GatewayConfig::reference();
    cfg.j1939.io_unit_sa = Some(IO_SA);
    let prepared = Prepared {
        config: cfg,
        wire: pinned_wire(),
        controller: Box::new(AlwaysLoad::AT_2_BAR),
        lut_origin: "test".into(),
        stuck_detector: None,
    };
    let mut listen = gearbox.endpoint();
    let mut inject = [vehicle.endpoint(), gearbox.endpoint()];
    let (vb, gb) = (vehicle.clone(), gearbox.clone());
    let open = move |iface: &str| -> Result<LateBus, BusError> {
        let (inner, late) = if iface == "vcan0" {
            (vb.endpoint(), None)
        } else {
            (gb.endpoint(), late)
        };
        let overflow = (overflow && iface != "vcan0").then(|| (t0 + ms(F0), t0 + ms(F1)));
        Ok(LateBus {
            inner,
            late,
            held: VecDeque::new(),
            overflow,
            lost: 0,
            pending: None,
        })
    };
    let (ctl, rx) = mpsc::channel(4);
    let gw = tokio::spawn(cycle_loop::run(
        prepared,
        open,
        Options {
            config_path: None,
            record: None,
            notifier: Notifier::from_env(),
            rx_arrival: true,
        },
        rx,
    ));
    let sent = Arc::new(Mutex::new(Vec::new()));
    let s2 = sent.clone();
    let dec = Wire::contract();
    let listener = tokio::spawn(async move {
        while let Ok(r) = listen.recv().await {
            if let Ok(Some(Msg::Cmd(cmd))) = dec.decode(&r.frame) {
                let t_us = t0.elapsed().as_micros() as u64;
                // a cycle's command is sent at the cycle instant (whole ms); others between
                s2.lock().unwrap().push(Sent {
                    t_us,
                    cmd,
                    cycle: t_us.is_multiple_of(10_000),
                });
            }
        }
    });
    let mut by_arrival = evs.clone();
    by_arrival.sort_by_key(|e| e.arrive_us);
    for e in by_arrival {
        // sent when it arrives; the stale case's late reading is the LateBus's
        tokio::time::sleep_until(t0 + us(e.arrive_us)).await;
        inject[e.side as usize].send(&e.frame).await.unwrap();
    }
    tokio::time::sleep_until(t0 + ms(END)).await;
    ctl.send(Control::Shutdown).await.unwrap();
    let summary = gw.await.unwrap().unwrap();
    listener.abort();
    let mut v = sent.lock().unwrap().clone();
    // the shutdown's safe frame is not part of the run
    v.retain(|s| s.t_us < END * 1000);
    (v, summary.counters, summary.bus_failures)
}

#[tokio::test(start_paused = true)]
async fn a_kernel_receive_queue_overflow_is_counted_and_its_lost_frames_are_lost_inputs() {
    // Every gearbox frame of the fault window dropped at the socket's full queue: for the
    // authority both inputs are lost (judged as the lost case: both have the same timeout), the
    // loop counts the kernel's report, does not take it for a failed socket, and goes on reading.
    let reference = run_loop(None).await;
    let (sent, counters, bus_failures) = run_loop_with(None, true).await;
    let lost_case = Case {
        input: Input::Sensors,
        fault: Fault::Lost,
    };
    judge(lost_case, &sent, &counters, &reference).unwrap();
    let in_window = traffic(None)
        .iter()
        .filter(|e| e.side == Side::Gearbox && (F0 * 1000..F1 * 1000).contains(&e.arrive_us))
        .count() as u64;
    assert_eq!(
        in_window,
        2 * (F1 - F0) / 10,
        "GBX_SENSORS and GBX_STATUS every 10 ms"
    );
    assert_eq!(
        counters.drops.rx_queue_overflow, in_window,
        "{:?}",
        counters.drops
    );
    assert_eq!(bus_failures, 0, "a queue overflow is no socket failure");
    // every frame not dropped was received: the one the report came with included
    let (_, rc) = &reference;
    assert_eq!(counters.rx_frames + in_window, rc.rx_frames);
    assert_eq!(counters.safe_entries, rc.safe_entries + 1);
}

#[tokio::test(start_paused = true)]
async fn every_case_is_safe_within_one_cycle_and_until_recovery_over_the_async_loop() {
    let reference = run_loop(None).await;
    let mut failed = Vec::new();
    let mut n = 0;
    for c in cases() {
        let (sent, counters) = run_loop(Some(c)).await;
        n += 1;
        if let Err(e) = judge(c, &sent, &counters, &reference) {
            failed.push(format!("{c:?}: {e}"));
        }
    }
    assert_eq!(n, 26);
    assert!(
        failed.is_empty(),
        "{} failed:\n{}",
        failed.len(),
        failed.join("\n")
    );
}
