//! The `swarmstep` binary starts and describes itself. (Also makes `cargo test` build the binary
//! that the end-to-end tests in `tests/` drive.)

use std::process::Command;

#[test]
fn help_lists_the_commands() {
    let out = Command::new(env!("CARGO_BIN_EXE_swarmstep"))
        .arg("--help")
        .output()
        .expect("run swarmstep");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for cmd in ["presets", "run", "sweep"] {
        assert!(text.contains(cmd), "--help does not mention {cmd}: {text}");
    }
}

#[test]
fn version_matches_the_crate() {
    let out = Command::new(env!("CARGO_BIN_EXE_swarmstep"))
        .arg("--version")
        .output()
        .expect("run swarmstep");
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains(env!("CARGO_PKG_VERSION")));
}
