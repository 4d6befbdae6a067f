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
}
