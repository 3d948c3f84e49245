//! `dogsync validate --config FILE`: check a gateway or plant configuration and report every problem.

use dogsync::daemon::config::{self, ConfigKind, GatewayConfig, PlantConfig};
use dogsync::daemon::gateway::cycle_loop;
use dogsync::daemon::scenario::Scenario;
use dogsync_base::error::Chain;
use std::path::PathBuf;

/// Check a daemon configuration file (with DOGSYNC__… overrides) and every file it references; for the
/// gateway also what it builds from them at start-up (codec, look-up table, TX gate).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Configuration file (config/gateway.toml or config/plant.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// Which daemon the file is for (default: plant if it has a [plant] table, else gateway).
    #[arg(long, value_enum)]
    pub kind: Option<ConfigKind>,
    /// Also check a plant scenario file.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let kind = match a.kind {
        Some(k) => k,
        None => config::detect_kind(&a.config)?,
    };
    let mut problems: Vec<String> = Vec::new();
    let result = match kind {
        // what the gateway builds before it opens a bus (DBC, look-up table, TX gate), not only the file
        ConfigKind::Gateway => config::load::<GatewayConfig>(&a.config).and_then(cycle_loop::check),
        ConfigKind::Plant => config::load::<PlantConfig>(&a.config).map(|_| ()),
    };
    if let Err(e) = result {
        problems.push(Chain(&e).to_string());
    }
    if let Some(s) = &a.scenario {
        if let Err(e) = Scenario::load(s) {
            problems.push(Chain(&e).to_string());
        }
    }
    if problems.is_empty() {
        println!("{}: valid {kind:?} configuration", a.config.display());
        Ok(())
    } else {
        // Printed plainly (no error chain or backtrace): this output is for the person fixing the file.
        eprintln!(
            "{} is not a valid {kind:?} configuration:",
            a.config.display()
        );
        for p in &problems {
            eprintln!("{p}");
        }
        std::process::exit(1);
    }
}
