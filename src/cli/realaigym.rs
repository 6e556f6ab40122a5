//! `ssac realaigym ...`: the RealAIGym leaderboards' scoring and protocols on the DFKI plant
//! (docs/realaigym.md).

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};

use crate::realaigym::{DfkiParams, ScoreReport, System, Trajectory};

#[derive(Args, Debug)]
pub struct RealaigymArgs {
    #[command(subcommand)]
    pub command: RealaigymCommand,
}

#[derive(Subcommand, Debug)]
pub enum RealaigymCommand {
    /// The performance metrics and scores (v2 and v1) of a trajectory in the leaderboard's
    /// CSV format (time, pos_meas1, pos_meas2, vel_meas1, vel_meas2, tau_con1, tau_con2).
    Score {
        /// The trajectory CSV (DFKI convention: q1 from hanging down).
        #[arg(long, value_name = "FILE.csv")]
        trajectory: PathBuf,
        /// Which robot (sets the link lengths of the height test: design C.1).
        #[arg(long, value_enum, default_value_t = System::Acrobot)]
        system: System,
        /// Print JSON (success, swingup_time, energy, torque_cost, torque_smoothness,
        /// velocity_cost, score, and the v1 fields).
        #[arg(long)]
        json: bool,
    },
}

pub fn run(args: &RealaigymArgs) -> Result<()> {
    match &args.command {
        RealaigymCommand::Score {
            trajectory,
            system,
            json,
        } => score(trajectory, *system, *json),
    }
}

fn score(path: &std::path::Path, system: System, json: bool) -> Result<()> {
    let traj = Trajectory::read_csv(path)?;
    let report = ScoreReport::new(&traj, DfkiParams::leaderboard(system).l);
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    print_score(&report);
    Ok(())
}

/// The leaderboard's table row for one trajectory.
pub fn print_score(r: &ScoreReport) {
    let time = r
        .swingup_time
        .map_or_else(|| "-".to_string(), |t| format!("{t:.3}"));
    println!("swing-up success       {}", u8::from(r.success));
    println!("swing-up time [s]      {time}");
    println!("energy [J]             {:.4}", r.energy);
    println!("torque cost [N²m²s]    {:.4}", r.torque_cost);
    println!("torque smoothness [Nm] {:.6}", r.torque_smoothness);
    println!("velocity cost [rad²/s] {:.4}", r.velocity_cost);
    println!("RealAI score v2        {:.6}", r.score);
    println!(
        "v1: max torque {:.4} N m, integrated torque {:.4} N m s, score v1 {:.6}",
        r.max_torque_v1, r.integrated_torque_v1, r.score_v1
    );
}
