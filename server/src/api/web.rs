//! The web page: `GET /` and its files under `GET /web/{file}`, built into the binary from
//! `web-ui-static/` (so `swarmstep serve` works from any directory), or read from a directory at
//! every request with `--web-dir DIR`, so the page can be edited and reloaded without a rebuild.

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extract::Path;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use std::path::PathBuf;
use std::sync::Arc;

/// The page's files, as built into the binary: (name, contents).
const EMBEDDED: &[(&str, &str)] = &[
    (
        "index.html",
        include_str!("../../../web-ui-static/index.html"),
    ),
    ("app.js", include_str!("../../../web-ui-static/app.js")),
    ("state.js", include_str!("../../../web-ui-static/state.js")),
    ("http.js", include_str!("../../../web-ui-static/http.js")),
    (
        "stream.js",
        include_str!("../../../web-ui-static/stream.js"),
    ),
    (
        "controls.js",
        include_str!("../../../web-ui-static/controls.js"),
    ),
    ("arena.js", include_str!("../../../web-ui-static/arena.js")),
    (
        "figures.js",
        include_str!("../../../web-ui-static/figures.js"),
    ),
    (
        "inspector.js",
        include_str!("../../../web-ui-static/inspector.js"),
    ),
    (
        "panels.js",
        include_str!("../../../web-ui-static/panels.js"),
    ),
    ("plots.js", include_str!("../../../web-ui-static/plots.js")),
    (
        "style.css",
        include_str!("../../../web-ui-static/style.css"),
    ),
];

/// Where the page's files come from.
#[derive(Debug, Clone, Default)]
pub enum WebSource {
    /// The copy built into the binary.
    #[default]
    Embedded,
    /// Files read from this directory at every request (`--web-dir`).
    Dir(Arc<PathBuf>),
}

impl WebSource {
    /// Serve from `dir` instead of the built-in copy.
    pub fn dir(dir: impl Into<PathBuf>) -> WebSource {
        WebSource::Dir(Arc::new(dir.into()))
    }

    async fn load(&self, file: &str) -> Result<Vec<u8>, ApiError> {
        let missing = || {
            ApiError::not_found(format!(
                "the web page has no file {file:?}; it has {:?}",
                EMBEDDED.iter().map(|(n, _)| *n).collect::<Vec<_>>()
            ))
        };
        // One plain file name: nothing above or beside the page's directory can be named.
        let plain = !file.is_empty()
            && !file.starts_with('.')
            && file
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_'));
        if !plain {
            return Err(missing());
        }
        match self {
            WebSource::Embedded => EMBEDDED
                .iter()
                .find(|(n, _)| *n == file)
                .map(|(_, body)| body.as_bytes().to_vec())
                .ok_or_else(missing),
            WebSource::Dir(dir) => match tokio::fs::read(dir.join(file)).await {
                Ok(bytes) => Ok(bytes),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(missing()),
                Err(e) => Err(ApiError::internal(format!(
                    "cannot read {} from the --web-dir: {e}",
                    dir.join(file).display()
                ))),
            },
        }
    }
}

fn content_type(file: &str) -> &'static str {
    match file.rsplit_once('.').map(|(_, ext)| ext) {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        Some("svg") => "image/svg+xml",
        Some("png") => "image/png",
        Some("json") => "application/json",
        _ => "application/octet-stream",
    }
}

async fn serve(app: &AppState, file: &str) -> Result<Response, ApiError> {
    let body = app.web.load(file).await?;
    Ok((
        [
            (header::CONTENT_TYPE, content_type(file)),
            // The page is small; always revalidating means an upgraded server is seen at once.
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response())
}

/// The web page: sessions, the arena live, controls, the paper's figures, a neuron inspector.
#[utoipa::path(
    get,
    path = "/",
    tag = "web",
    responses(
        (status = 200, description = "The web page (docs/WEB.md)", content_type = "text/html", body = String),
        (status = 404, description = "`--web-dir` has no `index.html` (`not_found`)", body = ErrorBody),
        (status = 500, description = "`--web-dir` cannot be read (`internal`)", body = ErrorBody),
    )
)]
pub async fn index(State(app): State<AppState>) -> Result<Response, ApiError> {
    serve(&app, "index.html").await
}

/// A file of the web page (script, style sheet).
#[utoipa::path(
    get,
    path = "/web/{file}",
    tag = "web",
    params(("file" = String, Path, description = "File name, e.g. `app.js`")),
    responses(
        (status = 200, description = "The file, typed by its extension",
            content(
                (String = "text/javascript"),
                (String = "text/css"),
                (String = "text/html"),
                (String = "image/svg+xml"),
                (String = "image/png"),
                (Object = "application/json"),
                (String = "application/octet-stream"),
            )
        ),
        (status = 400, description = "The file name is not valid UTF-8 (`bad_request`)", body = ErrorBody),
        (status = 404, description = "The page has no such file (`not_found`)", body = ErrorBody),
        (status = 500, description = "`--web-dir` cannot be read (`internal`)", body = ErrorBody),
    )
)]
pub async fn file(
    State(app): State<AppState>,
    Path(file): Path<String>,
) -> Result<Response, ApiError> {
    serve(&app, &file).await
}
