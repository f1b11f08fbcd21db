#!/usr/bin/env bash
# The README's main command: the simulator with the LQR controller. The ball is placed
# off centre, stabilized, then follows the circle; the run is recorded as a rosbag and
# reported (figures and metrics), in runs/<date-time>-demo/ ($PAMPLATE_RUNS overrides runs/).
# Extra arguments go to the launcher, e.g.  scripts/demo.sh --duration 60
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
run="${PAMPLATE_RUNS:-$PAMPLATE_ROOT/runs}/$(date +%Y%m%d-%H%M%S)-demo"
echo "pamplate demo: ROS_DOMAIN_ID=$ROS_DOMAIN_ID, recording to $run (Ctrl-C ends it early, cleanly)" >&2
launch="$(python -c 'from pamplate_bringup.processes import executable; print(executable("pamplate_bringup", "launch"))')"
status=0
"$launch" --scenario demo --record "$run" "$@" || status=$?
if [[ -f $run/report/metrics.md ]]; then
  echo
  sed -n '/^## Stabilization/,/^## Control effort/p' "$run/report/metrics.md" | sed '$d'
  echo "bag:     $run/bag"
  echo "report:  $run/report/metrics.md (and metrics.json)"
  echo "figures: $run/report/figures/overview.png (and .pdf; path, position, velocity, valves, estimate)"
fi
exit "$status"
