"""runs.py: run records: provenance, the CPU signature, writing and loading runs, re-evaluating
them, and the checks of settings and paths (with the flags of `ippo.py train` and `ippo.py eval`
that feed them), so that ippo.py is the algorithm. Not a script: `python ippo.py train` and
`python ippo.py eval` use it, and the experiments package reads records with it.

The imports run one way: this file imports ippo at the top (the checks and the flags read
Config's fields, VALID is built from them when it loads, and eval_run re-evaluates with ippo's
make_env, build_actor and evaluate), and ippo.py imports runs only inside train (which writes the
record) and main (its command line). So `import ippo` never loads runs.py, and ippo.py reads, top
to bottom, without it. The other way round, runs.py would have to import ippo inside each function
that reads Config, and VALID could not be a table. Run as a script, ippo.py is __main__ and this
file imports it once more as ippo, so the script runs that module's main: one copy does the work.
ippo's functions are called as ippo.NAME, looked up when called, so that a monkeypatch of ippo
reaches them; so is ippo.PROG, the name ippo.fail puts before an error (experiments/cli.py's main
sets its own).
"""

import argparse
import functools
import json
import math
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import asdict, fields, replace
from pathlib import Path

import numpy as np
import torch

import ippo
from ippo import HERE, NO_EPISODE_BUDGET, VARIANTS, Config, fail

# == Provenance and the CPU signature: what a record names of the code and the machine ====
# A record's last bits depend on torch's CPU kernels and on numpy's SIMD loops. A family names
# torch's; numpy's level is the one each implies (.ci/sameness.py sets lower ones for a process).
NUMPY_LEVELS = dict(AVX512="X86_V4", AVX2="X86_V3", DEFAULT="X86_V2")


@functools.cache
def kernel_family():
    """This process's CPU kernels: AVX512, AVX2, DEFAULT, or a mixed pair such as
    "AVX2, numpy X86_V4"."""
    from numpy._core._multiarray_umath import __cpu_features__ as has

    torch_family = torch.backends.cpu.get_cpu_capability()
    level = next(
        (k for k in ("X86_V4", "X86_V3") if has.get(k)),
        "X86_V2" if has.get("X86_V2") else platform.machine(),
    )
    return (
        torch_family
        if NUMPY_LEVELS.get(torch_family) == level
        else f"{torch_family}, numpy {level}"
    )


# A record's last bits depend on the CPU: torch's and numpy's kernels are picked by its features,
# and its model's own arithmetic units (oneDNN and MKL choose code paths per model). The signature
# names all of it; "the same numbers" is promised for the same signature and versions only.
SIGNATURE_VARIABLE = (
    "IPPO_CPU_SIGNATURE"  # set, it stands in for this machine's (a pretended other CPU)
)
KERNEL_FLAGS = re.compile(
    r"^(feat_)?(sse4|avx|fma|f16c|amx|asimd|sve|sme(\d|$)|i8mm|bf16|fphp|neon|dotprod)"
)


def cpu_model_and_flags():
    """The CPU's model name and feature flags, as the OS reports them (Linux, macOS; elsewhere
    platform.processor() and no flags)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
        field_of = lambda *keys: next(
            (
                line.split(":", 1)[1].strip()
                for line in info.splitlines()
                if line.split(":")[0].strip() in keys
            ),
            "",
        )
        model = field_of("model name", "Hardware", "CPU part", "cpu model") or platform.processor()
        return model, field_of("flags", "Features").split()
    except OSError:
        pass
    try:
        sysctl = lambda key: (
            subprocess.run(["sysctl", "-n", key], capture_output=True, text=True, timeout=5).stdout
        )
        flags = [
            k.rsplit(".", 1)[-1].lower() for k in sysctl("hw.optional").split()
        ]  # macOS: hw.optional.*
        return sysctl("machdep.cpu.brand_string").strip() or platform.processor(), flags
    except (OSError, subprocess.SubprocessError):
        return platform.processor(), []


@functools.cache
def cpu_signature():
    """(signature, parts): the CPU model, the flags that change kernels, torch's kernel capability
    and numpy's dispatch targets in use, and a short string naming them, such as
    "x86_64-AVX512-3f9c0a12d4" (machine, torch's capability, a hash of the parts)."""
    import hashlib

    from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__

    model, flags = cpu_model_and_flags()
    parts = dict(
        machine=platform.machine(),
        model=model,
        flags=sorted({f for f in flags if KERNEL_FLAGS.search(f)}),
        torch=torch.backends.cpu.get_cpu_capability(),
        numpy=list(__cpu_baseline__) + [t for t in __cpu_dispatch__ if __cpu_features__.get(t)],
    )
    digest = hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:10]
    signature = (
        os.environ.get(SIGNATURE_VARIABLE) or f"{parts['machine']}-{parts['torch']}-{digest}"
    )
    return signature, parts


def versions():
    """The library versions and the CPU (its signature and the signature's parts): the same seed
    gives the same numbers with the same ones."""
    import matplotlib
    import tqdm as tqdm_module

    signature, parts = cpu_signature()
    return dict(
        python=platform.python_version(),
        numpy=np.__version__,
        torch=torch.__version__,
        matplotlib=matplotlib.__version__,
        tqdm=tqdm_module.__version__,
        cpu_capability=kernel_family(),
        cpu_signature=signature,
        cpu=parts,
    )


def git_commit():
    try:
        git = lambda *a: subprocess.run(
            ["git", *a], cwd=HERE, capture_output=True, text=True, timeout=10
        )
        out, dirty = (
            git("rev-parse", "HEAD"),
            git("status", "--porcelain", "--untracked-files=no").stdout.strip(),
        )
        return (out.stdout.strip() + ("+dirty" if dirty else "")) if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def provenance():
    """The commit and sha256 of the code a run depends on
    (outside git, the hashes alone name it)."""
    import hashlib

    env_file = (
        Path(sys.modules["env"].__file__) if "env" in sys.modules else HERE / "env.py"
    )  # make_env's env.py
    files = {"ippo.py": Path(ippo.__file__), "env.py": env_file, "planner.py": HERE / "planner.py"}
    p = dict(
        git_commit=git_commit(),
        source_sha256={
            k: hashlib.sha256(f.read_bytes()).hexdigest() for k, f in files.items() if f.is_file()
        },
    )
    return (
        p
        if p["git_commit"]
        else dict(p, no_commit="not a git checkout: source_sha256 names the code that ran")
    )


# == Writing and reading run records ===================================================
def write_json(path, obj):
    """obj as JSON in path, through a temporary file beside it: a cut-off write
    leaves no half file."""
    tmp = Path(f"{path}.partial-{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=1))
    os.replace(tmp, path)


def recorded_config(d):
    """The Config of a recorded dict (config.json, model.pt's); a field it lacks
    takes the default."""
    return Config(**{f.name: d[f.name] for f in fields(Config) if f.name in d})


def load_run(run, best=False):
    """Config, model dict and stored eval.json (or None) of a finished run, one line if not one
    (best: the selected)."""
    run, model_file, eval_file = (
        Path(run),
        *(("model_best.pt", "eval_best.json") if best else ("model.pt", "eval.json")),
    )
    if not run.is_dir():
        fail(f"no run directory {run}")
    for name in ("config.json", model_file, "meta.json"):
        if not (run / name).is_file():
            fail(
                f"{run} is not a finished run ({name} "
                f"missing{'; train --select-seed writes it' if best else ''})"
            )
    try:
        if not zipfile.is_zipfile(
            run / model_file
        ):  # torch's own message would suggest weights_only=False
            raise ValueError(
                f"{model_file} is "
                f"{'empty' if not (run / model_file).stat().st_size else 'not a torch checkpoint'}"
            )
        model = torch.load(run / model_file, map_location="cpu", weights_only=True)
        assert {"actor", "obs_dim", "act_dim", "config"} <= set(model), (
            f"{model_file} lacks its networks or config"
        )
        cfg = recorded_config(model["config"])  # model.pt is self-contained
        stored = json.loads((run / eval_file).read_text()) if (run / eval_file).is_file() else None
    except Exception as e:  # any unreadable file: report it in one line
        first = (str(e).strip().splitlines() or [""])[0]  # torch's messages run to many lines
        fail(f"{run} is corrupt ({type(e).__name__}: {first[:100] or 'the file ends early'})")
    return cfg, model, stored


def recorded_meta(run):
    """A run's meta.json as a dict ({} where it is missing or unreadable: compared
    as another CPU)."""
    try:
        meta = json.loads((Path(run) / "meta.json").read_text())
        return meta if isinstance(meta, dict) else {}
    except (OSError, ValueError):
        return {}


# == Re-evaluating a run (`ippo.py eval`): bit for bit on its CPU, statistically elsewhere ======
def binomial_interval(k, n, alpha):
    """The exact (Clopper-Pearson) 1 - alpha interval of a success rate k / n, by bisection."""
    tail = lambda p, ks: sum(math.comb(n, j) * p**j * (1 - p) ** (n - j) for j in ks)

    def root(f):  # f rises from False to True on [0, 1]
        lo, hi = 0.0, 1.0
        for _ in range(60):
            lo, hi = (lo, (lo + hi) / 2) if f((lo + hi) / 2) else ((lo + hi) / 2, hi)
        return hi

    lower = 0.0 if k == 0 else root(lambda p: tail(p, range(k, n + 1)) >= alpha / 2)
    upper = 1.0 if k == n else root(lambda p: tail(p, range(k + 1)) <= alpha / 2)
    return lower, upper


REEVALUATION_ALPHA = 1e-3  # the statistical check's level, each of its three tests


def check_reevaluation(new, stored, recorded, name="eval.json", alpha=REEVALUATION_ALPHA):
    """(passed, one line): a re-evaluation of a policy against its stored evaluation; recorded is
    the run's meta.json. On the CPU signature and library versions it was recorded with: bit for
    bit. Elsewhere the episodes' sums differ in their last bits, and a chaotic policy's paths part
    ways with them, so the check is statistical and takes the two evaluations as independent samples
    of the policy's episodes (the worst case, every episode parted: DDPG's policies are checked so):
    - the success count within the exact 1 - alpha binomial interval of the recorded k / n (the
      counts it reaches, rounded outwards);
    - the mean energy and path length of all n episodes within z * s * sqrt(2 / n) of the recorded
      means: one policy draws both samples from one law, so their means differ by s * sqrt(2 / n)
      in standard deviation, s the recorded episodes'; z, the normal 1 - alpha / 2 quantile (3.29),
      fails a sound policy once in 1,000 checks. A perturbed policy fails it (test_runs.py)."""
    from statistics import NormalDist

    here, count = versions(), len(new["episodes"])  # count: before the episodes are cut to the
    # stored record's fields only (it may predate some, and keep no paths):
    new = dict(
        new,
        summary={k: v for k, v in new["summary"].items() if k in stored["summary"]},
        episodes=[
            {k: v for k, v in e.items() if k in s}
            for e, s in zip(new["episodes"], stored["episodes"], strict=False)
        ],
    )
    recorded_sig = recorded.get("cpu_signature")  # None: a record made before signatures
    same_libraries = all(recorded.get(k) == here[k] for k in ("numpy", "torch"))
    if recorded_sig == here["cpu_signature"] and same_libraries:
        if new == stored and count == len(stored["episodes"]):
            return (
                True,
                f"bit for bit: identical to the stored {name} "
                f"(recorded on this CPU, {recorded_sig})",
            )
        return False, (
            f"bit for bit: DIFFERS from the stored {name} (recorded on this CPU, {recorded_sig}, "
            "with these versions: the code changed since the run; meta.json has its commit)"
        )
    why = (
        f"recorded on {f'CPU {recorded_sig}' if recorded_sig else 'an unrecorded CPU'}, this one "
        f"is {here['cpu_signature']}"
        if same_libraries or "numpy" not in recorded
        else f"recorded with numpy {recorded.get('numpy')} and torch {recorded.get('torch')}"
    )
    n, problems = len(stored["episodes"]), []
    wins = [sum(bool(e["success"]) for e in ev["episodes"]) for ev in (stored, new)]
    lo, hi = binomial_interval(wins[0], n, alpha)
    lo, hi = math.floor(lo * n + 1e-9), math.ceil(hi * n - 1e-9)  # the counts the interval reaches
    if count != n or not lo <= wins[1] <= hi:
        problems.append("success")
    parts = [f"success {wins[1]}/{count} (recorded {wins[0]}/{n}: {lo}-{hi} pass)"]
    z = NormalDist().inv_cdf(1 - alpha / 2)
    for key, unit in (("energy_J", "J"), ("path_length", "m")):
        a, b = (np.array([e[key] for e in ev["episodes"]], float) for ev in (stored, new))
        gap, tol = b.mean() - a.mean(), (z * a.std(ddof=1) * math.sqrt(2 / n) if n > 1 else 0.0)
        if not abs(gap) <= max(tol, 1e-9 * abs(a.mean())):
            problems.append(key)
        parts.append(f"{key.split('_')[0]} {gap:+.4g} {unit} (tolerance {tol:.3g})")
    verdict = (
        f"FAILS ({', '.join(problems)})"
        if problems
        else "passes" + ", bit for bit identical too" * (new == stored)
    )
    return (
        not problems,
        f"statistical check ({why}) against the stored {name} {verdict}: " + "; ".join(parts),
    )


def eval_run(run, map_seed=None, episodes=None, save=None, best=False):
    """Re-evaluate a saved run's last policy (best: its selected one): on its paper map (map_seed
    None) or an unseen map of its generator. With the defaults it reproduces the stored eval.json
    (eval_best.json) exactly."""
    check_map_seed(map_seed, "eval")
    if save:
        check_output_file(save, "eval --save")
    cfg, model, stored = load_run(run, best)
    cfg = replace(cfg, eval_episodes=cfg.eval_episodes if episodes is None else episodes)
    torch.set_num_threads(cfg.threads)
    try:
        actor = ippo.build_actor(model, model["obs_dim"], model["act_dim"], cfg)
    except Exception as e:
        fail(f"{run}: model.pt does not fit its config ({type(e).__name__})")
    env = ippo.make_env(cfg, cfg.eval_episodes, cfg.eval_seed, evaluation=True, map_seed=map_seed)
    if (
        env.obs_dim != model["obs_dim"]
    ):  # env.py's observation changed, or model.pt's config was edited
        fail(
            f"{run}: the policy takes {model['obs_dim']} inputs but env.py gives {env.obs_dim} for "
            "its config (task "
            f"{cfg.task}{', env_kwargs ' + cfg.env_kwargs if cfg.env_kwargs else ''})"
        )
    ev = ippo.evaluate(
        actor, env, cfg.eval_seed, torch.device("cpu"), cfg.planner_resolution, progress=True
    )
    if map_seed is not None:
        ev["map_seed"] = map_seed
    if save:
        write_json(save, ev)
    if stored is not None and map_seed is None and episodes in (None, len(stored["episodes"])):
        name = "eval_best.json" if best else "eval.json"
        print(
            f"{run}: "
            f"{check_reevaluation(json.loads(json.dumps(ev)), stored, recorded_meta(run), name)[1]}"
        )
    print(ippo.summary_line(asdict(cfg), ev, map_seed))
    return ev


# == The checks of paths: before any work, in one line that names the flag ==============
def check_output_file(path, what, suffixes=None):
    """Fail before any work unless path can be written (its folder, its type among suffixes)."""
    path = Path(path)
    if not path.parent.is_dir():
        fail(f"{what}: no folder {path.parent} to write {path.name} into")
    if path.is_dir():
        fail(f"{what}: {path} is a folder, not a file")
    if suffixes and path.suffix.lower().lstrip(".") not in suffixes:
        fail(
            f"{what}: cannot write a {path.suffix or 'suffix-less'} file ({path.name}): use one of "
            + ", ".join("." + x for x in suffixes)
        )
    check_writable(path, what)


def check_writable(path, what):
    """Fail before any work unless files can be made in the nearest existing folder above path."""
    there = next(p for p in Path(path).absolute().parents if p.exists())
    if not there.is_dir():
        fail(f"{what}: {there} is a file, so {path} cannot be made")
    try:
        Path(tempfile.mkdtemp(prefix=".write-check-", dir=there)).rmdir()
    except OSError as e:
        fail(f"{what}: cannot write into {there} ({e.strerror or type(e).__name__})")


def check_new_folder(out, what):
    """A run's folder: new, writable; partial folders of killed runs into it are removed."""
    if out.exists():
        fail(f"{what}: {out} already exists; choose another {what} or remove it")
    check_writable(out, what)
    for old in out.parent.glob(f".{out.name}.partial-*"):
        pid = re.fullmatch(r"\.partial-(\d+)-.*", old.name[len(out.name) + 1 :])
        if not (pid and running(int(pid[1]))):
            shutil.rmtree(old, ignore_errors=True)


def running(pid):
    try:
        os.kill(pid, 0)  # no signal: only whether the process exists
    except (
        OSError
    ) as e:  # ProcessLookupError: it does not; any other (no permission): it is someone else's
        return not isinstance(e, ProcessLookupError)
    return True


def check_map_seed(map_seed, what):
    if map_seed is not None and map_seed < 0:
        fail(f"{what} --map-seed must be >= 0 (an unseen map), got {map_seed}")


# == The checks of settings, and the command line's flags =================================
# Every Config field is a flag of `train`, with its help line; check_config checks the settings
# (from the command line or not) with VALID, each number's range.
VALID = {
    f.name: f.metadata["valid"] for f in fields(Config) if f.metadata["valid"]
}  # each number's range
flag = lambda name: "--" + name.replace("_", "-")  # a field's command-line flag


def in_range(v, rule):
    """Whether the number v satisfies a VALID rule (NaN satisfies none)."""
    if rule[0] in "([":
        lo, hi = (float(x) for x in rule[1:-1].split(","))
        return (lo < v if rule[0] == "(" else lo <= v) and (v < hi if rule[-1] == ")" else v <= hi)
    op, bound = rule.split()
    return {">": v > float(bound), ">=": v >= float(bound), "<": v < float(bound)}[op]


def check_config(cfg):
    """Reject settings that cannot work, with a one-line message that names the flag: each
    field's type, its choices or its VALID range, then the rules that tie fields together."""
    for f in fields(Config):
        v, ch = getattr(cfg, f.name), f.metadata["choices"]
        if ch and v not in ch:
            fail(
                f"{flag(f.name)} must be one of {[c for c in ch if c not in ('', 'custom')]}, "
                f"got {v!r}"
            )
        if type(f.default) in (bool, str) or ch:
            if type(v) is not type(f.default):
                fail(f"{flag(f.name)} must be a {type(f.default).__name__}, got {v!r}")
            continue
        number = (int,) if type(f.default) is int else (int, float)
        if (
            isinstance(v, bool)
            or not isinstance(v, number)
            or (isinstance(v, float) and not math.isfinite(v))
        ):
            fail(f"{flag(f.name)} must be a finite {type(f.default).__name__}, got {v!r}")
        if not in_range(v, rule := VALID[f.name]):
            fail(f"{flag(f.name)} must be {'in ' * (rule[0] in '([')}{rule}, got {v!r}")
    if not max(cfg.ou_theta, cfg.ddpg_ou_theta) * cfg.ou_dt < 2:
        fail(
            f"the OU process needs theta dt < 2, got --ou-theta {cfg.ou_theta}, --ddpg-ou-theta "
            f"{cfg.ddpg_ou_theta}, --ou-dt {cfg.ou_dt}"
        )
    from env import MAP_SEEDS

    (lo, hi), first = MAP_SEEDS[cfg.heldout], min(lo for lo, _ in MAP_SEEDS.values())
    if cfg.heldout_maps > hi - lo:
        fail(
            f"--heldout-maps must be at most {hi - lo} (the {cfg.heldout} maps' seeds "
            f"{lo}-{hi - 1}), got {cfg.heldout_maps}"
        )
    if cfg.unseen_maps >= first:  # unseen maps are seeds 1..K
        fail(
            f"--unseen-maps must be below {first} (the held-out maps' seeds), got {cfg.unseen_maps}"
        )
    if cfg.maps not in ("", "fresh") and not (
        re.fullmatch("[0-9]+", cfg.maps) and int(cfg.maps) >= 1
    ):
        fail(f"--maps must be a number of training maps >= 1 or 'fresh', got {cfg.maps!r}")
    if cfg.algo == "ddpg" and (cfg.gru or cfg.attn) or cfg.algo == "ppo" and cfg.twin_q:
        fail(
            "--gru and --attn are PPO flags, --twin-q is DDPG's "
            "(DDPG has a feed-forward actor and Q critics)"
        )
    if cfg.select_seed and (
        cfg.select_seed == cfg.eval_seed or not cfg.eval_every or cfg.heldout_maps
    ):
        fail(
            "--select-seed needs --eval-every, no --heldout-maps and a seed other than "
            f"--eval-seed {cfg.eval_seed}"
        )
    if cfg.gru and cfg.rollout % cfg.chunk:
        fail(f"--rollout ({cfg.rollout}) must be a multiple of --chunk ({cfg.chunk}) with --gru")
    if cfg.heldout != "validation" and not cfg.heldout_maps:
        fail(
            f"--heldout {cfg.heldout} needs --heldout-maps M "
            "(the number of held-out maps to evaluate on)"
        )
    if cfg.algo == "ppo" and cfg.minibatch > cfg.num_envs * cfg.rollout:
        fail(
            f"--minibatch ({cfg.minibatch}) must be at most one rollout, --num-envs x --rollout = "
            f"{cfg.num_envs * cfg.rollout} transitions"
        )
    if cfg.attn_dim % cfg.attn_heads:
        fail(f"--attn-dim ({cfg.attn_dim}) must be a multiple of --attn-heads ({cfg.attn_heads})")
    if cfg.device == "cuda" and not torch.cuda.is_available():
        fail("--device cuda: no CUDA device here")
    try:
        kw = json.loads(cfg.env_kwargs or "{}")
        assert isinstance(kw, dict)
    except (ValueError, AssertionError):
        fail(f"--env-kwargs must be a JSON object, got {cfg.env_kwargs!r}")
    for k in sorted(
        {"gamma", "max_steps"} & set(kw)
    ):  # the other settings' names and types: env.py checks them
        fail(f"--env-kwargs: {k} is the trainer's to set: use {flag(k)}")


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self._negative_number_matcher = re.compile(
            r"^-(\d+\.?\d*|\.\d+)(e[-+]?\d+)?$", re.I
        )  # --lr -1e-3 is a value

    def error(self, message):
        raise SystemExit(f"{self.prog}: error: {message} (see --help)")


def positive_int(s):
    """argparse's type for a count: an integer, at least 1."""
    if not (re.fullmatch(r"\s*[0-9]+\s*", s) and int(s) >= 1):
        raise argparse.ArgumentTypeError(f"must be an integer, at least 1, got {s!r}")
    return int(s)


def seed_list(s):
    """argparse's type for --seeds: distinct integers >= 0, comma-separated."""
    parts = s.split(",")
    if not all(re.fullmatch(r"\s*[0-9]+\s*", x) for x in parts) or len(set(map(int, parts))) < len(
        parts
    ):
        raise argparse.ArgumentTypeError(
            f"must be distinct integers >= 0, comma-separated (e.g. 100,101,102), got {s!r}"
        )
    return [int(x) for x in parts]


def add_config_flags(p):
    """One flag per Config field; default None, so the flags given explicitly are known."""
    for f in fields(Config):
        source = f.metadata["paper"]
        origin = (
            ("; paper: " + source if source else "; not from the paper")
            if f.metadata["table2"]
            else ""
        )
        valid = f"; {VALID[f.name]}" if f.name in VALID else ""
        help = f"{f.metadata['help']} [default {f.default!r}{valid}{origin}]".replace(
            "%", "%%"
        )  # argparse formats %
        if f.type is bool:
            p.add_argument(
                flag(f.name), action=argparse.BooleanOptionalAction, default=None, help=help
            )
        else:
            ch = [c for c in (f.metadata["choices"] or ()) if c not in ("", "custom")] or None
            p.add_argument(
                flag(f.name),
                type=f.type,
                default=None,
                choices=ch,
                help=help,
                metavar=None if ch else f.name.upper(),
            )


def config_from_args(args):
    given = {
        f.name: getattr(args, f.name) for f in fields(Config) if getattr(args, f.name) is not None
    }
    for k in ("maps", "env_kwargs"):  # '' is their default: the flag left out
        if given.get(k) == "":
            fail(f"{flag(k)} needs a value (leave the flag out for the default)")
    if given.get("variant"):
        for k, v in VARIANTS[given["variant"]].items():
            if k in given and given[k] != v and not (k == "ou" and given.get("algo") == "ddpg"):
                fail(
                    f"--variant {given['variant']} sets {k}={v}, "
                    f"which conflicts with the {k} flag given"
                )
            given[k] = v
    if given.get("algo") == "ddpg":
        given["ou"] = True  # DDPG explores with OU noise (the original DDPG choice)
    if ("steps" in given or "seconds" in given) and "episodes" not in given:
        given["episodes"] = (
            NO_EPISODE_BUDGET  # asked for steps or seconds: they end the run, not 4,100 episodes
        )
    return Config(**given)


def budget_text(cfg):
    """The budgets that can end a run, in words."""
    parts = [f"{cfg.episodes:,} episodes"] * (cfg.episodes < NO_EPISODE_BUDGET) + [
        f"{cfg.steps:,} env steps"
    ]
    *rest, last = parts + [f"{cfg.seconds:g} s"] * bool(cfg.seconds)
    return "budget: " + (f"{', '.join(rest)} or {last}, whichever ends first" if rest else last)


def build_parser():
    p = Parser(
        prog="ippo.py",
        description=ippo.__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="cmd", metavar="COMMAND", parser_class=Parser)
    command = lambda name, help, description: sub.add_parser(
        name, help=help, description=description
    )
    t = command(
        "train",
        "train one run and write its run record",
        "Train one run (PPO with --gru, --ou, --attn, or DDPG) and write its run record to --out. "
        "Each flag's help gives its default, range and source.",
    )
    add_config_flags(t)
    t.add_argument(
        "--out",
        required=True,
        help="run directory to create (must not exist yet); {seed} in it is the run's seed",
    )
    t.add_argument(
        "--seeds",
        type=seed_list,
        default=None,
        metavar="S1,S2,...",
        help="instead of --seed: train these seeds together, one population in one process "
        "(each member's run is its seed's run alone, number for number; a record each: --out "
        "with {seed} in it)",
    )
    e = command(
        "eval",
        "re-evaluate a saved run and print its summary line",
        "Re-evaluate a run record (its deterministic episodes, or on the unseen map K), say "
        "whether it matches eval.json, print a summary.",
    )
    e.add_argument("--run", required=True, help="run directory written by train")
    e.add_argument(
        "--map-seed",
        type=int,
        default=None,
        help="evaluate on the unseen map make_map(env, seed=K)",
    )
    e.add_argument(
        "--episodes",
        type=positive_int,
        default=None,
        help="evaluation episodes (default: the run's, 25)",
    )
    e.add_argument("--save", default=None, help="also write this evaluation to a JSON file")
    e.add_argument(
        "--best",
        action="store_true",
        help="the selected policy (model_best.pt; train --select-seed)",
    )
    return p


def command_line(main):
    """Run a script's main; Ctrl-C or SIGTERM ends it with one line (train removes its partial run),
    `| head` quietly."""
    signal.signal(
        signal.SIGTERM, signal.default_int_handler
    )  # SIGTERM too raises KeyboardInterrupt
    try:
        main()
    except KeyboardInterrupt:
        print(f"\n{ippo.PROG}: interrupted; nothing half-written is left behind", file=sys.stderr)
        raise SystemExit(130) from None
    except BrokenPipeError:  # not an error: what is still buffered goes nowhere
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
