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
use swarmstep_proto::remote::{AttachAnswer, AttachCheck, SetupRequest};
use swarmstep_proto::{ColourSense, PROTOCOL_VERSION, SensorFrame};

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

/// What a brain receives on its tick key.
pub fn sensor_frame(data: &[u8]) -> bool {
    outcome(data, decode::sensor_frame)
}

/// The frame the motor replies answer: robot `r1`, tick 7, two colours.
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
        contact: [false, false],
        distance: [0.0, 0.2],
        colours: vec![colour("blue"), colour("red")],
        signals: Vec::new(),
    }
}

/// What the server receives from a brain for a frame (the server's `remote::check`).
pub fn motor_reply(data: &[u8]) -> bool {
    let frame = reply_frame();
    outcome(data, |b| decode::motor_reply(&frame, b))
}

/// What a brain receives from the server at setup.
pub fn brain_setup(data: &[u8]) -> bool {
    outcome(data, decode::brain_setup)
}

/// What the server receives for a state query of robot `r1`: a digest or a snapshot.
pub fn state_reply(data: &[u8]) -> bool {
    let digest = outcome(data, |b| decode::state_digest("r1", b));
    let snapshot = outcome(data, decode::brain_snapshot);
    digest || snapshot
}

/// The attach handshake: the setup request, the attach check and its answer.
pub fn attach_messages(data: &[u8]) -> bool {
    let a = outcome(data, decode::json::<SetupRequest>);
    let b = outcome(data, decode::json::<AttachCheck>);
    let c = outcome(data, decode::json::<AttachAnswer>);
    a || b || c
}
