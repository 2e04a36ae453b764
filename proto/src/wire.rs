//! The binary encoding of a tick's frames and commands (docs/PROTOCOL.md, "Binary tick
//! messages"): the same [`FrameBatch`] and [`CommandBatch`] as their JSON form, in fixed-width
//! little-endian fields, for brain processes that ask for it in their claim. Floats travel as
//! their bits, so a value arrives exactly as it was sent.
//!
//! These functions read and write the layout only; [`crate::decode::frame_batch`] and
//! [`crate::decode::command_batch`] read either encoding (told apart by the first bytes) and
//! then check the message's rules.

use crate::error::DecodeError;
use crate::frame::ColourSense;
use crate::remote::{CommandBatch, FrameBatch, Refused};
use crate::{MotorCommand, SensorFrame};

pub use crate::remote::TickEncoding;

/// The first four bytes of a binary batch of frames (a JSON message starts with `{` or a space).
pub const FRAME_MAGIC: [u8; 4] = *b"SSF1";
/// The first four bytes of a binary batch of commands.
pub const COMMAND_MAGIC: [u8; 4] = *b"SSC1";

/// Whether `bytes` is a binary batch of frames (else it is read as JSON).
pub fn is_binary_frames(bytes: &[u8]) -> bool {
    bytes.starts_with(&FRAME_MAGIC)
}

/// Whether `bytes` is a binary batch of commands (else it is read as JSON).
pub fn is_binary_commands(bytes: &[u8]) -> bool {
    bytes.starts_with(&COMMAND_MAGIC)
}

/// Why a batch cannot be written in the binary layout.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The layout names the colours once per batch: every frame must list the same ones.
    #[error("frames[{frame}] lists the colours {got:?}, frames[0] {first:?}")]
    Colours {
        frame: usize,
        first: Vec<String>,
        got: Vec<String>,
    },
    #[error("{field} has {len} entries, more than the layout's u32 count can hold")]
    TooLong { field: String, len: usize },
}

struct Writer(Vec<u8>);

impl Writer {
    fn u8(&mut self, x: u8) {
        self.0.push(x);
    }
    fn u32(&mut self, x: u32) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn u64(&mut self, x: u64) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn f32(&mut self, x: f32) {
        self.0.extend_from_slice(&x.to_bits().to_le_bytes());
    }
    fn f64(&mut self, x: f64) {
        self.0.extend_from_slice(&x.to_bits().to_le_bytes());
    }
    fn count(&mut self, field: impl Fn() -> String, len: usize) -> Result<(), EncodeError> {
        let n = u32::try_from(len).map_err(|_| EncodeError::TooLong {
            field: field(),
            len,
        })?;
        self.u32(n);
        Ok(())
    }
    fn str(&mut self, field: impl Fn() -> String, s: &str) -> Result<(), EncodeError> {
        self.count(field, s.len())?;
        self.0.extend_from_slice(s.as_bytes());
        Ok(())
    }
}

/// Two flags as the layout's bits: bit 0 the left, bit 1 the right.
fn bits(pair: [bool; 2]) -> u8 {
    u8::from(pair[0]) | (u8::from(pair[1]) << 1)
}

/// The bytes of a batch of `frames` for tick `tick` (docs/PROTOCOL.md, "Binary tick messages").
/// The frames carry the batch's tick and protocol version; the layout does not repeat them.
pub fn encode_frames(
    protocol_version: u32,
    session: &str,
    brain: &str,
    tick: u64,
    frames: &[&SensorFrame],
) -> Result<Vec<u8>, EncodeError> {
    let colours: Vec<&str> = frames
        .first()
        .map(|f| f.colours.iter().map(|c| c.colour.as_str()).collect())
        .unwrap_or_default();
    let per_frame = 4 + 8 + 1 + 8 + colours.len() * 13 + 4;
    let mut w = Writer(Vec::with_capacity(64 + frames.len() * (per_frame + 8)));
    w.0.extend_from_slice(&FRAME_MAGIC);
    w.u32(protocol_version);
    w.str(|| "session".into(), session)?;
    w.str(|| "brain".into(), brain)?;
    w.u64(tick);
    w.count(|| "colours".into(), colours.len())?;
    for c in &colours {
        w.str(|| "colours".into(), c)?;
    }
    w.count(|| "frames".into(), frames.len())?;
    for (i, f) in frames.iter().enumerate() {
        if f.colours.len() != colours.len()
            || f.colours.iter().zip(&colours).any(|(c, n)| c.colour != *n)
        {
            return Err(EncodeError::Colours {
                frame: i,
                first: colours.iter().map(|c| c.to_string()).collect(),
                got: f.colours.iter().map(|c| c.colour.clone()).collect(),
            });
        }
        w.str(|| format!("frames[{i}].robot"), &f.robot)?;
        w.u64(f.epoch);
        w.u8(bits(f.contact));
        w.f32(f.distance[0]);
        w.f32(f.distance[1]);
        for c in &f.colours {
            for v in c.vision {
                w.f32(v);
            }
            w.u8(bits(c.touch));
        }
        w.count(|| format!("frames[{i}].signals"), f.signals.len())?;
        for s in &f.signals {
            w.f32(*s);
        }
    }
    Ok(w.0)
}

/// The bytes of a batch of commands (docs/PROTOCOL.md, "Binary tick messages"). The commands
/// carry the batch's protocol version; the layout does not repeat it.
pub fn encode_commands(b: &CommandBatch) -> Result<Vec<u8>, EncodeError> {
    let mut w = Writer(Vec::with_capacity(64 + b.commands.len() * 64));
    w.0.extend_from_slice(&COMMAND_MAGIC);
    w.u32(b.protocol_version);
    w.str(|| "session".into(), &b.session)?;
    w.str(|| "brain".into(), &b.brain)?;
    w.u64(b.tick);
    w.count(|| "commands".into(), b.commands.len())?;
    for (i, c) in b.commands.iter().enumerate() {
        w.str(|| format!("commands[{i}].robot"), &c.robot)?;
        w.u64(c.epoch);
        w.u64(c.tick);
        w.f32(c.left);
        w.f32(c.right);
        match &c.bias {
            None => w.u8(0),
            Some(bias) => {
                w.u8(1);
                w.count(|| format!("commands[{i}].bias"), bias.len())?;
                for x in bias {
                    w.f64(*x);
                }
            }
        }
    }
    w.count(|| "refused".into(), b.refused.len())?;
    for (i, r) in b.refused.iter().enumerate() {
        w.str(|| format!("refused[{i}].robot"), &r.robot)?;
        w.u64(r.epoch);
        match r.tick {
            None => w.u8(0),
            Some(t) => {
                w.u8(1);
                w.u64(t);
            }
        }
        w.str(|| format!("refused[{i}].message"), &r.message)?;
    }
    Ok(w.0)
}

/// A cursor over a binary message; every read names the field it reads for its error.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

type Field<'f> = &'f dyn Fn() -> String;

fn bad(field: Field<'_>, message: String) -> DecodeError {
    DecodeError::Binary {
        field: field(),
        message,
    }
}

impl<'a> Reader<'a> {
    fn take(&mut self, field: Field<'_>, n: usize) -> Result<&'a [u8], DecodeError> {
        let left = self.bytes.len() - self.pos;
        if n > left {
            return Err(bad(
                field,
                format!(
                    "cut short at byte {}: {n} bytes needed, {left} left",
                    self.pos
                ),
            ));
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn array<const N: usize>(&mut self, field: Field<'_>) -> Result<[u8; N], DecodeError> {
        let s = self.take(field, N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }
    fn u8(&mut self, field: Field<'_>) -> Result<u8, DecodeError> {
        Ok(self.array::<1>(field)?[0])
    }
    fn u32(&mut self, field: Field<'_>) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.array(field)?))
    }
    fn u64(&mut self, field: Field<'_>) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.array(field)?))
    }
    fn f32(&mut self, field: Field<'_>) -> Result<f32, DecodeError> {
        Ok(f32::from_bits(self.u32(field)?))
    }
    fn f64(&mut self, field: Field<'_>) -> Result<f64, DecodeError> {
        Ok(f64::from_bits(self.u64(field)?))
    }
    /// A count of entries of at least `min` bytes each: no more than the bytes left can hold
    /// (a corrupt count is refused before anything is allocated for it).
    fn count(&mut self, field: Field<'_>, min: usize) -> Result<usize, DecodeError> {
        let n = self.u32(field)? as usize;
        let left = self.bytes.len() - self.pos;
        if n.saturating_mul(min.max(1)) > left {
            return Err(bad(
                field,
                format!(
                    "a count of {n} at byte {}, but only {left} bytes follow",
                    self.pos - 4
                ),
            ));
        }
        Ok(n)
    }
    fn str(&mut self, field: Field<'_>) -> Result<String, DecodeError> {
        let n = self.u32(field)? as usize;
        let at = self.pos;
        let left = self.bytes.len() - at;
        if n > left {
            return Err(bad(
                field,
                format!(
                    "text of {n} bytes at byte {}, but only {left} bytes follow",
                    at - 4
                ),
            ));
        }
        let s = self.take(field, n)?;
        std::str::from_utf8(s)
            .map(str::to_string)
            .map_err(|e| bad(field, format!("not UTF-8 at byte {at}: {e}")))
    }
    fn flag(&mut self, field: Field<'_>) -> Result<bool, DecodeError> {
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            x => Err(bad(
                field,
                format!("a presence byte of {x} at byte {}: 0 or 1", self.pos - 1),
            )),
        }
    }
    fn pair(&mut self, field: Field<'_>) -> Result<[bool; 2], DecodeError> {
        let x = self.u8(field)?;
        if x & !0b11 != 0 {
            return Err(bad(
                field,
                format!(
                    "bits {x:#04x} at byte {}: only bit 0 (left) and bit 1 (right) are defined",
                    self.pos - 1
                ),
            ));
        }
        Ok([x & 1 != 0, x & 2 != 0])
    }
    fn magic(&mut self, magic: [u8; 4], what: &str) -> Result<(), DecodeError> {
        if !self.bytes.starts_with(&magic) {
            return Err(bad(
                &String::new,
                format!(
                    "a binary {what} starts with {:?}",
                    String::from_utf8_lossy(&magic)
                ),
            ));
        }
        self.pos = 4;
        Ok(())
    }
    fn end(&self) -> Result<(), DecodeError> {
        match self.bytes.len() - self.pos {
            0 => Ok(()),
            n => Err(bad(
                &String::new,
                format!("{n} bytes after the message's end at byte {}", self.pos),
            )),
        }
    }
}

/// The tick of a binary batch of frames whose header (mark, version, session, brain, tick) can
/// be read, even if the rest cannot: a brain refusing a batch it cannot read answers for it.
pub fn frames_tick(bytes: &[u8]) -> Option<u64> {
    let mut r = Reader { bytes, pos: 0 };
    r.magic(FRAME_MAGIC, "batch of frames").ok()?;
    r.u32(&String::new).ok()?;
    r.str(&String::new).ok()?;
    r.str(&String::new).ok()?;
    r.u64(&String::new).ok()
}

/// Read a binary batch of frames (layout only: [`crate::decode::frame_batch`] also checks its
/// rules).
pub fn decode_frames(bytes: &[u8]) -> Result<FrameBatch, DecodeError> {
    let mut r = Reader { bytes, pos: 0 };
    r.magic(FRAME_MAGIC, "batch of frames")?;
    let protocol_version = r.u32(&|| "protocol_version".into())?;
    let session = r.str(&|| "session".into())?;
    let brain = r.str(&|| "brain".into())?;
    let tick = r.u64(&|| "tick".into())?;
    let n_colours = r.count(&|| "colours".into(), 4)?;
    let mut colours = Vec::with_capacity(n_colours);
    for c in 0..n_colours {
        colours.push(r.str(&|| format!("colours[{c}]"))?);
    }
    let frame_min = 4 + 8 + 1 + 8 + n_colours * 13 + 4;
    let n_frames = r.count(&|| "frames".into(), frame_min)?;
    let mut frames = Vec::with_capacity(n_frames);
    for i in 0..n_frames {
        let robot = r.str(&|| format!("frames[{i}].robot"))?;
        let epoch = r.u64(&|| format!("frames[{i}].epoch"))?;
        let contact = r.pair(&|| format!("frames[{i}].contact"))?;
        let distance = [
            r.f32(&|| format!("frames[{i}].distance[0]"))?,
            r.f32(&|| format!("frames[{i}].distance[1]"))?,
        ];
        let mut senses = Vec::with_capacity(n_colours);
        for (c, colour) in colours.iter().enumerate() {
            let mut vision = [0.0f32; 3];
            for (k, v) in vision.iter_mut().enumerate() {
                *v = r.f32(&|| format!("frames[{i}].colours[{c}].vision[{k}]"))?;
            }
            let touch = r.pair(&|| format!("frames[{i}].colours[{c}].touch"))?;
            senses.push(ColourSense {
                colour: colour.clone(),
                vision,
                touch,
            });
        }
        let n_signals = r.count(&|| format!("frames[{i}].signals"), 4)?;
        let mut signals = Vec::with_capacity(n_signals);
        for k in 0..n_signals {
            signals.push(r.f32(&|| format!("frames[{i}].signals[{k}]"))?);
        }
        frames.push(SensorFrame {
            protocol_version,
            tick,
            robot,
            epoch,
            contact,
            distance,
            colours: senses,
            signals,
        });
    }
    r.end()?;
    Ok(FrameBatch {
        protocol_version,
        session,
        brain,
        tick,
        frames,
    })
}

/// Read a binary batch of commands (layout only: [`crate::decode::command_batch`] also checks
/// its rules).
pub fn decode_commands(bytes: &[u8]) -> Result<CommandBatch, DecodeError> {
    let mut r = Reader { bytes, pos: 0 };
    r.magic(COMMAND_MAGIC, "batch of commands")?;
    let protocol_version = r.u32(&|| "protocol_version".into())?;
    let session = r.str(&|| "session".into())?;
    let brain = r.str(&|| "brain".into())?;
    let tick = r.u64(&|| "tick".into())?;
    let n = r.count(&|| "commands".into(), 4 + 8 + 8 + 8 + 1)?;
    let mut commands = Vec::with_capacity(n);
    for i in 0..n {
        let robot = r.str(&|| format!("commands[{i}].robot"))?;
        let epoch = r.u64(&|| format!("commands[{i}].epoch"))?;
        let ctick = r.u64(&|| format!("commands[{i}].tick"))?;
        let left = r.f32(&|| format!("commands[{i}].left"))?;
        let right = r.f32(&|| format!("commands[{i}].right"))?;
        let bias = if r.flag(&|| format!("commands[{i}].bias"))? {
            let m = r.count(&|| format!("commands[{i}].bias"), 8)?;
            let mut bias = Vec::with_capacity(m);
            for k in 0..m {
                bias.push(r.f64(&|| format!("commands[{i}].bias[{k}]"))?);
            }
            Some(bias)
        } else {
            None
        };
        commands.push(MotorCommand {
            protocol_version,
            tick: ctick,
            robot,
            epoch,
            left,
            right,
            bias,
        });
    }
    let n = r.count(&|| "refused".into(), 4 + 8 + 1 + 4)?;
    let mut refused = Vec::with_capacity(n);
    for i in 0..n {
        let robot = r.str(&|| format!("refused[{i}].robot"))?;
        let epoch = r.u64(&|| format!("refused[{i}].epoch"))?;
        let rtick = if r.flag(&|| format!("refused[{i}].tick"))? {
            Some(r.u64(&|| format!("refused[{i}].tick"))?)
        } else {
            None
        };
        let message = r.str(&|| format!("refused[{i}].message"))?;
        refused.push(Refused {
            robot,
            epoch,
            tick: rtick,
            message,
        });
    }
    r.end()?;
    Ok(CommandBatch {
        protocol_version,
        session,
        brain,
        tick,
        commands,
        refused,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PROTOCOL_VERSION;

    fn frame(robot: &str, tick: u64) -> SensorFrame {
        SensorFrame {
            protocol_version: PROTOCOL_VERSION,
            tick,
            robot: robot.into(),
            epoch: 7,
            contact: [true, false],
            distance: [0.25, f32::from_bits(1)],
            colours: ["blue", "red"]
                .iter()
                .enumerate()
                .map(|(k, c)| ColourSense {
                    colour: c.to_string(),
                    vision: [k as f32 * 0.1, -0.0, 1.0],
                    touch: [false, k == 1],
                })
                .collect(),
            signals: vec![1.0, -0.5],
        }
    }

    fn commands() -> CommandBatch {
        CommandBatch {
            protocol_version: PROTOCOL_VERSION,
            session: "s1".into(),
            brain: "5d41402abc4b2a76b9719d911017c592".into(),
            tick: 41,
            commands: vec![
                MotorCommand {
                    protocol_version: PROTOCOL_VERSION,
                    tick: 41,
                    robot: "r1".into(),
                    epoch: 3,
                    left: 0.1,
                    right: -0.0,
                    bias: Some(vec![11.6, 5e-324]),
                },
                MotorCommand {
                    bias: None,
                    robot: "r2".into(),
                    ..MotorCommand::stopped(41, "r2")
                },
            ],
            refused: vec![
                Refused {
                    robot: "r3".into(),
                    epoch: 2,
                    tick: Some(41),
                    message: "under epoch 2 — ünïcode".into(),
                },
                Refused {
                    robot: "r4".into(),
                    epoch: 0,
                    tick: None,
                    message: String::new(),
                },
            ],
        }
    }

    #[test]
    fn frames_round_trip_bit_for_bit() {
        let (a, b) = (frame("r1", 41), frame("r2", 41));
        let bytes = encode_frames(PROTOCOL_VERSION, "s1", "b", 41, &[&a, &b]).expect("encode");
        assert!(is_binary_frames(&bytes));
        let back = decode_frames(&bytes).expect("decode");
        assert_eq!((back.session.as_str(), back.brain.as_str()), ("s1", "b"));
        assert_eq!(back.tick, 41);
        assert_eq!(back.frames, vec![a.clone(), b]);
        // Bits, not values: -0 and the smallest subnormal stay what they were.
        assert_eq!(back.frames[0].distance[1].to_bits(), 1);
        assert_eq!(
            back.frames[0].colours[0].vision[1].to_bits(),
            (-0.0f32).to_bits()
        );
        let empty = encode_frames(PROTOCOL_VERSION, "s1", "b", 0, &[]).expect("encode");
        assert!(decode_frames(&empty).expect("decode").frames.is_empty());
    }

    #[test]
    fn commands_round_trip_bit_for_bit() {
        let c = commands();
        let bytes = encode_commands(&c).expect("encode");
        assert!(is_binary_commands(&bytes));
        assert_eq!(decode_commands(&bytes).expect("decode"), c);
    }

    #[test]
    fn frames_with_other_colours_are_not_written() {
        let a = frame("r1", 41);
        let mut b = frame("r2", 41);
        b.colours.reverse();
        let e = encode_frames(PROTOCOL_VERSION, "s1", "b", 41, &[&a, &b]).unwrap_err();
        assert!(matches!(e, EncodeError::Colours { frame: 1, .. }), "{e}");
    }

    /// Every cut of a message is refused naming the field it stopped in; so is a byte more.
    #[test]
    fn every_cut_and_every_extra_byte_is_refused() {
        let (a, b) = (frame("r1", 41), frame("r2", 41));
        let frames = encode_frames(PROTOCOL_VERSION, "s1", "b", 41, &[&a, &b]).expect("encode");
        let cmds = encode_commands(&commands()).expect("encode");
        for cut in 4..frames.len() {
            let e = decode_frames(&frames[..cut]).unwrap_err();
            assert!(matches!(e, DecodeError::Binary { .. }), "{e}");
            assert!(e.field().is_some(), "cut at {cut}: {e}");
        }
        for cut in 4..cmds.len() {
            let e = decode_commands(&cmds[..cut]).unwrap_err();
            assert!(e.field().is_some(), "cut at {cut}: {e}");
        }
        let e = decode_frames(&frames[..30]).unwrap_err();
        assert!(e.to_string().contains("cut short"), "{e}");
        // The header ends with the tick at byte 4 + 4 + 6 + 5 + 8 = 27.
        assert_eq!(frames_tick(&frames[..27]), Some(41));
        assert_eq!(frames_tick(&frames[..26]), None);
        assert_eq!(frames_tick(&cmds), None);
        let mut long = frames.clone();
        long.push(0);
        let e = decode_frames(&long).unwrap_err();
        assert!(
            e.to_string().contains("1 bytes after the message's end"),
            "{e}"
        );
        assert!(decode_frames(&cmds).is_err());
        assert!(decode_commands(&frames).is_err());
    }

    #[test]
    fn corrupt_counts_bits_and_text_are_refused_by_field() {
        let a = frame("r1", 41);
        let good = encode_frames(PROTOCOL_VERSION, "s1", "b", 41, &[&a]).expect("encode");
        // The layout: magic 4, version 4, "s1" 4+2, "b" 4+1, tick 8, colours 4 + (4+4) + (4+3),
        // frames 4, robot 4+2, epoch 8, then the contact bits.
        let contact = 4 + 4 + 6 + 5 + 8 + 4 + 8 + 7 + 4 + 6 + 8;
        let mut bits = good.clone();
        bits[contact] = 0b100;
        let e = decode_frames(&bits).unwrap_err();
        assert_eq!(e.field(), Some("frames[0].contact"), "{e}");
        let mut count = good.clone();
        count[contact - 8 - 6 - 4..contact - 8 - 6].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = decode_frames(&count).unwrap_err();
        assert_eq!(e.field(), Some("frames"), "{e}");
        assert!(e.to_string().contains("only"), "{e}");
        let mut text = good.clone();
        text[contact - 8 - 2] = 0xff;
        let e = decode_frames(&text).unwrap_err();
        assert_eq!(e.field(), Some("frames[0].robot"), "{e}");
        assert!(e.to_string().contains("not UTF-8"), "{e}");
        let e = decode_frames(b"{\"tick\":1}").unwrap_err();
        assert!(e.to_string().contains("SSF1"), "{e}");
    }
}
