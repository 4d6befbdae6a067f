//! A global allocator that asks Linux for transparent huge pages (2 MiB) for large blocks.
//!
//! An event touches records, candidates, calendar nodes and cells of particles scattered
//! through arrays of hundreds of megabytes at N = 10⁶: with 4 KiB pages nearly every such
//! access also misses the TLB. Where transparent huge pages are in `madvise` mode (as on this
//! project's machines: `/sys/kernel/mm/transparent_hugepage/enabled`), a block gets them only
//! if asked with `madvise(MADV_HUGEPAGE)` before its pages are first touched. Everything else
//! is the system allocator's. Measured in docs/PERFORMANCE.md ("Fifth session").

use std::alloc::{GlobalAlloc, Layout, System};

/// Blocks from this size are advised. Only the aligned 2 MiB stretches inside a block can
/// become huge pages, so a block much smaller than that gains nothing.
pub const HUGE_FROM: usize = 1 << 20;

/// The system allocator, with large blocks advised to use huge pages.
pub struct HugePageAlloc;

/// Advise the whole pages inside the block [p, p + len) to use huge pages. Best effort: an
/// error (no THP support, another page size) leaves the block as it is.
#[inline]
fn advise(p: *mut u8, len: usize) {
    #[cfg(target_os = "linux")]
    {
        const PAGE: usize = 4096;
        let start = (p as usize).next_multiple_of(PAGE);
        let end = (p as usize + len) & !(PAGE - 1);
        if end > start {
            // SAFETY: madvise with MADV_HUGEPAGE only changes how the kernel backs the pages
            // of [start, end), which lie inside a block this allocator just handed out; their
            // contents and validity do not change, and a failure is harmless.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (p, len);
}

/// Have glibc's malloc map every block of `HUGE_FROM` or more on its own and unmap it when it
/// is freed. By default the threshold starts at 128 KiB and rises to the size of each mapped
/// block freed (up to 32 MiB), so after the set-up frees its arrays, blocks of up to that size
/// come from the heap instead, where freed ones stay resident: at N = 10⁶ the peak memory of
/// `granmix bench` then stood 40–60 B per particle above the engine's arrays. Call it before
/// any large allocation (first thing in `main`); elsewhere than glibc it does nothing.
pub fn unmap_large_blocks_on_free() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets a tuning parameter of the allocator; called at start-up, before
    // other threads exist, it races with no allocation. A failure (0) leaves the default.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, HUGE_FROM as libc::c_int);
    }
}

// SAFETY: every call is passed on to `System` unchanged; `advise` does not touch the memory.
unsafe impl GlobalAlloc for HugePageAlloc {
    #[inline]
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc(layout);
        if layout.size() >= HUGE_FROM && !p.is_null() {
            advise(p, layout.size());
        }
        p
    }

    #[inline]
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc_zeroed(layout);
        if layout.size() >= HUGE_FROM && !p.is_null() {
            advise(p, layout.size());
        }
        p
    }

    #[inline]
    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        System.dealloc(p, layout)
    }

    #[inline]
    unsafe fn realloc(&self, p: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let q = System.realloc(p, layout, new_size);
        if new_size >= HUGE_FROM && !q.is_null() {
            advise(q, new_size);
        }
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The wrapper hands out what the system allocator would: aligned, zeroed when asked, a
    /// reallocation of an advised block keeps its contents, and small blocks work as before.
    #[test]
    fn large_blocks_behave_as_the_system_allocator() {
        let a = HugePageAlloc;
        // SAFETY: every block is used within the layout it was allocated with and freed once.
        unsafe {
            let layout = Layout::from_size_align(HUGE_FROM + 12_345, 64).unwrap();
            let p = a.alloc_zeroed(layout);
            assert!(!p.is_null());
            assert_eq!(p as usize % 64, 0);
            let s = std::slice::from_raw_parts_mut(p, layout.size());
            assert!(s.iter().all(|&b| b == 0));
            for (k, b) in s.iter_mut().enumerate() {
                *b = (k % 251) as u8;
            }
            let big = 3 * HUGE_FROM;
            let q = a.realloc(p, layout, big);
            assert!(!q.is_null());
            let s = std::slice::from_raw_parts(q, layout.size());
            assert!(s.iter().enumerate().all(|(k, &b)| b == (k % 251) as u8));
            a.dealloc(q, Layout::from_size_align(big, 64).unwrap());
            let small = Layout::from_size_align(100, 8).unwrap();
            let r = a.alloc(small);
            assert!(!r.is_null());
            a.dealloc(r, small);
        }
    }
}
