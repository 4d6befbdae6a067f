//! The event calendar: one pending event per particle, ordered by time.
//!
//! Each particle owns exactly one entry (its earliest predicted event), so a stale event is
//! never removed from the calendar: it is simply overwritten when the particle is predicted
//! again, and events invalidated by a partner's collision are recognised by the partner's
//! event counter when they come due (see `world.rs`).
//!
//! Ties are broken by particle index (lower first) in every implementation, so that the fast
//! tree and the sorted-vector reference pop events in exactly the same order.

use super::particles::{prefetch_at, prefetch_line_at, select_f64};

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
    /// Entry `order[k]` becomes entry k (a permutation of all entries), times unchanged.
    fn renumber(&mut self, order: &[u32])
    where
        Self: Sized,
    {
        let mut cal = Self::with_len(order.len());
        for (k, &o) in order.iter().enumerate() {
            cal.set(k, self.time(o as usize));
        }
        *self = cal;
    }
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
    /// The best's lane in `group`.
    won: usize,
}

impl Lookahead {
    /// One level of a walk up a path, from the child in lane `l` of node p's group `g`: its
    /// siblings' earliest is met, and the best two so far kept without branches on the
    /// times (which level wins is unpredictable).
    #[inline(always)]
    fn meet(&mut self, p: usize, l: usize, g: &Group) {
        let (b, k) = soonest_without(&g.t, &g.i, l, l);
        let b_wins = b.0 < self.first.0;
        self.second = sooner(self.second, if b_wins { self.first } else { b });
        self.first = if b_wins { b } else { self.first };
        self.group = std::hint::select_unpredictable(b_wins, p, self.group);
        self.lane = std::hint::select_unpredictable(b_wins, l, self.lane);
        self.won = std::hint::select_unpredictable(b_wins, k, self.won);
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
            won: 0,
        }
    }
}

/// A `WAYS`-way tournament tree over the particles, with eight-way leaf groups: O(log N)
/// update, O(1) minimum.
///
/// Internal nodes are numbered 1 ..= m (m ≡ 1 mod `WAYS`) and the children of node k are
/// nodes W(k − 1) + 2 ..= Wk + 1 (W = `WAYS`), so that the parent of node c is (c + W − 2)/W
/// and the W children of a node lie side by side. The nodes p0 ..= m (p0 = ⌈m/W⌉), whose
/// children would lie beyond m, are the lowest: node p0 + q holds leaf group q, the times of
/// particles 8q ..= 8q + 7 (padding at +∞) in one cache line. Each other node's winner (time,
/// particle) is stored with its siblings' in its parent's group: an update walks from the leaf
/// group to the root and reads one group per level. The addresses of every level are known in
/// advance, so that the cache misses of the lower levels overlap; what is left is the chain of
/// dependent comparisons, one per level, which the width of a node shortens (`WAYS`).
#[derive(Clone, Debug)]
pub struct TournamentTree {
    /// Leaf times in groups of eight: particle i at `leaf[i / LEAF].0[i % LEAF]`.
    leaf: Vec<Times>,
    /// The first of the lowest nodes: ⌈m/W⌉ (node p0 + q holds leaf group q).
    p0: usize,
    /// For each internal node p < p0 (whose children are internal): its children's winners
    /// (index 0 unused).
    kids: Vec<Group>,
    /// The winner of the whole tree (node 1).
    root: (f64, u32),
}

/// Particles per leaf group.
const LEAF: usize = 8;

/// Children per internal node. Eight: at N = 10⁶ a path has 6 levels above its leaf group
/// instead of 10, and with a group's earliest found by two vector reductions
/// (`winner_without`) an update does less work: 1.05–1.15 at N = 10³ and 3.2 × 10⁴ against the
/// four-way tree, level at 10⁶ (the lists 1.07); eight-way nodes reduced by scalar `earlier`s
/// measured 0.95–0.99 at 10³ (docs/PERFORMANCE.md, twelfth session). A group takes two cache
/// lines (times, particles) instead of one.
const WAYS: usize = 8;

/// Levels of a path above its leaf group that `prefetch` asks for: at N = 10⁶ the lower
/// three are cache misses (their groups span 2 MB to 31 kB).
const PREFETCH_LEVELS: usize = 3;

/// The parent of node c and c's lane in the parent's group.
#[inline(always)]
fn parent(c: usize) -> (usize, usize) {
    ((c + WAYS - 2) / WAYS, (c + WAYS - 2) % WAYS)
}

/// The times of one leaf group, in one cache line.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
struct Times([f64; LEAF]);

/// The winners of `WAYS` sibling nodes, times and particles.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
struct Group {
    t: [f64; WAYS],
    i: [u32; WAYS],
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

/// `v[0] ∘ v[1] ∘ … ∘ v[K−1]` for K a power of two, halves against halves: log2 K levels,
/// each a vector operation.
#[inline(always)]
fn halves<T: Copy, const K: usize>(mut v: [T; K], f: impl Fn(T, T) -> T) -> T {
    let mut w = K;
    while w > 1 {
        w /= 2;
        for k in 0..w {
            v[k] = f(v[k], v[k + w]);
        }
    }
    v[0]
}

/// The earliest of a group other than entry `lane` (which loses to any entry; `lane` ≥ K
/// leaves none out), on a tie the lowest particle index: the least time, then the lowest
/// index among the entries that have it. Two vector reductions instead of K − 1 scalar
/// `earlier`s, and no dependence on the entry that replaces `lane`'s, so an update's chain of
/// dependent operations is one `earlier` per level.
#[inline(always)]
fn winner_without<const K: usize>(t: &[f64; K], i: &[u32; K], lane: usize) -> (f64, u32) {
    let t: [f64; K] = std::array::from_fn(|k| select_f64(k == lane, f64::INFINITY, t[k]));
    // `b < a ? b : a` is what one `vminpd` computes (no NaN handling: calendar times are
    // never NaN).
    let m = halves(t, |a, b| if b < a { b } else { a });
    // An index left out becomes u32::MAX by a mask, not a select: the compiler makes
    // branches of selects here.
    let i: [u32; K] = std::array::from_fn(|k| i[k] | (((t[k] == m) & (k != lane)) as u32).wrapping_sub(1));
    (m, halves(i, u32::min))
}

/// An earliest entry of a group other than lanes `a` and `b` (the same lane to leave out one),
/// for hints, and its lane: times that differ in their last three bits only count as equal,
/// and a tie goes to the lower lane, whatever the particle indices (`soonest_lane_without`).
/// At N = 10⁶ the exact reduction of `winner_without` (ties to the lowest index) made
/// `next_two` a quarter of the run.
#[inline(always)]
fn soonest_without<const K: usize>(t: &[f64; K], i: &[u32; K], a: usize, b: usize) -> ((f64, u32), usize) {
    let (m, k) = soonest_lane_without(t, a, b);
    ((m, i[k]), k)
}

/// `soonest_without` for leaf group q, whose particles are 8q … 8q + 7: no index array.
#[inline(always)]
fn soonest_in_leaf(t: &[f64; LEAF], q: usize, a: usize, b: usize) -> (f64, u32) {
    let (m, k) = soonest_lane_without(t, a, b);
    (m, (LEAF * q + k) as u32)
}

/// A least time of a group other than lanes `a` and `b` (to within its last three bits), and
/// its lane: one integer minimum over keys that carry the lane in the low bits of the time's
/// bit pattern, which orders as the time does for times ≥ 0 (calendar times start at 0 and
/// only grow or are scaled by a positive factor; a negative one would only spoil the hint).
/// Both lanes are left out in registers, not by overwriting a time in a copy of the group:
/// that copy, read back as a vector, stalled on the store (7 % of `next_two`'s samples at
/// N = 10⁶).
#[inline(always)]
fn soonest_lane_without<const K: usize>(t: &[f64; K], a: usize, b: usize) -> (f64, usize) {
    debug_assert!(K <= 8);
    let keys: [i64; K] = std::array::from_fn(|k| {
        let key = (t[k].to_bits() as i64 & !7) | k as i64;
        if (k == a) | (k == b) {
            i64::MAX
        } else {
            key
        }
    });
    let k = (halves(keys, |a, b| if b < a { b } else { a }) & 7) as usize;
    let k = k.min(K - 1);
    (if (k == a) | (k == b) { f64::INFINITY } else { t[k] }, k)
}

/// The earliest of a group.
#[inline(always)]
fn winner<const K: usize>(t: &[f64; K], i: &[u32; K]) -> (f64, u32) {
    winner_without(t, i, K)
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
            let (p, lane) = parent(c);
            self.kids[p].t[lane] = w.0;
            self.kids[p].i[lane] = w.1;
        }
    }

    /// Every node's winner from the leaf times, bottom-up: a node's children are numbered
    /// above it.
    fn rebuild(&mut self) {
        let p0 = self.p0;
        for q in 0..self.leaf.len() {
            let w = winner(&self.leaf[q].0, &Self::leaf_particles(q));
            self.put(p0 + q, w);
        }
        for c in (1..p0).rev() {
            let w = winner(&self.kids[c].t, &self.kids[c].i);
            self.put(c, w);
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
            let (p, lane) = parent(c);
            let g = &mut self.kids[p];
            // A node whose winner is unchanged changes nothing above it.
            if (g.t[lane] == w.0) & (g.i[lane] == w.1) {
                return;
            }
            let o = winner_without(&g.t, &g.i, lane);
            g.t[lane] = w.0;
            g.i[lane] = w.1;
            w = earlier(w, o);
            c = p;
        }
    }
}

impl Calendar for TournamentTree {
    fn with_len(n: usize) -> Self {
        // The least m ≡ 1 (mod W) whose ((W − 1)m + 1)/W lowest nodes hold n leaves, eight
        // each (each step of m adds W − 1 lowest nodes).
        let m = 1 + WAYS * n.saturating_sub(LEAF).div_ceil((WAYS - 1) * LEAF);
        let p0 = m.div_ceil(WAYS);
        let mut t = TournamentTree {
            leaf: vec![Times([f64::INFINITY; LEAF]); ((WAYS - 1) * m + 1) / WAYS],
            p0,
            kids: vec![
                Group {
                    t: [f64::INFINITY; WAYS],
                    i: [0; WAYS]
                };
                p0
            ],
            root: (f64::INFINITY, 0),
        };
        t.rebuild();
        t
    }

    /// The leaf times permuted in place, then every winner found again (`rebuild`): the tree
    /// is a function of its leaf times, so this is the tree that setting each time would give,
    /// without a second tree.
    fn renumber(&mut self, order: &[u32]) {
        use super::ordering::{cycle_moves, Move};
        let leaf = &mut self.leaf;
        let mut aside = 0.0;
        cycle_moves(order, |m| match m {
            Move::Save(k) => aside = leaf[k / LEAF].0[k % LEAF],
            Move::Copy { to, from } => leaf[to / LEAF].0[to % LEAF] = leaf[from / LEAF].0[from % LEAF],
            Move::Restore(k) => leaf[k / LEAF].0[k % LEAF] = aside,
        });
        self.rebuild();
    }

    #[inline]
    fn set(&mut self, i: usize, t: f64) {
        let q = i / LEAF;
        let o = winner_without(&self.leaf[q].0, &Self::leaf_particles(q), i % LEAF);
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
    /// path (its seven leaf-group mates and, at each level, the winners of its node's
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
                first: soonest_in_leaf(&self.leaf[q].0, q, i % LEAF, i % LEAF),
                ..Lookahead::default()
            }
        };
        let mut c = w.node;
        while c != 1 {
            let (p, l) = parent(c);
            w.meet(p, l, &self.kids[p]);
            c = p;
        }
        let Lookahead {
            first,
            second,
            group,
            lane,
            won,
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
            third = sooner(third, soonest_in_leaf(&self.leaf[q].0, q, r % LEAF, i % LEAF));
        } else {
            let g = &self.kids[group];
            third = sooner(third, soonest_without(&g.t, &g.i, won, lane).0);
            // r's own rivals below the node it won, kept as the best two for the next call.
            let node = WAYS * (group - 1) + 2 + won;
            let q = r / LEAF;
            let mut m = Lookahead {
                r: r as u32,
                node,
                first: soonest_in_leaf(&self.leaf[q].0, q, r % LEAF, r % LEAF),
                ..Lookahead::default()
            };
            let mut c = self.p0 + q;
            while c != node && c > 1 {
                let (p, l) = parent(c);
                m.meet(p, l, &self.kids[p]);
                c = p;
            }
            third = sooner(third, m.first);
            if c == node {
                *memo = m;
            }
        }
        (Some(r), third.0.is_finite().then_some(third.1 as usize))
    }

    /// The leaf group and the `PREFETCH_LEVELS` lowest levels of i's path: the ones that are
    /// cache misses at large N (the upper ones are shared by every path and stay cached).
    #[inline(always)]
    fn prefetch<const AHEAD: bool>(&self, i: usize) {
        let q = i / LEAF;
        prefetch_at::<AHEAD, _>(&self.leaf, q);
        let mut c = self.p0 + q;
        for _ in 0..PREFETCH_LEVELS {
            if c == 1 {
                break;
            }
            let (p, _) = parent(c);
            // A group's times, and its particles in its second line.
            prefetch_at::<AHEAD, _>(&self.kids, p);
            if std::mem::size_of::<Group>() > 64 {
                prefetch_line_at::<AHEAD, _>(&self.kids, p, 1);
            }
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
        // From one leaf group (n ≤ 8) to several levels, with and without padding leaves: a
        // tree of W-way nodes holds 8((W − 1)M + 1) leaves, filled exactly at n = 8, 32, 56,
        // 104, 392 (W = 4) and 8, 64, 120, 456, 3592 (W = 8).
        for n in [
            1usize, 2, 3, 7, 8, 9, 15, 17, 32, 33, 56, 57, 64, 65, 104, 105, 120, 121, 200, 392, 393, 456, 457, 1001,
            3592, 3593, 5000,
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
