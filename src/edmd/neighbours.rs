//! Spatial structures that limit the partners a particle's prediction looks at.
//!
//! * `Space::Cells`: nested cell grids. Every particle has a coordinate in one *fine* grid,
//!   whose cells are at least as wide as the smallest spheres (and those within 1.6 times
//!   their diameter), and leaves its fine cells as events. Each size class (the distinct
//!   diameters d_1 < d_2 < …) lists its members in a grid of its own, whose cells are blocks
//!   of 2^s fine cells per edge (s chosen so that they are about one diameter of the class
//!   wide), so a particle's fine coordinate gives its cell in every grid and it sits in one
//!   list only. Partners are defined in fine cells: j (class b) is a partner of i (class a)
//!   when their fine cells could hold points closer than σ_ab = (d_a + d_b)/2: with d the
//!   offset between the cells and w the fine width, when Σ_k max(|d_k| − 1, 0)² w² < σ_ab²
//!   (`Shape`), so within R_ab = ⌈σ_ab / w⌉ cells along every axis. That holds every pair
//!   closer than σ_ab and is symmetric. A full scan visits the cells of class b's grid that
//!   cover the block of offsets, and tests only the members the relation admits (in a fine
//!   grid, whole rows of cells at once); after a fine crossing, only the layer of cells the
//!   move brought into the relation. With equal sizes this is the plain 27-cell list; with
//!   σ1/σ2 = 4 the small spheres meet each other in the 27 fine cells around them and the big
//!   ones in the big spheres' grid (cells four fine cells wide), and a big sphere finds its
//!   ~50 small partners in the 251 fine cells of the 7³ block that are not its corners. The
//!   periodic image of a partner follows exactly from the cell coordinates.
//! * `Space::AllPairs`: every other particle, in each of its 27 nearest periodic images; the
//!   O(N²) brute-force reference, and the fallback for boxes too small for a grid.
//!
//! Cell coordinates are kept unwrapped between collisions (consistent with the unwrapped
//! position of a particle in flight) and reset from the wrapped position at each collision.
//! They are packed into 32 bits (10 per axis), which bounds a grid to 512 cells per edge and a
//! flight to 256 cells beyond the box; a particle about to fly further is re-referenced into
//! the box (its stored state moved to the present, which leaves its trajectory unchanged).

use super::particles::{prefetch_ahead_at, prefetch_at, Vec3};
use super::wide_cache::{FlipLog, Key, Listing, WideCache};
use crate::mixture::Mixture;

/// Which neighbour structure a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum NeighbourMethod {
    /// Cell grids below the packing fraction `lists_from_phi` of the size ratio (0.32 for one
    /// size), neighbour lists from there on (the faster of the two in `granmix bench`;
    /// docs/PERFORMANCE.md).
    Auto,
    /// Per-particle neighbour lists with a shell, rebuilt as events (see `shell_lists.rs`).
    Lists,
    /// Cell grids (fall back to all pairs if the box is too small for them).
    Cells,
    /// Brute force over all pairs: O(N) per prediction; for tests and tiny systems.
    AllPairs,
}

impl NeighbourMethod {
    /// Packing fraction from which `Auto` uses neighbour lists for spheres of one size: between
    /// φ = 0.30, where the two ran level (lists ÷ cells 1.28 at N = 10³, 1.02 at 3.2 × 10⁴,
    /// 1.04 at 10⁶), and 0.33, where the lists won (1.50, 1.12, 1.18–1.20; in-process
    /// alternation, docs/PERFORMANCE.md, forty-ninth session). 0.35 before, from the second
    /// session's lists.
    pub const LISTS_FROM_PHI: f64 = 0.32;

    /// Packing fraction from which `Auto` uses neighbour lists when the largest diameter is
    /// r times the smallest: 0.32 for one size (r = 1); for unequal sizes 0.30 − 0.1 (r − 1)
    /// up to r = 1.5, 0.25 from there to r = 2, then 0.25 + 0.05 (r − 2), to 0.30 from r = 3
    /// on. A fit to where the lists (a slot grid per size class since the forty-ninth session,
    /// one shell width for all since the fiftieth) overtook the cells in `granmix bench`
    /// (in-process alternation of both, m1/m2 = 1, φ1 = φ2, elastic; docs/PERFORMANCE.md,
    /// fiftieth session), lists ÷ cells at N = 10³, 3.2 × 10⁴ and 10⁶: r = 1.1 at φ = 0.25
    /// 1.10, 0.92 (at 0.30 1.39, 1.10 in the forty-ninth); r = 1.25 at 0.25 1.27, 1.04;
    /// r = 1.5 at 0.25 1.71–1.73, 1.11–1.15; r = 2 at 0.25 1.49, 1.08, 1.35; r = 2.5 at 0.25
    /// 1.42, 0.99 and at 0.30 1.60, 1.26; r = 3 at 0.25 1.20, 0.83, 0.97 and at 0.30 1.35,
    /// 1.07, 1.17; r = 4 at 0.25 1.27, 0.86, 0.98 and at 0.30 1.38, 1.07, 1.19. Where the two
    /// run level the cells are chosen: they hold half the memory.
    pub fn lists_from_phi(size_ratio: f64) -> f64 {
        if size_ratio <= 1.0 {
            return Self::LISTS_FROM_PHI;
        }
        let near_one = 0.1 * (1.5 - size_ratio).max(0.0);
        let large = 0.05 * (size_ratio - 2.0).max(0.0);
        (0.25 + near_one + large).min(0.30)
    }

    /// The concrete method for the system `mix`.
    pub fn resolve(self, mix: &Mixture) -> NeighbourMethod {
        match self {
            NeighbourMethod::Auto if mix.phi() >= Self::lists_from_phi(mix.size_ratio()) - 1e-9 => {
                NeighbourMethod::Lists
            }
            NeighbourMethod::Auto => NeighbourMethod::Cells,
            m => m,
        }
    }
}

/// Default shell width of the neighbour lists, relative to the smallest diameter, at packing
/// fraction φ when the largest diameter is r times the smallest: 0.08/φ within [0.1, 0.5]
/// for one size (best widths measured with `granmix bench --shell`: ≈ 0.15–0.2 at φ = 0.45,
/// ≈ 0.25 at φ = 0.35, and in the fiftieth session 0.18–0.23 and 0.23–0.28; wider shells
/// mean fewer rebuilds but longer lists), times 1 + min(r − 1, 0.5) for unequal sizes.
///
/// Every sphere of a mixture has the same shell (`ShellLists::new`). Measured in the fiftieth
/// session (docs/PERFORMANCE.md), in-process over a grid of widths, at N = 10³ and 3.2 × 10⁴:
/// σ1/σ2 = 1.5–4 (m1/m2 = 1 and ∝ σ³, φ1 = φ2) at φ = 0.30–0.49 ran best, or within 3 % of
/// it, with widths 1.5 times the one-size default, where the old rule (that default times
/// each diameter) ran at 0.77–0.94 of the best; σ1/σ2 = 1.1 and 1.25 at φ = 0.45 ran best
/// at 1–1.25 times it. New ÷ old at N = 10⁶: 1.14–1.40. (A shell in proportion to each
/// diameter gave the big spheres lists of tens of neighbours: at the same width mostly
/// 0.8–0.95 of the speed, 1/1.26 at N = 10⁶, and up to twice the memory.)
pub fn default_shell(phi: f64, size_ratio: f64) -> f64 {
    (0.08 / phi).clamp(0.1, 0.5) * (1.0 + (size_ratio - 1.0).clamp(0.0, 0.5))
}

const NIL: u32 = u32::MAX;

/// Most cells per member of a grid, about: the cells of a grid are at least one contact
/// distance wide and made wider only where that would take more than this many cells per
/// member (below φ ≈ 0.1 for spheres of one size). Each cell costs 4 bytes of list head and
/// a bit of occupancy, so this bounds the heads to about 20 bytes per particle.
const CELLS_PER_MEMBER: usize = 5;

/// How far the fine cells per edge are rounded down (their cells made wider) to make them a
/// multiple of the coarsest class's block: by up to `ROUND_DOWN_CHEAP` always, and by up to
/// `ROUND_DOWN_AT_MOST` where finer blocks would make the fine grid's members' scans of that
/// grid wide; beyond, the block is made finer. At σ1/σ2 = 4, φ = 0.2, φ1/φ2 = 1 (`granmix
/// bench`'s mixture) 10 % alone gave the big spheres blocks of 2 fine cells at N = 700, 1430,
/// 2600 and 4000 (fine cells per edge 15, 19, 23, 27), where each small sphere's scan of them
/// covers 4 blocks per axis, and the mixture ran 2.3–2.6 times slower than φ = 0.2 there
/// instead of 1.8–2.0 (means over 5 rounds). At σ1/σ2 = 3 blocks of 2 keep those scans to 3
/// blocks, and rounding down by 15–20 % instead ran 0.53–1.10 times as fast
/// (docs/PERFORMANCE.md, "Twenty-ninth session").
const ROUND_DOWN_CHEAP: f64 = 0.1;
const ROUND_DOWN_AT_MOST: f64 = 0.25;

/// The contact distance σ_ab = (d_a + d_b)/2 in cells of width w, a hair more for round-off
/// at the cell walls: partners lie within its ceiling R_ab of cells along each axis
/// (R_ab w ≥ σ_ab).
fn contact_in_cells(da: f64, db: f64, w: f64) -> f64 {
    0.5 * (da + db) * (1.0 + 1e-9) / w
}

/// The distinct diameters of `diameters` in increasing order (the size classes) and the class
/// of each entry; None for none, or for more than 255 classes.
pub(crate) fn size_classes(diameters: &[f64]) -> Option<(Vec<f64>, Vec<u8>)> {
    let mut sizes: Vec<f64> = diameters.to_vec();
    sizes.sort_by(f64::total_cmp);
    sizes.dedup();
    if sizes.is_empty() || sizes.len() > u8::MAX as usize {
        return None;
    }
    let class = diameters
        .iter()
        .map(|d| sizes.iter().position(|s| s == d).expect("size") as u8)
        .collect();
    Some((sizes, class))
}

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

/// The grid of one size class: one list of its members per cell. Its cells are blocks of
/// 2^`shift` fine cells per edge, so that a fine coordinate u is in its cell u >> shift.
#[derive(Clone, Debug)]
struct Grid {
    /// Cells per edge (the fine grid's, >> shift).
    nc: i32,
    /// 1 / nc.
    inv_nc: f64,
    shift: u32,
    head: Vec<u32>,
    /// One bit per list head, set when the list is not empty: lets a scan find its occupied
    /// cells without a branch per cell (kept with several sizes only: `CellList::bitmaps`).
    occupied: Vec<u64>,
    /// In a grid coarser than the fine one (with several sizes): per cell, which of the 27
    /// cells around it are occupied, bit `around(e)` for the cell at offset e ∈ {−1, 0, 1}³
    /// (wrapped; none beyond walls in z). A narrow scan of the grid (a small sphere's of the
    /// big spheres') finds its occupied cells from one word (`CellList::scan_around`).
    around: Vec<u32>,
    /// The heads do not fit in the L2 cache: a scan asks for its occupied cells' heads
    /// together before walking them (at N = 10³ that costs more than it saves).
    prefetch_heads: bool,
    /// How many ranks of members after the first a scan asks for ahead (3 for lists holding a
    /// member per cell or more on average, 1 for half a member or more, else none; none
    /// either while the records fit in a typical L3 cache, `DEEP_PREFETCH_ABOVE`).
    ranks: u8,
}

/// Scans of a class pair: the full scan, then a crossing's, by axis and direction
/// (`Shape::kind`).
const SHAPE_KINDS: usize = 7;

/// Where a scan of one class for another's partners looks, and which members it offers.
///
/// j (class b) is a partner of i (class a) when their fine cells could hold points closer than
/// σ_ab: with d the fine offset from i's cell to j's and m(x) = max(|x| − 1, 0) the gap between
/// cells x apart, in cell widths w, when Σ_k m(d_k)² w² < σ_ab². That is the block of
/// (2R_ab + 1)³ cells without the corners that lie farther than σ_ab (at σ1/σ2 = 4 a big
/// sphere's small partners lie in 251 of its 343 fine cells); it holds every pair closer than
/// σ_ab and is symmetric (d → −d). With R_ab = 1 it is the plain 27 cells. After i moves one
/// cell up (down) along an axis, its new partners are those with d in the relation and d + e
/// (d − e) not, e the axis's unit offset: a layer of one cell per line along the axis, at d_k
/// from 1 to R_ab.
#[derive(Clone, Debug)]
struct Shape {
    /// The block of fine offsets the scan covers.
    range: [[i32; 2]; 3],
    /// The largest integer below (σ_ab / w)², with the margin of `reach`: j qualifies when
    /// Σ m(d)² ≤ `within`…
    within: i32,
    /// … and Σ m(d + step)² > `beyond` (a layer: `within` and the step back to i's old cell;
    /// a full scan: −1, always).
    step: [i32; 3],
    beyond: i32,
    /// Per row of `range` along x (its y offset fastest), the offsets that qualify: bit c for
    /// d_x = range[0][0] + c (empty when the rows are longer than 64 cells). Used by wide scans
    /// of fine grids, whose cells are the relation's.
    rows: Vec<u64>,
}

/// m(x)² for the gap m(x) = max(|x| − 1, 0) between two cells x apart (`Shape`).
#[inline(always)]
fn gap2(x: i32) -> i32 {
    let m = (x.abs() - 1).max(0);
    m * m
}

impl Shape {
    /// Index of a full scan (None) or of a crossing along `axis`, up or down, in `SHAPE_KINDS`.
    #[inline(always)]
    fn kind(crossing: Option<(usize, bool)>) -> usize {
        match crossing {
            None => 0,
            Some((axis, up)) => 1 + 2 * axis + up as usize,
        }
    }

    fn new(reach: i32, within: i32, crossing: Option<(usize, bool)>) -> Self {
        let mut range = [[-reach, reach]; 3];
        let mut step = [0; 3];
        let mut beyond = -1;
        if let Some((axis, up)) = crossing {
            let d = if up { 1 } else { -1 };
            range[axis] = if up { [1, reach] } else { [-reach, -1] };
            step[axis] = d;
            beyond = within;
        }
        let mut shape = Shape {
            range,
            within,
            step,
            beyond,
            rows: Vec::new(),
        };
        let [xr, yr, zr] = range;
        if xr[1] - xr[0] < 64 {
            for z in zr[0]..=zr[1] {
                for y in yr[0]..=yr[1] {
                    let bits = (xr[0]..=xr[1])
                        .enumerate()
                        .filter(|&(_, x)| shape.holds([x, y, z]))
                        .fold(0u64, |m, (c, _)| m | 1 << c);
                    shape.rows.push(bits);
                }
            }
        }
        shape
    }

    /// Whether a member at fine offset d from i qualifies (see the type's documentation).
    #[inline(always)]
    fn holds(&self, d: [i32; 3]) -> bool {
        let inside = gap2(d[0]) + gap2(d[1]) + gap2(d[2]);
        let before = gap2(d[0] + self.step[0]) + gap2(d[1] + self.step[1]) + gap2(d[2] + self.step[2]);
        (inside <= self.within) & (before > self.beyond)
    }
}

/// Systems of more particles than this (their 64-byte records beyond 16 MiB) prefetch the
/// later members of their cells' lists too, in grids whose lists hold half a member per cell
/// or more (`Grid::ranks`).
const DEEP_PREFETCH_ABOVE: usize = 1 << 18;

/// Arrays above this size are prefetched in scans and rebuilds (a typical L2 cache is
/// 0.25–2 MiB); below it the prefetches cost more than they save.
pub const PREFETCH_ABOVE: usize = 256 * 1024;

/// The bit of `Grid::around` for the cell at offset e ∈ {−1, 0, 1}³: 9(e_z + 1) + 3(e_y + 1) +
/// (e_x + 1), so that ascending bits go along x, then y, then z, as the scans' cells do.
#[inline(always)]
const fn around(e: [i32; 3]) -> u32 {
    (9 * (e[2] + 1) + 3 * (e[1] + 1) + (e[0] + 1)) as u32
}

/// `AROUND_BOX[x | y << 3 | z << 6]`: the bits of `Grid::around` of the cells whose offsets
/// along x, y and z are in the 3-bit sets x, y and z (bit e + 1 for offset e).
const AROUND_BOX: [u32; 512] = {
    let mut t = [0u32; 512];
    let mut m = 0;
    while m < 512 {
        let mut k = 0;
        while k < 27 {
            let (x, y, z) = (k % 3, k / 3 % 3, k / 9);
            if (m >> x) & 1 != 0 && (m >> (3 + y)) & 1 != 0 && (m >> (6 + z)) & 1 != 0 {
                t[m] |= 1 << k;
            }
            k += 1;
        }
        m += 1;
    }
    t
};

impl Grid {
    /// Record in `around` that cell s became occupied (`on`) or empty: in the words of its
    /// 27 neighbours. Only when a list changes between empty and not (a big sphere's move to
    /// another block of fine cells).
    #[inline(never)]
    fn mark_around(&mut self, s: usize, on: bool, periodic_z: bool) {
        let (nc, ncu) = (self.nc, self.nc as usize);
        let u = [(s % ncu) as i32, (s / ncu % ncu) as i32, (s / (ncu * ncu)) as i32];
        for ez in -1..=1 {
            // The neighbour n = u − e, which has s at offset e.
            if !periodic_z && !(0..nc).contains(&(u[2] - ez)) {
                continue;
            }
            for ey in -1..=1 {
                for ex in -1..=1 {
                    let n = self.cell_index([u[0] - ex, u[1] - ey, u[2] - ez]);
                    let bit = 1 << around([ex, ey, ez]);
                    if on {
                        self.around[n] |= bit;
                    } else {
                        self.around[n] &= !bit;
                    }
                }
            }
        }
    }

    /// Index of the cell with (unwrapped) coordinate c in this grid's units.
    #[inline(always)]
    fn cell_index(&self, c: [i32; 3]) -> usize {
        // `wrap`: a division only off the edges (a crossing computes two of these).
        let nc = self.nc as usize;
        (self.wrap(c[2]) * nc + self.wrap(c[1])) * nc + self.wrap(c[0])
    }

    /// A cell coordinate wrapped into the grid: a division only off the edges.
    #[inline(always)]
    fn wrap(&self, x: i32) -> usize {
        // One unsigned comparison for 0 ≤ x < nc (nc > 0).
        if (x as u32) < self.nc as u32 {
            x as usize
        } else {
            x.rem_euclid(self.nc) as usize
        }
    }

    /// The cell holding fine coordinate u.
    #[inline(always)]
    fn cell_of(&self, u: [i32; 3]) -> [i32; 3] {
        [u[0] >> self.shift, u[1] >> self.shift, u[2] >> self.shift]
    }

    /// As `image`, without branches: q/nc from a multiplication by 1/nc, rounded (exact for
    /// |q| < 2²⁰), times L, as `image` computes it.
    #[inline(always)]
    fn image_exact(&self, q: i32, l: f64) -> f64 {
        (q as f64 * self.inv_nc).round() * l
    }

    /// The cells covering the fine offsets `range` around fine coordinate u, per axis.
    #[inline(always)]
    fn cover(&self, u: [i32; 3], range: [[i32; 2]; 3]) -> [[i32; 2]; 3] {
        let s = self.shift;
        [0, 1, 2].map(|k| [(u[k] + range[k][0]) >> s, (u[k] + range[k][1]) >> s])
    }
}

/// What a scan reads about a partner besides its record: 8 bytes, eight to a cache line.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(8))]
struct Link {
    /// Unwrapped fine cell coordinate, packed (`pack`), and the size class above it.
    coord: u32,
    /// Next member of the list of its cell in its class's grid.
    next: u32,
}

/// Bits per axis of a packed cell coordinate.
const COORD_BITS: u32 = 10;
const COORD_MASK: u32 = (1 << COORD_BITS) - 1;
/// The bits of a link's `coord` that hold the coordinate; the two above hold the particle's
/// size class when there are at most `LINK_CLASSES` (−1 byte per particle).
const COORD_BITS_MASK: u32 = (1 << (3 * COORD_BITS)) - 1;
const CLASS_SHIFT: u32 = 3 * COORD_BITS;
const LINK_CLASSES: usize = 1 << (32 - CLASS_SHIFT);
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
    pack_axis(u[0]) | pack_axis(u[1]) << COORD_BITS | pack_axis(u[2]) << (2 * COORD_BITS)
}

/// One axis of `pack`, in the low `COORD_BITS` bits.
#[inline(always)]
fn pack_axis(c: i32) -> u32 {
    (c + COORD_OFFSET) as u32 & COORD_MASK
}

#[inline]
fn unpack(c: u32) -> [i32; 3] {
    let q = |s: u32| ((c >> s) & COORD_MASK) as i32 - COORD_OFFSET;
    [q(0), q(COORD_BITS), q(2 * COORD_BITS)]
}

/// The cells of a word of occupancy bits gathered by `occupied_wide` (bit k: row k / nx of
/// the word, column k % nx; `magic` = ⌈2¹⁶/nx⌉) appended to `cells`, `offs` and `homes` from
/// `n` on, from each row's base index, packed wrapped (y, z) and (y, z) offsets and each
/// column's wrapped x (`wx`); returns the new count.
#[inline(always)]
#[allow(clippy::type_complexity)]
fn list_word(
    mut word: u64,
    (nx, magic): (usize, usize),
    wx: &[u32],
    (base, home, oyz): (&[usize; 64], &[u32; 64], &[u32; 64]),
    (cells, offs, homes): (&mut [u32; WIDE], &mut [u32; WIDE], &mut [u32; WIDE]),
    mut n: usize,
) -> usize {
    while word != 0 {
        let k = word.trailing_zeros() as usize;
        word &= word - 1;
        let q = (k * magic) >> 16;
        debug_assert_eq!(q, k / nx);
        let col = k - q * nx;
        let x = wx[col];
        cells[n] = (base[q] + x as usize) as u32;
        homes[n] = home[q] | pack_axis(x as i32);
        offs[n] = oyz[q] | col as u32;
        n += 1;
    }
    n
}

/// The positions of the set bits of m, lowest first.
#[inline(always)]
fn set_bits(mut m: u32) -> impl Iterator<Item = u32> + Clone {
    std::iter::from_fn(move || {
        (m != 0).then(|| {
            let b = m.trailing_zeros();
            m &= m - 1;
            b
        })
    })
}

/// The `len` (1 to 64) occupancy bits from bit `start` on, as the low bits of a word.
#[inline(always)]
fn occupancy(occupied: &[u64], start: usize, len: usize) -> u64 {
    let (w, o) = (start >> 6, start & 63);
    let mut v = occupied[w] >> o;
    if o != 0 && o + len > 64 {
        v |= occupied[w + 1] << (64 - o);
    }
    if len == 64 {
        v
    } else {
        v & ((1 << len) - 1)
    }
}

/// What a scan offers its partners to: `visit(j, shift)` for partner j, displaced by the
/// periodic image `shift`. Closures are visitors; the engine's pair test is one with its
/// method marked `#[inline(always)]`, so that it is inlined into the scan whatever LLVM would
/// decide for a closure called from several places.
pub trait Visit {
    fn visit(&mut self, j: usize, shift: Vec3);
}

impl<F: FnMut(usize, Vec3)> Visit for F {
    #[inline(always)]
    fn visit(&mut self, j: usize, shift: Vec3) {
        self(j, shift)
    }
}

/// Occupied cells a wide scan collects before walking them (their heads and first members
/// asked for together): at least this many, unless the scan ends first, and at most `WIDE`
/// (the cells of one more word of rows, `CellList::occupied_wide`).
const BATCH: usize = 32;
const WIDE: usize = BATCH + 64;

/// A visited cell's coordinate as offsets from its scan's low corner, 10 bits per axis
/// (`CellList::new` declines partner ranges that would not fit).
const OFFSET_BITS: u32 = 10;
const OFFSET_MASK: u32 = (1 << OFFSET_BITS) - 1;

#[inline(always)]
fn pack_offsets(x: usize, y: usize, z: usize) -> u32 {
    debug_assert!(x.max(y).max(z) <= OFFSET_MASK as usize);
    (x | y << OFFSET_BITS | z << (2 * OFFSET_BITS)) as u32
}

/// Up to three consecutive cell coordinates of a scan along one axis, from an unwrapped `lo`
/// on: wrapped into a grid of `nc` ≥ 3 cells, packed as in `pack`, and the image shift of a
/// cell (unwrapped − wrapped, times L / nc).
struct Run {
    wrapped: [usize; 3],
    packed: [u32; 3],
    shift: [f64; 3],
}

impl Run {
    #[inline(always)]
    fn new(lo: i32, nc: i32, l: f64) -> Self {
        // Images of lo: a coordinate in the box or one cell out, with selects; farther out
        // (a particle in flight far beyond the box) with a division.
        let mut m = if (-nc..2 * nc).contains(&lo) {
            (lo >= nc) as i32 - (lo < 0) as i32
        } else {
            lo.div_euclid(nc)
        };
        let mut w = lo - m * nc;
        let mut run = Run {
            wrapped: [0; 3],
            packed: [0; 3],
            shift: [0.0; 3],
        };
        for k in 0..3 {
            // From the second cell on, one step past the last cell wraps to the first.
            if k > 0 {
                w += 1;
                let past = (w == nc) as i32;
                w -= past * nc;
                m += past;
            }
            run.wrapped[k] = w as usize;
            run.packed[k] = pack_axis(w);
            run.shift[k] = m as f64 * l;
        }
        run
    }
}

/// The cells a later event's scan will read, worked out once by the second stage of asking
/// ahead (`World::step`), which asks for their heads, and read back by the third, which asks
/// for the occupied ones' first members. Only a hint: a plan that no longer matches its
/// particle's event is ignored.
#[derive(Clone, Copy, Debug)]
pub struct ScanPlan {
    /// The particle and its event kind (packed) when planned (`NIL`: no plan).
    particle: u32,
    event: u16,
    len: u8,
    /// Whether cells were left out for want of room (with three size classes or more).
    full: bool,
    /// A wide cover the scan will read (a big sphere's small partners), as its grid and its
    /// shape's kind (`Shape::kind`): too many cells to list, so stage three finds its
    /// occupied cells again from the bits stage two asked for, and reads their heads.
    wide: Option<(u8, u8)>,
    /// Cell indices, with the grid's number above `PLAN_GRID_SHIFT` when there are several.
    cells: [u32; PLAN_CELLS],
}

/// Cells a plan holds: two grids' 27 (a plan of more grids keeps only its first 54 cells).
const PLAN_CELLS: usize = 54;
/// A grid has at most 512³ = 2²⁷ cells (`MAX_CELLS_PER_EDGE`).
const PLAN_GRID_SHIFT: u32 = 27;

impl Default for ScanPlan {
    fn default() -> Self {
        ScanPlan {
            particle: NIL,
            event: 0,
            len: 0,
            full: false,
            wide: None,
            cells: [0; PLAN_CELLS],
        }
    }
}

impl ScanPlan {
    /// Whether this plan was made for particle i's present event `event` (packed).
    #[inline(always)]
    pub fn is_for(&self, i: usize, event: u16) -> bool {
        (self.particle == i as u32) & (self.event == event)
    }

    /// No plan (a slot about to be reused).
    #[inline(always)]
    pub fn clear(&mut self) {
        self.particle = NIL;
    }

    #[inline(always)]
    fn start(&mut self, i: usize, event: u16) {
        (self.particle, self.event, self.len, self.full, self.wide) = (i as u32, event, 0, false, None);
    }

    #[inline(always)]
    fn push(&mut self, grid: usize, cell: usize) {
        if (self.len as usize) < PLAN_CELLS {
            self.cells[self.len as usize] = (grid << PLAN_GRID_SHIFT | cell) as u32;
            self.len += 1;
        } else {
            self.full = true;
        }
    }

    /// A planned cell's grid and index.
    #[inline(always)]
    fn entry(e: u32) -> (usize, usize) {
        (
            (e >> PLAN_GRID_SHIFT) as usize,
            (e & ((1 << PLAN_GRID_SHIFT) - 1)) as usize,
        )
    }
}

const _: () = assert!((MAX_CELLS_PER_EDGE as u64).pow(3) <= 1 << PLAN_GRID_SHIFT);

/// Nested size-class grids (see the module's documentation) with intrusive singly linked
/// lists (O(1) insert; remove walks the short list from its head).
#[derive(Clone, Debug)]
pub struct CellList {
    /// Fine cells per edge; every particle's coordinate and crossings are in these.
    pub nc: i32,
    /// Fine cell width L / nc.
    pub width: f64,
    /// The grid of each size class.
    grids: Vec<Grid>,
    /// Number of size classes K.
    k: usize,
    /// R_ab at a·K + b: class-b partners of a class-a particle are within R_ab fine cells
    /// along every axis.
    reach: Vec<i32>,
    /// The scans of class b for class a's partners at (a·K + b)·`SHAPE_KINDS` + kind
    /// (`Shape::kind`), for every pair: the plans read their ranges, and the scans their
    /// filters where R_ab > 1 or b's grid is coarser than the fine one.
    shapes: Vec<Shape>,
    /// Class of each particle when there are more than `LINK_CLASSES` (else empty: with one
    /// class every particle's is 0, and with up to four it rides in its link's spare bits).
    class: Vec<u8>,
    /// Fine cell coordinate and forward link of each particle: a scan reads both for every
    /// partner, in one cache line.
    link: Vec<Link>,
    /// False with walls in z: no images and no wrap-around along z.
    periodic_z: bool,
    /// Whether the grids keep occupancy bits (`Grid::occupied`): with several sizes, whose
    /// wide scans need them. With one size every scan covers 3³ cells, whose heads stage two
    /// of asking ahead has asked for: a scan reads them for its mask, and no bit is kept or
    /// asked for. At N = 10⁶ that ran 1.027 (φ = 0.2) and 1.028 ± 0.002 (φ = 0.1) times as
    /// fast, the lists (their anchor cells) 1.005; at N = 10³ 0.99–1.01 (alternated in one
    /// process, docs/PERFORMANCE.md, thirty-third session). The mixture's small spheres
    /// reading heads instead of bits ran at 0.97–0.99 of the speed, the mixture without bits
    /// (its wide scans reading heads too) at 0.96.
    bitmaps: bool,
    /// Whether the plans of a class whose own grid is the fine one (a mixture's small
    /// spheres) take in the coarser grids too (`set_plan_coarse`).
    plan_coarse: bool,
    /// The cells that have become empty or occupied (with `bitmaps`), for `wide`.
    flips: FlipLog,
    /// Wide covers listed by stage three of asking ahead, for their scans (`wide_cache.rs`).
    wide: std::cell::RefCell<WideCache>,
}

impl CellList {
    /// Grids for a box of edge `l` holding particles of the given diameters (additive contact
    /// distances); None if the fine grid cannot hold 3 cells per edge.
    pub fn new(l: f64, diameters: &[f64], position: impl Fn(usize) -> Vec3, periodic_z: bool) -> Option<Self> {
        let n = diameters.len();
        let (sizes, class) = size_classes(diameters)?;
        let k = sizes.len();
        let mut per_class = vec![0usize; k];
        for &c in &class {
            per_class[c as usize] += 1;
        }
        // The fine cells: as wide as the largest class within 1.6 smallest diameters, at most
        // ~5 per member of those classes. (Cells of one small diameter would give those classes
        // R = 2, and a scan of 5³ cells for each of their members; up to σ1/σ2 ≈ 1.6 wider
        // cells for all cost less. Measured in docs/PERFORMANCE.md, "Ninth session".)
        let fine: Vec<usize> = (0..k).filter(|&c| sizes[c] < 1.6 * sizes[0]).collect();
        let members = fine.iter().map(|&c| per_class[c]).sum();
        let nc = cells_per_edge(l, sizes[fine[fine.len() - 1]], members, CELLS_PER_MEMBER)?.min(MAX_CELLS_PER_EDGE);
        // Each class's cells: 2^s fine cells about its own diameter wide, made coarser while
        // there would be more than ~5 per member.
        let w0 = l / nc as f64;
        let mut shifts: Vec<u32> = (0..k)
            .map(|c| {
                let mut s = (sizes[c] / w0).max(1.0).log2().round() as u32;
                while s < 8 && ((nc >> s) as usize).pow(3) > CELLS_PER_MEMBER * per_class[c] + 64 {
                    s += 1;
                }
                s
            })
            .collect();
        // Whether blocks of 2^t fine cells (nc_t per edge) for the classes now coarser would
        // make a scan of their grids by a member of the fine grid wide: its partners more than
        // 2^t fine cells away, so that its cover takes 4 blocks along an axis.
        let widens = |t: u32, nc_t: i32| -> bool {
            let w = l / nc_t as f64;
            (0..k).filter(|&a| shifts[a] == 0).any(|a| {
                (0..k)
                    .filter(|&b| shifts[b] > t)
                    .any(|b| contact_in_cells(sizes[a], sizes[b], w).ceil() as i32 > 1 << t)
            })
        };
        // The fine cells per edge a multiple of every class's block: rounded down by up to
        // `ROUND_DOWN_CHEAP`, or by up to `ROUND_DOWN_AT_MOST` where finer blocks would widen
        // the fine grid's scans; else the coarsest blocks made finer.
        let mut top = *shifts.iter().max().expect("a class");
        while top > 0 {
            let lost = (nc - ((nc >> top) << top)) as f64 / nc as f64;
            let finer = (nc >> (top - 1)) << (top - 1);
            if lost <= ROUND_DOWN_CHEAP || (lost <= ROUND_DOWN_AT_MOST && widens(top - 1, finer)) {
                break;
            }
            top -= 1;
        }
        let nc = (nc >> top) << top;
        for s in &mut shifts {
            *s = (*s).min(top);
            // At least 3 cells per edge in every grid.
            while *s > 0 && nc >> *s < 3 {
                *s -= 1;
            }
        }
        let width = l / nc as f64;
        let mut reach = vec![1; k * k];
        let mut shapes = Vec::with_capacity(k * k * SHAPE_KINDS);
        for a in 0..k {
            for b in 0..k {
                let sigma = contact_in_cells(sizes[a], sizes[b], width);
                let r = (sigma.ceil() as i32).max(1);
                reach[a * k + b] = r;
                // Σ m² < (σ_ab / w)² (`Shape`): at most the largest integer below it.
                let within = ((sigma * sigma).ceil() as i32 - 1).max(0);
                debug_assert!((r - 1).pow(2) <= within && r * r > within);
                shapes.push(Shape::new(r, within, None));
                for axis in 0..3 {
                    for up in [false, true] {
                        shapes.push(Shape::new(r, within, Some((axis, up))));
                    }
                }
            }
        }
        // A scan's offsets must fit `pack_offsets` (spheres nearly as large as the box).
        if reach.iter().any(|&r| 2 * r + 1 > OFFSET_MASK as i32) {
            return None;
        }
        // The scans take R = 1 with one size without looking (`for_each_neighbour_ahead`).
        debug_assert!(k > 1 || reach[0] == 1);
        let bitmaps = k > 1;
        let grids = (0..k)
            .map(|c| {
                let gc = nc >> shifts[c];
                let cells = (gc as usize).pow(3);
                Grid {
                    nc: gc,
                    inv_nc: 1.0 / gc as f64,
                    shift: shifts[c],
                    head: vec![NIL; cells],
                    occupied: if bitmaps {
                        vec![0; cells.div_ceil(64)]
                    } else {
                        Vec::new()
                    },
                    around: if bitmaps && shifts[c] > 0 {
                        vec![0; cells]
                    } else {
                        Vec::new()
                    },
                    prefetch_heads: 4 * cells > PREFETCH_ABOVE,
                    ranks: match per_class[c] {
                        _ if n < DEEP_PREFETCH_ABOVE => 0,
                        m if m >= cells => 3,
                        // From half a member per cell on, one rank: with cells at φ = 0.45
                        // (0.86 a cell, a third of a scan's partners later members, by
                        // Poisson) 1.086 ± 0.007 times as fast at N = 10⁶ as none, and three
                        // ranks 0.986 ± 0.009 of one (in-process alternation,
                        // docs/PERFORMANCE.md, forty-sixth session).
                        m if 2 * m >= cells => 1,
                        // Below, a rank waits on every first member's link to find a second
                        // member in fewer than one list in ten at φ = 0.1 (a Poisson
                        // estimate): 1.02 without it at N = 10⁶ by a same-binary A/B, within
                        // build noise across binaries ("Eighteenth session"); at φ = 0.2
                        // (0.39 a cell) one rank measured 1.004 ± 0.014 (forty-sixth).
                        _ => 0,
                    },
                }
            })
            .collect();
        // Classes in the links' spare bits (or none, with one), else a byte per particle.
        let in_links = k <= LINK_CLASSES;
        let spare: Vec<u32> = if in_links {
            class.iter().map(|&c| (c as u32) << CLASS_SHIFT).collect()
        } else {
            vec![0; n]
        };
        let class = if in_links { Vec::new() } else { class };
        let mut c = CellList {
            nc,
            width,
            grids,
            k,
            reach,
            shapes,
            class,
            link: vec![
                Link {
                    coord: pack([0; 3]),
                    next: NIL
                };
                n
            ],
            periodic_z,
            bitmaps,
            plan_coarse: true,
            flips: FlipLog::new(),
            wide: std::cell::RefCell::new(WideCache::new()),
        };
        for (i, &spare) in spare.iter().enumerate() {
            c.link[i].coord = pack(c.coord_of(position(i))) | spare;
            c.insert(i);
        }
        Some(c)
    }

    /// `memory_bytes` of the grid `new` makes for n spheres of one diameter d in a box of edge
    /// l, sized as `new` sizes it (0 where `new` would make none: the box is too small).
    pub fn bytes_one_size(l: f64, n: usize, d: f64) -> usize {
        cells_per_edge(l, d, n, CELLS_PER_MEMBER).map_or(0, |nc| {
            let cells = (nc.min(MAX_CELLS_PER_EDGE) as usize).pow(3);
            4 * cells + std::mem::size_of::<Link>() * n
        })
    }

    pub fn memory_bytes(&self) -> usize {
        self.grids
            .iter()
            .map(|g| 4 * g.head.len() + 8 * g.occupied.len() + 4 * g.around.len())
            .sum::<usize>()
            + std::mem::size_of::<Link>() * self.link.len()
            + self.class.len()
            + self.wide.borrow().memory_bytes()
    }

    /// The size class of particle i (the index of its grid), for callers outside.
    pub fn class(&self, i: usize) -> usize {
        self.class_of(i)
    }

    /// The size class of particle i.
    #[inline(always)]
    fn class_of(&self, i: usize) -> usize {
        if self.k == 1 {
            0
        } else if self.k <= LINK_CLASSES {
            (self.link[i].coord >> CLASS_SHIFT) as usize
        } else {
            self.class[i] as usize
        }
    }

    /// Fine cell coordinate of a wrapped position, clamped into the box.
    #[inline]
    pub fn coord_of(&self, p: Vec3) -> [i32; 3] {
        let mut u = [0; 3];
        for k in 0..3 {
            u[k] = ((p[k] / self.width).floor() as i32).clamp(0, self.nc - 1);
        }
        u
    }

    /// Give the particles new numbers: particle `order[k]` becomes k (`inv` the inverse).
    /// Every list keeps its members in the same order.
    pub fn renumber(&mut self, order: &[u32], inv: &[u32]) {
        use super::ordering::permute_in_place;
        let map = |v: u32| if v == NIL { NIL } else { inv[v as usize] };
        if self.k > LINK_CLASSES {
            permute_in_place(&mut self.class, order, 1);
        }
        permute_in_place(&mut self.link, order, 1);
        for l in &mut self.link {
            l.next = map(l.next);
        }
        for g in &mut self.grids {
            for h in &mut g.head {
                *h = map(*h);
            }
        }
    }

    /// Ask for particle i's cell coordinate and list link, and its size class, ahead of use
    /// (with `AHEAD`, for a later event: `particles::prefetch_at`).
    #[inline(always)]
    pub fn prefetch<const AHEAD: bool>(&self, i: usize) {
        prefetch_at::<AHEAD, _>(&self.link, i);
        if self.k > LINK_CLASSES {
            prefetch_at::<AHEAD, _>(&self.class, i);
        }
    }

    /// The second stage of asking ahead (`World::step`) for a crossing of particle i along
    /// `axis` (`event` its kind, packed): ask for the heads (and with several sizes the
    /// occupancy bits) of its old and new cells in its own grid and of the new layers of cells
    /// its scans will visit, and keep those layers in `plan` for the third stage
    /// (`prefetch_planned_members`): the cell arithmetic done once for both, and prefetches
    /// without bounds checks (the asking ahead cost ~1 600 instructions an event at
    /// N = 3 × 10⁵, φ = 0.1, two thirds of them in these two stages; ~940 since:
    /// docs/PERFORMANCE.md, nineteenth session).
    #[inline]
    pub fn plan_crossing(&self, i: usize, axis: usize, up: bool, event: u16, plan: &mut ScanPlan) {
        if self.k == 1 {
            // The axis a constant in each copy: its two others and their strides then are too.
            return match axis {
                0 => self.plan_crossing_along::<0>(i, up, event, plan),
                1 => self.plan_crossing_along::<1>(i, up, event, plan),
                _ => self.plan_crossing_along::<2>(i, up, event, plan),
            };
        }
        plan.start(i, event);
        let a = self.class_of(i);
        let u = self.coord(i);
        let d = if up { 1 } else { -1 };
        let mut v = u;
        v[axis] += d;
        if !self.fine_for(a, a) {
            // The old and the new cell (ranges run low to high): asked for, not planned.
            let mut r = [[0, 0]; 3];
            r[axis] = if up { [0, 1] } else { [-1, 0] };
            self.plan_cells(a, u, r, None);
        }
        for b in 0..self.k {
            if self.fine_for(a, b) {
                match axis {
                    0 => self.plan_layer_fine::<0>(b, u, up, b == a, plan),
                    1 => self.plan_layer_fine::<1>(b, u, up, b == a, plan),
                    _ => self.plan_layer_fine::<2>(b, u, up, b == a, plan),
                }
            } else {
                // The word its scan starts from, whether or not the grid is planned.
                self.prefetch_around(b, v);
                if !self.plan_coarse && self.fine_for(a, a) {
                    // Not this grid (`set_plan_coarse`).
                    continue;
                }
                let layer = self.shape(a, b, Some((axis, up))).range;
                let flat = match axis {
                    0 => self.plan_block::<0>(b, v, layer, plan),
                    1 => self.plan_block::<1>(b, v, layer, plan),
                    _ => self.plan_block::<2>(b, v, layer, plan),
                };
                if !flat && !self.plan_block::<3>(b, v, layer, plan) && self.plan_cells(b, v, layer, Some(plan)) {
                    plan.wide = plan.wide.or(Some((b as u8, Shape::kind(Some((axis, up))) as u8)));
                }
            }
        }
    }

    /// As `plan_cells` with two size classes, where the cells of grid b covering the fine
    /// offsets `range` around u form a block of at most 3 per axis (with `FLAT` < 3, one
    /// along axis `FLAT`, as a crossing's layer is when its fine offsets along the axis, 1
    /// to R, fall in one coarse cell; else it takes the 27) and the plan has room: the
    /// block's 27 (9) cells appended, a smaller block's last row, column or plane repeated to fill them, so
    /// that the loops and the plan's length do not depend on the block's extent (a coin toss
    /// where a coarse grid's cells hold several fine ones, each a mispredicted branch). Two
    /// grids' 27 cells fill a plan; with more grids the padding would crowd out the others'
    /// cells. Returns whether it did.
    #[inline(always)]
    fn plan_block<const FLAT: usize>(&self, b: usize, u: [i32; 3], range: [[i32; 2]; 3], plan: &mut ScanPlan) -> bool {
        let grid = &self.grids[b];
        let c = grid.cover(u, range);
        let at = plan.len as usize;
        let n = if FLAT < 3 { 9 } else { 27 };
        if self.k != 2
            || c.iter().any(|r| r[1] - r[0] >= 3)
            || (FLAT < 3 && c[FLAT % 3][0] != c[FLAT % 3][1])
            || at + n > PLAN_CELLS
        {
            return false;
        }
        let ncu = grid.nc as usize;
        let three = |r: [i32; 2], stride: usize| {
            [
                grid.wrap(r[0]) * stride,
                grid.wrap((r[0] + 1).min(r[1])) * stride,
                grid.wrap(r[1]) * stride,
            ]
        };
        let w = [three(c[0], 1), three(c[1], ncu), three(c[2], ncu * ncu)];
        if FLAT < 3 {
            let (p, q) = ((FLAT + 1) % 3, (FLAT + 2) % 3);
            let cells = std::array::from_fn(|k| w[FLAT % 3][0] + w[p][k % 3] + w[q][k / 3]);
            self.plan_9(b, cells, plan);
        } else {
            self.plan_27(b, w, plan);
        }
        true
    }

    /// Append the 9 cells `cells` of grid b to `plan` (unless it is full) and ask for their
    /// heads (and occupancy bits).
    #[inline(always)]
    fn plan_9(&self, b: usize, cells: [usize; 9], plan: &mut ScanPlan) {
        let grid = &self.grids[b];
        let at = plan.len as usize;
        if let Some(slots) = plan.cells.get_mut(at..at + 9) {
            let tag = (b << PLAN_GRID_SHIFT) as u32;
            for (e, &c) in slots.iter_mut().zip(&cells) {
                *e = tag | c as u32;
            }
            plan.len += 9;
        } else {
            plan.full = true;
        }
        for c in cells {
            prefetch_ahead_at(&grid.head, c);
            if self.bitmaps {
                prefetch_ahead_at(&grid.occupied, c >> 6);
            }
        }
    }

    /// Append the 27 cells of grid b at x + y + z for x, y, z in `xs`, `ys`, `zs` (wrapped
    /// coordinates times their strides) to `plan` (unless it is full), and ask for the heads
    /// (and occupancy bits) of each row's two ends, which cover it (as in `plan_cells`).
    #[inline(always)]
    fn plan_27(&self, b: usize, [xs, ys, zs]: [[usize; 3]; 3], plan: &mut ScanPlan) {
        let grid = &self.grids[b];
        let at = plan.len as usize;
        let tag = (b << PLAN_GRID_SHIFT) as u32;
        let mut slots = plan.cells.get_mut(at..at + 27);
        for r in 0..9 {
            let base = zs[r / 3] + ys[r % 3];
            if let Some(slots) = slots.as_deref_mut() {
                for (e, x) in slots[3 * r..3 * r + 3].iter_mut().zip(xs) {
                    *e = tag | (base + x) as u32;
                }
            }
            for x in [xs[0], xs[2]] {
                prefetch_ahead_at(&grid.head, base + x);
                if self.bitmaps {
                    prefetch_ahead_at(&grid.occupied, (base + x) >> 6);
                }
            }
        }
        if slots.is_some() {
            plan.len += 27;
        } else {
            plan.full = true;
        }
    }

    /// Whether class a's partners of class b lie within one cell of b's grid, a fine one
    /// (the scans' and plans' fast path: with one size, and among a mixture's smallest).
    #[inline(always)]
    fn fine_for(&self, a: usize, b: usize) -> bool {
        self.reach[a * self.k + b] == 1 && self.grids[b].shift == 0
    }

    /// The second stage for a full scan of particle i (`plan_crossing`): the cells around it
    /// in every grid.
    #[inline]
    pub fn plan_around(&self, i: usize, event: u16, plan: &mut ScanPlan) {
        if self.k == 1 {
            return self.plan_around_one(i, event, plan);
        }
        plan.start(i, event);
        let a = self.class_of(i);
        let u = self.coord(i);
        for b in 0..self.k {
            if self.fine_for(a, b) {
                self.plan_around_fine(b, u, plan);
            } else {
                // The word its scan starts from, whether or not the grid is planned.
                self.prefetch_around(b, u);
                if !self.plan_coarse && self.fine_for(a, a) {
                    // Not this grid (`set_plan_coarse`).
                    continue;
                }
                let range = self.shape(a, b, None).range;
                if !self.plan_block::<3>(b, u, range, plan) && self.plan_cells(b, u, range, Some(plan)) {
                    plan.wide = plan.wide.or(Some((b as u8, Shape::kind(None) as u8)));
                }
            }
        }
    }

    /// Ask for what a search for the partners of a class-`a` particle at the wrapped position
    /// x reads first (a neighbour list's rebuild there, `shell_lists.rs`): in every grid the
    /// word of `around` and the heads and occupancy bits of the cells the search covers
    /// (`plan_cells`, addresses only).
    #[inline]
    pub fn prefetch_search_near(&self, a: usize, x: Vec3) {
        let u = self.coord_of(x);
        for b in 0..self.k {
            self.prefetch_around(b, u);
            self.plan_cells(b, u, self.shape(a, b, None).range, None);
        }
    }

    /// Ask for the word of `Grid::around` (if kept) of the cell of grid b holding fine
    /// coordinate u: a narrow scan of the grid from there reads it first (`scan_around`).
    #[inline(always)]
    fn prefetch_around(&self, b: usize, u: [i32; 3]) {
        let grid = &self.grids[b];
        if !grid.around.is_empty() {
            prefetch_ahead_at(&grid.around, grid.cell_index(grid.cell_of(u)));
        }
    }

    /// Ask for the list heads (not of a wide cover, below) and occupancy bits of the cells of
    /// grid b covering the fine offsets `range` around fine coordinate `u` (each row of cells along x is contiguous, so
    /// its two ends cover it), and add the cells to `plan` if they form a block of at most
    /// 3 × 3 × 3. Addresses only: nothing is read. Returns whether the cover was wider (a big
    /// sphere's small partners, in 7³ fine cells at σ1/σ2 = 4): the caller then keeps it as
    /// the plan's wide cover (`ScanPlan::wide`), too many cells to list, and only its
    /// occupancy bits are asked for: its heads span ~67 lines (49 rows of 7, some across two
    /// lines), of which ~32 hold the ~47 occupied cells' heads that stage three reads after
    /// the bits (`prefetch_wide_members`; at σ1/σ2 = 4, φ = 0.2, N = 10⁶). Leaving the rest
    /// unasked ran 1.010 times as fast there on average (four in-process alternations,
    /// 0.983–1.039; docs/PERFORMANCE.md, forty-fourth session): fewer lines and prefetches
    /// for the same work. A 3³ plan's heads are all asked for: stage three reading its bits
    /// first and then only the occupied cells' heads ran 0.87.
    #[inline]
    fn plan_cells(&self, b: usize, u: [i32; 3], range: [[i32; 2]; 3], mut plan: Option<&mut ScanPlan>) -> bool {
        let grid = &self.grids[b];
        let [xr, yr, zr] = grid.cover(u, range);
        let wide = [xr, yr, zr].iter().any(|r| r[1] - r[0] >= 3);
        if wide {
            plan = None;
        }
        let ncu = grid.nc as usize;
        let nx = (xr[1] - xr[0] + 1) as usize;
        let mut xs = [0usize; 3];
        if plan.is_some() {
            for (k, x) in xs.iter_mut().enumerate().take(nx) {
                *x = grid.wrap(xr[0] + k as i32);
            }
        }
        let ends = [grid.wrap(xr[0]), grid.wrap(xr[1])];
        for cz in zr[0]..=zr[1] {
            let z = grid.wrap(cz) * ncu;
            for cy in yr[0]..=yr[1] {
                let base = (z + grid.wrap(cy)) * ncu;
                for x in ends {
                    if !wide {
                        prefetch_ahead_at(&grid.head, base + x);
                    }
                    prefetch_ahead_at(&grid.occupied, (base + x) >> 6);
                }
                if let Some(plan) = plan.as_deref_mut() {
                    for &x in &xs[..nx] {
                        plan.push(b, base + x);
                    }
                }
            }
        }
        wide
    }

    /// The new layer of a crossing along `AXIS` in fine grid b, where i's partners of that
    /// class lie within one cell (R = 1: with one size, and among a mixture's smallest
    /// spheres): the 3 × 3 cells two cells from i's old cell u (the scan after the crossing
    /// reads the layer beyond its new cell), appended to `plan` and their heads (and
    /// occupancy bits) asked for; with `own` (b is i's own grid) its old and new cells' too.
    #[inline(always)]
    fn plan_layer_fine<const AXIS: usize>(&self, b: usize, u: [i32; 3], up: bool, own: bool, plan: &mut ScanPlan) {
        let grid = &self.grids[b];
        debug_assert_eq!(grid.shift, 0);
        let d = if up { 1 } else { -1 };
        let ncu = grid.nc as usize;
        let stride = [1, ncu, ncu * ncu];
        let (axis, p, q) = (AXIS, (AXIS + 1) % 3, (AXIS + 2) % 3);
        // (Written out: as a closure, LLVM left the wrapping out of line.)
        let (sa, sp, sq) = (stride[axis], stride[p], stride[q]);
        let (at_old, at_new, at_layer) = (
            grid.wrap(u[axis]) * sa,
            grid.wrap(u[axis] + d) * sa,
            grid.wrap(u[axis] + 2 * d) * sa,
        );
        let wp = [grid.wrap(u[p] - 1) * sp, grid.wrap(u[p]) * sp, grid.wrap(u[p] + 1) * sp];
        let wq = [grid.wrap(u[q] - 1) * sq, grid.wrap(u[q]) * sq, grid.wrap(u[q] + 1) * sq];
        if own {
            let centre = wp[1] + wq[1];
            for c in [at_old + centre, at_new + centre] {
                prefetch_ahead_at(&grid.head, c);
                if self.bitmaps {
                    prefetch_ahead_at(&grid.occupied, c >> 6);
                }
            }
        }
        self.plan_9(b, std::array::from_fn(|k| at_layer + wp[k % 3] + wq[k / 3]), plan);
    }

    /// `plan_crossing` with one grid, along `AXIS` (`plan_layer_fine`).
    #[inline(always)]
    fn plan_crossing_along<const AXIS: usize>(&self, i: usize, up: bool, event: u16, plan: &mut ScanPlan) {
        debug_assert!(self.k == 1);
        plan.start(i, event);
        self.plan_layer_fine::<AXIS>(0, self.coord(i), up, true, plan);
    }

    /// The 27 cells around fine coordinate u in fine grid b (R = 1, as `plan_layer_fine`),
    /// appended to `plan`, their heads (and occupancy bits) asked for.
    #[inline(always)]
    fn plan_around_fine(&self, b: usize, u: [i32; 3], plan: &mut ScanPlan) {
        let grid = &self.grids[b];
        debug_assert_eq!(grid.shift, 0);
        let ncu = grid.nc as usize;
        let around = |x: i32, stride: usize| {
            [
                grid.wrap(x - 1) * stride,
                grid.wrap(x) * stride,
                grid.wrap(x + 1) * stride,
            ]
        };
        self.plan_27(b, [around(u[0], 1), around(u[1], ncu), around(u[2], ncu * ncu)], plan);
    }

    /// `plan_around` with one grid: the 27 cells around i.
    #[inline(always)]
    fn plan_around_one(&self, i: usize, event: u16, plan: &mut ScanPlan) {
        debug_assert!(self.k == 1);
        plan.start(i, event);
        self.plan_around_fine(0, self.coord(i), plan);
    }

    /// The third stage from a plan (`plan_crossing`, `plan_around`): the first members of the
    /// planned cells that are occupied, their links and (through `ahead`) their data.
    #[inline]
    pub fn prefetch_planned_members(&self, plan: &ScanPlan, ahead: impl Fn(usize)) {
        if self.k > 1 {
            return self.prefetch_planned_in_grids(plan, ahead);
        }
        if plan.len == 9 {
            self.prefetch_planned::<9>(plan, ahead)
        } else {
            self.prefetch_planned::<27>(plan, ahead)
        }
    }

    /// `prefetch_planned_members` with several grids: each planned cell tagged with its grid.
    /// With two, as `prefetch_planned`: every planned cell's head read, an empty one standing
    /// for the plan's own particle, without a branch per cell.
    #[inline]
    fn prefetch_planned_in_grids(&self, plan: &ScanPlan, ahead: impl Fn(usize)) {
        if self.k == 2 {
            let heads = [&self.grids[0].head[..], &self.grids[1].head[..]];
            for &e in &plan.cells[..plan.len as usize] {
                let (b, c) = ScanPlan::entry(e);
                let h = heads[b & 1][c];
                let j = std::hint::select_unpredictable(h == NIL, plan.particle, h) as usize;
                prefetch_ahead_at(&self.link, j);
                ahead(j);
            }
            if let Some((b, kind)) = plan.wide {
                self.prefetch_wide_members(plan.particle as usize, b as usize, kind as usize, &ahead);
            }
            return;
        }
        let mut m = 0u64;
        for (k, &e) in plan.cells[..plan.len as usize].iter().enumerate() {
            let (b, c) = ScanPlan::entry(e);
            m |= ((self.grids[b].occupied[c >> 6] >> (c & 63)) & 1) << k;
        }
        while m != 0 {
            let k = m.trailing_zeros() as usize;
            m &= m - 1;
            let (b, c) = ScanPlan::entry(plan.cells[k]);
            let j = self.grids[b].head[c] as usize;
            prefetch_ahead_at(&self.link, j);
            ahead(j);
        }
    }

    /// Stage three for a wide cover (`ScanPlan::wide`) of particle i's scan of grid b, of
    /// shape kind `kind`: its occupied cells listed (`occupied_wide`, from the bits stage two
    /// asked for) and kept (`wide_cache.rs`), their heads read (cache misses, overlapping one another: stage
    /// two did not ask for them, `plan_cells`), and their first members' links and (through
    /// `ahead`) data asked for, as the scan itself would (`scan_wide`), which takes the listing
    /// kept here if it is still right then (`kept_listing`). A big sphere's full scan
    /// after a collision had cost ~4 300 cycles more at N = 10⁶ than at N = 10³ (its small
    /// partners' links and records from DRAM); with this the σ1/σ2 = 4 mixture ran 1.025
    /// times as fast there (in-process alternation, docs/PERFORMANCE.md, thirty-sixth
    /// session).
    #[inline(never)]
    fn prefetch_wide_members(&self, i: usize, b: usize, kind: usize, ahead: &impl Fn(usize)) {
        let grid = &self.grids[b];
        let crossing = (kind > 0).then(|| ((kind - 1) / 2, (kind - 1) % 2 == 1));
        let shape = self.shape(self.class_of(i), b, crossing);
        let mut u = self.coord(i);
        if let Some((axis, up)) = crossing {
            // The scan after the crossing, from the new cell.
            u[axis] += if up { 1 } else { -1 };
        }
        let cover = grid.cover(u, shape.range);
        let mut kept = self.wide.borrow_mut();
        let listing = kept.start(self.wide_key(grid, shape, cover), self.flips.count());
        self.for_each_wide_batch(grid, cover, shape, |cells, offs, homes| {
            for &c in cells {
                let j = grid.head[c as usize] as usize;
                prefetch_ahead_at(&self.link, j);
                ahead(j);
            }
            listing.append(cells, offs, homes);
        });
    }

    /// What a listing of `cover` of `grid` for `shape` is kept under (`wide_cache.rs`): the
    /// grid and the shape by their places in `grids` and `shapes`, which they are borrowed
    /// from.
    #[inline(always)]
    fn wide_key(&self, grid: &Grid, shape: &Shape, cover: [[i32; 2]; 3]) -> Key {
        let place = |p: usize, base: usize, size: usize| (p - base) / size;
        Key {
            grid: place(
                grid as *const Grid as usize,
                self.grids.as_ptr() as usize,
                std::mem::size_of::<Grid>(),
            ),
            shape: place(
                shape as *const Shape as usize,
                self.shapes.as_ptr() as usize,
                std::mem::size_of::<Shape>(),
            ),
            cover,
        }
    }

    /// Whether cell index c of `grid` (wrapped) may lie in `cover` (unwrapped): along each
    /// axis its coordinate is within the cover's span modulo the grid's edge.
    #[inline]
    fn cover_may_hold(grid: &Grid, cover: [[i32; 2]; 3], c: usize) -> bool {
        let n = grid.nc as usize;
        let u = [c % n, c / n % n, c / (n * n)];
        (0..3).all(|k| (u[k] as i32 - cover[k][0]).rem_euclid(grid.nc) <= cover[k][1] - cover[k][0])
    }

    /// The occupied cells of a wide `cover` (`occupied_wide`), handed to `batch` as slices of
    /// their indices, offsets in the cover and packed homes, some `BATCH` at a time.
    #[inline(always)]
    fn for_each_wide_batch(
        &self,
        grid: &Grid,
        cover: [[i32; 2]; 3],
        shape: &Shape,
        mut batch: impl FnMut(&[u32], &[u32], &[u32]),
    ) {
        let mut cells = [0u32; WIDE];
        let mut offs = [0u32; WIDE];
        let mut homes = [0u32; WIDE];
        // Where the listing resumes: the next cell of `cover`, as (z, y, x).
        let mut at = [cover[2][0], cover[1][0], cover[0][0]];
        loop {
            let (n, more) = self.occupied_wide(grid, cover, shape, &mut at, (&mut cells, &mut offs, &mut homes));
            batch(&cells[..n], &offs[..n], &homes[..n]);
            if !more {
                break;
            }
        }
    }

    /// `prefetch_planned_members` of a plan of `LEN` cells, without a branch per cell: each
    /// cell's head read (the second stage asked for them all), an empty cell's `NIL` replaced
    /// by the plan's own particle, whose link and record are in cache already, so that its
    /// prefetches cost no miss. Gathering the occupancy bits first and walking the occupied
    /// cells' heads cost a mispredicted loop exit a plan (callgrind at N = 2.5 × 10⁵,
    /// docs/PERFORMANCE.md, thirty-second session).
    #[inline(always)]
    fn prefetch_planned<const LEN: usize>(&self, plan: &ScanPlan, ahead: impl Fn(usize)) {
        let grid = &self.grids[0];
        for &c in &plan.cells[..LEN] {
            let h = grid.head[c as usize];
            let j = std::hint::select_unpredictable(h == NIL, plan.particle, h) as usize;
            prefetch_ahead_at(&self.link, j);
            ahead(j);
        }
    }

    /// Whether the scan plans of a class whose own grid is the fine one (a mixture's small
    /// spheres, whose partners there lie within one cell) take in the coarser grids too
    /// (their big partners' cells, whose first members stage three then asks for). Hints
    /// only: on or off, the dynamics is the same. Which pays depends on the machine
    /// (`autotune`): the coarse grids' lists and records are few (1.5 % of the records at
    /// σ1/σ2 = 4 and equal volume fractions) and may stay in the last-level cache.
    pub fn set_plan_coarse(&mut self, on: bool) {
        self.plan_coarse = on;
    }

    /// Whether `set_plan_coarse` has anything to switch: some class's own grid is the fine
    /// one and there are coarser grids.
    pub fn plans_coarse_grids(&self) -> bool {
        self.k > 1 && (0..self.k).any(|a| self.fine_for(a, a)) && self.grids.iter().any(|g| g.shift > 0)
    }

    /// Number of size classes (one grid each).
    pub fn classes(&self) -> usize {
        self.k
    }

    /// Fine cell coordinate of particle i.
    #[inline]
    pub fn coord(&self, i: usize) -> [i32; 3] {
        unpack(self.link[i].coord)
    }

    /// Particle i's grid and the index of its cell there.
    #[inline(always)]
    fn slot(&self, i: usize) -> (usize, usize) {
        let c = self.class_of(i);
        let grid = &self.grids[c];
        (c, grid.cell_index(grid.cell_of(self.coord(i))))
    }

    fn insert(&mut self, i: usize) {
        let (g, s) = self.slot(i);
        self.insert_at(i, g, s);
    }

    /// Insert i into the list of cell s of grid g (its slot).
    #[inline(always)]
    fn insert_at(&mut self, i: usize, g: usize, s: usize) {
        let grid = &mut self.grids[g];
        let was = grid.head[s];
        self.link[i].next = was;
        grid.head[s] = i as u32;
        if self.bitmaps {
            grid.occupied[s >> 6] |= 1 << (s & 63);
            if was == NIL {
                self.flips.push(g, s);
                if !grid.around.is_empty() {
                    grid.mark_around(s, true, self.periodic_z);
                }
            }
        }
    }

    /// Unlink particle i from the list of its cell s in grid g (its `slot`) by walking the list
    /// from its head. The lists are short (below one member on average in a grid of one size
    /// up to φ ≈ 0.5), so the walk is mostly the head alone; a backward link would cost 4 bytes
    /// per particle and a further random write at every insert and remove.
    #[inline(always)]
    fn remove_at(&mut self, i: usize, g: usize, s: usize) {
        let n = self.link[i].next;
        let h = self.grids[g].head[s];
        if h == i as u32 {
            let grid = &mut self.grids[g];
            grid.head[s] = n;
            if n == NIL && self.bitmaps {
                self.flips.push(g, s);
                grid.occupied[s >> 6] &= !(1 << (s & 63));
                if !grid.around.is_empty() {
                    grid.mark_around(s, false, self.periodic_z);
                }
            }
            return;
        }
        let mut p = h;
        loop {
            debug_assert!(p != NIL, "particle {i} is not in its cell's list");
            let q = self.link[p as usize].next;
            if q == i as u32 {
                self.link[p as usize].next = n;
                return;
            }
            p = q;
        }
    }

    /// Set particle i's fine coordinate (`representable`), moving it between the cell lists of
    /// its grid if needed.
    #[inline]
    pub fn set_coord(&mut self, i: usize, u: [i32; 3]) {
        let (g, old) = self.slot(i);
        let grid = &self.grids[g];
        // The class bits stay.
        let packed = pack(u) | self.link[i].coord & !COORD_BITS_MASK;
        let new = grid.cell_index(grid.cell_of(u));
        if new != old {
            self.remove_at(i, g, old);
            self.link[i].coord = packed;
            self.insert_at(i, g, new);
        } else {
            self.link[i].coord = packed;
        }
    }

    /// Reset particle i's coordinate from its wrapped position.
    #[inline]
    pub fn relocate(&mut self, i: usize, p: Vec3) {
        let u = self.coord_of(p);
        self.set_coord(i, u);
    }

    /// Call `f(j, shift)` for every possible partner j of particle i (j = i included), with
    /// `shift` the periodic image displacement to add to j's position.
    #[inline]
    pub fn for_each_neighbour(&self, i: usize, l: f64, mut f: impl FnMut(usize, Vec3)) {
        self.for_each_neighbour_ahead(i, l, |_| {}, &mut f);
    }

    /// As `for_each_neighbour`, with `ahead(j)` called before any partner is visited for the
    /// first member j of every occupied cell, and for later members as far as `Grid::ranks`
    /// says (in grids whose heads exceed `PREFETCH_ABOVE` only): the caller asks for j's data
    /// there.
    #[inline(always)]
    pub fn for_each_neighbour_ahead(&self, i: usize, l: f64, ahead: impl Fn(usize), f: &mut impl Visit) {
        if self.k == 1 {
            // One size: R = 1 (the cells are at least one diameter wide), as a constant.
            self.for_each_in_fine(i, 0, l, [[-1, 1]; 3], &ahead, f);
            return;
        }
        let a = self.class_of(i);
        for b in 0..self.k {
            let reach = self.reach[a * self.k + b];
            if reach == 1 && self.grids[b].shift == 0 {
                self.for_each_in_fine(i, b, l, [[-1, 1]; 3], &ahead, f);
            } else {
                self.for_each_in(i, b, l, self.shape(a, b, None), &ahead, f);
            }
        }
    }

    /// The scan of class b for class-a partners: full, or after a crossing.
    #[inline(always)]
    fn shape(&self, a: usize, b: usize, crossing: Option<(usize, bool)>) -> &Shape {
        &self.shapes[(a * self.k + b) * SHAPE_KINDS + Shape::kind(crossing)]
    }

    /// The partners that became neighbours when particle i moved one fine cell along `axis` (up
    /// or down): in each class b, those in the layer of fine cells that the move brought into
    /// the relation (`Shape`; with R_ab = 1 the plane at distance 1 on that side). `ahead` as
    /// in `for_each_neighbour_ahead`.
    #[inline(always)]
    pub fn for_each_in_new_layer(
        &self,
        i: usize,
        (axis, up): (usize, bool),
        l: f64,
        ahead: impl Fn(usize),
        f: &mut impl Visit,
    ) {
        let d = if up { 1 } else { -1 };
        if self.k == 1 {
            let mut r = [[-1, 1]; 3];
            r[axis] = [d, d];
            self.for_each_in_fine(i, 0, l, r, &ahead, f);
            return;
        }
        let a = self.class_of(i);
        for b in 0..self.k {
            let reach = self.reach[a * self.k + b];
            if reach == 1 && self.grids[b].shift == 0 {
                let mut r = [[-1, 1]; 3];
                r[axis] = [d, d];
                self.for_each_in_fine(i, b, l, r, &ahead, f);
            } else {
                self.for_each_in(i, b, l, self.shape(a, b, Some((axis, up))), &ahead, f);
            }
        }
    }

    /// Offer f the class-b partners of i that `shape` admits: when they lie in at most
    /// 3 × 3 × 3 cells of b's grid (the common case), through `scan_around` if those are
    /// within one cell of i's there (at σ1/σ2 = 4 always), else `scan`; else `scan_wide` (a
    /// big sphere's small partners lie in 7³ fine cells at σ1/σ2 = 4).
    #[inline(always)]
    fn for_each_in(&self, i: usize, b: usize, l: f64, shape: &Shape, ahead: &impl Fn(usize), f: &mut impl Visit) {
        let grid = &self.grids[b];
        let ui = self.coord(i);
        let cover = grid.cover(ui, shape.range);
        if cover.iter().all(|r| r[1] - r[0] < 3) {
            // A fine grid's shapes (R_ab ≥ 2 where `for_each_in_fine` does not apply) cover
            // 5 cells or more along each axis: the wide scan's.
            debug_assert!(grid.shift > 0);
            let c = grid.cell_of(ui);
            if !grid.around.is_empty() && (0..3).all(|k| cover[k][0] >= c[k] - 1 && cover[k][1] <= c[k] + 1) {
                self.scan_around(grid, ui, shape, cover, l, ahead, f);
            } else {
                self.scan::<true>(grid, ui, Some(shape), cover, l, ahead, f);
            }
        } else {
            self.scan_wide(grid, ui, shape, cover, l, ahead, f);
        }
    }

    /// The scan of the fine cells `range` around i in class b's grid of fine cells (with
    /// R_ab = 1: with one size, and among the small spheres of a mixture), the range a
    /// constant, which the scan's loops unroll with.
    #[inline(always)]
    fn for_each_in_fine(
        &self,
        i: usize,
        b: usize,
        l: f64,
        range: [[i32; 2]; 3],
        ahead: &impl Fn(usize),
        f: &mut impl Visit,
    ) {
        debug_assert_eq!(self.grids[b].shift, 0);
        let ui = self.coord(i);
        let cover = [0, 1, 2].map(|k| [ui[k] + range[k][0], ui[k] + range[k][1]]);
        self.scan::<false>(&self.grids[b], ui, None, cover, l, ahead, f);
    }

    /// Scan of at most 3 × 3 × 3 cells of `grid` (`cover`). In a grid coarser than the fine
    /// one (`COARSE`), its members are filtered by `shape`; a fine grid's 3³ cells are all
    /// partners' (R = 1: a `Shape` of R_ab ≥ 2 covers 5 cells or more along an axis, a wide
    /// scan). `COARSE` is a constant so that a coarse scan leaves out the fine one's per-cell
    /// image shifts and packed coordinates (its walk works out each member's own): ~120 of
    /// the ~900–1 200 instructions of a small sphere's scan of the big spheres' grid, −2.3 %
    /// of the σ1/σ2 = 4 mixture's (callgrind). Since `scan_around` that scan comes here only
    /// when its cover reaches beyond one cell of i's.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn scan<const COARSE: bool>(
        &self,
        grid: &Grid,
        ui: [i32; 3],
        shape: Option<&Shape>,
        cover: [[i32; 2]; 3],
        l: f64,
        ahead: &impl Fn(usize),
        f: &mut impl Visit,
    ) {
        debug_assert!(!COARSE || self.bitmaps);
        let nc = grid.nc;
        let ncu = nc as usize;
        let bit = |slot: usize| -> u32 { ((grid.occupied[slot >> 6] >> (slot & 63)) & 1) as u32 };
        // Pass 1, without branches on the data: one bit per visited cell (up to 27) telling
        // whether its list is occupied (from its occupancy bit, or with one size from its
        // head); most are not at low density, and branching on each would cost a mispredicted
        // branch per cell.
        let [xr, yr, zr] = cover;
        let (nx, ny) = ((xr[1] - xr[0] + 1) as usize, (yr[1] - yr[0] + 1) as usize);
        // k / d for k < 27 and d = 1, 2, 3 as (k · ⌈256/d⌉) >> 8, without a division (the
        // extent of a scan is known only at run time).
        let recip = |d: usize| [0, 256, 128, 86][d];
        let (rx, ry) = (recip(nx), recip(ny));
        let div = |k: usize, r: usize| (k * r) >> 8;
        // Per axis, the covered cells wrapped into the grid and their image shifts, worked
        // out once without a branch on whether the scan meets the box's edge.
        let (xa, ya, za) = (Run::new(xr[0], nc, l), Run::new(yr[0], nc, l), Run::new(zr[0], nc, l));
        let xw = xa.wrapped;
        // A row's cells are adjacent in memory unless it wraps around the box: then their
        // bits are taken together (`occupancy`).
        let contiguous = xw[nx - 1] == xw[0] + nx - 1;
        let mut row = [usize::MAX; 9];
        let mut mask: u32 = 0;
        let mut bitpos = 0;
        for (iz, cz) in (zr[0]..=zr[1]).enumerate() {
            let z_ok = self.periodic_z || (0..nc).contains(&cz);
            for iy in 0..ny {
                let r = iz * ny + iy;
                let base = (za.wrapped[iz] * ncu + ya.wrapped[iy]) * ncu;
                row[r] = base;
                // Coarse grids exist with several sizes only, which keep the bits.
                if !COARSE && !self.bitmaps {
                    for (k, &x) in xw[..nx].iter().enumerate() {
                        let occ = (grid.head[base + x] != NIL) as u32 & z_ok as u32;
                        mask |= occ << (bitpos + k);
                    }
                } else if contiguous {
                    let occ = occupancy(&grid.occupied, base + xw[0], nx) as u32;
                    mask |= if z_ok { occ } else { 0 } << bitpos;
                } else {
                    for (k, &x) in xw[..nx].iter().enumerate() {
                        let occ = if z_ok { bit(base + x) } else { 0 };
                        mask |= occ << (bitpos + k);
                    }
                }
                bitpos += nx;
            }
        }
        // The occupied cells' list heads, asked for together (each a cache miss at large N;
        // without bitmaps they were read for the mask).
        let mut m = if grid.prefetch_heads && self.bitmaps { mask } else { 0 };
        while m != 0 {
            let k = m.trailing_zeros() as usize;
            m &= m - 1;
            let r = div(k, rx);
            super::particles::prefetch(&grid.head[row[r] + xw[k - r * nx]]);
        }
        // Then the first members' links and data, together (each behind its head's miss).
        let mut m = if grid.prefetch_heads { mask } else { 0 };
        let mut firsts = [0u32; 27];
        let mut nf = 0;
        while m != 0 {
            let k = m.trailing_zeros() as usize;
            m &= m - 1;
            let r = div(k, rx);
            let j = grid.head[row[r] + xw[k - r * nx]];
            // An occupied bit means a non-empty list.
            debug_assert!(j != NIL);
            super::particles::prefetch(&self.link[j as usize]);
            ahead(j as usize);
            firsts[nf] = j;
            nf += 1;
        }
        self.prefetch_ranks(grid, &mut firsts[..nf], ahead);
        // Pass 2: the occupied cells only.
        while mask != 0 {
            let k = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            let r = div(k, rx);
            let ix = k - r * nx;
            let iz = div(r, ry);
            let iy = r - iz * ny;
            let cu = [xr[0] + ix as i32, yr[0] + iy as i32, zr[0] + iz as i32];
            let head = grid.head[row[r] + xw[ix]];
            match shape {
                Some(shape) if COARSE => self.walk(grid, head, cu, ui, shape, l, f),
                _ => {
                    debug_assert!(!COARSE && grid.shift == 0 && shape.is_none());
                    let home = xa.packed[ix] | ya.packed[iy] << COORD_BITS | za.packed[iz] << (2 * COORD_BITS);
                    let shift = [xa.shift[ix], ya.shift[iy], za.shift[iz]];
                    self.walk_fine(head, cu, (home, shift), grid, l, f);
                }
            }
        }
    }

    /// Scan of the cells `cover` of a coarse `grid` (at most 3 × 3 × 3) within one cell of i's
    /// cell there (a small sphere's partners among the big spheres at σ1/σ2 = 4): the occupied
    /// ones from `Grid::around` of i's cell in one word, then as `scan`. The same cells in the
    /// same order as `scan`, without its rows of occupancy bits (4–9 a scan): −5.3 % of the
    /// σ1/σ2 = 4 mixture's instructions (callgrind, N = 10⁵), 1.08 and 1.11 times as fast at
    /// N = 10³ and 3.2 × 10⁴, 1.01–1.03 at N = 10⁶ with the word asked for in the plans
    /// (`prefetch_around`; without, 0.98–0.99: the words, 4 bytes a cell, leave the L2 cache
    /// there; docs/PERFORMANCE.md, thirty-seventh session).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn scan_around(
        &self,
        grid: &Grid,
        ui: [i32; 3],
        shape: &Shape,
        cover: [[i32; 2]; 3],
        l: f64,
        ahead: &impl Fn(usize),
        f: &mut impl Visit,
    ) {
        let c = grid.cell_of(ui);
        let ncu = grid.nc as usize;
        // Per axis, the wrapped coordinates of the cells at offsets −1, 0 and 1 (nc ≥ 3).
        let w3 = |x: i32| {
            let w = grid.wrap(x);
            [
                if w == 0 { ncu - 1 } else { w - 1 },
                w,
                if w + 1 == ncu { 0 } else { w + 1 },
            ]
        };
        let (xw, yw, zw) = (w3(c[0]), w3(c[1]), w3(c[2]));
        // The cover's offsets along each axis as a 3-bit set (bit e + 1 for offset e).
        let axis = |k: usize| ((1u32 << (cover[k][1] - cover[k][0] + 1)) - 1) << (cover[k][0] - c[k] + 1);
        let index = |b: u32| {
            let b = b as usize;
            (zw[b / 9] * ncu + yw[b / 3 % 3]) * ncu + xw[b % 3]
        };
        let mut mask = grid.around[(zw[1] * ncu + yw[1]) * ncu + xw[1]]
            & AROUND_BOX[(axis(0) | axis(1) << 3 | axis(2) << 6) as usize];
        if grid.prefetch_heads {
            self.prefetch_lists::<27>(grid, set_bits(mask).map(index), ahead);
        }
        while mask != 0 {
            let b = mask.trailing_zeros();
            mask &= mask - 1;
            let cu = [
                c[0] + (b % 3) as i32 - 1,
                c[1] + (b / 3 % 3) as i32 - 1,
                c[2] + (b / 9) as i32 - 1,
            ];
            self.walk(grid, grid.head[index(b)], cu, ui, shape, l, f);
        }
    }

    /// Offer the members of fine-grid list `j` (visited as the cell of unwrapped coordinate
    /// `cu`) to f with their periodic images. `home` is the cell's wrapped coordinate, packed,
    /// and the image shift of a member there: every member in the box has it, and only those
    /// in flight beyond an edge since their last collision (unwrapped elsewhere) need their own.
    #[inline(always)]
    fn walk_fine(&self, mut j: u32, cu: [i32; 3], home: (u32, Vec3), grid: &Grid, l: f64, f: &mut impl Visit) {
        while j != NIL {
            let Link { coord, next } = self.link[j as usize];
            let shift = if coord & COORD_BITS_MASK == home.0 {
                home.1
            } else {
                // Without a branch per axis: at N = 10³ members in flight beyond an edge are
                // common, and which axis they crossed is a coin toss.
                let uf = unpack(coord);
                [
                    grid.image_exact(cu[0] - uf[0], l),
                    grid.image_exact(cu[1] - uf[1], l),
                    grid.image_exact(cu[2] - uf[2], l),
                ]
            };
            f.visit(j as usize, shift);
            j = next;
        }
    }

    /// Ask for the heads of the occupied cells `cells` of `grid` together (each a cache miss at
    /// large N), then their first members' links and (through `ahead`) data together (each
    /// behind its head's miss), then the further members as far as `prefetch_ranks` goes. At
    /// most N cells.
    #[inline(always)]
    fn prefetch_lists<const N: usize>(
        &self,
        grid: &Grid,
        cells: impl Iterator<Item = usize> + Clone,
        ahead: &impl Fn(usize),
    ) {
        for c in cells.clone() {
            super::particles::prefetch(&grid.head[c]);
        }
        let mut firsts = [0u32; N];
        let mut nf = 0;
        for c in cells {
            let j = grid.head[c];
            // An occupied bit means a non-empty list.
            debug_assert!(j != NIL);
            super::particles::prefetch(&self.link[j as usize]);
            ahead(j as usize);
            firsts[nf] = j;
            nf += 1;
        }
        self.prefetch_ranks(grid, &mut firsts[..nf], ahead);
    }

    /// Ask for the further members of the lists whose first members are `firsts` (their links
    /// already asked for), a rank of all lists at a time, `grid.ranks` ranks deep: each rank
    /// waits for the one before, and dense lists would otherwise be walked one miss after
    /// another. Overwrites `firsts`.
    #[inline(always)]
    fn prefetch_ranks(&self, grid: &Grid, firsts: &mut [u32], ahead: &impl Fn(usize)) {
        let mut nf = firsts.len();
        for _ in 0..grid.ranks {
            let mut nn = 0;
            for q in 0..nf {
                let n = self.link[firsts[q] as usize].next;
                if n != NIL {
                    super::particles::prefetch(&self.link[n as usize]);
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
    }

    /// Scan of any block of cells of `grid` (`cover`, of `shape`'s range): its occupied cells
    /// are collected, `BATCH` at a time (`occupied_wide`, in a fine grid only those `shape`
    /// admits), and their heads and first members asked for together before they are walked.
    /// Where stage three of asking ahead listed the cover an event before and none of its
    /// cells has flipped since (`kept_listing`), its listing is walked instead (99 % of the
    /// σ1/σ2 = 4 mixture's wide scans at N = 10⁶, which then ran 1.019 ± 0.007, 1.051 ± 0.012
    /// and 1.008 ± 0.011 times as fast: in-process alternation, docs/PERFORMANCE.md,
    /// forty-fifth session).
    #[inline(never)]
    #[allow(clippy::too_many_arguments)]
    fn scan_wide(
        &self,
        grid: &Grid,
        ui: [i32; 3],
        shape: &Shape,
        cover: [[i32; 2]; 3],
        l: f64,
        ahead: &impl Fn(usize),
        f: &mut impl Visit,
    ) {
        // Cell indices and their coordinates, packed as offsets from `lo` (`pack_offsets`).
        let lo = [cover[0][0], cover[1][0], cover[2][0]];
        let mut batch = |cells: &[u32], offs: &[u32], homes: &[u32]| {
            if grid.prefetch_heads {
                self.prefetch_lists::<WIDE>(grid, cells.iter().map(|&c| c as usize), ahead);
            }
            for ((&c, &o), &home) in cells.iter().zip(offs).zip(homes) {
                let cu = [
                    lo[0] + (o & OFFSET_MASK) as i32,
                    lo[1] + (o >> OFFSET_BITS & OFFSET_MASK) as i32,
                    lo[2] + (o >> (2 * OFFSET_BITS)) as i32,
                ];
                let head = grid.head[c as usize];
                if grid.shift == 0 {
                    let w = unpack(home);
                    let shift = [
                        grid.image_exact(cu[0] - w[0], l),
                        grid.image_exact(cu[1] - w[1], l),
                        grid.image_exact(cu[2] - w[2], l),
                    ];
                    self.walk_fine(head, cu, (home, shift), grid, l, f);
                } else {
                    self.walk(grid, head, cu, ui, shape, l, f);
                }
            }
        };
        if let Some(listing) = self.kept_listing(grid, shape, cover) {
            for (cells, offs, homes) in listing.chunks(WIDE) {
                batch(cells, offs, homes);
            }
            return;
        }
        self.for_each_wide_batch(grid, cover, shape, batch);
    }

    /// Stage three's listing of `cover` of `grid` for `shape` (`prefetch_wide_members`) if no
    /// cell of the cover has become empty or occupied since: the cells, in the order, that
    /// `occupied_wide` would list now (`wide_cache.rs`).
    #[inline]
    fn kept_listing(&self, grid: &Grid, shape: &Shape, cover: [[i32; 2]; 3]) -> Option<std::cell::Ref<'_, Listing>> {
        let key = self.wide_key(grid, shape, cover);
        let unflipped = |listing: &&Listing| {
            self.flips.none_since(listing.stamp(), |g, c| {
                g == key.grid && Self::cover_may_hold(grid, cover, c)
            })
        };
        std::cell::Ref::filter_map(self.wide.borrow(), |kept| kept.find(&key).filter(unflipped)).ok()
    }

    /// Offer the members of list `j` (visited as the cell of unwrapped coordinate `cu` in
    /// `grid`, coarser than the fine one; `walk_fine` walks those) that `shape` admits at their
    /// fine offsets from ui to f, with their periodic images.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn walk(&self, grid: &Grid, mut j: u32, cu: [i32; 3], ui: [i32; 3], shape: &Shape, l: f64, f: &mut impl Visit) {
        let s = grid.shift;
        debug_assert!(s > 0, "fine grids are walked by walk_fine");
        while j != NIL {
            let Link { coord, next } = self.link[j as usize];
            let uf = unpack(coord);
            // (cu − j's cell) is a multiple of nc: the image index per axis.
            let q = [cu[0] - (uf[0] >> s), cu[1] - (uf[1] >> s), cu[2] - (uf[2] >> s)];
            // Coarse cells, few to the box at small N: images are common, and whether a
            // member qualifies is a coin toss; one branch for both.
            let d = [0, 1, 2].map(|k| uf[k] + (q[k] << s) - ui[k]);
            if shape.holds(d) {
                let shift = [
                    grid.image_exact(q[0], l),
                    grid.image_exact(q[1], l),
                    grid.image_exact(q[2], l),
                ];
                f.visit(j as usize, shift);
            }
            j = next;
        }
    }

    /// The next occupied cells of `cover` from row `at` on (z, y; x at the row's start), at
    /// least `BATCH` of them unless the cover ends first, into `cells` (their indices), `offs`
    /// (their coordinates as offsets in `cover`) and `homes` (their wrapped coordinates,
    /// packed); returns how many, and whether cells are left (then `at` is where to resume).
    /// The bits of as many rows as fit are gathered into one word before its occupied cells
    /// are listed: a loop over each row's few occupied cells was a mispredicted exit per row,
    /// 8 % of a σ1/σ2 = 4 mixture's mispredicted branches (callgrind, N = 10³). In a fine grid
    /// (whose cover is `shape`'s range around i) only the cells `shape` admits are listed, and
    /// rows without any are not read.
    #[inline(never)]
    #[allow(clippy::type_complexity)]
    fn occupied_wide(
        &self,
        grid: &Grid,
        cover: [[i32; 2]; 3],
        shape: &Shape,
        at: &mut [i32; 3],
        (cells, offs, homes): (&mut [u32; WIDE], &mut [u32; WIDE], &mut [u32; WIDE]),
    ) -> (usize, bool) {
        debug_assert!(self.bitmaps, "wide scans (several sizes) read occupancy bits");
        let [xr, yr, zr] = cover;
        let nx = (xr[1] - xr[0] + 1) as usize;
        if nx > 64 {
            return self.occupied_long_rows(grid, cover, shape, at, (cells, offs, homes));
        }
        let ny = (yr[1] - yr[0] + 1) as usize;
        let fine = grid.shift == 0;
        debug_assert!(!fine || shape.rows.len() == ny * (zr[1] - zr[0] + 1) as usize);
        let nc = grid.nc;
        let ncu = nc as usize;
        let nz = (zr[1] - zr[0] + 1) as usize;
        let w0 = grid.wrap(xr[0]);
        if fine && nx <= 16 && ny <= 16 && nz <= 16 && w0 + nx <= ncu && (self.periodic_z || (zr[0] >= 0 && zr[1] < nc))
        {
            return Self::occupied_wide_fine(grid, cover, shape, at, (cells, offs, homes), w0);
        }
        let wrap = |x: i32| grid.wrap(x);
        // The cover's columns, the same in every row: each one's wrapped x, and the runs of
        // columns adjacent in memory (one, or two where the rows wrap around the box).
        let mut wx = [0u32; 64];
        let mut runs = [(0usize, 0usize, 0usize); 64];
        let (mut nr, mut c, mut w) = (0, 0, wrap(xr[0]));
        while c < nx {
            let len = (nx - c).min(ncu - w);
            runs[nr] = (w, len, c);
            nr += 1;
            for k in 0..len {
                wx[c + k] = (w + k) as u32;
            }
            c += len;
            w = 0;
        }
        let per_word = 64 / nx;
        // k / nx as (k · ⌈2¹⁶/nx⌉) >> 16, exact for k < 64 (`list_word`).
        let magic = 65536usize.div_ceil(nx);
        // Per row of the word: its cells' base index, wrapped (y, z) packed, and (y, z) offsets.
        let mut base = [0usize; 64];
        let mut home = [0u32; 64];
        let mut oyz = [0u32; 64];
        let mut n = 0;
        let [mut cz, mut cy, _] = *at;
        loop {
            let mut word = 0u64;
            let mut rows = 0;
            while rows < per_word && cz <= zr[1] {
                if !self.periodic_z && !(0..nc).contains(&cz) {
                    (cy, cz) = (yr[0], cz + 1);
                    continue;
                }
                let keep = if fine {
                    shape.rows[(cy - yr[0]) as usize + (cz - zr[0]) as usize * ny]
                } else {
                    u64::MAX
                };
                if keep == 0 {
                    cy += 1;
                    if cy > yr[1] {
                        (cy, cz) = (yr[0], cz + 1);
                    }
                    continue;
                }
                let (wy, wz) = (wrap(cy), wrap(cz));
                let b = (wz * ncu + wy) * ncu;
                let mut bits = 0u64;
                for &(w, len, c) in &runs[..nr] {
                    bits |= occupancy(&grid.occupied, b + w, len) << c;
                }
                word |= (bits & keep) << (rows * nx);
                base[rows] = b;
                home[rows] = pack_axis(wy as i32) << COORD_BITS | pack_axis(wz as i32) << (2 * COORD_BITS);
                oyz[rows] = pack_offsets(0, (cy - yr[0]) as usize, (cz - zr[0]) as usize);
                rows += 1;
                cy += 1;
                if cy > yr[1] {
                    (cy, cz) = (yr[0], cz + 1);
                }
            }
            n = list_word(word, (nx, magic), &wx, (&base, &home, &oyz), (cells, offs, homes), n);
            let done = cz > zr[1];
            if done || n >= BATCH {
                *at = [cz, cy, xr[0]];
                return (n, !done);
            }
        }
    }

    /// `occupied_wide` in a fine grid (`shape`'s rows the cells to list) where the cover's
    /// rows do not wrap around the box along x and it spans at most 16 cells per axis (the
    /// common case): the same cells in the same order, with the rows' wrapped coordinates
    /// worked out once per axis instead of once per row. callgrind (`bench --sizes 100000
    /// --collisions 2 --warmup 0 --case binary`): `occupied_wide` −25 % instructions, the
    /// mixture's events −3.5 %; at N = 10⁶ 1.015–1.02 times as fast (in-process alternation,
    /// docs/PERFORMANCE.md, thirty-sixth session).
    #[inline(always)]
    #[allow(clippy::type_complexity)]
    fn occupied_wide_fine(
        grid: &Grid,
        cover: [[i32; 2]; 3],
        shape: &Shape,
        at: &mut [i32; 3],
        (cells, offs, homes): (&mut [u32; WIDE], &mut [u32; WIDE], &mut [u32; WIDE]),
        w0: usize,
    ) -> (usize, bool) {
        let [xr, yr, zr] = cover;
        let (nx, ny, nz) = (
            (xr[1] - xr[0] + 1) as usize,
            (yr[1] - yr[0] + 1) as usize,
            (zr[1] - zr[0] + 1) as usize,
        );
        let ncu = grid.nc as usize;
        let mut wx = [0u32; 16];
        let mut wy = [0usize; 16];
        let mut wz = [0usize; 16];
        let mut py = [0u32; 16];
        let mut pz = [0u32; 16];
        for (k, x) in wx.iter_mut().enumerate().take(nx) {
            *x = (w0 + k) as u32;
        }
        for k in 0..ny {
            wy[k] = grid.wrap(yr[0] + k as i32);
            py[k] = pack_axis(wy[k] as i32) << COORD_BITS;
        }
        for k in 0..nz {
            let w = grid.wrap(zr[0] + k as i32);
            wz[k] = w * ncu;
            pz[k] = pack_axis(w as i32) << (2 * COORD_BITS);
        }
        let per_word = 64 / nx;
        let magic = 65536usize.div_ceil(nx);
        let mut base = [0usize; 64];
        let mut home = [0u32; 64];
        let mut oyz = [0u32; 64];
        let mut n = 0;
        let (mut iy, mut iz) = ((at[1] - yr[0]) as usize, (at[0] - zr[0]) as usize);
        loop {
            let mut word = 0u64;
            let mut rows = 0;
            while rows < per_word && iz < nz {
                let keep = shape.rows[iy + iz * ny];
                if keep != 0 {
                    let b = (wz[iz] + wy[iy]) * ncu;
                    word |= (occupancy(&grid.occupied, b + w0, nx) & keep) << (rows * nx);
                    base[rows] = b;
                    home[rows] = py[iy] | pz[iz];
                    oyz[rows] = pack_offsets(0, iy, iz);
                    rows += 1;
                }
                iy += 1;
                if iy == ny {
                    (iy, iz) = (0, iz + 1);
                }
            }
            n = list_word(word, (nx, magic), &wx, (&base, &home, &oyz), (cells, offs, homes), n);
            let done = iz >= nz;
            if done || n >= BATCH {
                *at = [zr[0] + iz as i32, yr[0] + iy as i32, xr[0]];
                return (n, !done);
            }
        }
    }

    /// `occupied_wide` for rows of more than 64 cells (partners more than 31 fine cells
    /// away: spheres some 60 times the smallest), up to `BATCH` cells, resuming within a row;
    /// in a fine grid `shape` tested cell by cell.
    #[inline(never)]
    #[allow(clippy::type_complexity)]
    fn occupied_long_rows(
        &self,
        grid: &Grid,
        cover: [[i32; 2]; 3],
        shape: &Shape,
        at: &mut [i32; 3],
        (cells, offs, homes): (&mut [u32; WIDE], &mut [u32; WIDE], &mut [u32; WIDE]),
    ) -> (usize, bool) {
        let nc = grid.nc;
        let ncu = nc as usize;
        // Without a division for a coordinate within a box of the grid (nearly all of them).
        let wrap = |x: i32| -> usize {
            if (0..nc).contains(&x) {
                x as usize
            } else if (-nc..0).contains(&x) {
                (x + nc) as usize
            } else if (nc..2 * nc).contains(&x) {
                (x - nc) as usize
            } else {
                x.rem_euclid(nc) as usize
            }
        };
        let [xr, yr, zr] = cover;
        let mut n = 0;
        let [mut cz, mut cy, mut cx] = *at;
        while cz <= zr[1] {
            if self.periodic_z || (0..nc).contains(&cz) {
                while cy <= yr[1] {
                    let base = (wrap(cz) * ncu + wrap(cy)) * ncu;
                    let home_yz =
                        pack_axis(wrap(cy) as i32) << COORD_BITS | pack_axis(wrap(cz) as i32) << (2 * COORD_BITS);
                    // The row in runs of cells contiguous in memory (a run ends where the row
                    // wraps around the box), their occupancy bits taken 64 at a time.
                    while cx <= xr[1] {
                        let w = wrap(cx);
                        let len = ((xr[1] - cx + 1) as usize).min(ncu - w).min(64);
                        let mut bits = occupancy(&grid.occupied, base + w, len);
                        while bits != 0 {
                            let k = bits.trailing_zeros() as usize;
                            if n == BATCH {
                                *at = [cz, cy, cx + k as i32];
                                return (n, true);
                            }
                            bits &= bits - 1;
                            if grid.shift == 0 {
                                // The fine offset from i (the cover is the shape's range around it).
                                let d = [
                                    cx + k as i32 - xr[0] + shape.range[0][0],
                                    cy - yr[0] + shape.range[1][0],
                                    cz - zr[0] + shape.range[2][0],
                                ];
                                if !shape.holds(d) {
                                    continue;
                                }
                            }
                            cells[n] = (base + w + k) as u32;
                            homes[n] = home_yz | pack_axis((w + k) as i32);
                            offs[n] = pack_offsets(
                                (cx + k as i32 - xr[0]) as usize,
                                (cy - yr[0]) as usize,
                                (cz - zr[0]) as usize,
                            );
                            n += 1;
                        }
                        cx += len as i32;
                    }
                    cx = xr[0];
                    cy += 1;
                }
            }
            cy = yr[0];
            cz += 1;
        }
        (n, false)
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
    use rand::{Rng, SeedableRng};
    use std::collections::HashSet;

    /// `auto` takes lists from φ = 0.32 for one size, from 0.29 for σ1/σ2 = 1.1, from 0.25
    /// for 1.5 to 2, from 0.275 for 2.5 and from 0.30 for 3 and more, whichever species is
    /// the larger; an explicit method is kept.
    #[test]
    fn auto_takes_lists_from_a_packing_fraction_that_rises_with_the_size_ratio() {
        let mix = |r: f64, phi: f64| {
            crate::mixture::Mixture::new(&crate::mixture::MixtureSpec::binary(
                1.0, r, 1.0, phi, 20_000, 1.0, 1.0, 1.0,
            ))
            .unwrap()
        };
        let auto = |r: f64, phi: f64| NeighbourMethod::Auto.resolve(&mix(r, phi));
        for (r, below, from) in [
            (1.0, 0.31, 0.32),
            (1.1, 0.28, 0.30),
            (1.5, 0.24, 0.26),
            (2.0, 0.24, 0.26),
            (2.5, 0.265, 0.285),
            (0.5, 0.24, 0.26),
            (3.0, 0.29, 0.31),
            (4.0, 0.29, 0.31),
        ] {
            assert_eq!(auto(r, below), NeighbourMethod::Cells, "r = {r}, phi = {below}");
            assert_eq!(auto(r, from), NeighbourMethod::Lists, "r = {r}, phi = {from}");
        }
        for m in [
            NeighbourMethod::Lists,
            NeighbourMethod::Cells,
            NeighbourMethod::AllPairs,
        ] {
            assert_eq!(m.resolve(&mix(4.0, 0.2)), m);
        }
    }

    /// The lists' default shell: 0.08/φ within [0.1, 0.5] for one size, the widths measured
    /// best for unequal sizes (fiftieth session): r times that up to r = 1.5, 1.5 times it on.
    #[test]
    fn the_default_shell_widens_with_the_size_ratio_to_one_and_a_half_times() {
        for (phi, one) in [(0.05, 0.5), (0.2, 0.08 / 0.2), (0.45, 0.08 / 0.45), (0.49, 0.08 / 0.49)] {
            assert_eq!(default_shell(phi, 1.0), one, "phi = {phi}");
            for (r, k) in [(1.1, 1.1), (1.25, 1.25), (1.5, 1.5), (2.0, 1.5), (4.0, 1.5)] {
                let want = one * k;
                assert!(
                    (default_shell(phi, r) - want).abs() < 1e-12 * want,
                    "phi = {phi}, r = {r}"
                );
            }
        }
    }

    /// A scan's runs of cells wrap and shift exactly as a division would, in the box, one
    /// cell out and far beyond it.
    #[test]
    fn runs_wrap_like_a_division() {
        let l = 7.5;
        for nc in 3..9 {
            for lo in -COORD_OFFSET - 2..3 * nc {
                let run = Run::new(lo, nc, l);
                for k in 0..3 {
                    let x = lo + k as i32;
                    let w = x.rem_euclid(nc);
                    assert_eq!(run.wrapped[k], w as usize, "nc {nc}, x {x}");
                    assert_eq!(run.packed[k], pack([w, 0, 0]) & COORD_MASK, "nc {nc}, x {x}");
                    assert_eq!(run.shift[k], x.div_euclid(nc) as f64 * l, "nc {nc}, x {x}");
                }
            }
        }
    }

    /// Partners offered to i by a full scan, as (j, image index per axis).
    fn offered(c: &CellList, i: usize, l: f64) -> HashSet<(usize, [i64; 3])> {
        let mut out = HashSet::new();
        c.for_each_neighbour(i, l, |j, s| {
            out.insert((j, s.map(|x| (x / l).round() as i64)));
        });
        out
    }

    /// Random (overlapping) spheres of the given diameters and counts in a box of edge l.
    fn spheres(l: f64, kinds: &[(f64, usize)], seed: u64) -> (Vec<f64>, Vec<Vec3>) {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut d = Vec::new();
        let mut x = Vec::new();
        for &(sigma, n) in kinds {
            for _ in 0..n {
                d.push(sigma);
                x.push([0, 1, 2].map(|_| rng.gen::<f64>() * l));
            }
        }
        (d, x)
    }

    /// A coarse grid's `around` words say which of each cell's 27 neighbours are occupied,
    /// after big spheres' moves of one fine cell and jumps anywhere, with periodic images and
    /// with walls in z; and `scan_around`, which reads them, offers the same partners in the
    /// same order as `scan` does from the occupancy bits, for full scans and after crossings.
    #[test]
    fn around_words_follow_the_occupied_cells_and_scans_from_them_match() {
        let l = 24.0;
        for (periodic_z, seed) in [(true, 21), (false, 22)] {
            let (d, x) = spheres(l, &[(1.0, 1000), (4.0, 40)], seed);
            let mut c = CellList::new(l, &d, |i| x[i], periodic_z).expect("grids");
            assert_eq!(c.grids[1].shift, 2);
            assert!(c.grids[0].around.is_empty() && !c.grids[1].around.is_empty());
            let check = |c: &CellList| {
                let g = &c.grids[1];
                let nc = g.nc;
                for z in 0..nc {
                    for y in 0..nc {
                        for xx in 0..nc {
                            let n = g.cell_index([xx, y, z]);
                            for e in 0..27 {
                                let e3 = [e % 3 - 1, e / 3 % 3 - 1, e / 9 - 1];
                                let zz = z + e3[2];
                                let occupied = (periodic_z || (0..nc).contains(&zz))
                                    && g.head[g.cell_index([xx + e3[0], y + e3[1], zz])] != NIL;
                                let bit = g.around[n] >> around(e3) & 1 != 0;
                                assert_eq!(bit, occupied, "cell {:?}, offset {e3:?}", [xx, y, z]);
                            }
                        }
                    }
                }
            };
            check(&c);
            let big: Vec<usize> = (0..d.len()).filter(|&i| d[i] == 4.0).collect();
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
            let nc = c.nc;
            for round in 0..20 {
                for _ in 0..40 {
                    let i = big[rng.gen_range(0..big.len())];
                    let mut u = c.coord(i);
                    if rng.gen::<f64>() < 0.8 {
                        let axis = rng.gen_range(0..3);
                        u[axis] += if rng.gen::<bool>() { 1 } else { -1 };
                        if !periodic_z {
                            u[2] = u[2].clamp(0, nc - 1);
                        }
                    } else {
                        u = [0, 1, 2].map(|_| rng.gen_range(0..nc));
                    }
                    c.set_coord(i, u);
                }
                check(&c);
                // Every small sphere's scans of the big spheres' grid, both ways.
                for i in (0..d.len()).filter(|&i| d[i] == 1.0).skip(round).step_by(7) {
                    let ui = c.coord(i);
                    for kind in [None, Some((0, true)), Some((1, false)), Some((2, true))] {
                        let shape = c.shape(0, 1, kind);
                        let grid = &c.grids[1];
                        let cover = grid.cover(ui, shape.range);
                        let mut old = Vec::new();
                        c.scan::<true>(grid, ui, Some(shape), cover, l, &|_| {}, &mut |j, s: Vec3| {
                            old.push((j, s))
                        });
                        let mut new = Vec::new();
                        c.scan_around(grid, ui, shape, cover, l, &|_| {}, &mut |j, s: Vec3| new.push((j, s)));
                        assert_eq!(old, new, "particle {i} at {ui:?}, scan {kind:?}");
                    }
                }
            }
        }
    }

    /// The fine grid is rounded down to whole blocks of the big spheres (4 fine cells at
    /// σ1/σ2 = 4) where that takes up to a quarter of its cells per edge and blocks of 2 would
    /// make the small spheres' scans of them wide (`ROUND_DOWN_AT_MOST`): boxes of
    /// `granmix bench`'s mixture at N = 700, 1430 and 4000, whose 15, 19 and 27 fine cells
    /// per edge had given the big spheres blocks of 2. At σ1/σ2 = 3, where blocks of 2 keep
    /// those scans narrow, the grid is rounded by 10 % at most and the blocks made finer
    /// (N = 700 and 1400 at φ = 0.2, φ1/φ2 = 1: 15 and 19 fine cells per edge).
    #[test]
    fn fine_grids_round_down_to_whole_blocks_where_finer_ones_would_widen_the_scans() {
        for (l, small, (size, big), (nc, shift)) in [
            (15.39, 689, (4.0, 11), (12, 2)),
            (19.46, 1408, (4.0, 22), (16, 2)),
            (27.45, 3938, (4.0, 62), (24, 2)),
            (15.23, 675, (3.0, 25), (14, 1)),
            (19.19, 1350, (3.0, 50), (18, 1)),
        ] {
            let (d, x) = spheres(l, &[(1.0, small), (size, big)], 5);
            let c = CellList::new(l, &d, |i| x[i], true).expect("grids");
            assert_eq!((c.nc, c.grids[1].shift), (nc, shift), "L = {l}, σ1/σ2 = {size}");
            assert!(c.width >= 1.0 && c.grids[1].nc >= 3, "L = {l}");
            // A small sphere's scan of the big spheres' grid covers at most 3 blocks per axis.
            assert!(c.reach[1] <= 1 << shift, "L = {l}: reach {:?}", c.reach);
        }
    }

    /// The nested grids' partner relation, checked against all pairs: every pair closer than
    /// its contact distance in some periodic image is offered with that image (in both
    /// orders), the relation is symmetric, and after a move by one fine cell the new layer
    /// holds every partner the full scan did not hold before; with σ1/σ2 = 4 (coarse big cells,
    /// wide scans for the big spheres), three sizes and five.
    #[test]
    fn nested_grids_offer_every_close_pair_and_new_partners_in_the_layer() {
        let l = 24.0;
        // Two, three and five sizes (more than `LINK_CLASSES`: the classes in their own array).
        let cases = [
            (vec![(1.0, 1000), (4.0, 25)], 1),
            (vec![(1.0, 600), (1.5, 300), (2.0, 150)], 2),
            (vec![(1.0, 400), (1.2, 200), (1.5, 100), (2.0, 60), (3.0, 20)], 3),
        ];
        for (kinds, seed) in cases {
            let (d, x) = spheres(l, &kinds, seed);
            let mut c = CellList::new(l, &d, |i| x[i], true).expect("grids");
            assert_eq!(c.class.is_empty(), kinds.len() <= LINK_CLASSES);
            if kinds[1].0 == 4.0 {
                // The big spheres' cells are 4 fine cells wide and their small partners lie
                // beyond 3 fine cells (the wide scan).
                assert_eq!(c.grids[1].shift, 2);
                assert!(c.reach[1] >= 2 && c.reach[3] >= 3, "{:?}", c.reach);
            }
            let found: Vec<_> = (0..x.len()).map(|i| offered(&c, i, l)).collect();
            let mut close = 0;
            for i in 0..x.len() {
                for j in 0..x.len() {
                    if i == j {
                        continue;
                    }
                    let sigma = 0.5 * (d[i] + d[j]);
                    for m in 0..27 {
                        let img = [m % 3 - 1, m / 3 % 3 - 1, m / 9 - 1].map(|q| q as i64);
                        let r2: f64 = (0..3).map(|k| (x[j][k] + img[k] as f64 * l - x[i][k]).powi(2)).sum();
                        if r2 < sigma * sigma {
                            close += 1;
                            assert!(found[i].contains(&(j, img)), "pair ({i}, {j}) image {img:?} missed");
                        }
                    }
                }
                for &(j, img) in &found[i] {
                    if j != i {
                        assert!(found[j].contains(&(i, img.map(|q| -q))), "({i}, {j}) one-sided");
                    }
                }
            }
            assert!(close > 100, "only {close} close pairs tested");
            // Moves by one fine cell, both ways along each axis.
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed + 10);
            for _ in 0..300 {
                let i = rng.gen_range(0..x.len());
                let (axis, up) = (rng.gen_range(0..3), rng.gen::<bool>());
                let before = offered(&c, i, l);
                let mut u = c.coord(i);
                u[axis] += if up { 1 } else { -1 };
                c.set_coord(i, u);
                let mut layer = HashSet::new();
                c.for_each_in_new_layer(i, (axis, up), l, |_| {}, &mut |j, s: Vec3| {
                    layer.insert((j, s.map(|v| (v / l).round() as i64)));
                });
                for p in offered(&c, i, l) {
                    assert!(
                        p.0 == i || before.contains(&p) || layer.contains(&p),
                        "{p:?} not in the new layer of {i}"
                    );
                }
            }
        }
    }

    /// The partner relation leaves out only pairs whose fine cells are at least σ_ab apart at
    /// their closest points (so no pair that could touch before a crossing), and at σ1/σ2 = 4
    /// it does leave out the corners of a big sphere's block of small partners: its scans
    /// offer only the cells of the rounded block, fewer than the (2R + 1)³ of the cube.
    #[test]
    fn rounded_blocks_leave_out_only_cells_beyond_contact() {
        let l = 24.0;
        // Fine cells one small diameter wide: R = 3 for a big sphere's small partners.
        let kinds = [(1.0, 3000), (4.0, 40)];
        let (d, x) = spheres(l, &kinds, 7);
        let c = CellList::new(l, &d, |i| x[i], true).expect("grids");
        let w = c.width;
        let mut cells_seen = HashSet::new();
        for i in 0..x.len() {
            let ui = c.coord(i);
            for (j, img) in offered(&c, i, l) {
                if j == i {
                    continue;
                }
                let uj = c.coord(j);
                // The cells' offset in i's frame, with j's image.
                let dc: Vec<i64> = (0..3)
                    .map(|k| uj[k] as i64 + img[k] * c.nc as i64 - ui[k] as i64)
                    .collect();
                let gap2: f64 = dc.iter().map(|dk| ((dk.abs() - 1).max(0) as f64 * w).powi(2)).sum();
                let sigma = 0.5 * (d[i] + d[j]) * (1.0 + 1e-9);
                assert!(
                    gap2 < sigma * sigma,
                    "({i}, {j}): cells {} apart, σ {sigma}",
                    gap2.sqrt()
                );
                if d[i] == 4.0 && d[j] == 1.0 {
                    cells_seen.insert(dc);
                }
            }
        }
        // The cube of a big sphere's small partners, and the part of it the relation keeps:
        // with R = 3 and σ/w between 2 and 3, the cells with two offsets of 3 (68 of 343) go
        // at least, so at most 275 of 343 (0.80) stay.
        let r = c.reach[c.k];
        assert!(r >= 3, "R = {r}");
        let shape = c.shape(1, 0, None);
        let kept = (0..(2 * r + 1).pow(3))
            .filter(|q| {
                let dq = [
                    q % (2 * r + 1) - r,
                    q / (2 * r + 1) % (2 * r + 1) - r,
                    q / (2 * r + 1).pow(2) - r,
                ];
                shape.holds(dq)
            })
            .count();
        assert!(
            (kept as f64) < 0.85 * ((2 * r + 1).pow(3) as f64),
            "{kept} of {} cells kept",
            (2 * r + 1).pow(3)
        );
        // Occupied offsets seen in the scans: within the kept cells, and most of them (40 big
        // spheres among 3000 small ones fill nearly every offset).
        assert!(
            cells_seen.len() <= kept && cells_seen.len() > kept / 2,
            "{} of {kept}",
            cells_seen.len()
        );
    }

    /// Wide scans offer exactly the members of the cells their shape admits, also with rows
    /// longer than 64 cells (`occupied_long_rows`, partners more than 31 cells away): a
    /// shape of R = 40 in a grid of 81 cells per edge, whose block covers every cell once,
    /// full and after a crossing along y (rows of 81 cells) and along x (rows of 40).
    #[test]
    fn wide_scans_offer_exactly_the_cells_their_shape_admits() {
        let l = 81.5;
        let (d, x) = spheres(l, &[(1.0, 110_000)], 8);
        let mut c = CellList::new(l, &d, |i| x[i], true).expect("grid");
        // Wide scans happen only with several sizes, which keep occupancy bits: here they are
        // made from the heads.
        c.bitmaps = true;
        for g in &mut c.grids {
            let bits = |cells: &[u32]| cells.iter().rev().fold(0u64, |m, &h| m << 1 | (h != NIL) as u64);
            g.occupied = g.head.chunks(64).map(bits).collect();
        }
        assert_eq!(c.nc, 81);
        let r: i32 = 40;
        // Between (R − 1)² and R²: the corners left out.
        let within = (r - 1).pow(2) + 5;
        let nc = c.nc;
        let rep = |q: i32| (q + r).rem_euclid(nc) - r;
        for crossing in [None, Some((1, true)), Some((0, false))] {
            let shape = Shape::new(r, within, crossing);
            for i in [0, 4321, 99_999] {
                let ui = c.coord(i);
                let mut offered = Vec::new();
                c.for_each_in(i, 0, l, &shape, &|_| {}, &mut |j: usize, s: Vec3| {
                    offered.push(j);
                    // The image brings j within the block of i's cell.
                    let uj = c.coord(j);
                    for k in 0..3 {
                        let dk = uj[k] - ui[k] + (s[k] / l).round() as i32 * nc;
                        assert_eq!(dk, rep(uj[k] - ui[k]), "{j}: image along {k}");
                    }
                });
                let n = offered.len();
                offered.sort_unstable();
                offered.dedup();
                assert_eq!(offered.len(), n, "a member offered twice");
                let expected: Vec<usize> = (0..x.len())
                    .filter(|&j| {
                        let uj = c.coord(j);
                        shape.holds([0, 1, 2].map(|k| rep(uj[k] - ui[k])))
                    })
                    .collect();
                assert!(expected.len() > 500, "{crossing:?}: {} partners", expected.len());
                let extra = offered.iter().filter(|j| expected.binary_search(j).is_err()).count();
                let missed = expected.iter().filter(|j| offered.binary_search(j).is_err()).count();
                assert!(
                    extra == 0 && missed == 0,
                    "{crossing:?}, particle {i}: {extra} extra, {missed} missed"
                );
            }
        }
    }

    /// A wide cover listed by stage three (`prefetch_wide_members`) is scanned from that
    /// listing while none of its cells flips, and listed anew once one does: either way the
    /// scan offers the partners, in the order, of a cell list that kept no listing. Small
    /// spheres move by one fine cell between stage three and the scan (as crossings do), some
    /// of them into or out of the cover's cells; with periodic images and with walls in z.
    #[test]
    fn kept_wide_listings_scan_as_new_listings_would() {
        let l = 24.0;
        let in_order = |c: &CellList, i: usize| {
            let mut out = Vec::new();
            c.for_each_neighbour(i, l, |j, s| out.push((j, s.map(|x| (x / l).round() as i64))));
            out
        };
        for (periodic_z, seed) in [(true, 41), (false, 42)] {
            let (d, x) = spheres(l, &[(1.0, 1000), (4.0, 25)], seed);
            let mut c = CellList::new(l, &d, |i| x[i], periodic_z).expect("grids");
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
            let (mut kept, mut listed) = (0, 0);
            for _ in 0..300 {
                let i = 1000 + rng.gen_range(0..25);
                let mut plan = ScanPlan::default();
                c.plan_around(i, 7, &mut plan);
                assert!(plan.wide.is_some(), "a big sphere's scan of the small ones is wide");
                c.prefetch_planned_members(&plan, |_| {});
                // Half the moves by small partners of i, whose cells are in its cover.
                let near: Vec<usize> = in_order(&c, i).into_iter().map(|p| p.0).filter(|&j| j < 1000).collect();
                for _ in 0..rng.gen_range(0..3) {
                    let j = if rng.gen::<bool>() {
                        near[rng.gen_range(0..near.len())]
                    } else {
                        rng.gen_range(0..1000)
                    };
                    let mut u = c.coord(j);
                    // Along x or y: a move along z could leave the box at a wall.
                    u[rng.gen_range(0..2)] += if rng.gen::<bool>() { 1 } else { -1 };
                    c.set_coord(j, u);
                }
                let grid = &c.grids[0];
                let shape = c.shape(c.class_of(i), 0, None);
                let usable = c
                    .kept_listing(grid, shape, grid.cover(c.coord(i), shape.range))
                    .is_some();
                (kept, listed) = (kept + usable as usize, listed + !usable as usize);
                let mut fresh = c.clone();
                fresh.wide = std::cell::RefCell::new(WideCache::new());
                assert_eq!(
                    in_order(&c, i),
                    in_order(&fresh, i),
                    "big sphere {i}, kept listing {usable}"
                );
            }
            assert!(
                kept > 50 && listed > 50,
                "{kept} scans from kept listings, {listed} listed anew"
            );
        }
    }

    /// The lookahead's scan plans (`plan_around`, `plan_crossing`) hold the cell of every
    /// partner the scan they plan for then offers, in every grid they plan (those whose block
    /// is at most 3 cells wide), unless they are full (`PLAN_CELLS`, three grids or more), and
    /// the third stage offers only the first members of planned cells. They are hints, so
    /// nothing else checks them: a plan that missed cells would only be slower.
    #[test]
    fn scan_plans_hold_the_cells_their_scans_read() {
        let l = 24.0;
        let cases = [
            (vec![(1.0, 1500)], 4),
            (vec![(1.0, 1000), (4.0, 25)], 5),
            (vec![(1.0, 600), (1.5, 300), (2.0, 150)], 6),
        ];
        for (kinds, seed) in cases {
            let (d, x) = spheres(l, &kinds, seed);
            let mut c = CellList::new(l, &d, |i| x[i], true).expect("grids");
            let planned_grid = |c: &CellList, i: usize, b: usize| {
                let reach = c.reach[c.class_of(i) * c.k + b];
                let cover = c.grids[b].cover(c.coord(i), [[-reach, reach]; 3]);
                cover.iter().all(|r| r[1] - r[0] < 3)
            };
            let planned = |plan: &ScanPlan| -> HashSet<(usize, usize)> {
                plan.cells[..plan.len as usize]
                    .iter()
                    .map(|&e| ScanPlan::entry(e))
                    .collect()
            };
            // Stage three asks for the planned cells' first members and, with a wide cover
            // (`ScanPlan::wide`), for the first member of each of its cells that holds a
            // partner: `wide` are the partners the scan offers from that grid (after the
            // crossing, for a crossing's plan).
            let check_members =
                |c: &CellList, plan: &ScanPlan, cells: &HashSet<(usize, usize)>, wide: &HashSet<usize>| {
                    let asked = std::cell::RefCell::new(HashSet::new());
                    c.prefetch_planned_members(plan, |j| {
                        asked.borrow_mut().insert(j);
                    });
                    let asked = asked.into_inner();
                    for &j in &asked {
                        if j as u32 == plan.particle {
                            // What stands in for an empty cell with one or two grids.
                            continue;
                        }
                        let (b, s) = c.slot(j);
                        assert!(c.grids[b].head[s] == j as u32, "{j} not a head");
                        assert!(
                            cells.contains(&(b, s))
                                || plan.wide.is_some_and(|w| w.0 as usize == b) && wide.contains(&j),
                            "{j} neither a planned head nor a partner in a wide cover"
                        );
                    }
                    if let Some((b, _)) = plan.wide {
                        for &j in wide {
                            let (g, s) = c.slot(j);
                            if g == b as usize && c.grids[g].head[s] == j as u32 {
                                assert!(
                                    asked.contains(&j),
                                    "the first member {j} of a wide cover's cell not asked for"
                                );
                            }
                        }
                    }
                    plan.wide.is_some() as usize
                };
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed + 20);
            let (mut tested, mut crossings, mut wide_plans) = (0, 0, 0);
            for _ in 0..300 {
                let i = rng.gen_range(0..x.len());
                let mut plan = ScanPlan::default();
                c.plan_around(i, 7, &mut plan);
                assert!(plan.is_for(i, 7) && !plan.is_for(i, 8));
                let cells = planned(&plan);
                let full = plan.full;
                let mut wide = HashSet::new();
                for (j, _) in offered(&c, i, l) {
                    let (b, s) = c.slot(j);
                    if j != i && planned_grid(&c, i, b) && !full {
                        assert!(cells.contains(&(b, s)), "partner {j} of {i} outside the plan");
                        tested += 1;
                    }
                    if !planned_grid(&c, i, b) {
                        wide.insert(j);
                    }
                }
                wide_plans += check_members(&c, &plan, &cells, &wide);
                // A crossing, planned before i moves, scanned after.
                let (axis, up) = (rng.gen_range(0..3), rng.gen::<bool>());
                c.plan_crossing(i, axis, up, 9, &mut plan);
                let cells = planned(&plan);
                assert!(!plan.full, "a crossing's layers overflow a plan");
                let (old_plan, old_coord) = (plan, c.coord(i));
                let mut u = old_coord;
                u[axis] += if up { 1 } else { -1 };
                c.set_coord(i, u);
                let mut wide = HashSet::new();
                c.for_each_in_new_layer(i, (axis, up), l, |_| {}, &mut |j, _: Vec3| {
                    let (b, s) = c.slot(j);
                    if planned_grid(&c, i, b) {
                        assert!(cells.contains(&(b, s)), "new partner {j} of {i} outside the plan");
                        crossings += 1;
                    } else {
                        wide.insert(j);
                    }
                });
                // Stage three comes before the crossing.
                c.set_coord(i, old_coord);
                wide_plans += check_members(&c, &old_plan, &cells, &wide);
                c.set_coord(i, u);
            }
            assert!(
                tested > 300 && crossings > 100,
                "only {tested} and {crossings} partners checked"
            );
            // The big spheres' scans of the small ones' grid are wide.
            assert!(
                kinds.iter().all(|k| k.0 < 4.0) || wide_plans > 0,
                "no wide cover checked"
            );
        }
    }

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
