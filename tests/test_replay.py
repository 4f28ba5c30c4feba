"""Resimulation from a recording (bit for bit on CPU), input-only bags, republishing, rendering."""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Empty
from visualization_msgs.msg import Marker, MarkerArray

from hetfluid_ros.cli import render as R
from hetfluid_ros.io.png import read_png, read_png_text
from hetfluid_ros.cli.replay import compare_recordings, extract_inputs, resimulate
from hetfluid_ros.io import convert, mcap_read
from hetfluid_ros.io.mcap_log import McapRecorder
from hetfluid_ros.ros import parameters as P
from hetfluid_ros.ros.recording import SessionRecorder, default_topics, scene_yaml_text
from hetfluid_ros.ros.runner import (FLUID_ADD, RESET, SPAWN, OutputSettings, SimRunner, build_outputs, build_world,
                                     due_outputs)
from hetfluid_ros.sim.scenes import load_scene
from test_node_requests import TEAPOT, TINY_SCENE, marker

FRAMES = 40


def _requests():
    """(frame, kind, message): what a user might send, including rejected and replacing requests."""
    return [
        (2, SPAWN, MarkerArray(markers=[marker(ns="crate", id_=1, pos=(0.25, 0.15, 0.25), text="density=400 vx=0.3"),
                                        marker(Marker.SPHERE, ns="ball", id_=2, pos=(0.1, 0.15, 0.3),
                                               scale=(0.05,) * 3, text="wz=3")])),
        (5, FLUID_ADD, marker(pos=(0.3, 0.15, 0.3), scale=(0.06, 0.06, 0.06))),
        (5, SPAWN, MarkerArray(markers=[marker(ns="bad", id_=1, scale=(0, 1, 1))])),
        (9, SPAWN, MarkerArray(markers=[marker(Marker.CYLINDER, ns="crate", id_=1, pos=(0.3, 0.15, 0.3),
                                               scale=(0.05, 0.05, 0.1))])),  # replaces crate/1
        (14, RESET, Empty()),
        (15, SPAWN, MarkerArray(markers=[marker(Marker.MESH_RESOURCE, ns="pot", id_=1, pos=(0.2, 0.15, 0.25),
                                                scale=(0.015,) * 3, mesh="file://" + str(TEAPOT))])),
        (30, SPAWN, MarkerArray(markers=[marker(action=Marker.DELETEALL)])),
        (31, SPAWN, MarkerArray(markers=[marker(ns="late", id_=1, pos=(0.2, 0.15, 0.3))])),
    ]


def _live_run(scene_path, mcap):
    """What the node's simulation thread does (apply at boundaries, step, record), without ROS."""
    scene = load_scene(str(scene_path))
    runner = SimRunner(build_world(scene, "cpu", 3000), "world")
    settings = OutputSettings(cloud_rate=30.0, poses_rate=60.0)
    params = {d.name: d.default for d in (*P.NODE_PARAMS, *P.solver_defs(scene.config))}
    params.update({"scene": str(scene_path), "device": "cpu", "max_spheres_per_body": 3000})
    rec = SessionRecorder(str(mcap), default_topics(), {
        "scene": str(scene_path), "scene_yaml": scene_yaml_text(str(scene_path)), "device": "cpu",
        "frame_id": "world", "frame_dt_ns": str(runner.frame_dt_ns),
        "parameters": {k: P.jsonable(v) for k, v in params.items()},
        "solver_overrides": P.solver_overrides(params)})
    poses = {}
    requests = _requests()

    def record(keys):
        for key, msg in build_outputs(runner, keys, settings).items():
            rec.output(key, msg, runner.stamp_ns)
            if key == "poses":
                poses[runner.stamp_ns] = convert.pose_array_to_numpy(msg)

    record(["poses", "markers", "cloud"])
    while True:
        while requests and requests[0][0] == runner.frame_index:
            _, kind, msg = requests.pop(0)
            runner.apply(kind, msg)
            rec.request(kind, msg, runner.next_request_stamp_ns())
        if runner.frame_index == FRAMES:
            break
        runner.step()
        record(due_outputs(settings, runner.frame_index, runner.frame_dt))
    rec.close({"frames": runner.frame_index})
    return poses, runner


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("replay")
    scene = tmp / "tiny.yaml"
    scene.write_text(TINY_SCENE)
    poses, runner = _live_run(scene, tmp / "live.mcap")
    return {"tmp": tmp, "scene": scene, "mcap": tmp / "live.mcap", "poses": poses, "runner": runner}


def test_resimulation_reproduces_poses_bit_for_bit(live, tmp_path):
    out = tmp_path / "resim.mcap"
    summary = resimulate(live["mcap"], out)
    assert summary["frames"] == FRAMES and summary["requests"] == len(_requests())
    diff = compare_recordings(live["mcap"], out)
    assert diff["equal"], diff["message"]
    resim = {convert.ns_from_time(m.message.header.stamp): convert.pose_array_to_numpy(m.message)
             for m in mcap_read.iter_messages(out, ["/hetfluid/bodies/poses"])}
    assert resim.keys() == live["poses"].keys()
    counts = {len(p[0]) for p in resim.values()}
    assert {0, 1, 2} <= counts  # bodies came and went
    moved = [s for s in resim if len(resim[s][0]) == 2]
    assert not np.array_equal(resim[moved[0]][0], resim[moved[-1]][0])  # they moved: the comparison means something
    for stamp, (p, q) in live["poses"].items():
        assert np.array_equal(p, resim[stamp][0]) and np.array_equal(q, resim[stamp][1]), stamp
    # the requests are recorded again, at the same frames
    frames = [m.log_time_ns // live["runner"].frame_dt_ns for m in
              mcap_read.iter_messages(out, ["/hetfluid/spawn", "/hetfluid/fluid/add", "/hetfluid/reset"])]
    assert frames == [f for f, _, _ in _requests()]


def test_a_differing_run_is_detected(live, tmp_path):
    out = tmp_path / "short.mcap"
    resimulate(live["mcap"], out, frames=FRAMES - 5)
    assert not compare_recordings(live["mcap"], out)["equal"]


def test_input_only_bag_drives_a_resimulation(live, tmp_path):
    inputs = tmp_path / "inputs.mcap"
    assert extract_inputs(live["mcap"], inputs) == len(_requests())
    assert {t.topic for t in mcap_read.list_topics(inputs)} == {"/hetfluid/spawn", "/hetfluid/fluid/add",
                                                                "/hetfluid/reset", "/hetfluid/bodies/set_state"}
    out = tmp_path / "from_inputs.mcap"
    resimulate(inputs, out)
    assert compare_recordings(live["mcap"], out)["equal"]


def test_offline_sim_recording_resimulates(tmp_path):
    scene = tmp_path / "tiny.yaml"
    scene.write_text(TINY_SCENE)
    mcap = tmp_path / "sim.mcap"
    r = subprocess.run([sys.executable, "-m", "hetfluid_ros.cli.sim", "--scene", str(scene), "--device", "cpu",
                        "--steps", "12", "--quiet", "--mcap", str(mcap)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    counts = {t.topic: t.message_count for t in mcap_read.list_topics(mcap)}
    assert counts["/hetfluid/fluid/points"] == 7 and counts["/hetfluid/bodies/poses"] == 13
    out = tmp_path / "resim.mcap"
    r = subprocess.run([sys.executable, "-m", "hetfluid_ros.cli.replay", str(mcap), "--resimulate", "--out", str(out),
                        "--compare", "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "identical" in r.stdout, r.stdout + r.stderr


def test_tf_is_recorded_and_republished_only_where_tf2_msgs_exists(live):
    from hetfluid_ros.io import tf_message

    tfs = [m.message for m in mcap_read.iter_messages(live["mcap"], ["/tf"])]
    assert tfs and all(t.header.frame_id == "world" for m in tfs for t in m.transforms)
    r = subprocess.run([sys.executable, "-m", "hetfluid_ros.cli.replay", str(live["mcap"]), "--topics", "/tf",
                        "--wait", "0", "--quiet"], capture_output=True, text=True, timeout=120)
    if tf_message.HAVE_TF2_MSGS:
        assert r.returncode == 0, r.stderr
    else:  # said, not crashed: nothing else was asked for
        assert r.returncode == 1 and "not republishing /tf: tf2_msgs is not installed" in r.stderr, r.stderr


def test_republish_at_recorded_pace(live):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("replay_listener", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got = []
    node.create_subscription(PoseArray, "/hetfluid/bodies/poses", got.append, 100)
    proc = subprocess.Popen([sys.executable, "-m", "hetfluid_ros.cli.replay", str(live["mcap"]), "--topics",
                             "/hetfluid/bodies/poses", "--rate", "2", "--quiet"], env=dict(os.environ))
    try:
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert proc.wait(timeout=5) == 0
        end = time.monotonic() + 2
        while len(got) < len(live["poses"]) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    # discovery may eat the first few messages of a fresh publisher; what arrives is exact and in order
    assert len(got) >= len(live["poses"]) - 5
    stamps = [convert.ns_from_time(m.header.stamp) for m in got]
    assert stamps == sorted(stamps)
    for m in got:
        p, q = convert.pose_array_to_numpy(m)
        ref = live["poses"][convert.ns_from_time(m.header.stamp)]
        assert np.array_equal(p, ref[0]) and np.array_equal(q, ref[1])


def test_render_png_and_gif(live, tmp_path):
    png, gif = tmp_path / "f.png", tmp_path / "f.gif"
    assert R.render(live["mcap"], png, view="xz", width=200, at_time=0.3) == 1
    img = read_png(png)
    assert img.shape[1] == 200 and img.shape[0] > 50
    pixels = img.reshape(-1, 3).astype(int)
    assert (pixels == R.BACKGROUND).all(axis=1).mean() > 0.05  # some background
    blue = (pixels[:, 2] > pixels[:, 0] + 60).mean()
    assert blue > 0.01  # fluid drawn
    orange = ((pixels[:, 0] > 150) & (pixels[:, 2] < 100)).mean()
    assert orange > 0.0005  # a body drawn at t=0.3 s (crate/1 as a cylinder, ball/2)
    assert "dx = " in read_png_text(png)["Title"]  # the picture names its scene and resolution
    labelled = tmp_path / "labelled.png"
    assert R.render(live["mcap"], labelled, view="xz", width=200, at_time=0.3, labels=True) == 1
    assert read_png(labelled).shape == img.shape and (read_png(labelled) != img).any()  # the names drawn
    assert R.render(live["mcap"], gif, view="iso", width=160, max_frames=5) == 5
    data = gif.read_bytes()
    assert data[:6] == b"GIF89a" and data[-1:] == b"\x3b"
    w, h = int.from_bytes(data[6:8], "little"), int.from_bytes(data[8:10], "little")
    assert w == 160
    # first frame: skip header (13) + palette (768) + loop extension (19) + GCE (8) + descriptor (10) + min code
    pos = 13 + 768 + 19 + 8 + 10 + 1
    blocks = bytearray()
    while data[pos]:
        blocks += data[pos + 1:pos + 1 + data[pos]]
        pos += 1 + data[pos]
    assert len(R.lzw_decode(bytes(blocks))) == w * h


def test_lzw_round_trip():
    rng = np.random.default_rng(0)
    for data in [bytes(rng.integers(0, 256, 20000, dtype=np.uint8)), bytes(50000), b"", b"\x07",
                 bytes(rng.integers(0, 3, 70000, dtype=np.uint8))]:
        assert R.lzw_decode(R.lzw_encode(data)) == data


BAGS = Path(__file__).resolve().parents[1] / "bags"


@pytest.mark.skipif(not (BAGS / "demo_inputs.mcap").is_file(), reason="bags/ not generated")
def test_committed_bags_decode_and_the_input_bag_drives_the_demo(tmp_path):
    # exact poses depend on the physics of the day; the committed bags are checked for what they hold
    inputs = {t.topic: t.message_count for t in mcap_read.list_topics(BAGS / "demo_inputs.mcap")}
    assert inputs["/hetfluid/spawn"] >= 1 and "/hetfluid/fluid/points" not in inputs
    demo = {t.topic: t.message_count for t in mcap_read.list_topics(BAGS / "demo.mcap")}
    assert demo["/hetfluid/fluid/points"] > 10 and demo["/hetfluid/bodies/poses"] > 10
    assert (BAGS / "demo.mcap").stat().st_size < 5 * 1024 * 1024
    out = tmp_path / "demo_start.mcap"
    resimulate(BAGS / "demo_inputs.mcap", out, frames=8)
    markers = [m.message for m in mcap_read.iter_messages(out, ["/hetfluid/bodies/markers"])]
    assert [f"{k.ns}/{k.id}" for k in markers[-1].markers[1:]] == ["crate/1", "crate/2"]


# -- unfinished and bad files, clobbering -------------------------------------------------------------

def _run_cli(module, *argv):
    return subprocess.run([sys.executable, "-m", f"hetfluid_ros.cli.{module}", *map(str, argv)], capture_output=True,
                          text=True, timeout=120)


def _truncated(live, tmp_path, fraction=0.6):
    """The live recording rewritten in small chunks (as a long run would be), cut at ``fraction`` of its
    data section: what a killed node leaves."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    whole = tmp_path / "small_chunks.mcap"
    with open(live["mcap"], "rb") as src, open(whole, "wb") as dst:
        reader = make_reader(src)
        writer = Writer(dst, chunk_size=4096)
        writer.start(profile="ros2")
        schema_ids, channel_ids = {}, {}
        for record in reader.iter_metadata():
            if record.name != "hetfluid.summary":  # written at close: a killed node never wrote it
                writer.add_metadata(record.name, record.metadata)
        for schema, channel, message in reader.iter_messages():
            if schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                                  schema_ids[schema.id], channel.metadata)
            writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    with open(whole, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    assert len(chunks) > 5
    data_end = chunks[-1].chunk_start_offset + chunks[-1].chunk_length
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[:int(data_end * fraction)])
    return cut


def test_an_unfinished_recording_resimulates_renders_and_recovers(live, tmp_path):
    cut = _truncated(live, tmp_path)
    report = mcap_read.check(cut).report
    assert 0 < report.messages < sum(t.message_count for t in mcap_read.list_topics(live["mcap"]))
    # as far as it got, bit for bit: the resimulation stops at its last recorded frame
    r = _run_cli("replay", cut, "--resimulate", "--out", tmp_path / "resim.mcap", "--compare", "--quiet")
    assert r.returncode == 0 and "identical" in r.stdout, r.stdout + r.stderr
    warning = [line for line in r.stderr.splitlines() if line.startswith("hetfluid-replay:")]  # not Warp's banner
    assert len(warning) == 1 and warning[0].startswith("hetfluid-replay: warning: unfinished recording")
    assert f"recovered {report.messages} messages in {report.chunks} chunks" in warning[0]
    assert f"up to log time {report.last_log_time_ns / 1e9:.3f} s" in warning[0]
    r = _run_cli("render", cut, "--out", tmp_path / "cut.png", "--width", "120")
    assert r.returncode == 0 and read_png(tmp_path / "cut.png").shape[1] == 120, r.stderr
    assert r.stderr.count("hetfluid-render: warning: unfinished recording") == 1
    r = _run_cli("replay", "--recover", cut, tmp_path / "whole.mcap")
    assert r.returncode == 0 and f"recovered {report.messages} messages" in r.stdout, r.stderr
    assert mcap_read.check(tmp_path / "whole.mcap").complete
    assert resimulate(tmp_path / "whole.mcap", tmp_path / "again.mcap")["frames"] == report.last_log_time_ns // \
        live["runner"].frame_dt_ns


def _bad_inputs(tmp_path):
    random_bytes = tmp_path / "random.mcap"
    random_bytes.write_bytes(np.random.default_rng(1).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    McapRecorder(tmp_path / "valid.mcap").close()
    header_only = tmp_path / "header_cut.mcap"
    header_only.write_bytes((tmp_path / "valid.mcap").read_bytes()[:20])
    return {"missing": tmp_path / "missing.mcap", "folder": tmp_path, "empty": empty, "random": random_bytes,
            "cut in its header": header_only}


@pytest.mark.parametrize("tool", ["republish", "resimulate", "recover", "render"])
def test_bad_inputs_end_in_one_line_and_exit_code_2(tmp_path, tool):
    for what, path in _bad_inputs(tmp_path).items():
        out = tmp_path / "out.png" if tool == "render" else tmp_path / "out.mcap"
        argv = {"republish": ("replay", path, "--wait", "0"),
                "resimulate": ("replay", path, "--resimulate", "--out", out),
                "recover": ("replay", "--recover", path, out),
                "render": ("render", path, "--out", out)}[tool]
        r = _run_cli(*argv)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and ": error: " in lines[0], (what, r.stderr)
        assert "Traceback" not in r.stderr and not out.exists(), what


def test_outputs_are_never_clobbered(live, tmp_path):
    existing = tmp_path / "existing.mcap"
    existing.write_bytes(b"keep me")
    png = tmp_path / "render.png"
    folder = tmp_path / "folder.png"
    folder.mkdir()
    for argv, code in ((("replay", live["mcap"], "--resimulate", "--out", existing), 2),
                       (("replay", live["mcap"], "--inputs-only", "--out", existing), 2),
                       (("replay", "--recover", live["mcap"], existing), 2),
                       (("replay", "--recover", live["mcap"]), 2),  # no output named
                       (("render", live["mcap"], "--out", png), 0),
                       (("render", live["mcap"], "--out", existing.with_suffix(".png")), 0),
                       (("render", live["mcap"], "--out", folder, "--overwrite"), 2)):
        r = _run_cli(*argv)
        errors = [line for line in r.stderr.splitlines() if ": error: " in line]
        assert r.returncode == code and len(errors) == (code == 2), (argv, r.stderr)
    assert existing.read_bytes() == b"keep me"
    before = png.read_bytes()
    r = _run_cli("render", live["mcap"], "--out", png, "--view", "xy")
    assert r.returncode == 2 and "--overwrite" in r.stderr and png.read_bytes() == before
    r = _run_cli("render", live["mcap"], "--out", png, "--view", "xy", "--overwrite")
    assert r.returncode == 0 and png.read_bytes() != before, r.stderr
    same = tmp_path / "same.png"  # a recording named .png: --out naming the input is refused even with --overwrite
    same.write_bytes(live["mcap"].read_bytes())
    r = _run_cli("render", same, "--out", same, "--overwrite")
    assert r.returncode == 2 and "input" in r.stderr and same.read_bytes() == live["mcap"].read_bytes()
