//! Test support shared by the unit tests and `tests/openai_live.rs` (included there by path):
//! a scripted HTTP server on 127.0.0.1, cassettes (recorded exchanges, replayed with request
//! bodies matched) and a recording proxy in front of a real server. Every server binds port 0,
//! serves a bounded script and stops by itself.
#![allow(dead_code, missing_docs)]

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use ace_core::memory::ObjectRecord;
use ace_core::{
    Delta, Outcome, PixelPoint, Plan, PlanRequest, ReplanRequest, ReplanScope, StepReport, Workflow,
};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// How long a scripted server waits for the next connection before it stops.
const IDLE: Duration = Duration::from_secs(20);

/// One scripted reply.
#[derive(Debug, Clone)]
pub enum Reply {
    /// These bytes, verbatim (a whole HTTP response).
    Http(Vec<u8>),
    /// Read the request, then say nothing for this long.
    Hang(Duration),
    /// Read the request and close the connection without a reply.
    Drop,
}

/// A request the server received.
#[derive(Debug, Clone)]
pub struct Served {
    pub head: String,
    pub body: Vec<u8>,
}

impl Served {
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or(Value::Null)
    }
}

/// A `200 OK` JSON response.
pub fn json_reply(status: u16, body: &Value) -> Reply {
    raw_reply(
        status,
        &[("content-type", "application/json")],
        &body.to_string(),
    )
}

/// A response with a status, headers and body.
pub fn raw_reply(status: u16, headers: &[(&str, &str)], body: &str) -> Reply {
    let mut s = format!("HTTP/1.1 {status} X\r\n");
    for (k, v) in headers {
        s.push_str(&format!("{k}: {v}\r\n"));
    }
    s.push_str(&format!(
        "content-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    ));
    Reply::Http(s.into_bytes())
}

/// An SSE response, one chunked-encoding chunk per event (`data: …\n\n`).
pub fn sse_reply(events: &[String]) -> Reply {
    let mut s = String::from(
        "HTTP/1.1 200 OK\r\ncontent-type: text/event-stream\r\ntransfer-encoding: chunked\r\nconnection: close\r\n\r\n",
    );
    for e in events {
        let chunk = format!("data: {e}\n\n");
        s.push_str(&format!("{:x}\r\n{chunk}\r\n", chunk.len()));
    }
    s.push_str("0\r\n\r\n");
    Reply::Http(s.into_bytes())
}

/// A chat completion with tool calls `(name, arguments)` and `content`.
pub fn tool_completion(calls: &[(&str, &str)], content: Value, finish: &str) -> Value {
    let calls: Vec<Value> = calls
        .iter()
        .enumerate()
        .map(|(i, (n, a))| {
            serde_json::json!({"id": format!("id{i}"), "type": "function",
                "function": {"name": n, "arguments": a}})
        })
        .collect();
    serde_json::json!({"id": "chatcmpl-1", "object": "chat.completion", "choices": [{"index": 0,
        "finish_reason": finish, "message": {"role": "assistant", "content": content, "tool_calls": calls}}]})
}

/// A chat completion with text only.
pub fn text_completion(text: &str, finish: &str) -> Value {
    serde_json::json!({"choices": [{"index": 0, "finish_reason": finish,
        "message": {"role": "assistant", "content": text}}]})
}

async fn read_request(s: &mut TcpStream) -> Option<Served> {
    let mut buf = Vec::new();
    let mut tmp = [0u8; 4096];
    let head_end = loop {
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            break i + 4;
        }
        let n = tokio::time::timeout(IDLE, s.read(&mut tmp))
            .await
            .ok()?
            .ok()?;
        if n == 0 {
            return None;
        }
        buf.extend_from_slice(&tmp[..n]);
    };
    let head = String::from_utf8_lossy(&buf[..head_end]).to_string();
    let len = head
        .lines()
        .find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.trim()
                .eq_ignore_ascii_case("content-length")
                .then(|| v.trim().parse::<usize>().ok())?
        })
        .unwrap_or(0);
    while buf.len() < head_end + len {
        let n = tokio::time::timeout(IDLE, s.read(&mut tmp))
            .await
            .ok()?
            .ok()?;
        if n == 0 {
            break;
        }
        buf.extend_from_slice(&tmp[..n]);
    }
    Some(Served {
        head,
        body: buf[head_end..].to_vec(),
    })
}

/// A scripted server: one connection per reply, in order, then it stops (also when dropped).
pub struct ScriptedServer {
    pub base_url: String,
    pub port: u16,
    served: Arc<Mutex<Vec<Served>>>,
    handle: tokio::task::JoinHandle<()>,
}

impl Drop for ScriptedServer {
    fn drop(&mut self) {
        self.handle.abort();
    }
}

impl ScriptedServer {
    pub async fn start(replies: Vec<Reply>) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        Self::on(listener, replies)
    }

    /// Serves on a listener bound elsewhere (e.g. late, to test refused connections).
    pub fn on(listener: TcpListener, replies: Vec<Reply>) -> Self {
        let port = listener.local_addr().unwrap().port();
        let served = Arc::new(Mutex::new(Vec::new()));
        let log = served.clone();
        let handle = tokio::spawn(async move {
            for reply in replies {
                let Ok(Ok((mut s, _))) = tokio::time::timeout(IDLE, listener.accept()).await else {
                    break;
                };
                let Some(req) = read_request(&mut s).await else {
                    break;
                };
                log.lock().unwrap().push(req);
                match reply {
                    Reply::Http(bytes) => {
                        let _ = s.write_all(&bytes).await;
                        let _ = s.shutdown().await;
                    }
                    // The next connection is served meanwhile.
                    Reply::Hang(d) => {
                        tokio::spawn(async move {
                            tokio::time::sleep(d).await;
                            drop(s);
                        });
                    }
                    Reply::Drop => {}
                }
            }
        });
        ScriptedServer {
            base_url: format!("http://127.0.0.1:{port}/v1"),
            port,
            served,
            handle,
        }
    }

    /// The requests served so far.
    pub fn requests(&self) -> Vec<Served> {
        self.served.lock().unwrap().clone()
    }
}

// ------------------------------------------------------------------------------------------
// Cassettes

/// Recorded exchanges with a real server.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Cassette {
    /// Server, version and model it came from.
    pub recorded_with: String,
    /// The planner config (without `base_url`).
    pub planner: serde_json::Map<String, Value>,
    /// What the test did.
    pub scenario: String,
    /// In order.
    pub exchanges: Vec<Exchange>,
}

/// One request and the server's raw response.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Exchange {
    /// The request body, as JSON.
    pub request: Value,
    /// The whole HTTP response, verbatim.
    pub response: String,
}

impl Cassette {
    pub fn load(name: &str) -> Cassette {
        let path = cassette_path(name);
        let text = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("cannot read cassette {}: {e}", path.display()));
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("bad cassette {name}: {e}"))
    }

    pub fn save(&self, name: &str) {
        let path = cassette_path(name);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let text = serde_json::to_string_pretty(self).unwrap();
        std::fs::write(&path, text + "\n").unwrap();
    }

    /// The planner config with `base_url` set.
    pub fn config_json(&self, base_url: &str) -> Value {
        let mut m = self.planner.clone();
        m.insert("base_url".into(), Value::String(base_url.into()));
        Value::Object(m)
    }
}

pub fn cassette_path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/cassettes/openai")
        .join(format!("{name}.json"))
}

/// Replays a cassette: each request body must equal the recorded one (as JSON); a mismatch is
/// answered 418 and reported by `mismatches`.
pub struct Replayer {
    pub base_url: String,
    mismatches: Arc<Mutex<Vec<String>>>,
    served: Arc<Mutex<usize>>,
    handle: tokio::task::JoinHandle<()>,
}

impl Drop for Replayer {
    fn drop(&mut self) {
        self.handle.abort();
    }
}

impl Replayer {
    pub async fn start(c: &Cassette) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let port = listener.local_addr().unwrap().port();
        let mismatches = Arc::new(Mutex::new(Vec::new()));
        let mm = mismatches.clone();
        let exchanges = c.exchanges.clone();
        let served = Arc::new(Mutex::new(0));
        let count = served.clone();
        let handle = tokio::spawn(async move {
            for (i, ex) in exchanges.iter().enumerate() {
                let Ok(Ok((mut s, _))) = tokio::time::timeout(IDLE, listener.accept()).await else {
                    break;
                };
                let Some(req) = read_request(&mut s).await else {
                    break;
                };
                *count.lock().unwrap() += 1;
                let got = req.json();
                if got != ex.request {
                    mm.lock().unwrap().push(format!(
                        "exchange {i}: request body differs from the cassette\n  got:      {got}\n  recorded: {}",
                        ex.request
                    ));
                    let _ = s
                        .write_all(b"HTTP/1.1 418 X\r\ncontent-length: 17\r\nconnection: close\r\n\r\ncassette mismatch")
                        .await;
                    break;
                }
                let _ = s.write_all(ex.response.as_bytes()).await;
                let _ = s.shutdown().await;
            }
        });
        Replayer {
            base_url: format!("http://127.0.0.1:{port}/v1"),
            mismatches,
            served,
            handle,
        }
    }

    /// Mismatches so far, and how many exchanges were served.
    pub fn finish(&self) -> (Vec<String>, usize) {
        (
            self.mismatches.lock().unwrap().clone(),
            *self.served.lock().unwrap(),
        )
    }
}

/// A recording proxy: forwards each request to `upstream` verbatim (with `connection: close`)
/// and records the body and the raw response. Stops when dropped.
pub struct Recorder {
    pub base_url: String,
    pub exchanges: Arc<Mutex<Vec<Exchange>>>,
    handle: tokio::task::JoinHandle<()>,
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.handle.abort();
    }
}

impl Recorder {
    pub async fn start(upstream_port: u16) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let port = listener.local_addr().unwrap().port();
        let exchanges = Arc::new(Mutex::new(Vec::new()));
        let ex = exchanges.clone();
        let handle = tokio::spawn(async move {
            loop {
                let Ok((mut s, _)) = listener.accept().await else {
                    break;
                };
                let Some(req) = read_request(&mut s).await else {
                    continue;
                };
                let head: Vec<&str> = req
                    .head
                    .trim_end()
                    .lines()
                    .filter(|l| !l.to_ascii_lowercase().starts_with("connection:"))
                    .collect();
                let mut out = head.join("\r\n").into_bytes();
                out.extend_from_slice(b"\r\nconnection: close\r\n\r\n");
                out.extend_from_slice(&req.body);
                let Ok(mut up) = TcpStream::connect(("127.0.0.1", upstream_port)).await else {
                    break;
                };
                let _ = up.write_all(&out).await;
                let mut resp = Vec::new();
                let _ = up.read_to_end(&mut resp).await;
                let exchange = Exchange {
                    request: req.json(),
                    response: String::from_utf8_lossy(&resp).to_string(),
                };
                // For debugging a recording that fails: every exchange as it happens.
                if let Some(path) = std::env::var_os("ACE_RECORDER_DUMP") {
                    use std::io::Write as _;
                    if let Ok(mut f) = std::fs::OpenOptions::new()
                        .create(true)
                        .append(true)
                        .open(path)
                    {
                        let _ = writeln!(
                            f,
                            "{}",
                            serde_json::to_string(&exchange).unwrap_or_default()
                        );
                    }
                }
                ex.lock().unwrap().push(exchange);
                let _ = s.write_all(&resp).await;
                let _ = s.shutdown().await;
            }
        });
        Recorder {
            base_url: format!("http://127.0.0.1:{port}/v1"),
            exchanges,
            handle,
        }
    }

    pub fn take(&self) -> Vec<Exchange> {
        std::mem::take(&mut *self.exchanges.lock().unwrap())
    }
}

// ------------------------------------------------------------------------------------------
// The scene the tests plan on

fn object(id: &str, name: &str, value: &str, kind: &str, x: f32, zone: &str) -> ObjectRecord {
    let mut attributes = BTreeMap::new();
    attributes.insert("value".to_string(), value.to_string());
    attributes.insert("kind".to_string(), kind.to_string());
    ObjectRecord {
        id: id.into(),
        name: name.into(),
        aliases: vec![],
        role: None,
        attributes,
        last_mask: None,
        position: Some(PixelPoint::new(x, 180.0)),
        zone: Some(zone.into()),
        ..Default::default()
    }
}

/// Four cubes and three slots; the instruction asks for an equation.
pub fn scene() -> PlanRequest {
    PlanRequest::new("make an equation that equals 3")
        .with_objects(vec![
            object("cube_1", "1 cube", "1", "digit", 60.0, "tray"),
            object("cube_2", "2 cube", "2", "digit", 120.0, "tray"),
            object("cube_plus", "+ cube", "+", "operator", 180.0, "tray"),
            object("cube_3", "3 cube", "3", "digit", 240.0, "tray"),
        ])
        .with_zones(vec![
            "slot 1".into(),
            "slot 2".into(),
            "slot 3".into(),
            "tray".into(),
        ])
}

/// After `plan`, the first step's grasp missed: a global revision with the report.
pub fn failure_replan(plan: &Plan) -> ReplanRequest {
    let mut workflow = Workflow::new(plan.steps.clone());
    workflow.activate();
    let first = &plan.steps[0];
    let report = StepReport {
        step_id: first.id.clone(),
        description: first.describe(),
        outcome: Outcome::GraspMissed,
        attempt: 1,
        ticks: 120,
        grounding_score: 0.9,
    };
    ReplanRequest::new(
        scene(),
        workflow,
        Delta::Outcome {
            report: report.clone(),
        },
        ReplanScope::Global,
    )
    .with_history(vec![report])
}
