//! The solver's per-particle and per-node kernels: the APIC gather, the constitutive update
//! and scatter of a particle, B-spline weights, the collider response of a node, and running
//! them on the widest SIMD lanes the processor has.

use super::{Collider, GridSpec, Particle, StepConstants, SyncPtr};
use crate::lanes::{self, L, LANES};
use crate::svd::{svd3_lanes, Mat3};

/// Particles per grid-to-particle task.
pub(super) const G2P_CHUNK: usize = 512;

/// The APIC gather of one particle: new velocity and affine field from the grid, then its move.
#[inline(always)]
pub(super) fn gather_particle(
    p: &mut Particle,
    b: &[i32; 3],
    grid: &[[f32; 4]],
    spec: &GridSpec,
    k: &StepConstants,
) {
    let n = spec.cells;
    let (lo, hi) = spec.particle_bounds();
    let mut fx = [0.0f32; 3];
    let mut w = [[0.0f32; 3]; 3];
    for a in 0..3 {
        fx[a] = (p.x[a] - spec.lower[a]) * k.inv_dx - b[a] as f32;
        w[a] = weights(fx[a]);
    }
    // Accumulated as 4-wide columns (x, y, z, unused) so each node is a few vector
    // operations: v = Σ w g, B[:, c] = Σ w g d_c.
    let mut v4 = [0.0f32; 4];
    let mut b4 = [[0.0f32; 4]; 3];
    let (bi, bj, bk) = (b[0] as usize, b[1] as usize, b[2] as usize);
    for oi in 0..3 {
        let di = oi as f32 - fx[0];
        for oj in 0..3 {
            let dj = oj as f32 - fx[1];
            let wij = w[0][oi] * w[1][oj];
            let row = ((bi + oi) * n + bj + oj) * n + bk;
            for ok in 0..3 {
                let dk = ok as f32 - fx[2];
                let g = grid[row + ok];
                let wt = wij * w[2][ok];
                let d = [di, dj, dk];
                for a in 0..4 {
                    let wg = wt * g[a];
                    v4[a] += wg;
                    for (c, col) in b4.iter_mut().enumerate() {
                        col[a] += wg * d[c];
                    }
                }
            }
        }
    }
    let scale = 4.0 * k.inv_dx;
    let v = [v4[0], v4[1], v4[2]];
    let mut bmat = [[0.0f32; 3]; 3];
    for a in 0..3 {
        for c in 0..3 {
            bmat[a][c] = b4[c][a] * scale;
        }
    }
    p.v = v;
    p.c = bmat;
    for a in 0..3 {
        p.x[a] = (p.x[a] + k.dt * v[a]).clamp(lo[a], hi[a]);
    }
}

/// Quadratic B-spline weights of the three nodes from the base cell, `fx` in [0.5, 1.5).
#[inline(always)]
pub(super) fn weights(fx: f32) -> [f32; 3] {
    let a = 1.5 - fx;
    let b = fx - 1.0;
    let c = fx - 0.5;
    [0.5 * a * a, 0.75 - b * b, 0.5 * c * c]
}

/// Plasticity and stress of up to [`LANES`] particles at once, then their APIC scatter in order.
///
/// # Safety
/// `particles` and `grid` (`n³` nodes) must be valid, the particles' base cells must satisfy
/// `b + 2 < n` on every axis, and no other thread may access these particles or their nodes.
#[inline(always)]
pub(super) unsafe fn scatter_chunk(
    chunk: &[u32],
    particles: SyncPtr<Particle>,
    base: &[[i32; 3]],
    lower: [f32; 3],
    n: usize,
    grid: SyncPtr<[f32; 4]>,
    k: &StepConstants,
) {
    // Unused lanes hold an undeformed particle at rest, which is harmless to compute.
    let mut c = [[L::splat(0.0); 3]; 3];
    let mut f = lanes::identity();
    for (l, &pi) in chunk.iter().enumerate() {
        let p = &*particles.get().add(pi as usize);
        for i in 0..3 {
            for j in 0..3 {
                c[i][j].0[l] = p.c[i][j];
                f[i][j].0[l] = p.f[i][j];
            }
        }
    }
    let (f_new, affine) = constitutive(&c, &f, k);
    for (l, &pi) in chunk.iter().enumerate() {
        let p = &mut *particles.get().add(pi as usize);
        let mut a = [[0.0f32; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                p.f[i][j] = f_new[i][j].0[l];
                a[i][j] = affine[i][j].0[l];
            }
        }
        scatter_particle(p, &a, base[pi as usize], lower, n, grid.get(), k);
    }
}

/// Runs `work`, compiled for AVX2 where `wide`: each eight-lane operation is then one
/// instruction instead of two SSE ones. `work` must be `#[inline(always)]` so that it is compiled
/// into [`run_avx2`]. Rust never fuses a multiply and an add on its own, so the results are
/// bitwise those of the portable code.
#[inline(always)]
pub(super) fn with_lanes(wide: bool, work: impl FnOnce()) {
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: `wide` is only set where `has_wide_lanes` found AVX2 and FMA.
        return unsafe { run_avx2(work) };
    }
    let _ = wide;
    work()
}

/// `work`, inlined into a function compiled with AVX2 and FMA.
///
/// # Safety
/// Only on a CPU with AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn run_avx2(work: impl FnOnce()) {
    work()
}

/// Whether this CPU runs [`run_avx2`].
pub(super) fn has_wide_lanes() -> bool {
    robocraft_geom::cpu::has_avx2_fma()
}

/// `F ← (I + dt C) F`, the von Mises return mapping on the log strain, and the APIC affine
/// momentum `−dt V₀ (4/dx²) τ + m C` with `τ` the fixed-corotated Kirchhoff stress.
#[inline(always)]
pub(super) fn constitutive(
    c: &lanes::M3,
    f: &lanes::M3,
    k: &StepConstants,
) -> (lanes::M3, lanes::M3) {
    let dt = L::splat(k.dt);
    let mut step = *c;
    for (i, row) in step.iter_mut().enumerate() {
        for e in row.iter_mut() {
            *e = *e * dt;
        }
        row[i] = row[i] + L::splat(1.0);
    }
    let f_trial = lanes::mul(&step, f);
    let svd = svd3_lanes(&f_trial);
    let min_sigma = L::splat(k.min_sigma);
    let sig = svd.sigma.map(|s| s.max(min_sigma));
    let mut eps = [L::splat(0.0); 3];
    for a in 0..3 {
        for l in 0..LANES {
            eps[a].0[l] = sig[a].0[l].ln();
        }
    }
    let mean = (eps[0] + eps[1] + eps[2]) * L::splat(1.0 / 3.0);
    let dev = eps.map(|e| e - mean);
    let dev_norm = (dev[0] * dev[0] + dev[1] * dev[1] + dev[2] * dev[2] + L::splat(1e-8)).sqrt();
    let delta_gamma = dev_norm - L::splat(k.yield_strain);
    let yielding = L::splat(0.0).lt(delta_gamma);
    let scale = delta_gamma / dev_norm;
    let mut e = [L::splat(1.0); 3];
    for a in 0..3 {
        let projected = eps[a] - scale * dev[a];
        for l in 0..LANES {
            if yielding.get(l) {
                e[a].0[l] = projected.0[l].exp();
            }
        }
    }
    let mut us = svd.u;
    for row in us.iter_mut() {
        for (col, x) in row.iter_mut().enumerate() {
            *x = *x * e[col];
        }
    }
    let f_plastic = lanes::mul_transpose(&us, &svd.v);
    let mut f_new = f_trial;
    for i in 0..3 {
        for j in 0..3 {
            f_new[i][j] = yielding.select(f_plastic[i][j], f_trial[i][j]);
        }
    }
    let j = lanes::det(&f_new);
    let r = lanes::mul_transpose(&svd.u, &svd.v);
    let mut diff = f_new;
    for i in 0..3 {
        for jj in 0..3 {
            diff[i][jj] = diff[i][jj] - r[i][jj];
        }
    }
    let stress = lanes::mul_transpose(&diff, &f_new);
    let two_mu = L::splat(2.0 * k.mu);
    let vol_term = L::splat(k.lambda) * j * (j - L::splat(1.0));
    let stress_scale = L::splat(k.stress_scale);
    let mass = L::splat(k.particle_mass);
    let mut affine = [[L::splat(0.0); 3]; 3];
    for i in 0..3 {
        for jj in 0..3 {
            let mut tau = two_mu * stress[i][jj];
            if i == jj {
                tau = tau + vol_term;
            }
            affine[i][jj] = stress_scale * tau + mass * c[i][jj];
        }
    }
    (f_new, affine)
}

/// The APIC scatter of one particle with its affine momentum matrix.
///
/// # Safety
/// `grid` must point at `n³` nodes, `b` must be a base cell with `b + 2 < n` on every axis, and
/// no other thread may access the 27 nodes from `b` during the call.
#[inline(always)]
pub(super) unsafe fn scatter_particle(
    p: &Particle,
    affine: &Mat3,
    b: [i32; 3],
    lower: [f32; 3],
    n: usize,
    grid: *mut [f32; 4],
    k: &StepConstants,
) {
    let mut fx = [0.0f32; 3];
    let mut w = [[0.0f32; 3]; 3];
    for a in 0..3 {
        fx[a] = (p.x[a] - lower[a]) * k.inv_dx - b[a] as f32;
        w[a] = weights(fx[a]);
    }
    let m = k.particle_mass;
    // Contribution to node (o − fx)·dx away: w · (m v + A (o − fx) dx), with the mass as a
    // fourth component so each node update is one 4-wide operation.
    let mut origin = [0.0f32, 0.0, 0.0, m];
    for a in 0..3 {
        origin[a] = m * p.v[a]
            - k.dx * (affine[a][0] * fx[0] + affine[a][1] * fx[1] + affine[a][2] * fx[2]);
    }
    let col = |c: usize| {
        [
            affine[0][c] * k.dx,
            affine[1][c] * k.dx,
            affine[2][c] * k.dx,
            0.0,
        ]
    };
    let (ax, ay, az) = (col(0), col(1), col(2));
    let (bi, bj, bk) = (b[0] as usize, b[1] as usize, b[2] as usize);
    for oi in 0..3 {
        let mut at_i = [0.0f32; 4];
        for a in 0..4 {
            at_i[a] = origin[a] + oi as f32 * ax[a];
        }
        for oj in 0..3 {
            let wij = w[0][oi] * w[1][oj];
            let row = ((bi + oi) * n + bj + oj) * n + bk;
            let mut at_j = [0.0f32; 4];
            for a in 0..4 {
                at_j[a] = at_i[a] + oj as f32 * ay[a];
            }
            for ok in 0..3 {
                let wt = wij * w[2][ok];
                let node = &mut *grid.add(row + ok);
                for a in 0..4 {
                    node[a] += wt * (at_j[a] + ok as f32 * az[a]);
                }
            }
        }
    }
}

/// PlasticineLab's soft collision of a grid velocity with a moving rigid collider.
#[inline(always)]
pub(super) fn collide(c: &Collider, x: &[f32; 3], v: [f32; 3], softness: f32) -> [f32; 3] {
    let p = nalgebra::Vector3::from(*x);
    let (dist, normal) = c.shape.distance_and_gradient(&p);
    let influence = (-dist * softness).exp().min(1.0);
    if !((softness > 0.0 && influence > 0.1) || dist <= 0.0) {
        return v;
    }
    let rel = [
        v[0] - c.velocity[0],
        v[1] - c.velocity[1],
        v[2] - c.velocity[2],
    ];
    let nc = rel[0] * normal[0] + rel[1] * normal[1] + rel[2] * normal[2];
    // Remove the approaching normal component; Coulomb friction on what is left.
    let approach = nc.min(0.0);
    let mut tangential = [
        rel[0] - approach * normal[0],
        rel[1] - approach * normal[1],
        rel[2] - approach * normal[2],
    ];
    let t_norm = (tangential[0] * tangential[0]
        + tangential[1] * tangential[1]
        + tangential[2] * tangential[2])
        .sqrt();
    if nc < 0.0 && t_norm > 1e-30 {
        let s = (t_norm + nc * c.friction).max(0.0) / t_norm;
        for t in tangential.iter_mut() {
            *t *= s;
        }
    }
    let keep = 1.0 - influence;
    [
        c.velocity[0] + rel[0] * keep + tangential[0] * influence,
        c.velocity[1] + rel[1] * keep + tangential[1] * influence,
        c.velocity[2] + rel[2] * keep + tangential[2] * influence,
    ]
}
