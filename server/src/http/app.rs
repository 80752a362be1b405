//! The HTTP application: routes, the plan handler with its limits, the render handler (a
//! request's encoder inputs as a PNG) under the same limits, health, model, metrics.
//! A validated plan request becomes encoder inputs (`inputs`) and is planned (`planning`).
//! Each handler documents its route (`#[utoipa::path]`), and [`routes`] registers them with the
//! router and the OpenAPI document at once, so the two cannot disagree.

use super::error::ApiError;
use super::health::{BatchingHealth, HealthReply};
use super::openapi::{self, PlanResponses, RenderResponses};
use super::request;
use super::response::{PlanReply, ReplyContext, SamplingReply, SelectionReply, TimingReply};
use crate::config::ServerConfig;
use crate::inputs::scene::render_scene_until;
use crate::inputs::{encoder_input, Input};
use crate::metrics::{BatchingInfo, Metrics, Stage};
use crate::planning::requests::{Planned, SceneRequest};
use crate::planning::selection::{ScoreSelect, SelectRule, Selection};
use crate::planning::Planning;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, FromRequest, MatchedPath, Request, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json, Router};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;
use tisa_core::status::StatusVector;
use tisa_runtime::{EncoderInput, InputShapes, ModelFiles, PlanError, Planner, Runtime};
use tisa_scenes::forecast::SeenForecast;
use tisa_scenes::Scene;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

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

/// Every route, each with its documentation: the one list of them.
pub fn routes() -> OpenApiRouter<Arc<App>> {
    OpenApiRouter::with_openapi(openapi::base())
        .routes(routes!(plan))
        .routes(routes!(plan_unversioned))
        .routes(routes!(render))
        .routes(routes!(healthz))
        .routes(routes!(model))
        .routes(routes!(metrics))
        .routes(routes!(openapi_json))
}

pub fn router(app: Arc<App>) -> Router {
    let (router, api) = routes().split_for_parts();
    let document = Arc::new(openapi::document(api, &app.config.limits, &app.shapes));
    router
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(app.config.max_body_bytes))
        .layer(Extension(document))
        .layer(middleware::from_fn(super::head_limits::refuse_large_heads))
        .layer(middleware::from_fn_with_state(app.clone(), track))
        .with_state(app)
}

/// Counts every request by route (`other` for what no route matched) and status, and the
/// requests in flight.
async fn track(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "other".to_string(), |m| m.as_str().to_string());
    app.metrics.enter();
    let response = next.run(req).await;
    app.metrics.leave();
    app.metrics.count_request(&route, response.status().as_u16());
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

/// Liveness.
#[utoipa::path(get, path = "/healthz", responses((status = 200, description = "Serving", body = HealthReply)))]
async fn healthz(State(app): State<Arc<App>>) -> Json<HealthReply> {
    Json(HealthReply {
        status: "ok".into(),
        model_id: app.model.model_id().to_string(),
        runtime: app.runtime_name().to_string(),
        in_flight: app.metrics.in_flight(),
        batching: app.planning.batching().map(|b| BatchingHealth {
            window_us: b.window.as_micros() as u64,
            max_rows: b.max_rows,
        }),
    })
}

/// The model's manifest: its id, configuration (input shapes, horizon) and graph files.
#[utoipa::path(get, path = "/v1/model", responses((status = 200, description = "manifest.json", body = Object)))]
async fn model(State(app): State<Arc<App>>) -> Json<serde_json::Value> {
    Json(app.model.manifest_json.clone())
}

/// Prometheus metrics.
#[utoipa::path(get, path = "/metrics", responses(
    (status = 200, description = "The Prometheus text format", body = String, content_type = "text/plain; version=0.0.4")
))]
async fn metrics(State(app): State<Arc<App>>) -> Response {
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")],
        app.metrics.render(),
    )
        .into_response()
}

/// This document.
#[utoipa::path(get, path = "/openapi.json", responses((status = 200, description = "OpenAPI 3.1", body = Object)))]
async fn openapi_json(Extension(document): Extension<Arc<serde_json::Value>>) -> Json<serde_json::Value> {
    Json(document.as_ref().clone())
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

/// Plan T steps: the encoder once, then single decoder steps with the KV cache.
#[utoipa::path(post, path = "/v1/plan", request_body = request::Body, responses(PlanResponses))]
async fn plan(State(app): State<Arc<App>>, req: Request) -> Response {
    let start = Instant::now();
    let result = plan_request(&app, req, start).await;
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

/// The unversioned alias of `POST /v1/plan`.
#[utoipa::path(post, path = "/plan", request_body = request::Body, responses(PlanResponses))]
async fn plan_unversioned(state: State<Arc<App>>, req: Request) -> Response {
    plan(state, req).await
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

fn too_large(limit: usize) -> ApiError {
    ApiError::new(
        StatusCode::PAYLOAD_TOO_LARGE,
        "body",
        format!("larger than the limit of {limit} bytes"),
    )
}

fn body_error(e: BytesRejection, limit: usize) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        too_large(limit)
    } else {
        ApiError::bad_request("body", e.body_text())
    }
}

/// A body whose Content-Length is over the limit is refused before a byte of it is read.
fn check_content_length(headers: &HeaderMap, limit: usize) -> Result<(), ApiError> {
    let length = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    match length {
        Some(n) if n > limit as u64 => Err(too_large(limit)),
        _ => Ok(()),
    }
}

fn timed_out(timeout: std::time::Duration) -> ApiError {
    ApiError::new(
        StatusCode::GATEWAY_TIMEOUT,
        "request",
        format!("took longer than {} ms", timeout.as_millis()),
    )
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

/// What the model sees of a request: its encoder inputs as a PNG (see `render`).
#[utoipa::path(post, path = "/v1/render", request_body = request::Body, responses(RenderResponses))]
async fn render(State(app): State<Arc<App>>, req: Request) -> Response {
    let result = admitted(&app, req, Instant::now(), |app, body, cancel, permit| {
        render_request(app, body, cancel, permit)
    })
    .await;
    match result {
        Ok(png) => ([(header::CONTENT_TYPE, "image/png")], png).into_response(),
        Err(e) => {
            if e.status.is_server_error() {
                tracing::warn!(status = e.status.as_u16(), field = %e.field, "render failed: {}", e.message);
            }
            e.into_response()
        }
    }
}

/// Parses and renders a request as `/v1/plan` would, and draws the encoder's inputs.
async fn render_request(
    app: Arc<App>,
    body: Bytes,
    cancel: Arc<AtomicBool>,
    _admitted: OwnedSemaphorePermit,
) -> Result<Vec<u8>, ApiError> {
    tokio::task::spawn_blocking(move || {
        let cancelled = || cancel.load(Ordering::Relaxed);
        let req = request::parse(&body, &app.shapes, &app.config.limits)?;
        drop(body);
        let (Some((input, _)), _) = inputs_until(req.input, req.ego, &app.model, &app.shapes, &cancelled)? else {
            return Err(given_up());
        };
        super::render::input_png(&input)
    })
    .await
    .map_err(join_error)?
}

/// Plans a request under the limits every request shares (`admitted`).
async fn plan_request(app: &Arc<App>, req: Request, start: Instant) -> Result<PlanReply, ApiError> {
    admitted(app, req, start, move |app, body, cancel, permit| {
        compute(app, body, cancel, start, permit)
    })
    .await
}

/// Admits a request to `work` under the limits every request shares: the content type and
/// length, a place among `max_in_flight` (taken before the body is read, so that bodies in
/// memory are bounded too) and the deadline, counted from `start`.
async fn admitted<T, F, Fut>(app: &Arc<App>, req: Request, start: Instant, work: F) -> Result<T, ApiError>
where
    T: Send + 'static,
    F: FnOnce(Arc<App>, Bytes, Arc<AtomicBool>, OwnedSemaphorePermit) -> Fut,
    Fut: std::future::Future<Output = Result<T, ApiError>> + Send + 'static,
{
    check_content_type(req.headers())?;
    let limit = app.config.max_body_bytes;
    check_content_length(req.headers(), limit)?;
    let admitted = app.admission.clone().try_acquire_owned().map_err(|_| {
        ApiError::overloaded(
            format!("{} requests in flight, the limit", app.config.max_in_flight),
            app.config.retry_after_s,
        )
    })?;
    let cancel = Arc::new(AtomicBool::new(false));
    let _cancel_on_drop = CancelOnDrop(cancel.clone());
    let timeout = app.config.request_timeout;
    let deadline = tokio::time::Instant::from_std(start) + timeout;
    let body = tokio::time::timeout_at(deadline, Bytes::from_request(req, &()))
        .await
        .map_err(|_| timed_out(timeout))?
        .map_err(|e| body_error(e, limit))?;
    // The work runs on a task of its own that holds the admission permit: past the deadline the
    // answer is 504 at once, while the work stops at its next look at `cancel` (between parsing,
    // rendering and each decoder step) and only then gives its place back.
    let work = tokio::spawn(work(app.clone(), body, cancel, admitted));
    match tokio::time::timeout_at(deadline, work).await {
        Err(_) => Err(timed_out(timeout)),
        Ok(joined) => joined.map_err(join_error)?,
    }
}

/// The 504 of work that stopped at a look at its cancel flag.
fn given_up() -> ApiError {
    ApiError::new(StatusCode::GATEWAY_TIMEOUT, "request", "given up at the deadline")
}

/// A request's encoder inputs and its ego status.
type Rendered = (EncoderInput, StatusVector);

/// The encoder inputs and the ego status of a request's input (`None` once `cancelled`, which
/// a scene's rendering looks at), and the scene it carries, if it is one.
fn inputs_until(
    input: Input,
    ego: Option<StatusVector>,
    model: &ModelFiles,
    shapes: &InputShapes,
    cancelled: &dyn Fn() -> bool,
) -> Result<(Option<Rendered>, Option<Box<Scene>>), ApiError> {
    Ok(match input {
        Input::Scene(scene) => (render_scene_until(&scene, model, cancelled), Some(scene)),
        other => (Some(encoder_input(other, ego, model, shapes)?), None),
    })
}

/// What a parsed request asks besides its input.
struct Asked {
    kind: &'static str,
    samples: usize,
    sampling: tisa_core::sampling::Sampling,
    seed: u64,
    select: SelectRule,
}

/// The encoder inputs, the ego status and the selection of a parsed request (`None` once
/// `cancelled`). A scene that is both the input and the one scored is rendered and scored
/// without a copy.
fn prepare(
    req: request::PlanRequest,
    model: &ModelFiles,
    shapes: &InputShapes,
    dt: f64,
    cancelled: &dyn Fn() -> bool,
) -> Result<Option<(EncoderInput, StatusVector, Selection, Asked)>, ApiError> {
    let asked = Asked {
        kind: req.input.kind(),
        samples: req.samples,
        sampling: req.sampling,
        seed: req.seed,
        select: req.select,
    };
    let (rendered, input_scene) = inputs_until(req.input, req.ego, model, shapes, cancelled)?;
    let Some(rendered) = rendered else {
        return Ok(None);
    };
    // The scene scored is the input itself, or the one beside the input.
    let scored = input_scene.or(req.scene_beside);
    let selection = match (asked.select, scored) {
        (SelectRule::Likelihood, _) => Selection::Likelihood,
        (SelectRule::Score, Some(scene)) => {
            Selection::Score(Arc::new(ScoreSelect::new(*scene, SeenForecast::Cautious, dt)))
        }
        (SelectRule::Score, None) => return Err(ApiError::invalid("select", "score needs a scene")),
    };
    let (input, status) = rendered;
    Ok(Some((input, status, selection, asked)))
}

async fn compute(
    app: Arc<App>,
    body: Bytes,
    cancel: Arc<AtomicBool>,
    start: Instant,
    _admitted: OwnedSemaphorePermit,
) -> Result<PlanReply, ApiError> {
    let a = app.clone();
    let c = cancel.clone();
    let prepared = tokio::task::spawn_blocking(move || {
        let cancelled = || c.load(Ordering::Relaxed);
        let t = Instant::now();
        let req = request::parse(&body, &a.shapes, &a.config.limits)?;
        drop(body);
        let decode_ms = ms(t);
        if cancelled() {
            return Ok(None);
        }
        let t = Instant::now();
        let dt = a.planning.planner.horizon.dt;
        let prepared = prepare(req, &a.model, &a.shapes, dt, &cancelled)?;
        Ok::<_, ApiError>(prepared.map(|p| (p, decode_ms, ms(t))))
    })
    .await
    .map_err(join_error)??;
    let Some(((input, status, selection, asked), decode_ms, features_ms)) = prepared else {
        return Err(given_up());
    };
    app.metrics.observe(Stage::Decode, decode_ms / 1e3);
    app.metrics.observe(Stage::Features, features_ms / 1e3);

    let request = SceneRequest {
        input,
        spec: tisa_runtime::PlanSpec {
            initial_speed: status.speed(),
            samples: asked.samples,
            sampling: asked.sampling,
            seed: asked.seed,
            greedy_first: asked.select == SelectRule::Score,
        },
        select: selection.select(),
    };
    let planned: Planned = app
        .planning
        .plan(request, cancel)
        .await
        .map_err(|e| ApiError::internal(e.to_string()))?;
    app.metrics.observe(Stage::Queue, planned.queue_ms / 1e3);
    let out = planned.result.map_err(plan_error)?;
    app.metrics.observe(Stage::Sampling, out.timing.sampling_ms / 1e3);
    let scored = selection.scored();
    if let Some(s) = &scored {
        app.metrics.observe(Stage::Scoring, s.scoring_ms / 1e3);
    }
    let timing = TimingReply {
        decode: decode_ms,
        features: features_ms,
        queue: planned.queue_ms,
        scoring: scored.as_ref().map_or(0.0, |s| s.scoring_ms),
        total: ms(start),
        ..Default::default()
    };
    Ok(PlanReply::new(
        &out,
        ReplyContext {
            model_id: app.model.model_id(),
            runtime: app.runtime_name(),
            input: asked.kind,
            horizon: app.planning.planner.horizon,
            sampling: SamplingReply::new(asked.sampling, asked.seed, asked.samples),
            selection: SelectionReply::new(selection.rule(), scored.as_ref()),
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
