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
const ROWS_PER_TASK: usize = 8;

/// A pause hook: what [`yield_point`] calls on the thread that installed it.
pub type YieldHook = std::sync::Arc<dyn Fn() + Send + Sync>;

thread_local! {
    /// The hook of [`with_yield_hook`] on this thread, if any.
    static HOOK: std::cell::RefCell<Option<YieldHook>> = const { std::cell::RefCell::new(None) };
}

/// Runs `f` with `hook` called at every [`yield_point`] of the calling thread — among them the
/// start of every band of [`for_rows`] — restoring the thread's previous hook afterwards.
///
/// This is how background work lets a more urgent thread go first: a player's registration
/// thread installs a hook that sleeps while a frame is being made, and every kernel built on
/// [`for_rows`] then pauses within a band of rows. Pausing only delays the work: results are
/// the same bits. Parallel loops that run on other threads (rayon's global pool) do not see
/// the hook; run them on a one-thread pool of the calling thread's own to pause everywhere.
pub fn with_yield_hook<T>(hook: YieldHook, f: impl FnOnce() -> T) -> T {
    struct Restore(Option<YieldHook>);
    impl Drop for Restore {
        fn drop(&mut self) {
            let prev = self.0.take();
            HOOK.with(|h| *h.borrow_mut() = prev);
        }
    }
    let prev = HOOK.with(|h| h.borrow_mut().replace(hook));
    let _restore = Restore(prev);
    f()
}

/// Calls the calling thread's hook of [`with_yield_hook`], if any (a thread-local read
/// otherwise).
pub fn yield_point() {
    HOOK.with(|h| {
        if let Some(hook) = h.borrow().as_ref() {
            hook();
        }
    });
}

/// Runs `f(row, row_slice)` for each `row_len`-long row of `out`: with [`Par::Rayon`] (and the
/// `rayon` feature) in parallel over fixed bands of rows, otherwise in order. Each row is
/// computed by the same `f` whatever the band or thread count, so the result does not depend
/// on either. A last row shorter than `row_len` is passed as it is. Every band of rows starts
/// at a [`yield_point`].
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
                yield_point();
                for (k, row) in band.chunks_mut(row_len).enumerate() {
                    f(b * ROWS_PER_TASK + k, row);
                }
            });
        return;
    }
    let _ = par;
    for (r, row) in out.chunks_mut(row_len).enumerate() {
        if r % ROWS_PER_TASK == 0 {
            yield_point();
        }
        f(r, row);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn every_band_of_rows_is_a_yield_point_of_the_installing_thread_only() {
        let calls = Arc::new(AtomicUsize::new(0));
        let c = Arc::clone(&calls);
        let hook: YieldHook = Arc::new(move || {
            c.fetch_add(1, Ordering::SeqCst);
        });
        let mut out = vec![0u32; 20 * 3];
        let rows = |r: usize, row: &mut [u32]| row.iter_mut().for_each(|v| *v = r as u32);
        with_yield_hook(hook, || {
            for_rows(Par::Seq, &mut out, 3, rows);
            yield_point();
        });
        // 20 rows in bands of 8: 3 bands, and the explicit point.
        assert_eq!(
            calls.load(Ordering::SeqCst),
            20usize.div_ceil(ROWS_PER_TASK) + 1
        );
        assert!(
            out.chunks(3)
                .enumerate()
                .all(|(r, row)| row.iter().all(|&v| v == r as u32))
        );
        // Restored: no hook outside the scope.
        yield_point();
        for_rows(Par::Seq, &mut out, 3, rows);
        assert_eq!(calls.load(Ordering::SeqCst), 4);
    }
}
