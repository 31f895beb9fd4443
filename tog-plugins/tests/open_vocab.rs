//! The open-vocabulary adapter against small generated ONNX graphs with the documented
//! signatures of Grounding DINO and MobileSAM (no real weights are available here):
//!
//! - the fake detector has five queries: four fixed boxes (an inner square of the red
//!   box, one of the blue cylinder, a 1-px-shifted duplicate of the red one, a decoy on
//!   the table) and one box centred on the bright part of `pixel_values`; token logits
//!   come from a `[vocab, query]` table gathered by `input_ids`, masked by
//!   `attention_mask` (padding would otherwise score 4.0 everywhere);
//! - the fake SAM encoder averages the image into `[1, 256, 64, 64]`;
//! - the fake SAM decoder returns two masks, the complement of the prompt box (IoU
//!   prediction 0.2) and the box filled (0.95), at `orig_im_size`; it flips them when
//!   `point_labels` are not `[2, 3]`, `has_mask_input` is 1 or `mask_input` is not zero.

use std::path::{Path, PathBuf};

use prost::Message;
use tog_core::{CameraIntrinsics, DepthImage, Error, Mask, RgbImage, RgbdFrame};
use tog_guidance::conformance::{FixtureScene, fixture_scene};
use tog_guidance::{Cue, Guidance};
use tog_plugins::{OpenVocabConfig, OpenVocabGuidance};
use tract_onnx::pb::tensor_proto::DataType;
use tract_onnx::pb::tensor_shape_proto::{Dimension, dimension};
use tract_onnx::pb::{
    AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, TensorProto,
    TensorShapeProto, TypeProto, ValueInfoProto, attribute_proto::AttributeType, type_proto,
};

// ---------------------------------------------------------------- graph building

enum D {
    N(i64),
    S(&'static str),
}

fn value_info(name: &str, dt: DataType, dims: &[D]) -> ValueInfoProto {
    let dim = dims
        .iter()
        .map(|d| Dimension {
            denotation: String::new(),
            value: Some(match d {
                D::N(n) => dimension::Value::DimValue(*n),
                D::S(s) => dimension::Value::DimParam((*s).to_string()),
            }),
        })
        .collect();
    ValueInfoProto {
        name: name.to_string(),
        r#type: Some(TypeProto {
            denotation: String::new(),
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: dt as i32,
                shape: Some(TensorShapeProto { dim }),
            })),
        }),
        doc_string: String::new(),
    }
}

fn f32s(name: &str, dims: &[i64], data: Vec<f32>) -> TensorProto {
    TensorProto {
        name: name.to_string(),
        dims: dims.to_vec(),
        data_type: DataType::Float as i32,
        float_data: data,
        ..TensorProto::default()
    }
}

fn i64s(name: &str, data: &[i64]) -> TensorProto {
    TensorProto {
        name: name.to_string(),
        dims: vec![data.len() as i64],
        data_type: DataType::Int64 as i32,
        int64_data: data.to_vec(),
        ..TensorProto::default()
    }
}

fn scalar(name: &str, v: f32) -> TensorProto {
    f32s(name, &[], vec![v])
}

fn ints(name: &str, v: &[i64]) -> AttributeProto {
    AttributeProto {
        name: name.to_string(),
        r#type: AttributeType::Ints as i32,
        ints: v.to_vec(),
        ..AttributeProto::default()
    }
}

fn int(name: &str, v: i64) -> AttributeProto {
    AttributeProto {
        name: name.to_string(),
        r#type: AttributeType::Int as i32,
        i: v,
        ..AttributeProto::default()
    }
}

fn node(op: &str, inputs: &[&str], output: &str, attribute: Vec<AttributeProto>) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.to_string()],
        name: output.to_string(),
        op_type: op.to_string(),
        attribute,
        ..NodeProto::default()
    }
}

fn encode(graph: GraphProto) -> Vec<u8> {
    ModelProto {
        ir_version: 8,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: 13,
        }],
        producer_name: "tog-tests".to_string(),
        graph: Some(graph),
        ..ModelProto::default()
    }
    .encode_to_vec()
}

// ---------------------------------------------------------------- the fake models

/// The test vocabulary (line = id).
const VOCAB: [&str; 17] = [
    "[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "?", "the", "red", "box", "blue",
    "cylinder", "thing", "bright", "spot", "banana", "faint",
];
const QUERIES: usize = 5;
/// `detector_size` of the tests.
const S: usize = 64;
/// `max_text_len` of the tests.
const T: usize = 16;

/// Token logits per query: red box, cylinder, red duplicate, decoy, bright spot.
fn token_logits(token: &str) -> [f32; QUERIES] {
    match token {
        "[PAD]" => [4.0; QUERIES],
        "[CLS]" | "[SEP]" | "." | "?" => [-5.0, -5.0, -5.0, 4.0, -5.0],
        "red" => [2.0, -5.0, 1.9, -5.0, -5.0],
        "box" => [1.0, -5.0, 0.9, -5.0, -5.0],
        "blue" => [-5.0, 2.0, -5.0, -5.0, -5.0],
        "cylinder" => [-5.0, 1.0, -5.0, -5.0, -5.0],
        "thing" => [0.5, 0.55, -5.0, -5.0, -5.0],
        "bright" => [-5.0, -5.0, -5.0, -5.0, 2.0],
        "faint" => [-1.0, -5.0, -5.0, -5.0, -5.0],
        _ => [-5.0; QUERIES],
    }
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// A box in pixel indices, inclusive: `(u0, v0, u1, v1)`.
type PixelBox = (u32, u32, u32, u32);

/// `(cx, cy, w, h)` normalised, of the pixels of `b` (pixel `i` spans `[i, i+1)`).
fn normalised(b: PixelBox, w: u32, h: u32) -> [f32; 4] {
    let (u0, v0, u1, v1) = (b.0 as f32, b.1 as f32, b.2 as f32 + 1.0, b.3 as f32 + 1.0);
    let (w, h) = (w as f32, h as f32);
    [
        (u0 + u1) / 2.0 / w,
        (v0 + v1) / 2.0 / h,
        (u1 - u0) / w,
        (v1 - v0) / h,
    ]
}

/// The largest square around the mask centroid that lies wholly in the mask.
fn inner_square(mask: &Mask) -> PixelBox {
    let (cu, cv) = mask.centroid().expect("a visible object");
    let (cu, cv) = (cu.round() as u32, cv.round() as u32);
    let inside = |r: u32| (cu - r..=cu + r).all(|u| (cv - r..=cv + r).all(|v| mask.get(u, v)));
    assert!(inside(0), "the centroid lies on the object");
    let mut r = 0;
    while inside(r + 1) {
        r += 1;
    }
    assert!(r >= 4, "the object is big enough for the tests");
    (cu - r, cv - r, cu + r, cv + r)
}

fn box_mask(b: PixelBox, w: u32, h: u32) -> Mask {
    Mask::from_fn(w, h, |u, v| {
        (b.0..=b.2).contains(&u) && (b.1..=b.3).contains(&v)
    })
}

/// The fake Grounding DINO: `boxes` are the four fixed queries.
fn fake_detector(boxes: [[f32; 4]; 4]) -> Vec<u8> {
    let table: Vec<f32> = VOCAB.iter().flat_map(|t| token_logits(t)).collect();
    let grid = |n: usize| {
        (0..n)
            .map(|i| (i as f32 + 0.5) / n as f32)
            .collect::<Vec<_>>()
    };
    let s = S as i64;
    let mut init = vec![
        f32s("table", &[VOCAB.len() as i64, QUERIES as i64], table),
        f32s("fixed_boxes", &[1, 4, 4], boxes.concat()),
        f32s("xgrid", &[1, 1, 1, s], grid(S)),
        f32s("ygrid", &[1, 1, s, 1], grid(S)),
        f32s("box_wh", &[1, 1, 2], vec![0.1, 0.1]),
        i64s("shape_11n", &[1, 1, -1]),
        i64s("shape_111", &[1, 1, 1]),
    ];
    for (n, v) in [
        ("one", 1.0),
        ("hundred", 100.0),
        ("thr", 2.0),
        ("eps", 1e-6),
    ] {
        init.push(scalar(n, v));
    }
    let all = || ints("axes", &[1, 2, 3]);
    let nodes = vec![
        node("Gather", &["table", "input_ids"], "g", vec![int("axis", 0)]),
        node("Transpose", &["g"], "gt", vec![ints("perm", &[0, 2, 1])]),
        node(
            "Cast",
            &["attention_mask"],
            "mf",
            vec![int("to", DataType::Float as i64)],
        ),
        node("Reshape", &["mf", "shape_11n"], "m3", vec![]),
        node("Mul", &["gt", "m3"], "kept", vec![]),
        node("Sub", &["m3", "one"], "mm1", vec![]),
        node("Mul", &["mm1", "hundred"], "pen", vec![]),
        node("Add", &["kept", "pen"], "logits", vec![]),
        node(
            "ReduceMean",
            &["pixel_values"],
            "lum",
            vec![ints("axes", &[1]), int("keepdims", 1)],
        ),
        node("Sub", &["lum", "thr"], "l2", vec![]),
        node("Relu", &["l2"], "wgt", vec![]),
        node("Mul", &["wgt", "xgrid"], "wx", vec![]),
        node("Mul", &["wgt", "ygrid"], "wy", vec![]),
        node("ReduceMean", &["wx"], "mx", vec![all()]),
        node("ReduceMean", &["wy"], "my", vec![all()]),
        node("ReduceMean", &["wgt"], "mw", vec![all()]),
        node("Add", &["mw", "eps"], "mwe", vec![]),
        node("Div", &["mx", "mwe"], "cx4", vec![]),
        node("Div", &["my", "mwe"], "cy4", vec![]),
        node("Reshape", &["cx4", "shape_111"], "cx", vec![]),
        node("Reshape", &["cy4", "shape_111"], "cy", vec![]),
        node(
            "Concat",
            &["cx", "cy", "box_wh"],
            "bright_box",
            vec![int("axis", 2)],
        ),
        node(
            "Concat",
            &["fixed_boxes", "bright_box"],
            "pred_boxes",
            vec![int("axis", 1)],
        ),
    ];
    let seq = || [D::S("batch"), D::S("seq")];
    encode(GraphProto {
        name: "fake_grounding_dino".to_string(),
        node: nodes,
        initializer: init,
        input: vec![
            value_info(
                "pixel_values",
                DataType::Float,
                &[D::S("batch"), D::N(3), D::S("height"), D::S("width")],
            ),
            value_info("input_ids", DataType::Int64, &seq()),
            value_info("attention_mask", DataType::Int64, &seq()),
            value_info("token_type_ids", DataType::Int64, &seq()),
        ],
        output: vec![
            value_info(
                "logits",
                DataType::Float,
                &[D::S("batch"), D::N(5), D::S("seq")],
            ),
            value_info(
                "pred_boxes",
                DataType::Float,
                &[D::S("batch"), D::N(5), D::N(4)],
            ),
        ],
        ..GraphProto::default()
    })
}

fn fake_encoder() -> Vec<u8> {
    encode(GraphProto {
        name: "fake_sam_encoder".to_string(),
        node: vec![
            node("ReduceMean", &["image"], "mean", vec![int("keepdims", 1)]),
            node("Expand", &["mean", "emb_shape"], "image_embeddings", vec![]),
        ],
        initializer: vec![i64s("emb_shape", &[1, 256, 64, 64])],
        input: vec![value_info(
            "image",
            DataType::Float,
            &[D::N(1), D::N(3), D::N(1024), D::N(1024)],
        )],
        output: vec![value_info(
            "image_embeddings",
            DataType::Float,
            &[D::N(1), D::N(256), D::N(64), D::N(64)],
        )],
        ..GraphProto::default()
    })
}

fn fake_decoder() -> Vec<u8> {
    let idx: Vec<f32> = (0..1024).map(|i| i as f32).collect();
    let mut init = vec![
        f32s("ygrid", &[1, 1, 1024, 1], idx.clone()),
        f32s("xgrid", &[1, 1, 1, 1024], idx),
        f32s("iou_c", &[1, 2], vec![0.2, 0.95]),
        i64s("low_res_shape", &[1, 2, 256, 256]),
        i64s("shape_1111", &[1, 1, 1, 1]),
        i64s("i0", &[0]),
        i64s("i1", &[1]),
        i64s("i2", &[2]),
        i64s("i3", &[3]),
        i64s("s00", &[0, 0]),
        i64s("s01", &[0, 1]),
        i64s("s10", &[1, 0]),
        i64s("s11", &[1, 1]),
        i64s("s12", &[1, 2]),
        i64s("s21", &[2, 1]),
        i64s("s22", &[2, 2]),
        i64s("ax12", &[1, 2]),
    ];
    for (n, v) in [
        ("zero", 0.0),
        ("half", 0.5),
        ("one", 1.0),
        ("two", 2.0),
        ("k1024", 1024.0),
        ("k1000", 1000.0),
    ] {
        init.push(scalar(n, v));
    }
    let mut nodes = vec![
        node(
            "Cast",
            &["orig_im_size"],
            "sz",
            vec![int("to", DataType::Int64 as i64)],
        ),
        node("Slice", &["sz", "i0", "i1", "i0"], "hh", vec![]),
        node("Slice", &["sz", "i1", "i2", "i0"], "ww", vec![]),
        node("Slice", &["ygrid", "i0", "hh", "i2"], "ys", vec![]),
        node("Slice", &["xgrid", "i0", "ww", "i3"], "xs", vec![]),
        node(
            "ReduceMax",
            &["orig_im_size"],
            "long",
            vec![int("keepdims", 0)],
        ),
        node("Div", &["k1024", "long"], "scale", vec![]),
        node("Add", &["xs", "half"], "xs2", vec![]),
        node("Mul", &["xs2", "scale"], "X", vec![]),
        node("Add", &["ys", "half"], "ys2", vec![]),
        node("Mul", &["ys2", "scale"], "Y", vec![]),
    ];
    for (name, starts, ends) in [
        ("x0", "s00", "s11"),
        ("y0", "s01", "s12"),
        ("x1", "s10", "s21"),
        ("y1", "s11", "s22"),
    ] {
        let raw = format!("{name}_raw");
        nodes.push(node(
            "Slice",
            &["point_coords", starts, ends, "ax12"],
            &raw,
            vec![],
        ));
        nodes.push(node("Reshape", &[&raw, "shape_1111"], name, vec![]));
    }
    nodes.extend([
        node("Sub", &["X", "x0"], "dx0", vec![]),
        node("Sub", &["x1", "X"], "dx1", vec![]),
        node("Mul", &["dx0", "dx1"], "ax", vec![]),
        node("Sub", &["Y", "y0"], "dy0", vec![]),
        node("Sub", &["y1", "Y"], "dy1", vec![]),
        node("Mul", &["dy0", "dy1"], "ay", vec![]),
        node("Min", &["ax", "ay"], "m", vec![]),
        // + for labels [2, 3], − for most others
        node(
            "ReduceMean",
            &["point_labels"],
            "lm",
            vec![int("keepdims", 0)],
        ),
        node("Sub", &["lm", "two"], "g1", vec![]),
        // + without a mask prompt, − with one
        node("Mul", &["has_mask_input", "two"], "h2", vec![]),
        node("Sub", &["one", "h2"], "g2", vec![]),
        // far off unless the mask prompt is zero
        node(
            "ReduceMean",
            &["mask_input"],
            "mim",
            vec![int("keepdims", 0)],
        ),
        node("Mul", &["mim", "k1000"], "mip", vec![]),
        node("Mul", &["m", "g1"], "m1", vec![]),
        node("Mul", &["m1", "g2"], "m2", vec![]),
        node("Add", &["m2", "mip"], "box_mask", vec![]),
        node("Neg", &["box_mask"], "complement", vec![]),
        node(
            "Concat",
            &["complement", "box_mask"],
            "masks",
            vec![int("axis", 1)],
        ),
        node("Identity", &["iou_c"], "iou_predictions", vec![]),
        node(
            "Expand",
            &["zero", "low_res_shape"],
            "low_res_masks",
            vec![],
        ),
    ]);
    let f = DataType::Float;
    encode(GraphProto {
        name: "fake_sam_decoder".to_string(),
        node: nodes,
        initializer: init,
        input: vec![
            value_info(
                "image_embeddings",
                f,
                &[D::N(1), D::N(256), D::N(64), D::N(64)],
            ),
            value_info("point_coords", f, &[D::N(1), D::S("num_points"), D::N(2)]),
            value_info("point_labels", f, &[D::N(1), D::S("num_points")]),
            value_info("mask_input", f, &[D::N(1), D::N(1), D::N(256), D::N(256)]),
            value_info("has_mask_input", f, &[D::N(1)]),
            value_info("orig_im_size", f, &[D::N(2)]),
        ],
        output: vec![
            value_info("masks", f, &[D::N(1), D::N(2), D::S("h"), D::S("w")]),
            value_info("iou_predictions", f, &[D::N(1), D::N(2)]),
            value_info(
                "low_res_masks",
                f,
                &[D::N(1), D::N(2), D::N(256), D::N(256)],
            ),
        ],
        ..GraphProto::default()
    })
}

// ---------------------------------------------------------------- fixtures

struct Fixture {
    _dir: tempfile::TempDir,
    config: OpenVocabConfig,
    red: PixelBox,
    blue: PixelBox,
}

fn fixture(scene: &FixtureScene) -> Fixture {
    let (w, h) = scene.frame.size();
    let red = inner_square(&scene.labels.mask_of(0));
    let blue = inner_square(&scene.labels.mask_of(1));
    let dup = (red.0 + 1, red.1, red.2 + 1, red.3);
    let decoy = (10, 10, 40, 40);
    let boxes = [red, blue, dup, decoy].map(|b| normalised(b, w, h));
    let dir = tempfile::tempdir().expect("a temp dir");
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).expect("writable temp dir");
        p
    };
    let mut vocab = VOCAB.join("\n");
    vocab.push('\n');
    let config = OpenVocabConfig {
        detector_size: S as u32,
        max_text_len: T,
        ..OpenVocabConfig::new(
            write("grounding_dino.onnx", &fake_detector(boxes)),
            write("sam_encoder.onnx", &fake_encoder()),
            write("sam_decoder.onnx", &fake_decoder()),
            write("vocab.txt", vocab.as_bytes()),
        )
    };
    Fixture {
        _dir: dir,
        config,
        red,
        blue,
    }
}

fn guidance_on_fixture() -> OpenVocabGuidance {
    let f = fixture(&fixture_scene());
    OpenVocabGuidance::new(f.config).expect("the fake models load")
}

/// A flat, black frame with a white square at u 200..240, v 60..100.
fn bright_frame(k: CameraIntrinsics, depth: f32) -> RgbdFrame {
    let (w, h) = (k.width, k.height);
    let mut rgb = RgbImage::filled(w, h, [0, 0, 0]).expect("valid");
    for v in 60..100 {
        for u in 200..240 {
            rgb.put(u, v, [255, 255, 255]);
        }
    }
    let depth = DepthImage::new(w, h, vec![depth; (w * h) as usize]).expect("valid depth");
    RgbdFrame::new(rgb, depth, k).expect("sizes agree")
}

// ---------------------------------------------------------------- tests

#[test]
fn locates_the_box_the_detector_reports_and_segments_it() {
    let scene = fixture_scene();
    let f = fixture(&scene);
    let (w, h) = scene.frame.size();
    let g = OpenVocabGuidance::new(f.config.clone()).expect("loads");
    for (text, b, id, logit) in [
        ("The red box", f.red, 0, 2.0),
        ("give me the blue cylinder", f.blue, 1, 2.0),
    ] {
        let t = g.locate(&scene.frame, &Cue::text(text)).expect("located");
        // the decoder's best-IoU mask is the prompt box filled, pixel for pixel
        assert_eq!(
            t.mask,
            box_mask(b, w, h),
            "{text}: mask is the detector's box"
        );
        assert!(
            (t.confidence - sigmoid(logit)).abs() < 1e-4,
            "{text}: {}",
            t.confidence
        );
        assert_eq!(t.seeds.len(), f.config.num_seeds);
        for s in &t.seeds {
            assert!(
                scene.distance_to_object(id, s) < 0.005,
                "{text}: seed {s:?} off object {id}"
            );
        }
        let label = t.label.expect("labelled");
        assert!(label.contains("score 0.88"), "{label}");
    }
    // the phrase (tokens above text_threshold) is in the label; "the" is not
    let t = g
        .locate(&scene.frame, &Cue::text("the red box"))
        .expect("located");
    assert!(
        t.label
            .as_deref()
            .is_some_and(|l| l.contains(": red box box at")),
        "{:?}",
        t.label
    );
}

#[test]
fn the_box_follows_the_image() {
    let k = fixture_scene().frame.intrinsics().to_owned();
    let g = guidance_on_fixture();
    let frame = bright_frame(k, 0.5);
    let t = g
        .locate(&frame, &Cue::text("the bright spot"))
        .expect("located");
    let (cu, cv) = t.mask.centroid().expect("non-empty");
    // centred on the white square (centre 219.5, 79.5), to within the 64-px resampling
    assert!(
        (cu - 219.5).abs() < 2.0 && (cv - 79.5).abs() < 2.0,
        "centroid ({cu}, {cv})"
    );
    // the fake's box is 0.1 × 0.1 of the image: 32 × 24 pixels
    assert!(
        (t.mask.count() as i64 - 32 * 24).abs() <= 60,
        "{} px",
        t.mask.count()
    );
}

#[test]
fn close_distinct_boxes_are_ambiguous_and_duplicates_are_not() {
    let scene = fixture_scene();
    let g = guidance_on_fixture();
    match g.locate(&scene.frame, &Cue::text("the thing")) {
        Err(Error::Ambiguous { cue, candidates }) => {
            assert_eq!(cue, "the thing");
            assert_eq!(candidates.len(), 2, "{candidates:?}");
            assert!(candidates[0].ends_with("score 0.63"), "{candidates:?}");
            assert!(candidates[1].ends_with("score 0.62"), "{candidates:?}");
            assert!(candidates[0].starts_with("box at ("), "{candidates:?}");
        }
        other => panic!("want Error::Ambiguous, got {other:?}"),
    }
    // the red box's duplicate scores 0.87 vs 0.88 but overlaps it: not a runner-up
    g.locate(&scene.frame, &Cue::text("red"))
        .expect("not ambiguous");
    // with no margin nothing is ambiguous
    let f = fixture(&scene);
    let g = OpenVocabGuidance::new(OpenVocabConfig {
        min_margin: 0.0,
        ..f.config
    })
    .expect("loads");
    let t = g
        .locate(&scene.frame, &Cue::text("the thing"))
        .expect("best wins");
    assert!((t.confidence - sigmoid(0.55)).abs() < 1e-4);
}

#[test]
fn nothing_above_the_threshold_is_not_grounded() {
    let scene = fixture_scene();
    let g = guidance_on_fixture();
    for (text, want) in [
        ("a faint glow", "best score 0.27"),
        ("a banana", "best score 0.01"),
        ("a kiwi", "box_threshold 0.35"),
        ("", "empty"),
        (" ... ?", "no word"),
        (
            "the red box the red box the red box the red box the red box",
            "at most 16",
        ),
    ] {
        match g.locate(&scene.frame, &Cue::text(text)) {
            Err(Error::NotGrounded {
                instruction,
                reason,
            }) => {
                assert_eq!(instruction, text);
                assert!(reason.contains(want), "{text:?}: {reason}");
            }
            other => panic!("{text:?}: want Error::NotGrounded, got {other:?}"),
        }
    }
    // special tokens and padding never score: the decoy and [PAD] logits are 4.0
    let d = g.detect(scene.frame.rgb(), "a banana").expect("runs");
    assert!(d.is_empty(), "{d:?}");
}

#[test]
fn no_depth_under_the_mask_is_an_empty_target() {
    let k = fixture_scene().frame.intrinsics().to_owned();
    let g = guidance_on_fixture();
    let frame = bright_frame(k, 0.0);
    match g.locate(&frame, &Cue::text("bright")) {
        Err(Error::EmptyTarget { reason }) => assert!(reason.contains("depth"), "{reason}"),
        other => panic!("want Error::EmptyTarget, got {other:?}"),
    }
}

/// Sets one of the config's paths.
type SetPath = Box<dyn Fn(&mut OpenVocabConfig, PathBuf)>;

#[test]
fn missing_files_are_io_errors_naming_them() {
    let scene = fixture_scene();
    let f = fixture(&scene);
    let missing = PathBuf::from("/nonexistent/tog/grounding_dino.onnx");
    let cases: [(&str, SetPath); 4] = [
        ("detector", Box::new(|c, p| c.detector = p)),
        ("sam_encoder", Box::new(|c, p| c.sam_encoder = p)),
        ("sam_decoder", Box::new(|c, p| c.sam_decoder = p)),
        ("vocab", Box::new(|c, p| c.vocab = p)),
    ];
    for (what, set) in cases {
        let mut c = f.config.clone();
        set(&mut c, missing.clone());
        let e = OpenVocabGuidance::new(c).expect_err("a missing file is an error");
        let msg = e.to_string();
        match e {
            Error::Io { path, .. } => assert_eq!(path, missing, "{what}"),
            other => panic!("{what}: want Error::Io, got {other:?}"),
        }
        assert!(msg.contains("grounding_dino.onnx"), "{what}: {msg}");
        assert!(msg.contains("set `"), "{what}: says what to do: {msg}");
    }
}

fn expect_format(c: OpenVocabConfig, file: &Path, want: &str) {
    match OpenVocabGuidance::new(c) {
        Err(Error::Format { path, reason }) => {
            assert_eq!(path, file);
            assert!(reason.contains(want), "{reason}");
        }
        other => panic!("{}: want Error::Format, got {other:?}", file.display()),
    }
}

#[test]
fn corrupt_and_wrong_models_are_format_errors() {
    let scene = fixture_scene();
    let f = fixture(&scene);
    let dir = tempfile::tempdir().expect("a temp dir");
    // random bytes (a fixed LCG, so the test is reproducible)
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    let junk: Vec<u8> = (0..4096)
        .map(|_| {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            (x >> 56) as u8
        })
        .collect();
    let corrupt = dir.path().join("corrupt.onnx");
    std::fs::write(&corrupt, junk).expect("writable");
    expect_format(
        OpenVocabConfig {
            detector: corrupt.clone(),
            ..f.config.clone()
        },
        &corrupt,
        "",
    );
    expect_format(
        OpenVocabConfig {
            sam_decoder: corrupt.clone(),
            ..f.config.clone()
        },
        &corrupt,
        "",
    );
    // valid ONNX, wrong signatures
    let enc = f.config.sam_encoder.clone();
    expect_format(
        OpenVocabConfig {
            detector: enc.clone(),
            ..f.config.clone()
        },
        &enc,
        "`image`",
    );
    let det = f.config.detector.clone();
    expect_format(
        OpenVocabConfig {
            sam_decoder: det.clone(),
            ..f.config.clone()
        },
        &det,
        "decoder input",
    );
    let dec = f.config.sam_decoder.clone();
    expect_format(
        OpenVocabConfig {
            sam_encoder: dec.clone(),
            ..f.config.clone()
        },
        &dec,
        "expected one",
    );
    // a detector whose pixel_values is fixed to another size
    let fixed = dir.path().join("fixed.onnx");
    let mut g = tract_onnx::pb::ModelProto::decode(&fake_detector([[0.5, 0.5, 0.1, 0.1]; 4])[..])
        .expect("decodes");
    let graph = g.graph.as_mut().expect("has a graph");
    graph.input[0] = value_info(
        "pixel_values",
        DataType::Float,
        &[D::N(1), D::N(3), D::N(800), D::N(800)],
    );
    std::fs::write(&fixed, g.encode_to_vec()).expect("writable");
    expect_format(
        OpenVocabConfig {
            detector: fixed.clone(),
            ..f.config.clone()
        },
        &fixed,
        "detector_size",
    );
}

#[test]
fn bad_config_is_a_config_error() {
    let f = fixture(&fixture_scene());
    let c = OpenVocabConfig {
        box_threshold: -0.1,
        ..f.config
    };
    assert!(matches!(
        OpenVocabGuidance::new(c),
        Err(Error::Config { .. })
    ));
}

#[test]
fn only_text_cues_are_accepted() {
    let scene = fixture_scene();
    let g = guidance_on_fixture();
    assert_eq!(g.name(), "open-vocab");
    assert!(g.accepts(&Cue::text("x")));
    for cue in [
        Cue::pixel(10.0, 10.0),
        Cue::Gesture,
        Cue::Mask(scene.target.mask.clone()),
    ] {
        assert!(!g.accepts(&cue));
        match g.locate(&scene.frame, &cue) {
            Err(Error::UnsupportedCue {
                plugin, accepted, ..
            }) => {
                assert_eq!(plugin, "open-vocab");
                assert_eq!(accepted, "text");
            }
            other => panic!("{cue:?}: want Error::UnsupportedCue, got {other:?}"),
        }
    }
}

tog_guidance::guidance_conformance!(
    open_vocab_conformance,
    guidance_on_fixture(),
    |_scene| vec![Cue::text("the red box"), Cue::text("Red box.")]
);
