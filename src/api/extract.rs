//! The request extractors every route shares, so that one policy holds
//! everywhere: a body over the limit is a 413 that says the limit, a body
//! that is not JSON (or has anything after the JSON) a 400 on `body`, JSON
//! of the wrong shape a 422 naming the field by its path; a campaign id that
//! is not a whole number a 400 on `id`.

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Path, Request};
use axum::http::request::Parts;
use axum::http::StatusCode;
use serde::de::DeserializeOwned;

use crate::campaign::{check_json_syntax, parse_json_object};
use crate::job::FieldError;

use super::{ApiError, BODY_LIMIT};

/// The raw body, within `LIMIT` bytes; for bodies decoded off the runtime.
pub struct RawBody<const LIMIT: usize = BODY_LIMIT>(pub Bytes);

impl<S: Send + Sync, const LIMIT: usize> FromRequest<S> for RawBody<LIMIT> {
    type Rejection = ApiError;

    async fn from_request(request: Request, _state: &S) -> Result<Self, ApiError> {
        axum::body::to_bytes(request.into_body(), LIMIT)
            .await
            .map(RawBody)
            .map_err(|e| {
                let too_large = std::error::Error::source(&e)
                    .is_some_and(|inner| inner.is::<http_body_util::LengthLimitError>());
                if too_large {
                    ApiError::field(
                        StatusCode::PAYLOAD_TOO_LARGE,
                        "body",
                        format!("the body is larger than {LIMIT} bytes"),
                    )
                } else {
                    ApiError::field(
                        StatusCode::BAD_REQUEST,
                        "body",
                        format!("the body could not be read: {e}"),
                    )
                }
            })
    }
}

/// A JSON body of type `T`.
pub struct JsonBody<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for JsonBody<T> {
    type Rejection = ApiError;

    async fn from_request(request: Request, state: &S) -> Result<Self, ApiError> {
        let RawBody(raw) = RawBody::<BODY_LIMIT>::from_request(request, state).await?;
        decode(&raw).map(JsonBody)
    }
}

/// Decodes a JSON body under the policy above: 400 for a body that is not
/// JSON (checked first, whatever its shape), 422 for JSON of the wrong
/// shape (a body that is not an object at all is 422 on `body`).
pub fn decode<T: DeserializeOwned>(raw: &[u8]) -> Result<T, ApiError> {
    let answer = |status, e: FieldError| ApiError::field(status, &e.field, e.to_string());
    check_json_syntax(raw).map_err(|e| answer(StatusCode::BAD_REQUEST, e))?;
    parse_json_object(raw).map_err(|e| answer(StatusCode::UNPROCESSABLE_ENTITY, e))
}

/// The `{id}` of a campaign route.
pub struct CampaignId(pub i64);

impl<S: Send + Sync> FromRequestParts<S> for CampaignId {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        Path::<i64>::from_request_parts(parts, state)
            .await
            .map(|Path(id)| CampaignId(id))
            .map_err(|_| {
                ApiError::field(
                    StatusCode::BAD_REQUEST,
                    "id",
                    "a campaign id is a whole number; find a campaign by its name with GET /api/campaigns?name=NAME",
                )
            })
    }
}
