//! The default camera rig: four RGBD cameras around the table looking down at the object.

use nalgebra::Vector3;
use robocraft_geom::{Camera, Intrinsics, Pose};

use crate::error::Result;

/// Where the default rig's cameras stand. `Default` is a RealSense D415-like rig at 848 × 480.
#[derive(Clone, Debug, PartialEq)]
pub struct RigParams {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length, pixels. 615 px at 848 px wide is the D415's 69° horizontal colour field of
    /// view, to which its depth is aligned in a RealSense recording.
    pub focal: f32,
    /// Distance from each camera to the point it looks at, m.
    pub distance: f32,
    /// Elevation of the cameras above the table plane as seen from that point, rad.
    pub elevation: f32,
    /// Azimuths of the four cameras about world z, rad (0 = on the +x side).
    pub azimuths: [f32; 4],
    /// The world point the cameras look at, m (the default object's centre).
    pub look_at: [f32; 3],
    /// Depth image units per metre (1000: millimetres).
    pub depth_scale: f32,
}

impl Default for RigParams {
    fn default() -> Self {
        use std::f32::consts::FRAC_PI_4;
        RigParams {
            width: 848,
            height: 480,
            focal: 615.0,
            distance: 0.4,
            elevation: 45f32.to_radians(),
            azimuths: [FRAC_PI_4, 3.0 * FRAC_PI_4, 5.0 * FRAC_PI_4, 7.0 * FRAC_PI_4],
            look_at: [0.0, 0.0, 0.0125],
            depth_scale: 1000.0,
        }
    }
}

/// The four cameras `cam0`–`cam3` of a rig.
pub fn default_rig(params: &RigParams) -> Result<Vec<Camera>> {
    let target = Vector3::from(params.look_at);
    params
        .azimuths
        .iter()
        .enumerate()
        .map(|(i, &az)| {
            let (ce, se) = (params.elevation.cos(), params.elevation.sin());
            let eye = target + params.distance * Vector3::new(ce * az.cos(), ce * az.sin(), se);
            let pose = Pose::look_at(eye, target, Vector3::z())?;
            let camera = Camera {
                name: format!("cam{i}"),
                intrinsics: Intrinsics {
                    width: params.width,
                    height: params.height,
                    fx: params.focal,
                    fy: params.focal,
                    cx: (params.width as f32 - 1.0) / 2.0,
                    cy: (params.height as f32 - 1.0) / 2.0,
                },
                world_from_camera: pose,
                depth_scale: params.depth_scale,
            };
            camera.validate()?;
            Ok(camera)
        })
        .collect()
}
