//! Times one ONNX model in ace's ONNX Runtime binding (ort, load-dynamic): every input filled
//! with a constant, dynamic dimensions set to `--dynamic N`, `--threads` intra-op threads.
//! Prints the p50 and mean in microseconds as JSON; `tools/onnx/bench_ort.py` runs it beside
//! Python onnxruntime on the same model.
//!
//!     cargo run --release -p ace-backends --features onnx --example onnx_bench -- MODEL.onnx \
//!         --iters 2000 --threads 1 --dynamic 2

use std::path::PathBuf;
use std::time::Instant;

use ace_backends::onnx::model::{OnnxModel, TensorData};
use ace_backends::onnx::runtime;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let model = PathBuf::from(
        args.next()
            .ok_or("usage: onnx_bench MODEL [--iters N] [--threads T] [--dynamic D]")?,
    );
    let (mut iters, mut threads, mut dynamic) = (1000usize, 1usize, 1usize);
    while let Some(flag) = args.next() {
        let value: usize = args.next().ok_or("a flag needs a value")?.parse()?;
        match flag.as_str() {
            "--iters" => iters = value,
            "--threads" => threads = value,
            "--dynamic" => dynamic = value,
            other => return Err(format!("unknown flag {other}").into()),
        }
    }
    let rt = runtime::runtime(None)?;
    let mut m = OnnxModel::load(&rt, &model, threads, "model")?;
    let inputs: Vec<(String, Vec<usize>)> = m
        .inputs()
        .iter()
        .map(|s| {
            let shape = s
                .shape
                .iter()
                .map(|&d| if d > 0 { d as usize } else { dynamic })
                .collect();
            (s.name.clone(), shape)
        })
        .collect();
    let outputs: Vec<String> = m.outputs().iter().map(|s| s.name.clone()).collect();
    let out_refs: Vec<&str> = outputs.iter().map(String::as_str).collect();
    let feeds = || {
        inputs
            .iter()
            .map(|(n, shape)| {
                (
                    n.as_str(),
                    TensorData::new(shape.clone(), vec![0.5; shape.iter().product()]),
                )
            })
            .collect::<Vec<_>>()
    };
    for _ in 0..iters / 10 + 1 {
        m.run(feeds(), &out_refs)?;
    }
    let mut us = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t = Instant::now();
        m.run(feeds(), &out_refs)?;
        us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    us.sort_by(f64::total_cmp);
    let mean = us.iter().sum::<f64>() / us.len() as f64;
    println!(
        "{{\"p50_us\": {:.2}, \"mean_us\": {mean:.2}, \"iters\": {iters}}}",
        us[us.len() / 2]
    );
    Ok(())
}
