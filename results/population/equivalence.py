"""results/population/equivalence.py: the study of PLAN.md, populations against lone runs.

    python results/population/equivalence.py run alone      # 32 lone runs (resumable)
    python results/population/equivalence.py run together   # the same seeds, 4 populations
    python results/population/equivalence.py report         # README.md and runs.csv here

The runs go to runs/population/{alone,together}/ (ignored by git); the report compares them pair
by pair (E1: the same bytes and tensors) and tests the paired differences (E2: a two-one-sided
t test per variant), as the plan says. run trains one command at a time: start the two sides in
two processes to use two cores.
"""

import csv
import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
KIT = HERE.parent.parent
sys.path.insert(0, str(KIT))

from experiments import heldout_optima, heldout_success, load_grid  # noqa: E402
from experiments.general import heldout_ratio  # noqa: E402

RUNS = KIT / "runs" / "population"
VARIANTS, SEEDS, SIDES = ("IPPO", "PPO"), list(range(16)), ("alone", "together")
FLAGS = (
    "--maps fresh --steps 200000 --eval-every 100000 --heldout-maps 200 --heldout validation "
    "--planner-resolution 0 --no-progress"
).split()
SAME_BYTES = ("curve.csv", "evals.csv", "heldout.json")
MARGIN = dict(success=3.0, ratio=0.10)  # E2's margins: points of success; energy / optimum
T_95_15 = 1.7531  # the t distribution's 95 % quantile, 15 degrees of freedom (a 90 % interval)


def commands(side):
    """The train commands of a side's runs not finished yet: each seed alone, or two
    populations of eight (the rest of a population cut off midway)."""
    groups = [[s] for s in SEEDS] if side == "alone" else [SEEDS[:8], SEEDS[8:]]
    for v in VARIANTS:
        for group in groups:
            todo = [s for s in group if not (RUNS / side / f"{v}-s{s}" / "meta.json").is_file()]
            if todo:
                out = RUNS / side / f"{v}-s{{seed}}"
                seeds = ",".join(map(str, todo))
                train = [sys.executable, str(KIT / "ippo.py"), "train", "--variant", v, *FLAGS]
                yield v, seeds, train + ["--seeds", seeds, "--out", str(out)]


def run(side):
    for v, seeds, cmd in list(commands(side)):
        t0 = time.time()
        subprocess.run(cmd, check=True)
        print(f"{side}: {v} seeds {seeds}: {time.time() - t0:.0f} s", flush=True)


def tensors_equal(a, b):
    """Whether two model.pt files hold the same networks, tensor for tensor."""
    x, y = (torch.load(p, weights_only=False) for p in (a, b))
    return all(
        x[part].keys() == y[part].keys()
        and all(torch.equal(x[part][k], y[part][k]) for k in x[part])
        for part in ("actor", "critic")
    )


def tost(d, margin):
    """The 90 % t interval of the mean of the paired differences d, and whether it lies within
    +-margin (equivalence by two one-sided tests at 5 %)."""
    d = np.asarray(d, float)
    half = T_95_15 * d.std(ddof=1) / np.sqrt(len(d))
    lo, hi = d.mean() - half, d.mean() + half
    return lo, hi, bool(-margin < lo and hi < margin)


def report():
    recs = {side: {(r["variant"], r["seed"]): r for r in load_grid(RUNS / side)} for side in SIDES}
    pairs = [(v, s) for v in VARIANTS for s in SEEDS if all((v, s) in recs[x] for x in SIDES)]
    heldout_optima([r for side in SIDES for r in recs[side].values()], HERE)
    rows, differ = [], []
    for v, s in pairs:
        a, b = recs["alone"][v, s], recs["together"][v, s]
        same = [f for f in SAME_BYTES if (a["dir"] / f).read_bytes() == (b["dir"] / f).read_bytes()]
        nets = tensors_equal(a["dir"] / "model.pt", b["dir"] / "model.pt")
        differ += [(v, s, f) for f in SAME_BYTES if f not in same] + [(v, s, "model.pt")] * (
            not nets
        )
        digest = hashlib.sha256((a["dir"] / "heldout.json").read_bytes()).hexdigest()[:12]
        rows.append(
            [v, s]
            + [heldout_success(r) for r in (a, b)]
            + [heldout_ratio(r) for r in (a, b)]
            + [len(same) == len(SAME_BYTES) and nets, digest]
            + [r["meta"].get("population_wall_time_s", r["meta"]["wall_time_s"]) for r in (a, b)]
        )
    header = [
        "variant",
        "seed",
        "success % alone",
        "success % together",
        "energy / optimum alone",
        "energy / optimum together",
        "same numbers (E1)",
        "heldout.json sha256 (alone)",
        "training s alone",
        "training s together (the population's)",
    ]
    with open(HERE / "runs.csv", "w", newline="") as f:
        csv.writer(f).writerows([header] + rows)
    lines = [
        "# Populations and lone runs: the equivalence study",
        "",
        "The plan: [PLAN.md](PLAN.md). `python results/population/equivalence.py report` wrote"
        f" this from the records of {len(pairs)} of {len(VARIANTS) * len(SEEDS)} (variant, seed)"
        " pairs trained both ways; per run: [runs.csv](runs.csv).",
        "",
        "## E1: the same numbers",
        "",
        (
            f"**E1 holds: all {len(pairs)} pairs are the same**: `curve.csv`, `evals.csv` and "
            "`heldout.json` byte for byte, and every tensor of `model.pt`."
            if not differ and len(pairs) == len(VARIANTS) * len(SEEDS)
            else f"**E1 fails** or is incomplete: {len(differ)} files differ"
            + "".join(f"; {v} seed {s} {f}" for v, s, f in differ[:20])
        ),
        "",
        "## E2: paired differences, together − alone (90 % t interval, equivalent within ±)",
        "",
        "| variant | seeds | success % alone / together (mean) | interval, points | ±3 | "
        "energy / optimum alone / together | interval | ±0.10 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for v in VARIANTS:
        mine = [r for r in rows if r[0] == v]
        if len(mine) < 2:
            continue
        cols = np.array([r[2:6] for r in mine], float)
        s_lo, s_hi, s_ok = tost(cols[:, 1] - cols[:, 0], MARGIN["success"])
        ok = ~np.isnan(cols[:, 2:]).any(1)
        r_lo, r_hi, r_ok = tost(cols[ok, 3] - cols[ok, 2], MARGIN["ratio"])
        lines.append(
            f"| {v} | {len(mine)} | {cols[:, 0].mean():.2f} / {cols[:, 1].mean():.2f} | "
            f"[{s_lo:+.2f}, {s_hi:+.2f}] | {'yes' if s_ok else 'no'} | "
            f"{cols[ok, 2].mean():.4f} / {cols[ok, 3].mean():.4f} | [{r_lo:+.4f}, {r_hi:+.4f}] | "
            f"{'yes' if r_ok else 'no'} |"
        )
    lines += [
        "",
        "Where E1 holds every paired difference is exactly 0: the interval is [0, 0] and E2 holds"
        " at any margin, so it adds nothing to E1 (the plan says so before the runs).",
        "",
        "## Training time (exploratory)",
        "",
        "With the final evaluations and the two during training (200 maps each: about half of a"
        " run's time here) and other work on the machine (the first IPPO population beside two"
        " test processes), so these are no speed measurement; the bench is:"
        " [speed](../speed.md).",
        "",
        "| variant | alone: one run, s (median) | together: a population of 8, s (median) | "
        "throughput together / alone |",
        "|---|---|---|---|",
    ]
    for v in VARIANTS:
        mine = [r for r in rows if r[0] == v]
        if mine:
            alone, pop = np.median([r[8] for r in mine]), np.median([r[9] for r in mine])
            lines.append(f"| {v} | {alone:.0f} | {pop:.0f} | {8 * alone / pop:.2f} x |")
    machine = recs["alone"][pairs[0]]["meta"] if pairs else {}
    code = {json.dumps(r["meta"]["source_sha256"]) for x in SIDES for r in recs[x].values()}
    lines += [
        "",
        f"Machine: {machine.get('hostname')}, {machine.get('platform')}, CPU kernels "
        f"{machine.get('cpu_capability')}; commits "
        + ", ".join(sorted({r["meta"]["git_commit"] for x in SIDES for r in recs[x].values()}))
        + f" (`+dirty`: files other than the code changed); {len(code)} version(s) of the code"
        " (the records' sha256 of `ippo.py`, `env.py` and `planner.py`).",
        "",
    ]
    (HERE / "README.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    if sys.argv[1:2] == ["run"] and sys.argv[2:] in (["alone"], ["together"]):
        run(sys.argv[2])
    elif sys.argv[1:] == ["report"]:
        report()
    else:
        raise SystemExit(__doc__)
