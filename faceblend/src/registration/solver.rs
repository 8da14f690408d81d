//! The Gauss-Newton step of eq. (21): the sparse normal equations on the control mesh and
//! their conjugate-gradient solve.
//!
//! Each step solves `(GᵀG + μ DᵀD ⊗ I₂ + E) δ = Gᵀ r − μ (DᵀD ⊗ I₂) Φ`, where `G` is the
//! per-texel Jacobian of the data term (gathered per triangle by the data term's pass), `D` the
//! control mesh's second differences along its edge directions (the mesh Laplacian split by
//! direction, [`ControlMesh::bending_energy2`]) and `E` the Levenberg-Marquardt damping of
//! [`System::damp`]. `GᵀG` lives in 2 × 2 vertex blocks on the mesh's edge pattern, fixed once
//! per registration; the regulariser is applied matrix-free.

#[cfg(feature = "rayon")]
use std::sync::RwLock;
#[cfg(feature = "rayon")]
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Mutex, PoisonError};

use crate::control_mesh::ControlMesh;
use facecore::Par;

/// Damping floor of the Gauss-Newton step, relative to the mean data diagonal. 0.25 (until
/// 2026-12-15) held the vertices of flat, textureless regions back so much that five steps a
/// level left them far from the fixed point: on OpenCV's own `flow.py` pair (astronaut, ≤ 5 px
/// field; `benches/peer_pair.py`) the end-point error was 0.345 px against DIS medium's 0.187.
/// At 0.01 it is 0.134 px (0.03: 0.150, 0.1: 0.221), the known-warp test pairs gain 8–20 %, the
/// conjugate-gradient solves take about twice the iterations (registration ≈ 1.2× the time).
const DAMPING_FLOOR: f64 = 0.01;

/// Packed upper-triangle index of `(p, q)` in a symmetric 6 × 6 (row-major, `p ≤ q`).
const fn sym_table() -> [[usize; 6]; 6] {
    let mut t = [[0usize; 6]; 6];
    let mut k = 0;
    let mut p = 0;
    while p < 6 {
        let mut q = p;
        while q < 6 {
            t[p][q] = k;
            t[q][p] = k;
            k += 1;
            q += 1;
        }
        p += 1;
    }
    t
}

pub(super) const SYM: [[usize; 6]; 6] = sym_table();
/// Per-triangle accumulator: 21 packed `GᵀG` entries, 6 `Gᵀr` entries.
pub(super) const ACC: usize = 27;

/// The normal-equation system with a pattern fixed once per registration.
///
/// The matrix is `A + μ DᵀD ⊗ I₂`: the data part `A` (`GᵀG` plus the damping) is stored as
/// 2 × 2 blocks, one per vertex and each of its (up to 6) triangle neighbours, in block rows by
/// vertex (the value of scalar entry `(2u + a, 2v + b)` sits at `4k + 2a + b` for block `k`);
/// `DᵀD` is kept as its values on that pattern and its couplings two edges apart, which a
/// solve adds to the data blocks ([`Operator`]).
pub(super) struct System {
    /// Unknowns, `2 · vertices`.
    pub(super) n: usize,
    /// Per vertex, the range of its blocks (`vertices + 1` entries).
    bptr: Vec<usize>,
    /// Column vertex of each block.
    bcol: Vec<u32>,
    /// Value positions of the 6 × 6 block of every triangle.
    tri_pos: Vec<[u32; 36]>,
    /// Value position of each unknown's diagonal entry.
    diag_pos: Vec<usize>,
    /// `(DᵀD)_uv` of each block of the pattern (both components alike).
    reg_near: Vec<f64>,
    /// Per vertex, the range of its couplings to the vertices two edges away (`vertices + 1`
    /// entries), which only `DᵀD` has.
    fptr: Vec<usize>,
    /// Column vertex of each such coupling.
    fcol: Vec<u32>,
    /// `(DᵀD)_uv` of each such coupling.
    reg_far: Vec<f64>,
    /// The mesh, whose stencils apply `D` and `Dᵀ`.
    mesh: ControlMesh,
    /// Taken by a solve and given back.
    buffers: Mutex<SolveBuffers>,
}

/// The buffers of a solve, kept between the solves of a registration (a 1024² registration
/// solves seven times; fresh buffers of this size come from the system, page by page, each
/// time).
#[derive(Default)]
struct SolveBuffers {
    near: Vec<[[f64; 2]; 2]>,
    far: Vec<f64>,
    inv: Vec<[f64; 4]>,
    /// The conjugate-gradient vectors `r`, `z`, `p`, `A p`.
    cg: [Vec<f64>; 4],
}

/// `A + μ DᵀD ⊗ I₂` with its values assembled for one solve: the data blocks with `μ DᵀD`
/// added to their diagonals, and `μ DᵀD`'s couplings two edges away.
struct Operator<'a> {
    sys: &'a System,
    /// Per block its columns `[[a₀₀, a₁₀], [a₀₁, a₁₁]]`.
    near: Vec<[[f64; 2]; 2]>,
    far: Vec<f64>,
}

impl Operator<'_> {
    /// `y = (A + μ DᵀD ⊗ I₂) x`, gathered row by row.
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        self.apply_rows(x, 0, y);
    }

    /// The rows of vertices `v0 ..` of [`Operator::apply`] into `y` (two values a vertex).
    fn apply_rows(&self, x: &[f64], v0: usize, y: &mut [f64]) {
        let sys = self.sys;
        for (dv, yu) in y.chunks_exact_mut(2).enumerate() {
            let u = v0 + dv;
            // The blocks' columns times `x_v`'s components, summed apart (`s` the first
            // column's, `t` the second's), so the adds do not wait on each other and each pair
            // is one vector operation.
            let (mut s, mut t) = ([0.0f64; 2], [0.0f64; 2]);
            let (k0, k1) = (sys.bptr[u], sys.bptr[u + 1]);
            for (b, &v) in self.near[k0..k1].iter().zip(&sys.bcol[k0..k1]) {
                let v = 2 * v as usize;
                let xv = [x[v], x[v + 1]];
                s[0] += b[0][0] * xv[0];
                s[1] += b[0][1] * xv[0];
                t[0] += b[1][0] * xv[1];
                t[1] += b[1][1] * xv[1];
            }
            let (f0, f1) = (sys.fptr[u], sys.fptr[u + 1]);
            for (&k, &v) in self.far[f0..f1].iter().zip(&sys.fcol[f0..f1]) {
                let v = 2 * v as usize;
                let xv = [x[v], x[v + 1]];
                s[0] += k * xv[0];
                t[1] += k * xv[1];
            }
            yu[0] = s[0] + t[0];
            yu[1] = s[1] + t[1];
        }
    }
}

impl System {
    pub(super) fn new(mesh: &ControlMesh) -> Self {
        let nv = mesh.vertex_count();
        // Every vertex pair of a triangle is a vertex and one of its edge neighbours, which
        // is the pattern of L.
        let (bptr, bcol) = mesh.laplacian_pattern();
        let find = |u: usize, v: usize| -> usize {
            let s = &bcol[bptr[u]..bptr[u + 1]];
            let k = s.binary_search(&(v as u32)).unwrap_or(0);
            debug_assert!(
                s.get(k) == Some(&(v as u32)),
                "triangle pair in the pattern"
            );
            bptr[u] + k
        };
        let tri_pos = (0..mesh.triangle_count())
            .map(|t| {
                let vs = mesh.triangle(t);
                let mut pos = [0u32; 36];
                for pv in 0..3 {
                    for qv in 0..3 {
                        let k = find(vs[pv], vs[qv]);
                        for (a, b) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                            pos[(2 * pv + a) * 6 + 2 * qv + b] = (4 * k + 2 * a + b) as u32;
                        }
                    }
                }
                pos
            })
            .collect();
        let diag_pos = (0..2 * nv)
            .map(|i| 4 * find(i / 2, i / 2) + 3 * (i % 2))
            .collect();
        // DᵀD: each second difference `(a, v, b)` with coefficients `(1, −2, 1)` adds their
        // outer product; `(a, v)` and `(v, b)` are edge neighbours (the pattern), `(a, b)` two
        // edges apart.
        let mut reg_near = vec![0.0; bcol.len()];
        let far_of = |u: usize| mesh.far_neighbours(u);
        let mut fptr = Vec::with_capacity(nv + 1);
        let mut fcol = Vec::with_capacity(6 * nv);
        fptr.push(0);
        for u in 0..nv {
            fcol.extend(far_of(u).into_iter().flatten().map(|v| v as u32));
            fptr.push(fcol.len());
        }
        let mut reg_far = vec![0.0; fcol.len()];
        mesh.for_each_second_difference_of_vertices(|a, v, b| {
            let (idx, c) = ([a, v, b], [1.0, -2.0, 1.0]);
            for p in 0..3 {
                for q in 0..3 {
                    if p + q == 2 && p != 1 {
                        // `(a, b)` or `(b, a)`: two edges apart.
                        let (u, w) = (idx[p], idx[q]);
                        let s = &fcol[fptr[u]..fptr[u + 1]];
                        let k = s.binary_search(&(w as u32)).unwrap_or(0);
                        debug_assert_eq!(s.get(k), Some(&(w as u32)), "far pair in the pattern");
                        reg_far[fptr[u] + k] += c[p] * c[q];
                    } else {
                        reg_near[find(idx[p], idx[q])] += c[p] * c[q];
                    }
                }
            }
        });
        System {
            n: 2 * nv,
            bptr,
            bcol,
            tri_pos,
            diag_pos,
            reg_near,
            fptr,
            fcol,
            reg_far,
            mesh: mesh.clone(),
            buffers: Mutex::default(),
        }
    }

    /// Sums a pass's per-triangle normal equations (`acc[band][triangle of the band's cell
    /// row]`, 21 packed `GᵀG` entries then 6 `Gᵀr` entries, for the bands' cell rows `i` of
    /// `(i, first row, end row)`) into the block values `data` and the right-hand side `rhs`,
    /// both overwritten.
    pub(super) fn gather(
        &self,
        bands: &[(usize, usize, usize)],
        acc: &[Vec<[f64; ACC]>],
        data: &mut [f64],
        rhs: &mut [f64],
    ) {
        data.iter_mut().for_each(|d| *d = 0.0);
        rhs.iter_mut().for_each(|v| *v = 0.0);
        let cx = self.mesh.cols() - 1;
        for (&(i, _, _), acc) in bands.iter().zip(acc) {
            for (tl, a) in acc.iter().enumerate().take(2 * cx) {
                if a[0] == 0.0 && a[3] == 0.0 && a[5] == 0.0 && a[6] == 0.0 {
                    // No texel (or no gradient) in this triangle.
                    if a.iter().all(|&v| v == 0.0) {
                        continue;
                    }
                }
                let t = 2 * i * cx + tl;
                let pos = &self.tri_pos[t];
                for p in 0..6 {
                    for q in 0..6 {
                        data[pos[p * 6 + q] as usize] += a[SYM[p][q]];
                    }
                }
                let vs = self.mesh.triangle(t);
                for p in 0..6 {
                    rhs[2 * vs[p / 2] + p % 2] += a[21 + p];
                }
            }
        }
    }

    /// Levenberg-Marquardt damping of the step where a vertex collects little data (outside
    /// the mask, flat texture): its diagonal in `data` is raised to a floor of
    /// [`DAMPING_FLOOR`] times the mean data diagonal. It changes the path, not the fixed point
    /// (it acts on `δ`, not on `Φ`), and keeps the conjugate-gradient solve well conditioned.
    pub(super) fn damp(&self, data: &mut [f64]) {
        let data_diag: Vec<f64> = self.diag_pos.iter().map(|&k| data[k]).collect();
        let mean_data = data_diag.iter().sum::<f64>() / self.n as f64;
        let floor = DAMPING_FLOOR * mean_data;
        for (&k, &d) in self.diag_pos.iter().zip(&data_diag) {
            data[k] += (floor - d).max(0.0) + 1e-9 * mean_data;
        }
    }

    /// Number of data values (4 per block).
    pub(super) fn data_len(&self) -> usize {
        4 * self.bcol.len()
    }

    /// `y = (DᵀD ⊗ I₂) x`.
    pub(super) fn apply_reg(&self, x: &[f64], y: &mut [f64]) {
        self.mesh.apply_bending2(x, y);
    }

    /// The operator `A + μ DᵀD ⊗ I₂` of the data block values `data`.
    #[cfg(test)]
    fn operator(&self, data: &[f64], mu: f64) -> Operator<'_> {
        self.operator_in(data, mu, Vec::new(), Vec::new())
    }

    /// [`System::operator`] in the buffers `near` and `far`.
    fn operator_in(
        &self,
        data: &[f64],
        mu: f64,
        mut near: Vec<[[f64; 2]; 2]>,
        mut far: Vec<f64>,
    ) -> Operator<'_> {
        near.clear();
        near.extend(
            data.chunks_exact(4)
                .zip(&self.reg_near)
                .map(|(b, &k)| [[b[0] + mu * k, b[2]], [b[1], b[3] + mu * k]]),
        );
        far.clear();
        far.extend(self.reg_far.iter().map(|&k| mu * k));
        Operator {
            sys: self,
            near,
            far,
        }
    }

    /// `‖D Φ‖²` over both components, with `tmp` for `Φ` flattened.
    pub(super) fn reg_energy(&self, phi: &[[f64; 2]], tmp: &mut Vec<f64>) -> f64 {
        tmp.clear();
        tmp.extend(phi.iter().flat_map(|v| [v[0], v[1]]));
        self.mesh.bending_energy2(tmp)
    }

    /// Preconditioned conjugate gradients on `(A + μ DᵀD ⊗ I₂) x = b` from `x = 0`, to the
    /// relative residual `tol` or `max_it` iterations; returns the iterations. With `par` =
    /// [`Par::Rayon`] and two threads or more in rayon's pool, a helper thread shares the
    /// products (`with_helper`).
    pub(super) fn solve(
        &self,
        data: &[f64],
        mu: f64,
        b: &[f64],
        x: &mut [f64],
        (tol, max_it): (f64, usize),
        par: Par,
    ) -> usize {
        let n = self.n;
        let mut bufs =
            std::mem::take(&mut *self.buffers.lock().unwrap_or_else(PoisonError::into_inner));
        let op = self.operator_in(
            data,
            mu,
            std::mem::take(&mut bufs.near),
            std::mem::take(&mut bufs.far),
        );
        // Block-Jacobi: the inverse of each vertex's 2 × 2 diagonal block of the operator (the
        // x–y coupling of its texels' gradients), or of its diagonal where the block is not
        // definite.
        let mut inv = std::mem::take(&mut bufs.inv);
        inv.clear();
        inv.extend(self.diag_pos.iter().step_by(2).map(|&k| {
            let [[a00, a10], [a01, a11]] = op.near[k / 4];
            let det = a00 * a11 - a01 * a10;
            if a00 > 0.0 && a11 > 0.0 && det > 1e-12 * a00 * a11 {
                [a11 / det, -a01 / det, -a10 / det, a00 / det]
            } else {
                let d = |a: f64| if a > 0.0 { 1.0 / a } else { 1.0 };
                [d(a00), 0.0, 0.0, d(a11)]
            }
        }));
        // z = M⁻¹ r, returning rᵀz (the sums of `dot`, in its order, fused into the pass).
        let precondition = |r: &[f64], z: &mut [f64]| -> f64 {
            let block = |zu: &mut [f64], ru: &[f64], m: &[f64; 4]| {
                zu[0] = m[0] * ru[0] + m[1] * ru[1];
                zu[1] = m[2] * ru[0] + m[3] * ru[1];
            };
            let mut s = [0.0f64; 4];
            let (zc, rc) = (z.chunks_exact_mut(4), r.chunks_exact(4));
            let tail = rc.remainder();
            let mut vs = inv.chunks_exact(2);
            let mut zc = zc;
            for ((zq, rq), m) in (&mut zc).zip(rc).zip(&mut vs) {
                block(&mut zq[..2], &rq[..2], &m[0]);
                block(&mut zq[2..], &rq[2..], &m[1]);
                for k in 0..4 {
                    s[k] += rq[k] * zq[k];
                }
            }
            let zt = zc.into_remainder();
            let mut t = 0.0;
            if let (Some(m), false) = (vs.remainder().first(), tail.is_empty()) {
                block(zt, tail, m);
                t = tail.iter().zip(zt.iter()).map(|(a, b)| a * b).sum();
            }
            (s[0] + s[1]) + (s[2] + s[3]) + t
        };
        let vecs = &mut bufs.cg;
        let its = match helper_split(par, n) {
            #[cfg(feature = "rayon")]
            Some(half) => with_helper(&op, half, |apply| {
                cg(b, x, (tol, max_it), vecs, &precondition, apply)
            }),
            _ => cg(b, x, (tol, max_it), vecs, &precondition, &mut |p, ap| {
                op.apply(p, ap)
            }),
        };
        (bufs.near, bufs.far) = (op.near, op.far);
        bufs.inv = inv;
        *self.buffers.lock().unwrap_or_else(PoisonError::into_inner) = bufs;
        its
    }
}

/// Preconditioned conjugate gradients on `A x = b` from `x = 0`, with `apply(p, A p)` and
/// `precondition(r, z)`; returns the iterations.
fn cg(
    b: &[f64],
    x: &mut [f64],
    (tol, max_it): (f64, usize),
    [r, z, p, ap]: &mut [Vec<f64>; 4],
    precondition: &dyn Fn(&[f64], &mut [f64]) -> f64,
    apply: &mut dyn FnMut(&mut Vec<f64>, &mut [f64]),
) -> usize {
    let n = b.len();
    x.iter_mut().for_each(|v| *v = 0.0);
    r.clear();
    r.extend_from_slice(b);
    let bnorm = dot(b, b).sqrt();
    if bnorm == 0.0 {
        return 0;
    }
    z.resize(n, 0.0);
    let mut rz = precondition(r, z);
    p.clear();
    p.extend_from_slice(z);
    ap.resize(n, 0.0);
    for it in 0..max_it {
        facecore::par::yield_point();
        apply(p, ap);
        let pap = dot(p, ap);
        if pap <= 0.0 || !pap.is_finite() {
            return it;
        }
        let alpha = rz / pap;
        // x += α p, r −= α A p, and rᵀr in `dot`'s order, in one pass.
        let mut s = [0.0f64; 4];
        let mut xc = x.chunks_exact_mut(4);
        let mut rc = r.chunks_exact_mut(4);
        let (pc, ac) = (p.chunks_exact(4), ap.chunks_exact(4));
        let (pt, at) = (pc.remainder(), ac.remainder());
        for ((xq, rq), (pq, aq)) in (&mut xc).zip(&mut rc).zip(pc.zip(ac)) {
            for k in 0..4 {
                xq[k] += alpha * pq[k];
                rq[k] -= alpha * aq[k];
                s[k] += rq[k] * rq[k];
            }
        }
        let (xt, rt) = (xc.into_remainder(), rc.into_remainder());
        for ((xi, ri), (pi, ai)) in xt.iter_mut().zip(rt.iter_mut()).zip(pt.iter().zip(at)) {
            *xi += alpha * pi;
            *ri -= alpha * ai;
        }
        let rr = (s[0] + s[1]) + (s[2] + s[3]) + rt.iter().map(|v| v * v).sum::<f64>();
        if rr.sqrt() <= tol * bnorm {
            return it + 1;
        }
        let rz_new = precondition(r, z);
        let beta = rz_new / rz;
        rz = rz_new;
        for (pi, zi) in p.iter_mut().zip(z.iter()) {
            *pi = zi + beta * *pi;
        }
    }
    max_it
}

/// Smallest system whose products a second thread shares: below it the hand-over costs
/// about what it saves.
#[cfg(feature = "rayon")]
const TWO_THREADS_MIN_UNKNOWNS: usize = 2048;

/// Where a solve of `n` unknowns with `par` splits its products' rows with a second thread
/// (a vertex boundary), if it does: with [`Par::Rayon`], when rayon's pool (the caller's, e.g.
/// the player's one-thread pool) has two threads or more.
fn helper_split(par: Par, n: usize) -> Option<usize> {
    #[cfg(feature = "rayon")]
    {
        let two = par == Par::Rayon && n >= TWO_THREADS_MIN_UNKNOWNS;
        (two && rayon::current_num_threads() >= 2).then_some(n / 4 * 2)
    }
    #[cfg(not(feature = "rayon"))]
    {
        let _ = (par, n);
        None
    }
}

/// Runs `f` with an `apply(p, A p)` whose rows from unknown `half` on (a vertex boundary) a
/// helper on rayon's pool may compute, beside the calling thread's rows before it.
///
/// A solve's products come one after another, each about 0.1 ms at 1024²: waking a pool's
/// thread for each (a futex round trip and two context switches) took what the split saved,
/// so the helper is one job of the pool for the solve's duration, spinning on an epoch
/// counter. Whoever claims a product's upper rows first computes them: when the pool's
/// threads are busy elsewhere the caller does them itself, so the solve never waits on a
/// helper that has not started, and a helper left waiting too long (its caller paused)
/// leaves. Each row is summed by one thread, in the same order as
/// serially, so the result is the same bit for bit.
#[cfg(feature = "rayon")]
fn with_helper<T>(
    op: &Operator<'_>,
    half: usize,
    f: impl FnOnce(&mut dyn FnMut(&mut Vec<f64>, &mut [f64])) -> T,
) -> T {
    let n = op.sys.n;
    // `p` moves in and out of the slot (a pointer swap); the helper's rows come back in `hi`.
    let slot = RwLock::new(Vec::new());
    let hi = Mutex::new(vec![0.0; n - half]);
    // The product published, the last one whose upper rows were claimed, the last one whose
    // upper rows the helper finished.
    let (epoch, claim, done) = (AtomicU64::new(0), AtomicU64::new(0), AtomicU64::new(0));
    let stop = AtomicBool::new(false);
    rayon::in_place_scope(|sc| {
        sc.spawn(|_| {
            let mut seen = 0;
            loop {
                let ready = || epoch.load(Ordering::Acquire) > seen || stop.load(Ordering::Acquire);
                if !spin_until_or(HELPER_PATIENCE, ready) {
                    break;
                }
                let e = epoch.load(Ordering::Acquire);
                if e == seen {
                    break;
                }
                seen = e;
                if claim
                    .compare_exchange(e - 1, e, Ordering::AcqRel, Ordering::Acquire)
                    .is_ok()
                {
                    let p = slot.read().unwrap_or_else(PoisonError::into_inner);
                    let mut h = hi.lock().unwrap_or_else(PoisonError::into_inner);
                    op.apply_rows(&p, half / 2, &mut h);
                    drop((p, h));
                    done.store(e, Ordering::Release);
                }
            }
        });
        let mut e = 0;
        let mut apply = |p: &mut Vec<f64>, ap: &mut [f64]| {
            std::mem::swap(
                &mut *slot.write().unwrap_or_else(PoisonError::into_inner),
                p,
            );
            e += 1;
            epoch.store(e, Ordering::Release);
            {
                let pv = slot.read().unwrap_or_else(PoisonError::into_inner);
                let (lo, up) = ap.split_at_mut(half);
                op.apply_rows(&pv, 0, lo);
                if claim
                    .compare_exchange(e - 1, e, Ordering::AcqRel, Ordering::Acquire)
                    .is_ok()
                {
                    // The helper has not taken them: the caller's own.
                    op.apply_rows(&pv, half / 2, up);
                } else {
                    spin_until(|| done.load(Ordering::Acquire) == e);
                    up.copy_from_slice(&hi.lock().unwrap_or_else(PoisonError::into_inner));
                }
            }
            std::mem::swap(
                &mut *slot.write().unwrap_or_else(PoisonError::into_inner),
                p,
            );
        };
        let out = f(&mut apply);
        stop.store(true, Ordering::Release);
        out
    })
}

/// Spins until `ready`, yielding the core after a while.
#[cfg(feature = "rayon")]
fn spin_until(mut ready: impl FnMut() -> bool) {
    while !spin_until_or(u32::MAX, &mut ready) {}
}

/// Spins until `ready` and returns true, yielding the core after a while; false after
/// `patience` yields without it.
#[cfg(feature = "rayon")]
fn spin_until_or(patience: u32, mut ready: impl FnMut() -> bool) -> bool {
    let (mut spins, mut yields) = (0u32, 0u32);
    while !ready() {
        if spins < 1 << 14 {
            std::hint::spin_loop();
            spins += 1;
        } else if yields < patience {
            std::thread::yield_now();
            yields += 1;
        } else {
            return false;
        }
    }
    true
}

/// Yields the helper of a solve makes waiting for a product before it leaves (the caller then
/// computes every row): a caller paused between products (e.g. by the player's frame gate,
/// [`facecore::par::yield_point`]) does not keep a pool thread spinning. Products come every
/// few tens of microseconds, inside the spinning phase.
#[cfg(feature = "rayon")]
const HELPER_PATIENCE: u32 = 1000;

/// `aᵀb`, in four interleaved partial sums (independent adds, which also vectorise), added
/// in a fixed order.
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut s = [0.0f64; 4];
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            s[k] += x[k] * y[k];
        }
    }
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_symmetric_table_is_a_bijection() {
        let mut seen = [false; 21];
        for p in 0..6 {
            for q in p..6 {
                assert!(!seen[SYM[p][q]]);
                seen[SYM[p][q]] = true;
            }
        }
        assert!(seen.iter().all(|&s| s));
    }

    /// A system of the size the registration solves at 1024² (65² vertices), with per-vertex
    /// 2 × 2 data blocks `[[a, c], [c, b]]` (positive definite) and the bending regulariser.
    fn test_system() -> (System, Vec<f64>, Vec<f64>) {
        let mesh = ControlMesh::new(256, 256, 4.0).expect("valid mesh");
        let sys = System::new(&mesh);
        let mut data = vec![0.0; sys.data_len()];
        for (i, &k) in sys.diag_pos.iter().enumerate().step_by(2) {
            let v = (i / 2) as f64;
            let (a, b) = (1.0 + (v * 0.37).sin().abs(), 0.5 + (v * 0.11).cos().abs());
            data[k] = a;
            data[k + 3] = b;
            data[k + 1] = 0.3 * (a * b).sqrt();
            data[k + 2] = data[k + 1];
        }
        let rhs = (0..sys.n)
            .map(|i| ((i * 29 % 17) as f64 - 8.0) / 3.0)
            .collect();
        (sys, data, rhs)
    }

    /// The solve meets its tolerance on the operator it was given (checked by the operator
    /// applied row by row on its own), and the two-thread products give the serial bits.
    #[test]
    fn solve_meets_its_tolerance_with_the_same_bits_on_two_threads() {
        let (sys, data, b) = test_system();
        let mu = 0.05;
        let mut x_seq = vec![0.0; sys.n];
        let it = sys.solve(&data, mu, &b, &mut x_seq, (1e-6, 2000), Par::Seq);
        assert!(it < 2000, "converged in {it} iterations");
        let mut ax = vec![0.0; sys.n];
        sys.operator(&data, mu).apply(&x_seq, &mut ax);
        let res: f64 = ax
            .iter()
            .zip(&b)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        assert!(res <= 1e-6 * dot(&b, &b).sqrt() * 1.0001, "residual {res}");
        #[cfg(feature = "rayon")]
        {
            assert!(
                sys.n >= TWO_THREADS_MIN_UNKNOWNS,
                "the two-thread path is taken"
            );
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .expect("a pool");
            let mut x_par = vec![0.0; sys.n];
            let it_par =
                pool.install(|| sys.solve(&data, mu, &b, &mut x_par, (1e-6, 2000), Par::Rayon));
            assert_eq!(it_par, it);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&x_par), bits(&x_seq));
            // A caller paused between products (as the player's gate pauses its worker): the
            // helper gives up waiting and the caller computes every row from then on.
            let calls = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
            let c = std::sync::Arc::clone(&calls);
            let hook: facecore::par::YieldHook = std::sync::Arc::new(move || {
                if c.fetch_add(1, std::sync::atomic::Ordering::Relaxed) % 7 == 3 {
                    std::thread::sleep(std::time::Duration::from_millis(3));
                }
            });
            let mut x_paused = vec![0.0; sys.n];
            let it_paused = pool.install(|| {
                facecore::par::with_yield_hook(hook, || {
                    sys.solve(&data, mu, &b, &mut x_paused, (1e-6, 2000), Par::Rayon)
                })
            });
            assert!(
                calls.load(std::sync::atomic::Ordering::Relaxed) > 7,
                "paused"
            );
            assert_eq!(it_paused, it);
            assert_eq!(bits(&x_paused), bits(&x_seq));
        }
    }
}
