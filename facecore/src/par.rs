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
