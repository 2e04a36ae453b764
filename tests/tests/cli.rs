//! The CLI as a user drives it: presets, run (with --json, --out, --signals), sweep, and errors.

use swarmstep_tests::{last_json_line, run_ok, swarmstep};

#[test]
fn presets_lists_the_paper_setups_and_a_swarm() {
    let out = run_ok(&["presets"]);
    let text = String::from_utf8_lossy(&out.stdout);
    for name in ["paper-sim1", "paper-sim2", "swarm-3x3", "swarm-6x6"] {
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
fn run_and_sweep_refuse_remote_brains_naming_the_robot() {
    // `run` and `sweep` have no Zenoh peer: a config with a remote brain must not quietly run
    // that brain in-process.
    let dir = tempfile::tempdir().expect("tempdir");
    let out = run_ok(&["presets", "--show", "paper-sim1"]);
    let mut cfg: serde_json::Value = serde_json::from_slice(&out.stdout).expect("preset JSON");
    cfg["brains"] = serde_json::json!({"r2": "remote"});
    let path = dir.path().join("remote.json");
    std::fs::write(&path, cfg.to_string()).expect("write config");
    let path = path.to_str().expect("utf8");
    for args in [
        vec!["run", "--config", path, "--rewards", "1"],
        vec![
            "sweep",
            "--config",
            path,
            "--seeds",
            "1..2",
            "--rewards",
            "1",
        ],
    ] {
        let out = swarmstep().args(&args).output().expect("spawn");
        assert!(!out.status.success(), "{args:?} ran a remote brain locally");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("brains.r2") && err.contains("swarmstep serve"),
            "{args:?}: the error does not name the robot or the way out: {err}"
        );
    }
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
    assert_eq!(s["cells"][0]["division_of_labour"]["n"], 3);
    assert_eq!(s["sweep"]["seeds"], serde_json::json!([1, 2, 3]));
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
    let ok = s["cells"][0]["division_of_labour"]["count"]
        .as_u64()
        .expect("count");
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

/// The paper preset as the first version ran it (STDP on during the experiment, inactivation
/// blinding vision only): with seed 20 the division of labour first holds at reward 14, is
/// lost, and holds again for good from reward 20 — the case in which "first" and "held from"
/// differ (seed 8 before the arena's integration rule of docs/MODEL.md §6).
fn drifting_paper_sim1(dir: &std::path::Path) -> std::path::PathBuf {
    let out = run_ok(&["presets", "--show", "paper-sim1"]);
    let mut cfg: serde_json::Value = serde_json::from_slice(&out.stdout).expect("preset JSON");
    cfg["brain"]["stdp_enabled"] = serde_json::json!(true);
    cfg["brain"]["inactivation"] = serde_json::json!("vision");
    let path = dir.join("drifting.json");
    std::fs::write(&path, cfg.to_string()).expect("write config");
    path
}

/// Per reward (from bias.csv): whether the division of labour held right after it.
fn division_per_reward(bias_csv: &str, i_ina: f64) -> Vec<(u64, bool)> {
    use std::collections::BTreeMap;
    // reward -> robot -> active colours
    let mut active: BTreeMap<u64, BTreeMap<String, Vec<String>>> = BTreeMap::new();
    for line in bias_csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (reward, robot, colour, b): (u64, &str, &str, f64) = (
            f[0].parse().expect("reward"),
            f[2],
            f[3],
            f[4].parse().expect("bias"),
        );
        let set = active
            .entry(reward)
            .or_default()
            .entry(robot.to_string())
            .or_default();
        if b > i_ina {
            set.push(colour.to_string());
        }
    }
    active
        .into_iter()
        .map(|(reward, robots)| {
            let mut all: Vec<&String> = robots.values().flatten().collect();
            let n = all.len();
            all.sort();
            all.dedup();
            let ok = robots.values().all(|s| !s.is_empty()) && all.len() == n && n == 4;
            (reward, ok)
        })
        .collect()
}

#[test]
fn division_of_labour_reports_when_it_first_held_and_since_when_it_holds() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = drifting_paper_sim1(dir.path());
    let out_dir = dir.path().join("out");
    let s = last_json_line(&run_ok(&[
        "run",
        "--config",
        config.to_str().expect("utf8"),
        "--seed",
        "20",
        "--json",
        "--out",
        out_dir.to_str().expect("utf8"),
    ]));
    assert!(
        s.get("division_of_labour_at").is_none(),
        "the ambiguous field is gone: {s}"
    );
    let bias = std::fs::read_to_string(out_dir.join("bias.csv")).expect("bias.csv");
    let per_reward = division_per_reward(&bias, 14.0);
    let first = per_reward.iter().find(|(_, ok)| *ok).map(|(r, _)| *r);
    let held = match per_reward.last() {
        Some((_, true)) => per_reward
            .iter()
            .rev()
            .take_while(|(_, ok)| *ok)
            .last()
            .map(|(r, _)| *r),
        _ => None,
    };
    assert_eq!(s["division_of_labour_first_at"].as_u64(), first, "{s}");
    assert_eq!(s["division_of_labour_held_from"].as_u64(), held, "{s}");
    assert_eq!(s["division_of_labour"], held.is_some());
    let (first, held) = (first.expect("reached"), held.expect("held at the end"));
    assert!(
        first < held,
        "seed 20 first reaches the division at {first} and holds it for good from {held}"
    );
    let text = String::from_utf8_lossy(
        &run_ok(&[
            "run",
            "--config",
            config.to_str().expect("utf8"),
            "--seed",
            "20",
        ])
        .stdout,
    )
    .to_string();
    assert!(
        text.contains(&format!("held from reward {held}"))
            && text.contains(&format!("first reached at reward {first}")),
        "{text}"
    );
}

#[test]
fn targets_and_trajectories_number_ticks_alike() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out_dir = dir.path().join("out");
    let s = last_json_line(&run_ok(&[
        "run",
        "--preset",
        "paper-sim1",
        "--rewards",
        "3",
        "--json",
        "--out",
        out_dir.to_str().expect("utf8"),
    ]));
    let ticks = s["ticks"].as_u64().expect("ticks");
    let read = |f: &str| std::fs::read_to_string(out_dir.join(f)).expect(f);
    let traj = read("trajectories.csv");
    let mut lines = traj.lines();
    assert_eq!(lines.next(), Some("cycle,tick,robot,x,y,heading"));
    // (tick, robot) -> (cycle, x, y)
    let mut pose = std::collections::BTreeMap::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let tick: u64 = f[1].parse().expect("tick");
        let p: (u64, f64, f64) = (
            f[0].parse().expect("cycle"),
            f[2 + 1].parse().expect("x"),
            f[2 + 2].parse().expect("y"),
        );
        pose.insert((tick, f[2].to_string()), p);
    }
    // One row per robot for each of the ticks 0..ticks-1, numbered as the events number them.
    let seen: std::collections::BTreeSet<u64> = pose.keys().map(|(t, _)| *t).collect();
    assert_eq!(seen, (0..ticks).collect(), "ticks of trajectories.csv");
    assert_eq!(pose.len() as u64, 2 * ticks);
    // Each cycle has as many ticks as cycles.csv says.
    for line in read("cycles.csv").lines().skip(1) {
        let (cycle, steps) = line.split_once(',').expect("cycle,steps");
        let c: u64 = cycle.parse::<u64>().expect("cycle") - 1;
        let n = pose
            .iter()
            .filter(|((_, r), p)| r == "r1" && p.0 == c)
            .count();
        assert_eq!(n.to_string(), steps, "cycle {cycle}");
    }
    // The row of a reach's tick is where the robot was right after reaching the target.
    let cfg: serde_json::Value = serde_json::from_str(&read("config.json")).expect("config");
    for line in read("targets.csv").lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let tick: u64 = f[0].parse().expect("tick");
        let target = cfg["targets"]
            .as_array()
            .expect("targets")
            .iter()
            .find(|t| t["colour"] == f[2])
            .expect("target of the colour");
        let (tx, ty) = (
            target["x"].as_f64().expect("x"),
            target["y"].as_f64().expect("y"),
        );
        let (_, x, y) = pose[&(tick, f[1].to_string())];
        let d = (x - tx).hypot(y - ty);
        // Target sensor within the disc (0.12 m + 0.094 m off the centre), then at most 0.3 m
        // more of driving in the rest of the tick.
        assert!(
            d < 0.55,
            "{line}: robot {d} m from the target at the end of its tick"
        );
    }
}

/// `--set` makes a grid; each cell's run is the run of `swarmstep run` with that value; the
/// deterministic part of the output does not depend on the thread count; `--out` writes the
/// table and a plot per metric.
#[test]
fn sweep_grid_cells_runs_and_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out_dir = dir.path().join("sweep");
    let args = [
        "sweep",
        "--preset",
        "paper-sim2",
        "--seeds",
        "1..2",
        "--rewards",
        "2",
        "--set",
        "brain.delta_vd=1.2,2.4",
        "--set",
        "robots[0].heading=0,1.5",
        "--json",
    ];
    let mut with_out = args.to_vec();
    with_out.extend(["--out", out_dir.to_str().expect("utf8")]);
    let one = swarmstep()
        .args(&with_out)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .expect("spawn");
    assert!(
        one.status.success(),
        "{}",
        String::from_utf8_lossy(&one.stderr)
    );
    let a = last_json_line(&one);
    let b = last_json_line(&run_ok(&args));
    for key in ["sweep", "cells", "runs"] {
        assert_eq!(a[key], b[key], "{key} differs between 1 and all threads");
    }
    assert_eq!(a["sweep"]["format"], 1);
    assert_eq!(a["sweep"]["config_hash"].as_str().map(str::len), Some(64));
    assert_eq!(a["sweep"]["grid"][1]["path"], "robots[0].heading");
    let cells = a["cells"].as_array().expect("cells");
    assert_eq!(cells.len(), 4);
    assert_eq!(cells[1]["set"]["brain.delta_vd"], 1.2);
    assert_eq!(cells[1]["set"]["robots[0].heading"], 1.5);
    assert_eq!(a["runs"].as_array().map(Vec::len), Some(8));
    assert_eq!(a["timing"]["runs"].as_array().map(Vec::len), Some(8));
    let run3 = &a["runs"][3];
    assert_eq!(
        (run3["cell"].as_u64(), run3["seed"].as_u64()),
        (Some(1), Some(2))
    );
    // Cell 2 (delta_vd 2.4, heading 0), seed 2, is `run` of that config.
    let cfg_out = run_ok(&["presets", "--show", "paper-sim2"]);
    let mut cfg: serde_json::Value = serde_json::from_slice(&cfg_out.stdout).expect("preset");
    cfg["brain"] = serde_json::json!({"delta_vd": 2.4});
    cfg["robots"][0]["heading"] = serde_json::json!(0);
    let path = dir.path().join("cell2.json");
    std::fs::write(&path, cfg.to_string()).expect("write");
    let single = last_json_line(&run_ok(&[
        "run",
        "--config",
        path.to_str().expect("utf8"),
        "--seed",
        "2",
        "--rewards",
        "2",
        "--json",
    ]));
    assert_eq!(a["runs"][5]["cell"], 2);
    assert_eq!(a["runs"][5]["state_hash"], single["state_hash"]);
    for f in [
        "sweep.json",
        "cells.csv",
        "division.svg",
        "held_from.svg",
        "early.svg",
        "late.svg",
        "steps_to_rewards.svg",
    ] {
        let meta = std::fs::metadata(out_dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(meta.len() > 0, "{f} is empty");
    }
    let csv = std::fs::read_to_string(out_dir.join("cells.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 5);
    assert!(csv.starts_with("cell,brain.delta_vd,robots[0].heading,runs,division_count"));
    // The printed table names the cells and their intervals.
    let table = String::from_utf8_lossy(&run_ok(&args[..args.len() - 1]).stdout).to_string();
    assert!(
        table.contains("brain.delta_vd") && table.contains("2.4"),
        "{table}"
    );
    assert!(table.contains("/2 ["), "{table}");
}

#[test]
fn sweep_refuses_bad_paths_and_values_naming_them() {
    for (set, want) in [
        ("brain.delta_vdd=1", "brain.delta_vdd"),
        ("robots[5].x=1", "robots has 2 entries"),
        ("arena.width=wide", "arena.width"),
        ("brain.i_ina=25", "brain.i_ina"),
    ] {
        let out = swarmstep()
            .args(["sweep", "--seeds", "1..2", "--rewards", "1", "--set", set])
            .output()
            .expect("spawn");
        assert!(!out.status.success(), "{set} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{set}: {err}");
    }
}

#[test]
fn a_signal_log_with_an_unknown_field_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let log = dir.path().join("typo.json");
    // `robot` for `robots`: read leniently it would punish every robot.
    std::fs::write(&log, r#"[{"tick": 3, "value": -1, "robot": ["r1"]}]"#).expect("write");
    let out = swarmstep()
        .args([
            "run",
            "--rewards",
            "1",
            "--signals",
            log.to_str().expect("utf8"),
        ])
        .output()
        .expect("spawn");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("[0].robot: unknown field `robot`"), "{err}");
}
