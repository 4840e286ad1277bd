//! Unit tests against a scripted local HTTP server, and cassettes recorded from llama-server.

use std::time::{Duration, Instant};

use ace_core::{Delta, ErrorKind, Plan, Planner, ReplanScope, Secret};
use serde_json::{Value, json};

use super::test_support::*;
use super::*;

fn config(base_url: &str) -> OpenAiConfig {
    let mut c = OpenAiConfig::new(base_url, "test-model");
    c.backoff_ms = 5;
    c.max_backoff_ms = 20;
    c.timeout_s = 5.0;
    c
}

fn planner(base_url: &str) -> OpenAiPlanner {
    OpenAiPlanner::with_key(config(base_url), None).unwrap()
}

const GOOD: &str = r#"{"pick": {"object_id": "cube_1"}, "place": {"zone": "slot 1"}}"#;
const GOOD2: &str = r#"{"pick": {"object_id": "cube_plus"}, "place": {"zone": "slot 2"}}"#;

fn good_turn() -> Reply {
    json_reply(
        200,
        &tool_completion(&[("PickPlace", GOOD)], json!(null), "tool_calls"),
    )
}

fn done_turn() -> Reply {
    json_reply(200, &text_completion("Planned.", "stop"))
}

/// The tool and user messages of a request, as text.
fn said(req: &Served) -> Vec<(String, String)> {
    req.json()["messages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            (
                m["role"].as_str().unwrap_or("").to_string(),
                match &m["content"] {
                    Value::String(s) => s.clone(),
                    other => other.to_string(),
                },
            )
        })
        .collect()
}

async fn plan_with(replies: Vec<Reply>) -> (ace_core::Result<Plan>, Vec<Served>) {
    let server = ScriptedServer::start(replies).await;
    let p = planner(&server.base_url);
    let out = p.plan(&scene()).await;
    (out, server.requests())
}

// ------------------------------------------------------------------------------------------
// Shapes real servers return

#[tokio::test]
async fn a_plan_is_the_sequence_of_pickplace_calls() {
    let (plan, reqs) = plan_with(vec![
        good_turn(),
        json_reply(
            200,
            &tool_completion(&[("PickPlace", GOOD2)], json!(""), "tool_calls"),
        ),
        done_turn(),
    ])
    .await;
    let plan = plan.unwrap();
    assert_eq!(plan.steps.len(), 2);
    assert_eq!(plan.steps[0].id, "s1");
    assert_eq!(plan.steps[1].id, "s2");
    assert_eq!(plan.steps[0].pick.object_id.as_deref(), Some("cube_1"));
    assert_eq!(plan.message.as_deref(), Some("Planned."));
    assert_eq!(reqs.len(), 3);
    // The request: model, tools with the scene's ids as enums, system prompt with the scene.
    let body = reqs[0].json();
    assert_eq!(body["model"], "test-model");
    assert_eq!(body["tool_choice"], "auto");
    assert_eq!(body["tools"][1]["function"]["name"], "PickPlace");
    let params = &body["tools"][1]["function"]["parameters"];
    let ids = &params["properties"]["pick"]["properties"]["object_id"]["enum"];
    assert_eq!(ids, &json!(["cube_1", "cube_2", "cube_plus", "cube_3"]));
    let places = params["properties"]["place"]["anyOf"].as_array().unwrap();
    assert_eq!(
        places.len(),
        3,
        "zone, onto, next_to; no image point without vision"
    );
    assert_eq!(places[0]["properties"]["zone"]["enum"][0], "slot 1");
    let sys = said(&reqs[0])[0].1.clone();
    assert!(
        sys.contains("`cube_plus`: + cube (kind=operator, value=+)"),
        "{sys}"
    );
    assert!(
        sys.contains("at pixel (180, 180), in tray") && sys.contains("Zones: slot 1"),
        "{sys}"
    );
    // The second request carries the call and its result.
    let m = &reqs[1].json()["messages"];
    let n = m.as_array().unwrap().len();
    assert_eq!(m[n - 2]["role"], "assistant");
    assert_eq!(m[n - 2]["content"], Value::Null);
    assert_eq!(m[n - 2]["tool_calls"][0]["id"], "id0");
    assert_eq!(m[n - 1]["role"], "tool");
    assert_eq!(m[n - 1]["tool_call_id"], "id0");
    assert!(
        m[n - 1]["content"]
            .as_str()
            .unwrap()
            .starts_with("Recorded as step s1")
    );
}

#[tokio::test]
async fn several_calls_in_one_turn_and_arbitrary_whitespace() {
    let spaced =
        "{\n\"pick\"\n:\t{ \"object_id\" :\"cube_2\" } ,\r\n \"place\":{\"zone\"\n:\"slot 3\"}\n}";
    let (plan, reqs) = plan_with(vec![
        json_reply(
            200,
            &tool_completion(
                &[("PickPlace", GOOD), ("PickPlace", spaced)],
                json!(""),
                "tool_calls",
            ),
        ),
        done_turn(),
    ])
    .await;
    let plan = plan.unwrap();
    assert_eq!(plan.steps.len(), 2);
    assert_eq!(plan.steps[1].pick.object_id.as_deref(), Some("cube_2"));
    let msgs = said(&reqs[1]);
    assert_eq!(msgs.iter().filter(|(r, _)| r == "tool").count(), 2);
}

#[tokio::test]
async fn arguments_as_an_object_are_accepted() {
    let body = json!({"choices": [{"finish_reason": "tool_calls", "message": {"content": null,
        "tool_calls": [{"id": "x", "type": "function", "function": {"name": "PickPlace",
        "arguments": {"pick": {"object_id": "cube_3"}, "place": {"zone": "slot 1"}}}}]}}]});
    let (plan, _) = plan_with(vec![json_reply(200, &body), done_turn()]).await;
    assert_eq!(
        plan.unwrap().steps[0].pick.object_id.as_deref(),
        Some("cube_3")
    );
}

#[tokio::test]
async fn hermes_blocks_and_think_blocks_in_content() {
    let content = format!(
        "<think>The user wants 1 + 2.</think>\n<tool_call>\n{{\"name\": \"PickPlace\", \"arguments\": {GOOD}}}\n</tool_call>\n<tool_call>\n{{\"name\": \"PickPlace\", \"arguments\": {GOOD2}}}\n</tool_call>"
    );
    let (plan, reqs) = plan_with(vec![
        json_reply(200, &text_completion(&content, "stop")),
        json_reply(
            200,
            &text_completion("<think>done?</think>All set.", "stop"),
        ),
    ])
    .await;
    let plan = plan.unwrap();
    assert_eq!(plan.steps.len(), 2);
    assert_eq!(plan.message.as_deref(), Some("All set."));
    // The calls go back as proper tool_calls, the thinking does not.
    let m = &reqs[1].json()["messages"];
    let asst = m
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["role"] == "assistant")
        .unwrap();
    assert_eq!(asst["tool_calls"].as_array().unwrap().len(), 2);
    assert!(!asst.to_string().contains("think"), "{asst}");
}

#[tokio::test]
async fn reasoning_content_is_ignored() {
    let mut body = tool_completion(&[("PickPlace", GOOD)], json!(null), "tool_calls");
    body["choices"][0]["message"]["reasoning_content"] = json!("Let me think about <tool_call> …");
    let (plan, _) = plan_with(vec![json_reply(200, &body), done_turn()]).await;
    assert_eq!(plan.unwrap().steps.len(), 1);
}

#[tokio::test]
async fn mask_interface_is_answered_grounded_not_executed() {
    let (plan, reqs) = plan_with(vec![
        json_reply(
            200,
            &tool_completion(&[("MaskInterface", GOOD)], json!(null), "tool_calls"),
        ),
        good_turn(),
        done_turn(),
    ])
    .await;
    assert_eq!(plan.unwrap().steps.len(), 1);
    let tool = said(&reqs[1])
        .into_iter()
        .rfind(|(r, _)| r == "tool")
        .unwrap()
        .1;
    assert!(tool.starts_with("Grounded; not executed"), "{tool}");
}

#[tokio::test]
async fn streaming_deltas_are_assembled() {
    // The shape llama-server streams: role first, then the call's name, then argument pieces.
    let args = GOOD;
    let mut events = vec![
        json!({"choices": [{"index": 0, "delta": {"role": "assistant", "content": null}}]}).to_string(),
        json!({"choices": [{"index": 0, "delta": {"tool_calls": [{"index": 0, "id": "abc", "type": "function",
            "function": {"name": "PickPlace", "arguments": ""}}]}}]})
        .to_string(),
    ];
    for piece in args.as_bytes().chunks(7) {
        events.push(
            json!({"choices": [{"index": 0, "delta": {"tool_calls": [{"index": 0,
                "function": {"arguments": std::str::from_utf8(piece).unwrap()}}]}}]})
            .to_string(),
        );
    }
    events.push(
        json!({"choices": [{"index": 0, "delta": {}, "finish_reason": "tool_calls"}]}).to_string(),
    );
    events.push("[DONE]".into());
    let server = ScriptedServer::start(vec![
        sse_reply(&events),
        sse_reply(&[
            json!({"choices": [{"delta": {"content": "Do"}}]}).to_string(),
            json!({"choices": [{"delta": {"content": "ne."}, "finish_reason": "stop"}]})
                .to_string(),
            "[DONE]".into(),
        ]),
    ])
    .await;
    let mut c = config(&server.base_url);
    c.stream = true;
    let p = OpenAiPlanner::with_key(c, None).unwrap();
    let plan = p.plan(&scene()).await.unwrap();
    assert_eq!(plan.steps.len(), 1);
    assert_eq!(plan.message.as_deref(), Some("Done."));
    let reqs = server.requests();
    assert_eq!(reqs[0].json()["stream"], true);
    assert!(
        reqs[0]
            .head
            .to_lowercase()
            .contains("accept: text/event-stream")
    );
    assert_eq!(reqs[1].json()["messages"][2]["tool_calls"][0]["id"], "abc");
}

#[test]
fn sse_assembler_handles_split_lines_crlf_and_comments() {
    let mut a = SseAssembler::default();
    let text = ": keep-alive\r\n\r\ndata: {\"choices\":[{\"delta\":{\"tool_calls\":[{\"index\":1,\"id\":\"b\",\"function\":{\"name\":\"PickPlace\",\"arguments\":\"{}\"}}]}}]}\r\n\r\ndata: {\"choices\":[{\"delta\":{\"tool_calls\":[{\"index\":0,\"id\":\"a\",\"function\":{\"name\":\"MaskInterface\",\"arguments\":\"{\\\"x\\\"\"}}]}}]}\n\ndata: {\"choices\":[{\"delta\":{},\"finish_reason\":\"length\"}]}\n\ndata: [DONE]\n\n";
    let mut done = false;
    for b in text.as_bytes().chunks(5) {
        done = a.feed(b).unwrap();
        if done {
            break;
        }
    }
    assert!(done);
    let c = a.completion;
    assert_eq!(c.tool_calls.len(), 2);
    assert_eq!(
        (
            c.tool_calls[0].id.as_str(),
            c.tool_calls[0].arguments.as_str()
        ),
        ("a", "{\"x\"")
    );
    assert_eq!(c.tool_calls[1].name, "PickPlace");
    assert_eq!(c.finish_reason.as_deref(), Some("length"));
    // Without [DONE] but with a finish_reason the reply is complete; without either it is not.
    let mut a = SseAssembler::default();
    a.feed(b"data: {\"choices\":[{\"delta\":{\"content\":\"x\"},\"finish_reason\":\"stop\"}]}")
        .unwrap();
    assert_eq!(a.finish().unwrap().content, "x");
    let mut a = SseAssembler::default();
    a.feed(b"data: {\"choices\":[{\"delta\":{\"content\":\"x\"}}]}\n")
        .unwrap();
    assert!(a.finish().unwrap_err().to_string().contains("ended before"));
}

// ------------------------------------------------------------------------------------------
// Malformed output: each case gets a repair round (then a valid call) or a clear error

enum Expect {
    /// The bad turn is answered with an error for the model; the next valid call is taken.
    Repair(&'static str),
    /// A clear error containing this text, without a repair.
    Fails(&'static str),
}

fn malformed_cases() -> Vec<(&'static str, Reply, Expect)> {
    use Expect::*;
    let tc = |name: &str, args: &str, finish: &str| {
        json_reply(200, &tool_completion(&[(name, args)], json!(null), finish))
    };
    let text = |t: &str, finish: &str| json_reply(200, &text_completion(t, finish));
    let sse =
        |events: &[&str]| sse_reply(&events.iter().map(|e| e.to_string()).collect::<Vec<_>>());
    vec![
        (
            "arguments not JSON",
            tc("PickPlace", "{pick: cube_1}", "tool_calls"),
            Repair("are not valid"),
        ),
        (
            "unknown tool",
            tc("MoveArm", GOOD, "tool_calls"),
            Repair("unknown tool `MoveArm`"),
        ),
        (
            "empty tool name",
            tc("", GOOD, "tool_calls"),
            Repair("unknown tool"),
        ),
        (
            "missing place",
            tc(
                "PickPlace",
                r#"{"pick": {"object_id": "cube_1"}}"#,
                "tool_calls",
            ),
            Repair("missing field `place`"),
        ),
        (
            "object not on the table",
            tc(
                "PickPlace",
                r#"{"pick": {"object_id": "cube_9"}, "place": {"zone": "slot 1"}}"#,
                "tool_calls",
            ),
            Repair("no object `cube_9`"),
        ),
        (
            "zone that does not exist",
            tc(
                "PickPlace",
                r#"{"pick": {"object_id": "cube_1"}, "place": {"zone": "slot 9"}}"#,
                "tool_calls",
            ),
            Repair("no zone `slot 9`"),
        ),
        (
            "two place targets",
            tc(
                "PickPlace",
                r#"{"pick": {"object_id": "cube_1"}, "place": {"zone": "slot 1", "onto": {"object_id": "cube_2"}}}"#,
                "tool_calls",
            ),
            Repair("exactly one"),
        ),
        (
            "onto itself",
            tc(
                "PickPlace",
                r#"{"pick": {"object_id": "cube_1"}, "place": {"onto": {"object_id": "cube_1"}}}"#,
                "tool_calls",
            ),
            Repair("onto itself"),
        ),
        (
            "unknown argument",
            tc(
                "PickPlace",
                r#"{"pick": {"object_id": "cube_1"}, "place": {"zone": "slot 1"}, "speed": 3}"#,
                "tool_calls",
            ),
            Repair("unknown field `speed`"),
        ),
        (
            "arguments an array",
            tc("PickPlace", "[1, 2]", "tool_calls"),
            Repair("are not valid"),
        ),
        (
            "arguments empty",
            tc("PickPlace", "", "tool_calls"),
            Repair("are not valid"),
        ),
        (
            "next_to without relation",
            tc(
                "PickPlace",
                r#"{"pick": {"object_id": "cube_1"}, "place": {"next_to": {"object_id": "cube_2"}}}"#,
                "tool_calls",
            ),
            Repair("needs a `relation`"),
        ),
        (
            "negative point",
            tc(
                "PickPlace",
                r#"{"pick": {"object_id": "cube_1"}, "place": {"point": [-4, 2]}}"#,
                "tool_calls",
            ),
            Repair("non-negative"),
        ),
        (
            "truncated call at length",
            tc("PickPlace", r#"{"pick": {"object_id": "cu"#, "length"),
            Repair("cut off by the token limit"),
        ),
        (
            "function null",
            json_reply(
                200,
                &json!({"choices": [{"finish_reason": "tool_calls", "message": {"content": "", "tool_calls": [{"id": "z", "type": "function", "function": null}]}}]}),
            ),
            Repair("unknown tool"),
        ),
        (
            "hermes block not JSON",
            text("<tool_call>\n{\"name\": PickPlace}\n</tool_call>", "stop"),
            Repair("not valid JSON"),
        ),
        (
            "hermes block unclosed at length",
            text(
                "<tool_call>\n{\"name\": \"PickPlace\", \"arguments\": {\"pick\"",
                "length",
            ),
            Repair("cut off by the token limit inside a <tool_call>"),
        ),
        (
            "hermes block without name",
            text("<tool_call>{\"arguments\": {}}</tool_call>", "stop"),
            Repair("string \\\"name\\\""),
        ),
        (
            "unclosed think at length",
            text("<think>I should pick the", "length"),
            Repair("still thinking"),
        ),
        (
            "text only",
            text("I would move the cubes.", "stop"),
            Repair("no step was planned"),
        ),
        (
            "message null",
            json_reply(
                200,
                &json!({"choices": [{"finish_reason": "stop", "message": null}]}),
            ),
            Repair("no step was planned"),
        ),
        (
            "empty reply at length",
            text("", "length"),
            Repair("cut off by the token limit before any tool call"),
        ),
        (
            "no choices",
            json_reply(200, &json!({"choices": []})),
            Fails("has no choices"),
        ),
        (
            "body not JSON",
            raw_reply(
                200,
                &[("content-type", "text/html")],
                "<html>proxy error</html>",
            ),
            Fails("not a chat completion"),
        ),
        (
            "choices of another type",
            json_reply(200, &json!({"choices": "none"})),
            Fails("not a chat completion"),
        ),
        (
            "stream chunk not JSON",
            sse(&["{\"choices\": [", "[DONE]"]),
            Fails("not JSON"),
        ),
        (
            "error mid-stream",
            sse(&[r#"{"error": {"message": "model crashed"}}"#]),
            Fails("model crashed"),
        ),
    ]
}

#[tokio::test]
async fn malformed_outputs_get_a_repair_round_or_a_clear_error() {
    let cases = malformed_cases();
    assert!(cases.len() >= 20, "{} cases", cases.len());
    for (name, bad, expect) in cases {
        let streamed = name.contains("stream");
        let replies = match expect {
            Expect::Repair(_) => vec![bad, good_turn(), done_turn()],
            Expect::Fails(_) => vec![bad],
        };
        let server = ScriptedServer::start(replies).await;
        let mut c = config(&server.base_url);
        c.stream = streamed;
        c.max_retries = 0;
        let p = OpenAiPlanner::with_key(c, None).unwrap();
        let out = p.plan(&scene()).await;
        let reqs = server.requests();
        match expect {
            Expect::Repair(needle) => {
                let plan = out.unwrap_or_else(|e| panic!("{name}: {e}"));
                assert_eq!(plan.steps.len(), 1, "{name}");
                assert_eq!(plan.steps[0].id, "s1", "{name}");
                let repair = reqs[1].json()["messages"].to_string();
                assert!(repair.contains("Error:"), "{name}: {repair}");
                assert!(
                    repair.contains(needle),
                    "{name}: `{needle}` not in {repair}"
                );
            }
            Expect::Fails(needle) => {
                let e = out.expect_err(name).to_string();
                assert!(e.contains(needle), "{name}: `{needle}` not in {e}");
                assert_eq!(reqs.len(), 1, "{name}");
            }
        }
    }
}

#[tokio::test]
async fn repairs_are_bounded_then_the_error_says_why() {
    let bad = || {
        json_reply(
            200,
            &tool_completion(
                &[("PickPlace", r#"{"pick": {"object_id": "cube_9"}}"#)],
                json!(null),
                "tool_calls",
            ),
        )
    };
    let (out, reqs) = plan_with(vec![bad(), bad(), bad(), bad(), bad()]).await;
    let e = out.unwrap_err();
    assert_eq!(
        reqs.len(),
        3,
        "max_repairs = 2: the first try and two repairs"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("still invalid after 2 repair requests"),
        "{msg}"
    );
    assert!(msg.contains("missing field `place`"), "{msg}");
}

#[tokio::test]
async fn a_server_that_drops_tools_gives_a_clear_error() {
    let t = || {
        json_reply(
            200,
            &text_completion("Hello! How can I help you today?", "stop"),
        )
    };
    let (out, reqs) = plan_with(vec![t(), t(), t(), t()]).await;
    let e = out.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
    assert_eq!(reqs.len(), 3);
    let msg = e.to_string();
    assert!(
        msg.contains("without calling a tool") && msg.contains("--jinja"),
        "{msg}"
    );
}

#[tokio::test]
async fn a_truncated_call_gets_a_repair_then_a_clear_error() {
    let cut = || {
        json_reply(
            200,
            &tool_completion(&[("PickPlace", r#"{"pick": {"obj"#)], json!(""), "length"),
        )
    };
    let (out, reqs) = plan_with(vec![cut(), cut(), cut()]).await;
    let msg = out.unwrap_err().to_string();
    assert_eq!(reqs.len(), 3);
    assert!(
        said(&reqs[1])
            .iter()
            .any(|(r, t)| r == "tool" && t.contains("cut off by the token limit"))
    );
    assert!(msg.contains("raise `max_tokens`"), "{msg}");
}

// ------------------------------------------------------------------------------------------
// HTTP: retries, backoff, errors

#[tokio::test]
async fn retries_429_and_5xx_with_backoff() {
    let server = ScriptedServer::start(vec![
        raw_reply(
            429,
            &[("retry-after", "0")],
            r#"{"error": {"message": "slow down"}}"#,
        ),
        raw_reply(503, &[], "overloaded"),
        raw_reply(500, &[], r#"{"error": {"message": "oops"}}"#),
        good_turn(),
        done_turn(),
    ])
    .await;
    let p = planner(&server.base_url);
    let t = Instant::now();
    let plan = p.plan(&scene()).await.unwrap();
    assert_eq!(plan.steps.len(), 1);
    assert_eq!(server.requests().len(), 5);
    // Backoff 5 ms, 10 ms (Retry-After 0 first): short, but not zero.
    assert!(
        t.elapsed() >= Duration::from_millis(15),
        "{:?}",
        t.elapsed()
    );
}

#[tokio::test]
async fn retries_are_bounded_and_the_error_names_the_status() {
    let server = ScriptedServer::start(vec![
        raw_reply(502, &[], "bad gateway"),
        raw_reply(502, &[], "bad gateway"),
        raw_reply(502, &[], "bad gateway"),
        raw_reply(502, &[], "bad gateway"),
        raw_reply(502, &[], "never reached"),
    ])
    .await;
    let e = planner(&server.base_url).plan(&scene()).await.unwrap_err();
    assert_eq!(server.requests().len(), 4, "first try + max_retries = 3");
    assert!(e.is_retryable());
    let msg = e.to_string();
    assert!(msg.contains("502") && msg.contains("bad gateway"), "{msg}");
}

#[tokio::test]
async fn a_4xx_is_reported_with_the_servers_message_and_not_retried() {
    let server = ScriptedServer::start(vec![
        json_reply(400, &json!({"error": {"code": 400, "message": "tools param requires --jinja flag", "type": "invalid_request_error"}})),
        good_turn(),
    ])
    .await;
    let e = planner(&server.base_url).plan(&scene()).await.unwrap_err();
    assert_eq!(server.requests().len(), 1);
    assert_eq!(e.kind(), ErrorKind::Backend);
    assert!(!e.is_retryable());
    let msg = e.to_string();
    assert!(
        msg.contains("400") && msg.contains("tools param requires --jinja flag"),
        "{msg}"
    );
    // vLLM's shape.
    let server = ScriptedServer::start(vec![json_reply(
        400,
        &json!({"object": "error", "message": "\"auto\" tool choice requires --enable-auto-tool-choice", "code": 400}),
    )])
    .await;
    let msg = planner(&server.base_url)
        .plan(&scene())
        .await
        .unwrap_err()
        .to_string();
    assert!(msg.contains("--enable-auto-tool-choice"), "{msg}");
}

#[tokio::test]
async fn a_401_points_at_the_key() {
    let server = ScriptedServer::start(vec![json_reply(
        401,
        &json!({"error": {"message": "Incorrect API key"}}),
    )])
    .await;
    let e = planner(&server.base_url).plan(&scene()).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::ConfigInvalid);
    assert!(e.to_string().contains("api_key_env"), "{e}");
}

#[tokio::test]
async fn connection_refused_is_retried_until_the_server_is_up() {
    // A port nobody listens on, then a server on it after the first refusals.
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let mut c = config(&format!("http://127.0.0.1:{port}/v1"));
    c.backoff_ms = 40;
    c.max_backoff_ms = 80;
    c.max_retries = 6;
    let p = OpenAiPlanner::with_key(c.clone(), None).unwrap();
    let late = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(60)).await;
        let l = tokio::net::TcpListener::bind(("127.0.0.1", port))
            .await
            .unwrap();
        ScriptedServer::on(l, vec![good_turn(), done_turn()])
    });
    let plan = p.plan(&scene()).await.unwrap();
    assert_eq!(plan.steps.len(), 1);
    drop(late.await.unwrap());
    // Nobody ever there: a clear, retryable error after the retries.
    c.max_retries = 1;
    let e = OpenAiPlanner::with_key(c, None)
        .unwrap()
        .plan(&scene())
        .await
        .unwrap_err();
    assert!(e.is_retryable());
    assert!(e.to_string().contains("cannot connect"), "{e}");
}

#[tokio::test]
async fn a_dropped_connection_and_a_timeout_are_retried() {
    let server = ScriptedServer::start(vec![
        Reply::Drop,
        Reply::Hang(Duration::from_secs(3)),
        good_turn(),
        done_turn(),
    ])
    .await;
    let mut c = config(&server.base_url);
    c.timeout_s = 0.3;
    let plan = OpenAiPlanner::with_key(c, None)
        .unwrap()
        .plan(&scene())
        .await
        .unwrap();
    assert_eq!(plan.steps.len(), 1);
    assert_eq!(server.requests().len(), 4);

    let server = ScriptedServer::start(vec![Reply::Hang(Duration::from_secs(3))]).await;
    let mut c = config(&server.base_url);
    c.timeout_s = 0.2;
    c.max_retries = 0;
    let e = OpenAiPlanner::with_key(c, None)
        .unwrap()
        .plan(&scene())
        .await
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert!(e.is_retryable());
}

// ------------------------------------------------------------------------------------------
// Revisions

#[tokio::test]
async fn replan_sends_reports_as_tool_messages_and_feedback_as_user_messages() {
    let first = plan_with(vec![
        json_reply(
            200,
            &tool_completion(
                &[("PickPlace", GOOD), ("PickPlace", GOOD2)],
                json!(null),
                "tool_calls",
            ),
        ),
        done_turn(),
    ])
    .await
    .0
    .unwrap();
    let mut req = failure_replan(&first);
    req.context.dialogue = vec![ace_core::memory::DialogueTurn {
        speaker: ace_core::memory::Speaker::User,
        text: req.context.instruction.clone(),
    }];
    let server = ScriptedServer::start(vec![
        json_reply(
            200,
            &tool_completion(
                &[(
                    "PickPlace",
                    r#"{"pick": {"object_id": "cube_2"}, "place": {"zone": "slot 1"}}"#,
                )],
                json!(null),
                "tool_calls",
            ),
        ),
        done_turn(),
    ])
    .await;
    let p = planner(&server.base_url);
    let plan = p.replan(&req).await.unwrap();
    assert_eq!(plan.steps.len(), 1);
    assert_eq!(plan.steps[0].id, "s3", "ids continue after the workflow's");
    let reqs = server.requests();
    let m = reqs[0].json()["messages"].clone();
    let roles: Vec<&str> = m
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["role"].as_str().unwrap())
        .collect();
    assert_eq!(roles, ["system", "user", "assistant", "tool", "user"]);
    assert_eq!(
        m[1]["content"], "make an equation that equals 3",
        "the instruction once"
    );
    assert_eq!(m[2]["tool_calls"][0]["function"]["name"], "PickPlace");
    let args: Value = serde_json::from_str(
        m[2]["tool_calls"][0]["function"]["arguments"]
            .as_str()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(
        args,
        json!({"pick": {"object_id": "cube_1"}, "place": {"zone": "slot 1"}})
    );
    assert_eq!(m[3]["tool_call_id"], m[2]["tool_calls"][0]["id"]);
    assert!(
        m[3]["content"]
            .as_str()
            .unwrap()
            .contains("\"outcome\":\"grasp-missed\"")
    );
    let ask = m[4]["content"].as_str().unwrap();
    assert!(
        ask.contains("s1 [active]")
            && ask.contains("s2 [pending]")
            && ask.contains("Revise the rest"),
        "{ask}"
    );

    // Feedback, local scope: a user message; one call ends the revision.
    let mut req = failure_replan(&first);
    req.delta = Delta::Feedback {
        step_id: "s1".into(),
        text: "use the 2 instead".into(),
    };
    req.scope = ReplanScope::Local;
    req.history.clear();
    req.context.dialogue = vec![ace_core::memory::DialogueTurn {
        speaker: ace_core::memory::Speaker::User,
        text: "use the 2 instead".into(),
    }];
    let server = ScriptedServer::start(vec![json_reply(
        200,
        &tool_completion(
            &[(
                "PickPlace",
                r#"{"pick": {"object_id": "cube_2"}, "place": {"zone": "slot 1"}}"#,
            )],
            json!(null),
            "tool_calls",
        ),
    )])
    .await;
    let plan = planner(&server.base_url).replan(&req).await.unwrap();
    assert_eq!(plan.steps[0].pick.object_id.as_deref(), Some("cube_2"));
    let reqs = server.requests();
    assert_eq!(reqs.len(), 1);
    let msgs = said(&reqs[0]);
    let users: Vec<&String> = msgs
        .iter()
        .filter(|(r, _)| r == "user")
        .map(|(_, t)| t)
        .collect();
    assert_eq!(users.len(), 2, "{users:?}");
    assert!(
        users[1].contains("said: \"use the 2 instead\"")
            && users[1].contains("Revise the active step s1")
    );
}

#[tokio::test]
async fn a_global_revision_may_leave_nothing_to_do() {
    let first = Plan::new(vec![
        ace_skills::parse_call("PickPlace", GOOD, "s1", &scene().objects, &scene().zones)
            .unwrap()
            .goal,
    ]);
    let server = ScriptedServer::start(vec![done_turn()]).await;
    let plan = planner(&server.base_url)
        .replan(&failure_replan(&first))
        .await
        .unwrap();
    assert!(plan.steps.is_empty());
}

// ------------------------------------------------------------------------------------------
// Config, registry, secrets, vision

#[tokio::test]
async fn the_key_is_sent_but_never_shown() {
    let server = ScriptedServer::start(vec![good_turn(), done_turn()]).await;
    let mut c = config(&server.base_url);
    c.headers
        .insert("x-lab".into(), "hidden-header-value".into());
    let p = OpenAiPlanner::with_key(c, Some(Secret::new("sk-very-secret"))).unwrap();
    let dbg = format!("{p:?}");
    assert!(
        !dbg.contains("sk-very-secret") && !dbg.contains("hidden-header-value"),
        "{dbg}"
    );
    assert!(dbg.contains("redacted") && dbg.contains("x-lab"), "{dbg}");
    p.plan(&scene()).await.unwrap();
    let head = server.requests()[0].head.to_lowercase();
    assert!(
        head.contains("authorization: bearer sk-very-secret"),
        "{head}"
    );
    assert!(head.contains("x-lab: hidden-header-value"));
    let e = OpenAiPlanner::new({
        let mut c = config("http://127.0.0.1:1/v1");
        c.api_key_env = Some("ACE_TEST_OPENAI_KEY_SURELY_UNSET".into());
        c
    })
    .unwrap_err();
    assert!(
        e.to_string().contains("ACE_TEST_OPENAI_KEY_SURELY_UNSET"),
        "{e}"
    );
}

#[test]
fn registered_with_a_typed_config() {
    use ace_core::{BuildContext, Registry, Slot, SlotConfig};
    let mut r = Registry::new();
    register(&mut r);
    assert!(r.kinds(Slot::Planner).contains(&"openai".to_string()));
    let ctx = BuildContext::new(".", 0);
    let err = |t: toml::Table| match r
        .build_planner(&SlotConfig::new(Slot::Planner, "openai", t), &ctx)
    {
        Ok(_) => panic!("built"),
        Err(e) => e.to_string(),
    };
    let keys: toml::Table = toml::from_str(
        "base_url = \"http://127.0.0.1:8080/v1\"\nmodel = \"qwen\"\nstream = true\nchat_template_kwargs = { enable_thinking = false }\nextra_body = { top_k = 20 }\n",
    )
    .unwrap();
    let p = r
        .build_planner(&SlotConfig::new(Slot::Planner, "openai", keys), &ctx)
        .unwrap();
    assert_eq!(p.info().kind, "openai");
    let bad: toml::Table =
        toml::from_str("base_url = \"http://x/v1\"\nmodel = \"m\"\nmax_token = 3\n").unwrap();
    let e = err(bad);
    assert!(e.contains("max_token") && e.contains("max_tokens"), "{e}");
    let missing: toml::Table = toml::from_str("model = \"m\"\n").unwrap();
    let e = err(missing);
    assert!(e.contains("base_url"), "{e}");
    for (bad, key) in [
        ("base_url = \"ftp://x\"\nmodel = \"m\"", "base_url"),
        ("base_url = \"http://x/v1\"\nmodel = \"\"", "model"),
        (
            "base_url = \"http://x/v1\"\nmodel = \"m\"\ntemperature = 9.0",
            "temperature",
        ),
        (
            "base_url = \"http://x/v1\"\nmodel = \"m\"\ntimeout_s = 0.0",
            "timeout_s",
        ),
        (
            "base_url = \"http://x/v1\"\nmodel = \"m\"\nheaders = { \"bad header\" = \"v\" }",
            "headers",
        ),
    ] {
        let t: toml::Table = toml::from_str(bad).unwrap();
        let e = err(t);
        assert!(e.contains(key), "{key}: {e}");
    }
    #[cfg(not(feature = "openai-tls"))]
    {
        let t: toml::Table = toml::from_str("base_url = \"https://x/v1\"\nmodel = \"m\"").unwrap();
        let e = err(t);
        assert!(e.contains("openai-tls"), "{e}");
    }
}

#[tokio::test]
async fn the_request_carries_template_kwargs_extra_fields_and_the_frame() {
    let server = ScriptedServer::start(vec![good_turn(), done_turn()]).await;
    let mut c = config(&server.base_url);
    c.vision = true;
    c.tool_choice = ToolChoice::Required;
    c.chat_template_kwargs =
        Some(serde_json::from_value(json!({"enable_thinking": false})).unwrap());
    c.extra_body = serde_json::from_value(json!({"top_k": 20})).unwrap();
    let p = OpenAiPlanner::with_key(c, None).unwrap();
    assert!(p.info().has(ace_core::Capability::Vision));
    let mut req = scene();
    req.frame = Some(std::sync::Arc::new(ace_core::Frame::from_rgb(
        "front",
        1,
        image::RgbImage::from_pixel(4, 3, image::Rgb([200, 10, 10])),
    )));
    p.plan(&req).await.unwrap();
    let body = server.requests()[0].json();
    assert_eq!(
        body["chat_template_kwargs"],
        json!({"enable_thinking": false})
    );
    assert_eq!(body["top_k"], 20);
    assert_eq!(body["tool_choice"], "required");
    let user = &body["messages"][1]["content"];
    assert_eq!(user[0]["type"], "text");
    assert!(
        user[1]["image_url"]["url"]
            .as_str()
            .unwrap()
            .starts_with("data:image/png;base64,iVBORw0KGgo")
    );
}

#[test]
fn base64_matches_the_standard() {
    assert_eq!(base64(b""), "");
    assert_eq!(base64(b"f"), "Zg==");
    assert_eq!(base64(b"fo"), "Zm8=");
    assert_eq!(base64(b"foo"), "Zm9v");
    assert_eq!(base64(b"foobar"), "Zm9vYmFy");
}

// ------------------------------------------------------------------------------------------
// Cassettes recorded from llama-server (tests/openai_live.rs records them)

async fn replay(name: &str) -> (Cassette, OpenAiPlanner, Replayer) {
    let c = Cassette::load(name);
    let r = Replayer::start(&c).await;
    let cfg: OpenAiConfig = serde_json::from_value(c.config_json(&r.base_url)).unwrap();
    (c, OpenAiPlanner::with_key(cfg, None).unwrap(), r)
}

fn assert_replayed(c: &Cassette, r: &Replayer) {
    let (mismatches, served) = r.finish();
    assert!(mismatches.is_empty(), "{}", mismatches.join("\n"));
    assert_eq!(
        served,
        c.exchanges.len(),
        "every recorded exchange is replayed"
    );
}

#[tokio::test]
async fn cassette_plan() {
    let (c, p, r) = replay("plan").await;
    let plan = p.plan(&scene()).await.unwrap();
    assert!(!plan.steps.is_empty());
    assert!(names_only_known_objects(&plan, &scene().objects));
    assert_replayed(&c, &r);
}

#[tokio::test]
async fn cassette_replan_after_failure() {
    let (c, p, r) = replay("replan").await;
    let plan = p.plan(&scene()).await.unwrap();
    let revised = p.replan(&failure_replan(&plan)).await.unwrap();
    assert!(names_only_known_objects(&revised, &scene().objects));
    assert_replayed(&c, &r);
}

#[tokio::test]
async fn cassette_stream() {
    let (c, p, r) = replay("stream").await;
    assert!(p.config().stream);
    let plan = p.plan(&scene()).await.unwrap();
    assert!(!plan.steps.is_empty());
    assert_replayed(&c, &r);
}

#[tokio::test]
async fn cassette_truncated() {
    let (c, p, r) = replay("truncated").await;
    let e = p.plan(&scene()).await.unwrap_err().to_string();
    assert!(e.contains("max_tokens"), "{e}");
    assert_replayed(&c, &r);
}

#[tokio::test]
async fn cassette_no_tool_template() {
    let (c, p, r) = replay("no-tool-template").await;
    let e = p.plan(&scene()).await.unwrap_err().to_string();
    assert!(
        e.contains("repair") || e.contains("without calling a tool"),
        "{e}"
    );
    assert_replayed(&c, &r);
}

#[test]
fn the_example_stack_decodes() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/sim-formula-openai.toml");
    let stack = ace_core::StackConfig::from_file(&path).unwrap();
    let slot = stack.slot(ace_core::Slot::Planner);
    assert_eq!(slot.kind, "openai");
    let cfg: OpenAiConfig = slot.decode().unwrap();
    cfg.validate().unwrap();
    assert!(!cfg.parallel_tool_calls);
}
