"""Training throughput: environment steps/s and PPO samples/s on this machine's cores.

Workloads (each printed as a row: workload, size, ours, baseline, ratio, cores):

1. ``toy-env``: agent-steps/s of the SUMO-free red-light environment through the batching
   wrapper (baseline: the same environment stepped directly, no wrapper).
2. ``sumo-env``: vector steps/s and agent-steps/s of the SUMO training environment of one
   partition with random actions (baseline: the same SUMO scenario with the ``human``
   controller and no per-step Python, when the simulation layer offers it).
3. ``ppo-optimise``: PPO samples/s of one update (10 epochs, default 4×256 networks) on a
   4,096-sample batch (baseline: the same with 2×64 networks).
4. ``ppo-train``: end-to-end samples/s of ``ppo.train`` on the toy environment.

5. ``--evaluate DIR``: the learning target on held-out environments (see
   :mod:`ecorust.rl.evaluate`): policy ``DIR`` vs ``human``, ``glosa`` and the
   signal-anticipation rule ``anticipate`` (:mod:`ecorust.rl.teacher`).
6. ``--bound``: the signal-free bound on the same held-out environments
   (:func:`ecorust.rl.evaluate.signal_free_bound`): the CO2 per vehicle of human drivers who
   never meet a red light, against the real signal — the most any signal-aware controller can cut.

Run: ``.venv/bin/python bench/training.py [--sumo] [--partition P]`` or
``.venv/bin/python bench/training.py --evaluate data/policies/P/pi1 [--environments 20 --seeds 5]``.
Numbers on a shared machine are noisy; the ratios are the point.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from functools import partial

import numpy as np


def _row(workload: str, size: str, ours: float, baseline: float | None, unit: str) -> None:
    ratio = f"{ours / baseline:.2f}" if baseline else "-"
    base = f"{baseline:,.0f}" if baseline else "-"
    print(f"| {workload} | {size} | {ours:,.0f} {unit} | {base} | {ratio} | {os.cpu_count()} |")


def bench_toy_env(steps: int = 2000) -> None:
    from ecorust.rl.toy import RedLightEnv
    from ecorust.rl.vector import AgentVectorEnv

    vec = AgentVectorEnv([partial(RedLightEnv, horizon=200)] * 4, seed=0)
    batch = vec.reset()
    rng = np.random.default_rng(0)
    samples = 0
    start = time.perf_counter()
    for _ in range(steps):
        samples += len(batch)
        batch = vec.step(rng.uniform(-1, 1, len(batch)).astype(np.float32)).batch
    ours = samples / (time.perf_counter() - start)
    vec.close()
    env = RedLightEnv(horizon=200)
    env.reset(seed=0)
    samples = 0
    start = time.perf_counter()
    for _ in range(steps * 4):
        if not env.agents:
            env.reset(seed=samples)
        samples += len(env.agents)
        env.step({a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents})
    baseline = samples / (time.perf_counter() - start)
    _row("toy-env agent-steps/s", f"{steps} vector steps × 4 envs", ours, baseline, "/s")


def bench_sumo_env(partition: str, steps: int = 600) -> None:
    from ecorust.rl.env import EcoDrivingEnv
    from ecorust.rl.vector import AgentVectorEnv

    vec = AgentVectorEnv([partial(EcoDrivingEnv, partition=partition)], seed=0, processes=True)
    batch = vec.reset()
    rng = np.random.default_rng(0)
    samples = 0
    start = time.perf_counter()
    for _ in range(steps):
        samples += len(batch)
        batch = vec.step(rng.uniform(-1, 1, len(batch)).astype(np.float32)).batch
    elapsed = time.perf_counter() - start
    vec.close()
    _row("sumo-env vector steps/s", f"{steps} steps, 1 env ({partition})", steps / elapsed, None, "/s")
    _row("sumo-env agent-steps/s", f"{samples} agent-steps", samples / elapsed, None, "/s")


def bench_ppo_optimise(n: int = 4096) -> None:
    import torch

    from ecorust.rl.ppo import ActorCritic, PPOConfig, _optimise

    torch.set_num_threads(1)
    rates = []
    for layers, size in [(4, 256), (2, 64)]:
        config = PPOConfig(hidden_layers=layers, hidden_size=size)
        model = ActorCritic(32, 40, config)
        optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
        rng = np.random.default_rng(0)
        steps = [
            {
                "obs": rng.random((n, 32), dtype=np.float32),
                "state": rng.random((n, 40), dtype=np.float32),
                "action": rng.random((n, 1), dtype=np.float32),
                "logprob": rng.random(n, dtype=np.float32),
                "mean": rng.random((n, 1), dtype=np.float32),
                "value": rng.random(n),
            }
        ]
        start = time.perf_counter()
        _optimise(model, optimizer, steps, rng.random(n), rng.random(n), config, 0.1)
        rates.append(n / (time.perf_counter() - start))
    _row("ppo-optimise samples/s (4×256 vs 2×64)", f"{n} samples × 10 epochs", rates[0], rates[1], "/s")


def bench_ppo_train(updates: int = 10) -> None:
    from ecorust.rl.ppo import PPOConfig, train
    from ecorust.rl.toy import RedLightEnv
    from ecorust.rl.vector import AgentVectorEnv

    config = PPOConfig(updates=updates, rollout_steps=64, hidden_layers=2, hidden_size=64, minibatches=4)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        result = train(lambda seed: AgentVectorEnv([partial(RedLightEnv, horizon=160)] * 8, seed=seed), config, tmp)
        elapsed = time.perf_counter() - start
    _row("ppo-train samples/s (toy, 2×64)", f"{updates} updates, {result.agent_steps} samples", result.agent_steps / elapsed, None, "/s")


def evaluate(policies: list[str], environments: int, seeds: int, workers: int, horizon: int, output: str | None) -> None:
    import json
    from pathlib import Path

    from ecorust.rl.evaluate import evaluate_controllers, evaluation_intervals, summarise_evaluation
    from ecorust.rl.training import split_environments

    partition = json.loads((Path(policies[0]) / "policy.json").read_text())["partition"]
    # `plan` is the bar a policy must clear to be shipped into policy:auto (data/policies/README.md).
    controllers = {"human": "human", "glosa": "glosa", "anticipate": "anticipate", "plan": "plan"}
    for path in policies:
        meta = json.loads((Path(path) / "policy.json").read_text())
        if meta["partition"] != partition:
            raise SystemExit(f"{path} is partition {meta['partition']}, not {partition}")
        label = meta["variant"]
        alpha = (meta.get("reward") or {}).get("alpha")
        if label in controllers or (alpha is not None and alpha != {"pi1": 35.0, "pi2": 10.0}.get(label)):
            label = f"{label} ({Path(path).name})"
        controllers[label] = f"policy:{path}"
    held_out = split_environments()[1][:environments].tolist()
    start = time.perf_counter()
    frame = evaluate_controllers(partition, controllers, held_out, seeds=range(seeds), workers=workers, horizon_steps=horizon)
    if output:
        frame.write_csv(output)
    summary = summarise_evaluation(frame)
    print(f"partition {partition}: {len(held_out)} held-out environments × {seeds} seeds, {horizon} steps, "
          f"{time.perf_counter() - start:.0f} s")
    print("| controller | CO2 g/veh | CO2 cut vs human % | median env cut % | throughput veh/h | envs with throughput ≥ human |")
    print("|---|---|---|---|---|---|")
    for row in summary.iter_rows(named=True):
        print(f"| {row['controller']} | {row['co2_g_per_vehicle']:.1f} | {row['co2_cut_pct']:.1f} | "
              f"{row['co2_cut_env_median_pct']:.1f} | {row['throughput_vph']:.0f} | {row['throughput_ok_share']:.0%} |")
    intervals = evaluation_intervals(frame, reference="plan")
    print("\n95 % bootstrap over environments (each with its seeds), neuralmoves, default condition:")
    print("| controller | CO2 cut vs human % [95 %] | throughput vs human % [95 %] | minus plan, points [95 %] |")
    print("|---|---|---|---|")
    for row in intervals.iter_rows(named=True):
        print(f"| {row['controller']} | {row['co2_cut_pct']:.2f} [{row['co2_cut_low']:.2f}, {row['co2_cut_high']:.2f}] | "
              f"{row['throughput_pct']:+.2f} [{row['throughput_low']:+.2f}, {row['throughput_high']:+.2f}] | "
              f"{row['minus_reference_pts']:+.2f} [{row['minus_reference_low']:+.2f}, {row['minus_reference_high']:+.2f}] |")


def bound(partition: str, environments: int, seeds: int, workers: int, horizon: int, output: str | None) -> None:
    from ecorust.rl.evaluate import signal_free_bound
    from ecorust.rl.training import split_environments

    held_out = split_environments()[1][:environments].tolist()
    start = time.perf_counter()
    frame = signal_free_bound(partition, held_out, seeds=range(seeds), workers=workers, horizon_steps=horizon)
    if output:
        frame.write_csv(output)
    per_env = frame.group_by("environment").agg(pl_mean("signal_g_per_vehicle"), pl_mean("free_g_per_vehicle")).sort("environment")
    signal, free = per_env["signal_g_per_vehicle"].mean(), per_env["free_g_per_vehicle"].mean()
    cuts = 100.0 * (1.0 - per_env["free_g_per_vehicle"] / per_env["signal_g_per_vehicle"])
    print(f"partition {partition}: {len(held_out)} held-out environments × {seeds} seeds, {horizon} steps, {time.perf_counter() - start:.0f} s")
    print(f"human CO2 per vehicle with the signal {signal:.1f} g, without any red light {free:.1f} g: "
          f"signal-free bound {100.0 * (1.0 - free / signal):.1f} % (per environment: median {cuts.median():.1f} %, "
          f"range {cuts.min():.1f} … {cuts.max():.1f} %)")


def pl_mean(column: str):
    import polars as pl

    return pl.col(column).mean()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sumo", action="store_true", help="also benchmark the SUMO environment")
    parser.add_argument("--partition", default="adoption100-lanes1-phases1")
    parser.add_argument("--evaluate", nargs="+", metavar="POLICY_DIR", help="evaluate policies of one partition instead")
    parser.add_argument("--environments", type=int, default=20, help="held-out environments (default 20)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds per environment (default 5)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--horizon", type=int, default=1500, help="measured steps per run (default 1500)")
    parser.add_argument("--csv", help="write the per-run table here")
    parser.add_argument("--bound", action="store_true", help="measure the signal-free bound on the held-out environments instead")
    args = parser.parse_args()
    if args.bound:
        bound(args.partition, args.environments, args.seeds, args.workers, args.horizon, args.csv)
        return
    if args.evaluate:
        evaluate(args.evaluate, args.environments, args.seeds, args.workers, args.horizon, args.csv)
        return
    print("| workload | size | ecorust | baseline | ratio | cores |")
    print("|---|---|---|---|---|---|")
    bench_toy_env()
    bench_ppo_optimise()
    bench_ppo_train()
    if args.sumo:
        bench_sumo_env(args.partition)


if __name__ == "__main__":
    main()
