"""experiments/records.py: the run records, read and copied, and the files every report writes.
load_grid reads the finished runs under a folder (config, meta, eval, evals.csv, unseen and
held-out maps) into the records every report reads, and nothing else: a report is made from the
run records alone. cells_of groups them by map and variant; save_records copies them (without
their models) into a report's runs/, save_policy a whole run into policies/; write_table writes a
table as Markdown and CSV, atomic_write any file through a temporary one; check_report_out checks
a report's folder before any work, and manifest_lines writes a report's manifest of its runs.
"""

import csv
import json
import os
import platform
import shutil
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

from ippo import fail
from runs import versions, write_json

from .profiles import ABLATION, DEVELOPMENT_SEEDS, PROFILES, grid

CURVE_COLUMNS = [
    "episode",
    "env_steps",
    "return",
    "success",
    "steps",
]  # the curve.csv columns the report keeps


META_KEYS = ("started", "wall_time_s", "git_commit")  # what the manifests read of meta.json
SUMMARY_KEYS = ("success_rate", "mean_return")  # and of every evaluation summary


def read_table(path):
    """A CSV written by train as a dict of float arrays, one per column."""
    with open(path) as f:
        rows = list(csv.reader(f))
    return {
        k: np.array([float(r[i]) if r[i] not in ("", "None") else np.nan for r in rows[1:]])
        for i, k in enumerate(rows[0])
    }


def finished_runs(runs):
    """The folders of the finished runs directly under runs (meta.json, written last, marks one;
    a hidden .NAME.partial-* folder is a run still training or killed midway), sorted."""
    return sorted(
        p.parent for p in Path(runs).glob("*/meta.json") if not p.parent.name.startswith(".")
    )


def load_grid(runs):
    """Every finished run directly under runs (meta.json, written last, marks one)."""
    recs = []
    for d in finished_runs(runs):

        def rd(name, d=d):
            try:
                return json.loads((d / name).read_text()) if (d / name).is_file() else None
            except ValueError as e:
                fail(f"{d}/{name} is corrupt ({e}): move the run away, or train it again")

        cfg, ev, meta = rd("config.json"), rd("eval.json"), rd("meta.json")
        if not isinstance(cfg, dict) or not isinstance(ev, dict) or "summary" not in ev:
            fail(
                f"{d} has a meta.json but no readable config.json and eval.json: "
                "move the run away, or train it again"
            )
        lacks = [k for k in META_KEYS if not isinstance(meta, dict) or k not in meta] + [
            k for k in SUMMARY_KEYS if not isinstance(ev["summary"], dict) or k not in ev["summary"]
        ]
        if lacks:
            fail(
                f"{d}'s meta.json or eval.json lacks {', '.join(lacks)}: "
                "move the run away, or train it again"
            )
        try:
            evals = read_table(d / "evals.csv") if (d / "evals.csv").is_file() else None
        except (ValueError, IndexError) as e:
            fail(f"{d}/evals.csv is corrupt ({e}): move the run away, or train it again")
        recs.append(
            dict(
                dir=d,
                env=cfg["env"],
                variant=cfg["variant"],
                seed=cfg["seed"],
                cfg=cfg,
                meta=meta,
                eval=ev,
                s=ev["summary"],
                unseen=rd("unseen.json") or [],
                evals=evals,
                maps=cfg.get("maps", ""),
                heldout=rd("heldout.json"),
                best=rd("eval_best.json"),
            )
        )
    return recs


def start_only(e):
    """An evaluation episode with its start in place of its path (the optimum's start)."""
    return dict({k: v for k, v in e.items() if k != "path"}, start=e.get("start") or e["path"][0])


def cells_of(recs):
    """{(env, variant): runs} of a grid's records: the cells the paper report and
    its ledger read."""
    by = {}
    for r in recs:
        by.setdefault((r["env"], r["variant"]), []).append(r)
    return by


def atomic_write(path, write):
    """write(tmp), then rename tmp to path: nobody reads a half-written file."""
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    write(tmp)
    os.replace(tmp, path)


def write_csv(path, rows):
    def write(tmp):
        with open(tmp, "w", newline="") as f:
            csv.writer(f).writerows(rows)

    atomic_write(path, write)


def cell_text(v, digits=1):
    """A table's cell in Markdown: a float with digits decimals (– for None or NaN), a (mean, low,
    high) tuple "mean [low, high]" (the mean alone where low is NaN), anything else as str."""
    fmt = lambda v: (
        "–"
        if v is None or (isinstance(v, float) and np.isnan(v))
        else f"{v:,.{digits}f}"
        if isinstance(v, float)
        else str(v)
    )
    if isinstance(v, tuple):
        return fmt(v[0]) + ("" if np.isnan(v[1]) else f" [{fmt(v[1])}, {fmt(v[2])}]")
    return fmt(v)


def write_table(out, name, header, rows, digits=1):
    """name.md and name.csv; a (mean, low, high) cell is "mean [low, high]" in Markdown
    and three columns in CSV. Returns the Markdown."""
    cell = lambda v: cell_text(v, digits)
    md = (
        "\n".join(
            ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            + ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
        )
        + "\n"
    )
    ci = [any(isinstance(r[i], tuple) for r in rows) for i in range(len(header))]
    spread = lambda v: (
        list(v) if isinstance(v, tuple) else [v, None, None]
    )  # a plain value: no interval
    write_csv(
        out / f"{name}.csv",
        [
            [
                x
                for h, c in zip(header, ci, strict=True)
                for x in ([h, h + " CI low", h + " CI high"] if c else [h])
            ]
        ]
        + [
            [x for v, c in zip(r, ci, strict=True) for x in (spread(v) if c else [v])] for r in rows
        ],
    )
    atomic_write(out / f"{name}.md", lambda p: p.write_text(md))
    return md


def swap_in(tmp, dest):
    """Replace folder dest by folder tmp, so that dest is whole at every moment but one rename."""
    old = dest.with_name(f".{dest.name}.old")
    if old.exists() and not dest.exists():  # an earlier swap cut off between its renames
        old.rename(dest)
    shutil.rmtree(old, ignore_errors=True)
    if dest.exists():
        dest.rename(old)
    tmp.rename(dest)
    shutil.rmtree(old, ignore_errors=True)


def first_runs(recs):
    """{(env, variant, training maps): its run of the lowest seed} (the grid's first seed)."""
    first = {}
    for r in sorted(recs, key=lambda r: r["seed"]):
        first.setdefault((r["env"], r["variant"], r.get("maps", "")), r)
    return first


def save_policy(r, out, name):
    """A whole run record, model included, as out/policies/name
    (written under a hidden name, then swapped in)."""
    if (r["dir"] / "model.pt").is_file():
        tmp = Path(tempfile.mkdtemp(prefix=".policy.partial-", dir=out))
        shutil.copytree(r["dir"], tmp / "run")
        (out / "policies").mkdir(exist_ok=True)
        swap_in(tmp / "run", out / "policies" / name)
        tmp.rmdir()


def save_records(recs, out, policies=False):
    """out/runs: every run's record without its model, as much of it as the report reads,
    so that `python -m experiments report --runs out/runs` rebuilds the same report and reproduce.sh
    counts these runs as finished: config, meta, evals.csv, unseen.json, eval.json with
    the path of the drawn episode only, heldout.json with each episode's start instead of its
    path, and for the Env 3 ablation on its paper map curve.csv in CURVE_COLUMNS. With policies,
    also out/policies/VARIANT-envE: for every variant on each map, its run of the lowest seed (the
    grid's first) whole, model included, to be re-evaluated with `ippo.py eval --run`. Each folder
    is written under a hidden name, then swapped in."""
    dest = out / "runs"
    if recs and not any(
        r["dir"].parent.resolve() == dest.resolve() for r in recs
    ):  # no runs: keep the old records
        tmp = Path(tempfile.mkdtemp(prefix=".runs.partial-", dir=out))
        for r in recs:
            d = tmp / r["dir"].name
            d.mkdir()
            for name in ("config.json", "evals.csv", "unseen.json", "meta.json", "eval_best.json"):
                if (r["dir"] / name).is_file():
                    shutil.copy2(r["dir"] / name, d / name)
            if r.get("heldout"):  # each episode's start instead of its path (the optimum's start)
                held = dict(
                    r["heldout"], episodes=[start_only(e) for e in r["heldout"]["episodes"]]
                )
                write_json(d / "heldout.json", held)
            keep = drawn_episode(r["eval"])
            eps = [
                x if x is keep else {k: v for k, v in x.items() if k != "path"}
                for x in r["eval"]["episodes"]
            ]
            write_json(d / "eval.json", dict(r["eval"], episodes=eps))
            if (
                r["env"] == 3
                and r["variant"] in ABLATION
                and not r.get("maps")
                and (r["dir"] / "curve.csv").is_file()
            ):
                with open(r["dir"] / "curve.csv") as f, open(d / "curve.csv", "w", newline="") as g:
                    w = csv.DictWriter(g, CURVE_COLUMNS, extrasaction="ignore")
                    w.writeheader()
                    w.writerows(csv.DictReader(f))
        swap_in(tmp, dest)
    for r in first_runs(recs).values() if policies else []:
        save_policy(r, out, f"{r['variant']}-env{r['env']}")


def drawn_episode(ev):
    """The evaluation episode that Figures 14-16 draw: the first success, else the first."""
    return next((x for x in ev["episodes"] if x["success"]), ev["episodes"][0])


def check_report_out(out, runs=None, n_runs=None, force=False):
    """Fail before any work if out cannot hold a report: a file in its place, or no
    writable folder to make it in. With n_runs (the finished runs the report would read):
    fail on none, and on fewer than the report already in out has, unless force."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        fail(f"--out {out} is a file, not a folder for the report")
    base = next(a for a in [out, *out.parents] if a.exists())
    if not base.is_dir() or not os.access(base, os.W_OK):
        fail(f"--out {out}: cannot make a folder in {base}")
    have = sum(1 for _ in (out / "runs").glob("*/meta.json"))
    if n_runs == 0:
        fail(f"no finished run under {runs} (a typo in --runs?): nothing to report")
    if n_runs is not None and n_runs < have and not force:
        fail(
            f"{out} holds a report of {have} runs and this one would have {n_runs} (from {runs}): "
            "pass --force to replace it, or choose another --out"
        )


def seed_line(seeds):
    """The manifest's seeds and whether they are held out: a seed outside DEVELOPMENT_SEEDS
    had no part in choosing the kit's settings."""
    span = lambda x: ", ".join(map(str, sorted(x)))
    held, dev = (
        [s for s in seeds if s not in DEVELOPMENT_SEEDS],
        [s for s in seeds if s in DEVELOPMENT_SEEDS],
    )
    d = f"{DEVELOPMENT_SEEDS.start}–{DEVELOPMENT_SEEDS.stop - 1}"
    return (
        "; ".join(
            ([f"{span(held)}: held out (no setting of the kit was chosen on them)"] if held else [])
            + (
                [
                    f"{span(dev)}: development seeds "
                    f"(the kit's settings were chosen on seeds {d}), not held out"
                ]
                if dev
                else []
            )
        )
        or "–"
    )


def busy_seconds(intervals):
    """The seconds within at least one of the (start, end) intervals: a grid's wall time without
    the gaps where nothing ran (a grid stopped and resumed later)."""
    busy, reach = 0.0, -np.inf
    for start, end in sorted(intervals):
        busy += max(0.0, end - max(start, reach))
        reach = max(reach, end)
    return busy


def wall_times(metas):
    """(run time, span, busy) of the runs' meta.json records, in seconds: their wall times summed
    (a population member's is its share, so a population counts once), the first start to the
    last end, and the time with a run going (busy_seconds). A population's members share its
    start; each member's interval ends at its population_wall_time_s, the population's time when
    that member ended (a later member's includes the final evaluations of those before it)."""
    starts = [time.mktime(time.strptime(m["started"], "%Y-%m-%d %H:%M:%S")) for m in metas]
    ends = [
        s + m.get("population_wall_time_s", m["wall_time_s"])
        for s, m in zip(starts, metas, strict=True)
    ]
    span = max(ends) - min(starts) if metas else 0.0
    return sum(m["wall_time_s"] for m in metas), span, busy_seconds(zip(starts, ends, strict=True))


def manifest_lines(recs, profile, seeds, runs, report_s, commit):
    """A report README's manifest of the runs (and of the runs still missing), as Markdown lines."""
    metas = [r["meta"] for r in recs]
    expected = [name for name, _ in grid(profile, seeds)] if profile in PROFILES else []
    missing = sorted(set(expected) - {r["dir"].name for r in recs})
    other = sorted(r["dir"].name for r in recs if expected and r["dir"].name not in expected)
    budgets = sorted({r["cfg"]["steps"] for r in recs})
    run_s, span, busy = wall_times(metas)
    m0 = (
        metas[0]
        if metas
        else dict(versions(), hostname=socket.gethostname(), platform=platform.platform())
    )
    manifest = [
        ("profile; runs folder", f"{profile}; {runs}"),
        (
            "finished runs",
            f"{len(recs) - len(other)} of "
            f"{len(expected) or len(recs)}"
            + (
                f"; and {len(other)} runs outside the {profile} grid (other seeds or "
                f"settings): {', '.join(other[:6])}" + (", …" if len(other) > 6 else "")
                if other
                else ""
            ),
        ),
        ("seeds", seed_line({r["seed"] for r in recs})),
        (
            "budget per run",
            "; ".join(f"{s:,} env steps" for s in budgets) or "–",
        ),
        (
            "commits of the runs; of the report",
            ", ".join(sorted({str(m["git_commit"]) for m in metas})) + f"; {commit}",
        ),
        (
            "versions",
            ", ".join(f"{k} {m0[k]}" for k in ("python", "numpy", "torch", "matplotlib", "tqdm")),
        ),
        (
            "machine",
            f"{m0['hostname']}, {os.cpu_count()} cores, {m0['platform']}, CPU kernels "
            + (
                ", ".join(sorted({str(m.get("cpu_capability", "not recorded")) for m in metas}))
                or "–"
            ),
        ),
        (
            "wall time",
            f"training {run_s / 3600:.2f} h in all, "
            f"{span / 3600:.2f} h from the first start to the last end"
            + (f" ({busy / 3600:.2f} h of it with a run going)" if busy < 0.99 * span else "")
            + "; "
            f"this report {report_s:.0f} s",
        ),
    ]
    lines = (
        ["## Manifest", "", "| | |", "|---|---|"] + [f"| {k} | {v} |" for k, v in manifest] + [""]
    )
    if missing:
        lines += [
            f"Not finished yet ({len(missing)}): "
            f"{', '.join(missing)}. `bash reproduce.sh` resumes the grid.",
            "",
        ]
    return lines
