//! The experiment's bookkeeping checked against itself: over many random layouts and seeds,
//! every completed chain is one reward, one learning signal in the brains' frames, one recorded
//! cycle and one reach of the chain's last colour, and a run to N rewards stops at exactly N.

use super::{Experiment, StopCondition};
use crate::presets;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rayon::prelude::*;
use swarmstep_proto::ScenarioConfig;

/// Runs of the property (each a random layout and seed).
const RUNS: u64 = 1000;
/// Ticks of each run: enough for several chains with robots parked on their own targets.
const TICKS: u64 = 120;

/// A random layout: a preset with as many robots as colours (or the paper's), each robot started
/// on a target (so that parked robots complete chains as fast as the rules allow) or anywhere.
fn layout(case: u64) -> (ScenarioConfig, u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(case);
    let names = [
        "swarm-3x3",
        "swarm-4x4",
        "swarm-2x3",
        "paper-sim1",
        "swarm-3x6",
    ];
    let name = names[(rng.next_u64() % names.len() as u64) as usize];
    let mut cfg = presets::get(name).expect("a shipped preset");
    let n = cfg.targets.len();
    let offset = rng.next_u64() as usize;
    let parked = !rng.next_u64().is_multiple_of(4);
    for (i, r) in cfg.robots.iter_mut().enumerate() {
        if parked {
            let t = &cfg.targets[(i + offset) % n];
            r.x = t.x;
            r.y = t.y;
        }
        r.heading = (rng.next_u64() % 6283) as f32 / 1000.0;
    }
    (cfg, rng.next_u64() % 1000)
}

/// The four counts of one run: rewards, learning signals, cycles, completions.
#[derive(Debug, PartialEq, Eq)]
struct Counts {
    rewards: u64,
    learning_signals: u64,
    bias_rows: u64,
    cycles: u64,
    completions: u64,
}

fn counts(exp: &Experiment, learning_signals: u64) -> Counts {
    let h = exp.history();
    let last = h.colours().len() - 1;
    Counts {
        rewards: u64::from(exp.rewards()),
        learning_signals,
        bias_rows: h.rewards().len() as u64,
        cycles: h.cycles_completed(),
        completions: (0..h.robots().len())
            .map(|r| u64::from(h.reached(r, last)))
            .sum(),
    }
}

#[test]
fn every_completed_chain_is_one_reward_one_signal_one_cycle_one_completion() {
    let failures: Vec<String> = (0..RUNS)
        .into_par_iter()
        .filter_map(|case| {
            let (cfg, seed) = layout(case);
            let name = cfg.name.clone();
            let mut exp = match Experiment::new(cfg, seed) {
                Ok(e) => e,
                // A robot started on a target can overlap a wall or another robot: such a
                // layout is refused before it runs, which is not the property under test.
                Err(_) => return None,
            };
            let mut signals = 0u64;
            let mut completed_before = 0u32;
            while exp.tick() < TICKS {
                let pending = exp.begin_tick();
                // The automatic reward reaches every robot's frame as one signal of +1.
                let per_frame: Vec<usize> = pending
                    .frames
                    .iter()
                    .map(|f| f.signals.iter().filter(|&&v| v == 1.0).count())
                    .collect();
                if per_frame.iter().any(|&c| c != per_frame[0]) {
                    return Some(format!(
                        "case {case} ({name}): rewards differ between robots"
                    ));
                }
                signals += per_frame[0] as u64;
                exp.finish_tick(pending, Default::default())
                    .expect("a local run advances");
                let completed = exp.world().rewards();
                if completed > completed_before + 1 {
                    return Some(format!(
                        "case {case} ({name}): {} chains completed in tick {}",
                        completed - completed_before,
                        exp.tick() - 1
                    ));
                }
                completed_before = completed;
            }
            // A chain completed in the last tick is delivered (and its cycle recorded, with the
            // reward's event) at the next one.
            let due = u64::from(exp.world().rewards()) - u64::from(exp.rewards());
            let c = counts(&exp, signals);
            let agree = c.learning_signals == c.rewards
                && c.bias_rows == c.rewards
                && c.cycles == c.rewards
                && c.completions == c.rewards + due
                && due <= 1;
            (!agree).then(|| format!("case {case} ({name}, seed {seed}): {c:?}, due {due}"))
        })
        .collect();
    assert!(
        failures.is_empty(),
        "{} of {RUNS} runs: {failures:#?}",
        failures.len()
    );
}

#[test]
fn a_run_to_n_rewards_stops_at_exactly_n() {
    // The layout of the report: swarm-3x3 seed 46 overshot 100 rewards (103, 66 cycles).
    let mut exp = Experiment::new(presets::get("swarm-3x3").expect("preset"), 46).expect("exp");
    while !exp.reached(StopCondition::Rewards(100)) {
        exp.step().expect("step");
    }
    let s = exp.summary();
    assert_eq!(s.rewards, 100);
    assert_eq!(s.cycles.completed, 100);
    assert!(
        s.cycles.lengths.iter().all(|&l| l >= 3),
        "{:?}",
        s.cycles.lengths
    );
}

#[test]
fn parked_robots_complete_at_most_one_target_per_tick() {
    // Every robot of swarm-3x3 on its own target: the chain can complete only every third tick.
    let mut cfg = presets::get("swarm-3x3").expect("preset");
    for (r, t) in cfg.robots.iter_mut().zip(cfg.targets.clone()) {
        r.x = t.x;
        r.y = t.y;
    }
    let mut exp = Experiment::new(cfg, 1).expect("exp");
    let mut reaches_per_tick = Vec::new();
    for _ in 0..30 {
        let events = exp.step().expect("step");
        reaches_per_tick.push(
            events
                .iter()
                .filter(|e| matches!(e, swarmstep_proto::Event::TargetReached { .. }))
                .count(),
        );
    }
    assert!(
        reaches_per_tick.iter().all(|&n| n <= 1),
        "{reaches_per_tick:?}"
    );
    assert!(
        reaches_per_tick.iter().sum::<usize>() >= 3,
        "parked robots reached their targets: {reaches_per_tick:?}"
    );
}

#[test]
fn rewards_are_derived_and_injected_signals_are_ground_state() {
    // Every robot of swarm-3x3 on its own target: chains complete within a few ticks.
    let mut cfg = presets::get("swarm-3x3").expect("preset");
    for (r, t) in cfg.robots.iter_mut().zip(cfg.targets.clone()) {
        r.x = t.x;
        r.y = t.y;
    }
    let punish = swarmstep_proto::SignalRecord {
        tick: 7,
        value: -0.5,
        robots: vec!["r2".into()],
    };
    let run = |inject: bool| {
        let mut exp = Experiment::new(cfg.clone(), 3).expect("exp");
        if inject {
            exp.inject(punish.clone()).expect("a signal for tick 7");
        }
        // (tick a chain completed in, tick whose frames carried a +1)
        let (mut completed, mut delivered) = (Vec::new(), Vec::new());
        while exp.tick() < 60 {
            let pending = exp.begin_tick();
            if pending.frames.iter().all(|f| f.signals.contains(&1.0)) {
                delivered.push(pending.tick);
            }
            let before = exp.world().rewards();
            exp.finish_tick(pending, Default::default())
                .expect("a local run advances");
            if exp.world().rewards() > before {
                completed.push(exp.tick() - 1);
            }
        }
        (exp, completed, delivered)
    };
    let (plain, completed, delivered) = run(false);
    assert!(completed.len() >= 2, "chains completed: {completed:?}");
    // Each reward reaches the frames of the tick after its chain completed, and is derived:
    // nothing of it is in the signal log.
    let due: Vec<u64> = completed
        .iter()
        .map(|t| t + 1)
        .filter(|t| *t < 60)
        .collect();
    assert_eq!(delivered, due);
    assert!(plain.signals().is_empty(), "{:?}", plain.signals());
    // An injected signal is ground state: it is the log, and the log with the config and seed
    // gives the run again; without it, the run is another.
    let (with, _, _) = run(true);
    assert_eq!(with.signals(), std::slice::from_ref(&punish));
    let (again, _, _) = run(true);
    assert_eq!(again.state_hash(), with.state_hash());
    assert_ne!(plain.state_hash(), with.state_hash());
}
