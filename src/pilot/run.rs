//! `avmfss pilot`: a pilot process that leases jobs over HTTP, runs them on
//! its own threads, heart-beats while they run and delivers the results.
//!
//! It never dies mid-job at the end of an allocation: it takes a new job only
//! while the time left exceeds 1.5 times the longest job it has run (or a
//! tenth of `max_time` before the first one). Network errors are retried
//! with exponential backoff, with the lease still heart-beaten; a result that
//! still cannot be delivered is written to the spool folder and sent again
//! before the next lease and at the end, so none is lost: the server accepts
//! a late result while the job is not done. When the job's campaign extends
//! its runs, the checkpoints a longer run continues from go with the result,
//! so the server keeps them after the pilot is gone. Every request carries
//! the protocol version (`protocol::PROTOCOL_HEADER`).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use crate::job::checkpoint::Checkpoint;
use crate::job::{run_job_with, Control, Finished, JobError, JobSpec};
use crate::pilot::protocol::{
    Delivery, Failure, Heartbeat, Lease, LeaseRequest, Paused, MAX_BODY_BYTES, PROTOCOL_HEADER,
    PROTOCOL_VERSION,
};
use crate::plan::{default_cache_path, record_job};

#[derive(Clone, Debug)]
pub struct PilotConfig {
    /// The server's base URL, e.g. http://head-node:8080.
    pub server: String,
    pub token: Option<String>,
    pub threads: usize,
    /// Exit after this long without work.
    pub max_idle: Duration,
    /// The allocation's length (from start): jobs pause before its end.
    pub max_time: Duration,
    /// How often a running job's checkpoint goes to the server.
    pub checkpoint_every: Option<Duration>,
    /// A unique name (defaults to host, process and Slurm job).
    pub name: String,
    /// Where undeliverable results wait.
    pub spool: PathBuf,
    /// How long to retry a delivery before spooling the result.
    pub retry_for: Duration,
    /// Lease at most this many jobs, then stop.
    pub max_leases: Option<u64>,
}

/// What a pilot did, for its log and its exit.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct PilotSummary {
    pub jobs_done: u64,
    /// Jobs paused at the end of the allocation and handed back.
    pub jobs_paused: u64,
    pub jobs_failed: u64,
    pub results_spooled: u64,
    pub results_resent: u64,
}

/// A default name: host, process, and the Slurm array task when there is one.
pub fn default_name() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "host".into());
    let slurm = match (
        std::env::var("SLURM_ARRAY_JOB_ID"),
        std::env::var("SLURM_ARRAY_TASK_ID"),
    ) {
        (Ok(job), Ok(task)) => format!("-slurm{job}_{task}"),
        _ => std::env::var("SLURM_JOB_ID")
            .map(|j| format!("-slurm{j}"))
            .unwrap_or_default(),
    };
    format!("{host}-{}{slurm}", std::process::id())
}

/// A request body of the pilot protocol as JSON (kept as such in the spool).
fn wire<T: serde::Serialize>(body: &T) -> serde_json::Value {
    serde_json::to_value(body).expect("protocol types serialise")
}

struct Client {
    agent: ureq::Agent,
    base: String,
    token: Option<String>,
}

/// The answer to a call that reached the server.
enum Answer {
    Ok(serde_json::Value),
    NoContent,
    /// The server refused (4xx): retrying will not help.
    Refused(u16, String),
}

impl Client {
    fn new(config: &PilotConfig) -> Client {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(Duration::from_secs(30)))
            .build()
            .into();
        Client {
            agent,
            base: config.server.trim_end_matches('/').to_string(),
            token: config.token.clone(),
        }
    }

    /// One POST; `Err` for network errors and 5xx (worth retrying).
    fn post_once(&self, path: &str, body: &serde_json::Value) -> Result<Answer> {
        let mut request = self
            .agent
            .post(format!("{}{path}", self.base))
            .header(PROTOCOL_HEADER, PROTOCOL_VERSION.to_string());
        if let Some(t) = &self.token {
            request = request.header("authorization", format!("Bearer {t}"));
        }
        let mut response = request.send_json(body)?;
        let status = response.status().as_u16();
        let text = response.body_mut().read_to_string().unwrap_or_default();
        match status {
            204 => Ok(Answer::NoContent),
            200..=299 => Ok(Answer::Ok(
                serde_json::from_str(&text).unwrap_or(serde_json::Value::Null),
            )),
            400..=499 => Ok(Answer::Refused(status, text)),
            _ => anyhow::bail!("server answered {status}: {text}"),
        }
    }

    /// POST with exponential backoff (0.5 s doubling to 30 s) for `patience`.
    fn post(&self, path: &str, body: &serde_json::Value, patience: Duration) -> Result<Answer> {
        let start = Instant::now();
        let mut wait = Duration::from_millis(500);
        loop {
            match self.post_once(path, body) {
                Ok(answer) => return Ok(answer),
                Err(e) if start.elapsed() + wait < patience => {
                    tracing::warn!("{path}: {e:#}; retrying in {wait:?}");
                    std::thread::sleep(wait);
                    wait = (wait * 2).min(Duration::from_secs(30));
                }
                Err(e) => return Err(e),
            }
        }
    }
}

struct Shared {
    config: PilotConfig,
    client: Client,
    started: Instant,
    /// Longest job run so far, for the end-of-allocation rule.
    longest: Mutex<Duration>,
    /// When any thread last had work.
    last_work: Mutex<Instant>,
    summary: Mutex<PilotSummary>,
    stop: AtomicBool,
    /// Leases taken or being asked for, against `max_leases`.
    leases: AtomicU64,
    /// The pilot's `--threads`: its jobs run here, so a job of several
    /// threads borrows those of the pilot that are idle, never more.
    pool: rayon::ThreadPool,
}

impl Shared {
    /// Time kept at the end of the allocation to pause the running jobs and
    /// hand their checkpoints back.
    fn pause_margin(&self) -> Duration {
        (self.config.max_time / 20).clamp(Duration::from_secs(1), Duration::from_secs(60))
    }

    /// When the running jobs pause: the allocation's end less the margin.
    fn pause_at(&self) -> Instant {
        self.started + self.config.max_time.saturating_sub(self.pause_margin())
    }

    /// A job is started while there is time for some of it: one that does
    /// not finish pauses with a checkpoint another pilot continues.
    fn may_start_a_job(&self) -> bool {
        Instant::now() + self.pause_margin() < self.pause_at()
    }
}

/// Runs the pilot until it is idle for `max_idle` or out of time.
pub fn run_pilot(config: PilotConfig) -> Result<PilotSummary> {
    std::fs::create_dir_all(&config.spool)
        .with_context(|| format!("creating {}", config.spool.display()))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(config.threads.max(1))
        .thread_name(|i| format!("avmfss-pilot-sim-{i}"))
        .build()
        .context("starting the pilot's threads")?;
    let shared = Arc::new(Shared {
        pool,
        client: Client::new(&config),
        config,
        started: Instant::now(),
        longest: Mutex::new(Duration::ZERO),
        last_work: Mutex::new(Instant::now()),
        summary: Mutex::new(PilotSummary::default()),
        stop: AtomicBool::new(false),
        leases: AtomicU64::new(0),
    });
    resend_spooled(&shared);
    let threads: Vec<_> = (0..shared.config.threads.max(1))
        .map(|i| {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name(format!("avmfss-pilot-{i}"))
                .spawn(move || work_loop(&shared, i))
                .expect("a thread")
        })
        .collect();
    for t in threads {
        let _ = t.join();
    }
    resend_spooled(&shared);
    let summary = *shared.summary.lock().expect("lock");
    Ok(summary)
}

fn work_loop(shared: &Shared, thread: usize) {
    let name = format!("{}-t{thread}", shared.config.name);
    let mut poll = Duration::from_millis(200);
    while !shared.stop.load(Ordering::Relaxed) {
        // Results spooled during an outage go first once the server is back.
        if thread == 0 {
            resend_spooled(shared);
        }
        if !shared.may_start_a_job() {
            tracing::info!(pilot = %name, "too little time left for another job; stopping");
            return;
        }
        // A lease slot is taken before asking, so threads never take more
        // than `max_leases` between them; a request that brings no job gives
        // its slot back.
        let limit = shared.config.max_leases.unwrap_or(u64::MAX);
        if shared
            .leases
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| {
                (n < limit).then_some(n + 1)
            })
            .is_err()
        {
            tracing::info!(pilot = %name, "took the {limit} lease(s) of --max-leases; stopping");
            return;
        }
        // An unreachable server counts as idleness: give up after max_idle.
        let patience = shared.config.max_idle.max(Duration::from_secs(1));
        let answer = shared.client.post(
            "/api/workers/lease",
            &wire(&LeaseRequest {
                worker: name.clone(),
            }),
            patience,
        );
        if !matches!(answer, Ok(Answer::Ok(_))) {
            shared.leases.fetch_sub(1, Ordering::SeqCst);
        }
        match answer {
            Ok(Answer::Ok(value)) => {
                poll = Duration::from_millis(200);
                *shared.last_work.lock().expect("lock") = Instant::now();
                match serde_json::from_value::<Lease>(value) {
                    Ok(lease) => run_one(shared, lease),
                    Err(e) => tracing::error!("unreadable lease: {e}"),
                }
                *shared.last_work.lock().expect("lock") = Instant::now();
            }
            Ok(Answer::NoContent) => {
                if shared.last_work.lock().expect("lock").elapsed() >= shared.config.max_idle {
                    tracing::info!(pilot = %name, "idle for {:?}; stopping", shared.config.max_idle);
                    return;
                }
                std::thread::sleep(poll);
                poll = (poll * 2).min(Duration::from_secs(5));
            }
            Ok(Answer::Refused(status, text)) => {
                tracing::error!("the server refuses this pilot ({status}): {text}");
                shared.stop.store(true, Ordering::Relaxed);
                return;
            }
            Err(e) => {
                tracing::error!("the server is unreachable: {e:#}");
                if shared.last_work.lock().expect("lock").elapsed() >= shared.config.max_idle {
                    return;
                }
            }
        }
    }
}

/// Runs one leased job with a heartbeat thread beside it.
fn run_one(shared: &Shared, lease: Lease) {
    let spec: JobSpec = match serde_json::from_value(lease.spec.clone()) {
        Ok(s) => s,
        Err(e) => {
            // Another release's spec: another pilot may read it.
            report_failure(
                shared,
                &lease,
                &format!("job spec unreadable by this pilot: {e}"),
                false,
            );
            return;
        }
    };
    let flags = RunFlags::default();
    let beat = heartbeat(shared, &lease, &flags);
    let RunFlags {
        done,
        stop,
        pause,
        save_now,
    } = flags;
    let started = Instant::now();
    let resume = lease.checkpoint.clone().map(|c| *c);
    if let Some(c) = &resume {
        tracing::info!(job = %lease.hash, t = c.sim.time, "continuing from a checkpoint");
    }
    // A periodic checkpoint goes to the server from the simulation's own
    // thread (a pause of a request's length, every `checkpoint_every`).
    let save = |checkpoint: Box<Checkpoint>| {
        let body = wire(&Paused {
            hash: lease.hash.clone(),
            token: lease.token.clone(),
            checkpoint,
            keep_lease: true,
        });
        match shared.client.post_once("/api/workers/checkpoint", &body) {
            Ok(Answer::Ok(_)) => tracing::info!(job = %lease.hash, "checkpoint sent"),
            Ok(Answer::Refused(status, text)) => {
                tracing::warn!(job = %lease.hash, "checkpoint refused ({status}): {text}")
            }
            Ok(Answer::NoContent) => {}
            Err(e) => tracing::warn!(job = %lease.hash, "checkpoint not sent: {e:#}"),
        }
    };
    // A panic fails the job; the HTTP client it may have been using holds
    // no state a later call depends on.
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        shared.pool.install(|| {
            run_job_with(
                &spec,
                Control {
                    stop: &stop,
                    pause: &pause,
                    save_now: &save_now,
                    save: Some(&save),
                    resume,
                    keep_final: lease.keep_checkpoints,
                },
            )
        })
    }));
    {
        let mut longest = shared.longest.lock().expect("lock");
        *longest = (*longest).max(started.elapsed());
    }
    // The heartbeat goes on while the result is delivered: a server that
    // comes back within the lease finds it still held.
    match outcome {
        Ok(Ok(Finished::Done(result, kept))) => {
            // A job run from its start tells this host's cost model what
            // it cost.
            if lease.checkpoint.is_none() {
                if let Err(e) = record_job(&default_cache_path(), &spec, result.core_seconds()) {
                    tracing::warn!(job = %lease.hash, "cost model not updated: {e:#}");
                }
            }
            let body = wire(&Delivery {
                hash: lease.hash.clone(),
                token: lease.token.clone(),
                worker: Some(shared.config.name.clone()),
                result: *result,
                kept,
            });
            deliver(shared, &lease.hash, &body);
        }
        Ok(Ok(Finished::Paused(checkpoint))) => hand_back(shared, &lease, checkpoint),
        Ok(Err(JobError::Cancelled)) => {}
        Ok(Err(e)) => report_failure(shared, &lease, &e.to_string(), e.is_deterministic()),
        Err(_) => report_failure(shared, &lease, "the simulation panicked", false),
    }
    done.store(true, Ordering::Relaxed);
    let _ = beat.join();
}

/// What a run and its heartbeat thread tell each other.
#[derive(Default)]
struct RunFlags {
    /// The run is over: the heartbeat stops.
    done: Arc<AtomicBool>,
    /// Set by the heartbeat when the server says the job is done elsewhere.
    stop: Arc<AtomicBool>,
    /// Set near the end of the allocation: the run pauses with a checkpoint.
    pause: Arc<AtomicBool>,
    /// Set every `checkpoint_every`: the run hands a checkpoint over and
    /// goes on.
    save_now: Arc<AtomicBool>,
}

/// The thread that heart-beats `lease` while its job runs and is
/// delivered, and raises the run's flags: pause at the allocation's end,
/// save every `checkpoint_every`, stop when the job is done elsewhere.
fn heartbeat(shared: &Shared, lease: &Lease, flags: &RunFlags) -> std::thread::JoinHandle<()> {
    let done = flags.done.clone();
    let stop = flags.stop.clone();
    let pause = flags.pause.clone();
    let save_now = flags.save_now.clone();
    let pause_at = shared.pause_at();
    let checkpoint_every = shared.config.checkpoint_every;
    let client = Client::new(&shared.config);
    let (hash, token) = (lease.hash.clone(), lease.token.clone());
    let every = Duration::from_secs_f64((lease.lease_secs / 3.0).max(0.2));
    std::thread::spawn(move || {
        let mut last = Instant::now();
        let mut saved = Instant::now();
        while !done.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(50));
            if Instant::now() >= pause_at {
                pause.store(true, Ordering::Relaxed);
            }
            if checkpoint_every.is_some_and(|every| saved.elapsed() >= every) {
                saved = Instant::now();
                save_now.store(true, Ordering::Relaxed);
            }
            if last.elapsed() >= every {
                last = Instant::now();
                match client.post_once(
                    "/api/workers/heartbeat",
                    &wire(&Heartbeat {
                        hash: hash.clone(),
                        token: token.clone(),
                    }),
                ) {
                    Ok(Answer::Refused(410, _)) => {
                        tracing::info!(job = %hash, "finished elsewhere; stopping the run");
                        stop.store(true, Ordering::Relaxed);
                        return;
                    }
                    Ok(Answer::Refused(..)) => {
                        // Finished by another copy, or the lease moved
                        // on: the result is still sent (a late result
                        // counts while the job is not done).
                        tracing::warn!(job = %hash, "lease lost; finishing the job anyway");
                        return;
                    }
                    Ok(_) => {}
                    Err(e) => tracing::warn!(job = %hash, "heartbeat failed: {e:#}"),
                }
            }
        }
    })
}

/// Hands a job paused at the allocation's end back with its checkpoint,
/// so another pilot continues it.
fn hand_back(shared: &Shared, lease: &Lease, checkpoint: Box<Checkpoint>) {
    let t = checkpoint.sim.time;
    let body = wire(&Paused {
        hash: lease.hash.clone(),
        token: lease.token.clone(),
        checkpoint,
        keep_lease: false,
    });
    match shared
        .client
        .post("/api/workers/checkpoint", &body, shared.pause_margin())
    {
        Ok(Answer::Ok(_)) => {
            tracing::info!(job = %lease.hash, t, "allocation ending: job handed back with its checkpoint");
            shared.summary.lock().expect("lock").jobs_paused += 1;
        }
        // The lease expires and the job runs again from its last
        // checkpoint: only the time since is lost.
        Ok(Answer::Refused(status, text)) => {
            tracing::warn!(job = %lease.hash, "checkpoint not taken ({status}): {text}")
        }
        Ok(Answer::NoContent) => {}
        Err(e) => tracing::warn!(job = %lease.hash, "checkpoint not handed back: {e:#}"),
    }
}

/// Delivers a result, with its kept checkpoints when the server can take
/// them: a body over the server's limit, or checkpoints it refuses, go
/// without them (a longer run then starts from the beginning), so the
/// result is never held back by its checkpoints. A spooled result waits
/// without them.
fn deliver(shared: &Shared, hash: &str, body: &serde_json::Value) {
    let mut body = within_limit(body, MAX_BODY_BYTES, hash);
    let mut answer = shared
        .client
        .post("/api/workers/result", &body, shared.config.retry_for);
    if let Ok(Answer::Refused(status, text)) = &answer {
        if body.get("kept").is_some() && refused_kept(*status, text) {
            tracing::warn!(job = %hash, "kept checkpoints refused ({status}): {text}; sending the result without them");
            drop_kept(&mut body);
            answer = shared
                .client
                .post("/api/workers/result", &body, shared.config.retry_for);
        }
    }
    let body = &body;
    match answer {
        Ok(Answer::Ok(_)) => shared.summary.lock().expect("lock").jobs_done += 1,
        Ok(Answer::Refused(status, text)) if final_refusal(status, &text) => {
            // 409: another copy was accepted first; 422: the checks failed.
            tracing::warn!(job = %hash, "result refused ({status}): {text}")
        }
        Ok(Answer::Refused(status, text)) => {
            // A refusal that is not about the result (a changed token, a
            // proxy): keep it for later.
            tracing::warn!(job = %hash, "result not taken ({status}): {text}; spooling it");
            spool(shared, hash, body);
        }
        Ok(Answer::NoContent) => {}
        Err(e) => {
            tracing::warn!(job = %hash, "server unreachable ({e:#}); spooling the result");
            spool(shared, hash, body);
        }
    }
}

/// The body to send: the kept checkpoints left out when the body with them
/// is over `limit` bytes (the server would cut the connection).
fn within_limit(body: &serde_json::Value, limit: usize, hash: &str) -> serde_json::Value {
    let mut body = body.clone();
    if body.get("kept").is_some() {
        let bytes = serde_json::to_vec(&body).map_or(usize::MAX, |b| b.len());
        if bytes > limit {
            tracing::warn!(job = %hash, "kept checkpoints left out: {} MB with the result, over the server's {} MB; a longer run will start over", bytes >> 20, limit >> 20);
            drop_kept(&mut body);
        }
    }
    body
}

fn drop_kept(body: &mut serde_json::Value) {
    if let Some(fields) = body.as_object_mut() {
        fields.remove("kept");
    }
}

/// Whether a refusal is of the kept checkpoints (their field, or the body's
/// size), not of the result.
fn refused_kept(status: u16, text: &str) -> bool {
    status == 413 || refused_field(text).starts_with("kept")
}

/// The field an error answer names (`{"field": ...}`), or "".
fn refused_field(text: &str) -> String {
    serde_json::from_str::<serde_json::Value>(text)
        .ok()
        .and_then(|v| v["field"].as_str().map(str::to_string))
        .unwrap_or_default()
}

/// Whether a 4xx answer to a result settles it: 409 (the job is done, or
/// the token was never the job's) or 422 from the result's checks. Anything
/// else (401 after a token change, a proxy's 404 or 413) may pass later.
fn final_refusal(status: u16, text: &str) -> bool {
    status == 409 || (status == 422 && refused_field(text).starts_with("result"))
}

/// The spool of pilots not told one: `$XDG_STATE_HOME/avmfss/spool`, else
/// `~/.local/state/avmfss/spool`, else under the temporary folder. One
/// folder for every pilot of a user, so that the next pilot on any node
/// sharing the home sends what an earlier one could not: the files are
/// named by job and a result the server already has is refused and dropped.
pub fn default_spool() -> PathBuf {
    std::env::var_os("XDG_STATE_HOME")
        .filter(|s| !s.is_empty())
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME")
                .filter(|s| !s.is_empty())
                .map(|h| PathBuf::from(h).join(".local").join("state"))
        })
        .unwrap_or_else(std::env::temp_dir)
        .join("avmfss")
        .join("spool")
}

/// Keeps a result to send again before the next lease, at the end, or at
/// the next start.
fn spool(shared: &Shared, hash: &str, body: &serde_json::Value) {
    // The result alone: checkpoints of hundreds of MB are not worth a disk
    // on a compute node, and a longer run can start over.
    let mut body = body.clone();
    drop_kept(&mut body);
    let path = shared.config.spool.join(format!("{hash}.json"));
    // Written whole under a temporary name, then renamed: a reader never
    // sees half a file.
    let partial = shared.config.spool.join(format!("{hash}.json.partial"));
    let written = std::fs::write(&partial, serde_json::to_vec(&body).expect("json"))
        .and_then(|()| std::fs::rename(&partial, &path));
    match written {
        Ok(()) => {
            tracing::warn!(job = %hash, "result kept in {}", path.display());
            shared.summary.lock().expect("lock").results_spooled += 1;
        }
        Err(io) => {
            tracing::error!(job = %hash, "result lost: cannot write {}: {io}", path.display())
        }
    }
}

fn report_failure(shared: &Shared, lease: &Lease, error: &str, deterministic: bool) {
    tracing::warn!(job = %lease.hash, "job failed: {error}");
    shared.summary.lock().expect("lock").jobs_failed += 1;
    let body = wire(&Failure {
        hash: lease.hash.clone(),
        token: lease.token.clone(),
        error: error.to_string(),
        deterministic,
    });
    if let Err(e) = shared
        .client
        .post("/api/workers/fail", &body, Duration::from_secs(60))
    {
        // The lease will expire and the job be queued again: nothing is lost.
        tracing::warn!(job = %lease.hash, "could not report the failure: {e:#}");
    }
}

/// Sends the spooled results; a refused one (its lease moved on) is dropped,
/// one that still cannot be sent stays.
fn resend_spooled(shared: &Shared) {
    let Ok(entries) = std::fs::read_dir(&shared.config.spool) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.extension().is_none_or(|e| e != "json") {
            continue;
        }
        let Ok(body) = std::fs::read(&path)
            .map_err(anyhow::Error::from)
            .and_then(|b| Ok(serde_json::from_slice::<serde_json::Value>(&b)?))
        else {
            continue;
        };
        match shared
            .client
            .post("/api/workers/result", &body, Duration::from_secs(30))
        {
            Ok(Answer::Ok(_)) => {
                let _ = std::fs::remove_file(&path);
                let mut s = shared.summary.lock().expect("lock");
                s.results_resent += 1;
                s.jobs_done += 1;
            }
            Ok(Answer::Refused(status, text)) if final_refusal(status, &text) => {
                let _ = std::fs::remove_file(&path);
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kept_checkpoints_too_large_or_refused_are_left_out_and_the_result_goes() {
        let body = serde_json::json!({"hash": "h", "result": {"x": 1}, "kept": {"last": "x".repeat(1000)}});
        let small = within_limit(&body, 100, "h");
        assert!(small.get("kept").is_none());
        assert_eq!(small["result"], body["result"]);
        assert_eq!(within_limit(&body, 10_000, "h"), body);
        assert!(refused_kept(413, ""));
        assert!(refused_kept(422, r#"{"field": "kept.last.spec"}"#));
        assert!(!refused_kept(422, r#"{"field": "result.sum_fs"}"#));
        assert!(!final_refusal(422, r#"{"field": "kept.last"}"#));
    }
}
