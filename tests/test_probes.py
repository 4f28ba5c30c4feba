"""Pressure probes and height gauges (hetfluid_ros.sim.probes) in a settled tank, with dry controls."""

import pytest

from hetfluid_ros.sim.scenes import SceneError, parse_scene
from hetfluid_ros.sim.world import World

G, RHO0, DX = 9.81, 1000.0, 0.02


def tank_scene(probes):
    return {"parameters": {"spacing": DX, "viscosity": 3.0},
            "fluid": [{"box": {"lo": [0, 0, 0], "hi": [0.16, 0.16, 0.2]}}],
            "static": [{"tank": {"lo": [0, 0, 0], "hi": [0.16, 0.16, 0.3]}}], "probes": probes}


@pytest.fixture(scope="module")
def settled():
    """A 0.2 m column settled for 1 s (the start-up sloshing has decayed by then); its readings."""
    scene = parse_scene(tank_scene([
        {"pressure": {"name": "side", "position": [0.0, 0.08, 0.08]}},
        {"pressure": {"name": "floor", "position": [0.08, 0.08, 0.0]}},
        {"pressure": {"name": "above_surface", "position": [0.16, 0.08, 0.26]}},
        {"height": {"name": "centre", "x": 0.08, "y": 0.08}},
        {"height": {"name": "beside_tank", "x": 0.5, "y": 0.5}}]))
    world = World(scene.finalize("cpu"))
    for _ in range(60):
        world.step_frame()
    return world, world.probe_readings()


def test_wall_probes_read_rho_g_depth(settled):
    world, r = settled
    surface = r["centre"]
    assert r["side"] == pytest.approx(RHO0 * G * (surface - 0.08), rel=0.03)
    assert r["floor"] == pytest.approx(RHO0 * G * surface, rel=0.03)


def test_gauge_reads_the_column_height(settled):
    world, r = settled
    top = float(world.positions()[:, 2].max()) + 0.5 * DX  # the half-space surface above the top layer
    assert r["centre"] == pytest.approx(top, abs=0.25 * DX)
    assert 0.17 < r["centre"] < 0.2  # the 0.2 m column, compressed by its weight


def test_dry_probe_and_gauge_read_nothing(settled):
    """Negative controls: a probe above the surface reads 0, a gauge off the tank its dry bottom."""
    world, r = settled
    assert r["above_surface"] == 0.0
    lowest = float(world.model.boundary_positions_host[:, 2].min())  # the floor's lowest sample layer
    assert r["beside_tank"] == pytest.approx(lowest)


def test_probe_off_every_wall_and_bad_names_are_refused():
    scene = parse_scene(tank_scene([{"pressure": {"name": "mid", "position": [0.08, 0.08, 0.1]}}]))
    with pytest.raises(ValueError, match="mid.*not on the face"):
        World(scene.finalize("cpu"))
    with pytest.raises(SceneError, match=r"probes\[0\]\.pressure\.name"):
        parse_scene(tank_scene([{"pressure": {"name": "a/b", "position": [0, 0.08, 0.1]}}]))
    with pytest.raises(SceneError, match="duplicate probe name"):
        parse_scene(tank_scene([{"height": {"name": "h", "x": 0, "y": 0}}, {"height": {"name": "h", "x": 1, "y": 0}}]))
    with pytest.raises(SceneError, match=r"probes\[0\]\.pressure\.radius"):
        parse_scene(tank_scene([{"pressure": {"name": "p", "position": [0, 0.08, 0.1], "radius": -1}}]))


def test_hetfluid_sim_writes_probe_series_to_json_csv_and_mcap(tmp_path):
    """--json 'probes', --probes-csv, and --mcap records each probe on /hetfluid/probes/<name>
    (FluidPressure, PointStamped: the node's layout)."""
    import json

    import yaml

    from hetfluid_ros.cli.sim import main
    from hetfluid_ros.io import mcap_read

    scene = tank_scene([{"pressure": {"name": "floor", "position": [0.08, 0.08, 0.0]}},
                        {"height": {"name": "centre", "x": 0.08, "y": 0.08}}])
    path = tmp_path / "tank.yaml"
    path.write_text(yaml.safe_dump(scene))
    out, csv, mcap = tmp_path / "run.json", tmp_path / "probes.csv", tmp_path / "run.mcap"
    assert main(["--scene", str(path), "--device", "cpu", "--steps", "3", "--quiet", "--json", str(out),
                 "--probes-csv", str(csv), "--mcap", str(mcap)]) == 0
    probes = json.loads(out.read_text())["probes"]
    assert set(probes) == {"time", "floor", "centre"} and len(probes["time"]) == 3
    assert probes["floor"][-1] > 0.0  # the column already loads the floor after 50 ms
    lines = csv.read_text().splitlines()
    assert lines[0] == "time_s,floor,centre" and len(lines) == 4
    assert float(lines[-1].split(",")[2]) == pytest.approx(probes["centre"][-1], rel=1e-5)

    msgs = list(mcap_read.iter_messages(mcap, ["/hetfluid/probes/floor", "/hetfluid/probes/centre"]))
    pressure = [m for m in msgs if m.topic.endswith("floor")]
    height = [m for m in msgs if m.topic.endswith("centre")]
    assert len(pressure) == len(height) == 3  # one per frame at the default poses rate (60 Hz)
    assert pressure[0].type_name == "sensor_msgs/msg/FluidPressure"
    assert pressure[-1].message.fluid_pressure == pytest.approx(probes["floor"][-1], rel=1e-6)
    assert pressure[-1].message.header.frame_id == "world"
    assert height[-1].type_name == "geometry_msgs/msg/PointStamped"
    assert (height[-1].message.point.x, height[-1].message.point.y) == (0.08, 0.08)
    assert height[-1].message.point.z == pytest.approx(probes["centre"][-1], rel=1e-6)

    # a scene without probes cannot write their CSV: a clear error, exit 2
    path.write_text(yaml.safe_dump(tank_scene([])))
    assert main(["--scene", str(path), "--device", "cpu", "--steps", "1", "--quiet", "--probes-csv", str(csv)]) == 2


def test_node_publishes_each_probe_on_its_own_topic(tmp_path):
    import time

    import rclpy
    import yaml
    from geometry_msgs.msg import PointStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import FluidPressure

    from hetfluid_ros.ros.node import HetfluidNode

    path = tmp_path / "tank.yaml"
    path.write_text(yaml.safe_dump(tank_scene([{"pressure": {"name": "floor", "position": [0.08, 0.08, 0.0]}},
                                               {"height": {"name": "centre", "x": 0.08, "y": 0.08}}])))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = HetfluidNode(context=ctx, parameter_overrides=[Parameter("scene", value=str(path)),
                                                          Parameter("device", value="cpu")])
    client = rclpy.create_node("probe_client", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(client)
    got = {"p": [], "h": []}
    client.create_subscription(FluidPressure, "/hetfluid/probes/floor", got["p"].append, 10)
    client.create_subscription(PointStamped, "/hetfluid/probes/centre", got["h"].append, 10)
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not (len(got["p"]) > 3 and len(got["h"]) > 3):
            ex.spin_once(timeout_sec=0.05)
        assert len(got["p"]) > 3 and len(got["h"]) > 3
        assert got["p"][-1].fluid_pressure > 0.0 and got["p"][-1].header.frame_id == "world"
        assert 0.17 < got["h"][-1].point.z < 0.22 and got["h"][-1].point.x == 0.08
    finally:
        node.stop()
        node.destroy_node()
        client.destroy_node()
        rclpy.shutdown(context=ctx)
