"""experiments/profiles.py: what the grid trains (§5.2-5.3 and the studies beyond the paper).
GRID names each variant of ippo.VARIANTS the grid trains, on which maps, with the paper's values
(paper_row reads them); ABLATION and COMPARISON are Table 3's and Table 5's variants; LEDGER the
variants whose claims the ledgers test. PROFILES holds each profile's Config overrides and seeds,
and grid() turns a profile into its runs, [(run name, Config overrides)]: each variant on its maps,
every seed, one budget in env steps for every algorithm; for the general, confirmatory and guided
profiles, the cells of their studies (general_cells, CONFIRM, guided_cells). The trainer, its
configuration and the variants are ippo.py's; this file only reads them.
"""

from dataclasses import dataclass

from ippo import VARIANTS


@dataclass(frozen=True)
class GridVariant:
    """How the grid trains a variant of ippo.VARIANTS, and what the paper reports of it: the maps
    (Env 3 is the ablation's map, Env 1-3 the comparison's); its env-steps/s in a whole grid run,
    two side by side on the 2-core machine (AVX512; the grid's time estimate); the paper's values
    where it has them: Fig. 12-13 (final reward, success %, read off the figures) and Tables 4-5
    per map (path, flight, ground m, energy kJ, reward, success %); settings: Config overrides the
    grid trains this variant with, over the profile's, as (field, value) pairs
    (e.g. DDPG's tuned ones)."""

    maps: tuple = (3,)
    speed: float = 2500.0
    paper_curve: tuple = None
    paper_table: dict = None
    settings: tuple = ()


# the variants the grid, Table 3 and the report hold: a variant joins them here,
# the ledgers in LEDGER
GRID = {
    "PPO": GridVariant(
        (1, 2, 3),
        9700,
        (110, 70),
        {
            1: (76.041, 72.536, 3.505, 19.769, 120.6, 84.0),
            2: (72.087, 69.675, 2.412, 18.945, 117.5, 73.3),
            3: (73.086, 62.639, 10.447, 17.416, 113.2, 70.8),
        },
    ),
    "PPO_ATTEN": GridVariant((3,), 4400, (130, 80)),
    "PPO_OU": GridVariant((3,), 9400, (120, 72)),
    "PPO_GRU": GridVariant((3,), 4950, (130, 75)),
    "IPPO": GridVariant(
        (1, 2, 3),
        3000,
        (150, 85),
        {
            1: (79.164, 24.702, 54.462, 9.204, 162.2, 93.0),
            2: (81.280, 39.705, 41.575, 12.661, 154.1, 89.0),
            3: (75.181, 28.550, 46.631, 9.881, 152.3, 85.7),
        },
    ),
    "DDPG": GridVariant(
        (1, 2, 3),
        3700,
        None,
        {  # section 20's setting; 2,500 x its measured speed-up, 1.47
            1: (74.049, 69.748, 4.301, 19.052, 122.4, 82.6),
            2: (83.927, 80.974, 2.953, 22.024, 112.6, 70.5),
            3: (71.816, 68.985, 2.831, 18.778, 103.6, 66.0),
        },
        (("updates_per_step", 1),),
    ),
    "DDPG_TWIN": GridVariant(
        (1, 2, 3), 2600, settings=(("updates_per_step", 1),)
    ),  # beyond the paper; 0.69 x DDPG
}
ABLATION = [
    v for v, x in GRID.items() if VARIANTS[v]["algo"] == "ppo" and 3 in x.maps
]  # Table 3, on Env 3
COMPARISON = sorted(
    (v for v, x in GRID.items() if 1 in x.maps), key=lambda v: v != "DDPG"
)  # Table 5's order
# The variants whose claims the ledgers test, by name: a variant added to GRID joins the grid,
# Table 3 and the report, and the ledgers (and so the number of tests that Holm corrects over) only
# when named here too.
LEDGER = ("IPPO", "PPO", "PPO_ATTEN", "PPO_OU", "PPO_GRU", "DDPG")
# the selection episodes' evaluation seed (the reported one is 2026): the study's section 20
SELECT_SEED = 2027
# Config overrides of each profile; "seeds" is the default number of seeds, from "first_seed" on
PROFILES = {
    "paper": dict(
        seeds=8,
        first_seed=100,
        steps=500_000,
        eval_every=25_000,
        unseen_maps=3,
        select_seed=SELECT_SEED,
    ),
    "quick": dict(
        seeds=1,
        first_seed=100,
        steps=200_000,
        eval_every=50_000,
        unseen_maps=2,
        select_seed=SELECT_SEED,
    ),
    "general": dict(
        seeds=6,
        first_seed=100,
        steps=500_000,
        eval_every=50_000,
        heldout_maps=100,
        heldout="test",
        planner_resolution=0.0,
    ),  # beyond the paper: general_cells, tested on held-out test maps
    "confirm": dict(
        seeds=16,
        first_seed=200,
        steps=500_000,
        eval_every=100_000,
        heldout_maps=1000,
        heldout="test",
        planner_resolution=0.0,
    ),  # results/confirm/PLAN.md: CONFIRM on fresh maps of Env 3's class
    "guided": dict(
        seeds=20,
        first_seed=300,
        steps=500_000,
        eval_every=0,
        heldout="test",
        planner_resolution=0.0,
        guide="residual",
        log_std_init=-3.0,
    ),  # results/guided/PLAN.md: GUIDED learning from the scripted controller (guided_cells)
    "smoke": dict(
        seeds=1,
        first_seed=0,
        steps=1_024,
        eval_every=512,
        unseen_maps=1,
        rollout=32,
        learning_starts=256,
        max_steps=50,
        eval_episodes=5,
        select_seed=SELECT_SEED,
    ),
}
DEVELOPMENT_SEEDS = range(
    10
)  # the learning study's seeds, on which the kit's settings were chosen: not held out
# the most seeds of one cell that train together, as one population (experiments.jobs.populations)
POPULATION = 8
SPEED = {v: x.speed for v, x in GRID.items()}  # env-steps/s of whole runs, for the estimate


def grid(profile, seeds=None):
    """[(run name, Config overrides)] of a profile, seeds (default the profile's number)
    from its first seed on (100 for the paper and quick grids: held out from the
    development seeds): seed by seed, so that a grid cut off midway holds whole seeds, and
    within a seed the slowest runs first."""
    p = dict(PROFILES[profile])
    n, first = p.pop("seeds"), p.pop("first_seed")
    n = n if seeds is None else seeds
    if profile in ("general", "confirm", "guided"):  # cells of (variant, env, maps, seeds)
        cells = sorted(
            general_cells(n)
            if profile == "general"
            else guided_cells(n)
            if profile == "guided"
            else [(v, 3, "fresh", n) for v in CONFIRM],
            key=lambda c: SPEED[c[0]],
        )
        held = lambda e: dict(heldout_maps=GUIDED_MAPS[e]) if profile == "guided" else {}
        return [
            (
                f"{v}-e{e}-m{m}-s{s}",
                dict(variant=v, env=e, maps=m, seed=s, episodes=10**7, **{**p, **held(e)}),
            )
            for s in range(first, first + n)
            for v, e, m, k in cells
            if s < first + k
        ]
    pairs = sorted(
        ((v, e) for v, x in GRID.items() for e in sorted(x.maps, key=lambda e: e != 3)),
        key=lambda ve: SPEED[ve[0]],
    )
    return [
        (
            f"{v}-e{e}-s{s}",
            dict(variant=v, env=e, seed=s, episodes=10**7, **{**p, **dict(GRID[v].settings)}),
        )
        for s in range(first, first + n)
        for v, e in pairs
    ]


def paper_row(e, v):
    """The paper's Table 4-5 row of variant v on Env e, or empty cells where the paper has none."""
    x = GRID.get(v)
    return (x and x.paper_table or {}).get(e, (None,) * 6)


# the general study's cells (general.py: its ledger, report) and the confirmatory study's variants
GENERAL_MAPS = (
    "1",
    "4",
    "16",
    "64",
    "fresh",
)  # distinct training maps of the memorisation curve (Env 3's class)
GENERALISTS = (
    "IPPO",
    "PPO",
)  # the paper's method and its base, also trained on Env 1 and Env 2's classes
GENERAL_RES = 0.5  # the planner's lattice for the test maps' optima, m
CONFIRM = ("IPPO", "PPO", "PPO_GRU")  # the confirmatory study's variants (results/confirm/PLAN.md)


def general_cells(n):
    """The general grid: [(variant, env, training maps, seeds)]. IPPO and PPO on 1, 4, 16
    and 64 training maps of Env 3's class with half the seeds; every ablation variant on
    fresh maps (a new one every episode) with all n; IPPO and PPO on fresh maps of Env 1 and
    2's classes with half the seeds."""
    half = max(1, n // 2)
    return (
        [(v, 3, m, half) for v in GENERALISTS for m in GENERAL_MAPS[:-1]]
        + [(v, 3, "fresh", n) for v in ABLATION]
        + [(v, e, "fresh", half) for v in GENERALISTS for e in (1, 2)]
    )


# the guided comparison's cells and settings (guided.py: its ledger and report)
GUIDED = ("IPPO", "PPO")  # the comparison's variants
GUIDED_SETTINGS = dict(guide="residual", log_std_init=-3.0)  # the method: ippo.py train's flags
GUIDED_MAPS = {3: 1000, 1: 100, 2: 100}  # test maps per class (1, 2: the exploratory profile's)
GUIDED_OTHER_SEEDS = 4  # seeds of the exploratory profile on Env 1 and Env 2's classes


def guided_cells(n):
    """The profile's cells (variant, env, training maps, seeds): the plan's on Env 3's class, n
    seeds, and the exploratory profile on Env 1 and Env 2's classes."""
    return [(v, 3, "64", n) for v in GUIDED] + [
        (v, e, "64", min(n, GUIDED_OTHER_SEEDS)) for e in (1, 2) for v in GUIDED
    ]
