//! The plant daemon's loop (`daemon::plant::cycle_loop::run`) over in-memory buses under paused tokio
//! time: frame periods on both buses, the scenario's end, shutdown, the recording, and a socket
//! failure survived with a reopen.
mod common;
use common::{buses, opener, repo};
use dogsync::daemon::config::{self, PlantConfig};
use dogsync::daemon::plant::cycle_loop::{self, Control, End, Options};
use dogsync_can::bus::{Bus, BusError, MemoryBus, Received};
use dogsync_can::candump::{self, ReadOptions};
use dogsync_can::frame::Frame;
use dogsync_can::logfmt::LogRecorder;
use dogsync_can::wire::{CsbCmd, Msg, Wire};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

fn plant_config() -> PlantConfig {
    config::load_with_env(&repo("config/plant.toml"), Default::default()).unwrap()
}

fn prepared(scenario: &str) -> cycle_loop::Prepared {
    cycle_loop::prepare(plant_config(), Some(&repo(scenario))).unwrap()
}

fn drain(b: &mut MemoryBus) -> Vec<Frame> {
    let mut v = Vec::new();
    while let Some(r) = b.try_recv().unwrap() {
        v.push(r.frame);
    }
    v
}

#[tokio::test(start_paused = true)]
async fn the_loop_runs_the_scenario_to_its_end_with_the_contract_periods() {
    let (v, g) = buses(16384);
    let (mut ov, mut og) = (v.endpoint(), g.endpoint());
    let (_tx, rx) = tokio::sync::mpsc::channel(1);
    let t0 = tokio::time::Instant::now();
    let r = cycle_loop::run(
        prepared("scenarios/launch_two_upshifts.toml"),
        opener(&v, &g),
        Options::default(),
        rx,
    )
    .await
    .unwrap();
    assert_eq!(r.end, End::ScenarioEnd);
    assert_eq!(r.run_s, 8.0, "paused time: exactly end_s");
    assert_eq!(t0.elapsed(), Duration::from_secs(8));
    let mut n: HashMap<(&str, u32), u32> = HashMap::new();
    let mut rxw = Wire::contract();
    for (bus, frames) in [("vcan0", drain(&mut ov)), ("vcan1", drain(&mut og))] {
        for f in frames {
            rxw.receive(&f)
                .unwrap_or_else(|e| panic!("{bus}: {e}: {f:?}"));
            *n.entry((bus, f.id())).or_default() += 1;
        }
    }
    // cycles at 0, 10, …, 7990 ms: 800; CCVS1 every 100 ms: 80; TC1 every 50 ms: 160
    assert_eq!(n[&("vcan1", 0x0CFF1080)], 800);
    assert_eq!(n[&("vcan1", 0x0CFF1180)], 800);
    assert_eq!(n[&("vcan0", 0x0CF00400)], 800);
    assert_eq!(n[&("vcan0", 0x18FEF100)], 80);
    assert_eq!(n[&("vcan0", 0x0C010305)], 160);
    assert_eq!(n.len(), 5, "nothing else, nothing on the wrong bus: {n:?}");
    // no gateway: the I/O unit never got the request
    let s = &r.summary;
    assert!(!s.engaged_all);
    assert_eq!(s.shifts.len(), 3, "one record per console request: {s:?}");
    for (r, g) in s.shifts.iter().zip([1, 3, 5]) {
        assert_eq!((r.requested, r.started, r.engaged), (g, false, false));
        let why = r.why.as_deref().unwrap();
        assert!(
            why.contains(&format!("never received the request for gear {g}")),
            "{why}"
        );
    }
    assert_eq!(
        s.counters.timeout_cycles, 800,
        "no command ever: safe throughout"
    );
}

#[tokio::test(start_paused = true)]
async fn shutdown_stops_the_loop_and_the_recording_holds_both_directions() {
    let (v, g) = buses(16384);
    let dir = std::env::temp_dir().join(format!("dogsync-plant-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("plant.log");
    let w = Arc::new(Mutex::new(
        LogRecorder::create(&path, Some(1 << 20)).unwrap(),
    ));
    // a gateway stand-in: forwards TC1 and answers each GBX_STATUS with a safe GW_CSB_CMD
    let mut gw_v = v.endpoint();
    let mut gw_g = g.endpoint();
    let gw = tokio::spawn(async move {
        let mut wire = Wire::contract();
        let mut sent = 0u32;
        loop {
            tokio::select! {
                r = gw_v.recv() => {
                    let f = r.unwrap().frame;
                    if wire.is_tc1(&f) { gw_g.send(&f).await.unwrap(); }
                }
                r = gw_g.recv() => {
                    let f = r.unwrap().frame;
                    if let Ok(Some(Msg::Status(_))) = wire.decode(&f) {
                        let c = wire.encode_cmd(0x03, &CsbCmd::SAFE).unwrap();
                        gw_g.send(&c).await.unwrap();
                        sent += 1;
                    }
                }
                _ = tokio::time::sleep(Duration::from_millis(200)) => return sent,
            }
        }
    });
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(1005)).await;
        tx.send(Control::Shutdown).await.unwrap();
    });
    let r = cycle_loop::run(
        prepared("scenarios/launch_two_upshifts.toml"),
        opener(&v, &g),
        Options {
            record: Some(w.clone()),
        },
        rx,
    )
    .await
    .unwrap();
    assert_eq!(r.end, End::Shutdown);
    assert!((r.run_s - 1.005).abs() < 1e-9, "{}", r.run_s);
    let answered = gw.await.unwrap();
    assert_eq!(
        answered, 101,
        "one command per GBX_STATUS, cycles 0 … 1000 ms"
    );
    let s = &r.summary;
    assert_eq!(s.counters.commands_accepted, 101);
    assert_eq!(s.counters.tc1_received, 21);
    assert_eq!(s.command_timeouts, 0);
    assert_eq!(s.rejected.total(), 0);
    assert!(s.shifts[0].started, "the forwarded TC1 started the launch");
    drop(w);
    let text = std::fs::read(&path).unwrap();
    let mut per: HashMap<(String, u32), u32> = HashMap::new();
    let mut last = Duration::ZERO;
    for rec in candump::Reader::new(&text[..], ReadOptions::default()) {
        let rec = rec.unwrap();
        let t = rec.t.unwrap();
        assert!(t >= last, "recording times never go back");
        last = t;
        *per.entry((rec.iface.as_str().to_string(), rec.frame.id()))
            .or_default() += 1;
    }
    assert_eq!(per[&("vcan1".into(), 0x0CFF1080)], 101, "sent GBX_SENSORS");
    assert_eq!(
        per[&("vcan1".into(), 0x0CFF2003)],
        101,
        "received GW_CSB_CMD"
    );
    assert_eq!(
        per[&("vcan1".into(), 0x0C010305)],
        21,
        "received forwarded TC1"
    );
    assert_eq!(per[&("vcan0".into(), 0x0C010305)], 21, "sent TC1");
    std::fs::remove_dir_all(&dir).ok();
}

/// A bus whose first `recv` fails (a socket error) and that can be counted when reopened.
struct Flaky {
    inner: MemoryBus,
    fail_at: Option<Duration>,
    start: tokio::time::Instant,
}

impl Bus for Flaky {
    async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.inner.send(frame).await
    }
    async fn recv(&mut self) -> Result<Received, BusError> {
        if let Some(at) = self.fail_at {
            let when = self.start + at;
            tokio::select! {
                r = self.inner.recv() => return r,
                _ = tokio::time::sleep_until(when) => {}
            }
            self.fail_at = None;
            return Err(BusError::Io {
                iface: "vcan1".into(),
                source: std::io::Error::from_raw_os_error(libc::ENETDOWN),
            });
        }
        self.inner.recv().await
    }
    fn name(&self) -> &str {
        self.inner.name()
    }
}

#[tokio::test(start_paused = true)]
async fn a_socket_failure_is_survived_and_the_socket_reopened() {
    let (v, g) = buses(16384);
    let mut og = g.endpoint();
    let start = tokio::time::Instant::now();
    let opened = Arc::new(Mutex::new(Vec::new()));
    let o2 = opened.clone();
    let open = move |iface: &str| {
        o2.lock().unwrap().push(iface.to_string());
        let first_gearbox =
            iface == "vcan1" && o2.lock().unwrap().iter().filter(|i| *i == "vcan1").count() == 1;
        let inner = if iface == "vcan0" {
            v.endpoint()
        } else {
            g.endpoint()
        };
        Ok(Flaky {
            inner,
            fail_at: first_gearbox.then_some(Duration::from_millis(500)),
            start,
        })
    };
    let (_tx, rx) = tokio::sync::mpsc::channel(1);
    let r = cycle_loop::run(
        prepared("scenarios/stale_sensors.toml"),
        open,
        Options::default(),
        rx,
    )
    .await
    .unwrap();
    assert_eq!(
        *opened.lock().unwrap(),
        ["vcan0", "vcan1", "vcan1"],
        "opened, failed at 0.5 s, reopened"
    );
    assert_eq!((r.bus_failures, r.bus_reopens), (1, 1));
    assert_eq!(r.end, End::ScenarioEnd);
    // 0.5 s … ≤ 0.6 s without the gearbox socket: those cycles' GBX frames were not sent
    let sensors = drain(&mut og)
        .iter()
        .filter(|f| f.id() == 0x0CFF1080)
        .count() as u64;
    // the failure at 0.5 s is taken before that instant's cycle; reopened 100 ms later, after the
    // 0.60 s cycle: the cycles 0.50 … 0.60 s could not send GBX_SENSORS/STATUS
    assert_eq!(r.send_errors, 2 * 11);
    assert_eq!(
        sensors,
        600 - 10 - r.send_errors / 2,
        "6 s of cycles, 0.1 s silenced by the scenario"
    );
}

#[tokio::test(start_paused = true)]
async fn a_bus_that_does_not_open_is_named_with_the_bus_error() {
    let open = |iface: &str| -> Result<MemoryBus, BusError> {
        Err(BusError::Io {
            iface: iface.into(),
            source: std::io::Error::from_raw_os_error(libc::ENODEV),
        })
    };
    let (_tx, rx) = tokio::sync::mpsc::channel(1);
    let e = cycle_loop::run(
        prepared("scenarios/launch_two_upshifts.toml"),
        open,
        Options::default(),
        rx,
    )
    .await
    .unwrap_err();
    assert!(e.causes_on_its_line());
    assert_eq!(e.to_string(), "CAN bus vcan0");
    let bus = std::error::Error::source(&e)
        .and_then(|c| c.downcast_ref::<BusError>())
        .expect("the bus error is the source");
    assert!(
        matches!(bus, BusError::Io { iface, .. } if iface == "vcan0"),
        "{bus:?}"
    );
    assert_eq!(
        dogsync_base::error::Chain(&e).to_string(),
        "CAN bus vcan0: CAN interface vcan0: No such device (os error 19)"
    );
}
