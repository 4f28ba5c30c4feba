"""hetfluid-render: draw the fluid particles and rigid bodies of a recording as a PNG or an animated GIF.

``hetfluid-render IN.mcap --out F.png`` draws the last recorded cloud (``--time T`` picks another);
``--out F.gif`` animates up to ``--frames N`` clouds spread over the recording. Particles are
coloured by speed (dark blue = still, up to white at ``--vmax``), bodies are drawn from their
recorded markers (box, sphere, cylinder, mesh) in their recorded poses, static scene geometry
(from the scene in the recording's metadata) in grey. Orthographic views: ``xz`` (side, default),
``xy`` (top), ``yz`` (end) or ``iso``. Every picture has a speed colour bar [m/s], the simulated
time and a scale bar, axes in metres (side, top and end views) and, with ``--labels``, the body
names; matplotlib (the ``plot`` extra) draws them, else a built-in overlay with a digit font.
GIFs take one adaptive 256-colour palette for the animation (the speed shades keep their colours).

An unfinished recording (a killed node) is drawn as far as it is readable, with a one-line warning
on stderr. Errors (a missing, empty or non-MCAP input, a recording without clouds) end with one
line on stderr and exit code 2. An existing ``--out`` file is replaced only with ``--overwrite``;
the input recording itself or a folder is never written over.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..io import convert, mcap_read
from ..io.gif import lzw_decode, lzw_encode, write_gif  # noqa: F401  (lzw_*: the tests' GIF checks)
from ..io.png import write_png
from .render_annotate import PAPER, Annotator

BACKGROUND = np.array(PAPER, np.uint8)
STATIC_RGB = np.array([200, 200, 206], float)
BODY_RGB = np.array([230, 120, 30], float)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hetfluid-render", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="recording (.mcap) with ~/fluid/points and ~/bodies/markers")
    p.add_argument("--out", required=True, help="F.png (one frame) or F.gif (animation)")
    p.add_argument("--view", default="xz", choices=("xz", "xy", "yz", "iso"))
    p.add_argument("--width", type=int, default=640, help="image width [px] (height follows the scene)")
    p.add_argument("--time", type=float, help="PNG: draw the cloud nearest this recording time [s] (default: last)")
    p.add_argument("--frames", type=int, default=48, help="GIF: most frames (default 48)")
    p.add_argument("--fps", type=float, default=12.0, help="GIF: frames per second (default 12)")
    p.add_argument("--vmax", type=float, help="speed shown white [m/s] (default: 99th percentile)")
    p.add_argument("--labels", action="store_true", help="write each body's name beside it")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out image")
    return p


def _error(message) -> int:
    print(f"hetfluid-render: error: {message}", file=sys.stderr)
    return 2


def _refuse_output(out: Path, input_path: Path, overwrite: bool) -> str | None:
    """Why writing ``out`` would clobber something (None if it would not)."""
    if out.is_dir():
        return f"--out {out} is a folder"
    if out.exists() and input_path.exists() and out.resolve() == input_path.resolve():
        return f"--out {out} is the input recording"
    if out.exists() and not overwrite:
        return f"{out} exists; pass --overwrite to replace it"
    return None


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    if out.suffix.lower() not in (".png", ".gif"):
        return _error("--out must end in .png or .gif")
    if not Path(args.input).is_file():
        return _error(f"{args.input!r} is a folder, not a recording" if Path(args.input).is_dir()
                      else f"no such file {args.input!r}")
    refusal = _refuse_output(out, Path(args.input), args.overwrite)
    if refusal:
        return _error(refusal)
    if not (args.width >= 16 and args.frames >= 1 and args.fps > 0):
        return _error("--width must be >= 16, --frames >= 1 and --fps > 0")
    try:
        check = mcap_read.check(args.input)
        if check.warning():
            print(f"hetfluid-render: warning: {check.warning()}", file=sys.stderr)
        n = render(args.input, out, view=args.view, width=args.width, at_time=args.time, max_frames=args.frames,
                   fps=args.fps, vmax=args.vmax, labels=args.labels)
    except ValueError as exc:  # RecordingError (a damaged file), no clouds
        return _error(exc)
    except OSError as exc:  # the output folder cannot be created or written
        return _error(f"{exc.filename}: {exc.strerror}" if exc.filename else exc)
    print(f"wrote {out} ({n} frame{'s' if n != 1 else ''})")
    return 0


# -- reading -------------------------------------------------------------------------------------
def _topics(path) -> dict:
    meta = mcap_read.read_metadata(path).get("hetfluid", {})
    if "topics" in meta:
        try:
            topics = json.loads(meta["topics"])
        except ValueError:
            topics = None
        if not (isinstance(topics, dict) and all(isinstance(t, str) for t in topics.values())):
            raise mcap_read.RecordingError(f"{path}: metadata 'topics' is not a JSON object of topic names")
        return topics
    infos = mcap_read.list_topics(path)
    pick = lambda suffix, t: next((i.topic for i in infos if i.topic.endswith(suffix) and i.type_name == t), None)  # noqa: E731
    return {"cloud": pick("fluid/points", "sensor_msgs/msg/PointCloud2"),
            "markers": pick("bodies/markers", "visualization_msgs/msg/MarkerArray")}


def static_points(path) -> np.ndarray:
    """Boundary sample positions of the recording's scene (empty if the scene cannot be loaded)."""
    from ..sim.scenes import SceneError, load_scene

    meta = mcap_read.read_metadata(path).get("hetfluid", {})
    if "scene" not in meta:
        return np.zeros((0, 3))
    try:
        with tempfile.TemporaryDirectory() as tmp:
            scene_arg = meta["scene"]
            if meta.get("scene_yaml"):
                p = Path(tmp) / "scene.yaml"
                p.write_text(meta["scene_yaml"])
                scene_arg = str(p)
            overrides = json.loads(meta.get("solver_overrides", "{}"))
            if not isinstance(overrides, dict):
                raise ValueError("solver_overrides is not a JSON object")
            builder = load_scene(scene_arg, overrides).builder()
    except (SceneError, ValueError, OSError):
        return np.zeros((0, 3))
    pts = builder._static_points  # host-side samples; no device needed
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def read_frames(path):
    """[(stamp_ns, fluid xyz (n,3), speed (n,), markers list)] for every recorded cloud."""
    topics = _topics(path)
    cloud_topic, marker_topic = topics.get("cloud"), topics.get("markers")
    if cloud_topic is None:
        raise ValueError(f"{path}: no fluid cloud topic")
    wanted = [t for t in (cloud_topic, marker_topic) if t]
    frames, markers = [], []
    for m in mcap_read.iter_messages(path, wanted):
        if m.topic == marker_topic:
            markers = [mk for mk in m.message.markers if mk.action == mk.ADD]
        else:
            cols = convert.cloud_to_numpy(m.message)
            xyz = convert.cloud_xyz(m.message).astype(np.float64)
            speed = cols.get("speed", np.zeros(len(xyz))).astype(np.float64)
            frames.append((convert.ns_from_time(m.message.header.stamp), xyz, speed, markers))
    if not frames:
        raise ValueError(f"{path}: no fluid clouds recorded on {cloud_topic}")
    return frames


# -- geometry --------------------------------------------------------------------------------------
def _quat_matrix(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


_MESH_CACHE: dict = {}


def marker_points(marker, step: float) -> np.ndarray:
    """Surface samples of a body marker in the world frame, about ``step`` apart [m]."""
    s = np.array([marker.scale.x, marker.scale.y, marker.scale.z])
    if marker.type == marker.MESH_RESOURCE:
        local = _mesh_points(marker.mesh_resource) * s
    else:
        n = np.maximum(2, np.ceil(s / step).astype(int) + 1)
        g = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, k) for k in n], indexing="ij"), -1).reshape(-1, 3)
        if marker.type == marker.CUBE:
            local = g[np.any(np.abs(g) >= 0.5 - 1e-9, axis=1)]
        elif marker.type == marker.SPHERE:
            local = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12) * 0.5
        elif marker.type == marker.CYLINDER:
            r = np.linalg.norm(g[:, :2], axis=1, keepdims=True)
            local = np.concatenate([g[:, :2] / np.maximum(r, 1e-12) * 0.5, g[:, 2:]], 1)
            local = np.concatenate([local, g[np.abs(g[:, 2]) >= 0.5 - 1e-9]])
            local = local[np.linalg.norm(local[:, :2], axis=1) <= 0.5 + 1e-9]
        else:
            return np.zeros((0, 3))
        local = local * s
    p, q = marker.pose.position, marker.pose.orientation
    return local @ _quat_matrix((q.x, q.y, q.z, q.w)).T + np.array([p.x, p.y, p.z])


def _mesh_points(uri: str) -> np.ndarray:
    if uri not in _MESH_CACHE:
        try:
            import trimesh

            from ..ros.marker_parsing import resolve_mesh_uri

            mesh = trimesh.load(resolve_mesh_uri(uri), force="mesh")
            v = np.asarray(mesh.vertices, float)
            f = np.asarray(mesh.faces, int)
            _MESH_CACHE[uri] = np.concatenate([v, v[f].mean(axis=1)]) if len(f) else v
        except Exception:  # a mesh that cannot be read is simply not drawn
            _MESH_CACHE[uri] = np.zeros((0, 3))
    return _MESH_CACHE[uri]


def project(points: np.ndarray, view: str) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) image-plane coordinates (v up) and depth (larger = nearer the viewer)."""
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    if view == "xz":
        return np.stack([x, z], 1), -y
    if view == "xy":
        return np.stack([x, y], 1), z
    if view == "yz":
        return np.stack([y, z], 1), x
    c, s = np.cos(np.radians(35.0)), np.sin(np.radians(35.0))
    u = x * c - y * s
    v = z * 0.9 + (x * s + y * c) * 0.35
    return np.stack([u, v], 1), -(x * s + y * c) * 0.9 + z * 0.3


class Canvas:
    """An RGB image with a fixed world->pixel mapping and depth-sorted disk splatting."""

    def __init__(self, lo_uv, hi_uv, width: int):
        self.lo = np.asarray(lo_uv, float)
        span = np.maximum(np.asarray(hi_uv, float) - self.lo, 1e-6)
        self.scale = (width - 1) / span[0]
        self.width = int(width)
        self.height = max(16, int(np.ceil(span[1] * self.scale)) + 1)
        self.clear()

    def clear(self):
        self.rgb = np.empty((self.height, self.width, 3), np.uint8)
        self.rgb[:] = BACKGROUND
        self.depth = np.full((self.height, self.width), -np.inf)

    def splat(self, uv, depth, colors, radius_px: float, depth_test: bool = False):
        """Disks of ``radius_px``; with ``depth_test`` a pixel only takes a nearer point (z-buffer)."""
        if len(uv) == 0:
            return
        order = np.argsort(depth, kind="stable")  # far first, near drawn last
        px = (uv[order] - self.lo) * self.scale
        cols = np.asarray(colors, float)
        cols = cols[order] if cols.ndim == 2 else np.broadcast_to(cols, (len(order), 3))
        r = max(0.5, radius_px)
        k = int(np.ceil(r))
        offsets = [(dx, dy) for dx in range(-k, k + 1) for dy in range(-k, k + 1) if dx * dx + dy * dy <= r * r + 0.25]
        ix0 = np.round(px[:, 0]).astype(int)
        iy0 = self.height - 1 - np.round(px[:, 1]).astype(int)
        c8 = np.clip(cols, 0, 255).astype(np.uint8)
        d_sorted = np.asarray(depth, float)[order]
        for dx, dy in offsets:
            ix, iy = ix0 + dx, iy0 + dy
            ok = (ix >= 0) & (ix < self.width) & (iy >= 0) & (iy < self.height)
            if depth_test:
                ok[ok] = d_sorted[ok] >= self.depth[iy[ok], ix[ok]]
                self.depth[iy[ok], ix[ok]] = d_sorted[ok]
            self.rgb[iy[ok], ix[ok]] = c8[ok]  # later (nearer) points win: fancy assignment keeps the last


def speed_colors(speed: np.ndarray, vmax: float) -> np.ndarray:
    """Dark blue (still) -> light blue -> white (fast)."""
    t = np.clip(speed / max(vmax, 1e-9), 0, 1)[:, None]
    a, b, c = np.array([20, 60, 160.0]), np.array([60, 160, 235.0]), np.array([245, 250, 255.0])
    return np.where(t < 0.5, a + (b - a) * (t * 2), b + (c - b) * ((t - 0.5) * 2))


def _shade(base, depth):
    if len(depth) == 0:
        return np.zeros((0, 3))
    d = (depth - depth.min()) / max(float(np.ptp(depth)), 1e-9)
    return base[None, :] * (0.8 + 0.2 * d[:, None])


# -- rendering -------------------------------------------------------------------------------------
def render(path, out, view="xz", width=640, at_time=None, max_frames=48, fps=12.0, vmax=None,
           labels=False) -> int:
    frames = read_frames(path)
    statics = static_points(path)
    out = Path(out)
    if out.suffix.lower() == ".png":
        if at_time is None:
            chosen = [frames[-1]]
        else:
            t0 = frames[0][0]
            chosen = [min(frames, key=lambda f: abs((f[0] - t0) / 1e9 - at_time))]
    else:
        idx = np.unique(np.linspace(0, len(frames) - 1, max(1, min(max_frames, len(frames)))).round().astype(int))
        chosen = [frames[i] for i in idx]
    # one fixed view for every frame: scene bounds + fluid bounds (robust to stray particles)
    every = [statics] + [f[1] for f in chosen]
    allpts = np.concatenate([p for p in every if len(p)]) if any(len(p) for p in every) else np.zeros((1, 3))
    uv_all, _ = project(allpts, view)
    lo, hi = np.percentile(uv_all, 0.2, axis=0), np.percentile(uv_all, 99.8, axis=0)
    if len(statics):
        suv, _ = project(statics, view)
        lo, hi = np.minimum(lo, suv.min(0)), np.maximum(hi, suv.max(0))
    margin = 0.05 * float(np.max(hi - lo))
    spacing = _spacing(path)
    if vmax is None:
        speeds = np.concatenate([f[2] for f in chosen])
        vmax = float(np.percentile(speeds, 99)) if len(speeds) else 1.0
        vmax = max(vmax, 0.05)
    annotator = Annotator(width, float(hi[0] - lo[0] + 2 * margin), view, vmax, speed_colors,
                          _title(path, spacing, len(chosen[-1][1])))
    canvas = Canvas(lo - margin, hi + margin, annotator.canvas_width)
    annotator.attach(canvas.lo, canvas.scale)
    radius_px = max(1.0, 0.55 * spacing * canvas.scale)
    t_first = frames[0][0]
    s_uv, s_d = project(statics, view) if len(statics) else (np.zeros((0, 2)), np.zeros(0))
    s_col = _shade(STATIC_RGB, s_d)
    images = []
    for k, (stamp, xyz, speed, markers) in enumerate(chosen):
        canvas.clear()
        uv, d = project(xyz, view)
        body_pts = [marker_points(m, spacing * 0.3) for m in markers]
        body_pts = np.concatenate(body_pts) if body_pts else np.zeros((0, 3))
        buv, bd = project(body_pts, view)
        # static geometry as a backdrop (a cut-away view: tank walls never hide the fluid), then
        # one depth-sorted pass so that bodies and fluid occlude each other correctly
        canvas.splat(s_uv, s_d, s_col, radius_px)
        canvas.splat(uv, d, speed_colors(speed, vmax), radius_px, depth_test=True)
        canvas.splat(buv, bd, _shade(BODY_RGB, bd), max(1.0, 0.5 * radius_px), depth_test=True)
        if len(chosen) > 1:  # a progress bar along the bottom edge
            bar = int(round((k + 1) / len(chosen) * (canvas.width - 1)))
            canvas.rgb[-3:, :bar] = (60, 60, 60)
        names = body_labels(markers, view) if labels else []
        images.append(annotator.frame(canvas.rgb.copy(), (stamp - t_first) / 1e9, names))
    annotator.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".png":
        key = {"Labels": annotator.label_legend(names)} if labels and annotator.backend == "builtin" else {}
        write_png(out, images[0], {"Title": annotator.title, **key})
    else:
        write_gif(out, images, delay_cs=max(2, int(round(100.0 / fps))))
    return len(images)


def body_labels(markers, view: str) -> list:
    """[(u, v, name)]: each body's name at its projected centre (name = marker ns, '/id' when set)."""
    out = []
    for m in markers:
        p = m.pose.position
        uv, _ = project(np.array([[p.x, p.y, p.z]]), view)
        out.append((float(uv[0, 0]), float(uv[0, 1]), f"{m.ns}/{m.id}" if m.id else m.ns))
    return out


def _title(path, spacing: float, particles: int) -> str:
    meta = mcap_read.read_metadata(path).get("hetfluid", {})
    scene = Path(str(meta.get("scene", "scene"))).stem
    return f"{scene} ({Path(path).name}): dx = {spacing:g} m, {particles} fluid particles"


def _spacing(path) -> float:
    meta = mcap_read.read_metadata(path).get("hetfluid", {})
    try:
        return float(json.loads(meta["parameters"])["solver.spacing"])
    except (KeyError, ValueError, TypeError):
        return 0.02


if __name__ == "__main__":
    sys.exit(main())
