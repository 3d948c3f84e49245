//! The REAL gateway loop (`daemon::gateway::cycle_loop::run`) over in-memory `VirtualBus` endpoints, under
//! paused tokio time (virtual, exact; auto-advanced when every task waits). A scripted fake I/O
//! unit sends GBX_SENSORS + GBX_STATUS every 10 ms (3 ms after each gateway cycle), a console sends
//! TC1 every 50 ms, and listeners on both buses record what the gateway sends with its virtual time.

mod common;
use common::{ms, repo, tc1, AlwaysLoad};
use dogsync::daemon::config::{load_with_env, GatewayConfig};
use dogsync::daemon::gateway::core::ReloadRefused;
use dogsync::daemon::gateway::cycle_loop::{
    self, Control, Options, Prepared, ReloadError, Summary,
};
use dogsync::daemon::notify::Notifier;
use dogsync::daemon::DaemonError;
use dogsync_base::error::Chain;
use dogsync_can::bus::{Bus, BusError, MemoryBus, Received, VirtualBus};
use dogsync_can::frame::Frame;
use dogsync_can::wire::{CsbCmd, GbxSensors, GbxStatus, Msg, Wire};
use dogsync_sync::Controller;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, oneshot, watch};
use tokio::time::Instant;

fn config() -> GatewayConfig {
    load_with_env(&repo("config/gateway.toml"), BTreeMap::new()).unwrap()
}

fn prepared_with(ctrl: Box<dyn Controller>, cfg: GatewayConfig) -> Prepared {
    Prepared {
        config: cfg,
        wire: Wire::contract(),
        controller: ctrl,
        lut_origin: "test".into(),
        stuck_detector: None,
    }
}

/// What the fake I/O unit sends.
#[derive(Clone, Copy)]
struct Io {
    on: bool,
    input_rpm: f64,
    output_rpm: f64,
    requested_gear: i16,
    /// Send this many extra copies of each GBX_SENSORS (repeated counter).
    repeat: u32,
    /// Flip a data bit of every n-th GBX_SENSORS (bad checksum); 0 = never.
    flip_every: u32,
}

impl Default for Io {
    fn default() -> Self {
        Io {
            on: true,
            input_rpm: 1200.0,
            output_rpm: 900.0,
            requested_gear: 3,
            repeat: 0,
            flip_every: 0,
        }
    }
}

/// The I/O unit: every 10 ms at 3 ms past the gateway's cycle grid.
fn spawn_io(
    mut bus: MemoryBus,
    io: watch::Receiver<Io>,
    t0: Instant,
    sent: Arc<Mutex<Vec<Duration>>>,
) {
    tokio::spawn(async move {
        let mut w = Wire::contract();
        let mut tick = tokio::time::interval_at(t0 + ms(3), ms(10));
        let mut n = 0u32;
        loop {
            tick.tick().await;
            let s = *io.borrow();
            if !s.on {
                continue;
            }
            n += 1;
            let mut f = w
                .encode_sensors(
                    0x80,
                    &GbxSensors {
                        input_rpm: Some(s.input_rpm),
                        output_rpm: Some(s.output_rpm),
                        chamber_kpa: None,
                        clutch_pct: Some(100.0),
                    },
                )
                .unwrap();
            let valid = !(s.flip_every > 0 && n.is_multiple_of(s.flip_every));
            if !valid {
                f.data_mut()[1] ^= 0x10;
            }
            bus.send(&f).await.unwrap();
            for _ in 0..s.repeat {
                bus.send(&f).await.unwrap();
            }
            if valid {
                sent.lock().unwrap().push(t0.elapsed());
            }
            let st = w
                .encode_status(
                    0x80,
                    &GbxStatus {
                        requested_gear: Some(s.requested_gear),
                        current_gear: Some(0),
                        // waiting for dog enable: the phase that permits load and dog enable
                        shift_phase: Some(if s.requested_gear != 0 { 4 } else { 0 }),
                        split_position: Some(-1.0),
                        range_position: Some(-1.0),
                        ..Default::default()
                    },
                )
                .unwrap();
            bus.send(&st).await.unwrap();
        }
    });
}

/// The shift console: TC1 every 50 ms (requested gear 3) on the vehicle bus.
fn spawn_console(mut bus: MemoryBus, t0: Instant, sent: Arc<Mutex<Vec<Frame>>>) {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval_at(t0 + ms(7), ms(50));
        loop {
            tick.tick().await;
            let f = tc1(0x05, 3);
            bus.send(&f).await.unwrap();
            sent.lock().unwrap().push(f);
        }
    });
}

type Heard = Arc<Mutex<Vec<(Duration, Frame)>>>;

fn spawn_listener(mut bus: MemoryBus, t0: Instant) -> Heard {
    let heard: Heard = Arc::default();
    let h = heard.clone();
    tokio::spawn(async move {
        while let Ok(Received { frame, .. }) = bus.recv().await {
            h.lock().unwrap().push((t0.elapsed(), frame));
        }
    });
    heard
}

fn decode(f: &Frame) -> Option<Msg> {
    Wire::contract().decode(f).ok().flatten()
}

fn commands(heard: &Heard) -> Vec<(Duration, CsbCmd)> {
    heard
        .lock()
        .unwrap()
        .iter()
        .filter_map(|(t, f)| match decode(f) {
            Some(Msg::Cmd(c)) => Some((*t, c)),
            _ => None,
        })
        .collect()
}

/// A bus that fails on demand: while `down`, `recv` and `send` return an I/O error and the
/// opener refuses to open it (an interface that went down).
struct Flaky {
    inner: MemoryBus,
    down: watch::Receiver<bool>,
}

fn io_err() -> BusError {
    BusError::Io {
        iface: "vcan0".into(),
        source: std::io::Error::new(std::io::ErrorKind::NotConnected, "network is down"),
    }
}

impl Bus for Flaky {
    async fn send(&mut self, f: &Frame) -> Result<(), BusError> {
        if *self.down.borrow() {
            return Err(io_err());
        }
        self.inner.send(f).await
    }
    async fn recv(&mut self) -> Result<Received, BusError> {
        if *self.down.borrow() {
            return Err(io_err());
        }
        let mut d = self.down.clone();
        tokio::select! {
            r = self.inner.recv() => r,
            _ = async move {
                if d.wait_for(|x| *x).await.is_err() {
                    std::future::pending::<()>().await;
                }
            } => Err(io_err()),
        }
    }
    fn name(&self) -> &str {
        self.inner.name()
    }
}

struct Rig {
    t0: Instant,
    io: watch::Sender<Io>,
    sensors_sent: Arc<Mutex<Vec<Duration>>>,
    tc1_sent: Arc<Mutex<Vec<Frame>>>,
    veh: Heard,
    gbx: Heard,
    ctl: mpsc::Sender<Control>,
    gw: tokio::task::JoinHandle<Summary>,
    down: watch::Sender<bool>,
    opens: Arc<AtomicU32>,
}

fn start(
    prepared: Prepared,
    config_path: Option<PathBuf>,
    record: Option<Arc<Mutex<dogsync_can::logfmt::LogRecorder>>>,
) -> Rig {
    let t0 = Instant::now();
    let vcan0 = VirtualBus::new("vcan0", 4096);
    let vcan1 = VirtualBus::new("vcan1", 4096);
    let veh = spawn_listener(vcan0.endpoint(), t0);
    let gbx = spawn_listener(vcan1.endpoint(), t0);
    let (io_tx, io_rx) = watch::channel(Io::default());
    let sensors_sent = Arc::new(Mutex::new(Vec::new()));
    spawn_io(vcan1.endpoint(), io_rx, t0, sensors_sent.clone());
    let tc1_sent = Arc::new(Mutex::new(Vec::new()));
    spawn_console(vcan0.endpoint(), t0, tc1_sent.clone());
    let (down_tx, down_rx) = watch::channel(false);
    let opens = Arc::new(AtomicU32::new(0));
    let o = opens.clone();
    let (never_tx, never_rx) = watch::channel(false);
    let open = move |name: &str| -> Result<Flaky, BusError> {
        let _keep = &never_tx;
        o.fetch_add(1, Ordering::SeqCst);
        match name {
            "vcan0" if *down_rx.borrow() => Err(io_err()),
            "vcan0" => Ok(Flaky {
                inner: vcan0.endpoint(),
                down: down_rx.clone(),
            }),
            "vcan1" => Ok(Flaky {
                inner: vcan1.endpoint(),
                down: never_rx.clone(),
            }),
            other => panic!("unexpected interface {other}"),
        }
    };
    let (ctl, rx) = mpsc::channel(4);
    let opts = Options {
        config_path,
        record,
        notifier: Notifier::from_env(),
        rx_arrival: false,
    };
    let gw = tokio::spawn(async move { cycle_loop::run(prepared, open, opts, rx).await.unwrap() });
    Rig {
        t0,
        io: io_tx,
        sensors_sent,
        tc1_sent,
        veh,
        gbx,
        ctl,
        gw,
        down: down_tx,
        opens,
    }
}

impl Rig {
    async fn until(&self, t: Duration) {
        tokio::time::sleep_until(self.t0 + t).await;
    }
    async fn stop(&mut self) -> (Summary, Duration) {
        let t = self.t0.elapsed();
        self.ctl.send(Control::Shutdown).await.unwrap();
        let s = (&mut self.gw).await.unwrap();
        (s, self.t0.elapsed() - t)
    }
}

#[tokio::test(start_paused = true)]
async fn cycle_every_10_ms_etc1_values_and_tc1_forwarding() {
    let mut rig = start(
        prepared_with(Box::new(AlwaysLoad::AT_2_BAR), config()),
        None,
        None,
    );
    rig.until(ms(1000) + ms(1)).await;
    let (summary, _) = rig.stop().await;
    let cmds = commands(&rig.gbx);
    // Cycles at 0, 10, …, 1000 ms (101), plus the safe frame at shutdown.
    assert_eq!(cmds.len(), 102, "{:?}", &cmds[..5]);
    for w in cmds[..101].windows(2) {
        assert_eq!(w[1].0 - w[0].0, ms(10), "period");
    }
    // Loading from the cycle after the third sensors (3, 13, 23 ms: three good frames make the
    // inputs live) until the end.
    assert!(cmds[0].1.is_safe(), "no input at t = 0");
    assert!(cmds[1].1.is_safe() && cmds[2].1.is_safe(), "recovering");
    for (t, c) in &cmds[3..101] {
        assert_eq!((c.duty_pct, c.dog_enable), (100.0, 1), "at {t:?}");
    }
    assert!(cmds[101].1.is_safe(), "shutdown");
    // Vehicle bus: the address claim first, then ETC1 every cycle with the sensors' speeds.
    let veh = rig.veh.lock().unwrap().clone();
    assert_eq!(veh[0].1.id(), 0x18EEFF03);
    let etc1: Vec<_> = veh
        .iter()
        .filter_map(|(t, f)| match decode(f) {
            Some(Msg::Etc1(e)) => Some((*t, e)),
            _ => None,
        })
        .collect();
    assert_eq!(etc1.len(), 101);
    for (t, e) in &etc1[3..] {
        assert_eq!(e.input_rpm, Some(1200.0), "at {t:?}");
        assert_eq!(e.output_rpm, Some(900.0));
        assert_eq!(e.shift_in_process, Some(1));
    }
    assert_eq!(etc1[0].1.input_rpm, None, "no sensors yet: not available");
    let etc2 = veh
        .iter()
        .filter(|(_, f)| matches!(decode(f), Some(Msg::Etc2(_))))
        .count();
    assert_eq!(etc2, 11, "ETC2 every 100 ms");
    // TC1: every console frame (7, 57, …, 957 ms) appears on the gearbox bus unchanged, at once.
    let sent = rig.tc1_sent.lock().unwrap().clone();
    assert_eq!(sent.len(), 20);
    let fwd: Vec<(Duration, Frame)> = rig
        .gbx
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, f)| matches!(decode(f), Some(Msg::Tc1(_))))
        .copied()
        .collect();
    assert_eq!(fwd.iter().map(|x| x.1).collect::<Vec<_>>(), sent);
    for (k, (t, _)) in fwd.iter().enumerate() {
        assert_eq!(*t, ms(7 + 50 * k as u64));
    }
    assert_eq!(summary.counters.tc1_forwarded, 20);
    assert_eq!(
        summary.counters.drops.total(),
        0,
        "{:?}",
        summary.counters.drops
    );
    assert_eq!(summary.counters.safe_entries, 1, "the shutdown");
}

#[tokio::test(start_paused = true)]
async fn sensors_stop_then_safe_within_40_ms_and_recovery() {
    let mut rig = start(
        prepared_with(Box::new(AlwaysLoad::AT_2_BAR), config()),
        None,
        None,
    );
    rig.until(ms(500)).await;
    rig.io.send_modify(|s| s.on = false);
    rig.until(ms(800)).await;
    rig.io.send_modify(|s| s.on = true);
    rig.until(ms(1000)).await;
    let sent = rig.sensors_sent.lock().unwrap().clone();
    let (summary, _) = rig.stop().await;
    let last_before = *sent.iter().filter(|t| **t < ms(500)).max().unwrap();
    let first_after = *sent.iter().find(|t| **t > ms(500)).unwrap();
    assert_eq!(last_before, ms(493));
    assert_eq!(first_after, ms(803));
    let cmds = commands(&rig.gbx);
    let first_safe = cmds
        .iter()
        .find(|(t, c)| *t > last_before && c.is_safe())
        .unwrap()
        .0;
    // Stale 30 ms after the last frame (523 ms): the deadline timer (1 ms timer resolution)
    // commands exhaust at once, between the cycles of 520 and 530.
    assert!(first_safe - last_before > ms(30), "{first_safe:?}");
    assert!(first_safe - last_before <= ms(31), "{first_safe:?}");
    assert_ne!(
        first_safe.as_millis() % 10,
        0,
        "not a cycle: {first_safe:?}"
    );
    // Safe in every cycle until the sensors are back and live: the first frame after the silence
    // (803 ms) only resynchronises the replay window (GBX_STATUS's too), the next three (813,
    // 823, 833 ms) make the inputs live: loading again at 840 ms.
    let resumed = cmds
        .iter()
        .find(|(t, c)| *t > first_after && !c.is_safe())
        .unwrap();
    for (t, c) in &cmds {
        if *t >= first_safe && *t < resumed.0 {
            assert!(c.is_safe(), "at {t:?}");
        }
    }
    assert_eq!(resumed.0, ms(840));
    assert_eq!(resumed.1.duty_pct, 100.0);
    assert_eq!(
        summary.counters.drops.rx_counter_window, 2,
        "one GBX_SENSORS, one GBX_STATUS"
    );
    assert_eq!(summary.counters.safe_entries, 2, "stale + shutdown");
}

#[tokio::test(start_paused = true)]
async fn bad_checksum_and_repeated_counter_are_dropped_and_counted() {
    let mut rig = start(
        prepared_with(Box::new(AlwaysLoad::AT_2_BAR), config()),
        None,
        None,
    );
    rig.until(ms(200)).await;
    // From 203 ms: each GBX_SENSORS is sent twice (the copy repeats its counter) and every 4th
    // has a flipped bit (bad checksum).
    rig.io.send_modify(|s| {
        s.repeat = 1;
        s.flip_every = 4;
    });
    rig.until(ms(600)).await;
    rig.io.send_modify(|s| {
        s.repeat = 0;
        s.flip_every = 0;
    });
    rig.until(ms(700)).await;
    let (summary, _) = rig.stop().await;
    let d = summary.counters.drops;
    // 40 frames from 203 to 593 ms (n = 21..60): every 4th flipped → 10 bad (and their copies are
    // bad too), the other 30 copies repeat their counter.
    assert_eq!(d.rx_bad_checksum, 20, "{d:?}");
    assert_eq!(d.rx_repeated_counter, 30, "{d:?}");
    assert_eq!(d.total(), 50);
    // Losing one frame in four never makes the inputs stale (at most 20 ms apart).
    assert_eq!(summary.counters.safe_entries, 1, "only the shutdown");
}

#[tokio::test(start_paused = true)]
async fn shutdown_sends_the_safe_command_at_once() {
    let mut rig = start(
        prepared_with(Box::new(AlwaysLoad::AT_2_BAR), config()),
        None,
        None,
    );
    rig.until(ms(305)).await;
    let (summary, took) = rig.stop().await;
    assert!(took <= ms(1), "{took:?}");
    let cmds = commands(&rig.gbx);
    let (t, last) = *cmds.last().unwrap();
    assert_eq!(t, ms(305));
    assert!(last.is_safe() && last.sync_mode == 0);
    assert_eq!(cmds[cmds.len() - 2].1.duty_pct, 100.0, "loading before");
    assert_eq!(summary.counters.safe_entries, 1);
}

#[tokio::test(start_paused = true)]
async fn failed_socket_commands_safe_at_once_and_is_reopened() {
    let mut rig = start(
        prepared_with(Box::new(AlwaysLoad::AT_2_BAR), config()),
        None,
        None,
    );
    rig.until(ms(305)).await;
    rig.down.send(true).unwrap();
    rig.until(ms(600)).await;
    rig.down.send(false).unwrap();
    rig.until(ms(900)).await;
    let opens = rig.opens.load(Ordering::SeqCst);
    let (summary, _) = rig.stop().await;
    let cmds = commands(&rig.gbx);
    // The vehicle socket fails at 305 ms: the safe command goes out on the gearbox bus at once.
    let first_safe = cmds
        .iter()
        .find(|(t, c)| *t >= ms(305) && c.is_safe())
        .unwrap()
        .0;
    assert_eq!(first_safe, ms(305));
    for (t, c) in &cmds {
        if *t >= ms(305) && *t < ms(600) {
            assert!(c.is_safe(), "at {t:?}");
        }
    }
    // Reopened within 100 ms of the interface coming back; loading resumes.
    let resumed = cmds
        .iter()
        .find(|(t, c)| *t >= ms(600) && !c.is_safe())
        .unwrap()
        .0;
    assert!(resumed <= ms(710), "{resumed:?}");
    assert_eq!(summary.bus_failures, 1);
    assert_eq!(summary.bus_reopens, 1);
    // 2 at the start, 3 refused attempts at 405, 505, 605 ms ... depends on the reopen grid: at
    // least one refused attempt and exactly one successful reopen.
    assert!(opens >= 4, "{opens}");
    // Nothing was sent on the failed vehicle bus in between (listener heard no ETC1 at 400–590 ms).
    let veh = rig.veh.lock().unwrap().clone();
    let from_gw = |f: &Frame| f.id() & 0xFF == 0x03;
    assert!(!veh
        .iter()
        .any(|(t, f)| *t > ms(306) && *t < ms(600) && from_gw(f)));
    assert!(veh.iter().any(|(t, f)| *t > ms(700) && from_gw(f)));
}

/// What a reload answers: the changed settings, or why it was refused.
type ReloadAnswer = Result<Vec<String>, ReloadError>;

fn reload_reply() -> (
    Option<oneshot::Sender<ReloadAnswer>>,
    oneshot::Receiver<ReloadAnswer>,
) {
    let (tx, rx) = oneshot::channel();
    (Some(tx), rx)
}

#[tokio::test(start_paused = true)]
async fn a_reload_without_a_configuration_file_is_refused_and_the_loop_keeps_cycling() {
    let mut rig = start(
        prepared_with(Box::new(AlwaysLoad::AT_2_BAR), config()),
        None,
        None,
    );
    rig.io.send_modify(|s| s.requested_gear = 0);
    rig.until(ms(50)).await;
    let (reply, rx) = reload_reply();
    rig.ctl.send(Control::Reload { reply }).await.unwrap();
    let why = rx.await.unwrap().unwrap_err();
    assert!(matches!(why, ReloadError::NoConfigFile), "{why:?}");
    assert_eq!(
        Chain(&why).to_string(),
        "the gateway was started without a configuration file"
    );
    rig.until(ms(150)).await;
    let (summary, _) = rig.stop().await;
    assert_eq!((summary.reloads_applied, summary.reloads_refused), (0, 1));
    assert!(commands(&rig.gbx).len() >= 10);
}

#[tokio::test(start_paused = true)]
async fn reload_is_applied_or_refused_with_a_reason() {
    let dir = std::env::temp_dir().join(format!("dogsync-gw-reload-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("gateway.toml");
    let text = std::fs::read_to_string(repo("config/gateway.toml"))
        .unwrap()
        .replace("../dbc/", &format!("{}/", repo("dbc").display()))
        .replace(
            "\"gearbox.toml\"",
            &format!("\"{}\"", repo("config/gearbox.toml").display()),
        );
    std::fs::write(&file, &text).unwrap();
    let cfg: GatewayConfig = load_with_env(&file, BTreeMap::new()).unwrap();
    let prepared = cycle_loop::prepare(cfg.clone()).unwrap();
    let mut rig = start(prepared, Some(file.clone()), None);
    rig.io.send_modify(|s| s.requested_gear = 0); // in gear, no synchronization
    rig.until(ms(100)).await;

    // A prepared configuration with a shorter stale timeout: applied.
    let mut c2 = cfg.clone();
    c2.timing.stale_input_s = 0.025;
    let (reply, rx) = reload_reply();
    rig.ctl
        .send(Control::Apply {
            prepared: Box::new(prepared_with(Box::new(AlwaysLoad::AT_2_BAR), c2)),
            reply,
        })
        .await
        .unwrap();
    let changes = rx.await.unwrap().unwrap();
    assert!(
        changes[0].contains("timing.stale_input_s 0.03 -> 0.025"),
        "{changes:?}"
    );

    // Another interface: refused, the running configuration stays.
    let mut c3 = cfg.clone();
    c3.interfaces.gearbox = "can7".into();
    let (reply, rx) = reload_reply();
    rig.ctl
        .send(Control::Apply {
            prepared: Box::new(prepared_with(Box::new(AlwaysLoad::AT_2_BAR), c3)),
            reply,
        })
        .await
        .unwrap();
    let why = rx.await.unwrap().unwrap_err();
    assert!(
        matches!(
            why,
            ReloadError::Refused(ReloadRefused::NeedsRestart { .. })
        ),
        "{why:?}"
    );
    let why = Chain(&why).to_string();
    assert!(
        why.contains("interfaces") && why.contains("restart"),
        "{why}"
    );

    // SIGHUP path: the file is re-read. Invalid → refused naming the field.
    std::fs::write(
        &file,
        text.replace("stale_input_s = 0.030", "stale_input_s = -1"),
    )
    .unwrap();
    let (reply, rx) = reload_reply();
    rig.ctl.send(Control::Reload { reply }).await.unwrap();
    let why = rx.await.unwrap().unwrap_err();
    assert!(
        matches!(why, ReloadError::Load(DaemonError::ConfigInvalid { .. })),
        "{why:?}"
    );
    let why = Chain(&why).to_string();
    assert!(why.contains("timing.stale_input_s"), "{why}");
    // Valid again with another stats interval → applied (the controller is rebuilt from the files).
    std::fs::write(
        &file,
        text.replace("stats_interval_s = 10.0", "stats_interval_s = 5.0"),
    )
    .unwrap();
    let (reply, rx) = reload_reply();
    rig.ctl.send(Control::Reload { reply }).await.unwrap();
    let changes = rx.await.unwrap().unwrap();
    assert!(
        changes.iter().any(|c| c.contains("stats_interval_s")),
        "{changes:?}"
    );
    rig.until(ms(400)).await;
    let (summary, _) = rig.stop().await;
    assert_eq!(summary.reloads_applied, 2);
    assert_eq!(summary.reloads_refused, 2);
    // The loop kept cycling through all of it.
    let cmds = commands(&rig.gbx);
    assert!(cmds.len() >= 40, "{}", cmds.len());
    let _ = std::fs::remove_dir_all(&dir);
}
