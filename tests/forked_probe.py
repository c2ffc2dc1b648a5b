"""A stand-in node for the fork server's tests: writes what it sees of its process as one JSON
line, then exits as ``sys.argv`` asks (``exit N``, ``raise``, ``unwritable`` or ``sleep S``)."""
import json
import os
import sys
import time
from pathlib import Path


def main() -> None:
    print(json.dumps({"pid": os.getpid(), "ppid": os.getppid(), "sid": os.getsid(0), "argv": sys.argv,
                      "comm": Path("/proc/self/comm").read_text().strip(), "env": dict(os.environ)}))
    what = sys.argv[1:]
    if what[:1] == ["sleep"]:
        time.sleep(float(what[1]))
    if what[:1] == ["raise"]:
        raise RuntimeError("the probe's own error")
    if what[:1] == ["unwritable"]:
        # As a node whose log is on a full disk: even its traceback cannot be written.
        os.close(1)
        os.close(2)
        raise RuntimeError("no room to say so")
    raise SystemExit(int(what[1]) if what[:1] == ["exit"] else 0)
