//! What the machine's memory allows: `/proc` figures, and a check that refuses a run whose
//! engine alone could not fit, before any of it is made (instead of a run the kernel kills
//! after minutes of set-up).

use crate::edmd::{EngineOptions, NeighbourMethod, TournamentTree, World};
use crate::error::InputError;
use crate::mixture::Mixture;

/// The value in bytes of a `/proc` line "`name` N kB".
pub fn kb_field(text: &str, name: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(name))?;
    let kb: u64 = line[name.len()..].trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kb * 1024)
}

/// `MemTotal` from `/proc/meminfo`, in bytes.
pub fn total_memory() -> Option<u64> {
    kb_field(&std::fs::read_to_string("/proc/meminfo").ok()?, "MemTotal:")
}

/// `MemAvailable` from `/proc/meminfo` (what can be allocated without swapping), in bytes.
pub fn available_memory() -> Option<u64> {
    kb_field(&std::fs::read_to_string("/proc/meminfo").ok()?, "MemAvailable:")
}

/// The engine options a run gets: `engine` itself, except where `auto` would choose
/// neighbour lists (φ ≥ 0.32 for one size) whose arrays, for `at_once` runs alive together, cannot fit in
/// `available` bytes while cell grids' can: then cells, with a note saying so. Lists take
/// ~200 B per particle and cells ~103 B at φ = 0.45; cells run about half as fast there at
/// N = 10⁶ (docs/PERFORMANCE.md), but a run the memory cannot hold does not run at all.
pub fn fit_neighbours(
    mix: &Mixture,
    engine: &EngineOptions,
    at_once: usize,
    available: Option<u64>,
) -> (EngineOptions, Option<String>) {
    let chosen = engine.neighbours.resolve(mix);
    let (Some(available), NeighbourMethod::Auto, NeighbourMethod::Lists) = (available, engine.neighbours, chosen)
    else {
        return (*engine, None);
    };
    let k = at_once.max(1) as u64;
    let lists = World::<TournamentTree>::min_bytes(mix, engine).saturating_mul(k);
    let cells_engine = with_cells(engine);
    let cells = World::<TournamentTree>::min_bytes(mix, &cells_engine).saturating_mul(k);
    if lists <= available || cells > available {
        return (*engine, None);
    }
    let note = format!(
        "neighbour lists (the default at this density) would need at least {:.1} GB and {:.1} GB is available \
         (MemAvailable): running with cell grids, which need {:.1} GB and are slower at this density",
        lists as f64 / 1e9,
        available as f64 / 1e9,
        cells as f64 / 1e9
    );
    (cells_engine, Some(note))
}

/// `engine` with cell grids.
fn with_cells(engine: &EngineOptions) -> EngineOptions {
    EngineOptions {
        neighbours: NeighbourMethod::Cells,
        ..*engine
    }
}

/// Refuse `at_once` worlds of `mix` with `engine` alive together if even the lower bound of
/// their arrays (`World::min_bytes`) exceeds `available` bytes (`None`, a system that does not
/// say, passes), or if the engine cannot number that many particles.
pub fn check_engine_memory(
    mix: &Mixture,
    engine: &EngineOptions,
    at_once: usize,
    available: Option<u64>,
) -> Result<(), InputError> {
    let n = mix.total_particles();
    // Particle numbers are 32-bit throughout the engine, u32::MAX meaning none.
    if n >= u32::MAX as usize {
        return Err(InputError::range(
            "particles",
            n,
            &format!("at most {} (the engine numbers particles in 32 bits)", u32::MAX - 1),
        ));
    }
    let Some(available) = available else {
        return Ok(());
    };
    let one = World::<TournamentTree>::min_bytes(mix, engine);
    let k = at_once.max(1) as u64;
    let need = one.saturating_mul(k);
    if need <= available {
        return Ok(());
    }
    let gb = |b: u64| b as f64 / 1e9;
    let fit = |k: u64| n as f64 * available as f64 / (one as f64 * k as f64);
    let together = if k > 1 {
        format!(
            " for each of {k} runs alive at once, {:.1} GB in all ({:.2e} particles fit with one at a time: \
             RAYON_NUM_THREADS=1 or --replicas 1)",
            gb(need),
            fit(1)
        )
    } else {
        String::new()
    };
    // Lists that do not fit where cells would: say so (`auto` makes that choice itself).
    let mut instead = String::new();
    if engine.neighbours.resolve(mix) == NeighbourMethod::Lists {
        let c = World::<TournamentTree>::min_bytes(mix, &with_cells(engine)).saturating_mul(k);
        if c <= available {
            instead = format!(
                "; with --neighbours cells (slower at this density) it needs at least {:.1} GB, which fits",
                gb(c)
            );
        }
    }
    Err(InputError::range(
        "particles",
        n,
        &format!(
            "the engine alone needs at least {:.1} GB ({:.0} B per particle){together}, and this machine has \
             {:.1} GB available (MemAvailable); at most about {:.2e} particles fit{instead}",
            gb(one),
            one as f64 / n as f64,
            gb(available),
            fit(k),
        ),
    ))
}

/// One 64-byte line of a `LoadChain`: the index of the next.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Slot {
    next: u64,
    _pad: [u64; 7],
}

/// A block of memory whose 64-byte lines form one random cycle (Sattolo's shuffle), each
/// holding the index of the next: walking it, every load waits for the one before, and
/// neither the hardware prefetchers nor overlapping misses hide its latency. At N = 10⁶ the
/// engine's arrays are reached in random order, so its throughput there follows this latency
/// for blocks beyond the caches (docs/PERFORMANCE.md, "Eighteenth session").
pub struct LoadChain {
    slots: Vec<Slot>,
}

impl LoadChain {
    /// A chain through a block of `mib` MiB (at least one line).
    pub fn new(mib: usize, rng: &mut impl rand::Rng) -> Self {
        let n = ((mib << 20) / std::mem::size_of::<Slot>()).max(1);
        // Sattolo: a uniformly random permutation with a single cycle through all n slots.
        let mut perm: Vec<u64> = (0..n as u64).collect();
        for i in (1..n).rev() {
            let j = rng.gen_range(0..i);
            perm.swap(i, j);
        }
        let slots = perm.into_iter().map(|next| Slot { next, _pad: [0; 7] }).collect();
        LoadChain { slots }
    }

    /// Lines in the block.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether the block has no lines (never: `new` makes at least one).
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Nanoseconds per load of `steps` dependent loads, after once round the cycle (up to
    /// `steps` loads) to warm the caches and TLB as far as they reach.
    pub fn latency_ns(&self, steps: usize) -> f64 {
        let mut p = 0usize;
        for _ in 0..self.len().min(steps) {
            p = self.slots[p].next as usize;
        }
        let t = std::time::Instant::now();
        for _ in 0..steps {
            p = self.slots[p].next as usize;
        }
        let dt = t.elapsed().as_secs_f64();
        std::hint::black_box(p);
        dt / steps.max(1) as f64 * 1e9
    }

    /// Nanoseconds per load of `K` chains walked side by side, each from its own random line
    /// of the cycle (far apart along it, so they do not share lines), `steps` loads in all:
    /// their loads are independent of each other, so up to K misses can be in flight at once.
    pub fn chains_ns<const K: usize>(&self, steps: usize, rng: &mut impl rand::Rng) -> f64 {
        let mut p: [usize; K] = std::array::from_fn(|_| rng.gen_range(0..self.len()));
        let steps = (steps / K).max(1);
        for _ in 0..steps.min(self.len() / K) {
            for q in &mut p {
                *q = self.slots[*q].next as usize;
            }
        }
        let t = std::time::Instant::now();
        for _ in 0..steps {
            for q in &mut p {
                *q = self.slots[*q].next as usize;
            }
        }
        let dt = t.elapsed().as_secs_f64();
        std::hint::black_box(p);
        dt / (steps * K) as f64 * 1e9
    }
}

/// Blocks (MiB) of `load_latency_ns` in `granmix bench`'s record of the machine: on the
/// project's CPUs 16 MiB lies in the shared L3 cache when the machine is quiet (~38 ns on CPU
/// C) and 64 MiB beyond it (118–134 ns); a neighbour on the host that takes the cache or the
/// memory shows in both (169 and 173 ns on C while the σ1/σ2 = 4 mixture ran at N = 10⁶ at
/// 0.4–0.75 of its quiet speed: docs/PERFORMANCE.md, "Forty-first session").
pub const PROBE_MIB: [usize; 2] = [16, 64];

/// Dependent loads timed per block by `load_latency_ns` (~0.3 s for both `PROBE_MIB` blocks
/// on a quiet machine).
pub const PROBE_STEPS: usize = 1_000_000;

/// Nanoseconds per dependent load from a block of each of `mibs` MiB (`LoadChain`), `steps`
/// loads each, keyed by the block's size in MiB.
pub fn load_latency_ns(mibs: &[usize], steps: usize) -> std::collections::BTreeMap<usize, f64> {
    use rand::SeedableRng;
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(1);
    mibs.iter()
        .map(|&mib| (mib, LoadChain::new(mib, &mut rng).latency_ns(steps)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn mono(phi: f64, n: usize) -> Mixture {
        Mixture::new(&crate::mixture::MixtureSpec::binary(
            1.0, 1.0, 1.0, phi, n, 1.0, 1.0, 1.0,
        ))
        .unwrap()
    }

    fn bound(mix: &Mixture, neighbours: NeighbourMethod) -> u64 {
        let e = EngineOptions {
            neighbours,
            ..EngineOptions::default()
        };
        World::<TournamentTree>::min_bytes(mix, &e)
    }

    /// `auto` at φ = 0.45 runs lists where they fit, cells where only cells fit (with a
    /// note), and leaves a run that fits neither to the refusal; an explicit choice, or a
    /// density where `auto` means cells, is never changed.
    #[test]
    fn auto_falls_back_to_cells_where_only_cells_fit() {
        let mix = mono(0.45, 1_000_000);
        let (lists, cells) = (bound(&mix, NeighbourMethod::Lists), bound(&mix, NeighbourMethod::Cells));
        // ~200 B and ~100 B per particle (docs/PERFORMANCE.md).
        assert!(
            lists > 180_000_000 && cells < 110_000_000,
            "lists {lists}, cells {cells}"
        );
        let auto = EngineOptions::default();
        let between = Some((lists + cells) / 2);
        let (e, note) = fit_neighbours(&mix, &auto, 1, between);
        assert_eq!(e.neighbours, NeighbourMethod::Cells);
        assert!(note.unwrap().contains("running with cell grids"));
        assert!(check_engine_memory(&mix, &e, 1, between).is_ok());
        // Two runs at once need twice as much: neither fits.
        let (e2, note2) = fit_neighbours(&mix, &auto, 2, between);
        assert!(e2.neighbours == NeighbourMethod::Auto && note2.is_none());
        for avail in [Some(lists), None, Some(cells - 1)] {
            let (e, note) = fit_neighbours(&mix, &auto, 1, avail);
            assert!(e.neighbours == NeighbourMethod::Auto && note.is_none(), "{avail:?}");
        }
        let asked = EngineOptions {
            neighbours: NeighbourMethod::Lists,
            ..EngineOptions::default()
        };
        let (e, note) = fit_neighbours(&mix, &asked, 1, between);
        assert!(e.neighbours == NeighbourMethod::Lists && note.is_none());
        let err = check_engine_memory(&mix, &asked, 1, between).unwrap_err().to_string();
        assert!(err.contains("with --neighbours cells"), "{err}");
        let dilute = mono(0.2, 1_000_000);
        let (e, note) = fit_neighbours(&dilute, &auto, 1, Some(bound(&dilute, NeighbourMethod::Cells) - 1));
        assert!(e.neighbours == NeighbourMethod::Auto && note.is_none());
    }

    /// The chain is one cycle through every line of the block (Sattolo's shuffle), so that a
    /// walk meets each line once before it comes back: no shorter cycle that would stay in
    /// a cache.
    #[test]
    fn load_chain_is_one_cycle_through_the_block() {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
        let c = LoadChain::new(1, &mut rng);
        assert_eq!(c.len(), (1 << 20) / 64);
        let mut seen = vec![false; c.len()];
        let mut p = 0;
        for _ in 0..c.len() {
            assert!(!seen[p], "line {p} met twice before the cycle closed");
            seen[p] = true;
            p = c.slots[p].next as usize;
        }
        assert_eq!(p, 0, "the walk returns to its start after every line");
    }
}
