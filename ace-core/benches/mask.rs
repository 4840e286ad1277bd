//! GoalMask operations against a memcpy of the mask (the floor any pass over it pays), at 320×240,
//! 640×480 and 1280×720 with regions covering the same share of the frame (a 60 px cube at
//! 640×480), plus a dense mask (half the frame is pick) where skipping zeros cannot help.

use std::hint::black_box;

use ace_core::{BBox, BinaryMask, GoalMask, MaskRole, PixelPoint};
use criterion::{Criterion, criterion_group, criterion_main};

fn scaled(w: u32, v: u32) -> u32 {
    v * w / 640
}

fn bench(c: &mut Criterion) {
    for (w, h) in [(320u32, 240u32), (640, 480), (1280, 720)] {
        let r = |x0, y0, x1, y1| BBox {
            x0: scaled(w, x0),
            y0: scaled(w, y0),
            x1: scaled(w, x1),
            y1: scaled(w, y1),
        };
        let pick = BinaryMask::rect(w, h, r(100, 120, 160, 180));
        let other = BinaryMask::rect(w, h, r(130, 150, 190, 210));
        let at = PixelPoint::new(scaled(w, 400) as f32, scaled(w, 300) as f32);
        let mask = GoalMask::compose(&pick, at).unwrap();
        let mut g = c.benchmark_group(format!("goal_mask_{w}x{h}"));
        // Into a buffer made once, 64 bytes off the source's offset in its page: glibc copies
        // blocks this size with `rep movsb`, which on this machine's AMD EPYC runs ~15× slower
        // when source and destination share their page offset (as two fresh 640×480 buffers
        // from mmap do); off by 64 bytes it runs at the cache's rate.
        let n = mask.as_bytes().len();
        let mut dst = vec![0u8; n + 64];
        g.bench_function("memcpy (baseline)", |b| {
            b.iter(|| {
                dst[64..64 + n].copy_from_slice(black_box(mask.as_bytes()));
                black_box(&dst);
            })
        });
        g.bench_function("iou", |b| {
            b.iter(|| black_box(mask.iou(MaskRole::Pick, black_box(&other)).unwrap()))
        });
        g.bench_function("centroid", |b| {
            b.iter(|| black_box(mask.centroid(MaskRole::Place)))
        });
        g.bench_function("area", |b| b.iter(|| black_box(mask.area(MaskRole::Pick))));
        g.bench_function("compose", |b| {
            b.iter(|| black_box(GoalMask::compose(black_box(&pick), at).unwrap()))
        });
        g.bench_function("from_regions", |b| {
            b.iter(|| {
                black_box(GoalMask::from_regions(black_box(&pick), black_box(&other)).unwrap())
            })
        });
        g.bench_function("bbox", |b| b.iter(|| black_box(mask.bbox(MaskRole::Pick))));
        if w == 640 {
            let half = BinaryMask::rect(
                w,
                h,
                BBox {
                    x0: 0,
                    y0: 0,
                    x1: w,
                    y1: h / 2,
                },
            );
            let dense = GoalMask::compose(&half, PixelPoint::new(320.0, 300.0)).unwrap();
            g.bench_function("centroid, dense (half the frame)", |b| {
                b.iter(|| black_box(dense.centroid(MaskRole::Pick)))
            });
            g.bench_function("compose, dense (half the frame)", |b| {
                b.iter(|| {
                    black_box(
                        GoalMask::compose(black_box(&half), PixelPoint::new(320.0, 300.0)).unwrap(),
                    )
                })
            });
        }
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
