//! Campaigns: the spec (TOML or JSON), its validation, and its expansion
//! into jobs, each named by a hash of its canonical parameters.

mod changes;
mod expand;
mod spec;
mod step;

pub use changes::{changes, Change};

pub use expand::{
    check_job_count, dt_choices, expand, extended_template, jobs_for_seeds, run_lengths,
    ExpandedJob, MAX_TARGET_SEEDS,
};
pub use spec::{
    check_json_syntax, parse_json, parse_json_as, parse_json_object, parse_toml, CampaignRun,
    CampaignSpec, Grid, Limits, Model, Observe, Run, RunLength, Seeds, Target,
};
pub use step::{choose_dt, DtChoice, DtRow, DtTable, Step};
