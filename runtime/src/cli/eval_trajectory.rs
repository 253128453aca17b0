//! `svseg eval-trajectory`: ATE and RPE of an estimated trajectory against ground truth.

use super::CliResult;
use crate::eval::trajectory::{read_trajectory, trajectory_errors};
use std::path::PathBuf;

/// Arguments of `svseg eval-trajectory`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Ground-truth trajectory (TUM format: `timestamp tx ty tz qx qy qz qw` per line).
    #[arg(long)]
    pub gt: PathBuf,
    /// Estimated trajectory, same format (`trajectory.txt` of `svseg run` or `fuse`). Poses
    /// are matched by timestamp within 0.02 s, and `trajectory.txt` uses frame indices: score
    /// it against another `trajectory.txt` (e.g. of `fuse` without `--track`, which holds the
    /// stream's poses), not against a file with real timestamps.
    #[arg(long)]
    pub est: PathBuf,
    /// RPE step, in matched frames.
    #[arg(long, default_value_t = 1)]
    pub rpe_step: usize,
    /// Also write the figures as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Runs the command and prints the figures.
pub fn run(args: &Args) -> CliResult {
    let truth = read_trajectory(&args.gt)?;
    let estimate = read_trajectory(&args.est)?;
    let e = trajectory_errors(&truth, &estimate, args.rpe_step)?;
    println!(
        "{} poses matched · ATE RMSE {:.4} m (mean {:.4}, median {:.4}, max {:.4}) · RPE over {} \
         frames: {:.4} m, {:.3}° RMSE",
        e.matched,
        e.ate_rmse_m,
        e.ate_mean_m,
        e.ate_median_m,
        e.ate_max_m,
        e.rpe_step,
        e.rpe_translation_rmse_m,
        e.rpe_rotation_rmse_deg
    );
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&e)?)?;
    }
    Ok(())
}
