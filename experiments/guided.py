"""experiments/guided.py: the guided comparison (results/guided/PLAN.md): IPPO against PPO where
learning starts from the scripted controller (the learning study's section 23, `residual`);
`python -m experiments report --profile guided`. Its two hypotheses (guided_claims) with the plan's
smallest effects of interest (guided_verdict), the rows against the controller itself, its
tables, figure and report, withheld until every planned run is in. Made from the run records
alone.
"""

import time
from pathlib import Path

import numpy as np

from ippo import HERE, fail
from runs import git_commit

from .confirm import (
    TEST_RATIO,
    TEST_SUCCESS,
    missing_entry,
    seeds_table,
    withheld,
    write_plan_report,
)
from .figures import pyplot, save_figure
from .general import heldout_optima, heldout_ratio, heldout_success, heldout_value, runs_of
from .ledger import ALPHA, CEILING, ledger_rows, ledger_summary_md, ledger_table_rows
from .profiles import CONFIRM, GUIDED, GUIDED_MAPS, GUIDED_OTHER_SEEDS, PROFILES, grid
from .records import (
    check_report_out,
    load_grid,
    manifest_lines,
    save_records,
    write_table,
)
from .rule import RULE, paper_optima, rule_record, save_rule
from .statistics import stat

GUIDED_SESOI = (2.0, 3.0)  # the plan's smallest effects of interest: G1 points, G2 % of PPO's
GUIDED_LOG = [
    (
        "The paper's claims take the ledger's ceiling rule: where IPPO and PPO both succeed in at "
        f"least {CEILING:g} % of the test maps, G1's difference is not called reproduced or "
        "contradicted (the plan's list of ledger words leaves the rule out).",
        "The plan says the claims go to the ledger, and the ledger has the rule. The plan's own "
        "verdict (IPPO better, worse, equivalent or inconclusive) does not use it.",
    ),
]


def guided_claims():
    """G1 and G2 of the plan as ledger_claims: IPPO against PPO with the residual on the controller,
    64 training maps of Env 3's class, 1,000 test maps; the paper's effect is its smallest (Tables
    4-5: +9.0 points, Env 1; -33 %, Env 2)."""
    success, ratio = TEST_SUCCESS, TEST_RATIO
    row = lambda metric, paper: [("the residual, 64 maps", 3, "IPPO", "PPO", metric, paper)]
    return [
        ("G1: IPPO succeeds more often than PPO (Table 5)", row(success, 9.0)),
        ("G2: IPPO needs less energy than PPO (Table 4)", row(ratio, -33.0)),
    ]


def guided_rule_claims(e):
    """Exploratory: each variant against the controller on the same test maps of class e."""
    success, ratio = TEST_SUCCESS, TEST_RATIO
    return [
        (f"{v} against the scripted controller, {what}", [("test maps", e, v, RULE, metric, None)])
        for v in GUIDED
        for what, metric in (("success", success), ("energy", ratio))
    ]


def guided_verdict(row, sesoi):
    """The plan's verdict on one primary row: IPPO better or worse (Holm p < ALPHA, by the sign on
    the endpoint's good side), equivalent (not significant, the interval inside +- sesoi), else
    inconclusive."""
    if row["effect"] is None or np.isnan(row["effect"][1]):
        return "inconclusive (no interval)"
    effect, lo, hi = row["effect"]
    if row["holm_p"] < ALPHA:
        return "IPPO better" if effect * row["sign"] > 0 else "IPPO worse"
    return "equivalent" if -sesoi < lo and hi < sesoi else "inconclusive"


def guided_planned():
    """The names of the runs the plan trains: grid("guided")'s on Env 3's class."""
    return {name for name, kw in grid("guided") if kw["env"] == 3}


def guided_records(runs):
    """The finished runs under runs of the profile (grid("guided")), with their test-map
    evaluation."""
    names = {name for name, _ in grid("guided")}
    return [r for r in load_grid(runs) if r["heldout"] and r["dir"].name in names]


def guided_cells_of(recs):
    """{(class, variant): runs} of the profile's records."""
    return {(e, v): runs_of(recs, v, e, "64") for e in (3, 1, 2) for v in GUIDED}


def guided_tables(recs, out, rules):
    """The comparison's tables {name: Markdown}, and the primary rows (ledger_rows of
    guided_claims; Holm over G1 and G2): rules {class: rule_record on its test maps}."""
    cells = guided_cells_of(recs)
    rows = ledger_rows(cells, guided_claims())
    for r, sesoi in zip(rows, GUIDED_SESOI, strict=True):
        r["plan_verdict"] = guided_verdict(r, sesoi)
    md = {"guided_summary": ledger_summary_md(rows)}
    md["guided_primary"] = write_table(
        out,
        "guided_primary",
        [
            "hypothesis",
            "endpoint",
            "seeds",
            "mean (IPPO)",
            "mean (PPO)",
            "effect [95 % interval]",
            "the paper's smallest effect",
            "p (permutation)",
            "Holm p (2 tests)",
            "smallest effect of interest (either way)",
            "the plan's verdict",
            "the ledger's verdict on the paper's claim",
        ],
        [
            (*t[:9], sesoi, r["plan_verdict"], t[9])
            for r, t, sesoi in zip(rows, ledger_table_rows(rows), GUIDED_SESOI, strict=True)
        ],
        3,
    )
    by_rule = {**cells, **{(e, RULE): [r] for e, r in rules.items()}}
    classes = [e for e in (3, 1, 2) if e in rules and any(cells[e, v] for v in GUIDED)]
    against = ledger_rows(by_rule, [c for e in classes for c in guided_rule_claims(e)])
    md["guided_rule"] = write_table(
        out,
        "guided_rule",
        [
            "claim",
            "comparison",
            "seeds",
            "mean (learned)",
            "the controller",
            "effect [95 % interval]",
            "verdict",
        ],
        [
            (r["claim"], r["comparison"], r["seeds"], *r["means"][:2], r["effect"], r["verdict"])
            for r in against
        ],
        3,
    )
    held = lambda runs, f: stat([f(r) for r in runs])
    endpoints = lambda runs: [
        held(runs, f)
        for f in (
            heldout_success,
            heldout_ratio,
            lambda r: heldout_value(r, "success_mean_flight_length"),
        )
    ]
    md["guided_variants"] = write_table(
        out,
        "guided_variants",
        [
            "variant (the residual, 64 training maps)",
            "class",
            "seeds",
            "test maps",
            "success %",
            "energy / optimum (successes)",
            "flight m per successful episode",
            "wall time min",
        ],
        [
            (
                v,
                e,
                len(runs),
                GUIDED_MAPS[e],
                *endpoints(runs),
                held(runs, lambda r: r["meta"]["wall_time_s"] / 60),
            )
            for (e, v), runs in cells.items()
            if runs
        ]
        + [
            (f"{RULE} (no training)", e, "–", GUIDED_MAPS[e], *endpoints([r]), "–")
            for e, r in sorted(rules.items(), key=lambda k: (k[0] != 3, k[0]))
        ],
        2,
    )
    md["guided_seeds"] = seeds_table(out, "guided_seeds", cells, GUIDED)
    return md, rows


def guided_figure(recs, out, rule, scratch=()):
    """Left: each seed's G1 and G2 endpoints, the controller's value as a line. Right: the Pareto
    plane on the same 1,000 test maps of Env 3's class: every run learning from the controller,
    every run of the confirmatory study (learning from nothing, scratch), the controller and the
    lattice optimum (1)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    cells = {v: runs_of(recs, v, 3, "64") for v in GUIDED}
    for ax, (f, label) in zip(
        axes[:2],
        (
            (heldout_success, "success % on 1,000 test maps"),
            (heldout_ratio, "energy / each episode's optimum (successes)"),
        ),
        strict=True,
    ):
        for i, v in enumerate(GUIDED):
            x = sorted(y for r in cells[v] if (y := f(r)) is not None)
            ax.plot(
                i + np.linspace(-0.15, 0.15, len(x)) if len(x) > 1 else [i] * len(x),
                x,
                "o",
                alpha=0.6,
            )
            if x:
                ax.hlines(np.mean(x), i - 0.3, i + 0.3, color="black")
        if f(rule) is not None:  # (no success: no ratio)
            ax.axhline(f(rule), color="grey", ls="--", label=f"{RULE}")
        ax.set(
            xticks=range(len(GUIDED)),
            xticklabels=GUIDED,
            ylabel=label,
            title="the residual: one point per seed (bar: mean)",
        )
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    ax = axes[2]
    for runs, marker, how in ((cells, "o", "from the controller"), (scratch, "x", "from nothing")):
        for v, rs in runs.items():
            pts = [(heldout_ratio(r), heldout_success(r)) for r in rs if heldout_ratio(r)]
            ax.plot(
                [p[0] for p in pts], [p[1] for p in pts], marker, alpha=0.6, label=f"{v}, {how}"
            )
    if heldout_ratio(rule) is not None:
        ax.plot([heldout_ratio(rule)], [heldout_success(rule)], "k*", ms=12, label=RULE)
    ax.axvline(1.0, color="grey", lw=0.8, label="the lattice optimum")
    ax.set(
        xlabel="energy / each episode's optimum (successes)",
        ylabel="success %",
        title="every policy on the same 1,000 test maps",
    )
    ax.legend(fontsize=6)
    save_figure(fig, out, "fig_guided")


GUIDED_REPORT = [
    ("guided_summary", "G1 and G2: the verdicts"),
    ("guided_primary", "G1 and G2, every number"),
    ("fig_guided", "Every seed, and every policy on the Pareto plane"),
    ("guided_rule", "Exploratory: each variant against the scripted controller"),
    ("guided_variants", "Exploratory: the variants on the test maps of every class"),
    ("guided_seeds", "Exploratory: each seed's endpoints"),
]


def report_guided(
    runs, out, seeds=None, force=False, scratch=HERE / "results" / "confirm" / "runs"
):
    """The guided comparison's report in out, as results/guided/PLAN.md sets it out: G1 and G2
    (Holm over them), whether the plan was followed (GUIDED_LOG, and the runs it names that are
    missing), the exploratory tables (against the controller, the other classes) and the figure
    (scratch: the confirmatory study's records, drawn beside), the test maps' optima (planned once,
    kept in out/heldout_optima.csv) and the run records (out/runs)."""
    if seeds not in (None, PROFILES["guided"]["seeds"]):
        fail(
            f"--seeds: the guided comparison's plan fixes its seeds "
            f"({PROFILES['guided']['seeds']}), got {seeds}"
        )
    out, t0, commit = Path(out), time.time(), git_commit()
    recs = guided_records(runs)
    check_report_out(out, runs, len(recs), force)
    out.mkdir(parents=True, exist_ok=True)
    planned, first = guided_planned(), PROFILES["guided"]["first_seed"]
    missing = sorted(planned - {r["dir"].name for r in recs})
    save_records(recs, out)
    if missing:
        rows, md = [], withheld(GUIDED_REPORT)
    else:
        rules = {}
        for e in sorted({r["env"] for r in recs}):
            like = next(r for r in recs if r["env"] == e)
            rules[e] = rule_record(
                e,
                like["cfg"],
                paper_optima(recs, e) if e == 3 else None,
                "test",
                len(like["heldout"]["maps"]),
            )
        heldout_optima(recs + list(rules.values()), out)
        md, rows = guided_tables(recs, out, rules)
        old = [r for r in load_grid(scratch) if r["heldout"]] if Path(scratch).is_dir() else []
        heldout_optima(old, Path(scratch).parent, keep=False)
        guided_figure(recs, out, rules[3], {v: runs_of(old, v, 3, "fresh") for v in CONFIRM})
        for r in rules.values():
            save_rule(r, out)
    log = GUIDED_LOG + missing_entry(
        missing,
        planned,
        "The comparison has not finished: the next `bash reproduce.sh --profile guided` "
        "resumes it.",
    )
    n = PROFILES["guided"]["seeds"]
    write_plan_report(
        out,
        "# The guided comparison: IPPO against PPO where learning starts from the scripted "
        "controller",
        "Written by `python -m experiments report --profile guided` from the run records alone, "
        "following [the plan](PLAN.md), which was committed before the comparison's first run. "
        "IPPO and PPO learn a correction to the scripted controller's actions (`--guide residual "
        "--log-std-init -3`, the learning study's section 23) on the first 64 training maps of "
        f"Env 3's class (500,000 env steps, seeds {first}–{first + n - 1}) and are tested on the "
        "class's first 1,000 test maps (map seeds 20,000–20,999), one episode each, the last "
        "policy of each run. Each endpoint is one value per seed; each test is a two-sided "
        "permutation test of the seed means, with Holm's correction over G1 and G2. Everything "
        f"against the scripted controller ({RULE}) and on Env 1 and Env 2's classes "
        f"(seeds {first}–{first + GUIDED_OTHER_SEEDS - 1}, 100 test maps) is exploratory.",
        manifest_lines(recs, "guided", seeds, runs, time.time() - t0, commit),
        log,
        [],
        GUIDED_REPORT,
        md,
        missing,
        "evaluations",
    )
    print(f"report: {len(recs)} runs -> {out}/README.md")
    return rows
