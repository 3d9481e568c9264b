"""The learning study's own tools (results/study/README.md): its table, its figures and the
list of failed evaluation episodes, read from run records grouped by name. They import the
kit's ippo.py; the paper's figures and tables are ippo.py's report.

    python results/study/study.py --runs runs/ippo-e3-*-s? --out fig.png [--ends ends.png]
        [--misses m.csv]
"""

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(
    0, str(Path(__file__).absolute().parents[2])
)  # the kit's folder (as reached: a linked results/ keeps its kit)
from experiments import atomic_write, band, pyplot, read_table  # noqa: E402
from ippo import fail, make_env  # noqa: E402
from runs import recorded_config  # noqa: E402


def group_runs(run_dirs):
    """Finished runs grouped by name with the seed suffix removed: {"ppo-e1-full": [dirs]}."""
    groups = {}
    for d in sorted(Path(p) for p in run_dirs):
        if (d / "meta.json").is_file():
            groups.setdefault(d.name.rsplit("-s", 1)[0], []).append(d)
    return groups


def early_successes(run, steps=200_000):
    """How many training episodes of the run (curve.csv) reached the goal within its first
    `steps` env steps (the learning study's section 11: at first the goal is found rarely, and
    the runs that loiter found it at most a few times)."""
    c = read_table(Path(run) / "curve.csv")
    return int(c["success"][c["env_steps"] <= steps].sum())


def early_length(run, lo=50_000, hi=100_000):
    """The mean length in steps of the run's training episodes that ended between lo and hi
    env steps (section 12: the runs that loiter stop crashing early by standing still, and
    their episodes grow long before 0.1 M steps); NaN without such episodes, or for a
    curve.csv without its steps column (results/study/grid_v2 and grid_v3 keep only
    the first four)."""
    c = read_table(Path(run) / "curve.csv")
    window = (c["env_steps"] > lo) & (c["env_steps"] <= hi)
    return float(c["steps"][window].mean()) if "steps" in c and window.any() else float("nan")


def study_table(groups):
    """A Markdown table of the groups: seeds, env steps, the final evaluation's success
    from the fixed start (the seed mean and each seed's), when it first reached 90 %,
    how many training episodes reached the goal in the first 0.2 M env steps, and how long
    the training episodes ending between 0.05 and 0.1 M env steps were on average."""
    lines = [
        "| configuration | seeds | env steps | success from the fixed start | per seed | first at "
        ">= 90 % (env steps, minutes) | training successes in the first 0.2 M env steps | mean "
        "training episode length at 0.05-0.1 M env steps |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, dirs in groups.items():
        succ = [json.loads((d / "eval.json").read_text())["summary"]["success_rate"] for d in dirs]
        metas = [json.loads((d / "meta.json").read_text()) for d in dirs]
        first, early, length = [], [], []
        for d, m in zip(dirs, metas, strict=True):
            if (d / "evals.csv").is_file():
                e = read_table(d / "evals.csv")
                hit = np.flatnonzero(e["success_rate"] >= 0.9)
                if len(hit):
                    k = e["env_steps"][hit[0]]
                    first.append(
                        f"{k / 1e6:.2f} M, {m['wall_time_s'] * k / m['env_steps'] / 60:.1f} min"
                    )
            if (d / "curve.csv").is_file():
                early.append(str(early_successes(d)))
                n = early_length(d)
                length.append("–" if np.isnan(n) else f"{n:.0f}")
        lines.append(
            f"| {label} | {len(dirs)} | {max(m['env_steps'] for m in metas):,} | "
            f"{100 * np.mean(succ):.0f} % | "
            + ", ".join(f"{100 * v:.0f}" for v in succ)
            + " | "
            + ("; ".join(first) or "never")
            + " | "
            + (", ".join(early) or "–")
            + " | "
            + (", ".join(length) or "–")
            + " |"
        )
    return "\n".join(lines)


def episode_ratios(run):
    """Each final evaluation episode's energy over the planner's optimum from its own start
    to its own goal (eval.json's energy_ratio), and whether it succeeded: (ratios, successes)."""
    episodes = json.loads((Path(run) / "eval.json").read_text())["episodes"]
    return np.array([e["energy_ratio"] for e in episodes]), np.array(
        [bool(e["success"]) for e in episodes]
    )


def energy_table(groups):
    """A Markdown table of the groups against the first (the baseline): the final evaluation's
    success, its successful episodes' energy over each one's own planner optimum and their
    flight length (seed means, each seed's in brackets, permutation p against the baseline), and
    the seeds that meet the report's energy goal (experiments/measures.py's GOAL_SUCCESS,
    GOAL_RATIO)."""
    from experiments import GOAL_RATIO, GOAL_SUCCESS, permutation_p

    fmt = lambda x: "–" if np.isnan(x) else f"{x:.2f}" if x >= 0.01 else f"{x:.1g}"
    cell = lambda x, f: (
        ("–" if np.isnan(x).all() else f"{np.nanmean(x):{f}}")  # the mean, then each seed's
        + " ("
        + ", ".join("–" if np.isnan(v) else f"{v:{f}}" for v in x)
        + ")"
    )
    rows, base = [], None
    for label, dirs in groups.items():
        succ, ratio, flight = [], [], []
        for d in dirs:
            r, ok = episode_ratios(d)
            s = json.loads((d / "eval.json").read_text())["summary"]
            succ.append(100 * ok.mean())
            ratio.append(r[ok].mean() if ok.any() else np.nan)
            flight.append(s["success_mean_flight_length"] if ok.any() else np.nan)
        arm = dict(succ=np.array(succ), ratio=np.array(ratio), flight=np.array(flight))
        base = base or arm
        p = lambda k, arm=arm, base=base: (
            "–"
            if arm is base
            else fmt(permutation_p(arm[k][~np.isnan(arm[k])], base[k][~np.isnan(base[k])]))
        )
        met = int(((arm["succ"] >= 100 * GOAL_SUCCESS) & (arm["ratio"] <= GOAL_RATIO)).sum())
        rows.append(
            f"| {label} | {len(dirs)} | {cell(arm['succ'], '.0f')} | {p('succ')} | "
            f"{cell(arm['ratio'], '.2f')} | {p('ratio')} | {cell(arm['flight'], '.1f')} | "
            f"{p('flight')} | {met} of {len(dirs)} |"
        )
    return "\n".join(
        [
            "| configuration | seeds | success % | p | energy / own optimum (successes) | p | "
            f"flight m (successes) | p | seeds at >= {100 * GOAL_SUCCESS:g} % "
            f"and <= {GOAL_RATIO:g} x |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        + rows
    )


def goal_misses(groups, path, near=2.0):
    """Every failed evaluation episode of the groups' runs, as CSV rows in path: how near
    it came to its jittered goal and to the map's nominal goal, and how it ended (the
    learning study's section 10). Needs the runs' full eval.json, with every path. Returns
    a Markdown summary per group: failures, those within `near` m of the goal and theirs,
    and those that never got past the first cross-map wall (loitering or crashing before it)."""
    from env import traversal_bell

    rows, lines = (
        [],
        [
            f"| configuration | failed episodes | within {near:g} m of the goal (near misses) | "
            "their closest approach to the goal, m | to the nominal goal, "
            "median m | never past the first wall |",
            "|---|---|---|---|---|---|",
        ],
    )
    for label, dirs in groups.items():
        misses = []  # this group's rows
        for d in dirs:
            cfg = recorded_config(json.loads((d / "config.json").read_text()))
            ev = json.loads((d / "eval.json").read_text())
            env = make_env(cfg, len(ev["episodes"]), cfg.eval_seed, evaluation=True)
            env.reset(seed=ev["seed"])  # the evaluation's jittered goals, as evaluate drew them
            for i, x in enumerate(ev["episodes"]):
                if x["success"]:
                    continue
                if "path" not in x:
                    fail(
                        f"{d}/eval.json has no paths (a record of results/runs?): "
                        "use the run's own folder"
                    )
                p = np.array(x["path"])
                crossed, _, _ = traversal_bell(
                    env.map, p, env.cfg
                )  # (steps + 1, walls): past each wall yet
                row = dict(
                    run=d.name,
                    episode=i,
                    collision=int(x["collision"]),
                    steps=int(x["steps"]),
                    to_goal_m=round(float(np.linalg.norm(p - env.goal[i], axis=1).min()), 2),
                    to_nominal_m=round(float(np.linalg.norm(p - env.map.goal, axis=1).min()), 2),
                    walls_crossed=int(crossed.any(0).sum()),
                    end_x=p[-1][0],
                    end_y=p[-1][1],
                    end_z=p[-1][2],
                )
                misses.append(row)
        rows += misses
        hit = [r for r in misses if r["to_goal_m"] < near]
        closest = (
            (
                f"{min(r['to_goal_m'] for r in hit):.2f}-{max(r['to_goal_m'] for r in hit):.2f} | "
                f"{np.median([r['to_nominal_m'] for r in hit]):.2f}"
            )
            if hit
            else "– | –"
        )
        never = sum(r["walls_crossed"] == 0 for r in misses)
        lines.append(f"| {label} | {len(misses)} | {len(hit)} | {closest} | {never} |")

    def write_csv(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(
                f,
                [
                    "run",
                    "episode",
                    "collision",
                    "steps",
                    "to_goal_m",
                    "to_nominal_m",
                    "walls_crossed",
                    "end_x",
                    "end_y",
                    "end_z",
                ],
            )
            w.writeheader()
            w.writerows(rows)

    atomic_write(Path(path), write_csv)
    return "\n".join(lines)


def plot_learning(groups, path, title=""):
    """Success from the fixed start (evals.csv) against env steps, one line per group."""
    fig, ax = pyplot().subplots(figsize=(7.5, 4.5))
    for label, dirs in groups.items():
        band(
            ax,
            [
                (c["env_steps"], c["success_rate"])
                for c in (read_table(d / "evals.csv") for d in dirs if (d / "evals.csv").is_file())
            ],
            label,
        )
    ax.set(
        xlabel="env steps (millions)",
        ylabel="success from the fixed start (25 episodes)",
        ylim=(-0.03, 1.03),
        title=title,
    )
    ax.axhline(0.9, color="grey", lw=0.8, ls=":")
    ax.legend(fontsize=8, loc="upper left")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    pyplot().close(fig)


def plot_end_points(groups, path, last=0.25):
    """Where training episodes end (the last share of each run's episodes), on a top view
    of the map: success, collision or time-out, one panel per group."""
    from env import make_map

    plt = pyplot()
    fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 4.2), squeeze=False)
    for ax, (label, dirs) in zip(axes[0], groups.items(), strict=True):
        m = make_map(json.loads((dirs[0] / "config.json").read_text())["env"])
        for i, b in enumerate(m.boxes):
            ax.add_patch(
                plt.Rectangle(
                    b[:2], *(b[3:5] - b[:2]), color="#c0504d" if i in m.walls else "#9aa5b1"
                )
            )
        for c in m.cylinders:
            ax.add_patch(plt.Circle(c[:2], c[2], color="#9aa5b1"))
        for d in dirs:
            c = read_table(d / "curve.csv")
            if "end_x" not in c:  # a run recorded before curve.csv had end points
                continue
            k = int(len(c["episode"]) * (1 - last))
            end, succ, coll = (
                np.stack([c["end_x"], c["end_y"]], 1)[k:],
                c["success"][k:] > 0,
                c["collision"][k:] > 0,
            )
            for sel, colour, name in (
                (succ, "tab:green", "success"),
                (coll, "tab:red", "collision"),
                (~succ & ~coll, "tab:blue", "time-out"),
            ):
                ax.scatter(
                    *end[sel].T, s=4, color=colour, alpha=0.4, label=name if d == dirs[0] else None
                )
        ax.plot(*m.start[:2], "ro")
        ax.plot(*m.goal[:2], "r*", ms=12)
        ax.set(xlim=(0, 50), ylim=(0, 50), aspect="equal")
        ax.set_title(
            f"{label}\nend points, last {100 * last:.0f} % of training episodes", fontsize=9
        )
        ax.legend(fontsize=7, loc="lower right", markerscale=3)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(
        description="The learning study's figure (success from the fixed start against env "
        "steps) and table of run directories grouped by their name without -sSEED."
    )
    p.add_argument(
        "--runs", nargs="+", required=True, help="run directories (grouped by name without -sSEED)"
    )
    p.add_argument(
        "--out", required=True, help="figure file (PNG or PDF): success from the fixed start"
    )
    p.add_argument(
        "--ends", default=None, help="also draw where training episodes end to this file"
    )
    p.add_argument("--title", default="", help="figure title")
    p.add_argument(
        "--energy",
        action="store_true",
        help="also print the energy table (the first group is the baseline)",
    )
    p.add_argument(
        "--misses",
        default=None,
        help="also write every failed evaluation episode to this CSV: how near "
        "it came to its goal and to the nominal goal (needs the runs' full eval.json)",
    )
    args = p.parse_args(argv)
    groups = group_runs(args.runs)
    if not groups:
        fail("no finished run among --runs")
    plot_learning(groups, args.out, args.title)
    if args.ends:
        plot_end_points(groups, args.ends)
    print(study_table(groups))
    if args.energy:  # the group of the first --runs is the baseline
        first = Path(args.runs[0]).name.rsplit("-s", 1)[0]
        print(energy_table(dict(sorted(groups.items(), key=lambda kv: kv[0] != first))))
    if args.misses:
        print(goal_misses(groups, args.misses))


if __name__ == "__main__":
    main()
