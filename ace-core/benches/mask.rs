//! GoalMask operations at 640×480 against copying the mask (the floor any operation pays).

use std::hint::black_box;

use ace_core::{BBox, BinaryMask, GoalMask, MaskRole, PixelPoint};
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let (w, h) = (640, 480);
    let pick = BinaryMask::rect(
        w,
        h,
        BBox {
            x0: 100,
            y0: 120,
            x1: 160,
            y1: 180,
        },
    );
    let other = BinaryMask::rect(
        w,
        h,
        BBox {
            x0: 130,
            y0: 150,
            x1: 190,
            y1: 210,
        },
    );
    let mask = GoalMask::compose(&pick, PixelPoint::new(400.0, 300.0)).unwrap();
    let mut g = c.benchmark_group("goal_mask_640x480");
    g.bench_function("copy (baseline)", |b| {
        b.iter(|| black_box(mask.as_bytes().to_vec()))
    });
    g.bench_function("iou", |b| {
        b.iter(|| black_box(mask.iou(MaskRole::Pick, black_box(&other)).unwrap()))
    });
    g.bench_function("centroid", |b| {
        b.iter(|| black_box(mask.centroid(MaskRole::Place)))
    });
    g.bench_function("area", |b| b.iter(|| black_box(mask.area(MaskRole::Pick))));
    g.bench_function("compose", |b| {
        b.iter(|| {
            black_box(GoalMask::compose(black_box(&pick), PixelPoint::new(400.0, 300.0)).unwrap())
        })
    });
    g.bench_function("from_regions", |b| {
        b.iter(|| black_box(GoalMask::from_regions(black_box(&pick), black_box(&other)).unwrap()))
    });
    g.bench_function("bbox", |b| b.iter(|| black_box(mask.bbox(MaskRole::Pick))));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
