//! Who may write: the token, the dashboard's session, and cross-site requests.
//!
//! Reading is open to whoever can reach the address, which is loopback unless the user gives a
//! token file. Every write (submitting, cancelling, users' SQL) needs the token, one of two
//! ways:
//! - a script sends `Authorization: Bearer TOKEN`;
//! - a browser logs in once (`/login?token=…`, the link `evovis serve` prints), which sets an
//!   HttpOnly, SameSite=Strict cookie; its writes must also carry the page's CSRF token (a form
//!   field or the `X-CSRF-Token` header, which pages send) and, if the browser says where the
//!   request came from (`Origin`), come from this server. A cross-site form can send the cookie
//!   neither way, nor know the CSRF token.
//!
//! Ray's job API was open to anyone and became a remote code execution CVE; here a server on a
//! non-loopback address without a token file does not start.

use crate::error::ApiError;
use crate::Config;
use anyhow::Context;
use axum::http::{header, HeaderMap};
use rand::Rng;

pub const SESSION_COOKIE: &str = "evovis_session";
pub const CSRF_HEADER: &str = "x-csrf-token";

/// The token writes need, and the CSRF token the dashboard's pages carry.
#[derive(Clone)]
pub struct Auth {
    token: String,
    csrf: String,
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
    /// An `Auth` with this token (tests and embedders).
    pub fn with_token(token: &str) -> Auth {
        Auth {
            token: token.to_string(),
            csrf: random_hex(16),
        }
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
                Ok((Auth::with_token(token), false))
            }
            None => {
                anyhow::ensure!(
                    config.bind.ip().is_loopback(),
                    "--bind {}: not a loopback address, so anyone who reaches it could submit and cancel jobs; give --token-file FILE (a secret of 16 or more characters)",
                    config.bind
                );
                Ok((Auth::with_token(&random_hex(24)), true))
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
        headers
            .get_all(header::COOKIE)
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(';'))
            .filter_map(|c| c.trim().split_once('='))
            .any(|(name, value)| name == SESSION_COOKIE && same(value, &self.token))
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

    /// The `Set-Cookie` value of a session.
    pub fn session_cookie(&self) -> String {
        format!(
            "{SESSION_COOKIE}={}; HttpOnly; SameSite=Strict; Path=/",
            self.token
        )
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
        let cookie = format!("{SESSION_COOKIE}=0123456789abcdef0123");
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
}
