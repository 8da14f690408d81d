//! The bilinear taps of a warped texel in the transition blend, in two engines that give the
//! same value bit for bit: the portable one (plain `f32` arithmetic, which the compiler lays out
//! as it can) and, on x86-64 processors with AVX2 (detected at run time through `pulp`'s `V3`
//! token), one that holds a channel quadruple of the outgoing frame and one of the incoming frame
//! in the two halves of a 256-bit vector, so one instruction does a tap step of both frames.
//!
//! Both evaluate, per channel, `t = top₀·(1 − fx) + top₁·fx`, `b = bot₀·(1 − fx) + bot₁·fx`,
//! `v = t·(1 − fy) + b·fy`, and the dissolve `vo + α·(vi − vo)`: the same IEEE operations in the
//! same order (no fused multiply-add), hence the same bits.

use crate::dissolve::dissolve_block;
use facecore::image::Sampler;

/// A warped texel's sample cell: the top-left texel index `t` and the weights
/// `w = [1 − fx, fx, 1 − fy, fy]`.
#[derive(Clone, Copy)]
pub(crate) struct Cell {
    pub(crate) t: u32,
    pub(crate) w: [f32; 4],
}

/// A frame and the cell to sample it at.
pub(crate) type Tap<'a, const CH: usize> = (&'a Sampler<'a, CH>, Cell);

/// How a warped texel is sampled, and how a block of unwarped filler is dissolved.
pub(crate) trait Taps<const CH: usize>: Copy {
    /// [`dissolve_block`] of the filler texels `o`, `i` with weights `alpha` into `dst`.
    fn filler(self, dst: &mut [f32], o: &[f32], i: &[f32], alpha: &[f32]);
    /// The bilinear sample of `s` at cell `c`.
    fn one(self, s: &Sampler<'_, CH>, c: Cell) -> [f32; CH];
    /// `vo + a · (vi − vo)` for `vo`, `vi` the samples of the outgoing and incoming frames
    /// at their cells.
    fn both(self, o: Tap<'_, CH>, i: Tap<'_, CH>, a: f32) -> [f32; CH];
}

/// Plain `f32` arithmetic, any channel count.
#[derive(Clone, Copy)]
pub(crate) struct Portable;

/// [`dissolve_block`] outside the row kernel: compiled on its own, its lerp vectorises (inlined
/// into the row kernel it did not).
#[inline(never)]
fn filler_block<const CH: usize>(dst: &mut [f32], o: &[f32], i: &[f32], alpha: &[f32]) {
    dissolve_block::<CH>(dst, o, i, alpha);
}

impl<const CH: usize> Taps<CH> for Portable {
    #[inline(always)]
    fn filler(self, dst: &mut [f32], o: &[f32], i: &[f32], alpha: &[f32]) {
        filler_block::<CH>(dst, o, i, alpha);
    }

    #[inline(always)]
    fn one(self, s: &Sampler<'_, CH>, c: Cell) -> [f32; CH] {
        s.sample_texel(c.t, c.w)
    }

    #[inline(always)]
    fn both(self, (so, co): Tap<'_, CH>, (si, ci): Tap<'_, CH>, a: f32) -> [f32; CH] {
        let (vo, vi) = (so.sample_texel(co.t, co.w), si.sample_texel(ci.t, ci.w));
        let mut out = [0.0f32; CH];
        for k in 0..CH {
            out[k] = vo[k] + a * (vi[k] - vo[k]);
        }
        out
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx2::Avx2;

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Cell, Tap, Taps};
    use core::arch::x86_64::__m128;
    use facecore::image::Sampler;
    use pulp::x86::V3;

    /// AVX2 taps for 3 or 4 channels: lanes 0–3 hold the outgoing frame's quadruple, lanes 4–7
    /// the incoming one's (for 3 channels the fourth lane is a neighbour's value, computed and
    /// dropped). Only constructed from a detected [`V3`], and only used inside
    /// [`V3::vectorize`], where the intrinsics compile to single instructions.
    #[derive(Clone, Copy)]
    pub(crate) struct Avx2(pub(crate) V3);

    impl Avx2 {
        /// The left and right texels of a tap row (`2 · CH` values) as quadruples: for 3
        /// channels the left one's fourth lane is the right texel's first channel, and the right
        /// one is read from two values earlier and rotated, so no read leaves the row.
        #[inline(always)]
        fn texels<const CH: usize>(self, t: &[f32]) -> (__m128, __m128) {
            let l: __m128 = pulp::cast([t[0], t[1], t[2], t[3]]);
            if CH == 4 {
                (l, pulp::cast([t[4], t[5], t[6], t[7]]))
            } else {
                let r: __m128 = pulp::cast([t[2], t[3], t[4], t[5]]);
                (l, self.0.sse._mm_shuffle_ps::<0b11_11_10_01>(r, r))
            }
        }

        #[inline(always)]
        fn out<const CH: usize>(v: __m128) -> [f32; CH] {
            let v: [f32; 4] = pulp::cast(v);
            let mut out = [0.0f32; CH];
            out.copy_from_slice(&v[..CH]);
            out
        }
    }

    impl<const CH: usize> Taps<CH> for Avx2 {
        /// The portable filler: compiled with AVX2, its lerp came out scalar.
        #[inline(always)]
        fn filler(self, dst: &mut [f32], o: &[f32], i: &[f32], alpha: &[f32]) {
            super::filler_block::<CH>(dst, o, i, alpha);
        }

        #[inline(always)]
        fn one(self, s: &Sampler<'_, CH>, c: Cell) -> [f32; CH] {
            const { assert!(CH == 3 || CH == 4) };
            let (top, bot) = s.tap_rows(c.t);
            let ((tl, tr), (bl, br)) = (self.texels::<CH>(top), self.texels::<CH>(bot));
            let x = self.0.sse;
            let w: __m128 = pulp::cast(c.w);
            let (gx, fx, gy, fy) = (
                x._mm_shuffle_ps::<0x00>(w, w),
                x._mm_shuffle_ps::<0x55>(w, w),
                x._mm_shuffle_ps::<0xaa>(w, w),
                x._mm_shuffle_ps::<0xff>(w, w),
            );
            let top = x._mm_add_ps(x._mm_mul_ps(tl, gx), x._mm_mul_ps(tr, fx));
            let bot = x._mm_add_ps(x._mm_mul_ps(bl, gx), x._mm_mul_ps(br, fx));
            Self::out(x._mm_add_ps(x._mm_mul_ps(top, gy), x._mm_mul_ps(bot, fy)))
        }

        #[inline(always)]
        fn both(self, (so, co): Tap<'_, CH>, (si, ci): Tap<'_, CH>, a: f32) -> [f32; CH] {
            const { assert!(CH == 3 || CH == 4) };
            let (ot, ob) = so.tap_rows(co.t);
            let (it, ib) = si.tap_rows(ci.t);
            let ((otl, otr), (obl, obr)) = (self.texels::<CH>(ot), self.texels::<CH>(ob));
            let ((itl, itr), (ibl, ibr)) = (self.texels::<CH>(it), self.texels::<CH>(ib));
            let y = self.0.avx;
            let pair = |lo, hi| y._mm256_set_m128(hi, lo);
            let w = pair(pulp::cast(co.w), pulp::cast(ci.w));
            let (gx, fx, gy, fy) = (
                y._mm256_shuffle_ps::<0x00>(w, w),
                y._mm256_shuffle_ps::<0x55>(w, w),
                y._mm256_shuffle_ps::<0xaa>(w, w),
                y._mm256_shuffle_ps::<0xff>(w, w),
            );
            let top = y._mm256_add_ps(
                y._mm256_mul_ps(pair(otl, itl), gx),
                y._mm256_mul_ps(pair(otr, itr), fx),
            );
            let bot = y._mm256_add_ps(
                y._mm256_mul_ps(pair(obl, ibl), gx),
                y._mm256_mul_ps(pair(obr, ibr), fx),
            );
            let v = y._mm256_add_ps(y._mm256_mul_ps(top, gy), y._mm256_mul_ps(bot, fy));
            let vo = y._mm256_castps256_ps128(v);
            let vi = y._mm256_extractf128_ps::<1>(v);
            let x = self.0.sse;
            Self::out(x._mm_add_ps(vo, x._mm_mul_ps(x._mm_set1_ps(a), x._mm_sub_ps(vi, vo))))
        }
    }
}
