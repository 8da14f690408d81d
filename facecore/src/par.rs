//! Explicit parallelism for the crates' kernels, as faer's `Par`: the caller says whether a
//! kernel may use rayon's thread pool. A result never depends on it (every parallel kernel
//! splits its work into fixed chunks and combines them in order), so `Par::Seq` is for callers
//! that run many kernels at once on their own threads, and for tests that check exactly that.

/// Whether a kernel may use threads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Par {
    /// One thread, the caller's.
    Seq,
    /// rayon's global pool, when the crate was built with its `rayon` feature (otherwise the
    /// same as [`Par::Seq`]).
    #[default]
    Rayon,
}

impl Par {
    /// Whether this is [`Par::Rayon`] (a crate still checks its own `rayon` feature).
    #[must_use]
    pub fn is_rayon(self) -> bool {
        self == Par::Rayon
    }
}

/// Rows per parallel task in [`for_rows`]: enough work per task (a few thousand texels at
/// 1024²) that scheduling is negligible, enough tasks to balance two to a few dozen threads.
#[cfg_attr(not(feature = "rayon"), allow(dead_code))]
const ROWS_PER_TASK: usize = 8;

/// Runs `f(row, row_slice)` for each `row_len`-long row of `out`: with [`Par::Rayon`] (and the
/// `rayon` feature) in parallel over fixed bands of rows, otherwise in order. Each row is
/// computed by the same `f` whatever the band or thread count, so the result does not depend
/// on either. A last row shorter than `row_len` is passed as it is.
pub fn for_rows<T, F>(par: Par, out: &mut [T], row_len: usize, f: F)
where
    T: Send,
    F: Fn(usize, &mut [T]) + Sync + Send,
{
    if row_len == 0 {
        return;
    }
    #[cfg(feature = "rayon")]
    if par.is_rayon() {
        use rayon::prelude::*;
        out.par_chunks_mut(row_len * ROWS_PER_TASK)
            .enumerate()
            .for_each(|(b, band)| {
                for (k, row) in band.chunks_mut(row_len).enumerate() {
                    f(b * ROWS_PER_TASK + k, row);
                }
            });
        return;
    }
    let _ = par;
    for (r, row) in out.chunks_mut(row_len).enumerate() {
        f(r, row);
    }
}
