//! HTTP/1.1 to the chat-completions endpoint: one connection per request, a timeout per
//! exchange, retries with exponential backoff on timeouts, refused connections, 429 and 5xx,
//! and SSE streams assembled into one [`Completion`].

use std::time::Duration;

use ace_core::{Error, ErrorKind, Result, Secret};
use http_body_util::{BodyExt, Full};
use hyper::body::Bytes;
use hyper::header::{self, HeaderName, HeaderValue};
use hyper::{Request, StatusCode};
use hyper_util::rt::TokioIo;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::net::TcpStream;

use super::wire::{ChatChunk, ChatResponse, Completion, error_message};

/// Replies larger than this are refused (a planner reply is a few kilobytes).
const MAX_BODY: usize = 8 << 20;

/// Retry budget and backoff.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Retry {
    /// Retries after the first attempt.
    pub max_retries: u32,
    /// First delay; doubles per retry.
    pub backoff: Duration,
    /// Cap of one delay (a `Retry-After` header is capped too).
    pub max_backoff: Duration,
}

impl Retry {
    /// The delay before retry `n` (0-based).
    pub fn delay(&self, n: u32) -> Duration {
        let factor = 1u32.checked_shl(n.min(20)).unwrap_or(u32::MAX);
        self.backoff.saturating_mul(factor).min(self.max_backoff)
    }
}

#[derive(Clone, PartialEq, Eq)]
struct Endpoint {
    tls: bool,
    host: String,
    port: u16,
    /// The path of `/chat/completions` under the base URL.
    path: String,
}

impl Endpoint {
    fn parse(base_url: &str) -> Result<Endpoint> {
        let bad = |why: &str| {
            Error::config(format!(
                "[planner] (kind = \"openai\") key `base_url`: {why} (found `{base_url}`)"
            ))
        };
        let (tls, rest) = if let Some(r) = base_url.strip_prefix("http://") {
            (false, r)
        } else if let Some(r) = base_url.strip_prefix("https://") {
            (true, r)
        } else {
            return Err(bad("expected an http:// or https:// URL"));
        };
        let (authority, path) = match rest.find('/') {
            Some(i) => (&rest[..i], &rest[i..]),
            None => (rest, ""),
        };
        if authority.is_empty() || authority.contains('@') {
            return Err(bad(
                "expected a host (credentials do not belong in the URL)",
            ));
        }
        let (host, port) = match authority.rsplit_once(':') {
            Some((h, p)) if !h.ends_with(']') || authority.starts_with('[') => {
                let port = p
                    .parse::<u16>()
                    .map_err(|_| bad("the port is not a number"))?;
                (h, port)
            }
            _ => (authority, if tls { 443 } else { 80 }),
        };
        let host = host.trim_start_matches('[').trim_end_matches(']');
        if host.is_empty() {
            return Err(bad("expected a host"));
        }
        Ok(Endpoint {
            tls,
            host: host.to_string(),
            port,
            path: format!("{}/chat/completions", path.trim_end_matches('/')),
        })
    }

    fn authority(&self) -> String {
        let host = if self.host.contains(':') {
            format!("[{}]", self.host)
        } else {
            self.host.clone()
        };
        match (self.tls, self.port) {
            (true, 443) | (false, 80) => host,
            _ => format!("{host}:{}", self.port),
        }
    }
}

/// The HTTP side of the planner.
pub struct HttpClient {
    endpoint: Endpoint,
    headers: Vec<(HeaderName, HeaderValue)>,
    key: Option<Secret>,
    timeout: Duration,
    retry: Retry,
}

impl std::fmt::Debug for HttpClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HttpClient")
            .field(
                "url",
                &format!("{}{}", self.endpoint.authority(), self.endpoint.path),
            )
            .field("tls", &self.endpoint.tls)
            .field(
                "headers",
                &self
                    .headers
                    .iter()
                    .map(|(k, _)| k.as_str())
                    .collect::<Vec<_>>(),
            )
            .field("key", &self.key)
            .field("timeout", &self.timeout)
            .field("retry", &self.retry)
            .finish()
    }
}

/// How one attempt failed.
enum Failure {
    /// Worth another try, after at least this long when the server said so.
    Retry(Error, Option<Duration>),
    /// Final.
    Fatal(Error),
}

impl HttpClient {
    /// A client for `base_url` (no I/O).
    pub fn new(
        base_url: &str,
        headers: &std::collections::BTreeMap<String, String>,
        key: Option<Secret>,
        timeout: Duration,
        retry: Retry,
    ) -> Result<Self> {
        let endpoint = Endpoint::parse(base_url)?;
        if endpoint.tls && !cfg!(feature = "openai-tls") {
            return Err(Error::config(
                "[planner] (kind = \"openai\") key `base_url`: https:// needs ace-backends built with the `openai-tls` cargo feature",
            ));
        }
        let mut hs = Vec::new();
        for (k, v) in headers {
            let name = HeaderName::from_bytes(k.as_bytes()).map_err(|_| {
                Error::config(format!(
                    "[planner] (kind = \"openai\") key `headers`: `{k}` is not a valid header name"
                ))
            })?;
            let mut value = HeaderValue::from_str(v).map_err(|_| {
                Error::config(format!(
                    "[planner] (kind = \"openai\") key `headers.{k}`: not a valid header value"
                ))
            })?;
            value.set_sensitive(true);
            hs.push((name, value));
        }
        Ok(HttpClient {
            endpoint,
            headers: hs,
            key,
            timeout,
            retry,
        })
    }

    /// `POST {base_url}/chat/completions` with `body`, retried per the policy.
    pub async fn chat(&self, body: &[u8], stream: bool) -> Result<Completion> {
        let mut n = 0;
        loop {
            let attempt = tokio::time::timeout(self.timeout, self.attempt(body, stream)).await;
            let failure = match attempt {
                Ok(Ok(c)) => return Ok(c),
                Ok(Err(f)) => f,
                Err(_) => Failure::Retry(
                    Error::new(
                        ErrorKind::Timeout,
                        format!(
                            "the planner server did not answer within {:.1} s",
                            self.timeout.as_secs_f64()
                        ),
                    )
                    .temporary(),
                    None,
                ),
            };
            match failure {
                Failure::Fatal(e) => return Err(e.with_operation("Planner::openai")),
                Failure::Retry(e, _) if n >= self.retry.max_retries => {
                    return Err(e
                        .with_operation("Planner::openai")
                        .with_context("attempts", n + 1));
                }
                Failure::Retry(e, after) => {
                    let delay = after
                        .unwrap_or_else(|| self.retry.delay(n))
                        .min(self.retry.max_backoff);
                    tracing::warn!(error = %e, attempt = n + 1, delay_ms = delay.as_millis() as u64, "planner request failed; retrying");
                    tokio::time::sleep(delay).await;
                    n += 1;
                }
            }
        }
    }

    async fn attempt(&self, body: &[u8], stream: bool) -> Result<Completion, Failure> {
        let addr = (self.endpoint.host.as_str(), self.endpoint.port);
        let tcp = TcpStream::connect(addr).await.map_err(|e| {
            Failure::Retry(
                Error::backend(format!(
                    "cannot connect to the planner server at {}: {e}",
                    self.endpoint.authority()
                ))
                .temporary(),
                None,
            )
        })?;
        let _ = tcp.set_nodelay(true);
        if self.endpoint.tls {
            #[cfg(feature = "openai-tls")]
            {
                let tls = tls::connect(&self.endpoint.host, tcp).await?;
                return self.exchange(tls, body, stream).await;
            }
            #[cfg(not(feature = "openai-tls"))]
            return Err(Failure::Fatal(Error::config(
                "https:// needs ace-backends built with the `openai-tls` cargo feature",
            )));
        }
        self.exchange(tcp, body, stream).await
    }

    async fn exchange<IO>(&self, io: IO, body: &[u8], stream: bool) -> Result<Completion, Failure>
    where
        IO: AsyncRead + AsyncWrite + Unpin + Send + 'static,
    {
        let lost = |e: hyper::Error| {
            Failure::Retry(
                Error::backend(format!("the connection to the planner server failed: {e}"))
                    .temporary(),
                None,
            )
        };
        let (mut sender, conn) = hyper::client::conn::http1::handshake(TokioIo::new(io))
            .await
            .map_err(lost)?;
        let conn = tokio::spawn(conn);
        let _stop_conn = ace_core::spawn::AbortOnDrop::new(conn);

        let mut req = Request::builder()
            .method("POST")
            .uri(&self.endpoint.path)
            .header(header::HOST, self.endpoint.authority())
            .header(header::CONTENT_TYPE, "application/json")
            .header(
                header::ACCEPT,
                if stream {
                    "text/event-stream"
                } else {
                    "application/json"
                },
            );
        if let Some(key) = &self.key {
            let mut v =
                HeaderValue::from_str(&format!("Bearer {}", key.expose())).map_err(|_| {
                    Failure::Fatal(Error::config(
                        "the API key holds characters that cannot go into an HTTP header",
                    ))
                })?;
            v.set_sensitive(true);
            req = req.header(header::AUTHORIZATION, v);
        }
        for (k, v) in &self.headers {
            req = req.header(k, v);
        }
        let req = req
            .body(Full::new(Bytes::copy_from_slice(body)))
            .map_err(|e| Failure::Fatal(Error::unexpected(format!("bad request: {e}"))))?;
        let resp = sender.send_request(req).await.map_err(lost)?;
        let status = resp.status();
        let retry_after = resp
            .headers()
            .get(header::RETRY_AFTER)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<f64>().ok())
            .filter(|s| s.is_finite() && *s >= 0.0)
            // A server's word, not ours: never wait longer than a minute on it.
            .map(|s| Duration::from_secs_f64(s.min(60.0)));
        let is_sse = resp
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v.starts_with("text/event-stream"));
        let mut body = resp.into_body();

        if !status.is_success() {
            let bytes = read_all(&mut body).await.unwrap_or_default();
            let message = error_message(&bytes);
            let e = Error::backend(format!(
                "the planner server answered {status}: {}",
                if message.is_empty() {
                    status
                        .canonical_reason()
                        .unwrap_or("no message")
                        .to_string()
                } else {
                    message
                }
            ))
            .with_context("status", status.as_u16());
            return Err(
                if status == StatusCode::TOO_MANY_REQUESTS
                    || status == StatusCode::REQUEST_TIMEOUT
                    || status.is_server_error()
                {
                    Failure::Retry(e.temporary(), retry_after)
                } else if status == StatusCode::UNAUTHORIZED || status == StatusCode::FORBIDDEN {
                    Failure::Fatal(Error::config(format!(
                        "{e} (check the key in the variable named by `api_key_env`)"
                    )))
                } else {
                    Failure::Fatal(e)
                },
            );
        }

        if stream && is_sse {
            return read_sse(&mut body).await;
        }
        let bytes = read_all(&mut body).await.map_err(|e| {
            Failure::Retry(
                Error::backend(format!("the planner server's reply broke off: {e}")).temporary(),
                None,
            )
        })?;
        let parsed: ChatResponse = serde_json::from_slice(&bytes).map_err(|e| {
            Failure::Fatal(Error::backend(format!(
                "the planner server's reply is not a chat completion ({e}): {}",
                error_message(&bytes)
            )))
        })?;
        Completion::from_response(parsed).ok_or_else(|| {
            Failure::Fatal(Error::backend("the planner server's reply has no choices"))
        })
    }
}

async fn read_all(body: &mut hyper::body::Incoming) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    while let Some(frame) = body.frame().await {
        let frame = frame.map_err(|e| e.to_string())?;
        if let Some(d) = frame.data_ref() {
            if out.len() + d.len() > MAX_BODY {
                return Err(format!("the reply is larger than {MAX_BODY} bytes"));
            }
            out.extend_from_slice(d);
        }
    }
    Ok(out)
}

/// Reads `data: {…}` lines until `data: [DONE]` (or the end of a stream whose last chunk had a
/// `finish_reason`).
async fn read_sse(body: &mut hyper::body::Incoming) -> Result<Completion, Failure> {
    let mut sse = SseAssembler::default();
    while let Some(frame) = body.frame().await {
        let frame = frame.map_err(|e| {
            Failure::Retry(
                Error::backend(format!("the planner server's stream broke off: {e}")).temporary(),
                None,
            )
        })?;
        if let Some(d) = frame.data_ref()
            && sse.feed(d).map_err(Failure::Fatal)?
        {
            return Ok(sse.completion);
        }
    }
    sse.finish().map_err(|e| Failure::Retry(e, None))
}

/// Assembles an SSE byte stream into a [`Completion`].
#[derive(Debug, Default)]
pub struct SseAssembler {
    buf: Vec<u8>,
    total: usize,
    done: bool,
    /// The reply so far.
    pub completion: Completion,
}

impl SseAssembler {
    /// Feeds bytes; `Ok(true)` once `[DONE]` arrived.
    pub fn feed(&mut self, bytes: &[u8]) -> Result<bool> {
        self.total += bytes.len();
        if self.total > MAX_BODY {
            return Err(Error::backend(format!(
                "the planner server's stream is larger than {MAX_BODY} bytes"
            )));
        }
        self.buf.extend_from_slice(bytes);
        while let Some(i) = self.buf.iter().position(|b| *b == b'\n') {
            let line: Vec<u8> = self.buf.drain(..=i).collect();
            self.line(&line)?;
            if self.done {
                return Ok(true);
            }
        }
        Ok(false)
    }

    fn line(&mut self, raw: &[u8]) -> Result<()> {
        let line = String::from_utf8_lossy(raw);
        let line = line.trim_end_matches(['\r', '\n']);
        let Some(data) = line.strip_prefix("data:") else {
            return Ok(()); // comments (": ping"), `event:`, `id:`, blank separators
        };
        let data = data.trim();
        if data == "[DONE]" {
            self.done = true;
            return Ok(());
        }
        if data.is_empty() {
            return Ok(());
        }
        let value: serde_json::Value = serde_json::from_str(data).map_err(|e| {
            Error::backend(format!(
                "the planner server sent a stream chunk that is not JSON ({e}): {}",
                error_message(data.as_bytes())
            ))
        })?;
        if value.get("error").is_some() {
            return Err(Error::backend(format!(
                "the planner server reported an error mid-stream: {}",
                error_message(data.as_bytes())
            )));
        }
        let chunk: ChatChunk = serde_json::from_value(value).map_err(|e| {
            Error::backend(format!(
                "the planner server sent a stream chunk of another shape: {e}"
            ))
        })?;
        self.completion.push_chunk(chunk);
        Ok(())
    }

    /// The reply at the end of the byte stream: an error unless `[DONE]` or a `finish_reason`
    /// arrived (a stream cut short is worth a retry).
    pub fn finish(mut self) -> Result<Completion> {
        if !self.buf.is_empty() {
            let rest = std::mem::take(&mut self.buf);
            self.line(&rest)?;
        }
        if self.done || self.completion.finish_reason.is_some() {
            Ok(self.completion)
        } else {
            Err(
                Error::backend("the planner server's stream ended before the reply was complete")
                    .temporary(),
            )
        }
    }
}

#[cfg(feature = "openai-tls")]
mod tls {
    use std::sync::{Arc, OnceLock};

    use ace_core::Error;
    use tokio::net::TcpStream;
    use tokio_rustls::TlsConnector;
    use tokio_rustls::client::TlsStream;
    use tokio_rustls::rustls::{self, ClientConfig, RootCertStore, pki_types::ServerName};

    use super::Failure;

    fn config() -> Result<Arc<ClientConfig>, Error> {
        static CONFIG: OnceLock<Result<Arc<ClientConfig>, String>> = OnceLock::new();
        CONFIG
            .get_or_init(|| {
                let mut roots = RootCertStore::empty();
                roots.extend(webpki_roots::TLS_SERVER_ROOTS.iter().cloned());
                // ring lacks post-quantum key exchange (hence the deprecation); aws-lc-rs has it
                // but is far heavier to build. Classical key exchange is what the APIs accept.
                #[allow(deprecated)]
                let provider = rustls::crypto::ring::default_provider();
                let mut c = ClientConfig::builder_with_provider(Arc::new(provider))
                    .with_safe_default_protocol_versions()
                    .map_err(|e| e.to_string())?
                    .with_root_certificates(roots)
                    .with_no_client_auth();
                c.alpn_protocols = vec![b"http/1.1".to_vec()];
                Ok(Arc::new(c))
            })
            .clone()
            .map_err(|e| Error::unexpected(format!("TLS set-up failed: {e}")))
    }

    pub(super) async fn connect(
        host: &str,
        tcp: TcpStream,
    ) -> Result<TlsStream<TcpStream>, Failure> {
        let config = config().map_err(Failure::Fatal)?;
        let name = ServerName::try_from(host.to_string()).map_err(|e| {
            Failure::Fatal(Error::config(format!(
                "`{host}` is not a TLS server name: {e}"
            )))
        })?;
        TlsConnector::from(config)
            .connect(name, tcp)
            .await
            .map_err(|e| {
                Failure::Retry(
                    Error::backend(format!("TLS handshake with {host} failed: {e}")).temporary(),
                    None,
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_parse() {
        let e = Endpoint::parse("http://127.0.0.1:8080/v1").unwrap();
        assert_eq!(
            (e.host.as_str(), e.port, e.path.as_str()),
            ("127.0.0.1", 8080, "/v1/chat/completions")
        );
        assert_eq!(e.authority(), "127.0.0.1:8080");
        let e = Endpoint::parse("https://dashscope.example/compatible-mode/v1/").unwrap();
        assert_eq!(
            (e.tls, e.port, e.path.as_str()),
            (true, 443, "/compatible-mode/v1/chat/completions")
        );
        let e = Endpoint::parse("http://[::1]:9000/v1").unwrap();
        assert_eq!((e.host.as_str(), e.port), ("::1", 9000));
        assert_eq!(e.authority(), "[::1]:9000");
        assert!(Endpoint::parse("ftp://x").is_err());
        assert!(Endpoint::parse("http://:80/v1").is_err());
        assert!(Endpoint::parse("http://host:port/v1").is_err());
        assert!(Endpoint::parse("http://user:pw@host/v1").is_err());
    }

    #[test]
    fn backoff_doubles_and_is_capped() {
        let r = Retry {
            max_retries: 5,
            backoff: Duration::from_millis(100),
            max_backoff: Duration::from_millis(500),
        };
        let d: Vec<u128> = (0..5).map(|n| r.delay(n).as_millis()).collect();
        assert_eq!(d, [100, 200, 400, 500, 500]);
        assert_eq!(r.delay(40), Duration::from_millis(500));
    }
}
