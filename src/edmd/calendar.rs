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
    /// Hints of the entries earlier than `bound`, unsorted, into `scratch`
    /// (`UpcomingScratch::entries`): what the engine asks ahead for (`lookahead.rs`). Not
    /// exact: the tree gives, for every block of its particles whose earliest entry is
    /// earlier, that entry only. `false` if the calendar cannot tell cheaply (then nothing is
    /// asked ahead for).
    fn upcoming(&self, _bound: f64, _scratch: &mut UpcomingScratch) -> bool {
        false
    }
}

/// The frontier buffers of `Calendar::upcoming`'s walk, kept between calls so that it
/// allocates nothing once they have grown.
#[derive(Clone, Debug, Default)]
pub struct UpcomingScratch {
    /// This level's nodes and the next's, and the entries found, with their counts: written
    /// past their counts lane by lane, so kept long enough (never shrunk, so never filled
    /// again).
    cur: Vec<u32>,
    next: Vec<u32>,
    found: Vec<(f64, u32)>,
    taken: usize,
}

impl UpcomingScratch {
    /// The entries the last `upcoming` gave (time, particle), unsorted.
    pub fn entries(&self) -> &[(f64, u32)] {
        &self.found[..self.taken]
    }
}

/// `v` at least `n` long (grown, never shrunk).
#[inline(always)]
fn at_least<T: Copy + Default>(v: &mut Vec<T>, n: usize) {
    if v.len() < n {
        v.resize(n, T::default());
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

/// For each mask of `WAYS` lanes, the lanes set in it, in order (the rest 0): `upcoming`'s
/// walk keeps a group's passing children or entries through it.
const SET_LANES: [[u8; WAYS]; 1 << WAYS] = {
    let mut t = [[0u8; WAYS]; 1 << WAYS];
    let mut m = 0;
    while m < 1 << WAYS {
        let (mut k, mut l) = (0, 0);
        while l < WAYS {
            if (m >> l) & 1 == 1 {
                t[m][k] = l as u8;
                k += 1;
            }
            l += 1;
        }
        m += 1;
    }
    t
};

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

    /// The walk visits, level by level from the root, the nodes whose winner is earlier than
    /// `bound`, and takes the winners of the nodes from `q0` on (at most 64 particles each,
    /// eight leaf groups) as the entries: two entries of one such block before a bound near
    /// the minimum are rare (at N = 10⁶, ~47 entries among 15 600 blocks), and the walk then
    /// reads only the groups above them (under 300 kB at N = 10⁶, so mostly cached), about
    /// three per entry.
    fn upcoming(&self, bound: f64, scratch: &mut UpcomingScratch) -> bool {
        let UpcomingScratch {
            cur,
            next,
            found,
            taken,
        } = scratch;
        *taken = 0;
        if self.root.0 >= bound {
            return true;
        }
        at_least(found, 1);
        if self.p0 <= 1 {
            // One leaf group: the tree's winner.
            (found[0], *taken) = (self.root, 1);
            return true;
        }
        let q0 = parent(self.p0).0;
        at_least(cur, 1);
        cur[0] = 1;
        let mut nodes = 1;
        while nodes > 0 {
            let cur_nodes = &cur[..nodes];
            // A level's groups asked for at once, so that their misses overlap.
            for &p in cur_nodes {
                prefetch_at::<false, _>(&self.kids, p as usize);
                if WAYS * (p as usize - 1) + 2 + WAYS > q0 {
                    // Entries are taken from this group: its particles' line too.
                    prefetch_line_at::<false, _>(&self.kids, p as usize, 1);
                }
            }
            // Room for every lane of every group, so that no write needs a bounds check.
            let room = WAYS * nodes;
            at_least(next, room);
            at_least(found, *taken + room);
            let mut len = 0;
            for &p in cur_nodes {
                let g = &self.kids[p as usize];
                let c0 = WAYS * (p as usize - 1) + 2;
                // The lanes earlier than the bound as a mask (a vector compare), and their
                // positions from a table: no branch on the times, which one lane in eight or
                // so passes, and no write per lane.
                let m = (0..WAYS).fold(0usize, |m, l| m | ((g.t[l] < bound) as usize) << l);
                let lanes = &SET_LANES[m];
                let k = m.count_ones() as usize;
                if c0 + WAYS <= q0 {
                    // All eight written (a vector add), `k` of them kept.
                    let dst: &mut [u32; WAYS] = (&mut next[len..len + WAYS]).try_into().expect("room");
                    for (d, &l) in dst.iter_mut().zip(lanes) {
                        *d = (c0 + l as usize) as u32;
                    }
                    len += k;
                } else if c0 >= q0 {
                    // A visited group has an entry before the bound, rarely two.
                    for &l in &lanes[..k] {
                        found[*taken] = (g.t[l as usize], g.i[l as usize]);
                        *taken += 1;
                    }
                } else {
                    for &l in &lanes[..k] {
                        let c = c0 + l as usize;
                        if c < q0 {
                            next[len] = c as u32;
                            len += 1;
                        } else {
                            found[*taken] = (g.t[l as usize], g.i[l as usize]);
                            *taken += 1;
                        }
                    }
                }
            }
            std::mem::swap(cur, next);
            nodes = len;
        }
        true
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
            }
        }
    }
    #[test]
    fn upcoming_entries_are_the_earliest_of_their_blocks() {
        // A tree whose lowest nodes all lie on one level (8⁴ leaf groups): every node taken by
        // the walk is an aligned block of 64 particles. Each entry earlier than the bound that
        // is alone in its block must be given, and nothing else but the earliest of a block
        // holding several.
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(11);
        let mut random_tree = |n: usize| {
            let mut a = TournamentTree::with_len(n);
            let times: Vec<f64> = (0..n).map(|_| rng.gen_range(0.0..1.0)).collect();
            for (k, &t) in times.iter().enumerate() {
                a.set(k, t);
            }
            (a, times)
        };
        for n in [8 * 4096, 8 * 512] {
            let (a, times) = random_tree(n);
            let mut scratch = UpcomingScratch::default();
            for bound in [0.0, 1e-4, 1e-3, 1e-2, 2.0] {
                assert!(a.upcoming(bound, &mut scratch));
                let out = scratch.entries();
                let mut given: Vec<u32> = out.iter().map(|e| e.1).collect();
                given.sort_unstable();
                let mut want = Vec::new();
                for (b, ts) in times.chunks(64).enumerate() {
                    let early: Vec<usize> = (0..ts.len()).filter(|&k| ts[k] < bound).collect();
                    if let Some(&k) = early.iter().min_by(|&&x, &&y| ts[x].total_cmp(&ts[y])) {
                        want.push((64 * b + k) as u32);
                    }
                }
                assert_eq!(given, want, "n = {n}, bound = {bound}");
                for &(t, i) in out {
                    assert_eq!(t, times[i as usize]);
                }
            }
        }
        // Any other size: what is given is real, earlier than the bound, given once, and
        // includes the earliest entry of all.
        for n in [1usize, 7, 9, 100, 1001, 5000, 70_000] {
            let (a, times) = random_tree(n);
            let mut scratch = UpcomingScratch::default();
            let bound = 0.05;
            assert!(a.upcoming(bound, &mut scratch));
            let out = scratch.entries();
            let mut seen = std::collections::HashSet::new();
            for &(t, i) in out {
                assert!(seen.insert(i), "n = {n}: particle {i} given twice");
                assert_eq!(t, times[i as usize]);
                assert!(t < bound);
            }
            if a.min().1 < bound {
                assert!(
                    seen.contains(&(a.min().0 as u32)),
                    "n = {n}: the earliest entry is missing"
                );
            }
            let early = times.iter().filter(|&&t| t < bound).count();
            assert!(out.len() <= early && (early == 0 || !out.is_empty()), "n = {n}");
        }
    }
}
