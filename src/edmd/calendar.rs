//! The event calendar: one pending event per particle, ordered by time.
//!
//! Each particle owns exactly one entry (its earliest predicted event), so a stale event is
//! never removed from the calendar: it is simply overwritten when the particle is predicted
//! again, and events invalidated by a partner's collision are recognised by the partner's
//! event counter when they come due (see `world.rs`).
//!
//! Ties are broken by particle index (lower first) in every implementation, so that the fast
//! tree and the sorted-vector reference pop events in exactly the same order.

use super::particles::{prefetch_to, select_f64};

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
    /// Ask for what `set(i, _)` will read, ahead of the call (a hint; no effect by default), for
    /// this event or with `AHEAD` a later one (`particles::prefetch_to`).
    #[inline(always)]
    fn prefetch<const AHEAD: bool>(&self, _i: usize) {}
    /// The particles with the second and third earliest entries, if the calendar knows them
    /// cheaply: the next two events' (a hint for prefetching two events ahead). `memo` carries
    /// work from one call to the next (`Lookahead`); a fresh one is always right.
    #[inline(always)]
    fn next_two(&self, _memo: &mut Lookahead) -> (Option<usize>, Option<usize>) {
        (None, None)
    }
}

/// What `TournamentTree::next_two` learns about the path of the second entry r below the
/// node c it won: the best two of r's rivals there (r's leaf mates and siblings), and where
/// the best is. When r's event comes next, as it nearly always does, the call then walks r's
/// path from c up only: the events in between update other paths (c's subtree holds
/// neither the particle they move nor, mostly, its partner). If one did update it, the
/// hint is only less exact.
#[derive(Clone, Copy, Debug)]
pub struct Lookahead {
    r: u32,
    node: usize,
    first: (f64, u32),
    second: (f64, u32),
    group: usize,
    lane: usize,
}

impl Lookahead {
    /// One level of a walk up a path, from the child in lane `l` of node p's group `g`: its
    /// three siblings' earliest is met, and the best two so far kept without branches on the
    /// times (which level wins is unpredictable).
    #[inline(always)]
    fn meet(&mut self, p: usize, l: usize, g: &Group) {
        let b = sooner_without(&g.t, g.i, l);
        let b_wins = b.0 < self.first.0;
        self.second = sooner(self.second, if b_wins { self.first } else { b });
        self.first = if b_wins { b } else { self.first };
        self.group = std::hint::select_unpredictable(b_wins, p, self.group);
        self.lane = std::hint::select_unpredictable(b_wins, l, self.lane);
    }
}

impl Default for Lookahead {
    fn default() -> Self {
        Lookahead {
            r: u32::MAX,
            node: 0,
            first: (f64::INFINITY, u32::MAX),
            second: (f64::INFINITY, u32::MAX),
            group: 0,
            lane: 0,
        }
    }
}

/// A four-way tournament tree over the particles, with eight-way leaf groups: O(log N) update,
/// O(1) minimum.
///
/// Internal nodes are numbered 1 ..= m (m ≡ 1 mod 4) and the children of node k are nodes
/// 4k − 2 ..= 4k + 1, so that the parent of node c is (c + 2)/4 and the four children of a node
/// lie side by side. The nodes p0 ..= m (p0 = ⌈m/4⌉), whose children would lie beyond m, are
/// the lowest: node p0 + q holds leaf group q, the times of particles 8q ..= 8q + 7 (padding at
/// +∞) in one cache line. Each other node's winner (time, particle) is stored with its three
/// siblings' in its parent's group, one cache line: an update walks from the leaf group to the
/// root and reads one line per level. Against a binary tree (two lines per level: times and
/// particles) this cuts the levels from 20 to 10 at N = 10⁶ and the lines of the lower levels,
/// the cache misses at large N, still more; the addresses of every level are known in advance,
/// so that those misses overlap. It stores 8 bytes per particle for the times and 64/24 for
/// the groups (four-way leaf groups would take 64/12: the eight-way ones save 2.7 bytes per
/// particle for four more comparisons per update).
#[derive(Clone, Debug)]
pub struct TournamentTree {
    /// Leaf times in groups of eight: particle i at `leaf[i / LEAF].0[i % LEAF]`.
    leaf: Vec<Times>,
    /// The first of the lowest nodes: ⌈m/4⌉ (node p0 + q holds leaf group q).
    p0: usize,
    /// For each internal node p < p0 (whose children are internal): its children's winners
    /// (index 0 unused).
    kids: Vec<Group>,
    /// The winner of the whole tree (node 1).
    root: (f64, u32),
}

/// Particles per leaf group.
const LEAF: usize = 8;

/// Levels of a path above its leaf group that `prefetch` asks for: at N = 10⁶ the lower four
/// are cache misses (their groups span 2 MB to 31 kB); four won over two (1.06) and over six
/// (1.02), docs/PERFORMANCE.md, tenth session.
const PREFETCH_LEVELS: usize = 4;

/// The times of one leaf group, in one cache line.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
struct Times([f64; LEAF]);

/// The winners of four sibling nodes, times and particles, in one cache line.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
struct Group {
    t: [f64; 4],
    i: [u32; 4],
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

/// The earliest of a group of four (two levels of `earlier`, the pairs side by side).
#[inline(always)]
fn winner(t: &[f64; 4], i: [u32; 4]) -> (f64, u32) {
    earlier(earlier((t[0], i[0]), (t[1], i[1])), earlier((t[2], i[2]), (t[3], i[3])))
}

/// The earliest of a group of four other than entry `lane` (which loses to any entry). It
/// does not depend on the entry that replaces `lane`'s, so an update's chain of dependent
/// operations is one `earlier` per level, not a store, a reload and two `earlier`.
#[inline(always)]
fn winner_without(t: &[f64; 4], i: [u32; 4], lane: usize) -> (f64, u32) {
    let e = |k: usize| {
        let out = k == lane;
        (
            select_f64(out, f64::INFINITY, t[k]),
            std::hint::select_unpredictable(out, u32::MAX, i[k]),
        )
    };
    earlier(earlier(e(0), e(1)), earlier(e(2), e(3)))
}

/// The earliest of a leaf group (three levels of `earlier`, each level's pairs side by side).
#[inline(always)]
fn leaf_winner(t: &[f64; LEAF], i: [u32; LEAF]) -> (f64, u32) {
    let lo = winner(&[t[0], t[1], t[2], t[3]], [i[0], i[1], i[2], i[3]]);
    let hi = winner(&[t[4], t[5], t[6], t[7]], [i[4], i[5], i[6], i[7]]);
    earlier(lo, hi)
}

/// The earliest of a leaf group other than entry `lane`, as `winner_without`.
#[inline(always)]
fn leaf_winner_without(t: &[f64; LEAF], i: [u32; LEAF], lane: usize) -> (f64, u32) {
    let t: [f64; LEAF] = std::array::from_fn(|k| select_f64(k == lane, f64::INFINITY, t[k]));
    let i: [u32; LEAF] = std::array::from_fn(|k| std::hint::select_unpredictable(k == lane, u32::MAX, i[k]));
    leaf_winner(&t, i)
}

/// The earlier of two entries by time alone (on a tie, either): for hints, where ties do not
/// matter and the index comparison would double the chain of dependent operations.
#[inline(always)]
fn sooner(a: (f64, u32), b: (f64, u32)) -> (f64, u32) {
    let b_wins = b.0 < a.0;
    (
        select_f64(b_wins, b.0, a.0),
        std::hint::select_unpredictable(b_wins, b.1, a.1),
    )
}

/// As `winner_without`, by time alone (`sooner`).
#[inline(always)]
fn sooner_without(t: &[f64; 4], i: [u32; 4], lane: usize) -> (f64, u32) {
    let e = |k: usize| (select_f64(k == lane, f64::INFINITY, t[k]), i[k]);
    sooner(sooner(e(0), e(1)), sooner(e(2), e(3)))
}

/// As `leaf_winner_without`, by time alone (`sooner`).
#[inline(always)]
fn leaf_sooner_without(t: &[f64; LEAF], i: [u32; LEAF], lane: usize) -> (f64, u32) {
    let e = |k: usize| (select_f64(k == lane, f64::INFINITY, t[k]), i[k]);
    let lo = sooner(sooner(e(0), e(1)), sooner(e(2), e(3)));
    let hi = sooner(sooner(e(4), e(5)), sooner(e(6), e(7)));
    sooner(lo, hi)
}

impl TournamentTree {
    /// The particles of leaf group q.
    #[inline(always)]
    fn leaf_particles(q: usize) -> [u32; LEAF] {
        let b = (LEAF * q) as u32;
        std::array::from_fn(|k| b + k as u32)
    }

    /// Store `w` as the winner of node c (in its parent's group, or as the root's).
    fn put(&mut self, c: usize, w: (f64, u32)) {
        if c == 1 {
            self.root = w;
        } else {
            let g = &mut self.kids[(c + 2) / 4];
            g.t[(c + 2) % 4] = w.0;
            g.i[(c + 2) % 4] = w.1;
        }
    }

    /// Enter `w` as the winner of node c and carry it up while it changes something.
    #[inline(always)]
    fn carry(&mut self, mut c: usize, mut w: (f64, u32)) {
        loop {
            if c == 1 {
                self.root = w;
                return;
            }
            let (p, lane) = ((c + 2) / 4, (c + 2) % 4);
            let g = &mut self.kids[p];
            // A node whose winner is unchanged changes nothing above it.
            if (g.t[lane] == w.0) & (g.i[lane] == w.1) {
                return;
            }
            let o = winner_without(&g.t, g.i, lane);
            g.t[lane] = w.0;
            g.i[lane] = w.1;
            w = earlier(w, o);
            c = p;
        }
    }
}

impl Calendar for TournamentTree {
    fn with_len(n: usize) -> Self {
        // The least m ≡ 1 (mod 4) whose (3m + 1)/4 lowest nodes hold n leaves, eight each
        // (each step of m adds 3 lowest nodes, 24 leaves).
        let m = 1 + 4 * n.saturating_sub(LEAF).div_ceil(3 * LEAF);
        let p0 = m.div_ceil(4);
        let mut t = TournamentTree {
            leaf: vec![Times([f64::INFINITY; LEAF]); (3 * m + 1) / 4],
            p0,
            kids: vec![
                Group {
                    t: [f64::INFINITY; 4],
                    i: [0; 4]
                };
                p0
            ],
            root: (f64::INFINITY, 0),
        };
        // Winners bottom-up: a node's children are numbered above it.
        for q in 0..t.leaf.len() {
            let w = leaf_winner(&t.leaf[q].0, Self::leaf_particles(q));
            t.put(p0 + q, w);
        }
        for c in (1..p0).rev() {
            let w = winner(&t.kids[c].t, t.kids[c].i);
            t.put(c, w);
        }
        t
    }

    #[inline]
    fn set(&mut self, i: usize, t: f64) {
        let q = i / LEAF;
        let o = leaf_winner_without(&self.leaf[q].0, Self::leaf_particles(q), i % LEAF);
        self.leaf[q].0[i % LEAF] = t;
        self.carry(self.p0 + q, earlier((t, i as u32), o));
    }

    #[inline]
    fn min(&self) -> (usize, f64) {
        (self.root.1 as usize, self.root.0)
    }

    fn time(&self, i: usize) -> f64 {
        self.leaf[i / LEAF].0[i % LEAF]
    }

    fn scale_times(&mut self, f: f64) {
        for t in self.leaf.iter_mut().flat_map(|g| g.0.iter_mut()) {
            *t *= f;
        }
        for t in self.kids.iter_mut().flat_map(|g| g.t.iter_mut()) {
            *t *= f;
        }
        self.root.0 *= f;
    }

    fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Times>() * self.leaf.len() + std::mem::size_of::<Group>() * self.kids.len()
    }

    /// The second and third entries. The second is the earliest rival r along the winner's
    /// path (its seven leaf-group mates and, at each level, the winners of its node's three
    /// siblings), won at node c. The third is the earliest of the other rivals along
    /// that path, the runner-up within c's group, and r's own rivals below c: its leaf mates
    /// and its siblings on the way up to c. r's path below c is the one its own event will
    /// update, asked for when r was the third (`prefetch`).
    fn next_two(&self, memo: &mut Lookahead) -> (Option<usize>, Option<usize>) {
        // The earliest rival at each level of the winner's path (level 0: its leaf mates),
        // and the best two of those, kept without branches on the times: which level wins is
        // unpredictable. The levels below `memo.node` come from the last call if it walked
        // this path.
        let i = self.root.1 as usize;
        let q = i / LEAF;
        let mut w = if memo.r == i as u32 {
            *memo
        } else {
            Lookahead {
                r: i as u32,
                node: self.p0 + q,
                first: leaf_sooner_without(&self.leaf[q].0, Self::leaf_particles(q), i % LEAF),
                ..Lookahead::default()
            }
        };
        let mut c = w.node;
        while c != 1 {
            let p = (c + 2) / 4;
            w.meet(p, (c + 2) % 4, &self.kids[p]);
            c = p;
        }
        let Lookahead {
            first,
            second,
            group,
            lane,
            ..
        } = w;
        memo.r = u32::MAX;
        if !first.0.is_finite() {
            return (None, None);
        }
        let r = first.1 as usize;
        let mut third = second;
        if group == 0 {
            // r is i's leaf mate: its rivals are all on i's path (and nothing is kept: i's
            // own time, a rival of r, is about to change).
            let mut ts = self.leaf[q].0;
            ts[r % LEAF] = f64::INFINITY;
            third = sooner(third, leaf_sooner_without(&ts, Self::leaf_particles(q), i % LEAF));
        } else {
            let g = &self.kids[group];
            let wl = (0..4).find(|&k| g.i[k] == first.1).unwrap_or(lane);
            let mut ts = g.t;
            ts[wl] = f64::INFINITY;
            third = sooner(third, sooner_without(&ts, g.i, lane));
            // r's own rivals below the node it won, kept as the best two for the next call.
            let node = 4 * group - 2 + wl;
            let q = r / LEAF;
            let mut m = Lookahead {
                r: r as u32,
                node,
                first: leaf_sooner_without(&self.leaf[q].0, Self::leaf_particles(q), r % LEAF),
                ..Lookahead::default()
            };
            let mut c = self.p0 + q;
            while c != node && c > 1 {
                let p = (c + 2) / 4;
                m.meet(p, (c + 2) % 4, &self.kids[p]);
                c = p;
            }
            third = sooner(third, m.first);
            if c == node {
                *memo = m;
            }
        }
        (Some(r), third.0.is_finite().then_some(third.1 as usize))
    }

    /// The leaf group and the `PREFETCH_LEVELS` lowest levels of i's path: the ones that are cache
    /// misses at large N (the upper ones are shared by every path and stay cached).
    #[inline(always)]
    fn prefetch<const AHEAD: bool>(&self, i: usize) {
        let q = i / LEAF;
        prefetch_to::<AHEAD, _>(&self.leaf[q]);
        let mut c = self.p0 + q;
        for _ in 0..PREFETCH_LEVELS {
            if c == 1 {
                break;
            }
            let p = (c + 2) / 4;
            prefetch_to::<AHEAD, _>(&self.kids[p]);
            c = p;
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
        // From one leaf group (n ≤ 8) to several levels, with 0 to 23 padding leaves.
        for n in [
            1usize, 2, 3, 7, 8, 9, 15, 17, 32, 33, 56, 57, 104, 105, 200, 392, 393, 1001, 5000,
        ] {
            let mut a = TournamentTree::with_len(n);
            let mut b = SortedVec::with_len(n);
            for _ in 0..2000 {
                let i = rng.gen_range(0..n);
                // Coarse times so that ties occur and their order is checked too.
                let t = (rng.gen_range(0..50) as f64) * 0.5;
                a.set(i, t);
                b.set(i, t);
                assert_eq!(a.min(), b.min());
                if n > 1 {
                    let t2 = b.entries[1].0;
                    // By time: on a tie the hint may name either entry. A fresh memo: these
                    // updates touch any path, not the events' pattern it relies on.
                    let time = |e: Option<usize>| e.map_or(f64::INFINITY, |k| a.time(k));
                    assert_eq!(time(a.next_two(&mut Lookahead::default()).0), t2);
                }
                if n > 2 {
                    let t3 = b.entries[2].0;
                    let time = |e: Option<usize>| e.map_or(f64::INFINITY, |k| a.time(k));
                    assert_eq!(time(a.next_two(&mut Lookahead::default()).1), t3, "n = {n}");
                }
            }
        }
    }
    #[test]
    fn lookahead_memo_follows_the_events() {
        // Events as the engine runs them: the earliest entry is moved to a later time, and the
        // next two are asked for with the memo kept from call to call. The hint must stay exact.
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
        for n in [3usize, 9, 33, 200, 5000, 20_000] {
            let mut a = TournamentTree::with_len(n);
            let mut b = SortedVec::with_len(n);
            for k in 0..n {
                let t = rng.gen_range(0.0..1.0);
                a.set(k, t);
                b.set(k, t);
            }
            let mut memo = Lookahead::default();
            let mut reused = 0;
            for _ in 0..20_000 {
                let (i, t) = a.min();
                if memo.r == i as u32 {
                    reused += 1;
                }
                let (r, r2) = a.next_two(&mut memo);
                assert_eq!(r.map(|k| a.time(k)), Some(b.entries[1].0), "n = {n}");
                assert_eq!(r2.map(|k| a.time(k)), Some(b.entries[2].0), "n = {n}");
                let t_new = t + rng.gen_range(0.0..1.0);
                a.set(i, t_new);
                b.set(i, t_new);
            }
            // The memo is used: the runner-up's event comes next unless i's new time is
            // earlier, and r is i's leaf mate (no memo) about once in 8 for the larger n.
            if n >= 5000 {
                assert!(reused > 10_000, "memo reused {reused} times of 20000, n = {n}");
            }
        }
    }
}
