"""Several parameter requests to a running run from one process (each `scripts/el ctl` call pays
for a Python start and a discovery): prints one JSON line of what each request answered.
Run with the run's ROS_DOMAIN_ID and Fast DDS profile in the environment."""
import json
import sys

from el_bringup.ctl import Ctl, CtlError

node = sys.argv[1]
requests = [arg.split("=", 1) for arg in sys.argv[2:]]   # NAME=VALUE to set, NAME alone to get
ctl = Ctl()
answers = []
try:
    for req in requests:
        try:
            if len(req) == 2:
                answers.append({"set": req[0], "ok": True, "value": ctl.set(node, req[0], req[1])})
            else:
                answers.append({"get": req[0], "ok": True, "value": ctl.get(node, req[0])[1]})
        except CtlError as exc:
            answers.append({"request": req[0], "ok": False, "error": str(exc)})
finally:
    ctl.close()
print(json.dumps(answers))
