//! The per-tick exchange between the arena and a brain: sensor frame in, motor command out.

use serde::{Deserialize, Serialize};

/// What one robot senses at the start of tick `tick`, plus the signals due at that tick.
///
/// Units: `distance` and `vision` are dimensionless in [0, 1]; the brain turns them into currents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorFrame {
    pub protocol_version: u32,
    pub tick: u64,
    pub robot: String,
    /// The epoch of the lease under which a remote brain holds the robot (docs/PROTOCOL.md);
    /// 0 for an in-process brain. A command answers with the same epoch.
    #[serde(default)]
    pub epoch: u64,
    /// Contact sensors (unconditioned stimuli of obstacle avoidance): `[left, right]`.
    pub contact: [bool; 2],
    /// Distance sensors (conditioned stimuli): proximity `[left, right]`, 0 = nothing within
    /// range, 1 = touching.
    pub distance: [f32; 2],
    /// One entry per colour module, in the session's colour order (the chain order).
    pub colours: Vec<ColourSense>,
    /// Reward (+) or punishment (−) values in [−1, 1] delivered at this tick, in the order they
    /// were scheduled. A brain applies them after integrating this tick's frame, so that a target
    /// reached in this frame counts for a reward delivered with it.
    #[serde(default)]
    pub signals: Vec<f32>,
}

/// What one robot senses of one colour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourSense {
    pub colour: String,
    /// Camera: fraction of the left / centre / right sector filled by the active target of this
    /// colour (0 when the target is inactive, out of view or occluded).
    pub vision: [f32; 3],
    /// Target sensors `[left, right]`: the robot reached the active target of this colour during
    /// the previous tick (it lies under its left / right front as it disappears).
    pub touch: [bool; 2],
}

/// A brain's answer for tick `tick`: wheel speeds in m/s (clamped by the arena to the robot's
/// top speed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotorCommand {
    pub protocol_version: u32,
    pub tick: u64,
    pub robot: String,
    /// The epoch of the frame it answers.
    #[serde(default)]
    pub epoch: u64,
    pub left: f32,
    pub right: f32,
    /// The brain's module biases after this tick, in the session's colour order, for brains that
    /// have them (the reference brain does). Lets the server chart and summarise remote brains.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bias: Option<Vec<f64>>,
}

impl MotorCommand {
    /// Both wheels stopped: what is applied for a robot whose brain gave no usable answer.
    pub fn stopped(tick: u64, robot: &str) -> MotorCommand {
        MotorCommand {
            protocol_version: crate::PROTOCOL_VERSION,
            tick,
            robot: robot.to_string(),
            epoch: 0,
            left: 0.0,
            right: 0.0,
            bias: None,
        }
    }
}

/// One injected signal in a session's signal log: part of the session's ground state. Unknown
/// fields are refused: a typo such as `"robot"` for `robots` would otherwise deliver the signal
/// to every robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SignalRecord {
    /// Tick whose frame carries the signal.
    pub tick: u64,
    /// In [−1, 1]: +1 is the paper's reward, negative values punish.
    pub value: f32,
    /// Robots that receive it; empty means every robot.
    #[serde(default)]
    pub robots: Vec<String>,
}
