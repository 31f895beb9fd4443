//! Checkpoints: one safetensors file holding every tensor of [`TogNetModel`] under its
//! PyTorch name, in PyTorch layout (linear weights `[out, in]`, BatchNorm
//! `weight`/`bias`/`running_mean`/`running_var`), all float32, and the
//! [`TogNetConfig`] as JSON in the header's metadata under `tognet_config`.
//!
//! A checkpoint written by PyTorch (`safetensors.torch.save_file(model.state_dict(), …,
//! metadata={"tognet_config": …})`) from a module with the same attribute names loads as
//! it is; BatchNorm's `num_batches_tracked` counters are ignored. Every other difference is
//! a typed error naming the tensor ([`Error::CheckpointTensor`]): a missing tensor, a
//! wrong shape, a dtype other than F32, or a tensor the network does not have.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use burn::module::Module;
use burn::prelude::{Device, Tensor, TensorData};
use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use serde::Deserialize;

use super::cpu::CpuTogNet;
use super::net::{TogNetConfig, TogNetModel};
use crate::error::{Error, Result};
use crate::patch::{PATCH_CHANNELS, PatchBatch};
use crate::tognet::dataset::NUM_ANCHORS;
use crate::tognet::representation::THETA_BINS;

/// Metadata key of the config JSON.
pub const CONFIG_KEY: &str = "tognet_config";

/// The weights shipped with tog-core (`tog-core/weights/tognet.safetensors`; the crate
/// README says how they were trained). [`TogNet::pretrained`] loads them.
pub const PRETRAINED: &[u8] = include_bytes!("../../weights/tognet.safetensors");

#[derive(Deserialize)]
struct TensorInfo {
    dtype: String,
    shape: Vec<usize>,
    data_offsets: [usize; 2],
}

/// The tensors (name → dtype, shape) and metadata of a safetensors buffer.
struct Header {
    tensors: BTreeMap<String, TensorInfo>,
    metadata: BTreeMap<String, String>,
}

fn parse_header(bytes: &[u8], origin: &str) -> Result<Header> {
    let bad = |reason: String| Error::Checkpoint {
        origin: origin.to_string(),
        reason,
    };
    if bytes.len() < 8 {
        return Err(bad(format!(
            "is {} bytes, too short for a safetensors file",
            bytes.len()
        )));
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let body = bytes.len() - 8;
    if n > body {
        return Err(bad(format!(
            "declares a {n}-byte header but holds {body} bytes after the length: not a safetensors file, or truncated"
        )));
    }
    let json: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n])
        .map_err(|e| bad(format!("the safetensors header is not JSON: {e}")))?;
    let obj = json
        .as_object()
        .ok_or_else(|| bad("the safetensors header is not a JSON object".into()))?;
    let data_len = body - n;
    let mut tensors = BTreeMap::new();
    let mut metadata = BTreeMap::new();
    for (k, v) in obj {
        if k == "__metadata__" {
            metadata = serde_json::from_value(v.clone())
                .map_err(|e| bad(format!("`__metadata__` is not a string map: {e}")))?;
            continue;
        }
        let info: TensorInfo =
            serde_json::from_value(v.clone()).map_err(|e| Error::CheckpointTensor {
                origin: origin.to_string(),
                tensor: k.clone(),
                reason: format!("has a malformed header entry: {e}"),
            })?;
        let [a, b] = info.data_offsets;
        if a > b || b > data_len {
            return Err(Error::CheckpointTensor {
                origin: origin.to_string(),
                tensor: k.clone(),
                reason: format!(
                    "has data bytes {a}..{b} but the file holds {data_len}: the file is truncated or corrupt"
                ),
            });
        }
        tensors.insert(k.clone(), info);
    }
    Ok(Header { tensors, metadata })
}

/// Rewrites the tensor names of a safetensors buffer (the data bytes are untouched).
fn rename_tensors(bytes: &[u8], origin: &str, rename: impl Fn(&str) -> String) -> Result<Vec<u8>> {
    parse_header(bytes, origin)?;
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).map_err(|e| Error::Checkpoint {
            origin: origin.to_string(),
            reason: format!("the safetensors header is not a JSON object: {e}"),
        })?;
    let renamed: serde_json::Map<String, serde_json::Value> = header
        .into_iter()
        .map(|(k, v)| {
            if k == "__metadata__" {
                (k, v)
            } else {
                (rename(&k), v)
            }
        })
        .collect();
    let mut head = serde_json::to_vec(&renamed).map_err(|e| Error::Checkpoint {
        origin: origin.to_string(),
        reason: format!("cannot write the header: {e}"),
    })?;
    while !head.len().is_multiple_of(8) {
        head.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + head.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(head.len() as u64).to_le_bytes());
    out.extend_from_slice(&head);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

/// burn's field names → torchvision's (`downsample.conv` is `downsample.0` in PyTorch's
/// `nn.Sequential`, `downsample.bn` is `downsample.1`).
fn to_torch_name(name: &str) -> String {
    name.replace(".downsample.conv.", ".downsample.0.")
        .replace(".downsample.bn.", ".downsample.1.")
}

fn from_torch_name(name: &str) -> String {
    name.replace(".downsample.0.", ".downsample.conv.")
        .replace(".downsample.1.", ".downsample.bn.")
}

fn save_bytes(model: &TogNetModel, config: &TogNetConfig) -> Result<Vec<u8>> {
    let json = serde_json::to_string(config)
        .map_err(|e| Error::invalid_argument("tognet config", format!("cannot serialise: {e}")))?;
    let mut store = SafetensorsStore::from_bytes(None)
        .with_to_adapter(BurnToPyTorchAdapter)
        .metadata(CONFIG_KEY, json);
    model.save_into(&mut store).map_err(|e| Error::Checkpoint {
        origin: "the network being saved".into(),
        reason: e.to_string(),
    })?;
    let bytes = store.get_bytes().map_err(|e| Error::Checkpoint {
        origin: "the network being saved".into(),
        reason: e.to_string(),
    })?;
    rename_tensors(&bytes, "the network being saved", to_torch_name)
}

/// A TOGNet ready for inference: the network in evaluation mode and its config.
#[derive(Debug, Clone)]
pub struct TogNet {
    model: TogNetModel,
    config: TogNetConfig,
    device: Device,
    /// The folded CPU path ([`super::cpu`]), present while the network is on burn's CPU
    /// device.
    cpu: Option<Arc<CpuTogNet>>,
    /// Threads the CPU path splits a batch across ([`TogNet::with_threads`]).
    threads: usize,
}

/// The network's outputs for K patches, on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct RegionPredictions {
    /// Number of patches.
    pub len: usize,
    /// `[K, 6]` θ-bin probabilities (softmax).
    pub theta_prob: Vec<f32>,
    /// `[K, 6]` θ residuals, bin widths.
    pub theta_residual: Vec<f32>,
    /// `[K, 6, 49]` anchor probabilities (sigmoid).
    pub anchor_prob: Vec<f32>,
    /// `[K, 6, 49, 4]` `Δt / 2 cm` and `ln(w / 6 cm)` per cell.
    pub anchor_reg: Vec<f32>,
}

impl RegionPredictions {
    fn empty() -> Self {
        Self {
            len: 0,
            theta_prob: Vec::new(),
            theta_residual: Vec::new(),
            anchor_prob: Vec::new(),
            anchor_reg: Vec::new(),
        }
    }
}

impl TogNet {
    /// Wraps a trained network (any device; it is switched to evaluation mode).
    pub fn new(model: &TogNetModel, config: TogNetConfig) -> Self {
        let model = model.valid();
        let device = model
            .devices()
            .into_iter()
            .next()
            .unwrap_or_else(Device::flex);
        let cpu = Self::cpu_path(&model, &device);
        Self {
            model,
            config,
            device,
            cpu,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }

    /// Splits each batch on the CPU path across at most `threads` threads (at least 1;
    /// the default is the machine's available parallelism). The outputs do not depend
    /// on it. Other devices ignore it.
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads.max(1);
        self
    }

    /// The CPU path's thread count ([`TogNet::with_threads`]).
    pub fn threads(&self) -> usize {
        self.threads
    }

    fn cpu_path(model: &TogNetModel, device: &Device) -> Option<Arc<CpuTogNet>> {
        (*device == Device::flex()).then(|| Arc::new(model.fold_for_cpu()))
    }

    /// A freshly initialised (untrained) network, for tests and as a training start.
    pub fn untrained(config: TogNetConfig) -> Result<Self> {
        let device = Device::flex();
        let model = TogNetModel::new(&config, &device)?;
        Ok(Self::new(&model, config))
    }

    /// Loads a checkpoint (see the [module docs](self)); `origin` names it in errors.
    pub fn from_safetensors(bytes: &[u8], origin: &str) -> Result<Self> {
        parse_header(bytes, origin)?;
        // burn's own field names (`downsample.conv`) are accepted too
        let bytes = &rename_tensors(bytes, origin, to_torch_name)?;
        let header = parse_header(bytes, origin)?;
        let config_json = header.metadata.get(CONFIG_KEY).ok_or_else(|| Error::Checkpoint {
            origin: origin.to_string(),
            reason: format!(
                "has no `{CONFIG_KEY}` metadata; save it with TogNet::to_safetensors, or pass the config JSON as safetensors metadata"
            ),
        })?;
        let config: TogNetConfig =
            serde_json::from_str(config_json).map_err(|e| Error::Checkpoint {
                origin: origin.to_string(),
                reason: format!("`{CONFIG_KEY}` is not a TOGNet config: {e}"),
            })?;
        config.validate().map_err(|e| Error::Checkpoint {
            origin: origin.to_string(),
            reason: format!("its `{CONFIG_KEY}` cannot be built: {e}"),
        })?;
        let device = Device::flex();
        let mut model = TogNetModel::new(&config, &device)?;
        let expected = parse_header(&save_bytes(&model, &config)?, "the network")?;
        let tensor_err = |tensor: &str, reason: String| Error::CheckpointTensor {
            origin: origin.to_string(),
            tensor: tensor.to_string(),
            reason,
        };
        for (name, want) in &expected.tensors {
            let got = header.tensors.get(name).ok_or_else(|| {
                tensor_err(
                    name,
                    "is missing (the network needs it for this config)".into(),
                )
            })?;
            if got.shape != want.shape {
                return Err(tensor_err(
                    name,
                    format!(
                        "has shape {:?}, the network needs {:?}",
                        got.shape, want.shape
                    ),
                ));
            }
            if got.dtype != "F32" {
                return Err(tensor_err(
                    name,
                    format!("is {}, only F32 checkpoints load", got.dtype),
                ));
            }
        }
        if let Some(extra) = header
            .tensors
            .keys()
            .find(|k| !expected.tensors.contains_key(*k) && !k.ends_with("num_batches_tracked"))
        {
            return Err(tensor_err(
                extra,
                "is not a tensor of this network (wrong architecture or config?)".into(),
            ));
        }
        let mut store =
            SafetensorsStore::from_bytes(Some(rename_tensors(bytes, origin, from_torch_name)?))
                .with_from_adapter(PyTorchToBurnAdapter)
                .allow_partial(false)
                .validate(true);
        model.load_from(&mut store).map_err(|e| Error::Checkpoint {
            origin: origin.to_string(),
            reason: e.to_string(),
        })?;
        Ok(Self::new(&model, config))
    }

    /// The network trained by the TOG developers, embedded in the crate: no file to
    /// download. It loads through the same path as a user's checkpoint.
    pub fn pretrained() -> Result<Self> {
        Self::from_safetensors(
            PRETRAINED,
            "the embedded weights (tog-core/weights/tognet.safetensors)",
        )
    }

    /// Loads a checkpoint file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_safetensors(&bytes, &path.display().to_string())
    }

    /// The checkpoint bytes (see the [module docs](self)).
    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        save_bytes(&self.model, &self.config)
    }

    /// Writes the checkpoint to `path`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        std::fs::write(path, self.to_safetensors()?).map_err(|e| Error::io(path, e))
    }

    /// The config stored with the weights.
    pub fn config(&self) -> &TogNetConfig {
        &self.config
    }

    /// The network (evaluation mode).
    pub fn model(&self) -> &TogNetModel {
        &self.model
    }

    /// The device inference runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Moves the network to `device` (e.g. `Device::cuda(0)` with the `cuda` feature).
    pub fn to_device(mut self, device: Device) -> Self {
        self.model = self.model.to_device(&device);
        self.cpu = Self::cpu_path(&self.model, &device);
        self.device = device;
        self
    }

    /// One batched forward pass over `patches`: on burn's CPU device through the folded
    /// im2col + gemm path ([`super::cpu`]), on any other device through burn.
    pub fn infer(&self, patches: &PatchBatch) -> Result<RegionPredictions> {
        match &self.cpu {
            Some(cpu) => self.infer_cpu(cpu, patches),
            None => self.infer_burn(patches),
        }
    }

    fn check_patches(&self, patches: &PatchBatch) -> Result<()> {
        let s = patches.params.size;
        if s != self.config.patch.size {
            return Err(Error::invalid_argument(
                "patches",
                format!(
                    "patches are {s} px but the network was trained on {} px",
                    self.config.patch.size
                ),
            ));
        }
        let want = patches.len() * PATCH_CHANNELS * s * s;
        if patches.data.len() != want {
            return Err(Error::invalid_argument(
                "patches",
                format!(
                    "{} patches of {s} px need {want} values, the batch holds {}",
                    patches.len(),
                    patches.data.len()
                ),
            ));
        }
        Ok(())
    }

    fn infer_cpu(&self, cpu: &CpuTogNet, patches: &PatchBatch) -> Result<RegionPredictions> {
        self.check_patches(patches)?;
        let k = patches.len();
        if k == 0 {
            return Ok(RegionPredictions::empty());
        }
        let s = patches.params.size;
        let out = cpu.forward_threaded(&patches.data, k, PATCH_CHANNELS, s, self.threads);
        let mut theta_prob = out.theta_logits;
        for row in theta_prob.chunks_mut(THETA_BINS) {
            let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            row.iter_mut().for_each(|v| *v = (*v - max).exp());
            let sum: f32 = row.iter().sum();
            row.iter_mut().for_each(|v| *v /= sum);
        }
        let mut anchor_prob = out.anchor_logits;
        anchor_prob
            .iter_mut()
            .for_each(|v| *v = 1.0 / (1.0 + (-*v).exp()));
        Ok(RegionPredictions {
            len: k,
            theta_prob,
            theta_residual: out.theta_residual,
            anchor_prob,
            anchor_reg: out.anchor_reg,
        })
    }

    /// [`TogNet::infer`] through burn's graph on the network's device, whatever the
    /// device (the reference the CPU path is tested against).
    pub fn infer_burn(&self, patches: &PatchBatch) -> Result<RegionPredictions> {
        self.check_patches(patches)?;
        let k = patches.len();
        let s = patches.params.size;
        if k == 0 {
            return Ok(RegionPredictions::empty());
        }
        let x = Tensor::<4>::from_data(
            TensorData::new(patches.data.clone(), [k, PATCH_CHANNELS, s, s]),
            &self.device,
        );
        let out = self.model.forward(x);
        let read = |t: Tensor<2>| -> Result<Vec<f32>> {
            t.try_into_vec_as::<f32>().map_err(|e| Error::Backend {
                name: "burn".into(),
                source: format!("reading TOGNet outputs: {e:?}").into(),
            })
        };
        let theta_prob = read(burn::tensor::activation::softmax(out.theta_logits, 1))?;
        let theta_residual = read(out.theta_residual)?;
        let anchor_prob = read(
            burn::tensor::activation::sigmoid(out.anchor_logits)
                .reshape([k, THETA_BINS * NUM_ANCHORS]),
        )?;
        let anchor_reg = read(out.anchor_reg.reshape([k, THETA_BINS * NUM_ANCHORS * 4]))?;
        Ok(RegionPredictions {
            len: k,
            theta_prob,
            theta_residual,
            anchor_prob,
            anchor_reg,
        })
    }
}

/// The burn device a name stands for, for command lines (`train_tognet --device`,
/// `bench_ap --device`): `flex`, burn's pure-Rust CPU backend (the default everywhere);
/// with tog-core's `cuda` feature, `cuda` (GPU 0) or `cuda:N`. A training device is
/// `device_from_name(name)?.autodiff()`.
pub fn device_from_name(name: &str) -> Result<Device> {
    match name {
        "flex" => Ok(Device::flex()),
        _ if name == "cuda" || name.starts_with("cuda:") => {
            let index = match name.strip_prefix("cuda:") {
                None => 0,
                Some(i) => i.parse::<usize>().map_err(|_| {
                    Error::invalid_argument(
                        "device",
                        format!(
                            "`{name}`: the GPU index after `cuda:` must be a number, e.g. cuda:0"
                        ),
                    )
                })?,
            };
            cuda_device(name, index)
        }
        _ => Err(Error::invalid_argument(
            "device",
            format!("unknown device `{name}`; use flex, cuda or cuda:N"),
        )),
    }
}

#[cfg(feature = "cuda")]
fn cuda_device(_name: &str, index: usize) -> Result<Device> {
    Ok(Device::cuda(index))
}

#[cfg(not(feature = "cuda"))]
fn cuda_device(name: &str, _index: usize) -> Result<Device> {
    Err(Error::invalid_argument(
        "device",
        format!(
            "`{name}` needs tog-core's `cuda` feature: build with `--features cuda` (the `tog` package forwards it)"
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::patch::{PatchBatch, PatchParams};
    use crate::tognet::net::StemKind;

    fn tiny() -> TogNetConfig {
        TogNetConfig {
            width: 8,
            modality_width: 4,
            stem: StemKind::Fast,
            hidden: 16,
            theta_embed: 4,
            patch: PatchParams {
                size: 16,
                ..PatchParams::default()
            },
            ..TogNetConfig::default()
        }
    }

    fn patches(k: usize, size: usize) -> PatchBatch {
        PatchBatch {
            params: PatchParams {
                size,
                ..PatchParams::default()
            },
            centers: vec![nalgebra::Point3::new(0.0, 0.0, 0.5); k],
            data: (0..k * PATCH_CHANNELS * size * size)
                .map(|i| ((i * 7919) % 101) as f32 / 101.0 - 0.3)
                .collect(),
            valid: vec![true; k * size * size],
        }
    }

    /// Splits a safetensors buffer into (metadata, name → (dtype, shape, bytes)).
    type Entries = BTreeMap<String, (String, Vec<usize>, Vec<u8>)>;
    fn split(bytes: &[u8]) -> (BTreeMap<String, String>, Entries) {
        let h = parse_header(bytes, "test").expect("header");
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("8")) as usize;
        let data = &bytes[8 + n..];
        let entries = h
            .tensors
            .into_iter()
            .map(|(k, v)| {
                let [a, b] = v.data_offsets;
                (k, (v.dtype, v.shape, data[a..b].to_vec()))
            })
            .collect();
        (h.metadata, entries)
    }

    fn join(meta: &BTreeMap<String, String>, entries: &Entries) -> Vec<u8> {
        let mut header = serde_json::Map::new();
        header.insert(
            "__metadata__".into(),
            serde_json::to_value(meta).expect("meta"),
        );
        let mut data = Vec::new();
        for (k, (dtype, shape, bytes)) in entries {
            header.insert(
                k.clone(),
                serde_json::json!({"dtype": dtype, "shape": shape, "data_offsets": [data.len(), data.len() + bytes.len()]}),
            );
            data.extend_from_slice(bytes);
        }
        let mut h = serde_json::to_vec(&header).expect("json");
        while !h.len().is_multiple_of(8) {
            h.push(b' ');
        }
        let mut out = (h.len() as u64).to_le_bytes().to_vec();
        out.extend(h);
        out.extend(data);
        out
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    /// The folded CPU path computes the same function as burn's graph.
    fn assert_paths_agree(net: &TogNet, p: &PatchBatch, tol: f32) {
        let fast = net.infer(p).expect("cpu path");
        let reference = net.infer_burn(p).expect("burn path");
        assert_eq!(fast.len, reference.len);
        for (name, a, b) in [
            ("theta_prob", &fast.theta_prob, &reference.theta_prob),
            (
                "theta_residual",
                &fast.theta_residual,
                &reference.theta_residual,
            ),
            ("anchor_prob", &fast.anchor_prob, &reference.anchor_prob),
            ("anchor_reg", &fast.anchor_reg, &reference.anchor_reg),
        ] {
            let d = max_diff(a, b);
            assert!(d <= tol, "{name}: max |cpu - burn| = {d:e} > {tol:e}");
        }
    }

    #[test]
    fn cpu_path_matches_burn_on_the_shipped_weights() {
        let net = TogNet::pretrained().expect("embedded weights");
        assert!(net.cpu.is_some(), "the flex device takes the CPU path");
        let p = patches(5, net.config().patch.size);
        assert_paths_agree(&net, &p, 1e-4);
        // one patch and an empty batch
        let one = patches(1, net.config().patch.size);
        assert_paths_agree(&net, &one, 1e-4);
        assert_eq!(net.infer(&patches(0, 64)).expect("empty").len, 0);
    }

    #[test]
    fn passes_that_reuse_earlier_buffers_give_what_a_fresh_net_gives() {
        let net = TogNet::pretrained().expect("embedded weights");
        let size = net.config().patch.size;
        let (big, small) = (patches(9, size), patches(2, size));
        // a fresh clone starts with no spare buffers; `net` keeps its own between calls
        let first = net.infer(&big).expect("first pass");
        let _ = net
            .infer(&small)
            .expect("smaller batch in the same buffers");
        let again = net.infer(&big).expect("the buffers grown back");
        let fresh = net.clone().infer(&big).expect("fresh buffers");
        let smaller_fresh = net.clone().infer(&small).expect("fresh buffers");
        let smaller_again = net.infer(&small).expect("reused buffers");
        for (a, b, c) in [
            (&first.theta_prob, &again.theta_prob, &fresh.theta_prob),
            (
                &first.theta_residual,
                &again.theta_residual,
                &fresh.theta_residual,
            ),
            (&first.anchor_prob, &again.anchor_prob, &fresh.anchor_prob),
            (&first.anchor_reg, &again.anchor_reg, &fresh.anchor_reg),
            (
                &smaller_fresh.anchor_reg,
                &smaller_again.anchor_reg,
                &smaller_fresh.anchor_reg,
            ),
        ] {
            assert_eq!(a, b);
            assert_eq!(a, c);
        }
    }

    #[test]
    fn the_cpu_path_gives_the_same_outputs_on_any_number_of_threads() {
        let net = TogNet::pretrained().expect("embedded weights");
        let p = patches(5, net.config().patch.size);
        let one = net.clone().with_threads(1).infer(&p).expect("1 thread");
        for threads in [2, 3, 5, 8] {
            let many = net
                .clone()
                .with_threads(threads)
                .infer(&p)
                .expect("threads");
            // each patch's products are the same arithmetic whatever else is in its batch
            for (a, b) in [
                (&one.theta_prob, &many.theta_prob),
                (&one.theta_residual, &many.theta_residual),
                (&one.anchor_prob, &many.anchor_prob),
                (&one.anchor_reg, &many.anchor_reg),
            ] {
                assert!(max_diff(a, b) <= 1e-6, "{threads} threads");
            }
            assert_eq!(many.len, 5);
        }
        assert_eq!(net.with_threads(0).threads(), 1);
    }

    #[test]
    fn cpu_path_matches_burn_for_every_stem_and_modality_set() {
        for (stem, use_rgb, use_xy) in [
            (StemKind::Fast, false, true),
            (StemKind::Fast, true, false),
            (StemKind::Rngnet, true, true),
        ] {
            let net = TogNet::untrained(TogNetConfig {
                stem,
                use_rgb,
                use_xy,
                ..tiny()
            })
            .expect("net");
            assert_paths_agree(&net, &patches(3, 16), 1e-4);
        }
    }

    #[test]
    fn malformed_batches_are_errors() {
        let net = TogNet::untrained(tiny()).expect("net");
        let mut p = patches(2, 16);
        p.data.pop();
        let e = net.infer(&p).expect_err("short batch");
        assert!(e.to_string().contains("need"), "{e}");
        let e = net.infer(&patches(1, 32)).expect_err("wrong size");
        assert!(e.to_string().contains("trained on 16 px"), "{e}");
    }

    #[test]
    fn round_trip_gives_the_same_outputs_and_pytorch_names() {
        let net = TogNet::untrained(tiny()).expect("net");
        let bytes = net.to_safetensors().expect("save");
        let (meta, entries) = split(&bytes);
        assert!(meta.contains_key(CONFIG_KEY));
        for name in [
            "stem.rgb.conv.weight",
            "stem.depth.bn.running_var",
            "stem.xy.bn.weight",
            "stem.fuse.conv.weight",
            "layer1.0.conv1.weight",
            "layer2.0.downsample.0.weight",
            "layer3.0.downsample.1.running_var",
            "layer4.1.bn2.bias",
            "coarse.weight",
            "orientation.fc2.bias",
            "position.fc1.weight",
        ] {
            assert!(
                entries.contains_key(name),
                "no {name} in {:?}",
                entries.keys()
            );
        }
        // PyTorch layout: Linear weights are [out, in]
        assert_eq!(entries["coarse.weight"].1, vec![16, 64]);
        let back = TogNet::from_safetensors(&bytes, "test").expect("load");
        assert_eq!(back.config(), net.config());
        let p = patches(3, 16);
        let a = net.infer(&p).expect("a");
        let b = back.infer(&p).expect("b");
        assert_eq!(a.len, 3);
        for (x, y) in a.anchor_prob.iter().zip(&b.anchor_prob) {
            assert!((x - y).abs() < 1e-6);
        }
        let s: f32 = a.theta_prob[..6].iter().sum();
        assert!((s - 1.0).abs() < 1e-5);
    }

    #[test]
    fn bad_checkpoints_are_typed_errors_naming_the_tensor() {
        let net = TogNet::untrained(tiny()).expect("net");
        let bytes = net.to_safetensors().expect("save");
        let (meta, entries) = split(&bytes);

        let mut missing = entries.clone();
        missing.remove("layer3.1.conv2.weight");
        match TogNet::from_safetensors(&join(&meta, &missing), "ckpt.safetensors") {
            Err(Error::CheckpointTensor { tensor, origin, .. }) => {
                assert_eq!(tensor, "layer3.1.conv2.weight");
                assert_eq!(origin, "ckpt.safetensors");
            }
            other => panic!("want a missing-tensor error, got {other:?}"),
        }

        let mut reshaped = entries.clone();
        let e = reshaped.get_mut("angle.bias").expect("angle.bias");
        e.1 = vec![6, 2];
        let err = TogNet::from_safetensors(&join(&meta, &reshaped), "x").expect_err("shape");
        assert!(
            matches!(&err, Error::CheckpointTensor { tensor, .. } if tensor == "angle.bias"),
            "{err}"
        );
        assert!(err.to_string().contains("[6, 2]"), "{err}");

        let mut extra = entries.clone();
        extra.insert(
            "head.extra.weight".into(),
            ("F32".into(), vec![1], vec![0; 4]),
        );
        let err = TogNet::from_safetensors(&join(&meta, &extra), "x").expect_err("extra");
        assert!(
            matches!(&err, Error::CheckpointTensor { tensor, .. } if tensor == "head.extra.weight"),
            "{err}"
        );
        // PyTorch's BatchNorm counters are fine
        let mut counters = entries.clone();
        counters.insert(
            "stem.fuse.bn.num_batches_tracked".into(),
            ("I64".into(), vec![], vec![0; 8]),
        );
        TogNet::from_safetensors(&join(&meta, &counters), "x").expect("num_batches_tracked");

        // metadata asking for a network of terabytes is refused before anything is built
        let mut huge = meta.clone();
        let mut config: serde_json::Value =
            serde_json::from_str(&huge[CONFIG_KEY]).expect("config JSON");
        config["width"] = serde_json::json!(1_000_000);
        huge.insert(CONFIG_KEY.into(), config.to_string());
        let err = TogNet::from_safetensors(&join(&huge, &entries), "big.safetensors")
            .expect_err("huge width");
        assert!(matches!(err, Error::Checkpoint { .. }), "{err}");
        assert!(err.to_string().contains("at most 256"), "{err}");

        let mut no_config = meta.clone();
        no_config.remove(CONFIG_KEY);
        let err = TogNet::from_safetensors(&join(&no_config, &entries), "x").expect_err("config");
        assert!(matches!(err, Error::Checkpoint { .. }), "{err}");

        for junk in [
            &b"not a checkpoint"[..],
            &[1, 0, 0, 0, 0, 0, 0, 0, b'{'][..],
            &[],
        ] {
            let err = TogNet::from_safetensors(junk, "junk").expect_err("junk");
            assert!(matches!(err, Error::Checkpoint { .. }), "{err}");
        }
        let mut truncated = bytes.clone();
        truncated.truncate(bytes.len() - 100);
        let err = TogNet::from_safetensors(&truncated, "x").expect_err("truncated");
        assert!(err.to_string().contains("truncated"), "{err}");
    }

    #[test]
    fn wrong_patch_size_is_an_error() {
        let net = TogNet::untrained(tiny()).expect("net");
        assert!(net.infer(&patches(2, 32)).is_err());
        assert_eq!(net.infer(&patches(0, 16)).expect("empty").len, 0);
    }

    #[test]
    fn device_names() {
        assert_eq!(device_from_name("flex").expect("flex"), Device::flex());
        for bad in ["gpu", "cuda:x", "", "Flex"] {
            let err = device_from_name(bad).expect_err(bad);
            assert!(err.to_string().contains("device"), "{err}");
        }
        #[cfg(not(feature = "cuda"))]
        {
            let err = device_from_name("cuda:1").expect_err("no cuda feature");
            assert!(err.to_string().contains("--features cuda"), "{err}");
        }
    }
}
