//! Swarm scale: ticks per second and real-time factor of `presets::scaled_swarm(n)` with every
//! brain in-process, using every core rayon has (brains are stepped in parallel within a tick).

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
/// passed or `max_ticks` are done (at least one).
pub fn measure(robots: usize, budget: Duration, max_ticks: u64) -> Result<SwarmRun, BenchError> {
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
        },
        ticks,
        build_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// State hash of a 32-robot scaled swarm after `ticks` ticks, stepped on a pool of
    /// `threads` threads.
    fn hash_with_threads(threads: usize, ticks: u64) -> String {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool");
        pool.install(|| {
            let mut exp = Experiment::new(scaled_swarm(32), 7).expect("a swarm of 32");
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
