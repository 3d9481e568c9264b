"""experiments/measures.py: what the reports and the ledgers read off one run record: success
on unseen maps and its energy (unseen_success, unseen_success_energy), the best evaluation during
training (best_evaluation), the learning speed to LEARNT success (learning_speed and its table,
learning_speed_rows; steps_to_learnt, seconds_to_learnt), and the energy goal (GOAL_SUCCESS,
GOAL_RATIO, energy_ratio, at_goal). Each reads the run record only.
"""

import numpy as np

from .statistics import stat


def best_evaluation(evals):
    """The best success % of a run's evaluations during training (evals.csv as read by
    read_table) and the env steps of its first occurrence; (None, None) without any."""
    if not evals or not len(evals["success_rate"]):
        return (None, None)
    i = int(np.nanargmax(evals["success_rate"]))
    return (100 * float(evals["success_rate"][i]), int(evals["env_steps"][i]))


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


TEST_MAP_SPEED_COLUMNS = [  # learning_speed_rows' columns where the evaluations are on test maps
    "env",
    "variant",
    "seeds with evaluations",
    f"M env steps to the first test-map evaluation ≥ {100 * LEARNT:g} % (never: the budget)",
    "wall time s to it",
    f"seeds never reaching {100 * LEARNT:g} %",
    "area under the test-map success curve",
    f"seeds falling back below {100 * LEARNT:g} %",
]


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


def steps_to_learnt(r):
    """learning_speed's env steps in millions (None without evaluations), for the ledgers."""
    return None if (x := learning_speed(r)) is None else x["steps"] / 1e6


def seconds_to_learnt(r):
    """learning_speed's wall time in s (None without evaluations): it depends on the machine
    and on what ran beside each run (the committed grid: two runs at a time)."""
    return None if (x := learning_speed(r)) is None else x["seconds"]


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
