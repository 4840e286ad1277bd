//! The commands the README and the docs show, checked against the program: each parses with
//! `ace`'s own argument definitions and the files it names exist; the README's quick-start
//! commands that run here in seconds are run, as written (placeholders filled in).

use std::path::{Path, PathBuf};
use std::process::Stdio;

use clap::Parser;

mod common;

use common::{ace, root};

/// Shell words of one line (double and single quotes; no expansions are used in the docs).
fn words(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quote, mut any) = (Vec::new(), String::new(), None, false);
    for c in line.chars() {
        match (quote, c) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), c) => cur.push(c),
            (None, '"' | '\'') => {
                quote = Some(c);
                any = true;
            }
            (None, c) if c.is_whitespace() => {
                if any || !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
                any = false;
            }
            (None, c) => cur.push(c),
        }
    }
    if any || !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// `ace …` lines in the fenced code blocks of `file`, without their trailing comments and
/// with the docs' `[optional]` parts dropped: (line number, the words after `ace`).
fn ace_lines(file: &Path) -> Vec<(usize, Vec<String>)> {
    let text = std::fs::read_to_string(file).unwrap();
    let mut inside = false;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            inside = !inside;
            continue;
        }
        let line = line.trim();
        let rest = line
            .strip_prefix("ace ")
            .or_else(|| line.strip_prefix("target/release/ace "));
        let (true, Some(rest)) = (inside, rest) else {
            continue;
        };
        let rest = match rest.find("  #").or_else(|| rest.find(" # ")) {
            Some(n) => &rest[..n],
            None => rest,
        };
        let mut w = words(rest);
        w.retain(|x| !(x.starts_with('[') || x.ends_with(']')));
        out.push((i + 1, w));
    }
    out
}

/// Every doc that shows `ace` commands.
fn docs() -> Vec<PathBuf> {
    let mut files = vec![root().join("README.md")];
    for e in std::fs::read_dir(root().join("docs")).unwrap().flatten() {
        if e.path().extension().is_some_and(|x| x == "md") {
            files.push(e.path());
        }
    }
    files.sort();
    files
}

/// A stand-in for a placeholder, so the command can be parsed (and run).
fn fill(word: &str, task: &str) -> String {
    word.replace("<task>", task)
        .replace("<file>", "configs/sim-formula.toml")
}

#[test]
fn every_ace_command_in_the_docs_parses_and_names_files_that_exist() {
    let mut checked = 0;
    for file in docs() {
        for (line, w) in ace_lines(&file) {
            let w: Vec<String> = w.iter().map(|x| fill(x, "some-task")).collect();
            let at = format!("{}:{line}: ace {}", file.display(), w.join(" "));
            let mut argv = vec!["ace".to_string()];
            argv.extend(w.iter().cloned());
            if let Err(e) = ace_cli::Cli::try_parse_from(&argv) {
                panic!("{at}\n  does not parse: {e}");
            }
            // Stack files and other inputs named by the command exist.
            for (i, x) in w.iter().enumerate() {
                let after = i.checked_sub(1).map(|j| w[j].as_str());
                let named = matches!(after, Some("--config" | "-c" | "--phrasings" | "check"))
                    || (x.ends_with(".toml") && !x.contains('<'));
                if named {
                    assert!(
                        root().join(x).exists(),
                        "{at}\n  names {x}, which does not exist"
                    );
                }
            }
            checked += 1;
        }
    }
    assert!(
        checked > 30,
        "only {checked} commands found: is the parser right?"
    );
}

/// Runs one README command; returns its stdout.
fn run(w: &[String], stdin: Option<&str>) -> String {
    let mut child = ace()
        .args(w)
        .stdin(if stdin.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    if let Some(text) = stdin {
        use std::io::Write;
        child
            .stdin
            .take()
            .unwrap()
            .write_all(text.as_bytes())
            .unwrap();
    }
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "ace {}: {:?}\n{stdout}\n{}",
        w.join(" "),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn the_readme_commands_that_run_here_in_seconds_succeed_as_written() {
    let readme = root().join("README.md");
    let lines = ace_lines(&readme);
    let mut ran = Vec::new();
    let mut task = String::new();
    for (_, w) in &lines {
        let head: Vec<&str> = w.iter().take(2).map(String::as_str).collect();
        let flag = |f: &str| w.iter().any(|x| x == f);
        let out = match head.as_slice() {
            // Long or needing what is not here: the bench and its report (their tests are in
            // cli.rs), the
            // evaluation over 200 scenes (tests/sim_pixels.rs), a real arm, a browser (the
            // console's tests), a plugin library.
            ["bench", ..] | ["report", ..] | ["eval", ..] | ["arm", ..] | ["plugins", ..] => {
                continue;
            }
            ["run", ..] if flag("--ui") => continue,
            ["ui", ..] => continue,
            ["run", ..] if flag("--resume") => {
                // Resuming the task the first run finished: nothing is left, it says so.
                let w: Vec<String> = w.iter().map(|x| fill(x, &task)).collect();
                let out = ace().args(&w).output().unwrap();
                let said = String::from_utf8_lossy(&out.stderr).to_string()
                    + &String::from_utf8_lossy(&out.stdout);
                assert!(!task.is_empty() && said.contains(&task), "{said}");
                said
            }
            ["run", ..] if flag("terminal") => run(w, Some(&"a\n".repeat(12))),
            ["run", ..] => {
                let out = run(w, None);
                if task.is_empty() {
                    task = out
                        .lines()
                        .find_map(|l| l.strip_prefix("--- summary: "))
                        .unwrap_or_default()
                        .to_string();
                }
                assert!(out.contains("truth      the scene satisfies"), "{out}");
                out
            }
            ["render", ..] => run(w, None),
            _ => run(w, None),
        };
        assert!(!out.is_empty());
        ran.push(w.join(" "));
    }
    assert!(ran.len() >= 6, "{ran:#?}");
}
