//! The CLI as a user drives it: presets, run (with --json, --out, --signals), sweep, and errors.

use swarmstep_tests::{last_json_line, run_ok, swarmstep};

#[test]
fn presets_lists_the_paper_setups_and_a_swarm() {
    let out = run_ok(&["presets"]);
    let text = String::from_utf8_lossy(&out.stdout);
    for name in ["paper-sim1", "paper-sim2", "swarm-6"] {
        assert!(text.contains(name), "presets does not list {name}:\n{text}");
    }
    let out = run_ok(&["presets", "--show", "paper-sim1"]);
    let cfg: serde_json::Value = serde_json::from_slice(&out.stdout).expect("preset JSON");
    assert_eq!(cfg["robots"].as_array().map(Vec::len), Some(2));
    assert_eq!(cfg["chain"].as_array().map(Vec::len), Some(4));
}

#[test]
fn paper_sim1_reaches_a_division_of_labour_with_the_documented_json() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out_dir = dir.path().join("out");
    let out = run_ok(&[
        "run",
        "--preset",
        "paper-sim1",
        "--json",
        "--out",
        out_dir.to_str().expect("utf8"),
    ]);
    let s = last_json_line(&out);
    for key in [
        "preset",
        "seed",
        "rewards",
        "ticks",
        "division_of_labour",
        "state_hash",
        "robots",
    ] {
        assert!(s.get(key).is_some(), "summary lacks {key}: {s}");
    }
    assert_eq!(s["preset"], "paper-sim1");
    assert_eq!(s["rewards"], 60);
    assert_eq!(s["division_of_labour"], true, "no division of labour: {s}");
    assert_eq!(s["state_hash"].as_str().map(str::len), Some(64));
    let robots = s["robots"].as_array().expect("robots");
    assert_eq!(robots.len(), 2);
    let mut seen = std::collections::BTreeSet::new();
    for r in robots {
        for key in [
            "id",
            "active_colours",
            "bias",
            "inactivated_at",
            "targets_reached",
        ] {
            assert!(r.get(key).is_some(), "robot lacks {key}: {r}");
        }
        let active = r["active_colours"].as_array().expect("active_colours");
        assert!(!active.is_empty());
        for c in active {
            assert!(
                seen.insert(c.as_str().expect("colour").to_string()),
                "colour {c} shared"
            );
        }
        // Inactivation happens after tens of rewards, as in the paper, not after two.
        for (colour, at) in r["inactivated_at"].as_object().expect("inactivated_at") {
            let at = at.as_u64().expect("reward index");
            assert!(
                (3..=60).contains(&at),
                "{colour} inactivated at reward {at}"
            );
        }
    }
    assert_eq!(seen.len(), 4, "active colours do not cover the chain: {s}");
    for f in [
        "bias.csv",
        "targets.csv",
        "trajectories.csv",
        "cycles.csv",
        "manifest.json",
        "bias.svg",
        "targets.svg",
    ] {
        let p = out_dir.join(f);
        let meta = std::fs::metadata(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(meta.len() > 0, "{f} is empty");
    }
    let bias = std::fs::read_to_string(out_dir.join("bias.csv")).expect("bias.csv");
    // One line per (reward, robot, colour), plus the header.
    assert_eq!(bias.lines().count(), 1 + 60 * 2 * 4);
}

#[test]
fn same_seed_same_hash_other_seed_other_hash() {
    let args = |seed: &str| {
        vec![
            "run",
            "--preset",
            "paper-sim2",
            "--seed",
            seed,
            "--rewards",
            "3",
            "--json",
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>()
    };
    let hash = |seed: &str| {
        let a = args(seed);
        let out = run_ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
        last_json_line(&out)["state_hash"]
            .as_str()
            .expect("hash")
            .to_string()
    };
    let a = hash("7");
    assert_eq!(a, hash("7"));
    assert_ne!(a, hash("8"));
}

#[test]
fn a_signal_log_changes_the_run_and_replays_exactly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let log = dir.path().join("signals.json");
    std::fs::write(
        &log,
        r#"[{"tick": 5, "value": -1.0}, {"tick": 9, "value": 0.5, "robots": ["r2"]}]"#,
    )
    .expect("write log");
    let base = [
        "run",
        "--preset",
        "paper-sim1",
        "--rewards",
        "1000",
        "--max-ticks",
        "40",
        "--json",
    ];
    let plain = last_json_line(&run_ok(&base));
    let mut with = base.to_vec();
    with.extend(["--signals", log.to_str().expect("utf8")]);
    let a = last_json_line(&run_ok(&with));
    let b = last_json_line(&run_ok(&with));
    assert_eq!(a["ticks"], 40);
    assert_eq!(a["state_hash"], b["state_hash"]);
    assert_ne!(a["state_hash"], plain["state_hash"]);
}

#[test]
fn an_invalid_config_is_refused_naming_the_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = run_ok(&["presets", "--show", "paper-sim1"]);
    let mut cfg: serde_json::Value = serde_json::from_slice(&out.stdout).expect("preset JSON");
    cfg["targets"][1]["x"] = serde_json::json!(12.0);
    let path = dir.path().join("bad.json");
    std::fs::write(&path, cfg.to_string()).expect("write config");
    let out = swarmstep()
        .args(["run", "--config", path.to_str().expect("utf8")])
        .output()
        .expect("spawn");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("targets[1]"),
        "error does not name the field: {err}"
    );
}

#[test]
fn unknown_preset_lists_the_known_ones() {
    let out = swarmstep()
        .args(["run", "--preset", "nope"])
        .output()
        .expect("spawn");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("paper-sim1"), "{err}");
}

#[test]
fn sweep_reports_every_seed() {
    let out = run_ok(&[
        "sweep",
        "--preset",
        "paper-sim1",
        "--seeds",
        "1..3",
        "--rewards",
        "2",
        "--json",
    ]);
    let s = last_json_line(&out);
    let runs = s["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 3);
    let seeds: Vec<u64> = runs
        .iter()
        .map(|r| r["seed"].as_u64().expect("seed"))
        .collect();
    assert_eq!(seeds, [1, 2, 3]);
    assert!(s["division_of_labour"].as_u64().is_some());
    // A sweep run is the same run as `swarmstep run` with that seed.
    let single = last_json_line(&run_ok(&[
        "run",
        "--preset",
        "paper-sim1",
        "--seed",
        "2",
        "--rewards",
        "2",
        "--json",
    ]));
    assert_eq!(runs[1]["state_hash"], single["state_hash"]);
}

/// MODEL.md §5 / the arena issue: over seeds 1..20 of each paper preset, at least 18 of 20 runs
/// end in a full division of labour within 60 rewards, and biases cross I_ina after tens of
/// rewards, not after two and not after hundreds.
fn sweep_divides_labour(preset: &str) {
    let out = run_ok(&[
        "sweep",
        "--preset",
        preset,
        "--seeds",
        "1..20",
        "--rewards",
        "60",
        "--json",
    ]);
    let s = last_json_line(&out);
    let runs = s["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 20);
    let ok = s["division_of_labour"].as_u64().expect("count");
    assert_eq!(
        ok as usize,
        runs.iter()
            .filter(|r| r["division_of_labour"] == true)
            .count()
    );
    assert!(
        ok >= 18,
        "{preset}: only {ok} of 20 runs divided the labour"
    );
    let mut crossings: Vec<u64> = runs
        .iter()
        .flat_map(|r| r["robots"].as_array().expect("robots").clone())
        .flat_map(|rb| {
            rb["inactivated_at"]
                .as_object()
                .expect("inactivated_at")
                .values()
                .map(|v| v.as_u64().expect("index"))
                .collect::<Vec<_>>()
        })
        .collect();
    crossings.sort_unstable();
    let median = crossings[crossings.len() / 2];
    assert!(
        (5..=40).contains(&median),
        "{preset}: median crossing at reward {median}"
    );
}

#[test]
fn paper_sim1_sweep_divides_labour() {
    sweep_divides_labour("paper-sim1");
}

#[test]
fn paper_sim2_sweep_divides_labour() {
    sweep_divides_labour("paper-sim2");
}
