"""Tests of the experiments package and the studies' scripts under results/, each an
executable example with numbers: the grid and its profiles, reproduce.sh's checks and watcher,
the smoke profile end to end, the statistics (bootstrap, permutation, Holm), the report's tables,
the ledgers' verdicts, the general, confirmatory and guided studies, and the sameness of the runs
with the committed grids' commits.
"""

import csv
import dataclasses
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import env
import experiments
import ippo
from env import AmphibiousEnv, make_map
from planner import plan_energy_optimal
from runs import check_config, cpu_signature, kernel_family  # (a test's `runs` is a folder)

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "results" / "study"))

import energy_levers  # noqa: E402  (the study's section 21: levers towards the energy optimum)

PY = sys.executable
PER_SEED = sum(
    len(x.maps) for x in experiments.GRID.values()
)  # the grid's runs per seed (15 for the paper's)


def test_bootstrap_interval_and_permutation_test_by_hand():
    lo, hi = experiments.bootstrap_ci([0.0, 1.0])
    assert lo == 0.0 and hi == 1.0  # resampling two seeds: means 0, 0.5 or 1
    assert np.isnan(experiments.bootstrap_ci([0.7])[0])  # one seed: no interval
    lo, hi = experiments.bootstrap_ci([0.8, 0.9, 1.0, 0.7, 0.6])
    assert 0.6 < lo < 0.8 < hi < 1.0
    # a = (1, 1, 1), b = (0, 0, 0): of the C(6, 3) = 20 splits only the two extreme ones
    # have |mean difference| >= 1, so the exact two-sided p is 2 / 20
    assert experiments.permutation_p([1, 1, 1], [0, 0, 0]) == pytest.approx(0.1)
    assert experiments.permutation_p([0.5, 0.6], [0.5, 0.6]) == 1.0
    # C(16, 8) = 12,870 splits <= 20,000: still exact, and far apart samples give p = 2 / 12,870
    assert experiments.permutation_p(np.arange(8.0), np.arange(8.0) + 100) == pytest.approx(
        2 / 12870
    )
    p = experiments.permutation_p(
        np.arange(10.0), np.arange(10.0) + 100
    )  # 184,756 splits: 20,000 random ones
    assert 1 / 20_001 <= p <= 5 / 20_001 and experiments.smallest_p(10, 10) == pytest.approx(
        1 / 20_001
    )


def test_table_cells_with_and_without_intervals(tmp_path):
    rows = [("PPO", (0.5, 0.25, 0.75), 3), ("optimal", 1.0, None), ("DDPG", None, 2)]
    md = experiments.write_table(tmp_path, "t", ["algorithm", "energy", "seeds"], rows, digits=2)
    assert (
        "| PPO | 0.50 [0.25, 0.75] | 3 |" in md
        and "| optimal | 1.00 | – |" in md
        and "| DDPG | – | 2 |" in md
    )
    with open(tmp_path / "t.csv") as f:
        table = list(csv.reader(f))
    assert table[0] == ["algorithm", "energy", "energy CI low", "energy CI high", "seeds"]
    assert table[1] == ["PPO", "0.5", "0.25", "0.75", "3"] and table[2] == [
        "optimal",
        "1.0",
        "",
        "",
        "",
    ]
    assert table[3] == ["DDPG", "", "", "", "2"]


def test_grid_holds_the_paper_protocol_seed_by_seed():
    jobs = experiments.grid("paper")
    names = [n for n, _ in jobs]
    assert len(jobs) == experiments.PROFILES["paper"]["seeds"] * PER_SEED and len(
        set(names)
    ) == len(names)
    env3 = {kw["variant"] for _, kw in jobs if kw["env"] == 3}
    assert env3 == set(experiments.ABLATION) | {"DDPG", "DDPG_TWIN"}
    ddpg = {
        kw["variant"]: kw["updates_per_step"] for _, kw in jobs if kw["variant"].startswith("DDPG")
    }
    assert ddpg == {
        "DDPG": 1,
        "DDPG_TWIN": 1,
    }  # the study's section 20: its rule's setting, the twin the same
    assert {kw["variant"] for _, kw in jobs if kw["env"] == 1} == set(experiments.COMPARISON)
    assert [kw["seed"] for _, kw in jobs] == sorted(
        kw["seed"] for _, kw in jobs
    )  # whole seeds first
    assert len({kw["steps"] for _, kw in jobs}) == 1  # one budget for all
    assert len(experiments.grid("quick", seeds=3)) == 3 * PER_SEED


def test_a_grid_variants_own_settings_reach_its_runs_only(monkeypatch):
    """GridVariant.settings: the grid trains that variant with them (DDPG's tuned settings),
    the others not."""
    monkeypatch.setitem(
        experiments.GRID,
        "DDPG",
        dataclasses.replace(experiments.GRID["DDPG"], settings=(("tau", 0.001),)),
    )
    jobs = experiments.grid("paper", seeds=1)
    assert {kw["variant"] for _, kw in jobs if kw.get("tau") == 0.001} == {"DDPG"}
    assert sum("tau" in kw for _, kw in jobs) == 3


def test_grid_refuses_a_finished_run_trained_with_other_settings(tmp_path, capsys):
    name, kw = experiments.grid("smoke")[0]
    run = tmp_path / name
    run.mkdir()
    cfg = ippo.asdict(ippo.replace(ippo.Config(), **ippo.VARIANTS[kw["variant"]], **kw))
    (run / "meta.json").write_text("{}")
    del cfg["ent_coef"]  # a run without a field counts as trained with the default
    (run / "config.json").write_text(json.dumps(dict(cfg, progress=True, threads=2)))
    assert (
        len(experiments.job_lines("smoke", None, tmp_path)) == PER_SEED - 1
    )  # the matching run counts as finished
    assert f"1 finished, {PER_SEED - 1} to do" in capsys.readouterr().err
    (run / "config.json").write_text(
        json.dumps(dict(cfg, log_std_init=-0.5))
    )  # e.g. a run trained with another default
    with pytest.raises(SystemExit, match=f"1 finished run.*{name}: log_std_init -0.5, now -1.0"):
        experiments.job_lines("smoke", None, tmp_path)
    (run / "config.json").write_text(json.dumps(dict(cfg, task="paper")))
    with pytest.raises(SystemExit, match=f"{name}: task 'paper', now 'learnable'"):
        experiments.job_lines("smoke", None, tmp_path)
    del cfg[
        "max_steps"
    ]  # a run without a field the grid sets: the default (800), not the grid's 50
    (run / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(SystemExit, match=f"{name}: max_steps 800, now 50"):
        experiments.job_lines("smoke", None, tmp_path)
    for broken in ('{"lr": 0.1', "null"):  # cut off mid-write; not an object
        (run / "config.json").write_text(broken)
        with pytest.raises(SystemExit, match="no readable config.json"):
            experiments.job_lines("smoke", None, tmp_path)


def test_the_grid_trains_each_cells_seeds_together_eight_at_most_and_no_finished_run_again(
    tmp_path,
):
    """The paper grid's 120 runs as 15 commands of 8 seeds (a cell each); with one run finished
    its cell trains the other 7; the confirmatory profile's 16 seeds a cell as two populations;
    the watcher and reproduce.sh's line_runs read each command back as its runs."""
    planned = experiments.grid("paper")
    lines = experiments.job_lines("paper", None, tmp_path, measure=False)
    assert len(lines) == 15 and all(
        "--seeds 100,101,102,103,104,105,106,107 --out" in x and "--seed " not in x for x in lines
    )
    name, kw = next((n, k) for n, k in planned if n == "IPPO-e3-s103")
    (tmp_path / name).mkdir()
    cfg = ippo.asdict(ippo.replace(ippo.Config(), **ippo.VARIANTS[kw["variant"]], **kw))
    (tmp_path / name / "config.json").write_text(json.dumps(cfg))
    (tmp_path / name / "meta.json").write_text("{}")
    lines = experiments.job_lines("paper", None, tmp_path, measure=False)
    ippo_e3 = [x for x in lines if "--variant IPPO " in x and "--env 3 " in x]
    assert len(lines) == 15 and len(ippo_e3) == 1 and "--seeds 100,101,102,104,105" in ippo_e3[0]
    todo = tmp_path / ".todo"
    todo.write_text("\n".join(lines) + "\n")
    runs = [p.name for p, _ in experiments.todo_runs(todo)]
    assert sorted(runs) == sorted(n for n, _ in planned if n != name)
    line_runs = subprocess.run(
        ["bash", "-c", f'{BASH_LINE_RUNS}\nline_runs "$1"', "_", ippo_e3[0]],
        capture_output=True,
        text=True,
    ).stdout.split()
    assert line_runs == [
        str(tmp_path / f"IPPO-e3-s{s}") for s in (100, 101, 102, 104, 105, 106, 107)
    ]
    confirm = experiments.populations(experiments.grid("confirm"))
    assert [len(seeds) for _, _, seeds in confirm] == [8] * 2 * len(experiments.CONFIRM)


BASH_LINE_RUNS = re.search(r"(?ms)^line_runs\(\) \{.*?^\}", (HERE / "reproduce.sh").read_text())[0]


def test_grid_status_counts_finished_and_training_runs_and_the_time_to_go(tmp_path):
    """Two runs of a todo file, a PPO run finished and an IPPO run 100k of 200k env steps into
    training (its curve.csv in the hidden partial folder): the status line counts them, adds up the
    env steps, and with 10 min elapsed says how long the rest takes at that rate, each run weighted
    by its SPEED-estimated time."""
    ppo, ippo_run = tmp_path / "PPO-e1-s0", tmp_path / "IPPO-e1-s0"
    ppo.mkdir()
    (ppo / "meta.json").write_text("{}")
    (tmp_path / ".IPPO-e1-s0.partial-x").mkdir()
    (tmp_path / ".IPPO-e1-s0.partial-x" / "curve.csv").write_text(
        ",".join(ippo.CURVE) + "\n1,90000,0\n2,100000,0\n"
    )
    todo = tmp_path / ".todo"
    todo.write_text(
        "\n".join(
            f"python ippo.py train --variant {v} --steps 200000 --out {d}"
            for v, d in (("PPO", ppo), ("IPPO", ippo_run))
        )
        + "\n"
    )
    runs = experiments.todo_runs(todo)
    assert runs == [
        (ppo, dict(variant="PPO", steps=200_000)),
        (ippo_run, dict(variant="IPPO", steps=200_000)),
    ]
    cost = {v: 200_000 / experiments.SPEED[v] + 5 for v in ("PPO", "IPPO")}
    done = cost["PPO"] + cost["IPPO"] / 2
    to_go = 10 * (cost["PPO"] + cost["IPPO"] - done) / done
    assert experiments.grid_status(runs, 600.0) == (
        f"grid: 1 of 2 runs finished, 1 training; 0.30 of 0.40 M env steps; "
        f"10.0 min elapsed, about {to_go:.0f} min to go"
    )
    assert experiments.env_steps_so_far(tmp_path / "PPO-e2-s0") == 0  # not started: 0 env steps


def test_machine_speed_is_the_median_of_the_runs_finished_here(tmp_path):
    import socket

    for i, (v, sps) in enumerate(
        (v, sps) for v in experiments.SPEED for sps in (1000.0, 3000.0, 2000.0)
    ):
        d = tmp_path / f"{v}-s{i}"
        d.mkdir()
        (d / "meta.json").write_text(
            json.dumps(
                dict(
                    hostname=socket.gethostname(),
                    env_steps=500_000,
                    steps_per_second=sps,
                    command=f"train --variant {v} --out x",
                )
            )
        )
    assert experiments.machine_speed(tmp_path) == {v: 2000.0 for v in experiments.SPEED}


def test_reproduce_checks_its_paths_and_settings_before_any_run(tmp_path):
    """A report folder that is a file, a --jobs that is no number, a runs folder that is a file: one
    line on stderr, before anything trains."""
    (tmp_path / "file").write_text("x")
    env = dict(os.environ, PYTHON=sys.executable)
    for args, message in (
        (
            ["--out", str(tmp_path / "file")],
            f"--out {tmp_path / 'file'} is a file, not a folder for the report",
        ),
        (["--jobs", "two"], "reproduce.sh: --jobs must be a whole number >= 1, got 'two'"),
        (
            ["--runs", str(tmp_path / "file")],
            f"reproduce.sh: --runs {tmp_path / 'file'} is a file, not a folder",
        ),
    ):
        cmd = [
            "bash",
            str(HERE / "reproduce.sh"),
            "--profile",
            "smoke",
            "--runs",
            str(tmp_path / "runs"),
        ] + args
        p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
        assert p.returncode != 0 and message in p.stderr and "Traceback" not in p.stderr, p.stderr[
            -500:
        ]
        assert not list((tmp_path / "runs").glob("*-s0"))  # nothing trained
    p = subprocess.run(
        ["bash", str(HERE / "reproduce.sh"), "--help"], capture_output=True, text=True
    )
    assert (
        p.stdout.rstrip().endswith("or pass another --runs folder.") and "--out results" in p.stdout
    )


LEFTOVERS = (".lock", ".todo", ".finished")


@pytest.mark.end_to_end
def test_reproduce_refusals_leave_no_lock_todo_or_runs_folder(tmp_path):
    """A refusal before the lock (--seeds 0, --seeds abc) or after it (a report folder that is a
    file, found by `python -m experiments jobs`): one line on stderr, exit non-zero, and neither the
    runs folder it would have made (nor its parent, made for it) nor a .lock, .todo or
    .finished is left."""
    (tmp_path / "file").write_text("x")
    env = dict(os.environ, PYTHON=sys.executable)
    for args, message in (
        (["--seeds", "0"], "--seeds must be a whole number >= 1, got '0'"),
        (["--seeds", "abc"], "--seeds must be a whole number >= 1, got 'abc'"),
        (
            ["--out", str(tmp_path / "file")],
            f"--out {tmp_path / 'file'} is a file, not a folder for the report",
        ),
    ):
        cmd = [
            "bash",
            str(HERE / "reproduce.sh"),
            "--profile",
            "smoke",
            "--runs",
            str(tmp_path / "new" / "r"),
        ] + args
        p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
        assert (
            p.returncode != 0
            and len(p.stderr.strip().splitlines()) == 1
            and "Traceback" not in p.stderr
        ), p.stderr
        assert not (tmp_path / "new").exists(), (
            args,
            sorted(str(x.relative_to(tmp_path)) for x in tmp_path.rglob("*")),
        )
        assert message in p.stderr, p.stderr
    # a folder that was there stays, without the script's files
    (tmp_path / "old").mkdir()
    cmd = [
        "bash",
        str(HERE / "reproduce.sh"),
        "--profile",
        "smoke",
        "--runs",
        str(tmp_path / "old"),
        "--out",
        str(tmp_path / "file"),
    ]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert (
        p.returncode != 0
        and f"--out {tmp_path / 'file'} is a file, not a folder for the report" in p.stderr
    ), p.stderr[-500:]
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert (tmp_path / "old").is_dir() and list((tmp_path / "old").iterdir()) == []


@pytest.mark.end_to_end
def test_reproduce_refuses_a_runs_folder_another_one_holds_and_leaves_its_files(tmp_path):
    """The lock keeps two reproduce.sh off one folder: with the lock held (as a first reproduce.sh
    holds it, an flock on RUNS/.lock), a second refuses in one line and leaves the first one's
    .lock, .todo and .finished."""
    import fcntl

    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / ".todo").write_text("the first one's plan\n")
    (runs / ".finished").write_text("3\n")
    with open(runs / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        p = subprocess.run(
            ["bash", str(HERE / "reproduce.sh"), "--profile", "smoke", "--runs", str(runs)],
            env=dict(os.environ, PYTHON=sys.executable),
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert (
        p.returncode == 1
        and p.stderr == f"reproduce.sh: another reproduce.sh is working on {runs}\n"
    ), p.stderr
    assert sorted(x.name for x in runs.iterdir()) == sorted(LEFTOVERS)
    assert (runs / ".todo").read_text() == "the first one's plan\n" and (
        runs / ".finished"
    ).read_text() == "3\n"


@pytest.mark.end_to_end
def test_watch_of_a_missing_or_broken_todo_file_is_one_line(tmp_path):
    for content, message in (
        (None, "no such file"),
        ("not a train command\n", "line 1 is not an `ippo.py train`"),
    ):
        todo = tmp_path / "todo"
        if content is not None:
            todo.write_text(content)
        p = subprocess.run(
            [sys.executable, "-m", "experiments", "watch", "--todo", str(todo)],
            cwd=HERE,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert (
            p.returncode != 0
            and "Traceback" not in p.stderr
            and len(p.stderr.strip().splitlines()) == 1
        ), p.stderr
        assert p.stderr.startswith(f"python -m experiments: error: --todo {todo}: {message}"), (
            p.stderr
        )
        assert p.stdout == ""


@pytest.mark.end_to_end
def test_watch_ends_by_itself_when_its_parent_has_ended(tmp_path):
    """The watcher's second safety, should reproduce.sh be killed without its trap (SIGKILL): it
    wakes every poll seconds and ends once it is no longer its parent's child; with --parent PID
    (what reproduce.sh passes) also when the parent ended while it was still starting."""

    todo = tmp_path / ".todo"
    todo.write_text(
        f"python ippo.py train --variant PPO --steps 1000 --out {tmp_path / 'PPO-e1-s0'}\n"
    )
    t0 = time.time()
    experiments.watch(
        todo, every=60.0, poll=0.1, parent=os.getpid()
    )  # not this process's parent: "gone"
    assert time.time() - t0 < 5
    # by hand: the shell that starts it ends after half a second, while it is still importing torch
    out = tmp_path / "watch.out"
    p = subprocess.run(
        [
            "bash",
            "-c",
            '"$0" -m experiments watch --todo "$1" --parent $$ > "$2" 2>&1 & echo $!; sleep 0.5',
            sys.executable,
            str(todo),
            str(out),
        ],
        cwd=HERE,
        capture_output=True,
        text=True,
        timeout=60,
    )
    pid, t0 = int(p.stdout), time.time()
    while running(pid) and time.time() - t0 < 90:
        time.sleep(0.2)
    alive = running(pid)
    if alive:
        os.kill(pid, 9)
    assert not alive and out.read_text() == "", out.read_text()


def running(pid):
    """Whether process pid runs (a zombie does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def processes_with_sid(sid):
    """The processes whose SID (ps's sid column) is sid, ps itself aside: [(pid, args)]."""
    ps = subprocess.run(["ps", "-eo", "pid=,sid=,args="], capture_output=True, text=True).stdout
    return [
        (int(pid), args)
        for pid, s, args in (line.split(None, 2) for line in ps.splitlines() if line.strip())
        if int(s) == sid
    ]


def interrupt_smoke(runs, timeout=600):
    """Ctrl-C on `reproduce.sh --profile smoke --runs RUNS` once its first run trains (SIGINT to its
    process group, as a terminal sends it); meanwhile a second reproduce.sh on RUNS refuses. The
    script stops every process it started (the watcher, xargs, the train runs) within 30 s, its last
    line says how many runs finished, it exits 130, and it leaves no .lock, .todo, .finished or
    partial folder. Returns the number of runs finished (0 but on a very slow machine), for the
    caller's next, complete run of the profile."""
    import re
    import signal

    runs = Path(runs)
    before = sum(1 for _ in runs.glob("*/meta.json"))
    log = runs.parent / f"{runs.name}.interrupted.out"
    env = dict(os.environ, PYTHON=sys.executable)
    cmd = [
        "bash",
        str(HERE / "reproduce.sh"),
        "--profile",
        "smoke",
        "--runs",
        str(runs),
        "--jobs",
        "2",
    ]
    with (
        open(log, "w") as out
    ):  # SIGINT as a terminal's foreground job has it (a background job of a script ignores it)
        p = subprocess.Popen(
            cmd,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
    try:
        t0 = time.time()
        while (
            not list(runs.glob(".*.partial-*")) and p.poll() is None and time.time() - t0 < timeout
        ):
            time.sleep(0.2)
        assert p.poll() is None and list(runs.glob(".*.partial-*")), log.read_text()[-1500:]
        second = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
        assert second.returncode == 1 and "another reproduce.sh is working on" in second.stderr, (
            second.stderr + "\n-- the first's log:\n" + log.read_text()[-1500:]
        )
        assert all(
            (runs / name).is_file() for name in LEFTOVERS
        )  # the first one's files are still there
        training = lambda: any("ippo.py train" in args for _, args in processes_with_sid(p.pid))
        t1 = (
            time.time()
        )  # a run may just have ended: wait for the next one's process, not on a clock
        while not training() and p.poll() is None and time.time() - t1 < timeout:
            time.sleep(0.05)
        assert training(), log.read_text()[-1500:]
        os.killpg(p.pid, signal.SIGINT)
        rc = p.wait(timeout=30)
        t1 = time.time()
        while (
            processes_with_sid(p.pid) and time.time() - t1 < 5
        ):  # (an orphan's exit is reaped by init)
            time.sleep(0.1)
        left = processes_with_sid(p.pid)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        for pid, _ in processes_with_sid(p.pid):  # whatever a failing reproduce.sh left running
            os.kill(pid, signal.SIGKILL)
    text = log.read_text()
    assert rc == 130 and left == [], (rc, left, text[-1500:])
    last = text.rstrip("\n").splitlines()[-1]
    done = re.fullmatch(
        r"reproduce\.sh: interrupted; (\d+) of (\d+) runs finished, "
        r"the rest resume on the next run",
        last,
    )
    assert done and int(done[2]) == PER_SEED - before and text.count("interrupted") == 1, text[
        -1500:
    ]
    assert int(done[1]) == sum(1 for _ in runs.glob("*/meta.json")) - before
    assert not [x.name for x in runs.iterdir() if x.name in LEFTOVERS or ".partial-" in x.name]
    log.unlink()
    return int(done[1])


@pytest.mark.end_to_end
def test_smoke_profile_end_to_end_writes_every_figure_and_table_and_resumes(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "out"
    cmd = [
        "bash",
        str(HERE / "reproduce.sh"),
        "--profile",
        "smoke",
        "--runs",
        str(runs),
        "--out",
        str(out),
        "--jobs",
        "2",
    ]
    envvars = dict(os.environ, PYTHON=sys.executable)
    done = interrupt_smoke(
        runs
    )  # Ctrl-C once the first run trains; the complete run below resumes after it
    r = subprocess.run(cmd, env=envvars, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-1500:] + r.stderr[-1500:]
    assert f"{done} finished, {PER_SEED - done} to do" in r.stderr
    counts = re.findall(rf"^\[(\d+) of {PER_SEED - done} finished\]", r.stdout, re.M)
    assert sorted(map(int, counts)) == list(
        range(1, PER_SEED - done + 1)
    )  # each count once, even when runs end together
    for name in experiments.FIGURES:
        for ext in ("png", "pdf"):
            assert (out / f"{name}.{ext}").stat().st_size > 5000, name
    tables = {}
    for name in experiments.TABLES:
        assert (out / f"{name}.md").is_file()
        with open(out / f"{name}.csv") as f:
            tables[name] = list(csv.DictReader(f))
    assert len(tables["table3_ablation_variants"]) == len(
        experiments.GRID
    )  # 7: the ablation's 5, DDPG, DDPG_TWIN
    t4 = tables["table4_paths_energy"]
    assert (
        len(t4) == 3 * (len(experiments.COMPARISON) + 2)
        and sum(r["algorithm"] == "optimal planner" for r in t4) == 3
    )
    assert [r["seeds"] for r in t4 if r["algorithm"] == experiments.RULE] == [
        "1"
    ] * 3  # the scripted controller
    opt = [float(r["energy kJ"]) for r in t4 if r["algorithm"] == "optimal planner"]
    assert opt == pytest.approx(
        [3.54, 4.74, 5.32], abs=0.01
    )  # the planner's energies (env.py --bench)
    assert [r["algorithm"] for r in tables["table5_reward_success"]] == (
        experiments.COMPARISON + [experiments.RULE]
    ) * 3
    assert [r["variant"] for r in tables["ablation_env3"]] == experiments.ABLATION
    assert len(tables["runs"]) == PER_SEED and len(tables["unseen_maps"]) == PER_SEED
    assert all(
        bool(r["paper success %"])
        == bool(experiments.GRID[r["algorithm"]].paper_table)  # DDPG_TWIN: none
        for r in tables["table5_reward_success"]
        if r["algorithm"] != experiments.RULE
    )
    readme = (out / "README.md").read_text()
    assert f"{PER_SEED} of {PER_SEED}" in readme and all(
        f"({name}.png)" in readme for name in experiments.FIGURES
    )
    # a run started from the command line records the hashes of both source files and the CPU
    # kernels
    meta = json.loads((runs / "IPPO-e3-s0" / "meta.json").read_text())
    assert meta["source_sha256"] == {
        n: hashlib.sha256((HERE / n).read_bytes()).hexdigest()
        for n in ("ippo.py", "env.py", "planner.py")
    }
    assert meta["cpu_capability"] == kernel_family() and meta["cpu_signature"] == cpu_signature()[0]
    assert (
        meta["cpu"]["torch"] == torch.backends.cpu.get_cpu_capability()
        and meta["cpu"]["flags"] == cpu_signature()[1]["flags"]
    )
    # out/runs: the records without the models, from which the same report can be rebuilt
    recs = sorted((out / "runs").iterdir())
    assert len(recs) == PER_SEED and not list((out / "runs").glob("*/model.pt"))
    for d in recs:
        eps = json.loads((d / "eval.json").read_text())["episodes"]
        assert len(eps) == 5 and sum("path" in e for e in eps) == 1  # the drawn episode's path only
    curves = sorted(d.name for d in recs if (d / "curve.csv").is_file())
    assert curves == sorted(f"{v}-e3-s0" for v in experiments.ABLATION)
    with (
        open(out / "runs" / "IPPO-e3-s0" / "curve.csv") as f,
        open(runs / "IPPO-e3-s0" / "curve.csv") as g,
    ):
        kept, full = list(csv.DictReader(f)), list(csv.DictReader(g))
    assert list(kept[0]) == experiments.CURVE_COLUMNS and kept == [
        {k: r[k] for k in experiments.CURVE_COLUMNS} for r in full
    ]
    experiments.report(out / "runs", tmp_path / "again", profile="smoke")
    experiments.save_records([], out)  # a report of no runs keeps the records
    assert len(list((out / "runs").iterdir())) == PER_SEED
    for name in experiments.TABLES:
        assert (tmp_path / "again" / f"{name}.csv").read_text() == (
            out / f"{name}.csv"
        ).read_text(), name
    # a second run trains only the run killed midway (its hidden partial folder is all that
    # is left of it), from the start; nothing else is trained again, and the retrained run
    # (the same seed) gives byte-identical figures: no creation dates in PNG and PDF
    figures = {p.name: p.read_bytes() for p in out.glob("fig*")}
    shutil.rmtree(runs / "PPO-e1-s0")
    (runs / ".PPO-e1-s0.partial-abc").mkdir()
    (runs / ".PPO-e1-s0.partial-abc" / "curve.csv").write_text("episode\n1\n")
    stamps = {p: p.stat().st_mtime_ns for p in runs.glob("*/meta.json")}
    r = subprocess.run(
        cmd[: cmd.index("--out")] + cmd[cmd.index("--out") + 2 :],
        env=envvars,
        capture_output=True,
        text=True,
        timeout=300,
    )  # this time the report goes to RUNS/report
    assert r.returncode == 0 and f"{PER_SEED - 1} finished, 1 to do" in r.stderr, r.stderr[-1500:]
    assert {p: p.stat().st_mtime_ns for p in runs.glob("*/meta.json")} == {
        **stamps,
        runs / "PPO-e1-s0" / "meta.json": (runs / "PPO-e1-s0" / "meta.json").stat().st_mtime_ns,
    }
    assert not list(runs.glob(".*partial*"))
    assert {p.name: p.read_bytes() for p in (runs / "report").glob("fig*")} == figures
    assert (
        experiments.job_lines("smoke", None, runs) == []
    )  # nothing left: no command, not even an empty line


def test_grid_trains_held_out_seeds_from_the_profiles_first_seed(tmp_path):
    jobs = experiments.grid("paper")
    assert sorted({kw["seed"] for _, kw in jobs}) == list(range(100, 108))
    assert all(name == f"{kw['variant']}-e{kw['env']}-s{kw['seed']}" for name, kw in jobs)
    assert all(
        "first_seed" not in kw and "seeds" not in kw for _, kw in jobs
    )  # Config overrides only
    assert {kw["seed"] for _, kw in experiments.grid("quick", seeds=2)} == {100, 101}
    assert {kw["seed"] for _, kw in experiments.grid("smoke")} == {0}
    lines = experiments.job_lines("quick", None, tmp_path, measure=False)
    assert len(lines) == PER_SEED and all(
        "--seeds 100 " in x and x.endswith("-s{seed}'") for x in lines
    )
    assert (
        experiments.seed_line({101, 100})
        == "100, 101: held out (no setting of the kit was chosen on them)"
    )
    assert experiments.seed_line({3, 100}).startswith(
        "100: held out"
    ) and "; 3: development seeds" in experiments.seed_line({3, 100})


def test_the_manifests_wall_time_counts_a_population_once_and_no_gap_between_sessions():
    """Two populations of two members, 1,000 s apart (a grid stopped and resumed): each member
    records its share (50 s), the population its whole (100 s)."""
    t0 = time.mktime(time.strptime("2026-12-24 10:00:00", "%Y-%m-%d %H:%M:%S"))
    stamp = lambda s: time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t0 + s))
    recs = [
        dict(
            dir=Path(f"PPO-e1-s{seed}"),
            seed=seed,
            cfg=dict(steps=1000),
            meta=dict(
                experiments.records.versions(),
                hostname="h",
                platform="p",
                git_commit="c",
                started=stamp(start),
                wall_time_s=50.0,
                population_wall_time_s=100.0,
            ),
        )
        for seed, start in ((0, 0), (1, 0), (2, 1100), (3, 1100))
    ]
    row = next(
        x
        for x in experiments.records.manifest_lines(recs, "x", None, "r", 1.0, "c")
        if x.startswith("| wall time")
    )
    assert "training 0.06 h in all, 0.33 h from the first start to the last end " in row
    assert "(0.06 h of it with a run going)" in row, row  # 200 s of 1,200
    recs[2]["meta"]["started"] = recs[3]["meta"]["started"] = stamp(60)  # overlapping populations
    row = next(
        x
        for x in experiments.records.manifest_lines(recs, "x", None, "r", 1.0, "c")
        if x.startswith("| wall time")
    )  # 200 s of run time in 160 s, no gap: no brackets
    assert "training 0.06 h in all, 0.04 h from the first start to the last end; this" in row, row
    assert experiments.records.busy_seconds([(0, 10), (5, 20), (30, 40), (31, 32)]) == 30.0
    assert experiments.records.busy_seconds([]) == 0.0


def test_compare_sets_two_grids_side_by_side_and_bolds_each_verdict_that_changed(tmp_path):
    """`compare`: the committed grid beside a copy whose IPPO never succeeds on Env 3 and whose
    PPO on Env 1 was trained for 400,000 env steps: that IPPO cell's success differs (by -100
    points, p at the permutation floor), every other cell by nothing; of the 120 seeds all but
    those 8 and one whose episode's energy was changed in its 7th digit evaluate alike; the
    ledger's IPPO − PPO success row on Env 3 turns to contradicted, the rows that do not read
    IPPO's Env 3 success keep their verdicts, and the PPO cell is named as trained otherwise."""
    committed = HERE / "results" / "runs"
    copy = tmp_path / "runs"
    shutil.copytree(committed, copy, ignore=shutil.ignore_patterns("curve.csv"))
    for run in copy.glob("IPPO-e3-s*"):
        ev = json.loads((run / "eval.json").read_text())
        ev["summary"]["success_rate"] = 0.0
        (run / "eval.json").write_text(json.dumps(ev))
    ev = json.loads((copy / "PPO-e2-s100" / "eval.json").read_text())
    ev["episodes"][3]["energy_J"] *= 1 + 1e-7  # one episode's energy, off in its 7th digit
    (copy / "PPO-e2-s100" / "eval.json").write_text(json.dumps(ev))
    cfg = json.loads((copy / "PPO-e1-s103" / "config.json").read_text())
    (copy / "PPO-e1-s103" / "config.json").write_text(json.dumps(dict(cfg, steps=400_000)))
    args = [
        "compare",
        "--old",
        str(committed),
        "--new",
        str(copy),
        "--names",
        "committed",
        "broken",
    ]
    experiments.main(args + ["--out", str(tmp_path / "c.md")])
    text = (tmp_path / "c.md").read_text()
    assert "| Env 3 | IPPO | 8, 8 | 100.0 | 0.0 | -100.0 [-100.0, -100.0] | 0.000 |" in text
    assert "| Env 3 | PPO | 8, 8 | 100.0 | 100.0 | 0.0 [0.0, 0.0] | 1.000 |" in text
    assert "111 of the 120 seeds both grids trained evaluate alike" in text
    assert "| Env 3 | IPPO | 8 | 0 |" in text and "| Env 2 | PPO | 8 | 7 |" in text
    assert "| Env 1 | PPO | 8 | 8 |" in text  # trained otherwise, but evaluating alike
    assert "1 of 15 cells differ at p < 0.05" in text  # success; energy and return: 0 of 15
    assert text.count("0 of 15 cells differ at p < 0.05") == 2
    assert "15 cells have seeds enough for p < 0.05, about 0.8 of them" in text
    assert "**Trained otherwise**, 1 of the 15 cells both grids have" in text
    assert "- Env 1, PPO: steps 500000 in committed, 400000 or 500000 in broken\n" in text
    rows = {r.split(" | ")[1]: r for r in text.splitlines() if r.startswith("| ") and "Env" in r}
    assert rows["IPPO − PPO, Env 3: success %"].endswith("| **contradicted** |")
    assert "**" not in rows["IPPO − PPO, Env 1: success %"]
    assert "**" not in rows["IPPO − PPO, Env 3: energy, relative %"]
    changed = int(re.search(r"(\d+) of (\d+) verdicts unchanged", text)[2]) - int(
        re.search(r"(\d+) of \d+ verdicts unchanged", text)[1]
    )
    assert changed == text.count("| **")  # each changed verdict bold, and only those
    assert "| committed | 120 | 500,000 | " in text and " | AVX2 | 1: 120 | 7.05 h |" in text
    assert experiments.compare.verdict_head("inconclusive (at the ceiling: no power)") == (
        "inconclusive"
    )


def summary(success_rate, energy_J, ratio=None, **more):
    """A final evaluation's summary as the report reads it; ratio: its success_mean_energy_ratio."""
    return dict(
        success_rate=success_rate,
        success_mean_energy_J=energy_J,
        success_mean_path_length=60.0,
        success_mean_flight_length=20.0,
        success_mean_ground_length=40.0,
        success_mean_energy_ratio=ratio,
        **more,
    )


def test_report_table4_energy_over_each_episodes_own_optimum_and_the_seeds_at_the_goal():
    plan = dict(length=60.0, flight_length=3.0, ground_length=57.0, energy_J=4000.0)
    new = [
        dict(s=summary(0.96, 6000.0, 1.4)),
        dict(s=summary(0.88, 5000.0, 1.2)),
        dict(s=summary(1.0, 9000.0, 1.6)),
        dict(s=summary(0.0, None, None)),
    ]
    assert experiments.energy_ratio(new[0]) == 1.4 and experiments.energy_ratio(new[3]) is None
    assert [experiments.at_goal(r) for r in new] == [True, False, False, False]
    rows = experiments.table4_rows(
        {(1, "IPPO"): new, (1, "DDPG"): new[3:]}, {1: plan}
    )  # DDPG: no success, no ratio
    ippo_row, ddpg_row = (next(r for r in rows if r[1] == v) for v in ("IPPO", "DDPG"))
    assert (
        ippo_row[8][0] == pytest.approx((1.4 + 1.2 + 1.6) / 3)
        and ippo_row[9] == "own start and goal"
    )
    assert ippo_row[2:4] == (4, 3) and ippo_row[10] == 1  # 4 seeds, 3 with a success, 1 at the goal
    assert ddpg_row[9] == "–" and ddpg_row[10] == 0
    assert rows[-1][1] == "optimal planner" and rows[-1][7] == 4.0 and rows[-1][8] == 1.0


def test_report_unseen_map_energy_averages_the_successful_episodes_only():
    u = lambda sr, success_J, all_J: dict(
        summary=dict(n=25, success_rate=sr, success_mean_energy_J=success_J, mean_energy_J=all_J)
    )
    r = dict(unseen=[u(0.8, 10000.0, 30000.0), u(0.2, 20000.0, 50000.0), u(0.0, None, 90000.0)])
    assert experiments.unseen_success_energy(r) == pytest.approx(
        (20 * 10000 + 5 * 20000) / 25
    )  # 12,000 J
    assert experiments.unseen_success(r) == pytest.approx(100 / 3)
    assert experiments.unseen_success_energy(dict(unseen=[u(0.0, None, 9.0)])) is None
    assert (
        experiments.unseen_success(dict(unseen=[])) is None
        and experiments.unseen_success_energy(dict(unseen=[])) is None
    )


def test_holm_adjusts_p_values_step_down_by_hand():
    # sorted: 0.005 x 4 = 0.02; 0.01 x 3 = 0.03; 0.03 x 2 = 0.06; 0.04 x 1 = 0.04, raised to
    # the 0.06 before it
    assert experiments.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert experiments.holm([0.5, 0.6]) == [1.0, 1.0]  # 0.5 x 2 capped at 1; 0.6 raised to it
    p = experiments.holm([float("nan"), 0.02, 0.03])  # no test: not counted in m = 2
    assert math.isnan(p[0]) and p[1:] == pytest.approx([0.04, 0.04])
    assert experiments.smallest_p(5, 5) == pytest.approx(2 / 252) and experiments.smallest_p(
        5, 4
    ) == pytest.approx(1 / 126)


def test_a_variant_joins_the_ledgers_only_when_named_in_LEDGER(monkeypatch):
    """A variant added to GRID joins the grid, Table 3 and the report (ABLATION), but the ledgers'
    rows, and so the number of tests Holm corrects over, stay as they were until
    LEDGER names it too."""
    rows = lambda: [
        (claim, [r[:4] for r in rs])
        for claims in (experiments.ledger_claims(), experiments.general_claims())
        for claim, rs in claims
    ]
    before = rows()
    assert (
        sum(len(rs) for _, rs in before) == 81
    )  # the paper ledger's 67 rows (15 on selected policies, 12 against
    # the scripted controller), the general's 14 (4 against it)
    monkeypatch.setitem(
        ippo.VARIANTS, "PPO_NEW", dict(ippo.VARIANTS["PPO"])
    )  # a stand-in: PPO's flags
    monkeypatch.setitem(experiments.GRID, "PPO_NEW", experiments.GridVariant((3,)))
    for looks_up in (experiments.ledger, experiments.general):  # the modules that read them
        monkeypatch.setattr(looks_up, "ABLATION", experiments.ABLATION + ["PPO_NEW"])
    assert rows() == before
    for looks_up in (experiments.ledger, experiments.general):
        monkeypatch.setattr(looks_up, "LEDGER", experiments.LEDGER + ("PPO_NEW",))
    added = [(claim, r) for claim, rs in rows() for r in rs if "PPO_NEW" in r]
    assert [r for _, r in added] == [
        ("against PPO_NEW", 3, "IPPO", "PPO_NEW")
    ] * 2  # the paper and general ledgers


def test_the_front_readmes_verdict_table_is_the_committed_ledgers(tmp_path):
    """README.md's verdict table is verdict_table() of the committed runs (`python -m experiments
    verdicts` writes it), so it cannot drift from the ledgers; write_verdicts replaces only what
    lies between the marks."""
    table = experiments.verdict_table()
    readme = (HERE / "README.md").read_text()
    assert f"{experiments.VERDICTS[0]}\n{table}\n{experiments.VERDICTS[1]}" in readme
    rows = table.splitlines()[2:]
    assert len(rows) == 20 and rows[1].startswith(
        "| IPPO succeeds more often than DDPG (Table 5) | **reproduced"
    )
    assert rows[14].startswith(
        "| a learned policy beats the scripted controller: same inputs, no training (beyond the "
        "paper) | **inconclusive (at the ceiling: both succeed)** (5 of 16 rows); **the rule does "
        "better** (11 of 16 rows) | energy, relative % (Env 3): IPPO +145 ["
    )
    assert (
        "| **contradicted** (Env 1, Env 3); **inconclusive** (Env 2) | Env 3: wall time s"
        in rows[8]
    )
    assert rows[10].endswith(
        "| **the paper's size ruled out (the kit's level lower)** | Env 3: success % 0 [0, 0] "
        "(paper 66) |"
    )  # one number a claim: Env 3's last policies
    guided = "| [the guided comparison](results/guided/README.md) (from the scripted controller): "
    assert [r[: len(guided) + 3] for r in rows[-2:]] == [guided + "G1:", guided + "G2:"]
    assert all(len(r) < 330 for r in rows)  # short lines: every number stays in the report
    page = tmp_path / "README.md"
    page.write_text(f"before\n{experiments.VERDICTS[0]}\nold\n{experiments.VERDICTS[1]}\nafter\n")
    experiments.write_verdicts(page, "| a | b |")
    assert (
        page.read_text()
        == f"before\n{experiments.VERDICTS[0]}\n| a | b |\n{experiments.VERDICTS[1]}\nafter\n"
    )
    page.write_text("no marks\n")
    with pytest.raises(SystemExit, match="has no verdict table's marks"):
        experiments.write_verdicts(page, "| a | b |")


def test_ledger_bootstrap_interval_of_a_difference_by_hand():
    # a's resampled mean is 0, 0.5 or 1 (1/4, 1/2, 1/4), b's always 10: the difference's
    # 2.5 and 97.5 percentiles
    assert experiments.bootstrap_diff_ci([0.0, 1.0], [10.0, 10.0, 10.0]) == (-10.0, -9.0)
    # both sides resampled on their own: a difference of -1 or +1 has probability 1/16 each,
    # above 2.5 %
    assert experiments.bootstrap_diff_ci([0.0, 1.0], [0.0, 1.0]) == (-1.0, 1.0)
    assert all(
        math.isnan(v) for v in experiments.bootstrap_diff_ci([1.0], [0.0, 1.0])
    )  # one seed: no interval


def speed_record(success, first90=None, budget=500_000, wall=250.0, **s):
    """A run record with evaluations every 100k env steps: 0 % until first90, 95 % from there on."""
    x = np.arange(0, budget + 1, 100_000, dtype=float)
    y = np.where(x >= (first90 if first90 is not None else np.inf), 0.95, 0.0)
    return dict(
        s=dict(summary(success, s.pop("energy_J", None)), **s),
        evals=dict(env_steps=x, success_rate=y),
        meta=dict(env_steps=budget, wall_time_s=wall),
        unseen=[],
    )


def test_learning_speed_first_evaluation_at_90_area_and_falling_back_by_hand():
    r = dict(
        evals=dict(
            env_steps=np.array([0.0, 1e5, 2e5, 3e5, 4e5]),
            success_rate=np.array([0, 0.5, 0.9, 0.8, 1.0]),
        ),
        meta=dict(env_steps=400_000, wall_time_s=200.0),
    )
    ls = experiments.learning_speed(r)
    assert (
        ls["steps"] == 200_000
        and ls["reached"]
        and ls["seconds"] == pytest.approx(100.0)
        and ls["fell_back"]
    )
    # trapezoids of 100k steps: 0.25 + 0.70 + 0.85 + 0.90 = 2.70, times 100k, over the 400k budget
    assert ls["auc"] == pytest.approx(0.675)
    never = dict(
        evals=dict(env_steps=np.array([0.0, 1e5, 2e5]), success_rate=np.array([0, 0.5, 0.88])),
        meta=dict(env_steps=250_000, wall_time_s=80.0),
    )  # the last evaluation before the budget's end
    # never at 90 %: counted at the budget, 250k; (0.25 + 0.69) x 100k over 250k
    assert experiments.learning_speed(never) == dict(
        steps=250_000,
        reached=False,
        seconds=80.0,
        auc=pytest.approx(0.376),
        fell_back=False,
        measured_wall=False,
    )
    measured = dict(
        r, meta=dict(r["meta"], eval_wall_time_s=[0.0, 30.0, 70.0, 120.0, 200.0])
    )  # newer records
    assert (
        experiments.learning_speed(measured)["seconds"] == 70.0
        and experiments.learning_speed(measured)["measured_wall"]
    )
    ls = experiments.learning_speed(
        dict(never, meta=dict(never["meta"], eval_wall_time_s=[0.0, 30.0, 70.0]))
    )
    assert ls["seconds"] == 80.0 and ls["measured_wall"]  # never at 90 %: the whole run's wall time
    assert experiments.learning_speed(dict(evals=None)) is None
    (row,) = experiments.learning_speed_rows({(3, "PPO"): [r, never]})
    assert (
        row[:3] == (3, "PPO", 2)
        and row[3][0] == pytest.approx(0.225)
        and row[4][0] == pytest.approx(90.0)
    )
    assert row[5] == 1 and row[6][0] == pytest.approx((0.675 + 0.376) / 2) and row[7] == "1 of 1"


def test_the_ledger_against_the_scripted_controller_decides_by_the_seeds_interval_with_no_test():
    """Against the scripted controller (one value, no seeds): the effect is the seed mean minus its
    value (energy: relative), the interval the seed means' bootstrap interval shifted the same way;
    no p, no Holm; the rule does better where the interval lies wholly on the other side
    than the claim's."""
    rule = experiments.RULE
    by = {
        (1, "IPPO"): [
            speed_record(x, energy_J=e)
            for x, e in ((0.90, 8000), (0.92, 8400), (0.94, 7600), (0.96, 8000))
        ],
        (1, "PPO"): [speed_record(1.0, energy_J=e) for e in (3000, 3200, 2800, 3000)],
        (1, rule): [speed_record(1.0, energy_J=4000)],
    }
    rows = {r["comparison"]: r for r in experiments.ledger_rows(by)}
    success, energy = (
        rows[f"IPPO − {rule}, Env 1: success %"],
        rows[f"IPPO − {rule}, Env 1: energy, relative %"],
    )
    assert (
        success["effect"][0] == pytest.approx(93.0 - 100.0)
        and success["effect"][2] < 0
        and math.isnan(success["p"])
    )
    assert success["verdict"] == "the rule does better" and math.isnan(success["holm_p"])
    assert (
        energy["effect"][0] == pytest.approx(100.0) and energy["verdict"] == "the rule does better"
    )  # twice the energy
    ppo_energy = rows[f"PPO − {rule}, Env 1: energy, relative %"]
    assert (
        ppo_energy["effect"][0] == pytest.approx(-25.0) and ppo_energy["effect"][2] < 0
    )  # 3,000 against 4,000 J
    assert ppo_energy["verdict"] == "reproduced"
    assert (
        rows[f"PPO − {rule}, Env 1: success %"]["verdict"]
        == "inconclusive (at the ceiling: both succeed)"
    )
    no_rule = {k: v for k, v in by.items() if k[1] != rule}
    assert experiments.ledger_floor(experiments.ledger_rows(by)) == experiments.ledger_floor(
        experiments.ledger_rows(no_rule)
    )


def test_ledger_verdicts_holm_ceiling_direction_and_the_papers_own_values():
    """IPPO against PPO on Env 1 with six tests (success at the ceiling, energy, flight, smoothness,
    env steps and wall time to 90 %), DDPG on Env 2 and 3 (the paper's levels 70.5 and 66.0 % only):
    four tests at the smallest exact p, 2/252, get the Holm p 6 x 2/252 = 0.048 (the four smallest
    tie, each raised to the first). The four verdicts: reproduced (energy, 43.5 % less where the
    paper has 53.4 %: smaller than the paper's), contradicted (IPPO flies 45 % more), the paper's
    size ruled out (+9 points outside [-2.4, 0] at the ceiling; DDPG's 0 % against 70.5 %),
    inconclusive (smoothness)."""
    ippo_runs = [
        speed_record(
            1.0 - 0.04 * (i == 4),
            100_000,
            energy_J=e,
            success_mean_flight_length=30.0 + i,
            mean_smoothness=sm,
        )
        for i, (e, sm) in enumerate(
            zip((5000, 5100, 5200, 5300, 5400), (0.1, 0.3, 0.2, 0.4, 0.5), strict=True)
        )
    ]
    ppo_runs = [
        speed_record(1.0, f, energy_J=e, success_mean_flight_length=20.0 + i, mean_smoothness=sm)
        for i, (f, e, sm) in enumerate(
            zip(
                (200_000,) * 4 + (None,),
                (9000, 9100, 9200, 9300, 9400),
                (0.2, 0.4, 0.3, 0.5, 0.1),
                strict=True,
            )
        )
    ]
    by = {
        (1, "IPPO"): ippo_runs,
        (1, "PPO"): ppo_runs,
        (2, "DDPG"): [speed_record(0.0) for _ in range(3)],
        (3, "DDPG"): [speed_record(x) for x in (0.60, 0.64, 0.68, 0.72)],
    }
    rows = {r["comparison"]: r for r in experiments.ledger_rows(by)}
    energy, flight = (
        rows["IPPO − PPO, Env 1: energy, relative %"],
        rows["IPPO − PPO, Env 1: flight, relative %"],
    )
    speed = rows["IPPO − PPO, Env 1: M env steps to the first evaluation ≥ 90 %"]
    wall = rows["IPPO − PPO, Env 1: wall time s to the first evaluation ≥ 90 %"]
    assert (
        energy["effect"][0] == pytest.approx(100 * (5.2 / 9.2 - 1))
        and -46 < energy["effect"][1] < energy["effect"][2] < -41
    )
    assert energy["paper"] == pytest.approx(
        100 * (9.204 / 19.769 - 1), abs=1e-3
    )  # Table 4: 9.204 against 19.769 kJ
    assert energy["p"] == pytest.approx(2 / 252) and energy["holm_p"] == pytest.approx(6 * 2 / 252)
    assert (
        energy["verdict"] == "reproduced (smaller than the paper's)"
    )  # IPPO lower, as the paper says
    assert (
        flight["effect"][0] == pytest.approx(100 * (32 / 22 - 1))
        and flight["verdict"] == "contradicted"
    )
    assert speed["effect"][0] == pytest.approx(0.1 - 0.26) and speed["verdict"] == "reproduced"
    assert (
        wall["effect"][0] == pytest.approx(50 - 130) and wall["verdict"] == "reproduced"
    )  # 250 s x steps / 500k
    assert (
        speed["note"]
        == wall["note"]
        == "PPO: 1 of 5 seeds never reach 90 % (counted at the budget)"
    )
    smooth = rows["IPPO − PPO, Env 1: mean ‖a_t − a_t−1‖²"]
    assert smooth["p"] == 1.0 and smooth["verdict"] == "inconclusive" and smooth["paper"] is None
    success = rows["IPPO − PPO, Env 1: success %"]
    assert success["paper"] == pytest.approx(93.0 - 84.0) and success["effect"][
        1:
    ] == pytest.approx((-2.4, 0.0))
    assert (
        success["verdict"] == "the paper's size ruled out (at the ceiling)"
        and success["holm_p"] == 1.0
    )
    assert rows["IPPO − PPO, Env 2: success %"]["verdict"] == "inconclusive (no runs)"
    env2, env3 = (
        rows["DDPG − the paper (70.5), Env 2: success %"],
        rows["DDPG − the paper (66.0), Env 3: success %"],
    )
    assert env2["effect"] == (-70.5, -70.5, -70.5) and math.isnan(env2["p"])
    assert env2["verdict"] == "the paper's size ruled out (the kit's level lower)"
    assert (
        env3["effect"][0] == pytest.approx(0.0)
        and env3["verdict"] == "reproduced (the interval holds the paper's value)"
    )
    assert (
        rows["IPPO − the paper (93.0), Env 1: success %"]["verdict"]
        == "the paper's size ruled out (the kit's level higher)"
    )
    assert experiments.ledger_floor(list(rows.values())) == (
        pytest.approx(6 * 2 / 252),
        5,
    )  # 6 x 2/70 > 0.05
    one_side_high = experiments.ledger_rows(
        {
            (3, "IPPO"): [speed_record(1.0)] * 5,
            (3, "PPO_GRU"): [speed_record(x) for x in (1.0, 1.0, 0.9, 0.8, 1.0)],
        }
    )
    assert [r["verdict"] for r in one_side_high if r["p"] == r["p"]] == [
        "inconclusive"
    ]  # 100 against 94 %: no ceiling
    summary = dict((c, (v, x)) for c, v, x in experiments.ledger_summary(list(rows.values())))
    verdicts, numbers = summary["IPPO needs less energy than PPO (Table 4, successful episodes)"]
    assert (
        verdicts == "**reproduced (smaller than the paper's)** (Env 1); **inconclusive (no runs)** "
        "(Env 2, Env 3)"
    )
    assert numbers.startswith("energy, relative %: Env 1: -43.5 [")
    assert numbers.endswith("(paper -53.4), Holm p 0.048; Env 2: no runs; Env 3: no runs")
    verdicts, numbers = summary["DDPG succeeds in 82.6/70.5/66.0 % (Table 5)"]
    assert (
        numbers
        == "success %: Env 1: no runs; Env 2: 0 [0, 0] (paper 70.5); Env 3: 66 [62, 70] (paper 66)"
    )


def test_ledger_levels_hold_the_selected_policies_beside_the_last():
    """DDPG's Table 5 level on Env 1 with four seeds whose last policies never succeed and whose
    selected ones succeed 80-86 %: the last policy's 82.6 % is ruled out, the selected policy's mean
    83 % reproduces it. On Env 2 no run has a selected policy
    (a grid trained without --select-seed): that row shows nowhere in the summary."""
    best = lambda x: dict(speed_record(0.0), best=dict(summary=dict(success_rate=x)))
    by = {
        (1, "DDPG"): [best(x) for x in (0.80, 0.82, 0.84, 0.86)],
        (2, "DDPG"): [dict(speed_record(0.0), best=None)] * 3,
    }
    rows = {r["comparison"]: r for r in experiments.ledger_rows(by)}
    chosen = rows["DDPG − the paper (82.6), Env 1: success %, the selected policy"]
    assert (
        chosen["effect"][0] == pytest.approx(83.0 - 82.6) and chosen["where"] == "Env 1, selected"
    )
    assert chosen["verdict"] == "reproduced (the interval holds the paper's value)" and math.isnan(
        chosen["p"]
    )
    assert (
        rows["DDPG − the paper (82.6), Env 1: success %"]["verdict"]
        == "the paper's size ruled out (the kit's level lower)"
    )
    assert (
        rows["DDPG − the paper (70.5), Env 2: success %, the selected policy"]["verdict"]
        == "inconclusive (no runs)"
    )
    summary = dict((c, (v, x)) for c, v, x in experiments.ledger_summary(list(rows.values())))
    verdicts, numbers = summary["DDPG succeeds in 82.6/70.5/66.0 % (Table 5)"]
    assert verdicts == (
        "**the paper's size ruled out (the kit's level lower)** (Env 1, Env 2); **inconclusive "
        "(no runs)** (Env 3); **reproduced (the interval holds the paper's value)** "
        "(selected: Env 1)"
    )
    lo, hi = chosen["effect"][1:]
    assert 80 <= lo + 82.6 < 83 < hi + 82.6 <= 86
    assert numbers == (
        f"success % (the last policy; the selected): Env 1: 0 [0, 0]; 83 [{lo + 82.6:.3g}, "
        f"{hi + 82.6:.3g}] (paper 82.6); Env 2: 0 [0, 0] (paper 70.5); Env 3: no runs"
    )
    one = experiments.ledger_summary(experiments.ledger_rows({(3, "DDPG"): [best(0.7)]}))[
        -3
    ]  # one seed: no interval
    assert (
        one[2]
        == "success % (the last policy; the selected): Env 1: no runs; Env 2: no runs; Env 3: 0 "
        "[–, –]; 70 [–, –] (paper 66)"
    )


def test_table_5s_comparisons_test_the_selected_policies_beside_the_last():
    """IPPO against DDPG on Env 1, five seeds a side: the last policies 100 % against 0 %, the
    selected 100 % against 60-64 %. Each pair is its own test (complete separation, p = 2/252 each;
    Holm over the 2 tests with a value: the flight, energy and smoothness rows have none), so both
    are reproduced, the selected one by +38 points against the paper's +10.4: larger than the
    paper's. The summary shows the selected effect after the last one's."""
    run = lambda last, chosen: dict(
        speed_record(last), best=dict(summary=dict(success_rate=chosen))
    )
    by = {
        (1, "IPPO"): [run(1.0, 1.0)] * 5,
        (1, "DDPG"): [run(0.0, 0.60 + 0.01 * i) for i in range(5)],
    }
    rows = [
        r
        for r in experiments.ledger_rows(by)
        if r["claim"] == "IPPO succeeds more often than DDPG (Table 5)"
    ]
    last, chosen = (r for r in rows if r["effect"])
    assert (last["where"], chosen["where"]) == ("Env 1", "Env 1, selected")
    assert chosen["comparison"] == "IPPO − DDPG, Env 1: success %, the selected policy"
    assert chosen["effect"][0] == pytest.approx(100 - 62) and chosen["p"] == pytest.approx(2 / 252)
    assert chosen["test"] != last["test"] and chosen["holm_p"] == pytest.approx(2 * 2 / 252)
    assert chosen["verdict"] == last["verdict"] == "reproduced (larger than the paper's)"
    ((_, verdicts, numbers),) = [x for x in experiments.ledger_summary(rows)]
    lo, hi = chosen["effect"][1:]
    assert numbers.startswith(
        "success % (the last policy; the selected): Env 1: +100 [+100, +100] (paper +10.4), "
        f"Holm p 0.016; +38 [{lo:+.3g}, {hi:+.3g}], Holm p 0.016; Env 2: no runs"
    )
    assert verdicts.startswith("**reproduced (larger than the paper's)** (Env 1; selected: Env 1)")


def test_a_test_two_claims_share_counts_once_in_holm():
    """IPPO against PPO on Env 3's success is a row of Table 5's claim and of the ablation's: one
    test, one Holm p. With it, flight, env steps and wall time to 90 % (the same values on both
    sides: p = 1), Holm corrects over 4 tests, not 5: five seeds a side in complete separation,
    p = 2/252, Holm p 4 x 2/252; +40 points, larger than the paper's +14.9."""
    rows = experiments.ledger_rows(
        {
            (3, "IPPO"): [speed_record(0.9 + 0.01 * i) for i in range(5)],
            (3, "PPO"): [speed_record(0.5 + 0.01 * i) for i in range(5)],
        }
    )
    shared = [r for r in rows if r["comparison"] == "IPPO − PPO, Env 3: success %"]
    assert [r["where"] for r in shared] == ["Env 3", "against PPO"] and len(
        experiments.unique_tests(rows)
    ) == 4
    assert [r["holm_p"] for r in shared] == [pytest.approx(4 * 2 / 252)] * 2
    assert shared[0]["verdict"] == "reproduced (larger than the paper's)"
    assert [r["paper"] for r in shared] == [
        pytest.approx(85.7 - 70.8),
        85 - 70,
    ]  # Table 5; Fig. 13's curves


def test_ledger_verdicts_follow_the_holm_p_not_the_raw_p():
    """Four seeds a side, IPPO's energy below every PPO seed's: the exact p is 2/70 = 0.029 < 0.05,
    but Holm over the ledger's tests lifts it above 0.05, so the verdict is not reproduced (the
    paper's 53 % is outside the interval, so the paper's size is ruled out)."""
    ippo_runs = [
        speed_record(1.0, 100_000, energy_J=5000 + 100 * i, mean_smoothness=0.1 * i)
        for i in range(4)
    ]
    ppo_runs = [
        speed_record(1.0, 200_000, energy_J=9000 + 100 * i, mean_smoothness=0.1 * i)
        for i in range(4)
    ]
    rows = {
        r["comparison"]: r
        for r in experiments.ledger_rows({(1, "IPPO"): ippo_runs, (1, "PPO"): ppo_runs})
    }
    energy = rows["IPPO − PPO, Env 1: energy, relative %"]
    assert energy["p"] == pytest.approx(2 / 70) and energy["holm_p"] >= 0.05
    assert energy["verdict"] == "the paper's size ruled out"


def test_ledger_power_note_says_when_no_row_can_pass_holm():
    rows = [dict(p=2 / 252, seeds="5, 5", holm_p=28 * 2 / 252)] * 28 + [
        dict(p=float("nan"), seeds="5", holm_p=float("nan"))
    ]
    note = experiments.ledger_power_note(
        rows
    )  # 28 x 2/252 = 0.222; 7 a side: 28 x 2/3432 = 0.016 < 0.05, 6: 0.061
    assert (
        "corrects 28 tests" in note
        and "cannot" not in note
        and "no Holm p can fall below 0.222" in note
    )
    assert note.endswith("that takes at least 7 seeds a side.")
    assert "No row can be" not in experiments.ledger_power_note(
        rows[:5]
    )  # 5 x 2/252 = 0.040 < 0.05


def test_report_figures_read_the_exploring_share_from_the_runs_and_hold_every_path():
    assert (
        experiments.explore_share({"task": "learnable", "env_kwargs": ""})
        == env.TASKS["learnable"]["explore_starts"]
    )
    assert (
        experiments.explore_share({"task": "learnable", "env_kwargs": '{"explore_starts": 0.25}'})
        == 0.25
    )
    assert experiments.explore_share({"task": "paper", "env_kwargs": ""}) == 0.0
    path = lambda *z: [[1.0, 1.0, h] for h in z]
    assert experiments.path_ztop([path(0, 3.2)]) == 10.0  # at least the 10 m the paths mostly use
    assert (
        experiments.path_ztop([path(0, 3.2), path(0, 12.3, 0)]) == 15.0
    )  # the highest point of any path, rounded up
    assert experiments.path_ztop([path(20.0)]) == 20.0 and experiments.path_ztop([]) == 10.0


def test_report_keeps_the_first_seeds_policy_of_every_variant_on_each_map(tmp_path):
    recs = []
    for variant, env_id, seed, model in (
        ("PPO", 1, 101, True),
        ("PPO", 1, 100, True),
        ("DDPG", 3, 100, True),
        ("IPPO", 1, 100, False),
    ):  # IPPO's run without its model: nothing to keep
        d = tmp_path / "grid" / f"{variant}-e{env_id}-s{seed}"
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps(dict(variant=variant, env=env_id, seed=seed)))
        (d / "meta.json").write_text("{}")
        if model:
            (d / "model.pt").write_text(f"model of seed {seed}")
        recs.append(
            dict(
                dir=d,
                env=env_id,
                variant=variant,
                seed=seed,
                eval=dict(summary={}, episodes=[dict(success=1, path=[[5.0, 5.0, 0.0]])]),
            )
        )
    out = tmp_path / "report"
    out.mkdir()
    experiments.save_records(recs, out, policies=True)
    assert sorted(p.name for p in (out / "policies").iterdir()) == ["DDPG-env3", "PPO-env1"]
    assert (
        out / "policies" / "PPO-env1" / "model.pt"
    ).read_text() == "model of seed 100"  # the lowest seed
    assert not list((out / "runs").glob("*/model.pt")) and len(list((out / "runs").iterdir())) == 4
    line = experiments.policies_line(out)
    assert (
        line.startswith("the runs of seed 100 (the grid's first)")
        and "(DDPG-env3, PPO-env1)" in line
    )
    assert line.endswith(f"`python ippo.py eval --run {out}/policies/DDPG-env3` re-evaluates one")
    experiments.save_records(recs[:1], out, policies=True)  # again: the folder is replaced whole
    assert (out / "policies" / "PPO-env1" / "model.pt").read_text() == "model of seed 101"
    assert experiments.policies_line(tmp_path) == "no run with its model"


def test_general_grid_trains_each_cell_on_its_maps_seed_by_seed_and_tests_on_test_maps():
    """The general profile: IPPO and PPO on 1-64 training maps with half the seeds, the five
    ablation variants on fresh maps with all, IPPO and PPO on Env 1 and 2's classes with half;
    every run evaluated on the first 100 test maps."""
    g = experiments.grid("general", 4)
    kw = dict(g)
    assert (
        len(g) == 8 * 2 + 5 * 4 + 4 * 2
        and kw["IPPO-e3-m16-s101"]["maps"] == "16"
        and "IPPO-e3-m16-s102" not in kw
    )
    assert all(
        (k["heldout"], k["heldout_maps"], k["planner_resolution"]) == ("test", 100, 0.0)
        for k in kw.values()
    )
    for v in ("IPPO", "PPO"):
        assert sorted(
            k["env"]
            for k in kw.values()
            if (k["variant"], k["maps"], k["seed"]) == (v, "fresh", 100)
        ) == [1, 2, 3]
    assert sorted(
        {k["variant"] for k in kw.values() if k["maps"] == "fresh" and k["seed"] == 103}
    ) == sorted(experiments.ABLATION)
    seeds = [k["seed"] for _, k in g]
    assert seeds == sorted(seeds)  # seed by seed
    check_config(ippo.Config(**{k: v for k, v in kw["PPO-e3-m64-s100"].items()}))


# A study's run in miniature: 128 env steps of PPO on Env 3, evaluated on 2 test maps.
TINY_STUDY = dict(
    variant="PPO",
    env=3,
    steps=128,
    rollout=32,
    max_steps=10,
    eval_episodes=2,
    heldout_maps=2,
    heldout="test",
    planner_resolution=0.0,
    progress=False,
)


def test_the_benchs_update_clock_times_the_updates_alone_and_puts_them_back():
    """bench's update share: nothing before a run's first update, some but not all of the run's
    process time after two (PPO) or after DDPG's first six; the trainer's own functions back
    once the clock is closed."""
    ppo, ddpg = ippo.PPOAgent.update, ippo.ddpg_update
    small = dict(TINY_STUDY, heldout_maps=0, heldout="validation")
    for cfg in (
        ippo.Config(**dict(small, steps=256)),  # half a rollout of 16 x 32: no update
        ippo.Config(**dict(small, steps=1024)),  # two rollouts, two updates
        ippo.Config(
            **dict(small, **ippo.VARIANTS["DDPG"], variant="DDPG", steps=64, learning_starts=16)
        ),
    ):
        with experiments.jobs.update_clock() as spent:
            t = time.process_time()
            ippo.train(cfg, evaluation=False)
            whole = time.process_time() - t
        assert (spent[0] == 0.0) if cfg.steps == 256 else (0.0 < spent[0] < whole), (cfg, spent)
    assert ippo.PPOAgent.update is ppo and ippo.ddpg_update is ddpg


def test_general_report_rates_each_episode_against_its_own_optimum_once_planned(tmp_path):
    """report --profile general: each test episode's optimum planned once (heldout_optima.csv),
    the energy ratio over the successful episodes, the records without paths, and the
    generalist's first-seed policy kept whole; a rebuild from the records gives the same tables."""
    cfg = ippo.Config(**TINY_STUDY, maps="fresh", seed=100, eval_every=64)
    ippo.train(cfg, out=tmp_path / "runs" / "PPO-e3-mfresh-s100")
    ippo.train(dataclasses.replace(cfg, seed=101), out=tmp_path / "runs" / "PPO-e3-mfresh-s101")
    fake = (
        tmp_path / "runs" / "IPPO-e3-mfresh-s100"
    )  # PPO's record as IPPO's, one episode a success at twice its optimum
    shutil.copytree(tmp_path / "runs" / "PPO-e3-mfresh-s100", fake)
    conf = json.loads((fake / "config.json").read_text())
    (fake / "config.json").write_text(
        json.dumps(dict(conf, variant="IPPO", gru=True, ou=True, attn=True))
    )
    held = json.loads((fake / "heldout.json").read_text())
    e = held["episodes"][1]
    optimum = plan_energy_optimal(
        make_map(3, seed=env.MAP_SEEDS["test"][0] + 1), 0.5, e["path"][0], e["goal"]
    )["energy_J"]
    e.update(success=True, energy_J=2 * optimum)
    held["summary"]["success_rate"] = 0.5
    (fake / "heldout.json").write_text(json.dumps(held))
    out = tmp_path / "report"
    experiments.main(
        ["report", "--profile", "general", "--runs", str(tmp_path / "runs"), "--out", str(out)]
    )
    optima = list(csv.DictReader(open(out / "heldout_optima.csv")))
    assert len(optima) == 2 and float(optima[1]["optimum J at 0.5 m"]) == pytest.approx(
        optimum
    )  # 3 runs, 2 episodes
    rows = {
        r["variant (fresh maps, Env 3's class)"]: r
        for r in csv.DictReader(open(out / "general_ablation.csv"))
    }
    assert (
        float(rows["IPPO"]["energy / optimum (successes)"]) == pytest.approx(2.0)
        and rows["PPO"]["seeds"] == "2"
    )
    assert float(rows["IPPO"]["success % on test maps"]) == 50.0
    kept = json.loads((out / "runs" / "IPPO-e3-mfresh-s100" / "heldout.json").read_text())[
        "episodes"
    ][1]
    assert "path" not in kept and kept["start"] == e["path"][0]
    assert sorted(p.name for p in (out / "policies").iterdir()) == [
        "IPPO-fresh-env3",
        "PPO-fresh-env3",
    ]
    assert (out / "policies" / "PPO-fresh-env3" / "model.pt").is_file()
    again = tmp_path / "again"
    experiments.main(
        ["report", "--profile", "general", "--runs", str(out / "runs"), "--out", str(again)]
    )
    for name in ("general_ablation", "general_memorisation", "general_ledger", "heldout_optima"):
        assert (again / f"{name}.csv").read_text() == (out / f"{name}.csv").read_text()


@pytest.mark.parametrize("into_the_wall", [False, True])
def test_the_cost_to_go_potential_pays_gamma_phi_next_less_phi_and_reads_the_planners_energy(
    into_the_wall,
):
    """energy_levers' potential on two training maps of Env 3's class, gamma 0.9: every step the
    shaped reward exceeds the env's by gamma Phi(s') - Phi(s), Phi = -10 C* in kJ (C* at a start is
    the planner's energy from it to the goal), Phi(s') read on the map the step was on and 0 for a
    terminal state, and Phi(s) after a reset on the new episode's map. Random actions end in
    truncation; driving from an exploring start into the first wall ends in a collision, a
    terminal state."""
    kw = dict(
        env_id=3,
        num_envs=2,
        seed=3,
        maps=2,
        gamma=0.9,
        max_steps=6,
        explore_starts=float(into_the_wall),
        explore_air=0.0,
    )
    raw, shaped = AmphibiousEnv(**kw), energy_levers.LeverEnv(AmphibiousEnv(**kw), "potential", 0.9)
    (_, info), _ = raw.reset(seed=3), shaped.reset(seed=3)
    for i in range(2):
        m = raw.pool[raw.which[i]]
        want = (
            plan_energy_optimal(m, 0.5, np.round(info["position"][i] / 0.5) * 0.5, m.goal)[
                "energy_J"
            ]
            / 1000
        )
        assert shaped.phi_now[i] == pytest.approx(-10 * want, rel=1e-5)
    fields = shaped.fields  # C* in kJ per training map, checked against the planner above
    field = lambda pos, which: np.array(
        [
            -10
            * fields[w][
                tuple(np.clip(np.rint(p / 0.5).astype(int), 0, np.array(fields[w].shape) - 1))
            ]
            for p, w in zip(pos, which, strict=True)
        ]
    )
    phi, rng, ends = field(info["position"], raw.which), np.random.default_rng(0), []
    for _ in range(13):  # two episodes each, and the start of a third
        toward = np.zeros((2, 3))  # along the first wall's axis, towards the goal
        for i in range(2):
            m = raw.pool[raw.which[i]]
            toward[i, m.wall_axis[0]] = m.wall_sign[0]
        a = toward if into_the_wall else rng.uniform(-1, 1, (2, 3))
        which = raw.which.copy()
        _, r0, term, _, info = raw.step(a)
        _, r1, *_ = shaped.step(a)
        end = np.where(info["done"][:, None], info["final"]["position"], info["position"])
        assert r1 - r0 == pytest.approx(
            0.9 * np.where(term, 0.0, field(end, which)) - phi, abs=1e-6
        )
        phi = field(info["position"], raw.which)
        ends += term[info["done"]].tolist()
    assert (
        len(ends) >= 4 and into_the_wall in ends
    )  # the wall: some collisions; random actions: some time limits


class EpisodeStub:
    """One env whose every step ends an episode, succeeding as outcomes say: what
    energy_levers' price reads."""

    def __init__(self, outcomes):
        self.cfg, self.pool, self.which, self.outcomes = (
            env.EnvConfig(),
            [None],
            np.zeros(1, int),
            iter(outcomes),
        )

    def step(self, a):
        return (
            None,
            np.zeros(1),
            np.ones(1, bool),
            np.zeros(1, bool),
            dict(done=np.ones(1, bool), final=dict(success=np.array([next(self.outcomes)]))),
        )


def test_the_adapted_energy_price_follows_the_training_episodes_success():
    """energy_levers' lagrange lever on a stub env: +0.1 (1 - 0.9) per success, -0.1 x 0.9 per
    failure, never below 0, and the env's energy price set to it."""
    outcomes = [True] * 10 + [False] + [False] * 2
    lever = energy_levers.LeverEnv(EpisodeStub(outcomes), "lagrange", 0.995)
    prices = []
    for _ in outcomes:
        lever.step(None)
        prices.append(lever.price)
        assert lever.env.cfg.energy_cost == lever.price
    assert (
        prices[9] == pytest.approx(0.1) and prices[10] == pytest.approx(0.01) and prices[-1] == 0.0
    )
    lever = energy_levers.LeverEnv(EpisodeStub([True] * 2100), "lagrange", 0.995)
    for _ in range(2100):  # 0.01 a success: the ceiling of 20 after 2,000
        lever.step(None)
    assert lever.price == energy_levers.K_MAX == 20.0


@pytest.mark.parametrize("name, price", [("gated10", 10.0), ("gated20", 20.0)])
def test_the_gated_price_is_zero_until_half_of_the_last_100_episodes_succeed_then_stays(
    name, price
):
    """energy_levers' gated levers on a stub env: 60 failures, then successes; the price is 0
    through episode 109 (49 successes among the last 100) and the gated price from episode 110 (50
    of 100) on, also after 200 failures; the env's price follows it. gamma999_gated10 trains with
    gamma 0.999, the others 0.995."""
    outcomes = [False] * 60 + [True] * 50 + [False] * 200
    lever, prices = energy_levers.LeverEnv(EpisodeStub(outcomes), name, 0.995), []
    assert lever.price == 0.0
    for _ in outcomes:
        lever.step(None)
        prices.append(lever.env.cfg.energy_cost)
    assert prices[108] == 0.0 and prices[109] == price and set(prices[109:]) == {price}
    assert (
        lever.opened == 110 and lever.history[1] == (100, 0.0) and lever.history[-1] == (300, price)
    )
    assert [
        energy_levers.config("PPO", 3, 0, lever=n).gamma for n in ("gated10", "gamma999_gated10")
    ] == [0.995, 0.999]


def test_energy_levers_rule_needs_four_of_six_runs_at_the_goal_and_breaks_ties_by_ratio():
    """stage1_winner on hand-made metrics: a run is at the goal with success >= 90 % and ratio <=
    1.5 (89 % or 1.51 is not); a lever needs its six runs and 4 of them there; of two with 4, the
    lower mean ratio wins; a lever with 5 at the goal but one run missing is left out."""
    m = lambda success, ratio: dict(success=success, ratio=ratio)
    good, near = m(90.0, 1.5), [m(89.0, 1.2), m(95.0, 1.51), m(0.0, None)]
    assert energy_levers.at_goal(good) and not any(map(energy_levers.at_goal, near))
    three = {"a": [good] * 3 + near}
    assert energy_levers.stage1_winner(three) is None
    four = {"a": [m(90.0, 1.4)] * 4 + near[:2], "b": [m(99.0, 1.3)] * 4 + near[:2], "c": [good] * 5}
    assert energy_levers.stage1_winner(four) == "b"
    assert (
        energy_levers.stage1_winner({"a": four["a"], "b": four["b"][:5] + [m(50.0, 3.0)] * 1})
        == "a"
    )


def test_section20_picks_the_highest_mean_best_selection_and_says_when_none_reaches_half(
    tmp_path, capsys
):
    """section20.py on hand-made records: the rule reads the best select_success_rate of each run,
    averages a setting's six runs, gives a tie to the grid's setting, leaves settings with fewer
    runs out, and says "No setting reaches 50 %" only when no setting's three runs on a map
    average 50 % or more."""
    import section20

    def run(name, env_id, seed, curve, selected=0.0, last=0.0, prefix="ddpg20"):
        d = tmp_path / "runs" / f"{prefix}-{name}-e{env_id}-s{seed}"
        d.mkdir(parents=True)
        (d / "meta.json").write_text("{}")
        rows = [[k * 25000, 0, 0, 0, 0, 0, v, 0] for k, v in enumerate(curve)]
        (d / "evals.csv").write_text(
            "env_steps,a,b,c,d,e,select_success_rate,select_mean_return\n"
            + "\n".join(",".join(map(str, r)) for r in rows)
        )
        for f, v in (("eval_best.json", selected), ("eval.json", last)):
            (d / f).write_text(json.dumps(dict(summary=dict(success_rate=v))))

    for e, s in section20.RUNS:
        run("grid", e, s, [0.0, 0.4, 0.2], 0.3, 0.1)  # best 40 %
        run("ups4", e, s, [0.0, 0.2, 0.4])  # the same mean: the tie goes to the grid
        run("sigma0.1", e, s, [0.0, 0.48 if e == 1 else 0.2])  # 48 and 20: 34 %
        run("grid", e, s, [0.9], prefix="ddpg20twin")  # DDPG_TWIN: shown, not in the rule
    run("tau0.001", 1, 0, [1.0])  # one run only: shown, not in the rule
    section20.main([str(tmp_path / "runs")])
    out = capsys.readouterr().out
    assert "| grid | 6 | 40.0 | 30.0 | 10.0 |" in out and "| tau0.001 | 1 | 100.0 |" in out
    assert "| DDPG_TWIN, grid (beyond the plan's rule) | 6 | 90.0 |" in out
    assert "The rule picks: grid (40.0 %)" in out and "sigma0.1 48.0, 20.0" in out
    assert (
        "No setting reaches 50 % on either map" in out
        and (tmp_path / "fig_section20.png").stat().st_size > 10_000
    )
    for s in (0, 1, 2):  # three runs on Env 1 at 60 %: ups4 now wins, and reaches 50 % on Env 1
        (tmp_path / "runs" / f"ddpg20-ups4-e1-s{s}" / "evals.csv").write_text(
            "env_steps,select_success_rate\n0,0.6"
        )
    section20.main([str(tmp_path / "runs")])
    out = capsys.readouterr().out
    assert "The rule picks: ups4 (50.0 %)" in out and "No setting reaches" not in out


def hand_set_runs(tmp_path, cfg, wins, ratio, maps):
    """A study's runs with test-map episodes set by hand, from one tiny trained run (cfg, in
    tmp_path/base): for each variant v of wins and each of two seeds from cfg.seed, the record
    tmp_path/runs/{v}-e3-{maps}-s{seed} with v's flags, episode i a success as wins[v][seed][i]
    says and its energy ratio[v] times the episode's own optimum."""
    ippo.train(cfg, out=tmp_path / "base")
    optima = [
        plan_energy_optimal(
            make_map(3, seed=env.MAP_SEEDS["test"][0] + i), 0.5, e["path"][0], e["goal"]
        )["energy_J"]
        for i, e in enumerate(
            json.loads((tmp_path / "base" / "heldout.json").read_text())["episodes"]
        )
    ]
    for v, seeds in wins.items():
        flags = {k: ippo.VARIANTS[v][k] for k in ("gru", "ou", "attn")}
        for seed, success in zip((cfg.seed, cfg.seed + 1), seeds, strict=True):
            run = tmp_path / "runs" / f"{v}-e3-{maps}-s{seed}"
            shutil.copytree(tmp_path / "base", run)
            conf = json.loads((run / "config.json").read_text())
            (run / "config.json").write_text(json.dumps(dict(conf, variant=v, seed=seed, **flags)))
            held = json.loads((run / "heldout.json").read_text())
            for e, ok, j in zip(held["episodes"], success, optima, strict=True):
                e.update(success=bool(ok), energy_J=ratio[v] * j)
            held["summary"]["success_rate"] = sum(success) / 2
            (run / "heldout.json").write_text(json.dumps(held))


def test_confirm_report_tests_the_plans_three_hypotheses_with_holm_and_logs_the_missing_runs(
    tmp_path, monkeypatch
):
    """report --profile confirm on records whose test-map episodes are set by hand (two seeds a
    side): H1 and H3 are success differences, H2 the relative energy ratio over each episode's own
    optimum; Holm corrects over the three; a row says whether its interval excludes the plan's
    smallest effect; the report says which of the plan's runs are missing."""
    cfg = ippo.Config(**TINY_STUDY, maps="fresh", seed=200, eval_every=64)
    wins = {
        "IPPO": ((1, 1), (1, 1)),
        "PPO": ((1, 0), (0, 1)),
        "PPO_GRU": ((1, 1), (1, 0)),
    }  # per seed, per map
    ratio = {"IPPO": 2.0, "PPO": 4.0, "PPO_GRU": 3.0}
    hand_set_runs(tmp_path, cfg, wins, ratio, "mfresh")
    out = tmp_path / "report"
    experiments.main(
        ["report", "--profile", "confirm", "--runs", str(tmp_path / "runs"), "--out", str(out)]
    )
    text = (out / "README.md").read_text()  # 6 of 48 runs: nothing but the progress is shown
    assert (
        "42 of the plan's 48 runs are missing" in text
        and "PLAN.md" in text
        and "Withheld until all" in text
    )
    assert not (out / "confirm_primary.csv").exists() and len(list((out / "runs").iterdir())) == 6
    ours = lambda: [
        line
        for line in experiments.verdict_table(confirm=tmp_path / "runs").splitlines()
        if "confirm" in line
    ]
    assert ours() == [
        "| [the confirmatory study](results/confirm/PLAN.md): every hypothesis of its plan | "
        "**none yet**: 6 of its 48 runs are in | – |"
    ]  # no verdict before the plan's runs are all in
    monkeypatch.setitem(
        experiments.PROFILES, "confirm", dict(experiments.PROFILES["confirm"], seeds=2)
    )
    experiments.main(
        ["report", "--profile", "confirm", "--runs", str(tmp_path / "runs"), "--out", str(out)]
    )
    assert (
        "Yes, except as logged here" in (out / "README.md").read_text()
        and "missing" not in (out / "README.md").read_text()
    )
    rows = list(csv.DictReader(open(out / "confirm_primary.csv")))
    assert [r["hypothesis"][:2] for r in rows] == ["H1", "H2", "H3"]
    h1, h2, h3 = rows
    assert float(h1["mean (first)"]) == 100.0 and float(h1["mean (second)"]) == 50.0
    effects = [float(r["effect [95 % interval]"]) for r in rows]
    assert effects == pytest.approx([50.0, -50.0, 25.0])  # H2: 100 (2 / 4 - 1) %
    assert [float(r["smallest effect of interest"]) for r in rows] == [5.0, -20.0, 5.0]
    assert [float(r["the paper's smallest effect"]) for r in rows] == [9.0, -33.0, 5.0]
    p = [float(r["p (permutation)"]) for r in rows]
    assert [float(r["Holm p (3 tests)"]) for r in rows] == pytest.approx(experiments.holm(p))
    assert h2["interval excludes it"] == "yes" and h2["verdict"].startswith(
        "the paper's size ruled out"
    )
    lines = ours()
    assert [line.split(" | ")[1] for line in lines] == [f"**{r['verdict']}**" for r in rows]
    assert lines[0].split(" | ")[2].startswith("success % on test maps +50 [")


sys.path.insert(0, str(HERE / ".ci"))
import sameness  # noqa: E402  (the runs trained at the grids' commits and their comparison)


@pytest.mark.end_to_end
def test_runs_train_as_the_committed_grids_commits_did_on_this_machine(tmp_path):
    """The paper's path and the general study's, trained by the kit's code, give every record
    byte for byte as the code of the commits that trained the committed grids gives on this
    machine (.ci/sameness.py: the seven variants, Env 1-3, the default rollout, evaluations
    during training, the final evaluation with each episode's optimum, an unseen map, fresh maps
    and test maps). The commits' runs are cached per CPU signature and versions; the kit's and
    the commits' train side by side. Without git history: two trainings of one seed agree."""
    commits = sorted({c for c, _, _ in sameness.RUNS.values()})
    train = lambda out: subprocess.Popen(
        [PY, str(HERE / ".ci" / "sameness.py"), "train", "--out", str(out)],
        stderr=subprocess.PIPE,
        text=True,
    )
    kit = train(tmp_path / "kit")
    if sameness.has_history(commits):
        references = {c: sameness.reference(c) for c in commits}
    else:
        import warnings

        warnings.warn(
            f"no git history holds {', '.join(commits)}: "
            "two trainings of the kit are compared instead",
            stacklevel=2,
        )
        again = train(tmp_path / "again" / "runs")
        assert again.wait() == 0, again.stderr.read()[-2000:]
        references = dict.fromkeys(commits, tmp_path / "again")
    assert kit.wait() == 0, kit.stderr.read()[-2000:]
    differences = sameness.check(tmp_path / "kit", references)
    assert not differences, (
        "the kit's code trains otherwise than the grids' commits:\n" + "\n".join(differences)
    )


def test_sameness_names_the_first_file_and_row_that_differ(tmp_path):
    want, got = tmp_path / "want", tmp_path / "got"
    for d, (row, energy) in ((want, ("1", "2.5")), (got, ("1", "2.75"))):
        d.mkdir()
        (d / "curve.csv").write_text(f"episode,energy_J\n{row},1.0\n2,{energy}\n")
        (d / "eval.json").write_text(
            json.dumps(dict(episodes=[dict(path=[[0, 0], [1, float(energy)]])]))
        )
    assert sameness.compare(got, want) == [
        ("curve.csv", "row 2: ['2', '2.75'] against ['2', '2.5']"),
        ("eval.json", ".episodes[0].path[1][1]: 2.75 against 2.5"),
    ]
    (got / "unseen.json").write_text("{}")
    assert sameness.compare(got, want)[-1] == ("unseen.json", "not in the reference")


def test_the_test_maps_are_solvable_and_only_through_the_air():
    """The general report counts a finite optimum for every test episode (heldout_optima.csv);
    here the first two test maps of each class on a coarse lattice: a path exists, and none on
    the ground alone (the cross-map walls cut every ground route)."""
    for c in (1, 2, 3):
        for m in env.maps_of(c, "test", 2):
            plan = plan_energy_optimal(m, 1.0)
            assert np.isfinite(plan["energy_J"]) and plan["flight_length"] > 0
            assert plan_energy_optimal(m, 1.0, ground_only=True)["path"] is None


def test_the_guided_profile_is_the_plans_runs_and_the_exploratory_profile_on_the_other_classes():
    """grid("guided"): IPPO and PPO with the residual (--guide residual --log-std-init -3) on 64
    training maps; on Env 3's class seeds 300-319 and 1,000 test maps (the plan's 40 runs), on Env 1
    and Env 2's classes seeds 300-303 and 100 test maps."""
    g = dict(experiments.grid("guided"))
    e3 = sorted(k for k, kw in g.items() if kw["env"] == 3)
    assert len(g) == 56 and len(e3) == 40 and experiments.guided_planned() == set(e3)
    assert {kw["seed"] for kw in g.values() if kw["env"] == 3} == set(range(300, 320))
    assert {kw["seed"] for kw in g.values() if kw["env"] != 3} == set(range(300, 304))
    assert {(kw["env"], kw["heldout_maps"]) for kw in g.values()} == {(3, 1000), (1, 100), (2, 100)}
    kw = g["IPPO-e3-m64-s300"]
    assert (kw["guide"], kw["log_std_init"], kw["maps"], kw["heldout"], kw["steps"]) == (
        "residual",
        -3.0,
        "64",
        "test",
        500_000,
    )


def test_the_guided_plans_verdicts_name_the_better_side_or_equivalence_within_the_sesoi():
    """guided_verdict: Holm p < 0.05 names IPPO better or worse by the endpoint's good side (more
    success, less energy); otherwise the interval within +- the smallest effect of interest is
    equivalent, anything else inconclusive."""
    row = lambda effect, lo, hi, holm, sign=+1: dict(
        effect=(effect, lo, hi), holm_p=holm, sign=sign
    )
    v = experiments.guided_verdict
    assert v(row(3.0, 1.0, 5.0, 0.01), 2.0) == "IPPO better"
    assert v(row(-3.0, -5.0, -1.0, 0.01), 2.0) == "IPPO worse"
    assert v(row(4.0, 1.0, 7.0, 0.01, sign=-1), 3.0) == "IPPO worse"  # more energy
    assert v(row(0.5, -1.5, 1.9, 0.4), 2.0) == "equivalent"
    assert v(row(0.5, -2.5, 1.9, 0.4), 2.0) == "inconclusive"
    assert v(row(0.5, float("nan"), float("nan"), 1.0), 2.0).startswith("inconclusive")


def test_guided_report_tests_g1_and_g2_with_holm_and_sets_the_controller_beside(
    tmp_path, monkeypatch
):
    """report --profile guided on residual records whose test-map episodes are set by hand (two
    seeds a side): G1 the success difference, G2 the relative energy ratio over each episode's own
    optimum, Holm over the two; the controller's rows are exploratory; nothing but the progress
    before all of the plan's runs are in."""
    cfg = ippo.Config(**TINY_STUDY, maps="64", seed=300, **experiments.GUIDED_SETTINGS)
    wins = {"IPPO": ((1, 1), (1, 1)), "PPO": ((1, 0), (0, 1))}  # per seed, per map
    hand_set_runs(tmp_path, cfg, wins, {"IPPO": 1.1, "PPO": 1.0}, "m64")
    out, none = tmp_path / "report", tmp_path / "no-scratch"
    experiments.report_guided(tmp_path / "runs", out, scratch=none)
    text = (out / "README.md").read_text()
    assert "36 of the plan's 40 runs are missing" in text and "Withheld until all" in text
    assert not (out / "guided_primary.csv").exists()
    monkeypatch.setitem(
        experiments.PROFILES, "guided", dict(experiments.PROFILES["guided"], seeds=2)
    )
    experiments.report_guided(tmp_path / "runs", out, scratch=none)
    rows = list(csv.DictReader(open(out / "guided_primary.csv")))
    assert [r["hypothesis"][:2] for r in rows] == ["G1", "G2"]
    g1, g2 = rows
    assert float(g1["mean (IPPO)"]) == 100.0 and float(g1["mean (PPO)"]) == 50.0
    assert float(g2["effect [95 % interval]"]) == pytest.approx(10.0)  # 100 (1.1 / 1.0 - 1) %
    p = [float(r["p (permutation)"]) for r in rows]
    assert [float(r["Holm p (2 tests)"]) for r in rows] == pytest.approx(experiments.holm(p))
    assert [r["the plan's verdict"] for r in rows] == ["inconclusive", "inconclusive"]
    rule = list(csv.DictReader(open(out / "guided_rule.csv")))
    assert [r["comparison"][:18] for r in rule] == ["IPPO − SCRIPTED, E"] * 2 + [
        "PPO − SCRIPTED, En"
    ] * 2  # Env 3 only: no run on the other classes
    assert float(rule[0]["the controller"]) == 0.0  # 10 steps: it never arrives
    assert rule[0]["verdict"] == "reproduced" and float(rule[0]["effect [95 % interval]"]) == 100
    variants = (out / "guided_variants.md").read_text()
    assert "SCRIPTED" in variants and (out / "fig_guided.png").stat().st_size > 10_000


def test_the_guided_sections_records_are_slimmed_to_what_its_table_reads(tmp_path):
    """results/study/guided.py slim: each episode's path in heldout.json and eval.json becomes its
    start, curve.csv becomes curve.csv.gz (the same bytes inside, the same archive each time), and
    the section's table reads the same metrics from the slim record."""
    import gzip

    import guided

    run = tmp_path / "guided23-residual-PPO-e3-s0"
    run.mkdir()
    episode = lambda ok, k: dict(
        success=ok, energy_ratio=1.0 + k, flight_length=2.0 * k, path=[[k, 1.0, 0.0], [2.0, 2.0, 0]]
    )
    for name in ("heldout.json", "eval.json"):
        (run / name).write_text(json.dumps(dict(episodes=[episode(1, 0), episode(0, 1)])))
    (run / "curve.csv").write_text("episode,return\n1,2.5\n")
    before = guided.run_metrics(run)
    guided.slim(tmp_path)
    held = json.loads((run / "heldout.json").read_text())["episodes"]
    assert [e.get("path") for e in held] == [None, None] and [e["start"] for e in held] == [
        [0, 1.0, 0.0],
        [1, 1.0, 0.0],
    ]
    assert guided.run_metrics(run) == before == dict(success=50.0, ratio=1.0, flight=0.0)
    assert gzip.decompress((run / "curve.csv.gz").read_bytes()) == b"episode,return\n1,2.5\n"
    first = (run / "curve.csv.gz").read_bytes()
    (run / "curve.csv").write_text("episode,return\n1,2.5\n")
    guided.slim(tmp_path)
    assert (run / "curve.csv.gz").read_bytes() == first and not (run / "curve.csv").exists()
