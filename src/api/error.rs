//! The API's error type: JSON `{"error": "...", "field": "..."}` with a 4xx
//! for anything the client can fix; internal errors are logged with their
//! chain and answered without internals.

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;

use crate::job::FieldError;
use crate::service::live::NotPublished;
use crate::store::StoreError;

#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub error: String,
    pub field: Option<String>,
}

impl ApiError {
    pub fn new(status: StatusCode, error: impl Into<String>) -> Self {
        ApiError {
            status,
            error: error.into(),
            field: None,
        }
    }

    /// A 500 that shows nothing of the server's internals (they are logged).
    pub fn internal() -> Self {
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal error (logged on the server)",
        )
    }

    pub fn field(status: StatusCode, field: &str, error: impl Into<String>) -> Self {
        ApiError {
            status,
            error: error.into(),
            field: Some(field.to_string()),
        }
    }
}

impl From<FieldError> for ApiError {
    fn from(e: FieldError) -> Self {
        ApiError::field(StatusCode::UNPROCESSABLE_ENTITY, &e.field, e.to_string())
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::NotFound(_) => ApiError::new(StatusCode::NOT_FOUND, e.to_string()),
            StoreError::Conflict(message) => ApiError::field(StatusCode::CONFLICT, "name", message),
            StoreError::Corrupt(what) => {
                tracing::error!("the store holds unreadable data: {what}");
                ApiError::internal()
            }
            StoreError::Db(inner) => {
                tracing::error!("database error: {inner:?}");
                ApiError::internal()
            }
        }
    }
}

impl From<NotPublished> for ApiError {
    fn from(e: NotPublished) -> Self {
        match e {
            NotPublished::Store(e) => e.into(),
            NotPublished::Building(_) => {
                ApiError::new(StatusCode::SERVICE_UNAVAILABLE, e.to_string())
            }
        }
    }
}

/// What every error answer carries.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// What went wrong and how to fix it.
    pub error: String,
    /// The field at fault, by its path (`grid.seeds[3]`, `result.sum_fs`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

/// The answers of a route about one campaign, for its OpenAPI entry (the
/// answers themselves are `ApiError`s: these types only describe them).
#[derive(utoipa::IntoResponses)]
#[expect(dead_code, reason = "describes answers that ApiError builds")]
pub enum CampaignAnswers {
    #[response(status = 404, description = "no such campaign")]
    NoSuchCampaign(ErrorBody),
}

/// The answers of a route that reads a campaign's published analysis, for
/// its OpenAPI entry.
#[derive(utoipa::IntoResponses)]
#[expect(dead_code, reason = "describes answers that ApiError builds")]
pub enum AnalysisAnswers {
    #[response(status = 404, description = "no such campaign")]
    NoSuchCampaign(ErrorBody),
    #[response(
        status = 503,
        description = "the first analysis is still being built; ask again"
    )]
    Building(ErrorBody),
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = ErrorBody {
            error: self.error,
            field: self.field,
        };
        (self.status, Json(body)).into_response()
    }
}
