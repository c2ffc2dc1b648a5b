"""``scripts/el ctl RUN_DIR param ...``: the ``ros2 param`` verbs for a running run, for users
without ros2cli. Talks to the nodes through their standard parameter services
(rcl_interfaces/srv/GetParameters, SetParameters, ListParameters, DescribeParameters), exactly as
``ros2 param`` does. ``scripts/el ctl RUN_DIR topology ...`` calls the topology manager's
services (std_srvs), as ``ros2 service call`` does: ``outage sensing|estimate on|off``,
``hold on|off``, ``switch J``.

Run by the command line as its own process, in the run's domain, with the run's Fast DDS profile
and, for a deployed run, inside a host's network namespace (:func:`ctl_command` builds that
command from DIR/run.json); it prints one line per answer and exits 0, or 1 with ``error: ...``.
"""
from __future__ import annotations

import contextlib
import json
import os
import sys
from typing import Any

import rclpy
import yaml
from diagnostic_msgs.srv import AddDiagnostics
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    ListParameters,
    SetParameters,
    SetParametersAtomically,
)
from std_srvs.srv import SetBool, Trigger

from el_bringup.runinfo import CtlError, ctl_command, run_info  # noqa: F401  (the command line's and tests' names)
from el_msgs_shim.conventions import RUN_KEY_ENV
from el_msgs_shim.operator import OPERATOR_REQUEST, TOKEN_PARAMETER, seal
from el_msgs_shim.start_rendezvous import ask_start
from el_msgs_shim.starts import START_ENV, start_key

SERVICE_WAIT_S = 30.0  # a run keeps both cores busy: discovery of a new participant takes seconds
CALL_WAIT_S = 30.0
TYPE_NAMES = {ParameterType.PARAMETER_BOOL: "bool", ParameterType.PARAMETER_INTEGER: "integer",
              ParameterType.PARAMETER_DOUBLE: "double", ParameterType.PARAMETER_STRING: "string",
              ParameterType.PARAMETER_BYTE_ARRAY: "byte array", ParameterType.PARAMETER_BOOL_ARRAY: "bool array",
              ParameterType.PARAMETER_INTEGER_ARRAY: "integer array",
              ParameterType.PARAMETER_DOUBLE_ARRAY: "double array",
              ParameterType.PARAMETER_STRING_ARRAY: "string array"}


def _value(pv: ParameterValue) -> Any:
    t = pv.type
    return {ParameterType.PARAMETER_BOOL: pv.bool_value, ParameterType.PARAMETER_INTEGER: pv.integer_value,
            ParameterType.PARAMETER_DOUBLE: pv.double_value, ParameterType.PARAMETER_STRING: pv.string_value,
            ParameterType.PARAMETER_BOOL_ARRAY: list(pv.bool_array_value),
            ParameterType.PARAMETER_INTEGER_ARRAY: list(pv.integer_array_value),
            ParameterType.PARAMETER_DOUBLE_ARRAY: list(pv.double_array_value),
            ParameterType.PARAMETER_STRING_ARRAY: list(pv.string_array_value)}.get(t)


def coerce(text: str, type_: int, name: str) -> ParameterValue:
    """``text`` as a value of the parameter's declared type (as ``ros2 param set`` reads YAML, but
    an integer given for a double parameter is taken as that double: ``mu 4`` means 4.0)."""
    try:
        v = yaml.safe_load(text)
    except yaml.YAMLError:
        v = text
    if isinstance(v, str):
        with contextlib.suppress(ValueError):
            v = float(v)      # YAML 1.1 reads 1e9 as a string; a number is meant
    pv = ParameterValue(type=type_)
    try:
        if type_ == ParameterType.PARAMETER_DOUBLE and isinstance(v, (int, float)) and not isinstance(v, bool):
            pv.double_value = float(v)
        elif type_ == ParameterType.PARAMETER_INTEGER and isinstance(v, int) and not isinstance(v, bool):
            pv.integer_value = v
        elif type_ == ParameterType.PARAMETER_BOOL and isinstance(v, bool):
            pv.bool_value = v
        elif type_ == ParameterType.PARAMETER_STRING:
            pv.string_value = text
        elif type_ == ParameterType.PARAMETER_DOUBLE_ARRAY and isinstance(v, list):
            pv.double_array_value = [float(x) for x in v]
        elif type_ == ParameterType.PARAMETER_INTEGER_ARRAY and isinstance(v, list):
            pv.integer_array_value = [int(x) for x in v]
        elif type_ == ParameterType.PARAMETER_STRING_ARRAY and isinstance(v, list):
            pv.string_array_value = [str(x) for x in v]
        else:
            raise ValueError
    except (ValueError, TypeError):
        raise CtlError(f"{name} is a {TYPE_NAMES.get(type_, 'parameter')}; {text!r} is not one") from None
    return pv


class Ctl:
    """One short-lived client node in the run's domain."""

    def __init__(self) -> None:
        rclpy.init()
        self.node = rclpy.create_node("el_ctl")
        # The run file's key: every change is sealed with the key of the start the run is in
        # (el_msgs_shim.starts), from run.json or, with the run file alone, asked of the leader.
        self.run_key = os.environ.get(RUN_KEY_ENV) or None
        self.start_id = os.environ.get(START_ENV) or None
        self._key: str | None = None
        self.sealed: list[tuple[str, list[Parameter]]] = []   # every sealed set sent: what a sniffer saw

    @property
    def key(self) -> str | None:
        """The key that seals this start's changes; None: the changes go unsealed."""
        if self._key is None and self.run_key is not None:
            if self.start_id is None:
                try:
                    self.start_id = ask_start(self.node, self.run_key, SERVICE_WAIT_S)
                except TimeoutError as exc:
                    raise CtlError(str(exc)) from None
            self._key = start_key(self.run_key, self.start_id)
        return self._key

    @key.setter
    def key(self, value: str | None) -> None:
        self._key = value
        if value is None:
            self.run_key = None

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown()

    def call(self, target: str, srv, service: str, request):
        """The answer of ``target``'s service; with ``request`` None, only wait for the service."""
        name = f"/{target.lstrip('/')}/{service}"
        client = self.node.create_client(srv, name)
        if not client.wait_for_service(timeout_sec=SERVICE_WAIT_S):
            raise CtlError(f"no node {target} answers on {name} within {SERVICE_WAIT_S:g} s (is the run still going?)")
        if request is None:
            return None
        future = client.call_async(request)
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=CALL_WAIT_S)
        if future.result() is None:
            raise CtlError(f"{name}: no answer within {CALL_WAIT_S:g} s")
        return future.result()

    def get(self, target: str, name: str) -> tuple[int, Any]:
        res = self.call(target, GetParameters, "get_parameters", GetParameters.Request(names=[name]))
        if not res.values or res.values[0].type == ParameterType.PARAMETER_NOT_SET:
            raise CtlError(f"{target} has no parameter {name}")
        return res.values[0].type, _value(res.values[0])

    def set(self, target: str, name: str, text: str) -> Any:
        type_, _ = self.get(target, name)
        pv = coerce(text, type_, name)
        r = self.change(target, {name: pv})
        if not r.successful:
            raise CtlError(f"{target} refused {name} = {text}: {r.reason}")
        return _value(pv)

    def change(self, target: str, values: dict[str, ParameterValue]):
        """Set ``values`` on ``target``, sealed with the run's key in one atomic set when there is
        one; the SetParametersResult."""
        params = [Parameter(name=n, value=v) for n, v in values.items()]
        if self.key is None:
            res = self.call(target, SetParameters, "set_parameters", SetParameters.Request(parameters=params))
            return res.results[0]
        token = seal(self.key, target, {n: _value(v) for n, v in values.items()})
        params.append(Parameter(name=TOKEN_PARAMETER,
                                value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=token)))
        self.sealed.append((target, params))
        return self.call(target, SetParametersAtomically, "set_parameters_atomically",
                         SetParametersAtomically.Request(parameters=params)).result

    def list(self, target: str) -> list[str]:
        res = self.call(target, ListParameters, "list_parameters", ListParameters.Request())
        return sorted(res.result.names)

    def describe(self, target: str, name: str) -> dict:
        res = self.call(target, DescribeParameters, "describe_parameters", DescribeParameters.Request(names=[name]))
        d = res.descriptors[0]
        out = {"name": name, "type": TYPE_NAMES.get(d.type, "not set"), "description": d.description,
               "read_only": d.read_only}
        if d.floating_point_range:
            out["range"] = [d.floating_point_range[0].from_value, d.floating_point_range[0].to_value]
        if d.integer_range:
            out["range"] = [d.integer_range[0].from_value, d.integer_range[0].to_value]
        return out


TOPOLOGY_MANAGER = "topology_manager"
TOPOLOGY_USAGE = "topology outage sensing|estimate on|off, topology hold on|off or topology switch J"


def topology_request(words: list[str]) -> tuple[type, str, object]:
    """(service type, service name, request) of ``outage F on|off``, ``hold on|off``, ``switch J``."""
    on = {"on": True, "off": False}
    if len(words) == 3 and words[0] == "outage" and words[1] in ("sensing", "estimate") and words[2] in on:
        return SetBool, f"outage_{words[1]}", SetBool.Request(data=on[words[2]])
    if len(words) == 2 and words[0] == "hold" and words[1] in on:
        return SetBool, "hold", SetBool.Request(data=on[words[1]])
    if len(words) == 2 and words[0] == "switch" and words[1].isdigit():
        return Trigger, f"switch_to_{int(words[1])}", Trigger.Request()
    raise CtlError(f"{' '.join(words)!r}: expected {TOPOLOGY_USAGE}")


def topology_call(ctl: Ctl, words: list[str]) -> str:
    """Carry out one topology request; returns the manager's answer, raises :class:`CtlError`
    with its reason when it refuses."""
    srv, service, request = topology_request(words)
    if ctl.key is not None:
        text = " ".join(words)
        token = seal(ctl.key, TOPOLOGY_MANAGER, {OPERATOR_REQUEST: text})
        res = ctl.call(TOPOLOGY_MANAGER, AddDiagnostics, OPERATOR_REQUEST,
                       AddDiagnostics.Request(load_namespace=f"{token} {text}"))
        if not res.success:
            raise CtlError(f"{TOPOLOGY_MANAGER} {res.message}")
        return res.message
    if srv is Trigger:
        # A graph the scenario does not have has no service: say so, not "no answer".
        ctl.call(TOPOLOGY_MANAGER, SetBool, "hold", None)
        offered = sorted(n for n, _ in ctl.node.get_service_names_and_types()
                         if n.startswith(f"/{TOPOLOGY_MANAGER}/switch_to_"))
        if f"/{TOPOLOGY_MANAGER}/{service}" not in offered:
            raise CtlError(f"{TOPOLOGY_MANAGER} refused switch {words[1]}: graph {words[1]} does not exist (it offers "
                           f"{', '.join(n.rsplit('/', 1)[1] for n in offered)})")
    res = ctl.call(TOPOLOGY_MANAGER, srv, service, request)
    if not res.success:
        raise CtlError(f"{TOPOLOGY_MANAGER} {res.message}")
    return res.message


def topology(words: list[str]) -> int:
    try:
        topology_request(words)
    except CtlError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return _with_ctl(lambda ctl: print(f"{TOPOLOGY_MANAGER}: {topology_call(ctl, words)}"))


def _with_ctl(action) -> int:
    """Run ``action(ctl)`` with one client node: 0, or 1 and the error's line."""
    ctl = Ctl()
    try:
        action(ctl)
    except CtlError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        ctl.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m el_bringup.ctl VERB NODE [NAME [VALUE]]`` with VERB get, set, list, describe."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "topology":
        return topology(args[1:])
    if not args or args[0] not in ("get", "set", "list", "describe") or len(args) < 2:
        print("error: el_bringup.ctl: VERB NODE [NAME [VALUE]] with VERB get, set, list or describe", file=sys.stderr)
        return 2
    verb, target, rest = args[0], args[1], args[2:]
    need = {"get": 1, "set": 2, "list": 0, "describe": 1}[verb]
    if len(rest) != need:
        print(f"error: param {verb} takes {need} argument(s) after the node, got {len(rest)}", file=sys.stderr)
        return 2
    def param(ctl: Ctl) -> None:
        if verb == "get":
            type_, value = ctl.get(target, rest[0])
            print(f"{target} {rest[0]} = {value!r} ({TYPE_NAMES.get(type_, '?')})")
        elif verb == "set":
            value = ctl.set(target, rest[0], rest[1])
            print(f"{target} {rest[0]} = {value!r}: set")
        elif verb == "list":
            print("\n".join(ctl.list(target)))
        else:
            print(json.dumps(ctl.describe(target, rest[0])))
    return _with_ctl(param)


if __name__ == "__main__":
    sys.exit(main())
