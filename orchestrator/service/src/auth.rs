//! Who may read and write: the token, the dashboard's sessions, one-time login links, and
//! cross-site requests.
//!
//! Reading is open to whoever can reach the address (loopback unless the user gives a token
//! file), unless the server is private (`--private`): then every page, API call, picture and
//! event stream needs the token or a session too, and only `/login` and the pages' static
//! assets are open. Every write (submitting, cancelling, users' SQL) needs the token, one of
//! two ways:
//! - a script sends `Authorization: Bearer TOKEN`;
//! - a browser logs in, with the one-time link `evovis serve` prints (`/login?code=…`, which
//!   the server exchanges for a session and then forgets, so the link in the browser's history
//!   or a proxy's log opens nothing) or by typing the token into the login form (a POST body,
//!   never a URL); a session is a random id in an HttpOnly, SameSite=Strict cookie, never the
//!   token itself. Its writes must also carry the page's CSRF token (a form field or the
//!   `X-CSRF-Token` header, which pages send) and, if the browser says where the request came
//!   from (`Origin`), come from this server. A cross-site form can send the cookie neither
//!   way, nor know the CSRF token.
//!
//! Ray's job API was open to anyone and became a remote code execution CVE; here a server on a
//! non-loopback address without a token file does not start.

use crate::error::ApiError;
use crate::Config;
use anyhow::Context;
use axum::http::{header, HeaderMap};
use rand::Rng;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

pub const SESSION_COOKIE: &str = "evovis_session";
pub const CSRF_HEADER: &str = "x-csrf-token";
/// At most this many sessions are kept (the oldest goes first), and as many unused login
/// links: a server that is logged into over and over does not grow.
pub const SESSIONS_KEPT: usize = 1024;

/// The token writes need, the CSRF token the dashboard's pages carry, whether reads need a
/// login too, and the sessions and login links handed out.
#[derive(Clone)]
pub struct Auth {
    token: String,
    csrf: String,
    private: bool,
    sessions: Arc<Mutex<VecDeque<String>>>,
    codes: Arc<Mutex<VecDeque<String>>>,
}

/// Remembers `value` among at most [`SESSIONS_KEPT`], forgetting the oldest.
fn remember(list: &Mutex<VecDeque<String>>, value: &str) {
    let mut list = list.lock().unwrap_or_else(|e| e.into_inner());
    if list.len() == SESSIONS_KEPT {
        list.pop_front();
    }
    list.push_back(value.to_string());
}

fn random_hex(bytes: usize) -> String {
    let mut rng = rand::rng();
    (0..bytes)
        .map(|_| format!("{:02x}", rng.random::<u8>()))
        .collect()
}

/// Equal, in time that does not depend on where the first difference is.
pub fn same(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

/// How a request proved who it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Caller {
    /// `Authorization: Bearer` with the token.
    Bearer,
    /// The dashboard's session cookie.
    Session,
    Anonymous,
}

impl Auth {
    /// An `Auth` with this token, its reads open (tests and embedders).
    pub fn with_token(token: &str) -> Auth {
        Auth {
            token: token.to_string(),
            csrf: random_hex(16),
            private: false,
            sessions: Default::default(),
            codes: Default::default(),
        }
    }

    /// The same, with reads that need the token or a session too when `private`.
    pub fn private(self, private: bool) -> Auth {
        Auth { private, ..self }
    }

    /// A new one-time login link's code: `/login?code=CODE` logs a browser in once.
    pub fn login_code(&self) -> String {
        let code = random_hex(24);
        remember(&self.codes, &code);
        code
    }

    /// Exchanges a login link's code for a new session's cookie (`Set-Cookie` value); the code
    /// is forgotten, so a second use finds nothing.
    pub fn redeem(&self, code: &str) -> Option<String> {
        let mut codes = self.codes.lock().unwrap_or_else(|e| e.into_inner());
        let at = codes.iter().position(|c| same(c, code))?;
        codes.remove(at);
        drop(codes);
        Some(self.new_session())
    }

    /// A new session's cookie (`Set-Cookie` value), for a browser that showed the token.
    pub fn new_session(&self) -> String {
        let id = random_hex(24);
        remember(&self.sessions, &id);
        format!("{SESSION_COOKIE}={id}; HttpOnly; SameSite=Strict; Path=/")
    }

    /// Whether the request may read: always, unless the server is private.
    pub fn may_read(&self, headers: &HeaderMap) -> bool {
        !self.private || self.caller(headers) != Caller::Anonymous
    }

    /// The token from `--token-file`, or a new one (and whether it is new). A non-loopback
    /// address without a token file is refused.
    pub fn from_config(config: &Config) -> anyhow::Result<(Auth, bool)> {
        match &config.token_file {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("--token-file {}: cannot read it", path.display()))?;
                let token = text.trim();
                // The file's content is never echoed: only its length is reported.
                anyhow::ensure!(
                    token.len() >= 16 && token.bytes().all(|b| b.is_ascii_graphic()),
                    "--token-file {}: the token must be at least 16 printable characters with no spaces (it has {})",
                    path.display(),
                    token.len()
                );
                Ok((Auth::with_token(token).private(config.private), false))
            }
            None => {
                anyhow::ensure!(
                    config.bind.ip().is_loopback(),
                    "--bind {}: not a loopback address, so anyone who reaches it could submit and cancel jobs; give --token-file FILE (a secret of 16 or more characters)",
                    config.bind
                );
                Ok((
                    Auth::with_token(&random_hex(24)).private(config.private),
                    true,
                ))
            }
        }
    }

    pub fn token(&self) -> &str {
        &self.token
    }

    /// The CSRF token pages carry for a logged-in browser.
    pub fn csrf(&self) -> &str {
        &self.csrf
    }

    /// How the request proved who it is.
    pub fn caller(&self, headers: &HeaderMap) -> Caller {
        if let Some(value) = headers
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
        {
            if let Some(token) = value.strip_prefix("Bearer ") {
                if same(token.trim(), &self.token) {
                    return Caller::Bearer;
                }
            }
        }
        if self.session_of(headers) {
            return Caller::Session;
        }
        Caller::Anonymous
    }

    fn session_of(&self, headers: &HeaderMap) -> bool {
        let sessions = self.sessions.lock().unwrap_or_else(|e| e.into_inner());
        headers
            .get_all(header::COOKIE)
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(';'))
            .filter_map(|c| c.trim().split_once('='))
            .any(|(name, value)| {
                name == SESSION_COOKIE && sessions.iter().any(|id| same(value, id))
            })
    }

    /// Whether a write may go ahead: the bearer token, or the session with the CSRF token
    /// (`csrf_field` from a form, else the header) from this origin.
    pub fn check_write(
        &self,
        headers: &HeaderMap,
        csrf_field: Option<&str>,
    ) -> Result<(), ApiError> {
        match self.caller(headers) {
            Caller::Bearer => Ok(()),
            Caller::Session => {
                let sent = csrf_field
                    .map(str::to_string)
                    .or_else(|| {
                        headers
                            .get(CSRF_HEADER)
                            .and_then(|v| v.to_str().ok())
                            .map(str::to_string)
                    })
                    .unwrap_or_default();
                if !same(&sent, &self.csrf) {
                    return Err(ApiError::Forbidden(
                        "this write came without the page's CSRF token (reload the page)".into(),
                    ));
                }
                if !same_origin(headers) {
                    return Err(ApiError::Forbidden(
                        "this write came from another site".into(),
                    ));
                }
                Ok(())
            }
            Caller::Anonymous => Err(ApiError::Unauthorized),
        }
    }
}

/// True unless the browser names an origin other than the host it asked.
fn same_origin(headers: &HeaderMap) -> bool {
    let Some(origin) = headers.get(header::ORIGIN).and_then(|v| v.to_str().ok()) else {
        return true;
    };
    let host = headers
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let origin_host = origin.split_once("://").map(|(_, h)| h).unwrap_or(origin);
    !host.is_empty() && origin_host == host
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.append(*k, v.parse().unwrap());
        }
        h
    }

    #[test]
    fn a_write_needs_the_token_or_the_session_with_its_csrf_token_from_this_origin() {
        let auth = Auth::with_token("0123456789abcdef0123");
        let bearer = headers(&[("authorization", "Bearer 0123456789abcdef0123")]);
        assert!(auth.check_write(&bearer, None).is_ok());
        let wrong = headers(&[("authorization", "Bearer 0123456789abcdef0124")]);
        assert!(matches!(
            auth.check_write(&wrong, None),
            Err(ApiError::Unauthorized)
        ));
        // The token as a cookie is no session; a session is what a login handed out.
        let token_cookie = format!("{SESSION_COOKIE}=0123456789abcdef0123");
        let forged = headers(&[("cookie", &token_cookie), ("host", "127.0.0.1:8080")]);
        assert_eq!(auth.caller(&forged), Caller::Anonymous);
        let set = auth.new_session();
        let cookie = set.split(';').next().unwrap().to_string();
        assert!(!cookie.contains(auth.token()));
        let session = headers(&[("cookie", &cookie), ("host", "127.0.0.1:8080")]);
        assert!(auth.check_write(&session, None).is_err(), "no CSRF token");
        assert!(auth.check_write(&session, Some(auth.csrf())).is_ok());
        let cross = headers(&[
            ("cookie", &cookie),
            ("host", "127.0.0.1:8080"),
            ("origin", "http://evil.example"),
        ]);
        assert!(auth.check_write(&cross, Some(auth.csrf())).is_err());
    }

    #[test]
    fn a_public_address_without_a_token_file_is_refused() {
        let config = Config {
            bind: "0.0.0.0:8080".parse().unwrap(),
            db: "unused.db".into(),
            store: "memory://".into(),
            token_file: None,
            private: false,
        };
        let err = Auth::from_config(&config).err().unwrap().to_string();
        assert!(err.contains("--token-file"), "{err}");
        let local = Config {
            bind: "127.0.0.1:0".parse().unwrap(),
            ..config
        };
        let (auth, generated) = Auth::from_config(&local).unwrap();
        assert!(generated && auth.token().len() >= 32);
    }

    #[test]
    fn a_login_code_opens_one_session_once_and_a_private_server_reads_only_for_callers() {
        let auth = Auth::with_token("0123456789abcdef0123").private(true);
        let code = auth.login_code();
        let set = auth.redeem(&code).expect("a fresh code logs in");
        assert!(auth.redeem(&code).is_none(), "a code works once");
        assert!(auth.redeem("not a code").is_none());
        let cookie = set.split(';').next().unwrap().to_string();
        assert!(auth.may_read(&headers(&[("cookie", &cookie)])));
        assert!(!auth.may_read(&HeaderMap::new()));
        assert!(auth.may_read(&headers(&[(
            "authorization",
            "Bearer 0123456789abcdef0123"
        )])));
        assert!(Auth::with_token("0123456789abcdef0123").may_read(&HeaderMap::new()));
        // Sessions are kept up to a bound: the oldest is forgotten first.
        for _ in 0..SESSIONS_KEPT {
            auth.new_session();
        }
        assert!(!auth.may_read(&headers(&[("cookie", &cookie)])));
    }
}
