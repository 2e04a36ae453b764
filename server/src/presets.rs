//! The scenarios shipped with the server, embedded from `server/presets/*.json`.
//!
//! The paper publishes no coordinates: every layout here is **(assumed)**, chosen in the spirit
//! of its figures and described in the preset's `description`. Presets leave out every field that
//! equals its default (body, sensors, timing, brain), so serde's defaults fill them.

use swarmstep_proto::ScenarioConfig;

/// Name and JSON text of every preset, in the order they are listed.
const PRESETS: &[(&str, &str)] = &[
    ("paper-sim1", include_str!("../presets/paper-sim1.json")),
    ("paper-sim2", include_str!("../presets/paper-sim2.json")),
    ("swarm-2x3", include_str!("../presets/swarm-2x3.json")),
    ("swarm-3x3", include_str!("../presets/swarm-3x3.json")),
    ("swarm-3x6", include_str!("../presets/swarm-3x6.json")),
    ("swarm-4x4", include_str!("../presets/swarm-4x4.json")),
    ("swarm-6x6", include_str!("../presets/swarm-6x6.json")),
];

/// Names of the presets.
pub fn names() -> Vec<&'static str> {
    PRESETS.iter().map(|(name, _)| *name).collect()
}

/// The preset `name`, parsed; `None` if there is no such preset. (Every preset is tested to
/// parse and validate.)
pub fn get(name: &str) -> Option<ScenarioConfig> {
    let (_, json) = PRESETS.iter().find(|(n, _)| *n == name)?;
    serde_json::from_str(json).ok()
}

/// Every preset with its config; each config's `description` says what it is.
pub fn all() -> Vec<(&'static str, ScenarioConfig)> {
    names()
        .into_iter()
        .filter_map(|n| get(n).map(|c| (n, c)))
        .collect()
}

/// Area per robot (m²) in `paper-sim1`: its 3 m × 2 m arena holds two robots.
const PAPER_AREA_PER_ROBOT: f32 = 3.0;

/// `paper-sim1` scaled to `robots` robots at the paper's density, for the swarm-scale benchmark:
/// the arena keeps its 3 : 2 shape and grows to 3 m² per robot, the four targets keep their
/// relative positions and grow with the arena's side so that they cover the same share of the
/// floor, and the robots start on a regular grid (headings spread evenly). The colours stay the
/// paper's four: every brain has one module per colour of its session, so scaling the colour
/// count with the swarm would make each brain grow with it and no longer be the paper's
/// 32-neuron brain. `robots` must be at least 1; the result passes `swarmstep_proto::validate`.
pub fn scaled_swarm(robots: usize) -> ScenarioConfig {
    let mut c = get("paper-sim1").unwrap_or_else(|| unreachable!("paper-sim1 is tested to parse"));
    let robots = robots.max(1);
    let scale = (robots as f32 / c.robots.len() as f32).sqrt().max(1.0);
    let (w0, h0) = (c.arena.width, c.arena.height);
    let area = PAPER_AREA_PER_ROBOT * robots as f32;
    let (w, h) = ((area * 1.5).sqrt().max(w0), (area / 1.5).sqrt().max(h0));
    c.name = format!("swarm-scaled-{robots}");
    c.description = format!(
        "paper-sim1 scaled to {robots} robots at its density (3 m² per robot): {w:.1} m x {h:.1} m, \
         four targets {scale:.2} times the paper's radius, robots on a grid"
    );
    c.arena.width = w;
    c.arena.height = h;
    for t in &mut c.targets {
        t.x *= w / w0;
        t.y *= h / h0;
        t.radius *= scale;
    }
    // A grid of cells of 3 m² each (1.5 × 2 per paper pair): cols × rows ≥ robots.
    let cols = ((robots as f32 * w / h).sqrt().ceil() as usize).max(1);
    let rows = robots.div_ceil(cols);
    let (dx, dy) = (w / cols as f32, h / rows as f32);
    c.robots = (0..robots)
        .map(|i| {
            let (col, row) = (i % cols, i / cols);
            swarmstep_proto::config::RobotStart {
                id: format!("r{}", i + 1),
                x: (col as f32 + 0.5) * dx,
                y: (row as f32 + 0.5) * dy,
                heading: (i as f32 * 2.399_963) % std::f32::consts::TAU,
            }
        })
        .collect();
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarmstep_proto::brain::AdaptationRule;

    #[test]
    fn every_preset_parses_and_validates() {
        for (name, json) in PRESETS {
            let config: ScenarioConfig = serde_json::from_str(json)
                .unwrap_or_else(|e| panic!("preset {name} does not parse: {e}"));
            assert_eq!(config.name, *name, "preset file and name agree");
            assert!(
                !config.description.is_empty(),
                "preset {name} has a description"
            );
            if let Err(e) = swarmstep_proto::validate(&config) {
                panic!("preset {name} is invalid: {e}");
            }
            crate::sim::World::new(&config)
                .unwrap_or_else(|e| panic!("preset {name} does not build a world: {e}"));
        }
        assert_eq!(all().len(), PRESETS.len());
        assert_eq!(
            names(),
            vec![
                "paper-sim1",
                "paper-sim2",
                "swarm-2x3",
                "swarm-3x3",
                "swarm-3x6",
                "swarm-4x4",
                "swarm-6x6"
            ]
        );
        assert!(get("no-such-preset").is_none());
    }

    #[test]
    fn paper_presets_follow_the_paper() {
        let sim1 = get("paper-sim1").expect("paper-sim1");
        assert_eq!(sim1.chain, ["blue", "yellow", "red", "violet"]);
        let ids: Vec<_> = sim1.robots.iter().map(|r| r.id.as_str()).collect();
        assert_eq!(ids, ["r1", "r2"]);
        assert_eq!((sim1.arena.width, sim1.arena.height), (3.0, 2.0));
        // r2 starts nearer the first target (Fig. 9: it reaches blue first).
        let blue = &sim1.targets[0];
        let d = |r: &swarmstep_proto::config::RobotStart| (r.x - blue.x).hypot(r.y - blue.y);
        assert!(d(&sim1.robots[1]) < d(&sim1.robots[0]));

        let sim2 = get("paper-sim2").expect("paper-sim2");
        assert_eq!(sim2.chain, ["blue", "red", "yellow", "violet"]);
        // The multi-robot presets: robots x colours as named, each with the rule measured to
        // divide it (docs/STUDY.md, "Beyond two robots and four colours"); the paper presets
        // keep the paper's rule and wandering.
        use swarmstep_proto::brain::Exploration::{Scan, Wander};
        let team = AdaptationRule::Team;
        for (name, robots, colours, rule, exploration, delta_vh, bias_min) in [
            ("swarm-2x3", 2, 3, team, Wander, -0.9, 0.0),
            ("swarm-3x3", 3, 3, team, Scan, -1.8, 0.0),
            ("swarm-3x6", 3, 6, team, Scan, -0.6, 0.0),
            ("swarm-4x4", 4, 4, team, Scan, -1.8, 0.0),
            // Six robots: a lost colour is two solo reaches (2 × 1.8) from I_ina = 14.
            ("swarm-6x6", 6, 6, team, Scan, -1.8, 11.6),
        ] {
            let c = get(name).expect(name);
            assert_eq!((c.robots.len(), c.chain.len()), (robots, colours), "{name}");
            let b = &c.brain;
            assert_eq!(
                (b.adaptation_rule, b.exploration),
                (rule, exploration),
                "{name}"
            );
            // The loss every brain of the preset is built with.
            assert_eq!(c.brain_params().delta_vh, delta_vh, "{name}");
            assert_eq!(b.bias_min, bias_min, "{name}");
        }
        assert_eq!(sim1.brain.exploration, Wander);
        assert_eq!(sim1.brain.adaptation_rule, AdaptationRule::Paper);
        assert_eq!(sim2.brain.adaptation_rule, AdaptationRule::Paper);
        assert!(!sim1.brain.stdp_enabled && !sim2.brain.stdp_enabled);
    }

    #[test]
    fn scaled_swarms_validate_and_keep_the_density() {
        for n in [1, 2, 3, 32, 256, 2048] {
            let c = scaled_swarm(n);
            assert_eq!(c.robots.len(), n);
            if let Err(e) = swarmstep_proto::validate(&c) {
                panic!("scaled swarm of {n} is invalid: {e}");
            }
            if n >= 2 {
                let per_robot = c.arena.width * c.arena.height / n as f32;
                assert!(
                    (per_robot - 3.0).abs() < 0.01,
                    "{n}: {per_robot} m² per robot"
                );
            }
        }
        crate::sim::World::new(&scaled_swarm(32)).expect("a world of 32");
    }
}
