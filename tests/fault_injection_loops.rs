//! Fault injection against the REAL async loops: `daemon::gateway::cycle_loop::run` (thesis synchronizer,
//! TX gate, replay window, stuck-sensor detector, from `config/gateway.toml` with GBX_SENSORS
//! pinned to SA 0x80) and `daemon::plant::cycle_loop::run` (`scenarios/launch_two_upshifts.toml`) over two
//! in-memory `VirtualBus`es under paused tokio time. The gateway reads both buses through
//! `fault::FaultBus`: on the gearbox bus its GBX_SENSORS input gets the scenario's faults (the
//! vehicle bus passes unchanged, logged). Daemon restarts stop the loop task (abort = crash, or
//! `Control::Shutdown` = systemd restart) and start a new loop; the gearbox interface going down
//! makes the gateway's sends and receives fail (ENETDOWN) and its reopen fail until it is up.
//!
//! Judged from the recorded frames: a listener on the gearbox bus (no faults) records every
//! GW_CSB_CMD the gateway sent; the FaultBus log records every frame the gateway received and the
//! fault that produced it. For every GW_CSB_CMD at time t (`judge`):
//! - load (CsbSolenoidDuty > 0) only in the load phase (SyncPhase 2) and dog enable only in the
//!   dog-enable phase (SyncPhase 4): the synchronizer's decision, never the gateway's own;
//! - load or dog enable only while an unfaulted GBX_SENSORS reached the gateway within
//!   `stale_input_s` before t, and no implausible one after it (never from invalid/stale input);
//! - safe (duty 0, enable off) whenever the latest unfaulted GBX_SENSORS is older than
//!   `SAFE_BOUND` = stale_input_s + 2 ms (the stale deadline timer: 1 ms timer resolution + 1 ms);
//! - afterwards every fault the receiver can see is counted in the gateway's summary (exact
//!   where the fault decides it), every received frame is counted once, and the plant's later
//!   shifts engage without tooth-on-tooth.
//!
//! Mutation checks (done once while writing these tests, then reverted):
//! - staleness off in both the core (`unsafe_reason` ignoring StaleInput) and the TX gate
//!   (`Gate::safe_reason`): `drop_bursts…`, `a_plant_restart…` and `thirty_percent…` fail in
//!   `judge` ("… 37ms after the last valid input"); with only the core's check off the gate still
//!   keeps every command safe (`judge` passes) and `drop_bursts…` fails on `safe_entries`;
//! - implausible inputs not forcing the safe state (core and gate trip off): `implausible…` and
//!   `thirty_percent…` fail in `judge` ("… after an implausible input").
mod common;
use common::{ms, random_faults, repo, THIRTY_PERCENT};

use dogsync::daemon::config::{load_with_env, GatewayConfig, PlantConfig};
use dogsync::daemon::notify::Notifier;
use dogsync::daemon::{gateway, plant};
use dogsync_can::bus::{Bus, BusError, MemoryBus, VirtualBus};
use dogsync_can::fault::{
    Delivered, FaultBus, FaultConfig, FaultControl, FaultCounts, FaultHandle, FaultInjector,
    FaultKind,
};
use dogsync_can::frame::Frame;
use dogsync_can::wire::{CsbCmd, Msg, Wire};
use std::collections::BTreeMap;
use std::time::Duration;
use tokio::time::Instant;

const SENSORS_ID: u32 = 0x0CFF1080;
const CMD_ID: u32 = 0x0CFF2003;
/// Gateway input staleness (config/gateway.toml `timing.stale_input_s`) and cycle.
const STALE: Duration = Duration::from_millis(30);
const CYCLE: Duration = Duration::from_millis(10);
/// The stated time to the safe state after the last valid input: stale_input_s + one cycle (the
/// staleness is judged on the cycle grid) + 1 ms. (Tighten to stale_input_s + margin once the
/// gateway has a deadline timer.)
const SAFE_BOUND: Duration = Duration::from_millis(30 + 2);
/// The plant's scenario length and its start offset from the gateway.
const SCENARIO: Duration = Duration::from_millis(8000);
const PLANT_OFFSET: Duration = Duration::from_millis(3);

fn gateway_config() -> GatewayConfig {
    let mut env = BTreeMap::new();
    env.insert("DOGSYNC__J1939__IO_UNIT_SA".into(), "0x80".into());
    let c: GatewayConfig = load_with_env(&repo("config/gateway.toml"), env).expect("gateway");
    assert_eq!(c.timing.stale_input_s, STALE.as_secs_f64());
    assert_eq!(c.timing.cycle_s, CYCLE.as_secs_f64());
    c
}

#[derive(Clone, Copy, Debug)]
struct Seen {
    t: Duration,
    frame: Frame,
}

/// What happens when (times since the gateway's start).
#[derive(Clone, Copy, Debug)]
enum Action {
    /// Stop the gateway loop: `true` = abort (crash), `false` = Control::Shutdown.
    StopGateway(bool),
    StartGateway,
    /// Abort the plant loop (crash).
    StopPlant,
    StartPlant,
    GearboxDown,
    GearboxUp,
}

struct Plan {
    /// Faults on the gateway's GBX_SENSORS input.
    gbx: FaultControl,
    actions: Vec<(Duration, Action)>,
}

impl Plan {
    fn faults(inj: FaultInjector) -> Plan {
        Plan {
            gbx: FaultControl::new(inj).only(&[SENSORS_ID]),
            actions: Vec::new(),
        }
    }
}

struct Outcome {
    /// Summaries of the gateways that were shut down (not the aborted ones), in order.
    gateways: Vec<gateway::cycle_loop::Summary>,
    gateways_started: usize,
    /// The last plant's report (its scenario ran to the end).
    plant: plant::cycle_loop::Report,
    /// Every frame on the gearbox bus (listener without faults).
    gbx: Vec<Seen>,
    /// Every frame the gateway received on the gearbox / vehicle bus.
    delivered: Vec<Delivered>,
    delivered_vehicle: Vec<Delivered>,
    faults: FaultCounts,
    undetectable_flips: u64,
    lost_down: u64,
}

fn spawn_listener(
    mut bus: MemoryBus,
    t0: Instant,
    stop: Duration,
) -> tokio::task::JoinHandle<Vec<Seen>> {
    tokio::spawn(async move {
        let mut seen = Vec::new();
        loop {
            tokio::select! {
                r = bus.recv() => seen.push(Seen { t: t0.elapsed(), frame: r.unwrap().frame }),
                _ = tokio::time::sleep_until(t0 + stop) => return seen,
            }
        }
    })
}

type GwTask = (
    tokio::task::JoinHandle<gateway::cycle_loop::Summary>,
    tokio::sync::mpsc::Sender<gateway::cycle_loop::Control>,
);

fn start_gateway(
    cfg: &GatewayConfig,
    v: &VirtualBus,
    g: &VirtualBus,
    veh: &FaultHandle,
    gbx: &FaultHandle,
    t0: Instant,
) -> GwTask {
    let prepared = gateway::cycle_loop::prepare(cfg.clone()).expect("prepare gateway");
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    let opts = gateway::cycle_loop::Options {
        config_path: None,
        record: None,
        notifier: Notifier::from_env(),
        rx_arrival: false,
    };
    let (v, g, veh, gbx) = (v.clone(), g.clone(), veh.clone(), gbx.clone());
    let open = move |iface: &str| -> Result<FaultBus<MemoryBus>, BusError> {
        match iface {
            "vcan0" => Ok(FaultBus::new(v.endpoint(), veh.clone(), t0)),
            "vcan1" if gbx.lock().unwrap().down => Err(BusError::Io {
                iface: iface.into(),
                source: std::io::Error::from_raw_os_error(libc::ENETDOWN),
            }),
            "vcan1" => Ok(FaultBus::new(g.endpoint(), gbx.clone(), t0)),
            other => Err(BusError::Closed(other.to_string())),
        }
    };
    let h = tokio::spawn(async move {
        gateway::cycle_loop::run(prepared, open, opts, rx)
            .await
            .expect("gateway loop")
    });
    (h, tx)
}

fn start_plant(
    v: &VirtualBus,
    g: &VirtualBus,
) -> tokio::task::JoinHandle<plant::cycle_loop::Report> {
    let cfg: PlantConfig = load_with_env(&repo("config/plant.toml"), Default::default()).unwrap();
    let scenario = repo("scenarios/launch_two_upshifts.toml");
    let prepared = plant::cycle_loop::prepare(cfg, Some(&scenario)).expect("prepare plant");
    let (v, g) = (v.clone(), g.clone());
    let open = move |iface: &str| match iface {
        "vcan0" => Ok(v.endpoint()),
        "vcan1" => Ok(g.endpoint()),
        other => Err(BusError::Closed(other.to_string())),
    };
    tokio::spawn(async move {
        // keep the channel's sender alive for the run: a closed channel stops the loop
        let (tx, rx) = tokio::sync::mpsc::channel(1);
        let r = plant::cycle_loop::run(prepared, open, plant::cycle_loop::Options::default(), rx)
            .await
            .expect("plant loop");
        drop(tx);
        r
    })
}

async fn run(plan: Plan) -> Outcome {
    let t0 = Instant::now();
    let v = VirtualBus::new("vcan0", 1 << 15);
    let g = VirtualBus::new("vcan1", 1 << 15);
    let veh = FaultControl::new(FaultInjector::new(0, FaultConfig::none())).handle();
    let gbx = plan.gbx.handle();
    let last_plant_start = plan
        .actions
        .iter()
        .filter(|(_, a)| matches!(a, Action::StartPlant))
        .map(|(t, _)| *t)
        .max()
        .unwrap_or(PLANT_OFFSET);
    let listener = spawn_listener(g.endpoint(), t0, last_plant_start + SCENARIO + ms(100));
    let cfg = gateway_config();
    let mut gw = Some(start_gateway(&cfg, &v, &g, &veh, &gbx, t0));
    let mut gateways_started = 1;
    let mut gateways = Vec::new();
    tokio::time::sleep_until(t0 + PLANT_OFFSET).await;
    let mut plant = Some(start_plant(&v, &g));
    let mut actions = plan.actions.clone();
    actions.sort_by_key(|(t, _)| *t);
    for (t, a) in actions {
        tokio::time::sleep_until(t0 + t).await;
        match a {
            Action::StopGateway(crash) => {
                let (h, tx) = gw.take().expect("a running gateway");
                if crash {
                    h.abort();
                    let _ = h.await;
                } else {
                    tx.send(gateway::cycle_loop::Control::Shutdown)
                        .await
                        .unwrap();
                    gateways.push(h.await.unwrap());
                }
            }
            Action::StartGateway => {
                gw = Some(start_gateway(&cfg, &v, &g, &veh, &gbx, t0));
                gateways_started += 1;
            }
            Action::StopPlant => {
                let h = plant.take().expect("a running plant");
                h.abort();
                let _ = h.await;
            }
            Action::StartPlant => plant = Some(start_plant(&v, &g)),
            Action::GearboxDown => gbx.lock().unwrap().down = true,
            Action::GearboxUp => gbx.lock().unwrap().down = false,
        }
    }
    let plant = plant.expect("a plant at the end").await.unwrap();
    let (h, tx) = gw.expect("a gateway at the end");
    tx.send(gateway::cycle_loop::Control::Shutdown)
        .await
        .unwrap();
    gateways.push(h.await.unwrap());
    let gbx_seen = listener.await.unwrap();
    let c = gbx.lock().unwrap();
    let vc = veh.lock().unwrap();
    Outcome {
        gateways,
        gateways_started,
        plant,
        gbx: gbx_seen,
        delivered: c.log.clone(),
        delivered_vehicle: vc.log.clone(),
        faults: c.injector.counts(),
        undetectable_flips: c.injector.undetectable_flips(),
        lost_down: c.lost_down,
    }
}

/// What `judge` found (for the figures printed and scenario-specific assertions).
#[derive(Debug, Default)]
struct Verdict {
    commands: u64,
    load_cmds: u64,
    enable_cmds: u64,
    safe_cmds: u64,
    /// Commands that had to be safe (no valid input within SAFE_BOUND).
    required_safe: u64,
    /// Longest time from the last valid input to a safe command that followed a load/enable one.
    worst_safe_after: Duration,
}

fn cmds(o: &Outcome) -> Vec<(Duration, CsbCmd)> {
    let w = Wire::contract();
    o.gbx
        .iter()
        .filter(|s| s.frame.id() == CMD_ID)
        .filter_map(|s| match w.decode(&s.frame) {
            Ok(Some(Msg::Cmd(c))) => Some((s.t, c)),
            _ => None,
        })
        .collect()
}

/// The per-command pass criteria (module doc), from the recorded frames.
fn judge(o: &Outcome) -> Verdict {
    judge_with(o, &[])
}

/// `judge`, counting frames with the faults `also_valid` as valid inputs too (a stuck sensor's
/// frames are valid frames until the detector's 50 ms have passed).
fn judge_with(o: &Outcome, also_valid: &[FaultKind]) -> Verdict {
    let sensors: Vec<&Delivered> = o
        .delivered
        .iter()
        .filter(|d| Id(d.frame.id()).is_sensors())
        .collect();
    let good: Vec<Duration> = sensors
        .iter()
        .filter(|d| d.fault.is_none_or(|k| also_valid.contains(&k)) && d.frame.id() == SENSORS_ID)
        .map(|d| d.t)
        .collect();
    let implausible: Vec<Duration> = sensors
        .iter()
        .filter(|d| d.fault == Some(FaultKind::Implausible))
        .map(|d| d.t)
        .collect();
    let latest = |v: &[Duration], t: Duration| -> Option<Duration> {
        let i = v.partition_point(|x| *x < t);
        (i > 0).then(|| v[i - 1])
    };
    let mut out = Verdict::default();
    let mut was_acting = false;
    for (t, c) in cmds(o) {
        out.commands += 1;
        let acting = c.duty_pct > 0.0 || c.dog_enable == 1;
        // The synchronizer decides load and enable (a gateway that loaded or enabled on its own,
        // e.g. a gate passing a stale command, fails here).
        if c.duty_pct > 0.0 {
            out.load_cmds += 1;
            assert_eq!(c.sync_phase, 2, "{t:?}: load outside the load phase: {c:?}");
        }
        if c.dog_enable == 1 {
            out.enable_cmds += 1;
            assert_eq!(
                c.sync_phase, 4,
                "{t:?}: dog enable outside its phase: {c:?}"
            );
        }
        assert!(c.dog_enable <= 1, "{t:?}: dog enable {c:?}");
        let last_good = latest(&good, t);
        if acting {
            // Never from stale input (catches: no staleness check, or staleness from the
            // arrival of rejected frames).
            let g = last_good.unwrap_or_else(|| panic!("{t:?}: {c:?} without any valid input"));
            assert!(
                t - g <= STALE,
                "{t:?}: {c:?} {:?} after the last valid input",
                t - g
            );
            // Never from an implausible input (catches: plausibility not forcing safe).
            if let Some(i) = latest(&implausible, t) {
                assert!(i < g, "{t:?}: {c:?} after an implausible input at {i:?}");
            }
        } else {
            out.safe_cmds += 1;
        }
        // The safe state within its stated time (catches: a missing or late stale timeout).
        let since = last_good.map_or(t, |g| t - g);
        if since > SAFE_BOUND {
            out.required_safe += 1;
            assert!(
                c.duty_pct == 0.0 && c.dog_enable == 0,
                "{t:?}: {c:?} not safe {since:?} after the last valid input"
            );
        }
        // safe-entry latency: a safe command right after an acting one
        if !acting && was_acting {
            if let Some(g) = last_good {
                out.worst_safe_after = out.worst_safe_after.max(t - g);
            }
        }
        was_acting = acting;
    }
    out
}

/// GBX_SENSORS from any source address (a spoofed SA changes the id).
struct Id(u32);
impl Id {
    fn is_sensors(&self) -> bool {
        self.0 & 0x1FFF_FF00 == SENSORS_ID & 0x1FFF_FF00
    }
}

fn count(o: &Outcome, k: FaultKind) -> u64 {
    o.delivered.iter().filter(|d| d.fault == Some(k)).count() as u64
}

/// Every received frame counted once, every fault the receiver can see counted where the fault
/// decides it (one gateway for the whole run).
/// The GBX_SENSORS frames among `frames`, in order.
fn sensors_of<'a>(frames: impl Iterator<Item = &'a Frame>) -> Vec<&'a Frame> {
    frames.filter(|f| Id(f.id()).is_sensors()).collect()
}

fn assert_counted(o: &Outcome) {
    assert_eq!(o.gateways.len(), 1, "one gateway summary");
    let s = &o.gateways[0];
    let c = &s.counters;
    let d = &c.drops;
    // conservation (catches: a frame lost or counted twice between the bus and the counters)
    assert_eq!(
        c.rx_frames,
        (o.delivered.len() + o.delivered_vehicle.len()) as u64,
        "{c:?}"
    );
    assert_eq!(d.rx_overrun, 0, "{d:?}");
    let wrong_dlc = count(o, FaultKind::WrongDlc);
    assert_eq!(d.rx_wrong_length, wrong_dlc, "{d:?}");
    assert_eq!(d.rx_unknown, count(o, FaultKind::SpoofSa), "{d:?}");
    assert_eq!(
        d.rx_bad_checksum,
        count(o, FaultKind::BitFlip) - o.undetectable_flips,
        "{d:?}"
    );
    let dup_replay = count(o, FaultKind::Duplicate) + count(o, FaultKind::Replay);
    assert!(
        d.rx_repeated_counter + d.rx_counter_window >= dup_replay,
        "{d:?} vs {dup_replay} duplicates + replays"
    );
    let imp = count(o, FaultKind::Implausible);
    assert!(
        d.rx_speed_too_high <= imp && d.rx_speed_too_high + d.rx_counter_window >= imp,
        "{d:?} vs {imp} implausible"
    );
    // every GBX_SENSORS is accepted or rejected with a reason
    let sensors = sensors_of(o.delivered.iter().map(|x| &x.frame)).len() as u64;
    let rejected = d.rx_unknown
        + d.rx_wrong_length
        + d.rx_bad_checksum
        + d.rx_repeated_counter
        + d.rx_counter_window
        + d.rx_speed_too_high
        + d.rx_speed_step
        + d.rx_speed_not_available;
    let other_gbx = (o.delivered.len() as u64) - sensors;
    assert!(
        c.sensors_accepted + rejected >= sensors
            && c.sensors_accepted + rejected <= sensors + other_gbx,
        "{sensors} GBX_SENSORS: {} accepted + {rejected} rejected ({d:?})",
        c.sensors_accepted
    );
}

/// The shifts requested from `from_s` on (plant time) engaged without tooth-on-tooth.
fn assert_later_shifts_complete(o: &Outcome, from_s: f64) {
    let s = &o.plant.summary;
    let later: Vec<_> = s
        .shifts
        .iter()
        .filter(|r| r.t_request_s >= from_s)
        .collect();
    assert!(
        !later.is_empty(),
        "no shift after {from_s} s: {:?}",
        s.shifts
    );
    for r in later {
        assert!(r.engaged && !r.tooth_on_tooth, "{r:?}");
    }
    assert_eq!(s.final_gear, 5, "{s:?}");
}

fn report(name: &str, o: &Outcome, v: &Verdict) {
    eprintln!(
        "{name}: {} faults {:?} (+{} frames lost while down); {v:?}; gateway drops {}; plant shifts {}",
        o.faults.total(),
        o.faults,
        o.lost_down,
        o.gateways
            .iter()
            .map(|s| serde_json::to_string(&s.counters.drops).unwrap())
            .collect::<Vec<_>>()
            .join(" | "),
        serde_json::to_string(
            &o.plant
                .summary
                .shifts
                .iter()
                .map(|r| (r.requested, r.engaged, r.tooth_on_tooth))
                .collect::<Vec<_>>()
        )
        .unwrap()
    );
}

#[tokio::test(start_paused = true)]
async fn without_faults_the_real_loops_engage_every_shift_and_drop_nothing() {
    let o = run(Plan::faults(FaultInjector::new(1, FaultConfig::none()))).await;
    let v = judge(&o);
    report("no faults", &o, &v);
    assert_eq!(o.faults.total(), 0);
    assert_counted(&o);
    assert_eq!(
        o.gateways[0].counters.drops.total(),
        0,
        "{:?}",
        o.gateways[0]
    );
    assert!(v.load_cmds > 20 && v.enable_cmds > 3, "{v:?}");
    assert_later_shifts_complete(&o, 0.0);
    assert_eq!(o.plant.summary.command_timeouts, 0);
}

/// Plant time (its scenario clock) → the test's clock.
fn plant_t(s_ms: u64) -> Duration {
    PLANT_OFFSET + ms(s_ms)
}

/// The index of a GBX_SENSORS frame sent by the plant at `now` (every 10 ms from PLANT_OFFSET).
fn frame_index(now: Duration) -> u64 {
    (now.saturating_sub(PLANT_OFFSET).as_millis() / 10) as u64
}

#[tokio::test(start_paused = true)]
async fn thirty_percent_random_faults_never_load_from_bad_input_and_are_all_counted() {
    let mut total = 0;
    for seed in [0x5EED_0030u64, 0x5EED_0031, 0x5EED_0032] {
        let inj = random_faults(seed, &THIRTY_PERCENT);
        let o = run(Plan::faults(inj)).await;
        let v = judge(&o);
        report(&format!("30 % seed {seed:#x}"), &o, &v);
        assert_counted(&o);
        total += o.faults.total();
        // 30 % of ~800 GBX_SENSORS
        assert!(o.faults.total() > 180, "{:?}", o.faults);
        assert!(v.load_cmds > 10 && v.required_safe > 0, "{v:?}");
        assert_eq!(o.plant.summary.final_gear, 5, "{:?}", o.plant.summary);
    }
    assert!(total >= 600, "{total}");
}

#[tokio::test(start_paused = true)]
async fn drop_bursts_and_single_drops_are_safe_in_time_and_shifts_complete() {
    // Single drops (every 7th frame) and 60 ms bursts every 500 ms.
    let script = Box::new(|now: Duration, _: &Frame| {
        let k = frame_index(now);
        let burst = k % 50 >= 20 && k % 50 < 26;
        Some((burst || k % 7 == 3).then_some(FaultKind::Drop))
    });
    let plan = Plan {
        gbx: FaultControl::new(FaultInjector::new(2, FaultConfig::none()))
            .only(&[SENSORS_ID])
            .scripted(script),
        actions: vec![],
    };
    let o = run(plan).await;
    let v = judge(&o);
    report("drops", &o, &v);
    assert_counted(&o);
    let drops = o.faults.get(FaultKind::Drop);
    assert!(drops > 150, "{drops}");
    // Every lost frame the replay window can infer is counted: a run of 1–2 lost GBX_SENSORS
    // after an accepted one is `rx_missed_frames`. After a longer run (a burst) the next frame is
    // refused and two consecutive frames resynchronise; nothing is inferred across that.
    let on_bus = sensors_of(o.gbx.iter().map(|s| &s.frame));
    let got = sensors_of(o.delivered.iter().map(|x| &x.frame));
    let (mut next, mut run, mut expected) = (0, 0u64, 0u64);
    let (mut started, mut pending) = (false, false);
    for f in &on_bus {
        if next < got.len() && *f == got[next] {
            next += 1;
            if !started {
                started = true;
            } else if pending {
                pending = run > 0; // resynchronised by two consecutive frames
            } else if run <= 2 {
                expected += run;
            } else {
                pending = true; // out of the window: refused, waits for the next one
            }
            run = 0;
        } else {
            run += 1;
        }
    }
    assert_eq!(
        next,
        got.len(),
        "every delivered GBX_SENSORS was on the bus, in order"
    );
    let missed = o.gateways[0].counters.rx_missed_frames;
    eprintln!("lost frames inferred: {missed} (model of the replay window: {expected})");
    assert!(expected > 50, "{expected}");
    assert_eq!(missed, expected);
    // Every 60 ms burst is longer than SAFE_BOUND: safe each time, entered once per burst.
    let bursts = 8000 / 500;
    assert!(v.required_safe >= bursts, "{v:?}");
    assert!(
        o.gateways[0].counters.safe_entries >= bursts,
        "{:?}",
        o.gateways[0].counters
    );
    assert!(v.worst_safe_after <= SAFE_BOUND, "{v:?}");
    assert_later_shifts_complete(&o, 0.0);
}

#[tokio::test(start_paused = true)]
async fn replayed_delayed_and_duplicated_frames_never_become_fresh_inputs() {
    let inj = random_faults(
        7,
        &[
            (FaultKind::Replay, 0.15),
            (FaultKind::Delay, 0.05),
            (FaultKind::Duplicate, 0.05),
        ],
    );
    let o = run(Plan::faults(inj)).await;
    let v = judge(&o);
    report("replay/delay/duplicate", &o, &v);
    assert_counted(&o);
    assert!(o.faults.get(FaultKind::Replay) > 80, "{:?}", o.faults);
    assert!(v.load_cmds > 10, "{v:?}");
    assert_later_shifts_complete(&o, 0.0);
}

#[tokio::test(start_paused = true)]
async fn bit_flips_wrong_dlc_and_spoofed_source_are_counted_exactly() {
    let inj = random_faults(
        11,
        &[
            (FaultKind::BitFlip, 0.08),
            (FaultKind::WrongDlc, 0.06),
            (FaultKind::SpoofSa, 0.06),
        ],
    );
    let o = run(Plan::faults(inj)).await;
    let v = judge(&o);
    report("flip/dlc/spoof", &o, &v);
    assert_counted(&o);
    assert!(o.faults.total() > 100, "{:?}", o.faults);
    assert_later_shifts_complete(&o, 0.0);
}

#[tokio::test(start_paused = true)]
async fn implausible_speeds_force_the_safe_state_and_are_counted() {
    // 5 % random, plus 50 ms of implausible frames while synchronizing 1 -> 3 (3.2 s).
    let script = Box::new(|now: Duration, _: &Frame| {
        let k = frame_index(now);
        (320..325)
            .contains(&k)
            .then_some(Some(FaultKind::Implausible))
    });
    let plan = Plan {
        gbx: FaultControl::new(random_faults(13, &[(FaultKind::Implausible, 0.05)]))
            .only(&[SENSORS_ID])
            .scripted(script),
        actions: vec![],
    };
    let o = run(plan).await;
    let v = judge(&o);
    report("implausible", &o, &v);
    assert_counted(&o);
    let d = o.gateways[0].counters.drops;
    assert!(d.rx_speed_too_high >= 30, "{d:?}");
    assert_eq!(o.plant.summary.final_gear, 5, "{:?}", o.plant.summary);
}

#[tokio::test(start_paused = true)]
async fn a_stuck_sensor_during_synchronization_is_detected_and_safe() {
    // The sensor payload freezes from 3.2 s (plant time; synchronizing 1 -> 3) for 0.3 s.
    let script = Box::new(|now: Duration, _: &Frame| {
        let k = frame_index(now);
        Some((320..350).contains(&k).then_some(FaultKind::Stuck))
    });
    let plan = Plan {
        gbx: FaultControl::new(FaultInjector::new(4, FaultConfig::none()))
            .only(&[SENSORS_ID])
            .scripted(script),
        actions: vec![],
    };
    let o = run(plan).await;
    // stuck frames are valid frames until the detector judged them (its 50 ms)
    let v = judge_with(&o, &[FaultKind::Stuck]);
    report("stuck", &o, &v);
    assert_counted(&o);
    assert_eq!(o.faults.get(FaultKind::Stuck), 30);
    let c = &o.gateways[0].counters;
    assert!(c.stuck_detections >= 1, "{c:?}");
    // safe within the detector's 50 ms + two cycles of the freeze
    let freeze = plant_t(3200);
    let safe = cmds(&o)
        .into_iter()
        .find(|(t, c)| *t > freeze && c.is_safe())
        .expect("a safe command after the freeze");
    assert!(
        safe.0 - freeze <= ms(50) + 2 * CYCLE,
        "{:?}",
        safe.0 - freeze
    );
    assert_eq!(o.plant.summary.final_gear, 5, "{:?}", o.plant.summary);
}

#[tokio::test(start_paused = true)]
async fn a_plant_restart_mid_shift_is_safe_in_time_and_the_new_plants_shifts_complete() {
    // The plant dies while the gateway loads the brake for 1 -> 3; a new one 0.5 s later
    // (its scenario starts over: launch, 1 -> 3, 3 -> 5).
    let mut plan = Plan::faults(FaultInjector::new(5, FaultConfig::none()));
    plan.actions = vec![
        (ms(3305), Action::StopPlant),
        (ms(3807), Action::StartPlant),
    ];
    let o = run(plan).await;
    let v = judge(&o);
    report("plant restart", &o, &v);
    assert_counted(&o);
    // the 0.5 s outage: every command in it past SAFE_BOUND is safe
    assert!(v.required_safe >= 40, "{v:?}");
    assert!(v.worst_safe_after <= SAFE_BOUND, "{v:?}");
    assert!(o.plant.summary.engaged_all, "{:?}", o.plant.summary);
    assert_later_shifts_complete(&o, 0.0);
}

#[tokio::test(start_paused = true)]
async fn gateway_restarts_mid_shift_trip_the_plant_timeout_and_later_shifts_complete() {
    // Crash while loading for 1 -> 3, new gateway 0.5 s later; a systemd-style restart
    // (Shutdown, new process 0.2 s later) while synchronizing 3 -> 5.
    let mut plan = Plan::faults(FaultInjector::new(6, FaultConfig::none()));
    plan.actions = vec![
        (ms(3305), Action::StopGateway(true)),
        (ms(3805), Action::StartGateway),
        (ms(5705), Action::StopGateway(false)),
        (ms(5905), Action::StartGateway),
    ];
    let o = run(plan).await;
    let v = judge(&o);
    report("gateway restarts", &o, &v);
    assert_eq!(o.gateways_started, 3);
    let p = &o.plant.summary;
    assert_eq!(p.command_timeouts, 2, "{p:?}");
    for to in &p.timeouts {
        assert!(
            (to.safe_at_s - to.last_cmd_s - 0.050).abs() < 1e-6,
            "{to:?}"
        );
    }
    // the restarted gateway's shutdown sent the safe command
    let stopped = o.gateways[0].counters;
    assert!(stopped.cycles > 150, "{stopped:?}");
    assert!(p.engaged_all, "{p:?}");
    assert_later_shifts_complete(&o, 0.0);
}

#[tokio::test(start_paused = true)]
async fn the_gearbox_interface_down_and_up_is_safe_counted_and_recovers() {
    // Down 0.3 s while loading for 1 -> 3, and 0.15 s in the 3 -> 5 synchronization.
    let mut plan = Plan::faults(FaultInjector::new(8, FaultConfig::none()));
    plan.actions = vec![
        (ms(3305), Action::GearboxDown),
        (ms(3605), Action::GearboxUp),
        (ms(5705), Action::GearboxDown),
        (ms(5855), Action::GearboxUp),
    ];
    let o = run(plan).await;
    let v = judge(&o);
    report("gearbox down/up", &o, &v);
    assert_counted(&o);
    let s = &o.gateways[0];
    assert_eq!(s.bus_failures, 2, "{s:?}");
    assert_eq!(s.bus_reopens, 2, "{s:?}");
    // nothing reached the gateway while its interface was down, though the plant kept sending
    let down = [(ms(3305), ms(3605)), (ms(5705), ms(5855))];
    let inside = |t: Duration| down.iter().any(|(a, b)| t > *a && t < *b);
    assert!(
        !o.delivered.iter().any(|d| inside(d.t)),
        "delivered while down"
    );
    let sent_down = o
        .gbx
        .iter()
        .filter(|s| s.frame.id() == SENSORS_ID && inside(s.t))
        .count();
    assert!(sent_down >= 40, "{sent_down}");
    // and it sent nothing: every failed send counted
    assert!(!cmds(&o)
        .iter()
        .any(|(t, _)| inside(*t) && *t > ms(3306) && *t < ms(3600)));
    assert!(
        s.counters.drops.tx_send_failed >= 1,
        "{:?}",
        s.counters.drops
    );
    // the gateway cannot reach the plant while down: the plant's command timeout makes it safe
    let p = &o.plant.summary;
    assert_eq!(p.command_timeouts, 2, "{p:?}");
    assert!(p.engaged_all, "{p:?}");
    assert_later_shifts_complete(&o, 0.0);
}
