//! `onnx-sam` on Segment Anything's own decoder architecture, exported with its own
//! `SamOnnxModel` (tools/onnx/make_sam_official.py): the weights are written here from the
//! script's deterministic rule, then ace's answers are held against Python onnxruntime's (equal
//! to float rounding: the fixture's numbers come from the machine that made them, and
//! onnxruntime's kernels differ by CPU) and torch `SamPredictor`'s (pixel agreement) on a
//! 320×240 rendered frame and a 1920×1080 synthetic one, with one click and with two.
#![cfg(feature = "onnx")]

use std::path::{Path, PathBuf};
use std::time::Instant;

use ace_backends::onnx::{MaskSelection, OnnxSamConfig, OnnxSamGrounder};
use ace_core::{BinaryMask, Candidate, ErrorKind, Frame, GroundQuery, Grounder, PixelPoint};
use serde_json::Value;

#[path = "support/pattern.rs"]
mod pattern;

fn fixtures() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/sam-official"
    ))
}

fn manifest() -> Value {
    let text = std::fs::read_to_string(fixtures().join("manifest.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// `make_sam_official.py::rule_values`: splitmix64 of `seed << 32 | i`, 24 bits → [0, 1), then
/// `(2u − 1)·scale + offset` in f32, in the same order of operations.
fn rule_values(seed: u64, n: usize, scale: f32, offset: f32) -> Vec<f32> {
    (0..n as u64)
        .map(|i| {
            let mut x = (seed << 32) | i;
            x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            x ^= x >> 31;
            let u = (x >> 40) as f32 / (1u32 << 24) as f32;
            (2.0f32 * u - 1.0f32) * scale + offset
        })
        .collect()
}

/// Copies the graphs into `dir` and writes each one's external weights from the rule.
fn write_models(dir: &Path, m: &Value) {
    let tensors: std::collections::HashMap<&str, &Value> = m["tensors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| (t["name"].as_str().unwrap(), t))
        .collect();
    for (name, model) in m["models"].as_object().unwrap() {
        std::fs::copy(
            fixtures().join(format!("{name}.onnx")),
            dir.join(format!("{name}.onnx")),
        )
        .unwrap();
        let mut data = vec![0u8; model["bytes"].as_u64().unwrap() as usize];
        for p in model["placed"].as_array().unwrap() {
            let t = tensors[p["tensor"].as_str().unwrap()];
            let dims: Vec<usize> = t["dims"]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| d.as_u64().unwrap() as usize)
                .collect();
            let n: usize = dims.iter().product();
            let mut v = rule_values(
                t["seed"].as_u64().unwrap(),
                n,
                t["scale"].as_f64().unwrap() as f32,
                t["offset"].as_f64().unwrap() as f32,
            );
            if p["transposed"].as_bool().unwrap() {
                let (r, c) = (dims[0], dims[1]);
                v = (0..n).map(|i| v[(i % r) * c + i / r]).collect();
            }
            let at = p["offset"].as_u64().unwrap() as usize;
            for (i, x) in v.iter().enumerate() {
                data[at + 4 * i..at + 4 * i + 4].copy_from_slice(&x.to_le_bytes());
            }
        }
        std::fs::write(dir.join(model["data"].as_str().unwrap()), data).unwrap();
    }
}

/// FNV-1a over the mask's row-major 0/1 bytes, as `make_sam_official.py::fnv64`.
fn fnv64(mask: &BinaryMask) -> String {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for &b in mask.as_bytes() {
        h = (h ^ u64::from(b != 0)).wrapping_mul(0x0100_0000_01B3);
    }
    format!("{h:016x}")
}

fn frame(name: &str) -> Frame {
    let rgb = if name == "render_320x240" {
        ace_core::image::open(fixtures().join("frame_320x240.png"))
            .unwrap()
            .to_rgb8()
    } else {
        pattern::resize_pattern(1920, 1080)
    };
    Frame::from_rgb("test", 1, rgb)
}

fn grounder(dir: &Path, decoder: &str) -> OnnxSamGrounder {
    let mut cfg = OnnxSamConfig::new(
        dir.join("encoder.onnx"),
        dir.join(format!("{decoder}.onnx")),
    );
    cfg.threads = 1;
    cfg.mask_selection = MaskSelection::Sam;
    OnnxSamGrounder::new(cfg).unwrap()
}

fn token(c: &Candidate) -> usize {
    c.metadata["mask_token"].as_u64().unwrap() as usize
}

/// The share of pixels where `mask` equals the 1-bit PNG `png`.
fn agreement(mask: &BinaryMask, png: &str) -> f64 {
    let img = ace_core::image::open(fixtures().join(png))
        .unwrap()
        .to_luma8();
    assert_eq!(img.dimensions(), mask.size(), "{png}");
    let same = img
        .enumerate_pixels()
        .filter(|(x, y, p)| mask.get(*x, *y) == (p.0[0] > 127))
        .count();
    same as f64 / (img.width() * img.height()) as f64
}

#[tokio::test]
async fn the_official_decoder_answers_like_onnxruntime_and_sam_predictor() {
    let m = manifest();
    let dir = tempfile::tempdir().unwrap();
    write_models(dir.path(), &m);
    for (fname, f) in m["frames"].as_object().unwrap() {
        let frame = frame(fname);
        for decoder in ["decoder_multimask", "decoder_single"] {
            let sam = grounder(dir.path(), decoder);
            let t0 = Instant::now();
            sam.connect().await.unwrap();
            let load = t0.elapsed();
            for (pname, p) in f["prompts"].as_object().unwrap() {
                let points: Vec<PixelPoint> = p["points"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|xy| {
                        PixelPoint::new(
                            xy[0].as_f64().unwrap() as f32,
                            xy[1].as_f64().unwrap() as f32,
                        )
                    })
                    .collect();
                let clicks = points.len();
                let q = GroundQuery::new("", ace_core::TargetKind::Object).with_points(points);
                let t0 = Instant::now();
                let cands = sam.segment(&frame, &q).await.unwrap();
                let took = t0.elapsed();
                // Again on the cached embedding: the decoder alone.
                let t0 = Instant::now();
                let again = sam.segment(&frame, &q).await.unwrap();
                let decode = t0.elapsed();
                assert_eq!(again.len(), cands.len());
                let py = &p[decoder];
                // SAM's convention: K = 4 gives tokens 1–3 for one click, token 0 for several;
                // the single-mask export chose already.
                let want_tokens: Vec<usize> = match (decoder, clicks) {
                    ("decoder_single", _) => vec![0],
                    (_, 1) => {
                        let iou: Vec<f64> = py["iou"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|v| v.as_f64().unwrap())
                            .collect();
                        let mut t = vec![1, 2, 3];
                        t.sort_by(|a, b| iou[*b].total_cmp(&iou[*a]));
                        t
                    }
                    _ => vec![0],
                };
                let got_tokens: Vec<usize> = cands.iter().map(token).collect();
                assert_eq!(
                    got_tokens, want_tokens,
                    "{fname} {decoder} {pname}: mask tokens"
                );
                for c in &cands {
                    let t = token(c);
                    let want = &py["masks"][t];
                    let iou = py["iou"][t].as_f64().unwrap();
                    // Bit for bit on the fixture's machine; elsewhere onnxruntime picks other
                    // kernels (AVX2, AVX-512, ...) whose sums round differently: one CI machine
                    // gave 0.03416623 for 0.03416621. Rounding may flip a pixel whose logit is
                    // within an ulp of 0, never more than a handful.
                    let got_iou = c.metadata["predicted_iou"].as_f64().unwrap();
                    assert!(
                        (got_iou - iou).abs() <= 1e-6,
                        "{fname} {decoder} {pname} token {t}: predicted IoU {got_iou} vs onnxruntime's {iou}"
                    );
                    let (area, want_area) = (c.mask.area() as i64, want["area"].as_i64().unwrap());
                    let flips = (c.mask.width() * c.mask.height()) as i64 / 100_000 + 2;
                    assert!(
                        (area - want_area).abs() <= flips,
                        "{fname} {decoder} {pname} token {t}: area {area} vs onnxruntime's {want_area}"
                    );
                    if fnv64(&c.mask) != want["fnv64"].as_str().unwrap() {
                        println!(
                            "{fname} {decoder} {pname} token {t}: not bit-identical to the fixture's onnxruntime (area {area} vs {want_area})"
                        );
                    }
                }
                // Against SAM's own predictor: the same mask of its answer (multimask output
                // = tokens 1–3; single output = token 0; the single-mask export's one click =
                // the best of tokens 1–3).
                let best_of_three = || {
                    let iou = p["torch_multimask"]["iou"].as_array().unwrap();
                    (0..3)
                        .max_by(|a, b| {
                            iou[*a]
                                .as_f64()
                                .unwrap()
                                .total_cmp(&iou[*b].as_f64().unwrap())
                        })
                        .unwrap()
                };
                for c in &cands {
                    let r = match (decoder, clicks) {
                        ("decoder_multimask", 1) => &p["torch_multimask"]["masks"][token(c) - 1],
                        ("decoder_single", 1) => &p["torch_multimask"]["masks"][best_of_three()],
                        _ => &p["torch_single"]["masks"][0],
                    };
                    let t = token(c);
                    let Some(png) = r["png"].as_str() else {
                        continue;
                    };
                    let a = agreement(&c.mask, png);
                    println!(
                        "{fname} {decoder} {pname} token {t}: {:.4} % of pixels as SamPredictor's (area {} vs {}), segment {:.0} ms (decoder alone {:.0} ms), connect {:.0} ms",
                        a * 100.0,
                        c.mask.area(),
                        r["area"],
                        took.as_secs_f64() * 1e3,
                        decode.as_secs_f64() * 1e3,
                        load.as_secs_f64() * 1e3
                    );
                    assert!(a >= 0.999, "{fname} {decoder} {pname} token {t}: {a}");
                }
            }
        }
    }
}

#[tokio::test]
async fn segment_anything_10s_baked_crop_is_refused_by_name() {
    let m = manifest();
    let dir = tempfile::tempdir().unwrap();
    write_models(dir.path(), &m);
    let sam = grounder(dir.path(), "decoder_pypi10");
    sam.connect().await.unwrap();
    let q = GroundQuery::new("", ace_core::TargetKind::Object)
        .with_points(vec![PixelPoint::new(136.0, 178.0)]);
    let e = sam.segment(&frame("render_320x240"), &q).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::ConfigInvalid);
    let text = e.to_string();
    assert!(
        text.contains("decoder_pypi10.onnx") && text.contains("segment-anything 1.0"),
        "{text}"
    );
    println!("{text}");
}

#[tokio::test]
async fn connect_loads_both_models_and_names_a_missing_one() {
    let m = manifest();
    let dir = tempfile::tempdir().unwrap();
    write_models(dir.path(), &m);
    std::fs::remove_file(dir.path().join("decoder_single.weights")).unwrap();
    let sam = grounder(dir.path(), "decoder_single");
    let e = sam.connect().await.unwrap_err();
    assert!(e.to_string().contains("decoder_single.onnx"), "{e}");
}
