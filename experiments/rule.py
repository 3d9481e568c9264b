"""experiments/rule.py: the scripted controller (scripted.py, RULE) as the reports compare it:
evaluated by the report itself under a run's evaluation protocol, as a record like load_grid's
(rule_record, rule_cells), with the planner's optima of the same episodes (paper_optima), and its
evaluations saved in a report's scripted/ (save_rule). RULE_TEXT is what each report says of it.
"""

from dataclasses import asdict

import torch

import ippo
from env import N_RAYS
from ippo import Config
from runs import write_json

from .profiles import GENERAL_RES
from .records import start_only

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


RULE_TEXT = (
    f"{RULE} is the scripted controller of `scripted.py`: a rule that reads the policies' "
    f"observation only (position, velocity, goal offset, the {N_RAYS} rays), with no training, "
    "evaluated by the report itself on the same episodes (a deterministic rule: one value, no "
    "seeds; its evaluations in `scripted/`). Against it the ledger has no test: the seeds' 95 % "
    "interval decides. Its energy can fall below the lattice optimum's: the lattice (0.5 m) is "
    "no strict bound, a path off it is shorter and tops a wall by 5 cm."
)
