//! # ssac
//!
//! Switched Soft Actor-Critic (Gillen, Molnar, Byl) for the acrobot swing-up and balance task.
//!
//! - [`env`](mod@env): the acrobot of SPEC §1 (scalar and SIMD-batched) and Pendulum-v1, behind [`env::Env`].
//! - [`control`]: the LQR balance controller (linearisation, Riccati solver) and the
//!   energy-pumping swing-up; [`control::Command`] is what a controller hands the environment.
//! - [`eval`]: the success criterion T(s), rollouts of any [`eval::Policy`], the balance map,
//!   the final-reward evaluation and trajectories (SPEC §3, §6).
//! - [`nn`]: the network core (MLP with hand-written backward over `gemm`, Gaussian heads,
//!   losses, Adam/RMSprop, safetensors checkpoints).
//! - [`algo`]: the learning algorithms (SAC, the gate and SSAC, TD3, PPO, A2C, TRPO) over shared
//!   machinery (replay buffer, off- and on-policy loops, run directories, the registry).
//! - [`report`]: pictures (PNG and SVG).
//! - [`realaigym`]: the DFKI plant and the RealAIGym leaderboards' protocols and scores.
//! - [`config`]: the one TOML configuration, its defaults (= SPEC), presets and validation.
//! - [`cli`]: the `ssac` command line.

// Numeric loops index several parallel arrays by the same row; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod algo;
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
