//! What a tick costs more when brains are remote: `paper-sim1` with both brains attached over
//! real Zenoh on loopback (the server's peer session and two `swarmstep_sdk::remote` runners,
//! all in this process, each runner with its own client session), against the same ticks with
//! both brains local.
//!
//! The figure is, per tick, the round trip the server waits for (every frame out to the last
//! command in) minus the longest brain step inside it (timed in the runners): what the link —
//! JSON, Zenoh, loopback TCP, scheduling — adds to a tick beyond the brains' own work. It cannot
//! go negative, however loaded the machine, since every step lies within its round trip. A
//! local run of the same ticks checks that the remote brains computed the same bits.

use super::{BenchError, Percentiles};
use crate::remote::{Answer, Link, LinkEvent};
use crate::session::{Experiment, robot_seed};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarmstep_proto::PROTOCOL_VERSION;
use swarmstep_proto::config::BrainHost;
use swarmstep_proto::remote::BrainSetup;
use swarmstep_proto::{BrainSnapshot, MotorCommand, SensorFrame};
use swarmstep_sdk::remote::{AttachConfig, reference_brain};
use swarmstep_sdk::{Brain, StateHasher};

/// Ticks before the measured ones: the first operations on a Zenoh session are slower.
const WARM_UP: u64 = 20;

/// How long a brain may take to attach or to answer one frame.
const PATIENCE: Duration = Duration::from_secs(10);

/// Session id of the measurement on the bench's own Zenoh peer.
const SESSION: &str = "bench";

/// Per-tick overhead (µs) of remote brains over `ticks` ticks (round trip minus the longest
/// brain step), and the round trip itself (µs, frames out to the last command in).
#[derive(Debug, Clone, Copy)]
pub struct RemoteFigure {
    pub overhead_us: Percentiles,
    pub round_trip_us: Percentiles,
}

/// Longest brain step (µs) of each tick, over the brains of the measurement.
type Steps = Arc<Mutex<BTreeMap<u64, f64>>>;

/// A brain that records how long each of its steps takes.
struct Timed<B> {
    brain: B,
    steps: Steps,
}

impl<B: Brain> Brain for Timed<B> {
    fn step(&mut self, frame: &SensorFrame) -> MotorCommand {
        let start = Instant::now();
        let cmd = self.brain.step(frame);
        let us = start.elapsed().as_secs_f64() * 1e6;
        let mut steps = self.steps.lock().unwrap_or_else(|e| e.into_inner());
        let longest = steps.entry(frame.tick).or_insert(0.0);
        *longest = longest.max(us);
        cmd
    }
    fn biases(&self) -> Vec<f64> {
        self.brain.biases()
    }
    fn snapshot(&self, trace_of: Option<&str>) -> BrainSnapshot {
        self.brain.snapshot(trace_of)
    }
    fn hash_state(&self, h: &mut StateHasher) {
        self.brain.hash_state(h)
    }
    fn state_digest(&self) -> Result<String, String> {
        self.brain.state_digest()
    }
    fn try_snapshot(&self, trace_of: Option<&str>) -> Result<BrainSnapshot, String> {
        self.brain.try_snapshot(trace_of)
    }
}

fn err(e: impl std::fmt::Display) -> BenchError {
    BenchError::Remote(e.to_string())
}

/// Measure over `ticks` ticks (after a warm-up).
pub fn tick_overhead(ticks: u64) -> Result<RemoteFigure, BenchError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let zenoh = runtime
        .block_on(crate::remote::open(std::slice::from_ref(&endpoint), &[]))
        .map_err(err)?;
    let result = measure(&runtime, &zenoh, &endpoint, ticks);
    runtime.block_on(async {
        if let Err(e) = zenoh.close().await {
            tracing::warn!("closing the bench's zenoh session: {e}");
        }
    });
    result
}

fn measure(
    runtime: &tokio::runtime::Runtime,
    zenoh: &zenoh::Session,
    endpoint: &str,
    ticks: u64,
) -> Result<RemoteFigure, BenchError> {
    let local_cfg = super::paper_sim1()?;
    let seed = local_cfg.seed;
    let mut cfg = local_cfg.clone();
    let robots: Vec<String> = cfg.robots.iter().map(|r| r.id.clone()).collect();
    for r in &robots {
        cfg.brains.insert(r.clone(), BrainHost::Remote);
    }
    let setups: BTreeMap<String, BrainSetup> = robots
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let setup = BrainSetup {
                protocol_version: PROTOCOL_VERSION,
                session: SESSION.into(),
                robot: r.clone(),
                index: i,
                seed: robot_seed(seed, i),
                colours: cfg.colours().to_vec(),
                brain: cfg.brain.clone(),
                tick: 0,
            };
            (r.clone(), setup)
        })
        .collect();
    let key = crate::remote::new_attach_key().map_err(err)?;
    let (tx, events) = std::sync::mpsc::channel::<LinkEvent>();
    let link =
        Link::declare(zenoh, SESSION, &key, move |r| setups.get(r).cloned(), tx).map_err(err)?;
    let mut remote = Experiment::with_remote(cfg, seed, |robot, _| {
        Box::new(crate::remote::RemoteBrain::new(zenoh, SESSION, robot, &key))
    })?;

    // The brains, attached the way `swarmstep-brain` attaches.
    let steps = Steps::default();
    let (stop, stopped) = tokio::sync::watch::channel(false);
    let brains: Vec<_> = robots
        .iter()
        .map(|r| {
            let attach = AttachConfig {
                connect: vec![endpoint.to_string()],
                session: SESSION.into(),
                robot: r.clone(),
                key: key.clone(),
                retry: Duration::from_millis(50),
            };
            let mut stopped = stopped.clone();
            let steps = steps.clone();
            runtime.spawn(async move {
                let stop = async move {
                    let _ = stopped.wait_for(|s| *s).await;
                };
                swarmstep_sdk::remote::run(
                    &attach,
                    |s| {
                        reference_brain(s)
                            .map(|brain| Timed { brain, steps })
                            .map_err(|e| e.to_string())
                    },
                    stop,
                )
                .await
            })
        })
        .collect();

    let measured = (|| {
        let mut alive = BTreeSet::new();
        let start = Instant::now();
        while alive.len() < robots.len() {
            let left = PATIENCE.saturating_sub(start.elapsed());
            let ev = events
                .recv_timeout(left)
                .map_err(|_| err("the bench's brains did not attach"))?;
            if let LinkEvent::Liveliness { robot, alive: true } = ev {
                alive.insert(robot);
            }
        }
        let mut local = Experiment::new(local_cfg, seed)?;
        let mut overhead = Vec::new();
        let mut round_trip = Vec::new();
        for t in 0..WARM_UP + ticks {
            let pending = remote.begin_tick();
            let pending_tick = pending.tick;
            let frames: Vec<_> = pending.frames.iter().collect();
            let sent = Instant::now();
            let mut got = BTreeMap::new();
            for x in link.exchange(&frames, PATIENCE) {
                match x.answer {
                    Answer::Command(c) => {
                        got.insert(x.robot, c);
                    }
                    other => {
                        return Err(err(format!("brain of {} at tick {t}: {other:?}", x.robot)));
                    }
                }
            }
            let rtt = sent.elapsed();
            remote.finish_tick(pending, got)?;
            local.step()?;
            let rtt_us = rtt.as_secs_f64() * 1e6;
            let step_us = steps
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .remove(&pending_tick)
                .ok_or_else(|| err(format!("no brain step was timed at tick {t}")))?;
            if t >= WARM_UP {
                overhead.push((rtt_us - step_us).max(0.0));
                round_trip.push(rtt_us);
            }
        }
        if remote.state_hash() != local.state_hash() {
            return Err(err(
                "remote and local brains diverged: the figure would compare different runs",
            ));
        }
        Ok(RemoteFigure {
            overhead_us: Percentiles::of(&mut overhead).ok_or_else(|| err("no ticks"))?,
            round_trip_us: Percentiles::of(&mut round_trip).ok_or_else(|| err("no ticks"))?,
        })
    })();

    let _ = stop.send(true);
    for b in brains {
        match runtime.block_on(b) {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => tracing::warn!("bench brain: {e}"),
            Err(e) => tracing::warn!("bench brain task: {e}"),
        }
    }
    drop(link);
    measured
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remote_ticks_are_measured_and_match_local_ones() {
        let f = tick_overhead(10).expect("measured");
        assert!(f.round_trip_us.p50 > 0.0 && f.round_trip_us.p50 <= f.round_trip_us.p99);
        assert!(f.overhead_us.p50 >= 0.0 && f.overhead_us.p50 <= f.overhead_us.p99);
        assert!(f.overhead_us.p50 <= f.round_trip_us.p50);
    }
}
