//! Pinhole cameras (OpenCV convention: x right, y down, z forward) and `cameras.json`.

use std::path::Path;

use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{GeomError, Result};
use crate::io::atomic::write_atomic;
use crate::points::Points;
use crate::pose::Pose;

/// Pinhole intrinsics in pixels. Pixel (u, v) has its centre at integer coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
}

/// A calibrated camera: intrinsics, pose and the depth image's units.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// Name; image files are `<name>_depth.png` and `<name>_color.png`.
    pub name: String,
    /// Pinhole intrinsics.
    pub intrinsics: Intrinsics,
    /// The camera's pose in the world (maps camera-frame points to world).
    pub world_from_camera: Pose,
    /// Depth image units per metre (1000: millimetres).
    pub depth_scale: f32,
}

/// A world point seen by a camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    /// Column, pixels (continuous; round for the pixel index).
    pub u: f32,
    /// Row, pixels.
    pub v: f32,
    /// Distance along the optical axis, metres (> 0).
    pub depth: f32,
}

/// World points back-projected from a depth image, with the pixel each came from.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BackProjection {
    /// Points in the world frame, metres.
    pub points_in_world: Points,
    /// Row-major pixel index (`v * width + u`) of each point.
    pub pixels: Vec<u32>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraJson {
    name: String,
    width: u32,
    height: u32,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    world_from_camera: Vec<f32>,
    depth_scale: f32,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RigJson {
    cameras: Vec<CameraJson>,
}

impl Camera {
    /// Checks intrinsics and depth scale are usable.
    pub fn validate(&self) -> Result<()> {
        let k = &self.intrinsics;
        if k.width == 0 || k.height == 0 {
            return Err(GeomError::param(
                "width/height",
                format!("camera {} has an empty image", self.name),
            ));
        }
        if !(k.fx > 0.0 && k.fy > 0.0 && k.cx.is_finite() && k.cy.is_finite()) {
            return Err(GeomError::param(
                "fx/fy",
                format!("camera {} needs positive focal lengths", self.name),
            ));
        }
        if !(self.depth_scale > 0.0 && self.depth_scale.is_finite()) {
            return Err(GeomError::param(
                "depth_scale",
                format!("camera {} needs a positive depth scale", self.name),
            ));
        }
        Ok(())
    }

    /// The inverse of `world_from_camera`. Projecting many points, compute it once and call
    /// [`Camera::project_camera_point`] on `camera_from_world.transform_point(p)`.
    pub fn camera_from_world(&self) -> Pose {
        self.world_from_camera.inverse()
    }

    /// Projects one world point; `None` when it is behind the camera (or on its plane).
    #[inline]
    pub fn project(&self, point_in_world: &Vector3<f32>) -> Option<Projection> {
        let p = self.camera_from_world().transform_point(point_in_world);
        self.project_camera_point(&p)
    }

    /// Projects a point already in the camera frame.
    #[inline]
    pub fn project_camera_point(&self, point_in_camera: &Vector3<f32>) -> Option<Projection> {
        let p = point_in_camera;
        if p.z <= 0.0 {
            return None;
        }
        let k = &self.intrinsics;
        Some(Projection {
            u: k.fx * p.x / p.z + k.cx,
            v: k.fy * p.y / p.z + k.cy,
            depth: p.z,
        })
    }

    /// The world point at pixel (u, v) with depth `depth` metres along the optical axis.
    #[inline]
    pub fn back_project(&self, u: f32, v: f32, depth: f32) -> Vector3<f32> {
        let k = &self.intrinsics;
        let point_in_camera =
            Vector3::new((u - k.cx) / k.fx * depth, (v - k.cy) / k.fy * depth, depth);
        self.world_from_camera.transform_point(&point_in_camera)
    }

    /// Back-projects a row-major depth image in `depth_scale` units (0 = no reading) to world
    /// points, skipping empty pixels. Rows run in parallel; the output is in pixel order.
    ///
    /// # Shapes
    /// `depth`: `height * width` values.
    pub fn back_project_depth(&self, depth: &[u16]) -> Result<BackProjection> {
        let (w, h) = (
            self.intrinsics.width as usize,
            self.intrinsics.height as usize,
        );
        if depth.len() != w * h {
            return Err(GeomError::param(
                "depth",
                format!(
                    "camera {} is {w}x{h} but its depth image has {} pixels",
                    self.name,
                    depth.len()
                ),
            ));
        }
        let rows: Vec<(Vec<[f32; 3]>, Vec<u32>)> = depth
            .par_chunks(w)
            .enumerate()
            .map(|(v, row)| {
                let mut points = Vec::new();
                let mut pixels = Vec::new();
                for (u, &d) in row.iter().enumerate() {
                    if d == 0 {
                        continue;
                    }
                    let p = self.back_project(u as f32, v as f32, d as f32 / self.depth_scale);
                    points.push([p.x, p.y, p.z]);
                    pixels.push((v * w + u) as u32);
                }
                (points, pixels)
            })
            .collect();
        let mut out = BackProjection::default();
        let mut points = Vec::new();
        for (p, px) in rows {
            points.extend(p);
            out.pixels.extend(px);
        }
        out.points_in_world = Points::new(points);
        Ok(out)
    }

    /// Reads a `cameras.json` rig (DESIGN.md's format; unknown fields are an error).
    pub fn read_rig(path: &Path) -> Result<Vec<Camera>> {
        let text = std::fs::read_to_string(path).map_err(|e| GeomError::io(path, e))?;
        let rig: RigJson =
            serde_json::from_str(&text).map_err(|e| GeomError::format(path, e.to_string()))?;
        rig.cameras
            .into_iter()
            .map(|c| {
                let m: [f32; 16] = c.world_from_camera.as_slice().try_into().map_err(|_| {
                    GeomError::format(
                        path,
                        format!(
                            "camera {}: world_from_camera needs 16 numbers, found {}",
                            c.name,
                            c.world_from_camera.len()
                        ),
                    )
                })?;
                let pose = Pose::from_matrix_row_major(&m)
                    .map_err(|e| GeomError::format(path, format!("camera {}: {e}", c.name)))?;
                let camera = Camera {
                    name: c.name,
                    intrinsics: Intrinsics {
                        width: c.width,
                        height: c.height,
                        fx: c.fx,
                        fy: c.fy,
                        cx: c.cx,
                        cy: c.cy,
                    },
                    world_from_camera: pose,
                    depth_scale: c.depth_scale,
                };
                camera
                    .validate()
                    .map_err(|e| GeomError::format(path, e.to_string()))?;
                Ok(camera)
            })
            .collect()
    }

    /// Writes a `cameras.json` rig, atomically.
    pub fn write_rig(path: &Path, cameras: &[Camera]) -> Result<()> {
        let rig = RigJson {
            cameras: cameras
                .iter()
                .map(|c| CameraJson {
                    name: c.name.clone(),
                    width: c.intrinsics.width,
                    height: c.intrinsics.height,
                    fx: c.intrinsics.fx,
                    fy: c.intrinsics.fy,
                    cx: c.intrinsics.cx,
                    cy: c.intrinsics.cy,
                    world_from_camera: c.world_from_camera.to_matrix_row_major().to_vec(),
                    depth_scale: c.depth_scale,
                })
                .collect(),
        };
        let text = serde_json::to_string_pretty(&rig).expect("cameras serialise");
        write_atomic(path, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera {
            name: "cam0".into(),
            intrinsics: Intrinsics {
                width: 64,
                height: 48,
                fx: 60.0,
                fy: 61.0,
                cx: 31.5,
                cy: 23.5,
            },
            world_from_camera: Pose::look_at(
                Vector3::new(0.3, -0.3, 0.35),
                Vector3::new(0.0, 0.0, 0.01),
                Vector3::z(),
            )
            .unwrap(),
            depth_scale: 1000.0,
        }
    }

    #[test]
    fn projection_and_back_projection_are_inverse() {
        let cam = camera();
        for p in [[0.0, 0.0, 0.0], [0.03, -0.02, 0.025], [-0.05, 0.04, 0.01]] {
            let p = Vector3::from(p);
            let px = cam.project(&p).unwrap();
            let back = cam.back_project(px.u, px.v, px.depth);
            assert!((back - p).norm() < 1e-6, "{p:?} -> {back:?}");
        }
        for (u, v, d) in [(0.0, 0.0, 0.4), (63.0, 47.0, 0.25), (10.5, 30.25, 0.5)] {
            let p = cam.back_project(u, v, d);
            let px = cam.project(&p).unwrap();
            assert!(
                (px.u - u).abs() < 1e-3 && (px.v - v).abs() < 1e-3 && (px.depth - d).abs() < 1e-6
            );
        }
    }

    #[test]
    fn depth_image_back_projects_valid_pixels_only() {
        let cam = camera();
        let mut depth = vec![0u16; 64 * 48];
        depth[5 * 64 + 7] = 400;
        depth[20 * 64 + 30] = 350;
        let bp = cam.back_project_depth(&depth).unwrap();
        assert_eq!(bp.pixels, vec![5 * 64 + 7, 20 * 64 + 30]);
        let px = cam.project(&Vector3::from(bp.points_in_world[0])).unwrap();
        assert!(
            (px.u - 7.0).abs() < 1e-3 && (px.v - 5.0).abs() < 1e-3 && (px.depth - 0.4).abs() < 1e-6
        );
        assert!(cam.back_project_depth(&depth[1..]).is_err());
    }

    #[test]
    fn rig_file_round_trip_and_errors() {
        let dir = std::env::temp_dir().join(format!("robocraft-camera-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cameras.json");
        Camera::write_rig(&path, &[camera()]).unwrap();
        let back = Camera::read_rig(&path).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].intrinsics, camera().intrinsics);
        assert!(
            back[0]
                .world_from_camera
                .rotation
                .angle_to(&camera().world_from_camera.rotation)
                < 1e-5
        );

        std::fs::write(&path, r#"{"cameras": [{"name": "a", "width": 4, "height": 4, "fx": 1, "fy": 1, "cx": 1, "cy": 1, "world_from_camera": [1,0,0,0], "depth_scale": 1000}]}"#).unwrap();
        let e = Camera::read_rig(&path).unwrap_err().to_string();
        assert!(
            e.contains("cameras.json") && e.contains("16 numbers"),
            "{e}"
        );
        std::fs::write(&path, r#"{"cameras": [], "extra": 1}"#).unwrap();
        let e = Camera::read_rig(&path).unwrap_err().to_string();
        assert!(e.contains("extra"), "{e}");
    }
}
