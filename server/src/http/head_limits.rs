//! Limits on a request's head, refused with the API's JSON error: a URI over [`MAX_URI_BYTES`]
//! (414), more than [`MAX_HEADERS`] headers or over [`MAX_HEADER_BYTES`] of them (431). They sit
//! below hyper's own limits (a 65,534-byte URI, 100 headers, a ~400 KiB head), whose refusals
//! hyper writes itself with an empty body, as it does a request line it cannot parse (400):
//! there the server has no say.

use super::error::ApiError;
use axum::extract::Request;
use axum::http::StatusCode;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

pub const MAX_URI_BYTES: usize = 8 << 10;
pub const MAX_HEADERS: usize = 64;
pub const MAX_HEADER_BYTES: usize = 16 << 10;

/// The refusal of a request whose head is over a limit, `None` when it is within them.
pub fn check(req: &Request) -> Option<ApiError> {
    let uri = req.uri().to_string().len();
    if uri > MAX_URI_BYTES {
        return Some(ApiError::new(
            StatusCode::URI_TOO_LONG,
            "uri",
            format!("{uri} bytes, more than the limit of {MAX_URI_BYTES}"),
        ));
    }
    let headers = req.headers();
    if headers.len() > MAX_HEADERS {
        return Some(ApiError::new(
            StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            "headers",
            format!("{} headers, more than the limit of {MAX_HEADERS}", headers.len()),
        ));
    }
    let bytes: usize = headers.iter().map(|(k, v)| k.as_str().len() + v.len()).sum();
    if bytes > MAX_HEADER_BYTES {
        return Some(ApiError::new(
            StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            "headers",
            format!("{bytes} bytes, more than the limit of {MAX_HEADER_BYTES}"),
        ));
    }
    None
}

/// The middleware: refuses a head over a limit before any route sees it.
pub async fn refuse_large_heads(req: Request, next: Next) -> Response {
    match check(&req) {
        Some(e) => e.into_response(),
        None => next.run(req).await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(uri: &str, headers: &[(String, String)]) -> Request {
        let mut b = Request::builder().uri(uri);
        for (k, v) in headers {
            b = b.header(k, v);
        }
        b.body(axum::body::Body::empty()).expect("a request")
    }

    #[test]
    fn heads_over_a_limit_are_refused_naming_it() {
        assert!(check(&request("/v1/plan", &[])).is_none());
        let long = format!("/v1/plan?{}", "a".repeat(MAX_URI_BYTES));
        let e = check(&request(&long, &[])).expect("a long URI");
        assert_eq!((e.status, e.field.as_str()), (StatusCode::URI_TOO_LONG, "uri"));
        let many: Vec<_> = (0..=MAX_HEADERS)
            .map(|i| (format!("x-h{i}"), "1".to_string()))
            .collect();
        let e = check(&request("/", &many)).expect("many headers");
        assert_eq!(e.status, StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE);
        let big = [("x-big".to_string(), "b".repeat(MAX_HEADER_BYTES))];
        let e = check(&request("/", &big)).expect("a large header");
        assert_eq!(
            (e.status, e.field.as_str()),
            (StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE, "headers")
        );
        assert!(e.message.contains("limit"), "{}", e.message);
    }
}
