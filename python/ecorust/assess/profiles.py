"""Assessment profiles, the run plan of an intersection, and the cost model of a run.

A :class:`Profile` fixes what an assessment simulates (adoption levels, hours, seeds, horizon,
stress grid, safety sample, emission suites); :func:`plan_runs` lists the :class:`Run` s of one
intersection; :func:`run_cost_s` estimates the CPU seconds of a run (for the quick profile's
budget and the printed estimate).
"""

from __future__ import annotations

import functools
import json
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["PROFILES", "Profile", "Run", "pick_intersections", "pick_within_budget", "plan_runs", "run_cost_s", "drives_with_plan"]

BASELINE = "human"


@dataclass(frozen=True, kw_only=True)
class Profile:
    """Settings of one assessment run.

    Attributes
    ----------
    name
        ``smoke``, ``quick``, ``full`` or ``study-faithful``.
    max_intersections
        Intersections simulated (evenly spread over the dataset's ids); ``None`` = all.
    penetrations
        Adoption levels (fractions).
    hours
        Demand hours (``peak``, ``off_peak``).
    seeds
        Seeds per (key, controller) — the study uses 5.
    warmup_steps, horizon_steps
        Steps of 0.5 s excluded, and measured (the study: 50 and 1,500).
    inflow_increases_pct
        Grid of inflow increases r (%) searched for the following-intersection margin; starts at 0.
    stress_seeds
        Seeds of each raised-inflow run.
    stress_gate
        Run the raised-inflow (stress) runs only for the candidates of a key that pass the
        throughput and waiting-time constraints at nominal demand (the others cannot be chosen,
        so their queue at raised inflow decides nothing).
    compliance_target
        Share of intersections that must comply at r (0.99).
    safety_hours
        Hours whose runs record SUMO's SSM safety measures (on the first seed of the nominal
        runs); ``None`` = every hour. The SSM device makes a run 4–7 times more expensive.
    safety_share
        Share of the intersections (evenly spread) whose runs record the SSM measures.
    cpu_budget_s
        CPU seconds the simulations may take: the intersection count is lowered (down to
        ``min_intersections``) until the estimated cost of their runs fits; ``None`` = no budget.
    min_intersections
        Fewest intersections the budget may leave.
    suites
        Emission suites the trajectories are scored under; the first is the default, under which
        the selection is made. Suites that cannot be loaded on this machine are left out with a
        note (a suite asked for with ``--suite`` must load).
    scoring_mode
        ``lut`` (default, the study's rounding) or ``exact``.
    idm
        Human-driver IDM source (``None``: the simulator's default; see
        :func:`ecorust.sumo.vehicles.load_idm_distribution`).
    learned_variants
        The shipped policy variants (``pi1``, ``pi2``) among the default candidates, as
        ``policy:auto:VARIANT`` — only where ``plan_candidate`` is on, since ``policy:auto``
        drives every vehicle through ``plan`` (its fall-back, and the rule under the residual
        policies on ``plan``); otherwise they are left out with a note.
    plan_candidate
        ``plan`` among the default candidates (when registered). The quick profile leaves it
        out for its cost: a ``plan`` run at 100 % adoption costs 5–6× a human run, which would
        multiply the quick job's time. On the 40 Salt Lake City intersections (5 seeds × 1,500
        steps, neuralmoves, 95 % bootstrap over intersections) it beats ``glosa`` by E at every
        adoption level (at 100 %: +1.32 points [+0.03, +2.76] at peak, +1.56 [+0.05, +3.21]
        off-peak), but it adds 3.5–3.9 s of upstream waiting per vehicle at 100 %, and the paired
        upstream-wait test rejects it at 17 of the 40 intersections at peak
        (``scripts/measure_issue12.py --select``; issue-13 note, session 14);
        ``--controller plan`` adds it. (Before 2026-12-24, 6 intersections × 2 seeds × 600 steps
        gave ``plan`` 1.2 % [−1.6, 3.7] against 6.8 % [3.5, 10.4] for a GLOSA that also eco-drove
        the ghost neighbours, and an older ``plan``.)
    ceiling
        Also run the signal-free ceiling (:mod:`ecorust.assess.ceiling`): per baseline run, one
        human run per signal group with that group held green (``--ceiling``; on in the ``full``
        and ``study-faithful`` profiles, where it adds about a tenth; the quick profile leaves it
        out: on Salt Lake City it would add about half).
    description
        One line for the CLI help.
    """

    name: str
    max_intersections: int | None
    penetrations: tuple[float, ...]
    hours: tuple[str, ...]
    seeds: int
    warmup_steps: int
    horizon_steps: int
    inflow_increases_pct: tuple[float, ...]
    stress_seeds: int = 1
    stress_gate: bool = True
    compliance_target: float = 0.99
    safety_hours: tuple[str, ...] | None = None
    safety_share: float = 1.0
    cpu_budget_s: float | None = None
    min_intersections: int = 2
    suites: tuple[str, ...] = ("neuralmoves",)
    scoring_mode: str = "lut"
    idm: str | None = None
    learned_variants: tuple[str, ...] = ("pi1", "pi2")
    plan_candidate: bool = True
    ceiling: bool = False
    description: str = ""


PROFILES: dict[str, Profile] = {
    "smoke": Profile(
        name="smoke", max_intersections=2, penetrations=(0.2, 1.0), hours=("peak",), seeds=1,
        warmup_steps=50, horizon_steps=240, inflow_increases_pct=(0.0, 20.0), stress_seeds=1,
        description="2 intersections, 1 seed, seconds (a check that everything runs)",
    ),
    # The 24 intersections of the sample city on 2 cores: 3 seeds, both hours, every adoption
    # level; a 200-s measured window, safety (SSM) on the first seed at peak of a third of the
    # intersections, stress runs (+25 %) only for candidates that pass the cheaper constraints.
    # Scored under the default suite and the two other opinions (a re-score, not a re-run).
    # No `plan` and hence no `policy:auto` (which drives through `plan`: a plan run's cost, 5–6×
    # a human run at 100 %): `--controller plan` / `--controller policy:auto:pi1` add them,
    # `--profile full` has plan and both learned variants.
    "quick": Profile(
        name="quick", max_intersections=None, penetrations=(0.1, 0.2, 0.5, 1.0), hours=("peak", "off_peak"),
        seeds=3, warmup_steps=50, horizon_steps=400, inflow_increases_pct=(0.0, 25.0), stress_seeds=1,
        safety_hours=("peak",), safety_share=1 / 3, suites=("neuralmoves", "study", "hbefa4"),
        learned_variants=("pi1",), plan_candidate=False,
        description="every intersection, 3 seeds, 200 s measured, both hours, every adoption level (default)",
    ),
    "full": Profile(
        name="full", max_intersections=None, penetrations=(0.1, 0.2, 0.5, 1.0), hours=("peak", "off_peak"),
        seeds=5, warmup_steps=50, horizon_steps=1500, inflow_increases_pct=(0.0, 10.0, 20.0, 30.0, 40.0, 50.0),
        stress_seeds=5, suites=("neuralmoves", "study", "hbefa4"), ceiling=True,
        description="the study's settings: 5 seeds, 750 s, full stress grid, safety on every intersection",
    ),
    "study-faithful": Profile(
        name="study-faithful", max_intersections=None, penetrations=(0.1, 0.2, 0.5, 1.0), hours=("peak", "off_peak"),
        seeds=5, warmup_steps=50, horizon_steps=1500, inflow_increases_pct=(0.0, 10.0, 20.0, 30.0, 40.0, 50.0),
        stress_seeds=5, suites=("study", "neuralmoves", "hbefa4"), idm="intersectionzoo", ceiling=True,
        description="the study's modelling choices in one place: its suite (with floor) as the default, its IDM "
                    "posterior, 1,500 steps, 50 warm-up, 5 seeds",
    ),
}
"""The built-in profiles; ``quick`` is the default of ``ecorust assess``."""


@dataclass(frozen=True, kw_only=True)
class Run:
    """A planned run of one intersection.

    Attributes
    ----------
    hour, controller, penetration
        What is simulated (the baseline runs at penetration 0).
    inflow_increase_pct
        0 for the nominal runs, r > 0 for the stress runs.
    replicate
        Seed index (common random numbers: replicate k uses the same seed for every controller).
    score
        Score the trajectories (nominal runs; stress runs only measure the queue).
    safety
        Record SUMO's SSM measures.
    """

    hour: str
    controller: str
    penetration: float
    inflow_increase_pct: float
    replicate: int
    score: bool
    safety: bool

    def run_id(self, intersection: str) -> str:
        return (f"{intersection}/{self.hour}/p{self.penetration:g}/{self.controller}/s{self.replicate}"
                f"/r{self.inflow_increase_pct:g}")


# The cost of a run (CPU seconds) is priced by the traffic it moves (issue 14, 2026-12-17): its
# vehicle-steps VS (Σ over the measured steps of the vehicles in the network; before a run,
# `ecorust.assess.cost.expected_vehicle_steps` predicts them from the demand and the signal),
#
#     cpu = RUN_CPU_PER_VEHICLE_STEP_S × VS + RUN_CPU_PER_STEP_S × steps
#           + [SSM device] SAFETY_CPU_PER_VEHICLE_PAIR_STEP_S × VS × VS / horizon steps
#           + the controller's own per-step work (learned policy, `plan`),
#
# SUMO, its FCD output and the scoring scale with the vehicles; SUMO's SSM device compares each
# vehicle with its neighbours, so it grows with VS × the mean number of vehicles in the network.
# Fitted (weighted least squares, each job's relative error counted equally) to the 6,524 runs of
# three jobs measured on 2 cores on 2026-12-17: `ecorust assess` quick profile on the sample city
# (881 runs) and on the 40 embedded Salt Lake City intersections (1,478), and `--profile full
# --controller glosa` on the same 40 (3,565 runs of 1,550 steps, held-green ceiling runs included).
# With the predicted VS each job's total worker CPU is reproduced within 7 % (sample 1.03, SLC
# 0.94, full 1.07 measured / modelled); run by run the model is rougher (bench/README.md).
RUN_CPU_PER_VEHICLE_STEP_S = 1.0e-5
RUN_CPU_PER_STEP_S = 2.1e-4
SAFETY_CPU_PER_VEHICLE_PAIR_STEP_S = 3.9e-7
DEFAULT_VEHICLES = 50.0
"""Mean vehicles in the network assumed where a run's own load is not known (both quick jobs: 44–62)."""
LEARNED_CPU_PER_STEP_S = 3.7e-3
"""A learned policy's observations and inference every step (2.4 CPU-s per 650 steps, fitted on
the sample city's quick profile, 2026-12-16)."""
PLAN_CPU_S = (1.3, 2.9)
"""``plan``: CPU seconds per 650 steps on top of a model-based run, ``a + b × penetration``.
Refitted 2026-12-23 (issue-13 note, session 8) on the 1-m/s default with the session-7 kernel:
SLC intersections 0, 10, 20, 30, peak, 600 steps, seed 0, penetration 0.2 and 1, CPU above the
same ``human`` run, means per level (1.15–2.64 s at 0.2, 2.10–7.45 s at 1: a run can be 2× off
either way; the fit was 0.8 + 2.8·p before, 1.2–1.4× short). Finer grids (``speed_step``,
``tube``) cost more and are not modelled."""
FIXED_CPU_S = 30.0
"""Start-up of the job: imports, worker processes, loading the suites, analysis and report."""


def run_cost_s(profile: Profile, run: Run, vehicle_steps: float | None = None) -> float:
    """Estimated CPU seconds of one planned run (for the budget and the printed estimate).

    ``vehicle_steps``: the run's expected vehicle-steps (:func:`ecorust.assess.cost.task_vehicle_steps`);
    ``None`` assumes :data:`DEFAULT_VEHICLES` in the network (scaled by the raised inflow).
    """
    steps = profile.warmup_steps + profile.horizon_steps
    if vehicle_steps is None:
        vehicle_steps = DEFAULT_VEHICLES * profile.horizon_steps * (1 + run.inflow_increase_pct / 100)
    cost = RUN_CPU_PER_VEHICLE_STEP_S * vehicle_steps + RUN_CPU_PER_STEP_S * steps
    if run.safety:
        cost += SAFETY_CPU_PER_VEHICLE_PAIR_STEP_S * vehicle_steps * vehicle_steps / max(profile.horizon_steps, 1)
    if run.controller.startswith("policy"):
        cost += LEARNED_CPU_PER_STEP_S * steps
    if drives_with_plan(run.controller):
        cost += (PLAN_CPU_S[0] + PLAN_CPU_S[1] * run.penetration) * steps / 650
    return cost


def drives_with_plan(controller: str) -> bool:
    """Whether a controller's vehicles go through the planner of controller ``plan``.

    ``plan[:SETTINGS]``; every ``policy:auto…`` (``plan`` drives each partition without a
    selected policy, and sits under every residual policy on ``plan``); a ``policy:PATH`` whose
    ``policy.json`` says ``"residual_on": "plan…"`` (read once per path; an unreadable file
    counts as no planner — the run itself reports it).
    """
    if controller == "plan" or controller.startswith("plan:"):
        return True
    if controller == "policy:auto" or controller.startswith("policy:auto:"):
        return True
    if controller.startswith("policy:"):
        return _policy_residual_kind(controller[len("policy:"):]) == "plan"
    return False


@functools.lru_cache(maxsize=256)
def _policy_residual_kind(path: str) -> str | None:
    """The rule under the policy at ``path`` (:func:`ecorust.rl.residual.residual_kind`), ``None`` if unreadable."""
    from ecorust.exceptions import ConfigError
    from ecorust.rl.policy import policy_metadata_path
    from ecorust.rl.residual import residual_kind

    try:
        action = json.loads(policy_metadata_path(path).read_text()).get("action") or {}
        return residual_kind(action.get("residual_on"))
    except (OSError, ValueError, AttributeError, ConfigError):
        return None


def pick_intersections(ids: list, count: int | None) -> list:
    """``count`` ids evenly spread over ``ids`` (all when ``count`` is None or larger)."""
    if count is None or count >= len(ids):
        return ids
    if count <= 1:
        return ids[:1]
    return [ids[round(index * (len(ids) - 1) / (count - 1))] for index in range(count)]


def safety_sample(ids: list, share: float) -> set:
    """The intersections (evenly spread, at least one) whose runs record SSM safety measures."""
    if share >= 1:
        return set(ids)
    if share <= 0 or not ids:
        return set()
    return set(pick_intersections(ids, max(1, round(share * len(ids)))))


def plan_runs(
    profile: Profile,
    candidates: Sequence[str],
    covers,
    *,
    safety: bool = True,
    stress: bool = True,
) -> list[Run]:
    """Every run of one intersection.

    The baseline per hour and seed, the candidates per adoption level and seed (skipping a
    learned policy where ``covers(controller, penetration)`` is false: it would repeat the
    baseline) and, with ``stress``, every candidate's raised-inflow runs (with a stress gate the
    pipeline plans those later, for the candidates that pass the cheaper constraints).
    """
    runs: list[Run] = []
    for hour in profile.hours:
        safety_hour = safety and (profile.safety_hours is None or hour in profile.safety_hours)
        runs += [
            Run(hour=hour, controller=BASELINE, penetration=0.0, inflow_increase_pct=0.0, replicate=k, score=True,
                safety=safety_hour and k == 0)
            for k in range(profile.seeds)
        ]
        for penetration in profile.penetrations:
            for controller in candidates:
                if not covers(controller, penetration):
                    continue
                runs += [
                    Run(hour=hour, controller=controller, penetration=penetration, inflow_increase_pct=0.0,
                        replicate=k, score=True, safety=safety_hour and k == 0)
                    for k in range(profile.seeds)
                ]
                if stress:
                    runs += stress_runs(profile, hour, controller, penetration)
    return runs


def stress_runs(profile: Profile, hour: str, controller: str, penetration: float) -> list[Run]:
    """The raised-inflow runs of one candidate key (every grid value above 0, ``stress_seeds`` each)."""
    return [
        Run(hour=hour, controller=controller, penetration=penetration, inflow_increase_pct=increase, replicate=k,
            score=False, safety=False)
        for increase in profile.inflow_increases_pct[1:]
        for k in range(profile.stress_seeds)
    ]


def pick_within_budget(ids: list, profile: Profile, cost_s: dict) -> list:
    """The most evenly spread intersections (≤ ``max_intersections``) whose runs fit the budget."""
    count = len(ids) if profile.max_intersections is None else min(len(ids), profile.max_intersections)
    if profile.cpu_budget_s is None:
        return pick_intersections(ids, count)
    while count > profile.min_intersections:
        picked = pick_intersections(ids, count)
        if sum(cost_s[i] for i in picked) <= profile.cpu_budget_s:
            return picked
        count -= 1
    return pick_intersections(ids, min(count, len(ids)))
