//! A team of threads that stays awake for a stretch of steps, so that one
//! trajectory can use several cores.
//!
//! A step is about eight short passes (edges, cells, vertices, the update,
//! the rotations), each a map over independent items. A fork-join pool
//! that lets its threads sleep between passes pays a wake-up per pass,
//! which on a virtual machine costs about what a pass at N = 16384 saves.
//! A team instead spins between passes: the thread running the job
//! publishes a pass as numbered chunks, every member (the job's own thread
//! included) claims chunks from one counter until none is left, and the
//! job's thread waits until all are done.
//!
//! Who computes a chunk never changes what it computes, so the result is
//! bitwise the same for any number of members, and the job never waits on
//! a particular member: a member that the pool cannot start (its threads
//! busy with other jobs) costs nothing but the speed-up.
//!
//! The one place in the crate with `unsafe`: a pass's closure borrows the
//! step's buffers, so lending it to threads that outlive the pass needs
//! its lifetime erased. The protocol below keeps it alive while it can be
//! called; rayon's scoped spawns do the same inside rayon.

#![allow(unsafe_code)]

use std::any::Any;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

/// The threads one trajectory runs on, lent for one call (see
/// [`Team::with`]); [`Team::SOLO`] runs everything on the calling thread.
///
/// Neither `Send` nor `Sync`: only the thread that made the team hands it
/// passes, so a chunk cannot start a pass of its own (the protocol has
/// one pass at a time).
#[derive(Clone, Copy)]
pub struct Team<'a> {
    crew: Option<&'a Crew>,
    job_thread_only: PhantomData<*const ()>,
}

/// A pass's chunk, taken by the member that claims it.
type Part<P> = Mutex<Option<P>>;

/// A chunk of [`Team::by_ranges`]: its items, their stretch of the data and
/// their own entries.
type Stretch<'d, T, U> = (std::ops::Range<usize>, &'d mut [T], &'d mut [U]);

/// Chunks per member in a pass: more than one, so that a member that
/// starts late or is preempted leaves its share to the others.
const CHUNKS_PER_MEMBER: usize = 16;

/// Fewest items in a chunk worth handing to another thread.
const MIN_CHUNK: usize = 256;

impl<'a> Team<'a> {
    /// No other threads: every pass runs whole on the calling thread.
    pub const SOLO: Team<'static> = Team {
        crew: None,
        job_thread_only: PhantomData,
    };

    /// Runs `f` with a team of `threads`: itself and `threads - 1` members
    /// spawned on the current rayon pool, which spin until `f` returns.
    ///
    /// The members are not waited for: one the pool starts only after `f`
    /// has returned finds the team stopped and returns at once. (Waiting
    /// in a rayon scope would let this thread run some other queued job,
    /// a whole trajectory, before this one could report.)
    pub fn with<R>(threads: usize, f: impl FnOnce(Team<'_>) -> R) -> R {
        if threads <= 1 {
            return f(Team::SOLO);
        }
        let crew = Arc::new(Crew {
            chunks: threads * CHUNKS_PER_MEMBER,
            state: AtomicU64::new(0),
            done: AtomicUsize::new(0),
            phase: Mutex::new(Phase::default()),
            side: Mutex::new(None),
            stop: AtomicBool::new(false),
            panic: Mutex::new(None),
        });
        for _ in 1..threads {
            let member = crew.clone();
            rayon::spawn(move || member.serve());
        }
        // Members stop even if `f` panics.
        struct Stop<'c>(&'c Crew);
        impl Drop for Stop<'_> {
            fn drop(&mut self) {
                self.0.stop.store(true, Ordering::Release);
            }
        }
        let _stop = Stop(&crew);
        f(Team {
            crew: Some(&crew),
            job_thread_only: PhantomData,
        })
    }

    /// Runs `side` beside `main`: as one more chunk of the first pass
    /// `main` hands the team, so a serial task (the noise draws) overlaps
    /// a parallel pass instead of adding to the step; on the calling
    /// thread (before `main` on a solo team, after it otherwise) if
    /// `main` hands out no pass. `side` must not touch what `main` does
    /// (the borrows see to it).
    pub fn beside<R>(&self, side: impl FnOnce() + Send, main: impl FnOnce() -> R) -> R {
        let Some(crew) = self.crew else {
            side();
            return main();
        };
        let once = Mutex::new(Some(side));
        let call = |_: usize| {
            let side = lock(&once).take();
            if let Some(side) = side {
                side()
            }
        };
        // The erased pointer leaves the slot before `call` is dropped, on
        // every way out (a panic of `main` included): a pass that took it
        // has run it before it returned.
        struct Clear<'c>(&'c Crew);
        impl Drop for Clear<'_> {
            fn drop(&mut self) {
                lock(&self.0.side).take();
            }
        }
        *lock(&crew.side) = Some(LentPass::erase(&call));
        let clear = Clear(crew);
        let r = main();
        drop(clear);
        call(0);
        r
    }

    /// How many chunks to cut `len` items into (1: do not split).
    fn chunks(&self, len: usize) -> usize {
        match self.crew {
            Some(crew) => crew.chunks.min(len / MIN_CHUNK).max(1),
            None => 1,
        }
    }

    /// `f(start, chunk)` over `data` in chunks (of even length, so that
    /// the edge pass pairs its items alike in any split) run by the team.
    pub fn for_chunks<T: Send>(&self, data: &mut [T], f: impl Fn(usize, &mut [T]) + Sync) {
        let chunks = self.chunks(data.len());
        let Some(crew) = self.crew.filter(|_| chunks > 1) else {
            return f(0, data);
        };
        let per = data.len().div_ceil(chunks).next_multiple_of(2);
        let parts: Vec<Part<(usize, &mut [T])>> = data
            .chunks_mut(per)
            .enumerate()
            .map(|(i, c)| Mutex::new(Some((i * per, c))))
            .collect();
        crew.run(parts.len(), &|i| {
            let (start, chunk) = take(&parts[i]);
            f(start, chunk)
        });
    }

    /// `f(range, stretch, own)` over `0..items` in ranges run by the team,
    /// where `data` holds a stretch per item, `ends(r)` being the end in
    /// `data` of the range `0..r`'s stretches (the cells' slots), and `own`
    /// is the range's part of `per_item` (one entry per item, or none).
    pub fn by_ranges<T: Send, U: Send>(
        &self,
        items: usize,
        data: &mut [T],
        ends: impl Fn(usize) -> usize,
        per_item: &mut [U],
        f: impl Fn(std::ops::Range<usize>, &mut [T], &mut [U]) + Sync,
    ) {
        assert!(per_item.is_empty() || per_item.len() == items);
        let chunks = self.chunks(items);
        let Some(crew) = self.crew.filter(|_| chunks > 1) else {
            return f(0..items, data, per_item);
        };
        let per = items.div_ceil(chunks);
        let mut parts: Vec<Part<Stretch<'_, T, U>>> = Vec::new();
        let (mut rest, mut at) = (data, 0);
        let mut own_rest = per_item;
        for lo in (0..items).step_by(per) {
            let hi = (lo + per).min(items);
            // The last range takes all that is left, as an unsplit call would.
            let cut = if hi == items {
                rest.len()
            } else {
                ends(hi) - at
            };
            let (part, tail) = rest.split_at_mut(cut);
            let (own, own_tail) =
                own_rest.split_at_mut(if own_rest.is_empty() { 0 } else { hi - lo });
            parts.push(Mutex::new(Some((lo..hi, part, own))));
            (rest, at, own_rest) = (tail, ends(hi), own_tail);
        }
        crew.run(parts.len(), &|i| {
            let (range, stretch, own) = take(&parts[i]);
            f(range, stretch, own)
        });
    }
}

/// The chunk a member claimed (each is claimed once).
fn take<P>(part: &Part<P>) -> P {
    lock(part).take().expect("each chunk is claimed once")
}

/// A lock of the team's, whose data stays whole even if a holder panicked
/// (each is held only to read or swap a value), so poisoning is ignored.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// What the members share.
struct Crew {
    chunks: usize,
    /// The pass's number (high 32 bits) and the next unclaimed chunk.
    state: AtomicU64,
    /// Chunks of the current pass finished.
    done: AtomicUsize,
    phase: Mutex<Phase>,
    /// A task for the next pass to run as one more chunk (see
    /// [`Team::beside`]); only the job's thread touches it.
    side: Mutex<Option<LentPass>>,
    stop: AtomicBool,
    /// What a member's chunk panicked with, raised again on the job's
    /// thread at the end of the pass.
    panic: Mutex<Option<Box<dyn Any + Send>>>,
}

/// The current pass: its number, its chunk count and its work, with the
/// lifetime erased (see [`Crew::run`] for why it is alive when called).
#[derive(Clone, Copy, Default)]
struct Phase {
    number: u32,
    chunks: usize,
    work: Option<LentPass>,
}

#[derive(Clone, Copy)]
struct LentPass(*const (dyn Fn(usize) + Sync + 'static));

// SAFETY: the pointee is `Sync`, so calling it from another thread is
// sound while it is alive; `Crew::run` keeps it alive while any chunk of
// its pass can still be claimed.
unsafe impl Send for LentPass {}
// SAFETY: as above; sharing the pointer only lets others call it.
unsafe impl Sync for LentPass {}

impl LentPass {
    /// `f` with its lifetime erased: the caller keeps it alive while the
    /// pointer can be called (see [`Crew::run`] and [`Team::beside`]).
    fn erase<'f>(f: &'f (dyn Fn(usize) + Sync + 'f)) -> LentPass {
        // SAFETY: only the lifetime changes, not the pointer or its vtable.
        LentPass(unsafe {
            std::mem::transmute::<
                *const (dyn Fn(usize) + Sync + 'f),
                *const (dyn Fn(usize) + Sync + 'static),
            >(f)
        })
    }

    /// # Safety
    /// The closure erased must still be alive.
    unsafe fn call(&self, i: usize) {
        // SAFETY: the caller's promise.
        unsafe { (*self.0)(i) }
    }
}

/// Spins of a waiting thread between yields of its core: a pass is tens to
/// hundreds of microseconds, a yield lets another job's thread (or a test
/// beside this one) have the core when the team waits on a serial part.
const SPINS_PER_YIELD: u32 = 1 << 12;

fn pause(spins: &mut u32) {
    *spins += 1;
    if spins.is_multiple_of(SPINS_PER_YIELD) {
        std::thread::yield_now();
    } else {
        std::hint::spin_loop();
    }
}

/// Counts a chunk of the job's thread done when it ends, even by a panic
/// (the members are then waited for before the panic goes on).
struct Finish<'c>(&'c Crew);

impl Drop for Finish<'_> {
    fn drop(&mut self) {
        self.0.done.fetch_add(1, Ordering::Release);
    }
}

impl Crew {
    /// Runs `work(0..chunks)` on the team and returns when all are done,
    /// with the side task, if one waits, as chunk 0 (claimed first).
    fn run(&self, chunks: usize, work: &(dyn Fn(usize) + Sync)) {
        let side = lock(&self.side).take();
        match side {
            Some(side) => self.run_all(chunks + 1, &|i| match i {
                // SAFETY: `Team::beside` keeps the side task alive until
                // it has taken it back from the slot or this pass is done.
                0 => unsafe { side.call(0) },
                i => work(i - 1),
            }),
            None => self.run_all(chunks, work),
        }
    }

    fn run_all(&self, chunks: usize, work: &(dyn Fn(usize) + Sync)) {
        let number = {
            let mut phase = lock(&self.phase);
            // `work` outlives this call, and a member calls it only after
            // claiming one of this pass's chunks, which this call waits
            // for (`done`) before it returns; a member that read this pass
            // too late finds no chunk left under its number.
            *phase = Phase {
                number: phase.number.wrapping_add(1),
                chunks,
                work: Some(LentPass::erase(work)),
            };
            phase.number
        };
        self.done.store(0, Ordering::Relaxed);
        self.state.store(u64::from(number) << 32, Ordering::Release);
        // This thread's own panic is held until the members are out of the
        // pass too: until then they may still be using its buffers.
        let own = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            while let Some(i) = self.claim(number, chunks) {
                let _finish = Finish(self);
                work(i);
            }
        }));
        // After a panic here, the chunks left are closed to the members,
        // and only those already claimed are waited for.
        let claimed = if own.is_err() {
            let closed = u64::from(number) << 32 | chunks as u64;
            let old = self.state.swap(closed, Ordering::AcqRel);
            ((old & u64::from(u32::MAX)) as usize).min(chunks)
        } else {
            chunks
        };
        let mut spins = 0;
        while self.done.load(Ordering::Acquire) < claimed {
            pause(&mut spins);
        }
        if let Err(panic) = own {
            std::panic::resume_unwind(panic);
        }
        let member = lock(&self.panic).take();
        if let Some(panic) = member {
            std::panic::resume_unwind(panic);
        }
    }

    /// The next chunk of pass `number`, if one is left.
    /// A compare-and-swap, not an add: a member that read an older pass
    /// must not use up a chunk of the newer one.
    fn claim(&self, number: u32, chunks: usize) -> Option<usize> {
        let mut old = self.state.load(Ordering::Acquire);
        loop {
            let i = (old & u64::from(u32::MAX)) as usize;
            if (old >> 32) as u32 != number || i >= chunks {
                return None;
            }
            match self.state.compare_exchange_weak(
                old,
                old + 1,
                Ordering::AcqRel,
                Ordering::Acquire,
            ) {
                Ok(_) => return Some(i),
                Err(now) => old = now,
            }
        }
    }

    /// A member: claims chunks of each new pass until the team stops.
    fn serve(&self) {
        // Pass numbers start at 1: a member that starts late joins the
        // pass in progress, if it has chunks left.
        let mut seen = 0;
        let mut spins = 0;
        while !self.stop.load(Ordering::Acquire) {
            let number = (self.state.load(Ordering::Acquire) >> 32) as u32;
            if number == seen {
                pause(&mut spins);
                continue;
            }
            seen = number;
            let phase = *lock(&self.phase);
            // A newer pass than the one seen means that one has ended.
            let Some(work) = phase.work.filter(|_| phase.number == number) else {
                continue;
            };
            while let Some(i) = self.claim(number, phase.chunks) {
                // A panic here would abort the process (rayon's rule for a
                // spawned task): it is caught, counted, and raised again on
                // the job's thread, which fails the job alone.
                let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    // SAFETY: a chunk of pass `number` is claimed and not
                    // done, so `Crew::run` has not returned: `work` is alive.
                    unsafe { work.call(i) };
                }));
                // The payload is in place before the chunk counts as done,
                // so the job's thread finds it when the pass ends.
                let failed = ran.is_err();
                if let Err(panic) = ran {
                    *lock(&self.panic) = Some(panic);
                }
                self.done.fetch_add(1, Ordering::Release);
                if failed {
                    return;
                }
            }
        }
    }
}
