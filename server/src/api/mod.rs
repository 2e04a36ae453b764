//! The HTTP API: JSON routes under `/v1` over the session registry, the live stream, `/healthz`,
//! the OpenAPI document and the web page at `/`. [`app`] builds the router (tested without a
//! socket); the socket itself belongs to [`crate::server`].
//!
//! Every route is registered through `utoipa_axum::routes!`, so the router and the OpenAPI
//! document come from the same list and cannot drift apart.

mod auth;
pub mod error;
pub mod extract;
mod inspect;
mod limits;
mod meta;
mod presets;
pub mod responses;
mod schema;
mod sessions;
mod stream;
mod web;

pub use error::ApiError;
pub use swarmstep_proto::api::ErrorBody;
pub use web::WebSource;

use crate::hosting::{Limits, Registry};
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::{Method, Uri};
use std::sync::Arc;
use utoipa::OpenApi as _;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// What every handler can reach.
#[derive(Clone)]
pub struct AppState {
    pub registry: Arc<Registry>,
    /// Where the web page's files come from.
    pub web: WebSource,
    /// With a token, every route but `/healthz` and the page's files asks for it (`api::auth`).
    pub token: Option<Arc<str>>,
    /// The Zenoh side remote brains attach to, as it was opened (`None`: no Zenoh).
    pub zenoh: Option<Arc<swarmstep_proto::api::ZenohView>>,
    /// The server's open connections (`None`: served without [`crate::transport`], in tests).
    pub connections: Option<Arc<crate::connections::Connections>>,
}

#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "swarmstep",
        description = "Co-simulation server for swarm-robotics experiments with spiking-neural-network brains. \
                       Errors are `{\"error\": {\"code\", \"message\"}}`; see docs/API.md."
    ),
    components(schemas(ErrorBody)),
    tags(
        (name = "presets", description = "Shipped scenarios"),
        (name = "sessions", description = "Create, drive and delete sessions"),
        (name = "inspect", description = "World, robots, neurons, synapses, summary, history, events, exports"),
        (name = "stream", description = "Live server-sent events"),
        (name = "meta", description = "Health and this document"),
        (name = "web", description = "The web page (docs/WEB.md)"),
    )
)]
struct ApiDoc;

/// Every route, with its OpenAPI description.
fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(meta::healthz))
        .routes(routes!(meta::server))
        .routes(routes!(meta::openapi_json))
        .routes(routes!(meta::metrics))
        .routes(routes!(presets::list_presets))
        .routes(routes!(presets::get_preset))
        .routes(routes!(sessions::list_sessions, sessions::create_session))
        .routes(routes!(
            sessions::get_session,
            sessions::patch_session,
            sessions::delete_session
        ))
        .routes(routes!(sessions::step))
        .routes(routes!(sessions::run))
        .routes(routes!(sessions::pause))
        .routes(routes!(sessions::reset))
        .routes(routes!(sessions::list_signals, sessions::post_signal))
        .routes(routes!(sessions::get_config))
        .routes(routes!(inspect::world))
        .routes(routes!(inspect::robots))
        .routes(routes!(inspect::robot))
        .routes(routes!(inspect::neurons))
        .routes(routes!(inspect::neuron))
        .routes(routes!(inspect::synapses))
        .routes(routes!(inspect::summary))
        .routes(routes!(inspect::history))
        .routes(routes!(inspect::events))
        .routes(routes!(inspect::export_list))
        .routes(routes!(inspect::export_file))
        .routes(routes!(stream::stream))
        .routes(routes!(web::index))
        .routes(routes!(web::file))
}

/// The OpenAPI document of every route as utoipa derives it, with the token's scheme.
fn derived() -> utoipa::openapi::OpenApi {
    let mut doc = routes().into_openapi();
    auth::document(&mut doc);
    doc
}

/// The OpenAPI document of every route, made exact with the bounds of a server of these limits
/// (`GET /openapi.json`).
pub fn openapi(limits: &Limits) -> serde_json::Value {
    let mut doc = serde_json::to_value(derived()).unwrap_or_default();
    schema::exact(&mut doc, limits);
    doc
}

/// The API's router over `state`.
pub fn app(state: AppState) -> Router {
    let limits = state.registry.limits().clone();
    let queries = Arc::new(limits::QueryParams::of(&derived()));
    let doc = Arc::new(openapi(&limits));
    let (router, _) = routes().split_for_parts();
    router
        .route_layer(axum::middleware::from_fn_with_state(
            queries,
            limits::known_query,
        ))
        .fallback(no_route)
        .method_not_allowed_fallback(wrong_method)
        .layer(axum::Extension(doc))
        .layer(DefaultBodyLimit::max(limits.max_body_bytes))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::require_token,
        ))
        .layer(tower_http::timeout::RequestBodyTimeoutLayer::new(
            limits.body_timeout,
        ))
        .layer(axum::middleware::from_fn_with_state(
            limits.max_body_bytes,
            limits::upfront,
        ))
        .layer(tower_http::trace::TraceLayer::new_for_http())
        .layer(axum::middleware::from_fn(count_request))
        .with_state(state)
}

/// Count every answer by route template, method and status (`GET /metrics`).
async fn count_request(
    matched: Option<axum::extract::MatchedPath>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    let route = matched.map_or_else(|| "unmatched".to_string(), |m| m.as_str().to_string());
    let method = req.method().clone();
    let res = next.run(req).await;
    crate::metrics::global().http(&route, method.as_str(), res.status().as_u16());
    res
}

async fn no_route(method: Method, uri: Uri) -> ApiError {
    ApiError::not_found(format!(
        "no route {method} {}; GET /openapi.json lists every route",
        uri.path()
    ))
}

async fn wrong_method(method: Method, uri: Uri) -> ApiError {
    ApiError::new(
        axum::http::StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        format!(
            "{method} is not allowed on {}; GET /openapi.json lists the methods of every route",
            uri.path()
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hosting::{Limits, MAX_TICK};
    use axum::body::Body;
    use axum::http::{Request, StatusCode};
    use serde_json::json;
    use tower::ServiceExt;

    fn router() -> Router {
        app(AppState {
            registry: Arc::new(Registry::new(Limits::default(), None)),
            web: WebSource::default(),
            token: None,
            zenoh: None,
            connections: None,
        })
    }

    async fn call(req: Request<Body>) -> (StatusCode, serde_json::Value) {
        let res = router().oneshot(req).await.expect("infallible");
        let status = res.status();
        let bytes = axum::body::to_bytes(res.into_body(), 1 << 20)
            .await
            .expect("body");
        (
            status,
            serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null),
        )
    }

    #[tokio::test]
    async fn health_answers_without_a_socket() {
        let (status, body) = call(
            Request::get("/healthz")
                .body(Body::empty())
                .expect("request"),
        )
        .await;
        assert_eq!(status, StatusCode::OK);
        assert_eq!(body["status"], "ok");
        assert_eq!(body["sessions"], 0);
    }

    #[tokio::test]
    async fn framework_rejections_come_back_in_the_error_shape() {
        let post = |body: &'static str, content_type: &str| {
            Request::post("/v1/sessions")
                .header("content-type", content_type)
                .body(Body::from(body))
                .expect("request")
        };
        let cases = [
            (
                post("{\"preset\": ", "application/json"),
                StatusCode::BAD_REQUEST,
                "invalid_json",
            ),
            (
                post("{\"preset\": 3}", "application/json"),
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_field",
            ),
            (
                post("{}", "text/plain"),
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
            ),
            (
                Request::get("/v1/nothing")
                    .body(Body::empty())
                    .expect("request"),
                StatusCode::NOT_FOUND,
                "not_found",
            ),
            (
                Request::delete("/v1/presets")
                    .body(Body::empty())
                    .expect("request"),
                StatusCode::METHOD_NOT_ALLOWED,
                "method_not_allowed",
            ),
        ];
        for (req, want, code) in cases {
            let (status, body) = call(req).await;
            assert_eq!(status, want, "{body}");
            assert_eq!(body["error"]["code"], code, "{body}");
            assert!(
                body["error"]["message"]
                    .as_str()
                    .is_some_and(|m| !m.is_empty()),
                "{body}"
            );
        }
    }

    async fn get_raw(router: Router, path: &str) -> (StatusCode, String, String) {
        let res = router
            .oneshot(Request::get(path).body(Body::empty()).expect("request"))
            .await
            .expect("infallible");
        let status = res.status();
        let ty = res
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_string();
        let bytes = axum::body::to_bytes(res.into_body(), 1 << 22)
            .await
            .expect("body");
        (status, ty, String::from_utf8_lossy(&bytes).into_owned())
    }

    #[tokio::test]
    async fn the_built_in_page_is_served_at_the_root() {
        let (status, ty, body) = get_raw(router(), "/").await;
        assert_eq!(status, StatusCode::OK);
        assert!(ty.starts_with("text/html"), "{ty}");
        assert!(body.contains("web/app.js"), "{body}");
        // Every file of web-ui-static/ is built in (the page's ES modules import each other).
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../web-ui-static");
        let mut files: Vec<(String, &str)> = std::fs::read_dir(&dir)
            .expect("web-ui-static")
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter(|f| f != "index.html")
            .map(|f| {
                let want = if f.ends_with(".css") {
                    "text/css"
                } else {
                    "text/javascript"
                };
                (f, want)
            })
            .collect();
        files.sort();
        assert!(files.len() >= 3, "{files:?}");
        for (file, want) in files {
            let (status, ty, body) = get_raw(router(), &format!("/web/{file}")).await;
            assert_eq!(status, StatusCode::OK, "{file}");
            assert!(ty.starts_with(want), "{file}: {ty}");
            assert!(!body.is_empty(), "{file}");
        }
        for bad in ["/web/nothing.js", "/web/..%2FCargo.toml", "/web/.hidden"] {
            let (status, ty, body) = get_raw(router(), bad).await;
            assert_eq!(status, StatusCode::NOT_FOUND, "{bad}");
            assert!(ty.starts_with("application/json"), "{bad}: {ty}");
            assert!(body.contains("not_found"), "{bad}: {body}");
        }
    }

    #[tokio::test]
    async fn a_web_dir_overrides_the_built_in_page() {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(dir.path().join("index.html"), "<p>edited</p>").expect("write");
        std::fs::write(dir.path().join("extra.js"), "1;").expect("write");
        let with_dir = app(AppState {
            registry: Arc::new(Registry::new(Limits::default(), None)),
            web: WebSource::dir(dir.path()),
            token: None,
            zenoh: None,
            connections: None,
        });
        let (status, _, body) = get_raw(with_dir.clone(), "/").await;
        assert_eq!((status, body.as_str()), (StatusCode::OK, "<p>edited</p>"));
        // Only the page's own files: another file of the directory is not served.
        let (status, _, body) = get_raw(with_dir.clone(), "/web/extra.js").await;
        assert_eq!(status, StatusCode::NOT_FOUND, "{body}");
        let (status, _, _) = get_raw(with_dir.clone(), "/web/app.js").await;
        assert_eq!(
            status,
            StatusCode::NOT_FOUND,
            "only the directory is served"
        );
        // No symlink out of the directory, and no path in any message.
        std::os::unix::fs::symlink("/etc/hostname", dir.path().join("style.css")).expect("link");
        std::fs::create_dir(dir.path().join("plots.js")).expect("dir");
        for file in ["style.css", "plots.js"] {
            let (status, ty, body) = get_raw(with_dir.clone(), &format!("/web/{file}")).await;
            assert_eq!(status, StatusCode::NOT_FOUND, "{file}: {body}");
            assert!(ty.starts_with("application/json"), "{file}: {ty}");
            assert!(!body.contains(&*dir.path().to_string_lossy()), "{body}");
        }
        let inside = dir.path().join("real.js");
        std::fs::write(&inside, "2;").expect("write");
        std::os::unix::fs::symlink(&inside, dir.path().join("app.js")).expect("link");
        let (status, _, body) = get_raw(with_dir, "/web/app.js").await;
        assert_eq!(
            (status, body.as_str()),
            (StatusCode::OK, "2;"),
            "a link inside is fine"
        );
    }

    #[test]
    fn the_document_names_every_route_once() {
        let doc = openapi(&Limits::default());
        let paths = doc["paths"].as_object().expect("paths");
        assert!(paths.contains_key("/v1/sessions/{id}/stream"));
        assert!(paths.contains_key("/"));
        assert!(paths.contains_key("/web/{file}"));
        assert!(paths.len() >= 20);
    }

    #[test]
    fn the_document_is_exact_about_bounds_types_and_the_config() {
        let limits = Limits {
            max_step_ticks: 77,
            ..Limits::default()
        };
        let doc = openapi(&limits);
        let s = &doc["components"]["schemas"];
        let ticks = &s["StepRequest"]["properties"]["ticks"];
        assert_eq!(
            (&ticks["minimum"], &ticks["maximum"]),
            (&json!(1), &json!(77))
        );
        // u64 fields take every u64, not only the int64 range.
        let seed = &s["CreateSession"]["properties"]["seed"];
        assert_eq!(seed["maximum"], json!(u64::MAX), "{seed}");
        assert_eq!(seed["format"], "uint64", "{seed}");
        let text = doc.to_string();
        assert!(
            !text.contains("9223372036854775807"),
            "an int64 maximum is left"
        );
        let timeout = &s["RemoteOptions"]["properties"]["timeout_ms"];
        assert_eq!(
            (&timeout["minimum"], &timeout["maximum"]),
            (&json!(1), &json!(600_000))
        );
        for (schema, field) in [("RunRequest", "max_ticks"), ("SignalRequest", "at_tick")] {
            let f = &s[schema]["properties"][field];
            let max = f["maximum"].clone();
            let inner = f["oneOf"]
                .as_array()
                .and_then(|v| v.iter().find(|x| x["type"] == "integer"));
            assert!(
                max == json!(MAX_TICK) || inner.is_some_and(|x| x["maximum"] == json!(MAX_TICK)),
                "{schema}.{field}: {f}"
            );
        }
        let until = s["Until"]["oneOf"].as_array().expect("Until.oneOf");
        assert!(
            until
                .iter()
                .any(|v| v["properties"]["ticks"]["maximum"] == json!(MAX_TICK))
        );
        assert!(
            until
                .iter()
                .filter(|v| v["type"] == "object")
                .all(|v| v["additionalProperties"] == json!(false))
        );
        assert_eq!(
            s["CreateSession"]["anyOf"].as_array().map(Vec::len),
            Some(2)
        );
        assert_eq!(
            s["CreateSession"]["not"]["required"],
            json!(["preset", "config"])
        );
        let stream = &doc["paths"]["/v1/sessions/{id}/stream"]["get"]["parameters"];
        let last = stream
            .as_array()
            .and_then(|p| p.iter().find(|p| p["name"] == "Last-Event-ID"))
            .expect("Last-Event-ID");
        assert_eq!(last["schema"]["type"], "string", "{last}");
        // The config has a real schema, and its example is a config the server takes.
        let config = &s["ScenarioConfig"];
        assert!(config["properties"]["robots"].is_object(), "{config}");
        let example: swarmstep_proto::ScenarioConfig =
            serde_json::from_value(config["example"].clone()).expect("the example parses");
        swarmstep_proto::validate::validate(&example).expect("the example is valid");
    }
    /// A property's words in the document: its own description, or that of the schema it
    /// refers to through `oneOf`/`allOf`.
    fn described(p: &serde_json::Value) -> bool {
        let own = p["description"].as_str().is_some_and(|d| !d.is_empty());
        let inner = ["oneOf", "allOf"].iter().any(|k| {
            p[*k].as_array().is_some_and(|v| {
                v.iter()
                    .any(|x| x["description"].as_str().is_some_and(|d| !d.is_empty()))
            })
        });
        own || inner
    }

    #[test]
    fn a_config_needs_only_name_targets_chain_and_robots_and_the_rest_has_its_default() {
        let doc = openapi(&Limits::default());
        let s = &doc["components"]["schemas"];
        let config = &s["ScenarioConfig"];
        let mut required: Vec<&str> = config["required"]
            .as_array()
            .expect("required")
            .iter()
            .filter_map(|v| v.as_str())
            .collect();
        required.sort_unstable();
        assert_eq!(required, ["chain", "name", "robots", "targets"], "{config}");
        let props = config["properties"].as_object().expect("properties");
        assert!(props.len() > 10, "{config}");
        for (name, p) in props {
            assert!(described(p), "ScenarioConfig.{name} is not documented: {p}");
            // A nested part of the config: every field of it has its default in the document.
            let Some(r) = p["$ref"].as_str() else {
                continue;
            };
            let nested = &s[r.trim_start_matches("#/components/schemas/")];
            assert!(
                nested["required"].as_array().is_none_or(Vec::is_empty),
                "{name}: {nested}"
            );
            let fields = nested["properties"].as_object().expect("fields");
            for (field, f) in fields {
                assert!(
                    !f["default"].is_null() && described(f),
                    "{name}.{field} has no documented default: {f}"
                );
            }
        }
        // And the server takes such a config: the four, every other field its default.
        let preset = crate::presets::get("paper-sim1").expect("preset");
        let full = serde_json::to_value(&preset).expect("config");
        let mut four = serde_json::Map::new();
        for k in required {
            four.insert(k.to_string(), full[k].clone());
        }
        let parsed: swarmstep_proto::ScenarioConfig =
            serde_json::from_value(four.clone().into()).expect("the four fields alone parse");
        assert_eq!(parsed.arena, swarmstep_proto::config::Arena::default());
        assert_eq!(parsed.brain, swarmstep_proto::BrainParams::default());
        for k in ["name", "targets", "chain", "robots"] {
            let mut three = four.clone();
            three.remove(k);
            let e = serde_json::from_value::<swarmstep_proto::ScenarioConfig>(three.into())
                .expect_err(k);
            assert!(e.to_string().contains(k), "{k}: {e}");
        }
    }

    /// Every route of the document with its method, placeholders filled in.
    fn routes_of(doc: &serde_json::Value) -> Vec<(Method, String, Vec<String>)> {
        let mut out = Vec::new();
        for (path, ops) in doc["paths"].as_object().expect("paths") {
            let uri: String = path
                .split('/')
                .map(|seg| if seg.starts_with('{') { "x1" } else { seg })
                .collect::<Vec<_>>()
                .join("/");
            for (method, op) in ops.as_object().expect("operations") {
                let Ok(method) = method.to_uppercase().parse::<Method>() else {
                    continue;
                };
                let query = op["parameters"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter(|p| p["in"] == "query")
                    .filter_map(|p| p["name"].as_str().map(str::to_string))
                    .collect();
                out.push((method, uri.clone(), query));
            }
        }
        out
    }

    #[tokio::test]
    async fn the_query_check_takes_exactly_the_parameters_the_document_lists() {
        let (_, doc) = call(
            Request::get("/openapi.json")
                .body(Body::empty())
                .expect("request"),
        )
        .await;
        let routes = routes_of(&doc);
        assert!(routes.len() >= 20, "{routes:?}");
        let refused_as_unknown = |body: &serde_json::Value, name: &str| {
            body["error"]["field"] == name
                && body["error"]["message"]
                    .as_str()
                    .is_some_and(|m| m.contains("unknown parameter"))
        };
        let mut listed = 0;
        for (method, uri, query) in routes {
            let ask = |q: &str| {
                Request::builder()
                    .method(method.clone())
                    .uri(format!("{uri}?{q}"))
                    .body(Body::empty())
                    .expect("request")
            };
            for name in &query {
                listed += 1;
                let (status, body) = call(ask(&format!("{name}=1"))).await;
                assert!(
                    !refused_as_unknown(&body, name),
                    "{method} {uri}: the document lists `{name}`, the check refuses it: {status} {body}"
                );
            }
            let (status, body) = call(ask("zz_unlisted=1")).await;
            assert_eq!(status, StatusCode::BAD_REQUEST, "{method} {uri}: {body}");
            assert!(
                refused_as_unknown(&body, "zz_unlisted"),
                "{method} {uri}: {body}"
            );
        }
        assert!(listed >= 5, "the document lists query parameters");
    }
}
