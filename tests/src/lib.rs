//! Shared helpers of the end-to-end tests: locating and running the real `swarmstep` binary.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};

/// Path of the `swarmstep` binary built by this `cargo test` run (`SWARMSTEP_BIN` overrides).
///
/// `cargo test --workspace` builds it because the server crate has integration tests of its own;
/// it sits next to the `deps/` folder holding this test binary.
pub fn swarmstep_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("SWARMSTEP_BIN") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().expect("current test executable");
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("target/<profile>/deps");
    let bin = profile_dir.join(format!("swarmstep{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.exists(),
        "{} not found: run the tests with `cargo test --workspace` (it builds the binary) or set SWARMSTEP_BIN",
        bin.display()
    );
    bin
}

/// A `Command` for the real binary.
pub fn swarmstep() -> Command {
    Command::new(swarmstep_bin())
}

/// Spawn `cmd` — a `swarmstep serve …` — with its stdout piped, and read the address it
/// announces on its first line (`listening on http://…`). Scripts and tests started on port 0
/// learn the port this way.
pub fn spawn_announced(mut cmd: Command) -> (Child, String) {
    let mut child = cmd
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn swarmstep serve");
    let stdout = child.stdout.take().expect("stdout");
    let mut line = String::new();
    BufReader::new(stdout)
        .read_line(&mut line)
        .expect("read the first line");
    let url = match line.trim().strip_prefix("listening on ") {
        Some(url) => url.to_string(),
        None => {
            let _ = child.kill();
            let _ = child.wait();
            panic!("serve did not announce its address: {line:?}")
        }
    };
    (child, url)
}

/// A child process killed (and reaped) when dropped, so a failing test leaves nothing behind.
pub struct Kill(pub Child);

impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Run the binary with `args`; returns its output, panicking with its stderr if it failed.
pub fn run_ok(args: &[&str]) -> Output {
    let out = swarmstep().args(args).output().expect("spawn swarmstep");
    assert!(
        out.status.success(),
        "swarmstep {args:?} failed with {}:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The last line of stdout parsed as JSON (the `--json` contract).
pub fn last_json_line(out: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .expect("some stdout");
    serde_json::from_str(line).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {line}"))
}

/// `swarmstep run` of `paper-sim1` with `seed` to tick `ticks` (no reward count stops it first),
/// with `signals` (a signal log, as `GET …/signals` returns it) given as a file: the `--json`
/// summary.
pub fn run_paper_sim1_with_signals(
    seed: u64,
    ticks: u64,
    signals: &serde_json::Value,
) -> serde_json::Value {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("signals.json");
    std::fs::write(&file, signals.to_string()).expect("write signal log");
    let (seed, ticks) = (seed.to_string(), ticks.to_string());
    let out = run_ok(&[
        "run",
        "--preset",
        "paper-sim1",
        "--seed",
        &seed,
        "--max-ticks",
        &ticks,
        "--rewards",
        "100000",
        "--signals",
        file.to_str().expect("utf-8 path"),
        "--json",
    ]);
    last_json_line(&out)
}
