//! Automatic transition points inside clips, video-texture style (Schödl et al. 2000; the
//! paper's future work, §7).
//!
//! Given a frame-distance matrix `D` (`n × n`, row-major, `f32` or `f64`) over one source
//! sequence, the distances are filtered along diagonals so that a jump also matches the motion
//! around it,
//!
//! `D'ᵢⱼ = Σₖ wₖ D₍ᵢ₊ₖ₎₍ⱼ₊ₖ₎`, `k = −m … m−1`, `wₖ = C(2m−1, k+m) / 2^(2m−1)` (binomial),
//!
//! defined for `m ≤ i, j ≤ n − m` (with `m = 0`, `D' = D`). A pair `(i, j)` is a candidate jump
//! when `D'ᵢⱼ` is below the threshold, `|i − j| ≥ min_jump`, and it is a local minimum over its
//! `(2r+1)²` neighbourhood: not above any neighbour and strictly below the neighbours before it
//! in row-major order (so a plateau yields one candidate). A candidate `i → j` is a transition
//! whose outgoing window ends at source frame `i` and whose incoming window starts at `j`
//! ([`facecore::Transition::from`] / `to`); register them with
//! [`crate::ClipDatabase::add_jumps_from_candidates`].
//!
//! The search streams over rows with a ring buffer of `2r+1` filtered rows per block of rows, so
//! it never allocates a second `n × n` matrix. With the `rayon` feature blocks run in parallel;
//! every value is computed the same way in both paths, so the results are identical.

use facecore::Par;
use serde::{Deserialize, Serialize};

use crate::error::{GraphError, Result};

/// A value of a distance matrix.
pub trait Distance: Copy + Send + Sync {
    /// As `f64`.
    fn to_f64(self) -> f64;
}

impl Distance for f32 {
    #[inline]
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

impl Distance for f64 {
    #[inline]
    fn to_f64(self) -> f64 {
        self
    }
}

/// Which filtered distances are low enough.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Threshold {
    /// `D'ᵢⱼ < value`.
    Absolute(f64),
    /// `D'ᵢⱼ < fraction · mean`, the mean of `D`'s off-diagonal entries.
    FractionOfMean(f64),
}

/// Settings of the transition-point search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionPointConfig {
    /// `m`: the filter has `2m` taps (2 → weights 1/8, 3/8, 3/8, 1/8).
    pub filter_half_width: usize,
    /// `r`: local minima over a `(2r+1)²` neighbourhood.
    pub neighbourhood: usize,
    /// Smallest `|i − j|`: shorter jumps are just playing on (or back a few frames).
    pub min_jump: usize,
    /// The threshold.
    pub threshold: Threshold,
    /// Keep at most this many, the cheapest (ties by `(from, to)`).
    pub max_candidates: Option<usize>,
    /// Only jumps back in time (`to < from`), as loops need; halves the search.
    #[serde(default)]
    pub backward_only: bool,
    /// Whether the search may use rayon's pool (the candidates are the same either way).
    /// Default [`Par::Rayon`]; not part of a stored configuration.
    #[serde(skip)]
    pub par: Par,
}

impl Default for TransitionPointConfig {
    fn default() -> Self {
        Self {
            filter_half_width: 2,
            neighbourhood: 2,
            min_jump: 15,
            threshold: Threshold::FractionOfMean(0.25),
            max_candidates: None,
            backward_only: false,
            par: Par::Rayon,
        }
    }
}

/// A candidate jump from source frame `from` to source frame `to`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TransitionCandidate {
    /// Last outgoing frame of the window.
    pub from: usize,
    /// First incoming frame of the window.
    pub to: usize,
    /// The filtered distance `D'(from, to)`.
    pub cost: f64,
}

/// Rows per block: each block recomputes `2r` halo rows, so blocks are kept fairly large.
const BLOCK_ROWS: usize = 128;

fn taps(m: usize) -> Vec<(isize, f64)> {
    if m == 0 {
        return vec![(0, 1.0)];
    }
    let len = 2 * m;
    let mut w = vec![1.0f64; len];
    // Binomial coefficients C(len−1, i).
    for i in 1..len {
        w[i] = w[i - 1] * (len - i) as f64 / i as f64;
    }
    let sum: f64 = w.iter().sum();
    (0..len)
        .map(|i| (i as isize - m as isize, w[i] / sum))
        .collect()
}

fn check<T>(d: &[T], n: usize) -> Result<()> {
    if n.checked_mul(n) != Some(d.len()) {
        return Err(GraphError::DistanceMatrix {
            message: format!(
                "{} entries is not {n} × {n}; pass a square row-major matrix",
                d.len()
            ),
        });
    }
    Ok(())
}

/// The valid range `m..=n−m` of filtered rows/columns (empty when `n < 2m + 1`).
fn valid(n: usize, m: usize) -> std::ops::Range<usize> {
    if m == 0 {
        0..n
    } else if n > 2 * m {
        m..n - m + 1
    } else {
        0..0
    }
}

/// Filtered row `i` into `out` (length `n`; `+∞` outside the valid range, NaN mapped to `+∞`),
/// computed for the columns below `end` only (the others are left `+∞`). The taps of a column
/// are summed in tap order, so a value does not depend on `end`.
fn filter_row<T: Distance>(
    d: &[T],
    n: usize,
    taps: &[(isize, f64)],
    i: usize,
    end: usize,
    out: &mut [f64],
) {
    let m = taps.len() / 2;
    let v = valid(n, m);
    out.fill(f64::INFINITY);
    let (lo, hi) = (v.start, v.end.min(end));
    if !v.contains(&i) || lo >= hi {
        return;
    }
    let dst = &mut out[lo..hi];
    let src = |&(k, _): &(isize, f64)| {
        let row = (i as isize + k) as usize;
        let col0 = (lo as isize + k) as usize;
        &d[row * n + col0..row * n + col0 + (hi - lo)]
    };
    if let [t0, t1, t2, t3] = taps {
        // The default filter in one pass, summed in the same order as the general path.
        let (s0, s1, s2, s3) = (src(t0), src(t1), src(t2), src(t3));
        let w = [t0.1, t1.1, t2.1, t3.1];
        for (j, o) in dst.iter_mut().enumerate() {
            *o = 0.0
                + w[0] * s0[j].to_f64()
                + w[1] * s1[j].to_f64()
                + w[2] * s2[j].to_f64()
                + w[3] * s3[j].to_f64();
        }
    } else {
        dst.fill(0.0);
        for t in taps {
            for (o, s) in dst.iter_mut().zip(src(t)) {
                *o += t.1 * s.to_f64();
            }
        }
    }
    for o in dst.iter_mut() {
        if o.is_nan() {
            *o = f64::INFINITY;
        }
    }
}

/// The filtered matrix `D'` (allocating; `+∞` where it is undefined). Mostly for inspection and
/// tests: [`transition_points`] never builds it.
///
/// # Errors
/// [`GraphError::DistanceMatrix`] when `d` is not `n × n`.
pub fn filtered_distance<T: Distance>(
    d: &[T],
    n: usize,
    filter_half_width: usize,
) -> Result<Vec<f64>> {
    check(d, n)?;
    let taps = taps(filter_half_width);
    let mut out = vec![0.0; n * n];
    for (i, row) in out.chunks_mut(n.max(1)).enumerate().take(n) {
        filter_row(d, n, &taps, i, n, row);
    }
    Ok(out)
}

fn threshold_value<T: Distance>(d: &[T], n: usize, t: Threshold) -> f64 {
    match t {
        Threshold::Absolute(v) => v,
        Threshold::FractionOfMean(f) => {
            if n < 2 {
                return f64::NEG_INFINITY;
            }
            // Row sums in order, then their sum in order: the same in both code paths.
            let row_sum = |i: usize| -> f64 {
                d[i * n..(i + 1) * n]
                    .iter()
                    .enumerate()
                    .filter(|&(j, _)| j != i)
                    .map(|(_, x)| x.to_f64())
                    .sum()
            };
            #[cfg(feature = "rayon")]
            let sums: Vec<f64> = {
                use rayon::prelude::*;
                (0..n).into_par_iter().map(row_sum).collect()
            };
            #[cfg(not(feature = "rayon"))]
            let sums: Vec<f64> = (0..n).map(row_sum).collect();
            f * sums.iter().sum::<f64>() / (n * (n - 1)) as f64
        }
    }
}

/// Finds candidate jumps (see the module docs), sorted by `(from, to)`.
///
/// # Errors
/// [`GraphError::DistanceMatrix`] when `d` is not `n × n`.
pub fn transition_points<T: Distance>(
    d: &[T],
    n: usize,
    config: &TransitionPointConfig,
) -> Result<Vec<TransitionCandidate>> {
    check(d, n)?;
    let thr = threshold_value(d, n, config.threshold);
    let taps = taps(config.filter_half_width);
    let blocks = n.div_ceil(BLOCK_ROWS);
    let run = |b: usize| {
        search_block(
            d,
            n,
            &taps,
            config,
            thr,
            b * BLOCK_ROWS,
            ((b + 1) * BLOCK_ROWS).min(n),
        )
    };
    let per_block: Vec<Vec<TransitionCandidate>> = if config.par.is_rayon() {
        #[cfg(feature = "rayon")]
        {
            use rayon::prelude::*;
            (0..blocks).into_par_iter().map(run).collect()
        }
        #[cfg(not(feature = "rayon"))]
        {
            (0..blocks).map(run).collect()
        }
    } else {
        (0..blocks).map(run).collect()
    };
    let mut out: Vec<TransitionCandidate> = per_block.into_iter().flatten().collect();
    if let Some(max) = config.max_candidates {
        if out.len() > max {
            out.sort_by(|a, b| {
                a.cost
                    .total_cmp(&b.cost)
                    .then((a.from, a.to).cmp(&(b.from, b.to)))
            });
            out.truncate(max);
            out.sort_by_key(|c| (c.from, c.to));
        }
    }
    Ok(out)
}

/// Whether `v` at `(i, j)` is a local minimum of `rows` (the filtered rows `i − r ..= i + r`
/// clipped to the matrix, `first` the index of the first): not above any neighbour, strictly
/// below the earlier ones (row-major). The nearest neighbours are tried first, as they reject
/// most values of a smooth matrix at once.
fn is_local_min(rows: &[&[f64]], first: usize, i: usize, j: usize, r: usize, v: f64) -> bool {
    let n = rows[0].len();
    let beats = |ii: usize, jj: usize| {
        let w = rows[ii - first][jj];
        !(w < v || ((ii, jj) < (i, j) && w <= v))
    };
    let (j0, j1) = (j.saturating_sub(r), (j + r).min(n - 1));
    let (i0, i1) = (first, first + rows.len() - 1);
    // The 3 × 3 ring first, then the rest of the neighbourhood.
    let near = |ii: usize, jj: usize| ii.abs_diff(i) <= 1 && jj.abs_diff(j) <= 1;
    for ii in i.saturating_sub(1).max(i0)..=(i + 1).min(i1) {
        for jj in j.saturating_sub(1).max(j0)..=(j + 1).min(j1) {
            if (ii, jj) != (i, j) && !beats(ii, jj) {
                return false;
            }
        }
    }
    if r <= 1 {
        return true;
    }
    (i0..=i1).all(|ii| (j0..=j1).all(|jj| near(ii, jj) || beats(ii, jj)))
}

/// The largest `f64` below `t` (`−∞` for `−∞` and NaN, so nothing passes).
fn below(t: f64) -> f64 {
    if t.is_nan() || t == f64::NEG_INFINITY {
        f64::NEG_INFINITY
    } else if t == f64::INFINITY {
        f64::MAX
    } else if t == 0.0 {
        -f64::from_bits(1)
    } else if t > 0.0 {
        f64::from_bits(t.to_bits() - 1)
    } else {
        f64::from_bits(t.to_bits() + 1)
    }
}

/// `a.min(b)` for values that hold no NaN, in a form that vectorises.
#[inline]
fn min_no_nan(a: f64, b: f64) -> f64 {
    if b < a { b } else { a }
}

/// `near[j] = min(near[j], row[j − 1], row[j + 1])`, and `row[j]` too when `centre`, for
/// `j < near.len() < row.len()` (neighbours outside the row are skipped).
fn fold_min3(row: &[f64], near: &mut [f64], centre: bool) {
    let end = near.len();
    if end == 0 {
        return;
    }
    for (o, &w) in near[1..].iter_mut().zip(&row[..end - 1]) {
        *o = min_no_nan(*o, w);
    }
    for (o, &w) in near.iter_mut().zip(&row[1..]) {
        *o = min_no_nan(*o, w);
    }
    if centre {
        for (o, &w) in near.iter_mut().zip(row) {
            *o = min_no_nan(*o, w);
        }
    }
}

/// Local minima in rows `a..b`, using a ring buffer of `2r+1` filtered rows. With
/// `backward_only` a row is filtered only as far as its candidates and their neighbours reach.
fn search_block<T: Distance>(
    d: &[T],
    n: usize,
    taps: &[(isize, f64)],
    config: &TransitionPointConfig,
    thr: f64,
    a: usize,
    b: usize,
) -> Vec<TransitionCandidate> {
    let r = config.neighbourhood;
    let ring = 2 * r + 1;
    // The candidate columns of row `i`: all, or the frames at least `min_jump` earlier.
    let cand_end = |i: usize| {
        if config.backward_only {
            (i + 1).saturating_sub(config.min_jump.max(1))
        } else {
            n
        }
    };
    let mut buf = vec![f64::INFINITY; ring * n];
    let mut near = vec![f64::INFINITY; n];
    // Row `i` lives in slot `i % ring`; rows are computed in increasing order.
    let mut next_row = a.saturating_sub(r);
    let mut out = Vec::new();
    for i in a..b {
        let need = (i + r).min(n - 1);
        while next_row <= need {
            let slot = next_row % ring;
            // A neighbour of rows up to `next_row + r`, read `r` columns past their candidates.
            let end = (cand_end((next_row + r).min(n - 1)) + r).min(n);
            filter_row(
                d,
                n,
                taps,
                next_row,
                end,
                &mut buf[slot * n..(slot + 1) * n],
            );
            next_row += 1;
        }
        let first = i.saturating_sub(r);
        let rows: Vec<&[f64]> = (first..=need)
            .map(|ii| &buf[(ii % ring) * n..(ii % ring + 1) * n])
            .collect();
        let cur = rows[i - first];
        let end = cand_end(i);
        // The minimum of the 8 nearest neighbours, in vectorised passes: a value above it is no
        // local minimum, so the full test runs on few values.
        // Seeded with the largest value below the threshold, so one test also applies it.
        near[..end].fill(below(thr));
        if r > 0 {
            for ii in i.saturating_sub(1)..=(i + 1).min(n - 1) {
                fold_min3(rows[ii - first], &mut near[..end], ii != i);
            }
        }
        for j in 0..end {
            let v = cur[j];
            // Filtered values and `near` hold no NaN (a NaN threshold seeds `near` with −∞).
            if v > near[j] || i.abs_diff(j) < config.min_jump {
                continue;
            }
            if is_local_min(&rows, first, i, j, r, v) {
                out.push(TransitionCandidate {
                    from: i,
                    to: j,
                    cost: v,
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn binomial_taps() {
        let t = taps(2);
        let w: Vec<f64> = t.iter().map(|x| x.1).collect();
        for (a, b) in w.iter().zip([1.0, 3.0, 3.0, 1.0]) {
            assert_relative_eq!(*a, b / 8.0);
        }
        assert_eq!(t[0].0, -2);
        assert_eq!(t[3].0, 1);
    }

    #[test]
    fn filter_of_a_diagonal_band_is_the_band() {
        // D constant along diagonals: D'ᵢⱼ = Dᵢⱼ wherever defined.
        let n = 12;
        let d: Vec<f64> = (0..n * n)
            .map(|k| ((k / n) as f64 - (k % n) as f64).abs())
            .collect();
        let f = filtered_distance(&d, n, 2).unwrap();
        for i in 2..=n - 2 {
            for j in 2..=n - 2 {
                assert_relative_eq!(f[i * n + j], d[i * n + j]);
            }
        }
        assert!(f[0].is_infinite() && f[n * n - 1].is_infinite());
    }

    #[test]
    fn finds_the_period_of_a_loop() {
        // A sequence with period 20: frame i looks like frame i + 20.
        let n = 100;
        let x: Vec<f64> = (0..n)
            .map(|i| (i as f64 * std::f64::consts::TAU / 20.0).sin())
            .collect();
        let d: Vec<f32> = (0..n * n)
            .map(|k| {
                (x[k / n] - x[k % n]).abs() as f32
                    + 0.01 * ((k / n).abs_diff(k % n) as f32) / n as f32
            })
            .collect();
        let cfg = TransitionPointConfig {
            min_jump: 10,
            ..Default::default()
        };
        let c = transition_points(&d, n, &cfg).unwrap();
        assert!(!c.is_empty());
        for cand in &c {
            assert_eq!(cand.from.abs_diff(cand.to) % 20, 0, "{cand:?}");
        }
        let serial = transition_points(
            &d,
            n,
            &TransitionPointConfig {
                par: Par::Seq,
                ..cfg.clone()
            },
        )
        .unwrap();
        assert_eq!(serial, c);
    }

    /// The module docs' definition, evaluated naively on the whole filtered matrix.
    fn reference(d: &[f64], n: usize, cfg: &TransitionPointConfig) -> Vec<TransitionCandidate> {
        let f = filtered_distance(d, n, cfg.filter_half_width).unwrap();
        let thr = threshold_value(d, n, cfg.threshold);
        let r = cfg.neighbourhood;
        let mut out = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let v = f[i * n + j];
                if v.partial_cmp(&thr) != Some(std::cmp::Ordering::Less)
                    || i.abs_diff(j) < cfg.min_jump
                    || (cfg.backward_only && j >= i)
                {
                    continue;
                }
                let mut is_min = true;
                for ii in i.saturating_sub(r)..=(i + r).min(n - 1) {
                    for jj in j.saturating_sub(r)..=(j + r).min(n - 1) {
                        let w = f[ii * n + jj];
                        if (ii, jj) != (i, j) && (w < v || ((ii, jj) < (i, j) && w <= v)) {
                            is_min = false;
                        }
                    }
                }
                if is_min {
                    out.push(TransitionCandidate {
                        from: i,
                        to: j,
                        cost: v,
                    });
                }
            }
        }
        out
    }

    /// The streaming search finds exactly the definition's candidates: matrices with ties
    /// (values on a coarse grid), NaN, every filter width and neighbourhood, both directions,
    /// small and block-spanning sizes.
    #[test]
    fn the_search_equals_the_definition() {
        let mut rng = facecore::rand::SplitMix64::new(0x2545_f491_4f6c_dd1d);
        let mut next = move || rng.next_u64();
        for case in 0..60 {
            let n = [1, 2, 5, 9, 17, 40, 130, 300][case % 8];
            let levels = 1 + (next() % 6);
            let d: Vec<f64> = (0..n * n)
                .map(|_| match next() % 50 {
                    0 => f64::NAN,
                    _ => (next() % levels) as f64,
                })
                .collect();
            let cfg = TransitionPointConfig {
                filter_half_width: (case / 8) % 3,
                neighbourhood: (case / 3) % 4,
                min_jump: [0, 1, 3, 15][case % 4],
                threshold: if case % 5 == 0 {
                    Threshold::Absolute(f64::MAX)
                } else {
                    Threshold::FractionOfMean(0.5 + (case % 3) as f64 * 0.25)
                },
                max_candidates: None,
                backward_only: case % 2 == 1,
                par: Par::Seq,
            };
            let want = reference(&d, n, &cfg);
            for par in [Par::Seq, Par::Rayon] {
                let cfg = TransitionPointConfig { par, ..cfg.clone() };
                let got = transition_points(&d, n, &cfg).unwrap();
                assert_eq!(got, want, "case {case}: n {n}, {cfg:?}");
            }
        }
    }

    #[test]
    fn rejects_non_square() {
        assert!(transition_points(&[0.0f32; 10], 3, &TransitionPointConfig::default()).is_err());
    }
}
