//! Fork-safe rayon thread pools.
//!
//! The global rayon pool is not used: a process forked after the pool started (a local
//! process-pool executor forks workers) would inherit a pool whose threads do not exist in the
//! child, and block forever. Pools are therefore keyed by process id and thread count and built
//! again in a forked child (STYLE: tokenizers makes rayon fork-safe the same way).

use crate::EmissionError;
use rayon::{ThreadPool, ThreadPoolBuilder};
use std::sync::{Arc, Mutex, OnceLock};

type PoolTable = Vec<(u32, usize, Arc<ThreadPool>)>;

fn pools() -> &'static Mutex<PoolTable> {
    static POOLS: OnceLock<Mutex<PoolTable>> = OnceLock::new();
    POOLS.get_or_init(|| Mutex::new(Vec::new()))
}

/// Default number of worker threads: the CPUs available to this process.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

/// A pool of `threads` workers (`None`: [`default_threads`]) for this process.
pub fn pool(threads: Option<usize>) -> Result<Arc<ThreadPool>, EmissionError> {
    let threads = match threads {
        Some(0) => {
            return Err(EmissionError::Config(
                "`threads` must be at least 1 (or unset for all CPUs)".to_string(),
            ))
        }
        Some(count) => count,
        None => default_threads(),
    };
    let pid = std::process::id();
    let mut table = pools().lock().map_err(|_| {
        EmissionError::Config("thread-pool table poisoned by an earlier panic".to_string())
    })?;
    // Pools of another process id were inherited through fork: their threads are gone.
    table.retain(|(owner, _, _)| *owner == pid);
    if let Some((_, _, pool)) = table.iter().find(|(_, count, _)| *count == threads) {
        return Ok(Arc::clone(pool));
    }
    let pool = ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|index| format!("ecorust-emission-{index}"))
        .build()
        .map_err(|error| {
            EmissionError::Config(format!("cannot start `{threads}` worker threads: {error}"))
        })?;
    let pool = Arc::new(pool);
    table.push((pid, threads, Arc::clone(&pool)));
    Ok(pool)
}

/// A zeroed buffer of `len` values for a large result, backed by transparent huge pages where
/// the kernel offers them on request (Linux `madvise` mode): writing a fresh 80 MB output
/// then takes 40 page faults instead of 20 000 (the faults cost more than the writes).
pub fn zeroed<T: Copy + Default>(len: usize) -> Vec<T> {
    let buffer = vec![T::default(); len];
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let bytes = std::mem::size_of_val(buffer.as_slice());
        let start = buffer.as_ptr() as usize;
        let first = start.next_multiple_of(HUGE);
        let end = (start + bytes) / HUGE * HUGE;
        if bytes >= 8 * HUGE && end > first {
            // SAFETY: `first..end` lies inside `buffer`'s allocation, which lives on;
            // MADV_HUGEPAGE only changes how the kernel backs the pages, never their contents
            // or validity. A failure (no THP) is harmless and ignored.
            #[allow(unsafe_code)]
            unsafe {
                libc::madvise(
                    buffer.as_ptr().cast::<u8>().wrapping_add(first - start) as *mut libc::c_void,
                    end - first,
                    libc::MADV_HUGEPAGE,
                )
            };
        }
    }
    buffer
}
