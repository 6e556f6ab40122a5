//! The off-policy training loop (SAC, TD3): act, store in the replay buffer, update on a
//! schedule, log each episode, checkpoint at episode boundaries, resume exactly. The learners
//! implement [`OffPolicyAgent`]; this module knows none of them. May import `algo::run`,
//! `algo::task`, env, nn and ground.

use anyhow::{Context, Result, bail};
use rand::Rng as _;

pub mod actor;
pub mod buffer;

use crate::algo::run::{
    LoopRecord, Metrics, Progress, RunOptions, WALL_TIME, check_finite, checkpoint_path,
    interrupted, recent_mean, stop_requested,
};
use crate::algo::task::{AcrobotTask, EnvKind, Task};
use crate::env::{ChainEnv, Env, Pendulum, PendulumConfig};
use crate::nn::{StoreError, TensorStore};
use crate::rng::{self, Rng};
use buffer::{Batch, ReplayBuffer};

/// When an off-policy agent acts randomly, and when and how much it learns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Schedule {
    /// Uniform random actions (and no updates) for the first `learning_starts` steps.
    pub learning_starts: usize,
    /// Update every `train_freq` environment steps...
    pub train_freq: usize,
    /// ...with this many update iterations...
    pub gradient_steps: usize,
    /// ...each on a replay batch of this many transitions.
    pub replay_batch: usize,
    pub buffer_size: usize,
}

/// What the loop needs of an off-policy learner.
pub trait OffPolicyAgent {
    /// Names of the statistics [`OffPolicyAgent::take_stats`] returns, in order.
    fn stat_columns(&self) -> Vec<&'static str>;
    /// An exploration action in [-1, 1] for one observation.
    fn explore(&mut self, obs: &[f32], rng: &mut Rng, action: &mut [f32]);
    /// One update iteration on a replay batch.
    fn update(&mut self, batch: &Batch, rng: &mut Rng);
    /// Mean statistics since the last call (NaN where no update happened).
    fn take_stats(&mut self) -> Vec<f64>;
    fn save_to(&self, store: &mut TensorStore);
    fn load_from(&mut self, store: &TensorStore) -> Result<(), StoreError>;
}

/// The loop's own state, saved in every checkpoint.
struct LoopState {
    rng: Rng,
    env_steps: usize,
    episodes: usize,
    metrics: Metrics,
    wall_before: f64,
}

/// Builds the environment of `task` (the acrobot with the run's settings, or Pendulum-v1) and
/// runs [`train`] on it.
pub fn train_on(
    task: &Task,
    agent: &mut dyn OffPolicyAgent,
    schedule: Schedule,
    opts: &RunOptions,
    resume: bool,
) -> Result<Metrics> {
    if let Some(sys) = &task.system {
        return train(
            &mut ChainEnv::new(sys.clone()),
            agent,
            schedule,
            opts,
            resume,
        );
    }
    match task.kind {
        EnvKind::Acrobot => train(&mut AcrobotTask::new(task), agent, schedule, opts, resume),
        EnvKind::Pendulum => {
            let mut pendulum = Pendulum::new(PendulumConfig::default());
            train(&mut pendulum, agent, schedule, opts, resume)
        }
        EnvKind::Chain => bail!("a chain task without its system"),
    }
}

/// Trains `agent` on `env` for `opts.total_steps` steps; with `resume`, continues from the
/// checkpoint in `opts.out` and ends exactly where an uninterrupted run would.
pub fn train<E: Env>(
    env: &mut E,
    agent: &mut dyn OffPolicyAgent,
    schedule: Schedule,
    opts: &RunOptions,
    resume: bool,
) -> Result<Metrics> {
    let (o, d) = (env.obs_dim(), env.act_dim());
    let limit = env.action_limit() as f32;
    let mut buffer = ReplayBuffer::new(o, d, schedule.buffer_size);
    let mut batch = Batch::new(o, d, schedule.replay_batch);
    let mut columns = vec![
        "env_steps",
        "episode",
        "episode_return",
        "episode_length",
        "balanced",
    ];
    columns.extend(agent.stat_columns());
    columns.push(WALL_TIME);
    let mut st = if resume {
        let path = checkpoint_path(&opts.out);
        let store = TensorStore::load(&path)
            .with_context(|| format!("resuming from {}", path.display()))?;
        agent.load_from(&store)?;
        buffer.load_from(&store, "replay")?;
        let r = LoopRecord::load(&store, 2, &columns)?;
        LoopState {
            rng: r.rng,
            env_steps: r.counters[0],
            episodes: r.counters[1],
            metrics: r.metrics,
            wall_before: r.wall_before,
        }
    } else {
        LoopState {
            rng: rng::seeded(opts.seed),
            env_steps: 0,
            episodes: 0,
            metrics: Metrics::new(&columns),
            wall_before: 0.0,
        }
    };
    let mut progress = Progress::new(opts, st.env_steps, st.wall_before);
    let mut obs = vec![0.0f32; o];
    let mut next_obs = vec![0.0f32; o];
    let mut action = vec![0.0f32; d];
    let mut scaled = vec![0.0f32; d];
    let mut episode_obs: Vec<f32> = Vec::with_capacity(1024 * o);
    let mut returns: Vec<f64> = st.metrics.column("episode_return").unwrap_or_default();
    let mut next_checkpoint = (st.env_steps / opts.checkpoint_every + 1) * opts.checkpoint_every;

    env.reset(&mut st.rng, &mut obs);
    let (mut ep_return, mut ep_len) = (0.0, 0usize);
    while st.env_steps < opts.total_steps {
        if st.env_steps < schedule.learning_starts {
            for a in action.iter_mut() {
                *a = st.rng.random_range(-1.0..1.0);
            }
        } else {
            agent.explore(&obs, &mut st.rng, &mut action);
        }
        for (s, &a) in scaled.iter_mut().zip(&action) {
            *s = a * limit;
        }
        let t = env.step(&scaled, &mut next_obs);
        buffer.push(
            &obs,
            &action,
            t.reward as f32,
            &next_obs,
            t.terminated,
            t.truncated,
        );
        episode_obs.extend_from_slice(&next_obs);
        ep_return += t.reward;
        ep_len += 1;
        st.env_steps += 1;

        if st.env_steps >= schedule.learning_starts
            && st.env_steps.is_multiple_of(schedule.train_freq)
        {
            for _ in 0..schedule.gradient_steps {
                buffer.sample_into(&mut st.rng, schedule.replay_batch, &mut batch);
                agent.update(&batch, &mut st.rng);
            }
        }

        if t.terminated || t.truncated {
            st.episodes += 1;
            let balanced = env
                .judge_episode(&episode_obs)
                .map_or(f64::NAN, |b| b as u8 as f64);
            let stats = agent.take_stats();
            for (name, &v) in agent.stat_columns().iter().zip(&stats) {
                if !v.is_nan() {
                    check_finite(name, v, st.env_steps)?;
                }
            }
            let mut row = vec![
                st.env_steps as f64,
                st.episodes as f64,
                ep_return,
                ep_len as f64,
                balanced,
            ];
            row.extend(stats);
            row.push(progress.elapsed());
            st.metrics.push(row);
            returns.push(ep_return);
            progress.update(
                st.env_steps,
                &format!(
                    "episode {} | return (last 10) {:.2}",
                    st.episodes,
                    recent_mean(&returns, 10)
                ),
            );
            if st.env_steps >= next_checkpoint && st.env_steps < opts.total_steps {
                save_checkpoint(opts, agent, &buffer, &st, progress.elapsed())?;
                next_checkpoint += opts.checkpoint_every;
            }
            if st.env_steps < opts.total_steps && stop_requested().is_some() {
                // Ctrl-C or SIGTERM: the episode is complete, keep it and stop.
                save_checkpoint(opts, agent, &buffer, &st, progress.elapsed())?;
                progress.finish();
                interrupted(opts, st.env_steps)?;
            }
            episode_obs.clear();
            ep_return = 0.0;
            ep_len = 0;
            env.reset(&mut st.rng, &mut obs);
        } else {
            obs.copy_from_slice(&next_obs);
        }
    }
    progress.finish();
    save_checkpoint(opts, agent, &buffer, &st, progress.elapsed())?;
    Ok(st.metrics)
}

fn save_checkpoint(
    opts: &RunOptions,
    agent: &dyn OffPolicyAgent,
    buffer: &ReplayBuffer,
    st: &LoopState,
    wall: f64,
) -> Result<()> {
    let mut store = TensorStore::new();
    agent.save_to(&mut store);
    buffer.save_to(&mut store, "replay");
    let counters = [st.env_steps, st.episodes];
    LoopRecord::save(&mut store, &counters, wall, &st.rng, &st.metrics)?;
    store.save(checkpoint_path(&opts.out))?;
    st.metrics.write_outputs(opts)
}

/// `[obs_k, action_k]` rows: the critic input of SAC and TD3.
pub fn fill_q_input(q_in: &mut [f32], obs: &[f32], actions: &[f32], o: usize, d: usize) {
    let n = obs.len() / o;
    for k in 0..n {
        let row = &mut q_in[k * (o + d)..(k + 1) * (o + d)];
        row[..o].copy_from_slice(&obs[k * o..(k + 1) * o]);
        row[o..].copy_from_slice(&actions[k * d..(k + 1) * d]);
    }
}
