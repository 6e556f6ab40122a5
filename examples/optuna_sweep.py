"""An Optuna sweep over SSAC's settings, training in-process with `ssac.train`.

    pip install . optuna
    python examples/optuna_sweep.py --trials 20 --steps 3e5 --out runs/sweep

Every trial is a normal run directory (`runs/sweep/trial-<n>/`: config.toml, eval.json,
metrics.csv, ...); the score is the balance map's fraction (`map_balanced_fraction` of
eval.json). The keys are the CLI's `--set` keys (configs/paper.toml lists them all).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import ssac


def objective(trial, out_dir: Path, steps: float, fixed: dict | None = None) -> float:
    """Trains one SSAC run with the trial's settings; returns its balance-map fraction."""
    overrides = dict(fixed or {})
    overrides.update(
        {
            "ssac.sac.lr": trial.suggest_float("lr", 1e-4, 3e-3, log=True),
            "ssac.sac.ent_coef": trial.suggest_float("ent_coef", 0.01, 0.2, log=True),
            "ssac.gate.positive_weight": trial.suggest_float("positive_weight", 0.01, 1.0, log=True),
            "ssac.hysteresis_on": trial.suggest_float("hysteresis_on", 0.6, 0.95),
            # Evaluate at the trial's thresholds, not the default deployed G > 0.8.
            "ssac.deploy_hysteresis": [],
            "ssac.sac.gradient_steps": trial.suggest_int("gradient_steps", 1, 8),
        }
    )
    run = ssac.train(
        algo="ssac",
        out=Path(out_dir) / f"trial-{trial.number}",
        seed=0,
        steps=steps,
        set=overrides,
    )
    return json.loads((run / "eval.json").read_text())["map_balanced_fraction"]


def main() -> None:
    import optuna

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--steps", type=float, default=3e5, help="environment steps per trial")
    p.add_argument("--out", type=Path, default=Path("runs/sweep"))
    args = p.parse_args()
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=0))
    study.optimize(lambda t: objective(t, args.out, args.steps), n_trials=args.trials)
    print("best balance-map fraction", study.best_value, "with", study.best_params)


if __name__ == "__main__":
    main()
