//! What a model turn contains: the tool calls (from `tool_calls`, or from Hermes-style
//! `<tool_call>` blocks in `content` when a server did not parse them), the text around them
//! with `<think>` blocks stripped, and the problems worth telling the model about.

use super::wire::{Completion, RawCall};

/// One model turn, taken apart.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Turn {
    /// The text the model said, without reasoning and tool-call blocks, trimmed.
    pub text: String,
    /// The tool calls, in order (not yet checked against the tools).
    pub calls: Vec<RawCall>,
    /// The reply hit `max_tokens` (`finish_reason: "length"`).
    pub truncated: bool,
    /// Malformed parts that are not calls (a block that is not JSON, a block cut off), worded
    /// for the model.
    pub problems: Vec<String>,
}

const THINK_OPEN: &str = "<think>";
const THINK_CLOSE: &str = "</think>";
const CALL_OPEN: &str = "<tool_call>";
const CALL_CLOSE: &str = "</tool_call>";

/// Takes a reply apart.
pub fn parse_turn(c: &Completion) -> Turn {
    let truncated = c.finish_reason.as_deref() == Some("length");
    let mut problems = Vec::new();
    let (visible, cut_thinking) = strip_think(&c.content);
    if cut_thinking && c.tool_calls.is_empty() {
        problems.push(if truncated {
            "your reply was cut off by the token limit while you were still thinking; think less and call the tools".to_string()
        } else {
            "your reply ended inside a <think> block without any tool call".to_string()
        });
    }
    let mut calls: Vec<RawCall> = c.tool_calls.clone();
    let (text, block_calls) = take_blocks(&visible, truncated, &mut problems);
    // A server that parsed the calls leaves no blocks; one that did not leaves only blocks.
    if calls.is_empty() {
        calls = block_calls;
    }
    let mut text = text.trim().to_string();
    if calls.is_empty()
        && problems.is_empty()
        && let Some(call) = bare_json_call(&text)
    {
        calls.push(call);
        text.clear();
    }
    Turn {
        text,
        calls,
        truncated,
        problems,
    }
}

/// Removes `<think>…</think>` blocks; a leading `…</think>` (templates that open the block in
/// the prompt) and an unclosed `<think>…` to the end go too. Returns the rest and whether a
/// block was left open.
pub fn strip_think(s: &str) -> (String, bool) {
    let mut rest = s;
    // Qwen3's template can open <think> in the prompt: the reply then starts inside the block.
    if let Some(close) = rest.find(THINK_CLOSE)
        && !rest[..close].contains(THINK_OPEN)
    {
        rest = &rest[close + THINK_CLOSE.len()..];
    }
    let mut out = String::with_capacity(rest.len());
    loop {
        match rest.find(THINK_OPEN) {
            None => {
                out.push_str(rest);
                return (out, false);
            }
            Some(open) => {
                out.push_str(&rest[..open]);
                let inner = &rest[open + THINK_OPEN.len()..];
                match inner.find(THINK_CLOSE) {
                    Some(close) => rest = &inner[close + THINK_CLOSE.len()..],
                    None => return (out, true),
                }
            }
        }
    }
}

fn take_blocks(s: &str, truncated: bool, problems: &mut Vec<String>) -> (String, Vec<RawCall>) {
    let mut text = String::new();
    let mut calls = Vec::new();
    let mut rest = s;
    while let Some(open) = rest.find(CALL_OPEN) {
        text.push_str(&rest[..open]);
        let inner = &rest[open + CALL_OPEN.len()..];
        let (body, next) = match inner.find(CALL_CLOSE) {
            Some(close) => (&inner[..close], &inner[close + CALL_CLOSE.len()..]),
            None => {
                problems.push(if truncated {
                    "your reply was cut off by the token limit inside a <tool_call> block; make the call again, complete and shorter".to_string()
                } else {
                    "a <tool_call> block was not closed with </tool_call>".to_string()
                });
                rest = "";
                break;
            }
        };
        match block_call(body) {
            Ok(call) => calls.push(call),
            Err(why) => problems.push(why),
        }
        rest = next;
    }
    text.push_str(rest);
    (text, calls)
}

/// `{"name": …, "arguments": {…}}` inside a `<tool_call>` block (optionally fenced).
fn block_call(body: &str) -> Result<RawCall, String> {
    let body = unfence(body.trim());
    let v: serde_json::Value = serde_json::from_str(body).map_err(|e| {
        format!(
            "a <tool_call> block is not valid JSON ({e}); write {{\"name\": \"PickPlace\", \"arguments\": {{…}}}}"
        )
    })?;
    call_from_value(&v).ok_or_else(|| {
        "a <tool_call> block needs a string \"name\" and an object \"arguments\"".to_string()
    })
}

fn call_from_value(v: &serde_json::Value) -> Option<RawCall> {
    let name = v.get("name")?.as_str()?.to_string();
    let args = v.get("arguments").or_else(|| v.get("parameters"))?;
    let arguments = match args {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Object(_) => args.to_string(),
        _ => return None,
    };
    Some(RawCall {
        id: String::new(),
        name,
        arguments,
    })
}

/// A reply that is only a call's JSON object (some models skip the tags).
fn bare_json_call(text: &str) -> Option<RawCall> {
    let t = unfence(text);
    if !t.starts_with('{') {
        return None;
    }
    let v: serde_json::Value = serde_json::from_str(t).ok()?;
    call_from_value(&v)
}

fn unfence(s: &str) -> &str {
    let s = s.trim();
    let Some(inner) = s.strip_prefix("```") else {
        return s;
    };
    let inner = inner.strip_prefix("json").unwrap_or(inner);
    inner.strip_suffix("```").unwrap_or(inner).trim()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn content(s: &str, finish: &str) -> Completion {
        Completion {
            content: s.into(),
            finish_reason: Some(finish.into()),
            ..Default::default()
        }
    }

    #[test]
    fn think_blocks_go() {
        assert_eq!(strip_think("<think>hm</think>ok"), ("ok".into(), false));
        assert_eq!(
            strip_think("a<think>x</think>b<think>y</think>c"),
            ("abc".into(), false)
        );
        assert_eq!(
            strip_think("reasoning…</think>\n\nok"),
            ("\n\nok".into(), false)
        );
        assert_eq!(strip_think("ok<think>never closed"), ("ok".into(), true));
        assert_eq!(strip_think("plain"), ("plain".into(), false));
    }

    #[test]
    fn hermes_blocks_become_calls() {
        let t = parse_turn(&content(
            "<think>plan</think>Sure.\n<tool_call>\n{\"name\": \"PickPlace\", \"arguments\": {\"pick\": {\"object_id\": \"a\"}}}\n</tool_call>\n<tool_call>\n```json\n{\"name\": \"MaskInterface\", \"arguments\": \"{}\"}\n```\n</tool_call>",
            "stop",
        ));
        assert_eq!(t.text, "Sure.");
        assert_eq!(t.calls.len(), 2);
        assert_eq!(t.calls[0].name, "PickPlace");
        assert_eq!(t.calls[0].arguments, r#"{"pick":{"object_id":"a"}}"#);
        assert_eq!(t.calls[1].arguments, "{}");
        assert!(t.problems.is_empty());
    }

    #[test]
    fn bad_and_cut_blocks_are_problems() {
        let t = parse_turn(&content("<tool_call>{nope}</tool_call>", "stop"));
        assert!(
            t.calls.is_empty() && t.problems[0].contains("not valid JSON"),
            "{t:?}"
        );
        let t = parse_turn(&content(
            "<tool_call>\n{\"name\": \"PickPlace\", \"argu",
            "length",
        ));
        assert!(t.truncated && t.problems[0].contains("cut off"), "{t:?}");
        let t = parse_turn(&content("<tool_call>{\"name\": 3}</tool_call>", "stop"));
        assert!(t.problems[0].contains("string \"name\""), "{t:?}");
    }

    #[test]
    fn a_bare_json_call_counts() {
        let t = parse_turn(&content(
            "```json\n{\"name\": \"PickPlace\", \"arguments\": {\"pick\": {}}}\n```",
            "stop",
        ));
        assert_eq!(t.calls.len(), 1);
        assert!(t.text.is_empty());
        let t = parse_turn(&content("{\"just\": \"json\"}", "stop"));
        assert!(t.calls.is_empty());
        assert_eq!(t.text, "{\"just\": \"json\"}");
    }
}
