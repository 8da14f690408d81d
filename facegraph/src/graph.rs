//! The motion graph over expression labels (paper §5: labels are expression states, clips the
//! actions between them).
//!
//! Every label of the database is a node. A transition `a → b` (including `a → a`, used for
//! loops, repeats and chains of clips of one label) is allowed unless listed in
//! [`crate::PlannerConfig::forbidden`]. Dead ends are pruned: only the largest strongly
//! connected part is kept (most labels, then most clips, then the smallest label); requesting a
//! pruned label is a [`crate::GraphError::Unreachable`] error that names it. Where `b` cannot
//! follow `a` directly, the planner inserts the labels of the shortest path (fewest hops; ties
//! broken by label order), each played once.

use std::collections::VecDeque;

use facecore::clip::Label;

use crate::clips::ClipDatabase;

/// Labels, their clips and the allowed transitions between them.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionGraph {
    labels: Vec<Label>,
    clips_of: Vec<Vec<usize>>,
    allowed: Vec<bool>,
    kept: Vec<bool>,
}

impl MotionGraph {
    /// Builds the graph of `db`'s labels with every transition allowed except `forbidden`.
    #[must_use]
    pub fn new(db: &ClipDatabase, forbidden: &[(Label, Label)]) -> Self {
        let (labels, clips_of): (Vec<Label>, Vec<Vec<usize>>) = db.labels().into_iter().unzip();
        let n = labels.len();
        let mut allowed = vec![true; n * n];
        for (a, b) in forbidden {
            if let (Ok(i), Ok(j)) = (labels.binary_search(a), labels.binary_search(b)) {
                allowed[i * n + j] = false;
            }
        }
        // Transitive closure (labels are few: Floyd–Warshall on booleans).
        let mut reach = allowed.clone();
        for k in 0..n {
            for i in 0..n {
                if reach[i * n + k] {
                    for j in 0..n {
                        if reach[k * n + j] {
                            reach[i * n + j] = true;
                        }
                    }
                }
            }
        }
        let mut best: Option<(usize, usize, Vec<bool>)> = None;
        let mut seen = vec![false; n];
        for a in 0..n {
            if seen[a] {
                continue;
            }
            let comp: Vec<bool> = (0..n)
                .map(|b| b == a || (reach[a * n + b] && reach[b * n + a]))
                .collect();
            let size = comp.iter().filter(|&&c| c).count();
            let clips: usize = (0..n).filter(|&b| comp[b]).map(|b| clips_of[b].len()).sum();
            for b in 0..n {
                seen[b] |= comp[b];
            }
            // Components are visited in label order, so `>` keeps the smallest label on ties.
            if best
                .as_ref()
                .is_none_or(|(s, c, _)| (size, clips) > (*s, *c))
            {
                best = Some((size, clips, comp));
            }
        }
        let kept = best.map(|b| b.2).unwrap_or_default();
        Self {
            labels,
            clips_of,
            allowed,
            kept,
        }
    }

    /// The labels, sorted.
    #[must_use]
    pub fn labels(&self) -> &[Label] {
        &self.labels
    }

    /// Index of `label`.
    #[must_use]
    pub fn index(&self, label: &Label) -> Option<usize> {
        self.labels.binary_search(label).ok()
    }

    /// The clips of label `i`, in database order.
    #[must_use]
    pub fn clips_of(&self, i: usize) -> &[usize] {
        &self.clips_of[i]
    }

    /// Whether label `i` survived the pruning.
    #[must_use]
    pub fn is_kept(&self, i: usize) -> bool {
        self.kept.get(i).copied().unwrap_or(false)
    }

    /// The kept labels, comma-separated.
    #[must_use]
    pub fn kept_names(&self) -> String {
        (0..self.labels.len())
            .filter(|&i| self.is_kept(i))
            .map(|i| self.labels[i].as_str())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Whether `b` may follow `a` directly (both must be kept).
    #[must_use]
    pub fn allowed(&self, a: usize, b: usize) -> bool {
        self.is_kept(a) && self.is_kept(b) && self.allowed[a * self.labels.len() + b]
    }

    /// The labels to insert between `a` and `b` (empty when `b` may follow `a` directly), or
    /// `None` when `b` cannot be reached from `a` among the kept labels.
    #[must_use]
    pub fn path(&self, a: usize, b: usize) -> Option<Vec<usize>> {
        if self.allowed(a, b) {
            return Some(Vec::new());
        }
        if !self.is_kept(a) || !self.is_kept(b) {
            return None;
        }
        let n = self.labels.len();
        let mut prev = vec![usize::MAX; n];
        let mut queue = VecDeque::new();
        // Breadth first from a's successors; labels in sorted order break ties.
        for s in 0..n {
            if s != a && self.allowed(a, s) {
                prev[s] = a;
                queue.push_back(s);
            }
        }
        while let Some(u) = queue.pop_front() {
            if self.allowed(u, b) {
                let mut path = vec![u];
                let mut v = u;
                while prev[v] != a {
                    v = prev[v];
                    path.push(v);
                }
                path.reverse();
                return Some(path);
            }
            for s in 0..n {
                if prev[s] == usize::MAX && s != a && self.allowed(u, s) {
                    prev[s] = u;
                    queue.push_back(s);
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use facecore::ClipSpan;

    fn db(labels: &[&str]) -> ClipDatabase {
        let spans = labels
            .iter()
            .enumerate()
            .map(|(i, l)| ClipSpan::new(Label::new(*l).unwrap(), i * 10, i * 10 + 9).unwrap())
            .collect();
        ClipDatabase::from_spans(spans, 1000).unwrap()
    }

    fn l(s: &str) -> Label {
        Label::new(s).unwrap()
    }

    #[test]
    fn shortest_path_and_pruning() {
        let d = db(&["a", "b", "c", "dead"]);
        // a→c forbidden: path a → b → c. `dead` can be entered but never left: pruned.
        let forbidden = vec![
            (l("a"), l("c")),
            (l("dead"), l("a")),
            (l("dead"), l("b")),
            (l("dead"), l("c")),
        ];
        let g = MotionGraph::new(&d, &forbidden);
        let (a, b, c, dead) = (0, 1, 2, 3);
        assert_eq!(g.path(a, c), Some(vec![b]));
        assert_eq!(g.path(c, a), Some(vec![]));
        assert!(!g.is_kept(dead));
        assert_eq!(g.path(a, dead), None);
        assert_eq!(g.kept_names(), "a, b, c");
    }
}
