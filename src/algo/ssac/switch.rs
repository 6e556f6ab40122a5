//! Who is in charge: the hysteresis on the gate's output G(s), the command of the controller
//! in charge, and the switched policy that evaluation runs. SSAC's training loop steps
//! through the same [`Switch`]. May import the rest of `algo`, control, env and ground.

use super::SsacConfig;
use super::gate::Gate;
use crate::algo::sac::DeterministicPolicy;
use crate::control::Policy;
use crate::env::chain::MAX_STATE;
use crate::env::{Command, Gain, Input, LinearFeedback, write_obs};
use crate::eval::chain::ChainPolicy;

/// The hysteresis of docs/algorithms.md#hysteresis: on above `on`, off below `off`, else unchanged.
#[inline]
pub fn hysteresis(active: bool, g: f64, on: f64, off: f64) -> bool {
    if active { g >= off } else { g > on }
}

/// The switch of one agent step: who is in charge after the gate's output (the hysteresis),
/// and the command that controller gives. Training and evaluation both step through this.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Switch {
    /// The balance controller (the LQR), evaluated at every substep while in charge.
    pub balance: LinearFeedback,
    /// Torque limit: the swing-up action `a` in [-1, 1] is the torque `limit * a`, held.
    pub limit: f64,
    /// Hand over to the balance controller when G > `on`...
    pub on: f64,
    /// ...and back to the swing-up when G < `off`.
    pub off: f64,
}

impl Switch {
    /// The trained policy's switch: its hysteresis is `cfg.deployed_hysteresis()` (training's
    /// own steps apply `hysteresis_on`, `hysteresis_off`).
    pub fn new(balance: LinearFeedback, limit: f64, cfg: &SsacConfig) -> Self {
        let (on, off) = cfg.deployed_hysteresis();
        Self {
            balance,
            limit,
            on,
            off,
        }
    }

    /// Whether the balance controller is in charge for this step, given whether it was in the
    /// last one and the gate's output `g`.
    #[inline]
    pub fn balancing(&self, was_balancing: bool, g: f64) -> bool {
        hysteresis(was_balancing, g, self.on, self.off)
    }

    /// The command of the controller in charge; `swingup_action` (in [-1, 1]) is ignored while
    /// balancing.
    #[inline]
    pub fn command(&self, balancing: bool, swingup_action: f32) -> Command {
        if balancing {
            Command::Feedback(self.balance)
        } else {
            Command::Hold(self.limit * swingup_action as f64)
        }
    }
}

/// The switched policy as an evaluation [`Policy`]: gate + [`Switch`] (hysteresis, LQR) + the
/// deterministic swing-up policy (`25 tanh(mu)`).
pub struct SwitchedPolicy {
    pub gate: Gate,
    pub swingup: DeterministicPolicy,
    pub switch: Switch,
    active: Vec<bool>,
    obs: Vec<f32>,
    g: Vec<f32>,
    a: Vec<f32>,
}

impl SwitchedPolicy {
    pub fn new(
        gate: Gate,
        swingup: DeterministicPolicy,
        balance: LinearFeedback,
        limit: f64,
        cfg: &SsacConfig,
    ) -> Self {
        Self {
            gate,
            swingup,
            switch: Switch::new(balance, limit, cfg),
            active: Vec::new(),
            obs: Vec::new(),
            g: Vec::new(),
            a: Vec::new(),
        }
    }
}

impl Policy for SwitchedPolicy {
    fn name(&self) -> String {
        "ssac".into()
    }
    fn reset(&mut self, n: usize) {
        // Each episode starts with the swing-up controller in charge (docs/control.md#switched).
        self.active = vec![false; n];
    }
    fn act(&mut self, obs: &[[f64; 4]], commands: &mut [Command]) {
        let n = obs.len();
        self.active.resize(n, false);
        self.obs.resize(4 * n, 0.0);
        self.g.resize(n, 0.0);
        self.a.resize(n, 0.0);
        for (k, o) in obs.iter().enumerate() {
            write_obs(o, &mut self.obs[4 * k..4 * k + 4]);
        }
        self.gate.probabilities(&self.obs, &mut self.g);
        self.swingup.actions(&self.obs, &mut self.a);
        for k in 0..n {
            self.active[k] = self.switch.balancing(self.active[k], self.g[k] as f64);
            commands[k] = self.switch.command(self.active[k], self.a[k]);
        }
    }
}

/// The switched policy on a chain system, as an evaluation [`ChainPolicy`]: the gate and the
/// hysteresis decide once per agent step; the system's LQR then acts at every substep, or the
/// deterministic swing-up policy's input (`u_max tanh(mu)`) is held.
pub struct ChainSwitchedPolicy {
    pub gate: Gate,
    pub swingup: DeterministicPolicy,
    pub gain: Gain,
    pub limit: f64,
    /// The hysteresis: the LQR takes over when G > `on` and hands back when G < `off`.
    pub on: f64,
    pub off: f64,
    /// The gate's inputs (the state), and the swing-up's (the state, and the applied input
    /// where the run observes it: `ssac_chain.observe_input`), from their networks.
    dim: usize,
    swingup_dim: usize,
    active: Vec<bool>,
    obs: Vec<f32>,
    swingup_obs: Vec<f32>,
    g: Vec<f32>,
    a: Vec<f32>,
}

impl ChainSwitchedPolicy {
    pub fn new(
        gate: Gate,
        swingup: DeterministicPolicy,
        gain: Gain,
        limit: f64,
        cfg: &SsacConfig,
    ) -> Self {
        let (on, off) = cfg.deployed_hysteresis();
        Self {
            dim: gate.dim(),
            swingup_dim: swingup.mlp().input_dim(),
            gate,
            swingup,
            gain,
            limit,
            on,
            off,
            active: Vec::new(),
            obs: Vec::new(),
            swingup_obs: Vec::new(),
            g: Vec::new(),
            a: Vec::new(),
        }
    }

    /// The swing-up's observation size (the gate's, plus the applied input if observed).
    pub fn swingup_dim(&self) -> usize {
        self.swingup_dim
    }
}

impl ChainPolicy for ChainSwitchedPolicy {
    fn name(&self) -> String {
        "ssac".into()
    }
    fn reset(&mut self, n: usize) {
        self.active = vec![false; n];
    }
    fn act(&mut self, obs: &[[f64; MAX_STATE]], inputs: &mut [Input]) {
        let (n, d, sd) = (obs.len(), self.dim, self.swingup_dim);
        self.active.resize(n, false);
        self.obs.resize(d * n, 0.0);
        if sd > d {
            self.swingup_obs.resize(sd * n, 0.0);
        }
        self.g.resize(n, 0.0);
        self.a.resize(n, 0.0);
        for (k, o) in obs.iter().enumerate() {
            write_obs(&o[..d], &mut self.obs[d * k..d * k + d]);
            if sd > d {
                write_obs(&o[..sd], &mut self.swingup_obs[sd * k..sd * k + sd]);
            }
        }
        self.gate.probabilities(&self.obs, &mut self.g);
        let swingup_obs = if sd > d { &self.swingup_obs } else { &self.obs };
        self.swingup.actions(swingup_obs, &mut self.a);
        for k in 0..n {
            self.active[k] = hysteresis(self.active[k], self.g[k] as f64, self.on, self.off);
            inputs[k] = if self.active[k] {
                Input::Feedback(self.gain)
            } else {
                Input::Hold(self.limit * self.a[k] as f64)
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn switch() -> Switch {
        let balance = LinearFeedback {
            gain: [1.0, 2.0, 3.0, 4.0],
            goal: [0.0; 4],
        };
        Switch::new(balance, 25.0, &SsacConfig::chain())
    }

    /// Who is in charge after each G of a sequence, starting with the swing-up.
    fn in_charge(gs: &[f64]) -> Vec<bool> {
        let s = switch();
        let mut balancing = false;
        gs.iter()
            .map(|&g| {
                balancing = s.balancing(balancing, g);
                balancing
            })
            .collect()
    }

    #[test]
    fn the_defaults_are_the_papers_thresholds() {
        // Without a deployed hysteresis (chain systems, `--preset paper`) the trained policy
        // switches at training's thresholds, the paper's.
        let s = switch();
        assert_eq!((s.on, s.off), (0.9, 0.5));
        // The acrobot's default hands over at G > 0.8 once trained; training keeps 0.9.
        let acrobot = SsacConfig::default();
        assert_eq!((acrobot.hysteresis_on, acrobot.hysteresis_off), (0.9, 0.5));
        let s = Switch::new(s.balance, 25.0, &acrobot);
        assert_eq!((s.on, s.off), (0.8, 0.5));
    }

    #[test]
    fn hysteresis_table() {
        let (t, f) = (true, false);
        #[rustfmt::skip]
        let table: &[(&[f64], &[bool])] = &[
            // Exactly at `on` is not above it; just above hands over.
            (&[0.0, 0.9, 0.900_000_1, 0.95], &[f, f, t, t]),
            // Once balancing, anything >= `off` keeps the LQR, exactly 0.5 included...
            (&[0.95, 0.7, 0.5, 0.6, 0.91], &[t, t, t, t, t]),
            // ...and below `off` hands back; then `on` must be exceeded again.
            (&[0.95, 0.499_999_9, 0.7, 0.9, 0.91], &[t, f, f, f, t]),
            // Between the thresholds nothing changes, whoever is in charge.
            (&[0.7, 0.6, 0.8], &[f, f, f]),
            (&[1.0, 0.7, 0.6, 0.8], &[t, t, t, t]),
            // Flicker around `off` and `on`.
            (&[0.91, 0.49, 0.91, 0.49], &[t, f, t, f]),
            // A NaN gate output never hands over and hands back to the swing-up.
            (&[f64::NAN, 0.95, f64::NAN], &[f, t, f]),
        ];
        for (gs, want) in table {
            assert_eq!(in_charge(gs), *want, "G = {gs:?}");
        }
    }

    #[test]
    fn the_command_is_the_controller_in_charge() {
        let s = switch();
        assert_eq!(s.command(true, 0.3), Command::Feedback(s.balance));
        assert_eq!(s.command(false, 0.3), Command::Hold(25.0 * 0.3f32 as f64));
        assert_eq!(s.command(false, -1.0), Command::Hold(-25.0));
    }
}
