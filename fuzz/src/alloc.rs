//! A counting global allocator: it tracks the bytes live, and an allocation that
//! would take them past [`LIMIT`] is reported as out-of-memory (the input that did
//! it is saved by the engine's hook) and the process aborted, as AFL++ or libFuzzer
//! would with `-m` / `-rss_limit_mb`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Most bytes live at once: 2 GiB, far above any valid input's needs (the
/// largest map a harness loads is a few MB) and below the machine's memory.
pub const LIMIT: usize = 2 << 30;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static TRIPPED: AtomicBool = AtomicBool::new(false);
/// Called once when the limit is hit, before the abort (the engine saves the input).
static ON_LIMIT: std::sync::OnceLock<fn(usize)> = std::sync::OnceLock::new();

pub struct Counting;

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Bytes live now.
pub fn live() -> usize {
    LIVE.load(Ordering::Relaxed)
}

/// Highest [`live`] since the last [`reset_peak`].
pub fn peak() -> usize {
    PEAK.load(Ordering::Relaxed)
}

pub fn reset_peak() {
    PEAK.store(live(), Ordering::Relaxed);
}

/// What to do when the limit is hit (given the size asked for); set once.
pub fn on_limit(hook: fn(usize)) {
    let _ = ON_LIMIT.set(hook);
}

/// Abort if `size` more bytes would pass the limit.
fn check(size: usize) {
    let live = LIVE.load(Ordering::Relaxed);
    if live.saturating_add(size) <= LIMIT || TRIPPED.swap(true, Ordering::SeqCst) {
        // Under the limit, or already reporting (let the report allocate).
        return;
    }
    if let Some(hook) = ON_LIMIT.get() {
        hook(size);
    }
    eprintln!("fuzz: out of memory: {size} bytes asked with {live} live (limit {LIMIT})");
    std::process::abort();
}

fn add(size: usize) {
    let now = LIVE.fetch_add(size, Ordering::Relaxed) + size;
    PEAK.fetch_max(now, Ordering::Relaxed);
}

// SAFETY: every call forwards to `System` with the caller's layout; the counters
// only observe sizes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        check(layout.size());
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            add(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        check(layout.size());
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            add(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        check(new_size.saturating_sub(layout.size()));
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
            add(new_size);
        }
        p
    }
}
