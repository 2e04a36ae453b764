//! What a tick costs more when brains are remote: `paper-sim1` with both brains attached over
//! real Zenoh on loopback (the server's peer session and two `swarmstep_sdk::remote` runners,
//! all in this process, each runner with its own client session), against the same ticks with
//! both brains local.
//!
//! Both runs are the same computation (remote brains give the same bits, checked through the
//! state hash at the end), so tick `i` of one is tick `i` of the other; the figure is, per tick,
//! remote wall time minus local wall time: frames out, brain steps in the runners, commands
//! back, in place of the in-process brain steps.

use super::{BenchError, Percentiles};
use crate::remote::{Answer, Link, Liveliness};
use crate::session::{Experiment, robot_seed};
use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};
use swarmstep_proto::PROTOCOL_VERSION;
use swarmstep_proto::config::BrainHost;
use swarmstep_proto::remote::BrainSetup;
use swarmstep_sdk::remote::{AttachConfig, reference_brain};

/// Ticks before the measured ones: the first operations on a Zenoh session are slower.
const WARM_UP: u64 = 20;

/// How long a brain may take to attach or to answer one frame.
const PATIENCE: Duration = Duration::from_secs(10);

/// Session id of the measurement on the bench's own Zenoh peer.
const SESSION: &str = "bench";

/// Per-tick overhead (µs) of remote brains over `ticks` ticks, and the round trip the server
/// sees (µs, frames out to the last command in).
#[derive(Debug, Clone, Copy)]
pub struct RemoteFigure {
    pub overhead_us: Percentiles,
    pub round_trip_us: Percentiles,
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
        .block_on(crate::remote::open(&endpoint))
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
    let (tx, events) = std::sync::mpsc::channel::<Liveliness>();
    let link = Link::declare(zenoh, SESSION, move |r| setups.get(r).cloned(), tx).map_err(err)?;
    let mut remote = Experiment::with_remote(cfg, seed, |robot, _| {
        Box::new(crate::remote::RemoteBrain::new(zenoh, SESSION, robot))
    })?;

    // The brains, attached the way `swarmstep-brain` attaches.
    let (stop, stopped) = tokio::sync::watch::channel(false);
    let brains: Vec<_> = robots
        .iter()
        .map(|r| {
            let attach = AttachConfig {
                connect: vec![endpoint.to_string()],
                session: SESSION.into(),
                robot: r.clone(),
                retry: Duration::from_millis(50),
            };
            let mut stopped = stopped.clone();
            runtime.spawn(async move {
                let stop = async move {
                    let _ = stopped.wait_for(|s| *s).await;
                };
                swarmstep_sdk::remote::run(
                    &attach,
                    |s| reference_brain(s).map_err(|e| e.to_string()),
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
            if ev.alive {
                alive.insert(ev.robot);
            }
        }
        let mut local = Experiment::new(local_cfg, seed)?;
        let mut overhead = Vec::new();
        let mut round_trip = Vec::new();
        for t in 0..WARM_UP + ticks {
            let start = Instant::now();
            let pending = remote.begin_tick();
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
            let remote_us = start.elapsed().as_secs_f64() * 1e6;
            let start = Instant::now();
            local.step()?;
            let local_us = start.elapsed().as_secs_f64() * 1e6;
            if t >= WARM_UP {
                overhead.push(remote_us - local_us);
                round_trip.push(rtt.as_secs_f64() * 1e6);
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
        assert!(f.overhead_us.p50 <= f.overhead_us.p99);
    }
}
