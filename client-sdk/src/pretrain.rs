//! Pre-training: the deterministic routine that produces the brain's default CS weights with
//! STDP (its result, checked in as `client-sdk/data/pretrained_weights.json`, is read by `weights`).
//!
//! The paper's robots start "already trained, using the STDP rule" (§II.A): vision has learned
//! to steer because it reliably preceded the innate target-sensor response. [`pretrain`]
//! reproduces that on one S&SM, starting from naive CS weights (`cs_w_naive`, too weak to fire
//! an interneuron), with trials of correlated input: a target comes into view in one sector
//! with a growing fill (0.2 … 1.0, one robot step each), then it is reached and the matching
//! target sensor(s) fire while it disappears (V0 → TLC, V2 → TRC, V1 → both), then a blank
//! step. The vision spikes just before the target-sensor-driven interneuron burst are
//! potentiated; once a CS weight fires its interneuron by itself, pre-before-post pairs keep
//! strengthening it. Sectors rotate left, centre, right; after each round a probe (STDP off,
//! noise off, on a copy) checks whether vision alone now steers: a target at `probe_fill` in the
//! left sector must make the right wheel faster by `goal_turn`, mirrored on the right, and in
//! the centre both wheels must be faster than wandering by `goal_speedup`. The first round that
//! passes ends the routine.
//!
//! The modules are replicas of one another, so the result (`[V0, V1, V2]` onto VISLN and onto
//! VISRN) is used for every colour. It is the output for `BrainParams::default()`; a scenario
//! that changes the network's numbers can run [`pretrain`] itself and pass the result as
//! `CsWeights::Explicit`.
//!
//! Regenerate the checked-in file after changing a default (a test fails until you do):
//!
//! ```text
//! cargo run -p swarmstep-sdk --example pretrain -- --write
//! ```

use crate::Brain;
use crate::brain::{BrainError, SpikingBrain};
use crate::network::CsInit;
pub use crate::weights::{CHECKED_IN_JSON, PretrainedWeights};
use swarmstep_proto::brain::CsWeights;
use swarmstep_proto::{BrainParams, ColourSense, PROTOCOL_VERSION, SensorFrame};

/// Knobs of the pre-training scenario. **Assumed**, like the scenario itself.
#[derive(Debug, Clone, PartialEq)]
pub struct PretrainConfig {
    /// Seed of the pre-training brain (its noise is off, so this only names the run).
    pub seed: u64,
    /// Sector fills of the approach, one robot step each, before the target is reached.
    pub ramp: Vec<f32>,
    /// Give up after this many trials.
    pub max_trials: u32,
    /// Fill of the probe target.
    pub probe_fill: f32,
    /// Robot steps per probe presentation (wheel speeds are averaged over them).
    pub probe_steps: u32,
    /// Required wheel difference towards a target in a side sector (m/s).
    pub goal_turn: f64,
    /// Required gain of both wheels over wandering for a target in the centre (m/s).
    pub goal_speedup: f64,
}

impl Default for PretrainConfig {
    fn default() -> Self {
        PretrainConfig {
            seed: 0,
            ramp: vec![0.2, 0.4, 0.6, 0.8, 1.0],
            max_trials: 600,
            probe_fill: 0.6,
            probe_steps: 3,
            goal_turn: 0.1,
            goal_speedup: 0.05,
        }
    }
}

const COLOUR: &str = "target";
const ROBOT: &str = "pretrain";

/// A frame for the one-module pre-training brain.
fn frame(tick: u64, vision: [f32; 3], touch: [bool; 2]) -> SensorFrame {
    SensorFrame {
        protocol_version: PROTOCOL_VERSION,
        tick,
        robot: ROBOT.into(),
        epoch: 0,
        contact: [false; 2],
        distance: [0.0; 2],
        colours: vec![ColourSense {
            colour: COLOUR.into(),
            vision,
            touch,
        }],
        signals: Vec::new(),
    }
}

fn in_sector(sector: usize, fill: f32) -> [f32; 3] {
    let mut v = [0.0; 3];
    v[sector] = fill;
    v
}

/// Mean wheel speeds `(left, right)` of a frozen copy of `brain` shown `vision` for `steps`.
fn probe(brain: &SpikingBrain, tick: u64, vision: [f32; 3], steps: u32) -> (f64, f64) {
    let mut b = brain.clone();
    b.set_stdp(false);
    let (mut l, mut r) = (0.0, 0.0);
    for i in 0..steps {
        let c = b.step(&frame(tick + u64::from(i), vision, [false; 2]));
        l += f64::from(c.left);
        r += f64::from(c.right);
    }
    (l / f64::from(steps), r / f64::from(steps))
}

/// Run the pre-training scenario (module doc) from naive weights with `params`' network.
pub fn pretrain(
    params: &BrainParams,
    cfg: &PretrainConfig,
) -> Result<PretrainedWeights, BrainError> {
    let p = BrainParams {
        cs_weights: CsWeights::Naive,
        stdp_enabled: true,
        motor_noise: 0.0,
        ..params.clone()
    };
    let mut brain = SpikingBrain::new(&p, &[COLOUR.to_owned()], ROBOT, cfg.seed)?;
    let mut tick = 0u64;
    let mut next = || {
        tick += 1;
        tick
    };
    let (wl, wr) = probe(&brain, 0, [0.0; 3], cfg.probe_steps);
    let wander = 0.5 * (wl + wr);
    let mut last = String::new();
    for trial in 0..cfg.max_trials {
        let sector = (trial % 3) as usize;
        for &fill in &cfg.ramp {
            brain.try_step(&frame(next(), in_sector(sector, fill), [false; 2]))?;
        }
        let touch = [sector <= 1, sector >= 1];
        brain.try_step(&frame(next(), [0.0; 3], touch))?;
        brain.try_step(&frame(next(), [0.0; 3], [false; 2]))?;
        if sector == 2 {
            let t = next() + 1_000_000;
            let (ll, lr) = probe(&brain, t, in_sector(0, cfg.probe_fill), cfg.probe_steps);
            let (cl, cr) = probe(&brain, t, in_sector(1, cfg.probe_fill), cfg.probe_steps);
            let (rl, rr) = probe(&brain, t, in_sector(2, cfg.probe_fill), cfg.probe_steps);
            let ok = lr - ll >= cfg.goal_turn
                && rl - rr >= cfg.goal_turn
                && cl.min(cr) - wander >= cfg.goal_speedup;
            last = format!(
                "left {ll:.3}/{lr:.3}, centre {cl:.3}/{cr:.3}, right {rl:.3}/{rr:.3}, wander {wander:.3}"
            );
            if ok {
                let cs = brain.cs_weights(0).unwrap_or(CsInit {
                    to_visln: [0.0; 3],
                    to_visrn: [0.0; 3],
                });
                return Ok(PretrainedWeights {
                    trials: trial + 1,
                    to_visln: cs.to_visln,
                    to_visrn: cs.to_visrn,
                });
            }
        }
    }
    Err(BrainError::PretrainDidNotConverge {
        trials: cfg.max_trials,
        probe: last,
    })
}
