mod cli;

use clap::{Parser, Subcommand};

/// dogsync — dog-clutch synchronization with a countershaft brake: physics, controller, CAN gateway.
#[derive(Parser)]
#[command(name = "dogsync", version, about)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Engagement probability of one case (analytical eq 24 or numerical eq 30–45 model).
    Prob(cli::prob::Args),
    /// Engagement probability map over a (dw, p) grid: CSV + JSON + SVG heat map.
    Map(cli::map::Args),
    /// Both models against the thesis' bench engagement statistics (Tables 9–11).
    Stats(cli::stats::Args),
    // Each subcommand: `Name(cli::name::Args)`, dispatched below.
    /// Check a gateway/plant configuration file and report every problem.
    Validate(cli::validate::Args),
    /// Decode a CAN log (candump, Vector ASC/BLF, ASAM MF4) with the DBC files: one CSV/JSON row per signal.
    Decode(cli::decode::Args),
    /// Generate the synchronizer's look-up curves for every gear (bench and vehicle) with plots.
    Curves(cli::curves::Args),
    /// Closed loop of gearbox plant and synchronizer at 10 ms: a demonstration or a shift scenario.
    Sim(cli::sim::Args),
    /// Round-trip or forward frames through the SocketCAN bus (VM tests).
    #[command(hide = true)]
    CansockEcho(cli::cansock_echo::Args),
    /// Generate a bench session (neutral, output held, spin-ups, coast-downs, brake pulses) as a candump log.
    BenchSession(cli::bench_session::Args),
    /// Record closed-loop synchronizations (plant with hidden effects, synchronizer, codec) as a candump log.
    SyncSession(cli::sync_session::Args),
    /// Performance figures side by side with their peers (cantools, SciPy) as one JSON object.
    Bench(cli::bench::Args),
    /// Identify a, b, c_csb, A_load, A_exh from a bench recording (thesis eq 49-56, refined by a fit).
    Identify(cli::identify::Args),
    /// Locate model misfits in a recording, name the missing physics, show the fit improve.
    Diagnose(cli::diagnose::Args),
    /// Re-inject a CAN log (candump, Vector ASC/BLF, ASAM MF4) onto CAN with scaled drift-free timing, or re-run the synchronizer offline.
    Replay(cli::replay::Args),
    /// The gateway daemon: observer + synchronizer every 10 ms between the vehicle and gearbox buses.
    Gateway(cli::gateway::Args),
    /// Plot signals of a CAN log (candump, Vector ASC/BLF, ASAM MF4) over time, one panel per signal (SVG).
    Plot(cli::plot::Args),
    /// Convert a CAN log between candump, Vector ASC/BLF and ASAM MF4 (format of OUT by extension).
    Convert(cli::convert::Args),
    /// The gearbox plant daemon (engine, shift console, I/O unit) on the two buses, driving a scenario.
    Plant(cli::plant::Args),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    let result = match cli.cmd {
        Cmd::Validate(a) => cli::validate::run(a),
        Cmd::Prob(a) => cli::prob::run(a),
        Cmd::Map(a) => cli::map::run(a),
        Cmd::Stats(a) => cli::stats::run(a),
        Cmd::Decode(a) => cli::decode::run(a),
        Cmd::Curves(a) => cli::curves::run(a),
        Cmd::Sim(a) => cli::sim::run(a),
        Cmd::CansockEcho(a) => cli::cansock_echo::run(a),
        Cmd::BenchSession(a) => cli::bench_session::run(a),
        Cmd::SyncSession(a) => cli::sync_session::run(a),
        Cmd::Bench(a) => cli::bench::run(a),
        Cmd::Identify(a) => cli::identify::run(a),
        Cmd::Diagnose(a) => cli::diagnose::run(a),
        Cmd::Replay(a) if a.offline => cli::replay_offline::run(&a),
        Cmd::Replay(a) => cli::replay::run(a),
        Cmd::Plot(a) => cli::plot::run(a),
        Cmd::Convert(a) => cli::convert::run(a),
        Cmd::Gateway(a) => cli::gateway::run(a),
        Cmd::Plant(a) => cli::plant::run(a),
    };
    result.map_err(cli::as_reported)
}
