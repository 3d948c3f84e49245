//! The REAL gateway loop with the TC1 fast path (`daemon::gateway::tc1_path`: its own thread, blocking
//! ports) over in-memory buses, in real time (the thread cannot follow a paused tokio clock):
//! TC1 is forwarded once (by the thread, not a second time by the core), its counts are in the
//! run summary, `--record` holds the received TC1 and its forwarded copy, the kernel's receive-queue
//! drops its port reports are counted (not a failure), a failed fast-path port is a bus failure
//! (safe command at once, recovery after the reopen), and shutdown stops the thread.

mod common;
use common::{ms, repo, tc1, AlwaysLoad};
use dogsync::daemon::config::{load_with_env, GatewayConfig};
use dogsync::daemon::gateway::cycle_loop::{self, Control, Options, Prepared, Summary};
use dogsync::daemon::gateway::settings::Counters;
use dogsync::daemon::gateway::tc1_forward::Tc1Filter;
use dogsync::daemon::gateway::tc1_path::{MemoryPort, PortOpener, Tc1Port};
use dogsync::daemon::notify::Notifier;
use dogsync::daemon::side::Side;
use dogsync_can::bus::{Bus, BusError, MemoryBus, Received, VirtualBus};
use dogsync_can::candump::{self, ReadOptions};
use dogsync_can::frame::Frame;
use dogsync_can::logfmt::LogRecorder;
use dogsync_can::wire::{CsbCmd, GbxSensors, GbxStatus, Msg, Wire};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

fn prepared() -> Prepared {
    let cfg: GatewayConfig =
        load_with_env(&repo("config/gateway.toml"), Default::default()).unwrap();
    assert_ne!(cfg.interfaces.vehicle, cfg.interfaces.gearbox);
    Prepared {
        config: cfg,
        wire: Wire::contract(),
        controller: Box::new(AlwaysLoad::AT_2_BAR),
        lut_origin: "test".into(),
        stuck_detector: None,
    }
}

/// The I/O unit: valid GBX_SENSORS + GBX_STATUS (gear 3 requested) every 10 ms.
fn spawn_io(mut bus: MemoryBus) {
    tokio::spawn(async move {
        let mut w = Wire::contract();
        let mut tick = tokio::time::interval(ms(10));
        loop {
            tick.tick().await;
            let s = GbxSensors {
                input_rpm: Some(1200.0),
                output_rpm: Some(900.0),
                chamber_kpa: None,
                clutch_pct: Some(100.0),
            };
            bus.send(&w.encode_sensors(0x80, &s).unwrap())
                .await
                .unwrap();
            let st = GbxStatus {
                requested_gear: Some(3),
                current_gear: Some(0),
                shift_phase: Some(3),
                split_position: Some(-1.0),
                range_position: Some(-1.0),
                ..Default::default()
            };
            bus.send(&w.encode_status(0x80, &st).unwrap())
                .await
                .unwrap();
        }
    });
}

/// Asserts that `expected` drops are all there is besides the two-frame resyncs: a stall of the host
/// longer than the stale-input timeout makes the simulated gearbox feed (real time) silent, and the
/// first frame after a silence is refused by design. Those refusals stay rare against the accepted
/// sensor frames.
fn assert_other_drops(c: &Counters, expected: u64) {
    assert_eq!(
        c.drops.total() - c.drops.rx_counter_window,
        expected,
        "{:?}",
        c.drops
    );
    assert!(
        c.drops.rx_counter_window * 10 <= c.sensors_accepted,
        "resync refusals {} against {} accepted sensor frames",
        c.drops.rx_counter_window,
        c.sensors_accepted
    );
}

/// The main loop's bus: everything except the fast path's frames (what `dogsync gateway` does
/// with the inverted kernel filter).
struct Excluding {
    inner: MemoryBus,
    filter: Tc1Filter,
}

impl Bus for Excluding {
    async fn send(&mut self, f: &Frame) -> Result<(), BusError> {
        self.inner.send(f).await
    }
    async fn recv(&mut self) -> Result<Received, BusError> {
        loop {
            let r = self.inner.recv().await?;
            if !self.filter.matches(&r.frame) {
                return Ok(r);
            }
        }
    }
    fn name(&self) -> &str {
        self.inner.name()
    }
}

type Heard = Arc<Mutex<Vec<(Instant, Frame)>>>;

fn spawn_listener(mut bus: MemoryBus) -> Heard {
    let heard: Heard = Arc::default();
    let h = heard.clone();
    tokio::spawn(async move {
        while let Ok(Received { frame, .. }) = bus.recv().await {
            h.lock().unwrap().push((Instant::now(), frame));
        }
    });
    heard
}

/// A gearbox port that fails its `fail_at`-th send (and refuses one reopen attempt).
struct FailingSender {
    inner: MemoryPort,
    sends: Arc<AtomicU32>,
    fail_at: u32,
}

impl Tc1Port for FailingSender {
    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, BusError> {
        self.inner.recv(timeout)
    }
    fn send(&mut self, f: &Frame) -> Result<(), BusError> {
        if self.sends.fetch_add(1, Ordering::SeqCst) + 1 == self.fail_at {
            return Err(BusError::Io {
                iface: "vcan1".into(),
                source: std::io::Error::new(std::io::ErrorKind::NotConnected, "network is down"),
            });
        }
        self.inner.send(f)
    }
}

/// A vehicle port whose kernel reports `lost` dropped frames with the `at`-th frame received (as
/// `SocketCanPort` does from SO_RXQ_OVFL): the report first, the frame on the next read.
struct DropReporting {
    inner: MemoryPort,
    seen: u32,
    at: u32,
    lost: u64,
    pending: Option<Frame>,
}

impl Tc1Port for DropReporting {
    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, BusError> {
        if let Some(f) = self.pending.take() {
            return Ok(Some(f));
        }
        let r = self.inner.recv(timeout)?;
        if let Some(f) = r {
            self.seen += 1;
            if self.seen == self.at {
                self.pending = Some(f);
                return Err(BusError::QueueOverflow {
                    iface: "vcan0".into(),
                    lost: self.lost,
                });
            }
        }
        Ok(r)
    }
    fn send(&mut self, f: &Frame) -> Result<(), BusError> {
        self.inner.send(f)
    }
}

struct Rig {
    vcan0: VirtualBus,
    gbx: Heard,
    ctl: mpsc::Sender<Control>,
    gw: tokio::task::JoinHandle<Summary>,
    vehicle_opens: Arc<AtomicU32>,
    gearbox_opens: Arc<AtomicU32>,
}

/// Gateway with the fast path; the gearbox port fails its `fail_at`-th send (0: never); with
/// `drops` = (at, lost) the vehicle port reports `lost` kernel queue drops with its `at`-th frame.
fn start(record: Option<Arc<Mutex<LogRecorder>>>, fail_at: u32, drops: Option<(u32, u64)>) -> Rig {
    let vcan0 = VirtualBus::new("vcan0", 4096);
    let vcan1 = VirtualBus::new("vcan1", 4096);
    let gbx = spawn_listener(vcan1.endpoint());
    spawn_io(vcan1.endpoint());
    let (v, g) = (vcan0.clone(), vcan1.clone());
    let filter = Tc1Filter::from_codec(&Wire::contract().codec).unwrap();
    let open = move |iface: &str| -> Result<Excluding, BusError> {
        let inner = match iface {
            "vcan0" => v.endpoint(),
            "vcan1" => g.endpoint(),
            other => return Err(BusError::Closed(other.into())),
        };
        Ok(Excluding { inner, filter })
    };
    let (v, g) = (vcan0.clone(), vcan1.clone());
    let vehicle_opens = Arc::new(AtomicU32::new(0));
    let gearbox_opens = Arc::new(AtomicU32::new(0));
    let (vo, go) = (vehicle_opens.clone(), gearbox_opens.clone());
    let sends = Arc::new(AtomicU32::new(0));
    let refused = Arc::new(AtomicBool::new(false));
    let ports: PortOpener = Box::new(move |side: Side, f: Tc1Filter| {
        let p: Box<dyn Tc1Port> = match side {
            Side::Vehicle => {
                vo.fetch_add(1, Ordering::SeqCst);
                let inner = MemoryPort::receiver(v.endpoint(), f);
                match drops {
                    Some((at, lost)) => Box::new(DropReporting {
                        inner,
                        seen: 0,
                        at,
                        lost,
                        pending: None,
                    }),
                    None => Box::new(inner),
                }
            }
            Side::Gearbox => {
                let n = go.fetch_add(1, Ordering::SeqCst);
                // The first reopen attempt after the failure is refused (interface still down).
                if n == 1 && !refused.swap(true, Ordering::SeqCst) {
                    go.fetch_sub(1, Ordering::SeqCst);
                    return Err(BusError::Closed("vcan1".into()));
                }
                Box::new(FailingSender {
                    inner: MemoryPort::sender(g.endpoint()),
                    sends: sends.clone(),
                    fail_at,
                })
            }
        };
        Ok(p)
    });
    let (ctl, rx) = mpsc::channel(4);
    let opts = Options {
        config_path: None,
        record,
        notifier: Notifier::from_env(),
        rx_arrival: false,
    };
    let gw = tokio::spawn(async move {
        cycle_loop::run_with_tc1_path(prepared(), open, opts, rx, Some(ports))
            .await
            .unwrap()
    });
    Rig {
        vcan0,
        gbx,
        ctl,
        gw,
        vehicle_opens,
        gearbox_opens,
    }
}

/// Send `n` console TC1 frames and `foreign` from SA 0x21, every 30 ms (faster than the
/// contract's 50 ms, inside the forwarding rate limit of one per 25 ms), from a console endpoint.
async fn console(bus: &VirtualBus, n: usize, foreign: usize) -> Vec<Frame> {
    let mut ep = bus.endpoint();
    let mut sent = Vec::new();
    let mut nf = 0;
    for k in 0..n + foreign {
        let f = if k % 5 == 4 && nf < foreign {
            nf += 1;
            tc1(0x21, 4)
        } else {
            tc1(0x05, (k % 7) as i16 + 1)
        };
        ep.send(&f).await.unwrap();
        sent.push(f);
        tokio::time::sleep(ms(30)).await;
    }
    sent
}

async fn stop(r: Rig) -> (Summary, Duration) {
    let t = Instant::now();
    r.ctl.send(Control::Shutdown).await.unwrap();
    let s = r.gw.await.unwrap();
    (s, t.elapsed())
}

fn is_tc1(f: &Frame) -> bool {
    matches!(Wire::contract().decode(f), Ok(Some(Msg::Tc1(_))))
}

fn commands(h: &Heard) -> Vec<(Instant, CsbCmd)> {
    h.lock()
        .unwrap()
        .iter()
        .filter_map(|(t, f)| match Wire::contract().decode(f) {
            Ok(Some(Msg::Cmd(c))) => Some((*t, c)),
            _ => None,
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tc1_is_forwarded_once_by_the_fast_path_counted_and_recorded() {
    let dir = std::env::temp_dir().join(format!("dogsync-tc1-path-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("gw.log");
    let w = Arc::new(Mutex::new(LogRecorder::create(&path, None).unwrap()));
    let r = start(Some(w), 0, None);
    tokio::time::sleep(ms(100)).await;
    let sent = console(&r.vcan0, 60, 8).await;
    tokio::time::sleep(ms(100)).await;
    let gbx = r.gbx.clone();
    let (opens_v, opens_g) = (
        r.vehicle_opens.load(Ordering::SeqCst),
        r.gearbox_opens.load(Ordering::SeqCst),
    );
    let (s, took) = stop(r).await;
    assert_eq!((opens_v, opens_g), (1, 1), "each port opened once");
    let mine: Vec<Frame> = sent
        .iter()
        .copied()
        .filter(|f| f.id() & 0xFF == 0x05)
        .collect();
    let foreign = sent.len() - mine.len();
    assert_eq!((mine.len(), foreign), (60, 8));
    // Forwarded once each, unchanged, in order (a second copy from the core would double them).
    let fwd: Vec<Frame> = gbx
        .lock()
        .unwrap()
        .iter()
        .map(|x| x.1)
        .filter(is_tc1)
        .collect();
    assert_eq!(fwd, mine);
    let c = &s.counters;
    assert_eq!(c.tc1_forwarded, 60, "{c:?}");
    assert_eq!(c.drops.tc1_foreign_source, 8, "{c:?}");
    assert_other_drops(c, 8);
    assert_eq!(s.bus_failures, 0);
    assert_eq!(s.record_write_errors, 0);
    // The loop ran and commanded (no double counting of the TC1 frames as core input).
    assert!(c.cycles > 20 && c.sensors_accepted > 20, "{c:?}");
    assert!(c.rx_frames >= 68 + c.sensors_accepted, "{c:?}");
    // Shutdown stopped the thread promptly (its reads time out every 10 ms).
    assert!(took < Duration::from_millis(500), "shutdown took {took:?}");

    // The recording: every TC1 received on vcan0 once, every forwarded copy on vcan1 once,
    // the copy stamped no earlier than its original.
    let rec: Vec<(Duration, String, Frame)> = candump::open(
        &path,
        ReadOptions {
            strict: true,
            ..Default::default()
        },
    )
    .unwrap()
    .map(|r| {
        let r = r.unwrap();
        (r.t.unwrap(), r.iface.as_str().to_string(), r.frame)
    })
    .collect();
    let on = |i: &str| -> Vec<(Duration, Frame)> {
        rec.iter()
            .filter(|(_, x, f)| x == i && is_tc1(f))
            .map(|(t, _, f)| (*t, *f))
            .collect()
    };
    let (rx, tx) = (on("vcan0"), on("vcan1"));
    assert_eq!(rx.iter().map(|x| x.1).collect::<Vec<_>>(), sent);
    assert_eq!(tx.iter().map(|x| x.1).collect::<Vec<_>>(), mine);
    let rx_mine: Vec<_> = rx.iter().filter(|x| x.1.id() & 0xFF == 0x05).collect();
    for (a, b) in rx_mine.iter().zip(&tx) {
        assert!(
            b.0 >= a.0,
            "copy at {:?} before its original at {:?}",
            b.0,
            a.0
        );
        assert!(
            b.0 - a.0 < ms(50),
            "copy {:?} after its original",
            b.0 - a.0
        );
    }
    // The main loop's frames are recorded too (the same writer).
    assert!(rec
        .iter()
        .any(|(_, i, f)| i == "vcan1" && f.id() & 0xFF == 0x03));
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kernel_queue_drops_of_the_fast_path_are_counted_and_the_frame_they_came_with_forwarded() {
    let r = start(None, 0, Some((10, 7)));
    tokio::time::sleep(ms(100)).await;
    let sent = console(&r.vcan0, 30, 0).await;
    tokio::time::sleep(ms(100)).await;
    let gbx = r.gbx.clone();
    let opens = (
        r.vehicle_opens.load(Ordering::SeqCst),
        r.gearbox_opens.load(Ordering::SeqCst),
    );
    let (s, _) = stop(r).await;
    let c = &s.counters;
    assert_eq!(c.drops.rx_queue_overflow, 7, "{:?}", c.drops);
    assert_other_drops(c, 7);
    // not a failure: no reopen, no safe state for it, and the 10th frame was forwarded too
    assert_eq!((opens, s.bus_failures), ((1, 1), 0));
    assert_eq!(c.tc1_forwarded, 30, "{c:?}");
    let fwd: Vec<Frame> = gbx
        .lock()
        .unwrap()
        .iter()
        .map(|x| x.1)
        .filter(is_tc1)
        .collect();
    assert_eq!(fwd, sent);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failed_fast_path_port_is_a_bus_failure_safe_at_once_then_recovers() {
    let r = start(None, 10, None);
    tokio::time::sleep(ms(150)).await;
    let sent = console(&r.vcan0, 80, 0).await;
    tokio::time::sleep(ms(100)).await;
    let gbx = r.gbx.clone();
    let opens_g = r.gearbox_opens.load(Ordering::SeqCst);
    let (s, _) = stop(r).await;
    assert_eq!(sent.len(), 80);
    // The 10th send failed: one bus failure, reopened after one refused attempt 100 ms later.
    assert_eq!(s.bus_failures, 1, "{s:?}");
    assert_eq!(s.bus_reopens, 1, "{s:?}");
    assert_eq!(opens_g, 2);
    let c = &s.counters;
    assert_eq!(c.tc1_forwarded, 80, "every frame passed the forwarder");
    // Every frame is either on the gearbox bus or counted as a failed send (the failing one and
    // those decided while the port was down, ~100 ms at 30 ms); none is lost silently.
    let fwd: Vec<Frame> = gbx
        .lock()
        .unwrap()
        .iter()
        .map(|x| x.1)
        .filter(is_tc1)
        .collect();
    assert!(c.drops.tx_send_failed >= 2, "{:?}", c.drops);
    assert_eq!(
        fwd.len() as u64 + c.drops.tx_send_failed,
        80,
        "{:?}",
        c.drops
    );
    assert_eq!(&fwd[..9], &sent[..9]);
    assert!(
        fwd.len() > 9 + 10,
        "forwarding resumed after the reopen: {}",
        fwd.len()
    );
    assert_eq!(fwd.last(), sent.last());
    // The failure commanded the safe state at once, and the loop left it after the reopen.
    assert!(c.safe_entries >= 1, "{c:?}");
    let cmds = commands(&gbx);
    let loading = cmds
        .iter()
        .position(|(_, c)| !c.is_safe())
        .expect("loading once the inputs arrived");
    let first_safe = loading
        + cmds[loading..]
            .iter()
            .position(|(_, c)| c.is_safe())
            .expect("a safe command after the failure");
    assert!(
        cmds[first_safe..].iter().any(|(_, c)| !c.is_safe()),
        "left the safe state after the reopen"
    );
}
