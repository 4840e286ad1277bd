//! Planner overhead of `[planner] kind = "openai"`, excluding the model: building a request
//! (system prompt, scene, tools, history) and parsing a reply into checked sub-goals.
//! Goal: ≤ 1 ms per turn.

use std::collections::BTreeMap;

use ace_backends::openai::{
    ChatResponse, Completion, Message, OpenAiConfig, OpenAiPlanner, parse_turn, tools,
};
use ace_core::{ObjectRecord, PixelPoint, PlanRequest};
use criterion::{Criterion, criterion_group, criterion_main};

fn scene(n: usize) -> PlanRequest {
    let objects = (0..n)
        .map(|i| {
            let mut attributes = BTreeMap::new();
            attributes.insert("value".to_string(), (i % 10).to_string());
            attributes.insert("kind".to_string(), "digit".to_string());
            ObjectRecord {
                id: format!("cube_{i}"),
                name: format!("{} cube", i % 10),
                aliases: vec![],
                role: None,
                attributes,
                last_mask: None,
                position: Some(PixelPoint::new(20.0 * i as f32, 100.0)),
                zone: Some("tray".into()),
                ..Default::default()
            }
        })
        .collect();
    PlanRequest::new("make an equation that equals 7")
        .with_objects(objects)
        .with_zones(
            (1..=5)
                .map(|i| format!("slot {i}"))
                .chain(["tray".to_string()])
                .collect(),
        )
}

const REPLY: &str = r#"{"choices":[{"finish_reason":"tool_calls","index":0,"message":{"role":"assistant","content":"",
"tool_calls":[{"type":"function","function":{"name":"PickPlace","arguments":"{\"pick\"\n:{\"object_id\":\"cube_3\"},\"place\"\n:{\"zone\":\"slot 1\"}\n}"},"id":"a"},
{"type":"function","function":{"name":"PickPlace","arguments":"{\"pick\":{\"object_id\":\"cube_11\"},\"place\":{\"zone\":\"slot 2\"}}"},"id":"b"},
{"type":"function","function":{"name":"PickPlace","arguments":"{\"pick\":{\"object_id\":\"cube_4\"},\"place\":{\"zone\":\"slot 3\"}}"},"id":"c"}]}}],
"usage":{"completion_tokens":61,"prompt_tokens":189,"total_tokens":250}}"#;

fn bench(c: &mut Criterion) {
    let planner =
        OpenAiPlanner::with_key(OpenAiConfig::new("http://127.0.0.1:9/v1", "qwen"), None).unwrap();
    let req = scene(16);
    c.bench_function("openai: build request (16 objects)", |b| {
        b.iter(|| {
            let messages: Vec<Message> = planner.plan_messages(&req);
            let t = tools(&req.objects, &req.zones, true, false);
            std::hint::black_box(planner.request_body(&messages, &t))
        })
    });
    c.bench_function("openai: parse reply (3 calls) into sub-goals", |b| {
        b.iter(|| {
            let r: ChatResponse = serde_json::from_str(REPLY).unwrap();
            let completion = Completion::from_response(r).unwrap();
            let turn = parse_turn(&completion);
            let goals: Vec<_> = turn
                .calls
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    ace_skills::parse_call(
                        &c.name,
                        &c.arguments,
                        &format!("s{i}"),
                        &req.objects,
                        &req.zones,
                    )
                })
                .collect();
            std::hint::black_box(goals)
        })
    });
    c.bench_function("openai: one turn (build + parse)", |b| {
        b.iter(|| {
            let messages = planner.plan_messages(&req);
            let t = tools(&req.objects, &req.zones, true, false);
            let body = planner.request_body(&messages, &t);
            let r: ChatResponse = serde_json::from_str(REPLY).unwrap();
            let turn = parse_turn(&Completion::from_response(r).unwrap());
            let n = turn
                .calls
                .iter()
                .filter(|c| {
                    ace_skills::parse_call(&c.name, &c.arguments, "s1", &req.objects, &req.zones)
                        .is_ok()
                })
                .count();
            std::hint::black_box((body.len(), n))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
