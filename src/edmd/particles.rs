//! Particle state: one 64-byte record per particle, in a flat array indexed by particle number.
//!
//! Positions are stored at each particle's own local time (lazy update): the position at time
//! t is `pos + vel * (t - time)`. A particle's stored state changes only when it collides
//! (or is rescaled), never at cell crossings, so that a pair's predicted collision time is a
//! pure function of the two stored states (see `predict.rs`).

pub type Vec3 = [f64; 3];

#[inline]
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
pub fn axpy(a: f64, x: Vec3, y: Vec3) -> Vec3 {
    [y[0] + a * x[0], y[1] + a * x[1], y[2] + a * x[2]]
}

/// The multiple of the box length `l` to add to a coordinate difference `d` for its nearest
/// periodic image: 0 or ±l in all but freak cases, decided without a call to `round` (which
/// is a library call on baseline x86-64) and without a branch on which of the three it is
/// (in a small box a good share of the pairs straddle the boundary: a coin toss for the
/// branch predictor).
#[inline(always)]
pub fn image_shift(d: f64, l: f64) -> f64 {
    let h = 0.5 * l;
    if d.abs() > 3.0 * h {
        return far_image_shift(d, l);
    }
    let up = select_f64(d < -h, l, 0.0);
    select_f64(d > h, -l, up)
}

/// `if c { a } else { b }` for floats, as a conditional move on the bits: a select between
/// two f64 values is often compiled to a branch.
#[inline(always)]
pub fn select_f64(c: bool, a: f64, b: f64) -> f64 {
    f64::from_bits(std::hint::select_unpredictable(c, a.to_bits(), b.to_bits()))
}

#[cold]
#[inline(never)]
fn far_image_shift(d: f64, l: f64) -> f64 {
    -(d / l).round() * l
}

/// Everything a prediction reads about one particle, in one 64-byte cache line: a candidate
/// partner costs one memory access, not five. The particle's pending event kind rides in the
/// same line (the event loop reads the record of the particle whose event is due anyway): a
/// separate array would cost 4 bytes per particle and one more cache line per event.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct Record {
    /// Position at the particle's local time, wrapped into [0, L) at its last collision.
    pub pos: Vec3,
    pub vel: Vec3,
    /// Local time of the stored position.
    pub time: f64,
    /// Event counter: incremented whenever the particle's velocity changes, so that events
    /// predicted with an older state are recognised as stale.
    pub count: u32,
    pub species: u16,
    /// The kind of the particle's pending event, packed (`EventKind::pack` in `world.rs`).
    pub event: u16,
}

#[derive(Clone, Debug, Default)]
pub struct Particles {
    pub rec: Vec<Record>,
}

impl Particles {
    /// Species numbers must fit 16 bits (input validation allows at most 65536 species; a
    /// larger number panics here).
    pub fn new(pos: Vec<Vec3>, vel: Vec<Vec3>, species: Vec<u32>) -> Self {
        let rec = pos
            .into_iter()
            .zip(vel)
            .zip(species)
            .map(|((pos, vel), species)| Record {
                pos,
                vel,
                time: 0.0,
                count: 0,
                species: u16::try_from(species).expect("species number beyond 16 bits"),
                event: 0,
            })
            .collect();
        Particles { rec }
    }

    pub fn len(&self) -> usize {
        self.rec.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rec.is_empty()
    }

    /// Position of particle `i` at time `t` (not wrapped).
    #[inline]
    pub fn position_at(&self, i: usize, t: f64) -> Vec3 {
        let r = &self.rec[i];
        axpy(t - r.time, r.vel, r.pos)
    }
}

/// Ask the memory system for `x`'s cache line ahead of its use in this event (into the L1
/// cache). Neighbour records are reached in random order; issuing all of a particle's
/// prefetches before its pair tests lets their cache misses overlap instead of queueing behind
/// each ~150-instruction test.
#[inline(always)]
pub fn prefetch<T>(x: &T) {
    prefetch_to::<false, T>(x);
}

/// Ask for `x`'s cache line for a later event: PREFETCHT1, which the AMD64 manual documents as
/// filling L2 but not L1 (Zen 4 does so). What the asking ahead of `World::step` fetches an
/// event or two before use then neither holds one of the L1 cache's few miss buffers nor
/// evicts what this event reads: the lists 1.17–1.23 at N = 10⁶, the cells within noise
/// (docs/PERFORMANCE.md, eleventh session). A CPU that ignores the hint fetches into L1.
#[inline(always)]
pub fn prefetch_ahead<T>(x: &T) {
    prefetch_to::<true, T>(x);
}

/// `prefetch` (L1) or, with `AHEAD`, `prefetch_ahead` (L2).
#[inline(always)]
pub fn prefetch_to<const AHEAD: bool, T>(x: &T) {
    prefetch_address::<AHEAD>((x as *const T).cast());
}

/// `prefetch_ahead` of element `k` of `s`, without the bounds check an index would cost (the
/// asking ahead of `World::step` issues a few dozen of these an event): a prefetch never
/// faults, so even an index past the end would only fetch a useless line.
#[inline(always)]
pub fn prefetch_ahead_at<T>(s: &[T], k: usize) {
    prefetch_at::<true, T>(s, k);
}

/// `prefetch_to` of element `k` of `s`, without a bounds check (as `prefetch_ahead_at`).
#[inline(always)]
pub fn prefetch_at<const AHEAD: bool, T>(s: &[T], k: usize) {
    prefetch_line_at::<AHEAD, T>(s, k, 0);
}

/// `prefetch_at` of the `line`-th 64-byte line of element `k` of `s` (for elements of more
/// than one line).
#[inline(always)]
pub fn prefetch_line_at<const AHEAD: bool, T>(s: &[T], k: usize, line: usize) {
    prefetch_address::<AHEAD>(s.as_ptr().wrapping_add(k).cast::<i8>().wrapping_add(64 * line));
}

#[inline(always)]
fn prefetch_address<const AHEAD: bool>(p: *const i8) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0, _MM_HINT_T1};
        // SAFETY: a prefetch is only a hint: it never faults, whatever the address, and never
        // reads into a value.
        unsafe {
            if AHEAD {
                _mm_prefetch::<_MM_HINT_T1>(p)
            } else {
                _mm_prefetch::<_MM_HINT_T0>(p)
            }
        };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The branch-free image shift agrees with the nearest image by rounding, for differences
    /// inside the box, just past half of it, and many boxes away (the far path); at exactly
    /// ±L/2 it keeps the difference as it is.
    #[test]
    fn image_shift_is_the_nearest_image() {
        let l = 7.3;
        for k in -4000..=4000 {
            let d = k as f64 * 0.0137 * l / 7.3;
            let s = image_shift(d, l);
            assert_eq!(s, -(d / l).round() * l + 0.0, "d = {d}");
            assert!((d + s).abs() <= 0.5 * l);
        }
        assert_eq!(image_shift(0.5 * l, l), 0.0);
        assert_eq!(image_shift(-0.5 * l, l), 0.0);
        assert_eq!(select_f64(true, 1.0, 2.0), 1.0);
        assert_eq!(select_f64(false, 1.0, 2.0), 2.0);
    }
}
