//! Frame-distance matrices of texture clips, computed on downsampled frames and cached beside
//! the clip.
//!
//! The distance of frames `i` and `j` is the mean absolute difference of their textures after
//! [`DistanceConfig::halvings`] halvings (`facecore::image::downsample2`: a σ = 1 blur, then
//! 2 × 2 means; three halvings give 1/8 size), over every texel and channel:
//!
//! `D(i, j) = (1 / (h·w·c)) Σ |T↓ᵢ − T↓ⱼ|`.
//!
//! Downsampling keeps the comparison to the coarse appearance (mouth open or closed, eyes,
//! lighting) that makes a jump visible, and makes it cheap: a 512² clip is compared at 64².
//! All downsampled frames of a clip are held while the matrix is computed (1/64 of the clip's
//! texels at 1/8 size); the matrix itself is `N²` `f32`.
//!
//! # Cache
//! [`ClipDistances::cached`] keeps the matrix in [`CACHE_FILE`] in the clip's folder: a
//! little-endian binary file holding a magic tag, [`CACHE_VERSION`], the clip's frame count,
//! its first and last source frame, its texture size, the number of halvings, then the `N²`
//! values. A cache whose header disagrees with the clip (another frame count, span, size, or
//! halvings; an older format; a truncated file) is stale: it is recomputed and rewritten
//! atomically, never read.

use std::path::{Path, PathBuf};

use facecore::FrameSource;
use facecore::Par;
use facecore::clip::TextureClip;
use facecore::image::{Image, downsample2, write_atomic};
use serde::{Deserialize, Serialize};

use crate::error::{GraphError, Result};

/// File name of the cache in a clip's folder.
pub const CACHE_FILE: &str = "distances.bin";
/// Version of the cache format; a cache of another version is recomputed.
pub const CACHE_VERSION: u32 = 1;
/// The first eight bytes of a cache file.
const MAGIC: &[u8; 8] = b"FGDIST\0\0";
/// Header: magic, version (u32), frames, first, last, width, height (u64 each), halvings (u32).
const HEADER_LEN: usize = 8 + 4 + 5 * 8 + 4;

/// How frames are compared.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DistanceConfig {
    /// Halvings of each frame before comparing (3: 1/8 size).
    pub halvings: usize,
    /// Whether the halvings may use rayon's pool (the distances are the same either way).
    /// Default [`Par::Rayon`]; not part of a stored configuration.
    #[serde(skip)]
    pub par: Par,
}

impl Default for DistanceConfig {
    fn default() -> Self {
        Self {
            halvings: 3,
            par: Par::Rayon,
        }
    }
}

/// A symmetric `N × N` frame-distance matrix of one clip (row-major, zero diagonal).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipDistances {
    frames: usize,
    values: Vec<f32>,
}

/// What [`ClipDistances::cached`] did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum CacheStatus {
    /// The cache matched the clip and was read.
    Read,
    /// There was no cache; it was computed and written.
    Computed,
    /// The cache was stale (the reason says why); it was recomputed and rewritten.
    Recomputed {
        /// Why the old cache could not be used.
        reason: String,
    },
}

/// What a cache must match: the clip it was computed from and how.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Stamp {
    frames: u64,
    first: u64,
    last: u64,
    width: u64,
    height: u64,
    halvings: u32,
}

impl Stamp {
    fn of(clip: &TextureClip, config: &DistanceConfig) -> Self {
        let m = &clip.manifest;
        Self {
            frames: m.frames as u64,
            first: m.first as u64,
            last: m.last as u64,
            width: m.width as u64,
            height: m.height as u64,
            halvings: u32::try_from(config.halvings).unwrap_or(u32::MAX),
        }
    }
}

impl ClipDistances {
    /// Wraps a row-major `frames × frames` matrix.
    ///
    /// # Errors
    /// [`GraphError::DistanceMatrix`] when `values` is not `frames²` long or holds a negative
    /// or non-finite value.
    pub fn from_matrix(frames: usize, values: Vec<f32>) -> Result<Self> {
        if frames.checked_mul(frames) != Some(values.len()) {
            return Err(GraphError::DistanceMatrix {
                message: format!(
                    "{} entries is not {frames} × {frames}; pass a square row-major matrix",
                    values.len()
                ),
            });
        }
        if let Some(k) = values.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(GraphError::DistanceMatrix {
                message: format!(
                    "entry ({}, {}) is {}; distances must be finite and non-negative",
                    k / frames.max(1),
                    k % frames.max(1),
                    values[k]
                ),
            });
        }
        Ok(Self { frames, values })
    }

    /// Computes the matrix of every frame of `source` (see the module docs).
    ///
    /// # Errors
    /// [`GraphError::Core`] when a frame cannot be read; [`GraphError::DistanceMatrix`] when
    /// frames differ in size.
    pub fn compute(source: &(impl FrameSource + ?Sized), config: &DistanceConfig) -> Result<Self> {
        let n = source.len();
        let mut small: Vec<Image> = Vec::with_capacity(n);
        for i in 0..n {
            let mut img = source.frame(i)?;
            for _ in 0..config.halvings {
                img = downsample2(&img.view(), config.par);
            }
            if let Some(first) = small.first() {
                if first.dim() != img.dim() {
                    return Err(GraphError::DistanceMatrix {
                        message: format!(
                            "frame {i} is {:?} after downsampling, frame 0 is {:?}; all frames of a clip must have one size",
                            img.dim(),
                            first.dim()
                        ),
                    });
                }
            }
            small.push(img);
        }
        let row = |i: usize| -> Vec<f32> {
            (0..n)
                .map(|j| {
                    if i == j {
                        0.0
                    } else {
                        mean_abs(&small[i], &small[j])
                    }
                })
                .collect()
        };
        #[cfg(feature = "rayon")]
        let rows: Vec<Vec<f32>> = {
            use rayon::prelude::*;
            (0..n).into_par_iter().map(row).collect()
        };
        #[cfg(not(feature = "rayon"))]
        let rows: Vec<Vec<f32>> = (0..n).map(row).collect();
        Ok(Self {
            frames: n,
            values: rows.concat(),
        })
    }

    /// The matrix of `clip`, read from [`CACHE_FILE`] in its folder when that matches the clip,
    /// computed (and the cache written) otherwise.
    ///
    /// # Errors
    /// As [`ClipDistances::compute`]; [`GraphError::Core`] when the cache cannot be written.
    pub fn cached(clip: &TextureClip, config: &DistanceConfig) -> Result<(Self, CacheStatus)> {
        let path = cache_path(&clip.dir);
        let stamp = Stamp::of(clip, config);
        let status = match std::fs::read(&path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => CacheStatus::Computed,
            Err(e) => CacheStatus::Recomputed {
                reason: format!("cannot read {}: {e}", path.display()),
            },
            Ok(bytes) => match decode(&bytes, stamp) {
                Ok(d) => return Ok((d, CacheStatus::Read)),
                Err(reason) => CacheStatus::Recomputed { reason },
            },
        };
        let d = Self::compute(clip, config)?;
        write_atomic(&path, &d.encode(stamp))?;
        Ok((d, status))
    }

    /// Number of frames `N`.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The row-major `N × N` values.
    #[must_use]
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// `D(i, j)`.
    ///
    /// # Panics
    /// When `i` or `j` is not below [`ClipDistances::frames`].
    #[must_use]
    pub fn at(&self, i: usize, j: usize) -> f32 {
        assert!(
            i < self.frames && j < self.frames,
            "frame ({i}, {j}) outside a {0} × {0} matrix",
            self.frames
        );
        self.values[i * self.frames + j]
    }

    /// The clip's own frame-to-frame change: the mean of `D(k, k + 1)` (0 for fewer than two
    /// frames).
    #[must_use]
    pub fn consecutive_mean(&self) -> f64 {
        if self.frames < 2 {
            return 0.0;
        }
        let s: f64 = (0..self.frames - 1)
            .map(|k| f64::from(self.at(k, k + 1)))
            .sum();
        s / (self.frames - 1) as f64
    }

    fn encode(&self, stamp: Stamp) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + 4 * self.values.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&CACHE_VERSION.to_le_bytes());
        for v in [
            stamp.frames,
            stamp.first,
            stamp.last,
            stamp.width,
            stamp.height,
        ] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&stamp.halvings.to_le_bytes());
        for v in &self.values {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }
}

/// The cache file of the clip in `dir`.
#[must_use]
pub fn cache_path(dir: &Path) -> PathBuf {
    dir.join(CACHE_FILE)
}

/// Reads a cache, or says why it does not match `want`.
fn decode(bytes: &[u8], want: Stamp) -> std::result::Result<ClipDistances, String> {
    if bytes.len() < HEADER_LEN || &bytes[..8] != MAGIC {
        return Err("not a distance cache (bad header)".into());
    }
    let u32_at = |o: usize| {
        let mut b = [0u8; 4];
        b.copy_from_slice(&bytes[o..o + 4]);
        u32::from_le_bytes(b)
    };
    let u64_at = |o: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&bytes[o..o + 8]);
        u64::from_le_bytes(b)
    };
    let version = u32_at(8);
    if version != CACHE_VERSION {
        return Err(format!(
            "format version {version}, this build writes {CACHE_VERSION}"
        ));
    }
    let found = Stamp {
        frames: u64_at(12),
        first: u64_at(20),
        last: u64_at(28),
        width: u64_at(36),
        height: u64_at(44),
        halvings: u32_at(52),
    };
    if found != want {
        return Err(format!(
            "computed for {} frames (source {}..={}, {}×{}, {} halvings), the clip has {} frames (source {}..={}, {}×{}, {} halvings)",
            found.frames,
            found.first,
            found.last,
            found.width,
            found.height,
            found.halvings,
            want.frames,
            want.first,
            want.last,
            want.width,
            want.height,
            want.halvings
        ));
    }
    let n = usize::try_from(found.frames).map_err(|_| "frame count too large".to_string())?;
    let body = &bytes[HEADER_LEN..];
    if n.checked_mul(n).and_then(|k| k.checked_mul(4)) != Some(body.len()) {
        return Err(format!(
            "{} bytes of values for {n} frames (truncated?)",
            body.len()
        ));
    }
    let values = body
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    ClipDistances::from_matrix(n, values).map_err(|e| e.to_string())
}

fn mean_abs(a: &Image, b: &Image) -> f32 {
    let n = a.len().max(1);
    let s: f64 = a
        .iter()
        .zip(b.iter())
        .map(|(x, y)| f64::from((x - y).abs()))
        .sum();
    (s / n as f64) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn frames(values: &[f32]) -> Vec<Image> {
        values
            .iter()
            .map(|&v| Image::from_elem((16, 16, 3), v))
            .collect()
    }

    #[test]
    fn constant_frames_give_their_differences() {
        // Downsampling a constant image keeps it constant, so D(i, j) = |vᵢ − vⱼ|.
        let src = frames(&[0.0, 0.25, 0.5, 0.25]);
        let d = ClipDistances::compute(&src, &DistanceConfig::default()).unwrap();
        assert_eq!(d.frames(), 4);
        assert_relative_eq!(d.at(0, 2), 0.5, epsilon = 1e-6);
        assert_relative_eq!(d.at(1, 3), 0.0, epsilon = 1e-6);
        assert_relative_eq!(d.at(2, 1), d.at(1, 2));
        assert_relative_eq!(d.consecutive_mean(), 0.25, epsilon = 1e-6);
    }

    #[test]
    fn bad_matrices_are_refused() {
        assert!(ClipDistances::from_matrix(2, vec![0.0; 3]).is_err());
        assert!(ClipDistances::from_matrix(2, vec![0.0, f32::NAN, 0.0, 0.0]).is_err());
        assert!(ClipDistances::from_matrix(2, vec![0.0, -1.0, 0.0, 0.0]).is_err());
    }
}
