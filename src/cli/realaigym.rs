//! `ssac realaigym ...`: the RealAIGym leaderboards' scoring and protocols on the DFKI plant
//! (docs/realaigym.md).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use serde::Serialize;

use crate::control::{EnergyConfig, EnergySwingUp, Lqr, LqrConfig};
use crate::io::{create_dir, stdout_line, write_atomic, write_json};
use std::sync::Arc;

use super::chain_run::{self, ChainAdapter};
use super::realaigym_figures as figures;
use crate::realaigym::control::{
    DFKI_ACROBOT_RHO, DFKI_Q, DFKI_R, DfkiLqr, EnergyCap, PositionVelocity, RoaSwitch, Smoothed,
    SpongAdapter, VelocitySource, Zero, spong_model,
};
use crate::realaigym::protocol::{self, CATEGORY_NAMES, Categories, Factory};
use crate::realaigym::{Controller, DfkiParams, ScoreReport, System, Trajectory, leaderboard};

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
    /// Performance v2: one nominal 10 s run from hanging down, scored; writes sim_swingup.csv
    /// (the leaderboard's format), scores.csv, performance.json, table.md, config.json and the
    /// swingup_{angles,torque,height} figures.
    Performance(ProtocolArgs),
    /// Robustness v2 (722 runs; the v1 rule on the same runs too); writes robustness.json,
    /// table.md, sim_swingup.csv (the nominal run), config.json and a robustness_* figure per
    /// category.
    Robustness(ProtocolArgs),
    /// The ICRA 2025 global-policy test: 60 s with 15 PID + gravity-compensation resets toward
    /// random targets; writes sim_global.csv, global.json, table.md, config.json and the global
    /// figure.
    Global(ProtocolArgs),
}

/// Built-in controllers on the DFKI plant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DfkiControllerKind {
    /// The LQR designed from the DFKI model at [pi, 0, 0, 0] (DFKI's Q and R, 6 N m).
    Lqr,
    /// The energy-pumping swing-up of `ssac eval --controller energy` on the DFKI acrobot
    /// (through the exact change of coordinates), handing over to its LQR (DFKI's Q and R).
    Energy,
    /// The same swing-up with DFKI's SAC-LQR switch: the LQR from x~'Sx~ < 1.5 rho on, never
    /// switching back.
    EnergyRoa,
    /// Zero torque.
    Zero,
}

#[derive(Args, Debug)]
pub struct ProtocolArgs {
    #[arg(
        long,
        value_enum,
        required_unless_present = "run",
        conflicts_with = "run"
    )]
    pub controller: Option<DfkiControllerKind>,
    /// A trained agent's run directory (needs an agent trained for the DFKI plant); its
    /// config.toml and system.toml are copied into --out as run_config.toml, run_system.toml.
    #[arg(long, value_name = "RUN_DIR")]
    pub run: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = System::Acrobot)]
    pub system: System,
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the stochastic parts (noise, pulse profiles, reset schedule).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Repeat with seeds seed, seed + 1, ...: mean and spread of the stochastic categories.
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// The energy swing-up's `[energy]` section (TOML, the keys of `ssac tune-energy`'s
    /// output) instead of the built-in DFKI gains.
    #[arg(long, value_name = "FILE.toml")]
    pub energy_config: Option<PathBuf>,
    /// With --run: who hands over to the LQR. `gate` (the run's own: SSAC's learned gate
    /// with hysteresis, once per agent step), `gate-2ms` (the same gate and hysteresis at
    /// every 2 ms call; SSAC runs) or `roa` (DFKI's SAC-LQR rule: the LQR takes over
    /// at the first 2 ms step with x'Px < roa_factor * rho, our LQR's P and estimated region
    /// of attraction, and never hands back; the run's swing-up policy alone otherwise).
    #[arg(long, value_enum, default_value_t = SwitchKind::Gate)]
    pub switch: SwitchKind,
    /// The factor of `--switch roa`'s test (DFKI's 1.5).
    #[arg(long, default_value_t = 1.5)]
    pub roa_factor: f64,
    /// Pass the controller's torque through a first-order low-pass filter with this time
    /// constant (s), inside the controller; 0 (the default): none. Train with
    /// `ssac_chain.perturb.motor` at the same value (docs/realaigym.md#smoothing).
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub smooth: f64,
    /// Where the controller's velocities come from: `measured` (the default) or `positions`
    /// (differentiated from the measured positions inside the controller, ignoring the
    /// measured velocities; docs/realaigym.md#velocity).
    #[arg(long, value_enum, default_value_t = VelocitySource::Measured)]
    pub velocity: VelocitySource,
    /// Brake with the actuated joint while the nominal model's energy at the measured state is
    /// more than DELTA joules above the upright's, until it is below DELTA / 2 above
    /// (docs/realaigym.md#energy-cap); off by default.
    #[arg(long, value_name = "DELTA", allow_hyphen_values = true)]
    pub energy_cap: Option<f64>,
    /// With --switch gate-2ms: a bumpless hand-over. At each hand-over to the LQR the torque
    /// continues from the one applied last and its difference to the LQR's decays with this
    /// time constant (s); 0 (the default): the LQR's torque at once
    /// (docs/realaigym.md#bumpless).
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub bumpless: f64,
}

/// Who hands a trained run's swing-up over to the LQR in the leaderboard protocols.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SwitchKind {
    Gate,
    /// SSAC's learned gate and hysteresis tested at every 2 ms call.
    #[value(name = "gate-2ms")]
    #[serde(rename = "gate-2ms")]
    Gate2ms,
    Roa,
}

pub fn run(args: &RealaigymArgs) -> Result<()> {
    match &args.command {
        RealaigymCommand::Score {
            trajectory,
            system,
            json,
        } => score(trajectory, *system, *json),
        RealaigymCommand::Performance(a) => performance(a),
        RealaigymCommand::Robustness(a) => robustness(a),
        RealaigymCommand::Global(a) => global(a),
    }
}

/// Energy swing-up gains for the DFKI acrobot: the project's defaults (`[energy]`, tuned for
/// the paper's acrobot do not swing this robot up: score 0) changed where an 18-point grid over
/// kp, ke, kd (docs/realaigym.md) found the best performance score: kp 6, ke 3, a 3 N m kick,
/// and the hand-over rescaled to the cost-to-go of DFKI's LQR weights, without the capture
/// prediction.
pub fn dfki_energy_config() -> EnergyConfig {
    EnergyConfig {
        kp: 6.0,
        ke: 3.0,
        lookahead: 0.0,
        kick: 3.0,
        capture_horizon: 0.0,
        handover: 3.0,
        release: 30.0,
        ..EnergyConfig::default()
    }
}

/// The controller factory of a built-in controller.
pub fn factory(
    kind: DfkiControllerKind,
    system: System,
    energy_cfg: &EnergyConfig,
) -> Result<Box<Factory<'static>>> {
    let params = DfkiParams::leaderboard(system);
    let lqr = DfkiLqr::dfki_weights(&params, system)?;
    let energy = |params: &DfkiParams| -> Result<EnergySwingUp> {
        if system != System::Acrobot {
            bail!("the energy swing-up drives the elbow: it exists for --system acrobot only");
        }
        let env = spong_model(params)?;
        let mut q = [[0.0; 4]; 4];
        for i in 0..4 {
            q[i][i] = DFKI_Q[i];
        }
        let cfg = LqrConfig {
            q,
            r: DFKI_R,
            goal: crate::env::GOAL,
        };
        let spong_lqr = Lqr::design(&env, &cfg)?;
        Ok(EnergySwingUp::new(&spong_lqr, &env, energy_cfg))
    };
    let limit = params.torque_limit[system.actuated()];
    Ok(match kind {
        DfkiControllerKind::Lqr => {
            Box::new(move || Ok(Box::new(lqr.clone()) as Box<dyn Controller>))
        }
        DfkiControllerKind::Zero => Box::new(|| Ok(Box::new(Zero) as Box<dyn Controller>)),
        DfkiControllerKind::Energy => {
            let e = energy(&params)?;
            Box::new(move || {
                Ok(Box::new(SpongAdapter::new(Box::new(e.clone()), 1, limit))
                    as Box<dyn Controller>)
            })
        }
        DfkiControllerKind::EnergyRoa => {
            let e = energy(&params)?;
            Box::new(move || {
                let swing = SpongAdapter::new(Box::new(e.clone()), 1, limit);
                Ok(Box::new(RoaSwitch::new(
                    Box::new(swing),
                    lqr.clone(),
                    DFKI_ACROBOT_RHO,
                    1.5,
                )) as Box<dyn Controller>)
            })
        }
    })
}

/// Near-goal LQR episodes behind `--switch roa`'s region-of-attraction estimate.
const ROA_SAMPLES: usize = 20_000;

fn build(a: &ProtocolArgs) -> Result<(String, Box<Factory<'static>>)> {
    if !(a.smooth.is_finite() && a.smooth >= 0.0) {
        bail!("--smooth {}: expected a time constant >= 0 (s)", a.smooth);
    }
    if !(a.bumpless.is_finite() && a.bumpless >= 0.0) {
        bail!(
            "--bumpless {}: expected a time constant >= 0 (s)",
            a.bumpless
        );
    }
    if a.bumpless > 0.0 && a.switch != SwitchKind::Gate2ms {
        bail!(
            "--bumpless {}: the bumpless hand-over is --switch gate-2ms's (a trained SSAC run)",
            a.bumpless
        );
    }
    let (mut name, mut f) = build_controller(a)?;
    if let Some(delta) = a.energy_cap {
        let (inner, system) = (f, a.system);
        EnergyCap::check_margin(delta)?;
        name = format!("{name}, energy cap {delta} J");
        f = Box::new(move || {
            Ok(Box::new(EnergyCap::new(inner()?, system, delta)?) as Box<dyn Controller>)
        });
    }
    if a.velocity == VelocitySource::Positions {
        let inner = f;
        name = format!("{name}, velocities from positions");
        f = Box::new(move || {
            Ok(Box::new(PositionVelocity::new(inner()?, protocol::DT)) as Box<dyn Controller>)
        });
    }
    if a.smooth > 0.0 {
        let (inner, tau) = (f, a.smooth);
        name = format!("{name}, torque low-pass {tau} s");
        f = Box::new(move || {
            Ok(Box::new(Smoothed::new(inner()?, tau, protocol::DT)) as Box<dyn Controller>)
        });
    }
    Ok((name, f))
}

fn build_controller(a: &ProtocolArgs) -> Result<(String, Box<Factory<'static>>)> {
    if a.switch != SwitchKind::Gate && a.run.is_none() {
        bail!("--switch gate-2ms|roa switches a trained run's swing-up policy: give --run RUN_DIR");
    }
    match (a.controller, &a.run) {
        (Some(kind), _) => {
            let name = kind
                .to_possible_value()
                .map_or("?".into(), |v| v.get_name().to_string());
            let energy = match &a.energy_config {
                None => dfki_energy_config(),
                Some(path) => {
                    #[derive(serde::Deserialize)]
                    struct Section {
                        energy: EnergyConfig,
                    }
                    let text = std::fs::read_to_string(path)
                        .with_context(|| format!("reading {}", path.display()))?;
                    let s: Section = toml::from_str(&text)
                        .with_context(|| format!("parsing {}", path.display()))?;
                    s.energy
                        .validate()
                        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                    s.energy
                }
            };
            Ok((name, factory(kind, a.system, &energy)?))
        }
        (None, Some(dir)) => {
            // An agent trained on our own model of the same robot (`ssac train --env
            // acrobot-realaigym`): the paper acrobot's agents act on a 1 m, 25 N m robot.
            let want = format!("{}-realaigym", a.system.name());
            let run = Arc::new(chain_run::TrainedRun::open(dir, &want)?);
            let view = chain_run::DfkiView {
                system: run.system.clone(),
                dfki: a.system,
                limit: DfkiParams::leaderboard(a.system).torque_limit[a.system.actuated()],
            };
            run.policy()?; // a run whose networks cannot be read fails here, once
            let leaf = dir.file_name().map_or(dir.display().to_string(), |f| {
                f.to_string_lossy().into_owned()
            });
            if a.switch == SwitchKind::Gate {
                let name = format!("trained {} ({leaf})", run.algo.name());
                return Ok((
                    name,
                    Box::new(move || {
                        Ok(Box::new(ChainAdapter::new(run.policy()?, view.clone()))
                            as Box<dyn Controller>)
                    }),
                ));
            }
            if a.switch == SwitchKind::Gate2ms {
                run.switched_policy()?; // not an SSAC run: refused here, once
                let bumpless = a.bumpless;
                let mut name = format!("trained ssac, gate every 2 ms ({leaf})");
                if bumpless > 0.0 {
                    name = format!("{name}, bumpless hand-over {bumpless} s");
                }
                return Ok((
                    name,
                    Box::new(move || {
                        Ok(Box::new(
                            chain_run::GateEveryCall::new(run.switched_policy()?, view.clone())
                                .with_bumpless(bumpless, protocol::DT),
                        ) as Box<dyn Controller>)
                    }),
                ));
            }
            if !(a.roa_factor.is_finite() && a.roa_factor > 0.0) {
                bail!(
                    "--roa-factor {}: expected a finite factor > 0",
                    a.roa_factor
                );
            }
            let plant = crate::algo::ssac::ChainPlant::new(run.system.clone())?;
            let roa = plant.roa_estimate(ROA_SAMPLES)?;
            let gain = crate::control::SystemLqr::design(&run.system)?.gain();
            let factor = a.roa_factor;
            let name = format!(
                "trained {} swing-up + LQR by x'Px < {factor} rho, rho = {:.4} ({leaf})",
                run.algo.name(),
                roa.rho
            );
            crate::io::stderr_line(&format!(
                "region-of-attraction switch: rho = {:.6} from {} near-goal LQR episodes \
                 (recall {:.3}), the LQR takes over below {factor} rho and never hands back",
                roa.rho, roa.samples, roa.recall
            ));
            Ok((
                name,
                Box::new(move || {
                    let swing = Box::new(ChainAdapter::new(run.swingup_policy()?, view.clone()));
                    let balance = chain_run::ChainBalance {
                        view: view.clone(),
                        roa: roa.clone(),
                        gain,
                    };
                    Ok(Box::new(RoaSwitch::new(swing, balance, roa.rho, factor))
                        as Box<dyn Controller>)
                }),
            ))
        }
        (None, None) => bail!("give --controller NAME or --run RUN_DIR"),
    }
}

#[derive(Serialize)]
struct ProtocolConfig<'a> {
    protocol: &'a str,
    system: System,
    controller: &'a str,
    seed: u64,
    seeds: u64,
    /// With a run: who hands over to the LQR (`gate` or `roa`, with its factor).
    #[serde(skip_serializing_if = "Option::is_none")]
    switch: Option<SwitchKind>,
    #[serde(skip_serializing_if = "Option::is_none")]
    roa_factor: Option<f64>,
    /// `--smooth`: the low-pass filter's time constant (s), when on.
    #[serde(skip_serializing_if = "Option::is_none")]
    smooth: Option<f64>,
    /// `--velocity`: where the controller's velocities come from, when not `measured`.
    #[serde(skip_serializing_if = "Option::is_none")]
    velocity: Option<VelocitySource>,
    /// `--energy-cap`: the brake's energy margin above the upright's (J), when on.
    #[serde(skip_serializing_if = "Option::is_none")]
    energy_cap: Option<f64>,
    /// `--bumpless`: the hand-over's time constant (s), when on.
    #[serde(skip_serializing_if = "Option::is_none")]
    bumpless: Option<f64>,
    dt: f64,
    plant: DfkiParams,
}

fn prepare(a: &ProtocolArgs, protocol: &str, name: &str) -> Result<()> {
    create_dir(&a.out)?;
    if a.seeds == 0 {
        bail!("--seeds 0: expected at least 1");
    }
    write_json(
        &a.out.join("config.json"),
        &ProtocolConfig {
            protocol,
            system: a.system,
            controller: name,
            seed: a.seed,
            seeds: a.seeds,
            switch: a.run.is_some().then_some(a.switch),
            roa_factor: (a.run.is_some() && a.switch == SwitchKind::Roa).then_some(a.roa_factor),
            smooth: (a.smooth > 0.0).then_some(a.smooth),
            velocity: (a.velocity != VelocitySource::Measured).then_some(a.velocity),
            energy_cap: a.energy_cap,
            bumpless: (a.bumpless > 0.0).then_some(a.bumpless),
            dt: protocol::DT,
            plant: DfkiParams::leaderboard(a.system),
        },
    )?;
    // A trained controller's own resolved settings next to its scores: the run's config.toml
    // (learner, training options) and system.toml (the model it trained on, its LQR, filter).
    if let Some(run) = &a.run {
        for (from, to) in [
            ("config.toml", "run_config.toml"),
            ("system.toml", "run_system.toml"),
        ] {
            let src = run.join(from);
            if src.is_file() {
                std::fs::copy(&src, a.out.join(to)).with_context(|| {
                    format!("copying {} to {}", src.display(), a.out.join(to).display())
                })?;
            }
        }
    }
    Ok(())
}

fn write_scores_csv(path: &Path, r: &ScoreReport) -> Result<()> {
    let text = format!(
        "Swingup Success,Swingup Time [s],Energy [J],Torque Cost[N²m²],Torque Smoothness [Nm],\
         Velocity Cost [m²/s²],RealAI Score\n{:?},{:?},{:?},{:?},{:?},{:?},{:?}\n",
        f64::from(u8::from(r.success)),
        r.swingup_time.unwrap_or(f64::INFINITY),
        r.energy,
        r.torque_cost,
        r.torque_smoothness,
        r.velocity_cost,
        r.score
    );
    write_atomic(path, text.as_bytes())
}

fn performance(a: &ProtocolArgs) -> Result<()> {
    let (name, f) = build(a)?;
    prepare(a, "performance", &name)?;
    let res = protocol::performance(a.system, f.as_ref())?;
    res.trajectory.write_csv(&a.out.join("sim_swingup.csv"))?;
    write_scores_csv(&a.out.join("scores.csv"), &res.score)?;
    write_json(&a.out.join("performance.json"), &res.score)?;
    figures::swingup(&a.out, &res.trajectory, a.system)?;
    let mut table = format!(
        "| {} performance v2 | score |\n|---|---|\n| **ssac {name}** | **{:.3}** |\n",
        a.system.name(),
        res.score.score
    );
    for e in leaderboard::performance(a.system) {
        table += &format!("| {} | {:.3} |\n", e.name, e.score);
    }
    write_atomic(&a.out.join("table.md"), table.as_bytes())?;
    if a.json {
        stdout_line(&serde_json::to_string_pretty(&res.score)?)?;
    } else {
        print_score(&res.score)?;
        stdout_line(&format!("\n{table}"))?;
    }
    Ok(())
}

#[derive(Serialize)]
struct RobustnessReport {
    controller: String,
    system: System,
    /// Score v2 of the first seed.
    score: f64,
    categories: Categories,
    score_v1: f64,
    categories_v1: Categories,
    /// Over all seeds: mean and population std of each category and of the scores.
    mean: Categories,
    std: Categories,
    score_mean: f64,
    score_std: f64,
    seeds: Vec<u64>,
    runs_per_seed: usize,
    wall_time_s: f64,
    results: Vec<protocol::RobustnessResult>,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (
        m,
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt(),
    )
}

fn robustness(a: &ProtocolArgs) -> Result<()> {
    let (name, f) = build(a)?;
    prepare(a, "robustness", &name)?;
    let perf = protocol::performance(a.system, f.as_ref())?;
    perf.trajectory.write_csv(&a.out.join("sim_swingup.csv"))?;
    let start = Instant::now();
    let seeds: Vec<u64> = (0..a.seeds).map(|i| a.seed + i).collect();
    let results = seeds
        .iter()
        .map(|&s| protocol::robustness(a.system, f.as_ref(), s))
        .collect::<Result<Vec<_>>>()?;
    let wall = start.elapsed().as_secs_f64();
    let per_cat: [(f64, f64); 6] = std::array::from_fn(|c| {
        mean_std(
            &results
                .iter()
                .map(|r| r.categories.as_array()[c])
                .collect::<Vec<_>>(),
        )
    });
    let (score_mean, score_std) = mean_std(&results.iter().map(|r| r.score).collect::<Vec<_>>());
    let first = &results[0];
    let report = RobustnessReport {
        controller: name.clone(),
        system: a.system,
        score: first.score,
        categories: first.categories,
        score_v1: first.score_v1,
        categories_v1: first.categories_v1,
        mean: Categories::from_array(per_cat.map(|m| m.0)),
        std: Categories::from_array(per_cat.map(|m| m.1)),
        score_mean,
        score_std,
        seeds,
        runs_per_seed: first.runs,
        wall_time_s: wall,
        results: results.clone(),
    };
    write_json(&a.out.join("robustness.json"), &report)?;
    figures::robustness(&a.out, &results, a.system)?;
    let mut table = format!(
        "| {} robustness v2 | score | {} |\n|---|---|{}\n",
        a.system.name(),
        CATEGORY_NAMES.join(" | "),
        "---|".repeat(6)
    );
    let cats = |c: &Categories| {
        c.as_array()
            .iter()
            .map(|v| format!("{:.1}", 100.0 * v))
            .collect::<Vec<_>>()
            .join(" | ")
    };
    table += &format!(
        "| **ssac {name}** (seed {}) | **{:.3}** | {} |\n",
        a.seed,
        first.score,
        cats(&first.categories)
    );
    if a.seeds > 1 {
        let pm: Vec<String> = (0..6)
            .map(|c| format!("{:.1} ± {:.1}", 100.0 * per_cat[c].0, 100.0 * per_cat[c].1))
            .collect();
        table += &format!(
            "| ssac {name}, {} seeds | {:.3} ± {:.3} | {} |\n",
            a.seeds,
            score_mean,
            score_std,
            pm.join(" | ")
        );
    }
    for e in leaderboard::robustness(a.system) {
        let c = e.categories.map_or_else(
            || ["—"; 6].join(" | "),
            |c| {
                c.iter()
                    .map(|v| format!("{v:.1}"))
                    .collect::<Vec<_>>()
                    .join(" | ")
            },
        );
        table += &format!("| {} | {:.3} | {c} |\n", e.name, e.score);
    }
    table += &format!(
        "\nv1 rule (any state within (0.1, 0.1, 0.5, 0.5)) on the same runs: score {:.3}, \
         categories {}\n",
        first.score_v1,
        cats(&first.categories_v1)
    );
    write_atomic(&a.out.join("table.md"), table.as_bytes())?;
    if a.json {
        #[derive(Serialize)]
        struct Short<'a> {
            score: f64,
            categories: &'a Categories,
            score_v1: f64,
            categories_v1: &'a Categories,
            score_mean: f64,
            score_std: f64,
            seeds: &'a [u64],
            runs_per_seed: usize,
            wall_time_s: f64,
        }
        stdout_line(&serde_json::to_string_pretty(&Short {
            score: report.score,
            categories: &report.categories,
            score_v1: report.score_v1,
            categories_v1: &report.categories_v1,
            score_mean,
            score_std,
            seeds: &report.seeds,
            runs_per_seed: report.runs_per_seed,
            wall_time_s: wall,
        })?)?;
    } else {
        stdout_line(&table)?;
        stdout_line(&format!(
            "{} x {} runs in {wall:.2} s; wrote {}",
            a.seeds,
            first.runs,
            a.out.join("robustness.json").display()
        ))?;
    }
    Ok(())
}

fn global(a: &ProtocolArgs) -> Result<()> {
    let (name, f) = build(a)?;
    prepare(a, "global", &name)?;
    let results = (0..a.seeds)
        .map(|i| protocol::global(a.system, f.as_ref(), a.seed + i))
        .collect::<Result<Vec<_>>>()?;
    let first = &results[0];
    first.trajectory.write_csv(&a.out.join("sim_global.csv"))?;
    let (score_mean, score_std) = mean_std(&results.iter().map(|r| r.score).collect::<Vec<_>>());
    #[derive(Serialize)]
    struct GlobalReport<'a> {
        score: f64,
        uptime_s: f64,
        swingups: usize,
        seed: u64,
        score_mean: f64,
        score_std: f64,
        results: &'a [protocol::GlobalResult],
    }
    let report = GlobalReport {
        score: first.score,
        uptime_s: first.uptime_s,
        swingups: first.swingups,
        seed: first.seed,
        score_mean,
        score_std,
        results: &results,
    };
    write_json(&a.out.join("global.json"), &report)?;
    figures::global(&a.out, first, a.system)?;
    let mut table = format!(
        "| {} global policy (ICRA 2025 sim) | score | uptime [s] | #swingups |\n|---|---|---|---|\n\
         | **ssac {name}** (seed {}) | **{:.3}** | {:.3} | {} |\n",
        a.system.name(),
        a.seed,
        first.score,
        first.uptime_s,
        first.swingups
    );
    if a.seeds > 1 {
        table += &format!(
            "| ssac {name}, {} seeds | {score_mean:.3} ± {score_std:.3} | | |\n",
            a.seeds
        );
    }
    for e in leaderboard::global(a.system) {
        table += &format!(
            "| {} | {:.3} | {:.3} | {} |\n",
            e.name, e.score, e.uptime_s, e.swingups
        );
    }
    write_atomic(&a.out.join("table.md"), table.as_bytes())?;
    if a.json {
        #[derive(Serialize)]
        struct Short {
            score: f64,
            uptime_s: f64,
            swingups: usize,
            seed: u64,
            score_mean: f64,
            score_std: f64,
        }
        stdout_line(&serde_json::to_string_pretty(&Short {
            score: first.score,
            uptime_s: first.uptime_s,
            swingups: first.swingups,
            seed: first.seed,
            score_mean,
            score_std,
        })?)?;
    } else {
        stdout_line(&table)?;
    }
    Ok(())
}

fn score(path: &std::path::Path, system: System, json: bool) -> Result<()> {
    let traj = Trajectory::read_csv(path)?;
    let report = ScoreReport::new(&traj, DfkiParams::leaderboard(system).l);
    if json {
        crate::io::stdout_line(&serde_json::to_string_pretty(&report)?)?;
        return Ok(());
    }
    print_score(&report)?;
    Ok(())
}

/// The leaderboard's table row for one trajectory.
pub fn print_score(r: &ScoreReport) -> Result<()> {
    let time = r
        .swingup_time
        .map_or_else(|| "-".to_string(), |t| format!("{t:.3}"));
    crate::io::stdout_line(&format!("swing-up success       {}", u8::from(r.success)))?;
    crate::io::stdout_line(&format!("swing-up time [s]      {time}"))?;
    crate::io::stdout_line(&format!("energy [J]             {:.4}", r.energy))?;
    crate::io::stdout_line(&format!("torque cost [N²m²s]    {:.4}", r.torque_cost))?;
    crate::io::stdout_line(&format!(
        "torque smoothness [Nm] {:.6}",
        r.torque_smoothness
    ))?;
    crate::io::stdout_line(&format!("velocity cost [rad²/s] {:.4}", r.velocity_cost))?;
    crate::io::stdout_line(&format!("RealAI score v2        {:.6}", r.score))?;
    crate::io::stdout_line(&format!(
        "v1: max torque {:.4} N m, integrated torque {:.4} N m s, score v1 {:.6}",
        r.max_torque_v1, r.integrated_torque_v1, r.score_v1
    ))?;
    Ok(())
}
