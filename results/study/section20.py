"""Section 20's table and the rule that picks DDPG's setting, from the runs of section20.sh.

    python results/study/section20.py [RUNS]      (default: the runs folder beside this script)

Per setting (six runs: Env 1 and Env 3, development seeds 0-2): the selection success of the
best-evaluation policy (the rule's number: the best of evals.csv's select_success_rate, seed 2027),
the reported success (seed 2026) of the selected policy (eval_best.json) and of the last one
(eval.json). The rule: the highest mean of the rule's number over the six runs; a tie goes to
the grid's own setting. Settings with fewer than six runs are shown and take no part. A setting
"reaches 50 %" on a map when the mean of the rule's number over its three runs there does; when no
setting does on either map, the script says so. The figure (fig_section20.png beside the runs
folder) draws every setting's curve of selection success, the mean of its three runs, per map.
DDPG_TWIN's runs (runs/ddpg20twin-SETTING-eE-sS) get a row of their own and take no
part in the rule.
"""

import csv
import itertools
import json
import sys
from pathlib import Path

SETTINGS = ("grid", "tau0.001", "sigma0.1", "sigma0.4", "ups1", "ups4", "rs0.001", "ls50k")
RUNS = [(e, s) for s in (0, 1, 2) for e in (1, 3)]


def finished(runs, name, env, seed, prefix="ddpg20"):
    """The folder of a setting's finished run (meta.json is written last), None if it is not in;
    prefix ddpg20twin: DDPG_TWIN's run with that setting."""
    d = runs / f"{prefix}-{name}-e{env}-s{seed}"
    return d if (d / "meta.json").is_file() else None


def curve(d):
    """[(env steps, selection success %)] of a run's evaluations during training."""
    with open(d / "evals.csv") as f:
        return [
            (int(r["env_steps"]), 100 * float(r["select_success_rate"])) for r in csv.DictReader(f)
        ]


def run_numbers(d):
    """(the best selection success, the selected policy's reported success, the last
    policy's), in %."""
    rate = lambda name: 100 * json.loads((d / name).read_text())["summary"]["success_rate"]
    return max(v for _, v in curve(d)), rate("eval_best.json"), rate("eval.json")


def figure(runs, path):
    """Each setting's mean selection-success curve on Env 1 and on Env 3 (the runs that exist)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, env in zip(axes, (1, 3), strict=True):
        for name in SETTINGS:
            curves = [curve(d) for s in (0, 1, 2) if (d := finished(runs, name, env, s))]
            if curves:
                n = min(map(len, curves))
                ax.plot(
                    [c[0] / 1e3 for c in curves[0][:n]],
                    [sum(c[i][1] for c in curves) / len(curves) for i in range(n)],
                    label=f"{name} ({len(curves)} seeds)",
                )
        ax.set(
            title=f"DDPG, Env {env}: selection episodes (seed 2027)",
            xlabel="k env steps",
            ylim=(-3, 103),
        )
    axes[0].set_ylabel("success %, mean of the seeds")
    for ax in axes:
        if ax.lines:
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"\nfigure: {path}")


def main(argv=None):
    runs = Path((argv or sys.argv[1:] or [Path(__file__).resolve().parent / "runs"])[0])
    print(
        "| setting | runs | best selection success % (rule) | selected policy, reported success % "
        "| last policy, reported success % | per run (Env, seed: rule, selected, last) |\n"
        "|---|---|---|---|---|---|"
    )
    per_map = {}  # {setting with all six runs: [its mean of the rule's number on Env 1, on Env 3]}
    for twin, name in itertools.product((False, True), SETTINGS):
        prefix = "ddpg20twin" if twin else "ddpg20"
        done = [
            (e, s, run_numbers(d)) for e, s in RUNS if (d := finished(runs, name, e, s, prefix))
        ]
        if not done:
            continue
        mean = [sum(x[2][k] for x in done) / len(done) for k in range(3)]
        if len(done) == len(RUNS) and not twin:
            per_map[name] = [sum(x[2][0] for x in done if x[0] == e) / 3 for e in (1, 3)]
        per = "; ".join(f"{e}, {s}: {a:.0f}, {b:.0f}, {c:.0f}" for e, s, (a, b, c) in done)
        label = f"DDPG_TWIN, {name} (beyond the plan's rule)" if twin else name
        print(f"| {label} | {len(done)} | {mean[0]:.1f} | {mean[1]:.1f} | {mean[2]:.1f} | {per} |")
    means = {
        name: sum(v) / 2 for name, v in per_map.items()
    }  # the six runs' mean: both maps have three
    if means:
        top = max(means.values())
        chosen = (
            "grid" if means.get("grid") == top else next(n for n in SETTINGS if means.get(n) == top)
        )
        print(
            f"\nThe rule picks: {chosen} ({top:.1f} "
            f"%){'' if len(means) == len(SETTINGS) else ' (not every setting is in)'}"
        )
        print(
            "Per map (Env 1, Env 3), the rule's number: "
            + "; ".join(f"{n} {a:.1f}, {b:.1f}" for n, (a, b) in per_map.items())
        )
        if max(max(v) for v in per_map.values()) < 50:
            print(
                "No setting reaches 50 % on either map (the plan: DDPG stays below the paper's "
                "level, as each setting's curves in fig_section20.png show)."
            )
    figure(runs, runs.parent / "fig_section20.png")


if __name__ == "__main__":
    main()
