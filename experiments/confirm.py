"""experiments/confirm.py: the confirmatory study (beyond the paper): results/confirm/PLAN.md,
followed as written (every departure logged in CONFIRM_LOG and CONFIRM_RERUNS); IPPO, PPO and
PPO_GRU on fresh maps of Env 3's class, tested on its test maps; `python -m experiments report
--profile confirm`. Its three hypotheses (confirm_claims, on the test-map endpoints TEST_SUCCESS
and TEST_RATIO, which the guided comparison shares) are tested with Holm over the study's tests,
and withheld until every planned run is in. Made from the run records alone.
"""

import time
from pathlib import Path

import numpy as np

from ippo import fail
from runs import git_commit

from .figures import band, pyplot, save_figure
from .general import heldout_optima, heldout_ratio, heldout_success, heldout_value, runs_of
from .ledger import ledger_rows, ledger_summary_md, ledger_table_rows
from .measures import TEST_MAP_SPEED_COLUMNS, learning_speed_rows
from .profiles import CONFIRM, PROFILES, grid
from .records import (
    atomic_write,
    check_report_out,
    load_grid,
    manifest_lines,
    save_records,
    write_table,
)
from .rule import RULE, paper_optima, rule_record, save_rule
from .statistics import stat

# every way the study departs from its plan, with the reason (the report prints them all)
CONFIRM_LOG = [
    (
        'The exploratory learning speed ("env steps to 90 % on the validation maps") is '
        "measured on the test maps.",
        "The plan's design has the evaluations during training on the test maps (`--heldout "
        "test`), and no run evaluates on validation maps; the curves choose nothing, so the "
        "primary tests are untouched.",
    ),
    (
        "The verdicts keep the ledger's ceiling rule: where both sides succeed in at least 97 % a "
        "difference is not called reproduced or contradicted "
        "(the plan's list of verdicts leaves the rule out).",
        "The plan says the verdicts are the ledger's, and the ledger has the rule; it can only "
        "apply where both sides are at the ceiling, which the plan's design "
        "(a 90 % baseline) does not expect.",
    ),
]

# the plan: "a run that fails to finish is rerun with the same seed and command", logged here
CONFIRM_RERUNS = [
    (
        "IPPO-e3-mfresh-s210",
        "stopped at about 100,000 env steps when the machine was needed for other work (SIGTERM "
        "to reproduce.sh, which keeps nothing of a run cut off); "
        "the resumed study trains it again from the start",
    ),
    (
        "PPO_GRU-e3-mfresh-s210",
        "stopped at its start in the same way; the resumed study trains it again from the start",
    ),
]


# The test-map endpoints of the confirmatory and guided studies, as ledger_claims' metrics:
# (label, value of a run, the paper's direction, a success rate, relative)
TEST_SUCCESS = ("success % on test maps", heldout_success, +1, True, False)
TEST_RATIO = ("energy / optimum (successes), relative %", heldout_ratio, -1, False, True)


def confirm_claims():
    """The plan's three primary hypotheses, as ledger_claims: on fresh maps of Env 3's class, tested
    on 1,000 test maps; the paper's effect is its smallest (Tables 4-5: +9.0 points, Env 1; -33 %,
    Env 2; Fig. 13: +5 points), the smallest effect of interest the plan's (CONFIRM_SESOI)."""
    success, ratio = TEST_SUCCESS, TEST_RATIO
    row = lambda a, b, metric, paper: [("fresh maps", 3, a, b, metric, paper)]
    return [
        ("H1: IPPO succeeds more often than PPO (Table 5)", row("IPPO", "PPO", success, 9.0)),
        ("H2: IPPO needs less energy than PPO (Table 4)", row("IPPO", "PPO", ratio, -33.0)),
        (
            "H3: the GRU alone makes PPO succeed more often (Figs. 12–13)",
            row("PPO_GRU", "PPO", success, 5.0),
        ),
    ]


CONFIRM_SESOI = (
    5.0,
    -20.0,
    5.0,
)  # the plan's smallest effects of interest of H1-H3, in the endpoints' units


def confirm_cells(recs):
    """{(3, variant): runs} of CONFIRM's variants, trained on fresh maps of Env 3's class."""
    return {(3, v): runs_of(recs, v, 3, "fresh") for v in CONFIRM}


def confirm_planned():
    """The names of the runs the plan trains (grid("confirm"))."""
    return {name for name, _ in grid("confirm")}


def seeds_table(out, name, cells, variants):
    """A study's table of each seed's test-map endpoints (success %, energy ratio, successes) for
    variants, on Env 3's class of cells {(3, variant): runs}; returns its Markdown."""
    fmt = lambda x: "–" if x is None else f"{x:.3g}"
    return write_table(
        out,
        name,
        [
            "variant",
            "seed",
            "success % on test maps",
            "energy / optimum (successes)",
            "successful test episodes",
        ],
        [
            (
                r["variant"],
                r["seed"],
                fmt(heldout_success(r)),
                fmt(heldout_ratio(r)),
                sum(e["success"] for e in r["heldout"]["episodes"]),
            )
            for v in variants
            for r in sorted(cells[3, v], key=lambda r: r["seed"])
        ],
    )


def confirm_tables(recs, out, rule=None):
    """The confirmatory study's tables: {name: Markdown}; the primary rows are ledger_rows of
    confirm_claims; rule (rule_record on the same test maps) adds the scripted controller's row to
    the exploratory variants' table."""
    cells = confirm_cells(recs)
    rows = ledger_rows(cells, confirm_claims())
    md = {"confirm_summary": ledger_summary_md(rows)}
    excludes = lambda r, sesoi: (
        "–"
        if r["effect"] is None or np.isnan(r["effect"][1])
        else "yes"
        if not r["effect"][1] <= sesoi <= r["effect"][2]
        else "no"
    )
    md["confirm_primary"] = write_table(
        out,
        "confirm_primary",
        [
            "hypothesis",
            "endpoint",
            "seeds",
            "mean (first)",
            "mean (second)",
            "effect [95 % interval]",
            "the paper's smallest effect",
            "smallest effect of interest",
            "interval excludes it",
            "p (permutation)",
            "Holm p (3 tests)",
            "verdict",
            "note",
        ],
        [
            (*t[:7], sesoi, excludes(r, sesoi), *t[7:])
            for r, t, sesoi in zip(rows, ledger_table_rows(rows), CONFIRM_SESOI, strict=True)
        ],
        3,
    )
    held = lambda runs, f: stat([f(r) for r in runs])
    endpoints = lambda runs: [
        held(runs, f)
        for f in (
            heldout_success,
            heldout_ratio,
            lambda r: heldout_value(r, "mean_flight_length"),
            lambda r: heldout_value(r, "mean_smoothness"),
            lambda r: 100 * r["s"]["success_rate"],
        )
    ]
    md["confirm_variants"] = write_table(
        out,
        "confirm_variants",
        [
            "variant (fresh maps, Env 3's class)",
            "seeds",
            "success % on 1,000 test maps",
            "energy / optimum (successes)",
            "flight m per test episode",
            "smoothness",
            "success % on the paper map",
            "wall time min",
        ],
        [
            (v, len(runs), *endpoints(runs), held(runs, lambda r: r["meta"]["wall_time_s"] / 60))
            for (_, v), runs in cells.items()
        ]
        + [
            (
                f"{RULE} (no training; exploratory, not in the plan)",
                "–",
                *endpoints([rule]),
                "–",
            )
        ]
        * bool(rule),
        2,
    )
    md["confirm_speed"] = write_table(
        out,
        "confirm_speed",
        TEST_MAP_SPEED_COLUMNS,
        learning_speed_rows(cells),
        3,
    )
    md["confirm_seeds"] = seeds_table(out, "confirm_seeds", cells, CONFIRM)
    return md, rows


def confirm_figure(recs, out):
    """Each seed's primary endpoints (H1-H3), and the test-map success during training."""
    plt, cells = pyplot(), confirm_cells(recs)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, (f, label) in zip(
        axes,
        (
            (heldout_success, "success % on 1,000 test maps"),
            (heldout_ratio, "energy / each episode's optimum (successes)"),
        ),
        strict=False,
    ):
        for i, v in enumerate(CONFIRM):
            x = [y for r in cells[3, v] if (y := f(r)) is not None]
            ax.plot(
                i + np.linspace(-0.15, 0.15, len(x)) if len(x) > 1 else [i] * len(x),
                sorted(x),
                "o",
                alpha=0.6,
            )
            if x:
                ax.hlines(np.mean(x), i - 0.3, i + 0.3, color="black")
        ax.set(
            xticks=range(len(CONFIRM)),
            xticklabels=CONFIRM,
            ylabel=label,
            title="one point per seed (bar: mean)",
        )
    for v in CONFIRM:
        band(
            axes[2],
            [
                (r["evals"]["env_steps"], 100 * r["evals"]["success_rate"])
                for r in cells[3, v]
                if r["evals"]
            ],
            v,
        )
    axes[2].set(
        xlabel="env steps (millions)",
        ylabel="success % on 1,000 test maps",
        ylim=(-3, 103),
        title="during training (band: worst to best seed)",
    )
    if axes[2].get_legend_handles_labels()[0]:
        axes[2].legend(fontsize=8)
    save_figure(fig, out, "fig_confirm")


CONFIRM_REPORT = [
    ("confirm_summary", "The primary hypotheses: verdicts"),
    ("confirm_primary", "The primary hypotheses, every number"),
    ("fig_confirm", "Every seed"),
    ("confirm_variants", "Exploratory: the variants on the test maps"),
    ("confirm_speed", "Exploratory: learning speed on the test maps"),
    ("confirm_seeds", "Exploratory: each seed's endpoints"),
]


def withheld(sections):
    """Each section's text while some of the plan's runs are missing: nothing is computed from the
    records before all are in (a plan fixes its number of seeds)."""
    return {
        name: "Withheld until all of the plan's runs are in (the plan fixes the number of "
        "seeds; nothing is computed from the records before)."
        for name, _ in sections
    }


def missing_entry(missing, planned, resume):
    """The deviation log's entry for the plan's runs that are missing ([] when none): how many, the
    first four, and resume (how the study goes on)."""
    if not missing:
        return []
    more = " ..." if len(missing) > 4 else ""
    return [
        (
            f"{len(missing)} of the plan's {len(planned)} runs are missing "
            f"({', '.join(missing[:4])}{more}).",
            resume,
        )
    ]


def write_plan_report(out, title, intro, manifest, log, reruns, sections, md, missing, evaluated):
    """out/README.md of a study that follows a committed plan (the confirmatory study, the guided
    comparison): title, intro, the manifest, "Was the plan followed?" with each logged deviation
    and reruns (lines), each of sections (figures only once every run is in, text from md), and
    what the folder holds; evaluated: "evaluation" or "evaluations" of the scripted controller."""
    text = [title, "", intro, "", *manifest, "", "## Was the plan followed?", ""]
    text += ["Yes, except as logged here:" if log else "Yes: no deviation.", ""]
    text += [f"- {what} *Why:* {why}" for what, why in log] + [""] + reruns
    for name, heading in sections:
        figure = name.startswith("fig") and not missing
        text += [f"## {heading}", "", f"![{name}]({name}.png)" if figure else md[name], ""]
    text += [
        "- `runs/`: the run records behind every number here, without the models; `heldout.json` "
        "with each episode's start instead of its path. `heldout_optima.csv`: "
        "the optimum of every test episode."
    ]
    if not missing:
        text += [
            f"- `scripted/`: the scripted controller's {evaluated} ({RULE}), made by this report."
        ]
    atomic_write(Path(out) / "README.md", lambda p: p.write_text("\n".join(text)))


def confirm_records(runs):
    """The finished runs under runs that the plan names (grid("confirm")), with their
    test-map evaluation."""
    planned = confirm_planned()
    return [r for r in load_grid(runs) if r["heldout"] and r["dir"].name in planned]


def report_confirm(runs, out, seeds=None, force=False):
    """The confirmatory study's report in out, as results/confirm/PLAN.md sets it out: the three
    primary tests (Holm over them), whether the plan was followed (CONFIRM_LOG, and the runs the
    plan names that are missing), the exploratory tables and figure, the test maps' optima (planned
    once, kept in out/heldout_optima.csv) and the run records (out/runs)."""
    if seeds not in (None, PROFILES["confirm"]["seeds"]):
        fail(
            "--seeds: the confirmatory study's plan fixes its seeds "
            f"({PROFILES['confirm']['seeds']}), got {seeds}"
        )
    out, t0, commit = Path(out), time.time(), git_commit()
    recs = confirm_records(runs)
    check_report_out(out, runs, len(recs), force)
    out.mkdir(parents=True, exist_ok=True)
    planned, first = confirm_planned(), PROFILES["confirm"]["first_seed"]
    missing = sorted(planned - {r["dir"].name for r in recs})
    save_records(
        recs, out
    )  # kept whole, so that the study resumes from them; nothing below reads them early
    if missing:  # the plan fixes the seeds: no table, figure or test before every run is in
        rows, md = [], withheld(CONFIRM_REPORT)
    else:
        rule = rule_record(
            3, recs[0]["cfg"], paper_optima(recs, 3), "test", len(recs[0]["heldout"]["maps"])
        )
        heldout_optima(recs + [rule], out)
        md, rows = confirm_tables(recs, out, rule)
        confirm_figure(recs, out)
        save_rule(rule, out)
    log = CONFIRM_LOG + missing_entry(
        missing,
        planned,
        "The study has not finished: the next `bash reproduce.sh --profile confirm` "
        "resumes it (copy `runs/` here to `runs/confirm/` first).",
    )
    reruns = [
        "Runs that did not finish and were rerun with the same seed and command, "
        "as the plan provides:",
        "",
        *(f"- `{run}`: {why}" for run, why in CONFIRM_RERUNS),
        "",
    ]
    write_plan_report(
        out,
        "# The confirmatory study: three of the paper's claims where success is not at the ceiling",
        "Written by `python -m experiments report --profile confirm` from the run records alone, "
        "following [the plan](PLAN.md), which was committed before the study's first run. IPPO, "
        "PPO and PPO_GRU are trained on fresh maps of Env 3's class (500,000 env steps, seeds "
        f"{first}–{first + PROFILES['confirm']['seeds'] - 1}) and tested on the class's first "
        "1,000 test maps (map seeds 20,000–20,999), one episode each; the last policy of each "
        "run. Each endpoint is one value per seed; each test is a two-sided permutation test of "
        "the seed means, with Holm's correction over the three primary tests. The "
        "scripted controller's row (" + RULE + ") is exploratory: the plan "
        "does not name it.",
        manifest_lines(recs, "confirm", seeds, runs, time.time() - t0, commit),
        log,
        reruns if CONFIRM_RERUNS else [],
        CONFIRM_REPORT,
        md,
        missing,
        "evaluation",
    )
    print(f"report: {len(recs)} runs -> {out}/README.md")
    return rows
