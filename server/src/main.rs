//! The `swarmstep` binary: argument parsing and dispatch only; the work lives in the library.

use anyhow::Context;
use clap::{Parser, Subcommand};
use std::io::IsTerminal;
use std::net::SocketAddr;
use std::path::PathBuf;
use swarmstep_server::cli;
use swarmstep_server::hosting::Limits;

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
    /// Serve the HTTP API: create, drive and inspect sessions with REST calls (docs/API.md).
    Serve(ServeArgs),
    /// Measure every performance figure (BENCHMARKS.md); `--quick` only proves it runs.
    Bench(swarmstep_server::bench::BenchArgs),
}

#[derive(Debug, clap::Args)]
struct ServeArgs {
    /// Address to listen on (loopback by default; port 0 picks a free port).
    #[arg(long, default_value = "127.0.0.1:8080")]
    http: SocketAddr,
    /// On shutdown, write each session's config, seed, signal log, tick and summary under
    /// DIR/sessions/<id>/.
    #[arg(long, value_name = "DIR")]
    data_dir: Option<PathBuf>,
    /// Most sessions hosted at once.
    #[arg(long, default_value_t = Limits::default().max_sessions)]
    max_sessions: usize,
    /// Serve the web page from DIR (e.g. web-ui-static/, to edit it without rebuilding) instead of
    /// the copy built into the binary.
    #[arg(long, value_name = "DIR")]
    web_dir: Option<PathBuf>,
    /// Zenoh endpoint remote brains attach to (the server's embedded peer listens there, multicast
    /// scouting off); `off` for none. Without this flag a busy default port only warns.
    #[arg(long, value_name = "ENDPOINT")]
    zenoh: Option<String>,
}

/// Bind, announce the address, and serve until Ctrl-C or SIGTERM.
fn serve(args: ServeArgs) -> anyhow::Result<()> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind(args.http)
            .await
            .with_context(|| format!("cannot listen on {}", args.http))?;
        // Scripts and tests that start the server on port 0 read the address from this line.
        println!("listening on http://{}", listener.local_addr()?);
        let config = swarmstep_server::ServeConfig {
            data_dir: args.data_dir,
            web_dir: args.web_dir,
            limits: Limits {
                max_sessions: args.max_sessions,
                ..Limits::default()
            },
            zenoh_required: args.zenoh.is_some(),
            zenoh: match args.zenoh.as_deref() {
                Some("off") => None,
                Some(e) => Some(e.to_string()),
                None => Some(swarmstep_server::remote::DEFAULT_ENDPOINT.to_string()),
            },
        };
        let shutdown = swarmstep_server::server::shutdown_signal();
        swarmstep_server::run(listener, config, shutdown).await?;
        Ok(())
    })
}

fn main() -> std::process::ExitCode {
    let args = Cli::parse();
    match dispatch(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn dispatch(args: Cli) -> anyhow::Result<()> {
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
        Command::Serve(a) => serve(a)?,
        Command::Bench(a) => {
            swarmstep_server::bench::command(&a)?;
        }
    }
    Ok(())
}
