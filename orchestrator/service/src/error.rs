//! What a failed request answers. A client error names what was wrong (the field of a spec,
//! the job that does not exist); a server error says only that it happened, and its chain goes
//! to the server's log: no stack trace, no server path, no database URL reaches the client.

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;

#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// The request is wrong: the message names the field or value.
    #[error("{0}")]
    BadRequest(String),
    #[error("{0}")]
    NotFound(String),
    #[error("this needs the token: send `Authorization: Bearer TOKEN`, or log in at /login")]
    Unauthorized,
    #[error("{0}")]
    Forbidden(String),
    #[error("{0}")]
    Conflict(String),
    /// A query that ran past its time limit.
    #[error("{0}")]
    Timeout(String),
    /// Anything else: logged here, reported as an internal error.
    #[error("internal error")]
    Internal(#[source] anyhow::Error),
}

pub type ApiResult<T> = Result<T, ApiError>;

impl From<db::DbError> for ApiError {
    fn from(e: db::DbError) -> Self {
        use db::DbError as E;
        match e {
            E::NoJob(_) | E::NoDetector(_) | E::NoExperiment(_) | E::NoFrame { .. } => {
                ApiError::NotFound(e.to_string())
            }
            E::ReadOnly(_) => ApiError::BadRequest(e.to_string()),
            E::TimeLimit(_) | E::NoAnswer(_) => ApiError::Timeout(e.to_string()),
            // The database's own refusal of a user's statement (a syntax error, say) is about
            // the request; anything else is ours.
            E::Refused(ref inner) => ApiError::BadRequest(format!("the database: {inner}")),
            other => ApiError::Internal(other.into()),
        }
    }
}

impl From<anyhow::Error> for ApiError {
    fn from(e: anyhow::Error) -> Self {
        ApiError::Internal(e)
    }
}

impl From<tokio::task::JoinError> for ApiError {
    fn from(e: tokio::task::JoinError) -> Self {
        ApiError::Internal(anyhow::anyhow!("a blocking task ended: {e}"))
    }
}

impl ApiError {
    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::BadRequest(_) => StatusCode::BAD_REQUEST,
            ApiError::NotFound(_) => StatusCode::NOT_FOUND,
            ApiError::Unauthorized => StatusCode::UNAUTHORIZED,
            ApiError::Forbidden(_) => StatusCode::FORBIDDEN,
            ApiError::Conflict(_) => StatusCode::CONFLICT,
            ApiError::Timeout(_) => StatusCode::REQUEST_TIMEOUT,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The message a client sees.
    pub fn message(&self) -> String {
        match self {
            ApiError::Internal(e) => {
                eprintln!("evovis serve: internal error: {e:#}");
                "internal error (the server's log has the details)".to_string()
            }
            other => other.to_string(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        let mut response =
            (status, Json(serde_json::json!({ "error": self.message() }))).into_response();
        if status == StatusCode::UNAUTHORIZED {
            response.headers_mut().insert(
                axum::http::header::WWW_AUTHENTICATE,
                axum::http::HeaderValue::from_static("Bearer"),
            );
        }
        response
    }
}
