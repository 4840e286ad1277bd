//! Diffusion Policy kernels and inference (criterion): the UNet's streaming conv1d against
//! candle's conv1d at real size, the encoder's im2col conv2d against candle's conv2d on a
//! ResNet18 layer, and a whole DDIM-10 inference of the tiny parity checkpoint.
//! The side-by-side comparison with LeRobot's torch is `tools/lerobot/bench_diffusion.py`.

use std::path::Path;

use ace_backends::diffusion::conv1d::StreamConv1d;
use ace_backends::diffusion::conv2d::Conv2dLayer;
use ace_backends::diffusion::{DiffusionPolicy, LoadOptions, Observation, SchedulerKind, fixtures};
use candle_core::{DType, Device, Module, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};

fn filled(shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
        .collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

fn bench(c: &mut Criterion) {
    // the deepest UNet level at real size: Conv1d(2048, 2048, 5) on 4 time steps (84 MB)
    let w = filled(&[2048, 2048, 5]);
    let b = filled(&[2048]);
    let x = filled(&[1, 2048, 4]);
    let ours = StreamConv1d::conv(&w, Some(&b), 1, 2).unwrap();
    let cfg = candle_nn::Conv1dConfig {
        padding: 2,
        ..Default::default()
    };
    let theirs = candle_nn::Conv1d::new(w, Some(b), cfg);
    let mut g = c.benchmark_group("conv1d 2048x2048x5, T=4");
    g.sample_size(20);
    g.bench_function("ace stream", |bch| bch.iter(|| ours.forward(&x).unwrap()));
    g.bench_function("candle", |bch| bch.iter(|| theirs.forward(&x).unwrap()));
    g.finish();

    // ResNet18 layer2: Conv2d(128, 128, 3) on 14×14, two images
    let w = filled(&[128, 128, 3, 3]);
    let x = filled(&[2, 128, 14, 14]);
    let mut tensors = std::collections::HashMap::new();
    tensors.insert("weight".to_string(), w.clone());
    let vb = candle_nn::VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu);
    let ours = Conv2dLayer::load(128, 128, 3, 1, vb).unwrap();
    let cfg = candle_nn::Conv2dConfig {
        padding: 1,
        ..Default::default()
    };
    let theirs = candle_nn::Conv2d::new(w, None, cfg);
    let mut g = c.benchmark_group("conv2d 128x128x3, 2x14x14");
    g.bench_function("ace im2col", |bch| bch.iter(|| ours.forward(&x).unwrap()));
    g.bench_function("candle", |bch| bch.iter(|| theirs.forward(&x).unwrap()));
    g.finish();

    // the tiny parity checkpoint, one inference on fresh observations
    let dir = tempfile::tempdir().unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/diffusion/gn1");
    fixtures::materialize(&src, dir.path()).unwrap();
    let opts = LoadOptions {
        scheduler: Some(SchedulerKind::Ddim),
        inference_steps: Some(10),
        ..LoadOptions::default()
    };
    let mut p = DiffusionPolicy::load(dir.path(), &opts).unwrap();
    let obs = |v: f32| Observation {
        images: vec![vec![v; 3 * 64 * 64]],
        state: vec![v; 6],
    };
    let mut g = c.benchmark_group("diffusion gn1");
    g.sample_size(20);
    g.bench_function("DDIM-10 inference, 2 fresh observations", |bch| {
        bch.iter(|| {
            p.reset();
            p.push_observation(&obs(0.2)).unwrap();
            p.predict_chunk(&obs(0.7), None).unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
