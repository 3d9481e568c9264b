"""experiments/compare.py: two trainings of one grid side by side, say the committed grid and the
same grid trained again on another machine or at another commit. compare_grids reads the run
records under two folders and writes, as Markdown: each grid's commits, CPU kernels and wall
times; each cell's seed means (success %, energy over the optimum, return) with the 95 %
interval of their difference and a permutation p; and each row of the claims ledger as each
grid's records give it (the same ledger code for both), its verdict unchanged or not.

On another machine a seed's numbers differ from its first update on (other CPU kernels, other
last bits), so the two grids' seeds are independent draws of the same training: the cells
compare seed means, never a seed with itself, and a cell at p < 0.05 is expected about once in
twenty by chance alone (no correction: this is a check, not a claim).
"""

from collections import Counter

import numpy as np

from .ledger import ledger_rows
from .records import cells_of, load_grid, wall_times
from .rule import rule_cells
from .statistics import bootstrap_diff_ci, permutation_p

# what a cell compares: (label, the run's value or None, decimals)
CELL_METRICS = (
    ("success %", lambda r: 100 * r["s"]["success_rate"], 1),
    ("energy / optimum, successful episodes", lambda r: r["s"].get("success_mean_energy_ratio"), 3),
    ("return", lambda r: r["s"]["mean_return"], 1),
)


def number(v, digits):
    """v with digits decimals, or – for none."""
    return "–" if v is None or not np.isfinite(v) else f"{v:,.{digits}f}"


def effect_text(effect, digits):
    """A ledger row's effect, "e [lo, hi]", or – for none."""
    if effect is None:
        return "–"
    e, lo, hi = effect
    return f"{number(e, digits)} [{number(lo, digits)}, {number(hi, digits)}]"


def grid_line(name, recs):
    """One row of the two grids' table: runs, commits, kernels, population sizes, wall times."""
    metas = [r["meta"] for r in recs]
    run_s, span, busy = wall_times(metas)
    sizes = Counter(len(m.get("population", [None])) for m in metas)  # a lone run: 1
    kernels = sorted({str(m.get("cpu_capability", "not recorded")) for m in metas})
    commits = sorted({str(m["git_commit"])[:10] for m in metas})
    return (
        f"| {name} | {len(recs)} | {', '.join(commits)} | "
        f"{', '.join(kernels)} | {', '.join(f'{k}: {n}' for k, n in sorted(sizes.items()))} | "
        f"{run_s / 3600:.2f} h | {span / 3600:.2f} h | {busy / 3600:.2f} h |"
    )


def cell_rows(old, new, value, digits):
    """A metric's table rows, one per cell either grid has: seeds, the seed means, their
    difference (new - old) with its 95 % bootstrap interval, the permutation p; and the number of
    cells with p < 0.05."""
    rows, low = [], 0
    for e, v in sorted(set(old) | set(new)):
        x = [
            np.array([y for r in g.get((e, v), []) if (y := value(r)) is not None], float)
            for g in (old, new)
        ]
        m = [float(a.mean()) if len(a) else None for a in x]
        diff = m[1] - m[0] if None not in m else None
        lo, hi = bootstrap_diff_ci(x[1], x[0]) if diff is not None else (np.nan, np.nan)
        p = permutation_p(x[1], x[0]) if diff is not None else np.nan
        low += bool(p < 0.05)
        rows.append(
            f"| Env {e} | {v} | {len(x[0])}, {len(x[1])} | {number(m[0], digits)} | "
            f"{number(m[1], digits)} | {effect_text((diff, lo, hi), digits)} | {number(p, 3)} |"
        )
    return rows, low


def compare_grids(old_runs, new_runs, old_name="old", new_name="new"):
    """The comparison of the grids under old_runs and new_runs as Markdown lines (see the
    module's docstring); old_name and new_name head their columns."""
    old, new = load_grid(old_runs), load_grid(new_runs)
    lines = [
        f"# {new_name} beside {old_name}",
        "",
        f"Written by `python -m experiments compare` from the run records under {old_runs} "
        f"({old_name}) and {new_runs} ({new_name}).",
        "",
        "| grid | runs | commits | CPU kernels | population sizes: runs | run time | first start "
        "to last end | with a run going |",
        "|---|---|---|---|---|---|---|---|",
        grid_line(old_name, old),
        grid_line(new_name, new),
        "",
    ]
    cells = [cells_of(g) for g in (old, new)]
    for label, value, digits in CELL_METRICS:
        rows, low = cell_rows(*cells, value, digits)
        lines += [
            f"## {label}, seed means",
            "",
            f"{low} of {len(rows)} cells differ at p < 0.05 (permutation test of the seed means; "
            f"about {len(rows) / 20:.1f} by chance alone).",
            "",
            f"| map | variant | seeds | {old_name} | {new_name} | {new_name} − {old_name} "
            "[95 % interval] | p |",
            "|---|---|---|---|---|---|---|",
            *rows,
            "",
        ]
    ledgers = [ledger_rows({**c, **rule_cells(g)}) for c, g in zip(cells, (old, new), strict=True)]
    same = [a["verdict"] == b["verdict"] for a, b in zip(*ledgers, strict=True)]
    lines += [
        "## The claims ledger",
        "",
        f"{sum(same)} of {len(same)} verdicts unchanged.",
        "",
        f"| claim | comparison | {old_name}: effect [95 % interval] | {new_name}: effect | "
        f"{old_name}: verdict | {new_name}: verdict |",
        "|---|---|---|---|---|---|",
        *(
            f"| {a['claim']} | {a['comparison']} | {effect_text(a['effect'], 2)} | "
            f"{effect_text(b['effect'], 2)} | {a['verdict']} | "
            + (b["verdict"] if s else f"**{b['verdict']}**")
            + " |"
            for a, b, s in zip(*ledgers, same, strict=True)
        ),
        "",
    ]
    return lines
