//! `avmfss slurm submit` and `avmfss slurm status`: pilots as a Slurm job
//! array. The service stays the single source of truth: a pilot that Slurm
//! no longer lists may have finished or been killed, and only its leases
//! (expired or delivered) say which of its jobs are done.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

/// The job name of every pilot, so `squeue -n` finds them.
pub const JOB_NAME: &str = "avmfss-pilot";

#[derive(Clone, Debug)]
pub struct SubmitConfig {
    pub server: String,
    pub pilots: usize,
    pub partition: Option<String>,
    /// Slurm's `--time`, `HH:MM:SS` (or `D-HH:MM:SS`).
    pub time: String,
    pub cpus_per_task: usize,
    /// The avmfss binary the nodes run (this one by default).
    pub binary: PathBuf,
    /// Where pilots write their logs and spool undeliverable results.
    pub workdir: PathBuf,
    /// Each pilot leases at most this many jobs (`pilot --max-leases`).
    pub max_leases: Option<u64>,
}

/// Seconds in a Slurm time limit: `[D-]HH:MM:SS`, `MM:SS` or `MM`.
pub fn time_limit_seconds(limit: &str) -> Result<u64> {
    let (days, rest) = match limit.split_once('-') {
        Some((d, r)) => (d.parse::<u64>().context("days")?, r),
        None => (0, limit),
    };
    let parts: Vec<u64> = rest
        .split(':')
        .map(|p| p.parse::<u64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--time: '{limit}' is not HH:MM:SS"))?;
    let seconds = match parts.as_slice() {
        [m] => m * 60,
        [m, s] => m * 60 + s,
        [h, m, s] => h * 3600 + m * 60 + s,
        _ => bail!("--time: '{limit}' is not HH:MM:SS"),
    };
    Ok(days * 86_400 + seconds)
}

fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The sbatch script: a job array of `pilots` pilots. Each pilot stops
/// taking jobs in time to finish before the allocation ends (a margin of
/// 5% or at least 60 s), and leaves after 2 minutes without work.
pub fn script(config: &SubmitConfig) -> Result<String> {
    if config.pilots == 0 {
        bail!("--pilots: at least 1");
    }
    if config.cpus_per_task == 0 {
        bail!("--cpus-per-task: at least 1");
    }
    let limit = time_limit_seconds(&config.time)?;
    let margin = (limit / 20).max(60);
    if limit <= margin {
        bail!(
            "--time: {} leaves no time to work after a {margin} s margin",
            config.time
        );
    }
    let max_time = limit - margin;
    let mut s = String::from("#!/bin/bash\n");
    s += &format!("#SBATCH --job-name={JOB_NAME}\n");
    s += &format!("#SBATCH --array=0-{}\n", config.pilots - 1);
    s += "#SBATCH --ntasks=1\n";
    s += &format!("#SBATCH --cpus-per-task={}\n", config.cpus_per_task);
    s += &format!("#SBATCH --time={}\n", config.time);
    if let Some(p) = &config.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    let workdir = config.workdir.display().to_string();
    s += &format!("#SBATCH --output={workdir}/{JOB_NAME}-%A_%a.out\n");
    s += "# The token, if the server needs one, comes from AVMFSS_TOKEN in the\n";
    s += "# environment of sbatch (exported to the job), never from this file.\n";
    s += "set -euo pipefail\n";
    s += &format!(
        "exec {} pilot --server {} --threads {} --max-idle 120 --max-time {max_time}{} --spool {}/spool\n",
        quote(&config.binary.display().to_string()),
        quote(&config.server),
        config.cpus_per_task,
        config
            .max_leases
            .map(|n| format!(" --max-leases {n}"))
            .unwrap_or_default(),
        quote(&workdir),
    );
    Ok(s)
}

/// Writes the script into the work folder and submits it; returns the
/// Slurm job id and the script's path.
pub fn submit(config: &SubmitConfig, token: Option<&str>) -> Result<(String, PathBuf)> {
    std::fs::create_dir_all(&config.workdir)?;
    let text = script(config)?;
    let path = config
        .workdir
        .join(format!("{JOB_NAME}-{}.sbatch", std::process::id()));
    std::fs::write(&path, &text)?;
    let mut command = Command::new("sbatch");
    command.arg("--parsable").arg(&path);
    if let Some(t) = token {
        command.env("AVMFSS_TOKEN", t);
    }
    let out = command
        .output()
        .context("running sbatch (is Slurm installed here?)")?;
    if !out.status.success() {
        bail!(
            "sbatch failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let id = String::from_utf8_lossy(&out.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap_or("")
        .to_string();
    Ok((id, path))
}

/// A pilot as Slurm lists it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SlurmPilot {
    pub job: String,
    pub state: String,
    pub elapsed: String,
    pub reason: String,
}

/// The pilots that `squeue` lists now.
pub fn squeue() -> Result<Vec<SlurmPilot>> {
    let out = Command::new("squeue")
        .args(["-h", "-r", "-n", JOB_NAME, "-o", "%i|%T|%M|%R"])
        .output()
        .context("running squeue")?;
    if !out.status.success() {
        bail!(
            "squeue failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split('|').collect();
            (f.len() == 4).then(|| SlurmPilot {
                job: f[0].to_string(),
                state: f[1].to_string(),
                elapsed: f[2].to_string(),
                reason: f[3].to_string(),
            })
        })
        .collect())
}

/// A table of the pilots in Slurm beside the workers holding leases.
pub fn status_table(pilots: &[SlurmPilot], workers: &serde_json::Value) -> String {
    let mut out = String::from("Slurm pilots (squeue):\n");
    if pilots.is_empty() {
        out += "  none listed (finished, cancelled or lost: the leases decide what they did)\n";
    }
    for p in pilots {
        out += &format!(
            "  {:<16} {:<12} {:>10}  {}\n",
            p.job, p.state, p.elapsed, p.reason
        );
    }
    out += "Workers holding leases (the service):\n";
    let list = workers.as_array().cloned().unwrap_or_default();
    if list.is_empty() {
        out += "  none\n";
    }
    for w in list {
        out += &format!(
            "  {:<48} {} running, lease renewed within {:.0} s\n",
            w["owner"].as_str().unwrap_or("?"),
            w["running"],
            w["lease_left_seconds"].as_f64().unwrap_or(0.0)
        );
    }
    out
}

/// The folder pilots work in by default.
pub fn default_workdir() -> PathBuf {
    Path::new("avmfss-pilots").to_path_buf()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slurm_time_limits_in_every_form() {
        assert_eq!(time_limit_seconds("30").unwrap(), 1800);
        assert_eq!(time_limit_seconds("05:30").unwrap(), 330);
        assert_eq!(time_limit_seconds("02:00:10").unwrap(), 7210);
        assert_eq!(time_limit_seconds("1-00:00:00").unwrap(), 86_400);
        assert_eq!(time_limit_seconds("2-01:00:00").unwrap(), 2 * 86_400 + 3600);
        for bad in ["", "1:2:3:4", "ab", "x-01:00:00", "-5"] {
            assert!(time_limit_seconds(bad).is_err(), "'{bad}' accepted");
        }
    }

    #[test]
    fn quoting_survives_single_quotes() {
        assert_eq!(quote("a b"), "'a b'");
        assert_eq!(quote("it's"), r"'it'\''s'");
    }
}
