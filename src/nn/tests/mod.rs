//! Checks of the `nn` core: every hand-written gradient against central finite differences
//! (in f64, where they are accurate to ~1e-9, so the tolerance 1e-6 still catches a wrong
//! gradient, see `gradient_check_rejects_a_wrong_gradient`), optimisers against hand-computed
//! steps, closed forms, and checkpoint round trips.
//! Ground layer (`nn`): imports only `rng`, `io` and the rest of `nn`.

use rand_distr::{Distribution, StandardNormal};

use super::*;
use crate::rng::{Rng, seeded};

const H: f64 = 1e-6;
const TOL: f64 = 1e-6;

fn normals(rng: &mut Rng, n: usize) -> Vec<f64> {
    (0..n).map(|_| StandardNormal.sample(rng)).collect()
}

/// Central differences of the scalar `f` at `x`, one coordinate at a time.
fn numeric_gradient(mut f: impl FnMut(&[f64]) -> f64, x: &[f64]) -> Vec<f64> {
    let mut x = x.to_vec();
    (0..x.len())
        .map(|i| {
            let x0 = x[i];
            x[i] = x0 + H;
            let up = f(&x);
            x[i] = x0 - H;
            let down = f(&x);
            x[i] = x0;
            (up - down) / (2.0 * H)
        })
        .collect()
}

/// The worst mismatch `|analytic - numeric| / (1 + |numeric|)`.
fn gradient_error(analytic: &[f64], numeric: &[f64]) -> f64 {
    assert_eq!(analytic.len(), numeric.len());
    analytic
        .iter()
        .zip(numeric)
        .map(|(a, n)| (a - n).abs() / (1.0 + n.abs()))
        .fold(0.0, f64::max)
}

fn assert_gradient(what: &str, analytic: &[f64], numeric: &[f64]) {
    let err = gradient_error(analytic, numeric);
    assert!(
        err < TOL,
        "{what}: gradient error {err:e}\nanalytic {analytic:?}\nnumeric  {numeric:?}"
    );
    // The check must have had something to check.
    assert!(
        numeric.iter().any(|g| g.abs() > 1e-3),
        "{what}: gradient is all ~0"
    );
}

fn assert_close(what: &str, a: f64, b: f64, tol: f64) {
    assert!((a - b).abs() <= tol * (1.0 + b.abs()), "{what}: {a} vs {b}");
}

// ---------------------------------------------------------------------------------------------
// MLP

/// `L = sum_k c_k y_k` for the network's output `y` on `x`.
fn weighted_output(mlp: &Mlp<f64>, ws: &mut MlpWorkspace<f64>, x: &[f64], c: &[f64]) -> f64 {
    mlp.forward(ws, x).iter().zip(c).map(|(y, c)| y * c).sum()
}

fn check_param_gradient(sizes: &[usize], activation: Activation, batch: usize) {
    let mut rng = seeded(10);
    let mut mlp = Mlp::<f64>::new(sizes, activation, &mut rng);
    let mut ws = mlp.workspace(batch);
    let x = normals(&mut rng, batch * mlp.input_dim());
    let c = normals(&mut rng, batch * mlp.output_dim());
    mlp.forward(&mut ws, &x);
    mlp.backward(&mut ws, &c, GradMode::Overwrite, None);
    let analytic = mlp.grads().to_vec();
    let mut probe = mlp.clone();
    let numeric = numeric_gradient(
        |p| {
            probe.params_mut().copy_from_slice(p);
            weighted_output(&probe, &mut ws, &x, &c)
        },
        mlp.params(),
    );
    assert_gradient(
        &format!("{sizes:?} {activation:?} params"),
        &analytic,
        &numeric,
    );
}

#[test]
fn mlp_param_gradient_relu() {
    check_param_gradient(&[3, 5, 4, 2], Activation::Relu, 4);
}

#[test]
fn mlp_param_gradient_tanh() {
    check_param_gradient(&[3, 5, 4, 2], Activation::Tanh, 4);
}

#[test]
fn mlp_param_gradient_any_depth() {
    check_param_gradient(&[2, 3], Activation::Tanh, 3); // a single Linear layer
    check_param_gradient(&[4, 6, 5, 7, 3, 1], Activation::Relu, 5);
    check_param_gradient(&[5, 8, 8, 8, 2], Activation::Tanh, 1); // batch 1 path
}

#[test]
fn mlp_input_gradient() {
    for activation in [Activation::Relu, Activation::Tanh] {
        let mut rng = seeded(11);
        let batch = 3;
        let mut mlp = Mlp::<f64>::new(&[5, 6, 6, 1], activation, &mut rng);
        let mut ws = mlp.workspace(batch);
        let x = normals(&mut rng, batch * 5);
        let c = normals(&mut rng, batch);
        let mut grad_x = vec![0.0; x.len()];
        mlp.forward(&mut ws, &x);
        mlp.backward(&mut ws, &c, GradMode::Overwrite, Some(&mut grad_x));
        let numeric = numeric_gradient(|x| weighted_output(&mlp, &mut ws, x, &c), &x);
        assert_gradient(&format!("{activation:?} input"), &grad_x, &numeric);

        // backward_input gives the same, without touching the parameter gradient.
        let grads_before = mlp.grads().to_vec();
        let mut grad_x2 = vec![0.0; x.len()];
        mlp.forward(&mut ws, &x);
        mlp.backward_input(&mut ws, &c, &mut grad_x2);
        assert_eq!(grad_x, grad_x2);
        assert_eq!(mlp.grads(), grads_before.as_slice());
    }
}

#[test]
fn mlp_backward_accumulates() {
    let mut rng = seeded(12);
    let mut mlp = Mlp::<f64>::new(&[3, 4, 2], Activation::Relu, &mut rng);
    let mut ws = mlp.workspace(2);
    let x = normals(&mut rng, 6);
    let c = normals(&mut rng, 4);
    mlp.forward(&mut ws, &x);
    mlp.backward(&mut ws, &c, GradMode::Overwrite, None);
    let once = mlp.grads().to_vec();
    mlp.backward(&mut ws, &c, GradMode::Accumulate, None);
    for (twice, once) in mlp.grads().iter().zip(&once) {
        assert_close("accumulated", *twice, 2.0 * once, 1e-14);
    }
    mlp.backward(&mut ws, &c, GradMode::Overwrite, None);
    assert_eq!(mlp.grads(), once.as_slice());
}

#[test]
fn mlp_jvp_matches_finite_difference_and_backward() {
    for activation in [Activation::Relu, Activation::Tanh] {
        for batch in [1, 4] {
            let mut rng = seeded(13);
            let mut mlp = Mlp::<f64>::new(&[3, 5, 4, 2], activation, &mut rng);
            let mut ws = mlp.workspace(batch);
            let x = normals(&mut rng, batch * 3);
            let v = normals(&mut rng, mlp.n_params());
            let jv = mlp.jvp(&mut ws, &x, &v).to_vec();
            // The JVP also leaves the plain forward output in the workspace.
            let y = ws.output().to_vec();
            let mut ws2 = mlp.workspace(batch);
            assert_eq!(mlp.forward(&mut ws2, &x), y.as_slice());

            // Each output's directional derivative along v, by central differences.
            let mut probe = mlp.clone();
            let mut shifted = |sign: f64| {
                let p: Vec<f64> = mlp
                    .params()
                    .iter()
                    .zip(&v)
                    .map(|(p, v)| p + sign * H * v)
                    .collect();
                probe.params_mut().copy_from_slice(&p);
                probe.forward(&mut ws2, &x).to_vec()
            };
            let (up, down) = (shifted(1.0), shifted(-1.0));
            let numeric: Vec<f64> = up
                .iter()
                .zip(&down)
                .map(|(u, d)| (u - d) / (2.0 * H))
                .collect();
            assert_gradient(&format!("{activation:?} batch {batch} jvp"), &jv, &numeric);

            // Adjoint identity <c, J v> = <J^T c, v> ties the JVP to backward.
            let c = normals(&mut rng, jv.len());
            mlp.forward(&mut ws, &x);
            mlp.backward(&mut ws, &c, GradMode::Overwrite, None);
            let lhs: f64 = c.iter().zip(&jv).map(|(a, b)| a * b).sum();
            let rhs: f64 = mlp.grads().iter().zip(&v).map(|(a, b)| a * b).sum();
            assert_close("adjoint", lhs, rhs, 1e-12);
        }
    }
}

#[test]
fn mlp_batch1_equals_row_of_batch64() {
    let mut rng = seeded(14);
    let mlp = Mlp::<f32>::new(&[4, 32, 32, 32, 2], Activation::Relu, &mut rng);
    let mut ws = mlp.workspace(64);
    let x: Vec<f32> = normals(&mut rng, 64 * 4)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let batch_out = mlp.forward(&mut ws, &x).to_vec();
    let mut ws1 = mlp.workspace(1);
    for row in 0..64 {
        let single = mlp.forward(&mut ws1, &x[row * 4..(row + 1) * 4]);
        for (a, b) in single.iter().zip(&batch_out[row * 2..(row + 1) * 2]) {
            // Same maths; gemm picks different kernels (gemv vs packed) so only f32 rounding differs.
            assert!(
                (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                "row {row}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn mlp_init_is_pytorch_default_and_seeded() {
    let sizes = [4, 32, 32, 1];
    let a = Mlp::<f32>::new(&sizes, Activation::Relu, &mut seeded(5));
    let b = Mlp::<f32>::new(&sizes, Activation::Relu, &mut seeded(5));
    let c = Mlp::<f32>::new(&sizes, Activation::Relu, &mut seeded(6));
    assert_eq!(a.params(), b.params());
    assert_ne!(a.params(), c.params());
    assert_eq!(a.n_params(), 4 * 32 + 32 + 32 * 32 + 32 + 32 + 1);
    for (l, &fan_in) in sizes[..a.n_layers()].iter().enumerate() {
        let bound = 1.0 / (fan_in as f32).sqrt();
        for &p in a.weight(l).iter().chain(a.bias(l)) {
            assert!(p.abs() <= bound, "layer {l}: {p} outside +-{bound}");
        }
        // Uniform on the whole interval, not a narrower one: the extremes come close.
        let max = a.weight(l).iter().fold(0.0f32, |m, p| m.max(p.abs()));
        assert!(
            max > 0.8 * bound,
            "layer {l}: max |w| {max} vs bound {bound}"
        );
    }
    assert_eq!(a.weight(1).len(), 32 * 32);
    assert_eq!(a.bias_range(0).end, a.weight_range(1).start);
}

#[test]
fn target_network_copy_and_polyak() {
    let mut rng = seeded(15);
    let online = Mlp::<f32>::new(&[2, 3, 1], Activation::Relu, &mut rng);
    let mut target = Mlp::<f32>::zeros(&[2, 3, 1], Activation::Relu);
    target.polyak_update(&online, 0.75);
    for (t, o) in target.params().iter().zip(online.params()) {
        assert!((t - 0.25 * o).abs() < 1e-7);
    }
    target.copy_params_from(&online);
    assert_eq!(target.params(), online.params());
}

// ---------------------------------------------------------------------------------------------
// Gradient checker sanity

#[test]
fn gradient_check_rejects_a_wrong_gradient() {
    // With the MLP's true gradient the error is ~1e-10; a 1% error in a single entry, or a
    // gradient from the wrong activation derivative, must be caught.
    let mut rng = seeded(16);
    let mut mlp = Mlp::<f64>::new(&[3, 5, 2], Activation::Tanh, &mut rng);
    let mut ws = mlp.workspace(2);
    let x = normals(&mut rng, 6);
    let c = normals(&mut rng, 4);
    mlp.forward(&mut ws, &x);
    mlp.backward(&mut ws, &c, GradMode::Overwrite, None);
    let good = mlp.grads().to_vec();
    let mut probe = mlp.clone();
    let numeric = numeric_gradient(
        |p| {
            probe.params_mut().copy_from_slice(p);
            weighted_output(&probe, &mut ws, &x, &c)
        },
        mlp.params(),
    );
    assert!(gradient_error(&good, &numeric) < 1e-8);
    let mut bad = good.clone();
    let i = bad
        .iter()
        .position(|g| g.abs() > 0.1)
        .expect("some sizeable gradient");
    bad[i] *= 1.01;
    assert!(gradient_error(&bad, &numeric) > TOL);

    // A ReLU network's gradient applied to the tanh network is wrong too.
    let mut relu = Mlp::<f64>::zeros(mlp.sizes(), Activation::Relu);
    relu.copy_params_from(&mlp);
    relu.forward(&mut ws, &x);
    relu.backward(&mut ws, &c, GradMode::Overwrite, None);
    assert!(gradient_error(relu.grads(), &numeric) > TOL);
}

// ---------------------------------------------------------------------------------------------
// Losses

#[test]
fn mse_value_and_gradient() {
    let mut rng = seeded(20);
    let target = normals(&mut rng, 7);
    let pred = normals(&mut rng, 7);
    let mut grad = vec![0.0; 7];
    let loss = mse(&pred, &target, Some(&mut grad));
    let direct: f64 = pred
        .iter()
        .zip(&target)
        .map(|(p, t)| (p - t).powi(2))
        .sum::<f64>()
        / 7.0;
    assert_close("mse", loss, direct, 1e-15);
    let numeric = numeric_gradient(|p| mse(p, &target, None), &pred);
    assert_gradient("mse", &grad, &numeric);
}

#[test]
fn bce_with_logits_value_and_gradient() {
    let logits = [-3.0, -0.5, 0.0, 0.7, 2.5, 4.0];
    let targets = [0.0, 1.0, 1.0, 0.0, 1.0, 0.0];
    for pos_weight in [1.0, 0.37, 12.0] {
        let mut grad = vec![0.0; logits.len()];
        let loss = bce_with_logits(&logits, &targets, pos_weight, Some(&mut grad));
        // The textbook form, fine at these moderate logits.
        let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
        let direct: f64 = logits
            .iter()
            .zip(&targets)
            .map(|(&x, &y)| -(pos_weight * y * sig(x).ln() + (1.0 - y) * (1.0 - sig(x)).ln()))
            .sum::<f64>()
            / logits.len() as f64;
        assert_close("bce", loss, direct, 1e-12);
        let numeric = numeric_gradient(|x| bce_with_logits(x, &targets, pos_weight, None), &logits);
        assert_gradient(&format!("bce pos_weight {pos_weight}"), &grad, &numeric);
    }
    // Stable where the textbook form overflows: a confident wrong logit costs ~|x|.
    let loss = bce_with_logits(&[200.0f32, -200.0], &[0.0, 1.0], 2.0, None);
    assert!((loss - (200.0 + 2.0 * 200.0) / 2.0).abs() < 1e-3, "{loss}");
}

// ---------------------------------------------------------------------------------------------
// Squashed Gaussian

#[test]
fn squashed_gaussian_log_prob_closed_form() {
    let d = 3;
    let mut head = SquashedGaussian::<f64>::new(d, 2);
    // mu, log_std per row; row 1 has a log_std above the clamp (2).
    let params = [
        0.3, -1.2, 0.05, -0.4, 0.2, -1.5, 1.5, 0.0, -0.7, 2.6, -3.0, 0.1,
    ];
    let eps = [0.8, -0.3, 1.9, -1.1, 0.4, 0.0];
    let (action, log_prob) = head.forward(&params, &eps);
    let (action, log_prob) = (action.to_vec(), log_prob.to_vec());
    for b in 0..2 {
        let mut expected = 0.0;
        for i in 0..d {
            let mu = params[b * 2 * d + i];
            let log_std = params[b * 2 * d + d + i].clamp(-20.0, 2.0);
            let sigma = f64::exp(log_std);
            let u = mu + sigma * eps[b * d + i];
            // Change of variables a = tanh(u): p_A(a) = p_U(u) / |da/du|, da/du = 1 - tanh(u)^2.
            let normal = -(u - mu).powi(2) / (2.0 * sigma * sigma)
                - sigma.ln()
                - 0.5 * (2.0 * std::f64::consts::PI).ln();
            expected += normal - (1.0 - u.tanh().powi(2)).ln();
            assert_close("action", action[b * d + i], u.tanh(), 1e-15);
        }
        // The direct form loses ~1e-11 to cancellation in 1 - tanh(u)^2 at |u| ~ 10.
        assert_close("log prob", log_prob[b], expected, 1e-9);
    }
    // Deterministic evaluation: eps = 0 gives tanh(mu), and so does mean_action.
    let (a0, _) = head.forward(&params, &[0.0; 6]);
    let a0 = a0.to_vec();
    let mut mean = [0.0; 6];
    head.mean_action(&params, &mut mean);
    for b in 0..2 {
        for i in 0..d {
            assert_eq!(a0[b * d + i], params[b * 2 * d + i].tanh());
            assert_eq!(mean[b * d + i], a0[b * d + i]);
        }
    }
    // Far in the tail, where 1 - tanh(u)^2 rounds to 0 in f32, the log-prob stays finite.
    let mut head32 = SquashedGaussian::<f32>::new(1, 1);
    let (_, lp) = head32.forward(&[12.0, 0.0], &[0.0]);
    assert!(lp[0].is_finite() && lp[0] > 10.0, "{}", lp[0]);
}

#[test]
fn squashed_gaussian_reparameterised_gradient() {
    let d = 2;
    let batch = 3;
    let mut rng = seeded(21);
    let mut head_params = normals(&mut rng, batch * 2 * d);
    head_params[2 * d + d] = 3.1; // a clamped log_std: zero gradient
    head_params[2 * 2 * d + d + 1] = -21.0;
    let eps = normals(&mut rng, batch * d);
    let c_action = normals(&mut rng, batch * d);
    let c_log_prob = normals(&mut rng, batch);
    let mut head = SquashedGaussian::<f64>::new(d, batch);
    // L = sum c_a a + sum c_l log pi: both paths at once, and each alone.
    for (w_a, w_l) in [(1.0, 1.0), (1.0, 0.0), (0.0, 1.0)] {
        let ga: Vec<f64> = c_action.iter().map(|c| w_a * c).collect();
        let gl: Vec<f64> = c_log_prob.iter().map(|c| w_l * c).collect();
        let loss = |head: &mut SquashedGaussian<f64>, p: &[f64]| {
            let (a, lp) = head.forward(p, &eps);
            a.iter().zip(&ga).map(|(a, c)| a * c).sum::<f64>()
                + lp.iter().zip(&gl).map(|(l, c)| l * c).sum::<f64>()
        };
        loss(&mut head, &head_params);
        let mut analytic = vec![0.0; head_params.len()];
        head.backward(&ga, &gl, &mut analytic);
        let mut probe = SquashedGaussian::<f64>::new(d, batch);
        let numeric = numeric_gradient(|p| loss(&mut probe, p), &head_params);
        assert_gradient(
            &format!("squashed gaussian ({w_a}, {w_l})"),
            &analytic,
            &numeric,
        );
        assert_eq!(analytic[2 * d + d], 0.0);
        assert_eq!(analytic[2 * 2 * d + d + 1], 0.0);
    }
}

#[test]
fn policy_gradient_through_q_into_the_action() {
    // The SAC policy loss mean(alpha log pi(a~|s) - Q(s, a~)) end to end: policy MLP, squashed
    // head, Q MLP's input gradient, against finite differences over the policy's parameters.
    let (obs_dim, act_dim, batch, alpha) = (3, 2, 4, 0.2);
    let mut rng = seeded(22);
    let mut policy = Mlp::<f64>::new(&[obs_dim, 8, 2 * act_dim], Activation::Relu, &mut rng);
    let q = Mlp::<f64>::new(&[obs_dim + act_dim, 8, 1], Activation::Relu, &mut rng);
    let obs = normals(&mut rng, batch * obs_dim);
    let eps = normals(&mut rng, batch * act_dim);
    let mut policy_ws = policy.workspace(batch);
    let mut q_ws = q.workspace(batch);
    let mut head = SquashedGaussian::<f64>::new(act_dim, batch);
    let mut q_input = vec![0.0; batch * (obs_dim + act_dim)];

    let mut loss = |policy: &Mlp<f64>,
                    policy_ws: &mut MlpWorkspace<f64>,
                    q_ws: &mut MlpWorkspace<f64>,
                    head: &mut SquashedGaussian<f64>| {
        let out = policy.forward(policy_ws, &obs);
        let (a, lp) = head.forward(out, &eps);
        for b in 0..batch {
            q_input[b * (obs_dim + act_dim)..][..obs_dim]
                .copy_from_slice(&obs[b * obs_dim..][..obs_dim]);
            q_input[b * (obs_dim + act_dim) + obs_dim..][..act_dim]
                .copy_from_slice(&a[b * act_dim..][..act_dim]);
        }
        let lp_sum: f64 = lp.iter().sum();
        let q_sum: f64 = q.forward(q_ws, &q_input).iter().sum();
        (alpha * lp_sum - q_sum) / batch as f64
    };
    loss(&policy, &mut policy_ws, &mut q_ws, &mut head);
    let grad_q_out = vec![-1.0 / batch as f64; batch];
    let mut grad_q_in = vec![0.0; batch * (obs_dim + act_dim)];
    q.backward_input(&mut q_ws, &grad_q_out, &mut grad_q_in);
    let grad_a: Vec<f64> = grad_q_in
        .chunks(obs_dim + act_dim)
        .flat_map(|r| r[obs_dim..].to_vec())
        .collect();
    let grad_lp = vec![alpha / batch as f64; batch];
    let mut grad_head = vec![0.0; batch * 2 * act_dim];
    head.backward(&grad_a, &grad_lp, &mut grad_head);
    policy.backward(&mut policy_ws, &grad_head, GradMode::Overwrite, None);

    let mut probe = policy.clone();
    let numeric = numeric_gradient(
        |p| {
            probe.params_mut().copy_from_slice(p);
            loss(&probe, &mut policy_ws, &mut q_ws, &mut head)
        },
        policy.params(),
    );
    assert_gradient("policy through Q", policy.grads(), &numeric);
}

// ---------------------------------------------------------------------------------------------
// Diagonal Gaussian

#[test]
fn diag_gaussian_log_prob_and_entropy() {
    let dist = DiagGaussian::new(2);
    let mean = [0.5, -1.0];
    let log_std = [0.3, -0.2];
    let action = [1.1, -0.4];
    let mut lp = [0.0];
    dist.log_prob(&mean, &log_std, &action, &mut lp);
    let normal = |x: f64, mu: f64, s: f64| {
        (-(x - mu).powi(2) / (2.0 * s * s)).exp() / (s * (2.0 * std::f64::consts::PI).sqrt())
    };
    let expected = (normal(1.1, 0.5, 0.3f64.exp()) * normal(-0.4, -1.0, (-0.2f64).exp())).ln();
    assert_close("diag log prob", lp[0], expected, 1e-12);
    // Entropy of N(0, 1) is 0.5 ln(2 pi e) = 1.4189385...
    assert_close(
        "entropy",
        DiagGaussian::new(1).entropy(&[0.0f64]),
        1.418_938_533_204_672_7,
        1e-15,
    );
    assert_close(
        "entropy",
        dist.entropy(&log_std),
        2.0 * 1.418_938_533_204_672_7 + 0.1,
        1e-14,
    );
}

#[test]
fn diag_gaussian_log_prob_gradient() {
    let (d, batch) = (3, 4);
    let mut rng = seeded(30);
    let dist = DiagGaussian::new(d);
    let mean = normals(&mut rng, batch * d);
    let log_std: Vec<f64> = normals(&mut rng, d).iter().map(|s| 0.5 * s).collect();
    let action = normals(&mut rng, batch * d);
    let c = normals(&mut rng, batch);
    let objective = |mean: &[f64], log_std: &[f64]| {
        let mut lp = vec![0.0; batch];
        dist.log_prob(mean, log_std, &action, &mut lp);
        lp.iter().zip(&c).map(|(l, c)| l * c).sum::<f64>()
    };
    let mut grad_mean = vec![0.0; batch * d];
    let mut grad_log_std = vec![0.0; d];
    dist.log_prob_backward(
        (&mean, &log_std, &action),
        &c,
        &mut grad_mean,
        &mut grad_log_std,
    );
    assert_gradient(
        "log prob / mean",
        &grad_mean,
        &numeric_gradient(|m| objective(m, &log_std), &mean),
    );
    assert_gradient(
        "log prob / log_std",
        &grad_log_std,
        &numeric_gradient(|s| objective(&mean, s), &log_std),
    );
}

#[test]
fn diag_gaussian_kl_and_gradient() {
    let (d, batch) = (2, 3);
    let mut rng = seeded(31);
    let dist = DiagGaussian::new(d);
    let mean_old = normals(&mut rng, batch * d);
    let log_std_old: Vec<f64> = normals(&mut rng, d).iter().map(|s| 0.5 * s).collect();
    let mean_new = normals(&mut rng, batch * d);
    let log_std_new: Vec<f64> = normals(&mut rng, d).iter().map(|s| 0.5 * s).collect();
    let mut kl = vec![0.0; batch];
    dist.kl(
        (&mean_old, &log_std_old),
        (&mean_old, &log_std_old),
        &mut kl,
    );
    assert!(kl.iter().all(|k| k.abs() < 1e-15), "KL(p || p) = {kl:?}");
    dist.kl(
        (&mean_old, &log_std_old),
        (&mean_new, &log_std_new),
        &mut kl,
    );
    assert!(kl.iter().all(|&k| k > 0.0));
    // One dimension by the textbook formula log(s2/s1) + (s1^2 + (m1 - m2)^2) / (2 s2^2) - 1/2.
    let (s1, s2) = (log_std_old[0].exp(), log_std_new[0].exp());
    let mut kl0 = [0.0];
    DiagGaussian::new(1).kl(
        (&mean_old[..1], &log_std_old[..1]),
        (&mean_new[..1], &log_std_new[..1]),
        &mut kl0,
    );
    let expected =
        (s2 / s1).ln() + (s1 * s1 + (mean_old[0] - mean_new[0]).powi(2)) / (2.0 * s2 * s2) - 0.5;
    assert_close("kl 1d", kl0[0], expected, 1e-14);

    let c = normals(&mut rng, batch);
    let objective = |mean: &[f64], log_std: &[f64]| {
        let mut kl = vec![0.0; batch];
        dist.kl((&mean_old, &log_std_old), (mean, log_std), &mut kl);
        kl.iter().zip(&c).map(|(k, c)| k * c).sum::<f64>()
    };
    let mut grad_mean = vec![0.0; batch * d];
    let mut grad_log_std = vec![0.0; d];
    dist.kl_backward(
        (&mean_old, &log_std_old),
        (&mean_new, &log_std_new),
        &c,
        &mut grad_mean,
        &mut grad_log_std,
    );
    assert_gradient(
        "kl / mean",
        &grad_mean,
        &numeric_gradient(|m| objective(m, &log_std_new), &mean_new),
    );
    assert_gradient(
        "kl / log_std",
        &grad_log_std,
        &numeric_gradient(|s| objective(&mean_new, s), &log_std_new),
    );
}

mod state;
