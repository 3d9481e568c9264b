"""experiments/ledger.py: the claims ledger's rules. ledger_claims lists the paper's claims as
the ledger tests them (which variants, maps and metrics; LEDGER's variants only), ledger_rows
tests each on the runs (a permutation test over seeds, Holm's correction over the ledger's
distinct tests, the bootstrap interval of the effect; against the scripted controller, no test:
the seeds' interval decides), and ledger_verdict names the verdict (reproduced, contradicted, the
paper's size ruled out, inconclusive; CEILING: no power at the success ceiling; ALPHA: Holm's
level). ledger_floor, ledger_power_note and ledger_summary(_md) write what the ledger could and
could not show. It reads the run records only; the general, confirmatory and guided studies
test their own claims with the same rows.
"""

import itertools

import numpy as np

from ippo import VARIANTS

from .measures import LEARNT, learning_speed, seconds_to_learnt, steps_to_learnt, unseen_success
from .profiles import ABLATION, COMPARISON, GRID, LEDGER, paper_row
from .rule import RULE
from .statistics import bootstrap_ci, bootstrap_diff_ci, holm, permutation_p, smallest_p

CEILING, ALPHA = 97.0, 0.05  # the ledger: success % at which a test has no power; Holm's level
SELECTED = ", selected"  # how a level row on the selected policies (--select-seed) names its map


def single_improvements(base="PPO"):
    """The ledger's ablation variants that switch on exactly one of base's flags
    (PPO_GRU, PPO_OU, PPO_ATTEN)."""
    switches = [k for k in VARIANTS[base] if k != "algo"]
    return [v for v in ABLATION if v in LEDGER and sum(bool(VARIANTS[v][k]) for k in switches) == 1]


def ledger_claims(full="IPPO", base="PPO"):
    """The paper's claims as the ledger tests them, on COMPARISON's and ABLATION's variants in
    LEDGER: [(claim, [(where, env, first, second or the paper's level, metric, the paper's
    effect)])], where naming the row within its claim (Table 5's comparisons and levels: the last
    policies, then the selected ones, where ending in SELECTED); metric = (label, per-run value or
    None, the direction the paper claims for first - second: +1 higher, -1 lower; whether it is a
    success %; whether the effect is relative, 100 (first / second - 1) %); the paper's effect in
    the same units (Tables 4-5; for the ablation read off Fig. 13's curves), None where the paper
    gives no number."""
    maps = lambda *v: sorted(set.intersection(*(set(GRID[x].maps) for x in v)))
    comparison, ablation = ([v for v in vs if v in LEDGER] for vs in (COMPARISON, ABLATION))
    success = ("success %", lambda r: 100 * r["s"]["success_rate"], +1, True, False)
    selected = (
        "success %, the selected policy",
        lambda r: r.get("best") and 100 * r["best"]["summary"]["success_rate"],
        +1,
        True,
        False,
    )  # a run trained without --select-seed has no selected policy: None
    table = lambda e, v, k: paper_row(e, v)[
        k
    ]  # Tables 4-5: path, flight, ground m, energy kJ, reward, success %
    curve = lambda v: (GRID[v].paper_curve or (None, None))[
        1
    ]  # Fig. 13's final success %, read off the figure
    gap = lambda x, y: None if x is None or y is None else round(x - y, 3)
    rel = lambda x, y: None if x is None or y is None else round(100 * (x / y - 1), 3)
    pair = lambda a, b, metric, paper, where="": [
        (f"Env {e}{where}", e, a, b, metric, paper(e)) for e in maps(a, b)
    ]
    per_seed = lambda key, scale=1.0: (
        lambda r: None if r["s"].get(key) is None else r["s"][key] * scale
    )
    claims = [
        (
            # the last policies, then the selected ones
            f"{full} succeeds more often than {v} (Table 5)",
            [
                row
                for metric, where in ((success, ""), (selected, SELECTED))
                for row in pair(
                    full, v, metric, lambda e, v=v: gap(table(e, full, 5), table(e, v, 5)), where
                )
            ],
        )
        for v in sorted(comparison, key=lambda v: VARIANTS[v]["algo"] != "ppo")
        if v != full
    ]
    claims += [
        (
            f"the ablation: {full} succeeds more often than each variant with fewer "
            "improvements (Figs. 12–13)",
            [
                (f"against {v}", 3, full, v, success, gap(curve(full), curve(v)))
                for v in ablation
                if v != full
            ],
        ),
        (
            f"the ablation: each improvement alone makes {base} succeed more often (Figs. 12–13)",
            [
                (f"{v} alone", 3, v, base, success, gap(curve(v), curve(base)))
                for v in single_improvements(base)
                if v != base
            ],
        ),
        (
            f"{full} needs less energy than {base} (Table 4, successful episodes)",
            pair(
                full,
                base,
                ("energy, relative %", per_seed("success_mean_energy_J", 1e-3), -1, False, True),
                lambda e: rel(table(e, full, 3), table(e, base, 3)),
            ),
        ),
        (
            f"{full} flies less than {base} (Table 4, successful episodes)",
            pair(
                full,
                base,
                ("flight, relative %", per_seed("success_mean_flight_length"), -1, False, True),
                lambda e: rel(table(e, full, 1), table(e, base, 1)),
            ),
        ),
        (
            f"{full}'s actions are smoother than {base}'s (§4.2, §6)",
            pair(
                full,
                base,
                ("mean ‖a_t − a_t−1‖²", per_seed("mean_smoothness"), -1, False, False),
                lambda e: None,
            ),
        ),
        (
            f"{full} converges faster than {base} (Figs. 12–13), in env steps",
            pair(
                full,
                base,
                (
                    f"M env steps to the first evaluation ≥ {100 * LEARNT:g} %",
                    steps_to_learnt,
                    -1,
                    False,
                    False,
                ),
                lambda e: None,
            ),
        ),
        (
            f"{full} converges faster than {base} (Figs. 12–13), in wall time",
            pair(
                full,
                base,
                (
                    f"wall time s to the first evaluation ≥ {100 * LEARNT:g} %",
                    seconds_to_learnt,
                    -1,
                    False,
                    False,
                ),
                lambda e: None,
            ),
        ),
        (
            f"{full} generalises better than {base} (the paper tests no unseen map)",
            pair(
                full,
                base,
                ("success % on unseen maps", unseen_success, +1, True, False),
                lambda e: None,
            ),
        ),
    ]
    for v in (
        full,
        base,
    ):  # beyond the paper: against the scripted controller (RULE), on the paper maps
        claims += [
            (
                f"{v} succeeds more often than the scripted controller (beyond the paper)",
                [(f"Env {e}", e, v, RULE, success, None) for e in maps(v)],
            ),
            (
                f"{v} needs less energy than the scripted controller (successful episodes; "
                "beyond the paper)",
                [
                    (
                        f"Env {e}",
                        e,
                        v,
                        RULE,
                        (
                            "energy, relative %",
                            per_seed("success_mean_energy_J", 1e-3),
                            -1,
                            False,
                            True,
                        ),
                        None,
                    )
                    for e in maps(v)
                ],
            ),
        ]
    for v in [v for v in comparison if v in (full, base) or VARIANTS[v]["algo"] == "ddpg"]:
        paper = [(e, table(e, v, 5)) for e in sorted(GRID[v].maps) if table(e, v, 5) is not None]
        claims.append(
            (
                f"{v} succeeds in {'/'.join(f'{x:.1f}' for _, x in paper)} % (Table 5)",
                [(f"Env {e}", e, v, x, success, None) for e, x in paper]
                + [(f"Env {e}{SELECTED}", e, v, x, selected, None) for e, x in paper],
            )
        )
    return claims


def ledger_rows(by, claims=None):
    """The claims ledger: one row per claim and map (ledger_claims), each with the seed means,
    the effect (first - second, or relative: 100 (first / second - 1) %; for a level, first - the
    paper's value) with its 95 % bootstrap interval, the paper's own effect where it gives one,
    the permutation p, the Holm p (a test that two claims share counts once) and the verdict:
    - reproduced: Holm p < ALPHA with the effect in the paper's direction (for a level: the
      interval holds the paper's value), noting where the paper's effect lies outside the interval;
    - contradicted: Holm p < ALPHA against the paper's direction;
    - the paper's size ruled out: not significant, but the paper's effect (or level) lies
      outside the kit's interval;
    - inconclusive: none of these; at the ceiling (both sides at CEILING % success or more, or
      every value the same) for want of power, said so.
    Against the scripted controller (second = RULE: one value c, no seeds) there is no test and no
    Holm p: the effect is first's seed mean - c (or relative) with the seed means' 95 % bootstrap
    interval, and the verdict "reproduced" where the interval lies wholly on the claimed side, "the
    rule does better" where wholly on the other, else inconclusive (at the ceiling: both at
    CEILING). A run without a value (e.g. no success for energy) is left out and counted in the
    note; a run that never reaches LEARNT counts at its budget and is flagged there."""
    rows, tests = [], {}
    for claim, specs in claims or ledger_claims():
        for where, e, a, b, (label, value, sign, is_success, relative), paper in specs:
            level, rule = not isinstance(b, str), b == RULE
            sides = [(a, by.get((e, a), []))] + ([] if level else [(b, by.get((e, b), []))])
            vals = [[value(r) for r in runs] for _, runs in sides]
            x = [np.array([v for v in vs if v is not None], float) for vs in vals]
            note = [
                f"{name}: {vs.count(None)} of {len(vs)} seeds without a value, left out"
                for (name, _), vs in zip(sides, vals, strict=True)
                if None in vs
            ]
            if "to the first" in label:
                note += [
                    f"{name}: {k} of {len(runs)} seeds never reach {100 * LEARNT:g} % "
                    "(counted at the budget)"
                    for name, runs in sides
                    if (k := sum(not (s := learning_speed(r)) or not s["reached"] for r in runs))
                ]
            row = dict(
                claim=claim,
                where=where,
                comparison=f"{a} − {f'the paper ({b:.1f})' if level else b}, Env {e}: {label}",
                seeds=", ".join(str(len(v)) for v in x),
                means=[float(v.mean()) if len(v) else None for v in x],
                sign=sign,
                level=level,
                rule=rule,
                paper=float(b) if level else paper,
                p=np.nan,
                ceiling=False,
                note="; ".join(note),
            )
            if any(not len(v) for v in x):
                row.update(effect=None, verdict="inconclusive (no runs)")
            elif rule:  # the rule's one value c: the seeds' interval against it
                c, (lo, hi), m = x[1][0], bootstrap_ci(x[0]), row["means"]
                shift = (lambda v, c=c: 100 * (v / c - 1)) if relative else (lambda v, c=c: v - c)
                row["effect"] = (shift(m[0]), shift(lo), shift(hi))
                row["ceiling"] = "at the ceiling" if is_success and min(m) >= CEILING else False
            elif level:
                lo, hi = bootstrap_ci(x[0])
                row.update(effect=(row["means"][0] - b, lo - b, hi - b))
                row["means"].append(float(b))
            else:
                m = row["means"]
                row["effect"] = (
                    100 * (m[0] / m[1] - 1) if relative else m[0] - m[1],
                ) + bootstrap_diff_ci(*x, relative=relative)
                # the same test in two claims (e.g. IPPO against PPO on Env 3) counts once
                key = (e, a, b, label)
                row["p"], row["test"] = tests.setdefault(key, permutation_p(*x)), key
                pooled = np.concatenate(x)
                row["ceiling"] = (
                    "at the ceiling"
                    if is_success and min(m) >= CEILING
                    # no power: why
                    else "every value the same"
                    if pooled.min() == pooled.max()
                    else False
                )
            rows.append(row)
    keys = list(tests)
    floor = ledger_floor(rows)[0]
    holm_of = dict(zip(keys, holm([tests[k] for k in keys]), strict=True))
    for row in rows:
        row["holm_p"] = holm_of.get(row.get("test"), np.nan)
        if "verdict" not in row:
            row["verdict"] = ledger_verdict(row, floor)
    return rows


def ledger_verdict(row, floor):
    """A ledger row's verdict (ledger_rows), from its Holm p, effect, interval and the
    paper's effect."""
    effect, lo, hi = row["effect"]
    if np.isnan(lo):
        return "inconclusive (one seed: no interval)"
    if row.get("rule"):  # against the scripted controller: the seeds' 95 % interval decides
        if row["ceiling"]:
            return "inconclusive (at the ceiling: both succeed)"
        low, high = sorted((lo * row["sign"], hi * row["sign"]))  # on the claimed side: > 0
        return "the rule does better" if high < 0 else "reproduced" if low > 0 else "inconclusive"
    paper = (
        0.0 if row["level"] else row["paper"]
    )  # the paper's value on the effect's scale (a level's: 0)
    outside = paper is not None and not lo <= paper <= hi
    if row["level"]:
        return (
            f"the paper's size ruled out (the kit's level {'lower' if hi < 0 else 'higher'})"
            if outside
            else "reproduced (the interval holds the paper's value)"
        )
    if row["holm_p"] < ALPHA and not row["ceiling"]:
        if effect * row["sign"] < 0:
            return "contradicted"
        larger = outside and paper * row["sign"] < min(
            lo * row["sign"], hi * row["sign"]
        )  # beyond the paper's
        return "reproduced" + (
            f" ({'larger' if larger else 'smaller'} than the paper's)" if outside else ""
        )
    ceiling = f" ({row['ceiling']})" if row["ceiling"] else ""
    if outside:
        return "the paper's size ruled out" + ceiling
    return "inconclusive" + (
        f" ({row['ceiling']}: the test has no power)"
        if row["ceiling"]
        else f" (too few seeds: no Holm p can fall below {floor:.2f})"
        if floor >= ALPHA
        else ""
    )


def unique_tests(rows):
    """The rows with a test, a test that several rows share (their "test" key) once."""
    return list({r.get("test", i): r for i, r in enumerate(rows) if not np.isnan(r["p"])}.values())


def ledger_floor(rows):
    """What the ledger's test can show at all: (the smallest Holm p any row can reach, m
    times the smallest p permutation_p can give for the rows' seeds; the fewest seeds per
    side with which m rows could reach Holm p < ALPHA); (nan, None) without a test. A test two
    rows share counts once."""
    sizes = [tuple(map(int, r["seeds"].split(", "))) for r in unique_tests(rows)]
    if not sizes:
        return (np.nan, None)
    m = len(sizes)
    return (
        m * min(smallest_p(*n) for n in sizes),
        next(n for n in itertools.count(2) if m * smallest_p(n, n) < ALPHA),
    )


def ledger_table_rows(rows):
    """The ledger's rows as its CSV and Markdown table have them."""
    nan = lambda v: None if v is None or np.isnan(v) else v
    return [
        (
            r["claim"],
            r["comparison"],
            r["seeds"],
            *(r["means"] + [None, None])[:2],
            r["effect"],
            None if r["level"] else r["paper"],
            nan(r["p"]),
            nan(r["holm_p"]),
            r["verdict"],
            r["note"] or "–",
        )
        for r in rows
    ]


def ledger_summary(rows):
    """One line per claim of the ledger: [(claim, its verdicts by map, the kit's effects (a level:
    the kit's value) with their interval, Holm p and the paper's value, the last policies' and then
    the selected's)]. A row on the selected policies shows only where some run has one."""
    out = []
    f = lambda v: "–" if v is None or np.isnan(v) else f"{v:+.3g}"
    g = lambda v: "–" if np.isnan(v) else f"{v:.3g}"
    level = lambda r: "{} [{}, {}]".format(
        *(g(x + r["paper"]) for x in r["effect"])
    )  # one seed: no interval, [–, –]
    picked = lambda r: r["where"].endswith(SELECTED)  # a row on the selected policies
    effect = lambda r, paper="": (
        f"{f(r['effect'][0])} [{f(r['effect'][1])}, {f(r['effect'][2])}]"
        + paper
        + (f", Holm p {r['holm_p']:.2g}" if not np.isnan(r["holm_p"]) else "")
    )
    for claim in dict.fromkeys(r["claim"] for r in rows):
        mine = [r for r in rows if r["claim"] == claim and (r["effect"] or not picked(r))]
        chosen = {r["where"].removesuffix(SELECTED): r for r in mine if picked(r)}
        verdicts = {}
        for r in mine:
            verdicts.setdefault(r["verdict"], []).append(r["where"])

        def places(ws):  # "Env 1, Env 2; selected: Env 3"
            last, sel = (
                [w.removesuffix(SELECTED) for w in ws if w.endswith(SELECTED) == s]
                for s in (False, True)
            )
            return "; ".join(filter(None, (", ".join(last), sel and "selected: " + ", ".join(sel))))

        def numbers(r, chosen=chosen):
            if not r["effect"]:
                return f"{r['where']}: no runs"
            sel = chosen.get(r["where"])
            if r[
                "level"
            ]:  # the kit's level and its interval (and the selected policies'), beside the paper's
                return (
                    f"{r['where']}: {level(r)}"
                    + (f"; {level(sel)}" if sel else "")
                    + f" (paper {r['paper']:.3g})"
                )
            return (
                f"{r['where']}: "
                + effect(r, f" (paper {f(r['paper'])})" if r["paper"] is not None else "")
                + (f"; {effect(sel)}" if sel else "")
            )

        label = mine[0]["comparison"].split(": ", 1)[1] + (
            " (the last policy; the selected)" if chosen else ""
        )
        out.append(
            (
                claim,
                "; ".join(
                    f"**{v}**"
                    + ("" if len(ws) == len(mine) and len(mine) == 1 else f" ({places(ws)})")
                    for v, ws in verdicts.items()
                ),
                label + ": " + "; ".join(numbers(r) for r in mine if not picked(r)),
            )
        )
    return out


def ledger_power_note(rows):
    """One sentence on what the ledger's tests can show with the rows' seeds (ledger_floor)."""
    floor, need = ledger_floor(rows)
    if need is None:
        return "No row of the ledger has a test yet."
    m, low = len(unique_tests(rows)), min(r["holm_p"] for r in unique_tests(rows))
    text = (
        f"The ledger corrects {m} tests (Holm); with the rows' seeds no Holm p can fall below "
        f"{f'{floor:.3f}' if floor >= 0.001 else f'{floor:.1e}'} "
        f"(the smallest here: {low:.3f})."
    )
    return text + (
        " **No row can be reproduced or refuted by its test, whatever the runs say**: that takes "
        f"at least {need} seeds a side."
        if floor >= ALPHA
        else ""
    )


def ledger_summary_md(rows):
    """The report README's opening: ledger_summary as a table, and ledger_power_note."""
    return (
        "\n".join(
            [
                "| the paper's claim | verdict | the kit's effect [95 % interval] "
                "(the paper's), Holm p |",
                "|---|---|---|",
            ]
            + [f"| {c} | {v} | {x} |" for c, v, x in ledger_summary(rows)]
        )
        + "\n\n"
        + ledger_power_note(rows)
        + "\n"
    )
