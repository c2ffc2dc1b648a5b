"""Topology requests to a running run from one process, each once simulated time has passed its
time (read from the agents' progress files): `RUN_DIR T:WORDS ...`, e.g. `3.5:outage,estimate,off`,
or `+0.6:...` for 0.6 s after the time the previous request took effect; WORDS prefixed with
`anonymous/` are called without the run's key (straight on the std_srvs services, as `ros2 service
call` does), the others are sealed with it. Prints one JSON line of what each request answered.
Finds the manager's services first. Run in the run's domain and profile, with the run's key."""
import json
import sys
import time
from pathlib import Path

from std_srvs.srv import SetBool

from el_bringup.ctl import TOPOLOGY_MANAGER, Ctl, CtlError, topology_call


def simulated_time(run_dir: Path) -> float:
    try:
        return min(float(p.read_text()) for p in (run_dir / "samples").glob("agent_*.progress"))
    except (OSError, ValueError):
        return 0.0


run_dir = Path(sys.argv[1])
ctl = Ctl()
key = ctl.key
answers = []
last_effect = 0.0
try:
    for service in ("hold", "outage_sensing", "outage_estimate"):
        ctl.call(TOPOLOGY_MANAGER, SetBool, service, None)
    for arg in sys.argv[2:]:
        at, words = arg.split(":", 1)
        due = last_effect + float(at[1:]) if at.startswith("+") else float(at)
        while simulated_time(run_dir) < due:
            time.sleep(0.02)
        anonymous = words.startswith("anonymous/")
        ctl.key, words = (None, words.split("/", 1)[1]) if anonymous else (key, words)
        try:
            answer = topology_call(ctl, words.split(","))
            last_effect = float(answer.split("at t = ")[1].split()[0])
            answers.append({"request": words, "ok": True, "answer": answer})
        except CtlError as exc:
            answers.append({"request": words, "ok": False, "error": str(exc)})
finally:
    ctl.close()
print(json.dumps(answers))
