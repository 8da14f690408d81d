//! Hole filling: a smooth fill for texels that no camera sees (paper §4.3).
//!
//! When a still texture (`still_texture.png`) exists, it is the fill. Without one,
//! [`smooth_fill`] interpolates the seen texels into the holes by **push-pull** (Gortler et al.
//! 1996, the lumigraph's hole filling):
//!
//! - *push*: a pyramid of weighted 2×2 box averages; level `k+1` holds
//!   `v = Σ w v / Σ w` and `w = min(1, Σ w)` over the four children (`w = 1` for a seen texel,
//!   `0` for a hole), down to 1×1;
//! - *pull*: from the coarsest level up, every texel takes
//!   `v ← w v + (1 − w) · up(v_coarser)`, with `up` the bilinear upsampling; at the finest
//!   level seen texels (`w = 1`) keep their values exactly.
//!
//! The result is continuous with the seen texels at a hole's border and smooth inside it. The
//! Poisson step ([`crate::poisson`]) then uses the fill as the anchor of the holes and its
//! gradients as their guidance, so whatever jump is left between the fill and the mosaic is
//! concealed like a camera seam.

use facecore::Image;
use facecore::image::Pixels;
use ndarray::{Array2, Array3};

use crate::error::{Result, TexError};
use crate::mosaic::NO_LABEL;

/// The mask of texels seen by their label's camera (`labels` row-major, [`NO_LABEL`] for
/// none): `valid[labels[p]][p]`.
///
/// # Errors
/// [`TexError::LabelsLength`] when `labels` is not one per texel of the masks,
/// [`TexError::LabelOutOfRange`] for a label without a mask, [`TexError::Shape`] when the
/// masks differ in shape, [`TexError::InvalidParameter`] for no masks.
pub fn seen_mask(valid: &[Array2<bool>], labels: &[u16]) -> Result<Array2<bool>> {
    let mut out = Array2::from_elem((0, 0), false);
    seen_mask_into(valid, labels, &mut out)?;
    Ok(out)
}

/// [`seen_mask`] into a caller's buffer (resized when needed).
///
/// # Errors
/// As [`seen_mask`].
pub fn seen_mask_into(
    valid: &[Array2<bool>],
    labels: &[u16],
    out: &mut Array2<bool>,
) -> Result<()> {
    let Some(first) = valid.first() else {
        return Err(TexError::InvalidParameter {
            name: "valid",
            message: "no validity masks given: give one per camera".into(),
        });
    };
    let (h, w) = first.dim();
    if let Some((camera, m)) = valid.iter().enumerate().find(|(_, m)| m.dim() != (h, w)) {
        return Err(TexError::mask_shape(camera, [h, w], [m.dim().0, m.dim().1]));
    }
    if labels.len() != h * w {
        return Err(TexError::LabelsLength {
            expected: h * w,
            found: labels.len(),
        });
    }
    if let Some((texel, &label)) = labels
        .iter()
        .enumerate()
        .find(|&(_, &l)| l != NO_LABEL && l as usize >= valid.len())
    {
        return Err(TexError::LabelOutOfRange {
            texel,
            label,
            cameras: valid.len(),
        });
    }
    if out.dim() != (h, w) || !out.is_standard_layout() {
        *out = Array2::from_elem((h, w), false);
    }
    let masks: Vec<std::borrow::Cow<'_, [bool]>> = valid.iter().map(crate::poisson::flat).collect();
    let Some(dst) = out.as_slice_mut() else {
        unreachable!("a standard-layout mask")
    };
    for (t, (o, &l)) in dst.iter_mut().zip(labels).enumerate() {
        *o = l != NO_LABEL && masks[l as usize][t];
    }
    Ok(())
}

/// One level of the pyramid: premultiplied-free values and weights.
#[derive(Debug, Default, Clone)]
struct Level {
    h: usize,
    w: usize,
    v: Vec<f32>,
    wt: Vec<f32>,
}

impl Level {
    /// Resizes to `h × w` texels of `ch` channels, all values and weights 0 (the push
    /// accumulates into them).
    fn reset(&mut self, h: usize, w: usize, ch: usize) {
        (self.h, self.w) = (h, w);
        self.v.clear();
        self.v.resize(h * w * ch, 0.0);
        self.wt.clear();
        self.wt.resize(h * w, 0.0);
    }
}

/// The pyramid of [`smooth_fill_with`], kept between calls so that a frame allocates nothing.
///
/// The finest level is never stored: the push reads the image and its mask directly, and the
/// last pull writes straight into the output, so a frame touches the full-resolution texture
/// only twice (once read, once written).
#[derive(Debug, Default, Clone)]
pub struct FillScratch {
    /// Levels 1, 2, … (half, quarter, … of the image), down to 1×1.
    levels: Vec<Level>,
}

/// Bilinear sample of a level at continuous coordinates (centres at integers), clamped: facecore's
/// `f64` sampler ([`Pixels::sample_clamped_into`]).
fn sample(l: &Level, ch: usize, x: f32, y: f32, out: &mut [f32]) {
    match Pixels::from_slice(&l.v, l.w, l.h, ch) {
        Ok(px) => px.sample_clamped_into(f64::from(x), f64::from(y), out),
        Err(_) => unreachable!("a level holds h · w · ch values"),
    }
}

/// The centre of fine texel `i` in the coordinates of the next coarser level.
#[inline]
fn coarse_coord(i: usize) -> f32 {
    (i as f32 + 0.5) / 2.0 - 0.5
}

/// One push step: the `nh × nw` level `into` from a finer level given by its size, its values
/// `v` (`ch` per texel) and weights `wt(p)`.
fn push_into(
    into: &mut Level,
    (fh, fw): (usize, usize),
    ch: usize,
    v: &[f32],
    wt: impl Fn(usize) -> f32 + Sync,
) {
    let nw = into.w;
    for_rows(&mut into.v, &mut into.wt, nw, ch, |r, vrow, wrow| {
        for c in 0..nw {
            let mut sw = 0.0f32;
            let q = &mut vrow[c * ch..(c + 1) * ch];
            for (rr, cc) in [
                (2 * r, 2 * c),
                (2 * r, 2 * c + 1),
                (2 * r + 1, 2 * c),
                (2 * r + 1, 2 * c + 1),
            ] {
                if rr >= fh || cc >= fw {
                    continue;
                }
                let p = rr * fw + cc;
                let pw = wt(p);
                if pw > 0.0 {
                    sw += pw;
                    for k in 0..ch {
                        q[k] += pw * v[p * ch + k];
                    }
                }
            }
            if sw > 0.0 {
                for x in q.iter_mut() {
                    *x /= sw;
                }
            }
            wrow[c] = sw.min(1.0);
        }
    });
}

/// Push-pull fill of the texels where `seen` is false (see the module docs) into `out`
/// (resized if needed). Seen texels are copied unchanged. With no seen texel at all, the
/// result is zero.
///
/// # Errors
/// [`TexError::Shape`] when `seen` is not the image's size, [`TexError::InvalidParameter`]
/// for an empty image.
pub fn smooth_fill_into(image: &Image, seen: &Array2<bool>, out: &mut Image) -> Result<()> {
    smooth_fill_with(image, seen, out, &mut FillScratch::default())
}

/// [`smooth_fill_into`] with the pyramid kept in `scratch` between calls (the per-frame path).
///
/// # Errors
/// As [`smooth_fill_into`].
pub fn smooth_fill_with(
    image: &Image,
    seen: &Array2<bool>,
    out: &mut Image,
    scratch: &mut FillScratch,
) -> Result<()> {
    let (h, w, ch) = image.dim();
    if h == 0 || w == 0 || ch == 0 {
        return Err(TexError::InvalidParameter {
            name: "texture size",
            message: format!("the image is {h}×{w}×{ch}: every dimension must be positive"),
        });
    }
    if seen.dim() != (h, w) {
        return Err(TexError::mask_shape(
            0,
            [h, w],
            [seen.dim().0, seen.dim().1],
        ));
    }
    let seen_flat: std::borrow::Cow<'_, [bool]> = match seen.as_slice() {
        Some(d) => std::borrow::Cow::Borrowed(d),
        None => std::borrow::Cow::Owned(seen.iter().copied().collect()),
    };
    let img_flat: std::borrow::Cow<'_, [f32]> = match image.as_slice() {
        Some(d) => std::borrow::Cow::Borrowed(d),
        None => std::borrow::Cow::Owned(image.iter().copied().collect()),
    };
    if out.dim() != (h, w, ch) || !out.is_standard_layout() {
        *out = Array3::zeros((h, w, ch));
    }
    let Some(dst) = out.as_slice_mut() else {
        unreachable!("a standard-layout image")
    };
    if h == 1 && w == 1 {
        // The image is its own coarsest level: a seen texel stays, a hole has nothing to pull.
        let keep = seen_flat[0];
        for (o, &v) in dst.iter_mut().zip(img_flat.iter()) {
            *o = if keep { v } else { 0.0 };
        }
        return Ok(());
    }
    // Push: level 1 from the image (weight 1 where seen, 0 elsewhere), then down to 1×1.
    let levels = &mut scratch.levels;
    let mut count = 0;
    let (mut lh, mut lw) = (h, w);
    while lh > 1 || lw > 1 {
        (lh, lw) = (lh.div_ceil(2), lw.div_ceil(2));
        if levels.len() <= count {
            levels.push(Level::default());
        }
        levels[count].reset(lh, lw, ch);
        count += 1;
    }
    levels.truncate(count);
    {
        let seen_flat = &*seen_flat;
        push_into(&mut levels[0], (h, w), ch, &img_flat, |p| {
            if seen_flat[p] { 1.0 } else { 0.0 }
        });
    }
    for k in 1..count {
        let (finer, coarser) = levels.split_at_mut(k);
        let f = &finer[k - 1];
        push_into(&mut coarser[0], (f.h, f.w), ch, &f.v, |p| f.wt[p]);
    }
    // Pull (every row of a level from the coarser level alone: rows in parallel).
    for k in (0..count - 1).rev() {
        let (fine, coarse) = levels.split_at_mut(k + 1);
        let (f, c) = (&mut fine[k], &coarse[0]);
        let fw = f.w;
        for_rows(&mut f.v, &mut f.wt, fw, ch, |r, vrow, wrow| {
            let mut tmp = vec![0.0f32; ch];
            for col in 0..fw {
                let pw = wrow[col];
                if pw >= 1.0 {
                    continue;
                }
                sample(c, ch, coarse_coord(col), coarse_coord(r), &mut tmp);
                for (kk, &t) in tmp.iter().enumerate() {
                    let i = col * ch + kk;
                    vrow[i] = pw * vrow[i] + (1.0 - pw) * t;
                }
                wrow[col] = 1.0;
            }
        });
    }
    // The finest level: seen texels are the image, holes pull from level 1 (their weight is 0,
    // so `w v + (1 − w) up` is `up`).
    let (l1, seen_flat) = (&levels[0], &*seen_flat);
    for_rows(dst, &mut [], w, ch, |r, orow, _| {
        for col in 0..w {
            let t = r * w + col;
            let o = &mut orow[col * ch..(col + 1) * ch];
            if seen_flat[t] {
                o.copy_from_slice(&img_flat[t * ch..(t + 1) * ch]);
            } else {
                sample(l1, ch, coarse_coord(col), coarse_coord(r), o);
            }
        }
    });
    Ok(())
}

/// Runs `f(row, values, weights)` over the rows of a level (`width` texels of `ch` channels),
/// in parallel with the `rayon` feature: every row is written by one call from inputs it does
/// not write, so the result does not depend on the threads. `wt` may be empty (no weights).
fn for_rows<F>(v: &mut [f32], wt: &mut [f32], width: usize, ch: usize, f: F)
where
    F: Fn(usize, &mut [f32], &mut [f32]) + Sync + Send,
{
    let (vl, wl) = ((width * ch).max(1), width.max(1));
    if wt.is_empty() {
        #[cfg(feature = "rayon")]
        {
            use rayon::prelude::*;
            v.par_chunks_mut(vl)
                .enumerate()
                .for_each(|(r, a)| f(r, a, &mut []));
        }
        #[cfg(not(feature = "rayon"))]
        for (r, a) in v.chunks_mut(vl).enumerate() {
            f(r, a, &mut []);
        }
        return;
    }
    #[cfg(feature = "rayon")]
    {
        use rayon::prelude::*;
        v.par_chunks_mut(vl)
            .zip(wt.par_chunks_mut(wl))
            .enumerate()
            .for_each(|(r, (a, b))| f(r, a, b));
    }
    #[cfg(not(feature = "rayon"))]
    for (r, (a, b)) in v.chunks_mut(vl).zip(wt.chunks_mut(wl)).enumerate() {
        f(r, a, b);
    }
}

/// Allocating twin of [`smooth_fill_into`].
///
/// # Errors
/// As [`smooth_fill_into`].
pub fn smooth_fill(image: &Image, seen: &Array2<bool>) -> Result<Image> {
    let mut out = Array3::zeros(image.dim());
    smooth_fill_into(image, seen, &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn seen_texels_are_kept_and_a_linear_ramp_is_filled_smoothly() {
        let (h, w) = (40, 48);
        let img = Array3::from_shape_fn((h, w, 2), |(r, c, k)| {
            0.2 + 0.01 * c as f32 + 0.005 * r as f32 + 0.1 * k as f32
        });
        // A round hole in the middle.
        let seen = Array2::from_shape_fn((h, w), |(r, c)| {
            (r as f32 - 20.0).powi(2) + (c as f32 - 24.0).powi(2) > 64.0
        });
        let out = smooth_fill(&img, &seen).expect("fill");
        for ((r, c, k), &v) in out.indexed_iter() {
            if seen[[r, c]] {
                assert_abs_diff_eq!(v, img[[r, c, k]]);
            } else {
                // Push-pull of a ramp stays within the ramp's range around the hole.
                assert!(
                    v > 0.2 + 0.1 * k as f32
                        && v < 0.2 + 0.01 * 48.0 + 0.005 * 40.0 + 0.1 * k as f32
                );
            }
        }
        // Continuity at the hole border: no jump larger than a few ramp steps.
        let mut worst = 0.0f32;
        for r in 0..h {
            for c in 0..w - 1 {
                if seen[[r, c]] != seen[[r, c + 1]] {
                    worst = worst.max((out[[r, c, 0]] - out[[r, c + 1, 0]]).abs());
                }
            }
        }
        assert!(worst < 0.05, "jump at the hole border {worst}");
    }

    /// The fill's rows run in parallel; one thread and many give the same bits.
    #[cfg(feature = "rayon")]
    #[test]
    fn the_fill_does_not_depend_on_the_threads() {
        let (h, w) = (77, 130);
        let img = Array3::from_shape_fn((h, w, 3), |(r, c, k)| {
            ((r * 7 + c * 3 + k * 11) % 17) as f32 / 17.0
        });
        let seen = Array2::from_shape_fn((h, w), |(r, c)| (r / 9 + c / 13) % 3 != 0);
        let many = smooth_fill(&img, &seen).expect("fill");
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("pool")
            .install(|| smooth_fill(&img, &seen).expect("fill"));
        assert_eq!(many, one);
    }

    /// The textbook push-pull (every level stored, the finest included), for comparison.
    fn reference_fill(image: &Image, seen: &Array2<bool>) -> Image {
        let (h, w, ch) = image.dim();
        let mut levels = vec![Level {
            h,
            w,
            v: image
                .indexed_iter()
                .map(|((r, c, _), &v)| if seen[[r, c]] { v } else { 0.0 })
                .collect(),
            wt: seen.iter().map(|&s| if s { 1.0 } else { 0.0 }).collect(),
        }];
        while levels.last().is_some_and(|l| l.h > 1 || l.w > 1) {
            let f = levels.last().expect("a level");
            let mut next = Level::default();
            next.reset(f.h.div_ceil(2), f.w.div_ceil(2), ch);
            push_into(&mut next, (f.h, f.w), ch, &f.v, |p| f.wt[p]);
            levels.push(next);
        }
        for k in (0..levels.len() - 1).rev() {
            let (fine, coarse) = levels.split_at_mut(k + 1);
            let (f, c) = (&mut fine[k], &coarse[0]);
            let mut tmp = vec![0.0f32; ch];
            for r in 0..f.h {
                for col in 0..f.w {
                    let pw = f.wt[r * f.w + col];
                    if pw >= 1.0 {
                        continue;
                    }
                    sample(c, ch, coarse_coord(col), coarse_coord(r), &mut tmp);
                    for (kk, &t) in tmp.iter().enumerate() {
                        let i = (r * f.w + col) * ch + kk;
                        f.v[i] = pw * f.v[i] + (1.0 - pw) * t;
                    }
                }
            }
        }
        Array3::from_shape_vec((h, w, ch), levels.swap_remove(0).v).expect("shape")
    }

    /// The pyramid kept between calls (of different sizes) and the finest level never stored
    /// give the same bits as the textbook push-pull.
    #[test]
    fn a_reused_pyramid_matches_the_textbook_push_pull() {
        let mut scratch = FillScratch::default();
        let mut out = Array3::zeros((1, 1, 3));
        for (h, w) in [(77, 130), (16, 16), (33, 9), (1, 5)] {
            let img = Array3::from_shape_fn((h, w, 3), |(r, c, k)| {
                ((r * 5 + c * 7 + k * 3) % 23) as f32 / 23.0
            });
            let seen = Array2::from_shape_fn((h, w), |(r, c)| (r * 3 + c) % 7 > 2);
            smooth_fill_with(&img, &seen, &mut out, &mut scratch).expect("fill");
            assert_eq!(out, reference_fill(&img, &seen), "{h}×{w}");
        }
    }

    #[test]
    fn nothing_seen_gives_zero_and_bad_shapes_are_errors() {
        let img = Array3::from_elem((4, 5, 3), 0.5f32);
        let out = smooth_fill(&img, &Array2::from_elem((4, 5), false)).expect("fill");
        assert!(out.iter().all(|&v| v.abs() < 1e-6));
        assert!(matches!(
            smooth_fill(&img, &Array2::from_elem((5, 4), true)),
            Err(TexError::Shape(_))
        ));
        assert!(matches!(
            smooth_fill(&Array3::zeros((0, 0, 3)), &Array2::from_elem((0, 0), true)),
            Err(TexError::InvalidParameter { .. })
        ));
    }

    #[test]
    fn seen_mask_follows_labels() {
        let valid = vec![
            Array2::from_shape_fn((2, 3), |(_, c)| c != 1),
            Array2::from_elem((2, 3), true),
        ];
        let labels = [0, 0, 1, NO_LABEL, 1, 0];
        let m = seen_mask(&valid, &labels).expect("mask");
        assert_eq!(
            m.iter().copied().collect::<Vec<_>>(),
            vec![true, false, true, false, true, true]
        );
        assert!(matches!(
            seen_mask(&valid, &[0, 2, 0, 0, 0, 0]),
            Err(TexError::LabelOutOfRange {
                texel: 1,
                label: 2,
                ..
            })
        ));
        assert!(matches!(
            seen_mask(&valid, &[0, 0]),
            Err(TexError::LabelsLength {
                expected: 6,
                found: 2
            })
        ));
    }
}
