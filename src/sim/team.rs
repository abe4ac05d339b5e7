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

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// The threads one trajectory runs on, lent for one call (see
/// [`Team::with`]); [`Team::SOLO`] runs everything on the calling thread.
#[derive(Clone, Copy)]
pub struct Team<'a> {
    crew: Option<&'a Crew>,
}

/// A pass's chunk, taken by the member that claims it.
type Part<P> = Mutex<Option<P>>;

/// Chunks per member in a pass: more than one, so that a member that
/// starts late or is preempted leaves its share to the others.
const CHUNKS_PER_MEMBER: usize = 16;

/// Fewest items in a chunk worth handing to another thread.
const MIN_CHUNK: usize = 256;

impl<'a> Team<'a> {
    /// No other threads: every pass runs whole on the calling thread.
    pub const SOLO: Team<'static> = Team { crew: None };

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
            panicked: AtomicBool::new(false),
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
        f(Team { crew: Some(&crew) })
    }

    /// Runs `side` beside `main`: as one more chunk of the first pass
    /// `main` hands the team, so a serial task (the noise draws) overlaps
    /// a parallel pass instead of adding to the step; on the calling
    /// thread first if `main` hands out no pass. `side` must not touch
    /// what `main` does (the borrows see to it).
    pub fn beside<R>(&self, side: impl FnOnce() + Send, main: impl FnOnce() -> R) -> R {
        let Some(crew) = self.crew else {
            side();
            return main();
        };
        let once = Mutex::new(Some(side));
        let call = |_: usize| {
            let side = once.lock().expect("the side task's lock").take();
            if let Some(side) = side {
                side()
            }
        };
        *crew.side.lock().expect("the side lock") = Some(Work::erase(&call));
        let r = main();
        // SAFETY of the erased pointer: a pass takes it from the slot and
        // has run it before it returns; here it leaves the slot before
        // `call` goes out of scope.
        crew.side.lock().expect("the side lock").take();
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

    /// `f(items, stretch)` over `0..items` in ranges run by the team, where
    /// `data` holds a stretch per item: `ends(r)` is the end in `data` of
    /// the range `0..r`'s stretches (used for the cells' slots).
    pub fn by_ranges<T: Send>(
        &self,
        items: usize,
        data: &mut [T],
        ends: impl Fn(usize) -> usize,
        f: impl Fn(std::ops::Range<usize>, &mut [T]) + Sync,
    ) {
        let chunks = self.chunks(items);
        let Some(crew) = self.crew.filter(|_| chunks > 1) else {
            return f(0..items, data);
        };
        let per = items.div_ceil(chunks);
        let mut parts: Vec<Part<(std::ops::Range<usize>, &mut [T])>> = Vec::new();
        let (mut rest, mut at) = (data, 0);
        for lo in (0..items).step_by(per) {
            let hi = (lo + per).min(items);
            let (part, tail) = rest.split_at_mut(ends(hi) - at);
            parts.push(Mutex::new(Some((lo..hi, part))));
            (rest, at) = (tail, ends(hi));
        }
        crew.run(parts.len(), &|i| {
            let (range, stretch) = take(&parts[i]);
            f(range, stretch)
        });
    }
}

/// The chunk a member claimed (each is claimed once).
fn take<P>(part: &Part<P>) -> P {
    part.lock()
        .expect("a chunk's lock is held only to take it")
        .take()
        .expect("each chunk is claimed once")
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
    side: Mutex<Option<Work>>,
    stop: AtomicBool,
    panicked: AtomicBool,
}

/// The current pass: its number, its chunk count and its work, with the
/// lifetime erased (see [`Crew::run`] for why it is alive when called).
#[derive(Clone, Copy, Default)]
struct Phase {
    number: u32,
    chunks: usize,
    work: Option<Work>,
}

#[derive(Clone, Copy)]
struct Work(*const (dyn Fn(usize) + Sync + 'static));

// SAFETY: the pointee is `Sync`, so calling it from another thread is
// sound while it is alive; `Crew::run` keeps it alive while any chunk of
// its pass can still be claimed.
unsafe impl Send for Work {}
// SAFETY: as above; sharing the pointer only lets others call it.
unsafe impl Sync for Work {}

impl Work {
    /// `f` with its lifetime erased: the caller keeps it alive while the
    /// pointer can be called (see [`Crew::run`] and [`Team::beside`]).
    fn erase<'f>(f: &'f (dyn Fn(usize) + Sync + 'f)) -> Work {
        // SAFETY: only the lifetime changes, not the pointer or its vtable.
        Work(unsafe {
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

/// Counts a claimed chunk done when it ends, even by a panic (so the job's
/// thread never waits forever; it panics in turn).
struct Finish<'c>(&'c Crew);

impl Drop for Finish<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.panicked.store(true, Ordering::Release);
        }
        self.0.done.fetch_add(1, Ordering::Release);
    }
}

impl Crew {
    /// Runs `work(0..chunks)` on the team and returns when all are done,
    /// with the side task, if one waits, as chunk 0 (claimed first).
    fn run(&self, chunks: usize, work: &(dyn Fn(usize) + Sync)) {
        match self.side.lock().expect("the side lock").take() {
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
            let mut phase = self.phase.lock().expect("the phase lock");
            // `work` outlives this call, and a member calls it only after
            // claiming one of this pass's chunks, which this call waits
            // for (`done`) before it returns; a member that read this pass
            // too late finds no chunk left under its number.
            *phase = Phase {
                number: phase.number.wrapping_add(1),
                chunks,
                work: Some(Work::erase(work)),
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
        if self.panicked.load(Ordering::Acquire) {
            panic!("a thread of the simulation's team panicked");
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
        let mut seen = (self.state.load(Ordering::Acquire) >> 32) as u32;
        let mut spins = 0;
        while !self.stop.load(Ordering::Acquire) {
            let number = (self.state.load(Ordering::Acquire) >> 32) as u32;
            if number == seen {
                pause(&mut spins);
                continue;
            }
            seen = number;
            let phase = *self.phase.lock().expect("the phase lock");
            // A newer pass than the one seen means that one has ended.
            let Some(work) = phase.work.filter(|_| phase.number == number) else {
                continue;
            };
            while let Some(i) = self.claim(number, phase.chunks) {
                // A panic here would abort the process (rayon's rule for a
                // spawned task): it is caught, counted, and raised again on
                // the job's thread, which fails the job alone.
                let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    let _finish = Finish(self);
                    // SAFETY: a chunk of pass `number` is claimed and not
                    // done, so `Crew::run` has not returned: `work` is alive.
                    unsafe { work.call(i) };
                }));
                if ran.is_err() {
                    return;
                }
            }
        }
    }
}
