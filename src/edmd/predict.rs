//! Event-time predictions: time to contact of a pair in free flight, and time to leave a cell.
//!
//! A pair's contact time is computed from the two particles' stored states at the later of
//! their local times, t_r = max(t_i, t_j). The result is therefore a pure function of the pair's
//! state and does not depend on when (or by which neighbour structure) it is asked for: the
//! fast engine and the brute-force reference predict bit-identical times.

use super::particles::{axpy, dot, sub, Vec3};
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

/// The stored states of up to `LANES` partners in structure-of-arrays form, so that the
/// arithmetic of `contact_times_nearest` runs on all of them at once.
#[derive(Clone, Copy, Debug, Default)]
pub struct Partners {
    pub pos: [[f64; LANES]; 3],
    pub vel: [[f64; LANES]; 3],
    pub time: [f64; LANES],
    pub sigma2: [f64; LANES],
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
pub fn contact_times_nearest(
    pi: Vec3,
    vi: Vec3,
    ti: f64,
    xi: Vec3,
    b: &Partners,
    n: usize,
    l: f64,
    periodic: usize,
    t_now: f64,
) -> Option<[f64; LANES]> {
    let h = 0.5 * l;
    let mut out = [f64::INFINITY; LANES];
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

    #[test]
    fn batched_contact_times_are_the_scalar_ones_bit_for_bit() {
        use crate::edmd::particles::image_shift;
        use rand::{Rng, SeedableRng};
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
        let l = 6.0;
        let mut hits = 0;
        for round in 0..2000 {
            let periodic = if round % 2 == 0 { 3 } else { 2 };
            let mut v3 = |s: f64| {
                [
                    s * rng.gen_range(-1.0..1.0),
                    s * rng.gen_range(-1.0..1.0),
                    s * rng.gen_range(-1.0..1.0),
                ]
            };
            let (pi, vi) = (v3(l), v3(2.0));
            let mut b = Partners::default();
            for k in 0..LANES {
                let (p, v) = (v3(l), v3(2.0));
                for a in 0..3 {
                    b.pos[a][k] = pi[a] + 0.4 * p[a];
                    b.vel[a][k] = v[a];
                }
                b.time[k] = 0.3 * (k as f64 / LANES as f64);
                b.sigma2[k] = 0.5 + 0.1 * k as f64;
            }
            let (ti, t_now) = (0.1, 0.35);
            let xi = axpy(t_now - ti, vi, pi);
            let n = 1 + round % LANES;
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
                assert_eq!(tk.to_bits(), s.to_bits(), "round {round}, lane {k}");
                hits += s.is_finite() as usize;
            }
        }
        // (523 of ~9000 lanes hit with this seed.)
        assert!(hits > 200, "the test must exercise hits, not only misses ({hits})");
        // A partner more than 1.5 L away along a periodic axis: the batch declines.
        let mut b = Partners::default();
        b.pos[0][0] = 2.0 * l;
        let none = contact_times_nearest([0.0; 3], [0.0; 3], 0.0, [0.0; 3], &b, 1, l, 3, 0.0);
        assert!(none.is_none());
        // The same partner past the lanes in use is ignored.
        assert!(contact_times_nearest([0.0; 3], [0.0; 3], 0.0, [0.0; 3], &b, 0, l, 3, 0.0).is_some());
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
