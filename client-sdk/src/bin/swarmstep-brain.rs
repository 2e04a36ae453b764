//! `swarmstep-brain`: runs the reference spiking brain for one robot of a session, attached to
//! the server over Zenoh (docs/PROTOCOL.md). Arguments only; the work is in `swarmstep_sdk::remote`.

use anyhow::Context;
use clap::Parser;
use std::path::PathBuf;
use std::time::Duration;
use swarmstep_proto::BrainParams;
use swarmstep_sdk::SpikingBrain;
use swarmstep_sdk::remote::{self, AttachConfig};

#[derive(Debug, Parser)]
#[command(
    version,
    about = "Run the reference spiking brain of one robot over Zenoh"
)]
struct Args {
    /// Zenoh endpoint of the server (or of a router in between), e.g. tcp/127.0.0.1:7447
    /// (repeatable). A dropped connection is retried until it is back.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    connect: Vec<String>,
    /// Session id, e.g. s1.
    #[arg(long)]
    session: String,
    /// Robot id, e.g. r1.
    #[arg(long)]
    robot: String,
    /// The session's attach key (`attach_key` in the answer to POST /v1/sessions); default: the
    /// SWARMSTEP_ATTACH_KEY environment variable.
    #[arg(long, value_name = "KEY")]
    key: Option<String>,
    /// Brain parameters (JSON, `BrainParams`) instead of the session's.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    match brain(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn brain(args: Args) -> anyhow::Result<()> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let params: Option<BrainParams> = match &args.config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Some(serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?)
        }
        None => None,
    };
    let key = args
        .key
        .or_else(|| std::env::var("SWARMSTEP_ATTACH_KEY").ok())
        .filter(|k| !k.is_empty())
        .context(
            "give the session's attach key with --key KEY or SWARMSTEP_ATTACH_KEY (it is `attach_key` in the answer to POST /v1/sessions)",
        )?;
    let cfg = AttachConfig {
        connect: args.connect,
        session: args.session,
        robot: args.robot,
        key,
        retry: Duration::from_millis(200),
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let report = runtime.block_on(remote::run(
        &cfg,
        move |setup| {
            let p = params.as_ref().unwrap_or(&setup.brain);
            SpikingBrain::new(p, &setup.colours, &setup.robot, setup.seed)
                .map_err(|e| e.to_string())
        },
        async {
            let _ = tokio::signal::ctrl_c().await;
        },
    ))?;
    eprintln!(
        "brain of {} detached after {} ticks (last tick {:?})",
        cfg.robot, report.ticks, report.last_tick
    );
    Ok(())
}
