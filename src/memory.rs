//! What the machine's memory allows: `/proc` figures, and a check that refuses a run whose
//! engine alone could not fit, before any of it is made (instead of a run the kernel kills
//! after minutes of set-up).

use crate::edmd::{EngineOptions, TournamentTree, World};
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
    Err(InputError::range(
        "particles",
        n,
        &format!(
            "the engine alone needs at least {:.1} GB ({:.0} B per particle){together}, and this machine has \
             {:.1} GB available (MemAvailable); at most about {:.2e} particles fit",
            gb(one),
            one as f64 / n as f64,
            gb(available),
            fit(k),
        ),
    ))
}
