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
    ("swarm-6", include_str!("../presets/swarm-6.json")),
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

#[cfg(test)]
mod tests {
    use super::*;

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
        assert_eq!(names(), vec!["paper-sim1", "paper-sim2", "swarm-6"]);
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
        let swarm = get("swarm-6").expect("swarm-6");
        assert_eq!((swarm.robots.len(), swarm.chain.len()), (6, 6));
    }
}
