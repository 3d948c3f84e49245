//! The gateway daemon's async shell: the cycle loop around [`GatewayCore`] over any [`Bus`].
//!
//! One loop, whatever the bus is (SocketCAN in production, `VirtualBus` endpoints in the tests):
//! a `tokio::time::interval` of `timing.cycle_s` with [`MissedTickBehavior::Skip`] (a late cycle
//! does not cause a burst of catch-up cycles with the same inputs; the grid stays fixed and the
//! missed cycle counts as an overrun), received frames handed to the core as they arrive, and a
//! control channel ([`Control`]) for shutdown and configuration reload (the CLI maps
//! SIGTERM/SIGINT/SIGHUP onto it; tests send on it directly).
//!
//! Time: the core's `now` is the time since the loop started (tokio clock, truncated to whole
//! microseconds, so a `#[tokio::test(start_paused = true)]` run is exact). A recording (`--record`)
//! stamps every frame with the start instant's wall-clock time plus that same `now`, so an offline
//! replay of the recording feeds the core the very times the live loop used.
//!
//! A socket error marks its bus failed: the core commands exhaust + enable off at once (sent on
//! whatever bus still works), and the socket is reopened every `REOPEN_INTERVAL` until it works.

use dogsync_base::error::Chain;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{mpsc, oneshot};
use tokio::time::{Instant, MissedTickBehavior};

use dogsync_can::bus::{now_since_epoch, Bus, BusError, Received, Recorder, RxFilter};
use dogsync_can::frame::Frame;
use dogsync_can::logfmt::LogRecorder;
use dogsync_can::Codec;
use dogsync_physics::params::{Params, Rig};
use dogsync_sync::lut::Lut;
use dogsync_sync::Controller;

use crate::daemon::clock::Clock;
use crate::daemon::config::GatewayConfig;
use crate::daemon::cycle_stats::{CycleReport, CycleStats};
use crate::daemon::gateway::core::{reload_plan, Event, GatewayCore};
use crate::daemon::gateway::settings::{CoreSettings, Counters, REOPEN_INTERVAL};
use crate::daemon::gateway::tc1_forward::Tc1Forwarder;
use crate::daemon::gateway::tc1_path::{PortOpener, Tc1Event, Tc1Path, Tc1Record};
use crate::daemon::notify::Notifier;
use crate::daemon::side::{Outbox, Side};
use crate::daemon::DaemonError;
use dogsync_can::health::Transition;
use dogsync_can::wire::Wire;

/// Most frames taken from one bus before a cycle (frames queued during a stall of this process).
pub(crate) const DRAIN_MAX: usize = 256;
/// Longest time the shutdown waits for one safe frame to be queued.
pub(crate) const SHUTDOWN_SEND_TIMEOUT: Duration = Duration::from_millis(20);

/// Everything the core needs, loaded from a configuration (off the cycle loop: loading the
/// look-up table may take a while).
pub struct Prepared {
    /// The configuration it was loaded from.
    pub config: GatewayConfig,
    /// The CAN contract (DBC codec and message layout) of the configuration's DBC files.
    pub wire: Wire,
    /// The synchronizer the configuration selects (`controller.algorithm`).
    pub controller: Box<dyn Controller>,
    /// Where the look-up table came from (file path or "generated in memory").
    pub lut_origin: String,
    /// Stuck input-shaft sensor detector from the gearbox parameters (`None`: not judged).
    pub stuck_detector: Option<dogsync_sync::stuck::StuckSensorDetector>,
}

/// Load the DBC files (with the configured source-address pins), the gearbox parameters and the
/// look-up table (the configured file, else `<parameters dir>/lut/gearbox-<hash>.json`, else
/// generated in memory), and build the configured synchronizer (`[controller]`).
pub fn prepare(config: GatewayConfig) -> Result<Prepared, DaemonError> {
    let f = &config.files;
    let mut codec = Codec::from_files(&[&f.vehicle_dbc, &f.gearbox_dbc]).map_err(|source| {
        DaemonError::Dbc {
            daemon: "gateway",
            source,
        }
    })?;
    let j = &config.j1939;
    let pins: [(&[&'static str], Option<u8>, &'static str); 3] = [
        (&["EEC1", "CCVS1"], j.engine_sa, "j1939.engine_sa"),
        (&["TC1"], j.shift_console_sa, "j1939.shift_console_sa"),
        (
            &["GBX_SENSORS", "GBX_STATUS"],
            j.io_unit_sa,
            "j1939.io_unit_sa",
        ),
    ];
    for (msgs, sa, key) in pins {
        if let Some(sa) = sa {
            for m in msgs {
                codec
                    .pin_source(m, sa)
                    .map_err(|source| DaemonError::PinSource {
                        key,
                        message: m,
                        source,
                    })?;
            }
        }
    }
    let wire = Wire::new(codec)?;
    let params = Params::load(&f.gearbox_params).map_err(|source| DaemonError::Params {
        daemon: "gateway",
        path: f.gearbox_params.clone(),
        source,
    })?;
    let (lut, lut_origin) = load_lut(
        &params,
        f.lookup_table.as_deref(),
        &f.gearbox_params,
        config.controller.rig,
    )?;
    let ctl = &config.controller;
    let controller: Box<dyn Controller> =
        dogsync_sync::baselines::by_name(&ctl.algorithm, &params, &lut, ctl.rig)
            .map_err(DaemonError::Synchronizer)?
            .ok_or_else(|| DaemonError::Algorithm {
                name: ctl.algorithm.clone(),
            })?;
    let stuck_detector = dogsync_sync::stuck::StuckSensorDetector::new(
        &params,
        dogsync_sync::stuck::StuckConfig::default(),
    )
    .map_err(DaemonError::StuckDetector)?;
    Ok(Prepared {
        config,
        wire,
        controller,
        lut_origin,
        stuck_detector: Some(stuck_detector),
    })
}

fn load_lut(
    params: &Params,
    file: Option<&Path>,
    params_file: &Path,
    rig: Rig,
) -> Result<(Lut, String), DaemonError> {
    let setup = |p: &Path, source| DaemonError::Lut {
        path: p.to_path_buf(),
        source,
    };
    if let Some(p) = file {
        return Lut::load(p, params)
            .map(|l| (l, p.display().to_string()))
            .map_err(|e| setup(p, e));
    }
    let dir = params_file
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .join("lut");
    let path = dogsync_sync::lut::default_path(&dir, params);
    if path.exists() {
        return Lut::load(&path, params)
            .map(|l| (l, path.display().to_string()))
            .map_err(|e| setup(&path, e));
    }
    tracing::info!(path = %path.display(), "No look-up table for these parameters; generating it in memory.");
    let s = dogsync_sync::curves::CurveSettings::thesis(params);
    let lut = dogsync_sync::curves::generate(params, &[rig], &s, &|_, _| {})
        .map_err(DaemonError::LutGenerate)?;
    Ok((lut, "generated in memory".into()))
}

/// Everything the gateway does at start-up before it opens a bus: prepare the configuration (DBC
/// files, source pins, parameters, look-up table, controller) and build its core with the TX gate and
/// the address claimer. `dogsync validate` runs this, so a configuration it accepts is one the gateway
/// starts with.
pub fn check(config: GatewayConfig) -> Result<(), DaemonError> {
    let prepared = prepare(config)?;
    let settings = CoreSettings::from_config(&prepared.config);
    GatewayCore::new(settings, prepared.wire, prepared.controller)?;
    Ok(())
}

/// Load a configuration file and prepare it.
pub(crate) fn prepare_file(path: &Path) -> Result<Prepared, DaemonError> {
    prepare(crate::daemon::config::load(path)?)
}

/// Answer to a reload: the list of changes applied, or why it was refused.
pub(crate) type Reply = oneshot::Sender<Result<Vec<String>, ReloadError>>;

/// Why the running loop refused a reload (the running configuration stays). Printed with its
/// causes on one line ([`dogsync_base::error::Chain`]), as the log line gives it.
#[derive(Debug, thiserror::Error)]
pub enum ReloadError {
    /// A reload was asked for while the previous one was still being loaded.
    #[error("a reload is already in progress")]
    InProgress,
    /// SIGHUP reached a gateway that was given its configuration directly, not as a file.
    #[error("the gateway was started without a configuration file")]
    NoConfigFile,
    /// The configuration file could not be read, parsed, validated or prepared.
    #[error(transparent)]
    Load(DaemonError),
    /// The task that loads the configuration file ended without an answer.
    #[error("loading the configuration failed")]
    Loader(#[source] tokio::task::JoinError),
    /// The new configuration differs in what only takes effect at start-up, or cannot be
    /// applied now.
    #[error(transparent)]
    Refused(#[from] super::core::ReloadRefused),
}

/// Commands to the running loop.
pub enum Control {
    /// Send the safe frames and return (SIGTERM, SIGINT).
    Shutdown,
    /// Re-read the configuration file the loop was started with (SIGHUP).
    Reload {
        /// Where the answer goes (None: nobody waits for it).
        reply: Option<Reply>,
    },
    /// Apply an already prepared configuration (tests, or a caller that loads it itself).
    Apply {
        /// The configuration to apply.
        prepared: Box<Prepared>,
        /// Where the answer goes (None: nobody waits for it).
        reply: Option<Reply>,
    },
}

/// Options of one run.
pub struct Options {
    /// The configuration file, re-read on [`Control::Reload`].
    pub config_path: Option<PathBuf>,
    /// Record both buses' received and sent frames (candump `-l` form).
    pub record: Option<Arc<Mutex<LogRecorder>>>,
    /// Readiness, status and watchdog notification to systemd.
    pub notifier: Notifier,
    /// Date each received frame by its arrival (the bus timestamp: the kernel's receive time on
    /// SocketCAN) instead of the moment the loop reads it: a frame that waited in the socket queue
    /// while this process stalled keeps its age, so old sensors are never taken as fresh. Off for
    /// buses whose timestamps are not arrival times (in-memory test buses under paused time).
    pub rx_arrival: bool,
}

/// Core time of a frame's arrival: the loop's `now` less the time the frame waited (wall clock
/// now − the bus's wall-clock stamp, whole µs), however long that was — a frame that waited long
/// is old, never dated "now". Both readings are taken after the wait, so a step of the wall clock
/// before the frame arrived does not change the age. `None`: it arrived before the loop started
/// (not a frame of this run; dropped and counted). A stamp in the future (the wall clock stepped
/// back while the frame waited; its age is unknown) gives `now`.
pub fn arrival(now: Duration, wall_now: Duration, stamp: Duration) -> Option<Duration> {
    match wall_now.checked_sub(stamp) {
        Some(age) => now.checked_sub(Duration::from_micros(age.as_micros() as u64)),
        None => Some(now),
    }
}

/// What a run did, logged at exit and returned.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    /// Time the loop ran (s).
    pub run_s: f64,
    /// The synchronizer that ran at the end (`controller.algorithm`; a reload may change it).
    pub controller: &'static str,
    /// The core's counters at the end.
    pub counters: Counters,
    /// Cycle statistics over the whole run.
    pub cycle: CycleReport,
    /// Reloads applied.
    pub reloads_applied: u64,
    /// Reloads refused (the configuration invalid or a change a reload cannot make).
    pub reloads_refused: u64,
    /// Times a bus's socket failed (each one commands the safe state and is reopened).
    pub bus_failures: u64,
    /// Times a failed socket was reopened.
    pub bus_reopens: u64,
    /// Frames the recording could not write.
    pub record_write_errors: u64,
}

/// A bus, recorded or not.
enum Endpoint<B> {
    Plain(B),
    Recorded(Recorder<B>),
}

impl<B: Bus> Bus for Endpoint<B> {
    async fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        match self {
            Endpoint::Plain(b) => b.send(frame).await,
            Endpoint::Recorded(b) => b.send(frame).await,
        }
    }
    async fn recv(&mut self) -> Result<Received, BusError> {
        match self {
            Endpoint::Plain(b) => b.recv().await,
            Endpoint::Recorded(b) => b.recv().await,
        }
    }
    fn name(&self) -> &str {
        match self {
            Endpoint::Plain(b) => b.name(),
            Endpoint::Recorded(b) => b.name(),
        }
    }
}

impl<B: Bus> Endpoint<B> {
    fn write_errors(&self) -> u64 {
        match self {
            Endpoint::Plain(_) => 0,
            Endpoint::Recorded(r) => r.write_errors(),
        }
    }
}

/// One interface: its bus (None while failed) and the sides it serves.
struct Slot<B> {
    iface: String,
    bus: Option<Endpoint<B>>,
    sides: &'static [Side],
    /// Reopen attempts in the current outage (logged once).
    attempts: u64,
}

enum Ev {
    Control(Option<Control>),
    Tick,
    /// The latest valid GBX_SENSORS just became stale (`GatewayCore::stale_deadline`).
    StaleDeadline,
    Rx(usize, Result<Received, BusError>),
    Reopen,
    Reloaded(Result<Result<Prepared, DaemonError>, tokio::task::JoinError>),
    Tc1(Tc1Event),
}

async fn next_tc1(p: &mut Option<Tc1Path>) -> Tc1Event {
    match p {
        Some(p) => p.next_event().await,
        None => std::future::pending().await,
    }
}

async fn recv_slot<B: Bus>(b: &mut Option<Endpoint<B>>) -> Result<Received, BusError> {
    match b {
        Some(b) => b.recv().await,
        None => std::future::pending().await,
    }
}

struct Loop<B, F> {
    core: GatewayCore,
    running: GatewayConfig,
    slots: Vec<Slot<B>>,
    open: F,
    clock: Clock,
    record: Option<Arc<Mutex<LogRecorder>>>,
    notifier: Notifier,
    rx_arrival: bool,
    out: Outbox,
    stats: CycleStats,
    total: CycleStats,
    last_tick: Option<Instant>,
    last_stats: Duration,
    last_counters: Counters,
    ready: bool,
    reloads_applied: u64,
    reloads_refused: u64,
    bus_failures: u64,
    bus_reopens: u64,
    record_write_errors: u64,
    /// The TC1 fast path, if it runs, and which of its ports are failed.
    tc1: Option<Tc1Path>,
    tc1_down: [bool; 2],
    /// Receive filters of the vehicle-bus socket ([`GatewayCore::vehicle_rx_filters`]; empty
    /// when recording).
    vehicle_filters: Vec<RxFilter>,
}

/// Run the gateway until [`Control::Shutdown`] (or the control channel closes). `open(iface)`
/// opens one interface; it is called once per distinct interface at the start and again to reopen
/// a failed one. Returns the run's summary after the safe frames were sent.
pub async fn run<B, F>(
    prepared: Prepared,
    open: F,
    opts: Options,
    control: mpsc::Receiver<Control>,
) -> Result<Summary, DaemonError>
where
    B: Bus,
    F: FnMut(&str) -> Result<B, BusError>,
{
    run_with_tc1_path(prepared, open, opts, control, None).await
}

/// [`run`] with the TC1 fast path (`daemon::gateway::tc1_path`) when `tc1` opens its ports and vehicle and
/// gearbox are different interfaces: TC1 is then forwarded on its own thread (the core ignores the
/// vehicle bus's TC1-PGN frames; `open` should leave them out of the main vehicle socket with the
/// inverted kernel filter), its counts are added to the core's, its port failures are bus failures.
pub async fn run_with_tc1_path<B, F>(
    prepared: Prepared,
    mut open: F,
    opts: Options,
    mut control: mpsc::Receiver<Control>,
    tc1: Option<PortOpener>,
) -> Result<Summary, DaemonError>
where
    B: Bus,
    F: FnMut(&str) -> Result<B, BusError>,
{
    let cfg = prepared.config.clone();
    let mut settings = CoreSettings::from_config(&cfg);
    let tc1 = tc1.filter(|_| !settings.same_bus);
    settings.forward_tc1 = tc1.is_none();
    let tc1_wire = prepared.wire.clone();
    let controller_name = prepared.controller.name();
    let mut core = GatewayCore::new(settings.clone(), prepared.wire, prepared.controller)?;
    if let Some(d) = prepared.stuck_detector {
        core = core.with_stuck_detector(d);
    }
    let clock = Clock::start();
    let names: Vec<(String, &'static [Side])> = if settings.same_bus {
        vec![(
            cfg.interfaces.vehicle.clone(),
            &[Side::Vehicle, Side::Gearbox],
        )]
    } else {
        vec![
            (cfg.interfaces.vehicle.clone(), &[Side::Vehicle]),
            (cfg.interfaces.gearbox.clone(), &[Side::Gearbox]),
        ]
    };
    // the vehicle bus filtered to what the core reads there, unless the recording should hold
    // all of its traffic
    let vehicle_filters = match opts.record {
        None => core.vehicle_rx_filters(),
        Some(_) => Vec::new(),
    };
    let mut slots = Vec::new();
    for (iface, sides) in names {
        let mut b = open(&iface).map_err(|e| DaemonError::Bus {
            iface: iface.clone(),
            source: e,
        })?;
        filter_vehicle(&mut b, sides, &vehicle_filters);
        let bus = Some(wrap(b, &iface, &opts.record, clock));
        slots.push(Slot {
            iface,
            bus,
            sides,
            attempts: 0,
        });
    }
    let tc1 = match tc1 {
        Some(open_port) => {
            let fw = Tc1Forwarder::new(&settings, tc1_wire, core.tc1_destination())
                .map_err(DaemonError::Tc1FastPath)?;
            let record = opts.record.as_ref().map(|w| Tc1Record {
                writer: w.clone(),
                vehicle: cfg.interfaces.vehicle.clone(),
                gearbox: cfg.interfaces.gearbox.clone(),
            });
            Some(Tc1Path::spawn(fw, open_port, clock, record)?)
        }
        None => None,
    };
    tracing::info!(
        vehicle = %cfg.interfaces.vehicle,
        gearbox = %cfg.interfaces.gearbox,
        tc1_fast_path = tc1.is_some(),
        controller = controller_name,
        lut = %prepared.lut_origin,
        cycle_s = cfg.timing.cycle_s,
        stale_input_s = cfg.timing.stale_input_s,
        recording = opts.record.is_some(),
        vehicle_rx_filters = vehicle_filters.len(),
        "Gateway started; claiming the J1939 address."
    );
    let mut l = Loop {
        core,
        running: cfg.clone(),
        slots,
        open,
        clock,
        record: opts.record,
        notifier: opts.notifier,
        rx_arrival: opts.rx_arrival,
        out: Outbox::with_capacity(32),
        stats: CycleStats::new(cfg.timing.cycle_s),
        total: CycleStats::new(cfg.timing.cycle_s),
        last_tick: None,
        last_stats: Duration::ZERO,
        last_counters: Counters::default(),
        ready: false,
        reloads_applied: 0,
        reloads_refused: 0,
        bus_failures: 0,
        bus_reopens: 0,
        record_write_errors: 0,
        tc1,
        tc1_down: [false; 2],
        vehicle_filters,
    };
    let now = l.clock.now();
    l.core.start(now, &mut l.out);
    l.flush_out().await;

    let cycle = Duration::from_secs_f64(cfg.timing.cycle_s);
    let mut tick = tokio::time::interval_at(l.clock.started(), cycle);
    tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut reopen = tokio::time::interval(REOPEN_INTERVAL);
    reopen.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let config_path = opts.config_path;
    let mut reload_task: Option<(
        tokio::task::JoinHandle<Result<Prepared, DaemonError>>,
        Option<Reply>,
    )> = None;

    let far = l.clock.started() + Duration::from_secs(86_400 * 365);
    loop {
        let any_failed = l.slots.iter().any(|s| s.bus.is_none());
        // the stale deadline, and the address claim's delayed answer (J1939-81)
        let stale_at = [l.core.stale_deadline(), l.core.claim_due()]
            .into_iter()
            .flatten()
            .min()
            .map(|d| l.clock.started() + d);
        let ev = {
            let (a, b) = l.slots.split_at_mut(1);
            let b0 = &mut a[0].bus;
            let mut none = None;
            let b1: &mut Option<Endpoint<B>> = match b.first_mut() {
                Some(s) => &mut s.bus,
                None => &mut none,
            };
            tokio::select! {
                biased;
                c = control.recv() => Ev::Control(c),
                r = async { (&mut reload_task.as_mut().expect("guarded").0).await }, if reload_task.is_some() => Ev::Reloaded(r),
                _ = tick.tick() => Ev::Tick,
                _ = tokio::time::sleep_until(stale_at.unwrap_or(far)), if stale_at.is_some() => Ev::StaleDeadline,
                r = recv_slot(b0) => Ev::Rx(0, r),
                r = recv_slot(b1) => Ev::Rx(1, r),
                _ = reopen.tick(), if any_failed => Ev::Reopen,
                e = next_tc1(&mut l.tc1) => Ev::Tc1(e),
            }
        };
        match ev {
            Ev::Control(None) | Ev::Control(Some(Control::Shutdown)) => break,
            Ev::Control(Some(Control::Reload { reply })) => match &config_path {
                Some(p) => {
                    if reload_task.is_some() {
                        let why = ReloadError::InProgress;
                        tracing::warn!(reason = %Chain(&why), "Refused the configuration reload; keeping the running configuration.");
                        l.reloads_refused += 1;
                        if let Some(r) = reply {
                            let _ = r.send(Err(why));
                        }
                    } else {
                        l.notifier.reloading();
                        tracing::info!(config = %p.display(), "Reloading the configuration.");
                        let p = p.clone();
                        let h = tokio::task::spawn_blocking(move || prepare_file(&p));
                        reload_task = Some((h, reply));
                    }
                }
                None => {
                    l.refuse(reply, ReloadError::NoConfigFile);
                }
            },
            Ev::Control(Some(Control::Apply { prepared, reply })) => {
                l.notifier.reloading();
                l.apply(*prepared, reply);
            }
            Ev::Reloaded(r) => {
                let reply = reload_task.take().and_then(|(_, r)| r);
                match r {
                    Ok(Ok(p)) => l.apply(p, reply),
                    Ok(Err(e)) => l.refuse(reply, ReloadError::Load(e)),
                    Err(e) => l.refuse(reply, ReloadError::Loader(e)),
                }
            }
            Ev::Tick => {
                // Frames already queued are taken before the due cycle: after a stall of this
                // process, sensors that arrived in time are not judged stale.
                l.drain_rx().await;
                l.on_tick().await
            }
            Ev::StaleDeadline => {
                l.drain_rx().await;
                let now = l.clock.now();
                l.core.check_stale(now, &mut l.out);
                l.core.poll_claim(now, &mut l.out);
                if !l.out.is_empty() {
                    l.flush_out().await;
                }
            }
            Ev::Rx(i, r) => l.on_rx(i, r).await,
            Ev::Reopen => l.reopen().await,
            Ev::Tc1(e) => l.on_tc1_event(e).await,
        }
    }
    Ok(l.shutdown().await)
}

/// Set the vehicle bus's receive filters on a socket that carries only the vehicle side. A bus
/// that refuses them delivers everything (the core judges every frame anyway).
fn filter_vehicle<B: Bus>(b: &mut B, sides: &[Side], filters: &[RxFilter]) {
    if filters.is_empty() || sides != [Side::Vehicle] {
        return;
    }
    if let Err(e) = b.set_rx_filters(filters) {
        tracing::warn!(iface = %b.name(), error = %Chain(&e), "Could not filter the vehicle bus; receiving all of its traffic.");
    }
}

fn wrap<B: Bus>(
    b: B,
    iface: &str,
    record: &Option<Arc<Mutex<LogRecorder>>>,
    clock: Clock,
) -> Endpoint<B> {
    match record {
        Some(w) => Endpoint::Recorded(Recorder::with_clock(
            b,
            iface,
            w.clone(),
            Arc::new(move || clock.stamp()),
        )),
        None => Endpoint::Plain(b),
    }
}

impl<B, F> Loop<B, F>
where
    B: Bus,
    F: FnMut(&str) -> Result<B, BusError>,
{
    fn slot_of(&self, side: Side) -> usize {
        if self.slots.len() == 1 {
            0
        } else {
            side as usize
        }
    }

    /// Send what the core produced, in order; a failing send marks that bus failed.
    async fn flush_out(&mut self) {
        let mut k = 0;
        while k < self.out.len() {
            let (side, f) = self.out[k];
            k += 1;
            let i = self.slot_of(side);
            let Some(bus) = self.slots[i].bus.as_mut() else {
                self.core.note_send_failed();
                continue;
            };
            if let Err(e) = bus.send(&f).await {
                self.core.note_send_failed();
                // The safe frames the failure produces are appended to `out` and sent in turn.
                self.fail(i, &e);
            }
        }
        self.out.clear();
        self.log_events();
    }

    fn fail(&mut self, i: usize, e: &BusError) {
        let now = self.clock.now();
        let slot = &mut self.slots[i];
        if let Some(b) = slot.bus.take() {
            self.record_write_errors += b.write_errors();
        }
        slot.attempts = 0;
        self.bus_failures += 1;
        tracing::error!(iface = %slot.iface, error = %Chain(&e), "CAN socket failed; commanding exhaust and dog enable off and reopening it.");
        let sides = slot.sides;
        for &side in sides {
            self.core.set_bus_failed(now, side, true, &mut self.out);
        }
    }

    async fn reopen(&mut self) {
        for i in 0..self.slots.len() {
            if self.slots[i].bus.is_some() {
                continue;
            }
            let iface = self.slots[i].iface.clone();
            self.slots[i].attempts += 1;
            match (self.open)(&iface) {
                Ok(mut b) => {
                    filter_vehicle(&mut b, self.slots[i].sides, &self.vehicle_filters);
                    let attempts = self.slots[i].attempts;
                    self.slots[i].bus = Some(wrap(b, &iface, &self.record, self.clock));
                    self.bus_reopens += 1;
                    let now = self.clock.now();
                    for &side in self.slots[i].sides {
                        if !self.tc1_down[side as usize] {
                            self.core.set_bus_failed(now, side, false, &mut self.out);
                        }
                    }
                    tracing::info!(iface = %iface, attempts, "Reopened the CAN socket; leaving the safe state when valid inputs arrive.");
                }
                Err(e) => {
                    if self.slots[i].attempts == 1 {
                        tracing::warn!(iface = %iface, error = %Chain(&e), "Cannot reopen the CAN socket yet; retrying every 100 ms.");
                    }
                }
            }
        }
        self.flush_out().await;
    }

    /// Hand every frame already queued on the buses (at most [`DRAIN_MAX`] per bus) to the core,
    /// without waiting for more.
    async fn drain_rx(&mut self) {
        for i in 0..self.slots.len() {
            for _ in 0..DRAIN_MAX {
                let r = {
                    let Some(b) = self.slots[i].bus.as_mut() else {
                        break;
                    };
                    tokio::select! {
                        biased;
                        r = b.recv() => r,
                        _ = std::future::ready(()) => break,
                    }
                };
                self.on_rx(i, r).await;
            }
        }
    }

    async fn on_rx(&mut self, i: usize, r: Result<Received, BusError>) {
        match r {
            Ok(r) => {
                let now = self.clock.now();
                // Both wall-clock readings (the bus's arrival stamp and now): their difference is
                // the time the frame waited, whatever the wall clock's offset or slew.
                let at = if self.rx_arrival {
                    match arrival(now, now_since_epoch(), r.t) {
                        Some(at) => at,
                        None => {
                            self.core.note_too_old();
                            return;
                        }
                    }
                } else {
                    now
                };
                let side = self.slots[i].sides[0];
                self.core.on_frame(at, side, &r.frame, &mut self.out);
                if !self.out.is_empty() {
                    self.flush_out().await;
                }
            }
            Err(BusError::Overrun { lost, .. }) => self.core.note_overrun(lost),
            Err(BusError::QueueOverflow { iface, lost }) => {
                if self.core.counters().drops.rx_queue_overflow == 0 {
                    tracing::warn!(iface = %iface, lost, "The kernel dropped received frames: the gateway's socket receive queue was full (the process stalled); further drops are counted in the statistics (rx_queue_overflow).");
                }
                self.core.note_queue_overflow(lost);
            }
            Err(e) => {
                self.fail(i, &e);
                self.flush_out().await;
            }
        }
    }

    async fn on_tick(&mut self) {
        let wake = Instant::now();
        let period = self
            .last_tick
            .map(|t| wake.saturating_duration_since(t).as_secs_f64());
        self.last_tick = Some(wake);
        let now = self.clock.now();
        let t_step = std::time::Instant::now();
        // Stale inputs the deadline timer has not caught yet (it fires at the same instant): the
        // safe frame first, then the cycle — the order the offline replay reproduces.
        self.core.check_stale(now, &mut self.out);
        self.core.cycle(now, &mut self.out);
        let step_s = t_step.elapsed().as_secs_f64();
        self.stats.record(period, step_s);
        self.total.record(period, step_s);
        self.flush_out().await;
        self.notifier.cycle(std::time::Instant::now());
        if (now - self.last_stats).as_secs_f64() >= self.running.timing.stats_interval_s {
            self.last_stats = now;
            self.log_stats();
        }
    }

    /// The core's counters with the TC1 fast path's added.
    fn counters(&self) -> Counters {
        let mut c = self.core.counters();
        if let Some(t) = &self.tc1 {
            t.counters().add_to(&mut c);
        }
        c
    }

    /// A TC1 fast path port failed or works again: a bus failure like the main sockets'.
    async fn on_tc1_event(&mut self, e: Tc1Event) {
        let now = self.clock.now();
        match e {
            Tc1Event::Failed { side, error } => {
                self.tc1_down[side as usize] = true;
                self.bus_failures += 1;
                tracing::error!(side = side.name(), error = %Chain(&error), "CAN socket failed (TC1 fast path); commanding exhaust and dog enable off and reopening it.");
                self.core.set_bus_failed(now, side, true, &mut self.out);
            }
            Tc1Event::Reopened { side, attempts } => {
                self.tc1_down[side as usize] = false;
                self.bus_reopens += 1;
                tracing::info!(
                    side = side.name(),
                    attempts,
                    "Reopened the CAN socket (TC1 fast path)."
                );
                if self.slots[self.slot_of(side)].bus.is_some() {
                    self.core.set_bus_failed(now, side, false, &mut self.out);
                }
            }
        }
        self.flush_out().await;
    }

    fn log_stats(&mut self) {
        let r = self.stats.take_report();
        let c = self.counters();
        let p = self.last_counters;
        self.last_counters = c;
        let d = c.drops;
        tracing::info!(
            cycles = r.cycles,
            overruns = r.overruns,
            period_mean_ms = r.period_mean_s * 1e3,
            jitter_p99_ms = r.jitter_p99_s * 1e3,
            jitter_max_ms = r.jitter_max_s * 1e3,
            step_p50_us = r.step_p50_s * 1e6,
            step_p99_us = r.step_p99_s * 1e6,
            step_max_us = r.step_max_s * 1e6,
            frames_in = c.rx_frames - p.rx_frames,
            frames_out = c.tx_frames - p.tx_frames,
            dropped = d.total() - p.drops.total(),
            missed_frames = c.rx_missed_frames - p.rx_missed_frames,
            error_frames = c.can_errors.error_frames - p.can_errors.error_frames,
            safe_entries = c.safe_entries - p.safe_entries,
            safe_cycles = c.safe_cycles - p.safe_cycles,
            drops_total = %serde_json::to_string(&d).unwrap_or_default(),
            "Cycle statistics for the last interval."
        );
    }

    fn log_events(&mut self) {
        let events: Vec<Event> = self.core.drain_events().collect();
        for e in events {
            match e {
                Event::SafeEntered(r) => tracing::warn!(
                    reason = r.describe(),
                    "Entered the safe state: commanding exhaust and dog enable off."
                ),
                Event::SafeLeft => {
                    tracing::info!("Left the safe state: valid gearbox inputs again.")
                }
                Event::AddressClaimed(a) => {
                    tracing::info!(address = %format!("0x{a:02X}"), "Claimed the J1939 address on the vehicle bus.");
                    if !self.ready {
                        self.ready = true;
                        self.notifier.ready("running");
                    }
                }
                Event::BusState(side, t) => self.log_bus_state(side, t),
                Event::AddressLost(n) => tracing::warn!(
                    new_address = ?n,
                    "Lost the J1939 address to a higher-priority NAME; vehicle-bus messages stop unless the TX gate allows the new address."
                ),
            }
        }
    }

    /// One sentence per controller state change (error frames are only counted).
    fn log_bus_state(&self, side: Side, t: Transition) {
        use dogsync_can::health::{Cause, ControllerState as S};
        let iface = &self.slots[self.slot_of(side)].iface;
        let bus = side.name();
        let c = self.core.bus_health(side).counts();
        let (tec, rec) = match t.cause {
            Cause::ErrorFrame {
                counters: Some((tx, rx)),
            } => (Some(tx), Some(rx)),
            _ => (None, None),
        };
        match (t.from, t.to, t.cause) {
            (_, S::BusOff, _) => {
                tracing::error!(bus, iface = %iface, error_frames = c.error_frames, bus_off = c.bus_off,
                "CAN controller of the {bus} bus ({iface}) is bus-off; commanding exhaust and dog enable off until it restarts.")
            }
            (S::BusOff, _, Cause::Restarted) => {
                tracing::info!(bus, iface = %iface, restarts = c.restarts,
                "CAN controller of the {bus} bus ({iface}) restarted after the bus-off; leaving the safe state when valid inputs arrive.")
            }
            (S::BusOff, _, Cause::FramesResumed) => tracing::warn!(bus, iface = %iface,
                "Frames arrive again on the {bus} bus ({iface}) after its bus-off without a restart report; treating the controller as restarted."),
            (S::BusOff, _, _) => tracing::info!(bus, iface = %iface,
                "CAN controller of the {bus} bus ({iface}) works again after the bus-off (socket reopened or error-active reported)."),
            (_, S::ErrorPassive, _) => {
                tracing::warn!(bus, iface = %iface, tx_errors = ?tec, rx_errors = ?rec, error_passive = c.error_passive,
                "CAN controller of the {bus} bus ({iface}) is error-passive: it still works, but many of its frames fail.")
            }
            (_, S::ErrorWarning, _) => {
                tracing::warn!(bus, iface = %iface, tx_errors = ?tec, rx_errors = ?rec,
                "CAN controller of the {bus} bus ({iface}) reached the error-warning level.")
            }
            (_, S::ErrorActive, _) => tracing::info!(bus, iface = %iface,
                "CAN controller of the {bus} bus ({iface}) is error-active again."),
        }
    }

    fn refuse(&mut self, reply: Option<Reply>, why: ReloadError) {
        self.reloads_refused += 1;
        tracing::warn!(reason = %Chain(&why), "Refused the configuration reload; keeping the running configuration.");
        if let Some(r) = reply {
            let _ = r.send(Err(why));
        }
        self.notifier.ready("running (reload refused)");
    }

    fn apply(&mut self, p: Prepared, reply: Option<Reply>) {
        let plan = match reload_plan(&self.running, &p.config) {
            Ok(plan) => plan,
            Err(why) => return self.refuse(reply, why.into()),
        };
        if let Err(why) = self.core.reconfigure(plan.settings, Some(p.controller)) {
            return self.refuse(reply, why.into());
        }
        self.running = p.config;
        self.reloads_applied += 1;
        tracing::info!(changes = %plan.changes.join("; "), lut = %p.lut_origin, "Reloaded the configuration.");
        if let Some(r) = reply {
            let _ = r.send(Ok(plan.changes));
        }
        self.notifier.ready("running (reloaded)");
    }

    async fn shutdown(mut self) -> Summary {
        self.notifier.stopping();
        let now = self.clock.now();
        self.core.safe_frames(now, &mut self.out);
        let out = std::mem::take(&mut self.out);
        for (side, f) in &out {
            let i = self.slot_of(*side);
            if let Some(bus) = self.slots[i].bus.as_mut() {
                match tokio::time::timeout(SHUTDOWN_SEND_TIMEOUT, bus.send(f)).await {
                    Ok(Ok(())) => {}
                    _ => self.core.note_send_failed(),
                }
            }
        }
        self.log_events();
        if let Some(t) = self.tc1.as_mut() {
            t.stop();
            self.record_write_errors += t.counters().record_write_errors();
        }
        for s in &self.slots {
            if let Some(b) = &s.bus {
                self.record_write_errors += b.write_errors();
            }
        }
        if let Some(w) = &self.record {
            if let Ok(mut w) = w.lock() {
                if let Err(e) = w.flush() {
                    tracing::error!(error = %Chain(&e), "Flushing the recording failed.");
                    self.record_write_errors += 1;
                }
            }
        }
        let s = Summary {
            run_s: self.clock.now().as_secs_f64(),
            controller: self.core.controller_name(),
            counters: self.counters(),
            cycle: self.total.take_report(),
            reloads_applied: self.reloads_applied,
            reloads_refused: self.reloads_refused,
            bus_failures: self.bus_failures,
            bus_reopens: self.bus_reopens,
            record_write_errors: self.record_write_errors,
        };
        let c = &s.counters;
        tracing::info!(
            run_s = s.run_s,
            controller = s.controller,
            cycles = c.cycles,
            overruns = s.cycle.overruns,
            jitter_p99_ms = s.cycle.jitter_p99_s * 1e3,
            jitter_max_ms = s.cycle.jitter_max_s * 1e3,
            step_p50_us = s.cycle.step_p50_s * 1e6,
            step_p99_us = s.cycle.step_p99_s * 1e6,
            step_max_us = s.cycle.step_max_s * 1e6,
            frames_in = c.rx_frames,
            frames_out = c.tx_frames,
            dropped = c.drops.total(),
            missed_frames = c.rx_missed_frames,
            rx_queue_overflow = c.drops.rx_queue_overflow,
            error_frames = c.can_errors.error_frames,
            bus_off = c.can_errors.bus_off,
            restarts = c.can_errors.restarts,
            error_passive = c.can_errors.error_passive,
            safe_entries = c.safe_entries,
            reloads_applied = s.reloads_applied,
            reloads_refused = s.reloads_refused,
            bus_failures = s.bus_failures,
            drops_total = %serde_json::to_string(&c.drops).unwrap_or_default(),
            "Gateway stopped after sending the safe frames; run summary."
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_keeps_the_age_it_waited_in_the_socket_queue() {
        let ms = Duration::from_millis;
        let wall = Duration::from_secs(1_765_000_000);
        // read 63 ms after it arrived: dated 63 ms back, so 63 ms old sensors are stale
        assert_eq!(arrival(ms(500), wall, wall - ms(63)), Some(ms(437)));
        // sub-µs waits round to whole µs
        assert_eq!(
            arrival(ms(500), wall, wall - Duration::from_nanos(999)),
            Some(ms(500))
        );
        // a long wait keeps its age too (it was dated "now" beyond 1 s: old sensors taken as fresh)
        assert_eq!(arrival(ms(5000), wall, wall - ms(1500)), Some(ms(3500)));
        // a stamp in the future (the wall clock stepped back): the read time
        assert_eq!(arrival(ms(500), wall, wall + ms(5)), Some(ms(500)));
        // arrived before the loop's start: not a frame of this run
        assert_eq!(arrival(ms(20), wall, wall - ms(63)), None);
    }

    #[test]
    fn prepare_builds_the_configured_algorithm_for_the_configured_rig() {
        use crate::daemon::config::{DaemonConfig, GatewayConfig};
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        let mut c = GatewayConfig::reference();
        c.resolve_paths(&dir);
        for (alg, rig) in [
            ("thesis", Rig::Vehicle),
            ("leadtime", Rig::Bench),
            ("gradient", Rig::Vehicle),
        ] {
            c.controller.algorithm = alg.into();
            c.controller.rig = rig;
            let p = prepare(c.clone()).unwrap_or_else(|e| panic!("{alg} {rig:?}: {e}"));
            assert_eq!(p.controller.name(), alg);
        }
        // an unknown name that bypassed `validate` is a setup error naming the key, not a panic
        c.controller.algorithm = "magic".into();
        let err = prepare(c).err().expect("refused").to_string();
        assert!(
            err.contains("controller.algorithm") && err.contains("magic"),
            "{err}"
        );
    }
}
