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
mod meta;
mod presets;
mod sessions;
mod stream;
pub mod types;
mod web;

pub use error::{ApiError, ErrorBody};
pub use web::WebSource;

use crate::hosting::Registry;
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
    pub zenoh: Option<Arc<types::ZenohView>>,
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

/// The OpenAPI document of every route.
pub fn openapi() -> utoipa::openapi::OpenApi {
    let mut doc = routes().into_openapi();
    auth::document(&mut doc);
    doc
}

/// The API's router over `state`.
pub fn app(state: AppState) -> Router {
    let limit = state.registry.limits().max_body_bytes;
    let (router, _) = routes().split_for_parts();
    router
        .fallback(no_route)
        .method_not_allowed_fallback(wrong_method)
        .layer(DefaultBodyLimit::max(limit))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::require_token,
        ))
        .layer(tower_http::trace::TraceLayer::new_for_http())
        .with_state(state)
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
    use crate::hosting::Limits;
    use axum::body::Body;
    use axum::http::{Request, StatusCode};
    use tower::ServiceExt;

    fn router() -> Router {
        app(AppState {
            registry: Arc::new(Registry::new(Limits::default(), None)),
            web: WebSource::default(),
            token: None,
            zenoh: None,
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
        });
        let (status, _, body) = get_raw(with_dir.clone(), "/").await;
        assert_eq!((status, body.as_str()), (StatusCode::OK, "<p>edited</p>"));
        let (status, ty, _) = get_raw(with_dir.clone(), "/web/extra.js").await;
        assert_eq!(status, StatusCode::OK);
        assert!(ty.starts_with("text/javascript"), "{ty}");
        let (status, _, _) = get_raw(with_dir, "/web/app.js").await;
        assert_eq!(
            status,
            StatusCode::NOT_FOUND,
            "only the directory is served"
        );
    }

    #[test]
    fn the_document_names_every_route_once() {
        let doc = openapi();
        assert!(doc.paths.paths.contains_key("/v1/sessions/{id}/stream"));
        assert!(doc.paths.paths.contains_key("/"));
        assert!(doc.paths.paths.contains_key("/web/{file}"));
        assert!(doc.paths.paths.len() >= 20);
    }
}
