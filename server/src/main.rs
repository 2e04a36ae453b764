//! The `swarmstep` binary: argument parsing and dispatch only; the work lives in the library.

use anyhow::Context;
use clap::{Parser, Subcommand};
use std::io::IsTerminal;
use std::net::SocketAddr;
use std::path::PathBuf;
use swarmstep_server::hosting::Limits;
use swarmstep_server::{cli, connections};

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
    /// Run a replay bundle (`replay.json` of an export) again and check its state hash.
    Replay(cli::ReplayArgs),
    /// Run many seeds on all cores and count divisions of labour.
    Sweep(cli::SweepArgs),
    /// Every number the paper gives about its two simulations, beside ours over many seeds.
    Paper(cli::PaperArgs),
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
    /// Keep every session durable under DIR/sessions/<id>/: its journal (config, seed, signals,
    /// ticks, status) and events are written as they happen, and a server started again on
    /// DIR restores every session by replaying them. On shutdown each session's config, seed,
    /// signal log, tick and summary are also written there.
    #[arg(long, value_name = "DIR")]
    data_dir: Option<PathBuf>,
    /// Bearer token: every route but /healthz and the web page's files then asks for
    /// `Authorization: Bearer TOKEN`. Without one, bind a non-loopback address only on a
    /// trusted network.
    #[arg(long, env = "SWARMSTEP_TOKEN", hide_env_values = true)]
    token: Option<String>,
    #[command(flatten)]
    limits: Limits,
    /// Serve the web page from DIR (e.g. web-ui-static/, to edit it without rebuilding) instead of
    /// the copy built into the binary.
    #[arg(long, value_name = "DIR")]
    web_dir: Option<PathBuf>,
    /// Most connections open at once. At the cap a new connection takes the place of the one
    /// idle the longest, or is refused (503) if every one has a request in flight. Default:
    /// three quarters of the open-file limit (raised to its hard limit at start) less 64.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    max_connections: Option<u64>,
    /// Most connections open at once from one address (same rule). Default: half of
    /// --max-connections.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    max_connections_per_ip: Option<u64>,
    /// Zenoh endpoint remote brains attach to (the server's embedded peer listens there, multicast
    /// scouting off); `off` for no Zenoh at all. Default: tcp/127.0.0.1:7447, or no listening
    /// when --zenoh-connect is given. Without this flag a busy default port only warns.
    #[arg(long, value_name = "ENDPOINT")]
    zenoh: Option<String>,
    /// Zenoh router to connect to, e.g. tcp/10.0.0.5:7447 (repeatable): brains then attach
    /// through the router. Retried until the router answers, and again whenever the link drops.
    /// Alone, the peer only connects; with --zenoh it also listens.
    #[arg(long, value_name = "ENDPOINT")]
    zenoh_connect: Vec<String>,
}

/// Bind, announce the address, and serve until Ctrl-C or SIGTERM.
fn serve(args: ServeArgs) -> anyhow::Result<()> {
    if args.zenoh.as_deref() == Some("off") && !args.zenoh_connect.is_empty() {
        anyhow::bail!(
            "--zenoh off turns Zenoh off, so there is nothing to --zenoh-connect with; drop one of them"
        );
    }
    if args.token.as_deref().is_some_and(|t| t.trim().is_empty()) {
        anyhow::bail!(
            "the token is empty (--token '' or SWARMSTEP_TOKEN set to nothing): that would serve every route without authentication; give a non-empty token, or leave both out to run without one"
        );
    }
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let fds = match connections::raise_fd_limit() {
        Ok(n) => n,
        Err(e) => {
            tracing::warn!("cannot raise the open-file limit to its hard limit: {e}");
            connections::fd_limit()
        }
    };
    let defaults = connections::ConnectionLimits::for_fd_limit(fds);
    let max = args
        .max_connections
        .map_or(defaults.max, |n| usize::try_from(n).unwrap_or(usize::MAX));
    let conn_limits = connections::ConnectionLimits {
        max,
        per_ip: args.max_connections_per_ip.map_or_else(
            || (max / 2).max(1),
            |n| usize::try_from(n).unwrap_or(usize::MAX),
        ),
    };
    if conn_limits.max as u64 + 16 > fds {
        tracing::warn!(
            "--max-connections {} is not below the open-file limit, {fds}: connections may use up the descriptors the server needs",
            conn_limits.max
        );
    }
    tracing::info!(
        "at most {} connections ({} per address), under an open-file limit of {fds}",
        conn_limits.max,
        conn_limits.per_ip
    );
    swarmstep_server::hosting::priority::lower_rayon_pool(args.limits.session_nice);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind(args.http)
            .await
            .with_context(|| format!("cannot listen on {}", args.http))?;
        let token = args.token;
        if token.is_none() && !args.http.ip().is_loopback() {
            tracing::warn!(
                "listening on {} without a token: anyone who reaches this address can create, drive and delete sessions; give --token (or SWARMSTEP_TOKEN)",
                args.http
            );
        }
        // Scripts and tests that start the server on port 0 read the address from this line.
        println!("listening on http://{}", listener.local_addr()?);
        let config = swarmstep_server::ServeConfig {
            data_dir: args.data_dir,
            web_dir: args.web_dir,
            limits: args.limits,
            token,
            connections: conn_limits,
            zenoh_required: args.zenoh.is_some() || !args.zenoh_connect.is_empty(),
            zenoh: match args.zenoh.as_deref() {
                Some("off") => None,
                Some(e) => Some(e.to_string()),
                None if args.zenoh_connect.is_empty() => {
                    Some(swarmstep_server::remote::DEFAULT_ENDPOINT.to_string())
                }
                None => None,
            },
            zenoh_connect: args.zenoh_connect,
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
        Command::Replay(a) => {
            cli::replay_command(&a)?;
        }
        Command::Sweep(a) => {
            cli::sweep_command(&a)?;
        }
        Command::Paper(a) => {
            cli::paper_command(&a)?;
        }
        Command::Serve(a) => serve(a)?,
        Command::Bench(a) => {
            swarmstep_server::bench::command(&a)?;
        }
    }
    Ok(())
}
