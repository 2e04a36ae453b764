//! Extractors that wrap axum's own so that their rejections come back as [`ApiError`]s, in the
//! API's JSON error shape (axum's default rejections are plain text).
//!
//! *Invariant*: a body that is not JSON is 400 `invalid_json`; a JSON body of the wrong shape
//! (a wrong type, a missing, unknown or duplicate field, a number out of range) is 422
//! `invalid_field` naming the field by its path (`until.ticks`, `config.targets[0].x`). Every
//! request body is a JSON object: an array, a string, a number, `true`/`false` (or `null`, but
//! where the body is optional) is 422 naming the field `body` — serde would otherwise read
//! `[7]` as the fields of a struct in order.

use super::error::ApiError;
use axum::extract::rejection::BytesRejection;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::request::Parts;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_path_to_error::Segment;

/// A JSON body in, or a JSON body out.
#[derive(Debug, Clone, Copy, Default)]
pub struct Json<T>(pub T);

/// `application/json`, or any `application/…+json`, with or without parameters.
fn is_json(headers: &HeaderMap) -> bool {
    let Some(value) = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
    else {
        return false;
    };
    let essence = value
        .split(';')
        .next()
        .unwrap_or_default()
        .trim()
        .to_ascii_lowercase();
    essence == "application/json"
        || essence
            .strip_prefix("application/")
            .is_some_and(|sub| sub.ends_with("+json"))
}

/// A JSON path as the API names fields: `until.ticks`, `config.targets[0].x`.
fn field_of(path: &serde_path_to_error::Path) -> String {
    let mut out = String::new();
    for segment in path.iter() {
        match segment {
            Segment::Seq { index } => out.push_str(&format!("[{index}]")),
            Segment::Map { key } | Segment::Enum { variant: key } => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(key);
            }
            Segment::Unknown => {}
        }
    }
    out
}

/// The field a serde message names (`unknown field `tics``, `missing field `ticks``), for an
/// error at the top of the body.
fn named_in(message: &str) -> Option<String> {
    let start = message.find('`')? + 1;
    let len = message[start..].find('`')?;
    Some(message[start..start + len].to_string())
}

/// Whether `source` (or what caused it) is a body read that timed out.
fn timed_out(source: &(dyn std::error::Error + 'static)) -> bool {
    let mut e = Some(source);
    while let Some(err) = e {
        if err.is::<tower_http::timeout::TimeoutError>() {
            return true;
        }
        e = err.source();
    }
    false
}

fn body_error(rejection: BytesRejection) -> ApiError {
    if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
        return ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "payload_too_large",
            "request body is larger than the server's limit (swarmstep serve --max-body-bytes, 1 MiB by default); send a smaller body",
        );
    }
    if std::error::Error::source(&rejection).is_some_and(timed_out) || timed_out(&rejection) {
        return ApiError::new(
            StatusCode::REQUEST_TIMEOUT,
            "request_timeout",
            "request body: the client sent no data for longer than the server waits (swarmstep serve --body-timeout-ms)",
        );
    }
    ApiError::bad_request(format!(
        "request body could not be read: {}",
        rejection.body_text()
    ))
}

fn not_json(e: serde_json::Error) -> ApiError {
    ApiError::new(
        StatusCode::BAD_REQUEST,
        "invalid_json",
        format!("request body is not valid JSON: {e}"),
    )
}

/// What kind of JSON value `bytes` starts with, in words, unless it is an object.
fn not_an_object(bytes: &[u8]) -> Option<&'static str> {
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace())?;
    Some(match first {
        b'{' => return None,
        b'[' => "an array",
        b'"' => "a string",
        b't' | b'f' => "a boolean",
        b'n' => "null",
        _ => "a number",
    })
}

/// Whether `bytes` is the JSON `null` (and nothing else but whitespace).
fn is_null(bytes: &[u8]) -> bool {
    bytes.trim_ascii() == b"null"
}

/// `bytes` with every number that is an integer written as a float (`1050.0`, `2e3`) written
/// as that integer: JSON Schema's `integer` is any number with no fractional part, so the
/// document allows `{"ticks": 1050.0}`, and serde reads a `u64` only from digits. A float
/// field reads the integer as the same value. Strings are left as they are; a number that is
/// not an integer, or too large for 64 bits, too.
fn integral_floats(bytes: &[u8]) -> std::borrow::Cow<'_, [u8]> {
    let mut out: Option<Vec<u8>> = None;
    let mut copied = 0;
    let mut i = 0;
    let mut in_string = false;
    while i < bytes.len() {
        let b = bytes[i];
        if in_string {
            match b {
                b'\\' => i += 1,
                b'"' => in_string = false,
                _ => {}
            }
            i += 1;
            continue;
        }
        if b == b'"' {
            in_string = true;
            i += 1;
            continue;
        }
        if b == b'-' || b.is_ascii_digit() {
            let start = i;
            while i < bytes.len()
                && matches!(bytes[i], b'0'..=b'9' | b'-' | b'+' | b'.' | b'e' | b'E')
            {
                i += 1;
            }
            let token = &bytes[start..i];
            if token.iter().any(|c| matches!(c, b'.' | b'e' | b'E'))
                && let Some(int) = integer_of(token)
            {
                let o = out.get_or_insert_with(|| Vec::with_capacity(bytes.len()));
                o.extend_from_slice(&bytes[copied..start]);
                o.extend_from_slice(int.as_bytes());
                copied = i;
            }
            continue;
        }
        i += 1;
    }
    match out {
        None => std::borrow::Cow::Borrowed(bytes),
        Some(mut o) => {
            o.extend_from_slice(&bytes[copied..]);
            std::borrow::Cow::Owned(o)
        }
    }
}

/// The integer a float token stands for exactly, if it is one that fits 64 bits.
fn integer_of(token: &[u8]) -> Option<String> {
    let text = std::str::from_utf8(token).ok()?;
    let (mantissa, exp) = match text.find(['e', 'E']) {
        Some(at) => (&text[..at], text[at + 1..].parse::<i32>().ok()?),
        None => (text, 0),
    };
    let (negative, mantissa) = match mantissa.strip_prefix('-') {
        Some(m) => (true, m),
        None => (false, mantissa),
    };
    let (int, frac) = mantissa.split_once('.').unwrap_or((mantissa, ""));
    if int.is_empty() || !int.bytes().chain(frac.bytes()).all(|c| c.is_ascii_digit()) {
        return None;
    }
    // The digits, and where the decimal point stands among them.
    let digits = format!("{int}{frac}");
    let point = i64::try_from(int.len()).ok()? + i64::from(exp);
    let (whole, rest) = if point <= 0 {
        ("", digits.as_str())
    } else if point as usize >= digits.len() {
        (digits.as_str(), "")
    } else {
        digits.split_at(point as usize)
    };
    if rest.bytes().any(|c| c != b'0') {
        return None;
    }
    let zeros = (point as usize).saturating_sub(digits.len());
    if zeros > 20 {
        return None;
    }
    let whole = format!("{whole}{}", "0".repeat(zeros));
    let magnitude: u64 = if whole.is_empty() {
        0
    } else {
        whole.parse().ok()?
    };
    if negative {
        let value = i64::try_from(magnitude).ok()?;
        Some((-value).to_string())
    } else {
        Some(magnitude.to_string())
    }
}

/// Parse `bytes` as a `T`, a JSON object: 400 if it is not JSON at all, 422 naming the field
/// otherwise (`body` if it is not an object). A number with no fractional part is read as an
/// integer however it is written (`1050.0`).
pub fn parse<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    if let Some(kind) = not_an_object(bytes) {
        serde_json::from_slice::<serde::de::IgnoredAny>(bytes).map_err(not_json)?;
        return Err(ApiError::invalid(
            "body",
            format!("the request body must be a JSON object ({{…}}), not {kind}"),
        ));
    }
    if let Err(syntax) = serde_json::from_slice::<serde::de::IgnoredAny>(bytes) {
        return Err(not_json(syntax));
    }
    let bytes = &*integral_floats(bytes);
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let e = match serde_path_to_error::deserialize::<_, T>(&mut de) {
        Ok(v) => return de.end().map(|()| v).map_err(not_json),
        Err(e) => e,
    };
    if let Err(syntax) = serde_json::from_slice::<serde::de::IgnoredAny>(bytes) {
        return Err(not_json(syntax));
    }
    let inner = e.inner().to_string();
    // serde_json appends " at line L column C"; the path says where already.
    let detail = inner
        .rsplit_once(" at line ")
        .map_or(inner.as_str(), |(d, _)| d);
    let mut field = field_of(e.path());
    if field.is_empty() {
        field = named_in(detail).unwrap_or_else(|| "body".into());
    }
    let (field, message) = plain(field, detail);
    Err(ApiError::invalid(field, message))
}

/// Fields whose type serde can describe only in its own terms (an enum of objects and strings),
/// and what they take, in the API's words.
const SHAPES: &[(&str, &str)] = &[(
    "until",
    "must be an object with one key, {\"rewards\": N} (run until N rewards) or {\"ticks\": N} \
     (run to tick N) such as {\"rewards\": 40}, or the string \"division_of_labour\"",
)];

/// The field at fault and what to say about it: for a field of [`SHAPES`] whose shape is wrong
/// (not a number inside it), that field and what it takes; otherwise serde's message in plain
/// words ([`words`]).
fn plain(field: String, detail: &str) -> (String, String) {
    for (name, shape) in SHAPES {
        let inner = field
            .strip_prefix(name)
            .is_some_and(|rest| rest.is_empty() || rest.starts_with('.'));
        let about_shape = (field == *name && !detail.starts_with("missing field"))
            || detail.contains("variant")
            || detail.ends_with("expected unit")
            || detail == "expected value"
            || detail.starts_with("unknown field");
        if inner && about_shape {
            let got = got_of(detail).map_or(String::new(), |g| format!(" (got {g})"));
            return (field_root(&field, name), format!("`{name}` {shape}{got}"));
        }
    }
    let message = words(detail);
    (field, message)
}

/// `until.rewards` → `until`: the field of [`SHAPES`] itself.
fn field_root(field: &str, name: &str) -> String {
    field.get(..name.len()).unwrap_or(field).to_string()
}

/// What serde says was given (`invalid type: string "rewards", expected …` → `the string
/// "rewards"`), in plain words, when it says.
fn got_of(detail: &str) -> Option<String> {
    let rest = detail
        .strip_prefix("invalid type: ")
        .or_else(|| detail.strip_prefix("invalid value: "))?;
    let (got, _) = rest.split_once(", expected ")?;
    Some(value_words(got))
}

/// A value as serde names it (`integer `-1``, `string "x"`, `map`, `unit variant`), in words.
fn value_words(got: &str) -> String {
    let quoted = |s: &str| s.trim_matches('`').to_string();
    if let Some(n) = got
        .strip_prefix("integer ")
        .or_else(|| got.strip_prefix("floating point "))
    {
        return quoted(n);
    }
    if let Some(s) = got.strip_prefix("string ") {
        return format!("the string {s}");
    }
    match got {
        "map" => "an object".into(),
        "sequence" => "a list".into(),
        "null" => "null".into(),
        "unit variant" => "a string".into(),
        "newtype variant" | "struct variant" => "an object".into(),
        other => other.trim_matches('`').to_string(),
    }
}

/// A type as serde names it (`u64`, `a sequence`, `struct RunRequest`), in words.
fn type_words(expected: &str) -> String {
    match expected {
        "u8" | "u16" | "u32" | "u64" | "usize" => "a whole number, 0 or more".into(),
        "i8" | "i16" | "i32" | "i64" | "isize" => "a whole number".into(),
        "f32" | "f64" => "a number".into(),
        "a sequence" => "a list".into(),
        "a boolean" | "a string" => expected.into(),
        "map" | "a map" => "an object".into(),
        "newtype variant" | "struct variant" => "an object".into(),
        "unit variant" => "a string".into(),
        e if e.starts_with("struct ") => "an object".into(),
        e if e.starts_with("enum ") => "one of the values this field takes (docs/API.md)".into(),
        e => e.to_string(),
    }
}

/// serde's message in plain words: what was expected, and what came.
fn words(detail: &str) -> String {
    let unquote = |s: &str| s.replace('`', "\"");
    if let Some(rest) = detail
        .strip_prefix("invalid type: ")
        .or_else(|| detail.strip_prefix("invalid value: "))
        && let Some((got, expected)) = rest.split_once(", expected ")
    {
        return format!(
            "expected {}, got {}",
            type_words(expected),
            value_words(got)
        );
    }
    if let Some(rest) = detail.strip_prefix("unknown variant ") {
        let (got, expected) = rest.split_once(", expected ").unwrap_or((rest, ""));
        let expected = expected.strip_prefix("one of ").unwrap_or(expected);
        return format!(
            "{} is not a value this field takes ({})",
            unquote(got),
            unquote(expected)
        );
    }
    if let Some(rest) = detail.strip_prefix("unknown field ") {
        let (got, expected) = rest.split_once(", expected ").unwrap_or((rest, ""));
        let expected = expected.strip_prefix("one of ").unwrap_or(expected);
        return format!(
            "unknown field {} (this object takes {})",
            unquote(got),
            unquote(expected)
        );
    }
    if let Some(name) = detail.strip_prefix("missing field ") {
        return format!("missing field {}: it is required", unquote(name));
    }
    if let Some(name) = detail.strip_prefix("duplicate field ") {
        return format!("the field {} is given twice", unquote(name));
    }
    if let Some(rest) = detail.strip_prefix("invalid length ")
        && let Some((n, expected)) = rest.split_once(", expected ")
    {
        return format!("expected {expected}, got {n} items");
    }
    detail.to_string()
}

/// A body sent as JSON, not parsed yet.
struct JsonBytes(axum::body::Bytes);

impl JsonBytes {
    async fn read<S: Send + Sync>(req: Request, state: &S) -> Result<JsonBytes, ApiError> {
        if !is_json(req.headers()) {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
                "send the request body as JSON with the header `Content-Type: application/json`",
            ));
        }
        axum::body::Bytes::from_request(req, state)
            .await
            .map(JsonBytes)
            .map_err(body_error)
    }
}

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for Json<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        let bytes = JsonBytes::read(req, state).await?;
        parse(&bytes.0).map(Json)
    }
}

impl<T: Serialize> IntoResponse for Json<T> {
    fn into_response(self) -> Response {
        axum::Json(self.0).into_response()
    }
}

/// A JSON body that may be left out: a request without a body (no `content-length`, or 0, and
/// no `content-type`) or with the body `null` is `None`; any other body is read as [`Json`]
/// is.
#[derive(Debug, Clone, Copy, Default)]
pub struct OptionalJson<T>(pub Option<T>);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for OptionalJson<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        let headers = req.headers();
        let length = headers
            .get(axum::http::header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .map(str::trim);
        let chunked = headers.contains_key(axum::http::header::TRANSFER_ENCODING);
        let typed = headers.contains_key(axum::http::header::CONTENT_TYPE);
        if length == Some("0") || (length.is_none() && !chunked && !typed) {
            return Ok(OptionalJson(None));
        }
        let bytes = JsonBytes::read(req, state).await?;
        if is_null(&bytes.0) {
            return Ok(OptionalJson(None));
        }
        parse(&bytes.0).map(|v| OptionalJson(Some(v)))
    }
}

/// Query-string parameters.
#[derive(Debug, Clone, Copy, Default)]
pub struct Query<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for Query<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        let axum::extract::Query(value) =
            axum::extract::Query::<T>::from_request_parts(parts, state).await?;
        Ok(Query(value))
    }
}

/// Path parameters.
#[derive(Debug, Clone, Copy, Default)]
pub struct Path<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned + Send> FromRequestParts<S> for Path<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        let axum::extract::Path(value) =
            axum::extract::Path::<T>::from_request_parts(parts, state).await?;
        Ok(Path(value))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Run {
        until: crate::hosting::Until,
        max_ticks: Option<u64>,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Signal {
        value: f32,
        robots: Option<Vec<String>>,
    }

    fn refused<T: DeserializeOwned + std::fmt::Debug>(body: &str) -> ApiError {
        parse::<T>(body.as_bytes()).expect_err(body)
    }

    #[test]
    fn integers_written_as_floats_are_integers() {
        for (body, want) in [
            (r#"{"until": {"ticks": 1050.0}}"#, Some(1050)),
            (r#"{"until": {"ticks": 1.05e3}}"#, Some(1050)),
            (r#"{"until": {"ticks": 2E+1}}"#, Some(20)),
            (r#"{"until": {"ticks": 0.0}, "max_ticks": 3.000}"#, Some(0)),
            (r#"{"until": {"ticks": 1050.5}}"#, None),
            (r#"{"until": {"ticks": 1e30}}"#, None),
            (r#"{"until": {"ticks": -1.0}}"#, None),
        ] {
            let got = parse::<Run>(body.as_bytes()).ok().map(|r| match r.until {
                crate::hosting::Until::Ticks(t) => t,
                other => panic!("{other:?}"),
            });
            assert_eq!(got, want, "{body}");
        }
        // Inside strings nothing changes; floats stay floats where they are not integers.
        assert_eq!(
            &*integral_floats(br#"{"a": "1.0", "b": 2.5, "c": [3.0, -4e0], "d": "x\"5.0"}"#),
            br#"{"a": "1.0", "b": 2.5, "c": [3, -4], "d": "x\"5.0"}"#
        );
        let s = parse::<Signal>(br#"{"value": 1.0}"#).expect("signal");
        assert_eq!(s.value.to_bits(), 1.0f32.to_bits());
    }

    #[test]
    fn not_json_is_400_and_a_wrong_shape_is_422_naming_the_field() {
        for body in ["{\"until\": ", "{\"until\": \"division_of_labour\"} x", ""] {
            let e = refused::<Run>(body);
            assert_eq!(
                (e.status, e.code),
                (StatusCode::BAD_REQUEST, "invalid_json"),
                "{body}: {e}"
            );
        }
        for (body, field) in [
            (r#"{"until": {}}"#, "until"),
            (r#"{"until": null}"#, "until"),
            (r#"{"until": {"ticks": 5, "rewards": 3}}"#, "until"),
            (r#"{"until": {"ticks": -1}}"#, "until.ticks"),
            (r#"{"until": {"ticks": 1.5}}"#, "until.ticks"),
            (
                r#"{"until": "division_of_labour", "max_ticks": "x"}"#,
                "max_ticks",
            ),
            (r#"{"until": "division_of_labour", "tics": 3}"#, "tics"),
            (
                r#"{"until": "division_of_labour", "until": "division_of_labour"}"#,
                "until",
            ),
            (r#"{"max_ticks": 3}"#, "until"),
            (r#"[]"#, "body"),
            (r#"["division_of_labour"]"#, "body"),
            (r#" [7]"#, "body"),
            (r#"7"#, "body"),
            (r#""x""#, "body"),
            (r#"true"#, "body"),
            (r#"null"#, "body"),
        ] {
            let e = refused::<Run>(body);
            assert_eq!(
                (e.status, e.code),
                (StatusCode::UNPROCESSABLE_ENTITY, "invalid_field"),
                "{body}: {e}"
            );
            assert_eq!(e.field.as_deref(), Some(field), "{body}: {e}");
            assert!(e.message.starts_with(&format!("{field}: ")), "{body}: {e}");
        }
        let e = refused::<Signal>(r#"{"value": 1, "robots": ["r1", 2]}"#);
        assert_eq!(e.field.as_deref(), Some("robots[1]"), "{e}");
    }

    #[test]
    fn a_wrong_until_says_what_until_takes_in_plain_words() {
        for body in [
            r#"{"until": "rewards"}"#,
            r#"{"until": {"rewards": 2, "ticks": 5}}"#,
            r#"{"until": {}}"#,
            r#"{"until": null}"#,
            r#"{"until": 40}"#,
            r#"{"until": {"reward": 40}}"#,
            r#"{"until": "division"}"#,
            r#"{"until": {"division_of_labour": 1}}"#,
        ] {
            let e = refused::<Run>(body);
            assert_eq!(e.field.as_deref(), Some("until"), "{body}: {e}");
            assert!(
                e.message
                    .starts_with("until: `until` must be an object with one key")
                    && e.message.contains(r#"{"rewards": 40}"#)
                    && e.message.contains(r#""division_of_labour""#),
                "{body}: {}",
                e.message
            );
            for serde_word in ["variant", "expected value", "newtype", "map"] {
                assert!(!e.message.contains(serde_word), "{body}: {}", e.message);
            }
        }
        let e = refused::<Run>(r#"{"until": "rewards"}"#);
        assert!(e.message.ends_with("(got a string)"), "{}", e.message);
    }

    #[test]
    fn serde_wording_is_put_in_plain_words() {
        for (body, field, message) in [
            (
                r#"{"until": {"ticks": -1}}"#,
                "until.ticks",
                "expected a whole number, 0 or more, got -1",
            ),
            (
                r#"{"until": {"ticks": "5"}}"#,
                "until.ticks",
                r#"expected a whole number, 0 or more, got the string "5""#,
            ),
            (
                r#"{"until": "division_of_labour", "max_ticks": "x"}"#,
                "max_ticks",
                r#"expected a whole number, 0 or more, got the string "x""#,
            ),
            (
                r#"{"until": "division_of_labour", "tics": 3}"#,
                "tics",
                r#"unknown field "tics" (this object takes "until" or "max_ticks")"#,
            ),
            (
                r#"{"max_ticks": 3}"#,
                "until",
                r#"missing field "until": it is required"#,
            ),
        ] {
            let e = refused::<Run>(body);
            assert_eq!(e.field.as_deref(), Some(field), "{body}: {e}");
            assert_eq!(e.message, format!("{field}: {message}"), "{body}");
        }
        let e = refused::<Signal>(r#"{"value": "1"}"#);
        assert_eq!(
            e.message, r#"value: expected a number, got the string "1""#,
            "{e}"
        );
        let e = refused::<Signal>(r#"{"value": 1, "robots": "r1"}"#);
        assert_eq!(
            e.message, r#"robots: expected a list, got the string "r1""#,
            "{e}"
        );
    }
}
