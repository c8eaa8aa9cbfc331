"""Train, evaluate and ship the residual-on-`plan` policies of issue 13 §2, class by class, resumably.

For each lane/phase class (in the order given; by default by the AADT the 40 Salt Lake City intersections put on
it) the script

1. trains π¹ and π² of the class's 100 % partition from scratch (``ecorust train --residual-on plan``, the
   commands of ``data/policies/README.md``: 2×64, lr 3e-4, 4 minibatches, critic warm-up, horizon 600);
2. fine-tunes π¹ and π² of its 50 / 20 / 10 % partitions warm-started from the 100 % checkpoints (the issue's
   CPU budget: "short, warm-started fine-tunes from a class's 100 % policy");
3. evaluates each partition on its 20 held-out environments (``ecorust.rl.evaluate``: human, GLOSA, ``plan``,
   π¹, π²; neuralmoves, default condition; 95 % bootstrap over environments, paired with ``plan``);
4. ships a variant into ``policy:auto`` (``data/policies/selection.json``) only where the upper end of its
   "minus plan" interval is ≥ 0 — at least as good as ``plan`` within the interval, the rule of the issue —
   and takes it out otherwise (``policy:auto`` then drives that partition with ``plan``).

Every step writes its result before the next starts and is skipped when its result exists, so a run cut off
by a session's end resumes where it stopped (``--force`` redoes). Run folders with the checkpoints go to
``--runs`` (not shipped); the exported policies, ``log.csv``, ``train.json``, ``evaluation.csv`` and ``evaluation.json`` (the
commands, steps, wall times and intervals) to ``data/policies/<partition>/``. ``--budget-min`` stops starting
new steps after that many minutes.

    .venv/bin/python scripts/train_partitions.py --classes lanes1-phases1 --budget-min 90
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
POLICIES = ROOT / "data" / "policies"
#: By the AADT the 40 embedded Salt Lake City intersections put on each class (approach lanes × AADT per lane).
CLASS_ORDER = ("lanes1-phases1", "lanes2-phases1", "lanes2-phases2+", "lanes4+", "lanes3-phases1",
               "lanes3-phases2+", "lanes1-phases2+")
ADOPTIONS = (100, 50, 20, 10)
COMMON = ["--rollout-steps", "256", "--horizon", "600", "--residual-on", "plan",
          "--initial-log-std", "-2", "--learning-rate", "3e-4", "--minibatches", "4",
          "--hidden-layers", "2", "--hidden-size", "64"]
EXPORTED = ("policy.safetensors", "policy.json", "log.csv")  # and train.json (below)


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", flush=True)


def train(partition: str, variant: str, runs: Path, policies: Path, updates: int, warmup: int,
          init_from: Path | None, workers: int, force: bool) -> dict:
    """One ``ecorust train`` run into ``runs/<partition>/<variant>``; its exported files copied to data/policies.

    Done (and skipped) when the shipped copy has its ``train.json``: the run folders are not shipped, so a fresh
    checkout resumes from what ``data/policies`` holds."""
    out = runs / partition / variant
    shipped = policies / partition / variant
    if (shipped / "train.json").is_file() and not force:
        return json.loads((shipped / "train.json").read_text())
    if out.exists():
        shutil.rmtree(out)
    command = [str(ROOT / ".venv" / "bin" / "ecorust"), "train", "--partition", partition, "--variant", variant,
               "--output", str(out), "--updates", str(updates), "--critic-warmup", str(warmup),
               "--workers", str(workers), *COMMON]
    if init_from is not None:
        command += ["--init-from", str(init_from)]
    log(f"train {partition}/{variant}: {' '.join(command[1:])}")
    start = time.perf_counter()
    subprocess.run(command, check=True, cwd=ROOT)
    wall = time.perf_counter() - start
    meta = json.loads((out / "policy.json").read_text())
    if shipped.exists():
        shutil.rmtree(shipped)
    shipped.mkdir(parents=True)
    for name in EXPORTED:
        shutil.copy2(out / name, shipped / name)
    result = {"fresh": True, "command": "ecorust train " + " ".join(command[2:]).replace(str(runs), "RUNS")
              .replace(str(ROOT) + "/", ""), "updates": updates,
              "agent_steps": (meta.get("training") or {}).get("agent_steps"),
              "env_steps": (meta.get("training") or {}).get("env_steps"), "wall_min": round(wall / 60, 1),
              "init_from": _relative(init_from, runs) if init_from else None}
    kept = json.dumps({k: v for k, v in result.items() if k != "fresh"}, indent=2)
    (out / "train.json").write_text(kept)
    (shipped / "train.json").write_text(kept)  # the command, steps and wall time, shipped beside the policy
    log(f"trained {partition}/{variant} in {wall / 60:.1f} min")
    return result


def _relative(path: Path, runs: Path) -> str:
    """``path`` as train.json records it: relative to the run folders, else to the repository."""
    for base in (runs, ROOT):
        try:
            return str(path.resolve().relative_to(base.resolve()))
        except ValueError:
            continue
    return str(path)


def warm_start_source(name: str, variant: str, runs: Path, policies: Path) -> Path:
    """What a fine-tune of class ``name`` starts from: the 100 % run's ``checkpoint.pt`` (actor and critic) when
    its run folder is here, else the shipped 100 % policy (its actor; the critic starts fresh and learns in the
    fine-tune's critic warm-up) — so a fine-tune can be redone from a clean checkout."""
    checkpoint = runs / f"adoption100-{name}" / variant / "checkpoint.pt"
    if checkpoint.is_file():
        return checkpoint
    shipped = policies / f"adoption100-{name}" / variant
    if (shipped / "policy.safetensors").is_file():
        log(f"{checkpoint} is missing: warm-starting from the shipped actor {shipped} (fresh critic)")
        return shipped
    raise SystemExit(f"{checkpoint}: neither the checkpoint nor the shipped policy ({shipped}) of the 100 % run of "
                     f"`{name}` is here: train its 100 % partition first")


def evaluate(partition: str, policies: Path, seeds: int, environments: int, horizon: int, workers: int,
             force: bool) -> dict:
    """Held-out evaluation of the partition's π¹ and π² against human, GLOSA and ``plan``."""
    from ecorust.rl.evaluate import evaluate_controllers, evaluation_intervals
    from ecorust.rl.training import split_environments

    folder = policies / partition
    record = folder / "evaluation.json"
    if record.is_file() and not force:
        return json.loads(record.read_text())
    controllers = {"human": "human", "glosa": "glosa", "plan": "plan",
                   "pi1": f"policy:{folder / 'pi1'}", "pi2": f"policy:{folder / 'pi2'}"}
    held_out = split_environments()[1][:environments].tolist()
    log(f"evaluate {partition}: {environments} held-out environments × {seeds} seeds × {horizon} steps")
    start = time.perf_counter()
    frame = evaluate_controllers(partition, controllers, held_out, seeds=range(seeds), workers=workers,
                                 horizon_steps=horizon)
    wall = time.perf_counter() - start
    frame.write_csv(folder / "evaluation.csv")
    intervals = evaluation_intervals(frame, reference="plan")
    rows = {row["controller"]: {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}
            for row in intervals.iter_rows(named=True)}
    result = {
        "partition": partition, "environments": held_out, "seeds": seeds, "horizon_steps": horizon,
        "suite": "neuralmoves", "wall_min": round(wall / 60, 1), "failed_runs": int(frame["failed"].sum()),
        "command": f"scripts/train_partitions.py (evaluate) --seeds {seeds} --environments {environments} "
                   f"--horizon {horizon}",
        "controllers": rows,
        "shipped": {variant: ships(rows[variant]) for variant in ("pi1", "pi2")},
    }
    record.write_text(json.dumps(result, indent=2))
    log(f"evaluated {partition} in {wall / 60:.1f} min: " + "; ".join(
        f"{v} {rows[v]['co2_cut_pct']:.2f} % (minus plan {rows[v]['minus_reference_pts']:+.2f} "
        f"[{rows[v]['minus_reference_low']:+.2f}, {rows[v]['minus_reference_high']:+.2f}])" for v in ("plan", "pi1", "pi2")
        if v in rows))
    return result


def ships(row: dict) -> bool:
    """The shipping rule: at least as good as ``plan`` within the 95 % interval (upper end of "minus plan" ≥ 0),
    with no failed evaluation (a NaN, e.g. no vehicle completed, never ships)."""
    high = row.get("minus_reference_high")
    return bool(high is not None and math.isfinite(high) and high >= 0.0)


def ship(partition: str, policies: Path, shipped: dict[str, bool]) -> None:
    """Add the partition to (or remove it from) ``selection.json`` per variant."""
    path = policies / "selection.json"
    selection = json.loads(path.read_text()) if path.is_file() else {"pi1": [], "pi2": []}
    for variant in ("pi1", "pi2"):
        names = set(selection.get(variant, []))
        (names.add if shipped[variant] else names.discard)(partition)
        selection[variant] = sorted(names)
    path.write_text(json.dumps(selection, indent=2) + "\n")


def report(policies: Path) -> None:
    """The README table: per partition and variant, its training and its held-out evaluation."""
    import polars as pl

    print("| partition | variant | trained | updates | agent-steps | wall min | held-out runs | human g/veh | GLOSA % [95 %] | "
          "`plan` % [95 %] | policy % [95 %] | minus `plan`, points [95 %] | throughput vs human % | correction, mean (p99) m/s² | "
          "in `policy:auto` |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    from ecorust.rl.env import _resolve_partition

    for record in sorted(policies.glob("*/evaluation.json"), key=lambda p: _resolve_partition(p.parent.name)):
        result = json.loads(record.read_text())
        rows = result["controllers"]
        frame = pl.read_csv(record.parent / "evaluation.csv")
        human = frame.filter(frame["controller"] == "human")["co2_g_per_vehicle"].mean()
        for variant in ("pi1", "pi2"):
            trained = json.loads((record.parent / variant / "train.json").read_text())
            row = rows[variant]
            mean, p99 = correction(record.parent / variant)
            how = warm_start_label(trained.get("init_from"))
            print(f"| {record.parent.name} | {variant} | {how} | {trained['updates']} | {trained['agent_steps']:,} | "
                  f"{trained['wall_min']} | {len(result['environments'])} × {result['seeds']} × {result['horizon_steps']} | "
                  f"{human:.1f} | {cut(rows['glosa'])} | {cut(rows['plan'])} | "
                  f"{cut(row)} | "
                  f"{row['minus_reference_pts']:+.2f} [{row['minus_reference_low']:+.2f}, {row['minus_reference_high']:+.2f}] | "
                  f"{row['throughput_pct']:+.2f} | {mean:.3f} ({p99:.3f}) | {'yes' if result['shipped'][variant] else 'no: `plan`'} |")


def warm_start_label(init_from: str | None) -> str:
    """How a policy started, as the README table prints it: from scratch, or from a 100 % run's checkpoint or
    its shipped actor (a fresh critic)."""
    if not init_from:
        return "from scratch"
    source = next((part for part in Path(init_from).parts if part.startswith("adoption")), init_from)
    return f"warm-started from {source}" + ("" if init_from.endswith(".pt") else " (shipped actor, fresh critic)")


def cut(row: dict) -> str:
    """A controller's CO2 cut against human with its 95 % interval, as the README table prints it."""
    return f"{row['co2_cut_pct']:.2f} [{row['co2_cut_low']:.2f}, {row['co2_cut_high']:.2f}]"


def correction(folder: Path, samples: int = 20_000) -> tuple[float, float]:
    """Mean and 99th percentile of |the network's correction| (m/s²) on observations drawn uniformly inside the
    policy's observation bounds (seed 0): how far the network has moved from a zero residual, not what it does on
    the road (the measure of the README's 2026-12-23 table)."""
    import numpy as np

    from ecorust.rl.policy import Policy
    from ecorust.rl.residual import action_to_accel

    policy = Policy.load(folder)
    bounds = np.asarray(policy.metadata["observation"]["bounds"], dtype=float)
    obs = np.random.default_rng(0).uniform(bounds[:, 0], bounds[:, 1], size=(samples, len(bounds))).astype(np.float32)
    accel = np.abs(action_to_accel(policy.mean(obs)[:, 0]))  # the correction a residual policy adds to `plan`
    return float(accel.mean()), float(np.percentile(accel, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--classes", default=",".join(CLASS_ORDER), help="lane/phase classes, in order")
    parser.add_argument("--adoptions", default=",".join(str(a) for a in ADOPTIONS),
                        help="adoption levels (%%); 100 first: the others are warm-started from it")
    parser.add_argument("--updates", type=int, default=120, help="PPO updates at 100 %% (critic warm-up 20)")
    parser.add_argument("--fine-updates", type=int, default=30, help="PPO updates of a fine-tune (critic warm-up 10)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds per held-out environment")
    parser.add_argument("--environments", type=int, default=20)
    parser.add_argument("--horizon", type=int, default=1500, help="measured steps per evaluation run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--runs", type=Path, default=ROOT / "bench" / "out" / "policies",
                        help="run folders with the checkpoints (not shipped)")
    parser.add_argument("--policies", type=Path, default=POLICIES,
                        help="policy set written and shipped into (default data/policies)")
    parser.add_argument("--budget-min", type=float, default=float("inf"), help="start no new step after this")
    parser.add_argument("--force", action="store_true", help="redo steps whose results exist")
    parser.add_argument("--report", action="store_true", help="print the README table of --policies and stop")
    args = parser.parse_args()
    if args.report:
        report(args.policies)
        return
    start = time.perf_counter()
    adoptions = sorted({int(a) for a in args.adoptions.split(",")}, reverse=True)  # 100 first

    def over() -> bool:
        if (time.perf_counter() - start) / 60 > args.budget_min:
            log(f"budget of {args.budget_min:.0f} min spent: stopping (rerun to resume)")
            return True
        return False

    for name in args.classes.split(","):
        for adoption in adoptions:
            partition = f"adoption{adoption}-{name}"
            fresh = False
            for variant in ("pi1", "pi2"):
                if over():
                    sys.exit(0)
                # A done step is skipped by `train` before its start matters: look for one only when it runs.
                done = (args.policies / partition / variant / "train.json").is_file() and not args.force
                base = None if adoption == 100 or done else warm_start_source(name, variant, args.runs, args.policies)
                fresh |= train(partition, variant, args.runs, args.policies, args.fine_updates if base else args.updates,
                               10 if base else 20, base, args.workers, args.force).get("fresh", False)
            if over():
                sys.exit(0)
            result = evaluate(partition, args.policies, args.seeds, args.environments, args.horizon, args.workers,
                              args.force or fresh)  # a newly trained policy is evaluated again
            ship(partition, args.policies, result["shipped"])
    log("all requested partitions done")


if __name__ == "__main__":
    main()
