"""The kit's code trains as the committed grids' commits did, compared on the machine that runs it.

    python .ci/sameness.py train --out DIR [--kit PATH]  # the runs below, with the kit at PATH
    python .ci/sameness.py reference         # the same runs at the grids' commits (cached)
    python .ci/sameness.py check --out DIR   # DIR against the references: what differs
    env $(python .ci/sameness.py env) COMMAND  # COMMAND with torch's, numpy's plainest kernels

A record's last bits depend on the CPU (its model and features pick torch's and numpy's kernels)
and on the library versions, so no stored record can be right on every machine. Instead the runs
are trained twice here: with the kit's code, and with the code of the commits that trained the
committed grids (9278496: the paper grid, whose later commits train alike; ebb313b: the general
grid), taken from git history (`git archive`) into .cache/sameness/, one folder per commit, CPU
signature and versions (runs.cpu_signature), built once per machine and environment. Both must
agree byte for byte; `check` names the first file and row that differ. Without git history (a
tarball) there is no old code to train: the test says so and checks that two trainings of one
seed agree.

The runs cover the paper's path: the seven variants of the grid, Env 1-3, the default rollout
(16 envs x 128 steps, two PPO updates), evaluations during training, the final evaluation with
each episode's lattice optimum, an unseen map; and the general study's path (fresh maps,
held-out test maps). DDPG starts learning after 1,024 steps, not 10,000, so that its updates run
within the budget; DDPG-e1 and DDPG_TWIN-e2 take the grid's one gradient step per vector step,
DDPG-e3 two. The whole set trains in about 30 s on one core.
"""

import argparse
import csv
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
CACHE = HERE / ".cache" / "sameness"
COMMON = dict(steps=4096, eval_episodes=3, eval_every=2048, seed=100, progress=False)
RUNS = {  # name: (the grid's commit, its variant, the Config fields besides COMMON)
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
CODE = ("ippo.py", "env.py", "planner.py")  # what a run imports


def train_all(out, kit=HERE, runs=RUNS):
    """Train each run with the ippo.py and env.py of the folder kit, into out/NAME."""
    sys.path.insert(0, str(kit))
    import ippo

    for name, (_, variant, fields) in runs.items():
        flags = getattr(ippo.VARIANTS[variant], "flags", ippo.VARIANTS[variant])
        ippo.train(ippo.Config(**flags, **COMMON, **fields), out=Path(out) / name)


def other_kernels_env():
    """Environment variables that make a new process use torch's DEFAULT kernels and numpy's
    baseline loops only (every dispatch target this CPU offers switched off): another machine's
    arithmetic, on this one."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    targets = [t for t in __cpu_dispatch__ if __cpu_features__.get(t)]
    return dict(ATEN_CPU_CAPABILITY="default", NPY_DISABLE_CPU_FEATURES=",".join(targets))


def git(*args):
    return subprocess.run(["git", *args], cwd=HERE, capture_output=True, timeout=60)


def has_history(commits):
    """Whether git history holds every one of commits (a tarball of the kit has none)."""
    return all(git("cat-file", "-e", f"{c}^{{commit}}").returncode == 0 for c in commits)


def machine_key():
    """This process's CPU signature and library versions, as a folder name."""
    sys.path.insert(0, str(HERE))
    import runs

    v = runs.versions()
    return f"{v['cpu_signature']}-numpy{v['numpy']}-torch{v['torch']}".replace("+", "_")


def reference(commit):
    """The folder of commit's runs (RUNS) trained by its code on this machine (its CPU signature and
    versions), trained now unless cached: written under a hidden name, then renamed."""
    runs = [k for k, v in RUNS.items() if v[0] == commit]
    folder = CACHE / f"{commit}-{machine_key()}"
    if (folder / "done").is_file():
        return folder
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.partial-", dir=CACHE))
    try:
        archive = git("archive", "--format=tar", commit, *CODE)
        if archive.returncode:
            sys.exit(f"sameness.py: git archive {commit} failed: {archive.stderr.decode().strip()}")
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive.stdout, check=True)
        code = f"import sys; sys.path.insert(0, {str(HERE / '.ci')!r}); import sameness as s; "
        code += (
            f"s.train_all({str(tmp / 'runs')!r}, {str(tmp)!r}, {{k: s.RUNS[k] for k in {runs!r}}})"
        )
        subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp)
        (tmp / "done").write_text(commit)
        shutil.rmtree(folder, ignore_errors=True)
        os.rename(tmp, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return folder


def first_difference(got, want, where=""):
    """Where two JSON values first differ, as 'episodes[1].path[57]: 1.23 against 1.24', or None."""
    if isinstance(want, dict) and isinstance(got, dict):
        for k in list(want) + [k for k in got if k not in want]:
            if k not in got or k not in want:
                return f"{where}.{k}: {'missing' if k not in got else 'not in the reference'}"
            d = first_difference(got[k], want[k], f"{where}.{k}")
            if d:
                return d
        return None
    if isinstance(want, list) and isinstance(got, list):
        for i, (g, w) in enumerate(zip(got, want, strict=False)):
            d = first_difference(g, w, f"{where}[{i}]")
            if d:
                return d
        return None if len(got) == len(want) else f"{where}: {len(got)} items against {len(want)}"
    return None if got == want else f"{where or 'the value'}: {got!r} against {want!r}"


def compare(got_dir, want_dir):
    """[(file, what differs)] between a run's record and its reference; empty when identical."""
    out = []
    for name in FILES:
        got, want = Path(got_dir) / name, Path(want_dir) / name
        if got.is_file() != want.is_file():
            out.append((name, "missing" if want.is_file() else "not in the reference"))
        elif got.is_file() and got.read_bytes() != want.read_bytes():
            if name.endswith(".csv"):
                g, w = (list(csv.reader(io.StringIO(p.read_text()))) for p in (got, want))
                row = next(
                    (i for i, (a, b) in enumerate(zip(g, w, strict=False)) if a != b),
                    min(len(g), len(w)),
                )
                short = row < min(len(g), len(w))
                what = (
                    f"row {row}: {g[row]} against {w[row]}"
                    if short
                    else f"{len(g)} rows against {len(w)}"
                )
            else:
                got_json, want_json = json.loads(got.read_text()), json.loads(want.read_text())
                what = first_difference(got_json, want_json) or "formatting"
            out.append((name, what))
    return out


def check(out, references):
    """Every run of out against its reference (references: commit -> folder): lines that say what
    differs."""
    return [
        f"{run}/{name}: {what}"
        for run, (commit, _, _) in RUNS.items()
        for name, what in compare(Path(out) / run, Path(references[commit]) / "runs" / run)
    ]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("cmd", choices=("train", "reference", "check", "env"))
    p.add_argument("--out", help="folder of the runs (train, check)")
    p.add_argument("--kit", default=str(HERE), help="the kit to train with (train)")
    a = p.parse_args(argv)
    commits = sorted({c for c, _, _ in RUNS.values()})
    if a.cmd == "env":  # for a shell: env $(python .ci/sameness.py env) COMMAND
        print(" ".join(f"{k}={v}" for k, v in other_kernels_env().items()))
    elif a.cmd == "train":
        train_all(a.out, a.kit)
    elif not has_history(commits):
        sys.exit(f"sameness.py: no git history holds the commits {', '.join(commits)} (a tarball?)")
    elif a.cmd == "reference":
        print("\n".join(str(reference(c)) for c in commits))
    else:
        lines = check(a.out, {c: reference(c) for c in commits})
        print("\n".join(lines) or "identical to the grids' commits' runs on this machine")
        sys.exit(bool(lines))


if __name__ == "__main__":
    main()
