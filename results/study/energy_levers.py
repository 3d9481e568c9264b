"""The learning study's section 21: levers towards paths near the energy optimum, on development
seeds and validation maps (README.md, section 21, sets out the plan and its rule).

Each lever is an env factory for ippo.train (its env_fn), so the kit's trainer and env are used as
they are; what a lever adds lives here until the rule picks one:
    baseline      the kit's defaults
    price10       a fixed energy price: r -= 10 x the step's Eq. 1 energy in kJ
                  (section 17's k = 10)
    lagrange      the price adapted from the training episodes' success by dual ascent on the
                  constraint "success >= 90 %" (the price is the inverse of that constraint's
                  Lagrange multiplier): after each episode k += 0.1 (success - 0.9), within [0, 20];
                  so the price stays near 0 until the hop is found and rises as success allows
    potential     shaping with the planner's cost-to-go, r += gamma Phi(s') - Phi(s),
                  Phi = -10 C*(s) in kJ (Ng et al. 1999: the optimal policy is unchanged;
                  guidance only)
    potential10   price10 and that potential: on an optimal path the potential pays the price back
                  (exactly with gamma = 1 and the map's own goal; with gamma < 1 each step
                  also earns (1 - gamma) 10 C*(s'), and training goals lie up to 1.5 m from
                  the map's goal)
    lagrange_potential  the adapted price k and Phi = -k C*(s)
Section 22's levers (a second round, planned from section 21's first stage) gate the price: it is 0
until the last 100 training episodes succeed 50 % of the time, then fixed for the rest of the run:
    gated10, gated20      10 or 20 per kJ once the gate opens
    gamma999_gated10      gated10 with gamma 0.999 (trainer and env) in place of 0.995
C*(s) is the least energy from the lattice point nearest s to the map's goal (planner.cost_to_go,
0.5 m; inf inside an obstacle reads as the map's largest finite value); the policy still sees only
its inputs. Training uses the first 64 training maps of the class (each map's C* planned once per
run; the general study found 16-64 maps generalise as well as fresh ones).

    python results/study/energy_levers.py train --lever lagrange --variant IPPO --env 3 --seed 0
    python results/study/energy_levers.py plan [--round 2]
        [--stage 2 --lever NAME]   # unfinished runs
    python results/study/energy_levers.py table
        # the sections' tables (both rounds, both stages), the figure
"""

import argparse
import json
import sys
from collections import deque, namedtuple
from pathlib import Path

import numpy as np

KIT = Path(__file__).absolute().parent.parent.parent
sys.path.insert(0, str(KIT))
import ippo  # noqa: E402
import runs  # noqa: E402
from env import make_map  # noqa: E402

RUNS = Path(__file__).absolute().parent / "runs"
Lever = namedtuple(
    "Lever", "price adapted weight gate gamma", defaults=(0.0, False, 0.0, None, None)
)
Lever.__doc__ = """A lever: the energy price per kJ (fixed, or once the gate opens), whether dual
ascent adapts it, the potential's weight ("k": it follows the price), the gate (training success
over the last 100 episodes that switches the price on; None: on from the start) and gamma (None: the
trainer's 0.995)."""
LEVERS = {
    "baseline": Lever(),
    "price10": Lever(10.0),
    "lagrange": Lever(adapted=True),
    "potential": Lever(weight=10.0),
    "potential10": Lever(10.0, weight=10.0),
    "lagrange_potential": Lever(adapted=True, weight="k"),
    "gated10": Lever(10.0, gate=0.5),
    "gated20": Lever(20.0, gate=0.5),
    "gamma999_gated10": Lever(10.0, gate=0.5, gamma=0.999),
}
ROUNDS = {1: list(LEVERS)[:6], 2: list(LEVERS)[6:]}  # section 21's levers, section 22's
TARGET, STEP, K_MAX = 0.9, 0.1, 20.0  # the adapted price: success target, step per episode, ceiling
WINDOW = 100  # the gate's window of training episodes
TRAINING_MAPS, VALIDATION_MAPS, RES = 64, 100, 0.5
SEEDS, VARIANTS = (0, 1, 2), ("IPPO", "PPO")
stage1 = lambda rnd: [
    (lever, v, 3, s) for lever in ROUNDS[rnd] for v in VARIANTS for s in SEEDS
]  # Env 3's class
stage2 = lambda lever: [
    (lever, v, e, s) for e in (1, 2) for v in VARIANTS for s in SEEDS
]  # a round's winner
GOAL_SUCCESS, GOAL_RATIO = 0.9, 1.5


class LeverEnv:
    """An AmphibiousEnv with a lever's price and potential; everything else is the env's own."""

    def __init__(self, env, lever, gamma):
        from planner import cost_to_go

        self.env, self.gamma = env, gamma
        self.price, self.adapt, self.weight, self.gate, _ = LEVERS[lever]
        self.gated_price, self.opened, self.recent = self.price, None, deque(maxlen=WINDOW)
        if self.gate is not None:
            self.price = 0.0  # until the gate opens
        self.history = [(0, self.price)]  # (episodes so far, price) after every 100 episodes
        self.episodes = 0
        self.fields = None
        if self.weight:
            fields = [cost_to_go(m, RES) for m in env.pool]
            nz = max(f.shape[2] for f in fields)
            pad = [
                np.pad(f, ((0, 0), (0, 0), (0, nz - f.shape[2])), constant_values=np.inf)
                for f in fields
            ]
            self.fields = (
                np.stack([np.where(np.isfinite(f), f, f[np.isfinite(f)].max()) for f in pad])
                / 1000.0
            )
        self.env.cfg.energy_cost = self.price

    def __getattr__(self, name):
        return getattr(self.env, name)

    def potential(self, pos, which):
        """Phi(s) = -w C*(s), kJ times the weight (0 without a potential)."""
        if self.fields is None:
            return np.zeros(len(pos))
        ijk = np.clip(np.rint(pos / RES).astype(int), 0, np.array(self.fields.shape[1:]) - 1)
        w = self.price if self.weight == "k" else self.weight
        return -w * self.fields[which, ijk[:, 0], ijk[:, 1], ijk[:, 2]]

    def reset(self, seed=None):
        obs, info = self.env.reset(seed=seed)
        self.phi_now = self.potential(info["position"], self.env.which)
        return obs, info

    def step(self, actions):
        which = self.env.which.copy()  # each env's map during this step (a reset draws the next)
        obs, reward, term, trunc, info = self.env.step(actions)
        done = info["done"]
        if self.fields is not None:
            end = np.where(done[:, None], info["final"]["position"], info["position"])
            phi_next = self.potential(end, which)
            reward = (
                reward + self.gamma * np.where(term, 0.0, phi_next) - self.phi_now
            )  # a terminal state's: 0
            self.phi_now = phi_next  # where an episode ended, the new start's on its new map:
            self.phi_now[done] = self.potential(info["position"][done], self.env.which[done])
        if self.adapt or self.gate is not None:
            for ok in info["final"]["success"][done]:
                self.episodes += 1
                if self.adapt:
                    self.price = float(
                        np.clip(self.price + STEP * (float(ok) - TARGET), 0.0, K_MAX)
                    )
                self.recent.append(float(ok))
                if (
                    self.opened is None
                    and self.gate is not None
                    and len(self.recent) == WINDOW
                    and np.mean(self.recent) >= self.gate
                ):
                    self.price, self.opened = (
                        self.gated_price,
                        self.episodes,
                    )  # open for the rest of the run
                if self.episodes % 100 == 0:
                    self.history.append((self.episodes, round(self.price, 3)))
            self.env.cfg.energy_cost = self.price
        return obs, reward, term, trunc, info


def config(variant, env_id, seed, steps=500_000, lever="baseline"):
    gamma = dict(gamma=LEVERS[lever].gamma) if LEVERS[lever].gamma else {}
    return ippo.Config(
        **ippo.VARIANTS[variant],
        env=env_id,
        seed=seed,
        maps=str(TRAINING_MAPS),
        steps=steps,
        episodes=10**7,
        eval_every=100_000,
        heldout="validation",
        heldout_maps=VALIDATION_MAPS,
        planner_resolution=RES,
        progress=False,
        **gamma,
    )


def run_name(lever, variant, env_id, seed):
    return f"energy{21 if lever in ROUNDS[1] else 22}-{lever}-{variant}-e{env_id}-s{seed}"


def train(lever, variant, env_id, seed, out, steps=500_000):
    """One run of a lever; its price history goes to out/lever.json."""
    cfg, made = config(variant, env_id, seed, steps, lever), []

    def env_fn(n, s, evaluation):
        env = ippo.make_env(cfg, n, s, evaluation)
        if not evaluation:
            made.append(LeverEnv(env, lever, cfg.gamma))
            return made[-1]
        return env

    r, lv = ippo.train(cfg, out=out, env_fn=env_fn, announce=True), LEVERS[lever]
    gate = (
        dict(gate=lv.gate, window=WINDOW, gate_opened_at_episode=made[0].opened)
        if lv.gate is not None
        else {}
    )
    runs.write_json(
        Path(out) / "lever.json",
        dict(
            lever=lever,
            price_fixed=lv.price,
            adapted=lv.adapted,
            potential_weight=lv.weight,
            target=TARGET,
            step=STEP,
            k_max=K_MAX,
            **gate,
            price_history=made[0].history,
        ),
    )
    return r


def hops_per_wall(path, walls, flight_z=0.2):
    """Take-offs (ground to air) of a path over the walls of its map."""
    z = np.array(path)[:, 2] > flight_z
    return int((z[1:] & ~z[:-1]).sum()) / max(1, walls)


def run_metrics(d):
    """A run's validation metrics: success %, energy / optimum and flight m
    (successes), hops per wall."""
    held = json.loads((d / "heldout.json").read_text())
    eps, names = held["episodes"], held["maps"]
    wins = [e for e in eps if e["success"]]
    walls = {
        n: len(make_map(int(n[3])).walls) for n in set(names)
    }  # a class's maps all have its walls
    return dict(
        success=100 * np.mean([e["success"] for e in eps]),
        ratio=float(np.mean([e["energy_ratio"] for e in wins])) if wins else None,
        flight=float(np.mean([e["flight_length"] for e in wins])) if wins else None,
        hops=float(
            np.mean(
                [
                    hops_per_wall(e["path"], walls[n])
                    for e, n in zip(eps, names, strict=True)
                    if e["success"]
                ]
            )
        )
        if wins
        else None,
    )


def at_goal(m):
    return (
        m["success"] >= 100 * GOAL_SUCCESS and m["ratio"] is not None and m["ratio"] <= GOAL_RATIO
    )


def stage1_winner(at):
    """A round's stage-1 lever by the rule, from {lever: its finished stage-1 runs' metrics}: the
    most runs at the goal, a tie to the lower mean ratio; None unless it has all six runs
    and 4 at the goal."""
    whole = {lever: ms for lever, ms in at.items() if len(ms) == len(VARIANTS) * len(SEEDS)}
    key = lambda lever: (
        sum(map(at_goal, whole[lever])),
        -np.mean([m["ratio"] for m in whole[lever] if m["ratio"] is not None] or [np.inf]),
    )
    best = max(whole, key=key, default=None)
    return best if best is not None and key(best)[0] >= 4 else None


def stage2_runs(runs=RUNS):
    """Stage 2's runs of every lever with a stage-2 run under runs
    (stage 2 trains a round's winner only)."""
    levers = {
        lever
        for lever in LEVERS
        for _, v, e, s in stage2(lever)
        if (runs / run_name(lever, v, e, s)).is_dir()
    }
    return [r for lever in sorted(levers) for r in stage2(lever)]


def table(runs=RUNS, out=None):
    """The sections' table (Markdown on stdout: stage 1 of both rounds on Env 3's class, then any
    stage-2 runs on Env 1-2's), each round's stage-1 winner by the rule, and the Pareto figure of
    stage 1: every run a point on the success x energy-ratio plane (round 1 circles, round 2
    squares), the goal's corner marked."""
    rows, points, at = [], {}, {}  # at: {lever: its stage-1 runs' metrics}
    for lever, v, e in dict.fromkeys(
        (lever, v, e) for lever, v, e, _ in stage1(1) + stage1(2) + stage2_runs(runs)
    ):
        ms = [
            (s, run_metrics(runs / run_name(lever, v, e, s)))
            for s in SEEDS
            if (runs / run_name(lever, v, e, s) / "meta.json").is_file()
        ]
        if ms:
            if e == 3:
                points[lever, v] = [
                    (m["success"], m["ratio"]) for _, m in ms if m["ratio"] is not None
                ]
                at[lever] = at.get(lever, []) + [m for _, m in ms]
            f = lambda k, ms=ms: ", ".join("–" if m[k] is None else f"{m[k]:.3g}" for _, m in ms)
            rows.append(
                f"| {lever} | {v} | {e} | {len(ms)} | {f('success')} | {f('ratio')} | "
                f"{f('flight')} | {f('hops')} | {sum(m['success'] == 0 for _, m in ms)} | "
                f"{sum(at_goal(m) for _, m in ms)} of {len(ms)} |"
            )
    print(
        "| lever | variant | class | seeds | success % (per seed) | energy / optimum (per seed) "
        "| flight m | hops per wall | seeds at 0 % | seeds at the goal |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n" + "\n".join(rows)
    )
    for rnd, levers in ROUNDS.items():
        if any(lever in at for lever in levers):
            best = stage1_winner({lever: ms for lever, ms in at.items() if lever in levers})
            print(
                f"\nRound {rnd}'s stage-1 winner by the rule: "
                f"{best or 'none (no lever has 4 of its 6 runs at the goal)'}"
            )
    if points:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, v in zip(axes, ("IPPO", "PPO"), strict=True):
            for (lever, w), pts in points.items():
                if w == v and pts:
                    ax.plot(
                        [p[1] for p in pts],
                        [p[0] for p in pts],
                        "o" if lever in ROUNDS[1] else "s",
                        label=lever,
                    )
            ax.axvspan(0, GOAL_RATIO, ymin=(100 * GOAL_SUCCESS + 3) / 106, color="green", alpha=0.1)
            ax.set(
                title=f"{v}, Env 3's class, validation maps",
                xlabel="energy / each episode's optimum (successes)",
                ylim=(-3, 103),
                xlim=(1, None),
            )
            ax.legend(fontsize=7)
        axes[0].set_ylabel("success %")
        fig.savefig(
            out or Path(__file__).resolve().parent / "energy_levers.png",
            dpi=110,
            bbox_inches="tight",
            metadata={"Software": None},
        )


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="one run of a lever")
    t.add_argument("--lever", choices=list(LEVERS), required=True)
    t.add_argument("--variant", choices=("IPPO", "PPO"), required=True)
    t.add_argument("--env", type=int, choices=(1, 2, 3), default=3)
    t.add_argument(
        "--seed", type=int, choices=range(10), required=True, help="a development seed, 0-9"
    )
    t.add_argument("--steps", type=int, default=500_000)
    t.add_argument(
        "--out", default=None, help="default: runs/energy21-LEVER-VARIANT-eE-sS beside this script"
    )
    q = sub.add_parser("plan", help="the commands of a stage's runs not yet finished")
    q.add_argument(
        "--round",
        type=int,
        choices=sorted(ROUNDS),
        default=1,
        help="1: section 21's levers, 2: 22's",
    )
    q.add_argument("--stage", type=int, choices=(1, 2), default=1)
    q.add_argument(
        "--lever", choices=list(LEVERS), help="stage 2: a round's winner (`table` names it)"
    )
    sub.add_parser("table", help="the section's table and Pareto figure")
    a = p.parse_args(argv)
    if a.cmd == "train":
        train(
            a.lever,
            a.variant,
            a.env,
            a.seed,
            a.out or RUNS / run_name(a.lever, a.variant, a.env, a.seed),
            a.steps,
        )
    elif a.cmd == "plan":
        if a.stage == 2 and not a.lever:
            p.error("--stage 2 needs --lever, a round's stage-1 winner that `table` names")
        for lever, v, e, s in stage1(a.round) if a.stage == 1 else stage2(a.lever):
            if not (
                RUNS / run_name(lever, v, e, s) / "meta.json"
            ).is_file():  # flushed: `plan | head` ends quietly
                print(
                    f"{sys.executable} {Path(__file__).resolve()} train --lever {lever} "
                    f"--variant {v} --env {e} --seed {s}",
                    flush=True,
                )
    else:
        table()


if __name__ == "__main__":
    runs.command_line(main)
