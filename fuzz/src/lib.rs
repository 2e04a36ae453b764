//! The bodies of the fuzz targets: one per decoder of a message that crosses the network. Each
//! feeds the bytes to its `swarmstep_proto::decode` function and checks what a decoder promises:
//! it never panics, an error names a field or says where the JSON broke, and a message it
//! accepts, written again, is accepted again as the same value, bit for bit.
//!
//! The fuzz targets call these, and so does `proto/tests/fuzz_corpus.rs` over the committed seed
//! corpus on every (stable) test run; each returns whether the input was accepted.

use serde::Serialize;
use serde::de::DeserializeOwned;
use std::fmt::Debug;
use swarmstep_proto::decode::{self, DecodeError};
use swarmstep_proto::{ColourSense, PROTOCOL_VERSION, SensorFrame, wire};

/// An accepted value is accepted again, equal and bit-exact, after a round trip.
fn again<T, F>(value: &T, decode: F)
where
    T: Serialize + DeserializeOwned + PartialEq + Debug,
    F: Fn(&[u8]) -> Result<T, DecodeError>,
{
    let text = serde_json::to_vec(value).expect("an accepted value serialises");
    let back = decode(&text).unwrap_or_else(|e| {
        panic!(
            "accepted once, refused when written again ({e}): {}",
            String::from_utf8_lossy(&text)
        )
    });
    assert_eq!(&back, value);
    let twice = serde_json::to_vec(&back).expect("serialises");
    assert_eq!(twice, text, "not bit-exact");
}

/// A refusal says why: its message is not empty, and it is prefixed by the field path when it
/// has one. (The path may be anything the input spelled: an unknown key `" "` is named as such.)
fn refused(e: &DecodeError) {
    let text = e.to_string();
    match e {
        DecodeError::Syntax { message, .. } => assert!(!message.is_empty()),
        DecodeError::Shape { field, message } | DecodeError::Invalid { field, message } => {
            assert!(!message.is_empty(), "{e:?}");
            assert!(text.starts_with(field.as_str()) && text.ends_with(message.as_str()));
        }
        DecodeError::Binary { field, message } => {
            assert!(!message.is_empty(), "{e:?}");
            assert!(text.contains(field.as_str()) && text.ends_with(message.as_str()));
        }
    }
    if let Some(f) = e.field() {
        assert!(!f.is_empty());
    }
}

fn outcome<T, F>(data: &[u8], decode: F) -> bool
where
    T: Serialize + DeserializeOwned + PartialEq + Debug,
    F: Fn(&[u8]) -> Result<T, DecodeError>,
{
    match decode(data) {
        Ok(v) => {
            again(&v, decode);
            true
        }
        Err(e) => {
            refused(&e);
            false
        }
    }
}

/// `POST /v1/sessions` `config`, and `swarmstep run --config`: parse and validate.
pub fn scenario_config(data: &[u8]) -> bool {
    outcome(data, decode::scenario_config)
}

/// `swarmstep run --signals FILE`, and the signal log of a session.
pub fn signal_log(data: &[u8]) -> bool {
    outcome(data, decode::signal_log)
}

/// What a brain receives on its tick key: the frames of one tick, as JSON or in the binary
/// layout. A binary batch it accepts is also accepted again, equal and bit-exact, after being
/// written in that layout again.
pub fn frame_batch(data: &[u8]) -> bool {
    let accepted = outcome(data, decode::frame_batch);
    if accepted && wire::is_binary_frames(data) {
        let b = decode::frame_batch(data).expect("accepted above");
        let frames: Vec<&SensorFrame> = b.frames.iter().collect();
        let bytes = wire::encode_frames(b.protocol_version, &b.session, &b.brain, b.tick, &frames)
            .expect("a decoded batch has one list of colours");
        let back = decode::frame_batch(&bytes).expect("written again, accepted again");
        assert_eq!(back, b);
        assert_eq!(
            serde_json::to_vec(&back).ok(),
            serde_json::to_vec(&b).ok(),
            "not bit-exact"
        );
    }
    accepted
}

/// What the server receives from a brain for its frames; each command is also judged against a
/// frame of its robot (robot, tick, epoch, one bias per colour), as the server does.
pub fn command_batch(data: &[u8]) -> bool {
    let accepted = outcome(data, decode::command_batch);
    if accepted && wire::is_binary_commands(data) {
        let b = decode::command_batch(data).expect("accepted above");
        let bytes = wire::encode_commands(&b).expect("a decoded batch is written again");
        assert_eq!(
            bytes, data,
            "the binary layout of a batch of commands is unique"
        );
    }
    if let Ok(batch) = decode::command_batch(data) {
        for c in &batch.commands {
            let mut frame = reply_frame();
            frame.robot.clone_from(&c.robot);
            frame.tick = c.tick;
            frame.epoch = c.epoch;
            if let Err(e) = decode::check_motor_reply(&frame, c) {
                assert!(!e.message.is_empty() && !e.field.is_empty(), "{e:?}");
            }
        }
    }
    accepted
}

/// The frame a command is judged against: robot `r1`, tick 7, epoch 1, two colours.
pub fn reply_frame() -> SensorFrame {
    let colour = |c: &str| ColourSense {
        colour: c.into(),
        vision: [0.0, 0.5, 0.0],
        touch: [false, false],
    };
    SensorFrame {
        protocol_version: PROTOCOL_VERSION,
        tick: 7,
        robot: "r1".into(),
        epoch: 1,
        contact: [false, false],
        distance: [0.0, 0.2],
        colours: vec![colour("blue"), colour("red")],
        signals: Vec::new(),
    }
}

/// What a brain receives in answer to its claim: setups, or a refusal.
pub fn claim_reply(data: &[u8]) -> bool {
    outcome(data, decode::claim_reply)
}

/// What the server receives for a state query: digests or a snapshot.
pub fn state_reply(data: &[u8]) -> bool {
    let digests = outcome(data, decode::digest_batch);
    let snapshot = outcome(data, decode::snapshot_reply);
    digests || snapshot
}

/// The lease handshake: a claim, a lease query and its answer.
pub fn lease_messages(data: &[u8]) -> bool {
    let a = outcome(data, decode::claim);
    let b = outcome(data, decode::lease_query);
    let c = outcome(data, decode::lease_answer);
    a || b || c
}
