//! The state of one EDMD run and its event loop.
//!
//! The loop: take the earliest event from the calendar; if it is a collision whose partner has
//! changed since the prediction (event counter), predict the particle again; otherwise move the
//! two particles to the contact time, apply the collision rule, and predict both again. Cell
//! crossings only change the particle's cell and predict it again. Thermostat kicks and walls
//! are further variants of `EventKind` handled in the same match.
//!
//! **Velocity rescaling.** In a cooling run the velocities shrink without bound. Whenever the
//! kinetic energy has fallen by a factor 4, every velocity is multiplied by 2 and every time
//! (the clock, local times, calendar entries) by 1/2. Scaling by a power of two is exact in
//! binary floating point, and every position `x + v (t − t_i)` and every predicted time is then
//! exactly the same number in the new units: the collision sequence is bit-for-bit unchanged.
//! Real (unscaled) quantities follow from `scale_exp` K: v_real = v·2^−K, t_real = t·2^K.

use super::autotune::Switch;
use super::calendar::{Calendar, TournamentTree};
use super::candidates::{Candidate, CandidateTable, Ranking, TwoCandidates};
use super::collide::{self, PairTable};
use super::drivers::{Drive, DriveRecord};
use super::lookahead::Lookahead;
use super::neighbours::{default_shell, CellList, NeighbourMethod, ScanPlan, Space, PREFETCH_ABOVE};
use super::particles::{
    axpy, dot, image_shift, prefetch, prefetch_ahead, prefetch_ahead_at, prefetch_at, select_f64, sub, Particles, Vec3,
};
use super::predict::{contact_time, contact_times_nearest, crossing_time, Partners, LANES, TAIL_LANES};
use super::shell_lists::ShellLists;
use crate::mixture::Mixture;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Exp, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;

/// A particle's pending event.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EventKind {
    None,
    /// With the particle's first collision candidate (`Candidate`, kept beside the records):
    /// the partner is not stored twice.
    Collision,
    /// Leaving a fine cell (`CellList`) along `axis`, up or down.
    Cross {
        axis: u8,
        up: bool,
    },
    /// A white-noise kick.
    Kick,
    /// Reflection at the wall z = 0 (`top` false) or z = L.
    Wall {
        top: bool,
    },
    /// The particle leaves its neighbour-list shell: rebuild its list.
    Rebuild,
}

impl EventKind {
    /// Into the 16 bits a `Record` keeps: the variant in the low 3 bits, its fields above.
    /// A crossing's (axis, direction) take 3 bits as axis·2 + up (`cross_code`).
    #[inline(always)]
    pub fn pack(self) -> u16 {
        match self {
            EventKind::None => 0,
            EventKind::Collision => 1,
            EventKind::Kick => 2,
            EventKind::Rebuild => 3,
            EventKind::Wall { top } => 4 | (top as u16) << 3,
            EventKind::Cross { axis, up } => Self::cross_code(axis as usize, up),
        }
    }

    /// The packed form of a crossing along `axis`.
    #[inline(always)]
    pub fn cross_code(axis: usize, up: bool) -> u16 {
        5 | ((axis << 1 | up as usize) << 3) as u16
    }

    /// The inverse of `pack`.
    #[inline(always)]
    pub fn unpack(x: u16) -> EventKind {
        let f = x >> 3;
        match x & 7 {
            1 => EventKind::Collision,
            2 => EventKind::Kick,
            3 => EventKind::Rebuild,
            4 => EventKind::Wall { top: f != 0 },
            5 => EventKind::Cross {
                axis: (f >> 1 & 3) as u8,
                up: f & 1 == 1,
            },
            _ => EventKind::None,
        }
    }
}

/// What a collision did, in real units, as handed to observers.
#[derive(Clone, Copy, Debug)]
pub struct CollisionRecord {
    pub i: u32,
    pub j: u32,
    pub species_i: u32,
    pub species_j: u32,
    /// Real time of the collision.
    pub time: f64,
    /// Impulse transferred along σ̂.
    pub impulse: f64,
    /// r_ij · Δp_j = σ_ij J, the collision's contribution to the virial.
    pub virial: f64,
    pub energy_lost: f64,
}

/// The outcome of one step of the event loop.
#[derive(Clone, Copy, Debug)]
pub enum Outcome {
    Collision(CollisionRecord),
    /// A kick or a wall reflection.
    Driven(DriveRecord),
    /// A cell crossing or a stale event: the state changed only in bookkeeping.
    Internal,
    /// No particle has any future event.
    Idle,
}

/// Run options of the engine.
#[derive(Clone, Copy, Debug)]
pub struct EngineOptions {
    pub neighbours: NeighbourMethod,
    /// Shell width of the neighbour lists relative to the smallest diameter, the same for
    /// every sphere (δ = shell·d_min); None: `default_shell(φ, σ_max/σ_min)`.
    pub shell: Option<f64>,
    /// Rescale velocities by powers of two as the system cools (on by default; always off
    /// for driven runs).
    pub rescale: bool,
    pub drive: Drive,
}

impl Default for EngineOptions {
    fn default() -> Self {
        EngineOptions {
            neighbours: NeighbourMethod::Auto,
            shell: None,
            rescale: true,
            drive: Drive::None,
        }
    }
}

/// One EDMD system.
pub struct World<C: Calendar = TournamentTree> {
    pub pairs: PairTable,
    pub p: Particles,
    /// The collision candidates found by the last scan of each particle (kept across its cell
    /// crossings and list rebuilds): the earliest, and with neighbour lists the second
    /// earliest, which replaces a first that went stale (`candidates.rs`).
    cands: CandidateTable,
    calendar: C,
    space: Space,
    box_length: f64,
    /// Simulation clock (scaled units).
    time: f64,
    /// K: v_real = v·2^−K, t_real = t·2^K.
    scale_exp: i32,
    rescale: bool,
    /// Kinetic energy per species (scaled units), updated at each collision.
    ke: Vec<f64>,
    /// Kinetic energy at the last rescaling (scaled units).
    ke_ref: f64,
    /// Momentum per species (scaled units).
    mom: Vec<Vec3>,
    counts: Vec<usize>,
    drive: Drive,
    /// Next kick time of each particle (white noise).
    next_kick: Vec<f64>,
    /// Standard deviation of a kick component.
    kick_sd: f64,
    rng: Xoshiro256PlusPlus,
    /// Periodic in z (false with walls).
    periodic_z: bool,
    /// Radius of each species (wall contact).
    radius: Vec<f64>,
    pub collisions: u64,
    pub events_processed: u64,
    /// Events that came due with a partner changed since the prediction.
    pub stale_events: u64,
    /// Neighbour-list rebuilds (shell exits).
    pub rebuilds: u64,
    /// Renumber the particles in space order every this many collisions (0: never).
    reorder_every: u64,
    next_reorder: u64,
    /// The particle records exceed 256 KiB (N > 4096): prefetching an event's data pays. In
    /// smaller systems everything sits in the L2 cache and prefetches only cost instructions.
    prefetch: bool,
    /// Cells and records beyond 6 MiB (N > 98 304, the engine's arrays past the ~12 MiB of
    /// cache this machine kind gives a guest; `PREFETCH_NEXT_ABOVE`), or lists and records
    /// beyond 1.5 MiB (N > 24 576; `LISTS_PREFETCH_NEXT_ABOVE`): each event
    /// also asks ahead for what the next four events will read (`step`), their particles
    /// known from `ahead`. Where the arrays fit in cache, finding those events costs more than
    /// it saves.
    prefetch_next: bool,
    /// With lists and records beyond 16 MiB (N > 262 144; `LISTS_REBUILD_CELLS_AGAIN_ABOVE`):
    /// stage three asks again for the anchor cells of the next event's rebuild, which stage
    /// two asked for two events earlier.
    rebuild_cells_again: bool,
    /// The next events' particles (hints).
    ahead: Lookahead,
    /// With cells: the cells of the events three to one ahead, from the second stage of
    /// asking ahead to the third (a ring, the older plans kept: a plan is found by its
    /// particle and event kind). Boxed and taken out while a stage fills one, so that the
    /// stage can read the rest of the world without copying it.
    plans: Option<Box<[ScanPlan; PLANS]>>,
    /// Plans made so far (the next goes into slot `plan_count % PLANS`).
    plan_count: usize,
    /// The second stage of asking ahead is still to run in this event (`ask_ahead_midway`).
    stage_two_due: bool,
    /// With cells of several sizes: whether the small spheres' plans take in the big
    /// spheres' grid (`CellList::set_plan_coarse`), chosen by timing both as the run goes
    /// (`autotune`), and the clock it reads.
    coarse_plans: Option<(Switch, std::time::Instant)>,
}

/// Scan plans kept (`World::plans`): more than the up to four in flight (an event's and its
/// partner's, for the next two events), so that one made for an event that was put off is
/// still found when it comes.
const PLANS: usize = 8;

/// How far ahead each stage of asking ahead works (`World::step`), in events: at the event's
/// start the records (with candidate, calendar path and cell link or list) of the fourth
/// next event and the cells' first members (with lists a collision's partner's neighbours,
/// or a rebuild's anchor cells again: `rebuild_cells_again`) of the next; midway through the
/// event (`ask_ahead_midway`) the cells' heads (with lists the neighbours' records, or a
/// rebuild's anchor cells) of the third next. Each stage has one or two events' time for its
/// misses before the next one reads them. Against the lookahead before (records two events
/// ahead, heads and members of the next event, the events found by a walk of the tree each
/// event): 1.03–1.08 at N = 10⁶, the σ1/σ2 = 4 mixture 0.98; with the events known exactly
/// (a replayed run), 1.15–1.30 (docs/PERFORMANCE.md, twenty-fifth session). Until the thirty-second session
/// the heads too were asked for at the start, two events ahead: an event's prefetches came
/// in one burst, and those beyond the core's miss buffers waited for one to free (about half
/// of `step`'s samples at N = 10⁶, thirty-first session). Midway, three ahead, alternated
/// with the start in one process: 1.00–1.07 at N = 10⁶, φ = 0.1 (two ahead: 0.93;
/// thirty-second session). The lists' stage two stayed at the start, two ahead, until the
/// thirty-eighth session; midway, three ahead: 1.064 and 1.058 at N = 10⁶ (φ = 0.45), 1.026
/// and 1.041 at 2 × 10⁵, in both orders of an in-process alternation (two ahead midway
/// level with three, four ahead 0.98–0.99).
const RECORDS_AHEAD: usize = 4;
const CELLS_AHEAD: usize = 3;
const MEMBERS_AHEAD: usize = 1;
/// With cells, a collision's partner's records are asked for this many events ahead (at the
/// event's start), its cells' heads `CELLS_AHEAD` and their first members `MEMBERS_AHEAD`
/// ahead. Its scan after the collision had waited on three misses in a row (link, heads,
/// members): 1.04–1.07 at N = 10⁶, φ = 0.1 and 0.2 with the partner's cells planned (its
/// records 2 ahead, members at the event's start), +0–2 % more with all its records
/// (candidate, calendar path) asked for, level with the stages one event earlier. For the
/// σ1/σ2 = 4 mixture level to 0.94 while its big spheres' scans were not planned (twenty-sixth
/// session), 1.00–1.015 with them (thirty-sixth); since its small spheres' scans of the big
/// spheres' grid start from a word the plan asks for (`CellList::scan_around`), 1.027 in both
/// orders of an in-process alternation at N = 10⁶ (docs/PERFORMANCE.md, thirty-seventh
/// session).
const PARTNER_AHEAD: usize = 3;

/// The next slot of the plans' ring (`World::plans`), cleared; `count` counts the plans made.
#[inline(always)]
fn fresh_plan<'a>(plans: &'a mut [ScanPlan; PLANS], count: &mut usize) -> &'a mut ScanPlan {
    let plan = &mut plans[*count % PLANS];
    *count += 1;
    plan.clear();
    plan
}

/// Systems from this size on are renumbered in space order as they run (below it their data
/// fit in cache and the order does not matter).
const REORDER_FROM_N: usize = 50_000;
/// Collisions per particle between renumberings: particles diffuse a few cells in that time.
/// The cost is small by estimate, not measured apart: a sort of 10⁶ keys and a copy of each
/// array take well under a second, 20 collisions per particle at N = 10⁶ about two minutes.
const REORDER_COLLISIONS_PER_PARTICLE: u64 = 20;

/// Records beyond this size make `World::prefetch_next` pay: the engine's arrays (~120 B per
/// particle with cells) then exceed the ~12 MiB of cache this machine kind gives a guest
/// (`cargo bench --bench memory_latency`). It was 16 MiB (N > 2¹⁸) until the twenty-ninth
/// session, which measured, asking ahead against not, in one process in turn (2 rounds
/// each): N = 1.4 × 10⁵ 1.15–1.87, 2 × 10⁵ 0.98–2.07, 10⁵ 0.86–1.76 (the mixture 0.90–1.10),
/// 7 × 10⁴ 0.84–1.25 (docs/PERFORMANCE.md, "Twenty-ninth session").
const PREFETCH_NEXT_ABOVE: usize = 6 << 20;
/// With neighbour lists (~265 B per particle, and an event that reads ~16 neighbours' records
/// and rows) asking ahead pays from smaller N: from 1.5 MiB of records (N > 24 576). The
/// thirty-eighth session measured, asking ahead against not at φ = 0.45 in both orders of an
/// in-process alternation (CPU C, 32 MiB L3): N = 8 000 0.88, 0.89; 16 000 0.92, 0.89;
/// 24 000 0.98, 0.97; 32 000 1.05, 1.10; 64 000 1.09, 1.12.
const LISTS_PREFETCH_NEXT_ABOVE: usize = 3 << 19;
/// With lists, stage three asks again for a rebuild's anchor cells (27 blocks of slots, 54
/// lines) from 16 MiB of records (N > 262 144). In both orders of an in-process alternation
/// (φ = 0.45, CPU C, thirty-ninth session): N = 10⁶ 1.045 and 1.043, 4 × 10⁵ 1.036 and
/// 1.032, 2 × 10⁵ 1.002 and 1.020, 32 000 0.977 and 0.978. (Without stage two's request
/// N = 10⁶ ran 0.956 and 0.955 times as fast, without the rebuild's own 0.966 and 0.972: each
/// of the three pays.)
const LISTS_REBUILD_CELLS_AGAIN_ABOVE: usize = 16 << 20;

impl<C: Calendar> World<C> {
    /// A system with the given positions (inside [0, L)³, non-overlapping) and velocities.
    ///
    /// From `REORDER_FROM_N` particles on they are numbered along the Morton curve of their
    /// positions (`ordering::morton_order`), whatever the order given, the species interleaved:
    /// neighbours of any species then lie close in memory (a set-up orders each species apart;
    /// interleaved, the Fig. 1 case ran 1.00–1.015 times as fast at N = 10⁶:
    /// docs/PERFORMANCE.md, twentieth session). With cells and several sizes, each size class
    /// then takes a block of its own (`ordering::group_by_size`).
    pub fn new(
        mix: &Mixture,
        mut species: Vec<u32>,
        mut pos: Vec<Vec3>,
        mut vel: Vec<Vec3>,
        opts: EngineOptions,
    ) -> Self {
        let n = pos.len();
        assert_eq!(vel.len(), n);
        assert_eq!(species.len(), n);
        let l = mix.box_length;
        if n >= REORDER_FROM_N {
            use super::ordering::{group_by_size, morton_order, permute_in_place};
            let mut order = morton_order(n, |i| pos[i], l, mix.max_diameter());
            // As `sort_spatially` with cells (lists fall back to them only in small boxes).
            let diameters: Vec<f64> = mix.species.iter().map(|sp| sp.diameter).collect();
            let several_sizes = diameters.iter().any(|&d| d != diameters[0]);
            if several_sizes && opts.neighbours.resolve(mix) != NeighbourMethod::Lists {
                group_by_size(&mut order, |k| diameters[species[k] as usize]);
            }
            permute_in_place(&mut pos, &order, 1);
            permute_in_place(&mut vel, &order, 1);
            permute_in_place(&mut species, &order, 1);
        }
        let pairs = PairTable::new(mix);
        let periodic_z = !opts.drive.has_walls();
        let mut counts = vec![0; mix.num_species()];
        for &s in &species {
            counts[s as usize] += 1;
        }
        // The records first, which frees the input arrays: built beside them, the neighbour
        // structures would have the set-up's positions and velocities (48 B per particle)
        // alive with nearly the whole engine: a peak 29 % above the engine's at N = 10⁷.
        let p = Particles::new(pos, vel, species);
        let rec = &p.rec;
        let cells = || {
            let diam: Vec<f64> = rec.iter().map(|r| mix.species[r.species as usize].diameter).collect();
            match CellList::new(l, &diam, |i| rec[i].pos, periodic_z) {
                Some(c) => Space::Cells(c),
                None => Space::AllPairs,
            }
        };
        let space = match opts.neighbours.resolve(mix) {
            NeighbourMethod::Lists => {
                let d: Vec<f64> = mix.species.iter().map(|sp| sp.diameter).collect();
                let shell = opts.shell.unwrap_or_else(|| default_shell(mix.phi(), mix.size_ratio()));
                let species: Vec<u16> = rec.iter().map(|r| r.species).collect();
                // A box too small for lists of this shell may still hold cell grids.
                match ShellLists::new(l, species, &d, &pairs.sigma, shell, |i| rec[i].pos, periodic_z) {
                    Some(c) => Space::Lists(c),
                    None => cells(),
                }
            }
            NeighbourMethod::Cells | NeighbourMethod::Auto => cells(),
            NeighbourMethod::AllPairs => Space::AllPairs,
        };
        let mut w = World {
            pairs,
            p,
            cands: CandidateTable::new(n, matches!(space, Space::Lists(_))),
            calendar: C::with_len(n),
            space,
            box_length: l,
            time: 0.0,
            scale_exp: 0,
            rescale: opts.rescale && opts.drive == Drive::None,
            ke: vec![0.0; mix.num_species()],
            ke_ref: 0.0,
            mom: vec![[0.0; 3]; mix.num_species()],
            counts,
            drive: opts.drive,
            // Only white noise has kicks.
            next_kick: if matches!(opts.drive, Drive::WhiteNoise { .. }) {
                vec![f64::INFINITY; n]
            } else {
                Vec::new()
            },
            kick_sd: 0.0,
            rng: Xoshiro256PlusPlus::seed_from_u64(match opts.drive {
                Drive::WhiteNoise { seed, .. } => seed,
                _ => 0,
            }),
            periodic_z: !opts.drive.has_walls(),
            radius: mix.species.iter().map(|sp| 0.5 * sp.diameter).collect(),
            collisions: 0,
            events_processed: 0,
            stale_events: 0,
            rebuilds: 0,
            reorder_every: 0,
            next_reorder: 0,
            prefetch: n * std::mem::size_of::<super::particles::Record>() > PREFETCH_ABOVE,
            prefetch_next: false,
            rebuild_cells_again: false,
            ahead: Lookahead::default(),
            plans: Some(Box::new([ScanPlan::default(); PLANS])),
            plan_count: 0,
            stage_two_due: false,
            coarse_plans: None,
        };
        w.set_coarse_plans(None);
        let records = n * std::mem::size_of::<super::particles::Record>();
        w.prefetch_next = match w.space {
            Space::Cells(_) => records > PREFETCH_NEXT_ABOVE,
            Space::Lists(_) => records > LISTS_PREFETCH_NEXT_ABOVE,
            Space::AllPairs => false,
        };
        w.rebuild_cells_again = matches!(w.space, Space::Lists(_)) && records > LISTS_REBUILD_CELLS_AGAIN_ABOVE;
        if n >= REORDER_FROM_N {
            w.set_reorder_every(REORDER_COLLISIONS_PER_PARTICLE * n as u64);
        }
        if let Drive::WhiteNoise { d, rate, .. } = opts.drive {
            let (d, rate): (f64, f64) = (d, rate);
            w.kick_sd = (2.0 * d / rate).sqrt();
            let exp = Exp::new(rate).expect("positive kick rate");
            for k in 0..n {
                w.next_kick[k] = exp.sample(&mut w.rng);
            }
        }
        w.recompute_kinetic_energy();
        w.ke_ref = w.kinetic_energy_scaled();
        for i in 0..n {
            w.predict(i);
        }
        w
    }

    pub fn len(&self) -> usize {
        self.p.len()
    }

    pub fn is_empty(&self) -> bool {
        self.p.is_empty()
    }

    pub fn box_length(&self) -> f64 {
        self.box_length
    }

    pub fn uses_cells(&self) -> bool {
        matches!(self.space, Space::Cells(_))
    }

    pub fn uses_lists(&self) -> bool {
        matches!(self.space, Space::Lists(_))
    }

    /// The neighbour structure in use.
    pub fn neighbour_method(&self) -> NeighbourMethod {
        match self.space {
            Space::Lists(_) => NeighbourMethod::Lists,
            Space::Cells(_) => NeighbourMethod::Cells,
            Space::AllPairs => NeighbourMethod::AllPairs,
        }
    }

    /// Real time since the start.
    pub fn time(&self) -> f64 {
        self.time * pow2(self.scale_exp)
    }

    /// Factor from scaled to real velocities, 2^−K.
    pub fn velocity_unit(&self) -> f64 {
        pow2(-self.scale_exp)
    }

    /// Real kinetic energy of species s.
    pub fn kinetic_energy_species(&self, s: usize) -> f64 {
        self.ke[s] * pow2(-2 * self.scale_exp)
    }

    pub fn kinetic_energy(&self) -> f64 {
        self.kinetic_energy_scaled() * pow2(-2 * self.scale_exp)
    }

    fn kinetic_energy_scaled(&self) -> f64 {
        self.ke.iter().sum()
    }

    pub fn species_count(&self, s: usize) -> usize {
        self.counts[s]
    }

    /// Centre-of-mass velocity (scaled units).
    fn cm_velocity(&self) -> Vec3 {
        let mut p = [0.0; 3];
        let mut m = 0.0;
        for s in 0..self.counts.len() {
            p = super::particles::add(p, self.mom[s]);
            m += self.pairs.mass[s] * self.counts[s] as f64;
        }
        [p[0] / m, p[1] / m, p[2] / m]
    }

    /// Kinetic energy of species s about the centre-of-mass velocity u (real units):
    /// Σ ½m(v−u)² = E_s − u·P_s + ½ N_s m_s u².
    fn peculiar_energy(&self, s: usize, u: Vec3) -> f64 {
        let m = self.pairs.mass[s] * self.counts[s] as f64;
        let e = self.ke[s] - dot(u, self.mom[s]) + 0.5 * m * dot(u, u);
        e * pow2(-2 * self.scale_exp)
    }

    /// Kinetic temperature of species s, T_s = (2/3) E_s / N_s (k_B = 1; paper Eq. 2.1), with
    /// velocities taken about the centre of mass (which only white-noise kicks move).
    pub fn temperature_species(&self, s: usize) -> f64 {
        let u = self.cm_velocity();
        2.0 * self.peculiar_energy(s, u) / (3.0 * self.counts[s] as f64)
    }

    /// Mixture temperature T = Σ x_i T_i.
    pub fn temperature(&self) -> f64 {
        let u = self.cm_velocity();
        let e: f64 = (0..self.counts.len()).map(|s| self.peculiar_energy(s, u)).sum();
        2.0 * e / (3.0 * self.len() as f64)
    }

    /// Total momentum in real units.
    pub fn momentum(&self) -> Vec3 {
        let mut m = [0.0; 3];
        for i in 0..self.len() {
            let mass = self.pairs.mass[self.p.rec[i].species as usize];
            for (k, mk) in m.iter_mut().enumerate() {
                *mk += mass * self.p.rec[i].vel[k];
            }
        }
        let u = self.velocity_unit();
        [m[0] * u, m[1] * u, m[2] * u]
    }

    /// Real velocity of particle i.
    pub fn velocity(&self, i: usize) -> Vec3 {
        let u = self.velocity_unit();
        let v = self.p.rec[i].vel;
        [v[0] * u, v[1] * u, v[2] * u]
    }

    /// Wrapped position of particle i now.
    pub fn position(&self, i: usize) -> Vec3 {
        self.wrapped_position_at(i, self.time)
    }

    /// Particle i's position at time t (scaled units), wrapped into the box along its
    /// periodic axes.
    #[inline(always)]
    fn wrapped_position_at(&self, i: usize, t: f64) -> Vec3 {
        let mut x = self.p.position_at(i, t);
        for xk in &mut x[..self.periodic_axes()] {
            *xk = wrap(*xk, self.box_length);
        }
        x
    }

    /// Every particle's wrapped position now, those of species 0 first, then 1's, and so on
    /// (the order of `init::species_labels`, whatever the numbering: a renumbering mixes the
    /// species), the rest of the world freed first (a set-up that ends with a run, as the
    /// melting of a lattice, then holds only the records and the positions at its peak).
    pub fn into_positions(mut self) -> Vec<Vec3> {
        self.space = Space::AllPairs;
        self.calendar = C::with_len(0);
        self.cands = CandidateTable::new(0, false);
        self.next_kick = Vec::new();
        let mut out = Vec::with_capacity(self.len());
        for s in 0..self.pairs.s {
            out.extend(
                (0..self.len())
                    .filter(|&i| usize::from(self.p.rec[i].species) == s)
                    .map(|i| self.position(i)),
            );
        }
        out
    }

    /// Number of periodic axes, counted from x: 3, or 2 with walls in z.
    #[inline]
    fn periodic_axes(&self) -> usize {
        if self.periodic_z {
            3
        } else {
            2
        }
    }

    /// Largest relative overlap 1 − r/σ_ij over all pairs now (0 if none). O(N²): for tests.
    pub fn max_overlap(&self) -> f64 {
        let n = self.len();
        let pos: Vec<Vec3> = (0..n).map(|i| self.position(i)).collect();
        let l = self.box_length;
        let mut worst: f64 = 0.0;
        for i in 0..n {
            for j in i + 1..n {
                let mut d = sub(pos[j], pos[i]);
                for dk in &mut d[..self.periodic_axes()] {
                    *dk -= l * (*dk / l).round();
                }
                let pair = self.pairs.index(self.p.rec[i].species, self.p.rec[j].species);
                let r = dot(d, d).sqrt();
                worst = worst.max(1.0 - r / self.pairs.sigma[pair]);
            }
        }
        worst
    }

    /// Heap bytes held by the engine's arrays (particles, candidates, calendar, cells).
    pub fn memory_bytes(&self) -> usize {
        fn bytes<T>(v: &Vec<T>) -> usize {
            v.capacity() * std::mem::size_of::<T>()
        }
        let p = &self.p;
        let cells = match &self.space {
            Space::Cells(c) => c.memory_bytes(),
            Space::Lists(c) => c.memory_bytes(),
            Space::AllPairs => 0,
        };
        bytes(&p.rec) + self.cands.memory_bytes() + bytes(&self.next_kick) + self.calendar.memory_bytes() + cells
    }

    /// A lower bound on `memory_bytes` of the world `new` would make for `mix` with `opts`,
    /// computed without making it: the records, the collision candidates (two a particle with
    /// lists) and one calendar time per particle, and of the neighbour structure what is
    /// certain: with one size, the cell grid exactly (`CellList::bytes_one_size`) or the
    /// lists' heads and slot grid (`ShellLists::min_bytes`); where lists cannot be made, the
    /// cells they fall back to. A run that cannot have this much memory cannot run.
    pub fn min_bytes(mix: &Mixture, opts: &EngineOptions) -> u64 {
        let n = mix.total_particles();
        let l = mix.box_length;
        let diameter: Vec<f64> = mix.species.iter().map(|s| s.diameter).collect();
        let one_size = diameter.iter().all(|&d| d == diameter[0]);
        let rec = std::mem::size_of::<super::particles::Record>();
        let (cand, time) = (std::mem::size_of::<Candidate>(), std::mem::size_of::<f64>());
        let cells = n * (rec + cand + time)
            + if one_size {
                CellList::bytes_one_size(l, n, diameter[0])
            } else {
                0
            };
        let total = match opts.neighbours.resolve(mix) {
            NeighbourMethod::Lists => {
                let shell = opts.shell.unwrap_or_else(|| default_shell(mix.phi(), mix.size_ratio()));
                let sigma = PairTable::new(mix).sigma;
                match ShellLists::min_bytes(l, n, &diameter, &sigma, shell) {
                    Some(lists) => n * (rec + 2 * cand + time) + lists,
                    None => cells,
                }
            }
            NeighbourMethod::Cells | NeighbourMethod::Auto => cells,
            NeighbourMethod::AllPairs => n * (rec + cand + time),
        };
        total as u64
    }

    /// Recompute the kinetic energy sums from the velocities (removes accumulated round-off).
    pub fn recompute_kinetic_energy(&mut self) {
        for e in &mut self.ke {
            *e = 0.0;
        }
        for m in &mut self.mom {
            *m = [0.0; 3];
        }
        for i in 0..self.len() {
            let s = self.p.rec[i].species as usize;
            let (m, v) = (self.pairs.mass[s], self.p.rec[i].vel);
            self.ke[s] += 0.5 * m * dot(v, v);
            self.mom[s] = axpy(m, v, self.mom[s]);
        }
    }

    /// The earliest of particle i's own events: its next kick or its next wall contact.
    #[inline]
    fn own_event(&self, i: usize, t_now: f64) -> (f64, EventKind) {
        match self.drive {
            Drive::None => (f64::INFINITY, EventKind::None),
            Drive::WhiteNoise { .. } => (self.next_kick[i].max(t_now), EventKind::Kick),
            Drive::Walls { .. } => {
                let (z, vz, ti) = (self.p.rec[i].pos[2], self.p.rec[i].vel[2], self.p.rec[i].time);
                let r = self.radius[self.p.rec[i].species as usize];
                let (t, top) = if vz < 0.0 {
                    (ti + (r - z) / vz, false)
                } else if vz > 0.0 {
                    (ti + (self.box_length - r - z) / vz, true)
                } else {
                    return (f64::INFINITY, EventKind::None);
                };
                (t.max(t_now), EventKind::Wall { top })
            }
        }
    }

    /// Earliest fine cell crossing of i, over the three axes.
    #[inline]
    fn next_crossing(p: &Particles, cells: &CellList, i: usize, t_now: f64) -> (f64, u16) {
        let (x, v, ti) = (p.rec[i].pos, p.rec[i].vel, p.rec[i].time);
        // The earliest of the axis crossings, chosen without branches (which axis comes first
        // is unpredictable), as its packed event kind (none at +∞).
        let (mut best_t, mut code) = (f64::INFINITY, EventKind::None.pack());
        let u = cells.coord(i);
        for axis in 0..3 {
            let lo = u[axis] as f64 * cells.width;
            let (t, up) = crossing_time(x[axis], v[axis], ti, lo, cells.width, t_now);
            let earlier = t < best_t;
            best_t = std::hint::select_unpredictable(earlier, t, best_t);
            code = std::hint::select_unpredictable(earlier, EventKind::cross_code(axis, up), code);
        }
        (best_t, code)
    }

    /// Enter the earlier of a collision candidate and a crossing or list exit (`cross`, its
    /// kind packed) as i's event.
    #[inline]
    fn schedule(&mut self, i: usize, cands: Candidate, cross: (f64, u16)) {
        if self.stage_two_due {
            self.stage_two_due = false;
            self.ask_ahead_midway();
        }
        self.cands.set_first(i, cands);
        let coll = if cands.is_some() {
            (cands.t, EventKind::Collision.pack())
        } else {
            (f64::INFINITY, EventKind::None.pack())
        };
        let own = self.own_event(i, self.time);
        let own = (own.0, own.1.pack());
        let other = if own.0 < cross.0 { own } else { cross };
        let e = if other.0 < coll.0 { other } else { coll };
        self.p.rec[i].event = e.1;
        self.calendar.set(i, e.0);
    }

    /// Predict particle i's earliest event from scratch and enter it in the calendar.
    fn predict(&mut self, i: usize) {
        let t_now = self.time;
        let l = self.box_length;
        let p = &self.p;
        match &self.space {
            Space::Lists(nl) => {
                let rec = &p.rec[i];
                let xi = axpy(t_now - rec.time, rec.vel, rec.pos);
                let mut best = Earliest::<TwoCandidates>::new(p, &self.pairs, i, t_now);
                let (js, n) = nl.of_padded(i);
                best.consider_listed(nl, xi, js, n, self.prefetch);
                let coll = best.c;
                let exit = (nl.exit_time(i, xi, rec.vel, t_now), EventKind::Rebuild.pack());
                self.cands.set_second(i, coll.second);
                self.schedule(i, coll.first, exit);
            }
            Space::Cells(cells) => {
                let mut best = Earliest::<Candidate>::new(p, &self.pairs, i, t_now);
                let ahead = |j: usize| prefetch(&p.rec[j]);
                cells.for_each_neighbour_ahead(i, l, ahead, &mut best);
                let coll = best.c;
                let cross = Self::next_crossing(p, cells, i, t_now);
                self.schedule(i, coll, cross);
            }
            Space::AllPairs => {
                let xi = p.position_at(i, t_now);
                let zr = if self.periodic_z { 1 } else { 0 };
                let mut best = Earliest::<Candidate>::new(p, &self.pairs, i, t_now);
                {
                    let mut f = |j, shift| best.consider(j, shift);
                    for j in 0..p.len() {
                        let xj = p.position_at(j, t_now);
                        let mut k0 = [0.0; 3];
                        for k in 0..2 + zr as usize {
                            k0[k] = -((xj[k] - xi[k]) / l).round();
                        }
                        // The 27 images around the nearest one.
                        for a in -1..=1 {
                            for b in -1..=1 {
                                for c in -zr..=zr {
                                    let shift =
                                        [(k0[0] + a as f64) * l, (k0[1] + b as f64) * l, (k0[2] + c as f64) * l];
                                    f(j, shift);
                                }
                            }
                        }
                    }
                }
                let coll = best.c;
                let horizon = Self::all_pairs_horizon(&self.pairs, p, i, l, t_now);
                self.schedule(i, coll, (horizon, EventKind::Rebuild.pack()));
            }
        }
    }

    /// When all pairs' 27 images may no longer hold every image through which i can meet a
    /// partner: i predicts again then (a `Rebuild` event). A prediction takes each partner in
    /// the 27 images around the nearest one, complete while the pair's displacement since,
    /// along each periodic axis, stays below 1.5 L − σ_max (an image two boxes out is then
    /// further than σ_max). Of any pair, the later of its two predictions saw the other; since
    /// then each has moved less than its own horizon's reach D, so the pair less than 2D, and
    /// D = 0.45 (1.5 L − σ_max) keeps a margin. Without it, a flight of a box or more (a dilute
    /// gas in a small box) missed collisions.
    fn all_pairs_horizon(pairs: &PairTable, p: &Particles, i: usize, l: f64, t_now: f64) -> f64 {
        let sigma_max = pairs.sigma.iter().copied().fold(0.0, f64::max);
        let reach = 0.45 * (1.5 * l - sigma_max);
        let v = p.rec[i].vel;
        let speed = dot(v, v).sqrt();
        if speed > 0.0 {
            t_now + reach / speed
        } else {
            f64::INFINITY
        }
    }

    /// After i moved one fine cell along `axis`: only the new layer of cells can hold partners
    /// not yet seen (`CellList::for_each_in_new_layer`). The collision candidate of the last
    /// full scan stays valid as a lower bound for the old neighbours: their stored states (and
    /// so their contact times with i) are unchanged unless they collided, and then they
    /// predicted against i themselves.
    fn predict_after_crossing(&mut self, i: usize, axis: usize, up: bool) {
        let t_now = self.time;
        let l = self.box_length;
        let p = &self.p;
        if let Space::Cells(cells) = &self.space {
            let mut best = Earliest::<Candidate>::new(p, &self.pairs, i, t_now);
            let ahead = |j: usize| prefetch(&p.rec[j]);
            cells.for_each_in_new_layer(i, (axis, up), l, ahead, &mut best);
            let mut coll = best.c;
            coll.merge(self.cands.first(i));
            let cross = Self::next_crossing(p, cells, i, t_now);
            self.schedule(i, coll, cross);
        }
    }

    /// After i's list was rebuilt: i's trajectory is unchanged, so the candidates of its last
    /// scan stay valid as lower bounds for the neighbours it keeps (as after a cell crossing);
    /// only the neighbours the rebuild added need testing.
    ///
    /// If i's second place is unknown (its last scan's second was promoted), the old pairs
    /// known are the first alone, and every other old pair is at least as late: when that
    /// first keeps first place, the second place stays unknown (the pairs added cannot fill
    /// it, an unknown old pair may be earlier); when an added pair takes first place, the old
    /// first bounds every unknown old pair and the merged second is exact. (Before this, the
    /// added pairs filled it: a later stale first then promoted an added pair over an earlier
    /// old one, a missed collision about once in 10⁶ at φ = 0.45, found as an overlapping
    /// pair at its next contact: docs/PERFORMANCE.md, fifty-first session.)
    fn predict_after_rebuild(&mut self, i: usize) {
        let t_now = self.time;
        let p = &self.p;
        if let Space::Lists(nl) = &self.space {
            let rec = &p.rec[i];
            let xi = axpy(t_now - rec.time, rec.vel, rec.pos);
            let mut best = Earliest::<TwoCandidates>::new(p, &self.pairs, i, t_now);
            let (js, n) = nl.added_padded();
            best.consider_listed(nl, xi, js, n, self.prefetch);
            let mut coll = best.c;
            let (first, second) = (*self.cands.first(i), self.cands.second(i));
            coll.merge(&first);
            coll.merge(&second);
            debug_assert!(
                !second.is_unknown() || first.is_some(),
                "an unknown second follows a promoted first"
            );
            if second.is_unknown() && coll.first.partner == first.partner {
                coll.second = Candidate::UNKNOWN;
            }
            let exit = (nl.exit_time(i, xi, rec.vel, t_now), EventKind::Rebuild.pack());
            self.cands.set_second(i, coll.second);
            self.schedule(i, coll.first, exit);
        }
    }

    /// Particle i's first collision candidate went stale. With lists, its second one, if still
    /// valid, is the earliest of all the pairs of the last scan whose partners have not changed
    /// since (those that changed predicted against i themselves). Otherwise (and always with
    /// cells, which keep one candidate) predict i from scratch.
    fn predict_after_stale(&mut self, i: usize) {
        let Space::Lists(nl) = &self.space else {
            return self.predict(i);
        };
        let c = self.cands.second(i);
        if !c.is_some() || self.p.rec[c.partner as usize].count != c.count {
            return self.predict(i);
        }
        let t_now = self.time;
        let rec = &self.p.rec[i];
        let xi = axpy(t_now - rec.time, rec.vel, rec.pos);
        let exit = (nl.exit_time(i, xi, rec.vel, t_now), EventKind::Rebuild.pack());
        self.cands.set_second(i, Candidate::UNKNOWN);
        self.schedule(i, c, exit);
    }

    /// Ask ahead for what the next events will read (`step`), or not. On by default where
    /// the records exceed 6 MiB with cells (`PREFETCH_NEXT_ABOVE`), 1.5 MiB with lists
    /// (`LISTS_PREFETCH_NEXT_ABOVE`); set here, every stage with it (with lists the rebuilds'
    /// anchor cells asked for again, by default from 16 MiB). Hints only: the dynamics is the
    /// same bits either way (tested at small N, where it is off by default).
    pub fn set_asking_ahead(&mut self, on: bool) {
        let on = on && !matches!(self.space, Space::AllPairs);
        self.prefetch_next = on;
        self.prefetch |= on;
        self.rebuild_cells_again = on && matches!(self.space, Space::Lists(_));
    }

    /// With cells of several sizes, whether the small spheres' scan plans take in the big
    /// spheres' grid (`CellList::set_plan_coarse`): `Some` fixes it, `None` (the default)
    /// leaves it to timing both as the run goes (`autotune`). Hints only: the dynamics is the
    /// same bits either way.
    pub fn set_coarse_plans(&mut self, on: Option<bool>) {
        let Space::Cells(c) = &mut self.space else {
            return;
        };
        if !c.plans_coarse_grids() {
            return;
        }
        c.set_plan_coarse(on.unwrap_or(true));
        self.coarse_plans = on.is_none().then(|| (Switch::new(true), std::time::Instant::now()));
    }

    /// Renumber the particles in space order every `collisions` collisions from now on (0:
    /// never). On by default from N = 50 000 on.
    pub fn set_reorder_every(&mut self, collisions: u64) {
        self.reorder_every = collisions;
        self.next_reorder = self.collisions + collisions;
    }

    /// Renumber the particles along the Morton curve of their stored positions
    /// (`ordering.rs`): as they diffuse, the order given at the start decays. With cells and
    /// several sizes, each size class in a block of its own (`ordering::group_by_size`). The
    /// dynamics is unchanged: every structure is renumbered in place, keeping its order, and
    /// the calendar keeps every time (only exact ties between events, which break by particle
    /// number, could come out in another order).
    pub fn sort_spatially(&mut self) {
        let rec = &self.p.rec;
        let mut order = super::ordering::morton_order(rec.len(), |i| rec[i].pos, self.box_length, self.max_diameter());
        if matches!(&self.space, Space::Cells(c) if c.classes() > 1) {
            let radius = &self.radius;
            super::ordering::group_by_size(&mut order, |k| 2.0 * radius[rec[k].species as usize]);
        }
        self.renumber(&order);
    }

    fn max_diameter(&self) -> f64 {
        self.radius.iter().fold(0.0, |a: f64, &r| a.max(2.0 * r))
    }

    /// Particle `order[k]` becomes particle k, in every array and structure, each permuted in
    /// place (`ordering::cycle_moves`): besides `order`, the renumbering holds only its
    /// inverse (4 B per particle), not a second copy of the records.
    pub fn renumber(&mut self, order: &[u32]) {
        use super::ordering::{inverse, permute_in_place};
        let n = self.len();
        assert_eq!(order.len(), n, "a permutation of all particles");
        let inv = inverse(order);
        permute_in_place(&mut self.p.rec, order, 1);
        self.cands.renumber(order, &inv);
        if !self.next_kick.is_empty() {
            permute_in_place(&mut self.next_kick, order, 1);
        }
        self.calendar.renumber(order);
        self.ahead.clear(1.0);
        match &mut self.space {
            Space::Lists(nl) => nl.renumber(order, &inv),
            Space::Cells(c) => c.renumber(order, &inv),
            Space::AllPairs => {}
        }
    }

    /// Ask the memory system for everything an event of particle i reads about it, at once:
    /// at large N each is a cache miss, and issued together they overlap instead of each
    /// waiting for the code to reach it. With `AHEAD`, for a later event: into the L2 cache
    /// only (`particles::prefetch_ahead`), as everything the asking ahead of `step` fetches.
    #[inline(always)]
    fn prefetch_particle<const AHEAD: bool>(&self, i: usize) {
        if !self.prefetch {
            return;
        }
        prefetch_at::<AHEAD, _>(&self.p.rec, i);
        self.cands.prefetch::<AHEAD>(i);
        self.calendar.prefetch::<AHEAD>(i);
        match &self.space {
            Space::Lists(nl) => nl.prefetch::<AHEAD>(i),
            Space::Cells(c) => c.prefetch::<AHEAD>(i),
            Space::AllPairs => {}
        }
    }

    /// Move particle i's stored state to time t (wrapped into the box) and reset its cell.
    #[inline(always)]
    fn advance(&mut self, i: usize, t: f64) {
        let x = self.wrapped_position_at(i, t);
        self.p.rec[i].pos = x;
        self.p.rec[i].time = t;
        if let Space::Cells(cells) = &mut self.space {
            cells.relocate(i, x);
        }
    }

    /// Time of the next pending event (scaled units).
    pub fn next_event_time(&self) -> f64 {
        self.calendar.min().1
    }

    /// The second stage of asking ahead, for a later event of particle r (`ask_ahead_midway`).
    /// Its record, candidate and cell link or list were asked for at least an event ago (the
    /// first stage); they have arrived, and what r's event will read next (by its kind) is
    /// asked for now: with cells, the heads (and with several sizes the occupancy bits) of the
    /// cells it scans, which are kept in `plan` for the third stage (of a big sphere's wide
    /// cover the bits only, `CellList::plan_cells`); with lists, its
    /// neighbours' records (and a collision's partner), or for a rebuild the anchor cells
    /// within reach of its new anchor.
    #[inline(always)]
    fn plan_ahead(&self, r: usize, plan: &mut ScanPlan) {
        let event = self.p.rec[r].event;
        let kind = EventKind::unpack(event);
        // With lists, a collision's partner too (with cells `ask_ahead` plans the partner's
        // cells as well).
        if kind == EventKind::Collision && matches!(self.space, Space::Lists(_)) {
            self.prefetch_particle::<true>(self.cands.first(r).partner as usize);
        }
        match (&self.space, kind) {
            (Space::Cells(cells), EventKind::Cross { axis, up }) => {
                cells.plan_crossing(r, axis as usize, up, event, plan)
            }
            (Space::Cells(cells), EventKind::Collision) => cells.plan_around(r, event, plan),
            (Space::Lists(nl), EventKind::Collision) => {
                for &k in nl.of(r) {
                    prefetch_ahead(&self.p.rec[k as usize]);
                }
            }
            (Space::Lists(nl), EventKind::Rebuild) => {
                nl.prefetch_rebuild_any(self.p.rec[r].species, self.rebuild_anchor(r))
            }
            _ => {}
        }
    }

    /// The third stage, for the next event, of particle r: what the second asked for has
    /// arrived, and with cells the first members of the occupied cells it planned, links
    /// and records, are asked for, so that r's scan finds them in cache (unless r's event
    /// has changed since: then no plan matches and nothing is asked for); with lists, a
    /// collision's partner's neighbours, or with `rebuild_cells_again` a rebuild's anchor
    /// cells.
    #[inline(always)]
    fn prefetch_members_ahead(&self, r: usize, plans: &[ScanPlan; PLANS]) {
        let event = self.p.rec[r].event;
        match (&self.space, EventKind::unpack(event)) {
            (Space::Cells(cells), _) => {
                // The plan's slot without a branch per plan (its position in the ring varies).
                let k = (0..PLANS).rev().fold(PLANS, |k, s| {
                    std::hint::select_unpredictable(plans[s].is_for(r, event), s, k)
                });
                if let Some(plan) = plans.get(k) {
                    cells.prefetch_planned_members(plan, |j| prefetch_ahead_at(&self.p.rec, j))
                }
            }
            (Space::Lists(nl), EventKind::Collision) => {
                // A collision event has its partner in the candidate entered with it.
                for &k in nl.of(self.cands.first(r).partner as usize) {
                    prefetch_ahead(&self.p.rec[k as usize]);
                }
            }
            (Space::Lists(nl), EventKind::Rebuild) if self.rebuild_cells_again => {
                nl.prefetch_rebuild::<true>(self.rebuild_anchor(r))
            }
            _ => {}
        }
    }

    /// Where particle r's pending rebuild will put its anchor: its position at the event's
    /// time, wrapped into the box.
    #[inline(always)]
    fn rebuild_anchor(&self, r: usize) -> Vec3 {
        self.wrapped_position_at(r, self.calendar.time(r))
    }

    /// Asking ahead (`prefetch_next`), in three stages each a few events ahead of
    /// the next (`RECORDS_AHEAD`, `CELLS_AHEAD`, `MEMBERS_AHEAD`), the events' particles
    /// from `ahead`: the misses of three later events overlap this one's work. This is the
    /// part at the event's start: stages one and three (`ask_ahead_midway` does stage two).
    /// With cells, a collision's partner too, whose prediction after the collision scans its
    /// own cells: its records `PARTNER_AHEAD` events ahead, then its cells and their first
    /// members with its event's particle's.
    #[inline(always)]
    fn ask_ahead(&mut self, i: usize, t: f64) {
        // The calendar often holds a collision twice, as the entries of both its particles at
        // the same time; the collision puts off the partner's. Without this the next event's
        // hint was right 96.5 % of the time, the fourth next's 87 % (N = 10⁶, φ = 0.1); with
        // both, 99.8 % and 98.9 % (docs/PERFORMANCE.md, thirty-second session).
        let partner = self.partner_of(i).unwrap_or(i);
        self.ahead.pass(&self.calendar, i, partner, t, RECORDS_AHEAD);
        // The partner's entry dropped as soon as it is seen, right after the collision's: one
        // event before the collision's own stage one, whose record and candidate have arrived
        // (asked for an event ago). Every stage then counts the events that will come.
        if let Some(j) = self.ahead.next(RECORDS_AHEAD - 1).and_then(|r| self.partner_of(r)) {
            if self.ahead.next(RECORDS_AHEAD) == Some(j) {
                self.ahead.drop_next(RECORDS_AHEAD);
            }
        }
        if let Some(r) = self.ahead.next(RECORDS_AHEAD) {
            self.prefetch_particle::<true>(r);
        }
        let partners = self.plans_partners();
        if partners {
            // r's record and candidate were asked for an event ago.
            if let Some(j) = self.ahead.next(PARTNER_AHEAD).and_then(|r| self.partner_of(r)) {
                self.prefetch_particle::<true>(j);
            }
        }
        if let Some(r) = self.ahead.next(MEMBERS_AHEAD) {
            let plans = self.plans.as_deref().expect("the plans are put back after each event");
            self.prefetch_members_ahead(r, plans);
            if let Some(j) = partners.then(|| self.partner_of(r)).flatten() {
                // Found by its plan only if its event is the one planned for.
                self.prefetch_members_ahead(j, plans);
            }
        }
    }

    /// The second stage of asking ahead, for the `CELLS_AHEAD`-th next event: the plan of its
    /// scans, and with `plans_partners` its partner's. Midway through the event (at its first
    /// `schedule`, after its first scan or list): its prefetches then come apart from those of
    /// stages one and three, issued at the event's start, and the heads or records they ask
    /// for have the rest of this event and the next to arrive.
    #[inline(always)]
    fn ask_ahead_midway(&mut self) {
        let Some(r) = self.ahead.next(CELLS_AHEAD) else {
            return;
        };
        let mut plans = self.plans.take().expect("the plans are put back after each event");
        let plan = fresh_plan(&mut plans, &mut self.plan_count);
        self.plan_ahead(r, plan);
        // Not for a partner that has changed course since (the event will be stale). Only
        // with `plans_partners`: otherwise the partner's record is not in cache yet.
        let live = |j: &usize| self.p.rec[*j].count == self.cands.first(r).count;
        if let (true, Space::Cells(c)) = (self.plans_partners(), &self.space) {
            if let Some(j) = self.partner_of(r).filter(live) {
                c.plan_around(j, self.p.rec[j].event, fresh_plan(&mut plans, &mut self.plan_count));
            }
        }
        self.plans = Some(plans);
    }

    /// Whether the asking ahead follows a collision's partner too (with cells).
    #[inline(always)]
    fn plans_partners(&self) -> bool {
        matches!(&self.space, Space::Cells(_))
    }

    /// The partner of particle r's pending event if that is a collision.
    #[inline(always)]
    fn partner_of(&self, r: usize) -> Option<usize> {
        (self.p.rec[r].event == EventKind::Collision.pack()).then(|| self.cands.first(r).partner as usize)
    }

    /// Process the next event.
    pub fn step(&mut self) -> Outcome {
        if self.reorder_every > 0 && self.collisions >= self.next_reorder {
            self.sort_spatially();
            self.next_reorder = self.collisions + self.reorder_every;
        }
        let (i, t) = self.calendar.min();
        if !t.is_finite() {
            return Outcome::Idle;
        }
        self.events_processed += 1;
        self.time = t;
        self.prefetch_particle::<false>(i);
        if self.prefetch_next {
            if let Some((switch, clock)) = &mut self.coarse_plans {
                if let Some(on) = switch.tick(|| clock.elapsed().as_secs_f64()) {
                    if let Space::Cells(c) = &mut self.space {
                        c.set_plan_coarse(on);
                    }
                }
            }
            self.ask_ahead(i, t);
        }
        self.stage_two_due = self.prefetch_next;
        let outcome = self.process(i, t);
        if self.stage_two_due {
            // An event that scheduled nothing.
            self.stage_two_due = false;
            self.ask_ahead_midway();
        }
        outcome
    }

    /// Process particle i's event, due at time t.
    #[inline(always)]
    fn process(&mut self, i: usize, t: f64) -> Outcome {
        match EventKind::unpack(self.p.rec[i].event) {
            EventKind::None => Outcome::Idle,
            EventKind::Cross { axis, up } => {
                let a = axis as usize;
                if let Space::Cells(cells) = &mut self.space {
                    let mut u = cells.coord(i);
                    u[a] += if up { 1 } else { -1 };
                    if !super::neighbours::representable(u) {
                        // Hundreds of cells out of the box since its last collision: move
                        // i's stored state to now, wrapped, which resets its coordinates. Its
                        // trajectory is unchanged, so every prediction made with it stays valid.
                        self.advance(i, t);
                        self.predict(i);
                        return Outcome::Internal;
                    }
                    cells.set_coord(i, u);
                }
                self.predict_after_crossing(i, a, up);
                Outcome::Internal
            }
            EventKind::Rebuild if matches!(self.space, Space::AllPairs) => {
                self.predict(i);
                Outcome::Internal
            }
            EventKind::Rebuild => {
                let x = self.wrapped_position_at(i, t);
                if let Space::Lists(nl) = &mut self.space {
                    nl.rebuild(i, x);
                }
                self.rebuilds += 1;
                self.predict_after_rebuild(i);
                Outcome::Internal
            }
            EventKind::Kick => Outcome::Driven(self.kick(i, t)),
            EventKind::Wall { top } => Outcome::Driven(self.reflect(i, t, top)),
            EventKind::Collision => {
                let c = self.cands.first(i);
                let (j, partner_count) = (c.partner as usize, c.count);
                self.prefetch_particle::<false>(j);
                let stale = self.p.rec[j].count != partner_count;
                if stale {
                    self.stale_events += 1;
                    self.predict_after_stale(i);
                    return Outcome::Internal;
                }
                Outcome::Collision(self.collide(i, j, t))
            }
        }
    }

    fn collide(&mut self, i: usize, j: usize, t: f64) -> CollisionRecord {
        if let Space::Lists(nl) = &self.space {
            // Both particles' neighbours are read by the two predictions below: ask for them
            // all now (i's are asked for again there, which costs nothing once in flight).
            if self.prefetch {
                for &k in nl.of(i).iter().chain(nl.of(j)) {
                    prefetch(&self.p.rec[k as usize]);
                }
            }
        }
        self.advance(i, t);
        self.advance(j, t);
        let l = self.box_length;
        let mut r = sub(self.p.rec[j].pos, self.p.rec[i].pos);
        for rk in &mut r[..self.periodic_axes()] {
            *rk += image_shift(*rk, l);
        }
        let (si, sj) = (self.p.rec[i].species, self.p.rec[j].species);
        let (vi0, vj0) = (self.p.rec[i].vel, self.p.rec[j].vel);
        let pair = self.pairs.index(si, sj);
        // A pair meets at contact: a missed collision shows as a pair that overlaps at its next
        // one (round-off alone puts it within ~10⁻¹⁴ σ).
        debug_assert!(
            (dot(r, r).sqrt() / self.pairs.sigma[pair] - 1.0).abs() < 1e-9,
            "particles {i} and {j} collide at |r|/σ = {} (t = {t})",
            dot(r, r).sqrt() / self.pairs.sigma[pair]
        );
        let (mut vi, mut vj) = (self.p.rec[i].vel, self.p.rec[j].vel);
        let (ei0, ej0) = (dot(vi, vi), dot(vj, vj));
        let impact = collide::apply(&self.pairs, pair, r, &mut vi, &mut vj);
        self.p.rec[i].vel = vi;
        self.p.rec[j].vel = vj;
        let (mi, mj) = (self.pairs.mass[si as usize], self.pairs.mass[sj as usize]);
        let (dei, dej) = (0.5 * mi * (dot(vi, vi) - ei0), 0.5 * mj * (dot(vj, vj) - ej0));
        // A like pair adds one sum, dei + dej (= dej + dei exactly), and then 0: the running
        // sums do not depend on which of the two held the event, which the neighbour structure
        // decides, and cells and lists report the same temperatures to the last bit. (Selects,
        // not a branch: in an equimolar mixture like and unlike pairs alternate at random.)
        let same = si == sj;
        self.ke[si as usize] += select_f64(same, dei + dej, dei);
        self.ke[sj as usize] += select_f64(same, 0.0, dej);
        if si != sj {
            // Momentum moves between species (the total is conserved).
            for k in 0..3 {
                self.mom[si as usize][k] += mi * (vi[k] - vi0[k]);
                self.mom[sj as usize][k] += mj * (vj[k] - vj0[k]);
            }
        }
        self.p.rec[i].count = self.p.rec[i].count.wrapping_add(1);
        self.p.rec[j].count = self.p.rec[j].count.wrapping_add(1);
        self.collisions += 1;
        self.predict(i);
        self.predict(j);
        let vu = self.velocity_unit();
        let record = CollisionRecord {
            i: i as u32,
            j: j as u32,
            species_i: si.into(),
            species_j: sj.into(),
            time: self.time(),
            impulse: impact.impulse * vu,
            virial: self.pairs.sigma[pair] * impact.impulse * vu,
            energy_lost: impact.energy_lost * vu * vu,
        };
        if self.rescale && self.kinetic_energy_scaled() < 0.25 * self.ke_ref {
            self.rescale_velocities();
        }
        record
    }

    /// Change particle i's velocity by `dv` (a kick or a wall), keep the sums, predict it again.
    fn change_velocity(&mut self, i: usize, dv: Vec3, wall: bool) -> DriveRecord {
        let s = self.p.rec[i].species;
        let m = self.pairs.mass[s as usize];
        let v0 = self.p.rec[i].vel;
        let v = super::particles::add(v0, dv);
        self.p.rec[i].vel = v;
        let de = 0.5 * m * (dot(v, v) - dot(v0, v0));
        self.ke[s as usize] += de;
        self.mom[s as usize] = axpy(m, dv, self.mom[s as usize]);
        self.p.rec[i].count = self.p.rec[i].count.wrapping_add(1);
        self.predict(i);
        DriveRecord {
            i: i as u32,
            species: s.into(),
            energy: de * pow2(-2 * self.scale_exp),
            wall,
        }
    }

    fn kick(&mut self, i: usize, t: f64) -> DriveRecord {
        self.advance(i, t);
        let Drive::WhiteNoise { rate, .. } = self.drive else {
            unreachable!("kicks need white noise")
        };
        let mut dv = [0.0; 3];
        for c in &mut dv {
            let z: f64 = self.rng.sample(StandardNormal);
            *c = self.kick_sd * z;
        }
        let wait: f64 = self.rng.sample(Exp::new(rate).expect("positive rate"));
        self.next_kick[i] = t + wait;
        self.change_velocity(i, dv, false)
    }

    fn reflect(&mut self, i: usize, t: f64, top: bool) -> DriveRecord {
        self.advance(i, t);
        let Drive::Walls {
            wall_speed,
            top_driving,
        } = self.drive
        else {
            unreachable!("walls")
        };
        let vz = self.p.rec[i].vel[2];
        // Sawtooth driving (DHGD02 Eq. a.6a): v_z' = −v_z ± 2 v_w; elastic: v_z' = −v_z.
        let vw = wall_speed * pow2(self.scale_exp);
        let new_vz = if !top {
            -vz + 2.0 * vw
        } else if top_driving {
            -vz - 2.0 * vw
        } else {
            -vz
        };
        self.change_velocity(i, [0.0, 0.0, new_vz - vz], true)
    }

    /// Multiply velocities by 2^k and times by 2^−k so that the kinetic energy is back near its
    /// reference value. Exact: see the module documentation.
    fn rescale_velocities(&mut self) {
        let mut k = 0;
        let mut e = self.kinetic_energy_scaled();
        debug_assert!(self.drive == Drive::None, "driven runs are never rescaled");
        if e <= 0.0 {
            return;
        }
        while e < 0.25 * self.ke_ref {
            e *= 4.0;
            k += 1;
        }
        let fv = pow2(k);
        let ft = pow2(-k);
        for r in &mut self.p.rec {
            for vk in r.vel.iter_mut() {
                *vk *= fv;
            }
            r.time *= ft;
        }
        self.calendar.scale_times(ft);
        self.ahead.clear(ft);
        self.cands.scale_times(ft);
        self.time *= ft;
        self.scale_exp += k;
        self.recompute_kinetic_energy();
    }
}

/// The earliest collisions of particle i among the candidates offered to `consider`.
struct Earliest<'a, R: Ranking> {
    p: &'a Particles,
    pairs: &'a PairTable,
    i: usize,
    row: usize,
    t_now: f64,
    c: R,
}

impl<R: Ranking> super::neighbours::Visit for Earliest<'_, R> {
    #[inline(always)]
    fn visit(&mut self, j: usize, shift: Vec3) {
        self.consider(j, shift);
    }
}

impl<'a, R: Ranking> Earliest<'a, R> {
    #[inline]
    fn new(p: &'a Particles, pairs: &'a PairTable, i: usize, t_now: f64) -> Self {
        Earliest {
            p,
            pairs,
            i,
            row: p.rec[i].species as usize * pairs.s,
            t_now,
            c: R::NONE,
        }
    }

    /// Offer candidate j, displaced by the periodic image `shift` (j = i is skipped).
    #[inline(always)]
    fn consider(&mut self, j: usize, shift: Vec3) {
        if j == self.i {
            return;
        }
        let rec = &self.p.rec[j];
        let s2 = self.pairs.sigma2[self.row + rec.species as usize];
        let t = pair_time(self.p, self.i, j, shift, s2, self.t_now);
        self.c.offer(t, j as u32, rec.count);
    }

    /// Offer the first `n` of the listed neighbours `js` of i (now at `xi`), their records
    /// prefetched first (if `prefetch_records`: the system is large) so that their cache
    /// misses overlap. `js` holds whole batches of `LANES` entries, all particle numbers
    /// (those past `n` are read and ignored): they are tested a batch at a time
    /// (`contact_times_nearest`, in SIMD registers), the last in `TAIL_LANES` if no more
    /// remain, and offered in list order, so that the outcome is that of offering them one by
    /// one.
    #[inline(always)]
    fn consider_listed(&mut self, nl: &ShellLists, xi: Vec3, js: &[u32], n: usize, prefetch_records: bool) {
        if prefetch_records {
            for &j in &js[..n] {
                prefetch(&self.p.rec[j as usize]);
            }
        }
        let sigma2 = &self.pairs.sigma2[self.row..self.row + self.pairs.s];
        let mut full = Partners::<LANES>::default();
        let mut tail = Partners::<TAIL_LANES>::default();
        let mut at = 0;
        while at < n {
            if n - at > TAIL_LANES {
                self.consider_batch(nl, xi, &mut full, &js[at..at + LANES], n - at, sigma2);
                at += LANES;
            } else {
                self.consider_batch(nl, xi, &mut tail, &js[at..at + TAIL_LANES], n - at, sigma2);
                at += TAIL_LANES;
            }
        }
    }

    /// Offer the first `valid` of the `L` listed neighbours `chunk` (`consider_listed`), their
    /// states loaded into `b`; `sigma2` holds the contact distances² of i's row.
    #[inline(always)]
    fn consider_batch<const L: usize>(
        &mut self,
        nl: &ShellLists,
        xi: Vec3,
        b: &mut Partners<L>,
        chunk: &[u32],
        valid: usize,
        sigma2: &[f64],
    ) {
        let a = &self.p.rec[self.i];
        let (l, periodic) = (nl.box_length(), nl.periodic_axes());
        let count = b.load(&self.p.rec, chunk, sigma2);
        match contact_times_nearest(a.pos, a.vel, a.time, xi, b, valid, l, periodic, self.t_now) {
            Some(t) => {
                // Only a lane earlier than the ranking's bar changes anything (and a lane past
                // the end never does): offer those, in order.
                let bar = self.c.bar();
                let live = if valid >= L { u32::MAX } else { (1u32 << valid) - 1 };
                let mut hits = t
                    .iter()
                    .enumerate()
                    .fold(0u32, |m, (k, &tk)| m | ((tk < bar) as u32) << k)
                    & live;
                while hits != 0 {
                    let k = hits.trailing_zeros() as usize;
                    hits &= hits - 1;
                    self.c.offer(t[k], chunk[k], count[k]);
                }
            }
            None => {
                for &j in &chunk[..valid.min(L)] {
                    debug_assert_ne!(j as usize, self.i, "a list never holds its own particle");
                    let j = j as usize;
                    self.consider(j, nl.image(xi, self.p.position_at(j, self.t_now)));
                }
            }
        }
    }
}

/// Contact time of i and j (j displaced by `shift`); the same number whichever of the two asks
/// (`contact_time` is symmetric).
#[inline(always)]
fn pair_time(p: &Particles, i: usize, j: usize, shift: Vec3, sigma2: f64, t_now: f64) -> f64 {
    let (a, b) = (&p.rec[i], &p.rec[j]);
    contact_time(a.pos, a.vel, a.time, b.pos, b.vel, b.time, shift, sigma2, t_now)
}

/// x wrapped into [0, l). A particle one box out or less (nearly always) is moved back with
/// selects: whether it crossed an edge since its last collision is unpredictable at small N,
/// where a branch on it was 9 % of the mispredicted branches (callgrind, N = 10³, φ = 0.2).
/// The result is `wrap_far`'s, bit for bit.
#[inline]
fn wrap(x: f64, l: f64) -> f64 {
    let y = std::hint::select_unpredictable(x >= l, x - l, x);
    let y = std::hint::select_unpredictable(x < 0.0, x + l, y);
    if (0.0..l).contains(&y) {
        y
    } else {
        wrap_far(x, l)
    }
}

/// x wrapped into [0, l), any x.
#[inline(never)]
fn wrap_far(x: f64, l: f64) -> f64 {
    if x >= l {
        let y = x - l;
        if y < l {
            y
        } else {
            x - l * (x / l).floor()
        }
    } else if x < 0.0 {
        let y = x + l;
        if y >= 0.0 && y < l {
            y
        } else {
            let z = x - l * (x / l).floor();
            if z < l {
                z
            } else {
                0.0
            }
        }
    } else {
        x
    }
}

/// 2^k, exactly where it is a double (down to the subnormal 2^−1074; 0 below, +∞ above
/// 2^1023). Its bits are written, not computed: `powi` is a library call (`__powidf2`), which
/// the compiler made on every collision even where a branch led around it (~0.5 % of the
/// instructions with lists at N = 10³, callgrind).
#[inline]
pub fn pow2(k: i32) -> f64 {
    let normal = |k: i32| f64::from_bits(((k + 1023) as u64) << 52);
    if (-1022..=1023).contains(&k) {
        normal(k)
    } else {
        // The product of two normal powers, rounded once (to a subnormal, 0 or +∞).
        let k = k.clamp(-2044, 2046);
        normal(k / 2) * normal(k - k / 2)
    }
}

#[cfg(test)]
mod tests {
    use super::{pow2, EventKind};

    /// The written powers of two are `powi`'s in the normal range (where it is exact), and
    /// beyond it the subnormal powers, 0 and +∞.
    #[test]
    fn powers_of_two_are_exact() {
        for k in -1022..=1023 {
            assert_eq!(pow2(k).to_bits(), 2f64.powi(k).to_bits(), "2^{k}");
        }
        assert_eq!(pow2(0), 1.0);
        assert_eq!(pow2(-3), 0.125);
        assert_eq!(pow2(1023), f64::MAX / (2.0 - f64::EPSILON));
        for k in -1074..-1022 {
            assert_eq!(pow2(k).to_bits(), 1u64 << (k + 1074), "2^{k}");
        }
        assert_eq!(pow2(-1075), 0.0);
        assert_eq!(pow2(i32::MIN), 0.0);
        assert_eq!(pow2(1024), f64::INFINITY);
        assert_eq!(pow2(i32::MAX), f64::INFINITY);
    }

    /// Every event kind survives packing into a record's 16 bits, and distinct kinds pack to
    /// distinct codes.
    #[test]
    fn event_kinds_round_trip_through_their_packed_form() {
        let mut kinds = vec![
            EventKind::None,
            EventKind::Collision,
            EventKind::Kick,
            EventKind::Rebuild,
            EventKind::Wall { top: false },
            EventKind::Wall { top: true },
        ];
        for axis in 0..3 {
            for up in [false, true] {
                kinds.push(EventKind::Cross { axis, up });
            }
        }
        let mut codes = std::collections::HashSet::new();
        for &k in &kinds {
            assert_eq!(EventKind::unpack(k.pack()), k);
            assert!(codes.insert(k.pack()), "{k:?} shares its code");
        }
    }
}
