//! `swarmstep bench`: every figure of issue 8 in one run — neuron updates per second, one
//! closed-loop robot step, the paper's experiment to 40 rewards, swarm scale, the HTTP API under
//! load and peak memory — printed for people and, with `--json`, as one JSON object on the last
//! line of stdout (the keys are a contract: scripts depend on them).
//!
//! Figures come from wall-clock timing of the real code paths (`SpikingBrain::step`,
//! `Experiment::step`, the real server on loopback); `--quick` runs each of them briefly, to
//! prove the harness works, and its figures are not benchmark figures.

pub mod http;
pub mod plot;
pub mod remote;
pub mod swarm;

use crate::session::{Experiment, ExperimentError, StopCondition};
use rayon::prelude::*;
use serde::Serialize;
use std::time::{Duration, Instant};
use swarmstep_proto::wire::TickEncoding;
use swarmstep_sdk::bench::{bench_neuron_updates, paper_brains, sample_frame};
use swarmstep_sdk::{Brain, BrainError};

/// Why a benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("brain: {0}")]
    Brain(#[from] BrainError),
    #[error("experiment: {0}")]
    Experiment(#[from] ExperimentError),
    #[error("the shipped preset {0} is missing")]
    MissingPreset(&'static str),
    #[error("io: {0}")]
    Io(#[from] std::io::Error),
    #[error("http: {0}")]
    Http(String),
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    #[error("remote brains: {0}")]
    Remote(String),
    #[error("plot: {0}")]
    Plot(String),
}

/// `swarmstep bench [--json] [--quick] [--only GROUP]`.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Print the figures as one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
    /// Run every figure briefly (seconds, not minutes): proves the harness works; the figures
    /// are not benchmark figures.
    #[arg(long)]
    pub quick: bool,
    /// Run one group of figures only; the JSON object then holds only that group's key.
    #[arg(long, value_enum)]
    pub only: Option<Only>,
    /// Write the plot of a tick's cost against the number of robots (the swarm figures) to
    /// FILE, an SVG document.
    #[arg(long, value_name = "FILE")]
    pub plot: Option<std::path::PathBuf>,
}

/// A group of figures `--only` can pick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Only {
    /// The neuron-update figures (`neuron_updates_per_s`), as compared with Brian2 and NEST
    /// by `bench/peers/run.sh`.
    Neurons,
    /// One closed-loop robot step and the paper's experiment (`robot_step_us`,
    /// `paper_sim1_40_rewards_s`).
    Paper,
    /// Swarm scale (`swarm`).
    Swarm,
    /// The HTTP API under load (`http_neuron_query_ms`).
    Http,
    /// Remote brains over Zenoh (`remote_tick_overhead_us`, `remote`), and Zenoh's own exchange
    /// beside them (`zenoh_exchange_us`).
    Remote,
}

/// How long and how large each figure's workload is.
#[derive(Debug, Clone)]
pub struct BenchPlan {
    /// Robot steps of the single brain.
    pub one_brain_steps: usize,
    /// Robot steps of each of the 1000 brains (one core, then all cores).
    pub thousand_brain_steps: usize,
    /// Ticks of the one-robot closed loop.
    pub robot_step_ticks: u64,
    /// Rewards `paper-sim1` is run to; the figure is scaled to 40 when this is fewer.
    pub paper_rewards: u32,
    /// Swarm sizes, and the wall time and tick budget of each.
    pub swarm_sizes: Vec<usize>,
    pub swarm_budget: Duration,
    pub swarm_max_ticks: u64,
    /// Remote-brain measurements; the first is the headline figure (2 robots, brains in process).
    pub remote: Vec<remote::Case>,
    /// Bare Zenoh exchanges measured for the floor under the remote figures.
    pub zenoh_exchanges: u64,
    pub http: http::HttpLoad,
}

impl BenchPlan {
    pub fn full() -> BenchPlan {
        BenchPlan {
            one_brain_steps: 20_000,
            thousand_brain_steps: 30,
            robot_step_ticks: 1_000,
            paper_rewards: 40,
            swarm_sizes: vec![2, 32, 256, 2048, 10_000, 50_000],
            swarm_budget: Duration::from_secs(15),
            swarm_max_ticks: 2_000,
            remote: remote_cases(2_000, 300, 100),
            zenoh_exchanges: 2_000,
            http: http::HttpLoad::full(),
        }
    }

    pub fn quick() -> BenchPlan {
        BenchPlan {
            one_brain_steps: 300,
            thousand_brain_steps: 1,
            robot_step_ticks: 30,
            paper_rewards: 2,
            swarm_sizes: vec![2, 32],
            swarm_budget: Duration::from_millis(500),
            swarm_max_ticks: 20,
            remote: remote_cases(30, 5, 0),
            zenoh_exchanges: 30,
            http: http::HttpLoad::quick(),
        }
    }
}

/// Remote robots, every brain asking for binary tick messages: 2 (one runner in this process —
/// the headline —, one `swarmstep-brain` process for both, one each), 32 (one process for all,
/// one each) and, with `ticks_256` > 0, 256 in one process, then again with JSON tick messages
/// (what a brain that does not ask gets, the Python one's).
fn remote_cases(ticks_2: u64, ticks_32: u64, ticks_256: u64) -> Vec<remote::Case> {
    use remote::{Case, Hosting};
    let case = |robots, hosting, ticks| Case {
        robots,
        hosting,
        ticks,
        encoding: TickEncoding::Binary,
    };
    let mut cases = vec![
        case(2, Hosting::InProcess, ticks_2),
        case(2, Hosting::OneProcess, ticks_2),
        case(2, Hosting::Processes, ticks_2),
        case(32, Hosting::OneProcess, ticks_32),
        case(32, Hosting::Processes, ticks_32),
    ];
    if ticks_256 > 0 {
        cases.push(case(256, Hosting::OneProcess, ticks_256));
        cases.push(Case {
            encoding: TickEncoding::Json,
            ..case(256, Hosting::OneProcess, ticks_256)
        });
    }
    cases
}

/// Neuron updates per second (neurons × Euler steps × robot steps / wall time).
#[derive(Debug, Clone, Serialize)]
pub struct NeuronUpdates {
    #[serde(rename = "1")]
    pub one: f64,
    #[serde(rename = "1000_one_core")]
    pub thousand_one_core: f64,
    #[serde(rename = "1000_all_cores")]
    pub thousand_all_cores: f64,
}

/// One swarm size.
#[derive(Debug, Clone, Serialize)]
pub struct SwarmFigure {
    pub robots: usize,
    pub ticks_per_s: f64,
    /// Simulated robot time (`timing.step_seconds` per tick) over wall time.
    pub real_time_factor: f64,
    /// Wall time of a tick divided by the robots (µs): what one robot-tick costs, everything
    /// included (sensing, brains, physics, chain, recording).
    pub us_per_robot_tick: f64,
    /// The brains' own floor at this size (µs of wall time per robot step): as many paper
    /// brains stepped on all cores with the bench's frame, nothing else.
    pub brain_floor_us: f64,
    /// `us_per_robot_tick / brain_floor_us`: how close the whole tick is to the brains' limit.
    pub floor_ratio: f64,
}

/// Median and 99th percentile (nearest rank).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
}

impl Percentiles {
    /// Nearest-rank percentiles of `samples` (`None` if there are none).
    pub fn of(samples: &mut [f64]) -> Option<Percentiles> {
        if samples.is_empty() {
            return None;
        }
        samples.sort_by(f64::total_cmp);
        let rank = |p: f64| {
            let k = (p / 100.0 * samples.len() as f64).ceil() as usize;
            samples[k.clamp(1, samples.len()) - 1]
        };
        Some(Percentiles {
            p50: rank(50.0),
            p99: rank(99.0),
        })
    }
}

/// Every figure; the field names are the JSON keys of `--json`.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub neuron_updates_per_s: NeuronUpdates,
    pub robot_step_us: f64,
    pub paper_sim1_40_rewards_s: f64,
    pub swarm: Vec<SwarmFigure>,
    /// Per tick of `paper-sim1` with both brains remote (Zenoh on loopback, brains in this
    /// process): remote tick − local tick (µs); see [`remote`].
    pub remote_tick_overhead_us: Option<Percentiles>,
    /// Every remote measurement (2 and 32 robots, brains in this process or one process each).
    pub remote: Vec<remote::RemoteFigure>,
    /// Zenoh's own query and reply on loopback, nothing else (µs): the floor under
    /// `remote_tick_overhead_us` on this machine ([`remote::zenoh_floor`]).
    pub zenoh_exchange_us: Option<Percentiles>,
    /// Zenoh's raw round trip of a tick-sized message under each of its latency settings, in
    /// the same run ([`remote::transport`]).
    pub zenoh_transport: Vec<remote::TransportFigure>,
    pub http_neuron_query_ms: Option<Percentiles>,
    pub peak_rss_mb: f64,
}

/// The neuron-update figures of `plan` (figure 1).
pub fn neuron_updates(
    plan: &BenchPlan,
    note: &mut dyn FnMut(String),
) -> Result<NeuronUpdates, BenchError> {
    let one = bench_neuron_updates(1, plan.one_brain_steps)?;
    note(format!(
        "neuron updates/s, 1 brain:             {}",
        giga(one)
    ));
    let thousand_one_core = bench_neuron_updates(1000, plan.thousand_brain_steps)?;
    note(format!(
        "neuron updates/s, 1000 brains, 1 core:  {}",
        giga(thousand_one_core)
    ));
    let thousand_all_cores = neuron_updates_parallel(1000, plan.thousand_brain_steps)?;
    note(format!(
        "neuron updates/s, 1000 brains, {} cores: {}",
        rayon::current_num_threads(),
        giga(thousand_all_cores)
    ));
    Ok(NeuronUpdates {
        one,
        thousand_one_core,
        thousand_all_cores,
    })
}

/// Run every figure of `plan`, reporting progress (one line per figure, for people) to `note`.
pub fn run(plan: &BenchPlan, note: &mut dyn FnMut(String)) -> Result<Report, BenchError> {
    let neuron_updates_per_s = neuron_updates(plan, note)?;
    let (robot_step_us, paper_sim1_40_rewards_s) = paper_figures(plan, note)?;
    let swarm = swarm_figures(plan, note)?;
    let load = http_figure(plan, note)?;
    let remote = remote_figures(plan, note)?;
    let zenoh_exchange_us = zenoh_floor(plan, note);
    let zenoh_transport = transport_table(plan, note);
    let peak_rss_mb = peak_rss(note);
    Ok(Report {
        neuron_updates_per_s,
        robot_step_us,
        paper_sim1_40_rewards_s,
        swarm,
        remote_tick_overhead_us: headline(&remote),
        remote,
        zenoh_exchange_us,
        zenoh_transport,
        http_neuron_query_ms: load.latency,
        peak_rss_mb,
    })
}

/// The headline remote figure: 2 robots, brains in this process.
fn headline(figures: &[remote::RemoteFigure]) -> Option<Percentiles> {
    figures
        .iter()
        .find(|f| f.robots == 2 && f.brains == remote::Hosting::InProcess)
        .map(|f| f.overhead_us)
}

/// One closed-loop robot step (µs) and `paper-sim1` to 40 rewards (s) (figure 2).
pub fn paper_figures(
    plan: &BenchPlan,
    note: &mut dyn FnMut(String),
) -> Result<(f64, f64), BenchError> {
    let robot_step_us = robot_step_us(plan.robot_step_ticks)?;
    note(format!(
        "closed-loop robot step (1 robot, sense + brain + physics): {robot_step_us:.1} µs"
    ));

    let (paper_s, paper_ticks) = paper_sim1_to_rewards(plan.paper_rewards)?;
    let paper_sim1_40_rewards_s = paper_s * 40.0 / f64::from(plan.paper_rewards);
    note(format!(
        "paper-sim1 to {} rewards: {paper_s:.2} s, {paper_ticks} ticks (real-time factor {:.0}){}",
        plan.paper_rewards,
        paper_ticks as f64 / paper_s.max(1e-9),
        if plan.paper_rewards == 40 {
            String::new()
        } else {
            format!(", scaled to 40 rewards: {paper_sim1_40_rewards_s:.2} s")
        }
    ));
    Ok((robot_step_us, paper_sim1_40_rewards_s))
}

/// Every swarm size of `plan` (figure 3).
pub fn swarm_figures(
    plan: &BenchPlan,
    note: &mut dyn FnMut(String),
) -> Result<Vec<SwarmFigure>, BenchError> {
    let mut swarm = Vec::new();
    for &n in &plan.swarm_sizes {
        let s = swarm::measure(n, plan.swarm_budget, plan.swarm_max_ticks)?;
        note(format!(
            "swarm of {:>5}: {:>9.2} ticks/s, real-time factor {:>8.2}, {} ticks, build {:.2} s, \
             {:.1} µs per robot-tick, brain floor {:.1} µs (ratio {:.2}), RSS {:.0} MB",
            n,
            s.figure.ticks_per_s,
            s.figure.real_time_factor,
            s.ticks,
            s.build_s,
            s.figure.us_per_robot_tick,
            s.figure.brain_floor_us,
            s.figure.floor_ratio,
            rss_mb("VmRSS:").unwrap_or(f64::NAN),
        ));
        swarm.push(s.figure);
    }
    Ok(swarm)
}

/// Neuron queries under load (figure 5).
pub fn http_figure(
    plan: &BenchPlan,
    note: &mut dyn FnMut(String),
) -> Result<http::LoadResult, BenchError> {
    let load = http::neuron_query_latency(&plan.http)?;
    note(format!(
        "HTTP neuron queries: {} requests from {} clients in {:.1} s while {} sessions free-run \
         (the first advanced {} ticks): p50 {:.2} ms, p99 {:.2} ms; sessions unchanged by the \
         load: {}",
        load.requests,
        plan.http.clients,
        load.load_s,
        plan.http.sessions,
        load.session_ticks,
        load.latency.map_or(f64::NAN, |p| p.p50),
        load.latency.map_or(f64::NAN, |p| p.p99),
        load.sessions_unchanged,
    ));
    Ok(load)
}

/// Zenoh's own exchange (the floor under the remote figures), or `None` with a note saying why.
fn zenoh_floor(plan: &BenchPlan, note: &mut dyn FnMut(String)) -> Option<Percentiles> {
    match remote::zenoh_floor(plan.zenoh_exchanges) {
        Ok(p) => {
            note(format!(
                "Zenoh alone (a query and its reply on loopback, empty answer, {} exchanges): \
                 round trip p50 {:.0} µs, p99 {:.0} µs: the floor under the remote figures",
                plan.zenoh_exchanges, p.p50, p.p99
            ));
            Some(p)
        }
        Err(e) => {
            note(format!("Zenoh alone: not measured: {e}"));
            None
        }
    }
}

/// Zenoh's raw round trip under each combination of its latency settings: a query and its
/// reply, and a publication and one back, each with and without `express`, with the
/// `lowlatency` transport off and on. A combination that cannot run is said, and left out.
fn transport_table(plan: &BenchPlan, note: &mut dyn FnMut(String)) -> Vec<remote::TransportFigure> {
    let mut out = Vec::new();
    for exchange in [remote::Exchange::Query, remote::Exchange::Put] {
        for lowlatency in [false, true] {
            for express in [false, true] {
                let what = format!(
                    "{:?}{}{}",
                    exchange,
                    if express { ", express" } else { "" },
                    if lowlatency {
                        ", lowlatency transport"
                    } else {
                        ""
                    }
                )
                .to_lowercase();
                match remote::transport(exchange, express, lowlatency, plan.zenoh_exchanges) {
                    Ok(f) => {
                        note(format!(
                            "Zenoh round trip, 256 B each way ({what}): p50 {:.0} µs, p99 {:.0} µs",
                            f.round_trip_us.p50, f.round_trip_us.p99
                        ));
                        out.push(f);
                    }
                    Err(e) => note(format!("Zenoh round trip ({what}): not measured: {e}")),
                }
            }
        }
    }
    out
}

/// Remote brains over Zenoh (figure 4). A case that cannot run (e.g. `swarmstep-brain` not
/// built) is reported and left out; the headline case must run.
pub fn remote_figures(
    plan: &BenchPlan,
    note: &mut dyn FnMut(String),
) -> Result<Vec<remote::RemoteFigure>, BenchError> {
    let mut figures = Vec::new();
    for &case in &plan.remote {
        let hosting = case.hosting.words();
        match remote::tick_overhead(case) {
            Ok(f) => {
                note(format!(
                    "remote brains ({} robots, {hosting}, {} tick messages, Zenoh on loopback, {} \
                     ticks): overhead (remote tick − local tick) p50 {:.0} µs ({:.1} µs per \
                     robot), p99 {:.0} µs; round trip p50 {:.0} µs, p99 {:.0} µs",
                    case.robots,
                    case.encoding.name(),
                    case.ticks,
                    f.overhead_us.p50,
                    f.overhead_per_robot_us_p50,
                    f.overhead_us.p99,
                    f.round_trip_us.p50,
                    f.round_trip_us.p99,
                ));
                figures.push(f);
            }
            Err(e) if !(case.robots == 2 && case.hosting == remote::Hosting::InProcess) => {
                note(format!(
                    "remote brains ({} robots, {hosting}): skipped: {e}",
                    case.robots
                ));
            }
            Err(e) => return Err(e),
        }
    }
    Ok(figures)
}

/// `--plot FILE`: the swarm figures' cost plot.
fn write_plot(
    args: &BenchArgs,
    swarm: &[SwarmFigure],
    note: &mut dyn FnMut(String),
) -> Result<(), BenchError> {
    let Some(file) = &args.plot else {
        return Ok(());
    };
    let svg = plot::swarm_cost_svg(swarm)
        .ok_or_else(|| BenchError::Plot("the plot needs at least two swarm sizes".into()))?
        .map_err(|e| BenchError::Plot(e.to_string()))?;
    std::fs::write(file, svg)
        .map_err(|e| BenchError::Plot(format!("cannot write {}: {e}", file.display())))?;
    note(format!(
        "plot of the cost against robots: {}",
        file.display()
    ));
    Ok(())
}

fn peak_rss(note: &mut dyn FnMut(String)) -> f64 {
    let peak_rss_mb = rss_mb("VmHWM:").unwrap_or(f64::NAN);
    note(format!("peak RSS: {peak_rss_mb:.0} MB"));
    peak_rss_mb
}

/// `swarmstep bench`: progress on stderr, the figures on stdout. `None` when `--only` ran a
/// part of the figures.
pub fn command(args: &BenchArgs) -> Result<Option<Report>, BenchError> {
    let plan = if args.quick {
        BenchPlan::quick()
    } else {
        BenchPlan::full()
    };
    let human = !args.json;
    // Every wall-clock figure carries the load average it was measured under: on a shared
    // machine that is what makes two runs comparable.
    let mut note = |line: String| {
        let line = match load_average() {
            Some(load) => format!("{line}  [load {load}]"),
            None => line,
        };
        if human {
            println!("{line}");
        } else {
            eprintln!("{line}");
        }
    };
    if let Some(file) = &args.plot
        && !matches!(args.only, None | Some(Only::Swarm))
    {
        return Err(BenchError::Plot(format!(
            "{}: the plot needs the swarm figures; drop --only or give --only swarm",
            file.display()
        )));
    }
    let Some(only) = args.only else {
        let report = run(&plan, &mut note)?;
        write_plot(args, &report.swarm, &mut note)?;
        if args.json {
            println!("{}", serde_json::to_string(&report)?);
        }
        return Ok(Some(report));
    };
    let json = match only {
        Only::Neurons => serde_json::json!({
            "neuron_updates_per_s": neuron_updates(&plan, &mut note)?,
        }),
        Only::Paper => {
            let (step, paper) = paper_figures(&plan, &mut note)?;
            serde_json::json!({ "robot_step_us": step, "paper_sim1_40_rewards_s": paper })
        }
        Only::Swarm => {
            let swarm = swarm_figures(&plan, &mut note)?;
            write_plot(args, &swarm, &mut note)?;
            serde_json::json!({ "swarm": swarm })
        }
        Only::Http => serde_json::json!({
            "http_neuron_query_ms": http_figure(&plan, &mut note)?.latency,
        }),
        Only::Remote => {
            let figures = remote_figures(&plan, &mut note)?;
            serde_json::json!({
                "remote_tick_overhead_us": headline(&figures),
                "remote": figures,
                "zenoh_exchange_us": zenoh_floor(&plan, &mut note),
                "zenoh_transport": transport_table(&plan, &mut note),
            })
        }
    };
    let json = match json {
        serde_json::Value::Object(mut m) => {
            m.insert("peak_rss_mb".into(), peak_rss(&mut note).into());
            serde_json::Value::Object(m)
        }
        other => other,
    };
    if args.json {
        println!("{json}");
    }
    Ok(None)
}

fn giga(x: f64) -> String {
    format!("{:.3} G", x / 1e9)
}

/// Like `swarmstep_sdk::bench::bench_neuron_updates`, with the brains of each robot step spread
/// over rayon's pool (all cores).
fn neuron_updates_parallel(brains: usize, steps: usize) -> Result<f64, BenchError> {
    Ok(brains_on_all_cores(brains, steps)?.0)
}

/// Step `brains` paper brains `steps` robot steps with the bench's frame, spread over rayon's
/// pool: neuron updates per second, and wall time per robot step of one brain (µs).
pub fn brains_on_all_cores(brains: usize, steps: usize) -> Result<(f64, f64), BenchError> {
    let mut bs = paper_brains(brains)?;
    let mut frames: Vec<_> = bs.iter().map(|b| sample_frame(b.robot(), 0)).collect();
    let per_step = bs.first().map_or(0, |b| b.neuron_updates_per_step());
    let start = Instant::now();
    for t in 0..steps {
        bs.par_iter_mut()
            .zip(frames.par_iter_mut())
            .for_each(|(b, f)| {
                f.tick = t as u64;
                std::hint::black_box(b.step(f));
            });
    }
    let secs = start.elapsed().as_secs_f64().max(1e-9);
    let robot_steps = (brains * steps).max(1) as f64;
    Ok((
        per_step as f64 * robot_steps / secs,
        secs * 1e6 / robot_steps,
    ))
}

fn paper_sim1() -> Result<swarmstep_proto::ScenarioConfig, BenchError> {
    crate::presets::get("paper-sim1").ok_or(BenchError::MissingPreset("paper-sim1"))
}

/// Mean wall time (µs) of one tick of `paper-sim1` with its first robot only: one robot step of
/// one paper brain in closed loop (sensor frame from the arena, brain, wheels, physics).
fn robot_step_us(ticks: u64) -> Result<f64, BenchError> {
    let mut cfg = paper_sim1()?;
    cfg.robots.truncate(1);
    let mut exp = Experiment::new(cfg, 1)?;
    for _ in 0..5 {
        exp.step()?;
    }
    let start = Instant::now();
    for _ in 0..ticks {
        exp.step()?;
    }
    Ok(start.elapsed().as_secs_f64() * 1e6 / ticks.max(1) as f64)
}

/// Wall time (s) and ticks of `paper-sim1` (its own seed) to `rewards` rewards.
fn paper_sim1_to_rewards(rewards: u32) -> Result<(f64, u64), BenchError> {
    let cfg = paper_sim1()?;
    let seed = cfg.seed;
    let start = Instant::now();
    let mut exp = Experiment::new(cfg, seed)?;
    while !exp.reached(StopCondition::Rewards(rewards))
        && !exp.reached(StopCondition::Ticks(crate::cli::run::DEFAULT_MAX_TICKS))
    {
        exp.step()?;
    }
    Ok((start.elapsed().as_secs_f64(), exp.tick()))
}

/// The 1-, 5- and 15-minute load averages (/proc/loadavg); `None` off Linux.
pub fn load_average() -> Option<String> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let fields: Vec<&str> = text.split_whitespace().take(3).collect();
    (fields.len() == 3).then(|| fields.join(" "))
}

/// A `kB` line of /proc/self/status (`VmHWM:` peak, `VmRSS:` now) in MB; `None` off Linux.
pub fn rss_mb(key: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kb: f64 = line[key.len()..]
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let mut v: Vec<f64> = (1..=100).rev().map(f64::from).collect();
        let p = Percentiles::of(&mut v).expect("some");
        assert_eq!((p.p50, p.p99), (50.0, 99.0));
        let p = Percentiles::of(&mut [3.0]).expect("one");
        assert_eq!((p.p50, p.p99), (3.0, 3.0));
        assert!(Percentiles::of(&mut []).is_none());
    }

    #[test]
    fn peak_rss_is_read_on_linux() {
        if cfg!(target_os = "linux") {
            assert!(rss_mb("VmHWM:").is_some_and(|mb| mb > 0.0));
            let load = load_average().expect("a load average");
            assert_eq!(load.split(' ').count(), 3, "{load}");
            assert!(load.split(' ').all(|x| x.parse::<f64>().is_ok()), "{load}");
        }
    }
}
