"""experiments/general.py: the general study (beyond the paper): runs trained on maps of a class
(1, 4, 16 or 64 fixed training maps, or a fresh map every episode) and tested on held-out test maps
that no choice saw; `python -m experiments report --profile general`. The test maps' optima
(heldout_optima) and a run's values on them (heldout_value, heldout_success, heldout_ratio) are
also the confirmatory and guided studies'. Its ledger (general_claims), tables, figures and
report are made from the run records alone.
"""

import csv
import itertools
import time
from pathlib import Path

import numpy as np

from runs import git_commit

from .figures import band, draw_map, draw_path, path_ztop, pyplot, save_figure
from .ledger import ledger_rows, ledger_summary_md, ledger_table_rows, single_improvements
from .measures import (
    GOAL_RATIO,
    GOAL_SUCCESS,
    LEARNT,
    TEST_MAP_SPEED_COLUMNS,
    learning_speed,
    learning_speed_rows,
    steps_to_learnt,
)
from .profiles import ABLATION, GENERAL_MAPS, GENERAL_RES, GENERALISTS, LEDGER
from .records import (
    atomic_write,
    check_report_out,
    first_runs,
    load_grid,
    manifest_lines,
    save_policy,
    save_records,
    write_csv,
    write_table,
)
from .rule import RULE, RULE_TEXT, paper_optima, rule_record, save_rule
from .statistics import stat


def map_of_name(name):
    """The Map a record names: "env3-seed20000" is make_map(3, seed=20000)."""
    from env import make_map

    env_id, seed = name.removeprefix("env").split("-seed")
    return make_map(int(env_id), seed=int(seed))


def heldout_optima(recs, out, keep=True):
    """The planner's optimum of every held-out episode of recs from its own start to its own
    goal, {(map, start, goal): J}: each planned once (the test maps, starts and goals are the
    same in every run) and, with keep, kept in out/heldout_optima.csv for the next report."""
    from planner import plan_energy_optimal

    path, known = out / "heldout_optima.csv", {}
    key = lambda name, e: (
        name,
        tuple(round(v, 3) for v in e.get("start") or e["path"][0]),
        tuple(e["goal"]),
    )
    if path.is_file():
        for row in list(csv.reader(path.open()))[1:]:
            known[row[0], tuple(map(float, row[1:4])), tuple(map(float, row[4:7]))] = float(row[7])
    todo = sorted(
        {
            key(n, e)
            for r in recs
            if r["heldout"]
            for n, e in zip(r["heldout"]["maps"], r["heldout"]["episodes"], strict=True)
        }
        - set(known)
    )
    for name, episodes in itertools.groupby(
        todo, key=lambda k: k[0]
    ):  # map by map: one lattice in memory at a time
        m = map_of_name(name)
        for _, start, goal in episodes:
            known[name, start, goal] = plan_energy_optimal(m, GENERAL_RES, start, goal)["energy_J"]
    if keep:
        write_csv(
            path,
            [
                [
                    "map",
                    "start x",
                    "start y",
                    "start z",
                    "goal x",
                    "goal y",
                    "goal z",
                    f"optimum J at {GENERAL_RES} m",
                ]
            ]
            + [[n, *s, *g, j] for (n, s, g), j in sorted(known.items())],
        )
    for r in recs:
        if r["heldout"]:
            r["optima"] = [
                known[key(n, e)]
                for n, e in zip(r["heldout"]["maps"], r["heldout"]["episodes"], strict=True)
            ]
    return known


def heldout_value(r, key, scale=1.0):
    """A run's summary value on the held-out maps (heldout.json), None without one."""
    v = (r["heldout"] or {}).get("summary", {}).get(key)
    return None if v is None else v * scale


def heldout_success(r):
    """A run's success % on the held-out maps."""
    return heldout_value(r, "success_rate", 100)


def fresh_cells(recs):
    """{(3, variant): runs} of the ablation's variants trained on fresh maps of Env 3's class: the
    general ledger's."""
    return {(3, v): runs for v in ABLATION if (runs := runs_of(recs, v, 3, "fresh"))}


def runs_of(recs, variant, env_id, maps):
    """The runs of one cell of the general grid."""
    return [r for r in recs if (r["variant"], r["env"], r["maps"]) == (variant, env_id, maps)]


def heldout_ratio(r):
    """A run's energy over each held-out episode's optimum, the mean over its successes
    (None without one)."""
    x = (
        [
            e["energy_J"] / j
            for e, j in zip(r["heldout"]["episodes"], r["optima"], strict=True)
            if e["success"]
        ]
        if r["heldout"]
        else []
    )
    return float(np.mean(x)) if x else None


def general_claims():
    """The general ledger's rows, as ledger_claims: on fresh maps of Env 3's class, tested on its
    test maps (the paper tests no such map: no row has the paper's effect)."""
    success = ("success % on test maps", heldout_success, +1, True, False)
    row = lambda a, b, metric: [("fresh maps", 3, a, b, metric, None)]
    return [
        ("IPPO succeeds on unseen maps more often than PPO", row("IPPO", "PPO", success)),
        (
            "the ablation: IPPO succeeds more often than each variant with fewer improvements",
            [
                (f"against {v}", 3, "IPPO", v, success, None)
                for v in ABLATION
                if v in LEDGER and v not in ("IPPO", "PPO")
            ],
        ),
        (
            "the ablation: each improvement alone makes PPO succeed more often",
            [(f"{v} alone", 3, v, "PPO", success, None) for v in single_improvements("PPO")],
        ),
        (
            "IPPO's paths need less energy against each map's optimum than PPO's",
            row("IPPO", "PPO", ("energy / optimum (successes)", heldout_ratio, -1, False, False)),
        ),
        (
            "IPPO's actions are smoother than PPO's",
            row(
                "IPPO",
                "PPO",
                (
                    "mean ‖a_t − a_t−1‖²",
                    lambda r: heldout_value(r, "mean_smoothness"),
                    -1,
                    False,
                    False,
                ),
            ),
        ),
        (
            "IPPO learns to plan faster than PPO",
            row(
                "IPPO",
                "PPO",
                (
                    f"M env steps to the first test-map evaluation ≥ {100 * LEARNT:g} %",
                    steps_to_learnt,
                    -1,
                    False,
                    False,
                ),
            ),
        ),
    ] + [
        claim
        for v in GENERALISTS
        for claim in (
            (
                f"{v} succeeds on test maps more often than the scripted controller",
                row(v, RULE, success),
            ),
            (
                f"{v}'s paths need less energy against each map's optimum than "
                "the scripted controller's",
                row(v, RULE, ("energy / optimum (successes)", heldout_ratio, -1, False, False)),
            ),
        )
    ]


def general_tables(recs, out, rules=()):
    """The general study's tables: {name: Markdown}; rules: rule_record of each class on its test
    maps (the scripted controller's rows in the ledger and the goal table)."""
    md, rule = {}, {r["env"]: r for r in rules}
    held = lambda runs, f, scale=1.0: stat([f(r) for r in runs], scale)
    rows = [
        (
            v,
            m,
            len(runs),
            held(runs, heldout_success),
            held(runs, heldout_ratio),
            held(runs, lambda r: heldout_value(r, "success_mean_flight_length")),
            held(runs, lambda r: r["s"]["success_rate"], 100),
        )
        for v in GENERALISTS
        for m in GENERAL_MAPS
        if (runs := runs_of(recs, v, 3, m))
    ]
    md["general_memorisation"] = write_table(
        out,
        "general_memorisation",
        [
            "variant",
            "training maps",
            "seeds",
            "success % on test maps",
            "energy / optimum (successes)",
            "flight m (successes)",
            "success % on the paper map",
        ],
        rows,
        2,
    )
    fresh = fresh_cells(recs)
    rows = [
        (
            v,
            len(runs),
            held(runs, heldout_success),
            held(runs, heldout_ratio),
            held(runs, lambda r: heldout_value(r, "mean_smoothness")),
            held(runs, lambda r: r["meta"]["wall_time_s"] / 60),
        )
        for (_, v), runs in fresh.items()
    ]
    md["general_ablation"] = write_table(
        out,
        "general_ablation",
        [
            "variant (fresh maps, Env 3's class)",
            "seeds",
            "success % on test maps",
            "energy / optimum (successes)",
            "smoothness",
            "wall time min",
        ],
        rows,
        2,
    )
    md["general_learning_speed"] = write_table(
        out,
        "general_learning_speed",
        TEST_MAP_SPEED_COLUMNS,
        learning_speed_rows(fresh),
        3,
    )
    ledger = ledger_rows(
        {**fresh, **({(3, RULE): [rule[3]]} if 3 in rule else {})}, general_claims()
    )
    md["general_ledger"] = write_table(
        out,
        "general_ledger",
        [
            "claim",
            "comparison",
            "seeds",
            "mean (first)",
            "mean (second)",
            "effect [95 % interval]",
            "the paper's effect",
            "p (permutation)",
            "Holm p",
            "verdict",
            "note",
        ],
        ledger_table_rows(ledger),
        3,
    )
    md["general_summary"] = ledger_summary_md(ledger)
    goal = lambda r: (
        (heldout_value(r, "success_rate") or 0) >= GOAL_SUCCESS
        and (heldout_ratio(r) or np.inf) <= GOAL_RATIO
    )
    rows = []
    for e, v in itertools.product((1, 2, 3), GENERALISTS):
        runs = runs_of(recs, v, e, "fresh")
        ls = [x for x in map(learning_speed, runs) if x]
        rows.append(
            (
                e,
                v,
                len(runs),
                held(runs, heldout_success),
                held(runs, heldout_ratio),
                f"{sum(map(goal, runs))} of {len(runs)}",
                stat([x["steps"] for x in ls], 1e-6),
                stat([x["seconds"] / 60 for x in ls]),
                f"{sum(not x['reached'] for x in ls)} of {len(ls)}",
            )
        )
        if (
            v == GENERALISTS[-1] and e in rule
        ):  # the scripted controller: no training, one evaluation
            r = rule[e]
            rows.append(
                (
                    e,
                    f"{RULE} (no training)",
                    "–",
                    heldout_success(r),
                    heldout_ratio(r),
                    "yes" if goal(r) else "no",
                    "–",
                    "–",
                    "–",
                )
            )
    md["general_goal"] = write_table(
        out,
        "general_goal",
        [
            "class",
            "variant (fresh maps)",
            "seeds",
            "success % on test maps",
            "energy / optimum (successes)",
            f"seeds at the goal (≥ {100 * GOAL_SUCCESS:g} %, ≤ {GOAL_RATIO:g} ×)",
            f"M env steps to {100 * LEARNT:g} % on test maps",
            "minutes to it",
            "seeds never there",
        ],
        rows,
        2,
    )
    return md


def general_figures(recs, out, rules=()):
    """The memorisation curve (the scripted controller's level on the same test maps dashed), the
    test-map success during training on fresh maps, and the scripted controller's
    failed test episodes."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for r in rules:
        if r["env"] == 3:
            for ax, f in zip(axes, (heldout_success, heldout_ratio), strict=True):
                if f(r) is not None:  # (no success: no energy ratio)
                    ax.axhline(f(r), color="black", ls="--", lw=1, label=f"{RULE} (no training)")
    for v in GENERALISTS:
        for ax, f in zip(axes, (heldout_success, heldout_ratio), strict=True):
            pts = [
                (i, stat([f(r) for r in runs_of(recs, v, 3, m)]))
                for i, m in enumerate(GENERAL_MAPS)
            ]
            pts = [(i, x) for i, x in pts if x]
            if pts:
                ax.errorbar(
                    [i for i, _ in pts],
                    [x[0] for _, x in pts],
                    capsize=3,
                    marker="o",
                    label=v,
                    yerr=np.array(
                        [
                            [x[0] - x[1], x[2] - x[0]] if not np.isnan(x[1]) else [0, 0]
                            for _, x in pts
                        ]
                    ).T,
                )
    for ax, label in zip(
        axes, ("success % on 100 test maps", "energy / each map's optimum (successes)"), strict=True
    ):
        ax.set(
            xticks=range(len(GENERAL_MAPS)),
            xticklabels=GENERAL_MAPS,
            xlabel="distinct training maps (Env 3's class)",
            ylabel=label,
        )
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
    axes[0].set_ylim(-3, 103)
    save_figure(fig, out, "fig_memorisation")
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for v in ABLATION:
        band(
            ax,
            [
                (r["evals"]["env_steps"], 100 * r["evals"]["success_rate"])
                for r in runs_of(recs, v, 3, "fresh")
                if r["evals"]
            ],
            v,
        )
    ax.set(
        xlabel="env steps (millions)",
        ylabel="success % on test maps",
        ylim=(-3, 103),
        title="fresh maps of Env 3's class (band: worst to best seed)",
    )
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    save_figure(fig, out, "fig_general_learning")
    episodes = [
        (r["env"], m, e, j)
        for r in rules
        for m, e, j in zip(
            r["heldout"]["maps"],
            r["heldout"]["episodes"],
            r.get("optima") or [np.nan] * len(r["heldout"]["maps"]),
            strict=True,
        )
    ]
    failed = [
        x for x in episodes if not x[2]["success"]
    ]  # none: the three it spends most on against the optimum
    shown = failed[:4] or sorted(episodes, key=lambda x: -x[2]["energy_J"] / x[3])[:3]
    fig = plt.figure(figsize=(5 * max(1, len(shown)), 5))
    for i, (c, name, e, optimum) in enumerate(shown):
        ax = fig.add_subplot(1, len(shown), i + 1, projection="3d")
        draw_map(ax, map_of_name(name), path_ztop([e["path"]]))
        draw_path(ax, e["path"])
        why = (
            ("collided" if e["collision"] else "ran out of steps" if e["truncated"] else "stopped")
            if not e["success"]
            else f"reached the goal at {e['energy_J'] / optimum:.2f} × the optimum"
        )
        ax.set_title(f"class {c}, {name}:\n{why} ({e['steps']:.0f} steps)", fontsize=9)
    if not failed:
        fig.suptitle(
            f"{RULE} failed no test episode: its three most costly against each one's optimum",
            fontsize=10,
        )
    save_figure(fig, out, "fig_rule_failures")


GENERAL_REPORT = [
    ("general_summary", "The ledger: do the improvements help a planner on maps it has not seen?"),
    ("fig_memorisation", "From memorisation to generalisation"),
    ("general_memorisation", "The memorisation curve, in numbers"),
    ("general_ablation", "The ablation on fresh maps"),
    ("fig_general_learning", "Learning on fresh maps"),
    ("general_learning_speed", "Learning speed on test maps"),
    ("general_ledger", "The ledger, every row"),
    (
        "general_goal",
        f"The goal: ≥ {100 * GOAL_SUCCESS:g} % on every class at ≤ {GOAL_RATIO:g} × "
        + "the optimum",
    ),
    (
        "fig_rule_failures",
        f"Where the scripted controller ({RULE}) fails on the test maps, or spends most",
    ),
]


def report_general(runs, out, seeds=None, force=False):
    """The general study's report in out: tables, figures, the test maps' optima, README.md
    and the run records (out/runs), with the generalists' first-seed policies (out/policies)."""
    out, t0, commit = Path(out), time.time(), git_commit()
    recs = [r for r in load_grid(runs) if r["heldout"]]
    check_report_out(out, runs, len(recs), force)
    out.mkdir(parents=True, exist_ok=True)
    like = {r["env"]: r["cfg"] for r in recs}
    rules = [
        rule_record(
            c,
            like[c],
            paper_optima(recs, c),
            "test",
            len(runs_of(recs, "PPO", c, "fresh")[0]["heldout"]["maps"]),
        )
        for c in (1, 2, 3)
        if c in like and runs_of(recs, "PPO", c, "fresh")
    ]
    optima = heldout_optima(recs + rules, out)
    md = general_tables(recs, out, rules)
    general_figures(recs, out, rules)
    for r in rules:
        save_rule(r, out)
    save_records(recs, out)
    for (e, v, m), r in first_runs(
        recs
    ).items():  # the generalists' runs of the first seed on each class, whole
        if v in GENERALISTS and m == "fresh":
            save_policy(r, out, f"{v}-fresh-env{e}")
    finite = sum(np.isfinite(j) for j in optima.values())
    from env import MAP_SEEDS

    seeds_text = ", ".join(f"{use} {a:,}–{b - 1:,}" for use, (a, b) in MAP_SEEDS.items())
    text = [
        "# The general study: a planner on maps it has not seen",
        "",
        "Written by `python -m experiments report --profile general` from the run records alone. "
        "Each run trains on maps of a class (1, 4, 16 or 64 fixed training maps, or a fresh map "
        f"every episode; map seeds from {seeds_text}) and is tested on the class's first 100 test "
        "maps, one episode each, which no setting of the kit was chosen on. A cell is the mean "
        "over seeds with its 95 % bootstrap interval; energy is over each successful episode's "
        f"own optimum (the planner from its start to its goal). The test maps' optima: {finite} of "
        f"{len(optima)} finite (every test episode has a collision-free path). " + RULE_TEXT,
        "",
        *manifest_lines(recs, "general", seeds, runs, time.time() - t0, commit),
    ]
    for name, title in GENERAL_REPORT:
        text += [
            f"## {title}",
            "",
            f"![{name}]({name}.png)" if name.startswith("fig") else md[name],
            "",
        ]
    text += [
        "- `runs/`: the run records behind every number here, without the models; `heldout.json` "
        "with each episode's start instead of its path. `heldout_optima.csv`: "
        "the optimum of every test episode.",
        f"- `scripted/`: the scripted controller's evaluations ({RULE}), made by this report.",
        f"- `policies/`: {' and '.join(GENERALISTS)} trained on fresh maps of each class, the "
        f"first seed, model included: `python ippo.py eval --run {out}/policies/IPPO-fresh-env3 "
        "--map-seed 20000` runs one on test map 0.",
    ]
    atomic_write(out / "README.md", lambda p: p.write_text("\n".join(text)))
    print(f"report: {len(recs)} runs -> {out}/README.md")
