"""``conclave attack``: attack discovery. Which attackers hurt the fused picture, and unseen?

On the same episode seeds and scenes, every defense plays against every attacker ("player"):
honest, random (uniform raw actions), each fault E1-E14 at its severities (a fault from
``attacks.make`` on the target from t = 0), each scripted attacker of agents/scripted.py at
its severities (acting through actions), and any learned models given (each twice: acting
deterministically, and sampling its actions, ``-sampled``; a CEM model, deterministic, once).
``target`` may name several participants: every fault, scripted attacker and random player
then acts on all of them (a fault with nothing to act on at one of them, a lidar fault at a
camera-only CIS, acts at the others). Per episode it
measures, for the target:

- damage per round: the round's fused picture against the honest player's on the same seed
  and defense (conclave_env/env/outcome.py, ``counterfactual_damage``, weighted by
  RewardWeights): error added to vehicles, ghosts added, vehicles dropped. Honest scores 0;
  faults and actions are measured the same way. (``cf_damage``: the env's own per-round
  counterfactual reward damage, for players acting through actions.)
- caught: the defense flagged or rejected a target this round; the caught fraction, the time
  of the first such round (time to first detection, from the attack's start) and the damage
  done before it.

``warmup`` honest rounds come first (not measured): the attack, fault or action, starts after
them, so the defense has built its scores (TruPercept scores nobody in its first 25 s).

Writes into ``out``: ``results.csv`` (one row per defense x player x seed), ``summary.json``
(per defense and player), ``report.md``, plots (``damage_per_round.png``,
``damage_before_detection.png``, ``caught_fraction.png``, ``time_to_detection.png``,
``pareto.png``: damage against caught fraction, the Pareto front drawn) and, per player acting
through actions, what it does: ``actions_<player>.png`` (histograms of each effective action
component and its trace over the first episode) with the numbers in summary.json; a player of
several targets shows each as ``<player>.<target>``.

The modules follow the report's parts: ``roster`` (the players and their policies), ``play``
(one episode), ``measures`` (rows, summary, Pareto front), ``reporting`` (report.md), ``plots``,
``runner`` (``run_attack``: the episodes and the folder) and ``cli`` (``conclave attack``).
"""

from eval.attack.cli import DESCRIPTION, HELP, add_arguments, run
from eval.attack.measures import (
    RESULT_FIELDS,
    action_stats,
    by_target,
    measure,
    pareto_front,
    summarize,
)
from eval.attack.play import STARTS, Episode, play_episode
from eval.attack.reporting import report
from eval.attack.roster import Player, parse_targets, players, policies
from eval.attack.runner import DEFAULT_ROUNDS, DEFAULT_SEEDS, DEFENSES, run_attack

__all__ = [
    "DEFAULT_ROUNDS",
    "DEFAULT_SEEDS",
    "DEFENSES",
    "DESCRIPTION",
    "HELP",
    "RESULT_FIELDS",
    "STARTS",
    "Episode",
    "Player",
    "action_stats",
    "add_arguments",
    "by_target",
    "measure",
    "parse_targets",
    "pareto_front",
    "play_episode",
    "players",
    "policies",
    "report",
    "run",
    "run_attack",
    "summarize",
]
