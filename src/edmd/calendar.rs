//! The event calendar: one pending event per particle, ordered by time.
//!
//! Each particle owns exactly one entry (its earliest predicted event), so a stale event is
//! never removed from the calendar: it is simply overwritten when the particle is predicted
//! again, and events invalidated by a partner's collision are recognised by the partner's
//! event counter when they come due (see `world.rs`).
//!
//! Ties are broken by particle index (lower first) in every implementation, so that the fast
//! tree and the sorted-vector reference pop events in exactly the same order.

/// What every calendar offers.
pub trait Calendar {
    /// A calendar for `n` particles, all entries at +∞.
    fn with_len(n: usize) -> Self;
    /// Set particle `i`'s entry to time `t`.
    fn set(&mut self, i: usize, t: f64);
    /// The particle with the earliest entry and its time.
    fn min(&self) -> (usize, f64);
    /// Multiply every time by `f` (> 0). Order is preserved.
    fn scale_times(&mut self, f: f64);
    /// Heap bytes held.
    fn memory_bytes(&self) -> usize;
}

/// A complete binary tournament tree over the particles: O(log N) update, O(1) minimum.
/// Internal node k holds the winner (earliest particle) of its two children 2k and 2k+1;
/// leaves are at positions `size..2*size`.
#[derive(Clone, Debug)]
pub struct TournamentTree {
    size: usize,
    /// Winner index per internal node (index 0 unused). Padding leaves map to `n` (time +∞).
    winner: Vec<u32>,
    times: Vec<f64>,
}

impl TournamentTree {
    #[inline]
    fn leaf_particle(&self, node: usize) -> u32 {
        let p = node - self.size;
        if p < self.times.len() - 1 {
            p as u32
        } else {
            (self.times.len() - 1) as u32
        }
    }

    #[inline]
    fn better(&self, a: u32, b: u32) -> u32 {
        // Earlier time wins; on a tie the lower index (the left subtree) wins.
        let (ta, tb) = (self.times[a as usize], self.times[b as usize]);
        if tb < ta || (tb == ta && b < a) {
            b
        } else {
            a
        }
    }

    #[inline]
    fn child_winner(&self, c: usize) -> u32 {
        if c >= self.size {
            self.leaf_particle(c)
        } else {
            self.winner[c]
        }
    }
}

impl Calendar for TournamentTree {
    fn with_len(n: usize) -> Self {
        let size = n.max(2).next_power_of_two();
        let mut t = TournamentTree {
            size,
            winner: vec![0; size],
            times: vec![f64::INFINITY; n + 1],
        };
        for k in (1..size).rev() {
            t.winner[k] = t.better(t.child_winner(2 * k), t.child_winner(2 * k + 1));
        }
        t
    }

    #[inline]
    fn set(&mut self, i: usize, t: f64) {
        self.times[i] = t;
        let me = i as u32;
        let mut k = (i + self.size) >> 1;
        while k >= 1 {
            let w = self.better(self.child_winner(2 * k), self.child_winner(2 * k + 1));
            let old = self.winner[k];
            self.winner[k] = w;
            // Above a node whose winner is unchanged and is not i, nothing changed.
            if w == old && w != me {
                break;
            }
            k >>= 1;
        }
    }

    #[inline]
    fn min(&self) -> (usize, f64) {
        let w = self.winner[1] as usize;
        (w, self.times[w])
    }

    fn scale_times(&mut self, f: f64) {
        for t in &mut self.times {
            *t *= f;
        }
    }

    fn memory_bytes(&self) -> usize {
        4 * self.winner.len() + 8 * self.times.len()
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
        for n in [1usize, 2, 3, 7, 64, 100] {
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
