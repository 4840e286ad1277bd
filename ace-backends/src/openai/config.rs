//! `[planner] kind = "openai"`: the typed config.

use std::collections::BTreeMap;
use std::fmt;
use std::time::Duration;

use serde::Deserialize;

/// Which tool calls the server is asked for (`tool_choice`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ToolChoice {
    /// The model decides; a plan ends when it replies without a call (the default).
    #[default]
    Auto,
    /// Every turn must call a tool (vLLM ≥ 0.8.3, llama-server; DashScope treats it as `auto`).
    Required,
}

impl ToolChoice {
    /// The wire value.
    pub fn as_str(self) -> &'static str {
        match self {
            ToolChoice::Auto => "auto",
            ToolChoice::Required => "required",
        }
    }
}

/// `[planner] kind = "openai"`: an OpenAI-compatible chat-completions endpoint with tool calling.
///
/// The key is never in the file: `api_key_env` names the environment variable that holds it, and
/// neither this struct's nor the planner's `Debug` shows it (header values are hidden as well).
#[derive(Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
#[non_exhaustive]
pub struct OpenAiConfig {
    /// The API root, up to and including `/v1`, e.g. `"http://127.0.0.1:8080/v1"`
    /// (`https://` needs the `openai-tls` cargo feature).
    pub base_url: String,
    /// The model name the server expects (llama-server accepts any).
    pub model: String,
    /// Name of the environment variable holding the API key (sent as `Authorization: Bearer`).
    #[serde(default)]
    pub api_key_env: Option<String>,
    /// Sampling temperature; left to the server when unset.
    #[serde(default = "default_temperature")]
    pub temperature: Option<f32>,
    /// Tokens per model turn (`max_tokens`).
    #[serde(default = "default_max_tokens")]
    pub max_tokens: u32,
    /// Seconds one HTTP exchange may take (a streamed reply included).
    #[serde(default = "default_timeout_s")]
    pub timeout_s: f64,
    /// Retries of a request that timed out, was refused, or got 429 / 5xx.
    #[serde(default = "default_max_retries")]
    pub max_retries: u32,
    /// First backoff in milliseconds; it doubles per retry (a `Retry-After` header wins).
    #[serde(default = "default_backoff_ms")]
    pub backoff_ms: u64,
    /// Upper bound of one backoff, in milliseconds.
    #[serde(default = "default_max_backoff_ms")]
    pub max_backoff_ms: u64,
    /// Send the current camera frame as a base64 PNG (multimodal models only).
    #[serde(default)]
    pub vision: bool,
    /// Stream the reply (SSE) and assemble the deltas.
    #[serde(default)]
    pub stream: bool,
    /// `auto` or `required`.
    #[serde(default)]
    pub tool_choice: ToolChoice,
    /// Let the model make several tool calls in one turn.
    #[serde(default = "default_true")]
    pub parallel_tool_calls: bool,
    /// Model turns per `plan` / `replan` call before the plan is taken as it stands.
    #[serde(default = "default_max_turns")]
    pub max_turns: u32,
    /// Invalid model outputs (bad JSON, unknown tool, unknown object, cut-off reply) sent back
    /// for repair per call before it fails with an error.
    #[serde(default = "default_max_repairs")]
    pub max_repairs: u32,
    /// Narrow the tools' schemas to the scene: object ids and zone names become enums, so
    /// grammar-constrained servers (llama-server, vLLM guided decoding) only name what is there.
    #[serde(default = "default_true")]
    pub constrain_ids: bool,
    /// Extra HTTP headers (values are not shown in `Debug`).
    #[serde(default)]
    pub headers: BTreeMap<String, String>,
    /// `chat_template_kwargs`, e.g. `{ enable_thinking = false }` for Qwen3 on vLLM / llama-server.
    #[serde(default)]
    pub chat_template_kwargs: Option<serde_json::Map<String, serde_json::Value>>,
    /// Extra top-level request fields (e.g. DashScope's `enable_thinking`, vLLM's `top_k`).
    #[serde(default)]
    pub extra_body: serde_json::Map<String, serde_json::Value>,
    /// Text appended to the system prompt (lab-specific conventions).
    #[serde(default)]
    pub instructions: Option<String>,
}

fn default_temperature() -> Option<f32> {
    Some(0.0)
}
fn default_max_tokens() -> u32 {
    1024
}
fn default_timeout_s() -> f64 {
    120.0
}
fn default_max_retries() -> u32 {
    3
}
fn default_backoff_ms() -> u64 {
    500
}
fn default_max_backoff_ms() -> u64 {
    8_000
}
fn default_true() -> bool {
    true
}
fn default_max_turns() -> u32 {
    8
}
fn default_max_repairs() -> u32 {
    2
}

impl OpenAiConfig {
    /// A config with every default, for `base_url` and `model`.
    pub fn new(base_url: impl Into<String>, model: impl Into<String>) -> Self {
        OpenAiConfig {
            base_url: base_url.into(),
            model: model.into(),
            api_key_env: None,
            temperature: default_temperature(),
            max_tokens: default_max_tokens(),
            timeout_s: default_timeout_s(),
            max_retries: default_max_retries(),
            backoff_ms: default_backoff_ms(),
            max_backoff_ms: default_max_backoff_ms(),
            vision: false,
            stream: false,
            tool_choice: ToolChoice::Auto,
            parallel_tool_calls: true,
            max_turns: default_max_turns(),
            max_repairs: default_max_repairs(),
            constrain_ids: true,
            headers: BTreeMap::new(),
            chat_template_kwargs: None,
            extra_body: serde_json::Map::new(),
            instructions: None,
        }
    }

    /// Checks values that serde cannot; the error names the key.
    pub fn validate(&self) -> ace_core::Result<()> {
        let bad = |key: &str, why: String| {
            Err(ace_core::Error::config(format!(
                "[planner] (kind = \"openai\") key `{key}`: {why}"
            )))
        };
        if !(self.base_url.starts_with("http://") || self.base_url.starts_with("https://")) {
            return bad(
                "base_url",
                format!(
                    "expected an http:// or https:// URL, found `{}`",
                    self.base_url
                ),
            );
        }
        if self.base_url.starts_with("https://") && !cfg!(feature = "openai-tls") {
            return bad(
                "base_url",
                "https:// needs ace-backends built with the `openai-tls` cargo feature".into(),
            );
        }
        if self.model.trim().is_empty() {
            return bad("model", "expected a model name".into());
        }
        if !(self.timeout_s.is_finite() && self.timeout_s > 0.0 && self.timeout_s <= 86_400.0) {
            return bad(
                "timeout_s",
                format!(
                    "expected a positive number of seconds, at most 86400, found {}",
                    self.timeout_s
                ),
            );
        }
        if self.max_tokens == 0 {
            return bad("max_tokens", "expected at least 1".into());
        }
        if self.max_turns == 0 {
            return bad("max_turns", "expected at least 1".into());
        }
        if let Some(t) = self.temperature
            && !(0.0..=2.0).contains(&t)
        {
            return bad("temperature", format!("expected 0 … 2, found {t}"));
        }
        Ok(())
    }

    /// The HTTP timeout.
    pub fn timeout(&self) -> Duration {
        Duration::try_from_secs_f64(self.timeout_s.min(86_400.0)).unwrap_or(Duration::from_secs(60))
    }
}

impl fmt::Debug for OpenAiConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("OpenAiConfig")
            .field("base_url", &self.base_url)
            .field("model", &self.model)
            .field("api_key_env", &self.api_key_env)
            .field("temperature", &self.temperature)
            .field("max_tokens", &self.max_tokens)
            .field("timeout_s", &self.timeout_s)
            .field("max_retries", &self.max_retries)
            .field("vision", &self.vision)
            .field("stream", &self.stream)
            .field("tool_choice", &self.tool_choice)
            .field("max_turns", &self.max_turns)
            .field("max_repairs", &self.max_repairs)
            .field("headers", &self.headers.keys().collect::<Vec<_>>())
            .finish_non_exhaustive()
    }
}
