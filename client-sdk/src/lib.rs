//! Brains for swarmstep: the `Brain` trait and the reference spiking brain of the paper.
//!
//! A brain turns the sensor frame of tick N into the motor command of tick N. The same brain
//! runs in-process inside the server or remotely over Zenoh; nothing here does IO.

pub mod adaptation;
pub mod bench;
pub mod brain;
pub mod hash;
#[cfg(feature = "http")]
pub mod http;
pub mod network;
pub mod neuron;
pub mod pretrain;
#[cfg(feature = "remote")]
pub mod remote;
pub mod weights;

pub use brain::{BrainError, SpikingBrain};
pub use hash::StateHasher;
pub use pretrain::{PretrainConfig, PretrainedWeights, pretrain};

use swarmstep_proto::{BrainSnapshot, MotorCommand, SensorFrame};

/// A robot's controller, advanced in lockstep with the arena.
pub trait Brain: Send {
    /// Process the frame of tick `frame.tick` (sensors, then any signals it carries) and answer
    /// with the motor command for that tick.
    fn step(&mut self, frame: &SensorFrame) -> MotorCommand;

    /// Module biases per colour, in the session's colour order (empty if the brain has none).
    fn biases(&self) -> Vec<f64>;

    /// Every neuron and synapse. `trace_of` names a neuron whose membrane trace over the last
    /// step should be included.
    fn snapshot(&self, trace_of: Option<&str>) -> BrainSnapshot;

    /// Feed the complete state (every bit that influences the future) into `h`.
    fn hash_state(&self, h: &mut StateHasher);

    /// SHA-256 (hex) over [`Brain::hash_state`]: what a session's `state_hash` takes of a brain,
    /// so that a brain in another process contributes the same bits as one in the server.
    fn state_digest(&self) -> Result<String, String> {
        let mut h = StateHasher::new();
        self.hash_state(&mut h);
        Ok(h.finish())
    }

    /// [`Brain::snapshot`] for brains that may be unable to answer (a remote brain that is gone).
    fn try_snapshot(&self, trace_of: Option<&str>) -> Result<BrainSnapshot, String> {
        Ok(self.snapshot(trace_of))
    }
}
