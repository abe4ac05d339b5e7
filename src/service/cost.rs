//! This machine's cost model as the server holds it: measured (or read from
//! its cache) once, then re-read whenever the cache file changes, so the
//! campaigns' views, their dry runs and the targets price by what the jobs
//! finished since have taught it, as `avmfss plan` does.

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::SystemTime;

use crate::plan::{cached_model, learned_model, CostModel, ModelSource};

/// A file's modification time, length and inode (the cache is replaced by
/// a rename: a new file, whatever its time and length).
type Stamp = (SystemTime, u64, u64);

pub struct CostModels {
    path: PathBuf,
    /// The model as first measured or read: what stands when the cache
    /// cannot be read again.
    first: tokio::sync::OnceCell<(CostModel, ModelSource)>,
    /// The last one read, and the cache file's stamp then.
    latest: Mutex<Option<(Stamp, (CostModel, ModelSource))>>,
}

impl CostModels {
    pub fn new(path: PathBuf) -> CostModels {
        CostModels {
            path,
            first: tokio::sync::OnceCell::new(),
            latest: Mutex::new(None),
        }
    }

    /// Measures the model, or reads it from its cache, on the first call (a
    /// few seconds, off the runtime); then as [`CostModels::current`].
    pub async fn get(&self) -> anyhow::Result<(CostModel, ModelSource)> {
        self.first
            .get_or_try_init(|| async {
                let path = self.path.clone();
                tokio::task::spawn_blocking(move || cached_model(&path))
                    .await
                    .map_err(|e| anyhow::anyhow!("calibration panicked: {e}"))?
            })
            .await?;
        Ok(self.current().expect("measured above"))
    }

    /// The model as the cache holds it now, or `None` before the first is
    /// measured. The file is read again only when it changed since (a stat
    /// per call; the file is a few kilobytes).
    pub fn current(&self) -> Option<(CostModel, ModelSource)> {
        let first = self.first.get()?;
        let modified = std::fs::metadata(&self.path)
            .and_then(|m| Ok((m.modified()?, m.len(), inode(&m))))
            .ok();
        let mut latest = self.latest.lock().expect("cost model");
        if let (Some(at), Some((seen, model))) = (modified, latest.as_ref()) {
            if at == *seen {
                return Some(model.clone());
            }
        }
        let model = learned_model(&self.path).unwrap_or_else(|| first.clone());
        if let Some(at) = modified {
            *latest = Some((at, model.clone()));
        }
        Some(model)
    }
}

#[cfg(unix)]
fn inode(m: &std::fs::Metadata) -> u64 {
    std::os::unix::fs::MetadataExt::ino(m)
}

#[cfg(not(unix))]
fn inode(_: &std::fs::Metadata) -> u64 {
    0
}
