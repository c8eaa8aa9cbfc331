"""Partition 21's shipped residual policies against the new `plan` default (issue 13, session 22).

The shipping rule of `data/policies/README.md`: a policy goes into `policy:auto` only if on its partition's
held-out environments it is at least as good as `plan` within the 95 % interval. Session 22 changed `plan`'s
default (stop penalty −10 g); π¹ and π² of partition 21 stay on the base they were trained on
(`plan:stop_penalty=10`, their `action.residual_on`). This re-runs the rule: human, `plan` (new default) and
both policies on the 20 held-out environments × 5 seeds × 1,500 steps (neuralmoves, default condition; 95 %
bootstrap over environments, each with its seeds). Per-run table: `eval21.csv`. Run from the repository root:

    .venv/bin/python docs/notes/issue-13-session22/eval21.py
"""
import time
from pathlib import Path

from ecorust.rl.evaluate import evaluate_controllers, evaluation_intervals
from ecorust.rl.training import split_environments

HERE = Path(__file__).resolve().parent
POLICIES = Path("data/policies/adoption100-lanes1-phases1")
controllers = {"human": "human", "plan": "plan", "plan:stop_penalty=10": "plan:stop_penalty=10",
               "pi1 (shipped)": f"policy:{POLICIES / 'pi1'}", "pi2 (shipped)": f"policy:{POLICIES / 'pi2'}"}
held_out = split_environments()[1][:20].tolist()
start = time.perf_counter()
frame = evaluate_controllers("adoption100-lanes1-phases1", controllers, held_out, seeds=range(5), workers=2, horizon_steps=1500)
frame.write_csv(HERE / "eval21.csv")
print(f"20 held-out environments × 5 seeds × 1,500 steps: {time.perf_counter() - start:.0f} s")
print("| controller | CO2 cut vs human % [95 %] | throughput vs human % [95 %] | minus plan, points [95 %] |")
print("|---|---|---|---|")
for row in evaluation_intervals(frame, reference="plan").iter_rows(named=True):
    print(f"| {row['controller']} | {row['co2_cut_pct']:.2f} [{row['co2_cut_low']:.2f}, {row['co2_cut_high']:.2f}] | "
          f"{row['throughput_pct']:+.2f} [{row['throughput_low']:+.2f}, {row['throughput_high']:+.2f}] | "
          f"{row['minus_reference_pts']:+.2f} [{row['minus_reference_low']:+.2f}, {row['minus_reference_high']:+.2f}] |")
