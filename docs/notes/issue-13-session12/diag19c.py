import sys, numpy as np, polars as pl
from ecorust.sumo import dataset_scenario, run
from ecorust.control import get_controller
from ecorust.control.observation import FEATURES
F = {n: i for i, n in enumerate(FEATURES)}
inter = sys.argv[1]; steps = int(sys.argv[2]); spec = sys.argv[3]; watch = sys.argv[4].split(",")
c = get_controller(spec)
orig = c.act
def act(obs, ids):
    a = orig(obs, ids)
    import ecorust.sumo.simulation as S
    t = c._simulation.time_s
    for k, v in enumerate(ids):
        if v in watch and int(t * 2) % 4 == 0:
            o = obs[k]
            print(f"t={t:6.1f} {v} d={o[F['distance_to_stop']]:.3f} v={o[F['speed']]:.3f} G/Y/R={o[F['signal_green']]:.0f}{o[F['signal_yellow']]:.0f}{o[F['signal_red']]:.0f} left={o[F['time_left_in_state']]:.3f} tg1={o[F['time_to_green_1']]:.3f} tg2={o[F['time_to_green_2']]:.3f} loc={o[F['loc_approaching']]:.0f}{o[F['loc_junction']]:.0f}{o[F['loc_leaving']]:.0f} turn={o[F['turn_left']]:.0f}{o[F['turn_straight']]:.0f}{o[F['turn_right']]:.0f} cyc={o[F['cycle']]:.3f} gs={o[F['green_share']]:.3f} a={a[k]:.2f}")
    return a
c.act = act
sc = dataset_scenario("salt-lake-city", inter, hour="peak", penetration=1.0, horizon_steps=steps)
r = run(sc, c, 0, safety=False)
print(r.metrics["throughput_vph"])
