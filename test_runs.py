"""Tests of runs.py, each an executable example with numbers: the CPU signature and provenance a
record names, run records written, loaded and re-evaluated (bit for bit on their CPU, by the
statistical check elsewhere; the committed policies), and the checks of settings and paths with
their one-line errors. `python -m pytest -q` runs them with the other test files (`FAST=1` leaves
out the end-to-end runs, conftest.py).
"""

import dataclasses
import hashlib
import json
import math
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import env
import experiments
import ippo
import runs

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / ".ci"))
import sameness  # noqa: E402  (other_kernels_env: another machine's arithmetic, on this one)

PY = sys.executable
PER_SEED = sum(
    len(x.maps) for x in experiments.GRID.values()
)  # the grid's runs per seed (15 for the paper's)


# --------------------------------------------------------------------------------------
# Provenance and the CPU signature: what a record names of its code and its machine
# --------------------------------------------------------------------------------------
def test_the_cpu_signature_names_the_model_kernel_flags_torch_and_numpy():
    signature, parts = runs.cpu_signature()
    assert (
        set(parts) == {"machine", "model", "flags", "torch", "numpy"}
        and parts["torch"] in signature
    )
    assert signature.startswith(f"{platform.machine()}-{torch.backends.cpu.get_cpu_capability()}-")
    assert re.fullmatch(r"[0-9a-f]{10}", signature.rsplit("-", 1)[1])
    assert not any(runs.KERNEL_FLAGS.search(f) for f in ("smep", "ht", "sse2", "aes"))
    assert all(
        runs.KERNEL_FLAGS.search(f)
        for f in ("avx2", "avx512_vnni", "fma", "asimd", "sve2", "feat_bf16")
    )
    code = "import runs; print(runs.cpu_signature()[0])"  # the plainest kernels: another signature
    other = subprocess.run(
        [PY, "-c", code],
        cwd=HERE,
        capture_output=True,
        text=True,
        env=dict(os.environ, **sameness.other_kernels_env()),
    ).stdout.strip()
    assert other.startswith(f"{platform.machine()}-DEFAULT-") and other != signature


@pytest.mark.end_to_end
def test_run_records_the_commit_it_started_with_and_its_unseen_maps(tmp_path, monkeypatch):
    commits = iter(
        ["commit-at-start", "commit-at-end"]
    )  # e.g. a commit landing while a long run trains
    monkeypatch.setattr(runs, "git_commit", lambda: next(commits))
    cfg = ippo.Config(env=1, steps=512, rollout=32, eval_episodes=2, unseen_maps=2, progress=False)
    ippo.train(cfg, out=tmp_path / "run")
    assert (
        json.loads((tmp_path / "run" / "meta.json").read_text())["git_commit"] == "commit-at-start"
    )
    unseen = json.loads((tmp_path / "run" / "unseen.json").read_text())
    assert [u["map_seed"] for u in unseen] == [1, 2] and all(u["summary"]["n"] == 2 for u in unseen)
    again = runs.eval_run(tmp_path / "run", map_seed=2)  # the same evaluation, from the saved model
    assert {k: again["summary"][k] for k in unseen[1]["summary"]} == pytest.approx(
        unseen[1]["summary"]
    )
    assert all(
        e["optimum_J"] > 0 for e in again["episodes"]
    )  # eval plans each episode on the unseen map too


@pytest.mark.end_to_end
def test_a_run_outside_a_git_checkout_says_it_has_no_commit_and_hashes_its_sources(tmp_path):
    kit = tmp_path / "kit"
    kit.mkdir()
    for name in ("ippo.py", "runs.py", "env.py", "planner.py"):
        shutil.copy(HERE / name, kit / name)
    subprocess.run(
        [
            sys.executable,
            str(kit / "ippo.py"),
            "train",
            "--steps",
            "64",
            "--rollout",
            "32",
            "--eval-episodes",
            "1",
            "--max-steps",
            "20",
            "--planner-resolution",
            "0",
            "--no-progress",
            "--out",
            str(tmp_path / "run"),
        ],
        check=True,
        capture_output=True,
        cwd=tmp_path,
        timeout=300,
    )
    meta = json.loads((tmp_path / "run" / "meta.json").read_text())
    assert meta["git_commit"] is None and meta["no_commit"].startswith("not a git checkout")
    assert meta["source_sha256"] == {
        n: hashlib.sha256((HERE / n).read_bytes()).hexdigest()
        for n in ("ippo.py", "env.py", "planner.py")
    }


# --------------------------------------------------------------------------------------
# Writing, loading and re-evaluating runs: bit for bit on their CPU, statistically elsewhere
# --------------------------------------------------------------------------------------
@pytest.mark.end_to_end
def test_run_record_and_cli_eval_reproduce_stored_evaluation(tmp_path):
    out = tmp_path / "run"
    cfg = ippo.Config(
        env=1,
        variant="",
        gru=True,
        steps=2048,
        rollout=64,
        eval_episodes=3,
        eval_every=1024,
        progress=False,
    )
    r = ippo.train(cfg, out=out)
    assert sorted(os.listdir(tmp_path)) == ["run"]  # no partial directory left behind
    assert {"config.json", "meta.json", "curve.csv", "model.pt", "eval.json", "evals.csv"} <= set(
        os.listdir(out)
    )
    evals = (out / "evals.csv").read_text().strip().splitlines()  # at 0, 1024 and the end
    assert [int(x.split(",")[0]) for x in evals[1:]] == [0, 1024, 2048]
    meta = json.loads((out / "meta.json").read_text())
    assert (
        meta["env_steps"] == 2048
        and meta["stop_reason"] == "steps"
        and meta["episodes"] == len(r["curve"])
    )
    walls = meta[
        "eval_wall_time_s"
    ]  # measured at each of evals.csv's rows, the last at the run's end
    assert len(walls) == 3 and walls == sorted(walls) and walls[-1] == round(meta["wall_time_s"], 3)
    rows = (out / "curve.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + len(r["curve"]) and rows[0].startswith(
        "episode,env_steps,return,success"
    )
    ev = json.loads((out / "eval.json").read_text())
    assert (
        len(ev["episodes"]) == 3
        and len(ev["episodes"][0]["path"]) == ev["episodes"][0]["steps"] + 1
    )
    p = subprocess.run(
        [PY, str(HERE / "ippo.py"), "eval", "--run", str(out)], capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert (
        lines[0] == f"{out}: bit for bit: identical to the stored eval.json (recorded on this CPU, "
        f"{runs.cpu_signature()[0]})"
    )
    assert "PPO_GRU env 1 seed 0: success" in lines[-1] and " %" in lines[-1]
    pretend = dict(
        os.environ, **{runs.SIGNATURE_VARIABLE: "pretended-cpu"}
    )  # on another CPU: the statistical check
    p = subprocess.run(
        [PY, str(HERE / "ippo.py"), "eval", "--run", str(out)],
        capture_output=True,
        text=True,
        env=pretend,
    )
    assert p.stdout.startswith(
        f"{out}: statistical check (recorded on CPU {runs.cpu_signature()[0]}, this one is "
        "pretended-cpu) against the stored eval.json passes, bit for bit identical too"
    ), p.stdout
    with pytest.raises(SystemExit, match="already exists"):
        ippo.train(cfg, out=out)
    model = torch.load(
        out / "model.pt", weights_only=True
    )  # a config that no longer matches the policy's inputs
    torch.save(
        dict(model, config=dict(model["config"], env_kwargs='{"goal_local": 0}')), out / "model.pt"
    )
    with pytest.raises(
        SystemExit,
        match=f"takes {env.OBS_DIM + 2} inputs but env.py gives {env.OBS_DIM} for its config "
        f'.task learnable, env_kwargs {{"goal_local": 0}}.$',
    ):
        runs.eval_run(out)


def test_a_reevaluation_is_compared_bit_for_bit_on_its_cpu_and_statistically_elsewhere(monkeypatch):
    """Same CPU signature and versions: identical or DIFFERS. Another signature: the success count
    within the exact 99.9 % binomial interval of the recorded one, the mean energy and path within
    3.29 s sqrt(2 / n) of the recorded means (s: the recorded episodes' standard deviation)."""
    here = runs.versions()
    energies = [
        8000.0,
        8400.0,
        7600.0,
        8000.0,
    ] * 5  # s = 290.2 J; tolerance 3.29 * 290.2 * sqrt(2 / 20) = 302.0 J
    episode = lambda i, e, won=1: dict(
        success=won, energy_J=e, path_length=60.0 + i, goal=[45, 45, 0]
    )
    stored = dict(
        summary=dict(success_rate=1.0), episodes=[episode(i, e) for i, e in enumerate(energies)]
    )
    moved = lambda de, won=1: dict(
        stored, episodes=[episode(i, e + de, won) for i, e in enumerate(energies)]
    )
    ours = dict(cpu_signature=here["cpu_signature"], numpy=here["numpy"], torch=here["torch"])
    assert runs.check_reevaluation(stored, stored, ours) == (
        True,
        "bit for bit: identical to the stored eval.json "
        f"(recorded on this CPU, {here['cpu_signature']})",
    )
    ok, line = runs.check_reevaluation(moved(1e-6), stored, ours)
    assert not ok and line.startswith("bit for bit: DIFFERS from the stored eval.json")
    foreign = dict(ours, cpu_signature="aarch64-DEFAULT-0000000000")
    ok, line = runs.check_reevaluation(moved(301.0), stored, foreign)
    assert ok and line.startswith(
        "statistical check (recorded on CPU aarch64-DEFAULT-0000000000, this one is "
    )
    assert (
        "passes: success 20/20 (recorded 20/20: 13-20 pass); energy +301 J (tolerance 302); "
        "path +0 m" in line
    )
    ok, line = runs.check_reevaluation(moved(303.0), stored, foreign)
    assert not ok and "FAILS (energy_J): " in line
    fewer = dict(
        stored, episodes=[dict(e, success=i >= 7) for i, e in enumerate(stored["episodes"])]
    )  # 13/20
    assert runs.check_reevaluation(fewer, stored, foreign)[0]
    fewest = dict(
        stored, episodes=[dict(e, success=i >= 8) for i, e in enumerate(stored["episodes"])]
    )  # 12/20
    ok, line = runs.check_reevaluation(fewest, stored, dict(ours, torch="0.1"))
    assert (
        not ok
        and line.startswith("statistical check (recorded with numpy")
        and "FAILS (success)" in line
    )
    more = dict(
        stored, episodes=stored["episodes"] + stored["episodes"][:5]
    )  # 25 episodes, 20 kept
    assert not runs.check_reevaluation(more, stored, ours)[0]  # neither identical on this CPU
    ok, line = runs.check_reevaluation(more, stored, foreign)
    assert not ok and "FAILS (success)" in line and "success 20/25" in line  # nor elsewhere
    ok, line = runs.check_reevaluation(stored, stored, {})  # a record made before signatures
    assert (
        ok
        and "recorded on an unrecorded CPU" in line
        and line.count("bit for bit identical too") == 1
    )
    lo, hi = runs.binomial_interval(24, 25, 1e-3)  # the exact interval's ends, by their tail sums
    assert sum(
        math.comb(25, j) * lo**j * (1 - lo) ** (25 - j) for j in range(24, 26)
    ) == pytest.approx(5e-4)
    assert hi**25 == pytest.approx(1 - 5e-4) and runs.binomial_interval(0, 25, 1e-3)[0] == 0.0
    monkeypatch.setenv(runs.SIGNATURE_VARIABLE, "pretended-cpu")  # a pretended other machine
    runs.cpu_signature.cache_clear()
    try:
        assert runs.versions()["cpu_signature"] == "pretended-cpu"
        assert runs.check_reevaluation(stored, stored, ours)[1].startswith("statistical check")
    finally:
        monkeypatch.delenv(runs.SIGNATURE_VARIABLE)
        runs.cpu_signature.cache_clear()


COMMITTED_POLICIES = sorted(HERE.glob("results/policies/*")) + sorted(
    HERE.glob("results/general/policies/*")
)


@pytest.mark.parametrize("run", COMMITTED_POLICIES, ids=lambda p: p.name)
def test_the_committed_policies_give_their_stored_evaluations_with_the_kits_code(run):
    """The committed grids' policies, driven by the kit's env.py and ippo.py, give their 25 stored
    episodes: bit for bit on the CPU signature and versions a record names, elsewhere (and for
    records made before signatures) within the statistical check's bounds (runs.check_reevaluation).
    The planner's ratios are left to `ippo.py eval`, which checks them too."""
    cfg, model, stored = runs.load_run(run)
    actor = ippo.build_actor(model, model["obs_dim"], model["act_dim"], cfg)
    envs = ippo.make_env(cfg, cfg.eval_episodes, cfg.eval_seed, evaluation=True)
    assert envs.obs_dim == model["obs_dim"], (
        f"the policy takes {model['obs_dim']} inputs, env.py gives {envs.obs_dim}"
    )
    ev = ippo.evaluate(actor, envs, cfg.eval_seed, torch.device("cpu"))
    ratios = ("optimum_J", "energy_ratio", "success_mean_energy_ratio")
    stored = dict(
        stored,
        summary={k: v for k, v in stored["summary"].items() if k not in ratios},
        episodes=[{k: v for k, v in e.items() if k not in ratios} for e in stored["episodes"]],
    )
    ok, line = runs.check_reevaluation(json.loads(json.dumps(ev)), stored, runs.recorded_meta(run))
    assert ok, line


@pytest.mark.parametrize("name", ["PPO-env3", "DDPG-env2"])
def test_a_perturbed_committed_policy_fails_the_statistical_check(name):
    """Every weight times (1 + 0.2 N(0, 1)): PPO-env3 spends 6.5 kJ more, DDPG-env2 flies 265 m
    less, far outside the bounds (0.36 kJ; 243 m), and the check fails."""
    run = HERE / "results" / "policies" / name
    cfg, model, stored = runs.load_run(run)
    actor = ippo.build_actor(model, model["obs_dim"], model["act_dim"], cfg)
    noise = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in actor.parameters():
            p.mul_(1 + 0.2 * torch.randn(p.shape, generator=noise))
    ev = ippo.evaluate(
        actor,
        ippo.make_env(cfg, cfg.eval_episodes, cfg.eval_seed, evaluation=True),
        cfg.eval_seed,
        torch.device("cpu"),
    )
    ok, line = runs.check_reevaluation(json.loads(json.dumps(ev)), stored, runs.recorded_meta(run))
    assert (
        not ok and line.startswith("statistical check") and "FAILS (energy_J, path_length)" in line
    ), line


# --------------------------------------------------------------------------------------
# The checks of settings and paths, and the command line
# --------------------------------------------------------------------------------------
BAD_INPUTS = [  # (command, what the one-line error must say: the flag or file and what is wrong
    # with it); X is a run folder that must not appear; a name of bad_input_folder (X, FILE, ...) in
    # a command and <that name> in a message stand for its path
    (["train", "--variant", "FOO", "--out", "X"], "argument --variant: invalid choice: 'FOO'"),
    (
        ["train", "--env", "4", "--out", "X"],
        "argument --env: invalid choice: 4 (choose from 1, 2, 3)",
    ),
    (["train", "--episodes", "0", "--out", "X"], "--episodes must be >= 1, got 0"),
    (
        ["train", "--variant", "IPPO", "--no-ou", "--out", "X"],
        "--variant IPPO sets ou=True, which conflicts with the ou flag given",
    ),
    (["train", "--gamma", "1.5", "--out", "X"], "--gamma must be in (0, 1], got 1.5"),
    (["train", "--max-steps", "0", "--out", "X"], "--max-steps must be >= 1, got 0"),
    (["train", "--reward-scale", "0", "--out", "X"], "--reward-scale must be > 0, got 0.0"),
    (["train", "--seed", "-1", "--out", "X"], "--seed must be >= 0, got -1"),
    (["train", "--eval-seed", "-1", "--out", "X"], "--eval-seed must be >= 0, got -1"),
    (["train", "--lr", "-0.1", "--out", "X"], "--lr must be > 0, got -0.1"),
    (["train", "--lr", "nan", "--out", "X"], "--lr must be a finite float, got nan"),
    (["train", "--ou-theta", "0", "--out", "X"], "--ou-theta must be > 0, got 0.0"),
    (
        ["train", "--ou-theta", "2.5", "--out", "X"],
        "the OU process needs theta dt < 2, got --ou-theta 2.5, --ddpg-ou-theta 0.15, --ou-dt 1.0",
    ),
    (["train", "--unseen-maps", "-1", "--out", "X"], "--unseen-maps must be >= 0, got -1"),
    (["train", "--task", "easy", "--out", "X"], "argument --task: invalid choice: 'easy'"),
    (
        ["train", "--env-kwargs", '{"explore_starts": 5}', "--out", "X"],
        "AmphibiousEnv: explore_starts must be a share in [0, 1], got 5",
    ),
    (
        ["train", "--env-kwargs", '{"sigma_over": 0}', "--out", "X"],
        "AmphibiousEnv: sigma_over must be > 0 m^2, got 0",
    ),
    (
        ["train", "--env-kwargs", "[1]", "--out", "X"],
        "--env-kwargs must be a JSON object, got '[1]'",
    ),
    (
        ["train", "--env-kwargs", '{"etaa": 1}', "--out", "X"],
        "AmphibiousEnv: unknown option(s) ['etaa'] (EnvConfig has v_ground, v_air",
    ),
    (
        ["train", "--env-kwargs", '{"sigma_over": "big"}', "--out", "X"],
        "AmphibiousEnv: sigma_over must be a float, got 'big'",
    ),
    (
        ["train", "--env-kwargs", '{"traversal": null}', "--out", "X"],
        "AmphibiousEnv: traversal must be a str, got None",
    ),
    (
        ["train", "--env-kwargs", '{"max_steps": 9}', "--out", "X"],
        "max_steps is the trainer's to set: use --max-steps",
    ),
    (
        ["train", "--env-kwargs", '{"gamma": 0.9}', "--out", "X"],
        "gamma is the trainer's to set: use --gamma",
    ),
    (["train", "--lr", "-1e-3", "--out", "X"], "--lr must be > 0, got -0.001"),
    (
        ["train", "--maps", "", "--out", "X"],
        "--maps needs a value (leave the flag out for the default)",
    ),
    (
        ["train", "--maps", "²", "--out", "X"],
        "--maps must be a number of training maps >= 1 or 'fresh', got '²'",
    ),
    (["train", "--heldout", "test", "--out", "X"], "--heldout test needs --heldout-maps M"),
    (
        ["train", "--heldout-maps", "10001", "--out", "X"],
        "--heldout-maps must be at most 10000 (the validation maps' seeds 10000-19999), got 10001",
    ),
    (
        ["train", "--unseen-maps", "10000", "--out", "X"],
        "--unseen-maps must be below 10000 (the held-out maps' seeds), got 10000",
    ),
    (
        ["train", "--minibatch", "100000", "--out", "X"],
        "--minibatch (100000) must be at most one rollout, --num-envs x --rollout",
    ),
    (["train", "--twin-q", "--out", "X"], "--gru and --attn are PPO flags, --twin-q is DDPG's"),
    (
        ["train", "--algo", "ddpg", "--gru", "--out", "X"],
        "--gru and --attn are PPO flags, --twin-q is DDPG's",
    ),
    (
        ["train", "--select-seed", "2027", "--out", "X"],
        "--select-seed needs --eval-every, no --heldout-maps and a seed",
    ),
    (
        ["train", "--select-seed", "2026", "--eval-every", "100", "--out", "X"],
        "--select-seed needs --eval-every, "
        "no --heldout-maps and a seed other than --eval-seed 2026",
    ),
    (
        [
            "train",
            "--select-seed",
            "2027",
            "--eval-every",
            "100",
            "--heldout-maps",
            "3",
            "--out",
            "X",
        ],
        "--select-seed needs --eval-every, no --heldout-maps",
    ),
    (
        ["eval", "--run", "RUN", "--best"],
        "<RUN> is not a finished run (model_best.pt missing; train --select-seed writes it)",
    ),
    (["train", "--out", "FILE"], "--out: <FILE> already exists; choose another --out or remove it"),
    (
        ["train", "--out", "EMPTY"],
        "--out: <EMPTY> already exists; choose another --out or remove it",
    ),
    (["train", "--out", "FILE/run"], "--out: <FILE> is a file, so <FILE/run> cannot be made"),
    (["train", "--out", "/proc/run/x"], "--out: cannot write into /proc"),
    (
        ["eval", "--run", "MISSING", "--save", "/proc/e.json"],
        "eval --save: cannot write into /proc",
    ),
    (["eval", "--run", "EMPTYMODEL"], "<EMPTYMODEL> is corrupt (ValueError: model.pt is empty)"),
    (["jobs", "--profile", "huge"], "argument --profile: invalid choice: 'huge'"),
    (["watch", "--todo", "MISSING"], "--todo <MISSING>: no such file"),
    (["watch", "--todo", "FILE"], "--todo <FILE>: line 1 is not an `ippo.py train` command"),
    (
        ["jobs", "--profile", "smoke", "--runs", "X", "--out", "FILE"],
        "--out <FILE> is a file, not a folder for the report",
    ),
    (["report", "--seeds", "0"], "argument --seeds: must be an integer, at least 1, got '0'"),
    (
        ["report", "--profile", "smoke", "--runs", "EMPTY", "--out", "X"],
        "no finished run under <EMPTY> (a typo in --runs?)",
    ),
    (
        ["report", "--profile", "smoke", "--runs", "TRUNCATED", "--out", "X"],
        "<TRUNCATED>/run-s0/eval.json is corrupt (Unterminated",
    ),
    (
        ["report", "--profile", "smoke", "--runs", "RUNS", "--out", "FULLER"],
        "<FULLER> holds a report of 2 runs and this one would have 1 (from <RUNS>)",
    ),
    (["eval", "--run", "MISSING"], "no run directory <MISSING>"),
    (
        ["eval", "--run", "CORRUPT"],
        "<CORRUPT> is corrupt (ValueError: model.pt is not a torch checkpoint)",
    ),
    (
        ["eval", "--run", "MISSING", "--save", "NODIR/e.json"],
        "eval --save: no folder <NODIR> to write e.json into",
    ),
    (
        ["eval", "--run", "MISSING", "--map-seed", "-9000"],
        "eval --map-seed must be >= 0 (an unseen map), got -9000",
    ),
    (["map", "1", "NODIR/m.png"], "map: no folder <NODIR> to write m.png into"),
    (
        ["compare", "--old", "EMPTY", "--new", "RUNS"],
        "compare --old: no finished run under <EMPTY>: pass a folder of run records",
    ),
    (
        ["compare", "--old", "RUNS", "--new", "MISSING"],
        "compare --new: no finished run under <MISSING>: pass a folder of run records",
    ),
    (
        ["report", "--profile", "smoke", "--runs", "NOSTART", "--out", "X"],
        "<NOSTART>/run-s0's meta.json or eval.json lacks started: move the run away",
    ),
    (
        ["compare", "--old", "FILE", "--new", "RUNS"],
        "compare --old: <FILE> is a file, not a folder of run records",
    ),
    (
        ["compare", "--old", "RUNS", "--new", "RUNS", "--out", "M.xyz"],
        "compare --out: cannot write a .xyz file (m.xyz): use one of .md",
    ),
    (
        ["compare", "--old", "RUNS", "--new", "RUNS", "--out", "NODIR/c.md"],
        "compare --out: no folder <NODIR> to write c.md into",
    ),
    (["map", "1", "M.xyz"], "map: cannot write a .xyz file (m.xyz): use one of .png, .pdf, .svg"),
    (
        ["map", "1", "M.png", "--map-seed", "-9000"],
        "map --map-seed must be >= 0 (an unseen map), got -9000",
    ),
    ([], "choose a command: train, eval"),
]


def bad_input_folder(tmp_path):
    """The files the BAD_INPUTS refer to: a corrupt run, a runs folder with a truncated eval.json,
    one finished run (a copy of a committed record) and a report made from two runs."""
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    for name in ("config.json", "meta.json", "model.pt"):
        (corrupt / name).write_text("not what it should be")
    record = HERE / "results" / "runs" / "PPO-e1-s100"
    shutil.copytree(record, tmp_path / "truncated" / "run-s0")
    (tmp_path / "truncated" / "run-s0" / "eval.json").write_text('{"seed": 2026, "episo')
    shutil.copytree(record, tmp_path / "nostart" / "run-s0")
    meta = json.loads((record / "meta.json").read_text())
    del meta["started"]
    (tmp_path / "nostart" / "run-s0" / "meta.json").write_text(json.dumps(meta))
    shutil.copytree(record, tmp_path / "runs" / "PPO-e1-s0")
    for name in ("PPO-e1-s0", "PPO-e2-s0"):
        shutil.copytree(record, tmp_path / "fuller" / "runs" / name)
    shutil.copytree(corrupt, tmp_path / "emptymodel")
    (tmp_path / "emptymodel" / "model.pt").write_bytes(b"")
    (tmp_path / "empty").mkdir()
    (tmp_path / "file").write_text("a file")
    return {
        "CORRUPT": corrupt,
        "EMPTYMODEL": tmp_path / "emptymodel",
        "FILE/run": tmp_path / "file" / "run",
        "MISSING": tmp_path / "missing",
        "X": tmp_path / "x",
        "FILE": tmp_path / "file",
        "EMPTY": tmp_path / "empty",
        "TRUNCATED": tmp_path / "truncated",
        "NOSTART": tmp_path / "nostart",
        "RUNS": tmp_path / "runs",
        "RUN": tmp_path / "runs" / "PPO-e1-s0",
        "FULLER": tmp_path / "fuller",
        "NODIR": tmp_path / "nodir",
        "NODIR/e.json": tmp_path / "nodir" / "e.json",
        "NODIR/m.png": tmp_path / "nodir" / "m.png",
        "NODIR/c.md": tmp_path / "nodir" / "c.md",
        "M.xyz": tmp_path / "m.xyz",
        "M.png": tmp_path / "m.png",
    }


def named(message, files):
    """A BAD_INPUTS message with each <NAME> replaced by that file's path."""
    for name, path in files.items():
        message = message.replace(f"<{name}>", str(path))
    return message


def tree(path):
    return sorted((str(p.relative_to(path)), p.stat().st_size) for p in path.rglob("*"))


@pytest.mark.parametrize("args, message", BAD_INPUTS)
def test_bad_input_gives_one_line_error_that_names_the_problem_and_writes_nothing(
    args, message, tmp_path, capsys
):
    files = bad_input_folder(tmp_path)
    before = tree(tmp_path)
    with pytest.raises(SystemExit) as stop:
        script = (
            experiments
            if args and args[0] in ("jobs", "report", "watch", "map", "bench", "compare")
            else ippo
        )
        script.main([str(files.get(a, a)) for a in args])
    err, message = str(stop.value), named(message, files)
    assert (
        err.startswith("python -m experiments" if script is experiments else "ippo.py")
        and "error:" in err
        and "\n" not in err
        and message in err
    ), err
    assert not re.search(r"<[A-Z][A-Za-z/.]*>", message), (
        message
    )  # every <NAME> in it stood for a path
    assert tree(tmp_path) == before  # nothing written, nothing left behind
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize(
    "args, message",
    [
        case
        for case in BAD_INPUTS
        if case[0] in (["train", "--lr", "nan", "--out", "X"], ["eval", "--run", "CORRUPT"])
    ],
)
def test_the_command_line_prints_bad_input_as_one_line_without_a_traceback(args, message, tmp_path):
    files = bad_input_folder(tmp_path)
    p = subprocess.run(
        [PY, str(HERE / "ippo.py")] + [str(files.get(a, a)) for a in args],
        capture_output=True,
        text=True,
    )
    assert p.returncode != 0 and "Traceback" not in p.stderr and p.stdout == "", p.stderr
    assert p.stderr == f"ippo.py: error: {named(message, files)}\n", p.stderr
    assert not (tmp_path / "x").exists()


def test_train_help_lists_every_flag_with_its_default():
    """`train --help` is how a reader finds a flag: every Config field appears with its default (a
    help line with a literal % sign would crash argparse's formatting)."""
    p = subprocess.run(
        [PY, str(HERE / "ippo.py"), "train", "--help"], capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr[-300:]
    options = p.stdout.split("options:", 1)[
        1
    ]  # after the usage block: an entry per flag, "  --flag ..." lines
    entries = {
        e.split()[0].rstrip(","): " ".join(e.split())
        for e in re.split(r"\n(?=  -)", options)
        if e.strip()
    }
    missing = [
        f.name
        for f in dataclasses.fields(ippo.Config)
        if f"[default {f.default!r}" not in entries.get("--" + f.name.replace("_", "-"), "")
    ]
    assert missing == [] and len(entries) >= len(dataclasses.fields(ippo.Config))
    assert any(
        " % " in e for e in entries.values()
    )  # the help line with a % sign is shown as written
    # every number has its range, checked by check_config and stated in its help
    numbers = [
        f.name
        for f in dataclasses.fields(ippo.Config)
        if type(f.default) in (int, float) and not f.metadata["choices"]
    ]
    assert sorted(numbers) == sorted(runs.VALID)
    assert all(
        f"[default {getattr(ippo.Config, n)!r}; {runs.VALID[n]}"
        in entries["--" + n.replace("_", "-")]
        for n in numbers
    )
    assert "[default 0.995; (0, 1]" in entries["--gamma"]


def test_range_rules_by_hand():
    assert [runs.in_range(v, "(0, 1]") for v in (0, 0.5, 1, 1.5, float("nan"))] == [
        False,
        True,
        True,
        False,
        False,
    ]
    assert [runs.in_range(v, "[0, 1)") for v in (0, 1)] == [True, False]
    assert [runs.in_range(v, ">= 1") for v in (0, 1)] == [False, True]
    assert [runs.in_range(v, "> 0") for v in (0, 1e-9)] == [False, True]
    assert [runs.in_range(v, "< 1") for v in (1, 0.99)] == [False, True]
    with pytest.raises(SystemExit, match="--steps must be a finite int, got 100000.0"):
        runs.check_config(ippo.Config(steps=1e5))


def test_asking_for_steps_gets_them_and_train_names_the_budget_that_ends_the_run():
    """`train --steps 500000` alone is not cut at the default 4,100 episodes; with --episodes too,
    whichever ends first, and the text says so."""
    parse = lambda *a: runs.config_from_args(
        runs.build_parser().parse_args(["train", "--out", "x", *a])
    )
    steps_only = parse("--steps", "500000")
    assert (
        steps_only.episodes == ippo.NO_EPISODE_BUDGET
        and runs.budget_text(steps_only) == "budget: 500,000 env steps"
    )
    both = parse("--steps", "500000", "--episodes", "60")
    assert both.episodes == 60
    assert (
        runs.budget_text(both) == "budget: 60 episodes or 500,000 env steps, whichever ends first"
    )
    assert parse().episodes == 4100


@pytest.mark.end_to_end
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_train_says_so_in_one_line_and_leaves_no_partial_folder(sig, tmp_path):
    """Ctrl-C (SIGINT) or SIGTERM midway: exit 130, one line, no hidden .run.partial-* folder; a
    partial folder left by a run killed outright (SIGKILL), whose process is gone, is removed by the
    next run into --out."""
    p = subprocess.Popen(
        [
            PY,
            str(HERE / "ippo.py"),
            "train",
            "--steps",
            "10000000",
            "--no-progress",
            "--out",
            str(tmp_path / "run"),
        ],
        stderr=subprocess.PIPE,
        text=True,  # SIGINT as a terminal's
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # job has it (see below)
    try:
        for _ in range(600):  # until the run is training (its partial folder exists)
            if list(tmp_path.glob(".run.partial-*")) or p.poll() is not None:
                break
            time.sleep(0.1)
        time.sleep(1.0)
        p.send_signal(sig)
        err = p.communicate(timeout=60)[1]
    finally:  # a pytest started in the background of a script ignores SIGINT, and so would the run
        p.kill()  # without preexec_fn: never leave it training
    assert p.returncode == 130 and "Traceback" not in err, err
    assert (
        err.strip().splitlines()[-1] == "ippo.py: interrupted; nothing half-written is left behind"
    )
    assert os.listdir(tmp_path) == []
    (tmp_path / ".run.partial-999999999-abc").mkdir()  # no such process: a killed run's
    (tmp_path / f".run.partial-{os.getpid()}-def").mkdir()  # a live process's: left alone
    ippo.train(
        ippo.Config(
            env=1,
            steps=64,
            rollout=32,
            eval_episodes=1,
            max_steps=20,
            planner_resolution=0,
            progress=False,
        ),
        out=tmp_path / "run",
    )
    assert sorted(os.listdir(tmp_path)) == [f".run.partial-{os.getpid()}-def", "run"]


def test_a_reader_that_stops_early_ends_a_script_quietly(tmp_path):
    """`python -m experiments jobs | head`: output to a pipe whose reader has gone ends the script
    with exit 0 and only its estimate line on stderr (command_line), no BrokenPipeError
    traceback."""
    p = subprocess.Popen(
        [
            PY,
            "-m",
            "experiments",
            "jobs",
            "--profile",
            "quick",
            "--runs",
            str(tmp_path / "r"),
            "--no-measure",
        ],
        cwd=HERE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # the reader stops before the first line (the script needs a second to import torch)
    p.stdout.close()
    err = p.communicate(timeout=120)[1]
    assert (
        p.returncode == 0
        and err.startswith(f"grid quick: {PER_SEED} runs")
        and len(err.splitlines()) == 1
    ), err
