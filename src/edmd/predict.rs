//! Event-time predictions: time to contact of a pair in free flight, and time to leave a cell.
//!
//! A pair's contact time is computed from the two particles' stored states at the later of
//! their local times, t_r = max(t_i, t_j). The result is therefore a pure function of the pair's
//! state and does not depend on when (or by which neighbour structure) it is asked for: the
//! fast engine and the brute-force reference predict bit-identical times.

use super::particles::{axpy, dot, sub, Record, Vec3};
use std::hint::select_unpredictable;

/// Contact time of particles i and j (j displaced by the periodic image `shift`), or +∞.
///
/// With r = r_j − r_i and v = v_j − v_i at t_r, b = r·v, contact solves
/// |r + v t|² = σ², i.e. t = (r² − σ²) / (−b + √(b² − v²(r² − σ²))), the numerically stable root
/// (no cancellation for b < 0). Only approaching pairs (b < 0) are predicted, so a pair that
/// just collided (b > 0 afterwards) is never predicted to collide again, whatever the round-off.
/// An approaching pair that overlaps by round-off (r² < σ²) collides at once (`t_now`).
/// Symmetric bit for bit: `contact_time(j, i, −shift)` is `contact_time(i, j, shift)`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn contact_time(
    pi: Vec3,
    vi: Vec3,
    ti: f64,
    pj: Vec3,
    vj: Vec3,
    tj: f64,
    shift: Vec3,
    sigma2: f64,
    t_now: f64,
) -> f64 {
    let tr = if ti > tj { ti } else { tj };
    let ri = axpy(tr - ti, vi, pi);
    let rj = axpy(tr - tj, vj, pj);
    // The image shift is added to the difference, so that swapping i and j (and negating the
    // shift) negates r and v exactly and gives the same number: no need to order the pair.
    let d = sub(rj, ri);
    let r = [d[0] + shift[0], d[1] + shift[1], d[2] + shift[2]];
    let v = sub(vj, vi);
    let b = dot(r, v);
    let q = dot(r, r) - sigma2;
    let v2 = dot(v, v);
    let disc = b * b - v2 * q;
    // Written without branches on the pair's geometry (whether it approaches, overlaps, or
    // misses is a coin toss for the branch predictor): every candidate computes the root, and
    // the outcome is selected at the end. The value of a hit is the same either way.
    let root = tr + q / (disc.max(0.0).sqrt() - b);
    let overlap = q <= 0.0;
    let at = select_unpredictable(overlap | (root <= t_now), t_now, root);
    let hit = (b < 0.0) & (overlap | (disc > 0.0));
    select_unpredictable(hit, at, f64::INFINITY)
}

/// Partners per batch of `contact_times_nearest`: one AVX-512 register of f64, two of AVX2.
pub const LANES: usize = 8;

/// Partners in the last batch of a list when at most this many remain: a list of 9–12 (four
/// in five at φ = 0.45 with the default shell) is then tested in 12 lanes, not 16. Lists at
/// φ = 0.45, N = 10³: 1.08 times as fast as batches of 8 only, 1.02 times as batches of 4
/// only (thirty-ninth session, docs/PERFORMANCE.md); the results are the same bits.
pub const TAIL_LANES: usize = 4;

/// The stored states of up to `L` partners in structure-of-arrays form, so that the
/// arithmetic of `contact_times_nearest` runs on all of them at once.
#[derive(Clone, Copy, Debug)]
pub struct Partners<const L: usize = LANES> {
    pub pos: [[f64; L]; 3],
    pub vel: [[f64; L]; 3],
    pub time: [f64; L],
    pub sigma2: [f64; L],
}

impl<const L: usize> Default for Partners<L> {
    fn default() -> Self {
        Partners {
            pos: [[0.0; L]; 3],
            vel: [[0.0; L]; 3],
            time: [0.0; L],
            sigma2: [0.0; L],
        }
    }
}

impl<const L: usize> Partners<L> {
    /// Fill the batch with the stored states of the particles `js` (`L` of them, all
    /// particle numbers) and their contact distances² from `sigma2` (indexed by species), and
    /// return their event counters.
    #[inline(always)]
    pub fn load(&mut self, rec: &[Record], js: &[u32], sigma2: &[f64]) -> [u32; L] {
        let rows: [&Record; L] = std::array::from_fn(|k| &rec[js[k] as usize]);
        let mut count = [0u32; L];
        self.load_states(&rows, &mut count);
        match sigma2 {
            // Every species at the same contact distance from i's (spheres of one size, set up
            // as two identical species): no lookup per lane. Lists at φ = 0.45, N = 10³:
            // 1.017 and 1.024 in both orders of an in-process alternation (thirty-eighth
            // session).
            [s, rest @ ..] if rest.iter().all(|x| x == s) => self.sigma2 = [*s; L],
            _ => {
                for k in 0..L {
                    self.sigma2[k] = sigma2[rows[k].species as usize];
                }
            }
        }
        count
    }

    /// The `L` records' states (one 64-byte line each, eight 8-byte fields), field by
    /// field: 4 × 4 transposes in registers (16 shuffles per four records) instead of 7
    /// scalar loads and inserts per record. (Not 8 × 8 in AVX-512 registers: their stores,
    /// read back in halves, made predictions 11 % slower.)
    #[cfg(all(target_arch = "x86_64", target_feature = "avx"))]
    #[inline(always)]
    fn load_states(&mut self, rows: &[&Record; L], count: &mut [u32; L]) {
        use std::arch::x86_64::*;
        const _: () = assert!(std::mem::size_of::<Record>() == 64);
        const { assert!(L.is_multiple_of(4)) };
        let mut meta = [0u64; L];
        for quad in 0..L / 4 {
            let k0 = 4 * quad;
            for f0 in [0usize, 4] {
                // SAFETY: each load reads 32 bytes, four of the eight 8-byte fields of a
                // `repr(C)` record without padding, behind a valid reference; each store
                // writes four f64 or u64 into an array of `L` (a multiple of 4, asserted
                // above) from index `k0` ≤ L − 4. The build enables AVX (this function's cfg).
                unsafe {
                    let load = |k: usize| _mm256_loadu_pd((rows[k0 + k] as *const Record).cast::<f64>().add(f0));
                    let (a, b, c, d) = (load(0), load(1), load(2), load(3));
                    let (t0, t1) = (_mm256_unpacklo_pd(a, b), _mm256_unpackhi_pd(a, b));
                    let (t2, t3) = (_mm256_unpacklo_pd(c, d), _mm256_unpackhi_pd(c, d));
                    let f = [
                        _mm256_permute2f128_pd::<0x20>(t0, t2),
                        _mm256_permute2f128_pd::<0x20>(t1, t3),
                        _mm256_permute2f128_pd::<0x31>(t0, t2),
                        _mm256_permute2f128_pd::<0x31>(t1, t3),
                    ];
                    if f0 == 0 {
                        _mm256_storeu_pd(self.pos[0][k0..].as_mut_ptr(), f[0]);
                        _mm256_storeu_pd(self.pos[1][k0..].as_mut_ptr(), f[1]);
                        _mm256_storeu_pd(self.pos[2][k0..].as_mut_ptr(), f[2]);
                        _mm256_storeu_pd(self.vel[0][k0..].as_mut_ptr(), f[3]);
                    } else {
                        _mm256_storeu_pd(self.vel[1][k0..].as_mut_ptr(), f[0]);
                        _mm256_storeu_pd(self.vel[2][k0..].as_mut_ptr(), f[1]);
                        _mm256_storeu_pd(self.time[k0..].as_mut_ptr(), f[2]);
                        _mm256_storeu_pd(meta[k0..].as_mut_ptr().cast(), f[3]);
                    }
                }
            }
        }
        // The last field: the counter in its low 32 bits.
        for k in 0..L {
            count[k] = meta[k] as u32;
        }
    }

    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx")))]
    #[inline(always)]
    fn load_states(&mut self, rows: &[&Record; L], count: &mut [u32; L]) {
        for (k, r) in rows.iter().enumerate() {
            for d in 0..3 {
                self.pos[d][k] = r.pos[d];
                self.vel[d][k] = r.vel[d];
            }
            self.time[k] = r.time;
            count[k] = r.count;
        }
    }
}

/// `contact_time` of particle i (stored state `pi`, `vi`, `ti`; at `xi` at `t_now`) with each
/// of the partners in `b`, each displaced to its periodic image nearest to `xi` at `t_now`
/// (`image_shift` along the first `periodic` axes, 2 or 3): the numbers of the scalar path,
/// bit for bit, computed lane by lane in a loop the compiler vectorises (the lanes past `n`
/// are ignored). None if one of the first `n` partners is more than 1.5 L from `xi` along an
/// axis, where `image_shift` takes a branch this loop does not have: the caller then takes the
/// scalar path.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn contact_times_nearest<const L: usize>(
    pi: Vec3,
    vi: Vec3,
    ti: f64,
    xi: Vec3,
    b: &Partners<L>,
    n: usize,
    l: f64,
    periodic: usize,
    t_now: f64,
) -> Option<[f64; L]> {
    let h = 0.5 * l;
    let mut out = [f64::INFINITY; L];
    let mut far = false;
    for (k, out_k) in out.iter_mut().enumerate() {
        let pj = [b.pos[0][k], b.pos[1][k], b.pos[2][k]];
        let vj = [b.vel[0][k], b.vel[1][k], b.vel[2][k]];
        let tj = b.time[k];
        let xj = axpy(t_now - tj, vj, pj);
        let mut shift = [0.0; 3];
        for a in 0..3 {
            // As `image_shift`, without its branch to the far case.
            let d = xj[a] - xi[a];
            far |= (d.abs() > 3.0 * h) & (k < n) & (a < periodic);
            let up = if d < -h { l } else { 0.0 };
            let s = if d > h { -l } else { up };
            shift[a] = if a < periodic { s } else { 0.0 };
        }
        *out_k = contact_time(pi, vi, ti, pj, vj, tj, shift, b.sigma2[k], t_now);
    }
    (!far).then_some(out)
}

/// Time at which coordinate `x` (stored at time `t0`, speed `v`) reaches the boundary of the cell
/// [lo, lo + w): `(axis time, up)`; +∞ for v = 0. Never earlier than `t_now`.
#[inline]
pub fn crossing_time(x: f64, v: f64, t0: f64, lo: f64, w: f64, t_now: f64) -> (f64, bool) {
    // The sign of a velocity component is a coin toss for the branch predictor: select.
    let up = v > 0.0;
    let edge = select_unpredictable(up, lo + w, lo);
    let t = select_unpredictable(v == 0.0, f64::INFINITY, t0 + (edge - x) / v);
    (select_unpredictable(t > t_now, t, t_now), up)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Lane k of a batch of `L` must hold record js[k], whichever path (transposes or
    /// scalar) the build takes: records with distinct fields, listed out of order and one
    /// twice.
    fn check_batch_lanes<const L: usize>(js: [u32; L]) {
        let rec: Vec<Record> = (0..12u32)
            .map(|i| {
                let x = i as f64;
                Record {
                    pos: [x, x + 0.1, x + 0.2],
                    vel: [-x, -x - 0.1, -x - 0.2],
                    time: 10.0 + x,
                    count: 100 + i,
                    species: (i % 3) as u16,
                    event: 7,
                }
            })
            .collect();
        let sigma2 = [1.0, 2.0, 3.0];
        let mut b = Partners::<L>::default();
        let count = b.load(&rec, &js, &sigma2);
        for (k, &j) in js.iter().enumerate() {
            let r = &rec[j as usize];
            for d in 0..3 {
                assert_eq!(b.pos[d][k], r.pos[d]);
                assert_eq!(b.vel[d][k], r.vel[d]);
            }
            assert_eq!(b.time[k], r.time);
            assert_eq!(b.sigma2[k], sigma2[r.species as usize]);
            assert_eq!(count[k], r.count);
        }
    }

    #[test]
    fn a_batch_holds_each_listed_record_in_its_lane() {
        check_batch_lanes::<LANES>([11, 0, 5, 5, 3, 9, 1, 7]);
        check_batch_lanes::<TAIL_LANES>([6, 10, 2, 10]);
    }

    #[test]
    fn head_on_contact() {
        // Two unit spheres 3 apart closing at speed 2: contact after (3-1)/2 = 1.
        let t = contact_time(
            [0.0; 3],
            [1.0, 0.0, 0.0],
            0.0,
            [3.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            0.0,
            [0.0; 3],
            1.0,
            0.0,
        );
        assert!((t - 1.0).abs() < 1e-15);
    }

    #[test]
    fn receding_and_missing_pairs_never_collide() {
        let inf = f64::INFINITY;
        let recede = contact_time(
            [0.0; 3],
            [-1.0, 0.0, 0.0],
            0.0,
            [3.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            0.0,
            [0.0; 3],
            1.0,
            0.0,
        );
        assert_eq!(recede, inf);
        // Impact parameter 1.5 > σ = 1.
        let miss = contact_time(
            [0.0; 3],
            [1.0, 0.0, 0.0],
            0.0,
            [3.0, 1.5, 0.0],
            [-1.0, 0.0, 0.0],
            0.0,
            [0.0; 3],
            1.0,
            0.0,
        );
        assert_eq!(miss, inf);
    }

    #[test]
    fn overlapping_approaching_pair_collides_now() {
        let t = contact_time(
            [0.0; 3],
            [1.0, 0.0, 0.0],
            0.0,
            [0.999, 0.0, 0.0],
            [0.0; 3],
            0.0,
            [0.0; 3],
            1.0,
            5.0,
        );
        assert_eq!(t, 5.0);
    }

    #[test]
    fn prediction_is_symmetric_bit_for_bit() {
        let (pi, vi, ti) = ([0.3, 0.7, 0.1], [1.0, 0.2, -0.3], 0.25);
        let (pj, vj, tj) = ([2.9, 0.8, 0.0], [-1.1, 0.05, 0.2], 0.5);
        let shift = [-3.0, 0.0, 0.0];
        let a = contact_time(pi, vi, ti, pj, vj, tj, [0.0; 3], 1.0, 0.5);
        let b = contact_time(pj, vj, tj, pi, vi, ti, [0.0; 3], 1.0, 0.5);
        assert!(a.is_finite());
        assert_eq!(a.to_bits(), b.to_bits());
        let c = contact_time(pi, vi, ti, [pj[0] + 3.0, pj[1], pj[2]], vj, tj, shift, 1.0, 0.5);
        let d = contact_time(
            [pj[0] + 3.0, pj[1], pj[2]],
            vj,
            tj,
            pi,
            vi,
            ti,
            [3.0, 0.0, 0.0],
            1.0,
            0.5,
        );
        assert_eq!(c.to_bits(), d.to_bits());
    }

    /// `contact_times_nearest` in batches of `L` against `contact_time` with `image_shift`,
    /// over random batches of 1 to `L` partners: the number of lanes that hit.
    fn check_batched_times<const L: usize>() -> usize {
        use crate::edmd::particles::image_shift;
        use rand::{Rng, SeedableRng};
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
        let l = 6.0;
        let mut hits = 0;
        // ~9 000 lanes for L = 8, ~10 000 for L = 4.
        for round in 0..16_000 / L {
            let periodic = if round % 2 == 0 { 3 } else { 2 };
            let mut v3 = |s: f64| {
                [
                    s * rng.gen_range(-1.0..1.0),
                    s * rng.gen_range(-1.0..1.0),
                    s * rng.gen_range(-1.0..1.0),
                ]
            };
            let (pi, vi) = (v3(l), v3(2.0));
            let mut b = Partners::<L>::default();
            for k in 0..L {
                let (p, v) = (v3(l), v3(2.0));
                for a in 0..3 {
                    b.pos[a][k] = pi[a] + 0.4 * p[a];
                    b.vel[a][k] = v[a];
                }
                b.time[k] = 0.3 * (k as f64 / L as f64);
                b.sigma2[k] = 0.5 + 0.1 * k as f64;
            }
            let (ti, t_now) = (0.1, 0.35);
            let xi = axpy(t_now - ti, vi, pi);
            let n = 1 + round % L;
            let t = contact_times_nearest(pi, vi, ti, xi, &b, n, l, periodic, t_now).expect("all near");
            for (k, &tk) in t.iter().enumerate().take(n) {
                let pj = [b.pos[0][k], b.pos[1][k], b.pos[2][k]];
                let vj = [b.vel[0][k], b.vel[1][k], b.vel[2][k]];
                let xj = axpy(t_now - b.time[k], vj, pj);
                let mut shift = [0.0; 3];
                for a in 0..periodic {
                    shift[a] = image_shift(xj[a] - xi[a], l);
                }
                let s = contact_time(pi, vi, ti, pj, vj, b.time[k], shift, b.sigma2[k], t_now);
                assert_eq!(tk.to_bits(), s.to_bits(), "batch of {L}, round {round}, lane {k}");
                hits += s.is_finite() as usize;
            }
        }
        // A partner more than 1.5 L away along a periodic axis: the batch declines.
        let mut b = Partners::<L>::default();
        b.pos[0][0] = 2.0 * l;
        let none = contact_times_nearest([0.0; 3], [0.0; 3], 0.0, [0.0; 3], &b, 1, l, 3, 0.0);
        assert!(none.is_none());
        // The same partner past the lanes in use is ignored.
        assert!(contact_times_nearest([0.0; 3], [0.0; 3], 0.0, [0.0; 3], &b, 0, l, 3, 0.0).is_some());
        hits
    }

    #[test]
    fn batched_contact_times_are_the_scalar_ones_bit_for_bit() {
        // (523 and 479 of the lanes hit with this seed.) The test must exercise hits, not only
        // misses.
        let (full, tail) = (check_batched_times::<LANES>(), check_batched_times::<TAIL_LANES>());
        assert!(full > 200 && tail > 200, "too few hits: {full}, {tail}");
    }

    #[test]
    fn prediction_does_not_depend_on_local_times_order() {
        // Same physical state described with i stored at an older time.
        let a = contact_time(
            [0.0; 3],
            [1.0, 0.2, 0.0],
            0.0,
            [3.0, 0.1, 0.0],
            [-1.0, 0.0, 0.0],
            0.5,
            [0.0; 3],
            1.0,
            0.5,
        );
        let pi = [0.5, 0.1, 0.0];
        let b = contact_time(
            pi,
            [1.0, 0.2, 0.0],
            0.5,
            [3.0, 0.1, 0.0],
            [-1.0, 0.0, 0.0],
            0.5,
            [0.0; 3],
            1.0,
            0.5,
        );
        assert!((a - b).abs() < 1e-14);
    }
}
