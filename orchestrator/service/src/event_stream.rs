//! `GET /api/v1/events`: Server-Sent Events of job state changes and finished steps.
//!
//! The events are rows of the database's event log, written in the same transaction as the
//! change they report, so an event is never sent for a change that did not commit, nor a
//! change left without one. Each SSE message carries the row's id: a client that reconnects
//! (browsers do it by themselves, sending `Last-Event-ID`) gets everything after the last one
//! it saw. One task per server follows the log ([`follow`]): on PostgreSQL it waits on LISTEN
//! (the notification is sent inside the writing transaction, so it arrives once the row can be
//! read), on SQLite it polls; every stream waits on the newest id it publishes, so a hundred
//! open dashboards cost one listener, not a hundred.

use crate::error::ApiResult;
use crate::Shared;
use axum::extract::{Query, State};
use axum::http::HeaderMap;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::routing::get;
use axum::Router;
use futures_util::Stream;
use serde::Deserialize;
use std::collections::VecDeque;
use std::convert::Infallible;
use std::time::Duration;
use utoipa::IntoParams;

pub fn routes() -> Router<Shared> {
    Router::new().route("/api/v1/events", get(events))
}

#[derive(Deserialize, IntoParams)]
pub struct EventsQuery {
    /// Send the events after this id (else after `Last-Event-ID`, else only new ones).
    pub after: Option<i64>,
    /// Only this experiment's jobs.
    pub experiment: Option<i64>,
    /// Only this job.
    pub job: Option<i64>,
}

/// Starts the task that follows the event log, and returns the newest id it has seen.
pub async fn follow(db: db::AsyncDatabase) -> db::Result<tokio::sync::watch::Receiver<i64>> {
    let (publish, newest) = tokio::sync::watch::channel(db.last_event().await?);
    let mut waiter = db.event_waiter().await?;
    tokio::spawn(async move {
        while !publish.is_closed() {
            if let Err(e) = waiter.wait(Duration::from_secs(5)).await {
                eprintln!("evovis serve: waiting for events: {e:#}");
                tokio::time::sleep(Duration::from_secs(1)).await;
                // The listener's connection may be gone: make a new one.
                match db.event_waiter().await {
                    Ok(w) => waiter = w,
                    Err(e) => eprintln!("evovis serve: listening for events: {e:#}"),
                }
            }
            match db.last_event().await {
                Ok(id) => {
                    publish.send_if_modified(|known| {
                        let newer = id > *known;
                        if newer {
                            *known = id;
                        }
                        newer
                    });
                }
                Err(e) => eprintln!("evovis serve: reading events: {e:#}"),
            }
        }
    });
    Ok(newest)
}

struct Cursor {
    app: Shared,
    newest: tokio::sync::watch::Receiver<i64>,
    after: i64,
    pending: VecDeque<db::service::Event>,
    experiment: Option<i64>,
    job: Option<i64>,
}

/// Job state changes (`event: state`) and finished steps (`event: step`), as JSON rows of the
/// event log, each with its id.
#[utoipa::path(get, path = "/api/v1/events", params(EventsQuery),
    responses((status = 200, description = "An event stream", content_type = "text/event-stream", body = db::service::Event)))]
pub async fn events(
    State(app): State<Shared>,
    headers: HeaderMap,
    Query(q): Query<EventsQuery>,
) -> ApiResult<Sse<impl Stream<Item = Result<Event, Infallible>>>> {
    let resumed = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<i64>().ok());
    let newest = app.newest_event.clone();
    let after = match resumed.or(q.after) {
        Some(id) => id,
        None => app.db.last_event().await?,
    };
    let cursor = Cursor {
        app,
        newest,
        after,
        pending: VecDeque::new(),
        experiment: q.experiment,
        job: q.job,
    };
    let stream = futures_util::stream::unfold(cursor, |mut c| async move {
        loop {
            if let Some(e) = c.pending.pop_front() {
                let data = serde_json::to_string(&e).unwrap_or_default();
                let event = Event::default()
                    .id(e.id.to_string())
                    .event(e.kind.clone())
                    .data(data);
                return Some((Ok(event), c));
            }
            // Marked seen before reading, so an event committed between the read and the
            // wait still wakes the wait.
            c.newest.borrow_and_update();
            match c.app.db.events_after(c.after, 200).await {
                Ok(batch) if !batch.is_empty() => {
                    c.after = batch.last().map_or(c.after, |e| e.id);
                    c.pending.extend(batch.into_iter().filter(|e| {
                        c.experiment.is_none_or(|x| x == e.experiment_id)
                            && c.job.is_none_or(|j| j == e.job_id)
                    }));
                }
                Ok(_) => {
                    if let Ok(Err(_)) =
                        tokio::time::timeout(Duration::from_secs(15), c.newest.changed()).await
                    {
                        // The follower is gone (the server is stopping).
                        return None;
                    }
                }
                Err(e) => {
                    eprintln!("evovis serve: reading events: {e:#}");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                }
            }
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}
