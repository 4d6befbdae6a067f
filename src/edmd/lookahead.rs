//! Which events come next: hints for asking ahead (`World::step`).
//!
//! At large N an event waits on a chain of cache misses (its particle's record, then its
//! cells' list heads, then their members' records). `World::step` asks for each link of the
//! chain of a later event while this one runs, so it needs to know the next few events'
//! particles. The calendar gives them in bulk (`Calendar::upcoming`): about `TARGET` entries
//! at once, sorted here by time, and consumed one per event. They are hints only: an entry
//! whose particle was predicted again since, or an event that entered the calendar after the
//! walk, only makes a prefetch useless or missing, never changes what the engine does.
//!
//! Why in bulk: a tournament tree gives its k earliest entries for about one walk of its
//! depth each however they are found (docs/PERFORMANCE.md, twentieth session); a walk that
//! collects ~47 entries at once reads only the cached upper levels, about three groups per
//! entry. The events' sequence recorded in one run and replayed as the hints of a second
//! (the same events) showed what knowing the next four events is worth at N = 10⁶: 1.15–1.30
//! times the speed of the earlier lookahead, which knew the next two (twenty-fifth session).

use super::calendar::{Calendar, UpcomingScratch};

/// Entries a refill aims at (it accepts from half to four times as many; ~47 on average at
/// N = 10⁶).
const TARGET: usize = 32;

/// The next events' particles, in time order, from the calendar's upcoming entries.
#[derive(Clone, Debug, Default)]
pub struct Lookahead {
    /// Entries (time, particle) in time order.
    hints: Vec<(f64, u32)>,
    /// The next event's entry in `hints`.
    pos: usize,
    /// Width in time of the last refill's window, adapted so that it holds about `TARGET`.
    window: f64,
    scratch: UpcomingScratch,
    counts: Vec<u32>,
}

impl Lookahead {
    /// Forget every hint (particles renumbered, or times rescaled by `f`).
    pub fn clear(&mut self, f: f64) {
        self.hints.clear();
        self.pos = 0;
        self.window *= f;
    }

    /// The event of particle i at time t is being processed: step past its entry and, if the
    /// event is a collision with j (else j = i), past j's at the same place, and refill if
    /// fewer than `depth` later entries are left.
    #[inline]
    pub fn pass<C: Calendar>(&mut self, calendar: &C, i: usize, j: usize, t: f64, depth: usize) {
        let mut pos = self.pos;
        // Entries before t were events that did not come (their particles predicted again).
        while pos < self.hints.len() && self.hints[pos].0 < t {
            pos += 1;
        }
        for _ in 0..2 {
            if pos < self.hints.len() && (self.hints[pos].1 == i as u32 || self.hints[pos].1 == j as u32) {
                pos += 1;
            }
        }
        if pos + depth > self.hints.len() {
            self.refill(calendar, t);
            pos = usize::from(self.hints.first().is_some_and(|h| h.1 == i as u32));
        }
        self.pos = pos;
    }

    /// Drop the k-th next entry (a collision's partner's, which the collision puts off). Rare
    /// enough for a move of the entries after it: partners' entries put off while among the
    /// hints were ~6 % of the events at N = 10⁶, φ = 0.1 (a scratch count).
    #[inline(never)]
    pub fn drop_next(&mut self, k: usize) {
        self.hints.remove(self.pos + k - 1);
    }

    /// The particle of the k-th next event (k ≥ 1), if known.
    #[inline(always)]
    pub fn next(&self, k: usize) -> Option<usize> {
        self.hints.get(self.pos + k - 1).map(|h| h.1 as usize)
    }

    /// About `TARGET` entries from t on, in time order.
    fn refill<C: Calendar>(&mut self, calendar: &C, t: f64) {
        if self.window <= 0.0 || self.window.is_nan() {
            self.window = f64::MIN_POSITIVE.max(t.abs() * f64::EPSILON);
        }
        // The window doubles from a tiny one at the start, then adapts by a quarter.
        for _ in 0..1100 {
            if !calendar.upcoming(t + self.window, &mut self.scratch) {
                self.hints.clear();
                return;
            }
            let n = self.scratch.entries().len();
            if n < TARGET / 2 && self.window < f64::MAX / 4.0 {
                self.window *= 2.0;
            } else if n > 4 * TARGET {
                self.window *= 0.5;
            } else {
                if n > 2 * TARGET {
                    self.window *= 0.75;
                } else if n < TARGET {
                    self.window *= 1.25;
                }
                break;
            }
        }
        // Finite, so that it can shrink again once more events are near.
        self.window = self.window.min(f64::MAX / 4.0);
        self.sort(t);
    }

    /// The calendar's entries into `hints`, in time order: a counting sort into buckets a
    /// fraction of the window wide (up to one entry each on average), then an insertion sort,
    /// which finds them nearly in order (a general sort cost 3 % of the run at N = 10⁶).
    fn sort(&mut self, t: f64) {
        let found = self.scratch.entries();
        let n = found.len();
        let nb = n.next_power_of_two().max(2);
        // Buckets over the entries' own span, not the window: where the tree has fewer than
        // `TARGET / 2` blocks (N < 1 024, asking ahead switched on), no window holds enough and
        // it grows to f64::MAX / 4, and nb / window made the products subnormal, each a
        // microcode assist (the sort was then 15 % of the run; docs/PERFORMANCE.md,
        // twenty-seventh session).
        let span = found.iter().fold(0.0f64, |m, h| m.max(h.0 - t));
        let scale = if span > 0.0 { nb as f64 / span } else { 0.0 };
        let bucket = |h: &(f64, u32)| (((h.0 - t) * scale) as usize).min(nb - 1);
        self.counts.clear();
        self.counts.resize(nb, 0);
        for h in found {
            self.counts[bucket(h)] += 1;
        }
        // Each bucket's start, the running sum kept in a register (a sum through memory waits
        // on a store each step: it was most of the sort).
        let mut start = 0;
        for c in &mut self.counts {
            (*c, start) = (start, start + *c);
        }
        self.hints.clear();
        self.hints.resize(n, (0.0, 0));
        for h in found {
            let b = bucket(h);
            self.hints[self.counts[b] as usize] = *h;
            self.counts[b] += 1;
        }
        let h = &mut self.hints;
        for k in 1..h.len() {
            let x = h[k];
            let mut j = k;
            while j > 0 && h[j - 1].0 > x.0 {
                h[j] = h[j - 1];
                j -= 1;
            }
            h[j] = x;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edmd::calendar::TournamentTree;
    use rand::{Rng, SeedableRng};

    #[test]
    fn a_collisions_partner_entry_is_passed_over_or_dropped() {
        // A collision held twice, as the entries of both its particles at one time (100 and
        // 2000, in different 64-particle blocks, so that the walk finds both): the event of
        // either passes both, and a partner's entry dropped ahead of time is gone.
        let n = 4096;
        let mut a = TournamentTree::with_len(n);
        for k in 0..n {
            a.set(k, 1.0 + k as f64);
        }
        a.set(7, 0.25);
        a.set(100, 0.5);
        a.set(2000, 0.5);
        // The next entries after 7's: 100 and 2000, then block 2's earliest, 128.
        let pair = |h: &Lookahead| {
            let mut p = [h.next(1), h.next(2)];
            p.sort();
            p
        };
        let mut ahead = Lookahead::default();
        ahead.pass(&a, 7, 7, 0.25, 4);
        assert_eq!(pair(&ahead), [Some(100), Some(2000)]);
        assert_eq!(ahead.next(3), Some(128));
        let mut dropped = ahead.clone();
        a.set(7, 3000.0);
        let (i, t) = a.min();
        // The pair's other particle (100 + 2000 = 2100), whichever the calendar gave first.
        let j = 2100 - i;
        ahead.pass(&a, i, j, t, 4);
        assert_eq!(ahead.next(1), Some(128));
        dropped.drop_next(2);
        assert_eq!(dropped.next(2), Some(128));
        assert!([Some(100), Some(2000)].contains(&dropped.next(1)));
    }

    #[test]
    fn hints_follow_the_events_as_the_engine_runs_them() {
        // Events as the engine runs them: the earliest entry moved to a later time. The hints
        // for the next four events are checked against the events that came. An entry is
        // missing when another of its 64-particle block falls in the same window, p ≈ 63 ×
        // 47 / n per entry (0.6 % at n = 5 × 10⁵), and a missing one spoils the hints of the
        // up to four events before it: about 2.5 p of them wrong, so well over 95 % right.
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(7);
        let n = 500_000;
        let mut a = TournamentTree::with_len(n);
        for k in 0..n {
            a.set(k, rng.gen_range(0.0..1.0));
        }
        let mut ahead = Lookahead::default();
        let (mut seq, mut hinted) = (Vec::new(), Vec::new());
        for _ in 0..200_000 {
            let (i, t) = a.min();
            ahead.pass(&a, i, i, t, 4);
            seq.push(i);
            hinted.push([1, 2, 3, 4].map(|k| ahead.next(k)));
            a.set(i, t + rng.gen_range(0.0..2.0));
        }
        let (mut right, mut all) = (0, 0);
        for (e, h) in hinted.iter().enumerate().take(seq.len() - 4) {
            for k in 0..4 {
                all += 1;
                right += usize::from(h[k] == Some(seq[e + 1 + k]));
            }
        }
        let share = right as f64 / all as f64;
        assert!(share > 0.95, "{share} of the hints right");
    }
}
