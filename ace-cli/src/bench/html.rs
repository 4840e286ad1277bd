//! `ace bench --report DIR`: an HTML page a lab can paste from — this run's row beside the
//! paper's, bar charts of SR and GA with their 95 % intervals, failures by stage, and every
//! trial with its overlays. Charts are SVG drawn by `plotters`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;

use super::bank::Task;
use super::report::Aggregate;
use super::score::wilson;
use super::trial::TrialRecord;

/// One row of a results table: a setting and its numbers (SR, GA as fractions with their
/// intervals; FGS for formula).
struct Row {
    name: String,
    fgs: Option<f64>,
    sr: (f64, f64, f64),
    ga: (f64, f64, f64),
}

/// The paper's ACE rows (Tables 1 and 2b), 10 physical trials each; intervals are Wilson's on
/// that n so they compare with this run's.
fn paper_rows(task: Task) -> Vec<Row> {
    let of = |pct: f64| {
        let k = (pct / 10.0).round() as usize;
        let (lo, hi) = wilson(k, 10);
        (pct / 100.0, lo, hi)
    };
    let (without, full) = match task {
        Task::Formula => ((Some(13.2), 30.0, 70.0), (Some(17.8), 50.0, 90.0)),
        Task::Retrieval => ((None, 20.0, 60.0), (None, 70.0, 90.0)),
    };
    vec![
        Row {
            name: "paper: ACE w/o human verification".into(),
            fgs: without.0,
            sr: of(without.1),
            ga: of(without.2),
        },
        Row {
            name: "paper: ACE (full framework)".into(),
            fgs: full.0,
            sr: of(full.1),
            ga: of(full.2),
        },
    ]
}

/// Every stage a failure is charged to, in the loop's order.
const STAGES: [&str; 7] = [
    "planning",
    "approval",
    "grounding",
    "tracking",
    "grasp/policy",
    "verification",
    "other",
];

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn pct(v: (f64, f64, f64)) -> String {
    format!("{:.1} [{:.0}–{:.0}]", v.0 * 100.0, v.1 * 100.0, v.2 * 100.0)
}

/// A bar per row with its interval, 0–100 %.
fn bars(path: &Path, title: &str, rows: &[(String, (f64, f64, f64))]) -> anyhow::Result<()> {
    let root = SVGBackend::new(path, (560, 340)).into_drawing_area();
    root.fill(&WHITE)?;
    let n = rows.len() as u32;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(56)
        .y_label_area_size(44)
        .build_cartesian_2d((0u32..n.saturating_sub(1)).into_segmented(), 0f64..100f64)?;
    let label = |v: &SegmentValue<u32>| match v {
        SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => rows
            .get(*i as usize)
            .map(|r| r.0.clone())
            .unwrap_or_default(),
        SegmentValue::Last => String::new(),
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .y_desc("%")
        .x_label_formatter(&label)
        .x_label_style(("sans-serif", 12))
        .draw()?;
    // The paper's bars grey, this project's runs green.
    let colour = |i: usize| {
        if rows[i].0.starts_with("paper") {
            RGBColor(150, 150, 150)
        } else {
            RGBColor(31, 111, 58)
        }
    };
    chart.draw_series(rows.iter().enumerate().map(|(i, (_, v))| {
        let i = i as u32;
        Rectangle::new(
            [
                (SegmentValue::Exact(i), 0.0),
                (SegmentValue::Exact(i + 1), v.0 * 100.0),
            ],
            colour(i as usize).filled(),
        )
        .into_dyn()
    }))?;
    // The 95 % interval of each bar.
    chart.draw_series(rows.iter().enumerate().map(|(i, (_, v))| {
        PathElement::new(
            vec![
                (SegmentValue::CenterOf(i as u32), v.1 * 100.0),
                (SegmentValue::CenterOf(i as u32), v.2 * 100.0),
            ],
            BLACK.stroke_width(2),
        )
    }))?;
    root.present()?;
    Ok(())
}

/// Failures by the stage they are charged to.
fn failures(path: &Path, a: &Aggregate) -> anyhow::Result<()> {
    let root = SVGBackend::new(path, (560, 340)).into_drawing_area();
    root.fill(&WHITE)?;
    let counts: Vec<usize> = STAGES
        .iter()
        .map(|s| a.failures.get(*s).copied().unwrap_or(0))
        .collect();
    let top = counts.iter().copied().max().unwrap_or(0).max(1) as u32;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "failures by stage ({} of {} trials)",
                counts.iter().sum::<usize>(),
                a.n
            ),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(44)
        .build_cartesian_2d(
            (0u32..STAGES.len() as u32 - 1).into_segmented(),
            0u32..top + 1,
        )?;
    let label = |v: &SegmentValue<u32>| match v {
        SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
            STAGES.get(*i as usize).copied().unwrap_or("").to_string()
        }
        SegmentValue::Last => String::new(),
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .y_desc("trials")
        .x_label_formatter(&label)
        .x_label_style(("sans-serif", 11))
        .draw()?;
    chart.draw_series(
        Histogram::vertical(&chart)
            .style(RGBColor(200, 70, 60).filled())
            .margin(8)
            .data(
                counts
                    .iter()
                    .enumerate()
                    .map(|(i, c)| (i as u32, *c as u32)),
            ),
    )?;
    root.present()?;
    Ok(())
}

/// The pictures a trial's run directory kept, relative to the report directory `dir`
/// (`trials` is where the trials' run directories are, relative to it).
fn overlays(dir: &Path, trials: &Path, index: usize) -> Vec<String> {
    let rel = format!("{}/bench-{index}/overlays", trials.display());
    let mut out: Vec<String> = std::fs::read_dir(dir.join(&rel))
        .map(|entries| {
            entries
                .flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.ends_with(".png"))
                .map(|n| format!("{rel}/{n}"))
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

/// One bench run on the page.
pub struct Run<'a> {
    /// Its setting in words (approval, noise, stack file).
    pub setting: String,
    /// Its aggregate.
    pub aggregate: &'a Aggregate,
    /// Its trials.
    pub records: &'a [TrialRecord],
    /// Where its trials' run directories are (`trials/bench-<i>/overlays`), relative to the
    /// report, when it kept them.
    pub trials: Option<&'a Path>,
}

/// Writes `index.html` and its charts into `dir`: the paper's rows, then one row (and bar) per
/// run, failures by stage per run, and every run's trials.
pub fn write(dir: &Path, task: Task, runs: &[Run]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut rows = paper_rows(task);
    let ours = rows.len();
    for (i, r) in runs.iter().enumerate() {
        rows.push(Row {
            name: if runs.len() == 1 {
                format!("this run: {}", r.setting)
            } else {
                format!("run {}: {}", i + 1, r.setting)
            },
            fgs: r.aggregate.mean_fgs,
            sr: r.aggregate.success_rate,
            ga: r.aggregate.grounding_accuracy,
        });
    }
    // Short names under the bars; the table says them in full.
    let short = |i: usize| match i {
        0 => "paper, w/o verification".to_string(),
        1 => "paper, full".to_string(),
        _ if runs.len() == 1 => "this run".to_string(),
        _ => format!("run {}", i - ours + 1),
    };
    let series = |f: fn(&Row) -> (f64, f64, f64)| -> Vec<(String, (f64, f64, f64))> {
        rows.iter()
            .enumerate()
            .map(|(i, r)| (short(i), f(r)))
            .collect()
    };
    bars(
        &dir.join("sr.svg"),
        "success rate (SR), 95 % interval",
        &series(|r| r.sr),
    )
    .context("drawing sr.svg")?;
    bars(
        &dir.join("ga.svg"),
        "grounding accuracy (GA), 95 % interval",
        &series(|r| r.ga),
    )
    .context("drawing ga.svg")?;
    for (i, r) in runs.iter().enumerate() {
        let name = format!("failures-{}.svg", i + 1);
        failures(&dir.join(&name), r.aggregate).with_context(|| format!("drawing {name}"))?;
    }

    let mut h = String::new();
    let task_name = match task {
        Task::Formula => "Semantic formula assembly",
        Task::Retrieval => "Constraint retrieval",
    };
    let _ = write!(
        h,
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>ace bench: {task_name}</title>\
         <style>body{{font-family:system-ui,sans-serif;max-width:1100px;margin:24px auto;padding:0 16px;color:#222}}\
         table{{border-collapse:collapse;margin:12px 0}}td,th{{border:1px solid #ccc;padding:4px 10px;text-align:left}}\
         th{{background:#f3f3f3}}tr.this td{{font-weight:600;background:#eef7ee}}.ok{{color:#1f6f3a}}.fail{{color:#b3261e}}\
         .charts img{{width:48%;min-width:420px}}.shots img{{width:200px;margin:2px;border:1px solid #ddd}}</style></head><body>\
         <h1>ace bench — {task_name}</h1>"
    );
    h.push_str(
        "<p>Success and grounding are judged against the simulator's ground truth; intervals are Wilson 95 %. \
         The paper's rows are its own 10 physical trials per task (Tables 1 and 2b).</p>",
    );
    h.push_str("<table><tr><th>Method</th><th>trials</th>");
    if task == Task::Formula {
        h.push_str("<th>avg. FGS (max 20)</th>");
    }
    h.push_str("<th>SR (%) [95% CI]</th><th>GA (%) [95% CI]</th></tr>");
    for (i, r) in rows.iter().enumerate() {
        let n = if i < ours {
            10
        } else {
            runs[i - ours].aggregate.n
        };
        let _ = write!(
            h,
            "<tr{}><td>{}</td><td>{n}</td>",
            if i >= ours { " class=\"this\"" } else { "" },
            escape(&r.name)
        );
        if task == Task::Formula {
            let _ = write!(h, "<td>{:.1}</td>", r.fgs.unwrap_or(0.0));
        }
        let _ = write!(h, "<td>{}</td><td>{}</td></tr>", pct(r.sr), pct(r.ga));
    }
    h.push_str("</table>");
    h.push_str("<div class=\"charts\"><img src=\"sr.svg\" alt=\"success rate\"><img src=\"ga.svg\" alt=\"grounding accuracy\">");
    for i in 0..runs.len() {
        let _ = write!(
            h,
            "<img src=\"failures-{}.svg\" alt=\"failures by stage, {}\">",
            i + 1,
            escape(&short(ours + i))
        );
    }
    h.push_str("</div>");
    for (i, r) in runs.iter().enumerate() {
        let a = r.aggregate;
        let v = &a.verifier;
        let _ = write!(
            h,
            "<h2>{}</h2><ul><li>step grounding accuracy {:.1} %</li><li>reviews per step {:.2}</li>\
             <li>replanning rate {:.0} %</li><li>retries per episode {:.2}</li><li>wall {:.1} s per episode</li>\
             <li>the engine's verdict against the truth: {} true successes, {} false successes, {} missed, {} true failures</li></ul>",
            escape(&rows[ours + i].name),
            a.step_grounding_accuracy * 100.0,
            a.approvals_per_step,
            a.replanning_rate * 100.0,
            a.retries_per_episode,
            a.wall_s_per_episode,
            v.true_successes,
            v.false_successes,
            v.missed_successes,
            v.true_failures
        );
        h.push_str("<table><tr><th>#</th><th>seed</th><th>instruction</th><th>result</th><th>FGS</th><th>GA</th><th>failed at</th><th>overlays</th></tr>");
        for t in r.records {
            let shots: String = r
                .trials
                .map(|d| overlays(dir, d, t.index))
                .unwrap_or_default()
                .iter()
                .map(|p| {
                    format!("<a href=\"{p}\"><img src=\"{p}\" alt=\"{p}\" loading=\"lazy\"></a>")
                })
                .collect();
            let _ = write!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td class=\"{}\">{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"shots\">{}</td></tr>",
                t.index,
                t.episode.seed,
                escape(&t.episode.instruction),
                if t.success { "ok" } else { "fail" },
                if t.success { "success" } else { "failure" },
                t.fgs.map(|f| f.total.to_string()).unwrap_or_default(),
                if t.grounding_ok { "ok" } else { "miss" },
                t.cause
                    .map(|c| format!("{c:?}").to_lowercase())
                    .unwrap_or_default(),
                if shots.is_empty() {
                    "—".to_string()
                } else {
                    shots
                }
            );
        }
        h.push_str("</table>");
    }
    h.push_str("</body></html>\n");
    std::fs::write(dir.join("index.html"), h)
        .with_context(|| format!("cannot write {}", dir.join("index.html").display()))?;
    Ok(())
}
