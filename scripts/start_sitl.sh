#!/usr/bin/env bash
# Start the aerial-manipulator SITL: the simulator and the flight stack, in lockstep at 1 kHz.
# Creates or reuses .venv on first use. `scripts/start_sitl.sh --help` lists the options.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
source "$ROOT/scripts/_venv.sh"
exec python "$ROOT/scripts/launch_sitl.py" "$@"
