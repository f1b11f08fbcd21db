#!/usr/bin/env bash
# Set up (first time), build, lint and run the whole test suite.
# Extra arguments go to pytest, e.g.  scripts/test.sh -k plant -x
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
"$PAMPLATE_ROOT/scripts/install_test_tools.sh"  # AVR toolchain and simavr for the firmware tests
cd "$PAMPLATE_ROOT"
echo "pamplate tests: ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE" >&2
exec python -m pytest "$@"
