//! `swarmstep bench --quick --json` runs end to end and prints every figure with a sane type.
//! No thresholds: a slow machine must never fail this test.

use swarmstep_tests::{last_json_line, run_ok};

fn number(v: &serde_json::Value, path: &str) -> f64 {
    let x = v
        .as_f64()
        .unwrap_or_else(|| panic!("{path} is not a number: {v}"));
    assert!(x.is_finite() && x >= 0.0, "{path} = {x}");
    x
}

fn percentiles(v: &serde_json::Value, path: &str) {
    let p50 = number(&v["p50"], &format!("{path}.p50"));
    let p99 = number(&v["p99"], &format!("{path}.p99"));
    assert!(p50 <= p99, "{path}: p50 {p50} > p99 {p99}");
}

/// `r` is a JSON object with exactly the keys `expected`, in any order.
fn assert_keys(r: &serde_json::Value, expected: &[&str], what: &str) {
    let mut got: Vec<&str> = r
        .as_object()
        .expect("a JSON object")
        .keys()
        .map(String::as_str)
        .collect();
    got.sort_unstable();
    let mut expected = expected.to_vec();
    expected.sort_unstable();
    assert_eq!(got, expected, "{what}");
}

#[test]
fn quick_bench_prints_every_figure() {
    let out = run_ok(&["bench", "--quick", "--json"]);
    let r = last_json_line(&out);
    assert_keys(
        &r,
        &[
            "neuron_updates_per_s",
            "robot_step_us",
            "paper_sim1_40_rewards_s",
            "swarm",
            "remote_tick_overhead_us",
            "remote",
            "zenoh_exchange_us",
            "zenoh_transport",
            "http_neuron_query_ms",
            "peak_rss_mb",
        ],
        "exactly the documented keys",
    );

    for k in ["1", "1000_one_core", "1000_all_cores"] {
        assert!(number(&r["neuron_updates_per_s"][k], k) > 0.0);
    }
    number(&r["robot_step_us"], "robot_step_us");
    number(&r["paper_sim1_40_rewards_s"], "paper_sim1_40_rewards_s");
    number(&r["peak_rss_mb"], "peak_rss_mb");
    let swarm = r["swarm"].as_array().expect("swarm is a list");
    assert!(!swarm.is_empty());
    for s in swarm {
        assert!(s["robots"].as_u64().is_some_and(|n| n >= 1), "{s}");
        number(&s["ticks_per_s"], "ticks_per_s");
        number(&s["real_time_factor"], "real_time_factor");
        let per_robot = number(&s["us_per_robot_tick"], "us_per_robot_tick");
        let floor = number(&s["brain_floor_us"], "brain_floor_us");
        let ratio = number(&s["floor_ratio"], "floor_ratio");
        assert!(floor > 0.0, "{s}");
        assert!(
            (ratio - per_robot / floor).abs() <= 1e-9 * ratio.max(1.0),
            "{s}"
        );
    }
    percentiles(&r["http_neuron_query_ms"], "http_neuron_query_ms");
    percentiles(&r["remote_tick_overhead_us"], "remote_tick_overhead_us");
    percentiles(&r["zenoh_exchange_us"], "zenoh_exchange_us");
    transport_table(&r["zenoh_transport"]);
    // 2 and 32 robots: one runner in the bench's process (2 only), one swarmstep-brain process for
    // all, one process each (built with the workspace, so none is skipped here). The full bench
    // adds 256 robots in one process.
    let cases: Vec<(u64, &str, &str)> = r["remote"]
        .as_array()
        .expect("remote is a list")
        .iter()
        .map(|f| {
            percentiles(&f["round_trip_us"], "remote[].round_trip_us");
            let o = &f["overhead_us"];
            assert!(o["p50"].as_f64() <= o["p99"].as_f64(), "{f}");
            assert!(f["overhead_per_robot_us_p50"].is_number(), "{f}");
            (
                f["robots"].as_u64().expect("robots"),
                f["brains"].as_str().expect("brains"),
                f["tick_encoding"].as_str().expect("tick_encoding"),
            )
        })
        .collect();
    assert_eq!(
        cases,
        [
            (2, "in_process", "binary"),
            (2, "one_process", "binary"),
            (2, "processes", "binary"),
            (32, "one_process", "binary"),
            (32, "processes", "binary")
        ]
    );
}

/// `--only GROUP` prints that group's figures and the peak memory alone; `--only neurons` is
/// what `bench/peers/run.sh` compares with Brian2 and NEST.
#[test]
fn only_prints_one_group_of_figures() {
    let groups: [(&str, &[&str]); 5] = [
        ("neurons", &["neuron_updates_per_s"]),
        ("paper", &["paper_sim1_40_rewards_s", "robot_step_us"]),
        ("swarm", &["swarm"]),
        ("http", &["http_neuron_query_ms"]),
        (
            "remote",
            &[
                "remote",
                "remote_tick_overhead_us",
                "zenoh_exchange_us",
                "zenoh_transport",
            ],
        ),
    ];
    for (group, figures) in groups {
        let out = run_ok(&["bench", "--quick", "--json", "--only", group]);
        let r = last_json_line(&out);
        let expected: Vec<&str> = figures.iter().copied().chain(["peak_rss_mb"]).collect();
        assert_keys(&r, &expected, &format!("--only {group}"));
        number(&r["peak_rss_mb"], "peak_rss_mb");
    }
    let r = last_json_line(&run_ok(&[
        "bench", "--quick", "--json", "--only", "neurons",
    ]));
    for k in ["1", "1000_one_core", "1000_all_cores"] {
        assert!(number(&r["neuron_updates_per_s"][k], k) > 0.0);
    }
}

/// The transport table: each of the eight combinations (query or put, express off or on, the
/// lowlatency transport off or on) once, each with its round trip.
fn transport_table(t: &serde_json::Value) {
    let rows = t.as_array().expect("zenoh_transport is a list");
    let mut seen: Vec<(String, bool, bool)> = rows
        .iter()
        .map(|row| {
            percentiles(&row["round_trip_us"], "zenoh_transport[].round_trip_us");
            (
                row["exchange"].as_str().expect("exchange").to_string(),
                row["express"].as_bool().expect("express"),
                row["lowlatency"].as_bool().expect("lowlatency"),
            )
        })
        .collect();
    seen.sort();
    let mut want = Vec::new();
    for exchange in ["put", "query"] {
        for express in [false, true] {
            for lowlatency in [false, true] {
                want.push((exchange.to_string(), express, lowlatency));
            }
        }
    }
    assert_eq!(seen, want, "{t}");
}
