//! `cargo bench --bench memory_latency [MiB …]`: the latency of one dependent load from a
//! block of the given sizes (default 1, 2, 4, 8, 16, 32, 64, 256 MiB), on the engine's
//! allocator (huge pages for large blocks, as in the binary).
//!
//! What it is for: at N = 10⁶ the engine's arrays (records 64 MB, list heads ~20 MB,
//! candidates 16 MB, calendar ~10 MB, cell links 8 MB) are reached in random order, so its
//! throughput there against N = 10³ (where all of it sits in L2) is set by how far out in the
//! memory hierarchy those arrays live on the machine at hand (docs/PERFORMANCE.md, "Eighteenth
//! session"). The block is a chain of 64-byte slots in one random cycle (Sattolo's shuffle),
//! each holding the index of the next, so every load waits for the one before and neither the
//! hardware prefetchers nor overlapping misses hide its latency.
//!
//! A second table, for the largest block: k chains through the same cycle walked side by
//! side, whose loads are independent of each other, so that up to k misses can be in flight
//! at once. Its "in flight" column, the one-chain time over the time per load, is how many
//! misses one core keeps going on this machine: the most the engine's asking ahead can
//! overlap.

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::hint::black_box;
use std::time::Instant;

/// As in the binary: large arrays on huge pages.
#[global_allocator]
static ALLOC: granmix::huge_pages::HugePageAlloc = granmix::huge_pages::HugePageAlloc;

/// One cache line.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Slot {
    next: u64,
    _pad: [u64; 7],
}

/// Dependent loads timed per block.
const STEPS: usize = 20_000_000;

/// A block of `mib` MiB whose slots form one random cycle.
fn block(mib: usize, rng: &mut Xoshiro256PlusPlus) -> Vec<Slot> {
    let n = (mib << 20) / std::mem::size_of::<Slot>();
    // Sattolo: a uniformly random permutation with a single cycle through all n slots.
    let mut perm: Vec<u64> = (0..n as u64).collect();
    for i in (1..n).rev() {
        let j = rng.gen_range(0..i);
        perm.swap(i, j);
    }
    let mut slots = vec![Slot { next: 0, _pad: [0; 7] }; n];
    for (k, s) in slots.iter_mut().enumerate() {
        s.next = perm[k];
    }
    slots
}

fn latency_ns(slots: &[Slot]) -> f64 {
    let n = slots.len();
    // Once round the cycle (up to STEPS) to warm the caches and TLB as far as they reach.
    let mut p = 0usize;
    for _ in 0..n.min(STEPS) {
        p = slots[p].next as usize;
    }
    let t = Instant::now();
    for _ in 0..STEPS {
        p = slots[p].next as usize;
    }
    let dt = t.elapsed().as_secs_f64();
    black_box(p);
    dt / STEPS as f64 * 1e9
}

/// Time per load of `K` chains walked side by side, each from its own random slot of the
/// cycle (so they lie far apart along it and do not share lines).
fn chains_ns<const K: usize>(slots: &[Slot], rng: &mut Xoshiro256PlusPlus) -> f64 {
    let mut p: [usize; K] = std::array::from_fn(|_| rng.gen_range(0..slots.len()));
    let steps = STEPS / K;
    for _ in 0..steps.min(slots.len() / K) {
        for q in &mut p {
            *q = slots[*q].next as usize;
        }
    }
    let t = Instant::now();
    for _ in 0..steps {
        for q in &mut p {
            *q = slots[*q].next as usize;
        }
    }
    let dt = t.elapsed().as_secs_f64();
    black_box(p);
    dt / (steps * K) as f64 * 1e9
}

/// Latency of a dependent load from blocks of the given sizes.
#[derive(clap::Parser)]
struct Args {
    /// Block sizes in MiB (1 to 16384).
    #[arg(value_parser = clap::value_parser!(u64).range(1..=16_384))]
    mib: Vec<u64>,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

fn main() {
    granmix::huge_pages::unmap_large_blocks_on_free();
    let args = <Args as clap::Parser>::parse();
    let sizes = if args.mib.is_empty() {
        vec![1, 2, 4, 8, 16, 32, 64, 256]
    } else {
        args.mib
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    println!("{:>8}  {:>12}", "MiB", "ns per load");
    for &mib in &sizes {
        println!("{mib:>8}  {:>12.1}", latency_ns(&block(mib as usize, &mut rng)));
    }
    // Misses in flight, in the largest block.
    let mib = sizes.iter().copied().max().unwrap_or(256);
    let slots = block(mib as usize, &mut rng);
    let one = latency_ns(&slots);
    println!();
    println!("{mib} MiB, chains walked side by side");
    println!("{:>8}  {:>12}  {:>10}", "chains", "ns per load", "in flight");
    let times = [
        (1, one),
        (2, chains_ns::<2>(&slots, &mut rng)),
        (4, chains_ns::<4>(&slots, &mut rng)),
        (8, chains_ns::<8>(&slots, &mut rng)),
        (12, chains_ns::<12>(&slots, &mut rng)),
        (16, chains_ns::<16>(&slots, &mut rng)),
        (24, chains_ns::<24>(&slots, &mut rng)),
        (32, chains_ns::<32>(&slots, &mut rng)),
    ];
    for (k, ns) in times {
        println!("{k:>8}  {ns:>12.1}  {:>10.1}", one / ns);
    }
}
