//! # ssac
//!
//! Switched Soft Actor-Critic (Gillen, Molnar, Byl) for the acrobot swing-up and balance task.
//!
//! The modules are layered; each imports only the layers below it (`tests/layers.rs` checks
//! this, with the table written out there):
//!
//! | layer | modules | may import |
//! |---|---|---|
//! | ground | [`rng`] (every random draw), [`io`] (atomic files, JSON), [`check`] (range checks), [`nn`] (MLP, [`nn::Net`], optimisers, checkpoints) | each other only as `nn` → `rng`, `io` |
//! | env | [`env`](mod@env): the acrobot (scalar and SIMD-batched), Pendulum-v1, the [`env::Env`] interface, the per-step [`env::Command`], poses | ground |
//! | report | [`report`]: figures, tables and animations from plain data | env, `io` |
//! | control | [`control`]: the [`control::Policy`] trait and simple policies, the LQR, the energy swing-up | env, ground |
//! | realaigym | [`realaigym`]: the DFKI plant, its controllers and the RealAIGym leaderboards' protocols and scores | control, env, `rng`, `io` |
//! | eval | [`eval`]: T(s), rollouts, the balance map, the reward evaluation, trajectories, [`eval::protocol`] (every `eval.json`), the energy tuner | control, env, report, ground |
//! | algo | [`algo`]: run machinery, off-policy (buffer, loop, SAC, TD3), `ssac/` (loop, gate, switch, split replay), `onpolicy/` (vec env, normalisation, actor-critic, rollouts) with PPO, A2C, TRPO | eval, control, env, report, ground |
//! | config | [`config`]: the aggregate configuration, presets, `--set` | algo and below |
//! | cli | [`cli`]: the subcommands, `reproduce`, the algorithm registry | everything |

// Numeric loops index several parallel arrays by the same row; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod algo;
pub mod check;
pub mod cli;
pub mod config;
pub mod control;
pub mod env;
pub mod eval;
pub mod io;
pub mod nn;
pub mod realaigym;
pub mod report;
pub mod rng;
