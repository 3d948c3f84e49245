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
    // Each subcommand: `Name(dogsync::cli::name::Args)`, dispatched below.
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.cmd {}
}
