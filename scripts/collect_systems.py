#!/usr/bin/env python3
"""Collects chain-system runs (`ssac train --env NAME --out RUNS/NAME/ALGO-seedK`, and
`ssac eval --env NAME --controller lqr --out RUNS/NAME/lqr`) into results/systems/NAME/: the
small files of every run (no checkpoints) and table.md (mean ± std and worst seed per
algorithm). Usage: collect_systems.py RUNS_DIR RESULTS_DIR"""

import json
import re
import shutil
import statistics
import sys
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


def lqr_weights(system_toml: Path) -> str:
    """The diagonal of the run's LQR Q where it is not the system's default (SYSTEMS.md: 10
    per angle, 1 for x and every velocity), else ''."""
    if not system_toml.exists():
        return ""
    text = system_toml.read_text()
    m = re.search(r"\[lqr\][^\[]*?q = \[([^\]]*)\]", text, re.S)
    if not m:
        return ""
    q = [float(x) for x in m.group(1).split(",") if x.strip()]
    family = re.search(r'family = "(\w+)"', text)
    n = len(q) // 2
    if family and family.group(1) == "cart":
        default = [1.0] + [10.0] * (n - 1) + [1.0] * n
    else:
        default = [10.0] * n + [1.0] * n
    return "" if q == default else ", ".join(f"{x:g}" for x in q)


def randomized_masses(config_toml: Path) -> float:
    """`[ssac_chain] randomize_masses` of the run (0 when absent)."""
    if not config_toml.exists():
        return 0.0
    m = re.search(r"\[ssac_chain\][^\[]*?randomize_masses = ([0-9.eE+-]+)", config_toml.read_text(),
                  re.S)
    return float(m.group(1)) if m else 0.0


def selection(config_toml: Path) -> str:
    """`[ssac_chain.select]` of the run as "every E from F, N episodes" ('' when off)."""
    if not config_toml.exists():
        return ""
    m = re.search(r"\[ssac_chain\.select\]([^\[]*)", config_toml.read_text(), re.S)
    if not m:
        return ""
    keys = dict(re.findall(r"^(\w+) = (\S+)", m.group(1), re.M))
    every = float(keys.get("every", "0"))
    if every == 0:
        return ""
    masses = float(keys.get("randomize_masses", "0"))
    perturbed = f", masses ±{100 * masses:g}%" if masses > 0 else ""
    return f"every {every:g} steps from {keys.get('from')}, {keys.get('episodes')} episodes{perturbed}"


def rollout_labels(config_toml: Path) -> int:
    """`ssac_chain.gate.rollout_labels` of the run (0 when absent)."""
    if not config_toml.exists():
        return 0
    section = re.search(r"^\[ssac_chain\.gate\]\n(.*?)(?=^\[|\Z)", config_toml.read_text(),
                        re.S | re.M)
    m = section and re.search(r"^rollout_labels = (\d+)", section.group(1), re.M)
    return int(m.group(1)) if m else 0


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
            q = lqr_weights(run / "system.toml")
            if q:
                key = f"{key}, LQR Q = diag({q})"
            w = randomized_masses(run / "config.toml")
            if w:
                key = f"{key}, masses ±{100 * w:g}% in training"
            sel = selection(run / "config.toml")
            if sel:
                key = f"{key}, policy selection ({sel})"
            n = rollout_labels(run / "config.toml")
            if n:
                key = f"{key}, {n:,} rollout labels per gate update"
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
