//! Frames first: the background registration pauses while a frame is being made.
//!
//! On a machine with few cores (two, hyper-threads of one core on many virtual machines) a
//! registration on the other core slows the frame's memory-bound kernels about twofold even at
//! the system's idle priority: the two share the core's execution units, caches and memory
//! bandwidth, which no scheduling priority apportions. A [`FrameGate`] lets the frame thread
//! say "a frame is being made": while any [`GateHold`] lives, the background worker stops at
//! its next *checkpoint* — every band of rows of facecore's kernels and of the registration's
//! data term, every conjugate-gradient iteration —
//! and sleeps until the last hold is dropped. A checkpoint is an atomic load when the gate is
//! open; at 1024² the worker reaches one within about a millisecond.
//!
//! The worker's work is the same computation whether it pauses or not (pausing only delays
//! it), so the blenders are the same bits. A thread that waits for the worker itself (a frame
//! that needs a registration the worker is making) lets it through with [`FrameGate::bypass`].
//!
//! The checkpoints are facecore's yield points ([`facecore::par::with_yield_hook`]; every band
//! of rows of its kernels is one), installed on the worker's thread; the kernels' parallel
//! loops run on that same thread (the worker's one-thread pool,
//! [`crate::BackgroundPriority::Idle`] and [`crate::BackgroundPriority::Low`]). Work on any
//! other thread — the caller's, rayon's global pool with
//! [`crate::BackgroundPriority::Normal`] — never pauses.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};

/// Holds and bypasses in force.
#[derive(Debug, Default)]
struct Counts {
    holds: usize,
    bypasses: usize,
}

impl Counts {
    /// Whether a checkpoint pauses.
    fn closed(&self) -> bool {
        self.holds > 0 && self.bypasses == 0
    }
}

#[derive(Debug, Default)]
struct Inner {
    /// `holds > 0 && bypasses == 0`, read without the lock by every checkpoint.
    closed: AtomicBool,
    counts: Mutex<Counts>,
    opened: Condvar,
}

impl Inner {
    fn lock(&self) -> MutexGuard<'_, Counts> {
        // Every update is one increment or decrement, so a poisoned lock is still consistent.
        self.counts.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn update(&self, f: impl FnOnce(&mut Counts)) {
        let mut c = self.lock();
        f(&mut c);
        let closed = c.closed();
        self.closed.store(closed, Ordering::Release);
        drop(c);
        if !closed {
            self.opened.notify_all();
        }
    }

    fn wait_open(&self) {
        if !self.closed.load(Ordering::Acquire) {
            return;
        }
        let mut c = self.lock();
        while c.closed() {
            c = self.opened.wait(c).unwrap_or_else(PoisonError::into_inner);
        }
    }
}

/// The gate between a player's frames and its background registrations (module docs).
/// Clones share one gate.
#[derive(Debug, Clone, Default)]
pub struct FrameGate {
    inner: Arc<Inner>,
}

impl FrameGate {
    /// A new, open gate.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Pauses the background work at its next checkpoint until the returned hold (and every
    /// other one) is dropped. Holds nest.
    #[must_use = "the gate reopens when the hold is dropped"]
    pub fn hold(&self) -> GateHold {
        self.inner.update(|c| c.holds += 1);
        GateHold {
            gate: self.clone(),
            bypass: false,
        }
    }

    /// Lets the background work through, whatever holds are in force, until the returned
    /// guard is dropped: for a thread about to wait for that work.
    #[must_use = "the bypass ends when the guard is dropped"]
    pub fn bypass(&self) -> GateHold {
        self.inner.update(|c| c.bypasses += 1);
        GateHold {
            gate: self.clone(),
            bypass: true,
        }
    }

    /// Whether a checkpoint would pause now.
    #[must_use]
    pub fn is_closed(&self) -> bool {
        self.inner.closed.load(Ordering::Acquire)
    }
}

/// A hold or a bypass of a [`FrameGate`]; dropping it ends it.
#[derive(Debug)]
pub struct GateHold {
    gate: FrameGate,
    bypass: bool,
}

impl Drop for GateHold {
    fn drop(&mut self) {
        if self.bypass {
            self.gate.inner.update(|c| c.bypasses -= 1);
        } else {
            self.gate.inner.update(|c| c.holds -= 1);
        }
    }
}

/// Runs `f` with the yield points of the calling thread ([`facecore::par::yield_point`]: every
/// band of rows of facecore's kernels, every band of the registration's data term and every
/// conjugate-gradient iteration) obeying `gate`: a yield point returns at once while the gate
/// is open, otherwise when it opens.
pub(crate) fn scoped<T>(gate: &FrameGate, f: impl FnOnce() -> T) -> T {
    let inner = Arc::clone(&gate.inner);
    facecore::par::with_yield_hook(Arc::new(move || inner.wait_open()), f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;
    use std::time::Duration;

    #[test]
    fn a_checkpoint_waits_while_held_and_passes_when_bypassed_or_outside_a_scope() {
        let gate = FrameGate::new();
        // Outside a scope a checkpoint never waits, held or not.
        let hold = gate.hold();
        facecore::par::yield_point();
        assert!(gate.is_closed());

        let passed = Arc::new(AtomicUsize::new(0));
        let (g, p) = (gate.clone(), Arc::clone(&passed));
        let worker = std::thread::spawn(move || {
            scoped(&g, || {
                facecore::par::yield_point();
                p.fetch_add(1, Ordering::SeqCst);
                facecore::par::yield_point();
                p.fetch_add(1, Ordering::SeqCst);
            });
        });
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(passed.load(Ordering::SeqCst), 0, "held: the worker waits");
        // Nested holds: dropping one of two keeps the gate closed.
        let second = gate.hold();
        drop(hold);
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(passed.load(Ordering::SeqCst), 0);
        {
            let _b = gate.bypass();
            assert!(!gate.is_closed());
            while passed.load(Ordering::SeqCst) < 2 {
                std::thread::yield_now();
            }
        }
        assert!(
            gate.is_closed(),
            "the hold is back in force after the bypass"
        );
        drop(second);
        assert!(!gate.is_closed());
        worker.join().expect("worker");
    }
}
