//! Initial states: non-overlapping positions and velocities, from a seeded RNG.
//!
//! Positions: random sequential insertion, largest spheres first, with a grid for the overlap
//! test. Where insertion fails (dense monodisperse fluids), the spheres are put on an fcc
//! lattice and melted by an elastic EDMD run before the real run starts.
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

/// Packing fraction above which equal spheres start from a melted lattice.
const LATTICE_ABOVE_PHI: f64 = 0.3;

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
    // 2·10⁹ failed attempts first).
    if equal && mix.phi() > LATTICE_ABOVE_PHI {
        return lattice_melted(mix, rng, melt);
    }
    match random_insertion(mix, rng, false) {
        Some(p) => Ok(spatially_ordered(mix, p)),
        None if equal => lattice_melted(mix, rng, melt),
        None => Err(InputError::InitialState(format!(
            "random insertion of {} spheres at phi = {:.3} failed; mixtures of unequal sizes are supported up to phi = 0.3 \
             (equal diameters up to phi < 0.5)",
            mix.total_particles(),
            mix.phi()
        ))),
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
            let c = [grid.cell(x[0]), grid.cell(x[1]), grid.cell(x[2])];
            let nc = grid.nc as i64;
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
            let mut ok = true;
            let span = if 2 * range + 1 >= nc { 0..nc } else { -range..range + 1 };
            'search: for dz in span.clone() {
                for dy in span.clone() {
                    for dx in span.clone() {
                        let cc = if 2 * range + 1 >= nc {
                            [dx as usize, dy as usize, dz as usize]
                        } else {
                            [
                                (c[0] as i64 + dx).rem_euclid(nc) as usize,
                                (c[1] as i64 + dy).rem_euclid(nc) as usize,
                                (c[2] as i64 + dz).rem_euclid(nc) as usize,
                            ]
                        };
                        for k in grid.members(grid.index(cc)) {
                            let dk = diam[labels[k] as usize];
                            let s = 0.5 * (di + dk);
                            let mut d = [0.0; 3];
                            for a in 0..3 {
                                let v = pos[k][a] - x[a];
                                d[a] = v - grid.l * (v / grid.l).round();
                            }
                            if dot(d, d) < s * s {
                                ok = false;
                                break 'search;
                            }
                        }
                    }
                }
            }
            if ok {
                pos[i] = x;
                let idx = grid.index(c);
                grid.insert(idx, i);
                break;
            }
        }
    }
    Some(pos)
}

/// Equal spheres on an fcc lattice (sites picked at random when there are more sites than
/// spheres), then melted by an elastic run of 20 collisions per particle.
fn lattice_melted<R: Rng>(mix: &Mixture, rng: &mut R, neighbours: NeighbourMethod) -> Result<Vec<Vec3>, InputError> {
    let n = mix.total_particles();
    let l = mix.box_length;
    let m = ((n as f64 / 4.0).cbrt().ceil() as usize).max(1);
    let a = l / m as f64;
    let d = mix.max_diameter();
    if a / 2f64.sqrt() < d * (1.0 + 1e-9) {
        return Err(InputError::InitialState(format!(
            "phi = {:.3} is too dense for an fcc start with {n} spheres (nearest-neighbour distance {:.4} < diameter {d})",
            mix.phi(),
            a / 2f64.sqrt()
        )));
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
    let labels = species_labels(mix);
    // In space order from the start, so that the melt runs at full speed too.
    let sites = spatially_ordered(mix, sites);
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
    let mut w: World = World::new(&elastic, labels, sites, vel, opts);
    let target = 20 * n as u64;
    while w.collisions < target {
        if let super::world::Outcome::Idle = w.step() {
            break;
        }
    }
    Ok(spatially_ordered(mix, w.into_positions()))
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
}
