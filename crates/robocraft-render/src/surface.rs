//! The object's surface: an iso-surface of the particles' smoothed volume fraction, meshed by
//! surface nets.

use rayon::prelude::*;

use crate::error::{RenderError, Result};
use crate::mesh::Mesh;

/// How the surface is built from the particles. Lengths are in particle spacings
/// `s = particle_volume^(1/3)` so the surface is as smooth at any particle count.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceParams {
    /// Support radius of the smoothing kernel, spacings. 2.5 smooths away most of the lattice's
    /// grain but rounds a box's edges by under 2 mm at the default 12,000 particles (the
    /// renderer's tests hold it to that).
    pub kernel_radius: f32,
    /// Cell of the grid the field is sampled on, spacings.
    pub cell: f32,
    /// Volume fraction at the surface (one half: a flat face of uniform material).
    pub iso: f32,
}

impl Default for SurfaceParams {
    fn default() -> Self {
        SurfaceParams {
            kernel_radius: 2.5,
            cell: 0.75,
            iso: 0.5,
        }
    }
}

impl SurfaceParams {
    /// Refuses values no surface can be built with.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, reason: String| Err(RenderError::InvalidParameter { name, reason });
        if !(self.kernel_radius > 0.0 && self.kernel_radius.is_finite()) {
            return bad(
                "kernel_radius",
                format!("{} must be positive", self.kernel_radius),
            );
        }
        if !(self.cell > 0.0 && self.cell < self.kernel_radius) {
            return bad(
                "cell",
                format!("{} must be positive and under the kernel radius", self.cell),
            );
        }
        if !(self.iso > 0.0 && self.iso < 1.0) {
            return bad("iso", format!("{} must lie in (0, 1)", self.iso));
        }
        Ok(())
    }
}

/// Buffers reused from frame to frame.
#[derive(Default)]
pub struct SurfaceBuilder {
    order: Vec<u32>,
    zs: Vec<f32>,
    field: Vec<f32>,
    cell_vertex: Vec<u32>,
}

/// The sampled field: node (i, j, k) at `lo + cell · (i, j, k)`, x fastest.
struct Grid {
    lo: [f32; 3],
    cell: f32,
    dims: [usize; 3],
}

impl Grid {
    fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }
}

impl SurfaceBuilder {
    /// Meshes the surface of `particles`, each standing for `particle_volume` m³, into `mesh`.
    /// An empty cloud gives an empty mesh.
    pub fn build(
        &mut self,
        particles: &[[f32; 3]],
        particle_volume: f32,
        params: &SurfaceParams,
        mesh: &mut Mesh,
    ) -> Result<()> {
        params.validate()?;
        mesh.clear();
        if particles.is_empty() {
            return Ok(());
        }
        if !(particle_volume > 0.0 && particle_volume.is_finite()) {
            return Err(RenderError::InvalidParameter {
                name: "particle_volume",
                reason: format!("{particle_volume} m³ must be positive"),
            });
        }
        let spacing = particle_volume.cbrt();
        let h = params.kernel_radius * spacing;
        let cell = params.cell * spacing;
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for p in particles {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        // A margin past the kernel's reach keeps the field below the iso level on the border.
        let margin = h + 2.0 * cell;
        let lo = lo.map(|l| l - margin);
        let dims = [0, 1, 2].map(|a| ((hi[a] + margin - lo[a]) / cell).ceil() as usize + 1);
        let grid = Grid { lo, cell, dims };
        self.splat(particles, particle_volume, h, &grid);
        self.mesh(&grid, params.iso, mesh);
        Ok(())
    }

    /// The smoothed volume fraction `Σ V_p W(|x − x_p|)` with the poly6 kernel of radius `h`.
    /// Each z layer of nodes is summed by one task over the particles sorted by z, so the sum's
    /// order, and the result, does not depend on the thread count.
    fn splat(&mut self, particles: &[[f32; 3]], volume: f32, h: f32, grid: &Grid) {
        self.order.clear();
        self.order.extend(0..particles.len() as u32);
        self.order.sort_by(|&a, &b| {
            particles[a as usize][2]
                .total_cmp(&particles[b as usize][2])
                .then(a.cmp(&b))
        });
        self.zs.clear();
        self.zs
            .extend(self.order.iter().map(|&i| particles[i as usize][2]));
        let zs = &self.zs;
        let [nx, ny, nz] = grid.dims;
        self.field.clear();
        self.field.resize(nx * ny * nz, 0.0);
        let h2 = h * h;
        let norm = volume * 315.0 / (64.0 * std::f32::consts::PI * h2 * h);
        let order = &self.order;
        self.field
            .par_chunks_mut(nx * ny)
            .enumerate()
            .for_each(|(k, layer)| {
                let z = grid.lo[2] + k as f32 * grid.cell;
                let first = zs.partition_point(|&pz| pz < z - h);
                let last = zs.partition_point(|&pz| pz <= z + h);
                for &pi in &order[first..last] {
                    let p = particles[pi as usize];
                    let dz2 = (p[2] - z) * (p[2] - z);
                    let rxy = (h2 - dz2).max(0.0).sqrt();
                    let i0 = (((p[0] - rxy - grid.lo[0]) / grid.cell).ceil().max(0.0)) as usize;
                    let i1 = (((p[0] + rxy - grid.lo[0]) / grid.cell).floor() as usize).min(nx - 1);
                    let j0 = (((p[1] - rxy - grid.lo[1]) / grid.cell).ceil().max(0.0)) as usize;
                    let j1 = (((p[1] + rxy - grid.lo[1]) / grid.cell).floor() as usize).min(ny - 1);
                    for j in j0..=j1 {
                        let dy = grid.lo[1] + j as f32 * grid.cell - p[1];
                        let row = &mut layer[j * nx..(j + 1) * nx];
                        for (i, f) in row.iter_mut().enumerate().take(i1 + 1).skip(i0) {
                            let dx = grid.lo[0] + i as f32 * grid.cell - p[0];
                            let r2 = dx * dx + dy * dy + dz2;
                            if r2 < h2 {
                                let q = 1.0 - r2 / h2;
                                *f += norm * q * q * q;
                            }
                        }
                    }
                }
            });
    }

    /// Naive surface nets: a vertex in every cell the surface crosses, at the mean of its edges'
    /// crossings; a quad across every crossed grid edge. Normals are the field's gradient.
    fn mesh(&mut self, grid: &Grid, iso: f32, mesh: &mut Mesh) {
        let [nx, ny, nz] = grid.dims;
        let field = &self.field;
        let at = |i: usize, j: usize, k: usize| field[grid.index(i, j, k)];
        self.cell_vertex.clear();
        self.cell_vertex.resize(nx * ny * nz, u32::MAX);
        const CORNERS: [[usize; 3]; 8] = [
            [0, 0, 0],
            [1, 0, 0],
            [0, 1, 0],
            [1, 1, 0],
            [0, 0, 1],
            [1, 0, 1],
            [0, 1, 1],
            [1, 1, 1],
        ];
        const EDGES: [(usize, usize); 12] = [
            (0, 1),
            (2, 3),
            (4, 5),
            (6, 7),
            (0, 2),
            (1, 3),
            (4, 6),
            (5, 7),
            (0, 4),
            (1, 5),
            (2, 6),
            (3, 7),
        ];
        for k in 0..nz - 1 {
            for j in 0..ny - 1 {
                for i in 0..nx - 1 {
                    let v: [f32; 8] = CORNERS.map(|c| at(i + c[0], j + c[1], k + c[2]) - iso);
                    let inside = v.iter().filter(|&&x| x > 0.0).count();
                    if inside == 0 || inside == 8 {
                        continue;
                    }
                    let mut sum = [0.0f32; 3];
                    let mut n = 0.0;
                    for &(a, b) in &EDGES {
                        if (v[a] > 0.0) != (v[b] > 0.0) {
                            let t = v[a] / (v[a] - v[b]);
                            for (ax, s) in sum.iter_mut().enumerate() {
                                let ca = CORNERS[a][ax] as f32;
                                let cb = CORNERS[b][ax] as f32;
                                *s += ca + t * (cb - ca);
                            }
                            n += 1.0;
                        }
                    }
                    let local = sum.map(|s| s / n);
                    // Gradient of the trilinear interpolant at the vertex.
                    let mut g = [0.0f32; 3];
                    for (c, corner) in CORNERS.iter().enumerate() {
                        let w = |ax: usize| {
                            if corner[ax] == 1 {
                                local[ax]
                            } else {
                                1.0 - local[ax]
                            }
                        };
                        let sign = |ax: usize| if corner[ax] == 1 { 1.0 } else { -1.0 };
                        g[0] += v[c] * sign(0) * w(1) * w(2);
                        g[1] += v[c] * w(0) * sign(1) * w(2);
                        g[2] += v[c] * w(0) * w(1) * sign(2);
                    }
                    let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt().max(1e-20);
                    // The field falls outward, so the outward normal is minus its gradient.
                    mesh.normals.push(g.map(|x| -x / len));
                    mesh.positions.push([
                        grid.lo[0] + (i as f32 + local[0]) * grid.cell,
                        grid.lo[1] + (j as f32 + local[1]) * grid.cell,
                        grid.lo[2] + (k as f32 + local[2]) * grid.cell,
                    ]);
                    self.cell_vertex[grid.index(i, j, k)] = (mesh.positions.len() - 1) as u32;
                }
            }
        }
        // Each crossed edge from node (i, j, k) along an axis joins the four cells around it.
        let cv = |i: usize, j: usize, k: usize| self.cell_vertex[grid.index(i, j, k)];
        for k in 1..nz - 1 {
            for j in 1..ny - 1 {
                for i in 1..nx - 1 {
                    let here = at(i, j, k) > iso;
                    if here != (at(i + 1, j, k) > iso) {
                        push_quad(
                            mesh,
                            [
                                cv(i, j - 1, k - 1),
                                cv(i, j, k - 1),
                                cv(i, j, k),
                                cv(i, j - 1, k),
                            ],
                        );
                    }
                    if here != (at(i, j + 1, k) > iso) {
                        push_quad(
                            mesh,
                            [
                                cv(i - 1, j, k - 1),
                                cv(i, j, k - 1),
                                cv(i, j, k),
                                cv(i - 1, j, k),
                            ],
                        );
                    }
                    if here != (at(i, j, k + 1) > iso) {
                        push_quad(
                            mesh,
                            [
                                cv(i - 1, j - 1, k),
                                cv(i, j - 1, k),
                                cv(i, j, k),
                                cv(i - 1, j, k),
                            ],
                        );
                    }
                }
            }
        }
    }
}

fn push_quad(mesh: &mut Mesh, q: [u32; 4]) {
    if q.contains(&u32::MAX) {
        return;
    }
    mesh.triangles.push([q[0], q[1], q[2]]);
    mesh.triangles.push([q[0], q[2], q[3]]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    /// A ball of radius 2 cm filled with a lattice of 1.5 mm spacing.
    fn ball() -> (Vec<[f32; 3]>, f32) {
        let (r, s) = (0.02f32, 0.0015f32);
        let n = (r / s).ceil() as i32;
        let mut pts = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                for k in -n..=n {
                    let p = [i as f32 * s, j as f32 * s, k as f32 * s];
                    if (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() < r {
                        pts.push(p);
                    }
                }
            }
        }
        (pts, s * s * s)
    }

    #[test]
    fn a_ball_meshes_to_a_closed_sphere_of_its_radius_with_outward_normals() {
        let (pts, vol) = ball();
        let mut mesh = Mesh::default();
        SurfaceBuilder::default()
            .build(&pts, vol, &SurfaceParams::default(), &mut mesh)
            .unwrap();
        assert!(mesh.triangles.len() > 1000);
        // The ball of equal volume: the lattice's volume over its points.
        let radius = (pts.len() as f32 * vol * 3.0 / (4.0 * std::f32::consts::PI)).cbrt();
        for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            assert!(
                (r - radius).abs() < 0.001,
                "vertex at {r} m, ball {radius} m"
            );
            let radial = [p[0] / r, p[1] / r, p[2] / r];
            let cos = radial[0] * n[0] + radial[1] * n[1] + radial[2] * n[2];
            assert!(cos > 0.9, "normal {n:?} at {p:?}");
        }
        // Closed: every edge is shared by exactly two triangles.
        let mut edges: HashMap<(u32, u32), usize> = HashMap::new();
        for t in &mesh.triangles {
            for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        assert!(edges.values().all(|&c| c == 2));
    }

    #[test]
    fn an_empty_cloud_is_an_empty_mesh_and_bad_params_are_refused() {
        let mut mesh = Mesh::default();
        let mut b = SurfaceBuilder::default();
        b.build(&[], 1e-9, &SurfaceParams::default(), &mut mesh)
            .unwrap();
        assert!(mesh.triangles.is_empty());
        let bad = SurfaceParams {
            iso: 1.5,
            ..SurfaceParams::default()
        };
        let e = b
            .build(&[[0.0; 3]], 1e-9, &bad, &mut mesh)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`iso`"), "{e}");
    }
}
