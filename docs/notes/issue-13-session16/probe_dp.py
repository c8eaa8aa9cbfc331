"""A first probe of `plan:distance_price` (issue 13, session 16): the two test junctions of
`../issue-13-session15/diag_bands.py` and SLC 3 and 16 (peak), 600 steps, seed 0, 100 %, neuralmoves.
Output: `probe_dp.txt`. Run from the repository root:

    .venv/bin/python docs/notes/issue-13-session16/probe_dp.py "human;plan;plan:distance_price=5;plan:distance_price=10;plan:distance_price=20" 3 16
"""
import sys
sys.path.insert(0, "docs/notes/issue-13-session15")
from diag_bands import three_legs
from ecorust.sumo import run, dataset_scenario
specs = sys.argv[1].split(";")
scs = {"T250": three_legs("bands-250", 250.0, 500.0, 300.0, 0.4, 0.4), "T150": three_legs("bands-150", 150.0, 700.0, 300.0, 0.45, 0.35)}
for k in sys.argv[2:]:
    scs[f"SLC{k}"] = dataset_scenario("salt-lake-city", k, hour="peak", penetration=1.0, horizon_steps=600)
for name, sc in scs.items():
    for spec in specs:
        r = run(sc, spec, seed=0, safety=False)
        print(f"{name:6s} {spec:28s} CO2 {float(r.emissions['co2_g_per_vehicle'][0]):6.1f} g/veh  wait {r.metrics['upstream_wait_s']:5.1f} s  thr {r.metrics['throughput_veh']:4.0f}", flush=True)
