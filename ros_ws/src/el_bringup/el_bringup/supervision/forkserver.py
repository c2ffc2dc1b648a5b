"""A fork server: imports the nodes' modules once, then forks every node process from itself.

Each node is its own process (its own rclpy context and DDS participant), and a node started
with ``python -m`` spends about 0.45 s of CPU importing numpy, rclpy and the project before it
does anything (``python -X importtime -c 'import el_agent.agent_node'``); 23 nodes of a
20-agent run spend 10 s of CPU on 2 cores doing it. Forked from a process that has imported them,
a node starts at once, and the pages of those modules stay shared among all nodes.

Only modules are imported here, nothing is initialised: no rclpy context, no DDS participant,
no thread of ours (numpy is imported with one BLAS thread, so it makes none; the LTTng-UST
listener threads of the rcl libraries are idle at the fork and simply absent in a node, which
only means no tracing session can attach to it). Each node then runs exactly what
``python -m MODULE --ros-args ...`` runs: its module's ``main()`` with that ``sys.argv``, its
own environment, its log as stdout and stderr, its own session, and SIGTERM when the launcher
dies.

Protocol, one JSON document per line: the launcher starts
``python -m el_bringup.supervision.forkserver MARK MODULE...`` (MARK, the run's params folder, only names the
run in the command line, which every node inherits), reads ``{"ready": ...}``, then writes
requests ``{"name", "module", "argv", "env", "log", "parent"}`` on its stdin and reads a reply
``{"pid": N}`` or ``{"error": "..."}`` for each. The server leaves when its stdin closes.

Every node is forked twice: the middle process exits at once, so the node is re-parented to the
launcher (a child subreaper, ``PR_SET_CHILD_SUBREAPER``), which then waits for it and reads its
exit code as for any child of its own (:class:`el_bringup.supervision.processes.ForkedNode`).
"""
from __future__ import annotations

import atexit
import contextlib
import gc
import importlib
import io
import json
import os
import signal
import sys
import time
import traceback

from el_bringup.launch_basics import die_with_parent, set_process_name

REPARENT_TIMEOUT_S = 5.0
EXIT_NOT_ADOPTED = 70   # the node was never re-parented to the launcher (it died meanwhile)
EXIT_SETUP_FAILED = 71  # its log, environment or session could not be set up

def _stream(fd: int) -> io.TextIOWrapper:
    """A text stream on ``fd`` that writes through, as PYTHONUNBUFFERED gives a fresh process."""
    return io.TextIOWrapper(io.FileIO(fd, "w", closefd=False), encoding="utf-8", errors="backslashreplace",
                            line_buffering=True, write_through=True)


def _exit_code(exc: SystemExit) -> int:
    """The exit code ``python -m`` gives for ``exc``; a message is printed (exit code 1)."""
    if exc.code is None:
        return 0
    if isinstance(exc.code, int):
        return exc.code
    with contextlib.suppress(OSError):
        print(exc.code, file=sys.stderr)
    return 1


def _become_node(req: dict) -> None:
    """In the forked node: its session, parent, files, environment, name; then its main()."""
    os.setsid()
    parent = int(req["parent"])
    deadline = time.monotonic() + REPARENT_TIMEOUT_S
    while os.getppid() != parent:
        if time.monotonic() > deadline:
            os._exit(EXIT_NOT_ADOPTED)
        time.sleep(0.0005)
    die_with_parent()
    if os.getppid() != parent:   # the launcher died between the check and the prctl
        os._exit(EXIT_NOT_ADOPTED)
    log = os.open(req["log"], os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(log, 1)
    os.dup2(log, 2)
    os.close(log)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    sys.stdin = io.TextIOWrapper(io.FileIO(0, "r", closefd=False))
    sys.stdout, sys.stderr = _stream(1), _stream(2)
    os.environ.clear()
    os.environ.update(req["env"])
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    # What ps, top and /proc/PID/comm show (the command line is the server's).
    set_process_name(str(req["name"]))
    sys.argv = [req["module"], *req["argv"]]
    code = 1   # until main() says otherwise: whatever happens below, the node leaves with a code
    try:
        try:
            importlib.import_module(req["module"]).main()
            code = 0
        except SystemExit as exc:
            code = _exit_code(exc)
        except BaseException:  # a node's uncaught error: its traceback, exit code 1
            code = 1
            traceback.print_exc()
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
    except BaseException:  # e.g. a full disk under the log: the code stands
        pass
    finally:
        os._exit(code)


def _spawn(req: dict) -> int:
    """Fork the node of ``req`` through a middle process that exits at once; its pid."""
    r, w = os.pipe()
    middle = os.fork()
    if middle == 0:
        try:
            os.close(r)
            pid = os.fork()
            if pid == 0:
                try:
                    os.close(w)
                    _become_node(req)   # leaves by os._exit with the node's code
                finally:
                    os._exit(EXIT_SETUP_FAILED)
            os.write(w, str(pid).encode())
        finally:
            os._exit(0)
    os.close(w)
    with os.fdopen(r, "rb") as fh:
        text = fh.read()
    os.waitpid(middle, 0)
    if not text:
        raise OSError(f"could not fork {req['name']}")
    return int(text)


def serve(modules: list[str]) -> None:
    """Import ``modules``, say ready, then fork one node per request until stdin closes."""
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the launcher stops the nodes, not a Ctrl-C
    t0 = time.perf_counter()
    for m in modules:
        importlib.import_module(m)
    # The imported objects move to the collector's permanent generation: a node's collections
    # then never walk (and so never copy-on-write) the pages it shares with the server.
    gc.collect()
    gc.freeze()
    out = sys.stdout
    out.write(json.dumps({"ready": True, "import_s": round(time.perf_counter() - t0, 3)}) + "\n")
    out.flush()
    for line in sys.stdin:
        reply: dict[str, int | str]
        try:
            reply = {"pid": _spawn(json.loads(line))}
        except (OSError, ValueError, KeyError) as exc:
            reply = {"error": str(exc)}
        out.write(json.dumps(reply) + "\n")
        out.flush()


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args:
        print("usage: python -m el_bringup.supervision.forkserver MARK MODULE...", file=sys.stderr)
        return 2
    serve(args[1:])
    return 0


if __name__ == "__main__":
    sys.exit(main())
