//! RGBD frame sets on disk (DESIGN.md): `cameras.json`, `<name>_depth.png` (16-bit, in the
//! camera's depth units, 0 = no reading), `<name>_color.png` (8-bit RGB) and `tools.json`.
//! A RealSense recording exported the same way reads the same.

use std::io::BufReader;
use std::path::Path;

use rayon::prelude::*;
use robocraft_geom::io::write_atomic;
use robocraft_geom::{Camera, ColliderShape, FingerShape, Pose};
use serde::{Deserialize, Serialize};

use crate::error::{Result, RgbdError};

/// One camera's RGBD image.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RgbdImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major depth in the camera's `depth_scale` units (millimetres), 0 = no reading.
    pub depth: Vec<u16>,
    /// Row-major 8-bit RGB.
    pub color: Vec<[u8; 3]>,
}

/// A tool's state at one instant, as a robot's joint readings give it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolState {
    /// Name (`finger_0`, `finger_1`).
    pub name: String,
    /// Tip geometry.
    pub shape: FingerShape,
    /// Radius, m.
    pub radius: f32,
    /// Length along its axis, m.
    pub length: f32,
    /// Pose `[x, y, z, qw, qx, qy, qz]`, world frame: the axis midpoint, z along the finger.
    pub pose: [f32; 7],
}

impl ToolState {
    /// Finger `index` of a gripper (`finger_<index>`) of `shape`, `radius` and `length` (m)
    /// at `world_from_finger`.
    pub fn finger(
        index: usize,
        world_from_finger: &Pose,
        shape: FingerShape,
        radius: f32,
        length: f32,
    ) -> ToolState {
        ToolState {
            name: format!("finger_{index}"),
            shape,
            radius,
            length,
            pose: world_from_finger.to_array7(),
        }
    }

    /// The finger's collision shape.
    pub fn shape(&self) -> Result<ColliderShape> {
        let pose = Pose::from_array7(&self.pose)?;
        Ok(ColliderShape::finger(
            &pose,
            self.shape,
            self.radius,
            self.length,
        ))
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ToolsJson {
    tools: Vec<ToolState>,
}

/// Encodes an image as PNG with the fast filter and deflate: frame sets are written by the
/// thousand, and `Fast` costs a few milliseconds per image for files within 15 % of `Balanced`.
fn encode_png(
    width: usize,
    height: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> std::result::Result<Vec<u8>, png::EncodingError> {
    let mut bytes = Vec::with_capacity(data.len() / 2);
    {
        let mut enc = png::Encoder::new(&mut bytes, width as u32, height as u32);
        enc.set_color(color);
        enc.set_depth(depth);
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header()?;
        w.write_image_data(data)?;
    }
    Ok(bytes)
}

/// The PNG bytes of a depth image (16-bit greyscale, big-endian as PNG stores it).
pub fn encode_depth(image: &RgbdImage) -> Result<Vec<u8>> {
    let data: Vec<u8> = image.depth.iter().flat_map(|d| d.to_be_bytes()).collect();
    encode_png(
        image.width,
        image.height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &data,
    )
    .map_err(|e| RgbdError::Invalid {
        name: "depth",
        reason: e.to_string(),
    })
}

/// The PNG bytes of a colour image (8-bit RGB).
pub fn encode_color(image: &RgbdImage) -> Result<Vec<u8>> {
    let data: &[u8] = image.color.as_flattened();
    encode_png(
        image.width,
        image.height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        data,
    )
    .map_err(|e| RgbdError::Invalid {
        name: "color",
        reason: e.to_string(),
    })
}

/// Writes a frame set into `dir` (created if missing): the images first, then `tools.json`,
/// then `cameras.json`, each atomically, so a set with `cameras.json` is whole. Images are
/// encoded in parallel.
pub fn write_frame_set(
    dir: &Path,
    cameras: &[Camera],
    images: &[&RgbdImage],
    tools: &[ToolState],
) -> Result<()> {
    if cameras.len() != images.len() {
        return Err(RgbdError::Invalid {
            name: "images",
            reason: format!("{} cameras but {} images", cameras.len(), images.len()),
        });
    }
    std::fs::create_dir_all(dir).map_err(|e| RgbdError::file(dir, e.to_string()))?;
    let jobs: Vec<(usize, bool)> = (0..cameras.len())
        .flat_map(|i| [(i, true), (i, false)])
        .collect();
    jobs.par_iter()
        .try_for_each(|&(i, is_depth)| -> Result<()> {
            let (name, bytes) = if is_depth {
                (
                    format!("{}_depth.png", cameras[i].name),
                    encode_depth(images[i])?,
                )
            } else {
                (
                    format!("{}_color.png", cameras[i].name),
                    encode_color(images[i])?,
                )
            };
            let path = dir.join(name);
            write_atomic(&path, &bytes).map_err(RgbdError::from)
        })?;
    let tools_json = serde_json::to_string_pretty(&ToolsJson {
        tools: tools.to_vec(),
    })
    .expect("tools serialise");
    write_atomic(&dir.join("tools.json"), tools_json.as_bytes())?;
    Camera::write_rig(&dir.join("cameras.json"), cameras)?;
    Ok(())
}

/// A frame set read from disk. A camera whose images are missing or unreadable has an error in
/// its place, so a caller can go on with the others and say which was lost.
#[derive(Debug)]
pub struct FrameSet {
    /// The cameras, from `cameras.json`.
    pub cameras: Vec<Camera>,
    /// Each camera's images, or why they could not be read.
    pub images: Vec<std::result::Result<RgbdImage, RgbdError>>,
    /// The tools, from `tools.json`.
    pub tools: Vec<ToolState>,
}

impl FrameSet {
    /// Reads `dir`. `cameras.json` and `tools.json` must be there and valid; a camera's images
    /// are checked against its size and the formats above.
    pub fn read(dir: &Path) -> Result<FrameSet> {
        let rig = dir.join("cameras.json");
        if !rig.is_file() {
            return Err(RgbdError::file(&rig, "missing: not an RGBD frame set"));
        }
        let cameras = Camera::read_rig(&rig)?;
        if cameras.is_empty() {
            return Err(RgbdError::file(&rig, "lists no cameras"));
        }
        let tools_path = dir.join("tools.json");
        let text = std::fs::read_to_string(&tools_path)
            .map_err(|e| RgbdError::file(&tools_path, e.to_string()))?;
        let tools: ToolsJson =
            serde_json::from_str(&text).map_err(|e| RgbdError::file(&tools_path, e.to_string()))?;
        for t in &tools.tools {
            t.shape()
                .map_err(|e| RgbdError::file(&tools_path, format!("tool {}: {e}", t.name)))?;
        }
        let images = cameras.par_iter().map(|c| read_images(dir, c)).collect();
        Ok(FrameSet {
            cameras,
            images,
            tools: tools.tools,
        })
    }
}

fn read_images(dir: &Path, camera: &Camera) -> Result<RgbdImage> {
    let (w, h) = (
        camera.intrinsics.width as usize,
        camera.intrinsics.height as usize,
    );
    let depth_path = dir.join(format!("{}_depth.png", camera.name));
    let (info, bytes) = decode_camera_png(&depth_path, camera)?;
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Sixteen {
        return Err(RgbdError::file(
            &depth_path,
            format!(
                "must be 16-bit greyscale, found {:?} {:?}",
                info.color_type, info.bit_depth
            ),
        ));
    }
    let depth = bytes
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    let color_path = dir.join(format!("{}_color.png", camera.name));
    let (info, bytes) = decode_camera_png(&color_path, camera)?;
    let channels = match (info.color_type, info.bit_depth) {
        (png::ColorType::Rgb, png::BitDepth::Eight) => 3,
        (png::ColorType::Rgba, png::BitDepth::Eight) => 4,
        (c, d) => {
            return Err(RgbdError::file(
                &color_path,
                format!("must be 8-bit RGB, found {c:?} {d:?}"),
            ))
        }
    };
    let color = bytes
        .chunks_exact(channels)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    Ok(RgbdImage {
        width: w,
        height: h,
        depth,
        color,
    })
}

/// A camera's image, decoded and checked to be the camera's size.
fn decode_camera_png(path: &Path, camera: &Camera) -> Result<(png::OutputInfo, Vec<u8>)> {
    let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
    let (info, bytes) = decode_png(path)?;
    if (info.width, info.height) != (w, h) {
        return Err(RgbdError::file(
            path,
            format!(
                "is {}x{} but camera {} is {w}x{h}",
                info.width, info.height, camera.name
            ),
        ));
    }
    Ok((info, bytes))
}

fn decode_png(path: &Path) -> Result<(png::OutputInfo, Vec<u8>)> {
    let file = std::fs::File::open(path).map_err(|e| RgbdError::file(path, e.to_string()))?;
    let decoder = png::Decoder::new(BufReader::new(file));
    let mut reader = decoder
        .read_info()
        .map_err(|e| RgbdError::file(path, format!("not a readable PNG: {e}")))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| RgbdError::file(path, "image too large"))?;
    let mut buf = vec![0; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| RgbdError::file(path, format!("truncated or corrupt PNG: {e}")))?;
    buf.truncate(info.buffer_size());
    Ok((info, buf))
}
