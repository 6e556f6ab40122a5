//! Losses with their gradients, mean reduction as PyTorch's defaults.
//! Ground layer (`nn`): imports only `rng`, `io` and the rest of `nn`.

use super::real::Real;

/// `torch.nn.MSELoss()`: `mean_k (pred_k - target_k)^2` over all elements (for one output per
/// row: the mean over the batch). If `grad` is given, writes `dL/dpred = 2 (pred - target) / n`.
pub fn mse<T: Real>(pred: &[T], target: &[T], grad: Option<&mut [T]>) -> T {
    assert_eq!(
        pred.len(),
        target.len(),
        "mse: pred and target differ in length"
    );
    let n = T::from_f64(pred.len() as f64);
    let loss = pred
        .iter()
        .zip(target)
        .map(|(&p, &t)| (p - t) * (p - t))
        .sum::<T>()
        / n;
    if let Some(grad) = grad {
        let scale = T::from_f64(2.0) / n;
        for ((g, &p), &t) in grad[..pred.len()].iter_mut().zip(pred).zip(target) {
            *g = scale * (p - t);
        }
    }
    loss
}

/// `torch.nn.BCEWithLogitsLoss(pos_weight = w)`, mean reduction: for logit `x` and label `y`
///
/// ```text
/// l = (1 - y) x + (1 + (w - 1) y) (log(1 + e^-|x|) + max(-x, 0))
/// ```
///
/// which is `-[w y log sigmoid(x) + (1 - y) log(1 - sigmoid(x))]` without overflow (PyTorch's
/// own form). The gate's class weight (SPEC §4: `c_w = n_total / n_positive * 0.01`) is `w`.
/// If `grad` is given, writes `dL/dx = [(1 - y) - (1 + (w - 1) y) sigmoid(-x)] / n`.
pub fn bce_with_logits<T: Real>(
    logits: &[T],
    targets: &[T],
    pos_weight: T,
    grad: Option<&mut [T]>,
) -> T {
    assert_eq!(
        logits.len(),
        targets.len(),
        "bce_with_logits: logits and targets differ in length"
    );
    let n = T::from_f64(logits.len() as f64);
    let log_weight = |y: T| T::ONE + (pos_weight - T::ONE) * y;
    let loss = logits
        .iter()
        .zip(targets)
        .map(|(&x, &y)| (T::ONE - y) * x + log_weight(y) * (-x).softplus())
        .sum::<T>()
        / n;
    if let Some(grad) = grad {
        for ((g, &x), &y) in grad[..logits.len()].iter_mut().zip(logits).zip(targets) {
            *g = ((T::ONE - y) - log_weight(y) * (-x).sigmoid()) / n;
        }
    }
    loss
}
