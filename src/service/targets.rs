//! A campaign's precision targets applied on the server: the campaign's
//! runs read once, the round planned in the core (`targets::plan`),
//! its jobs and decisions written in one transaction.

use std::sync::Arc;

use crate::analysis::campaign::CampaignAnalysis;
use crate::plan::CostModel;
use crate::service::cost::CostModels;
use crate::store::{Store, StoreError};
use crate::targets::{PointProgress, Round, RoundInputs, TargetDecision, TargetState};

/// A campaign against its precision targets.
#[derive(Clone, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct TargetView {
    pub state: TargetState,
    /// Core-hours spent by the done jobs, and projected with those queued.
    pub spent_core_hours: f64,
    pub projected_core_hours: f64,
    pub statepoints: Vec<PointProgress>,
    /// Every decision so far, oldest first.
    pub decisions: Vec<TargetDecision>,
}

/// A round applied: where the campaign stands, and how many jobs it queued.
pub struct Applied {
    pub view: TargetView,
    pub queued: usize,
}

/// Plans a round of the campaign's targets on the analysis just built and
/// queues its jobs, and says where the campaign stands. `None` for a
/// campaign without targets (or cancelled).
pub async fn apply(
    store: &Store,
    cost_model: &CostModels,
    campaign: i64,
    analysis: Arc<CampaignAnalysis>,
) -> anyhow::Result<Option<Applied>> {
    let row = store.campaign(campaign).await?;
    // A cancelled campaign gets no more seeds.
    if row.spec.target.is_none() || row.cancelled {
        return Ok(None);
    }
    let costs = store.campaign_costs(campaign).await?;
    // Until this machine's model is measured, the nominal one: either is
    // scaled by what the campaign's done jobs cost.
    let model = cost_model
        .current()
        .map_or_else(CostModel::nominal, |(model, _)| model);
    let now = store.now();
    // Planned off the runtime (a round of 100 000 state points takes about
    // a second), with the jobs the plan needs read in between.
    let (reader, runtime) = (store.clone(), tokio::runtime::Handle::current());
    let round = tokio::task::spawn_blocking(move || -> anyhow::Result<Round> {
        let (statepoints, lengths) = (analysis.statepoints(), analysis.lengths());
        let planned = crate::targets::plan(&RoundInputs {
            target: &row.spec.target,
            costs: &costs,
            statepoints: &statepoints,
            lengths: &lengths,
            model: &model,
            now,
        });
        // Only the runs the round continues or extends are read.
        let jobs = runtime.block_on(reader.seed_jobs(campaign, &planned.jobs_needed()))?;
        Ok(planned.round(&jobs).map_err(|e| {
            StoreError::Corrupt(format!("a job template of campaign {campaign}: {e}"))
        })?)
    })
    .await??;
    for warning in &round.warnings {
        tracing::warn!(campaign, "targets: {warning}");
    }
    for d in &round.decisions {
        tracing::info!(
            campaign,
            p0 = d.p0,
            v0 = d.v0,
            n = d.n,
            jobs = d.jobs_added,
            "target: {}",
            d.reason
        );
    }
    if !round.jobs.is_empty() {
        store
            .add_target_jobs(campaign, &round.jobs, &round.extends, &round.decisions)
            .await?;
    }
    Ok(Some(Applied {
        queued: round.jobs.len(),
        view: TargetView {
            state: round.state,
            spent_core_hours: round.spent_core_hours,
            projected_core_hours: round.projected_core_hours,
            statepoints: round.points,
            decisions: store.target_decisions(campaign).await?,
        },
    }))
}
