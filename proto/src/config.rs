//! The scenario: arena, obstacles, targets and chain, robots and start poses, sensors, timing and
//! brain parameters. A session is a scenario plus a seed plus a signal log.
//!
//! Coordinates are 2-D, top-down, in metres: `x` to the right in [0, width], `y` up in
//! [0, height]; headings in radians counter-clockwise from +x. Every field has a documented
//! default so a config file only needs what it changes.

use crate::brain::BrainParams;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    /// Preset or scenario name, reported in summaries.
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Seed used when a run does not give one.
    #[serde(default = "default_seed")]
    pub seed: u64,
    #[serde(default)]
    pub arena: Arena,
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// Floor targets, one per colour.
    pub targets: Vec<Target>,
    /// Colours in activation order. Also fixes the colour order of brains and frames.
    pub chain: Vec<String>,
    pub robots: Vec<RobotStart>,
    #[serde(default)]
    pub body: RobotBody,
    #[serde(default)]
    pub sensors: Sensors,
    #[serde(default)]
    pub timing: Timing,
    #[serde(default)]
    pub brain: BrainParams,
    /// Where each robot's brain runs: `local` (default, in-process) or `remote` (over Zenoh).
    #[serde(default)]
    pub brains: BTreeMap<String, BrainHost>,
}

fn default_seed() -> u64 {
    1
}

impl ScenarioConfig {
    /// The colour order of modules and frames: the chain order.
    pub fn colours(&self) -> &[String] {
        &self.chain
    }

    /// Where `robot`'s brain runs.
    pub fn brain_host(&self, robot: &str) -> BrainHost {
        self.brains.get(robot).copied().unwrap_or_default()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BrainHost {
    #[default]
    Local,
    Remote,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Arena {
    /// Inner width along x (m). Paper: 3.
    pub width: f32,
    /// Inner height along y (m). Paper: 2.
    pub height: f32,
    /// Wall thickness (m), outside the inner area.
    pub wall_thickness: f32,
}

impl Default for Arena {
    fn default() -> Self {
        Arena { width: 3.0, height: 2.0, wall_thickness: 0.05 }
    }
}

/// A fixed box obstacle, centred at (x, y), rotated by `angle` (rad).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    pub x: f32,
    pub y: f32,
    pub width: f32,
    pub height: f32,
    #[serde(default)]
    pub angle: f32,
}

/// A coloured floor disc.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Target {
    pub colour: String,
    pub x: f32,
    pub y: f32,
    #[serde(default = "default_target_radius")]
    pub radius: f32,
}

fn default_target_radius() -> f32 {
    0.12
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotStart {
    pub id: String,
    pub x: f32,
    pub y: f32,
    /// Radians, counter-clockwise from +x.
    #[serde(default)]
    pub heading: f32,
}

/// The robot's body: a TriBot-sized differential-drive disc. **(assumed)**
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotBody {
    /// Collision radius (m).
    pub radius: f32,
    /// Distance between the wheels (m).
    pub wheel_base: f32,
    /// Top wheel speed (m/s); commands are clamped to ±this.
    pub max_speed: f32,
}

impl Default for RobotBody {
    fn default() -> Self {
        RobotBody { radius: 0.1, wheel_base: 0.18, max_speed: 0.3 }
    }
}

/// Sensor geometry and scaling. **(assumed)** — the paper gives none of these.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sensors {
    /// Distance rays leave the body at ±`distance_angle` (rad) from the heading.
    pub distance_angle: f32,
    /// Range of a distance ray beyond the body surface (m).
    pub distance_range: f32,
    /// Total horizontal field of view of the camera (rad), split into three equal sectors.
    pub camera_fov: f32,
    /// Camera range (m): targets farther away are not seen.
    pub camera_range: f32,
    /// Rays cast per sector to measure how much of it the target fills (and what occludes it).
    pub camera_rays_per_sector: u32,
    /// Target sensors sit at this distance ahead of the body centre (m) ...
    pub target_sensor_forward: f32,
    /// ... and this far to the left / right of the heading line (m).
    pub target_sensor_lateral: f32,
}

impl Default for Sensors {
    fn default() -> Self {
        Sensors {
            distance_angle: 0.5,
            distance_range: 0.25,
            camera_fov: 1.6,
            camera_range: 4.0,
            camera_rays_per_sector: 16,
            target_sensor_forward: 0.08,
            target_sensor_lateral: 0.05,
        }
    }
}

/// Time per robot step. **(assumed)**
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Simulated robot time of one robot step (s): wheel speeds are held this long.
    pub step_seconds: f32,
    /// Physics substep (s); `step_seconds` must be a whole multiple of it.
    pub physics_dt: f32,
}

impl Default for Timing {
    fn default() -> Self {
        Timing { step_seconds: 1.0, physics_dt: 0.02 }
    }
}
