//! `swarmstep-brain`: runs the reference spiking brain for one or more robots of a session, from
//! one process attached to the server over Zenoh (docs/PROTOCOL.md). Arguments only; the work is
//! in `swarmstep_sdk::remote`.

use anyhow::Context;
use clap::Parser;
use std::path::PathBuf;
use std::time::Duration;
use swarmstep_proto::BrainParams;
use swarmstep_proto::wire::TickEncoding;
use swarmstep_sdk::SpikingBrain;
use swarmstep_sdk::remote::{self, AttachConfig};

#[derive(Debug, Parser)]
#[command(
    version,
    about = "Run the reference spiking brain of robots of a session over Zenoh (one process, one exchange per tick)"
)]
struct Args {
    /// Zenoh endpoint of the server (or of a router in between), e.g. tcp/127.0.0.1:7447
    /// (repeatable). A dropped connection is retried until it is back.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    connect: Vec<String>,
    /// Session id, e.g. s1.
    #[arg(long)]
    session: String,
    /// Robots to serve, e.g. r1,r2 (repeatable).
    #[arg(long, value_delimiter = ',', required_unless_present_any = ["robot", "all"])]
    robots: Vec<String>,
    /// One robot to serve (the same as --robots R).
    #[arg(long, conflicts_with = "robots")]
    robot: Option<String>,
    /// Serve every remote robot of the session.
    #[arg(long, conflicts_with_all = ["robots", "robot"])]
    all: bool,
    /// Replace the robots' current brains (they are fenced: docs/PROTOCOL.md, "Taking over").
    #[arg(long)]
    take_over: bool,
    /// How long the session's token may be missing, while connected, before this brain ends
    /// (a router or server restart takes it away for a while).
    #[arg(long, value_name = "SECONDS", default_value_t = 3.0)]
    session_grace: f64,
    /// The session's attach key (`attach_key` in the answer to POST /v1/sessions); default: the
    /// SWARMSTEP_ATTACH_KEY environment variable.
    #[arg(long, value_name = "KEY")]
    key: Option<String>,
    /// Brain parameters (JSON, `BrainParams`) instead of the session's.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// How to ask for each tick's frames and to answer them: `binary` (docs/PROTOCOL.md, "Binary
    /// tick messages") or `json`, as every other message.
    #[arg(long, value_name = "ENCODING", value_parser = ["binary", "json"], default_value = "binary")]
    tick_encoding: String,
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
    if !(args.session_grace.is_finite() && args.session_grace >= 0.0) {
        anyhow::bail!("--session-grace: give a number of seconds >= 0");
    }
    let mut cfg = AttachConfig::new(
        args.connect,
        &args.session,
        args.robot.into_iter().chain(args.robots).collect(),
        &key,
    );
    cfg.all = args.all;
    cfg.take_over = args.take_over;
    cfg.retry = Duration::from_millis(200);
    cfg.session_grace = Duration::from_secs_f64(args.session_grace);
    cfg.tick_encoding = match args.tick_encoding.as_str() {
        "json" => TickEncoding::Json,
        _ => TickEncoding::Binary,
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
    let why = match report.ended {
        remote::Ended::Stopped => "stopped",
        remote::Ended::SessionEnded => "the session ended",
        remote::Ended::TakenOver => "another brain took over its robots",
    };
    eprintln!(
        "brain {} detached ({why}) after {} robot steps (last ticks {:?})",
        report.brain, report.ticks, report.last_tick
    );
    Ok(())
}
