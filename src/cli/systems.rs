//! `ssac lqr --env NAME` and `ssac simulate --env NAME` for the chain systems (built-in names
//! or a FILE.toml; see `docs/systems.md`). `--env acrobot` (the default) keeps the paper's
//! hand-written acrobot in `cli/mod.rs`.

use std::path::Path;
use std::sync::Arc;

use anyhow::{Context, Result, anyhow, bail};
use serde::Serialize;

use super::{ControllerKind, SimulateArgs, print_lqr};
use crate::control::SystemLqr;
use crate::env::system::{self, System};
use crate::env::{ChainEnv, Input};
use crate::eval::chain::{self, ChainMap, ChainPolicy, LqrOnly, ZeroInput};
use crate::eval::protocol::RunFacts;
use crate::io::{create_dir, read_json, stdout_line, write_atomic, write_json};
use crate::report::plots;

/// The system an `--env` value names, or `None` for the paper's acrobot.
pub fn chain_system(env: Option<&str>) -> Result<Option<Arc<System>>> {
    match env {
        None | Some("acrobot") => Ok(None),
        Some("pendulum") => {
            bail!("--env pendulum: Pendulum-v1 has no model-based controller; it is for `train`")
        }
        Some(name) => Ok(Some(Arc::new(
            system::resolve(name).map_err(|e| anyhow!("--env {name}: {e}"))?,
        ))),
    }
}

/// [`chain_system`] with the global options applied: `--set env.KEY=VALUE` sets the field
/// `KEY` of the system's own description (`dt`, `substeps`, `episode_steps`, `u_max`, ...: the
/// names of a system TOML file); `eval.*` keys set the evaluation protocol; any other key,
/// `--config` and `--preset` are refused, never ignored (they describe the paper's acrobot).
pub fn chain_system_with(env: Option<&str>, g: &super::GlobalArgs) -> Result<Option<Arc<System>>> {
    let Some(sys) = chain_system(env)? else {
        return Ok(None);
    };
    let name = sys.name().to_string();
    if g.config.is_some() || g.preset.is_some() {
        bail!(
            "--env {name}: --config and --preset describe the paper's acrobot and do not apply \
             to this system; change it with --set env.FIELD=VALUE or a system TOML file"
        );
    }
    let sys = sys.with_overrides(&g.set).map_err(|e| anyhow!(e))?;
    Ok(Some(Arc::new(sys)))
}

/// `ssac lqr --json` (the acrobot's and every chain system's). Key names are a contract (`K`,
/// `P`, `closed_loop_eigenvalues`, ...); a chain system adds `system`, `Q`, `R` and `state`.
#[derive(Serialize)]
pub struct LqrReport {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub system: Option<String>,
    #[serde(rename = "K")]
    pub k: Vec<f64>,
    #[serde(rename = "P")]
    pub p: Vec<Vec<f64>>,
    /// (re, im) pairs of the continuous closed loop A - BK.
    pub closed_loop_eigenvalues: Vec<[f64; 2]>,
    pub open_loop_eigenvalues: Vec<[f64; 2]>,
    #[serde(rename = "A")]
    pub a: Vec<Vec<f64>>,
    #[serde(rename = "B")]
    pub b: Vec<f64>,
    #[serde(rename = "Q", skip_serializing_if = "Option::is_none")]
    pub q: Option<Vec<Vec<f64>>>,
    #[serde(rename = "R", skip_serializing_if = "Option::is_none")]
    pub r: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state: Option<Vec<String>>,
    /// Spectral radius of the closed loop over one agent step, K evaluated every substep.
    pub spectral_radius_per_substep: f64,
    /// The same with K's torque held for the whole agent step.
    pub spectral_radius_held: f64,
}

fn rows(m: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

pub fn lqr(sys: &System, json: bool) -> Result<()> {
    let lqr = SystemLqr::design(sys).with_context(|| format!("LQR of {}", sys.name()))?;
    let pairs = |v: &[(f64, f64)]| v.iter().map(|&(re, im)| [re, im]).collect();
    let report = LqrReport {
        system: Some(sys.name().into()),
        k: lqr.k.clone(),
        p: rows(&lqr.p),
        closed_loop_eigenvalues: pairs(&lqr.closed_loop_eigenvalues),
        open_loop_eigenvalues: pairs(&lqr.open_loop_eigenvalues),
        a: rows(&lqr.a),
        b: lqr.b.iter().copied().collect(),
        q: Some(rows(&lqr.q)),
        r: Some(lqr.r),
        state: Some(sys.state_names()),
        spectral_radius_per_substep: lqr.spectral_radius(sys, true),
        spectral_radius_held: lqr.spectral_radius(sys, false),
    };
    if json {
        stdout_line(&serde_json::to_string_pretty(&report)?)?;
        return Ok(());
    }
    stdout_line(&format!(
        "LQR of {} about the goal (all zero), u = -K obs, state [{}]",
        sys.name(),
        sys.state_names().join(", ")
    ))?;
    print_lqr(
        &report.k,
        &report.p,
        &report.closed_loop_eigenvalues,
        [
            report.spectral_radius_per_substep,
            report.spectral_radius_held,
        ],
    )
}

/// The criterion as reports write it (the keys of the acrobot's `criterion`).
#[derive(Serialize)]
pub struct CriterionReport {
    pub norm: &'static str,
    pub threshold: f64,
    pub lookback: usize,
    pub description: String,
}

impl CriterionReport {
    pub fn of(sys: &System) -> CriterionReport {
        let c = sys.criterion();
        CriterionReport {
            norm: "l2",
            threshold: c.threshold,
            lookback: c.lookback,
            description: format!(
                "L2 < {} over the last {} steps{}",
                c.threshold,
                c.lookback,
                if sys.x_max().is_some() {
                    ", staying on the rail"
                } else {
                    ""
                }
            ),
        }
    }
}

/// `ssac simulate --env NAME --json`; the keys of the acrobot's report plus `system`, `state`
/// and `terminated`.
#[derive(Serialize)]
pub struct SimulateReport {
    pub system: String,
    pub policy: String,
    /// Names of the state components, in order.
    pub state: Vec<String>,
    pub init: Vec<f64>,
    /// Observation after each agent step (wrapped angles).
    pub observations: Vec<Vec<f64>>,
    /// Internal state after each agent step (unwrapped).
    pub states: Vec<Vec<f64>>,
    pub rewards: Vec<f64>,
    /// Input of each agent step (the mean over substeps when the balance controller acts).
    pub torques: Vec<f64>,
    pub balance_controller: Vec<bool>,
    #[serde(rename = "return")]
    pub episode_return: f64,
    /// The cart left the rail: the episode ended at the last reported step.
    pub terminated: bool,
    pub balanced: bool,
    pub criterion: CriterionReport,
    /// Every integrator substep (`ssac trajectory`, and `ssac.rollout(..., substeps=True)`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub substeps: Option<SubstepTrace>,
}

/// A rollout at every integrator substep: the time at its end (s), the state after it
/// (unwrapped) and the input applied over it.
#[derive(Serialize, Default)]
pub struct SubstepTrace {
    pub time: Vec<f64>,
    pub states: Vec<Vec<f64>>,
    /// The input over each substep (named as the acrobot's rollouts name it).
    pub torques: Vec<f64>,
}

impl SubstepTrace {
    /// Every substep as `(index, agent step, time, state, input)`, with `substeps` substeps
    /// to an agent step.
    pub fn rows(&self, substeps: usize) -> impl Iterator<Item = (usize, usize, f64, &[f64], f64)> {
        let per_step = substeps.max(1);
        (self.time.iter().zip(&self.states).zip(&self.torques))
            .enumerate()
            .map(move |(i, ((&t, s), &u))| (i, i / per_step, t, s.as_slice(), u))
    }
}

pub fn parse_init(sys: &System, text: &str) -> Result<Vec<f64>> {
    let names = sys.state_names();
    let n = names.len();
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != n {
        bail!(
            "--init {text}: expected {n} comma-separated numbers {} for {}, got {}",
            names.join(","),
            sys.name(),
            parts.len()
        );
    }
    let mut s = Vec::with_capacity(n);
    for (p, name) in parts.iter().zip(&names) {
        let v: f64 = p
            .parse()
            .with_context(|| format!("--init {text}: {name} = `{p}` is not a number"))?;
        // Bounds that keep the physics meaningful: angles within a few turns, rates and
        // positions within what an episode can reach.
        let max = crate::eval::MAX_INIT;
        if !(v.is_finite() && v.abs() <= max) {
            bail!("--init {text}: {name} = {p}, expected a finite number within ±{max}");
        }
        s.push(v);
    }
    Ok(s)
}

/// What drives a chain system's rollout: a sequence of inputs (one per agent step) or a
/// built-in controller (`lqr`: the system's LQR, every substep; `zero`).
pub enum ChainSource {
    Inputs(Vec<f64>),
    Controller(ControllerKind),
    /// A trained run's policy (`ssac simulate --env NAME --run DIR`).
    Trained(Box<dyn ChainPolicy + Send>),
}

/// One rollout of a chain system from `init`, as `ssac simulate --env NAME --json` reports it
/// (the Python package's `ssac.rollout(..., env=NAME)` returns the same).
pub fn rollout_report(
    sys: Arc<System>,
    init: Vec<f64>,
    source: ChainSource,
    steps: Option<usize>,
) -> Result<SimulateReport> {
    rollout_with(sys, init, source, steps, false)
}

/// [`rollout_report`], with every substep recorded into `substeps` when `record` is set.
pub fn rollout_with(
    sys: Arc<System>,
    init: Vec<f64>,
    source: ChainSource,
    steps: Option<usize>,
    record: bool,
) -> Result<SimulateReport> {
    let dim = sys.state_dim();
    if init.len() != dim {
        bail!(
            "init has {} numbers, {} has {dim} ({})",
            init.len(),
            sys.name(),
            sys.state_names().join(",")
        );
    }
    let max = crate::eval::MAX_INIT;
    if let Some(x) = init.iter().find(|x| !(x.is_finite() && x.abs() <= max)) {
        bail!("init has {x}, expected finite numbers within ±{max}");
    }
    let mut trained: Option<Box<dyn ChainPolicy + Send>> = None;
    let (policy, torques, default_steps): (String, Option<Vec<f64>>, usize) = match source {
        ChainSource::Trained(p) => {
            let name = p.name();
            trained = Some(p);
            (name, None, sys.episode_steps())
        }
        ChainSource::Inputs(t) => {
            if let Some(i) = t.iter().position(|x| !x.is_finite()) {
                bail!("input {i} is not finite");
            }
            let n = t.len();
            ("torque sequence".into(), Some(t), n)
        }
        ChainSource::Controller(ControllerKind::Lqr) => ("lqr".into(), None, sys.episode_steps()),
        ChainSource::Controller(ControllerKind::Zero) => ("zero".into(), None, sys.episode_steps()),
        ChainSource::Controller(ControllerKind::Energy) => bail!(
            "--controller energy: the energy swing-up is the paper acrobot's; for {} use lqr or \
             zero",
            sys.name()
        ),
    };
    let steps = steps.unwrap_or(default_steps);
    if steps == 0 || steps > crate::env::acrobot::MAX_EPISODE_STEPS {
        bail!(
            "--steps {steps}: expected 1 to {} agent steps",
            crate::env::acrobot::MAX_EPISODE_STEPS
        );
    }
    if let Some(t) = &torques
        && t.len() < steps
    {
        bail!(
            "--steps {steps} but the torque file holds only {} torques",
            t.len()
        );
    }
    let gain = if policy == "lqr" {
        Some(SystemLqr::design(&sys)?.gain())
    } else {
        None
    };
    let mut env = ChainEnv::new(sys.clone());
    env.reset_to(&init);
    let mut r = SimulateReport {
        system: sys.name().into(),
        policy,
        state: sys.state_names(),
        init,
        observations: Vec::new(),
        states: Vec::new(),
        rewards: Vec::new(),
        torques: Vec::new(),
        balance_controller: Vec::new(),
        episode_return: 0.0,
        terminated: false,
        balanced: false,
        criterion: CriterionReport::of(&sys),
        substeps: record.then(SubstepTrace::default),
    };
    let mut substep = 0usize;
    if let Some(p) = trained.as_mut() {
        p.reset(1);
    }
    let mut inputs = [Input::Hold(0.0)];
    for k in 0..steps {
        let input = match (&torques, gain, trained.as_mut()) {
            (Some(t), _, _) => Input::Hold(t[k]),
            (None, _, Some(p)) => {
                p.act(&[env.obs()], &mut inputs);
                inputs[0]
            }
            (None, Some(g), None) => Input::Feedback(g),
            (None, None, None) => Input::Hold(0.0),
        };
        let step = env.step_recorded(input, |s, u| {
            substep += 1;
            if let Some(t) = r.substeps.as_mut() {
                t.time.push(substep as f64 * sys.dt());
                t.states.push(s.to_vec());
                t.torques.push(u);
            }
        });
        r.observations.push(step.obs[..dim].to_vec());
        r.states.push(env.state().to_vec());
        r.rewards.push(step.reward);
        r.torques.push(step.input);
        r.balance_controller
            .push(gain.is_some() || matches!(input, Input::Feedback(_)));
        if step.terminated {
            r.terminated = true;
            break;
        }
    }
    r.episode_return = r.rewards.iter().sum();
    r.balanced = !r.terminated && sys.is_balanced(&r.observations);
    Ok(r)
}

pub fn simulate(sys: Arc<System>, args: &SimulateArgs) -> Result<()> {
    let init = parse_init(&sys, &args.init)?;
    let source = match (&args.run, &args.torques, args.controller) {
        (Some(dir), _, _) => ChainSource::Trained(super::chain_run::policy_of_run(dir, &sys)?),
        (None, torques, controller) => match (torques, controller) {
            (Some(path), _) => {
                let t: Vec<f64> = read_json(path).with_context(|| {
                    format!("{}: expected a JSON array of numbers", path.display())
                })?;
                if let Some(i) = t.iter().position(|x| !x.is_finite()) {
                    bail!("{}: torque {i} is not finite", path.display());
                }
                ChainSource::Inputs(t)
            }
            (None, Some(kind)) => ChainSource::Controller(kind),
            (None, None) => bail!("give --torques FILE.json, --controller or --run DIR"),
        },
    };
    let r = rollout_report(sys.clone(), init, source, args.steps)?;
    if args.json {
        stdout_line(&serde_json::to_string_pretty(&r)?)?;
        return Ok(());
    }
    // Whole lines through `stdout_line`: a closed pipe ends the table quietly.
    let mut header = format!("{:>4}", "step");
    for name in &r.state {
        header += &format!(" {name:>10}");
    }
    stdout_line(&format!("{header} {:>9} {:>8}", "input", "reward"))?;
    for k in 0..r.rewards.len() {
        let mut line = format!("{:>4}", k + 1);
        for x in &r.observations[k] {
            line += &format!(" {x:>10.5}");
        }
        stdout_line(&format!(
            "{line} {:>9.3} {:>8.4}",
            r.torques[k], r.rewards[k]
        ))?;
    }
    stdout_line(&format!(
        "{}: return {:.4} over {} steps{}; balanced: {} ({})",
        sys.name(),
        r.episode_return,
        r.rewards.len(),
        if r.terminated { " (left the rail)" } else { "" },
        r.balanced,
        r.criterion.description
    ))?;
    Ok(())
}

pub fn controller(sys: &System, kind: ControllerKind) -> Result<Box<dyn ChainPolicy + Send>> {
    Ok(match kind {
        ControllerKind::Lqr => Box::new(LqrOnly::design(sys)?),
        ControllerKind::Zero => Box::new(ZeroInput),
        ControllerKind::Energy => bail!(
            "--controller energy: the energy swing-up is the paper acrobot's; for {} use lqr \
             or zero",
            sys.name()
        ),
    })
}

/// Creates `out` and writes the system's resolved description (`system.toml`) into it.
fn prepare_out(sys: &System, out: &Path) -> Result<()> {
    create_dir(out)?;
    write_system(sys, out)
}

/// Writes the system's resolved description into `dir/system.toml`.
pub fn write_system(sys: &System, dir: &Path) -> Result<()> {
    let text = toml::to_string(sys.spec()).context("serialising the system")?;
    write_atomic(&dir.join("system.toml"), text.as_bytes())
}

fn write_map(out: &Path, map: &ChainMap) -> Result<()> {
    write_map_as(out, "balance_map", map)
}

/// A chain system's balance map as `dir/STEM.json` and `dir/STEM.png/svg`.
pub fn write_map_as(dir: &Path, stem: &str, map: &ChainMap) -> Result<()> {
    write_json(&dir.join(format!("{stem}.json")), map)?;
    plots::balance_map(
        dir.join(stem),
        &map.x,
        &map.y,
        &map.balanced,
        &format!("Balance map: {} on {}", map.policy, map.system),
        &format!(
            "axes {} (x) and {} (y) | {:.1}% of {} cells balanced",
            map.axes[0],
            map.axes[1],
            100.0 * map.fraction,
            map.x.len() * map.y.len()
        ),
    )
}

/// `ssac balance-map --env NAME --controller lqr|zero --out DIR`, and `--run DIR` of a chain
/// run (`policy`: its trained policy; `sys`: the plant).
pub fn balance_map(
    sys: Arc<System>,
    policy: &mut dyn ChainPolicy,
    points: usize,
    out: &Path,
) -> Result<()> {
    prepare_out(&sys, out)?;
    let map = chain::balance_map(&sys, policy, points);
    write_map(out, &map)?;
    stdout_line(&format!(
        "{} on {}: {:.1}% of the {}x{} balance map over {} x {} balanced ({}); wrote {}",
        map.policy,
        map.system,
        100.0 * map.fraction,
        map.x.len(),
        map.y.len(),
        map.axes[0],
        map.axes[1],
        CriterionReport::of(&sys).description,
        out.join("balance_map.json").display()
    ))?;
    Ok(())
}

/// `eval.json` on a chain system, of a controller or of a trained run (which adds `algo`,
/// `seed`, `env_steps`, `partial`, `last_episode_return` and `wall_time_s`).
#[derive(Serialize)]
pub struct ChainEval {
    pub system: String,
    pub policy: String,
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub run: Option<RunFacts>,
    /// From the system's reset distribution (narrow by default).
    pub mean_return: f64,
    pub std_return: f64,
    pub episodes: usize,
    pub eval_seed: u64,
    pub eval_balanced_fraction: f64,
    /// Episodes from the reset that left the rail.
    pub eval_terminated: usize,
    /// Over the balanced episodes from the reset: the simulated time (s) after which every
    /// observation stays within T(s)'s threshold of the goal, mean and largest (null: none
    /// balanced).
    pub mean_swingup_time_s: Option<f64>,
    pub max_swingup_time_s: Option<f64>,
    /// From the wide reset (every angle uniform on the circle).
    pub wide_reset_balanced_fraction: f64,
    pub map_balanced_fraction: f64,
    pub map_axes: [String; 2],
    pub map_points: usize,
    pub criterion: CriterionReport,
    pub returns: Vec<f64>,
}

/// `ssac eval --env NAME --controller lqr|zero --out DIR`: success and return from the reset
/// distribution (`episodes` starts) and from the wide reset, and the balance map.
pub fn eval_controller(
    sys: Arc<System>,
    kind: ControllerKind,
    episodes: usize,
    points: usize,
    seed: u64,
    out: &Path,
) -> Result<()> {
    prepare_out(&sys, out)?;
    let mut policy = controller(&sys, kind)?;
    evaluate_policy(&sys, policy.as_mut(), episodes, points, seed, out, None).map(|_| ())
}

/// Evaluates `policy` on `sys` into `out` (`eval.json`, `balance_map.*`) and prints a summary.
pub fn evaluate_policy(
    sys: &Arc<System>,
    policy: &mut dyn ChainPolicy,
    episodes: usize,
    points: usize,
    seed: u64,
    out: &Path,
    run: Option<RunFacts>,
) -> Result<ChainEval> {
    let narrow = chain::run_episodes(
        sys,
        policy,
        &chain::reset_starts(sys, episodes, seed, false),
    );
    let wide = chain::run_episodes(sys, policy, &chain::reset_starts(sys, episodes, seed, true));
    let map = chain::balance_map(sys, policy, points);
    write_map(out, &map)?;
    let o = chain::outcome(&narrow);
    let times: Vec<f64> = narrow
        .iter()
        .filter_map(|e| e.swingup_time(sys.criterion().threshold, sys.agent_dt()))
        .collect();
    let report = ChainEval {
        mean_swingup_time_s: (!times.is_empty())
            .then(|| times.iter().sum::<f64>() / times.len() as f64),
        max_swingup_time_s: times.iter().copied().reduce(f64::max),
        system: sys.name().into(),
        policy: policy.name(),
        run,
        mean_return: o.mean_return,
        std_return: o.std_return,
        episodes: o.episodes,
        eval_seed: seed,
        eval_balanced_fraction: o.balanced_fraction,
        eval_terminated: o.terminated,
        wide_reset_balanced_fraction: chain::outcome(&wide).balanced_fraction,
        map_balanced_fraction: map.fraction,
        map_axes: map.axes.clone(),
        map_points: points,
        criterion: CriterionReport::of(sys),
        returns: narrow.iter().map(|e| e.episode_return()).collect(),
    };
    write_json(&out.join("eval.json"), &report)?;
    let who = match &report.run {
        Some(r) => format!("{} seed {}", r.algo, r.seed),
        None => report.policy.clone(),
    };
    stdout_line(&format!(
        "{} on {}: return {:.2} ± {:.2} over {} starts of the reset ({:.1}% balanced), {:.1}% \
         from the wide reset; balance map {:.1}% ({}); wrote {}",
        who,
        report.system,
        report.mean_return,
        report.std_return,
        report.episodes,
        100.0 * report.eval_balanced_fraction,
        100.0 * report.wide_reset_balanced_fraction,
        100.0 * report.map_balanced_fraction,
        report.criterion.description,
        out.display()
    ))?;
    Ok(report)
}
