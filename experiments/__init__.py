"""experiments: the paper's experiments (§5.2-5.3), run by reproduce.sh (`python -m experiments
COMMAND`): the grid of runs that ippo.py trains, and the reports, read from the run records alone.
One module a job, in reading order:

    profiles.py    what the grid trains: GRID's variants and maps, PROFILES, grid()
    jobs.py        running it: the `ippo.py train` commands, the watcher, the bench
    records.py     the run records read (load_grid) and copied, tables and files written
    figures.py     drawing: maps, paths and curves, figures saved
    statistics.py  bootstrap intervals, the permutation test, Holm's correction
    measures.py    what the reports read off one run: learning speed, unseen maps, the goal
    rule.py        the scripted controller, evaluated as a record by each report
    ledger.py      the claims ledger's rules: its claims, tests, verdicts and summaries
    paper.py       the paper's report: Figures 11-17, Tables 1-5, the manifest
    general.py     the general study: trained on maps of a class, tested on held-out maps
    confirm.py     the confirmatory study (results/confirm/PLAN.md)
    guided.py      the guided comparison (results/guided/PLAN.md)
    front.py       the front README's verdict table and figure
    compare.py     two trainings of one grid side by side (another machine): cells, verdicts
    cli.py         the command line (`python -m experiments`, __main__.py)

The imports run one way, so that each module reads without the ones below it: statistics and
profiles import nothing of the package; jobs and records import profiles; figures, rule,
measures and ledger the modules above them; each study imports those (confirm also general's
test-map values, guided also confirm's endpoints); paper imports the studies too (its report()
hands their profiles on), front the studies, compare records, rule and ledger, cli everything.
This file re-exports the names the kit's tests and scripts use, so that `experiments.ledger_rows`
and `experiments.PROFILES` are the modules' own objects; a name a function looks up is its
module's, so a monkeypatch goes to that module (experiments.ledger.LEDGER), not to this one.
"""

from .cli import main
from .compare import compare_grids
from .figures import band, path_ztop, pyplot
from .front import VERDICTS, verdict_table, write_verdicts
from .general import fresh_cells, general_claims, heldout_optima, heldout_success
from .guided import guided_planned, guided_verdict, report_guided
from .jobs import (
    env_steps_so_far,
    grid_status,
    job_lines,
    machine_speed,
    populations,
    stale_settings,
    todo_runs,
    watch,
)
from .ledger import (
    ledger_claims,
    ledger_floor,
    ledger_power_note,
    ledger_rows,
    ledger_summary,
    unique_tests,
)
from .measures import (
    GOAL_RATIO,
    GOAL_SUCCESS,
    at_goal,
    best_evaluation,
    energy_ratio,
    learning_speed,
    learning_speed_rows,
    unseen_success,
    unseen_success_energy,
)
from .paper import FIGURES, TABLES, explore_share, policies_line, report, table4_rows
from .profiles import (
    ABLATION,
    COMPARISON,
    CONFIRM,
    GRID,
    GUIDED,
    GUIDED_SETTINGS,
    LEDGER,
    POPULATION,
    PROFILES,
    SPEED,
    GridVariant,
    grid,
)
from .records import (
    CURVE_COLUMNS,
    atomic_write,
    load_grid,
    read_table,
    save_records,
    seed_line,
    start_only,
    write_table,
)
from .rule import RULE
from .statistics import bootstrap_ci, bootstrap_diff_ci, holm, permutation_p, smallest_p

# fmt: off
__all__ = [  # the names the kit's tests and scripts use, by module
    # statistics.py
    "bootstrap_ci", "bootstrap_diff_ci", "holm", "permutation_p", "smallest_p",
    # profiles.py
    "ABLATION", "COMPARISON", "CONFIRM", "GRID", "GUIDED", "GUIDED_SETTINGS", "LEDGER",
    "POPULATION", "PROFILES", "SPEED", "grid", "GridVariant",
    # jobs.py
    "env_steps_so_far", "grid_status", "job_lines", "machine_speed", "populations",
    "stale_settings", "todo_runs", "watch",
    # records.py
    "CURVE_COLUMNS", "atomic_write", "load_grid", "read_table", "save_records", "seed_line",
    "start_only", "write_table",
    # figures.py
    "band", "path_ztop", "pyplot",
    # rule.py
    "RULE",
    # measures.py
    "GOAL_RATIO", "GOAL_SUCCESS", "at_goal", "best_evaluation", "energy_ratio", "learning_speed",
    "learning_speed_rows", "unseen_success", "unseen_success_energy",
    # ledger.py
    "ledger_claims", "ledger_floor", "ledger_power_note", "ledger_rows", "ledger_summary",
    "unique_tests",
    # general.py
    "fresh_cells", "general_claims", "heldout_optima", "heldout_success",
    # guided.py
    "guided_planned", "guided_verdict", "report_guided",
    # paper.py
    "FIGURES", "TABLES", "explore_share", "policies_line", "report", "table4_rows",
    # front.py
    "VERDICTS", "verdict_table", "write_verdicts",
    # compare.py
    "compare_grids",
    # cli.py
    "main",
]
# fmt: on
