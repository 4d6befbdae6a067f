//! Spatial ordering of particle data.
//!
//! Events come due in an order unrelated to where the particles are, so at large N every
//! collision starts with a cache miss. Its neighbours, though, need not each cost one more: if
//! particles close in space have close indices, a collision's candidate partners lie in a few
//! stretches of memory (few TLB misses, shared cache lines of the per-particle arrays, short
//! paths in the calendar tree). The order used is the Morton (Z-order) curve over cells about
//! one diameter wide, which keeps neighbours close along all three axes at every scale.

use super::particles::Vec3;

/// Spread the low 21 bits of `x` to every third bit.
#[inline]
fn spread3(x: u64) -> u64 {
    let mut x = x & 0x1f_ffff;
    x = (x | x << 32) & 0x001f_0000_0000_ffff;
    x = (x | x << 16) & 0x001f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

/// Morton key of the cell holding `x` in a box of edge `l` cut into 2^bits cells per edge.
#[inline]
pub fn morton_key(x: Vec3, l: f64, bits: u32) -> u64 {
    let cells = (1u64 << bits) as f64;
    let c = |v: f64| ((v / l * cells).floor().clamp(0.0, cells - 1.0)) as u64;
    spread3(c(x[0])) | spread3(c(x[1])) << 1 | spread3(c(x[2])) << 2
}

/// Bits per axis for cells at least `width` wide (at most 21, for a 63-bit key).
pub fn key_bits(l: f64, width: f64) -> u32 {
    let per_edge = (l / width).max(1.0);
    (per_edge.log2().floor() as u32).min(21)
}

/// The order in which to store the particles: `order[k]` is the index of the particle to put at
/// position k. Particles keep their relative order by `label` (labels must be grouped, as
/// species are: all of species 0 first, then 1, …), and within a label follow the Morton curve
/// over cells of width ≥ `width`. Ties keep the original order (stable sort), so the result is
/// a pure function of the input.
pub fn spatial_order(labels: &[u32], pos: &[Vec3], l: f64, width: f64) -> Vec<u32> {
    debug_assert!(labels.windows(2).all(|w| w[0] <= w[1]), "labels must be grouped");
    let bits = key_bits(l, width);
    let mut keyed: Vec<(u32, u64, u32)> = (0..pos.len())
        .map(|k| (labels[k], morton_key(pos[k], l, bits), k as u32))
        .collect();
    keyed.sort_by_key(|&(s, key, _)| (s, key));
    keyed.into_iter().map(|(_, _, k)| k).collect()
}

/// The inverse of a permutation: `inverse(order)[order[k]] = k`.
pub fn inverse(order: &[u32]) -> Vec<u32> {
    let mut inv = vec![0; order.len()];
    for (k, &o) in order.iter().enumerate() {
        inv[o as usize] = k as u32;
    }
    inv
}

/// `v` with its blocks of `per` entries (one block per particle) in the order `order`.
pub fn permuted<T: Copy>(v: &[T], order: &[u32], per: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(v.len());
    for &o in order {
        let b = o as usize * per;
        out.extend_from_slice(&v[b..b + per]);
    }
    out
}

/// The order in which to store particles at `pos(0)`, …, `pos(n − 1)`: the Morton curve over
/// cells of width ≥ `width`, ties in the original order, as `spatial_order` with one label.
/// Sorts one u64 per particle (the key above the index), in place: renumbering a running
/// system at N = 10⁷ should not hold much more than the system itself. Where key and index
/// would not fit 64 bits (beyond N ≈ 10⁸ at low density) the cells are made coarser.
pub fn morton_order(n: usize, pos: impl Fn(usize) -> Vec3, l: f64, width: f64) -> Vec<u32> {
    let index_bits = usize::BITS - n.saturating_sub(1).leading_zeros();
    let bits = key_bits(l, width).min((64 - index_bits) / 3);
    let mut keyed: Vec<u64> = (0..n)
        .map(|k| morton_key(pos(k), l, bits) << index_bits | k as u64)
        .collect();
    keyed.sort_unstable();
    let mask = (1u64 << index_bits) - 1;
    keyed.into_iter().map(|x| (x & mask) as u32).collect()
}

/// `order` regrouped by size class, the largest diameter first, each class keeping the
/// relative order `order` gives it (a stable sort), so that equal sizes stay interleaved.
/// With cell grids every size class lists its members in a grid of its own, which its scans
/// walk apart from the others'. Spread through the per-particle arrays, a mixture's rarer
/// large spheres took a line of their own in each (a cell link is 8 B, among seven small
/// spheres' at σ1/σ2 = 4); grouped, their links (123 kB at N = 10⁶) share lines and stay in
/// cache, and their records lie together. At N = 10⁶, σ1/σ2 = 4,
/// φ = 0.2, in both orders of an in-process alternation: 1.042 and 1.058 times as fast
/// (docs/PERFORMANCE.md, fortieth session).
pub fn group_by_size(order: &mut [u32], diameter: impl Fn(usize) -> f64) {
    order.sort_by(|&a, &b| diameter(b as usize).total_cmp(&diameter(a as usize)));
}

/// One step of a permutation carried out in place, cycle by cycle (`cycle_moves`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Move {
    /// Put entry `k` aside: it is the first of its cycle to be overwritten.
    Save(usize),
    /// Entry `to` takes entry `from`.
    Copy { to: usize, from: usize },
    /// Entry `k` takes the one put aside.
    Restore(usize),
}

/// The moves that turn an array into `permuted(array, order, 1)` in place: for each cycle of
/// `order`, its first entry put aside, each entry filled from the one `order` names, and the
/// last from the one put aside. One bit of scratch per entry: renumbering at large N then
/// needs no second copy of any array.
pub fn cycle_moves(order: &[u32], mut op: impl FnMut(Move)) {
    let n = order.len();
    let mut done = vec![0u64; n.div_ceil(64)];
    for k in 0..n {
        if (done[k >> 6] >> (k & 63)) & 1 != 0 {
            continue;
        }
        let mut j = k;
        let mut from = order[j] as usize;
        done[k >> 6] |= 1 << (k & 63);
        if from == k {
            continue;
        }
        op(Move::Save(k));
        while from != k {
            op(Move::Copy { to: j, from });
            j = from;
            done[j >> 6] |= 1 << (j & 63);
            from = order[j] as usize;
        }
        op(Move::Restore(j));
    }
}

/// `v` replaced by `permuted(v, order, per)`, in place (`cycle_moves`).
pub fn permute_in_place<T: Copy>(v: &mut [T], order: &[u32], per: usize) {
    assert_eq!(v.len(), order.len() * per, "one block of {per} per particle");
    let mut aside: Vec<T> = Vec::with_capacity(per);
    cycle_moves(order, |m| match m {
        Move::Save(k) => {
            aside.clear();
            aside.extend_from_slice(&v[k * per..(k + 1) * per]);
        }
        Move::Copy { to, from } => v.copy_within(from * per..(from + 1) * per, to * per),
        Move::Restore(k) => v[k * per..(k + 1) * per].copy_from_slice(&aside),
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn morton_keys_interleave_the_axes() {
        // Cell (x, y, z) = (1, 0, 0) → bit 0; (0, 1, 0) → bit 1; (0, 0, 1) → bit 2.
        let l = 8.0;
        assert_eq!(morton_key([1.5, 0.5, 0.5], l, 3), 1);
        assert_eq!(morton_key([0.5, 1.5, 0.5], l, 3), 2);
        assert_eq!(morton_key([0.5, 0.5, 1.5], l, 3), 4);
        assert_eq!(morton_key([7.5, 7.5, 7.5], l, 3), 511);
        assert_eq!(spread3(0x1f_ffff).count_ones(), 21);
    }

    #[test]
    fn order_is_a_permutation_grouped_by_label() {
        let labels = [0, 0, 0, 1, 1];
        let pos = [
            [3.0, 3.0, 3.0],
            [0.1, 0.1, 0.1],
            [2.0, 0.1, 0.1],
            [3.5, 3.5, 3.5],
            [0.2, 0.2, 0.2],
        ];
        let order = spatial_order(&labels, &pos, 4.0, 1.0);
        assert_eq!(order, vec![1, 2, 0, 4, 3]);
    }

    #[test]
    fn grouping_by_size_keeps_each_class_in_order() {
        let diameter = [1.0, 4.0, 1.0, 2.0, 4.0, 1.0, 2.0];
        let mut order = vec![6, 5, 4, 3, 2, 1, 0];
        group_by_size(&mut order, |k| diameter[k]);
        assert_eq!(order, vec![4, 1, 6, 3, 5, 2, 0]);
        // One size: the order is left as it was.
        let mut order = vec![2, 0, 1];
        group_by_size(&mut order, |_| 1.0);
        assert_eq!(order, vec![2, 0, 1]);
    }

    #[test]
    fn morton_order_is_the_one_label_spatial_order() {
        let pos: Vec<Vec3> = (0..500)
            .map(|k| {
                let f = |a: u64| ((k as u64 * a) % 997) as f64 / 997.0 * 9.0;
                [f(37), f(101), f(613)]
            })
            .collect();
        let labels = vec![0; pos.len()];
        assert_eq!(
            morton_order(pos.len(), |k| pos[k], 9.0, 1.0),
            spatial_order(&labels, &pos, 9.0, 1.0)
        );
    }

    #[test]
    fn permutation_in_place_is_the_copy() {
        // Cycles of length 1, 2 and 5, in blocks of one and of three entries.
        let order = [0u32, 2, 1, 4, 5, 6, 7, 3];
        let v: Vec<u32> = (0..8).map(|k| 10 * k).collect();
        let mut w = v.clone();
        permute_in_place(&mut w, &order, 1);
        assert_eq!(w, permuted(&v, &order, 1));
        let v: Vec<u32> = (0..24).collect();
        let mut w = v.clone();
        permute_in_place(&mut w, &order, 3);
        assert_eq!(w, permuted(&v, &order, 3));
    }
}
