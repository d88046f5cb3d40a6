"""RLlib multi-agent training of colluding attackers (extra: conclave-env[rllib], see docs/marl.md).

    python -m training.rllib_example --iterations 2                      # local Ray
    python -m training.rllib_example --address ray://head-node:10001     # a Ray cluster
    python -m training.rllib_example --address auto                      # on a cluster node

One PPO policy ("shared") plays every attacker of ColludingParallelEnv through RLlib's
ParallelPettingZooEnv; the other participants stay honest. ``ray[rllib]`` pins gymnasium
1.2.2 (ray 2.61), so install it in its own virtual environment (docs/marl.md) unless the rest
of your environment accepts that gymnasium.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from conclave_env.argtypes import positive_int
from training.threads import DEFAULT_TORCH_THREADS, torch_threads_set

ENV_NAME = "conclave_colluding"


def make_game(config: dict):
    """The RLlib env creator: ColludingParallelEnv wrapped for RLlib (keys: attackers,
    defense, max_rounds, bank)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from conclave_env.env.attacker import ColludingParallelEnv

    game = ColludingParallelEnv(
        attackers=config.get("attackers", "cav_1,cis_0"),
        defense=config.get("defense", "conclave"),
        max_rounds=int(config.get("max_rounds", 50)),
        bank=config.get("bank"),
        agent_index=True,
    )
    return ParallelPettingZooEnv(game)


def build_config(env_config: dict, runners: int = 0, batch: int = 200):
    """The PPOConfig: one shared policy for every attacker, small batches for 2 cores."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .framework("torch")
        .env_runners(num_env_runners=runners, rollout_fragment_length="auto")
        .training(train_batch_size=batch, minibatch_size=min(64, batch), num_epochs=2)
        .multi_agent(
            policies={"shared"},
            policy_mapping_fn=lambda agent_id, episode, **kw: "shared",
        )
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={"shared": RLModuleSpec()}))
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--address", default=None, help="Ray address (default: start Ray locally)")
    p.add_argument("--attackers", default="cav_1,cis_0")
    p.add_argument("--defense", default="conclave")
    p.add_argument("--max-rounds", type=int, default=50)
    p.add_argument("--bank", default=None, help="scene bank folder (default: the cached one)")
    p.add_argument("--iterations", type=int, default=2)
    p.add_argument("--runners", type=int, default=0, help="remote env runners (0: in-process)")
    p.add_argument("--batch", type=int, default=200, help="train batch size (env steps)")
    p.add_argument("--out", type=Path, default=Path("runs/rllib"))
    p.add_argument(
        "--torch-threads",
        type=positive_int,
        default=DEFAULT_TORCH_THREADS,
        help="torch threads in this process (the local learner), default 1 (training.threads)",
    )
    args = p.parse_args(argv)

    import ray
    from ray.tune.registry import register_env

    ray.init(address=args.address, include_dashboard=False, num_cpus=None)
    # Ray gives its workers OMP_NUM_THREADS from their CPU share (1 by default); the local
    # learner runs here, on torch's default of a thread per core unless set (several times
    # slower on 2 cores: docs/training.md)
    with torch_threads_set(args.torch_threads) as threads:
        print(f"torch: {threads} thread(s) in this process")
        try:
            register_env(ENV_NAME, make_game)
            env_config = {
                "attackers": args.attackers,
                "defense": args.defense,
                "max_rounds": args.max_rounds,
                "bank": None if args.bank is None else str(Path(args.bank).resolve()),
            }
            algo = build_config(env_config, args.runners, args.batch).build_algo()
            history = []
            for i in range(args.iterations):
                result = algo.train()
                runners = result.get("env_runners", {})
                row = {
                    "iteration": i + 1,
                    "env_steps": result.get("num_env_steps_sampled_lifetime"),
                    "episode_return_mean": runners.get("episode_return_mean"),
                }
                history.append(row)
                print(json.dumps(row))
            args.out.mkdir(parents=True, exist_ok=True)
            checkpoint = algo.save_to_path(str(args.out.resolve() / "checkpoint"))
            (args.out / "history.json").write_text(json.dumps(history, indent=2) + "\n")
            print(f"checkpoint: {checkpoint}")
            algo.stop()
        finally:
            ray.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
