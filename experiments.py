"""experiments.py: the paper's experiments (§5.2-5.3), run by reproduce.sh: the grid of runs
that ippo.py trains, and the report, Figures 11-17 and Tables 1-5 read from the run records
alone, the paper's values beside ours, with what the paper lacks (intervals over seeds,
permutation tests, smoothness, unseen maps, the energy-optimal planner).

    python experiments.py jobs --profile paper
        --runs runs/paper                                 # one `ippo.py train` line per run to do
    python experiments.py watch --todo FILE               # the grid's progress every minute
    python experiments.py report --profile paper --runs runs/paper --out DIR
    python experiments.py map 3 map3.png [--map-seed 7]   # a map and its energy-optimal path
    python experiments.py bench                           # training env-steps/s of every variant

The trainer, its configuration and the variants are ippo.py's; this file only reads them.
"""

import argparse
import csv
import itertools
import json
import math
import os
import platform
import shlex
import shutil
import socket
import sys
import tempfile
import time
from collections import Counter
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

import ippo
from ippo import (
    HERE,
    NO_EPISODE_BUDGET,
    VARIANTS,
    Config,
    fail,
    train,
)
from runs import (
    Parser,
    check_map_seed,
    check_output_file,
    command_line,
    flag,
    git_commit,
    positive_int,
    recorded_config,
    versions,
    write_json,
)


def timed_run(name, seconds, env_id=3, threads=1, **overrides):
    """seconds of training of variant name, no evaluation; its meta data (steps_per_second).
    DDPG starts learning after 2,048 env steps here (instead of learning_starts) so that
    its updates are timed too."""
    torch.optim.Adam(
        [nn.Parameter(torch.zeros(1))]
    )  # pay torch's one-off optimiser import before timing
    cfg = Config(
        env=env_id,
        episodes=NO_EPISODE_BUDGET,
        seconds=seconds,
        progress=False,
        threads=threads,
        learning_starts=2048,
        **dict(VARIANTS[name], **overrides),
    )
    return train(cfg, evaluation=False)["meta"]


def bench(seconds=4.0, variants=tuple(VARIANTS), env_id=3, threads=1, **overrides):
    """End-to-end training env-steps per second (rollouts and updates together) of each
    variant, seconds of training each (timed_run), after the env alone."""
    from env import AmphibiousEnv

    env, rng, n, t = (
        AmphibiousEnv(env_id=env_id, num_envs=16, seed=0),
        np.random.default_rng(0),
        0,
        time.time(),
    )
    while time.time() - t < 1.0:
        env.step(rng.uniform(-1, 1, (16, 3)))
        n += 16
    print(
        f"Env {env_id}, 16 envs, {threads} torch thread(s); env alone (random actions): "
        f"{n / (time.time() - t):,.0f} steps/s\n{'variant':<10} {'env steps':>10} "
        f"{'seconds':>8} {'steps/s':>9}"
    )
    for name in variants:
        m = timed_run(name, seconds, env_id, threads, **overrides)
        print(
            f"{name:<10} {m['env_steps']:>10,} {m['wall_time_s']:>8.1f} "
            f"{m['steps_per_second']:>9,.0f}",
            flush=True,
        )


# -- the grid of reproduce.sh (§5.2-5.3): each variant on its maps (GRID), every seed,
# -- one budget in env steps for every algorithm ------------------------------------------
@dataclass(frozen=True)
class GridVariant:
    """How the grid trains a variant of ippo.VARIANTS, and what the paper reports of it: the maps
    (Env 3 is the ablation's map, Env 1-3 the comparison's); its env-steps/s in a whole grid run,
    two side by side on the 2-core machine (AVX512; the grid's time estimate); the paper's values
    where it has them: Fig. 12-13 (final reward, success %, read off the figures) and Tables 4-5
    per map (path, flight, ground m, energy kJ, reward, success %); settings: Config overrides the
    grid trains this variant with, over the profile's, as (field, value) pairs
    (e.g. DDPG's tuned ones)."""

    maps: tuple = (3,)
    speed: float = 2500.0
    paper_curve: tuple = None
    paper_table: dict = None
    settings: tuple = ()


# the variants the grid, Table 3 and the report hold: a variant joins them here,
# the ledgers in LEDGER
GRID = {
    "PPO": GridVariant(
        (1, 2, 3),
        9700,
        (110, 70),
        {
            1: (76.041, 72.536, 3.505, 19.769, 120.6, 84.0),
            2: (72.087, 69.675, 2.412, 18.945, 117.5, 73.3),
            3: (73.086, 62.639, 10.447, 17.416, 113.2, 70.8),
        },
    ),
    "PPO_ATTEN": GridVariant((3,), 4400, (130, 80)),
    "PPO_OU": GridVariant((3,), 9400, (120, 72)),
    "PPO_GRU": GridVariant((3,), 4950, (130, 75)),
    "IPPO": GridVariant(
        (1, 2, 3),
        3000,
        (150, 85),
        {
            1: (79.164, 24.702, 54.462, 9.204, 162.2, 93.0),
            2: (81.280, 39.705, 41.575, 12.661, 154.1, 89.0),
            3: (75.181, 28.550, 46.631, 9.881, 152.3, 85.7),
        },
    ),
    "DDPG": GridVariant(
        (1, 2, 3),
        3700,
        None,
        {  # section 20's setting; 2,500 x its measured speed-up, 1.47
            1: (74.049, 69.748, 4.301, 19.052, 122.4, 82.6),
            2: (83.927, 80.974, 2.953, 22.024, 112.6, 70.5),
            3: (71.816, 68.985, 2.831, 18.778, 103.6, 66.0),
        },
        (("updates_per_step", 1),),
    ),
    "DDPG_TWIN": GridVariant(
        (1, 2, 3), 2600, settings=(("updates_per_step", 1),)
    ),  # beyond the paper; 0.69 x DDPG
}
ABLATION = [
    v for v, x in GRID.items() if VARIANTS[v]["algo"] == "ppo" and 3 in x.maps
]  # Table 3, on Env 3
COMPARISON = sorted(
    (v for v, x in GRID.items() if 1 in x.maps), key=lambda v: v != "DDPG"
)  # Table 5's order
# The variants whose claims the ledgers test, by name: a variant added to GRID joins the grid,
# Table 3 and the report, and the ledgers (and so the number of tests that Holm corrects over) only
# when named here too.
LEDGER = ("IPPO", "PPO", "PPO_ATTEN", "PPO_OU", "PPO_GRU", "DDPG")
# the selection episodes' evaluation seed (the reported one is 2026): the study's section 20
SELECT_SEED = 2027
# Config overrides of each profile; "seeds" is the default number of seeds, from "first_seed" on
PROFILES = {
    "paper": dict(
        seeds=8,
        first_seed=100,
        steps=500_000,
        eval_every=25_000,
        unseen_maps=3,
        select_seed=SELECT_SEED,
    ),
    "quick": dict(
        seeds=1,
        first_seed=100,
        steps=200_000,
        eval_every=50_000,
        unseen_maps=2,
        select_seed=SELECT_SEED,
    ),
    "general": dict(
        seeds=6,
        first_seed=100,
        steps=500_000,
        eval_every=50_000,
        heldout_maps=100,
        heldout="test",
        planner_resolution=0.0,
    ),  # beyond the paper: general_cells, tested on held-out test maps
    "confirm": dict(
        seeds=16,
        first_seed=200,
        steps=500_000,
        eval_every=100_000,
        heldout_maps=1000,
        heldout="test",
        planner_resolution=0.0,
    ),  # results/confirm/PLAN.md: CONFIRM on fresh maps of Env 3's class
    "guided": dict(
        seeds=20,
        first_seed=300,
        steps=500_000,
        eval_every=0,
        heldout="test",
        planner_resolution=0.0,
        guide="residual",
        log_std_init=-3.0,
    ),  # results/guided/PLAN.md: GUIDED learning from the scripted controller (guided_cells)
    "smoke": dict(
        seeds=1,
        first_seed=0,
        steps=1_024,
        eval_every=512,
        unseen_maps=1,
        rollout=32,
        learning_starts=256,
        max_steps=50,
        eval_episodes=5,
        select_seed=SELECT_SEED,
    ),
}
DEVELOPMENT_SEEDS = range(
    10
)  # the learning study's seeds, on which the kit's settings were chosen: not held out
SPEED = {v: x.speed for v, x in GRID.items()}  # env-steps/s of whole runs, for the estimate
BENCH_REFERENCE = {
    "PPO": 11157,
    "IPPO": 3247,
}  # `experiments.py bench` env-steps/s on SPEED's machine, the other core idle
MACHINE = {
    "progress",
    "threads",
    "device",
    "select_seed",
}  # Config fields that do not change what a run learns


def machine_speed(runs, seconds=1.5):
    """Env-steps/s of each variant's whole run on this machine, two runs side by side: the
    median of the runs under runs finished on this host, else SPEED scaled by a short bench
    here (PPO for the feed-forward variants and DDPG, IPPO for those with a GRU or attention)."""
    measured = {}
    for m in (json.loads(p.read_text()) for p in Path(runs).glob("*/meta.json")):
        variant = (
            m.get("command", "").split("--variant ")[-1].split()[0]
            if "--variant " in m.get("command", "")
            else None
        )
        if (
            m.get("hostname") == socket.gethostname()
            and m.get("env_steps", 0) > 10_000
            and variant in SPEED
        ):
            measured.setdefault(variant, []).append(m["steps_per_second"])
    if set(measured) >= set(SPEED):
        return {v: float(np.median(x)) for v, x in measured.items()}
    factor = {
        name: timed_run(name, seconds)["steps_per_second"] / ref
        for name, ref in BENCH_REFERENCE.items()
    }
    like = lambda v: "IPPO" if VARIANTS[v]["gru"] or VARIANTS[v]["attn"] else "PPO"
    return {
        v: float(np.median(measured[v])) if v in measured else SPEED[v] * factor[like(v)]
        for v in SPEED
    }


def run_seconds(kw, speed):
    return (
        kw["steps"] / speed[kw["variant"]] + 5
    )  # the speeds include the evaluations; 5 s start-up


def grid(profile, seeds=None):
    """[(run name, Config overrides)] of a profile, seeds (default the profile's number)
    from its first seed on (100 for the paper and quick grids: held out from the
    development seeds): seed by seed, so that a grid cut off midway holds whole seeds, and
    within a seed the slowest runs first."""
    p = dict(PROFILES[profile])
    n, first = p.pop("seeds"), p.pop("first_seed")
    n = n if seeds is None else seeds
    if profile in ("general", "confirm", "guided"):  # cells of (variant, env, maps, seeds)
        cells = sorted(
            general_cells(n)
            if profile == "general"
            else guided_cells(n)
            if profile == "guided"
            else [(v, 3, "fresh", n) for v in CONFIRM],
            key=lambda c: SPEED[c[0]],
        )
        held = lambda e: dict(heldout_maps=GUIDED_MAPS[e]) if profile == "guided" else {}
        return [
            (
                f"{v}-e{e}-m{m}-s{s}",
                dict(variant=v, env=e, maps=m, seed=s, episodes=10**7, **{**p, **held(e)}),
            )
            for s in range(first, first + n)
            for v, e, m, k in cells
            if s < first + k
        ]
    pairs = sorted(
        ((v, e) for v, x in GRID.items() for e in sorted(x.maps, key=lambda e: e != 3)),
        key=lambda ve: SPEED[ve[0]],
    )
    return [
        (
            f"{v}-e{e}-s{s}",
            dict(variant=v, env=e, seed=s, episodes=10**7, **{**p, **dict(GRID[v].settings)}),
        )
        for s in range(first, first + n)
        for v, e in pairs
    ]


def stale_settings(run, kw):
    """The settings in which a finished run's config.json differs from what the grid would
    train now (the defaults with kw), e.g. after a default changed: [(field, then, now)],
    its fields (one it does not record counts as the default); env.py's constants
    are not compared."""
    want = asdict(replace(Config(), **VARIANTS[kw["variant"]], **kw))
    try:
        have = json.loads((Path(run) / "config.json").read_text())
        assert isinstance(have, dict), "not a JSON object"
    except (OSError, ValueError, AssertionError) as e:
        fail(
            f"{run} has a meta.json but no readable config.json ({e}): "
            "move the run away and run again"
        )
    then = asdict(recorded_config(have))
    moot = (
        set() if want["algo"] == "ppo" and want["ou"] else {"ou_likelihood"}
    )  # no PPO with OU noise: no such law
    return [(k, then[k], v) for k, v in want.items() if k not in MACHINE | moot and then[k] != v]


def job_lines(profile, seeds, runs, jobs=2, everything=False, measure=True):
    """One `ippo.py train` command per run not finished yet under runs (all with
    everything=True), and a one-line plan with a time estimate on stderr, from this
    machine's speed (machine_speed; with measure=False, SPEED's). A finished run trained
    with other settings stops it: counting it would mix two settings in one grid."""
    planned = grid(profile, seeds)
    done = {name for name, _ in planned if (Path(runs) / name / "meta.json").is_file()}
    stale = [
        (name, d)
        for name, kw in planned
        if name in done and (d := stale_settings(Path(runs) / name, kw))
    ]
    if stale:
        name, diff = stale[0]
        fail(
            f"{len(stale)} finished run(s) under {runs} were trained with other settings than the "
            f"{profile} profile's now ({name}: "
            + ", ".join(f"{k} {a!r}, now {b!r}" for k, a, b in diff[:3])
            + (f" and {len(diff) - 3} more" if len(diff) > 3 else "")
            + "): move them away or pass another --runs folder"
        )
    todo = [(name, kw) for name, kw in planned if everything or name not in done]
    slow = sum(run_seconds(kw, SPEED) for _, kw in todo) > 120  # worth a few seconds of measuring
    speed = machine_speed(runs) if measure and slow else SPEED
    lines = [
        shlex.join(
            [sys.executable, str(HERE / "ippo.py"), "train", "--no-progress"]
            + [x for k, v in kw.items() for x in (flag(k), str(v))]
            + ["--out", str(Path(runs) / name)]
        )
        for name, kw in todo
    ]
    minutes = sum(run_seconds(kw, speed) for _, kw in todo) / max(1, min(jobs, len(todo))) / 60
    print(
        f"grid {profile}: {len(planned)} runs, {len(planned) - len(todo)} finished, {len(todo)} to "
        f"do; estimated {minutes:.0f} min with {jobs} parallel jobs"
        + (" (this machine's speed)" if speed is not SPEED else ""),
        file=sys.stderr,
    )
    return lines


def env_steps_so_far(run):
    """Env steps of a run in training: the last row of the curve.csv in its hidden
    partial folder."""
    for curve in Path(run).parent.glob(f".{Path(run).name}.partial-*/curve.csv"):
        with open(curve, "rb") as f:
            f.seek(max(0, curve.stat().st_size - 4096))
            rows = f.read().decode(errors="replace").strip().splitlines()
        try:
            return int(rows[-1].split(",")[1])
        except (IndexError, ValueError):  # no episode finished yet, or only the header
            return 0
    return 0


def todo_runs(todo):
    """The runs of a file of job_lines' commands: [(run folder, dict(variant, steps))]; a
    file missing, unreadable or not of such commands stops it with a one-line error."""
    try:
        lines = Path(todo).read_text().splitlines()
    except FileNotFoundError:
        fail(f"--todo {todo}: no such file (the commands of `experiments.py jobs`)")
    except (OSError, UnicodeDecodeError) as e:
        fail(f"--todo {todo}: cannot read it ({getattr(e, 'strerror', None) or e})")
    runs = []
    for i, line in enumerate(lines, 1):
        try:
            argv = shlex.split(line)
            arg = lambda name, argv=argv: argv[argv.index(name) + 1]
            runs.append(
                (Path(arg("--out")), dict(variant=arg("--variant"), steps=int(arg("--steps"))))
            )
        except (ValueError, IndexError):
            fail(
                f"--todo {todo}: line {i} is not an `ippo.py train` "
                "command of `experiments.py jobs`"
            )
    return runs


def grid_status(runs, elapsed):
    """One line on runs [(folder, kw)] in training for elapsed seconds: runs finished and
    training, env steps, time elapsed and to go (the share of the work done so far, each
    run weighted by its SPEED-estimated time, taken as the rate of what is left)."""
    done = total = steps = finished = training = 0
    for (
        out,
        kw,
    ) in runs:  # finished: its record is written (the last env step is followed by the evaluation)
        end = (out / "meta.json").is_file()
        k = kw["steps"] if end else min(kw["steps"], env_steps_so_far(out))
        finished, training = finished + end, training + (not end and k > 0)
        cost = run_seconds(kw, SPEED)
        done, total, steps = done + cost * k / kw["steps"], total + cost, steps + k
    to_go = f"about {elapsed * (total - done) / done / 60:.0f} min to go" if done else "estimating"
    return (
        f"grid: {finished} of {len(runs)} runs finished, {training} training; {steps / 1e6:.2f} of "
        f"{sum(kw['steps'] for _, kw in runs) / 1e6:.2f} M env steps; "
        f"{elapsed / 60:.1f} min elapsed, {to_go}"
    )


def watch(todo, every=60.0, poll=1.0, parent=None):
    """Every `every` seconds a grid_status line, until every run of the todo file has finished
    or its parent process (parent, or the one at the start) is gone: it checks
    every poll seconds."""
    runs, t0, parent = todo_runs(todo), time.time(), parent or os.getppid()
    while runs:
        wake = time.time() + every
        while (left := wake - time.time()) > 0:
            time.sleep(min(poll, left))
            if os.getppid() != parent:  # reparented: whoever started it has stopped
                return
        print(grid_status(runs, time.time() - t0), flush=True)
        if all((out / "meta.json").is_file() for out, _ in runs):
            return


# -- the report: Figures 11-17 and Tables 1-5 from whatever runs exist, the paper's values
# -- beside ours, and what the paper lacks (intervals over seeds, permutation tests,
# -- smoothness, unseen maps) -------------------------------------------------------------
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
CURVE_COLUMNS = [
    "episode",
    "env_steps",
    "return",
    "success",
    "steps",
]  # the curve.csv columns the report keeps


def table2_rows():
    """(name, default, source in the paper or None, help) of every hyper-parameter: the
    generated Table 2 (the env's constants are env.py's EnvConfig)."""
    return [
        (f.name, f.default, f.metadata["paper"], f.metadata["help"])
        for f in fields(Config)
        if f.metadata["table2"]
    ]


FIGURE_TYPES = ("png", "pdf", "svg")  # what `experiments.py map` writes


def paper_row(e, v):
    """The paper's Table 4-5 row of variant v on Env e, or empty cells where the paper has none."""
    x = GRID.get(v)
    return (x and x.paper_table or {}).get(e, (None,) * 6)


def read_table(path):
    """A CSV written by train as a dict of float arrays, one per column."""
    with open(path) as f:
        rows = list(csv.reader(f))
    return {
        k: np.array([float(r[i]) if r[i] not in ("", "None") else np.nan for r in rows[1:]])
        for i, k in enumerate(rows[0])
    }


def load_grid(runs):
    """Every finished run directly under runs (meta.json, written last, marks one)."""
    recs = []
    for d in sorted(
        p.parent for p in Path(runs).glob("*/meta.json") if not p.parent.name.startswith(".")
    ):

        def rd(name, d=d):
            try:
                return json.loads((d / name).read_text()) if (d / name).is_file() else None
            except ValueError as e:
                fail(f"{d}/{name} is corrupt ({e}): move the run away, or train it again")

        cfg, ev = rd("config.json"), rd("eval.json")
        if not isinstance(cfg, dict) or not isinstance(ev, dict) or "summary" not in ev:
            fail(
                f"{d} has a meta.json but no readable config.json and eval.json: "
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
                meta=rd("meta.json"),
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


RULE = (
    "SCRIPTED"  # the scripted controller (scripted.py): the policies' inputs, a rule, no training
)


RULE_PROTOCOL = (
    "task",
    "max_steps",
    "eval_seed",
    "eval_episodes",
    "eval_jitter",
    "planner_resolution",
)


def rule_record(env_id, like=None, known=None, heldout=None, n=0):
    """The scripted controller evaluated as a run of the grid is, as a record like load_grid's with
    one "seed", under the evaluation protocol (RULE_PROTOCOL) of the run config like (a dict;
    default: Config's): the paper map's evaluation episodes (eval.json's place), each with its
    optimum from known {goal: J} (a learned run's eval.json on the same episodes) or planned; with
    heldout, also the first n maps of that use (heldout.json's place; heldout_optima gives their
    optima). No training: no curve, no evaluations during training, no selected policy."""
    from planner import plan_energy_optimal
    from scripted import ScriptedController

    protocol = {k: v for k, v in (like or {}).items() if k in RULE_PROTOCOL}
    cfg = Config(
        env=env_id, **protocol, **(dict(heldout=heldout, heldout_maps=n) if heldout else {})
    )
    cpu = torch.device("cpu")
    env = ippo.make_env(cfg, cfg.eval_episodes, cfg.eval_seed, evaluation=True)
    ev = ippo.evaluate(ScriptedController.for_env(env), env, cfg.eval_seed, cpu)
    for e in (
        ev["episodes"] if known or cfg.planner_resolution else ()
    ):  # as the run's record has them
        e["optimum_J"] = (known or {}).get(tuple(e["goal"])) or plan_energy_optimal(
            env.pool[0], cfg.planner_resolution or GENERAL_RES, e["path"][0], e["goal"], cfg=env.cfg
        )["energy_J"]
        e["energy_ratio"] = e["energy_J"] / e["optimum_J"]
    ev["summary"] = ippo.summarise(ev["episodes"])
    held = None
    if heldout:
        env = ippo.make_env(cfg, n, cfg.eval_seed, evaluation=True, heldout=True)
        held = dict(
            ippo.evaluate(ScriptedController.for_env(env), env, cfg.eval_seed, cpu),
            maps=[m.name for m in env.pool],
        )
    return dict(
        dir=None,
        env=env_id,
        variant=RULE,
        seed="–",
        cfg=asdict(cfg),
        meta={},
        eval=ev,
        s=ev["summary"],
        unseen=[],
        evals=None,
        maps="fresh" if heldout else "",
        heldout=held,
        best=None,
    )


def start_only(e):
    """An evaluation episode with its start in place of its path (the optimum's start)."""
    return dict({k: v for k, v in e.items() if k != "path"}, start=e.get("start") or e["path"][0])


def save_rule(r, out):
    """A rule_record's evaluations as out/scripted/NAME.json: the paper map's (each path kept) and
    the held-out maps' (each episode's start in place of its path, a failed episode's path kept)."""
    (out / "scripted").mkdir(parents=True, exist_ok=True)
    held = r["heldout"] and dict(
        r["heldout"],
        episodes=[start_only(e) if e["success"] else e for e in r["heldout"]["episodes"]],
    )
    name = f"{RULE}-env{r['env']}" + (
        f"-{r['cfg']['heldout']}{len(held['episodes'])}" if held else ""
    )
    write_json(
        out / "scripted" / f"{name}.json", dict(eval=r["eval"], heldout=held, config=r["cfg"])
    )


def paper_optima(recs, env_id):
    """{goal: optimum J} of the evaluation episodes of recs on Env env_id's paper map (every
    run's episodes have the same starts and goals: the evaluation seed draws them)."""
    return {
        tuple(e["goal"]): e["optimum_J"]
        for r in recs
        if r["env"] == env_id
        for e in r["eval"]["episodes"]
        if "optimum_J" in e
    }


def rule_cells(recs, envs=(1, 2, 3)):
    """{(env, RULE): [the rule's record]} on the paper maps that recs have runs on."""
    like = {r["env"]: r["cfg"] for r in recs}  # the evaluation protocol: every run of a grid's
    return {(e, RULE): [rule_record(e, like[e], paper_optima(recs, e))] for e in envs if e in like}


def cells_of(recs):
    """{(env, variant): runs} of a grid's records: the cells the paper report and
    its ledger read."""
    by = {}
    for r in recs:
        by.setdefault((r["env"], r["variant"]), []).append(r)
    return by


def best_evaluation(evals):
    """The best success % of a run's evaluations during training (evals.csv as read by
    read_table) and the env steps of its first occurrence; (None, None) without any."""
    if not evals or not len(evals["success_rate"]):
        return (None, None)
    i = int(np.nanargmax(evals["success_rate"]))
    return (100 * float(evals["success_rate"][i]), int(evals["env_steps"][i]))


def bootstrap_ci(x, n=10_000, seed=0):
    """95 % percentile bootstrap interval of the mean of x (x: one value per seed)."""
    x = np.asarray(x, float)
    if len(x) < 2:
        return (np.nan, np.nan)
    means = x[np.random.default_rng(seed).integers(0, len(x), (n, len(x)))].mean(1)
    return tuple(float(v) for v in np.percentile(means, [2.5, 97.5]))


def permutation_p(a, b, n=20_000, seed=0):
    """Two-sided permutation test of equal means of a and b (per-seed values): exact over
    every split of the pooled values when there are at most n splits, else n random ones and
    the observed split (so p >= 1 / (n + 1), never 0)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not len(a) or not len(b):
        return np.nan
    pool, k = np.concatenate([a, b]), len(a)
    if math.comb(len(pool), k) <= n:
        picks = np.array(list(itertools.combinations(range(len(pool)), k)))
    else:
        picks = np.vstack(
            [np.arange(k), np.argsort(np.random.default_rng(seed).random((n, len(pool))), 1)[:, :k]]
        )
    mask = np.zeros((len(picks), len(pool)), bool)
    mask[np.arange(len(picks))[:, None], picks] = True
    diff = (mask @ pool) / k - (~mask @ pool) / (len(pool) - k)
    return float(np.mean(np.abs(diff) >= abs(a.mean() - b.mean()) - 1e-12))


def bootstrap_diff_ci(a, b, n=10_000, seed=0, relative=False):
    """95 % percentile bootstrap interval of mean(a) - mean(b) (a, b: one value per seed
    each, resampled independently), or with relative of 100 (mean(a) / mean(b) - 1) %;
    (nan, nan) with fewer than two seeds on a side."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2:
        return (np.nan, np.nan)
    rng = np.random.default_rng(seed)
    ma, mb = (
        a[rng.integers(0, len(a), (n, len(a)))].mean(1),
        b[rng.integers(0, len(b), (n, len(b)))].mean(1),
    )
    return tuple(
        float(v) for v in np.percentile(100 * (ma / mb - 1) if relative else ma - mb, [2.5, 97.5])
    )


def holm(pvalues):
    """Holm's step-down adjusted p-values, in the order given: the k-th smallest of the m
    finite p-values times (m - k + 1), never below an adjusted smaller one, at most 1; a
    NaN (no test) stays NaN and does not count in m."""
    p = np.asarray(pvalues, float)
    idx = np.flatnonzero(~np.isnan(p))
    order = idx[np.argsort(p[idx], kind="stable")]
    adjusted = np.full(len(p), np.nan)
    adjusted[order] = np.minimum(
        1.0, np.maximum.accumulate(p[order] * (len(order) - np.arange(len(order))))
    )
    return adjusted.tolist()


def smallest_p(na, nb, n=20_000):
    """The smallest p permutation_p can give for na against nb seeds: exact enumeration, the
    most extreme split(s) of C(na + nb, na), two of them when the sides are equal;
    else 1 / (n + 1)."""
    if not (na and nb):
        return np.nan
    return (
        (2 if na == nb else 1) / math.comb(na + nb, na)
        if math.comb(na + nb, na) <= n
        else 1 / (n + 1)
    )


def stat(values, scale=1.0):
    """(mean, CI low, CI high) of per-seed values, None values left out; None if empty."""
    x = np.array([v for v in values if v is not None], float) * scale
    return (float(x.mean()),) + bootstrap_ci(x) if len(x) else None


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


def write_table(out, name, header, rows, digits=1):
    """name.md and name.csv; a (mean, low, high) cell is "mean [low, high]" in Markdown
    and three columns in CSV. Returns the Markdown."""
    fmt = lambda v: (
        "–"
        if v is None or (isinstance(v, float) and np.isnan(v))
        else f"{v:,.{digits}f}"
        if isinstance(v, float)
        else str(v)
    )
    cell = lambda v: (
        fmt(v[0]) + ("" if np.isnan(v[1]) else f" [{fmt(v[1])}, {fmt(v[2])}]")
        if isinstance(v, tuple)
        else fmt(v)
    )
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
    so that `experiments.py report --runs out/runs` rebuilds the same report and reproduce.sh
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


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, out, name):
    """PNG and PDF, without a creation date, so that the same runs give the same files."""
    for ext, meta in (
        ("png", {"Software": None}),
        ("pdf", {"CreationDate": None, "Producer": None}),
    ):
        atomic_write(
            out / f"{name}.{ext}",
            lambda p, meta=meta: fig.savefig(p, dpi=110, bbox_inches="tight", metadata=meta),
        )
    pyplot().close(fig)


def drawn_episode(ev):
    """The evaluation episode that Figures 14-16 draw: the first success, else the first."""
    return next((x for x in ev["episodes"] if x["success"]), ev["episodes"][0])


def draw_map(ax, m, ztop=10.0, legend=False):
    """A map on a matplotlib 3D axis: obstacles, cross-map walls (red), start and goal; z
    from 0 to ztop m; with legend, a legend naming them."""
    b, ang = m.boxes, np.linspace(0, 2 * np.pi, 24)
    is_wall = np.isin(np.arange(len(b)), m.walls)
    for sel, colour in ((~is_wall, "#9aa5b1"), (is_wall, "#c0504d")):
        if sel.any():
            ax.bar3d(
                *b[sel, :3].T,
                *(b[sel, 3:] - b[sel, :3]).T,
                color=colour,
                alpha=0.5,
                edgecolor="none",
            )
    for cx, cy, r, z0, z1 in m.cylinders:
        ax.plot_surface(
            cx + r * np.cos(ang)[None].repeat(2, 0),
            cy + r * np.sin(ang)[None].repeat(2, 0),
            np.array([[z0], [z1]]).repeat(24, 1),
            color="#7f8c9a",
            alpha=0.6,
            linewidth=0,
        )
    ax.scatter(*m.start, color="red", s=40)
    ax.scatter(*m.goal, color="red", marker="*", s=160)
    ax.set(
        xlim=(0, m.size[0]),
        ylim=(0, m.size[1]),
        zlim=(0, ztop),
        xlabel="x (m)",
        ylabel="y (m)",
        zticks=np.arange(0, ztop + 1e-9, 5 if ztop <= 25 else 10),
    )
    if legend:
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        ax.legend(
            handles=[
                Patch(color="#c0504d", alpha=0.5, label="cross-map walls"),
                Patch(color="#9aa5b1", alpha=0.6, label="other obstacles"),
                Line2D([], [], color="red", marker="o", ls="", label="start"),
                Line2D([], [], color="red", marker="*", ms=12, ls="", label="goal"),
            ],
            fontsize=7,
            loc="upper left",
        )
    ax.set_zlabel("z (m)", labelpad=-2)
    ax.set_box_aspect((1, 1, 0.3), zoom=0.82)  # room for the z label inside the panel


def path_ztop(paths, least=10.0):
    """The top of a z range in m, a multiple of 5, that holds every point of paths [(k, 3)]
    and at least least m."""
    top = max([least] + [float(np.max(np.asarray(p, float)[:, 2])) for p in paths if len(p)])
    return float(5 * math.ceil(top / 5 - 1e-9))


def explore_share(cfg):
    """The share of a run's training episodes with an exploring start: its task's (env.py's
    TASKS) under its env_kwargs."""
    from env import TASKS, EnvConfig

    kw = dict(TASKS[cfg["task"]], **json.loads(cfg["env_kwargs"] or "{}"))
    return float(kw.get("explore_starts", EnvConfig.explore_starts))


def draw_path(ax, path, flight_z=0.2):
    """A path (k, 3): its ground segments green, its flight segments blue."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    p = np.asarray(path, float)
    fly = (p[:-1, 2] > flight_z) | (p[1:, 2] > flight_z)
    for sel, colour, label in ((~fly, "#2e8b57", "ground"), (fly, "#1f5fbf", "flight")):
        if sel.any():
            ax.add_collection3d(
                Line3DCollection(
                    [p[i : i + 2] for i in np.flatnonzero(sel)],
                    colors=colour,
                    linewidths=2,
                    label=label,
                )
            )
    ax.legend(fontsize=7, loc="upper left")


def draw_map_file(env_id, path, map_seed=None):
    """One map in 3D with its energy-optimal path (a paper map, or an unseen one)."""
    from env import make_map
    from planner import plan_energy_optimal

    check_map_seed(map_seed, "map")
    check_output_file(path, "map", FIGURE_TYPES)
    m = make_map(env_id, map_seed)
    plan = plan_energy_optimal(m, 0.5)
    ax = (fig := pyplot().figure(figsize=(7, 6))).add_subplot(projection="3d")
    draw_map(ax, m, path_ztop([plan["path"]]))
    draw_path(ax, plan["path"])
    ax.set_title(
        f"{m.name}: optimal {plan['energy_J'] / 1000:.2f} kJ, {plan['length']:.1f} m "
        f"({plan['flight_length']:.1f} m flown)"
    )
    fig.savefig(path, dpi=120, bbox_inches="tight")
    print(f"wrote {path}")


def band(ax, curves, label, n=80):
    """Seed mean of curves [(env steps, y)] on a shared grid, and a band from the worst
    to the best seed."""
    curves = [(x, y) for x, y in curves if len(x) > 1]
    if curves:
        grid = np.linspace(max(x[0] for x, _ in curves), min(x[-1] for x, _ in curves), n)
        ys = np.array([np.interp(grid, x, y) for x, y in curves])
        (line,) = ax.plot(
            grid / 1e6,
            ys.mean(0),
            label=f"{label} ({len(curves)} seed{'s' * (len(curves) > 1)}"
            + ("; band: worst to best seed)" if len(curves) > 1 else ")"),
        )
        ax.fill_between(grid / 1e6, ys.min(0), ys.max(0), color=line.get_color(), alpha=0.15)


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


def unseen_success(r):
    """A run's success % on its unseen maps (the mean over the maps), None without any."""
    return (
        100 * float(np.mean([u["summary"]["success_rate"] for u in r["unseen"]]))
        if r["unseen"]
        else None
    )


def unseen_success_energy(r):
    """A run's mean energy in J over the successful episodes on all its unseen maps (each
    map's success_mean_energy_J weighted by its successes, as Table 4 on the paper map);
    None without a success."""
    wins = [
        (u["summary"]["success_rate"] * u["summary"]["n"], u["summary"]["success_mean_energy_J"])
        for u in r["unseen"]
        if u["summary"]["success_mean_energy_J"] is not None
    ]
    return sum(k * j for k, j in wins) / sum(k for k, _ in wins) if wins else None


LEARNT = 0.9  # learning speed: the first evaluation during training with at least this success


def learning_speed(r, level=LEARNT):
    """A run's learning speed from its evaluations during training (evals.csv): steps, the
    env steps to the first evaluation with success >= level (the run's env steps, its
    budget, when none gets there: reached False); seconds, the wall time to it (measured at that
    evaluation, meta.json's eval_wall_time_s, where the run recorded it: measured_wall; else
    interpolated, wall_time_s x steps / env_steps); auc, the area under the evaluation success curve
    (trapezoid over env steps, over the budget: 1.0 = 100 % from the start); fell_back, an
    evaluation below level after the first that reached it. None without evaluations."""
    ev = r["evals"]
    if not ev or not len(ev["success_rate"]):
        return None
    x, y, budget = ev["env_steps"], ev["success_rate"], max(1, r["meta"]["env_steps"])
    hit = np.flatnonzero(y >= level - 1e-9)
    steps = float(x[hit[0]]) if len(hit) else float(budget)
    walls = r["meta"].get(
        "eval_wall_time_s"
    )  # measured at each evaluation (newer runs), else interpolated
    measured = walls is not None and len(walls) == len(x)
    seconds = walls[hit[0]] if measured and len(hit) else r["meta"]["wall_time_s"] * steps / budget
    return dict(
        steps=steps,
        reached=bool(len(hit)),
        seconds=seconds,
        measured_wall=measured,
        auc=float(np.trapezoid(y, x) / budget),
        fell_back=bool(len(hit) and (y[hit[0] :] < level - 1e-9).any()),
    )


def learning_speed_rows(by):
    """The learning-speed table: per map and variant, the seed means (and intervals) of
    learning_speed's env steps (millions) and wall time to the first evaluation >= LEARNT,
    the seeds that never reach it (counted at their budget in the means), the area under
    the evaluation success curve, and the seeds that fall back below LEARNT after reaching it."""
    rows = []
    for e, v in sorted(by):
        ls = [x for x in map(learning_speed, by[(e, v)]) if x is not None]
        rows.append(
            (
                e,
                v,
                len(ls),
                stat([x["steps"] for x in ls], 1e-6),
                stat([x["seconds"] for x in ls]),
                sum(not x["reached"] for x in ls),
                stat([x["auc"] for x in ls]),
                f"{sum(x['fell_back'] for x in ls)} of {sum(x['reached'] for x in ls)}"
                if ls
                else "–",
            )
        )
    return rows


CEILING, ALPHA = 97.0, 0.05  # the ledger: success % at which a test has no power; Holm's level
SELECTED = ", selected"  # how a level row on the selected policies (--select-seed) names its map


def steps_to_learnt(r):
    """learning_speed's env steps in millions (None without evaluations), for the ledgers."""
    return None if (x := learning_speed(r)) is None else x["steps"] / 1e6


def seconds_to_learnt(r):
    """learning_speed's wall time in s (None without evaluations): it depends on the machine
    and on what ran beside each run (the committed grid: two runs at a time)."""
    return None if (x := learning_speed(r)) is None else x["seconds"]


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
                comparison=f"{a} − {b if not level else f'the paper ({b:.1f})'}, Env {e}: {label}",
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


GOAL_SUCCESS, GOAL_RATIO = (
    0.9,
    1.5,
)  # the energy goal: success >= 90 % at <= 1.5 x the planner's energy


def energy_ratio(r):
    """The energy over the planner's optimum of a run's successful final-evaluation episodes,
    each against the optimum from its own start to its own goal (the record's
    success_mean_energy_ratio); None without a success, or for a run evaluated
    without the planner."""
    return r["s"].get("success_mean_energy_ratio")


def at_goal(r):
    """Whether a run meets the goal: success >= GOAL_SUCCESS and energy_ratio <= GOAL_RATIO."""
    ratio = energy_ratio(r)
    return r["s"]["success_rate"] >= GOAL_SUCCESS and ratio is not None and ratio <= GOAL_RATIO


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


def manifest_lines(recs, profile, seeds, runs, report_s, commit):
    """A report README's manifest of the runs (and of the runs still missing), as Markdown lines."""
    metas = [r["meta"] for r in recs]
    expected = [name for name, _ in grid(profile, seeds)] if profile in PROFILES else []
    missing = sorted(set(expected) - {r["dir"].name for r in recs})
    other = sorted(r["dir"].name for r in recs if expected and r["dir"].name not in expected)
    starts = [time.mktime(time.strptime(m["started"], "%Y-%m-%d %H:%M:%S")) for m in metas]
    span = (
        max(s + m["wall_time_s"] for s, m in zip(starts, metas, strict=True)) - min(starts)
        if metas
        else 0
    )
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
            "; ".join(f"{s:,} env steps" for s in sorted({r["cfg"]["steps"] for r in recs})) or "–",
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
            f"{', '.join(sorted({str(m.get('cpu_capability', 'not recorded')) for m in metas}) or '–')}",  # noqa: E501
        ),
        (
            "wall time",
            f"training {sum(m['wall_time_s'] for m in metas) / 3600:.2f} h in all, "
            f"{span / 3600:.2f} h from the first start to the last end; "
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


RULE_TEXT = (
    f"{RULE} is the scripted controller of `scripted.py`: a rule that reads the policies' "
    "observation only (position, velocity, goal offset, the 11 rays), with no training, evaluated "
    "by the report itself on the same episodes (a deterministic rule: one value, no seeds; its "
    "evaluations in `scripted/`). Against it the ledger has no test: the seeds' 95 % interval "
    "decides. Its energy can fall below the lattice optimum's: the lattice (0.5 m) is no strict "
    "bound, a path off it is shorter and tops a wall by 5 cm."
)


def write_report_readme(out, recs, md, profile, seeds, runs, report_s, commit):
    """out/README.md: the manifest of the runs (and the runs still missing), then every
    figure and table."""
    text = [
        "# Results: the paper's figures and tables, regenerated by the kit",
        "",
        "Written by `python experiments.py report` (the last step of `bash reproduce.sh`) from "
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
                f"ablation's curve.csv): `python experiments.py report --runs {out}/runs --out "
                "DIR` rebuilds this report from them",
            ),
            ("policies", policies_line(out)),
            ("scripted", f"the scripted controller's evaluations ({RULE}), made by this report"),
            ("study", "the learning study, its report (`study/README.md`) and records"),
        )
        if (out / d).is_dir()
    ]
    atomic_write(out / "README.md", lambda p: p.write_text("\n".join(text)))


# -- the general study (beyond the paper): trained on maps of a class, tested on held-out test
# -- maps that no choice saw; `experiments.py report --profile general` --------------------
GENERAL_MAPS = (
    "1",
    "4",
    "16",
    "64",
    "fresh",
)  # distinct training maps of the memorisation curve (Env 3's class)
GENERALISTS = (
    "IPPO",
    "PPO",
)  # the paper's method and its base, also trained on Env 1 and Env 2's classes
GENERAL_RES = 0.5  # the planner's lattice for the test maps' optima, m
CONFIRM = ("IPPO", "PPO", "PPO_GRU")  # the confirmatory study's variants (results/confirm/PLAN.md)


def general_cells(n):
    """The general grid: [(variant, env, training maps, seeds)]. IPPO and PPO on 1, 4, 16
    and 64 training maps of Env 3's class with half the seeds; every ablation variant on
    fresh maps (a new one every episode) with all n; IPPO and PPO on fresh maps of Env 1 and
    2's classes with half the seeds."""
    half = max(1, n // 2)
    return (
        [(v, 3, m, half) for v in GENERALISTS for m in GENERAL_MAPS[:-1]]
        + [(v, 3, "fresh", n) for v in ABLATION]
        + [(v, e, "fresh", half) for v in GENERALISTS for e in (1, 2)]
    )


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
        [
            "env",
            "variant",
            "seeds with evaluations",
            f"M env steps to the first test-map evaluation ≥ {100 * LEARNT:g} % "
            "(never: the budget)",
            "wall time s to it",
            f"seeds never reaching {100 * LEARNT:g} %",
            "area under the test-map success curve",
            f"seeds falling back below {100 * LEARNT:g} %",
        ],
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
        f"The goal: ≥ {100 * GOAL_SUCCESS:g} % on every class at ≤ {GOAL_RATIO:g} × the optimum",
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
        "Written by `python experiments.py report --profile general` from the run records alone. "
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


# -- the confirmatory study (beyond the paper): results/confirm/PLAN.md, followed as written -------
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
        + [(f"{RULE} (no training; exploratory, not in the plan)", "–", *endpoints([rule]), "–")]
        * bool(rule),
        2,
    )
    md["confirm_speed"] = write_table(
        out,
        "confirm_speed",
        [
            "env",
            "variant",
            "seeds with evaluations",
            f"M env steps to the first test-map evaluation ≥ {100 * LEARNT:g} % "
            "(never: the budget)",
            "wall time s to it",
            f"seeds never reaching {100 * LEARNT:g} %",
            "area under the test-map success curve",
            f"seeds falling back below {100 * LEARNT:g} %",
        ],
        learning_speed_rows(cells),
        3,
    )
    fmt = lambda x: "–" if x is None else f"{x:.3g}"
    md["confirm_seeds"] = write_table(
        out,
        "confirm_seeds",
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
            for v in CONFIRM
            for r in sorted(cells[3, v], key=lambda r: r["seed"])
        ],
    )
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
        rows, md = (
            [],
            {
                name: "Withheld until all of the plan's runs are in (the plan fixes the number of "
                "seeds; nothing is computed from the records before)."
                for name, _ in CONFIRM_REPORT
            },
        )
    else:
        rule = rule_record(
            3, recs[0]["cfg"], paper_optima(recs, 3), "test", len(recs[0]["heldout"]["maps"])
        )
        heldout_optima(recs + [rule], out)
        md, rows = confirm_tables(recs, out, rule)
        confirm_figure(recs, out)
        save_rule(rule, out)
    log = CONFIRM_LOG + (
        [
            (
                f"{len(missing)} of the plan's {len(planned)} runs are missing "
                f"({', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}).",
                "The study has not finished: the next `bash reproduce.sh --profile confirm` "
                "resumes it (copy `runs/` here to `runs/confirm/` first).",
            )
        ]
        if missing
        else []
    )
    text = [
        "# The confirmatory study: three of the paper's claims where success is not at the ceiling",
        "",
        "Written by `python experiments.py report --profile confirm` from the run records alone, "
        "following [the plan](PLAN.md), which was committed before the study's first run. IPPO, "
        "PPO and PPO_GRU are trained on fresh maps of Env 3's class (500,000 env steps, seeds "
        f"{first}–{first + PROFILES['confirm']['seeds'] - 1}) and tested on the class's first "
        "1,000 test maps (map seeds 20,000–20,999), one episode each; the last policy of each "
        "run. Each endpoint is one value per seed; each test is a two-sided permutation test of "
        "the seed means, with Holm's correction over the three primary tests. The "
        "scripted controller's row (" + RULE + ") is exploratory: the plan "
        "does not name it.",
        "",
        *manifest_lines(recs, "confirm", seeds, runs, time.time() - t0, commit),
        "",
        "## Was the plan followed?",
        "",
        "Yes, except as logged here:" if log else "Yes: no deviation.",
        "",
    ]
    text += [f"- {what} *Why:* {why}" for what, why in log] + [""]
    if CONFIRM_RERUNS:
        text += [
            "Runs that did not finish and were rerun with the same seed and command, "
            "as the plan provides:",
            "",
        ]
        text += [f"- `{run}`: {why}" for run, why in CONFIRM_RERUNS] + [""]
    for name, title in CONFIRM_REPORT:
        text += [
            f"## {title}",
            "",
            f"![{name}]({name}.png)" if name.startswith("fig") and not missing else md[name],
            "",
        ]
    text += [
        "- `runs/`: the run records behind every number here, without the models; `heldout.json` "
        "with each episode's start instead of its path. `heldout_optima.csv`: "
        "the optimum of every test episode."
    ]
    text += [
        f"- `scripted/`: the scripted controller's evaluation ({RULE}), made by this report."
    ] * (not missing)
    atomic_write(out / "README.md", lambda p: p.write_text("\n".join(text)))
    print(f"report: {len(recs)} runs -> {out}/README.md")
    return rows


# -- the guided comparison (results/guided/PLAN.md): IPPO against PPO where learning starts from
# -- the scripted controller (the learning study's section 23, `residual`) -------------------------
GUIDED = ("IPPO", "PPO")  # the comparison's variants
GUIDED_SETTINGS = dict(guide="residual", log_std_init=-3.0)  # the method: ippo.py train's flags
GUIDED_MAPS = {3: 1000, 1: 100, 2: 100}  # test maps per class (1, 2: the exploratory profile's)
GUIDED_OTHER_SEEDS = 4  # seeds of the exploratory profile on Env 1 and Env 2's classes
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


def guided_cells(n):
    """The profile's cells (variant, env, training maps, seeds): the plan's on Env 3's class, n
    seeds, and the exploratory profile on Env 1 and Env 2's classes."""
    return [(v, 3, "64", n) for v in GUIDED] + [
        (v, e, "64", min(n, GUIDED_OTHER_SEEDS)) for e in (1, 2) for v in GUIDED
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
    fmt = lambda x: "–" if x is None else f"{x:.3g}"
    md["guided_seeds"] = write_table(
        out,
        "guided_seeds",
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
            for v in GUIDED
            for r in sorted(cells[3, v], key=lambda r: r["seed"])
        ],
    )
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
        rows, md = (
            [],
            {
                name: "Withheld until all of the plan's runs are in (the plan fixes the number of "
                "seeds; nothing is computed from the records before)."
                for name, _ in GUIDED_REPORT
            },
        )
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
    log = GUIDED_LOG + (
        [
            (
                f"{len(missing)} of the plan's {len(planned)} runs are missing "
                f"({', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}).",
                "The comparison has not finished: the next `bash reproduce.sh --profile guided` "
                "resumes it.",
            )
        ]
        if missing
        else []
    )
    n = PROFILES["guided"]["seeds"]
    text = [
        "# The guided comparison: IPPO against PPO where learning starts from the scripted "
        "controller",
        "",
        "Written by `python experiments.py report --profile guided` from the run records alone, "
        "following [the plan](PLAN.md), which was committed before the comparison's first run. "
        "IPPO and PPO learn a correction to the scripted controller's actions (`--guide residual "
        "--log-std-init -3`, the learning study's section 23) on the first 64 training maps of "
        f"Env 3's class (500,000 env steps, seeds {first}–{first + n - 1}) and are tested on the "
        "class's first 1,000 test maps (map seeds 20,000–20,999), one episode each, the last "
        "policy of each run. Each endpoint is one value per seed; each test is a two-sided "
        "permutation test of the seed means, with Holm's correction over G1 and G2. Everything "
        f"against the scripted controller ({RULE}) and on Env 1 and Env 2's classes "
        f"(seeds {first}–{first + GUIDED_OTHER_SEEDS - 1}, 100 test maps) is exploratory.",
        "",
        *manifest_lines(recs, "guided", seeds, runs, time.time() - t0, commit),
        "",
        "## Was the plan followed?",
        "",
        "Yes, except as logged here:" if log else "Yes: no deviation.",
        "",
    ]
    text += [f"- {what} *Why:* {why}" for what, why in log] + [""]
    for name, title in GUIDED_REPORT:
        text += [
            f"## {title}",
            "",
            f"![{name}]({name}.png)" if name.startswith("fig") and not missing else md[name],
            "",
        ]
    text += [
        "- `runs/`: the run records behind every number here, without the models; `heldout.json` "
        "with each episode's start instead of its path. `heldout_optima.csv`: "
        "the optimum of every test episode."
    ]
    text += [
        f"- `scripted/`: the scripted controller's evaluations ({RULE}), made by this report."
    ] * (not missing)
    atomic_write(out / "README.md", lambda p: p.write_text("\n".join(text)))
    print(f"report: {len(recs)} runs -> {out}/README.md")
    return rows


# -- the front README's verdict table, from both ledgers ----------------------------------------
VERDICTS = (
    "<!-- the verdicts: written by `python experiments.py verdicts --readme README.md` -->",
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


# -- the command line ---------------------------------------------------------------------
def positive_seconds(s):
    """--every's type: a finite number of seconds > 0."""
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {s!r}") from None
    if not 0 < v < math.inf:
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {s}")
    return v


def build_parser():
    p = Parser(
        prog="experiments.py",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="cmd", metavar="COMMAND", parser_class=Parser)
    command = lambda name, help, description: sub.add_parser(
        name, help=help, description=description
    )
    j = command(
        "jobs",
        "print one train command per run of a profile's grid not finished yet",
        "Print one `ippo.py train` command per run of the profile's grid not finished yet under "
        "--runs, and on stderr the plan with a time estimate from this machine's speed.",
    )
    r = command(
        "report",
        "Figures 11-17, Tables 1-5 and README.md from the finished runs",
        "Write Figures 11-17, Tables 1-5 and README.md (with the manifest of the runs) to --out "
        "from the finished runs under --runs; the run records go to OUT/runs.",
    )
    for q in (j, r):
        q.add_argument(
            "--profile",
            choices=list(PROFILES),
            default="paper",
            help="grid profile [default paper]",
        )
        q.add_argument(
            "--seeds",
            type=positive_int,
            default=None,
            help="the number of seeds, from the profile's first "
            "(paper, quick: 100; smoke: 0) [default: the profile's]",
        )
        q.add_argument("--runs", default=None, help="run folder [default runs/PROFILE]")
    j.add_argument(
        "--jobs",
        type=positive_int,
        default=os.cpu_count() or 1,
        help="parallel jobs (for the estimate)",
    )
    j.add_argument(
        "--all", action="store_true", help="also the finished runs (e.g. for a cluster's job array)"
    )
    j.add_argument(
        "--out", default=None, help="the report folder to come: checked now, before any training"
    )
    j.add_argument(
        "--no-measure",
        action="store_true",
        help="estimate from the reference speeds, without a bench here",
    )
    r.add_argument(
        "--out",
        default=None,
        help="report folder [default RUNS/report; results (paper) and results/quick "
        "are the committed reports]",
    )
    r.add_argument(
        "--force", action="store_true", help="replace a report in --out made from more runs"
    )
    w = command(
        "watch",
        "while a grid trains, a line on its progress every minute (reproduce.sh runs it)",
        "Until every run of TODO (the commands of `experiments.py jobs`) has finished, or the "
        "process that started it has ended, print one line every --every seconds: runs finished "
        "and training, env steps, time elapsed and to go.",
    )
    w.add_argument("--todo", required=True, help="the file of `experiments.py jobs` commands")
    w.add_argument(
        "--every", type=positive_seconds, default=60.0, help="seconds between lines [default 60]"
    )
    w.add_argument(
        "--parent",
        type=positive_int,
        default=None,
        help="stop when this process, its parent, has ended (reproduce.sh passes its PID, in case "
        "it ends before watch has started) [default: the parent now]",
    )
    b = command(
        "bench",
        "training env-steps per second of every variant on Env 3",
        "Train each variant for --seconds on Env 3 (16 envs, no evaluation) and print its "
        "env-steps per second, rollouts and updates together.",
    )
    b.add_argument("--seconds", type=float, default=4.0, help="seconds of training per variant")
    b.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    b.add_argument(
        "--variants",
        nargs="+",
        choices=list(VARIANTS),
        default=list(VARIANTS),
        help="variants to time",
    )
    v = command(
        "verdicts",
        "the front README's verdict table from the committed ledgers' runs",
        "Print the verdict table of the claims ledger (results/runs) and the general ledger "
        "(results/general/runs), or with --readme FILE write it between FILE's marks.",
    )
    v.add_argument("--readme", default=None, help="the README whose table to rewrite (README.md)")
    mp = command(
        "map",
        "draw map N (1, 2 or 3) in 3D with its energy-optimal path to FILE",
        "Draw map N (1, 2 or 3; --map-seed K: an unseen map of that class) in 3D with its "
        "energy-optimal path to FILE (.png, .pdf or .svg).",
    )
    mp.add_argument("n", type=int, choices=(1, 2, 3), help="map")
    mp.add_argument("file", help="figure file (PNG or PDF)")
    mp.add_argument("--map-seed", type=int, default=None, help="an unseen map of that class")
    return p


def main(argv=None):
    ippo.PROG = "experiments.py"
    parser = build_parser()
    args = parser.parse_args(argv)
    runs = getattr(args, "runs", None) or f"runs/{getattr(args, 'profile', '')}"
    if args.cmd is None:
        fail(
            f"choose a command: {', '.join(parser._subparsers._group_actions[0].choices)} (`python "
            "experiments.py COMMAND --help` says more)"
        )
    elif args.cmd == "jobs":
        if args.out:
            check_report_out(args.out)
        for line in job_lines(
            args.profile, args.seeds, runs, args.jobs, args.all, not args.no_measure
        ):
            print(
                line, flush=True
            )  # a reader that stops early (`jobs | head`) ends it quietly (command_line)
    elif args.cmd == "report":
        report(runs, args.out or Path(runs) / "report", args.profile, args.seeds, args.force)
    elif args.cmd == "map":
        draw_map_file(args.n, args.file, args.map_seed)
    elif args.cmd == "verdicts":
        write_verdicts(args.readme) if args.readme else print(verdict_table())
    elif args.cmd == "bench":
        bench(args.seconds, args.variants, threads=args.threads)
    else:
        try:
            watch(args.todo, args.every, parent=args.parent)
        except (
            KeyboardInterrupt
        ):  # stopped by reproduce.sh (SIGTERM) or Ctrl-C: it has nothing to say
            raise SystemExit(130) from None


if __name__ == "__main__":
    command_line(main)  # Ctrl-C: one line
