//! The texels a rendered view reads from its texture: a [`TexelFootprint`] of square tiles.
//!
//! A view of the head samples only part of its texture (a front view at 640 × 480 reads
//! about a third of a 1024² atlas), so a texture that has to be made for the frame — the blend
//! of a transition frame — need only be made where the view looks.
//! [`crate::render::Renderer::footprint_into`] marks, for every triangle the rasterized view
//! shows, the tiles its UV triangle overlaps (with a texel of margin for the bilinear cell):
//! a superset of the texels the shading reads, whatever part of the triangle is hidden.

use crate::error::{CoreError, Result};

/// Default tile side in texels: small enough to follow the head's outline in the atlas, large
/// enough that a tile row is a long run for the blend kernels.
pub const DEFAULT_TILE: usize = 16;

/// A set of square tiles of a `width × height` texture.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TexelFootprint {
    width: usize,
    height: usize,
    tile: usize,
    tiles_x: usize,
    used: Vec<bool>,
}

impl TexelFootprint {
    /// No tile of a `width × height` texture, in tiles of `tile` texels a side.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] for a size or tile side of 0.
    pub fn empty(width: usize, height: usize, tile: usize) -> Result<Self> {
        if width == 0 || height == 0 || tile == 0 {
            return Err(CoreError::InvalidParameter {
                name: "texel footprint",
                message: format!(
                    "a {width}×{height} texture in tiles of {tile}: give a texture of at least \
                     one texel and a tile side of at least 1"
                ),
            });
        }
        let tiles_x = width.div_ceil(tile);
        Ok(TexelFootprint {
            width,
            height,
            tile,
            tiles_x,
            used: vec![false; tiles_x * height.div_ceil(tile)],
        })
    }

    /// Every tile of a `width × height` texture.
    ///
    /// # Errors
    /// As [`TexelFootprint::empty`].
    pub fn full(width: usize, height: usize, tile: usize) -> Result<Self> {
        let mut f = Self::empty(width, height, tile)?;
        f.used.fill(true);
        Ok(f)
    }

    /// The texture size `(width, height)` in texels.
    #[must_use]
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The tile side in texels.
    #[must_use]
    pub fn tile(&self) -> usize {
        self.tile
    }

    /// Removes every tile (keeps the size).
    pub fn clear(&mut self) {
        self.used.fill(false);
    }

    /// Adds the tiles that overlap the texel rectangle `[x0, x1] × [y0, y1]` (inclusive,
    /// clamped to the texture).
    pub fn mark(&mut self, x0: usize, y0: usize, x1: usize, y1: usize) {
        let (x1, y1) = (x1.min(self.width - 1), y1.min(self.height - 1));
        if x0 > x1 || y0 > y1 {
            return;
        }
        for ty in y0 / self.tile..=y1 / self.tile {
            let row = &mut self.used[ty * self.tiles_x..(ty + 1) * self.tiles_x];
            row[x0 / self.tile..=x1 / self.tile].fill(true);
        }
    }

    /// Whether texel `(x, y)` lies in a tile of the footprint (`false` outside the texture).
    #[must_use]
    pub fn contains(&self, x: usize, y: usize) -> bool {
        x < self.width
            && y < self.height
            && self.used[(y / self.tile) * self.tiles_x + x / self.tile]
    }

    /// The column spans `[c0, c1)` of texel row `y` inside the footprint, left to right,
    /// adjacent tiles merged (none for a row outside the texture).
    pub fn spans(&self, y: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
        let row: &[bool] = if y < self.height {
            let ty = y / self.tile;
            &self.used[ty * self.tiles_x..(ty + 1) * self.tiles_x]
        } else {
            &[]
        };
        let (tile, width) = (self.tile, self.width);
        let mut t = 0;
        std::iter::from_fn(move || {
            while t < row.len() && !row[t] {
                t += 1;
            }
            if t >= row.len() {
                return None;
            }
            let start = t;
            while t < row.len() && row[t] {
                t += 1;
            }
            Some((start * tile, (t * tile).min(width)))
        })
    }

    /// The fraction of the texture's tiles in the footprint.
    #[must_use]
    pub fn fraction(&self) -> f64 {
        self.used.iter().filter(|&&u| u).count() as f64 / self.used.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marked_rectangles_cover_their_texels_and_spans_merge_adjacent_tiles() {
        let mut f = TexelFootprint::empty(40, 20, 8).expect("footprint");
        assert!(f.fraction().abs() < 1e-12);
        f.mark(3, 2, 9, 4); // tiles x 0..=1, y 0
        f.mark(30, 17, 100, 100); // clamped: tiles x 3..=4, y 2
        for y in 0..20 {
            for x in 0..40 {
                let inside = (y < 8 && x < 16) || (y >= 16 && x >= 24);
                assert_eq!(f.contains(x, y), inside, "({x}, {y})");
            }
        }
        assert_eq!(f.spans(5).collect::<Vec<_>>(), vec![(0, 16)]);
        assert_eq!(f.spans(10).count(), 0);
        // The last tile is cut at the texture's edge.
        assert_eq!(f.spans(19).collect::<Vec<_>>(), vec![(24, 40)]);
        assert_eq!(f.spans(20).count(), 0);
        assert!(!f.contains(40, 0));
        assert!((f.fraction() - 4.0 / 15.0).abs() < 1e-12);
        let full = TexelFootprint::full(40, 20, 8).expect("footprint");
        assert!((0..20).all(|y| full.spans(y).eq([(0, 40)])));
        assert!(TexelFootprint::empty(0, 4, 8).is_err() && TexelFootprint::empty(4, 4, 0).is_err());
    }
}
