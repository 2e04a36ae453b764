//! Swarm scale: ticks per second and real-time factor of `presets::scaled_swarm(n)` with every
//! brain in-process, using every core rayon has (brains are stepped in parallel within a tick),
//! next to the brains' own floor at the same size (the same number of brains stepped alone).

use super::{BenchError, SwarmFigure};
use crate::presets::scaled_swarm;
use crate::session::Experiment;
use std::time::{Duration, Instant};

/// One swarm measurement: the figure, and what it took.
#[derive(Debug, Clone)]
pub struct SwarmRun {
    pub figure: SwarmFigure,
    /// Ticks timed (after one warm-up tick).
    pub ticks: u64,
    /// Wall time to build the world and the brains (s).
    pub build_s: f64,
}

/// Build a swarm of `robots`, step it once to warm up, then time ticks until `budget` has
/// passed or `max_ticks` are done (at least one); then the brains' floor: as many brains alone,
/// for as many robot steps as fit in a quarter of the budget (at least two).
pub fn measure(robots: usize, budget: Duration, max_ticks: u64) -> Result<SwarmRun, BenchError> {
    let run = measure_swarm(robots, budget, max_ticks)?;
    let per_tick = run.figure.us_per_robot_tick * robots as f64;
    let steps = ((budget.as_secs_f64() * 1e6 / 4.0 / per_tick.max(1.0)) as usize).clamp(2, 200);
    let (_, floor) = super::brains_on_all_cores(robots, steps)?;
    let mut run = run;
    run.figure.brain_floor_us = floor;
    run.figure.floor_ratio = run.figure.us_per_robot_tick / floor.max(1e-9);
    Ok(run)
}

fn measure_swarm(robots: usize, budget: Duration, max_ticks: u64) -> Result<SwarmRun, BenchError> {
    let cfg = scaled_swarm(robots);
    let step_seconds = f64::from(cfg.timing.step_seconds);
    let built = Instant::now();
    let mut exp = Experiment::new(cfg, 1)?;
    let build_s = built.elapsed().as_secs_f64();
    exp.step()?;
    let start = Instant::now();
    let mut ticks = 0;
    while ticks == 0 || (ticks < max_ticks && start.elapsed() < budget) {
        exp.step()?;
        ticks += 1;
    }
    let ticks_per_s = ticks as f64 / start.elapsed().as_secs_f64().max(1e-9);
    Ok(SwarmRun {
        figure: SwarmFigure {
            robots,
            ticks_per_s,
            real_time_factor: ticks_per_s * step_seconds,
            us_per_robot_tick: 1e6 / ticks_per_s / robots.max(1) as f64,
            brain_floor_us: f64::NAN,
            floor_ratio: f64::NAN,
        },
        ticks,
        build_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// State hash of an 80-robot scaled swarm after `ticks` ticks, stepped on a pool of
    /// `threads` threads (80 is above the size from which the arena spreads its per-robot work
    /// over the pool too).
    fn hash_with_threads(threads: usize, ticks: u64) -> String {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool");
        pool.install(|| {
            let mut exp = Experiment::new(scaled_swarm(80), 7).expect("a swarm of 80");
            for _ in 0..ticks {
                exp.step().expect("a tick");
            }
            exp.state_hash()
        })
    }

    #[test]
    fn a_swarm_is_bit_identical_whatever_the_thread_count() {
        assert_eq!(hash_with_threads(1, 12), hash_with_threads(2, 12));
    }
}
