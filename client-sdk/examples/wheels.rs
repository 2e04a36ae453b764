//! Prints the wheel speeds of the reference brain for the situations of MODEL.md §3: nothing in
//! view, a target in each sector at several fills and biases, contact and obstacles. Used to
//! tune the assumed parameters; `cargo run -p swarmstep-sdk --example wheels`.

use swarmstep_proto::{BrainParams, ColourSense, PROTOCOL_VERSION, SensorFrame};
use swarmstep_sdk::{Brain, SpikingBrain};

const STEPS: u64 = 10;

fn frame(tick: u64, contact: [bool; 2], distance: [f32; 2], vision: [f32; 3]) -> SensorFrame {
    SensorFrame {
        protocol_version: PROTOCOL_VERSION,
        tick,
        robot: "r".into(),
        epoch: 0,
        contact,
        distance,
        colours: vec![ColourSense {
            colour: "blue".into(),
            vision,
            touch: [false; 2],
        }],
        signals: Vec::new(),
    }
}

/// Mean (left, right) over STEPS robot steps, after one settling step, STDP off so the probe
/// does not train.
fn run(
    params: &BrainParams,
    bias: f64,
    contact: [bool; 2],
    distance: [f32; 2],
    vision: [f32; 3],
) -> (f64, f64) {
    let p = BrainParams {
        stdp_enabled: false,
        ..params.clone()
    };
    let mut b = match SpikingBrain::new(&p, &["blue".to_string()], "r", 7) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    b.set_bias(&[bias]);
    b.step(&frame(0, contact, distance, vision));
    let (mut l, mut r) = (0.0, 0.0);
    for t in 1..=STEPS {
        let c = b.step(&frame(t, contact, distance, vision));
        l += f64::from(c.left);
        r += f64::from(c.right);
    }
    (l / STEPS as f64, r / STEPS as f64)
}

fn main() {
    use swarmstep_proto::brain::CsWeights;
    let arg = |flag: &str| std::env::args().any(|a| a == flag);
    let d = BrainParams::default();
    // `--naive`: before pre-training; `--saturated`: every learned CS weight at `cs_w_max`,
    // where STDP during an experiment can take them.
    let cs_weights = if arg("--naive") {
        CsWeights::Naive
    } else if arg("--saturated") {
        let (n, m) = (d.cs_w_naive, d.cs_w_max);
        CsWeights::Explicit {
            to_visln: [n, m, m],
            to_visrn: [m, m, n],
        }
    } else {
        CsWeights::Pretrained
    };
    let params = BrainParams { cs_weights, ..d };
    let show = |what: &str, (l, r): (f64, f64)| {
        println!("{what:<38} left {l:+.3}  right {r:+.3}  r-l {:+.3}", r - l)
    };
    show(
        "nothing in view",
        run(&params, 20.0, [false; 2], [0.0; 2], [0.0; 3]),
    );
    for bias in [20.0, 22.0, 16.0, 14.0] {
        for fill in [0.3f32, 0.6, 1.0] {
            for (s, name) in ["left", "centre", "right"].iter().enumerate() {
                let mut v = [0.0; 3];
                v[s] = fill;
                show(
                    &format!("bias {bias} {name:<6} fill {fill}"),
                    run(&params, bias, [false; 2], [0.0; 2], v),
                );
            }
        }
    }
    show(
        "contact left",
        run(&params, 20.0, [true, false], [0.0; 2], [0.0; 3]),
    );
    show(
        "contact right",
        run(&params, 20.0, [false, true], [0.0; 2], [0.0; 3]),
    );
    show(
        "obstacle left p=0.5",
        run(&params, 20.0, [false; 2], [0.5, 0.0], [0.0; 3]),
    );
    show(
        "obstacle left p=1.0",
        run(&params, 20.0, [false; 2], [1.0, 0.0], [0.0; 3]),
    );
    show(
        "contact left + target left fill 1",
        run(&params, 20.0, [true, false], [0.0; 2], [1.0, 0.0, 0.0]),
    );
}
