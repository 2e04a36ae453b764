//! The one error type of the HTTP API: every failure, including the framework's own rejections,
//! becomes `{"error": {"code", "message"}}` with the right status.

use crate::hosting::HostError;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use swarmstep_proto::api::{ErrorBody, ErrorDetail};

/// An API error: a status, a stable machine-readable code, and a message that says what to fix.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
    /// The request field at fault, when there is one.
    pub field: Option<String>,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> ApiError {
        ApiError {
            status,
            code,
            message: message.into(),
            field: None,
        }
    }
    pub fn bad_request(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::BAD_REQUEST, "bad_request", message)
    }
    pub fn not_found(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::NOT_FOUND, "not_found", message)
    }
    /// 422 for a field that parsed but makes no sense; the message starts with the field name.
    pub fn invalid(field: impl Into<String>, message: impl std::fmt::Display) -> ApiError {
        let field = field.into();
        ApiError {
            status: StatusCode::UNPROCESSABLE_ENTITY,
            code: "invalid_field",
            message: format!("{field}: {message}"),
            field: Some(field),
        }
    }
    pub fn internal(message: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", message)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = ErrorBody {
            error: ErrorDetail {
                code: self.code.to_string(),
                message: self.message,
                field: self.field,
            },
        };
        let mut res = (self.status, axum::Json(body)).into_response();
        if self.code == "busy" {
            // The session answers once its tick in flight (or its restore) is done.
            res.headers_mut().insert(
                axum::http::header::RETRY_AFTER,
                axum::http::HeaderValue::from(BUSY_RETRY_AFTER_SECONDS),
            );
        }
        res
    }
}

/// The `Retry-After` of a `busy` answer, in seconds.
pub const BUSY_RETRY_AFTER_SECONDS: u32 = 1;

impl From<HostError> for ApiError {
    fn from(e: HostError) -> ApiError {
        let message = e.to_string();
        match e {
            HostError::NoSession(_) => ApiError::not_found(message),
            HostError::WrongState(_) => ApiError::new(StatusCode::CONFLICT, "wrong_state", message),
            HostError::Invalid { field, message } => ApiError::invalid(field, message),
            HostError::TooManySessions(_) => {
                ApiError::new(StatusCode::TOO_MANY_REQUESTS, "too_many_sessions", message)
            }
            HostError::TooLarge { field, .. } => ApiError {
                field: Some(field),
                ..ApiError::new(StatusCode::PAYLOAD_TOO_LARGE, "too_large", message)
            },
            HostError::Limit(_) => ApiError::new(StatusCode::TOO_MANY_REQUESTS, "limit", message),
            HostError::Busy(_) => ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "busy", message),
            HostError::NotDurable(_) => {
                ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "not_durable", message)
            }
            HostError::ShuttingDown => {
                ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "shutting_down", message)
            }
            HostError::SessionFailed(_) => {
                ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "session_failed", message)
            }
            HostError::Internal(_) => ApiError::internal(message),
        }
    }
}

impl From<QueryRejection> for ApiError {
    fn from(rejection: QueryRejection) -> ApiError {
        let text = rejection.body_text();
        let detail = text
            .strip_prefix("Failed to deserialize query string: ")
            .unwrap_or(&text);
        ApiError::bad_request(format!("query string: {detail}"))
    }
}

impl From<PathRejection> for ApiError {
    fn from(rejection: PathRejection) -> ApiError {
        ApiError::bad_request(format!("path: {}", rejection.body_text()))
    }
}
