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

use crate::remote::{
    BrainSetup, Claim, ClaimReply, CommandBatch, DigestBatch, FrameBatch, LeaseAnswer, LeaseQuery,
    Rejection, SnapshotReply, is_brain_id,
};
use crate::validate::{err, finite, in_range, name};
use crate::{BrainSnapshot, ConfigError, MotorCommand, PROTOCOL_VERSION, ScenarioConfig};
use crate::{SensorFrame, SignalRecord};
use serde::de::DeserializeOwned;
use serde_json::error::Category;

pub use crate::error::DecodeError;

/// Parse one JSON document into `T`, keeping the path of the value at fault. Trailing bytes
/// other than whitespace are refused.
pub fn json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    // Most messages are well-formed: parse them without tracking the path (a tick's batch of
    // frames runs through here), and parse again with it only to name the field at fault.
    if let Ok(value) = serde_json::from_slice(bytes) {
        return Ok(value);
    }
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

/// The index of the first name that repeats an earlier one. A set, not a scan of the names
/// before each: a brain's batch can hold hundreds of robots, and this runs every tick.
fn first_repeat<'a>(names: impl Iterator<Item = &'a str>) -> Option<usize> {
    let mut seen = std::collections::HashSet::new();
    names
        .enumerate()
        .find_map(|(i, n)| (!seen.insert(n)).then_some(i))
}

/// A list of robot ids: each well-formed, none twice.
pub fn robot_list(field: &str, robots: &[String]) -> Result<(), ConfigError> {
    let repeat = first_repeat(robots.iter().map(String::as_str));
    for (i, r) in robots.iter().enumerate() {
        name(|| format!("{field}[{i}]"), r, "robot id")?;
        if repeat == Some(i) {
            return Err(err(
                format!("{field}[{i}]"),
                format!("robot {r:?} is listed twice"),
            ));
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
        in_range(|| format!("distance[{i}]"), d, 0.0, 1.0, "[0, 1]")?;
    }
    for (k, c) in f.colours.iter().enumerate() {
        name(|| format!("colours[{k}].colour"), &c.colour, "colour")?;
        if f.colours[..k].iter().any(|o| o.colour == c.colour) {
            return Err(err(
                format!("colours[{k}].colour"),
                format!("colour {:?} appears twice in the frame", c.colour),
            ));
        }
        for (j, &v) in c.vision.iter().enumerate() {
            in_range(
                || format!("colours[{k}].vision[{j}]"),
                v,
                0.0,
                1.0,
                "[0, 1]",
            )?;
        }
    }
    for (i, &s) in f.signals.iter().enumerate() {
        in_range(|| format!("signals[{i}]"), s, -1.0, 1.0, "[-1, 1]")?;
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

/// The rules of a brain setup: a well-formed robot name, at least two unique colours, valid
/// brain parameters.
pub fn check_brain_setup(s: &BrainSetup) -> Result<(), ConfigError> {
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

/// A session id as it may appear in a key expression.
fn session_id(field: &str, s: &str) -> Result<(), ConfigError> {
    if s.is_empty() || s.contains(['/', '*', '?', '$', '#']) {
        return Err(err(field, format!("{s:?} is not a session id")));
    }
    Ok(())
}

/// The rules of a claim: this protocol version, a session id, a brain id, and either `all` or a
/// non-empty list of unique, well-formed robot ids.
pub fn check_claim(c: &Claim) -> Result<(), ConfigError> {
    version(c.protocol_version)?;
    session_id("session", &c.session)?;
    if !is_brain_id(&c.brain) {
        return Err(err(
            "brain",
            format!("{:?} is not a brain id (32 lowercase hex digits)", c.brain),
        ));
    }
    if !crate::lease::is_key_share(&c.key_share) {
        return Err(err(
            "key_share",
            format!(
                "{:?} is not an X25519 key share (64 lowercase hex digits; protocol version 4, docs/PROTOCOL.md \"Lease keys\")",
                c.key_share
            ),
        ));
    }
    match (c.all, c.robots.is_empty()) {
        (true, false) => {
            return Err(err(
                "robots",
                "give either `all: true` or a list of robots, not both",
            ));
        }
        (false, true) => {
            return Err(err(
                "robots",
                "name at least one robot, or claim them all with `all: true`",
            ));
        }
        _ => {}
    }
    robot_list("robots", &c.robots)
}

/// A brain's claim, as the server receives it.
pub fn claim(bytes: &[u8]) -> Result<Claim, DecodeError> {
    let c: Claim = json(bytes)?;
    check_claim(&c)?;
    Ok(c)
}

/// The rules of a claim's reply: this protocol version, and every setup valid.
pub fn check_claim_reply(r: &ClaimReply) -> Result<(), ConfigError> {
    version(r.protocol_version)?;
    if let Some(k) = r
        .key_share
        .as_deref()
        .filter(|k| !crate::lease::is_key_share(k))
    {
        return Err(err(
            "key_share",
            format!("{k:?} is not an X25519 key share (64 lowercase hex digits)"),
        ));
    }
    for (i, s) in r.setups.iter().enumerate() {
        check_brain_setup(s).map_err(|e| err(format!("setups[{i}].{}", e.field), e.message))?;
    }
    Ok(())
}

/// The server's answer to a claim, as a brain receives it.
pub fn claim_reply(bytes: &[u8]) -> Result<ClaimReply, DecodeError> {
    let r: ClaimReply = json(bytes)?;
    check_claim_reply(&r)?;
    Ok(r)
}

/// The rules of a lease query: this protocol version, unique robots, valid setups.
pub fn check_lease_query(q: &LeaseQuery) -> Result<(), ConfigError> {
    version(q.protocol_version)?;
    let repeat = first_repeat(q.leases.iter().map(|l| l.robot.as_str()));
    for (i, l) in q.leases.iter().enumerate() {
        name(|| format!("leases[{i}].robot"), &l.robot, "robot id")?;
        if repeat == Some(i) {
            return Err(err(
                format!("leases[{i}].robot"),
                format!("robot {:?} appears twice", l.robot),
            ));
        }
        if let Some(s) = &l.setup {
            check_brain_setup(s)
                .map_err(|e| err(format!("leases[{i}].setup.{}", e.field), e.message))?;
        }
    }
    Ok(())
}

/// The server's lease query, as a brain receives it.
pub fn lease_query(bytes: &[u8]) -> Result<LeaseQuery, DecodeError> {
    let q: LeaseQuery = json(bytes)?;
    check_lease_query(&q)?;
    Ok(q)
}

/// The rules of a batch of frames: this protocol version, every frame valid and for the batch's
/// tick, no robot twice.
pub fn check_frame_batch(b: &FrameBatch) -> Result<(), ConfigError> {
    version(b.protocol_version)?;
    let repeat = first_repeat(b.frames.iter().map(|f| f.robot.as_str()));
    for (i, f) in b.frames.iter().enumerate() {
        check_sensor_frame(f).map_err(|e| err(format!("frames[{i}].{}", e.field), e.message))?;
        if f.tick != b.tick {
            return Err(err(
                format!("frames[{i}].tick"),
                format!("is {}, the batch is tick {}'s", f.tick, b.tick),
            ));
        }
        if repeat == Some(i) {
            return Err(err(
                format!("frames[{i}].robot"),
                format!("robot {:?} appears twice", f.robot),
            ));
        }
    }
    Ok(())
}

/// A tick query's frames, as a brain receives them: JSON, or binary ([`crate::wire`]) if the
/// bytes start with its mark.
pub fn frame_batch(bytes: &[u8]) -> Result<FrameBatch, DecodeError> {
    let b: FrameBatch = if crate::wire::is_binary_frames(bytes) {
        crate::wire::decode_frames(bytes)?
    } else {
        json(bytes)?
    };
    check_frame_batch(&b)?;
    Ok(b)
}

/// The stateless rules of a brain's reply to a batch of frames: this protocol version, every
/// command of this version with finite wheels, no robot twice. Whether each command answers its
/// frame (robot, tick, epoch, one bias per colour) is for the receiver, which holds the frames.
pub fn check_command_batch(b: &CommandBatch) -> Result<(), ConfigError> {
    version(b.protocol_version)?;
    let repeat = first_repeat(b.commands.iter().map(|c| c.robot.as_str()));
    for (i, c) in b.commands.iter().enumerate() {
        let at = |f: &str| format!("commands[{i}].{f}");
        version(c.protocol_version).map_err(|e| err(at("protocol_version"), e.message))?;
        name(|| at("robot"), &c.robot, "robot id")?;
        finite(|| at("left"), c.left)?;
        finite(|| at("right"), c.right)?;
        if repeat == Some(i) {
            return Err(err(
                at("robot"),
                format!("robot {:?} appears twice", c.robot),
            ));
        }
    }
    for (i, r) in b.refused.iter().enumerate() {
        name(|| format!("refused[{i}].robot"), &r.robot, "robot id")?;
    }
    Ok(())
}

/// A brain's reply to a tick query: JSON, or binary ([`crate::wire`]) if the bytes start with
/// its mark.
pub fn command_batch(bytes: &[u8]) -> Result<CommandBatch, DecodeError> {
    let b = command_batch_layout(bytes)?;
    check_command_batch(&b)?;
    Ok(b)
}

/// A brain's reply to a tick query, read in either encoding but not checked: the server judges
/// each command against the frame it answers instead, so that one bad command refuses only its
/// robot.
pub fn command_batch_layout(bytes: &[u8]) -> Result<CommandBatch, DecodeError> {
    if crate::wire::is_binary_commands(bytes) {
        crate::wire::decode_commands(bytes)
    } else {
        json(bytes)
    }
}

/// Whether `d` is a SHA-256 as 64 lowercase hex digits.
pub fn is_digest(d: &str) -> bool {
    d.len() == 64
        && d.bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// The rules of a brain's digests: this protocol version, each digest a SHA-256 in lowercase
/// hex, no robot twice.
pub fn check_digest_batch(b: &DigestBatch) -> Result<(), ConfigError> {
    version(b.protocol_version)?;
    let repeat = first_repeat(b.digests.iter().map(|d| d.robot.as_str()));
    for (i, d) in b.digests.iter().enumerate() {
        name(|| format!("digests[{i}].robot"), &d.robot, "robot id")?;
        if !is_digest(&d.digest) {
            return Err(err(
                format!("digests[{i}].digest"),
                "must be a SHA-256 as 64 lowercase hex digits",
            ));
        }
        if repeat == Some(i) {
            return Err(err(
                format!("digests[{i}].robot"),
                format!("robot {:?} appears twice", d.robot),
            ));
        }
    }
    Ok(())
}

/// A brain's answer to `?what=digest`.
pub fn digest_batch(bytes: &[u8]) -> Result<DigestBatch, DecodeError> {
    let b: DigestBatch = json(bytes)?;
    check_digest_batch(&b)?;
    Ok(b)
}

/// A brain's answer to `?what=snapshot;robot=R`: this protocol version, a snapshot with one bias
/// per colour, or a refusal.
pub fn snapshot_reply(bytes: &[u8]) -> Result<SnapshotReply, DecodeError> {
    let r: SnapshotReply = json(bytes)?;
    version(r.protocol_version)?;
    match (&r.snapshot, &r.refused) {
        (Some(s), None) => {
            check_brain_snapshot(s).map_err(|e| err(format!("snapshot.{}", e.field), e.message))?
        }
        (None, Some(_)) => {}
        _ => {
            return Err(err(
                "snapshot",
                "give either a snapshot or a refusal, not both or neither",
            )
            .into());
        }
    }
    Ok(r)
}

/// The server's word that it refused replies of a brain: this protocol version, robot ids.
pub fn rejection(bytes: &[u8]) -> Result<Rejection, DecodeError> {
    let r: Rejection = json(bytes)?;
    version(r.protocol_version)?;
    for (i, x) in r.rejected.iter().enumerate() {
        name(|| format!("rejected[{i}].robot"), &x.robot, "robot id")?;
    }
    Ok(r)
}

/// A brain's answer to a lease query: this protocol version (whether it answers the query is for
/// the receiver).
pub fn lease_answer(bytes: &[u8]) -> Result<LeaseAnswer, DecodeError> {
    let a: LeaseAnswer = json(bytes)?;
    version(a.protocol_version)?;
    robot_list("robots", &a.robots)?;
    Ok(a)
}

/// The rules of a brain snapshot: one finite bias per colour.
pub fn check_brain_snapshot(s: &BrainSnapshot) -> Result<(), ConfigError> {
    if s.bias.len() != s.colours.len() {
        return Err(err(
            "bias",
            format!(
                "{} values for {} colours: one bias per colour",
                s.bias.len(),
                s.colours.len()
            ),
        ));
    }
    Ok(())
}

/// A brain snapshot (the `snapshot` of a brain's answer to `?what=snapshot`).
pub fn brain_snapshot(bytes: &[u8]) -> Result<BrainSnapshot, DecodeError> {
    let s: BrainSnapshot = json(bytes)?;
    check_brain_snapshot(&s)?;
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
            epoch: 1,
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
    fn claims_setups_leases_snapshots() {
        let brain = "5d41402abc4b2a76b9719d911017c592".to_string();
        let claim_of = |robots: &[&str], all: bool| Claim {
            protocol_version: PROTOCOL_VERSION,
            session: "s1".into(),
            brain: brain.clone(),
            robots: robots.iter().map(|r| r.to_string()).collect(),
            all,
            take_over: false,
            tick_encoding: crate::wire::TickEncoding::Binary,
            key_share: "8520f0098930a754748b7ddcb43ef75a0dbf3a0d26381af4eba4a98eaa9b4e6a".into(),
        };
        let c = claim_of(&["r1", "r2"], false);
        assert_eq!(claim(&bytes(&c)), Ok(c.clone()));
        assert_eq!(claim(&bytes(&claim_of(&[], true))).map(|c| c.all), Ok(true));
        assert_eq!(field_of(claim(&bytes(&claim_of(&[], false)))), "robots");
        assert_eq!(field_of(claim(&bytes(&claim_of(&["r1"], true)))), "robots");
        assert_eq!(
            field_of(claim(&bytes(&claim_of(&["r1", "r1"], false)))),
            "robots[1]"
        );
        let mut bad = c.clone();
        bad.brain = "R1".into();
        assert_eq!(field_of(claim(&bytes(&bad))), "brain");
        let mut bad = c.clone();
        bad.session = "s/1".into();
        assert_eq!(field_of(claim(&bytes(&bad))), "session");
        for share in ["", "8520F009", &"ab".repeat(33)] {
            let mut bad = c.clone();
            bad.key_share = share.into();
            assert_eq!(field_of(claim(&bytes(&bad))), "key_share");
        }
        // A version 3 claim has no key share (the server names the versions before it decodes).
        let old = claim(
            br#"{"protocol_version": 3, "session": "s1", "brain": "5d41402abc4b2a76b9719d911017c592", "robots": ["r1"]}"#,
        )
        .unwrap_err();
        assert!(old.to_string().contains("key_share"), "{old}");
        let mut bad = c;
        bad.protocol_version = 2;
        assert_eq!(field_of(claim(&bytes(&bad))), "protocol_version");
        // A typo of a field is refused, by name.
        assert_eq!(
            field_of(claim(
                br#"{"protocol_version": 3, "session": "s1", "brain": "x", "robot": ["r1"]}"#
            )),
            "robot"
        );

        let setup = BrainSetup {
            robot: "r1".into(),
            index: 0,
            seed: 7,
            colours: vec!["blue".into(), "red".into()],
            brain: crate::BrainParams::default(),
            tick: 0,
        };
        let reply = ClaimReply {
            protocol_version: PROTOCOL_VERSION,
            session: "s1".into(),
            brain: brain.clone(),
            setups: vec![setup.clone()],
            refused: None,
            tick_encoding: crate::wire::TickEncoding::Json,
            key_share: Some(
                "de9edb7d7b7dc1b4d35b61c2ece435373f8343c85b78674dadfc7e146f882b4f".into(),
            ),
        };
        assert_eq!(claim_reply(&bytes(&reply)), Ok(reply.clone()));
        let mut r = reply.clone();
        r.key_share = Some("not a share".into());
        assert_eq!(field_of(claim_reply(&bytes(&r))), "key_share");
        let mut r = reply.clone();
        r.setups[0].colours.pop();
        assert_eq!(field_of(claim_reply(&bytes(&r))), "setups[0].colours");
        let mut r = reply;
        r.setups[0].brain.dt_ms = 5.0;
        assert_eq!(field_of(claim_reply(&bytes(&r))), "setups[0].brain.dt_ms");

        let lease = |robot: &str| crate::remote::Lease {
            robot: robot.into(),
            epoch: 2,
            setup: Some(setup.clone()),
        };
        let q = LeaseQuery {
            protocol_version: PROTOCOL_VERSION,
            session: "s1".into(),
            brain: brain.clone(),
            challenge: "ab".repeat(16),
            reason: "reset".into(),
            leases: vec![lease("r1"), lease("r2")],
        };
        assert_eq!(lease_query(&bytes(&q)), Ok(q.clone()));
        let mut dup = q.clone();
        dup.leases[1].robot = "r1".into();
        assert_eq!(field_of(lease_query(&bytes(&dup))), "leases[1].robot");

        let b = FrameBatch {
            protocol_version: PROTOCOL_VERSION,
            session: "s1".into(),
            brain,
            tick: 42,
            frames: vec![frame()],
        };
        assert_eq!(frame_batch(&bytes(&b)), Ok(b.clone()));
        let mut other = b.clone();
        other.frames[0].tick = 41;
        assert_eq!(field_of(frame_batch(&bytes(&other))), "frames[0].tick");
        let mut two = b.clone();
        two.frames.push(frame());
        assert_eq!(field_of(frame_batch(&bytes(&two))), "frames[1].robot");
        let mut bad = b;
        bad.frames[0].distance[0] = 2.0;
        assert_eq!(field_of(frame_batch(&bytes(&bad))), "frames[0].distance[0]");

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

    #[test]
    fn a_command_batch_names_the_command_at_fault() {
        let cmd = |robot: &str| MotorCommand {
            protocol_version: PROTOCOL_VERSION,
            tick: 7,
            robot: robot.into(),
            epoch: 1,
            left: 0.1,
            right: 0.2,
            bias: None,
        };
        let batch = |robots: &[&str]| CommandBatch {
            protocol_version: PROTOCOL_VERSION,
            session: "s".into(),
            brain: "b".into(),
            tick: 7,
            commands: robots.iter().map(|r| cmd(r)).collect(),
            refused: Vec::new(),
        };
        let ok = batch(&["r1", "r2", "r3"]);
        assert_eq!(command_batch(&bytes(&ok)), Ok(ok.clone()));
        // The first repeat is named, by its own index, whatever follows it.
        let two = batch(&["r1", "r2", "r1", "r2"]);
        assert_eq!(field_of(command_batch(&bytes(&two))), "commands[2].robot");
        // A bad name before the repeat is what is named.
        let named = batch(&["r1", "r 2", "r1"]);
        assert_eq!(field_of(command_batch(&bytes(&named))), "commands[1].robot");
        let mut wheel = batch(&["r1", "r2"]);
        wheel.commands[1].right = f32::NAN;
        // NaN is not JSON: serde writes null, which the parser refuses at its path.
        assert_eq!(field_of(command_batch(&bytes(&wheel))), "commands[1].right");
        let mut inf = batch(&["r1", "r2"]);
        inf.commands[1].left = f32::INFINITY;
        assert!(check_command_batch(&inf).is_err_and(|e| e.field == "commands[1].left"));
    }
}
