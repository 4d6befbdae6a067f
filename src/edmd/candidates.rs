//! Collision candidates: what a prediction keeps of the pairs it tested.
//!
//! A scan over a particle's partners ranks the contact times offered to it (`Ranking`): cell
//! scans keep the earliest (`Candidate`), list scans the two earliest (`TwoCandidates`), so
//! that a first candidate gone stale (its partner collided with someone else) is replaced by
//! the second without a new scan when the second is still valid. A list re-scan is a full
//! prediction, and the second candidate pays there; in cell scans the longer chain of
//! dependent selects of a two-place ranking cost more than the re-scans it saves
//! (docs/PERFORMANCE.md, sixth session). `CandidateTable` holds one or two per particle.

use super::ordering::permute_in_place;
use super::particles::{prefetch_at, select_f64};

/// Partner of an absent candidate.
pub const NO_PARTNER: u32 = u32::MAX;

/// A collision candidate of a particle: time, partner, and the partner's event counter at the
/// prediction (the event is stale if the counter has moved); absent at +∞ with partner
/// `NO_PARTNER`.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(16))]
pub struct Candidate {
    pub t: f64,
    pub partner: u32,
    pub count: u32,
}

impl Candidate {
    pub const NONE: Candidate = Candidate {
        t: f64::INFINITY,
        partner: NO_PARTNER,
        count: 0,
    };

    /// A second place whose candidate is not known: the last scan's second was promoted to
    /// first (`World::predict_after_stale`), and the scan's later pairs, one of which is now
    /// the second earliest, were not kept. Unlike `NONE` (the scan had no second pair), it
    /// cannot stand for the second place of a ranking it is merged into (`is_some` is false,
    /// so `Ranking::merge` passes over it).
    pub const UNKNOWN: Candidate = Candidate {
        t: f64::NEG_INFINITY,
        partner: NO_PARTNER,
        count: 0,
    };

    #[inline]
    pub fn is_some(&self) -> bool {
        self.partner != NO_PARTNER
    }

    #[inline]
    pub fn is_unknown(&self) -> bool {
        self.partner == NO_PARTNER && self.t == f64::NEG_INFINITY
    }
}

/// How a scan ranks the candidates offered to it.
pub trait Ranking: Copy {
    const NONE: Self;
    /// Keep t if it ranks. Without branches: whether a candidate is a hit, and where it
    /// ranks, is unpredictable.
    fn offer(&mut self, t: f64, partner: u32, count: u32);
    /// A candidate changes the ranking only if it is earlier than this.
    fn bar(&self) -> f64;
    /// Add a candidate of another scan (of other partners).
    #[inline]
    fn merge(&mut self, o: &Candidate) {
        if o.is_some() {
            self.offer(o.t, o.partner, o.count);
        }
    }
}

impl Ranking for Candidate {
    const NONE: Self = Candidate::NONE;

    #[inline(always)]
    fn offer(&mut self, t: f64, partner: u32, count: u32) {
        use std::hint::select_unpredictable as sel;
        let first = t < self.t;
        self.t = select_f64(first, t, self.t);
        self.partner = sel(first, partner, self.partner);
        self.count = sel(first, count, self.count);
    }

    #[inline(always)]
    fn bar(&self) -> f64 {
        self.t
    }
}

/// The two earliest candidates, earliest first.
#[derive(Clone, Copy, Debug)]
pub struct TwoCandidates {
    pub first: Candidate,
    pub second: Candidate,
}

impl Ranking for TwoCandidates {
    const NONE: Self = TwoCandidates {
        first: Candidate::NONE,
        second: Candidate::NONE,
    };

    #[inline(always)]
    fn offer(&mut self, t: f64, partner: u32, count: u32) {
        use std::hint::select_unpredictable as sel;
        let (a, b) = (&mut self.first, &mut self.second);
        let (first, second) = (t < a.t, t < b.t);
        // The second place: the old first if t beats it, else t if it beats the old second.
        b.t = select_f64(first, a.t, select_f64(second, t, b.t));
        b.partner = sel(first, a.partner, sel(second, partner, b.partner));
        b.count = sel(first, a.count, sel(second, count, b.count));
        a.t = select_f64(first, t, a.t);
        a.partner = sel(first, partner, a.partner);
        a.count = sel(first, count, a.count);
    }

    #[inline(always)]
    fn bar(&self) -> f64 {
        self.second.t
    }
}

/// The candidates of every particle, `per` (1 or 2) each, in one array: with two, a
/// particle's pair starts on a 32-byte boundary, so that it is one cache line, not two. (The
/// alignment is a matter of speed only: a clone, whose array sits elsewhere, works the same.)
/// A world's table has two places exactly when it uses neighbour lists, fixed when it is
/// made; only the list code asks for the second place.
#[derive(Clone, Debug)]
pub struct CandidateTable {
    data: Vec<Candidate>,
    /// Entries before particle 0's (0 or 1), to reach a 32-byte boundary.
    off: usize,
    per: usize,
}

impl CandidateTable {
    /// n particles, all without candidates; `two`: keep a second candidate each.
    pub fn new(n: usize, two: bool) -> Self {
        let per = if two { 2 } else { 1 };
        let data = vec![Candidate::NONE; n * per + per - 1];
        // Candidates are 16-byte aligned: at most one entry to skip.
        let off = if two { (data.as_ptr() as usize) % 32 / 16 } else { 0 };
        CandidateTable { data, off, per }
    }

    #[inline(always)]
    pub fn first(&self, i: usize) -> &Candidate {
        &self.data[self.off + i * self.per]
    }

    /// Ask for particle i's candidates ahead of use (`particles::prefetch_at`).
    #[inline(always)]
    pub fn prefetch<const AHEAD: bool>(&self, i: usize) {
        prefetch_at::<AHEAD, _>(&self.data, self.off + i * self.per);
    }

    /// Particle i's second candidate (absent without a second place).
    #[inline(always)]
    pub fn second(&self, i: usize) -> Candidate {
        if self.per == 2 {
            self.data[self.off + 2 * i + 1]
        } else {
            Candidate::NONE
        }
    }

    #[inline(always)]
    pub fn set_first(&mut self, i: usize, c: Candidate) {
        self.data[self.off + i * self.per] = c;
    }

    #[inline(always)]
    pub fn set_second(&mut self, i: usize, c: Candidate) {
        debug_assert_eq!(self.per, 2, "a table without a second place");
        self.data[self.off + 2 * i + 1] = c;
    }

    /// Particle `order[k]` becomes k (`inv` the inverse), partners renamed.
    pub fn renumber(&mut self, order: &[u32], inv: &[u32]) {
        let n = order.len();
        let mine = &mut self.data[self.off..self.off + n * self.per];
        permute_in_place(mine, order, self.per);
        for c in mine.iter_mut().filter(|c| c.is_some()) {
            c.partner = inv[c.partner as usize];
        }
    }

    /// Multiply every time by `f` (exact for a power of two).
    pub fn scale_times(&mut self, f: f64) {
        for c in &mut self.data {
            c.t *= f;
        }
    }

    pub fn memory_bytes(&self) -> usize {
        self.data.capacity() * std::mem::size_of::<Candidate>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both rankings against sorting: the earliest (and second earliest) of a sequence of
    /// offers, ties kept by the earlier offer.
    #[test]
    fn rankings_match_sorting() {
        let times = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0, 5.0, 3.0, 0.5, 8.0];
        for n in 0..=times.len() {
            let (mut one, mut two) = (Candidate::NONE, TwoCandidates::NONE);
            for (k, &t) in times[..n].iter().enumerate() {
                one.offer(t, k as u32, 10 + k as u32);
                two.offer(t, k as u32, 10 + k as u32);
            }
            let mut sorted: Vec<(f64, usize)> = times[..n].iter().copied().zip(0..).collect();
            sorted.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let want = |r: usize| {
                sorted
                    .get(r)
                    .map_or((f64::INFINITY, NO_PARTNER), |&(t, k)| (t, k as u32))
            };
            assert_eq!((one.t, one.partner), want(0), "n = {n}");
            assert_eq!((two.first.t, two.first.partner), want(0), "n = {n}");
            assert_eq!((two.second.t, two.second.partner), want(1), "n = {n}");
            if one.is_some() {
                assert_eq!(one.count, 10 + one.partner);
            }
        }
    }

    #[test]
    fn table_pairs_are_aligned_and_renumbered() {
        for two in [false, true] {
            let mut t = CandidateTable::new(5, two);
            for i in 0..5 {
                let c = |k: u32| Candidate {
                    t: i as f64 + 0.5 * k as f64,
                    partner: (i as u32 + 1 + k) % 5,
                    count: k,
                };
                t.set_first(i, c(0));
                if two {
                    t.set_second(i, c(1));
                    assert_eq!(
                        t.first(i) as *const Candidate as usize % 32,
                        0,
                        "pair {i} on a 32-byte boundary"
                    );
                }
            }
            // Reverse the numbering.
            let order: Vec<u32> = (0..5).rev().collect();
            t.renumber(&order, &order);
            for k in 0..5 {
                if two {
                    assert_eq!(
                        t.first(k) as *const Candidate as usize % 32,
                        0,
                        "renumbered pair {k} aligned"
                    );
                }
                let old = 4 - k;
                assert_eq!(t.first(k).t, old as f64);
                assert_eq!(t.first(k).partner, 4 - (old as u32 + 1) % 5);
                if two {
                    assert_eq!(t.second(k).t, old as f64 + 0.5);
                    assert_eq!(t.second(k).partner, 4 - (old as u32 + 2) % 5);
                } else {
                    assert!(!t.second(k).is_some());
                }
            }
        }
    }
}
