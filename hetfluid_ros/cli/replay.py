"""hetfluid-replay: republish a recording at its recorded pace, or re-run its simulation.

``hetfluid-replay IN.mcap`` publishes every message of IN on its recorded topic with its recorded
QoS, paced by log time (= simulated time for hetfluid recordings; ``--rate`` scales it). A
recorded ``~/reset`` (std_msgs/Empty on the service name) becomes a call of that service.
``--inputs-only`` publishes only the request topics (spawn, fluid/add, reset), to drive a running
node.

``hetfluid-replay IN.mcap --resimulate --out OUT.mcap`` needs no ROS graph: it rebuilds the
world from IN's metadata (scene, device, parameters), applies IN's recorded requests at their
recorded frames and writes a new recording. On the same device the body poses and fluid clouds
equal the recorded ones bit for bit; ``--compare`` checks that and exits 1 on a difference.

``hetfluid-replay --recover IN.mcap OUT.mcap`` rewrites an unfinished recording (a node killed
with SIGKILL, a crash, a full disk) as a complete, indexed MCAP file holding everything readable.
Every mode reads an unfinished IN as far as it is readable, with a one-line warning on stderr.

Errors (a missing, empty, truncated-beyond-use or non-MCAP input; an output path that exists)
end with one line on stderr and exit code 2. Output files are never overwritten.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from ..io import mcap_read


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hetfluid-replay", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="recording (.mcap) written by the hetfluid node or hetfluid-sim --mcap")
    p.add_argument("output", nargs="?", help="with --recover: the complete recording to write (or use --out)")
    p.add_argument("--recover", action="store_true",
                   help="write the readable part of an unfinished or damaged IN as a complete MCAP file")
    p.add_argument("--resimulate", action="store_true", help="re-run the simulation instead of republishing")
    p.add_argument("--out", help="output recording of --resimulate (required with it); with --inputs-only and "
                   "without --resimulate: write the requests and metadata only (an input bag) instead of publishing")
    p.add_argument("--device", help="device for --resimulate (default: the recording's)")
    p.add_argument("--frames", type=int, help="frames to resimulate (default: as many as recorded)")
    p.add_argument("--compare", action="store_true",
                   help="with --resimulate: compare the new body poses, clouds and wrenches with the recorded ones")
    p.add_argument("--rate", type=float, default=1.0, help="republish speed factor (default 1 = recorded pace)")
    p.add_argument("--inputs-only", action="store_true", help="republish only the request topics")
    p.add_argument("--topics", nargs="+", help="republish only these topics")
    p.add_argument("--wait", type=float, default=5.0,
                   help="seconds to wait for subscribers (of the request topics if any are replayed, else of any "
                   "topic) before republishing (default 5)")
    p.add_argument("--quiet", action="store_true")
    return p


def _error(message) -> int:
    print(f"hetfluid-replay: error: {message}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.output and not args.recover:
        return _error(f"unexpected argument {args.output!r} (an output file is given with --out)")
    if not Path(args.input).is_file():
        return _error(f"{args.input!r} is a folder, not a recording" if Path(args.input).is_dir()
                      else f"no such file {args.input!r}")
    try:
        check = mcap_read.check(args.input)
        if check.warning():
            print(f"hetfluid-replay: warning: {check.warning()}", file=sys.stderr)
        if args.recover:
            return _recover(args.input, args.output or args.out)
        return _run(args)
    except mcap_read.RecordingError as exc:
        return _error(exc)
    except OSError as exc:  # FileExistsError for an output that exists, a missing folder, a full disk
        return _error(f"{exc.filename or args.input}: {exc.strerror or exc}" if exc.filename else exc)


def _recover(in_path, out_path) -> int:
    from ..io.mcap_recover import recover

    if not out_path:
        return _error("--recover needs an output file: hetfluid-replay --recover IN.mcap OUT.mcap")
    result = recover(in_path, out_path)
    dropped = (f"; {result.messages_without_channel} messages left out (their channel was in a damaged chunk)"
               if result.messages_without_channel else "")
    until = result.report.last_log_time_ns
    print(f"recovered {result.messages_written} messages from {result.report.chunks} chunks"
          + ("" if until is None else f" (up to log time {until / 1e9:.3f} s)") + f"{dropped} -> {out_path}")
    return 0


def _run(args) -> int:
    if args.resimulate:
        if not args.out:
            return _error("--resimulate needs --out OUT.mcap")
        try:
            summary = resimulate(args.input, args.out, device=args.device, frames=args.frames,
                                 progress=not args.quiet)
        except (ValueError, KeyError) as exc:  # RecordingError and SceneError are ValueErrors
            return _error(exc)
        print(f"resimulated {summary['frames']} frames ({summary['requests']} requests) on {summary['device']} "
              f"in {summary['wall_s']:.1f} s -> {args.out}")
        if args.compare:
            diff = compare_recordings(args.input, args.out)
            print(diff["message"])
            return 0 if diff["equal"] else 1
        return 0
    if args.inputs_only and args.out:
        try:
            n = extract_inputs(args.input, args.out)
        except (ValueError, KeyError) as exc:
            return _error(exc)
        print(f"wrote {n} requests and the run metadata to {args.out}")
        return 0
    if not args.rate > 0:
        return _error("--rate must be positive")
    return republish(args.input, rate=args.rate, inputs_only=args.inputs_only, topics=args.topics,
                     wait_s=args.wait, quiet=args.quiet)


# -- resimulation --------------------------------------------------------------------------------
def recording_setup(path, for_resimulation: bool = True) -> dict:
    """The run description stored in a recording's ``hetfluid`` metadata record; the scene and
    device it names are required only ``for_resimulation`` (republishing needs just the topics)."""
    from ..ros.recording import METADATA_NAME, SUMMARY_NAME

    meta = mcap_read.read_metadata(path)
    if METADATA_NAME not in meta:
        raise mcap_read.RecordingError(f"{path}: no '{METADATA_NAME}' metadata record: not a hetfluid recording")
    m = meta[METADATA_NAME]
    setup = {"meta": m, "summary": meta.get(SUMMARY_NAME, {})}
    for key, field in (("parameters", "parameters"), ("overrides", "solver_overrides"), ("topics", "topics")):
        try:
            setup[key] = json.loads(m[field])
        except KeyError:
            raise mcap_read.RecordingError(f"{path}: metadata record '{METADATA_NAME}' lacks {field!r}") from None
        except ValueError:
            raise mcap_read.RecordingError(f"{path}: metadata {field!r} is not valid JSON") from None
        if not isinstance(setup[key], dict):
            raise mcap_read.RecordingError(f"{path}: metadata {field!r} is not a JSON object")
    if not all(isinstance(t, str) for t in setup["topics"].values()):
        raise mcap_read.RecordingError(f"{path}: metadata 'topics' does not map keys to topic names")
    for field in ("scene", "device") if for_resimulation else ():
        if field not in m:
            raise mcap_read.RecordingError(f"{path}: metadata record '{METADATA_NAME}' lacks {field!r}")
    return setup


def _scene_for(meta: dict, overrides: dict, tmpdir: str):
    from ..sim.scenes import load_scene

    scene_arg, text = meta["scene"], meta.get("scene_yaml", "")
    if text:
        p = Path(scene_arg)
        if not (p.is_file() and p.read_text() == text):  # the file moved or changed: use the recorded text
            p = Path(tmpdir) / (Path(scene_arg).name or "scene.yaml")
            p.write_text(text)
        scene_arg = str(p)
    return load_scene(scene_arg, overrides)


def resimulate(in_path, out_path, device: str | None = None, frames: int | None = None,
               progress: bool = False) -> dict:
    """Re-run the recording's simulation with its requests at their recorded frames; see the module doc."""
    from ..io import convert
    from ..ros.recording import OUTPUT_TOPICS, RESET, REQUEST_TOPICS, SessionRecorder, topic_name
    from ..ros.runner import BODY_KEYS, OutputSettings, SimRunner, build_outputs, build_world, due_outputs
    from ..sim.device import resolve_device
    from ..sim.world import SimulationDiverged

    setup = recording_setup(in_path)
    meta, params, topics = setup["meta"], setup["parameters"], setup["topics"]
    if Path(out_path).exists():
        raise FileExistsError(f"{out_path} exists; refusing to overwrite it")
    with tempfile.TemporaryDirectory() as tmp:
        scene = _scene_for(meta, setup["overrides"], tmp)
    dev = resolve_device(device or meta["device"])
    world = build_world(scene, dev, params.get("max_spheres_per_body"))
    runner = SimRunner(world, meta.get("frame_id", "world"), meta.get("body_frame_prefix", ""))
    # a recording made before the body frames existed gains them: the node's names for its namespace
    node = meta.get("node", "")
    topics = {**{k: topic_name(OUTPUT_TOPICS[k][0], node if node.startswith("/") else "/hetfluid")
                 for k in ("tf", "odometry", "wrenches")}, **topics}
    if "frame_dt_ns" in meta and int(meta["frame_dt_ns"]) != runner.frame_dt_ns:
        raise ValueError(f"frame_dt_ns {runner.frame_dt_ns} differs from the recording's {meta['frame_dt_ns']}")
    kind_of = {topics[k]: k for k in REQUEST_TOPICS if k in topics}
    requests = [(runner.frame_of_log_time(m.log_time_ns), kind_of[m.topic], m.message)
                for m in mcap_read.iter_messages(in_path, list(kind_of))]
    if frames is None:
        summary = setup["summary"]
        output_topics = {topics[k] for k in OUTPUT_TOPICS if k in topics}
        if "frames" in summary:
            frames = int(summary["frames"])
        elif any(t.message_count for t in mcap_read.list_topics(in_path) if t.topic in output_topics):
            # an unfinished (recovered) run: as far as it got
            frames = mcap_read.log_time_range(in_path)[1] // runner.frame_dt_ns
        elif float(params.get("duration", 0)) > 0:
            frames = int(round(float(params["duration"]) / runner.frame_dt))
        else:
            frames = max([f for f, _, _ in requests], default=0) + 1
    settings = OutputSettings(cloud_rate=float(params.get("publish.cloud_rate", 30.0)),
                              poses_rate=float(params.get("publish.poses_rate", 60.0)),
                              rigid_points=bool(params.get("publish.rigid_points", False)),
                              cloud_decimation=int(params.get("publish.cloud_decimation", 1)),
                              publish_clock=bool(params.get("publish_clock", False)))
    new_meta = dict(meta)
    new_meta.update({"device": str(dev), "resimulated_from": str(in_path)})
    recorder = SessionRecorder(out_path, topics, new_meta, outputs=[k for k in OUTPUT_TOPICS if k in topics],
                               requests=[k for k in REQUEST_TOPICS if k in topics])
    t0 = time.perf_counter()
    applied = 0
    diverged = None
    try:
        def record(keys):
            for key, msg in build_outputs(runner, keys, settings).items():
                recorder.output(key, msg, runner.stamp_ns)

        record([*BODY_KEYS, "cloud"] + (["clock"] if settings.publish_clock else []))  # as the node at start
        queue = sorted(enumerate(requests), key=lambda e: (e[1][0], e[0]))
        q = 0
        while True:
            while q < len(queue) and queue[q][1][0] <= runner.frame_index:
                _, (frame, kind, msg) = queue[q]
                if frame < runner.frame_index:
                    raise ValueError(f"request at frame {frame} lies before frame {runner.frame_index}")
                results = runner.apply(kind, msg)
                if kind == RESET:
                    diverged = None
                recorder.request(kind, msg, runner.next_request_stamp_ns())
                recorder.output("status", convert.diagnostic_array(
                    runner.stamp_ns, [r.status() for r in results]), runner.stamp_ns)
                q += 1
                applied += 1
            if runner.frame_index >= frames:
                break
            if diverged is not None:  # as the node: no stepping until a reset (at this same frame)
                if q < len(queue) and queue[q][1][0] == runner.frame_index:
                    continue
                break
            try:
                runner.step()
            except SimulationDiverged as exc:
                diverged = str(exc)
                continue
            record(due_outputs(settings, runner.frame_index, runner.frame_dt))
            if progress and (runner.frame_index % 30 == 0 or runner.frame_index == frames):
                print(f"\r  frame {runner.frame_index}/{frames}", end="", flush=True)
        if progress:
            print()
    finally:
        recorder.close({"frames": runner.frame_index, "sim_time_s": runner.sim_time,
                        "requests_recorded": recorder.requests_recorded, "error": diverged or ""})
    return {"frames": runner.frame_index, "requests": applied, "device": str(dev),
            "wall_s": time.perf_counter() - t0}


def compare_recordings(a, b) -> dict:
    """Compare body poses, fluid clouds and the bodies' fluid wrenches of two recordings stamp by stamp
    (exact equality; wrenches keyed by stamp and body frame)."""
    from ..io import convert

    meta_a = mcap_read.read_metadata(a)
    topics = json.loads(meta_a["hetfluid"]["topics"])
    summary_a = meta_a.get("hetfluid.summary", {})
    out = {"equal": True, "compared": 0, "message": ""}
    for key in ("poses", "cloud", "wrenches"):
        topic = topics.get(key)
        if topic is None:
            continue
        msgs = [{_compare_key(key, m.message): m.message for m in mcap_read.iter_messages(p, [topic])}
                for p in (a, b)]
        common = sorted(set(msgs[0]) & set(msgs[1]))
        # a live node drops clouds its cloud thread could not keep up with, and says how many
        dropped = int(summary_a.get("clouds_dropped", 0)) if key == "cloud" else 0
        missing = len(msgs[1]) - len(common)
        last_a = max((k[0] if isinstance(k, tuple) else k for k in msgs[0]), default=None)
        cut_tail = key == "wrenches" and len(common) == len(msgs[0]) and all(
            k[0] >= last_a for k in set(msgs[1]) - set(msgs[0]))  # an unfinished file cut inside its last frame
        if len(common) == len(msgs[0]) and 0 < missing <= dropped:
            out["message"] += f"{topic}: {missing} clouds the live node dropped are not compared. "
        elif cut_tail and missing:
            out["message"] += f"{topic}: {missing} wrenches of the last recorded frame are missing (cut off). "
        elif len(common) != len(msgs[0]) or len(common) != len(msgs[1]):
            out["equal"] = False
            out["message"] += f"{topic}: {len(msgs[0])} vs {len(msgs[1])} messages ({len(common)} stamps common). "
        for stamp in common:
            ma, mb = msgs[0][stamp], msgs[1][stamp]
            if key == "poses":
                pa, qa = convert.pose_array_to_numpy(ma)
                pb, qb = convert.pose_array_to_numpy(mb)
                same = pa.shape == pb.shape and (pa == pb).all() and (qa == qb).all()
            elif key == "wrenches":
                same = ma.wrench == mb.wrench
            else:
                same = bytes(ma.data) == bytes(mb.data)
            out["compared"] += 1
            if not same:
                out["equal"] = False
                out["message"] += f"{topic}: differs at stamp {stamp} ns. "
                break
    if out["equal"]:
        out["message"] = f"identical: {out['compared']} pose, cloud and wrench messages compared bit for bit" + \
            (f" ({out['message'].strip()})" if out["message"] else "")
    return out


def _compare_key(key: str, msg):
    from ..io import convert

    stamp = convert.ns_from_time(msg.header.stamp)
    return (stamp, msg.header.frame_id) if key == "wrenches" else stamp  # one wrench per body per frame


def extract_inputs(in_path, out_path) -> int:
    """Write an input-only recording: IN's metadata and its request messages at their log times."""
    from ..ros.recording import REQUEST_TOPICS, SessionRecorder

    setup = recording_setup(in_path)
    topics, meta = setup["topics"], dict(setup["meta"])
    if Path(out_path).exists():
        raise FileExistsError(f"{out_path} exists; refusing to overwrite it")
    kinds = [k for k in REQUEST_TOPICS if k in topics]
    kind_of = {topics[k]: k for k in kinds}
    meta["inputs_from"] = str(in_path)
    rec = SessionRecorder(out_path, topics, meta, outputs=(), requests=kinds)
    n = 0
    try:
        for m in mcap_read.iter_messages(in_path, list(kind_of)):
            rec.request(kind_of[m.topic], m.message, m.log_time_ns)
            n += 1
    finally:
        rec.close(setup["summary"] or None)
    return n


# -- republishing --------------------------------------------------------------------------------
def republish(path, rate: float = 1.0, inputs_only: bool = False, topics=None, wait_s: float = 5.0,
              quiet: bool = False) -> int:
    """Publish a recording's messages at the recorded pace (log time / rate)."""
    import threading

    import rclpy
    from rclpy.qos import QoSProfile
    from rclpy.signals import SignalHandlerOptions
    from std_srvs.srv import Trigger

    from ..io import msg_defs
    from ..ros.recording import REQUEST_TOPICS

    infos = {t.topic: t for t in mcap_read.list_topics(path)}
    try:
        rec_topics = recording_setup(path, for_resimulation=False)["topics"]
    except (ValueError, KeyError):
        rec_topics = {}
    request_topics = {rec_topics.get(k) for k in REQUEST_TOPICS} - {None}
    reset_topic = rec_topics.get("reset")
    chosen = set(infos)
    if inputs_only:
        chosen &= request_topics
    if topics:
        chosen &= set(topics)
    chosen = {t for t in chosen if infos[t].message_count > 0}
    from ..io import tf_message
    unpublishable = {t for t in chosen if infos[t].type_name == tf_message.TYPE_NAME and not tf_message.HAVE_TF2_MSGS}
    if unpublishable:  # a warning, also with --quiet
        print(f"hetfluid-replay: not republishing {', '.join(sorted(unpublishable))}: tf2_msgs is not installed "
              "(a ROS install has it)", file=sys.stderr)
    chosen -= unpublishable
    if not chosen:
        print("hetfluid-replay: nothing to publish", file=sys.stderr)
        return 1
    import signal

    stop = threading.Event()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    node = rclpy.create_node("hetfluid_replay")
    try:
        pubs, clients = {}, {}
        for t in sorted(chosen):
            if t == reset_topic:
                clients[t] = node.create_client(Trigger, t)
                continue
            qos = infos[t].offered_qos[0] if infos[t].offered_qos else QoSProfile(depth=10)
            pubs[t] = node.create_publisher(msg_defs.message_class(infos[t].type_name), t, qos)
        # a fresh publisher drops what it sends before discovery: wait (bounded) for the node's
        # request subscriptions, or else for anyone to listen to any of the replayed topics
        wait_for = [t for t in pubs if t in request_topics]
        deadline = time.monotonic() + wait_s
        while pubs and time.monotonic() < deadline and not stop.is_set():
            if wait_for and all(pubs[t].get_subscription_count() > 0 for t in wait_for):
                break
            if not wait_for and any(p.get_subscription_count() > 0 for p in pubs.values()):
                break
            rclpy.spin_once(node, timeout_sec=0.05)
        for t, c in clients.items():
            c.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic()))
        count, first, wall0 = 0, None, time.monotonic()
        for m in mcap_read.iter_messages(path, sorted(chosen)):
            if stop.is_set():
                break
            if first is None:
                first = m.log_time_ns
            target = wall0 + (m.log_time_ns - first) / 1e9 / rate
            while not stop.is_set() and time.monotonic() < target:
                rclpy.spin_once(node, timeout_sec=min(0.05, max(0.0, target - time.monotonic())))
            if m.topic in clients:
                fut = clients[m.topic].call_async(Trigger.Request())
                rclpy.spin_until_future_complete(node, fut, timeout_sec=30.0)
            else:
                pubs[m.topic].publish(m.message)
            count += 1
            if not quiet and count % 100 == 0:
                print(f"\r  {count} messages, t={(m.log_time_ns - first) / 1e9:.2f} s", end="", flush=True)
        # let reliable publishers deliver the tail before the node goes away
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        if not quiet:
            print(f"\rreplayed {count} messages on {len(chosen)} topics")
        return 0
    finally:
        node.destroy_node()
        for s, h in previous.items():
            signal.signal(s, h)
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
