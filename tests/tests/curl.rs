//! The curl scripts of `tests/curl/` as a user runs them: against the real `swarmstep serve`
//! binary on a free port, checking what they print against the API itself.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use swarmstep_tests::Serve;

/// `swarmstep serve` on `data_dir` with its default Zenoh peer, as a user starts it; stopped by
/// SIGTERM (or killed if a test panics first).
fn serve(data_dir: &Path) -> Serve {
    let server = Serve::builder()
        .zenoh_default()
        .data_dir(data_dir)
        .start()
        .expect("start swarmstep serve");
    assert!(
        server.url.starts_with("http://127.0.0.1:"),
        "{}",
        server.url
    );
    server
}

/// SIGTERM, as a service manager stops it; returns whether it exited cleanly.
fn terminate(mut server: Serve) -> bool {
    server.signal("TERM").expect("kill -TERM");
    server.child().wait().expect("wait for serve").success()
}

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("curl")
        .join(name)
}

/// Run a script with `args` against `url`; its stdout, panicking with its stderr if it failed.
fn run(url: &str, name: &str, args: &[&str]) -> String {
    let out: Output = Command::new("bash")
        .arg(script(name))
        .args(args)
        .env("SWARMSTEP_URL", url)
        .output()
        .unwrap_or_else(|e| panic!("running {name}: {e}"));
    assert!(
        out.status.success(),
        "{name} {args:?} failed with {}:\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// GET a JSON document with curl (the scripts need it anyway).
fn get(url: &str, path: &str) -> Value {
    let out = Command::new("curl")
        .args(["-sS", "--fail-with-body", &format!("{url}{path}")])
        .output()
        .expect("curl");
    assert!(
        out.status.success(),
        "GET {path}: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("GET {path}: {e}"))
}

fn tools_present() {
    for tool in ["curl", "jq", "bash"] {
        let found = Command::new(tool)
            .arg("--version")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        assert!(
            found.is_ok_and(|s| s.success()),
            "{tool} is needed by tests/curl (apt-get install -y {tool})"
        );
    }
}

#[test]
fn the_curl_scripts_run_the_paper_experiment_end_to_end() {
    tools_present();
    let data = tempfile::tempdir().expect("tempdir");
    let server = serve(data.path());
    let url = server.url.clone();

    let id = run(&url, "01-create-session.sh", &["paper-sim1", "4"])
        .trim()
        .to_string();
    assert!(
        id.starts_with('s') && id[1..].parse::<u64>().is_ok(),
        "not a session id: {id:?}"
    );

    let ran = run(&url, "02-run-to-rewards.sh", &[&id, "40"]);
    let session = get(&url, &format!("/v1/sessions/{id}"));
    assert_eq!(session["status"], "finished");
    assert_eq!(session["rewards"], 40);
    let tick = session["tick"].as_u64().expect("tick");
    assert!(
        ran.starts_with(&format!("finished: 40 rewards at tick {tick} ")),
        "{ran}"
    );

    let colours = run(&url, "03-active-colours.sh", &[&id]);
    let summary = get(&url, &format!("/v1/sessions/{id}/summary"));
    let expected: Vec<String> = summary["robots"]
        .as_array()
        .expect("robots")
        .iter()
        .map(|r| {
            let active: Vec<&str> = r["active_colours"]
                .as_array()
                .expect("colours")
                .iter()
                .filter_map(Value::as_str)
                .collect();
            format!("{}: {}", r["id"].as_str().unwrap_or("?"), active.join(" "))
        })
        .collect();
    assert_eq!(colours.lines().collect::<Vec<_>>(), expected, "{colours}");

    let punished = run(&url, "04-punish.sh", &[&id, "r1"]);
    assert!(
        punished.contains(&format!("punished r1 at tick {tick} (value -1)")),
        "{punished}"
    );
    assert!(
        punished.contains(&format!("delivered at tick {tick}")),
        "{punished}"
    );
    assert!(
        punished.lines().any(|l| l.starts_with("after: blue=")),
        "{punished}"
    );
    let log = get(&url, &format!("/v1/sessions/{id}/signals"));
    assert_eq!(
        log,
        serde_json::json!([{"tick": tick, "value": -1.0, "robots": ["r1"]}])
    );

    let neuron = run(&url, "05-read-neuron.sh", &[&id, "r1", "V1_blue", "blue"]);
    let first = neuron.lines().next().unwrap_or_default();
    assert!(
        first.starts_with("V1_blue (vision, module blue): v="),
        "{neuron}"
    );
    let samples: usize = first
        .rsplit_once("trace of ")
        .and_then(|(_, rest)| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(samples > 0, "no trace: {neuron}");
    assert!(
        neuron
            .lines()
            .any(|l| l.starts_with("module blue: ") && l.contains("V1_blue")),
        "{neuron}"
    );

    let out = tempfile::tempdir().expect("tempdir");
    let export = run(
        &url,
        "06-export.sh",
        &[&id, out.path().to_str().expect("utf-8")],
    );
    assert!(export.lines().count() >= 8, "{export}");
    let bias = std::fs::read_to_string(out.path().join("bias.csv")).expect("bias.csv");
    assert_eq!(
        bias.lines().count(),
        1 + 40 * 2 * 4,
        "header + rewards x robots x colours"
    );
    let exported: Value = serde_json::from_str(
        &std::fs::read_to_string(out.path().join("summary.json")).expect("summary.json"),
    )
    .expect("summary json");
    assert_eq!(exported["state_hash"].as_str().map(str::len), Some(64));

    // SIGTERM: a clean exit that leaves the session's ground state behind.
    let hash_now = get(&url, &format!("/v1/sessions/{id}/summary"))["state_hash"].clone();
    assert!(terminate(server), "serve did not exit cleanly on SIGTERM");
    let written = data.path().join("sessions").join(&id);
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(written.join("summary.json")).expect("summary.json"),
    )
    .expect("json");
    assert_eq!(summary["state_hash"], hash_now);
}

#[test]
fn the_scripts_report_errors_from_the_server() {
    tools_present();
    for entry in std::fs::read_dir(script("")).expect("tests/curl") {
        let path = entry.expect("entry").path();
        let checked = Command::new("bash")
            .arg("-n")
            .arg(&path)
            .status()
            .expect("bash -n");
        assert!(checked.success(), "{} does not parse", path.display());
    }
    let data = tempfile::tempdir().expect("tempdir");
    let server = serve(data.path());
    let out = Command::new("bash")
        .arg(script("01-create-session.sh"))
        .arg("no-such-preset")
        .env("SWARMSTEP_URL", &server.url)
        .output()
        .expect("run");
    assert!(
        !out.status.success(),
        "an unknown preset must fail the script"
    );
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        said.contains("unknown preset") && said.contains("paper-sim1"),
        "{said}"
    );
}
