//! Singular value decomposition of 3×3 matrices, f32, fixed work per call.
//!
//! The method of McAdams et al. ("Computing the SVD of 3×3 matrices with minimal branching",
//! 2011), the one Taichi's `ti.svd` and so PlasticineLab use: cyclic Jacobi on `FᵀF` gives `V`,
//! then Givens QR of `F V` gives `U` and the singular values. `U` and `V` are rotations
//! (determinant +1); when `det F < 0` the last singular value is negative, which is what the
//! fixed-corotated model wants (`R = U Vᵀ` stays a rotation).

use crate::lanes::{self, L, LANES};

/// A 3×3 matrix, row-major.
pub type Mat3 = [[f32; 3]; 3];

/// Most Jacobi sweeps; four converge to f32 precision for any matrix this solver meets.
const SWEEPS: usize = 4;

/// `F = U · diag(sigma) · Vᵀ` with `U`, `V` rotations and `sigma` sorted by decreasing magnitude
/// (`sigma[2]` carries the sign of `det F`).
#[derive(Clone, Copy, Debug)]
pub struct Svd3 {
    /// Left rotation.
    pub u: Mat3,
    /// Singular values.
    pub sigma: [f32; 3],
    /// Right rotation.
    pub v: Mat3,
}

/// Singular value decomposition of `f` (the lane algorithm on one matrix).
#[inline]
pub fn svd3(f: &Mat3) -> Svd3 {
    let mut fl = [[L::splat(0.0); 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            fl[i][j] = L::splat(f[i][j]);
        }
    }
    let r = svd3_lanes(&fl);
    Svd3 {
        u: r.u.map(|row| row.map(|x| x.0[0])),
        sigma: r.sigma.map(|x| x.0[0]),
        v: r.v.map(|row| row.map(|x| x.0[0])),
    }
}

/// The identity matrix.
#[inline(always)]
pub fn identity() -> Mat3 {
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
}

/// `F = U · diag(sigma) · Vᵀ` for eight matrices at once; the same algorithm as [`svd3`],
/// branch-free across lanes.
#[derive(Clone, Copy, Debug)]
pub struct Svd3Lanes {
    /// Left rotations.
    pub u: lanes::M3,
    /// Singular values.
    pub sigma: [L; 3],
    /// Right rotations.
    pub v: lanes::M3,
}

#[inline(always)]
fn jacobi_rotate_lanes(s: &mut lanes::M3, v: &mut lanes::M3, p: usize, q: usize) {
    let spq = s[p][q];
    let tiny = spq.abs().le(L::splat(1e-30));
    let safe = tiny.select(L::splat(1.0), spq);
    let theta = (s[q][q] - s[p][p]) / (safe + safe);
    let one = L::splat(1.0);
    let t = tiny.select(
        L::splat(0.0),
        one.with_sign_of(theta) / (theta.abs() + (theta * theta + one).sqrt()),
    );
    let c = one / (t * t + one).sqrt();
    let sn = t * c;
    let k = 3 - p - q;
    let spk = s[p][k];
    let sqk = s[q][k];
    s[p][p] = s[p][p] - t * spq;
    s[q][q] = s[q][q] + t * spq;
    s[p][q] = L::splat(0.0);
    s[q][p] = L::splat(0.0);
    let npk = c * spk - sn * sqk;
    let nqk = sn * spk + c * sqk;
    s[p][k] = npk;
    s[k][p] = npk;
    s[q][k] = nqk;
    s[k][q] = nqk;
    for row in v.iter_mut() {
        let vp = row[p];
        let vq = row[q];
        row[p] = c * vp - sn * vq;
        row[q] = sn * vp + c * vq;
    }
}

#[inline(always)]
fn sort_columns_lanes(b: &mut lanes::M3, v: &mut lanes::M3, n: &mut [L; 3], i: usize, j: usize) {
    let swap = n[i].lt(n[j]);
    for r in 0..3 {
        let (bi, bj) = (b[r][i], b[r][j]);
        b[r][i] = swap.select(-bj, bi);
        b[r][j] = swap.select(bi, bj);
        let (vi, vj) = (v[r][i], v[r][j]);
        v[r][i] = swap.select(-vj, vi);
        v[r][j] = swap.select(vi, vj);
    }
    let (ni, nj) = (n[i], n[j]);
    n[i] = swap.select(nj, ni);
    n[j] = swap.select(ni, nj);
}

#[inline(always)]
fn givens_qr_lanes(b: &mut lanes::M3, u: &mut lanes::M3, i: usize, j: usize, col: usize) {
    let a = b[i][col];
    let bb = b[j][col];
    let r = (a * a + bb * bb).sqrt();
    let tiny = r.le(L::splat(1e-30));
    let safe = tiny.select(L::splat(1.0), r);
    let c = tiny.select(L::splat(1.0), a / safe);
    let s = tiny.select(L::splat(0.0), bb / safe);
    for k in 0..3 {
        let bi = b[i][k];
        let bj = b[j][k];
        b[i][k] = c * bi + s * bj;
        b[j][k] = c * bj - s * bi;
        let ui = u[k][i];
        let uj = u[k][j];
        u[k][i] = c * ui + s * uj;
        u[k][j] = c * uj - s * ui;
    }
}

/// Singular value decomposition of eight matrices.
#[inline(always)]
pub fn svd3_lanes(f: &lanes::M3) -> Svd3Lanes {
    let mut s = [[L::splat(0.0); 3]; 3];
    for i in 0..3 {
        for j in i..3 {
            let d = f[0][i] * f[0][j] + f[1][i] * f[1][j] + f[2][i] * f[2][j];
            s[i][j] = d;
            s[j][i] = d;
        }
    }
    let mut v = lanes::identity();
    for _ in 0..SWEEPS {
        // Stop once every lane is diagonal to well below f32 precision; a slightly deformed
        // material (most of it) needs one or two sweeps instead of four.
        let off = s[0][1] * s[0][1] + s[0][2] * s[0][2] + s[1][2] * s[1][2];
        let diag = s[0][0] * s[0][0] + s[1][1] * s[1][1] + s[2][2] * s[2][2];
        if (0..LANES).all(|l| off.0[l] <= 1e-14 * diag.0[l]) {
            break;
        }
        jacobi_rotate_lanes(&mut s, &mut v, 0, 1);
        jacobi_rotate_lanes(&mut s, &mut v, 0, 2);
        jacobi_rotate_lanes(&mut s, &mut v, 1, 2);
    }
    let mut b = lanes::mul(f, &v);
    let norm2 = |b: &lanes::M3, c: usize| b[0][c] * b[0][c] + b[1][c] * b[1][c] + b[2][c] * b[2][c];
    let mut n = [norm2(&b, 0), norm2(&b, 1), norm2(&b, 2)];
    sort_columns_lanes(&mut b, &mut v, &mut n, 0, 1);
    sort_columns_lanes(&mut b, &mut v, &mut n, 0, 2);
    sort_columns_lanes(&mut b, &mut v, &mut n, 1, 2);
    let mut u = lanes::identity();
    givens_qr_lanes(&mut b, &mut u, 0, 1, 0);
    givens_qr_lanes(&mut b, &mut u, 0, 2, 0);
    givens_qr_lanes(&mut b, &mut u, 1, 2, 1);
    Svd3Lanes {
        u,
        sigma: [b[0][0], b[1][1], b[2][2]],
        v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// `a · bᵀ`.
    fn mul_transpose(a: &Mat3, b: &Mat3) -> Mat3 {
        let mut r = [[0.0f32; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = a[i][0] * b[j][0] + a[i][1] * b[j][1] + a[i][2] * b[j][2];
            }
        }
        r
    }

    /// Determinant.
    fn det(a: &Mat3) -> f32 {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    }

    fn reconstruct(s: &Svd3) -> Mat3 {
        let mut us = s.u;
        for row in us.iter_mut() {
            for (c, x) in row.iter_mut().enumerate() {
                *x *= s.sigma[c];
            }
        }
        mul_transpose(&us, &s.v)
    }

    fn check(f: &Mat3) {
        let s = svd3(f);
        let r = reconstruct(&s);
        let scale = f
            .iter()
            .flatten()
            .fold(0.0f32, |m, x| m.max(x.abs()))
            .max(1e-6);
        for i in 0..3 {
            for j in 0..3 {
                assert!((r[i][j] - f[i][j]).abs() < 2e-5 * scale, "{f:?} -> {r:?}");
            }
        }
        for m in [&s.u, &s.v] {
            let g = mul_transpose(m, m);
            for i in 0..3 {
                for j in 0..3 {
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!((g[i][j] - want).abs() < 2e-5, "not orthogonal: {m:?}");
                }
            }
            assert!((det(m) - 1.0).abs() < 1e-4, "not a rotation: {m:?}");
        }
        assert!(s.sigma[0] >= s.sigma[1] - 1e-6 && s.sigma[1] >= s.sigma[2].abs() - 1e-6);
        // Singular values against nalgebra's independent implementation.
        let m = nalgebra::Matrix3::from_fn(|i, j| f[i][j] as f64);
        let mut want: Vec<f64> = m
            .svd(false, false)
            .singular_values
            .iter()
            .copied()
            .collect();
        want.sort_by(|a, b| b.partial_cmp(a).unwrap());
        for k in 0..3 {
            assert!(
                (s.sigma[k].abs() as f64 - want[k]).abs() < 2e-5 * want[0].max(1e-6),
                "sigma {:?} vs {want:?}",
                s.sigma
            );
        }
        assert_eq!(s.sigma[2] < 0.0, det(f) < 0.0 && det(f).abs() > 1e-9);
    }

    #[test]
    fn random_deformation_gradients() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20_000 {
            let mut f = identity();
            let amp = [0.01f32, 0.3, 1.0][rng.random_range(0..3)];
            for row in f.iter_mut() {
                for x in row.iter_mut() {
                    *x += rng.random_range(-amp..amp);
                }
            }
            check(&f);
        }
    }

    #[test]
    fn lanes_are_independent() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for _ in 0..2_000 {
            let mats: Vec<Mat3> = (0..crate::lanes::LANES)
                .map(|i| {
                    let mut f = identity();
                    let amp = [0.01f32, 0.3, 1.0][i % 3];
                    for row in f.iter_mut() {
                        for x in row.iter_mut() {
                            *x += rng.random_range(-amp..amp);
                        }
                    }
                    if i == 7 {
                        f = [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
                    }
                    f
                })
                .collect();
            let mut fl = [[L::splat(0.0); 3]; 3];
            for (l, m) in mats.iter().enumerate() {
                for i in 0..3 {
                    for j in 0..3 {
                        fl[i][j].0[l] = m[i][j];
                    }
                }
            }
            let got = svd3_lanes(&fl);
            for (l, m) in mats.iter().enumerate() {
                let want = svd3(m);
                // Lanes may take more sweeps than one alone (they stop together), so they
                // agree to f32 precision, not bitwise.
                let lane = Svd3 {
                    u: got.u.map(|row| row.map(|x| x.0[l])),
                    sigma: got.sigma.map(|x| x.0[l]),
                    v: got.v.map(|row| row.map(|x| x.0[l])),
                };
                let r = reconstruct(&lane);
                for i in 0..3 {
                    assert!((lane.sigma[i] - want.sigma[i]).abs() < 1e-5);
                    for j in 0..3 {
                        assert!((r[i][j] - m[i][j]).abs() < 2e-5);
                    }
                }
            }
        }
    }

    #[test]
    fn special_matrices() {
        check(&identity());
        check(&[[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]]);
        check(&[[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]); // a reflection
        check(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]); // rank 2
        check(&[[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [1.0, 1.0, 1.0]]); // rank 2, dense
        check(&[[0.05, 0.0, 0.0], [0.0, 1.5, 0.0], [0.0, 0.0, 1.0]]);
        check(&[[0.0; 3]; 3]);
    }
}
