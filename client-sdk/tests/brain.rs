//! Behaviour of the reference brain through its public API: steering, avoidance, adaptation
//! through frames, frame rejection, snapshots, determinism, and the checked-in pre-training.

use swarmstep_proto::brain::CsWeights;
use swarmstep_proto::{BrainParams, ColourSense, PROTOCOL_VERSION, SensorFrame};
use swarmstep_sdk::bench::PAPER_COLOURS;
use swarmstep_sdk::pretrain::CHECKED_IN_JSON;
use swarmstep_sdk::{Brain, BrainError, PretrainConfig, SpikingBrain, StateHasher, pretrain};

fn colours() -> Vec<String> {
    PAPER_COLOURS.iter().map(|c| c.to_string()).collect()
}

fn brain(params: &BrainParams, seed: u64) -> SpikingBrain {
    SpikingBrain::new(params, &colours(), "r1", seed).expect("valid brain")
}

fn blank(tick: u64) -> SensorFrame {
    SensorFrame {
        protocol_version: PROTOCOL_VERSION,
        tick,
        robot: "r1".into(),
        epoch: 0,
        contact: [false; 2],
        distance: [0.0; 2],
        colours: PAPER_COLOURS
            .iter()
            .map(|c| ColourSense {
                colour: c.to_string(),
                vision: [0.0; 3],
                touch: [false; 2],
            })
            .collect(),
        signals: Vec::new(),
    }
}

fn seeing(tick: u64, k: usize, vision: [f32; 3]) -> SensorFrame {
    let mut f = blank(tick);
    f.colours[k].vision = vision;
    f
}

fn hash(b: &SpikingBrain) -> String {
    let mut h = StateHasher::new();
    b.hash_state(&mut h);
    h.finish()
}

/// Mean (left, right) over `steps` robot steps of the same frame.
fn mean_wheels(b: &mut SpikingBrain, f: &SensorFrame, steps: u64) -> (f64, f64) {
    let (mut l, mut r) = (0.0, 0.0);
    for _ in 0..steps {
        let mut f = f.clone();
        f.tick = b.tick().map_or(0, |x| x + 1);
        let c = b.step(&f);
        assert!(c.bias.is_some(), "frame rejected: {:?}", b.last_error());
        l += f64::from(c.left);
        r += f64::from(c.right);
    }
    (l / steps as f64, r / steps as f64)
}

#[test]
fn checked_in_weights_are_the_routines_output() {
    let w = pretrain(&BrainParams::default(), &PretrainConfig::default())
        .expect("pre-training converges");
    assert_eq!(
        w.to_json(),
        CHECKED_IN_JSON,
        "client-sdk/data/pretrained_weights.json is stale: run `cargo run -p swarmstep-sdk --example pretrain -- --write`"
    );
    // STDP found the right paths: V0 → VISRN, V2 → VISLN, V1 → both, and left the others
    // at (or below) the naive weight.
    let naive = BrainParams::default().cs_w_naive;
    assert!(w.to_visrn[0] > 5.0 * naive && w.to_visln[2] > 5.0 * naive);
    assert!(w.to_visln[1] > 5.0 * naive && w.to_visrn[1] > 5.0 * naive);
    assert!(w.to_visln[0] <= naive && w.to_visrn[2] <= naive);
    // And the default brain starts from exactly these weights, in every module.
    let b = brain(&BrainParams::default(), 1);
    for k in 0..4 {
        let cs = b.cs_weights(k).expect("module exists");
        assert_eq!(cs.to_visln.map(f64::to_bits), w.to_visln.map(f64::to_bits));
        assert_eq!(cs.to_visrn.map(f64::to_bits), w.to_visrn.map(f64::to_bits));
    }
}

#[test]
fn pretraining_makes_vision_steer() {
    let naive = BrainParams {
        cs_weights: CsWeights::Naive,
        ..BrainParams::default()
    };
    let trained = BrainParams::default();
    let steps = 10;
    let left = seeing(0, 0, [1.0, 0.0, 0.0]);
    let centre = seeing(0, 1, [0.0, 1.0, 0.0]);
    let right = seeing(0, 2, [0.0, 0.0, 1.0]);

    // Naive: vision does nothing; the wheels do what they do with nothing in view (same seed,
    // so the same noise).
    let wander = mean_wheels(&mut brain(&naive, 3), &blank(0), steps);
    for f in [&left, &centre, &right] {
        assert_eq!(mean_wheels(&mut brain(&naive, 3), f, steps), wander);
    }
    assert!(
        (wander.1 - wander.0).abs() < 0.03,
        "wandering is roughly straight: {wander:?}"
    );

    // Pre-trained: left turns left (right wheel faster), right turns right, centre speeds up.
    let (l, r) = mean_wheels(&mut brain(&trained, 3), &left, steps);
    assert!(r - l > 0.08, "left sector: {l} / {r}");
    let (l, r) = mean_wheels(&mut brain(&trained, 3), &right, steps);
    assert!(l - r > 0.08, "right sector: {l} / {r}");
    let (l, r) = mean_wheels(&mut brain(&trained, 3), &centre, steps);
    assert!(
        l > wander.0 + 0.05 && r > wander.1 + 0.05,
        "centre: {l} / {r}, wander {wander:?}"
    );
    assert!((r - l).abs() < 0.03, "centre goes straight: {l} / {r}");
}

#[test]
fn inactivated_module_is_blind() {
    let mut b = brain(&BrainParams::default(), 3);
    b.set_bias(&[14.0, 20.0, 20.0, 20.0]);
    let wander = mean_wheels(&mut brain(&BrainParams::default(), 3), &blank(0), 5);
    assert_eq!(
        mean_wheels(&mut b, &seeing(0, 0, [1.0, 0.0, 0.0]), 5),
        wander
    );
    let s = b.snapshot(None);
    for n in s
        .neurons
        .iter()
        .filter(|n| n.role == "vision" && n.module.as_deref() == Some("blue"))
    {
        assert_eq!(n.spikes_total, 0, "{} fired at bias 14", n.name);
    }
    // The same brain still follows another colour.
    let (l, r) = mean_wheels(&mut b, &seeing(0, 1, [1.0, 0.0, 0.0]), 5);
    assert!(r - l > 0.08);
}

#[test]
fn wandering_speed_and_drift() {
    let mut b = brain(&BrainParams::default(), 11);
    let mut diffs = Vec::new();
    let mut speed = 0.0;
    for t in 0..40 {
        let c = b.step(&blank(t));
        diffs.push(c.right - c.left);
        speed += 0.5 * f64::from(c.left + c.right) / 40.0;
    }
    assert!((0.14..=0.2).contains(&speed), "mean speed {speed}");
    // Heading drift: the wheel difference changes from step to step, both ways.
    assert!(
        diffs.iter().any(|&d| d > 0.0) && diffs.iter().any(|&d| d < 0.0),
        "{diffs:?}"
    );
    assert!(diffs.iter().all(|&d| d.abs() < 0.15), "{diffs:?}");
}

#[test]
fn contact_and_obstacles_turn_away_and_override_approach() {
    let p = BrainParams::default();
    let mut f = blank(0);
    f.contact = [true, false];
    let (l, r) = mean_wheels(&mut brain(&p, 5), &f, 5);
    assert!(l - r > 0.25, "contact left turns right: {l} / {r}");
    // The right-side reflexes only speed up the right wheel (`avoid_asymmetry` = 1): they turn
    // the robot left, less sharply.
    f.contact = [false, true];
    let (l, r) = mean_wheels(&mut brain(&p, 5), &f, 5);
    assert!(r - l > 0.08, "contact right turns left: {l} / {r}");
    // Head-on (both bumpers, as in a corner): the robot pivots right instead of backing
    // straight out and driving straight back in.
    f.contact = [true, true];
    let (l, r) = mean_wheels(&mut brain(&p, 5), &f, 5);
    assert!(
        l - r > 0.25 && r < 0.0,
        "head-on contact pivots right: {l} / {r}"
    );
    let mut f = blank(0);
    f.distance = [0.0, 0.8];
    let (l, r) = mean_wheels(&mut brain(&p, 5), &f, 5);
    assert!(r - l > 0.08, "obstacle right turns left: {l} / {r}");
    // A target on the left does not pull the robot into a contact on the left.
    let mut f = seeing(0, 0, [1.0, 0.0, 0.0]);
    f.contact = [true, false];
    let (l, r) = mean_wheels(&mut brain(&p, 5), &f, 5);
    assert!(l - r > 0.25, "avoidance wins: {l} / {r}");
}

#[test]
fn reward_in_the_touch_frame_counts_and_latch_holds() {
    let p = BrainParams::default();
    let mut b = brain(&p, 1);
    b.step(&blank(0));
    // Reward without any visit: no change.
    let mut f = blank(1);
    f.signals = vec![1.0];
    assert_eq!(b.step(&f).bias, Some(vec![20.0; 4]));
    // Red (k = 1) reached, reward in the same frame.
    let mut f = blank(2);
    f.colours[1].touch = [true, false];
    f.signals = vec![1.0];
    assert_eq!(b.step(&f).bias, Some(vec![19.4, 21.8, 19.4, 19.4]));
    assert_eq!(b.eligibility(), &[0.0; 4]);
    // Yellow (k = 2) reached at tick 3, reward at tick 9: the latch keeps the memory.
    let mut f = blank(3);
    f.colours[2].touch = [false, true];
    b.step(&f);
    assert!(b.eligibility()[2] > p.tan_threshold);
    for t in 4..9 {
        b.step(&blank(t));
    }
    let mut f = blank(9);
    f.signals = vec![-1.0];
    let after = b.step(&f).bias.expect("accepted");
    // Punishment r = −1: yellow −1.8, the others +0.6 (red saturates at 22).
    assert_eq!(after, vec![19.4 + 0.6, 22.0, 19.4 - 1.8, 19.4 + 0.6]);
    // The snapshot reports T_aN's trace as its v (cleared now) and the biases.
    let s = b.snapshot(None);
    assert_eq!(s.bias, after);
    let tan = s
        .neurons
        .iter()
        .find(|n| n.name == "TaN_yellow")
        .expect("TaN_yellow");
    assert_eq!((tan.role.as_str(), tan.v), ("adaptation", 0.0));
}

#[test]
fn frames_that_do_not_fit_are_rejected_visibly() {
    let mut b = brain(&BrainParams::default(), 1);
    b.step(&blank(0));
    let before = hash(&b);

    let mut swapped = blank(1);
    swapped.colours.swap(0, 1);
    let c = b.step(&swapped);
    assert_eq!((c.left, c.right, c.bias.clone()), (0.0, 0.0, None));
    assert!(matches!(
        b.last_error(),
        Some(BrainError::ColourMismatch { .. })
    ));

    let mut fewer = blank(1);
    fewer.colours.pop();
    assert!(b.try_step(&fewer).is_err());
    let mut other = blank(1);
    other.robot = "r2".into();
    assert!(matches!(
        b.try_step(&other),
        Err(BrainError::WrongRobot { .. })
    ));
    assert!(matches!(
        b.try_step(&blank(0)),
        Err(BrainError::StaleTick { last: 0, got: 0 })
    ));
    let mut nan = blank(1);
    nan.colours[3].vision[1] = f32::NAN;
    assert!(matches!(
        b.try_step(&nan),
        Err(BrainError::OutOfRange { .. })
    ));
    let mut loud = blank(1);
    loud.signals = vec![2.0];
    assert!(matches!(
        b.try_step(&loud),
        Err(BrainError::OutOfRange { .. })
    ));
    let mut old = blank(1);
    old.protocol_version = PROTOCOL_VERSION + 1;
    assert!(matches!(
        b.try_step(&old),
        Err(BrainError::ProtocolVersion { .. })
    ));

    assert_eq!(b.rejected_frames(), 1);
    assert_eq!(b.tick(), Some(0));
    // Rejected frames leave the network alone; only the rejection count differs.
    let mut twin = brain(&BrainParams::default(), 1);
    twin.step(&blank(0));
    assert_eq!(hash(&twin), before);
    assert_ne!(hash(&b), before);
    assert!(b.try_step(&blank(1)).is_ok());
}

#[test]
fn constructor_rejects_bad_input() {
    let p = BrainParams::default();
    let dup = vec!["blue".to_string(), "blue".to_string()];
    assert!(matches!(
        SpikingBrain::new(&p, &dup, "r", 0),
        Err(BrainError::BadColour(_))
    ));
    let bad = BrainParams {
        dt_ms: 0.0,
        ..BrainParams::default()
    };
    match SpikingBrain::new(&bad, &colours(), "r", 0) {
        Err(BrainError::Params(e)) => assert_eq!(e.field, "brain.dt_ms"),
        other => panic!("expected a params error, got {other:?}"),
    }
    // Any number of colours works, including none.
    for n in [0, 1, 7] {
        let cs: Vec<String> = (0..n).map(|i| format!("c{i}")).collect();
        let b = SpikingBrain::new(&p, &cs, "r", 0).expect("brain");
        assert_eq!(b.snapshot(None).neurons.len(), 4 + 6 * n + 4);
    }
}

#[test]
fn snapshot_names_roles_traces_and_synapses() {
    let mut b = brain(&BrainParams::default(), 2);
    let s = b.snapshot(Some("MLN"));
    assert_eq!(s.tick, None);
    assert_eq!(s.neurons.len(), 32);
    let f = seeing(0, 0, [0.0, 1.0, 0.0]);
    b.step(&f);
    let s = b.snapshot(Some("MLN"));
    assert_eq!(s.tick, Some(0));
    let names: Vec<&str> = s.neurons.iter().map(|n| n.name.as_str()).collect();
    assert_eq!(
        &names[..10],
        &[
            "CL", "CR", "DL", "DR", "TLC_blue", "TRC_blue", "V0_blue", "V1_blue", "V2_blue",
            "TaN_blue"
        ]
    );
    assert_eq!(&names[28..], &["VISLN", "VISRN", "MLN", "MRN"]);
    assert_eq!(
        names[10..16],
        [
            "TLC_red", "TRC_red", "V0_red", "V1_red", "V2_red", "TaN_red"
        ]
    );
    let roles: Vec<&str> = s.neurons.iter().map(|n| n.role.as_str()).collect();
    assert_eq!(
        &roles[..10],
        &[
            "contact",
            "contact",
            "distance",
            "distance",
            "target",
            "target",
            "vision",
            "vision",
            "vision",
            "adaptation"
        ]
    );
    assert_eq!(
        &roles[28..],
        &["interneuron", "interneuron", "motor", "motor"]
    );
    assert_eq!(s.neurons[7].module.as_deref(), Some("blue"));
    assert_eq!(s.neurons[30].module, None);

    for n in &s.neurons {
        assert_eq!(
            n.spike_times_ms.len() as u32,
            n.spikes_last_step,
            "{}",
            n.name
        );
        assert!(n.spike_times_ms.windows(2).all(|w| w[0] < w[1]));
        assert!(n.spike_times_ms.iter().all(|&t| t > 0.0 && t <= 300.0));
        assert_eq!(n.trace.is_some(), n.name == "MLN");
    }
    let mln = &s.neurons[30];
    let trace = mln.trace.as_ref().expect("trace of MLN");
    assert_eq!(trace.len(), 300);
    assert_eq!(mln.trace_dt_ms, Some(1.0));
    // Every spike shows as a peak sample in the 1 ms trace.
    let peaks = trace.iter().filter(|&&v| v == 30.0).count() as u32;
    assert!(peaks > 0 && peaks <= mln.spikes_last_step);
    assert!(s.neurons[7].spikes_last_step > 0, "V1_blue sees the target");
    assert_eq!(s.neurons[8].spikes_last_step, 0);

    let plastic = s.synapses.iter().filter(|x| x.plastic).count();
    assert_eq!(plastic, 4 * 6);
    assert!(
        s.synapses
            .iter()
            .filter(|x| x.plastic)
            .all(|x| x.pre.starts_with('V') && x.post.starts_with("VIS"))
    );
    assert!(
        s.synapses
            .iter()
            .any(|x| x.pre == "TLC_violet" && x.post == "VISRN" && !x.plastic)
    );
    assert!(
        s.synapses
            .iter()
            .any(|x| x.pre == "CL" && x.post == "MRN" && x.weight < 0.0)
    );
    assert_eq!(s.synapses.len(), 16 + 4 * 8 + 2);
}

/// A run that exercises everything: vision, touches, obstacles, contacts, signals.
fn script(t: u64) -> SensorFrame {
    let mut f = blank(t);
    let k = (t / 5 % 4) as usize;
    let fill = (t % 5) as f32 * 0.25;
    f.colours[k].vision = [fill, 1.0 - fill, 0.0];
    if t % 5 == 4 {
        f.colours[k].touch = [true, t.is_multiple_of(2)];
    }
    f.distance = [
        if t.is_multiple_of(7) { 0.9 } else { 0.0 },
        (t % 3) as f32 * 0.2,
    ];
    f.contact = [t.is_multiple_of(11), t.is_multiple_of(13)];
    if t % 20 == 19 {
        f.signals = vec![1.0];
    }
    if t == 33 {
        f.signals = vec![-0.5, 1.0];
    }
    f
}

#[test]
fn same_seed_same_bits_other_seed_other_state() {
    let p = BrainParams::default();
    let (mut a, mut b, mut c) = (brain(&p, 42), brain(&p, 42), brain(&p, 43));
    let mut cmds = (Vec::new(), Vec::new());
    for t in 0..60 {
        let f = script(t);
        cmds.0.push(a.step(&f));
        cmds.1.push(b.step(&f));
        c.step(&f);
    }
    assert_eq!(hash(&a), hash(&b));
    assert_eq!(
        a.bias().iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        b.bias().iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(cmds.0, cmds.1);
    assert_eq!(a.snapshot(Some("VISRN")), b.snapshot(Some("VISRN")));
    assert_ne!(hash(&a), hash(&c));
    // The script did drive adaptation and learning.
    assert_ne!(a.bias(), &[20.0; 4]);
    assert_eq!(a.rejected_frames(), 0);
    // A clone continues identically.
    let mut d = a.clone();
    a.step(&script(60));
    d.step(&script(60));
    assert_eq!(hash(&a), hash(&d));
}

#[test]
fn every_robot_draws_its_own_seeded_noise() {
    // The same seed and the same frames: a brain's noise (and so its wheels) is its robot's own
    // ChaCha8 stream, the same for the same robot and seed, another for another robot.
    let p = BrainParams::default();
    let wheels = |robot: &str, seed: u64| {
        let mut b = SpikingBrain::new(&p, &colours(), robot, seed).expect("valid brain");
        (0..60)
            .map(|t| {
                let mut f = script(t);
                f.robot = robot.to_string();
                let c = b.step(&f);
                assert!(c.bias.is_some(), "frame rejected: {:?}", b.last_error());
                (c.left.to_bits(), c.right.to_bits())
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(wheels("r1", 42), wheels("r1", 42));
    assert_ne!(wheels("r1", 42), wheels("r2", 42));
    assert_ne!(wheels("r1", 42), wheels("r1", 43));
}
