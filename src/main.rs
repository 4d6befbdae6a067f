//! The granmix binary: parse, dispatch, print, exit code. Bad input exits with status 2.

use clap::Parser;
use granmix::cli::{Cli, Command};
use granmix::commands;
use granmix::error::InputError;
use std::io::Write;
use std::process::ExitCode;

/// Large arrays on huge pages (fewer TLB misses at large N: `granmix::huge_pages`).
#[global_allocator]
static ALLOC: granmix::huge_pages::HugePageAlloc = granmix::huge_pages::HugePageAlloc;

fn main() -> ExitCode {
    granmix::huge_pages::unmap_large_blocks_on_free();
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Simulate(a) => commands::simulate::execute(a),
        Command::Theory(a) => commands::theory::execute(a),
        Command::Reproduce(a) => commands::reproduce::execute(a),
        Command::Sweep(a) => commands::sweep::execute(a),
        Command::Dsmc(a) => commands::dsmc::execute(a),
        Command::Bench(a) => commands::bench::execute(
            a,
            std::env::args_os()
                .skip(1)
                .map(|a| a.to_string_lossy().into_owned())
                .collect(),
        ),
    };
    match result {
        Ok(text) => {
            let mut out = std::io::stdout().lock();
            let _ = out.write_all(text.as_bytes());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<InputError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
