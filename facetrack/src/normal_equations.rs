//! Accumulating and solving the normal equations of eq. (13)/(14).
//!
//! Every usable pixel `u` of camera `c` contributes one row `g = ∇I(u)ᵀ A_{u,c}` (see
//! [`crate::jacobian`]) and one residual `r = J(u) − I(u)`. With robust weights `w(r)` the
//! Gauss-Newton system of eq. (14) in least-squares form is
//!
//! ```text
//! (Σ w gᵀg + μ diag(Σ w gᵀg)) θ = Σ w gᵀ r
//! ```
//!
//! (`μ` the Levenberg-Marquardt damping). Rows are accumulated per camera in pixel order and the
//! per-camera sums are added in camera order, so the result does not depend on the thread count.

use crate::config::RobustLoss;

/// A dense symmetric system `H θ = b` of dimension `n` (upper triangle of `H` used).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NormalEquations {
    /// Dimension `6 + K`.
    pub n: usize,
    /// `H`, row-major `n × n` (only the upper triangle is accumulated; see [`Self::symmetrize`]).
    pub h: Vec<f64>,
    /// Right-hand side `b`.
    pub b: Vec<f64>,
    /// Robust cost `Σ ρ(r)`.
    pub cost: f64,
    /// Sum of squared residuals.
    pub sse: f64,
    /// Residuals below the inlier threshold.
    pub inliers: usize,
    /// Rows accumulated.
    pub count: usize,
}

impl NormalEquations {
    /// A zero system of dimension `n`.
    #[must_use]
    pub fn new(n: usize) -> Self {
        NormalEquations {
            n,
            h: vec![0.0; n * n],
            b: vec![0.0; n],
            ..Default::default()
        }
    }

    /// Resets to zero with dimension `n` (keeps the allocation).
    pub fn reset(&mut self, n: usize) {
        self.n = n;
        self.h.clear();
        self.h.resize(n * n, 0.0);
        self.b.clear();
        self.b.resize(n, 0.0);
        self.cost = 0.0;
        self.sse = 0.0;
        self.inliers = 0;
        self.count = 0;
    }

    /// Accumulates rows `g` (stride `n`, one per residual) with robust weights at scale `s`.
    ///
    /// # Panics
    /// When `rows.len() != residuals.len() * n` (a broken contract).
    pub fn accumulate(
        &mut self,
        rows: &[f64],
        residuals: &[f64],
        loss: &RobustLoss,
        s: f64,
        inlier_threshold: f64,
    ) {
        let n = self.n;
        assert_eq!(rows.len(), residuals.len() * n, "one row of n per residual");
        for (g, &r) in rows.chunks_exact(n).zip(residuals) {
            let w = loss.weight(r, s);
            self.cost += loss.rho(r, s);
            self.sse += r * r;
            self.inliers += usize::from(r.abs() < inlier_threshold);
            self.count += 1;
            if w == 0.0 {
                continue;
            }
            for i in 0..n {
                let wg = w * g[i];
                self.b[i] += wg * r;
                let hi = &mut self.h[i * n..(i + 1) * n];
                for j in i..n {
                    hi[j] += wg * g[j];
                }
            }
        }
    }

    /// Adds another system (same dimension) into this one.
    pub fn add(&mut self, other: &NormalEquations) {
        for (a, b) in self.h.iter_mut().zip(&other.h) {
            *a += b;
        }
        for (a, b) in self.b.iter_mut().zip(&other.b) {
            *a += b;
        }
        self.cost += other.cost;
        self.sse += other.sse;
        self.inliers += other.inliers;
        self.count += other.count;
    }

    /// Copies the upper triangle of `H` into the lower one.
    pub fn symmetrize(&mut self) {
        let n = self.n;
        for i in 0..n {
            for j in 0..i {
                self.h[i * n + j] = self.h[j * n + i];
            }
        }
    }

    /// Mean robust cost per row (`∞` without rows).
    #[must_use]
    pub fn mean_cost(&self) -> f64 {
        if self.count == 0 {
            f64::INFINITY
        } else {
            self.cost / self.count as f64
        }
    }

    /// Solves `(H + μ diag H + ε I) θ = b` into `theta`; see [`solve_damped`].
    pub fn solve_damped_into(&self, mu: f64, theta: &mut [f64], work: &mut Vec<f64>) -> bool {
        solve_damped(&self.h, &self.b, self.n, mu, theta, work)
    }
}

/// Solves `(H + μ diag H + ε I) θ = b` by Cholesky, `H` symmetric `n × n` row-major (full), with
/// `ε = 1e-12 · trace(H)/n` keeping directions that no pixel observes at zero. Returns `false`
/// when the matrix is not positive definite or the solution is not finite.
///
/// # Panics
/// When `h`, `b` or `theta` have the wrong length (a broken contract).
pub fn solve_damped(
    h: &[f64],
    b: &[f64],
    n: usize,
    mu: f64,
    theta: &mut [f64],
    work: &mut Vec<f64>,
) -> bool {
    assert_eq!(h.len(), n * n, "H is n × n");
    assert_eq!(b.len(), n, "b has n entries");
    assert_eq!(theta.len(), n, "θ has n entries");
    work.clear();
    work.extend_from_slice(h);
    let trace: f64 = (0..n).map(|i| h[i * n + i]).sum();
    let eps = 1e-12 * (trace / n.max(1) as f64).max(f64::MIN_POSITIVE);
    for i in 0..n {
        work[i * n + i] += mu * h[i * n + i] + eps;
    }
    // In-place Cholesky L Lᵀ (lower triangle).
    for j in 0..n {
        let mut d = work[j * n + j];
        for k in 0..j {
            d -= work[j * n + k] * work[j * n + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        work[j * n + j] = d;
        for i in j + 1..n {
            let mut s = work[i * n + j];
            for k in 0..j {
                s -= work[i * n + k] * work[j * n + k];
            }
            work[i * n + j] = s / d;
        }
    }
    // Forward then backward substitution.
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= work[i * n + k] * theta[k];
        }
        theta[i] = s / work[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = theta[i];
        for k in i + 1..n {
            s -= work[k * n + i] * theta[k];
        }
        theta[i] = s / work[i * n + i];
    }
    theta.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn cholesky_solves_spd_systems(vals in proptest::collection::vec(-1.0f64..1.0, 49), rhs in proptest::collection::vec(-1.0f64..1.0, 7)) {
            // H = MᵀM + I is symmetric positive definite.
            let n = 7;
            let mut h = vec![0.0; n * n];
            for i in 0..n { for j in 0..n {
                h[i * n + j] = (0..n).map(|k| vals[k * n + i] * vals[k * n + j]).sum::<f64>() + if i == j { 1.0 } else { 0.0 };
            }}
            let mut theta = vec![0.0; n];
            let mut work = Vec::new();
            prop_assert!(solve_damped(&h, &rhs, n, 0.0, &mut theta, &mut work));
            for i in 0..n {
                let hx: f64 = (0..n).map(|j| h[i * n + j] * theta[j]).sum();
                prop_assert!((hx - rhs[i]).abs() < 1e-8);
            }
        }
    }

    #[test]
    fn weighted_accumulation_matches_the_explicit_sum() {
        let rows = [1.0, 2.0, 0.5, -1.0];
        let res = [0.1, 1.0];
        let loss = RobustLoss::Huber { k: 1.0 };
        let mut ne = NormalEquations::new(2);
        ne.accumulate(&rows, &res, &loss, 0.2, 0.5);
        ne.symmetrize();
        // First residual inside the threshold (w = 1), second outside (w = 0.2 / 1.0).
        let w2 = 0.2;
        assert_relative_eq!(ne.h[0], 1.0 + w2 * 0.25, epsilon = 1e-12);
        assert_relative_eq!(ne.h[1], 2.0 + w2 * -0.5, epsilon = 1e-12);
        assert_relative_eq!(ne.h[2], ne.h[1], epsilon = 1e-12);
        assert_relative_eq!(ne.b[1], 2.0 * 0.1 - w2, epsilon = 1e-12);
        assert_eq!(ne.inliers, 1);
        let mut theta = [0.0; 2];
        let mut work = Vec::new();
        // A system that observes nothing gives a zero step, not garbage.
        let sing = NormalEquations::new(2);
        assert!(sing.solve_damped_into(0.0, &mut theta, &mut work));
        assert_relative_eq!(theta[0], 0.0);
        assert_relative_eq!(theta[1], 0.0);
        // A negative-definite matrix is refused.
        assert!(!solve_damped(
            &[-1.0],
            &[1.0],
            1,
            0.0,
            &mut theta[..1],
            &mut work
        ));
    }
}
