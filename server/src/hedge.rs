//! Splitting one batch over a thread pool so that no single thread can hold it up.
//!
//! A fork-join split (rayon's `par_iter`) finishes when its slowest part does. On a
//! machine with more runnable threads than cores, a thread is now and then descheduled
//! for milliseconds while it holds a part: traced in a 1,000-robot batch, one thread sat
//! 4 ms on a chunk of 16 robots that takes 0.06 ms, while the others had finished; in
//! another, two threads stole half the batch each and were descheduled before they split
//! it. Either way the batch took 6 ms instead of 2.
//!
//! [`map_chunks`] hands out chunks one at a time, so a descheduled thread holds at most
//! one. Once every chunk is handed out, a thread with nothing left runs a second copy of
//! a chunk that is still unfinished (at most one copy each, the hedge); the first copy
//! to finish supplies the result. The caller waits for the results, not for the threads:
//! a thread that wakes late finds its chunk done and drops its copy.

use std::ops::Range;
use std::panic::{self, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};

/// One chunk's outcome: its results, or the payload of a panic.
type Outcome<R> = std::thread::Result<Vec<R>>;

/// One [`map_chunks`] call in flight: its chunks, who has started which, and their results.
struct HedgedRun<F, R> {
    len: usize,
    chunk: usize,
    run: F,
    /// The next chunk nobody has started.
    next: AtomicUsize,
    /// Whether a chunk has a result (cheap to read without its slot's lock).
    done: Vec<AtomicBool>,
    /// Whether a chunk's second copy has been started.
    hedged: Vec<AtomicBool>,
    slots: Vec<Mutex<Option<Outcome<R>>>>,
    /// Chunks without a result yet.
    left: Mutex<usize>,
    finished: Condvar,
}

impl<F, R> HedgedRun<F, R>
where
    F: Fn(Range<usize>) -> Vec<R>,
{
    fn chunks(&self) -> usize {
        self.slots.len()
    }

    /// A pool thread's share: fresh chunks while there are any, then hedges.
    fn work(&self) {
        loop {
            let k = self.next.fetch_add(1, Ordering::Relaxed);
            if k >= self.chunks() {
                break;
            }
            self.run_chunk(k);
        }
        for k in 0..self.chunks() {
            if !self.done[k].load(Ordering::Acquire) && !self.hedged[k].swap(true, Ordering::AcqRel)
            {
                self.run_chunk(k);
            }
        }
    }

    fn run_chunk(&self, k: usize) {
        let range = k * self.chunk..((k + 1) * self.chunk).min(self.len);
        let outcome = panic::catch_unwind(AssertUnwindSafe(|| (self.run)(range)));
        // `done`, not the slot, says whether a copy got here first: the caller empties
        // the slots once every chunk is done, and a late copy must still see it done.
        let mut slot = lock(&self.slots[k]);
        if self.done[k].load(Ordering::Acquire) {
            return;
        }
        *slot = Some(outcome);
        self.done[k].store(true, Ordering::Release);
        drop(slot);
        let mut left = lock(&self.left);
        *left -= 1;
        if *left == 0 {
            self.finished.notify_all();
        }
    }
}

/// Nothing panics while holding these locks (`run` is called outside them), so a poisoned
/// one still holds consistent data; a pool thread must not panic on it either, since rayon
/// aborts the process on a panic in a spawned job.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// `run` over `0..len` in chunks of `chunk`, spread over `pool`, with hedging (see the
/// module docs); returns the concatenated results in order. `run` may be called twice
/// for a range, and either call's results may be the ones returned.
///
/// Blocks the calling thread, which does no chunk work itself. A panic in `run` is
/// resumed here once every chunk has an outcome.
pub fn map_chunks<F, R>(pool: &rayon::ThreadPool, len: usize, chunk: usize, run: F) -> Vec<R>
where
    F: Fn(Range<usize>) -> Vec<R> + Send + Sync + 'static,
    R: Send + 'static,
{
    let chunk = chunk.max(1);
    let chunks = len.div_ceil(chunk);
    if chunks == 0 {
        return Vec::new();
    }
    let job = Arc::new(HedgedRun {
        len,
        chunk,
        run,
        next: AtomicUsize::new(0),
        done: (0..chunks).map(|_| AtomicBool::new(false)).collect(),
        hedged: (0..chunks).map(|_| AtomicBool::new(false)).collect(),
        slots: (0..chunks).map(|_| Mutex::new(None)).collect(),
        left: Mutex::new(chunks),
        finished: Condvar::new(),
    });
    // One thread more than there are chunks, so that even a single chunk has a hedge.
    for _ in 0..pool.current_num_threads().min(chunks + 1) {
        let job = Arc::clone(&job);
        pool.spawn(move || job.work());
    }
    let mut left = lock(&job.left);
    while *left > 0 {
        left = job
            .finished
            .wait(left)
            .unwrap_or_else(PoisonError::into_inner);
    }
    drop(left);
    let mut out = Vec::with_capacity(len);
    for slot in &job.slots {
        // Out of the lock first: resuming a panic while holding it would poison it for a
        // late copy.
        let outcome = lock(slot).take();
        match outcome {
            Some(Ok(results)) => out.extend(results),
            Some(Err(payload)) => panic::resume_unwind(payload),
            None => unreachable!("every chunk has an outcome once none is left"),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;
    use std::time::Duration;

    fn pool(threads: usize) -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
    }

    #[test]
    fn results_come_back_complete_and_in_order() {
        let pool = pool(3);
        for len in [0, 1, 15, 16, 17, 100, 1000] {
            for chunk in [1, 7, 16, 2000] {
                let got = map_chunks(&pool, len, chunk, |r: Range<usize>| {
                    r.map(|i| i * i).collect::<Vec<_>>()
                });
                let want: Vec<usize> = (0..len).map(|i| i * i).collect();
                assert_eq!(got, want, "len {len}, chunk {chunk}");
            }
        }
    }

    /// The first copy of chunk 3 blocks until the caller has its results, which it can
    /// only get from the hedge; the blocked copy gives up after 10 s so that a broken
    /// hedge fails the test instead of hanging it.
    #[test]
    fn a_stalled_chunk_is_answered_by_its_hedge() {
        let pool = pool(2);
        let (release, wait) = mpsc::channel::<()>();
        let wait = Mutex::new(wait);
        let first = AtomicBool::new(true);
        let got = map_chunks(&pool, 10, 2, move |r: Range<usize>| {
            if r.start == 6 && first.swap(false, Ordering::SeqCst) {
                let _ = wait.lock().unwrap().recv_timeout(Duration::from_secs(10));
                return r.map(|i| (i, "stalled copy")).collect::<Vec<_>>();
            }
            r.map(|i| (i, "copy")).collect()
        });
        release.send(()).ok();
        assert_eq!(got.len(), 10);
        assert!(got.iter().enumerate().all(|(i, &(j, _))| i == j));
        assert!(
            got.iter().all(|&(_, who)| who == "copy"),
            "the stalled copy answered: {got:?}"
        );
    }

    #[test]
    fn a_panic_reaches_the_caller() {
        let pool = pool(2);
        let caught = panic::catch_unwind(AssertUnwindSafe(|| {
            map_chunks(&pool, 8, 2, |r: Range<usize>| {
                assert!(r.start != 4, "chunk at 4");
                r.collect::<Vec<_>>()
            })
        }));
        assert!(caught.is_err());
        // The pool still works afterwards.
        assert_eq!(
            map_chunks(&pool, 3, 1, |r: Range<usize>| r.collect::<Vec<_>>()),
            [0, 1, 2]
        );
    }
}
