"""hetfluid-sim's input errors: one line on stderr naming the problem, exit code 2; warnings go on."""

import pytest

from hetfluid_ros.cli.sim import main
from test_node_requests import TINY_SCENE


@pytest.fixture
def scene(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY_SCENE)
    return str(path)


def _run(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse errors
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("args, problem", [
    (["--steps", "-5"], "argument --steps: must be an integer >= 1, got '-5'"),
    (["--steps", "0"], "argument --steps: must be an integer >= 1"),
    (["--steps", "2.5"], "argument --steps: expected an integer, got '2.5'"),
    (["--duration", "0"], "argument --duration: must be a finite number > 0, got '0'"),
    (["--duration", "nan"], "argument --duration: must be a finite number > 0, got 'nan'"),
    (["--duration=-inf"], "argument --duration: must be a finite number > 0"),
    (["--duration", "soon"], "argument --duration: expected a number, got 'soon'"),
    (["--max-particles", "0"], "argument --max-particles: must be an integer >= 1"),
    (["--memory-headroom-mib", "nan"], "argument --memory-headroom-mib: must be a finite number >= 0"),
    (["--set", "spacing"], "--set 'spacing': expected NAME=VALUE"),
    (["--set", "spacing=-1"], "parameters.spacing"),
])
def test_bad_arguments_are_one_line_and_exit_2(scene, capsys, args, problem):
    code, out, err = _run(["--scene", scene, "--device", "cpu", *args], capsys)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hetfluid-sim: error: ") and problem in lines[0], err


def test_missing_scene_and_huge_scene(tmp_path, capsys):
    code, _, err = _run(["--scene", str(tmp_path / "nope.yaml")], capsys)
    assert code == 2 and "no such file" in err and len(err.strip().splitlines()) == 1
    huge = tmp_path / "huge.yaml"
    huge.write_text("fluid:\n  - box: {lo: [0, 0, 0], hi: [1000, 1000, 1000]}\n")
    code, _, err = _run(["--scene", str(huge)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "fluid[0] needs 125,000,000,000,000 particles" in err and "--max-particles" in err


def test_mcap_refuses_an_existing_file_unless_forced(scene, tmp_path, capsys):
    mcap = tmp_path / "run.mcap"
    mcap.write_bytes(b"precious")
    code, _, err = _run(["--scene", scene, "--device", "cpu", "--steps", "2", "--quiet", "--mcap", str(mcap)], capsys)
    assert code == 2 and err.strip() == f"hetfluid-sim: error: --mcap {mcap}: the file exists; pass --force to replace it"
    assert mcap.read_bytes() == b"precious"
    code, _, err = _run(["--scene", scene, "--device", "cpu", "--steps", "2", "--quiet", "--mcap", str(mcap),
                         "--force"], capsys)
    assert code == 0, err
    from hetfluid_ros.io import mcap_read

    assert any(t.topic == "/hetfluid/fluid/points" for t in mcap_read.list_topics(mcap))


def test_unheld_fluid_warns_and_runs(tmp_path, capsys):
    path = tmp_path / "spill.yaml"
    path.write_text(TINY_SCENE.replace("hi: [0.12, 0.12, 0.12]", "hi: [0.6, 0.12, 0.12]"))  # past the tank's x = 0.4
    code, out, err = _run(["--scene", str(path), "--device", "cpu", "--steps", "1", "--quiet"], capsys)
    assert code == 0 and "done:" in out
    warning = [line for line in err.splitlines() if line.startswith("hetfluid-sim: warning:")]
    assert len(warning) == 1 and "fluid[0]: 112 of 320 fluid particles are in no tank" in warning[0], err


def test_budget_flags_reach_the_world(scene, capsys):
    code, _, err = _run(["--scene", scene, "--device", "cpu", "--steps", "1", "--max-particles", "100"], capsys)
    assert code == 2 and "max_particles=100" in err


def test_a_diverged_run_still_writes_its_json(scene, tmp_path, capsys):
    """A 1 mm/s runaway limit makes the first frame diverge: exit 3, one error line, and the
    summary says how far the run got and why it stopped."""
    import json

    summary = tmp_path / "run.json"
    code, _, err = _run(["--scene", scene, "--steps", "5", "--quiet", "--set", "max_speed=0.001",
                         "--json", str(summary)], capsys)
    assert code == 3
    assert "error: frame 0" in err and "fluid particles" in err
    data = json.loads(summary.read_text())
    assert data["outcome"] == "diverged" and "fluid particles" in data["error"]
    assert data["simulated_time"] == 0.0
