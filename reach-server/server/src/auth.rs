//! Who may call what: bearer tokens with two roles, checked by a tower layer round every RPC.
//!
//! A token is a secret string a client sends as `authorization: Bearer <token>`. Each token has
//! a role: `query` may ask for paths, heuristics, the workspace and statistics; `admin` may also
//! build the graph and read it whole (BuildGraph, GetGraph). Health checks need no token, so
//! that probes and load balancers work without one.
//!
//! Tokens come from a file (`--token-file`: one `ROLE TOKEN` per line, `#` comments) and from
//! the environment (`RLGP_ADMIN_TOKEN`, `RLGP_QUERY_TOKEN`, for a container's secrets). Only
//! their blake3 hashes are kept; a presented token is hashed and compared with every known hash
//! by blake3's constant-time equality, so neither the time taken nor an early exit tells how
//! much of a guess was right.
//!
//! Without tokens the layer lets every call through (a server on loopback for one user).

use std::future::Future;
use std::path::Path;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};

use tonic::codegen::http;

/// Shortest token accepted: 16 characters (a guessable token is no protection).
pub const MIN_TOKEN_LEN: usize = 16;

/// Environment variable holding an `admin` token.
pub const ADMIN_TOKEN_ENV: &str = "RLGP_ADMIN_TOKEN";
/// Environment variable holding a `query` token.
pub const QUERY_TOKEN_ENV: &str = "RLGP_QUERY_TOKEN";

/// What a token allows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    /// Paths, heuristics, the workspace, statistics.
    Query,
    /// Everything `query` may, and BuildGraph and GetGraph.
    Admin,
}

impl Role {
    /// The role's name as token files spell it.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Query => "query",
            Role::Admin => "admin",
        }
    }

    fn parse(s: &str) -> Option<Role> {
        match s {
            "query" => Some(Role::Query),
            "admin" => Some(Role::Admin),
            _ => None,
        }
    }
}

/// The role a call of `path` (`/package.Service/Method`) needs; `None` for health checks.
pub fn role_for(path: &str) -> Option<Role> {
    if path.starts_with("/grpc.health.v1.Health/") {
        return None;
    }
    match path.rsplit('/').next() {
        Some("BuildGraph" | "GetGraph") if path.starts_with("/rlgp.reach.v1.Reachability/") => {
            Some(Role::Admin)
        }
        _ => Some(Role::Query),
    }
}

/// Known tokens (their hashes) and roles.
#[derive(Clone, Default, PartialEq, Eq)]
pub struct Tokens {
    known: Vec<(blake3::Hash, Role)>,
}

impl std::fmt::Debug for Tokens {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Hashes only, and not even those: a count per role is what a log needs.
        let admins = self.known.iter().filter(|(_, r)| *r == Role::Admin).count();
        write!(
            f,
            "Tokens {{ admin: {admins}, query: {} }}",
            self.known.len() - admins
        )
    }
}

/// Why tokens could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TokenError {
    /// The token file could not be read.
    #[error("token file {path}: {message}")]
    Read {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
    /// A line or variable is not `ROLE TOKEN` with a known role and a long enough token.
    #[error("{origin}: {message}")]
    Invalid {
        /// `FILE line N` or the variable's name.
        origin: String,
        /// What is wrong (never the token itself).
        message: String,
    },
}

impl Tokens {
    /// No tokens.
    pub fn new() -> Tokens {
        Tokens::default()
    }

    /// Whether any token is known (then every call but health needs one).
    pub fn is_empty(&self) -> bool {
        self.known.is_empty()
    }

    /// Adds `token` with `role`; `origin` names where it came from in errors.
    ///
    /// # Errors
    /// [`TokenError::Invalid`] for a token shorter than [`MIN_TOKEN_LEN`], with white space or
    /// control characters, or already known.
    pub fn add(&mut self, role: Role, token: &str, origin: &str) -> Result<(), TokenError> {
        let invalid = |message: String| TokenError::Invalid {
            origin: origin.to_owned(),
            message,
        };
        if token.chars().count() < MIN_TOKEN_LEN {
            return Err(invalid(format!(
                "the {} token has {} characters, fewer than {MIN_TOKEN_LEN}: use a long random \
                 one (e.g. `openssl rand -hex 32`)",
                role.as_str(),
                token.chars().count()
            )));
        }
        if token.chars().any(|c| c.is_whitespace() || c.is_control()) {
            return Err(invalid(
                "a token may not hold spaces or control characters".to_owned(),
            ));
        }
        let hash = blake3::hash(token.as_bytes());
        if self.known.iter().any(|(h, _)| *h == hash) {
            return Err(invalid("this token is listed twice".to_owned()));
        }
        self.known.push((hash, role));
        Ok(())
    }

    /// Reads a token file: one `ROLE TOKEN` per line (`admin` or `query`), blank lines and
    /// lines starting with `#` ignored.
    ///
    /// # Errors
    /// [`TokenError`] naming the file and line.
    pub fn add_file(&mut self, path: &Path) -> Result<(), TokenError> {
        let text = std::fs::read_to_string(path).map_err(|e| TokenError::Read {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let origin = format!("token file {} line {}", path.display(), i + 1);
            let mut words = line.split_whitespace();
            let (Some(role), Some(token), None) = (words.next(), words.next(), words.next()) else {
                return Err(TokenError::Invalid {
                    origin,
                    message: "expected `ROLE TOKEN` (ROLE is admin or query)".to_owned(),
                });
            };
            let Some(role) = Role::parse(role) else {
                return Err(TokenError::Invalid {
                    origin,
                    message: format!("unknown role '{}': admin or query", crate::echo::echo(role)),
                });
            };
            self.add(role, token, &origin)?;
        }
        Ok(())
    }

    /// Adds the tokens of [`ADMIN_TOKEN_ENV`] and [`QUERY_TOKEN_ENV`], where set and not empty.
    ///
    /// # Errors
    /// [`TokenError::Invalid`] naming the variable.
    pub fn add_env(&mut self) -> Result<(), TokenError> {
        for (var, role) in [
            (ADMIN_TOKEN_ENV, Role::Admin),
            (QUERY_TOKEN_ENV, Role::Query),
        ] {
            if let Ok(token) = std::env::var(var)
                && !token.is_empty()
            {
                self.add(role, &token, var)?;
            }
        }
        Ok(())
    }

    /// The role of `token`, if it is known. Every known hash is compared, each in constant
    /// time.
    fn role_of(&self, token: &str) -> Option<Role> {
        let hash = blake3::hash(token.as_bytes());
        self.known.iter().fold(
            None,
            |found, (h, role)| if *h == hash { Some(*role) } else { found },
        )
    }

    /// Whether a call with `authorization` (the header's value, if any) may call `path`.
    ///
    /// # Errors
    /// UNAUTHENTICATED without a known bearer token, PERMISSION_DENIED for a token whose role
    /// is not enough; each message says what to do.
    pub fn check(&self, path: &str, authorization: Option<&[u8]>) -> Result<(), tonic::Status> {
        let Some(needed) = role_for(path) else {
            return Ok(());
        };
        if self.known.is_empty() {
            return Ok(());
        }
        let Some(header) = authorization else {
            return Err(tonic::Status::unauthenticated(
                "this server needs a token: send `authorization: Bearer <token>` (lgp and the \
                 Python client read RLGP_TOKEN)",
            ));
        };
        let token = std::str::from_utf8(header)
            .ok()
            .and_then(|h| h.strip_prefix("Bearer "))
            .map(str::trim);
        let Some(token) = token else {
            return Err(tonic::Status::unauthenticated(
                "the authorization header is not `Bearer <token>`",
            ));
        };
        match self.role_of(token) {
            None => Err(tonic::Status::unauthenticated(
                "the token is not one this server knows",
            )),
            Some(role) if role >= needed => Ok(()),
            Some(role) => Err(tonic::Status::permission_denied(format!(
                "a {} token may not call {}: it needs an {} token",
                role.as_str(),
                crate::echo::echo(path.rsplit('/').next().unwrap_or(path)),
                needed.as_str()
            ))),
        }
    }
}

/// The layer: [`Auth`] round a service, checking every call against `tokens`.
#[derive(Debug, Clone, Default)]
pub struct AuthLayer {
    tokens: Arc<Tokens>,
}

impl AuthLayer {
    /// A layer that checks calls against `tokens` (none: every call passes).
    pub fn new(tokens: Tokens) -> AuthLayer {
        AuthLayer {
            tokens: Arc::new(tokens),
        }
    }
}

impl<S> tower::Layer<S> for AuthLayer {
    type Service = Auth<S>;

    fn layer(&self, inner: S) -> Auth<S> {
        Auth {
            inner,
            tokens: Arc::clone(&self.tokens),
        }
    }
}

/// The service [`AuthLayer`] makes.
#[derive(Debug, Clone)]
pub struct Auth<S> {
    inner: S,
    tokens: Arc<Tokens>,
}

impl<S, ReqBody, ResBody> tower::Service<http::Request<ReqBody>> for Auth<S>
where
    S: tower::Service<http::Request<ReqBody>, Response = http::Response<ResBody>>,
    S::Future: Send + 'static,
    S::Error: Send + 'static,
    ResBody: Default + Send + 'static,
{
    type Response = http::Response<ResBody>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, request: http::Request<ReqBody>) -> Self::Future {
        let path = request.uri().path();
        let authorization = request
            .headers()
            .get(http::header::AUTHORIZATION)
            .map(http::HeaderValue::as_bytes);
        match self.tokens.check(path, authorization) {
            Ok(()) => Box::pin(self.inner.call(request)),
            Err(status) => {
                tracing::info!(
                    method = crate::echo::echo(path),
                    code = ?status.code(),
                    "request refused: {}",
                    status.message()
                );
                Box::pin(async move { Ok(status.into_http()) })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ADMIN: &str = "admin-0123456789abcdef";
    const QUERY: &str = "query-0123456789abcdef";

    fn tokens() -> Tokens {
        let mut t = Tokens::new();
        t.add(Role::Admin, ADMIN, "test").unwrap();
        t.add(Role::Query, QUERY, "test").unwrap();
        t
    }

    fn bearer(token: &str) -> Vec<u8> {
        format!("Bearer {token}").into_bytes()
    }

    #[test]
    fn roles_decide_what_each_token_may_call() {
        let t = tokens();
        let path = "/rlgp.reach.v1.Reachability/QueryPath";
        let build = "/rlgp.reach.v1.Reachability/BuildGraph";
        let graph = "/rlgp.reach.v1.Reachability/GetGraph";
        assert!(t.check(path, Some(&bearer(QUERY))).is_ok());
        assert!(t.check(path, Some(&bearer(ADMIN))).is_ok());
        assert!(t.check(build, Some(&bearer(ADMIN))).is_ok());
        for admin_only in [build, graph] {
            let e = t.check(admin_only, Some(&bearer(QUERY))).unwrap_err();
            assert_eq!(e.code(), tonic::Code::PermissionDenied, "{admin_only}");
            assert!(e.message().contains("admin"), "{}", e.message());
        }
        let e = t.check(path, None).unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unauthenticated);
        let e = t
            .check(path, Some(&bearer("not-a-token-we-know")))
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unauthenticated);
        let e = t.check(path, Some(QUERY.as_bytes())).unwrap_err();
        assert!(e.message().contains("Bearer"), "{}", e.message());
        // Health needs no token; without tokens nothing does.
        assert!(t.check("/grpc.health.v1.Health/Check", None).is_ok());
        assert!(Tokens::new().check(build, None).is_ok());
    }

    #[test]
    fn token_files_are_checked_line_by_line() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("tokens");
        std::fs::write(
            &file,
            format!("# lab tokens\n\nadmin {ADMIN}\nquery {QUERY}\n"),
        )
        .unwrap();
        let mut t = Tokens::new();
        t.add_file(&file).unwrap();
        assert_eq!(format!("{t:?}"), "Tokens { admin: 1, query: 1 }");
        for (text, says) in [
            ("root 0123456789abcdef0123\n", "unknown role"),
            ("query short\n", "fewer than 16"),
            ("query\n", "ROLE TOKEN"),
            (&format!("query {QUERY}\nadmin {QUERY}\n") as &str, "twice"),
        ] {
            std::fs::write(&file, text).unwrap();
            let e = Tokens::new().add_file(&file).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("line"), "{text:?}: {e}");
            assert!(!e.contains(QUERY), "an error never shows a token: {e}");
        }
        let e = Tokens::new()
            .add_file(&dir.path().join("missing"))
            .unwrap_err();
        assert!(e.to_string().contains("missing"), "{e}");
    }
}
