//! The one configuration of the project: every parameter of the environment, the controllers,
//! the evaluation and the learning algorithms, with the paper's values as defaults
//! (docs/README.md). Config layer: above the algorithms (it aggregates their sections), imported
//! only by `cli`.
//!
//! A run's configuration is built as: defaults, then a TOML file (`--config FILE`), then
//! `--set section.key=value` overrides, then validation. Unknown keys and wrong types are
//! rejected with the key and what was expected; the resolved configuration is written next to
//! every output.

use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::algo::a2c::A2cConfig;
use crate::algo::ppo::PpoConfig;
use crate::algo::sac::SacConfig;
use crate::algo::ssac::SsacConfig;
use crate::algo::task::{EnvKind, Task};
use crate::algo::td3::Td3Config;
use crate::algo::trpo::TrpoConfig;
use crate::control::{EnergyConfig, LqrConfig};
use crate::env::AcrobotConfig;
use crate::eval::{Criterion, EvalConfig};

/// Named configurations built into the binary (`--preset NAME`), applied on top of the
/// defaults and below `--config` and `--set`. `select` is the defaults themselves; `paper` is
/// the paper's appendix literally: the defaults without the policy selection and with the
/// trained policy switching at training's hysteresis.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "paper",
        "[ssac]\ntotal_steps = 2000000\ndeploy_hysteresis = []\ndeploy_lqr_angle_weight = 1.0\nlr_anneal = []\n\n[ssac.gate]\nonline_labels = \"observed\"\n\
         rollout_labels = 0\nlabel_steps = 0\n\n[ssac.select]\nevery = 0\n",
    ),
    ("select", include_str!("../configs/ssac-select.toml")),
    ("authors", include_str!("../configs/ssac-authors.toml")),
    ("sb2-std", include_str!("../configs/onpolicy-sb2-std.toml")),
];

/// Everything a command may need. Each section is documented field by field in its own type.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The acrobot (docs/model.md).
    pub env: AcrobotConfig,
    /// The LQR balance controller's design (docs/control.md#lqr).
    pub lqr: LqrConfig,
    /// The energy-pumping swing-up (model-based reference).
    pub energy: EnergyConfig,
    /// The success criterion T(s) (docs/evaluation.md#criterion).
    pub criterion: Criterion,
    /// The evaluation protocol (docs/evaluation.md).
    pub eval: EvalConfig,
    /// `--algo ssac` (the default): Switched Soft Actor-Critic (docs/algorithms.md#ssac).
    pub ssac: SsacConfig,
    /// `--algo ssac` on a chain system (`--env cartpole`, ..., docs/systems.md#ssac-on-a-system): the paper's
    /// settings, except that the gate learns only from labelled LQR rollouts (no online labels
    /// from SSAC's own episodes, which shrank the gate's basin on the cart-pole).
    pub ssac_chain: SsacConfig,
    /// `--algo sac`: Table I's SAC, Stable-Baselines 2 with the authors' zoo entry
    /// (docs/algorithms.md#sac-table1).
    pub sac: SacConfig,
    /// `--algo sac-paper`: the SAC inside SSAC without gate and LQR (docs/algorithms.md#sac), an
    /// ablation.
    pub sac_paper: SacConfig,
    /// `--algo sac --env pendulum`: rl-baselines3-zoo's Pendulum-v1 SAC
    /// (docs/algorithms.md#pendulum-validation).
    pub sac_pendulum: SacConfig,
    /// `--algo td3`: Table I's TD3, Stable-Baselines 2 with the authors' zoo entry
    /// (docs/algorithms.md#td3).
    pub td3: Td3Config,
    /// `--algo td3 --env pendulum`: rl-baselines3-zoo's Pendulum-v1 TD3
    /// (docs/algorithms.md#pendulum-validation).
    pub td3_pendulum: Td3Config,
    /// `--algo ppo`: Table I's PPO, Stable-Baselines 2 PPO2 with the authors' zoo entry
    /// (docs/algorithms.md#ppo).
    pub ppo: PpoConfig,
    /// `--algo ppo --env pendulum`: rl-baselines3-zoo's Pendulum-v1 PPO, without gSDE.
    pub ppo_pendulum: PpoConfig,
    /// `--algo a2c`: Table I's A2C, Stable-Baselines 2 A2C with the authors' zoo entry
    /// (docs/algorithms.md#a2c).
    pub a2c: A2cConfig,
    /// `--algo a2c --env pendulum`: rl-baselines3-zoo's Pendulum-v1 A2C, without gSDE.
    pub a2c_pendulum: A2cConfig,
    /// `--algo trpo`: Table I's TRPO, Stable-Baselines 2 trpo_mpi with the authors' zoo entry
    /// (docs/algorithms.md#trpo).
    pub trpo: TrpoConfig,
    /// `--algo trpo --env pendulum`: rl-baselines3-zoo's Pendulum-v1 TRPO (sb3-contrib),
    /// without gSDE.
    pub trpo_pendulum: TrpoConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            env: AcrobotConfig::default(),
            lqr: LqrConfig::default(),
            energy: EnergyConfig::default(),
            criterion: Criterion::default(),
            eval: EvalConfig::default(),
            ssac: SsacConfig::default(),
            ssac_chain: SsacConfig::chain(),
            sac: SacConfig::table1(),
            sac_paper: SacConfig::paper(),
            sac_pendulum: SacConfig::pendulum(),
            td3: Td3Config::table1(),
            td3_pendulum: Td3Config::pendulum(),
            ppo: PpoConfig::table1(),
            ppo_pendulum: PpoConfig::pendulum(),
            a2c: A2cConfig::table1(),
            a2c_pendulum: A2cConfig::pendulum(),
            trpo: TrpoConfig::table1(),
            trpo_pendulum: TrpoConfig::pendulum(),
        }
    }
}

impl Config {
    /// Defaults, then `file` (if any), then the `key=value` overrides, then validation.
    pub fn load(file: Option<&Path>, overrides: &[String]) -> Result<Self> {
        Self::load_preset(None, file, overrides)
    }

    /// Defaults, then a built-in preset (see [`PRESETS`]), then `file`, then the overrides.
    pub fn load_preset(
        preset: Option<&str>,
        file: Option<&Path>,
        overrides: &[String],
    ) -> Result<Self> {
        let preset_table = match preset {
            None => toml::Table::new(),
            Some(name) => {
                let Some((_, text)) = PRESETS.iter().find(|(n, _)| *n == name) else {
                    let names: Vec<&str> = PRESETS.iter().map(|(n, _)| *n).collect();
                    bail!("--preset {name}: unknown preset, expected one of {names:?}");
                };
                text.parse::<toml::Table>()
                    .with_context(|| format!("the built-in preset `{name}` is not valid TOML"))?
            }
        };
        let mut table = match file {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading config {}", path.display()))?;
                text.parse::<toml::Table>()
                    .with_context(|| format!("{}: not valid TOML", path.display()))?
            }
            None => toml::Table::new(),
        };
        let origin = file.map_or("config".to_string(), |p| p.display().to_string());
        for o in overrides {
            apply_override(&mut table, o)?;
        }
        Self::from_tables(preset_table, table, &origin)
    }

    /// A run directory's own configuration, `DIR/config.toml` as the run wrote it. A run
    /// written before `ssac.deploy_hysteresis` existed switched at training's hysteresis once
    /// trained; it keeps doing so (the key's default would otherwise change its evaluation).
    /// Likewise a run written before `ssac.gate.label_steps` keeps whole-episode labels, and
    /// one written before `ssac.deploy_lqr_angle_weight` runs with training's LQR.
    pub fn load_run(dir: &Path) -> Result<Self> {
        let path = dir.join("config.toml");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading the run's config {}", path.display()))?;
        let mut table = text
            .parse::<toml::Table>()
            .with_context(|| format!("{}: not valid TOML", path.display()))?;
        for section in ["ssac", "ssac_chain"] {
            if let Some(toml::Value::Table(t)) = table.get_mut(section) {
                t.entry("deploy_hysteresis")
                    .or_insert_with(|| toml::Value::Array(Vec::new()));
                // Written before `deploy_lqr_angle_weight` existed: deployed with training's LQR.
                t.entry("deploy_lqr_angle_weight")
                    .or_insert(toml::Value::Float(1.0));
                // Written before `label_steps` existed: labelled on whole episodes, and a
                // resumed run keeps doing so.
                if let Some(toml::Value::Table(gate)) = t.get_mut("gate") {
                    gate.entry("label_steps").or_insert(toml::Value::Integer(0));
                }
            }
        }
        Self::from_tables(toml::Table::new(), table, &path.display().to_string())
    }

    /// The defaults, with `preset_table` and then `table` merged on, validated.
    fn from_tables(preset_table: toml::Table, table: toml::Table, origin: &str) -> Result<Self> {
        // Merge onto the full defaults rather than relying on serde's per-struct defaults: the
        // presets share a type (`[sac]` and `[sac_paper]` are both `SacConfig`) but not their
        // defaults, and a partial section must keep its own preset's values.
        let mut merged = match toml::Value::try_from(Config::default()) {
            Ok(toml::Value::Table(t)) => t,
            _ => bail!("the default configuration does not serialise to a TOML table"),
        };
        merge(&mut merged, preset_table);
        merge(&mut merged, table);
        let table = merged;
        // serde_path_to_error names the offending key ("env.max_torque: invalid type ...").
        let config: Config = serde_path_to_error::deserialize(toml::Value::Table(table))
            .map_err(|e| anyhow::anyhow!("{origin}: {}: {}", e.path(), e.inner().message()))?;
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        Ok(config)
    }

    /// Range checks; the message names the key, the value and what was expected.
    pub fn validate(&self) -> Result<(), String> {
        self.env.validate()?;
        self.lqr.validate().map_err(|e| e.to_string())?;
        self.energy.validate()?;
        self.criterion.validate()?;
        if self.criterion.lookback > self.env.episode_steps {
            return Err(format!(
                "criterion.lookback = {}, expected at most env.episode_steps = {} (no episode \
                 could be judged balanced)",
                self.criterion.lookback, self.env.episode_steps
            ));
        }
        self.eval.validate()?;
        self.ssac.validate("ssac")?;
        self.ssac_chain.validate("ssac_chain")?;
        self.sac.validate("sac")?;
        self.sac_paper.validate("sac_paper")?;
        self.sac_pendulum.validate("sac_pendulum")?;
        self.td3.validate("td3")?;
        self.td3_pendulum.validate("td3_pendulum")?;
        self.ppo.validate("ppo")?;
        self.ppo_pendulum.validate("ppo_pendulum")?;
        self.a2c.validate("a2c")?;
        self.a2c_pendulum.validate("a2c_pendulum")?;
        self.trpo.validate("trpo")?;
        self.trpo_pendulum.validate("trpo_pendulum")?;
        Ok(())
    }

    /// What a run on `kind` trains on, besides its algorithm's own section.
    pub fn task(&self, kind: EnvKind) -> Task {
        Task {
            kind,
            acrobot: self.env.clone(),
            criterion: self.criterion.clone(),
            lqr: self.lqr.clone(),
            system: None,
        }
    }

    /// The acrobot presets count time in the paper's agent steps of 0.2 s. On a chain system
    /// with agent step `agent_dt`, training keeps their meaning in seconds: every learner's
    /// discount becomes `γ^(agent_dt / 0.2)` per step (the discount per second, SYSTEMS.md's
    /// rule for SSAC), and the gate's `min_negative_steps` (the time the LQR gets before a
    /// failure counts against a state) is scaled by `0.2 / agent_dt`. The paper acrobot keeps
    /// its numbers unchanged. Returns the configuration so rescaled.
    pub fn for_agent_step(&self, agent_dt: f64) -> Config {
        let mut c = self.clone();
        let steps = c.ssac_chain.gate.min_negative_steps as f64 * 0.2 / agent_dt;
        c.ssac_chain.gate.min_negative_steps = steps.round() as usize;
        let per_step = |g: &mut f64| *g = g.powf(agent_dt / 0.2);
        per_step(&mut c.ssac_chain.sac.gamma);
        per_step(&mut c.sac.gamma);
        per_step(&mut c.sac_paper.gamma);
        per_step(&mut c.td3.gamma);
        per_step(&mut c.ppo.gamma);
        per_step(&mut c.a2c.gamma);
        per_step(&mut c.trpo.gamma);
        c
    }

    /// The resolved configuration as TOML (written into every output directory).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).context("serialising the configuration")
    }

    /// Writes the resolved configuration to `dir/config.toml`.
    pub fn write_to(&self, dir: &Path) -> Result<()> {
        crate::io::write_atomic(&dir.join("config.toml"), self.to_toml()?.as_bytes())
    }
}

/// Deep-merges `over` onto `base`: tables merge key by key, anything else replaces.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// Applies one `section.key=value` override. The value is read as a TOML value (number,
/// boolean, array, quoted string), or as a bare string if it is not one (`--set
/// env.integrator=rk4`).
fn apply_override(table: &mut toml::Table, assignment: &str) -> Result<()> {
    let Some((key, value)) = assignment.split_once('=') else {
        bail!("--set {assignment}: expected key=value, e.g. --set env.max_torque=20");
    };
    let key = key.trim();
    let value = value.trim();
    if key.is_empty() {
        bail!("--set {assignment}: the key is empty");
    }
    if key.split('.').any(|part| part.trim().is_empty()) {
        bail!("--set {assignment}: `{key}` has an empty part (expected section.key)");
    }
    let parsed = format!("v = {value}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()));
    let mut parts = key.split('.').peekable();
    let mut node = table;
    while let Some(part) = parts.next() {
        if parts.peek().is_none() {
            node.insert(part.to_string(), parsed);
            return Ok(());
        }
        let entry = node
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        node = match entry {
            toml::Value::Table(t) => t,
            _ => bail!("--set {assignment}: `{part}` is a value, not a section"),
        };
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_spec() {
        let c = Config::load(None, &[]).expect("defaults load");
        assert_eq!(c, Config::default());
        assert_eq!(c.env.max_torque, 25.0);
        assert_eq!(c.criterion.threshold, 0.1);
    }

    #[test]
    fn overrides_apply_and_types_are_checked() {
        let c = Config::load(
            None,
            &[
                "env.max_torque=20".into(),
                "env.integrator=rk4".into(),
                "criterion.norm=l1".into(),
            ],
        )
        .expect("valid overrides");
        assert_eq!(c.env.max_torque, 20.0);
        assert_eq!(c.env.integrator, crate::env::Integrator::Rk4);
        let err = Config::load(None, &["env.max_torque=abc".into()]).unwrap_err();
        assert!(err.to_string().contains("max_torque"), "{err}");
    }

    #[test]
    fn unknown_keys_and_bad_ranges_are_rejected() {
        let err = Config::load(None, &["env.mass=2".into()]).unwrap_err();
        assert!(err.to_string().contains("mass"), "{err}");
        let err = Config::load(None, &["env.dt=-0.01".into()]).unwrap_err();
        assert!(err.to_string().contains("env.dt = -0.01"), "{err}");
        let err = Config::load(None, &["nonsense".into()]).unwrap_err();
        assert!(err.to_string().contains("key=value"), "{err}");
    }

    #[test]
    fn a_run_keeps_the_hysteresis_it_was_written_with() {
        let dir = tempfile::tempdir().expect("temporary directory");
        // A run of today's defaults reads back as written.
        Config::default().write_to(dir.path()).expect("writes");
        let run = Config::load_run(dir.path()).expect("loads");
        assert_eq!(run, Config::default());
        assert_eq!(run.ssac.deployed_hysteresis(), (0.8, 0.5));
        // A run written before a key existed: its config.toml without the key's lines.
        let path = dir.path().join("config.toml");
        let drop_key = |key: &str| {
            let text = std::fs::read_to_string(&path).expect("reads");
            let legacy: String = text
                .lines()
                .filter(|l| !l.starts_with(key))
                .map(|l| format!("{l}\n"))
                .collect();
            assert_ne!(legacy, text, "{key} was written");
            std::fs::write(&path, legacy).expect("writes");
            Config::load_run(dir.path()).expect("loads")
        };
        // Before `deploy_hysteresis`: training's hysteresis.
        let run = drop_key("deploy_hysteresis");
        assert_eq!(run.ssac.deployed_hysteresis(), (0.9, 0.5));
        assert_eq!(run.ssac_chain.deployed_hysteresis(), (0.9, 0.5));
        // Before `deploy_lqr_angle_weight`: training's LQR, not today's default of 2.
        assert_eq!(Config::default().ssac.deploy_lqr_angle_weight, 2.0);
        let run = drop_key("deploy_lqr_angle_weight");
        assert_eq!(run.ssac.deploy_lqr_angle_weight, 1.0);
        assert_eq!(run.ssac_chain.deploy_lqr_angle_weight, 1.0);
        // Before `label_steps`: whole-episode labels, not today's default of 30.
        assert_eq!(Config::default().ssac.gate.label_steps, 30);
        let run = drop_key("label_steps");
        assert_eq!(run.ssac.gate.label_steps, 0);
        assert_eq!(run.ssac_chain.gate.label_steps, 0);
        // A missing file names itself.
        let err = Config::load_run(&dir.path().join("nope")).unwrap_err();
        assert!(format!("{err:#}").contains("nope"), "{err:#}");
    }

    #[test]
    fn a_deployed_hysteresis_is_empty_or_on_off() {
        for bad in ["[0.5]", "[0.4, 0.6]", "[1.2, 0.5]", "[0.8, 0.5, 0.1]"] {
            let set = format!("ssac.deploy_hysteresis={bad}");
            let err = Config::load(None, &[set]).unwrap_err();
            assert!(err.to_string().contains("ssac.deploy_hysteresis"), "{err}");
        }
        let c = Config::load(None, &["ssac.deploy_hysteresis=[0.7, 0.4]".into()]).expect("loads");
        assert_eq!(c.ssac.deployed_hysteresis(), (0.7, 0.4));
    }

    #[test]
    fn resolved_config_round_trips() {
        let c = Config::load(None, &["eval.seed=7".into()]).expect("loads");
        let text = c.to_toml().expect("serialises");
        let back: Config = toml::from_str(&text).expect("parses back");
        assert_eq!(back, c);
    }

    #[test]
    fn a_partial_preset_section_keeps_its_own_defaults() {
        let c = Config::load(None, &["sac_paper.gamma=0.99".into()]).expect("loads");
        assert_eq!(c.sac_paper.gamma, 0.99);
        assert_eq!(
            c.sac_paper.lr,
            SacConfig::paper().lr,
            "not the [sac] default"
        );
        assert_eq!(c.sac, SacConfig::table1());
    }

    #[test]
    fn presets_apply_below_the_overrides() {
        let c = Config::load_preset(Some("authors"), None, &["ssac.sac.gamma=0.9".into()])
            .expect("loads");
        assert_eq!(c.ssac.needle_lookup_prob, 0.8);
        assert_eq!(c.ssac.sac.gradient_steps, 16);
        assert_eq!(c.ssac.sac.gamma, 0.9, "--set wins over the preset");
        assert_eq!(c.ssac.train_criterion.threshold, 0.25);
        assert_eq!(c.criterion, Criterion::default(), "evaluation keeps T(s)");
        let paper = Config::load_preset(Some("paper"), None, &[]).expect("loads");
        assert_eq!(paper.ssac.select.every, 0, "the appendix has no selection");
        assert_eq!(
            paper.ssac.deployed_hysteresis(),
            (0.9, 0.5),
            "nor a deployed hysteresis"
        );
        let mut with_selection = paper.clone();
        with_selection.ssac.select.every = Config::default().ssac.select.every;
        with_selection.ssac.deploy_hysteresis = Config::default().ssac.deploy_hysteresis;
        with_selection.ssac.deploy_lqr_angle_weight =
            Config::default().ssac.deploy_lqr_angle_weight;
        with_selection.ssac.gate = Config::default().ssac.gate;
        with_selection.ssac.lr_anneal = Config::default().ssac.lr_anneal;
        with_selection.ssac.total_steps = Config::default().ssac.total_steps;
        assert_eq!(
            with_selection,
            Config::default(),
            "paper = defaults - selection - deployed hysteresis - deployed LQR - rollout-label \
             gate - annealing - the longer run"
        );
        assert_eq!(paper.ssac.total_steps, 2_000_000, "the paper's budget");
        assert_eq!(Config::default().ssac.total_steps, 2_500_000);
        assert_eq!(
            paper.ssac.deploy_lqr_angle_weight, 1.0,
            "the paper's LQR, deployed as trained"
        );
        assert_eq!(
            paper.ssac.gate,
            crate::algo::ssac::gate::GateConfig::default(),
            "the paper's gate"
        );
        assert!(
            paper.ssac.lr_anneal.is_empty(),
            "and a constant learning rate"
        );
        assert_eq!(
            paper.ssac,
            crate::algo::ssac::SsacConfig::paper(),
            "--preset paper is SsacConfig::paper"
        );
        assert_eq!(
            Config::load_preset(Some("select"), None, &[]).expect("loads"),
            Config::default()
        );
        let authors = Config::load_preset(Some("authors"), None, &[]).expect("loads");
        assert_eq!(authors.ssac.select.every, 0);
        let err = Config::load_preset(Some("nope"), None, &[]).unwrap_err();
        assert!(err.to_string().contains("authors"), "{err}");
    }

    #[test]
    fn paper_toml_is_the_paper_preset() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper.toml");
        let c = Config::load(Some(&path), &[]).expect("configs/paper.toml loads");
        assert_eq!(
            c,
            Config::load_preset(Some("paper"), None, &[]).expect("loads"),
            "configs/paper.toml must list --preset paper"
        );
    }

    #[test]
    fn chain_select_toml_turns_on_the_chain_selection_only() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/chain-select.toml");
        let c = Config::load(Some(&path), &[]).expect("configs/chain-select.toml loads");
        assert_eq!(c.ssac_chain.select.every, 100_000);
        assert_eq!(c.ssac_chain.select.episodes, 2000);
        assert_eq!(c.ssac_chain.select.randomize_masses, 0.0);
        let mut without = c.clone();
        without.ssac_chain.select = Config::default().ssac_chain.select;
        assert_eq!(without, Config::default(), "nothing else changes");
    }

    #[test]
    fn chain_select_rollout_toml_adds_only_the_chain_gate_rollout_labels() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
        let load = |f: &str| Config::load(Some(&dir.join(f)), &[]).expect("loads");
        let c = load("chain-select-rollout.toml");
        assert_eq!(c.ssac_chain.gate.rollout_labels, 2000);
        let mut without = c.clone();
        without.ssac_chain.gate.rollout_labels = 0;
        assert_eq!(
            without,
            load("chain-select.toml"),
            "the rest is chain-select.toml"
        );
    }
}
