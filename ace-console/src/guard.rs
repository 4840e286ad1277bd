//! Who may talk to the console: requests carry the session token, name one of the console's
//! own hosts (a DNS-rebinding page names its attacker's host), and changes come by `POST` from
//! the console's own origin with the token in a header (a cross-site form can set neither).

use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// The header changes carry the token in.
pub(crate) const TOKEN_HEADER: &str = "x-ace-token";

/// What the guard checks against.
#[derive(Debug, Clone)]
pub(crate) struct Guard {
    pub(crate) token: String,
    /// `host:port` values a request's `Host` may name.
    pub(crate) hosts: Vec<String>,
}

/// Equal without an early exit, so timing does not tell how much of a guess was right.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The `token` query parameter, if any.
fn query_token(query: Option<&str>) -> Option<&str> {
    query?.split('&').find_map(|kv| kv.strip_prefix("token="))
}

fn refuse(status: StatusCode, why: &str) -> Response {
    (
        status,
        [(header::CONTENT_TYPE, "text/plain; charset=utf-8")],
        format!("{why}\n"),
    )
        .into_response()
}

impl Guard {
    /// `Err` with the refusal when `method`, `headers` and `query` may not pass.
    pub(crate) fn check(
        &self,
        method: &Method,
        headers: &HeaderMap,
        query: Option<&str>,
    ) -> Result<(), Response> {
        let host = headers
            .get(header::HOST)
            .and_then(|h| h.to_str().ok())
            .unwrap_or("");
        if !self.hosts.iter().any(|h| h.eq_ignore_ascii_case(host)) {
            return Err(refuse(
                StatusCode::FORBIDDEN,
                "refused: this console answers only to its own address (Host header)",
            ));
        }
        let safe = method == Method::GET || method == Method::HEAD;
        if !safe {
            if let Some(origin) = headers.get(header::ORIGIN) {
                let ok = origin.to_str().ok().is_some_and(|o| {
                    self.hosts
                        .iter()
                        .any(|h| o.eq_ignore_ascii_case(&format!("http://{h}")))
                });
                if !ok {
                    return Err(refuse(
                        StatusCode::FORBIDDEN,
                        "refused: a change must come from the console's own page (Origin header)",
                    ));
                }
            }
            if let Some(site) = headers.get("sec-fetch-site").and_then(|v| v.to_str().ok())
                && site != "same-origin"
                && site != "none"
            {
                return Err(refuse(
                    StatusCode::FORBIDDEN,
                    "refused: a change must come from the console's own page (Sec-Fetch-Site)",
                ));
            }
        }
        // Pages and pictures may carry the token in the URL (links, <img>, EventSource);
        // changes only in the header.
        let given = headers
            .get(TOKEN_HEADER)
            .and_then(|v| v.to_str().ok())
            .or(if safe { query_token(query) } else { None });
        match given {
            Some(t) if same(t.as_bytes(), self.token.as_bytes()) => Ok(()),
            _ => Err(refuse(
                StatusCode::UNAUTHORIZED,
                "refused: open the console with the URL (and its token) that `ace` printed",
            )),
        }
    }
}

/// The middleware: refuses what [`Guard::check`] refuses and sets headers that keep the page
/// out of frames, caches and other sites' referrers.
pub(crate) async fn guard(State(g): State<Guard>, req: Request<Body>, next: Next) -> Response {
    if let Err(refusal) = g.check(req.method(), req.headers(), req.uri().query()) {
        return refusal;
    }
    let mut res = next.run(req).await;
    let h = res.headers_mut();
    for (k, v) in [
        (header::CACHE_CONTROL, "no-store"),
        (header::REFERRER_POLICY, "no-referrer"),
        (header::X_FRAME_OPTIONS, "DENY"),
        (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        (
            header::CONTENT_SECURITY_POLICY,
            "default-src 'self'; img-src 'self'; connect-src 'self'; frame-ancestors 'none'; form-action 'none'",
        ),
    ] {
        h.insert(k, HeaderValue::from_static(v));
    }
    res
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g() -> Guard {
        Guard {
            token: "abc123".into(),
            hosts: vec!["127.0.0.1:9".into(), "localhost:9".into()],
        }
    }

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, v.parse().unwrap());
        }
        h
    }

    fn status(r: Result<(), Response>) -> u16 {
        r.map(|()| 200).unwrap_or_else(|e| e.status().as_u16())
    }

    #[test]
    fn the_token_and_host_are_required() {
        let ok = headers(&[("host", "127.0.0.1:9")]);
        assert_eq!(
            status(g().check(&Method::GET, &ok, Some("token=abc123"))),
            200
        );
        assert_eq!(
            status(g().check(&Method::GET, &ok, Some("x=1&token=abc123"))),
            200
        );
        assert_eq!(status(g().check(&Method::GET, &ok, None)), 401);
        assert_eq!(
            status(g().check(&Method::GET, &ok, Some("token=abc12"))),
            401
        );
        assert_eq!(
            status(g().check(&Method::GET, &ok, Some("token=abc1234"))),
            401
        );
        let rebound = headers(&[("host", "evil.example:9")]);
        assert_eq!(
            status(g().check(&Method::GET, &rebound, Some("token=abc123"))),
            403
        );
        assert_eq!(
            status(g().check(&Method::GET, &HeaderMap::new(), Some("token=abc123"))),
            403
        );
    }

    #[test]
    fn changes_need_the_header_token_and_the_own_origin() {
        let post = |extra: &[(&'static str, &str)]| {
            let mut h = headers(&[("host", "localhost:9")]);
            for (k, v) in extra {
                h.insert(*k, v.parse().unwrap());
            }
            status(g().check(&Method::POST, &h, Some("token=abc123")))
        };
        assert_eq!(
            post(&[]),
            401,
            "the query token does not authorise a change"
        );
        assert_eq!(post(&[(TOKEN_HEADER, "abc123")]), 200);
        assert_eq!(
            post(&[(TOKEN_HEADER, "abc123"), ("origin", "http://localhost:9")]),
            200
        );
        assert_eq!(
            post(&[(TOKEN_HEADER, "abc123"), ("origin", "http://evil.example")]),
            403
        );
        assert_eq!(
            post(&[(TOKEN_HEADER, "abc123"), ("sec-fetch-site", "cross-site")]),
            403
        );
    }
}
