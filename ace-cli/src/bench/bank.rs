//! The instruction bank and the seeded draw of one episode: cubes, target, phrasing.

use std::path::Path;

use ace_backends::rng::SeededRng;
use anyhow::Context;
use serde::{Deserialize, Serialize};

/// The phrasings of `configs/bench/phrasings.toml`.
#[derive(Debug, Clone, Deserialize)]
pub struct Bank {
    /// Formula templates with `{n}`.
    pub formula: Vec<String>,
    /// Retrieval templates with `{t}`, `{a}`, `{b}`.
    pub retrieval: Vec<String>,
}

impl Bank {
    /// Reads and checks a bank: at least 20 phrasings per task, each with its placeholders.
    pub fn load(path: &Path) -> anyhow::Result<Bank> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let bank: Bank = toml::from_str(&text)
            .with_context(|| format!("{} is not a phrasing bank", path.display()))?;
        anyhow::ensure!(
            bank.formula.len() >= 20 && bank.retrieval.len() >= 20,
            "{}: need at least 20 phrasings per task",
            path.display()
        );
        for f in &bank.formula {
            anyhow::ensure!(
                f.contains("{n}"),
                "{}: formula phrasing without {{n}}: {f}",
                path.display()
            );
        }
        for r in &bank.retrieval {
            anyhow::ensure!(
                r.contains("{t}") && r.contains("{a}") && r.contains("{b}"),
                "{}: retrieval phrasing without {{t}}, {{a}} or {{b}}: {r}",
                path.display()
            );
        }
        Ok(bank)
    }
}

/// Which task family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    /// Semantic formula assembly.
    Formula,
    /// Constraint retrieval.
    Retrieval,
}

/// One episode's draw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// The trial's seed (layout and noise).
    pub seed: u64,
    /// The instruction given.
    pub instruction: String,
    /// Cube symbols on the table.
    pub cubes: Vec<String>,
    /// Formula target.
    pub target: Option<i64>,
    /// Retrieval threshold (cubes below it go to `below_side`).
    pub threshold: Option<i64>,
    /// `left` or `right`.
    pub below_side: Option<String>,
}

const WORDS: [&str; 10] = [
    "zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine",
];

fn number(rng: &mut SeededRng, n: i64) -> String {
    if (0..10).contains(&n) && rng.chance(0.4) {
        WORDS[n as usize].to_string()
    } else {
        n.to_string()
    }
}

/// Draws episode `index` of a run seeded `seed`.
pub fn draw(bank: &Bank, task: Task, seed: u64, index: usize) -> Episode {
    let trial_seed = seed
        .wrapping_mul(1_000_003)
        .wrapping_add(index as u64 * 7919 + 1);
    let mut rng = SeededRng::new(trial_seed);
    let mut digits: Vec<i64> = (0..10).collect();
    rng.shuffle(&mut digits);
    match task {
        Task::Formula => {
            digits.truncate(5);
            let ops = ["+", "-"];
            // Targets some pair of distinct cubes reaches with + or −, between 1 and 9.
            let mut reachable = Vec::new();
            for (i, a) in digits.iter().enumerate() {
                for (j, b) in digits.iter().enumerate() {
                    if i != j {
                        for v in [a + b, a - b] {
                            if (1..=9).contains(&v) && !reachable.contains(&v) {
                                reachable.push(v);
                            }
                        }
                    }
                }
            }
            reachable.sort();
            let target = reachable[rng.below(reachable.len())];
            let template = &bank.formula[rng.below(bank.formula.len())];
            let mut cubes: Vec<String> = digits.iter().map(|d| d.to_string()).collect();
            cubes.extend(ops.iter().map(|s| s.to_string()));
            Episode {
                seed: trial_seed,
                instruction: template.replace("{n}", &number(&mut rng, target)),
                cubes,
                target: Some(target),
                threshold: None,
                below_side: None,
            }
        }
        Task::Retrieval => {
            digits.truncate(5);
            let (lo, hi) = (
                *digits.iter().min().unwrap_or(&0),
                *digits.iter().max().unwrap_or(&9),
            );
            // Both sides get at least one cube.
            let t = lo + 1 + rng.below((hi - lo).max(1) as usize) as i64;
            let below_left = rng.chance(0.5);
            let (a, b) = if below_left {
                ("left", "right")
            } else {
                ("right", "left")
            };
            let template = &bank.retrieval[rng.below(bank.retrieval.len())];
            Episode {
                seed: trial_seed,
                instruction: template
                    .replace("{t}", &number(&mut rng, t))
                    .replace("{a}", a)
                    .replace("{b}", b),
                cubes: digits.iter().map(|d| d.to_string()).collect(),
                target: None,
                threshold: Some(t),
                below_side: Some(a.to_string()),
            }
        }
    }
}
