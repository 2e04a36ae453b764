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
