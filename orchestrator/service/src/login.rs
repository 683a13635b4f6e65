//! The login page: a one-time link's code exchanged for a session, or the token typed into
//! the form (a POST body); a token in a URL is refused, since it would stay in the browser's
//! history and in proxies' logs. What a session allows is [`crate::auth`]'s.

use crate::error::ApiResult;
use crate::pages::{render, session, Session};
use crate::Shared;
use askama::Template;
use axum::extract::{Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::get;
use axum::{Form, Router};
use serde::Deserialize;

/// `/login`: the page with its form (GET, or GET with a one-time code), and the form's POST.
pub fn routes() -> Router<Shared> {
    Router::new().route("/login", get(login_page).post(login_form))
}

#[derive(Template)]
#[template(path = "login.html")]
struct LoginPage {
    session: Session,
    error: Option<String>,
}

#[derive(Deserialize)]
struct LoginQuery {
    code: Option<String>,
    /// Refused: a token in a URL stays in the browser's history and in proxies' logs.
    token: Option<String>,
}

/// Logged in: a new session's cookie, and the browser sent to the experiments (the URL it
/// keeps in its history carries nothing).
fn logged_in(cookie: String) -> Response {
    let mut r = Redirect::to("/").into_response();
    if let Ok(v) = cookie.parse() {
        r.headers_mut().insert(header::SET_COOKIE, v);
    }
    r
}

fn login_refused(
    app: &Shared,
    headers: &HeaderMap,
    status: StatusCode,
    why: &str,
) -> ApiResult<Response> {
    let mut r = render(&LoginPage {
        session: session(app, headers),
        error: Some(why.to_string()),
    })?;
    *r.status_mut() = status;
    Ok(r)
}

async fn login_page(
    State(app): State<Shared>,
    headers: HeaderMap,
    Query(q): Query<LoginQuery>,
) -> ApiResult<Response> {
    if q.token.is_some() {
        return login_refused(
            &app,
            &headers,
            StatusCode::BAD_REQUEST,
            "a token is not taken in a link (it would stay in the browser's history): type it here, or open the one-time link evovis serve printed",
        );
    }
    match q.code {
        Some(code) => match app.auth.redeem(&code) {
            Some(cookie) => Ok(logged_in(cookie)),
            None => login_refused(
                &app,
                &headers,
                StatusCode::UNAUTHORIZED,
                "that login link was used already or is not this server's: type the token here",
            ),
        },
        None => render(&LoginPage {
            session: session(&app, &headers),
            error: None,
        }),
    }
}

#[derive(Deserialize)]
struct LoginForm {
    token: String,
}

async fn login_form(
    State(app): State<Shared>,
    headers: HeaderMap,
    Form(form): Form<LoginForm>,
) -> ApiResult<Response> {
    if crate::auth::same(form.token.trim(), app.auth.token()) {
        return Ok(logged_in(app.auth.new_session()));
    }
    login_refused(
        &app,
        &headers,
        StatusCode::UNAUTHORIZED,
        "that is not the server's token",
    )
}
