//! The two errors every check of the crate returns: [`ConfigError`] (a rule of a config or of a
//! message's values broken, with the JSON path of the field) and [`DecodeError`] (a network
//! message refused, with the field at fault). A leaf: every other module may use it.

/// A config rule that was broken: `field` is a JSON path such as `targets[2].x`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ConfigError {
    pub field: String,
    pub message: String,
}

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
    /// A binary tick message ([`crate::wire`]) that breaks its layout: cut short, a count larger
    /// than the bytes that follow, undefined bits, text that is not UTF-8, bytes after its end.
    /// `field` is the field being read there (empty: the message as a whole).
    #[error("not a valid binary message{}: {message}", at(field))]
    Binary { field: String, message: String },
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
            | DecodeError::Invalid { field, .. }
            | DecodeError::Binary { field, .. } => Some(field.as_str()).filter(|f| !f.is_empty()),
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
