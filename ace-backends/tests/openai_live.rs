//! Live tests of `[planner] kind = "openai"` against a real llama-server on 127.0.0.1, with the
//! tiny tool-calling Qwen2 fixture ("real server, fake brain": its argument values are
//! arbitrary, so these tests check protocol and schema validity, never meaning).
//!
//! `cargo xtask setup` (tools/setup-llama-server.sh) builds the server and the fixture into
//! `${ACE_CACHE:-~/.cache/ace}/llama-server-<version>/`; without them these tests fail and say
//! so. With `ACE_RECORD_CASSETTES=1` each test records its exchanges into
//! `tests/cassettes/openai/`, which the unit tests replay without the server.
#![cfg(feature = "openai")]

#[path = "../src/openai/test_support.rs"]
mod test_support;

use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ace_backends::openai::{OpenAiConfig, OpenAiPlanner, names_only_known_objects};
use ace_core::Planner;
use serde_json::{Value, json};
use test_support::*;

const VERSION: &str = "11434.0.0";
const RECORDED_WITH: &str = "llama-server (llama-cpp-bin 11434.0.0 sdist) --jinja, tiny-qwen2-tools fixture (tools/llm/make_fixture.py), Qwen2.5 template";

/// One llama-server at a time: the machine has two cores.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn cache_dir() -> PathBuf {
    let root = std::env::var_os("ACE_CACHE")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(std::env::var_os("HOME").expect("HOME is set")).join(".cache/ace")
        });
    root.join(format!("llama-server-{VERSION}"))
}

/// A llama-server child process, killed (by pid) when dropped.
struct LlamaServer {
    child: Child,
    port: u16,
    log: PathBuf,
}

impl Drop for LlamaServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn get(port: u16, path: &str) -> Option<String> {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(2))).ok()?;
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut out = String::new();
    s.read_to_string(&mut out).ok()?;
    Some(out)
}

impl LlamaServer {
    fn start(chat_template_file: Option<&std::path::Path>) -> LlamaServer {
        let dir = cache_dir();
        let bin = dir.join("bin/llama-server");
        let model = dir.join("fixture/tiny-qwen2-tools.gguf");
        assert!(
            bin.is_file() && model.is_file(),
            "llama-server or its fixture is missing ({} / {}): run `cargo xtask setup` \
             (it runs tools/setup-llama-server.sh, which builds them once into the cache)",
            bin.display(),
            model.display()
        );
        let port = free_port();
        let log = std::env::temp_dir().join(format!("ace-llama-server-{port}.log"));
        let mut cmd = Command::new(&bin);
        cmd.arg("-m")
            .arg(&model)
            .args(["--host", "127.0.0.1", "--port", &port.to_string()])
            .args(["-t", "2", "-c", "4096", "-np", "1", "--jinja", "--no-webui"]);
        if let Some(t) = chat_template_file {
            cmd.arg("--chat-template-file").arg(t);
        }
        let out = std::fs::File::create(&log).unwrap();
        cmd.stdin(Stdio::null())
            .stdout(out.try_clone().unwrap())
            .stderr(out);
        let child = cmd.spawn().expect("cannot start llama-server");
        let mut server = LlamaServer { child, port, log };
        let t = Instant::now();
        loop {
            if let Some(r) = get(port, "/health")
                && r.contains("\"ok\"")
            {
                return server;
            }
            if let Ok(Some(status)) = server.child.try_wait() {
                panic!("llama-server exited ({status}): {}", server.log_tail());
            }
            assert!(
                t.elapsed() < Duration::from_secs(90),
                "llama-server not healthy after 90 s: {}",
                server.log_tail()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    fn log_tail(&self) -> String {
        let s = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = s.lines().collect();
        lines[lines.len().saturating_sub(20)..].join("\n")
    }
}

/// The planner config of the live tests (stored in the cassettes, without `base_url`).
fn planner_config(overrides: Value) -> serde_json::Map<String, Value> {
    let mut m = json!({
        "model": "tiny-qwen2-tools",
        "temperature": 0.0,
        "max_tokens": 160,
        "parallel_tool_calls": false,
        "max_turns": 2,
        "timeout_s": 240.0,
        "max_retries": 1,
        "backoff_ms": 200
    })
    .as_object()
    .unwrap()
    .clone();
    for (k, v) in overrides.as_object().unwrap() {
        m.insert(k.clone(), v.clone());
    }
    m
}

fn recording() -> bool {
    std::env::var("ACE_RECORD_CASSETTES").is_ok_and(|v| v == "1")
}

/// Runs `scenario` against a fresh server, through the recorder when recording.
async fn live<F, Fut>(
    name: &str,
    what: &str,
    overrides: Value,
    template: Option<&std::path::Path>,
    scenario: F,
) where
    F: FnOnce(OpenAiPlanner) -> Fut,
    Fut: std::future::Future<Output = ()>,
{
    let _one = SERIAL.lock().await;
    let server = LlamaServer::start(template);
    let cfg_map = planner_config(overrides);
    let recorder = if recording() {
        Some(Recorder::start(server.port).await)
    } else {
        None
    };
    let base = match &recorder {
        Some(r) => r.base_url.clone(),
        None => format!("http://127.0.0.1:{}/v1", server.port),
    };
    let mut with_url = cfg_map.clone();
    with_url.insert("base_url".into(), Value::String(base));
    let cfg: OpenAiConfig = serde_json::from_value(Value::Object(with_url)).unwrap();
    let planner = OpenAiPlanner::with_key(cfg, None).unwrap();
    let t = Instant::now();
    scenario(planner).await;
    eprintln!("{name}: {:.1} s", t.elapsed().as_secs_f64());
    if let Some(r) = recorder {
        Cassette {
            recorded_with: RECORDED_WITH.into(),
            planner: cfg_map,
            scenario: what.into(),
            exchanges: r.take(),
        }
        .save(name);
    }
    drop(server);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_plan_is_a_well_formed_workflow() {
    live(
        "plan",
        "plan(scene()): a workflow of PickPlace calls",
        json!({}),
        None,
        |p| async move {
            let req = scene();
            let plan = p.plan(&req).await.unwrap();
            assert!(!plan.steps.is_empty());
            assert!(names_only_known_objects(&plan, &req.objects), "{plan:?}");
            for (i, s) in plan.steps.iter().enumerate() {
                assert_eq!(s.id, format!("s{}", i + 1));
            }
        },
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_replan_after_a_failure_report() {
    live(
        "replan",
        "plan(scene()), then replan(failure_replan(plan)): grasp missed on the first step, global scope",
        json!({}),
        None,
        |p| async move {
            let plan = p.plan(&scene()).await.unwrap();
            let req = failure_replan(&plan);
            let revised = p.replan(&req).await.unwrap();
            assert!(names_only_known_objects(&revised, &scene().objects), "{revised:?}");
            let known: Vec<&str> = req.workflow.steps().iter().map(|s| s.goal.id.as_str()).collect();
            assert!(revised.steps.iter().all(|s| !known.contains(&s.id.as_str())), "fresh ids");
        },
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_streaming() {
    live(
        "stream",
        "plan(scene()) with stream = true",
        json!({"stream": true}),
        None,
        |p| async move {
            let plan = p.plan(&scene()).await.unwrap();
            assert!(!plan.steps.is_empty());
            assert!(names_only_known_objects(&plan, &scene().objects));
        },
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_truncated_call_gets_a_repair_then_a_clear_error() {
    live(
        "truncated",
        "plan(scene()) with max_tokens = 20: every call is cut off",
        json!({"max_tokens": 20, "max_turns": 4}),
        None,
        |p| async move {
            let e = p.plan(&scene()).await.unwrap_err().to_string();
            assert!(
                e.contains("repair requests") && e.contains("max_tokens"),
                "{e}"
            );
        },
    )
    .await;
}

/// A ChatML template without tool support: llama-server then drops `tools` silently.
const NO_TOOLS_TEMPLATE: &str = "{%- for message in messages -%}<|im_start|>{{ message.role }}\n{{ message.content }}<|im_end|>\n{%- endfor -%}{%- if add_generation_prompt -%}<|im_start|>assistant\n{%- endif -%}";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_template_without_tools_is_a_clear_error_not_a_hang() {
    let dir = std::env::temp_dir().join(format!("ace-no-tools-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let template = dir.join("chatml-no-tools.jinja");
    std::fs::write(&template, NO_TOOLS_TEMPLATE).unwrap();
    live(
        "no-tool-template",
        "plan(scene()) against a chat template without tool support (tools dropped)",
        json!({"max_tokens": 48, "max_turns": 4}),
        Some(&template),
        |p| async move {
            let t = Instant::now();
            let e = p.plan(&scene()).await.unwrap_err().to_string();
            assert!(t.elapsed() < Duration::from_secs(200));
            assert!(
                e.contains("repair") || e.contains("without calling a tool"),
                "{e}"
            );
        },
    )
    .await;
    let _ = std::fs::remove_dir_all(dir);
}

/// `[planner] kind = "openai"` pointed at the local server drives the MuJoCo loop: the
/// fixture's choices are arbitrary, so this checks that the loop ran, not that it succeeded.
#[cfg(all(feature = "mujoco", feature = "sim-oracle", feature = "mask-ik"))]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_openai_planner_drives_the_mujoco_loop() {
    use ace_core::{BuildContext, Engine, EventKind, Registry, Slot, StackConfig, TaskId};
    let _one = SERIAL.lock().await;
    let server = LlamaServer::start(None);
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/sim-formula-openai.toml"
    );
    let mut cfg = StackConfig::from_file(path).unwrap();
    let mut keys = cfg.slot(Slot::Planner).keys.clone();
    keys.insert(
        "base_url".into(),
        toml::Value::String(format!("http://127.0.0.1:{}/v1", server.port)),
    );
    keys.insert(
        "model".into(),
        toml::Value::String("tiny-qwen2-tools".into()),
    );
    keys.insert("max_tokens".into(), toml::Value::Integer(160));
    keys.insert("max_turns".into(), toml::Value::Integer(3));
    cfg.set_slot(Slot::Planner, "openai", keys);
    cfg.set_slot(Slot::Memory, "in-memory", toml::Table::new());
    cfg.engine.save_frames = false;
    cfg.engine.max_replans = 1;
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let stack = r
        .build(&cfg, &BuildContext::new(cfg.base_dir.clone(), 1))
        .unwrap();
    let mut engine = Engine::new(stack);
    let mut rx = engine.subscribe();
    let summary = engine
        .run(
            TaskId::new("openai-mujoco"),
            "make an equation that equals 7",
        )
        .await
        .unwrap();
    let mut planned = 0;
    let mut stepped = 0;
    while let Ok(e) = rx.try_recv() {
        match e.kind {
            EventKind::Planned { .. } => planned += 1,
            EventKind::StepStarted { .. } => stepped += 1,
            _ => {}
        }
    }
    eprintln!(
        "openai + MuJoCo: {:?}, {planned} plans, {stepped} step attempts",
        summary.status
    );
    assert!(
        planned >= 1,
        "the model's plan never reached the engine: {:?}",
        summary.status
    );
    assert!(
        stepped >= 1,
        "no step of the model's workflow ran: {:?}",
        summary.status
    );
    drop(server);
}
