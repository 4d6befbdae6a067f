//! A wide cover's occupied cells, listed once for two uses (`CellList::scan_wide`).
//!
//! A big sphere's full scan reads its small partners in a wide cover of the fine grid (the 251
//! cells of a 7³ block at σ1/σ2 = 4, ~47 of them occupied), whose occupied cells it first
//! lists from the occupancy bits (`CellList::occupied_wide`). At large N stage three of asking
//! ahead lists the same cover an event before the scan, to ask for the first members of its
//! cells (`CellList::prefetch_wide_members`): two listings of ~4 800 instructions each, 8.7 %
//! of the σ1/σ2 = 4 mixture's instructions at N = 2.5 × 10⁵ (callgrind, docs/PERFORMANCE.md,
//! forty-fifth session). Stage three's listing is kept here with the number of occupancy flips
//! (a cell becoming empty or occupied, `FlipLog`) at that time; the scan takes it if no cell of
//! its cover has flipped since, so that it offers exactly the cells a listing of its own would,
//! in the same order.

/// Cells a kept listing holds at most (a cover with more is listed again by its scan).
pub const CAP: usize = 192;
/// Flips the log remembers: a listing older than this many flips is not used.
const RING: usize = 16;
/// Listings kept: stage three makes one or two an event (an event's particle and its
/// partner), which their scans read an event later.
const SLOTS: usize = 4;

/// The last `RING` occupancy flips, as (grid, cell index), and how many there have been.
#[derive(Clone, Debug)]
pub struct FlipLog {
    count: u64,
    ring: [(u32, u32); RING],
}

impl Default for FlipLog {
    fn default() -> Self {
        Self::new()
    }
}

impl FlipLog {
    pub fn new() -> Self {
        FlipLog {
            count: 0,
            ring: [(0, 0); RING],
        }
    }

    /// Cell `cell` of grid `grid` has become empty or occupied.
    #[inline(always)]
    pub fn push(&mut self, grid: usize, cell: usize) {
        self.ring[self.count as usize % RING] = (grid as u32, cell as u32);
        self.count += 1;
    }

    /// Flips so far.
    #[inline(always)]
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Whether none of the flips since the count was `stamp` is of a cell for which
    /// `inside(grid, cell)` holds; false if the log no longer holds them all.
    #[inline]
    pub fn none_since(&self, stamp: u64, mut inside: impl FnMut(usize, usize) -> bool) -> bool {
        self.count - stamp <= RING as u64
            && (stamp..self.count).all(|k| {
                let (g, c) = self.ring[k as usize % RING];
                !inside(g as usize, c as usize)
            })
    }
}

/// What a listing was made for: the grid, the scan's shape (both as indices in the cell
/// list's arrays) and the cover.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Key {
    pub grid: usize,
    pub shape: usize,
    pub cover: [[i32; 2]; 3],
}

/// One cover's occupied cells as `CellList::occupied_wide` lists them: their indices,
/// offsets in the cover and packed homes.
#[derive(Clone, Debug)]
pub struct Listing {
    key: Key,
    /// `FlipLog::count` when listed.
    stamp: u64,
    /// False while unused, or if the cover had more than `CAP` occupied cells.
    whole: bool,
    n: usize,
    cells: [u32; CAP],
    offs: [u32; CAP],
    homes: [u32; CAP],
}

impl Listing {
    /// Append a batch of the listing.
    #[inline]
    pub fn append(&mut self, cells: &[u32], offs: &[u32], homes: &[u32]) {
        let (n, m) = (self.n, cells.len());
        if n + m > CAP {
            self.whole = false;
            return;
        }
        self.cells[n..n + m].copy_from_slice(cells);
        self.offs[n..n + m].copy_from_slice(offs);
        self.homes[n..n + m].copy_from_slice(homes);
        self.n = n + m;
    }

    /// `FlipLog::count` when it was listed.
    #[inline(always)]
    pub fn stamp(&self) -> u64 {
        self.stamp
    }

    /// The cells, offsets and homes, at most `len` at a time.
    pub fn chunks(&self, len: usize) -> impl Iterator<Item = (&[u32], &[u32], &[u32])> {
        let n = self.n;
        self.cells[..n]
            .chunks(len)
            .zip(self.offs[..n].chunks(len))
            .zip(self.homes[..n].chunks(len))
            .map(|((c, o), h)| (c, o, h))
    }
}

/// The last `SLOTS` listings, the oldest replaced first.
#[derive(Clone, Debug)]
pub struct WideCache {
    slots: Vec<Listing>,
    next: usize,
}

impl WideCache {
    /// No listings yet (nor memory for them: a grid of one size has no wide covers).
    pub fn new() -> Self {
        WideCache {
            slots: Vec::new(),
            next: 0,
        }
    }

    /// A slot for a new listing of `key` at flip count `stamp`, to be filled by `append`.
    #[inline]
    pub fn start(&mut self, key: Key, stamp: u64) -> &mut Listing {
        if self.slots.is_empty() {
            let empty = Listing {
                key,
                stamp,
                whole: false,
                n: 0,
                cells: [0; CAP],
                offs: [0; CAP],
                homes: [0; CAP],
            };
            self.slots = vec![empty; SLOTS];
        }
        let s = &mut self.slots[self.next];
        self.next = (self.next + 1) % SLOTS;
        (s.key, s.stamp, s.whole, s.n) = (key, stamp, true, 0);
        s
    }

    /// The newest whole listing of `key`.
    #[inline]
    pub fn find(&self, key: &Key) -> Option<&Listing> {
        let n = self.slots.len();
        (1..=n)
            .map(|k| &self.slots[(self.next + n - k) % n])
            .find(|s| s.whole && s.key == *key)
    }

    pub fn memory_bytes(&self) -> usize {
        self.slots.capacity() * std::mem::size_of::<Listing>()
    }
}

impl Default for WideCache {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_log_tells_flips_inside_from_outside_and_forgets_old_ones() {
        let mut log = FlipLog::new();
        let stamp = log.count();
        log.push(0, 5);
        log.push(1, 7);
        assert!(log.none_since(stamp, |g, c| g == 0 && c == 6));
        assert!(!log.none_since(stamp, |g, c| g == 1 && c == 7));
        assert!(log.none_since(log.count(), |_, _| true));
        for k in 0..RING {
            log.push(0, 100 + k);
        }
        // The two before are no longer held: nothing can be said.
        assert!(!log.none_since(stamp, |_, _| false));
    }

    #[test]
    fn a_listing_is_found_whole_or_not_at_all() {
        let mut cache = WideCache::new();
        assert_eq!(cache.memory_bytes(), 0);
        let key = Key {
            grid: 0,
            shape: 3,
            cover: [[1, 7], [2, 8], [3, 9]],
        };
        let l = cache.start(key, 4);
        l.append(&[1, 2], &[3, 4], &[5, 6]);
        l.append(&[7], &[8], &[9]);
        let found = cache.find(&key).expect("kept");
        assert_eq!(found.stamp(), 4);
        let all: Vec<_> = found.chunks(2).collect();
        assert_eq!(all[0], (&[1, 2][..], &[3, 4][..], &[5, 6][..]));
        assert_eq!(all[1], (&[7][..], &[8][..], &[9][..]));
        assert!(cache.find(&Key { shape: 4, ..key }).is_none());
        // Too many cells: not kept.
        let l = cache.start(key, 5);
        l.append(&[0; CAP], &[0; CAP], &[0; CAP]);
        l.append(&[1], &[1], &[1]);
        assert_eq!(cache.find(&key).map(Listing::stamp), Some(4), "the older whole listing");
        // Replaced after SLOTS newer ones.
        for s in 0..SLOTS as u64 {
            cache.start(Key { grid: 1, ..key }, 10 + s);
        }
        assert!(cache.find(&key).is_none());
    }
}
