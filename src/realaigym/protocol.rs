//! The three leaderboard protocols (docs/realaigym.md "Protocols"): performance v2, robustness
//! v2 (722 runs, and the v1 rule on the same runs) and the ICRA 2025 global-policy test.
//!
//! Every protocol takes a controller *factory*: each run builds a fresh controller (DFKI calls
//! `reset()` and `init()` before every run) from the nominal model; only the simulator
//! changes. The robustness runs are independent and run in parallel (rayon); each draws its
//! noise from its own seeded stream, so the result does not depend on the thread count.

use std::f64::consts::PI;

use anyhow::Result;
use rand::Rng as _;
use rand::seq::SliceRandom;
use rayon::prelude::*;
use serde::Serialize;

use super::plant::{DfkiParams, Plant, System};
use super::score::{ScoreReport, Trajectory};
use super::sim::{Controller, Perturbation, Run, simulate};
use crate::env::acrobot::wrap;
use crate::rng::{self, Rng};

/// Control and integration step (s).
pub const DT: f64 = 0.002;
/// Steps of a 10 s run.
pub const STEPS: usize = 5000;

/// Builds a fresh controller for one run.
pub type Factory<'a> = dyn Fn() -> Result<Box<dyn Controller>> + Sync + 'a;

/// numpy's `linspace(a, b, n)`: a + i (b − a)/(n − 1), the last point exactly b.
pub fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![a];
    }
    let step = (b - a) / (n - 1) as f64;
    let mut v: Vec<f64> = (0..n).map(|i| a + i as f64 * step).collect();
    v[n - 1] = b;
    v
}

// ---------------------------------------------------------------------------------------------
// Performance v2
// ---------------------------------------------------------------------------------------------

/// The performance harness's plant: D = I, the leaderboard's limits (the clip to 0 makes the
/// passive joint passive).
pub fn performance_plant(system: System) -> Plant {
    Plant::new(DfkiParams::leaderboard(system), [1.0, 1.0])
}

pub struct PerformanceResult {
    pub run: Run,
    pub trajectory: Trajectory,
    pub score: ScoreReport,
}

/// One nominal 10 s run from hanging down, scored as the performance leaderboard does.
pub fn performance(system: System, factory: &Factory) -> Result<PerformanceResult> {
    let plant = performance_plant(system);
    let mut controller = factory()?;
    let run = simulate(
        &plant,
        controller.as_mut(),
        &Perturbation::default(),
        [0.0; 4],
        DT,
        STEPS,
        &mut rng::seeded(0),
    );
    let trajectory = run.to_trajectory();
    let score = ScoreReport::new(&trajectory, plant.p.l);
    Ok(PerformanceResult {
        run,
        trajectory,
        score,
    })
}

// ---------------------------------------------------------------------------------------------
// Robustness v2 (and v1)
// ---------------------------------------------------------------------------------------------

/// v2 success: the final state, angles wrapped (q1 to [0, 2π), q2 to [−π, π)), strictly
/// inside (0.35, 0.35, 1.0, 1.0) of the goal.
pub fn success_v2(x: &[[f64; 4]]) -> bool {
    x.last().is_some_and(|x| in_box(x, [0.35, 0.35, 1.0, 1.0]))
}

/// v1 success: any state within (0.1, 0.1, 0.5, 0.5) of the goal.
pub fn success_v1(x: &[[f64; 4]]) -> bool {
    x.iter().any(|x| in_box(x, [0.1, 0.1, 0.5, 0.5]))
}

fn in_box(x: &[f64; 4], eps: [f64; 4]) -> bool {
    let q1 = wrap(x[0], 0.0, 2.0 * PI);
    let q2 = wrap(x[1], -PI, PI);
    (q1 - PI).abs() < eps[0] && q2.abs() < eps[1] && x[2].abs() < eps[2] && x[3].abs() < eps[3]
}

/// The six categories, each a fraction in [0, 1]. Key names are a contract.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Categories {
    pub model: f64,
    pub velocity_noise: f64,
    pub torque_noise: f64,
    pub torque_step_response: f64,
    pub time_delay: f64,
    pub perturbation: f64,
}

impl Categories {
    pub fn as_array(&self) -> [f64; 6] {
        [
            self.model,
            self.velocity_noise,
            self.torque_noise,
            self.torque_step_response,
            self.time_delay,
            self.perturbation,
        ]
    }

    pub fn from_array(a: [f64; 6]) -> Self {
        Self {
            model: a[0],
            velocity_noise: a[1],
            torque_noise: a[2],
            torque_step_response: a[3],
            time_delay: a[4],
            perturbation: a[5],
        }
    }

    /// v2: the mean of all six.
    pub fn score_v2(&self) -> f64 {
        self.as_array().iter().sum::<f64>() / 6.0
    }

    /// v1: the mean of the first five.
    pub fn score_v1(&self) -> f64 {
        self.as_array()[..5].iter().sum::<f64>() / 5.0
    }
}

pub const CATEGORY_NAMES: [&str; 6] = [
    "model",
    "velocity_noise",
    "torque_noise",
    "torque_step_response",
    "time_delay",
    "perturbation",
];

/// One level of a category: its value and how many of its runs succeeded.
#[derive(Clone, Debug, Serialize)]
pub struct Level {
    /// Model category: which parameter; otherwise the category.
    pub parameter: String,
    pub value: f64,
    pub runs: usize,
    pub successes_v2: usize,
    pub successes_v1: usize,
}

/// One robustness evaluation (one seed).
#[derive(Clone, Debug, Serialize)]
pub struct RobustnessResult {
    pub seed: u64,
    pub runs: usize,
    pub score: f64,
    pub categories: Categories,
    pub score_v1: f64,
    /// The v1 rule (any-state box) on the same runs; `perturbation` is not part of v1.
    pub categories_v1: Categories,
    /// Per category, its levels in grid order.
    pub levels: Vec<(String, Vec<Level>)>,
    /// Delay levels as step counts (floor(delay / dt), as DFKI computes it).
    pub delay_steps: Vec<usize>,
}

/// One simulated run of the robustness protocol.
struct Job {
    category: usize,
    level: usize,
    params: DfkiParams,
    perturbation: Perturbation,
    stream: String,
}

/// The model category's grid: (parameter name, value, modified plant parameters).
pub fn model_grid(nominal: &DfkiParams) -> Vec<(String, f64, DfkiParams)> {
    let rel = linspace(0.75, 1.25, 21);
    let mut grid = Vec::new();
    let mut push = |name: &str, values: Vec<f64>, set: &dyn Fn(&mut DfkiParams, f64)| {
        for v in values {
            let mut p = nominal.clone();
            set(&mut p, v);
            grid.push((name.to_string(), v, p));
        }
    };
    let m1r1 = nominal.m[0] * nominal.r[0];
    let m2r2 = nominal.m[1] * nominal.r[1];
    push("m1r1", rel.iter().map(|f| f * m1r1).collect(), &|p, v| {
        p.r[0] = v / p.m[0]
    });
    push(
        "I1",
        rel.iter().map(|f| f * nominal.i[0]).collect(),
        &|p, v| p.i[0] = v,
    );
    push("m2r2", rel.iter().map(|f| f * m2r2).collect(), &|p, v| {
        p.r[1] = v / p.m[1]
    });
    push(
        "m2",
        rel.iter().map(|f| f * nominal.m[1]).collect(),
        &|p, v| p.m[1] = v,
    );
    push(
        "I2",
        rel.iter().map(|f| f * nominal.i[1]).collect(),
        &|p, v| p.i[1] = v,
    );
    push("Ir", linspace(0.0, 1e-4, 21), &|p, v| p.ir = v);
    push("b1", linspace(-0.1, 0.1, 21), &|p, v| p.b[0] = v);
    push("b2", linspace(-0.1, 0.1, 21), &|p, v| p.b[1] = v);
    push("cf1", linspace(-0.2, 0.2, 21), &|p, v| p.cf[0] = v);
    push("cf2", linspace(-0.2, 0.2, 21), &|p, v| p.cf[1] = v);
    grid
}

/// DFKI's random Gaussian torque pulses: six centres 1–1.5 s apart in [1, 9] s, shuffled,
/// three per joint; widths U[0.05, 0.1] s; amplitudes a + 0.5 sign(a), a ~ U(−4.5, 4.5).
/// Sampled at t = k dt, k = 0 … steps − 1.
pub fn pulse_profile(rng: &mut Rng, steps: usize, dt: f64) -> Vec<[f64; 2]> {
    let (n_per_joint, min_dist, tmax) = (3usize, 1.0, steps as f64 * dt);
    let n = 2 * n_per_joint;
    let w = (tmax - (n + 1) as f64 * min_dist) / n as f64;
    let mut mu = Vec::with_capacity(n);
    let mut last = 0.0;
    for _ in 0..n {
        last += min_dist + rng.random::<f64>() * w;
        mu.push(last);
    }
    mu.shuffle(rng);
    let sigma: Vec<f64> = (0..n).map(|_| rng.random_range(0.05..0.1)).collect();
    let amp: Vec<f64> = (0..n)
        .map(|_| {
            let a: f64 = rng.random_range(-4.5..4.5);
            a + 0.5 * a.signum()
        })
        .collect();
    (0..steps)
        .map(|k| {
            let t = k as f64 * dt;
            let mut p = [0.0; 2];
            for i in 0..n {
                let j = i / n_per_joint;
                p[j] += amp[i] * (-(t - mu[i]).powi(2) / (2.0 * sigma[i] * sigma[i])).exp();
            }
            p
        })
        .collect()
}

/// The robustness protocol v2 for one seed: 210 model runs, 21 × 10 velocity-noise and
/// torque-noise runs, 21 step-response and 21 delay runs, 50 pulse profiles.
pub fn robustness(system: System, factory: &Factory, seed: u64) -> Result<RobustnessResult> {
    let nominal = DfkiParams::leaderboard(system);
    let act = system.actuated();
    let mut jobs = Vec::with_capacity(722);
    let mut levels: Vec<(String, Vec<Level>)> = CATEGORY_NAMES
        .iter()
        .map(|c| (c.to_string(), Vec::new()))
        .collect();
    let add_level = |levels: &mut Vec<(String, Vec<Level>)>, c: usize, name: &str, v: f64| {
        levels[c].1.push(Level {
            parameter: name.into(),
            value: v,
            runs: 0,
            successes_v2: 0,
            successes_v1: 0,
        });
        levels[c].1.len() - 1
    };
    for (name, v, params) in model_grid(&nominal) {
        let l = add_level(&mut levels, 0, &name, v);
        jobs.push(Job {
            category: 0,
            level: l,
            params,
            perturbation: Perturbation::default(),
            stream: format!("model/{name}/{l}"),
        });
    }
    for (c, sigmas) in [(1, linspace(0.0, 0.5, 21)), (2, linspace(0.0, 1.1, 21))] {
        for sigma in sigmas {
            let l = add_level(&mut levels, c, CATEGORY_NAMES[c], sigma);
            for rep in 0..10 {
                let mut perturbation = Perturbation::default();
                if c == 1 {
                    perturbation.meas_noise = [0.0, 0.0, sigma, sigma];
                } else {
                    perturbation.torque_noise[act] = sigma;
                }
                jobs.push(Job {
                    category: c,
                    level: l,
                    params: nominal.clone(),
                    perturbation,
                    stream: format!("{}/{l}/{rep}", CATEGORY_NAMES[c]),
                });
            }
        }
    }
    for k in linspace(0.1, 2.0, 21) {
        let l = add_level(&mut levels, 3, "k_resp", k);
        jobs.push(Job {
            category: 3,
            level: l,
            params: nominal.clone(),
            perturbation: Perturbation {
                k_resp: k,
                ..Perturbation::default()
            },
            stream: format!("torque_step_response/{l}"),
        });
    }
    let mut delay_steps = Vec::new();
    for delay in linspace(0.0, 0.04, 21) {
        let n = (delay / DT).floor() as usize;
        delay_steps.push(n);
        let l = add_level(&mut levels, 4, "delay", delay);
        jobs.push(Job {
            category: 4,
            level: l,
            params: nominal.clone(),
            perturbation: Perturbation {
                delay_steps: n,
                ..Perturbation::default()
            },
            stream: format!("time_delay/{l}"),
        });
    }
    for i in 0..50 {
        let mut prng = rng::stream(seed, &format!("perturbation/profile/{i}"));
        let mut pulses = pulse_profile(&mut prng, STEPS, DT);
        // Only the actuated joint's pulses act (the robustness plant's D discards the rest).
        for p in &mut pulses {
            p[1 - act] = 0.0;
        }
        let l = add_level(&mut levels, 5, "profile", i as f64);
        jobs.push(Job {
            category: 5,
            level: l,
            params: nominal.clone(),
            perturbation: Perturbation {
                pulses,
                ..Perturbation::default()
            },
            stream: format!("perturbation/{i}"),
        });
    }

    let outcomes: Vec<Result<(bool, bool)>> = jobs
        .par_iter()
        .map(|job| {
            let plant = Plant::new(job.params.clone(), system.actuation());
            let mut controller = factory()?;
            let mut rng = rng::stream(seed, &job.stream);
            let run = simulate(
                &plant,
                controller.as_mut(),
                &job.perturbation,
                [0.0; 4],
                DT,
                STEPS,
                &mut rng,
            );
            Ok((success_v2(&run.x), success_v1(&run.x)))
        })
        .collect();
    for (job, outcome) in jobs.iter().zip(outcomes) {
        let (v2, v1) = outcome?;
        let level = &mut levels[job.category].1[job.level];
        level.runs += 1;
        level.successes_v2 += usize::from(v2);
        level.successes_v1 += usize::from(v1);
    }

    let category_score = |c: usize, v1: bool| -> f64 {
        let ls = &levels[c].1;
        let succ = |l: &Level| if v1 { l.successes_v1 } else { l.successes_v2 };
        if c == 1 || c == 2 {
            // A noise level passes if its mean success exceeds 0.5.
            let passed = ls
                .iter()
                .filter(|l| succ(l) as f64 / l.runs as f64 > 0.5)
                .count();
            passed as f64 / ls.len() as f64
        } else {
            let (s, n) = ls
                .iter()
                .fold((0, 0), |(s, n), l| (s + succ(l), n + l.runs));
            s as f64 / n as f64
        }
    };
    let categories = Categories::from_array(std::array::from_fn(|c| category_score(c, false)));
    let mut v1 = Categories::from_array(std::array::from_fn(|c| category_score(c, true)));
    v1.perturbation = f64::NAN;
    Ok(RobustnessResult {
        seed,
        runs: jobs.len(),
        score: categories.score_v2(),
        categories,
        score_v1: v1.score_v1(),
        categories_v1: v1,
        levels,
        delay_steps,
    })
}

// ---------------------------------------------------------------------------------------------
// ICRA 2025 global policy (simulation_v3)
// ---------------------------------------------------------------------------------------------

/// Steps of the 60 s global-policy run.
pub const GLOBAL_STEPS: usize = 30_000;
/// Duration of one reset (s).
pub const RESET_DURATION: f64 = 0.2;

/// The plant of the v3 harness: both motors available (D = I, ±6 N m on both joints).
pub fn global_plant(system: System) -> Plant {
    let mut p = DfkiParams::leaderboard(system);
    p.torque_limit = [6.0, 6.0];
    Plant::new(p, [1.0, 1.0])
}

/// The reset schedule: 15 resets, reset i due at 3.75 (i + 1) + U(−1, 1) s, targets
/// q ~ U[−π, π)², all drawn up front.
pub fn reset_schedule(rng: &mut Rng) -> Vec<(f64, [f64; 2])> {
    let times: Vec<f64> = (0..15)
        .map(|i| 3.75 * (i + 1) as f64 + rng.random_range(-1.0..1.0))
        .collect();
    times
        .into_iter()
        .map(|t| {
            let q = [rng.random_range(-PI..PI), rng.random_range(-PI..PI)];
            (t, q)
        })
        .collect()
}

/// DFKI's `GlobalPolicyTestingControllerV2`: the swing-up controller, except during the
/// scheduled resets, when a PID (Kp 10, Ki 0.1, Kd 1, internal dt 0.001 s, on the positions,
/// error history carried across resets) plus gravity compensation drives the robot toward
/// a random target for 0.2 s.
pub struct GlobalPolicyTest {
    inner: Box<dyn Controller>,
    gravity: Plant,
    schedule: Vec<(f64, [f64; 2])>,
    next: usize,
    /// Time spent in the current reset, when one is running.
    in_reset: Option<f64>,
    dt: f64,
    err_sum: [f64; 2],
    err_prev: [f64; 2],
    pid_calls: usize,
    /// Steps spent in resets (reported).
    pub reset_steps: usize,
}

impl GlobalPolicyTest {
    pub fn new(
        inner: Box<dyn Controller>,
        plant: &Plant,
        schedule: Vec<(f64, [f64; 2])>,
        dt: f64,
    ) -> Self {
        Self {
            inner,
            gravity: plant.clone(),
            schedule,
            next: 0,
            in_reset: None,
            dt,
            err_sum: [0.0; 2],
            err_prev: [0.0; 2],
            pid_calls: 0,
            reset_steps: 0,
        }
    }

    fn pid(&mut self, x: &[f64; 4], target: [f64; 2]) -> [f64; 2] {
        const KP: f64 = 10.0;
        const KI: f64 = 0.1;
        const KD: f64 = 1.0;
        const PID_DT: f64 = 0.001;
        let e = [target[0] - x[0], target[1] - x[1]];
        let mut u = [0.0; 2];
        for j in 0..2 {
            self.err_sum[j] += e[j];
            let d = if self.pid_calls >= 2 {
                KD * (e[j] - self.err_prev[j]) / PID_DT
            } else {
                0.0
            };
            u[j] = (KP * e[j] + KI * PID_DT * self.err_sum[j] + d).clamp(-6.0, 6.0);
        }
        self.err_prev = e;
        self.pid_calls += 1;
        u
    }
}

impl Controller for GlobalPolicyTest {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn reset(&mut self) {
        self.inner.reset();
        self.next = 0;
        self.in_reset = None;
        self.err_sum = [0.0; 2];
        self.err_prev = [0.0; 2];
        self.pid_calls = 0;
        self.reset_steps = 0;
    }
    fn control(&mut self, x: &[f64; 4], t: f64) -> [f64; 2] {
        if self.in_reset.is_none()
            && self.next < self.schedule.len()
            && t >= self.schedule[self.next].0
        {
            self.in_reset = Some(0.0);
        }
        if let Some(elapsed) = self.in_reset {
            if elapsed > RESET_DURATION {
                self.in_reset = None;
                self.next += 1;
            } else {
                self.in_reset = Some(elapsed + self.dt);
                self.reset_steps += 1;
                let target = self.schedule[self.next].1;
                let u = self.pid(x, target);
                let g = self.gravity.gravity([x[0], x[1]]);
                return [u[0] - g[0], u[1] - g[1]];
            }
        }
        self.inner.control(x, t)
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct GlobalResult {
    pub seed: u64,
    /// uptime / 60 s.
    pub score: f64,
    /// Time with the tip above 0.45 m (s).
    pub uptime_s: f64,
    /// Rising edges of "up" more than 1 s after the last counted one.
    pub swingups: usize,
    /// (due time s, target [q1, q2]) of each reset.
    pub resets: Vec<(f64, [f64; 2])>,
    pub reset_steps: usize,
    #[serde(skip)]
    pub trajectory: Trajectory,
}

/// The 60 s global-policy test with the reset schedule drawn from `seed`.
pub fn global(system: System, factory: &Factory, seed: u64) -> Result<GlobalResult> {
    let plant = global_plant(system);
    let schedule = reset_schedule(&mut rng::stream(seed, "global/resets"));
    let mut test = GlobalPolicyTest::new(factory()?, &plant, schedule.clone(), DT);
    let run = simulate(
        &plant,
        &mut test,
        &Perturbation::default(),
        [0.0; 4],
        DT,
        GLOBAL_STEPS,
        &mut rng::stream(seed, "global/noise"),
    );
    let trajectory = run.to_trajectory();
    let l = DfkiParams::leaderboard(system).l;
    let up = trajectory.up_rows(l);
    let mut uptime = 0.0;
    for k in 1..up.len() {
        if up[k] {
            uptime += trajectory.t[k] - trajectory.t[k - 1];
        }
    }
    let mut swingups = 0;
    let mut last_counted = f64::NEG_INFINITY;
    for k in 1..up.len() {
        if up[k] && !up[k - 1] && trajectory.t[k] - last_counted > 1.0 {
            swingups += 1;
            last_counted = trajectory.t[k];
        }
    }
    Ok(GlobalResult {
        seed,
        score: uptime / 60.0,
        uptime_s: uptime,
        swingups,
        resets: schedule,
        reset_steps: test.reset_steps,
        trajectory,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linspace_is_numpys() {
        assert_eq!(linspace(0.0, 0.04, 21)[20], 0.04);
        assert_eq!(linspace(0.75, 1.25, 21)[10], 1.0);
        assert_eq!(linspace(-0.1, 0.1, 21).len(), 21);
    }

    #[test]
    fn pulses_follow_dfki() {
        let mut r = rng::seeded(3);
        for _ in 0..20 {
            let p = pulse_profile(&mut r, STEPS, DT);
            assert_eq!(p.len(), STEPS);
            let peak = p
                .iter()
                .flat_map(|p| p.iter())
                .fold(0.0f64, |m, v| m.max(v.abs()));
            assert!((0.4..=5.0 + 1e-9).contains(&peak), "{peak}");
            // Nothing before 0.5 s (centres >= 1 s, widths <= 0.1 s).
            assert!(
                p[..250]
                    .iter()
                    .all(|p| p[0].abs() < 1e-3 && p[1].abs() < 1e-3)
            );
        }
    }

    #[test]
    fn success_boxes() {
        assert!(success_v2(&[[PI + 0.3, 2.0 * PI - 0.3, 0.9, -0.9]]));
        assert!(!success_v2(&[[PI + 0.36, 0.0, 0.0, 0.0]]));
        assert!(success_v2(&[[-PI, 4.0 * PI, 0.0, 0.0]]));
        assert!(success_v1(&[[0.0; 4], [PI, 0.05, 0.4, 0.0], [0.0; 4]]));
        assert!(!success_v1(&[[PI, 0.0, 0.6, 0.0]]));
    }
}
