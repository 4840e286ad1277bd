//! The [`Planner`] over a chat-completions API: a workflow is the sequence of PickPlace calls the
//! model makes; invalid calls go back to the model as tool errors (bounded), then fail clearly.

use std::io::Cursor;

use ace_core::memory::Speaker;
use ace_core::{
    BackendInfo, Capability, Delta, Error, ErrorKind, Frame, ObjectRecord, Plan, PlanRequest,
    Planner, ReplanRequest, ReplanScope, Result, Secret, SubGoal,
};
use ace_skills::{SkillName, parse_call, render_report};
use async_trait::async_trait;

use super::client::{HttpClient, Retry};
use super::config::OpenAiConfig;
use super::parse::{Turn, parse_turn};
use super::prompt;
use super::wire::{ChatRequest, Completion, Content, ImageUrl, Message, Part, ToolCall};

/// `[planner] kind = "openai"`.
#[derive(Debug)]
pub struct OpenAiPlanner {
    cfg: OpenAiConfig,
    client: HttpClient,
}

/// What a conversation is for: a plan, or a revision of one scope.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Goal {
    Plan,
    Revise(ReplanScope),
}

impl OpenAiPlanner {
    /// A planner from its config: the key is read from `api_key_env` now, nothing is sent.
    pub fn new(cfg: OpenAiConfig) -> Result<Self> {
        cfg.validate()?;
        let key = cfg
            .api_key_env
            .as_deref()
            .map(Secret::from_env)
            .transpose()?;
        Self::with_key(cfg, key)
    }

    /// A planner with the key given in code (tests, labs that keep keys elsewhere).
    pub fn with_key(cfg: OpenAiConfig, key: Option<Secret>) -> Result<Self> {
        cfg.validate()?;
        let retry = Retry {
            max_retries: cfg.max_retries,
            backoff: std::time::Duration::from_millis(cfg.backoff_ms),
            max_backoff: std::time::Duration::from_millis(cfg.max_backoff_ms.max(cfg.backoff_ms)),
        };
        let client = HttpClient::new(&cfg.base_url, &cfg.headers, key, cfg.timeout(), retry)?;
        Ok(OpenAiPlanner { cfg, client })
    }

    /// The config it was built from.
    pub fn config(&self) -> &OpenAiConfig {
        &self.cfg
    }

    /// The request body for a conversation so far (what the bench measures).
    pub fn request_body(&self, messages: &[Message], tools: &[serde_json::Value]) -> Vec<u8> {
        let req = ChatRequest {
            model: &self.cfg.model,
            messages,
            tools,
            tool_choice: self.cfg.tool_choice.as_str(),
            parallel_tool_calls: self.cfg.parallel_tool_calls,
            temperature: self.cfg.temperature,
            max_tokens: self.cfg.max_tokens,
            stream: self.cfg.stream,
            chat_template_kwargs: self.cfg.chat_template_kwargs.as_ref(),
            extra: &self.cfg.extra_body,
        };
        // Serialising plain data into memory cannot fail.
        serde_json::to_vec(&req).unwrap_or_default()
    }

    /// The messages a plan starts from.
    pub fn plan_messages(&self, req: &PlanRequest) -> Vec<Message> {
        let mut m = vec![Message::system(prompt::system_prompt(
            &req.objects,
            &req.zones,
            self.cfg.instructions.as_deref(),
        ))];
        push_dialogue(&mut m, req, None);
        if !dialogue_has(req, &req.instruction) {
            m.push(Message::user(req.instruction.clone()));
        }
        self.attach_frame(&mut m, req.frame.as_deref());
        m
    }

    /// The messages a revision starts from: the dialogue, each execution report as the result of
    /// the PickPlace call that made it, then what changed and what to revise.
    pub fn replan_messages(&self, req: &ReplanRequest) -> Vec<Message> {
        let ctx = &req.context;
        let mut m = vec![Message::system(prompt::system_prompt(
            &ctx.objects,
            &ctx.zones,
            self.cfg.instructions.as_deref(),
        ))];
        let delta_text = match &req.delta {
            Delta::Feedback { text, .. } | Delta::UserMessage { text } => Some(text.as_str()),
            _ => None,
        };
        push_dialogue(&mut m, ctx, delta_text);
        if !dialogue_has(ctx, &ctx.instruction) {
            m.push(Message::user(ctx.instruction.clone()));
        }
        let mut reports: Vec<&ace_core::StepReport> = req.history.iter().collect();
        if let Delta::Outcome { report } = &req.delta
            && req.history.last() != Some(report)
        {
            reports.push(report);
        }
        for (i, r) in reports.iter().enumerate() {
            let args = req
                .workflow
                .steps()
                .iter()
                .find(|s| s.goal.id == r.step_id)
                .map(|s| prompt::call_arguments(&s.goal))
                .unwrap_or_else(
                    || serde_json::json!({ "pick": { "description": r.description }, "place": {} }),
                );
            let id = format!("call_{}_{}_{i}", r.step_id, r.attempt);
            m.push(Message::assistant_calls(
                None,
                vec![ToolCall::function(
                    id.clone(),
                    SkillName::PickPlace.as_str(),
                    args.to_string(),
                )],
            ));
            m.push(Message::tool(id, render_report(r)));
        }
        m.push(Message::user(prompt::revision_request(
            &req.delta,
            &req.workflow,
            req.scope,
        )));
        self.attach_frame(&mut m, ctx.frame.as_deref());
        m
    }

    fn attach_frame(&self, messages: &mut [Message], frame: Option<&Frame>) {
        if !self.cfg.vision {
            return;
        }
        let Some(rgb) = frame.and_then(|f| f.rgb.as_ref()) else {
            return;
        };
        let mut png = Vec::new();
        if rgb
            .write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png)
            .is_err()
        {
            tracing::warn!("could not encode the frame as PNG; planning without it");
            return;
        }
        let url = format!("data:image/png;base64,{}", base64(&png));
        if let Some(last) = messages.iter_mut().rev().find(|m| m.role == "user") {
            let text = match last.content.take() {
                Some(Content::Text(t)) => t,
                _ => String::new(),
            };
            last.content = Some(Content::Parts(vec![
                Part::Text { text },
                Part::ImageUrl {
                    image_url: ImageUrl { url },
                },
            ]));
        }
    }

    /// Runs the tool-calling conversation until the model stops calling, the turn budget is
    /// spent, or the repair budget is exceeded.
    async fn converse(
        &self,
        mut messages: Vec<Message>,
        ctx: &PlanRequest,
        mut ids: StepIds,
        goal: Goal,
    ) -> Result<Plan> {
        let tools = prompt::tools(
            &ctx.objects,
            &ctx.zones,
            self.cfg.constrain_ids,
            self.cfg.vision,
        );
        let mut steps: Vec<SubGoal> = Vec::new();
        let mut repairs = 0u32;
        let mut last_problem = String::new();
        let mut unparsed_blocks = false;
        for turn_no in 0..self.cfg.max_turns {
            let body = self.request_body(&messages, &tools);
            let completion = self.client.chat(&body, self.cfg.stream).await?;
            let turn = parse_turn(&completion);
            unparsed_blocks |=
                completion.tool_calls.is_empty() && completion.content.contains("<tool_call>");
            tracing::debug!(turn = turn_no, calls = turn.calls.len(), finish = ?completion.finish_reason, "planner turn");
            let outcome = self.take_turn(
                &turn,
                &completion,
                ctx,
                &mut ids,
                &mut steps,
                &mut messages,
                turn_no,
            );
            match outcome {
                TurnOutcome::Continue => {}
                TurnOutcome::Repair(why) => {
                    repairs += 1;
                    last_problem = why;
                    if repairs > self.cfg.max_repairs {
                        return Err(self.repairs_exhausted(
                            &turn,
                            &last_problem,
                            goal,
                            steps.len(),
                            unparsed_blocks,
                        ));
                    }
                }
                TurnOutcome::Done => {
                    if steps.is_empty() && goal != Goal::Revise(ReplanScope::Global) {
                        repairs += 1;
                        last_problem = format!(
                            "the model replied without a tool call: \"{}\"",
                            clip(&turn.text)
                        );
                        if repairs > self.cfg.max_repairs {
                            return Err(self.no_calls(&turn, goal));
                        }
                        messages.push(Message::assistant(turn.text.clone()));
                        messages.push(Message::user(prompt::NO_CALL_NOTE));
                        continue;
                    }
                    return Ok(plan_with(steps, turn.text));
                }
            }
            if goal == Goal::Revise(ReplanScope::Local) && !steps.is_empty() {
                return Ok(plan_with(steps, turn.text));
            }
        }
        if steps.is_empty() {
            let why = if last_problem.is_empty() {
                "it made no valid PickPlace call".to_string()
            } else {
                last_problem
            };
            return Err(Error::backend(format!(
                "the planner model gave no workflow in {} turns: {why}",
                self.cfg.max_turns
            ))
            .with_operation("Planner::openai"));
        }
        tracing::warn!(
            steps = steps.len(),
            max_turns = self.cfg.max_turns,
            "the planner model was still calling tools at `max_turns`; taking the plan as it stands"
        );
        Ok(Plan::new(steps))
    }

    #[allow(clippy::too_many_arguments)]
    fn take_turn(
        &self,
        turn: &Turn,
        completion: &Completion,
        ctx: &PlanRequest,
        ids: &mut StepIds,
        steps: &mut Vec<SubGoal>,
        messages: &mut Vec<Message>,
        turn_no: u32,
    ) -> TurnOutcome {
        if turn.calls.is_empty() {
            if !turn.problems.is_empty() || (turn.truncated && steps.is_empty()) {
                let mut problems = turn.problems.clone();
                if problems.is_empty() {
                    problems.push(
                        "your reply was cut off by the token limit before any tool call".into(),
                    );
                }
                let raw = completion.content.trim();
                messages.push(Message::assistant(if raw.is_empty() {
                    turn.text.clone()
                } else {
                    clip(raw)
                }));
                messages.push(Message::user(prompt::repair_note(
                    &problems,
                    self.cfg.max_tokens,
                )));
                return TurnOutcome::Repair(problems.join("; "));
            }
            return TurnOutcome::Done;
        }
        let calls: Vec<ToolCall> = turn
            .calls
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let id = if c.id.is_empty() {
                    format!("call_{turn_no}_{i}")
                } else {
                    c.id.clone()
                };
                // Servers parse the history's arguments (llama-server answers 500 to a cut-off
                // `{`): what is not a JSON object goes back as `{}`, the error says why.
                let args = if serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(
                    &c.arguments,
                )
                .is_ok()
                {
                    c.arguments.clone()
                } else {
                    "{}".to_string()
                };
                ToolCall::function(id, c.name.clone(), args)
            })
            .collect();
        messages.push(Message::assistant_calls(
            Some(turn.text.clone()),
            calls.clone(),
        ));
        let mut failures = Vec::new();
        for (i, (raw, call)) in turn.calls.iter().zip(&calls).enumerate() {
            let step_id = ids.peek();
            let result = match parse_call(
                &raw.name,
                &raw.arguments,
                &step_id,
                &ctx.objects,
                &ctx.zones,
            ) {
                Ok(c) if c.skill == SkillName::PickPlace => {
                    ids.take();
                    let text = prompt::recorded(&step_id, &c.goal);
                    steps.push(c.goal);
                    text
                }
                Ok(c) => prompt::grounded_not_executed(&c.goal),
                Err(e) => {
                    let cut = turn.truncated && i + 1 == turn.calls.len();
                    let msg = if cut {
                        format!(
                            "{e} (your reply was cut off by the token limit of {} tokens inside this call; make it again, complete)",
                            self.cfg.max_tokens
                        )
                    } else {
                        e.to_string()
                    };
                    failures.push(format!(
                        "{}: {msg}",
                        if raw.name.is_empty() {
                            "(no name)"
                        } else {
                            raw.name.as_str()
                        }
                    ));
                    format!("Error: {msg}")
                }
            };
            messages.push(Message::tool(call.id.clone(), result));
        }
        if !turn.problems.is_empty() {
            messages.push(Message::user(prompt::repair_note(
                &turn.problems,
                self.cfg.max_tokens,
            )));
            failures.extend(turn.problems.iter().cloned());
        }
        if failures.is_empty() {
            TurnOutcome::Continue
        } else {
            TurnOutcome::Repair(failures.join("; "))
        }
    }

    fn repairs_exhausted(
        &self,
        turn: &Turn,
        last: &str,
        goal: Goal,
        planned: usize,
        unparsed_blocks: bool,
    ) -> Error {
        let what = match goal {
            Goal::Plan => "plan",
            Goal::Revise(_) => "revision",
        };
        let hint = if turn.truncated {
            format!(
                " The replies hit the token limit (finish_reason \"length\"); raise `max_tokens` (now {}).",
                self.cfg.max_tokens
            )
        } else {
            String::new()
        };
        let hint = if unparsed_blocks {
            format!(
                "{hint} The server returned tool calls as text in `content` instead of parsing them: its chat template may lack tool support \
                 (llama-server needs --jinja and a tool-capable template; vLLM --enable-auto-tool-choice --tool-call-parser hermes)."
            )
        } else {
            hint
        };
        Error::backend(format!(
            "the planner model's {what} is still invalid after {} repair requests ({planned} valid steps so far); last problem: {last}.{hint}",
            self.cfg.max_repairs
        ))
        .with_operation("Planner::openai")
    }

    fn no_calls(&self, turn: &Turn, goal: Goal) -> Error {
        let what = if goal == Goal::Plan {
            "plan"
        } else {
            "revision"
        };
        Error::new(
            ErrorKind::Unsupported,
            format!(
                "the planner model answered the {what} without calling a tool ({} times); it said: \"{}\". \
                 If the server ignores `tools`, its chat template has no tool support: start llama-server with --jinja \
                 (and a tool-capable --chat-template-file), vLLM with --enable-auto-tool-choice --tool-call-parser hermes.",
                self.cfg.max_repairs + 1,
                clip(&turn.text)
            ),
        )
        .with_operation("Planner::openai")
    }
}

enum TurnOutcome {
    /// Calls were taken; ask the model again.
    Continue,
    /// Something was invalid and went back to the model.
    Repair(String),
    /// The model replied without calls: the plan is complete.
    Done,
}

#[async_trait]
impl Planner for OpenAiPlanner {
    fn info(&self) -> BackendInfo {
        let caps = if self.cfg.vision {
            vec![Capability::Vision]
        } else {
            vec![]
        };
        BackendInfo::new(
            "openai",
            format!(
                "{} over an OpenAI-compatible chat API with tool calling",
                self.cfg.model
            ),
            caps,
        )
    }

    async fn plan(&self, req: &PlanRequest) -> Result<Plan> {
        let messages = self.plan_messages(req);
        self.converse(messages, req, StepIds::fresh(), Goal::Plan)
            .await
    }

    async fn replan(&self, req: &ReplanRequest) -> Result<Plan> {
        let messages = self.replan_messages(req);
        let ids = StepIds::after(req.workflow.steps().iter().map(|s| s.goal.id.as_str()));
        self.converse(messages, &req.context, ids, Goal::Revise(req.scope))
            .await
    }
}

/// Step ids `s1`, `s2`, … continuing after the workflow's.
#[derive(Debug, Clone)]
struct StepIds {
    next: u64,
}

impl StepIds {
    fn fresh() -> Self {
        StepIds { next: 1 }
    }
    fn after<'a>(ids: impl Iterator<Item = &'a str>) -> Self {
        let max = ids
            .filter_map(|id| id.strip_prefix('s').and_then(|n| n.parse::<u64>().ok()))
            .max()
            .unwrap_or(0);
        StepIds { next: max + 1 }
    }
    fn peek(&self) -> String {
        format!("s{}", self.next)
    }
    fn take(&mut self) {
        self.next += 1;
    }
}

fn push_dialogue(m: &mut Vec<Message>, req: &PlanRequest, skip_last_user: Option<&str>) {
    let mut turns: Vec<&ace_core::memory::DialogueTurn> = req.dialogue.iter().collect();
    if let (Some(text), Some(last)) = (skip_last_user, turns.last())
        && last.speaker == Speaker::User
        && last.text == text
    {
        turns.pop();
    }
    for t in turns {
        match t.speaker {
            Speaker::User => m.push(Message::user(t.text.clone())),
            Speaker::Planner => m.push(Message::assistant(t.text.clone())),
            // Execution reports come from the history, as tool results.
            Speaker::System => {}
        }
    }
}

fn dialogue_has(req: &PlanRequest, text: &str) -> bool {
    req.dialogue
        .iter()
        .any(|t| t.speaker == Speaker::User && t.text == text)
}

fn clip(s: &str) -> String {
    const MAX: usize = 400;
    if s.chars().count() > MAX {
        format!("{}…", s.chars().take(MAX).collect::<String>())
    } else {
        s.to_string()
    }
}

/// Standard base64 with padding (for the frame's `data:` URL).
pub fn base64(bytes: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        out.push(T[(n >> 18) as usize & 63] as char);
        out.push(T[(n >> 12) as usize & 63] as char);
        out.push(if chunk.len() > 1 {
            T[(n >> 6) as usize & 63] as char
        } else {
            '='
        });
        out.push(if chunk.len() > 2 {
            T[n as usize & 63] as char
        } else {
            '='
        });
    }
    out
}

/// Whether objects named in a plan are all on the table (for tests and callers that check).
pub fn names_only_known_objects(plan: &Plan, objects: &[ObjectRecord]) -> bool {
    let known = |id: &Option<String>| {
        id.as_ref()
            .is_none_or(|id| objects.iter().any(|o| &o.id == id))
    };
    plan.steps.iter().all(|s| {
        known(&s.pick.object_id)
            && match &s.place {
                ace_core::PlaceSpec::Onto { target } => known(&target.object_id),
                ace_core::PlaceSpec::Relative { anchor, .. } => known(&anchor.object_id),
                _ => true,
            }
    })
}

/// A plan with the model's text as its message, when it said anything.
fn plan_with(steps: Vec<SubGoal>, text: String) -> Plan {
    let plan = Plan::new(steps);
    if text.is_empty() {
        plan
    } else {
        plan.with_message(text)
    }
}
