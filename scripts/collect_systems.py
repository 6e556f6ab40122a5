#!/usr/bin/env python3
"""Collects chain-system runs (`ssac train --env NAME --out RUNS/NAME/ALGO-seedK`, and
`ssac eval --env NAME --controller lqr --out RUNS/NAME/lqr`) into results/systems/NAME/: the
small files of every run (no checkpoints) and table.md (mean ± std and worst seed per
algorithm). Usage: collect_systems.py RUNS_DIR RESULTS_DIR"""

import json
import shutil
import statistics
import sys
import tomllib
from pathlib import Path

KEEP = ["eval.json", "run.json", "config.toml", "system.toml", "gate.json",
        "balance_map.png", "balance_map.json", "learning_curve.png",
        "gate_map_after_slice.png", "balanced_episodes.png", "lqr_fraction.png",
        "selection.json"]
METRICS = [("eval_balanced_fraction", "reset"), ("wide_reset_balanced_fraction", "wide reset"),
           ("map_balanced_fraction", "balance map")]


def pct(xs):
    if len(xs) == 1:
        return f"{100 * xs[0]:.1f}%"
    return f"{100 * statistics.mean(xs):.1f} ± {100 * statistics.pstdev(xs):.1f}% (worst {100 * min(xs):.1f}%)"


def load_toml(path: Path) -> dict:
    """A run's TOML file as a dict ({} when absent)."""
    return tomllib.loads(path.read_text()) if path.exists() else {}


def lqr_weights(system: dict) -> str:
    """The diagonal of the run's LQR Q (system.toml) where it is not the system's default
    (SYSTEMS.md: 10 per angle, 1 for x and every velocity), else ''."""
    q = [float(x) for x in system.get("lqr", {}).get("q", [])]
    if not q:
        return ""
    n = len(q) // 2
    if system.get("family") == "cart":
        default = [1.0] + [10.0] * (n - 1) + [1.0] * n
    else:
        default = [10.0] * n + [1.0] * n
    return "" if q == default else ", ".join(f"{x:g}" for x in q)


def run_label(config: dict) -> str:
    """What of the run's `[ssac_chain]` (config.toml) sets it apart from the default: masses
    randomised in training, the policy selection ("every E from F, N episodes"), rollout
    labels for the gate, the SAC's hidden layers, discount and gradient steps."""
    chain = config.get("ssac_chain", {})
    label = ""
    w = float(chain.get("randomize_masses", 0.0))
    if w:
        label += f", masses ±{100 * w:g}% in training"
    sel = chain.get("select", {})
    if float(sel.get("every", 0)):
        masses = float(sel.get("randomize_masses", 0.0))
        perturbed = f", masses ±{100 * masses:g}%" if masses > 0 else ""
        label += (f", policy selection (every {float(sel['every']):g} steps from {sel.get('from')},"
                  f" {sel.get('episodes')} episodes{perturbed})")
    n = int(chain.get("gate", {}).get("rollout_labels", 0))
    if n:
        label += f", {n:,} rollout labels per gate update"
    sac = chain.get("sac", {})
    hidden = sac.get("hidden", [32, 32, 32])
    if hidden != [32, 32, 32]:
        label += ", networks " + "x".join(str(h) for h in hidden)
    if float(sac.get("gamma", 0.95)) != 0.95:
        label += f", gamma {float(sac['gamma']):g} per 0.2 s"
    if int(sac.get("gradient_steps", 4)) != 4:
        label += f", {int(sac['gradient_steps'])} gradient steps per {int(sac.get('train_freq', 500))} env steps"
    return label


def main(runs: Path, results: Path) -> None:
    for system in sorted(p for p in runs.iterdir() if p.is_dir()):
        groups = {}
        for run in sorted(p for p in system.iterdir() if (p / "eval.json").exists()):
            out = results / system.name / run.name
            out.mkdir(parents=True, exist_ok=True)
            for f in KEEP:
                if (run / f).exists():
                    shutil.copy2(run / f, out / f)
            e = json.loads((run / "eval.json").read_text())
            # Runs of one algorithm with different budgets, LQR weights or seed sets (held-out
            # 1-4, validation 100-103) are separate rows.
            key = e.get("algo", e.get("policy"))
            if "env_steps" in e:
                key = f"{key} ({e['env_steps']:,} steps)"
            q = lqr_weights(load_toml(run / "system.toml"))
            if q:
                key = f"{key}, LQR Q = diag({q})"
            key += run_label(load_toml(run / "config.toml"))
            if e.get("seed", 0) >= 100:
                key = f"{key}, validation seeds"
            groups.setdefault(key, []).append(e)
        if not groups:
            continue
        lines = [f"# {system.name}", "",
                 "T(s): " + next(iter(groups.values()))[0]["criterion"]["description"] + ".", "",
                 "| controller | seeds | " + " | ".join(n for _, n in METRICS) +
                 " | swing-up time (mean / max) | return | env steps | wall time per seed |",
                 "|---|---|" + "---|" * len(METRICS) + "---|---|---|---|"]
        for algo, evals in groups.items():
            seeds = ",".join(str(e["seed"]) for e in evals if "seed" in e) or "-"
            cells = [pct([e[k] for e in evals]) for k, _ in METRICS]
            ret = statistics.mean(e["mean_return"] for e in evals)
            steps = evals[0].get("env_steps", "-")
            wall = [e["wall_time_s"] for e in evals if "wall_time_s" in e]
            wall_s = f"{statistics.median(wall):.0f} s (median)" if wall else "-"
            means = [e["mean_swingup_time_s"] for e in evals
                     if e.get("mean_swingup_time_s") is not None]
            maxes = [e["max_swingup_time_s"] for e in evals
                     if e.get("max_swingup_time_s") is not None]
            swing = f"{statistics.mean(means):.2f} / {max(maxes):.2f} s" if means else "-"
            lines.append(f"| {algo} | {seeds} | " + " | ".join(cells) +
                         f" | {swing} | {ret:.1f} | {steps} | {wall_s} |")
        (results / system.name).mkdir(parents=True, exist_ok=True)
        (results / system.name / "table.md").write_text("\n".join(lines) + "\n")
        print("\n".join(lines) + "\n")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]))
