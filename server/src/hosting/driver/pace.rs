//! Real-time pacing of a run: when the next tick of a paced run is due on the wall clock.
//!
//! *Invariant*: pacing decides only *when* a tick runs, never what it computes — a paced run
//! and an unpaced one of the same ground state end in the same `state_hash`. The session's
//! thread waits for a due tick on its command channel, so commands are answered at once.

use std::time::{Duration, Instant};

/// One robot step per `step_seconds / factor` of wall time.
#[derive(Debug, Clone)]
pub(crate) struct Pacer {
    factor: f64,
    interval: Duration,
    /// When the last tick of the run was due (`None`: no tick yet, the next is due now).
    last: Option<Instant>,
}

/// The longest wait a pace may ask for between two ticks (a factor so small that a tick would
/// come later than this waits this long, then asks again).
const LONGEST_WAIT: Duration = Duration::from_secs(24 * 3600);

impl Pacer {
    /// A pacer at `factor` (> 0, finite; checked by the API) for robot steps of `step_seconds`.
    pub fn new(factor: f64, step_seconds: f32) -> Pacer {
        Pacer {
            factor,
            interval: interval(factor, step_seconds),
            last: None,
        }
    }

    pub fn factor(&self) -> f64 {
        self.factor
    }

    /// Change the factor; the next tick is due one new interval after the last one.
    pub fn set(&mut self, factor: f64, step_seconds: f32) {
        self.factor = factor;
        self.interval = interval(factor, step_seconds);
    }

    /// How long until the next tick is due (`None`: it is due now).
    pub fn wait(&self, now: Instant) -> Option<Duration> {
        let due = self.last?.checked_add(self.interval)?;
        due.checked_duration_since(now).filter(|d| !d.is_zero())
    }

    /// A tick ran at `now`. On schedule (within one interval), the schedule is kept, so the rate
    /// is the pace however long a tick takes; further behind, it starts again from `now`
    /// rather than running a burst of ticks to catch up.
    pub fn ticked(&mut self, now: Instant) {
        let due = self
            .last
            .and_then(|l| l.checked_add(self.interval))
            .unwrap_or(now);
        let late = now.saturating_duration_since(due);
        self.last = Some(if late > self.interval { now } else { due });
    }
}

fn interval(factor: f64, step_seconds: f32) -> Duration {
    Duration::try_from_secs_f64(f64::from(step_seconds) / factor)
        .map_or(LONGEST_WAIT, |d| d.min(LONGEST_WAIT))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_tick_is_due_at_once_and_the_next_one_interval_later() {
        let t0 = Instant::now();
        let mut p = Pacer::new(2.0, 1.0);
        assert_eq!(p.wait(t0), None);
        p.ticked(t0);
        assert_eq!(p.wait(t0), Some(Duration::from_millis(500)));
        assert_eq!(p.wait(t0 + Duration::from_millis(500)), None);
    }

    #[test]
    fn a_slow_tick_keeps_the_schedule_and_a_long_stall_does_not_burst() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        // 125 ms a tick (0.125 is exact in binary, so the durations compare exactly).
        let mut p = Pacer::new(1.0, 0.125);
        p.ticked(t0);
        // Ran 30 ms late: the next is still due on the schedule (t0 + 250 ms).
        p.ticked(t0 + ms(155));
        assert_eq!(p.wait(t0 + ms(155)), Some(ms(95)));
        // A stall of a second: start again from there, one interval on.
        p.ticked(t0 + ms(1200));
        assert_eq!(p.wait(t0 + ms(1200)), Some(ms(125)));
    }

    #[test]
    fn a_new_factor_counts_from_the_last_tick() {
        let t0 = Instant::now();
        let mut p = Pacer::new(0.25, 1.0); // 4 s a tick
        p.ticked(t0);
        p.set(10.0, 1.0); // 100 ms a tick
        assert_eq!(p.factor(), 10.0);
        assert_eq!(p.wait(t0), Some(Duration::from_millis(100)));
        assert_eq!(p.wait(t0 + Duration::from_secs(1)), None);
    }

    #[test]
    fn a_tiny_factor_waits_at_most_a_day() {
        let t0 = Instant::now();
        let mut p = Pacer::new(1e-300, 1.0);
        p.ticked(t0);
        assert_eq!(p.wait(t0), Some(LONGEST_WAIT));
    }
}
