//! `ssac robustness`: success against the level of each perturbation family on the paper's
//! acrobot (docs/evaluation.md#robustness), for a trained run or a built-in controller.
//! CLI layer (the top): may import every other module.

use std::path::{Path, PathBuf};

use anyhow::{Result, anyhow, bail};
use clap::Args;
use serde::Serialize;

use super::{ControllerKind, PolicyArgs, prepare_out};
use crate::config::Config;
use crate::eval::criterion::CriterionReport;
use crate::eval::perturb::{
    Family, Perturbation, default_families, level_rng, map_states, outcome, run_perturbed,
};
use crate::eval::{BalanceMap, mean_std, write};
use crate::io::{read_json, stdout_line, write_atomic, write_json};
use crate::report::plots;
use crate::rng::Rng;

#[derive(Args, Debug, Clone)]
pub struct RobustnessArgs {
    /// A built-in controller.
    #[arg(
        long,
        value_enum,
        required_unless_present_any = ["run", "compare"],
        conflicts_with_all = ["run", "compare"]
    )]
    pub controller: Option<ControllerKind>,
    /// A trained agent: the run directory `ssac train` wrote (its networks, gate and LQR as
    /// trained; the plant from this command's configuration).
    #[arg(long, value_name = "RUN_DIR", conflicts_with = "compare")]
    pub run: Option<PathBuf>,
    /// Instead of running: draw the results of earlier `ssac robustness --out` directories side
    /// by side (one figure per family, one line per controller, and a combined table.md).
    #[arg(long, value_name = "DIR", num_args = 1..)]
    pub compare: Option<Vec<PathBuf>>,
    /// The system: the paper's acrobot (default), or a chain system as for `ssac lqr` with
    /// --controller lqr|zero (every family judged on the system's balance-map grid). A run
    /// trained on a chain system brings its own system (judged from its reset distribution,
    /// with a balance map per family).
    #[arg(long, value_name = "NAME", default_value = "acrobot")]
    pub env: String,
    /// Only these families (comma-separated; default all): model:m1 ... model:i2 (or `model`
    /// for all eight), position_noise, velocity_noise, torque_noise, motor, delay, pulse.
    #[arg(long, value_delimiter = ',')]
    pub families: Option<Vec<String>>,
    /// Seeds of the stochastic families (noise, pulses): each level is run once per seed.
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Skip the balance map of each family at its map level.
    #[arg(long)]
    pub no_maps: bool,
    /// Output directory (robustness.json, table.md, robustness_<family>.png/svg, maps/).
    #[arg(long)]
    pub out: PathBuf,
}

/// `robustness.json`. Key names are a contract: `families` (each `name`, `unit`, `levels`,
/// `success` (mean over seeds), `success_per_seed`, `mean_return`, `seeds`), `maps`.
#[derive(Serialize, serde::Deserialize)]
struct Report {
    policy: String,
    system: String,
    episodes: usize,
    eval_seed: u64,
    criterion: CriterionReport,
    families: Vec<FamilyResult>,
    maps: Vec<MapResult>,
}

#[derive(Serialize, serde::Deserialize)]
struct FamilyResult {
    name: String,
    unit: String,
    levels: Vec<f64>,
    success: Vec<f64>,
    success_std: Vec<f64>,
    success_per_seed: Vec<Vec<f64>>,
    mean_return: Vec<f64>,
    seeds: Vec<u64>,
}

#[derive(Serialize, serde::Deserialize)]
struct MapResult {
    family: String,
    level: f64,
    fraction: f64,
    file: String,
}

/// One family's success-vs-level curve: every level, once per seed for the stochastic
/// families (else once, with `eval_seed`), each run by `run(level, rng)` from the level's own
/// stream; prints the curve under `label` and draws it as `plot` = (stem, title, y label).
fn sweep(
    fam: &Family,
    seeds: &[u64],
    eval_seed: u64,
    label: &str,
    (stem, title, ylabel): (&Path, &str, &str),
    mut run: impl FnMut(f64, &mut Rng) -> Result<(Vec<bool>, Vec<f64>), String>,
) -> Result<FamilyResult> {
    let fam_seeds: Vec<u64> = if fam.stochastic {
        seeds.to_vec()
    } else {
        vec![eval_seed]
    };
    let mut per_seed = vec![Vec::new(); fam_seeds.len()];
    let mut returns = Vec::new();
    for (li, &level) in fam.levels.iter().enumerate() {
        let mut r = 0.0;
        for (si, &seed) in fam_seeds.iter().enumerate() {
            let mut rng = level_rng(seed, &fam.name, li);
            let (balanced, rets) =
                run(level, &mut rng).map_err(|e| anyhow!("{} at {level}: {e}", fam.name))?;
            let o = outcome(&balanced, &rets);
            per_seed[si].push(o.success);
            r += o.mean_return / fam_seeds.len() as f64;
        }
        returns.push(r);
    }
    let (success, success_std): (Vec<f64>, Vec<f64>) = (0..fam.levels.len())
        .map(|li| mean_std(&per_seed.iter().map(|s| s[li]).collect::<Vec<_>>()))
        .unzip();
    plots::line_plot(
        stem,
        &[(label.to_string(), fam.levels.clone(), success.clone())],
        title,
        &fam.unit,
        ylabel,
        false,
    )?;
    let line = fam
        .levels
        .iter()
        .zip(&success)
        .map(|(l, s)| format!("{l}: {:.0}%", 100.0 * s))
        .collect::<Vec<_>>()
        .join(", ");
    stdout_line(&format!("{label} {}: {line}", fam.name))?;
    Ok(FamilyResult {
        name: fam.name.clone(),
        unit: fam.unit.clone(),
        levels: fam.levels.clone(),
        success,
        success_std,
        success_per_seed: per_seed,
        mean_return: returns,
        seeds: fam_seeds,
    })
}

fn selected(args: &RobustnessArgs, all: Vec<Family>) -> Result<Vec<Family>> {
    let Some(names) = &args.families else {
        return Ok(all);
    };
    let mut out = Vec::new();
    for name in names {
        let name = name.trim();
        let matching: Vec<Family> = all
            .iter()
            .filter(|f| f.name == name || (name == "model" && f.name.starts_with("model:")))
            .cloned()
            .collect();
        if matching.is_empty() {
            let known: Vec<&str> = all.iter().map(|f| f.name.as_str()).collect();
            bail!(
                "--families: unknown family `{name}`, expected `model` or one of {}",
                known.join(", ")
            );
        }
        out.extend(matching);
    }
    Ok(out)
}

pub fn robustness(config: &Config, g: &super::GlobalArgs, args: &RobustnessArgs) -> Result<()> {
    if let Some(dirs) = &args.compare {
        return compare(dirs, &args.out);
    }
    if !(1..=100).contains(&args.seeds) {
        bail!("--seeds {}: expected 1 to 100", args.seeds);
    }
    let chain_run = args
        .run
        .as_deref()
        .is_some_and(super::chain_run::is_chain_run);
    if chain_run || super::systems::chain_system(Some(&args.env))?.is_some() {
        return chain(config, g, args);
    }
    let families = selected(args, default_families())?;
    let _lock = prepare_out(config, &args.out, "robustness")?;
    let source = PolicyArgs {
        controller: args.controller,
        run: args.run.clone(),
    };
    let mut policy = source.build(config)?;
    let name = policy.name();
    let inits = config.eval.initial_states(&config.env);
    let seeds: Vec<u64> = (0..args.seeds).map(|k| config.eval.seed + k).collect();
    let mut results = Vec::new();
    let mut maps = Vec::new();
    let dt = config.env.dt;
    for fam in &families {
        let stem = args
            .out
            .join(format!("robustness_{}", fam.name.replace(':', "_")));
        let title = format!("{name}: success under {}", fam.name);
        let result = sweep(
            fam,
            &seeds,
            config.eval.seed,
            &name,
            (&stem, &title, "fraction balanced (T(s))"),
            |level, rng| {
                let p = Perturbation::of(&fam.name, level, dt)?;
                run_perturbed(
                    policy.as_mut(),
                    &config.env,
                    &config.criterion,
                    &inits,
                    &p,
                    rng,
                )
            },
        )?;
        if !args.no_maps {
            maps.push(family_map(config, policy.as_mut(), fam, &name, &args.out)?);
        }
        results.push(result);
    }
    let report = Report {
        policy: name.clone(),
        system: "acrobot".into(),
        episodes: inits.len(),
        eval_seed: config.eval.seed,
        criterion: (&config.criterion).into(),
        families: results,
        maps,
    };
    write_json(&args.out.join("robustness.json"), &report)?;
    write_atomic(&args.out.join("table.md"), table(&report).as_bytes())?;
    stdout_line(&format!(
        "wrote {} and {}",
        args.out.join("robustness.json").display(),
        args.out.join("table.md").display()
    ))?;
    Ok(())
}

/// A chain system under a trained run's policy (`--run DIR`: every family's success is the
/// fraction of `eval.episodes` starts of the system's reset distribution drawn with
/// `eval.seed`, plus a balance map per family at its map level) or under its LQR or no input
/// (`--controller`: the fraction of the balance map's grid, `eval.map_points` per axis, since
/// neither balances from the reset).
fn chain(config: &Config, g: &super::GlobalArgs, args: &RobustnessArgs) -> Result<()> {
    use crate::eval::chain::{map_starts, reset_starts};
    use crate::eval::perturb::{chain_families, run_perturbed_chain};
    let env = (args.env != "acrobot").then_some(args.env.as_str());
    let source = PolicyArgs {
        controller: args.controller,
        run: args.run.clone(),
    };
    let subject = match super::chain_views::Subject::of(&source, env, g)? {
        Some(s) => s,
        None => bail!("--env {}: not a chain system", args.env),
    };
    // The plant the families perturb: the run's own system (or --env's) with --set env.*.
    let sys = subject.plant().clone();
    let (mut policy, trained) = (subject.policy()?, subject.trained());
    let name = policy.name();
    let families = selected(args, chain_families(&sys))?;
    let _lock = prepare_out(config, &args.out, "robustness")?;
    super::systems::write_system(&sys, &args.out)?;
    let e = &config.eval;
    let inits = if trained {
        reset_starts(&sys, e.episodes, e.seed, false)
    } else {
        map_starts(&sys, e.map_points).2
    };
    let seeds: Vec<u64> = (0..args.seeds).map(|k| e.seed + k).collect();
    let mut results = Vec::new();
    let mut maps = Vec::new();
    let label = format!("{name} on {}", sys.name());
    for fam in &families {
        let stem = args
            .out
            .join(format!("robustness_{}", fam.name.replace(':', "_")));
        let title = format!("{label}: success under {}", fam.name);
        let y_label = if trained {
            "fraction balanced from the reset (T(s))"
        } else {
            "fraction of the balance map balanced"
        };
        results.push(sweep(
            fam,
            &seeds,
            e.seed,
            &label,
            (&stem, &title, y_label),
            |level, rng| {
                let p = Perturbation::of_chain(&fam.name, level, sys.dt())?;
                run_perturbed_chain(&sys, policy.as_mut(), &inits, &p, rng)
            },
        )?);
        if trained && !args.no_maps {
            maps.push(chain_family_map(
                &sys,
                policy.as_mut(),
                fam,
                e,
                &label,
                &args.out,
            )?);
        }
    }
    let c = sys.criterion();
    let starts = if trained {
        format!(
            "from {} starts of the reset drawn with seed {}",
            inits.len(),
            e.seed
        )
    } else {
        format!("from the {}x{} balance map", e.map_points, e.map_points)
    };
    let report = Report {
        policy: name,
        system: sys.name().into(),
        episodes: inits.len(),
        eval_seed: e.seed,
        criterion: CriterionReport {
            norm: crate::eval::criterion::Norm::L2,
            threshold: c.threshold,
            lookback: c.lookback,
            description: format!(
                "L2 < {} over the last {} steps, staying on the rail ({starts})",
                c.threshold, c.lookback
            ),
        },
        families: results,
        maps,
    };
    write_json(&args.out.join("robustness.json"), &report)?;
    write_atomic(&args.out.join("table.md"), table(&report).as_bytes())?;
    stdout_line(&format!(
        "wrote {} and {}",
        args.out.join("robustness.json").display(),
        args.out.join("table.md").display()
    ))?;
    Ok(())
}

/// A chain system's balance map under one family at its map level (its own random stream,
/// after the curve's levels), into `maps/<family>.json/png/svg`.
fn chain_family_map(
    sys: &crate::env::System,
    policy: &mut dyn crate::eval::chain::ChainPolicy,
    fam: &Family,
    e: &crate::eval::EvalConfig,
    label: &str,
    out: &Path,
) -> Result<MapResult> {
    use crate::eval::chain::{ChainMap, map_starts};
    let (x, y, inits) = map_starts(sys, e.map_points);
    let p = Perturbation::of_chain(&fam.name, fam.map_level, sys.dt()).map_err(|e| anyhow!(e))?;
    let mut rng = level_rng(e.seed, &fam.name, fam.levels.len());
    let (flags, _) = crate::eval::perturb::run_perturbed_chain(sys, policy, &inits, &p, &mut rng)
        .map_err(|err| anyhow!("{} map: {err}", fam.name))?;
    let fraction = flags.iter().filter(|&&b| b).count() as f64 / flags.len().max(1) as f64;
    let map = ChainMap {
        system: sys.name().into(),
        policy: format!("{label}, {} = {}", fam.name, fam.map_level),
        axes: sys.map_slice().names,
        balanced: flags.chunks(y.len().max(1)).map(<[bool]>::to_vec).collect(),
        x,
        y,
        fraction,
    };
    let dir = out.join("maps");
    crate::io::create_dir(&dir)?;
    let stem = fam.name.replace(':', "_");
    super::systems::write_map_as(&dir, &stem, &map)?;
    Ok(MapResult {
        family: fam.name.clone(),
        level: fam.map_level,
        fraction,
        file: format!("maps/{stem}.json"),
    })
}

/// The balance map of one family at its map level (first seed).
fn family_map(
    config: &Config,
    policy: &mut dyn crate::control::Policy,
    fam: &Family,
    name: &str,
    out: &Path,
) -> Result<MapResult> {
    let (th1, th2, inits) = map_states(config.eval.map_points);
    let p = Perturbation::of(&fam.name, fam.map_level, config.env.dt).map_err(|e| anyhow!(e))?;
    let li = fam.levels.len(); // a stream of its own, after the curve's levels
    let mut rng = level_rng(config.eval.seed, &fam.name, li);
    let (flags, _) = run_perturbed(policy, &config.env, &config.criterion, &inits, &p, &mut rng)
        .map_err(|e| anyhow!("{} map: {e}", fam.name))?;
    let fraction = flags.iter().filter(|&&b| b).count() as f64 / flags.len().max(1) as f64;
    let map = BalanceMap {
        policy: format!("{name}, {} = {}", fam.name, fam.map_level),
        th1,
        th2: th2.clone(),
        balanced: flags.chunks(th2.len()).map(<[bool]>::to_vec).collect(),
        fraction,
        criterion: (&config.criterion).into(),
    };
    let dir = out.join("maps");
    crate::io::create_dir(&dir)?;
    let stem = fam.name.replace(':', "_");
    write::write_balance_map(&dir, &map, &stem)?;
    Ok(MapResult {
        family: fam.name.clone(),
        level: fam.map_level,
        fraction,
        file: format!("maps/{stem}.json"),
    })
}

/// `--compare`: the curves of several earlier outputs on one figure per family, and one
/// table (rows: family and level; columns: the controllers).
fn compare(dirs: &[PathBuf], out: &Path) -> Result<()> {
    if dirs.len() < 2 {
        bail!("--compare: give at least two `ssac robustness --out` directories");
    }
    let reports: Vec<Report> = dirs
        .iter()
        .map(|d| read_json(&d.join("robustness.json")))
        .collect::<Result<_>>()?;
    crate::algo::run::refuse_run_dir(out, "robustness --compare")?;
    let _lock = crate::algo::run::DirLock::acquire(out)?;
    let names: Vec<String> = reports.iter().map(|r| r.policy.clone()).collect();
    let mut md = format!(
        "# Robustness side by side\n\n{}\n\n",
        dirs.iter()
            .zip(&names)
            .map(|(d, n)| format!("- {n}: `{}`", d.display()))
            .collect::<Vec<_>>()
            .join("\n")
    );
    md += &format!(
        "| family | level | {} |\n|---|---|{}\n",
        names.join(" | "),
        "---|".repeat(names.len())
    );
    for fam in &reports[0].families {
        let mut series = Vec::new();
        for (r, name) in reports.iter().zip(&names) {
            let Some(f) = r.families.iter().find(|f| f.name == fam.name) else {
                bail!("--compare: {name} has no family {}", fam.name);
            };
            if f.levels != fam.levels {
                bail!("--compare: {name} ran {} at other levels", fam.name);
            }
            series.push((name.clone(), f.levels.clone(), f.success.clone()));
        }
        let stem = out.join(format!("robustness_{}", fam.name.replace(':', "_")));
        plots::line_plot(
            &stem,
            &series,
            &format!("success under {}", fam.name),
            &fam.unit,
            "fraction balanced (T(s))",
            false,
        )?;
        for (i, level) in fam.levels.iter().enumerate() {
            let cells: Vec<String> = series
                .iter()
                .map(|(_, _, s)| format!("{:.0}%", 100.0 * s[i]))
                .collect();
            md += &format!("| {} | {level} | {} |\n", fam.name, cells.join(" | "));
        }
    }
    write_atomic(&out.join("table.md"), md.as_bytes())?;
    stdout_line(&format!(
        "{} controllers, {} families; wrote {}",
        names.len(),
        reports[0].families.len(),
        out.join("table.md").display()
    ))?;
    Ok(())
}

fn table(r: &Report) -> String {
    let (on, states) = if r.system == "acrobot" {
        (
            "the paper's acrobot".to_string(),
            format!(
                "{} fixed initial states (eval.seed {})",
                r.episodes, r.eval_seed
            ),
        )
    } else {
        // The criterion's description says where the starts come from.
        (r.system.clone(), format!("{} initial states", r.episodes))
    };
    let mut s = format!(
        "# Robustness of {} on {on}\n\n{states}, T(s): {}. Success: mean over seeds (± std \
         where stochastic).\n\n",
        r.policy, r.criterion.description
    );
    for f in &r.families {
        s += &format!(
            "## {} ({})\n\n| level | success | mean return |\n|---|---|---|\n",
            f.name, f.unit
        );
        for i in 0..f.levels.len() {
            let spread = if f.seeds.len() > 1 {
                format!(" ± {:.1}%", 100.0 * f.success_std[i])
            } else {
                String::new()
            };
            s += &format!(
                "| {} | {:.1}%{spread} | {:.2} |\n",
                f.levels[i],
                100.0 * f.success[i],
                f.mean_return[i]
            );
        }
        s += "\n";
    }
    if !r.maps.is_empty() {
        s += "## Balance maps at one level per family\n\n| family | level | map balanced |\n|---|---|---|\n";
        for m in &r.maps {
            s += &format!(
                "| {} | {} | {:.1}% |\n",
                m.family,
                m.level,
                100.0 * m.fraction
            );
        }
    }
    s
}
