# interval (issue 10): teapot_rain 4096+200 heterogeneous on cuda:0, broad phase every 1/2/4/8 fluid steps
# (broad_phase_interval), captured graphs on and off; steps/s, broad phases per frame, active bodies, and
# the pose difference against interval 1 (graphs off). ~2 min on an H100.
export PYTHONPATH=$PWD:/root/site
python3 - <<'PY'
import time, numpy as np, warp as wp
from hetfluid_ros.bench.paper import preload
from hetfluid_ros.sim.scenes import load_scene
from hetfluid_ros.sim.world import World
dev = "cuda:0"; preload(dev)
print("device:", wp.get_device(dev).name, flush=True)
ref = None
probe = World(load_scene("teapot_rain").finalize(dev)); probe.step_frame(); dtf = probe.stable_dt(); del probe
for k in (1, 2, 4, 8):
    for g in ("off", "on"):
        w = World(load_scene("teapot_rain", {"graph_capture": g, "broad_phase_interval": 0.0 if k == 1 else k * dtf}).finalize(dev),
                  broad_phase="heterogeneous")
        for _ in range(18): w.step_frame()
        wp.synchronize_device(dev); s0, t0 = w.substeps_total, time.perf_counter()
        for _ in range(6): w.step_frame()
        wp.synchronize_device(dev); wall = time.perf_counter() - t0
        n, x, q = w.body_poses(); pose = np.concatenate([x.ravel(), q.ravel()])
        if ref is None: ref = pose
        info = w.last_frame_info()
        print(f"interval {k} fluid steps, graphs {g}: {(w.substeps_total - s0) / wall:7.0f} steps/s, "
              f"{info.get('broad_phases')} broad phases/frame, {info.get('substeps')} substeps/frame, "
              f"active {info.get('active_bodies', 0):.0f}, pose diff vs first {np.abs(pose - ref).max():.2e}", flush=True)
PY
