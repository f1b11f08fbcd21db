"""Repair the ROS 2 Jazzy wheels' exported CMake files.

The wheels were built under /opt/python/cpXYZ-cpXYZ and their
``share/*/cmake/*.cmake`` files still name that interpreter's include directory
and NumPy's include directory; CMake refuses such non-existent paths. Rewrite
them to the paths of the interpreter running this script. Idempotent.
"""

import re
import sys
import sysconfig
from pathlib import Path

import numpy

BUILDER = r"/opt/python/cp3\d+-cp3\d+"
REPLACEMENTS = (
    (re.compile(BUILDER + r"/include/python3\.\d+"), sysconfig.get_paths()["include"]),
    (re.compile(BUILDER + r"/lib/python3\.\d+/site-packages/numpy/_core/include"), numpy.get_include()),
)


def main(prefix: Path) -> int:
    changed = 0
    for path in prefix.glob("share/*/cmake/*.cmake"):
        text = path.read_text()
        new = text
        for pattern, target in REPLACEMENTS:
            new = pattern.sub(target, new)
        if new != text:
            path.write_text(new)
            changed += 1
    print(f"fix_wheel_cmake_paths: rewrote {changed} CMake files under {prefix}/share")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
