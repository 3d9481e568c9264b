"""experiments/paper.py: the paper's report (`python -m experiments report`): Figures 11-17 and
Tables 1-5 from whatever runs exist, the paper's values beside ours, and what the paper lacks
(intervals over seeds, permutation tests, smoothness, unseen maps, the energy-optimal planner,
the claims ledger), with README.md and its manifest (REPORT: its sections in order). Made from
the run records alone; report() hands the general, confirm and guided profiles to their studies'
reports.
"""

import json
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

from ippo import VARIANTS, Config
from runs import git_commit, recorded_config

from .confirm import report_confirm
from .figures import band, draw_map, draw_path, path_ztop, pyplot, save_figure
from .general import report_general
from .guided import report_guided
from .ledger import ledger_rows, ledger_summary_md, ledger_table_rows
from .measures import (
    GOAL_RATIO,
    GOAL_SUCCESS,
    LEARNT,
    at_goal,
    best_evaluation,
    energy_ratio,
    learning_speed_rows,
    unseen_success,
    unseen_success_energy,
)
from .profiles import ABLATION, COMPARISON, GRID, paper_row
from .records import (
    atomic_write,
    cells_of,
    check_report_out,
    drawn_episode,
    load_grid,
    manifest_lines,
    read_table,
    save_records,
    write_table,
)
from .rule import RULE, RULE_TEXT, rule_cells, save_rule
from .statistics import permutation_p, stat

REPORT = [  # (file, section title) in the order of the report's README.md
    ("fig11_maps", "Figure 11: the three maps"),
    ("table1_environment", "Table 1: the environment"),
    (
        "table2_hyperparameters",
        "Table 2: hyper-parameters (the defaults; the grid's budget is in the manifest)",
    ),
    ("table3_ablation_variants", "Table 3: the ablation's variants"),
    ("fig12_ablation_reward", "Figure 12: ablation on Env 3, return per training episode"),
    ("fig13_ablation_success", "Figure 13: ablation on Env 3, success"),
    (
        "ablation_env3",
        "The ablation on Env 3: the deterministic evaluation (25 episodes per policy)",
    ),
    ("fig14_paths_env1", "Figure 14: paths on Env 1 (green: ground, blue: flight)"),
    ("fig15_paths_env2", "Figure 15: paths on Env 2"),
    ("fig16_paths_env3", "Figure 16: paths on Env 3"),
    (
        "table4_paths_energy",
        "Table 4: path and energy of the successful episodes, and the energy-optimal planner",
    ),
    ("table5_reward_success", "Table 5: average reward and success"),
    ("fig17_reward_success", "Figure 17: Table 5 as bars (hatched: the paper)"),
    (
        "policy_selection",
        "Which policy: the last one, and the best evaluation on the selection episodes",
    ),
    ("smoothness", "Beyond the paper: smoothness and mode switches per episode"),
    ("unseen_maps", "Beyond the paper: unseen maps of the same generator"),
    (
        "learning_speed",
        'Learning speed, from the evaluations during training (the paper\'s "convergence speed")',
    ),
    ("fig_learning_speed", "Learning speed: evaluation success during training"),
    ("claims_ledger", "The claims ledger: each claim of the paper, tested on the runs"),
    ("runs", "Every run"),
]
FIGURES = [n for n, _ in REPORT if n.startswith("fig")]
TABLES = [n for n, _ in REPORT if not n.startswith("fig")]


def table2_rows():
    """(name, default, source in the paper or None, help) of every hyper-parameter: the
    generated Table 2 (the env's constants are env.py's EnvConfig)."""
    return [
        (f.name, f.default, f.metadata["paper"], f.metadata["help"])
        for f in fields(Config)
        if f.metadata["table2"]
    ]


def explore_share(cfg):
    """The share of a run's training episodes with an exploring start: its task's (env.py's
    TASKS) under its env_kwargs."""
    from env import TASKS, EnvConfig

    kw = dict(TASKS[cfg["task"]], **json.loads(cfg["env_kwargs"] or "{}"))
    return float(kw.get("explore_starts", EnvConfig.explore_starts))


def seeds_of(by, e, v, f):
    """f of each run of variant v on Env e (by: {(env, variant): [run record]}), one
    value per seed."""
    return [f(r) for r in by.get((e, v), [])]


def seed_stat(by, e, v, key, scale=1.0):
    """stat of the summary value key over the seeds of variant v on Env e."""
    return stat(seeds_of(by, e, v, lambda r: r["s"][key]), scale)


def table4_rows(by, plans):
    """Table 4's rows: per map and algorithm of COMPARISON the successful final-evaluation
    episodes' path, flight, ground length and energy, their energy over the planner's
    optimum (energy_ratio: each episode's own; the column after says so), the seeds meeting
    the goal (at_goal) and the paper's values; then the planner's row. by: {(env, variant):
    [run record]}, plans: {env: planner result}."""
    rows = []
    for e, p in plans.items():
        for v in COMPARISON + [RULE] * ((e, RULE) in by):
            n_win = seeds_of(by, e, v, lambda r: r["s"]["success_mean_energy_J"] is not None)
            ratios = [x for x in seeds_of(by, e, v, energy_ratio) if x is not None]
            basis = "own start and goal" if ratios else "–"
            rows.append(
                (e, v, len(n_win), sum(n_win))
                + tuple(
                    seed_stat(by, e, v, "success_mean_" + k)
                    for k in ("path_length", "flight_length", "ground_length")
                )
                + (
                    seed_stat(by, e, v, "success_mean_energy_J", 1e-3),
                    stat(ratios),
                    basis,
                    sum(seeds_of(by, e, v, at_goal)),
                )
                + paper_row(e, v)[:4]
            )
        rows.append(
            (
                e,
                "optimal planner",
                "–",
                "–",
                p["length"],
                p["flight_length"],
                p["ground_length"],
                p["energy_J"] / 1000,
                1.0,
                "fixed start",
                "–",
                None,
                None,
                None,
                None,
            )
        )
    return rows


def report_tables(recs, by, out, maps, plans, rules=None):
    """Tables 1-5 and the tables beyond the paper: {name: Markdown}. rules: rule_cells, the scripted
    controller's rows in Tables 4-5 and the ledger."""
    from env import N_RAYS, PAPER_MAPS, EnvConfig

    md, c, m1 = {}, EnvConfig(), maps[1]
    rows = [
        ("map size (m)", " × ".join(f"{v:g}" for v in m1.size)),
        ("start, goal", f"{m1.start.tolist()}, {m1.goal.tolist()}"),
        ("ground: speed, energy", f"{c.v_ground} m/s, {c.c_ground} J/m"),
        ("flight: speed, energy", f"{c.v_air} m/s, {c.c_air} J/m"),
        ("flight mode above; a mode change freezes for", f"{c.flight_z} m; {c.freeze_s} s"),
        (
            "time step; episode limit; LiDAR",
            f"{c.dt} s; {c.max_steps} steps; {N_RAYS} rays of {c.lidar_range} m",
        ),
    ]
    for e, m in maps.items():
        rows += [
            (
                f"Env {e}: obstacles (cylinders, boxes)",
                f"{len(m.cylinders)}, {len(m.boxes) - len(m.walls)} (footprint "
                f"{100 * m.footprint().mean():.1f} %, "
                f"target {100 * PAPER_MAPS[e]['density']:.0f} %)",
            ),
            (f"Env {e}: cross-map walls", ", ".join(f"{h:g} m" for h in m.boxes[m.walls, 5])),
        ]
    md["table1_environment"] = write_table(out, "table1_environment", ["quantity", "value"], rows)
    md["table2_hyperparameters"] = write_table(
        out,
        "table2_hyperparameters",
        ["name", "default", "from the paper?", "meaning"],
        [(n, repr(d), p or "no", h) for n, d, p, h in table2_rows()],
    )
    switches = [
        k for k in VARIANTS["PPO"] if k != "algo"
    ]  # gru, ou, attn and any flag a variant adds
    md["table3_ablation_variants"] = write_table(
        out,
        "table3_ablation_variants",
        ["variant", "algorithm"] + [k.upper() for k in switches],
        [
            (v, VARIANTS[v]["algo"].upper())
            + tuple("✓" if VARIANTS[v][k] else "✗" for k in switches)
            for v in GRID
        ],
    )
    both = {**by, **(rules or {})}
    rows = table4_rows(both, plans)
    md["table4_paths_energy"] = write_table(
        out,
        "table4_paths_energy",
        [
            "env",
            "algorithm",
            "seeds",
            "seeds with a success",
            "path m",
            "flight m",
            "ground m",
            "energy kJ",
            "energy / own optimum (successes)",
            "the optimum's start and goal",
            f"seeds at the goal (success ≥ {100 * GOAL_SUCCESS:g} %, "
            f"energy ≤ {GOAL_RATIO:g} × optimum)",
            "paper path m",
            "paper flight m",
            "paper ground m",
            "paper energy kJ",
        ],
        rows,
        2,
    )

    def reward_rows(
        e, variants, paper
    ):  # Table 5 and the ablation: reward, success, the test against IPPO
        ippo = seeds_of(by, e, "IPPO", lambda r: r["s"]["success_rate"])
        test = lambda v: (
            None
            if v in ("IPPO", RULE)
            else permutation_p(ippo, seeds_of(by, e, v, lambda r: r["s"]["success_rate"]))
        )
        return [
            (
                e,
                v,
                len(both.get((e, v), [])),
                seed_stat(both, e, v, "mean_return"),
                seed_stat(both, e, v, "success_rate", 100),
                test(v),
            )
            + tuple(paper(v))
            for v in variants + [RULE] * ((e, RULE) in both and variants is COMPARISON)
        ]

    md["table5_reward_success"] = write_table(
        out,
        "table5_reward_success",
        [
            "env",
            "algorithm",
            "seeds",
            "avg reward",
            "success %",
            "p (success = IPPO's)",
            "paper avg reward",
            "paper success %",
        ],
        [
            r
            for e in (1, 2, 3)
            for r in reward_rows(e, COMPARISON, lambda v, e=e: paper_row(e, v)[4:])
        ],
        2,
    )
    md["ablation_env3"] = write_table(
        out,
        "ablation_env3",
        [
            "env",
            "variant",
            "seeds",
            "avg reward",
            "success %",
            "p (success = IPPO's)",
            "paper final reward ≈",
            "paper success % ≈",
        ],
        reward_rows(3, ABLATION, lambda v: GRID[v].paper_curve or (None, None)),
        2,
    )
    groups = sorted(by)  # beyond the paper: the policy selected, smoothness, unseen maps, every run
    chosen = {
        ev: [r["best"]["summary"] for r in by[ev] if r["best"]] for ev in groups
    }  # the selected policies
    md["policy_selection"] = write_table(
        out,
        "policy_selection",
        [
            "env",
            "algorithm",
            "seeds",
            "success %, the last policy",
            "seeds with a selected policy (--select-seed)",
            "success %, the selected policy",
            "avg reward, the last policy",
            "avg reward, the selected policy",
        ],
        [
            (
                e,
                v,
                len(by[(e, v)]),
                seed_stat(by, e, v, "success_rate", 100),
                len(chosen[e, v]),
                stat([s["success_rate"] for s in chosen[e, v]], 100),
                seed_stat(by, e, v, "mean_return"),
                stat([s["mean_return"] for s in chosen[e, v]]),
            )
            for e, v in groups
        ],
        2,
    )
    md["smoothness"] = write_table(
        out,
        "smoothness",
        [
            "env",
            "algorithm",
            "seeds",
            "smoothness: mean ‖a_t − a_t−1‖²",
            "mode switches per episode",
        ],
        [
            (
                e,
                v,
                len(by[(e, v)]),
                seed_stat(by, e, v, "mean_smoothness"),
                seed_stat(by, e, v, "mean_mode_switches"),
            )
            for e, v in groups
        ],
        3,
    )
    md["unseen_maps"] = write_table(
        out,
        "unseen_maps",
        [
            "env",
            "algorithm",
            "seeds",
            "unseen maps",
            "success % (paper map)",
            "success % (unseen maps)",
            "energy kJ of the successful episodes (unseen maps)",
        ],
        [
            (
                e,
                v,
                len(by[(e, v)]),
                len(by[(e, v)][0]["unseen"]),
                seed_stat(by, e, v, "success_rate", 100),
                stat(seeds_of(by, e, v, unseen_success)),
                stat(seeds_of(by, e, v, unseen_success_energy), 1e-3),
            )
            for e, v in groups
        ],
    )
    md["learning_speed"] = write_table(
        out,
        "learning_speed",
        [
            "env",
            "variant",
            "seeds with evaluations",
            f"M env steps to the first evaluation ≥ {100 * LEARNT:g} % (never: the budget)",
            "wall time s to it",
            f"seeds never reaching {100 * LEARNT:g} %",
            "area under the evaluation success curve (1 = 100 % from the start)",
            f"seeds falling back below {100 * LEARNT:g} % after reaching it",
        ],
        learning_speed_rows(by),
        3,
    )
    ledger = ledger_rows(both)
    md["claims_ledger"] = write_table(
        out,
        "claims_ledger",
        [
            "claim",
            "comparison",
            "seeds",
            "mean (first)",
            "mean (second, or the paper's)",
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
    md["claims_summary"] = ledger_summary_md(ledger)
    md["runs"] = write_table(
        out,
        "runs",
        [
            "run",
            "env steps",
            "episodes",
            "wall time s",
            "success %",
            "avg reward",
            "energy kJ",
            "best success % during training",
            "at env steps",
        ],
        [
            (
                r["dir"].name,
                r["meta"]["env_steps"],
                r["meta"]["episodes"],
                r["meta"]["wall_time_s"],
                100 * r["s"]["success_rate"],
                r["s"]["mean_return"],
                r["s"]["mean_energy_J"] / 1000,
            )
            + best_evaluation(r["evals"])
            for r in recs
        ],
    )
    return md


def report_figures(recs, by, out, maps, plans, rules=None):
    """Figures 11-17 (Figures 14-16 with the scripted controller's path where rules has it)."""
    plt = pyplot()
    fig = plt.figure(figsize=(15, 5))  # Figure 11: the maps
    for e, m in maps.items():
        draw_map(
            fig.add_subplot(
                1, 3, e, projection="3d", title=f"Env {e} (full height, 0–{m.size[2]:g} m)"
            ),
            m,
            ztop=float(m.size[2]),
            legend=True,
        )
    save_figure(fig, out, "fig11_maps")
    fig12, ax12 = plt.subplots(
        figsize=(7, 4.5)
    )  # Figures 12 and 13: the ablation's learning curves on Env 3
    fig13, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(13, 4.5))
    block = lambda c, key: c[key][: len(c[key]) // 100 * 100].reshape(
        -1, 100
    )  # blocks of 100 episodes
    for v in ABLATION:
        curves = [
            read_table(r["dir"] / "curve.csv")
            for r in by.get((3, v), [])
            if (r["dir"] / "curve.csv").is_file()
        ]
        w = [max(1, min(100, len(c["return"]))) for c in curves]
        band(
            ax12,
            [
                (c["env_steps"][k - 1 :], np.convolve(c["return"], np.ones(k) / k, "valid"))
                for c, k in zip(curves, w, strict=True)
            ],
            v,
        )
        band(ax_a, [(block(c, "env_steps")[:, -1], block(c, "success").mean(1)) for c in curves], v)
        band(
            ax_b,
            [
                (r["evals"]["env_steps"], r["evals"]["success_rate"])
                for r in by.get((3, v), [])
                if r["evals"]
            ],
            v,
        )
    n_eval = sorted({r["cfg"]["eval_episodes"] for r in recs}) or [Config.eval_episodes]
    ax12.set(
        xlabel="env steps (millions)",
        ylabel="return per training episode (mean of 100)",
        title="Fig. 12: ablation on Env 3",
    )
    shares = sorted({explore_share(r["cfg"]) for v in ABLATION for r in by.get((3, v), [])})
    starts = (
        (
            "no exploring start"
            if shares == [0.0]
            else "share with an exploring start: "
            + " or ".join(f"{100 * x:g} %" for x in shares)
            + (" (the runs differ)" if len(shares) > 1 else "")
        )
        if shares
        else "no run yet"
    )
    ax_a.set(
        title=f"Fig. 13, the paper's measure (training episodes; {starts})",
        ylabel="success per 100 episodes",
        xlabel="env steps (millions)",
    )
    ax_b.set(
        title="Fig. 13, the evaluation from the fixed start",
        xlabel="env steps (millions)",
        ylabel=f"success, {' or '.join(map(str, n_eval))} deterministic episodes",
    )
    for ax, needs in (
        (ax12, "101 training episodes"),
        (ax_a, "200 training episodes"),
        (ax_b, "two evaluations"),
    ):
        if ax.lines:
            ax.legend(fontsize=8)
        else:  # e.g. the smoke profile's runs are too short
            ax.text(
                0.5,
                0.5,
                f"no curve: no Env 3 ablation run\nwith {needs} yet",
                ha="center",
                va="center",
                transform=ax.transAxes,
                color="grey",
            )
    save_figure(fig12, out, "fig12_ablation_reward")
    save_figure(fig13, out, "fig13_ablation_success")
    for e, name in zip(
        (1, 2, 3), FIGURES[3:6], strict=True
    ):  # Figures 14-16: paths (lowest seed, first success), the optimum
        panels = (
            COMPARISON[::-1] + [RULE] * bool((rules or {}).get((e, RULE))) + ["optimal planner"]
        )
        fig = plt.figure(figsize=(5 * len(panels), 5.5))
        drawn = {"optimal planner": (dict(plans[e], success=1), "from the fixed start")}
        for v in COMPARISON:
            if by.get((e, v)):
                r = min(by[(e, v)], key=lambda r: r["seed"])
                drawn[v] = (drawn_episode(r["eval"]), f"seed {r['seed']}")
        if RULE in panels:
            drawn[RULE] = (drawn_episode(rules[(e, RULE)][0]["eval"]), "no training")
        ztop = path_ztop(
            [ep["path"] for ep, _ in drawn.values()]
        )  # one z range for the figure: no path clipped
        for i, v in enumerate(panels):
            ax = fig.add_subplot(1, len(panels), i + 1, projection="3d", title=f"{v}: no run yet")
            draw_map(ax, maps[e], ztop)
            if v not in drawn:
                continue
            ep, where = drawn[v]
            draw_path(ax, ep["path"])
            ax.set_title(
                f"{v} ({where}): {'reached the goal' if ep['success'] else 'failed'}\n"
                f"{ep['energy_J'] / 1000:.2f} kJ, {ep['flight_length']:.1f} m flown",
                fontsize=9,
            )
        save_figure(fig, out, name)
    fig, axes = plt.subplots(
        1, 2, figsize=(13, 4.5)
    )  # Figure 17: Table 5 as bars; the paper's hatched
    for ax, key, scale, k, label in (
        (axes[0], "mean_return", 1, 4, "avg reward"),
        (axes[1], "success_rate", 100, 5, "success %"),
    ):
        w = 0.8 / len(COMPARISON)  # each variant's pair of bars: the kit's, the paper's
        for j, v in enumerate(COMPARISON):
            m, lo, hi = np.array(
                [
                    stat([r["s"][key] for r in by.get((e, v), [])], scale) or (np.nan,) * 3
                    for e in (1, 2, 3)
                ]
            ).T
            x = np.arange(3) + (j - (len(COMPARISON) - 1) / 2) * w
            bar = ax.bar(
                x - w / 4,
                m,
                w / 2,
                yerr=np.nan_to_num(np.abs([m - lo, hi - m])),
                label=f"{v} (kit)",
                capsize=2,
            )
            ax.bar(
                x + w / 4,
                [paper_row(e, v)[k] or np.nan for e in (1, 2, 3)],
                w / 2,
                color=bar[0].get_facecolor(),
                alpha=0.45,
                hatch="//",
                label=f"{v} (paper)",
            )
        ax.set(
            xticks=range(3),
            xticklabels=["Env 1", "Env 2", "Env 3"],
            ylabel=label,
            title=f"Fig. 17: {label}",
        )
        if (
            key == "mean_return"
        ):  # DDPG's large negative rewards would flatten every other bar on a linear axis
            ax.set_yscale("symlog", linthresh=100)
            ax.set_title(
                "Fig. 17: avg reward (symlog axis: linear within ±100, logarithmic beyond)"
            )
        ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.08))
    save_figure(fig, out, "fig17_reward_success")
    fig, axes = plt.subplots(
        1, 4, figsize=(22, 4.5), sharey=True
    )  # learning speed: evaluation success in training
    panels = [(f"Env {e}: the comparison", e, COMPARISON) for e in (1, 2, 3)] + [
        ("Env 3: the ablation", 3, ABLATION)
    ]
    for ax, (title, e, variants) in zip(axes, panels, strict=True):
        for v in variants:
            band(
                ax,
                [
                    (r["evals"]["env_steps"], 100 * r["evals"]["success_rate"])
                    for r in by.get((e, v), [])
                    if r["evals"]
                ],
                v,
            )
        if ax.lines:
            ax.legend(fontsize=8, loc="lower right")
        else:
            ax.text(
                0.5,
                0.5,
                "no curve: no run with\ntwo evaluations yet",
                ha="center",
                va="center",
                transform=ax.transAxes,
                color="grey",
            )
        ax.axhline(100 * LEARNT, color="grey", ls=":", lw=1)
        ax.set(
            title=f"{title} (dotted: {100 * LEARNT:g} %)",
            xlabel="env steps (millions)",
            ylim=(-3, 103),
        )
    axes[0].set_ylabel(f"success %, {' or '.join(map(str, n_eval))} deterministic episodes")
    save_figure(fig, out, "fig_learning_speed")


def report(runs, out, profile=None, seeds=None, force=False):
    """Every figure and table, and out/README.md with the manifest, from the finished
    runs under runs. A missing run leaves empty cells; no runs at all, or fewer than the
    report already in out was made from (unless force), is an error."""
    if profile in ("general", "confirm", "guided"):
        make = dict(general=report_general, confirm=report_confirm, guided=report_guided)[profile]
        return make(runs, out, seeds, force)
    from env import make_map
    from planner import plan_energy_optimal

    out, t0, commit = Path(out), time.time(), git_commit()  # the commit before writing
    recs = load_grid(runs)
    check_report_out(out, runs, len(recs), force)
    out.mkdir(parents=True, exist_ok=True)
    by, rules = cells_of(recs), rule_cells(recs)
    maps = {e: make_map(e) for e in (1, 2, 3)}
    plans = {e: plan_energy_optimal(m, 0.5) for e, m in maps.items()}
    md = report_tables(recs, by, out, maps, plans, rules)
    report_figures(recs, by, out, maps, plans, rules)
    for (r,) in rules.values():
        save_rule(r, out)
    save_records(recs, out, policies=profile == "paper")
    write_report_readme(out, recs, md, profile, seeds, runs, time.time() - t0, commit)
    print(
        f"report: {len(recs)} runs -> {out}/README.md, {len(FIGURES)} figures (PNG, PDF), "
        f"{len(TABLES)} tables (MD, CSV)"
    )


def policies_line(out):
    """The report README's line on out/policies: which runs, of which seeds, and how to
    re-evaluate one."""
    runs = (
        sorted(d for d in (out / "policies").iterdir() if (d / "config.json").is_file())
        if (out / "policies").is_dir()
        else []
    )
    if not runs:
        return "no run with its model"
    seeds = sorted({json.loads((d / "config.json").read_text())["seed"] for d in runs})
    return (
        f"the runs of seed {' or '.join(map(str, seeds))} (the grid's first) with their models, of "
        f"every variant on each map it trains ({', '.join(d.name for d in runs)}): `python ippo.py "
        f"eval --run {out}/policies/{runs[0].name}` re-evaluates one"
    )


def write_report_readme(out, recs, md, profile, seeds, runs, report_s, commit):
    """out/README.md: the manifest of the runs (and the runs still missing), then every
    figure and table."""
    text = [
        "# Results: the paper's figures and tables, regenerated by the kit",
        "",
        "Written by `python -m experiments report` (the last step of `bash reproduce.sh`) from "
        "the run records alone. A cell is the mean over seeds with the 95 % "
        "bootstrap interval across seeds in brackets (none with one seed); `p` is a "
        "two-sided permutation test of the per-seed success rates against IPPO's. "
        "The paper's values stand beside ours; the kit's rewards are on another "
        "scale (the goal alone pays 800). " + RULE_TEXT,
        "",
        "## The claims ledger",
        "",
        "Each claim of the paper against the runs below (effect: the difference of the "
        "seed means; the ledger's own section has every row, with its seeds, means, p and notes):",
        "",
        md["claims_summary"],
        *manifest_lines(recs, profile, seeds, runs, report_s, commit),
    ]
    likelihoods = {}  # PPO runs with OU noise trained with another likelihood than the default
    for r in recs:
        lik = recorded_config(r["cfg"]).ou_likelihood
        if r["cfg"]["algo"] == "ppo" and r["cfg"]["ou"] and lik != Config.ou_likelihood:
            likelihoods.setdefault(lik, []).append(r["dir"].name)
    for lik, names in likelihoods.items():
        text += [
            f"**{len(names)} runs with OU noise were trained with the `{lik}` OU likelihood**, not "
            f"the default `{Config.ou_likelihood}`; their policy gradient was biased (the "
            "learning study's section 15, `results/study/README.md`, measures the difference): "
            f"{', '.join(sorted(names))}.",
            "",
        ]
    for name, title in REPORT:
        text += [
            f"## {title}",
            "",
            f"![{name}]({name}.png)" if name in FIGURES else md[name] + f"\n(`{name}.csv`)",
            "",
        ]
    text += [
        f"- `{d}/`: {what}"
        for d, what in (
            (
                "runs",
                "the run records behind every number here, without the models (config, meta, "
                "evaluation with the drawn path only, evals.csv, unseen maps; the Env 3 "
                f"ablation's curve.csv): `python -m experiments report --runs {out}/runs --out "
                "DIR` rebuilds this report from them",
            ),
            ("policies", policies_line(out)),
            ("scripted", f"the scripted controller's evaluations ({RULE}), made by this report"),
            ("study", "the learning study, its report (`study/README.md`) and records"),
        )
        if (out / d).is_dir()
    ]
    atomic_write(out / "README.md", lambda p: p.write_text("\n".join(text)))
