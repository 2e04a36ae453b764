//! `zenoh-router`, for the tests only: zenoh's own router (the routing `zenohd` runs, without its
//! plugins, REST or storage) in a Zenoh session of mode `router`, listening on one endpoint with
//! multicast scouting off, until it is killed. The remote-brain tests put it between the server
//! and the brains, and kill and restart it (tests/tests/remote_router.rs).
//!
//! Usage: `zenoh-router ENDPOINT` (e.g. `tcp/127.0.0.1:7448`). Prints `routing on ENDPOINT` once
//! it listens.

use std::io::Write;
use std::process::ExitCode;

fn config(endpoint: &str) -> Result<zenoh::Config, String> {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"router\"".to_string()),
        (
            "listen/endpoints",
            serde_json::json!([endpoint]).to_string(),
        ),
        ("scouting/multicast/enabled", "false".to_string()),
    ] {
        c.insert_json5(k, &v).map_err(|e| format!("{k}: {e}"))?;
    }
    Ok(c)
}

fn main() -> ExitCode {
    const USAGE: &str = "usage: zenoh-router ENDPOINT (e.g. tcp/127.0.0.1:7448)\n\nRuns zenoh's router on ENDPOINT, multicast scouting off, until killed; prints `routing on ENDPOINT` once it listens.";
    let Some(endpoint) = std::env::args().nth(1) else {
        eprintln!("{USAGE}");
        return ExitCode::FAILURE;
    };
    if matches!(endpoint.as_str(), "-h" | "--help") {
        println!("{USAGE}");
        return ExitCode::SUCCESS;
    }
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    runtime.block_on(async {
        let session = match config(&endpoint) {
            Ok(c) => zenoh::open(c).await.map_err(|e| e.to_string()),
            Err(e) => Err(e),
        };
        let session = match session {
            Ok(s) => s,
            Err(e) => {
                eprintln!("error: cannot route on {endpoint}: {e}");
                return ExitCode::FAILURE;
            }
        };
        println!("routing on {endpoint}");
        let _ = std::io::stdout().flush();
        let _ = tokio::signal::ctrl_c().await;
        let _ = session.close().await;
        ExitCode::SUCCESS
    })
}
