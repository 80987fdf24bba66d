#!/usr/bin/env python3
"""The include-order check must fail on the fixture tree beside this file, which holds the
tracker's old upward include (core/tracking -> core/pipeline) and one example of each other rule
broken, and it must name exactly those lines: no more (the allowed includes there), no fewer.

Usage: fixture_test.py CHECKER ORDER_FILE
"""
import os
import subprocess
import sys

EXPECTED = {
    "core/tracking/tracker.hpp:13": "core/pipeline/system_config.hpp",  # the tracker's old include
    "core/tracking/relative.cpp:2": "../pipeline/system_config.hpp",
    "core/widgets/": "not named",
    "core/map/third_party.hpp:4": "DDS",
    "core/map/third_party.hpp:5": "PCL",
    "plugins/alpha/alpha.cpp:4": "plugin beta",
    "plugins/alpha/alpha.cpp:5": "transport/",
    "transport/publisher.hpp:5": "server/",
}


def main():
    checker, order = sys.argv[1], sys.argv[2]
    fixture = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fixture")
    run = subprocess.run([sys.executable, checker, "--root", fixture, "--order", order],
                         capture_output=True, text=True, check=False)
    print(run.stdout, end="")
    print(run.stderr, end="", file=sys.stderr)
    failures = []
    if run.returncode != 1:
        failures.append(f"checker exited {run.returncode}, expected 1 (violations found)")
    reported = {}
    for line in run.stdout.splitlines():
        if line.startswith("check-includes:"):
            continue
        where = line.split(": ", 1)[0]
        reported[where] = line
    for where, needle in EXPECTED.items():
        if where not in reported:
            failures.append(f"not reported: {where} ({needle})")
        elif needle not in reported[where]:
            failures.append(f"{where} reported without '{needle}': {reported[where]}")
    for where in sorted(set(reported) - set(EXPECTED)):
        failures.append(f"reported but allowed: {reported[where]}")
    for f in failures:
        print("FAIL:", f)
    if not failures:
        print(f"fixture_test: the check fails on the fixture, naming all {len(EXPECTED)} violations")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
