//! The CPU's vector units, chosen at run time.
//!
//! The binary is built for baseline x86-64 (SSE2), so that it runs on any
//! x86-64 machine. The kernels that run over every observation (evaluation,
//! elimination, back substitution, the matrix-free product, candidates) are
//! compiled a second time for x86-64-v3 (AVX2 and FMA: 4 f64 per register
//! instead of 2), and each call takes that twin when the CPU has the
//! features, as faer does through pulp. The two are the same source but
//! for the block products of the evaluation, the elimination and the
//! matrix-free product, which the twins compute with fused multiply-adds ([`MulAdd`]: a·b + c rounded once): a machine with
//! and a machine without AVX2 and FMA agree to the last few bits of each
//! product, not bit for bit (Rust never fuses on its own, so everything
//! else is the same bits). On one machine a solve is deterministic for a
//! given thread count either way.
//!
//! `LIEBA_SIMD=baseline` in the environment forces the baseline kernels
//! (to compare, or to rule the twins out).

use std::sync::OnceLock;

/// Whether the x86-64-v3 twins run on this machine (checked once).
#[inline]
pub(crate) fn v3() -> bool {
    static V3: OnceLock<bool> = OnceLock::new();
    *V3.get_or_init(|| {
        let forced_off = std::env::var("LIEBA_SIMD").is_ok_and(|v| v == "baseline");
        !forced_off && detect()
    })
}

#[cfg(target_arch = "x86_64")]
fn detect() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
fn detect() -> bool {
    false
}

/// The level the point kernels run at on this machine, for reports:
/// "x86-64-v3" (AVX2 and FMA) or "baseline".
pub fn level() -> &'static str {
    if v3() {
        "x86-64-v3"
    } else {
        "baseline"
    }
}

/// a·b + c in the elimination's block products: [`Fused`] (one rounding,
/// one instruction) in the x86-64-v3 twins, [`Separate`] (two roundings)
/// in the baseline kernels, where `f64::mul_add` would be a library call.
pub(crate) trait MulAdd {
    /// c − (a₀b₀ + a₁b₁ + a₂b₂)
    fn sub3(c: f64, a: [f64; 3], b: [f64; 3]) -> f64;
    /// a₀b₀ + a₁b₁ + a₂b₂
    fn dot3(a: [f64; 3], b: [f64; 3]) -> f64;
    /// c + (a₀b₀ + a₁b₁)
    fn add2(c: f64, a: [f64; 2], b: [f64; 2]) -> f64;
    /// c + a·b
    fn mul_add(a: f64, b: f64, c: f64) -> f64;
    /// a₀b₀ + a₁b₁
    fn dot2(a: [f64; 2], b: [f64; 2]) -> f64;
}

pub(crate) struct Fused;
pub(crate) struct Separate;

impl MulAdd for Fused {
    #[inline(always)]
    fn sub3(c: f64, a: [f64; 3], b: [f64; 3]) -> f64 {
        (-a[2]).mul_add(b[2], (-a[1]).mul_add(b[1], (-a[0]).mul_add(b[0], c)))
    }
    #[inline(always)]
    fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[2].mul_add(b[2], a[1].mul_add(b[1], a[0] * b[0]))
    }
    #[inline(always)]
    fn add2(c: f64, a: [f64; 2], b: [f64; 2]) -> f64 {
        a[1].mul_add(b[1], a[0].mul_add(b[0], c))
    }
    #[inline(always)]
    fn mul_add(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
    #[inline(always)]
    fn dot2(a: [f64; 2], b: [f64; 2]) -> f64 {
        a[1].mul_add(b[1], a[0] * b[0])
    }
}

impl MulAdd for Separate {
    #[inline(always)]
    fn sub3(c: f64, a: [f64; 3], b: [f64; 3]) -> f64 {
        c - (a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
    }
    #[inline(always)]
    fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }
    #[inline(always)]
    fn add2(c: f64, a: [f64; 2], b: [f64; 2]) -> f64 {
        c + (a[0] * b[0] + a[1] * b[1])
    }
    #[inline(always)]
    fn mul_add(a: f64, b: f64, c: f64) -> f64 {
        c + a * b
    }
    #[inline(always)]
    fn dot2(a: [f64; 2], b: [f64; 2]) -> f64 {
        a[0] * b[0] + a[1] * b[1]
    }
}
