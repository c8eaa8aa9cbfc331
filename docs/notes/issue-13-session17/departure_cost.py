"""What the two suites charge for acceleration (issue 13, session 17): rates of a 2015 gasoline car at 20 °C, 50 %
humidity, grade 0, and the CO2 of a departure from rest to the speed limit at a constant acceleration, then at
the limit, over 400 m. Run from the repository root:

    .venv/bin/python docs/notes/issue-13-session17/departure_cost.py
"""
import numpy as np

from ecorust.emissions import load_suite

for name in ("neuralmoves", "study"):
    suite = load_suite(name)
    model = int(np.asarray(suite.model_index([21], ["gasoline"], [2015]))[0])
    accel = np.arange(0, 3.01, 0.25)
    print(f"{name}: rate (g/s) at accelerations {', '.join(f'{a:g}' for a in accel)} m/s²")
    for v in (2.0, 8.0, 14.0):
        r = suite.rate_g_per_s(np.full(accel.size, v), accel, np.zeros(accel.size), np.full(accel.size, model), 20.0, 50.0)
        print(f"  at {v:4.1f} m/s: " + " ".join(f"{x:.2f}" for x in r))
    for limit in (11.2, 15.6, 20.1):
        row = []
        for a in (0.5, 0.75, 1.0, 1.5, 2.0, 3.0):
            dt, v, x, t, co2 = 0.1, 0.0, 0.0, 0.0, 0.0
            while x < 400.0:
                step = min(a, (limit - v) / dt) if v < limit else 0.0
                co2 += suite.rate_g_per_s(np.array([v]), np.array([step]), np.zeros(1), np.array([model]), 20.0, 50.0)[0] * dt
                v += step * dt
                x += v * dt
                t += dt
            row.append(f"{a:g} m/s²: {co2:.1f} g ({t:.0f} s)")
        print(f"  0 → {limit} m/s, 400 m: " + " | ".join(row))
