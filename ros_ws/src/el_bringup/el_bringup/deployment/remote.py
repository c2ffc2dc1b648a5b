"""Real machines over OpenSSH: ``scripts/el run SCENARIO --deploy FILE`` whose hosts name
``ssh: USER@ADDRESS``.

One command does what a lab would type on each machine (docs/user-guide.md, "Several machines"):
it writes the run file (DIR/run-file.json here, mode 0600), copies it to each host (through the
ssh channel, created 0600 there), starts each host's launcher, ``scripts/el run --run-file FILE
--nodes NAMES --out DIR``, over ssh in the project's checkout on that host, shows what each
prints (prefixed with the host's name; all of it in DIR/hosts/NAME.log here), and collects their
exit codes. Each launcher supervises its own nodes; this process only starts and waits for them.

ssh runs with BatchMode (a key, never a password prompt) and a pseudo-terminal, so that Ctrl-C
here reaches every remote launcher as its own Ctrl-C, and a lost connection hangs theirs up
(each then stops its nodes as for Ctrl-C). ``--ssh-config FILE`` is handed to ssh as ``-F``.
"""
from __future__ import annotations

import shlex
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from el_bringup.project import locate
from el_experiment.deployment import Deployment, Host
from el_experiment.runfile import RunFile, write_run_file
from el_experiment.scenario import Scenario

COPY_TIMEOUT_S = 60.0
STOP_GRACE_S = 60.0      # after Ctrl-C, how long the remote launchers get to stop their nodes
SSH_OPTIONS = ("-o", "BatchMode=yes", "-o", "ServerAliveInterval=5", "-o", "ServerAliveCountMax=6",
               "-o", "LogLevel=ERROR")
RUN_FILE_NAME = "run-file.json"


class RemoteError(RuntimeError):
    """A host could not be reached or given the run file; the message is one line naming it."""


@dataclass
class RemoteOptions:
    """What each host's launcher is started with besides the run file and its nodes."""

    ssh_config: Path | None = None
    respawn: tuple[str, ...] = ()
    stall_timeout_s: float | None = None
    max_bag_mib: float = 0.0
    record: bool = True


@dataclass
class _Remote:
    host: Host
    path: str          # the project's checkout there
    out: str           # its launcher's run directory there
    log: Path
    proc: subprocess.Popen | None = None
    reader: threading.Thread | None = None
    lines: list[str] = field(default_factory=list)


def _ssh(options: RemoteOptions, *args: str) -> list[str]:
    config = ("-F", str(options.ssh_config)) if options.ssh_config else ()
    return ["ssh", *SSH_OPTIONS, *config, *args]


def _command(r: _Remote, rf_path: str, options: RemoteOptions) -> str:
    """The host's launcher, as its shell runs it."""
    q = shlex.quote
    words = ["scripts/el", "run", "--run-file", rf_path, "--nodes", ",".join(r.host.nodes), "--out", r.out]
    if r.host.interface:
        words += ["--interface", r.host.interface]
    mine = [n for n in options.respawn if n in r.host.nodes]
    if "all" in options.respawn:
        words.append("--respawn")
    elif mine:
        words += ["--respawn", ",".join(mine)]
    if options.stall_timeout_s is not None:
        words += ["--stall-timeout", repr(options.stall_timeout_s)]
    if options.max_bag_mib and "recorder" in r.host.nodes:
        words += ["--max-bag-size", repr(options.max_bag_mib)]
    if not options.record:
        words.append("--no-record")
    return f"cd {q(r.path)} && exec " + " ".join(q(w) for w in words)


def _copy_run_file(r: _Remote, rf_file: Path, options: RemoteOptions) -> str:
    """The run file into the host's run directory, 0600 from its creation; its path there."""
    q = shlex.quote
    dest = f"{r.out.rstrip('/')}/{RUN_FILE_NAME}"
    try:
        done = subprocess.run(_ssh(options, str(r.host.ssh), f"umask 077 && mkdir -p {q(r.out)} && cat > {q(dest)}"),
                              input=rf_file.read_bytes(), capture_output=True, timeout=COPY_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise RemoteError(f"host {r.host.name} ({r.host.ssh}): no answer within {COPY_TIMEOUT_S:g} s") from None
    if done.returncode != 0:
        why = (done.stderr.decode(errors="replace").strip().splitlines() or [f"ssh exit code {done.returncode}"])[-1]
        raise RemoteError(f"host {r.host.name} ({r.host.ssh}): could not copy the run file there: {why}")
    return dest


def _relay(r: _Remote, lock: threading.Lock) -> None:
    """The host's output into its log, and each whole line to this terminal with the host's name."""
    assert r.proc is not None and r.proc.stdout is not None
    with open(r.log, "wb") as log:
        pending = b""
        stdout = r.proc.stdout
        for chunk in iter(lambda: stdout.read1(65536), b""):  # type: ignore[attr-defined]  # a BufferedReader
            log.write(chunk)
            log.flush()
            pending += chunk
            *whole, pending = pending.split(b"\n")
            for raw in whole:
                line = raw.decode(errors="replace").rstrip("\r").rsplit("\r", 1)[-1]
                r.lines.append(line)
                with lock:
                    print(f"[{r.host.name}] {line}", flush=True)


def _remotes(dep: Deployment, out: Path, run_name: str) -> list[_Remote]:
    here = locate().source_tree
    remotes = []
    for h in dep.hosts:
        path = h.path or (str(here) if here else None)
        if path is None:
            raise RemoteError(f"host {h.name}: give its path: the project's checkout there (this one is installed)")
        run_dir = h.out or f"{path.rstrip('/')}/runs/{run_name}"
        remotes.append(_Remote(h, path, run_dir, out / "hosts" / f"{h.name}.log"))
    return remotes


def deploy_over_ssh(sc: Scenario, dep: Deployment, rf: RunFile, out: Path, options: RemoteOptions) -> int:
    """Run ``sc`` on the deployment's machines: 0 when every host's launcher exited 0, else 1."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "hosts").mkdir(exist_ok=True)
    rf_file = out / RUN_FILE_NAME
    write_run_file(rf, rf_file)
    try:
        remotes = _remotes(dep, out, f"{sc.name}-{rf.run_id[:12]}")
        dests = [_copy_run_file(r, rf_file, options) for r in remotes]
    except RemoteError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"{sc.name}: {rf.mode} run {rf.run_id[:12]} of {rf.duration_s:g} s on ROS_DOMAIN_ID={rf.domain_id} over "
          f"{len(remotes)} machines ({dep.name}); the run file: {rf_file}", flush=True)
    lock = threading.Lock()
    for r, dest in zip(remotes, dests):
        r.proc = subprocess.Popen(_ssh(options, "-tt", str(r.host.ssh), _command(r, dest, options)),
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        r.reader = threading.Thread(target=_relay, args=(r, lock), daemon=True)
        r.reader.start()
    codes = _wait(remotes)
    return _summary(remotes, codes, dep, options)


def _wait(remotes: list[_Remote]) -> list[int]:
    """Every host's exit code; Ctrl-C (or SIGTERM) is passed on to the remote launchers."""
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        asked = None
        while any(r.proc.poll() is None for r in remotes if r.proc):
            if stop.is_set() and asked is None:
                asked = time.monotonic()
                for r in remotes:
                    _interrupt(r)
            if asked is not None and time.monotonic() - asked > STOP_GRACE_S:
                for r in remotes:
                    if r.proc and r.proc.poll() is None:
                        r.proc.kill()   # the remote launcher is hung up, and stops its nodes
            time.sleep(0.1)
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    for r in remotes:
        if r.reader:
            r.reader.join(timeout=5)
    return [r.proc.returncode if r.proc else 1 for r in remotes]


def _interrupt(r: _Remote) -> None:
    """Ctrl-C through the host's pseudo-terminal: its launcher gets SIGINT, as if typed there."""
    if r.proc and r.proc.poll() is None and r.proc.stdin:
        try:
            r.proc.stdin.write(b"\x03")
            r.proc.stdin.flush()
        except OSError:
            pass


def _summary(remotes: list[_Remote], codes: list[int], dep: Deployment, options: RemoteOptions) -> int:
    for r, code in zip(remotes, codes):
        print(f"host {r.host.name} ({r.host.ssh}): exit code {code}; its run directory there: {r.out}")
    if options.record:
        rec = next(r for r in remotes if "recorder" in r.host.nodes)
        print(f"the bag: {rec.host.ssh}:{rec.out.rstrip('/')}/bag (on {rec.host.name}: scripts/el analyze {rec.out})")
    bad = [r.host.name for r, code in zip(remotes, codes) if code != 0]
    if bad:
        print(f"error: the launchers of {', '.join(bad)} did not end the run well (their output above, and "
              f"in {remotes[0].log.parent})", file=sys.stderr)
        return 1
    return 0
