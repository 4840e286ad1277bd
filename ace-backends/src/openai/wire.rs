//! The chat-completions wire shapes: what is sent and what servers answer (non-streamed and SSE).
//!
//! Responses are read leniently: every field a server may leave out is optional, `arguments` may
//! be a JSON string (the standard) or an object (some servers), and unknown fields are ignored.

use serde::{Deserialize, Serialize};
use serde_json::Value;

/// One message of the conversation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Message {
    /// `system`, `user`, `assistant` or `tool`.
    pub role: &'static str,
    /// Text, or text and an image for multimodal models; `null` beside tool calls.
    pub content: Option<Content>,
    /// The assistant's tool calls.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub tool_calls: Vec<ToolCall>,
    /// For `role: "tool"`: the call this result answers.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tool_call_id: Option<String>,
}

impl Message {
    /// A system message.
    pub fn system(text: impl Into<String>) -> Self {
        Self::text("system", text)
    }
    /// A user message.
    pub fn user(text: impl Into<String>) -> Self {
        Self::text("user", text)
    }
    /// An assistant message with text only.
    pub fn assistant(text: impl Into<String>) -> Self {
        Self::text("assistant", text)
    }
    /// An assistant turn that called tools (`content` null when it said nothing).
    pub fn assistant_calls(text: Option<String>, calls: Vec<ToolCall>) -> Self {
        Message {
            role: "assistant",
            content: text.filter(|t| !t.is_empty()).map(Content::Text),
            tool_calls: calls,
            tool_call_id: None,
        }
    }
    /// The result of one tool call.
    pub fn tool(call_id: impl Into<String>, text: impl Into<String>) -> Self {
        Message {
            role: "tool",
            content: Some(Content::Text(text.into())),
            tool_calls: Vec::new(),
            tool_call_id: Some(call_id.into()),
        }
    }
    fn text(role: &'static str, text: impl Into<String>) -> Self {
        Message {
            role,
            content: Some(Content::Text(text.into())),
            tool_calls: Vec::new(),
            tool_call_id: None,
        }
    }
}

/// A message's content.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Content {
    /// Plain text.
    Text(String),
    /// Parts: text and images.
    Parts(Vec<Part>),
}

/// One part of a multimodal message.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Part {
    /// Text.
    Text {
        /// The text.
        text: String,
    },
    /// An image, as a `data:` URL.
    ImageUrl {
        /// `{"url": "data:image/png;base64,…"}`.
        image_url: ImageUrl,
    },
}

/// The URL of an image part.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImageUrl {
    /// `data:image/png;base64,…`.
    pub url: String,
}

/// A tool call as sent back in the history.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ToolCall {
    /// The call's id (the server's, or one made up when it gave none).
    pub id: String,
    /// Always `"function"`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    /// Name and arguments.
    pub function: FunctionCall,
}

impl ToolCall {
    /// A function call.
    pub fn function(
        id: impl Into<String>,
        name: impl Into<String>,
        arguments: impl Into<String>,
    ) -> Self {
        ToolCall {
            id: id.into(),
            kind: "function",
            function: FunctionCall {
                name: name.into(),
                arguments: arguments.into(),
            },
        }
    }
}

/// A function's name and its arguments as a JSON string.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FunctionCall {
    /// The tool name.
    pub name: String,
    /// The arguments, a JSON object serialised as a string.
    pub arguments: String,
}

/// The request body of `POST /chat/completions`.
#[derive(Debug, Serialize)]
pub struct ChatRequest<'a> {
    /// The model.
    pub model: &'a str,
    /// The conversation.
    pub messages: &'a [Message],
    /// The tools, `{"type": "function", "function": {…}}`.
    pub tools: &'a [Value],
    /// `"auto"` or `"required"`.
    pub tool_choice: &'a str,
    /// Several calls per turn allowed.
    pub parallel_tool_calls: bool,
    /// Sampling temperature.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f32>,
    /// Token budget of the reply.
    pub max_tokens: u32,
    /// SSE streaming.
    pub stream: bool,
    /// Template switches (Qwen3 `enable_thinking`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chat_template_kwargs: Option<&'a serde_json::Map<String, Value>>,
    /// Extra top-level fields.
    #[serde(flatten)]
    pub extra: &'a serde_json::Map<String, Value>,
}

/// A non-streamed response.
#[derive(Debug, Deserialize)]
pub struct ChatResponse {
    /// The choices; the first is used.
    #[serde(default)]
    pub choices: Vec<Choice>,
}

/// One choice of a non-streamed response.
#[derive(Debug, Deserialize)]
pub struct Choice {
    /// The assistant message.
    #[serde(default)]
    pub message: Option<ResponseMessage>,
    /// `stop`, `tool_calls`, `length`, …
    #[serde(default)]
    pub finish_reason: Option<String>,
}

/// The assistant message of a response.
#[derive(Debug, Default, Deserialize)]
pub struct ResponseMessage {
    /// Text (may be null or `""` beside tool calls).
    #[serde(default)]
    pub content: Option<Value>,
    /// Reasoning that a server split off (vLLM's reasoning parser, llama-server).
    #[serde(default)]
    pub reasoning_content: Option<String>,
    /// The tool calls.
    #[serde(default)]
    pub tool_calls: Option<Vec<ResponseToolCall>>,
}

/// A tool call in a response (or a fragment of one in a stream delta).
#[derive(Debug, Default, Deserialize)]
pub struct ResponseToolCall {
    /// Position of the call (streams).
    #[serde(default)]
    pub index: Option<usize>,
    /// The call's id.
    #[serde(default)]
    pub id: Option<String>,
    /// Name and arguments.
    #[serde(default)]
    pub function: Option<ResponseFunction>,
}

/// Name and arguments of a response tool call.
#[derive(Debug, Default, Deserialize)]
pub struct ResponseFunction {
    /// The tool name.
    #[serde(default)]
    pub name: Option<String>,
    /// A JSON string (standard), or an object some servers send.
    #[serde(default)]
    pub arguments: Option<Value>,
}

/// One SSE chunk of a streamed response.
#[derive(Debug, Deserialize)]
pub struct ChatChunk {
    /// The choices; the first is used.
    #[serde(default)]
    pub choices: Vec<ChunkChoice>,
}

/// One choice of a stream chunk.
#[derive(Debug, Deserialize)]
pub struct ChunkChoice {
    /// What this chunk adds.
    #[serde(default)]
    pub delta: Option<Delta>,
    /// Set on the last chunk.
    #[serde(default)]
    pub finish_reason: Option<String>,
}

/// What a stream chunk adds to the message.
#[derive(Debug, Default, Deserialize)]
pub struct Delta {
    /// More text.
    #[serde(default)]
    pub content: Option<String>,
    /// More reasoning.
    #[serde(default)]
    pub reasoning_content: Option<String>,
    /// New calls or more of their arguments, by `index`.
    #[serde(default)]
    pub tool_calls: Option<Vec<ResponseToolCall>>,
}

/// A reply, assembled (from one response or from the deltas of a stream).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Completion {
    /// The text (`""` when there was none).
    pub content: String,
    /// Reasoning the server split off.
    pub reasoning: String,
    /// The tool calls, in order.
    pub tool_calls: Vec<RawCall>,
    /// Why the model stopped.
    pub finish_reason: Option<String>,
}

/// A tool call as the server returned it, not yet checked.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawCall {
    /// The call's id (may be empty).
    pub id: String,
    /// The tool name (may be empty).
    pub name: String,
    /// The arguments, as text.
    pub arguments: String,
}

fn arguments_text(v: Option<Value>) -> String {
    match v {
        Some(Value::String(s)) => s,
        Some(Value::Null) | None => String::new(),
        Some(other) => other.to_string(),
    }
}

fn content_text(v: Option<Value>) -> String {
    match v {
        Some(Value::String(s)) => s,
        // Some servers answer with content parts.
        Some(Value::Array(parts)) => parts
            .iter()
            .filter_map(|p| p.get("text").and_then(Value::as_str))
            .collect::<Vec<_>>()
            .join(""),
        _ => String::new(),
    }
}

impl Completion {
    /// The first choice of a non-streamed response; `None` when it has none.
    pub fn from_response(r: ChatResponse) -> Option<Completion> {
        let choice = r.choices.into_iter().next()?;
        let m = choice.message.unwrap_or_default();
        Some(Completion {
            content: content_text(m.content),
            reasoning: m.reasoning_content.unwrap_or_default(),
            tool_calls: m
                .tool_calls
                .unwrap_or_default()
                .into_iter()
                .map(|c| {
                    let f = c.function.unwrap_or_default();
                    RawCall {
                        id: c.id.unwrap_or_default(),
                        name: f.name.unwrap_or_default(),
                        arguments: arguments_text(f.arguments),
                    }
                })
                .collect(),
            finish_reason: choice.finish_reason,
        })
    }

    /// Adds one stream chunk. Calls are keyed by `index` (position when a server omits it).
    pub fn push_chunk(&mut self, chunk: ChatChunk) {
        for choice in chunk.choices.into_iter().take(1) {
            if let Some(d) = choice.delta {
                if let Some(c) = d.content {
                    self.content.push_str(&c);
                }
                if let Some(r) = d.reasoning_content {
                    self.reasoning.push_str(&r);
                }
                for (pos, tc) in d.tool_calls.unwrap_or_default().into_iter().enumerate() {
                    let i = tc.index.unwrap_or(pos);
                    if i > 64 {
                        continue; // a broken index must not allocate without bound
                    }
                    while self.tool_calls.len() <= i {
                        self.tool_calls.push(RawCall::default());
                    }
                    let call = &mut self.tool_calls[i];
                    if let Some(id) = tc.id
                        && !id.is_empty()
                    {
                        call.id = id;
                    }
                    if let Some(f) = tc.function {
                        // The name comes once; a server that repeats it must not double it.
                        if let Some(n) = f.name
                            && n != call.name
                        {
                            call.name.push_str(&n);
                        }
                        call.arguments.push_str(&arguments_text(f.arguments));
                    }
                }
            }
            if choice.finish_reason.is_some() {
                self.finish_reason = choice.finish_reason;
            }
        }
    }
}

/// The message of an error body: OpenAI's and llama-server's `{"error": {"message"}}`, vLLM's
/// `{"message"}`, `{"error": "…"}`, or the text itself (shortened).
pub fn error_message(body: &[u8]) -> String {
    let text = String::from_utf8_lossy(body);
    if let Ok(v) = serde_json::from_slice::<Value>(body) {
        let found = v
            .pointer("/error/message")
            .or_else(|| v.get("message"))
            .or_else(|| v.get("error").filter(|e| e.is_string()))
            .or_else(|| v.get("detail"))
            .and_then(Value::as_str);
        if let Some(m) = found {
            return m.to_string();
        }
    }
    let t = text.trim();
    if t.chars().count() > 300 {
        format!("{}…", t.chars().take(300).collect::<String>())
    } else {
        t.to_string()
    }
}
