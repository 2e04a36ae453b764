//! `swarmstep paper`: its measurements of each run agree with the same run's `run --json`
//! summary, and its table lists every number of the paper with ours beside it.

use swarmstep_tests::{last_json_line, run_ok};

#[test]
fn the_paper_table_measures_what_the_runs_report() {
    let out = run_ok(&["paper", "--seeds", "1..2", "--rewards", "12", "--json"]);
    let report = last_json_line(&out);
    let runs = report["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 4, "two seeds of two simulations");
    for run in runs {
        let sim = run["sim"].as_u64().expect("sim");
        let seed = run["seed"].as_u64().expect("seed").to_string();
        let preset = format!("paper-sim{sim}");
        let s = last_json_line(&run_ok(&[
            "run",
            "--preset",
            &preset,
            "--seed",
            &seed,
            "--rewards",
            "12",
            "--json",
        ]));
        assert_eq!(
            run["state_hash"], s["state_hash"],
            "{preset} seed {seed}: the same run"
        );
        let first = s["robots"]
            .as_array()
            .expect("robots")
            .iter()
            .flat_map(|r| {
                r["inactivated_at"]
                    .as_object()
                    .expect("inactivated_at")
                    .values()
                    .filter_map(|v| v.as_u64())
                    .collect::<Vec<_>>()
            })
            .min();
        assert_eq!(
            run["first_crossing"].as_u64(),
            first,
            "{preset} seed {seed}"
        );
        assert_eq!(
            run["division_complete"], s["division_of_labour_first_at"],
            "{preset} seed {seed}"
        );
        assert_eq!(
            run["first_cycle"], s["cycles"]["lengths"][0],
            "{preset} seed {seed}"
        );
        let reaches = run["first_cycle_reaches"].as_array().expect("reaches");
        assert_eq!(
            reaches.len(),
            4,
            "{preset} seed {seed}: four targets in the first cycle"
        );
        // The last reach of the first cycle ends it: its robot step is the cycle's length.
        assert_eq!(reaches[3], run["first_cycle"], "{preset} seed {seed}");
    }
    let rows = report["rows"].as_array().expect("rows");
    assert!(rows.len() >= 10, "every number of the paper: {rows:?}");
    let table =
        String::from_utf8_lossy(&run_ok(&["paper", "--seeds", "1..2", "--rewards", "12"]).stdout)
            .to_string();
    assert!(table.contains("| 1 | first cycle (robot steps)"), "{table}");
    assert!(
        table.contains("| 2 | division complete (reward)"),
        "{table}"
    );
}
