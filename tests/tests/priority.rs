//! `swarmstep serve --session-nice N` on Linux: the threads that step sessions — each session's
//! own thread and rayon's pool that steps the brains — run N nice levels below the server's
//! other threads (the HTTP workers keep the server's priority), read from `/proc`.

use serde_json::json;
use std::time::{Duration, Instant};
use swarmstep_tests::Serve;

/// Each thread of process `pid`: its id, name and nice value (`/proc/PID/task/TID/stat`).
fn threads(pid: u32) -> Vec<(u32, String, i64)> {
    let mut out = Vec::new();
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).expect("/proc/PID/task");
    for task in tasks.flatten() {
        let Ok(stat) = std::fs::read_to_string(task.path().join("stat")) else {
            continue; // a thread that ended meanwhile
        };
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let tid = stat[..open].trim().parse().expect("tid");
        let name = stat[open + 1..close].to_string();
        // After the name: state is field 3 of stat(5), nice field 19.
        let fields: Vec<&str> = stat[close + 1..].split_whitespace().collect();
        let nice = fields[19 - 3].parse().expect("nice");
        out.push((tid, name, nice));
    }
    out
}

#[tokio::test]
async fn session_threads_and_the_brains_pool_run_below_the_http_workers() {
    const NICE: i64 = 7;
    let server = Serve::builder()
        .args(["--session-nice", &NICE.to_string()])
        .start()
        .expect("swarmstep serve");
    let pid = server.pid();
    // A free-running session: its thread and the pool are busy stepping.
    let s = server
        .post("/v1/sessions", json!({"preset": "paper-sim1"}))
        .await
        .expect("a session");
    let id = s["id"].as_str().expect("id").to_string();
    server
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": 1_000_000_000u64}}),
        )
        .await
        .expect("a run");
    let session_thread = format!("session-{id}");
    let deadline = Instant::now() + Duration::from_secs(30);
    let all = loop {
        let all = threads(pid);
        // The kernel keeps the first 15 bytes of a thread's name.
        if all
            .iter()
            .any(|(_, n, _)| session_thread.starts_with(n.as_str()) && n.len() >= 8)
        {
            break all;
        }
        assert!(Instant::now() < deadline, "no session thread: {all:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let main = all
        .iter()
        .find(|(tid, _, _)| *tid == pid)
        .map(|t| t.2)
        .expect("the main thread");
    let below = (main + NICE).min(19);
    let of = |pred: &dyn Fn(&str) -> bool| -> Vec<i64> {
        all.iter()
            .filter(|(_, n, _)| pred(n))
            .map(|t| t.2)
            .collect()
    };
    let sessions = of(&|n| n.starts_with("session-"));
    let workers = of(&|n| n.starts_with("tokio-"));
    assert!(!sessions.is_empty() && !workers.is_empty(), "{all:?}");
    assert!(
        sessions.iter().all(|&n| n == below),
        "session threads at {sessions:?}, not {below}: {all:?}"
    );
    assert!(
        workers.iter().all(|&n| n == main),
        "HTTP workers at {workers:?}, not the server's {main}: {all:?}"
    );
    // rayon's pool: the other threads that sit as low as the session's.
    let pool = all
        .iter()
        .filter(|(_, n, nice)| !n.starts_with("session-") && *nice == below)
        .count();
    assert!(pool >= 1, "no pool thread below the HTTP workers: {all:?}");
}
