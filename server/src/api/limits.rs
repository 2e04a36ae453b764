//! Checks every request meets before a route sees it: a declared body over `--max-body-bytes`
//! is refused at once (413, not read), a URL over [`MAX_URI_BYTES`] gets 414, and a query
//! parameter the route does not document gets 400 — on every route, with the parameters taken
//! from the OpenAPI document, so the two cannot drift apart.

use super::error::ApiError;
use axum::extract::{MatchedPath, Request, State};
use axum::http::{Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

/// The longest URL (path and query) the server takes.
pub const MAX_URI_BYTES: usize = 8 * 1024;

/// Refuse what can be refused from the request's head alone.
pub async fn upfront(State(max_body): State<usize>, req: Request, next: Next) -> Response {
    let uri_len = req.uri().path_and_query().map_or(0, |pq| pq.as_str().len());
    if uri_len > MAX_URI_BYTES {
        return ApiError::new(
            StatusCode::URI_TOO_LONG,
            "uri_too_long",
            format!(
                "the URL is {uri_len} bytes, more than the {MAX_URI_BYTES} the server takes; send the data in a JSON body"
            ),
        )
        .into_response();
    }
    let declared = req
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    if let Some(n) = declared
        && n > max_body as u64
    {
        let mut res = ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "payload_too_large",
            format!(
                "the request declares a body of {n} bytes, more than the server's limit of {max_body} (swarmstep serve --max-body-bytes); send a smaller body"
            ),
        )
        .into_response();
        // The body is not read: the connection cannot be used for another request.
        res.headers_mut().insert(
            header::CONNECTION,
            header::HeaderValue::from_static("close"),
        );
        return res;
    }
    next.run(req).await
}

/// The query parameters each route documents, by method and path template.
#[derive(Debug, Default)]
pub struct QueryParams(BTreeMap<(String, String), BTreeSet<String>>);

impl QueryParams {
    pub fn of(doc: &utoipa::openapi::OpenApi) -> QueryParams {
        use utoipa::openapi::path::ParameterIn;
        let mut map = BTreeMap::new();
        for (path, item) in &doc.paths.paths {
            let ops = [
                ("GET", &item.get),
                ("PUT", &item.put),
                ("POST", &item.post),
                ("DELETE", &item.delete),
                ("PATCH", &item.patch),
            ];
            for (method, op) in ops {
                let Some(op) = op else { continue };
                let names = op
                    .parameters
                    .iter()
                    .flatten()
                    .filter(|p| matches!(p.parameter_in, ParameterIn::Query))
                    .map(|p| p.name.clone())
                    .collect();
                map.insert((method.to_string(), path.clone()), names);
            }
        }
        QueryParams(map)
    }

    fn allowed(&self, method: &Method, path: &str) -> Option<&BTreeSet<String>> {
        // HEAD is answered by the GET route.
        let method = if method == Method::HEAD {
            "GET"
        } else {
            method.as_str()
        };
        self.0.get(&(method.to_string(), path.to_string()))
    }
}

/// Refuse a query parameter the matched route does not document (400 `bad_request`).
pub async fn known_query(
    State(params): State<Arc<QueryParams>>,
    matched: Option<MatchedPath>,
    req: Request,
    next: Next,
) -> Response {
    if let (Some(query), Some(route)) = (req.uri().query(), &matched) {
        let allowed = params
            .allowed(req.method(), route.as_str())
            .cloned()
            .unwrap_or_default();
        for pair in query.split('&') {
            let name = pair.split_once('=').map_or(pair, |(k, _)| k);
            if name.is_empty() || allowed.contains(name) {
                continue;
            }
            let takes = if allowed.is_empty() {
                "takes no query parameters".to_string()
            } else {
                format!(
                    "takes only {}",
                    allowed
                        .iter()
                        .map(|n| format!("`{n}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            };
            let hint = if name == "access_token" {
                "; the token goes in the header `Authorization: Bearer TOKEN` (only the live stream also takes it as `access_token`)"
            } else {
                ""
            };
            let mut e = ApiError::bad_request(format!(
                "query string: unknown parameter {name:?}: {} {} {takes}{hint}",
                req.method(),
                route.as_str()
            ));
            e.field = Some(name.to_string());
            return e.into_response();
        }
    }
    next.run(req).await
}
