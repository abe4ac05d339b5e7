//! The SQLite store: the only module that speaks SQL.
//!
//! One file (`./avmfss.db` by default) in WAL mode. Writes go through a pool
//! of exactly one connection, so they are serialised in the process and
//! "database is locked" cannot drop one; reads use a pool of their own.
//! `synchronous = FULL` on the writer makes every committed claim and result
//! durable before it is acknowledged: a kill -9 of the server loses nothing
//! that was answered.

mod campaigns;
mod jobs;

use std::path::Path;
use std::str::FromStr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};

pub use campaigns::{
    CampaignJobState, CampaignRow, FailedJob, JobCounts, JobRow, StoreError, StoredResult,
};
pub use jobs::{ActiveWorker, Claimed, FinishedJob, JobCost};

/// Where a job stands: the four values of the `state` column.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    sqlx::Type,
    utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
pub enum JobState {
    /// Waiting for a worker or a pilot.
    Queued,
    /// Leased: a worker or a pilot runs it.
    Running,
    /// Its result is stored.
    Done,
    /// Failed for good: its attempts are spent.
    Failed,
}

impl JobState {
    pub const ALL: [JobState; 4] = [Self::Queued, Self::Running, Self::Done, Self::Failed];

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Done => "done",
            Self::Failed => "failed",
        }
    }
}

impl FromStr for JobState {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|state| state.as_str() == s)
            .ok_or_else(|| format!("unknown state '{s}'; use queued, running, done or failed"))
    }
}

/// How long a connection waits for a lock held by another process.
const BUSY_TIMEOUT: Duration = Duration::from_secs(30);

#[derive(Clone)]
pub struct Store {
    writer: SqlitePool,
    reader: SqlitePool,
    clock: Clock,
}

/// The store's clock (seconds since the Unix epoch): the system's, or one
/// that a test moves by hand, so lease expiry is tested without sleeping.
#[derive(Clone, Default)]
pub struct Clock(Option<Arc<Mutex<f64>>>);

impl Clock {
    /// A clock that stands at `start` until moved.
    pub fn manual(start: f64) -> Clock {
        Clock(Some(Arc::new(Mutex::new(start))))
    }

    pub fn now(&self) -> f64 {
        match &self.0 {
            None => SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_secs_f64())
                .unwrap_or(0.0),
            Some(t) => *t.lock().expect("the clock's lock"),
        }
    }

    /// Moves a manual clock on; a system clock cannot be moved.
    pub fn advance(&self, seconds: f64) {
        let t = self.0.as_ref().expect("only a manual clock is moved");
        *t.lock().expect("the clock's lock") += seconds;
    }
}

impl Store {
    /// A write transaction that takes SQLite's write lock at its start.
    /// A deferred one (`BEGIN`) that reads first and then writes fails at
    /// once with `SQLITE_BUSY`, without waiting out the busy timeout, when
    /// another connection (another process on the same file) wrote since its
    /// read began; `BEGIN IMMEDIATE` waits for the lock instead.
    async fn write(&self) -> Result<sqlx::Transaction<'static, sqlx::Sqlite>, sqlx::Error> {
        self.writer.begin_with("BEGIN IMMEDIATE").await
    }

    /// Opens (creating if needed) the database file and applies the
    /// embedded migrations.
    pub async fn open(path: &Path) -> Result<Store, sqlx::Error> {
        Store::open_with_clock(path, Clock::default()).await
    }

    /// The same with a given clock.
    pub async fn open_with_clock(path: &Path, clock: Clock) -> Result<Store, sqlx::Error> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)?;
        }
        let base = SqliteConnectOptions::from_str("sqlite://")?
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .busy_timeout(BUSY_TIMEOUT)
            .foreign_keys(true);
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(
                base.clone()
                    .synchronous(SqliteSynchronous::Full)
                    // 64 MiB of page cache: a campaign of 100 000 jobs is
                    // inserted without spilling pages mid-transaction.
                    .pragma("cache_size", "-65536"),
            )
            .await?;
        sqlx::migrate!("./migrations").run(&writer).await?;
        let reader = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(base.read_only(true))
            .await?;
        Ok(Store {
            writer,
            reader,
            clock,
        })
    }

    /// The store's time now.
    pub fn now(&self) -> f64 {
        self.clock.now()
    }
}
