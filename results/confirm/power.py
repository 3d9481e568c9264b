"""The confirmatory study's power calculation (results/confirm/PLAN.md): how many seeds a side
give 80 % power for each primary hypothesis's smallest effect of interest, from the spreads of
the general study's records (results/general/runs, seeds 100-105) used as a pilot. Only their
spreads enter: the effects come from PLAN.md (the paper's claims), never from the pilot.

    python results/confirm/power.py [--sims 2000]

Model of one seed's endpoint: its policy's own value (the between-seed spread) plus the
evaluation's noise on M test maps, one episode each: binomial for success, the per-episode
spread of the energy ratio over the successful episodes for the ratio. The between-seed spread is
the pilot's seed variance less the evaluation's (pooled over the variants trained on fresh maps),
taken at its one-sided 80 % upper confidence limit, so that the design does not rest on a small
pilot's luck. The test is the plan's, a two-sided permutation test of the seed means (here 2,000
random splits per simulated study), at Bonferroni's alpha / 3, below which Holm's power cannot
fall. Writes power.csv beside this file."""

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))  # the kit
import experiments as x  # noqa: E402

ALPHA, FAMILY, MAPS, POWER = (
    0.05,
    3,
    1000,
    0.80,
)  # Holm over three primaries; test maps per seed; the target
# (hypothesis, endpoint, the smallest effect of interest, its baseline level), as PLAN.md
# states them
PRIMARY = [
    ("H1: IPPO succeeds more often than PPO", "success", 0.05, 0.90),
    (
        "H2: IPPO's energy ratio is lower than PPO's",
        "ratio",
        0.20,
        2.5,
    ),  # 20 % of the baseline ratio
    ("H3: PPO_GRU succeeds more often than PPO", "success", 0.05, 0.90),
]


def pilot():
    """Per variant trained on fresh maps of Env 3's class: its seeds' success (a share) and energy
    ratio, its test maps per seed, and its mean per-episode spread of the ratio."""
    recs = [r for r in x.load_grid(HERE.parent / "general" / "runs") if r["heldout"]]
    x.heldout_optima(recs, HERE.parent / "general", keep=False)
    out = {}
    for (_, v), runs in x.fresh_cells(recs).items():
        ratios = [
            [
                e["energy_J"] / j
                for e, j in zip(r["heldout"]["episodes"], r["optima"], strict=True)
                if e["success"]
            ]
            for r in runs
        ]
        out[v] = dict(
            success=np.array([x.heldout_success(r) / 100 for r in runs]),
            ratio=np.array([np.mean(q) for q in ratios]),
            maps=len(runs[0]["heldout"]["episodes"]),
            episode_sd=float(np.mean([np.std(q, ddof=1) for q in ratios])),
        )
    return out


def between_sd(cells, endpoint, rng):
    """The seeds' own spread of endpoint: the pooled seed variance less the evaluation's, at its
    one-sided 80 % upper confidence limit (chi-square with the pooled degrees of freedom, its 20 %
    quantile drawn by simulation: no scipy); (estimate, upper limit, degrees of freedom)."""
    df = sum(len(c[endpoint]) - 1 for c in cells.values())
    seeds = (
        sum(float(np.var(c[endpoint], ddof=1)) * (len(c[endpoint]) - 1) for c in cells.values())
        / df
    )
    if endpoint == "success":
        noise = np.mean(
            [np.mean(c["success"] * (1 - c["success"])) / c["maps"] for c in cells.values()]
        )
    else:
        noise = np.mean(
            [c["episode_sd"] ** 2 / (np.mean(c["success"]) * c["maps"]) for c in cells.values()]
        )
    var = max(seeds - noise, 0.0)
    q20 = np.quantile(rng.chisquare(df, 1_000_000), 0.20)
    return float(np.sqrt(var)), float(np.sqrt(var * df / q20)), df


def simulate(n, effect, level, sd, endpoint, episode_sd, rng, sims, splits=2000):
    """The share of sims simulated studies, n seeds a side, whose permutation p < ALPHA / FAMILY."""

    def seeds(mean, k):
        own = mean + sd * rng.standard_normal((sims, k))
        if endpoint == "success":
            return rng.binomial(MAPS, np.clip(own, 0, 1)) / MAPS
        return own + episode_sd / np.sqrt(0.9 * MAPS) * rng.standard_normal((sims, k))

    a, b = seeds(level + effect, n), seeds(level, n)
    pool = np.concatenate([a, b], 1)
    observed = np.abs(a.mean(1) - b.mean(1))
    order = np.argsort(rng.random((splits, 2 * n)), 1)[
        :, :n
    ]  # the same random splits for every study
    mask = np.zeros((splits, 2 * n), bool)
    mask[np.arange(splits)[:, None], order] = True
    diff = np.abs(pool @ mask.T / n - pool @ ~mask.T / n)  # (sims, splits)
    p = ((diff >= observed[:, None] - 1e-12).sum(1) + 1) / (splits + 1)
    return float(np.mean(p < ALPHA / FAMILY))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sims", type=int, default=2000, help="simulated studies per design")
    args = ap.parse_args()
    rng = np.random.default_rng(2027)
    cells = pilot()
    rows = []
    for name, endpoint, sei, level in PRIMARY:
        est, upper, df = between_sd(cells, endpoint, rng)
        effect = sei * (level if endpoint == "ratio" else 1) * (-1 if endpoint == "ratio" else 1)
        episode_sd = np.mean([c["episode_sd"] for c in cells.values()])
        for n in range(4, 61):
            power = simulate(n, effect, level, upper, endpoint, episode_sd, rng, args.sims)
            if power >= POWER:
                break
        rows.append(
            [name, endpoint, sei, level, round(est, 4), round(upper, 4), df, n, round(power, 3)]
        )
        print(
            f"{name}: between-seed sd {est:.4f} (80 % upper limit {upper:.4f}, {df} df); {n} seeds "
            f"a side give {100 * power:.0f} % power for "
            f"{sei:g}{' of the baseline' if endpoint == 'ratio' else ''}",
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
