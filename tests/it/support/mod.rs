//! What the integration tests share: the server ([`server::Server`]: in
//! this process by default, a process for the tests that kill or restart
//! it); the simulator's set-ups ([`sim`]); the binary ([`avmfss`]),
//! scratch folders, a runtime, polling, and the stored jobs and results.

mod in_process;
pub mod server;
pub mod sim;

use std::path::Path;
use std::time::{Duration, Instant};

pub use server::Server;

/// A fresh folder for one test's files, removed when the test ends (keep
/// it declared before any server using it, so the server is dropped first).
pub struct Scratch(tempfile::TempDir);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.0.path()
    }
}

pub fn scratch_dir(name: &str) -> Scratch {
    Scratch(
        tempfile::Builder::new()
            .prefix(&format!("avmfss-{name}-"))
            .tempdir()
            .expect("a scratch folder"),
    )
}

/// Runs a future on a fresh runtime (tests read the real SQLite file).
pub fn block_on<F: std::future::Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(f)
}

/// Polls `f` until it holds, failing the test after `within`.
pub fn wait_until(what: &str, within: Duration, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + within;
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(30));
    }
}

/// The `avmfss` binary this build made, to run as a user would.
pub fn avmfss() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_avmfss"))
}

/// The jobs of a campaign, read from the SQLite file.
pub fn stored_jobs(db: &Path, id: i64) -> Vec<avmfss::store::JobRow> {
    block_on(async {
        let store = avmfss::store::Store::open(db).await.unwrap();
        store.campaign_jobs(id, None).await.unwrap()
    })
}

/// The stored results of a campaign as the store holds them (JSON text).
pub fn stored_result_texts(db: &Path, id: i64) -> Vec<String> {
    block_on(async {
        let store = avmfss::store::Store::open(db).await.unwrap();
        store.campaign_results(id).await.unwrap()
    })
}

/// The stored results of a campaign, parsed.
pub fn stored_results(db: &Path, id: i64) -> Vec<avmfss::job::JobResult> {
    stored_result_texts(db, id)
        .iter()
        .map(|text| serde_json::from_str(text).unwrap())
        .collect()
}

/// A result without its timings, the fields two runs differ in.
pub fn strip_wall(r: avmfss::job::JobResult) -> avmfss::job::JobResult {
    r.without_timings()
}
