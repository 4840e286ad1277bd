//! The terminal reviewer: prints the step, writes the overlay PNG and reads one answer.

use std::io::{BufRead, Write};
use std::path::PathBuf;

use ace_core::{
    Approver, BackendInfo, Correction, Error, Mark, PixelPoint, Proposal, Result, Verdict,
};
use async_trait::async_trait;
use serde::Deserialize;

/// `[approval] kind = "terminal"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TerminalConfig {
    /// Where review overlays are written, relative to the config file.
    pub overlay_dir: PathBuf,
}

impl Default for TerminalConfig {
    fn default() -> Self {
        TerminalConfig {
            overlay_dir: std::env::temp_dir().join("ace-review"),
        }
    }
}

/// Where messages typed at a review go: the running engine, once there is one.
pub type MessageSlot = std::sync::Arc<std::sync::OnceLock<ace_core::EngineHandle>>;

/// A person at the terminal.
#[derive(Debug)]
pub struct TerminalApprover {
    cfg: TerminalConfig,
    messages: Option<MessageSlot>,
}

impl TerminalApprover {
    /// A reviewer writing overlays to `cfg.overlay_dir`.
    pub fn new(cfg: TerminalConfig) -> Self {
        TerminalApprover {
            cfg,
            messages: None,
        }
    }

    /// Lets the person type `m <text>` at a review: the text goes to the engine in `slot` as a
    /// message for the planner (heard after the current step), and the review goes on.
    pub fn with_messages(mut self, slot: MessageSlot) -> Self {
        self.messages = Some(slot);
        self
    }
}

const HELP: &str = "answer: a = approve | r <why> = reject | p <n> or p <x> <y> = pick object n (its number on the picture) or at pixel | l <n> or l <x> <y> = put it at place n or at pixel | x <n> or x <x> <y> = not that object | q <why> = abort";

/// Parses one answer line; `marks` are the picture's numbered objects (`p 3`). `Err` carries
/// what to tell the person.
pub fn parse_answer(line: &str, marks: &[Mark]) -> std::result::Result<Verdict, String> {
    let line = line.trim();
    let (head, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
    let rest = rest.trim();
    // A number on the picture (an object for `p`/`x`, a place for `l`), or pixel coordinates.
    let point = |rest: &str, zone: bool| -> std::result::Result<PixelPoint, String> {
        if let Ok(n) = rest.parse::<usize>() {
            let m = marks.iter().find(|m| m.number == n).ok_or_else(|| {
                format!(
                    "there is no number {n} on the picture (1 to {})",
                    marks.len()
                )
            })?;
            return match (m.zone, zone) {
                (true, false) => Err(format!(
                    "{n} is a place ({}); pick an object's number, or `l {n}` to put it there",
                    m.name
                )),
                (false, true) => Err(format!(
                    "{n} is an object ({}); give a place's number or pixel coordinates",
                    m.name
                )),
                _ => Ok(m.at),
            };
        }
        let v: Vec<f32> = rest
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .map(|s| {
                s.parse::<f32>()
                    .map_err(|_| format!("`{s}` is not a number"))
            })
            .collect::<std::result::Result<_, _>>()?;
        match v.as_slice() {
            [x, y] if *x >= 0.0 && *y >= 0.0 => Ok(PixelPoint::new(*x, *y)),
            _ => Err("give an object's number or two pixel coordinates: x y".into()),
        }
    };
    match head.to_lowercase().as_str() {
        "a" | "y" | "yes" | "approve" | "ok" => Ok(Verdict::Approve),
        "r" | "n" | "no" | "reject" => {
            if rest.is_empty() {
                Err("say why after `r`, e.g. `r use the 5 instead`".into())
            } else {
                Ok(Verdict::Reject {
                    feedback: rest.to_string(),
                })
            }
        }
        "p" | "pick" => Ok(Verdict::Correct(Correction::Points {
            pick: Some(point(rest, false)?),
            place: None,
        })),
        "l" | "place" => Ok(Verdict::Correct(Correction::Points {
            pick: None,
            place: Some(point(rest, true)?),
        })),
        "x" | "not" => Ok(Verdict::Correct(Correction::Exclude {
            points: vec![point(rest, false)?],
        })),
        "q" | "quit" | "abort" => Ok(Verdict::Abort {
            reason: if rest.is_empty() {
                "aborted at the terminal".into()
            } else {
                rest.to_string()
            },
        }),
        "" => Err(HELP.into()),
        other => Err(format!("`{other}` is not an answer; {HELP}")),
    }
}

#[async_trait]
impl Approver for TerminalApprover {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "terminal",
            "a person approves, corrects or rejects at the terminal",
            [],
        )
    }

    async fn review(&self, p: &Proposal) -> Result<Verdict> {
        std::fs::create_dir_all(&self.cfg.overlay_dir).map_err(|e| {
            Error::backend(format!("cannot create {}", self.cfg.overlay_dir.display()))
                .with_source(e)
        })?;
        let path = self
            .cfg
            .overlay_dir
            .join(format!("{}-a{}-r{}.png", p.step.id, p.attempt, p.round));
        let caption = format!(
            "{} attempt {} review {}: {}",
            p.step.id,
            p.attempt,
            p.round,
            p.step.describe()
        );
        ace_core::picture::review_picture_marked(&p.mask, p.frame.colour()?, &caption, &p.marks)?
            .save(&path)
            .map_err(|e| {
                Error::backend(format!("cannot write {}", path.display())).with_source(e)
            })?;
        let messages = self.messages.clone();
        let marks = p.marks.clone();
        let mut header = format!(
            "\nreview {} (attempt {}, round {}): {}\n  {}\n  overlay (pick orange, place cyan): {}\n",
            p.step.id,
            p.attempt,
            p.round,
            p.step.describe(),
            if p.step.rationale.is_empty() {
                String::new()
            } else {
                format!("why: {}", p.step.rationale)
            },
            path.display()
        );
        if !marks.is_empty() {
            let listed: Vec<String> = marks
                .iter()
                .map(|m| format!("{} {}", m.number, m.name))
                .collect();
            header.push_str(&format!(
                "  numbered on the picture: {}\n",
                listed.join(", ")
            ));
        }
        header.push_str(HELP);
        header.push('\n');
        if messages.is_some() {
            header.push_str("  m <text> = tell the planner (it hears it after this step)\n");
        }
        header.push_str("> ");
        tokio::task::spawn_blocking(move || {
            let stdin = std::io::stdin();
            let mut out = std::io::stdout();
            let _ = write!(out, "{header}");
            let _ = out.flush();
            loop {
                let mut line = String::new();
                match stdin.lock().read_line(&mut line) {
                    Ok(0) => {
                        return Ok(Verdict::Abort {
                            reason: "the terminal closed (end of input)".into(),
                        });
                    }
                    Ok(_) if messages.is_some() && line.trim_start().starts_with("m ") => {
                        let text = line.trim_start()[2..].trim().to_string();
                        let sent = messages.as_ref().and_then(|m| m.get()).map(|h| h.say(text));
                        let _ = write!(
                            out,
                            "{}\n> ",
                            if sent.is_some() {
                                "sent to the planner (it hears it after this step); now answer the review"
                            } else {
                                "no run is listening for messages yet"
                            }
                        );
                        let _ = out.flush();
                    }
                    Ok(_) => match parse_answer(&line, &marks) {
                        Ok(v) => return Ok(v),
                        Err(msg) => {
                            let _ = write!(out, "{msg}\n> ");
                            let _ = out.flush();
                        }
                    },
                    Err(e) => {
                        return Err(Error::backend("reading the terminal failed").with_source(e));
                    }
                }
            }
        })
        .await
        .map_err(|e| Error::unexpected(format!("terminal reader: {e}")))?
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers() {
        assert!(matches!(parse_answer("a", &[]), Ok(Verdict::Approve)));
        assert!(
            matches!(parse_answer("r use the 5", &[]), Ok(Verdict::Reject { feedback }) if feedback == "use the 5")
        );
        assert!(parse_answer("r", &[]).is_err());
        assert!(matches!(
            parse_answer("p 10 20", &[]),
            Ok(Verdict::Correct(Correction::Points {
                pick: Some(_),
                place: None
            }))
        ));
        assert!(matches!(
            parse_answer("l 10,20", &[]),
            Ok(Verdict::Correct(Correction::Points {
                pick: None,
                place: Some(_)
            }))
        ));
        assert!(
            parse_answer("p ten 20", &[])
                .unwrap_err()
                .contains("not a number")
        );
        assert!(matches!(
            parse_answer("x 5 6", &[]),
            Ok(Verdict::Correct(Correction::Exclude { points })) if points.len() == 1
        ));
        let marks = [
            Mark {
                number: 3,
                object_id: "cube_6".into(),
                name: "6 cube".into(),
                at: PixelPoint::new(40.0, 50.0),
                zone: false,
            },
            Mark {
                number: 9,
                object_id: "slot_1".into(),
                name: "slot 1".into(),
                at: PixelPoint::new(100.0, 120.0),
                zone: true,
            },
        ];
        assert!(matches!(
            parse_answer("l 9", &marks),
            Ok(Verdict::Correct(Correction::Points { pick: None, place: Some(p) })) if p == PixelPoint::new(100.0, 120.0)
        ));
        assert!(
            parse_answer("p 9", &marks)
                .unwrap_err()
                .contains("is a place")
        );
        assert!(
            parse_answer("l 3", &marks)
                .unwrap_err()
                .contains("is an object")
        );
        assert!(matches!(
            parse_answer("p 3", &marks),
            Ok(Verdict::Correct(Correction::Points { pick: Some(p), place: None })) if p == PixelPoint::new(40.0, 50.0)
        ));
        assert!(
            parse_answer("p 4", &marks)
                .unwrap_err()
                .contains("no number 4")
        );
        assert!(matches!(parse_answer("q", &[]), Ok(Verdict::Abort { .. })));
        assert!(
            parse_answer("maybe", &[])
                .unwrap_err()
                .contains("not an answer")
        );
    }
}
