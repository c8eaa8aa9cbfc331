"""Controller ``plan``: model-based eco-approach planning against the scoring suite's own rates.

Each controlled vehicle on an incoming approach gets a speed profile to the stop line and on
through its departure to the speed limit that minimises CO2 under the **emission suite the run
is scored with** (its rates at the run's temperature and humidity, for the vehicle's own
class/fuel/model year), subject to crossing the stop line inside a green, after the queue ahead
has discharged. The kernel is Rust (``ecorust-control``'s ``plan`` module, binding
``ecorust._core.Planner``): all vehicles of a step are planned in one call, in parallel, with the
GIL released.

What the planner reads (the study's V2I assumption: signal phase and timing, SPaT, within 750 m
of the stop line, plus what a roadside unit's detection gives):

- **SPaT of its approach**: from the vehicle's observation (:mod:`ecorust.control.observation`):
  the state of its signal link, the time left in that state and the times to the next two green
  onsets, the link's green share and the fixed-time cycle. These are the fields of a SAE J2735
  SPaT message (min/max end time per movement) for a fixed-time controller.
- **Its own state and the queue ahead in its lane**: distance to the stop line and speed of every
  vehicle in the same lane ahead of it (``Simulation.step_arrays()``: lane, distance to the stop
  line, speed). A roadside unit with stop-bar and advance detection or a camera/radar tracker
  gives the count and positions of stopped and slow vehicles per lane (and connected vehicles
  report their own state, SAE J2735 BSM), which is all the queue model uses.
- With ``followers`` > 0 (the platoon option): the distance and speed of the vehicles behind it
  in its lane, from the same detection, to predict how the human drivers behind would follow
  each candidate profile.
- With ``cooperative`` (default): the planned stop-line crossing time of each controlled vehicle
  ahead in its lane whose current plan glides or cruises through — what V2V (SAE J2735 BSM with
  path intent) or the roadside unit that plans every connected vehicle of the approach knows.
  It replaces the queue model's prediction for that vehicle (a human that queues and starts
  ``startup_s`` after the green onset).
- Nothing else: no future arrivals, no other lanes, no turning intentions of others.

The queue model and the DP are documented in the Rust module (``crates/ecorust-control/src/plan.rs``).
Constants measured in SUMO (``bench/simulation.py --discharge``, 3 Salt Lake City intersections,
human drivers, peak): see :data:`QUEUE`.

Commands go through :class:`ecorust.sumo.Simulation`'s ordinary control path (``setSpeed`` to
``v + a·dt`` with speed mode 25: SUMO's safe speed, right of way and red-light checks stay on),
so a plan can never cause a collision or a red-light violation; SUMO brakes a vehicle whose plan
would. While commanded, a vehicle's IDM ``accel`` is raised to the controller's bound
(:attr:`ecorust.sumo.Scenario.lift_accel_limit`, default since session 17): before, SUMO's IDM safe speed
kept every controlled vehicle at or below the human drivers' 0.745 m/s², whatever the plan said. With the
lift, the session-17 defaults (``exit_dp=1``, ``departure_accel=0.5``) and session 22's ``stop_penalty=-10``
without the car-following cap (``safe_follow=0``), the §3 protocol (40 Salt Lake City intersections × 5 seeds ×
1,500 steps, peak, 95 % bootstrap over intersections) gives 16.58 % [14.82, 18.44] at 100 % under neuralmoves
and 14.15 % [12.29, 16.22] under ``study`` (throughput +16.5 %, upstream wait 60.6 s per vehicle against human's
72.0 s; GLOSA 3.15 %), 4.35 % [3.75, 4.99] at 20 % and 2.40 % [2.10, 2.70] at 10 % under neuralmoves (GLOSA
0.68 % [0.24, 1.19] and 0.20 % [−0.02, 0.41]); with session 17's 10 g the same protocol gave 14.78 % [12.88,
16.77], 4.30 % and 2.38 %. But without the cap a plan can close fast on a queue tail and leave the stop to SUMO's
safe speed: six times human's conflicts under 0.5 s of TTC. The default cap (``safe_follow=2``, see there) removes
them and costs 1.87 points at 100 %: 14.71 % [12.93, 16.51] under neuralmoves, 11.64 % [9.64, 13.70] under
``study``, throughput +14.8 %. ``plan:suite=study,stop_penalty=10,safe_follow=0`` gives 21.32 % [18.79, 23.93]
under ``study``. At 100 % most of it is
the faster queue discharge, not the plan: ``brisk`` (:class:`ecorust.control.BriskController`, SUMO's IDM at the
same 2 m/s², no planning) gives 19.49 % [17.26, 21.67] under neuralmoves (throughput +24.7 %) and 9.22 % [6.39,
12.17] under ``study``; at 20 % and 10 % ``plan`` is level with it under neuralmoves and ahead under ``study``.
The figures below predate the lift (issue-13 note, sessions 17–22). Each vehicle is considered for a new plan every :attr:`PlanSettings.replan` seconds
(default 2 s = 4 steps of 0.5 s; staggered, as vehicles enter at different times) and follows
its plan in between (planned speed at its current distance plus a correction with time constant
1 s). Its inputs are recomputed then, and the plan is kept (up to :attr:`PlanSettings.hold`,
6 s) when they still hold — the arrival window and the release from a stop moved by less than
the time bin, the place to stop by less than 1 m, the vehicle within one speed step of its
planned speed — since re-planning would give the same profile; this halves the plans made.

The glide-vs-stop choice adds ``stop_penalty`` to the stop profile's CO2 (+10 g when planned with ``study``,
since session 23; otherwise −10 g since session 22: a
glide is kept only when it saves more than 10 g over stopping, because its slow column costs the lane more than
a standing start once controlled vehicles start at up to 2 m/s²; before the lift it was +10 g, a price on the
standing start, which a human-paced queue discharge made costly). The history below is of the +10 g default.
Measured on the 40 real Salt Lake City
intersections (5 seeds × 1,500 steps, peak, neuralmoves, 95 % bootstrap over intersections), the
two together move ``plan`` at 100 % adoption from −0.0 % [−1.5, 1.4] to 2.95 % [0.64, 5.44] and
at 20 % from 1.0 % [0.4, 1.7] to 1.34 % [0.50, 2.26] (issue-13 note, session 6). With the
departure fixed on 20-mph approaches and controlled vehicles yielding to the lane changes they
block (:attr:`ecorust.sumo.Scenario.yield_to_lane_changes`), the same protocol gives 4.47 %
[2.53, 6.47] at 100 % (throughput +2.2 % [0.6, 4.3] against human), 1.30 % [0.42, 2.23] at 20 %
and 0.80 % [0.33, 1.42] at 10 % (issue-13 note, session 12). E counts only the vehicles that complete
the approach: at 100 % ``plan`` adds 3.9 s of upstream waiting per vehicle, and net of it (priced at
idle) the 100 % figure is 2.94 % [1.20, 4.76] (20 %: 1.17 %, 10 %: 0.69 %; issue-13 note, sessions 13–14).
Against SUMO's GLOSA advising at the control-active intersection only, the same protocol gives ``plan``
+1.32 points [+0.03, +2.76] at 100 % by E (off-peak +1.56 [+0.05, +3.21]) and −0.55 [−1.62, +0.51] net of the
upstream wait (off-peak −0.18 [−1.39, +1.08]); at 20 % and 10 % it is ahead by both (session 14).

Controller spec: ``plan`` or ``plan:suite=NAME,temperature=20,humidity=50,replan=2,...`` (any
field of :class:`PlanSettings`). The suite must be the one the run is scored with (the CLI and
the benches pass it; the default is the default scoring: ``neuralmoves`` at 20 °C / 50 %).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from ecorust.control import ACCEL_BOUNDS_MPS2, FEATURES, Controller, parse_settings_spec
from ecorust.exceptions import ConfigError, SimulationError

__all__ = ["PlanSettings", "PlanController", "parse_plan", "rate_tables", "QUEUE", "STOP_PENALTY_G", "plan_single"]

logger = logging.getLogger(__name__)
_F = {name: index for index, name in enumerate(FEATURES)}

#: Rate-table grid: speeds 0, 0.5, ... m/s; accelerations −3.5 … 2.5 m/s² by 0.25.
SPEED_STEP, ACCEL_MIN, ACCEL_STEP, ACCELS = 0.5, -3.5, 0.25, 25

#: Queue-discharge constants of the planner, measured on SUMO's human drivers (see module doc).
QUEUE = {
    "saturation_headway_s": 2.8,
    "startup_s": 4.0,
    "human_accel": 1.5,
    "spacing_m": 7.5,
    "standing_mps": 0.5,
    "green_margin_s": 1.0,
    "ego_lead_s": 1.0,
    "moving_headway_s": 1.5,
}


#: Default :attr:`PlanSettings.stop_penalty` (g) per planning suite (``default``: every suite not listed).
STOP_PENALTY_G = {"default": -10.0, "study": 10.0}


@dataclass(frozen=True)
class PlanSettings:
    """Settings of controller ``plan`` (defaults are the documented ones)."""

    suite: str = "neuralmoves"
    """Emission suite whose rates are minimised (the run's scoring suite)."""
    temperature: float = 20.0
    humidity: float = 50.0
    replan: float = 2.0
    """Seconds between re-plans of a vehicle (k = 4 steps of 0.5 s)."""
    time_value: float = 1.0
    """Value of time (g/s) on the departure, for unconstrained approaches and late crossings."""
    stages: float = 20
    speed_step: float = 1.0
    """Speed grid step (m/s). Finer grids plan cheaper profiles offline and raise throughput, but their
    CO2 gain in SUMO does not hold on held-out intersections. On the 40 real Salt Lake City
    intersections (3 seeds, 600 steps, peak, 100 %, neuralmoves, 95 % bootstrap over intersections),
    paired with the default, 0.5 m/s gives +0.41 points [−0.25, +1.04] and 0.25 m/s +0.51 [−0.23, +1.25].
    On the tuning half alone they gave +1.05 and +1.50, on the other half −0.24 and −0.50. They cost 2.8×
    and about 10× the default's CPU (issue-13 note, session 11)."""
    time_step: float = 1.0
    """Time bin (s) of the timed DP; also the tolerance of a kept plan's window. 0.5 s gains +0.51 points
    [+0.10, +0.92] over the default on the 40 Salt Lake City intersections (protocol of ``speed_step``):
    +0.73 on the tuning half, +0.28 [−0.09, +0.66] on the held-out half. It costs 1.12× the default's CPU.
    Under the longer protocol (5 seeds × 1,500 steps, peak, 100 %, neuralmoves) it gave +0.53 [−0.04, +1.07]
    before the session-12 traffic fixes and +0.14 [−0.32, +0.58] after them (E 4.62 % [2.70, 6.69] against
    4.47 % [2.62, 6.50]), so the default stays 1 s (issue-13 note, sessions 11 and 16)."""
    slack: float = 20.0
    allow_stop: float = 1.0
    tau: float = 1.0
    accel_max: float = ACCEL_BOUNDS_MPS2[1]
    accel_min: float = -2.5
    departure_accel: float = 0.5
    """Sets the departure stretch past the stop line: long enough to reach the speed limit from rest at this
    acceleration (m/s²; kernel ``departure_accel``), so the DP may depart as gently as this and no more
    gently; with ``exit_dp=0`` it also caps the acceleration past the line. Default 0.5 since session 17
    (before: 1.0, which kept the departure DP from the gentle accelerations that ``study`` prices near idle;
    see ``exit_dp``)."""
    hold: float = 6.0
    """Longest time (s) a plan is kept while its inputs hold (window, release and stop place
    within 1 s / 1 m, speed within one grid step of the plan); 0 re-plans every ``replan`` s."""
    followers: float = 0.0
    """Weight of the human followers' predicted CO2 when choosing between gliding to the window and
    stopping (0: the vehicle's own CO2 only). With ``followers=1`` the up to ``follower_count``
    human vehicles behind it in its lane (up to the next controlled one) are predicted as IDM
    drivers behind its planned profile, stopping for red (kernel ``follower_co2``). Measured on
    20 real Salt Lake City intersections (3 seeds, 600 steps, peak, neuralmoves, 95 % bootstrap
    intervals): it raises throughput and lowers the CO2 cut (0.49 % [−0.17, 1.28] against 0.69 %
    [0.21, 1.24] at 10 %, 0.47 % [−0.59, 1.63] against 1.36 % [0.37, 2.43] at 50 % adoption), so
    it is off by default (issue-13 note, session 5)."""
    follower_count: float = 5
    stop_penalty: float | None = None
    """Grams added to the stop profile's CO2 in the glide-vs-stop choice (0: the vehicle's own CO2
    only). Positive: a price for the standing start, which clears fewer vehicles per green than a queue
    that arrives moving; negative: a price on the glide, whose slow column behind it stores fewer vehicles
    in the lane than a standing queue and holds up the upstream green's platoon. ``None`` (the default): the
    planning suite's own value, :data:`STOP_PENALTY_G` (−10 g, since session 22; +10 g for ``study``, since
    session 23), read by :attr:`stop_penalty_g`.

    The two suites lean opposite ways. A likely reason: under neuralmoves a glide costs little (coasting is
    priced near idle), so the planner glides where a stop and a 2 m/s² start would clear the lane faster, and
    −10 g tilts it toward the stop; under ``study`` a gentle start (up to about 0.75 m/s²) is priced near idle,
    so the planner stops and starts gently where gliding in would keep the queue moving, and +10 g tilts it
    back. Measured, planned and scored with ``study`` (session 23; Salt Lake City intersections 0–20, seeds 0–1,
    peak, 100 %, with the car-following cap, paired, 95 % bootstrap over intersections): +10 g gives +3.07
    points [+1.60, +4.75] over −10 g (21.27 % against 18.2 %). Under the §3 protocol (all 40, 5 seeds, peak,
    100 %) +2.66 [+1.85, +3.51] (19.66 % against 16.99 %), and on the runs it was not chosen on (SLC 21–39; SLC
    0–20 seeds 2–4) +2.41 [+1.42, +3.26] and +2.85 [+1.27, +4.40]; 20 % and 10 % in the issue-13 note, session 23.

    Session 22 (after the lift of session 17, which lets a stopped controlled vehicle start at up to
    2 m/s²; 40 Salt Lake City intersections, peak, 100 %, paired with +10 g, 95 % bootstrap over
    intersections): on seeds 0–1, 0 / −10 / −30 g give +1.56 [+0.80, +2.25] / +1.87 [+0.97, +2.77] /
    −2.94 [−4.08, −1.86] points under neuralmoves and +1.67 / +2.26 / −3.50 under ``study``. −10 g on 5
    seeds: 16.58 % [14.82, 18.44] against 14.78 % (+1.80 [+1.06, +2.55]; on the held-out seeds 2–4 +1.76
    [+1.04, +2.46]), ``study`` 14.15 % against 11.90 % (+2.24 [+1.29, +3.16]); throughput +16.5 % against
    +14.6 %, upstream wait 60.6 s against 65.7 s (human 72.0 s); at 20 % and 10 % level with +10 g (+0.05
    [−0.60, +0.64] and +0.02 [−0.52, +0.40] points). The history of the +10 g default follows.

    Chosen (+10 g) on the even-numbered 20 of the 40 Salt Lake City intersections (3
    seeds, 600 steps, peak, neuralmoves, 95 % bootstrap over intersections): E at 100 % adoption
    2.04 % [0.44, 3.67] / 2.93 % [0.65, 5.06] / 2.94 % [0.52, 5.38] / 3.14 % [0.62, 5.49] /
    2.28 % [−0.37, 4.88] for 0 / 10 / 15 / 20 / 30 g (throughput against human −2.6 / +0.3 / +1.6 /
    +2.4 / +2.7 %), at 20 % 1.00 % [0.30, 1.76] / 1.17 % [0.25, 2.15] / 0.94 % [−0.02, 2.06] /
    0.78 % [−0.28, 1.95] for 0 / 10 / 15 / 20 g; 10 g is best at 20 % and within 0.2 points of the
    best at 100 % (the intervals all overlap). The 40-intersection run (issue-13 note, session 6)
    reports the odd-numbered 20 apart, as held out.

    Re-measured with the upstream wait (issue-13 note, session 15; all 40 intersections, 3 seeds, 600
    steps, peak, 100 %, paired with the default): 5 g / 0 g change E by −0.25 [−0.77, +0.14] / −0.51
    [−1.22, +0.07] points and E net of the upstream wait by +0.20 [−0.12, +0.55] / +0.16 [−0.44, +0.65];
    the upstream wait falls from 30.4 to 29.5 / 29.1 s per vehicle (human 28.3 s), throughput against
    human from +2.2 % to +1.1 % / −0.3 %. Under the longer protocol (5 seeds × 1,500 steps, peak, 100 %)
    0 g is worse: E −2.40 points [−3.88, −1.02] and E net of the wait −1.31 [−2.67, −0.01] paired with the
    default, so the default stayed 10 g until the lift (session 22, above). As an extra candidate of the zero-shot choice beside ``plan`` and
    GLOSA it adds 0.34 points in sample and 0.09 ranked on other seeds under that protocol."""
    cooperative: float = 1.0
    """1 (default): a controlled vehicle ahead that plans to glide or cruise through is predicted to cross
    the stop line when its plan says (V2V, or the roadside unit that plans every connected vehicle
    of the approach), instead of as a human that queues and starts up ``startup_s`` after the
    green onset. 0: the queue model for every vehicle ahead (the controller before session 6).
    Measured on 20 real Salt Lake City intersections (3 seeds, 600 steps, peak, neuralmoves, 95 %
    bootstrap over intersections): E at 100 % adoption 2.04 % [0.44, 3.67] against 0.89 % [−0.35,
    2.18], throughput −2.6 % against −4.2 % against human; at 20 % 1.00 % [0.30, 1.76] against
    0.85 % [0.19, 1.63] (issue-13 note, session 6)."""
    leader_release: float = 0.0
    """1: a vehicle standing at its planned stop starts as soon as the vehicle directly ahead of it
    in its lane moves off (as a human driver does), instead of at its planned release. Measured
    with ``cooperative=1`` on the same 20 intersections at 100 % (neuralmoves): no effect (E 2.04 %
    with and without it, throughput −2.65 / −2.61 %), so it is off by default."""

    tube: float = 0.0
    """Half-width (m/s) of the speed tube of the timed DP (0: off, the whole grid). With a
    ``speed_step`` finer than ``coarse_step``, the timed DP (the glide to the arrival window) runs
    first on the ``coarse_step`` grid and then on the fine grid only within ``tube`` m/s of that
    coarse profile, and the better of the two glides is kept (kernel ``tube``). On the kernel's
    timing set (4,000 plans, 0.25-m/s grid) ±1 / ±2 m/s cost 0.26× / 0.39× the whole grid's time
    and their glides 1.2 % / 0.3 % more CO2. On 20 real Salt Lake City intersections (3 seeds, 600
    steps, peak, 100 %, neuralmoves, 95 % bootstrap over intersections) ±1 / ±2 m/s give 3.31 %
    [1.28, 5.28] / 3.44 % [1.18, 5.72] at 1.9 / 2.7× the default's CPU, against 2.93 % [0.65,
    5.06] for the default and 4.44 % [2.36, 6.54] for the whole 0.25-m/s grid (about 10×): paired
    with the default the gain is not shown (+0.37 [−0.58, 1.35] / +0.50 [−0.40, 1.54] points), so
    it is off by default (issue-13 note, session 8). The whole grid's gain on that half does not
    hold on the other 20 intersections either (see ``speed_step``)."""
    coarse_step: float = 1.0
    """Speed step (m/s) of the coarse pass of the tube."""
    min_stage: float = 3.0
    """Shortest distance stage (m) of the DP. The kernel lengthens it further, so that one speed step
    is reachable at the top speed: about 8.7 m at 16 m/s on the 1-m/s grid. Longer stages make the
    grid's smallest acceleration (about v·Δv/Δs) finer and the planner cheaper. They also stretch the
    departure to ``10 × min_stage`` and the restart from a stop.

    On the 20 even-numbered Salt Lake City intersections (3 seeds, 600 steps, peak, 100 %, neuralmoves,
    95 % bootstrap over intersections), 15 / 30 / 50 m change E by +0.17 / +0.53 / −0.13 points
    against the default, none beyond its interval, and raise throughput by 3–4 % against human. On
    all 40 intersections, 30 m changes E by −0.01 points [−0.76, +0.72] and throughput by +2.7 %
    [0.7, 4.6]. It costs 0.69–0.73× the default's CPU (issue-13 note, session 11). Those runs predate
    the fix of the default's departure on 20-mph approaches (session 12), which 30-m stages did not
    have: at intersections 1, 19 and 36 the default lost about 20 % of the throughput, and 30 m none."""

    creep_gap: float = 0.0
    """Free space (m: the gap to the rear of the vehicle ahead beyond the vehicle's own minGap) that
    must open ahead of a controlled vehicle holding in a creeping queue before it moves up (0: off,
    the default). A controlled vehicle slower than
    ``creep_mps`` that has closed up to within ``creep_close`` m of free space behind a vehicle
    slower than ``creep_mps`` that is not starting off (accelerating by less than ``creep_start``
    m/s² over the last step) comes to rest and holds, until the free space ahead reaches
    ``creep_gap`` or the vehicle ahead reaches ``creep_mps`` or starts off; then it follows its plan
    again and closes up in one move. No vehicle holds within ``creep_entry`` m of the start of its
    lane. Under neuralmoves creeping at 1 m/s costs about twice idling (1.56 against 0.79 g/s for a
    2015 gasoline car), so covering a gap in one move after standing should cost less.

    Measured on the 40 Salt Lake City intersections (3 seeds, 600 steps, peak, 100 %, neuralmoves,
    paired with ``plan``, 95 % bootstrap over intersections), ``creep_gap=20`` gives +0.04 points
    [−0.23, +0.37] (throughput against human +1.6 % against ``plan``'s +2.2 %), so it is off by
    default. Without the entry guard (``creep_entry=0``) it gives +1.30 [+0.76, +1.91], but throughput
    falls to +0.1 % and the mean upstream wait rises from 30.4 to 33.6 s (human 28.3 s): a gap held
    near the lane start keeps vehicles from entering the approach. Fewer vehicles then share the
    approach, which lowers the CO2 per vehicle that completes it. The vehicles kept out wait
    upstream, and E does not count that wait (issue-13 note, session 13)."""
    entry_free: float = 0.0
    """Distance (m) from the start of its lane within which a controlled vehicle does not slow for its
    plan (0: off, the default): there it is commanded at least the acceleration toward the speed
    limit (SUMO's safe speed still applies), so that a glide does not keep the next vehicles from
    entering. On the 40 Salt Lake City intersections (2 seeds, 600 steps, peak, 100 %, neuralmoves,
    95 % bootstrap over intersections) ``entry_free=50`` removes most of ``plan``'s extra upstream
    wait (+0.4 s per vehicle against human, ``plan`` +2.1 s) but costs 1.64 points of E [−2.26,
    −1.09] paired with ``plan``, and more than the wait is worth (E net of the upstream wait priced at
    idle 0.99 % against ``plan``'s 1.91 %): the glides that begin at the lane start carry much of the
    gain (issue-13 note, session 13)."""
    pack: float = 0.0
    """Distance (m) from the start of its lane (0: off, the default). When the rearmost vehicle in a lane
    is within ``pack`` m of the lane start and slower than ``pack_mps``, the queue or the slow platoon
    of that lane reaches back to its entry, and every controlled vehicle in the lane drives toward
    the speed limit behind its leader (SUMO's safe speed keeps the gap) instead of holding back for
    its plan. A glide spreads the vehicles of a red over more road than a standing queue does. On an
    approach whose storage is in demand, the vehicles that no longer fit wait upstream, where E does
    not count them (at SLC 16, off-peak, ``plan`` keeps 14.0 vehicles on leg B on average against
    human's 22.6).

    Measured on the 40 Salt Lake City intersections (3 seeds, 600 steps, peak, 100 %, neuralmoves, paired
    with ``plan``, 95 % bootstrap over intersections), ``pack=30,pack_mps=2`` gives −0.55 points [−1.05,
    −0.17] and ``pack=30,pack_mps=5`` −1.92 [−2.86, −1.13]. They cut the upstream wait by only 0.6 and
    1.5 s per vehicle of ``plan``'s 2.2 s, and E net of the upstream wait falls too (1.67 % and 0.76 %
    against 1.94 %), so it is off by default (issue-13 note, session 14)."""
    pack_mps: float = 5.0
    entry_busy: float = 0.0
    """Distance (m) from the start of its lane (0: off, the default) within which a controlled vehicle
    does not slow for its plan while another vehicle follows it within ``entry_gap`` m (SUMO's
    follower, across the upstream ghost junction and its feeder): a glide that begins at the lane
    start holds up the platoon the upstream signal discharges behind it, and the vehicles that do
    not get through that green wait on the feeders. It is ``entry_free`` applied only where a
    vehicle is behind (what a follower's BSM or the roadside unit's detection gives).

    Measured on the 40 Salt Lake City intersections (3 seeds, 600 steps, peak, 100 %, neuralmoves, 95 %
    bootstrap over intersections), ``entry_busy=60,entry_gap=20`` removes ``plan``'s extra upstream wait
    (28.4 s per vehicle against human's 28.3 s and ``plan``'s 30.4 s) but costs 1.43 points of E [−2.08,
    −0.87] paired with ``plan``, and E net of the upstream wait falls too (1.49 % against 1.94 %): the
    column of gliding vehicles that crawls from the lane start then crawls further down the approach
    instead (issue-13 note, session 15). Off by default."""
    entry_gap: float = 30.0
    """Gap (m) under which ``entry_busy`` applies: SUMO's ``getFollower`` gap, the follower's front to the
    vehicle's rear less the follower's minGap (a follower closer than its minGap, a negative gap, does not
    count)."""
    distance_price: float = 0.0
    """Price (g per second per km of distance from the stop line) that the timed DP adds to each second
    of a glide where it is spent (0: off, the default; kernel ``distance_price_g_per_s_km``). It ranks the
    glides that cross in the window: priced, a glide keeps its speed longer and spends its slow seconds
    nearer the stop line, instead of coasting down from where it entered the approach, so that the
    vehicles behind it can still enter. The glide-vs-stop choice compares priced costs too (a stop is
    priced for its approach and for its wait where it stands); the plan's CO2 stays its own CO2.

    Measured under the §3 protocol (40 Salt Lake City intersections × 5 seeds × 1,500 steps, peak, 100 %,
    neuralmoves, 95 % bootstrap over intersections), ``distance_price=5`` removes ``plan``'s extra upstream
    wait (72.5 s per vehicle against human's 72.0 s and ``plan``'s 75.9 s) but costs 2.84 points of E
    [−4.45, −1.38] paired with ``plan`` (1.63 % [0.71, 2.58] against 4.47 % [2.62, 6.50]), and E net of
    the upstream wait falls too (−1.48 points [−2.78, −0.22]): under neuralmoves the glides' gain is the
    coast down from where they enter (issue-13 note, session 16). Off by default."""
    exit_dp: float = 1.0
    """1 (the default since session 17): past the stop line (in the junction and on the exit leg) a
    controlled vehicle accelerates as the departure DP of its rate table and speed limit does from its
    current speed (kernel ``exit_dp``: the DP's first stage, as if the departure stretch began where the
    vehicle is, interpolated between grid speeds), so the departure is priced with the suite's rates as the
    approach is. 0: the rule ``min((limit − speed) / tau, departure_accel)`` of runs before.

    On the 40 Salt Lake City intersections (2 seeds, 600 steps, peak, 100 %, 95 % bootstrap over
    intersections), with the controlled vehicles' IDM acceleration limit lifted
    (:attr:`ecorust.sumo.Scenario.lift_accel_limit`), ``exit_dp=1,departure_accel=0.5`` gives +0.76 points
    [+0.30, +1.28] of E under neuralmoves over the rule with ``departure_accel=1`` (6.23 % [4.48, 8.09]
    against 5.47 %). Planned against ``study`` (``suite=study``) and scored with it, E is 15.29 % [13.24,
    17.31] against −0.12 % with the rule: ``study`` prices accelerations up to about 0.75 m/s² near idle
    (a 2015 gasoline car at 8 m/s: 0.79 g/s) and 1 m/s² at four times that (3.40 g/s), and the rule
    accelerated at 1 m/s² (issue-13 note, session 17)."""
    exit_accel: float = 0.0
    """Acceleration cap (m/s²) of a controlled vehicle past the stop line, in the junction and on the exit
    leg (0, the default: the kernel's rule, ``departure_accel``, or ``exit_dp``): it accelerates toward the
    speed limit at ``min((limit − speed) / tau, exit_accel)``. It overrides ``exit_dp`` (the kernel's
    past-the-line command, Rust ``ExitRule::command``)."""
    safe_follow: float = 2.0
    """Comfortable deceleration ``b`` (m/s²) of a car-following cap on the plan (0: off; default 2 since
    session 22). With ``safe_follow=b`` a controlled vehicle on the approach is commanded at most the IDM
    acceleration behind the vehicle directly ahead of it in its lane, ``a_max (1 − (s*/s)²)`` with ``s* = s0
    + max(0, v T + v Δv / (2 √(a_max b)))`` (Treiber et al. 2000, without the free-road term; ``a_max`` the
    plan's ``accel_max``, ``s0`` the vehicle's minGap, ``T`` = ``safe_headway``, ``Δv`` the closing speed,
    ``s`` the gap). It brakes early and gently where a plan closes fast on a vehicle that stands or slows
    (a queue tail further back than predicted), which SUMO's safe speed otherwise leaves to a late, hard
    stop. SUMO's safe speed stays on either way.

    Measured (issue-13 note, session 22; 40 Salt Lake City intersections, peak, 100 %, 1,500 steps, 95 %
    bootstrap over intersections): without it, ``plan`` (−10 g) has six times human's conflicts closer than
    0.5 s of TTC (14.0 against 2.3 per run, 2 seeds, SUMO's SSM device), nearly all with a controlled
    vehicle closing on its leader on the approach, at DRAC up to 9 m/s² and beyond. ``safe_follow=2`` (with
    ``safe_headway=1``) costs 1.87 points [1.56, 2.23] of E under neuralmoves (14.71 % [12.93, 16.51]
    against 16.58 %, 5 seeds; ``study`` 11.64 % against 14.15 %; throughput +14.8 % against +16.5 %). A
    shorter headway keeps E (``safe_headway=0``: +0.03 points [−0.07, +0.12]; ``safe_follow=3,
    safe_headway=0.5``: −0.09 [−0.29, +0.11]; seeds 0–1) but not the safety: at SLC 9 (seed 0) they leave
    58–82 conflicts under 0.5 s where ``safe_headway=1`` leaves none (human 2). At 20 % and 10 % adoption the cap
    costs nothing measurable: 4.19 % [3.52, 4.97] and 2.31 % [1.95, 2.72] under neuralmoves, paired with the runs
    without it −0.16 [−0.52, +0.27] and −0.09 [−0.31, +0.15] points (5 seeds, peak; issue-13 note, session 23)."""
    safe_headway: float = 1.0
    """Time headway ``T`` (s) of ``safe_follow`` (the closing-speed term alone does not stop the hard brakes:
    see ``safe_follow``)."""
    safe_idm: float = 0.0
    """1: ``safe_follow``'s desired gap ``s*`` is the vehicle's own calibrated human driver's (its demand row's IDM
    ``tau_s`` as ``T`` and ``√(a b)`` of its ``accel_mps2`` and ``decel_mps2`` in the closing-speed term) instead
    of ``safe_headway`` and ``√(accel_max · safe_follow)``; the cap's scale stays the plan's ``accel_max`` (0: off,
    the default). The calibrated posterior (IntersectionZoo) has a short headway (T 0.43 s on average) and a
    small ``√(a b)`` (about 1.1 m/s², against 2 for ``safe_follow=2``): a driver that keeps close but brakes
    early when it closes on a slower vehicle.

    Not safe with the plan's accelerations: on SLC 0 and 9 (peak, 100 %, seed 0, 1,500 steps, SUMO's SSM device)
    ``safe_idm=1`` leaves 68 and 78 conflicts under 0.5 s of TTC, all with a controlled ego, and a largest DRAC of
    22.4 and 15.7 m/s², where the default cap leaves 2 and 0 (3.4 and 2.2 m/s²) and human driving 0 and 2 (2.8 and
    4.9 m/s²). The calibrated drivers' short headway is safe behind their own gentle acceleration (0.745 m/s²), not
    behind a plan that departs at up to 2 m/s² and closes up on a slower human leader (issue-13 note, session
    23). Off by default."""
    creep_close: float = 3.0
    creep_mps: float = 3.0
    creep_start: float = 0.5
    creep_entry: float = 60.0
    queue_headway: float = QUEUE["saturation_headway_s"]
    """Saturation headway (s) of the queue model: the predicted time between the stop-line crossings of
    two vehicles that discharge from a standing queue (kernel ``QueueSettings::saturation_headway_s``;
    default :data:`QUEUE`'s, measured on SUMO's human drivers). A controlled vehicle standing in the queue
    is released from its stop at the time the model predicts, so this sets how fast a queue of controlled
    vehicles discharges too."""
    queue_startup: float = QUEUE["startup_s"]
    """Time (s) from the green onset to the crossing of the vehicle at the head of a standing queue
    (kernel ``startup_s``; default :data:`QUEUE`'s)."""
    queue_accel: float = QUEUE["human_accel"]
    """Acceleration (m/s²) of the vehicles ahead when predicting their crossing (kernel ``human_accel``;
    default :data:`QUEUE`'s)."""
    queue_moving: float = QUEUE["moving_headway_s"]
    """Headway (s) behind a vehicle ahead that crosses without having stopped (kernel
    ``moving_headway_s``; default :data:`QUEUE`'s)."""

    def queue(self) -> dict[str, float]:
        """The queue model's constants: :data:`QUEUE` with this spec's ``queue_*`` settings."""
        return {**QUEUE, "saturation_headway_s": self.queue_headway, "startup_s": self.queue_startup,
                "human_accel": self.queue_accel, "moving_headway_s": self.queue_moving}

    @property
    def stop_penalty_g(self) -> float:
        """:attr:`stop_penalty`, or the planning suite's default (:data:`STOP_PENALTY_G`) where it is ``None``."""
        if self.stop_penalty is not None:
            return float(self.stop_penalty)
        return STOP_PENALTY_G.get(self.suite, STOP_PENALTY_G["default"])

    def kernel(self) -> dict[str, float]:
        """The kernel's setting names and values."""
        return {
            "stages": float(int(self.stages)), "speed_step": self.speed_step, "time_step_s": self.time_step,
            "slack_s": self.slack, "allow_stop": self.allow_stop, "tau_s": self.tau, "accel_max": self.accel_max,
            "accel_min": self.accel_min, "departure_accel": self.departure_accel, "time_value_g_per_s": self.time_value,
            "hold_s": self.hold, "follower_weight": self.followers, "follower_count": float(int(self.follower_count)),
            "cooperative": float(self.cooperative != 0), "leader_release": float(self.leader_release != 0),
            "stop_penalty_g": self.stop_penalty_g, "tube_mps": self.tube, "coarse_step": self.coarse_step,
            "min_stage_m": self.min_stage, "distance_price_g_per_s_km": self.distance_price,
            "exit_dp": float(self.exit_dp != 0), "exit_accel": self.exit_accel,
        }


def parse_plan(argument: str | None) -> PlanSettings:
    """``"suite=neuralmoves,replan=1"`` → :class:`PlanSettings` (:class:`ConfigError` on bad input)."""
    known = {field.name for field in fields(PlanSettings)}
    settings = PlanSettings(**parse_settings_spec("plan", argument, known, text={"suite"}))
    if not settings.entry_busy >= 0 or not settings.entry_gap > 0:
        raise ConfigError(f"plan setting out of range in `{argument}`: entry_busy must be ≥ 0 and entry_gap > 0 "
                          f"(got entry_busy={settings.entry_busy}, entry_gap={settings.entry_gap})")
    if not (settings.safe_follow >= 0 and math.isfinite(settings.safe_follow) and settings.safe_headway >= 0
            and math.isfinite(settings.safe_headway)):
        raise ConfigError(f"plan setting out of range in `{argument}`: safe_follow and safe_headway must be finite "
                          f"numbers ≥ 0 (got safe_follow={settings.safe_follow}, safe_headway={settings.safe_headway})")
    if not settings.distance_price >= 0 or not math.isfinite(settings.distance_price):
        raise ConfigError(f"plan setting out of range in `{argument}`: distance_price must be a finite number ≥ 0 "
                          f"(got distance_price={settings.distance_price})")
    if not settings.tube >= 0 or not settings.coarse_step > 0:
        raise ConfigError(f"plan setting out of range in `{argument}`: tube must be ≥ 0 and coarse_step > 0 "
                          f"(got tube={settings.tube}, coarse_step={settings.coarse_step})")
    queue = {"queue_headway": settings.queue_headway, "queue_startup": settings.queue_startup,
             "queue_accel": settings.queue_accel, "queue_moving": settings.queue_moving}
    bad = [f"{name}={value}" for name, value in queue.items()
           if not math.isfinite(value) or value < 0 or (name == "queue_accel" and value == 0)]
    if bad:
        raise ConfigError(f"plan setting out of range in `{argument}`: the queue_* settings must be finite and ≥ 0, "
                          f"queue_accel > 0 (got {', '.join(bad)})")
    return settings


_TABLES: dict[tuple, np.ndarray] = {}


def rate_tables(suite: Any, models: np.ndarray, conditions: Sequence[tuple[float, float]], max_speed: float) -> np.ndarray:
    """CO2 rates ``(models, speeds, ACCELS)`` g/s of ``Suite.rate_g_per_s`` on the planner's grid.

    Averaged over ``conditions`` ((°C, %) pairs; the run scores their mean). Grade 0. Zero-emission
    vehicles (model −1) get the rates of the first real model (their CO2 is 0 whatever they do;
    their profile matters only to the vehicles behind). Each model's table is cached per suite,
    conditions and grid.
    """
    from ecorust.emissions import load_suite

    suite_obj = load_suite(suite) if isinstance(suite, str) else suite
    speeds = int(math.ceil(max_speed / SPEED_STEP)) + 2
    v, a = np.meshgrid(np.arange(speeds) * SPEED_STEP, ACCEL_MIN + np.arange(ACCELS) * ACCEL_STEP, indexing="ij")
    real = [int(m) for m in models if m >= 0]
    out = np.zeros((len(models), speeds, ACCELS))
    for position, model in enumerate(models):
        model = int(model) if model >= 0 else (real[0] if real else -1)
        if model < 0:
            continue
        # Cached per model (a run's vehicles are a different mix of the same models).
        key = (getattr(suite_obj, "name", str(suite)), model, tuple(conditions), speeds)
        table = _TABLES.get(key)
        if table is None:
            index = np.full(v.size, model, dtype=np.int64)
            total = np.zeros(v.size)
            for temperature, humidity in conditions:
                total += suite_obj.rate_g_per_s(v.ravel(), a.ravel(), np.zeros(v.size), index, temperature, humidity)
            table = _TABLES[key] = (total / len(conditions)).reshape(v.shape)
        out[position] = table
    return out


def _windows(observations: np.ndarray) -> np.ndarray:
    """``(n, 3, 2)`` green windows (s from now) of each vehicle's link, from its observation."""
    o = np.asarray(observations, dtype=np.float64)
    green = o[:, _F["signal_green"]] > 0.5
    left = o[:, _F["time_left_in_state"]] * 120.0
    g1 = o[:, _F["time_to_green_1"]] * 120.0
    g2 = o[:, _F["time_to_green_2"]] * 240.0
    cycle = o[:, _F["cycle"]] * 180.0
    duration = np.maximum(o[:, _F["green_share"]] * cycle, 1.0)
    out = np.empty((len(o), 3, 2))
    first_start = np.where(green, 0.0, g1)
    first_end = np.where(green, left, g1 + duration)
    out[:, 0, 0], out[:, 0, 1] = first_start, first_end
    out[:, 1, 0], out[:, 1, 1] = g2, g2 + duration
    out[:, 2, 0], out[:, 2, 1] = g2 + cycle, g2 + cycle + duration
    return out


def _leaders(lane: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Index of the vehicle directly ahead in the same lane (the next smaller distance to the stop line among
    the approach vehicles of that lane; −1: none)."""
    order = np.lexsort((distance, lane))
    leader = np.full(len(lane), -1, dtype=np.int64)
    same = lane[order][1:] == lane[order][:-1]
    leader[order[1:][same]] = order[:-1][same]
    return leader


class PlanController(Controller):
    """Controller ``plan[:SETTINGS]`` (see the module documentation)."""

    name = "plan"

    def __init__(self, settings: PlanSettings | None = None):
        self.settings = settings or PlanSettings()
        self._planner: Any = None
        self._simulation: Any = None
        self._table_of_row: np.ndarray = np.zeros(0, np.int64)
        if self.settings.replan < 0 or self.settings.stages < 1:
            raise ConfigError(f"plan settings out of range: {asdict(self.settings)}")

    def reset(self, seed: int, context: dict[str, Any] | None = None) -> None:
        from ecorust._core import Planner
        from ecorust.sumo import simulation as simulation_module

        context = context or {}
        simulation = context.get("simulation")
        if simulation is None:
            # The live Simulation of this process (libsumo runs one per process).
            simulation = simulation_module._ACTIVE[0] if simulation_module._ACTIVE else None
        if simulation is None or simulation.demand is None:
            raise SimulationError("controller `plan` needs a running ecorust Simulation (its queue and demand)")
        self._simulation = simulation
        vehicles = simulation.demand.vehicles
        from ecorust.emissions import load_suite

        suite = load_suite(self.settings.suite)
        if vehicles.height:
            models = suite.model_index(vehicles["vehicle_class"], vehicles["fuel"], vehicles["model_year"])
        else:
            models = np.zeros(0, np.int64)
        unique, self._table_of_row = np.unique(models, return_inverse=True)
        if len(unique) == 0:
            unique = np.array([0])
        max_speed = max([float(v) for v in vehicles["speed_limit_mps"].to_list()] + [leg.speed_limit_mps for leg in simulation.scenario.legs] + [1.0])
        tables = rate_tables(suite, unique, [(self.settings.temperature, self.settings.humidity)], max_speed * 1.2)
        self._planner = Planner(tables, SPEED_STEP, ACCEL_MIN, ACCEL_STEP, self.settings.kernel(), self.settings.queue(),
                                float(self.settings.replan))
        self._previous: dict[int, tuple[float, float]] = {}
        self._holding: set[int] = set()
        self._min_gap = self._column(vehicles, "min_gap_m", 2.5)
        self._idm_tau = self._column(vehicles, "tau_s", self.settings.safe_headway)
        self._idm_comfort = np.sqrt(np.maximum(self._column(vehicles, "accel_mps2", self.settings.accel_max), 0.01)
                                    * np.maximum(self._column(vehicles, "decel_mps2", max(self.settings.safe_follow, 0.1)), 0.01))
        self._table_of_row = np.asarray(self._table_of_row, dtype=np.int64).reshape(-1)

    @staticmethod
    def _column(vehicles: Any, name: str, default: float) -> np.ndarray:
        """A demand column as float64 (``default`` for every row where the demand has no such column)."""
        if name in vehicles.columns:
            return vehicles[name].to_numpy().astype(np.float64)
        return np.full(vehicles.height, float(default))

    @property
    def plans_made(self) -> int:
        """Plans made since the last :meth:`reset`."""
        return 0 if self._planner is None else int(self._planner.planned)

    def act(self, observations: np.ndarray, vehicle_ids: Sequence[str]) -> np.ndarray:
        if len(observations) == 0:
            return np.zeros(0)
        if self._planner is None:
            raise SimulationError("controller `plan` was not reset")
        state = self._simulation.step_arrays()
        approach = state.role == 0
        rows_all = np.flatnonzero(approach)
        position = {vehicle_id: index for index, vehicle_id in enumerate(state.vehicle_ids)}
        where = np.array([position.get(vehicle_id, -1) for vehicle_id in vehicle_ids], dtype=np.int64)
        # Row among the approach vehicles (−1: in the junction or leaving).
        approach_row = np.full(len(state.vehicle_ids), -1, dtype=np.int64)
        approach_row[rows_all] = np.arange(len(rows_all))
        rows = np.where(where >= 0, approach_row[np.maximum(where, 0)], -1)
        o = np.asarray(observations, dtype=np.float64)
        limit = o[:, _F["speed_limit"]] * 30.0
        speed = np.where(where >= 0, state.speed_mps[np.maximum(where, 0)], o[:, _F["speed"]] * limit)
        keys = np.where(where >= 0, state.index[np.maximum(where, 0)], -1).astype(np.int64)
        table = self._table_of_row[np.maximum(keys, 0)] if len(self._table_of_row) else np.zeros(len(keys), np.int64)
        accel, _ = self._planner.act(
            float(self._simulation.time_s),
            np.ascontiguousarray(state.lane_key[rows_all], dtype=np.int64),
            np.ascontiguousarray(state.distance_to_stop_m[rows_all], dtype=np.float64),
            np.ascontiguousarray(state.speed_mps[rows_all], dtype=np.float64),
            keys, rows, np.ascontiguousarray(speed), np.ascontiguousarray(limit),
            np.ascontiguousarray(table, dtype=np.int64), _windows(o),
        )
        if self.settings.entry_busy > 0 or self.settings.entry_free > 0:
            # Distance from its lane start of each observed vehicle on an approach (inf elsewhere).
            position = np.where((where >= 0) & (rows >= 0), state.position_m[np.maximum(where, 0)], np.inf)
            if self.settings.entry_busy > 0:
                accel = self._entry_busy(vehicle_ids, position, speed, limit, np.asarray(accel, dtype=np.float64))
            if self.settings.entry_free > 0:
                accel = self._no_slower_than_free(accel, position < self.settings.entry_free, speed, limit)
        if self.settings.pack > 0:
            accel = self._pack(state, rows_all, rows, speed, limit, np.asarray(accel, dtype=np.float64))
        if self.settings.creep_gap > 0:
            accel = self._no_creep(state, rows_all, rows, speed, np.asarray(accel, dtype=np.float64))
        if self.settings.safe_follow > 0:
            accel = self._safe_follow(state, rows_all, rows, speed, np.asarray(accel, dtype=np.float64))
        return accel

    def _safe_follow(self, state: Any, rows_all: np.ndarray, rows: np.ndarray, speed: np.ndarray,
                     accel: np.ndarray) -> np.ndarray:
        """Accelerations capped by :attr:`PlanSettings.safe_follow`'s car-following rule (see there)."""
        s = self.settings
        lane = state.lane_key[rows_all]
        distance = state.distance_to_stop_m[rows_all]
        v = state.speed_mps[rows_all]
        length = state.length_m[rows_all]
        key = state.index[rows_all]
        leader = _leaders(lane, distance)
        ego = np.flatnonzero(rows >= 0)
        r = rows[ego]
        ahead = leader[r]
        has = ahead >= 0
        ego, r, ahead = ego[has], r[has], ahead[has]
        if not len(ego):
            return accel
        gap = np.maximum(distance[r] - distance[ahead] - length[ahead], 0.01)
        own = speed[ego]
        closing = own - v[ahead]
        s0 = self._min_gap[key[r]]
        if s.safe_idm > 0:
            headway, comfort = self._idm_tau[key[r]], self._idm_comfort[key[r]]
        else:
            headway, comfort = s.safe_headway, np.sqrt(s.accel_max * s.safe_follow)
        wanted = s0 + np.maximum(0.0, own * headway + own * closing / (2.0 * comfort))
        cap = s.accel_max * (1.0 - (wanted / gap) ** 2)
        out = accel.copy()
        # A gap far below s* makes the cap unbounded below; SUMO's emergency deceleration (9 m/s²) is the floor.
        out[ego] = np.minimum(out[ego], np.maximum(cap, -9.0))
        return out

    def _entry_busy(self, vehicle_ids: Sequence[str], position: np.ndarray, speed: np.ndarray, limit: np.ndarray,
                    accel: np.ndarray) -> np.ndarray:
        """Accelerations with :attr:`PlanSettings.entry_busy` applied (see there); ``position``: distance
        from the lane start of each observed vehicle (inf off the approaches)."""
        s = self.settings
        near = np.flatnonzero(position < s.entry_busy)
        if not len(near):
            return accel
        follower = self._simulation.follower
        busy = np.zeros(len(accel), dtype=bool)
        for j in near.tolist():
            other, gap = follower(vehicle_ids[j], s.entry_gap)
            busy[j] = bool(other) and 0 <= gap < s.entry_gap
        return self._no_slower_than_free(accel, busy, speed, limit)

    def _pack(self, state: Any, rows_all: np.ndarray, rows: np.ndarray, speed: np.ndarray, limit: np.ndarray,
              accel: np.ndarray) -> np.ndarray:
        """Accelerations with :attr:`PlanSettings.pack` applied (see there)."""
        s = self.settings
        lane = state.lane_key[rows_all]
        position = state.position_m[rows_all]
        # The rearmost vehicle of each lane: the smallest position from the lane start.
        order = np.lexsort((position, lane))
        first = np.ones(len(order), dtype=bool)
        first[1:] = lane[order][1:] != lane[order][:-1]
        rear = order[first]
        full = set(lane[rear][(position[rear] < s.pack) & (state.speed_mps[rows_all][rear] < s.pack_mps)].tolist())
        if not full:
            return accel
        ego = rows >= 0
        packed = ego & np.isin(np.where(ego, lane[np.maximum(rows, 0)], -1), list(full))
        return self._no_slower_than_free(accel, packed, speed, limit)

    def _no_slower_than_free(self, accel: np.ndarray, mask: np.ndarray, speed: np.ndarray,
                             limit: np.ndarray) -> np.ndarray:
        """``accel`` raised, where ``mask``, to at least the acceleration toward the speed limit (``(limit −
        speed) / tau`` within the planned bounds; SUMO's safe speed still applies): ``entry_free`` and
        ``pack``'s "drive on behind the leader"."""
        s = self.settings
        free = np.clip((limit - speed) / s.tau, s.accel_min, s.accel_max)
        return np.where(mask, np.maximum(accel, free), accel)

    def _no_creep(self, state: Any, rows_all: np.ndarray, rows: np.ndarray, speed: np.ndarray,
                  accel: np.ndarray) -> np.ndarray:
        """Accelerations with :attr:`PlanSettings.creep_gap`'s hold applied (see there)."""
        s = self.settings
        now = float(self._simulation.time_s)
        lane = state.lane_key[rows_all]
        distance = state.distance_to_stop_m[rows_all]
        v = state.speed_mps[rows_all]
        length = state.length_m[rows_all]
        entry = state.position_m[rows_all] < s.creep_entry
        key = state.index[rows_all].tolist()
        # Acceleration of every approach vehicle over the last step (0 when first seen).
        previous = self._previous
        a = np.zeros(len(rows_all))
        for k, (vehicle, speed_now) in enumerate(zip(key, v.tolist())):
            seen = previous.get(vehicle)
            if seen is not None and now > seen[0]:
                a[k] = (speed_now - seen[1]) / (now - seen[0])
        self._previous = {vehicle: (now, speed_now) for vehicle, speed_now in zip(key, v.tolist())}
        leader = _leaders(lane, distance)
        step = float(self._simulation.scenario.step_s)
        out = accel.copy()
        holding = set()
        for j in np.flatnonzero(rows >= 0):
            r = int(rows[j])
            ahead = int(leader[r])
            if ahead < 0 or v[ahead] >= s.creep_mps or a[ahead] >= s.creep_start or entry[r]:
                continue
            # Beyond the gap it keeps at a standstill (its vType's minGap).
            free = distance[r] - distance[ahead] - length[ahead] - self._min_gap[key[r]]
            held = key[r] in self._holding
            if (held and free < s.creep_gap) or (not held and speed[j] < s.creep_mps and free < s.creep_close):
                holding.add(key[r])
                out[j] = min(out[j], max(s.accel_min, -speed[j] / step))
        self._holding = holding
        return out


def plan_single(
    suite: Any,
    model: int,
    distance_m: float,
    speed_mps: float,
    speed_limit_mps: float,
    earliest_s: float,
    *,
    latest_s: float = math.inf,
    arrival_speed_cap_mps: float | None = None,
    stop_distance_m: float = 0.0,
    release_s: float | None = None,
    settings: PlanSettings | None = None,
) -> dict[str, Any]:
    """One plan with explicit inputs (tests; the offline per-vehicle optimum).

    Returns ``kind`` (``free``/``glide``/``stop``), ``distance_m`` and ``speed_mps`` of the
    nodes (distance before the stop line, negative past it), ``arrival_s`` and ``co2_g``.
    """
    from ecorust._core import plan_one

    settings = settings or PlanSettings()
    table = rate_tables(suite, np.array([model]), [(settings.temperature, settings.humidity)], speed_limit_mps * 1.2)[0]
    kind, distance, speeds, arrival, co2 = plan_one(
        np.ascontiguousarray(table), SPEED_STEP, ACCEL_MIN, ACCEL_STEP, float(distance_m), float(speed_mps),
        float(speed_limit_mps), float(earliest_s), float(latest_s),
        float(speed_limit_mps if arrival_speed_cap_mps is None else arrival_speed_cap_mps), float(stop_distance_m),
        float(max(earliest_s - 1.0, 0.0) if release_s is None else release_s), settings.kernel(),
    )
    return {
        "kind": ("free", "glide", "stop")[kind], "distance_m": np.array(distance), "speed_mps": np.array(speeds),
        "arrival_s": arrival, "co2_g": co2,
    }
