#!/usr/bin/env python3
"""Summarises results/realaigym/: for every (robot, algorithm, switch) the mean ± std and the
worst seed of the performance v2 (one run), robustness v2 and global-policy scores (each the
mean over the protocol's own seeds, `--seeds 3`) over the training seeds found (directories
SYSTEM-ALGO[-rmNN|-sel][-lqrrN][-costTAG][-holdNN][-obs][-hlNN][-pert|-pertg|-pertv05][-wide|-widevNN][-mrandNN][-modelrandNN][-selvNN][-selnom|-selcost|-selcostdense][-stepsNm][-gammaNN][-epNN][-fastPPvWW][-gsub][-hNN][-gsNN]-seedK
[-roa|-g2ms][-vel]-PROTOCOL; -vel: scored with --velocity positions). Prints a Markdown table.
Usage: collect_realaigym.py RESULTS_DIR"""

import json
import tomllib
import re
import statistics
import sys
from pathlib import Path

PAT = re.compile(r"^(acrobot|pendubot)-(ssac|sac-paper)(-rm\d+|-sel)?(-lqrr\d+)?(-cost[a-z0-9]*)?(-hold\d+)?(-obs)?(-hl\d+)?(-pert|-pertg|-pertv05)?(-wide|-widev\d+)?(-mrand\d+)?(-modelrand\d+)?(-selv\d+)?(-selnom|-selcost|-selcostdense)?(-steps\d+m)?(-gamma\d+)?(-ep\d+)?(-fast\d+v\d+)?(-gsub)?(-h\d+)?(-gs\d+)?(-session\d+)?-seed(\d+)"
                 r"(-roa|-g2ms)?(-vel)?(-bl\d+)?-(performance|robustness|global)$")
FILES = {"performance": "performance.json", "robustness": "robustness.json", "global": "global.json"}
CATS = ["model", "velocity_noise", "torque_noise", "torque_step_response", "time_delay", "perturbation"]


def stat(xs):
    if not xs:
        return "-"
    if len(xs) == 1:
        return f"{xs[0]:.3f}"
    return f"{statistics.mean(xs):.3f} ± {statistics.pstdev(xs):.3f} (worst {min(xs):.3f})"


def main(root: Path) -> None:
    rows = {}
    for d in sorted(root.iterdir()):
        m = PAT.match(d.name)
        if not m:
            continue
        (robot, algo, rm, lqr_r, cost, hold, obs, hl, pert, wide, mrand, modelrand, selv, selrank, steps, gamma, ep, fast, gsub,
         hidden, gsteps, session, seed, roa, vel, bumpless, protocol) = m.groups()
        if not (d / FILES[protocol]).exists():
            continue
        v = json.loads((d / FILES[protocol]).read_text())
        # -rmNN: trained with ssac_chain.randomize_masses = 0.NN.
        # -sel: nominal training, the policy selection with masses ±20% (configs/chain-select.toml,
        # ssac_chain.select.every = 50000, randomize_masses = 0.2).
        if rm == "-sel":
            training = "nominal, policy selection with masses ±20%"
        elif rm:
            training = f"masses ±{100 * float(rm[3] + '.' + rm[4:]):.0f}% in training"
        else:
            training = "nominal"
        # -lqrrN: the LQR designed with R = N (env.lqr = {r = N}) instead of 1.
        if lqr_r:
            training += f", LQR R = {lqr_r[5:]}"
        # -costTAG: costs in the training reward, labelled from the run's own config
        # (run_config.toml, written next to the scores since 2026-12-20) where it is there;
        # otherwise -cost is {torque = 0.1, rate = 0.2, velocity = 0.001} and -costramp the same
        # with ramp = [0.3, 0.6].
        if cost:
            run_config = d / "run_config.toml"
            if run_config.exists():
                c = tomllib.loads(run_config.read_text()).get("ssac_chain", {}).get("cost", {})
                w = (c.get("torque", 0.0), c.get("rate", 0.0), c.get("velocity", 0.0))
                ramp, success = c.get("ramp", []), c.get("success", [])
            else:
                w, ramp = (0.1, 0.2, 0.001), ([0.3, 0.6] if cost == "-costramp" else [])
                success = []
            training += f", reward costs (torque {w[0]:g}, rate {w[1]:g}, velocity {w[2]:g}"
            if ramp:
                training += f", ramped over {100 * ramp[0]:g}-{100 * ramp[1]:g}%"
            if success:
                training += f", scaled by recent success from {success[0]:g} to {success[1]:g}"
            training += ")"
        # -holdNN: env.hold_lowpass = 0.NN s.
        if hold:
            training += f", held torque low-pass 0.{hold[5:]} s"
        # -obs: the swing-up observes the torque the low-pass applies (ssac_chain.observe_input).
        if obs:
            training += " seen by the swing-up"
        # -hlNN: the swing-up's input range env.hold_limit = N.N N m (the LQR keeps 6 N m),
        # checked against the run's run_system.toml.
        if hl:
            limit = int(hl[3:]) / 10
            spec = tomllib.loads((d / "run_system.toml").read_text())
            if spec.get("hold_limit") != limit:
                sys.exit(f"{d}: named {hl}, but its run_system.toml has hold_limit = "
                         f"{spec.get('hold_limit')}")
            training += f", the swing-up's torque within ±{limit:g} N m"
        # -pert: ssac_chain.perturb with delay = 0.04, velocity_noise = 0.02, draw = "uniform",
        # gate = false (nominal gate labels); -pertg: the same with gate = true.
        # -pertv05: as -pert with velocity_noise = 0.05.
        if pert == "-pertv05":
            training += ", delay U(0, 40 ms) + velocity noise U(0, 0.05 rad/s) in training"
        elif pert:
            training += ", delay U(0, 40 ms) + velocity noise U(0, 0.02 rad/s) in training"
        # -wide: env.reset = {kind = "wide"} (every angle uniform on the circle, at rest).
        # -widevNN: the same with every angular rate U(-NN, NN) rad/s (env.reset.velocity).
        if wide == "-wide":
            training += ", wide reset in training"
        elif wide:
            training += f", wide reset with rates U(±{int(wide[6:])} rad/s) in training"
        # -mrandNN: with ssac_chain.randomize_masses = 0.NN as well.
        if mrand:
            training += f", masses ±{int(mrand[6:])}% in training"
        # -modelrandNN: ssac_chain.randomize_model (and randomize_masses), read from the run's
        # run_config.toml.
        if modelrand:
            c = tomllib.loads((d / "run_config.toml").read_text())["ssac_chain"]
            r = c["randomize_model"]
            training += (f", masses ±{100 * c['randomize_masses']:g}%, centres of mass "
                         f"±{100 * r['lc']:g}%, inertias ±{100 * r['inertia']:g}%, damping + "
                         f"U({r['damping'][0]:g}, {r['damping'][1]:g}) N m s in training")
        # -selvNN: the policy selection's episodes from the wide reset with rates U(-NN, NN)
        # rad/s (ssac_chain.select.reset) instead of the training reset.
        if selv:
            training += f", the selection from rates U(±{int(selv[5:])} rad/s)"
        # -selnom / -selcost / -selcostdense: the policy selection's episodes on the nominal plant
        # (ssac_chain.select.perturbed = 0), ties within select.tolerance to the higher return,
        # -selcost* net of the reward costs (select.cost), -selcostdense with more candidates;
        # described from, and checked against, run_config.toml.
        if selrank:
            sel = tomllib.loads((d / "run_config.toml").read_text())["ssac_chain"]["select"]
            if sel["perturbed"] != 0.0 or sel.get("cost", False) != selrank.startswith("-selcost"):
                sys.exit(f"{d}: named {selrank}, but its run_config.toml has select = {sel}")
            training += (f", instead every selection episode on the nominal plant, ties within "
                         f"{100 * sel['tolerance']:g}% to the higher return")
            if sel.get("cost", False):
                training += " net of the reward costs"
            if selrank == "-selcostdense":
                training += (f", a candidate every {sel['every']:g} steps from "
                             f"{100 * sel['from']:g}% of the run, {sel['episodes']} episodes")
        # -stepsNm: N million training steps instead of 3 million.
        if steps:
            training += f", {int(steps[6:-1])}e6 steps"
        # -gammaNN: the SAC's discount 0.NN per 0.2 s (ssac_chain.sac.gamma) instead of 0.95.
        if gamma:
            training += f", discount 0.{gamma[6:]} per 0.2 s"
        # -epNN: training episodes of NN agent steps (env.episode_steps) instead of 200 (10 s).
        if ep:
            training += f", training episodes of {int(ep[3:])} steps ({int(ep[3:]) * 0.05:g} s)"
        # -fastPPvWW: PP% of the resets with rates U(-WW, WW) rad/s instead (env.reset.fast_fraction,
        # fast_velocity).
        if fast:
            pp, ww = fast[5:].split("v")
            training += f", {int(pp)}% of the resets with rates U(±{int(ww)} rad/s)"
        # -gsub: the hand-over checked at every substep in training (ssac_chain.gate_every_substep).
        if gsub:
            training += ", hand-over checked every 2 ms in training"
        # -hNN: the swing-up's actor and critics with three hidden layers of NN instead of 32.
        if hidden:
            training += f", swing-up networks {int(hidden[2:])} × 3"
        # -gsNN: NN gradient steps per update instead of 4 (ssac_chain.sac.gradient_steps).
        if gsteps:
            training += f", {int(gsteps[3:])} gradient steps per update"
        if pert == "-pertg":
            training += ", gate labels under it too"
        # -sessionNN: the recipe trained again in session NN (another binary and machine than
        # the rows without the tag; docs/reproducibility.md).
        if session:
            training += f" (session {session[8:]} runs)"
        switch = {"-roa": "roa", "-g2ms": "gate-2ms"}.get(roa or "", "gate")
        # -blNN: scored with --bumpless 0.NN (the hand-over to the LQR blended over 0.NN s).
        if bumpless:
            switch += f", bumpless hand-over 0.{bumpless[3:]} s"
        # -vel: the protocols run with --velocity positions (velocities differentiated from the
        # measured positions inside the controller); checked against the scores' config.json.
        if vel and json.loads((d / "config.json").read_text()).get("velocity") != "positions":
            sys.exit(f"{d}: named -vel, but its config.json has no velocity = positions")
        r = rows.setdefault((robot, algo, training, switch, bool(vel)), {})
        # With --seeds N the protocols' score is the first seed's; score_mean the mean.
        r.setdefault(protocol, []).append(v.get("score_mean", v["score"]))
        if protocol == "robustness":
            cats = v.get("mean", v["categories"])
            for c in CATS:
                r.setdefault(c, []).append(cats[c])
        r.setdefault("seeds", set()).add(int(seed))
    print("| robot | swing-up | training plant | switch | seeds | performance v2 | robustness v2 | "
          "global | robustness categories (mean %: " + " / ".join(CATS) + ") |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (robot, algo, training, switch, vel), r in sorted(rows.items()):
        cats = " / ".join(f"{100 * statistics.mean(r[c]):.0f}" for c in CATS if c in r)
        who = "SSAC" if algo == "ssac" else "SAC alone"
        base, _, extra = switch.partition(", ")
        how = {"gate": "learned gate + hysteresis (every 50 ms)",
               "gate-2ms": "learned gate + hysteresis every 2 ms",
               "roa": "x'Px < 1.5 rho, never back"}[base]
        if extra:
            how += f", {extra}"
        if vel:
            how += ", velocities from positions"
        print(f"| {robot} | {who} | {training} | {how} | {','.join(map(str, sorted(r['seeds'])))} | "
              f"{stat(r.get('performance', []))} | {stat(r.get('robustness', []))} | "
              f"{stat(r.get('global', []))} | {cats} |")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(Path(sys.argv[1]))
