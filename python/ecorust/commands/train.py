"""``ecorust train``: multi-task PPO eco-driving policies per partition (argument parsing only)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``ecorust train``."""
    parser = subparsers.add_parser(
        "train",
        help="train eco-driving policies (multi-task PPO) for a partition",
        description=(
            "Train the shared PPO policy of one partition (adoption level × lane/phase class) on the "
            "partition's synthetic training grid, with the reward r = v − α·1[v<υ] − β·CO2 "
            "(π¹: α=35, π²: α=10; β=3, υ=1). Writes checkpoint.pt, log.csv, config.json and the "
            "exported policy (policy.safetensors + policy.json) to --output. --all trains every "
            "partition and variant into --output/<partition>/<variant> after printing a compute estimate."
        ),
    )
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--partition", help="partition id (0–27) or name like `adoption100-lanes1-phases1`")
    target.add_argument("--all", action="store_true", help="train every partition and both variants")
    parser.add_argument("--variant", choices=["pi1", "pi2"], help="reward variant (required with --partition)")
    parser.add_argument("--output", type=Path, required=True, help="run folder")
    parser.add_argument("--updates", type=int, help="PPO updates (default: the PPOConfig default)")
    parser.add_argument("--workers", type=int, default=2, help="environment worker processes (one SUMO each; default 2)")
    parser.add_argument("--rollout-steps", type=int, help="environment steps per worker per update")
    parser.add_argument("--hidden-layers", type=int, help="hidden layers of actor and critic (default 4)")
    parser.add_argument("--hidden-size", type=int, help="units per hidden layer (default 256)")
    parser.add_argument("--minibatches", type=int, help="minibatches per gradient pass (default 1)")
    parser.add_argument("--learning-rate", type=float, help="Adam learning rate (default 1e-4)")
    parser.add_argument("--clip", type=float, help="PPO ratio clip (default 0.03)")
    parser.add_argument("--initial-action", type=float, help="initial mean of the normalised action (default 0.5: 1 m/s²)")
    parser.add_argument("--initial-log-std", type=float, help="initial log std of the action distribution (default -1)")
    parser.add_argument("--horizon", type=int, help="episode horizon in 0.5 s steps (default 1500)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (default 0)")
    parser.add_argument("--reward-sharing", action="store_true", help="share rewards: mean over vehicles of the same lane group")
    parser.add_argument(
        "--residual-on", metavar="RULE",
        help="train a residual policy on top of a rule: `plan[:SETTINGS]` (controller plan; the network's "
        "action, scaled to m/s², is added to plan's acceleration) or `anticipate[:SETTINGS]` (the "
        "signal-anticipation rule; the network's action is added to the rule's)",
    )
    parser.add_argument(
        "--alpha", type=float,
        help="replace the variant's α (stop penalty of the reward), e.g. 0: under neuralmoves α pays for crawling",
    )
    parser.add_argument("--critic-warmup", type=int, help="first N updates train only the critic (default 0)")
    parser.add_argument("--teacher", metavar="RULE", help="warm start by behaviour cloning of a rule (`anticipate`) before PPO")
    parser.add_argument("--teacher-steps", type=int, default=2000, help="vector steps of teacher rollouts (default 2000)")
    parser.add_argument("--teacher-epochs", type=int, default=30, help="epochs of the behaviour-cloning fit (default 30)")
    parser.add_argument("--resume", action="store_true", help="continue from --output/checkpoint.pt")
    parser.add_argument("--init-from", type=Path, help="warm start: a checkpoint.pt whose networks start the run, or an exported policy folder whose actor does (the critic starts fresh: give --critic-warmup)")
    parser.add_argument("--yes", action="store_true", help="with --all: start without asking after the estimate")
    parser.set_defaults(handler=_train)


def _overrides(args: argparse.Namespace) -> dict:
    names = {
        "updates": "updates", "rollout_steps": "rollout_steps", "hidden_layers": "hidden_layers",
        "hidden_size": "hidden_size", "minibatches": "minibatches", "learning_rate": "learning_rate",
        "initial_action": "initial_action_mean", "clip": "clip_coef", "initial_log_std": "initial_log_std",
        "critic_warmup": "critic_warmup_updates",
    }
    values = {field: getattr(args, arg) for arg, field in names.items() if getattr(args, arg) is not None}
    values["seed"] = args.seed
    return values


def _train(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from ecorust._extras import require_extra
    from ecorust.commands._common import console
    from ecorust.exceptions import ConfigError

    for module in ("torch", "pettingzoo", "gymnasium"):
        require_extra(module, "ecorust train")
    from ecorust.rl import training

    env_options = {"reward_sharing": args.reward_sharing}
    if args.residual_on:
        env_options["residual_on"] = args.residual_on
    if args.alpha is not None:
        env_options["alpha"] = args.alpha
    if args.horizon is not None:
        env_options["horizon_steps"] = args.horizon
    jobs: list[tuple[str, str, Path]]
    if args.all:
        jobs = [(p, v, args.output / p / v) for p in training.partition_names() for v in ("pi1", "pi2")]
        estimate = training.estimate_compute(len(jobs), _overrides(args), args.workers, env_options)
        console.print(estimate.describe())
        if not args.yes and not console.input("start? [y/N] ").strip().lower().startswith("y"):
            return 1
    else:
        if args.variant is None:
            raise ConfigError("--variant pi1|pi2 is required with --partition")
        jobs = [(args.partition, args.variant, args.output)]

    for partition, variant, output in jobs:
        columns = [
            TextColumn(f"[bold]{partition} {variant}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("return {task.fields[ret]:>8} CO2 {task.fields[co2]:>6} g/veh {task.fields[sps]:>6} samples/s"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        ]
        with Progress(*columns, console=console) as bar:
            task = bar.add_task("train", total=None, ret="-", co2="-", sps="-")

            def progress(update: int, total: int, row: dict) -> None:
                bar.update(
                    task,
                    completed=update,
                    total=total,
                    ret=f"{row['return_per_vehicle']:.1f}",
                    co2=f"{row['co2_g_per_vehicle']:.1f}",
                    sps=f"{row['samples_per_s']:.0f}",
                )

            summary = training.train_policy(
                partition,
                variant,
                output,
                workers=args.workers,
                resume=args.resume,
                ppo_overrides=_overrides(args),
                env_options=env_options,
                progress=progress,
                init_from=args.init_from,
                teacher=args.teacher,
                teacher_steps=args.teacher_steps,
                teacher_epochs=args.teacher_epochs,
            )
        console.print(summary.describe())
    return 0
