//! The API's errors: `{"error": {"field", "message"}}` with the status that fits.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    pub status: StatusCode,
    /// The request field at fault (a dotted path such as `ego.velocity`), or `body`, `request`.
    pub field: String,
    pub message: String,
    /// Seconds, for 503.
    pub retry_after: Option<u64>,
}

/// Every refusal and failure: `{"error": {"field", "message"}}`.
#[derive(Serialize, utoipa::ToSchema)]
#[schema(as = Error)]
pub(crate) struct Body<'a> {
    error: Detail<'a>,
}

#[derive(Serialize, utoipa::ToSchema)]
#[schema(as = ErrorDetail)]
struct Detail<'a> {
    /// The path of the field at fault (`ego.velocity`, `scene.agents[3].state.pose.heading`),
    /// or `body`, `input`, `content-type`, `path`, `method`, `request`.
    field: &'a str,
    /// What is wrong, with the value and the limit where there is one.
    message: &'a str,
}

impl ApiError {
    pub fn new(status: StatusCode, field: impl Into<String>, message: impl Into<String>) -> Self {
        ApiError {
            status,
            field: field.into(),
            message: message.into(),
            retry_after: None,
        }
    }

    /// Syntactically broken input (not JSON).
    pub fn bad_request(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, field, message)
    }

    /// Well-formed JSON whose field has a wrong type or value.
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, field, message)
    }

    pub fn overloaded(message: impl Into<String>, retry_after: u64) -> Self {
        ApiError {
            retry_after: Some(retry_after),
            ..Self::new(StatusCode::SERVICE_UNAVAILABLE, "request", message)
        }
    }

    pub fn internal(message: impl Into<String>) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "request", message)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(&Body {
            error: Detail {
                field: &self.field,
                message: &self.message,
            },
        })
        .unwrap_or_else(|_| "{\"error\":{\"field\":\"request\",\"message\":\"error\"}}".into())
    }
}

/// A request whose input gives no encoder inputs: 422 naming its field, or 500 when the model and
/// the sensor model disagree.
impl From<crate::inputs::InputError> for ApiError {
    fn from(e: crate::inputs::InputError) -> Self {
        match e {
            crate::inputs::InputError::Invalid { field, message } => ApiError::invalid(field, message),
            crate::inputs::InputError::Model(message) => ApiError::internal(message),
        }
    }
}

impl std::fmt::Display for ApiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {}: {}", self.status.as_u16(), self.field, self.message)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut r = (
            self.status,
            [(header::CONTENT_TYPE, HeaderValue::from_static("application/json"))],
            self.to_json(),
        )
            .into_response();
        if let Some(s) = self.retry_after {
            r.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_shape() {
        let e = ApiError::invalid("ego.velocity", "must be 2 numbers");
        let v: serde_json::Value = serde_json::from_str(&e.to_json()).unwrap();
        assert_eq!(v["error"]["field"], "ego.velocity");
        assert_eq!(v["error"]["message"], "must be 2 numbers");
        assert_eq!(e.status, StatusCode::UNPROCESSABLE_ENTITY);
    }

    #[test]
    fn overload_has_retry_after() {
        let r = ApiError::overloaded("busy", 1).into_response();
        assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(r.headers()[header::RETRY_AFTER], "1");
    }
}
