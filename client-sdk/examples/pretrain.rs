//! Runs the pre-training routine with the default parameters and prints (or, with `--write`,
//! writes) `client-sdk/data/pretrained_weights.json`:
//! `cargo run -p swarmstep-sdk --example pretrain -- --write`.

use swarmstep_proto::BrainParams;
use swarmstep_sdk::{PretrainConfig, pretrain};

fn main() {
    let w = match pretrain(&BrainParams::default(), &PretrainConfig::default()) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("pre-training failed: {e}");
            std::process::exit(1);
        }
    };
    let json = w.to_json();
    if std::env::args().any(|a| a == "--write") {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/data/pretrained_weights.json");
        if let Err(e) = std::fs::write(path, &json) {
            eprintln!("cannot write {path}: {e}");
            std::process::exit(1);
        }
        eprintln!("wrote {path} ({} trials)", w.trials);
    } else {
        print!("{json}");
    }
}
