//! Spatial structures that limit the partners a particle's prediction looks at.
//!
//! * `Space::Cells`: cell grids, one per size class (the distinct diameters d_1 < d_2 < …),
//!   grid g with cells at least d_g wide. A pair of classes (a, b) is looked up in the grid of
//!   the larger of the two, whose cells are at least as wide as the contact distance
//!   σ_ab ≤ max(d_a, d_b), so the 27 cells around a particle hold all its possible partners of
//!   that class. A particle of class c is therefore listed (in the list of its class) in grids
//!   c, c+1, …, knows its cell in each, and leaves cells of each as an event. Every pair is found
//!   the same way from both sides, in the same grid: the argument of the one-grid cell list holds
//!   pair type by pair type. With equal sizes this is the plain 27-cell list; with σ1/σ2 = 4 the
//!   small spheres meet each other in cells of their own size instead of cells sized for the
//!   big ones. With at least 3 cells per edge every searched cell is distinct, and the periodic
//!   image of a partner follows exactly from the cell coordinates.
//! * `Space::AllPairs`: every other particle, in each of its 27 nearest periodic images; the
//!   O(N²) brute-force reference, and the fallback for boxes too small for a grid.
//!
//! Cell coordinates are kept unwrapped between collisions (consistent with the unwrapped
//! position of a particle in flight) and reset from the wrapped position at each collision.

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

/// The grid of one size class: per cell, one list head for each class up to its own.
#[derive(Clone, Debug)]
pub struct Grid {
    /// Cells per edge.
    pub nc: i32,
    /// Cell width L / nc.
    pub width: f64,
    /// Lists per cell: classes 0..=g.
    lists: usize,
    head: Vec<u32>,
}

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
}

/// Size-class cell grids with intrusive doubly linked lists (O(1) insert and remove).
#[derive(Clone, Debug)]
pub struct CellList {
    pub grids: Vec<Grid>,
    /// Number of size classes K.
    k: usize,
    /// Class of each particle.
    class: Vec<u8>,
    /// List links of particle i in grid g at i·K + g.
    next: Vec<u32>,
    prev: Vec<u32>,
    /// Unwrapped cell coordinate of particle i in grid g at i·K + g.
    coord: Vec<[i32; 3]>,
    /// False with walls in z: no images and no wrap-around along z.
    periodic_z: bool,
}

impl CellList {
    /// Grids for a box of edge `l` holding particles of the given diameters; None if some grid
    /// cannot hold 3 cells per edge.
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
        let mut grids = Vec::with_capacity(k);
        for (g, &d) in sizes.iter().enumerate() {
            let members = class.iter().filter(|&&c| c as usize <= g).count();
            // A hair wider than d so that rounding in L/nc never makes a cell too narrow; at most
            // ~8 cells per member (memory).
            let fine = (l / (d * (1.0 + 1e-9))).floor();
            let cap = ((8 * members + 64) as f64).cbrt().floor();
            let nc = fine.min(cap);
            if nc < 3.0 {
                return None;
            }
            let nc = nc as i32;
            let lists = g + 1;
            grids.push(Grid {
                nc,
                width: l / nc as f64,
                lists,
                head: vec![NIL; (nc as usize).pow(3) * lists],
            });
        }
        let mut c = CellList {
            grids,
            k,
            class,
            next: vec![NIL; n * k],
            prev: vec![NIL; n * k],
            coord: vec![[0; 3]; n * k],
            periodic_z,
        };
        for (i, p) in positions.iter().enumerate() {
            for g in c.class[i] as usize..k {
                c.coord[i * k + g] = c.grids[g].coord_of(*p);
                c.insert(i, g);
            }
        }
        Some(c)
    }

    pub fn memory_bytes(&self) -> usize {
        4 * self.grids.iter().map(|g| g.head.len()).sum::<usize>()
            + 4 * (self.next.len() + self.prev.len())
            + self.class.len()
            + 12 * self.coord.len()
    }

    /// Grids particle i lives in: its own class's and every larger one.
    #[inline]
    pub fn grids_of(&self, i: usize) -> std::ops::Range<usize> {
        self.class[i] as usize..self.k
    }

    /// Coordinate of particle i in grid g (g ≥ its class).
    #[inline]
    pub fn coord(&self, i: usize, g: usize) -> [i32; 3] {
        self.coord[i * self.k + g]
    }

    #[inline]
    fn slot(&self, i: usize, g: usize) -> usize {
        let grid = &self.grids[g];
        grid.cell_index(self.coord[i * self.k + g]) * grid.lists + self.class[i] as usize
    }

    fn insert(&mut self, i: usize, g: usize) {
        let s = self.slot(i, g);
        let h = self.grids[g].head[s];
        let k = i * self.k + g;
        self.next[k] = h;
        self.prev[k] = NIL;
        if h != NIL {
            self.prev[h as usize * self.k + g] = i as u32;
        }
        self.grids[g].head[s] = i as u32;
    }

    fn remove(&mut self, i: usize, g: usize) {
        let k = i * self.k + g;
        let (p, n) = (self.prev[k], self.next[k]);
        if p != NIL {
            self.next[p as usize * self.k + g] = n;
        } else {
            let s = self.slot(i, g);
            self.grids[g].head[s] = n;
        }
        if n != NIL {
            self.prev[n as usize * self.k + g] = p;
        }
    }

    /// Set particle i's coordinate in grid g, moving it between cell lists if needed.
    #[inline]
    pub fn set_coord(&mut self, i: usize, g: usize, u: [i32; 3]) {
        let k = i * self.k + g;
        if self.grids[g].cell_index(u) != self.grids[g].cell_index(self.coord[k]) {
            self.remove(i, g);
            self.coord[k] = u;
            self.insert(i, g);
        } else {
            self.coord[k] = u;
        }
    }

    /// Reset every coordinate of particle i from its wrapped position.
    #[inline]
    pub fn relocate(&mut self, i: usize, p: Vec3) {
        for g in self.grids_of(i) {
            let u = self.grids[g].coord_of(p);
            self.set_coord(i, g, u);
        }
    }

    /// The classes particle i looks up in grid g: all classes up to g in its own grid, class g in
    /// a larger one.
    #[inline]
    fn partner_lists(&self, i: usize, g: usize) -> std::ops::Range<usize> {
        if g == self.class[i] as usize {
            0..g + 1
        } else {
            g..g + 1
        }
    }

    /// Call `f(j, shift)` for every possible partner j of particle i (j = i included), with
    /// `shift` the periodic image displacement to add to j's position.
    #[inline]
    pub fn for_each_neighbour(&self, i: usize, l: f64, mut f: impl FnMut(usize, Vec3)) {
        for g in self.grids_of(i) {
            self.for_each_in(i, g, l, [[-1, 1]; 3], &mut f);
        }
    }

    /// The partners in the cells of grid g that became neighbours when particle i moved one cell
    /// of that grid along `axis` (up or down): the layer of 9 cells at offset ±1 on that axis.
    #[inline]
    pub fn for_each_in_new_layer(
        &self,
        i: usize,
        g: usize,
        axis: usize,
        up: bool,
        l: f64,
        mut f: impl FnMut(usize, Vec3),
    ) {
        let mut r = [[-1, 1]; 3];
        let d = if up { 1 } else { -1 };
        r[axis] = [d, d];
        self.for_each_in(i, g, l, r, &mut f);
    }

    #[inline]
    fn for_each_in(&self, i: usize, g: usize, l: f64, range: [[i32; 2]; 3], f: &mut impl FnMut(usize, Vec3)) {
        let grid = &self.grids[g];
        let ui = self.coord(i, g);
        let nc = grid.nc;
        let classes = self.partner_lists(i, g);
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
        for dz in range[2][0]..=range[2][1] {
            let cz = ui[2] + dz;
            if !self.periodic_z && !(0..nc).contains(&cz) {
                continue;
            }
            let rz = wrap(cz) * ncu;
            for dy in range[1][0]..=range[1][1] {
                let cy = ui[1] + dy;
                let ry = (rz + wrap(cy)) * ncu;
                for dx in range[0][0]..=range[0][1] {
                    let cx = ui[0] + dx;
                    let base = (ry + wrap(cx)) * grid.lists;
                    for c in classes.clone() {
                        let mut j = grid.head[base + c];
                        while j != NIL {
                            let uj = self.coord(j as usize, g);
                            // (cu − uj) is a multiple of nc: the image index per axis.
                            let shift = [image(cx - uj[0]), image(cy - uj[1]), image(cz - uj[2])];
                            f(j as usize, shift);
                            j = self.next[j as usize * self.k + g];
                        }
                    }
                }
            }
        }
    }
}

/// The neighbour structure of a run.
#[derive(Clone, Debug)]
pub enum Space {
    Lists(super::shell_lists::ShellLists),
    Cells(CellList),
    AllPairs,
}
