//! Property tests of the wire types: every type survives a JSON round trip bit for bit, and
//! malformed JSON (cut short, a value of the wrong type, an unknown field where the type denies
//! them, a non-finite number) is refused with an error, never a panic, naming the field at fault;
//! and the binary tick messages do the same in their layout.

mod strategies;

use proptest::prelude::*;
use proptest::sample::Index;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;
use std::fmt::Debug;
use strategies::*;
use swarmstep_proto::decode::{self, DecodeError};
use swarmstep_proto::remote::FrameBatch;
use swarmstep_proto::*;

/// Serialise, parse back, compare. Equality alone would let `-0.0` become `0.0`; comparing the
/// second serialisation with the first as well makes the check bit-exact, because the shortest
/// representation a float is written in is unique to its bit pattern.
fn round_trip<T: Serialize + DeserializeOwned + PartialEq + Debug>(
    v: &T,
) -> Result<T, TestCaseError> {
    let text = serde_json::to_string(v).map_err(|e| TestCaseError::fail(e.to_string()))?;
    let back: T =
        decode::json(text.as_bytes()).map_err(|e| TestCaseError::fail(format!("{e}: {text}")))?;
    prop_assert_eq!(&back, v);
    let again = serde_json::to_string(&back).map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert_eq!(again, text);
    Ok(back)
}

fn bits32(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn bits64(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

proptest! {
    #[test]
    fn scenario_config_round_trips(c in scenario_config()) {
        let back = round_trip(&c)?;
        prop_assert_eq!(back.arena.width.to_bits(), c.arena.width.to_bits());
        prop_assert_eq!(back.brain.izh_b.to_bits(), c.brain.izh_b.to_bits());
    }

    #[test]
    fn brain_params_round_trip(p in brain_params()) {
        let back = round_trip(&p)?;
        prop_assert_eq!(back.window_ms.to_bits(), p.window_ms.to_bits());
        prop_assert_eq!(back.wheel_gain.to_bits(), p.wheel_gain.to_bits());
    }

    #[test]
    fn sensor_frame_round_trips(f in sensor_frame()) {
        let back = round_trip(&f)?;
        prop_assert_eq!(bits32(&back.distance), bits32(&f.distance));
        prop_assert_eq!(bits32(&back.signals), bits32(&f.signals));
        for (b, a) in back.colours.iter().zip(&f.colours) {
            prop_assert_eq!(bits32(&b.vision), bits32(&a.vision));
        }
    }

    #[test]
    fn motor_command_round_trips(c in motor_command()) {
        let back = round_trip(&c)?;
        prop_assert_eq!(back.left.to_bits(), c.left.to_bits());
        prop_assert_eq!(back.right.to_bits(), c.right.to_bits());
        prop_assert_eq!(back.bias.as_deref().map(bits64), c.bias.as_deref().map(bits64));
    }

    #[test]
    fn signal_record_round_trips(s in signal_record()) {
        let back = round_trip(&s)?;
        prop_assert_eq!(back.value.to_bits(), s.value.to_bits());
    }

    #[test]
    fn remote_messages_round_trip(
        s in brain_setup(), c in claim(), q in lease_query(), f in frame_batch(),
        b in command_batch(), d in digest_batch(),
    ) {
        round_trip(&s)?;
        round_trip(&c)?;
        round_trip(&q)?;
        round_trip(&f)?;
        round_trip(&b)?;
        round_trip(&d)?;
    }

    #[test]
    fn snapshots_round_trip(b in brain_snapshot(), w in world_snapshot()) {
        let back = round_trip(&b)?;
        prop_assert_eq!(bits64(&back.bias), bits64(&b.bias));
        round_trip(&w)?;
    }

    #[test]
    fn events_and_summaries_round_trip(e in event(), s in run_summary()) {
        round_trip(&e)?;
        round_trip(&s)?;
    }
}

// --- Malformed JSON ---------------------------------------------------------------------------

#[derive(Debug, Clone)]
enum Seg {
    Key(String),
    Index(usize),
}

/// The path of a node as `serde_path_to_error` writes it: `targets[2].x`.
fn path_text(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// Every node below the root, with its path.
fn nodes(v: &Value) -> Vec<(Vec<Seg>, Value)> {
    fn walk(v: &Value, path: &mut Vec<Seg>, out: &mut Vec<(Vec<Seg>, Value)>) {
        match v {
            Value::Object(m) => {
                for (k, child) in m {
                    path.push(Seg::Key(k.clone()));
                    out.push((path.clone(), child.clone()));
                    walk(child, path, out);
                    path.pop();
                }
            }
            Value::Array(a) => {
                for (i, child) in a.iter().enumerate() {
                    path.push(Seg::Index(i));
                    out.push((path.clone(), child.clone()));
                    walk(child, path, out);
                    path.pop();
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(v, &mut Vec::new(), &mut out);
    out
}

fn node_mut<'a>(v: &'a mut Value, path: &[Seg]) -> &'a mut Value {
    path.iter().fold(v, |v, seg| match seg {
        Seg::Key(k) => &mut v[k.as_str()],
        Seg::Index(i) => &mut v[*i],
    })
}

/// A JSON value of another kind than `v`, which no field of that kind accepts.
fn other_kind(v: &Value) -> Value {
    match v {
        Value::Number(_) | Value::Bool(_) | Value::Array(_) | Value::Object(_) => {
            Value::String("x".into())
        }
        Value::String(_) => serde_json::json!(7),
        Value::Null => serde_json::json!({}),
    }
}

/// `T` is refused when cut short, when one value has the wrong type, and when a float is NaN or
/// infinite (which JSON cannot spell). `exact_paths`: the error must name the field mutated
/// (not checked for internally tagged enums, whose fields are read from a buffer).
fn malformed<T: Serialize + DeserializeOwned + Debug>(
    v: &T,
    cut: Index,
    pick: Index,
    literal: Index,
    exact_paths: bool,
) -> Result<(), TestCaseError> {
    let text = serde_json::to_vec(v).map_err(|e| TestCaseError::fail(e.to_string()))?;
    let k = cut.index(text.len());
    prop_assert!(
        matches!(
            decode::json::<T>(&text[..k]),
            Err(DecodeError::Syntax { .. })
        ),
        "a prefix of {} bytes was not refused as cut short",
        k
    );

    let value = serde_json::to_value(v).map_err(|e| TestCaseError::fail(e.to_string()))?;
    let all = nodes(&value);
    if all.is_empty() {
        return Ok(());
    }
    let (path, node) = &all[pick.index(all.len())];
    let mut wrong = value.clone();
    *node_mut(&mut wrong, path) = other_kind(node);
    let bytes = serde_json::to_vec(&wrong).map_err(|e| TestCaseError::fail(e.to_string()))?;
    match decode::json::<T>(&bytes) {
        Ok(_) => prop_assert!(
            false,
            "{} accepted a value of the wrong type",
            path_text(path)
        ),
        Err(e) => {
            prop_assert!(!matches!(e, DecodeError::Invalid { .. }), "{e}");
            if exact_paths {
                let want = path_text(path);
                prop_assert_eq!(e.field(), Some(want.as_str()), "{}", e);
            }
        }
    }

    let floats: Vec<_> = all.iter().filter(|(_, n)| n.is_f64()).collect();
    if !floats.is_empty() {
        let (path, _) = floats[pick.index(floats.len())];
        let mut odd = value.clone();
        *node_mut(&mut odd, path) = Value::String("@@NONFINITE@@".into());
        let spelled = ["NaN", "Infinity", "-Infinity", "nan", "inf"][literal.index(5)];
        let text = serde_json::to_string(&odd)
            .map_err(|e| TestCaseError::fail(e.to_string()))?
            .replace("\"@@NONFINITE@@\"", spelled);
        prop_assert!(
            matches!(
                decode::json::<T>(text.as_bytes()),
                Err(DecodeError::Syntax { .. })
            ),
            "{} = {} was not refused",
            path_text(path),
            spelled
        );
    }
    Ok(())
}

/// An extra field in any object of `v` (all of whose objects are types that deny unknown
/// fields) is refused, and the error names it.
fn unknown_field<T: Serialize + DeserializeOwned + Debug>(
    v: &T,
    pick: Index,
) -> Result<(), TestCaseError> {
    let mut value = serde_json::to_value(v).map_err(|e| TestCaseError::fail(e.to_string()))?;
    let mut objects: Vec<Vec<Seg>> = nodes(&value)
        .into_iter()
        .filter(|(_, n)| n.is_object())
        .map(|(p, _)| p)
        .collect();
    objects.push(Vec::new());
    let path = objects[pick.index(objects.len())].clone();
    let Value::Object(m) = node_mut(&mut value, &path) else {
        unreachable!("picked an object")
    };
    m.insert("zz_unknown".into(), serde_json::json!(1));
    let bytes = serde_json::to_vec(&value).map_err(|e| TestCaseError::fail(e.to_string()))?;
    match decode::json::<T>(&bytes) {
        Ok(_) => prop_assert!(
            false,
            "an unknown field at {:?} was accepted",
            path_text(&path)
        ),
        Err(e) => {
            // A struct names the unknown field; an enum written as a one-key object (`{"explicit":
            // {...}}`) or a map of enums is refused at the enclosing field.
            let mut expected = path.clone();
            expected.push(Seg::Key("zz_unknown".into()));
            let want = path_text(&expected);
            let got = e.field().unwrap_or_default();
            prop_assert!(
                got == want
                    || (!got.is_empty() && want.starts_with(got))
                    || (got.is_empty() && path.is_empty()),
                "an unknown field at {} was refused naming {:?}: {}",
                want,
                got,
                e
            );
        }
    }
    Ok(())
}

proptest! {
    #[test]
    fn malformed_scenario_config_is_refused(
        c in scenario_config(), cut: Index, pick: Index, literal: Index, extra: Index,
    ) {
        malformed(&c, cut, pick, literal, true)?;
        // `brains` is a map (any robot id is a key): leave it out of the unknown-field check.
        let c = ScenarioConfig { brains: Default::default(), ..c };
        unknown_field(&c, extra)?;
    }

    #[test]
    fn malformed_brain_params_are_refused(
        p in brain_params(), cut: Index, pick: Index, literal: Index, extra: Index,
    ) {
        malformed(&p, cut, pick, literal, true)?;
        unknown_field(&p, extra)?;
    }

    #[test]
    fn malformed_frames_and_commands_are_refused(
        f in sensor_frame(), c in motor_command(), cut: Index, pick: Index, literal: Index,
    ) {
        malformed(&f, cut, pick, literal, true)?;
        malformed(&c, cut, pick, literal, true)?;
    }

    #[test]
    fn malformed_signals_and_remote_messages_are_refused(
        s in signal_record(), b in brain_setup(), c in claim(), q in lease_query(),
        f in frame_batch(), d in digest_batch(),
        cut: Index, pick: Index, literal: Index,
    ) {
        malformed(&s, cut, pick, literal, true)?;
        malformed(&b, cut, pick, literal, true)?;
        malformed(&c, cut, pick, literal, true)?;
        malformed(&q, cut, pick, literal, true)?;
        malformed(&f, cut, pick, literal, true)?;
        malformed(&d, cut, pick, literal, true)?;
    }

    #[test]
    fn malformed_snapshots_events_summaries_are_refused(
        b in brain_snapshot(), w in world_snapshot(), e in event(), s in run_summary(),
        cut: Index, pick: Index, literal: Index,
    ) {
        malformed(&b, cut, pick, literal, true)?;
        malformed(&w, cut, pick, literal, true)?;
        malformed(&e, cut, pick, literal, false)?;
        malformed(&s, cut, pick, literal, true)?;
    }

    /// Whatever the bytes, every decoder answers; none panics.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let frame = SensorFrame {
            protocol_version: PROTOCOL_VERSION,
            tick: 1,
            robot: "r1".into(),
            epoch: 0,
            contact: [false; 2],
            distance: [0.0; 2],
            colours: Vec::new(),
            signals: Vec::new(),
        };
        let _ = decode::scenario_config(&bytes);
        let _ = decode::sensor_frame(&bytes);
        let _ = decode::motor_reply(&frame, &bytes);
        let _ = decode::claim(&bytes);
        let _ = decode::claim_reply(&bytes);
        let _ = decode::lease_query(&bytes);
        let _ = decode::lease_answer(&bytes);
        let _ = decode::frame_batch(&bytes);
        let _ = decode::command_batch(&bytes);
        let _ = decode::digest_batch(&bytes);
        let _ = decode::snapshot_reply(&bytes);
        let _ = decode::brain_snapshot(&bytes);
        let _ = decode::signal_log(&bytes);
    }
}

/// `b` as the binary layout can carry it: one protocol version, one tick and one list of colours
/// for the whole batch (the layout names them once).
fn binary_shape(mut b: FrameBatch) -> FrameBatch {
    let names: Vec<String> = b
        .frames
        .first()
        .map(|f| f.colours.iter().map(|c| c.colour.clone()).collect())
        .unwrap_or_default();
    for f in &mut b.frames {
        f.protocol_version = b.protocol_version;
        f.tick = b.tick;
        let template = f.colours.first().cloned();
        f.colours.resize_with(names.len(), || {
            template.clone().unwrap_or(ColourSense {
                colour: String::new(),
                vision: [0.5; 3],
                touch: [true, false],
            })
        });
        for (c, n) in f.colours.iter_mut().zip(&names) {
            c.colour = n.clone();
        }
    }
    b
}

fn frame_bits(f: &SensorFrame) -> Vec<u32> {
    let mut out = bits32(&f.distance);
    for c in &f.colours {
        out.extend(bits32(&c.vision));
    }
    out.extend(bits32(&f.signals));
    out
}

proptest! {
    /// The binary layout (docs/PROTOCOL.md, "Binary tick messages") carries a batch of frames
    /// and a batch of commands bit for bit, and the decoders that read JSON read it too.
    #[test]
    fn binary_tick_messages_round_trip_bit_for_bit(f in frame_batch(), mut c in command_batch()) {
        let f = binary_shape(f);
        let refs: Vec<&SensorFrame> = f.frames.iter().collect();
        let bytes = wire::encode_frames(f.protocol_version, &f.session, &f.brain, f.tick, &refs)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let back = wire::decode_frames(&bytes).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(&back, &f);
        for (a, b) in back.frames.iter().zip(&f.frames) {
            prop_assert_eq!(frame_bits(a), frame_bits(b));
        }
        for cmd in &mut c.commands {
            cmd.protocol_version = c.protocol_version;
        }
        let bytes = wire::encode_commands(&c).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let back = decode::command_batch_layout(&bytes)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(&back, &c);
        for (a, b) in back.commands.iter().zip(&c.commands) {
            prop_assert_eq!(bits32(&[a.left, a.right]), bits32(&[b.left, b.right]));
            prop_assert_eq!(a.bias.as_deref().map(bits64), b.bias.as_deref().map(bits64));
        }
    }

    /// A binary message cut anywhere is refused naming the field it stopped in, and arbitrary
    /// bytes after either mark never panic a decoder.
    #[test]
    fn cut_or_corrupt_binary_messages_are_refused(
        f in frame_batch(), c in command_batch(), cut in any::<Index>(),
        noise in proptest::collection::vec(any::<u8>(), 0..256),
    ) {
        let f = binary_shape(f);
        let refs: Vec<&SensorFrame> = f.frames.iter().collect();
        let frames = wire::encode_frames(f.protocol_version, &f.session, &f.brain, f.tick, &refs)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let commands = wire::encode_commands(&c).map_err(|e| TestCaseError::fail(e.to_string()))?;
        for bytes in [&frames, &commands] {
            let at = 4 + cut.index(bytes.len() - 4);
            let decoded = if bytes == &frames {
                wire::decode_frames(&bytes[..at]).map(|_| ())
            } else {
                wire::decode_commands(&bytes[..at]).map(|_| ())
            };
            match decoded {
                Err(e @ DecodeError::Binary { .. }) => prop_assert!(e.field().is_some(), "{}", e),
                other => prop_assert!(false, "a cut at {} of {} gave {:?}", at, bytes.len(), other),
            }
        }
        for magic in [wire::FRAME_MAGIC, wire::COMMAND_MAGIC] {
            let mut bytes = magic.to_vec();
            bytes.extend(&noise);
            let _ = decode::frame_batch(&bytes);
            let _ = decode::command_batch(&bytes);
        }
    }
}
