//! Spatial structures that limit the partners a particle's prediction looks at.
//!
//! * `Space::Cells`: cell grids, one per pair of size classes (the distinct diameters
//!   d_1 < d_2 < …). The grid of classes (a, b) has cells at least σ_ab = (d_a + d_b)/2 wide and
//!   holds the particles of both classes, one list per class in each cell; a particle of class a
//!   finds its class-b partners in the 27 cells around it in that grid. A particle is therefore
//!   listed in K grids (one per partner class), knows its cell in each, and leaves cells of
//!   each as an event ("slot" b of a particle of class c is the grid of (c, b)). Every pair is
//!   found the same way from both sides, in the same grid: the argument of the one-grid cell list
//!   holds pair type by pair type. With equal sizes this is the plain 27-cell list; with
//!   σ1/σ2 = 4 the small spheres meet each other in cells of their own size and the big ones in
//!   cells 2.5 small diameters wide, instead of cells sized for two big spheres (a big sphere
//!   then scans ~80 small ones instead of ~330). With at least 3 cells per edge every searched
//!   cell is distinct, and the periodic image of a partner follows exactly from the cell
//!   coordinates.
//! * `Space::AllPairs`: every other particle, in each of its 27 nearest periodic images; the
//!   O(N²) brute-force reference, and the fallback for boxes too small for a grid.
//!
//! Cell coordinates are kept unwrapped between collisions (consistent with the unwrapped
//! position of a particle in flight) and reset from the wrapped position at each collision.
//! They are packed into 32 bits (10 per axis), which bounds a grid to 512 cells per edge and a
//! flight to 256 cells beyond the box; a particle about to fly further is re-referenced into
//! the box (its stored state moved to the present, which leaves its trajectory unchanged).

use super::particles::Vec3;

/// Which neighbour structure a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum NeighbourMethod {
    /// Cell grids below φ = 0.35, neighbour lists from there on (the faster of the two in
    /// `granmix bench`; docs/PERFORMANCE.md).
    Auto,
    /// Per-particle neighbour lists with a shell, rebuilt as events (see `shell_lists.rs`).
    Lists,
    /// Cell grids (fall back to all pairs if the box is too small for them).
    Cells,
    /// Brute force over all pairs: O(N) per prediction; for tests and tiny systems.
    AllPairs,
}

impl NeighbourMethod {
    /// Packing fraction from which `Auto` uses neighbour lists.
    pub const LISTS_FROM_PHI: f64 = 0.35;

    /// The concrete method for a system at packing fraction `phi`.
    pub fn resolve(self, phi: f64) -> NeighbourMethod {
        match self {
            NeighbourMethod::Auto if phi >= Self::LISTS_FROM_PHI - 1e-9 => NeighbourMethod::Lists,
            NeighbourMethod::Auto => NeighbourMethod::Cells,
            m => m,
        }
    }
}

/// Default relative shell width of the neighbour lists at packing fraction φ: 0.08/φ within
/// [0.1, 0.5] (best widths measured with `granmix bench --shell`: ≈ 0.15–0.2 at φ = 0.45,
/// ≈ 0.25 at φ = 0.35; wider shells mean fewer rebuilds but longer lists).
pub fn default_shell(phi: f64) -> f64 {
    (0.08 / phi).clamp(0.1, 0.5)
}

const NIL: u32 = u32::MAX;

/// Most cells per member of a grid, about: the cells of a grid are at least one contact
/// distance wide and made wider only where that would take more than this many cells per
/// member (below φ ≈ 0.1 for spheres of one size). Each cell costs 4 bytes of list head and
/// a bit of occupancy, so this bounds the heads to about 20 bytes per particle.
const CELLS_PER_MEMBER: usize = 5;

/// Cells per edge of a periodic grid whose cells must be at least `width` wide, with at most
/// about `per_member` cells per member: the cells are made a hair wider than `width`, so that
/// rounding in L/nc never makes one too narrow. None below 3 cells per edge (then the 27 cells
/// around a particle would not be distinct).
pub fn cells_per_edge(l: f64, width: f64, members: usize, per_member: usize) -> Option<i32> {
    let fine = (l / (width * (1.0 + 1e-9))).floor();
    let cap = ((per_member * members + 64) as f64).cbrt().floor();
    let nc = fine.min(cap);
    (nc >= 3.0).then_some(nc as i32)
}

/// The grid of one pair of size classes (a, b), a ≤ b: per cell, one list head per class
/// (one list when a = b).
#[derive(Clone, Debug)]
pub struct Grid {
    /// Cells per edge.
    pub nc: i32,
    /// Cell width L / nc.
    pub width: f64,
    /// The two classes (equal for a grid of one class).
    classes: [u8; 2],
    /// Lists per cell: 1 or 2.
    lists: usize,
    head: Vec<u32>,
    /// One bit per list head: set when the list is not empty (lets a scan find the occupied
    /// cells of its 27 without a branch per cell).
    occupied: Vec<u64>,
    /// The heads do not fit in the L2 cache: a scan asks for its occupied cells' heads
    /// together before walking them (at N = 10³ that costs more than it saves).
    prefetch_heads: bool,
    /// Per list: how many ranks of members after the first a scan asks for ahead (3 for lists
    /// holding a member per cell or more on average, else 1; none while the grid's members'
    /// records fit in a typical L3 cache, `DEEP_PREFETCH_ABOVE`).
    ranks: [u8; 2],
}

/// Grids of more members than this (their 64-byte records beyond 16 MiB) prefetch the later
/// members of their cells' lists too (`Grid::ranks`).
const DEEP_PREFETCH_ABOVE: usize = 1 << 18;

/// Arrays above this size are prefetched in scans and rebuilds (a typical L2 cache is
/// 0.25–2 MiB); below it the prefetches cost more than they save.
pub const PREFETCH_ABOVE: usize = 256 * 1024;

impl Grid {
    #[inline]
    pub fn cell_index(&self, u: [i32; 3]) -> usize {
        let nc = self.nc;
        let x = u[0].rem_euclid(nc) as usize;
        let y = u[1].rem_euclid(nc) as usize;
        let z = u[2].rem_euclid(nc) as usize;
        (z * nc as usize + y) * nc as usize + x
    }

    /// Cell coordinate of a wrapped position, clamped into the box.
    #[inline]
    pub fn coord_of(&self, p: Vec3) -> [i32; 3] {
        let mut u = [0; 3];
        for k in 0..3 {
            u[k] = ((p[k] / self.width).floor() as i32).clamp(0, self.nc - 1);
        }
        u
    }

    /// Which list of a cell holds class c.
    #[inline]
    fn list_of(&self, c: usize) -> usize {
        if c == self.classes[0] as usize {
            0
        } else {
            self.lists - 1
        }
    }
}

/// What a scan reads about a partner besides its record: 8 bytes, eight to a cache line.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(8))]
struct Link {
    /// Unwrapped cell coordinate, packed (`pack`).
    coord: u32,
    /// Next member of the cell's list.
    next: u32,
}

/// Bits per axis of a packed cell coordinate.
const COORD_BITS: u32 = 10;
const COORD_MASK: u32 = (1 << COORD_BITS) - 1;
/// Offset of the packed coordinates: the unwrapped coordinate of a particle in flight may run
/// from −256 to 767, a margin of at least 256 cells beyond the box on either side.
const COORD_OFFSET: i32 = 256;
/// Most cells per edge of a grid (beyond, the cells are made wider than the contact distance):
/// 512³ cells are 8 per particle for 1.7 × 10⁷ particles.
pub const MAX_CELLS_PER_EDGE: i32 = 512;

/// Whether an unwrapped cell coordinate fits a packed one; a particle in flight that would
/// leave this range is re-referenced into the box instead (`World::step`).
#[inline]
pub fn representable(u: [i32; 3]) -> bool {
    u.iter()
        .all(|&c| (-COORD_OFFSET..(1 << COORD_BITS) - COORD_OFFSET).contains(&c))
}

#[inline]
fn pack(u: [i32; 3]) -> u32 {
    debug_assert!(representable(u), "cell coordinate {u:?} out of range");
    let p = |c: i32| (c + COORD_OFFSET) as u32 & COORD_MASK;
    p(u[0]) | p(u[1]) << COORD_BITS | p(u[2]) << (2 * COORD_BITS)
}

#[inline]
fn unpack(c: u32) -> [i32; 3] {
    let q = |s: u32| ((c >> s) & COORD_MASK) as i32 - COORD_OFFSET;
    [q(0), q(COORD_BITS), q(2 * COORD_BITS)]
}

/// Pair-type cell grids with intrusive singly linked lists (O(1) insert; remove walks the short
/// list from its head).
#[derive(Clone, Debug)]
pub struct CellList {
    pub grids: Vec<Grid>,
    /// Number of size classes K.
    k: usize,
    /// Grid of the class pair (a, b) at a·K + b (symmetric).
    pair_grid: Vec<usize>,
    /// Class of each particle (empty with one class: every particle's is 0, and the byte per
    /// particle is better spent elsewhere).
    class: Vec<u8>,
    /// Cell coordinate and forward link of particle i in its slot b (the grid of its class
    /// with class b) at i·K + b: a scan reads both for every partner, in one cache line.
    link: Vec<Link>,
    /// False with walls in z: no images and no wrap-around along z.
    periodic_z: bool,
}

impl CellList {
    /// Grids for a box of edge `l` holding particles of the given diameters (additive contact
    /// distances); None if some grid cannot hold 3 cells per edge.
    pub fn new(l: f64, diameters: &[f64], positions: &[Vec3], periodic_z: bool) -> Option<Self> {
        let n = positions.len();
        let mut sizes: Vec<f64> = diameters.to_vec();
        sizes.sort_by(f64::total_cmp);
        sizes.dedup();
        if sizes.len() > u8::MAX as usize {
            return None;
        }
        let k = sizes.len();
        let class: Vec<u8> = diameters
            .iter()
            .map(|d| sizes.iter().position(|s| s == d).expect("size") as u8)
            .collect();
        let mut per_class = vec![0usize; k];
        for &c in &class {
            per_class[c as usize] += 1;
        }
        let mut grids = Vec::new();
        let mut pair_grid = vec![0; k * k];
        for a in 0..k {
            for b in a..k {
                let sigma = 0.5 * (sizes[a] + sizes[b]);
                let members = if a == b {
                    per_class[a]
                } else {
                    per_class[a] + per_class[b]
                };
                // At most ~5 cells per member (memory: 20 bytes of heads per particle; this
                // widens the cells only below φ ≈ 0.1).
                let nc = cells_per_edge(l, sigma, members, CELLS_PER_MEMBER)?.min(MAX_CELLS_PER_EDGE);
                let lists = if a == b { 1 } else { 2 };
                pair_grid[a * k + b] = grids.len();
                pair_grid[b * k + a] = grids.len();
                grids.push(Grid {
                    nc,
                    width: l / nc as f64,
                    classes: [a as u8, b as u8],
                    lists,
                    head: vec![NIL; (nc as usize).pow(3) * lists],
                    occupied: vec![0; ((nc as usize).pow(3) * lists).div_ceil(64)],
                    prefetch_heads: 4 * (nc as usize).pow(3) * lists > PREFETCH_ABOVE,
                    ranks: [a, b].map(|c| match per_class[c] {
                        _ if members < DEEP_PREFETCH_ABOVE => 0,
                        m if m >= (nc as usize).pow(3) => 3,
                        _ => 1,
                    }),
                });
            }
        }
        // With one class every particle's is 0: no array.
        let class = if k == 1 { Vec::new() } else { class };
        let mut c = CellList {
            grids,
            k,
            pair_grid,
            class,
            link: vec![
                Link {
                    coord: pack([0; 3]),
                    next: NIL
                };
                n * k
            ],
            periodic_z,
        };
        for (i, p) in positions.iter().enumerate() {
            for b in 0..k {
                c.link[i * k + b].coord = pack(c.grid(i, b).coord_of(*p));
                c.insert(i, b);
            }
        }
        Some(c)
    }

    pub fn memory_bytes(&self) -> usize {
        self.grids
            .iter()
            .map(|g| 4 * g.head.len() + 8 * g.occupied.len())
            .sum::<usize>()
            + std::mem::size_of::<Link>() * self.link.len()
            + self.class.len()
    }

    /// The size class of particle i.
    #[inline(always)]
    fn class_of(&self, i: usize) -> usize {
        if self.k == 1 {
            0
        } else {
            self.class[i] as usize
        }
    }

    /// The slots of particle i: one per partner class.
    #[inline]
    pub fn grids_of(&self, _i: usize) -> std::ops::Range<usize> {
        0..self.k
    }

    /// The grid of particle i's slot b.
    #[inline]
    pub fn grid(&self, i: usize, b: usize) -> &Grid {
        &self.grids[self.pair_grid[self.class_of(i) * self.k + b]]
    }

    /// Give the particles new numbers: particle `order[k]` becomes k (`inv` the inverse).
    /// Every list keeps its members in the same order.
    pub fn renumber(&mut self, order: &[u32], inv: &[u32]) {
        use super::ordering::permuted;
        let map = |v: u32| if v == NIL { NIL } else { inv[v as usize] };
        if self.k > 1 {
            self.class = permuted(&self.class, order, 1);
        }
        self.link = permuted(&self.link, order, self.k)
            .into_iter()
            .map(|l| Link { next: map(l.next), ..l })
            .collect();
        for g in &mut self.grids {
            for h in &mut g.head {
                *h = map(*h);
            }
        }
    }

    /// Ask for particle i's cell coordinates and list links, and its size class, ahead of use.
    #[inline(always)]
    pub fn prefetch(&self, i: usize) {
        super::particles::prefetch(&self.link[i * self.k]);
        if self.k > 1 {
            super::particles::prefetch(&self.class[i]);
        }
    }

    /// Ask for the list heads and occupancy bits of the cells a scan of slot b would visit:
    /// offsets `range` around the coordinate `u` (each row of cells along x is contiguous, so
    /// its two ends cover it). Addresses only: nothing is read.
    #[inline]
    fn prefetch_cells(&self, i: usize, b: usize, u: [i32; 3], range: [[i32; 2]; 3]) {
        let grid = self.grid(i, b);
        let lists = grid.lists;
        for dz in range[2][0]..=range[2][1] {
            for dy in range[1][0]..=range[1][1] {
                for dx in [range[0][0], range[0][1]] {
                    let c = grid.cell_index([u[0] + dx, u[1] + dy, u[2] + dz]) * lists;
                    super::particles::prefetch(&grid.head[c]);
                    super::particles::prefetch(&grid.occupied[c >> 6]);
                }
            }
        }
    }

    /// Ask ahead for what particle i's crossing of slot b's grid along `axis` will read: its
    /// old and new cells' heads and the new layer of cells its scan visits.
    #[inline]
    pub fn prefetch_crossing(&self, i: usize, b: usize, axis: usize, up: bool) {
        let u = self.coord(i, b);
        let d = if up { 1 } else { -1 };
        // The old and the new cell (ranges run low to high).
        let mut r = [[0, 0]; 3];
        r[axis] = if up { [0, 1] } else { [-1, 0] };
        self.prefetch_cells(i, b, u, r);
        let mut layer = [[-1, 1]; 3];
        layer[axis] = [2 * d, 2 * d];
        self.prefetch_cells(i, b, u, layer);
    }

    /// Ask ahead for what a full scan of particle i reads first: the heads and occupancy bits
    /// of the 27 cells around it in every slot.
    #[inline]
    pub fn prefetch_around(&self, i: usize) {
        for b in self.grids_of(i) {
            self.prefetch_cells(i, b, self.coord(i, b), [[-1, 1]; 3]);
        }
    }

    /// Coordinate of particle i in slot b.
    #[inline]
    pub fn coord(&self, i: usize, b: usize) -> [i32; 3] {
        unpack(self.link[i * self.k + b].coord)
    }

    #[inline]
    fn slot(&self, i: usize, b: usize) -> usize {
        let grid = self.grid(i, b);
        grid.cell_index(self.coord(i, b)) * grid.lists + grid.list_of(self.class_of(i))
    }

    fn insert(&mut self, i: usize, b: usize) {
        let s = self.slot(i, b);
        let g = self.pair_grid[self.class_of(i) * self.k + b];
        self.link[i * self.k + b].next = self.grids[g].head[s];
        self.grids[g].head[s] = i as u32;
        self.grids[g].occupied[s >> 6] |= 1 << (s & 63);
    }

    /// Unlink particle i from its slot-b list by walking the list from its head. The lists are
    /// short (below one member on average in a one-class grid up to φ ≈ 0.5, a few for small
    /// spheres in a grid shared with big ones), so the walk is mostly the head alone; a
    /// backward link would cost 4 bytes per particle and slot and a further random write at
    /// every insert and remove.
    fn remove(&mut self, i: usize, b: usize) {
        let s = self.slot(i, b);
        let g = self.pair_grid[self.class_of(i) * self.k + b];
        let n = self.link[i * self.k + b].next;
        let h = self.grids[g].head[s];
        if h == i as u32 {
            self.grids[g].head[s] = n;
            if n == NIL {
                self.grids[g].occupied[s >> 6] &= !(1 << (s & 63));
            }
            return;
        }
        // Members of one list share a class, hence a slot.
        let mut p = h;
        loop {
            debug_assert!(p != NIL, "particle {i} is not in its cell's list");
            let y = p as usize * self.k + b;
            let q = self.link[y].next;
            if q == i as u32 {
                self.link[y].next = n;
                return;
            }
            p = q;
        }
    }

    /// Set particle i's coordinate in slot b (`representable`), moving it between cell lists if
    /// needed.
    #[inline]
    pub fn set_coord(&mut self, i: usize, b: usize, u: [i32; 3]) {
        let x = i * self.k + b;
        let grid = self.grid(i, b);
        if grid.cell_index(u) != grid.cell_index(self.coord(i, b)) {
            self.remove(i, b);
            self.link[x].coord = pack(u);
            self.insert(i, b);
        } else {
            self.link[x].coord = pack(u);
        }
    }

    /// Reset every coordinate of particle i from its wrapped position.
    #[inline]
    pub fn relocate(&mut self, i: usize, p: Vec3) {
        for b in self.grids_of(i) {
            let u = self.grid(i, b).coord_of(p);
            self.set_coord(i, b, u);
        }
    }

    /// Call `f(j, shift)` for every possible partner j of particle i (j = i included), with
    /// `shift` the periodic image displacement to add to j's position.
    #[inline]
    pub fn for_each_neighbour(&self, i: usize, l: f64, f: impl FnMut(usize, Vec3)) {
        self.for_each_neighbour_ahead(i, l, |_| {}, f);
    }

    /// As `for_each_neighbour`, with `ahead(j)` called before any partner is visited for the
    /// first member j of every occupied cell, and for later members as far as `Grid::ranks`
    /// says (in grids whose heads exceed `PREFETCH_ABOVE` only): the caller asks for j's data
    /// there.
    #[inline]
    pub fn for_each_neighbour_ahead(&self, i: usize, l: f64, ahead: impl Fn(usize), mut f: impl FnMut(usize, Vec3)) {
        for b in self.grids_of(i) {
            self.for_each_in(i, b, l, [[-1, 1]; 3], &ahead, &mut f);
        }
    }

    /// The partners in the cells of slot b's grid that became neighbours when particle i moved
    /// one cell of that grid along `axis` (up or down): the layer of 9 cells at offset ±1 on that
    /// axis. `ahead` as in `for_each_neighbour_ahead`.
    #[inline]
    pub fn for_each_in_new_layer(
        &self,
        i: usize,
        b: usize,
        (axis, up): (usize, bool),
        l: f64,
        ahead: impl Fn(usize),
        mut f: impl FnMut(usize, Vec3),
    ) {
        let mut r = [[-1, 1]; 3];
        let d = if up { 1 } else { -1 };
        r[axis] = [d, d];
        self.for_each_in(i, b, l, r, &ahead, &mut f);
    }

    #[inline]
    fn for_each_in(
        &self,
        i: usize,
        b: usize,
        l: f64,
        range: [[i32; 2]; 3],
        ahead: &impl Fn(usize),
        f: &mut impl FnMut(usize, Vec3),
    ) {
        let grid = self.grid(i, b);
        let ui = self.coord(i, b);
        let nc = grid.nc;
        // Partners: the class-b list; their own slot in this grid is i's class.
        let list = grid.list_of(b);
        let kj = self.class_of(i);
        // Integer image index of a coordinate difference that is a multiple of nc; the common
        // cases without a division.
        let image = |q: i32| -> f64 {
            if q == 0 {
                0.0
            } else if q == nc {
                l
            } else if q == -nc {
                -l
            } else {
                (q / nc) as f64 * l
            }
        };
        let wrap = |x: i32| -> usize {
            if (0..nc).contains(&x) {
                x as usize
            } else {
                x.rem_euclid(nc) as usize
            }
        };
        let ncu = nc as usize;
        let lists = grid.lists;
        let bit = |slot: usize| -> u32 { ((grid.occupied[slot >> 6] >> (slot & 63)) & 1) as u32 };
        // Pass 1, without branches on the data: one bit per visited cell (up to 27) telling
        // whether its list is occupied; most are not at low density, and testing each head
        // would cost a mispredicted branch per cell.
        let [xr, yr, zr] = range;
        let (nx, ny) = ((xr[1] - xr[0] + 1) as usize, (yr[1] - yr[0] + 1) as usize);
        let mut xw = [0usize; 3];
        for (k, w) in xw.iter_mut().enumerate().take(nx) {
            *w = wrap(ui[0] + xr[0] + k as i32);
        }
        let mut row = [usize::MAX; 9];
        let mut mask: u32 = 0;
        let mut bitpos = 0;
        for (iz, dz) in (zr[0]..=zr[1]).enumerate() {
            let cz = ui[2] + dz;
            let z_ok = self.periodic_z || (0..nc).contains(&cz);
            for (iy, dy) in (yr[0]..=yr[1]).enumerate() {
                let r = iz * ny + iy;
                let base = (wrap(cz) * ncu + wrap(ui[1] + dy)) * ncu;
                row[r] = base;
                for &x in &xw[..nx] {
                    let occ = if z_ok { bit((base + x) * lists + list) } else { 0 };
                    mask |= occ << bitpos;
                    bitpos += 1;
                }
            }
        }
        // The occupied cells' list heads, asked for together (each a cache miss at large N).
        let mut m = if grid.prefetch_heads { mask } else { 0 };
        while m != 0 {
            let k = m.trailing_zeros() as usize;
            m &= m - 1;
            let (r, ix) = (k / nx, k % nx);
            super::particles::prefetch(&grid.head[(row[r] + xw[ix]) * lists + list]);
        }
        // Then the first members' links and data, together (each behind its head's miss).
        let mut m = if grid.prefetch_heads { mask } else { 0 };
        let mut firsts = [0u32; 27];
        let mut nf = 0;
        while m != 0 {
            let k = m.trailing_zeros() as usize;
            m &= m - 1;
            let (r, ix) = (k / nx, k % nx);
            let j = grid.head[(row[r] + xw[ix]) * lists + list];
            // An occupied bit means a non-empty list.
            debug_assert!(j != NIL);
            super::particles::prefetch(&self.link[j as usize * self.k + kj]);
            ahead(j as usize);
            firsts[nf] = j;
            nf += 1;
        }
        // And the further members', a rank of all lists at a time (each behind the rank before:
        // dense lists, like those of small spheres in the grid shared with big ones, would
        // otherwise be walked one miss after another).
        for _ in 0..grid.ranks[list] {
            let mut nn = 0;
            for q in 0..nf {
                let n = self.link[firsts[q] as usize * self.k + kj].next;
                if n != NIL {
                    super::particles::prefetch(&self.link[n as usize * self.k + kj]);
                    ahead(n as usize);
                    firsts[nn] = n;
                    nn += 1;
                }
            }
            nf = nn;
            if nf == 0 {
                break;
            }
        }
        // Pass 2: the occupied cells only.
        while mask != 0 {
            let k = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            let (r, ix) = (k / nx, k % nx);
            let (iz, iy) = (r / ny, r % ny);
            let cu = [
                ui[0] + xr[0] + ix as i32,
                ui[1] + yr[0] + iy as i32,
                ui[2] + zr[0] + iz as i32,
            ];
            let mut j = grid.head[(row[r] + xw[ix]) * lists + list];
            while j != NIL {
                let Link { coord, next } = self.link[j as usize * self.k + kj];
                let uj = unpack(coord);
                // (cu − uj) is a multiple of nc: the image index per axis.
                let shift = [image(cu[0] - uj[0]), image(cu[1] - uj[1]), image(cu[2] - uj[2])];
                f(j as usize, shift);
                j = next;
            }
        }
    }
}

/// The neighbour structure of a run.
#[derive(Clone, Debug)]
// One value per run: the size of the variants does not matter.
#[allow(clippy::large_enum_variant)]
pub enum Space {
    Lists(super::shell_lists::ShellLists),
    Cells(CellList),
    AllPairs,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_coordinates_round_trip_over_the_whole_margin() {
        // Every coordinate a grid of up to MAX_CELLS_PER_EDGE cells can hold, plus 256 cells of
        // flight beyond it on either side, survives packing; one cell further does not fit.
        let lo = -COORD_OFFSET;
        let hi = MAX_CELLS_PER_EDGE - 1 + 256;
        for a in [lo, lo + 1, -1, 0, 1, MAX_CELLS_PER_EDGE - 1, hi] {
            for u in [[a, 0, 0], [0, a, 0], [0, 0, a], [a, hi, lo], [lo, a, hi]] {
                assert!(representable(u), "{u:?}");
                assert_eq!(unpack(pack(u)), u);
            }
        }
        assert!(!representable([lo - 1, 0, 0]));
        assert!(!representable([0, hi + 1, 0]));
        assert!(!representable([0, 0, (1 << COORD_BITS) - COORD_OFFSET]));
    }
}
