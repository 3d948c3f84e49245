//! The plant daemon's async shell: the cycle loop around [`PlantCore`] over any [`Bus`].
//!
//! The same loop whatever the bus is (SocketCAN in `dogsync plant`, `VirtualBus` endpoints in the
//! tests, a fault-injecting wrapper): `open(iface)` opens each distinct interface once; a
//! `tokio::time::interval` of `timing.cycle_s` ([`MissedTickBehavior::Skip`]: a late cycle does not
//! cause a burst of catch-up cycles) calls `PlantCore::cycle`; received frames are handed to the
//! core as they arrive (a command is applied at its arrival time); a control channel stops it
//! (the CLI maps SIGTERM/SIGINT onto it). With a scenario the loop ends at the scenario's `end_s`.
//!
//! Time: the core's `now` is the time since the loop started on the tokio clock, truncated to
//! whole microseconds, so `#[tokio::test(start_paused = true)]` runs are exact and deterministic.
//! A recording (`--record`) stamps every frame with the start's wall-clock time plus that `now`.

use dogsync_base::error::Chain;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};

use dogsync_can::bus::{Bus, BusError, MaybeRecorded, Received, RecordClock};
use dogsync_can::logfmt::LogRecorder;
use dogsync_can::Codec;
use dogsync_physics::params::Params;

use crate::daemon::clock::Clock;
use crate::daemon::config::PlantConfig;
use crate::daemon::plant::core::{PlantCore, PlantEvent, PlantSettings, PlantSummary};
use crate::daemon::scenario::Scenario;
use crate::daemon::side::{Outbox, Side};
use crate::daemon::DaemonError;
use dogsync_can::wire::Wire;

/// Everything the loop needs, loaded from a configuration.
pub struct Prepared {
    /// The configuration it was loaded from.
    pub config: PlantConfig,
    /// The gearbox parameters (`files.gearbox_params`).
    pub params: Params,
    /// The CAN contract of the configuration's DBC files.
    pub wire: Wire,
    /// The scenario to play, if one is given.
    pub scenario: Option<Scenario>,
}

/// Load the DBC files (GW_CSB_CMD pinned to `j1939.gateway_sa` when set), the gearbox parameters
/// and the scenario (`scenario` overrides `files.scenario`).
pub fn prepare(config: PlantConfig, scenario: Option<&Path>) -> Result<Prepared, DaemonError> {
    let f = &config.files;
    let codec = Codec::from_files(&[&f.vehicle_dbc, &f.gearbox_dbc]).map_err(|source| {
        DaemonError::Dbc {
            daemon: "plant",
            source,
        }
    })?;
    let wire = Wire::new(codec)?;
    let params = Params::load(&f.gearbox_params).map_err(|source| DaemonError::Params {
        daemon: "plant",
        path: f.gearbox_params.clone(),
        source,
    })?;
    let scenario = match scenario.or(f.scenario.as_deref()) {
        Some(p) => Some(Scenario::load(p)?),
        None => None,
    };
    Ok(Prepared {
        config,
        params,
        wire,
        scenario,
    })
}

/// Commands to the running loop.
#[derive(Debug)]
pub enum Control {
    /// Stop now (SIGTERM, SIGINT).
    Shutdown,
}

/// Options of one run.
#[derive(Default)]
pub struct Options {
    /// Record both buses' received and sent frames (candump `-l` form).
    pub record: Option<Arc<Mutex<LogRecorder>>>,
}

/// Why the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum End {
    /// The scenario reached its end time.
    ScenarioEnd,
    /// A shutdown was commanded.
    Shutdown,
}

/// What a run did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    /// Why the loop ended.
    pub end: End,
    /// Time the loop ran (s).
    pub run_s: f64,
    /// The core's summary: shifts, counters, timeouts.
    pub summary: PlantSummary,
    /// Frames the bus refused to send.
    pub send_errors: u64,
    /// Frames lost because the loop fell behind a bus.
    pub overrun_frames: u64,
    /// Frames the recording could not write.
    pub record_write_errors: u64,
    /// Socket failures (the plant kept running and reopened the socket).
    pub bus_failures: u64,
    /// Times a failed socket was reopened.
    pub bus_reopens: u64,
}

/// How often a failed socket is reopened.
pub(crate) const REOPEN_INTERVAL: Duration = Duration::from_millis(100);

/// One interface (one slot serves both sides when vehicle = gearbox); `bus` is None while failed.
struct Slot<B> {
    iface: String,
    bus: Option<MaybeRecorded<B>>,
    rx_side: Side,
    /// Reopen attempts in the current outage.
    attempts: u64,
}

async fn recv_opt<B: Bus>(s: Option<&mut Slot<B>>) -> Result<Received, BusError> {
    match s.and_then(|s| s.bus.as_mut()) {
        Some(b) => b.recv().await,
        None => std::future::pending().await,
    }
}

/// Counters of the shell.
#[derive(Default)]
struct ShellCounts {
    send_errors: u64,
    overrun_frames: u64,
    record_write_errors: u64,
    bus_failures: u64,
    bus_reopens: u64,
}

fn fail<B: Bus>(slot: &mut Slot<B>, n: &mut ShellCounts, e: &BusError) {
    if let Some(b) = slot.bus.take() {
        n.record_write_errors += b.write_errors();
        n.bus_failures += 1;
        slot.attempts = 0;
        tracing::error!(iface = %slot.iface, error = %Chain(&e), "CAN socket failed; the plant keeps running and reopens it.");
    }
}

/// Run the plant until the scenario ends or [`Control::Shutdown`] (or the channel closes).
/// `open(iface)` opens one interface; it is called once per distinct interface at the start and
/// again every `REOPEN_INTERVAL` to reopen a failed one (the plant keeps simulating meanwhile;
/// without commands its I/O unit goes safe after the command timeout).
pub async fn run<B, F>(
    prepared: Prepared,
    mut open: F,
    opts: Options,
    mut control: mpsc::Receiver<Control>,
) -> Result<Report, DaemonError>
where
    B: Bus,
    F: FnMut(&str) -> Result<B, BusError>,
{
    let cfg = prepared.config;
    let settings = PlantSettings::from_config(&cfg);
    let same_bus = settings.same_bus;
    let mut core = PlantCore::new(
        settings,
        &prepared.params,
        prepared.wire,
        prepared.scenario.clone(),
    )?;
    let names: Vec<(String, Side)> = if same_bus {
        vec![(cfg.interfaces.gearbox.clone(), Side::Gearbox)]
    } else {
        vec![
            (cfg.interfaces.vehicle.clone(), Side::Vehicle),
            (cfg.interfaces.gearbox.clone(), Side::Gearbox),
        ]
    };
    let clock = Clock::start();
    let start = Instant::now();
    let rec = opts.record;
    let stamp: Option<RecordClock> = rec.as_ref().map(|_| {
        let c: RecordClock = Arc::new(move || clock.stamp());
        c
    });
    let wrap = |b: B, iface: &str| MaybeRecorded::new(b, iface, rec.as_ref(), stamp.clone());
    let mut slots = Vec::new();
    for (iface, rx_side) in names {
        let bus = open(&iface).map_err(|e| DaemonError::Bus {
            iface: iface.clone(),
            source: e,
        })?;
        slots.push(Slot {
            bus: Some(wrap(bus, &iface)),
            iface,
            rx_side,
            attempts: 0,
        });
    }
    tracing::info!(
        vehicle = %cfg.interfaces.vehicle,
        gearbox = %cfg.interfaces.gearbox,
        scenario = prepared.scenario.as_ref().map(|s| s.name.as_str()).unwrap_or("none"),
        end_s = prepared.scenario.as_ref().map(|s| s.end_s),
        rig = ?cfg.plant.rig,
        cycle_s = cfg.timing.cycle_s,
        command_timeout_s = cfg.timing.command_timeout_s,
        recording = rec.is_some(),
        "Plant started: engine, shift console and gearbox I/O unit."
    );
    let cycle = Duration::from_secs_f64(cfg.timing.cycle_s);
    let mut tick = tokio::time::interval_at(start, cycle);
    tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut reopen = tokio::time::interval(REOPEN_INTERVAL);
    reopen.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let mut out = Outbox::with_capacity(16);
    let mut n = ShellCounts::default();
    let end = loop {
        enum Ev {
            Control(Option<Control>),
            Tick,
            Rx(usize, Result<Received, BusError>),
            Reopen,
        }
        let any_failed = slots.iter().any(|s| s.bus.is_none());
        let ev = {
            let (a, b) = slots.split_at_mut(1);
            tokio::select! {
                biased;
                c = control.recv() => Ev::Control(c),
                // frames already queued are taken before a due cycle: after a stall of this
                // process, commands that arrived in time are applied before the plant steps
                r = recv_opt(a.first_mut()) => Ev::Rx(0, r),
                r = recv_opt(b.first_mut()) => Ev::Rx(1, r),
                _ = tick.tick() => Ev::Tick,
                _ = reopen.tick(), if any_failed => Ev::Reopen,
            }
        };
        match ev {
            Ev::Control(None) | Ev::Control(Some(Control::Shutdown)) => break End::Shutdown,
            Ev::Tick => {
                let now = clock.now();
                if core.finished(now) {
                    break End::ScenarioEnd;
                }
                out.clear();
                core.cycle(now, &mut out);
                for (side, f) in &out {
                    let i = if same_bus { 0 } else { *side as usize };
                    let slot = &mut slots[i];
                    let Some(bus) = slot.bus.as_mut() else {
                        n.send_errors += 1;
                        continue;
                    };
                    match bus.send(f).await {
                        Ok(()) => {}
                        Err(e) => {
                            n.send_errors += 1;
                            fail(slot, &mut n, &e);
                            reopen.reset();
                        }
                    }
                }
                log_events(&mut core);
            }
            Ev::Rx(i, Ok(r)) => {
                core.on_frame(clock.now(), slots[i].rx_side, &r.frame);
            }
            Ev::Rx(
                _,
                Err(BusError::Overrun { bus, lost } | BusError::QueueOverflow { iface: bus, lost }),
            ) => {
                if n.overrun_frames == 0 {
                    tracing::warn!(bus = %bus, lost, "The plant fell behind a bus and lost frames; further losses are only counted.");
                }
                n.overrun_frames += lost;
            }
            Ev::Rx(i, Err(e)) => {
                fail(&mut slots[i], &mut n, &e);
                reopen.reset();
            }
            Ev::Reopen => {
                for slot in slots.iter_mut().filter(|s| s.bus.is_none()) {
                    slot.attempts += 1;
                    match open(&slot.iface) {
                        Ok(b) => {
                            slot.bus = Some(wrap(b, &slot.iface));
                            n.bus_reopens += 1;
                            tracing::info!(iface = %slot.iface, attempts = slot.attempts, "Reopened the CAN socket.");
                        }
                        Err(e) if slot.attempts == 1 => {
                            tracing::warn!(iface = %slot.iface, error = %Chain(&e), "Reopening the CAN socket failed; retrying every 100 ms.")
                        }
                        Err(_) => {}
                    }
                }
            }
        }
    };
    let now = clock.now();
    log_events(&mut core);
    for s in slots.iter().filter_map(|s| s.bus.as_ref()) {
        n.record_write_errors += s.write_errors();
    }
    if let Some(w) = &rec {
        if let Ok(mut w) = w.lock() {
            let _ = w.flush();
        }
    }
    let summary = core.summary(now);
    tracing::info!(
        end = ?end,
        run_s = now.as_secs_f64(),
        shifts = summary.shifts.len(),
        engaged_all = summary.engaged_all,
        command_timeouts = summary.command_timeouts,
        rejected = summary.rejected.total(),
        bus_failures = n.bus_failures,
        "Plant stopped."
    );
    Ok(Report {
        end,
        run_s: now.as_secs_f64(),
        summary,
        send_errors: n.send_errors,
        overrun_frames: n.overrun_frames,
        record_write_errors: n.record_write_errors,
        bus_failures: n.bus_failures,
        bus_reopens: n.bus_reopens,
    })
}

fn log_events(core: &mut PlantCore) {
    for e in core.drain_events() {
        match e {
            PlantEvent::ShiftRequested { gear, t_s } => {
                tracing::info!(gear, t_s, "The shift console requests a gear.")
            }
            PlantEvent::Contact { gear, contact: c } => tracing::info!(
                gear,
                t_s = c.t1_s,
                attempt = c.attempt,
                dw_rad_s = c.dw1_rad_s,
                p_kpa = c.p1_pa * 1e-3,
                engaged = c.engaged,
                "The dog reached the faces."
            ),
            PlantEvent::Engaged { gear, t_s } => tracing::info!(gear, t_s, "The gear is engaged."),
            PlantEvent::CommandTimeout { t_s, last_cmd_s } => tracing::warn!(
                t_s,
                last_cmd_s,
                "No valid GW_CSB_CMD within the command timeout: exhausting with the dog enable off."
            ),
            PlantEvent::CommandsResumed { t_s } => {
                tracing::info!(t_s, "Valid GW_CSB_CMD frames again: applying them.")
            }
        }
    }
}
