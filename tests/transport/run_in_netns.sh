#!/bin/sh
# Runs a command inside a private network namespace whose only interface is loopback, so no DDS
# test traffic (multicast included) can leave the machine whatever the participant does.
# Used as the CTest launcher of every DDS test and by the DDS benchmark instructions.
# Needs root (or CAP_SYS_ADMIN) for unshare -n; fails loudly otherwise, never runs unconfined.
set -eu
if [ "$#" -eq 0 ]; then
  echo "usage: run_in_netns.sh <program> [args...]" >&2
  exit 2
fi
exec unshare --net -- sh -c '
  set -e
  ip link set lo up
  ip link set lo multicast on
  exec "$@"
' run_in_netns "$@"
