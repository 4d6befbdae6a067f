//! The event calendar: one pending event per particle, ordered by time.
//!
//! Each particle owns exactly one entry (its earliest predicted event), so a stale event is
//! never removed from the calendar: it is simply overwritten when the particle is predicted
//! again, and events invalidated by a partner's collision are recognised by the partner's
//! event counter when they come due (see `world.rs`).
//!
//! Ties are broken by particle index (lower first) in every implementation, so that the fast
//! tree and the sorted-vector reference pop events in exactly the same order.

use super::particles::{prefetch, select_f64};

/// What every calendar offers.
pub trait Calendar {
    /// A calendar for `n` particles, all entries at +∞.
    fn with_len(n: usize) -> Self;
    /// Set particle `i`'s entry to time `t`.
    fn set(&mut self, i: usize, t: f64);
    /// The particle with the earliest entry and its time.
    fn min(&self) -> (usize, f64);
    /// Particle `i`'s entry.
    fn time(&self, i: usize) -> f64;
    /// Multiply every time by `f` (> 0). Order is preserved.
    fn scale_times(&mut self, f: f64);
    /// Heap bytes held.
    fn memory_bytes(&self) -> usize;
    /// Ask for what `set(i, _)` will read, ahead of the call (a hint; no effect by default).
    #[inline(always)]
    fn prefetch(&self, _i: usize) {}
}

/// A binary tournament tree over the particles: O(log N) update, O(1) minimum.
/// Internal node k (1 ≤ k < size) holds the winner of its children 2k and 2k+1, as the pair
/// (time, particle); the leaves are the particles' own times. An update walks from the leaf to
/// the root comparing the carried winner with the sibling node, which lies next to the node in
/// memory: one cache line per level, and the address of every level is known in advance, so
/// that at large N the cache misses of the lower levels overlap instead of each waiting for the
/// one before (as they would if nodes held only particle numbers and times were read through
/// them).
#[derive(Clone, Debug)]
pub struct TournamentTree {
    /// Leaves: n rounded up to an even number (≥ 2). Leaf i is node size + i, so that a
    /// leaf's sibling is always a leaf and an internal node's always internal; no power of two
    /// is needed (every node in [2, 2·size) has exactly one parent, and all paths end at the
    /// root), which at N = 10⁷ saves 40 % of the tree.
    size: usize,
    /// Leaf times; padding leaves (index ≥ n) stay at +∞.
    times: Vec<f64>,
    /// Winner time per internal node (index 0 unused).
    node_t: Vec<f64>,
    /// Winner particle per internal node.
    node_i: Vec<u32>,
}

/// The earlier of two entries; on a tie the lower particle index. Without a branch: which
/// one wins is unpredictable.
#[inline(always)]
fn earlier(a: (f64, u32), b: (f64, u32)) -> (f64, u32) {
    let b_wins = (b.0 < a.0) | ((b.0 == a.0) & (b.1 < a.1));
    (
        select_f64(b_wins, b.0, a.0),
        std::hint::select_unpredictable(b_wins, b.1, a.1),
    )
}

impl Calendar for TournamentTree {
    fn with_len(n: usize) -> Self {
        let size = n.max(2).next_multiple_of(2);
        let mut t = TournamentTree {
            size,
            times: vec![f64::INFINITY; size],
            node_t: vec![f64::INFINITY; size],
            node_i: vec![0; size],
        };
        for k in (1..size).rev() {
            let (a, b) = (2 * k, 2 * k + 1);
            let w = if a >= size {
                earlier(
                    (t.times[a - size], (a - size) as u32),
                    (t.times[b - size], (b - size) as u32),
                )
            } else {
                earlier((t.node_t[a], t.node_i[a]), (t.node_t[b], t.node_i[b]))
            };
            (t.node_t[k], t.node_i[k]) = w;
        }
        t
    }

    #[inline]
    fn set(&mut self, i: usize, t: f64) {
        self.times[i] = t;
        let s = i ^ 1;
        let mut w = earlier((t, i as u32), (self.times[s], s as u32));
        let mut k = (i + self.size) >> 1;
        loop {
            // A node whose winner is unchanged changes nothing above it.
            if (self.node_t[k] == w.0) & (self.node_i[k] == w.1) {
                break;
            }
            self.node_t[k] = w.0;
            self.node_i[k] = w.1;
            if k == 1 {
                break;
            }
            let s = k ^ 1;
            w = earlier(w, (self.node_t[s], self.node_i[s]));
            k >>= 1;
        }
    }

    #[inline]
    fn min(&self) -> (usize, f64) {
        (self.node_i[1] as usize, self.node_t[1])
    }

    fn time(&self, i: usize) -> f64 {
        self.times[i]
    }

    fn scale_times(&mut self, f: f64) {
        for t in self.times.iter_mut().chain(self.node_t.iter_mut()) {
            *t *= f;
        }
    }

    fn memory_bytes(&self) -> usize {
        8 * self.times.len() + 8 * self.node_t.len() + 4 * self.node_i.len()
    }

    /// The leaf and the lowest levels of i's path: the levels that are cache misses at large N
    /// (the upper ones are shared by every path and stay cached).
    #[inline(always)]
    fn prefetch(&self, i: usize) {
        prefetch(&self.times[i]);
        let mut k = (i + self.size) >> 1;
        for _ in 0..4 {
            prefetch(&self.node_t[k]);
            prefetch(&self.node_i[k]);
            k >>= 1;
        }
    }
}

/// Reference calendar for tests: a vector of (time, particle) kept sorted.
/// O(N) per update; obviously correct.
#[derive(Clone, Debug)]
pub struct SortedVec {
    entries: Vec<(f64, usize)>,
    times: Vec<f64>,
}

impl SortedVec {
    fn key_less(a: (f64, usize), b: (f64, usize)) -> bool {
        a.0 < b.0 || (a.0 == b.0 && a.1 < b.1)
    }
}

impl Calendar for SortedVec {
    fn with_len(n: usize) -> Self {
        SortedVec {
            entries: (0..n).map(|i| (f64::INFINITY, i)).collect(),
            times: vec![f64::INFINITY; n],
        }
    }

    fn set(&mut self, i: usize, t: f64) {
        let old = (self.times[i], i);
        let pos = self.entries.iter().position(|&e| e.1 == old.1).expect("entry present");
        self.entries.remove(pos);
        let new = (t, i);
        let at = self.entries.partition_point(|&e| Self::key_less(e, new));
        self.entries.insert(at, new);
        self.times[i] = t;
    }

    fn min(&self) -> (usize, f64) {
        let (t, i) = self.entries[0];
        (i, t)
    }

    fn time(&self, i: usize) -> f64 {
        self.times[i]
    }

    fn scale_times(&mut self, f: f64) {
        for e in &mut self.entries {
            e.0 *= f;
        }
        for t in &mut self.times {
            *t *= f;
        }
    }

    fn memory_bytes(&self) -> usize {
        16 * self.entries.len() + 8 * self.times.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn tree_and_sorted_vector_agree() {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
        for n in [1usize, 2, 3, 5, 7, 9, 33, 64, 100, 1001] {
            let mut a = TournamentTree::with_len(n);
            let mut b = SortedVec::with_len(n);
            for _ in 0..2000 {
                let i = rng.gen_range(0..n);
                // Coarse times so that ties occur and their order is checked too.
                let t = (rng.gen_range(0..50) as f64) * 0.5;
                a.set(i, t);
                b.set(i, t);
                assert_eq!(a.min(), b.min());
            }
        }
    }
}
