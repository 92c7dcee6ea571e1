//! Rendering a simulation state: the table analytically, the object and fingers as meshes
//! rasterised with a z-buffer, then shading and the noise model per pixel.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use robocraft_geom::Camera;
use robocraft_geom::ColliderShape;
use robocraft_rgbd::RgbdImage;

use crate::error::{RenderError, Result};
use crate::mesh::{append_finger, Mesh};
use crate::noise::{mix, normal, uniform, NoiseParams};
use crate::surface::{SurfaceBuilder, SurfaceParams};

/// Colours and light.
#[derive(Clone, Debug, PartialEq)]
pub struct Shading {
    /// Albedo of the plasticine (blue, as the paper's).
    pub object: [u8; 3],
    /// Albedo of the table (grey).
    pub table: [u8; 3],
    /// Albedo of the fingers (red).
    pub finger: [u8; 3],
    /// Colour where a ray meets nothing.
    pub background: [u8; 3],
    /// Direction toward the light, world frame (normalised on use).
    pub light: [f32; 3],
    /// Fraction of the albedo lit from everywhere.
    pub ambient: f32,
}

impl Default for Shading {
    fn default() -> Self {
        Shading {
            object: [40, 90, 215],
            table: [150, 150, 150],
            finger: [210, 40, 40],
            background: [25, 25, 28],
            light: [0.3, 0.2, 1.0],
            ambient: 0.35,
        }
    }
}

/// Everything that sets how a state is rendered. `Default` has the noise on.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderParams {
    /// The object's surface from its particles.
    pub surface: SurfaceParams,
    /// The sensor's noise.
    pub noise: NoiseParams,
    /// Colours and light.
    pub shading: Shading,
    /// Half the side of the square table about the world origin, m (0.5: a 1 m table).
    pub table_half_size: f32,
}

impl Default for RenderParams {
    fn default() -> Self {
        RenderParams {
            surface: SurfaceParams::default(),
            noise: NoiseParams::default(),
            shading: Shading::default(),
            table_half_size: 0.5,
        }
    }
}

/// What is in front of the cameras at one instant.
#[derive(Clone, Copy, Debug)]
pub struct SceneState<'a> {
    /// The object's material points, world frame, m.
    pub particles: &'a [[f32; 3]],
    /// Rest volume each point stands for, m³.
    pub particle_volume: f32,
    /// The fingers' shapes at this instant.
    pub fingers: &'a [ColliderShape],
}

const NONE: u8 = 0;
const TABLE: u8 = 1;
const OBJECT: u8 = 2;
const FINGER: u8 = 3;

/// Per-camera buffers, reused from frame to frame.
#[derive(Default)]
struct View {
    depth: Vec<f32>,
    normal: Vec<[f32; 3]>,
    material: Vec<u8>,
    image: RgbdImage,
    /// Projected mesh vertices (u, v, depth), reused.
    projected: Vec<[f32; 3]>,
}

/// What never changes for a camera: its unit pixel rays and the table it sees.
struct Static {
    /// Unit world direction of each pixel's ray.
    rays: Vec<[f32; 3]>,
    /// Depth of the table at each pixel (infinite where the ray misses it), m.
    table_depth: Vec<f32>,
    /// `TABLE` where the ray meets the table, else `NONE`.
    table_material: Vec<u8>,
}

/// A camera's pose and intrinsics in the form the inner loops want.
struct Projector {
    camera_from_world: Matrix3<f32>,
    camera_t: Vector3<f32>,
    world_from_camera: Matrix3<f32>,
    eye: Vector3<f32>,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: usize,
    height: usize,
    depth_scale: f32,
}

impl Projector {
    fn new(camera: &Camera) -> Projector {
        let w = camera.world_from_camera;
        let c = camera.camera_from_world();
        let k = camera.intrinsics;
        Projector {
            camera_from_world: c.rotation.to_rotation_matrix().into_inner(),
            camera_t: c.translation,
            world_from_camera: w.rotation.to_rotation_matrix().into_inner(),
            eye: w.translation,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            width: k.width as usize,
            height: k.height as usize,
            depth_scale: camera.depth_scale,
        }
    }

    /// The world direction of pixel (u, v), scaled so its camera-frame z is 1.
    #[inline]
    fn ray(&self, u: f32, v: f32) -> Vector3<f32> {
        self.world_from_camera * Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }
}

/// Renders states from a fixed set of cameras, reusing its buffers.
pub struct Renderer {
    cameras: Vec<Camera>,
    projectors: Vec<Projector>,
    statics: Vec<Static>,
    params: RenderParams,
    surface: SurfaceBuilder,
    object: Mesh,
    fingers: Mesh,
    views: Vec<View>,
}

/// Nearest depth a camera sees, m: triangles closer than this are skipped.
const NEAR: f32 = 0.01;

impl Renderer {
    /// A renderer for `cameras`.
    pub fn new(cameras: Vec<Camera>, params: RenderParams) -> Result<Renderer> {
        params.surface.validate()?;
        params.noise.validate()?;
        if cameras.is_empty() {
            return Err(RenderError::InvalidParameter {
                name: "cameras",
                reason: "at least one camera is needed".into(),
            });
        }
        for c in &cameras {
            c.validate()?;
        }
        let projectors: Vec<Projector> = cameras.iter().map(Projector::new).collect();
        let statics = projectors
            .par_iter()
            .map(|p| Static::new(p, params.table_half_size))
            .collect();
        let views = cameras.iter().map(|_| View::default()).collect();
        Ok(Renderer {
            cameras,
            projectors,
            statics,
            params,
            surface: SurfaceBuilder::default(),
            object: Mesh::default(),
            fingers: Mesh::default(),
            views,
        })
    }

    /// The cameras, in the order of the images.
    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }

    /// The parameters.
    pub fn params(&self) -> &RenderParams {
        &self.params
    }

    /// The object's surface mesh of the last render.
    pub fn object_mesh(&self) -> &Mesh {
        &self.object
    }

    /// Renders one state; `seed` sets the noise (the same seed, the same images).
    pub fn render(&mut self, state: &SceneState<'_>, seed: u64) -> Result<Vec<&RgbdImage>> {
        self.surface.build(
            state.particles,
            state.particle_volume,
            &self.params.surface,
            &mut self.object,
        )?;
        self.fingers.clear();
        for f in state.fingers {
            append_finger(&mut self.fingers, f);
        }
        let (object, fingers, params) = (&self.object, &self.fingers, &self.params);
        self.views
            .par_iter_mut()
            .zip(self.projectors.par_iter().zip(&self.statics))
            .enumerate()
            .for_each(|(ci, (view, (proj, fixed)))| {
                let n = proj.width * proj.height;
                view.depth.clear();
                view.depth.extend_from_slice(&fixed.table_depth);
                view.material.clear();
                view.material.extend_from_slice(&fixed.table_material);
                // Normals are only read where a mesh was drawn.
                view.normal.resize(n, [0.0; 3]);
                rasterise(view, proj, object, OBJECT);
                rasterise(view, proj, fingers, FINGER);
                shade(view, proj, fixed, params, mix(seed ^ mix(ci as u64 + 1)));
            });
        Ok(self.views.iter().map(|v| &v.image).collect())
    }
}

impl Static {
    fn new(proj: &Projector, half: f32) -> Static {
        let n = proj.width * proj.height;
        let mut fixed = Static {
            rays: Vec::with_capacity(n),
            table_depth: vec![f32::INFINITY; n],
            table_material: vec![NONE; n],
        };
        for v in 0..proj.height {
            for u in 0..proj.width {
                let d = proj.ray(u as f32, v as f32);
                fixed.rays.push(d.normalize().into());
                if d.z >= 0.0 {
                    continue;
                }
                // d has camera-frame z 1, so the ray parameter is the depth.
                let t = -proj.eye.z / d.z;
                let hit = proj.eye + d * t;
                if t > NEAR && hit.x.abs() <= half && hit.y.abs() <= half {
                    let i = v * proj.width + u;
                    fixed.table_depth[i] = t;
                    fixed.table_material[i] = TABLE;
                }
            }
        }
        fixed
    }
}

#[inline]
fn edge(a: [f32; 2], b: [f32; 2], p: [f32; 2]) -> f32 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

fn rasterise(view: &mut View, proj: &Projector, mesh: &Mesh, material: u8) {
    // Project every vertex once: (u, v, depth).
    let mut projected = std::mem::take(&mut view.projected);
    projected.clear();
    projected.extend(mesh.positions.iter().map(|p| {
        let c = proj.camera_from_world * Vector3::from(*p) + proj.camera_t;
        if c.z <= NEAR {
            [0.0, 0.0, -1.0]
        } else {
            [
                proj.fx * c.x / c.z + proj.cx,
                proj.fy * c.y / c.z + proj.cy,
                c.z,
            ]
        }
    }));
    let (w, h) = (proj.width as f32, proj.height as f32);
    for tri in &mesh.triangles {
        let [a, b, c] = tri.map(|i| projected[i as usize]);
        if a[2] < 0.0 || b[2] < 0.0 || c[2] < 0.0 {
            continue;
        }
        let (pa, pb, pc) = ([a[0], a[1]], [b[0], b[1]], [c[0], c[1]]);
        let area = edge(pa, pb, pc);
        if area.abs() < 1e-9 {
            continue;
        }
        let x0 = a[0].min(b[0]).min(c[0]).ceil().max(0.0);
        let x1 = a[0].max(b[0]).max(c[0]).floor().min(w - 1.0);
        let y0 = a[1].min(b[1]).min(c[1]).ceil().max(0.0);
        let y1 = a[1].max(b[1]).max(c[1]).floor().min(h - 1.0);
        if x0 > x1 || y0 > y1 {
            continue;
        }
        let inv = [1.0 / a[2], 1.0 / b[2], 1.0 / c[2]];
        let ns = tri.map(|i| mesh.normals[i as usize]);
        for y in y0 as usize..=y1 as usize {
            for x in x0 as usize..=x1 as usize {
                let p = [x as f32, y as f32];
                let w0 = edge(pb, pc, p) / area;
                let w1 = edge(pc, pa, p) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                // Perspective-correct: 1/z is affine in the image.
                let iz = w0 * inv[0] + w1 * inv[1] + w2 * inv[2];
                let z = 1.0 / iz;
                let i = y * proj.width + x;
                if z < view.depth[i] {
                    view.depth[i] = z;
                    let (q0, q1, q2) = (w0 * inv[0] * z, w1 * inv[1] * z, w2 * inv[2] * z);
                    view.normal[i] =
                        [0, 1, 2].map(|k| q0 * ns[0][k] + q1 * ns[1][k] + q2 * ns[2][k]);
                    view.material[i] = material;
                }
            }
        }
    }
    view.projected = projected;
}

fn shade(view: &mut View, proj: &Projector, fixed: &Static, params: &RenderParams, seed: u64) {
    let (w, h) = (proj.width, proj.height);
    let n = w * h;
    let noise = &params.noise;
    let s = &params.shading;
    let light = Vector3::from(s.light).normalize();
    let img = &mut view.image;
    img.width = w;
    img.height = h;
    img.depth.clear();
    img.depth.resize(n, 0);
    img.color.clear();
    img.color.resize(n, s.background);
    let (cos_start, cos_end) = (noise.grazing_start.cos(), noise.grazing_end.cos());
    let table_lit = s.ambient + (1.0 - s.ambient) * light.z.max(0.0);
    let sigma_scale = noise.depth_sigma / (noise.reference_depth * noise.reference_depth);
    let color_scale = noise.color_sigma * COLOR_NOISE_UNIT;
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let material = view.material[i];
            if material == NONE {
                continue;
            }
            let ray = Vector3::from(fixed.rays[i]);
            let (albedo, lit, cos) = if material == TABLE {
                (s.table, table_lit, -ray.z)
            } else {
                let mut nrm = Vector3::from(view.normal[i]);
                let len = nrm.norm();
                nrm = if len > 1e-12 { nrm / len } else { -ray };
                if nrm.dot(&ray) > 0.0 {
                    nrm = -nrm;
                }
                let albedo = if material == OBJECT {
                    s.object
                } else {
                    s.finger
                };
                (
                    albedo,
                    s.ambient + (1.0 - s.ambient) * nrm.dot(&light).max(0.0),
                    -nrm.dot(&ray),
                )
            };
            let mut color = albedo.map(|c| c as f32 * lit);
            let mut z = view.depth[i];
            if noise.enabled {
                let h1 = mix(seed ^ (i as u64).wrapping_mul(0x2545_f491_4f6c_dd1d));
                let h2 = mix(h1);
                let hc = mix(h2);
                for (k, c) in color.iter_mut().enumerate() {
                    *c += color_scale * triangular(hc >> (20 * k));
                }
                // The colour camera sees the pixel even where the depth has no reading.
                img.color[i] = color.map(to_u8);
                // Grazing angles: the pattern projector's dots smear out and the match fails.
                if cos < cos_start {
                    let p = ((cos_start - cos) / (cos_start - cos_end)).min(1.0);
                    if uniform(h2) < p {
                        continue;
                    }
                }
                // Depth edges: stereo occlusion and flying pixels.
                let jump = |j: usize| (view.depth[j] - z).abs() > noise.edge_jump;
                let on_edge = (u > 0 && jump(i - 1))
                    || (u + 1 < w && jump(i + 1))
                    || (v > 0 && jump(i - w))
                    || (v + 1 < h && jump(i + w));
                if on_edge && ((h2 & 0xff_ffff) as f32 / (1u32 << 24) as f32) < noise.edge_dropout {
                    continue;
                }
                z += sigma_scale * z * z * normal(h1);
            } else {
                img.color[i] = color.map(to_u8);
            }
            // Positive, so adding a half and truncating rounds; the cast saturates.
            let q = (z * proj.depth_scale + 0.5) as u32;
            if (1..=65535).contains(&q) {
                img.depth[i] = q as u16;
            }
        }
    }
}

/// A colour level rounded and clamped to 0..=255 (float-to-int casts saturate in Rust).
#[inline]
fn to_u8(c: f32) -> u8 {
    (c + 0.5) as u8
}

/// Standard deviation of [`triangular`]: the sum of two uniforms on [−½, ½] has variance 1/6.
const COLOR_NOISE_UNIT: f32 = 2.449_489_7; // √6

/// Zero-mean triangular noise on [−1, 1] from the low 20 bits of `h` (two 10-bit uniforms).
#[inline]
fn triangular(h: u64) -> f32 {
    let a = (h & 0x3ff) as f32;
    let b = ((h >> 10) & 0x3ff) as f32;
    (a + b) / 1023.0 - 1.0
}
