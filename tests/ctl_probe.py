"""Several parameter requests to a running run from one process (each `scripts/el ctl` call pays
for a Python start and a discovery): prints one JSON line of what each request answered.
Run with the run's ROS_DOMAIN_ID and Fast DDS profile in the environment, and its key to seal
the changes with (el_msgs_shim.operator).

NODE then requests: NAME=VALUE sets (its answer shows the seal sent), NAME gets, `topology:WORDS` (comma-separated) is a
topology request, `anonymous` drops the key for the requests after it (a stranger's), and
`replay` sends this process's last sealed set of mu again (as a stranger who saw it go by
would), and reads NODE's operator_token back."""
import json
import sys

from rcl_interfaces.srv import SetParametersAtomically

from el_bringup.ctl import Ctl, CtlError, topology_call
from el_msgs_shim.operator import TOKEN_PARAMETER


def replay(ctl: Ctl, node: str) -> dict:
    """The last sealed set of mu this process sent NODE, sent again word for word."""
    params = [sent for target, sent in ctl.sealed if target == node and any(p.name == "mu" for p in sent)][-1]
    r = ctl.call(node, SetParametersAtomically, "set_parameters_atomically",
                 SetParametersAtomically.Request(parameters=params)).result
    token = next(p.value.string_value for p in params if p.name == TOKEN_PARAMETER)
    return {"replay": token[:8], "ok": r.successful, "error": r.reason,
            "read_back": ctl.get(node, TOKEN_PARAMETER)[1]}


node = sys.argv[1]
ctl = Ctl()
answers: list = []
try:
    for arg in sys.argv[2:]:
        try:
            if arg == "anonymous":
                ctl.key = None
            elif arg == "replay":
                answers.append(replay(ctl, node))
            elif arg.startswith("topology:"):
                answers.append({"topology": arg, "ok": True, "answer": topology_call(ctl, arg[9:].split(","))})
            elif "=" in arg:
                name, value = arg.split("=", 1)
                answers.append({"set": name, "ok": True, "value": ctl.set(node, name, value),
                                "seal": ctl.sealed[-1][1][-1].value.string_value if ctl.sealed else None})
            else:
                answers.append({"get": arg, "ok": True, "value": ctl.get(node, arg)[1]})
        except CtlError as exc:
            answers.append({"request": arg, "ok": False, "error": str(exc)})
finally:
    ctl.close()
print(json.dumps(answers))
