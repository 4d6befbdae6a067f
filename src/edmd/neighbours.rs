//! Spatial structures that limit the partners a particle's prediction looks at.
//!
//! * `Space::Cells`: a cubic cell list with cells at least as wide as the largest contact
//!   distance; a particle is predicted against the 27 cells around its own and leaves its cell
//!   as an event. With at least 3 cells per edge every neighbour cell is distinct, and the
//!   periodic image of a partner follows exactly from the cell coordinates.
//! * `Space::AllPairs`: every other particle, in each of its 27 nearest periodic images; the
//!   O(N²) brute-force reference, and the fallback for boxes too small for 3 cells per edge.
//!
//! Cell coordinates are kept unwrapped between collisions (consistent with the unwrapped
//! position of a particle in flight) and reset from the wrapped position at each collision.

use super::particles::Vec3;

/// Which neighbour structure a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum NeighbourMethod {
    /// Cell list (falls back to all pairs if the box holds fewer than 3 cells per edge).
    Cells,
    /// Brute force over all pairs: O(N) per prediction; for tests and tiny systems.
    AllPairs,
}

const NIL: u32 = u32::MAX;

/// A cell list with intrusive doubly linked lists per cell (O(1) insert and remove).
#[derive(Clone, Debug)]
pub struct CellList {
    /// Cells per edge.
    pub nc: i32,
    /// Cell width L / nc.
    pub width: f64,
    head: Vec<u32>,
    next: Vec<u32>,
    prev: Vec<u32>,
    /// Unwrapped cell coordinate of each particle.
    pub coord: Vec<[i32; 3]>,
}

impl CellList {
    /// Cells per edge for a box of edge `l` and contact distance `reach`; None if fewer than 3.
    pub fn cells_per_edge(l: f64, reach: f64) -> Option<i32> {
        // A hair wider than `reach` so that rounding in L/nc never makes a cell too narrow.
        let nc = (l / (reach * (1.0 + 1e-9))).floor();
        if nc >= 3.0 {
            Some(nc.min(1024.0) as i32)
        } else {
            None
        }
    }

    pub fn new(nc: i32, l: f64, positions: &[Vec3]) -> Self {
        let ncell = (nc as usize).pow(3);
        let n = positions.len();
        let mut c = CellList {
            nc,
            width: l / nc as f64,
            head: vec![NIL; ncell],
            next: vec![NIL; n],
            prev: vec![NIL; n],
            coord: vec![[0; 3]; n],
        };
        for (i, p) in positions.iter().enumerate() {
            let u = c.coord_of(*p);
            c.coord[i] = u;
            c.insert(i as u32);
        }
        c
    }

    pub fn memory_bytes(&self) -> usize {
        4 * (self.head.len() + self.next.len() + self.prev.len()) + 12 * self.coord.len()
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

    #[inline]
    pub fn cell_index(&self, u: [i32; 3]) -> usize {
        let nc = self.nc;
        let x = u[0].rem_euclid(nc) as usize;
        let y = u[1].rem_euclid(nc) as usize;
        let z = u[2].rem_euclid(nc) as usize;
        (z * nc as usize + y) * nc as usize + x
    }

    fn insert(&mut self, i: u32) {
        let c = self.cell_index(self.coord[i as usize]);
        let h = self.head[c];
        self.next[i as usize] = h;
        self.prev[i as usize] = NIL;
        if h != NIL {
            self.prev[h as usize] = i;
        }
        self.head[c] = i;
    }

    fn remove(&mut self, i: u32) {
        let c = self.cell_index(self.coord[i as usize]);
        let (p, n) = (self.prev[i as usize], self.next[i as usize]);
        if p != NIL {
            self.next[p as usize] = n;
        } else {
            self.head[c] = n;
        }
        if n != NIL {
            self.prev[n as usize] = p;
        }
    }

    /// Move particle `i` to the (unwrapped) cell coordinate `u`.
    #[inline]
    pub fn move_to(&mut self, i: usize, u: [i32; 3]) {
        if self.cell_index(u) != self.cell_index(self.coord[i]) {
            self.remove(i as u32);
            self.coord[i] = u;
            self.insert(i as u32);
        } else {
            self.coord[i] = u;
        }
    }

    /// Call `f(j, shift)` for every particle j in the 27 cells around particle i (j = i included),
    /// with `shift` the periodic image displacement to add to j's position.
    #[inline]
    pub fn for_each_neighbour(&self, i: usize, l: f64, f: impl FnMut(usize, Vec3)) {
        self.for_each_in(i, l, [[-1, 1]; 3], f);
    }

    /// The same for the 9 cells that became neighbours when particle i moved one cell along
    /// `axis` (up or down): the layer at offset ±1 on that axis.
    #[inline]
    pub fn for_each_in_new_layer(&self, i: usize, axis: usize, up: bool, l: f64, f: impl FnMut(usize, Vec3)) {
        let mut r = [[-1, 1]; 3];
        let d = if up { 1 } else { -1 };
        r[axis] = [d, d];
        self.for_each_in(i, l, r, f);
    }

    #[inline]
    fn for_each_in(&self, i: usize, l: f64, range: [[i32; 2]; 3], mut f: impl FnMut(usize, Vec3)) {
        let ui = self.coord[i];
        let nc = self.nc;
        for dz in range[2][0]..=range[2][1] {
            for dy in range[1][0]..=range[1][1] {
                for dx in range[0][0]..=range[0][1] {
                    let cu = [ui[0] + dx, ui[1] + dy, ui[2] + dz];
                    let mut j = self.head[self.cell_index(cu)];
                    while j != NIL {
                        let uj = self.coord[j as usize];
                        // (cu − uj) is a multiple of nc: the image index per axis.
                        let shift = [
                            ((cu[0] - uj[0]) / nc) as f64 * l,
                            ((cu[1] - uj[1]) / nc) as f64 * l,
                            ((cu[2] - uj[2]) / nc) as f64 * l,
                        ];
                        f(j as usize, shift);
                        j = self.next[j as usize];
                    }
                }
            }
        }
    }
}

/// The neighbour structure of a run.
#[derive(Clone, Debug)]
pub enum Space {
    Cells(CellList),
    AllPairs,
}
