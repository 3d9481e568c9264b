"""experiments/jobs.py: running the grid of profiles.py. job_lines prints one `ippo.py train`
command per run not finished yet, with a time estimate from this machine's speed (machine_speed,
run_seconds) and a stop on a finished run trained with other settings (stale_settings); watch
prints the progress of those commands' runs while they train (todo_runs, grid_status); bench
times every variant's training (timed_run). It reads the runs' meta.json, config.json and
partial curves only.
"""

import contextlib
import json
import os
import shlex
import socket
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

import ippo
from ippo import HERE, NO_EPISODE_BUDGET, VARIANTS, Config, fail, train, train_together
from runs import flag, recorded_config

from .profiles import GRID, POPULATION, SPEED, grid


def bench_config(name, env_id=3, threads=1, **overrides):
    """A bench run's Config of variant name: no episode budget, no bar, DDPG learning after
    2,048 env steps (so that its updates are timed too), with overrides."""
    return Config(
        env=env_id,
        episodes=NO_EPISODE_BUDGET,
        progress=False,
        threads=threads,
        learning_starts=2048,
        **dict(VARIANTS[name], **overrides),
    )


def timed_run(name, seconds, env_id=3, threads=1, **overrides):
    """seconds of training of variant name (0: until overrides' steps), no evaluation; its meta
    data (steps_per_second). DDPG starts learning after 2,048 env steps here (instead of
    learning_starts) so that its updates are timed too."""
    torch.optim.Adam(
        [nn.Parameter(torch.zeros(1))]
    )  # pay torch's one-off optimiser import before timing
    return train(
        bench_config(name, env_id, threads, seconds=seconds, **overrides), evaluation=False
    )["meta"]


@contextlib.contextmanager
def update_clock():
    """While open, the trainer's updates (ippo.PPOAgent.update, ippo.ddpg_update) add the
    process time they take, s, to the one-item list it yields: the bench's share of a run's time
    that its updates take (a population shares its members' env and acting calls, never their
    updates)."""
    spent, saved = [0.0], (ippo.PPOAgent.update, ippo.ddpg_update)

    def timed(update):
        def clocked(*args, **kwargs):
            t = time.process_time()
            try:
                return update(*args, **kwargs)
            finally:
                spent[0] += time.process_time() - t

        return clocked

    ippo.PPOAgent.update, ippo.ddpg_update = map(timed, saved)
    try:
        yield spent
    finally:
        ippo.PPOAgent.update, ippo.ddpg_update = saved


def bench(seconds=4.0, variants=tuple(VARIANTS), env_id=3, threads=1, **overrides):
    """End-to-end training env-steps per second (rollouts and updates together) of each
    variant, seconds of training each (timed_run), after the env alone; and the share of the
    run's process time its updates take (update_clock)."""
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
        f"{'seconds':>8} {'steps/s':>9} {'% in updates':>13}"
    )
    for name in variants:
        with update_clock() as spent:
            t = time.process_time()
            m = timed_run(name, seconds, env_id, threads, **overrides)
            share = spent[0] / (time.process_time() - t)
        print(
            f"{name:<10} {m['env_steps']:>10,} {m['wall_time_s']:>8.1f} "
            f"{m['steps_per_second']:>9,.0f} {share:>13.0%}",
            flush=True,
        )


def bench_sb3(steps=163_840, pairs=3, maps="fresh", env_id=3, threads=1, members=1):
    """The kit's PPO against Stable-Baselines3's, side by side: pairs times, the kit's run then
    SB3's (gymnasium_env.sb3_ppo_speed, the same settings), each steps env steps of training on
    maps (fresh: a new map every episode), one seed (members > 1: the kit's run a population of
    seeds 0..members-1, its env-steps/s all members' steps); each run's env-steps/s, each pair's
    ratio and their median, which a drift of the machine's speed between pairs does not move."""
    from gymnasium_env import sb3_ppo_speed

    cfg = replace(Config(env=env_id, maps=maps or "", threads=threads), **VARIANTS["PPO"])
    print(
        f"PPO, Env {env_id}, maps {maps or 'the paper map'}, {cfg.num_envs} envs, {steps:,} env "
        f"steps a run, {threads} torch thread(s), the kit's run "
        + (f"a population of {members} seeds" if members > 1 else "one seed")
        + f"\n{'pair':<5} {'kit steps/s':>12} "
        f"{'SB3 steps/s':>12} {'kit / SB3':>10}"
    )
    ratios = []
    for k in range(pairs):
        kit = (
            train_together(
                [
                    bench_config("PPO", env_id, threads, maps=cfg.maps, steps=steps, seed=s)
                    for s in range(members)
                ],
                evaluation=False,
            )[0]["meta"]
            if members > 1
            else timed_run("PPO", 0.0, env_id, threads, maps=cfg.maps, steps=steps)
        )
        sb3 = sb3_ppo_speed(cfg, steps)
        ratios.append(kit["steps_per_second"] / sb3)
        print(f"{k + 1:<5} {kit['steps_per_second']:>12,.0f} {sb3:>12,.0f} {ratios[-1]:>10.2f}")
    print(f"median kit / SB3: {np.median(ratios):.2f} x")
    return ratios


def bench_population(members=8, steps=24_576, pairs=2, variants=tuple(VARIANTS), maps="", env_id=3):
    """Each variant's training alone and as a population of members seeds (ippo.train_together),
    side by side: pairs times the run of seed 0 alone then the population of seeds 0..members-1,
    each member steps env steps on Env env_id (maps: the paper map, or "fresh"), with the grid's
    settings (GRID's) and no evaluation; env-steps/s (a population's: all its members' steps over
    its wall time), each pair's ratio and their median, as a Markdown table."""
    print(
        f"Env {env_id}, maps {maps or 'the paper map'}, 16 envs a run, {steps:,} env steps a run "
        f"and a member, {members} members, 1 torch thread, {pairs} pairs (alone, then together)\n"
        "\n| variant | alone, env-steps/s | together, env-steps/s | together / alone, per pair "
        "| median |\n|---|---|---|---|---|"
    )
    warm = Config(steps=2048, episodes=NO_EPISODE_BUDGET, progress=False)
    train_together([warm, replace(warm, seed=1)], evaluation=False)  # torch's one-off costs first
    table = {}
    for name in variants:
        settings = dict(GRID[name].settings if name in GRID else ())
        cfg = bench_config(name, env_id, maps=maps, steps=steps, **settings)
        alone, together = [], []
        for _ in range(pairs):
            alone.append(train(cfg, evaluation=False)["meta"]["steps_per_second"])
            runs = train_together([replace(cfg, seed=s) for s in range(members)], evaluation=False)
            together.append(runs[0]["meta"]["steps_per_second"])
        ratios = [b / a for a, b in zip(alone, together, strict=True)]
        table[name] = dict(alone=alone, together=together, ratios=ratios)
        print(
            f"| {name} | {' / '.join(f'{x:,.0f}' for x in alone)} | "
            f"{' / '.join(f'{x:,.0f}' for x in together)} | "
            f"{' / '.join(f'{r:.2f}' for r in ratios)} | {np.median(ratios):.2f} x |",
            flush=True,
        )
    return table


BENCH_REFERENCE = {
    "PPO": 11157,
    "IPPO": 3247,
}  # `python -m experiments bench` env-steps/s on SPEED's machine, the other core idle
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


def populations(todo, size=POPULATION):
    """The runs todo [(name, kw)] as populations [(out pattern, kw without the seed, seeds)]:
    the runs alike but for their seeds, size seeds at most each (ippo.py train --seeds; a
    member's run is its seed's run alone, so which seeds train together changes no number), in
    the order of each population's first run in todo."""
    groups = {}
    for name, kw in todo:
        rest = {k: v for k, v in kw.items() if k != "seed"}
        pattern = name.removesuffix(f"-s{kw['seed']}") + "-s{seed}"
        groups.setdefault((pattern, json.dumps(rest, sort_keys=True)), []).append(kw["seed"])
    return [
        (pattern, json.loads(rest), seeds[i : i + size])
        for (pattern, rest), seeds in groups.items()
        for i in range(0, len(seeds), size)
    ]


def job_lines(profile, seeds, runs, jobs=2, everything=False, measure=True):
    """One `ippo.py train --seeds` command per population (populations) of the runs not finished
    yet under runs (all with everything=True), and a one-line plan with a time estimate on
    stderr, from this machine's speed (machine_speed; with measure=False, SPEED's). A finished
    run trained with other settings stops it: counting it would mix two settings in one grid."""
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
            + ["--seeds", ",".join(map(str, members)), "--out", str(Path(runs) / pattern)]
        )
        for pattern, kw, members in populations(todo)
    ]
    # a population's time: its members' at the lone runs' speed (the upper end)
    minutes = sum(run_seconds(kw, speed) for _, kw in todo) / max(1, min(jobs, len(lines))) / 60
    print(
        f"grid {profile}: {len(planned)} runs, {len(planned) - len(todo)} finished, {len(todo)} to "
        f"do in {len(lines)} populations; estimated {minutes:.0f} min with {jobs} parallel jobs"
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
    """The runs of a file of job_lines' commands: [(run folder, dict(variant, steps))], a run
    per seed of --seeds ({seed} in --out); a file missing, unreadable or not of such commands
    stops it with a one-line error."""
    try:
        lines = Path(todo).read_text().splitlines()
    except FileNotFoundError:
        fail(f"--todo {todo}: no such file (the commands of `python -m experiments jobs`)")
    except (OSError, UnicodeDecodeError) as e:
        fail(f"--todo {todo}: cannot read it ({getattr(e, 'strerror', None) or e})")
    runs = []
    for i, line in enumerate(lines, 1):
        try:
            argv = shlex.split(line)
            arg = lambda name, argv=argv: argv[argv.index(name) + 1]
            kw = dict(variant=arg("--variant"), steps=int(arg("--steps")))
            seeds = arg("--seeds").split(",") if "--seeds" in argv else [None]
            runs += [(Path(arg("--out").replace("{seed}", str(s))), kw) for s in seeds]
        except (ValueError, IndexError):
            fail(
                f"--todo {todo}: line {i} is not an `ippo.py train` "
                "command of `python -m experiments jobs`"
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
