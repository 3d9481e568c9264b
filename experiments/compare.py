"""experiments/compare.py: two trainings of one grid side by side, say the committed grid and the
same grid trained again on another machine or at another commit. compare_grids reads the run
records under two folders and writes, as Markdown: each grid's budgets, commits, CPU kernels and
wall times, and whether each cell of both was trained alike but for its seeds; how many of the
seeds both trained evaluate alike; each cell's seed means (success %, energy over the optimum,
return) with the 95 % interval of their difference and a permutation p; and each row of the paper
grid's claims ledger as each grid's records give it (the same ledger code for both), its verdict
unchanged or not (its qualifier in brackets aside).

On another machine a seed's numbers can differ from its first update on (other CPU kernels, other
last bits), and where they do the two grids' seeds are independent draws of the same training:
the cells compare seed means, never a seed with itself, and of the cells with seeds enough for
p < 0.05 about one in twenty is there by chance alone (no correction: this is a check, not a
claim). Where a seed evaluates alike in both grids (the kernels a variant uses can agree to the
bit on two machines), its two runs are one draw twice; the test, which takes the grids as
independent, is then conservative (equal values only push p up).
"""

from collections import Counter
from dataclasses import asdict

import numpy as np

from runs import recorded_config

from .jobs import MACHINE
from .ledger import ledger_rows
from .records import cell_text, cells_of, load_grid, wall_times
from .rule import rule_cells
from .statistics import bootstrap_diff_ci, permutation_p, smallest_p

# what a cell compares: (label, the run's value or None, decimals)
CELL_METRICS = (
    ("success %", lambda r: 100 * r["s"]["success_rate"], 1),
    ("energy / optimum, successful episodes", lambda r: r["s"].get("success_mean_energy_ratio"), 3),
    ("return", lambda r: r["s"]["mean_return"], 1),
)


def grid_line(name, recs):
    """One row of the two grids' table: runs, budgets, commits, kernels, population sizes, wall
    times."""
    metas = [r["meta"] for r in recs]
    run_s, span, busy = wall_times(metas)
    sizes = Counter(len(m.get("population", [None])) for m in metas)  # a lone run: 1
    kernels = sorted({str(m.get("cpu_capability", "not recorded")) for m in metas})
    commits = sorted({str(m["git_commit"])[:10] for m in metas})
    budgets = sorted({r["cfg"]["steps"] for r in recs})
    return (
        f"| {name} | {len(recs)} | {', '.join(f'{b:,}' for b in budgets)} | {', '.join(commits)} "
        f"| {', '.join(kernels)} | {', '.join(f'{k}: {n}' for k, n in sorted(sizes.items()))} | "
        f"{run_s / 3600:.2f} h | {span / 3600:.2f} h | {busy / 3600:.2f} h |"
    )


def settings_of(cells):
    """{cell: {setting: the values its runs were trained with, sorted}}, every setting but the
    seed and the machine's (MACHINE); a setting a record lacks counts as its default."""
    drop, settings = MACHINE | {"seed"}, {}
    for key, runs in cells.items():
        values = {}
        for r in runs:
            for k, v in asdict(recorded_config(r["cfg"])).items():
                if k not in drop:
                    values.setdefault(k, set()).add(repr(v))
        settings[key] = {k: sorted(v) for k, v in values.items()}
    return settings


def settings_lines(old, new, old_name, new_name):
    """Whether each cell of both grids was trained alike, but for its seeds: a line, and one per
    cell trained otherwise with (up to three of) the settings that differ."""
    a, b = settings_of(old), settings_of(new)
    other = []
    for key in sorted(set(a) & set(b)):
        x, y = a[key], b[key]
        diff = [
            f"{k} {' or '.join(x[k])} in {old_name}, {' or '.join(y[k])} in {new_name}"
            for k in x
            if x[k] != y[k]
        ]
        if diff:
            other.append(f"- Env {key[0]}, {key[1]}: " + "; ".join(diff[:3]))
    if not other:
        return ["Each cell of both grids was trained alike but for its seeds.", ""]
    n = len(set(a) & set(b))
    return [
        f"**Trained otherwise**, {len(other)} of the {n} cells both grids have (not alike):",
        *other,
        "",
    ]


def evaluates_alike(a, b, rel=1e-9):
    """Whether two runs' final evaluations are the same as far as their records tell: the same
    success rate and, episode by episode, the same success and steps at the same energy (to
    rel): the same policy, to what its evaluation shows."""
    x, y = a["eval"]["episodes"], b["eval"]["episodes"]
    return (
        a["s"]["success_rate"] == b["s"]["success_rate"]
        and len(x) == len(y)
        and all(
            p["success"] == q["success"]
            and p["steps"] == q["steps"]
            and abs(p["energy_J"] - q["energy_J"]) <= rel * max(1.0, abs(p["energy_J"]))
            for p, q in zip(x, y, strict=True)
        )
    )


def alike_rows(old, new):
    """A row per cell both grids have: the seeds both trained and how many of them evaluate
    alike (evaluates_alike); with the totals of both."""
    rows, both, alike = [], 0, 0
    for key in sorted(set(old) & set(new)):
        a, b = ({r["seed"]: r for r in g[key]} for g in (old, new))
        seeds = sorted(set(a) & set(b))
        n = sum(evaluates_alike(a[s], b[s]) for s in seeds)
        rows.append(f"| Env {key[0]} | {key[1]} | {len(seeds)} | {n} |")
        both, alike = both + len(seeds), alike + n
    return rows, both, alike


def cell_rows(old, new, value, digits):
    """A metric's table rows, one per cell either grid has: the seeds with a value, the seed
    means, their difference (new - old) with its 95 % bootstrap interval, the permutation p; the
    number of cells a permutation test can put below 0.05, and of those that are."""
    rows, testable, low = [], 0, 0
    for e, v in sorted(set(old) | set(new)):
        x = [
            np.array([y for r in g.get((e, v), []) if (y := value(r)) is not None], float)
            for g in (old, new)
        ]
        m = [float(a.mean()) if len(a) else None for a in x]
        both = None not in m
        diff = (m[1] - m[0],) + bootstrap_diff_ci(x[1], x[0]) if both else None
        p = permutation_p(x[1], x[0]) if both else np.nan
        testable += both and smallest_p(len(x[0]), len(x[1])) < 0.05
        low += bool(p < 0.05)
        rows.append(
            f"| Env {e} | {v} | {len(x[0])}, {len(x[1])} | {cell_text(m[0], digits)} | "
            f"{cell_text(m[1], digits)} | {cell_text(diff, digits)} | {cell_text(p, 3)} |"
        )
    return rows, testable, low


def verdict_head(verdict):
    """A ledger verdict without its qualifier in brackets ("inconclusive (at the ceiling: ...)"
    is inconclusive): what compare counts as the verdict."""
    return verdict.split(" (")[0]


def compare_grids(old_runs, new_runs, old_name="old", new_name="new"):
    """The comparison of the grids under old_runs and new_runs as Markdown lines (see the
    module's docstring; the paper grid's ledger); old_name and new_name head their columns."""
    old, new = load_grid(old_runs), load_grid(new_runs)
    cells = [cells_of(g) for g in (old, new)]
    lines = [
        f"# {new_name} beside {old_name}",
        "",
        f"Written by `python -m experiments compare` from the run records under {old_runs} "
        f"({old_name}) and {new_runs} ({new_name}).",
        "",
        "| grid | runs | env steps a run | commits | CPU kernels | population sizes: runs | run "
        "time | first start to last end | with a run going |",
        "|---|---|---|---|---|---|---|---|---|",
        grid_line(old_name, old),
        grid_line(new_name, new),
        "",
        *settings_lines(*cells, old_name, new_name),
    ]
    rows, both, alike = alike_rows(*cells)
    lines += [
        "## The same seed in both grids",
        "",
        f"{alike} of the {both} seeds both grids trained evaluate alike: the same success rate "
        "and, episode by episode, the same success and steps at the same energy (to 1e-9): "
        "the same policy, as far as its evaluation shows. A cell's seeds that do are one draw "
        "twice, not two, where the seed means are compared below.",
        "",
        "| map | variant | seeds both trained | evaluating alike |",
        "|---|---|---|---|",
        *rows,
        "",
    ]
    for label, value, digits in CELL_METRICS:
        rows, testable, low = cell_rows(*cells, value, digits)
        lines += [
            f"## {label}, seed means",
            "",
            f"{low} of {len(rows)} cells differ at p < 0.05 (a permutation test of the seed "
            f"means); {testable} cells have seeds enough for p < 0.05, about {testable / 20:.1f} "
            "of them would by chance alone.",
            "",
            f"| map | variant | seeds with a value | {old_name} | {new_name} | {new_name} − "
            f"{old_name} [95 % interval] | p |",
            "|---|---|---|---|---|---|---|",
            *rows,
            "",
        ]
    ledgers = [ledger_rows({**c, **rule_cells(g)}) for c, g in zip(cells, (old, new), strict=True)]
    same = [
        verdict_head(a["verdict"]) == verdict_head(b["verdict"])
        for a, b in zip(*ledgers, strict=True)
    ]
    lines += [
        "## The claims ledger",
        "",
        f"{sum(same)} of {len(same)} verdicts unchanged (a verdict's qualifier in brackets aside; "
        "a changed verdict in bold).",
        "",
        f"| claim | comparison | {old_name}: effect [95 % interval] | {new_name}: effect [95 % "
        f"interval] | {old_name}: verdict | {new_name}: verdict |",
        "|---|---|---|---|---|---|",
        *(
            f"| {a['claim']} | {a['comparison']} | {cell_text(a['effect'], 2)} | "
            f"{cell_text(b['effect'], 2)} | {a['verdict']} | "
            + (b["verdict"] if s else f"**{b['verdict']}**")
            + " |"
            for a, b, s in zip(*ledgers, same, strict=True)
        ),
        "",
    ]
    return lines
