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
                for b in &mut g.block {
                    for j in &mut b.idx {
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

/// Slots per block of a cell.
const BLOCK: usize = 8;

/// Eight anchor copies of one cell in single precision, coordinate by coordinate, with their
/// particle numbers: a search tests a block at once (`Block::hits`). An empty slot's
/// coordinates are +∞, which no distance test passes.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
struct Block {
    x: [[f32; BLOCK]; 3],
    idx: [u32; BLOCK],
}

impl Block {
    const EMPTY: Block = Block {
        x: [[f32::INFINITY; BLOCK]; 3],
        idx: [0; BLOCK],
    };

    /// One bit per slot k for which `test(k)` holds (a vector compare, no branch per slot).
    #[inline(always)]
    fn lanes(&self, test: impl Fn(usize) -> bool) -> u32 {
        (0..BLOCK).fold(0, |m, k| m | (test(k) as u32) << k)
    }

    /// The eight squared distances from `xf` of the slots' anchors shifted by `shift`, each
    /// as the scalar test computes it: ((x + shift − xf)² + (y …)²) + (z …)², no fused
    /// multiply-add (the same anchors pass in every build).
    #[cfg(all(target_arch = "x86_64", target_feature = "avx"))]
    #[inline(always)]
    fn dist2(&self, shift: [f32; 3], xf: [f32; 3]) -> std::arch::x86_64::__m256 {
        use std::arch::x86_64::*;
        // SAFETY: the loads read 8 f32 from arrays of exactly 8 behind a valid reference
        // (unaligned loads, so alignment does not matter); the build enables AVX (this
        // function's cfg), which the intrinsics need.
        unsafe {
            let axis = |k: usize| {
                let x = _mm256_loadu_ps(self.x[k].as_ptr());
                _mm256_sub_ps(_mm256_add_ps(x, _mm256_set1_ps(shift[k])), _mm256_set1_ps(xf[k]))
            };
            let (dx, dy, dz) = (axis(0), axis(1), axis(2));
            _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)),
                _mm256_mul_ps(dz, dz),
            )
        }
    }

    /// Append to `out` from position m the particle numbers of the block's anchors (its
    /// occupied slots: an empty one's +∞ fails the test) within √r2 of `xf` once shifted by
    /// the image `shift`, and return the new m. `out` must hold m + 8 entries. The test is
    /// that of one anchor at a time, in the same order of operations, so the same anchors
    /// pass in every build.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512f", target_feature = "avx512vl"))]
    #[inline(always)]
    fn hits(&self, shift: [f32; 3], xf: [f32; 3], r2: f32, out: &mut [u32], m: usize) -> usize {
        use std::arch::x86_64::*;
        // Eight lanes at once: a search reads 27 cells of about two anchors each, and a loop
        // over each cell's occupants mispredicted its exit about once a cell (40 % of the
        // mispredicted branches with lists at N = 10³, φ = 0.45; docs/PERFORMANCE.md). Empty
        // slots (+∞) fail the test, so the occupants need not be counted.
        let dst = &mut out[m..m + BLOCK];
        let d2 = self.dist2(shift, xf);
        // SAFETY: the load reads 8 u32 (32 bytes) from an array of exactly that size behind a
        // valid reference (unaligned, so alignment does not matter); the store writes 8 u32
        // into `dst`, a slice of exactly 8 entries. The target features the intrinsics need
        // are enabled for the whole build (this function's cfg).
        unsafe {
            let within = _mm256_cmp_ps_mask::<_CMP_LT_OQ>(d2, _mm256_set1_ps(r2));
            let idx = _mm256_loadu_si256(self.idx.as_ptr().cast());
            _mm256_storeu_si256(dst.as_mut_ptr().cast(), _mm256_maskz_compress_epi32(within, idx));
            m + within.count_ones() as usize
        }
    }

    /// As above with AVX2, which has no compress instruction: the hits are moved to the front
    /// by a permutation looked up by the mask (`COMPRESS`).
    #[cfg(all(
        target_arch = "x86_64",
        target_feature = "avx2",
        not(all(target_feature = "avx512f", target_feature = "avx512vl"))
    ))]
    #[inline(always)]
    fn hits(&self, shift: [f32; 3], xf: [f32; 3], r2: f32, out: &mut [u32], m: usize) -> usize {
        use std::arch::x86_64::*;
        let dst = &mut out[m..m + BLOCK];
        let d2 = self.dist2(shift, xf);
        // SAFETY: as for the AVX-512 version; the permutation is read from a valid reference
        // to an array of 8 u32.
        unsafe {
            let within = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(d2, _mm256_set1_ps(r2))) as usize;
            let idx = _mm256_loadu_si256(self.idx.as_ptr().cast());
            let perm = _mm256_loadu_si256(COMPRESS[within].as_ptr().cast());
            _mm256_storeu_si256(dst.as_mut_ptr().cast(), _mm256_permutevar8x32_epi32(idx, perm));
            m + within.count_ones() as usize
        }
    }

    /// As above, one slot at a time (builds without AVX2): every slot is written and
    /// the write position advances only for the hits (no branch on the test).
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    fn hits(&self, shift: [f32; 3], xf: [f32; 3], r2: f32, out: &mut [u32], mut m: usize) -> usize {
        for k in 0..BLOCK {
            let d = [
                self.x[0][k] + shift[0] - xf[0],
                self.x[1][k] + shift[1] - xf[1],
                self.x[2][k] + shift[2] - xf[2],
            ];
            out[m] = self.idx[k];
            m += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2) as usize;
        }
        m
    }
}

/// For each 8-bit mask, the lanes of its set bits in order (then zeros): the permutation that
/// moves a block's hits to the front.
#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    not(all(target_feature = "avx512f", target_feature = "avx512vl"))
))]
static COMPRESS: [[u32; BLOCK]; 256] = {
    let mut t = [[0u32; BLOCK]; 256];
    let mut mask = 0;
    while mask < 256 {
        let (mut k, mut m) = (0, 0);
        while k < BLOCK {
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

/// Anchors of equal spheres in cells at least one reach wide, each cell `blocks` blocks of 8
/// slots: a rebuild reads 27 cells, three runs of adjacent memory, instead of chasing a linked
/// list and two more arrays per candidate (the rebuild was the engine's main source of cache
/// misses at N = 10⁶). The distance test is in single precision with a margin well above its
/// round-off, so it never drops a pair within reach (it may keep one just outside, which is
/// harmless: lists may hold extra pairs).
#[derive(Clone, Debug)]
struct SlotGrid {
    nc: i32,
    width: f64,
    l: f64,
    periodic_z: bool,
    /// (reach + margin)² in single precision.
    reach2: f32,
    /// Blocks per cell. A cell's occupants fill its slots in order, the empty ones after
    /// them (+∞): how many there are and which cell an anchor is in are read from the blocks
    /// and the anchor, not kept in arrays of their own (at N = 10⁶ each was a cache miss per
    /// rebuild, ahead of the blocks).
    blocks: usize,
    block: Vec<Block>,
}

impl SlotGrid {
    fn new(l: f64, reach: f64, pos: &[Vec3], periodic_z: bool) -> Option<Self> {
        // f32 positions in [0, L) are off by at most L·2⁻²⁴; distances by a few times that.
        let margin = (1e-4 * reach).max(64.0 * f32::EPSILON as f64 * l);
        let r = reach + margin;
        let n = pos.len();
        // Cells at least r wide, and at most ~2 cells per particle (memory).
        let nc = cells_per_edge(l, r, n, 2)?;
        let cells = (nc as usize).pow(3);
        let mut g = SlotGrid {
            nc,
            width: l / nc as f64,
            l,
            periodic_z,
            reach2: (r * r) as f32,
            blocks: 1,
            block: vec![Block::EMPTY; cells],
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

    /// Block and lane of slot k of cell c.
    #[inline]
    fn at(&self, c: usize, k: usize) -> (usize, usize) {
        (c * self.blocks + k / BLOCK, k % BLOCK)
    }

    /// The cell of an anchor at x.
    #[inline]
    fn cell_at(&self, x: Vec3) -> usize {
        self.cell([self.coord(x[0]), self.coord(x[1]), self.coord(x[2])])
    }

    /// Occupants of cell c: its slots before the first empty one.
    #[inline]
    fn count(&self, c: usize) -> usize {
        let bpc = self.blocks;
        self.block[c * bpc..(c + 1) * bpc]
            .iter()
            .map(|b| b.lanes(|k| b.x[0][k] != f32::INFINITY).count_ones() as usize)
            .sum()
    }

    /// Put particle i's anchor x in its cell.
    fn insert(&mut self, i: usize, x: Vec3) {
        let c = self.cell_at(x);
        let n = self.count(c);
        if n == self.blocks * BLOCK {
            self.grow();
        }
        let (b, k) = self.at(c, n);
        for (a, &xa) in x.iter().enumerate() {
            self.block[b].x[a][k] = xa as f32;
        }
        self.block[b].idx[k] = i as u32;
    }

    /// Take particle i, whose anchor is x, out of its cell (nothing if it is not there).
    fn remove(&mut self, i: usize, x: Vec3) {
        let c = self.cell_at(x);
        let n = self.count(c);
        // Where i is: a block's slots compared at once (a loop over the cell's two or so
        // occupants would mispredict its exit).
        let bpc = self.blocks;
        let mut at = usize::MAX;
        for (q, b) in self.block[c * bpc..(c + 1) * bpc].iter().enumerate() {
            let hit = b.lanes(|k| (b.idx[k] == i as u32) & (b.x[0][k] != f32::INFINITY));
            at = std::hint::select_unpredictable(hit != 0, q * BLOCK + hit.trailing_zeros() as usize, at);
        }
        if at == usize::MAX {
            return;
        }
        // The last occupant fills the hole, and its slot becomes empty.
        let ((bk, k), (bl, last)) = (self.at(c, at), self.at(c, n - 1));
        for a in 0..3 {
            self.block[bk].x[a][k] = self.block[bl].x[a][last];
            self.block[bl].x[a][last] = f32::INFINITY;
        }
        self.block[bk].idx[k] = self.block[bl].idx[last];
    }

    /// Double the blocks of every cell.
    fn grow(&mut self) {
        let (old, new) = (self.blocks, 2 * self.blocks);
        let cells = self.block.len() / old;
        let mut block = vec![Block::EMPTY; cells * new];
        for c in 0..cells {
            block[c * new..c * new + old].copy_from_slice(&self.block[c * old..(c + 1) * old]);
        }
        self.block = block;
        self.blocks = new;
    }

    /// Ask for the first blocks (both cache lines) of the 27 cells around x.
    #[inline]
    fn prefetch_near<const AHEAD: bool>(&self, x: Vec3) {
        let (_, [xs, ys, zs]) = self.around(x);
        for &(wz, _) in &zs {
            for &(wy, _) in &ys {
                for &(wx, _) in &xs {
                    let b = &self.block[self.cell([wx, wy, wz]) * self.blocks];
                    prefetch_to::<AHEAD, _>(&b.x[0]);
                    prefetch_to::<AHEAD, _>(&b.x[2]);
                }
            }
        }
    }

    /// The cell coordinate u of x, and per axis, for the offsets −1, 0, +1 from u, the wrapped
    /// coordinate and the image shift of the anchors in those cells.
    #[inline]
    fn around(&self, x: Vec3) -> ([i32; 3], [[(i32, f32); 3]; 3]) {
        let (nc, l) = (self.nc, self.l as f32);
        let u = [self.coord(x[0]), self.coord(x[1]), self.coord(x[2])];
        let side = |c: i32| -> (i32, f32) {
            if c < 0 {
                (c + nc, -l)
            } else if c >= nc {
                (c - nc, l)
            } else {
                (c, 0.0)
            }
        };
        let per_axis = |a: usize| [side(u[a] - 1), side(u[a]), side(u[a] + 1)];
        (u, [per_axis(0), per_axis(1), per_axis(2)])
    }

    /// Every anchor within reach of `x` (and perhaps a few just outside), collected in `out`.
    #[inline]
    fn near<'a>(&self, x: Vec3, out: &'a mut Vec<u32>) -> &'a [u32] {
        let nc = self.nc;
        let xf = [x[0] as f32, x[1] as f32, x[2] as f32];
        let bpc = self.blocks;
        // Room for every slot of the 27 cells, and for the last block's full-width store.
        if out.len() < 27 * bpc * BLOCK + BLOCK {
            out.resize(27 * bpc * BLOCK + BLOCK, 0);
        }
        // The three wrapped coordinates and shifts per axis, worked out once.
        let (u, [xs, ys, zs]) = self.around(x);
        let ncu = nc as usize;
        let mut m = 0;
        for (dz, &(wz, sz)) in zs.iter().enumerate() {
            if !self.periodic_z && !(0..nc).contains(&(u[2] + dz as i32 - 1)) {
                continue;
            }
            for &(wy, sy) in &ys {
                let row = (wz as usize * ncu + wy as usize) * ncu;
                for &(wx, sx) in &xs {
                    let c = row + wx as usize;
                    for block in &self.block[c * bpc..(c + 1) * bpc] {
                        m = block.hits([sx, sy, sz], xf, self.reach2, out, m);
                    }
                }
            }
        }
        &out[..m]
    }

    fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Block>() * self.block.len()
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

    #[test]
    fn lists_hold_exactly_the_pairs_within_reach_through_rebuilds_and_growth() {
        // Anchors crowded into a corner of the box (lists can be built for any anchors): cells
        // overflow their 8 slots and lists their 16 entries, so both grow paths run.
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
        assert!(matches!(nl.index, AnchorIndex::Slots(_)));
        let reach = 1.0 + 2.0 * shell;
        check(&nl, reach, l);
        assert!(nl.list.stride > 16, "the lists must have grown");
        if let AnchorIndex::Slots(g) = &nl.index {
            assert!(g.blocks > 1, "the cells must have grown");
        }
        // Move anchors about (across the periodic boundary too) and rebuild.
        for _ in 0..2000 {
            let i = rng.gen_range(0..n);
            let x = [rng.gen::<f64>() * l, rng.gen::<f64>() * l, rng.gen::<f64>() * 0.5];
            nl.rebuild(i, x);
            for &j in nl.added() {
                assert!(nl.of(i).contains(&j));
            }
        }
        check(&nl, reach, l);
    }

    #[test]
    fn a_block_keeps_the_anchors_within_reach_in_slot_order() {
        // Whichever path the build compiles (AVX-512, AVX2 or scalar), a block's test must
        // keep exactly the occupied slots a one-by-one test in the same arithmetic keeps, in
        // slot order, and append them after what `out` already holds.
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
        let (mut kept, mut dropped) = (0, 0);
        for trial in 0..2000 {
            let n = trial % 9;
            let mut b = Block::EMPTY;
            for k in 0..n {
                for a in 0..3 {
                    b.x[a][k] = rng.gen_range(0.0f32..3.0);
                }
                b.idx[k] = 100 + k as u32;
            }
            let shift = [[0.0f32, 10.0, -10.0][trial % 3], 0.0, [0.0f32, -10.0][trial % 2]];
            let xf = [
                rng.gen_range(0.0f32..3.0) + shift[0],
                rng.gen_range(0.0f32..3.0),
                rng.gen_range(0.0f32..3.0) + shift[2],
            ];
            let r2 = rng.gen_range(0.5f32..4.0);
            let mut want = vec![7u32, 7];
            for k in 0..n {
                let d: Vec<f32> = (0..3).map(|a| b.x[a][k] + shift[a] - xf[a]).collect();
                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2 {
                    want.push(b.idx[k]);
                }
            }
            let mut out = vec![7u32; 2 + BLOCK];
            let m = b.hits(shift, xf, r2, &mut out, 2);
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
