//! The HTTP application: routes, the plan handler with its limits, health, model, metrics.
//! A validated plan request becomes encoder inputs (`inputs`) and is planned (`planning`).

use super::error::ApiError;
use super::request;
use super::response::{PlanReply, ReplyContext, SamplingReply, TimingReply};
use crate::config::ServerConfig;
use crate::inputs::encoder_input;
use crate::metrics::{BatchingInfo, Metrics, Stage};
use crate::planning::requests::{Planned, SceneRequest};
use crate::planning::Planning;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;
use tisa_runtime::{InputShapes, ModelFiles, MostLikely, PlanError, Planner, Runtime};
use tokio::sync::Semaphore;

/// Everything a request needs, shared by all of them.
pub struct App {
    pub model: ModelFiles,
    pub planning: Arc<Planning>,
    pub shapes: InputShapes,
    pub config: ServerConfig,
    pub metrics: Arc<Metrics>,
    admission: Arc<Semaphore>,
}

impl App {
    pub fn new(model: ModelFiles, runtime: Box<dyn Runtime>, config: ServerConfig) -> Arc<App> {
        let planner = Planner::of(&model.manifest);
        let shapes = InputShapes::of(&model.manifest.config);
        let metrics = Arc::new(
            Metrics::new(model.model_id(), runtime.name()).with_batching(BatchingInfo {
                window_seconds: config.batching.window.as_secs_f64(),
                max_rows: config.batching.max_rows.max(1),
            }),
        );
        let planning = Planning::new(runtime, planner, config.workers, config.batching, metrics.clone());
        Arc::new(App {
            admission: Arc::new(Semaphore::new(config.max_in_flight)),
            model,
            planning,
            shapes,
            config,
            metrics,
        })
    }

    /// The name of the runtime that plans (`tract`, `ort`).
    pub fn runtime_name(&self) -> &'static str {
        self.planning.runtime.name()
    }
}

const ROUTES: [&str; 6] = [
    "/v1/plan",
    "/plan",
    "/healthz",
    "/v1/model",
    "/metrics",
    "/openapi.json",
];

pub fn router(app: Arc<App>) -> Router {
    Router::new()
        .route("/v1/plan", post(plan))
        .route("/plan", post(plan))
        .route("/healthz", get(healthz))
        .route("/v1/model", get(model))
        .route("/metrics", get(metrics))
        .route("/openapi.json", get(openapi))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(app.config.max_body_bytes))
        .layer(middleware::from_fn_with_state(app.clone(), track))
        .with_state(app)
}

/// Counts every request by route and status, and the requests in flight.
async fn track(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    let path = req.uri().path();
    let route = ROUTES.iter().find(|r| **r == path).copied().unwrap_or("other");
    app.metrics.enter();
    let response = next.run(req).await;
    app.metrics.leave();
    app.metrics.count_request(route, response.status().as_u16());
    response
}

async fn not_found(req: Request) -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "path", format!("no route {}", req.uri().path()))
}

async fn method_not_allowed(req: Request) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method",
        format!("{} is not allowed on {}", req.method(), req.uri().path()),
    )
}

async fn healthz(State(app): State<Arc<App>>) -> Json<serde_json::Value> {
    Json(serde_json::json!({
        "status": "ok",
        "model_id": app.model.model_id(),
        "runtime": app.runtime_name(),
        "in_flight": app.metrics.in_flight(),
        "batching": app.planning.batching().map(|b| serde_json::json!({
            "window_us": b.window.as_micros() as u64,
            "max_rows": b.max_rows,
        })),
    }))
}

async fn model(State(app): State<Arc<App>>) -> Json<serde_json::Value> {
    Json(app.model.manifest_json.clone())
}

async fn metrics(State(app): State<Arc<App>>) -> Response {
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")],
        app.metrics.render(),
    )
        .into_response()
}

async fn openapi() -> Json<serde_json::Value> {
    Json(super::openapi::document())
}

/// Sets the flag when dropped: a request that times out (its future dropped) stops its plan.
struct CancelOnDrop(Arc<AtomicBool>);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

async fn plan(State(app): State<Arc<App>>, headers: HeaderMap, body: Result<Bytes, BytesRejection>) -> Response {
    let start = Instant::now();
    let result = plan_request(&app, &headers, body, start).await;
    app.metrics.observe(Stage::Request, start.elapsed().as_secs_f64());
    match result {
        Ok(reply) => Json(reply).into_response(),
        Err(e) => {
            if e.status.is_server_error() {
                tracing::warn!(status = e.status.as_u16(), field = %e.field, "plan failed: {}", e.message);
            } else {
                tracing::debug!(status = e.status.as_u16(), field = %e.field, "plan refused: {}", e.message);
            }
            e.into_response()
        }
    }
}

fn check_content_type(headers: &HeaderMap) -> Result<(), ApiError> {
    let ct = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let mime = ct.split(';').next().unwrap_or("").trim();
    if mime.eq_ignore_ascii_case("application/json") {
        Ok(())
    } else {
        Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "content-type",
            format!("must be application/json, got {ct:?}"),
        ))
    }
}

fn body_error(e: BytesRejection, limit: usize) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "body",
            format!("larger than the limit of {limit} bytes"),
        )
    } else {
        ApiError::bad_request("body", e.body_text())
    }
}

fn join_error(e: tokio::task::JoinError) -> ApiError {
    ApiError::internal(format!("the planning task failed: {e}"))
}

fn plan_error(e: PlanError) -> ApiError {
    match e {
        PlanError::Cancelled(_) => ApiError::new(StatusCode::GATEWAY_TIMEOUT, "request", e.to_string()),
        other => ApiError::internal(other.to_string()),
    }
}

async fn plan_request(
    app: &Arc<App>,
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
    start: Instant,
) -> Result<PlanReply, ApiError> {
    check_content_type(headers)?;
    let body = body.map_err(|e| body_error(e, app.config.max_body_bytes))?;
    let _admitted = app.admission.clone().try_acquire_owned().map_err(|_| {
        ApiError::overloaded(
            format!("{} plan requests in flight, the limit", app.config.max_in_flight),
            app.config.retry_after_s,
        )
    })?;
    let cancel = Arc::new(AtomicBool::new(false));
    let _cancel_on_drop = CancelOnDrop(cancel.clone());
    let timeout = app.config.request_timeout;
    let work = compute(app.clone(), body, cancel, start);
    tokio::time::timeout(timeout, work).await.map_err(|_| {
        ApiError::new(
            StatusCode::GATEWAY_TIMEOUT,
            "request",
            format!("took longer than {} ms", timeout.as_millis()),
        )
    })?
}

async fn compute(app: Arc<App>, body: Bytes, cancel: Arc<AtomicBool>, start: Instant) -> Result<PlanReply, ApiError> {
    let a = app.clone();
    let (req, input, status, decode_ms, features_ms) = tokio::task::spawn_blocking(move || {
        let t = Instant::now();
        let req = request::parse(&body, &a.shapes, &a.config.limits)?;
        let decode_ms = ms(t);
        let t = Instant::now();
        let (input, status) = encoder_input(&req.input, req.ego, &a.model, &a.shapes)?;
        Ok::<_, ApiError>((req, input, status, decode_ms, ms(t)))
    })
    .await
    .map_err(join_error)??;
    app.metrics.observe(Stage::Decode, decode_ms / 1e3);
    app.metrics.observe(Stage::Features, features_ms / 1e3);

    let request = SceneRequest {
        input,
        spec: tisa_runtime::PlanSpec {
            initial_speed: status.speed(),
            samples: req.samples,
            sampling: req.sampling,
            seed: req.seed,
        },
        select: Arc::new(MostLikely),
    };
    let planned: Planned = app
        .planning
        .plan(request, cancel)
        .await
        .map_err(|e| ApiError::internal(e.to_string()))?;
    app.metrics.observe(Stage::Queue, planned.queue_ms / 1e3);
    let out = planned.result.map_err(plan_error)?;
    app.metrics.observe(Stage::Sampling, out.timing.sampling_ms / 1e3);
    let timing = TimingReply {
        decode: decode_ms,
        features: features_ms,
        queue: planned.queue_ms,
        total: ms(start),
        ..Default::default()
    };
    Ok(PlanReply::new(
        &out,
        ReplyContext {
            model_id: app.model.model_id(),
            runtime: app.runtime_name(),
            input: req.input.kind(),
            horizon: app.planning.planner.horizon,
            sampling: SamplingReply::new(req.sampling, req.seed, req.samples),
            timing,
            batch_window_ms: app.planning.batching().map(|_| planned.window_ms),
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn content_type_must_be_json() {
        let mut h = HeaderMap::new();
        assert_eq!(
            check_content_type(&h).unwrap_err().status,
            StatusCode::UNSUPPORTED_MEDIA_TYPE
        );
        h.insert(header::CONTENT_TYPE, "application/json; charset=utf-8".parse().unwrap());
        assert!(check_content_type(&h).is_ok());
        h.insert(header::CONTENT_TYPE, "text/plain".parse().unwrap());
        assert_eq!(check_content_type(&h).unwrap_err().field, "content-type");
    }
}
