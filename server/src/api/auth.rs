//! Bearer-token access to the API (`swarmstep serve --token`): every route but `/healthz` and the
//! web page's static files asks for `Authorization: Bearer TOKEN`.
//!
//! Browsers cannot set a header on an `EventSource`, so the live stream (and only it) also takes
//! the token as an `access_token` query parameter (RFC 6750 §2.3), which the web page uses; a
//! token in the query string of any other route is refused, so it does not end up in logs and
//! histories where it is not needed.
//! The comparison takes the same time whatever the first wrong byte, so the token cannot be
//! guessed byte by byte from response times.

use super::{ApiError, AppState};
use axum::extract::{Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// Routes open without a token: the health probe, and the web page's files (they hold no data;
/// the page asks for the token before it calls the API).
fn is_open(path: &str) -> bool {
    path == "/healthz" || path == "/" || path.starts_with("/web/")
}

/// The one route that takes the token in its query string: `/v1/sessions/{id}/stream`.
fn is_stream(path: &str) -> bool {
    path.strip_prefix("/v1/sessions/")
        .and_then(|rest| rest.strip_suffix("/stream"))
        .is_some_and(|id| !id.is_empty() && !id.contains('/'))
}

/// The `access_token` query parameter of a request, if it has one.
fn query_token(req: &Request) -> Option<String> {
    let query = req.uri().query()?;
    form_urlencoded(query).find_map(|(k, v)| (k == "access_token").then_some(v))
}

/// The token a request presents, from its `Authorization` header or (on the live stream) its
/// `access_token` query parameter.
fn presented(req: &Request) -> Option<String> {
    if let Some(value) = req.headers().get(header::AUTHORIZATION) {
        let value = value.to_str().ok()?;
        let (scheme, token) = value.split_once(' ')?;
        return scheme
            .eq_ignore_ascii_case("bearer")
            .then(|| token.trim().to_string());
    }
    if is_stream(req.uri().path()) {
        return query_token(req);
    }
    None
}

/// `k=v&k=v` pairs of a query string, percent-decoded.
fn form_urlencoded(query: &str) -> impl Iterator<Item = (String, String)> + '_ {
    query.split('&').filter_map(|pair| {
        let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
        Some((decode(k)?, decode(v)?))
    })
}

fn decode(s: &str) -> Option<String> {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'%' => {
                let hex = std::str::from_utf8(bytes.get(i + 1..i + 3)?).ok()?;
                out.push(u8::from_str_radix(hex, 16).ok()?);
                i += 3;
            }
            b'+' => {
                out.push(b' ');
                i += 1;
            }
            b => {
                out.push(b);
                i += 1;
            }
        }
    }
    String::from_utf8(out).ok()
}

/// The live stream's request without its `access_token` query parameter, so that its strict
/// query check never sees it. Other routes keep it, and refuse it as an unknown parameter.
fn without_token(mut req: Request) -> Request {
    if !is_stream(req.uri().path()) {
        return req;
    }
    let Some(query) = req.uri().query() else {
        return req;
    };
    let kept: Vec<&str> = query
        .split('&')
        .filter(|pair| pair.split('=').next() != Some("access_token"))
        .collect();
    let path = req.uri().path();
    let uri = if kept.is_empty() {
        path.to_string()
    } else {
        format!("{path}?{}", kept.join("&"))
    };
    if let Ok(uri) = uri.parse() {
        *req.uri_mut() = uri;
    }
    req
}

/// Equality in time that depends only on the lengths.
fn same(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The middleware: passes requests that present the server's token (or need none).
pub async fn require_token(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let Some(token) = state.token.as_deref() else {
        // A server without a token ignores one presented, also in the live stream's query
        // string: the web page always sends it there.
        return next.run(without_token(req)).await;
    };
    if is_open(req.uri().path()) {
        return next.run(req).await;
    }
    match presented(&req) {
        Some(t) if same(t.as_bytes(), token.as_bytes()) => next.run(without_token(req)).await,
        Some(_) => unauthorized("the bearer token is wrong"),
        None if query_token(&req).is_some() => unauthorized(
            "`access_token` in the query string is taken only by the live stream (GET /v1/sessions/{id}/stream, for EventSource); send `Authorization: Bearer TOKEN`",
        ),
        None => unauthorized(
            "this server needs a token: send `Authorization: Bearer TOKEN` (the token given to `swarmstep serve --token` or SWARMSTEP_TOKEN)",
        ),
    }
}

/// Document the token in the OpenAPI document: the two ways to present it, both optional (a
/// server started without `--token` asks for none), and the 401 of every route that asks for it.
pub fn document(doc: &mut utoipa::openapi::OpenApi) {
    use utoipa::openapi::security::{
        ApiKey, ApiKeyValue, HttpAuthScheme, HttpBuilder, SecurityRequirement, SecurityScheme,
    };
    let components = doc.components.get_or_insert_with(Default::default);
    components.add_security_scheme(
        "bearer",
        SecurityScheme::Http(
            HttpBuilder::new()
                .scheme(HttpAuthScheme::Bearer)
                .description(Some(
                    "The token of `swarmstep serve --token` (or SWARMSTEP_TOKEN)",
                ))
                .build(),
        ),
    );
    components.add_security_scheme(
        "access_token",
        SecurityScheme::ApiKey(ApiKey::Query(ApiKeyValue::with_description(
            "access_token",
            "The same token as a query parameter, taken only by the live stream (for EventSource, which cannot set a header)",
        ))),
    );
    let unauthorized = super::responses::error_response(
        "The server has a token and the request presents none, or a wrong one (`unauthorized`)",
    );
    for (path, item) in doc.paths.paths.iter_mut() {
        if is_open(path) {
            continue;
        }
        let ops = [
            &mut item.get,
            &mut item.put,
            &mut item.post,
            &mut item.delete,
            &mut item.patch,
        ];
        for op in ops.into_iter().flatten() {
            op.responses
                .responses
                .insert("401".into(), unauthorized.clone());
            let mut ways = vec![
                SecurityRequirement::default(),
                SecurityRequirement::new("bearer", Vec::<String>::new()),
            ];
            if is_stream(&path.replace("{id}", "s1")) {
                ways.push(SecurityRequirement::new(
                    "access_token",
                    Vec::<String>::new(),
                ));
            }
            op.security = Some(ways);
        }
    }
}

fn unauthorized(message: &str) -> Response {
    let mut res = ApiError {
        field: Some("authorization".into()),
        ..ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", message)
    }
    .into_response();
    res.headers_mut().insert(
        header::WWW_AUTHENTICATE,
        header::HeaderValue::from_static("Bearer realm=\"swarmstep\""),
    );
    res
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equality_is_exact() {
        assert!(same(b"abc", b"abc"));
        assert!(!same(b"abc", b"abd"));
        assert!(!same(b"abc", b"abcd"));
        assert!(same(b"", b""));
    }

    #[test]
    fn query_tokens_are_decoded() {
        let pairs: Vec<_> = form_urlencoded("a=1&access_token=x%2By+z&b").collect();
        assert_eq!(
            pairs,
            vec![
                ("a".into(), "1".into()),
                ("access_token".into(), "x+y z".into()),
                ("b".into(), String::new())
            ]
        );
        assert!(decode("%zz").is_none());
        assert!(decode("%4").is_none());
    }

    #[test]
    fn only_the_stream_takes_a_query_token() {
        assert!(is_stream("/v1/sessions/s1/stream"));
        assert!(!is_stream("/v1/sessions//stream"));
        assert!(!is_stream("/v1/sessions/s1/x/stream"));
        assert!(!is_stream("/v1/sessions/s1/events"));
    }

    #[test]
    fn open_routes() {
        assert!(is_open("/healthz"));
        assert!(is_open("/"));
        assert!(is_open("/web/app.js"));
        assert!(!is_open("/v1/sessions"));
        assert!(!is_open("/openapi.json"));
    }
}
