//! `dogsync plant --config FILE [--scenario FILE] [--json] [--record FILE]`: the gearbox plant
//! daemon on SocketCAN (engine, shift console and gearbox I/O unit). Thin: loads the configuration,
//! maps SIGTERM/SIGINT onto the loop's control channel and runs [`dogsync::daemon::plant::cycle_loop::run`]
//! (the loop the integration tests run over in-memory buses). With a scenario it exits at the
//! scenario's end with a summary, non-zero when a requested gear was not engaged.

use anyhow::{bail, Context};
use dogsync::daemon::config::{self, PlantConfig};
use dogsync::daemon::plant::cycle_loop::{self, Control, End, Options};
use dogsync_can::bus::SocketCanBus;
use dogsync_can::logfmt::LogRecorder;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Plant configuration (TOML, `DOGSYNC__SECTION__KEY` environment overrides).
    #[arg(long)]
    pub config: PathBuf,
    /// Scenario to drive (overrides `files.scenario`); without any, runs until signalled.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Record both buses (received and sent frames) in candump -l form, rotated at
    /// `record.rotate_bytes` (overrides `record.file`); a FILE ending in .asc, .blf or .mf4 is
    /// one Vector ASC/BLF or ASAM MF4 file instead (not rotated).
    #[arg(long)]
    pub record: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let cfg: PlantConfig = config::load(&a.config)?;
    let record_path = a.record.clone().or_else(|| cfg.record.file.clone());
    let rotate = cfg.record.rotate_bytes;
    let prepared = cycle_loop::prepare(cfg, a.scenario.as_deref())?;
    let with_scenario = prepared.scenario.is_some();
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
    let report = rt.block_on(async move {
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        spawn_signals(tx)?;
        let r = cycle_loop::run(prepared, SocketCanBus::open, Options { record }, rx).await?;
        anyhow::Ok(r)
    })?;
    let s = &report.summary;
    if a.json {
        println!("{}", serde_json::to_string(s)?);
    } else {
        println!(
            "plant: {} after {:.2} s: {} shift(s), command timeouts {}, rejected frames {}",
            s.scenario.as_deref().unwrap_or("no scenario"),
            report.run_s,
            s.shifts.len(),
            s.command_timeouts,
            s.rejected.total()
        );
        for r in &s.shifts {
            println!(
                "  gear {} → {} at {:.2} s: {}, tooth-on-tooth {}, load phases {}, dog enables {}, sync {}, |Δω| at contact {}",
                r.from,
                r.requested,
                r.t_request_s,
                if r.engaged { "engaged" } else { "NOT engaged" },
                r.tooth_on_tooth,
                r.load_phases,
                r.enable_edges,
                r.sync_s.map_or("–".into(), |t| format!("{t:.3} s")),
                r.dw_contact_rad_s
                    .map_or("–".into(), |w| format!("{w:.2} rad/s")),
            );
        }
    }
    if report.record_write_errors > 0 {
        tracing::warn!(
            errors = report.record_write_errors,
            "Some frames could not be written to the recording."
        );
    }
    if with_scenario && report.end == End::ScenarioEnd && !s.engaged_all {
        let why: Vec<String> = s.shifts.iter().filter_map(|r| r.why.clone()).collect();
        let why = if why.is_empty() {
            "fewer shifts happened than the scenario requested".to_string()
        } else {
            why.join("; ")
        };
        bail!("not every requested gear was engaged: {why}");
    }
    Ok(())
}

/// SIGTERM/SIGINT → shutdown.
fn spawn_signals(tx: tokio::sync::mpsc::Sender<Control>) -> anyhow::Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = signal(SignalKind::terminate()).context("installing the SIGTERM handler")?;
    let mut int = signal(SignalKind::interrupt()).context("installing the SIGINT handler")?;
    tokio::spawn(async move {
        tokio::select! {
            _ = term.recv() => tracing::info!("SIGTERM: stopping the plant."),
            _ = int.recv() => tracing::info!("SIGINT: stopping the plant."),
        }
        let _ = tx.send(Control::Shutdown).await;
    });
    Ok(())
}
