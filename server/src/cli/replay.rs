//! `swarmstep replay FILE`: run a replay bundle (`replay.json`, from `--out DIR`, a session's
//! export or the page) again, every brain in-process, to the tick it was taken at, and check the
//! state hash against the one it recorded.

use super::run::print_human;
use crate::session::Experiment;
use anyhow::{Context, bail};
use std::path::PathBuf;
use swarmstep_proto::RunSummary;
use swarmstep_proto::config::BrainHost;
use swarmstep_proto::replay::ReplayBundle;

#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The replay bundle (`replay.json` of an export).
    pub file: PathBuf,
    /// Write the replayed run's export files (CSV, JSON, SVG) to this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the replayed run's summary as one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// How a replay compared with the run it reproduces.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// The same state hash, bit for bit.
    Same,
    /// The bundle's hash left out a remote brain whose digest could not be had: nothing to
    /// compare with.
    Unchecked,
}

/// Replay `bundle` to its tick with every brain in-process (a remote brain gives the same bits as
/// the same brain in-process: the determinism invariant).
pub fn replay(bundle: &ReplayBundle) -> anyhow::Result<Experiment> {
    let mut cfg = bundle.config.clone();
    for host in cfg.brains.values_mut() {
        *host = BrainHost::Local;
    }
    let mut exp = Experiment::new(cfg, bundle.seed)?;
    for s in &bundle.signals {
        exp.inject(s.clone())?;
    }
    while exp.tick() < bundle.ticks {
        exp.step()?;
    }
    Ok(exp)
}

/// Compare a replayed run's summary with its bundle; an error says what differs.
pub fn verdict(bundle: &ReplayBundle, summary: &RunSummary) -> anyhow::Result<Verdict> {
    if bundle.state_hash_complete && summary.state_hash != bundle.state_hash {
        bail!(
            "the replay's state hash {} differs from the run's {} at tick {} ({} rewards replayed, {} in the run): {}",
            summary.state_hash,
            bundle.state_hash,
            bundle.ticks,
            summary.rewards,
            bundle.rewards,
            version_note(bundle)
        );
    }
    if summary.rewards != bundle.rewards {
        bail!(
            "the replay delivered {} rewards by tick {}, the run {}: {}",
            summary.rewards,
            bundle.ticks,
            bundle.rewards,
            version_note(bundle)
        );
    }
    Ok(if bundle.state_hash_complete {
        Verdict::Same
    } else {
        Verdict::Unchecked
    })
}

fn version_note(bundle: &ReplayBundle) -> String {
    let here = env!("CARGO_PKG_VERSION");
    if bundle.swarmstep_version == here {
        "the run is not reproduced (same swarmstep version: please report it)".to_string()
    } else {
        format!(
            "the run was made by swarmstep {}, this is {here}; results are bit-exact within one version",
            bundle.swarmstep_version
        )
    }
}

pub fn replay_command(args: &ReplayArgs) -> anyhow::Result<RunSummary> {
    let bytes = std::fs::read(&args.file)
        .with_context(|| format!("reading replay bundle {}", args.file.display()))?;
    let bundle = swarmstep_proto::replay::decode(&bytes)
        .with_context(|| format!("replay bundle {} is invalid", args.file.display()))?;
    let here = env!("CARGO_PKG_VERSION");
    if bundle.swarmstep_version != here {
        eprintln!(
            "swarmstep replay: {} was made by swarmstep {}, this is {here}",
            args.file.display(),
            bundle.swarmstep_version
        );
    }
    let exp = replay(&bundle)?;
    let summary = exp.summary();
    if let Some(dir) = &args.out {
        crate::export::write_all(&exp, &summary, dir)
            .with_context(|| format!("writing results to {}", dir.display()))?;
    }
    let verdict = verdict(&bundle, &summary);
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        print_human(&summary, args.out.as_deref());
    }
    match verdict? {
        Verdict::Same => eprintln!(
            "swarmstep replay: reproduced: tick {}, {} rewards, state hash {}",
            bundle.ticks, bundle.rewards, bundle.state_hash
        ),
        Verdict::Unchecked => eprintln!(
            "swarmstep replay: ran to tick {} ({} rewards); not checked: the run's state hash left out a remote brain",
            bundle.ticks, bundle.rewards
        ),
    }
    Ok(summary)
}
