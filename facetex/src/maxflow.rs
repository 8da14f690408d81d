//! Boykov–Kolmogorov s-t max-flow / min-cut on a reusable graph with `f64`
//! capacities.
//!
//! This is the augmenting-path algorithm of Y. Boykov and V. Kolmogorov, *An
//! experimental comparison of min-cut/max-flow algorithms for energy
//! minimization in vision*, IEEE PAMI 26(9), 2004, written from the paper. It
//! grows two search trees, `S` from the source and `T` from the sink, and
//! repeats three stages until the trees can no longer grow:
//!
//! 1. **growth** — active nodes acquire free neighbours through non-saturated
//!    arcs (`S`: arcs out of the tree node, `T`: arcs into it) until an arc
//!    joins the two trees, which closes an augmenting path
//!    `source → … → p → q → … → sink`;
//! 2. **augmentation** — the bottleneck capacity `Δ` is pushed along the path;
//!    the arcs it saturates cut their children off the trees, which become
//!    *orphans*;
//! 3. **adoption** — every orphan looks for a new parent in its own tree whose
//!    path to the terminal does not pass through an orphan (checked with the
//!    paper's time-stamp / distance marks, preferring the parent closest to the
//!    terminal); an orphan that finds none becomes free, its children become
//!    orphans and its tree neighbours become active again.
//!
//! When no active node remains, the nodes in `S` are exactly those reachable
//! from the source in the residual graph, so `S` is the source side of a
//! minimum cut and the pushed flow is its capacity.
//!
//! # Layout and reuse
//!
//! Edges are recorded as they are added and turned into a compressed
//! (CSR) arc array by [`Graph::maxflow`]: each node's arcs are contiguous and
//! each arc stores its head, the index of its reverse ("sister") arc and its
//! residual capacity side by side, so the inner loops walk memory in order.
//! [`Graph::reset`] empties the graph but keeps every buffer, so a caller that
//! solves many cuts of similar size (one per expansion move in
//! [`crate::expansion`]) allocates only on the first.
//!
//! # Capacities
//!
//! Capacities are non-negative finite `f64`. Saturation is detected as exact
//! zero: the bottleneck arc receives `c − c = 0`, every other arc on the path
//! stays `≥ 0` because `Δ ≤ c`, so each augmentation saturates at least one arc
//! and the algorithm terminates without an epsilon.

use std::collections::VecDeque;

/// Parent mark of a node that is in no tree.
const NO_PARENT: u32 = u32::MAX;
/// Parent mark of a tree root, attached directly to its terminal.
const TERMINAL: u32 = u32::MAX - 1;
/// Parent mark of an orphan awaiting adoption.
const ORPHAN: u32 = u32::MAX - 2;

/// Tree membership of a node.
const FREE: u8 = 0;
/// Node of the source tree `S`.
const SOURCE: u8 = 1;
/// Node of the sink tree `T`.
const SINK: u8 = 2;

/// One directed residual arc of the CSR layout.
#[derive(Debug, Clone, Copy)]
struct Arc {
    /// Node the arc points to.
    head: u32,
    /// Index of the reverse arc `head → tail`.
    sister: u32,
    /// Residual capacity.
    cap: f64,
}

/// Search-tree state of one node, kept together so that a node's update
/// touches one cache line.
#[derive(Debug, Clone, Copy)]
struct NodeState {
    /// Arc from the node to its tree parent, or one of the parent marks.
    parent: u32,
    /// Time stamp of the last check of `dist`.
    stamp: u32,
    /// Distance (in arcs) to the terminal, valid at time `stamp`.
    dist: u32,
    /// `FREE`, `SOURCE` or `SINK`.
    tree: u8,
    /// Whether the node is in the active queue.
    queued: bool,
}

impl NodeState {
    const FREE: Self = Self {
        parent: NO_PARENT,
        stamp: 0,
        dist: 0,
        tree: FREE,
        queued: false,
    };
}

/// An edge as added by the caller, before the CSR layout is built.
#[derive(Debug, Clone, Copy)]
struct PendingEdge {
    from: u32,
    to: u32,
    cap: f64,
    rev_cap: f64,
}

/// An edge of the built CSR layout and the positions of its two arcs.
#[derive(Debug, Clone, Copy)]
struct LayoutEdge {
    from: u32,
    to: u32,
    /// Arc `from → to`.
    fwd: u32,
    /// Arc `to → from`.
    rev: u32,
}

/// A directed graph with a source and a sink terminal, solved by the
/// Boykov–Kolmogorov max-flow algorithm (see the [module docs](self)).
///
/// ```
/// use facetex::maxflow::Graph;
/// let mut g = Graph::new();
/// let a = g.add_node();
/// let b = g.add_node();
/// g.add_tedge(a, 3.0, 0.0); // source → a
/// g.add_tedge(b, 0.0, 2.0); // b → sink
/// g.add_edge(a, b, 1.5, 0.0); // a → b
/// assert!((g.maxflow() - 1.5).abs() < 1e-12);
/// assert!(g.is_source_side(a) && !g.is_source_side(b));
/// ```
#[derive(Debug, Clone, Default)]
pub struct Graph {
    /// Residual terminal capacity: `> 0` source → node, `< 0` node → sink.
    tr_cap: Vec<f64>,
    /// Edges not (yet) in the CSR layout, used once the added edges stop
    /// matching the layout.
    pending: Vec<PendingEdge>,
    /// The edges of the CSR layout, in the order they were added.
    layout: Vec<LayoutEdge>,
    /// Number of nodes the CSR layout was built for.
    layout_nodes: usize,
    /// Edges added since the last [`Graph::reset`].
    num_edges: usize,
    /// Whether every edge added since the last reset matched the layout, in
    /// which case its capacities were written straight into `arcs`.
    fast: bool,
    /// CSR offsets: arcs of node `i` are `arcs[first[i]..first[i + 1]]`.
    first: Vec<u32>,
    arcs: Vec<Arc>,
    /// Search-tree state of each node.
    nodes: Vec<NodeState>,
    /// Fill cursor of the layout build.
    cursor: Vec<u32>,
    active: VecDeque<u32>,
    orphans: VecDeque<u32>,
    /// Flow already committed: terminal capacity cancelled in `add_tedge`.
    flow: f64,
    solved: bool,
}

impl Graph {
    /// An empty graph.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty graph with room for `nodes` nodes and `edges` edges.
    #[must_use]
    pub fn with_capacity(nodes: usize, edges: usize) -> Self {
        let mut g = Self::new();
        g.tr_cap.reserve(nodes);
        g.pending.reserve(edges);
        g
    }

    /// Removes all nodes and edges, keeping the allocated storage.
    ///
    /// If the next graph is built with the same number of nodes and the
    /// same edges (endpoints, in the same order) as the last one solved, its
    /// arc layout is reused as is: [`Graph::add_edge`] then only writes the
    /// two capacities, and [`Graph::maxflow`] skips the layout build. This is
    /// the case of the expansion moves of [`crate::expansion`], whose
    /// graphs differ in capacities only.
    pub fn reset(&mut self) {
        self.tr_cap.clear();
        self.pending.clear();
        self.num_edges = 0;
        self.fast = true;
        self.flow = 0.0;
        self.solved = false;
    }

    /// Number of nodes.
    #[must_use]
    pub fn num_nodes(&self) -> usize {
        self.tr_cap.len()
    }

    /// Number of (bidirectional) edges added with [`Graph::add_edge`].
    #[must_use]
    pub fn num_edges(&self) -> usize {
        self.num_edges
    }

    /// Adds a node with no terminal capacity and returns its index.
    ///
    /// # Panics
    /// If the graph already has `u32::MAX - 2` nodes.
    pub fn add_node(&mut self) -> u32 {
        let id = self.tr_cap.len();
        assert!(id < ORPHAN as usize, "maxflow::Graph: too many nodes");
        self.tr_cap.push(0.0);
        self.solved = false;
        id as u32
    }

    /// Adds `n` nodes and returns the index of the first.
    ///
    /// # Panics
    /// If the total would reach `u32::MAX - 2` nodes.
    pub fn add_nodes(&mut self, n: usize) -> u32 {
        let id = self.tr_cap.len();
        assert!(id + n < ORPHAN as usize, "maxflow::Graph: too many nodes");
        self.tr_cap.resize(id + n, 0.0);
        self.solved = false;
        id as u32
    }

    /// Adds terminal capacities `source → node` (`cap_source`) and
    /// `node → sink` (`cap_sink`); repeated calls accumulate.
    ///
    /// The common part `min(cap_source, cap_sink)` is saturated at once and
    /// counted in the flow, so only the difference is stored.
    ///
    /// # Panics
    /// If `node` is out of range. Capacities must be finite and non-negative
    /// (checked in debug builds).
    pub fn add_tedge(&mut self, node: u32, cap_source: f64, cap_sink: f64) {
        debug_assert!(cap_source >= 0.0 && cap_source.is_finite());
        debug_assert!(cap_sink >= 0.0 && cap_sink.is_finite());
        let t = &mut self.tr_cap[node as usize];
        // Fold the stored residual back into the two capacities, then cancel.
        let (mut s, mut k) = (cap_source, cap_sink);
        if *t > 0.0 {
            s += *t;
        } else {
            k -= *t;
        }
        self.flow += s.min(k);
        *t = s - k;
        self.solved = false;
    }

    /// Adds the arcs `from → to` with capacity `cap` and `to → from` with
    /// capacity `rev_cap`.
    ///
    /// # Panics
    /// If `from == to` or either is out of range. Capacities must be finite
    /// and non-negative (checked in debug builds).
    #[inline]
    pub fn add_edge(&mut self, from: u32, to: u32, cap: f64, rev_cap: f64) {
        let n = self.tr_cap.len();
        if from == to || from.max(to) as usize >= n {
            bad_edge(from, to, n);
        }
        debug_assert!(cap >= 0.0 && cap.is_finite());
        debug_assert!(rev_cap >= 0.0 && rev_cap.is_finite());
        self.solved = false;
        let i = self.num_edges;
        self.num_edges += 1;
        if self.fast {
            if let Some(&e) = self.layout.get(i) {
                if e.from == from && e.to == to {
                    self.arcs[e.fwd as usize].cap = cap;
                    self.arcs[e.rev as usize].cap = rev_cap;
                    return;
                }
            }
            self.leave_layout(i);
        }
        self.pending.push(PendingEdge {
            from,
            to,
            cap,
            rev_cap,
        });
    }

    /// Stops writing into the layout: copies the first `count` layout edges,
    /// with their current (residual) capacities, to the pending list.
    #[cold]
    fn leave_layout(&mut self, count: usize) {
        self.fast = false;
        self.pending.clear();
        for e in &self.layout[..count] {
            self.pending.push(PendingEdge {
                from: e.from,
                to: e.to,
                cap: self.arcs[e.fwd as usize].cap,
                rev_cap: self.arcs[e.rev as usize].cap,
            });
        }
    }

    /// Computes the maximum flow from source to sink (the minimum cut
    /// capacity) and returns it. Afterwards [`Graph::is_source_side`] tells
    /// each node's side of a minimum cut.
    ///
    /// Calling it again without changing the graph returns the same value.
    /// Adding nodes, edges or terminal capacities after a solve (without
    /// [`Graph::reset`]) continues from the residual graph, so the next call
    /// returns the maximum flow of the enlarged graph.
    pub fn maxflow(&mut self) -> f64 {
        if self.solved {
            return self.flow;
        }
        let n = self.tr_cap.len();
        if !(self.fast && self.num_edges == self.layout.len() && n == self.layout_nodes) {
            if self.fast {
                self.leave_layout(self.num_edges);
            }
            self.build_arcs();
        }
        self.push_direct_paths();
        self.init_trees();
        self.run();
        self.solved = true;
        self.flow
    }

    /// Whether `node` is on the source side of the minimum cut found by the
    /// last [`Graph::maxflow`]. Nodes that are in neither search tree (free
    /// nodes, whose side does not change the cut) are reported on the sink
    /// side.
    ///
    /// # Panics
    /// If `node` is out of range, or if the graph changed since the last
    /// [`Graph::maxflow`] (the answer would be stale).
    #[must_use]
    #[inline]
    pub fn is_source_side(&self, node: u32) -> bool {
        assert!(
            self.solved,
            "maxflow::Graph::is_source_side called before maxflow()"
        );
        self.nodes[node as usize].tree == SOURCE
    }

    /// Builds the CSR arc array from the pending edges (counting sort by tail).
    fn build_arcs(&mut self) {
        let n = self.tr_cap.len();
        self.first.clear();
        self.first.resize(n + 1, 0);
        for e in &self.pending {
            self.first[e.from as usize + 1] += 1;
            self.first[e.to as usize + 1] += 1;
        }
        for i in 0..n {
            self.first[i + 1] += self.first[i];
        }
        let m = self.pending.len() * 2;
        assert!(m < u32::MAX as usize, "maxflow::Graph: too many edges");
        self.arcs.clear();
        self.arcs.resize(
            m,
            Arc {
                head: 0,
                sister: 0,
                cap: 0.0,
            },
        );
        self.cursor.clear();
        self.cursor.extend_from_slice(&self.first[..n]);
        self.layout.clear();
        for e in &self.pending {
            let ia = self.cursor[e.from as usize];
            self.cursor[e.from as usize] += 1;
            let ib = self.cursor[e.to as usize];
            self.cursor[e.to as usize] += 1;
            self.arcs[ia as usize] = Arc {
                head: e.to,
                sister: ib,
                cap: e.cap,
            };
            self.arcs[ib as usize] = Arc {
                head: e.from,
                sister: ia,
                cap: e.rev_cap,
            };
            self.layout.push(LayoutEdge {
                from: e.from,
                to: e.to,
                fwd: ia,
                rev: ib,
            });
        }
        self.pending.clear();
        self.layout_nodes = n;
        self.fast = true;
    }

    /// Saturates the paths `source → p → q → sink` of one arc in a single
    /// sweep, before any tree exists. Expansion graphs have terminal capacity
    /// at almost every node, so much of the flow takes such paths; pushing it
    /// here spares the trees the orphans that each saturated root would
    /// create. (Any order of augmentations yields a maximum flow.)
    fn push_direct_paths(&mut self) {
        let tr_cap = &mut self.tr_cap;
        let arcs = &mut self.arcs;
        for p in 0..tr_cap.len() {
            let mut source = tr_cap[p];
            if source <= 0.0 {
                continue;
            }
            let (lo, hi) = (self.first[p] as usize, self.first[p + 1] as usize);
            for a in lo..hi {
                let arc = arcs[a];
                let q = arc.head as usize;
                let sink = -tr_cap[q];
                if sink <= 0.0 || arc.cap <= 0.0 {
                    continue;
                }
                let delta = source.min(sink).min(arc.cap);
                source -= delta;
                tr_cap[q] += delta;
                arcs[a].cap -= delta;
                arcs[arc.sister as usize].cap += delta;
                self.flow += delta;
                if source <= 0.0 {
                    break;
                }
            }
            tr_cap[p] = source;
        }
    }

    /// Roots the two trees at the nodes with terminal capacity.
    fn init_trees(&mut self) {
        self.nodes.clear();
        self.nodes.resize(self.tr_cap.len(), NodeState::FREE);
        self.active.clear();
        self.orphans.clear();
        for (i, (node, &t)) in self.nodes.iter_mut().zip(&self.tr_cap).enumerate() {
            if t != 0.0 {
                *node = NodeState {
                    parent: TERMINAL,
                    stamp: 0,
                    dist: 1,
                    tree: if t > 0.0 { SOURCE } else { SINK },
                    queued: true,
                };
                self.active.push_back(i as u32);
            }
        }
    }

    /// Next active node that is still in a tree.
    fn next_active(&mut self) -> Option<u32> {
        while let Some(p) = self.active.pop_front() {
            let node = &mut self.nodes[p as usize];
            node.queued = false;
            if node.tree != FREE {
                return Some(p);
            }
        }
        None
    }

    /// The main loop: growth, augmentation, adoption.
    fn run(&mut self) {
        let mut time: u32 = 0;
        let mut current: Option<u32> = None;
        loop {
            // Keep expanding the node that found the last path while it is
            // still in a tree (it may have more paths to offer).
            let p = match current.take() {
                Some(p) if self.nodes[p as usize].tree != FREE => p,
                _ => match self.next_active() {
                    Some(p) => p,
                    None => break,
                },
            };
            let Some(bridge) = self.grow(p) else {
                continue;
            };
            current = Some(p);
            time = time.wrapping_add(1);
            if time == 0 {
                // Stamps wrapped: invalidate them all so that no stale stamp
                // passes for current.
                self.nodes.iter_mut().for_each(|s| s.stamp = 0);
                time = 1;
            }
            self.augment(bridge);
            self.adopt(time);
        }
    }

    /// Growth stage from active node `p`. Returns the arc `s → t` that joins a
    /// source-tree node `s` to a sink-tree node `t`, if one is found.
    fn grow(&mut self, p: u32) -> Option<u32> {
        let np = self.nodes[p as usize];
        let (lo, hi) = (
            self.first[p as usize] as usize,
            self.first[p as usize + 1] as usize,
        );
        let child = NodeState {
            parent: NO_PARENT,
            stamp: np.stamp,
            dist: np.dist + 1,
            tree: np.tree,
            queued: true,
        };
        let arcs = &self.arcs;
        for a in lo..hi {
            let arc = arcs[a];
            // Residual capacity in the direction of the tree's flow.
            let cap = if np.tree == SOURCE {
                arc.cap
            } else {
                arcs[arc.sister as usize].cap
            };
            if cap <= 0.0 {
                continue;
            }
            let q = &mut self.nodes[arc.head as usize];
            if q.tree == FREE {
                let queued = q.queued;
                *q = NodeState {
                    parent: arc.sister,
                    ..child
                };
                if !queued {
                    self.active.push_back(arc.head);
                }
            } else if q.tree != np.tree {
                return Some(if np.tree == SOURCE {
                    a as u32
                } else {
                    arc.sister
                });
            }
        }
        None
    }

    /// Pushes the bottleneck flow along the path through `bridge` and
    /// records the orphans it creates.
    fn augment(&mut self, bridge: u32) {
        let b = self.arcs[bridge as usize];
        let s_start = self.arcs[b.sister as usize].head;
        let t_start = b.head;
        // Bottleneck.
        let mut delta = b.cap;
        let mut x = s_start as usize;
        loop {
            let pa = self.nodes[x].parent;
            if pa == TERMINAL {
                delta = delta.min(self.tr_cap[x]);
                break;
            }
            let up = self.arcs[pa as usize];
            delta = delta.min(self.arcs[up.sister as usize].cap);
            x = up.head as usize;
        }
        let mut x = t_start as usize;
        loop {
            let pa = self.nodes[x].parent;
            if pa == TERMINAL {
                delta = delta.min(-self.tr_cap[x]);
                break;
            }
            let up = self.arcs[pa as usize];
            delta = delta.min(up.cap);
            x = up.head as usize;
        }
        debug_assert!(delta > 0.0);
        // Push.
        self.arcs[bridge as usize].cap -= delta;
        self.arcs[b.sister as usize].cap += delta;
        let mut x = s_start as usize;
        loop {
            let pa = self.nodes[x].parent;
            if pa == TERMINAL {
                self.tr_cap[x] -= delta;
                if self.tr_cap[x] == 0.0 {
                    self.make_orphan(x);
                }
                break;
            }
            let up = self.arcs[pa as usize];
            // Flow runs parent → x, i.e. along the sister of the parent arc.
            self.arcs[pa as usize].cap += delta;
            let down = &mut self.arcs[up.sister as usize];
            down.cap -= delta;
            if down.cap == 0.0 {
                self.make_orphan(x);
            }
            x = up.head as usize;
        }
        let mut x = t_start as usize;
        loop {
            let pa = self.nodes[x].parent;
            if pa == TERMINAL {
                self.tr_cap[x] += delta;
                if self.tr_cap[x] == 0.0 {
                    self.make_orphan(x);
                }
                break;
            }
            let up = self.arcs[pa as usize];
            self.arcs[up.sister as usize].cap += delta;
            let a = &mut self.arcs[pa as usize];
            a.cap -= delta;
            if a.cap == 0.0 {
                self.make_orphan(x);
            }
            x = up.head as usize;
        }
        self.flow += delta;
    }

    #[inline]
    fn make_orphan(&mut self, x: usize) {
        self.nodes[x].parent = ORPHAN;
        self.orphans.push_back(x as u32);
    }

    /// Adoption stage: re-attach or free every orphan.
    fn adopt(&mut self, time: u32) {
        while let Some(p) = self.orphans.pop_front() {
            let p = p as usize;
            let tp = self.nodes[p].tree;
            let (lo, hi) = (self.first[p] as usize, self.first[p + 1] as usize);
            let mut best = NO_PARENT;
            let mut best_d = u32::MAX;
            for a in lo..hi {
                let arc = self.arcs[a];
                let q = arc.head as usize;
                if self.nodes[q].tree != tp {
                    continue;
                }
                // The arc q → p (source tree) or p → q (sink tree) must carry
                // residual capacity for q to be a valid parent.
                let cap = if tp == SOURCE {
                    self.arcs[arc.sister as usize].cap
                } else {
                    arc.cap
                };
                if cap <= 0.0 {
                    continue;
                }
                if let Some(d) = self.origin_distance(q, time) {
                    if d < best_d {
                        best = a as u32;
                        best_d = d;
                    }
                }
            }
            if best != NO_PARENT {
                let node = &mut self.nodes[p];
                node.parent = best;
                node.stamp = time;
                node.dist = best_d + 1;
                continue;
            }
            // No valid parent: p leaves its tree.
            self.nodes[p].tree = FREE;
            self.nodes[p].parent = NO_PARENT;
            for a in lo..hi {
                let arc = self.arcs[a];
                let q = arc.head as usize;
                let nq = self.nodes[q];
                if nq.tree != tp {
                    continue;
                }
                let cap = if tp == SOURCE {
                    self.arcs[arc.sister as usize].cap
                } else {
                    arc.cap
                };
                if cap > 0.0 && !nq.queued {
                    self.nodes[q].queued = true;
                    self.active.push_back(arc.head);
                }
                if nq.parent < ORPHAN && self.arcs[nq.parent as usize].head as usize == p {
                    self.make_orphan(q);
                }
            }
        }
    }

    /// Distance from `q` to its terminal if its tree path is intact (reaches
    /// the terminal without meeting an orphan); marks the path with `time`.
    fn origin_distance(&mut self, q: usize, time: u32) -> Option<u32> {
        let mut d: u32 = 0;
        let mut x = q;
        loop {
            let nx = self.nodes[x];
            if nx.stamp == time {
                d += nx.dist;
                break;
            }
            d += 1;
            if nx.parent == TERMINAL {
                self.nodes[x].stamp = time;
                self.nodes[x].dist = 1;
                break;
            }
            if nx.parent >= ORPHAN {
                return None;
            }
            x = self.arcs[nx.parent as usize].head as usize;
        }
        // Mark the verified path so later checks stop early.
        let total = d;
        let mut x = q;
        let mut dx = total;
        while self.nodes[x].stamp != time {
            let node = &mut self.nodes[x];
            node.stamp = time;
            node.dist = dx;
            dx -= 1;
            x = self.arcs[node.parent as usize].head as usize;
        }
        Some(total)
    }
}

/// The panic of [`Graph::add_edge`], out of the hot path.
#[cold]
#[inline(never)]
fn bad_edge(from: u32, to: u32, n: usize) -> ! {
    panic!("maxflow::Graph::add_edge: bad nodes {from} → {to} (graph has {n} nodes, no self-loops)")
}

#[cfg(test)]
mod tests {
    use super::*;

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

    /// A random instance: terminal capacities and edges (possibly with
    /// parallel edges, zero capacities).
    struct Instance {
        n: usize,
        tedges: Vec<(u32, f64, f64)>,
        edges: Vec<(u32, u32, f64, f64)>,
    }

    fn random_instance(rng: &mut Rng, n: usize, m: usize, integer: bool) -> Instance {
        let cap = |rng: &mut Rng| {
            if rng.below(4) == 0 {
                0.0
            } else if integer {
                rng.below(10) as f64
            } else {
                rng.unit() * 5.0
            }
        };
        let mut tedges = Vec::new();
        for i in 0..n {
            let s = cap(rng);
            let t = cap(rng);
            tedges.push((i as u32, s, t));
        }
        let mut edges = Vec::new();
        while edges.len() < m && n > 1 {
            let a = rng.below(n as u64) as u32;
            let b = rng.below(n as u64) as u32;
            if a != b {
                let c = cap(rng);
                let r = cap(rng);
                edges.push((a, b, c, r));
            }
        }
        Instance { n, tedges, edges }
    }

    fn build(inst: &Instance, g: &mut Graph) {
        g.reset();
        g.add_nodes(inst.n);
        for &(i, s, t) in &inst.tedges {
            g.add_tedge(i, s, t);
        }
        for &(a, b, c, r) in &inst.edges {
            g.add_edge(a, b, c, r);
        }
    }

    /// Edmonds–Karp on a dense capacity matrix (node n = source, n+1 = sink).
    fn edmonds_karp(inst: &Instance) -> f64 {
        let n = inst.n + 2;
        let (s, t) = (inst.n, inst.n + 1);
        let mut c = vec![vec![0.0f64; n]; n];
        for &(i, cs, ct) in &inst.tedges {
            c[s][i as usize] += cs;
            c[i as usize][t] += ct;
        }
        for &(a, b, ca, cb) in &inst.edges {
            c[a as usize][b as usize] += ca;
            c[b as usize][a as usize] += cb;
        }
        let mut flow = 0.0;
        loop {
            let mut prev = vec![usize::MAX; n];
            prev[s] = s;
            let mut queue = VecDeque::from([s]);
            while let Some(u) = queue.pop_front() {
                for v in 0..n {
                    if prev[v] == usize::MAX && c[u][v] > 1e-12 {
                        prev[v] = u;
                        queue.push_back(v);
                    }
                }
            }
            if prev[t] == usize::MAX {
                return flow;
            }
            let mut d = f64::INFINITY;
            let mut v = t;
            while v != s {
                d = d.min(c[prev[v]][v]);
                v = prev[v];
            }
            let mut v = t;
            while v != s {
                c[prev[v]][v] -= d;
                c[v][prev[v]] += d;
                v = prev[v];
            }
            flow += d;
        }
    }

    /// Capacity of the cut whose source side is `side`.
    fn cut_capacity(inst: &Instance, side: &[bool]) -> f64 {
        let mut cut = 0.0;
        for &(i, cs, ct) in &inst.tedges {
            cut += if side[i as usize] { ct } else { cs };
        }
        for &(a, b, ca, cb) in &inst.edges {
            let (sa, sb) = (side[a as usize], side[b as usize]);
            if sa && !sb {
                cut += ca;
            }
            if sb && !sa {
                cut += cb;
            }
        }
        cut
    }

    /// Brute-force minimum cut over all 2^n assignments.
    fn brute_min_cut(inst: &Instance) -> f64 {
        let mut best = f64::INFINITY;
        for mask in 0u32..(1 << inst.n) {
            let side: Vec<bool> = (0..inst.n).map(|i| mask >> i & 1 == 1).collect();
            best = best.min(cut_capacity(inst, &side));
        }
        best
    }

    #[test]
    fn doc_example_and_empty_graph() {
        let mut g = Graph::new();
        approx::assert_abs_diff_eq!(g.maxflow(), 0.0);
        let a = g.add_node();
        let b = g.add_node();
        g.add_tedge(a, 3.0, 0.0);
        g.add_tedge(b, 0.0, 2.0);
        g.add_edge(a, b, 1.5, 0.0);
        assert!((g.maxflow() - 1.5).abs() < 1e-12);
        assert!(g.is_source_side(a));
        assert!(!g.is_source_side(b));
    }

    #[test]
    fn tedge_accumulates_and_cancels() {
        let mut g = Graph::new();
        let a = g.add_node();
        g.add_tedge(a, 2.0, 5.0);
        g.add_tedge(a, 4.0, 0.0);
        // source 6, sink 5: flow 5 through the node.
        assert!((g.maxflow() - 5.0).abs() < 1e-12);
        assert!(g.is_source_side(a));
    }

    #[test]
    fn maxflow_equals_min_cut_brute_force() {
        let mut rng = Rng(facecore::rand::SplitMix64::new(7));
        let mut g = Graph::new();
        for trial in 0..300 {
            let n = 1 + rng.below(10) as usize;
            let m = rng.below(3 * n as u64 + 1) as usize;
            let inst = random_instance(&mut rng, n, m, trial % 2 == 0);
            build(&inst, &mut g);
            let flow = g.maxflow();
            let side: Vec<bool> = (0..n as u32).map(|i| g.is_source_side(i)).collect();
            let cut = cut_capacity(&inst, &side);
            let best = brute_min_cut(&inst);
            assert!(
                (flow - best).abs() <= 1e-9 * (1.0 + best),
                "trial {trial}: flow {flow} vs min cut {best}"
            );
            assert!(
                (cut - best).abs() <= 1e-9 * (1.0 + best),
                "trial {trial}: cut of returned side {cut} vs min cut {best}"
            );
        }
    }

    #[test]
    fn maxflow_matches_edmonds_karp_on_larger_graphs() {
        let mut rng = Rng(facecore::rand::SplitMix64::new(11));
        let mut g = Graph::new();
        for trial in 0..40 {
            let n = 20 + rng.below(60) as usize;
            let m = n * (1 + rng.below(4) as usize);
            let inst = random_instance(&mut rng, n, m, trial % 3 == 0);
            build(&inst, &mut g);
            let flow = g.maxflow();
            let reference = edmonds_karp(&inst);
            let side: Vec<bool> = (0..n as u32).map(|i| g.is_source_side(i)).collect();
            let cut = cut_capacity(&inst, &side);
            assert!(
                (flow - reference).abs() <= 1e-9 * (1.0 + reference),
                "trial {trial}: BK {flow} vs Edmonds–Karp {reference}"
            );
            assert!(
                (cut - reference).abs() <= 1e-9 * (1.0 + reference),
                "trial {trial}: cut {cut} vs flow {reference}"
            );
        }
    }

    #[test]
    fn grid_graph_matches_edmonds_karp() {
        // A 4-connected grid like the expansion graphs, with many terminals.
        let mut rng = Rng(facecore::rand::SplitMix64::new(3));
        let (w, h) = (12usize, 9usize);
        let n = w * h;
        let mut inst = Instance {
            n,
            tedges: Vec::new(),
            edges: Vec::new(),
        };
        for i in 0..n {
            let x = rng.unit() * 2.0 - 1.0;
            inst.tedges.push((i as u32, x.max(0.0), (-x).max(0.0)));
        }
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as u32;
                let c = rng.unit() * 0.6;
                if x + 1 < w {
                    inst.edges.push((i, i + 1, c, c));
                }
                if y + 1 < h {
                    inst.edges.push((i, i + w as u32, c, 0.5 * c));
                }
            }
        }
        let mut g = Graph::new();
        build(&inst, &mut g);
        let flow = g.maxflow();
        let reference = edmonds_karp(&inst);
        assert!((flow - reference).abs() <= 1e-9 * (1.0 + reference));
    }

    #[test]
    fn reset_reuses_storage_and_layout() {
        let mut rng = Rng(facecore::rand::SplitMix64::new(5));
        let inst = random_instance(&mut rng, 50, 150, false);
        let mut g = Graph::new();
        build(&inst, &mut g);
        let f1 = g.maxflow();
        let arcs_ptr = g.arcs.as_ptr();
        // Same topology, new capacities: the layout is reused and the flow
        // matches a reference solve of the new capacities.
        for trial in 0..20 {
            let mut other = random_instance(&mut rng, 50, 0, trial % 2 == 0);
            other.edges = inst
                .edges
                .iter()
                .map(|&(a, b, _, _)| (a, b, rng.unit() * 3.0, rng.unit()))
                .collect();
            build(&other, &mut g);
            assert!(g.fast, "layout not reused");
            let f = g.maxflow();
            let reference = edmonds_karp(&other);
            assert!((f - reference).abs() <= 1e-9 * (1.0 + reference));
        }
        build(&inst, &mut g);
        assert!((g.maxflow() - f1).abs() < 1e-12);
        assert_eq!(arcs_ptr, g.arcs.as_ptr(), "arc storage was reallocated");
    }

    #[test]
    fn changed_topology_after_reset_is_rebuilt() {
        let mut rng = Rng(facecore::rand::SplitMix64::new(8));
        let mut g = Graph::new();
        for trial in 0..30 {
            let mut inst = random_instance(&mut rng, 30, 90, false);
            if trial % 3 == 1 {
                // Same prefix of edges as before but a different tail.
                inst.edges.truncate(40 + trial);
            }
            build(&inst, &mut g);
            let f = g.maxflow();
            let reference = edmonds_karp(&inst);
            assert!(
                (f - reference).abs() <= 1e-9 * (1.0 + reference),
                "trial {trial}: {f} vs {reference}"
            );
        }
    }

    #[test]
    fn adding_after_a_solve_continues_from_the_residual_graph() {
        let mut rng = Rng(facecore::rand::SplitMix64::new(13));
        let mut g = Graph::new();
        for trial in 0..30 {
            let whole = random_instance(&mut rng, 25, 80, trial % 2 == 0);
            let split = whole.edges.len() / 2;
            g.reset();
            g.add_nodes(whole.n - 3);
            for &(i, s, t) in &whole.tedges[..whole.n - 3] {
                g.add_tedge(i, s, t);
            }
            for &(a, b, c, r) in &whole.edges[..split] {
                if (a as usize) < whole.n - 3 && (b as usize) < whole.n - 3 {
                    g.add_edge(a, b, c, r);
                }
            }
            let _ = g.maxflow();
            g.add_nodes(3);
            for &(i, s, t) in &whole.tedges[whole.n - 3..] {
                g.add_tedge(i, s, t);
            }
            for &(a, b, c, r) in &whole.edges[..split] {
                if (a as usize) >= whole.n - 3 || (b as usize) >= whole.n - 3 {
                    g.add_edge(a, b, c, r);
                }
            }
            for &(a, b, c, r) in &whole.edges[split..] {
                g.add_edge(a, b, c, r);
            }
            let f = g.maxflow();
            let reference = edmonds_karp(&whole);
            assert!(
                (f - reference).abs() <= 1e-9 * (1.0 + reference),
                "trial {trial}: incremental {f} vs {reference}"
            );
            let side: Vec<bool> = (0..whole.n as u32).map(|i| g.is_source_side(i)).collect();
            assert!((cut_capacity(&whole, &side) - reference).abs() <= 1e-9 * (1.0 + reference));
        }
    }
}
