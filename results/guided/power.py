"""The guided comparison's power calculation (results/guided/PLAN.md): how many seeds a side
give 80 % power for each hypothesis's smallest effect of interest, from the spreads of the
learning study's section-23 `residual` runs (results/study/runs/guided23-residual-*-e3-s0..2:
IPPO and PPO, development seeds 0-2, 100 validation maps of Env 3's class) used as a pilot. Only
their spreads enter: the effects and the baselines come from PLAN.md, never from the pilot.

    python results/guided/power.py [--sims 2000]

The model, the spread's upper confidence limit and the simulated permutation test are the
confirmatory study's (results/confirm/power.py, imported), with two primary hypotheses in place of
three (Bonferroni's alpha / 2). Writes power.csv beside this file."""

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "confirm"))
import power as confirm  # noqa: E402

confirm.FAMILY = 2  # two primary tests: the simulated test runs at alpha / 2
PILOT = HERE.parent / "study" / "runs"
# (hypothesis, endpoint, smallest effect of interest, baseline level), as PLAN.md states them
PRIMARY = [
    ("G1: IPPO's success differs from PPO's", "success", 0.02, 0.97),
    ("G2: IPPO's energy ratio differs from PPO's", "ratio", 0.03, 1.0),  # 3 % of the baseline
]


def pilot():
    """Per variant: its seeds' success (a share) and energy ratio, its maps per seed, and its mean
    per-episode spread of the ratio (over the successful episodes)."""
    out = {}
    for v in ("IPPO", "PPO"):
        runs = [
            json.loads((PILOT / f"guided23-residual-{v}-e3-s{s}" / "heldout.json").read_text())
            for s in range(3)
        ]
        ratios = [[e["energy_ratio"] for e in r["episodes"] if e["success"]] for r in runs]
        out[v] = dict(
            success=np.array([r["summary"]["success_rate"] for r in runs]),
            ratio=np.array([np.mean(q) for q in ratios]),
            maps=len(runs[0]["episodes"]),
            episode_sd=float(np.mean([np.std(q, ddof=1) for q in ratios])),
        )
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sims", type=int, default=2000, help="simulated studies per design")
    args = ap.parse_args()
    rng = np.random.default_rng(2028)
    cells, rows = pilot(), []
    for name, endpoint, sei, level in PRIMARY:
        est, upper, df = confirm.between_sd(cells, endpoint, rng)
        if (
            upper == 0.0
        ):  # the pilot's seeds vary no more than its evaluation: take the whole spread
            pooled = sum(np.var(c[endpoint], ddof=1) for c in cells.values()) / len(cells)
            upper = float(np.sqrt(pooled * df / np.quantile(rng.chisquare(df, 1_000_000), 0.2)))
        effect = sei * (level if endpoint == "ratio" else 1)
        episode_sd = np.mean([c["episode_sd"] for c in cells.values()])
        for n in range(4, 61):
            power = confirm.simulate(n, effect, level, upper, endpoint, episode_sd, rng, args.sims)
            if power >= confirm.POWER:
                break
        rows.append(
            [name, endpoint, sei, level, round(est, 4), round(upper, 4), df, n, round(power, 3)]
        )
        print(
            f"{name}: between-seed sd {est:.4f} (80 % upper limit {upper:.4f}, {df} df); {n} seeds "
            f"a side give {100 * power:.0f} % power for {sei:g}"
            f"{' of the baseline' if endpoint == 'ratio' else ''}",
            flush=True,
        )
    with open(HERE / "power.csv", "w", newline="") as f:
        csv.writer(f).writerows(
            [
                [
                    "hypothesis",
                    "endpoint",
                    "smallest effect of interest",
                    "baseline level",
                    "between-seed sd (pilot)",
                    "its 80 % upper limit",
                    "degrees of freedom",
                    "seeds a side",
                    "power",
                ]
            ]
            + rows
        )


if __name__ == "__main__":
    main()
