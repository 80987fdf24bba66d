#!/usr/bin/env python3
"""class_rules_fixture CHECK_CLASSES: scripts/check-classes fails on a tree with a large class
without a reason (its size split over a header and a source file, comments and blank lines not
counted), and on two classes with one name; it passes once the reason is written and the name
is unique."""
import os
import subprocess
import sys
import tempfile


def write(root, rel, text):
    path = os.path.join(root, rel)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


def run(check, root):
    r = subprocess.run([sys.executable, check, root], capture_output=True, text=True, check=False)
    return r.returncode, r.stdout + r.stderr


def main():
    check = sys.argv[1]
    failures = []
    with tempfile.TemporaryDirectory() as root:
        members = "".join(f"  int f{i}();\n" for i in range(200))
        bodies = "".join(f"int Big::f{i}() {{\n  return {i};\n}}\n" for i in range(40))  # 3 lines each
        comments = "".join("// a comment line, not counted\n\n" for _ in range(200))
        write(root, "core/x/big.hpp", "#pragma once\nclass Big {\n public:\n" + members + "};\n")
        write(root, "core/x/big.cpp", '#include "core/x/big.hpp"\n' + comments + bodies)
        write(root, "core/x/small.hpp", "#pragma once\n" + comments + "class Small {\n  int a;\n};\n")
        write(root, "server/y/small.hpp", "#pragma once\nclass Small {\n  int b;\n};\n")
        code, out = run(check, root)
        if code != 1:
            failures.append(f"expected exit 1, got {code}")
        if "class Big has 323 lines" not in out:  # 203 in the header + 120 in the source
            failures.append("the large class was not reported with 323 lines")
        if "class Small is also defined" not in out:
            failures.append("the two classes named Small were not reported")
        if failures:
            print(out)

        write(root, "core/x/big.hpp", "#pragma once\n// Large class: a fixture.\nclass Big {\n public:\n" + members + "};\n")
        write(root, "server/y/small.hpp", "#pragma once\nclass Smaller {\n  int b;\n};\n")
        code, out = run(check, root)
        if code != 0:
            failures.append(f"with the reason and unique names: expected exit 0, got {code}:\n{out}")
    for f in failures:
        print("class_rules_fixture:", f)
    if not failures:
        print("class_rules_fixture: check-classes fails on both rules and passes once they are met")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
