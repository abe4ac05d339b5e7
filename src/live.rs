//! Live analysis: each campaign's `CampaignAnalysis`, built from the store
//! the first time it is needed and then refreshed one accepted result at a
//! time, off the async runtime. Each refresh is announced as an event.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use tokio::sync::broadcast;

use crate::analysis::campaign::{CampaignAnalysis, JobSample};
use crate::job::JobResult;
use crate::queue::Event;
use crate::store::{FinishedJob, Store, StoreError};

/// One campaign's analysis, shared by readers and the refresher.
pub type Shared = Arc<Mutex<CampaignAnalysis>>;

#[derive(Clone)]
pub struct Analyses {
    store: Store,
    cache: Arc<Mutex<HashMap<i64, Shared>>>,
    events: broadcast::Sender<Event>,
}

fn samples(texts: &[String]) -> Vec<JobSample> {
    texts
        .iter()
        .filter_map(|t| match serde_json::from_str::<JobResult>(t) {
            Ok(r) => Some(JobSample::from(&r)),
            Err(e) => {
                tracing::error!("a stored result does not parse: {e}");
                None
            }
        })
        .collect()
}

impl Analyses {
    pub fn new(store: Store, events: broadcast::Sender<Event>) -> Self {
        Analyses {
            store,
            cache: Arc::new(Mutex::new(HashMap::new())),
            events,
        }
    }

    /// The campaign's analysis, built from every stored result if this is
    /// the first request for it.
    pub async fn get(&self, campaign: i64) -> Result<Shared, StoreError> {
        if let Some(a) = self.cache.lock().expect("cache lock").get(&campaign) {
            return Ok(a.clone());
        }
        let settings = self.store.campaign(campaign).await?.spec.analysis;
        let texts = self.store.campaign_results(campaign).await?;
        let built = tokio::task::spawn_blocking(move || {
            CampaignAnalysis::from_samples(settings, samples(&texts))
        })
        .await
        .expect("the analysis does not panic");
        let mut cache = self.cache.lock().expect("cache lock");
        // Another request may have built it meanwhile; keep the first.
        Ok(cache
            .entry(campaign)
            .or_insert_with(|| Arc::new(Mutex::new(built)))
            .clone())
    }

    /// Folds accepted results into the analyses of their campaigns: each
    /// touched state point and p0 is refreshed once per batch.
    async fn on_jobs_done(&self, finished: Vec<FinishedJob>) -> Result<(), StoreError> {
        let mut by_campaign: HashMap<i64, Vec<String>> = HashMap::new();
        for job in &finished {
            let Some(text) = self.store.result(&job.hash).await? else {
                continue;
            };
            for &campaign in &job.campaigns {
                by_campaign.entry(campaign).or_default().push(text.clone());
            }
        }
        for (campaign, texts) in by_campaign {
            let cached = self
                .cache
                .lock()
                .expect("cache lock")
                .get(&campaign)
                .cloned();
            let keys = match cached {
                Some(shared) => tokio::task::spawn_blocking(move || {
                    shared
                        .lock()
                        .expect("analysis lock")
                        .add_many(samples(&texts))
                })
                .await
                .expect("the analysis does not panic"),
                // Not built yet: building reads every result, these too.
                None => {
                    let shared = self.get(campaign).await?;
                    let analysis = shared.lock().expect("analysis lock");
                    samples(&texts)
                        .iter()
                        .map(|s| s.key)
                        .filter(|k| analysis.curves(k).is_some())
                        .collect()
                }
            };
            for key in keys {
                let _ = self.events.send(Event::StatePoint {
                    campaign,
                    p0: key.p0.0,
                    v0: key.v0.0,
                    n: key.n,
                });
            }
        }
        Ok(())
    }

    /// Follows the queue's events until the channel closes.
    pub fn spawn_listener(&self) -> tokio::task::JoinHandle<()> {
        let me = self.clone();
        let mut events = self.events.subscribe();
        tokio::spawn(async move {
            loop {
                match events.recv().await {
                    Ok(Event::JobDone(first)) => {
                        // Take every result already waiting, to refresh once.
                        let mut batch = vec![first];
                        while let Ok(event) = events.try_recv() {
                            if let Event::JobDone(more) = event {
                                batch.push(more);
                            }
                        }
                        if let Err(e) = me.on_jobs_done(batch).await {
                            tracing::error!("live analysis: {e}");
                        }
                    }
                    Ok(_) => {}
                    Err(broadcast::error::RecvError::Lagged(missed)) => {
                        // Some results were not folded in: rebuild from the store.
                        tracing::warn!("live analysis missed {missed} events; rebuilding");
                        me.cache.lock().expect("cache lock").clear();
                    }
                    Err(broadcast::error::RecvError::Closed) => return,
                }
            }
        })
    }
}
