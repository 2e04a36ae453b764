//! The scenario: arena, obstacles, targets and chain, robots and start poses, sensors, timing and
//! brain parameters. A session is a scenario plus a seed plus a signal log.
//!
//! Coordinates are 2-D, top-down, in metres: `x` to the right in [0, width], `y` up in
//! [0, height]; headings in radians counter-clockwise from +x. Every field has a documented
//! default so a config file only needs what it changes.

use crate::brain::{AdaptationRule, BrainParams};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    /// Preset or scenario name, reported in summaries.
    pub name: String,
    /// Free text for people: what the scenario is for.
    #[serde(default)]
    pub description: String,
    /// Seed used when a run does not give one.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The walled area (default: the paper's 3 m × 2 m).
    #[serde(default)]
    pub arena: Arena,
    /// Fixed box obstacles inside the arena (default: none).
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// Floor targets, one per colour; every target's colour appears exactly once in `chain`.
    pub targets: Vec<Target>,
    /// Colours in activation order (at least two). Also fixes the colour order of brains and
    /// frames.
    pub chain: Vec<String>,
    /// Robots and their start poses, in a fixed order: the order of frames, commands and seeds.
    pub robots: Vec<RobotStart>,
    /// The body every robot shares (the robots are homogeneous).
    #[serde(default)]
    pub body: RobotBody,
    /// Sensor geometry shared by every robot.
    #[serde(default)]
    pub sensors: Sensors,
    /// Duration of a robot step and of a physics substep.
    #[serde(default)]
    pub timing: Timing,
    /// Parameters of the reference spiking brain.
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

    /// The parameters every robot's brain is built with: `brain`, with the `team` rule
    /// resolved into the paper's with its ΔV_H computed from the team: −ΔV_D/(2k − 1) for
    /// k = n/R colours per robot (R robots, n colours), computed in that order so that the
    /// paper's team gets exactly the paper's −0.6. For a config that passed
    /// [`crate::validate`] (R ≤ n under `team`).
    pub fn brain_params(&self) -> BrainParams {
        let mut p = self.brain.clone();
        if p.adaptation_rule == AdaptationRule::Team {
            let k = self.chain.len() as f64 / self.robots.len() as f64;
            p.adaptation_rule = AdaptationRule::Paper;
            p.delta_vh = -p.delta_vd / (2.0 * k - 1.0);
        }
        p
    }

    /// Where `robot`'s brain runs.
    pub fn brain_host(&self, robot: &str) -> BrainHost {
        self.brains.get(robot).copied().unwrap_or_default()
    }
}

/// Where a robot's brain runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum BrainHost {
    /// In-process reference brain.
    #[default]
    Local,
    /// A brain that attaches over Zenoh.
    Remote,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Arena {
    /// Inner width along x (m). Paper: 3.
    pub width: f32,
    /// Inner height along y (m). Paper: 2.
    pub height: f32,
    /// Wall thickness (m), outside the inner area. **(assumed)** Only needs to be thick enough
    /// that nothing tunnels through it.
    pub wall_thickness: f32,
}

impl Default for Arena {
    fn default() -> Self {
        Arena {
            width: 3.0,
            height: 2.0,
            wall_thickness: 0.05,
        }
    }
}

/// A fixed box obstacle, centred at (x, y), rotated by `angle` (rad). It blocks robots, distance
/// rays and the camera. The whole box, rotated, must lie inside the arena.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// Centre x (m).
    pub x: f32,
    /// Centre y (m).
    pub y: f32,
    /// Extent along the box's own x axis (m), before rotation.
    pub width: f32,
    /// Extent along the box's own y axis (m), before rotation.
    pub height: f32,
    /// Rotation (rad, counter-clockwise). Default 0.
    #[serde(default)]
    pub angle: f32,
}

/// A coloured floor disc. Targets never block anything; only the active one can be seen or
/// reached. The disc must lie inside the arena and not overlap another target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Target {
    /// Colour name, `[A-Za-z0-9_-]{1,64}`, unique among targets.
    pub colour: String,
    /// Centre x (m).
    pub x: f32,
    /// Centre y (m).
    pub y: f32,
    /// Disc radius (m). Default 0.12. **(assumed)**
    #[serde(default = "default_target_radius")]
    pub radius: f32,
}

fn default_target_radius() -> f32 {
    0.12
}

/// A robot and its start pose. The body must fit inside the arena, clear of obstacles and of the
/// other robots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct RobotStart {
    /// Robot id, `[A-Za-z0-9_-]{1,64}`, unique.
    pub id: String,
    /// Start centre x (m).
    pub x: f32,
    /// Start centre y (m).
    pub y: f32,
    /// Radians, counter-clockwise from +x.
    #[serde(default)]
    pub heading: f32,
}

/// The robot's body: a TriBot-sized differential-drive disc. **(assumed)**
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields, default)]
pub struct RobotBody {
    /// Collision radius (m). Default 0.1.
    pub radius: f32,
    /// Distance between the wheels (m): turn rate = (right − left) / wheel_base. Default 0.18.
    pub wheel_base: f32,
    /// Top wheel speed (m/s); commands are clamped to ±this. Default 0.3.
    pub max_speed: f32,
}

impl Default for RobotBody {
    fn default() -> Self {
        RobotBody {
            radius: 0.1,
            wheel_base: 0.18,
            max_speed: 0.3,
        }
    }
}

/// Sensor geometry and scaling. **(assumed)** — the paper gives none of these.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Sensors {
    /// Distance rays leave the body surface at ±`distance_angle` (rad) from the heading, left =
    /// counter-clockwise. Default 0.5, in [0, π].
    pub distance_angle: f32,
    /// Range of a distance ray beyond the body surface (m); proximity = 1 − hit / range.
    /// Default 0.25.
    pub distance_range: f32,
    /// Total horizontal field of view of the camera (rad), split into three equal sectors
    /// (left = counter-clockwise side, centre, right). The camera sits on the body's front
    /// surface. Default 1.6, in (0, 2π).
    pub camera_fov: f32,
    /// Camera range (m) from the camera: targets farther away are not seen. Default 4.
    pub camera_range: f32,
    /// Rays cast per sector (evenly spread, 1..=1024) to measure how much of it the target
    /// fills and what occludes it; vision = hits / rays. Default 16.
    pub camera_rays_per_sector: u32,
    /// Target sensors sit at this distance ahead of the body centre (m) ... Default 0.08.
    pub target_sensor_forward: f32,
    /// ... and this far to the left / right of the heading line (m). Default 0.05.
    pub target_sensor_lateral: f32,
    /// A wall, obstacle or robot closer to the body surface than this (m) counts as a contact.
    /// Must be below the body radius. Default 0.005. **(assumed)**
    pub contact_margin: f32,
    /// A contact within this angle (rad) of the heading, ahead, is head-on and sets both contact
    /// sensors. The contact sensors are front bumpers: contacts on the rear half are not sensed. Default 0.2, in [0, π/2]. **(assumed)**
    pub contact_head_on: f32,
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
            contact_margin: 0.005,
            contact_head_on: 0.2,
        }
    }
}

/// Time per robot step. **(assumed)**
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Simulated robot time of one robot step (s): wheel speeds are held this long. Default 1.
    pub step_seconds: f32,
    /// Physics substep (s) of the robots rapier moves (those that may touch something; the
    /// others follow the closed form of their drive); `step_seconds` must be a whole multiple of
    /// it (at most 100000 substeps), and a robot at top speed may move at most a quarter of its
    /// radius per substep so that nothing tunnels. Contacts are sampled at the end of every
    /// substep; target reaches are found exactly along each substep's motion. Default 0.05
    /// (docs/MODEL.md, "The arena's integration rule").
    pub physics_dt: f32,
}

impl Default for Timing {
    fn default() -> Self {
        Timing {
            step_seconds: 1.0,
            physics_dt: 0.05,
        }
    }
}
