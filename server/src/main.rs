//! The `swarmstep` binary: argument parsing and dispatch only; the work lives in the library.

use clap::{Parser, Subcommand};
use swarmstep_server::cli;

#[derive(Debug, Parser)]
#[command(
    name = "swarmstep",
    version,
    about = "Deterministic co-simulation of robot swarms with spiking brains"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List the shipped scenarios.
    Presets {
        /// Print the full config of this preset as JSON (to copy and edit).
        #[arg(long)]
        show: Option<String>,
    },
    /// Run an experiment headless to N rewards.
    Run(cli::RunArgs),
    /// Run many seeds on all cores and count divisions of labour.
    Sweep(cli::SweepArgs),
}

fn main() -> anyhow::Result<()> {
    let args = Cli::parse();
    match args.command {
        Command::Presets { show: Some(name) } => {
            let cfg = cli::load_scenario(&name, None)?;
            println!("{}", serde_json::to_string_pretty(&cfg)?);
        }
        Command::Presets { show: None } => {
            for (name, cfg) in swarmstep_server::presets::all() {
                println!(
                    "{name:<12} {} robots, {} colours  {}",
                    cfg.robots.len(),
                    cfg.chain.len(),
                    cfg.description
                );
            }
        }
        Command::Run(a) => {
            cli::run_command(&a)?;
        }
        Command::Sweep(a) => {
            cli::sweep_command(&a)?;
        }
    }
    Ok(())
}
