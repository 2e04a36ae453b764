//! The one decoding entry point per message that crosses the network: bytes in, a typed value
//! that passed every stateless rule out, or a [`DecodeError`] that names the field at fault.
//!
//! Each function parses JSON with the path of the value being read kept, so that a wrong type or
//! an unknown field is reported as `colours[1].vision[2]: invalid type ...`, then checks the
//! rules of the message. Values outside their documented range are refused, never clamped. What
//! depends on state (whether a robot exists in a session, whether a tick is in the past) is left
//! to the receiver.
//!
//! The server decodes motor commands, state digests and brain snapshots here; a brain decodes
//! its setup and its sensor frames here.

use crate::remote::{BrainSetup, StateDigest};
use crate::validate::{err, finite, in_range, name};
use crate::{BrainSnapshot, ConfigError, MotorCommand, PROTOCOL_VERSION, ScenarioConfig};
use crate::{SensorFrame, SignalRecord};
use serde::de::DeserializeOwned;
use serde_json::error::Category;

/// Why a message was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// Not JSON, or cut short: the position where it broke is in `message`, and `field` is the
    /// path of the value being read there (empty: none yet).
    #[error("not valid JSON{}: {message}", at(field))]
    Syntax { field: String, message: String },
    /// JSON of the wrong shape: a missing or unknown field, or a value of the wrong type.
    /// `field` is the path of the value at fault (empty: the message as a whole).
    #[error("{}{message}", prefix(field))]
    Shape { field: String, message: String },
    /// Well-formed, but a value breaks a rule of the message.
    #[error("{}{message}", prefix(field))]
    Invalid { field: String, message: String },
}

fn at(field: &str) -> String {
    if field.is_empty() {
        String::new()
    } else {
        format!(" at {field}")
    }
}

fn prefix(field: &str) -> String {
    if field.is_empty() {
        String::new()
    } else {
        format!("{field}: ")
    }
}

impl DecodeError {
    /// The path of the field at fault, if the error has one.
    pub fn field(&self) -> Option<&str> {
        match self {
            DecodeError::Syntax { field, .. }
            | DecodeError::Shape { field, .. }
            | DecodeError::Invalid { field, .. } => Some(field.as_str()).filter(|f| !f.is_empty()),
        }
    }
}

impl From<ConfigError> for DecodeError {
    fn from(e: ConfigError) -> DecodeError {
        DecodeError::Invalid {
            field: e.field,
            message: e.message,
        }
    }
}

/// Parse one JSON document into `T`, keeping the path of the value at fault. Trailing bytes
/// other than whitespace are refused.
pub fn json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let field = if path == "." { String::new() } else { path };
        let inner = e.into_inner();
        let message = inner.to_string();
        match inner.classify() {
            Category::Data => DecodeError::Shape { field, message },
            // A value of the wrong kind for an enum is reported by the parser as a syntax error:
            // the path still names the field.
            Category::Syntax | Category::Eof | Category::Io => {
                DecodeError::Syntax { field, message }
            }
        }
    })?;
    de.end().map_err(|e| DecodeError::Syntax {
        field: String::new(),
        message: e.to_string(),
    })?;
    Ok(value)
}

fn version(found: u32) -> Result<(), ConfigError> {
    if found == PROTOCOL_VERSION {
        Ok(())
    } else {
        Err(err(
            "protocol_version",
            format!("is {found}, this side speaks {PROTOCOL_VERSION}: run matching versions"),
        ))
    }
}

/// A scenario config: parsed, then every rule of [`crate::validate`].
pub fn scenario_config(bytes: &[u8]) -> Result<ScenarioConfig, DecodeError> {
    let config: ScenarioConfig = json(bytes)?;
    crate::validate(&config)?;
    Ok(config)
}

/// A signal as it is logged: `value` finite in [−1, 1], robot ids well-formed and not repeated.
pub fn check_signal(s: &SignalRecord) -> Result<(), ConfigError> {
    if !s.value.is_finite() || !(-1.0..=1.0).contains(&s.value) {
        return Err(err(
            "value",
            format!(
                "must be a number in [-1, 1] (1 = reward, -1 = punishment), got {}",
                s.value
            ),
        ));
    }
    robot_list("robots", &s.robots)
}

/// A list of robot ids: each well-formed, none twice.
pub fn robot_list(field: &str, robots: &[String]) -> Result<(), ConfigError> {
    for (i, r) in robots.iter().enumerate() {
        let f = format!("{field}[{i}]");
        name(&f, r, "robot id")?;
        if robots[..i].contains(r) {
            return Err(err(f, format!("robot {r:?} is listed twice")));
        }
    }
    Ok(())
}

/// A signal log (`swarmstep run --signals FILE`): every signal checked, in tick order.
pub fn signal_log(bytes: &[u8]) -> Result<Vec<SignalRecord>, DecodeError> {
    let log: Vec<SignalRecord> = json(bytes)?;
    for (i, s) in log.iter().enumerate() {
        check_signal(s).map_err(|e| err(format!("[{i}].{}", e.field), e.message))?;
        if i > 0 && log[i - 1].tick > s.tick {
            return Err(err(
                format!("[{i}].tick"),
                format!(
                    "{} comes after tick {}: list the signals in tick order",
                    s.tick,
                    log[i - 1].tick
                ),
            )
            .into());
        }
    }
    Ok(log)
}

/// The stateless rules of a sensor frame: this protocol version, a well-formed robot id,
/// proximities and sector fills finite in [0, 1], colour names well-formed and unique, signals
/// finite in [−1, 1].
pub fn check_sensor_frame(f: &SensorFrame) -> Result<(), ConfigError> {
    version(f.protocol_version)?;
    name("robot", &f.robot, "robot id")?;
    for (i, &d) in f.distance.iter().enumerate() {
        in_range(&format!("distance[{i}]"), d, 0.0, 1.0, "[0, 1]")?;
    }
    for (k, c) in f.colours.iter().enumerate() {
        name(&format!("colours[{k}].colour"), &c.colour, "colour")?;
        if f.colours[..k].iter().any(|o| o.colour == c.colour) {
            return Err(err(
                format!("colours[{k}].colour"),
                format!("colour {:?} appears twice in the frame", c.colour),
            ));
        }
        for (j, &v) in c.vision.iter().enumerate() {
            in_range(&format!("colours[{k}].vision[{j}]"), v, 0.0, 1.0, "[0, 1]")?;
        }
    }
    for (i, &s) in f.signals.iter().enumerate() {
        in_range(&format!("signals[{i}]"), s, -1.0, 1.0, "[-1, 1]")?;
    }
    Ok(())
}

/// A sensor frame, as a brain receives it on its tick key.
pub fn sensor_frame(bytes: &[u8]) -> Result<SensorFrame, DecodeError> {
    let frame: SensorFrame = json(bytes)?;
    check_sensor_frame(&frame)?;
    Ok(frame)
}

/// The rules of a brain's reply to `frame`: this protocol version, the frame's robot and tick,
/// finite wheel speeds, and, when given, one finite bias per colour of the frame.
pub fn check_motor_reply(frame: &SensorFrame, cmd: &MotorCommand) -> Result<(), ConfigError> {
    version(cmd.protocol_version)?;
    if cmd.robot != frame.robot {
        return Err(err(
            "robot",
            format!(
                "the command is for robot {:?}, the frame was robot {:?}'s",
                cmd.robot, frame.robot
            ),
        ));
    }
    if cmd.tick != frame.tick {
        return Err(err(
            "tick",
            format!(
                "the command is for tick {}, the frame was tick {}'s: answer the frame you got",
                cmd.tick, frame.tick
            ),
        ));
    }
    finite("left", cmd.left)?;
    finite("right", cmd.right)?;
    if let Some(bias) = &cmd.bias {
        if bias.len() != frame.colours.len() {
            return Err(err(
                "bias",
                format!(
                    "{} values for {} colours: send one bias per colour of the frame, in its order, or none",
                    bias.len(),
                    frame.colours.len()
                ),
            ));
        }
        if let Some(k) = bias.iter().position(|b| !b.is_finite()) {
            return Err(err(
                format!("bias[{k}]"),
                format!("must be a finite number, got {}", bias[k]),
            ));
        }
    }
    Ok(())
}

/// A brain's reply to `frame` (the server side of the tick handshake).
pub fn motor_reply(frame: &SensorFrame, bytes: &[u8]) -> Result<MotorCommand, DecodeError> {
    let cmd: MotorCommand = json(bytes)?;
    check_motor_reply(frame, &cmd)?;
    Ok(cmd)
}

/// The rules of a brain setup: this protocol version, well-formed session and robot names, at
/// least two unique colours, valid brain parameters.
pub fn check_brain_setup(s: &BrainSetup) -> Result<(), ConfigError> {
    version(s.protocol_version)?;
    if s.session.is_empty() || s.session.contains(['/', '*', '?', '$', '#']) {
        return Err(err(
            "session",
            format!("{:?} is not a session id", s.session),
        ));
    }
    name("robot", &s.robot, "robot id")?;
    if s.colours.len() < 2 {
        return Err(err("colours", "a session has at least two colours"));
    }
    for (k, c) in s.colours.iter().enumerate() {
        name(&format!("colours[{k}]"), c, "colour")?;
        if s.colours[..k].contains(c) {
            return Err(err(
                format!("colours[{k}]"),
                format!("colour {c:?} appears twice"),
            ));
        }
    }
    s.brain.validate()
}

/// The setup the server gives a brain.
pub fn brain_setup(bytes: &[u8]) -> Result<BrainSetup, DecodeError> {
    let setup: BrainSetup = json(bytes)?;
    check_brain_setup(&setup)?;
    Ok(setup)
}

/// A brain's answer to `?what=digest` from the brain of `robot`: this protocol version, that
/// robot, and a SHA-256 in lowercase hex.
pub fn state_digest(robot: &str, bytes: &[u8]) -> Result<StateDigest, DecodeError> {
    let d: StateDigest = json(bytes)?;
    version(d.protocol_version)?;
    if d.robot != robot {
        return Err(err(
            "robot",
            format!(
                "the digest is robot {:?}'s, the query asked {robot:?}'s",
                d.robot
            ),
        )
        .into());
    }
    if d.digest.len() != 64
        || !d
            .digest
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    {
        return Err(err("digest", "must be a SHA-256 as 64 lowercase hex digits").into());
    }
    Ok(d)
}

/// A brain's answer to `?what=snapshot`: one bias per colour.
pub fn brain_snapshot(bytes: &[u8]) -> Result<BrainSnapshot, DecodeError> {
    let s: BrainSnapshot = json(bytes)?;
    if s.bias.len() != s.colours.len() {
        return Err(err(
            "bias",
            format!(
                "{} values for {} colours: one bias per colour",
                s.bias.len(),
                s.colours.len()
            ),
        )
        .into());
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ColourSense;

    fn frame() -> SensorFrame {
        SensorFrame {
            protocol_version: PROTOCOL_VERSION,
            tick: 42,
            robot: "r1".into(),
            contact: [false, true],
            distance: [0.0, 0.31],
            colours: vec![
                ColourSense {
                    colour: "blue".into(),
                    vision: [0.0, 0.12, 0.0],
                    touch: [false, false],
                },
                ColourSense {
                    colour: "green".into(),
                    vision: [0.0, 0.0, 1.0],
                    touch: [true, false],
                },
            ],
            signals: vec![1.0, -0.5],
        }
    }

    fn bytes(v: &impl serde::Serialize) -> Vec<u8> {
        serde_json::to_vec(v).expect("serialise")
    }

    fn field_of<T: std::fmt::Debug>(r: Result<T, DecodeError>) -> String {
        r.expect_err("must be refused")
            .field()
            .unwrap_or_default()
            .to_string()
    }

    #[test]
    fn json_errors_name_the_path() {
        let e = json::<SensorFrame>(br#"{"protocol_version": 2, "tick": "x"}"#).unwrap_err();
        assert_eq!(e.field(), Some("tick"), "{e}");
        let text = r#"{"protocol_version":2,"tick":1,"robot":"r1","contact":[false,false],
            "distance":[0,0],"colours":[{"colour":"b","vision":[0,0,"no"],"touch":[false,false]}]}"#;
        let e = json::<SensorFrame>(text.as_bytes()).unwrap_err();
        assert_eq!(e.field(), Some("colours[0].vision[2]"), "{e}");
        assert!(
            e.to_string()
                .starts_with("colours[0].vision[2]: invalid type")
        );
        assert!(matches!(
            json::<SensorFrame>(b"{\"tick\": 1"),
            Err(DecodeError::Syntax { .. })
        ));
        assert!(matches!(
            json::<SignalRecord>(b"{\"tick\": 1, \"value\": 1} x"),
            Err(DecodeError::Syntax { .. })
        ));
        // A typo of `robots` is refused, not read as "every robot".
        let e = signal_log(br#"[{"tick": 3, "value": -1, "robot": ["r1"]}]"#).unwrap_err();
        assert!(e.to_string().contains("unknown field `robot`"), "{e}");
        assert_eq!(e.field(), Some("[0].robot"), "{e}");
        let e = json::<SignalRecord>(b"{\"value\": 1}").unwrap_err();
        assert_eq!(e.field(), None);
        assert!(e.to_string().contains("missing field `tick`"), "{e}");
    }

    #[test]
    fn frames() {
        let f = frame();
        assert_eq!(sensor_frame(&bytes(&f)), Ok(f.clone()));
        type Edit = fn(&mut SensorFrame);
        let cases: [(&str, Edit); 8] = [
            ("protocol_version", |f| f.protocol_version += 1),
            ("robot", |f| f.robot = "r 1".into()),
            ("distance[1]", |f| f.distance[1] = 1.5),
            ("distance[0]", |f| f.distance[0] = f32::INFINITY),
            ("colours[1].vision[2]", |f| f.colours[1].vision[2] = -0.1),
            ("colours[1].colour", |f| f.colours[1].colour = "blue".into()),
            ("signals[1]", |f| f.signals[1] = -2.0),
            ("signals[0]", |f| f.signals[0] = f32::NEG_INFINITY),
        ];
        for (field, edit) in cases {
            let mut g = frame();
            edit(&mut g);
            assert_eq!(
                check_sensor_frame(&g).map_err(|e| e.field),
                Err(field.into())
            );
        }
        // JSON has no infinity, but 1e39 overflows an f32 to it.
        let text = String::from_utf8(bytes(&f))
            .unwrap()
            .replace("0.31", "1e39");
        assert_eq!(field_of(sensor_frame(text.as_bytes())), "distance[1]");
    }

    #[test]
    fn motor_replies() {
        let f = frame();
        let ok = MotorCommand {
            bias: Some(vec![20.0, 14.5]),
            ..MotorCommand::stopped(42, "r1")
        };
        assert_eq!(motor_reply(&f, &bytes(&ok)), Ok(ok.clone()));
        let none = MotorCommand::stopped(42, "r1");
        assert_eq!(motor_reply(&f, &bytes(&none)), Ok(none));
        type Edit = fn(&mut MotorCommand);
        let cases: [(&str, Edit); 7] = [
            ("protocol_version", |c| c.protocol_version = 0),
            ("robot", |c| c.robot = "r2".into()),
            ("tick", |c| c.tick = 41),
            ("left", |c| c.left = f32::NAN),
            ("right", |c| c.right = f32::INFINITY),
            ("bias", |c| c.bias = Some(vec![1.0, 2.0, 3.0])),
            ("bias", |c| c.bias = Some(Vec::new())),
        ];
        for (field, edit) in cases {
            let mut c = ok.clone();
            edit(&mut c);
            assert_eq!(
                check_motor_reply(&f, &c).map_err(|e| e.field),
                Err(field.into())
            );
        }
        let mut c = ok.clone();
        c.bias = Some(vec![1.0, f64::NAN]);
        assert_eq!(
            check_motor_reply(&f, &c).map_err(|e| e.field),
            Err("bias[1]".into())
        );
        let text = String::from_utf8(bytes(&ok))
            .unwrap()
            .replace("20.0", "1e400");
        assert!(matches!(
            motor_reply(&f, text.as_bytes()),
            Err(DecodeError::Syntax { .. })
        ));
        assert_eq!(
            field_of(motor_reply(&f, b"{\"protocol_version\": -1}")),
            "protocol_version"
        );
    }

    #[test]
    fn setups_digests_snapshots() {
        let setup = BrainSetup {
            protocol_version: PROTOCOL_VERSION,
            session: "s1".into(),
            robot: "r1".into(),
            index: 0,
            seed: 7,
            colours: vec!["blue".into(), "red".into()],
            brain: crate::BrainParams::default(),
            tick: 0,
        };
        assert_eq!(brain_setup(&bytes(&setup)), Ok(setup.clone()));
        let mut s = setup.clone();
        s.colours.pop();
        assert_eq!(field_of(brain_setup(&bytes(&s))), "colours");
        let mut s = setup.clone();
        s.brain.dt_ms = 5.0;
        assert_eq!(field_of(brain_setup(&bytes(&s))), "brain.dt_ms");
        let mut s = setup;
        s.session = "s/1".into();
        assert_eq!(field_of(brain_setup(&bytes(&s))), "session");

        let d = StateDigest {
            protocol_version: PROTOCOL_VERSION,
            robot: "r1".into(),
            tick: Some(3),
            digest: "ab".repeat(32),
        };
        assert_eq!(state_digest("r1", &bytes(&d)), Ok(d.clone()));
        assert_eq!(field_of(state_digest("r2", &bytes(&d))), "robot");
        let mut e = d.clone();
        e.digest = "AB".repeat(32);
        assert_eq!(field_of(state_digest("r1", &bytes(&e))), "digest");

        let snap = BrainSnapshot {
            tick: None,
            colours: vec!["blue".into()],
            bias: vec![20.0],
            neurons: Vec::new(),
            synapses: Vec::new(),
        };
        assert_eq!(brain_snapshot(&bytes(&snap)), Ok(snap.clone()));
        let mut s = snap;
        s.bias.push(1.0);
        assert_eq!(field_of(brain_snapshot(&bytes(&s))), "bias");
    }

    #[test]
    fn signals_and_logs() {
        let log = br#"[{"tick": 3, "value": 1}, {"tick": 5, "value": -0.5, "robots": ["r2"]}]"#;
        assert_eq!(signal_log(log).map(|l| l.len()), Ok(2));
        let bad = br#"[{"tick": 3, "value": 1}, {"tick": 5, "value": 1.5}]"#;
        assert_eq!(field_of(signal_log(bad)), "[1].value");
        let twice = br#"[{"tick": 3, "value": 1, "robots": ["r1", "r1"]}]"#;
        assert_eq!(field_of(signal_log(twice)), "[0].robots[1]");
        let order = br#"[{"tick": 5, "value": 1}, {"tick": 3, "value": 1}]"#;
        assert_eq!(field_of(signal_log(order)), "[1].tick");
    }

    #[test]
    fn configs() {
        let c = br#"{"name": "t", "targets": [{"colour": "blue", "x": 1, "y": 1},
            {"colour": "red", "x": 2, "y": 1}], "chain": ["blue", "red"],
            "robots": [{"id": "r1", "x": 0.5, "y": 0.5}]}"#;
        assert!(scenario_config(c).is_ok());
        let far = String::from_utf8(c.to_vec())
            .unwrap()
            .replace("\"x\": 2", "\"x\": 9");
        assert_eq!(field_of(scenario_config(far.as_bytes())), "targets[1].x");
        let extra = String::from_utf8(c.to_vec())
            .unwrap()
            .replace("\"x\": 0.5", "\"x\": 0.5, \"z\": 1");
        let e = scenario_config(extra.as_bytes()).unwrap_err();
        assert_eq!(e.field(), Some("robots[0].z"), "{e}");
        assert!(e.to_string().contains("unknown field `z`"), "{e}");
    }
}
