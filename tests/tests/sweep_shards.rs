//! `swarmstep sweep --shard K/N` and `swarmstep sweep merge`: parts run in separate processes
//! merge into exactly the unsharded sweep (table, CSV and JSON bytes, timing aside); parts of
//! different sweeps, a missing, repeated or unfinished part, and a bad `--shard` are refused.

use std::path::{Path, PathBuf};
use std::process::Output;
use swarmstep_tests::{run_ok, swarmstep};

/// A sweep of 2 cells x 3 seeds = 6 runs, short enough for a debug build.
const SWEEP: [&str; 9] = [
    "sweep",
    "--preset",
    "paper-sim1",
    "--seeds",
    "1..3",
    "--rewards",
    "3",
    "--set",
    "brain.delta_vd=1.2,1.8",
];

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// The `--json` line up to its `timing` (the last field): the bytes that must not differ.
fn without_timing(out: &Output) -> String {
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().expect("a JSON line").to_string();
    let at = line.rfind(",\"timing\":").expect("a timing field");
    line[..at].to_string()
}

/// `sweep.json` without its `timing`, as JSON text.
fn sweep_json_without_timing(dir: &Path) -> String {
    let text = std::fs::read_to_string(dir.join("sweep.json")).expect("sweep.json");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    v.as_object_mut().expect("object").remove("timing");
    v.to_string()
}

/// Run parts `ks` of `n` of `sweep` (each its own process, all at once, one thread each) into
/// `dir`; returns their files.
fn run_parts(sweep: &[&str], n: usize, ks: &[usize], dir: &Path) -> Vec<PathBuf> {
    let children: Vec<(PathBuf, std::process::Child)> = ks
        .iter()
        .map(|k| {
            let file = dir.join(format!("part-{k}-of-{n}.jsonl"));
            let child = swarmstep()
                .args(sweep)
                .args(["--shard", &format!("{k}/{n}"), "--out", path(&file)])
                .env("RAYON_NUM_THREADS", "1")
                .spawn()
                .expect("spawn a part");
            (file, child)
        })
        .collect();
    children
        .into_iter()
        .map(|(file, mut child)| {
            let status = child.wait().expect("wait for a part");
            assert!(status.success(), "{} failed: {status}", file.display());
            file
        })
        .collect()
}

fn merge(files: &[&Path], extra: &[&str]) -> Output {
    swarmstep()
        .args(["sweep", "merge"])
        .args(files.iter().map(|f| path(f)))
        .args(extra)
        .output()
        .expect("spawn merge")
}

fn refused(out: &Output) -> String {
    assert!(
        !out.status.success(),
        "accepted: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stderr).to_string()
}

#[test]
fn three_parts_in_separate_processes_merge_into_the_unsharded_sweep() {
    let dir = tempfile::tempdir().expect("tempdir");
    let parts = run_parts(&SWEEP, 3, &[1, 2, 3], dir.path());
    // Part k holds runs k-1, k-1+3, … of the sweep (2 each of 6), with its header first and
    // its `done` line last.
    for (k, file) in parts.iter().enumerate() {
        let text = std::fs::read_to_string(file).expect("part");
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).expect("JSON line"))
            .collect();
        assert_eq!(lines.len(), 4, "{text}");
        assert_eq!(lines[0]["part"]["shard"], serde_json::json!([k + 1, 3]));
        assert_eq!(lines[0]["part"]["of"], 6);
        assert_eq!(lines[0]["sweep"]["grid"][0]["path"], "brain.delta_vd");
        assert_eq!(lines[1]["run"], k);
        assert_eq!(lines[2]["run"], k + 3);
        assert_eq!(lines[3]["done"]["runs"], 2);
    }

    let whole_dir = dir.path().join("whole");
    let merged_dir = dir.path().join("merged");
    let mut whole_args = SWEEP.to_vec();
    whole_args.extend(["--json", "--out", path(&whole_dir)]);
    let whole = run_ok(&whole_args);
    // In any order.
    let files = [&*parts[2], &*parts[0], &*parts[1]];
    let merged = merge(&files, &["--json", "--out", path(&merged_dir)]);
    assert!(
        merged.status.success(),
        "{}",
        String::from_utf8_lossy(&merged.stderr)
    );
    assert_eq!(without_timing(&merged), without_timing(&whole));
    assert_eq!(
        sweep_json_without_timing(&merged_dir),
        sweep_json_without_timing(&whole_dir)
    );
    for f in [
        "cells.csv",
        "division.svg",
        "held_from.svg",
        "early.svg",
        "late.svg",
        "steps_to_rewards.svg",
    ] {
        let a = std::fs::read(whole_dir.join(f)).expect("unsharded file");
        let b = std::fs::read(merged_dir.join(f)).expect("merged file");
        assert!(
            a == b,
            "{f} differs between the unsharded and the merged sweep"
        );
    }
    // The table too, byte for byte.
    let table = run_ok(&SWEEP);
    let merged_table = merge(&files, &[]);
    assert!(merged_table.status.success());
    assert_eq!(
        String::from_utf8_lossy(&merged_table.stdout),
        String::from_utf8_lossy(&table.stdout)
    );
    // The timing keeps every run and every part.
    let t: serde_json::Value = serde_json::from_slice(
        merged
            .stdout
            .split(|&b| b == b'\n')
            .rfind(|l| !l.is_empty())
            .expect("line"),
    )
    .expect("JSON");
    assert_eq!(t["timing"]["runs"].as_array().map(Vec::len), Some(6));
    assert_eq!(t["timing"]["parts"][1]["shard"], "2/3");
    assert_eq!(t["timing"]["threads"], 3);
}

#[test]
fn parts_of_different_sweeps_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let a_dir = dir.path().join("a");
    let b_dir = dir.path().join("b");
    std::fs::create_dir_all(&a_dir).expect("mkdir");
    std::fs::create_dir_all(&b_dir).expect("mkdir");
    let a = ["sweep", "--seeds", "1..2", "--rewards", "1"];
    let b = ["sweep", "--seeds", "1..2", "--rewards", "2"];
    let pa = run_parts(&a, 2, &[1], &a_dir);
    let pb = run_parts(&b, 2, &[2], &b_dir);
    let err = refused(&merge(&[&pa[0], &pb[0]], &["--json"]));
    assert!(err.contains("different sweep"), "{err}");
    assert!(
        err.contains("rewards"),
        "names the field that differs: {err}"
    );
    assert!(err.contains(path(&pb[0])), "names the part: {err}");

    // Another grid is another sweep too.
    let c = [
        "sweep",
        "--seeds",
        "1..2",
        "--rewards",
        "1",
        "--set",
        "brain.delta_vd=1.2,1.8",
    ];
    let c_dir = dir.path().join("c");
    std::fs::create_dir_all(&c_dir).expect("mkdir");
    let pc = run_parts(&c, 2, &[2], &c_dir);
    let err = refused(&merge(&[&pa[0], &pc[0]], &[]));
    assert!(
        err.contains("different sweep") && err.contains("grid"),
        "{err}"
    );
}

#[test]
fn a_missing_repeated_or_unfinished_part_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sweep = ["sweep", "--seeds", "1..3", "--rewards", "1"];
    let parts = run_parts(&sweep, 3, &[1, 2, 3], dir.path());
    let err = refused(&merge(&[&parts[0], &parts[2]], &["--json"]));
    assert!(err.contains("part 2/3 of the sweep is missing"), "{err}");
    let err = refused(&merge(&[&parts[0], &parts[1], &parts[1], &parts[2]], &[]));
    assert!(err.contains("part 2/3 is given twice"), "{err}");
    // A part cut short (its process killed before its `done` line) is named.
    let text = std::fs::read_to_string(&parts[1]).expect("part");
    let cut: Vec<&str> = text.lines().collect();
    let short = dir.path().join("short.jsonl");
    std::fs::write(&short, cut[..cut.len() - 1].join("\n")).expect("write");
    let err = refused(&merge(&[&parts[0], &short, &parts[2]], &[]));
    assert!(
        err.contains("short.jsonl") && err.contains("unfinished"),
        "{err}"
    );
    // A file that is no part at all.
    let junk = dir.path().join("junk.txt");
    std::fs::write(&junk, "hello\n").expect("write");
    let err = refused(&merge(&[&junk], &[]));
    assert!(err.contains("junk.txt is not a sweep part"), "{err}");
    // All three merge.
    let files: Vec<&Path> = parts.iter().map(PathBuf::as_path).collect();
    assert!(merge(&files, &["--json"]).status.success());
}

#[test]
fn a_bad_shard_is_refused_naming_it() {
    for (shard, want) in [
        ("0/3", "K counts from 1"),
        ("4/3", "K is larger than N"),
        ("1/0", "N must be at least 1"),
        ("two/3", "is not K/N"),
    ] {
        let out = swarmstep()
            .args(["sweep", "--seeds", "1", "--rewards", "1", "--shard", shard])
            .output()
            .expect("spawn");
        let err = refused(&out);
        assert!(
            err.contains("--shard") && err.contains(want),
            "{shard}: {err}"
        );
    }
    let help = run_ok(&["sweep", "--help"]);
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(help.contains("K counts from 1"), "{help}");
}
