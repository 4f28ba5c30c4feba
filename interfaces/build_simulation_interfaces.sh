#!/usr/bin/env bash
# Generate and install simulation_interfaces (Python + C type supports) into a virtual environment
# that holds the PyPI ROS wheels (the `ros` and `interfaces` extras): `make` runs it once.
# Usage: interfaces/build_simulation_interfaces.sh VENV
# Without cmake or a C/C++ compiler it says so and exits 0: the node then serves everything except
# the simulation_interfaces services (msg_docs/simulation_interfaces.md).
set -euo pipefail
venv=$(cd "$1" && pwd)
src=$(cd "$(dirname "$0")/simulation_interfaces" && pwd)
build="$venv/build/simulation_interfaces"
for tool in cmake cc c++; do
  if ! command -v "$tool" > /dev/null; then
    echo "simulation_interfaces: not built: '$tool' not found (apt install cmake g++ python3-dev)," \
         "so the node will serve its own topics and services only" >&2
    exit 0
  fi
done
export AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv" PATH="$venv/bin:$PATH"
# the wheels' bootstrapper would re-exec Python with this set: set it once for every generator call
export LD_LIBRARY_PATH="$venv/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
start=$(date +%s)
mkdir -p "$build"
cmake -S "$src" -B "$build" -DCMAKE_INSTALL_PREFIX="$venv" -DPython3_EXECUTABLE="$venv/bin/python" \
  -DBUILD_TESTING=OFF > "$build.log" 2>&1 || { tail -30 "$build.log"; exit 1; }
cmake --build "$build" -j "$(nproc)" >> "$build.log" 2>&1 || { tail -30 "$build.log"; exit 1; }
cmake --install "$build" >> "$build.log" 2>&1 || { tail -30 "$build.log"; exit 1; }
touch "$venv/.simulation_interfaces"  # make's stamp: built
echo "simulation_interfaces: generated and installed into $venv in $(( $(date +%s) - start )) s (log: $build.log)"
