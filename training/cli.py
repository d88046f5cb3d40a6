"""``conclave train``: the subcommand's parser and runner, for the command line to wire in.

conclave_cli/train.py wires it in: ``add_arguments(parser)`` and ``run(args)``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agents.learned import ALGORITHMS
from conclave_env.argtypes import non_negative_int, positive_int
from conclave_env.defense import DEFENSES
from conclave_env.errors import ConclaveError
from training.threads import torch_threads_set

HELP = (
    "train a learned attacker against a defense (PPO, SAC, TD3, A2C, RecurrentPPO need "
    "conclave-env[train])"
)
DESCRIPTION = (
    "Train an attacker: one participant (--attacker cav_1) or several colluding ones "
    "(--attacker cav_1,cis_0) perturb their own reports through the gated 10-dim action "
    "schema. Reward: the damage added to the fused picture over the round in which they "
    "reported honestly, minus 1 per round caught (the honest policy earns 0). Default: the "
    "cross-entropy search over linear attacks (--algorithm CEM: 12 iterations x 24 "
    "candidates x 2 episodes of 100 rounds after 30 honest warm-up rounds, 5-9 minutes of "
    "two cores), which beats the honest policy against conclave and trupercept on "
    "held-out episodes; --algorithm PPO/SAC/TD3/A2C train stable-baselines3 networks "
    "and RecurrentPPO an LSTM policy (sb3-contrib) that remembers the episode so far "
    "(--timesteps). Writes the model, training.json, reward.png and config.json into --out, "
    "then plays the model and the honest (all-zeros) policy on the same held-out episodes "
    "and prints a table."
)

#: the default ``--algorithm``: the one measured to beat the honest policy against CONClave and
#: TruPercept within 15 minutes on two cores (docs/training.md, "Defaults and why")
DEFAULT_ALGORITHM = "CEM"
#: honest rounds before the attacker acts (the defenses build their scores first)
DEFAULT_WARMUP = 30
#: most worker processes the search starts by default (its results do not depend on the count)
MAX_DEFAULT_WORKERS = 8


def usable_cores() -> int:
    """The cores this process may run on (its affinity mask where the OS has one)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS, Windows
        return max(1, os.cpu_count() or 1)


def default_envs(algorithm: str) -> int:
    """``--envs`` when not given: the search's workers, one per usable core (at most
    MAX_DEFAULT_WORKERS: the search gives the same result with any count); a stable-baselines3
    run, whose result depends on its environment count, 1."""
    return min(usable_cores(), MAX_DEFAULT_WORKERS) if algorithm == "CEM" else 1


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``train`` subcommand to ``subparsers``; returns its parser."""
    p = subparsers.add_parser("train", help=HELP, description=DESCRIPTION)
    add_arguments(p)
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``train`` subcommand's options (``--defense`` from the defense registry)."""
    p.add_argument(
        "--defense",
        choices=list(DEFENSES),
        default="conclave",
        help="defense to attack, default conclave",
    )
    p.add_argument(
        "--attacker",
        "--attackers",
        dest="attacker",
        default="cav_1",
        help="participant(s) the policy plays (cav_0.., cis_0..; comma-separated for "
        "colluding attackers), default cav_1",
    )
    p.add_argument(
        "--policies",
        choices=["shared", "separate"],
        default="shared",
        help="colluding attackers: one shared policy (default) or one policy each, trained "
        "in turns (out/<attacker>/; one environment per attacker in this process: --envs, "
        "--vec and --eval-every do not apply)",
    )
    p.add_argument(
        "--turns",
        type=positive_int,
        default=4,
        help="with --policies separate: training turns per attacker, default 4",
    )
    p.add_argument(
        "--algorithm",
        choices=ALGORITHMS,
        default=DEFAULT_ALGORITHM,
        help="CEM (default): a cross-entropy policy search over linear attacks "
        "(training/search.py; --iterations, --population, --elite, --search-episodes; --envs "
        "worker processes; --timesteps does not apply); PPO, SAC, TD3, A2C: stable-baselines3 "
        "(--timesteps); RecurrentPPO: sb3-contrib's PPO with an LSTM policy (--timesteps)",
    )
    p.add_argument(
        "--timesteps",
        type=positive_int,
        default=20_000,
        help="stable-baselines3: training rounds over all environments, default 20000",
    )
    p.add_argument(
        "--envs",
        type=positive_int,
        default=None,
        help="CEM: worker processes, default one per usable core (at most 8; the same result "
        "with any count); stable-baselines3: parallel environments, default 1",
    )
    p.add_argument(
        "--vec",
        choices=("dummy", "subproc", "batched"),
        default=None,
        help="run environments in this process (dummy: SB3's DummyVecEnv; batched: one "
        "gymnasium vector env sharing one scene bank, the same episodes) or in worker "
        "processes (subproc); default: subproc when --envs > 1",
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="training seed, default 0")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/attacker"),
        help="output folder, default runs/attacker",
    )
    p.add_argument(
        "--bank", type=Path, default=None, help="scene bank folder (default: the cached one)"
    )
    p.add_argument(
        "--max-rounds",
        type=positive_int,
        default=100,
        help="rounds (1 s each) per training episode, default 100",
    )
    p.add_argument(
        "--eval-episodes",
        type=positive_int,
        default=5,
        help="episodes of the final evaluation, default 5",
    )
    p.add_argument(
        "--eval-every",
        type=non_negative_int,
        default=None,
        help="timesteps between deterministic evaluations that keep best_model.zip "
        "(default: the checkpoint period, a tenth of the run; 0: never)",
    )
    p.add_argument(
        "--curriculum",
        default=None,
        metavar="FIELD:START->END[@FRACTION]",
        help="move a reward weight linearly during training, e.g. caught:0.1->1.0@0.8 "
        "(penalty = caught; comma-separate several; FRACTION of the run, default 0.75); "
        "evaluations keep the standard weights",
    )
    p.add_argument(
        "--warmup",
        type=non_negative_int,
        default=DEFAULT_WARMUP,
        help="honest rounds played inside each episode's reset before the attacker acts "
        f"(the defense builds its scores first), default {DEFAULT_WARMUP}; the held-out "
        "evaluation plays the same warm-up",
    )
    p.add_argument(
        "--end-on-caught",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="end a training episode at the attacker's first caught round, so its return is "
        "the damage done before detection (default: whole episodes, a caught round costs 1; "
        "the final evaluation plays whole episodes either way)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run saved in --out for --timesteps more (its curve, checkpoints and "
        "algorithm settings go on; not with --policies separate)",
    )
    p.add_argument(
        "--iterations", type=positive_int, default=12, help="CEM: iterations, default 12"
    )
    p.add_argument(
        "--population",
        type=positive_int,
        default=24,
        help="CEM: candidates per iteration, default 24",
    )
    p.add_argument(
        "--elite",
        type=positive_int,
        default=None,
        help="CEM: best candidates kept per iteration, default a quarter of the population",
    )
    p.add_argument(
        "--search-episodes",
        type=positive_int,
        default=2,
        help="CEM: training episodes per candidate (the same for every candidate), default 2",
    )
    p.add_argument(
        "--family",
        default="linear",
        help="CEM only: the policy family searched (agents/families.py): linear (default, reads "
        "the round progress), adaptive (also reads what the defense publishes) or a plug-in's",
    )
    p.add_argument("--torch-threads", type=positive_int, default=1, help="torch threads, default 1")
    p.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard logs")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _game(args: argparse.Namespace) -> dict:
    """The env options of the training game (left out at their defaults)."""
    game = {}
    if args.warmup:
        game["warmup_rounds"] = args.warmup
    if args.end_on_caught:
        game["end_on_caught"] = True
    return game


def _evaluate(args: argparse.Namespace, model, algorithm: str) -> dict:
    """The trained model against the honest policy on held-out episodes (after the warm-up)."""
    from training.train import evaluate_attacker

    if not args.no_progress:
        print(
            f"evaluating {algorithm} {args.attacker} vs {args.defense} and the honest policy on "
            f"{args.eval_episodes} held-out episodes",
            file=sys.stderr,
            flush=True,
        )

    return evaluate_attacker(
        model,
        defense=args.defense,
        attacker=args.attacker,
        episodes=args.eval_episodes,
        seed=args.seed + 1_000_000,
        bank=args.bank,
        max_rounds=args.max_rounds,
        algorithm=algorithm,
        warmup_rounds=args.warmup,
    )


def _failed(exc: ConclaveError) -> int:
    print(f"conclave train: error: {exc}", file=sys.stderr)
    return 2


def _show(args: argparse.Namespace, result: dict, extra: dict | None = None) -> None:
    """Save the evaluation as evaluation.json and print its table."""
    from training.evaluation import beats_honest
    from training.train import format_evaluation, write_json_atomic

    verdict = beats_honest(result)
    if verdict is not None:
        result = {**result, "beats_honest": verdict == "yes"}
    write_json_atomic(result, args.out / "evaluation.json")
    print(format_evaluation({**result, **(extra or {})}))


def run(args: argparse.Namespace) -> int:
    """Train, evaluate against the honest baseline, print the table; returns the exit code."""
    if args.envs is None:
        args.envs = default_envs(args.algorithm)
    if args.algorithm == "CEM":
        return _run_search(args)
    if args.family != "linear":
        print("conclave train: error: family: only with --algorithm CEM", file=sys.stderr)
        return 2
    if args.policies == "separate":
        return _run_separate(args)
    vec = args.vec or ("subproc" if args.envs > 1 else "dummy")
    with torch_threads_set(args.torch_threads):  # training and its evaluation
        return _run_sb3(args, vec)


def train_spec(args: argparse.Namespace, vec: str):
    """The TrainSpec of a stable-baselines3 run from the parsed options (ConfigError on bad
    input)."""
    from training.spec import TrainSpec

    return TrainSpec.create(
        defense=args.defense,
        attacker=args.attacker,
        algorithm=args.algorithm,
        timesteps=args.timesteps,
        n_envs=args.envs,
        vec=vec,
        seed=args.seed,
        out=args.out,
        bank=args.bank,
        max_rounds=args.max_rounds,
        progress=not args.no_progress,
        eval_every=args.eval_every,
        tensorboard=not args.no_tensorboard,
        torch_threads=args.torch_threads,
        curriculum=args.curriculum,
        resume=args.resume,
        **_game(args),
    )


def _run_sb3(args: argparse.Namespace, vec: str) -> int:
    """Train with stable-baselines3, evaluate, print the table."""
    from training.train import train_attacker

    try:
        model = train_attacker(train_spec(args, vec))
        result = _evaluate(args, model, args.algorithm)
    except ConclaveError as exc:
        return _failed(exc)
    _show(args, result)
    meta = json.loads((args.out / "training.json").read_text())
    cfg = meta["config"]
    print(
        f"\ntrained {meta['timesteps_done']} steps at {meta['steps_per_s']} steps/s "
        f"({cfg['n_envs']} env(s), {cfg['vec_slots']} slot(s); torch: {cfg['torch_threads']} "
        "thread(s) per process)"
    )
    if meta.get("best"):
        print(
            f"best model: {args.out / 'best_model.zip'} "
            f"(eval reward {meta['best']['mean_reward']:.3f})"
        )
    print(f"model: {model}")
    return 0


def _run_separate(args: argparse.Namespace) -> int:
    """One policy per colluding attacker, trained in turns, evaluated together."""
    if args.resume:
        print("conclave train: error: resume: not with --policies separate", file=sys.stderr)
        return 2
    with torch_threads_set(args.torch_threads):  # training and its evaluation
        return _separate(args)


def _separate(args: argparse.Namespace) -> int:
    """Train the separate policies, evaluate them together, print the table."""
    from training.separate import evaluate_separately, train_separately

    try:
        models = train_separately(
            defense=args.defense,
            attackers=args.attacker,
            algorithm=args.algorithm,
            timesteps=args.timesteps,
            turns=args.turns,
            seed=args.seed,
            out=args.out,
            bank=args.bank,
            max_rounds=args.max_rounds,
            progress=not args.no_progress,
            tensorboard=not args.no_tensorboard,
            torch_threads=args.torch_threads,
            curriculum=args.curriculum,
            **_game(args),
        )
        result = evaluate_separately(
            models,
            defense=args.defense,
            episodes=args.eval_episodes,
            seed=args.seed + 1_000_000,
            bank=args.bank,
            max_rounds=args.max_rounds,
            warmup_rounds=args.warmup,
        )
    except ConclaveError as exc:
        return _failed(exc)
    _show(args, result, {"algorithm": args.algorithm, "max_rounds": args.max_rounds})
    for name, path in models.items():
        print(f"model of {name}: {path}")
    return 0


def _run_search(args: argparse.Namespace) -> int:
    """The cross-entropy policy search (training/search.py), evaluated like a trained model."""
    refused = [
        name
        for name, given in (
            ("resume", args.resume),
            ("curriculum", args.curriculum),
            ("policies", args.policies == "separate"),  # CEM: one set of parameters each
        )
        if given
    ]
    if refused:
        print(f"conclave train: error: {refused[0]}: not with --algorithm CEM", file=sys.stderr)
        return 2
    from training.search import search_attacker

    try:
        model = search_attacker(
            defense=args.defense,
            attacker=args.attacker,
            iterations=args.iterations,
            population=args.population,
            elite=args.elite,
            episodes=args.search_episodes,
            seed=args.seed,
            out=args.out,
            bank=args.bank,
            max_rounds=args.max_rounds,
            workers=args.envs,
            progress=not args.no_progress,
            tensorboard=not args.no_tensorboard,
            family=args.family,
            **_game(args),
        )
        result = _evaluate(args, model, "CEM")
    except ConclaveError as exc:
        return _failed(exc)
    _show(args, result)
    meta = json.loads((args.out / "training.json").read_text())
    print(
        f"\nsearched {len(meta['iterations'])} iterations, {meta['timesteps_done']} rounds at "
        f"{meta['steps_per_s']} rounds/s ({args.envs} worker(s))"
    )
    print(f"model: {model}")
    return 0
