//! Initial states: non-overlapping positions and velocities, from a seeded RNG.
//!
//! Positions: random sequential insertion, largest spheres first, with a grid for the overlap
//! test. Above φ = 0.3 equal spheres are put on an fcc lattice, or where their number's
//! lattice is too dense at relaxed random positions, as unequal spheres are; either is melted
//! by an elastic EDMD run before the real run starts.
//!
//! Velocities (paper Sec. IV): each Cartesian component uniform about zero with the same
//! distribution for every species, so that γ starts at m1/m2; or Maxwellian at equal
//! temperatures. Then the total momentum is removed and the whole set scaled to T = 1.

use super::neighbours::NeighbourMethod;
use super::ordering::{permuted, spatial_order};
use super::particles::{dot, prefetch_at, Vec3};
use super::world::{EngineOptions, World};
use crate::error::InputError;
use crate::mixture::Mixture;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use std::ops::ControlFlow;

/// How initial velocities are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum VelocityInit {
    /// Components uniform in (−1, 1) for every species (the paper's choice).
    Uniform,
    /// Maxwellian at equal temperatures.
    Maxwell,
}

/// Species label of each particle: species 0 first, then 1, … .
pub fn species_labels(mix: &Mixture) -> Vec<u32> {
    let mut out = Vec::with_capacity(mix.total_particles());
    for (s, sp) in mix.species.iter().enumerate() {
        out.extend(std::iter::repeat_n(s as u32, sp.count));
    }
    out
}

/// Packing fraction above which spheres start from a melted lattice (equal sizes) or from
/// relaxed random positions, melted (unequal sizes), not from random insertion.
const DENSE_ABOVE_PHI: f64 = 0.3;

/// Random non-overlapping positions for the particles of `species_labels(mix)`.
pub fn positions<R: Rng + Clone>(mix: &Mixture, rng: &mut R) -> Result<Vec<Vec3>, InputError> {
    positions_for(mix, rng, NeighbourMethod::Auto)
}

/// `positions` for a run with neighbour structure `neighbours`: a dense start is melted with
/// cell grids when the run uses them (chosen for their memory, 103 B per particle at φ = 0.45
/// against the lists' 256 B), else with the engine's choice.
pub fn positions_for<R: Rng + Clone>(
    mix: &Mixture,
    rng: &mut R,
    neighbours: NeighbourMethod,
) -> Result<Vec<Vec3>, InputError> {
    let melt = match neighbours {
        NeighbourMethod::Cells => NeighbourMethod::Cells,
        _ => NeighbourMethod::Auto,
    };
    let equal = mix.num_species() == 1 || mix.species.iter().all(|s| s.diameter == mix.species[0].diameter);
    // Random insertion of equal spheres jams near φ = 0.38 and slows long before: above
    // φ = 0.3 start from the melted lattice at once (N = 10⁶ at φ = 0.45 would otherwise spend
    // 2·10⁹ failed attempts first). Unequal spheres above φ = 0.3 start from relaxed random
    // positions, melted likewise (insertion fails between φ = 0.4 and 0.45 for σ1/σ2 = 2, and a run at
    // φ = 0.4, N = 10⁶ took 130 s with it against 96 s so).
    // φ computed from the counts and the box is off the asked-for value by round-off
    // (0.30000000000000004 for `--phi 0.3`): φ = 0.3 itself is inserted, as documented.
    let dense = mix.phi() > DENSE_ABOVE_PHI + 1e-9;
    let inserted = if dense { None } else { random_insertion(mix, rng, false) };
    if inserted.is_none() && equal {
        // An fcc lattice of n spheres fits up to φ = 0.74 when n = 4m³, but holds 4⌈(n/4)^⅓⌉³
        // sites otherwise: N = 300 at φ = 0.45 is too dense for it (500 sites). Such runs
        // start from relaxed random positions, as unequal sizes do.
        if let Some(sites) = lattice(mix, rng) {
            return Ok(melted(mix, rng, sites, melt));
        }
    }
    match inserted {
        Some(p) => Ok(spatially_ordered(mix, p)),
        None => match relaxed(mix, rng) {
            Some(p) => Ok(melted(mix, rng, p, melt)),
            None => Err(InputError::InitialState(format!(
                "relaxing random positions of {} spheres at phi = {:.3} to remove their overlaps did not finish in {RELAX_MAX_SWEEPS} sweeps",
                mix.total_particles(),
                mix.phi()
            ))),
        },
    }
}

/// A uniform grid of buckets for overlap tests during insertion: a linked list per bucket
/// (head per bucket, link per sphere), two flat arrays. (A vector per bucket left millions of
/// small blocks behind, which the allocator kept resident after the set-up: 20 B per particle
/// at N = 10⁶.)
struct Grid {
    nc: usize,
    w: f64,
    l: f64,
    head: Vec<u32>,
    next: Vec<u32>,
}

const NONE: u32 = u32::MAX;

/// Buckets per edge of the insertion grid for n spheres in a box of edge l: buckets at least
/// `reach` wide, and at most 256 per edge or, beyond that, eight per sphere (32 B of heads
/// each, less than the engine's records, which replace them). A fixed cap of 256 per edge
/// left six spheres per bucket at N = 10⁸, φ = 0.1, 27 buckets of them tested per attempt:
/// at N = 3 × 10⁷ the insertion took 175 s with it, 130 s with one bucket per sphere, 104 s
/// with two, 82 s with buckets `reach` wide (docs/PERFORMANCE.md, twenty-fourth session).
fn buckets_per_edge(l: f64, reach: f64, n: usize) -> usize {
    let cap = (((8 * n) as f64).cbrt() as usize).max(256);
    ((l / reach).floor() as usize).clamp(1, cap)
}

impl Grid {
    fn new(l: f64, reach: f64, n: usize) -> Self {
        let nc = buckets_per_edge(l, reach, n);
        Grid {
            nc,
            w: l / nc as f64,
            l,
            head: vec![NONE; nc * nc * nc],
            next: vec![NONE; n],
        }
    }
    fn insert(&mut self, cell: usize, i: usize) {
        self.next[i] = self.head[cell];
        self.head[cell] = i as u32;
    }
    /// The spheres of bucket `cell`.
    fn members(&self, cell: usize) -> impl Iterator<Item = usize> + '_ {
        let first = self.head[cell];
        std::iter::successors((first != NONE).then_some(first as usize), |&k| {
            let n = self.next[k];
            (n != NONE).then_some(n as usize)
        })
    }
    fn cell(&self, x: f64) -> usize {
        ((x / self.w) as usize).min(self.nc - 1)
    }
    fn index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.nc + c[1]) * self.nc + c[0]
    }

    fn insert_at(&mut self, x: Vec3, i: usize) {
        let c = self.index([self.cell(x[0]), self.cell(x[1]), self.cell(x[2])]);
        self.insert(c, i);
    }
    fn clear(&mut self) {
        self.head.fill(NONE);
    }
    /// a − b in the nearest periodic image.
    fn separation(&self, a: Vec3, b: Vec3) -> Vec3 {
        std::array::from_fn(|k| {
            let v = a[k] - b[k];
            v - self.l * (v / self.l).round()
        })
    }

    /// Calls `f` with each sphere in the buckets within `range` of x's (all buckets if that
    /// span wraps the box), until `f` breaks.
    fn for_each_near(&self, x: Vec3, range: i64, mut f: impl FnMut(usize) -> ControlFlow<()>) -> ControlFlow<()> {
        let nc = self.nc as i64;
        let c = [self.cell(x[0]), self.cell(x[1]), self.cell(x[2])];
        let all = 2 * range + 1 >= nc;
        let span = if all { 0..nc } else { -range..range + 1 };
        // |d| ≤ range < nc here: one add or subtract wraps. (With an integer division per
        // bucket and axis, the relaxation's sweeps took 1.37× as long, and the set-up of 2 × 10⁶
        // equal spheres at φ = 0.25 18.4 s against 16.1 s.)
        let wrap = |c: usize, d: i64| {
            let v = c as i64 + d;
            (if v < 0 {
                v + nc
            } else if v >= nc {
                v - nc
            } else {
                v
            }) as usize
        };
        for dz in span.clone() {
            for dy in span.clone() {
                for dx in span.clone() {
                    let cc = if all {
                        [dx as usize, dy as usize, dz as usize]
                    } else {
                        [wrap(c[0], dx), wrap(c[1], dy), wrap(c[2], dz)]
                    };
                    for k in self.members(self.index(cc)) {
                        f(k)?;
                    }
                }
            }
        }
        ControlFlow::Continue(())
    }

    /// The 27 buckets around x's, wrapped (the grid has at least 3 per edge).
    fn around(&self, x: Vec3) -> [usize; 27] {
        let nc = self.nc;
        let c = [self.cell(x[0]), self.cell(x[1]), self.cell(x[2])];
        let w = |k: usize, d: usize| (c[k] + nc + d - 1) % nc;
        std::array::from_fn(|q| self.index([w(0, q % 3), w(1, q / 3 % 3), w(2, q / 9)]))
    }
}

/// Random non-overlapping positions between hard walls at z = 0 and z = L (every sphere at
/// least its radius from each wall); random insertion only.
pub fn positions_between_walls<R: Rng + Clone>(mix: &Mixture, rng: &mut R) -> Result<Vec<Vec3>, InputError> {
    random_insertion(mix, rng, true).map(|p| spatially_ordered(mix, p)).ok_or_else(|| {
        InputError::InitialState(format!(
            "random insertion of {} spheres between walls at phi = {:.3} failed; wall runs are supported up to phi = 0.3",
            mix.total_particles(),
            mix.phi()
        ))
    })
}

/// From this many spheres on, the insertion asks ahead for what its attempts will read (at
/// N = 10⁸ an attempt otherwise waits on some twenty cache misses in turn); below it the
/// grid fits in cache.
const INSERTION_AHEAD_FROM: usize = 100_000;

fn random_insertion<R: Rng + Clone>(mix: &Mixture, rng: &mut R, walls: bool) -> Option<Vec<Vec3>> {
    let ahead = mix.total_particles() >= INSERTION_AHEAD_FROM;
    random_insertion_with(mix, rng, walls, ahead)
}

/// `random_insertion`, asking ahead (`INSERTION_AHEAD_FROM`) if `ahead`: the same positions
/// either way, and the generator left in the same state.
fn random_insertion_with<R: Rng + Clone>(mix: &Mixture, rng: &mut R, walls: bool, ahead: bool) -> Option<Vec<Vec3>> {
    let l = mix.box_length;
    let labels = species_labels(mix);
    let n = labels.len();
    let diam: Vec<f64> = mix.species.iter().map(|s| s.diameter).collect();
    // Insert the largest spheres first.
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| diam[labels[b] as usize].total_cmp(&diam[labels[a] as usize]));
    let dmax = mix.max_diameter();
    let dmin = diam.iter().cloned().fold(f64::INFINITY, f64::min);
    // Bucket width: the smallest contact distance with the largest sphere, so each bucket stays
    // small; the search range then covers the largest contact distance.
    let reach = 0.5 * (dmax + dmin);
    let grid_w = reach.max(dmin);
    let mut grid = Grid::new(l, grid_w, n);
    let mut pos = vec![[0.0; 3]; n];
    let max_attempts: u64 = 20_000 + 2_000 * n as u64;
    let mut attempts: u64 = 0;
    let ahead = ahead && grid.nc >= 3;
    for &i in &order {
        let di = diam[labels[i] as usize];
        // Buckets within the largest contact distance of this sphere.
        let range = ((0.5 * (di + dmax) / grid.w).ceil() as i64).max(1);
        loop {
            attempts += 1;
            if attempts > max_attempts {
                return None;
            }
            let (a, b) = (rng.gen::<f64>() * l, rng.gen::<f64>() * l);
            let z = if walls {
                0.5 * di + rng.gen::<f64>() * (l - di)
            } else {
                rng.gen::<f64>() * l
            };
            let x = [a, b, z];
            if ahead && range == 1 {
                // Hints only, which change nothing drawn or decided: the buckets of the next
                // attempt (its three numbers read from a copy of the generator; between walls
                // its z is a little off, which costs only the hint), and the first members of
                // this attempt's buckets (whose heads the last attempt asked for).
                let mut peek = rng.clone();
                let y = [peek.gen::<f64>() * l, peek.gen::<f64>() * l, peek.gen::<f64>() * l];
                for b in grid.around(y) {
                    prefetch_at::<false, _>(&grid.head, b);
                }
                for b in grid.around(x) {
                    let k = grid.head[b];
                    if k != NONE {
                        prefetch_at::<false, _>(&pos, k as usize);
                        prefetch_at::<false, _>(&grid.next, k as usize);
                    }
                }
            }
            let ok = grid
                .for_each_near(x, range, |k| {
                    let s = 0.5 * (di + diam[labels[k] as usize]);
                    let d = grid.separation(pos[k], x);
                    if dot(d, d) < s * s {
                        ControlFlow::Break(())
                    } else {
                        ControlFlow::Continue(())
                    }
                })
                .is_continue();
            if ok {
                pos[i] = x;
                grid.insert_at(x, i);
                break;
            }
        }
    }
    Some(pos)
}

/// Equal spheres on an fcc lattice (sites picked at random when there are more sites than
/// spheres), in space order; None (the random number generator untouched) if the lattice's
/// nearest-neighbour distance is below the diameter.
fn lattice<R: Rng>(mix: &Mixture, rng: &mut R) -> Option<Vec<Vec3>> {
    let n = mix.total_particles();
    let l = mix.box_length;
    let m = ((n as f64 / 4.0).cbrt().ceil() as usize).max(1);
    let a = l / m as f64;
    if a / 2f64.sqrt() < mix.max_diameter() * (1.0 + 1e-9) {
        return None;
    }
    let basis = [[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]];
    let mut sites = Vec::with_capacity(4 * m * m * m);
    for z in 0..m {
        for y in 0..m {
            for x in 0..m {
                for b in &basis {
                    sites.push([
                        (x as f64 + b[0] + 0.25) * a,
                        (y as f64 + b[1] + 0.25) * a,
                        (z as f64 + b[2] + 0.25) * a,
                    ]);
                }
            }
        }
    }
    // Partial Fisher–Yates: a random subset of n sites.
    for k in 0..n {
        let r = rng.gen_range(k..sites.len());
        sites.swap(k, r);
    }
    sites.truncate(n);
    // In space order from the start, so that the melt runs at full speed too.
    Some(spatially_ordered(mix, sites))
}

/// Pairs closer than their contact distance × (1 + `RELAX_MARGIN`) are pushed apart, so that
/// the relaxation ends with most gaps open by a margin, not just touching.
const RELAX_MARGIN: f64 = 0.03;

/// Over-relaxation of the pushes: each pair is pushed `RELAX_OVER` times the way to its
/// margin. Sweeps needed at N = 10⁵, φ = 0.45, σ1/σ2 = 2 (and 4): 108 (275) with 1.0 and a
/// margin of 0.01, 74 (114) with 1.3; with a margin of 0.03, 35 (71) with 1.6, 26 (38) with
/// 1.8, 25 (31) with 2.0, 50 (39) with 2.5, and 3.0 did not converge. 1.8 keeps clear of that
/// edge: from 1.25 to 10 in size ratio and 0.32 to 0.49 in φ it took 13–61 sweeps.
const RELAX_OVER: f64 = 1.8;

/// Sweeps after which the overlap relaxation gives up.
const RELAX_MAX_SWEEPS: usize = 2_000;

/// Random positions made overlap free by relaxation: every sphere at a uniform random point,
/// then sweeps in which every pair closer than its contact distance × (1 + `RELAX_MARGIN`) is
/// pushed apart along its line of centres by `RELAX_OVER` × that shortfall, shared as the
/// other's share of their volume σ³ (so that a large sphere moves little among small ones),
/// all pushes of a sweep applied together, until no pair overlaps. This is over-relaxed
/// steepest descent of a harmonic overlap energy, which reaches zero below jamming (φ ≈ 0.64
/// for equal spheres, more for mixtures), where random insertion jams near φ = 0.38 for equal
/// spheres and fails between φ = 0.4 and 0.45 for σ1/σ2 = 2. None after `RELAX_MAX_SWEEPS` sweeps.
fn relaxed<R: Rng>(mix: &Mixture, rng: &mut R) -> Option<Vec<Vec3>> {
    let l = mix.box_length;
    let labels = species_labels(mix);
    let n = labels.len();
    let diam: Vec<f64> = mix.species.iter().map(|s| s.diameter).collect();
    let pos: Vec<Vec3> = (0..n)
        .map(|_| [rng.gen::<f64>() * l, rng.gen::<f64>() * l, rng.gen::<f64>() * l])
        .collect();
    // In space order, so that the sweeps read neighbours from nearby memory (the spheres move
    // by less than a diameter in all).
    let mut pos = spatially_ordered(mix, pos);
    let dmin = diam.iter().cloned().fold(f64::INFINITY, f64::min);
    let grow = 1.0 + RELAX_MARGIN;
    // Each pair is met once, from its larger sphere (or, of equals, the lower index): buckets
    // as wide as the smallest spheres' reach, and a sphere searches as far as its own.
    let mut grid = Grid::new(l, dmin * grow, n);
    let vol: Vec<f64> = diam.iter().map(|d| d.powi(3)).collect();
    let mut shift = vec![[0.0; 3]; n];
    for _ in 0..RELAX_MAX_SWEEPS {
        grid.clear();
        for (i, &x) in pos.iter().enumerate() {
            grid.insert_at(x, i);
        }
        shift.fill([0.0; 3]);
        let mut overlaps = false;
        for i in 0..n {
            let si = labels[i] as usize;
            let di = diam[si];
            let range = ((di * grow / grid.w).ceil() as i64).max(1);
            let x = pos[i];
            let _ = grid.for_each_near(x, range, |k| {
                let sk = labels[k] as usize;
                let dk = diam[sk];
                if dk > di || (dk == di && k <= i) {
                    return ControlFlow::Continue(());
                }
                let contact = 0.5 * (di + dk);
                let d = grid.separation(x, pos[k]);
                let r2 = dot(d, d);
                if r2 < (contact * grow).powi(2) {
                    overlaps |= r2 < contact * contact;
                    let r = r2.sqrt();
                    // Coincident centres (never met in practice) part along x.
                    let e = if r > 0.0 { d.map(|c| c / r) } else { [1.0, 0.0, 0.0] };
                    let step = RELAX_OVER * (contact * grow - r) / (vol[si] + vol[sk]);
                    let (wi, wk) = (step * vol[sk], step * vol[si]);
                    for a in 0..3 {
                        shift[i][a] += wi * e[a];
                        shift[k][a] -= wk * e[a];
                    }
                }
                ControlFlow::Continue(())
            });
        }
        if !overlaps {
            return Some(pos);
        }
        for (x, s) in pos.iter_mut().zip(&shift) {
            for a in 0..3 {
                let y = x[a] + s[a];
                x[a] = y - l * (y / l).floor();
                // y just below 0 can round to l itself.
                if x[a] >= l {
                    x[a] = 0.0;
                }
            }
        }
    }
    None
}

/// Positions `start` (species by species, overlap free) after an elastic run of 20 collisions
/// per particle from Maxwellian velocities, in space order.
fn melted<R: Rng>(mix: &Mixture, rng: &mut R, start: Vec<Vec3>, neighbours: NeighbourMethod) -> Vec<Vec3> {
    let n = mix.total_particles();
    let labels = species_labels(mix);
    let mut elastic = mix.clone();
    for a in &mut elastic.alpha {
        *a = 1.0;
    }
    let vel = velocities(mix, &labels, VelocityInit::Maxwell, rng);
    let opts = EngineOptions {
        neighbours,
        shell: None,
        rescale: false,
        drive: super::drivers::Drive::None,
    };
    let mut w: World = World::new(&elastic, labels, start, vel, opts);
    let target = 20 * n as u64;
    while w.collisions < target {
        if let super::world::Outcome::Idle = w.step() {
            break;
        }
    }
    spatially_ordered(mix, w.into_positions())
}

/// The positions of each species reordered along a space-filling curve (`ordering.rs`): which
/// sphere of a species sits where is arbitrary, and neighbours in space then sit close in
/// memory.
fn spatially_ordered(mix: &Mixture, pos: Vec<Vec3>) -> Vec<Vec3> {
    let labels = species_labels(mix);
    let order = spatial_order(&labels, &pos, mix.box_length, mix.max_diameter());
    permuted(&pos, &order, 1)
}

/// Initial velocities: total momentum zero, T = (2/3) E/N = 1.
pub fn velocities<R: Rng>(mix: &Mixture, labels: &[u32], kind: VelocityInit, rng: &mut R) -> Vec<Vec3> {
    let mass: Vec<f64> = mix.species.iter().map(|s| s.mass).collect();
    let mut v: Vec<Vec3> = labels
        .iter()
        .map(|&s| match kind {
            VelocityInit::Uniform => [
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            ],
            VelocityInit::Maxwell => {
                let sd = (1.0 / mass[s as usize]).sqrt();
                let mut c = [0.0; 3];
                for ck in &mut c {
                    let z: f64 = StandardNormal.sample(rng);
                    *ck = sd * z;
                }
                c
            }
        })
        .collect();
    let mut p = [0.0; 3];
    let mut mtot = 0.0;
    for (vi, &s) in v.iter().zip(labels) {
        let m = mass[s as usize];
        mtot += m;
        for k in 0..3 {
            p[k] += m * vi[k];
        }
    }
    let mut ke = 0.0;
    for (vi, &s) in v.iter_mut().zip(labels) {
        for k in 0..3 {
            vi[k] -= p[k] / mtot;
        }
        ke += 0.5 * mass[s as usize] * dot(*vi, *vi);
    }
    let t = 2.0 * ke / (3.0 * labels.len() as f64);
    let f = (1.0 / t).sqrt();
    for vi in &mut v {
        for vk in vi.iter_mut() {
            *vk *= f;
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Asking ahead during the insertion changes nothing: the same positions bit for bit, in
    /// a box and between walls, and the generator in the same state after (the velocities
    /// are drawn from it next).
    #[test]
    fn insertion_asking_ahead_changes_nothing() {
        use crate::mixture::{Amounts, MixtureSpec};
        use rand::SeedableRng;
        let spec = MixtureSpec {
            masses: vec![1.0, 2.0],
            diameters: vec![1.0, 1.3],
            amounts: Amounts::Counts(vec![15_000, 5_000]),
            phi: 0.15,
            particles: 20_000,
            alpha: vec![1.0; 4],
            binary_names: false,
        };
        let mix = Mixture::new(&spec).unwrap();
        for walls in [false, true] {
            let mut a = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(11);
            let mut b = a.clone();
            let pa = random_insertion_with(&mix, &mut a, walls, false).unwrap();
            let pb = random_insertion_with(&mix, &mut b, walls, true).unwrap();
            assert!(pa
                .iter()
                .zip(&pb)
                .all(|(x, y)| x.map(f64::to_bits) == y.map(f64::to_bits)));
            assert_eq!(
                a.gen::<u64>(),
                b.gen::<u64>(),
                "walls = {walls}: generators differ after"
            );
        }
    }

    /// The insertion grid keeps its buckets below one sphere on average at any N (at φ = 0.1,
    /// buckets one diameter wide hold 6φ/π ≈ 0.19), so that an attempt tests a few spheres, not
    /// dozens: at N = 10⁸ the old cap of 256 per edge gave 6.0. And the heads stay within
    /// eight per sphere.
    #[test]
    fn insertion_buckets_stay_small_at_any_size() {
        let phi: f64 = 0.1;
        for n in [1_000usize, 1_000_000, 10_000_000, 100_000_000, 1_000_000_000] {
            let l = (n as f64 * std::f64::consts::PI / (6.0 * phi)).cbrt();
            let nc = buckets_per_edge(l, 1.0, n) as f64;
            let per_bucket = n as f64 / nc.powi(3);
            assert!(per_bucket < 1.0, "N = {n}: {per_bucket:.2} spheres per bucket");
            assert!(
                nc.powi(3) <= (8 * n).max(256usize.pow(3)) as f64,
                "N = {n}: {nc} buckets per edge"
            );
            assert!(l / nc >= 1.0, "N = {n}: buckets narrower than the reach");
        }
    }

    /// The relaxation leaves no pair overlapping (every pair tested, not only the grid's),
    /// for three sizes up to 5 : 1 at φ = 0.49, beyond what random insertion reaches, and for
    /// a box of only a few buckets per edge; and the same seed gives the same positions.
    #[test]
    fn relaxation_leaves_no_overlap_at_phi_0_49() {
        use crate::mixture::{Amounts, MixtureSpec};
        use rand::SeedableRng;
        for (counts, diameters) in [
            (vec![2_400, 300, 20], vec![1.0, 2.0, 5.0]),
            (vec![40, 10], vec![1.0, 1.6]),
        ] {
            let n: usize = counts.iter().sum();
            let spec = MixtureSpec {
                masses: vec![1.0; counts.len()],
                diameters: diameters.clone(),
                amounts: Amounts::Counts(counts.clone()),
                phi: 0.49,
                particles: n,
                alpha: vec![1.0; counts.len() * counts.len()],
                binary_names: false,
            };
            let mix = Mixture::new(&spec).unwrap();
            let labels = species_labels(&mix);
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
            let pos = relaxed(&mix, &mut rng.clone()).expect("relaxation finished");
            let again = relaxed(&mix, &mut rng).unwrap();
            assert!(pos.iter().zip(&again).all(|(a, b)| a == b));
            let l = mix.box_length;
            for i in 0..n {
                assert!(
                    pos[i].iter().all(|&c| (0.0..l).contains(&c)),
                    "sphere {i} outside the box"
                );
                for j in 0..i {
                    let s = 0.5 * (diameters[labels[i] as usize] + diameters[labels[j] as usize]);
                    let d: Vec3 = std::array::from_fn(|k| {
                        let v = pos[i][k] - pos[j][k];
                        v - l * (v / l).round()
                    });
                    assert!(dot(d, d) >= s * s, "spheres {i} and {j} overlap at {diameters:?}");
                }
            }
        }
    }
}
