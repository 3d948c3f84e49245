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
    Prob(dogsync::cli::prob::Args),
    /// Engagement probability map over a (dw, p) grid: CSV + JSON + SVG heat map.
    Map(dogsync::cli::map::Args),
    /// Both models against the thesis' bench engagement statistics (Tables 9–11).
    Stats(dogsync::cli::stats::Args),
    // Each subcommand: `Name(dogsync::cli::name::Args)`, dispatched below.
    /// Check a gateway/plant configuration file and report every problem.
    Validate(dogsync::cli::validate::Args),
    /// Decode a candump log with the DBC files: one CSV/JSON row per signal.
    Decode(dogsync::cli::decode::Args),
    /// Generate the synchronizer's look-up curves for every gear (bench and vehicle) with plots.
    Curves(dogsync::cli::curves::Args),
    /// Closed loop of gearbox plant and synchronizer at 10 ms: a demonstration or a shift scenario.
    Sim(dogsync::cli::sim::Args),
    /// Round-trip or forward frames through the SocketCAN bus (VM tests).
    #[command(hide = true)]
    CansockEcho(dogsync::cli::cansock_echo::Args),
    /// Generate a bench session (neutral, output held, spin-ups, coast-downs, brake pulses) as a candump log.
    BenchSession(dogsync::cli::bench_session::Args),
    /// Record closed-loop synchronizations (plant with hidden effects, synchronizer, codec) as a candump log.
    SyncSession(dogsync::cli::sync_session::Args),
    /// Performance figures side by side with their peers (cantools, SciPy) as one JSON object.
    Bench(dogsync::cli::bench::Args),
    /// Identify a, b, c_csb, A_load, A_exh from a bench recording (thesis eq 49-56, refined by a fit).
    Identify(dogsync::cli::identify::Args),
    /// Locate model misfits in a recording, name the missing physics, show the fit improve.
    Diagnose(dogsync::cli::diagnose::Args),
    /// Re-inject a candump log onto CAN with scaled drift-free timing, or re-run the synchronizer offline.
    Replay(dogsync::cli::replay::Args),
    /// The gateway daemon: observer + synchronizer every 10 ms between the vehicle and gearbox buses.
    Gateway(dogsync::cli::gateway::Args),
    /// Plot signals of a candump log over time, one panel per signal (SVG).
    Plot(dogsync::cli::plot::Args),
    /// The gearbox plant daemon (engine, shift console, I/O unit) on the two buses, driving a scenario.
    Plant(dogsync::cli::plant::Args),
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
    match cli.cmd {
        Cmd::Validate(a) => dogsync::cli::validate::run(a),
        Cmd::Prob(a) => dogsync::cli::prob::run(a),
        Cmd::Map(a) => dogsync::cli::map::run(a),
        Cmd::Stats(a) => dogsync::cli::stats::run(a),
        Cmd::Decode(a) => dogsync::cli::decode::run(a),
        Cmd::Curves(a) => dogsync::cli::curves::run(a),
        Cmd::Sim(a) => dogsync::cli::sim::run(a),
        Cmd::CansockEcho(a) => dogsync::cli::cansock_echo::run(a),
        Cmd::BenchSession(a) => dogsync::cli::bench_session::run(a),
        Cmd::SyncSession(a) => dogsync::cli::sync_session::run(a),
        Cmd::Bench(a) => dogsync::cli::bench::run(a),
        Cmd::Identify(a) => dogsync::cli::identify::run(a),
        Cmd::Diagnose(a) => dogsync::cli::diagnose::run(a),
        Cmd::Replay(a) => dogsync::cli::replay::run(a),
        Cmd::Plot(a) => dogsync::cli::plot::run(a),
        Cmd::Gateway(a) => dogsync::cli::gateway::run(a),
        Cmd::Plant(a) => dogsync::cli::plant::run(a),
    }
}
