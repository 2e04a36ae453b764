//! Where a robot's brain runs, as an [`Experiment`](super::Experiment) holds it: a brain it
//! steps in this process, or the record of a brain outside the server, whose commands the
//! hosting layer hands to `finish_tick`.

use swarmstep_sdk::Brain;

/// What an experiment asks of a robot whose brain runs outside the server: its state digest,
/// recorded by the session's remote host when the session last stopped. The experiment never
/// asks the brain itself (it may be asked only off the session's thread).
pub trait RemoteRecord: Send {
    /// The digest of the robot's brain at `tick`, if one was recorded at that tick, else why
    /// not (the robot's marker in a `state_hash` left incomplete).
    fn digest_at(&self, tick: u64) -> Result<String, String>;
}

/// One robot's brain in an experiment.
pub enum BrainSlot {
    /// In this process: the experiment steps it every tick.
    Local(Box<dyn Brain>),
    /// Outside the server: its command for a tick comes from the hosting layer (a missing one
    /// stops the wheels); `bias` is what its last command reported.
    Remote {
        bias: Vec<f64>,
        record: Box<dyn RemoteRecord>,
    },
}

impl BrainSlot {
    /// The in-process brain, or `None` for a remote one.
    pub fn local(&self) -> Option<&dyn Brain> {
        match self {
            BrainSlot::Local(b) => Some(b.as_ref()),
            BrainSlot::Remote { .. } => None,
        }
    }

    pub fn is_remote(&self) -> bool {
        matches!(self, BrainSlot::Remote { .. })
    }

    /// The module biases the brain stands at: a local brain's own, a remote brain's as its last
    /// command reported them.
    pub fn biases(&self) -> Vec<f64> {
        match self {
            BrainSlot::Local(b) => b.biases(),
            BrainSlot::Remote { bias, .. } => bias.clone(),
        }
    }

    /// The brain's state digest at `tick` (the experiment's tick): a local brain's now, a
    /// remote brain's as recorded.
    pub fn state_digest(&self, tick: u64) -> Result<String, String> {
        match self {
            BrainSlot::Local(b) => b.state_digest(),
            BrainSlot::Remote { record, .. } => record.digest_at(tick),
        }
    }
}

#[cfg(test)]
mod tests {
    //! A remote slot checked in-process: the same brain stepped outside the experiment and
    //! handed in as the remote robot's commands gives the all-local run, bit for bit.

    use super::*;
    use crate::presets;
    use crate::session::{Experiment, robot_seed};
    use std::collections::BTreeMap;
    use std::sync::{Arc, Mutex};
    use swarmstep_proto::config::BrainHost;
    use swarmstep_sdk::SpikingBrain;

    /// The digest a test records, at its tick.
    type Cell = Arc<Mutex<Option<(u64, String)>>>;

    /// A record whose digest the test sets.
    struct Recorded(Cell);

    impl RemoteRecord for Recorded {
        fn digest_at(&self, tick: u64) -> Result<String, String> {
            match &*self.0.lock().expect("lock") {
                Some((at, d)) if *at == tick => Ok(d.clone()),
                _ => Err(format!("none at tick {tick}")),
            }
        }
    }

    const SEED: u64 = 7;
    const TICKS: u64 = 400;

    fn remote_r1() -> (Experiment, Cell) {
        let mut cfg = presets::get("paper-sim1").expect("preset");
        cfg.brains.insert("r1".into(), BrainHost::Remote);
        let cell = Arc::new(Mutex::new(None));
        let record = cell.clone();
        let exp = Experiment::with_remote(cfg, SEED, move |robot| {
            assert_eq!(robot, "r1");
            Box::new(Recorded(record.clone()))
        })
        .expect("experiment");
        (exp, cell)
    }

    #[test]
    fn a_remote_robot_given_its_brains_commands_runs_the_all_local_run() {
        let local = {
            let mut exp = Experiment::new(presets::get("paper-sim1").expect("preset"), SEED)
                .expect("experiment");
            for _ in 0..TICKS {
                exp.step().expect("tick");
            }
            exp
        };
        let (mut exp, cell) = remote_r1();
        assert!(exp.is_remote("r1") && !exp.is_remote("r2"));
        assert_eq!(exp.remote_robots(), ["r1"]);
        assert!(
            exp.brain("r1").is_none(),
            "a remote robot has no brain in-process"
        );
        assert!(exp.brain("r2").is_some());
        let params = exp.config().brain_params();
        let colours = exp.world().colours().to_vec();
        let mut outside =
            SpikingBrain::new(&params, &colours, "r1", robot_seed(SEED, 0)).expect("brain");
        let mut rewards = 0;
        for _ in 0..TICKS {
            let pending = exp.begin_tick();
            let frame = pending.frames[0].clone();
            assert_eq!(frame.robot, "r1");
            let cmd = swarmstep_sdk::Brain::step(&mut outside, &frame);
            let events = exp
                .finish_tick(pending, BTreeMap::from([("r1".to_string(), cmd)]))
                .expect("tick");
            rewards += events
                .iter()
                .filter(|e| matches!(e, swarmstep_proto::Event::Reward { .. }))
                .count();
        }
        assert!(rewards > 0, "the run completed chains ({rewards})");
        assert_eq!(exp.rewards(), local.rewards());
        // The biases the remote robot's commands reported are the in-process brain's.
        assert_eq!(exp.biases(), local.biases());
        // Without a recorded digest the hash is incomplete, and says whose is missing.
        let (_, missing) = exp.state_hash_report();
        assert_eq!(missing, ["r1"]);
        // Recorded at another tick: still missing; at this tick: the all-local hash.
        let digest = swarmstep_sdk::Brain::state_digest(&outside).expect("digest");
        *cell.lock().expect("lock") = Some((TICKS - 1, digest.clone()));
        assert_eq!(exp.state_hash_report().1, ["r1"]);
        *cell.lock().expect("lock") = Some((TICKS, digest));
        assert_eq!(exp.state_hash_report(), (local.state_hash(), Vec::new()));
    }

    #[test]
    fn a_remote_robot_without_a_command_keeps_its_wheels_still() {
        let (mut exp, _) = remote_r1();
        let before = exp.world().snapshot();
        for _ in 0..20 {
            let pending = exp.begin_tick();
            exp.finish_tick(pending, BTreeMap::new()).expect("tick");
        }
        let after = exp.world().snapshot();
        let pose = |s: &swarmstep_proto::WorldSnapshot, id: &str| {
            let r = s.robots.iter().find(|r| r.id == id).expect("robot");
            (r.x.to_bits(), r.y.to_bits(), r.heading.to_bits())
        };
        assert_eq!(pose(&before, "r1"), pose(&after, "r1"), "r1 stood still");
        assert_ne!(pose(&before, "r2"), pose(&after, "r2"), "r2 (local) moved");
    }
}
