//! `avmfss analyze`: collapses and power-law fits of a CSV table.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Subcommand, ValueEnum};

use crate::analysis::p0::Quantity;
mod from_csv;

#[derive(Subcommand)]
pub enum AnalyzeCommand {
    /// Finite-size-scaling collapse per p0 of rows p0,v0,N,value,error.
    Collapse {
        #[arg(long)]
        input: PathBuf,
        #[arg(long, value_enum, default_value = "chi4_peak")]
        quantity: CollapseQuantity,
    },
    /// Power law A (v0^2 - vc^2)^p per p0 of rows p0,v0[,N],value,error.
    Fit {
        #[arg(long)]
        input: PathBuf,
        #[arg(long, value_enum, default_value = "tau")]
        quantity: FitQuantity,
    },
}

/// The quantities a collapse is defined for, named as in the tables.
#[derive(Clone, Copy, ValueEnum)]
#[value(rename_all = "snake_case")]
pub enum CollapseQuantity {
    Chi4Peak,
    Tau,
}

/// The quantities a power law is fitted to, named as in the tables.
#[derive(Clone, Copy, ValueEnum)]
#[value(rename_all = "snake_case")]
pub enum FitQuantity {
    Tau,
    Chi4Peak,
    XiD,
    DEff,
}

impl From<CollapseQuantity> for Quantity {
    fn from(q: CollapseQuantity) -> Self {
        match q {
            CollapseQuantity::Chi4Peak => Quantity::Chi4Peak,
            CollapseQuantity::Tau => Quantity::Tau,
        }
    }
}

impl From<FitQuantity> for Quantity {
    fn from(q: FitQuantity) -> Self {
        match q {
            FitQuantity::Tau => Quantity::Tau,
            FitQuantity::Chi4Peak => Quantity::Chi4Peak,
            FitQuantity::XiD => Quantity::XiD,
            FitQuantity::DEff => Quantity::DEff,
        }
    }
}

pub fn run(command: AnalyzeCommand) -> Result<()> {
    let out = match command {
        AnalyzeCommand::Collapse { input, quantity } => {
            from_csv::collapses(&input, quantity.into())?
        }
        AnalyzeCommand::Fit { input, quantity } => from_csv::fits(&input, quantity.into())?,
    };
    for w in &out.warnings {
        eprintln!("flag: {w}");
    }
    println!("{}", serde_json::to_string_pretty(&out.json)?);
    Ok(())
}
