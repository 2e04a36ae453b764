//! The HTTP API against its own OpenAPI document: schemathesis (PyPI) fuzzes every route of a
//! real `swarmstep serve` with all of its checks, and this test fails on any disagreement: a
//! 5xx, an answer whose status, content type, headers or body the document does not give, a
//! request the document allows that is refused, one it forbids that is accepted.
//!
//! Schemathesis generates requests from `/openapi.json` (valid and invalid ones), follows the
//! `Location` of created sessions, and checks every answer. So that most requests reach real
//! sessions rather than 404s, the test prepares a few (one stepped, one running, two to delete)
//! and hands their ids, robots, neurons, colours and file names to schemathesis as dictionaries.
//! The server's step limit is lowered so that no generated `ticks` makes a request run for long.

use serde_json::{Value, json};
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;
use swarmstep_tests::Serve;

/// The schemathesis release `tests/run` installs (pinned in tests/requirements.txt, read from
/// there); a run is reproducible for one release and seed.
fn pinned() -> &'static str {
    include_str!("../requirements.txt")
        .lines()
        .find_map(|l| l.trim().strip_prefix("schemathesis=="))
        .expect("tests/requirements.txt pins schemathesis")
}
/// Test cases per operation and phase: the whole run takes under a minute on two shared cores.
const EXAMPLES: u32 = 100;
/// Seed of the generated requests.
const SEED: u64 = 1;
/// Every check schemathesis has.
const CHECKS: &str = "all";
/// Most ticks one step may ask for on the fuzzed server (a step of that many takes about a second).
const MAX_STEP_TICKS: u64 = 1000;

/// `swarmstep serve` on 127.0.0.1:0 with room for the fuzzed sessions and short steps, its log
/// quiet; killed when dropped.
fn serve() -> Serve {
    Serve::builder()
        .args(["--max-sessions", "40", "--max-step-ticks"])
        .arg(MAX_STEP_TICKS.to_string())
        .log("error")
        .start()
        .expect("start swarmstep serve")
}

/// Fail, saying how to install it, unless the pinned schemathesis is installed.
fn require_schemathesis() {
    let probe = Command::new("python3")
        .args(["-m", "schemathesis.cli", "--version"])
        .output();
    let version = match &probe {
        Ok(out) if out.status.success() => String::from_utf8_lossy(&out.stdout).into_owned(),
        _ => panic!(
            "schemathesis is not installed: run tests/run, which installs it \
             (python3 -m pip install -r tests/requirements.txt); probe: {probe:?}"
        ),
    };
    let want = pinned();
    assert!(
        version.trim_end().ends_with(want),
        "this test is pinned to schemathesis {want}, found {version:?}: run tests/run \
         (python3 -m pip install -r tests/requirements.txt)"
    );
}

/// `python3 -m schemathesis.cli`: the module of the interpreter `tests/run` installs it into.
fn schemathesis() -> Command {
    let mut cmd = Command::new("python3");
    cmd.args(["-m", "schemathesis.cli"]);
    cmd
}

async fn get(http: &reqwest::Client, url: String) -> Value {
    let r = http.get(&url).send().await.expect("GET");
    assert!(r.status().is_success(), "GET {url}: {}", r.status());
    r.json().await.expect("JSON")
}

async fn post(http: &reqwest::Client, url: String, body: Value) -> Value {
    let r = http.post(&url).json(&body).send().await.expect("POST");
    assert!(r.status().is_success(), "POST {url}: {}", r.status());
    r.json().await.expect("JSON")
}

/// A TOML array of strings (JSON string escapes are TOML's).
fn toml_list(items: &BTreeSet<String>) -> String {
    let quoted: Vec<String> = items.iter().map(|s| json!(s).to_string()).collect();
    format!("[{}]", quoted.join(", "))
}

/// What the prepared sessions hold, as schemathesis dictionaries.
#[derive(Default)]
struct Known {
    sessions: BTreeSet<String>,
    doomed: BTreeSet<String>,
    robots: BTreeSet<String>,
    colours: BTreeSet<String>,
    neurons: BTreeSet<String>,
    roles: BTreeSet<String>,
    files: BTreeSet<String>,
    presets: BTreeSet<String>,
}

/// Sessions for schemathesis to work on: s1 stepped (events, a signal), s2 and s3 fresh, s4
/// running in the background, s5 and s6 for `DELETE` only.
async fn prepare(url: &str) -> Known {
    let http = reqwest::Client::builder()
        .no_proxy()
        .build()
        .expect("client");
    let mut k = Known::default();
    for p in get(&http, format!("{url}/v1/presets"))
        .await
        .as_array()
        .expect("presets")
    {
        k.presets
            .insert(p["name"].as_str().expect("name").to_string());
    }
    assert!(k.presets.contains("paper-sim1"), "{:?}", k.presets);
    let mut ids = Vec::new();
    for seed in 1..=6 {
        let s = post(
            &http,
            format!("{url}/v1/sessions"),
            json!({"preset": "paper-sim1", "seed": seed}),
        )
        .await;
        ids.push(s["id"].as_str().expect("id").to_string());
        for r in s["robots"].as_array().expect("robots") {
            k.robots.insert(r.as_str().expect("robot").to_string());
        }
        for c in s["colours"].as_array().expect("colours") {
            k.colours.insert(c.as_str().expect("colour").to_string());
        }
    }
    let s1 = &ids[0];
    post(
        &http,
        format!("{url}/v1/sessions/{s1}/step"),
        json!({"ticks": 60}),
    )
    .await;
    post(
        &http,
        format!("{url}/v1/sessions/{s1}/signals"),
        json!({"value": -1.0, "robots": ["r1"], "at_tick": 100}),
    )
    .await;
    let s4 = &ids[3];
    post(
        &http,
        format!("{url}/v1/sessions/{s4}/run"),
        json!({"until": {"rewards": 1_000_000}}),
    )
    .await;
    let neurons = get(&http, format!("{url}/v1/sessions/{s1}/robots/r1/neurons")).await;
    for n in neurons["neurons"].as_array().expect("neurons") {
        k.neurons
            .insert(n["name"].as_str().expect("name").to_string());
        k.roles
            .insert(n["role"].as_str().expect("role").to_string());
    }
    for f in get(&http, format!("{url}/v1/sessions/{s1}/export"))
        .await
        .as_array()
        .expect("files")
    {
        k.files
            .insert(f["file"].as_str().expect("file").to_string());
    }
    k.sessions.extend(ids[..4].iter().cloned());
    k.doomed.extend(ids[4..].iter().cloned());
    k
}

/// The schemathesis config: dictionaries of real values for the path, query and body
/// parameters (used with a probability, so random values are tried too).
fn config(k: &Known) -> String {
    let mut t = String::from("[dictionaries]\n");
    let dicts = [
        ("sessions", &k.sessions),
        ("doomed", &k.doomed),
        ("robots", &k.robots),
        ("colours", &k.colours),
        ("neurons", &k.neurons),
        ("roles", &k.roles),
        ("files", &k.files),
        ("presets", &k.presets),
    ];
    for (name, items) in dicts {
        writeln!(t, "{name} = {{ values = {} }}", toml_list(items)).expect("write");
    }
    let web: BTreeSet<String> = ["app.js", "plots.js", "style.css"].map(String::from).into();
    writeln!(t, "web = {{ values = {} }}", toml_list(&web)).expect("write");
    t.push_str(
        r#"
[parameters]
"path.id" = { dictionary = "sessions", probability = 0.8 }
"path.robot" = { dictionary = "robots", probability = 0.8 }
"path.name" = { dictionary = "neurons", probability = 0.7 }
"path.file" = { dictionary = "files", probability = 0.7 }
"query.module" = { dictionary = "colours", probability = 0.7 }
"query.role" = { dictionary = "roles", probability = 0.7 }
"body.preset" = { dictionary = "presets", probability = 0.7 }

[[operations]]
include-name = "DELETE /v1/sessions/{id}"
parameters = { "path.id" = { dictionary = "doomed", probability = 0.5 } }

[[operations]]
include-name = "GET /web/{file}"
parameters = { "path.file" = { dictionary = "web", probability = 0.7 } }

# What JSON Schema cannot say, a request the document allows may still be refused with 422
# for: a scenario config's rules across fields (a target inside the arena, a chain of colours
# that have targets), the robots and the tick of a signal (names of this session's robots, a
# tick not in its past), the modules and roles of this robot's brain. Every other refusal of
# an allowed request is a disagreement.
[[operations]]
include-name = "POST /v1/sessions"
checks = { positive_data_acceptance = { expected-statuses = [201, 401, 404, 409, 413, 422, 429] } }

[[operations]]
include-name = "POST /v1/sessions/{id}/signals"
checks = { positive_data_acceptance = { expected-statuses = [201, 401, 404, 409, 422, 429, 503] } }

[[operations]]
include-name = "GET /v1/sessions/{id}/robots/{robot}/neurons"
checks = { positive_data_acceptance = { expected-statuses = [200, 401, 404, 409, 422, 429, 502, 503] } }

# A stream never ends by itself: read its first two events (the session and a tick frame).
[[operations]]
include-name = "GET /v1/sessions/{id}/stream"
max-stream-events = 2
request-timeout = 5
"#,
    );
    t
}

/// Operations of the OpenAPI document, as schemathesis names them (`GET /v1/presets`), less
/// `GET /openapi.json`: schemathesis does not test the document it reads.
fn operations(doc: &Value) -> BTreeSet<String> {
    let mut ops = BTreeSet::new();
    for (path, item) in doc["paths"].as_object().expect("paths") {
        for method in item.as_object().expect("path item").keys() {
            ops.insert(format!("{} {path}", method.to_uppercase()));
        }
    }
    assert!(ops.remove("GET /openapi.json"), "{ops:?}");
    ops
}

fn run_schemathesis(url: &str, dir: &Path) -> (std::process::Output, Value) {
    let report = dir.join("report.json");
    let out = schemathesis()
        .arg("--config-file")
        .arg(dir.join("schemathesis.toml"))
        .args(["run", &format!("{url}/openapi.json"), "--checks", CHECKS])
        .args(["--max-examples", &EXAMPLES.to_string()])
        .args(["--seed", &SEED.to_string()])
        .args(["--workers", "1", "--request-timeout", "30", "--no-color"])
        .args(["--generation-database", "none", "--continue-on-failure"])
        .args(["--report", "json", "--report-json-path"])
        .arg(&report)
        // Schemathesis keeps a cache and reports in its working directory: not in the repository.
        .current_dir(dir)
        .output()
        .expect("run schemathesis");
    let text = std::fs::read_to_string(&report).unwrap_or_else(|e| {
        panic!(
            "schemathesis wrote no report ({e}); it exited with {}:\n{}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out, serde_json::from_str(&text).expect("report JSON"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn schemathesis_finds_no_server_error_and_no_answer_the_document_does_not_give() {
    require_schemathesis();
    let server = serve();
    let known = prepare(&server.url).await;
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(dir.path().join("schemathesis.toml"), config(&known)).expect("config");
    let http = reqwest::Client::builder()
        .no_proxy()
        .build()
        .expect("client");
    let doc = get(&http, format!("{}/openapi.json", server.url)).await;
    let ops = operations(&doc);

    let url = server.url.clone();
    let path = dir.path().to_path_buf();
    let (out, report) = tokio::task::spawn_blocking(move || run_schemathesis(&url, &path))
        .await
        .expect("schemathesis thread");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // The server must still be up and answering: a crash would also end the fuzzing early.
    let health = get(&http, format!("{}/healthz", server.url)).await;
    assert_eq!(health["status"], "ok", "{health}");

    let failed = !out.status.success()
        || report["exit_code"] != 0
        || report["failures"].as_array().is_none_or(|f| !f.is_empty())
        || report["errors"].as_array().is_none_or(|e| !e.is_empty());
    assert!(
        !failed,
        "schemathesis found problems (exit {}):\n{stdout}\n{stderr}\nfailures: {}\nerrors: {}",
        out.status, report["failures"], report["errors"]
    );
    assert_eq!(report["stop_reason"], "completed", "{stdout}");

    // Every operation of the document was tested, and each answered 2xx at least once: the
    // requests reached real sessions, robots and files, not only 404s and 422s.
    let o = &report["operations"];
    assert_eq!(o["total"], ops.len(), "{o}");
    assert_eq!(o["tested"], ops.len(), "{o}");
    assert_eq!(o["errored"], 0, "{o}");
    let rates = report["valid_rates"].as_object().expect("valid_rates");
    for op in &ops {
        let accepted: u64 = rates
            .get(op)
            .and_then(Value::as_object)
            .map(|phases| phases.values().filter_map(|p| p["accepted"].as_u64()).sum())
            .unwrap_or(0);
        assert!(
            accepted > 0,
            "{op} never answered 2xx: {}\n{stdout}",
            rates.get(op).unwrap_or(&Value::Null)
        );
    }
    let generated = report["test_cases"]["generated"].as_u64().unwrap_or(0);
    assert!(
        generated >= 20 * ops.len() as u64,
        "only {generated} test cases for {} operations",
        ops.len()
    );
    println!(
        "schemathesis {}, seed {SEED}: {generated} test cases over {} operations, no failures",
        pinned(),
        ops.len()
    );
}
