//! `dogsync gateway --config FILE [--record FILE]`: the gateway daemon on SocketCAN. Thin: loads the
//! configuration, maps SIGTERM/SIGINT/SIGHUP onto the loop's control channel and runs
//! [`dogsync::daemon::gateway::cycle_loop::run`] (the same loop the integration tests run over in-memory buses).

use anyhow::Context;
use dogsync::daemon::config::{self, GatewayConfig};
use dogsync::daemon::gateway::cycle_loop::{self, Control, Options};
use dogsync::daemon::gateway::tc1_forward::Tc1Filter;
use dogsync::daemon::gateway::tc1_path::{PortOpener, SocketCanPort, Tc1Port};
use dogsync::daemon::notify::Notifier;
use dogsync::daemon::side::Side;
use dogsync_can::bus::{BusError, SocketCanBus};
use dogsync_can::logfmt::LogRecorder;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gateway configuration (TOML, `DOGSYNC__SECTION__KEY` environment overrides).
    #[arg(long)]
    pub config: PathBuf,
    /// Record both buses (received and sent frames) in candump -l form, rotated at
    /// `record.rotate_bytes` (overrides `record.file`); a FILE ending in .asc, .blf or .mf4 is
    /// one Vector ASC/BLF or ASAM MF4 file instead (not rotated).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Forward TC1 in the cycle loop instead of the TC1 fast path (a dedicated thread with
    /// blocking sockets, the default when vehicle and gearbox are different interfaces).
    #[arg(long)]
    pub tc1_in_loop: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let cfg: GatewayConfig = config::load(&a.config)?;
    let record_path = a.record.clone().or_else(|| cfg.record.file.clone());
    let rotate = cfg.record.rotate_bytes;
    let fast = !a.tc1_in_loop && cfg.interfaces.vehicle != cfg.interfaces.gearbox;
    let (vehicle, gearbox) = (
        cfg.interfaces.vehicle.clone(),
        cfg.interfaces.gearbox.clone(),
    );
    let prepared = cycle_loop::prepare(cfg)?;
    let filter = Tc1Filter::from_codec(&prepared.wire.codec).context("TC1 in the DBC")?;
    // With the fast path, the main sockets leave TC1's frames to it (inverted kernel filter): the
    // originals on the vehicle bus and the fast path's own forwarded copies on the gearbox bus.
    let exclude = fast.then_some(filter);
    let open = move |iface: &str| {
        let b = open(iface)?;
        if let Some(f) = &exclude {
            b.exclude_extended(f.id, f.mask)?;
        }
        Ok::<_, BusError>(b)
    };
    let tc1_ports: Option<PortOpener> = fast.then(|| {
        Box::new(move |side: Side, f: Tc1Filter| {
            let p = match side {
                Side::Vehicle => {
                    iface_up(&vehicle)?;
                    SocketCanPort::open_receiver(&vehicle, f)?
                }
                Side::Gearbox => {
                    iface_up(&gearbox)?;
                    SocketCanPort::open_sender(&gearbox)?
                }
            };
            Ok(Box::new(p) as Box<dyn Tc1Port>)
        }) as PortOpener
    });
    let record = match &record_path {
        Some(p) => Some(Arc::new(Mutex::new(
            LogRecorder::create(p, Some(rotate))
                .with_context(|| format!("creating the recording {}", p.display()))?,
        ))),
        None => None,
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    rt.block_on(async move {
        let (tx, rx) = tokio::sync::mpsc::channel(8);
        spawn_signals(tx)?;
        let opts = Options {
            config_path: Some(a.config.clone()),
            record,
            notifier: Notifier::from_env(),
            // SocketCAN: the kernel's receive timestamps
            rx_arrival: true,
        };
        let summary = cycle_loop::run_with_tc1_path(prepared, open, opts, rx, tc1_ports).await?;
        if summary.record_write_errors > 0 {
            tracing::warn!(
                errors = summary.record_write_errors,
                "Some frames could not be written to the recording."
            );
        }
        Ok(())
    })
}

/// Open one SocketCAN interface for the loop: refused while the interface is down (so a reopen
/// attempt succeeds only once it is up again), with the kernel's receive timestamps (the loop
/// dates each frame by its arrival: `Options::rx_arrival`; TC1's latency path has its own sockets).
fn open(iface: &str) -> Result<SocketCanBus, BusError> {
    iface_up(iface)?;
    SocketCanBus::open(iface)
}

/// Refuse an interface that is down (so a reopen attempt succeeds only once it is up again).
fn iface_up(iface: &str) -> Result<(), BusError> {
    if let Ok(text) = std::fs::read_to_string(format!("/sys/class/net/{iface}/flags")) {
        let t = text.trim();
        let flags = u32::from_str_radix(t.trim_start_matches("0x"), 16).unwrap_or(1);
        if flags & 1 == 0 {
            return Err(BusError::Io {
                iface: iface.to_string(),
                source: std::io::Error::new(std::io::ErrorKind::NotConnected, "interface is down"),
            });
        }
    }
    Ok(())
}

/// SIGTERM/SIGINT → shutdown, SIGHUP → reload.
fn spawn_signals(tx: tokio::sync::mpsc::Sender<Control>) -> anyhow::Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = signal(SignalKind::terminate()).context("installing the SIGTERM handler")?;
    let mut int = signal(SignalKind::interrupt()).context("installing the SIGINT handler")?;
    let mut hup = signal(SignalKind::hangup()).context("installing the SIGHUP handler")?;
    tokio::spawn(async move {
        loop {
            let c = tokio::select! {
                _ = term.recv() => { tracing::info!("SIGTERM: shutting down."); Control::Shutdown }
                _ = int.recv() => { tracing::info!("SIGINT: shutting down."); Control::Shutdown }
                _ = hup.recv() => { tracing::info!("SIGHUP: reloading the configuration."); Control::Reload { reply: None } }
            };
            let stop = matches!(c, Control::Shutdown);
            if tx.send(c).await.is_err() || stop {
                break;
            }
        }
    });
    Ok(())
}
