//! The REAL gateway loop (`daemon::gateway::cycle_loop::run`) and the REAL plant loop
//! (`daemon::plant::cycle_loop::run`) closed over two in-memory `VirtualBus`es under paused tokio time
//! (virtual, exact, deterministic). The plant starts 3 ms after the gateway (its cycle grid is
//! 3 ms off the gateway's, as between two ECUs). Judged from what went over the buses: an
//! independent listener on each bus checks every frame (contract id, counter +1, checksum) and
//! segments the synchronizations from GBX_STATUS and GW_CSB_CMD the way `tests/vcan/canlog.py`
//! does; the plant's own summary and its recording (`--record`) must agree with it.
mod common;
use common::{ms, opener, repo};
use dogsync::daemon::config::{load_with_env, GatewayConfig, PlantConfig};
use dogsync::daemon::notify::Notifier;
use dogsync::daemon::plant::cycle_loop::End;
use dogsync::daemon::{gateway, plant};
use dogsync_can::bus::{Bus, MemoryBus, VirtualBus};
use dogsync_can::candump::{self, ReadOptions};
use dogsync_can::frame::Frame;
use dogsync_can::logfmt::LogRecorder;
use dogsync_can::wire::{Msg, Wire};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::time::Instant;

/// A frame seen on a bus at virtual time `t` (since the test's start).
#[derive(Clone, Copy, Debug)]
struct Seen {
    t: Duration,
    frame: Frame,
}

/// Listen on a bus until `stop`, checking every frame as a receiver would.
fn spawn_listener(
    mut bus: MemoryBus,
    t0: Instant,
    stop: Duration,
) -> tokio::task::JoinHandle<(Vec<Seen>, Vec<String>)> {
    tokio::spawn(async move {
        let mut seen = Vec::new();
        let mut errors = Vec::new();
        let mut w = Wire::contract();
        loop {
            tokio::select! {
                r = bus.recv() => {
                    let r = r.unwrap();
                    let t = t0.elapsed();
                    if let Err(e) = w.receive(&r.frame) {
                        errors.push(format!("{} at {t:?}: {e}", bus.name()));
                    }
                    seen.push(Seen { t, frame: r.frame });
                }
                _ = tokio::time::sleep_until(t0 + stop) => return (seen, errors),
            }
        }
    })
}

/// One synchronization as seen on the gearbox bus (canlog.py `shifts`).
#[derive(Debug)]
struct Sync {
    t0: Duration,
    gear: i16,
    engaged: bool,
    tooth_on_tooth: bool,
    load_phases: u32,
    dog_enables: u32,
    final_gear: Option<i16>,
}

fn syncs(gbx: &[Seen]) -> Vec<Sync> {
    let w = Wire::contract();
    let mut status = Vec::new();
    let mut cmd = Vec::new();
    for s in gbx {
        match w.decode(&s.frame) {
            Ok(Some(Msg::Status(x))) => status.push((s.t, x)),
            Ok(Some(Msg::Cmd(c))) => cmd.push((s.t, c)),
            _ => {}
        }
    }
    let mut starts = Vec::new();
    let mut prev = status[0].1.requested_gear;
    for (t, s) in &status[1..] {
        if s.requested_gear != prev && !matches!(s.requested_gear, None | Some(0)) {
            starts.push((*t, s.requested_gear.unwrap()));
        }
        prev = s.requested_gear;
    }
    let mut out = Vec::new();
    for (k, &(t0, gear)) in starts.iter().enumerate() {
        let t1 = starts.get(k + 1).map_or(Duration::MAX, |s| s.0);
        let st: Vec<_> = status.iter().filter(|(t, _)| *t >= t0 && *t < t1).collect();
        let cm: Vec<_> = cmd.iter().filter(|(t, _)| *t >= t0 && *t < t1).collect();
        let mut load = 0;
        let mut en = 0;
        for (i, (_, c)) in cm.iter().enumerate() {
            let prev = (i > 0).then(|| cm[i - 1].1);
            if c.duty_pct > 0.0 && prev.is_none_or(|p| p.duty_pct == 0.0) {
                load += 1;
            }
            if c.dog_enable == 1 && prev.is_none_or(|p| p.dog_enable != 1) {
                en += 1;
            }
        }
        out.push(Sync {
            t0,
            gear,
            engaged: st.iter().any(|(_, s)| s.shift_phase == Some(6)),
            tooth_on_tooth: st.iter().any(|(_, s)| s.shift_phase == Some(7)),
            load_phases: load,
            dog_enables: en,
            final_gear: st.last().and_then(|(_, s)| s.current_gear),
        });
    }
    out
}

struct Run {
    plant: plant::cycle_loop::Report,
    gateway: gateway::cycle_loop::Summary,
    vehicle: (Vec<Seen>, Vec<String>),
    gearbox: (Vec<Seen>, Vec<String>),
    recording: PathBuf,
}

/// Gateway from t = 0, plant from 3 ms with `scenario`; `gateway_gap`: the gateway task is
/// aborted (silent at once, no safe frames: a crash) at the first time and a new gateway started
/// at the second.
async fn closed_loop(scenario: &Path, gateway_gap: Option<(Duration, Duration)>, tag: &str) -> Run {
    closed_loop_with(scenario, gateway_gap, tag, &[]).await
}

/// [`closed_loop`] with `DOGSYNC__…` overrides of the gateway's configuration.
async fn closed_loop_with(
    scenario: &Path,
    gateway_gap: Option<(Duration, Duration)>,
    tag: &str,
    gateway_env: &[(&str, &str)],
) -> Run {
    let t0 = Instant::now();
    let v = VirtualBus::new("vcan0", 1 << 15);
    let g = VirtualBus::new("vcan1", 1 << 15);
    let genv = gateway_env
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let gcfg: GatewayConfig = load_with_env(&repo("config/gateway.toml"), genv).unwrap();
    let pcfg: PlantConfig = load_with_env(&repo("config/plant.toml"), Default::default()).unwrap();
    let prepared = plant::cycle_loop::prepare(pcfg, Some(scenario)).unwrap();
    let end = Duration::from_secs_f64(prepared.scenario.as_ref().unwrap().end_s);
    let lv = spawn_listener(v.endpoint(), t0, end + ms(200));
    let lg = spawn_listener(g.endpoint(), t0, end + ms(200));
    let start_gateway = |cfg: GatewayConfig| {
        let prepared = gateway::cycle_loop::prepare(cfg).unwrap();
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        let opts = gateway::cycle_loop::Options {
            config_path: None,
            record: None,
            notifier: Notifier::from_env(),
            rx_arrival: false,
        };
        let open = opener(&v, &g);
        let h = tokio::spawn(async move {
            gateway::cycle_loop::run(prepared, open, opts, rx)
                .await
                .unwrap()
        });
        (h, tx)
    };
    let (mut gw, mut gw_tx) = start_gateway(gcfg.clone());
    let dir = std::env::temp_dir().join(format!("dogsync-cl-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let recording = dir.join("plant.log");
    let w = Arc::new(Mutex::new(LogRecorder::create(&recording, None).unwrap()));
    let (_ptx, prx) = tokio::sync::mpsc::channel(1);
    let open = opener(&v, &g);
    let plant = tokio::spawn(async move {
        tokio::time::sleep(ms(3)).await;
        plant::cycle_loop::run(
            prepared,
            open,
            plant::cycle_loop::Options { record: Some(w) },
            prx,
        )
        .await
        .unwrap()
    });
    if let Some((kill, back)) = gateway_gap {
        tokio::time::sleep_until(t0 + kill).await;
        gw.abort();
        let _ = gw.await;
        tokio::time::sleep_until(t0 + back).await;
        (gw, gw_tx) = start_gateway(gcfg);
    }
    let plant = plant.await.unwrap();
    gw_tx
        .send(gateway::cycle_loop::Control::Shutdown)
        .await
        .unwrap();
    let gateway = gw.await.unwrap();
    Run {
        plant,
        gateway,
        vehicle: lv.await.unwrap(),
        gearbox: lg.await.unwrap(),
        recording,
    }
}

fn of(seen: &[Seen], id: u32) -> Vec<Duration> {
    seen.iter()
        .filter(|s| s.frame.id() == id)
        .map(|s| s.t)
        .collect()
}

#[tokio::test(start_paused = true)]
async fn launch_and_two_upshifts_engage_with_one_actuation_each() {
    let r = closed_loop(&repo("scenarios/launch_two_upshifts.toml"), None, "launch").await;
    assert_eq!(r.plant.end, End::ScenarioEnd);
    assert!(
        r.vehicle.1.is_empty(),
        "{:?}",
        &r.vehicle.1[..r.vehicle.1.len().min(5)]
    );
    assert!(
        r.gearbox.1.is_empty(),
        "{:?}",
        &r.gearbox.1[..r.gearbox.1.len().min(5)]
    );
    // judged from the bus
    let ss = syncs(&r.gearbox.0);
    assert_eq!(
        ss.iter().map(|s| s.gear).collect::<Vec<_>>(),
        [1, 3, 5],
        "{ss:#?}"
    );
    for s in &ss {
        eprintln!(
            "synchronization into {} from {:?}: engaged {}, load phases {}, dog enables {}",
            s.gear, s.t0, s.engaged, s.load_phases, s.dog_enables
        );
        assert!(s.engaged && !s.tooth_on_tooth, "{s:?}");
        assert_eq!((s.load_phases, s.dog_enables), (1, 1), "{s:?}");
        assert_eq!(s.final_gear, Some(s.gear), "{s:?}");
    }
    // the plant's summary agrees
    let p = &r.plant.summary;
    assert!(p.engaged_all, "{p:#?}");
    for (rec, s) in p.shifts.iter().zip(&ss) {
        eprintln!("plant: {}", serde_json::to_string(rec).unwrap());
        assert_eq!(rec.requested as i16, s.gear);
        assert_eq!((rec.load_phases, rec.enable_edges), (1, 1));
        assert!(!rec.tooth_on_tooth);
        assert!(
            rec.sync_s.unwrap() > 0.1 && rec.sync_s.unwrap() < 1.0,
            "{rec:?}"
        );
        assert!(rec.dw_contact_rad_s.unwrap() < 8.0, "{rec:?}");
    }
    assert_eq!(p.command_timeouts, 0);
    assert_eq!(p.rejected.total(), 0, "{:?}", p.rejected);
    assert_eq!(p.shifts[0].sync_mode, Some(1), "launch: not moving");
    assert_eq!(p.shifts[1].sync_mode, Some(2), "upshift: moving");
    // the gateway forwarded TC1 and dropped nothing
    assert!(
        r.gateway.counters.tc1_forwarded >= 159,
        "{:?}",
        r.gateway.counters
    );
    // every frame of both buses is in the plant's recording, and it decodes as on the bus
    let text = std::fs::read(&r.recording).unwrap();
    let mut wires = [Wire::contract(), Wire::contract()];
    let mut n = [0usize; 2];
    for rec in candump::Reader::new(
        &text[..],
        ReadOptions {
            strict: true,
            ..Default::default()
        },
    ) {
        let rec = rec.unwrap();
        let i = (rec.iface.as_str() == "vcan1") as usize;
        wires[i]
            .receive(&rec.frame)
            .unwrap_or_else(|e| panic!("{}: {e}", rec.iface.as_str()));
        n[i] += 1;
    }
    // the listeners also saw the gateway's frames before the plant started and after it stopped
    let within = |seen: &[Seen]| {
        seen.iter()
            .filter(|s| s.t >= ms(3) && s.t < ms(8003))
            .count()
    };
    assert!(
        n[0].abs_diff(within(&r.vehicle.0)) <= 4,
        "{n:?} vs {}",
        within(&r.vehicle.0)
    );
    assert!(
        n[1].abs_diff(within(&r.gearbox.0)) <= 4,
        "{n:?} vs {}",
        within(&r.gearbox.0)
    );
    std::fs::remove_dir_all(r.recording.parent().unwrap()).ok();
}

/// `[controller] algorithm` selects the synchronizer the gateway runs: the window baseline (load
/// until Δω enters a fixed window, no pressure observer or look-up curves) drives the same three
/// synchronizations with a different command stream than the thesis synchronizer.
#[tokio::test(start_paused = true)]
async fn the_configured_baseline_is_the_synchronizer_the_gateway_runs() {
    let scenario = repo("scenarios/launch_two_upshifts.toml");
    let thesis = closed_loop(&scenario, None, "ctl-thesis").await;
    let window = closed_loop_with(
        &scenario,
        None,
        "ctl-window",
        &[("DOGSYNC__CONTROLLER__ALGORITHM", "window")],
    )
    .await;
    assert_eq!(
        (thesis.gateway.controller, window.gateway.controller),
        ("thesis", "window")
    );
    let gears = |r: &Run| {
        syncs(&r.gearbox.0)
            .iter()
            .map(|s| s.gear)
            .collect::<Vec<_>>()
    };
    assert_eq!(gears(&window), [1, 3, 5]);
    for w in syncs(&window.gearbox.0) {
        assert!(w.load_phases >= 1 && w.dog_enables >= 1, "{w:?}");
    }
    // the duty commanded over the run (GW_CSB_CMD byte 0, 0.4 %/bit), cycle by cycle: the load
    // phases end at other cycles
    let duty = |r: &Run| {
        r.gearbox
            .0
            .iter()
            .filter(|s| s.frame.id() == 0x0CFF_2003)
            .map(|s| s.frame.data()[0])
            .collect::<Vec<u8>>()
    };
    let (a, b) = (duty(&thesis), duty(&window));
    let differ = (0..a.len().min(b.len())).filter(|&i| a[i] != b[i]).count();
    assert!(
        differ > 0,
        "the same duty in every cycle: the algorithm did not change"
    );
    // and the launch meets the dog at another mismatch: the window baseline ends the load at a
    // fixed Δω window, the thesis synchronizer at its optimal mismatch (smaller torsional peak)
    let (t, w) = (
        &thesis.plant.summary.shifts[0],
        &window.plant.summary.shifts[0],
    );
    eprintln!(
        "launch contact: thesis {:?} rad/s, {:?} N m; window {:?} rad/s, {:?} N m; {differ} cycles differ",
        t.dw_contact_rad_s, t.torsional_peak_nm, w.dw_contact_rad_s, w.torsional_peak_nm
    );
    assert!((t.dw_contact_rad_s.unwrap() - w.dw_contact_rad_s.unwrap()).abs() > 1.0);
    assert!(t.torsional_peak_nm.unwrap() < w.torsional_peak_nm.unwrap());
    for r in [thesis, window] {
        std::fs::remove_dir_all(r.recording.parent().unwrap()).ok();
    }
}

#[tokio::test(start_paused = true)]
async fn stale_sensors_make_the_gateway_safe_within_40_ms_and_it_recovers() {
    let r = closed_loop(&repo("scenarios/stale_sensors.toml"), None, "stale").await;
    assert!(r.gearbox.1.is_empty(), "{:?}", r.gearbox.1);
    let w = Wire::contract();
    let sensors = of(&r.gearbox.0, 0x0CFF1080);
    // the silence: 3.28 s … 3.38 s of the plant's scenario (its clock starts 3 ms later)
    let (last, back) = sensors
        .windows(2)
        .map(|p| (p[0], p[1]))
        .find(|(a, b)| *b - *a > ms(50))
        .expect("a GBX_SENSORS silence");
    assert_eq!(last, ms(3273), "last GBX_SENSORS before the silence");
    assert_eq!(back, ms(3383), "first after it");
    let cmds: Vec<(Duration, _)> = r
        .gearbox
        .0
        .iter()
        .filter_map(|s| match w.decode(&s.frame) {
            Ok(Some(Msg::Cmd(c))) => Some((s.t, c)),
            _ => None,
        })
        .collect();
    // the precondition that makes this a test: the gateway was loading the brake for 1 → 3
    let before = cmds.iter().rfind(|(t, _)| *t <= last).unwrap().1;
    assert!(
        before.duty_pct > 0.0,
        "loading before the silence: {before:?}"
    );
    let first_safe = cmds
        .iter()
        .find(|(t, c)| *t > last && c.duty_pct == 0.0 && c.dog_enable == 0)
        .expect("a safe command during the silence")
        .0;
    let after = first_safe - last;
    eprintln!("gateway safe {after:?} after the last GBX_SENSORS (loading before: {before:?})");
    assert!(after <= ms(40), "safe {after:?} after the last GBX_SENSORS");
    assert!(after > ms(20), "not before the 30 ms stale time: {after:?}");
    // safe until GBX_SENSORS are back
    for (t, c) in cmds.iter().filter(|(t, _)| *t >= first_safe && *t < back) {
        assert!(c.duty_pct == 0.0 && c.dog_enable == 0, "{t:?}: {c:?}");
    }
    // the gateway counted the safe state once for the silence (plus the start before any input)
    let c = &r.gateway.counters;
    assert_eq!(c.safe_entries, 2, "{c:?}");
    // and recovered: the synchronization went on and the gear engaged
    assert!(r.plant.summary.engaged_all, "{:?}", r.plant.summary);
}

#[tokio::test(start_paused = true)]
async fn a_crashed_gateway_trips_the_plants_50_ms_command_timeout_and_the_next_one_finishes_the_shifts(
) {
    // killed while loading the brake for 1 → 3 (requested at 3.0 s), a new gateway 0.5 s later
    let r = closed_loop(
        &repo("scenarios/launch_two_upshifts.toml"),
        Some((ms(3300), ms(3800))),
        "crash",
    )
    .await;
    let p = &r.plant.summary;
    assert_eq!(p.command_timeouts, 1, "{p:#?}");
    let to = p.timeouts[0];
    eprintln!(
        "plant timeout: {to:?}; shifts {}",
        serde_json::to_string(&p.shifts).unwrap()
    );
    // plant clock = test clock − 3 ms; the last command on the bus before the gap
    let cmds = of(&r.gearbox.0, 0x0CFF2003);
    let last = *cmds.iter().rfind(|t| **t <= ms(3300)).unwrap();
    let w = Wire::contract();
    let loading = r
        .gearbox
        .0
        .iter()
        .rev()
        .find(|s| s.t == last && s.frame.id() == 0x0CFF2003);
    match w.decode(&loading.unwrap().frame) {
        Ok(Some(Msg::Cmd(c))) => assert!(c.duty_pct > 0.0, "the gateway died while loading: {c:?}"),
        other => panic!("{other:?}"),
    }
    assert!(
        (to.last_cmd_s - (last - ms(3)).as_secs_f64()).abs() < 1e-6,
        "{to:?} vs {last:?}"
    );
    assert!(
        (to.safe_at_s - to.last_cmd_s - 0.050).abs() < 1e-6,
        "{to:?}"
    );
    assert!(to.resumed_s.unwrap() > 3.75, "{to:?}");
    assert!(p.engaged_all, "{p:#?}");
    assert_eq!(p.final_gear, 5);
    // the interrupted shift: one load phase (the dead gateway's), then the new gateway enabled the dog
    assert_eq!(
        (p.shifts[1].load_phases, p.shifts[1].enable_edges),
        (1, 1),
        "{:?}",
        p.shifts[1]
    );
    // the shift after the crash: exactly one actuation
    let last = p.shifts.last().unwrap();
    assert_eq!((last.load_phases, last.enable_edges), (1, 1), "{last:?}");
}
