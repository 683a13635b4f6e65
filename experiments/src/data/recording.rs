//! Episodes as MCAP recordings with Foxglove schemas, and datasets rebuilt from them.
//!
//! Written with the `mcap` crate; messages are Foxglove's protobuf schemas (from the `foxglove`
//! crate), so Foxglove opens a recording as it is:
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/{eye}/image` | `foxglove.RawImage` (`rgb8`) | what the eye saw |
//! | `/{eye}/labels` | `foxglove.RawImage` (`mono8`) | segmentation labels: 0 nothing, k object k |
//! | `/{eye}/depth` | `foxglove.RawImage` (`16UC1`, little-endian) | depth, millimetres (0 nothing) |
//! | `/{eye}/calibration` | `foxglove.CameraCalibration` | intrinsics of the eye |
//! | `/tf` | `foxglove.FrameTransforms` | world → each eye and each object |
//! | `/action` | `evovis.Action` (JSON Schema) | the action and phase of each capture, and its `info`: joints, poses, time |
//!
//! Log times are simulated time in nanoseconds. Arm actions are recorded twice per eye: just
//! `before` and `after` (the phase says which). The labels channels carry the scene's object
//! names, target and spec in their metadata, so a recording can be turned into a dataset alone,
//! with any label source.

use crate::data::collect::Episode;
use crate::data::dataset::{LabelledImage, Split};
use crate::data::frame::{mask_of, Frame, FrameInfo};
use crate::data::labels::LabelSource;
use crate::perception::camera::Camera;
use crate::sim::SceneSpec;
use foxglove::messages::{
    CameraCalibration, FrameTransform, FrameTransforms, Quaternion, RawImage, Timestamp, Vector3,
};
use foxglove::{Decode, Encode};
use opencv::core::Mat;
use opencv::prelude::*;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {problem}")]
    File { path: String, problem: String },
    #[error("{path}: cannot make its labels")]
    Labels {
        path: String,
        #[source]
        source: crate::data::labels::LabelError,
    },
    #[error("OpenCV")]
    OpenCv(#[from] opencv::Error),
}

const ACTION_SCHEMA: &str = r#"{"title":"evovis.Action","type":"object","properties":{"action":{"type":"string"},"phase":{"type":"string"},"eye":{"type":"string"},"frame":{"type":"string"},"info":{"type":"object"}}}"#;

fn timestamp(t: f64) -> Timestamp {
    let nanos = (t.max(0.0) * 1e9).round() as u64;
    Timestamp::new(
        (nanos / 1_000_000_000) as u32,
        (nanos % 1_000_000_000) as u32,
    )
}

struct Writer<'a, W: std::io::Write + std::io::Seek> {
    mcap: mcap::Writer<W>,
    schemas: HashMap<String, u16>,
    channels: HashMap<String, u16>,
    sequence: u32,
    /// What errors name: the file, or what the bytes are for.
    name: &'a str,
}

impl<W: std::io::Write + std::io::Seek> Writer<'_, W> {
    fn err(&self, e: impl std::fmt::Display) -> RecordingError {
        RecordingError::File {
            path: self.name.to_string(),
            problem: e.to_string(),
        }
    }

    fn channel(
        &mut self,
        topic: &str,
        schema: (String, String, Vec<u8>),
        encoding: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<u16, RecordingError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema_id = match self.schemas.get(&schema.0) {
            Some(&id) => id,
            None => {
                let id = self
                    .mcap
                    .add_schema(&schema.0, &schema.1, &schema.2)
                    .map_err(|e| self.err(e))?;
                self.schemas.insert(schema.0.clone(), id);
                id
            }
        };
        let id = self
            .mcap
            .add_channel(schema_id, topic, encoding, &metadata)
            .map_err(|e| self.err(e))?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write_bytes(
        &mut self,
        channel_id: u16,
        time: f64,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        let nanos = (time.max(0.0) * 1e9).round() as u64;
        self.sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: nanos,
            publish_time: nanos,
        };
        self.mcap
            .write_to_known_channel(&header, data)
            .map_err(|e| self.err(e))
    }

    fn log<T: Encode>(
        &mut self,
        topic: &str,
        time: f64,
        message: &T,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), RecordingError> {
        let schema = T::get_schema().expect("Foxglove schemas have a schema");
        let id = self.channel(
            topic,
            (schema.name, schema.encoding, schema.data.into_owned()),
            &T::get_message_encoding(),
            metadata,
        )?;
        let mut buf = Vec::new();
        message.encode(&mut buf).map_err(|e| self.err(e))?;
        self.write_bytes(id, time, &buf)
    }
}

fn raw_image(
    info: &FrameInfo,
    image: &Mat,
    encoding: &str,
    bytes_per_pixel: usize,
) -> Result<RawImage, RecordingError> {
    let data = image.data_bytes()?.to_vec();
    Ok(RawImage {
        timestamp: Some(timestamp(info.time)),
        frame_id: info.eye.camera().into(),
        width: image.cols() as u32,
        height: image.rows() as u32,
        encoding: encoding.into(),
        step: image.cols() as u32 * bytes_per_pixel as u32,
        data: data.into(),
    })
}

/// A camera's orientation (computer-vision axes, which are Foxglove's optical frame).
fn optical_quaternion(camera: &Camera) -> Quaternion {
    let q = camera.pose.rotation;
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

/// Writes an episode of `scene` (its spec's text kept in the recording) to a file.
pub fn write_episode(
    path: &Path,
    episode: &Episode,
    scene: &SceneSpec,
    scene_toml: &str,
) -> Result<(), RecordingError> {
    let name = path.display().to_string();
    let file = std::fs::File::create(path).map_err(|e| RecordingError::File {
        path: name.clone(),
        problem: e.to_string(),
    })?;
    let mut file = std::io::BufWriter::new(file);
    write_episode_to(&mut file, &name, episode, scene, scene_toml)?;
    std::io::Write::flush(&mut file).map_err(|e| RecordingError::File {
        path: name,
        problem: e.to_string(),
    })
}

/// An episode's recording as bytes (what a job puts in the artifact store); `name` is what an
/// error calls it.
pub fn episode_bytes(
    name: &str,
    episode: &Episode,
    scene: &SceneSpec,
    scene_toml: &str,
) -> Result<Vec<u8>, RecordingError> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    write_episode_to(&mut bytes, name, episode, scene, scene_toml)?;
    Ok(bytes.into_inner())
}

fn write_episode_to<W: std::io::Write + std::io::Seek>(
    out: W,
    name: &str,
    episode: &Episode,
    scene: &SceneSpec,
    scene_toml: &str,
) -> Result<(), RecordingError> {
    let objects: Vec<String> = scene.object.iter().map(|o| o.name.clone()).collect();
    let target = scene.target.as_str();
    let mcap = mcap::Writer::new(out).map_err(|e| RecordingError::File {
        path: name.to_string(),
        problem: e.to_string(),
    })?;
    let mut w = Writer {
        mcap,
        schemas: HashMap::new(),
        channels: HashMap::new(),
        sequence: 0,
        name,
    };
    let label_metadata: BTreeMap<String, String> = [
        ("objects".to_string(), objects.join(",")),
        ("target".to_string(), target.to_string()),
        ("scene".to_string(), scene_toml.to_string()),
    ]
    .into_iter()
    .collect();
    let mut captures: Vec<&Frame> = episode.frames.iter().chain(&episode.before).collect();
    captures.sort_by(|a, b| a.info.time.total_cmp(&b.info.time));
    for frame in captures {
        let (info, image, labels) = (&frame.info, &frame.image, &frame.labels);
        let eye = info.eye.camera();
        let mut rgb = Mat::default();
        opencv::imgproc::cvt_color(image, &mut rgb, opencv::imgproc::COLOR_BGR2RGB, 0)?;
        w.log(
            &format!("/{eye}/image"),
            info.time,
            &raw_image(info, &rgb, "rgb8", 3)?,
            BTreeMap::new(),
        )?;
        w.log(
            &format!("/{eye}/labels"),
            info.time,
            &raw_image(info, labels, "mono8", 1)?,
            label_metadata.clone(),
        )?;
        if let Some(depth) = &frame.depth {
            // x86 and ARM alike are little-endian, as the raw image says it is.
            w.log(
                &format!("/{eye}/depth"),
                info.time,
                &raw_image(info, depth, "16UC1", 2)?,
                BTreeMap::new(),
            )?;
        }
        let camera = frame.camera()?;
        let calibration = calibration_of(info, &camera);
        w.log(
            &format!("/{eye}/calibration"),
            info.time,
            &calibration,
            BTreeMap::new(),
        )?;
        let transforms = transforms_of(info, &camera);
        w.log("/tf", info.time, &transforms, BTreeMap::new())?;
        let action = serde_json::json!({
            "action": info.action,
            "phase": info.phase,
            "eye": info.eye,
            "frame": info.name,
            "info": info,
        })
        .to_string();
        let id = w.channel(
            "/action",
            (
                "evovis.Action".into(),
                "jsonschema".into(),
                ACTION_SCHEMA.as_bytes().to_vec(),
            ),
            "json",
            BTreeMap::new(),
        )?;
        w.write_bytes(id, info.time, action.as_bytes())?;
    }
    w.mcap.finish().map_err(|e| w.err(e))?;
    Ok(())
}

/// The eye's calibration at a frame, as Foxglove's `CameraCalibration` (no distortion).
fn calibration_of(info: &FrameInfo, camera: &Camera) -> CameraCalibration {
    let eye = info.eye.camera();
    let (fx, fy, cx, cy) = (camera.fx, camera.fy, camera.cx, camera.cy);
    CameraCalibration {
        timestamp: Some(timestamp(info.time)),
        frame_id: eye.into(),
        width: camera.width,
        height: camera.height,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
}

/// Where the eye and every object were at a frame, as transforms from the world.
fn transforms_of(info: &FrameInfo, camera: &Camera) -> FrameTransforms {
    let eye = info.eye.camera();
    let mut transforms = vec![FrameTransform {
        timestamp: Some(timestamp(info.time)),
        parent_frame_id: "world".into(),
        child_frame_id: eye.into(),
        translation: Some(Vector3 {
            x: camera.pose.translation.x,
            y: camera.pose.translation.y,
            z: camera.pose.translation.z,
        }),
        rotation: Some(optical_quaternion(camera)),
    }];
    for (name, pose) in &info.objects {
        transforms.push(FrameTransform {
            timestamp: Some(timestamp(info.time)),
            parent_frame_id: "world".into(),
            child_frame_id: name.clone(),
            translation: Some(Vector3 {
                x: pose[0],
                y: pose[1],
                z: pose[2],
            }),
            rotation: Some(Quaternion {
                w: pose[3],
                x: pose[4],
                y: pose[5],
                z: pose[6],
            }),
        });
    }
    FrameTransforms { transforms }
}

/// One frame read back from a recording.
pub struct RecordedFrame {
    pub name: String,
    pub eye: String,
    pub time_ns: u64,
    pub image: Mat,
    pub labels: Mat,
    /// Millimetres, 16-bit (absent in recordings of older versions).
    pub depth: Option<Mat>,
    /// What the recording says of the capture (absent in recordings of older versions).
    pub info: Option<FrameInfo>,
}

/// The frames of a recording and the scene's target label.
pub struct Recording {
    pub frames: Vec<RecordedFrame>,
    pub objects: Vec<String>,
    pub target: String,
    /// The scene spec's text, if the recording keeps it.
    pub scene: Option<String>,
}

fn decode_image(data: &[u8], path: &Path) -> Result<Mat, RecordingError> {
    let bad = |problem: String| RecordingError::File {
        path: path.display().to_string(),
        problem,
    };
    let raw =
        RawImage::decode(data).map_err(|e| bad(format!("a RawImage does not decode: {e}")))?;
    let (channels, bytes) = match raw.encoding.as_str() {
        "rgb8" => (3, 3),
        "mono8" => (1, 1),
        "16UC1" => (1, 2),
        other => {
            return Err(bad(format!(
                "image encoding `{other}` is not rgb8, mono8 or 16UC1"
            )))
        }
    };
    if raw.step != raw.width * bytes || raw.data.len() != (raw.step * raw.height) as usize {
        return Err(bad(format!(
            "a {}x{} {} image has {} bytes",
            raw.width,
            raw.height,
            raw.encoding,
            raw.data.len()
        )));
    }
    if bytes == 2 {
        let mm: Vec<u16> = raw
            .data
            .chunks_exact(2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
            .collect();
        return Ok(Mat::from_slice(&mm)?
            .reshape(1, raw.height as i32)?
            .try_clone()?);
    }
    let flat = Mat::from_slice(&raw.data)?;
    let image = flat.reshape(channels, raw.height as i32)?.try_clone()?;
    if channels == 3 {
        let mut bgr = Mat::default();
        opencv::imgproc::cvt_color(&image, &mut bgr, opencv::imgproc::COLOR_RGB2BGR, 0)?;
        return Ok(bgr);
    }
    Ok(image)
}

/// Reads a recording written by [`write_episode`].
pub fn read_episode(path: &Path) -> Result<Recording, RecordingError> {
    let bad = |problem: String| RecordingError::File {
        path: path.display().to_string(),
        problem,
    };
    let bytes = std::fs::read(path).map_err(|e| bad(e.to_string()))?;
    if !bytes.starts_with(b"\x89MCAP") {
        return Err(bad(
            "not an MCAP file (it does not start with MCAP's magic bytes)".into(),
        ));
    }
    let mut images: BTreeMap<(u64, String), Mat> = BTreeMap::new();
    let mut labels: BTreeMap<(u64, String), Mat> = BTreeMap::new();
    let mut depths: BTreeMap<(u64, String), Mat> = BTreeMap::new();
    let mut names: BTreeMap<(u64, String), String> = BTreeMap::new();
    let mut infos: BTreeMap<(u64, String), FrameInfo> = BTreeMap::new();
    let (mut objects, mut target, mut scene) = (Vec::new(), None, None);
    for message in
        mcap::MessageStream::new(&bytes).map_err(|e| bad(format!("not an MCAP file: {e}")))?
    {
        let message = message.map_err(|e| bad(format!("a damaged record: {e}")))?;
        let topic = message.channel.topic.as_str();
        let eye = topic
            .trim_start_matches('/')
            .split('/')
            .next()
            .unwrap_or_default()
            .to_string();
        let key = (message.log_time, eye);
        if topic.ends_with("/image") {
            images.insert(key, decode_image(&message.data, path)?);
        } else if topic.ends_with("/labels") {
            objects = message
                .channel
                .metadata
                .get("objects")
                .map(|o| o.split(',').map(String::from).collect())
                .unwrap_or_default();
            target = message.channel.metadata.get("target").cloned();
            scene = message.channel.metadata.get("scene").cloned();
            labels.insert(key, decode_image(&message.data, path)?);
        } else if topic.ends_with("/depth") {
            depths.insert(key, decode_image(&message.data, path)?);
        } else if topic == "/action" {
            let text = String::from_utf8_lossy(&message.data);
            let value: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| bad(format!("an /action message is not JSON: {e}")))?;
            if let (Some(frame), Some(eye)) = (value["frame"].as_str(), value["eye"].as_str()) {
                names.insert((message.log_time, eye.to_string()), frame.to_string());
                if let Ok(info) = serde_json::from_value::<FrameInfo>(value["info"].clone()) {
                    infos.insert((message.log_time, eye.to_string()), info);
                }
            }
        }
    }
    let target =
        target.ok_or_else(|| bad("no labels channel with a target in its metadata".into()))?;
    let mut frames = Vec::new();
    for (key, image) in images {
        let labels = labels
            .remove(&key)
            .ok_or_else(|| bad(format!("no labels for {} at {} ns", key.1, key.0)))?;
        let name = names
            .get(&key)
            .cloned()
            .unwrap_or_else(|| format!("{}_{}.png", key.0, key.1));
        let info = infos.remove(&key);
        let depth = depths.remove(&key);
        frames.push(RecordedFrame {
            name,
            eye: key.1,
            time_ns: key.0,
            image,
            labels,
            depth,
            info,
        });
    }
    Ok(Recording {
        frames,
        objects,
        target,
        scene,
    })
}

impl Recording {
    /// The target's label value (1-based index among the objects).
    pub fn target_label(&self) -> Option<u8> {
        self.objects
            .iter()
            .position(|o| *o == self.target)
            .map(|i| i as u8 + 1)
    }

    /// A dataset split whose masks come from the exact segmentation labels.
    pub fn oracle_split(&self) -> Result<Split, RecordingError> {
        let label = self.target_label().ok_or_else(|| RecordingError::File {
            path: "recording".into(),
            problem: format!("target `{}` is not among the objects", self.target),
        })?;
        let mut images = Vec::new();
        for f in self.frames.iter().filter(|f| !is_before(f)) {
            images.push(LabelledImage {
                name: f.name.clone(),
                image: f.image.try_clone()?,
                mask: mask_of(&f.labels, label)?,
            });
        }
        Ok(Split { images })
    }
}

fn is_before(f: &RecordedFrame) -> bool {
    f.info.as_ref().is_some_and(FrameInfo::is_before)
}

impl Recording {
    /// A dataset split with masks from `source`: the oracle's; boxes around the target's
    /// recorded position (needs the recording's scene spec); or what moved in arm actions
    /// (frames of other actions have no motion label and are left out), or the object discovery
    /// finds nearest `near` after each of them.
    pub fn split(
        &self,
        source: LabelSource,
        near: Option<[f64; 2]>,
        path: &Path,
    ) -> Result<Split, RecordingError> {
        let bad = |problem: String| RecordingError::File {
            path: path.display().to_string(),
            problem,
        };
        if source.is_exact() {
            return self.oracle_split();
        }
        let text = self
            .scene
            .as_deref()
            .ok_or_else(|| bad("the recording keeps no scene spec (written by an older evovis): only oracle labels".into()))?;
        let scene =
            SceneSpec::from_toml(text, "the recording's scene").map_err(|e| bad(e.to_string()))?;
        let frames = self
            .frames
            .iter()
            .map(|f| {
                let info = f
                    .info
                    .clone()
                    .ok_or_else(|| bad(format!("{}: no capture info recorded", f.name)))?;
                Ok(Frame {
                    info,
                    image: f.image.try_clone()?,
                    labels: f.labels.try_clone()?,
                    depth: f.depth.as_ref().map(Mat::try_clone).transpose()?,
                    // (A recording keeps no self-model: its frames have no `self_motion` label.)
                    own_body: None,
                })
            })
            .collect::<Result<Vec<Frame>, RecordingError>>()?;
        let frames: Vec<&Frame> = frames.iter().collect();
        let split = source
            .split(&scene, &self.target, near, &frames)
            .map_err(|source| RecordingError::Labels {
                path: path.display().to_string(),
                source,
            })?;
        if split.is_empty() {
            return Err(bad(format!(
                "no frame of the recording has a {} label (motion and discovered labels come from arm actions)",
                source.name()
            )));
        }
        Ok(split)
    }
}
