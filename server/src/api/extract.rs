//! Extractors that wrap axum's own so that their rejections come back as [`ApiError`]s, in the
//! API's JSON error shape (STACK.md: axum's default rejections are plain text).
//!
//! *Invariant*: a body that is not JSON is 400 `invalid_json`; a JSON body of the wrong shape
//! (a wrong type, a missing, unknown or duplicate field, a number out of range) is 422
//! `invalid_field` naming the field by its path (`until.ticks`, `config.targets[0].x`).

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

/// Parse `bytes` as a `T`: 400 if it is not JSON at all, 422 naming the field otherwise.
pub fn parse<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let not_json = |e: serde_json::Error| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            "invalid_json",
            format!("request body is not valid JSON: {e}"),
        )
    };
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

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for Json<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        if !is_json(req.headers()) {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
                "send the request body as JSON with the header `Content-Type: application/json`",
            ));
        }
        let bytes = axum::body::Bytes::from_request(req, state)
            .await
            .map_err(body_error)?;
        parse(&bytes).map(Json)
    }
}

impl<T: Serialize> IntoResponse for Json<T> {
    fn into_response(self) -> Response {
        axum::Json(self.0).into_response()
    }
}

/// A JSON body that may be left out: a request without a body (no `content-length`, or 0, and
/// no `content-type`) is `None`; any other body is read as [`Json`] is.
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
        let Json(value) = Json::<T>::from_request(req, state).await?;
        Ok(OptionalJson(Some(value)))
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
