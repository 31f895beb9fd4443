//! TOGNet's checkpoints are PyTorch state dicts, checked against a second implementation.
//!
//! `python/tognet_reference.py` is TOGNet written again in numpy from the architecture,
//! with `torch.nn`'s semantics and tensor names (`Conv2d.weight` `[out, in, kh, kw]`,
//! `Linear.weight` `[out, in]`, `BatchNorm2d` in eval mode, `downsample.0`/`.1`, int64
//! `num_batches_tracked`). Both ways:
//! - the shipped weights (written by tog-core) give the same outputs in numpy as in burn
//!   and in tog-core's folded CPU path;
//! - checkpoints the numpy side initialises and writes the way
//!   `safetensors.torch.save_file(model.state_dict(), …)` would, for both stems and the
//!   "without RGB" / "without XY" ablations, load through `TogNet::load` and give the
//!   numpy outputs.
//!
//! The numpy side runs in the simulation venv (`scripts/setup-python.sh`; numpy comes with
//! dartpy) or the Python named by `TOG_PYTHON`. Without one the test says so and passes,
//! unless `TOG_REQUIRE_DART=1` (CI), which guarantees the venv.
//!
//! With `TOG_TORCH_PYTHON` naming a Python that has torch (e.g. `.venv-cgn/bin/python`
//! from `scripts/setup-cgn.sh`), every check runs a second time against a real
//! `torch.nn.Module` (`tognet_reference.py --torch`): `load_state_dict` on tog-core's files,
//! `state_dict()` written for tog-core to load. CI does not install torch (~3 GB).
#![cfg(feature = "tognet")]

use std::path::{Path, PathBuf};
use std::process::Command;

use burn::prelude::{Tensor, TensorData};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tog_core::io::npz::{NpyArray, read_npz, write_npz};
use tog_core::patch::{PATCH_CHANNELS, PatchBatch};
use tog_core::tognet::{StemKind, TogNet, TogNetConfig};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// How the reference runs: an interpreter, and whether as a torch module.
struct Reference {
    python: PathBuf,
    torch: bool,
}

/// The numpy reference, and the torch one where `TOG_TORCH_PYTHON` is set.
fn references() -> Vec<Reference> {
    let mut out = Vec::new();
    if let Some(python) = python() {
        out.push(Reference {
            python,
            torch: false,
        });
    }
    if let Some(python) = std::env::var_os("TOG_TORCH_PYTHON") {
        out.push(Reference {
            python: python.into(),
            torch: true,
        });
    }
    out
}

/// A Python with numpy: `TOG_PYTHON`, else the workspace's `.venv`.
fn python() -> Option<PathBuf> {
    let candidate = std::env::var_os("TOG_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join(".venv/bin/python"));
    let ok = Command::new(&candidate)
        .args(["-c", "import numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(candidate);
    }
    let required = std::env::var("TOG_REQUIRE_DART").is_ok_and(|v| v == "1");
    assert!(
        !required,
        "TOG_REQUIRE_DART=1 but {} cannot import numpy; run scripts/setup-python.sh",
        candidate.display()
    );
    eprintln!(
        "skipped: {} cannot import numpy (run scripts/setup-python.sh or set TOG_PYTHON)",
        candidate.display()
    );
    None
}

fn run(reference: &Reference, args: &[&str]) {
    let script = repo().join("python/tognet_reference.py");
    let mut cmd = Command::new(&reference.python);
    cmd.arg(&script).args(args);
    if reference.torch {
        cmd.arg("--torch");
    }
    let out = cmd.output().expect("start python");
    assert!(
        out.status.success(),
        "tognet_reference.py {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `b` random patches shaped like real ones: RGB in [0, 1], centred XYZ around 0.
fn patches(net: &TogNet, b: usize, seed: u64) -> PatchBatch {
    let params = net.config().patch;
    let s = params.size;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = Vec::with_capacity(b * PATCH_CHANNELS * s * s);
    for _ in 0..b {
        for c in 0..PATCH_CHANNELS {
            for _ in 0..s * s {
                data.push(if c < 3 {
                    rng.random::<f32>()
                } else {
                    rng.random_range(-1.0f32..1.0)
                });
            }
        }
    }
    PatchBatch {
        params,
        centers: vec![Point3::new(0.0, 0.0, 0.5); b],
        data,
        valid: vec![true; b * s * s],
    }
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32")
        .into_iter()
        .map(f64::from)
        .collect()
}

/// Largest `|got − want| / (1 + |want|)`, after checking the lengths.
fn worst(name: &str, got: &[f64], want: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len(), "{name}: lengths differ");
    got.iter()
        .zip(want)
        .map(|(g, w)| (g - w).abs() / (1.0 + w.abs()))
        .fold(0.0, f64::max)
}

/// Runs the numpy forward pass of `weights` on random patches and compares it with the
/// burn graph's raw outputs and with `TogNet::infer` (the folded CPU path).
fn compare(reference: &Reference, dir: &Path, net: &TogNet, weights: &Path, label: &str) {
    let label = &format!("{label}{}", if reference.torch { " [torch]" } else { "" });
    const TOL: f64 = 1e-4;
    let batch = patches(net, 3, 7);
    let s = batch.params.size;
    let input = dir.join("x.npz");
    let x =
        NpyArray::f32(vec![batch.len(), PATCH_CHANNELS, s, s], batch.data.clone()).expect("array");
    write_npz(&input, &[("x", &x)], false).expect("write input");
    let output = dir.join("reference.npz");
    run(
        reference,
        &[
            "forward",
            weights.to_str().expect("utf-8 path"),
            input.to_str().expect("utf-8 path"),
            output.to_str().expect("utf-8 path"),
        ],
    );
    let reference = read_npz(&output).expect("read the numpy outputs");
    let want = |k: &str| reference[k].to_f64();

    let tensor = Tensor::<4>::from_data(
        TensorData::new(batch.data.clone(), [batch.len(), PATCH_CHANNELS, s, s]),
        net.device(),
    );
    let raw = net.model().forward(tensor);
    let burn = [
        ("theta_logits", host(raw.theta_logits)),
        ("theta_residual", host(raw.theta_residual)),
        ("anchor_logits", host(raw.anchor_logits)),
        ("anchor_reg", host(raw.anchor_reg)),
    ];
    let preds = net.infer(&batch).expect("infer");
    let as_f64 = |v: &[f32]| v.iter().copied().map(f64::from).collect::<Vec<_>>();
    let cpu = [
        ("theta_prob", as_f64(&preds.theta_prob)),
        ("theta_residual", as_f64(&preds.theta_residual)),
        ("anchor_prob", as_f64(&preds.anchor_prob)),
        ("anchor_reg", as_f64(&preds.anchor_reg)),
    ];
    for (path, outputs) in [("burn", &burn), ("cpu", &cpu)] {
        for (name, got) in outputs {
            let w = want(name);
            let err = worst(name, got, &w);
            eprintln!("{label} ({path}): {name} max relative difference {err:.1e}");
            assert!(
                err < TOL,
                "{label} ({path}): {name} differs from the reference by {err:.2e} (relative)"
            );
            // the comparison must see real signal, not saturated or all-zero outputs
            let spread = w.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(spread > 1e-3, "{label}: the reference's {name} is all ~0");
        }
    }
}

#[test]
fn shipped_weights_match_an_independent_pytorch_semantics_forward_pass() {
    let net = TogNet::pretrained().expect("shipped weights");
    let weights = repo().join("tog-core/weights/tognet.safetensors");
    for reference in references() {
        let dir = tempfile::tempdir().expect("tempdir");
        compare(&reference, dir.path(), &net, &weights, "shipped");
    }
}

#[test]
fn checkpoints_written_in_pytorch_layout_load_and_compute_the_same_function() {
    let shipped = TogNet::pretrained()
        .expect("shipped weights")
        .config()
        .clone();
    for reference in references() {
        let dir = tempfile::tempdir().expect("tempdir");
        pytorch_written(&reference, dir.path(), &shipped);
    }
}

/// Checkpoints `reference` initialises and writes, loaded by tog-core and compared.
fn pytorch_written(reference: &Reference, dir: &Path, shipped: &TogNetConfig) {
    let variants = [
        ("rngnet_no_rgb", StemKind::Rngnet, false, true),
        ("fast_no_xy", StemKind::Fast, true, false),
    ];
    for (seed, (label, stem, use_rgb, use_xy)) in variants.into_iter().enumerate() {
        let mut config = shipped.clone();
        config.stem = stem;
        config.use_rgb = use_rgb;
        config.use_xy = use_xy;
        config.width = 8;
        config.modality_width = 4;
        config.hidden = 48;
        config.theta_embed = 8;
        let config_path = dir.join(format!("{label}.json"));
        std::fs::write(&config_path, serde_json::to_string(&config).expect("json"))
            .expect("write config");
        let weights = dir.join(format!("{label}.safetensors"));
        run(
            reference,
            &[
                "init",
                config_path.to_str().expect("utf-8 path"),
                &seed.to_string(),
                weights.to_str().expect("utf-8 path"),
            ],
        );
        let net = TogNet::load(&weights).expect("a PyTorch-layout checkpoint loads");
        assert_eq!(net.config(), &config, "{label}: the config comes back");
        compare(reference, dir, &net, &weights, label);
    }
}
