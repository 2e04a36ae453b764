//! One tick of the lockstep (ARCHITECTURE.md, `session`): frames out, commands in, physics,
//! chain, recording.

use super::history::History;
use super::slot::{BrainSlot, RemoteRecord};
use crate::sim::{SimError, World};
use rayon::prelude::*;
use std::collections::BTreeMap;
use swarmstep_proto::config::BrainHost;
use swarmstep_proto::replay::ReplayBundle;
use swarmstep_proto::summary::CycleStats;
use swarmstep_proto::{
    ConfigError, Event, MotorCommand, RobotSummary, RunSummary, ScenarioConfig, SignalRecord,
};
use swarmstep_sdk::{Brain, SpikingBrain, StateHasher};

/// Why an experiment could not be built or advanced.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("invalid config: {0}")]
    Config(#[from] ConfigError),
    #[error("brain of robot {robot}: {message}")]
    Brain { robot: String, message: String },
    #[error("signal rejected: {0}")]
    Signal(String),
    #[error("simulation: {0}")]
    Sim(#[from] SimError),
}

/// When a run stops.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopCondition {
    /// After this many rewards have been delivered to the brains.
    Rewards(u32),
    /// After this many ticks in total.
    Ticks(u64),
    /// As soon as a full division of labour holds.
    DivisionOfLabour,
}

/// Seed of robot `index`'s brain, derived from the session seed (splitmix64), so that robots
/// draw independent noise and adding a robot does not change the others' streams.
pub fn robot_seed(seed: u64, index: usize) -> u64 {
    let mut z = seed ^ (index as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The frames of a tick that has begun: what goes to the brains.
#[derive(Debug, Clone)]
pub struct PendingTick {
    pub tick: u64,
    /// One per robot, in robot order, signals attached.
    pub frames: Vec<swarmstep_proto::SensorFrame>,
    events: Vec<Event>,
    reward_now: Option<u32>,
}

/// A session's world and brains, advanced in lockstep.
pub struct Experiment {
    config: ScenarioConfig,
    seed: u64,
    world: World,
    /// One per robot, in robot order: where its brain runs.
    brains: Vec<BrainSlot>,
    /// Injected signals, ordered by tick (stable for equal ticks): part of the ground state.
    signals: Vec<SignalRecord>,
    /// Tick at which the automatic end-of-chain reward is delivered, with its reward index.
    reward_due: Option<(u64, u32)>,
    /// The length of the cycle the due reward ends (reported in its event; derived, so not in
    /// the state hash).
    due_cycle_ticks: u64,
    /// Rewards the brains have received (the world counts completed chains; the brains get each
    /// reward one tick later).
    rewards_delivered: u32,
    history: History,
    /// Module biases of every robot after the last tick, `[robot][colour]`.
    biases: Vec<Vec<f64>>,
    i_ina: f64,
    /// Rewards delivered when a full division of labour first held.
    division_first_at: Option<u32>,
    /// Rewards delivered when the division of labour that holds now began; `None` while it
    /// does not hold.
    division_held_from: Option<u32>,
}

impl Experiment {
    /// Build the experiment with in-process reference brains for every robot.
    pub fn new(config: ScenarioConfig, seed: u64) -> Result<Experiment, ExperimentError> {
        let world = World::new(&config)?;
        let colours = world.colours().to_vec();
        let mut brains: Vec<BrainSlot> = Vec::with_capacity(config.robots.len());
        let params = config.brain_params();
        for (i, robot) in config.robots.iter().enumerate() {
            let brain = SpikingBrain::new(&params, &colours, &robot.id, robot_seed(seed, i))
                .map_err(|e| ExperimentError::Brain {
                    robot: robot.id.clone(),
                    message: e.to_string(),
                })?;
            brains.push(BrainSlot::Local(Box::new(brain)));
        }
        Self::with_brains(config, seed, world, brains)
    }

    /// Build the experiment; `record(robot)` gives the record of every robot whose brain the
    /// config marks `remote` (its biases start where the same brain in-process would).
    pub fn with_remote(
        config: ScenarioConfig,
        seed: u64,
        mut record: impl FnMut(&str) -> Box<dyn RemoteRecord>,
    ) -> Result<Experiment, ExperimentError> {
        let mut exp = Self::new(config, seed)?;
        for i in 0..exp.brains.len() {
            let id = exp.config.robots[i].id.clone();
            if exp.config.brain_host(&id) == BrainHost::Remote {
                exp.brains[i] = BrainSlot::Remote {
                    bias: exp.brains[i].biases(),
                    record: record(&id),
                };
            }
        }
        Ok(exp)
    }

    fn with_brains(
        mut config: ScenarioConfig,
        seed: u64,
        world: World,
        brains: Vec<BrainSlot>,
    ) -> Result<Experiment, ExperimentError> {
        // The config an experiment holds is the one that reproduces it: its `seed` is the seed
        // the run uses, whatever the scenario's own was (a download of it replays this run).
        config.seed = seed;
        let biases = brains.iter().map(|b| b.biases()).collect();
        let history = History::new(&config, &world);
        let i_ina = config.brain.i_ina;
        let mut exp = Experiment {
            config,
            seed,
            world,
            brains,
            signals: Vec::new(),
            reward_due: None,
            due_cycle_ticks: 0,
            rewards_delivered: 0,
            history,
            biases,
            i_ina,
            division_first_at: None,
            division_held_from: None,
        };
        exp.track_division();
        Ok(exp)
    }

    /// The scenario as run, every override applied, with `seed` = [`Experiment::seed`].
    pub fn config(&self) -> &ScenarioConfig {
        &self.config
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
    pub fn tick(&self) -> u64 {
        self.world.tick()
    }
    /// Rewards delivered to the brains so far.
    pub fn rewards(&self) -> u32 {
        self.rewards_delivered
    }
    pub fn world(&self) -> &World {
        &self.world
    }
    pub fn history(&self) -> &History {
        &self.history
    }
    /// Keep at most `limit` values per recorded series (see [`History`]); set before the first
    /// tick. Changes nothing of the state (or `state_hash`).
    pub fn limit_history(&mut self, limit: usize) {
        self.history.set_limit(limit);
    }
    pub fn signals(&self) -> &[SignalRecord] {
        &self.signals
    }
    /// The in-process brain of `robot`: `None` if there is no such robot or its brain is remote.
    pub fn brain(&self, robot: &str) -> Option<&dyn Brain> {
        let i = self.world.robot_ids().iter().position(|r| r == robot)?;
        self.brains[i].local()
    }
    /// Current module biases, `[robot][colour]` in robot and colour order.
    pub fn biases(&self) -> &[Vec<f64>] {
        &self.biases
    }

    /// Schedule a signal. `tick` must not be in the past; robots must exist; value in [−1, 1].
    pub fn inject(&mut self, signal: SignalRecord) -> Result<(), ExperimentError> {
        self.check_signal(&signal)?;
        let pos = self.signals.partition_point(|s| s.tick <= signal.tick);
        self.signals.insert(pos, signal);
        Ok(())
    }

    /// Whether [`Experiment::inject`] would take `signal`, changing nothing.
    pub fn check_signal(&self, signal: &SignalRecord) -> Result<(), ExperimentError> {
        if !signal.value.is_finite() || !(-1.0..=1.0).contains(&signal.value) {
            return Err(ExperimentError::Signal(format!(
                "value: must be a number in [-1, 1] (1 = reward, -1 = punishment), got {}",
                signal.value
            )));
        }
        if signal.tick < self.tick() {
            return Err(ExperimentError::Signal(format!(
                "at_tick: {} is in the past (the session is at tick {}); omit it to apply at the next tick",
                signal.tick,
                self.tick()
            )));
        }
        for r in &signal.robots {
            if !self.world.robot_ids().contains(r) {
                return Err(ExperimentError::Signal(format!(
                    "robots: unknown robot {r:?}; robots are {:?}",
                    self.world.robot_ids()
                )));
            }
        }
        Ok(())
    }

    /// Whether `stop` holds now.
    pub fn reached(&self, stop: StopCondition) -> bool {
        match stop {
            StopCondition::Rewards(n) => self.rewards_delivered >= n,
            StopCondition::Ticks(n) => self.tick() >= n,
            StopCondition::DivisionOfLabour => self.division_held_from.is_some(),
        }
    }

    /// Advance one tick with every brain in-process (remote robots keep their wheels still);
    /// returns the events of that tick.
    pub fn step(&mut self) -> Result<Vec<Event>, ExperimentError> {
        let tick = self.begin_tick();
        self.finish_tick(tick, BTreeMap::new())
    }

    /// Whether `robot`'s brain runs outside the server.
    pub fn is_remote(&self, robot: &str) -> bool {
        self.world
            .robot_ids()
            .iter()
            .position(|r| r == robot)
            .is_some_and(|i| self.brains[i].is_remote())
    }

    /// Robots whose brains run outside the server, in robot order.
    pub fn remote_robots(&self) -> Vec<String> {
        self.world
            .robot_ids()
            .iter()
            .zip(&self.brains)
            .filter(|(_, b)| b.is_remote())
            .map(|(id, _)| id.clone())
            .collect()
    }

    /// The first half of a tick: every robot's sensor frame for the current tick with the signals
    /// due at it. Changes nothing: the tick happens in [`Experiment::finish_tick`].
    pub fn begin_tick(&self) -> PendingTick {
        let tick = self.world.tick();
        let mut events = Vec::new();
        let mut frames = self.world.sense();
        let reward_now = match self.reward_due {
            Some((t, index)) if t == tick => {
                for f in &mut frames {
                    f.signals.push(1.0);
                }
                Some(index)
            }
            _ => None,
        };
        let first = self.signals.partition_point(|s| s.tick < tick);
        let last = self.signals.partition_point(|s| s.tick <= tick);
        for s in &self.signals[first..last] {
            for f in &mut frames {
                if s.robots.is_empty() || s.robots.contains(&f.robot) {
                    f.signals.push(s.value);
                }
            }
            events.push(Event::Signal {
                tick,
                value: s.value,
                robots: s.robots.clone(),
            });
        }
        PendingTick {
            tick,
            frames,
            events,
            reward_now,
        }
    }

    /// The second half of a tick: local brains answer their frames, `remote` holds the commands
    /// of remote robots (already checked by the hosting layer; a missing one stops the wheels),
    /// then physics, chain and recording. Returns the events of the tick.
    pub fn finish_tick(
        &mut self,
        pending: PendingTick,
        mut remote: BTreeMap<String, MotorCommand>,
    ) -> Result<Vec<Event>, ExperimentError> {
        let PendingTick {
            tick,
            frames,
            mut events,
            reward_now,
        } = pending;
        if tick != self.world.tick() {
            return Err(ExperimentError::Brain {
                robot: String::new(),
                message: format!(
                    "frames of tick {tick} finished at tick {}",
                    self.world.tick()
                ),
            });
        }
        if let Some(index) = reward_now {
            // The reward's event is the tick that delivers it, as its reward row in the history
            // and the `rewards` counter are: one reward, one tick, everywhere.
            self.reward_due = None;
            let ev = Event::Reward {
                tick,
                index,
                cycle_ticks: self.due_cycle_ticks,
            };
            self.history.record_event(&ev);
            events.push(ev);
        }
        // Local brains are independent (own state, own seeded RNG): stepping them in parallel
        // gives the same commands, bit for bit, whatever rayon's thread count. A single brain
        // is stepped here: handing it to the pool and waiting for it costs a thread wake-up.
        let step = |(slot, frame): (&mut BrainSlot, &_)| match slot {
            BrainSlot::Local(brain) => Some(brain.step(frame)),
            BrainSlot::Remote { .. } => None,
        };
        let mut local: Vec<Option<MotorCommand>> = if self.brains.len() > 1 {
            self.brains
                .par_iter_mut()
                .zip(frames.par_iter())
                .map(step)
                .collect()
        } else {
            self.brains
                .iter_mut()
                .zip(frames.iter())
                .map(step)
                .collect()
        };
        let mut commands: Vec<MotorCommand> = Vec::with_capacity(frames.len());
        for (i, frame) in frames.iter().enumerate() {
            let cmd = match &mut self.brains[i] {
                BrainSlot::Remote { bias, .. } => {
                    let cmd = remote
                        .remove(&frame.robot)
                        .unwrap_or_else(|| MotorCommand::stopped(tick, &frame.robot));
                    *bias = cmd.bias.clone().unwrap_or_default();
                    cmd
                }
                BrainSlot::Local(_) => local[i]
                    .take()
                    .unwrap_or_else(|| unreachable!("every local brain answered above")),
            };
            if cmd.tick != tick || cmd.robot != frame.robot {
                return Err(ExperimentError::Brain {
                    robot: frame.robot.clone(),
                    message: format!(
                        "answered for robot {:?} tick {} instead of robot {:?} tick {tick}",
                        cmd.robot, cmd.tick, frame.robot
                    ),
                });
            }
            commands.push(cmd);
        }

        // The biases of the frames (those before this tick's signals) are in `biases` until
        // `update_biases` below; classify first.
        self.history
            .record_senses(&frames, self.world.chain_position(), &self.biases);
        if let Some(index) = reward_now {
            self.rewards_delivered = index;
        }
        if self.update_biases(tick, &mut events) {
            self.track_division();
        }
        if let Some(index) = reward_now {
            self.history.record_reward(index, tick, &self.biases);
        }

        let before = events.len();
        let cycle = self.world.rewards();
        let advanced = self.world.advance(&commands, &mut events);
        if let Err(e) = advanced {
            if !e.applied() {
                return Err(e.into());
            }
            // The tick happened (with the offending wheels stopped): record it, then report.
            self.record_tick(tick, cycle, before, &mut events);
            return Err(e.into());
        }
        self.record_tick(tick, cycle, before, &mut events);
        Ok(events)
    }

    /// Record what tick `tick` (of cycle `cycle`, the chains completed before it began) did: the
    /// world's events from `first_new` on. A completed chain is not reported yet: its reward is
    /// due at the next tick, and its event comes with it.
    fn record_tick(&mut self, tick: u64, cycle: u32, first_new: usize, events: &mut Vec<Event>) {
        let mut i = first_new;
        while i < events.len() {
            if let Event::Reward {
                tick,
                index,
                cycle_ticks,
            } = events[i]
            {
                self.reward_due = Some((tick + 1, index));
                self.due_cycle_ticks = cycle_ticks;
                events.remove(i);
            } else {
                self.history.record_event(&events[i]);
                i += 1;
            }
        }
        self.history.record_pose(&self.world, tick, cycle);
    }

    /// Biases change only when a signal is applied, so the division of labour is re-checked
    /// only then (`changed`): it may be lost again after it first held, by a later reward or
    /// an injected punishment.
    fn track_division(&mut self) {
        if self.division_of_labour() {
            let now = Some(self.rewards_delivered);
            self.division_first_at = self.division_first_at.or(now);
            self.division_held_from = self.division_held_from.or(now);
        } else {
            self.division_held_from = None;
        }
    }

    /// Read every brain's biases after a tick, push the I_ina crossings; returns whether any
    /// bias changed.
    fn update_biases(&mut self, tick: u64, events: &mut Vec<Event>) -> bool {
        let colours = self.world.colours();
        let mut changed = false;
        for (r, brain) in self.brains.iter().enumerate() {
            let now = brain.biases();
            changed |= now.len() != self.biases[r].len()
                || now
                    .iter()
                    .zip(&self.biases[r])
                    .any(|(a, b)| a.to_bits() != b.to_bits());
            for (k, (&old, &new)) in self.biases[r].iter().zip(&now).enumerate() {
                let was_below = old <= self.i_ina;
                let is_below = new <= self.i_ina;
                if was_below != is_below {
                    let robot = self.world.robot_ids()[r].clone();
                    events.push(Event::BiasCrossed {
                        tick,
                        robot: robot.clone(),
                        colour: colours[k].clone(),
                        reward_index: self.rewards_delivered,
                        bias: new,
                        below: is_below,
                    });
                    if is_below {
                        self.history
                            .record_inactivation(r, k, self.rewards_delivered);
                    }
                }
            }
            self.biases[r] = now;
        }
        changed
    }

    /// Colours above I_ina, per robot.
    pub fn active_colours(&self) -> Vec<Vec<usize>> {
        self.biases
            .iter()
            .map(|b| (0..b.len()).filter(|&k| b[k] > self.i_ina).collect())
            .collect()
    }

    /// MODEL.md §5: every robot has a non-empty active set, the sets are disjoint and together
    /// cover every colour.
    pub fn division_of_labour(&self) -> bool {
        let n = self.world.colours().len();
        let mut owner = vec![0u32; n];
        for set in self.active_colours() {
            if set.is_empty() {
                return false;
            }
            for k in set {
                owner[k] += 1;
            }
        }
        owner.iter().all(|&c| c == 1)
    }

    /// SHA-256 over every bit of the state: world, brains, pending reward, signal log.
    pub fn state_hash(&self) -> String {
        self.state_hash_report().0
    }

    /// [`Experiment::state_hash`], and the robots whose brain's digest could not be had (left
    /// out of the hash, each as a marker in its place).
    pub fn state_hash_report(&self) -> (String, Vec<String>) {
        let mut h = StateHasher::new();
        let mut missing = Vec::new();
        h.u64(self.seed);
        self.world.hash_state(&mut h);
        // One digest per brain, so a remote brain (which sends its digest) contributes the same
        // bits as the same brain in-process.
        let tick = self.tick();
        for (b, id) in self.brains.iter().zip(self.world.robot_ids()) {
            match b.state_digest(tick) {
                Ok(d) => h.str(&d),
                Err(e) => {
                    tracing::debug!("state hash without the brain of {id}: {e}");
                    h.str("missing");
                    missing.push(id.clone());
                }
            }
        }
        match self.reward_due {
            Some((t, i)) => {
                h.bool(true);
                h.u64(t);
                h.u64(i as u64);
            }
            None => h.bool(false),
        }
        h.u64(self.rewards_delivered as u64);
        h.u64(self.signals.len() as u64);
        for s in &self.signals {
            h.u64(s.tick);
            h.f32(s.value);
            h.u64(s.robots.len() as u64);
            for r in &s.robots {
                h.str(r);
            }
        }
        (h.finish(), missing)
    }

    /// The run's result, as `swarmstep run --json` prints it.
    pub fn summary(&self) -> RunSummary {
        let colours = self.world.colours();
        let active = self.active_colours();
        let robots = self
            .world
            .robot_ids()
            .iter()
            .enumerate()
            .map(|(r, id)| RobotSummary {
                id: id.clone(),
                active_colours: active[r].iter().map(|&k| colours[k].clone()).collect(),
                bias: colours
                    .iter()
                    .cloned()
                    .zip(self.biases[r].iter().copied())
                    .collect(),
                inactivated_at: self.history.inactivated_at(r, colours),
                targets_reached: colours
                    .iter()
                    .enumerate()
                    .map(|(k, c)| (c.clone(), self.history.reached(r, k)))
                    .collect::<BTreeMap<_, _>>(),
            })
            .collect();
        let (state_hash, state_hash_missing) = self.state_hash_report();
        let split: Vec<u32> = active.iter().map(|a| a.len() as u32).collect();
        let split_even = match (split.iter().min(), split.iter().max()) {
            (Some(lo), Some(hi)) => hi - lo <= 1,
            _ => true,
        };
        RunSummary {
            preset: self.config.name.clone(),
            seed: self.seed,
            rewards: self.rewards_delivered,
            ticks: self.tick(),
            division_of_labour: self.division_of_labour(),
            division_of_labour_first_at: self.division_first_at,
            division_of_labour_held_from: self.division_held_from,
            state_hash,
            state_hash_complete: state_hash_missing.is_empty(),
            state_hash_missing,
            split,
            split_even,
            robots,
            cycles: cycle_stats(&self.history),
        }
    }
}

impl Experiment {
    /// The run's replay bundle (`replay.json`): config (seed = the run's), signal log, and where
    /// the run stands, from its `summary`.
    pub fn replay_bundle(&self, summary: &RunSummary) -> ReplayBundle {
        ReplayBundle {
            format: swarmstep_proto::replay::REPLAY_FORMAT,
            swarmstep_version: env!("CARGO_PKG_VERSION").to_string(),
            config: self.config.clone(),
            seed: self.seed,
            signals: self.signals.clone(),
            ticks: self.tick(),
            rewards: self.rewards_delivered,
            state_hash: summary.state_hash.clone(),
            state_hash_complete: summary.state_hash_complete,
        }
    }
}

fn cycle_stats(h: &History) -> CycleStats {
    let mean = |s: &[u64]| (!s.is_empty()).then(|| s.iter().sum::<u64>() as f64 / s.len() as f64);
    let (first, last) = h.first_and_last_cycles();
    CycleStats {
        completed: u32::try_from(h.cycles_completed()).unwrap_or(u32::MAX),
        first5_mean: mean(first),
        last5_mean: mean(&last),
        lengths: h.cycle_lengths().to_vec(),
        lengths_every: h.cycle_lengths_every(),
        search: h.cycle_phases().iter().map(|p| p.search).collect(),
        travel: h.cycle_phases().iter().map(|p| p.travel).collect(),
        avoid: h.cycle_phases().iter().map(|p| p.avoid).collect(),
    }
}
