//! Eight f32 lanes, for running per-particle math on eight particles at once.
//!
//! The SVD and the constitutive update are branch-free over lanes, so the compiler turns each
//! operation into vector instructions; that is where the solver's time goes.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// Number of particles processed together.
pub const LANES: usize = 8;

/// Eight f32 values.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct L(pub [f32; LANES]);

/// A lane mask: all bits set where true, as vector compares produce.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
pub struct M(pub [u32; LANES]);

impl L {
    /// All lanes `v`.
    #[inline(always)]
    pub fn splat(v: f32) -> L {
        L([v; LANES])
    }

    #[inline(always)]
    fn map(self, f: impl Fn(f32) -> f32) -> L {
        let mut r = [0.0; LANES];
        for i in 0..LANES {
            r[i] = f(self.0[i]);
        }
        L(r)
    }

    #[inline(always)]
    fn zip(self, o: L, f: impl Fn(f32, f32) -> f32) -> L {
        let mut r = [0.0; LANES];
        for i in 0..LANES {
            r[i] = f(self.0[i], o.0[i]);
        }
        L(r)
    }

    /// Square root.
    #[inline(always)]
    pub fn sqrt(self) -> L {
        self.map(f32::sqrt)
    }

    /// Absolute value.
    #[inline(always)]
    pub fn abs(self) -> L {
        self.map(f32::abs)
    }

    /// Lane-wise maximum.
    #[inline(always)]
    pub fn max(self, o: L) -> L {
        self.zip(o, |a, b| if a > b { a } else { b })
    }

    /// Lane-wise minimum.
    #[inline(always)]
    pub fn min(self, o: L) -> L {
        self.zip(o, |a, b| if a < b { a } else { b })
    }

    /// `self` with the sign of `s` (a zero `s` counts as positive).
    #[inline(always)]
    pub fn with_sign_of(self, s: L) -> L {
        // Copies the sign bit of `s`, except that −0 counts as positive.
        self.zip(s, |a, b| {
            let neg = if b < 0.0 { 0x8000_0000u32 } else { 0 };
            f32::from_bits((a.to_bits() & 0x7fff_ffff) | neg)
        })
    }

    /// `self < o`.
    #[inline(always)]
    pub fn lt(self, o: L) -> M {
        let mut r = [0u32; LANES];
        for i in 0..LANES {
            r[i] = if self.0[i] < o.0[i] { u32::MAX } else { 0 };
        }
        M(r)
    }

    /// `self <= o`.
    #[inline(always)]
    pub fn le(self, o: L) -> M {
        let mut r = [0u32; LANES];
        for i in 0..LANES {
            r[i] = if self.0[i] <= o.0[i] { u32::MAX } else { 0 };
        }
        M(r)
    }
}

impl M {
    /// `a` where the mask is set, `b` elsewhere.
    #[inline(always)]
    pub fn select(self, a: L, b: L) -> L {
        let mut r = [0.0; LANES];
        for i in 0..LANES {
            let m = self.0[i];
            r[i] = f32::from_bits((a.0[i].to_bits() & m) | (b.0[i].to_bits() & !m));
        }
        L(r)
    }

    /// Whether lane `i` is set.
    #[inline(always)]
    pub fn get(self, i: usize) -> bool {
        self.0[i] != 0
    }
}

macro_rules! binop {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for L {
            type Output = L;
            #[inline(always)]
            fn $f(self, o: L) -> L {
                let mut r = [0.0; LANES];
                for i in 0..LANES {
                    r[i] = self.0[i] $op o.0[i];
                }
                L(r)
            }
        }
    };
}
binop!(Add, add, +);
binop!(Sub, sub, -);
binop!(Mul, mul, *);
binop!(Div, div, /);

impl Neg for L {
    type Output = L;
    #[inline(always)]
    fn neg(self) -> L {
        self.map(|v| -v)
    }
}

/// A 3×3 matrix of lanes, row-major.
pub type M3 = [[L; 3]; 3];

/// The identity in every lane.
#[inline(always)]
pub fn identity() -> M3 {
    let (o, z) = (L::splat(1.0), L::splat(0.0));
    [[o, z, z], [z, o, z], [z, z, o]]
}

/// `a · b`.
#[inline(always)]
pub fn mul(a: &M3, b: &M3) -> M3 {
    let mut r = [[L::splat(0.0); 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    r
}

/// `a · bᵀ`.
#[inline(always)]
pub fn mul_transpose(a: &M3, b: &M3) -> M3 {
    let mut r = [[L::splat(0.0); 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = a[i][0] * b[j][0] + a[i][1] * b[j][1] + a[i][2] * b[j][2];
        }
    }
    r
}

/// Determinant.
#[inline(always)]
pub fn det(a: &M3) -> L {
    a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
}
