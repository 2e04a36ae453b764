//! Runs every fuzz target's body (`fuzz/src/lib.rs`) over its committed seed corpus
//! (`fuzz/corpus/<target>/`), so the targets and their seeds are checked on every stable test
//! run, without the nightly toolchain the fuzzer needs.

#[path = "../../fuzz/src/lib.rs"]
mod bodies;

use std::path::Path;

type Body = fn(&[u8]) -> bool;

const TARGETS: [(&str, Body); 7] = [
    ("scenario_config", bodies::scenario_config),
    ("signal_log", bodies::signal_log),
    ("frame_batch", bodies::frame_batch),
    ("command_batch", bodies::command_batch),
    ("claim_reply", bodies::claim_reply),
    ("state_reply", bodies::state_reply),
    ("lease_messages", bodies::lease_messages),
];

#[test]
fn every_corpus_input_runs_through_its_target_and_each_seed_is_accepted() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz");
    let targets = std::fs::read_dir(root.join("fuzz_targets"))
        .expect("fuzz/fuzz_targets")
        .count();
    assert_eq!(
        targets,
        TARGETS.len(),
        "a fuzz target is missing from this list"
    );
    for (name, body) in TARGETS {
        let dir = root.join("corpus").join(name);
        let mut inputs: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.expect("a corpus entry").path())
            .collect();
        inputs.sort();
        assert!(
            inputs.iter().any(|p| p.to_string_lossy().contains("seed-")),
            "{name} has no seeds"
        );
        for seed in inputs {
            let data = std::fs::read(&seed).expect("a seed");
            let accepted = body(&data);
            // The committed seeds (`seed-*`) are valid messages: they take the fuzzer past
            // parsing into the rules (update them when a message changes, e.g. with
            // PROTOCOL_VERSION). Inputs a local fuzzing run added only must not panic.
            let committed = seed
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("seed-"));
            assert!(
                accepted || !committed,
                "{} is refused by {name}",
                seed.display()
            );
            // Every prefix of a seed is malformed and must be refused without a panic.
            for k in (0..data.len()).step_by(7) {
                body(&data[..k]);
            }
        }
    }
}
