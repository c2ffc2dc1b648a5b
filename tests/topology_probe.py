"""Topology requests to a running run from one process, each once simulated time has passed its
time (read from the agents' progress files): `RUN_DIR T:WORDS ...`, e.g. `3.5:outage,estimate,off`;
prints one JSON line of what each request answered. Run in the run's domain and profile."""
import json
import sys
import time
from pathlib import Path

from el_bringup.ctl import Ctl, CtlError, topology_call


def simulated_time(run_dir: Path) -> float:
    try:
        return min(float(p.read_text()) for p in (run_dir / "samples").glob("agent_*.progress"))
    except (OSError, ValueError):
        return 0.0


run_dir = Path(sys.argv[1])
ctl = Ctl()
answers = []
try:
    for arg in sys.argv[2:]:
        at, words = arg.split(":", 1)
        while simulated_time(run_dir) < float(at):
            time.sleep(0.05)
        try:
            answers.append({"request": words, "ok": True, "answer": topology_call(ctl, words.split(","))})
        except CtlError as exc:
            answers.append({"request": words, "ok": False, "error": str(exc)})
finally:
    ctl.close()
print(json.dumps(answers))
