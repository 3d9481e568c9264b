"""`python -m experiments`: the paper's experiments (§5.2-5.3), run by reproduce.sh: the grid of
runs that ippo.py trains, and the report, Figures 11-17 and Tables 1-5 read from the run records
alone, the paper's values beside ours, with what the paper lacks (intervals over seeds,
permutation tests, smoothness, unseen maps, the energy-optimal planner).

    python -m experiments jobs --profile paper
        --runs runs/paper                                  # one `ippo.py train` line per run to do
    python -m experiments watch --todo FILE                # the grid's progress every minute
    python -m experiments report --profile paper --runs runs/paper --out DIR
    python -m experiments map 3 map3.png [--map-seed 7]    # a map and its energy-optimal path
    python -m experiments bench                            # training env-steps/s of every variant
    python -m experiments verdicts [--readme README.md]    # the front README's verdict table
    python -m experiments compare --old results/runs --new runs/paper  # two grids side by side

experiments/cli.py is the command line, its parser and main: jobs, watch and bench are jobs.py's,
report paper.py's (the study profiles' reports: general.py, confirm.py, guided.py), map
figures.py's, verdicts front.py's, compare compare.py's. experiments/__main__.py runs it.
"""

import argparse
import math
import os
from pathlib import Path

import ippo
from ippo import VARIANTS, fail
from runs import Parser, check_output_file, positive_int

from .compare import compare_grids
from .figures import draw_map_file
from .front import verdict_table, write_verdicts
from .jobs import bench, bench_population, bench_sb3, job_lines, watch
from .paper import report
from .profiles import PROFILES
from .records import atomic_write, check_report_out, finished_runs


def positive_seconds(s):
    """--every's type: a finite number of seconds > 0."""
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {s!r}") from None
    if not 0 < v < math.inf:
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {s}")
    return v


def build_parser():
    p = Parser(
        prog="python -m experiments",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="cmd", metavar="COMMAND", parser_class=Parser)
    command = lambda name, help, description: sub.add_parser(
        name, help=help, description=description
    )
    j = command(
        "jobs",
        "print one train command per run of a profile's grid not finished yet",
        "Print one `ippo.py train` command per run of the profile's grid not finished yet under "
        "--runs, and on stderr the plan with a time estimate from this machine's speed.",
    )
    r = command(
        "report",
        "Figures 11-17, Tables 1-5 and README.md from the finished runs",
        "Write Figures 11-17, Tables 1-5 and README.md (with the manifest of the runs) to --out "
        "from the finished runs under --runs; the run records go to OUT/runs.",
    )
    for q in (j, r):
        q.add_argument(
            "--profile",
            choices=list(PROFILES),
            default="paper",
            help="grid profile [default paper]",
        )
        q.add_argument(
            "--seeds",
            type=positive_int,
            default=None,
            help="the number of seeds, from the profile's first "
            "(paper, quick: 100; smoke: 0) [default: the profile's]",
        )
        q.add_argument("--runs", default=None, help="run folder [default runs/PROFILE]")
    j.add_argument(
        "--jobs",
        type=positive_int,
        default=os.cpu_count() or 1,
        help="parallel jobs (for the estimate)",
    )
    j.add_argument(
        "--all", action="store_true", help="also the finished runs (e.g. for a cluster's job array)"
    )
    j.add_argument(
        "--out", default=None, help="the report folder to come: checked now, before any training"
    )
    j.add_argument(
        "--no-measure",
        action="store_true",
        help="estimate from the reference speeds, without a bench here",
    )
    r.add_argument(
        "--out",
        default=None,
        help="report folder [default RUNS/report; results (paper) and results/quick "
        "are the committed reports]",
    )
    r.add_argument(
        "--force", action="store_true", help="replace a report in --out made from more runs"
    )
    w = command(
        "watch",
        "while a grid trains, a line on its progress every minute (reproduce.sh runs it)",
        "Until every run of TODO (the commands of `python -m experiments jobs`) has finished, or "
        "the process that started it has ended, print one line every --every seconds: runs "
        "finished and training, env steps, time elapsed and to go.",
    )
    w.add_argument(
        "--todo", required=True, help="the file of `python -m experiments jobs` commands"
    )
    w.add_argument(
        "--every", type=positive_seconds, default=60.0, help="seconds between lines [default 60]"
    )
    w.add_argument(
        "--parent",
        type=positive_int,
        default=None,
        help="stop when this process, its parent, has ended (reproduce.sh passes its PID, in case "
        "it ends before watch has started) [default: the parent now]",
    )
    b = command(
        "bench",
        "training env-steps per second of every variant on Env 3",
        "Train each variant for --seconds on Env 3 (16 envs, no evaluation) and print its "
        "env-steps per second, rollouts and updates together, and the share of its process time "
        "its updates take.",
    )
    b.add_argument("--seconds", type=float, default=4.0, help="seconds of training per variant")
    b.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    b.add_argument(
        "--sb3",
        type=positive_int,
        metavar="PAIRS",
        help="instead: the kit's PPO and Stable-Baselines3's side by side, PAIRS times, on fresh "
        "maps (needs stable-baselines3)",
    )
    b.add_argument(
        "--population",
        type=positive_int,
        metavar="K",
        help="instead: each variant alone and as a population of K seeds (ippo.py train --seeds), "
        "side by side, --pairs times, with the grid's settings (with --sb3: the kit's PPO as one)",
    )
    b.add_argument("--pairs", type=positive_int, default=2, help="with --population: pairs of runs")
    b.add_argument("--maps", choices=("fresh",), default="", help="with --population: fresh maps")
    b.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        help="with --sb3 or --population: env steps a run [163,840; 24,576]",
    )
    b.add_argument(
        "--variants",
        nargs="+",
        choices=list(VARIANTS),
        default=list(VARIANTS),
        help="variants to time",
    )
    v = command(
        "verdicts",
        "the front README's verdict table from the committed ledgers' runs",
        "Print the verdict table of the claims ledger (results/runs) and the general ledger "
        "(results/general/runs), or with --readme FILE write it between FILE's marks.",
    )
    v.add_argument("--readme", default=None, help="the README whose table to rewrite (README.md)")
    c = command(
        "compare",
        "two trainings of one grid side by side: cells' seed means, the ledger's verdicts",
        "Compare the run records under --old and --new (say the committed results/runs and the "
        "grid trained again here): each grid's commits, kernels and wall times, each cell's seed "
        "means with the 95 % interval of their difference, each ledger verdict unchanged or not.",
    )
    c.add_argument("--old", required=True, help="the first grid's run folder (results/runs)")
    c.add_argument("--new", required=True, help="the second grid's run folder")
    c.add_argument(
        "--names", nargs=2, default=("old", "new"), metavar=("OLD", "NEW"), help="column names"
    )
    c.add_argument("--out", default=None, help="write the Markdown (.md) here [default: print it]")
    mp = command(
        "map",
        "draw map N (1, 2 or 3) in 3D with its energy-optimal path to FILE",
        "Draw map N (1, 2 or 3; --map-seed K: an unseen map of that class) in 3D with its "
        "energy-optimal path to FILE (.png, .pdf or .svg).",
    )
    mp.add_argument("n", type=int, choices=(1, 2, 3), help="map")
    mp.add_argument("file", help="figure file (PNG or PDF)")
    mp.add_argument("--map-seed", type=int, default=None, help="an unseen map of that class")
    return p


def main(argv=None):
    ippo.PROG = "python -m experiments"
    parser = build_parser()
    args = parser.parse_args(argv)
    runs = getattr(args, "runs", None) or f"runs/{getattr(args, 'profile', '')}"
    if args.cmd is None:
        fail(
            f"choose a command: {', '.join(parser._subparsers._group_actions[0].choices)} (`python "
            "-m experiments COMMAND --help` says more)"
        )
    elif args.cmd == "jobs":
        if args.out:
            check_report_out(args.out)
        for line in job_lines(
            args.profile, args.seeds, runs, args.jobs, args.all, not args.no_measure
        ):
            print(
                line, flush=True
            )  # a reader that stops early (`jobs | head`) ends it quietly (command_line)
    elif args.cmd == "report":
        report(runs, args.out or Path(runs) / "report", args.profile, args.seeds, args.force)
    elif args.cmd == "map":
        draw_map_file(args.n, args.file, args.map_seed)
    elif args.cmd == "compare":
        if args.out:
            check_output_file(args.out, "compare --out", ("md",))
        for flag_, folder in (("--old", args.old), ("--new", args.new)):
            if Path(folder).is_file():
                fail(f"compare {flag_}: {folder} is a file, not a folder of run records")
            if not finished_runs(folder):
                fail(
                    f"compare {flag_}: no finished run under {folder}: pass a folder of run "
                    "records (results/runs, runs/paper)"
                )
        text = "\n".join(compare_grids(args.old, args.new, *args.names)) + "\n"
        if args.out:
            atomic_write(Path(args.out), lambda tmp: tmp.write_text(text))
        else:
            print(text, end="")
    elif args.cmd == "verdicts":
        write_verdicts(args.readme) if args.readme else print(verdict_table())
    elif args.cmd == "bench":
        if args.sb3:
            steps, members = args.steps or 163_840, args.population or 1
            bench_sb3(steps, args.sb3, threads=args.threads, members=members)
        elif args.population:
            steps = args.steps or 24_576
            bench_population(args.population, steps, args.pairs, args.variants, args.maps)
        else:
            bench(args.seconds, args.variants, threads=args.threads)
    else:
        try:
            watch(args.todo, args.every, parent=args.parent)
        except (
            KeyboardInterrupt
        ):  # stopped by reproduce.sh (SIGTERM) or Ctrl-C: it has nothing to say
            raise SystemExit(130) from None
