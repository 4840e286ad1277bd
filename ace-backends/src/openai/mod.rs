//! `[planner] kind = "openai"`: any model behind an OpenAI-compatible chat-completions API with
//! tool calling — vLLM, SGLang, llama.cpp's `llama-server`, Ollama, DashScope.
//!
//! The two skills are the tools. The system prompt explains them, lists the scene (task-memory
//! objects with ids, values, positions and zones) and says how to decompose and revise; a
//! workflow is the sequence of `PickPlace` calls the model makes (a `MaskInterface` call is
//! answered "grounded; not executed"). A revision sends the dialogue, each execution report as
//! the `role: "tool"` result of the call that made it, and the feedback or user message as a
//! user message.
//!
//! What real servers return is handled: `content` null or `""` beside `tool_calls`, several
//! calls in one turn, `arguments` as a JSON string with any whitespace (or an object), a call
//! cut off at `finish_reason: "length"`, Hermes-style `<tool_call>` blocks in `content` when a
//! server did not parse them, `<think>` blocks, and SSE streams. Malformed JSON, unknown tools,
//! arguments that fail the schema or name objects not on the table go back to the model as
//! tool errors, at most `max_repairs` times, then fail with an error that says what was wrong.
//! Timeouts, refused connections, 429 and 5xx are retried with exponential backoff; other 4xx
//! fail at once with the server's message. The API key comes from the variable `api_key_env`
//! names and is never shown in `Debug`. `https://` needs the `openai-tls` feature.
//!
//! See `docs/planners.md` for vLLM, llama-server, Ollama and DashScope.

mod client;
mod config;
mod parse;
mod planner;
mod prompt;
#[cfg(test)]
mod test_support;
#[cfg(test)]
mod tests;
mod wire;

use ace_core::Registry;

pub use client::{HttpClient, Retry, SseAssembler};
pub use config::{OpenAiConfig, ToolChoice};
pub use parse::{Turn, parse_turn, strip_think};
pub use planner::{OpenAiPlanner, base64, names_only_known_objects};
pub use prompt::{render_scene, system_prompt, tools};
pub use wire::{
    ChatChunk, ChatResponse, Completion, Content, FunctionCall, Message, Part, RawCall, ToolCall,
};

/// Registers `[planner] kind = "openai"` with its typed config, [`OpenAiConfig`].
pub fn register(registry: &mut Registry) {
    registry.check_kind(
        ace_core::Slot::Planner,
        "openai",
        |cfg: &OpenAiConfig, _| cfg.validate(),
    );
    registry.planner("openai", |cfg: OpenAiConfig, _| {
        Ok(Box::new(OpenAiPlanner::new(cfg)?))
    });
}
