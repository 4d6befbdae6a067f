//! Per-particle neighbour lists with a shell (Smallenburg, Eur. Phys. J. E 45, 22 (2022)).
//!
//! Each particle i has an *anchor* a_i, its position when its list was last built, and a shell
//! radius δ_i = s·d_i (s the relative shell width, d_i its diameter). Until its next rebuild
//! the particle stays within δ_i of a_i; leaving that sphere is an event (`Rebuild`). The lists
//! are symmetric and hold every pair with
//!
//!   |a_j − a_i| < σ_ij + δ_i + δ_j,
//!
//! so a pair not listed is at least σ_ij apart while both stay in their shells: it cannot
//! collide before one of them is rebuilt, and a rebuild lists it again if needed. There are no
//! cell crossings: the anchors sit in cell grids (the size-class grids of `neighbours.rs`, with
//! each diameter widened to d + 2δ) that change only at rebuilds.
//!
//! Rebuilding i removes i from its old neighbours' lists, moves its anchor, and adds i to the
//! lists of the particles near the new anchor; nobody's trajectory changes, so no other
//! particle needs predicting again.

use super::neighbours::{cells_per_edge, CellList, PREFETCH_ABOVE};
use super::particles::{dot, image_shift, prefetch_to, select_f64, sub, Vec3};

/// Rows of `stride` entries (a multiple of `CHUNK`), one per particle, in one array whose rows
/// start on 64-byte boundaries: a 16-entry row is then one cache line, not two. (The alignment
/// is a matter of speed only: a clone, whose array sits elsewhere, works the same.)
#[derive(Clone, Debug)]
struct Rows {
    data: Vec<u32>,
    /// Entries before row 0 (0–15), to reach the first 64-byte boundary.
    off: usize,
    stride: usize,
}

impl Rows {
    fn new(n: usize, stride: usize) -> Self {
        debug_assert_eq!(stride % CHUNK, 0, "rows are whole chunks");
        let data = vec![0u32; n * stride + 15];
        let off = (data.as_ptr() as usize).wrapping_neg() % 64 / 4;
        Rows { data, off, stride }
    }

    #[inline(always)]
    fn row(&self, i: usize) -> &[u32] {
        let b = self.off + i * self.stride;
        &self.data[b..b + self.stride]
    }

    #[inline(always)]
    fn row_mut(&mut self, i: usize) -> &mut [u32] {
        let b = self.off + i * self.stride;
        &mut self.data[b..b + self.stride]
    }
}

/// Anchor of one particle with its species (what a rebuild reads about a candidate). Aligned
/// to its 32 bytes, so that it lies in one cache line: the allocator's large blocks start 16
/// bytes past a page boundary, which put every other anchor across two lines, the second of
/// which no prefetch asked for (the lists 1.07 times as fast at N = 10⁶, docs/PERFORMANCE.md).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(32))]
struct Anchor {
    x: Vec3,
    species: u32,
}

// An anchor fills its alignment exactly, so that none lies across two lines.
const _: () = assert!(std::mem::size_of::<Anchor>() == std::mem::align_of::<Anchor>());

#[derive(Clone, Debug)]
pub struct ShellLists {
    anchor: Vec<Anchor>,
    /// Shell radius δ per species.
    delta: Vec<f64>,
    /// (σ_ij + δ_i + δ_j)² per species pair, row-major.
    reach2: Vec<f64>,
    s: usize,
    index: AnchorIndex,
    len: Vec<u32>,
    /// The lists, one row per particle (capacity grown when a list overflows).
    list: Rows,
    l: f64,
    periodic_z: bool,
    /// The lists do not fit in the L2 cache: a rebuild asks for the rows and cells it will
    /// read before it reads them (at N = 10³ that costs more than it saves).
    prefetch_rows: bool,
    /// Scratch: the list before the last rebuild (padded with `PAD` to a multiple of
    /// `CHUNK`), the neighbours that rebuild added, and the anchors a slot-grid scan found.
    old: Vec<u32>,
    added: Vec<u32>,
    added_len: usize,
    near: Vec<u32>,
    /// Scratch of a rebuild: the new list (padded like `old`) and the neighbours it lost.
    found: Vec<u32>,
    removed: Vec<u32>,
}

/// Lists and the scratch copy of a list come in whole chunks of this many entries, so that
/// searching one is a fixed number of vector compares instead of a loop whose exit (where the
/// entry is) the branch predictor cannot guess.
const CHUNK: usize = 16;
/// Fills the scratch list past its end: never a particle number.
const PAD: u32 = u32::MAX;

impl ShellLists {
    /// Lists for particles at `pos` (wrapped, t = 0) with species `species`, species diameters
    /// `diameter`, contact distances `sigma` (row-major s × s) and relative shell width `shell`.
    /// None if the box is too small for the anchor grids (3 cells per edge) or for the nearest
    /// image to be unambiguous (L/2 > σ_ij + 2δ_i + 2δ_j), or if `shell` is not positive.
    pub fn new(
        l: f64,
        species: &[u32],
        diameter: &[f64],
        sigma: &[f64],
        shell: f64,
        pos: &[Vec3],
        periodic_z: bool,
    ) -> Option<Self> {
        if !(shell > 0.0 && shell.is_finite()) {
            return None;
        }
        let s = diameter.len();
        let delta: Vec<f64> = diameter.iter().map(|d| shell * d).collect();
        for a in 0..s {
            for b in 0..s {
                if sigma[a * s + b] + 2.0 * (delta[a] + delta[b]) >= 0.5 * l {
                    return None;
                }
            }
        }
        let mut reach2 = vec![0.0; s * s];
        for a in 0..s {
            for b in 0..s {
                // A hair wider than the bound, so that round-off never drops a needed pair.
                let r = (sigma[a * s + b] + delta[a] + delta[b]) * (1.0 + 1e-9);
                reach2[a * s + b] = r * r;
            }
        }
        let widened: Vec<f64> = species
            .iter()
            .map(|&sp| diameter[sp as usize] + 2.0 * delta[sp as usize])
            .collect();
        let n = pos.len();
        let equal = widened.iter().all(|&w| w == widened[0]);
        let index = if equal && n > 0 {
            AnchorIndex::Slots(SlotGrid::new(l, reach2[0].sqrt(), pos, periodic_z)?)
        } else {
            AnchorIndex::Cells(CellList::new(l, &widened, |i| pos[i], periodic_z)?)
        };
        let mut nl = ShellLists {
            anchor: pos
                .iter()
                .zip(species)
                .map(|(&x, &species)| Anchor { x, species })
                .collect(),
            delta,
            reach2,
            s,
            index,
            len: vec![0; n],
            list: Rows::new(n, CHUNK),
            l,
            periodic_z,
            prefetch_rows: 4 * CHUNK * n > PREFETCH_ABOVE,
            old: Vec::new(),
            added: Vec::new(),
            added_len: 0,
            near: Vec::new(),
            found: Vec::new(),
            removed: Vec::new(),
        };
        let mut found = Vec::new();
        let mut near = Vec::new();
        for i in 0..n {
            found.clear();
            nl.index
                .for_each_within(i, nl.anchor[i].x, &nl.anchor, &nl.reach2, s, l, &mut near, |j| {
                    if j > i {
                        found.push(j);
                    }
                });
            for &j in &found {
                nl.push(i, j as u32);
                nl.push(j, i as u32);
            }
        }
        Some(nl)
    }

    /// The neighbours of particle i.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.list.row(i)[..self.len[i] as usize]
    }

    /// Box length.
    #[inline]
    pub fn box_length(&self) -> f64 {
        self.l
    }

    /// Axes with periodic images (`image` shifts along these): 3, or 2 between walls.
    #[inline]
    pub fn periodic_axes(&self) -> usize {
        if self.periodic_z {
            3
        } else {
            2
        }
    }

    /// Periodic image displacement to add to particle j's position (at `xj`) to bring it next to
    /// i (at `xi`), both taken at the same time. Exact for listed pairs, which are never more
    /// than σ_ij + 2(δ_i + δ_j) < L/2 apart.
    #[inline]
    pub fn image(&self, xi: Vec3, xj: Vec3) -> Vec3 {
        let l = self.l;
        [
            image_shift(xj[0] - xi[0], l),
            image_shift(xj[1] - xi[1], l),
            if self.periodic_z {
                image_shift(xj[2] - xi[2], l)
            } else {
                0.0
            },
        ]
    }

    /// Time at which a particle now at `x` (time `t_now`) with velocity `v` leaves its shell:
    /// the later root of |d + v t|² = δ², d = x − a_i (nearest image).
    #[inline]
    pub fn exit_time(&self, i: usize, x: Vec3, v: Vec3, t_now: f64) -> f64 {
        let a = &self.anchor[i];
        let mut d = sub(x, a.x);
        let shift = self.image(a.x, x);
        for k in 0..3 {
            d[k] += shift[k];
        }
        let delta = self.delta[a.species as usize];
        let v2 = dot(v, v);
        if v2 == 0.0 {
            return f64::INFINITY;
        }
        let b = dot(d, v);
        let c = delta * delta - dot(d, d);
        if c <= 0.0 {
            return t_now;
        }
        let disc = (b * b + v2 * c).sqrt();
        // Stable form of (−b + √(b² + v²c)) / v² for either sign of b: c / (b + √…) for
        // b > 0, else (√… − b) / v². The fraction is selected without a branch (the sign of
        // b is a coin toss) and then divided once: a division is on this event's critical path.
        // (Branch-free with AVX-512; an x86-64-v3 build turns the numerator's select into a
        // branch, which callgrind counts as 37 k more mispredicts per 3 × 10⁴ collisions.)
        let up = b > 0.0;
        let t = select_f64(up, c, disc - b) / select_f64(up, b + disc, v2);
        t_now + t
    }

    /// Give the particles new numbers: particle `order[k]` becomes k (`inv` the inverse).
    /// Every list keeps its members in the same order.
    pub fn renumber(&mut self, order: &[u32], inv: &[u32]) {
        use super::ordering::permute_in_place;
        permute_in_place(&mut self.anchor, order, 1);
        permute_in_place(&mut self.len, order, 1);
        let (off, stride) = (self.list.off, self.list.stride);
        permute_in_place(&mut self.list.data[off..off + order.len() * stride], order, stride);
        for k in 0..order.len() {
            let n = self.len[k] as usize;
            for j in &mut self.list.row_mut(k)[..n] {
                *j = inv[*j as usize];
            }
        }
        match &mut self.index {
            AnchorIndex::Slots(g) => {
                for ln in g.line.iter_mut().chain(&mut g.spill) {
                    let n = ln.count();
                    for j in &mut ln.idx[..n] {
                        *j = inv[*j as usize];
                    }
                }
            }
            AnchorIndex::Cells(c) => c.renumber(order, inv),
        }
    }

    /// Ask for what a prediction of i reads (its anchor, list length and list) ahead of use.
    #[inline(always)]
    pub fn prefetch<const AHEAD: bool>(&self, i: usize) {
        prefetch_to::<AHEAD, _>(&self.anchor[i]);
        prefetch_to::<AHEAD, _>(&self.len[i]);
        prefetch_to::<AHEAD, _>(&self.list.row(i)[0]);
    }

    /// The neighbours the last rebuild added (not in the list before it).
    #[inline]
    pub fn added(&self) -> &[u32] {
        &self.added[..self.added_len]
    }

    /// `added()` followed by padding up to a multiple of `CHUNK` entries (particle numbers, to
    /// be ignored), so that it can be read in whole chunks.
    #[inline]
    pub fn added_padded(&self) -> (&[u32], usize) {
        (&self.added, self.added_len)
    }

    /// The neighbours of particle i followed by the rest of its row (old entries, particle
    /// numbers all, to be ignored): a multiple of `CHUNK` entries, for reading in whole chunks.
    #[inline]
    pub fn of_padded(&self, i: usize) -> (&[u32], usize) {
        (self.list.row(i), self.len[i] as usize)
    }

    /// Pad `added` to whole chunks with particle number i (ignored by readers).
    fn pad_added(&mut self, i: usize) {
        self.added_len = self.added.len();
        self.added.resize(self.added_len.div_ceil(CHUNK) * CHUNK, i as u32);
    }

    /// Ask for what a rebuild of i's list around `x` reads first: the anchor cells around x.
    #[inline]
    pub fn prefetch_rebuild<const AHEAD: bool>(&self, x: Vec3) {
        self.index.prefetch_near::<AHEAD>(x);
    }

    /// Rebuild particle i's list around its new anchor `x` (wrapped into the box). Only the
    /// rows of the neighbours i gains or loses change: most neighbours stay (a particle moves
    /// δ between rebuilds), and their rows are neither read nor written, which at large N
    /// saves a cache miss for each.
    pub fn rebuild(&mut self, i: usize, x: Vec3) {
        if self.prefetch_rows {
            self.prefetch_rebuild::<false>(x);
        }
        let n_old = self.len[i] as usize;
        self.old.clear();
        self.old.extend_from_slice(&self.list.row(i)[..n_old]);
        self.old.resize(n_old.div_ceil(CHUNK).max(1) * CHUNK, PAD);
        let old_x = self.anchor[i].x;
        self.anchor[i].x = x;
        self.found.clear();
        match &mut self.index {
            AnchorIndex::Slots(g) => {
                // The search's hits are the new list as they stand, once i is out of the grid
                // (no test of each hit against i).
                g.remove(i, old_x);
                self.found.extend_from_slice(g.near(x, &mut self.near));
                g.insert(i, x);
            }
            AnchorIndex::Cells(c) => {
                c.relocate(i, x);
                let (anchor, reach2, index, l, s) = (&self.anchor, &self.reach2, &self.index, self.l, self.s);
                let found = &mut self.found;
                index.for_each_within(i, x, anchor, reach2, s, l, &mut self.near, |j| found.push(j as u32));
            }
        }
        let n_new = self.found.len();
        self.found.resize(n_new.div_ceil(CHUNK).max(1) * CHUNK, PAD);
        // The neighbours gained and lost: each list against the other, without a branch per
        // comparison.
        let not_in = |list: &[u32], of: &[u32], out: &mut Vec<u32>| {
            out.resize(list.len(), 0);
            let mut m = 0;
            for &j in list {
                let mut seen = false;
                for chunk in of.chunks_exact(CHUNK) {
                    seen |= chunk.iter().fold(false, |a, &o| a | (o == j));
                }
                out[m] = j;
                m += !seen as usize;
            }
            out.truncate(m);
        };
        not_in(&self.found[..n_new], &self.old, &mut self.added);
        not_in(&self.old[..n_old], &self.found, &mut self.removed);
        // The rows of those gained and lost, asked for together before the first is read (by
        // the test for room below).
        if self.prefetch_rows {
            for &j in self.removed.iter().chain(&self.added) {
                prefetch_to::<false, _>(&self.len[j as usize]);
                prefetch_to::<false, _>(&self.list.row(j as usize)[0]);
            }
        }
        // Room for the new list and in the rows of those gained (rarely short: then grow).
        while n_new > self.list.stride
            || self
                .added
                .iter()
                .any(|&j| self.len[j as usize] as usize == self.list.stride)
        {
            self.grow();
        }
        for k in 0..self.removed.len() {
            let j = self.removed[k] as usize;
            self.remove(j, i as u32);
        }
        self.list.row_mut(i)[..n_new].copy_from_slice(&self.found[..n_new]);
        self.len[i] = n_new as u32;
        for k in 0..self.added.len() {
            let j = self.added[k] as usize;
            let n = self.len[j] as usize;
            self.list.row_mut(j)[n] = i as u32;
            self.len[j] += 1;
        }
        self.pad_added(i);
    }

    fn push(&mut self, i: usize, j: u32) {
        if self.len[i] as usize == self.list.stride {
            self.grow();
        }
        self.list.row_mut(i)[self.len[i] as usize] = j;
        self.len[i] += 1;
    }

    /// Remove i from j's list (where it is: a search over the list in whole chunks, without
    /// a branch on where the match is).
    #[inline]
    fn remove(&mut self, j: usize, i: u32) {
        let n = self.len[j] as usize;
        let row = self.list.row_mut(j);
        let mut at = usize::MAX;
        for (c, chunk) in row[..n.div_ceil(CHUNK) * CHUNK].chunks_exact(CHUNK).enumerate() {
            // One bit per entry equal to i (a vector compare), then only those before the end
            // of the list (the rest of the row holds stale entries).
            let hit = chunk
                .iter()
                .enumerate()
                .fold(0u32, |m, (k, &x)| m | (((x == i) as u32) << k));
            let hit = hit & ((1u32 << (n - c * CHUNK).min(CHUNK)) - 1);
            at = std::hint::select_unpredictable(hit != 0, c * CHUNK + hit.trailing_zeros() as usize, at);
        }
        if at < n {
            row[at] = row[n - 1];
            self.len[j] -= 1;
        }
    }

    /// Double the capacity of every list.
    fn grow(&mut self) {
        let mut list = Rows::new(self.len.len(), 2 * self.list.stride);
        for (i, &n) in self.len.iter().enumerate() {
            list.row_mut(i)[..n as usize].copy_from_slice(&self.list.row(i)[..n as usize]);
        }
        self.list = list;
    }

    /// A lower bound on `memory_bytes` for n particles: anchors, lengths and one chunk per
    /// list (the anchor index left out).
    pub fn min_bytes(n: usize) -> usize {
        n * (std::mem::size_of::<Anchor>() + 4 + 4 * CHUNK)
    }

    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Anchor>() * self.anchor.len()
            + 4 * (self.len.len() + self.list.data.len())
            + self.index.memory_bytes()
    }
}

/// Where the anchors are looked up at a rebuild.
#[derive(Clone, Debug)]
enum AnchorIndex {
    /// Equal spheres: cells of fixed capacity holding copies of the anchors.
    Slots(SlotGrid),
    /// Several sizes: the nested size-class grids of `neighbours.rs` over the widened diameters.
    Cells(CellList),
}

impl AnchorIndex {
    /// Call `f(j)` for every j ≠ i whose anchor may be within reach of i's anchor `x`: every one
    /// that is, perhaps a few more (the slot grid's single-precision test has a margin).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn for_each_within(
        &self,
        i: usize,
        x: Vec3,
        anchor: &[Anchor],
        reach2: &[f64],
        s: usize,
        l: f64,
        near: &mut Vec<u32>,
        mut f: impl FnMut(usize),
    ) {
        match self {
            AnchorIndex::Slots(g) => {
                for &j in g.near(x, near) {
                    if j as usize != i {
                        f(j as usize)
                    }
                }
            }
            AnchorIndex::Cells(cells) => {
                let row = anchor[i].species as usize * s;
                cells.for_each_neighbour(i, l, |j, shift| {
                    if j == i {
                        return;
                    }
                    let a = &anchor[j];
                    let d = [
                        a.x[0] + shift[0] - x[0],
                        a.x[1] + shift[1] - x[1],
                        a.x[2] + shift[2] - x[2],
                    ];
                    if dot(d, d) < reach2[row + a.species as usize] {
                        f(j);
                    }
                });
            }
        }
    }

    /// Ask for the cells a search around x reads.
    #[inline]
    fn prefetch_near<const AHEAD: bool>(&self, x: Vec3) {
        if let AnchorIndex::Slots(g) = self {
            g.prefetch_near::<AHEAD>(x);
        }
    }

    fn memory_bytes(&self) -> usize {
        match self {
            AnchorIndex::Slots(g) => g.memory_bytes(),
            AnchorIndex::Cells(c) => c.memory_bytes(),
        }
    }
}

/// Anchors in one cache line of a slot-grid cell.
const SLOTS: usize = 6;

/// Steps of a slot's fixed-point position per cell width, per axis (`Line::off`).
const STEPS: f64 = 65536.0;

/// One cache line of a slot-grid cell: up to six anchors, each as its particle number and its
/// place in the cell in 16-bit fixed point per axis (the anchor at origin + (off + ½)·w/2¹⁶ per
/// axis, w the cell width), and what the line holds. A search tests a line at once
/// (`Line::hits`). A cell with more than six anchors chains further lines (rare: at φ = 0.45 a
/// cell holds ~2 on average).
///
/// The fields are in this order so that the vector loads of `hits` (8 lanes from `idx` and from
/// each axis of `off`) stay inside the line.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
struct Line {
    idx: [u32; SLOTS],
    off: [[u16; SLOTS]; 3],
    /// The occupied slots (the first `meta & 7`), and the next line of the same cell
    /// (`meta >> 3`; 0 for none, since line 0 is a cell's own line, never an overflow).
    meta: u32,
}

// One line per cell is the point (two before: docs/PERFORMANCE.md, forty-second session).
const _: () = assert!(std::mem::size_of::<Line>() == 64);

impl Line {
    const EMPTY: Line = Line {
        idx: [0; SLOTS],
        off: [[0; SLOTS]; 3],
        meta: 0,
    };

    #[inline(always)]
    fn count(&self) -> usize {
        (self.meta & 7) as usize
    }

    #[inline(always)]
    fn next(&self) -> usize {
        (self.meta >> 3) as usize
    }

    #[inline(always)]
    fn set_count(&mut self, n: usize) {
        self.meta = self.meta & !7 | n as u32;
    }

    #[inline(always)]
    fn set_next(&mut self, next: usize) {
        self.meta = self.meta & 7 | (next as u32) << 3;
    }

    /// One bit per occupied slot k for which `test(k)` holds (no branch per slot).
    #[inline(always)]
    fn lanes(&self, test: impl Fn(usize) -> bool) -> u32 {
        let occupied = (1u32 << self.count()) - 1;
        (0..SLOTS).fold(0, |m, k| m | (test(k) as u32) << k) & occupied
    }

    /// Append to `out` from position m the particle numbers of the line's anchors whose
    /// squared distance from the query point is below r2, and return the new m. Per axis a,
    /// a slot's displacement from the query is off·q + base[a] (q the fixed-point step and
    /// base the cell origin's displacement plus q/2, image shift included), and the squared
    /// distance is (dx² + dy²) + dz²: the same operations in every build, so the same anchors
    /// pass. `out` must hold m + 8 entries.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    fn hits(&self, base: [f32; 3], q: f32, r2: f32, out: &mut [u32], m: usize) -> usize {
        use std::arch::x86_64::*;
        // Eight lanes at once: a search reads 27 cells of about two anchors each, and a loop
        // over each cell's occupants mispredicted its exit about once a cell (40 % of the
        // mispredicted branches with lists at N = 10³, φ = 0.45; docs/PERFORMANCE.md).
        let dst = &mut out[m..m + 8];
        let p = (self as *const Line).cast::<u8>();
        // SAFETY: every load reads inside this 64-byte line behind a valid reference: `idx`
        // 8 u32 from byte 0 (to 32), axis a of `off` 8 u16 from byte 24 + 12a (to 64 at
        // most); lanes past the sixth are masked off. The loads are unaligned ones. The store
        // writes 8 u32 into `dst`, a slice of exactly 8. The build enables AVX2 (this
        // function's cfg), which the intrinsics need.
        unsafe {
            let axis = |a: usize| {
                let o = _mm_loadu_si128(p.add(24 + 12 * a).cast());
                let o = _mm256_cvtepi32_ps(_mm256_cvtepu16_epi32(o));
                _mm256_add_ps(_mm256_mul_ps(o, _mm256_set1_ps(q)), _mm256_set1_ps(base[a]))
            };
            let (dx, dy, dz) = (axis(0), axis(1), axis(2));
            let d2 = _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)),
                _mm256_mul_ps(dz, dz),
            );
            let within = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(d2, _mm256_set1_ps(r2))) as usize;
            let within = within & ((1 << self.count()) - 1);
            let idx = _mm256_loadu_si256(p.cast());
            let perm = _mm256_loadu_si256(COMPRESS[within].as_ptr().cast());
            _mm256_storeu_si256(dst.as_mut_ptr().cast(), _mm256_permutevar8x32_epi32(idx, perm));
            m + within.count_ones() as usize
        }
    }

    /// As above, one slot at a time (builds without AVX2): every slot is written and the write
    /// position advances only for the hits (no branch on the test).
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    fn hits(&self, base: [f32; 3], q: f32, r2: f32, out: &mut [u32], mut m: usize) -> usize {
        let n = self.count();
        for k in 0..SLOTS {
            let d = [0, 1, 2].map(|a| self.off[a][k] as f32 * q + base[a]);
            out[m] = self.idx[k];
            m += ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2) & (k < n)) as usize;
        }
        m
    }
}

/// For each 6-bit mask, the lanes of its set bits in order (then zeros): the permutation that
/// moves a line's hits to the front.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
static COMPRESS: [[u32; 8]; 1 << SLOTS] = {
    let mut t = [[0u32; 8]; 1 << SLOTS];
    let mut mask = 0;
    while mask < 1 << SLOTS {
        let (mut k, mut m) = (0, 0);
        while k < SLOTS {
            if mask >> k & 1 == 1 {
                t[mask][m] = k as u32;
                m += 1;
            }
            k += 1;
        }
        mask += 1;
    }
    t
};

/// Anchors of equal spheres in cells at least one reach wide, each cell one cache line of six
/// slots (`Line`), chained to more lines in the rare cell that holds more: a rebuild reads 27
/// lines, three runs of adjacent memory, instead of chasing a linked list and two more arrays
/// per candidate (the rebuild was the engine's main source of cache misses at N = 10⁶). The
/// distance test is in single precision from 16-bit positions within the cell, with a margin
/// well above their error, so it never drops a pair within reach (it may keep one just
/// outside, which is harmless: lists may hold extra pairs).
#[derive(Clone, Debug)]
struct SlotGrid {
    nc: i32,
    width: f64,
    /// Fixed-point step of the positions in a cell, w / 2¹⁶.
    step: f64,
    periodic_z: bool,
    /// (reach + margin)² in single precision.
    reach2: f32,
    /// The nc³ cells' own lines. A cell's occupants fill the slots of its chain in order (all
    /// lines full but the last): how many there are and which cell an anchor is in are read
    /// from the lines and the anchor, not kept in arrays of their own (at N = 10⁶ each was a
    /// cache miss per rebuild, ahead of the cells).
    line: Vec<Line>,
    /// Overflow lines, line nc³ + k being `spill[k]` (an array apart, so that the first
    /// overflow does not reallocate, and double, the cells' own lines).
    spill: Vec<Line>,
    /// Overflow lines not in use.
    free: Vec<u32>,
    /// The most lines a cell has had (bounds how many hits a search can write).
    max_lines: usize,
}

impl SlotGrid {
    fn new(l: f64, reach: f64, pos: &[Vec3], periodic_z: bool) -> Option<Self> {
        // Cells at least this wide, and at most ~2 cells per particle (memory). (The 64 ε L
        // term is not needed by the fixed-point positions; it keeps the cells of the grid of
        // two lines a cell before it in boxes over 26 reaches wide, where it is the larger.)
        let r = reach + (2e-4 * reach).max(64.0 * f32::EPSILON as f64 * l);
        let n = pos.len();
        let nc = cells_per_edge(l, r, n, 2)?;
        let width = l / nc as f64;
        let step = width / STEPS;
        // A slot's position is off by about half a step per axis (the centre of its step), so
        // a distance by √3/2 steps; the single-precision arithmetic adds a few 10⁻⁷ of the
        // cell width. A margin of 8 steps (1.2 × 10⁻⁴ w) and at least 10⁻⁴ of the reach covers
        // both several times over, and leaves the cells at least reach + margin wide (w ≥
        // reach·(1 + 2 × 10⁻⁴) above).
        let margin = (1e-4 * reach).max(8.0 * step);
        debug_assert!(reach + margin <= width);
        let cells = (nc as usize).pow(3);
        let mut g = SlotGrid {
            nc,
            width,
            step,
            periodic_z,
            reach2: ((reach + margin) * (reach + margin)) as f32,
            line: vec![Line::EMPTY; cells],
            spill: Vec::new(),
            free: Vec::new(),
            max_lines: 1,
        };
        for (i, &x) in pos.iter().enumerate() {
            g.insert(i, x);
        }
        Some(g)
    }

    #[inline]
    fn coord(&self, x: f64) -> i32 {
        ((x / self.width).floor() as i32).clamp(0, self.nc - 1)
    }

    #[inline]
    fn cell(&self, u: [i32; 3]) -> usize {
        let nc = self.nc as usize;
        (u[2] as usize * nc + u[1] as usize) * nc + u[0] as usize
    }

    /// The cell of an anchor at x.
    #[inline]
    fn cell_at(&self, x: Vec3) -> usize {
        self.cell([self.coord(x[0]), self.coord(x[1]), self.coord(x[2])])
    }

    /// Line `at`: a cell's own line, or an overflow line.
    #[inline(always)]
    fn ln(&self, at: usize) -> &Line {
        match at.checked_sub(self.line.len()) {
            None => &self.line[at],
            Some(k) => &self.spill[k],
        }
    }

    #[inline(always)]
    fn ln_mut(&mut self, at: usize) -> &mut Line {
        match at.checked_sub(self.line.len()) {
            None => &mut self.line[at],
            Some(k) => &mut self.spill[k],
        }
    }

    /// Put particle i's anchor x in its cell: in the first free slot of the cell's last line,
    /// or of a new line chained to it.
    fn insert(&mut self, i: usize, x: Vec3) {
        let u = [self.coord(x[0]), self.coord(x[1]), self.coord(x[2])];
        let mut at = self.cell(u);
        let mut lines = 1;
        while self.ln(at).next() != 0 {
            at = self.ln(at).next();
            lines += 1;
        }
        if self.ln(at).count() == SLOTS {
            let new = match self.free.pop() {
                Some(k) => k as usize,
                None => {
                    self.spill.push(Line::EMPTY);
                    self.line.len() + self.spill.len() - 1
                }
            };
            assert!(new < 1 << 29, "slot grid: more lines than its links can name");
            self.ln_mut(at).set_next(new);
            at = new;
            lines += 1;
            self.max_lines = self.max_lines.max(lines);
        }
        let (width, step) = (self.width, self.step);
        let ln = self.ln_mut(at);
        let k = ln.count();
        for a in 0..3 {
            let o = ((x[a] - u[a] as f64 * width) / step).floor();
            ln.off[a][k] = o.clamp(0.0, STEPS - 1.0) as u16;
        }
        ln.idx[k] = i as u32;
        ln.set_count(k + 1);
    }

    /// Take particle i, whose anchor is x, out of its cell (nothing if it is not there).
    fn remove(&mut self, i: usize, x: Vec3) {
        // Where i is, a line's slots compared at once (a loop over the cell's two or so
        // occupants would mispredict its exit), and the cell's last line and the one before.
        let (mut at, mut found, mut before) = (self.cell_at(x), None, usize::MAX);
        loop {
            let ln = self.ln(at);
            let hit = ln.lanes(|k| ln.idx[k] == i as u32);
            if hit != 0 {
                found = Some((at, hit.trailing_zeros() as usize));
            }
            if ln.next() == 0 {
                break;
            }
            before = at;
            at = ln.next();
        }
        let Some((lf, k)) = found else { return };
        // The cell's last occupant fills the hole; a line left empty leaves the chain.
        let tail = self.ln(at);
        let last = tail.count() - 1;
        let (idx, off) = (tail.idx[last], [0, 1, 2].map(|a| tail.off[a][last]));
        let hole = self.ln_mut(lf);
        hole.idx[k] = idx;
        for (axis, o) in hole.off.iter_mut().zip(off) {
            axis[k] = o;
        }
        self.ln_mut(at).set_count(last);
        if last == 0 && before != usize::MAX {
            self.ln_mut(before).set_next(0);
            self.free.push(at as u32);
        }
    }

    /// Ask for the lines of the 27 cells around x.
    #[inline]
    fn prefetch_near<const AHEAD: bool>(&self, x: Vec3) {
        let (_, [xs, ys, zs]) = self.around(x);
        for &(wz, _) in &zs {
            for &(wy, _) in &ys {
                for &(wx, _) in &xs {
                    prefetch_to::<AHEAD, _>(&self.line[self.cell([wx, wy, wz])]);
                }
            }
        }
    }

    /// The cell coordinate u of x, and per axis, for the offsets −1, 0, +1 from u, the wrapped
    /// coordinate and the displacement from x of the cell's origin, plus half a step, in the
    /// image next to x (what `Line::hits` adds to a slot's position).
    #[inline]
    fn around(&self, x: Vec3) -> ([i32; 3], [[(i32, f32); 3]; 3]) {
        let nc = self.nc;
        let u = [self.coord(x[0]), self.coord(x[1]), self.coord(x[2])];
        let per_axis = |a: usize| {
            [-1, 0, 1].map(|d| {
                let c = u[a] + d;
                // The image's origin is c·w whichever side c wrapped to (nc·w = L).
                let base = (c as f64 * self.width + 0.5 * self.step - x[a]) as f32;
                (c.rem_euclid(nc), base)
            })
        };
        (u, [per_axis(0), per_axis(1), per_axis(2)])
    }

    /// Every anchor within reach of `x` (and perhaps a few just outside), collected in `out`.
    #[inline]
    fn near<'a>(&self, x: Vec3, out: &'a mut Vec<u32>) -> &'a [u32] {
        let nc = self.nc;
        let q = self.step as f32;
        // Room for every slot of the 27 cells, and for the last line's full-width store.
        let room = 27 * self.max_lines * SLOTS + 8;
        if out.len() < room {
            out.resize(room, 0);
        }
        let (u, [xs, ys, zs]) = self.around(x);
        let ncu = nc as usize;
        let mut m = 0;
        for (dz, &(wz, bz)) in zs.iter().enumerate() {
            if !self.periodic_z && !(0..nc).contains(&(u[2] + dz as i32 - 1)) {
                continue;
            }
            for &(wy, by) in &ys {
                let row = (wz as usize * ncu + wy as usize) * ncu;
                for &(wx, bx) in &xs {
                    let mut ln = &self.line[row + wx as usize];
                    loop {
                        m = ln.hits([bx, by, bz], q, self.reach2, out, m);
                        if ln.next() == 0 {
                            break;
                        }
                        ln = &self.spill[ln.next() - self.line.len()];
                    }
                }
            }
        }
        &out[..m]
    }

    fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Line>() * (self.line.capacity() + self.spill.capacity()) + 4 * self.free.capacity()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Every pair whose anchors are within reach must be listed, from both sides; pairs farther
    /// than reach + the slot grid's margin must not be.
    fn check(nl: &ShellLists, reach: f64, l: f64) {
        let n = nl.anchor.len();
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    continue;
                }
                let mut d = sub(nl.anchor[j].x, nl.anchor[i].x);
                for dk in &mut d {
                    *dk += image_shift(*dk, l);
                }
                let r = dot(d, d).sqrt();
                let listed = nl.of(i).contains(&(j as u32));
                assert_eq!(listed, nl.of(j).contains(&(i as u32)), "lists are symmetric");
                if r < reach {
                    assert!(listed, "pair ({i}, {j}) at {r} < {reach} is missing");
                }
                if r > reach * 1.001 {
                    assert!(!listed, "pair ({i}, {j}) at {r} is listed");
                }
            }
        }
    }

    /// The slot grid's bookkeeping: every anchor once, in its own cell's chain, at the
    /// fixed-point place of its position; every line of a chain full but the last, no
    /// overflow line empty; every line either in a chain or free, none in both.
    fn check_grid(g: &SlotGrid, anchors: &[Anchor]) {
        let cells = (g.nc as usize).pow(3);
        let mut seen = vec![0u32; anchors.len()];
        let mut used = vec![false; g.line.len() + g.spill.len()];
        for c in 0..cells {
            let (mut at, mut lines) = (c, 0);
            loop {
                assert!(!used[at], "line {at} is in two chains");
                used[at] = true;
                lines += 1;
                let ln = g.ln(at);
                assert!(
                    ln.next() == 0 || ln.count() == SLOTS,
                    "cell {c}: a line before the last is not full"
                );
                assert!(at == c || ln.count() > 0, "cell {c}: an empty overflow line");
                for k in 0..ln.count() {
                    let i = ln.idx[k] as usize;
                    seen[i] += 1;
                    let x = anchors[i].x;
                    assert_eq!(g.cell_at(x), c, "particle {i} in the wrong cell");
                    for (axis, xa) in ln.off.iter().zip(x) {
                        let o = (xa - g.coord(xa) as f64 * g.width) / g.step;
                        assert_eq!(
                            axis[k],
                            o.floor().clamp(0.0, STEPS - 1.0) as u16,
                            "particle {i}'s place"
                        );
                    }
                }
                if ln.next() == 0 {
                    break;
                }
                at = ln.next();
            }
            assert!(lines <= g.max_lines, "cell {c}: {lines} lines, more than max_lines");
        }
        assert!(seen.iter().all(|&k| k == 1), "every anchor once");
        for &f in &g.free {
            assert!(!used[f as usize], "free line {f} is in a chain");
            used[f as usize] = true;
        }
        assert!(used.iter().all(|&u| u), "a line is neither in a chain nor free");
    }

    #[test]
    fn lists_hold_exactly_the_pairs_within_reach_through_rebuilds_and_growth() {
        // Anchors crowded into a corner of the box (lists can be built for any anchors): cells
        // overflow their 6 slots and lists their 16 entries, so both grow paths run.
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(9);
        let (l, n, shell) = (12.0, 300, 0.3);
        let pos: Vec<Vec3> = (0..n)
            .map(|_| {
                if rng.gen::<f64>() < 0.3 {
                    [rng.gen::<f64>() * 1.5, rng.gen::<f64>() * 1.5, rng.gen::<f64>() * 1.5]
                } else {
                    [rng.gen::<f64>() * l, rng.gen::<f64>() * l, rng.gen::<f64>() * l]
                }
            })
            .collect();
        let species = vec![0; n];
        let mut nl = ShellLists::new(l, &species, &[1.0], &[1.0], shell, &pos, true).expect("lists");
        let reach = 1.0 + 2.0 * shell;
        check(&nl, reach, l);
        assert!(nl.list.stride > 16, "the lists must have grown");
        let AnchorIndex::Slots(g) = &nl.index else {
            panic!("equal spheres use the slot grid")
        };
        check_grid(g, &nl.anchor);
        assert!(g.max_lines > 2, "the crowded cell must chain lines: {}", g.max_lines);
        // Move anchors about (across the periodic boundary too) and rebuild: the corner
        // empties and the bottom layer of cells fills (~6 anchors a cell), so lines leave
        // chains and join others.
        for _ in 0..2000 {
            let i = rng.gen_range(0..n);
            let x = [rng.gen::<f64>() * l, rng.gen::<f64>() * l, rng.gen::<f64>() * 0.5];
            nl.rebuild(i, x);
            for &j in nl.added() {
                assert!(nl.of(i).contains(&j));
            }
        }
        check(&nl, reach, l);
        let AnchorIndex::Slots(g) = &nl.index else {
            unreachable!()
        };
        check_grid(g, &nl.anchor);
    }

    #[test]
    fn a_cell_chains_lines_as_it_fills_and_frees_them_as_it_empties() {
        // Thirteen anchors in one cell (of 4³, 2.5 wide, the anchors within 0.8 of the
        // search's centre) take three lines; taking them out in an order that
        // empties the overflow lines first and last frees both, and filling the cell again
        // reuses them instead of adding lines.
        let (l, reach) = (10.0, 1.5);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(4);
        let pos: Vec<Vec3> = (0..13)
            .map(|_| [0.0; 3].map(|_: f64| 5.2 + 0.9 * rng.gen::<f64>()))
            .collect();
        let anchors: Vec<Anchor> = pos.iter().map(|&x| Anchor { x, species: 0 }).collect();
        let mut g = SlotGrid::new(l, reach, &pos, true).expect("grid");
        let cells = (g.nc as usize).pow(3);
        assert_eq!((g.line.len(), g.spill.len(), g.max_lines), (cells, 2, 3));
        // Overflow leaves the cells' own lines where they were (a first version kept both in
        // one array, whose growth doubled the grid's memory).
        assert_eq!(g.line.capacity(), cells);
        check_grid(&g, &anchors);
        let mut near = Vec::new();
        let mut all = g.near([5.65; 3], &mut near).to_vec();
        all.sort_unstable();
        assert_eq!(
            all,
            (0..13).collect::<Vec<u32>>(),
            "a search finds every line of a chain"
        );
        for (k, i) in [0, 12, 5, 6, 7, 1, 2, 3, 4, 8, 9, 10, 11].into_iter().enumerate() {
            g.remove(i, pos[i]);
            let left = 12 - k;
            assert_eq!(
                g.free.len(),
                2 - left.div_ceil(SLOTS).saturating_sub(1),
                "after {} out",
                k + 1
            );
            assert_eq!(g.near([5.65; 3], &mut near).len(), left);
        }
        for (i, &x) in pos.iter().enumerate() {
            g.insert(i, x);
        }
        assert_eq!((g.spill.len(), g.free.len()), (2, 0), "freed lines are reused");
        check_grid(&g, &anchors);
    }

    #[test]
    fn a_line_keeps_the_anchors_within_reach_in_slot_order() {
        // Whichever path the build compiles (AVX2 or scalar), a line's test must keep exactly
        // the occupied slots a one-by-one test in the same arithmetic keeps, in slot order,
        // and append them after what `out` already holds; the slots past the count hold
        // stale anchors, which must not pass.
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
        let (mut kept, mut dropped) = (0, 0);
        for trial in 0..2000 {
            let n = trial % (SLOTS + 1);
            let mut ln = Line::EMPTY;
            for k in 0..SLOTS {
                for a in 0..3 {
                    ln.off[a][k] = rng.gen();
                }
                ln.idx[k] = 100 + k as u32;
            }
            ln.set_count(n);
            ln.set_next(rng.gen_range(0..1 << 29));
            let q = 2.0f32 / 65536.0;
            let base = [0; 3].map(|_: u8| rng.gen_range(-3.0f32..1.0));
            let r2 = rng.gen_range(0.5f32..4.0);
            let mut want = vec![7u32, 7];
            for k in 0..n {
                let d = [0, 1, 2].map(|a| ln.off[a][k] as f32 * q + base[a]);
                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2 {
                    want.push(ln.idx[k]);
                }
            }
            let mut out = vec![7u32; 2 + 8];
            let m = ln.hits(base, q, r2, &mut out, 2);
            assert_eq!(&out[..m], &want[..], "trial {trial}");
            kept += want.len() - 2;
            dropped += n + 2 - want.len();
        }
        assert!(
            kept > 1000 && dropped > 1000,
            "both outcomes tested: {kept} kept, {dropped} dropped"
        );
    }

    #[test]
    fn exit_time_is_where_the_particle_reaches_the_shell() {
        let l = 10.0;
        let nl = ShellLists::new(
            l,
            &[0, 0, 0],
            &[1.0],
            &[1.0],
            0.2,
            &[[0.1, 5.0, 5.0], [3.0; 3], [7.0; 3]],
            true,
        )
        .expect("lists");
        // Anchor at x = 0.1 by the boundary; moving −x at speed 2 from x = 0.05: the shell of
        // radius 0.2 is left at x = −0.1 (wrapped: 9.9), after 0.075.
        let t = nl.exit_time(0, [0.05, 5.0, 5.0], [-2.0, 0.0, 0.0], 1.0);
        assert!((t - 1.075).abs() < 1e-12, "{t}");
    }
}
