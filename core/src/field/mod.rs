//! Neural fields: TeCH's Ψ_g (SDF) and Ψ_c (albedo) networks, a multiresolution hash-grid encoding followed by a
//! small MLP, optimised with Adam.
//!
//! The graph is fixed, so every gradient is written by hand and checked against finite differences in f64 (the CPU
//! kernels are generic over [`Real`] for exactly that). Two backends compute the same thing: the CPU reference
//! (rayon, deterministic for any thread count) and wgpu ([`gpu`], WGSL in `shaders/`).
//!
//! Points live in the unit cube (TeCH's "normalized unit space"). A point outside it is clamped onto the cube (its
//! position gradient is zero along the clamped axes); a point with a NaN or infinite coordinate is masked: it
//! encodes to zeros and contributes no gradient. Adam ignores non-finite gradient entries, so parameters stay finite.

pub mod adam;
pub mod gpu;
pub mod hash_grid;
pub mod io;
pub mod mlp;
pub mod network;

pub use adam::{Adam, AdamConfig, ParamGroup};
pub use hash_grid::{GridLevel, HashGrid, HashGridConfig};
pub use mlp::{Activation, Mlp, MlpConfig};
pub use network::{Field, FieldConfig, FieldGrads, Tape};

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// The float type of the CPU kernels: f32 for work, f64 for the finite-difference gradient checks.
pub trait Real:
    Copy
    + Send
    + Sync
    + Default
    + Debug
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + 'static
{
    const ZERO: Self;
    const ONE: Self;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    fn from_u32(v: u32) -> Self;
    /// Truncation to an index; only used on non-negative values, where it equals floor (and avoids a libm call
    /// on x86-64 without SSE4.1).
    fn to_index(self) -> u32;
    fn floor(self) -> Self;
    fn exp(self) -> Self;
    fn exp_m1(self) -> Self;
    fn ln_1p(self) -> Self;
    fn abs(self) -> Self;
    fn is_finite(self) -> bool;
    fn max(self, other: Self) -> Self;
    fn min(self, other: Self) -> Self;
    fn sqrt(self) -> Self;
}

macro_rules! impl_real {
    ($t:ty) => {
        impl Real for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            #[inline(always)]
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn from_u32(v: u32) -> Self {
                v as $t
            }
            #[inline(always)]
            fn to_index(self) -> u32 {
                self as u32
            }
            #[inline(always)]
            fn floor(self) -> Self {
                <$t>::floor(self)
            }
            #[inline(always)]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            #[inline(always)]
            fn exp_m1(self) -> Self {
                <$t>::exp_m1(self)
            }
            #[inline(always)]
            fn ln_1p(self) -> Self {
                <$t>::ln_1p(self)
            }
            #[inline(always)]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline(always)]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            #[inline(always)]
            fn max(self, other: Self) -> Self {
                <$t>::max(self, other)
            }
            #[inline(always)]
            fn min(self, other: Self) -> Self {
                <$t>::min(self, other)
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
        }
    };
}
impl_real!(f32);
impl_real!(f64);

/// Points per work item of the CPU kernels. Fixed (not derived from the thread count) so that every partial sum,
/// and so every result, is the same whatever the number of threads.
pub const CPU_BLOCK: usize = 1024;
