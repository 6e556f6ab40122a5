#!/usr/bin/env python3
"""A short fuzzer of the `ssac` command line: random, mostly malformed command lines through
the real binary, counting panics (exit 101 or "panicked" on stderr), aborts (killed by a
signal), hangs (over --timeout seconds) and errors that say nothing.

    python3 scripts/fuzz_cli.py --cases 2000 --seed 1 [--bin target/release/ssac] [--jobs 2]

Every draw comes from a seeded `random.Random`, so a failing case is reproduced by its seed and
index (printed with the command line). Values are chosen to be invalid or cheap: a valid but
expensive command (a full training run) is not a bug, so sizes that would be accepted are kept
small. Exits 1 if any case failed. The pytest suite runs a few hundred cases
(python/tests/test_cli_fuzz.py); docs/faults.md reports the counts of a long run.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Values that break parsers and range checks; none of them is a valid *large* size.
NUMBERS = ["0", "-1", "1", "2", "7", "-0", "1e308", "-1e308", "1e20", "18446744073709551616",
           "nan", "NaN", "inf", "-inf", "0.5", "1e-300", "3.0e", "0x10", "", " ", "1,2",
           "abc", "∞", "9" * 40, "-9223372036854775809", "1_000", "+5", "1e6"]
STRINGS = ["", " ", "x", "acrobot", "pendulum", "cartpole", "double-cartpole", "nosuch",
           "../", "/", "/dev/null", "a" * 5000, "ssac", "sac", "td3", "ppo", "lqr", "energy",
           "zero", "c", "onnx", "f64", "--help", "-", "=", "é", "{}", "[]"]
INITS = ["0,0,0,0", "-1.57,0,0,0", "1e308,0,0,0", "0,0,1e6,0", "nan,0,0,0", "1,2", "1,2,3,4,5",
         ",,,", "a,b,c,d", "0,3.14,0,0", "0,0,0,0,0,0", "", "1e3,0,0,0", "-1001,0,0,0",
         "0,0,0,inf", "0;0;0;0"]
KEYS = ["env.m1", "env.m2", "env.dt", "env.substeps", "env.episode_steps", "env.max_torque",
        "env.reset_center", "env.reset_spread", "env.integrator", "env.u_max", "env.x_max",
        "criterion.threshold", "criterion.lookback", "criterion.norm", "eval.episodes",
        "eval.map_points", "eval.seed", "eval.trajectory_init", "lqr.r", "lqr.q",
        "sac.hidden", "sac.lr", "sac.gamma", "sac.batch_size", "sac.buffer_size", "sac.tau",
        "td3.policy_delay", "ppo.n_envs", "ppo.n_steps", "ppo.clip_range", "trpo.cg_iters",
        "ssac.hysteresis_on", "ssac.hysteresis_off", "ssac.deploy_hysteresis", "ssac.gate.hidden",
        "ssac.gate.batch_size", "ssac.needle_lookup_prob", "energy.k_e", "nosuch.key", "env",
        "", "=", "env.", ".m1", "sac.hidden.0"]
SET_VALUES = ["nan", "inf", "-1", "0", "1e308", "1e20", "x", "\"x\"", "[]", "[1,2]",
              "[0,0,0]", "[nan,0,0,0]", "true", "{}", "", "[100000,100000]", "0.5", "2",
              "[64,64]", "\"rk4\"", "\"l1\"", "1e-300", "[[1]]"]

# Per subcommand: its flags and how to draw a value (None: a flag without a value).
FLAG_VALUES = {
    "--init": lambda r, t: "--init=" + r.choice(INITS),
    "--controller": lambda r, t: r.choice(["lqr", "energy", "zero", "x", ""]),
    "--steps": lambda r, t: r.choice(["0", "1", "3", "-1", "1e20", "1e99", "x", "", "2.5"]),
    "--env": lambda r, t: r.choice(STRINGS + [str(t["system"]), str(t["garbage"])]),
    "--run": lambda r, t: r.choice(t["dirs"]),
    "--out": lambda r, t: r.choice(t["outs"]),
    "--torques": lambda r, t: r.choice(t["files"]),
    "--size": lambda r, t: r.choice(["0", "15", "16", "32", "100000", "-3", "x"]),
    "--speed": lambda r, t: r.choice(["0", "-1", "nan", "inf", "0.5", "1e308", "x"]),
    "--format": lambda r, t: r.choice(["c", "onnx", "x", ""]),
    "--precision": lambda r, t: r.choice(["f32", "f64", "f16", ""]),
    "--algo": lambda r, t: r.choice(["ssac", "sac", "td3", "ppo", "a2c", "trpo", "x", ""]),
    "--seed": lambda r, t: r.choice(NUMBERS),
    "--resume": lambda r, t: r.choice(t["dirs"]),
    "--checkpoint-every": lambda r, t: r.choice(["0", "-1", "1", "1e30", "x"]),
    "--seeds": lambda r, t: r.choice(["", "0", "0..0", "3..1", "0..1e20", "a", "0,1", "-1", "101",
                                      "1"]),
    "--algos": lambda r, t: r.choice(["", "nosuch", "ssac,,sac", ",", "x"]),
    "--jobs": lambda r, t: r.choice(["0", "-1", "1e20", "x", ""]),
    "--shard": lambda r, t: r.choice(["0/0", "1/0", "3/2", "x", "1", "/", "0/1e30"]),
    "--collect": lambda r, t: r.choice(t["dirs"]),
    "--samples": lambda r, t: r.choice(["0", "1", "2", "-1", "1e20", "x"]),
    "--refine": lambda r, t: r.choice(["0", "1", "2", "-1", "x"]),
    "--trajectory": lambda r, t: r.choice(t["files"]),
    "--system": lambda r, t: r.choice(["acrobot", "pendubot", "x", ""]),
    "--energy-config": lambda r, t: r.choice(t["files"]),
    "--families": lambda r, t: r.choice(["", "delay", "model", "wind", "model:x", ",", "pulse,,"]),
    "--no-maps": None,
    "--compare": lambda r, t: r.choice(t["dirs"]),
    "--json": None, "--jsonl": None, "--progress-json": None, "--tensorboard": None,
    "--quick": None, "--from-config": None,
}
COMMANDS = {
    "lqr": ["--json", "--env"],
    "simulate": ["--init", "--controller", "--torques", "--run", "--steps", "--json", "--env"],
    "balance-map": ["--controller", "--run", "--out", "--env"],
    "trajectory": ["--controller", "--run", "--out"],
    "tune-energy": ["--seed", "--samples", "--refine", "--out", "--from-config"],
    "animate": ["--controller", "--run", "--env", "--init", "--steps", "--size", "--speed",
                "--out"],
    "export": ["--run", "--format", "--precision", "--out"],
    "train": ["--algo", "--env", "--seed", "--steps", "--out", "--resume",
              "--checkpoint-every", "--jsonl", "--progress-json", "--tensorboard"],
    "reproduce": ["--seeds", "--steps", "--algos", "--env", "--jobs", "--shard", "--collect",
                  "--out", "--quick", "--progress-json"],
    "eval": ["--controller", "--out", "--env"],
    "robustness": ["--controller", "--run", "--env", "--families", "--seeds", "--no-maps",
                   "--compare", "--out"],
    "realaigym score": ["--trajectory", "--system", "--json"],
    "realaigym performance": ["--controller", "--run", "--system", "--out", "--energy-config",
                              "--json"],
}
# Flags that must always be present with a cheap or invalid value, so that no valid draw
# starts a long job.
ALWAYS = {
    "train": {"--steps": ["0", "-1", "1e20", "x", "3", "1e99"]},
    "reproduce": {"--steps": ["0", "-1", "1e20", "x"]},
    "tune-energy": {"--samples": ["0", "1", "-1", "x"], "--refine": ["0", "1", "x"]},
    "animate": {"--steps": ["1", "2", "0", "x", "1e20"]},
    "simulate": {"--steps": ["1", "3", "0", "x", "1e20"]},
}


def fixtures(tmp: Path, binary: str) -> dict:
    """Files and directories the flags point at: missing, garbage, a directory, an empty
    file, a config with junk, a torque file of the wrong type."""
    files = {
        "garbage": tmp / "garbage.bin",
        "empty": tmp / "empty.json",
        "torques_bad": tmp / "torques_bad.json",
        "torques_ok": tmp / "torques_ok.json",
        "config_bad": tmp / "config_bad.toml",
        "system_bad": tmp / "system_bad.toml",
        "csv_bad": tmp / "bad.csv",
    }
    files["garbage"].write_bytes(bytes(range(256)) * 4)
    files["empty"].write_text("")
    files["torques_bad"].write_text('[1, "x", null, 1e400]')
    files["torques_ok"].write_text("[1.0, -2.0, 3.0]")
    files["config_bad"].write_text("[env]\nm1 = \"heavy\"\n[[sac]]\n")
    files["system_bad"].write_text('name = "s"\nfamily = "cart"\nm = [1e308]\n')
    files["csv_bad"].write_text("time,pos_meas1\n0,nan\n1,\n")
    fake_run = tmp / "fake_run"
    fake_run.mkdir()
    (fake_run / "run.json").write_text('{"algo": "sac", "env": "acrobot", "seed": -1}')
    (fake_run / "checkpoint.safetensors").write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{}")
    run = tmp / "run"
    subprocess.run([binary, "--set", "sac.learning_starts=100", "train", "--algo", "sac",
                    "--steps", "300", "--out", str(run)], check=True, capture_output=True)
    return {
        "tmp": str(tmp),
        "run": str(run),
        "files": [str(p) for p in files.values()] + [str(tmp / "missing.json"), str(tmp)],
        "dirs": [str(tmp / "missing_dir"), str(fake_run), str(files["garbage"]), str(tmp),
                 str(run)],
        "outs": [str(tmp / "out" / "x"), str(files["garbage"]), "/proc/nonexistent/x",
                 str(fake_run)],
        "system": files["system_bad"],
        "garbage": files["garbage"],
    }


# A cheap valid command line per subcommand; a case starts from one and breaks it.
TEMPLATES = {
    "lqr": [],
    "simulate": ["--init=-1.57,0,0,0", "--controller", "energy", "--steps", "3"],
    "balance-map": ["--controller", "lqr", "--out", "{out}"],
    "trajectory": ["--controller", "energy", "--out", "{out}"],
    "tune-energy": ["--samples", "2", "--refine", "2"],
    "animate": ["--controller", "zero", "--steps", "2", "--size", "32", "--out", "{out}/a.gif"],
    "export": ["--run", "{run}", "--out", "{out}"],
    "train": ["--algo", "sac", "--steps", "300", "--set", "sac.learning_starts=100", "--out",
              "{out}"],
    "reproduce": ["--steps", "0", "--out", "{out}"],
    "eval": ["--controller", "lqr", "--out", "{out}"],
    "robustness": ["--controller", "lqr", "--families", "delay", "--no-maps", "--out", "{out}"],
    "realaigym score": ["--trajectory", "{file}"],
    "realaigym performance": ["--controller", "energy", "--out", "{out}"],
}


def draw(r: random.Random, t: dict, index: int) -> list[str]:
    """One command line: a valid template, broken in one to three places (a flag's value
    replaced, a flag dropped or added, a `--set`, `--config` or `--preset` added), or, one
    time in five, a free combination of the subcommand's flags."""
    name = r.choice(sorted(COMMANDS))
    out = f"{t['tmp']}/out/{index}"
    subs = {"{out}": out, "{run}": t["run"], "{file}": r.choice(t["files"])}
    free = r.random() < 0.2
    body = [] if free else [subs.get(a, a.replace("{out}", out)) for a in TEMPLATES[name]]
    if free:
        flags = COMMANDS[name]
        for flag in r.sample(flags, k=r.randint(0, len(flags))):
            body += flag_args(r, t, flag)
    for _ in range(0 if free else r.randint(1, 3)):
        kind = r.random()
        flag_positions = [k for k, a in enumerate(body) if a.startswith("--")]
        extra = r.choice(COMMANDS[name])
        present = [k for k in flag_positions if body[k].split("=")[0] == extra]
        if kind >= 0.6 and present:
            kind, flag_positions = 0.0, present  # adding a flag that is there: replace it
        if kind < 0.5 and flag_positions:
            k = r.choice(flag_positions)
            flag = body[k].split("=")[0]
            has_value = k + 1 < len(body) and not body[k + 1].startswith("--")
            new = flag_args(r, t, flag) if flag in FLAG_VALUES else [flag]
            body[k : k + (2 if has_value and "=" not in body[k] else 1)] = new
        elif kind < 0.6 and flag_positions and r.random() < 0.5:
            k = r.choice(flag_positions)
            has_value = k + 1 < len(body) and not body[k + 1].startswith("--")
            del body[k : k + (2 if has_value and "=" not in body[k] else 1)]
        elif kind >= 0.6:
            body += flag_args(r, t, extra)
    always = ALWAYS.get(name, {})
    for flag, values in always.items():
        if flag not in body and not any(a.startswith(flag + "=") for a in body):
            if name not in ("simulate", "animate") or free:
                body += [flag, r.choice(values)]
    if name in ("train", "reproduce"):
        body = cheap(body)
    args: list[str] = []
    for _ in range(r.choice([0, 0, 1, 2])):
        args += ["--set", f"{r.choice(KEYS)}={r.choice(SET_VALUES)}"]
    if r.random() < 0.1:
        args += ["--config", r.choice(t["files"])]
    if r.random() < 0.1:
        args += ["--preset", r.choice(["paper", "authors", "sb2-std", "nosuch", ""])]
    args += name.split() + body
    if r.random() < 0.05:
        args.append(r.choice(STRINGS))  # a stray positional
    return args


def flag_args(r: random.Random, t: dict, flag: str) -> list[str]:
    value = FLAG_VALUES[flag]
    if value is None:
        return [flag]
    v = value(r, t)
    return [v] if v.startswith(flag + "=") else [flag, v]


def cheap(body: list[str]) -> list[str]:
    """A training command with a valid step count above a few hundred is capped: a valid
    expensive run is not a bug (and --resume of the fixture run finishes at once)."""
    out = list(body)
    for k, a in enumerate(out[:-1]):
        if a == "--steps":
            try:
                if 300 < float(out[k + 1]) <= 1e10:
                    out[k + 1] = "300"
            except ValueError:
                pass
    return out


def run_case(binary: str, args: list[str], timeout: float, cwd: str) -> tuple[str, str]:
    """`(outcome, detail)`: ok, panic, abort, hang or silent."""
    try:
        p = subprocess.run([binary, *args], capture_output=True, timeout=timeout, cwd=cwd,
                           stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return "hang", f"over {timeout} s"
    err = p.stderr.decode("utf-8", "replace")
    if p.returncode == 101 or "panicked" in err:
        return "panic", err[-2000:]
    if p.returncode < 0:
        return "abort", f"signal {-p.returncode}: {err[-2000:]}"
    if p.returncode not in (0, 1, 2, 130, 143):
        return "abort", f"exit {p.returncode}: {err[-2000:]}"
    if p.returncode != 0 and not err.strip():
        return "silent", f"exit {p.returncode} with nothing on stderr"
    return "ok", ""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=500)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--bin", default=os.environ.get("SSAC_BIN", str(ROOT / "target/release/ssac")))
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="print the counts as JSON")
    a = ap.parse_args(argv)
    if not Path(a.bin).exists():
        print(f"{a.bin} does not exist: run `cargo build --release` first", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        t = fixtures(Path(tmp), a.bin)
        r = random.Random(a.seed)
        cases = [draw(r, t, i) for i in range(a.cases)]
        with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as pool:
            results = list(pool.map(lambda c: run_case(a.bin, c, a.timeout, tmp), cases))
    counts: dict[str, int] = {}
    failures = []
    for i, (args, (outcome, detail)) in enumerate(zip(cases, results)):
        counts[outcome] = counts.get(outcome, 0) + 1
        if outcome != "ok":
            failures.append({"case": i, "args": args, "outcome": outcome, "detail": detail})
    summary = {"cases": a.cases, "seed": a.seed, "counts": counts, "failures": failures[:20]}
    if a.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"{a.cases} cases (seed {a.seed}): " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
        for f in failures[:20]:
            print(f"case {f['case']} {f['outcome']}: ssac {' '.join(f['args'])}\n  {f['detail']}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
