"""migrate_records.py: rewrite the learning study's run records once to the kit's schema, so that
ippo.py, the experiments package and study.py read them as they read any record (no code for older
schemas) and the study's numbers stay what they are (its tables rebuild byte for byte before and
after).

    python results/study/migrate_records.py [--root results/study] [--kit .] [--dry-run]
        [--no-optima]

The records are ROOT/runs/*/ and ROOT/grid_v*/runs/*/ (a folder with a meta.json). Each file is
rewritten atomically (a temporary file in the same folder, then a rename); running the script a
second time changes nothing. meta.json (the command, commit and machine as they were), curve.csv
and evals.csv are left as they are.

config.json: every field of today's ippo.Config, in its order, with the value the run trained with.
  * A record without `task` (trained before the env settings became env.py's tasks) names its env
    settings as trainer flags (explore_starts, explore_air, train_jitter, goal_local, alt_near_wall,
    traversal, sigma_over) over env.py's defaults of then, with env_kwargs over those. They become
    `task` + `env_kwargs`: of "learnable" and "paper" the task from which fewer settings differ (a
    tie: learnable, the trainer's default), env_kwargs the ones that differ, in EnvConfig's order.
    A flag the record lacks had not been made yet; the run trained as before it: OLD_ENV below.
  * ou_likelihood: "conditional" is today's "stored" (the same law, renamed); a record without the
    field predates it and used the marginal law ("marginal").
  * A field of today the record lacks gets the value that describes the run: planner_resolution 0
    (its evaluation planned no optimum), ddpg_ou_theta the ou_theta DDPG then used (DDPG runs; moot
    for PPO: today's default), every other one today's default (the feature did not exist: off).
  * Flags that no longer exist at the value the kit trains with now are dropped (nothing is lost:
    the value is today's behaviour). A setting today's kit cannot express (another value of such a
    flag) is kept under the key "former", {flag: value}; the code that has it is named
    in FORMER_CODE.
eval.json of a record whose episodes hold no optimum (trained before eval.json held them): each
  episode gains its goal, the planner's optimum from its own start to its own goal (optimum_J, 0.5 m
  lattice) and energy_ratio, the summary success_mean_energy_ratio, and the file "optima_rebuilt"
  (a note saying so). The starts and goals are rebuilt as `study.py --energy` rebuilt them (the
  evaluation env reset with the record's seed), checked against every stored path's first point.
"""

import argparse
import collections
import json
import os
import sys
import tempfile
from pathlib import Path

# The env settings an older record (no `task`) trained with where it lacks a flag: env.py's value
# before the flag existed (each is also today's EnvConfig default, the paper's). goal_local_z:
# before the flag the goal offset had its z part (3 inputs); explore_anywhere, goal_scale: env
# options of then.
OLD_ENV = dict(
    alt_near_wall=1.0,
    explore_air=0.0,
    explore_anywhere=0.0,
    train_jitter=0.0,
    sigma_over=0.5,
    goal_local=0.0,
    goal_local_z=True,
    goal_scale=0.0,
)
ENV_FLAGS = (
    "explore_starts",
    "explore_air",
    "explore_anywhere",
    "alt_near_wall",
    "traversal",
    "sigma_over",
    "goal_local",
    "goal_local_z",
    "goal_scale",
)  # trainer flags of then that were env settings
# Former flags and env options with the value that is today's behaviour; any other value cannot be
# expressed today. moot: the flag that makes it matter (goal_local_z without goal_local, the start
# height of a curriculum that is off).
TODAY_VALUE = dict(
    explore_anywhere=0.0,
    goal_scale=0.0,
    goal_local_z=False,
    wall_curriculum=0,
    log_std_min=-5.0,
    twin_q=False,
    energy_ramp=0.0,
)
MOOT = dict(
    goal_local_z=lambda e: not e.get("goal_local"),
    curriculum_start=lambda d: not d.get("wall_curriculum"),
)
FORMER_CODE = {"energy_ramp": "c349cfa"}  # every other former setting: commit 6746455
RENAMED = {("ou_likelihood", "conditional"): "stored"}
OPTIMA_NOTE = (
    "added by results/study/migrate_records.py: each episode's start and goal rebuilt from the "
    "evaluation seed, the optimum by planner.py on a 0.5 m lattice "
    "(the run's own evaluation had none)"
)


def load_kit(kit):
    sys.path.insert(0, str(kit))
    global Config, EnvConfig, TASKS, fields, asdict, make_env, check_config
    from dataclasses import asdict, fields

    from env import TASKS, EnvConfig
    from ippo import Config, make_env
    from runs import check_config


def old_env_settings(d):
    """The env settings of a record without `task`, as its code of then built them: the flags
    (OLD_ENV where it lacks one), the training jitter as start and goal jitter,
    env_kwargs over them."""
    e = {k: d.get(k, OLD_ENV.get(k)) for k in ENV_FLAGS}
    assert None not in e.values(), (
        f"a record without task or one of {', '.join(k for k in e if e[k] is None)}"
    )
    e["start_jitter"] = e["goal_jitter"] = d.get("train_jitter", OLD_ENV["train_jitter"])
    e.update(json.loads(d.get("env_kwargs") or "{}"))
    return e


def migrate_config(d):
    """(today's config dict, [kinds of change]) of a recorded config dict; the same dict and []
    for a record already migrated."""
    names = [f.name for f in fields(Config)]
    env_names = [f.name for f in fields(EnvConfig)]
    kinds, former = [], {}
    new = {k: v for k, v in d.items() if k in names}
    if "task" not in d:  # the env settings were trainer flags
        e = old_env_settings(d)
        for k in [k for k in e if k not in env_names]:  # env options of then that today's env lacks
            assert k in TODAY_VALUE, f"an env setting with no meaning today: {k}"
            if e[k] != TODAY_VALUE[k] and not MOOT.get(k, lambda e: False)(e):
                former[k] = e[k]
            del e[k]
        base = dict(vars(EnvConfig()))
        over = {
            t: {k: e[k] for k in env_names if k in e and e[k] != dict(base, **TASKS[t])[k]}
            for t in TASKS
        }
        for t in (
            TASKS
        ):  # what a task sets and the record does not say: the env default of then, today's
            over[t].update({k: base[k] for k in TASKS[t] if k not in e})
        task = min(TASKS, key=lambda t: (len(over[t]), t != "learnable"))
        new["task"] = task
        new["env_kwargs"] = (
            json.dumps({k: over[task][k] for k in env_names if k in over[task]})
            if over[task]
            else ""
        )
        kinds.append(f"env flags -> task {task}" + (" + env_kwargs" if over[task] else ""))
    else:
        kw = json.loads(d.get("env_kwargs") or "{}")
        assert set(kw) <= set(env_names), (
            f"env_kwargs with no meaning today: {set(kw) - set(env_names)}"
        )
    for k, v in d.items():  # trainer flags that no longer exist
        if k in names or k in ENV_FLAGS or k in ("train_jitter", "former"):
            continue
        assert k in TODAY_VALUE or k in MOOT, f"a flag with no meaning today: {k}"
        if k in TODAY_VALUE and v != TODAY_VALUE[k] or k in MOOT and not MOOT[k](d):
            former[k] = v
        else:
            kinds.append(f"{k} dropped (its value is today's behaviour)")
    kinds += [f"{k} {former[k]!r} kept under 'former'" for k in former]
    if (k := ("ou_likelihood", d.get("ou_likelihood"))) in RENAMED:
        new["ou_likelihood"] = RENAMED[k]
        kinds.append("ou_likelihood conditional -> stored")
    for f in fields(Config):
        if f.name not in new:
            new[f.name] = (
                "marginal"
                if f.name == "ou_likelihood"
                else 0.0
                if f.name == "planner_resolution"
                else d["ou_theta"]
                if f.name == "ddpg_ou_theta" and d["algo"] == "ddpg"
                else f.default
            )
            kinds.append(f"{f.name} added ({new[f.name]!r})")
    new = {k: new[k] for k in names}
    if former or "former" in d:
        new["former"] = dict(d.get("former", {}), **former)
    check_config(Config(**{k: v for k, v in new.items() if k != "former"}))
    assert bool(kinds) == (new != d), (kinds, d)
    return new, sorted(set(kinds))


_OPTIMA = {}


def add_optima(run, cfg_dict, ev):
    """eval.json with each episode's goal, optimum_J and energy_ratio and the summary's
    success_mean_energy_ratio (see the module's docstring); ev itself if it has them."""
    import numpy as np

    from planner import plan_energy_optimal

    eps = ev["episodes"]
    if all("energy_ratio" in e for e in eps):
        return ev
    assert not any("energy_ratio" in e for e in eps), (
        f"{run}: some episodes have an optimum, some not"
    )
    cfg = Config(**{k: v for k, v in cfg_dict.items() if k != "former"})
    env = make_env(cfg, len(eps), cfg.eval_seed, evaluation=True)
    env.reset(seed=ev["seed"])  # the evaluation's jittered starts and goals, as evaluate drew them
    out = []
    for i, e in enumerate(eps):
        start, goal = env.pos[i].tolist(), env.goal[i].tolist()
        if "path" in e:
            assert np.allclose(np.round(start, 3), e["path"][0], rtol=0, atol=1e-9), (
                f"{run}: episode {i}'s start"
            )
        if "goal" in e:
            assert np.allclose(np.round(goal, 3), e["goal"], rtol=0, atol=1e-9), (
                f"{run}: episode {i}'s goal"
            )
        key = (
            cfg.env,
            cfg.wall_heights,
            json.dumps(vars(env.cfg), sort_keys=True, default=str),
            tuple(np.round(start, 3)),
            tuple(np.round(goal, 3)),
        )
        if key not in _OPTIMA:
            _OPTIMA[key] = plan_energy_optimal(env.map, 0.5, start, goal, cfg=env.cfg)["energy_J"]
        x = {k: v for k, v in e.items() if k != "path"}
        x["goal"] = e.get("goal", np.round(goal, 3).tolist())
        if "path" in e:
            x["path"] = e["path"]
        x["optimum_J"] = _OPTIMA[key]
        x["energy_ratio"] = e["energy_J"] / _OPTIMA[key]
        out.append(x)
    wins = [x["energy_ratio"] for x in out if x["success"]]
    summary = dict(ev["summary"], success_mean_energy_ratio=float(np.mean(wins)) if wins else None)
    return dict(ev, episodes=out, summary=summary, optima_rebuilt=OPTIMA_NOTE)


def write_atomically(path, obj):
    """path's JSON as runs.write_json writes it (indent 1), through a temporary file
    renamed over it."""
    mode = path.stat().st_mode & 0o777
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=1)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def records(root):
    return sorted(
        p.parent
        for pattern in ("runs/*/meta.json", "grid_v*/runs/*/meta.json")
        for p in root.glob(pattern)
    )


def main(argv=None):
    here = Path(__file__).resolve().parent
    p = argparse.ArgumentParser(
        description="Rewrite the learning study's run records in place to today's schema "
        "(config.json; eval.json's optima), once; a second run changes nothing."
    )
    p.add_argument(
        "--root",
        type=Path,
        default=here,
        help="the study's folder [default: this script's, results/study]",
    )
    p.add_argument(
        "--kit",
        type=Path,
        default=here.parents[1],
        help="the kit whose schema is today's [default: the kit this script is in]",
    )
    p.add_argument("--dry-run", action="store_true", help="say what would change, write nothing")
    p.add_argument(
        "--no-optima",
        action="store_true",
        help="leave eval.json as it is (then the experiments package keeps "
        "Table 4's fixed-start ratio and study.py its rebuilt optima for older records)",
    )
    args = p.parse_args(argv)
    load_kit(args.kit.resolve())
    runs = records(args.root)
    if not runs:
        sys.exit(
            f"migrate_records.py: error: no run record under {args.root}/runs "
            f"or {args.root}/grid_v*/runs"
        )
    kinds, changed, files, former = collections.Counter(), set(), collections.Counter(), {}
    for run in runs:
        cfg_path, ev_path = run / "config.json", run / "eval.json"
        old_cfg = json.loads(cfg_path.read_text())
        new_cfg, k = migrate_config(old_cfg)
        old_ev = json.loads(ev_path.read_text())
        new_ev = old_ev if args.no_optima else add_optima(run, new_cfg, old_ev)
        if new_ev is not old_ev:
            k.append("eval.json: optima rebuilt")
        if "former" in new_cfg:
            former[run.relative_to(args.root)] = new_cfg["former"]
        kinds.update(k)
        for path, old, new in ((cfg_path, old_cfg, new_cfg), (ev_path, old_ev, new_ev)):
            if new != old:
                changed.add(run)
                files[path.name] += 1
                if not args.dry_run:
                    write_atomically(path, new)
    verb = "would change" if args.dry_run else "changed"
    print(
        f"{len(runs)} records under {args.root}; {verb} {len(changed)} "
        f"({', '.join(f'{n} {f}' for f, n in sorted(files.items())) or 'no file'})"
    )
    for kind, n in sorted(kinds.items(), key=lambda kv: (-kv[1], kv[0])):
        print(f"  {n:4d}  {kind}")
    if former:
        print(
            f"{len(former)} records hold settings today's kit cannot express (config.json's "
            f"'former'; code: commit 6746455, energy_ramp {FORMER_CODE['energy_ramp']}):"
        )
        for run, f in sorted(former.items()):
            print(f"  {run}: {json.dumps(f)}")


if __name__ == "__main__":
    main()
