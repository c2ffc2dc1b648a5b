"""Topology requests to a running run from one process, each once simulated time has passed its
time (read from the agents' progress files): `RUN_DIR T:WORDS ...`, e.g. `3.5:outage,estimate,off`,
or `+0.6:...` for 0.6 s after the time the previous request took effect; WORDS prefixed with
`anonymous/` are called without the run's key (straight on the std_srvs services, as `ros2 service
call` does), the others are sealed with it. Prints one JSON line of what each request answered.
Finds the manager's services first. Run in the run's domain and profile, with the run's key.

The run's leader is paused (SIGSTOP) while each request is made: in lockstep the whole run then
waits, so a request due at a simulated time finds the run going however slow the machine, and
takes effect at the manager's next announcement, as it would on an idle one. `--paused PID`: the
caller paused the leader before starting this probe, which resumes it once it has found the
manager's services."""
import json
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from std_srvs.srv import SetBool

from el_bringup.ctl import TOPOLOGY_MANAGER, Ctl, CtlError, topology_call
from el_experiment.run_dir import RunDir
from sysutil import pause_leader, resume


def simulated_time(run_dir: Path) -> float:
    try:
        return min(float(p.read_text()) for p in (RunDir(run_dir).samples).glob("agent_*.progress"))
    except (OSError, ValueError):
        return 0.0


@contextmanager
def leader_paused(run_dir: Path):
    pid = pause_leader(run_dir)
    try:
        yield
    finally:
        resume(pid)


run_dir = Path(sys.argv[1])
requests = sys.argv[2:]
paused = None
if requests[:1] == ["--paused"]:
    paused, requests = int(requests[1]), requests[2:]
ctl = Ctl()
key = ctl.key
answers = []
last_effect = 0.0
try:
    try:
        for service in ("hold", "outage_sensing", "outage_estimate"):
            ctl.call(TOPOLOGY_MANAGER, SetBool, service, None)
    finally:
        resume(paused)
    for arg in requests:
        at, words = arg.split(":", 1)
        due = last_effect + float(at[1:]) if at.startswith("+") else float(at)
        while simulated_time(run_dir) < due:
            time.sleep(0.02)
        asked_at = simulated_time(run_dir)
        anonymous = words.startswith("anonymous/")
        ctl.key, words = (None, words.split("/", 1)[1]) if anonymous else (key, words)
        try:
            with leader_paused(run_dir):
                answer = topology_call(ctl, words.split(","))
            last_effect = float(answer.split("at t = ")[1].split()[0])
            answers.append({"request": words, "asked_at_s": asked_at, "ok": True, "answer": answer})
        except CtlError as exc:
            answers.append({"request": words, "asked_at_s": asked_at, "ok": False, "error": str(exc)})
finally:
    ctl.close()
print(json.dumps(answers))
