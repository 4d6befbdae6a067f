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
