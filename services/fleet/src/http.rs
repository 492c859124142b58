//! The fleet's HTTP face (axum): `GET /wzdx`, the WZDx v4.2 device feed,
//! and `GET /wzdx/workzones`, the work zone feed, each with
//! `ETag`/`If-None-Match` and `Last-Modified`/`If-Modified-Since`;
//! `GET /health`; `GET /cones.json`, the cones with their covariances and
//! the work zones; and `GET /`, a page that draws them (inline SVG and
//! script, nothing fetched from elsewhere: it works offline).

use std::sync::{Arc, RwLock};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use axum::Router;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde::Serialize;

use crate::feed::{Document, Feed, PageData};
use crate::fusion::FleetCounters;
use crate::store::Recovered;

/// What the service reports of itself at `/health`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Health {
    /// Current cones.
    pub cones: usize,
    /// The map's version.
    pub version: u64,
    /// The map's counters.
    pub counters: FleetCounters,
    /// Messages that were not a pass report (bad JSON, bad key).
    pub undecodable: u64,
    /// Reports the journal could not take (the service then stops taking reports).
    pub journal_failures: u64,
    /// Acknowledgements that could not be sent (the vehicle sends again).
    pub ack_failures: u64,
    /// What the restart found on disk.
    pub recovered: Recovered,
    /// The last batch's first report's arrival to the feed being rebuilt with it, microseconds.
    pub last_update_to_feed_us: Option<u64>,
    /// Each report's arrival to the feed served with it, since the start.
    pub arrival_to_feed_us: LatencySummary,
    /// Each report's age when the feed served with it went up: the time
    /// then less the report's `end_unix_nanos` (the vehicle's newest data;
    /// a simulated publisher's send time), since the start.
    pub age_at_feed_us: LatencySummary,
}

/// A latency distribution in brief, microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct LatencySummary {
    /// Samples.
    pub n: u64,
    /// Median.
    pub p50_us: u64,
    /// 99th percentile.
    pub p99_us: u64,
    /// Largest.
    pub max_us: u64,
}

impl LatencySummary {
    /// The summary of `h`.
    pub fn of(h: &hdrhistogram::Histogram<u64>) -> Self {
        Self { n: h.len(), p50_us: h.value_at_quantile(0.5), p99_us: h.value_at_quantile(0.99), max_us: h.max() }
    }
}

/// What the HTTP side serves, replaced whole on every change.
#[derive(Debug, Clone)]
pub struct Served {
    /// The feed (shared with the builder until it changes).
    pub feed: Arc<Feed>,
    /// The health figures.
    pub health: Health,
}

/// Shared between the map's task and the HTTP handlers.
pub type Shared = Arc<RwLock<Arc<Served>>>;

/// The router over `shared`.
pub fn router(shared: Shared) -> Router {
    Router::new()
        .route("/", get(page))
        .route("/wzdx", get(devices))
        .route("/wzdx/workzones", get(work_zones))
        .route("/health", get(health))
        .route("/cones.json", get(cones))
        .with_state(shared)
}

fn current(shared: &Shared) -> Arc<Served> {
    match shared.read() {
        Ok(s) => Arc::clone(&s),
        // A writer panicked mid-swap: the value is still a whole Arc.
        Err(poisoned) => Arc::clone(&poisoned.into_inner()),
    }
}

fn system_time(unix_nanos: u64) -> SystemTime {
    UNIX_EPOCH + Duration::from_nanos(unix_nanos)
}

/// Whether the client's copy of `document` (by its `If-None-Match` or,
/// without one, its `If-Modified-Since`) is the current one.
fn not_modified(headers: &HeaderMap, document: &Document, modified_unix_nanos: u64) -> bool {
    if let Some(tags) = headers.get(header::IF_NONE_MATCH).and_then(|v| v.to_str().ok()) {
        return tags.split(',').map(str::trim).any(|t| t == "*" || t.trim_start_matches("W/") == document.etag);
    }
    let since = headers.get(header::IF_MODIFIED_SINCE).and_then(|v| v.to_str().ok());
    since.and_then(|s| httpdate::parse_http_date(s).ok()).is_some_and(|since| {
        // HTTP dates have whole seconds.
        let modified = system_time(modified_unix_nanos / 1_000_000_000 * 1_000_000_000);
        modified <= since
    })
}

/// One of the feeds, or `304 Not Modified`.
fn serve(headers: &HeaderMap, feed: &Feed, document: &Document) -> Response {
    let mut out = HeaderMap::new();
    if let Ok(v) = HeaderValue::from_str(&document.etag) {
        out.insert(header::ETAG, v);
    }
    if let Ok(v) = HeaderValue::from_str(&httpdate::fmt_http_date(system_time(feed.modified_unix_nanos))) {
        out.insert(header::LAST_MODIFIED, v);
    }
    out.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    if not_modified(headers, document, feed.modified_unix_nanos) {
        return (StatusCode::NOT_MODIFIED, out).into_response();
    }
    out.insert(header::CONTENT_TYPE, HeaderValue::from_static("application/json"));
    (StatusCode::OK, out, document.bytes.clone()).into_response()
}

async fn devices(State(shared): State<Shared>, headers: HeaderMap) -> Response {
    let served = current(&shared);
    serve(&headers, &served.feed, &served.feed.devices)
}

async fn work_zones(State(shared): State<Shared>, headers: HeaderMap) -> Response {
    let served = current(&shared);
    serve(&headers, &served.feed, &served.feed.work_zones)
}

fn json(value: &impl Serialize) -> Response {
    match serde_json::to_vec(value) {
        Ok(body) => ([(header::CONTENT_TYPE, "application/json")], body).into_response(),
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, e.to_string()).into_response(),
    }
}

async fn health(State(shared): State<Shared>) -> Response {
    json(&current(&shared).health)
}

async fn cones(State(shared): State<Shared>) -> Response {
    json(&current(&shared).feed.page)
}

/// The page, with the current data inlined (so it draws on load, before any
/// request of its own), refreshing itself from `/cones.json`.
pub fn page_html(data: &PageData) -> String {
    let inline = serde_json::to_string(data).unwrap_or_else(|_| "{\"cones\":[],\"zones\":[],\"version\":0}".into());
    // Inside a <script> element, "</" would end it.
    include_str!("page.html").replace("__DATA__", &inline.replace("</", "<\\/"))
}

async fn page(State(shared): State<Shared>) -> Response {
    let html = page_html(&current(&shared).feed.page);
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], html).into_response()
}
