//! The alternative surface: a Poisson indicator function (Kazhdan, Bolitho and Hoppe 2006) of
//! the object's and fingers' oriented points, on a regular grid, solved by conjugate gradients.

use robocraft_geom::ops::estimate_normals;
use robocraft_geom::Points;

use crate::error::{PerceptionError, Result};
use crate::pipeline::Occupancy;

/// Parameters of the Poisson surface.
#[derive(Clone, Debug, PartialEq)]
pub struct PoissonParams {
    /// Grid cell, m (2 mm: Open3D's depth 8 over a 0.5 m cube is the same resolution).
    pub voxel: f32,
    /// Neighbours of the PCA normals.
    pub normal_neighbors: usize,
    /// Space kept around the points, m.
    pub padding: f32,
    /// Most conjugate-gradient iterations.
    pub max_iterations: usize,
    /// Stop when the residual falls below this fraction of the right-hand side.
    pub tolerance: f64,
}

impl Default for PoissonParams {
    fn default() -> Self {
        PoissonParams {
            voxel: 0.002,
            normal_neighbors: 30,
            padding: 0.01,
            max_iterations: 400,
            tolerance: 1e-4,
        }
    }
}

/// Oriented points: PCA normals turned toward the camera each point was seen from, which is
/// the outside of a surface a depth camera sees.
pub fn oriented_normals(
    points: &Points,
    eyes: &[[f32; 3]],
    params: &PoissonParams,
) -> Result<Vec<[f32; 3]>> {
    let mut normals = estimate_normals(points, params.normal_neighbors)?;
    for ((n, p), e) in normals.iter_mut().zip(points.iter()).zip(eyes) {
        let to_eye = [e[0] - p[0], e[1] - p[1], e[2] - p[2]];
        if n[0] * to_eye[0] + n[1] * to_eye[1] + n[2] * to_eye[2] < 0.0 {
            *n = n.map(|x| -x);
        }
    }
    Ok(normals)
}

/// The indicator's inside region as an occupancy (voxel centres = grid nodes), cut at the table.
pub fn poisson_occupancy(
    points: &Points,
    normals: &[[f32; 3]],
    params: &PoissonParams,
) -> Result<Occupancy> {
    let (lo, hi) = points
        .bounds()
        .ok_or_else(|| PerceptionError::stage("Poisson surface", "no point"))?;
    let h = params.voxel;
    let pad = params.padding;
    let lo = [lo[0] - pad, lo[1] - pad, lo[2] - pad];
    let dims = [0, 1, 2].map(|a| ((hi[a] + pad - lo[a]) / h).ceil() as usize + 1);
    let [nx, ny, nz] = dims;
    let n = nx * ny * nz;
    let idx = |i: usize, j: usize, k: usize| (k * ny + j) * nx + i;
    // The vector field: inward normals (the indicator rises inward) splatted trilinearly.
    let mut field = vec![[0.0f64; 3]; n];
    let cell_of = |p: &[f32; 3]| {
        let f = [0, 1, 2].map(|a| ((p[a] - lo[a]) / h) as f64);
        // Points lie inside the padded grid, so the floors are non-negative.
        let c = f.map(|x| x.floor() as usize);
        (
            c,
            [f[0] - c[0] as f64, f[1] - c[1] as f64, f[2] - c[2] as f64],
        )
    };
    for (p, nrm) in points.iter().zip(normals) {
        let (c, t) = cell_of(p);
        if c[0] + 1 >= nx || c[1] + 1 >= ny || c[2] + 1 >= nz {
            continue;
        }
        for corner in 0..8 {
            let d = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
            let w: f64 = (0..3)
                .map(|a| if d[a] == 1 { t[a] } else { 1.0 - t[a] })
                .product();
            let f = &mut field[idx(c[0] + d[0], c[1] + d[1], c[2] + d[2])];
            for a in 0..3 {
                f[a] -= w * nrm[a] as f64;
            }
        }
    }
    // Right-hand side: the field's divergence (central differences), for −Δχ = −∇·V.
    let mut b = vec![0.0f64; n];
    for k in 1..nz - 1 {
        for j in 1..ny - 1 {
            for i in 1..nx - 1 {
                let div = (field[idx(i + 1, j, k)][0] - field[idx(i - 1, j, k)][0]
                    + field[idx(i, j + 1, k)][1]
                    - field[idx(i, j - 1, k)][1]
                    + field[idx(i, j, k + 1)][2]
                    - field[idx(i, j, k - 1)][2])
                    / 2.0;
                b[idx(i, j, k)] = -div;
            }
        }
    }
    // −Δ with χ = 0 on the border, in grid units: (Aχ)_c = 6χ_c − Σ neighbours.
    let apply = |x: &[f64], y: &mut [f64]| {
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let c = idx(i, j, k);
                    if i == 0 || j == 0 || k == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1 {
                        y[c] = x[c];
                        continue;
                    }
                    let inner = |ii: usize, jj: usize, kk: usize| {
                        if ii == 0
                            || jj == 0
                            || kk == 0
                            || ii == nx - 1
                            || jj == ny - 1
                            || kk == nz - 1
                        {
                            0.0
                        } else {
                            x[idx(ii, jj, kk)]
                        }
                    };
                    y[c] = 6.0 * x[c]
                        - inner(i - 1, j, k)
                        - inner(i + 1, j, k)
                        - inner(i, j - 1, k)
                        - inner(i, j + 1, k)
                        - inner(i, j, k - 1)
                        - inner(i, j, k + 1);
                }
            }
        }
    };
    let chi = conjugate_gradient(&apply, &b, params.max_iterations, params.tolerance);
    // The iso-value: the indicator's mean at the points.
    let sample = |p: &[f32; 3]| {
        let (c, t) = cell_of(p);
        if c[0] + 1 >= nx || c[1] + 1 >= ny || c[2] + 1 >= nz {
            return 0.0;
        }
        let mut v = 0.0;
        for corner in 0..8 {
            let d = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
            let w: f64 = (0..3)
                .map(|a| if d[a] == 1 { t[a] } else { 1.0 - t[a] })
                .product();
            v += w * chi[idx(c[0] + d[0], c[1] + d[1], c[2] + d[2])];
        }
        v
    };
    let iso = points.iter().map(sample).sum::<f64>() / points.len() as f64;
    // Voxels centred on the grid nodes, above the table only.
    let occ_lo = [lo[0] - h / 2.0, lo[1] - h / 2.0, lo[2] - h / 2.0];
    let mut occ = Occupancy {
        lo: occ_lo,
        voxel: h,
        dims,
        inside: vec![false; n],
    };
    for k in 0..nz {
        let z = lo[2] + k as f32 * h;
        for j in 0..ny {
            for i in 0..nx {
                occ.inside[idx(i, j, k)] = z >= 0.0 && chi[idx(i, j, k)] > iso;
            }
        }
    }
    if occ.count() == 0 {
        return Err(PerceptionError::stage(
            "Poisson surface",
            "the indicator function encloses no volume above the table",
        ));
    }
    Ok(occ)
}

/// Solves `A x = b` for a symmetric positive-definite `A` given as a product.
fn conjugate_gradient(
    apply: &dyn Fn(&[f64], &mut [f64]),
    b: &[f64],
    max_iterations: usize,
    tolerance: f64,
) -> Vec<f64> {
    let n = b.len();
    let mut x = vec![0.0; n];
    let mut r = b.to_vec();
    let mut p = r.clone();
    let mut ap = vec![0.0; n];
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let b_norm = dot(b, b).sqrt().max(1e-300);
    let mut rr = dot(&r, &r);
    for _ in 0..max_iterations {
        if rr.sqrt() <= tolerance * b_norm {
            break;
        }
        apply(&p, &mut ap);
        let alpha = rr / dot(&p, &ap);
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * ap[i];
        }
        let rr_new = dot(&r, &r);
        let beta = rr_new / rr;
        for i in 0..n {
            p[i] = r[i] + beta * p[i];
        }
        rr = rr_new;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_on_a_sphere_enclose_its_ball() {
        // 4,000 points on a 2 cm sphere centred 3 cm above the table, seen from far above.
        let r = 0.02f32;
        let c = [0.0f32, 0.0, 0.03];
        let n = 4000;
        let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
        let pts: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
                let rho = (1.0 - z * z).sqrt();
                let a = golden * i as f32;
                [
                    c[0] + r * rho * a.cos(),
                    c[1] + r * rho * a.sin(),
                    c[2] + r * z,
                ]
            })
            .collect();
        let points = Points::new(pts.clone());
        // Each point seen from a camera 1 m out along its own radius.
        let eyes: Vec<[f32; 3]> = pts
            .iter()
            .map(|p| [0, 1, 2].map(|a| c[a] + (p[a] - c[a]) / r))
            .collect();
        let params = PoissonParams::default();
        let normals = oriented_normals(&points, &eyes, &params).unwrap();
        let occ = poisson_occupancy(&points, &normals, &params).unwrap();
        let volume = occ.count() as f32 * params.voxel.powi(3);
        let ball = 4.0 / 3.0 * std::f32::consts::PI * r.powi(3);
        assert!((volume / ball - 1.0).abs() < 0.1, "{volume} vs {ball}");
        // Inside means inside: every occupied voxel centre lies within the sphere (one voxel).
        for p in occ.centers() {
            let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
            assert!(d < r + params.voxel, "{p:?} at {d}");
        }
    }
}
