//! The lockstep driver: one world, its brains, the signal log and the recorded history.
//!
//! An [`Experiment`] is the ground state of a session (config, seed, signal log) plus everything
//! derived from it. [`Experiment::step`] is the one code path that advances it, whether a caller
//! steps one tick per request or free-runs to the end.

mod experiment;
pub mod history;
mod slot;
#[cfg(test)]
mod tests;

pub use experiment::{Experiment, ExperimentError, PendingTick, StopCondition, robot_seed};
pub use history::{DEFAULT_HISTORY_LIMIT, History};
pub use slot::{BrainSlot, RemoteRecord};
