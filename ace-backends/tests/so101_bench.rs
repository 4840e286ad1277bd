//! Bench (ignored by default): one control cycle = sync read of 6 Present_Position + sync
//! write of 6 Goal_Position, over the pty simulator, Rust bus vs `scservo_sdk`, in one run.
//!
//! ```text
//! python3 -m venv /tmp/feetech-venv && /tmp/feetech-venv/bin/pip install feetech-servo-sdk==1.0.0
//! SCSERVO_PYTHON=/tmp/feetech-venv/bin/python \
//!   cargo test --release -p ace-backends --no-default-features --features so101 \
//!   --test so101_bench -- --ignored --nocapture
//! ```
//!
//! Without `SCSERVO_PYTHON` only the Rust side runs.
#![cfg(feature = "so101")]

mod so101_sim;

use std::time::Instant;

use ace_backends::so101::bus::{Bus, BusOptions};
use ace_backends::so101::control_table as ct;
use so101_sim::Sim;

const IDS: [u8; 6] = [1, 2, 3, 4, 5, 6];
const CYCLES: usize = 2000;

fn summary(name: &str, mut ms: Vec<f64>, failures: usize) -> String {
    ms.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| ms[((ms.len() - 1) as f64 * p) as usize];
    let mean = ms.iter().sum::<f64>() / ms.len() as f64;
    format!(
        "| {name} | {} | {failures} | {:.3} | {:.3} | {:.3} | {:.3} |",
        ms.len(),
        q(0.5),
        mean,
        q(0.99),
        ms[ms.len() - 1]
    )
}

fn rust_cycles(sim: &Sim) -> (Vec<f64>, usize) {
    let mut bus = Bus::open(&sim.path, 1_000_000, BusOptions::default()).unwrap();
    let mut times = Vec::with_capacity(CYCLES);
    let mut failures = 0;
    for _ in 0..CYCLES {
        let t = Instant::now();
        match bus.sync_read_register(&ct::PRESENT_POSITION, &IDS) {
            Ok(pos) => {
                let goals: Vec<(u8, i32)> =
                    IDS.iter().zip(&pos).map(|(&id, &(p, _))| (id, p)).collect();
                bus.sync_write_register(&ct::GOAL_POSITION, &goals).unwrap();
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
            Err(_) => failures += 1,
        }
    }
    (times, failures)
}

fn python_cycles(sim: &Sim, python: &str) -> (Vec<f64>, usize) {
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/so101_sim/bench_scservo.py"
    );
    let out = std::process::Command::new(python)
        .args([script, &sim.path, &CYCLES.to_string()])
        .output()
        .expect("run the scservo_sdk bench");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let times = v["times_ms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    (times, v["failures"].as_u64().unwrap() as usize)
}

#[test]
#[ignore = "bench: run with --ignored --nocapture (see the file header)"]
fn sync_read_plus_sync_write_cycle() {
    let python = std::env::var("SCSERVO_PYTHON").ok();
    println!("| setup | client | cycles | failed | p50 ms | mean ms | p99 ms | max ms |");
    println!("|---|---|---|---|---|---|---|---|");
    for wire in [true, false] {
        let setup = if wire {
            "pty, 1 Mbps emulated"
        } else {
            "pty, no wire time"
        };
        let sim = Sim::start(wire);
        // Return_Delay_Time 0, as configure() writes it.
        for s in &mut sim.state().servos {
            s.set(&ct::RETURN_DELAY_TIME, 0);
        }
        let (t, f) = rust_cycles(&sim);
        println!("| {setup} {}", summary("Rust `Bus`", t, f));
        if let Some(py) = &python {
            let (t, f) = python_cycles(&sim, py);
            println!("| {setup} {}", summary("scservo_sdk 1.0.0", t, f));
        }
    }
}
