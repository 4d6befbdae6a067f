//! Per-particle neighbour lists with a shell (Smallenburg, Eur. Phys. J. E 45, 22 (2022)).
//!
//! Each particle i has an *anchor* a_i, its position when its list was last built, and a shell
//! of radius δ = s·d_min about it (s the relative shell width, d_min the smallest diameter: the
//! same δ for every sphere, which served mixtures better than δ in proportion to each
//! diameter, `neighbours::default_shell`). Until its next rebuild the particle stays within δ
//! of a_i; leaving that sphere is an event (`Rebuild`). The lists are symmetric and hold every
//! pair with
//!
//!   |a_j − a_i| < σ_ij + 2δ,
//!
//! so a pair not listed is at least σ_ij apart while both stay in their shells: it cannot
//! collide before one of them is rebuilt, and a rebuild lists it again if needed. There are no
//! cell crossings: the anchors sit in grids that change only at rebuilds, slot grids (a cell
//! one cache line of anchors: `SlotGrid`), one for equal spheres, one per size class for
//! several sizes (`ClassSlots`), or where those cannot be made the size-class cell grids of
//! `neighbours.rs` with each diameter widened to d + 2δ.
//!
//! Rebuilding i removes i from its old neighbours' lists, moves its anchor, and adds i to the
//! lists of the particles near the new anchor; nobody's trajectory changes, so no other
//! particle needs predicting again.
//!
//! An anchor is kept in single precision (the position at the rebuild rounded to the nearest
//! f32, 10⁻⁵ σ off at most in a box of 200 σ): everything that uses it, the shell's exit time,
//! the anchor grid and the lists' pairs, uses the rounded point, so the bound above holds for
//! it exactly as for the unrounded one, and the particle starts 10⁻⁵ σ or less from the
//! centre of a shell of radius ~0.2 σ.

use super::neighbours::{cells_per_edge, size_classes, CellList, PREFETCH_ABOVE};
use super::particles::{dot, image_shift, prefetch, prefetch_to, select_f64, sub, Vec3};
use super::predict::{LANES, TAIL_LANES};

/// Neighbours a list keeps in its particle's head line; a longer list is kept whole in a row
/// of `Spill` (0.8 % of the lists at φ = 0.45, where a list holds ~10: docs/PERFORMANCE.md).
const IN_HEAD: usize = 12;

// The batches of pair tests (`World::consider_listed`) read a list of n ≤ 12 in 8 lanes and
// then 4, so they stay inside a head's 12 entries; and in a spill row's multiple of 16.
const _: () = assert!(IN_HEAD == LANES + TAIL_LANES && CHUNK.is_multiple_of(LANES) && LANES.is_multiple_of(TAIL_LANES));

/// One particle's cache line: its anchor, its list's length and, for a list of at most
/// `IN_HEAD`, the list; a longer one is in spill row `first[0]`. A prediction reads one line
/// for the anchor (the shell's exit time), the length and the list, and a rebuild one for each
/// neighbour it gains or loses (three lines before: the anchor, the length and the list were
/// in arrays of their own; docs/PERFORMANCE.md, forty-third session).
///
/// The room past a list's end (in the head or its spill row) holds the particle's own number:
/// the batched pair tests read whole batches of 8 and 4 lanes, and a lane past the end then
/// loads the record the prediction is reading anyway, not a former neighbour's that nothing
/// asked for.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
struct Head {
    x: [f32; 3],
    len: u32,
    first: [u32; IN_HEAD],
}

const _: () = assert!(std::mem::size_of::<Head>() == 64);

impl Head {
    /// The anchor in double precision.
    #[inline(always)]
    fn anchor(&self) -> Vec3 {
        self.x.map(|c| c as f64)
    }
}

/// The anchor a particle at x (wrapped into [0, l)) gets: x rounded to single precision, and
/// wrapped again should the rounding reach l.
#[inline]
fn round_anchor(x: Vec3, l: f64) -> [f32; 3] {
    x.map(|c| {
        let r = c as f32;
        if r as f64 >= l {
            0.0
        } else {
            r
        }
    })
}

/// How far apart two anchors may be for their particles to be listed: σ_ij + 2δ, a hair
/// wider than the bound, so that round-off never drops a needed pair.
fn reach(sigma: f64, delta: f64) -> f64 {
    (sigma + delta + delta) * (1.0 + 1e-9)
}

/// The shell radius δ = s·d_min of relative width `shell` for species of diameters `diameter`.
fn shell_radius(diameter: &[f64], shell: f64) -> f64 {
    shell * diameter.iter().copied().fold(f64::INFINITY, f64::min)
}

/// Rows of `stride` entries (a multiple of `CHUNK`) for the lists longer than `IN_HEAD`, each
/// owned by the head that names it; rows no list uses are kept for reuse.
#[derive(Clone, Debug)]
struct Spill {
    data: Vec<u32>,
    stride: usize,
    free: Vec<u32>,
}

impl Spill {
    fn new() -> Self {
        Spill {
            data: Vec::new(),
            stride: CHUNK,
            free: Vec::new(),
        }
    }

    /// A row for a list: a free one, or a new one.
    fn take(&mut self) -> u32 {
        self.free.pop().unwrap_or_else(|| {
            let r = self.data.len() / self.stride;
            self.data.resize(self.data.len() + self.stride, 0);
            r as u32
        })
    }

    fn give_back(&mut self, r: u32) {
        self.free.push(r);
    }

    #[inline(always)]
    fn row(&self, r: u32) -> &[u32] {
        let b = r as usize * self.stride;
        &self.data[b..b + self.stride]
    }

    #[inline(always)]
    fn row_mut(&mut self, r: u32) -> &mut [u32] {
        let b = r as usize * self.stride;
        &mut self.data[b..b + self.stride]
    }

    /// Double the rows' capacity (their numbers stay).
    fn grow(&mut self) {
        let (old, s) = (std::mem::take(&mut self.data), self.stride);
        self.data = vec![0; 2 * old.len()];
        for (r, row) in old.chunks_exact(s).enumerate() {
            self.data[2 * s * r..2 * s * r + s].copy_from_slice(row);
        }
        self.stride = 2 * s;
    }
}

#[derive(Clone, Debug)]
pub struct ShellLists {
    /// Per particle its anchor, list length and (short) list.
    head: Vec<Head>,
    /// The lists longer than `IN_HEAD`.
    spill: Spill,
    /// Species per particle (what the several sizes' anchor search reads).
    species: Vec<u16>,
    /// Shell radius δ, the same for every sphere.
    delta: f64,
    /// (σ_ij + 2δ)² per species pair, row-major.
    reach2: Vec<f64>,
    s: usize,
    index: AnchorIndex,
    /// The anchor index's size class of each species (with `AnchorIndex::Cells`; else empty).
    anchor_class: Vec<u8>,
    l: f64,
    periodic_z: bool,
    /// The lists do not fit in the L2 cache: a rebuild asks for the heads and cells it will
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

/// Spill rows and the scratch copy of a list come in whole chunks of this many entries, so
/// that searching one is a fixed number of vector compares instead of a loop whose exit (where
/// the entry is) the branch predictor cannot guess.
const CHUNK: usize = 16;
/// Fills the scratch list past its end: never a particle number.
const PAD: u32 = u32::MAX;

impl ShellLists {
    /// Lists for the n particles at `pos(i)` (wrapped, t = 0) with species `species` (kept),
    /// species diameters `diameter`, contact distances `sigma` (row-major s × s) and relative
    /// shell width `shell`. None if the box is too small for the anchor grids (3 cells per
    /// edge) or for the nearest image to be unambiguous (L/2 > σ_ij + 4δ), or if
    /// `shell` is not positive. The positions are read through `pos`, and the anchors from
    /// the heads, so that a set-up holds no copy of either beside the records: with copies
    /// the lists' build was the peak of a dense run's memory (φ = 0.45, N = 10⁶: a peak RSS
    /// of 228 B per particle against the engine's 202 B; 211 B without them).
    pub fn new(
        l: f64,
        species: Vec<u16>,
        diameter: &[f64],
        sigma: &[f64],
        shell: f64,
        pos: impl Fn(usize) -> Vec3,
        periodic_z: bool,
    ) -> Option<Self> {
        if !(shell > 0.0 && shell.is_finite()) {
            return None;
        }
        let s = diameter.len();
        let delta = shell_radius(diameter, shell);
        if !Self::box_holds(l, sigma, delta) {
            return None;
        }
        let reach2: Vec<f64> = sigma.iter().map(|&sg| reach(sg, delta).powi(2)).collect();
        let widened = |sp: u16| diameter[sp as usize] + 2.0 * delta;
        let n = species.len();
        let head: Vec<Head> = (0..n)
            .map(|i| Head {
                x: round_anchor(pos(i), l),
                len: 0,
                first: [i as u32; IN_HEAD],
            })
            .collect();
        let equal = species.iter().all(|&sp| widened(sp) == widened(species[0]));
        let index = if equal && n > 0 {
            AnchorIndex::Slots(SlotGrid::new(l, reach2[0].sqrt(), n, |i| head[i].anchor(), periodic_z)?)
        } else {
            let by_species: Vec<f64> = (0..s as u16).map(widened).collect();
            match ClassSlots::new(l, &species, &by_species, &reach2, |i| head[i].anchor(), periodic_z) {
                Some(c) => AnchorIndex::Classes(c),
                None => {
                    let widened: Vec<f64> = species.iter().map(|&sp| widened(sp)).collect();
                    AnchorIndex::Cells(CellList::new(l, &widened, |i| head[i].anchor(), periodic_z)?)
                }
            }
        };
        let anchor_class: Vec<u8> = match &index {
            AnchorIndex::Slots(_) | AnchorIndex::Classes(_) => Vec::new(),
            AnchorIndex::Cells(c) => (0..s)
                .map(|sp| {
                    species
                        .iter()
                        .position(|&x| x as usize == sp)
                        .map_or(0, |i| c.class(i) as u8)
                })
                .collect(),
        };
        let mut nl = ShellLists {
            head,
            spill: Spill::new(),
            species,
            delta,
            reach2,
            s,
            index,
            anchor_class,
            l,
            periodic_z,
            prefetch_rows: std::mem::size_of::<Head>() * n > PREFETCH_ABOVE,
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
            let x = nl.head[i].anchor();
            found.clear();
            nl.index
                .for_each_within(i, x, &nl.head, &nl.species, &nl.reach2, s, l, &mut near, |j| {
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
        let (row, n) = self.of_padded(i);
        &row[..n]
    }

    /// Length of i's list.
    #[inline(always)]
    fn len(&self, i: usize) -> usize {
        self.head[i].len as usize
    }

    /// The neighbours of particle i followed by the rest of its head's or spill row's room
    /// (i itself, to be ignored): 12 entries for a list in its head, a multiple of `CHUNK` in a
    /// spill row, so that batches of 8 and 4 lanes stay inside.
    #[inline]
    pub fn of_padded(&self, i: usize) -> (&[u32], usize) {
        let h = &self.head[i];
        let n = h.len as usize;
        if n <= IN_HEAD {
            (&h.first, n)
        } else {
            (self.spill.row(h.first[0]), n)
        }
    }

    /// i's list and the room past it, mutable.
    #[inline]
    fn room_mut(&mut self, i: usize) -> &mut [u32] {
        let h = &mut self.head[i];
        if h.len as usize <= IN_HEAD {
            &mut h.first
        } else {
            let r = h.first[0];
            self.spill.row_mut(r)
        }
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
    /// than σ_ij + 4δ < L/2 apart.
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
        let a = self.head[i].anchor();
        let mut d = sub(x, a);
        let shift = self.image(a, x);
        for k in 0..3 {
            d[k] += shift[k];
        }
        let delta = self.delta;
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
        // A spill row belongs to the head that names it, and moves with it.
        permute_in_place(&mut self.head, order, 1);
        permute_in_place(&mut self.species, order, 1);
        // The room past a list's end holds its old owner's number, which becomes k too.
        for k in 0..order.len() {
            for j in self.room_mut(k) {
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
            AnchorIndex::Classes(c) => {
                for ln in c.grids.iter_mut().flat_map(|g| g.line.iter_mut().chain(&mut g.spill)) {
                    let n = ln.count();
                    for j in &mut ln.idx[..n] {
                        *j = inv[*j as usize];
                    }
                }
            }
            AnchorIndex::Cells(c) => c.renumber(order, inv),
        }
    }

    /// Ask for what a prediction of i reads (its head: anchor, list length and list) ahead of
    /// use.
    #[inline(always)]
    pub fn prefetch<const AHEAD: bool>(&self, i: usize) {
        prefetch_to::<AHEAD, _>(&self.head[i]);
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

    /// Pad `added` to whole chunks with particle number i (ignored by readers).
    fn pad_added(&mut self, i: usize) {
        self.added_len = self.added.len();
        self.added.resize(self.added_len.div_ceil(CHUNK) * CHUNK, i as u32);
    }

    /// Ask for what a rebuild of i's list around `x` reads first: the anchor cells around x
    /// (equal spheres' slot grid only; `prefetch_rebuild_any` for the size-class grids too).
    #[inline]
    pub fn prefetch_rebuild<const AHEAD: bool>(&self, x: Vec3) {
        if let AnchorIndex::Slots(g) = &self.index {
            g.prefetch_near::<AHEAD>(x);
        }
    }

    /// `prefetch_rebuild::<true>` for a particle of species `sp`, with several sizes too: the
    /// lines of the class slot grids' cells its search reads (without it σ1/σ2 = 2 at φ = 0.45,
    /// N = 10⁶ ran at 0.74–0.82 of the speed, forty-ninth session), or the heads, bits and
    /// `around` words of the size-class cell grids' cells it covers. Asked
    /// for an event ahead only (stage two, `world.rs`): a σ1/σ2 = 2 mixture at φ = 0.4,
    /// N = 10⁶ ran 1.015 ± 0.004 and 1.029 ± 0.003 times as fast so (σ1/σ2 = 4: 1.005 ±
    /// 0.007); asked again a stage later as well, 1.008 ± 0.003; and again at the rebuild
    /// itself too, 0.987 ± 0.004 (in-process alternations, docs/PERFORMANCE.md, forty-seventh
    /// session).
    #[inline]
    pub fn prefetch_rebuild_any(&self, sp: u16, x: Vec3) {
        match &self.index {
            AnchorIndex::Slots(g) => g.prefetch_near::<true>(x),
            AnchorIndex::Classes(c) => c.prefetch_near::<true>(sp, x),
            AnchorIndex::Cells(c) => c.prefetch_search_near(self.anchor_class[sp as usize] as usize, x),
        }
    }

    /// Rebuild particle i's list around its new anchor `x` (wrapped into the box; rounded to
    /// single precision here). Only the lists of the neighbours i gains or loses change: most
    /// neighbours stay (a particle moves δ between rebuilds), and their heads are neither read
    /// nor written, which at large N saves a cache miss for each.
    pub fn rebuild(&mut self, i: usize, x: Vec3) {
        if self.prefetch_rows {
            self.prefetch_rebuild::<false>(x);
        }
        let n_old = self.len(i);
        let mut old = std::mem::take(&mut self.old);
        old.clear();
        old.extend_from_slice(self.of(i));
        self.old = old;
        self.old.resize(n_old.div_ceil(CHUNK).max(1) * CHUNK, PAD);
        let old_x = self.head[i].anchor();
        self.head[i].x = round_anchor(x, self.l);
        let x = self.head[i].anchor();
        self.found.clear();
        match &mut self.index {
            AnchorIndex::Slots(g) => {
                // The search's hits are the new list as they stand, once i is out of the grid
                // (no test of each hit against i).
                g.remove(i, old_x);
                self.found.extend_from_slice(g.near(x, &mut self.near));
                g.insert(i, x);
            }
            AnchorIndex::Classes(c) => {
                let sp = self.species[i];
                c.grid_mut(sp).remove(i, old_x);
                self.found.extend_from_slice(c.near(sp, x, &mut self.near));
                c.grid_mut(sp).insert(i, x);
            }
            AnchorIndex::Cells(c) => {
                c.relocate(i, x);
                let (head, species, reach2, index, l, s) =
                    (&self.head, &self.species, &self.reach2, &self.index, self.l, self.s);
                let found = &mut self.found;
                index.for_each_within(i, x, head, species, reach2, s, l, &mut self.near, |j| {
                    found.push(j as u32)
                });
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
        // The heads of those gained and lost, asked for together before the first is read.
        if self.prefetch_rows {
            for &j in self.removed.iter().chain(&self.added) {
                prefetch_to::<false, _>(&self.head[j as usize]);
            }
        }
        for k in 0..self.removed.len() {
            let j = self.removed[k] as usize;
            self.remove(j, i as u32);
        }
        self.set_list(i, n_new);
        for k in 0..self.added.len() {
            let j = self.added[k] as usize;
            self.push(j, i as u32);
        }
        self.pad_added(i);
    }

    /// Make i's list the first n entries of `found` (the room past them i).
    fn set_list(&mut self, i: usize, n: usize) {
        let was = self.len(i);
        if n <= IN_HEAD {
            let h = &mut self.head[i];
            if was > IN_HEAD {
                self.spill.give_back(h.first[0]);
            }
            h.first[..n].copy_from_slice(&self.found[..n]);
            h.first[n..].fill(i as u32);
        } else {
            while n > self.spill.stride {
                self.grow_spill();
            }
            let r = if was > IN_HEAD {
                self.head[i].first[0]
            } else {
                self.spill.take()
            };
            let row = self.spill.row_mut(r);
            row[..n].copy_from_slice(&self.found[..n]);
            row[n..].fill(i as u32);
            self.head[i].first[0] = r;
        }
        self.head[i].len = n as u32;
    }

    /// Append j to i's list (moving it to a spill row when it outgrows the head).
    fn push(&mut self, i: usize, j: u32) {
        let n = self.len(i);
        if n < IN_HEAD {
            self.head[i].first[n] = j;
        } else {
            if n + 1 > self.spill.stride {
                self.grow_spill();
            }
            let r = if n == IN_HEAD {
                let r = self.spill.take();
                let first = self.head[i].first;
                let row = self.spill.row_mut(r);
                row[..IN_HEAD].copy_from_slice(&first);
                row[IN_HEAD..].fill(i as u32);
                self.head[i].first[0] = r;
                r
            } else {
                self.head[i].first[0]
            };
            self.spill.row_mut(r)[n] = j;
        }
        self.head[i].len = n as u32 + 1;
    }

    /// Double the spill rows' room, the new room filled with each row's owner.
    fn grow_spill(&mut self) {
        let half = self.spill.stride;
        self.spill.grow();
        for i in 0..self.head.len() {
            if self.len(i) > IN_HEAD {
                let r = self.head[i].first[0];
                self.spill.row_mut(r)[half..].fill(i as u32);
            }
        }
    }

    /// Remove i from j's list (where it is: a search over the list in whole chunks, without
    /// a branch on where the match is; the last entry fills the hole).
    #[inline]
    fn remove(&mut self, j: usize, i: u32) {
        let n = self.len(j);
        let at = {
            let (row, _) = self.of_padded(j);
            // One bit per entry equal to i (vector compares), then only those before the end
            // of the list (the room past it holds j, never i; the mask keeps the search from
            // depending on that).
            let mut at = usize::MAX;
            let whole = if n <= IN_HEAD {
                IN_HEAD
            } else {
                n.div_ceil(CHUNK) * CHUNK
            };
            for (c, chunk) in row[..whole].chunks(CHUNK).enumerate() {
                let hit = chunk
                    .iter()
                    .enumerate()
                    .fold(0u32, |m, (k, &x)| m | (((x == i) as u32) << k));
                let hit = hit & ((1u32 << (n - c * CHUNK).min(CHUNK)) - 1);
                at = std::hint::select_unpredictable(hit != 0, c * CHUNK + hit.trailing_zeros() as usize, at);
            }
            at
        };
        if at >= n {
            return;
        }
        let room = self.room_mut(j);
        room[at] = room[n - 1];
        room[n - 1] = j as u32;
        if n == IN_HEAD + 1 {
            // Back into the head.
            let r = self.head[j].first[0];
            let mut first = [0; IN_HEAD];
            first.copy_from_slice(&self.spill.row(r)[..IN_HEAD]);
            self.head[j].first = first;
            self.spill.give_back(r);
        }
        self.head[j].len = n as u32 - 1;
    }

    /// Whether a box of edge `l` holds lists of shell radius `delta` for species of contact
    /// distances `sigma` (row-major): the nearest image must be unambiguous, L/2 > σ_ij + 4δ
    /// (`new` is None otherwise).
    fn box_holds(l: f64, sigma: &[f64], delta: f64) -> bool {
        sigma.iter().all(|&sg| sg + 4.0 * delta < 0.5 * l)
    }

    /// A lower bound on `memory_bytes` of the lists `new` would make for n particles in a box
    /// of edge `l` (species diameters `diameter`, contact distances `sigma`, relative shell
    /// `shell`), or None where `new` would make none: the heads and species, and for equal
    /// spheres the slot grid's own lines exactly (with several sizes the anchor grids, and
    /// the spill rows of either, are left out).
    pub fn min_bytes(l: f64, n: usize, diameter: &[f64], sigma: &[f64], shell: f64) -> Option<usize> {
        let delta = shell_radius(diameter, shell);
        if !(shell > 0.0 && shell.is_finite() && Self::box_holds(l, sigma, delta)) {
            return None;
        }
        let own = n * (std::mem::size_of::<Head>() + 2);
        if n == 0 || diameter.iter().any(|&d| d != diameter[0]) {
            return Some(own);
        }
        // As `new` passes it: the square root of the squared reach.
        let r = reach(sigma[0], delta);
        let nc = SlotGrid::cells_per_edge(l, (r * r).sqrt(), n)? as usize;
        Some(own + nc.pow(3) * std::mem::size_of::<Line>())
    }

    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Head>() * self.head.capacity()
            + 2 * self.species.capacity()
            + 4 * (self.spill.data.capacity() + self.spill.free.capacity())
            + self.index.memory_bytes()
    }
}

/// Where the anchors are looked up at a rebuild.
#[derive(Clone, Debug)]
enum AnchorIndex {
    /// Equal spheres: cells of fixed capacity holding copies of the anchors.
    Slots(SlotGrid),
    /// Several sizes: a slot grid per size class.
    Classes(ClassSlots),
    /// Several sizes where `ClassSlots` cannot be made (a large sphere among much smaller
    /// ones, or a small box): the nested size-class grids of `neighbours.rs` over the widened
    /// diameters.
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
        head: &[Head],
        species: &[u16],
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
            AnchorIndex::Classes(c) => {
                for &j in c.near(species[i], x, near) {
                    if j as usize != i {
                        f(j as usize)
                    }
                }
            }
            AnchorIndex::Cells(cells) => {
                let row = species[i] as usize * s;
                // Each candidate's anchor (in its head line) and species are cache misses at
                // large N: the scan asks for them all before it reads one
                // (`for_each_neighbour_ahead`, in grids beyond the L2 cache only). A σ1/σ2 = 2
                // mixture at φ = 0.4, N = 10⁶, ran 1.376 ± 0.023 times as fast with the heads
                // asked for, and 1.069 ± 0.007 times as fast again with the species too
                // (in-process alternations, docs/PERFORMANCE.md, forty-sixth session).
                let ahead = |j: usize| {
                    prefetch(&head[j]);
                    prefetch(&species[j]);
                };
                cells.for_each_neighbour_ahead(i, l, ahead, &mut |j: usize, shift: Vec3| {
                    if j == i {
                        return;
                    }
                    let a = head[j].anchor();
                    let d = [a[0] + shift[0] - x[0], a[1] + shift[1] - x[1], a[2] + shift[2] - x[2]];
                    if dot(d, d) < reach2[row + species[j] as usize] {
                        f(j);
                    }
                });
            }
        }
    }

    fn memory_bytes(&self) -> usize {
        match self {
            AnchorIndex::Slots(g) => g.memory_bytes(),
            AnchorIndex::Classes(c) => c.memory_bytes(),
            AnchorIndex::Cells(c) => c.memory_bytes(),
        }
    }
}

/// Anchors in one cache line of a slot-grid cell.
const SLOTS: usize = 6;

/// The most cells along an axis, each way, that a search of one size class's slot grid reaches
/// (`ClassSlots`): beyond (a large sphere among much smaller ones) the anchors go to cell grids.
const MAX_CELLS_OUT: i32 = 3;

/// How a particle of one size class searches the slot grid of another (`ClassSlots`): the
/// cells out along each axis, and the test and skip radii squared (the reach plus one and two
/// margins of that grid, as for a grid's own search).
#[derive(Clone, Copy, Debug)]
struct Search {
    r: i32,
    r2: f32,
    skip2: f64,
}

impl Search {
    /// Entries of `out` a search of grid g may write: every slot of every cell it may read,
    /// and the last line's full-width store.
    fn room(&self, g: &SlotGrid) -> usize {
        ((2 * self.r + 1) as usize).pow(3) * g.max_lines * SLOTS + 8
    }
}

/// Anchors of several sizes: a slot grid per size class (the species of one widened diameter
/// d + 2δ), its cells at least as wide as the widest reach to a class no larger and holding
/// about `CLASS_OCCUPANCY` anchors each (wider if that takes fewer cells). A particle of class a
/// reads, in class b's grid, the cells within R_ab = ⌈(reach_ab + 2 margins) / w_b⌉ of its own
/// along each axis: 1 for b ≥ a (27 cells), more for smaller classes. In place of the nested
/// cell grids, whose search walked each cell's linked list and read every candidate's head
/// and species (52 % of a σ1/σ2 = 2 mixture's time at φ = 0.45, N = 3.2 × 10⁴, by perf): with
/// these σ1/σ2 = 1.5, 2 and 3 at φ = 0.4–0.45 ran 1.38–1.78 times as fast at N = 10³, 1.48–1.59
/// at 3.2 × 10⁴ and 1.51–1.80 at 10⁶, for ~20 B more per particle (in-process alternation,
/// docs/PERFORMANCE.md, forty-ninth session).
#[derive(Clone, Debug)]
struct ClassSlots {
    grids: Vec<SlotGrid>,
    /// Size class of each species.
    class: Vec<u8>,
    /// Number of classes K.
    k: usize,
    /// How class a searches class b's grid, at a·K + b.
    search: Vec<Search>,
    /// Scratch of a search: the cells it reads ((2R + 1)³ for the widest R), kept so that a
    /// rebuild does not fill ~5 kB of stack first (a stack array of 7³ ran at 0.95 ± 0.01–0.02
    /// of this, σ1/σ2 = 2 and 3 at φ = 0.45, N = 3.2 × 10⁴, in-process A/B).
    cells: std::cell::RefCell<Vec<Reach>>,
}

/// Anchors per cell a size class's slot grid aims at where cells a reach wide would hold
/// fewer: equal spheres at φ = 0.45 hold ~2 in cells a reach wide, and a search reads a line a
/// cell however many it holds. Cells a reach wide (~1 each at σ1/σ2 = 2, φ = 0.45) ran at
/// 0.96 of the speed with 23–26 B per particle more (N = 3.2 × 10⁴ and 10⁶, in-process
/// alternation, docs/PERFORMANCE.md, forty-ninth session).
const CLASS_OCCUPANCY: f64 = 2.0;

impl ClassSlots {
    /// The grids for the anchors at `pos(i)` of species `species`, species widened diameters
    /// `widened` and squared reaches `reach2` (row-major over the species); None where a
    /// grid would hold fewer than 3 cells per edge, or fewer than a search of it reads
    /// (2R + 1), or a search would reach more than `MAX_CELLS_OUT` cells along an axis.
    fn new(
        l: f64,
        species: &[u16],
        widened: &[f64],
        reach2: &[f64],
        pos: impl Fn(usize) -> Vec3,
        periodic_z: bool,
    ) -> Option<Self> {
        let s = widened.len();
        let (sizes, class) = size_classes(widened)?;
        let k = sizes.len();
        let mut members = vec![0usize; k];
        for &sp in species {
            members[class[sp as usize] as usize] += 1;
        }
        // The reach between classes: the widest of their species' pairs.
        let mut reach = vec![0.0f64; k * k];
        for a in 0..s {
            for b in 0..s {
                let (ca, cb) = (class[a] as usize, class[b] as usize);
                reach[ca * k + cb] = reach[ca * k + cb].max(reach2[a * s + b].sqrt());
            }
        }
        let mut grids = Vec::with_capacity(k);
        for b in 0..k {
            let own = (0..=b).map(|a| reach[a * k + b]).fold(0.0, f64::max);
            // Cells at least `own` wide (no cap from the members here: `few` is the cap).
            let fine = SlotGrid::cells_per_edge(l, own, usize::MAX / 4)?;
            let few = ((members[b] as f64 / CLASS_OCCUPANCY).cbrt().floor() as i32).max(3);
            grids.push(SlotGrid::empty(l, fine.min(few), own, periodic_z));
        }
        let mut search = Vec::with_capacity(k * k);
        for a in 0..k {
            for (b, g) in grids.iter().enumerate() {
                let r = reach[a * k + b];
                let margin = g.margin(r);
                let cells = ((r + 2.0 * margin) / g.width).ceil() as i32;
                if cells > MAX_CELLS_OUT || g.nc < 2 * cells + 1 {
                    return None;
                }
                search.push(Search {
                    r: cells,
                    r2: ((r + margin) * (r + margin)) as f32,
                    skip2: (r + 2.0 * margin) * (r + 2.0 * margin),
                });
            }
        }
        let widest = search.iter().map(|q| q.r as usize).max().unwrap_or(1);
        let cells = std::cell::RefCell::new(vec![Reach::default(); (2 * widest + 1).pow(3)]);
        let mut c = ClassSlots {
            grids,
            class,
            k,
            search,
            cells,
        };
        for (i, &sp) in species.iter().enumerate() {
            c.grid_mut(sp).insert(i, pos(i));
        }
        Some(c)
    }

    fn grid_mut(&mut self, sp: u16) -> &mut SlotGrid {
        &mut self.grids[self.class[sp as usize] as usize]
    }

    /// Every anchor within reach of x for a particle of species `sp` (and perhaps a few just
    /// outside), in `out`.
    fn near<'a>(&self, sp: u16, x: Vec3, out: &'a mut Vec<u32>) -> &'a [u32] {
        let a = self.class[sp as usize] as usize;
        let searches = &self.search[a * self.k..(a + 1) * self.k];
        let room: usize = self.grids.iter().zip(searches).map(|(g, q)| q.room(g)).sum();
        if out.len() < room {
            out.resize(room, 0);
        }
        let mut cells = self.cells.borrow_mut();
        let mut m = 0;
        for (g, q) in self.grids.iter().zip(searches) {
            m = g.near_within(x, q, &mut cells, out, m);
        }
        &out[..m]
    }

    /// Ask for the lines of the cells a search around x of species `sp` reads.
    fn prefetch_near<const AHEAD: bool>(&self, sp: u16, x: Vec3) {
        let a = self.class[sp as usize] as usize;
        let mut cells = self.cells.borrow_mut();
        for (g, q) in self.grids.iter().zip(&self.search[a * self.k..(a + 1) * self.k]) {
            let m = g.reachable_within(x, q.r, q.skip2, &mut cells);
            for c in &cells[..m] {
                prefetch_to::<AHEAD, _>(&g.line[c.cell as usize]);
            }
        }
    }

    fn memory_bytes(&self) -> usize {
        self.grids.iter().map(SlotGrid::memory_bytes).sum()
    }
}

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

/// A cell a search reads, and its origin's displacement from the query (`SlotGrid::reachable`).
#[derive(Clone, Copy, Debug, Default)]
struct Reach {
    cell: u32,
    base: [f32; 3],
}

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
    /// (reach + 2 margins)²: cells whose nearest point is this far from a query are not read
    /// (`reachable`).
    skip2: f64,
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
    /// Cells per edge for n anchors (None: fewer than 3 fit): cells at least the reach and a
    /// margin wide, and at most ~2 cells per particle (memory). (The 64 ε L term is not
    /// needed by the fixed-point positions; it keeps the cells of the grid of two lines a cell
    /// before it in boxes over 26 reaches wide, where it is the larger.)
    fn cells_per_edge(l: f64, reach: f64, n: usize) -> Option<i32> {
        let r = reach + (2e-4 * reach).max(64.0 * f32::EPSILON as f64 * l);
        cells_per_edge(l, r, n, 2)
    }

    /// The grid of n anchors at `pos(i)`.
    fn new(l: f64, reach: f64, n: usize, pos: impl Fn(usize) -> Vec3, periodic_z: bool) -> Option<Self> {
        let nc = Self::cells_per_edge(l, reach, n)?;
        let mut g = Self::empty(l, nc, reach, periodic_z);
        debug_assert!(reach + g.margin(reach) <= g.width);
        for i in 0..n {
            g.insert(i, pos(i));
        }
        Some(g)
    }

    /// An empty grid of nc³ cells whose own search (`near`) is for anchors within `reach`.
    fn empty(l: f64, nc: i32, reach: f64, periodic_z: bool) -> Self {
        let width = l / nc as f64;
        let cells = (nc as usize).pow(3);
        let mut g = SlotGrid {
            nc,
            width,
            step: width / STEPS,
            periodic_z,
            reach2: 0.0,
            skip2: 0.0,
            line: vec![Line::EMPTY; cells],
            spill: Vec::new(),
            free: Vec::new(),
            max_lines: 1,
        };
        let margin = g.margin(reach);
        g.reach2 = ((reach + margin) * (reach + margin)) as f32;
        g.skip2 = (reach + 2.0 * margin) * (reach + 2.0 * margin);
        g
    }

    /// The margin of a search for anchors within `reach`. A slot's position is off by about
    /// half a step per axis (the centre of its step), so a distance by √3/2 steps; the
    /// single-precision arithmetic adds a few 10⁻⁷ of the cell width. A margin of 8 steps
    /// (1.2 × 10⁻⁴ w) and at least 10⁻⁴ of the reach covers both several times over, and
    /// leaves the cells at least reach + margin wide (w ≥ reach·(1 + 2 × 10⁻⁴) in
    /// `cells_per_edge`).
    fn margin(&self, reach: f64) -> f64 {
        (1e-4 * reach).max(8.0 * self.step)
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

    /// Ask for the lines of the cells around x that a search reads (`reachable`).
    #[inline]
    fn prefetch_near<const AHEAD: bool>(&self, x: Vec3) {
        let mut cells = [Reach::default(); 27];
        let m = self.reachable(x, &mut cells);
        for c in &cells[..m] {
            prefetch_to::<AHEAD, _>(&self.line[c.cell as usize]);
        }
    }

    /// The cells of the 27 around x's that can hold an anchor within reach, written to `out`
    /// in the order z, y, x (the same order as before they were picked) with the displacement
    /// from x of each one's origin, plus half a step, in the image next to x (what `Line::hits`
    /// adds to a slot's position); returns how many. A cell is left out when its nearest point
    /// is at least reach + 2 margins from x: every anchor in it is then at least that far, and
    /// its fixed-point distance (off by less than a margin) fails the test of `hits` anyway, so
    /// the search finds exactly the anchors it found in all 27. With cells a reach wide that
    /// leaves out ~7 of the 27 (a corner cell is reachable from π/6 of the cell's points, an
    /// edge cell from π/4). No branch per cell: a cell is always written, and the count
    /// advances only for those kept. Between walls, the layers past them are left out.
    #[inline]
    fn reachable(&self, x: Vec3, out: &mut [Reach; 27]) -> usize {
        let nc = self.nc;
        let (w, half) = (self.width, 0.5 * self.step);
        let u = [self.coord(x[0]), self.coord(x[1]), self.coord(x[2])];
        // Per axis, for the offsets −1, 0, +1: the wrapped coordinate, the base, and the
        // squared gap from x to the cell's near face (0 for x's own layer).
        let per_axis = |a: usize| {
            let lo = (x[a] - u[a] as f64 * w).max(0.0);
            let hi = ((u[a] + 1) as f64 * w - x[a]).max(0.0);
            [(-1, lo), (0, 0.0), (1, hi)].map(|(d, gap): (i32, f64)| {
                let c = u[a] + d;
                // The image's origin is c·w whichever side c wrapped to (nc·w = L).
                let base = (c as f64 * w + half - x[a]) as f32;
                (c.rem_euclid(nc) as usize, base, gap * gap)
            })
        };
        let (xs, ys, zs) = (per_axis(0), per_axis(1), per_axis(2));
        let ncu = nc as usize;
        let mut m = 0;
        for (dz, &(wz, bz, gz)) in zs.iter().enumerate() {
            let inside = self.periodic_z || (0..nc).contains(&(u[2] + dz as i32 - 1));
            for &(wy, by, gy) in &ys {
                let row = (wz * ncu + wy) * ncu;
                for &(wx, bx, gx) in &xs {
                    out[m] = Reach {
                        cell: (row + wx) as u32,
                        base: [bx, by, bz],
                    };
                    m += (inside & (gx + gy + gz < self.skip2)) as usize;
                }
            }
        }
        m
    }

    /// `reachable` for a search whose reach (two margins included, `skip2` its square) may
    /// span up to r cells: the cells of the (2r + 1)³ around x's whose nearest point is closer
    /// than that, with the displacement of each one's origin as there; `out` must hold
    /// (2r + 1)³ and the grid at least 2r + 1 cells per edge (`ClassSlots::new`).
    fn reachable_within(&self, x: Vec3, r: i32, skip2: f64, out: &mut [Reach]) -> usize {
        let nc = self.nc;
        let (w, half) = (self.width, 0.5 * self.step);
        let u = [self.coord(x[0]), self.coord(x[1]), self.coord(x[2])];
        let side = (2 * r + 1) as usize;
        debug_assert!(side <= 2 * MAX_CELLS_OUT as usize + 1 && nc > 2 * r);
        // Per axis, for the offsets −r..=r: the wrapped coordinate, the base, and the squared
        // gap from x to the cell's near face.
        let mut axes = [[(0usize, 0f32, 0f64); 2 * MAX_CELLS_OUT as usize + 1]; 3];
        for (a, axis) in axes.iter_mut().enumerate() {
            let lo = (x[a] - u[a] as f64 * w).max(0.0);
            let hi = ((u[a] + 1) as f64 * w - x[a]).max(0.0);
            for (k, e) in axis[..side].iter_mut().enumerate() {
                let d = k as i32 - r;
                let gap = match d {
                    0 => 0.0,
                    d if d < 0 => lo + (-d - 1) as f64 * w,
                    d => hi + (d - 1) as f64 * w,
                };
                let c = u[a] + d;
                *e = (
                    c.rem_euclid(nc) as usize,
                    (c as f64 * w + half - x[a]) as f32,
                    gap * gap,
                );
            }
        }
        let ncu = nc as usize;
        let mut m = 0;
        // Whole layers and rows out of reach are passed over, not written and tested cell by
        // cell (up to 7 cells a row; 1.006–1.016 for σ1/σ2 = 2 at φ = 0.3–0.45, fiftieth
        // session); within a row the test is branch-free.
        for (dz, &(wz, bz, gz)) in axes[2][..side].iter().enumerate() {
            let inside = self.periodic_z || (0..nc).contains(&(u[2] + dz as i32 - r));
            if !inside || gz >= skip2 {
                continue;
            }
            for &(wy, by, gy) in &axes[1][..side] {
                let gyz = gy + gz;
                if gyz >= skip2 {
                    continue;
                }
                let row = (wz * ncu + wy) * ncu;
                for &(wx, bx, gx) in &axes[0][..side] {
                    out[m] = Reach {
                        cell: (row + wx) as u32,
                        base: [bx, by, bz],
                    };
                    m += (gx + gyz < skip2) as usize;
                }
            }
        }
        m
    }

    /// Append to `out` from position m the anchors within the reach of `search` from x (and
    /// perhaps a few just outside); returns the new m. `out` must hold m plus
    /// `search.room(self)` entries.
    #[inline]
    fn near_within(&self, x: Vec3, search: &Search, cells: &mut [Reach], out: &mut [u32], m: usize) -> usize {
        let kept = self.reachable_within(x, search.r, search.skip2, cells);
        self.hits_in(&cells[..kept], search.r2, out, m)
    }

    /// Append to `out` from position m the anchors of the chains of `cells` whose squared
    /// distance from the query is below r2 (`Line::hits`); returns the new m.
    #[inline(always)]
    fn hits_in(&self, cells: &[Reach], r2: f32, out: &mut [u32], mut m: usize) -> usize {
        let q = self.step as f32;
        for c in cells {
            let mut ln = &self.line[c.cell as usize];
            loop {
                m = ln.hits(c.base, q, r2, out, m);
                if ln.next() == 0 {
                    break;
                }
                ln = &self.spill[ln.next() - self.line.len()];
            }
        }
        m
    }

    /// Every anchor within reach of `x` (and perhaps a few just outside), collected in `out`.
    #[inline]
    fn near<'a>(&self, x: Vec3, out: &'a mut Vec<u32>) -> &'a [u32] {
        // Room for every slot of the 27 cells, and for the last line's full-width store.
        let room = 27 * self.max_lines * SLOTS + 8;
        if out.len() < room {
            out.resize(room, 0);
        }
        let mut cells = [Reach::default(); 27];
        let kept = self.reachable(x, &mut cells);
        let m = self.hits_in(&cells[..kept], self.reach2, out, 0);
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
    fn check(nl: &ShellLists, reach: f64) {
        check_pairs(nl, |_, _| reach)
    }

    /// `check` with the reach of each pair (i, j).
    fn check_pairs(nl: &ShellLists, reach_of: impl Fn(usize, usize) -> f64) {
        let n = nl.head.len();
        check_heads(nl);
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    continue;
                }
                let (xi, xj) = (nl.head[i].anchor(), nl.head[j].anchor());
                let mut d = sub(xj, xi);
                // The nearest image along the periodic axes (none along z between walls).
                for (dk, s) in d.iter_mut().zip(nl.image(xi, xj)) {
                    *dk += s;
                }
                let r = dot(d, d).sqrt();
                let reach = reach_of(i, j);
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

    /// The heads' and spill rows' bookkeeping: a list longer than `IN_HEAD` names a spill row
    /// no other list names and that is not free, every row is either named or free, no list
    /// holds its own particle or one twice, and the room past a list's end holds its own.
    fn check_heads(nl: &ShellLists) {
        let rows = nl.spill.data.len() / nl.spill.stride;
        let mut owner = vec![usize::MAX; rows];
        for (i, h) in nl.head.iter().enumerate() {
            let list = nl.of(i);
            assert_eq!(list.len(), h.len as usize);
            let mut sorted = list.to_vec();
            sorted.sort_unstable();
            sorted.dedup();
            assert_eq!(sorted.len(), list.len(), "particle {i}'s list holds one twice");
            assert!(!list.contains(&(i as u32)), "particle {i} lists itself");
            let (room, n) = nl.of_padded(i);
            assert!(
                room[n..].iter().all(|&k| k == i as u32),
                "particle {i}'s room past its list holds others: {:?}",
                &room[n..]
            );
            if list.len() > IN_HEAD {
                let r = h.first[0] as usize;
                assert_eq!(owner[r], usize::MAX, "spill row {r} named by {} and {i}", owner[r]);
                owner[r] = i;
            }
        }
        for &r in &nl.spill.free {
            assert_eq!(owner[r as usize], usize::MAX, "free spill row {r} is in use");
            owner[r as usize] = usize::MAX - 1;
        }
        assert!(
            owner.iter().all(|&o| o != usize::MAX),
            "a spill row is neither used nor free"
        );
    }

    /// The slot grid's bookkeeping: every anchor once, in its own cell's chain, at the
    /// fixed-point place of its position; every line of a chain full but the last, no
    /// overflow line empty; every line either in a chain or free, none in both. Only the
    /// anchors of the particles `own` holds are in the grid.
    fn check_grid(g: &SlotGrid, anchors: &[Vec3], own: impl Fn(usize) -> bool) {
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
                    let x = anchors[i];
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
        assert!(
            seen.iter().enumerate().all(|(i, &k)| k == own(i) as u32),
            "every anchor of the grid once, no other"
        );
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
        let mut nl = ShellLists::new(l, vec![0; n], &[1.0], &[1.0], shell, |i| pos[i], true).expect("lists");
        let reach = 1.0 + 2.0 * shell;
        check(&nl, reach);
        assert!(nl.spill.stride > CHUNK, "the spill rows must have grown");
        let longest = (0..n).map(|i| nl.of(i).len()).max().unwrap();
        assert!(
            longest > 2 * CHUNK,
            "a list must fill more than the first rows: {longest}"
        );
        let anchors = |nl: &ShellLists| nl.head.iter().map(Head::anchor).collect::<Vec<_>>();
        let AnchorIndex::Slots(g) = &nl.index else {
            panic!("equal spheres use the slot grid")
        };
        check_grid(g, &anchors(&nl), |_| true);
        assert!(g.max_lines > 2, "the crowded cell must chain lines: {}", g.max_lines);
        // Move anchors about (across the periodic boundary too) and rebuild: the corner
        // empties and the bottom layer of cells fills (~6 anchors a cell), so lines leave
        // chains and join others.
        for _ in 0..2000 {
            let i = rng.gen_range(0..n);
            let x = [rng.gen::<f64>() * l, rng.gen::<f64>() * l, rng.gen::<f64>() * 0.5];
            nl.rebuild(i, x);
            assert_eq!(nl.head[i].x, x.map(|c| c as f32), "the anchor is x in single precision");
            for &j in nl.added() {
                assert!(nl.of(i).contains(&j));
            }
        }
        check(&nl, reach);
        assert!(
            !nl.spill.free.is_empty(),
            "lists that shrank gave their spill rows back"
        );
        // New numbers (a random order): each list is its old one under the new numbers, in
        // the same order, and the rooms and spill rows follow their owners.
        let (order, inv) = random_order(&mut rng, n);
        let before = nl.clone();
        nl.renumber(&order, &inv);
        for (k, &o) in order.iter().enumerate() {
            let want: Vec<u32> = before.of(o as usize).iter().map(|&j| inv[j as usize]).collect();
            assert_eq!(nl.of(k), &want[..], "particle {k}'s list after renumbering");
            assert_eq!(nl.head[k].x, before.head[o as usize].x);
        }
        check(&nl, reach);
        let AnchorIndex::Slots(g) = &nl.index else {
            unreachable!()
        };
        check_grid(g, &anchors(&nl), |_| true);
    }

    /// A random order of n particles (a Fisher–Yates shuffle) and its inverse, for `renumber`.
    fn random_order(rng: &mut impl Rng, n: usize) -> (Vec<u32>, Vec<u32>) {
        let mut order: Vec<u32> = (0..n as u32).collect();
        for k in (1..n).rev() {
            order.swap(k, rng.gen_range(0..=k));
        }
        let mut inv = vec![0u32; n];
        for (k, &o) in order.iter().enumerate() {
            inv[o as usize] = k as u32;
        }
        (order, inv)
    }

    /// Three sizes (1, 2, 3.5), shell 0.2 (δ = 0.2 for all): reaches per particle pair, and
    /// the lists of n particles at `pos`.
    fn three_sizes(l: f64, pos: &[Vec3], periodic_z: bool) -> (ShellLists, impl Fn(usize, usize) -> f64) {
        let d = [1.0, 2.0, 3.5];
        let shell = 0.2;
        let sigma: Vec<f64> = (0..9).map(|k| 0.5 * (d[k / 3] + d[k % 3])).collect();
        let species: Vec<u16> = (0..pos.len()).map(|i| [0, 0, 0, 0, 1, 1, 2][i % 7]).collect();
        let nl = ShellLists::new(l, species.clone(), &d, &sigma, shell, |i| pos[i], periodic_z).expect("lists");
        let reach = move |i: usize, j: usize| {
            let (a, b) = (species[i] as usize, species[j] as usize);
            0.5 * (d[a] + d[b]) + 2.0 * shell
        };
        (nl, reach)
    }

    #[test]
    fn lists_of_three_sizes_hold_exactly_the_pairs_within_reach_through_rebuilds() {
        // The class slot grids (a grid per size, searched 1 to 3 cells out along each axis):
        // the lists must hold every pair within its reach and none beyond the margin, after
        // the build, after rebuilds that move anchors across the box and crowd them into a
        // layer (cells chain lines), and after renumbering; each grid holds its own class's
        // anchors once each, in their cells. Periodic and between walls.
        for periodic_z in [true, false] {
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(13);
            let (l, n) = (16.0, 2000);
            let pos: Vec<Vec3> = (0..n).map(|_| [0; 3].map(|_: u8| rng.gen::<f64>() * l)).collect();
            let (mut nl, reach) = three_sizes(l, &pos, periodic_z);
            let AnchorIndex::Classes(c) = &nl.index else {
                panic!("several sizes use the class slot grids here")
            };
            assert_eq!(c.grids.len(), 3);
            let widest = c.search.iter().map(|q| q.r).max().unwrap();
            assert!(
                widest > 1,
                "a large sphere's search of the small spheres' grid must reach beyond 27 cells"
            );
            check_pairs(&nl, &reach);
            for _ in 0..3000 {
                let i = rng.gen_range(0..n);
                let x = [rng.gen::<f64>() * l, rng.gen::<f64>() * l, rng.gen::<f64>() * 2.0];
                nl.rebuild(i, x);
            }
            check_pairs(&nl, &reach);
            let (order, inv) = random_order(&mut rng, n);
            nl.renumber(&order, &inv);
            let renumbered = |i: usize, j: usize| reach(order[i] as usize, order[j] as usize);
            check_pairs(&nl, renumbered);
            let anchors: Vec<Vec3> = nl.head.iter().map(Head::anchor).collect();
            let AnchorIndex::Classes(c) = &nl.index else {
                unreachable!()
            };
            assert!(
                c.grids.iter().any(|g| g.max_lines > 1),
                "the crowded layer must chain lines"
            );
            for (b, g) in c.grids.iter().enumerate() {
                check_grid(g, &anchors, |i| c.class[nl.species[i] as usize] as usize == b);
            }
        }
    }

    #[test]
    fn class_slot_grids_find_what_the_cell_grids_find() {
        // The two indexes of several sizes over the same anchors: every anchor the cell grids'
        // exact test finds within reach, the class slot grids must find (they may find a few
        // more within the margin, never one beyond reach·(1 + 10⁻³)).
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(17);
        let (l, n) = (16.0, 2000);
        let pos: Vec<Vec3> = (0..n).map(|_| [0; 3].map(|_: u8| rng.gen::<f64>() * l)).collect();
        let (nl, reach) = three_sizes(l, &pos, true);
        let widened: Vec<f64> = nl.species.iter().map(|&sp| [1.4, 2.4, 3.9][sp as usize]).collect();
        let cells = AnchorIndex::Cells(CellList::new(l, &widened, |i| nl.head[i].anchor(), true).expect("grids"));
        let (mut near, mut found) = (Vec::new(), 0);
        for i in 0..n {
            let x = nl.head[i].anchor();
            let mut want = Vec::new();
            let mut got = Vec::new();
            let args = (&nl.head, &nl.species, &nl.reach2[..], nl.s, l);
            cells.for_each_within(i, x, args.0, args.1, args.2, args.3, args.4, &mut near, |j| {
                want.push(j)
            });
            nl.index
                .for_each_within(i, x, args.0, args.1, args.2, args.3, args.4, &mut near, |j| got.push(j));
            for j in &want {
                assert!(got.contains(j), "particle {i}: {j} is within reach but not found");
            }
            for &j in got.iter().filter(|j| !want.contains(j)) {
                let mut d = sub(nl.head[j].anchor(), x);
                for dk in &mut d {
                    *dk += image_shift(*dk, l);
                }
                assert!(
                    dot(d, d).sqrt() < reach(i, j) * 1.001,
                    "particle {i}: {j} found beyond reach"
                );
            }
            found += want.len();
        }
        assert!(found > 5 * n, "the anchors must have neighbours to find: {found}");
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
        let mut g = SlotGrid::new(l, reach, pos.len(), |i| pos[i], true).expect("grid");
        let cells = (g.nc as usize).pow(3);
        assert_eq!((g.line.len(), g.spill.len(), g.max_lines), (cells, 2, 3));
        // Overflow leaves the cells' own lines where they were (a first version kept both in
        // one array, whose growth doubled the grid's memory).
        assert_eq!(g.line.capacity(), cells);
        check_grid(&g, &pos, |_| true);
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
        check_grid(&g, &pos, |_| true);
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
    fn a_search_reads_exactly_the_cells_within_reach_and_two_margins() {
        // For query points all over the box (by its faces and corners too, periodic and
        // between walls), a cell of the 27 around the query's must be read if and only if its
        // nearest point, in the image next to the query, is closer than reach + 2 margins
        // (the distance from a point to a box, in double precision: the oracle). For queries
        // uniform in the box, the mean number read must be the expectation for that limit t
        // (in cell widths, t ≤ 1): the own cell, a face cell with probability t, an edge cell
        // π t²/4, a corner cell π t³/6, within 4 standard errors.
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(11);
        let (l, reach) = (10.0, 1.3);
        let pos: Vec<Vec3> = (0..50).map(|_| [0; 3].map(|_: u8| rng.gen::<f64>() * l)).collect();
        let mut uniform = Vec::new();
        let g = SlotGrid::new(l, reach, pos.len(), |i| pos[i], true).expect("grid");
        let t = g.skip2.sqrt() / g.width;
        assert!(
            t < 1.0,
            "the test's expectation needs cells wider than the limit: t = {t}"
        );
        for periodic_z in [true, false] {
            let g = SlotGrid::new(l, reach, pos.len(), |i| pos[i], periodic_z).expect("grid");
            let (nc, w) = (g.nc, g.width);
            let limit = g.skip2.sqrt();
            for trial in 0..4000 {
                let x = [0; 3].map(|_: u8| match trial % 4 {
                    0 => rng.gen::<f64>() * 0.01,
                    1 => l - rng.gen::<f64>() * 0.01,
                    _ => rng.gen::<f64>() * l,
                });
                let mut cells = [Reach::default(); 27];
                let m = g.reachable(x, &mut cells);
                let mut got: Vec<u32> = cells[..m].iter().map(|c| c.cell).collect();
                let u = [0, 1, 2].map(|a| g.coord(x[a]));
                let (mut want, mut ties) = (Vec::new(), Vec::new());
                for dz in -1..=1 {
                    if !periodic_z && !(0..nc).contains(&(u[2] + dz)) {
                        continue;
                    }
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            let c = [u[0] + dx, u[1] + dy, u[2] + dz];
                            // Distance from x to the cell [c·w, (c + 1)·w) per axis, unwrapped.
                            let gap = [0, 1, 2].map(|a| {
                                let (lo, hi) = (c[a] as f64 * w, (c[a] + 1) as f64 * w);
                                (lo - x[a]).max(x[a] - hi).max(0.0)
                            });
                            let d = (gap[0] * gap[0] + gap[1] * gap[1] + gap[2] * gap[2]).sqrt();
                            let cell = g.cell(c.map(|k| k.rem_euclid(nc))) as u32;
                            // A distance within 10⁻¹² of the limit may go either way.
                            if (d - limit).abs() < 1e-12 {
                                ties.push(cell);
                            } else if d < limit {
                                want.push(cell);
                            }
                        }
                    }
                }
                got.retain(|c| !ties.contains(c));
                got.sort_unstable();
                want.sort_unstable();
                assert_eq!(got, want, "x = {x:?}, periodic_z {periodic_z}");
                if periodic_z && trial % 4 >= 2 {
                    uniform.push(m as f64);
                }
            }
        }
        let pi = std::f64::consts::PI;
        let expected = 1.0 + 6.0 * t + 12.0 * pi * t * t / 4.0 + 8.0 * pi * t * t * t / 6.0;
        let k = uniform.len() as f64;
        let mean = uniform.iter().sum::<f64>() / k;
        let var = uniform.iter().map(|m| (m - mean) * (m - mean)).sum::<f64>() / (k - 1.0);
        let se = (var / k).sqrt();
        assert!(
            (mean - expected).abs() < 4.0 * se,
            "cells read {mean} ± {se}, expected {expected} (t = {t})"
        );
    }

    #[test]
    fn exit_time_is_where_the_particle_reaches_the_shell() {
        let l = 10.0;
        let pos = [[0.125, 5.0, 5.0], [3.0; 3], [7.0; 3]];
        let nl = ShellLists::new(l, vec![0; 3], &[1.0], &[1.0], 0.2, |i| pos[i], true).expect("lists");
        // Anchor at x = 0.125 by the boundary (a single-precision number, as anchors are);
        // moving −x at speed 2 from x = 0.075: the shell of radius 0.2 is left at x = −0.075
        // (wrapped: 9.925), after 0.075.
        let t = nl.exit_time(0, [0.075, 5.0, 5.0], [-2.0, 0.0, 0.0], 1.0);
        assert!((t - 1.075).abs() < 1e-12, "{t}");
    }
}
