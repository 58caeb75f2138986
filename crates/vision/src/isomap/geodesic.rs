//! The k-NN graph: connected components and Dijkstra geodesic distances.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// A Dijkstra queue entry (distance, point), ordered so the max-heap pops the nearest first.
#[derive(Clone, Copy, PartialEq)]
struct HeapItem(f64, usize);
impl Eq for HeapItem {}
impl PartialOrd for HeapItem {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for HeapItem {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then_with(|| o.1.cmp(&self.1))
    }
}

/// The symmetrised k-NN graph: per point, its (neighbour, distance) edges.
pub(super) struct Graph {
    pub(super) adj: Vec<Vec<(usize, f64)>>,
}

impl Graph {
    pub(super) fn components(&self) -> (usize, Vec<usize>) {
        let n = self.adj.len();
        let mut comp = vec![usize::MAX; n];
        let mut nc = 0;
        for s in 0..n {
            if comp[s] != usize::MAX {
                continue;
            }
            let mut stack = vec![s];
            comp[s] = nc;
            while let Some(u) = stack.pop() {
                for &(v, _) in &self.adj[u] {
                    if comp[v] == usize::MAX {
                        comp[v] = nc;
                        stack.push(v);
                    }
                }
            }
            nc += 1;
        }
        (nc, comp)
    }

    pub(super) fn add_edge(&mut self, a: usize, b: usize, w: f64) {
        if !self.adj[a].iter().any(|&(v, _)| v == b) {
            self.adj[a].push((b, w));
            self.adj[b].push((a, w));
        }
    }

    pub(super) fn dijkstra(&self, src: usize) -> Vec<f64> {
        let n = self.adj.len();
        let mut d = vec![f64::INFINITY; n];
        let mut heap = BinaryHeap::with_capacity(n);
        d[src] = 0.0;
        heap.push(HeapItem(0.0, src));
        while let Some(HeapItem(du, u)) = heap.pop() {
            if du > d[u] {
                continue;
            }
            for &(v, w) in &self.adj[u] {
                let nd = du + w;
                if nd < d[v] {
                    d[v] = nd;
                    heap.push(HeapItem(nd, v));
                }
            }
        }
        d
    }
}
