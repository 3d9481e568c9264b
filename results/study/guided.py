"""The learning study's section 23: learning from the scripted controller, on development seeds
and validation maps (README.md, section 23, sets out the plan and its rule).

Three candidates, each trained by ippo.train, the kit's trainer:
    residual          PPO learns a correction to the controller's action in its heading's frame
                      (ippo.py train --guide residual, scripted.ResidualEnv), initial std 0.05
    residual_price10  residual, with an energy price of 10 per kJ in the reward (section 21's)
    clone             the variant's own actor cloned from the controller by DAgger (Ross et al.
                      2011), then fine-tuned by PPO from there (initial std 0.05); the DAgger
                      rounds' env steps count in the run's 500,000
Training uses the first 64 training maps of the class; every run is measured on the first 100
validation maps against each episode's lattice optimum, and so is the controller.

    python results/study/guided.py train --candidate residual --variant IPPO --env 3 --seed 0
    python results/study/guided.py plan [--stage 2 --candidate NAME]   # unfinished runs
    python results/study/guided.py table    # the stages' table, the rule's winner, the figure
"""

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import torch

HERE = Path(__file__).absolute().parent
sys.path.insert(0, str(HERE.parent.parent))
sys.path.insert(0, str(HERE))

import ippo  # noqa: E402
import runs  # noqa: E402
from scripted import ScriptedController  # noqa: E402

RUNS = HERE / "runs"
CANDIDATES = {
    "residual": dict(guide="residual", log_std_init=-3.0),
    "residual_price10": dict(
        guide="residual", log_std_init=-3.0, env_kwargs=json.dumps({"energy_cost": 10.0})
    ),
    "clone": dict(log_std_init=-3.0),
}
TRAINING_MAPS, VALIDATION_MAPS, RES, BUDGET = 64, 100, 0.5, 500_000
ROUNDS, ROUND_STEPS, EPOCHS, LR, CHUNK, CHUNKS = 4, 2048, 10, 1e-3, 16, 16  # DAgger's
SEEDS, VARIANTS = (0, 1, 2), ("IPPO", "PPO")
GOAL_SUCCESS, GOAL_RATIO = 0.99, 1.3


def stage1():
    return [(c, v, 3, s) for c in CANDIDATES for v in VARIANTS for s in SEEDS]


def stage2(candidate):
    return [(candidate, v, e, s) for e in (1, 2) for v in VARIANTS for s in SEEDS]


def run_name(candidate, variant, env_id, seed):
    return f"guided23-{candidate}-{variant}-e{env_id}-s{seed}"


def config(candidate, variant, env_id, seed, steps=BUDGET):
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
        **CANDIDATES[candidate],
    )


def dagger_round(actor, controller, env, seed, clone_drives):
    """ROUND_STEPS steps in every env: the controller's action labels each one, and the controller
    (round 0) or the clone's mean action drives. Returns chunks of CHUNK steps (time-major obs,
    labels and episode starts, and the clone's recurrent state at each chunk's first step)."""
    obs, _ = env.reset(seed=seed)
    N, T = env.num_envs, ROUND_STEPS
    memory = torch.zeros(N, controller.state_size)
    state = torch.zeros(N, actor.state_size)
    start = torch.ones(N)
    rows = dict(obs=[], label=[], start=[], state=[])
    with torch.no_grad():
        for _ in range(T):
            x = torch.as_tensor(obs)
            state = actor.reset_state(state, start)
            label, _, memory = controller(x, memory)
            mean, _, state_next = actor(x, state)
            for k, v in zip(rows, (x, label, start, state), strict=True):
                rows[k].append(v)
            obs, _, _, _, info = env.step((mean if clone_drives else label).double().numpy())
            done = torch.as_tensor(info["done"])
            memory[done], start, state = 0.0, done.float(), state_next
    seq = {k: torch.stack(v) for k, v in rows.items()}  # (T, N, ...)
    cut = lambda v: v.reshape(T // CHUNK, CHUNK, N, *v.shape[2:]).transpose(0, 1)
    chunks = {k: cut(v).reshape(CHUNK, -1, *v.shape[2:]) for k, v in seq.items() if k != "state"}
    chunks["state0"] = seq["state"][::CHUNK].reshape(T // CHUNK * N, actor.state_size)
    return chunks


def fit(actor, data, rng):
    """EPOCHS passes of Adam over all chunks so far: the actor's mean against the labels (MSE)."""
    opt = torch.optim.Adam(actor.parameters(), lr=LR)
    C, losses = data["obs"].shape[1], []
    for _ in range(EPOCHS):
        total = 0.0
        for idx in np.array_split(rng.permutation(C), max(1, C // CHUNKS)):
            mb = {k: v[idx] if k == "state0" else v[:, idx] for k, v in data.items()}
            if actor.gru:
                mean, _ = actor.forward_sequence(mb["obs"], mb["state0"], mb["start"])
            else:
                mean, _, _ = actor(mb["obs"].reshape(-1, mb["obs"].shape[-1]))
            loss = ((mean.reshape(-1, 3) - mb["label"].reshape(-1, 3)) ** 2).sum(-1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        losses.append(total / C)
    return losses


def dagger(cfg):
    """The clone: ROUNDS rounds of DAgger on the training maps (env seeds seed + 1000 + round, so
    they differ from the PPO phase's); returns its state dict and the rounds' record."""
    rng, _ = ippo.seed_everything(cfg)
    env = ippo.make_env(cfg, cfg.num_envs, cfg.seed + 1000, False)
    actor = ippo.Actor(env.obs_dim, env.act_dim, cfg)
    controller = ScriptedController.for_env(env)
    data, record = None, []
    for r in range(ROUNDS):
        new = dagger_round(actor, controller, env, cfg.seed + 1000 + r, clone_drives=r > 0)
        data = (
            new
            if data is None
            else {k: torch.cat([data[k], new[k]], 0 if k == "state0" else 1) for k in new}
        )
        losses = fit(actor, data, rng)
        record.append(
            dict(
                round=r,
                driver="clone" if r else "controller",
                chunks=data["obs"].shape[1],
                loss_first_epoch=losses[0],
                loss_last_epoch=losses[-1],
            )
        )
    held = ippo.make_env(cfg, cfg.heldout_maps, cfg.eval_seed, True, heldout=True)
    ev = ippo.evaluate(actor, held, cfg.eval_seed, torch.device("cpu"))["summary"]
    return actor.state_dict(), dict(
        rounds=record,
        env_steps=ROUNDS * ROUND_STEPS * cfg.num_envs,
        validation_success_before_ppo=ev["success_rate"],
        validation_energy_J_before_ppo=ev["mean_energy_J"],
    )


def train(candidate, variant, env_id, seed, out, steps=BUDGET):
    """One run of a candidate (a clone's DAgger record goes to out/clone.json)."""
    cfg = config(candidate, variant, env_id, seed, steps)
    if candidate != "clone":
        return ippo.train(cfg, out=out, announce=True)
    init, record = dagger(cfg)
    cfg = dataclasses.replace(cfg, steps=steps - record["env_steps"])
    r = ippo.train(cfg, out=out, announce=True, actor_init=init)
    runs.write_json(
        Path(out) / "clone.json",
        dict(record, epochs=EPOCHS, lr=LR, chunk=CHUNK, chunks_per_minibatch=CHUNKS),
    )
    return r


def controller_metrics(env_id):
    """The controller on a class's validation episodes, cached beside the runs."""
    path = RUNS / f"guided23-controller-e{env_id}" / "heldout.json"
    if not path.is_file():
        cfg = config("residual", "PPO", env_id, 0)
        env = ippo.make_env(
            dataclasses.replace(cfg, guide=""), VALIDATION_MAPS, cfg.eval_seed, True, heldout=True
        )
        ev = ippo.evaluate(
            ScriptedController.for_env(env), env, cfg.eval_seed, torch.device("cpu"), RES
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        runs.write_json(path, dict(ev, maps=[m.name for m in env.pool]))
    return run_metrics(path.parent)


def run_metrics(d):
    """A run's validation metrics (heldout.json): success %, and over the successful episodes the
    mean energy / optimum and flight metres."""
    eps = json.loads((d / "heldout.json").read_text())["episodes"]
    wins = [e for e in eps if e["success"]]
    mean = lambda k: float(np.mean([e[k] for e in wins])) if wins else None
    return dict(
        success=100 * np.mean([e["success"] for e in eps]),
        ratio=mean("energy_ratio"),
        flight=mean("flight_length"),
    )


def slim(folder=RUNS):
    """The section's records as committed: every episode's path in heldout.json and eval.json
    replaced by its start, curve.csv compressed (curve.csv.gz); what the table reads is kept."""
    import gzip

    from experiments import start_only

    for d in sorted(folder.glob("guided23-*")):
        for name in ("heldout.json", "eval.json"):
            if (d / name).is_file():
                ev = json.loads((d / name).read_text())
                if any("path" in e for e in ev["episodes"]):
                    ev["episodes"] = [start_only(e) for e in ev["episodes"]]
                    runs.write_json(d / name, ev)
        if (d / "curve.csv").is_file():
            with open(d / ".curve.csv.gz", "wb") as raw:  # mtime 0: the same bytes each time
                with gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as f:
                    f.write((d / "curve.csv").read_bytes())
            (d / ".curve.csv.gz").rename(d / "curve.csv.gz")
            (d / "curve.csv").unlink()


def at_goal(m):
    return (
        m["success"] >= 100 * GOAL_SUCCESS and m["ratio"] is not None and m["ratio"] <= GOAL_RATIO
    )


def better(m, rule):
    return m["success"] >= rule["success"] and m["ratio"] is not None and m["ratio"] < rule["ratio"]


def stage1_winner(at):
    """Stage 1's candidate by the rule, from {candidate: its finished runs' metrics}: the most runs
    at the goal, a tie to the lower mean ratio; None unless it has all six and 4 at the goal."""
    whole = {c: ms for c, ms in at.items() if len(ms) == len(VARIANTS) * len(SEEDS)}
    ratios = lambda c: [m["ratio"] for m in whole[c] if m["ratio"] is not None] or [np.inf]
    key = lambda c: (sum(map(at_goal, whole[c])), -np.mean(ratios(c)))
    best = max(whole, key=key, default=None)
    return best if best is not None and key(best)[0] >= 4 else None


def table(folder=RUNS, out=None):
    """The stages' table (Markdown on stdout), stage 1's winner and the figure."""
    rows, points, lost, at, rules = [], {}, {}, {}, {}
    todo = stage1() + [r for c in CANDIDATES for r in stage2(c)]
    for c, v, e in dict.fromkeys((c, v, e) for c, v, e, _ in todo):
        done = [s for s in SEEDS if (folder / run_name(c, v, e, s) / "meta.json").is_file()]
        if not done:
            continue
        rule = rules.setdefault(e, controller_metrics(e))
        ms = [run_metrics(folder / run_name(c, v, e, s)) for s in done]
        if e == 3:
            points[c, v] = [(m["success"], m["ratio"]) for m in ms if m["ratio"] is not None]
            lost[c, v] = sum(m["ratio"] is None for m in ms)  # no success: no ratio to draw
            at[c] = at.get(c, []) + ms
        f = lambda k, ms=ms: ", ".join("–" if m[k] is None else f"{m[k]:.3g}" for m in ms)
        rows.append(
            f"| {c} | {v} | {e} | {len(ms)} | {f('success')} | {f('ratio')} | "
            f"{f('flight')} | {sum(map(at_goal, ms))} of {len(ms)} | "
            f"{sum(better(m, rule) for m in ms)} of {len(ms)} |"
        )
    for e, m in sorted(rules.items()):
        rows.append(
            f"| the controller | – | {e} | – | {m['success']:.3g} | {m['ratio']:.3g} | "
            f"{m['flight']:.3g} | {int(at_goal(m))} of 1 | – |"
        )
    print(
        "| candidate | variant | class | seeds | success % (per seed) | energy / optimum (per "
        "seed) | flight m | runs at the goal | runs better than the controller |\n"
        "|---|---|---|---|---|---|---|---|---|\n" + "\n".join(rows)
    )
    unfinished = [r for r in stage1() if not (folder / run_name(*r) / "meta.json").is_file()]
    if unfinished:
        print(f"\nStage 1: {len(unfinished)} of {len(stage1())} runs not finished, no winner yet")
    elif at:
        best = stage1_winner(at)
        print(
            "\nStage 1's winner by the rule: "
            f"{best or 'none (none has 4 of its 6 runs at the goal)'}"
        )
    if points:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
        for ax, v in zip(axes, VARIANTS, strict=True):
            for (c, w), pts in points.items():
                if w == v and pts:
                    ax.plot([p[1] for p in pts], [p[0] for p in pts], "o", label=c, alpha=0.8)
            rule = rules[3]
            ax.plot([rule["ratio"]], [rule["success"]], "k*", ms=12, label="the controller")
            gone = [f"{c}: {n} runs" for (c, w), n in lost.items() if w == v and n]
            if gone:
                ax.text(
                    0.05, 40, "not drawn, 0 % success (no ratio):\n" + "\n".join(gone), fontsize=8
                )
            ax.axvspan(0, GOAL_RATIO, ymin=(100 * GOAL_SUCCESS + 3) / 106, color="green", alpha=0.1)
            ax.set(
                title=f"{v}, Env 3's class, validation maps",
                xlabel="energy / each episode's optimum (successes)",
                ylim=(-3, 103),
            )
            ax.legend(fontsize=7)
        axes[0].set_ylabel("success %")
        fig.savefig(
            out or HERE / "guided.png", dpi=110, bbox_inches="tight", metadata={"Software": None}
        )


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="one run of a candidate")
    t.add_argument("--candidate", choices=list(CANDIDATES), required=True)
    t.add_argument("--variant", choices=VARIANTS, required=True)
    t.add_argument("--env", type=int, choices=(1, 2, 3), default=3)
    t.add_argument(
        "--seed", type=int, choices=range(10), required=True, help="a development seed, 0-9"
    )
    t.add_argument("--steps", type=int, default=BUDGET)
    t.add_argument(
        "--out", default=None, help="default: runs/guided23-CANDIDATE-VARIANT-eE-sS here"
    )
    q = sub.add_parser("plan", help="the commands of a stage's runs not yet finished")
    q.add_argument("--stage", type=int, choices=(1, 2), default=1)
    q.add_argument("--candidate", choices=list(CANDIDATES), help="stage 2: stage 1's winner")
    sub.add_parser("table", help="the section's table and figure")
    sub.add_parser("slim", help="the records' paths replaced by their starts, curves compressed")
    a = p.parse_args(argv)
    if a.cmd == "train":
        out = a.out or RUNS / run_name(a.candidate, a.variant, a.env, a.seed)
        train(a.candidate, a.variant, a.env, a.seed, out, a.steps)
    elif a.cmd == "plan":
        if a.stage == 2 and not a.candidate:
            p.error("--stage 2 needs --candidate, stage 1's winner that `table` names")
        for c, v, e, s in stage1() if a.stage == 1 else stage2(a.candidate):
            if not (RUNS / run_name(c, v, e, s) / "meta.json").is_file():
                print(
                    f"{sys.executable} {Path(__file__).resolve()} train --candidate {c} "
                    f"--variant {v} --env {e} --seed {s}",
                    flush=True,
                )
    elif a.cmd == "slim":
        slim()
    else:
        table()


if __name__ == "__main__":
    runs.command_line(main)
