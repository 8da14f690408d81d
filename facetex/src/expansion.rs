//! Alpha-expansion for the Potts labelling energy of eq. (15).
//!
//! The per-triangle camera labelling minimises
//!
//! ```text
//! E(l) = Σ_t U_t(l_t) + Σ_{(a,b)} w_ab · [l_a ≠ l_b]
//! ```
//!
//! with `U_t(l) = +∞` for a camera that does not see triangle `t` (a hard
//! constraint). Potts is a metric, so the expansion move algorithm of Y.
//! Boykov, O. Veksler and R. Zabih, *Fast approximate energy minimization via
//! graph cuts*, IEEE PAMI 23(11), 2001, applies: starting from a feasible
//! labelling, each *α-expansion* lets any subset of nodes switch to label `α`
//! at once, and the best such move is a minimum s-t cut. Cycling over all
//! labels until no move lowers the energy gives a local minimum within a
//! factor `2` of the global one (factor `2·max w / min w` in general, `2` for
//! Potts).
//!
//! # One move as a graph cut
//!
//! Each node `t` whose label is not `α` gets a binary variable `x_t`
//! (`1` = switch to `α`, on the **source** side of the cut; `0` = keep `l_t`,
//! sink side). Following V. Kolmogorov and R. Zabih, *What energy functions can
//! be minimized via graph cuts?*, IEEE PAMI 26(2), 2004, the move energy is a
//! sum of unary and submodular pairwise terms, each represented by arcs:
//!
//! * unary: keeping costs `U_t(l_t)` (arc source → t, cut when `t` keeps),
//!   switching costs `U_t(α)` (arc t → sink);
//! * pair with `l_a = l_b`: `w·[x_a ≠ x_b]`, an arc of capacity `w` each way;
//! * pair with `l_a ≠ l_b` (neither `α`): `E(0,0) = E(0,1) = E(1,0) = w`,
//!   `E(1,1) = 0`, written `w·(1 − x_b) + w·x_b·(1 − x_a)`: `w` more on `b`'s
//!   keep cost and an arc `b → a` of capacity `w`;
//! * pair with one end fixed (already `α`, or unable to take `α`) at label
//!   `f`: a unary term `w·[f ≠ l_b]` for keeping and `w·[f ≠ α]` for switching.
//!
//! Nodes for which `α` is infeasible (`U_t(α) = ∞`) get no variable at all, so
//! no infinite capacity ever enters the graph and an infeasible label is never
//! assigned. The cut of a move is solved by the Boykov–Kolmogorov max-flow of
//! [`crate::maxflow`], whose storage is reused by every move.
//!
//! # Schedule and stopping
//!
//! Labels are visited in the fixed order `0, 1, …, L − 1`; a move is accepted
//! only if it strictly lowers the energy, so the energy never increases and
//! the result is deterministic. The run stops as soon as `L` consecutive moves
//! brought nothing (every expansion has been tried on the current labelling,
//! the local minimum is reached), when a whole cycle lowered the energy by
//! less than [`ExpansionConfig::tolerance`] relative to its start, or after
//! [`ExpansionConfig::max_cycles`] cycles.

use std::io::BufRead;

use crate::error::{Result, TexError};
use crate::maxflow::Graph;

/// A Potts MRF: `E(l) = Σ_t unary[t·L + l_t] + Σ_e w_e·[l_a ≠ l_b]`.
///
/// Node `t`'s costs are `unary[t·L .. (t+1)·L]` (node-major); `f64::INFINITY`
/// marks an infeasible label. Edges `(a, b, w)` are undirected with finite
/// `w ≥ 0`; parallel edges add up.
#[derive(Debug, Clone, PartialEq)]
pub struct Mrf {
    num_nodes: usize,
    num_labels: usize,
    unary: Vec<f64>,
    edges: Vec<(u32, u32, f64)>,
}

impl Mrf {
    /// Builds and validates an MRF.
    ///
    /// `unary` is node-major (`num_nodes × num_labels`), `f64::INFINITY`
    /// marking an infeasible label; `edges` are `(a, b, w)` with `a ≠ b`
    /// node indices and finite `w ≥ 0`.
    ///
    /// # Errors
    /// [`TexError::MrfNoLabels`], [`TexError::MrfTooManyLabels`],
    /// [`TexError::MrfTooManyNodes`], [`TexError::MrfUnarySize`],
    /// [`TexError::MrfInvalidUnary`] (NaN or −∞),
    /// [`TexError::MrfNoFeasibleLabel`], [`TexError::MrfEdgeOutOfRange`],
    /// [`TexError::MrfSelfLoop`], [`TexError::MrfInvalidWeight`] (negative,
    /// NaN or infinite).
    pub fn new(
        num_nodes: usize,
        num_labels: usize,
        unary: Vec<f64>,
        edges: Vec<(u32, u32, f64)>,
    ) -> Result<Self> {
        if num_labels == 0 {
            return Err(TexError::MrfNoLabels);
        }
        if num_labels > MAX_LABELS {
            return Err(TexError::MrfTooManyLabels {
                max: MAX_LABELS,
                found: num_labels,
            });
        }
        if num_nodes > MAX_NODES {
            return Err(TexError::MrfTooManyNodes {
                max: MAX_NODES,
                found: num_nodes,
            });
        }
        let expected = num_nodes
            .checked_mul(num_labels)
            .ok_or(TexError::MrfTooManyNodes {
                max: MAX_NODES,
                found: num_nodes,
            })?;
        if unary.len() != expected {
            return Err(TexError::MrfUnarySize {
                expected,
                found: unary.len(),
            });
        }
        for (node, costs) in unary.chunks_exact(num_labels).enumerate() {
            let mut feasible = false;
            for (label, &c) in costs.iter().enumerate() {
                if c.is_nan() || c == f64::NEG_INFINITY {
                    return Err(TexError::MrfInvalidUnary {
                        node,
                        label,
                        value: c,
                    });
                }
                feasible |= c.is_finite();
            }
            if !feasible {
                return Err(TexError::MrfNoFeasibleLabel { node });
            }
        }
        for (edge, &(a, b, w)) in edges.iter().enumerate() {
            for node in [a, b] {
                if node as usize >= num_nodes {
                    return Err(TexError::MrfEdgeOutOfRange {
                        edge,
                        node: node as usize,
                        num_nodes,
                    });
                }
            }
            if a == b {
                return Err(TexError::MrfSelfLoop {
                    edge,
                    node: a as usize,
                });
            }
            if !(w.is_finite() && w >= 0.0) {
                return Err(TexError::MrfInvalidWeight { edge, weight: w });
            }
        }
        Ok(Self {
            num_nodes,
            num_labels,
            unary,
            edges,
        })
    }

    /// Reads the text format of the shared instances:
    ///
    /// ```text
    /// # comment lines anywhere
    /// T L E
    /// T lines of L costs ("inf" = infeasible)
    /// E lines "a b w"
    /// ```
    ///
    /// Line breaks inside the cost and edge blocks are not significant; a
    /// `#` starts a comment that runs to the end of the line.
    ///
    /// # Errors
    /// [`TexError::Io`] on a read failure, [`TexError::MrfParse`] (with the
    /// 1-based line number) on a malformed or missing number, and every error
    /// of [`Mrf::new`].
    pub fn read_text<R: BufRead>(reader: R) -> Result<Self> {
        let mut tokens = Tokens::new(reader);
        let t: usize = tokens.parse("number of nodes T")?;
        let l: usize = tokens.parse("number of labels L")?;
        let e: usize = tokens.parse("number of edges E")?;
        let mut unary = Vec::with_capacity(t.saturating_mul(l).min(1 << 28));
        for _ in 0..t.saturating_mul(l) {
            unary.push(tokens.parse::<f64>("unary cost")?);
        }
        let mut edges = Vec::with_capacity(e.min(1 << 28));
        for _ in 0..e {
            let a: u32 = tokens.parse("edge node a")?;
            let b: u32 = tokens.parse("edge node b")?;
            let w: f64 = tokens.parse("edge weight w")?;
            edges.push((a, b, w));
        }
        tokens.expect_end()?;
        Self::new(t, l, unary, edges)
    }

    /// Number of nodes `T`.
    #[must_use]
    pub fn num_nodes(&self) -> usize {
        self.num_nodes
    }

    /// Number of labels `L`.
    #[must_use]
    pub fn num_labels(&self) -> usize {
        self.num_labels
    }

    /// The unary costs, node-major (`T × L`).
    #[must_use]
    pub fn unary(&self) -> &[f64] {
        &self.unary
    }

    /// The costs of node `t`, one per label.
    ///
    /// # Panics
    /// If `t >= num_nodes()`.
    #[must_use]
    pub fn unary_of(&self, t: usize) -> &[f64] {
        &self.unary[t * self.num_labels..(t + 1) * self.num_labels]
    }

    /// The edges `(a, b, w)`.
    #[must_use]
    pub fn edges(&self) -> &[(u32, u32, f64)] {
        &self.edges
    }

    /// Energy of `labels`; `f64::INFINITY` if a label is infeasible.
    ///
    /// # Panics
    /// If `labels.len() != num_nodes()` or a label is `>= num_labels()`.
    #[must_use]
    pub fn energy(&self, labels: &[u16]) -> f64 {
        let (u, p) = self.energy_parts(labels);
        u + p
    }

    /// Unary and pairwise parts of the energy of `labels` (the unary part is
    /// `f64::INFINITY` if a label is infeasible).
    ///
    /// # Panics
    /// If `labels.len() != num_nodes()` or a label is `>= num_labels()`.
    #[must_use]
    pub fn energy_parts(&self, labels: &[u16]) -> (f64, f64) {
        assert_eq!(
            labels.len(),
            self.num_nodes,
            "Mrf::energy: one label per node expected"
        );
        let l = self.num_labels;
        let unary = labels
            .iter()
            .enumerate()
            .map(|(t, &lab)| {
                assert!((lab as usize) < l, "Mrf::energy: label {lab} out of range");
                self.unary[t * l + lab as usize]
            })
            .sum();
        let pairwise = self
            .edges
            .iter()
            .filter(|&&(a, b, _)| labels[a as usize] != labels[b as usize])
            .map(|&(_, _, w)| w)
            .sum();
        (unary, pairwise)
    }

    /// The labelling that takes each node's cheapest label (the first on
    /// ties); always feasible.
    #[must_use]
    pub fn argmin_unary(&self) -> Vec<u16> {
        self.unary
            .chunks_exact(self.num_labels)
            .map(|costs| {
                let mut best = 0;
                for (i, &c) in costs.iter().enumerate() {
                    if c < costs[best] {
                        best = i;
                    }
                }
                best as u16
            })
            .collect()
    }

    /// Checks that `labels` is a feasible labelling of this MRF.
    ///
    /// # Errors
    /// [`TexError::MrfLabelsLength`], [`TexError::MrfLabelOutOfRange`] or
    /// [`TexError::MrfInfeasibleLabel`].
    pub fn check_labels(&self, labels: &[u16]) -> Result<()> {
        if labels.len() != self.num_nodes {
            return Err(TexError::MrfLabelsLength {
                expected: self.num_nodes,
                found: labels.len(),
            });
        }
        for (node, &label) in labels.iter().enumerate() {
            let label = label as usize;
            if label >= self.num_labels {
                return Err(TexError::MrfLabelOutOfRange {
                    node,
                    label,
                    num_labels: self.num_labels,
                });
            }
            if !self.unary[node * self.num_labels + label].is_finite() {
                return Err(TexError::MrfInfeasibleLabel { node, label });
            }
        }
        Ok(())
    }
}

/// Largest number of labels (labels are `u16`).
pub const MAX_LABELS: usize = u16::MAX as usize + 1;
/// Largest number of nodes (edge endpoints and graph nodes are `u32`).
pub const MAX_NODES: usize = u32::MAX as usize - 3;

/// Settings of [`alpha_expansion`].
#[derive(Debug, Clone, PartialEq)]
pub struct ExpansionConfig {
    /// Largest number of cycles (one expansion per label each). Default 10;
    /// on the mesh instances convergence takes 2–4.
    pub max_cycles: usize,
    /// Stop when a whole cycle lowered the energy by less than
    /// `tolerance · |E|` (relative decrease). Default `0`: run until no
    /// expansion lowers the energy (a true local minimum of the move space).
    pub tolerance: f64,
}

impl Default for ExpansionConfig {
    fn default() -> Self {
        Self {
            max_cycles: DEFAULT_MAX_CYCLES,
            tolerance: 0.0,
        }
    }
}

/// Default of [`ExpansionConfig::max_cycles`].
pub const DEFAULT_MAX_CYCLES: usize = 10;

/// Result of [`alpha_expansion`].
#[derive(Debug, Clone, PartialEq)]
pub struct Labelling {
    /// One label per node, always feasible.
    pub labels: Vec<u16>,
    /// Energy of `labels` (`unary + pairwise`).
    pub energy: f64,
    /// Unary part of `energy`.
    pub unary: f64,
    /// Pairwise (Potts) part of `energy`.
    pub pairwise: f64,
    /// Cycles over the labels that were started.
    pub cycles: usize,
    /// `true` if the run stopped because no expansion (or no cycle, by
    /// [`ExpansionConfig::tolerance`]) lowered the energy any further;
    /// `false` if it hit [`ExpansionConfig::max_cycles`] first.
    pub converged: bool,
}

/// Minimises the Potts energy of `mrf` by alpha-expansion (see the
/// [module docs](self)).
///
/// Starts from `init` if given, else from the per-node argmin of the unary
/// costs. Deterministic: labels are expanded in the order `0..L`.
///
/// # Errors
/// [`TexError::InvalidParameter`] for a negative or NaN tolerance; for a bad
/// `init`, the errors of [`Mrf::check_labels`].
pub fn alpha_expansion(
    mrf: &Mrf,
    init: Option<&[u16]>,
    cfg: &ExpansionConfig,
) -> Result<Labelling> {
    if cfg.tolerance.is_nan() || cfg.tolerance < 0.0 {
        return Err(TexError::InvalidParameter {
            name: "ExpansionConfig::tolerance",
            message: format!("is {}, must be a non-negative number", cfg.tolerance),
        });
    }
    let labels = match init {
        Some(init) => {
            mrf.check_labels(init)?;
            init.to_vec()
        }
        None => mrf.argmin_unary(),
    };
    let mut solver = Expansion::new(mrf, labels);
    Ok(solver.run(cfg))
}

/// State of one alpha-expansion run: the labelling and the buffers that every
/// move reuses.
struct Expansion<'a> {
    mrf: &'a Mrf,
    labels: Vec<u16>,
    /// Energy of `labels`, tracked through the gains of accepted moves.
    energy: f64,
    /// The move graph: one graph node per MRF node and one graph edge per MRF
    /// edge in every move, so that its arc layout is built once (fixed nodes
    /// get no capacity at all and never leave the free set).
    graph: Graph,
    /// The unary costs label-major (`L × T`), so that a move reads its
    /// label's costs as one contiguous row.
    by_label: Vec<f64>,
    /// Unary cost of each node's current label.
    current: Vec<f64>,
    /// Whether each node is a variable of the current move.
    variable: Vec<bool>,
    /// Keep (`x = 0`) and switch (`x = 1`) costs of each node in the move.
    keep: Vec<f64>,
    switch: Vec<f64>,
}

/// A move counts as a decrease only above this fraction of the current
/// energy: the predicted gain is a difference of two sums of `T` terms, so
/// anything smaller may be rounding.
const MIN_RELATIVE_GAIN: f64 = 1e-12;

impl<'a> Expansion<'a> {
    fn new(mrf: &'a Mrf, labels: Vec<u16>) -> Self {
        let energy = mrf.energy(&labels);
        let (n, l) = (mrf.num_nodes, mrf.num_labels);
        let mut by_label = vec![0.0; n * l];
        for (t, costs) in mrf.unary.chunks_exact(l).enumerate() {
            for (j, &c) in costs.iter().enumerate() {
                by_label[j * n + t] = c;
            }
        }
        let current = labels
            .iter()
            .enumerate()
            .map(|(t, &lt)| mrf.unary[t * l + lt as usize])
            .collect();
        Self {
            mrf,
            labels,
            energy,
            by_label,
            current,
            graph: Graph::with_capacity(mrf.num_nodes, mrf.edges.len()),
            variable: vec![false; mrf.num_nodes],
            keep: vec![0.0; mrf.num_nodes],
            switch: vec![0.0; mrf.num_nodes],
        }
    }

    fn run(&mut self, cfg: &ExpansionConfig) -> Labelling {
        let num_labels = self.mrf.num_labels;
        let mut cycles = 0;
        let mut converged = false;
        // Moves since the last accepted one; `num_labels` of them in a row
        // means every expansion was tried on the current labelling.
        let mut idle = 0;
        'cycles: while cycles < cfg.max_cycles {
            cycles += 1;
            let start = self.energy;
            for alpha in 0..num_labels {
                if self.expand(alpha as u16) {
                    idle = 0;
                } else {
                    idle += 1;
                    if idle >= num_labels {
                        converged = true;
                        break 'cycles;
                    }
                }
            }
            if start - self.energy <= cfg.tolerance * start.abs() {
                converged = true;
                break;
            }
        }
        let (unary, pairwise) = self.mrf.energy_parts(&self.labels);
        debug_assert!(
            (unary + pairwise - self.energy).abs() <= 1e-9 * (1.0 + self.energy.abs()),
            "tracked energy {} drifted from {}",
            self.energy,
            unary + pairwise
        );
        Labelling {
            labels: std::mem::take(&mut self.labels),
            energy: unary + pairwise,
            unary,
            pairwise,
            cycles,
            converged,
        }
    }

    /// One α-expansion move; returns whether it lowered the energy (and was
    /// applied).
    fn expand(&mut self, alpha: u16) -> bool {
        let mrf = self.mrf;
        let n = mrf.num_nodes;
        let row = &self.by_label[alpha as usize * n..(alpha as usize + 1) * n];
        let mut any_variable = false;
        for t in 0..n {
            let cost_alpha = row[t];
            let var = self.labels[t] != alpha && cost_alpha.is_finite();
            self.variable[t] = var;
            any_variable |= var;
            self.keep[t] = self.current[t];
            self.switch[t] = cost_alpha;
        }
        if !any_variable {
            return false;
        }
        let g = &mut self.graph;
        g.reset();
        g.add_nodes(mrf.num_nodes);
        for &(a, b, w) in &mrf.edges {
            let (au, bu) = (a as usize, b as usize);
            let (la, lb) = (self.labels[au], self.labels[bu]);
            let (cap_ab, cap_ba) = match (self.variable[au], self.variable[bu]) {
                (true, true) if la == lb => (w, w),
                (true, true) => {
                    // w·(1 − x_b) + w·x_b·(1 − x_a): arc b → a.
                    self.keep[bu] += w;
                    (0.0, w)
                }
                (true, false) => {
                    Self::fixed_neighbour(
                        &mut self.keep[au],
                        &mut self.switch[au],
                        la,
                        lb,
                        alpha,
                        w,
                    );
                    (0.0, 0.0)
                }
                (false, true) => {
                    Self::fixed_neighbour(
                        &mut self.keep[bu],
                        &mut self.switch[bu],
                        lb,
                        la,
                        alpha,
                        w,
                    );
                    (0.0, 0.0)
                }
                (false, false) => (0.0, 0.0),
            };
            // Every edge is added, even without capacity, so that the graph
            // keeps one arc layout across moves.
            g.add_edge(a, b, cap_ab, cap_ba);
        }
        // Source side = switch: keeping cuts source → t, switching t → sink.
        // With every node kept the move energy is `Σ keep` (plus the terms
        // of fixed nodes, which no move changes), so the gain of the best
        // move is `Σ keep − min cut`.
        let mut keep_total = 0.0;
        for t in 0..mrf.num_nodes {
            if self.variable[t] {
                keep_total += self.keep[t];
                g.add_tedge(t as u32, self.keep[t], self.switch[t]);
            }
        }
        let gain = keep_total - g.maxflow();
        if gain <= MIN_RELATIVE_GAIN * self.energy.abs().max(keep_total.abs()) {
            return false;
        }
        for t in 0..mrf.num_nodes {
            if g.is_source_side(t as u32) {
                debug_assert!(self.variable[t]);
                self.labels[t] = alpha;
                self.current[t] = row[t];
            }
        }
        self.energy -= gain;
        true
    }

    /// Adds to a variable node `v` (current label `lv`) the pairwise term with
    /// a fixed neighbour at label `lf`: keeping pays `w·[lf ≠ lv]`, switching
    /// pays `w·[lf ≠ α]`.
    #[inline]
    fn fixed_neighbour(keep: &mut f64, switch: &mut f64, lv: u16, lf: u16, alpha: u16, w: f64) {
        if lf != lv {
            *keep += w;
        }
        if lf != alpha {
            *switch += w;
        }
    }
}

/// Whitespace-separated tokens of a text file, skipping `#` comments, with
/// the line number of each for error messages.
struct Tokens<R> {
    reader: R,
    line: String,
    line_no: usize,
    pos: usize,
}

impl<R: BufRead> Tokens<R> {
    fn new(reader: R) -> Self {
        Self {
            reader,
            line: String::new(),
            line_no: 0,
            pos: 0,
        }
    }

    /// The next token, or `None` at end of input.
    fn next_token(&mut self) -> Result<Option<(usize, usize)>> {
        loop {
            let rest = &self.line[self.pos..];
            let trimmed = rest.trim_start();
            let start = self.pos + (rest.len() - trimmed.len());
            if !trimmed.is_empty() && !trimmed.starts_with('#') {
                let len = trimmed
                    .find(|c: char| c.is_whitespace() || c == '#')
                    .unwrap_or(trimmed.len());
                self.pos = start + len;
                return Ok(Some((start, start + len)));
            }
            self.line.clear();
            self.pos = 0;
            if self.reader.read_line(&mut self.line)? == 0 {
                return Ok(None);
            }
            self.line_no += 1;
        }
    }

    fn parse<T: std::str::FromStr>(&mut self, what: &'static str) -> Result<T> {
        match self.next_token()? {
            None => Err(TexError::MrfParse {
                line: self.line_no,
                message: format!("unexpected end of input, expected {what}"),
            }),
            Some((s, e)) => self.line[s..e].parse().map_err(|_| TexError::MrfParse {
                line: self.line_no,
                message: format!("cannot read {what} from {:?}", &self.line[s..e]),
            }),
        }
    }

    fn expect_end(&mut self) -> Result<()> {
        match self.next_token()? {
            None => Ok(()),
            Some((s, e)) => Err(TexError::MrfParse {
                line: self.line_no,
                message: format!(
                    "unexpected {:?} after the last edge (is E too small?)",
                    &self.line[s..e]
                ),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const INF: f64 = f64::INFINITY;

    /// The crates' one deterministic generator, with the two draws these tests use.
    struct Rng(facecore::rand::SplitMix64);
    impl Rng {
        fn below(&mut self, n: u64) -> u64 {
            self.0.below(n)
        }
        fn unit(&mut self) -> f64 {
            self.0.next_f64()
        }
    }

    /// A random MRF with some infeasible labels (never all of a node's).
    fn random_mrf(rng: &mut Rng, n: usize, l: usize, edges: &[(u32, u32)]) -> Mrf {
        let mut unary = Vec::with_capacity(n * l);
        for _ in 0..n {
            let keep = rng.below(l as u64) as usize;
            for j in 0..l {
                unary.push(if j != keep && rng.below(4) == 0 {
                    INF
                } else {
                    rng.unit()
                });
            }
        }
        let edges = edges
            .iter()
            .map(|&(a, b)| (a, b, rng.unit() * 0.8))
            .collect();
        Mrf::new(n, l, unary, edges).expect("valid random MRF")
    }

    fn random_graph_edges(rng: &mut Rng, n: usize, m: usize) -> Vec<(u32, u32)> {
        let mut e = Vec::new();
        while e.len() < m && n > 1 {
            let a = rng.below(n as u64) as u32;
            let b = rng.below(n as u64) as u32;
            if a != b {
                e.push((a.min(b), a.max(b)));
            }
        }
        e
    }

    /// A random spanning tree: node i > 0 attaches to a random earlier node.
    fn random_tree_edges(rng: &mut Rng, n: usize) -> Vec<(u32, u32)> {
        (1..n)
            .map(|i| (rng.below(i as u64) as u32, i as u32))
            .collect()
    }

    fn brute_force(mrf: &Mrf) -> f64 {
        let (n, l) = (mrf.num_nodes(), mrf.num_labels());
        let mut labels = vec![0u16; n];
        let mut best = INF;
        let total = (l as u64).pow(n as u32);
        for mut code in 0..total {
            for x in labels.iter_mut() {
                *x = (code % l as u64) as u16;
                code /= l as u64;
            }
            best = best.min(mrf.energy(&labels));
        }
        best
    }

    #[test]
    fn within_factor_two_of_brute_force() {
        let mut rng = Rng(facecore::rand::SplitMix64::new(42));
        for trial in 0..200 {
            let n = 2 + rng.below(7) as usize;
            let m = rng.below(2 * n as u64 + 1) as usize;
            let edges = random_graph_edges(&mut rng, n, m);
            let mrf = random_mrf(&mut rng, n, 3, &edges);
            let best = brute_force(&mrf);
            let out = alpha_expansion(&mrf, None, &ExpansionConfig::default()).expect("runs");
            assert!(out.converged, "trial {trial}");
            assert!(
                out.energy <= 2.0 * best + 1e-12,
                "trial {trial}: {} > 2 × {best}",
                out.energy
            );
            assert!(out.energy >= best - 1e-12);
            assert!((out.energy - mrf.energy(&out.labels)).abs() < 1e-12);
        }
    }

    #[test]
    fn exact_for_two_labels() {
        // With 2 labels one expansion is the full binary problem, solved
        // exactly by the cut (on trees and on general graphs alike).
        let mut rng = Rng(facecore::rand::SplitMix64::new(9));
        for trial in 0..200 {
            let n = 2 + rng.below(7) as usize;
            let edges = if trial % 2 == 0 {
                random_tree_edges(&mut rng, n)
            } else {
                let m = rng.below(2 * n as u64 + 1) as usize;
                random_graph_edges(&mut rng, n, m)
            };
            let mrf = random_mrf(&mut rng, n, 2, &edges);
            let best = brute_force(&mrf);
            let out = alpha_expansion(&mrf, None, &ExpansionConfig::default()).expect("runs");
            assert!(
                (out.energy - best).abs() <= 1e-12,
                "trial {trial}: {} vs optimum {best}",
                out.energy
            );
        }
    }

    #[test]
    fn energy_never_increases_and_stays_feasible() {
        let mut rng = Rng(facecore::rand::SplitMix64::new(1));
        for trial in 0..30 {
            let n = 200;
            let edges = random_graph_edges(&mut rng, n, 500);
            let mrf = random_mrf(&mut rng, n, 4, &edges);
            let init: Vec<u16> = (0..n)
                .map(|t| {
                    let c = mrf.unary_of(t);
                    (0..4).rev().find(|&j| c[j].is_finite()).unwrap_or(0) as u16
                })
                .collect();
            let mut last = mrf.energy(&init);
            for cycles in 1..6 {
                let cfg = ExpansionConfig {
                    max_cycles: cycles,
                    tolerance: 0.0,
                };
                let out = alpha_expansion(&mrf, Some(&init), &cfg).expect("runs");
                assert!(out.energy <= last + 1e-12, "trial {trial} cycle {cycles}");
                assert!(out.energy.is_finite());
                mrf.check_labels(&out.labels).expect("feasible");
                last = out.energy;
            }
        }
    }

    #[test]
    fn hard_constraint_is_respected_against_strong_smoothness() {
        // A chain that would love to be all label 0, but node 2 cannot take it.
        let unary = vec![0.0, 5.0, 0.0, 5.0, INF, 5.0, 0.0, 5.0, 0.0, 5.0];
        let edges = vec![(0, 1, 100.0), (1, 2, 100.0), (2, 3, 100.0), (3, 4, 100.0)];
        let mrf = Mrf::new(5, 2, unary, edges).expect("valid");
        let out = alpha_expansion(&mrf, None, &ExpansionConfig::default()).expect("runs");
        assert_eq!(out.labels[2], 1);
        assert!(out.energy.is_finite());
        assert_eq!(out.labels, vec![1; 5]);
        assert!((out.energy - 25.0).abs() < 1e-12);
    }

    #[test]
    fn deterministic() {
        let mut rng = Rng(facecore::rand::SplitMix64::new(77));
        let edges = random_graph_edges(&mut rng, 300, 900);
        let mrf = random_mrf(&mut rng, 300, 5, &edges);
        let a = alpha_expansion(&mrf, None, &ExpansionConfig::default()).expect("runs");
        let b = alpha_expansion(&mrf, None, &ExpansionConfig::default()).expect("runs");
        assert_eq!(a, b);
    }

    #[test]
    fn energy_parts_and_infeasible_energy() {
        let mrf = Mrf::new(2, 2, vec![1.0, INF, 2.0, 3.0], vec![(0, 1, 0.5)]).expect("valid");
        let (u, p) = mrf.energy_parts(&[0, 1]);
        approx::assert_abs_diff_eq!(u, 4.0);
        approx::assert_abs_diff_eq!(p, 0.5);
        approx::assert_abs_diff_eq!(mrf.energy(&[0, 0]), 3.0);
        assert!(mrf.energy(&[1, 0]).is_infinite());
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        use TexError as E;
        let ok_edges = || vec![(0u32, 1u32, 1.0)];
        assert!(matches!(
            Mrf::new(2, 0, vec![], vec![]),
            Err(E::MrfNoLabels)
        ));
        assert!(matches!(
            Mrf::new(2, 2, vec![0.0; 3], ok_edges()),
            Err(E::MrfUnarySize {
                expected: 4,
                found: 3
            })
        ));
        assert!(matches!(
            Mrf::new(2, 2, vec![0.0, f64::NAN, 0.0, 0.0], ok_edges()),
            Err(E::MrfInvalidUnary {
                node: 0,
                label: 1,
                ..
            })
        ));
        assert!(matches!(
            Mrf::new(2, 2, vec![0.0, 0.0, f64::NEG_INFINITY, 0.0], ok_edges()),
            Err(E::MrfInvalidUnary {
                node: 1,
                label: 0,
                ..
            })
        ));
        assert!(matches!(
            Mrf::new(2, 2, vec![0.0, 0.0, INF, INF], ok_edges()),
            Err(E::MrfNoFeasibleLabel { node: 1 })
        ));
        assert!(matches!(
            Mrf::new(2, 2, vec![0.0; 4], vec![(0, 2, 1.0)]),
            Err(E::MrfEdgeOutOfRange {
                edge: 0,
                node: 2,
                num_nodes: 2
            })
        ));
        assert!(matches!(
            Mrf::new(2, 2, vec![0.0; 4], vec![(1, 1, 1.0)]),
            Err(E::MrfSelfLoop { edge: 0, node: 1 })
        ));
        for w in [-1.0, f64::NAN, INF] {
            assert!(matches!(
                Mrf::new(2, 2, vec![0.0; 4], vec![(0, 1, 1.0), (0, 1, w)]),
                Err(E::MrfInvalidWeight { edge: 1, .. })
            ));
        }
        let mrf = Mrf::new(2, 2, vec![0.0, INF, 0.0, 0.0], ok_edges()).expect("valid");
        let cfg = ExpansionConfig::default();
        assert!(matches!(
            alpha_expansion(&mrf, Some(&[0]), &cfg),
            Err(E::MrfLabelsLength {
                expected: 2,
                found: 1
            })
        ));
        assert!(matches!(
            alpha_expansion(&mrf, Some(&[0, 2]), &cfg),
            Err(E::MrfLabelOutOfRange {
                node: 1,
                label: 2,
                ..
            })
        ));
        assert!(matches!(
            alpha_expansion(&mrf, Some(&[1, 0]), &cfg),
            Err(E::MrfInfeasibleLabel { node: 0, label: 1 })
        ));
        let bad = ExpansionConfig {
            tolerance: f64::NAN,
            ..ExpansionConfig::default()
        };
        assert!(matches!(
            alpha_expansion(&mrf, None, &bad),
            Err(E::InvalidParameter { .. })
        ));
    }

    #[test]
    fn read_text_round_trip_and_errors() {
        let text = "# a comment\n# another\n3 2 2\n0.5 inf\n1 2 # trailing\n  inf 0.25\n0 1 0.5\n1 2 1e-1\n";
        let mrf = Mrf::read_text(text.as_bytes()).expect("parses");
        assert_eq!(mrf.num_nodes(), 3);
        assert_eq!(mrf.num_labels(), 2);
        assert_eq!(mrf.unary(), &[0.5, INF, 1.0, 2.0, INF, 0.25]);
        assert_eq!(mrf.edges(), &[(0, 1, 0.5), (1, 2, 0.1)]);

        let short = "3 2 2\n0.5 inf\n1 2\ninf 0.25\n0 1 0.5\n";
        assert!(matches!(
            Mrf::read_text(short.as_bytes()),
            Err(TexError::MrfParse { line: 5, .. })
        ));
        let garbage = "1 1 0\nzero\n";
        assert!(matches!(
            Mrf::read_text(garbage.as_bytes()),
            Err(TexError::MrfParse { line: 2, .. })
        ));
        let extra = "1 1 0\n0\n7\n";
        assert!(matches!(
            Mrf::read_text(extra.as_bytes()),
            Err(TexError::MrfParse { line: 3, .. })
        ));
        let infeasible = "1 2 0\ninf inf\n";
        assert!(matches!(
            Mrf::read_text(infeasible.as_bytes()),
            Err(TexError::MrfNoFeasibleLabel { node: 0 })
        ));
    }

    #[test]
    fn zero_cycles_and_trivial_mrfs() {
        let mrf = Mrf::new(3, 1, vec![1.0, 2.0, 3.0], vec![(0, 1, 1.0)]).expect("valid");
        let out = alpha_expansion(&mrf, None, &ExpansionConfig::default()).expect("runs");
        assert_eq!(out.labels, vec![0, 0, 0]);
        assert!((out.energy - 6.0).abs() < 1e-12);
        assert!(out.converged);
        let none = ExpansionConfig {
            max_cycles: 0,
            ..ExpansionConfig::default()
        };
        let out = alpha_expansion(&mrf, None, &none).expect("runs");
        assert_eq!(out.cycles, 0);
        assert!(!out.converged);
        let empty = Mrf::new(0, 3, vec![], vec![]).expect("valid");
        let out = alpha_expansion(&empty, None, &ExpansionConfig::default()).expect("runs");
        assert!(out.labels.is_empty());
        approx::assert_abs_diff_eq!(out.energy, 0.0);
    }
}
