//! The number type the acrobot dynamics are written over.
//! Env layer: imports only ground (`rng`, `io`, `check`) and the rest of `env`.
//!
//! The dynamics are written once, generic over [`Lane`], and run either on one `f64` (the
//! scalar environment the learning algorithms step) or on `f64x4`/`f64x8` (several environments
//! in the SIMD lanes of one register, the batched environment that evaluation and gate-data
//! generation use). The two agree to rounding: they differ only in the `sin_cos` routine
//! (the platform's libm for `f64`, a vectorised polynomial for the SIMD types).

use std::ops::{Add, Div, Mul, Neg, Sub};
use wide::{f64x4, f64x8};

/// A scalar or a SIMD vector of `f64`.
pub trait Lane:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    fn splat(x: f64) -> Self;
    fn sin_cos(self) -> (Self, Self);
    fn min(self, other: Self) -> Self;
    fn max(self, other: Self) -> Self;
}

impl Lane for f64 {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        f64::min(self, other)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        f64::max(self, other)
    }
}

impl Lane for f64x4 {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        f64x4::splat(x)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        f64x4::sin_cos(self)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        f64x4::min(self, other)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        f64x4::max(self, other)
    }
}

impl Lane for f64x8 {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        f64x8::splat(x)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        f64x8::sin_cos(self)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        f64x8::min(self, other)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        f64x8::max(self, other)
    }
}
