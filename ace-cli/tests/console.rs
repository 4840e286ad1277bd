//! The verification console in a real browser: headless Chromium driven over WebDriver against
//! `ace run --ui` on the simulated default stack. Each test saves screenshots of what a person
//! would see under target/console-screenshots/.

mod browser;
mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use browser::{Driver, Session, http, http_bytes};
use common::{fresh, root, variant};
use serde_json::json;

/// One browser test at a time: each runs a simulation and a browser on a 2-core machine.
static SERIAL: Mutex<()> = Mutex::new(());

fn shots() -> PathBuf {
    let d = root().join("target/console-screenshots");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A running `ace` with the console: its URL, port, token and everything it printed.
struct Ace {
    child: Child,
    url: String,
    port: u16,
    token: String,
    out: Arc<Mutex<String>>,
}

impl Ace {
    fn start(args: &[&str]) -> Ace {
        let mut child = Command::new(env!("CARGO_BIN_EXE_ace"))
            .current_dir(root())
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let out = Arc::new(Mutex::new(String::new()));
        let (tx, rx) = std::sync::mpsc::channel();
        for pipe in [
            Box::new(child.stdout.take().unwrap()) as Box<dyn std::io::Read + Send>,
            Box::new(child.stderr.take().unwrap()),
        ] {
            let (out, tx) = (out.clone(), tx.clone());
            std::thread::spawn(move || {
                for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                    if let Some(url) = line
                        .strip_prefix("console    ")
                        .and_then(|l| l.split_whitespace().next())
                    {
                        let _ = tx.send(url.to_string());
                    }
                    out.lock().unwrap().push_str(&(line + "\n"));
                }
            });
        }
        let url = rx
            .recv_timeout(Duration::from_secs(120))
            .unwrap_or_else(|_| panic!("no console URL; ace said: {}", out.lock().unwrap()));
        let port = url
            .split(':')
            .nth(2)
            .and_then(|p| p.split('/').next())
            .and_then(|p| p.parse().ok())
            .unwrap();
        let token = url.split("token=").nth(1).unwrap().to_string();
        Ace {
            child,
            url,
            port,
            token,
            out,
        }
    }

    fn wait(&mut self, secs: u64) -> i32 {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s.code().unwrap_or(-1);
            }
            assert!(
                t0.elapsed() < Duration::from_secs(secs),
                "ace did not end in {secs} s: {}",
                self.out.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn said(&self) -> String {
        self.out.lock().unwrap().clone()
    }

    fn post(&self, path: &str, body: &str, extra: &[(&str, &str)]) -> (u16, String) {
        let mut h = vec![
            ("Content-Type", "application/json"),
            ("X-Ace-Token", self.token.as_str()),
        ];
        h.extend_from_slice(extra);
        http(self.port, "POST", path, &h, Some(body))
    }
}

impl Ace {
    /// The centroid of review `id`'s region of `value` (127 pick, 255 place), from the mask
    /// PNG the page gets.
    fn centroid(&self, id: u64, value: u8) -> (f64, f64) {
        let (code, png) = http_bytes(
            self.port,
            "GET",
            &format!("/api/review/{id}/mask.png?token={}", self.token),
            &[],
            None,
        );
        assert_eq!(code, 200);
        let m = image::load_from_memory(&png).unwrap().to_luma8();
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
        for (x, y, p) in m.enumerate_pixels() {
            if p.0[0] == value {
                sx += x as f64 + 0.5;
                sy += y as f64 + 0.5;
                n += 1.0;
            }
        }
        assert!(n > 0.0, "review {id} has no region of {value}");
        (sx / n, sy / n)
    }
}

impl Drop for Ace {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A real click on camera pixel `(x, y)` of the 320 × 240 picture element `id` shows, however
/// large the page draws it.
fn click_pixel(s: &Session, id: &str, (x, y): (f64, f64)) {
    let rect = s.js(
        "const r = document.getElementById(arguments[0]).getBoundingClientRect(); return [r.width, r.height]",
        json!([id]),
    );
    let (w, h) = (rect[0].as_f64().unwrap(), rect[1].as_f64().unwrap());
    s.click_at(
        &format!("#{id}"),
        ((x / 320.0 - 0.5) * w).round() as i64,
        ((y / 240.0 - 0.5) * h).round() as i64,
    );
}

/// Waits for review `id` (or a later one) to wait on the page with its picture loaded;
/// returns its id.
fn review(s: &Session, id: u64) -> u64 {
    let script = format!(
        "const r = document.getElementById('review'); \
         const v = document.getElementById('view'); \
         const n = Number(r.dataset.review); \
         return r.dataset.state === 'waiting' && n >= {id} && v.complete && v.naturalWidth > 0 \
             && v.src.includes('/api/review/' + n + '/') ? n : 0;"
    );
    s.wait_for(&format!("review {id}"), 240, &script)
        .as_u64()
        .unwrap()
}

fn events_seen(s: &Session, kind: &str) -> u64 {
    s.js(
        "return document.querySelectorAll(`#log li[data-event='${arguments[0]}']`).length",
        json!([kind]),
    )
    .as_u64()
    .unwrap_or(0)
}

/// The `q` quantile (nearest rank).
fn quantile(v: &[f64], q: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v.get(((v.len() as f64 * q).ceil() as usize).saturating_sub(1))
        .copied()
        .unwrap_or(f64::NAN)
}

/// The centroid of `object` in the scene `config` shows at `seed`, from `ace render`'s
/// segmentation and its legend (where a person would click).
fn centroid_of(config: &Path, seed: u64, object: &str) -> (f64, f64) {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ace"))
        .current_dir(root())
        .args(["render", "--seed", &seed.to_string(), "--config"])
        .arg(config)
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let legend = std::fs::read_to_string(dir.path().join("segmentation-legend.txt")).unwrap();
    let hex = legend
        .lines()
        .find(|l| l.split_whitespace().last() == Some(object))
        .and_then(|l| l.split_whitespace().next())
        .unwrap_or_else(|| panic!("{object} not in {legend}"));
    let rgb: Vec<u8> = (0..3)
        .map(|i| u8::from_str_radix(&hex[1 + 2 * i..3 + 2 * i], 16).unwrap())
        .collect();
    let seg = image::open(dir.path().join("segmentation.png"))
        .unwrap()
        .to_rgb8();
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
    for (x, y, p) in seg.enumerate_pixels() {
        if p.0[..] == rgb[..] {
            sx += x as f64;
            sy += y as f64;
            n += 1.0;
        }
    }
    assert!(n > 20.0, "{object} hardly visible");
    (sx / n + 0.5, sy / n + 0.5)
}

#[test]
fn an_episode_approved_by_clicks_in_two_tabs_succeeds_and_the_console_refuses_strangers() {
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let task = fresh("console-approve");
    let json_path = root().join(format!("target/{task}.json"));
    let mut ace = Ace::start(&[
        "run",
        "--ui",
        "--config",
        "configs/sim-formula.toml",
        "--task",
        &task,
        "--json",
        json_path.to_str().unwrap(),
        "make an equation that equals 7",
    ]);

    // Strangers: no token, a wrong one, a rebinding Host, a change by GET or without the
    // header token, a foreign Origin.
    let bare = |path: &str, headers: &[(&str, &str)]| http(ace.port, "GET", path, headers, None).0;
    assert_eq!(bare("/", &[]), 401);
    assert_eq!(bare("/?token=0123456789abcdef0123456789abcdef", &[]), 401);
    assert_eq!(
        bare(
            &format!("/api/stream?token={}", ace.token),
            &[("Host", "attacker.example:80")]
        ),
        403
    );
    assert_eq!(
        bare(
            &format!("/?token={}", ace.token),
            &[("Host", &format!("attacker.example:{}", ace.port))]
        ),
        403
    );
    assert_eq!(
        bare(&format!("/api/stop?token={}", ace.token), &[]),
        405,
        "GET changes nothing"
    );
    let (code, _) = http(
        ace.port,
        "POST",
        &format!("/api/stop?token={}", ace.token),
        &[("Content-Type", "application/json")],
        Some("{}"),
    );
    assert_eq!(code, 401, "a change needs the token in its header");
    let (code, _) = ace.post("/api/stop", "{}", &[("Origin", "http://attacker.example")]);
    assert_eq!(code, 403, "a change from another site");
    assert_eq!(bare(&format!("/?token={}", ace.token), &[]), 200);

    let driver = Driver::start();
    let s = driver.session();
    s.goto(&ace.url);
    let first = s.window();
    let second = s.new_tab();
    s.goto(&ace.url);
    for k in 1..=3u64 {
        s.switch_to(&first);
        assert_eq!(review(&s, k), k);
        if k == 1 {
            s.screenshot(&shots().join("1-review.png"));
        }
        // The second review is answered in the other tab, by its keyboard shortcut.
        let (answerer, watcher) = if k == 2 {
            (&second, &first)
        } else {
            (&first, &second)
        };
        s.switch_to(answerer);
        assert_eq!(review(&s, k), k);
        if k == 2 {
            s.press("a");
        } else {
            s.click("#approve");
        }
        s.switch_to(watcher);
        s.wait_for(
            "the other tab to see the answer",
            60,
            &format!(
                "const r = document.getElementById('review'); return r.dataset.review === '{k}' && r.dataset.state === 'answered' && document.getElementById('review-note').textContent.includes('by tab-')"
            ),
        );
        if k == 1 {
            s.screenshot(&shots().join("2-answered-in-another-tab.png"));
        }
        let (code, body) = ace.post(&format!("/api/review/{k}"), r#"{"verdict":"approve"}"#, &[]);
        assert_eq!(code, 409, "one decision counts: {body}");
    }
    s.switch_to(&first);
    s.wait_for(
        "the run to close",
        240,
        "return document.body.dataset.closed === 'yes'",
    );
    s.screenshot(&shots().join("3-succeeded.png"));
    let status = s.js(
        "return document.getElementById('status').textContent",
        json!([]),
    );
    assert_eq!(status, "succeeded");
    let lat: Vec<f64> =
        serde_json::from_value(s.js("return window.aceStats.latencies", json!([]))).unwrap();
    assert!(lat.len() > 20, "{} live messages measured", lat.len());
    let report = json!({
        "messages": lat.len(),
        "p50_ms": quantile(&lat, 0.5),
        "p95_ms": quantile(&lat, 0.95),
        "max_ms": lat.iter().cloned().fold(0.0, f64::max),
    });
    eprintln!("console latency (event → browser): {report}");
    std::fs::write(
        root().join("target/console-latency.json"),
        report.to_string(),
    )
    .unwrap();
    assert_eq!(ace.wait(120), 0, "{}", ace.said());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    assert_eq!(summary["success"], true);
    assert_eq!(summary["approvals"], 3);
    assert_eq!(summary["ground_truth"]["satisfied"], true);

    // Looking back on the same run from its directory.
    let dir = root().join("runs").join(&task);
    assert!(dir.join("events.jsonl").is_file());
    let mut ui = Ace::start(&["ui", dir.to_str().unwrap(), "--ui-port", "0"]);
    s.goto(&ui.url);
    s.wait_for("the look-back page", 60, "return document.body.dataset.closed === 'yes' && !document.getElementById('timeline').hidden");
    let verified = events_seen(&s, "verified");
    assert_eq!(verified, 3, "every step's outcome on the timeline");
    // Scrub back to the middle: fewer events shown, a picture of that moment.
    s.js(
        "const r = document.getElementById('scrub'); r.value = String(Math.floor(Number(r.max) / 2)); r.dispatchEvent(new Event('input'));",
        json!([]),
    );
    assert!(events_seen(&s, "verified") < 3);
    s.wait_for("a picture at the middle", 30, "const v = document.getElementById('view'); return !v.hidden && v.complete && v.naturalWidth > 0");
    s.screenshot(&shots().join("4-look-back-middle.png"));
    // Stopping does nothing on a finished run.
    let (code, _) = ui.post("/api/stop", "{}", &[]);
    assert_eq!(code, 409);
    sigterm(ui.child.id());
    assert_eq!(ui.wait(30), 0);
}

fn sigterm(pid: u32) {
    Command::new("kill").arg(pid.to_string()).status().unwrap();
}

#[test]
fn a_wrong_mask_is_corrected_by_a_click_and_the_stop_button_stops_the_arm() {
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    // A grounder that misplaces every zone by (40, 20) px, and whose best candidate for a
    // text alone is another object.
    let config = variant(
        "console-wrong-masks",
        &[
            (
                "[grounder]\nkind = \"sim-oracle\"\n",
                "[grounder]\nkind = \"sim-oracle\"\nnoise = { wrong_object_rate = 1.0, zone_error_rate = 1.0, zone_shift_px = 40 }\n",
            ),
            // Five rounds of review on step 1 (the default gives up after four).
            ("[engine]\n", "[engine]\nmax_review_rounds = 6\n"),
        ],
    );
    let task = fresh("console-correct");
    let mut ace = Ace::start(&[
        "run",
        "--ui",
        "--config",
        config.to_str().unwrap(),
        "--task",
        &task,
        "make an equation that equals 7",
    ]);
    let driver = Driver::start();
    let s = driver.session();
    s.goto(&ace.url);
    assert_eq!(review(&s, 1), 1);
    let text = s.js(
        "return document.getElementById('review-text').textContent",
        json!([]),
    );
    assert_eq!(
        text, "pick the 1 cube, place into slot 1",
        "the plan this test knows"
    );
    s.screenshot(&shots().join("5-wrong-mask.png"));
    let click = |at: (f64, f64)| click_pixel(&s, "view", at);
    // The place is wrong (the grounder shifts every zone by (40, 20) px): the slot is 40 px
    // left of it and 20 px up. A click says where the cube should stand; the first shows how
    // far the footprint sits from its standing point, the second puts it on the slot.
    let place = ace.centroid(1, 255);
    let slot = (place.0 - 40.0, place.1 - 20.0);
    s.click("input[name='clickmode'][value='place']");
    click(slot);
    assert_eq!(review(&s, 2), 2, "the corrected mask is shown again");
    let moved = ace.centroid(2, 255);
    assert!(
        (moved.0 - slot.0).abs() < 10.0 && (moved.1 - slot.1).abs() < 10.0,
        "the place follows the click: {place:?} → {moved:?}, clicked {slot:?}"
    );
    click((2.0 * slot.0 - moved.0, 2.0 * slot.1 - moved.1));
    assert_eq!(review(&s, 3), 3);
    let placed = ace.centroid(3, 255);
    assert!(
        (placed.0 - slot.0).abs() < 2.0 && (placed.1 - slot.1).abs() < 2.0,
        "{placed:?} vs {slot:?}"
    );
    let right = centroid_of(&config, 0, "cube_1");
    let pick = ace.centroid(3, 127);
    assert!(
        (pick.0 - right.0).abs() + (pick.1 - right.1).abs() < 6.0,
        "the pick is the 1 cube: {pick:?} vs {right:?}"
    );
    // A negative click on the 1: "not this object" brings another cube…
    s.click("input[name='clickmode'][value='not']");
    click(right);
    assert_eq!(
        review(&s, 4),
        4,
        "grounded again without it and shown again"
    );
    let other = ace.centroid(4, 127);
    assert!(
        (other.0 - right.0).abs() + (other.1 - right.1).abs() > 10.0,
        "the excluded cube is not proposed again: {other:?}"
    );
    // …and its number on the picture (the 1 cube is object 1) takes it back, the corrected
    // place kept.
    let marks = s.js(
        "return [...document.querySelectorAll('#marks .mark')].map(m => m.textContent + ' ' + m.title)",
        json!([]),
    );
    assert!(
        marks.as_array().unwrap().iter().any(|m| m == "1 1 cube"),
        "{marks}"
    );
    s.click("input[name='clickmode'][value='pick']");
    s.press("1");
    assert_eq!(review(&s, 5), 5);
    let now = ace.centroid(5, 127);
    assert!(
        (now.0 - right.0).abs() + (now.1 - right.1).abs() < 6.0,
        "{now:?} vs {right:?}; the page: {}",
        s.js("return document.body.innerText", json!([]))
    );
    let kept = ace.centroid(5, 255);
    assert!(
        (kept.0 - placed.0).abs() < 2.0 && (kept.1 - placed.1).abs() < 2.0,
        "the place stays where it was clicked: {kept:?} vs {placed:?}"
    );
    s.screenshot(&shots().join("6-corrected-by-a-click.png"));
    let said = s.js("return document.body.innerText", json!([]));
    assert!(said.as_str().unwrap().contains("review 5"), "{said}");
    s.click("#approve");
    // The corrected step lands: the verifier sees the 1 cube in slot 1.
    s.wait_for(
        "step 1 to be verified",
        240,
        "return [...document.querySelectorAll(\"#log li[data-event='verified']\")].map(l => l.textContent).join(' ')",
    );
    let verified = s.js(
        "return document.querySelector(\"#log li[data-event='verified']\").textContent",
        json!([]),
    );
    assert!(
        verified.as_str().unwrap().contains("succeeded"),
        "{verified}"
    );
    // Step 2 as proposed (its place is wrong too, but this test stops before it lands).
    assert_eq!(review(&s, 6), 6);
    s.click("#approve");
    s.wait_for(
        "step 2's execution to begin",
        120,
        "return [...document.querySelectorAll(\"#log li[data-event='step-started']\")].length >= 2 && document.getElementById('log').lastElementChild.dataset.event === 'chunk-executed'",
    );
    // The executing step live: the latest frame with the tracked mask.
    s.wait_for(
        "the live view",
        60,
        "const v = document.getElementById('view'); return v.src.includes('/api/live.png') && v.complete && v.naturalWidth > 0",
    );
    s.screenshot(&shots().join("7-executing.png"));
    // Pause: the engine says it holds, and no chunk runs while it does; then it goes on.
    s.click("#pause");
    s.wait_for(
        "the arm to pause",
        60,
        "return [...document.querySelectorAll(\"#log li[data-event='paused']\")].some(l => l.textContent.includes('paused'))",
    );
    let ticks = "return document.getElementById('log').lastElementChild.textContent";
    let held = s.js(ticks, json!([]));
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(held, s.js(ticks, json!([])), "nothing ran while paused");
    s.wait_for(
        "the Resume button",
        10,
        "return document.getElementById('pause').textContent === 'Resume arm'",
    );
    s.click("#pause");
    s.wait_for(
        "the arm to go on",
        60,
        "return [...document.querySelectorAll(\"#log li[data-event='paused']\")].some(l => l.textContent.includes('goes on'))",
    );
    s.click("#stop");
    assert_eq!(
        ace.wait(60),
        130,
        "a console stop exits as an interruption: {}",
        ace.said()
    );
    s.wait_for("the page to say the arm stopped", 30, "return document.body.dataset.closed === 'yes' && document.getElementById('log').textContent.includes('stop pressed in the console')");
    s.screenshot(&shots().join("8-stopped.png"));
    let journal =
        std::fs::read_to_string(root().join("runs").join(&task).join("journal.jsonl")).unwrap();
    let last = journal.lines().last().unwrap();
    assert!(
        last.contains("\"interrupted\"") && last.contains("stop pressed in the console"),
        "{last}"
    );
    // The correction was the person's: the journal's mask after it is a human edit of the 1.
    assert!(
        journal.contains("\"provenance\":\"human-edit\""),
        "corrected mask journaled"
    );
    assert!(
        ace.said().contains("stopped from the console"),
        "{}",
        ace.said()
    );
}

#[test]
fn a_rejection_with_feedback_replans_and_a_chat_message_changes_the_plan() {
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let task = fresh("console-replan");
    let mut ace = Ace::start(&[
        "run",
        "--ui",
        "--config",
        "configs/sim-formula.toml",
        "--task",
        &task,
        "make an equation that equals 7",
    ]);
    let driver = Driver::start();
    let s = driver.session();
    s.goto(&ace.url);
    assert_eq!(review(&s, 1), 1);
    s.type_into("#feedback", "use the 5 instead");
    s.click("#reject");
    assert_eq!(review(&s, 2), 2);
    let text = s.js(
        "return document.getElementById('review-text').textContent",
        json!([]),
    );
    assert!(
        text.as_str().unwrap().contains("5 cube"),
        "the replanned step: {text}"
    );
    let steps = s.js(
        "return [...document.querySelectorAll('#steps li')].map(l => l.textContent).join(' | ')",
        json!([]),
    );
    assert!(steps.as_str().unwrap().contains("superseded"), "{steps}");
    s.screenshot(&shots().join("9-replanned-after-a-rejection.png"));
    // Painting: the mask as it is, a stroke of the pick brush on the cube, then "Use this
    // mask" (a painted mask is the person's approval).
    s.click("#paint");
    s.wait_for(
        "the painter",
        30,
        "return !document.getElementById('paint-canvas').hidden",
    );
    let pick = ace.centroid(2, 127);
    click_pixel(&s, "paint-canvas", pick);
    s.screenshot(&shots().join("9b-painting.png"));
    s.click("#paint-send");
    s.wait_for(
        "the painted mask to be taken",
        60,
        "return document.getElementById('review-note').textContent.startsWith('mask')",
    );
    s.wait_for(
        "execution to begin",
        120,
        "return document.querySelectorAll(\"#log li[data-event='chunk-executed']\").length > 0",
    );
    let remaining = "return [...document.querySelectorAll('#steps li:not(.superseded)')].map(l => l.firstChild.textContent).join(' | ')";
    let before = s.js(remaining, json!([]));
    // Mid-run: a new target. The planner hears it after the current step.
    s.type_into("#say", "actually, make it equal 8");
    s.click("#chat button");
    s.wait_for(
        "the plan to change",
        240,
        "return [...document.querySelectorAll('#log li[data-event=\"planned\"]')].length >= 3",
    );
    s.wait_for(
        "the dialogue to show the message",
        30,
        "return document.getElementById('dialogue').textContent.includes('make it equal 8')",
    );
    let after = s.js(remaining, json!([]));
    assert_ne!(before, after, "the message changed the remaining plan");
    s.screenshot(&shots().join("10-replanned-after-a-message.png"));
    s.click("#stop");
    assert_eq!(ace.wait(120), 130, "{}", ace.said());
    let journal =
        std::fs::read_to_string(root().join("runs").join(&task).join("journal.jsonl")).unwrap();
    assert!(
        journal.contains("\"provenance\":\"human-edit\""),
        "the painted mask is journaled as the person's"
    );
}
