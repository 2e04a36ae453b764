//! Every download replays: a session created with a seed and overrides of its own, driven with
//! signals, then each of its downloads (the API's config and signal log, the export's
//! `config.json`, `signals.json` and `replay.json`, `--out DIR`) run again by the documented
//! command gives the session's `state_hash`, bit for bit.

use serde_json::{Value, json};
use std::path::Path;
use swarmstep_tests::{Serve, last_json_line, run_ok, swarmstep};

/// The shared server, its answers unwrapped: this test asserts on success everywhere.
struct Api(Serve);

impl Api {
    async fn get(&self, path: &str) -> Value {
        self.0.get(path).await.unwrap_or_else(|e| panic!("{e:#}"))
    }
    async fn post(&self, path: &str, body: Value) -> Value {
        self.0
            .post(path, body)
            .await
            .unwrap_or_else(|e| panic!("{e:#}"))
    }
}

fn write(dir: &Path, name: &str, v: &Value) -> String {
    let p = dir.join(name);
    std::fs::write(&p, serde_json::to_vec_pretty(v).expect("json")).expect("write");
    p.to_str().expect("utf-8 path").to_string()
}

#[tokio::test(flavor = "multi_thread")]
async fn every_download_of_a_session_replays_to_its_state_hash() {
    let api = Api(Serve::builder().start().expect("swarmstep serve"));

    // A seed that is not the scenario's own (1) and overrides of the config.
    let mut config = api.get("/v1/presets/paper-sim1").await;
    config["brain"]["delta_vd"] = json!(2.2);
    config["robots"][0]["x"] = json!(0.45);
    let created = api
        .post("/v1/sessions", json!({"config": config, "seed": 7}))
        .await;
    let id = created["id"].as_str().expect("session id").to_string();
    let s = format!("/v1/sessions/{id}");
    api.post(&format!("{s}/step"), json!({"ticks": 300})).await;
    api.post(
        &format!("{s}/signals"),
        json!({"value": -1, "robots": ["r1"]}),
    )
    .await;
    api.post(
        &format!("{s}/signals"),
        json!({"value": 0.5, "at_tick": 520}),
    )
    .await;
    api.post(&format!("{s}/step"), json!({"ticks": 450})).await;
    let summary = api.get(&format!("{s}/summary")).await;
    let hash = summary["state_hash"]
        .as_str()
        .expect("state_hash")
        .to_string();
    let ticks = summary["ticks"].as_u64().expect("ticks");
    assert_eq!((summary["seed"].as_u64(), ticks), (Some(7), 750));

    let dir = tempfile::tempdir().expect("tempdir");
    let api_config = api.get(&format!("{s}/config")).await;
    let export_config = api.get(&format!("{s}/export/config.json")).await;
    assert_eq!(
        api_config["seed"],
        json!(7),
        "the config download names the run's seed"
    );
    assert_eq!(api_config["brain"]["delta_vd"], json!(2.2));
    assert_eq!(api_config, export_config, "one config, two routes");
    let api_signals = api.get(&format!("{s}/signals")).await;
    let export_signals = api.get(&format!("{s}/export/signals.json")).await;
    assert_eq!(api_signals, export_signals);
    assert_eq!(api_signals.as_array().map(Vec::len), Some(2));
    let bundle = api.get(&format!("{s}/export/replay.json")).await;
    assert_eq!(bundle["state_hash"].as_str(), Some(hash.as_str()));
    let manifest = api.get(&format!("{s}/export/manifest.json")).await;
    assert_eq!(manifest["ticks"].as_u64(), Some(ticks));
    assert_eq!(manifest["replay"], json!("swarmstep replay replay.json"));

    // The export's file names are distinct.
    let files = api.get(&format!("{s}/export")).await;
    let mut names: Vec<&str> = files
        .as_array()
        .expect("file list")
        .iter()
        .filter_map(|f| f["file"].as_str())
        .collect();
    let n = names.len();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), n, "distinct export names: {names:?}");

    // 1. The replay bundle, by its one command.
    let replay = write(dir.path(), "replay.json", &bundle);
    let out = run_ok(&["replay", &replay, "--json"]);
    assert_eq!(
        last_json_line(&out)["state_hash"].as_str(),
        Some(hash.as_str())
    );
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("reproduced"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // 2. The config and signal downloads with `run`: no `--seed` needed, the config has it.
    for (cfg, sig) in [
        (&api_config, &api_signals),
        (&export_config, &export_signals),
    ] {
        let c = write(dir.path(), "config.json", cfg);
        let g = write(dir.path(), "signals.json", sig);
        let t = ticks.to_string();
        let out = run_ok(&[
            "run",
            "--config",
            &c,
            "--signals",
            &g,
            "--max-ticks",
            &t,
            "--rewards",
            "100000",
            "--json",
        ]);
        assert_eq!(
            last_json_line(&out)["state_hash"].as_str(),
            Some(hash.as_str())
        );
    }

    // 3. `--out DIR` of a run replays too, with a seed of its own given on the command line.
    let c = write(dir.path(), "config.json", &api_config);
    let out_dir = dir.path().join("out");
    let out = run_ok(&[
        "run",
        "--config",
        &c,
        "--seed",
        "11",
        "--max-ticks",
        "200",
        "--out",
        out_dir.to_str().expect("utf-8"),
        "--json",
    ]);
    let run_hash = last_json_line(&out)["state_hash"]
        .as_str()
        .expect("hash")
        .to_string();
    let written: Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("config.json")).expect("config.json"))
            .expect("json");
    assert_eq!(written["seed"], json!(11));
    let out = run_ok(&[
        "replay",
        out_dir.join("replay.json").to_str().expect("utf-8"),
        "--json",
    ]);
    assert_eq!(
        last_json_line(&out)["state_hash"].as_str(),
        Some(run_hash.as_str())
    );

    // 4. A bundle that does not reproduce is said to, with a non-zero exit.
    let mut wrong = bundle.clone();
    wrong["signals"] = json!([]);
    let bad = write(dir.path(), "wrong.json", &wrong);
    let out = swarmstep().args(["replay", &bad]).output().expect("spawn");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a replay that differs must fail");
    assert!(err.contains("differs from the run's"), "{err}");
}
