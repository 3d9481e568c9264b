"""experiments/front.py: the front README's verdict table and figure, from the committed runs'
ledgers (front_ledgers): the paper ledger, the general ledger's first claim, the rows against the
scripted controller, the confirmatory and guided studies' hypotheses, each claim one short line
(verdict_table) between README.md's VERDICTS marks (write_verdicts), and the verdict figure
(verdict_figure). Made from the run records alone.
"""

from collections import Counter
from pathlib import Path

import numpy as np

from ippo import HERE, fail

from .confirm import confirm_cells, confirm_claims, confirm_planned, confirm_records
from .figures import pyplot, save_figure
from .general import fresh_cells, general_claims, heldout_optima
from .guided import guided_cells_of, guided_claims, guided_planned, guided_records
from .ledger import SELECTED, ledger_rows
from .records import atomic_write, cells_of, load_grid
from .rule import RULE, paper_optima, rule_cells, rule_record

VERDICTS = (
    "<!-- the verdicts: written by `python -m experiments verdicts --readme README.md` -->",
    "<!-- /verdicts -->",
)


def front_ledgers(
    runs=HERE / "results" / "runs",
    general=HERE / "results" / "general" / "runs",
    confirm=HERE / "results" / "confirm" / "runs",
    guided=HERE / "results" / "guided" / "runs",
):
    """The ledger rows the front page shows, [(source, rows or the runs still missing)]: the paper
    ledger on the grid's runs (its rows against the scripted controller apart), the general
    ledger's first claim (IPPO against PPO on test maps; Holm over that ledger's tests), every row
    against the controller, the confirmatory study's three hypotheses and the guided comparison's
    two (Holm over each study's), a study with none before every run of its plan is in."""
    grid = load_grid(runs)
    paper = ledger_rows({**cells_of(grid), **rule_cells(grid)})
    recs = [r for r in load_grid(general) if r["heldout"]]
    rule = rule_record(
        3, recs[0]["cfg"], paper_optima(recs, 3), "test", len(recs[0]["heldout"]["maps"])
    )
    heldout_optima(recs + [rule], Path(general).parent, keep=False)  # the ones kept there
    general = ledger_rows({**fresh_cells(recs), (3, RULE): [rule]}, general_claims())
    first = general[0]["claim"]
    out = [
        ("paper", [r for r in paper if not r.get("rule")]),
        ("general", [r for r in general if r["claim"] == first]),
        ("rule", [r for r in paper + general if r.get("rule")]),
    ]
    for name, where, planned_of, records_of, cells, claims in (
        ("confirm", confirm, confirm_planned, confirm_records, confirm_cells, confirm_claims),
        ("guided", guided, guided_planned, guided_records, guided_cells_of, guided_claims),
    ):
        planned = planned_of()
        recs = (
            [r for r in records_of(where) if r["dir"].name in planned]
            if Path(where).is_dir()
            else []
        )
        if len(recs) < len(planned):
            out.append((name, f"{len(recs)} of its {len(planned)} runs are in"))
        else:
            heldout_optima(recs, Path(where).parent, keep=False)
            out.append((name, ledger_rows(cells(recs), claims())))
    return out


STUDIES = {
    "confirm": "[the confirmatory study](results/confirm/README.md) (from nothing, fresh maps)",
    "guided": "[the guided comparison](results/guided/README.md) (from the scripted controller)",
}


def short_effect(r):
    """One ledger row's number: the effect (a level: the kit's value) [95 % interval] (the
    paper's)."""
    f = lambda v: "–" if v is None or np.isnan(v) else f"{v:+.3g}"
    if r["effect"] is None:
        return "no runs"
    if r["level"]:
        value = "{:.3g} [{:.3g}, {:.3g}]".format(*(x + r["paper"] for x in r["effect"]))
        return f"{value} (paper {r['paper']:.3g})"
    paper = f" (paper {f(r['paper'])})" if r["paper"] is not None else ""
    return f"{f(r['effect'][0])} [{f(r['effect'][1])}, {f(r['effect'][2])}]{paper}"


def short_lines(source, rows):
    """The front table's lines of one source: one per claim, (claim, its verdicts on the last
    policies with the maps that have each, one number: Env 3's last policy, else the first row)."""
    if isinstance(rows, str):
        what = STUDIES[source].split("(results")[0] + f"(results/{source}/PLAN.md)"
        return [(f"{what}: every hypothesis of its plan", f"**none yet**: {rows}", "–")]
    lines = []
    for claim in dict.fromkeys(r["claim"] for r in rows):
        mine = [r for r in rows if r["claim"] == claim and not r["where"].endswith(SELECTED)]
        places = {}
        for r in mine:
            places.setdefault(r["verdict"], []).append(r["where"])
        verdict = "; ".join(
            f"**{v}**" + (f" ({', '.join(ws)})" if len(places) > 1 else "")
            for v, ws in places.items()
        )
        pick = next((r for r in mine if r["where"] == "Env 3"), mine[0])
        unit = pick["comparison"].split(": ", 1)[1]
        where = "" if len(mine) == 1 else f"{pick['where']}: "
        label = (
            f"{claim} (beyond the paper: trained on fresh maps, 100 test maps)"
            if source == "general"
            else claim
            if source == "paper"
            else f"{STUDIES[source]}: {claim}"
        )
        lines.append((label, verdict, f"{where}{unit} {short_effect(pick)}"))
    return lines


def verdict_table(**folders):
    """The front README's verdict table: one short line per claim (short_lines) of front_ledgers
    (folders: its keyword arguments), the controller's rows as one line (rule_line)."""
    rows = []
    for source, ledger in front_ledgers(**folders):
        rows += [rule_line(ledger)] if source == "rule" else short_lines(source, ledger)
    return "\n".join(
        [
            "| the paper's claim | verdict | one number: the kit's effect [95 % interval] "
            "(the paper's) |",
            "|---|---|---|",
        ]
        + [f"| {c} | {v} | {x} |" for c, v, x in rows]
    )


VERDICT_COLOURS = [  # a verdict's colour in the front figure, by its first words
    ("reproduced", "tab:green"),
    ("contradicted", "tab:red"),
    ("the paper's size ruled out", "tab:orange"),
    ("the rule does better", "tab:purple"),
    ("inconclusive", "tab:grey"),
]


def verdict_figure(ledgers, out):
    """The front figure (a forest plot): every difference the ledgers test in success points
    (left) and in relative % of energy or flight (right), on the last policies, as the kit's
    effect and its 95 % interval coloured by verdict, the paper's effect as a black cross. Levels,
    smoothness and convergence have other units: they stay in the table."""
    plt = pyplot()
    panels = {"success": [], "relative": []}
    for source, rows in ledgers:
        if isinstance(rows, str) or source == "rule":
            continue
        for r in rows:
            if r["level"] or r["effect"] is None or r["where"].endswith(SELECTED):
                continue
            unit = r["comparison"].split(": ", 1)[1]
            kind = (
                "success"
                if unit.startswith("success")
                else "relative"
                if "relative" in unit
                else None
            )
            if kind:
                tag = "" if source in ("paper", "general") else f"{source} {r['claim'][:2]}: "
                where = [w for w in ("flight", "unseen maps") if w in unit]
                where += ["test maps"] * (source != "paper")
                where += ["ablation"] * r["claim"].startswith("the ablation")
                suffix = "".join(f" ({w})" for w in where)
                label = f"{tag}{r['comparison'].split(':')[0]}{suffix}"
                panels[kind].append((label, *r["effect"], r["paper"], r["verdict"]))
    fig, axes = plt.subplots(1, 2, figsize=(13, 0.28 * max(map(len, panels.values())) + 1.6))
    for ax, (kind, items) in zip(axes, panels.items(), strict=True):
        for y, (_, effect, lo, hi, paper, verdict) in enumerate(reversed(items)):
            colour = next(c for v, c in VERDICT_COLOURS if verdict.startswith(v))
            ax.plot([lo, hi], [y, y], color=colour, lw=2.5)
            ax.plot([effect], [y], "o", color=colour, ms=5)
            if paper is not None:
                ax.plot([paper], [y], "kx", ms=6)
        ax.set_yticks(range(len(items)), [it[0] for it in reversed(items)], fontsize=7)
        ax.axvline(0, color="black", lw=0.6)
        ax.set_xlabel(
            "success, points (the kit's effect, 95 % interval)"
            if kind == "success"
            else "energy or flight, relative % (the kit's effect, 95 % interval)"
        )
    for v, c in VERDICT_COLOURS:
        axes[0].plot([], [], color=c, lw=2.5, label=v)
    axes[0].plot([], [], "kx", label="the paper's effect")
    axes[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_figure(fig, Path(out), "fig_verdicts")


def rule_line(rows):
    """The front table's one row on the scripted controller, from the ledgers' rows against it
    (paper maps, test maps): how many rows have each verdict, and two numbers: energy on Env 3's
    paper map, IPPO's and PPO's."""
    counts = Counter(r["verdict"] for r in rows)
    pick = lambda v, label: next(
        (r for r in rows if r["comparison"].startswith(f"{v} − {RULE}, Env 3: {label}")), None
    )
    cell = lambda r: "–" if r is None else "{:+.3g} [{:+.3g}, {:+.3g}]".format(*r["effect"])
    numbers = [
        f"{what}: " + ", ".join(f"{v} {cell(pick(v, label))}" for v in ("IPPO", "PPO"))
        for what, label in (("energy, relative % (Env 3)", "energy, relative %"),)
    ]
    return (
        "a learned policy beats the scripted controller: same inputs, no training "
        "(beyond the paper)",
        "; ".join(f"**{v}** ({n} of {len(rows)} rows)" for v, n in counts.items()),
        "; ".join(numbers),
    )


def write_verdicts(readme, table=None, figure=HERE / "results"):
    """Put verdict_table (or table) between readme's VERDICTS marks, through a temporary file;
    without table, also draw the front figure (verdict_figure) into figure."""
    text = Path(readme).read_text()
    if not all(m in text for m in VERDICTS):
        fail(f"{readme} has no verdict table's marks ({VERDICTS[0]} ... {VERDICTS[1]})")
    head, rest = text.split(VERDICTS[0], 1)
    new = (
        head
        + VERDICTS[0]
        + "\n"
        + (table or verdict_table())
        + "\n"
        + VERDICTS[1]
        + rest.split(VERDICTS[1], 1)[1]
    )
    atomic_write(Path(readme), lambda p: p.write_text(new))
    if table is None:
        verdict_figure(front_ledgers(), figure)
