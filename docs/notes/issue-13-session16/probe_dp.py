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
