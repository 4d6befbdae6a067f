//! `cargo bench`: the engine benchmark of `granmix bench` (single thread, collisions per second,
//! events per collision, bytes per particle) at N = 1000 and 32 000.

use granmix::cli::BenchArgs;
use granmix::commands::bench;

/// As in the binary: large arrays on huge pages.
#[global_allocator]
static ALLOC: granmix::huge_pages::HugePageAlloc = granmix::huge_pages::HugePageAlloc;

fn main() {
    granmix::huge_pages::unmap_large_blocks_on_free();
    let args = BenchArgs {
        collisions: 50.0,
        sizes: vec![1000, 32_000],
        warmup: 5.0,
        repeat: 3,
        case: None,
        neighbours: None,
        shell: None,
        json: false,
        alternate: false,
        no_memory_probe: false,
    };
    let command = ["cargo", "bench", "--bench", "engine"].map(String::from).to_vec();
    print!("{}", bench::execute(&args, command).expect("benchmark runs"));
}
