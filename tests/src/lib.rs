//! Shared helpers of the end-to-end tests: locating and running the real `swarmstep` binary.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};

pub mod serve;
pub use serve::{Serve, ServeBuilder};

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

/// Say on the test's stderr — past the test harness's capture, so it shows in every run — that
/// `test` did not run and why.
pub fn skipped(test: &str, why: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "SKIPPED: {test}: {why}");
}

/// A tmpfs of a given size mounted on a fresh temporary directory (a real disk that fills up, or
/// is made read-only), unmounted when dropped. Mounting needs root (CI runs as root).
pub struct Tmpfs {
    dir: tempfile::TempDir,
}

impl Tmpfs {
    /// Mount a tmpfs of `size` (`mount -o size=…`, e.g. `256k`); `None`, having said so with
    /// [`skipped`] for `test`, where this process cannot mount one.
    pub fn mount(size: &str, test: &str) -> Option<Tmpfs> {
        let dir = tempfile::tempdir().expect("tempdir");
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .output();
        match out {
            Ok(o) if o.status.success() => Some(Tmpfs { dir }),
            Ok(o) => {
                skipped(
                    test,
                    &format!(
                        "cannot mount a tmpfs (needs root): {}",
                        String::from_utf8_lossy(&o.stderr).trim()
                    ),
                );
                None
            }
            Err(e) => {
                skipped(test, &format!("cannot run mount: {e}"));
                None
            }
        }
    }

    pub fn path(&self) -> &std::path::Path {
        self.dir.path()
    }

    /// Make the mounted file system read-only (or writable again).
    pub fn remount(&self, read_only: bool) {
        let opt = if read_only {
            "remount,ro"
        } else {
            "remount,rw"
        };
        let out = Command::new("mount")
            .args(["-o", opt])
            .arg(self.dir.path())
            .output()
            .expect("run mount");
        assert!(
            out.status.success(),
            "mount -o {opt}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }

    /// Fill the file system to the last byte with a file of its own; returns the file.
    pub fn fill(&self) -> PathBuf {
        use std::io::Write;
        let path = self.dir.path().join("filler");
        let mut f = std::fs::File::create(&path).expect("create filler");
        let block = vec![0u8; 4096];
        loop {
            match f.write(&block) {
                Ok(0) => break,
                Ok(_) => {}
                Err(e) if e.raw_os_error() == Some(28) => break,
                Err(e) => panic!("filling the tmpfs: {e}"),
            }
        }
        // The last bytes, one at a time, so that not even a small write fits.
        while let Ok(1) = f.write(&[0u8]) {}
        path
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount")
            .arg("-l")
            .arg(self.dir.path())
            .output();
    }
}
