//! Campaigns: the spec (TOML or JSON), its validation, and its expansion
//! into jobs, each named by a hash of its canonical parameters.

mod changes;
mod expand;
mod spec;

pub use changes::{changes, Change};

pub use expand::{
    check_job_count, expand, extended_template, grid_key, jobs_for_seeds, run_lengths, ExpandedJob,
    MAX_TARGET_SEEDS,
};
pub use spec::{
    check_json_syntax, parse_json, parse_json_as, parse_json_object, parse_toml, CampaignSpec,
    Grid, Limits, Model, Observe, Run, RunLength, Seeds, Target,
};
