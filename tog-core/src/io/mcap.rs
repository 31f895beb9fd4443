//! MCAP recordings with Foxglove schemas (feature `mcap`), for a person to open in Foxglove.
//!
//! [`McapRecorder`] writes one file through the `foxglove` crate's `McapWriter` with its own
//! [`foxglove::Context`], so two recorders (or a user's own Foxglove logging) never mix. Every
//! message carries a log time in seconds from the start of the recording (`t = 0` is the
//! Unix epoch in Foxglove's timeline); the typed helpers cover what a grasping run shows:
//!
//! | helper | topic (default) | Foxglove schema |
//! |---|---|---|
//! | [`McapRecorder::log_frame`] | `/camera/rgb`, `/camera/depth`, `/camera/calibration` | `RawImage` (`rgb8`, `32FC1` metres, 0 = no reading), `CameraCalibration` |
//! | [`McapRecorder::log_point_cloud`] | `/camera/points` | `PointCloud` (x, y, z float32; red, green, blue, alpha uint8) |
//! | [`McapRecorder::log_mask`] | `/target/mask` | `RawImage` (`mono8`, 255 on the target) |
//! | [`McapRecorder::log_grasps`] | `/grasps` | `SceneUpdate`: per grasp an arrow for the approach and boxes for the fingers and palm, red (lowest score) to green (highest) |
//! | [`McapRecorder::log_transforms`] | `/tf` | `FrameTransforms` |
//! | [`McapRecorder::log_entities`] | any | `SceneUpdate` |
//! | [`McapRecorder::log`] | any | any `foxglove::Encode` message |
//!
//! [`McapLog::read`] reads a file back (every record; section and chunk CRCs checked), so a recording can be
//! checked or replayed; a truncated or corrupt file is an [`Error::Format`].

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use foxglove::messages::{
    ArrowPrimitive, CameraCalibration, Color, CubePrimitive, FrameTransform, FrameTransforms,
    KeyValuePair, PackedElementField, PointCloud as FoxPointCloud, Pose, Quaternion, RawImage,
    SceneEntity, SceneEntityDeletion, SceneUpdate, Timestamp, Vector3 as FoxVector3,
    packed_element_field::NumericType, scene_entity_deletion,
};
use foxglove::{Channel, Context, Decode, Encode, McapWriterHandle};
use nalgebra::{Isometry3, Point3, Translation3};

pub use foxglove;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::frame::RgbdFrame;
use crate::grasp::GraspSet;
use crate::gripper::{GripperBox, GripperModel};
use crate::images::Mask;

/// Topic of [`McapRecorder::log_frame`]'s colour image.
pub const TOPIC_RGB: &str = "/camera/rgb";
/// Topic of [`McapRecorder::log_frame`]'s depth image.
pub const TOPIC_DEPTH: &str = "/camera/depth";
/// Topic of [`McapRecorder::log_frame`]'s calibration.
pub const TOPIC_CALIBRATION: &str = "/camera/calibration";
/// Topic of [`McapRecorder::log_point_cloud`].
pub const TOPIC_POINTS: &str = "/camera/points";
/// Topic of [`McapRecorder::log_mask`].
pub const TOPIC_MASK: &str = "/target/mask";
/// Topic of [`McapRecorder::log_grasps`].
pub const TOPIC_GRASPS: &str = "/grasps";
/// Topic of [`McapRecorder::log_transforms`].
pub const TOPIC_TF: &str = "/tf";

/// Length of the approach arrow drawn behind each grasp's palm, metres.
const ARROW_LENGTH: f64 = 0.06;

/// Writes one MCAP file (see the [module docs](self)).
pub struct McapRecorder {
    path: PathBuf,
    context: Arc<Context>,
    handle: Option<McapWriterHandle<BufWriter<File>>>,
}

impl std::fmt::Debug for McapRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapRecorder")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

fn fox_error(path: &Path, e: foxglove::FoxgloveError) -> Error {
    match e {
        foxglove::FoxgloveError::IoError(source) => Error::io(path, source),
        other => Error::format(path, format!("MCAP writer: {other}")),
    }
}

/// `t` seconds as Unix nanoseconds, for the log time.
fn nanos(t: f64) -> Result<u64> {
    if !(t.is_finite() && t >= 0.0 && t < f64::from(u32::MAX)) {
        return Err(Error::invalid_argument(
            "time",
            format!("{t} s: recording times are seconds from the start, finite and >= 0"),
        ));
    }
    Ok((t * 1e9).round() as u64)
}

fn timestamp(t: f64) -> Result<Timestamp> {
    let ns = nanos(t)?;
    Ok(Timestamp::new(
        (ns / 1_000_000_000) as u32,
        (ns % 1_000_000_000) as u32,
    ))
}

/// A nalgebra pose as a Foxglove `Pose`.
pub fn to_pose(pose: &Isometry3<f64>) -> Pose {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    Pose {
        position: Some(FoxVector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        }),
        orientation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    }
}

/// An sRGB colour (0–255) and opacity (0–1) as a Foxglove `Color`.
pub fn to_color(rgb: [u8; 3], alpha: f64) -> Color {
    Color {
        r: f64::from(rgb[0]) / 255.0,
        g: f64::from(rgb[1]) / 255.0,
        b: f64::from(rgb[2]) / 255.0,
        a: alpha,
    }
}

/// A box of the gripper model (grasp frame) placed by `grasp_pose`, as a cube primitive.
fn gripper_cube(grasp_pose: &Isometry3<f64>, b: &GripperBox, color: Color) -> CubePrimitive {
    let pose = grasp_pose * Translation3::from(b.center.coords);
    let s = 2.0 * b.half_extents;
    CubePrimitive {
        pose: Some(to_pose(&pose)),
        size: Some(FoxVector3 {
            x: s.x,
            y: s.y,
            z: s.z,
        }),
        color: Some(color),
    }
}

/// Red for the lowest score of a set, green for the highest (yellow between).
fn score_color(score: f64, lo: f64, hi: f64) -> Color {
    let s = if hi > lo {
        ((score - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        1.0
    };
    Color {
        r: (2.0 * (1.0 - s)).min(1.0),
        g: (2.0 * s).min(1.0),
        b: 0.0,
        a: 0.8,
    }
}

impl McapRecorder {
    /// Creates (or truncates) `path` and starts a recording.
    pub fn create(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let file = File::create(&path).map_err(|e| Error::io(&path, e))?;
        let context = Context::new();
        let handle = context
            .mcap_writer()
            .create(BufWriter::new(file))
            .map_err(|e| fox_error(&path, e))?;
        Ok(Self {
            path,
            context,
            handle: Some(handle),
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The channel of `topic` for messages of type `T`, made on first use. A topic keeps the
    /// schema of its first message.
    fn channel<T: Encode>(&self, topic: &str) -> Result<Channel<T>> {
        if let Some(raw) = self.context.get_channel_by_topic(topic) {
            let want = T::get_schema().map(|s| s.name);
            let have = raw.schema().map(|s| s.name.clone());
            if want != have {
                return Err(Error::invalid_argument(
                    "topic",
                    format!(
                        "{topic} carries {} messages, not {}; use another topic",
                        have.unwrap_or_default(),
                        want.unwrap_or_default()
                    ),
                ));
            }
            return Ok(Channel::from_raw_channel(raw));
        }
        Ok(self.context.channel_builder(topic).build::<T>())
    }

    /// Logs any Foxglove message on `topic` at `t` seconds.
    pub fn log<T: Encode>(&self, topic: &str, t: f64, message: &T) -> Result<()> {
        let ns = nanos(t)?;
        self.channel::<T>(topic)?.log_with_time(message, ns);
        Ok(())
    }

    /// The frame's colour and depth images and its calibration, in frame `frame_id` (the
    /// camera's optical frame: x right, y down, z forward).
    pub fn log_frame(&self, t: f64, frame: &RgbdFrame, frame_id: &str) -> Result<()> {
        let stamp = Some(timestamp(t)?);
        let (w, h) = frame.size();
        let rgb = RawImage {
            timestamp: stamp,
            frame_id: frame_id.to_owned(),
            width: w,
            height: h,
            encoding: "rgb8".into(),
            step: 3 * w,
            data: frame.rgb().as_bytes().to_vec().into(),
        };
        self.log(TOPIC_RGB, t, &rgb)?;
        let depth_bytes: Vec<u8> = frame
            .depth()
            .as_slice()
            .iter()
            .flat_map(|d| d.to_le_bytes())
            .collect();
        let depth = RawImage {
            timestamp: stamp,
            frame_id: frame_id.to_owned(),
            width: w,
            height: h,
            encoding: "32FC1".into(),
            step: 4 * w,
            data: depth_bytes.into(),
        };
        self.log(TOPIC_DEPTH, t, &depth)?;
        let k = frame.intrinsics();
        let calibration = CameraCalibration {
            timestamp: stamp,
            frame_id: frame_id.to_owned(),
            width: w,
            height: h,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![
                k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        };
        self.log(TOPIC_CALIBRATION, t, &calibration)
    }

    /// A coloured point cloud in frame `frame_id`.
    pub fn log_point_cloud(&self, t: f64, cloud: &PointCloud, frame_id: &str) -> Result<()> {
        const STRIDE: usize = 16;
        let mut data = Vec::with_capacity(cloud.len() * STRIDE);
        for (p, c) in cloud.points().iter().zip(cloud.colors()) {
            for v in [p.x, p.y, p.z] {
                data.extend_from_slice(&(v as f32).to_le_bytes());
            }
            data.extend_from_slice(&[c[0], c[1], c[2], 255]);
        }
        let field = |name: &str, offset: u32, ty: NumericType| PackedElementField {
            name: name.into(),
            offset,
            r#type: ty as i32,
        };
        let msg = FoxPointCloud {
            timestamp: Some(timestamp(t)?),
            frame_id: frame_id.to_owned(),
            pose: Some(to_pose(&Isometry3::identity())),
            point_stride: STRIDE as u32,
            fields: vec![
                field("x", 0, NumericType::Float32),
                field("y", 4, NumericType::Float32),
                field("z", 8, NumericType::Float32),
                field("red", 12, NumericType::Uint8),
                field("green", 13, NumericType::Uint8),
                field("blue", 14, NumericType::Uint8),
                field("alpha", 15, NumericType::Uint8),
            ],
            data: data.into(),
        };
        self.log(TOPIC_POINTS, t, &msg)
    }

    /// A target mask as a `mono8` image (255 on the target, 0 elsewhere).
    pub fn log_mask(&self, t: f64, mask: &Mask, frame_id: &str) -> Result<()> {
        let (w, h) = mask.size();
        let msg = RawImage {
            timestamp: Some(timestamp(t)?),
            frame_id: frame_id.to_owned(),
            width: w,
            height: h,
            encoding: "mono8".into(),
            step: w,
            data: mask
                .as_slice()
                .iter()
                .map(|&m| if m { 255 } else { 0 })
                .collect::<Vec<u8>>()
                .into(),
        };
        self.log(TOPIC_MASK, t, &msg)
    }

    /// `grasps` (in frame `frame_id`) drawn with `gripper`'s fingers and palm, replacing the
    /// grasps drawn before. Entity `grasp_i` is the set's i-th grasp; its metadata holds the
    /// score, width and depth.
    pub fn log_grasps(
        &self,
        t: f64,
        grasps: &GraspSet,
        gripper: &GripperModel,
        frame_id: &str,
    ) -> Result<()> {
        self.log_grasps_on(TOPIC_GRASPS, t, grasps, gripper, frame_id)
    }

    /// [`McapRecorder::log_grasps`] on another topic (e.g. the executed grasp alone).
    pub fn log_grasps_on(
        &self,
        topic: &str,
        t: f64,
        grasps: &GraspSet,
        gripper: &GripperModel,
        frame_id: &str,
    ) -> Result<()> {
        let stamp = Some(timestamp(t)?);
        let (lo, hi) = grasps
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |a, g| {
                (a.0.min(g.score), a.1.max(g.score))
            });
        let mut entities = Vec::with_capacity(grasps.len());
        for (i, g) in grasps.iter().enumerate() {
            if !(g.translation.iter().all(|v| v.is_finite())
                && g.rotation.iter().all(|v| v.is_finite()))
            {
                return Err(Error::invalid_argument(
                    "grasps",
                    format!("grasp {i} has a NaN or infinite pose"),
                ));
            }
            let pose = g.pose();
            let color = score_color(g.score, lo, hi);
            let boxes = gripper.boxes(g.width, g.depth);
            let back = boxes.palm.center.x - boxes.palm.half_extents.x;
            let tail = pose * Translation3::new(back - ARROW_LENGTH, 0.0, 0.0);
            let arrow = ArrowPrimitive {
                pose: Some(to_pose(&tail)),
                shaft_length: ARROW_LENGTH * 0.7,
                shaft_diameter: 0.004,
                head_length: ARROW_LENGTH * 0.3,
                head_diameter: 0.01,
                color: Some(color),
            };
            let kv = |key: &str, value: f64| KeyValuePair {
                key: key.into(),
                value: format!("{value:.4}"),
            };
            entities.push(SceneEntity {
                timestamp: stamp,
                frame_id: frame_id.to_owned(),
                id: format!("grasp_{i}"),
                frame_locked: true,
                metadata: vec![
                    kv("score", g.score),
                    kv("width", g.width),
                    kv("depth", g.depth),
                ],
                arrows: vec![arrow],
                cubes: boxes
                    .solid()
                    .iter()
                    .map(|b| gripper_cube(&pose, b, color))
                    .collect(),
                ..Default::default()
            });
        }
        let update = SceneUpdate {
            deletions: vec![SceneEntityDeletion {
                timestamp: stamp,
                r#type: scene_entity_deletion::Type::All as i32,
                id: String::new(),
            }],
            entities,
        };
        self.log(topic, t, &update)
    }

    /// Transforms `T_parent←child` as `(parent, child, pose)`, all at `t`.
    pub fn log_transforms(
        &self,
        t: f64,
        transforms: &[(&str, &str, Isometry3<f64>)],
    ) -> Result<()> {
        let stamp = Some(timestamp(t)?);
        let msg = FrameTransforms {
            transforms: transforms
                .iter()
                .map(|(parent, child, pose)| {
                    let p = to_pose(pose);
                    FrameTransform {
                        timestamp: stamp,
                        parent_frame_id: (*parent).to_owned(),
                        child_frame_id: (*child).to_owned(),
                        translation: p.position,
                        rotation: p.orientation,
                    }
                })
                .collect(),
        };
        self.log(TOPIC_TF, t, &msg)
    }

    /// Scene entities (shapes a caller built with [`to_pose`] and [`to_color`]) on `topic`.
    pub fn log_entities(&self, topic: &str, t: f64, entities: Vec<SceneEntity>) -> Result<()> {
        self.log(
            topic,
            t,
            &SceneUpdate {
                deletions: Vec::new(),
                entities,
            },
        )
    }

    /// Key-value metadata stored in the file under `name` (the detector, the seed, ...).
    pub fn metadata(&self, name: &str, entries: BTreeMap<String, String>) -> Result<()> {
        let handle = self.handle.as_ref().expect("open until finish");
        handle
            .write_metadata(name, entries)
            .map_err(|e| fox_error(&self.path, e))
    }

    /// Writes the summary and closes the file; returns its path.
    pub fn finish(mut self) -> Result<PathBuf> {
        let handle = self.handle.take().expect("open until finish");
        handle.close().map_err(|e| fox_error(&self.path, e))?;
        Ok(self.path.clone())
    }
}

impl Drop for McapRecorder {
    fn drop(&mut self) {
        if let Some(handle) = self.handle.take()
            && let Err(e) = handle.close()
        {
            tracing::warn!(path = %self.path.display(), "closing the MCAP file: {e}");
        }
    }
}

fn le_u64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

fn le_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

/// Checks the MCAP data-section CRC (in the DataEnd record) and summary CRC (in the footer),
/// which the `mcap` readers leave to their callers. A zero CRC means "not computed" and
/// passes. `bytes` starts and ends with the magic.
fn check_section_crcs(bytes: &[u8]) -> std::result::Result<(), String> {
    const MAGIC_LEN: usize = 8;
    const FOOTER_LEN: usize = 1 + 8 + 8 + 8 + 4;
    const DATA_END_LEN: usize = 1 + 8 + 4;
    let corrupt =
        |what: &str| format!("MCAP {what}; the file is corrupt or cut short: re-record it");
    let footer = bytes
        .len()
        .checked_sub(MAGIC_LEN + FOOTER_LEN)
        .filter(|&f| f >= MAGIC_LEN && bytes[f] == 0x02)
        .ok_or_else(|| corrupt("footer record missing"))?;
    let summary_start = le_u64(bytes, footer + 9) as usize;
    let summary_crc = le_u32(bytes, footer + 25);
    let data_end_at = if summary_start == 0 {
        footer
    } else {
        summary_start
    };
    if summary_start > footer {
        return Err(corrupt("footer points past the end"));
    }
    if summary_start != 0 && summary_crc != 0 {
        let got = crc32fast::hash(&bytes[summary_start..footer + 25]);
        if got != summary_crc {
            return Err(corrupt(&format!(
                "summary CRC mismatch (stored {summary_crc:#010x}, computed {got:#010x})"
            )));
        }
    }
    let data_end = data_end_at
        .checked_sub(DATA_END_LEN)
        .filter(|&d| d >= MAGIC_LEN && bytes[d] == 0x0F)
        .ok_or_else(|| corrupt("DataEnd record missing"))?;
    let data_crc = le_u32(bytes, data_end + 9);
    if data_crc != 0 {
        let got = crc32fast::hash(&bytes[..data_end]);
        if got != data_crc {
            return Err(corrupt(&format!(
                "data section CRC mismatch (stored {data_crc:#010x}, computed {got:#010x})"
            )));
        }
    }
    Ok(())
}

/// One message read back from a recording.
#[derive(Clone, PartialEq)]
pub struct LoggedMessage {
    /// Log time, seconds from the start of the recording.
    pub time: f64,
    /// The encoded message (protobuf for Foxglove schemas).
    pub data: Vec<u8>,
}

impl std::fmt::Debug for LoggedMessage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoggedMessage")
            .field("time", &self.time)
            .field("bytes", &self.data.len())
            .finish()
    }
}

/// The messages of one topic.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TopicLog {
    /// Schema name, e.g. `foxglove.RawImage`.
    pub schema: String,
    /// Message encoding, e.g. `protobuf`.
    pub encoding: String,
    /// In file order.
    pub messages: Vec<LoggedMessage>,
}

/// A recording read back by [`McapLog::read`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct McapLog {
    /// Messages by topic.
    pub topics: BTreeMap<String, TopicLog>,
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

impl McapLog {
    /// Reads every message and metadata record of `path`, checking both MCAP magics, the
    /// data-section and summary CRCs and every chunk's CRC.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let corrupt = |e: mcap::McapError| {
            Error::format(
                path,
                format!(
                    "not a readable MCAP file ({e}); re-record it, the writer may have been interrupted"
                ),
            )
        };
        // Both magics: a file cut short (a recorder killed before `finish`) lacks the last.
        const MAGIC: &[u8] = b"\x89MCAP0\r\n";
        if !(bytes.len() >= 2 * MAGIC.len() && bytes.starts_with(MAGIC) && bytes.ends_with(MAGIC)) {
            return Err(Error::format(
                path,
                "not a complete MCAP file (the MCAP magic is missing at its start or end); \
                 it may have been cut short: re-record it and let the recorder finish",
            ));
        }
        check_section_crcs(&bytes).map_err(|reason| Error::format(path, reason))?;
        let mut log = Self::default();
        let options = mcap::read::Options::ValidateChunkCrcs.into();
        for message in mcap::MessageStream::new_with_options(&bytes, options).map_err(corrupt)? {
            let message = message.map_err(corrupt)?;
            let topic = log
                .topics
                .entry(message.channel.topic.clone())
                .or_insert_with(|| TopicLog {
                    schema: message
                        .channel
                        .schema
                        .as_ref()
                        .map(|s| s.name.clone())
                        .unwrap_or_default(),
                    encoding: message.channel.message_encoding.clone(),
                    messages: Vec::new(),
                });
            topic.messages.push(LoggedMessage {
                time: message.log_time as f64 * 1e-9,
                data: message.data.into_owned(),
            });
        }
        let summary = mcap::Summary::read(&bytes).map_err(corrupt)?;
        if let Some(summary) = summary {
            for index in &summary.metadata_indexes {
                let record = mcap::read::metadata(&bytes, index).map_err(corrupt)?;
                log.metadata.insert(record.name, record.metadata);
            }
        }
        Ok(log)
    }

    /// Number of messages on `topic` (0 if absent).
    pub fn count(&self, topic: &str) -> usize {
        self.topics.get(topic).map_or(0, |t| t.messages.len())
    }

    /// Decodes every message of `topic` as `T`, with its time.
    pub fn decode<T: Decode>(&self, topic: &str) -> Result<Vec<(f64, T)>> {
        let Some(log) = self.topics.get(topic) else {
            return Err(Error::invalid_argument(
                "topic",
                format!(
                    "{topic} is not in the recording; it has {:?}",
                    self.topics.keys().collect::<Vec<_>>()
                ),
            ));
        };
        log.messages
            .iter()
            .map(|m| {
                T::decode(m.data.as_slice())
                    .map(|msg| (m.time, msg))
                    .map_err(|e| {
                        Error::invalid_argument(
                            "topic",
                            format!("a {} message on {topic} does not decode: {e}", log.schema),
                        )
                    })
            })
            .collect()
    }
}

/// A point in frame coordinates as a Foxglove `Point3` (for line and triangle primitives).
pub fn to_point(p: &Point3<f64>) -> foxglove::messages::Point3 {
    foxglove::messages::Point3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraIntrinsics;
    use crate::grasp::Grasp;
    use crate::images::{DepthImage, RgbImage};

    fn frame() -> RgbdFrame {
        let k = CameraIntrinsics::new(50.0, 50.0, 16.0, 12.0, 32, 24).expect("intrinsics");
        let rgb = RgbImage::filled(32, 24, [200, 10, 10]).expect("rgb");
        let depth = DepthImage::new(32, 24, vec![0.5; 32 * 24]).expect("depth");
        RgbdFrame::new(rgb, depth, k).expect("frame")
    }

    #[test]
    fn a_recording_reads_back_with_every_topic_and_decodes() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("sub/run.mcap");
        let f = frame();
        let rec = McapRecorder::create(&path).expect("create");
        rec.log_frame(0.0, &f, "camera").expect("frame");
        rec.log_point_cloud(0.0, &PointCloud::from_frame(&f), "camera")
            .expect("cloud");
        rec.log_mask(0.0, &Mask::from_fn(32, 24, |u, _| u < 8), "camera")
            .expect("mask");
        let mut grasps = GraspSet::new();
        for (i, s) in [0.2, 0.9].into_iter().enumerate() {
            let pose = Isometry3::translation(0.01 * i as f64, 0.0, 0.5);
            grasps.push(Grasp::from_pose(&pose, 0.05, 0.02, s));
        }
        rec.log_grasps(0.0, &grasps, &GripperModel::robotiq_2f85(), "camera")
            .expect("grasps");
        for k in 0..3 {
            let t = 0.5 * k as f64;
            rec.log_transforms(
                t,
                &[("world", "camera", Isometry3::translation(t, 0.0, 1.0))],
            )
            .expect("tf");
        }
        rec.metadata(
            "episode",
            BTreeMap::from([("seed".to_owned(), "7".to_owned())]),
        )
        .expect("metadata");
        rec.finish().expect("finish");

        let log = McapLog::read(&path).expect("read");
        assert_eq!(log.count(TOPIC_RGB), 1);
        assert_eq!(log.count(TOPIC_DEPTH), 1);
        assert_eq!(log.count(TOPIC_CALIBRATION), 1);
        assert_eq!(log.count(TOPIC_POINTS), 1);
        assert_eq!(log.count(TOPIC_MASK), 1);
        assert_eq!(log.count(TOPIC_TF), 3);
        assert_eq!(log.topics[TOPIC_GRASPS].schema, "foxglove.SceneUpdate");
        assert_eq!(log.topics[TOPIC_RGB].encoding, "protobuf");
        assert_eq!(log.metadata["episode"]["seed"], "7");

        let images = log.decode::<RawImage>(TOPIC_RGB).expect("decode rgb");
        assert_eq!((images[0].1.width, images[0].1.height), (32, 24));
        assert_eq!(&images[0].1.data[..3], &[200, 10, 10]);
        let depth = log.decode::<RawImage>(TOPIC_DEPTH).expect("decode depth");
        let d0 = f32::from_le_bytes(depth[0].1.data[..4].try_into().expect("4 bytes"));
        assert_eq!(d0, 0.5);
        let mask = log.decode::<RawImage>(TOPIC_MASK).expect("decode mask");
        assert_eq!(mask[0].1.data.iter().filter(|&&b| b == 255).count(), 8 * 24);
        let cloud = log
            .decode::<FoxPointCloud>(TOPIC_POINTS)
            .expect("decode cloud");
        assert_eq!(cloud[0].1.data.len(), 32 * 24 * 16);

        let update = &log.decode::<SceneUpdate>(TOPIC_GRASPS).expect("decode")[0].1;
        assert_eq!(update.entities.len(), 2);
        assert_eq!(update.entities[1].cubes.len(), 3);
        assert_eq!(update.entities[1].arrows.len(), 1);
        // Highest score green, lowest red.
        let c_hi = update.entities[1].cubes[0].color.as_ref().expect("colour");
        let c_lo = update.entities[0].cubes[0].color.as_ref().expect("colour");
        assert!(c_hi.g > 0.99 && c_hi.r < 0.01, "{c_hi:?}");
        assert!(c_lo.r > 0.99 && c_lo.g < 0.01, "{c_lo:?}");
        // The arrow ends at the palm's back, pointing along the approach (+x here).
        let arrow = &update.entities[0].arrows[0];
        let tail = arrow
            .pose
            .as_ref()
            .and_then(|p| p.position.as_ref())
            .expect("tail");
        let palm = GripperModel::robotiq_2f85().boxes(0.05, 0.02).palm;
        let palm_back = palm.center.x - palm.half_extents.x;
        assert!(
            (tail.x - (palm_back - ARROW_LENGTH)).abs() < 1e-9,
            "{tail:?}"
        );

        let tf = log.decode::<FrameTransforms>(TOPIC_TF).expect("decode tf");
        assert_eq!(tf[2].0, 1.0);
        let x = tf[2].1.transforms[0].translation.as_ref().expect("t").x;
        assert_eq!(x, 1.0);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let dir = tempfile::tempdir().expect("tempdir");
        let rec = McapRecorder::create(dir.path().join("a.mcap")).expect("create");
        assert!(matches!(
            rec.log_mask(f64::NAN, &Mask::empty(2, 2), "camera"),
            Err(Error::InvalidArgument { .. })
        ));
        assert!(matches!(
            rec.log_mask(-1.0, &Mask::empty(2, 2), "camera"),
            Err(Error::InvalidArgument { .. })
        ));
        // A topic keeps its schema.
        rec.log_mask(0.0, &Mask::empty(2, 2), "camera")
            .expect("mask");
        let err = rec
            .log_transforms(0.0, &[])
            .and_then(|()| rec.log(TOPIC_MASK, 0.0, &FrameTransforms::default()))
            .expect_err("schema clash");
        assert!(err.to_string().contains("foxglove.RawImage"), "{err}");
        let mut nan = Grasp::from_pose(&Isometry3::identity(), 0.05, 0.02, 1.0);
        nan.translation.x = f64::NAN;
        let mut set = GraspSet::new();
        set.push(nan);
        assert!(matches!(
            rec.log_grasps(0.0, &set, &GripperModel::robotiq_2f85(), "camera"),
            Err(Error::InvalidArgument { .. })
        ));
    }

    #[test]
    fn a_truncated_or_foreign_file_is_a_format_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("run.mcap");
        let rec = McapRecorder::create(&path).expect("create");
        rec.log_frame(0.0, &frame(), "camera").expect("frame");
        rec.finish().expect("finish");
        let bytes = std::fs::read(&path).expect("read");

        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
        crate::io::test_util::assert_format_error(McapLog::read(&cut), "cut.mcap", "MCAP");

        // A flipped byte anywhere (every 7th position here) is caught by a magic or a CRC.
        let bad = dir.path().join("flipped.mcap");
        for at in (0..bytes.len()).step_by(7) {
            let mut flipped = bytes.clone();
            flipped[at] ^= 0x5a;
            std::fs::write(&bad, &flipped).expect("write");
            let result = McapLog::read(&bad);
            assert!(
                matches!(result, Err(Error::Format { .. })),
                "byte {at} of {}: {result:?}",
                bytes.len()
            );
        }

        let foreign = dir.path().join("foreign.mcap");
        std::fs::write(&foreign, b"PNG not an mcap").expect("write");
        crate::io::test_util::assert_format_error(McapLog::read(&foreign), "foreign.mcap", "MCAP");

        assert!(matches!(
            McapLog::read(dir.path().join("missing.mcap")),
            Err(Error::Io { .. })
        ));
    }
}
