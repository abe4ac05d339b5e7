//! Leases on the real SQLite store: expiry, late results, exactly-once results.

use avmfss::campaign::{expand, parse_json, Limits};
use avmfss::store::{CampaignJobState, Clock, Store};

use crate::support::{block_on, scratch_dir};

/// A store in `dir` on `clock` (the system's by default), holding one
/// campaign `name` of one state point with `seeds` jobs.
async fn campaign_store(dir: &std::path::Path, clock: &Clock, name: &str, seeds: u64) -> Store {
    let store = Store::open_with_clock(&dir.join("a.db"), clock.clone())
        .await
        .unwrap();
    let text = format!(
        r#"{{"name": "{name}", "grid": {{"p0": [3.8], "v0": [0.1], "N": [16], "seeds": {seeds}}}}}"#
    );
    let spec = parse_json(text.as_bytes()).unwrap();
    let jobs = expand(&spec, &Limits::default()).unwrap();
    store.create_campaign(&spec, &jobs).await.unwrap();
    store
}

#[test]
fn an_abandoned_lease_is_reclaimed_and_the_first_result_counts_once() {
    let dir = scratch_dir("lease");
    block_on(async {
        // The store's clock is moved by hand: expiry without sleeping.
        let clock = Clock::manual(1.0e9);
        let store = campaign_store(&dir, &clock, "l", 1).await;

        let first = store
            .claim("worker-a", 0.3)
            .await
            .unwrap()
            .expect("a job to claim");
        assert!(
            store.claim("worker-b", 0.3).await.unwrap().is_none(),
            "one job, claimed once"
        );
        assert!(store
            .heartbeat(&first.hash, &first.token, 0.3)
            .await
            .unwrap());
        // worker-a goes silent; its lease runs out and the reaper re-queues.
        clock.advance(0.29);
        assert_eq!(store.reap(3).await.unwrap(), 0, "not expired yet");
        clock.advance(0.02);
        assert_eq!(store.reap(3).await.unwrap(), 1);
        assert!(
            !store
                .heartbeat(&first.hash, &first.token, 0.3)
                .await
                .unwrap(),
            "the old lease is gone"
        );

        let second = store
            .claim("worker-b", 30.0)
            .await
            .unwrap()
            .expect("reclaimed");
        assert_eq!(second.hash, first.hash);
        assert_eq!(second.attempts, 2);
        assert_ne!(second.token, first.token);
        // The late result of the first worker still counts (the job is not
        // done, and a job's result is deterministic)...
        let late = store
            .complete(
                &first.hash,
                &first.token,
                "worker-a",
                "{}",
                avmfss::store::JobCost {
                    wall_seconds: 1.0,
                    cpu_seconds: None,
                },
            )
            .await
            .unwrap();
        assert!(
            late.is_some(),
            "a late result of a job not done is accepted"
        );
        // ...and the second copy, though it holds the lease, is not stored again.
        assert!(store
            .complete(
                &second.hash,
                &second.token,
                "worker-b",
                "{}",
                avmfss::store::JobCost {
                    wall_seconds: 1.0,
                    cpu_seconds: None
                }
            )
            .await
            .unwrap()
            .is_none());
        assert!(!store
            .fail(&second.hash, &second.token, "late failure", 3)
            .await
            .unwrap());
        let jobs = store.campaign_jobs(1, None).await.unwrap();
        assert_eq!(
            (jobs[0].state, jobs[0].attempts),
            (CampaignJobState::Done, 2)
        );
        assert_eq!(jobs[0].done_by.as_deref(), Some("worker-a (late)"));
        assert_eq!(store.campaign_results(1).await.unwrap().len(), 1);
    });
}

#[test]
fn failures_are_retried_then_kept_with_their_message() {
    let dir = scratch_dir("failures");
    block_on(async {
        let store = campaign_store(&dir, &Clock::default(), "f", 1).await;
        for attempt in 1..=2 {
            let job = store.claim("w", 10.0).await.unwrap().expect("queued again");
            assert_eq!(job.attempts, attempt);
            assert!(store
                .fail(&job.hash, &job.token, &format!("boom {attempt}"), 2)
                .await
                .unwrap());
        }
        assert!(
            store.claim("w", 10.0).await.unwrap().is_none(),
            "a failed job is not retried past the limit"
        );
        let failed = store
            .campaign_jobs(1, Some(CampaignJobState::Failed))
            .await
            .unwrap();
        assert_eq!(failed.len(), 1);
        assert_eq!(failed[0].error.as_deref(), Some("boom 2"));
    });
}

#[test]
fn a_restart_returns_dead_local_leases_and_fails_a_job_that_keeps_killing_the_server() {
    let dir = scratch_dir("recover");
    block_on(async {
        let store = campaign_store(&dir, &Clock::default(), "r", 2).await;
        let local = store.claim("local-old-0", 600.0).await.unwrap().unwrap();
        let remote = store.claim("remote:pilot", 600.0).await.unwrap().unwrap();
        // A new instance: the local lease comes back at once, not counted;
        // the pilot's keeps its expiry.
        assert_eq!(store.start_instance("new1", 2).await.unwrap(), 1);
        let state = |rows: &[avmfss::store::JobRow], hash: &str| {
            let j = rows.iter().find(|j| j.hash == hash).unwrap();
            (j.state, j.attempts)
        };
        let rows = store.campaign_jobs(1, None).await.unwrap();
        assert_eq!(state(&rows, &local.hash), (CampaignJobState::Queued, 0));
        assert_eq!(state(&rows, &remote.hash), (CampaignJobState::Running, 1));
        // The same job running when the server dies a second time: failed,
        // with the reason.
        let again = store.claim("local-new1-0", 600.0).await.unwrap().unwrap();
        assert_eq!(again.hash, local.hash);
        assert_eq!(store.start_instance("new2", 2).await.unwrap(), 1);
        let rows = store.campaign_jobs(1, None).await.unwrap();
        let job = rows.iter().find(|j| j.hash == local.hash).unwrap();
        assert_eq!(job.state, CampaignJobState::Failed);
        assert!(
            job.error
                .as_deref()
                .unwrap()
                .contains("died while running this job 2 times"),
            "{job:?}"
        );
        assert_eq!(state(&rows, &remote.hash), (CampaignJobState::Running, 1));
    });
}

#[test]
fn a_long_job_that_outlives_unrelated_server_deaths_is_not_blamed_for_them() {
    let dir = scratch_dir("recover-reset");
    block_on(async {
        let clock = Clock::manual(1.0e9);
        let store = campaign_store(&dir, &clock, "long", 1).await;
        let state = || async { store.campaign_jobs(1, None).await.unwrap()[0].state };
        // Runs `secs` (heart-beating every 10 s), then the server dies.
        let run = |instance: &'static str, secs: f64| {
            let (store, clock) = (store.clone(), clock.clone());
            async move {
                let job = store
                    .claim(&format!("local-{instance}-0"), 600.0)
                    .await
                    .unwrap()
                    .unwrap();
                let mut t = 0.0;
                while t + 10.0 <= secs {
                    clock.advance(10.0);
                    t += 10.0;
                    assert!(store.heartbeat(&job.hash, &job.token, 600.0).await.unwrap());
                }
                clock.advance(secs - t);
                assert_eq!(store.start_instance(instance, 3).await.unwrap(), 1);
            }
        };
        // Three deaths of the server at a limit of three, but the second
        // run got past the point where the first died: that one is not
        // counted against the job.
        run("a", 100.0).await;
        run("b", 200.0).await;
        run("c", 50.0).await;
        assert_eq!(
            state().await,
            CampaignJobState::Queued,
            "two deaths count, not three"
        );
        // A job that dies at the same point every time is still caught.
        run("d", 50.0).await;
        assert_eq!(state().await, CampaignJobState::Failed);
    });
}

/// A job's cost is its CPU time where its result measured it, else (a
/// result of an older release or pilot) its wall time: the campaign's
/// measured cost adds them so, and the jobs table shows both.
#[test]
fn a_campaign_costs_its_jobs_cpu_seconds_or_their_wall_seconds_where_unmeasured() {
    let dir = scratch_dir("cpu-cost");
    block_on(async {
        let store = campaign_store(&dir, &Clock::default(), "c", 2).await;
        let a = store.claim("w", 600.0).await.unwrap().unwrap();
        let b = store.claim("w", 600.0).await.unwrap().unwrap();
        let cost = |wall_seconds, cpu_seconds| avmfss::store::JobCost {
            wall_seconds,
            cpu_seconds,
        };
        // A busy machine: 10 s of wall for 4 s of CPU.
        store
            .complete(&a.hash, &a.token, "w", "{}", cost(10.0, Some(4.0)))
            .await
            .unwrap();
        store
            .complete(&b.hash, &b.token, "w", "{}", cost(6.0, None))
            .await
            .unwrap();
        let costs = store.campaign_costs(1).await.unwrap();
        let total: f64 = costs.iter().map(|c| c.core_seconds).sum();
        assert_eq!(total, 10.0, "{costs:?}");
        let rows = store.campaign_jobs(1, None).await.unwrap();
        let row = rows.iter().find(|j| j.hash == a.hash).unwrap();
        assert_eq!((row.wall_seconds, row.cpu_seconds), (Some(10.0), Some(4.0)));
    });
}
