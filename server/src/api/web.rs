//! The web page: `GET /` and its files under `GET /web/{file}`, built into the binary from
//! `web-ui-static/` (so `swarmstep serve` works from any directory), or read from a directory at
//! every request with `--web-dir DIR`, so the page can be edited and reloaded without a rebuild.
//!
//! *Invariant*: only the page's own files are served, by name; from a `--web-dir`, only a
//! regular file whose real path is inside the directory (no symlink out of it) and that has no
//! other name (no hard link, which could be a file from anywhere), and no error names a path.

use super::AppState;
use super::error::ApiError;
use super::extract::Path;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use std::path::PathBuf;
use std::sync::Arc;
use swarmstep_proto::api::ErrorBody;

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
    (
        "sessions.js",
        include_str!("../../../web-ui-static/sessions.js"),
    ),
    (
        "selectors.js",
        include_str!("../../../web-ui-static/selectors.js"),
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
        // Only the page's own files, by name: nothing else in (or beside) a --web-dir is served.
        if !EMBEDDED.iter().any(|(n, _)| *n == file) {
            return Err(missing());
        }
        match self {
            WebSource::Embedded => EMBEDDED
                .iter()
                .find(|(n, _)| *n == file)
                .map(|(_, body)| body.as_bytes().to_vec())
                .ok_or_else(missing),
            WebSource::Dir(dir) => {
                let dir = dir.clone();
                let name = file.to_string();
                let read = tokio::task::spawn_blocking(move || read_inside(&dir, &name))
                    .await
                    .map_err(|e| ApiError::internal(format!("reading the --web-dir: {e}")))?;
                match read {
                    Ok(Inside::File(bytes)) => Ok(bytes),
                    Ok(Inside::Missing) => Err(missing()),
                    Ok(Inside::Refused(why)) => {
                        tracing::warn!(file, "not serving {file} from the --web-dir: {why}");
                        Err(ApiError::not_found(format!(
                            "the web page's {file} is not served from the --web-dir: {why}"
                        )))
                    }
                    // No path in the message: a client has no business knowing the server's.
                    Err(e) => Err(ApiError::internal(format!(
                        "cannot read {file} from the --web-dir: {}",
                        e.kind()
                    ))),
                }
            }
        }
    }
}

/// What a `--web-dir` holds under a name.
enum Inside {
    File(Vec<u8>),
    /// No such file there (missing, or a directory).
    Missing,
    /// A file that is not served, and why (without a path).
    Refused(&'static str),
}

/// `dir/name` if it is a regular file inside `dir` once every symlink is resolved, with one
/// link only; checked on the file opened, so that what is read is what was checked.
fn read_inside(dir: &std::path::Path, name: &str) -> std::io::Result<Inside> {
    use std::io::Read;
    use std::os::unix::fs::MetadataExt;
    let root = dir.canonicalize()?;
    let path = match root.join(name).canonicalize() {
        Ok(p) => p,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Inside::Missing),
        Err(e) => return Err(e),
    };
    if !path.starts_with(&root) {
        return Ok(Inside::Refused(
            "its real path (symlinks resolved) is not inside the --web-dir",
        ));
    }
    let mut file = match std::fs::File::open(&path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Inside::Missing),
        Err(e) => return Err(e),
    };
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Ok(Inside::Missing);
    }
    if meta.nlink() > 1 {
        return Ok(Inside::Refused(
            "it is a hard link (a file with more than one name), which may be any file of the machine",
        ));
    }
    let mut bytes = Vec::new();
    file.read_to_end(&mut bytes)?;
    Ok(Inside::File(bytes))
}

fn content_type(file: &str) -> &'static str {
    match file.rsplit_once('.').map(|(_, ext)| ext) {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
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
            )
        ),
        (status = 400, description = "The file name is not valid UTF-8 (`bad_request`)", body = ErrorBody),
        (status = 404, description = "The page has no such file: it serves only its own (`not_found`)", body = ErrorBody),
        (status = 500, description = "`--web-dir` cannot be read (`internal`)", body = ErrorBody),
    )
)]
pub async fn file(
    State(app): State<AppState>,
    Path(file): Path<String>,
) -> Result<Response, ApiError> {
    serve(&app, &file).await
}
