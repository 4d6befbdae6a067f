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
//! hardware prefetchers nor overlapping misses hide its latency (`granmix::memory::LoadChain`,
//! which `granmix bench` also times before and after its run).
//!
//! A second table, for the largest block: k chains through the same cycle walked side by
//! side, whose loads are independent of each other, so that up to k misses can be in flight
//! at once. Its "in flight" column, the one-chain time over the time per load, is how many
//! misses one core keeps going on this machine: the most the engine's asking ahead can
//! overlap.
//!
//! A third table, in the same block: lines asked for `AHEAD` steps before they are read (the
//! way the engine asks ahead, `particles::prefetch_ahead`), one random line a step, an aligned
//! 128-byte pair a step, or two random lines a step. Where the pair costs less than two
//! random lines, its second line comes cheaper than a random one (the L2 cache fetches lines
//! in adjacent pairs): the most that placing data read together in one pair can save. (On
//! the model-167 CPU, 9.7, 15.8 and 21.3 ns; the calendar's groups so aligned measured no
//! gain: docs/PERFORMANCE.md, twenty-seventh session.)

use granmix::memory::LoadChain;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::hint::black_box;
use std::time::Instant;

/// As in the binary: large arrays on huge pages.
#[global_allocator]
static ALLOC: granmix::huge_pages::HugePageAlloc = granmix::huge_pages::HugePageAlloc;

/// Two adjacent lines, aligned to their 128-byte pair.
#[derive(Clone, Copy)]
#[repr(C, align(128))]
struct Pair {
    lines: [[u64; 8]; 2],
}

/// Steps between asking for a line and reading it in `asked_ahead_ns`.
const AHEAD: usize = 32;

/// What each step of `asked_ahead_ns` reads.
#[derive(Clone, Copy)]
enum Lines {
    /// One random line.
    One,
    /// Both lines of a random pair.
    Pair,
    /// The first line of one random pair and the second of another.
    TwoRandom,
}

/// Time per step of reading `what` at random places of `pairs`, every line asked for `AHEAD`
/// steps before it is read (independent loads: no step waits on another).
fn asked_ahead_ns(pairs: &[Pair], what: Lines, rng: &mut Xoshiro256PlusPlus) -> f64 {
    let idx: Vec<u32> = (0..STEPS + AHEAD)
        .map(|_| rng.gen_range(0..pairs.len() as u32))
        .collect();
    let half = STEPS / 2;
    let at = |k: usize| idx[k] as usize;
    let other = |k: usize| idx[(k + half) % STEPS] as usize;
    let mut sum = 0u64;
    let t = Instant::now();
    for k in 0..STEPS {
        let a = k + AHEAD;
        match what {
            Lines::One => {
                granmix::edmd::particles::prefetch_ahead(&pairs[at(a)].lines[0]);
                sum = sum.wrapping_add(pairs[at(k)].lines[0][0]);
            }
            Lines::Pair => {
                granmix::edmd::particles::prefetch_ahead(&pairs[at(a)].lines[0]);
                granmix::edmd::particles::prefetch_ahead(&pairs[at(a)].lines[1]);
                sum = sum.wrapping_add(pairs[at(k)].lines[0][0] ^ pairs[at(k)].lines[1][0]);
            }
            Lines::TwoRandom => {
                granmix::edmd::particles::prefetch_ahead(&pairs[at(a)].lines[0]);
                granmix::edmd::particles::prefetch_ahead(&pairs[other(a)].lines[1]);
                sum = sum.wrapping_add(pairs[at(k)].lines[0][0] ^ pairs[other(k)].lines[1][0]);
            }
        }
    }
    let dt = t.elapsed().as_secs_f64();
    black_box(sum);
    dt / STEPS as f64 * 1e9
}

/// Dependent loads timed per block.
const STEPS: usize = 20_000_000;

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
        println!(
            "{mib:>8}  {:>12.1}",
            LoadChain::new(mib as usize, &mut rng).latency_ns(STEPS)
        );
    }
    // Misses in flight, in the largest block.
    let mib = sizes.iter().copied().max().unwrap_or(256);
    let slots = LoadChain::new(mib as usize, &mut rng);
    let one = slots.latency_ns(STEPS);
    println!();
    println!("{mib} MiB, chains walked side by side");
    println!("{:>8}  {:>12}  {:>10}", "chains", "ns per load", "in flight");
    let times = [
        (1, one),
        (2, slots.chains_ns::<2>(STEPS, &mut rng)),
        (4, slots.chains_ns::<4>(STEPS, &mut rng)),
        (8, slots.chains_ns::<8>(STEPS, &mut rng)),
        (12, slots.chains_ns::<12>(STEPS, &mut rng)),
        (16, slots.chains_ns::<16>(STEPS, &mut rng)),
        (24, slots.chains_ns::<24>(STEPS, &mut rng)),
        (32, slots.chains_ns::<32>(STEPS, &mut rng)),
    ];
    for (k, ns) in times {
        println!("{k:>8}  {ns:>12.1}  {:>10.1}", one / ns);
    }
    drop(slots);
    // Lines asked for ahead, in a block of the same size.
    let pairs = vec![
        Pair {
            lines: [[1; 8], [2; 8]]
        };
        (mib as usize) << 20 >> 7
    ];
    println!();
    println!("{mib} MiB, lines asked for {AHEAD} steps ahead");
    println!("{:>22}  {:>12}", "each step reads", "ns per step");
    for (name, what) in [
        ("one random line", Lines::One),
        ("an aligned pair", Lines::Pair),
        ("two random lines", Lines::TwoRandom),
    ] {
        println!("{name:>22}  {:>12.1}", asked_ahead_ns(&pairs, what, &mut rng));
    }
}
