"""Write docs/parameters.md from the solver's parameter table (python -m hetfluid_ros.bench.parameter_docs)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..sim.config import parameter_table


def render() -> str:
    lines = ["# Solver parameters", "",
             "Generated from `hetfluid_ros/sim/config.py` (`python -m hetfluid_ros.bench.parameter_docs`).",
             "The same table validates scene files (`parameters:`), `hetfluid-sim --set NAME=VALUE` and the",
             "node's ROS parameters.", "",
             "| name | default | unit | range / choices | description |", "|---|---|---|---|---|"]
    for row in parameter_table():
        if row.get("choices"):
            rng = " \\| ".join(row["choices"])
        elif row.get("min") is not None:
            rng = f"[{row['min']:g}, {row['max']:g}]"
        else:
            rng = ""
        default = row["default"]
        default = f"{default:g}" if isinstance(default, float) else str(default)
        lines.append(f"| `{row['name']}` | {default} | {row.get('unit', '')} | {rng} | {row['description']} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="docs/parameters.md")
    args = p.parse_args(argv)
    Path(args.out).write_text(render())
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
