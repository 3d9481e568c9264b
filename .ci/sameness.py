"""The kit's code trains as the committed grids' commits did, on each CPU kernel family.

    python .ci/sameness.py train --out DIR [--kit PATH]   # the runs below, with the kit at PATH
    python .ci/sameness.py check --out DIR                 # compare DIR with results/sameness/FAMILY/
    python .ci/sameness.py make --family AVX2 --kit WORKTREES  # the golden records, at the grids' commits
    env $(python .ci/sameness.py env --family DEFAULT) COMMAND  # COMMAND with the DEFAULT kernels

A record's last bits depend on the CPU kernels of torch (AVX512, AVX2 or DEFAULT) and of
numpy (X86_V4, X86_V3 or the X86_V2 baseline); kernel_env(FAMILY) sets both, so one
machine with AVX512 can make and check every family, one with AVX2 the lower two. The
golden records in results/sameness/FAMILY/ were made at the commits that trained the
committed grids (9278496: the paper grid, whose later commits train alike; ebb313b: the
general grid) by `make`, which runs `train` in a work tree of that commit. test_ippo.py
runs `train` for AVX2 and DEFAULT and reports the first file and row that differ.

The runs cover the paper's path: the seven variants of the grid, Env 1-3, the default
rollout (16 envs x 128 steps, two PPO updates), evaluations during training, the final
evaluation with each episode's lattice optimum, an unseen map; and the general study's
path (fresh maps, held-out test maps). DDPG starts learning after 1,024 steps, not 10,000,
so that its updates run within the budget; DDPG-e1 and DDPG_TWIN-e2 take the grid's one
gradient step per vector step, DDPG-e3 two.
"""
import argparse
import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
GOLDEN = HERE / "results" / "sameness"
COMMON = dict(steps=4096, eval_episodes=3, eval_every=2048, seed=100, progress=False)
RUNS = {   # name: (the grid's commit, its variant, the Config fields besides COMMON)
    "IPPO-e1": ("9278496", "IPPO", dict(env=1, unseen_maps=1)),
    "PPO-e2": ("9278496", "PPO", dict(env=2, unseen_maps=1)),
    "DDPG-e3": ("9278496", "DDPG", dict(env=3, unseen_maps=1, learning_starts=1024)),
    "PPO_GRU-e3": ("9278496", "PPO_GRU", dict(env=3)),
    "PPO_OU-e3": ("9278496", "PPO_OU", dict(env=3)),
    "PPO_ATTEN-e3": ("9278496", "PPO_ATTEN", dict(env=3)),
    "DDPG-e1": ("9278496", "DDPG", dict(env=1, learning_starts=1024, updates_per_step=1)),
    "DDPG_TWIN-e2": ("9278496", "DDPG_TWIN", dict(env=2, learning_starts=1024, updates_per_step=1)),
    "PPO-fresh-e3": ("ebb313b", "PPO", dict(env=3, maps="fresh", heldout_maps=3, heldout="test")),
}
FILES = ("curve.csv", "evals.csv", "eval.json", "unseen.json", "heldout.json")
POLICIES = sorted(HERE.glob("results/policies/*")) + sorted(HERE.glob("results/general/policies/*"))


def policy_evals(family, kit, policies):
    """eval.FAMILY.json beside each committed policy recorded on other kernels (where it was
    recorded with them, eval.json is that): its evaluation by the kit in kit (paths left out)."""
    sys.path.insert(0, str(kit))
    import ippo
    for run in policies:
        if recorded(run, "cpu_capability") == family:
            continue
        ev = ippo.eval_run(run, save=Path(run) / f".eval.{family}.tmp")
        ev["episodes"] = [{k: v for k, v in e.items() if k != "path"} for e in ev["episodes"]]
        ippo.write_json(Path(run) / f"eval.{family}.json", ev)
        (Path(run) / f".eval.{family}.tmp").unlink()


def kernel_env(family):
    """The environment variables that make a new process use the kernels of family (one the CPU has, or a lower one)."""
    sys.path.insert(0, str(HERE))
    from ippo import NUMPY_LEVELS
    off = list(NUMPY_LEVELS.values())[:list(NUMPY_LEVELS).index(family)]   # and numpy's levels above X86_V4:
    return dict(ATEN_CPU_CAPABILITY=family.lower(), NPY_DISABLE_CPU_FEATURES=" ".join(["AVX512_SPR", "AVX512_ICL"] * bool(off) + off[::-1]))


def train_all(out, kit=HERE, runs=RUNS):
    """Train each run with the ippo.py and env.py of the folder kit; return this process's kernel family."""
    sys.path.insert(0, str(kit))
    import ippo
    for name, (_, variant, fields) in runs.items():
        flags = getattr(ippo.VARIANTS[variant], "flags", ippo.VARIANTS[variant])   # the grids' commits: Variant(flags, ...)
        ippo.train(ippo.Config(**flags, **COMMON, **fields), out=Path(out) / name)
    family = ippo.kernel_family() if hasattr(ippo, "kernel_family") else None
    (Path(out) / "family").write_text(family or ippo.versions()["cpu_capability"])
    return family


def recorded(run, key):
    """A field of the run's meta.json ("" where it is empty)."""
    return json.loads((Path(run) / "meta.json").read_text()).get(key) or ""


def first_difference(got, want, where=""):
    """Where two JSON values first differ, as 'episodes[1].path[57]: 1.23 against 1.24', or None."""
    if isinstance(want, dict) and isinstance(got, dict):
        for k in list(want) + [k for k in got if k not in want]:
            if k not in got or k not in want:
                return f"{where}.{k}: {'missing' if k not in got else 'not in the golden record'}"
            d = first_difference(got[k], want[k], f"{where}.{k}")
            if d:
                return d
        return None
    if isinstance(want, list) and isinstance(got, list):
        for i, (g, w) in enumerate(zip(got, want)):
            d = first_difference(g, w, f"{where}[{i}]")
            if d:
                return d
        return None if len(got) == len(want) else f"{where}: {len(got)} items against {len(want)}"
    return None if got == want else f"{where or 'the value'}: {got!r} against {want!r}"


def compare(got_dir, want_dir):
    """[(file, what differs)] between a run's record and its golden one; empty when identical."""
    out = []
    for name in FILES:
        got, want = Path(got_dir) / name, Path(want_dir) / name
        if got.is_file() != want.is_file():
            out.append((name, "missing" if want.is_file() else "not in the golden record"))
        elif got.is_file() and got.read_bytes() != want.read_bytes():
            if name.endswith(".csv"):
                g, w = (list(csv.reader(io.StringIO(p.read_text()))) for p in (got, want))
                row = next((i for i, (a, b) in enumerate(zip(g, w)) if a != b), min(len(g), len(w)))
                what = (f"row {row}: {g[row]} against {w[row]}" if row < min(len(g), len(w))
                        else f"{len(g)} rows against {len(w)}")
            else:
                what = first_difference(json.loads(got.read_text()), json.loads(want.read_text())) or "formatting"
            out.append((name, what))
    return out


def check(out, golden=GOLDEN):
    """Every run of out against the golden records of out's family: lines that say what differs."""
    family = (Path(out) / "family").read_text()
    if not (golden / family).is_dir():
        return [f"no golden records for the kernel family {family} (`python .ci/sameness.py make` makes them)"]
    return [f"{family} {run}/{name}: {what}" for run in RUNS for name, what in compare(Path(out) / run, golden / family / run)]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("cmd", choices=("train", "check", "make", "env"))
    p.add_argument("--only", choices=("runs", "policies"), help="make: only the runs, or only the policies' evaluations")
    p.add_argument("--out", help="folder of the runs (train, check)")
    p.add_argument("--kit", default=str(HERE), help="the kit to train with (train; make: a work tree of a grid's commit)")
    p.add_argument("--family", help="make: the kernel family, AVX512, AVX2 or DEFAULT")
    a = p.parse_args(argv)
    if a.cmd == "env":   # for a shell: env $(python .ci/sameness.py env --family DEFAULT) COMMAND
        print(" ".join(f"{k}={v.replace(' ', ',')}" for k, v in kernel_env(a.family).items()))
    elif a.cmd == "train":
        train_all(a.out, a.kit)
    elif a.cmd == "check":
        lines = check(a.out)
        print("\n".join(lines) or "identical to the golden records")
        sys.exit(bool(lines))
    else:   # each run at its grid's commit: --kit is a folder of work trees named by commit
        env = dict(os.environ, **kernel_env(a.family))
        here = subprocess.run([sys.executable, "-c", "import ippo; print(ippo.kernel_family())"], cwd=HERE, env=env,
                              capture_output=True, text=True, check=True).stdout.strip()
        if here != a.family:
            sys.exit(f"sameness.py: this machine gives {here} kernels when asked for {a.family}")
        start = f"import sys; sys.path.insert(0, {str(HERE / '.ci')!r}); import sameness as s; s."
        for commit in sorted({c for c, _, _ in RUNS.values()}):
            kit, runs = str(Path(a.kit) / commit), [k for k, v in RUNS.items() if v[0] == commit]
            policies = [str(p) for p in POLICIES if recorded(p, "git_commit").startswith(commit)]
            steps = dict(runs=f"train_all({str(GOLDEN / a.family)!r}, {kit!r}, {{k: s.RUNS[k] for k in {runs!r}}})",
                         policies=f"policy_evals({a.family!r}, {kit!r}, {policies!r})")
            for step, code in steps.items():
                if a.only in (None, step):
                    subprocess.run([sys.executable, "-c", start + code], check=True, env=env)
        (GOLDEN / a.family / "family").write_text(a.family)
        for model in (GOLDEN / a.family).glob("*/model.pt"):   # the records are what is compared
            model.unlink()


if __name__ == "__main__":
    main()
