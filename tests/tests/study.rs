//! The science the CLI answers: the multi-robot presets divide the labour with their rules,
//! the no-adaptation control is the paper's deltas set to zero, and the steps of every cycle
//! are accounted for (search + travel + avoid = cycle length). Short sweeps only: the full
//! tables are docs/STUDY.md's commands.

use swarmstep_tests::{last_json_line, run_ok};

fn sweep(args: &[&str]) -> serde_json::Value {
    let mut all = vec!["sweep", "--json"];
    all.extend_from_slice(args);
    last_json_line(&run_ok(&all))
}

/// The count of runs that end in a full division of labour, and how many ran.
fn divided(args: &[&str]) -> (u64, u64) {
    let s = sweep(args);
    let dol = &s["cells"][0]["division_of_labour"];
    (
        dol["count"].as_u64().expect("count"),
        dol["n"].as_u64().expect("n"),
    )
}

/// Two robots and three colours, where the paper's loss leaves a robot that reaches everything
/// gaining (+0.6 per colour and reward): the preset's `team` loss, the balanced rule's 0.9,
/// divides it (docs/STUDY.md).
#[test]
fn two_robots_three_colours_divide_the_labour_with_the_balanced_rule() {
    let s = sweep(&[
        "--preset",
        "swarm-2x3",
        "--seeds",
        "1..2",
        "--rewards",
        "100",
    ]);
    let dol = &s["cells"][0]["division_of_labour"];
    assert_eq!(dol["n"], 2);
    assert_eq!(
        dol["count"], 2,
        "not every run ends in a full division of labour: {dol}"
    );
    let held = &s["cells"][0]["held_from"];
    assert!(
        held["mean"].as_f64().is_some_and(|m| m < 60.0),
        "the division should hold within tens of rewards: {held}"
    );
}

/// The presets of three, four and six robots divide the labour with the rule they ship (`team`:
/// the paper's rule with the loss at which a shared colour neither grows nor falls, 1.8 where
/// every robot is to keep one colour, the paper's 0.6 where it is to keep two; for six robots
/// with a bias floor), within tens of rewards; with the balanced rule (a loss of 0.6 for four
/// colours) two of four robots keep the same colours (docs/MODEL.md §4, "Which loss divides
/// which team").
#[test]
fn three_four_and_six_robots_divide_the_labour_with_their_presets_rules() {
    for (preset, seeds, rewards) in [
        ("swarm-3x3", "1..2", "20"),
        ("swarm-4x4", "1..2", "20"),
        ("swarm-3x6", "2..3", "40"),
    ] {
        let args = ["--preset", preset, "--seeds", seeds, "--rewards", rewards];
        assert_eq!(divided(&args), (2, 2), "{preset}: not every run divides");
    }
    // Six robots with the preset's bias floor; without it (the paper's floor, 0) a colour every
    // robot has lost stays lost, and its robot is left without work.
    let six = [
        "--preset",
        "swarm-6x6",
        "--seeds",
        "4..5",
        "--rewards",
        "30",
    ];
    assert_eq!(divided(&six), (2, 2), "swarm-6x6: not every run divides");
    let floorless = divided(&[&six[..], &["--set", "brain.bias_min=0"]].concat());
    assert_eq!(
        floorless,
        (0, 2),
        "without the floor these runs should strand a colour"
    );
    let shared = divided(&[
        "--preset",
        "swarm-4x4",
        "--seeds",
        "1..2",
        "--rewards",
        "20",
        "--set",
        "brain.adaptation_rule=balanced",
    ]);
    assert_eq!(shared, (0, 2), "a loss of 0.6 should leave colours shared");
}

/// `team` chooses the paper's loss for the paper's team (the same run, bit for bit: the same
/// `state_hash`) and the balanced rule's for two robots and three colours (the same
/// trajectory and biases; the hash differs, as it covers the brains' parameters, and these
/// name another rule).
#[test]
fn the_team_rule_is_the_papers_on_the_papers_team_and_the_balanced_one_on_two_by_three() {
    let run = |preset: &str, rule: &str| {
        let set = format!("brain.adaptation_rule={rule}");
        let s = sweep(&[
            "--preset",
            preset,
            "--seeds",
            "1",
            "--rewards",
            "15",
            "--set",
            &set,
        ]);
        s["runs"][0].clone()
    };
    let (team, paper) = (run("paper-sim1", "team"), run("paper-sim1", "paper"));
    assert_eq!(team["state_hash"], paper["state_hash"]);
    let trajectory = |r: &serde_json::Value| {
        let biases: Vec<_> = (r["robots"].as_array().expect("robots").iter())
            .map(|robot| robot["bias"].clone())
            .collect();
        (r["ticks"].clone(), r["cycles"].clone(), biases)
    };
    let team = run("swarm-2x3", "team");
    assert_eq!(trajectory(&team), trajectory(&run("swarm-2x3", "balanced")));
    assert_ne!(trajectory(&team), trajectory(&run("swarm-2x3", "paper")));
}

#[test]
fn the_control_is_the_paper_without_deltas() {
    let base = ["--preset", "paper-sim1", "--seeds", "3", "--rewards", "4"];
    let with = |set: &[&str]| sweep(&[&base[..], set].concat());
    let none = with(&["--set", "brain.adaptation_rule=none"]);
    let zero = with(&["--set", "brain.delta_vd=0", "--set", "brain.delta_vh=0"]);
    let (a, b) = (&none["runs"][0], &zero["runs"][0]);
    assert_eq!(a["ticks"], b["ticks"]);
    assert_eq!(a["cycles"], b["cycles"]);
    for r in a["robots"].as_array().expect("robots") {
        for (_, bias) in r["bias"].as_object().expect("bias") {
            assert_eq!(bias.as_f64(), Some(20.0), "{r}");
        }
    }
}

#[test]
fn the_steps_of_every_cycle_are_search_travel_or_avoid() {
    let s = sweep(&[
        "--preset",
        "paper-sim2",
        "--seeds",
        "1..2",
        "--rewards",
        "6",
        "--set",
        "brain.exploration=wander,scan",
        "--late",
        "3",
    ]);
    let runs = s["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 4);
    let mut scanned_differs = false;
    for r in runs {
        let c = &r["cycles"];
        let n = c["lengths"].as_array().expect("lengths").len();
        assert_eq!(n, 6);
        for i in 0..n {
            let sum: u64 = ["search", "travel", "avoid"]
                .iter()
                .map(|k| c[k][i].as_u64().expect("phase"))
                .sum();
            assert_eq!(Some(sum), c["lengths"][i].as_u64(), "cycle {i} of {r}");
        }
        assert!(
            c["travel"]
                .as_array()
                .expect("travel")
                .iter()
                .any(|t| t != 0)
        );
    }
    for seed in 0..2 {
        scanned_differs |= runs[seed]["cycles"] != runs[2 + seed]["cycles"];
    }
    assert!(scanned_differs, "scanning changed nothing");
    for cell in s["cells"].as_array().expect("cells") {
        assert!(cell["late_search"]["mean"].as_f64().is_some(), "{cell}");
    }
}
