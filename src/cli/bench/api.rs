//! `avmfss bench api`: how fast the tables and campaign reads answer while
//! every core simulates and a large campaign's analysis keeps refreshing.
//!
//! A server runs in this process on a scratch database with one local
//! worker per core. A campaign of `--jobs` small jobs runs to completion
//! first; then its seeds are raised so that results keep arriving (each one
//! refreshes the analysis of the whole campaign), and readers request the
//! campaign, its state points, lengths and fits in a loop. Reported per
//! route: requests, median, 99th percentile and slowest.

use std::fmt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{ensure, Context, Result};
use serde_json::json;

use crate::service::server::{start, ServeConfig};

#[derive(clap::Args, Clone, Debug)]
pub struct ApiBenchArgs {
    /// Finished jobs in the campaign before reading starts (at least 10).
    #[arg(long, default_value_t = 500)]
    pub jobs: u64,
    /// Seconds of reading while results arrive.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Reader threads.
    #[arg(long, default_value_t = 2)]
    pub readers: usize,
    /// Local workers [default: the number of cores].
    #[arg(long)]
    pub workers: Option<usize>,
}

/// Latencies of one route.
#[derive(Clone, Debug)]
pub struct RouteTiming {
    pub route: String,
    pub requests: usize,
    pub p50: Duration,
    pub p99: Duration,
    pub max: Duration,
}

#[derive(Clone, Debug)]
pub struct ApiBenchReport {
    pub workers: usize,
    pub jobs_before: u64,
    /// Results that arrived (and refreshed the analysis) while reading.
    pub results_during: i64,
    pub seconds: f64,
    pub routes: Vec<RouteTiming>,
}

impl fmt::Display for ApiBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} workers simulating; campaign of {} finished jobs, {} more results folded in during {:.0} s of reads",
            self.workers, self.jobs_before, self.results_during, self.seconds
        )?;
        writeln!(
            f,
            "{:<44} {:>8} {:>9} {:>9} {:>9}",
            "route", "requests", "p50 ms", "p99 ms", "max ms"
        )?;
        for r in &self.routes {
            writeln!(
                f,
                "{:<44} {:>8} {:>9.2} {:>9.2} {:>9.2}",
                r.route,
                r.requests,
                r.p50.as_secs_f64() * 1e3,
                r.p99.as_secs_f64() * 1e3,
                r.max.as_secs_f64() * 1e3
            )?;
        }
        Ok(())
    }
}

fn quantile(sorted: &[Duration], q: f64) -> Duration {
    let at = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[at.min(sorted.len() - 1)]
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(60)))
        .build()
        .into()
}

fn get_json(agent: &ureq::Agent, url: &str) -> Result<serde_json::Value> {
    Ok(agent.get(url).call()?.body_mut().read_json()?)
}

fn post_json(
    agent: &ureq::Agent,
    url: &str,
    body: &serde_json::Value,
) -> Result<serde_json::Value> {
    let mut response = agent.post(url).send_json(body)?;
    let status = response.status();
    let answer: serde_json::Value = response.body_mut().read_json()?;
    ensure!(status.is_success(), "POST {url}: {status}: {answer}");
    Ok(answer)
}

/// The grid: 5 v0 by 2 N at one p0, with enough seeds for `jobs`.
fn campaign(seeds: u64) -> serde_json::Value {
    json!({
        "name": "bench-api",
        "grid": {"p0": [3.8], "v0": [0.3, 0.4, 0.5, 0.6, 0.7], "N": [16, 36], "seeds": seeds},
        "run": {"t_equil": 1, "t_run": 20},
        "observe": {"t_lag_max": 10, "origin_interval": 1}
    })
}

pub fn run(args: &ApiBenchArgs) -> Result<ApiBenchReport> {
    ensure!(args.jobs >= 10, "--jobs: at least 10");
    ensure!(
        args.seconds.is_finite() && args.seconds > 0.0,
        "--seconds: must be > 0"
    );
    ensure!(args.readers >= 1, "--readers: at least 1");
    let workers = args.workers.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let dir: PathBuf =
        std::env::temp_dir().join(format!("avmfss-bench-api-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let runtime = tokio::runtime::Runtime::new()?;
    let running = runtime.block_on(start(
        ServeConfig::new(dir.join("bench.db"), "127.0.0.1:0".into(), workers),
        false,
    ))?;
    let base = format!("http://{}", running.addr);
    let outcome = measure(args, workers, &base);
    runtime.block_on(running.stop())?;
    let _ = std::fs::remove_dir_all(&dir);
    outcome
}

fn measure(args: &ApiBenchArgs, workers: usize, base: &str) -> Result<ApiBenchReport> {
    let client = agent();
    let seeds = args.jobs.div_ceil(10);
    let created = post_json(&client, &format!("{base}/api/campaigns"), &campaign(seeds))?;
    let id = created["id"].as_i64().context("a campaign id")?;
    let jobs_before = seeds * 10;
    eprintln!("running {jobs_before} jobs on {workers} workers ...");
    let done = |c: &serde_json::Value| c["jobs"]["done"].as_i64().unwrap_or(0);
    loop {
        let c = get_json(&client, &format!("{base}/api/campaigns/{id}"))?;
        let failed = c["jobs"]["failed"].as_i64().unwrap_or(0);
        ensure!(failed == 0, "{failed} bench jobs failed");
        if c["state"] == "done" && c["results_analysed"].as_i64() == Some(done(&c)) {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    // More seeds than the window can run: results arrive all through it.
    let more = json!({"grid": {"seeds": seeds * 4}});
    post_json(&client, &format!("{base}/api/campaigns/{id}/extend"), &more)?;
    let routes: Vec<String> = [
        "",
        "/statepoints",
        "/lengths",
        "/fits",
        "/statepoints?format=csv",
    ]
    .iter()
    .map(|r| format!("/api/campaigns/{id}{r}"))
    .collect();
    eprintln!("reading for {} s while results arrive ...", args.seconds);
    let window = Duration::from_secs_f64(args.seconds);
    let started = Instant::now();
    let timings: Vec<Vec<(usize, Duration)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..args.readers)
            .map(|reader| {
                let routes = &routes;
                scope.spawn(move || -> Result<Vec<(usize, Duration)>> {
                    let agent = agent();
                    let mut out = Vec::new();
                    let mut i = reader;
                    while started.elapsed() < window {
                        let route = i % routes.len();
                        let t = Instant::now();
                        let mut response = agent.get(format!("{base}{}", routes[route])).call()?;
                        let status = response.status();
                        response.body_mut().read_to_vec()?;
                        ensure!(status.is_success(), "GET {}: {status}", routes[route]);
                        out.push((route, t.elapsed()));
                        i += 1;
                    }
                    Ok(out)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("a reader thread"))
            .collect::<Result<Vec<_>>>()
    })?;
    let seconds = started.elapsed().as_secs_f64();
    let c = get_json(&client, &format!("{base}/api/campaigns/{id}"))?;
    let results_during = c["results_analysed"].as_i64().unwrap_or(0) - jobs_before as i64;
    let all: Vec<(usize, Duration)> = timings.into_iter().flatten().collect();
    let mut report = Vec::new();
    for (r, route) in routes.iter().enumerate() {
        let mut ts: Vec<Duration> = all
            .iter()
            .filter(|(k, _)| *k == r)
            .map(|(_, t)| *t)
            .collect();
        if ts.is_empty() {
            continue;
        }
        ts.sort();
        report.push(RouteTiming {
            route: route.replace(&format!("/{id}"), "/{id}"),
            requests: ts.len(),
            p50: quantile(&ts, 0.5),
            p99: quantile(&ts, 0.99),
            max: *ts.last().expect("non-empty"),
        });
    }
    let mut every: Vec<Duration> = all.iter().map(|(_, t)| *t).collect();
    every.sort();
    if !every.is_empty() {
        report.push(RouteTiming {
            route: "all reads".into(),
            requests: every.len(),
            p50: quantile(&every, 0.5),
            p99: quantile(&every, 0.99),
            max: *every.last().expect("non-empty"),
        });
    }
    Ok(ApiBenchReport {
        workers,
        jobs_before,
        results_during,
        seconds,
        routes: report,
    })
}
